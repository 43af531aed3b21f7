import math

from engage.reproduction import format_interval, study_comparisons, verdict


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
