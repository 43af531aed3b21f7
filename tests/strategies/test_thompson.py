"""Thompson sampling against closed forms and BoTorch's MaxPosteriorSampling.

Frequencies use ``n = 20000`` draws with fixed seeds and pass within 4 binomial standard
deviations (of one proportion, or of the difference of two independent proportions).
"""

import functools
import re

import numpy as np
import pandas as pd
import pytest
import torch
from botorch.generation.sampling import MaxPosteriorSampling
from botorch.models.model import Model
from botorch.posteriors.gpytorch import GPyTorchPosterior
from gpytorch.distributions import MultivariateNormal
from scipy.stats import chisquare, norm

from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies.registry import parse_label, strategy_from_label
from engage.strategies.thompson import (
    MC_CHUNK,
    PROPENSITY_HITS,
    ThompsonStrategy,
    argmax_counts,
    robust_cholesky,
)
from engage.surrogates import LearnerConfig
from engage.surrogates.exact import ExactIncrementalGP
from engage.system.errors import ConfigError
from engage.world.scenario_file import load_scenario

N = 20000
P_BEST = norm.cdf((0.5 - 0.4) / np.sqrt(0.1**2 + 0.2**2))  # P(N(.5, .1^2) > N(.4, .2^2))


def _uniforms(strategy, seed, n=N):
    return np.random.default_rng(seed).random((n, strategy.n_uniforms))


def _within(count, n, p, sigmas=4.0):
    return abs(count / n - p) <= sigmas * np.sqrt(p * (1 - p) / n)


def test_two_distances_chosen_with_their_probability_of_being_best(paper_world, make_stub):
    mean = np.array([[0.5, 0.4], [-100.0, -100.0], [-100.0, -100.0]])
    var = np.array([[0.1**2, 0.2**2], [1e-4, 1e-4], [1e-4, 1e-4]])
    strategy = ThompsonStrategy(make_stub(mean, var=var), n_grid=2)
    strategy.start(paper_world, N)
    u = _uniforms(strategy, 11)
    position = strategy.choose_position(np.zeros(N), u)
    assert (position.value == 0).all()
    distance = strategy.choose_distance(position.value, np.zeros(N), u)
    assert _within((distance.value == 0.0).sum(), N, P_BEST)
    assert np.isnan(distance.probability).all() and (distance.branch == "thompson").all()
    assert np.isnan(position.probability).all() and (position.branch == "thompson").all()


def test_two_positions_chosen_with_their_probability_of_being_best(paper_world, make_stub):
    # Each position's two grid values are perfectly correlated (a singular covariance).
    mean = np.array([[0.5, 0.5], [0.4, 0.4], [-100.0, -100.0]])
    cov = np.array([0.1**2 * np.ones((2, 2)), 0.2**2 * np.ones((2, 2)), 1e-4 * np.eye(2)])
    strategy = ThompsonStrategy(make_stub(mean, cov=cov), n_grid=2)
    strategy.start(paper_world, N)
    position = strategy.choose_position(np.zeros(N), _uniforms(strategy, 12))
    assert _within((position.value == 0).sum(), N, P_BEST)
    assert (position.value != 2).all()


class _FixedPosterior(Model):
    """A BoTorch model whose posterior on candidate ``i`` (column 0 of X) is a fixed MVN."""

    def __init__(self, mean, cov):
        super().__init__()
        self.mean, self.cov = torch.as_tensor(mean), torch.as_tensor(cov)

    @property
    def num_outputs(self):
        return 1

    def posterior(self, X, output_indices=None, observation_noise=False, posterior_transform=None):
        i = X[..., 0].long()
        return GPyTorchPosterior(MultivariateNormal(self.mean[i], self.cov[i][..., i]))


def _correlated_stub_arrays():
    grid = np.linspace(0.0, 5.0, 4)
    rbf = np.exp(-((grid[:, None] - grid[None, :]) ** 2) / 8.0)
    mean = np.array([[0.5, 0.55, 0.5, 0.4], [0.45, 0.5, 0.6, 0.5], [0.3, 0.3, 0.3, 0.7]])
    cov = np.stack([s * rbf + 1e-3 * np.eye(4) for s in (0.01, 0.02, 0.05)])
    return mean, cov


