"""Tests of engage.plots.robot: a robot's week, the served run over the uninterrupted one."""

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from engage.plots import plot_robot_week
from engage.plots.style import RUN_COLOURS, position_colour


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def records(days=3, per_day=4, seed=0):
    """Records as RecordingRobot.records() gives them: position, approach, outcome per person."""
    rng = np.random.default_rng(seed)
    rows = []
    for day in range(1, days + 1):
        for k in range(per_day):
            time_h, position = 1.0 + 2.5 * k, int(rng.integers(1, 4))
            distance, success = float(rng.uniform(0, 5)), bool(rng.random() < 0.5)
            decision = f"app-{day}-{k}"
            rows += [
                {"kind": "position", "day": day, "time_h": time_h, "decision_id": f"pos-{day}-{k}",
                 "position": position, "distance_m": np.nan, "success": None},
                {"kind": "approach", "day": day, "time_h": time_h, "decision_id": decision,
                 "position": position, "distance_m": distance, "success": None},
                {"kind": "outcome", "day": day, "time_h": time_h, "decision_id": decision,
                 "position": position, "distance_m": distance, "success": success},
            ]  # fmt: skip
    frame = pd.DataFrame(rows)
    return frame.assign(success=frame["success"].astype("boolean"))


def test_the_week_shows_both_runs_and_the_restart(tmp_path):
    served = records()
    fig = plot_robot_week(served, served.copy(), (2, 6.0), (0.0, 12.0), n_positions=3)
    rate, where, howfar = fig.axes
    reference_line, served_line = rate.get_lines()[:2]
    assert (served_line.get_color(), reference_line.get_color()) == RUN_COLOURS
    assert reference_line.get_linewidth() > served_line.get_linewidth()  # the wide line beneath
    daily = served[served["kind"] == "outcome"].groupby("day")["success"].mean().to_numpy(float)
    assert list(served_line.get_ydata()) == pytest.approx([*daily, daily[-1]])  # one step a day
    assert list(served_line.get_xdata()) == [1, 2, 3, 4]
    for ax in (rate, where, howfar):  # the kill: day 2 at 6 h of a 0-12 h day
        kills = [line for line in ax.get_lines() if line.get_linestyle() == "--"]
        assert kills and kills[0].get_xdata()[0] == pytest.approx(2.5)
    assert any("SIGKILL and restart (day 2, 6 h)" in t.get_text() for t in rate.get_legend().texts)
    # every position decision of both runs, served above and uninterrupted below each line
    above, below = where.collections[:2]
    positions = served.loc[served["kind"] == "position", "position"].to_numpy(float)
    assert list(above.get_offsets()[:, 1]) == pytest.approx(list(positions + 0.17))
    assert list(below.get_offsets()[:, 1]) == pytest.approx(list(positions - 0.17))
    first = served[served["kind"] == "position"].iloc[0]
    assert above.get_offsets()[0, 0] == pytest.approx(first["day"] + first["time_h"] / 12.0)
    assert tuple(above.get_facecolors()[0][:3]) == pytest.approx(
        plt.matplotlib.colors.to_rgb(position_colour(first["position"]))
    )
    engaged, missed, dots = howfar.collections[:3]
    assert len(engaged.get_offsets()) + len(missed.get_offsets()) == len(dots.get_offsets()) == 12
    assert [t.get_text() for t in howfar.get_xticklabels()] == ["day 1", "day 2", "day 3"]
    assert howfar.get_xlim() == (1, 4)
    fig.savefig(tmp_path / "week.png")


def test_without_a_restart_there_is_no_kill_line():
    served = records(days=1)
    fig = plot_robot_week(served, served, None, (0.0, 12.0), n_positions=3)
    for ax in fig.axes:
        assert not [line for line in ax.get_lines() if line.get_linestyle() == "--"]
