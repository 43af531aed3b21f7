import numpy as np
import pandas as pd
import pytest

from engage.analysis.intervals import mean_interval
from engage.analysis.summary import daily_rates, overall_rates
from engage.runs.simulation import LOG_COLUMNS, SimulationConfig, simulate
from engage.strategies import OracleStrategy, RandomStrategy
from engage.strategies.base import Decision
from engage.system.errors import ConfigError
from engage.world.baselines import arrivals_per_day_expected, optimal_expected, random_expected


def run(world, strategy, **kw):
    return simulate(world, strategy, SimulationConfig(**kw))


def test_log_columns_and_types(paper_world):
    log = run(paper_world, RandomStrategy(), n_days=2, n_replicates=3)
    assert tuple(log.columns) == LOG_COLUMNS
    assert log["position"].between(1, 3).all()
    assert log["distance_m"].between(0, 5).all()
    assert log["time_h"].between(0, 12).all()
    assert log["success"].dtype == bool
    np.testing.assert_allclose(log["position_prob"], 1 / 3)
    np.testing.assert_allclose(log["distance_density"], 1 / 5)
    assert set(log["position_branch"]) == {"uniform"} == set(log["distance_branch"])
    for _, g in log.groupby("replicate"):
        assert g["trial"].tolist() == list(range(len(g)))
        assert g["time_h"].groupby(g["day"]).apply(lambda s: s.is_monotonic_increasing).all()


class _LongBranchNames(RandomStrategy):
    """Random choices logged under branch names longer than the loop's 16 characters, as a list."""

    name = "long-branches"

    def choose_position(self, time_h, u):
        decision = super().choose_position(time_h, u)
        names = ["position-branch-number-" + str(int(v)) for v in decision.value]
        return Decision(decision.value, decision.probability, np.array(names, dtype=object))

    def choose_distance(self, position, time_h, u):
        decision = super().choose_distance(position, time_h, u)
        names = np.full(len(position), "a-distance-branch-of-33-characters")
        return Decision(decision.value, decision.probability, names)


def test_branch_names_are_logged_whole_whatever_their_length_and_type(other_scenario):
    log = run(other_scenario, _LongBranchNames(), n_days=2, n_replicates=3)
    expected = ["position-branch-number-" + str(p - 1) for p in log["position"]]
    assert log["position_branch"].astype(str).tolist() == expected
    assert set(log["distance_branch"]) == {"a-distance-branch-of-33-characters"}
    assert list(log["position_branch"].cat.categories) == sorted(set(expected))


def test_time_is_on_the_step_grid(paper_world):
    log = run(paper_world, RandomStrategy(), n_days=1, n_replicates=2, step_minutes=1.0)
    minutes = log["time_h"].to_numpy() * 60
    np.testing.assert_allclose(minutes, np.round(minutes), atol=1e-9)


def test_same_seed_same_log_and_different_seed_differs(paper_world):
    a = run(paper_world, RandomStrategy(), n_days=3, n_replicates=2, seed=5)
    b = run(paper_world, RandomStrategy(), n_days=3, n_replicates=2, seed=5)
    c = run(paper_world, RandomStrategy(), n_days=3, n_replicates=2, seed=6)
    pd.testing.assert_frame_equal(a, b)
    assert len(a) != len(c) or not a["distance_m"].equals(c["distance_m"])


def test_a_replicate_does_not_depend_on_its_batch(paper_world):
    config = SimulationConfig(n_days=3, n_replicates=4, seed=1)
    full = simulate(paper_world, RandomStrategy(), config)
    part = simulate(paper_world, RandomStrategy(), config, replicates=[2, 3])
    expected = full[full["replicate"] >= 2].reset_index(drop=True)
    pd.testing.assert_frame_equal(part, expected)


def test_strategies_meet_the_same_people(paper_world):
    a = run(paper_world, RandomStrategy(), n_days=2, n_replicates=2)
    b = run(paper_world, OracleStrategy(), n_days=2, n_replicates=2)
    np.testing.assert_array_equal(a["time_h"], b["time_h"])


def test_positions_are_shared_within_a_decision_interval(paper_world):
    log = run(
        paper_world, RandomStrategy(), n_days=5, n_replicates=3, position_interval_minutes=60.0
    )
    hour = np.floor(log["time_h"] * 60 / 60).astype(int)
    per_hour = log.groupby([log["replicate"], log["day"], hour])["position"].nunique()
    assert per_hour.max() == 1
    # and with decisions every step, positions change within the hour
    log = run(paper_world, RandomStrategy(), n_days=5, n_replicates=3)
    hour = np.floor(log["time_h"]).astype(int)
    assert log.groupby([log["replicate"], log["day"], hour])["position"].nunique().max() > 1


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_days": 0},
        {"n_days": -3},
        {"n_replicates": 0},
        {"seed": -1},
        {"step_minutes": 0.0},
        {"step_minutes": 1.0, "position_interval_minutes": 1.5},
    ],
)
def test_config_validation(kwargs):
    with pytest.raises(ConfigError):
        SimulationConfig(**kwargs)


def test_paper_scale_baselines_match_exact_expectations(paper_world):
    """Must show: 300 x 60 days of random and oracle within 1 point; approaches within 3."""
    for strategy, exact in (
        (RandomStrategy(), random_expected),
        (OracleStrategy(), optimal_expected),
    ):
        log = run(paper_world, strategy, n_days=60, n_replicates=300)
        rate = mean_interval(overall_rates(log)["success_rate"]).mean
        assert abs(rate - exact(paper_world)) < 0.01
        per_day = daily_rates(log)["approaches"].mean()
        assert abs(per_day - arrivals_per_day_expected(paper_world)) < 3


def test_a_day_that_is_not_a_whole_number_of_steps():
    """Position decisions near the end of a 12.09-hour day stay inside the day (a generated
    world's day length is any number of hours; this world's last decision fell at 12.0917 h)."""
    from engage.strategies import strategy_from_label
    from engage.world.family import WorldSpec, generate_world

    spec = WorldSpec(n_positions=(4, 6), day_length_h=(8.0, 16.0), max_distance_m=(3.0, 5.0))
    world = generate_world(1, spec)
    assert world.time_bounds_h == (0.0, 12.09)
    log = run(world, strategy_from_label("paper-mixed"), n_days=10, n_replicates=10)
    assert log.time_h.max() <= 12.09
