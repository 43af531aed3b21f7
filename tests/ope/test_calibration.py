"""The calibration study: runs beside the exact truth, and the summary table."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from engage.ope.calibration import (
    CalibrationConfig,
    bandwidth_bias,
    calibration_runs,
    calibration_table,
    wilson_interval,
)
from engage.ope.logdata import ope_log
from engage.ope.targets import fit_target
from engage.system.errors import ConfigError


def test_ips_is_unbiased_with_exact_ratios_on_many_small_logs(paper_world):
    """16 random logs, random and paper-mixed targets: IPS within 3.5 MC errors."""
    config = CalibrationConfig(logging=("random",), targets=("random", "paper-mixed"),
                               n_logs=16, n_days=2, fit_days=1, n_boot=200)  # fmt: skip
    runs = calibration_runs(paper_world, config)
    table = calibration_table(runs).set_index(["target", "estimator"])
    assert (table["n_logs"] == 16).all()
    for target in ("random", "paper-mixed"):
        assert abs(table.loc[(target, "ips"), "bias_z"]) < 3.5
    assert table.loc[("random", "ips"), "rmse"] > 0
    assert set(runs.columns) >= {"true_value", "ips", "ips_low", "ips_high", "dr", "ess"}


def test_calibration_table_by_hand():
    runs = pd.DataFrame(
        {
            "logging": "l", "target": "t", "true_value": [0.5, 0.5, 0.5, 0.5],
            "ips": [0.4, 0.6, 0.5, 0.7], "ips_low": [0.3, 0.55, 0.4, 0.6],
            "ips_high": [0.6, 0.7, 0.6, 0.8], "ess": 10.0, "bandwidth_m": np.nan,
        }
    )  # fmt: skip
    row = calibration_table(runs).iloc[0]
    assert row["bias"] == pytest.approx(0.05)
    assert row["rmse"] == pytest.approx(np.sqrt((0.01 + 0.01 + 0 + 0.04) / 4))
    assert row["coverage"] == 0.5 and row["width"] == pytest.approx(0.2125)
    assert row["bias_se"] == pytest.approx(np.std([-0.1, 0.1, 0.0, 0.2], ddof=1) / 2)


def test_wilson_interval():
    low, high = wilson_interval(0, 10)
    assert low == pytest.approx(0.0, abs=1e-12) and 0.25 < high < 0.35
    assert all(np.isnan(wilson_interval(0, 0)))


def test_bandwidth_bias_table(mixed_log, paper_world):
    target = fit_target("greedy", paper_world, ope_log(mixed_log, paper_world), 2)
    table = bandwidth_bias(target, np.array([0.05, 0.1, 0.2]), time_panels=12)
    assert list(table.columns) == ["bandwidth_m", "bias", "abs_bias", "slope"]
    assert (np.diff(table["abs_bias"]) > 0).all()


def test_bad_config():
    with pytest.raises(ConfigError, match="fit_days = 5"):
        CalibrationConfig(n_days=5, fit_days=5)


def test_the_family_of_worlds():
    from engage.ope.calibration import calibration_worlds

    worlds = calibration_worlds(3, seed=5)
    assert list(worlds) == ["paper", "narrow", "several-good", "flat", "gen-5", "gen-6", "gen-7"]
    for name in ("gen-5", "gen-6", "gen-7"):
        world = worlds[name]
        assert 4 <= world.n_positions <= 6
        t0, t1 = world.time_bounds_h
        assert 8.0 <= t1 - t0 <= 16.0
        assert 3.0 <= world.distance_bounds_m[1] <= 5.0


def _runs(**columns):
    base = {
        "world": "w", "logging": "l", "target": "t", "true_value": 0.5, "n_trials": 100,
        "ess": 50.0, "pareto_k": 0.3, "mean_weight_low": 0.9, "mean_weight_high": 1.1,
        "support_warned": False, "ips": 0.5, "ips_low": 0.4, "ips_high": 0.6,
        "bandwidth_m": np.nan,
    }  # fmt: skip
    base.update(columns)
    return pd.DataFrame(base)


def test_warning_mask_rule_by_rule():
    from engage.ope.calibration import warning_mask

    runs = _runs(
        ess=[50.0, 20.0, 40.0, 50.0, 50.0, 50.0],
        n_trials=[100, 100, 1000, 100, 100, 100],
        pareto_k=[0.3, 0.3, 0.3, 0.8, 0.3, 0.3],
        mean_weight_high=[1.1, 1.1, 1.1, 1.1, 0.95, 1.1],
        support_warned=[False] * 5 + [True],
    )
    # ok; ESS < 30; ESS 4% of trials; k > 0.7; mean weight without 1; unsupported position
    assert warning_mask(runs, 0.05, 0.7).tolist() == [False, True, True, True, True, True]
    assert warning_mask(runs, 0.0, np.inf).tolist() == [False, True, False, False, True, True]


def test_choose_thresholds_picks_the_quietest_rule_that_holds():
    from engage.ope.calibration import choose_thresholds

    # 20 runs of one cell: the ten with k = 0.9 miss the truth, the others cover it
    k = np.r_[np.full(10, 0.3), np.full(10, 0.9)]
    runs = _runs(pareto_k=k, ips_low=np.where(k > 0.5, 0.55, 0.4), log=np.arange(20))
    table = choose_thresholds(runs, estimators=("ips",), shares=(0.0,), ks=(0.5, 0.95))
    best = table.iloc[0]
    assert best.max_pareto_k == 0.5 and best.holds and best.warned == 0.5
    assert best.worst_unwarned_coverage == 1.0
    assert not table.iloc[1].holds and table.iloc[1].worst_unwarned_coverage == 0.5


def test_the_table_has_worlds_and_the_betting_interval():
    runs = _runs(betting_low=[0.3, 0.3], betting_high=[0.7, 0.45], log=[0, 1])
    table = calibration_table(runs)
    assert table.world.tolist() == ["w", "w"]
    bet = table[table.estimator == "betting"].iloc[0]
    assert bet.coverage == 0.5 and bet.width == pytest.approx(0.275)
