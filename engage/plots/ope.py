"""Figures of off-policy evaluation (notebook 08): estimates beside the truth, and their checks.

- :func:`plot_estimates` -- one log: every frozen target's estimates with their intervals, and
  its exact value where it is known;
- :func:`plot_sharpening` -- the estimates as evaluation days accumulate;
- :func:`plot_calibration` -- many logs: coverage of the 95% intervals and bias in Monte Carlo
  errors, per (logging strategy, target, estimator);
- :func:`plot_bandwidth_bias` -- the kernel's smoothing bias against its bandwidth, log-log;
- :func:`plot_family_coverage` -- the calibration over a family of worlds: coverage per world and
  (logging strategy, target), for the day bootstrap, the default interval and the betting one.

Example:
    >>> import pandas as pd
    >>> table = pd.DataFrame({"target": ["a", "a"], "estimator": ["ips", "dr"],
    ...                       "value": [0.3, 0.32], "ci_low": [0.2, 0.25],
    ...                       "ci_high": [0.4, 0.38], "true_value": [0.31, 0.31]})
    >>> plot_estimates(table).axes[0].get_xlabel()
    'Success rate per approach'
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import FixedLocator, FormatStrFormatter, NullFormatter

__all__ = [
    "plot_bandwidth_bias",
    "plot_calibration",
    "plot_estimates",
    "plot_family_coverage",
    "plot_sharpening",
]

#: One colour per estimator, the same in every figure.
ESTIMATOR_COLOURS = {"ips": "#1f77b4", "snips": "#ff7f0e", "dr": "#2ca02c", "cdr": "#9467bd"}
_TRUTH = "#222222"


def plot_estimates(table: pd.DataFrame, title: str | None = None) -> Figure:
    """Each target's estimates (one marker and 95% interval per estimator) and its truth.

    The interval is drawn from its ends, so that one which does not hold its estimate (the
    betting interval of :mod:`engage.ope.betting`, shared by every estimator) is drawn as it is.

    Args:
        table: Rows ``target``, ``estimator``, ``value``, ``ci_low``, ``ci_high``, and optionally
            ``true_value`` (drawn as a black bar).
        title: The axes' title.
    """
    targets = list(dict.fromkeys(table["target"]))
    estimators = list(dict.fromkeys(table["estimator"]))
    fig, ax = plt.subplots(figsize=(8.5, 0.55 * len(targets) + 1.4))
    offsets = np.linspace(-0.22, 0.22, len(estimators))
    for j, name in enumerate(estimators):
        rows = table[table["estimator"] == name].set_index("target").reindex(targets)
        y = np.arange(len(targets)) + offsets[j]
        colour = ESTIMATOR_COLOURS.get(name, "grey")
        # the interval as a bar from its ends: a betting interval need not hold the estimate
        ax.hlines(y, rows["ci_low"], rows["ci_high"], color=colour, lw=1.2)
        for end in ("ci_low", "ci_high"):
            ax.plot(rows[end], y, "|", color=colour, ms=6)
        ax.plot(rows["value"], y, "o", ms=4, color=colour, label=name)
    if "true_value" in table:
        truth = table.groupby("target", sort=False)["true_value"].first().reindex(targets)
        for i, value in enumerate(truth):
            if np.isfinite(value):
                ax.plot([value, value], [i - 0.35, i + 0.35], color=_TRUTH, lw=2.5)
        ax.plot([], [], color=_TRUTH, lw=2.5, label="true value")
    ax.set_yticks(range(len(targets)), targets)
    ax.invert_yaxis()
    ax.set_xlabel("Success rate per approach")
    ax.grid(axis="x", alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return fig


def plot_sharpening(frame: pd.DataFrame, estimator: str = "dr") -> Figure:
    """Estimates and their intervals as the number of evaluation days grows, one panel per target.

    Args:
        frame: Rows ``target``, ``eval_days``, ``estimator``, ``value``, ``ci_low``, ``ci_high``
            and optionally ``true_value``.
        estimator: Which estimator to draw.
    """
    rows = frame[frame["estimator"] == estimator]
    targets = list(dict.fromkeys(rows["target"]))
    n = len(targets)
    cols = min(3, n)
    fig, axes = plt.subplots(
        (n + cols - 1) // cols, cols, figsize=(3.3 * cols, 2.6 * ((n + cols - 1) // cols)),
        sharex=True, sharey=True, squeeze=False,
    )  # fmt: skip
    colour = ESTIMATOR_COLOURS.get(estimator, "grey")
    for ax, target in zip(axes.flat, targets, strict=False):
        r = rows[rows["target"] == target].sort_values("eval_days")
        ax.fill_between(r["eval_days"], r["ci_low"], r["ci_high"], color=colour, alpha=0.25)
        ax.plot(r["eval_days"], r["value"], "o-", color=colour, ms=3, label=estimator)
        if "true_value" in r and np.isfinite(r["true_value"]).any():
            ax.axhline(float(r["true_value"].iloc[0]), color=_TRUTH, lw=1.2, ls="--", label="true")
        ax.set_title(target, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("Evaluation days")
    for ax in axes[:, 0]:
        ax.set_ylabel("Success rate")
    axes.flat[0].legend(fontsize=7, frameon=False)
    fig.tight_layout()
    return fig


def plot_calibration(table: pd.DataFrame, band: tuple[float, float] = (0.92, 0.98)) -> Figure:
    """Coverage (with Wilson intervals) and bias in Monte Carlo errors, per pair and estimator.

    Args:
        table: :func:`engage.ope.calibration.calibration_table`'s rows.
        band: The coverage band to shade (the issue's 92-98%).
    """
    pairs = list(dict.fromkeys(zip(table["logging"], table["target"], strict=True)))
    estimators = list(dict.fromkeys(table["estimator"]))
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 0.42 * len(pairs) + 1.6), sharey=True)
    offsets = np.linspace(-0.25, 0.25, len(estimators))
    for j, name in enumerate(estimators):
        rows = table[table["estimator"] == name].set_index(["logging", "target"]).reindex(pairs)
        y = np.arange(len(pairs)) + offsets[j]
        colour = ESTIMATOR_COLOURS.get(name, "grey")
        low = rows["coverage"] - rows["coverage_low"]
        high = rows["coverage_high"] - rows["coverage"]
        left.errorbar(
            rows["coverage"], y, xerr=[low, high], fmt="o", ms=4, capsize=2, color=colour,
            label=name,
        )  # fmt: skip
        right.plot(rows["bias_z"], y, "o", ms=4, color=colour, label=name)
    left.axvspan(*band, color="#2ca02c", alpha=0.12, lw=0)
    left.axvline(0.95, color=_TRUTH, lw=0.8, ls=":")
    left.set_xlabel("Share of 95% intervals that hold the truth")
    right.axvspan(-2, 2, color="#2ca02c", alpha=0.12, lw=0)
    right.axvline(0, color=_TRUTH, lw=0.8, ls=":")
    right.set_xlabel("Bias / its Monte Carlo error")
    left.set_yticks(range(len(pairs)), [f"{lg} → {tg}" for lg, tg in pairs], fontsize=8)
    left.invert_yaxis()
    for ax in (left, right):
        ax.grid(axis="x", alpha=0.3)
    left.legend(fontsize=8, frameon=False, loc="lower left")
    fig.tight_layout()
    return fig


def plot_bandwidth_bias(table: pd.DataFrame) -> Figure:
    """``|bias|`` of the kernel estimator against the bandwidth (log-log), with slopes 1 and 2.

    Args:
        table: Rows ``target``, ``bandwidth_m``, ``abs_bias`` (as
            :func:`engage.ope.calibration.bandwidth_bias`, with a ``target`` column).
    """
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for target, rows in table.groupby("target", sort=False):
        ax.loglog(rows["bandwidth_m"], rows["abs_bias"], "o-", ms=4, label=target)
    h = np.asarray(table["bandwidth_m"], dtype=float)
    ref_h = np.array([h.min(), h.max()])
    anchor = float(table["abs_bias"].max())
    ax.loglog(ref_h, anchor * (ref_h / ref_h[1]) ** 2, color="grey", ls="--", lw=1, label="∝ h²")
    ax.loglog(ref_h, anchor * (ref_h / ref_h[1]), color="grey", ls=":", lw=1, label="∝ h")
    ax.set_xlabel("Bandwidth h (m)")
    ax.set_ylabel("|smoothing bias| (success rate)")
    # FixedLocator takes any array of locations (its stubs say Sequence)
    ax.xaxis.set_major_locator(FixedLocator(cast(Sequence[float], np.unique(np.round(h, 2)))))
    ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, frameon=False)
    fig.tight_layout()
    return fig


def plot_family_coverage(
    table: pd.DataFrame, estimator: str = "cdr", floor: float = 0.9, level: float = 0.95
) -> Figure:
    """Coverage per world (rows) and (logging -> target) pair (columns), three ways.

    Panels: the day bootstrap over every run, the default ``interval="auto"`` (the betting
    interval where a run warned), and the betting interval over every run; each cell's number is
    its coverage. Cells below ``floor`` are red, at ``level`` and above blue.

    Args:
        table: :func:`engage.ope.calibration.calibration_table` of a family's runs (a ``world``
            column).
        estimator: The estimator whose bootstrap (and default) interval is shown.
        floor: The coverage the warnings promise where none is raised.
        level: The intervals' nominal level.
    """
    from matplotlib.colors import TwoSlopeNorm

    pick = table[table["estimator"] == estimator].copy()
    bet = table[table["estimator"] == "betting"].set_index(["world", "logging", "target"])
    pick["betting"] = (
        bet["coverage"]
        .reindex(pd.MultiIndex.from_frame(pick[["world", "logging", "target"]]))
        .to_numpy()
    )
    pick["pair"] = pick["logging"].str.replace("-mixed", "") + " → " + pick["target"]
    worlds = list(dict.fromkeys(pick["world"]))
    pairs = list(dict.fromkeys(pick["pair"]))
    panels = [
        ("coverage", f"day bootstrap ({estimator}), every run"),
        ("coverage_auto", "default: bootstrap, betting where warned"),
        ("betting", "betting interval, every run"),
    ]
    fig, axes = plt.subplots(
        1, 3, figsize=(3.2 + 1.1 * len(pairs) * 3, 0.42 * len(worlds) + 1.8), sharey=True
    )
    norm = TwoSlopeNorm(vmin=0.5, vcenter=floor, vmax=1.0)
    for ax, (column, title) in zip(axes, panels, strict=True):
        grid = pick.pivot_table(index="world", columns="pair", values=column, sort=False)
        grid = grid.reindex(index=worlds, columns=pairs)
        image = ax.imshow(grid.to_numpy(), cmap="RdBu", norm=norm, aspect="auto")
        for (i, j), value in np.ndenumerate(grid.to_numpy()):
            if np.isfinite(value):
                ax.text(j, i, f"{value:.2f}", ha="center", va="center", fontsize=7,
                        color="white" if value < 0.7 or value > 0.985 else "black")  # fmt: skip
        ax.set_xticks(range(len(pairs)), pairs, rotation=60, ha="right", fontsize=8)
        ax.set_yticks(range(len(worlds)), worlds, fontsize=8)
        ax.set_title(title, fontsize=9)
    cbar = fig.colorbar(image, ax=axes, fraction=0.02, pad=0.01)
    cbar.set_label(f"coverage of {level:.0%} intervals (red below {floor:.0%})", fontsize=8)
    return fig
