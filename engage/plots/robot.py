"""The figure of a robot's week through ``engage serve`` (notebook 07).

:func:`plot_robot_week` draws two recordings of the same people
(:meth:`engage.robot.demo.RecordingRobot.records`): the served robot, whose server was killed and
restarted on the way, and an uninterrupted learner. The time axis runs through the week: day
``d`` spans ``[d, d + 1)``, its hours mapped linearly onto it.

Example:
    >>> import pandas as pd
    >>> rows = pd.DataFrame({
    ...     "kind": ["position", "approach", "outcome"] * 2, "day": [1, 1, 1, 2, 2, 2],
    ...     "time_h": [3.0, 3.1, 3.1, 6.0, 6.2, 6.2], "position": [1, 1, 1, 2, 2, 2],
    ...     "decision_id": ["pos-1", "app-2", "app-2", "pos-4", "app-5", "app-5"],
    ...     "distance_m": [None, 1.2, 1.2, None, 2.5, 2.5],
    ...     "success": [None, None, True, None, None, False],
    ...     "after_restart": [False] * 3 + [True] * 3})
    >>> fig = plot_robot_week(rows, rows, restart_at=(2, 5.0), time_bounds_h=(0.0, 12.0),
    ...                       n_positions=2)
    >>> [ax.get_ylabel() for ax in fig.axes]
    ['Success rate', 'Position', 'Approach distance (m)']
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from engage.plots.style import RUN_COLOURS, position_colour

__all__ = ["plot_robot_week"]

_KILL_COLOUR = "#d62728"


def _week_x(frame: pd.DataFrame, time_bounds_h: tuple[float, float]) -> np.ndarray:
    start, end = time_bounds_h
    return frame["day"].to_numpy(float) + (frame["time_h"].to_numpy(float) - start) / (end - start)


def _daily_success(frame: pd.DataFrame) -> pd.DataFrame:
    outcomes = frame[frame["kind"] == "outcome"]
    return outcomes.groupby("day")["success"].agg(["mean", "size"]).astype({"mean": float})


def plot_robot_week(
    served: pd.DataFrame,
    reference: pd.DataFrame,
    restart_at: tuple[int, float] | None,
    time_bounds_h: tuple[float, float],
    n_positions: int,
    labels: tuple[str, str] = ("engage serve (killed, restarted)", "uninterrupted learner"),
) -> Figure:
    """A week of one robot: daily success, positions and distances, with the restart marked.

    Args:
        served: Records of the served robot (``kind``, ``day``, ``time_h``, ``decision_id``,
            ``position``, ``distance_m``, ``success``).
        reference: Records of the uninterrupted run of the same people.
        restart_at: ``(day, time_h)`` of the kill and restart (a red dashed line), or ``None``.
        time_bounds_h: The scenario's day (hours).
        n_positions: Waiting positions.
        labels: The two runs' names.

    Returns:
        Three rows sharing the week axis: the daily success rate of both runs (the uninterrupted
        one a wide pale line under the served one), every position decision (served above,
        uninterrupted below each position's line) and every approach's distance (served: a
        circle in the position's colour, filled if they engaged; uninterrupted: a black dot).
    """
    fig, (rate, where, howfar) = plt.subplots(
        3,
        1,
        figsize=(11.0, 8.6),
        sharex=True,
        constrained_layout=True,
        gridspec_kw={"height_ratios": [1.1, 1.0, 1.4]},
    )
    days = sorted(set(served["day"]) | set(reference["day"]))
    for frame, label, colour, width in (
        (reference, labels[1], RUN_COLOURS[1], 7.0),
        (served, labels[0], RUN_COLOURS[0], 1.6),
    ):
        daily = _daily_success(frame)
        x = np.append(daily.index.to_numpy(float), daily.index[-1] + 1.0)
        y = np.append(daily["mean"].to_numpy(float), daily["mean"].iloc[-1])
        alpha = 0.45 if width > 2 else 1.0
        rate.step(x, y, where="post", color=colour, lw=width, alpha=alpha, label=label)
    for day, row in _daily_success(served).iterrows():
        rate.annotate(
            f"{100 * row['mean']:.0f}% of {row['size']}",
            (day + 0.5, row["mean"]),
            textcoords="offset points",
            xytext=(0, 7),
            ha="center",
            fontsize=8,
            bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none"},
            zorder=5,
        )
    rate.set_ylim(0, 1)
    rate.set_ylabel("Success rate")
    rate.set_title("Daily success rate (engaged / approached)")

    for frame, offset in ((served, 0.17), (reference, -0.17)):
        positions = frame[frame["kind"] == "position"]
        x = _week_x(positions, time_bounds_h)
        y = positions["position"].to_numpy(float) + offset
        colours = [position_colour(p) for p in positions["position"]]
        where.scatter(x, y, c=colours, marker="|", s=60, lw=1.0)
    where.set_yticks(range(1, n_positions + 1))
    where.set_ylim(0.5, n_positions + 0.5)
    where.set_ylabel("Position")
    where.set_title("Where it waited: every position decision (served above, uninterrupted below)")

    approaches = served[served["kind"] == "approach"]
    outcome = served[served["kind"] == "outcome"].set_index("decision_id")["success"]
    engaged = approaches["decision_id"].map(outcome).fillna(False).to_numpy(bool)
    x = _week_x(approaches, time_bounds_h)
    dots = np.array([position_colour(p) for p in approaches["position"]])
    distance = approaches["distance_m"].to_numpy(float)
    howfar.scatter(x[engaged], distance[engaged], s=30, c=dots[engaged], lw=0.8)
    howfar.scatter(
        x[~engaged], distance[~engaged], s=30, facecolors="none", edgecolors=dots[~engaged], lw=1
    )
    ref = reference[reference["kind"] == "approach"]
    howfar.scatter(_week_x(ref, time_bounds_h), ref["distance_m"], s=2.5, c="black", lw=0)
    howfar.set_ylabel("Approach distance (m)")
    howfar.set_title("How close it approached: every approach")
    handles = [
        Line2D([], [], ls="", marker="o", color=position_colour(k), label=f"position {k}")
        for k in range(1, n_positions + 1)
    ]
    handles += [
        Line2D([], [], ls="", marker="o", mfc="grey", mec="grey", label="engaged"),
        Line2D([], [], ls="", marker="o", mfc="none", mec="grey", label="did not engage"),
        Line2D([], [], ls="", marker=".", color="black", label=labels[1]),
    ]
    howfar.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9)
    where.legend(
        handles=handles[:n_positions], loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9
    )

    for ax in (rate, where, howfar):
        for day in days[1:]:
            ax.axvline(day, color="grey", lw=0.6, alpha=0.5)
        if restart_at is not None:
            start, end = time_bounds_h
            x_kill = restart_at[0] + (restart_at[1] - start) / (end - start)
            ax.axvline(x_kill, color=_KILL_COLOUR, ls="--", lw=1.5)
    if restart_at is not None:
        kill = f"SIGKILL and restart (day {restart_at[0]}, {restart_at[1]:g} h)"
        rate.plot([], [], color=_KILL_COLOUR, ls="--", label=kill)
    rate.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9)
    howfar.set_xlim(days[0], days[-1] + 1)
    howfar.set_xticks([d + 0.5 for d in days], [f"day {d}" for d in days])
    howfar.tick_params(axis="x", length=0)
    howfar.set_xlabel(f"The robot's week (each day {time_bounds_h[0]:g}-{time_bounds_h[1]:g} h)")
    return fig
