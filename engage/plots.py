"""Figures: DataFrames and scenarios in, matplotlib Figures out; :func:`save_figure` writes them.

Every figure of the report is drawn here so that notebooks stay thin and figures stay
consistent: one colour per strategy (:data:`STRATEGY_COLOURS`), axis labels with units, legends,
and 95% bands wherever there are replicates.

Example:
    >>> from engage.scenario_file import load_scenario
    >>> fig = plot_surfaces(load_scenario("paper"))
    >>> len(fig.axes)  # three positions and a colour bar
    4
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from engage.paths import figures_dir
from engage.scenario import Scenario

__all__ = [
    "STRATEGY_COLOURS",
    "plot_approaches_per_day",
    "plot_arrivals",
    "plot_cumulative_regret",
    "plot_daily_success",
    "plot_distance_decisions",
    "plot_learned_model",
    "plot_position_decisions",
    "plot_optimal_policy",
    "plot_surfaces",
    "plot_time_constant",
    "save_figure",
    "strategy_colour",
]

#: One colour per strategy, used by every figure (random red and optimal blue, as in Fig. 4).
STRATEGY_COLOURS: dict[str, str] = {
    "random": "#d62728",
    "oracle": "#1f77b4",
    "optimal": "#1f77b4",
    "paper-mixed": "#000000",
    "decaying-mixed": "#2ca02c",
    "ucb": "#ff7f0e",
    "thompson": "#9467bd",
    "paper-mixed-bernoulli": "#8c564b",
    "paper-mixed:likelihood=bernoulli": "#8c564b",
    "paper-mixed:preset=paper": "#000000",
    "paper-mixed:preset=fitted": "#e377c2",
    "ucb:preset=fitted": "#bcbd22",
}
_POSITION_COLOURS = ("#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860")


def strategy_colour(name: str) -> str:
    """The colour of strategy ``name`` (a stable fallback for names not in the table)."""
    if name in STRATEGY_COLOURS:
        return STRATEGY_COLOURS[name]
    palette = plt.get_cmap("tab10").colors
    return matplotlib.colors.to_hex(palette[sum(map(ord, name)) % len(palette)])


def save_figure(fig: Figure, name: str, dpi: int = 150) -> Path:
    """Write ``fig`` to ``reports/figures/<name>.png`` and return the path."""
    path = figures_dir() / f"{name}.png"
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    return path


def plot_surfaces(scenario: Scenario, n_time: int = 241, n_distance: int = 101) -> Figure:
    """Fig. 3: the ground-truth success probability of each position over time x distance.

    All panels share one colour scale, [0, 1].
    """
    t = np.linspace(*scenario.time_bounds_h, n_time)
    d = np.linspace(*scenario.distance_bounds_m, n_distance)
    n = scenario.n_positions
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.6), sharey=True, constrained_layout=True)
    axes = np.atleast_1d(axes)
    image = None
    for k, ax in enumerate(axes):
        p = scenario.surface(k, t, d)
        image = ax.pcolormesh(t, d, p.T, vmin=0.0, vmax=1.0, cmap="jet", shading="auto")
        ax.set_title(f"Position {k + 1}: {scenario.positions[k].name}")
        ax.set_xlabel("Time of day (h)")
    axes[0].set_ylabel("Approach distance (m)")
    fig.colorbar(image, ax=list(axes), label="P(engagement)")
    return fig


def plot_arrivals(scenario: Scenario, daily_counts: pd.Series | np.ndarray | None = None) -> Figure:
    """Fig. 9 (expected): the arrival rate over the day, and simulated approaches per day.

    Args:
        scenario: The world.
        daily_counts: Optional approaches per simulated day (one value per replicate-day); shown
            as a histogram against the Poisson expectation.
    """
    from engage.expected import arrivals_per_day_expected

    ncols = 1 if daily_counts is None else 2
    fig, axes = plt.subplots(1, ncols, figsize=(5.5 * ncols, 3.6), constrained_layout=True)
    axes = np.atleast_1d(axes)
    t = np.linspace(*scenario.time_bounds_h, 481)
    ax = axes[0]
    ax.plot(t, scenario.arrivals.rate_per_hour(t), color="black")
    ax.axhline(scenario.arrivals.min_rate_per_hour, color="grey", ls=":", lw=1, label="min / max")
    ax.axhline(scenario.arrivals.max_rate_per_hour, color="grey", ls=":", lw=1)
    ax.set_xlabel("Time of day (h)")
    ax.set_ylabel("Arrival rate λ(t) (people / h)")
    ax.set_ylim(0, scenario.arrivals.max_rate_per_hour * 1.15)
    ax.set_title("Arrival rate")
    ax.legend(loc="lower right")
    expected = arrivals_per_day_expected(scenario)
    if daily_counts is not None:
        counts = np.asarray(daily_counts)
        ax = axes[1]
        bins = np.arange(counts.min() - 0.5, counts.max() + 1.5)
        ax.hist(counts, bins=bins, density=True, color="#999999", label="simulated days")
        from scipy.stats import poisson

        k = np.arange(int(counts.min()), int(counts.max()) + 1)
        ax.plot(k, poisson.pmf(k, expected), color="black", label=f"Poisson({expected:.1f})")
        ax.axvline(expected, color="black", ls="--", lw=1)
        ax.set_xlabel("Approaches per day")
        ax.set_ylabel("Fraction of days")
        ax.set_title(f"{counts.size} simulated days: mean {counts.mean():.1f}")
        ax.legend()
    return fig


def plot_optimal_policy(scenario: Scenario, n_time: int = 721) -> Figure:
    """The optimal decisions by time of day: position (Fig. 6, blue) and distance (Fig. 7, blue)."""
    t = np.linspace(*scenario.time_bounds_h, n_time)
    position = scenario.optimal_position(t)
    distance = scenario.best_distance(position, t)
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(7, 7), sharex=True, constrained_layout=True)
    ax1.step(t, position + 1, where="mid", color=STRATEGY_COLOURS["optimal"])
    ax1.set_yticks(range(1, scenario.n_positions + 1))
    ax1.set_ylabel("Position")
    ax1.set_title("Optimal position (Fig. 6, blue)")
    ax2.plot(t, distance, color=STRATEGY_COLOURS["optimal"])
    ax2.set_ylim(*scenario.distance_bounds_m)
    ax2.set_ylabel("Distance (m)")
    ax2.set_title("Optimal approach distance (Fig. 7, blue)")
    best = scenario.best_probability_by_position(t)
    for k in range(scenario.n_positions):
        ax3.plot(
            t,
            best[k],
            color=_POSITION_COLOURS[k % 6],
            label=f"{k + 1}: {scenario.positions[k].name}",
        )
    ax3.plot(t, best.max(axis=0), color="black", ls="--", lw=1, label="optimal")

    ax3.set_ylabel("max_d P(engagement)")
    ax3.set_xlabel("Time of day (h)")
    ax3.set_ylim(0, 1.2)
    ax3.legend(ncol=4, fontsize=8, loc="upper center")
    return fig


def plot_learned_model(frame: pd.DataFrame, trials: pd.DataFrame | None = None) -> Figure:
    """Fig. 5: the learned model beside the ground truth, with its uncertainty.

    Args:
        frame: Output of :func:`engage.inspection.posterior_grid`.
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
    images = [None, None, None]
    for j, k in enumerate(positions):
        sub = frame[frame["position"] == k]
        t = np.sort(sub["time_h"].unique())
        d = np.sort(sub["distance_m"].unique())
        grid = sub.pivot_table(index="distance_m", columns="time_h", values=["p_true", "mean"])
        band = (sub["upper"] - sub["lower"]).to_numpy().reshape(len(t), len(d)).T
        images[0] = axes[0, j].pcolormesh(
            t, d, grid["p_true"].to_numpy(), vmin=0, vmax=1, cmap="jet", shading="auto"
        )
        images[1] = axes[1, j].pcolormesh(
            t, d, grid["mean"].to_numpy(), vmin=0, vmax=1, cmap="jet", shading="auto"
        )
        images[2] = axes[2, j].pcolormesh(
            t, d, band, vmin=0, vmax=width_max, cmap="viridis", shading="auto"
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
    fig.colorbar(images[0], ax=list(axes[0]), label="P(engagement)")
    fig.colorbar(images[1], ax=list(axes[1]), label="posterior mean")
    fig.colorbar(images[2], ax=list(axes[2]), label="upper − lower (95%)")
    return fig


def plot_daily_success(
    daily: pd.DataFrame, references: dict[str, float] | None = None, title: str | None = None
) -> Figure:
    """Fig. 4 / Fig. 8: success rate by day for each strategy, with 95% bands where available.

    Args:
        daily: Columns ``strategy``, ``day``, ``success_rate`` and optionally ``ci_low``,
            ``ci_high`` (e.g. :func:`engage.analysis.summarize_days`).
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
            ``approaches_ci_low`` / ``approaches_ci_high`` (:func:`engage.analysis.summarize_days`).
        expected: The expected number a day (``int lambda(t) dt``), drawn dashed.
    """
    fig, ax = plt.subplots(figsize=(7.5, 3.6), constrained_layout=True)
    first = curves[curves["strategy"] == curves["strategy"].iloc[0]].sort_values("day")
    ax.plot(first["day"], first["approaches"], color="black", label="mean over replicates")
    if "approaches_ci_low" in first:
        ax.fill_between(
            first["day"],
            first["approaches_ci_low"],
            first["approaches_ci_high"],
            color="grey",
            alpha=0.3,
            lw=0,
            label="95% interval",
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
        curves: :func:`engage.analysis.learning_curves` with a scenario (columns ``strategy``,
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
