import dataclasses
import warnings

import numpy as np
import pytest

from engage.surrogates import (
    DEFAULT_BOUNDS,
    ExactIncrementalGP,
    HilbertGP,
    LearnerConfig,
    make_surrogate,
)
from engage.surrogates.fitting.exact import fit_exact
from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS
from engage.surrogates.presets import FITTED_START
from engage.surrogates.reference import exact_mll
from engage.system.errors import ConfigError


def feed(gp, n, seed=0, replicates=1):
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 12, (n, replicates))
    d = rng.uniform(0, 5, (n, replicates))
    p = 0.8 * np.exp(-0.5 * ((t - 6) / 2.5) ** 2 - 0.5 * ((d - 2.5) / 2.0) ** 2)
    y = (rng.random((n, replicates)) < p).astype(float)
    for i in range(n):
        gp.observe(np.zeros(replicates, int), t[i], d[i], y[i], np.ones(replicates, bool))
    return np.column_stack([t[:, 0], d[:, 0]]), y[:, 0]


@pytest.mark.parametrize(("engine", "cls"), [("exact", ExactIncrementalGP), ("fast", HilbertGP)])
def test_make_surrogate_engines(engine, cls):
    gp = make_surrogate("paper", engine)
    assert isinstance(gp, cls)
    gp.start(1, 2, (0.0, 12.0), (0.0, 5.0))
    assert gp.hyperparameters()[0][0] == PAPER_HYPERPARAMETERS


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"preset": "fancy"}, "valid presets: paper, fitted"),
        ({"engine": "slow"}, "valid engines: exact, fast"),
        ({"likelihood": "poisson"}, "valid likelihoods: gaussian, bernoulli"),
        ({"likelihood": "bernoulli", "engine": "exact"}, "valid engine: fast"),
        ({"refit_every_days": 0}, "refit_every_days"),
        ({"min_trials_to_fit": -1}, r"min_trials_to_fit = -1: must be an integer >= 0"),
        ({"min_trials_to_fit": 2.5}, r"min_trials_to_fit = 2.5"),
        (
            {"preset": "paper", "engine": "exact", "position_correlation": 1.5},
            r"position_correlation = 1.5: must be a number in \[0, 1\]",
        ),
        (
            {"preset": "paper", "engine": "fast", "position_correlation": 0.5},
            r"position_correlation = 0.5 with engine 'fast'.*valid engine: exact",
        ),
    ],
)
def test_learner_config_validation(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        LearnerConfig(**kwargs)


@pytest.mark.parametrize("engine", ["exact", "fast"])
def test_noise_variance_replaces_only_the_paper_presets_noise(engine):
    surrogate = LearnerConfig(preset="paper", engine=engine, noise_variance=1.0).make_surrogate()
    surrogate.start(2, 3, (0.0, 12.0), (0.0, 5.0))
    expected = dataclasses.replace(PAPER_HYPERPARAMETERS, noise_variance=1.0)
    assert {hp for row in surrogate.hyperparameters() for hp in row} == {expected}


def test_noise_variance_changes_the_posterior_as_a_dense_solve_says():
    """Noise 1 vs 2 on the same trials: each posterior mean is the dense GP's with that noise."""
    from dense_gp import exact_posterior

    test = np.column_stack([np.linspace(0, 12, 7), np.linspace(0, 5, 7)])
    means = []
    for noise in (1.0, 2.0):
        model = LearnerConfig(preset="paper", engine="exact", noise_variance=noise).make_surrogate()
        model.start(1, 1, (0.0, 12.0), (0.0, 5.0))
        x, y = feed(model, 30)
        mean, _ = model.predict_points(test.reshape(1, 1, 7, 2))
        hp = dataclasses.replace(PAPER_HYPERPARAMETERS, noise_variance=noise)
        reference = exact_posterior(x, y, test, hp)[0]
        np.testing.assert_allclose(np.asarray(mean).ravel(), reference, atol=1e-10)
        means.append(np.asarray(mean).ravel())
    assert np.abs(means[0] - means[1]).max() > 0.01  # the reading matters


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"preset": "paper", "noise_variance": 0.0},
            r"noise_variance = 0.0: must be a positive number",
        ),
        ({"preset": "paper", "noise_variance": float("inf")}, r"noise_variance = inf"),
        ({"preset": "paper", "noise_variance": True}, r"noise_variance = True"),
        ({"preset": "fitted", "noise_variance": 1.0}, r"valid preset: paper"),
        (
            {"preset": "paper", "likelihood": "bernoulli", "noise_variance": 1.0},
            r"valid likelihood: gaussian",
        ),
    ],
)
def test_noise_variance_validation(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        LearnerConfig(**kwargs)


def test_refit_schedule():
    assert not LearnerConfig(preset="paper").should_refit(1)
    weekly = LearnerConfig(preset="fitted", refit_every_days=7)
    assert [d for d in range(1, 22) if weekly.should_refit(d)] == [7, 14, 21]


def test_exact_refit_matches_botorch_and_stays_in_bounds():
    config = LearnerConfig(preset="fitted", engine="exact")
    gp = config.make_surrogate()
    gp.start(1, 1, (0.0, 12.0), (0.0, 5.0))
    x, y = feed(gp, 150)
    config.refit(gp)
    fitted = gp.hyperparameters()[0][0]
    assert config.bounds.contains(fitted)
    # BoTorch from the same start (the likelihood has several local optima at n = 150)
    reference = fit_exact(x, y, initial=DEFAULT_BOUNDS.clip(FITTED_START), bounds=DEFAULT_BOUNDS)
    assert exact_mll(x, y, fitted) == pytest.approx(exact_mll(x, y, reference), rel=1e-3)


def test_fast_refit_reaches_the_exact_optimum():
    """The weight-space fit's optimum has the exact marginal likelihood of BoTorch's fit (1e-3)."""
    config = LearnerConfig(preset="fitted", engine="fast")
    gp = config.make_surrogate()
    gp.start(1, 1, (0.0, 12.0), (0.0, 5.0))
    x, y = feed(gp, 400, seed=3)
    bounds = config.bounds
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        config.refit(gp)
    fitted = gp.hyperparameters()[0][0]
    reference = fit_exact(x, y, initial=fitted, bounds=bounds)
    assert exact_mll(x, y, fitted) == pytest.approx(exact_mll(x, y, reference), rel=1e-3)


def test_models_with_too_few_trials_keep_their_hyperparameters():
    config = LearnerConfig(preset="fitted", engine="exact", min_trials_to_fit=10)
    gp = config.make_surrogate()
    gp.start(1, 2, (0.0, 12.0), (0.0, 5.0))
    feed(gp, 5)
    before = gp.hyperparameters()
    config.refit(gp)
    assert gp.hyperparameters() == before


def test_failed_exact_fit_keeps_previous_with_a_warning(monkeypatch):
    from engage.surrogates import fitting
    from engage.system.errors import ModelFittingError

    def broken(*args, **kwargs):
        raise ModelFittingError("optimiser diverged")

    monkeypatch.setattr(fitting, "fit_exact", broken)
    config = LearnerConfig(preset="fitted", engine="exact")
    gp = config.make_surrogate()
    gp.start(1, 1, (0.0, 12.0), (0.0, 5.0))
    feed(gp, 30)
    before = gp.hyperparameters()
    with pytest.warns(RuntimeWarning, match="keep their previous"):
        config.refit(gp)
    assert gp.hyperparameters() == before


def test_shared_model_through_the_learner_config():
    from engage.surrogates import SharedPositionGP

    config = LearnerConfig(preset="paper", engine="exact", position_correlation=0.7)
    gp = config.make_surrogate()
    assert isinstance(gp, SharedPositionGP)
    gp.start(1, 3, (0.0, 12.0), (0.0, 5.0))
    gp.observe(np.array([0]), np.array([6.0]), np.array([2.0]), np.array([1.0]), np.ones(1, bool))
    mean, _ = gp.predict_grid(np.array([6.0]), np.array([2.0]))
    assert mean[0, 1, 0] > 0  # a trial at position 1 moved position 2
    with pytest.raises(ConfigError, match="valid engine: exact"):
        make_surrogate("paper", "fast", position_correlation=0.5)
    with pytest.raises(ConfigError, match="valid preset: paper"):
        LearnerConfig(preset="fitted", engine="exact", position_correlation=0.5)


def test_noise_variance_fast_engine_agrees_with_the_exact_one_on_another_world():
    """Noise 1 on a 16-hour day and 0.5-4 m (the suite's second world's domains)."""
    rng = np.random.default_rng(5)
    t = rng.uniform(6.0, 22.0, 40)
    d = rng.uniform(0.5, 4.0, 40)
    y = (rng.uniform(size=40) < 0.4).astype(float)
    test = np.column_stack([np.linspace(6.0, 22.0, 9), np.linspace(0.5, 4.0, 9)])
    means = {}
    for engine in ("exact", "fast"):
        model = LearnerConfig(preset="paper", engine=engine, noise_variance=1.0).make_surrogate()
        model.start(1, 2, (6.0, 22.0), (0.5, 4.0))
        for i in range(40):
            model.observe(np.array([i % 2]), t[i : i + 1], d[i : i + 1], y[i : i + 1],
                          np.ones(1, bool))  # fmt: skip
        mean, var = model.predict_points(np.broadcast_to(test, (1, 2, 9, 2)).copy())
        means[engine] = (np.asarray(mean), np.asarray(var))
    np.testing.assert_allclose(means["fast"][0], means["exact"][0], atol=1e-4)
    np.testing.assert_allclose(means["fast"][1], means["exact"][1], atol=1e-4)
