"""engage.plots.sensitivity: the time constant by reading and the bounds of the paper's anchors."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pandas as pd
import pytest

from engage.analysis.reproduction import anchor_tau_bounds
from engage.plots import (
    plot_anchor_bounds,
    plot_curve_against_anchors,
    plot_time_constant_by_reading,
)


def _table(n=4):
    rng = np.random.default_rng(0)
    tau = rng.uniform(2, 9, n)
    table = pd.DataFrame({"reading": [f"reading {i}" for i in range(n)],
                          "group": ["a", "a", "b", "c"][:n], "anchors_met": [8, 7, 6, 5][:n],
                          "anchors": 10})  # fmt: skip
    for unit, scale in (("days", 1.0), ("approaches", 80.0)):
        table[f"time_constant_{unit}"] = tau * scale
        table[f"time_constant_{unit}_ci_low"] = tau * scale * 0.9
        table[f"time_constant_{unit}_ci_high"] = tau * scale * 1.1
    return table


def test_one_dot_and_one_interval_per_reading_in_each_panel():
    table = _table()
    fig = plot_time_constant_by_reading(table)
    days, approaches = fig.axes[:2]
    assert [t.get_text() for t in days.get_yticklabels()] == table["reading"].tolist()
    for ax, column in ((days, "time_constant_days"), (approaches, "time_constant_approaches")):
        dots = [line for line in ax.get_lines() if line.get_marker() == "o"]
        assert sorted(line.get_xdata()[0] for line in dots) == sorted(table[column])
    (right,) = approaches.child_axes  # the anchors met, on the right
    assert [t.get_text() for t in right.get_yticklabels()] == ["8/10", "7/10", "6/10", "5/10"]


def test_a_reading_without_a_fit_says_so():
    table = _table()
    table.loc[1, ["time_constant_days", "time_constant_days_ci_low",
                  "time_constant_days_ci_high"]] = np.nan  # fmt: skip
    fig = plot_time_constant_by_reading(table)
    assert "no fit" in [t.get_text() for t in fig.axes[0].texts]


def test_anchor_bounds_draw_each_ceiling_and_mark_empty_ranges():
    bounds = {"52%": anchor_tau_bounds(r_inf=0.52), "54%": anchor_tau_bounds(r_inf=0.54)}
    fig = plot_anchor_bounds(bounds, tau=3.6)
    (ax,) = fig.axes
    labels = [t.get_text() for t in ax.get_yticklabels()]
    assert labels[-1] == "all together" and len(labels) == 7
    crosses = [line for line in ax.get_lines() if line.get_marker() == "x"]
    assert len(crosses) == 1  # at 54% all five anchors miss each other
    assert any(line.get_label() == "engage: 3.6 days" for line in ax.get_lines())


def test_curve_against_anchors_draws_the_curve_each_exponential_and_each_anchor():
    days = np.arange(1, 31)
    curve = pd.DataFrame({"day": days, "success_rate": 0.5 - 0.3 * np.exp(-(days - 1) / 3.0)})
    curve = curve.assign(ci_low=curve["success_rate"] - 0.01, ci_high=curve["success_rate"] + 0.01)
    fig = plot_curve_against_anchors(curve, [7.0, 8.0], 0.18, 0.52,
                                     [(1, 0.18, "day 1"), (20, 0.455, "day 20")])  # fmt: skip
    (ax,) = fig.axes
    dashed = [line for line in ax.get_lines() if line.get_linestyle() == "--"]
    assert len(dashed) == 2
    tau7 = dashed[0]
    x, y = tau7.get_xdata(), tau7.get_ydata()
    assert y[0] == pytest.approx(0.18) and np.interp(20, x, y) == pytest.approx(
        0.52 - 0.34 * np.exp(-19 / 7.0), abs=1e-3
    )
    assert [t.get_text() for t in ax.texts] == ["day 1", "day 20"]
    assert sum(line.get_marker() == "X" for line in ax.get_lines()) == 2
