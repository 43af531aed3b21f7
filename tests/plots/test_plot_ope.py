"""The off-policy figures draw what they are given: markers, intervals, truths, reference slopes."""

from __future__ import annotations

import numpy as np
import pandas as pd

from engage.plots.ope import plot_bandwidth_bias, plot_calibration, plot_estimates, plot_sharpening


def test_estimates_draw_one_series_per_estimator_and_the_truth():
    table = pd.DataFrame({
        "target": ["a", "a", "b", "b"], "estimator": ["ips", "dr"] * 2,
        "value": [0.3, 0.32, 0.5, 0.52], "ci_low": [0.2, 0.25, 0.4, 0.45],
        "ci_high": [0.4, 0.38, 0.6, 0.58], "true_value": [0.31, 0.31, 0.55, 0.55],
    })  # fmt: skip
    fig = plot_estimates(table, title="t")
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert sorted(labels) == ["dr", "ips", "true value"]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["a", "b"]


def test_sharpening_has_one_panel_per_target():
    rows = [{"target": t, "eval_days": m, "estimator": "dr", "value": 0.4, "ci_low": 0.3,
             "ci_high": 0.5, "true_value": 0.42} for t in "abcd" for m in (2, 5)]  # fmt: skip
    fig = plot_sharpening(pd.DataFrame(rows))
    assert sum(ax.get_visible() for ax in fig.axes) == 4


def test_calibration_and_bandwidth_figures():
    table = pd.DataFrame({
        "logging": "l", "target": ["a", "a", "b", "b"], "estimator": ["ips", "dr"] * 2,
        "coverage": [0.95, 0.9, 0.93, 0.97], "coverage_low": 0.9, "coverage_high": 0.99,
        "bias_z": [0.1, -1.0, 2.5, 0.0],
    })  # fmt: skip
    fig = plot_calibration(table)
    assert fig.axes[0].get_xlabel().startswith("Share of 95% intervals")
    bias = pd.DataFrame({"target": "g", "bandwidth_m": [0.1, 0.2, 0.4],
                         "abs_bias": 0.01 * np.array([0.1, 0.2, 0.4]) ** 2})  # fmt: skip
    fig = plot_bandwidth_bias(bias)
    assert fig.axes[0].get_xscale() == "log" and len(fig.axes[0].lines) == 3
