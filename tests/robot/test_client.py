"""RobotClient against a real `engage serve`: errors, and a server killed and restarted mid-run."""

from __future__ import annotations

import threading
import time

import pandas as pd
import pytest
from robot_server import Server, folder_hashes, free_port

from engage.errors import RequestError
from engage.robot import Learner
from engage.robot.client import RobotClient, ServiceUnavailableError
from engage.robot.people import SimulatedPeople
from engage.robot.verify import verify
from engage.scenario_file import load_scenario

SEED = 11
LABEL = "paper-mixed"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    root = tmp_path_factory.mktemp("client")
    Learner.create(root / "robot", LABEL, seed=SEED).close()
    served = Server(root / "robot", free_port(), root / "server.log")
    served.wait_healthy()
    yield served
    served.stop()


def test_errors_are_raised_with_the_servers_message(server):
    files = folder_hashes(server.folder)
    with RobotClient(server.url) as robot:
        cases = [
            (lambda: robot.position(1, 99.0), 422, "time_h", "time_h = 99.0: outside"),
            (lambda: robot.position(1, "nine"), 422, "time_h", "time_h = 'nine': must be a"),
            (lambda: robot.approach(1, 9.0, position=7), 422, "position", "position = 7"),
            (lambda: robot.outcome("app-999999", True), 404, "decision_id", "'app-999999'"),
            (lambda: robot.abandon("app-1"), 404, "decision_id", "decision_id = 'app-1'"),
        ]
        for call, status, field, words in cases:
            with pytest.raises(RequestError) as err:
                call()
            assert (err.value.status, err.value.field) == (status, field)
            assert words in str(err.value)
        assert robot.healthz() == {"ok": True, "events": 0}
        assert robot.status()["events"] == 0
    assert folder_hashes(server.folder) == files


def test_no_server_is_an_error_after_the_retry_period():
    url = f"http://127.0.0.1:{free_port()}"
    started = time.monotonic()
    with RobotClient(url, retry_for_s=0.6) as robot, pytest.raises(ServiceUnavailableError) as err:
        robot.status()
    assert 0.5 < time.monotonic() - started < 5
    assert f"GET {url}/status" in str(err.value) and "is `engage serve` running?" in str(err.value)


def test_a_killed_and_restarted_server_loses_nothing(server, tmp_path):
    """kill -9 the server mid-run, start it again: the client retries, the run is the same."""
    world = load_scenario("paper")
    answers = {"n": 0, "positions": set()}
    restarted: list[Server] = []

    def kill_and_restart() -> None:
        server.kill()  # SIGKILL, while the client keeps sending requests
        restarted.append(Server(server.folder, server.port, tmp_path / "restarted.log"))

    def on_answer(kind, answer):
        answers["n"] += 1
        answers["positions"].add(answer.get("position"))
        if answers["n"] == 60:  # a view mid-run: it must not change what snapshots store
            assert robot.surface()["status"]["events"] > 0
        if answers["n"] == 150:
            threading.Timer(0.01, kill_and_restart).start()

    with RobotClient(server.url, retry_for_s=180) as robot:
        SimulatedPeople(world, seed=SEED).run(robot, range(1, 3), on_answer=on_answer)
        status = robot.status()
        surface = robot.surface(time_h=6.0)
    again = restarted[0]
    assert again.stop() == 0, again.stderr()
    assert 0 < status["recovery"]["events"] < status["events"]  # killed mid-run, recovered
    assert answers["positions"] - {None} == {1, 2, 3}  # positions numbered from 1
    assert surface["surface"]["time_h"] == 6.0 and surface["today"]["day"] == 2

    with Learner.create(tmp_path / "direct", LABEL, seed=SEED) as direct:
        SimulatedPeople(world, seed=SEED).run(direct, range(1, 3))
        expected = direct.trial_log()
    served = Learner.open(server.folder, read_only=True)
    pd.testing.assert_frame_equal(served.trial_log(), expected)
    assert served.status()["trials"] == status["trials"] == len(expected) > 100
    report = verify(server.folder)
    assert report["events"] == served.core.seq
