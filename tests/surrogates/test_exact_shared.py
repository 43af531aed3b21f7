"""Tests of engage.surrogates.exact.shared: one GP across positions, against independent answers."""

from __future__ import annotations

import warnings

import gpytorch
import numpy as np
import pytest
import torch
from botorch.acquisition.analytic import UpperConfidenceBound
from dense_gp import DISTANCE_BOUNDS, FITTED, GRID, TIME_BOUNDS
from gpytorch.kernels import IndexKernel, RBFKernel, ScaleKernel

from engage.surrogates.botorch_model import SurrogateModel
from engage.surrogates.exact import ExactIncrementalGP, NumericalWarning, SharedPositionGP
from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS, GPHyperparameters
from engage.surrogates.reference import exact_settings
from engage.system.errors import ConfigError


# -- independent answers -------------------------------------------------------------------
def numpy_kernel(hp: GPHyperparameters, rho: float, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``[s_t k_t + s_d k_d] (rho + (1 - rho) [p = p'])`` for rows ``(p, t, d)``, written out."""
    dt = a[:, None, 1] - b[None, :, 1]
    dd = a[:, None, 2] - b[None, :, 2]
    additive = hp.time_outputscale * np.exp(
        -(dt**2) / (2 * hp.time_lengthscale_h**2)
    ) + hp.distance_outputscale * np.exp(-(dd**2) / (2 * hp.distance_lengthscale_m**2))
    same = a[:, None, 0] == b[None, :, 0]
    return additive * (rho + (1 - rho) * same)


def numpy_posterior(
    hp: GPHyperparameters, rho: float, x: np.ndarray, y: np.ndarray, x_test: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Dense solve: mean = c + K* Ky^-1 (y - c), cov = K** - K* Ky^-1 K*^T (prior if no data)."""
    prior = numpy_kernel(hp, rho, x_test, x_test)
    if len(x) == 0:
        return np.full(len(x_test), hp.mean_constant), prior
    ky = numpy_kernel(hp, rho, x, x) + hp.noise_variance * np.eye(len(x))
    ks = numpy_kernel(hp, rho, x_test, x)
    mean = hp.mean_constant + ks @ np.linalg.solve(ky, y - hp.mean_constant)
    return mean, prior - ks @ np.linalg.solve(ky, ks.T)


def at_position(p: int, time_h: float | np.ndarray, distance_m: np.ndarray) -> np.ndarray:
    """Rows ``(p, t, d)`` for the distances ``distance_m``."""
    distance_m = np.asarray(distance_m, dtype=float)
    return np.column_stack(
        [np.full(distance_m.size, p), np.broadcast_to(time_h, distance_m.shape), distance_m]
    )


def random_trials(rng: np.random.Generator, n_rep: int, n_pos: int) -> tuple[np.ndarray, ...]:
    """One step of trials: positions, times, distances, 0/1 outcomes, and an active mask."""
    return (
        rng.integers(0, n_pos, n_rep),
        rng.uniform(*TIME_BOUNDS, n_rep),
        rng.uniform(*DISTANCE_BOUNDS, n_rep),
        rng.integers(0, 2, n_rep).astype(float),
        rng.random(n_rep) < 0.85,
    )


def started(
    hp: GPHyperparameters = PAPER_HYPERPARAMETERS,
    rho: float = 0.5,
    n_rep: int = 2,
    n_pos: int = 3,
    **kwargs: object,
) -> SharedPositionGP:
    gp = SharedPositionGP(hp, position_correlation=rho, **kwargs)
    gp.start(n_rep, n_pos, TIME_BOUNDS, DISTANCE_BOUNDS)
    return gp


def fill(gp, rng: np.random.Generator, steps: int) -> None:
    for _ in range(steps):
        gp.observe(*random_trials(rng, gp.n_replicates, gp.n_positions))


# -- the incremental engine against a dense solve -------------------------------------------
@pytest.mark.parametrize(("hp", "rho"), [(PAPER_HYPERPARAMETERS, 0.3), (FITTED, 0.8)])
def test_incremental_updates_match_a_dense_solve(hp, rho):
    """Trials over all positions (past the buffer growths at 64 and 128), predictions between."""
    rng = np.random.default_rng(1)
    n_rep, n_pos = 2, 3
    gp = started(hp, rho, n_rep, n_pos, max_cached_grids=2)
    data = [[] for _ in range(n_rep)]  # rows (p, t, d, y)
    other_grid = np.linspace(0.5, 4.5, 9)
    for step in range(190):
        pos, t, d, y, act = random_trials(rng, n_rep, n_pos)
        gp.observe(pos, t, d, y, act)
        for b in np.flatnonzero(act):
            data[b].append((pos[b], t[b], d[b], y[b]))
        if step % 37 not in (0, 36):
            continue
        grid = GRID if step % 2 else other_grid  # caches built mid-stream, then kept up
        times = rng.uniform(*TIME_BOUNDS, n_rep)
        mean, var = gp.predict_grid(times, grid)
        jmean, jcov = gp.joint_grid(times, grid)
        points = rng.uniform((0.0, 0.0), (12.0, 5.0), (n_rep, n_pos, 4, 2))
        pmean, pvar = gp.predict_points(points)
        qmean, qcov = gp.joint_points(points)
        for b in range(n_rep):
            rows = np.array(data[b]).reshape(-1, 4)
            x, y_b = rows[:, :3], rows[:, 3]
            for p in range(n_pos):
                ref_mean, ref_cov = numpy_posterior(hp, rho, x, y_b, at_position(p, times[b], grid))
                np.testing.assert_allclose(mean[b, p], ref_mean, atol=1e-8)
                np.testing.assert_allclose(var[b, p], np.diag(ref_cov), atol=1e-8)
                np.testing.assert_allclose(jmean[b, p], ref_mean, atol=1e-8)
                np.testing.assert_allclose(jcov[b, p], ref_cov, atol=1e-8)
                test = np.column_stack([np.full(4, p), points[b, p]])
                ref_mean, ref_cov = numpy_posterior(hp, rho, x, y_b, test)
                np.testing.assert_allclose(pmean[b, p], ref_mean, atol=1e-8)
                np.testing.assert_allclose(pvar[b, p], np.diag(ref_cov), atol=1e-8)
                np.testing.assert_allclose(qmean[b, p], ref_mean, atol=1e-8)
                np.testing.assert_allclose(qcov[b, p], ref_cov, atol=1e-8)
    counts = gp.n_observations
    for b in range(n_rep):
        rows = np.array(data[b])
        assert counts[b].tolist() == np.bincount(rows[:, 0].astype(int), minlength=n_pos).tolist()
        for p in range(n_pos):
            x, y_p = gp.training_data(b, p)
            mine = rows[rows[:, 0] == p]
            np.testing.assert_array_equal(x, mine[:, 1:3])
            np.testing.assert_array_equal(y_p, mine[:, 3])
    assert counts.sum() > 300


def test_prior_before_any_trial():
    gp = started(FITTED, 0.4)
    mean, var = gp.predict_grid(np.array([3.0, 9.0]), GRID)
    np.testing.assert_allclose(mean, FITTED.mean_constant)
    np.testing.assert_allclose(var, FITTED.time_outputscale + FITTED.distance_outputscale)
    _, cov = gp.joint_points(np.full((2, 3, 2, 2), 1.0))
    np.testing.assert_allclose(cov, FITTED.time_outputscale + FITTED.distance_outputscale)


# -- against GPyTorch: the same model as an ExactGP with an IndexKernel ---------------------
class IndexKernelGP(gpytorch.models.ExactGP):
    """Columns ``(position, time_h, distance_m)``; the position factor is an IndexKernel."""

    def __init__(self, x: torch.Tensor, y: torch.Tensor, n_positions: int):
        likelihood = gpytorch.likelihoods.GaussianLikelihood(
            noise_constraint=gpytorch.constraints.GreaterThan(1e-15)
        )
        super().__init__(x, y, likelihood)
        self.mean_module = gpytorch.means.ConstantMean()
        self.covar_module = (
            ScaleKernel(RBFKernel(active_dims=[1])) + ScaleKernel(RBFKernel(active_dims=[2]))
        ) * IndexKernel(num_tasks=n_positions, rank=1, active_dims=[0])
        self.double()

    def forward(self, x: torch.Tensor) -> gpytorch.distributions.MultivariateNormal:
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


def gpytorch_posterior(
    hp: GPHyperparameters, rho: float, n_pos: int, x: np.ndarray, y: np.ndarray, test: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    model = IndexKernelGP(torch.tensor(x), torch.tensor(y), n_pos)

    def value(v: float) -> torch.Tensor:  # float64 tensors: floats would be rounded to float32
        return torch.tensor(float(v), dtype=torch.float64)

    additive = "covar_module.kernels.0.kernels"
    model.initialize(
        **{
            f"{additive}.0.base_kernel.lengthscale": value(hp.time_lengthscale_h),
            f"{additive}.0.outputscale": value(hp.time_outputscale),
            f"{additive}.1.base_kernel.lengthscale": value(hp.distance_lengthscale_m),
            f"{additive}.1.outputscale": value(hp.distance_outputscale),
            # B = v v^T + diag(var) = rho 1 1^T + (1 - rho) I
            "covar_module.kernels.1.covar_factor": torch.full(
                (n_pos, 1), rho**0.5, dtype=torch.float64
            ),
            "covar_module.kernels.1.var": torch.full((n_pos,), 1 - rho, dtype=torch.float64),
            "likelihood.noise_covar.noise": value(hp.noise_variance),
            "mean_module.constant": value(hp.mean_constant),
        }
    )
    model.eval()
    with torch.no_grad(), exact_settings(), warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # torch's sparse-invariant notice
        posterior = model(torch.tensor(test))
        return posterior.mean.numpy().copy(), posterior.variance.numpy().copy()


@pytest.mark.parametrize(("hp", "rho"), [(FITTED, 0.3), (PAPER_HYPERPARAMETERS, 0.9)])
def test_matches_gpytorch_index_kernel(hp, rho):
    rng = np.random.default_rng(2)
    n_pos, n = 3, 150
    pos = rng.integers(0, n_pos, n)
    t, d = rng.uniform(*TIME_BOUNDS, n), rng.uniform(*DISTANCE_BOUNDS, n)
    y = rng.integers(0, 2, n).astype(float)
    gp = started(hp, rho, 1, n_pos)
    for i in range(n):
        gp.observe(pos[i : i + 1], t[i : i + 1], d[i : i + 1], y[i : i + 1], np.ones(1, bool))
    x = np.column_stack([pos, t, d]).astype(float)
    test = np.concatenate([at_position(p, 4.5, GRID) for p in range(n_pos)])
    ref_mean, ref_var = gpytorch_posterior(hp, rho, n_pos, x, y, test)
    mean, var = gp.predict_grid(np.array([4.5]), GRID)
    np.testing.assert_allclose(mean[0].ravel(), ref_mean, atol=1e-8)
    np.testing.assert_allclose(var[0].ravel(), ref_var, atol=1e-8)
    points = rng.uniform((0.0, 0.0), (12.0, 5.0), (1, n_pos, 5, 2))
    test = np.concatenate([np.column_stack([np.full(5, p), points[0, p]]) for p in range(n_pos)])
    ref_mean, ref_var = gpytorch_posterior(hp, rho, n_pos, x, y, test)
    mean, var = gp.predict_points(points)
    np.testing.assert_allclose(mean[0].ravel(), ref_mean, atol=1e-8)
    np.testing.assert_allclose(var[0].ravel(), ref_var, atol=1e-8)


# -- the two ends of rho, and what rho buys -------------------------------------------------
def test_zero_correlation_reproduces_independent_gps():
    rng = np.random.default_rng(3)
    shared, independent = started(FITTED, 0.0), ExactIncrementalGP(FITTED)
    independent.start(2, 3, TIME_BOUNDS, DISTANCE_BOUNDS)
    for step in range(120):
        trials = random_trials(rng, 2, 3)
        shared.observe(*trials)
        independent.observe(*trials)
        if step % 40 == 39:
            times = rng.uniform(*TIME_BOUNDS, 2)
            points = rng.uniform((0.0, 0.0), (12.0, 5.0), (2, 3, 4, 2))
            for method, args in (
                ("predict_grid", (times, GRID)),
                ("joint_grid", (times, GRID)),
                ("predict_points", (points,)),
                ("joint_points", (points,)),
            ):
                for mine, theirs in zip(
                    getattr(shared, method)(*args), getattr(independent, method)(*args), strict=True
                ):
                    np.testing.assert_allclose(mine, theirs, atol=1e-10, err_msg=method)
    np.testing.assert_array_equal(shared.n_observations, independent.n_observations)
    for b in range(2):
        for p in range(3):
            for mine, theirs in zip(
                shared.training_data(b, p), independent.training_data(b, p), strict=True
            ):
                np.testing.assert_array_equal(mine, theirs)


@pytest.mark.parametrize("rho", [0.0, 0.25, 1.0])
def test_trials_at_one_position_inform_another_iff_rho_is_positive(rho):
    """20 successes at position 1 only (index 0); watch position 2 (index 1)."""
    rng = np.random.default_rng(4)
    gp = started(PAPER_HYPERPARAMETERS, rho, 1, 3)
    prior_mean, prior_var = gp.predict_grid(np.array([6.0]), GRID)
    for _ in range(20):
        gp.observe(
            np.array([0]),
            rng.uniform(5.0, 7.0, 1),
            rng.uniform(*DISTANCE_BOUNDS, 1),
            np.ones(1),
            np.ones(1, bool),
        )
    mean, var = gp.predict_grid(np.array([6.0]), GRID)
    assert gp.n_observations.tolist() == [[20, 0, 0]]
    moved, shrunk = mean[0, 1] - prior_mean[0, 1], prior_var[0, 1] - var[0, 1]
    if rho == 0.0:
        np.testing.assert_array_equal(mean[0, 1], prior_mean[0, 1])
        np.testing.assert_array_equal(var[0, 1], prior_var[0, 1])
    else:
        assert np.all(moved > 0.05 * rho) and np.all(shrunk > 0.05 * rho)
    assert np.all(mean[0, 0] - prior_mean[0, 0] > 0.1)  # the observed position learns anyway
    if rho == 1.0:  # one surface for all positions
        np.testing.assert_allclose(mean[0, 1], mean[0, 0], atol=1e-12)
        np.testing.assert_allclose(var[0, 1], var[0, 0], atol=1e-12)
    else:  # the observed position learns more than the one it informs
        assert np.all(var[0, 0] < var[0, 1])


# -- hyperparameters ------------------------------------------------------------------------
def test_set_hyperparameters_refactorises_to_a_fresh_model():
    rng = np.random.default_rng(5)
    gp, fresh = started(PAPER_HYPERPARAMETERS, 0.6), started(FITTED, 0.6)
    for _ in range(80):
        trials = random_trials(rng, 2, 3)
        gp.observe(*trials)
        fresh.observe(*trials)
    gp.predict_grid(np.array([2.0, 3.0]), GRID)  # a cache that must be dropped
    gp.set_hyperparameters([[FITTED] * 3, [FITTED] * 3])
    assert gp.hyperparameters() == [[FITTED] * 3, [FITTED] * 3]
    for mine, theirs in zip(
        gp.predict_grid(np.array([2.0, 3.0]), GRID),
        fresh.predict_grid(np.array([2.0, 3.0]), GRID),
        strict=True,
    ):
        np.testing.assert_allclose(mine, theirs, atol=1e-10)
    trials = random_trials(rng, 2, 3)  # and it keeps updating incrementally
    gp.observe(*trials)
    fresh.observe(*trials)
    for mine, theirs in zip(
        gp.joint_grid(np.array([7.0, 1.0]), GRID),
        fresh.joint_grid(np.array([7.0, 1.0]), GRID),
        strict=True,
    ):
        np.testing.assert_allclose(mine, theirs, atol=1e-10)


def test_set_hyperparameters_rejects_per_position_sets():
    gp = started()
    fill(gp, np.random.default_rng(6), 10)
    before = gp.predict_grid(np.array([1.0, 2.0]), GRID)
    with pytest.raises(ConfigError, match=r"hyperparameters\[1\]\[2\].*one set per replicate"):
        gp.set_hyperparameters([[FITTED] * 3, [FITTED, FITTED, PAPER_HYPERPARAMETERS]])
    assert gp.hyperparameters() == [[PAPER_HYPERPARAMETERS] * 3] * 2
    for mine, theirs in zip(gp.predict_grid(np.array([1.0, 2.0]), GRID), before, strict=True):
        np.testing.assert_array_equal(mine, theirs)


# -- BoTorch ---------------------------------------------------------------------------------
def test_botorch_ucb_is_mean_plus_sqrt_beta_std():
    gp = started(FITTED, 0.5)
    fill(gp, np.random.default_rng(7), 60)
    model = SurrogateModel(gp)
    assert model.batch_shape == torch.Size([2, 3])
    X = torch.tensor(np.column_stack([np.full(11, 4.0), np.linspace(0, 5, 11)]))
    X = X.reshape(11, 1, 1, 1, 2).expand(11, 2, 3, 1, 2)
    beta = 1.96**2
    ucb = UpperConfidenceBound(model, beta=beta)(X).detach().numpy()  # 11 x 2 x 3
    mean, var = gp.predict_grid(np.array([4.0, 4.0]), np.linspace(0, 5, 11))
    np.testing.assert_allclose(
        ucb, np.moveaxis(mean + np.sqrt(beta) * np.sqrt(var), 2, 0), atol=1e-10
    )
    # off the grid path (different times per point): predict_points gives the same numbers
    X_points = X.clone()
    X_points[..., 0] = torch.linspace(1.0, 11.0, 11).reshape(11, 1, 1, 1)
    ucb = UpperConfidenceBound(model, beta=beta)(X_points).detach().numpy()
    pts = np.moveaxis(X_points[..., 0, :].numpy(), 0, 2)  # 2 x 3 x 11 x 2
    mean, var = gp.predict_points(pts)
    np.testing.assert_allclose(
        ucb, np.moveaxis(mean + np.sqrt(beta) * np.sqrt(var), 2, 0), atol=1e-10
    )


# -- configuration and numerical repair ---------------------------------------------------
@pytest.mark.parametrize("rho", [-0.1, 1.5, float("nan"), "0.5", True, None])
def test_correlation_outside_unit_interval_is_a_config_error(rho):
    gp = SharedPositionGP(position_correlation=rho)
    with pytest.raises(ConfigError, match="position_correlation"):
        gp.start(1, 2, TIME_BOUNDS, DISTANCE_BOUNDS)
    with pytest.raises(RuntimeError, match=r"call start\(\)"):  # a failed start starts nothing
        gp.predict_grid(np.zeros(1), GRID)


def test_duplicate_inputs_with_tiny_noise_get_jitter_and_a_warning():
    hp = GPHyperparameters(noise_variance=1e-14)
    gp = started(hp, 1.0, 1, 2)  # rho = 1: a repeat at the *other* position is a duplicate too
    ones = np.ones(1, bool)
    gp.observe(np.array([0]), np.array([3.0]), np.array([2.0]), np.array([1.0]), ones)
    with pytest.warns(NumericalWarning, match="replicate 0, position 1"):
        gp.observe(np.array([1]), np.array([3.0]), np.array([2.0]), np.array([1.0]), ones)
    mean, var = gp.predict_grid(np.array([3.0]), GRID)
    assert np.all(np.isfinite(mean)) and np.all(var >= 0.0)
    np.testing.assert_allclose(mean[0, :, 20], 1.0, atol=1e-6)  # the grid point d = 2.0
    with pytest.warns(NumericalWarning, match="refit"):
        gp.set_hyperparameters([[hp, hp]])
