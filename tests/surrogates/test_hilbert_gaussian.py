"""Tests of the Hilbert-space GP engine against an independent dense exact GP (Eqs 5-6)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from dense_gp import additive_kernel, exact_posterior
from weight_space_data import (
    D_BOUNDS,
    FIT_A,
    FIT_B,
    FIT_C,
    T_BOUNDS,
    bernoulli_data,
    random_trials,
)

from engage.surrogates.hilbert import (
    FITTED_BASIS,
    PAPER_BASIS,
    BernoulliHilbertGP,
    HilbertGP,
    hyperparameter_tensor,
)
from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS, GPHyperparameters

#: Times of the accuracy grid, boundaries included.
GRID_TIMES = np.array([0.0, 0.25, 3.0, 6.0, 9.5, 11.75, 12.0])
GRID_DISTANCES = np.linspace(0.0, 5.0, 51)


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


# -- the two posterior forms ------------------------------------------------------------------


#: The suite's second world's domains: a 16-hour day, 0.5-4 m.
OTHER_T_BOUNDS, OTHER_D_BOUNDS = (6.0, 22.0), (0.5, 4.0)


def _long_run(gp, n_steps: int, seed: int = 0) -> None:
    """``n_steps`` batched trials, each replicate at a random position, time and distance."""
    rng = np.random.default_rng(seed)
    b, p = gp.n_replicates, gp.n_positions
    for _ in range(n_steps):
        gp.observe(
            rng.integers(0, p, b),
            rng.uniform(*gp.time_bounds_h_, b),
            rng.uniform(*gp.distance_bounds_m_, b),
            (rng.random(b) < 0.4).astype(float),
            rng.random(b) < 0.9,
        )


@pytest.mark.parametrize(
    ("engine", "hp", "basis", "domain"),
    [
        (HilbertGP, PAPER_HYPERPARAMETERS, PAPER_BASIS, (T_BOUNDS, D_BOUNDS)),
        (HilbertGP, FIT_A, FITTED_BASIS, (T_BOUNDS, D_BOUNDS)),
        (BernoulliHilbertGP, PAPER_HYPERPARAMETERS, PAPER_BASIS, (T_BOUNDS, D_BOUNDS)),
        (HilbertGP, PAPER_HYPERPARAMETERS, None, (OTHER_T_BOUNDS, OTHER_D_BOUNDS)),
    ],
    ids=["gaussian-paper", "gaussian-fitted", "bernoulli", "gaussian-other-world"],
)
def test_covariance_and_root_forms_agree_after_a_long_run(engine, hp, basis, domain):
    """1,350 trials a model: Sigma kept by rank-1 steps, R by Potter's, one posterior to 1e-10."""
    (t0, t1), (d0, d1) = domain
    distances = np.linspace(d0, d1, 51)
    forms = []
    for root in (False, True):
        gp = engine(hp, basis=basis)
        if root:
            gp.keep_square_root()
        gp.start(3, 2, *domain)
        gp.predict_grid(np.full(3, 0.5 * (t0 + t1)), distances)  # a cached grid, kept updated
        _long_run(gp, 1000)
        forms.append(gp)
    assert forms[0].posterior_form == "covariance" and forms[1].posterior_form == "root"
    for t in np.linspace(t0, t1, 7):
        times = np.full(3, t)
        (m0, v0), (m1, v1) = (gp.predict_grid(times, distances) for gp in forms)
        np.testing.assert_allclose(m0, m1, rtol=0, atol=1e-10)
        np.testing.assert_allclose(v0, v1, rtol=0, atol=1e-10)
    x = np.random.default_rng(1).uniform((t0, d0), (t1, d1), (3, 2, 4, 2))
    (m0, c0), (m1, c1) = (gp.joint_points(x) for gp in forms)
    np.testing.assert_allclose(m0, m1, rtol=0, atol=1e-10)
    np.testing.assert_allclose(c0, c1, rtol=0, atol=1e-10)


def test_covariance_form_matches_an_exact_rebuild_from_the_statistics():
    """Drift of the rank-1 steps: after 3,000 trials a model, Sigma against the O(M^3) rebuild."""
    gp = HilbertGP(basis=PAPER_BASIS)
    gp.start(2, 1, T_BOUNDS, D_BOUNDS)
    _long_run(gp, 3000, seed=2)
    mean, var = gp.predict_grid(np.array([2.0, 10.0]), GRID_DISTANCES)
    gp.set_hyperparameter_tensor(gp.hp_)  # rebuilt exactly from the sufficient statistics
    rebuilt_mean, rebuilt_var = gp.predict_grid(np.array([2.0, 10.0]), GRID_DISTANCES)
    np.testing.assert_allclose(mean, rebuilt_mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(var, rebuilt_var, rtol=0, atol=1e-10)


def test_keep_square_root_after_start_keeps_the_posterior_and_the_draws_law():
    gp = HilbertGP(basis=PAPER_BASIS)
    gp.start(2, 3, T_BOUNDS, D_BOUNDS)
    _long_run(gp, 50)
    times = np.array([3.0, 8.0])
    before = gp.predict_grid(times, GRID_DISTANCES)
    z = np.random.default_rng(0).standard_normal((4000, 2, 3, gp.n_features))
    draws_cov = gp.sample_grid(times, GRID_DISTANCES, z)  # factorises Sigma
    gp.keep_square_root()
    assert gp.posterior_form == "root" and not hasattr(gp, "cov_")
    after = gp.predict_grid(times, GRID_DISTANCES)
    np.testing.assert_allclose(before[0], after[0], atol=1e-12)
    np.testing.assert_allclose(before[1], after[1], atol=1e-12)
    draws_root = gp.sample_grid(times, GRID_DISTANCES, z)
    for draws in (draws_cov, draws_root):  # the same law: mean and variance of the draws
        np.testing.assert_allclose(draws.mean(0), after[0], atol=4 * np.sqrt(after[1].max() / 4000))
        np.testing.assert_allclose(draws.var(0), after[1], rtol=0.15, atol=1e-6)
    _long_run(gp, 20)  # and it keeps learning in the root form
    assert gp.n_observations.sum() > 0
