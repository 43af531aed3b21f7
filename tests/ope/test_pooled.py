"""engage.ope.pooled: one estimate and one interval over many robots' logs."""

from __future__ import annotations

import numpy as np
import pytest

from engage.ope import evaluate, true_value
from engage.ope.logdata import ope_log
from engage.ope.pooled import POOLED, pool
from engage.ope.targets import fit_target
from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies import strategy_from_label
from engage.system.errors import ConfigError


@pytest.fixture(scope="module")
def fleet_log(paper_world):
    config = SimulationConfig(n_days=6, n_replicates=6, seed=11)
    return simulate(paper_world, strategy_from_label("paper-mixed"), config)


@pytest.fixture(scope="module")
def robots(fleet_log, paper_world):
    return evaluate(fleet_log, paper_world, "greedy", 3, n_boot=300, interval="bootstrap")


def test_the_pooled_estimate_is_the_robots_average(robots):
    fleet = pool(robots, n_boot=300, interval="bootstrap")
    assert fleet.replicate == POOLED and fleet.interval == "bootstrap"
    assert fleet.n_trials == sum(r.n_trials for r in robots)
    assert fleet.n_days == sum(r.n_days for r in robots)
    for name, interval in fleet.estimates.items():
        assert interval.mean == pytest.approx(np.mean([r.estimates[name].mean for r in robots]))
        assert interval.low <= interval.mean <= interval.high
        # six robots' days: narrower than a robot's own interval on average
        widths = [r.estimates[name].high - r.estimates[name].low for r in robots]
        assert interval.high - interval.low < np.mean(widths)


def test_the_betting_interval_covers_the_robots_average_value(fleet_log, paper_world, robots):
    data = ope_log(fleet_log, paper_world)
    truth = true_value(fit_target("greedy", paper_world, data, 3)).mean()
    fleet = pool(robots, n_boot=300, interval="betting")
    assert fleet.interval == "betting"
    assert all(iv.low == fleet.betting.low for iv in fleet.estimates.values())
    assert fleet.betting.low <= truth <= fleet.betting.high


def test_warnings_are_counted_per_robot(robots):
    fleet = pool(robots, n_boot=200)
    warned = sum(bool(r.warnings) for r in robots)
    if warned:
        assert any("robots warned" in w for w in fleet.warnings)
    assert fleet.interval == ("betting" if fleet.warnings else "bootstrap")


def test_refusals(robots, fleet_log, paper_world):
    with pytest.raises(ConfigError, match="none to pool"):
        pool([])
    other = evaluate(fleet_log, paper_world, "random", 3, n_boot=100, replicates=[0])
    with pytest.raises(ConfigError, match="one target and one D"):
        pool([robots[0], other[0]])
    with pytest.raises(ConfigError, match="interval"):
        pool(robots, interval="normal")
