"""Tests of engage.plots.fixed_vs_fitted: the trajectory figure and the paired regret figure."""

import itertools

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from engage.analysis.fixed_vs_fitted import HYPERPARAMETER_LABELS
from engage.plots.fixed_vs_fitted import plot_hyperparameter_trajectories, plot_paired_regret
from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies import make_strategy
from engage.surrogates import DEFAULT_BOUNDS, LearnerConfig
from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def trace(n_days=4, n_models=5, n_positions=3, seed=0):
    """A hyperparameter trace: every field inside the fitting box, one row per model and day."""
    rng = np.random.default_rng(seed)
    keys = list(itertools.product(range(1, n_days + 1), range(n_models), range(1, n_positions + 1)))
    frame = pd.DataFrame(keys, columns=["day", "replicate", "position"])
    for name, (lower, upper) in DEFAULT_BOUNDS.items():
        frame[name] = rng.uniform(lower, upper, len(frame))
    return frame


def test_trajectory_figure_marks_the_paper_value_only_inside_the_box():
    fig = plot_hyperparameter_trajectories(
        trace(), PAPER_HYPERPARAMETERS, DEFAULT_BOUNDS, ["a", "b", "c"]
    )
    axes = fig.axes
    assert len(axes) == len(HYPERPARAMETER_LABELS)
    for ax, name in zip(axes, HYPERPARAMETER_LABELS, strict=True):
        assert ax.get_ylabel() == HYPERPARAMETER_LABELS[name]
        dashed = [line for line in ax.get_lines() if line.get_linestyle() == "--"]
        texts = " ".join(t.get_text() for t in ax.texts)
        if name == "noise_variance":  # Table I's total noise 2 lies above the box [0.01, 1]
            assert not dashed and "outside the fitting box" in texts
        else:
            assert len(dashed) == 1
            assert dashed[0].get_ydata()[0] == getattr(PAPER_HYPERPARAMETERS, name)
        solid = [line for line in ax.get_lines() if line.get_linestyle() == "-"]
        assert len(solid) == 3  # one median per position
        assert list(solid[0].get_xdata()) == [1, 2, 3, 4]
        dotted = [line.get_ydata()[0] for line in ax.get_lines() if line.get_linestyle() == ":"]
        assert tuple(sorted(dotted)) == dict(DEFAULT_BOUNDS.items())[name]  # the fitting box
    assert axes[0].get_yscale() == "linear" and axes[2].get_yscale() == "log"
    legend = fig.legends[0]
    assert [t.get_text() for t in legend.get_texts()][:3] == ["1: a", "2: b", "3: c"]
    assert "5 models per position" in fig._suptitle.get_text()


def test_paired_regret_figure():
    difference = pd.DataFrame(
        {
            "day": [1, 2, 3],
            "difference": [-1.0, -2.5, -4.0],
            "ci_low": [-1.5, -3.0, -5.0],
            "ci_high": [-0.5, -2.0, -3.0],
            "replicates": 4,
        }
    )
    fig = plot_paired_regret(difference, "oracle − random")
    (ax,) = fig.axes
    assert "(oracle − random)" in ax.get_ylabel()
    (line, zero) = ax.get_lines()
    assert list(line.get_ydata()) == pytest.approx(difference["difference"].tolist())
    assert zero.get_linestyle() == "--"
    (band,) = ax.collections
    low, high = band.get_paths()[0].vertices[:, 1].min(), band.get_paths()[0].vertices[:, 1].max()
    assert (low, high) == (-5.0, -0.5)
    assert plot_paired_regret(difference).axes[0].get_ylabel() == "Cumulative regret difference"


@pytest.mark.slow
def test_fitted_trace_from_a_simulation(paper_world):
    strategy = make_strategy("paper-mixed", learner=LearnerConfig(preset="fitted"))
    simulate(paper_world, strategy, SimulationConfig(n_days=2, n_replicates=2))
    trace = strategy.hyperparameter_trace()
    assert sorted(trace["day"].unique()) == [1, 2]
    for name, (lower, upper) in DEFAULT_BOUNDS.items():
        assert trace[name].between(lower, upper).all(), name
    fig = plot_hyperparameter_trajectories(trace)
    assert len(fig.axes) == 6
