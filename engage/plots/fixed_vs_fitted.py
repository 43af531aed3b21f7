"""Figures of notebook 05: fitted hyperparameters by day, and the paired regret of two presets.

* :func:`plot_hyperparameter_trajectories` -- the median and a quantile band across models of
  each fitted hyperparameter after each daily refit
  (:func:`engage.analysis.fixed_vs_fitted.hyperparameter_bands`), per position, with the paper's
  fixed value and the fitting box.
* :func:`plot_paired_regret` -- the paired difference of the cumulative regret by day
  (:func:`engage.analysis.fixed_vs_fitted.paired_regret_by_day`) with its 95% band (the regret of
  each strategy is :func:`engage.plots.runs.plot_cumulative_regret`).

Example:
    >>> import pandas as pd
    >>> difference = pd.DataFrame({"day": [1, 2], "difference": [-1.0, -2.0],
    ...                            "ci_low": [-2.0, -3.0], "ci_high": [0.0, -1.0]})
    >>> plot_paired_regret(difference, "fitted − paper").axes[0].get_ylabel()
    'Cumulative regret difference (fitted − paper)'
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from engage.analysis.fixed_vs_fitted import HYPERPARAMETER_LABELS, hyperparameter_bands
from engage.plots.style import draw_band, position_colour
from engage.surrogates import (
    DEFAULT_BOUNDS,
    PAPER_HYPERPARAMETERS,
    GPHyperparameters,
    HyperparameterBounds,
)

__all__ = ["plot_hyperparameter_trajectories", "plot_paired_regret"]


def plot_hyperparameter_trajectories(
    trace: pd.DataFrame,
    paper: GPHyperparameters = PAPER_HYPERPARAMETERS,
    bounds: HyperparameterBounds = DEFAULT_BOUNDS,
    position_names: list[str] | None = None,
    low: float = 0.1,
    high: float = 0.9,
) -> Figure:
    """The fitted hyperparameters by day: median and quantile band across models, per position.

    One panel per hyperparameter. The fitting box is shaded grey at its ends (dotted lines), and
    the paper's fixed value is a dashed black line where it lies inside the box; where it does
    not (Table I's total noise variance 2 against the box ``[0.01, 1]``) the panel says so.
    Positive hyperparameters whose box spans more than a decade are drawn on a log axis.

    Args:
        trace: :meth:`~engage.strategies.LearningStrategy.hyperparameter_trace`.
        paper: The fixed values to compare with (default Table I).
        bounds: The fitting box.
        position_names: Names of positions ``1..P`` for the legend (default ``"position k"``).
        low: Lower quantile of the band.
        high: Upper quantile of the band.
    """
    bands = hyperparameter_bands(trace, low, high)
    box = dict(bounds.items())
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.8), sharex=True, constrained_layout=True)
    positions = sorted(bands["position"].unique())
    models = int(bands["models"].max())
    for ax, (name, label) in zip(axes.ravel(), HYPERPARAMETER_LABELS.items(), strict=True):
        lower, upper = box[name]
        for k in positions:
            sub = bands[(bands["hyperparameter"] == name) & (bands["position"] == k)]
            colour = position_colour(k)
            title = position_names[int(k) - 1] if position_names else f"position {k}"
            ax.plot(sub["day"], sub["median"], color=colour, lw=1.6, label=f"{k}: {title}")
            ax.fill_between(sub["day"], sub["low"], sub["high"], color=colour, alpha=0.2, lw=0)
        for end in (lower, upper):
            ax.axhline(end, color="grey", ls=":", lw=1)
        value = float(getattr(paper, name))
        if lower <= value <= upper:
            ax.axhline(value, color="black", ls="--", lw=1.2, label="paper (Table I)")
            note = f"paper: {value:g}"
        else:
            note = f"paper: {value:g}, outside the fitting box [{lower:g}, {upper:g}]"
        ax.text(
            0.98,
            0.88,
            note,
            transform=ax.transAxes,
            ha="right",
            va="top",
            fontsize=8,
            bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 1.5},
        )
        if lower > 0 and upper / lower > 10:
            ax.set_yscale("log")
        pad = 0.05 * (upper - lower)
        ax.set_ylim(
            *(
                (lower / 1.3, upper * 1.3)
                if ax.get_yscale() == "log"
                else (lower - pad, upper + pad)
            )
        )
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel(label)
        ax.set_title(label.split(" $")[0].capitalize(), fontsize=10)
    axes[0, 0].set_xlim(1, max(float(bands["day"].max()), 2.0))
    for ax in axes[-1]:
        ax.set_xlabel("Day (hyperparameters after that day's refit)")
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=9)
    fig.suptitle(
        f"Fitted hyperparameters: median and {100 * low:.0f}–{100 * high:.0f}% band across "
        f"{models} models per position (dotted: fitting box)",
        fontsize=11,
    )
    return fig


def plot_paired_regret(difference: pd.DataFrame, label: str = "") -> Figure:
    """The paired difference of the cumulative regret by day, with its 95% band.

    The regret of each strategy by day is :func:`engage.plots.runs.plot_cumulative_regret`; this
    figure shows what that one cannot: the difference per replicate, whose interval is far
    tighter than the two strategies' bands suggest (common random numbers).

    Args:
        difference: :func:`engage.analysis.fixed_vs_fitted.paired_regret_by_day`.
        label: What was subtracted from what, for the y-axis (e.g. ``"fitted − paper"``).
    """
    fig, ax = plt.subplots(figsize=(7.5, 4.2), constrained_layout=True)
    draw_band(
        ax,
        difference["day"],
        difference["difference"],
        difference["ci_low"],
        difference["ci_high"],
        label="mean paired difference",
    )
    ax.axhline(0.0, color="grey", ls="--", lw=1)
    ax.set_xlabel("Day")
    ax.set_ylabel(f"Cumulative regret difference {f'({label})' if label else ''}".strip())
    ax.set_title("Cumulative expected regret, paired by replicate (same people, same times)")
    ax.set_xlim(left=1)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(loc="best", fontsize=9)
    return fig
