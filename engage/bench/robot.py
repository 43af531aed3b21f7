"""``engage bench --robot``: latency of the robot's HTTP service with weeks of data behind it.

For each strategy label: build a state folder by playing ``days`` simulated days through a
:class:`~engage.robot.learner.Learner` directly (the paper's ~80 approaches a day: 60 days is about
4,900 trials), start ``engage serve`` on it in a separate process (so client and server do not
share an interpreter), and play ``latency_days`` more days through
:class:`~engage.robot.client.RobotClient`, timing every ``/position``, ``/approach`` and
``/outcome`` request from the client's side: the whole round trip, including the fsync of the
event log. Also timed: the server's start (recovery from the newest snapshot plus replay), from
spawning the process to its first ``/healthz`` answer.

The first request of each day is timed apart. Over the first ``latency_days`` the robot does
not close its days ("first of a day"): the first request runs the previous day's end-of-day
work (a refit, for the ``fitted`` preset) and writes the day's snapshot. Over as many days
more, each day ends with ``POST /close-day``, as the server's closing watcher sends it at a
site's closing time ("close-day", timed apart): the next morning's first request ("first after
close-day") then has nothing left to do.

Targets (issue 12): p99 <= 20 ms on the fast engine, <= 50 ms on the exact engine.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tabulate import tabulate
from tqdm.auto import tqdm

from engage.robot.client import RobotClient
from engage.robot.learner import Learner
from engage.robot.people import SimulatedPeople
from engage.world.scenario_file import load_scenario

__all__ = ["DEFAULT_ROBOT_LABELS", "TARGET_P99_MS", "main", "robot_latency"]

#: Strategies timed by default: the paper's policy on the fast and on the exact engine.
DEFAULT_ROBOT_LABELS = ("paper-mixed", "paper-mixed:engine=exact")
#: The requests timed, in the table's order.
KINDS = (
    "position",
    "approach",
    "outcome",
    "first of a day",
    "close-day",
    "first after close-day",
)
#: p99 targets in milliseconds, by engine.
TARGET_P99_MS = {"fast": 20.0, "exact": 50.0}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(
    folder: Path, port: int, timeout_s: float = 120.0
) -> tuple[subprocess.Popen, float]:
    """Start ``engage serve folder`` in a new process; wait for ``/healthz``.

    Returns:
        The process and the seconds from spawning it to its first healthy answer.
    """
    start = time.perf_counter()
    process = subprocess.Popen(
        [sys.executable, "-m", "engage.cli.main", "serve", str(folder), "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    with RobotClient(f"http://127.0.0.1:{port}", retry_for_s=timeout_s) as client:
        while True:
            if process.poll() is not None:
                assert process.stderr is not None  # stderr=PIPE
                raise RuntimeError(f"engage serve exited: {process.stderr.read().decode()[-2000:]}")
            try:
                client.healthz()
                break
            except Exception:  # noqa: BLE001 - not up yet
                if time.perf_counter() - start > timeout_s:
                    process.kill()
                    raise
                time.sleep(0.05)
    return process, time.perf_counter() - start


class _TimedClient:
    """A :class:`RobotClient` that records each request's round-trip time by kind."""

    def __init__(self, client: RobotClient) -> None:
        self.client = client
        self.times: dict[str, list[float]] = {
            "position": [],
            "approach": [],
            "outcome": [],
            "first of a day": [],  # runs the day before's end-of-day work
            "close-day": [],
            "first after close-day": [],
        }
        self._day: int | None = None
        self._closed = False

    def _timed(self, kind: str, **kwargs: Any) -> dict[str, Any]:
        day = kwargs["day"] if kwargs.get("day") is not None else self._day
        start = time.perf_counter()
        answer = getattr(self.client, kind)(**kwargs)
        elapsed = time.perf_counter() - start
        if kind == "close_day":
            self.times["close-day"].append(elapsed)
            self._closed = True
        elif day != self._day:
            self._day = day
            self.times["first after close-day" if self._closed else "first of a day"].append(
                elapsed
            )
            self._closed = False
        else:
            self.times[kind].append(elapsed)
        return answer

    def position(
        self,
        day: int | None = None,
        time_h: float | None = None,
        request_id: str | None = None,
        at: str | None = None,
    ) -> dict[str, Any]:
        return self._timed("position", day=day, time_h=time_h, request_id=request_id, at=at)

    def approach(
        self,
        day: int | None = None,
        time_h: float | None = None,
        position: int | None = None,
        request_id: str | None = None,
        at: str | None = None,
    ) -> dict[str, Any]:
        return self._timed(
            "approach", day=day, time_h=time_h, position=position, request_id=request_id, at=at
        )

    def outcome(self, decision_id: str, success: bool) -> dict[str, Any]:
        return self._timed("outcome", decision_id=decision_id, success=success)

    def close_day(self, day: int | None = None, at: str | None = None) -> dict[str, Any]:
        return self._timed("close_day", day=day, at=at)


