"""engage.analysis.change and the dynamic regret: how a learner meets a world that changes."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from engage.analysis.change import recovery_days, recovery_summary
from engage.analysis.summary import daily_rates, expected_regret
from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies import strategy_from_label
from engage.system.errors import ConfigError
from engage.world.scenario_file import load_scenario


def _daily(rows):
    return pd.DataFrame(
        [
            {"replicate": r, "day": d, "success_rate": v}
            for r, vs in rows.items()
            for d, v in enumerate(vs, 1)
        ]
    )


def test_recovery_by_hand():
    daily = _daily(
        {0: [0.5] * 3 + [0.0, 0.2, 0.5, 0.5, 0.5], 1: [0.5] * 3 + [0.0] * 5, 2: [0.5] * 8}
    )
    out = recovery_days(daily, change_day=4, level=0.5, window=2, tolerance=0.05)
    # replicate 0: days 6-7 average 0.5 -> 4 days; 1 never; 2 unharmed -> the window, 2 days
    np.testing.assert_array_equal(out, [4.0, np.nan, 2.0])
    summary = recovery_summary(out)
    assert summary["recovered"] == 2 and summary["censored"] == 1
    assert summary["mean"].mean == pytest.approx(3.0)
    assert recovery_summary(np.array([np.nan]))["recovered"] == 0


def test_recovery_refusals():
    daily = _daily({0: [0.5, 0.5]})
    with pytest.raises(ConfigError, match="change_day"):
        recovery_days(daily, change_day=0, level=0.5)
    with pytest.raises(ConfigError, match="missing column"):
        recovery_days(daily.drop(columns="success_rate"), change_day=2, level=0.5)


def test_the_oracle_has_no_dynamic_regret_on_a_world_that_changes():
    """The entrance closes from day 3: the day's oracle goes elsewhere, and its regret against
    each day's own optimum stays 0, while against the unchanged world's optimum it would not."""
    from engage.world.scenario_file import read_scenario_text, scenario_from_text

    text = read_scenario_text("paper")[0]
    closing = '\n[[phases]]\nfrom_day = 3\n[[phases.positions]]\nname = "entrance"\nclosed = true\n'
    world = scenario_from_text(text + closing)
    log = simulate(
        world, strategy_from_label("oracle"), SimulationConfig(n_days=4, n_replicates=1, seed=3)
    )
    regret = expected_regret(log, world)
    assert regret.regret.abs().max() < 1e-12
    static = expected_regret(log, load_scenario("paper"))
    assert static[static.day <= 2].regret.abs().max() < 1e-12
    assert static[static.day >= 3].regret.min() > 1.0


def test_a_stationary_learner_does_not_recover_from_the_swap():
    """The issue's finding with engage's own learner: paper-mixed collapses after day 31."""
    swap = load_scenario("paper-swap")
    log = simulate(
        swap,
        strategy_from_label("paper-mixed"),
        SimulationConfig(n_days=40, n_replicates=4, seed=0),
    )
    daily = daily_rates(log)
    before = daily[(daily.day >= 21) & (daily.day <= 30)].success_rate.mean()
    after = daily[daily.day >= 34].success_rate.mean()
    assert before > 0.4 and after < 0.15
    level = float(before)
    assert np.isnan(recovery_days(daily, 31, level)).all()
