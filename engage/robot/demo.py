"""A robot's week through ``engage serve``, its server killed and restarted mid-week (notebook 07).

The pieces notebook 07 is made of, each small enough to test:

* :class:`RobotServer` -- ``engage serve FOLDER`` in its own process (forked from a forkserver
  that has imported engage once): start it, wait for its ``/healthz``, SIGKILL it and start it
  again, stop it with SIGTERM;
* :class:`RecordingRobot` -- wraps anything with the robot protocol (a
  :class:`~engage.robot.learner.Learner` or a :class:`~engage.robot.client.RobotClient`), records
  every request with its answer, and optionally calls ``restart()`` once, just before the first
  position or approach request at or after a given moment (the request is then sent to a server
  that is still starting: the client retries it, with its ``request_id``, until the new server
  answers);
* :func:`compare_answers` -- two recordings of the same people, request by request: how many
  answers are equal before and after the restart, and the largest decision differences;
* :func:`posterior_difference` -- the largest difference between two learners' posteriors on a
  grid over the whole time x distance domain;
* :func:`screenshot_operator_page` -- the operator page in headless Chromium (Playwright), or
  ``None`` with a note where Chromium or Playwright is missing.

Example:
    A week of simulated people against a learner, recorded (a client of ``engage serve`` is
    recorded the same way; ``restart_at=(4, 6.0)`` with ``restart=server.restart`` kills and
    restarts the server in the middle of day 4):

    >>> import tempfile, pathlib
    >>> from engage.robot import Learner
    >>> from engage.robot.people import SimulatedPeople
    >>> from engage.world.scenario_file import load_scenario
    >>> folder = pathlib.Path(tempfile.mkdtemp()) / "robot"
    >>> with Learner.create(folder, "random", seed=2) as robot:
    ...     recording = RecordingRobot(robot)
    ...     SimulatedPeople(load_scenario("paper"), seed=2).run(recording, range(1, 2))
    >>> records = recording.records()
    >>> sorted(records["kind"].unique()), bool(records["after_restart"].any())
    (['approach', 'outcome', 'position'], False)
    >>> table = compare_answers(records, records)
    >>> bool((table["equal"] == table["requests"]).all())
    True
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import socket
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, cast

import httpx
import numpy as np
import pandas as pd

from engage.robot.learner import Learner
from engage.robot.people import Robot
from engage.strategies.grid import LearningStrategy

__all__ = [
    "RECORD_COLUMNS",
    "RecordingRobot",
    "RobotServer",
    "compare_answers",
    "free_port",
    "posterior_difference",
    "screenshot_operator_page",
]

#: The columns of :meth:`RecordingRobot.records`, one row per request.
RECORD_COLUMNS = (
    "request",
    "kind",
    "day",
    "time_h",
    "decision_id",
    "position",
    "distance_m",
    "probability",
    "branch",
    "success",
    "repeat",
    "after_restart",
    "seconds",
    "answer",
)
#: What the forkserver of :class:`RobotServer` imports once, for every server process it forks.
_PRELOAD = ("engage.robot.service",)
#: Debian's Chromium, which :func:`screenshot_operator_page` drives.
CHROMIUM = Path("/usr/bin/chromium")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on (now)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class RobotServer:
    """``engage serve FOLDER --port PORT`` in a process of its own, started and ended here.

    Each server process is forked from a ``forkserver`` that has imported engage once, and runs
    the command line's own entry point (:func:`engage.cli.main.main`, ``serve FOLDER --port PORT``),
    single-threaded. The first start pays for the imports (torch: several seconds) in the
    forkserver; a restart after a SIGKILL then takes a fraction of a second, as with a supervisor
    that keeps a warm standby. :meth:`start` returns at once (the first start finishes in a
    thread), so the caller can work meanwhile; :meth:`wait_healthy` waits for the server.

    The server's stderr goes to ``log`` (appended across restarts). A server still running when
    the interpreter exits is stopped (it is a daemon process). As with any start method of
    :mod:`multiprocessing` but ``fork``, a script that starts one needs the
    ``if __name__ == "__main__":`` guard (notebooks and tests do not).

    Args:
        folder: A robot state folder (:meth:`Learner.create` or ``engage robot init``).
        port: The port (default: a free one).
        log: Where the server's stderr goes (default: ``server.log`` beside the folder).

    Attributes:
        url: ``http://127.0.0.1:PORT``.
        starts: Processes started so far; ``kills``: of them, SIGKILLed.
    """

    def __init__(self, folder: str | Path, port: int | None = None, log: Path | None = None):
        self.folder = Path(folder).resolve()
        self.port = free_port() if port is None else port
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = Path(log) if log is not None else self.folder.parent / "server.log"
        self.process: multiprocessing.process.BaseProcess | None = None
        self.starts = 0
        self.kills = 0
        self._spawned = math.nan
        self._starting: threading.Thread | None = None
        self._start_error: BaseException | None = None

    def start(self) -> RobotServer:
        """Start a server process (without waiting for it to answer: see :meth:`wait_healthy`)."""
        if self.process is not None and self._started().is_alive():
            raise RuntimeError(f"{self.url}: the server is already running")
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(list(_PRELOAD))
        self.process = context.Process(
            target=_serve_main,
            args=(str(self.folder), self.port, str(self.log)),
            daemon=True,
            name="engage serve",
        )
        self._spawned = time.perf_counter()
        self._start_error = None
        self._starting = threading.Thread(target=self._start_process, daemon=True)
        self._starting.start()
        self.starts += 1
        return self

    def wait_healthy(self, timeout_s: float = 120.0) -> float:
        """Wait for ``/healthz`` to answer; return the seconds since :meth:`start`.

        Raises:
            RuntimeError: The server exited, or did not answer within ``timeout_s`` (the message
                ends with its log).
        """
        start = time.perf_counter()
        process = self._started(timeout_s)
        while True:
            if not process.is_alive():
                raise RuntimeError(f"{self.url}: engage serve exited:\n{self.log_tail()}")
            try:
                httpx.get(f"{self.url}/healthz", timeout=1.0).raise_for_status()
                return time.perf_counter() - self._spawned
            except httpx.HTTPError:
                if time.perf_counter() - start > timeout_s:
                    raise RuntimeError(
                        f"{self.url}: no answer after {timeout_s:g} s:\n{self.log_tail()}"
                    ) from None
                time.sleep(0.05)

    def kill(self) -> None:
        """SIGKILL the server: no shutdown at all (its lock dies with it)."""
        if self.process is not None and self._started().is_alive():
            self.process.kill()
            self.process.join(30)
            self.kills += 1

    def restart(self) -> None:
        """SIGKILL the server and start a new one at once (without waiting for it)."""
        self.kill()
        self.start()

    def stop(self, timeout_s: float = 30.0) -> int | None:
        """SIGTERM the server; return its exit status (0: a clean stop; SIGKILL after a timeout)."""
        if self.process is None:
            return None
        process = self._started()
        if process.is_alive():
            process.terminate()
            process.join(timeout_s)
            if process.is_alive():
                process.kill()
                process.join(timeout_s)
        return process.exitcode

    def log_tail(self, n: int = 3000) -> str:
        """The last ``n`` characters of the server's log."""
        return self.log.read_text(errors="replace")[-n:] if self.log.exists() else ""

    def _start_process(self) -> None:
        try:
            assert self.process is not None  # set by start() before this thread runs
            self.process.start()  # the first start waits for the forkserver's imports
        except BaseException as err:  # noqa: BLE001 - re-raised by _started()
            self._start_error = err

    def _started(self, timeout_s: float = 120.0) -> multiprocessing.process.BaseProcess:
        if self._starting is not None:
            self._starting.join(timeout_s)
            if self._starting.is_alive():
                raise RuntimeError(f"{self.url}: the server process did not start in {timeout_s} s")
        if self._start_error is not None:
            raise RuntimeError(f"{self.url}: cannot start engage serve") from self._start_error
        return cast(multiprocessing.process.BaseProcess, self.process)  # set by start()


