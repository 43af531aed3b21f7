import numpy as np
import pandas as pd
import pytest

from engage.strategies.base import Decision
from engage.strategies.grid import (
    DistanceGrid,
    GridPosterior,
    LearningStrategy,
    at_position,
    best_position,
)
from engage.system.errors import ConfigError


class Greedy(LearningStrategy):
    """The smallest concrete learning strategy: argmax of the mean."""

    name = "greedy-test"
    description = "test only"

    def choose_position(self, time_h, u):
        position = best_position(self.grid_posterior(time_h).mean)
        return Decision(position, np.ones(len(position)), np.full(len(position), "mean"))

    def choose_distance(self, position, time_h, u):
        mean = at_position(self.grid_posterior(time_h).mean, position)
        d = self.grid_.distances[mean.argmax(-1)]
        return Decision(d, np.full(len(d), np.inf), np.full(len(d), "mean"))


def _stub(make_stub, n_grid=6):
    mean = np.array([np.linspace(0, 1, n_grid), np.full(n_grid, 0.2), np.zeros(n_grid)])
    var = np.array([np.full(n_grid, 0.04), np.full(n_grid, -1e-15), np.ones(n_grid)])
    return make_stub(mean, var=var)


def test_distance_grid_default_is_51_points_spanning_d():
    grid = DistanceGrid((0.0, 5.0))
    assert grid.n_points == 51
    np.testing.assert_allclose(grid.distances, np.arange(51) * 0.1, atol=1e-12)
    assert grid.width == 5.0


@pytest.mark.parametrize("n_points", [1, 0, 2.5, True, "51"])
def test_distance_grid_rejects_bad_sizes(n_points):
    with pytest.raises(ConfigError, match="n_grid"):
        DistanceGrid((0.0, 5.0), n_points)


def test_distance_grid_rejects_bad_bounds():
    with pytest.raises(ConfigError, match="distance_bounds_m"):
        DistanceGrid((5.0, 0.0))


def test_surrogate_is_copied_and_reset_at_each_start(paper_world, make_stub):
    stub = _stub(make_stub)
    strategy = Greedy(stub, n_grid=6)
    strategy.start(paper_world, 2)
    assert strategy.surrogate_ is not stub
    assert not hasattr(stub, "counts"), "the instance passed in must not be started"
    strategy.observe(
        np.array([0, 2]), np.array([1.0, 2.0]), np.array([0.5, 1.0]),
        np.array([True, False]), np.array([True, True]),
    )  # fmt: skip
    assert strategy.n_trials.tolist() == [1, 1]
    first = strategy.surrogate_
    strategy.start(paper_world, 3)
    assert strategy.surrogate_ is not first
    assert strategy.n_trials.tolist() == [0, 0, 0]


def test_learner_builds_a_new_surrogate_each_start_and_refits(paper_world):
    from engage.surrogates import ExactIncrementalGP, LearnerConfig

    strategy = Greedy(learner=LearnerConfig(preset="fitted", engine="exact", min_trials_to_fit=3))
    strategy.start(paper_world, 1)
    first = strategy.surrogate_
    assert isinstance(first, ExactIncrementalGP)
    rng = np.random.default_rng(0)
    for _ in range(20):
        strategy.observe(
            np.array([0]),
            rng.uniform(0, 12, 1),
            rng.uniform(0, 5, 1),
            rng.random(1) < 0.5,
            np.array([True]),
        )
    before = strategy.surrogate_.hyperparameters()[0][0]
    strategy.end_day(1)
    assert strategy.surrogate_.hyperparameters()[0][0] != before  # refitted after day 1
    strategy.start(paper_world, 1)
    assert strategy.surrogate_ is not first


def test_default_learner_uses_the_default_preset(paper_world):
    from engage.strategies.mixed import PaperMixedStrategy
    from engage.surrogates import FITTED_START, PAPER_HYPERPARAMETERS

    greedy = Greedy()
    greedy.start(paper_world, 1)
    assert greedy.surrogate_.hyperparameters()[0][0] == FITTED_START
    paper = PaperMixedStrategy()
    paper.start(paper_world, 1)
    assert paper.surrogate_.hyperparameters()[0][0] == PAPER_HYPERPARAMETERS


def test_observe_forwards_outcomes_as_floats_and_respects_active(paper_world, make_stub):
    strategy = Greedy(_stub(make_stub), n_grid=6)
    strategy.start(paper_world, 3)
    strategy.observe(
        np.array([0, 1, 2]), np.array([1.0, 2.0, 3.0]), np.array([0.5, 1.0, 1.5]),
        np.array([True, False, True]), np.array([True, True, False]),
    )  # fmt: skip
    position, time_h, distance, y, active = strategy.surrogate_.trials[-1]
    assert y.tolist() == [1.0, 0.0, 1.0] and y.dtype == np.float64
    assert active.tolist() == [True, True, False]
    assert strategy.surrogate_.counts.tolist() == [[1, 0, 0], [0, 1, 0], [0, 0, 0]]
    assert strategy.n_trials.tolist() == [1, 1, 0]


def test_grid_posterior_shapes_std_and_times(paper_world, make_stub):
    stub = _stub(make_stub)
    strategy = Greedy(stub, n_grid=6)
    strategy.start(paper_world, 4)
    time_h = np.array([1.0, 2.0, 3.0, 4.0])
    post = strategy.grid_posterior(time_h)
    assert isinstance(post, GridPosterior)
    assert post.mean.shape == post.std.shape == (4, 3, 6)
    np.testing.assert_allclose(post.std[:, 0], 0.2)
    assert (post.std[:, 1] == 0).all(), "rounding-negative variances are clipped to 0"
    np.testing.assert_array_equal(strategy.surrogate_.times_seen[-1], time_h)
    np.testing.assert_allclose(post.upper(2.0)[0, 0], np.linspace(0, 1, 6) + 0.4)
    mean, cov = strategy.grid_joint(time_h)
    assert mean.shape == (4, 3, 6) and cov.shape == (4, 3, 6, 6)


