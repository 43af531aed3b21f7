"""Tests of engage.plots.explorer: the explorer's figure, from a made-up view (no simulation)."""

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

from engage.plots.explorer import BAND_YLIM, ExplorerView, plot_explorer
from engage.plots.style import STRATEGY_COLOURS, SURFACE_CMAP, strategy_colour


def view(world, time_h=6.0, day=2):
    n_pos = world.n_positions
    times = np.linspace(*world.time_bounds_h, 5)
    distances = np.linspace(*world.distance_bounds_m, 4)
    mean = np.linspace(0.0, 1.0, n_pos * 5 * 4).reshape(n_pos, 5, 4)
    band = np.full((n_pos, 4), 0.4)
    t = np.linspace(*world.time_bounds_h, 6)
    return ExplorerView(
        strategy="ucb",
        preset="paper",
        day=day,
        n_days=3,
        time_h=time_h,
        times=times,
        distances=distances,
        mean=mean,
        n_observations=np.array([3, 0, 1][:n_pos]),
        band_mean=band,
        band_low=band - 0.1,
        band_high=band + 0.1,
        seen=pd.DataFrame({"position": [1, 1, 3], "time_h": [1, 2, 3], "distance_m": [1, 2, 3]}),
        decisions=pd.DataFrame(
            {
                "time_h": t,
                "position": [1, 2, 2, 3, 3, 1],
                "optimal_position": [1, 2, 3, 3, 3, 1],
                "distance_m": np.full(6, 2.0),
                "optimal_distance_m": np.full(6, 2.5),
            }
        ),
        chosen={
            "position": 2,
            "distance_m": 1.5,
            "position_branch": "mean",
            "distance_branch": "ci",
        },
    )


def test_explorer_figure_layout_and_marks(paper_world):
    drawn = view(paper_world)
    fig = plot_explorer(paper_world, drawn)
    assert isinstance(fig, Figure)
    n = paper_world.n_positions
    assert len(fig.axes) == 2 * n + 3
    surfaces, bands, colorbar = fig.axes[:n], fig.axes[n : 2 * n], fig.axes[2 * n]
    position_strip, distance_strip = fig.axes[2 * n + 1 :]
    assert colorbar.get_ylabel() == "posterior mean"
    for k, ax in enumerate(surfaces):
        mesh = ax.collections[0]
        assert mesh.get_cmap().name == SURFACE_CMAP
        assert np.asarray(mesh.get_array()) == pytest.approx(drawn.mean[k].T)
        assert f"({drawn.n_observations[k]} trials)" in ax.get_title()
        assert len(ax.collections[1].get_offsets()) == int((drawn.seen["position"] == k + 1).sum())
    circled = [line for line in surfaces[1].lines if line.get_marker() == "o"]
    assert [(line.get_xdata()[0], line.get_ydata()[0]) for line in circled] == [(6.0, 1.5)]
    assert not [line for line in surfaces[0].lines if line.get_marker() == "o"]
    for ax in bands:
        assert ax.get_ylim() == BAND_YLIM
        learned = next(line for line in ax.lines if line.get_label() == "learned mean")
        assert learned.get_color() == strategy_colour("ucb")
        band = ax.collections[0].get_paths()[0].vertices[:, 1]
        assert (band.min(), band.max()) == pytest.approx((0.3, 0.5))
    optimal = [ax for ax in bands if any(line.get_marker() == "*" for line in ax.lines)]
    assert len(optimal) == 1
    assert "83% at the optimal position" in position_strip.get_title()
    assert position_strip.get_lines()[0].get_color() == STRATEGY_COLOURS["optimal"]
    assert distance_strip.get_ylim() == paper_world.distance_bounds_m
    title = fig._suptitle.get_text()
    assert "ucb (paper preset) after day 2 of 3: 3 approaches so far" in title
    assert "waits at position 2 (mean) and approaches from 1.50 m (ci)" in title
