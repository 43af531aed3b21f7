"""Figures of a world that changes (notebook 11): learners' daily success beside the day's optimum.

Example:
    >>> import pandas as pd
    >>> daily = pd.DataFrame({"strategy": "random", "day": [1, 2], "success_rate": [0.1, 0.2],
    ...                       "ci_low": [0.05, 0.15], "ci_high": [0.15, 0.25]})
    >>> days = pd.DataFrame({"day": [1, 2], "weekday": [None, None], "random_expected": 0.13,
    ...                      "optimal_expected": 0.61})
    >>> plot_changing_world(daily, days, changes=[2]).axes[0].get_xlabel()
    'Day'
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from engage.world.scenario import Scenario

__all__ = ["plot_arrival_profiles", "plot_changing_world"]

_WEEKEND = ("saturday", "sunday")


def plot_changing_world(
    daily: pd.DataFrame,
    days: pd.DataFrame,
    changes: Sequence[int] = (),
    title: str | None = None,
) -> Figure:
    """Each strategy's daily success rate (95% band over replicates) and each day's exact rates.

    Args:
        daily: Columns ``strategy``, ``day``, ``success_rate`` and optionally ``ci_low``,
            ``ci_high`` (:func:`engage.analysis.summary.summarize_days`).
        days: :func:`engage.world.baselines.daily_baselines` as a frame: the day's exact
            ``optimal_expected`` (black) and ``random_expected`` (grey), stepped, and weekends
            shaded where the world has a calendar.
        changes: Days where a phase begins, drawn as vertical lines.
        title: The axes' title.
    """
    fig, ax = plt.subplots(figsize=(8.5, 4.2), constrained_layout=True)
    for day in days.loc[days["weekday"].isin(_WEEKEND), "day"]:
        ax.axvspan(day - 0.5, day + 0.5, color="#f0e6c8", lw=0)
    ax.step(days["day"], days["optimal_expected"], where="mid", color="black", lw=1.2,
            label="optimal (exact, the day's)")  # fmt: skip
    ax.step(days["day"], days["random_expected"], where="mid", color="grey", lw=1.0, ls="--",
            label="random (exact, the day's)")  # fmt: skip
    for name, rows in daily.groupby("strategy", sort=False, observed=True):
        rows = rows.sort_values("day")
        (line,) = ax.plot(rows["day"], rows["success_rate"], lw=1.4, label=str(name))
        if {"ci_low", "ci_high"} <= set(rows.columns):
            ax.fill_between(rows["day"], rows["ci_low"], rows["ci_high"], color=line.get_color(),
                            alpha=0.2, lw=0)  # fmt: skip
    for day in changes:
        ax.axvline(day - 0.5, color="#b22222", lw=1.0, ls=":")
        ax.annotate(
            f"day {day}: the world changes", (day - 0.3, 0.97),
            xycoords=("data", "axes fraction"), fontsize=8, color="#b22222", va="top",
        )  # fmt: skip
    ax.set_xlabel("Day")
    ax.set_ylabel("Success rate")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    if title:
        ax.set_title(title, fontsize=10)
    return fig


def plot_arrival_profiles(worlds: Mapping[str, Scenario], days: Sequence[int] = (1, 6)) -> Figure:
    """Each world's arrival rate by local clock hour on the given days (a weekday and a weekend).

    Args:
        worlds: Label -> world.
        days: Days whose worlds' rates are drawn (solid for the first, dashed after).

    Example:
        >>> from engage.world.scenario_file import load_scenario
        >>> fig = plot_arrival_profiles({"paper": load_scenario("paper")}, days=(1,))
        >>> fig.axes[0].get_ylabel()
        'People per hour'
    """
    fig, ax = plt.subplots(figsize=(7.5, 3.8), constrained_layout=True)
    for label, world in worlds.items():
        colour = None
        for j, day in enumerate(days):
            today = world.on_day(day)
            t = np.linspace(*today.time_bounds_h, 241)
            kind = world.weekday(day) or f"day {day}"
            (line,) = ax.plot(t, today.arrivals.rate_per_hour(t), color=colour,
                              ls="-" if j == 0 else "--", label=f"{label}, {kind}")  # fmt: skip
            colour = line.get_color()
    ax.set_xlabel("Hour of the day (a clock world's: local time)")
    ax.set_ylabel("People per hour")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, frameon=False)
    return fig