def _serve_main(folder: str, port: int, log: str) -> None:
    """A server process: stderr to ``log``, then ``engage serve FOLDER --port PORT`` (one thread).

    Exits as the command would: 0 when served to the end, 2 with one line ``engage: error: ...``
    when the folder cannot be served (the test of a failed start reads it in ``log``).
    """
    from engage.robot.service import serve
    from engage.system.errors import EngageError
    from engage.system.threads import single_threaded

    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 2)
    os.close(fd)
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    os.close(null)
    with single_threaded():
        try:
            serve(folder, port=port)
        except EngageError as err:
            print(f"engage: error: {err}", file=sys.stderr, flush=True)
            sys.exit(2)
    sys.exit(0)


class RecordingRobot:
    """The robot protocol, forwarded to ``robot``; every request and answer recorded.

    Args:
        robot: A learner or a client.
        restart_at: ``(day, time_h)``: call ``restart`` once, just before the first position or
            approach request at or after this moment (``None``: never).
        restart: What restarting is (e.g. :meth:`RobotServer.restart`).

    Attributes:
        restart_request: The number (from 1) of the first request after the restart, or ``None``.
    """

    def __init__(
        self,
        robot: Robot,
        restart_at: tuple[int, float] | None = None,
        restart: Callable[[], None] | None = None,
    ) -> None:
        if (restart_at is None) != (restart is None):
            raise ValueError("restart_at and restart go together")
        self.robot = robot
        self.restart_at = restart_at
        self._restart = restart
        self.restart_request: int | None = None
        self._rows: list[dict[str, Any]] = []
        self._approaches: dict[str, dict[str, Any]] = {}

    def position(self, day: int, time_h: float, request_id: str | None = None) -> dict[str, Any]:
        """Where to wait now (recorded)."""
        self._maybe_restart(day, time_h)
        return self._record("position", self.robot.position, day, time_h, request_id=request_id)

    def approach(
        self, day: int, time_h: float, position: int | None = None, request_id: str | None = None
    ) -> dict[str, Any]:
        """How close to approach (recorded)."""
        self._maybe_restart(day, time_h)
        kwargs: dict[str, Any] = {"request_id": request_id}
        if position is not None:
            kwargs["position"] = position
        answer = self._record("approach", self.robot.approach, day, time_h, **kwargs)
        self._approaches[answer["decision_id"]] = answer
        return answer

    def outcome(self, decision_id: str, success: bool) -> dict[str, Any]:
        """An approach's outcome (recorded with the approach's day, time and decision)."""
        return self._record("outcome", self.robot.outcome, decision_id, success)

    def records(self) -> pd.DataFrame:
        """One row per request, in order (:data:`RECORD_COLUMNS`).

        ``probability`` is a position's probability or an approach's density (``NaN`` where
        there is none, and for outcomes); outcome rows repeat their approach's day, time,
        position and distance;
        ``answer`` is the answer as canonical JSON without its ``repeat`` flag (equal answers,
        equal strings); ``seconds`` is the request's round trip.
        """
        frame = pd.DataFrame(self._rows, columns=list(RECORD_COLUMNS))
        return frame.astype({"success": "boolean", "probability": float, "distance_m": float})

    def _maybe_restart(self, day: int, time_h: float) -> None:
        if self.restart_at is None or self.restart_request is not None:
            return
        if (day, time_h) >= self.restart_at:
            self.restart_request = len(self._rows) + 1
            assert self._restart is not None  # given with restart_at
            self._restart()

    def _record(self, kind: str, call: Callable[..., dict[str, Any]], *args: Any, **kwargs: Any):
        start = time.perf_counter()
        answer = call(*args, **kwargs)
        seconds = time.perf_counter() - start
        about = self._approaches.get(answer["decision_id"], answer) if kind == "outcome" else answer
        by_kind = {"position": answer.get("probability"), "approach": answer.get("density")}
        probability = by_kind.get(kind)
        self._rows.append(
            {
                "request": len(self._rows) + 1,
                "kind": kind,
                "day": about["day"],
                "time_h": about["time_h"],
                "decision_id": answer["decision_id"],
                "position": about["position"],
                "distance_m": about.get("distance_m", math.nan) if kind != "position" else math.nan,
                "probability": math.nan if probability is None else probability,
                "branch": answer.get("branch"),
                "success": answer.get("success") if kind == "outcome" else None,
                "repeat": bool(answer.get("repeat", False)),
                "after_restart": self.restart_request is not None,
                "seconds": seconds,
                "answer": json.dumps(
                    {k: v for k, v in answer.items() if k != "repeat"}, sort_keys=True
                ),
            }
        )
        return answer


