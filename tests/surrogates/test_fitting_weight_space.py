"""Tests of engage.surrogates.fitting (mll, newton, weight_space): the batched fit against scipy."""

from __future__ import annotations

import inspect
import warnings

import numpy as np
import pytest
import torch
from dense_gp import exact_posterior
from weight_space_data import (
    D_BOUNDS,
    FIT_B,
    FIT_C,
    T_BOUNDS,
    bernoulli_data,
    flat_data,
    random_trials,
    statistics,
    stats_of,
    wiggly_data,
)

from engage.surrogates.bounds import DEFAULT_BOUNDS, HyperparameterBounds
from engage.surrogates.fitting import mll, newton, refit, weight_space
from engage.surrogates.fitting.mll import mll_value_and_grad_batched, weight_space_mll
from engage.surrogates.fitting.weight_space import fit_hilbert_gp, fit_hyperparameters
from engage.surrogates.hilbert import (
    FITTED_BASIS,
    PAPER_BASIS,
    HilbertBasis,
    HilbertGP,
    SufficientStatistics,
    hyperparameter_tensor,
)
from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS, GPHyperparameters
from engage.surrogates.presets import FITTED_START
from engage.system.errors import ConfigError

GRID_TIMES = np.array([0.0, 0.25, 3.0, 6.0, 9.5, 11.75, 12.0])
GRID_DISTANCES = np.linspace(0.0, 5.0, 51)


# -- the fit against scipy -------------------------------------------------------------------


@pytest.fixture(scope="module")
def twenty_models():
    """20 models, n = 30 ... 1500, some optima on a bound, with warm and cold starts."""
    basis = HilbertBasis(FITTED_BASIS, T_BOUNDS, D_BOUNDS)
    sizes = [
        30,
        45,
        60,
        90,
        120,
        160,
        200,
        260,
        320,
        400,
        480,
        560,
        650,
        750,
        850,
        950,
        1050,
        1200,
        1350,
        1500,
    ]
    data = []
    for k, n in enumerate(sizes):
        if k % 5 == 1:
            data.append(flat_data(n, seed=60 + k))  # outputscales -> 1e-3
        elif k % 5 == 3:
            data.append(wiggly_data(n, seed=60 + k))  # time lengthscale -> 1 h
        else:
            data.append(bernoulli_data(n, seed=60 + k))
    _, stats = statistics(basis, data)
    starts = [FITTED_START, FIT_B, FIT_C, GPHyperparameters(1.0, 4.0, 0.5, 0.001, 0.5, 0.0)]
    initial = hyperparameter_tensor([starts[k % 4] for k in range(len(sizes))])
    scipy_hp, scipy_summary = fit_hyperparameters(stats, initial, method="scipy")
    return stats, initial, scipy_hp, scipy_summary


def assert_inside(hp: torch.Tensor, bounds: HyperparameterBounds) -> None:
    for k, (name, (low, high)) in enumerate(bounds.items()):
        assert torch.all(hp[:, k] >= low) and torch.all(hp[:, k] <= high), name


def test_batched_fit_reaches_the_scipy_optimum(twenty_models):
    stats, initial, scipy_hp, reference = twenty_models
    hp, summary = fit_hyperparameters(stats, initial)
    assert summary.fitted.all() and not summary.failed.any() and summary.converged.all()
    assert_inside(hp, DEFAULT_BOUNDS)
    final, ref = summary.mll_final, reference.mll_final
    rel = (final - ref) / np.abs(ref)
    assert np.all(rel >= -1e-3), rel
    # Newton and L-BFGS-B take different paths: on flat likelihoods (an outputscale at 1e-3
    # makes its lengthscale irrelevant) and multimodal ones they can stop at different local
    # optima, either way (here 15 of 20 equal within 1e-6, 3 better, 2 worse by ~2e-4)
    assert np.mean(np.abs(rel) <= 1e-6) >= 0.7, rel
    assert np.mean(rel >= -1e-6) >= 0.85, rel
    assert np.all(final >= summary.mll_initial)
    # the summary's log p is the one at the returned (natural-unit) hyperparameters
    np.testing.assert_allclose(final, weight_space_mll(stats, hp).numpy(), rtol=1e-10)
    # the optima on a bound are found: outputscales at 1e-3 (as scipy's), the time lengthscale
    # at 1 h (scipy ends one of them with the time component switched off instead, far lower)
    at_bound = (hp[1::5, 2:4] - 1e-3).abs() < 1e-15
    assert at_bound[:, 0].all() and at_bound[:, 1].sum() == 3
    torch.testing.assert_close(hp[1::5, 2:4], scipy_hp[1::5, 2:4], rtol=1e-3, atol=0.0)
    assert torch.all(hp[3::5, 0] == 1.0)
    # warm start at the optimum: few evaluations, nothing moves
    again, warm = fit_hyperparameters(stats, hp)
    assert np.all(warm.n_evaluations <= 4) and np.all(warm.n_evaluations < summary.n_evaluations)
    np.testing.assert_allclose(warm.mll_final, final, rtol=1e-9)
    assert torch.allclose(again, hp, rtol=1e-3, atol=1e-5)


