"""The figures of a rehearsed real place (notebook 10): what a robot learned beside the truth.

* :func:`plot_learned_arrivals` -- the arrival rate a robot learned (its 95% band, and per
  position) over the true ``lambda(t)``;
* :func:`plot_learned_surfaces` -- each position's true success surface above the learned one;
* :func:`plot_learned_baselines` -- per robot, the learned world's random and optimal success
  rates with the posterior draws' band, against the truth;
* :func:`plot_frozen_estimates` -- a frozen strategy's value by the model, by off-policy
  evaluation and in truth.

Example:
    >>> import pandas as pd
    >>> table = pd.DataFrame({"strategy": ["random"], "truth": [0.13], "model": [0.15],
    ...     "model_low": [0.12], "model_high": [0.2], "ope": [0.12], "ope_low": [0.09],
    ...     "ope_high": [0.16]})
    >>> plot_frozen_estimates(table).axes[0].get_xlabel()
    'Success rate per approach, strategy frozen after the fit days'
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from engage.plots.style import SURFACE_CMAP, position_colour, strategy_colour
from engage.robot.traffic import Traffic
from engage.world.scenario import Scenario

__all__ = [
    "plot_frozen_estimates",
    "plot_learned_arrivals",
    "plot_learned_baselines",
    "plot_learned_surfaces",
]


def plot_learned_arrivals(traffic: Traffic, world: Scenario) -> Figure:
    """The learned arrival rate (median, 95% band) and each position's, over the true rate."""
    fig, ax = plt.subplots(figsize=(8.5, 3.8), constrained_layout=True)
    t = np.linspace(*world.time_bounds_h, 481)
    if traffic.overall is not None:
        low, high = traffic.overall.band(t)
        ax.fill_between(t, low, high, color="#2b4c7e", alpha=0.2, lw=0, label="95% band")
        ax.plot(t, traffic.overall.rate_per_hour(t), color="#2b4c7e", lw=2,
                label=f"learned from {traffic.n_arrivals} people")  # fmt: skip
    for position, estimate in traffic.by_position.items():
        ax.plot(t, estimate.rate_per_hour(t), color=position_colour(position), lw=1, alpha=0.8,
                label=f"at position {position} ({world.position_names[position - 1]})")  # fmt: skip
    ax.plot(t, world.arrivals.rate_per_hour(t), color="black", ls="--", lw=1.5, label="truth")
    ax.set_xlabel(f"Local time of day (h, {world.timezone})")
    ax.set_ylabel("Arrivals per hour")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8, ncol=2, loc="upper left")
    return fig


def plot_learned_surfaces(learned: Scenario, world: Scenario, n_time: int = 121) -> Figure:
    """Each position's true success surface (top) and the learned posterior mean (bottom)."""
    t = np.linspace(*world.time_bounds_h, n_time)
    d = np.linspace(*world.distance_bounds_m, 61)
    n = world.n_positions
    fig, axes = plt.subplots(2, n, figsize=(4.0 * n, 6.2), sharex=True, sharey=True,
                             constrained_layout=True, squeeze=False)  # fmt: skip
    image = None
    for row, (scenario, what) in enumerate(((world, "truth"), (learned, "learned"))):
        for k in range(n):
            ax = axes[row, k]
            p = scenario.surface(k, t, d)
            image = ax.pcolormesh(t, d, p.T, vmin=0, vmax=1, cmap=SURFACE_CMAP, shading="auto")
            ax.set_title(f"{k + 1}: {world.position_names[k]} ({what})", fontsize=10)
            if row == 1:
                ax.set_xlabel("Local time of day (h)")
        axes[row, 0].set_ylabel("Approach distance (m)")
    assert image is not None  # a world has a position
    fig.colorbar(image, ax=list(axes.ravel()), label="P(engagement)")
    return fig


def plot_learned_baselines(checks: pd.DataFrame) -> Figure:
    """Per robot: the learned world's random and optimal rates, the draws' 95% band, the truth.

    Args:
        checks: :func:`engage.robot.rehearsal.rehearse_many`'s rows.
    """
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
    x = np.arange(len(checks))
    for ax, name in zip(axes, ("random", "optimal"), strict=True):
        low, high = checks[f"{name}_draws_low"], checks[f"{name}_draws_high"]
        covered = checks[f"{name}_covered"].to_numpy(bool)
        ax.vlines(x, low, high, color=np.where(covered, "#55a868", "#c44e52"), lw=3, alpha=0.6,
                  label="draws' 95% band (green: covers the truth)")  # fmt: skip
        learned = checks[f"{name}_learned"]
        ax.plot(x, learned, "o", color="black", ms=4, label="posterior mean world")
        ax.axhline(checks[f"{name}_truth"].iloc[0], color="black", ls="--", lw=1, label="truth")
        ax.set_title(f"{name.capitalize()} policy: {covered.sum()} of {len(checks)} bands cover")
        ax.set_xlabel("Robot (seed)")
        ax.set_xticks(x, checks["seed"].astype(int).tolist(), fontsize=7)
        ax.set_ylabel("Expected success rate")
    axes[0].legend(fontsize=8, loc="upper left")
    return fig


def plot_frozen_estimates(table: pd.DataFrame) -> Figure:
    """Per strategy: the truth, the model's value (draws' band) and the OPE estimate (95% CI).

    Args:
        table: :func:`engage.robot.rehearsal.frozen_table`.
    """
    n = len(table)
    fig, ax = plt.subplots(figsize=(8, 0.8 + 0.75 * n), constrained_layout=True)
    y = np.arange(n)
    for i, row in enumerate(table.itertuples()):
        colour = strategy_colour(row.strategy)
        # the model's point is the posterior-mean world, which need not lie inside the draws' band
        ax.hlines(i + 0.15, row.model_low, row.model_high, color=colour, lw=2.5, alpha=0.5)
        ax.plot(row.model, i + 0.15, "s", color=colour,
                label="model (learned world; draws' band)" if i == 0 else None)  # fmt: skip
        ax.hlines(i - 0.15, row.ope_low, row.ope_high, color=colour, lw=1.2)
        ax.plot(row.ope, i - 0.15, "o", mfc="white", color=colour,
                label="off-policy (doubly robust; 95% CI)" if i == 0 else None)  # fmt: skip
        ax.plot(row.truth, i, "D", color="black", ms=6, label="truth" if i == 0 else None)
    ax.set_yticks(y, table["strategy"].tolist())
    ax.invert_yaxis()
    ax.set_xlabel("Success rate per approach, strategy frozen after the fit days")
    ax.legend(fontsize=8, loc="lower right")
    return fig