def compare_answers(served: pd.DataFrame, reference: pd.DataFrame) -> pd.DataFrame:
    """Two recordings of the same requests, compared answer by answer.

    Args:
        served: The records of the run to check (its ``after_restart`` splits it in two).
        reference: The records of the uninterrupted run.

    Returns:
        One row per period (``before restart``, ``after restart``, ``all``) and kind (and a row
        for all kinds): ``requests``, ``equal`` (answers equal field for field),
        ``max_abs_distance_diff_m`` and ``max_abs_probability_diff`` (over approaches and
        positions; 0.0 where equal, NaN where none).

    Raises:
        ValueError: The two recordings are not of the same requests (kind, day and time).
    """
    same = ["kind", "day", "time_h"]
    if len(served) != len(reference) or not served[same].equals(reference[same]):
        raise ValueError("the two recordings are not of the same requests (kind, day, time_h)")
    both = served.assign(
        equal=served["answer"].to_numpy() == reference["answer"].to_numpy(),
        distance_diff=(served["distance_m"] - reference["distance_m"]).abs().to_numpy(),
        probability_diff=(served["probability"] - reference["probability"]).abs().to_numpy(),
        period=np.where(served["after_restart"], "after restart", "before restart"),
    )
    rows = []
    for period in ("before restart", "after restart", "all"):
        part = both if period == "all" else both[both["period"] == period]
        for kind in ("position", "approach", "outcome", "all"):
            cut = part if kind == "all" else part[part["kind"] == kind]
            rows.append(
                {
                    "period": period,
                    "kind": kind,
                    "requests": len(cut),
                    "equal": int(cut["equal"].sum()),
                    "max_abs_distance_diff_m": _max(cut["distance_diff"]),
                    "max_abs_probability_diff": _max(cut["probability_diff"]),
                }
            )
    return pd.DataFrame(rows)


