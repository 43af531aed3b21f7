"""Tests of engage.plots.fidelity: the learning-curve comparison and the posterior error."""

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from engage.analysis.fidelity import POSTERIOR_TOLERANCE, compare_learning_curves
from engage.plots.fidelity import plot_learning_curve_comparison, plot_posterior_error
from engage.plots.style import RUN_COLOURS


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def log(shift=0.0, n_replicates=6, n_days=4, seed=0):
    rng = np.random.default_rng(seed)
    rows = [
        {"replicate": r, "day": d, "success": bool(rng.random() < 0.3 + shift)}
        for r in range(n_replicates)
        for d in range(1, n_days + 1)
        for _ in range(20)
    ]
    return pd.DataFrame(rows)


def test_comparison_draws_both_curves_and_the_paired_difference():
    result = compare_learning_curves(log(), log(0.2, seed=1), labels=("exact", "fast"))
    fig = plot_learning_curve_comparison(result)
    top, bottom = fig.axes
    curves = top.get_lines()
    assert [line.get_label() for line in curves] == ["exact", "fast"]
    assert [line.get_color() for line in curves] == list(RUN_COLOURS)
    assert list(curves[0].get_ydata()) == pytest.approx(result.daily["success_a"].tolist())
    assert "6 paired replicates" in top.get_title()
    mean, zero, minus, plus = bottom.get_lines()
    assert list(mean.get_ydata()) == pytest.approx((100 * result.daily["difference"]).tolist())
    assert (minus.get_ydata()[0], plus.get_ydata()[0]) == pytest.approx((-1.0, 1.0))  # ±1 pp
    assert bottom.get_ylabel() == "exact − fast (pp)"
    assert bottom.get_title() == f"Paired difference by day: {result.verdict}"
    assert bottom.get_xlim() == (1, 4)


def test_posterior_error_on_a_log_axis_below_the_tolerance():
    errors = pd.DataFrame(
        {
            "replicate": [0, 0, 1, 1] * 2,
            "trials": [10] * 4 + [20] * 4,
            "position": [1, 2] * 4,
            "max_abs_mean_error": [1e-8, 2e-8, 3e-8, 1e-8, 1e-7, 2e-7, 4e-7, 1e-7],
            "max_abs_std_error": [1e-9] * 8,
        }
    )
    fig = plot_posterior_error(errors)
    (ax,) = fig.axes
    assert ax.get_yscale() == "log"
    mean, std, tolerance = ax.get_lines()
    assert list(mean.get_xdata()) == [10, 20]
    assert list(mean.get_ydata()) == pytest.approx([3e-8, 4e-7])  # largest over replicates
    assert tolerance.get_ydata()[0] == POSTERIOR_TOLERANCE
    assert ax.get_ylim() == pytest.approx((1e-10, 10 * POSTERIOR_TOLERANCE))
    assert "2 replayed replicates" in ax.get_title()
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    assert (band.min(), band.max()) == pytest.approx((2e-8, 4e-7))  # smallest to largest replicate
