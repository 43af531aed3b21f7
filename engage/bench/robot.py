"""``engage bench --robot``: latency of the robot's HTTP service with weeks of data behind it.

For each strategy label: build a state folder by playing ``days`` simulated days through a
:class:`~engage.robot.learner.Learner` directly (the paper's ~80 approaches a day: 60 days is about
4,900 trials), start ``engage serve`` on it in a separate process (so client and server do not
share an interpreter), and play ``latency_days`` more days through
:class:`~engage.robot.client.RobotClient`, timing every ``/position``, ``/approach`` and
``/outcome`` request from the client's side: the whole round trip, including the fsync of the
event log. Also timed: the server's start (recovery from the newest snapshot plus replay), from
spawning the process to its first ``/healthz`` answer.

The first request of each day is timed apart ("first of a day"): it runs the strategy's
end-of-day work (a refit, for the ``fitted`` preset) and writes the day's snapshot.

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
        self.times: dict[str, list[float]] = {"position": [], "approach": [], "outcome": []}
        self.day_start: list[float] = []  # the first request of each day: the day's end work
        self._day: int | None = None

    def _timed(self, kind: str, *args: Any, **kwargs: Any) -> dict[str, Any]:
        day = args[0] if kind != "outcome" else self._day
        start = time.perf_counter()
        answer = getattr(self.client, kind)(*args, **kwargs)
        elapsed = time.perf_counter() - start
        if day != self._day:
            self._day = day
            self.day_start.append(elapsed)
        else:
            self.times[kind].append(elapsed)
        return answer

    def position(self, *args: Any, **kwargs: Any) -> dict[str, Any]:
        return self._timed("position", *args, **kwargs)

    def approach(self, *args: Any, **kwargs: Any) -> dict[str, Any]:
        return self._timed("approach", *args, **kwargs)

    def outcome(self, *args: Any, **kwargs: Any) -> dict[str, Any]:
        return self._timed("outcome", *args, **kwargs)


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
        ``{"label", "trials", "build_s", "start_s", "position"/"approach"/"outcome": {"n",
        "p50_ms", "p99_ms", "max_ms"}}``.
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
    finally:
        process.terminate()
        process.wait(timeout=30)
    result: dict[str, Any] = {
        "label": label,
        "trials": trials,
        "build_s": build_s,
        "start_s": start_s,
    }
    for kind, times in [*timed.times.items(), ("first of a day", timed.day_start)]:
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
        for kind in ("position", "approach", "outcome", "first of a day"):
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
                    if kind == "first of a day"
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
