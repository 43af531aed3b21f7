"""Tests of the Hilbert-space GP engine against an independent dense exact GP (Eqs 5-6)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import torch
from weight_space_data import (
    D_BOUNDS,
    FIT_A,
    FIT_B,
    FIT_C,
    T_BOUNDS,
    bernoulli_data,
    random_trials,
)

from engage.errors import ConfigError
from engage.surrogates.base import PAPER_HYPERPARAMETERS, GPHyperparameters
from engage.surrogates.bounds import DEFAULT_BOUNDS, HyperparameterBounds
from engage.surrogates.fitting import weight_space
from engage.surrogates.fitting.mll import mll_value_and_grad_batched, weight_space_mll
from engage.surrogates.fitting.weight_space import fit_hilbert_gp, fit_hyperparameters
from engage.surrogates.hilbert import (
    FITTED_BASIS,
    PAPER_BASIS,
    BasisConfig,
    HilbertBasis,
    HilbertGP,
    SufficientStatistics,
    basis_for_lengthscales,
    hyperparameter_tensor,
)

#: Times of the accuracy grid, boundaries included.
GRID_TIMES = np.array([0.0, 0.25, 3.0, 6.0, 9.5, 11.75, 12.0])
GRID_DISTANCES = np.linspace(0.0, 5.0, 51)


# -- an independent exact GP -----------------------------------------------------------------


def rbf(scale: float, lengthscale: float, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return scale * np.exp(-0.5 * (np.subtract.outer(a, b) / lengthscale) ** 2)


def additive_kernel(hp: GPHyperparameters, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return rbf(hp.time_outputscale, hp.time_lengthscale_h, a[:, 0], b[:, 0]) + rbf(
        hp.distance_outputscale, hp.distance_lengthscale_m, a[:, 1], b[:, 1]
    )


def exact_posterior(x, y, xs, hp):
    """Eqs 5-6 with a constant mean: mean and latent variance at ``xs``, dense Cholesky."""
    k = additive_kernel(hp, x, x) + hp.noise_variance * np.eye(len(y))
    k_star = additive_kernel(hp, xs, x)
    chol = np.linalg.cholesky(k)
    alpha = np.linalg.solve(chol.T, np.linalg.solve(chol, y - hp.mean_constant))
    v = np.linalg.solve(chol, k_star.T)
    prior_var = hp.time_outputscale + hp.distance_outputscale
    return hp.mean_constant + k_star @ alpha, prior_var - (v * v).sum(0)


def exact_log_marginal(x, y, hp):
    k = additive_kernel(hp, x, x) + hp.noise_variance * np.eye(len(y))
    chol = np.linalg.cholesky(k)
    r = np.linalg.solve(chol, y - hp.mean_constant)
    return -0.5 * r @ r - np.log(np.diag(chol)).sum() - 0.5 * len(y) * math.log(2 * math.pi)


def feed_same_data(gp: HilbertGP, x: np.ndarray, y: np.ndarray, position: int = 0) -> None:
    """Give every replicate the same trials, one ``observe`` per trial, at ``position``."""
    b = gp.n_replicates
    ones = np.ones(b, dtype=bool)
    pos = np.full(b, position)
    for (t, d), yk in zip(x, y, strict=True):
        gp.observe(pos, np.full(b, t), np.full(b, d), np.full(b, yk), ones)


def grid_errors(gp: HilbertGP, x, y, hp, position: int = 0) -> tuple[float, float]:
    """Largest |mean| and |std| error of ``predict_grid`` vs the exact GP on T x D."""
    mean, var = gp.predict_grid(GRID_TIMES, GRID_DISTANCES)
    xs = np.array([(t, d) for t in GRID_TIMES for d in GRID_DISTANCES])
    m0, v0 = exact_posterior(x, y, xs, hp)
    m0, s0 = m0.reshape(len(GRID_TIMES), -1), np.sqrt(v0).reshape(len(GRID_TIMES), -1)
    return (
        float(np.abs(mean[:, position] - m0).max()),
        float(np.abs(np.sqrt(var[:, position]) - s0).max()),
    )


def test_paper_basis_matches_exact_gp_on_whole_domain():
    x, y = bernoulli_data(2000, seed=0)
    gp = HilbertGP(PAPER_HYPERPARAMETERS, PAPER_BASIS)
    gp.start(len(GRID_TIMES), 3, T_BOUNDS, D_BOUNDS)
    feed_same_data(gp, x, y, position=1)
    mean_err, std_err = grid_errors(gp, x, y, PAPER_HYPERPARAMETERS, position=1)
    assert mean_err < 1e-4 and std_err < 1e-4, (mean_err, std_err)  # measured 2e-6, 1.4e-6
    # models without data stay at the prior
    mean, var = gp.predict_grid(GRID_TIMES, GRID_DISTANCES)
    assert np.abs(mean[:, 0]).max() < 1e-12
    assert np.abs(var[:, 2] - 1.0).max() < 1e-4


@pytest.mark.parametrize(
    "hp",
    [
        FIT_C,
        FIT_B,
        GPHyperparameters(1.0, 1.0, 0.5, 0.5, 0.17, 0.3),
        GPHyperparameters(1.0, 4.0, 0.5, 0.5, 0.17, 0.3),
        GPHyperparameters(4.0, 1.0, 0.5, 0.5, 0.17, 0.3),
        GPHyperparameters(4.0, 4.0, 0.5, 0.5, 0.17, 0.3),
    ],
    ids=["fit-C", "fit-B", "l=1,1", "l=1,4", "l=4,1", "l=4,4"],
)
def test_fitted_basis_matches_exact_gp_over_its_lengthscale_box(hp):
    x, y = bernoulli_data(2000, seed=1)
    gp = HilbertGP(hp, FITTED_BASIS)
    gp.start(len(GRID_TIMES), 1, T_BOUNDS, D_BOUNDS)
    feed_same_data(gp, x, y)
    mean_err, std_err = grid_errors(gp, x, y, hp)
    assert mean_err < 1e-4 and std_err < 1e-4, (mean_err, std_err)


def test_paper_basis_is_wrong_at_fitted_hyperparameters():
    """The reason FITTED_BASIS exists: a basis tuned for l = 1 cannot represent l_d = 7.8."""
    x, y = bernoulli_data(1000, seed=2)
    gp = HilbertGP(FIT_A, PAPER_BASIS)
    gp.start(len(GRID_TIMES), 1, T_BOUNDS, D_BOUNDS)
    feed_same_data(gp, x, y)
    mean_err, _ = grid_errors(gp, x, y, FIT_A)
    assert mean_err > 1e-2


def test_predict_points_and_joint_points_match_exact_gp():
    x, y = bernoulli_data(500, seed=3)
    gp = HilbertGP(FIT_B, FITTED_BASIS)
    gp.start(1, 1, T_BOUNDS, D_BOUNDS)
    feed_same_data(gp, x, y)
    rng = np.random.default_rng(4)
    xs = np.stack([rng.uniform(*T_BOUNDS, 40), rng.uniform(*D_BOUNDS, 40)], axis=1)
    xs[:2] = [[0.0, 0.0], [12.0, 5.0]]
    mean, var = gp.predict_points(xs[None, None])
    m0, v0 = exact_posterior(x, y, xs, FIT_B)
    np.testing.assert_allclose(mean[0, 0], m0, atol=1e-6)
    np.testing.assert_allclose(var[0, 0], v0, atol=1e-6)
    jmean, cov = gp.joint_points(xs[None, None])
    k = additive_kernel(FIT_B, x, x) + FIT_B.noise_variance * np.eye(len(y))
    ks = additive_kernel(FIT_B, xs, x)
    cov0 = additive_kernel(FIT_B, xs, xs) - ks @ np.linalg.solve(k, ks.T)
    np.testing.assert_allclose(jmean, mean, atol=1e-12)
    np.testing.assert_allclose(cov[0, 0], cov0, atol=1e-6)


# -- consistency of the batched, incremental engine ---------------------------------------------


def test_batched_equals_unbatched():
    b, p = 4, 3
    rng = np.random.default_rng(5)
    steps = list(random_trials(rng, 150, b, p))
    hp = GPHyperparameters(2.0, 3.0, 0.05, 0.2, 0.18, 0.3)
    batched = HilbertGP(hp, PAPER_BASIS)
    batched.start(b, p, T_BOUNDS, D_BOUNDS)
    singles = [HilbertGP(hp, PAPER_BASIS) for _ in range(b)]
    for s in singles:
        s.start(1, p, T_BOUNDS, D_BOUNDS)
    for pos, t, d, y, act in steps:
        batched.observe(pos, t, d, y, act)
        for r, s in enumerate(singles):
            s.observe(pos[r : r + 1], t[r : r + 1], d[r : r + 1], y[r : r + 1], act[r : r + 1])
    times = rng.uniform(*T_BOUNDS, b)
    mean, var = batched.predict_grid(times, GRID_DISTANCES)
    z = rng.standard_normal((b, p, batched.n_features))
    draws = batched.sample_grid(times, GRID_DISTANCES, z)
    for r, s in enumerate(singles):
        m1, v1 = s.predict_grid(times[r : r + 1], GRID_DISTANCES)
        np.testing.assert_allclose(mean[r], m1[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(var[r], v1[0], rtol=0, atol=1e-12)
        d1 = s.sample_grid(times[r : r + 1], GRID_DISTANCES, z[r : r + 1])
        np.testing.assert_allclose(draws[r], d1[0], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(batched.n_observations[r], s.n_observations[0])


def test_incremental_updates_equal_rebuild_from_all_data():
    """2000 Potter steps vs one exact solve from the sufficient statistics, and a dense solve."""
    x, y = bernoulli_data(2000, seed=6)
    hp = FIT_B
    gp = HilbertGP(hp, PAPER_BASIS)
    gp.start(2, 1, T_BOUNDS, D_BOUNDS)
    feed_same_data(gp, x, y)
    times = np.array([0.0, 7.3])
    inc_mean, inc_var = gp.predict_grid(times, GRID_DISTANCES)
    _, inc_cov = gp.joint_grid(times, GRID_DISTANCES)
    gp.set_hyperparameters(gp.hyperparameters())  # rebuild from the statistics
    mean, var = gp.predict_grid(times, GRID_DISTANCES)
    _, cov = gp.joint_grid(times, GRID_DISTANCES)
    np.testing.assert_allclose(inc_mean, mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(inc_var, var, rtol=0, atol=1e-10)
    np.testing.assert_allclose(inc_cov, cov, rtol=0, atol=1e-10)
    # independent weight-space solve in numpy, scaled so it is well conditioned (Lambda^-1 reaches
    # 1e23 here): Sigma = D (I + D Phi' Phi D / s2)^-1 D, mu = Sigma Phi' (y - c) / s2
    basis = gp.basis_
    phi = basis.features(torch.tensor(x[:, 0]), torch.tensor(x[:, 1])).numpy()
    scale = np.exp(0.5 * basis.log_spectral_density(hyperparameter_tensor(hp)).numpy())
    psi = phi * scale
    a = np.eye(len(scale)) + psi.T @ psi / hp.noise_variance
    phi_grid = basis.features(
        torch.full((51,), 7.3, dtype=torch.float64), torch.tensor(GRID_DISTANCES)
    ).numpy()
    psi_grid = phi_grid * scale
    dense_mean = psi_grid @ np.linalg.solve(a, psi.T @ (y - hp.mean_constant)) / hp.noise_variance
    np.testing.assert_allclose(mean[1, 0], hp.mean_constant + dense_mean, rtol=0, atol=1e-10)
    dense_var = np.einsum("gm,mg->g", psi_grid, np.linalg.solve(a, psi_grid.T))
    np.testing.assert_allclose(var[1, 0], dense_var, rtol=0, atol=1e-10)


def test_joint_grid_diagonal_equals_predict_grid_variance():
    b, p = 3, 2
    rng = np.random.default_rng(7)
    gp = HilbertGP(FIT_C, FITTED_BASIS)
    gp.start(b, p, T_BOUNDS, D_BOUNDS)
    for step in random_trials(rng, 60, b, p):
        gp.observe(*step)
    times = np.array([0.0, 5.5, 12.0])
    mean, var = gp.predict_grid(times, GRID_DISTANCES)
    jmean, cov = gp.joint_grid(times, GRID_DISTANCES)
    np.testing.assert_allclose(jmean, mean, atol=1e-12)
    np.testing.assert_allclose(np.diagonal(cov, axis1=-2, axis2=-1), var, atol=1e-12)
    # predict_points on the same grid agrees with the cached-grid path
    xs = np.stack(np.broadcast_arrays(times[:, None, None], GRID_DISTANCES[None, None, :]), -1)
    pmean, pvar = gp.predict_points(np.broadcast_to(xs, (b, p, 51, 2)))
    np.testing.assert_allclose(pmean, mean, atol=1e-12)
    np.testing.assert_allclose(pvar, var, atol=1e-12)
    # a second grid is cached and updated alongside the first
    coarse = np.linspace(0.0, 5.0, 6)
    gp.predict_grid(times, coarse)
    for step in random_trials(rng, 5, b, p):
        gp.observe(*step)
    _, var_fine = gp.predict_grid(times, GRID_DISTANCES)
    _, var_coarse = gp.predict_grid(times, coarse)
    np.testing.assert_allclose(var_coarse, var_fine[..., ::10], atol=1e-12)


def test_sample_grid_has_the_posterior_mean_and_covariance():
    x, y = bernoulli_data(200, seed=8)
    gp = HilbertGP(FIT_B, PAPER_BASIS)
    gp.start(1, 2, T_BOUNDS, D_BOUNDS)
    feed_same_data(gp, x, y)
    times, grid = np.array([4.0]), np.linspace(0.0, 5.0, 11)
    mean, cov = gp.joint_grid(times, grid)
    np.testing.assert_allclose(gp.sample_grid(times, grid, np.zeros((1, 2, gp.n_features))), mean)
    n_draws = 20000
    z = np.random.default_rng(9).standard_normal((n_draws, 1, 2, gp.n_features))
    draws = gp.sample_grid(times, grid, z)
    assert draws.shape == (n_draws, 1, 2, 11)
    for p in range(2):
        f = draws[:, 0, p]
        c = cov[0, p]
        sd = np.sqrt(np.diag(c))
        # sample mean within 4.5 standard errors of the posterior mean
        assert np.all(np.abs(f.mean(0) - mean[0, p]) < 4.5 * sd / math.sqrt(n_draws))
        # sample covariance within 4.5 standard errors (Wishart: var = (c_ij^2 + c_ii c_jj) / n)
        se = np.sqrt((c**2 + np.outer(sd**2, sd**2)) / n_draws)
        assert np.all(np.abs(np.cov(f.T) - c) < 4.5 * se)


def test_runs_are_deterministic_and_training_data_round_trips():
    def run():
        rng = np.random.default_rng(10)
        gp = HilbertGP(FIT_B, PAPER_BASIS)
        gp.start(3, 2, T_BOUNDS, D_BOUNDS)
        steps = list(random_trials(rng, 40, 3, 2))
        for step in steps:
            gp.observe(*step)
        return gp, steps

    gp1, steps = run()
    gp2, _ = run()
    times = np.array([1.0, 2.0, 3.0])
    for a, b in zip(
        gp1.predict_grid(times, GRID_DISTANCES),
        gp2.predict_grid(times, GRID_DISTANCES),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)
    for r in range(3):
        for p in range(2):
            rows = [(t[r], d[r], y[r]) for pos, t, d, y, act in steps if act[r] and pos[r] == p]
            x, y = gp1.training_data(r, p)
            np.testing.assert_array_equal(x, np.array([row[:2] for row in rows]).reshape(-1, 2))
            np.testing.assert_array_equal(y, np.array([row[2] for row in rows]))
            assert gp1.n_observations[r, p] == len(rows)


def test_per_model_hyperparameters_equal_separate_models():
    rng = np.random.default_rng(11)
    steps = list(random_trials(rng, 80, 2, 2))
    hps = [[FIT_C, FIT_B], [GPHyperparameters(2.0, 2.0, 0.1, 0.1, 0.2, 0.0), FIT_C]]
    gp = HilbertGP(FIT_B, FITTED_BASIS)
    gp.start(2, 2, T_BOUNDS, D_BOUNDS)
    for step in steps:
        gp.observe(*step)
    gp.set_hyperparameters(hps)
    assert gp.hyperparameters() == hps
    times = np.array([3.0, 8.0])
    mean, var = gp.predict_grid(times, GRID_DISTANCES)
    for r in range(2):
        for p in range(2):
            x, y = gp.training_data(r, p)
            xs = np.stack([np.full(51, times[r]), GRID_DISTANCES], 1)
            m0, v0 = exact_posterior(x, y, xs, hps[r][p])
            np.testing.assert_allclose(mean[r, p], m0, atol=1e-4)
            np.testing.assert_allclose(var[r, p], v0, atol=1e-4)


# -- marginal likelihood and fitting ------------------------------------------------------------


def _stats(basis_config, x, y):
    basis = HilbertBasis(basis_config, T_BOUNDS, D_BOUNDS)
    return SufficientStatistics.from_data(basis, torch.tensor(x), torch.tensor(y))


@pytest.mark.parametrize(
    ("hp", "config", "tolerance"),
    [
        (PAPER_HYPERPARAMETERS, PAPER_BASIS, 1e-4),
        (FIT_C, FITTED_BASIS, 1e-6),
        (FIT_B, FITTED_BASIS, 1e-6),
    ],
    ids=["paper", "fit-C", "fit-B"],
)
def test_weight_space_mll_matches_exact_gp(hp, config, tolerance):
    x, y = bernoulli_data(1000, seed=12)
    stats = _stats(config, x, y)
    value = float(weight_space_mll(stats, hyperparameter_tensor(hp)))
    exact = exact_log_marginal(x, y, hp)
    assert abs(value - exact) < tolerance * abs(exact), (value, exact)
    # and exactly the dense finite-basis likelihood log N(y | c, Phi Lambda Phi' + s2 I)
    phi = stats.basis.features(torch.tensor(x[:, 0]), torch.tensor(x[:, 1])).numpy()
    lam = np.exp(stats.basis.log_spectral_density(hyperparameter_tensor(hp)).numpy())
    k = (phi * lam) @ phi.T + hp.noise_variance * np.eye(len(y))
    chol = np.linalg.cholesky(k)
    r = np.linalg.solve(chol, y - hp.mean_constant)
    dense = -0.5 * r @ r - np.log(np.diag(chol)).sum() - 0.5 * len(y) * math.log(2 * math.pi)
    assert abs(value - dense) < 1e-10 * abs(dense)


def test_weight_space_mll_is_batched_and_its_gradient_matches_closed_form():
    configs = [bernoulli_data(300, seed=s) for s in (13, 14)]
    basis = HilbertBasis(PAPER_BASIS, T_BOUNDS, D_BOUNDS)
    singles = [
        SufficientStatistics.from_data(basis, torch.tensor(x), torch.tensor(y)) for x, y in configs
    ]
    stacked = SufficientStatistics(
        basis,
        *(
            torch.stack([getattr(s, f) for s in singles])
            for f in ("gram", "phi_y", "phi_one", "yy", "sum_y", "n")
        ),
    )
    theta = torch.tensor(
        [[0.7, 1.1, -3.0, -1.5, -1.7, 0.3], [0.2, 0.5, -2.0, -2.5, -1.6, 0.1]],
        dtype=torch.float64,
        requires_grad=True,
    )
    hp = torch.cat([theta[:, :5].exp(), theta[:, 5:]], dim=1)
    values = weight_space_mll(stacked, hp)
    values.sum().backward()
    for k, s in enumerate(singles):
        single = weight_space_mll(s, hp[k].detach())
        assert float(values[k].detach()) == pytest.approx(float(single), rel=1e-13)
        value, grad, ok = mll_value_and_grad_batched(theta[k : k + 1].detach(), s.flatten())
        assert bool(ok[0])
        assert float(value[0]) == pytest.approx(float(values[k].detach()), rel=1e-12)
        np.testing.assert_allclose(grad[0].numpy(), theta.grad[k].numpy(), rtol=1e-8, atol=1e-8)


def test_fit_improves_the_likelihood_and_respects_the_bounds():
    rng = np.random.default_rng(15)
    gp = HilbertGP(GPHyperparameters(1.0, 1.0, 0.5, 0.5, 1.0, 0.0), FITTED_BASIS)
    gp.start(2, 2, T_BOUNDS, D_BOUNDS)
    for pos, t, d, y, act in random_trials(rng, 300, 2, 2):
        act[1] &= pos[1] == 0  # model (1, 1) gets no data
        gp.observe(pos, t, d, y, act)
    before = weight_space_mll(gp.sufficient_statistics(), gp.hp_.reshape(2, 2, 6))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        summary = fit_hilbert_gp(gp, DEFAULT_BOUNDS)
    after = weight_space_mll(gp.sufficient_statistics(), gp.hp_.reshape(2, 2, 6))
    fitted = summary.fitted.reshape(2, 2)
    assert fitted.tolist() == [[True, True], [True, False]]
    assert not summary.failed.any()
    assert torch.all(after[torch.from_numpy(fitted)] > before[torch.from_numpy(fitted)] + 1.0)
    np.testing.assert_allclose(summary.mll_final[summary.fitted], after.numpy()[fitted], rtol=1e-10)
    for name, (low, high) in DEFAULT_BOUNDS.items():
        values = [getattr(h, name) for row in gp.hyperparameters() for h in row]
        assert all(low <= v <= high for v in values[:3]), (name, values)
    assert gp.hyperparameters()[1][1] == GPHyperparameters(1.0, 1.0, 0.5, 0.5, 1.0, 0.0)
    # the posterior after fit is the one rebuilt from the statistics at the new hyperparameters
    mean, var = gp.predict_grid(np.array([2.0, 9.0]), GRID_DISTANCES)
    x, y = gp.training_data(0, 1)
    xs = np.stack([np.full(51, 2.0), GRID_DISTANCES], 1)
    m0, v0 = exact_posterior(x, y, xs, gp.hyperparameters()[0][1])
    np.testing.assert_allclose(mean[0, 1], m0, atol=1e-4)
    np.testing.assert_allclose(var[0, 1], v0, atol=1e-4)
    # warm start: refitting at the optimum changes (almost) nothing
    hp_before = gp.hp_.clone()
    again = fit_hilbert_gp(gp, DEFAULT_BOUNDS)
    assert np.all(again.n_evaluations[again.fitted] < summary.n_evaluations[summary.fitted])
    assert torch.allclose(gp.hp_, hp_before, rtol=1e-3, atol=1e-4)
    # min_trials: models below it are left alone
    none = fit_hilbert_gp(gp, DEFAULT_BOUNDS, min_trials=10**6)
    assert not none.fitted.any()


def test_fit_hyperparameters_clips_the_start_into_the_bounds():
    x, y = bernoulli_data(400, seed=16)
    stats = _stats(PAPER_BASIS, x, y)
    bounds = HyperparameterBounds(time_lengthscale_h=(0.9, 1.2), distance_lengthscale_m=(0.99, 1.0))
    hp, summary = fit_hyperparameters(stats, hyperparameter_tensor(PAPER_HYPERPARAMETERS), bounds)
    assert hp.shape == (6,)
    assert summary.fitted.tolist() == [True] and not summary.failed.any()
    for k, (name, (low, high)) in enumerate(bounds.items()):
        assert low * (1 - 1e-12) <= float(hp[k]) <= high * (1 + 1e-12), name
    assert float(hp[4]) < 1.0  # the paper's noise 2 was clipped to 1 and then fitted down


def test_scipy_reference_fit_reports_a_failed_model_and_keeps_its_start(monkeypatch):
    """The per-model scipy path (``method="scipy"``) keeps a failing model's start (reported)."""
    rng = np.random.default_rng(17)
    gp = HilbertGP(FIT_B, PAPER_BASIS)
    gp.start(2, 1, T_BOUNDS, D_BOUNDS)
    for step in random_trials(rng, 30, 2, 1):
        gp.observe(*step)
    real = mll_value_and_grad_batched

    def flaky(theta, *args, index=None, **kwargs):
        if index is not None and int(index[0]) == 1:  # model (1, 0) fails
            raise np.linalg.LinAlgError("simulated breakdown")
        return real(theta, *args, index=index, **kwargs)

    monkeypatch.setattr(weight_space, "mll_value_and_grad_batched", flaky)
    bounds = HyperparameterBounds(
        time_lengthscale_h=(1.0, 1.2), distance_lengthscale_m=(0.995, 1.0)
    )
    stats = gp.sufficient_statistics().flatten()
    hp, summary = fit_hyperparameters(stats, gp.hp_, bounds, method="scipy")
    assert summary.failed.tolist() == [False, True]
    assert "simulated breakdown" in summary.messages[0][1]
    assert torch.equal(hp[1], gp.hp_[1])
    assert not torch.equal(hp[0], gp.hp_[0])


