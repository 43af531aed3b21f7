"""What the paper reports: Table I and the headline numbers of Sec. IV, in one place.

The report puts engage's measurements beside these values; nothing else in engage should type
them. Each :class:`PaperValue` cites where in the paper it appears. This module imports nothing:
it stands below every package, so a strategy takes Eq. 8's ``1.96`` (:data:`Z_95`) from here as
the report takes the Sec. IV numbers.

Example:
    >>> PAPER_VALUES["random"].value
    0.13
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PAPER_VALUES", "TABLE_I", "Z_95", "PaperValue"]

#: The ``1.96`` of Eqs 8 and 11: the paper's 95% bound is ``mean + 1.96 sqrt(var)``. engage
#: uses it wherever a 95% band follows the paper (the mixed policy, UCB's default ``beta``, the
#: operator page's bands, ``engage predict``, the Wilson intervals of the OPE calibration);
#: intervals computed from a level take ``engage.analysis.intervals.normal_quantile`` instead.
Z_95 = 1.96


@dataclass(frozen=True)
class PaperValue:
    """One number the paper reports.

    Args:
        key: Identifier used by the report.
        label: What it is, in words.
        value: The paper's value.
        text: How the paper states it.
        where: Section or figure.
    """

    key: str
    label: str
    value: float
    text: str
    where: str


PAPER_VALUES: dict[str, PaperValue] = {
    v.key: v
    for v in (
        PaperValue("random", "Random policy success rate", 0.13, "~13%", "Sec. IV, Fig. 4"),
        PaperValue("optimal", "Optimal policy success rate", 0.61, "~61%", "Sec. IV, Fig. 4"),
        PaperValue("arrivals_per_day", "Approaches per day", 80.0, "~80", "Sec. IV, Fig. 9"),
        PaperValue("day1", "Success at the end of day 1", 0.18, "~18%", "Sec. IV, Fig. 8"),
        PaperValue(
            "day1_gain", "Day-1 improvement over random", 0.40, "almost 40%", "Sec. IV, Fig. 8"
        ),
        PaperValue("days_to_50", "Days to reach 50%", 30.0, "< 30 days", "Sec. IV, Fig. 8"),
        PaperValue(
            "converged", "Converged success rate", 0.46, "~46% (single run), ~52% bound", "Sec. IV"
        ),
        PaperValue("ratio_day20", "Ratio to random after 20 days", 3.5, "3.5x", "Sec. I"),
        PaperValue("ratio_day30", "Ratio to random at 30 days", 4.0, "~4x", "Sec. IV, Fig. 8"),
        PaperValue("time_constant_days", "Learning time constant (days)", 7.0, "7 days", "Sec. IV"),
        PaperValue(
            "time_constant_approaches",
            "Learning time constant (approaches)",
            560.0,
            "~560",
            "Sec. IV",
        ),
    )
}

#: Table I, "Parameters used in the simulation", as (group, parameter, value) rows.
TABLE_I: tuple[tuple[str, str, str], ...] = (
    ("GPR", "sigma_f^2", "0.5"),
    ("GPR", "l", "1"),
    ("GPR", "sigma_n^2", "1"),
    ("GPR", "alpha_1 = alpha_2", "1"),
    ("Policies", "P_mean^p = P_mean^d", "0.8"),
    ("Policies", "P_ci^p = P_ci^d", "0.9"),
    ("Policies", "sigma_d^2", "0.25"),
    ("Simulation", "Number of days", "60"),
    ("Simulation", "Minimum arrival rate", "1/30"),
    ("Simulation", "Maximal arrival rate", "1/10"),
)