def robot_latency(
    label: str,
    days: int = 60,
    latency_days: int = 3,
    seed: int = 0,
    folder: Path | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Time the service for one strategy (see the module docstring).

    Returns:
        ``{"label", "trials", "build_s", "start_s", KIND: {"n", "p50_ms", "p99_ms",
        "max_ms"}}`` for each of :data:`KINDS`.
    """
    scenario = load_scenario("paper")
    folder = folder or Path(tempfile.mkdtemp(prefix="engage-bench-robot-")) / "robot"
    people = SimulatedPeople(scenario, seed=seed)
    start = time.perf_counter()
    with Learner.create(folder, label, seed=seed) as robot:
        for day in tqdm(range(1, days + 1), desc=f"{label}: {days} days", disable=not progress):
            people.run(robot, [day])
        trials = robot.status()["trials"]
    build_s = time.perf_counter() - start
    port = _free_port()
    process, start_s = start_server(folder, port)
    try:
        with RobotClient(f"http://127.0.0.1:{port}") as client:
            timed = _TimedClient(client)
            people.run(timed, range(days + 1, days + latency_days + 1))
            people.close_days = True  # now as a site's closing time does: close-day each evening
            first = days + latency_days + 1
            people.run(timed, range(first, first + latency_days + 1))
    finally:
        process.terminate()
        process.wait(timeout=30)
    result: dict[str, Any] = {
        "label": label,
        "trials": trials,
        "build_s": build_s,
        "start_s": start_s,
    }
    for kind, times in timed.times.items():
        ms = np.asarray(times) * 1e3
        result[kind] = {
            "n": ms.size,
            "p50_ms": float(np.percentile(ms, 50)),
            "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(ms.max()),
        }
    return result


def main(
    labels: Sequence[str] = DEFAULT_ROBOT_LABELS, days: int = 60, latency_days: int = 3
) -> int:
    """Print the latency table for ``labels``; exit status 0."""
    rows = []
    for label in labels:
        r = robot_latency(label, days=days, latency_days=latency_days)
        engine = "exact" if "engine=exact" in label else "fast"
        target = TARGET_P99_MS[engine]
        for kind in KINDS:
            k = r[kind]
            rows.append(
                [
                    label,
                    kind,
                    r["trials"],
                    k["n"],
                    f"{k['p50_ms']:.1f}",
                    f"{k['p99_ms']:.1f}",
                    f"{k['max_ms']:.1f}",
                    ""
                    if kind in ("first of a day", "close-day")
                    else f"<= {target:g}" + ("" if k["p99_ms"] <= target else "  MISSED"),
                ]
            )
        rows.append(
            [label, "server start", r["trials"], 1, f"{r['start_s'] * 1e3:.0f}", "", "", ""]
        )
        print(f"{label}: {days} days built in {r['build_s']:.1f} s", flush=True)
    headers = [
        "strategy",
        "request",
        "trials behind",
        "n",
        "p50 ms",
        "p99 ms",
        "max ms",
        "p99 target",
    ]
    print(tabulate(rows, headers=headers))
    return 0
