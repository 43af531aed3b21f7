import math

import numpy as np
import pytest

from engage.analysis.reproduction import (
    anchor_tau_bounds,
    anchor_verdicts,
    format_interval,
    study_comparisons,
    verdict,
)


def test_verdict_uses_the_interval_and_the_rounding():
    assert verdict(0.18, 0.185, 0.19, tolerance=0.02) == "reproduced"
    assert verdict(0.18, 0.25, 0.30, tolerance=0.02) == "differs"
    assert verdict(7.0, math.nan, math.nan) == "not measured"


def test_format_interval():
    row = {"x": 0.1834, "x_ci_low": 0.1791, "x_ci_high": 0.1877}
    assert format_interval(row, "x", percent=True, fmt=".1f") == "18.3% [17.9, 18.8]%"[:-1]
    assert format_interval({"y": 3.5}, "y", unit="×") == "3.50×"


def test_study_comparisons_cover_the_papers_rows():
    keys = (
        "day1",
        "day1_gain_over_random",
        "converged",
        "ratio_to_random_day20",
        "ratio_to_random_day30",
        "time_constant_days",
        "time_constant_approaches",
        "approaches_per_day",
    )
    row = {"days_to_50": 19.0}
    for k in keys:
        row |= {k: 1.0, f"{k}_ci_low": 0.5, f"{k}_ci_high": 1.5}
    rows = study_comparisons(row, "test")
    assert [r.key for r in rows][:3] == ["day1", "day1_gain", "days_to_50"]
    assert all(r.paper and r.engage and r.note for r in rows)


# -- the anchors: verdicts of a measured curve, and the time constants they allow -------------


def _row(**values):
    row = {"random": 0.13, "optimal": 0.61, "days_to_50": 19.0, "converged": 0.515}
    base = {"day1": 0.18, "ratio_to_random_day20": 3.5, "ratio_to_random_day30": 4.0,
            "time_constant_days": 7.0, "time_constant_approaches": 560.0,
            "approaches_per_day": 80.0}  # fmt: skip
    for key, value in (base | values).items():
        row |= {key: value, f"{key}_ci_low": value - 0.01, f"{key}_ci_high": value + 0.01}
    return row


def test_a_curve_at_every_paper_value_meets_every_anchor():
    verdicts = anchor_verdicts(_row())
    assert set(verdicts) == {"random", "optimal", "arrivals_per_day", "day1", "ratio_day20",
                             "ratio_day30", "time_constant_days", "time_constant_approaches",
                             "days_to_50", "converged"}  # fmt: skip
    assert set(verdicts.values()) == {"reproduced"}


@pytest.mark.parametrize(
    ("change", "missed"),
    [
        ({"time_constant_days": 3.6}, "time_constant_days"),
        ({"ratio_to_random_day20": 3.9}, "ratio_day20"),
        ({"approaches_per_day": 41.0}, "arrivals_per_day"),
        ({"day1": 0.14}, "day1"),
    ],
)
def test_each_anchor_outside_its_rounding_is_missed(change, missed):
    verdicts = anchor_verdicts(_row(**change))
    assert [k for k, v in verdicts.items() if v == "differs"] == [missed]


def test_exact_world_rates_days_to_50_and_the_converged_range():
    row = _row() | {"random": 0.145, "days_to_50": 30.0, "converged": 0.56}
    verdicts = anchor_verdicts(row)
    assert (verdicts["random"], verdicts["optimal"]) == ("differs", "reproduced")
    assert verdicts["days_to_50"] == "differs" and verdicts["converged"] == "differs"
    nan = float("nan")
    unmeasured = anchor_verdicts(_row() | {"converged": nan, "days_to_50": nan,
                                           "ratio_to_random_day30_ci_low": nan})  # fmt: skip
    assert unmeasured["converged"] == unmeasured["ratio_day30"] == "not measured"
    assert unmeasured["days_to_50"] == "differs"  # never reached 50%


def test_anchor_bounds_put_each_curve_anchor_on_its_edge():
    """At each bound, the exponential from r_1 to r_inf sits exactly on the anchor's limit."""
    r_1, r_inf, random = 0.18, 0.52, 0.13
    rows = anchor_tau_bounds(r_1, r_inf, random)
    curve = lambda d, tau: r_inf - (r_inf - r_1) * np.exp(-(d - 1) / tau)  # noqa: E731
    day20, day30, half = rows[:3]
    assert curve(20, day20["tau_low"]) == pytest.approx(3.8 * random)
    assert curve(20, day20["tau_high"]) == pytest.approx(3.2 * random)
    assert day30["tau_low"] == 0.0  # 4.3 x random is above the ceiling: no lower bound
    assert curve(30, day30["tau_high"]) == pytest.approx(3.7 * random)
    assert curve(30, half["tau_high"]) == pytest.approx(0.5)
    curve_only, together = rows[-2:]
    assert curve_only["tau_low"] == day20["tau_low"] and curve_only["tau_high"] == half["tau_high"]
    assert together["tau_high"] == 8.0
    assert together["width"] == pytest.approx(8.0 - day20["tau_low"])


def test_a_higher_ceiling_makes_the_anchors_incompatible():
    together = anchor_tau_bounds(0.18, 0.54, 0.13)[-1]
    assert together["width"] < 0  # day 20's lower bound passes tau = 8
    assert together["tau_low"] == pytest.approx(9.23, abs=0.01)