def test_helpers_take_the_first_of_ties():
    score = np.array([[[0.0, 1.0], [1.0, 0.5]], [[0.0, 0.0], [0.0, 0.0]]])  # B=2, P=2, G=2
    assert best_position(score).tolist() == [0, 0]
    assert at_position(score, np.array([1, 0])).tolist() == [[1.0, 0.5], [0.0, 0.0]]


def test_greedy_decisions_follow_the_stub(paper_world, make_stub):
    strategy = Greedy(_stub(make_stub), n_grid=6)
    strategy.start(paper_world, 2)
    position = strategy.choose_position(np.zeros(2), np.zeros((2, 4)))
    assert position.value.tolist() == [0, 0]
    distance = strategy.choose_distance(position.value, np.zeros(2), np.zeros((2, 4)))
    assert distance.value.tolist() == [5.0, 5.0]


def test_hyperparameter_trace_records_each_refit(paper_world):
    from engage.runs.simulation import SimulationConfig, simulate
    from engage.surrogates import LearnerConfig

    strategy = Greedy(learner=LearnerConfig(preset="fitted", engine="fast", min_trials_to_fit=5))
    simulate(paper_world, strategy, SimulationConfig(n_days=3, n_replicates=2))
    trace = strategy.hyperparameter_trace()
    assert sorted(trace["day"].unique()) == [1, 2, 3]
    assert len(trace) == 3 * 2 * 3
    assert trace["time_lengthscale_h"].between(1.0, 10.0).all()
    paper = Greedy(learner=LearnerConfig(preset="paper"))
    simulate(paper_world, paper, SimulationConfig(n_days=2, n_replicates=1))
    assert paper.hyperparameter_trace().empty


def test_grid_posterior_is_evaluated_once_per_step_until_the_next_observation(
    paper_world, make_stub
):
    stub = _stub(make_stub)
    strategy = Greedy(stub, n_grid=6)
    strategy.start(paper_world, 2)
    time_h = np.array([1.0, 2.0])
    first = strategy.grid_posterior(time_h)
    assert strategy.grid_posterior(time_h.copy()) is first, "same times: the cached posterior"
    assert len(strategy.surrogate_.times_seen) == 1
    strategy.grid_posterior(np.array([1.0, 2.5]))
    assert len(strategy.surrogate_.times_seen) == 2, "other times: evaluated again"
    strategy.grid_posterior(np.array([1.0, 2.5]))
    strategy.observe(
        np.array([0, 1]), time_h, np.array([0.5, 1.0]), np.array([True, False]),
        np.array([True, True]),
    )  # fmt: skip
    strategy.grid_posterior(np.array([1.0, 2.5]))
    assert len(strategy.surrogate_.times_seen) == 3, "an observation invalidates the cache"
    strategy.clear_cache()
    strategy.grid_posterior(np.array([1.0, 2.5]))
    assert len(strategy.surrogate_.times_seen) == 4
    strategy.grid_joint(time_h)
    strategy.grid_joint(time_h)
    assert len(strategy.surrogate_.times_seen) == 5, "the joint posterior is cached on its own"


class _Uncached(Greedy):
    def cached(self, name, compute, *key):
        return compute()


@pytest.mark.parametrize("name", ["paper-mixed", "ucb", "thompson"])
def test_the_step_cache_does_not_change_a_simulation(paper_world, name):
    """Logs with the cache equal logs that recompute every evaluation (fast and exact engines)."""
    from engage.runs.simulation import SimulationConfig, simulate
    from engage.strategies import STRATEGIES
    from engage.surrogates import LearnerConfig

    cls = STRATEGIES[name]
    uncached = type("Uncached", (cls,), {"cached": _Uncached.cached})
    config = SimulationConfig(n_days=2, n_replicates=3, seed=4)
    for engine in ("fast", "exact"):
        learner = LearnerConfig(preset="paper", engine=engine)
        a = simulate(paper_world, cls(learner=learner), config)
        b = simulate(paper_world, uncached(learner=learner), config)
        b["strategy"] = a["strategy"]
        pd.testing.assert_frame_equal(a, b)


def test_refit_invalidates_the_cache(paper_world):
    from engage.surrogates import LearnerConfig

    strategy = Greedy(learner=LearnerConfig(preset="fitted", engine="fast", min_trials_to_fit=1))
    strategy.start(paper_world, 1)
    rng = np.random.default_rng(0)
    for _ in range(30):
        strategy.observe(
            rng.integers(0, 3, 1), rng.uniform(0, 12, 1), rng.uniform(0, 5, 1),
            rng.random(1) < 0.5, np.ones(1, bool),
        )  # fmt: skip
    t = np.array([6.0])
    before = strategy.grid_posterior(t)
    strategy.end_day(1)
    after = strategy.grid_posterior(t)
    assert after is not before
    assert not np.allclose(after.mean, before.mean)


@pytest.mark.parametrize("n_grid", [1, 2.5, True])
def test_learning_strategy_refuses_a_bad_grid_at_construction(n_grid):
    with pytest.raises(ConfigError, match=f"n_grid = {n_grid!r}: must be an integer >= 2"):
        Greedy(n_grid=n_grid)
