"""Figures of the fidelity check (notebook 06): the exact GP against the constant-cost engine.

:func:`plot_learning_curve_comparison` draws a
:func:`engage.analysis.fidelity.compare_learning_curves` result (both learning curves and their
paired difference), :func:`plot_posterior_error` a
:func:`engage.analysis.fidelity.posterior_error_along_run` result.

Example:
    >>> import pandas as pd
    >>> from engage.analysis.fidelity import compare_learning_curves
    >>> log = pd.DataFrame({"replicate": [0, 0, 1, 1, 2, 2], "day": [1, 2] * 3,
    ...                     "success": [True, False, False, True, True, True]})
    >>> fig = plot_learning_curve_comparison(compare_learning_curves(log, log))
    >>> fig.axes[1].get_title()
    'Paired difference by day: indistinguishable'
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from engage.analysis.fidelity import POSTERIOR_TOLERANCE, LearningCurveComparison
from engage.plots.style import RUN_COLOURS

__all__ = ["plot_learning_curve_comparison", "plot_posterior_error"]


def plot_learning_curve_comparison(result: LearningCurveComparison) -> Figure:
    """Both learning curves with their 95% bands (top) and the paired difference (bottom).

    The bottom panel shows ``a - b`` in percentage points with its paired interval, the zero line
    and the equivalence margin.

    Args:
        result: A :func:`~engage.analysis.fidelity.compare_learning_curves` result.
    """
    daily = result.daily
    fig, (top, bottom) = plt.subplots(
        2,
        1,
        figsize=(7.5, 6.4),
        sharex=True,
        constrained_layout=True,
        gridspec_kw={"height_ratios": [3, 2]},
    )
    level = f"{100 * result.level:.0f}%"
    for key, label, colour in zip("ab", result.labels, RUN_COLOURS, strict=True):
        top.plot(daily["day"], daily[f"success_{key}"], color=colour, lw=1.5, label=label)
        top.fill_between(
            daily["day"],
            daily[f"success_{key}_ci_low"].clip(0.0, 1.0),
            daily[f"success_{key}_ci_high"].clip(0.0, 1.0),
            color=colour,
            alpha=0.2,
            lw=0,
        )
    top.set_ylabel("Success rate (engaged / approached)")
    top.set_ylim(0, 1)
    top.set_title(f"{result.replicates} paired replicates: mean daily success and {level} band")
    top.legend(loc="upper left", fontsize=9)

    pp = 100.0
    bottom.plot(daily["day"], pp * daily["difference"], color="black", lw=1.2, label="mean")
    bottom.fill_between(
        daily["day"],
        pp * daily["ci_low"],
        pp * daily["ci_high"],
        color="grey",
        alpha=0.35,
        lw=0,
        label=f"paired {level} interval",
    )
    bottom.axhline(0.0, color="black", lw=0.8)
    for sign in (-1, 1):
        bottom.axhline(
            sign * pp * result.margin,
            color="tab:red",
            ls="--",
            lw=1,
            label=f"equivalence margin ±{pp * result.margin:g} pp" if sign > 0 else None,
        )
    a, b = result.labels
    bottom.set_ylabel(f"{a} − {b} (pp)")
    bottom.set_xlabel("Day")
    bottom.xaxis.set_major_locator(MaxNLocator(integer=True))
    bottom.set_xlim(daily["day"].min(), max(daily["day"].max(), daily["day"].min() + 1))
    bottom.legend(loc="lower right", fontsize=8, ncol=3)
    bottom.set_title(f"Paired difference by day: {result.verdict}")
    return fig


def plot_posterior_error(errors: pd.DataFrame, tolerance: float = POSTERIOR_TOLERANCE) -> Figure:
    """Largest posterior mean and std differences along the run (log scale), against trials.

    Per checkpoint: the largest error over replicates and positions (line and markers) and the
    spread of the per-replicate largest errors (band, smallest to largest replicate).

    Args:
        errors: A :func:`~engage.analysis.fidelity.posterior_error_along_run` result.
        tolerance: Drawn as a dashed reference line.
    """
    per_replicate = errors.groupby(["trials", "replicate"])[
        ["max_abs_mean_error", "max_abs_std_error"]
    ].max()
    spread = per_replicate.groupby("trials").agg(["min", "max"])
    fig, ax = plt.subplots(figsize=(7.5, 4.0), constrained_layout=True)
    for column, label, colour in (
        ("max_abs_mean_error", "max |Δ mean|", "#1f77b4"),
        ("max_abs_std_error", "max |Δ std|", "#d62728"),
    ):
        trials = spread.index.to_numpy()
        ax.plot(trials, spread[(column, "max")], "o-", ms=3, color=colour, label=label)
        ax.fill_between(
            trials, spread[(column, "min")], spread[(column, "max")], color=colour, alpha=0.2, lw=0
        )
    ax.axhline(tolerance, color="black", ls="--", lw=1, label=f"tolerance {tolerance:g}")
    ax.set_yscale("log")
    low = float(np.nanmin(spread.to_numpy()))
    ax.set_ylim(max(low / 10.0, 1e-16) if low > 0 else 1e-16, tolerance * 10.0)
    ax.set_xlim(left=0)
    ax.set_xlabel("Trials observed (all positions)")
    ax.set_ylabel("Largest |exact GP − constant-cost|")
    n_rep = errors["replicate"].nunique()
    replayed = f"{n_rep} replayed replicate" + ("s" if n_rep != 1 else "")
    ax.set_title(
        f"Posterior error over the whole domain, {replayed} (band: range over replicates)",
        fontsize=10,
    )
    ax.legend(loc="lower right", fontsize=9, ncol=3)
    return fig
