"""RobotClient against a real `engage serve`: its errors (SIGKILL: test_kill_and_resume.py)."""

from __future__ import annotations

import time

import pytest
from robot_server import Server, folder_hashes, free_port

from engage.robot import Learner
from engage.robot.client import RobotClient, ServiceUnavailableError
from engage.system.errors import RequestError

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
