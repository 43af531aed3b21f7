"""A Learner driven with the simulator's people reproduces `engage simulate --replicates 1`."""

from __future__ import annotations

import pandas as pd
import pytest

from engage.cli.main import main
from engage.robot import Learner
from engage.robot.people import SimulatedPeople
from engage.runs.simulation import LOG_COLUMNS, SimulationConfig, simulate
from engage.strategies.registry import strategy_from_label
from engage.world.scenario_file import load_scenario, scenario_from_text


def _robot_log(tmp_path, label, scenario_source, scenario, days, seed):
    with Learner.create(tmp_path / "robot", label, scenario=scenario_source, seed=seed) as robot:
        SimulatedPeople(scenario, seed=seed).run(robot, range(1, days + 1))
        return robot.trial_log()


def _same(robot: pd.DataFrame, sim: pd.DataFrame) -> None:
    assert list(robot.columns) == list(LOG_COLUMNS)
    assert robot["p_true"].isna().all()  # a robot does not know the truth
    columns = [c for c in LOG_COLUMNS if c != "p_true"]
    pd.testing.assert_frame_equal(
        robot[columns].reset_index(drop=True),
        sim[columns].reset_index(drop=True),
        check_categorical=False,
        check_exact=True,
    )


@pytest.mark.parametrize("label", ["paper-mixed", "paper-mixed:preset=fitted", "ucb", "thompson"])
def test_trial_for_trial_on_the_paper_world(tmp_path, label):
    scenario = load_scenario("paper")
    robot = _robot_log(tmp_path, label, "paper", scenario, days=2, seed=11)
    sim = simulate(scenario, strategy_from_label(label), SimulationConfig(n_days=2, seed=11))
    _same(robot, sim)


def test_trial_for_trial_on_another_world_via_the_cli(tmp_path, other_world):
    """Against the command line itself, on a 4-position, 16-hour world."""
    scenario = scenario_from_text(other_world.read_text())
    robot = _robot_log(tmp_path, "paper-mixed:engine=exact", other_world, scenario, 2, seed=5)
    out = tmp_path / "sim.parquet"
    args = ["simulate", "--scenario", str(other_world), "--strategy", "paper-mixed:engine=exact"]
    assert main([*args, "--days", "2", "--replicates", "1", "--seed", "5", "--out", str(out)]) == 0
    _same(robot, pd.read_parquet(out))
