"""Worlds that change over days: the calendar, day types, phases, and what reads them."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from engage_cli import run_cli

from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies import strategy_from_label
from engage.system.errors import ConfigError
from engage.world.baselines import daily_baselines, optimal_expected, random_expected
from engage.world.scenario import WEEKDAYS, weekday_of
from engage.world.scenario_file import (
    builtin_scenarios,
    load_scenario,
    read_scenario_text,
    scenario_from_text,
    scenario_to_toml,
)

PAPER_TEXT = read_scenario_text("paper")[0]


def _world(extra: str):
    return scenario_from_text(PAPER_TEXT + "\n" + extra, "test.toml")


def test_a_world_without_changes_is_the_same_world_every_day(paper_world):
    assert paper_world.changes is None and not paper_world.changes_over_days
    for day in (1, 31, 365):
        assert paper_world.on_day(day) is paper_world
    assert paper_world.weekday(3) is None
    assert "changes" not in repr(paper_world)  # digests of unchanging worlds do not move


def test_the_built_ins_are_listed_and_round_trip():
    assert {"paper-swap", "paper-weekly"} <= set(builtin_scenarios())
    for name in ("paper-swap", "paper-weekly"):
        world = load_scenario(name)
        assert world.changes_over_days
        assert scenario_from_text(scenario_to_toml(world)) == world


def test_paper_swap_passes_the_surfaces_on_at_day_31():
    swap, paper = load_scenario("paper-swap"), load_scenario("paper")
    models = [p.model for p in paper.positions]
    assert [p.model for p in swap.on_day(30).positions] == models
    assert [p.model for p in swap.on_day(31).positions] == [models[1], models[2], models[0]]
    # the same three surfaces and arrivals: the exact rates do not change, the best positions do
    day31 = swap.on_day(31)
    assert random_expected(day31) == pytest.approx(random_expected(paper), rel=1e-12)
    assert optimal_expected(day31) == pytest.approx(optimal_expected(paper), rel=1e-12)
    t = np.linspace(0, 12, 7)
    assert not np.array_equal(day31.optimal_position(t), paper.optimal_position(t))


def test_paper_weekly_has_weekends_of_their_own():
    weekly = load_scenario("paper-weekly")
    days = daily_baselines(weekly, 14)
    assert [d["weekday"] for d in days[:7]] == list(WEEKDAYS)
    weekend = [d for d in days if d["weekday"] in ("saturday", "sunday")]
    weekday = [d for d in days if d["weekday"] not in ("saturday", "sunday")]
    assert len(weekend) == 4
    assert {round(d["arrivals_expected"], 6) for d in weekend} == {
        round(1.5 * weekday[0]["arrivals_expected"], 6)
    }
    saturday = weekly.on_day(6)
    assert saturday.best_distance(0, 2.0) == pytest.approx(2.5, abs=1e-6)
    assert weekly.on_day(5).best_distance(0, 2.0) == pytest.approx(1.0, abs=1e-6)


def test_phases_and_day_types_combine_the_day_type_last():
    world = _world(
        """