def test_choice_frequencies_agree_with_botorch_max_posterior_sampling(paper_world, make_stub):
    mean, cov = _correlated_stub_arrays()
    n_pos, n_grid = mean.shape
    strategy = ThompsonStrategy(make_stub(mean, cov=cov), n_grid=n_grid)
    strategy.start(paper_world, N)
    u = _uniforms(strategy, 13)
    position = strategy.choose_position(np.zeros(N), u).value
    distance = strategy.choose_distance(position, np.zeros(N), u).value
    ours = np.bincount(position * n_grid + np.rint(distance / (5.0 / 3)).astype(int), minlength=12)

    # BoTorch: MaxPosteriorSampling over the P x G candidates, block-diagonal joint posterior.
    joint = np.zeros((12, 12))
    for p in range(n_pos):
        joint[p * n_grid : (p + 1) * n_grid, p * n_grid : (p + 1) * n_grid] = cov[p]
    model = _FixedPosterior(mean.reshape(-1), joint)
    candidates = torch.stack([torch.arange(12.0), torch.zeros(12)], -1).double()
    with torch.random.fork_rng():
        torch.manual_seed(0)
        chosen = MaxPosteriorSampling(model)(candidates, num_samples=N)
    theirs = np.bincount(chosen[:, 0].long().numpy(), minlength=12)

    assert (ours > 200).sum() >= 4, "the stub should spread the choices over several cells"
    pooled = (ours + theirs) / (2 * N)
    tolerance = 4 * np.sqrt(pooled * (1 - pooled) * 2 / N) + 1e-12
    assert np.all(np.abs(ours - theirs) / N <= tolerance), (ours, theirs)


def test_draws_have_the_posterior_moments(paper_world, make_stub):
    mean, cov = _correlated_stub_arrays()
    strategy = ThompsonStrategy(make_stub(mean, cov=cov), n_grid=4)
    strategy.start(paper_world, N)
    f = strategy.sample_grid(np.zeros(N), _uniforms(strategy, 14))
    sd = np.sqrt(np.diagonal(cov, axis1=-2, axis2=-1))
    assert np.all(np.abs(f.mean(0) - mean) <= 4 * sd / np.sqrt(N))
    for p in range(3):
        np.testing.assert_allclose(np.cov(f[:, p].T), cov[p], atol=5 * cov[p].max() / np.sqrt(N))


def test_n_uniforms_and_reproducibility(paper_world, make_stub):
    mean, cov = _correlated_stub_arrays()
    strategy = ThompsonStrategy(make_stub(mean, cov=cov), n_grid=4)
    with pytest.raises(RuntimeError, match="start"):
        _ = strategy.n_uniforms
    strategy.start(paper_world, 30)
    assert strategy.n_uniforms == 4 + 3 * 4
    u = _uniforms(strategy, 15, n=30)
    a = strategy.choose_position(np.zeros(30), u).value
    np.testing.assert_array_equal(a, strategy.choose_position(np.zeros(30), u.copy()).value)
    with pytest.raises(ValueError, match="n_uniforms"):
        strategy.choose_position(np.zeros(30), u[:, :10])
    # Uniforms of exactly 0 (possible from Generator.random) give finite draws.
    assert np.isfinite(strategy.sample_grid(np.zeros(30), np.zeros_like(u))).all()


def test_robust_cholesky():
    rng = np.random.default_rng(16)
    a = rng.normal(size=(5, 4, 4))
    spd = a @ a.transpose(0, 2, 1) + np.eye(4)
    scale = np.diagonal(spd, axis1=1, axis2=2).mean(-1)[:, None, None]
    expected = np.linalg.cholesky(spd + 1e-10 * scale * np.eye(4))
    np.testing.assert_allclose(robust_cholesky(spd), expected, rtol=1e-12, atol=1e-14)

    grid = np.linspace(0, 5, 51)
    rbf = 0.5 * np.exp(-0.5 * (grid[:, None] - grid[None, :]) ** 2)  # numerically singular
    odd = np.diag([1.0, 1.0, -1e-3])  # not PSD: eigen-fallback
    for cov, tol in ((rbf, 1e-6), (np.zeros((3, 3)), 1e-12), (odd, 1e-3 + 1e-6)):
        root = robust_cholesky(cov)
        assert np.isfinite(root).all()
        np.testing.assert_allclose(root @ root.T, cov, atol=tol * max(np.abs(cov).max(), 1.0))


