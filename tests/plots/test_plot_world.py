"""Tests of engage.plots.world: the success surfaces, the arrivals and the optimal policy."""

import matplotlib.pyplot as plt
import numpy as np
import pytest

from engage.plots.style import POSITION_COLOURS, STRATEGY_COLOURS, SURFACE_CMAP
from engage.plots.world import plot_arrivals, plot_optimal_policy, plot_surfaces
from engage.world.baselines import arrivals_per_day_expected


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def test_surfaces_share_one_perceptually_uniform_scale(paper_world):
    fig = plot_surfaces(paper_world, n_time=25, n_distance=11)
    n = paper_world.n_positions
    assert len(fig.axes) == n + 1
    *panels, colorbar = fig.axes
    assert colorbar.get_ylabel() == "P(engagement)"
    for k, ax in enumerate(panels):
        (mesh,) = ax.collections
        assert mesh.get_cmap().name == SURFACE_CMAP == "viridis"
        assert mesh.get_clim() == (0.0, 1.0)
        assert mesh.get_array().shape == (11, 25)  # distance x time
        t = np.linspace(*paper_world.time_bounds_h, 25)
        expected = paper_world.surface(k, t, np.array(paper_world.distance_bounds_m[:1]))
        assert np.asarray(mesh.get_array())[0] == pytest.approx(np.ravel(expected))
        assert ax.get_title() == f"Position {k + 1}: {paper_world.positions[k].name}"
        assert ax.get_xlabel() == "Time of day (h)"
        assert ax.get_xlim() == pytest.approx(paper_world.time_bounds_h, abs=0.5)
    assert panels[0].get_ylabel() == "Approach distance (m)"


def test_arrivals_alone_and_with_simulated_days(paper_world):
    fig = plot_arrivals(paper_world)
    (ax,) = fig.axes
    rate = ax.get_lines()[0]
    assert ax.get_ylabel() == "Arrival rate λ(t) (people / h)"
    assert max(rate.get_ydata()) <= paper_world.arrivals.max_rate_per_hour + 1e-9
    assert ax.get_ylim()[1] == pytest.approx(1.15 * paper_world.arrivals.max_rate_per_hour)

    counts = np.array([70, 75, 80, 80, 82, 90])
    fig = plot_arrivals(paper_world, counts)
    assert len(fig.axes) == 2
    hist = fig.axes[1]
    assert len(hist.patches) == counts.max() - counts.min() + 1  # one bar per count
    assert sum(p.get_height() for p in hist.patches) == pytest.approx(1.0)  # density
    expected = arrivals_per_day_expected(paper_world)
    labels = [line.get_label() for line in hist.get_lines()]
    assert f"Poisson({expected:.1f})" in labels
    assert hist.get_title() == f"6 simulated days: mean {counts.mean():.1f}"


def test_optimal_policy_steps_through_the_best_positions(paper_world):
    fig = plot_optimal_policy(paper_world, n_time=49)
    position, distance, best = fig.axes
    t = np.linspace(*paper_world.time_bounds_h, 49)
    (step,) = position.get_lines()
    assert list(step.get_ydata()) == list(paper_world.optimal_position(t) + 1)
    assert step.get_color() == STRATEGY_COLOURS["optimal"]
    assert distance.get_ylim() == paper_world.distance_bounds_m
    lines = best.get_lines()
    assert len(lines) == paper_world.n_positions + 1  # one per position and the optimum
    assert [line.get_color() for line in lines[:-1]] == list(POSITION_COLOURS[: len(lines) - 1])
    top = np.max([line.get_ydata() for line in lines[:-1]], axis=0)
    assert lines[-1].get_ydata() == pytest.approx(top)
    assert best.get_xlabel() == "Time of day (h)"
