"""Figures of the world: the success surfaces (Fig. 3), the arrivals (Fig. 9), the optimal policy.

Example:
    >>> from engage.world.scenario_file import load_scenario
    >>> fig = plot_surfaces(load_scenario("paper"))
    >>> len(fig.axes)  # three positions and a colour bar
    4
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from engage.plots.style import STRATEGY_COLOURS, SURFACE_CMAP, position_colour
from engage.world.scenario import Scenario

__all__ = ["plot_arrivals", "plot_optimal_policy", "plot_surfaces"]


def plot_surfaces(scenario: Scenario, n_time: int = 241, n_distance: int = 101) -> Figure:
    """Fig. 3: the ground-truth success probability of each position over time x distance.

    All panels share one colour scale, [0, 1], in the perceptually uniform
    :data:`~engage.plots.style.SURFACE_CMAP` (the paper's Fig. 3 uses a rainbow map).
    """
    t = np.linspace(*scenario.time_bounds_h, n_time)
    d = np.linspace(*scenario.distance_bounds_m, n_distance)
    n = scenario.n_positions
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.6), sharey=True, constrained_layout=True)
    axes = np.atleast_1d(axes)
    image = None
    for k, ax in enumerate(axes):
        p = scenario.surface(k, t, d)
        image = ax.pcolormesh(t, d, p.T, vmin=0.0, vmax=1.0, cmap=SURFACE_CMAP, shading="auto")
        ax.set_title(f"Position {k + 1}: {scenario.positions[k].name}")
        ax.set_xlabel("Time of day (h)")
    axes[0].set_ylabel("Approach distance (m)")
    assert image is not None  # drawn: a scenario has at least one position
    fig.colorbar(image, ax=list(axes), label="P(engagement)")
    return fig


def plot_arrivals(scenario: Scenario, daily_counts: pd.Series | np.ndarray | None = None) -> Figure:
    """Fig. 9 (expected): the arrival rate over the day, and simulated approaches per day.

    Args:
        scenario: The world.
        daily_counts: Optional approaches per simulated day (one value per replicate-day); shown
            as a histogram against the Poisson expectation.
    """
    from engage.world.baselines import arrivals_per_day_expected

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
            color=position_colour(k + 1),
            label=f"{k + 1}: {scenario.positions[k].name}",
        )
    ax3.plot(t, best.max(axis=0), color="black", ls="--", lw=1, label="optimal")

    ax3.set_ylabel("max_d P(engagement)")
    ax3.set_xlabel("Time of day (h)")
    ax3.set_ylim(0, 1.2)
    ax3.legend(ncol=4, fontsize=8, loc="upper center")
    return fig
