"""engage.plots.sensitivity: the time constant by reading and the bounds of the paper's anchors."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pandas as pd

from engage.plots import plot_anchor_bounds, plot_time_constant_by_reading
from engage.reproduction import anchor_tau_bounds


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
