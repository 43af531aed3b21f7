"""Figures: DataFrames and scenarios in, matplotlib Figures out; :func:`save_figure` writes them.

Every figure of the report is drawn in this package, so that notebooks stay thin and figures stay
consistent: one colour per strategy (:data:`STRATEGY_COLOURS`) and per position
(:data:`POSITION_COLOURS`), one perceptually uniform colour map for success probabilities
(:data:`SURFACE_CMAP`), axis labels with units, legends, and 95% bands wherever there are
replicates. The statistics behind them live elsewhere (:mod:`engage.analysis.summary`,
:mod:`engage.analysis.fidelity`, :mod:`engage.analysis.fixed_vs_fitted`,
:mod:`engage.analysis.inspection`).

- :mod:`engage.plots.world` -- the world: success surfaces (Fig. 3), arrivals, optimal policy;
- :mod:`engage.plots.runs` -- runs: learned model (Fig. 5), learning curves, decisions,
  time constant, regret;
- :mod:`engage.plots.fidelity` -- exact GP against the constant-cost engine (notebook 06);
- :mod:`engage.plots.fixed_vs_fitted` -- fitted hyperparameters and paired regret (notebook 05);
- :mod:`engage.plots.robot` -- a robot's week through ``engage serve`` (notebook 07);
- :mod:`engage.plots.real_place` -- what a robot learned in a rehearsed real place beside the
  truth (notebook 10);
- :mod:`engage.plots.change` -- a world that changes: daily success beside each day's optimum
  (notebook 11);
- :mod:`engage.plots.ope` -- off-policy estimates, their calibration and bandwidth (notebook 08);
- :mod:`engage.plots.ranking` -- the strategies ranked across generated worlds
  (:mod:`engage.analysis.ranking`): ranks as a heat map, regret per world;
- :mod:`engage.plots.sensitivity` -- the time constant under each reading of the paper's open
  choices, and the time constants its anchors allow (notebook 09,
  :mod:`engage.analysis.sensitivity`);
- :mod:`engage.plots.bench` -- ``engage bench``'s whole studies, old code beside new;
- :mod:`engage.plots.explorer` -- the figure of :meth:`engage.explorer.session.Explorer.show`;
- :mod:`engage.plots.style` -- the shared colours.

Every figure function is re-exported here: ``from engage.plots import plot_surfaces``.

Example:
    >>> from engage.world.scenario_file import load_scenario
    >>> fig = plot_surfaces(load_scenario("paper"))
    >>> len(fig.axes)  # three positions and a colour bar
    4
"""

from __future__ import annotations

import io
from pathlib import Path

from matplotlib.figure import Figure

from engage.plots.bench import plot_study_comparison
from engage.plots.change import plot_arrival_profiles, plot_changing_world
from engage.plots.explorer import ExplorerView, plot_explorer
from engage.plots.fidelity import plot_learning_curve_comparison, plot_posterior_error
from engage.plots.fixed_vs_fitted import plot_hyperparameter_trajectories, plot_paired_regret
from engage.plots.ope import (
    plot_bandwidth_bias,
    plot_calibration,
    plot_estimates,
    plot_family_coverage,
    plot_sharpening,
)
from engage.plots.ranking import plot_rank_heatmap, plot_regret_across_worlds
from engage.plots.real_place import (
    plot_frozen_estimates,
    plot_learned_arrivals,
    plot_learned_baselines,
    plot_learned_surfaces,
)
from engage.plots.robot import plot_robot_week
from engage.plots.runs import (
    plot_approaches_per_day,
    plot_cumulative_regret,
    plot_daily_success,
    plot_distance_decisions,
    plot_learned_model,
    plot_position_decisions,
    plot_time_constant,
)
from engage.plots.sensitivity import (
    plot_anchor_bounds,
    plot_curve_against_anchors,
    plot_time_constant_by_reading,
)
from engage.plots.style import (
    POSITION_COLOURS,
    RUN_COLOURS,
    STRATEGY_COLOURS,
    SURFACE_CMAP,
    UNCERTAINTY_CMAP,
    draw_band,
    position_colour,
    strategy_colour,
)
from engage.plots.world import plot_arrivals, plot_optimal_policy, plot_surfaces
from engage.system.files import atomic_write
from engage.system.paths import figures_dir

__all__ = [
    "POSITION_COLOURS",
    "RUN_COLOURS",
    "STRATEGY_COLOURS",
    "SURFACE_CMAP",
    "UNCERTAINTY_CMAP",
    "ExplorerView",
    "draw_band",
    "plot_anchor_bounds",
    "plot_approaches_per_day",
    "plot_arrival_profiles",
    "plot_arrivals",
    "plot_cumulative_regret",
    "plot_curve_against_anchors",
    "plot_daily_success",
    "plot_distance_decisions",
    "plot_explorer",
    "plot_hyperparameter_trajectories",
    "plot_learned_model",
    "plot_learning_curve_comparison",
    "plot_optimal_policy",
    "plot_paired_regret",
    "plot_position_decisions",
    "plot_rank_heatmap",
    "plot_regret_across_worlds",
    "plot_posterior_error",
    "plot_bandwidth_bias",
    "plot_calibration",
    "plot_changing_world",
    "plot_estimates",
    "plot_family_coverage",
    "plot_frozen_estimates",
    "plot_learned_arrivals",
    "plot_learned_baselines",
    "plot_learned_surfaces",
    "plot_robot_week",
    "plot_sharpening",
    "plot_study_comparison",
    "plot_surfaces",
    "plot_time_constant",
    "plot_time_constant_by_reading",
    "position_colour",
    "save_figure",
    "write_figure",
    "strategy_colour",
]


def write_figure(fig: Figure, path: str | Path, dpi: int = 150, tight: bool = True) -> Path:
    """Render ``fig`` in the format of ``path``'s suffix and write it atomically.

    Args:
        fig: The figure.
        path: Where it goes (``.png``, ``.svg``, ``.pdf``).
        dpi: Resolution of raster formats.
        tight: Crop to the drawn area (``bbox_inches="tight"``).

    Returns:
        ``path``, as a :class:`~pathlib.Path`.

    Raises:
        StorageError: The write was refused (nothing is left behind).
    """
    path = Path(path)
    buffer = io.BytesIO()
    fig.savefig(buffer, format=path.suffix[1:], dpi=dpi, bbox_inches="tight" if tight else None)
    atomic_write(path, buffer.getvalue())
    return path


def save_figure(fig: Figure, name: str, dpi: int = 150) -> Path:
    """Write ``fig`` to ``reports/figures/<name>.png`` and return the path."""
    return write_figure(fig, figures_dir() / f"{name}.png", dpi=dpi)