def test_bfgs_variant_reaches_the_scipy_optimum(twenty_models):
    stats, initial, _, reference = twenty_models
    low, high = (torch.from_numpy(b) for b in weight_space.optimiser_box(DEFAULT_BOUNDS))
    theta0 = initial.clone()
    theta0[:, :5] = theta0[:, :5].log()
    result = newton.fit_batched(stats, theta0, low, high, hessian="bfgs")
    assert result.converged.all() and not result.failed.any()
    assert torch.all(result.theta >= low) and torch.all(result.theta <= high)
    rel = (result.mll_final.numpy() - reference.mll_final) / np.abs(reference.mll_final)
    assert np.all(rel >= -1e-5), rel
    assert np.mean(np.abs(rel) <= 1e-6) >= 0.9, rel
    with pytest.raises(ConfigError, match="hessian"):
        newton.fit_batched(stats, theta0, low, high, hessian="sr1")


def test_fit_clips_the_start_and_respects_narrow_bounds():
    x, y = bernoulli_data(400, seed=16)
    basis = HilbertBasis(PAPER_BASIS, T_BOUNDS, D_BOUNDS)
    stats = SufficientStatistics.from_data(basis, torch.tensor(x), torch.tensor(y))
    bounds = HyperparameterBounds(time_lengthscale_h=(0.9, 1.2), distance_lengthscale_m=(0.99, 1.0))
    start = hyperparameter_tensor(GPHyperparameters(1.0, 1.0, 0.5, 0.5, 2.0, 0.0))
    hp, summary = fit_hyperparameters(stats, start, bounds)
    ref_hp, ref = fit_hyperparameters(stats, start, bounds, method="scipy")
    assert hp.shape == (6,) and not summary.failed.any()
    assert_inside(hp[None], bounds)
    assert summary.mll_final[0] >= ref.mll_final[0] - 1e-6 * abs(ref.mll_final[0])
    assert float(hp[4]) < 1.0  # the noise 2 was clipped to 1 and then fitted down


# -- min_trials and failures -----------------------------------------------------------------


def small_gp(seed: int = 17) -> HilbertGP:
    rng = np.random.default_rng(seed)
    gp = HilbertGP(FIT_B, PAPER_BASIS)
    gp.start(3, 1, T_BOUNDS, D_BOUNDS)
    for pos, t, d, y, act in random_trials(rng, 40, 3, 1):
        act[2] &= rng.uniform() < 0.1  # replicate 2 gets only a few trials
        gp.observe(pos, t, d, y, act)
    return gp


BOUNDS_PAPER_BASIS = HyperparameterBounds(
    time_lengthscale_h=(1.0, 1.2), distance_lengthscale_m=(0.995, 1.0)
)


def test_min_trials_models_keep_their_hyperparameters():
    gp = small_gp()
    counts = gp.n_observations.reshape(-1)
    assert counts[2] < 10 <= counts[:2].min()
    before = gp.hyperparameters()
    summary = fit_hilbert_gp(gp, BOUNDS_PAPER_BASIS, min_trials=10)
    assert summary.fitted.tolist() == [True, True, False]
    assert not summary.failed.any() and summary.n_evaluations[2] == 0
    assert np.isnan(summary.mll_initial[2]) and np.isnan(summary.mll_final[2])
    assert gp.hyperparameters()[2] == before[2]
    assert gp.hyperparameters()[0] != before[0] and gp.hyperparameters()[1] != before[1]


