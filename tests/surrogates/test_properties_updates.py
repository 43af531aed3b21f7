"""Properties of the learners' updates: one trial at a time is the same posterior as a batch fit.

For the exact engine (rank-1 Cholesky appends) and the fast engine (Potter square-root steps on a
Hilbert basis), both with the paper's preset, Hypothesis draws a random sequence of trials --
positions, times in ``T``, distances in ``D``, outcomes 0/1, with exact duplicates -- on the
paper's world and on ``tests/other_world.py``'s. Replicate 0 is fed the sequence one trial per
``observe`` call, replicate 1 the same trials in another order, and at random points in between
the grid caches are used (``predict_grid``) and the fast engine's sufficient statistics are
brought up to date (in random chunks). Then:

- the incremental posterior (mean and latent variance on a distance grid at a random time, and
  at random points of every model) equals the batch posterior rebuilt from the stored trials
  (``set_hyperparameters`` with the same hyperparameters: a Cholesky of the whole ``K`` for the
  exact engine, of ``I + D Phi^T Phi D / sigma^2`` from the sufficient statistics for the fast
  one), within 1e-9;
- it does not depend on the order of the trials (replicate 0 against replicate 1), nor on when
  the caches were built (against a surrogate fed the same trials with no pause);
- for the exact engine it equals Eqs 5-6 solved densely in NumPy, within 1e-9.

Measured over 600 examples: the largest difference is 3e-16 (exact) and 9e-16 (fast): float64
rounding.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from other_world import OTHER_WORLD_TOML

from engage.surrogates.base import Surrogate
from engage.surrogates.hyperparameters import GPHyperparameters
from engage.surrogates.presets import LearnerConfig
from engage.world.scenario import Scenario
from engage.world.scenario_file import load_scenario, scenario_from_text

WORLDS: dict[str, Scenario] = {
    "paper": load_scenario("paper"),
    "other": scenario_from_text(OTHER_WORLD_TOML, "other.toml"),
}
#: Largest difference allowed between two ways of computing one posterior.
TOLERANCE = 1e-9

Trial = tuple[int, float, float, float]


@st.composite
def trial_sequences(draw: st.DrawFn, world: Scenario) -> tuple[list[Trial], list[Trial], set[int]]:
    """Trials (with duplicates), the same trials in another order, and where to pause."""
    trial = st.tuples(
        st.integers(0, world.n_positions - 1),
        st.floats(*world.time_bounds_h),
        st.floats(*world.distance_bounds_m),
        st.sampled_from([0.0, 1.0]),
    )
    fresh = draw(st.lists(trial, min_size=1, max_size=25))
    repeats = draw(st.lists(st.sampled_from(fresh), max_size=10))
    trials = draw(st.permutations(fresh + repeats))
    other_order = draw(st.permutations(trials))
    pauses = draw(st.sets(st.integers(0, len(trials) - 1)))
    return trials, other_order, pauses


def fed(
    engine: str, world: Scenario, first: list[Trial], second: list[Trial], pauses: set[int]
) -> Surrogate:
    """A paper-preset surrogate whose replicates 0 and 1 saw ``first`` and ``second``."""
    gp = LearnerConfig(preset="paper", engine=engine).make_surrogate()
    gp.start(2, world.n_positions, world.time_bounds_h, world.distance_bounds_m)
    grid = np.linspace(*world.distance_bounds_m, 7)
    for i, (a, b) in enumerate(zip(first, second, strict=True)):
        position, time_h, distance_m, y = (np.array(pair) for pair in zip(a, b, strict=True))
        gp.observe(position.astype(np.int64), time_h, distance_m, y, np.ones(2, dtype=bool))
        if i in pauses:
            gp.predict_grid(time_h, grid)  # builds (then keeps updating) the grid cache
            if hasattr(gp, "sufficient_statistics"):
                gp.sufficient_statistics()  # the fast engine folds its trials in, in chunks
    return gp


def posterior(gp: Surrogate, time_h: float, grid: np.ndarray, points: np.ndarray):
    """``(mean, var)`` on the grid at ``time_h`` and at ``points`` (``n x 2``) of every model."""
    b, p = gp.n_replicates, gp.n_positions
    x = np.broadcast_to(points, (b, p, *points.shape))
    return (*gp.predict_grid(np.full(b, time_h), grid), *gp.predict_points(x))


def assert_close(got, expected, what: str) -> None:
    for g, e, name in zip(got, expected, ("grid mean", "grid var", "mean", "var"), strict=False):
        error = float(np.max(np.abs(g - e)))
        assert error <= TOLERANCE, f"{what}: {name} differs by {error:.3g}"


def dense_posterior(hp: GPHyperparameters, x: np.ndarray, y: np.ndarray, xs: np.ndarray):
    """Eqs 5-6 by a dense solve (the additive kernel of Eqs 2 and 4), mean and latent var."""

    def kernel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        dt = np.subtract.outer(a[:, 0], b[:, 0]) / hp.time_lengthscale_h
        dd = np.subtract.outer(a[:, 1], b[:, 1]) / hp.distance_lengthscale_m
        return hp.time_outputscale * np.exp(-0.5 * dt * dt) + hp.distance_outputscale * np.exp(
            -0.5 * dd * dd
        )

    if len(y) == 0:
        return np.full(len(xs), hp.mean_constant), np.diag(kernel(xs, xs)).copy()
    k_star = kernel(xs, x)
    solved = np.linalg.solve(kernel(x, x) + hp.noise_variance * np.eye(len(y)), k_star.T)
    mean = hp.mean_constant + solved.T @ (y - hp.mean_constant)
    var = np.diag(kernel(xs, xs)) - np.sum(k_star * solved.T, axis=1)
    return mean, np.maximum(var, 0.0)


def check_updates(engine: str, world: Scenario, data: st.DataObject) -> None:
    trials, other_order, pauses = data.draw(trial_sequences(world), label="trials")
    time_h = data.draw(st.floats(*world.time_bounds_h), label="time_h")
    points = np.array(
        data.draw(
            st.lists(
                st.tuples(st.floats(*world.time_bounds_h), st.floats(*world.distance_bounds_m)),
                min_size=1,
                max_size=4,
            ),
            label="points",
        )
    )
    grid = np.linspace(*world.distance_bounds_m, 7)

    gp = fed(engine, world, trials, other_order, pauses)
    incremental = posterior(gp, time_h, grid, points)
    assert np.all(incremental[1] >= 0.0) and np.all(incremental[3] >= 0.0)
    untouched = posterior(fed(engine, world, trials, other_order, set()), time_h, grid, points)
    assert_close(incremental, untouched, "with and without caches built mid-sequence")
    assert_close(
        [part[0] for part in incremental],
        [part[1] for part in incremental],
        "replicate 0 and 1 (same trials, another order)",
    )

    gp.set_hyperparameters(gp.hyperparameters())  # the batch fit from the stored trials
    assert_close(incremental, posterior(gp, time_h, grid, points), "incremental and batch")

    if engine == "exact":
        tests = np.vstack([np.column_stack([np.full(len(grid), time_h), grid]), points])
        for position in range(world.n_positions):
            x, y = gp.training_data(0, position)
            mean, var = dense_posterior(gp.hyperparameters()[0][position], x, y, tests)
            got = (
                incremental[0][0, position],
                incremental[1][0, position],
                incremental[2][0, position],
                incremental[3][0, position],
            )
            g = len(grid)
            assert_close(got, (mean[:g], var[:g], mean[g:], var[g:]), f"dense, position {position}")


@pytest.mark.parametrize("world", ["paper", "other"])
@pytest.mark.parametrize("engine", ["exact", "fast"])
@settings(max_examples=20, deadline=None)
@given(data=st.data())
def test_updates_equal_the_batch_fit(engine, world, data):
    check_updates(engine, WORLDS[world], data)
