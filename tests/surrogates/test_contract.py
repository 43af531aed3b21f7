"""The contract every engine keeps: one test suite served to all four, as GPyTorch's kernel tests.

Shapes, the input checks of every public method (one error type per kind of mistake, a message
naming the field), the lifecycle (start / observe / predict), hyperparameters that keep the data,
the trial record and the refit dispatch. Accuracy is tested per engine, in the other modules.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from engage.surrogates import (
    PAPER_BASIS,
    PAPER_HYPERPARAMETERS,
    BernoulliHilbertGP,
    ExactIncrementalGP,
    GPHyperparameters,
    HilbertGP,
    SharedPositionGP,
    refit,
)
from engage.surrogates.base import CheckedSurrogate, Surrogate, WeightSpaceSampler
from engage.surrogates.fitting import refit_function
from engage.system.errors import ConfigError, InputDataError

T_BOUNDS = (0.0, 12.0)
D_BOUNDS = (0.0, 5.0)
GRID = np.linspace(0.0, 5.0, 6)
B, P = 2, 3


def _exact(hp=PAPER_HYPERPARAMETERS):
    return ExactIncrementalGP(hp)


def _shared(hp=PAPER_HYPERPARAMETERS):
    return SharedPositionGP(hp, position_correlation=0.3)


def _hilbert(hp=PAPER_HYPERPARAMETERS):
    return HilbertGP(hp, basis=PAPER_BASIS)


def _bernoulli(hp=PAPER_HYPERPARAMETERS):
    return BernoulliHilbertGP(hp, basis=PAPER_BASIS)


def _root_form(make):
    """The same weight-space engine keeping ``R`` (Potter's form) instead of ``Sigma``."""

    def build(hp=PAPER_HYPERPARAMETERS):
        gp = make(hp)
        gp.keep_square_root()
        return gp

    return build


ENGINES = {
    "exact": _exact,
    "shared": _shared,
    "hilbert": _hilbert,
    "bernoulli": _bernoulli,
    "hilbert-root": _root_form(_hilbert),
    "bernoulli-root": _root_form(_bernoulli),
}
#: The fit :func:`refit` dispatches to, per engine.
REFITS = {
    "exact": "_refit_each_model",
    "shared": "_refit_each_model",
    "hilbert": "_refit_hilbert",
    "bernoulli": "_refit_nothing",
    "hilbert-root": "_refit_hilbert",
    "bernoulli-root": "_refit_nothing",
}


@pytest.fixture(params=sorted(ENGINES))
def name(request) -> str:
    return request.param


@pytest.fixture
def make(name):
    return ENGINES[name]


def started(make, hp=PAPER_HYPERPARAMETERS) -> Surrogate:
    gp = make(hp)
    gp.start(B, P, T_BOUNDS, D_BOUNDS)
    return gp


def trial(**changes):
    """One valid observe call for B = 2 (both active), with ``changes`` to replicate 1."""
    values = {
        "position": np.array([0, 2]),
        "time_h": np.array([1.0, 6.0]),
        "distance_m": np.array([2.0, 3.0]),
        "y": np.array([1.0, 0.0]),
        "active": np.array([True, True]),
    }
    for field, value in changes.items():
        values[field] = values[field].astype(float) if field != "active" else values[field]
        values[field][1] = value
    return values


def fill(gp: Surrogate, n: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(n):
        gp.observe(
            rng.integers(0, P, B),
            rng.uniform(*T_BOUNDS, B),
            rng.uniform(*D_BOUNDS, B),
            (rng.random(B) < 0.5).astype(float),
            rng.random(B) < 0.8,
        )


def snapshot(gp: Surrogate):
    return gp.n_observations.copy(), gp.predict_grid(np.array([1.0, 2.0]), GRID)


def assert_unchanged(gp: Surrogate, before) -> None:
    counts, (mean, var) = before
    np.testing.assert_array_equal(gp.n_observations, counts)
    after_mean, after_var = gp.predict_grid(np.array([1.0, 2.0]), GRID)
    np.testing.assert_array_equal(after_mean, mean)
    np.testing.assert_array_equal(after_var, var)


# -- shapes and lifecycle ------------------------------------------------------------------------


def test_every_engine_is_a_checked_surrogate(make):
    assert isinstance(make(), CheckedSurrogate)


def test_shapes_of_every_prediction(make):
    gp = started(make)
    fill(gp, 5)
    times = np.array([3.0, 9.0])
    mean, var = gp.predict_grid(times, GRID)
    assert mean.shape == var.shape == (B, P, GRID.size)
    mean, cov = gp.joint_grid(times, GRID)
    assert mean.shape == (B, P, GRID.size) and cov.shape == (B, P, GRID.size, GRID.size)
    np.testing.assert_allclose(cov, np.swapaxes(cov, -1, -2), atol=1e-12)
    x = np.stack([np.full((B, P, 4), 5.0), np.broadcast_to(np.linspace(0, 5, 4), (B, P, 4))], -1)
    mean, var = gp.predict_points(x)
    assert mean.shape == var.shape == (B, P, 4) and np.all(var >= 0.0)
    mean, cov = gp.joint_points(x)
    assert mean.shape == (B, P, 4) and cov.shape == (B, P, 4, 4)
    assert len(gp.hyperparameters()) == B and all(len(row) == P for row in gp.hyperparameters())
    assert gp.n_observations.shape == (B, P) and gp.n_observations.dtype == np.int64


def test_the_prior_before_any_trial(make):
    hp = replace(PAPER_HYPERPARAMETERS, mean_constant=0.25)
    gp = started(make, hp)
    mean, var = gp.predict_grid(np.array([3.0, 9.0]), GRID)
    np.testing.assert_allclose(mean, 0.25, atol=1e-12)
    np.testing.assert_allclose(var, hp.time_outputscale + hp.distance_outputscale, atol=1e-4)
    assert gp.n_observations.sum() == 0


def test_observe_moves_only_the_observed_model(make, name):
    gp = started(make)
    before = gp.predict_grid(np.array([1.0, 6.0]), GRID)[0]
    gp.observe(**trial(active=False))
    after = gp.predict_grid(np.array([1.0, 6.0]), GRID)[0]
    assert gp.n_observations.tolist() == [[1, 0, 0], [0, 0, 0]]
    assert after[0, 0, 2] > before[0, 0, 2]  # a success at d = 2 raises the mean there
    np.testing.assert_array_equal(after[1], before[1])  # replicate 1 was inactive
    if name != "shared":  # the shared model lets position 0 inform the others
        np.testing.assert_array_equal(after[0, 1:], before[0, 1:])


def test_using_a_model_before_start_is_an_error(make):
    gp = make()
    with pytest.raises(RuntimeError, match=r"start\(\)"):
        gp.predict_grid(np.array([1.0]), GRID)
    with pytest.raises(RuntimeError, match=r"start\(\)"):
        gp.observe(**trial())


def test_start_again_forgets_every_trial(make):
    gp = started(make)
    fill(gp, 5)
    assert gp.n_observations.sum() > 0
    gp.start(1, 2, T_BOUNDS, D_BOUNDS)
    assert gp.n_observations.tolist() == [[0, 0]]
    assert gp.n_replicates == 1 and gp.n_positions == 2


@pytest.mark.parametrize(
    ("args", "field"),
    [
        ((0, P, T_BOUNDS, D_BOUNDS), "n_replicates"),
        ((-1, P, T_BOUNDS, D_BOUNDS), "n_replicates"),
        ((1.5, P, T_BOUNDS, D_BOUNDS), "n_replicates"),
        ((B, 0, T_BOUNDS, D_BOUNDS), "n_positions"),
        ((B, P, (12.0, 0.0), D_BOUNDS), "time_bounds_h"),
        ((B, P, T_BOUNDS, (0.0, np.inf)), "distance_bounds_m"),
    ],
)
def test_bad_start_arguments_are_config_errors_naming_the_field(make, args, field):
    with pytest.raises(ConfigError, match=field):
        make().start(*args)


# -- trials -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("time_h", np.nan),
        ("time_h", np.inf),
        ("time_h", 12.5),
        ("time_h", -0.1),
        ("distance_m", np.nan),
        ("distance_m", -np.inf),
        ("distance_m", 5.5),
        ("y", 0.5),
        ("y", 2.0),
        ("y", np.nan),
        ("position", 3),
        ("position", -1),
        ("position", 1.5),
        ("position", np.nan),
    ],
)
def test_bad_trials_are_input_errors_naming_field_value_and_replicate(make, field, value):
    gp = started(make)
    fill(gp, 3)
    before = snapshot(gp)
    with pytest.raises(InputDataError, match=rf"^{field}\[1\] = .*\(replicate 1\)") as raised:
        gp.observe(**trial(**{field: value}))
    assert repr(float(value)) in str(raised.value) or str(value) in str(raised.value)
    assert_unchanged(gp, before)  # not even replicate 0's valid trial was absorbed
    gp.observe(**trial(**{field: value}, active=False))  # an inactive entry is not checked
    assert gp.n_observations.sum() == before[0].sum() + 1


