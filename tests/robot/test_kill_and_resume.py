"""SIGKILL the robot's server at 20 random moments over 3 days: nothing is lost or decided twice.

The people of 3 simulated days are played through :class:`RobotClient` against ``engage serve``
(the real HTTP service, in its own process). At 20 requests drawn at random, a timer kills the
server with SIGKILL a random 0-4 ms after the request is sent -- before, during or after its fsync,
mid-snapshot, between requests -- and starts a new one, which recovers from the newest snapshot
and the event log while the client retries (with the same ``request_id``). Afterwards the
folder's trial log, posterior and next decisions equal those of an uninterrupted run, although
the operator page's data (``/surface``) was read every 97 requests along the way.

Server processes come from a ``forkserver`` that has imported engage once, so a restart takes a
fraction of a second instead of an interpreter start.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import socket
import threading
import time

import numpy as np
import pytest

from engage.robot import Learner
from engage.robot.client import RobotClient
from engage.robot.people import SimulatedPeople
from engage.robot.verify import verify
from engage.world.scenario_file import load_scenario

LABEL, SEED, DAYS, KILLS = "paper-mixed", 7, 3, 20


def _serve(folder, port):
    from engage.robot.service import serve

    serve(folder, "127.0.0.1", port)


class _Server:
    def __init__(self, folder, port):
        self.context = multiprocessing.get_context("forkserver")
        self.context.set_forkserver_preload(["engage.robot.service"])
        self.folder, self.port = folder, port
        self.kills = 0
        self.process = self._start()

    def _start(self):
        process = self.context.Process(target=_serve, args=(self.folder, self.port), daemon=True)
        process.start()
        return process

    def kill_and_restart(self):
        os.kill(self.process.pid, signal.SIGKILL)
        self.process.join()
        self.kills += 1
        self.process = self._start()

    def stop(self):
        self.process.terminate()
        self.process.join(10)


class _KillingRobot:
    """Forwards to the client; at chosen requests, schedules a SIGKILL and a restart."""

    def __init__(self, client, server, at, rng):
        self.client, self.server, self.at, self.rng = client, server, set(at), rng
        self.count = 0
        self.timers: list[threading.Timer] = []

    def _call(self, kind, *args, **kwargs):
        self.count += 1
        if self.count % 97 == 0:  # the operator page looks meanwhile: it must change nothing
            assert self.client.surface()["status"]["events"] > 0
        if self.count in self.at:
            timer = threading.Timer(self.rng.uniform(0.0, 0.004), self.server.kill_and_restart)
            timer.start()
            self.timers.append(timer)
        return getattr(self.client, kind)(*args, **kwargs)

    def position(self, *args, **kwargs):
        return self._call("position", *args, **kwargs)

    def approach(self, *args, **kwargs):
        return self._call("approach", *args, **kwargs)

    def outcome(self, *args, **kwargs):
        return self._call("outcome", *args, **kwargs)


def _posterior(robot):
    view = robot.model_view()
    return view.surrogate_.predict_grid(np.array([10.0]), np.linspace(0.0, 5.0, 21))


@pytest.mark.slow
def test_sigkill_at_random_moments_changes_nothing(tmp_path):
    scenario = load_scenario("paper")
    reference = tmp_path / "uninterrupted"
    with Learner.create(reference, LABEL, seed=SEED) as robot:
        SimulatedPeople(scenario, seed=SEED).run(robot, range(1, DAYS + 1))
        n_requests = robot.core.seq

    folder = tmp_path / "killed"
    Learner.create(folder, LABEL, seed=SEED, snapshot_every=25).close()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    rng = np.random.default_rng(2026)
    at = rng.choice(np.arange(2, n_requests), size=KILLS, replace=False)
    server = _Server(folder, port)
    try:
        with RobotClient(
            f"http://127.0.0.1:{port}", retry_for_s=120, longest_pause_s=0.02
        ) as client:
            killing = _KillingRobot(client, server, at, rng)
            SimulatedPeople(scenario, seed=SEED).run(killing, range(1, DAYS + 1))
            for timer in killing.timers:
                timer.join()
            assert server.kills == KILLS
            client.healthz()
    finally:
        server.stop()

    with Learner.open(reference) as a, Learner.open(folder) as b:
        assert a.trial_log().equals(b.trial_log())
        for x, y in zip(_posterior(a), _posterior(b), strict=True):
            np.testing.assert_allclose(y, x, rtol=0, atol=1e-12)
        for k in range(20):  # and the same decisions afterwards
            t = 1.0 + 0.5 * k
            assert a.position(day=DAYS + 1, time_h=t) == b.position(day=DAYS + 1, time_h=t)
            assert a.approach(day=DAYS + 1, time_h=t) == b.approach(day=DAYS + 1, time_h=t)
    report = verify(folder)
    assert report["events"] == n_requests + 40 and report["snapshots_checked"] >= 1
    torn = list(folder.glob("events.torn-*.jsonl"))
    print(f"{KILLS} kills, {len(torn)} torn records set aside, {time.process_time():.1f} s CPU")
