"""Verdicts: does engage reproduce a number the paper reports?

The paper reports single rounded numbers without intervals ("~18%", "3.5x", "7 days"). engage
measures each with a 95% interval across replicates. A paper value is **reproduced** when it lies
inside engage's interval widened by the paper's rounding (:data:`TOLERANCES`: e.g. "~18%" is
read as 18 +/- 2 points), and **differs** otherwise; the report then says why.

A :class:`Comparison` is one row of the report's "paper vs engage" table (notebooks save theirs
with :func:`engage.report.tables.record_comparison`). Use :func:`study_comparisons` to turn one
strategy's :func:`engage.analysis.summary.summarize_study` row into the report's "paper vs engage"
rows.

Example:
    >>> verdict(0.18, 0.17, 0.19, tolerance=0.02)
    'reproduced'
    >>> verdict(7.0, 2.0, 3.0, tolerance=1.0)
    'differs'
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from engage.analysis.intervals import format_interval
from engage.analysis.time_constant import tau_reaching
from engage.paper import PAPER_VALUES

__all__ = [
    "CONVERGED_RANGE",
    "Comparison",
    "TOLERANCES",
    "anchor_tau_bounds",
    "anchor_verdicts",
    "study_comparisons",
    "verdict",
]


@dataclass(frozen=True)
class Comparison:
    """One row of the "paper vs engage" table.

    Args:
        key: Identifier (rows are ordered by the notebook that records them, then as given).
        row: What is compared, in words.
        paper: The paper's value, as text.
        engage: engage's value (with its 95% interval where there is one), as text.
        note: A verdict or explanation.
    """

    key: str
    row: str
    paper: str
    engage: str
    note: str


#: The converged rate the paper allows: its one run's ~46% to its estimated bound ~52%, each
#: widened by 2 points of rounding.
CONVERGED_RANGE = (0.44, 0.54)

#: How much the paper's rounding allows, per row (same unit as the value).
TOLERANCES: dict[str, float] = {
    "random": 0.01,
    "optimal": 0.01,
    "day1": 0.02,
    "day1_gain": 0.10,
    "converged": 0.02,
    "ratio_day20": 0.3,
    "ratio_day30": 0.3,
    "time_constant_days": 1.0,
    "time_constant_approaches": 80.0,
    "arrivals_per_day": 5.0,
}


#: Where a row's verdict is explained further (appended to its note).
_WHY: dict[str, str] = {
    "time_constant_days": "; why: every reading of the open choices, notebook 09",
    "time_constant_approaches": "; why: every reading of the open choices, notebook 09",
}


def verdict(paper: float, low: float, high: float, tolerance: float = 0.0) -> str:
    """``"reproduced"`` if ``paper`` lies in ``[low - tolerance, high + tolerance]``.

    Returns ``"not measured"`` when the interval is not finite (e.g. a run too short to have a
    day 30).
    """
    if not (math.isfinite(low) and math.isfinite(high)):
        return "not measured"
    return "reproduced" if low - tolerance <= paper <= high + tolerance else "differs"


def study_comparisons(row: Mapping[str, float], label: str) -> list[Comparison]:
    """The "paper vs engage" rows of Sec. IV for one strategy's summary row.

    Args:
        row: One strategy's entry of :func:`engage.analysis.summary.summarize_study`.
        label: How to name the run in the note (e.g. ``"paper-mixed, paper preset, 300 x 60"``).

    Returns:
        Rows for day 1, the day-1 gain, days to 50%, the converged rate, the ratios to random at
        20 and 30 days, the time constant in days and approaches, and approaches per day.
    """

    def check(key: str, summary_key: str) -> str:
        paper = PAPER_VALUES[key].value
        low, high = row[f"{summary_key}_ci_low"], row[f"{summary_key}_ci_high"]
        why = _WHY.get(key, "")
        return f"{verdict(paper, low, high, TOLERANCES[key])} ({label}){why}"

    days_to_50 = row["days_to_50"]
    converged_ok = CONVERGED_RANGE[0] <= row["converged"] <= CONVERGED_RANGE[1]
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


def anchor_verdicts(row: Mapping[str, Any]) -> dict[str, str]:
    """Which of the paper's anchors a measured learning curve meets, by :data:`PAPER_VALUES` key.

    The anchors and what "meets" means (:func:`verdict` with :data:`TOLERANCES`):

    - ``random``, ``optimal``: the world's exact rates (``row["random"]``, ``row["optimal"]``)
      within 1 point of ~13% and ~61%;
    - ``day1``, ``ratio_day20``, ``ratio_day30``, ``time_constant_days``,
      ``time_constant_approaches``: the paper's value inside engage's 95% interval widened by
      the rounding (row keys ``day1``, ``ratio_to_random_day20``, ``ratio_to_random_day30``,
      ``time_constant_days``, ``time_constant_approaches``, each with ``_ci_low`` /
      ``_ci_high``);
    - ``arrivals_per_day``: ``approaches_per_day`` (with its interval) within 5 of ~80;
    - ``days_to_50``: the mean curve reaches 50% before day 30 (``row["days_to_50"]``);
    - ``converged``: the converged rate in :data:`CONVERGED_RANGE`.

    Returns:
        ``{key: "reproduced" | "differs" | "not measured"}``.

    Example:
        >>> row = {"random": 0.13, "optimal": 0.61, "days_to_50": 19.0, "converged": 0.515}
        >>> for key in ("day1", "ratio_to_random_day20", "ratio_to_random_day30",
        ...             "time_constant_days", "time_constant_approaches", "approaches_per_day"):
        ...     row |= {key: 1.0, f"{key}_ci_low": 1.0, f"{key}_ci_high": 1.0}
        >>> verdicts = anchor_verdicts(row)
        >>> verdicts["random"], verdicts["days_to_50"], verdicts["time_constant_days"]
        ('reproduced', 'reproduced', 'differs')
    """
    out: dict[str, str] = {}
    for key in ("random", "optimal"):
        value = float(row[key])
        out[key] = verdict(PAPER_VALUES[key].value, value, value, TOLERANCES[key])
    measured = {
        "arrivals_per_day": "approaches_per_day",
        "day1": "day1",
        "ratio_day20": "ratio_to_random_day20",
        "ratio_day30": "ratio_to_random_day30",
        "time_constant_days": "time_constant_days",
        "time_constant_approaches": "time_constant_approaches",
    }
    for key, column in measured.items():
        out[key] = verdict(
            PAPER_VALUES[key].value,
            float(row[f"{column}_ci_low"]),
            float(row[f"{column}_ci_high"]),
            TOLERANCES[key],
        )
    days_to_50 = float(row["days_to_50"])
    out["days_to_50"] = "reproduced" if math.isfinite(days_to_50) and days_to_50 < 30 else "differs"
    converged = float(row["converged"])
    if not math.isfinite(converged):
        out["converged"] = "not measured"
    else:
        inside = CONVERGED_RANGE[0] <= converged <= CONVERGED_RANGE[1]
        out["converged"] = "reproduced" if inside else "differs"
    return out


def anchor_tau_bounds(
    r_1: float = PAPER_VALUES["day1"].value,
    r_inf: float = 0.52,
    random: float = PAPER_VALUES["random"].value,
) -> list[dict[str, float | str]]:
    """The time constants each of the paper's anchors allows, if its curve were an exponential.

    Take the paper's mean learning curve to be ``r(d) = r_inf - (r_inf - r_1) exp(-(d - 1) /
    tau)`` from its day-1 value (~18%) to a ceiling (its estimate: ~52%). Each anchor then
    bounds ``tau`` (:func:`~engage.analysis.time_constant.tau_reaching`, with the rounding of
    :data:`TOLERANCES`):

    - "3.5x random after 20 days": ``r(20) / random`` in ``3.5 +/- 0.3``;
    - "about 4x ... at 30 days": ``r(30) / random`` in ``4 +/- 0.3``;
    - "50% in less than 30 days": ``r(30) >= 0.5``;
    - "a learning time constant of 7 days": ``tau`` in ``7 +/- 1``;
    - "~560 approaches" at ~80 a day: ``tau`` in ``(560 +/- 80) / 80`` days.

    Two intersections follow: the three points of the curve alone ("the curve's anchors"), and
    all five ("all together"). The anchors agree if an intersection is not empty; its ``width``
    is negative by how many days they miss each other otherwise.

    Args:
        r_1: The curve's day-1 value.
        r_inf: Its ceiling.
        random: The random policy's rate (the ratios' denominator).

    Returns:
        Rows ``{"anchor", "condition", "tau_low", "tau_high"}`` (days; ``inf`` where unbounded),
        then the two intersections, each with ``"width": tau_high - tau_low``.

    Example:
        >>> rows = anchor_tau_bounds()
        >>> [(r["anchor"], round(r["tau_low"], 2), round(r["tau_high"], 2)) for r in rows[-2:]]
        [("the curve's anchors", 7.39, 10.24), ('all together', 7.39, 8.0)]
    """
    rows: list[dict[str, float | str]] = []

    def ratio_rows(key: str, day: int) -> None:
        value, tol = PAPER_VALUES[key].value, TOLERANCES[key]
        low, high = (value - tol) * random, (value + tol) * random
        rows.append(
            {
                "anchor": f"{PAPER_VALUES[key].text} random at day {day}",
                "condition": f"{low:.3f} <= r({day}) <= {high:.3f}",
                "tau_low": tau_reaching(day, high, r_1, r_inf),
                "tau_high": tau_reaching(day, low, r_1, r_inf),
            }
        )

    ratio_rows("ratio_day20", 20)
    ratio_rows("ratio_day30", 30)
    rows.append(
        {
            "anchor": "50% in less than 30 days",
            "condition": "r(30) >= 0.5",
            "tau_low": 0.0,
            "tau_high": tau_reaching(30, 0.5, r_1, r_inf),
        }
    )
    tau, tol = PAPER_VALUES["time_constant_days"].value, TOLERANCES["time_constant_days"]
    rows.append(
        {
            "anchor": "time constant 7 days",
            "condition": f"{tau - tol:g} <= tau <= {tau + tol:g}",
            "tau_low": tau - tol,
            "tau_high": tau + tol,
        }
    )
    per_day = PAPER_VALUES["arrivals_per_day"].value
    appr, tol = (
        PAPER_VALUES["time_constant_approaches"].value,
        TOLERANCES["time_constant_approaches"],
    )
    rows.append(
        {
            "anchor": "~560 approaches at ~80 a day",
            "condition": f"{(appr - tol) / per_day:g} <= tau <= {(appr + tol) / per_day:g}",
            "tau_low": (appr - tol) / per_day,
            "tau_high": (appr + tol) / per_day,
        }
    )
    for name, chosen in (("the curve's anchors", rows[:3]), ("all together", list(rows))):
        low = max(float(r["tau_low"]) for r in chosen)
        high = min(float(r["tau_high"]) for r in chosen)
        rows.append(
            {
                "anchor": name,
                "condition": f"r_1 = {r_1:g}, r_inf = {r_inf:g}, random = {random:g}",
                "tau_low": low,
                "tau_high": high,
                "width": high - low,
            }
        )
    return rows