@pytest.mark.parametrize("field", ["position", "time_h", "distance_m", "y", "active"])
def test_trial_arrays_of_the_wrong_length_are_input_errors(make, field):
    gp = started(make)
    values = trial()
    values[field] = np.concatenate([values[field], values[field][:1]])
    with pytest.raises(InputDataError, match=rf"{field} has shape \(3,\); expected \(2,\)"):
        gp.observe(**values)
    assert gp.n_observations.sum() == 0


def test_training_data_returns_the_trials_in_order(make):
    gp = started(make)
    rng = np.random.default_rng(3)
    seen = {(b, p): [] for b in range(B) for p in range(P)}
    for _ in range(12):
        pos, t = rng.integers(0, P, B), rng.uniform(*T_BOUNDS, B)
        d, y, act = rng.uniform(*D_BOUNDS, B), (rng.random(B) < 0.5) * 1.0, rng.random(B) < 0.7
        gp.observe(pos, t, d, y, act)
        for b in np.flatnonzero(act):
            seen[(b, pos[b])].append((t[b], d[b], y[b]))
    for (b, p), rows in seen.items():
        x, y = gp.training_data(b, p)
        expected = np.array(rows).reshape(-1, 3)
        np.testing.assert_array_equal(x, expected[:, :2])
        np.testing.assert_array_equal(y, expected[:, 2])
        assert gp.n_observations[b, p] == len(rows)