[calendar]
start = "friday"
[[day_types]]
name = "weekend"
weekdays = ["saturday", "sunday"]
[[day_types.positions]]
name = "entrance"
closed = true
[[phases]]
from_day = 4
[[phases.positions]]
name = "entrance"
same_as = "cinema"
[[phases.positions]]
name = "food court"
closed = true
"""
    )
    assert [world.weekday(d) for d in (1, 2, 3, 4)] == ["friday", "saturday", "sunday", "monday"]
    closed = world.on_day(2).positions[0].model
    assert closed.probability(np.array([2.0]), np.array([1.0]))[0] == 0.0
    monday = world.on_day(4)
    assert monday.positions[0].model == world.positions[2].model
    assert monday.positions[1].model.probability(np.array([6.0]), np.array([2.5]))[0] == 0.0
    assert world.on_day(9).positions[0].model == closed  # a Saturday of the phase: still weekend


def test_weekday_of_without_a_calendar():
    assert weekday_of(None, 5) is None


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ('[calendar]\nstart = "funday"', "calendar.start = 'funday': must be a weekday"),
        ('[calendar]\nstart = "satruday"', "did you mean 'saturday'"),
        (
            '[[day_types]]\nname = "w"\nweekdays = ["sunday"]\n[day_types.arrivals]\nknots_h = [0.0, 12.0]\nrates = [0.1, 0.1]',  # noqa: E501
            "a [calendar]",
        ),
        (
            '[calendar]\nstart = "monday"\n[[day_types]]\nname = "w"\nweekdays = ["sunday"]',
            "arrivals and/or positions of its own",
        ),
        (
            '[calendar]\nstart = "monday"\n[[day_types]]\nname = "a"\nweekdays = ["sunday"]\n[[day_types.positions]]\nname = "cinema"\nclosed = true\n[[day_types]]\nname = "b"\nweekdays = ["sunday"]\n[[day_types.positions]]\nname = "cinema"\nclosed = true',  # noqa: E501
            "sunday is 'a''s",
        ),
        (
            '[[phases]]\nfrom_day = 1\n[[phases.positions]]\nname = "cinema"\nclosed = true',
            "an integer >= 2",
        ),
        (
            '[[phases]]\nfrom_day = 5\n[[phases.positions]]\nname = "cinema"\nclosed = true\n[[phases]]\nfrom_day = 5\n[[phases.positions]]\nname = "cinema"\nclosed = true',  # noqa: E501
            "a day after the phase before's (5)",
        ),
        (
            '[[phases]]\nfrom_day = 5\n[[phases.positions]]\nname = "gym"\nclosed = true',
            "one of the world's positions: entrance, food court, cinema",
        ),
        (
            '[[phases]]\nfrom_day = 5\n[[phases.positions]]\nname = "cinema"\nsame_as = "gym"',
            "same_as = 'gym'",
        ),
        (
            '[[phases]]\nfrom_day = 5\n[[phases.positions]]\nname = "cinema"',
            "exactly one of bumps, grid, same_as, closed",
        ),
        (
            '[[phases]]\nfrom_day = 5\n[[phases.positions]]\nname = "cinema"\nclosed = false',
            "true (the position is closed",
        ),
        ("[[phases]]\nfrom_day = 5", "arrivals and/or positions that change"),
        (
            "[[phases]]\nfrom_day = 5\n[phases.arrivals]\nknots_h = [0.0, 12.0]\nrates = [0.1, -0.1]",  # noqa: E501
            "phases[0].arrivals.rates[1]",
        ),
    ],
)
def test_bad_changes_are_refused_naming_the_field(extra, match):
    with pytest.raises(ConfigError, match=re.escape(match)):
        _world(extra)


def test_a_simulation_meets_each_days_world():
    """On paper-swap, the logged truth of day 31 is the swapped world's."""
    swap = load_scenario("paper-swap")
    log = simulate(
        swap, strategy_from_label("random"), SimulationConfig(n_days=32, n_replicates=2, seed=1)
    )
    for day in (30, 31):
        rows = log[log.day == day]
        world = swap.on_day(day)
        p = world.probability(
            rows.position.to_numpy() - 1, rows.time_h.to_numpy(), rows.distance_m.to_numpy()
        )
        np.testing.assert_allclose(rows.p_true.to_numpy(), p, rtol=0, atol=0)
    # days before the swap are the paper world's own draws
    paper = simulate(
        load_scenario("paper"),
        strategy_from_label("random"),
        SimulationConfig(n_days=30, n_replicates=2, seed=1),
    )
    early = log[log.day <= 30].reset_index(drop=True)
    np.testing.assert_array_equal(early.distance_m.to_numpy(), paper.distance_m.to_numpy())
    np.testing.assert_array_equal(early.p_true.to_numpy(), paper.p_true.to_numpy())


