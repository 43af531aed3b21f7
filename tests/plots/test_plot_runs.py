"""Tests of engage.plots.runs: every figure of a run or a study, from small made-up frames."""

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from engage.analysis.inspection import posterior_grid
from engage.plots.runs import (
    plot_approaches_per_day,
    plot_cumulative_regret,
    plot_daily_success,
    plot_distance_decisions,
    plot_learned_model,
    plot_position_decisions,
    plot_time_constant,
)
from engage.plots.style import STRATEGY_COLOURS, SURFACE_CMAP, UNCERTAINTY_CMAP, strategy_colour
from engage.surrogates import make_surrogate

DAYS = np.arange(1, 6)


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def curves(strategies=("random", "paper-mixed")):
    rows = []
    for s, name in enumerate(strategies):
        for day in DAYS:
            rate = 0.1 + 0.05 * s * day
            rows.append(
                {
                    "strategy": name,
                    "day": day,
                    "success_rate": rate,
                    "ci_low": rate - 0.02,
                    "ci_high": rate + 0.02,
                    "approaches": 80.0 + day,
                    "approaches_ci_low": 78.0 + day,
                    "approaches_ci_high": 82.0 + day,
                    "cumulative_regret": 10.0 * day / (s + 1),
                    "cumulative_regret_ci_low": 9.0 * day / (s + 1),
                    "cumulative_regret_ci_high": 11.0 * day / (s + 1),
                }
            )
    return pd.DataFrame(rows)


def decisions():
    t = np.linspace(0.0, 12.0, 7)
    return pd.DataFrame(
        {
            "time_h": t,
            "position": [1, 1, 2, 2, 3, 3, 1],
            "optimal_position": [1, 1, 2, 3, 3, 3, 1],
            "distance_m": np.linspace(1.0, 4.0, 7),
            "optimal_distance_m": np.full(7, 2.5),
        }
    )


def test_learned_model_rows_and_scales(paper_world):
    gp = make_surrogate("paper", "fast")
    gp.start(1, paper_world.n_positions, paper_world.time_bounds_h, paper_world.distance_bounds_m)
    frame = posterior_grid(gp, paper_world, n_time=5, n_distance=4)
    trials = pd.DataFrame({"position": [1, 1, 2], "time_h": [1, 2, 3], "distance_m": [1, 2, 3]})
    fig = plot_learned_model(frame, trials)
    n = paper_world.n_positions
    assert len(fig.axes) == 3 * n + 3  # three rows of panels and a colour bar per row
    meshes = [ax.collections[0] for ax in fig.axes[: 3 * n]]
    assert [m.get_cmap().name for m in meshes] == [SURFACE_CMAP] * 2 * n + [UNCERTAINTY_CMAP] * n
    assert all(m.get_clim() == (0, 1) for m in meshes[: 2 * n])
    assert fig.axes[n].get_title() == "Position 1: learned mean (0 trials)"
    dots = fig.axes[2 * n].collections[1]  # the trials at position 1 on the uncertainty row
    assert len(dots.get_offsets()) == 2
    assert [fig.axes[3 * n + i].get_ylabel() for i in range(3)] == [
        "P(engagement)",
        "posterior mean",
        "upper − lower (95%)",
    ]


def test_daily_success_lines_bands_and_references():
    fig = plot_daily_success(curves(), references={"optimal": 0.61}, title="T")
    (ax,) = fig.axes
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert set(lines) == {"random", "paper-mixed", "optimal (exact)"}
    assert lines["random"].get_color() == STRATEGY_COLOURS["random"]
    assert lines["optimal (exact)"].get_ydata()[0] == 0.61
    assert len(ax.collections) == 2  # a band per strategy
    assert ax.get_ylim() == (0, 1) and ax.get_title() == "T"
    without = plot_daily_success(curves()[["strategy", "day", "success_rate"]])
    assert not without.axes[0].collections


def test_decision_figures(paper_world):
    fig = plot_position_decisions(decisions(), paper_world.n_positions)
    (ax,) = fig.axes
    assert "86% at the optimal position" in ax.get_title()
    assert ax.get_ylim() == (0.5, paper_world.n_positions + 0.5)
    optimal, policy = ax.get_lines()
    assert list(policy.get_ydata()) == [1, 1, 2, 2, 3, 3, 1]
    fig = plot_distance_decisions(decisions(), paper_world.distance_bounds_m)
    (ax,) = fig.axes
    assert ax.get_ylim() == paper_world.distance_bounds_m
    assert ax.get_ylabel() == "Approach distance (m)"
    assert [line.get_label() for line in ax.get_lines()] == ["optimal", "policy (learned model)"]


def test_approaches_per_day_with_and_without_a_band():
    frame = curves()
    fig = plot_approaches_per_day(frame, expected=82.0)
    (ax,) = fig.axes
    mean, expected = ax.get_lines()
    assert list(mean.get_ydata()) == list(80.0 + DAYS)  # the first strategy's curve
    assert expected.get_label() == "expected (82.0)"
    assert len(ax.collections) == 1
    assert ax.get_ylim()[1] == pytest.approx(1.3 * 85.0)
    bare = plot_approaches_per_day(frame[["strategy", "day", "approaches"]])
    assert not bare.axes[0].collections and len(bare.axes[0].get_lines()) == 1


def test_time_constant_with_and_without_a_fit():
    rates = 0.48 - 0.3 * np.exp(-(DAYS - 1) / 2.0)
    fig = plot_time_constant(DAYS, rates, 0.48, 0.18, 2.0, "paper-mixed")
    (ax,) = fig.axes
    points, fit, tau, asymptote = ax.get_lines()
    assert points.get_color() == strategy_colour("paper-mixed")
    assert fit.get_ydata()[0] == pytest.approx(0.18) and fit.get_ydata()[-1] == pytest.approx(
        rates[-1]
    )
    assert tau.get_xdata()[0] == 3.0
    assert "τ = 2.0 days" in fit.get_label()
    flat = plot_time_constant(DAYS, np.full(5, 0.13), 0.13, 0.13, float("nan"), "random")
    assert len(flat.axes[0].get_lines()) == 1


def test_cumulative_regret_one_banded_line_per_strategy():
    fig = plot_cumulative_regret(curves())
    (ax,) = fig.axes
    lines = ax.get_lines()
    assert [line.get_label() for line in lines] == ["random", "paper-mixed"]
    assert list(lines[1].get_ydata()) == pytest.approx(list(5.0 * DAYS))
    assert len(ax.collections) == 2
    assert ax.get_ylim()[0] == 0
