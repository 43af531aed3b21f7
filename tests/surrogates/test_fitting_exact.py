"""Tests of engage.surrogates.reference (the GPyTorch reference), fitting.exact and bounds."""

from __future__ import annotations

import math
from dataclasses import replace

import gpytorch
import numpy as np
import pytest
import torch
from dense_gp import FITTED, numpy_kernel, numpy_posterior

from engage.surrogates.bounds import DEFAULT_BOUNDS, HyperparameterBounds
from engage.surrogates.fitting.exact import cold_start, fit_exact
from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS, GPHyperparameters
from engage.surrogates.reference import (
    AdditiveGP,
    exact_mll,
    reference_joint,
    reference_model,
    reference_predict,
)
from engage.system.errors import ConfigError, InputDataError, ModelFittingError


def numpy_mll(hp, x, y):
    ky = numpy_kernel(hp, x, x) + hp.noise_variance * np.eye(len(x))
    r = y - hp.mean_constant
    _, logdet = np.linalg.slogdet(ky)
    return float(
        -0.5 * r @ np.linalg.solve(ky, r) - 0.5 * logdet - 0.5 * len(x) * math.log(2 * math.pi)
    )


def bernoulli_data(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.uniform([0.0, 0.0], [12.0, 5.0], size=(n, 2))
    p = 1.0 / (1.0 + np.exp(-(2.0 - (x[:, 1] - 2.0) ** 2 + np.sin(x[:, 0] / 2.0))))
    return x, (rng.uniform(size=n) < p).astype(float)


# -- the model -----------------------------------------------------------------------------
def test_additive_gp_structure():
    x, y = bernoulli_data(5)
    model = reference_model(x, y, PAPER_HYPERPARAMETERS)
    assert isinstance(model, AdditiveGP)
    assert isinstance(model.mean_module, gpytorch.means.ConstantMean)
    assert isinstance(model.likelihood, gpytorch.likelihoods.GaussianLikelihood)
    parts = model.covar_module.kernels
    assert [k.base_kernel.active_dims.tolist() for k in parts] == [[0], [1]]
    assert all(isinstance(k, gpytorch.kernels.ScaleKernel) for k in parts)
    assert all(p.dtype == torch.float64 for p in model.parameters())


@pytest.mark.parametrize("noise", [2.0, 1e-8], ids=["paper-noise", "tiny-noise"])
def test_reference_model_sets_hyperparameters_exactly(noise):
    hp = replace(FITTED, noise_variance=noise)
    x, y = bernoulli_data(5)
    got = reference_model(x, y, hp).hyperparameters()
    for name in (
        "time_lengthscale_h",
        "distance_lengthscale_m",
        "time_outputscale",
        "distance_outputscale",
        "noise_variance",
        "mean_constant",
    ):
        assert getattr(got, name) == pytest.approx(getattr(hp, name), rel=1e-13), name


@pytest.mark.parametrize("hp", [PAPER_HYPERPARAMETERS, FITTED], ids=["paper", "fitted"])
def test_reference_predict_matches_numpy(hp):
    x, y = bernoulli_data(40)
    test = np.random.default_rng(1).uniform([0, 0], [12, 5], size=(11, 2))
    mean, var = reference_predict(x, y, hp, test)
    joint_mean, cov = reference_joint(x, y, hp, test)
    expected_mean, expected_cov = numpy_posterior(hp, x, y, test)
    np.testing.assert_allclose(mean, expected_mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(var, np.diag(expected_cov), rtol=0, atol=1e-12)
    np.testing.assert_allclose(joint_mean, expected_mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(cov, expected_cov, rtol=0, atol=1e-12)


def test_reference_is_exact_above_gpytorch_cholesky_threshold_whatever_the_globals():
    # GPyTorch's own defaults (CG above n = 800, fast solves) are forced around the call, as if
    # botorch had never been imported; exact_settings() inside must override them.
    x, y = bernoulli_data(900, seed=3)
    test = np.column_stack([np.full(51, 6.0), np.linspace(0.0, 5.0, 51)])
    with (
        gpytorch.settings.max_cholesky_size(800),
        gpytorch.settings.fast_computations(
            covar_root_decomposition=True, log_prob=True, solves=True
        ),
    ):
        mean, var = reference_predict(x, y, FITTED, test)
        mll = exact_mll(x, y, FITTED)
    expected_mean, expected_cov = numpy_posterior(FITTED, x, y, test)
    np.testing.assert_allclose(mean, expected_mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(var, np.diag(expected_cov), rtol=0, atol=1e-10)
    assert mll == pytest.approx(numpy_mll(FITTED, x, y), rel=1e-10)


@pytest.mark.parametrize("hp", [PAPER_HYPERPARAMETERS, FITTED], ids=["paper", "fitted"])
def test_exact_mll_is_summed_closed_form(hp):
    x, y = bernoulli_data(60, seed=2)
    assert exact_mll(x, y, hp) == pytest.approx(numpy_mll(hp, x, y), rel=1e-12)


def test_bad_data_raise_input_data_error():
    x, y = bernoulli_data(10)
    x_nan = x.copy()
    x_nan[3, 1] = np.nan
    with pytest.raises(InputDataError, match=r"x\[3, 1\] = nan is not finite"):
        reference_predict(x_nan, y, FITTED, x)
    with pytest.raises(InputDataError, match=r"y has shape \(9,\), expected \(10,\)"):
        exact_mll(x, y[:-1], FITTED)
    with pytest.raises(InputDataError, match=r"expected \(q, 2\)"):
        reference_predict(x, y, FITTED, x[:, :1])


# -- fitting -------------------------------------------------------------------------------
def within(bounds: HyperparameterBounds, hp: GPHyperparameters) -> bool:
    return bounds.contains(hp) and all(math.isfinite(v) for v in vars(hp).values())


def test_fit_exact_stays_in_bounds_and_improves_on_its_start():
    x, y = bernoulli_data(200)
    for initial in (None, PAPER_HYPERPARAMETERS):
        fitted = fit_exact(x, y, initial)
        assert within(DEFAULT_BOUNDS, fitted)
        start = cold_start(y) if initial is None else DEFAULT_BOUNDS.clip(initial)
        assert exact_mll(x, y, fitted) >= exact_mll(x, y, start)
    # Binary outcomes: the fitted noise is near p(1 - p) <= 0.25, not the preset's 2.
    assert 0.05 < fitted.noise_variance < 0.25


def test_warm_start_reaches_the_cold_optimum():
    x, y = bernoulli_data(200, seed=1)
    cold = fit_exact(x, y)
    previous = fit_exact(x[:180], y[:180])  # yesterday's fit, as a daily refit would warm start
    warm = fit_exact(x, y, previous)
    mll_cold, mll_warm = exact_mll(x, y, cold), exact_mll(x, y, warm)
    assert abs(mll_warm - mll_cold) <= 1e-3 * abs(mll_cold)


def test_fit_exact_respects_custom_bounds():
    x, y = bernoulli_data(120, seed=4)
    bounds = replace(DEFAULT_BOUNDS, noise_variance=(0.3, 0.5), distance_lengthscale_m=(0.5, 1.0))
    fitted = fit_exact(x, y, bounds=bounds)
    assert within(bounds, fitted)
    assert fitted.noise_variance == pytest.approx(0.3, abs=1e-3)  # the data want less noise


def test_fit_failure_raises_model_fitting_error(monkeypatch):
    import botorch.fit

    def broken(*args, **kwargs):
        raise RuntimeError("Cholesky decomposition failed")

    monkeypatch.setattr(botorch.fit, "fit_gpytorch_mll", broken)
    x, y = bernoulli_data(20)
    with pytest.raises(ModelFittingError, match="Cholesky decomposition failed"):
        fit_exact(x, y)


# -- bounds --------------------------------------------------------------------------------
def test_bounds_defaults_clip_and_contains():
    assert DEFAULT_BOUNDS.time_lengthscale_h == (1.0, 4.0)
    assert DEFAULT_BOUNDS.noise_variance == (0.01, 1.0)
    assert not DEFAULT_BOUNDS.contains(PAPER_HYPERPARAMETERS)  # total noise 2 is outside
    clipped = DEFAULT_BOUNDS.clip(PAPER_HYPERPARAMETERS)
    assert DEFAULT_BOUNDS.contains(clipped)
    assert clipped == replace(PAPER_HYPERPARAMETERS, noise_variance=1.0)
    inside = DEFAULT_BOUNDS.clip(PAPER_HYPERPARAMETERS, margin=0.01)
    assert inside.noise_variance == pytest.approx(1.0 - 0.01 * 0.99)


@pytest.mark.parametrize(
    ("field", "value", "pattern"),
    [
        ("noise_variance", (1.0, 0.5), r"noise_variance = \(1.0, 0.5\) must be finite with lower"),
        ("time_outputscale", (0.0, 1.0), r"time_outputscale = \(0.0, 1.0\) must have lower > 0"),
        ("mean_constant", (-1.0, math.inf), r"mean_constant = \(-1.0, inf\)"),
    ],
)
def test_bad_bounds_raise_config_error(field, value, pattern):
    with pytest.raises(ConfigError, match=pattern):
        HyperparameterBounds(**{field: value})
    assert HyperparameterBounds(mean_constant=(-5.0, 5.0)).mean_constant == (-5.0, 5.0)