def test_simulation_with_the_exact_gp_is_reproducible(paper_world):
    config = SimulationConfig(n_days=1, n_replicates=2, seed=7)
    runs = [
        simulate(paper_world, ThompsonStrategy(ExactIncrementalGP(), n_grid=26), config)
        for _ in "ab"
    ]
    assert runs[0].equals(runs[1])
    log = runs[0]
    assert log["position_prob"].isna().all() and log["distance_density"].isna().all()
    assert np.isin(log["distance_m"], np.linspace(0, 5, 26)).all()
    assert log["position"].nunique() > 1, "Thompson sampling explores the positions"


def test_weight_space_draws_match_grid_draws(paper_world):
    """The fast engine's weight-space draw and a G x G Cholesky draw pick alike (4 sigma)."""
    from engage.surrogates import make_surrogate

    gp = make_surrogate("paper", "fast")
    gp.start(1, 3, paper_world.time_bounds_h, paper_world.distance_bounds_m)
    rng = np.random.default_rng(1)
    for _ in range(200):
        t = rng.uniform(0, 12, 1)
        gp.observe(
            rng.integers(0, 3, 1),
            t,
            rng.uniform(0, 5, 1),
            (rng.random(1) < 0.4) * 1.0,
            np.ones(1, bool),
        )

    class GridOnly:  # the same surrogate, without its weight-space sampler
        def __init__(self, inner):
            self.inner = inner

        def __getattr__(self, name):
            if name in ("sample_grid", "n_features") or name.startswith("__"):
                raise AttributeError(name)
            return getattr(self.__dict__["inner"], name)

    n = 4000
    counts = {}
    for label, surrogate in (("weights", gp), ("grid", GridOnly(gp))):
        strategy = ThompsonStrategy(gp, n_grid=11)
        strategy.start(paper_world, 1)
        strategy.surrogate_ = surrogate  # keep the trained state (start restarts a copy)
        u = np.random.default_rng(7).random((n, strategy.n_uniforms))
        chosen = [
            int(strategy.choose_position(np.array([3.9]), u[i : i + 1]).value[0]) for i in range(n)
        ]
        counts[label] = np.bincount(chosen, minlength=3) / n
    p = 0.5 * (counts["weights"] + counts["grid"])
    sigma = np.sqrt(2 * p * (1 - p) / n) + 1e-12
    assert np.all(np.abs(counts["weights"] - counts["grid"]) < 4 * sigma)
    assert counts["weights"].max() < 0.99  # the test is not trivial: choices do vary


# -- Monte Carlo propensities and laws ---------------------------------------------------------

LAW_DRAWS = 2**18  # the reference law: relative error sqrt((1 - p) / (2^18 p)) <= 5% for p >= .0016


def _stub_strategy(make_stub, n_rows, **options):
    mean, cov = _correlated_stub_arrays()
    strategy = ThompsonStrategy(make_stub(mean, cov=cov), n_grid=4, **options)
    strategy.start(load_scenario("paper"), n_rows)
    return strategy


@functools.cache
def _reference_counts(make_stub):
    """:func:`argmax_counts` of 2^18 draws of the stub's posterior (``P x P x G``)."""
    return _stub_strategy(make_stub, 1, law_draws=LAW_DRAWS).law_counts(np.zeros(1))[0]


def _reference_law(make_stub):
    """P(k) (``P``) and P(k, g) (``P x G``) of the stub's posterior, from 2^18 draws."""
    counts = _reference_counts(make_stub)
    return counts[:, 0].sum(1) / LAW_DRAWS, np.stack([counts[k, k] for k in range(3)]) / LAW_DRAWS