@pytest.mark.parametrize(("replicate", "position"), [(B, 0), (0, P), (-1, 0), (0, -1)])
def test_training_data_out_of_range_is_an_input_error(make, replicate, position):
    with pytest.raises(InputDataError, match=r"\(replicate, position\)"):
        started(make).training_data(replicate, position)


# -- predictions ------------------------------------------------------------------------------


def test_bad_grid_inputs_are_input_errors_naming_the_field(make):
    gp = started(make)
    with pytest.raises(InputDataError, match=r"time_h\[1\] = nan"):
        gp.predict_grid(np.array([1.0, np.nan]), GRID)
    with pytest.raises(InputDataError, match=r"time_h has shape \(3,\); expected \(2,\)"):
        gp.joint_grid(np.zeros(3), GRID)
    with pytest.raises(InputDataError, match=r"distances_m\[2\] = inf"):
        gp.predict_grid(np.zeros(2), np.array([0.0, 1.0, np.inf]))
    with pytest.raises(InputDataError, match=r"distances_m has shape \(2, 3\)"):
        gp.joint_grid(np.zeros(2), np.zeros((2, 3)))


def test_bad_points_are_input_errors_naming_the_field(make):
    gp = started(make)
    with pytest.raises(InputDataError, match=r"x has shape \(2, 2, 4, 2\); expected \(2, 3, n"):
        gp.predict_points(np.zeros((B, 2, 4, 2)))
    x = np.ones((B, P, 2, 2))
    x[1, 2, 0, 1] = np.nan
    with pytest.raises(InputDataError, match=r"x\[1, 2, 0, 1\] = nan \(distance_m, replicate 1\)"):
        gp.joint_points(x)


def test_the_domain_of_predictions(make, name):
    """Exact engines predict anywhere (the kernel is defined everywhere); basis ones inside."""
    gp = started(make)
    outside = np.array([1.0, 13.0])
    if isinstance(gp, WeightSpaceSampler):
        with pytest.raises(InputDataError, match=r"time_h\[1\] = 13.0 must be finite and in"):
            gp.predict_grid(outside, GRID)
    else:
        mean, _ = gp.predict_grid(outside, GRID)
        assert np.all(np.isfinite(mean))
    assert isinstance(gp, WeightSpaceSampler) == name.startswith(("hilbert", "bernoulli"))


def test_weight_space_draws_have_the_grid_shape(make):
    gp = started(make)
    if not isinstance(gp, WeightSpaceSampler):
        pytest.skip("an exact engine draws on the grid from its joint covariance")
    z = np.zeros((4, B, P, gp.n_features))
    draws = gp.sample_grid(np.array([1.0, 2.0]), GRID, z)
    assert draws.shape == (4, B, P, GRID.size)
    np.testing.assert_allclose(draws[0], gp.predict_grid(np.array([1.0, 2.0]), GRID)[0])
    with pytest.raises(InputDataError, match="z has shape"):
        gp.sample_grid(np.array([1.0, 2.0]), GRID, z[..., :-1])