def test_a_model_whose_objective_fails_keeps_its_hyperparameters_and_warns(monkeypatch):
    gp = small_gp()
    before = gp.hyperparameters()
    real = mll.mll_value_grad_and_hessian_batched

    def flaky(theta, stats, index=None, **kwargs):
        value, grad, hess, ok = real(theta, stats, index=index, **kwargs)
        rows = torch.arange(len(theta)) if index is None else index
        broken = stats.gram[rows, 0, 0] == gp.gram_[1, 0, 0].item()  # model (1, 0) fails
        return value.masked_fill(broken, -np.inf), grad, hess, ok & ~broken

    monkeypatch.setattr(newton, "mll_value_grad_and_hessian_batched", flaky)
    summary = fit_hilbert_gp(gp, BOUNDS_PAPER_BASIS)
    assert summary.failed.tolist() == [False, True, False]
    assert summary.messages[0][0] == 1 and "positive definite" in summary.messages[0][1]
    assert np.isnan(summary.mll_initial[1]) and not summary.converged[1]
    assert gp.hyperparameters()[1] == before[1]
    assert gp.hyperparameters()[0] != before[0] and gp.hyperparameters()[2] != before[2]
    # refit warns once, naming the model, and leaves it as it was
    again = small_gp()
    with pytest.warns(RuntimeWarning, match=r"failed for 1 model\(s\).*\[\(1, 0\)\]"):
        refit(again, BOUNDS_PAPER_BASIS, min_trials=1)
    assert again.hyperparameters() == gp.hyperparameters()


def test_non_finite_or_worse_results_are_failures(monkeypatch):
    gp = small_gp()
    before = gp.hyperparameters()
    real = newton.fit_batched

    def spoiled(*args, **kwargs):
        result = real(*args, **kwargs)
        theta, final = result.theta.clone(), result.mll_final.clone()
        theta[0, 2] = np.nan  # model 0: non-finite result
        final[2] = result.mll_initial[2] - 1.0  # model 2: below its start
        return newton.BatchFitResult(
            theta=theta,
            mll_initial=result.mll_initial,
            mll_final=final,
            converged=result.converged,
            failed=result.failed,
            n_evaluations=result.n_evaluations,
            n_iterations=result.n_iterations,
        )

    monkeypatch.setattr(weight_space, "fit_batched", spoiled)
    summary = fit_hilbert_gp(gp, BOUNDS_PAPER_BASIS)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        refit(small_gp(), BOUNDS_PAPER_BASIS, min_trials=1)
    assert any("failed for 2 model(s)" in str(w.message) for w in caught)
    assert summary.failed.tolist() == [True, False, True]
    assert [k for k, _ in summary.messages] == [0, 2]
    assert "non-finite" in summary.messages[0][1] and "fell" in summary.messages[1][1]
    np.testing.assert_array_equal(summary.mll_final[[0, 2]], summary.mll_initial[[0, 2]])
    assert gp.hyperparameters()[0] == before[0] and gp.hyperparameters()[2] == before[2]
    assert gp.hyperparameters()[1] != before[1]


# -- the default ------------------------------------------------------------------------------


def test_the_default_method_is_batched(monkeypatch):
    assert inspect.signature(fit_hyperparameters).parameters["method"].default == "batched"
    calls = []
    real = newton.fit_batched

    def recording(stats, *args, **kwargs):
        calls.append(int(stats.n.shape[0]))
        return real(stats, *args, **kwargs)

    monkeypatch.setattr(weight_space, "fit_batched", recording)
    gp = small_gp()
    refit(gp, BOUNDS_PAPER_BASIS, min_trials=10)  # one batched call, on the fitted models
    assert calls == [2]
    stats = gp.sufficient_statistics().flatten()
    fit_hyperparameters(stats, gp.hp_, BOUNDS_PAPER_BASIS, method="scipy")
    assert calls == [2]
    with pytest.raises(ConfigError, match="unknown fit method"):
        fit_hyperparameters(stats, gp.hp_, BOUNDS_PAPER_BASIS, method="newton")


# -- HilbertGP refits (fit_hilbert_gp) --------------------------------------------------------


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
    stats = stats_of(PAPER_BASIS, x, y)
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
