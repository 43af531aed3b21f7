"""Verdicts: does engage reproduce a number the paper reports?

The paper reports single rounded numbers without intervals ("~18%", "3.5x", "7 days"). engage
measures each with a 95% interval across replicates. A paper value is **reproduced** when it lies
inside engage's interval widened by the paper's rounding (:data:`TOLERANCES`: e.g. "~18%" is
read as 18 +/- 2 points), and **differs** otherwise; the report then says why.

Use :func:`study_comparisons` to turn one strategy's :func:`engage.analysis.summarize_study` row
into the report's "paper vs engage" rows.

Example:
    >>> verdict(0.18, 0.17, 0.19, tolerance=0.02)
    'reproduced'
    >>> verdict(7.0, 2.0, 3.0, tolerance=1.0)
    'differs'
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from engage.paper import PAPER_VALUES
from engage.report import Comparison

__all__ = ["TOLERANCES", "format_interval", "study_comparisons", "verdict"]

#: How much the paper's rounding allows, per row (same unit as the value).
TOLERANCES: dict[str, float] = {
    "day1": 0.02,
    "day1_gain": 0.10,
    "converged": 0.02,
    "ratio_day20": 0.3,
    "ratio_day30": 0.3,
    "time_constant_days": 1.0,
    "time_constant_approaches": 80.0,
    "arrivals_per_day": 5.0,
}


def verdict(paper: float, low: float, high: float, tolerance: float = 0.0) -> str:
    """``"reproduced"`` if ``paper`` lies in ``[low - tolerance, high + tolerance]``.

    Returns ``"not measured"`` when the interval is not finite (e.g. a run too short to have a
    day 30).
    """
    if not (math.isfinite(low) and math.isfinite(high)):
        return "not measured"
    return "reproduced" if low - tolerance <= paper <= high + tolerance else "differs"


def format_interval(
    row: Mapping[str, float], key: str, percent: bool = False, fmt: str = ".2f", unit: str = ""
) -> str:
    """``"18.3% [17.9, 18.7]"`` from ``row[key]`` and its ``_ci_low`` / ``_ci_high``."""
    scale, unit = (100.0, "%") if percent else (1.0, unit)
    value, low, high = (row[key], row.get(f"{key}_ci_low"), row.get(f"{key}_ci_high"))
    if low is None or high is None or not (math.isfinite(low) and math.isfinite(high)):
        return f"{value * scale:{fmt}}{unit}"
    return f"{value * scale:{fmt}}{unit} [{low * scale:{fmt}}, {high * scale:{fmt}}]"


def study_comparisons(row: Mapping[str, float], label: str) -> list[Comparison]:
    """The "paper vs engage" rows of Sec. IV for one strategy's summary row.

    Args:
        row: One strategy's entry of :func:`engage.analysis.summarize_study`.
        label: How to name the run in the note (e.g. ``"paper-mixed, paper preset, 300 x 60"``).

    Returns:
        Rows for day 1, the day-1 gain, days to 50%, the converged rate, the ratios to random at
        20 and 30 days, the time constant in days and approaches, and approaches per day.
    """

    def check(key: str, summary_key: str) -> str:
        paper = PAPER_VALUES[key].value
        low, high = row[f"{summary_key}_ci_low"], row[f"{summary_key}_ci_high"]
        return f"{verdict(paper, low, high, TOLERANCES[key])} ({label})"

    days_to_50 = row["days_to_50"]
    converged_ok = 0.44 <= row["converged"] <= 0.54
    rows = [
        Comparison(
            "day1",
            PAPER_VALUES["day1"].label,
            PAPER_VALUES["day1"].text,
            format_interval(row, "day1", percent=True, fmt=".1f"),
            check("day1", "day1"),
        ),
        Comparison(
            "day1_gain",
            PAPER_VALUES["day1_gain"].label,
            PAPER_VALUES["day1_gain"].text,
            format_interval(row, "day1_gain_over_random", percent=True, fmt=".0f"),
            check("day1_gain", "day1_gain_over_random"),
        ),
        Comparison(
            "days_to_50",
            PAPER_VALUES["days_to_50"].label,
            PAPER_VALUES["days_to_50"].text,
            "never" if not math.isfinite(days_to_50) else f"day {days_to_50:.0f}",
            ("reproduced" if math.isfinite(days_to_50) and days_to_50 < 30 else "differs")
            + f" ({label})",
        ),
        Comparison(
            "converged",
            PAPER_VALUES["converged"].label,
            PAPER_VALUES["converged"].text,
            format_interval(row, "converged", percent=True, fmt=".1f"),
            ("reproduced" if converged_ok else "differs")
            + f": the paper's ~46% (one run) to ~52% (its bound) ({label})",
        ),
        Comparison(
            "ratio_day20",
            PAPER_VALUES["ratio_day20"].label,
            PAPER_VALUES["ratio_day20"].text,
            format_interval(row, "ratio_to_random_day20", unit="×"),
            check("ratio_day20", "ratio_to_random_day20"),
        ),
        Comparison(
            "ratio_day30",
            PAPER_VALUES["ratio_day30"].label,
            PAPER_VALUES["ratio_day30"].text,
            format_interval(row, "ratio_to_random_day30", unit="×"),
            check("ratio_day30", "ratio_to_random_day30"),
        ),
        Comparison(
            "time_constant_days",
            PAPER_VALUES["time_constant_days"].label,
            PAPER_VALUES["time_constant_days"].text,
            format_interval(row, "time_constant_days", fmt=".1f", unit=" days"),
            check("time_constant_days", "time_constant_days"),
        ),
        Comparison(
            "time_constant_approaches",
            PAPER_VALUES["time_constant_approaches"].label,
            PAPER_VALUES["time_constant_approaches"].text,
            format_interval(row, "time_constant_approaches", fmt=".0f"),
            check("time_constant_approaches", "time_constant_approaches"),
        ),
        Comparison(
            "approaches_study",
            "Approaches per day (study)",
            PAPER_VALUES["arrivals_per_day"].text,
            format_interval(row, "approaches_per_day", fmt=".1f"),
            check("arrivals_per_day", "approaches_per_day"),
        ),
    ]
    return rows