# -- hyperparameters -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"time_lengthscale_h": 0.0}, "time_lengthscale_h"),
        ({"distance_lengthscale_m": -1.0}, "distance_lengthscale_m"),
        ({"time_outputscale": -0.5}, "time_outputscale"),
        ({"mean_constant": np.nan}, "mean_constant"),
        ({"distance_outputscale": np.inf}, "distance_outputscale"),
    ],
)
def test_bad_hyperparameters_are_config_errors_naming_the_field(make, changes, field):
    bad = replace(PAPER_HYPERPARAMETERS, **changes)
    with pytest.raises(ConfigError, match=rf"initial_hyperparameters\.{field} = "):
        started(make, bad)
    gp = started(make)
    fill(gp, 4)
    before = snapshot(gp)
    hps = gp.hyperparameters()
    hps[1][2] = bad
    with pytest.raises(ConfigError, match=rf"hyperparameters\[1\]\[2\]\.{field} = "):
        gp.set_hyperparameters(hps)
    assert gp.hyperparameters() == [[PAPER_HYPERPARAMETERS] * P] * B
    assert_unchanged(gp, before)


def test_what_each_engine_accepts_differs_only_where_its_model_does(name, make):
    zero_noise = replace(PAPER_HYPERPARAMETERS, noise_variance=0.0)
    if name.startswith("hilbert"):  # works on log sigma^2
        with pytest.raises(ConfigError, match=r"noise_variance = 0.0 must be > 0"):
            started(make, zero_noise)
    else:  # the exact engines need only K + sigma^2 I > 0; the probit one has no noise
        started(make, zero_noise)
    zero_scale = replace(PAPER_HYPERPARAMETERS, time_outputscale=0.0)
    if name in ("exact", "shared"):
        started(make, zero_scale)
    else:
        with pytest.raises(ConfigError, match=r"time_outputscale = 0.0 must be > 0"):
            started(make, zero_scale)


@pytest.mark.parametrize("nesting", [[[PAPER_HYPERPARAMETERS] * P], [[PAPER_HYPERPARAMETERS]] * B])
def test_hyperparameters_of_the_wrong_nesting_are_config_errors(make, nesting):
    gp = started(make)
    with pytest.raises(ConfigError, match=r"hyperparameters must be .* 2 x 3"):
        gp.set_hyperparameters(nesting)


def test_set_hyperparameters_keeps_the_data(make):
    gp = started(make)
    fill(gp, 8)
    counts = gp.n_observations.copy()
    data = [gp.training_data(b, p) for b in range(B) for p in range(P)]
    new = GPHyperparameters(1.5, 2.0, 0.3, 0.2, 0.5, 0.1)
    gp.set_hyperparameters([[new] * P] * B)
    assert gp.hyperparameters() == [[new] * P] * B
    np.testing.assert_array_equal(gp.n_observations, counts)
    for (x0, y0), (b, p) in zip(data, [(b, p) for b in range(B) for p in range(P)], strict=True):
        x1, y1 = gp.training_data(b, p)
        np.testing.assert_array_equal(x1, x0)
        np.testing.assert_array_equal(y1, y0)
    # the posterior is the one a fresh model with the new hyperparameters reaches on the data
    fresh = started(make, new)
    fill(fresh, 8)
    mine = gp.predict_grid(np.array([2.0, 7.0]), GRID)
    theirs = fresh.predict_grid(np.array([2.0, 7.0]), GRID)
    for a, b in zip(mine, theirs, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-8, rtol=0.0)


# -- refit -----------------------------------------------------------------------------------


def test_refit_dispatches_on_the_engine_type(make, name):
    assert refit_function(type(make())).__name__ == REFITS[name]
    gp = started(make)
    fill(gp, 6)
    before = gp.hyperparameters()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # bounds wider than PAPER_BASIS resolves
        refit(gp, min_trials=10**6)  # no model has enough trials: nothing is fitted
    assert gp.hyperparameters() == before


def test_refit_fits_the_models_with_enough_trials(make, name):
    if name == "shared":
        pytest.skip("the shared model has one set per replicate; refit fits positions alone")
    gp = started(make)
    fill(gp, 60)
    counts = gp.n_observations
    min_trials = int(np.median(counts)) + 1
    assert (counts >= min_trials).any() and (counts < min_trials).any()
    before = gp.hyperparameters()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # bounds wider than PAPER_BASIS resolves
        refit(gp, min_trials=min_trials)
    after = gp.hyperparameters()
    for b in range(B):
        for p in range(P):
            changed = after[b][p] != before[b][p]
            fits = counts[b, p] >= min_trials and not name.startswith("bernoulli")
            assert changed == fits, (b, p)


def test_refit_of_an_unregistered_type_is_an_error():
    with pytest.raises(ConfigError, match="int has no registered hyperparameter fit"):
        refit_function(int)
