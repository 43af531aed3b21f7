"""Numerics over long runs: thousands of trials, duplicates, constant outcomes, empty days.

Issue "Reliability", item 5. Every case runs on the paper's world and on the other world
(``tests/other_world.py``: 4 positions, 6-22 h, 0.5-4 m) and checks numbers, along the run and not
only at its end:

- the exact engine within :data:`FROM_SCRATCH` (1e-8) of a from-scratch dense solve of the same GP
  (:class:`DenseGP`: one NumPy Cholesky of ``K + sigma^2 I`` built by ``dense_gp``'s kernel, no
  engine code), on the strategies' distance grid at 9 times over the day (through the grid cache
  the engine keeps up to date trial by trial), at 40 random points, and for the joint covariance;
- the fast engine within :data:`FROM_SCRATCH` of a from-scratch solve of *its own* model (dense
  Bayesian linear regression on its basis, :func:`weight_space_posterior`: this measures the drift
  of its per-trial square-root updates), and within :data:`FAST_VS_EXACT` (1e-4) of the exact
  engine on a dense grid of the whole domain (``25 x 51`` times x distances) at every checkpoint,
  and at every 10th trial's own time along the way;
- the Bernoulli learner within :data:`FROM_SCRATCH` of a plain covariance-form ADF written out in
  NumPy (:func:`adf_reference`);
- every mean finite, every variance finite and >= 0, no ``NumericalWarning`` (warnings are errors).

The 5,000-trial run is ``slow`` (60-80 s per world on 2 cores, most of it the exact engine's
O(n^2) appends): the paper world's is in ``make test``, the other world's in ``make test-soak``;
the default suite runs the same test at 1,200 trials on both.

Measured maxima (both worlds): exact vs dense 1.7e-14 (mean) / 7.4e-15 (variance) after 5,000
trials, 1.6e-12 on 600 duplicates at the fitting box's worst corner; fast vs its own solve 2e-15
after 5,000 trials, 3e-13 at that corner; fast vs exact 2.2e-6 (paper preset, 5,000 trials),
3e-15 (fitted preset's start), and 5.2e-4 at the corner (not asserted: see
:func:`test_hundreds_of_exact_duplicates`); Bernoulli vs NumPy ADF 3e-15; after refits on
constant outcomes 2e-16.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
import torch
from dense_gp import additive_kernel
from scipy.linalg import cho_solve, solve_triangular
from scipy.special import log_ndtr

from engage.runs.simulation import SimulationConfig, day_arrivals, replicate_generators, simulate
from engage.strategies.grid import DistanceGrid
from engage.strategies.registry import strategy_from_label
from engage.surrogates import (
    FITTED_START,
    PAPER_HYPERPARAMETERS,
    BernoulliHilbertGP,
    ExactIncrementalGP,
    GPHyperparameters,
    HilbertGP,
    LearnerConfig,
    Surrogate,
    make_surrogate,
    spec_for_bounds,
)
from engage.surrogates.bounds import DEFAULT_BOUNDS
from engage.surrogates.hilbert.engine import BasisSurrogate
from engage.world.scenario import Scenario

#: Largest difference to a from-scratch solve of the same model.
FROM_SCRATCH = 1e-8
#: Largest difference of the fast engine to the exact one (its documented promise).
FAST_VS_EXACT = 1e-4
#: The fitting box's worst-conditioned corner: shortest lengthscales, largest outputscales,
#: smallest noise (``s / sigma^2 = 200``).
BOX_CORNER = GPHyperparameters(
    time_lengthscale_h=1.0,
    distance_lengthscale_m=1.0,
    time_outputscale=2.0,
    distance_outputscale=2.0,
    noise_variance=0.01,
    mean_constant=0.5,
)
ONE = np.ones(1, dtype=bool)
BOTH = np.ones(2, dtype=bool)

pytestmark = pytest.mark.filterwarnings("error")


@pytest.fixture(params=["paper", "other"])
def world(request, paper_world, other_scenario) -> Scenario:
    return paper_world if request.param == "paper" else other_scenario


# -- from-scratch references ----------------------------------------------------------------------


class DenseGP:
    """Eqs 5-6 from scratch: one dense Cholesky of ``K + sigma^2 I`` (``dense_gp``'s kernel).

    Args:
        hp: The hyperparameters.
        x: ``n x 2`` training inputs.
        y: ``n`` outcomes.
    """

    def __init__(self, hp: GPHyperparameters, x: np.ndarray, y: np.ndarray) -> None:
        self.hp, self.x = hp, x
        if len(y):
            k = additive_kernel(hp, x, x)
            k[np.diag_indices_from(k)] += hp.noise_variance
            self.low = np.linalg.cholesky(k)
            self.u = solve_triangular(self.low, y - hp.mean_constant, lower=True)

    def at(self, xs: np.ndarray, full: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Mean and variance (or, ``full``, covariance) of the latent ``f`` at ``xs``."""
        hp = self.hp
        prior = additive_kernel(hp, xs, xs) if full else None
        if len(self.x) == 0:
            var = np.full(len(xs), hp.time_outputscale + hp.distance_outputscale)
            return np.full(len(xs), hp.mean_constant), prior if full else var
        v = solve_triangular(self.low, additive_kernel(hp, self.x, xs), lower=True)
        mean = hp.mean_constant + v.T @ self.u
        if full:
            return mean, prior - v.T @ v
        return mean, hp.time_outputscale + hp.distance_outputscale - (v * v).sum(0)


def _features(basis, x):
    xt = torch.from_numpy(np.ascontiguousarray(x, dtype=np.float64))
    return basis.features(xt[:, 0], xt[:, 1]).numpy()


def _prior_variances(basis, hp_row):
    return np.exp(basis.log_spectral_density(torch.as_tensor(hp_row)).numpy())


def weight_space_posterior(gp: BasisSurrogate, model: int, x, y, xs):
    """The fast engine's own model from scratch: dense Bayesian linear regression on its basis.

    ``A = Phi^T Phi / sigma^2 + Lambda^-1``, ``mu = A^-1 Phi^T (y - c) / sigma^2``; mean
    ``c + phi^T mu`` and variance ``phi^T A^-1 phi`` at ``xs`` (model ``model = b P + p``).
    """
    hp_row = gp.hp_[model].numpy()
    noise, c = float(hp_row[4]), float(hp_row[5])
    phi, phi_s = _features(gp.basis_, x), _features(gp.basis_, xs)
    precision = phi.T @ phi / noise + np.diag(1.0 / _prior_variances(gp.basis_, hp_row))
    low = np.linalg.cholesky(precision)
    mu = cho_solve((low, True), phi.T @ (y - c) / noise)
    v = solve_triangular(low, phi_s.T, lower=True)
    return c + phi_s @ mu, (v * v).sum(0)


def adf_reference(gp: BernoulliHilbertGP, model: int, x, y, xs):
    """Probit ADF in covariance form, written out in NumPy: trial by trial, in order.

    ``Sigma <- Sigma - beta w w^T`` (symmetrised), not the engine's square-root form; the moments
    ``r = N(z) / Phi(z)``, ``kappa = r (z + r)`` by ``log_ndtr`` (accurate for ``z > -40``).
    Returns the mean and variance of the latent ``f`` at ``xs`` and the smallest ``z`` met.
    """
    hp_row = gp.hp_[model].numpy()
    c = float(hp_row[5])
    sigma = np.diag(_prior_variances(gp.basis_, hp_row))
    mu = np.zeros(sigma.shape[0])
    z_min = np.inf
    for phi, outcome in zip(_features(gp.basis_, x), y, strict=True):
        w = sigma @ phi
        v = phi @ w
        sd = np.sqrt(1.0 + v)
        z = (2.0 * outcome - 1.0) * (c + phi @ mu) / sd
        z_min = min(z_min, z)
        ratio = np.exp(-0.5 * z * z - 0.5 * np.log(2.0 * np.pi) - log_ndtr(z))
        beta = ratio * (z + ratio) / (1.0 + v)
        mu = mu + w * (2.0 * outcome - 1.0) * ratio / sd
        sigma = sigma - beta * np.outer(w, w)
        sigma = 0.5 * (sigma + sigma.T)
    phi_s = _features(gp.basis_, xs)
    return c + phi_s @ mu, np.einsum("ij,jk,ik->i", phi_s, sigma, phi_s), z_min


# -- running engines side by side -----------------------------------------------------------------


def domain_points(scenario: Scenario, n_times: int = 25) -> tuple[np.ndarray, np.ndarray]:
    """``n_times`` times over the whole day and the strategies' 51-point distance grid."""
    times = np.linspace(*scenario.time_bounds_h, n_times)
    return times, DistanceGrid(tuple(scenario.distance_bounds_m)).distances


def mesh(times, grid) -> np.ndarray:
    """The ``(T G) x 2`` points ``(times[i], grid[g])``, time-major."""
    return np.stack(np.meshgrid(times, grid, indexing="ij"), -1).reshape(-1, 2)


def on_grid(gp: Surrogate, times, grid):
    """``predict_grid`` at each time in turn: mean and variance ``B x P x T x G``."""
    parts = [gp.predict_grid(np.full(gp.n_replicates, t), grid) for t in times]
    return np.stack([m for m, _ in parts], axis=2), np.stack([v for _, v in parts], axis=2)


def assert_sound(name, mean, var):
    assert np.all(np.isfinite(mean)), f"{name}: a mean is not finite"
    assert np.all(np.isfinite(var)), f"{name}: a variance is not finite"
    assert float(var.min()) >= 0.0, f"{name}: variance {float(var.min())!r} < 0"


class SideBySide:
    """The exact and the fast engine fed the same trials, checked along the way.

    Args:
        scenario: The world (its domain and number of positions).
        exact: An unstarted exact engine.
        fast: An unstarted fast engine, or ``None``.
        hyperparameters: One set per replicate (``B`` of them), set before any trial; default one
            replicate at the engines' initial hyperparameters.
        fast_vs_exact: Per replicate, assert the fast engine within this of the exact one
            (``None``: recorded only, where the basis does not promise 1e-4).
    """

    def __init__(self, scenario, exact, fast, hyperparameters=None, fast_vs_exact=None):
        n_rep = 1 if hyperparameters is None else len(hyperparameters)
        self.engines = [gp for gp in (exact, fast) if gp is not None]
        n_pos = scenario.n_positions
        for gp in self.engines:
            gp.start(n_rep, n_pos, scenario.time_bounds_h, scenario.distance_bounds_m)
            if hyperparameters is not None:
                gp.set_hyperparameters([[hp] * n_pos for hp in hyperparameters])
        self.exact, self.fast = exact, fast
        self.tolerance = fast_vs_exact or [FAST_VS_EXACT] * n_rep
        self.times, self.grid = domain_points(scenario)
        self.t_bounds, self.d_bounds = scenario.time_bounds_h, scenario.distance_bounds_m
        self.points = mesh(self.times, self.grid)
        self.dense_points = mesh(self.times[::3], self.grid)  # 9 x 51: the dense solve's cost
        self.worst: dict[str, float] = {}
        self.n_trials = 0
        self.n_checkpoints = 0

    def note(self, key: str, difference, tolerance: float | None) -> None:
        value = float(np.max(np.abs(difference), initial=0.0))
        self.worst[key] = max(self.worst.get(key, 0.0), value)
        if tolerance is not None:
            assert value <= tolerance, f"{key} = {value:.3g} > {tolerance:g} at n = {self.n_trials}"

    def observe(self, position, t, d, y) -> None:
        """One trial per replicate (arrays or scalars) to every engine; every 10th, both
        predict at its times (as a strategy does)."""
        n_rep = self.exact.n_replicates
        args = [np.broadcast_to(np.asarray(a), (n_rep,)).copy() for a in (position, t, d, y)]
        args[0], args[3] = args[0].astype(np.int64), args[3].astype(np.float64)
        for gp in self.engines:
            gp.observe(*args, np.ones(n_rep, dtype=bool))
        self.n_trials += 1
        if self.n_trials % 10 == 1:
            answers = [gp.predict_grid(args[1], self.grid) for gp in self.engines]
            for gp, (mean, var) in zip(self.engines, answers, strict=True):
                assert_sound(f"{type(gp).__name__} at trial {self.n_trials}", mean, var)
            if self.fast is not None:
                (me, ve), (mf, vf) = answers
                for b, tol in enumerate(self.tolerance):
                    self.note(f"fast - exact, mean (trial times) [{b}]", mf[b] - me[b], tol)
                    self.note(f"fast - exact, var (trial times) [{b}]", vf[b] - ve[b], tol)

    def checkpoint(self, rng: np.random.Generator) -> None:
        """Every engine against its from-scratch solve, and fast against exact, whole domain."""
        self.n_checkpoints += 1
        exact, n = self.exact, self.n_trials
        n_rep, n_pos = exact.n_replicates, exact.n_positions
        me, ve = on_grid(exact, self.times, self.grid)
        assert_sound(f"exact at n = {n}", me, ve)
        q = 40
        points = np.stack([rng.uniform(*self.t_bounds, q), rng.uniform(*self.d_bounds, q)], -1)
        pm, pv = exact.predict_points(np.broadcast_to(points, (n_rep, n_pos, q, 2)).copy())
        assert_sound(f"exact points at n = {n}", pm, pv)
        t_joint = self.times[[3, -4]]
        joint = [exact.joint_grid(np.full(n_rep, t), self.grid) for t in t_joint]
        for b in range(n_rep):
            for p in range(n_pos):
                dense = DenseGP(exact.hyperparameters()[b][p], *exact.training_data(b, p))
                mean, var = dense.at(self.dense_points)
                self.note("exact - dense, mean (grid)", me[b, p, ::3].ravel() - mean, FROM_SCRATCH)
                self.note("exact - dense, var (grid)", ve[b, p, ::3].ravel() - var, FROM_SCRATCH)
                mean, var = dense.at(points)
                self.note("exact - dense, mean (points)", pm[b, p] - mean, FROM_SCRATCH)
                self.note("exact - dense, var (points)", pv[b, p] - var, FROM_SCRATCH)
                for t, (jm, jc) in zip(t_joint, joint, strict=True):
                    mean, cov = dense.at(mesh([t], self.grid), full=True)
                    self.note("exact - dense, joint mean", jm[b, p] - mean, FROM_SCRATCH)
                    self.note("exact - dense, joint cov", jc[b, p] - cov, FROM_SCRATCH)
                    assert float(np.diagonal(jc[b, p]).min()) >= -FROM_SCRATCH
        if self.fast is None:
            return
        mf, vf = on_grid(self.fast, self.times, self.grid)
        assert_sound(f"fast at n = {n}", mf, vf)
        for b, tol in enumerate(self.tolerance):
            self.note(f"fast - exact, mean (domain) [{b}]", mf[b] - me[b], tol)
            self.note(f"fast - exact, var (domain) [{b}]", vf[b] - ve[b], tol)
            for p in range(n_pos):
                x, y = self.fast.training_data(b, p)
                mean, var = weight_space_posterior(self.fast, b * n_pos + p, x, y, self.points)
                self.note("fast - own dense, mean", mf[b, p].ravel() - mean, FROM_SCRATCH)
                self.note("fast - own dense, var", vf[b, p].ravel() - var, FROM_SCRATCH)

    def summary(self) -> str:
        worst = ", ".join(f"{k}: {v:.2g}" for k, v in self.worst.items())
        return f"n = {self.n_trials}, {self.n_checkpoints} checkpoints; {worst}"


def outcome(scenario, rng, position, t, d) -> float:
    """A Bernoulli draw from the world's true success probability."""
    p = scenario.probability(np.array([position]), np.array([t]), np.array([d]))[0]
    return float(rng.random() < p)


def uniform_trial(scenario, rng) -> tuple[float, float]:
    """A time and a distance drawn uniformly over the domain."""
    t = float(rng.uniform(*scenario.time_bounds_h))
    return t, float(rng.uniform(*scenario.distance_bounds_m))


def paper_pair(scenario, **kwargs) -> SideBySide:
    """The paper preset on both engines (what ``paper-mixed`` learns with)."""
    exact, fast = make_surrogate("paper", "exact"), make_surrogate("paper", "fast")
    return SideBySide(scenario, exact, fast, **kwargs)


# -- 5,000 trials at one position -----------------------------------------------------------------


def long_run_at_one_position(scenario, n_trials, checkpoints, seed=0):
    """``n_trials`` uniform trials at the last position, outcomes from the world."""
    pair = paper_pair(scenario)
    rng = np.random.default_rng(seed)
    position = scenario.n_positions - 1
    for i in range(1, n_trials + 1):
        t, d = uniform_trial(scenario, rng)
        pair.observe(position, t, d, outcome(scenario, rng, position, t, d))
        if i in checkpoints:
            pair.checkpoint(rng)
    assert pair.n_checkpoints == len(checkpoints)
    counts = pair.exact.n_observations
    assert counts[0, position] == n_trials and counts.sum() == n_trials
    np.testing.assert_array_equal(pair.fast.n_observations, counts)
    # the other positions saw nothing and are still the prior
    for gp in pair.engines:
        mean, var = on_grid(gp, pair.times[:3], pair.grid)
        np.testing.assert_array_equal(mean[0, :position], 0.0)
        np.testing.assert_allclose(var[0, :position], 1.0, atol=1e-5)  # the basis' prior: 1 +- 2e-6
    print(pair.summary())


def test_a_long_run_at_one_position(world):
    """1,200 trials at one position (paper preset), checked every 400: the default-suite size."""
    long_run_at_one_position(world, 1200, checkpoints={400, 800, 1200})


@pytest.mark.soak
@pytest.mark.parametrize("name", ["paper", "other"])
# Both worlds' 5,000-trial runs are in make test-soak (about a minute each); the 1,200-trial run
# above covers both worlds in the suite.
def test_five_thousand_trials_at_one_position(name, paper_world, other_scenario):
    """The issue's 5,000 trials (about 60 s per world: the exact engine's O(n^2) appends)."""
    world = paper_world if name == "paper" else other_scenario
    long_run_at_one_position(world, 5000, checkpoints={500, 1000, 2000, 3000, 4000, 5000})


# -- exact duplicates -----------------------------------------------------------------------------


def duplicate_inputs(scenario, rng, n_each=200, n_random=60) -> np.ndarray:
    """Three inputs repeated ``n_each`` times each (the domain's centre and two corners: the grid
    argmax and step-rounded times repeat inputs exactly), shuffled among ``n_random`` others."""
    (t0, t1), (d0, d1) = scenario.time_bounds_h, scenario.distance_bounds_m
    repeated = np.array([[0.5 * (t0 + t1), 0.5 * (d0 + d1)], [t0, d0], [t1, d1]])
    uniform = np.stack([rng.uniform(t0, t1, n_random), rng.uniform(d0, d1, n_random)], axis=-1)
    x = np.concatenate([np.repeat(repeated, n_each, axis=0), uniform])
    return x[rng.permutation(len(x))]


@pytest.mark.parametrize("case", ["paper", "fitting box"])
def test_hundreds_of_exact_duplicates(world, case):
    """600 trials on 3 inputs (200 each) + 60 others at one position, checked at 330 and 660.

    ``fitting box``: two replicates, one at the fitted preset's start and one at the box's worst
    conditioned corner (``s / sigma^2 = 200``). No jitter is needed there (every pivot is
    >= sigma^2): the exact engine stays within 1e-8 of the dense solve and the fast engine within
    1e-8 of its own; the fast engine's distance to the exact one is not asserted at the corner:
    its basis is sized for 1e-4 at outputscales ~0.5 and noise ~0.17 and measured 5e-4 there
    (the documented growth with ``s / sigma^2``).
    """
    rng = np.random.default_rng(1)
    if case == "paper":
        pair = paper_pair(world)
    else:
        pair = SideBySide(
            world,
            ExactIncrementalGP(FITTED_START),
            HilbertGP(FITTED_START, basis=spec_for_bounds(DEFAULT_BOUNDS)),
            hyperparameters=[FITTED_START, BOX_CORNER],
            fast_vs_exact=[FAST_VS_EXACT, None],
        )
    for i, (t, d) in enumerate(duplicate_inputs(world, rng), start=1):
        pair.observe(0, t, d, outcome(world, rng, 0, t, d))
        if i % 330 == 0:
            pair.checkpoint(rng)
    assert pair.n_checkpoints == 2
    print(case, pair.summary())


# -- outcomes all 0 or all 1 ----------------------------------------------------------------------


def constant_trials(scenario, rng, n):
    """``n`` inputs, every third one the same."""
    first = uniform_trial(scenario, rng)
    return first, [first if i % 3 == 0 else uniform_trial(scenario, rng) for i in range(1, n + 1)]


def test_constant_outcomes_gaussian(world):
    """600 trials (a third on one input) at one position: replicate 0 sees only failures,
    replicate 1 only successes (paper preset); checked at 300 and 600."""
    rng = np.random.default_rng(2)
    pair = paper_pair(world, hyperparameters=[PAPER_HYPERPARAMETERS] * 2)
    first, trials = constant_trials(world, rng, 600)
    for i, (t, d) in enumerate(trials, start=1):
        pair.observe(1, t, d, np.array([0.0, 1.0]))
        if i % 300 == 0:
            pair.checkpoint(rng)
    mean, var = on_grid(pair.exact, [first[0]], pair.grid)
    g = int(np.argmin(np.abs(pair.grid - first[1])))
    # noise 2 and prior mean 0: the mean at the repeated input approaches the outcome
    assert abs(mean[0, 1, 0, g]) < 0.05 and abs(mean[1, 1, 0, g] - 1.0) < 0.05
    assert var[:, 1, 0, g].max() < 0.02
    print(pair.summary())


@pytest.mark.parametrize("engine", ["exact", "fast"])
def test_constant_outcomes_with_refits(world, engine):
    """The fitted preset on 3 days x 100 trials, refitted every day: replicate 0 sees only
    failures, replicate 1 only successes.

    The fits go to the box's edges (outputscales and noise at their lower bounds, the mean at the
    outcome); the posterior at the fitted hyperparameters stays within 1e-8 of the from-scratch
    solve (the exact engine's dense GP, the fast engine's own weight-space model).
    """
    rng = np.random.default_rng(3)
    learner = LearnerConfig(preset="fitted", engine=engine)
    gp = learner.make_surrogate()
    gp.start(2, world.n_positions, world.time_bounds_h, world.distance_bounds_m)
    times, grid = domain_points(world, n_times=13)
    points = mesh(times, grid)
    worst = 0.0
    for day in (1, 2, 3):
        for _ in range(100):
            t, d = uniform_trial(world, rng)
            gp.observe(np.zeros(2, int), np.full(2, t), np.full(2, d), np.array([0.0, 1.0]), BOTH)
            gp.predict_grid(np.full(2, t), grid)
        assert learner.should_refit(day)
        learner.refit(gp)
        mean, var = on_grid(gp, times, grid)
        assert_sound(f"{engine}, day {day}", mean, var)
        for b, value in enumerate((0.0, 1.0)):
            hp = gp.hyperparameters()[b][0]
            assert DEFAULT_BOUNDS.contains(hp), hp
            assert abs(hp.mean_constant - value) < 1e-3, hp
            x, y = gp.training_data(b, 0)
            if engine == "exact":
                ref_mean, ref_var = DenseGP(hp, x, y).at(points)
            else:
                ref_mean, ref_var = weight_space_posterior(gp, b * world.n_positions, x, y, points)
            worst = max(worst, np.abs(mean[b, 0].ravel() - ref_mean).max())
            worst = max(worst, np.abs(var[b, 0].ravel() - ref_var).max())
            assert worst <= FROM_SCRATCH, f"{engine}, day {day}: {worst:.3g} from scratch"
    print(engine, f"from scratch {worst:.2g}", gp.hyperparameters()[1][0])


@pytest.mark.parametrize("preset", ["paper", "fitted"])
def test_constant_outcomes_bernoulli(world, preset):
    """600 trials (a third on one input) into the probit learner at one position, replicate 0
    only failures, replicate 1 only successes; checked at 300 and 600 against covariance-form
    ADF in NumPy. Latent variances stay in ``[0, prior]``."""
    rng = np.random.default_rng(4)
    gp = make_surrogate(preset, "fast", likelihood="bernoulli")
    gp.start(2, world.n_positions, world.time_bounds_h, world.distance_bounds_m)
    times, grid = domain_points(world, n_times=13)
    points = mesh(times, grid)
    hp = gp.initial_hyperparameters
    prior = hp.time_outputscale + hp.distance_outputscale
    first, trials = constant_trials(world, rng, 600)
    p, n_pos = world.n_positions - 1, world.n_positions
    worst = 0.0
    for i, (t, d) in enumerate(trials, start=1):
        gp.observe(np.full(2, p), np.full(2, t), np.full(2, d), np.array([0.0, 1.0]), BOTH)
        if i % 10 == 1:
            assert_sound(f"bernoulli at trial {i}", *gp.predict_grid(np.full(2, t), grid))
        if i % 300 == 0:
            mean, var = on_grid(gp, times, grid)
            assert_sound(f"bernoulli at n = {i}", mean, var)
            assert float(var.max()) <= prior * (1.0 + 1e-5)  # ADF only ever removes variance
            for b in (0, 1):
                x, y = gp.training_data(b, p)
                ref_mean, ref_var, z_min = adf_reference(gp, b * n_pos + p, x, y, points)
                assert z_min > -40.0  # where the reference's direct moments are accurate
                worst = max(worst, np.abs(mean[b, p].ravel() - ref_mean).max())
                worst = max(worst, np.abs(var[b, p].ravel() - ref_var).max())
            assert worst <= FROM_SCRATCH, f"bernoulli - numpy ADF = {worst:.3g} at n = {i}"
    assert np.all(np.isfinite(gp.log_evidence))
    probability = gp.predict_probability(np.full(2, first[0]), grid)[:, p]
    g = int(np.argmin(np.abs(grid - first[1])))
    assert probability[0, g] < 0.05 and probability[1, g] > 0.95
    print(preset, f"bernoulli - numpy ADF {worst:.2g}")


# -- a day without anyone -------------------------------------------------------------------------


LEARNERS = {
    "paper exact": LearnerConfig(preset="paper", engine="exact"),
    "paper fast": LearnerConfig(preset="paper", engine="fast"),
    "fitted exact": LearnerConfig(preset="fitted", engine="exact"),
    "fitted fast": LearnerConfig(preset="fitted", engine="fast"),
    "bernoulli": LearnerConfig(preset="paper", engine="fast", likelihood="bernoulli"),
}


def posterior_against_scratch(gp, scenario) -> float:
    """Largest difference of every model's grid posterior to its from-scratch solve."""
    times, grid = domain_points(scenario, n_times=9)
    points = mesh(times, grid)
    worst = 0.0
    for b in range(gp.n_replicates):
        parts = [gp.predict_grid(np.full(gp.n_replicates, t), grid) for t in times]
        mean = np.stack([m[b] for m, _ in parts], axis=1)
        var = np.stack([v[b] for _, v in parts], axis=1)
        assert_sound(f"{type(gp).__name__}, replicate {b}", mean, var)
        for p in range(gp.n_positions):
            x, y = gp.training_data(b, p)
            k = b * gp.n_positions + p
            if isinstance(gp, BernoulliHilbertGP):
                ref_mean, ref_var, _ = adf_reference(gp, k, x, y, points)
            elif isinstance(gp, HilbertGP):
                ref_mean, ref_var = weight_space_posterior(gp, k, x, y, points)
            else:
                ref_mean, ref_var = DenseGP(gp.hyperparameters()[b][p], x, y).at(points)
            worst = max(worst, np.abs(mean[p].ravel() - ref_mean).max())
            worst = max(worst, np.abs(var[p].ravel() - ref_var).max())
    return worst


@pytest.mark.parametrize("name", sorted(LEARNERS))
def test_an_empty_day_then_learning_goes_on(world, name):
    """Days of 0, 60, 0, 60 trials (B = 2, the second replicate also idle on day 2), with each
    day's refit: an empty day changes nothing but the refit of unchanged data, and the posterior
    stays within 1e-8 of the from-scratch solve every day."""
    learner = LEARNERS[name]
    gp = learner.make_surrogate()
    gp.start(2, world.n_positions, world.time_bounds_h, world.distance_bounds_m)
    rng = np.random.default_rng(5)
    grid = DistanceGrid(tuple(world.distance_bounds_m)).distances
    probe = np.full(2, world.time_bounds_h[0] + 1.0)
    before = gp.predict_grid(probe, grid)
    for day, n in enumerate([0, 60, 0, 60], start=1):
        for _ in range(n):
            position = rng.integers(0, world.n_positions, 2)
            t = rng.uniform(*world.time_bounds_h, 2)
            d = rng.uniform(*world.distance_bounds_m, 2)
            y = (rng.random(2) < world.probability(position, t, d)).astype(float)
            active = np.array([True, day != 2])
            gp.observe(position, t, d, y, active)
            gp.predict_grid(t, grid)
        counts = gp.n_observations.copy()
        hps = gp.hyperparameters()
        if learner.should_refit(day):
            learner.refit(gp)
        np.testing.assert_array_equal(gp.n_observations, counts)
        for row in gp.hyperparameters():
            for hp in row:
                assert all(np.isfinite(dataclasses.astuple(hp)))
        if n == 0 and (day == 1 or learner.preset == "paper"):
            # nothing to learn from (day 1: no model has data) or nothing to refit: unchanged
            assert gp.hyperparameters() == hps
            after = gp.predict_grid(probe, grid)
            np.testing.assert_array_equal(after[0], before[0])
            np.testing.assert_array_equal(after[1], before[1])
        before = gp.predict_grid(probe, grid)
        worst = posterior_against_scratch(gp, world)
        assert worst <= FROM_SCRATCH, f"{name}, day {day}: {worst:.3g} from the from-scratch solve"
        print(name, day, f"from scratch {worst:.2g}", gp.hyperparameters()[0][0])
    assert gp.n_observations[0].sum() == 120 and gp.n_observations[1].sum() == 60


def low_rate_world(scenario: Scenario, per_day: float) -> Scenario:
    """``scenario`` with its arrival rates scaled to ``per_day`` expected arrivals a day."""
    arrivals = scenario.arrivals
    factor = per_day / arrivals.expected_arrivals(*scenario.time_bounds_h)
    rates = tuple(r * factor for r in arrivals.rates)
    return dataclasses.replace(scenario, arrivals=dataclasses.replace(arrivals, rates=rates))


def seed_with_an_empty_day(scenario, config) -> tuple[int, int]:
    """A seed whose replicate 0 meets no one on some day (not the first or last) while
    replicate 1 meets someone that day; returns ``(seed, day)``."""
    for seed in range(200):
        config_s = dataclasses.replace(config, seed=seed)
        counts = []
        for r in (0, 1):
            world, _ = replicate_generators(seed, "paper-mixed", r)
            counts.append(
                [day_arrivals(scenario, config_s, world).step.size for _ in range(config.n_days)]
            )
        for day in range(2, config.n_days):
            if counts[0][day - 1] == 0 and counts[1][day - 1] > 0 and counts[0][0] > 0:
                return seed, day
    raise AssertionError("no seed in 0..199 gives replicate 0 an empty day")


@pytest.mark.parametrize(
    "label",
    [
        "paper-mixed:engine=exact",
        "paper-mixed",
        "paper-mixed:preset=fitted,min_trials_to_fit=2",
        "paper-mixed:likelihood=bernoulli",
    ],
)
def test_a_simulated_replicate_meets_no_one_for_a_day(world, label):
    """``simulate`` on a world of ~3 people a day: replicate 0 sees no one on one day (alone, the
    whole batch has an empty day; beside replicate 1, only it is idle), then learns on; every
    day's posterior stays within 1e-8 of the from-scratch solve, and replicate 0's log is the
    same in both runs."""
    scenario = low_rate_world(world, per_day=3.0)
    config = SimulationConfig(n_days=5)
    seed, empty_day = seed_with_an_empty_day(scenario, config)
    config = dataclasses.replace(config, seed=seed)
    logs = {}
    for replicates in ([0], [0, 1]):
        strategy = strategy_from_label(label)
        worst, end_day = [], strategy.end_day

        def checked_end_day(day, strategy=strategy, end_day=end_day, worst=worst):
            end_day(day)
            worst.append(posterior_against_scratch(strategy.surrogate_, scenario))

        strategy.end_day = checked_end_day
        log = simulate(scenario, strategy, config, replicates=replicates)
        assert len(worst) == config.n_days and max(worst) <= FROM_SCRATCH, worst
        print(label, replicates, f"empty day {empty_day}, from scratch {max(worst):.2g}")
        mine = log[log["replicate"] == 0]
        assert empty_day not in set(mine["day"]), "the empty day has trials"
        assert (mine["day"] > empty_day).any(), "no trial after the empty day"
        seen = mine.groupby("position").size()
        counts = strategy.surrogate_.n_observations[0]
        assert counts.tolist() == [int(seen.get(p + 1, 0)) for p in range(world.n_positions)]
        logs[len(replicates)] = mine.drop(columns="replicate").reset_index(drop=True)
    for column in ("time_h", "position", "distance_m", "success"):
        np.testing.assert_array_equal(logs[1][column], logs[2][column])


def test_no_warning_filter_hides_a_numerical_warning():
    """The module runs with warnings as errors: a jitter repair would fail it, not pass quietly."""
    gp = ExactIncrementalGP(dataclasses.replace(PAPER_HYPERPARAMETERS, noise_variance=0.0))
    gp.start(1, 1, (0.0, 1.0), (0.0, 1.0))
    args = (np.array([0]), np.array([0.5]), np.array([0.5]), np.array([1.0]), ONE)
    gp.observe(*args)
    with pytest.raises(RuntimeWarning, match="jitter"):
        gp.observe(*args)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gp.observe(*args)