def test_fit_warns_when_the_bounds_exceed_the_basis():
    gp = HilbertGP(PAPER_HYPERPARAMETERS, PAPER_BASIS)
    gp.start(1, 1, T_BOUNDS, D_BOUNDS)
    with pytest.warns(RuntimeWarning, match="resolves well"):
        fit_hilbert_gp(gp, DEFAULT_BOUNDS)


# -- basis sizing ---------------------------------------------------------------------------------


def test_basis_for_lengthscales():
    assert FITTED_BASIS == basis_for_lengthscales(T_BOUNDS, D_BOUNDS, 1.0, 4.0, 1.0, 4.0)
    assert FITTED_BASIS.n_features == 91
    # the rule with ~3 lengthscales of margin and cutoff 5.5 reproduces PAPER_BASIS's time part
    loose = basis_for_lengthscales(
        T_BOUNDS, D_BOUNDS, 1, 1, 1, 1, boundary_margin=3.0, spectral_cutoff=5.5
    )
    assert (loose.m_time, loose.c_time) == (PAPER_BASIS.m_time, PAPER_BASIS.c_time)
    (lo_t, hi_t), (lo_d, hi_d) = HilbertBasis(
        FITTED_BASIS, T_BOUNDS, D_BOUNDS
    ).supported_lengthscales()
    assert lo_t <= 1.0 <= 4.0 <= hi_t + 1e-12 and lo_d <= 1.0 <= 4.0 <= hi_d + 1e-12
    with pytest.raises(ConfigError, match="lengthscale range"):
        basis_for_lengthscales(T_BOUNDS, D_BOUNDS, 2.0, 1.0, 1.0, 1.0)
    with pytest.raises(ConfigError, match="bounds"):
        basis_for_lengthscales((1.0, 1.0), D_BOUNDS, 1.0, 1.0, 1.0, 1.0)
    with pytest.raises(ConfigError, match="m_time"):
        BasisConfig(0, 1.5, 16, 2.0)
    with pytest.raises(ConfigError, match="c_distance"):
        BasisConfig(32, 1.5, 16, 1.0)


def test_default_basis_is_sized_for_the_initial_lengthscales():
    gp = HilbertGP(FIT_B)
    gp.start(1, 1, T_BOUNDS, D_BOUNDS)
    assert gp.basis_.config == basis_for_lengthscales(T_BOUNDS, D_BOUNDS, 1.86, 1.86, 2.94, 2.94)
