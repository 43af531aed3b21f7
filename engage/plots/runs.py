"""Figures of runs: learned model, learning curves, decisions, time constant and regret.

The learned model is Fig. 5, the learning curves Figs 4, 8 and 9, the decisions Figs 6 and 7.
Each takes what :mod:`engage.analysis.summary` or :mod:`engage.analysis.inspection` computes (a
DataFrame) and returns a Figure: one colour per strategy
(:data:`~engage.plots.style.STRATEGY_COLOURS`), axis labels with units, legends, and 95% bands
wherever there are replicates.

Example:
    >>> import pandas as pd
    >>> daily = pd.DataFrame({"strategy": "random", "day": [1, 2, 3],
    ...                       "success_rate": [0.12, 0.13, 0.14]})
    >>> fig = plot_daily_success(daily, references={"optimal": 0.61})
    >>> [line.get_label() for line in fig.axes[0].get_lines()]
    ['random', 'optimal (exact)']
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.collections import QuadMesh
from matplotlib.figure import Figure

from engage.plots.style import (
    STRATEGY_COLOURS,
    SURFACE_CMAP,
    UNCERTAINTY_CMAP,
    draw_band,
    strategy_colour,
)

__all__ = [
    "plot_approaches_per_day",
    "plot_cumulative_regret",
    "plot_daily_success",
    "plot_distance_decisions",
    "plot_learned_model",
    "plot_position_decisions",
    "plot_time_constant",
]


def plot_learned_model(frame: pd.DataFrame, trials: pd.DataFrame | None = None) -> Figure:
    """Fig. 5: the learned model beside the ground truth, with its uncertainty.

    Args:
        frame: Output of :func:`engage.analysis.inspection.posterior_grid`.
        trials: Optional trial log of the same replicate; its approaches are overlaid as dots on
            the uncertainty row.

    Returns:
        Rows: ground truth, posterior mean (same colour scale, [0, 1]), and the 95% band width
        (``upper - lower``); one column per position.
    """
    positions = sorted(frame["position"].unique())
    n = len(positions)
    fig, axes = plt.subplots(
        3, n, figsize=(4.2 * n, 8.4), sharex=True, sharey=True, constrained_layout=True
    )
    axes = np.asarray(axes).reshape(3, n)
    width_max = float((frame["upper"] - frame["lower"]).max())
    images: list[QuadMesh | None] = [None, None, None]
    for j, k in enumerate(positions):
        sub = frame[frame["position"] == k]
        t = np.sort(sub["time_h"].unique())
        d = np.sort(sub["distance_m"].unique())
        grid = sub.pivot_table(index="distance_m", columns="time_h", values=["p_true", "mean"])
        band = (sub["upper"] - sub["lower"]).to_numpy().reshape(len(t), len(d)).T
        images[0] = axes[0, j].pcolormesh(
            t, d, grid["p_true"].to_numpy(), vmin=0, vmax=1, cmap=SURFACE_CMAP, shading="auto"
        )
        images[1] = axes[1, j].pcolormesh(
            t, d, grid["mean"].to_numpy(), vmin=0, vmax=1, cmap=SURFACE_CMAP, shading="auto"
        )
        images[2] = axes[2, j].pcolormesh(
            t, d, band, vmin=0, vmax=width_max, cmap=UNCERTAINTY_CMAP, shading="auto"
        )
        n_obs = int(sub["n_observations"].iloc[0])
        axes[0, j].set_title(f"Position {k}: ground truth")
        axes[1, j].set_title(f"Position {k}: learned mean ({n_obs} trials)")
        axes[2, j].set_title(f"Position {k}: 95% band width")
        if trials is not None:
            seen = trials[trials["position"] == k]
            axes[2, j].scatter(seen["time_h"], seen["distance_m"], s=2, c="white", alpha=0.5)
        axes[2, j].set_xlabel("Time of day (h)")
    for i in range(3):
        axes[i, 0].set_ylabel("Approach distance (m)")
    truth, mean, width = images
    assert truth is not None and mean is not None and width is not None  # drawn: n >= 1
    fig.colorbar(truth, ax=list(axes[0]), label="P(engagement)")
    fig.colorbar(mean, ax=list(axes[1]), label="posterior mean")
    fig.colorbar(width, ax=list(axes[2]), label="upper − lower (95%)")
    return fig


def plot_daily_success(
    daily: pd.DataFrame, references: dict[str, float] | None = None, title: str | None = None
) -> Figure:
    """Fig. 4 / Fig. 8: success rate by day for each strategy, with 95% bands where available.

    Args:
        daily: Columns ``strategy``, ``day``, ``success_rate`` and optionally ``ci_low``,
            ``ci_high`` (e.g. :func:`engage.analysis.summary.summarize_days`).
        references: Horizontal reference lines, e.g. ``{"random": 0.13, "optimal": 0.61}``
            (exact expectations), drawn dashed in the strategy's colour.
        title: Axes title.
    """
    fig, ax = plt.subplots(figsize=(7.5, 4.2), constrained_layout=True)
    for name, group in daily.groupby("strategy", observed=True, sort=False):
        group = group.sort_values("day")
        colour = strategy_colour(str(name))
        ax.plot(group["day"], group["success_rate"], color=colour, label=str(name), lw=1.5)
        if {"ci_low", "ci_high"} <= set(group.columns) and group["ci_low"].notna().any():
            ax.fill_between(
                group["day"], group["ci_low"], group["ci_high"], color=colour, alpha=0.2, lw=0
            )
    for name, value in (references or {}).items():
        ax.axhline(value, color=strategy_colour(name), ls="--", lw=1, label=f"{name} (exact)")
    ax.set_xlabel("Day")
    ax.set_ylabel("Success rate (engaged / approached)")
    ax.set_ylim(0, 1)
    ax.set_xlim(left=1)
    ax.legend(loc="upper left", ncol=2, fontsize=9)
    if title:
        ax.set_title(title)
    return fig


def plot_position_decisions(decisions: pd.DataFrame, n_positions: int) -> Figure:
    """Fig. 6: the position the policy would choose through a day (black) and the optimal (blue)."""
    fig, ax = plt.subplots(figsize=(7.5, 3.2), constrained_layout=True)
    ax.step(
        decisions["time_h"],
        decisions["optimal_position"],
        where="mid",
        color=STRATEGY_COLOURS["optimal"],
        lw=3,
        alpha=0.6,
        label="optimal",
    )
    ax.plot(decisions["time_h"], decisions["position"], "k.", ms=4, label="policy (learned model)")
    agree = (decisions["position"] == decisions["optimal_position"]).mean()
    ax.set_yticks(range(1, n_positions + 1))
    ax.set_ylim(0.5, n_positions + 0.5)
    ax.set_xlabel("Time of day (h)")
    ax.set_ylabel("Position")
    ax.set_title(f"Position decisions through a day ({100 * agree:.0f}% at the optimal position)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9)
    return fig


def plot_distance_decisions(decisions: pd.DataFrame, bounds_m: tuple[float, float]) -> Figure:
    """Fig. 7: the distance the policy would choose through a day (black) and the optimal (blue)."""
    fig, ax = plt.subplots(figsize=(7.5, 3.2), constrained_layout=True)
    ax.plot(
        decisions["time_h"],
        decisions["optimal_distance_m"],
        color=STRATEGY_COLOURS["optimal"],
        lw=3,
        alpha=0.6,
        label="optimal",
    )
    ax.plot(
        decisions["time_h"], decisions["distance_m"], "k.", ms=4, label="policy (learned model)"
    )
    ax.set_ylim(*bounds_m)
    ax.set_xlabel("Time of day (h)")
    ax.set_ylabel("Approach distance (m)")
    ax.set_title("Distance decisions through a day")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9)
    return fig


def plot_approaches_per_day(curves: pd.DataFrame, expected: float | None = None) -> Figure:
    """Fig. 9: approach trials per day, mean and 95% band across replicates.

    Args:
        curves: Columns ``strategy``, ``day``, ``approaches`` and optionally
            ``approaches_ci_low`` / ``approaches_ci_high``
            (:func:`engage.analysis.summary.summarize_days`).
        expected: The expected number a day (``int lambda(t) dt``), drawn dashed.
    """
    fig, ax = plt.subplots(figsize=(7.5, 3.6), constrained_layout=True)
    first = curves[curves["strategy"] == curves["strategy"].iloc[0]].sort_values("day")
    banded = "approaches_ci_low" in first
    draw_band(
        ax,
        first["day"],
        first["approaches"],
        first["approaches_ci_low"] if banded else None,
        first["approaches_ci_high"] if banded else None,
    )
    if expected is not None:
        ax.axhline(expected, color="black", ls="--", lw=1, label=f"expected ({expected:.1f})")
    ax.set_xlabel("Day")
    ax.set_ylabel("Approach trials per day")
    ax.set_ylim(0, max(float(first["approaches"].max()) * 1.3, 1.0))
    ax.set_xlim(left=1)
    ax.legend(loc="lower right")
    return fig


def plot_time_constant(
    days: np.ndarray, rates: np.ndarray, r_inf: float, r_1: float, tau_days: float, label: str
) -> Figure:
    """The learning curve and its fitted exponential ``r_inf - (r_inf - r_1) exp(-(d-1)/tau)``."""
    fig, ax = plt.subplots(figsize=(7.5, 3.6), constrained_layout=True)
    ax.plot(days, rates, "o", ms=3, color=strategy_colour(label), label=f"{label}: mean daily rate")
    if np.isfinite(tau_days):
        d = np.linspace(days.min(), days.max(), 400)
        fit = r_inf - (r_inf - r_1) * np.exp(-(d - 1) / tau_days)
        ax.plot(d, fit, color="grey", lw=2, label=f"exponential fit, τ = {tau_days:.1f} days")
        ax.axvline(1 + tau_days, color="grey", ls=":", lw=1)
        ax.axhline(r_inf, color="grey", ls="--", lw=1, label=f"asymptote {r_inf:.3f}")
    ax.set_xlabel("Day")
    ax.set_ylabel("Success rate")
    ax.set_ylim(0, 1)
    ax.legend(loc="lower right")
    return fig


def plot_cumulative_regret(curves: pd.DataFrame) -> Figure:
    """Cumulative expected regret against the oracle by day, mean and 95% band per strategy.

    Args:
        curves: :func:`engage.analysis.summary.learning_curves` with a scenario (columns
        ``strategy``,
            ``day``, ``cumulative_regret``, ``cumulative_regret_ci_low/high``).
    """
    fig, ax = plt.subplots(figsize=(7.5, 4.2), constrained_layout=True)
    for name, group in curves.groupby("strategy", observed=True, sort=False):
        group = group.sort_values("day")
        colour = strategy_colour(str(name))
        ax.plot(group["day"], group["cumulative_regret"], color=colour, label=str(name))
        ax.fill_between(
            group["day"],
            group["cumulative_regret_ci_low"],
            group["cumulative_regret_ci_high"],
            color=colour,
            alpha=0.2,
            lw=0,
        )
    ax.set_xlabel("Day")
    ax.set_ylabel("Cumulative expected regret (lost engagements)")
    ax.set_xlim(left=1)
    ax.set_ylim(bottom=0)
    ax.legend(loc="upper left", fontsize=9)
    ax.set_title("Regret against the oracle: Σ (p*(t) − p(position, t, d)) over approaches")
    return fig