def _chisquare_pvalue(observed, expected):
    """Pearson's test, cells with an expected count below 5 pooled into one."""
    small = expected < 5
    obs = np.append(observed[~small], observed[small].sum())
    exp = np.append(expected[~small], expected[small].sum())
    keep = exp > 0
    exp = exp[keep] * obs[keep].sum() / exp[keep].sum()
    return chisquare(obs[keep], exp).pvalue


def test_choices_follow_the_stated_laws_chi_square(make_stub):
    """20000 decisions against the laws' P(k) and P(k, g) (p > 0.001, fixed seed)."""
    strategy = _stub_strategy(make_stub, N)
    u = _uniforms(strategy, 21)
    position = strategy.choose_position(np.zeros(N), u).value
    distance = strategy.choose_distance(position, np.zeros(N), u).value
    cell = position * 4 + np.rint(distance / (5.0 / 3)).astype(int)
    p_position, p_joint = _reference_law(make_stub)
    assert _chisquare_pvalue(np.bincount(position, minlength=3), N * p_position) > 1e-3
    assert _chisquare_pvalue(np.bincount(cell, minlength=12), N * p_joint.ravel()) > 1e-3
    # The law's own P(g | k) is the joint's row, renormalised.
    law = _stub_strategy(make_stub, 3, law_draws=LAW_DRAWS)
    masses = law.distance_law(np.arange(3), np.zeros(3)).atom_mass
    np.testing.assert_allclose(masses, p_joint / p_joint.sum(1, keepdims=True), atol=1e-12)


def _relative_se(p, draws):
    """``sqrt((1 - p) / (S p))`` with ``S`` the draws the stopping rule needs for ``p``."""
    used = np.minimum(draws, np.ceil(PROPENSITY_HITS / p / MC_CHUNK) * MC_CHUNK)
    return np.sqrt((1 - p) / (used * p))


def test_logged_propensities_estimate_the_law_within_the_stated_error(make_stub):
    n, s_max = 150, 2**13
    strategy = _stub_strategy(make_stub, n, propensity_draws=s_max)
    assert strategy.n_uniforms == 4 + 3 * 4 + 1
    u = _uniforms(strategy, 22, n=n)
    position = strategy.choose_position(np.zeros(n), u)
    distance = strategy.choose_distance(position.value, np.zeros(n), u)
    g = np.rint(distance.value / (5.0 / 3)).astype(int)
    p_position, p_joint = _reference_law(make_stub)
    k = position.value

    p = p_position[k]
    se = np.hypot(_relative_se(p, s_max), np.sqrt((1 - p) / (LAW_DRAWS * p)))
    z = (position.probability / p - 1) / se
    q = p_joint[k, g] / p  # P(g | k)
    se_q = np.hypot(_relative_se(p_joint[k, g], s_max), np.sqrt(1 / (LAW_DRAWS * p_joint[k, g])))
    z_q = (distance.probability / q - 1) / se_q
    for scores in (z, z_q):
        assert np.mean(np.abs(scores) <= 4) >= 0.99, scores
        assert abs(scores.mean()) <= 4 / np.sqrt(n)  # no bias beyond the stated error
    assert (_relative_se(p, s_max) <= 0.05 + 1e-12).all()  # 400 hits: 5% or better

    # A fresh strategy (no cache) logs the same values: they are functions of u and the model.
    again = _stub_strategy(make_stub, n, propensity_draws=s_max)
    np.testing.assert_array_equal(again.choose_position(np.zeros(n), u).probability,
                                  position.probability)  # fmt: skip
    np.testing.assert_array_equal(again.choose_distance(k, np.zeros(n), u).probability,
                                  distance.probability)  # fmt: skip


def test_an_arrival_that_kept_another_position_gets_the_law_given_its_own_draw(make_stub):
    """The distance at a position the arrival's own draw did not pick: P(g | best != k)."""
    n, s_max = 100, 2**13
    strategy = _stub_strategy(make_stub, n, propensity_draws=s_max)
    u = _uniforms(strategy, 23, n=n)
    kept = (strategy.choose_position(np.zeros(n), u).value + 1) % 3
    distance = strategy.choose_distance(kept, np.zeros(n), u)
    g = np.rint(distance.value / (5.0 / 3)).astype(int)
    counts = _reference_counts(make_stub)
    # Draws whose best position is not k, by their best point at k (n x G).
    not_k = np.stack([counts[np.arange(3) != k, k].sum(0) for k in kept])
    x = not_k[np.arange(n), g] / LAW_DRAWS  # P(best != k, best point at k = g)
    q = x / (not_k.sum(1) / LAW_DRAWS)
    se = np.hypot(_relative_se(x, s_max), np.sqrt(1 / (LAW_DRAWS * x)))
    assert np.mean(np.abs(distance.probability / q - 1) <= 4 * se) >= 0.99