def _max(values: pd.Series) -> float:
    values = values.dropna()
    return float(values.max()) if len(values) else math.nan


def posterior_difference(
    a: Learner, b: Learner, n_times: int = 25, n_distances: int = 51
) -> dict[str, float]:
    """The largest posterior differences of two learners on a grid over the whole domain.

    Both learners' :meth:`~engage.robot.learner.Learner.model_view` surrogates are evaluated
    (``predict_grid``) at ``n_times`` times x ``n_distances`` distances spanning the scenario's
    domain, for every position.

    Returns:
        ``{"mean": max |mean_a - mean_b|, "variance": max |var_a - var_b|, "points": P*T*G}``.
    """
    scenario = a.core.scenario
    times = np.linspace(*scenario.time_bounds_h, n_times)
    distances = np.linspace(*scenario.distance_bounds_m, n_distances)
    model_a = cast(LearningStrategy, a.model_view()).surrogate_  # learning strategies
    model_b = cast(LearningStrategy, b.model_view()).surrogate_
    mean = variance = 0.0
    points = 0
    for t in times:
        mean_a, var_a = model_a.predict_grid(np.array([t]), distances)
        mean_b, var_b = model_b.predict_grid(np.array([t]), distances)
        mean = max(mean, float(np.max(np.abs(np.asarray(mean_a) - np.asarray(mean_b)))))
        variance = max(variance, float(np.max(np.abs(np.asarray(var_a) - np.asarray(var_b)))))
        points += int(np.asarray(mean_a).size)
    return {"mean": mean, "variance": variance, "points": points}


def screenshot_operator_page(
    url: str,
    path: str | Path,
    width: int = 1280,
    height: int = 800,
    chromium: Path = CHROMIUM,
    timeout_s: float = 60.0,
) -> Path | None:
    """Open the operator page at ``url`` in headless Chromium, wait for its charts, save a PNG.

    Args:
        url: The server, e.g. ``http://127.0.0.1:8000`` (the page is at ``/``).
        path: Where the PNG goes (the whole page, ``width`` pixels wide).
        width: The browser window's width in pixels.
        height: Its height (the screenshot takes the whole page, however long).
        chromium: The browser (Debian's ``chromium`` package).
        timeout_s: How long to wait for the page and its charts.

    Returns:
        ``path``, or ``None`` (with a note printed) where Chromium or Playwright is missing.
    """
    if not Path(chromium).exists():
        print(f"no screenshot: {chromium} is missing (Debian's chromium package; make install)")
        return None
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("no screenshot: Playwright is not installed (pip install -e '.[dev]')")
        return None
    path = Path(path)
    # Playwright's sync API refuses to run in a thread with a running asyncio loop (a Jupyter
    # kernel's): it runs in a thread of its own.
    with ThreadPoolExecutor(max_workers=1) as pool:
        job = pool.submit(
            _screenshot, sync_playwright, url, path, width, height, chromium, timeout_s
        )
        job.result()
    return path


def _screenshot(
    sync_playwright: Callable[[], Any],
    url: str,
    path: Path,
    width: int,
    height: int,
    chromium: Path,
    timeout_s: float,
) -> None:
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=str(chromium),
            headless=True,
            args=["--no-sandbox", "--disable-background-networking"],
        )
        try:
            page = browser.new_page(viewport={"width": width, "height": height})
            page.goto(url.rstrip("/") + "/")
            timeout_ms = 1000 * timeout_s
            page.wait_for_selector("svg.surface-chart polyline.mean", timeout=timeout_ms)
            page.wait_for_selector("#policy-svg circle.policy-point", timeout=timeout_ms)
            page.wait_for_selector("#today tbody tr", timeout=timeout_ms)
            page.screenshot(path=str(path), full_page=True)
        finally:
            browser.close()
