"""The explorer's figure: one learner's model and decisions at a chosen day and time of day.

:class:`engage.explorer.session.Explorer` computes an :class:`ExplorerView` (posterior means on a
grid, the band along distance at the chosen time, the decisions through the day) and
:func:`plot_explorer` draws it:

- for every position, the learned posterior mean over time x distance after that day (the
  approaches made so far as dots), with a vertical line at the chosen time of day;
- along distance at that time, the posterior mean and its 95% band beside the ground truth;
- where the policy would wait and how close it would approach at that time (circled), and the
  decisions it would make through the whole day beside the optimal ones.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.artist import Artist
from matplotlib.figure import Figure
from numpy.typing import NDArray

from engage.plots.style import STRATEGY_COLOURS, SURFACE_CMAP, strategy_colour
from engage.world.scenario import Scenario

__all__ = ["BAND_YLIM", "ExplorerView", "plot_explorer"]

#: Fixed y-range of the band panels, so the curves move but the axes do not.
BAND_YLIM = (-0.5, 1.5)


@dataclass(frozen=True)
class ExplorerView:
    """What :func:`plot_explorer` draws: a strategy's model after ``day``, at ``time_h``.

    Args:
        strategy: The strategy's name (its colour, and the title).
        preset: The learner's preset (the title).
        day: The day after which the model stands (``0``: the prior).
        n_days: Days of the run (the title).
        time_h: The chosen time of day (hours).
        times: ``T`` grid times of the surfaces.
        distances: ``D`` grid distances of the surfaces and bands.
        mean: ``P x T x D`` posterior means on the grid.
        n_observations: ``P`` trials seen at each position.
        band_mean: ``P x D`` posterior mean along distance at ``time_h``.
        band_low: ``P x D`` lower end of its 95% band.
        band_high: ``P x D`` upper end of its 95% band.
        seen: The approaches made up to ``day`` (trial log rows; 1-based ``position``).
        decisions: :func:`engage.analysis.inspection.decisions_through_day` with this model.
        chosen: The policy's median decision at ``time_h``
            (:meth:`engage.explorer.session.Explorer.decision_at`: ``position`` 1-based,
            ``distance_m``, ``position_branch``, ``distance_branch``).
    """

    strategy: str
    preset: str
    day: int
    n_days: int
    time_h: float
    times: NDArray[np.float64]
    distances: NDArray[np.float64]
    mean: NDArray[np.float64]
    n_observations: NDArray[np.int64]
    band_mean: NDArray[np.float64]
    band_low: NDArray[np.float64]
    band_high: NDArray[np.float64]
    seen: pd.DataFrame
    decisions: pd.DataFrame
    chosen: Mapping[str, Any]


def plot_explorer(world: Scenario, view: ExplorerView) -> Figure:
    """Draw ``view`` of a model in ``world`` (see :meth:`engage.explorer.session.Explorer.show`).

    Returns:
        A Figure (not registered with pyplot): row 1 the posterior mean of every position over
        time x distance, with a colour bar; row 2 the mean and 95% band along distance at
        ``time_h`` beside the ground truth; rows 3-4 the position and distance decisions through
        the day beside the optimal ones. The policy's choice at ``time_h`` is circled.
    """
    strategy, preset, day, time_h = view.strategy, view.preset, view.day, view.time_h
    chosen, seen = view.chosen, view.seen
    best = int(world.optimal_position(np.array([float(time_h)]))[0])
    best_d = float(world.best_distance(best, float(time_h)))
    colour = strategy_colour(strategy)
    optimal = STRATEGY_COLOURS["optimal"]
    n_pos = world.n_positions

    # A fixed layout: constrained layout would make every redraw slower.
    fig = Figure(figsize=(4.2 * n_pos + 0.6, 10.5))
    gs = fig.add_gridspec(
        4,
        n_pos + 1,
        width_ratios=[1.0] * n_pos + [0.05],
        height_ratios=[3.0, 2.4, 1.4, 1.4],
        left=0.06,
        right=0.94,
        bottom=0.05,
        top=0.91,
        wspace=0.18,
        hspace=0.45,
    )
    surfaces = [fig.add_subplot(gs[0, k]) for k in range(n_pos)]
    bands = [fig.add_subplot(gs[1, k]) for k in range(n_pos)]
    image = None
    for k in range(n_pos):
        ax = surfaces[k]
        image = ax.pcolormesh(
            view.times,
            view.distances,
            view.mean[k].T,
            vmin=0,
            vmax=1,
            cmap=SURFACE_CMAP,
            shading="auto",
        )
        here = seen[seen["position"] == k + 1]
        ax.scatter(here["time_h"], here["distance_m"], s=2, c="white", alpha=0.4, lw=0)
        ax.axvline(time_h, color="white", lw=1.5)
        if k + 1 == chosen["position"]:
            ax.plot(
                time_h,
                chosen["distance_m"],
                "o",
                ms=9,
                mfc="none",
                mec="white",
                mew=2,
                clip_on=False,
            )
        ax.set_title(
            f"{k + 1}: {world.positions[k].name} ({view.n_observations[k]} trials)", fontsize=10
        )
        ax.set_xlabel("Time of day (h)")
        ax.set_xlim(*world.time_bounds_h)
        ax.set_ylim(*world.distance_bounds_m)

        ax = bands[k]
        mean = view.band_mean[k]
        ax.fill_between(
            view.distances,
            view.band_low[k],
            view.band_high[k],
            color=colour,
            alpha=0.18,
            lw=0,
            label="95% band",
        )
        ax.plot(view.distances, mean, color=colour, lw=1.8, label="learned mean")
        truth = world.probability(k, float(time_h), view.distances)
        ax.plot(view.distances, truth, color="grey", ls="--", lw=1.5, label="ground truth")
        if k + 1 == chosen["position"]:
            ax.axvline(chosen["distance_m"], color=colour, ls=":", lw=1.5, label="policy")
        if k == best:
            p_best = float(world.probability(k, float(time_h), best_d))
            ax.plot(best_d, p_best, "*", ms=12, color=optimal, label="optimal", clip_on=False)
        ax.set_ylim(*BAND_YLIM)
        ax.set_xlim(*world.distance_bounds_m)
        ax.set_xlabel("Approach distance (m)")
        ax.set_title(f"Position {k + 1} at t = {time_h:.2f} h", fontsize=10)
    surfaces[0].set_ylabel("Approach distance (m)")
    bands[0].set_ylabel("P(engagement)")
    handles: dict[str, Artist] = {}
    for ax in bands:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, handle)
    bands[0].legend(handles.values(), handles.keys(), loc="upper right", fontsize=8)
    assert image is not None  # drawn: a scenario has at least one position
    fig.colorbar(image, cax=fig.add_subplot(gs[0, n_pos]), label="posterior mean")

    decisions = view.decisions
    agree = float((decisions["position"] == decisions["optimal_position"]).mean())
    ax = fig.add_subplot(gs[2, :n_pos])
    ax.step(
        decisions["time_h"],
        decisions["optimal_position"],
        where="mid",
        color=optimal,
        lw=3,
        alpha=0.6,
        label="optimal",
    )
    ax.plot(decisions["time_h"], decisions["position"], ".", color=colour, ms=4, label="policy")
    ax.axvline(time_h, color="grey", lw=1)
    ax.plot(time_h, chosen["position"], "o", ms=10, mfc="none", mec=colour, mew=2, clip_on=False)
    ax.set_yticks(range(1, n_pos + 1))
    ax.set_ylim(0.5, n_pos + 0.5)
    ax.set_xlim(*world.time_bounds_h)
    ax.set_ylabel("Position")
    ax.set_title(
        f"Decisions through the day with the model after day {day} "
        f"({100 * agree:.0f}% at the optimal position)",
        fontsize=10,
    )
    ax.legend(loc="upper right", fontsize=8, ncol=2)

    ax = fig.add_subplot(gs[3, :n_pos])
    ax.plot(decisions["time_h"], decisions["optimal_distance_m"], color=optimal, lw=3, alpha=0.6)
    ax.plot(decisions["time_h"], decisions["distance_m"], ".", color=colour, ms=4)
    ax.axvline(time_h, color="grey", lw=1)
    ax.plot(time_h, chosen["distance_m"], "o", ms=10, mfc="none", mec=colour, mew=2, clip_on=False)
    ax.set_xlim(*world.time_bounds_h)
    ax.set_ylim(*world.distance_bounds_m)
    ax.set_xlabel("Time of day (h)")
    ax.set_ylabel("Distance (m)")
    ax.set_title("Approach distance at the position chosen", fontsize=10)

    fig.suptitle(
        f"{strategy} ({preset} preset) after day {day} of {view.n_days}: "
        f"{len(seen)} approaches so far\n"
        f"at t = {time_h:.2f} h the policy (median draw) waits at position "
        f"{chosen['position']} ({chosen['position_branch']}) and approaches from "
        f"{chosen['distance_m']:.2f} m ({chosen['distance_branch']}); "
        f"optimal: position {best + 1} from {best_d:.2f} m",
        fontsize=11,
    )
    return fig