def test_argmax_counts_against_a_loop():
    rng = np.random.default_rng(28)
    mean, root, z = rng.normal(size=(3, 5)), rng.normal(size=(3, 5, 4)), rng.normal(size=(50, 3, 4))
    expected = np.zeros((3, 3, 5), dtype=int)
    for s in range(50):
        f = mean + np.einsum("pgr,pr->pg", root, z[s])
        for k in range(3):
            expected[np.argmax(f.max(1)), k, np.argmax(f[k])] += 1
    np.testing.assert_array_equal(argmax_counts(mean, root, z), expected)


def test_an_action_seldom_drawn_within_the_budget_is_never_logged_as_zero(paper_world, make_stub):
    # Position 1 wins with probability ~1.3e-3 (N(0, 1) against N(3, 0.01) at position 0).
    mean = np.array([[3.0, 3.0], [0.0, 0.0], [-100.0, -100.0]])
    cov = np.array([1e-2 * np.ones((2, 2)), np.ones((2, 2)), 1e-4 * np.eye(2)])
    plain = ThompsonStrategy(make_stub(mean, cov=cov), n_grid=2)
    plain.start(paper_world, N)
    u = _uniforms(plain, 24)
    rare = u[plain.choose_position(np.zeros(N), u).value == 1]
    assert 5 <= len(rare) <= 60
    strategy = ThompsonStrategy(make_stub(mean, cov=cov), n_grid=2, propensity_draws=256)
    strategy.start(paper_world, len(rare))
    u = np.column_stack([rare, np.random.default_rng(25).random(len(rare))])
    position = strategy.choose_position(np.zeros(len(rare)), u)
    distance = strategy.choose_distance(position.value, np.zeros(len(rare)), u)
    assert (position.value == 1).all()  # the same decisions with the extra column
    # the own draw counts: never 0, at least 1 / (S_max + 1), and small where the action is rare
    assert (position.probability >= 1 / 257).all() and (position.probability < 0.02).all()
    assert (position.probability == 1 / 257).any()
    assert ((distance.probability > 0) & (distance.probability <= 1)).all()


def test_laws_are_deterministic_normalised_and_fall_back_to_the_marginal(paper_world, make_stub):
    mean = np.array([[0.5, 0.4, 0.3], [0.45, 0.5, 0.2], [-100.0, -100.0, -99.0]])
    var = np.array([[0.01, 0.02, 0.01], [0.02, 0.02, 0.02], [1e-4, 1e-4, 1e-4]])
    laws = []
    for seed in (0, 0, 1):
        strategy = ThompsonStrategy(make_stub(mean, var=var), n_grid=3, law_seed=seed)
        strategy.start(paper_world, 2)
        laws.append((strategy.position_law(np.zeros(2)),
                     strategy.distance_law(np.array([0, 2]), np.zeros(2))))  # fmt: skip
    (p, d), (p_again, d_again), (p_other, _) = laws
    np.testing.assert_array_equal(p, p_again)
    np.testing.assert_array_equal(d.atom_mass, d_again.atom_mass)
    assert not np.array_equal(p, p_other) and np.allclose(p, p_other, atol=0.05)
    np.testing.assert_allclose(p.sum(1), 1.0)
    assert p[0, 2] == 0.0 and np.array_equal(p[0], p[1])  # replicates share the normals
    np.testing.assert_allclose(d.atom_mass.sum(1), 1.0)
    np.testing.assert_array_equal(d.atom_value, np.tile([0.0, 2.5, 5.0], (2, 1)))
    # Position 2 is never best: its law is the marginal best point there (the last, surely).
    np.testing.assert_array_equal(d.atom_mass[1], [0.0, 0.0, 1.0])
    assert d.mass_at(np.array([0.0, 5.0]))[1] == 1.0


