"""What the paper's numbers depend on (notebook 09): ``tau`` by reading, and by the anchors.

:func:`plot_time_constant_by_reading` draws the time constant under each reading of the paper's
open choices; :func:`plot_anchor_bounds` the time constants the paper's anchors allow.

Example:
    >>> import pandas as pd
    >>> table = pd.DataFrame({"reading": ["a", "b"], "group": ["x", "y"],
    ...     "time_constant_days": [3.6, 7.2], "time_constant_days_ci_low": [3.3, 6.5],
    ...     "time_constant_days_ci_high": [3.9, 8.0], "time_constant_approaches": [290, 300],
    ...     "time_constant_approaches_ci_low": [270, 280],
    ...     "time_constant_approaches_ci_high": [310, 330], "anchors_met": [8, 6],
    ...     "anchors": [10, 10]})
    >>> len(plot_time_constant_by_reading(table).axes)
    2
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.colors import to_hex
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter

__all__ = ["plot_anchor_bounds", "plot_curve_against_anchors", "plot_time_constant_by_reading"]

#: The paper's time constant and its rounding (Sec. IV: 7 days, ~560 approaches).
_PAPER_TAU = {"days": (7.0, 1.0), "approaches": (560.0, 80.0)}


def _group_colours(groups: Sequence[str]) -> dict[str, str]:
    palette = plt.get_cmap("tab10").colors  # type: ignore[attr-defined]  # stubs: a ListedColormap
    unique = list(dict.fromkeys(groups))
    return {g: to_hex(palette[i % len(palette)]) for i, g in enumerate(unique)}


def plot_time_constant_by_reading(table: pd.DataFrame) -> Figure:
    """The time constant in days and in approaches under each reading, beside the paper's.

    One row per reading (top to bottom in the table's order), a dot with its 95% interval,
    coloured by the choice it varies; the grey band is the paper's value with its rounding
    (7 +/- 1 days, 560 +/- 80 approaches). The right margin gives how many of the paper's
    anchors each reading meets.

    Args:
        table: :func:`engage.analysis.sensitivity.run_sensitivity` (columns ``reading``, ``group``,
            ``time_constant_days`` and ``time_constant_approaches`` with ``_ci_low`` /
            ``_ci_high``, ``anchors_met``, ``anchors``).
    """
    n = len(table)
    fig, axes = plt.subplots(
        1, 2, figsize=(11, 0.42 * n + 1.6), sharey=True, constrained_layout=True
    )
    y = np.arange(n)[::-1]
    colours = _group_colours(table["group"].tolist())
    for ax, unit in zip(axes, ("days", "approaches"), strict=True):
        value, tolerance = _PAPER_TAU[unit]
        ax.axvspan(value - tolerance, value + tolerance, color="0.85", lw=0)
        ax.axvline(value, color="0.5", lw=1, ls="--")
        column = f"time_constant_{unit}"
        mean = table[column].to_numpy(dtype=float)
        low = table[f"{column}_ci_low"].to_numpy(dtype=float)
        high = table[f"{column}_ci_high"].to_numpy(dtype=float)
        for i, group in enumerate(table["group"]):
            colour = colours[group]
            if np.isfinite(low[i]) and np.isfinite(high[i]):
                ax.plot([low[i], high[i]], [y[i], y[i]], color=colour, lw=2)
            if np.isfinite(mean[i]):
                ax.plot(mean[i], y[i], "o", color=colour, ms=6)
            else:
                ax.text(
                    0.02,
                    y[i],
                    "no fit",
                    va="center",
                    color=colour,
                    transform=ax.get_yaxis_transform(),
                )
        ax.set_xlabel(f"Learning time constant ({unit})")
        ax.set_xscale("log")
        plain = FuncFormatter(lambda v, _: f"{v:g}")
        ax.xaxis.set_major_formatter(plain)
        ax.xaxis.set_minor_formatter(plain)
        ax.tick_params(axis="x", which="minor", labelsize=7)
        ax.grid(axis="x", which="both", color="0.92")
        ax.set_title(
            f"the paper: {value:g} {unit} (grey: ± {tolerance:g}, its rounding)", fontsize=9
        )
    axes[0].set_yticks(y, table["reading"].tolist())
    right = axes[1].secondary_yaxis("right")
    right.set_yticks(
        y,
        [f"{int(m)}/{int(a)}" for m, a in zip(table["anchors_met"], table["anchors"], strict=True)],
    )
    right.set_ylabel("paper's anchors met")
    handles = [plt.Line2D([], [], color=c, marker="o", lw=2, label=g) for g, c in colours.items()]
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 5), fontsize=8)
    fig.suptitle("The time constant under each reading of the paper's open choices")
    return fig


def plot_anchor_bounds(
    bounds: Mapping[str, Sequence[Mapping[str, float | str]]], tau: float | None = None
) -> Figure:
    """The time constants each paper anchor allows, for one or more assumed ceilings.

    Args:
        bounds: ``{label: rows}`` with rows from
        :func:`engage.analysis.reproduction.anchor_tau_bounds`
            (one panel row per anchor; one colour per label, e.g. per ceiling).
        tau: engage's measured time constant (days), drawn as a vertical line; ``None``: none.
    """
    labels = list(bounds)
    anchors = [str(r["anchor"]) for r in next(iter(bounds.values()))]
    fig, ax = plt.subplots(figsize=(9, 0.32 * len(anchors) * max(1, len(labels)) ** 0.5 + 1.8),
                           constrained_layout=True)  # fmt: skip
    palette = plt.get_cmap("viridis")
    y = np.arange(len(anchors))[::-1].astype(float)
    offsets = np.linspace(-0.25, 0.25, len(labels)) if len(labels) > 1 else [0.0]
    top = 0.0
    for j, label in enumerate(labels):
        colour = palette(j / max(1, len(labels) - 1) * 0.85)
        for i, row in enumerate(bounds[label]):
            low, high = float(row["tau_low"]), float(row["tau_high"])
            top = max(top, low, high if np.isfinite(high) else 0.0)
            if high < low:  # empty: the anchors miss each other
                ax.plot([high, low], [y[i] + offsets[j]] * 2, color=colour, lw=1, ls=":")
                ax.plot([high, low], [y[i] + offsets[j]] * 2, "x", color=colour)
            else:
                ax.plot([low, min(high, 1e3)], [y[i] + offsets[j]] * 2, color=colour, lw=4,
                        solid_capstyle="butt", label=label if i == 0 else None)  # fmt: skip
    if tau is not None and np.isfinite(tau):
        ax.axvline(tau, color="black", lw=1.5, ls="--", label=f"engage: {tau:.1f} days")
    ax.set_yticks(y, anchors)
    ax.set_xlim(0, min(max(top * 1.15, 12.0), 30.0))
    ax.set_xlabel("Time constants allowed (days), if the curve were an exponential")
    ax.grid(axis="x", color="0.9")
    ax.legend(loc="lower right", fontsize=8, title="assumed ceiling", title_fontsize=8)
    ax.set_title("What the paper's anchors allow: a dotted line with crosses is an empty range")
    return fig


def plot_curve_against_anchors(
    curve: pd.DataFrame,
    taus: Sequence[float],
    r_1: float,
    r_inf: float,
    anchors: Sequence[tuple[float, float, str]] = (),
) -> Figure:
    """A measured mean learning curve beside exponentials with the paper's time constants.

    Args:
        curve: One strategy's rows of :func:`engage.analysis.summary.learning_curves` (``day``,
            ``success_rate``, ``ci_low``, ``ci_high``).
        taus: Time constants (days) of the exponentials ``r_inf - (r_inf - r_1)
            exp(-(d - 1) / tau)`` to draw.
        r_1: Their day-1 value (the paper: ~18%).
        r_inf: Their ceiling (the paper's estimate: ~52%).
        anchors: ``(day, rate, label)`` points the paper reports, drawn as crosses.

    Example:
        >>> curve = pd.DataFrame({"day": [1, 2, 3], "success_rate": [0.2, 0.3, 0.4],
        ...                       "ci_low": [0.1, 0.2, 0.3], "ci_high": [0.3, 0.4, 0.5]})
        >>> len(plot_curve_against_anchors(curve, [7.0], 0.18, 0.52).axes[0].get_lines())
        2
    """
    curve = curve.sort_values("day")
    fig, ax = plt.subplots(figsize=(8, 4.2), constrained_layout=True)
    ax.fill_between(curve["day"], curve["ci_low"], curve["ci_high"], color="black", alpha=0.15,
                    lw=0)  # fmt: skip
    ax.plot(curve["day"], curve["success_rate"], color="black", lw=1.8,
            label="engage, the paper's reading (mean, 95% band)")  # fmt: skip
    d = np.linspace(1, float(curve["day"].max()), 400)
    greys = plt.get_cmap("Oranges")
    for i, tau in enumerate(taus):
        colour = greys(0.45 + 0.45 * i / max(1, len(taus) - 1))
        ax.plot(d, r_inf - (r_inf - r_1) * np.exp(-(d - 1) / tau), color=colour, lw=1.5, ls="--",
                label=f"exponential, {r_1:.0%} to {r_inf:.0%}, τ = {tau:.1f} days")  # fmt: skip
    for day, rate, label in anchors:
        ax.plot(day, rate, "X", color="#d62728", ms=9, zorder=5)
        ax.annotate(label, (day, rate), textcoords="offset points", xytext=(6, -14), fontsize=8,
                    color="#d62728")  # fmt: skip
    ax.set_xlabel("Day")
    ax.set_ylabel("Success rate")
    ax.set_ylim(0, max(0.65, float(curve["ci_high"].max()) + 0.05))
    ax.grid(color="0.92")
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(
        "The paper's anchors sit on days 1, 20 and 30; the time constant is set by the first week"
    )
    return fig