def test_the_oracle_follows_each_days_world():
    swap = load_scenario("paper-swap")
    log = simulate(
        swap, strategy_from_label("oracle"), SimulationConfig(n_days=32, n_replicates=1, seed=2)
    )
    for day in (30, 31):
        rows = log[log.day == day]
        best = swap.on_day(day).optimal_position(rows.time_h.to_numpy()) + 1
        assert (rows.position.to_numpy() == best).mean() > 0.95  # decisions at interval starts


def test_engage_scenario_days_json_and_text():
    done = run_cli("scenario", "--scenario", "paper-weekly", "--days", "7", "--json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["changes_over_days"] is True and out["day_1_weekday"] == "monday"
    assert [d["day"] for d in out["days"]] == list(range(1, 8))
    assert out["days"][5]["weekday"] == "saturday"
    assert set(out["days"][0]) == {
        "day",
        "weekday",
        "random_expected",
        "optimal_expected",
        "arrivals_expected",
    }
    text = run_cli("scenario", "--scenario", "paper-weekly", "--days", "7")
    assert text.returncode == 0 and "saturday" in text.stdout
    bad = run_cli("scenario", "--scenario", "paper", "--days", "0")
    assert bad.returncode == 2 and "--days" in bad.stderr


def test_drift_moves_a_bump_day_by_day():
    world = _world(
        """
[[drift]]
position = "entrance"
time_h_per_day = 0.1
peak_per_day = -0.05
[[drift]]
position = "cinema"
bump = 0
distance_width_m_per_day = -0.5
"""
    )
    assert world.changes_over_days
    assert world.on_day(1).positions == world.positions  # as written on day 1
    day11 = world.on_day(11).positions
    assert day11[0].model.bumps[0].time_h == pytest.approx(3.0)
    assert day11[0].model.bumps[0].peak == pytest.approx(0.4)
    assert world.on_day(40).positions[0].model.bumps[0].peak == 0.0  # kept in [0, 1]
    assert day11[2].model.bumps[0].distance_width_m == pytest.approx(1e-3)  # the narrowest
    assert day11[1] == world.positions[1]  # the food court does not drift
    assert scenario_from_text(scenario_to_toml(world)) == world
    days = daily_baselines(world, 11)
    assert days[10]["optimal_expected"] < days[0]["optimal_expected"]


def test_a_phase_replaces_a_drifting_surface():
    world = _world(
        """
[[drift]]
position = "entrance"
time_h_per_day = 0.1
[[phases]]
from_day = 5
[[phases.positions]]
name = "entrance"
same_as = "food court"
"""
    )
    assert world.on_day(4).positions[0].model.bumps[0].time_h == pytest.approx(2.3)
    assert world.on_day(6).positions[0].model == world.positions[1].model


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ('[[drift]]\nposition = "gym"\ntime_h_per_day = 0.1', "drift[0].position = 'gym'"),
        (
            '[[drift]]\nposition = "entrance"\nbump = 1\ntime_h_per_day = 0.1',
            "a bump index in 0..0",
        ),
        ('[[drift]]\nposition = "entrance"', "a change a day"),
        ('[[drift]]\nposition = "entrance"\ntime_h_per_day = "fast"', "drift[0].time_h_per_day"),
        ('[[drift]]\nposition = "entrance"\nspeed = 1.0', "speed"),
        (
            '[[drift]]\nposition = "entrance"\npeak_per_day = 0.1\n'
            '[[drift]]\nposition = "entrance"\ntime_h_per_day = 0.1',
            "each bump in one [[drift]] table",
        ),
    ],
)
def test_bad_drift_is_refused_naming_the_field(extra, match):
    with pytest.raises(ConfigError, match=re.escape(match)):
        _world(extra)


def test_a_measured_grid_cannot_drift():
    text = read_scenario_text("flat")[0]
    grid = next(p.name for p in load_scenario("flat").positions if not hasattr(p.model, "bumps"))
    with pytest.raises(ConfigError, match="a measured grid cannot drift"):
        scenario_from_text(text + f'\n[[drift]]\nposition = "{grid}"\ntime_h_per_day = 0.1\n')
