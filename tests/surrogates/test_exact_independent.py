"""Tests of engage.surrogates.exact.independent: the incremental engine against exact answers."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from dense_gp import DISTANCE_BOUNDS, FITTED, GRID, TIME_BOUNDS, numpy_kernel, numpy_posterior
from scipy.linalg import cho_factor, cho_solve

from engage.surrogates.exact import ExactIncrementalGP, NumericalWarning
from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS, GPHyperparameters
from engage.surrogates.reference import reference_joint, reference_predict


def scratch_posterior(
    hp: GPHyperparameters, x: np.ndarray, y: np.ndarray, x_test: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """From-scratch Cholesky solve (scipy ``cho_factor``); prior when there are no data."""
    if len(x) == 0:
        return np.full(len(x_test), hp.mean_constant), np.diag(numpy_kernel(hp, x_test, x_test))
    ky = numpy_kernel(hp, x, x) + hp.noise_variance * np.eye(len(x))
    factor = cho_factor(ky, lower=True)
    ks = numpy_kernel(hp, x, x_test)
    mean = hp.mean_constant + ks.T @ cho_solve(factor, y - hp.mean_constant)
    var = np.diag(numpy_kernel(hp, x_test, x_test)) - np.einsum(
        "ij,ij->j", ks, cho_solve(factor, ks)
    )
    return mean, var


def grid_points(time_h: float, grid: np.ndarray = GRID) -> np.ndarray:
    return np.column_stack([np.full(grid.size, time_h), grid])


def random_trials(rng: np.random.Generator, n_rep: int, n_pos: int):
    """One trial per replicate: position, time, distance, outcome from a smooth surface."""
    pos = rng.integers(0, n_pos, n_rep)
    t = rng.uniform(*TIME_BOUNDS, n_rep)
    d = rng.uniform(*DISTANCE_BOUNDS, n_rep)
    p = 1.0 / (1.0 + np.exp(-(1.5 - (d - 1.0 - 0.2 * pos) ** 2 + np.sin(t / 2.0))))
    y = (rng.uniform(size=n_rep) < p).astype(float)
    return pos, t, d, y


def started(hp: GPHyperparameters = PAPER_HYPERPARAMETERS, n_rep: int = 1, n_pos: int = 1, **kw):
    gp = ExactIncrementalGP(hp, **kw)
    gp.start(n_rep, n_pos, TIME_BOUNDS, DISTANCE_BOUNDS)
    return gp


def fill(gp: ExactIncrementalGP, n_steps: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    n_rep, n_pos = gp.n_observations.shape
    for _ in range(n_steps):
        gp.observe(*random_trials(rng, n_rep, n_pos), np.ones(n_rep, bool))


# -- Eqs 5-6 at the paper preset -----------------------------------------------------------
def test_paper_preset_matches_numpy_eqs_5_6():
    gp = started()
    fill(gp, 60)
    x, y = gp.training_data(0, 0)
    assert x.shape == (60, 2)
    time_h = 4.25
    mean, var = gp.predict_grid(np.array([time_h]), GRID)
    expected_mean, expected_cov = numpy_posterior(PAPER_HYPERPARAMETERS, x, y, grid_points(time_h))
    np.testing.assert_allclose(mean[0, 0], expected_mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(var[0, 0], np.diag(expected_cov), rtol=0, atol=1e-10)

    test = np.random.default_rng(1).uniform([0, 0], [12, 5], size=(7, 2))
    mean_p, var_p = gp.predict_points(test[None, None])
    expected_mean, expected_cov = numpy_posterior(PAPER_HYPERPARAMETERS, x, y, test)
    np.testing.assert_allclose(mean_p[0, 0], expected_mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(var_p[0, 0], np.diag(expected_cov), rtol=0, atol=1e-10)


def test_one_observation_closed_form():
    # One trial at x: mean(x) = k/(k + sigma^2) y = 1/3, var(x) = 1 - 1/3 at the paper preset.
    gp = started(n_pos=2)
    gp.observe(np.array([1]), np.array([2.0]), np.array([1.0]), np.array([1.0]), np.array([True]))
    mean, var = gp.predict_grid(np.array([2.0]), np.array([1.0]))
    np.testing.assert_allclose(mean[0, :, 0], [0.0, 1.0 / 3.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(var[0, :, 0], [1.0, 2.0 / 3.0], rtol=0, atol=1e-15)


def test_empty_model_is_the_prior():
    hp = GPHyperparameters(time_outputscale=0.2, distance_outputscale=0.3, mean_constant=0.1)
    gp = started(hp, n_rep=2, n_pos=3)
    mean, var = gp.predict_grid(np.array([1.0, 2.0]), GRID)
    assert mean.shape == var.shape == (2, 3, 51)
    np.testing.assert_array_equal(mean, 0.1)
    np.testing.assert_allclose(var, 0.5, rtol=0, atol=1e-15)
    _, cov = gp.joint_grid(np.array([1.0, 2.0]), GRID)
    expected = numpy_kernel(hp, grid_points(1.0), grid_points(1.0))
    np.testing.assert_allclose(cov[0, 0], expected, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(gp.n_observations, np.zeros((2, 3)))


# -- incremental vs from scratch -----------------------------------------------------------
@pytest.mark.parametrize("hp", [PAPER_HYPERPARAMETERS, FITTED], ids=["paper", "fitted"])
def test_incremental_matches_from_scratch(hp):
    n_rep, n_pos = 2, 3
    gp = started(hp, n_rep, n_pos)
    rng = np.random.default_rng(42)
    checkpoints = {1, 2, 10, 65, 150, 300}
    worst = 0.0
    for k in range(1, 301):
        gp.observe(*random_trials(rng, n_rep, n_pos), np.ones(n_rep, bool))
        if k % 5 == 0:  # interleaved predictions keep the grid cache live between checks
            gp.predict_grid(rng.uniform(*TIME_BOUNDS, n_rep), GRID)
        if k not in checkpoints:
            continue
        times = rng.uniform(*TIME_BOUNDS, n_rep)
        mean, var = gp.predict_grid(times, GRID)
        for b in range(n_rep):
            for p in range(n_pos):
                x, y = gp.training_data(b, p)
                expected_mean, expected_var = scratch_posterior(hp, x, y, grid_points(times[b]))
                worst = max(
                    worst,
                    np.abs(mean[b, p] - expected_mean).max(),
                    np.abs(var[b, p] - expected_var).max(),
                )
    assert worst < 1e-8
    assert gp.n_observations.sum() == 300 * n_rep
    assert gp.n_observations.min() > 64  # every model grew past its first buffer


def test_incremental_matches_gpytorch_reference():
    n_rep, n_pos = 2, 2
    gp = started(FITTED, n_rep, n_pos)
    rng = np.random.default_rng(7)
    for k in range(240):
        gp.observe(*random_trials(rng, n_rep, n_pos), np.ones(n_rep, bool))
        if k % 10 == 0:
            gp.predict_grid(rng.uniform(*TIME_BOUNDS, n_rep), GRID)
    times = np.array([0.5, 9.75])
    mean, var = gp.predict_grid(times, GRID)
    for b in range(n_rep):
        for p in range(n_pos):
            x, y = gp.training_data(b, p)
            ref_mean, ref_var = reference_predict(x, y, FITTED, grid_points(times[b]))
            np.testing.assert_allclose(mean[b, p], ref_mean, rtol=0, atol=1e-10)
            np.testing.assert_allclose(var[b, p], ref_var, rtol=0, atol=1e-10)


def test_switching_grids_rebuilds_and_stays_exact():
    gp = started(FITTED, n_pos=2, max_cached_grids=1)
    other = np.array([0.0, 0.7, 2.5, 4.9])
    rng = np.random.default_rng(3)
    for k in range(120):
        gp.observe(*random_trials(rng, 1, 2), np.array([True]))
        if k in (20, 80):
            gp.predict_grid(np.array([3.0]), GRID)
        if k in (50, 100):
            gp.predict_grid(np.array([3.0]), other)  # evicts GRID, which is rebuilt next time
    for grid in (GRID, other, GRID):
        mean, var = gp.predict_grid(np.array([6.0]), grid)
        for p in range(2):
            x, y = gp.training_data(0, p)
            expected_mean, expected_var = scratch_posterior(FITTED, x, y, grid_points(6.0, grid))
            np.testing.assert_allclose(mean[0, p], expected_mean, rtol=0, atol=1e-10)
            np.testing.assert_allclose(var[0, p], expected_var, rtol=0, atol=1e-10)


def test_inactive_replicates_are_untouched():
    gp = started(n_rep=3, n_pos=2)
    nan = np.nan
    gp.observe(
        np.array([0, -1, 1]),
        np.array([1.0, nan, 2.0]),
        np.array([1.0, nan, 3.0]),
        np.array([1.0, 0.5, 0.0]),
        np.array([True, False, True]),
    )
    np.testing.assert_array_equal(gp.n_observations, [[1, 0], [0, 0], [0, 1]])


# -- points, joint, grid consistency -------------------------------------------------------
def test_points_joint_and_grid_are_consistent_and_match_reference():
    n_rep, n_pos = 2, 2
    gp = started(FITTED, n_rep, n_pos)
    fill(gp, 150, seed=5)
    times = np.array([2.0, 11.5])
    mean_g, var_g = gp.predict_grid(times, GRID)
    joint_mean, joint_cov = gp.joint_grid(times, GRID)
    np.testing.assert_allclose(joint_mean, mean_g, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.diagonal(joint_cov, axis1=2, axis2=3), var_g, rtol=0, atol=1e-12)

    x = np.stack([np.stack([grid_points(t)] * n_pos) for t in times])  # B x P x 51 x 2
    mean_p, var_p = gp.predict_points(x)
    mean_j, cov_j = gp.joint_points(x)
    np.testing.assert_allclose(mean_p, mean_g, rtol=0, atol=1e-12)
    np.testing.assert_allclose(var_p, var_g, rtol=0, atol=1e-12)
    np.testing.assert_allclose(mean_j, mean_g, rtol=0, atol=1e-12)
    np.testing.assert_allclose(cov_j, joint_cov, rtol=0, atol=1e-12)

    for b in range(n_rep):
        for p in range(n_pos):
            cov = joint_cov[b, p]
            np.testing.assert_array_equal(cov, cov.T)
            assert np.linalg.eigvalsh(cov).min() > -1e-10
            data = gp.training_data(b, p)
            ref_mean, ref_cov = reference_joint(*data, FITTED, grid_points(times[b]))
            np.testing.assert_allclose(joint_mean[b, p], ref_mean, rtol=0, atol=1e-10)
            np.testing.assert_allclose(cov, ref_cov, rtol=0, atol=1e-10)


def test_joint_points_at_scattered_points_match_numpy():
    gp = started(PAPER_HYPERPARAMETERS, n_rep=1, n_pos=1)
    fill(gp, 80, seed=11)
    test = np.random.default_rng(2).uniform([0, 0], [12, 5], size=(9, 2))
    mean, cov = gp.joint_points(test[None, None])
    expected_mean, expected_cov = numpy_posterior(
        PAPER_HYPERPARAMETERS, *gp.training_data(0, 0), test
    )
    np.testing.assert_allclose(mean[0, 0], expected_mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(cov[0, 0], expected_cov, rtol=0, atol=1e-10)
    assert np.linalg.eigvalsh(cov[0, 0]).min() > -1e-10
    one_mean, one_var = gp.predict_points(test[None, None, :1])  # the single-point (q = 1) path
    np.testing.assert_allclose(one_mean[0, 0], expected_mean[:1], rtol=0, atol=1e-10)
    np.testing.assert_allclose(one_var[0, 0], np.diag(expected_cov)[:1], rtol=0, atol=1e-10)


# -- numerical repair -----------------------------------------------------------------------
def test_duplicates_with_tiny_noise_warn_and_stay_finite():
    hp = GPHyperparameters(noise_variance=1e-12)
    gp = started(hp, n_rep=1, n_pos=1)
    with pytest.warns(NumericalWarning, match="jitter"):
        for k in range(30):
            gp.observe(
                np.array([0]),
                np.array([3.0]),
                np.array([2.0]),
                np.array([k % 2 * 1.0]),
                np.array([True]),
            )
    assert gp.n_observations[0, 0] == 30
    mean, var = gp.predict_grid(np.array([3.0]), GRID)
    _, cov = gp.joint_grid(np.array([3.0]), GRID)
    for array in (mean, var, cov):
        assert np.all(np.isfinite(array))
    assert np.all(var >= 0.0)
    # The jittered rows weigh less than the first, un-jittered one, so the mean at the duplicated
    # point is not the exact 0.5 -- but it stays between the outcomes.
    assert -1e-6 <= mean[0, 0, np.argmin(np.abs(GRID - 2.0))] <= 1.0 + 1e-6
    with pytest.warns(NumericalWarning):  # refactorising the same data repairs it the same way
        gp.set_hyperparameters([[hp]])
    assert np.all(np.isfinite(gp.predict_grid(np.array([3.0]), GRID)[0]))


def test_no_warning_in_well_conditioned_runs():
    gp = started(FITTED, n_rep=1, n_pos=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error", NumericalWarning)
        fill(gp, 100)
        gp.predict_grid(np.array([1.0]), GRID)


# -- hyperparameters -----------------------------------------------------------------------
def test_set_hyperparameters_equals_fresh_model():
    n_rep, n_pos = 2, 2
    new = [
        [FITTED, GPHyperparameters(time_lengthscale_h=2.0, noise_variance=0.3)],
        [GPHyperparameters(distance_lengthscale_m=0.6, mean_constant=0.5), PAPER_HYPERPARAMETERS],
    ]
    refit = started(PAPER_HYPERPARAMETERS, n_rep, n_pos)
    fill(refit, 90, seed=9)
    refit.predict_grid(np.array([1.0, 2.0]), GRID)  # a cache that must be dropped
    refit.set_hyperparameters(new)
    assert refit.hyperparameters() == new

    fresh = [[started(new[b][p]) for p in range(n_pos)] for b in range(n_rep)]
    for b in range(n_rep):
        for p in range(n_pos):
            x, y = refit.training_data(b, p)
            for (t, d), o in zip(x, y, strict=True):
                fresh[b][p].observe(
                    np.array([0]), np.array([t]), np.array([d]), np.array([o]), np.array([True])
                )

    def compare(times):
        mean, var = refit.predict_grid(times, GRID)
        for b in range(n_rep):
            for p in range(n_pos):
                f_mean, f_var = fresh[b][p].predict_grid(times[b : b + 1], GRID)
                np.testing.assert_allclose(mean[b, p], f_mean[0, 0], rtol=0, atol=1e-10)
                np.testing.assert_allclose(var[b, p], f_var[0, 0], rtol=0, atol=1e-10)

    compare(np.array([4.0, 8.0]))
    # ... and the refactorised model keeps updating incrementally.
    rng = np.random.default_rng(10)
    for _ in range(20):
        pos, t, d, y = random_trials(rng, n_rep, n_pos)
        refit.observe(pos, t, d, y, np.ones(n_rep, bool))
        for b in range(n_rep):
            fresh[b][pos[b]].observe(
                np.array([0]), t[b : b + 1], d[b : b + 1], y[b : b + 1], np.array([True])
            )
    compare(np.array([0.0, 12.0]))