def _propensity_log(paper_world, replicates=None, seed=5):
    strategy = ThompsonStrategy(learner=LearnerConfig(preset="paper"), n_grid=6,
                                propensity_draws=512)  # fmt: skip
    config = SimulationConfig(n_days=2, n_replicates=3, seed=seed)
    return simulate(paper_world, strategy, config, replicates=replicates)


def test_simulated_propensities_are_finite_and_independent_of_batching(paper_world):
    log = _propensity_log(paper_world)
    for column in ("position_prob", "distance_density"):
        assert ((log[column] > 0) & (log[column] <= 1)).all(), column
    assert (log["distance_branch"] == "thompson").all()
    one = _propensity_log(paper_world, replicates=[1])
    pd.testing.assert_frame_equal(one, log[log["replicate"] == 1].reset_index(drop=True))


def test_simulated_propensities_are_reproducible(paper_world):
    runs = [_propensity_log(paper_world, replicates=[2], seed=6) for _ in "ab"]
    pd.testing.assert_frame_equal(runs[0], runs[1])


def test_a_learner_with_monte_carlo_caches_survives_a_snapshot(paper_world):
    from engage.robot.codec import decode, encode

    strategy = ThompsonStrategy(ExactIncrementalGP(), n_grid=11, propensity_draws=512)
    strategy.start(paper_world, 1)
    u = np.random.default_rng(26).random((1, strategy.n_uniforms))
    position = strategy.choose_position(np.array([9.0]), u)
    tree, arrays = encode(strategy, {"scenario": paper_world})
    back = decode(tree, arrays, {"scenario": paper_world})
    first = strategy.choose_distance(position.value, np.array([9.0]), u)
    second = back.choose_distance(position.value, np.array([9.0]), u)
    assert first.probability == second.probability and np.isfinite(first.probability).all()


@pytest.mark.parametrize(
    ("label", "key", "value"),
    [
        ("thompson:propensity_draws=2048", "propensity_draws", 2048),
        ("thompson:law_draws=1000", "law_draws", 1000),
        ("thompson:law_seed=3", "law_seed", 3),
    ],
)
def test_label_round_trip(label, key, value):
    parsed = parse_label(label)
    assert parsed.format() == label
    strategy = parsed.build()
    assert getattr(strategy, key) == value and type(getattr(strategy, key)) is int


@pytest.mark.parametrize(
    ("label", "message"),
    [
        ("thompson:propensity_draws=-1", "propensity_draws = -1: must be an integer >= 0"),
        ("thompson:propensity_draws=1.5", "propensity_draws = '1.5' is not an integer"),
        ("thompson:law_draws=0", "law_draws = 0: must be an integer >= 1"),
        ("thompson:law_seed=-2", "law_seed = -2: must be an integer >= 0"),
    ],
)
def test_label_errors_name_the_key(label, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        strategy_from_label(label)
    with pytest.raises(ConfigError, match="propensity_draws = True"):
        ThompsonStrategy(propensity_draws=True)


def test_propensity_draws_zero_is_the_default_and_changes_nothing(paper_world, make_stub):
    mean, cov = _correlated_stub_arrays()
    plain = ThompsonStrategy(make_stub(mean, cov=cov), n_grid=4)
    plain.start(paper_world, 50)
    assert plain.propensity_draws == 0 and plain.n_uniforms == 16
    with_mc = ThompsonStrategy(make_stub(mean, cov=cov), n_grid=4, propensity_draws=300)
    with_mc.start(paper_world, 50)
    u = _uniforms(with_mc, 27, n=50)
    a = plain.choose_position(np.zeros(50), u[:, :16])
    b = with_mc.choose_position(np.zeros(50), u)
    np.testing.assert_array_equal(a.value, b.value)
    assert np.isnan(a.probability).all() and np.isfinite(b.probability).all()
    with pytest.raises(ValueError, match="n_uniforms = 17"):
        with_mc.choose_position(np.zeros(50), u[:, :16])
