"""engage serve: the HTTP service of a robot's learner (in process, and one real second server)."""

from __future__ import annotations

import socket

import pytest
from fastapi.testclient import TestClient
from robot_server import Server, folder_hashes, free_port

from engage.cli.main import main
from engage.robot import Learner
from engage.robot.events import EventLog
from engage.robot.service import create_app
from engage.system.errors import StateError

SEED = 6


@pytest.fixture()
def served(tmp_path):
    learner = Learner.create(tmp_path / "robot", "paper-mixed", seed=SEED)
    with TestClient(create_app(learner)) as http:  # one event loop for all requests
        yield learner, http
    learner.close()


def test_openapi_describes_every_endpoint_and_model(served):
    schema = served[1].get("/openapi.json").json()
    assert set(schema["paths"]) == {
        "/position",
        "/approach",
        "/outcome",
        "/abandon",
        "/status",
        "/healthz",
        "/surface",
        "/arrival",
        "/arrivals",
        "/close-day",
    }
    models = schema["components"]["schemas"]
    for kind, where in [
        ("Position", "position"),
        ("Approach", "approach"),
        ("Outcome", "outcome"),
        ("Abandon", "abandon"),
        ("Arrival", "arrival"),
        ("CloseDay", "close-day"),
    ]:
        path = schema["paths"][f"/{where}"]["post"]
        body = path["requestBody"]["content"]["application/json"]["schema"]["$ref"]
        assert body.endswith(f"/{kind}Request")
        answer = path["responses"]["200"]["content"]["application/json"]["schema"]["$ref"]
        assert answer.endswith(f"/{kind}Answer")
        assert path["responses"]["422"]["content"]["application/json"]["schema"]["$ref"].endswith(
            "/ErrorAnswer"
        )
        assert models[f"{kind}Request"]["additionalProperties"] is False
    assert {"decision_id", "position", "probability", "branch"} <= set(
        models["PositionAnswer"]["properties"]
    )
    assert {"decision_id", "position", "distance_m", "density", "branch"} <= set(
        models["ApproachAnswer"]["properties"]
    )
    # timed by at, or by day and time_h: neither form is required by the schema alone
    assert {"at", "day", "time_h"} <= set(models["PositionRequest"]["properties"])
    assert "ArrivalsAnswer" in models
    assert "request_id" in models["ApproachRequest"]["properties"]
    assert {"SurfaceAnswer", "StatusAnswer", "HealthAnswer"} <= set(models)


def test_answers_equal_a_learner_driven_directly(served, tmp_path):
    learner, http = served
    requests = [
        ("position", {"day": 1, "time_h": 9}),
        ("approach", {"day": 1, "time_h": 9.25}),
        ("outcome", {"decision_id": "app-000002", "success": True}),
        ("approach", {"day": 1, "time_h": 9.5, "position": 3, "request_id": "r-1"}),
        ("abandon", {"decision_id": "app-000004"}),
        ("position", {"day": 2, "time_h": 2.0, "request_id": "r-2"}),
        ("approach", {"day": 2, "time_h": 2.5}),
        ("outcome", {"decision_id": "app-000007", "success": False}),
        ("outcome", {"decision_id": "app-000007", "success": False}),
    ]
    with Learner.create(tmp_path / "direct", "paper-mixed", seed=SEED) as direct:
        for kind, body in requests:
            answer = http.post(f"/{kind}", json=body)
            assert answer.status_code == 200, answer.json()
            assert answer.json() == getattr(direct, kind)(**body), kind
        mine, theirs = http.get("/status").json(), direct.status()
    for key in ("folder", "state_id"):
        mine.pop(key), theirs.pop(key)
    assert mine == theirs and mine["trials"] == 2 and mine["abandoned"] == 1
    assert http.get("/healthz").json() == {"ok": True, "events": 8}
    assert learner.core.seq == 8


def test_a_repeated_request_id_returns_the_same_decision(served):
    learner, http = served
    body = {"day": 1, "time_h": 8.0, "request_id": "lost-answer"}
    first = http.post("/approach", json=body).json()
    events, files = learner.core.seq, folder_hashes(learner.folder)
    again = http.post("/approach", json=body).json()
    assert again == {**first, "repeat": True} and first["repeat"] is False
    assert learner.core.seq == events and folder_hashes(learner.folder) == files


def test_status_healthz_surface_and_page(served):
    learner, http = served
    http.post("/approach", json={"day": 1, "time_h": 8.0})
    assert http.get("/status").json()["pending"] == ["app-000001"]
    answer = http.get("/surface").json()
    assert set(answer) == {"status", "surface", "policy", "today"}
    assert answer["surface"]["time_h"] == 8.0
    assert [p["position"] for p in answer["surface"]["positions"]] == [1, 2, 3]
    assert answer["today"]["totals"]["pending"] == 1
    assert http.get("/surface", params={"time_h": 3}).json()["surface"]["time_h"] == 3.0
    page = http.get("/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert "default-src 'none'" in page.headers["content-security-policy"]
    assert "<h1>" in page.text and "http://" not in page.text.replace("http://www.w3.org", "")


# -- every bad request: its status, its message, and nothing changed -------------------------
BAD = [
    ("position", {"time_h": 9.0}, 422, "day", ["missing field 'day'", "required: day, time_h"]),
    ("position", {"day": 2, "time_h": "nine"}, 422, "time_h", ["time_h = 'nine'", "a number"]),
    ("position", {"day": "2", "time_h": 9.0}, 422, "day", ["day = '2'", "an integer >= 1"]),
    ("position", {"day": True, "time_h": 9.0}, 422, "day", ["day = True", "an integer"]),
    ("position", {"day": 2, "time_h": False}, 422, "time_h", ["time_h = False", "a number"]),
    ("position", {"day": 2.0, "time_h": 9.0}, 422, "day", ["day = 2.0", "an integer"]),
    (
        "position",
        {"day": 2, "time_h": 9.0, "speed": 3},
        422,
        "speed",
        ["unknown field 'speed' = 3", "valid: at, day, time_h, request_id"],
    ),
    ("position", b'{"day": 2, "time_h": ', 422, None, ["not valid JSON"]),
    ("position", b"[2, 9.0]", 422, None, ["must be a JSON object", "[2, 9.0]"]),
    ("position", b"", 422, None, ["no request body"]),
    (
        "position",
        {"day": 2, "time_h": 12.5},
        422,
        "time_h",
        ["time_h = 12.5", "outside the scenario's day [0, 12] h"],
    ),
    ("position", {"day": 2, "time_h": -1}, 422, "time_h", ["time_h = -1", "[0, 12]"]),
    ("approach", {"day": 1, "time_h": 9.0}, 422, "day", ["day = 1", "goes backwards", "day 2"]),
    ("approach", {"day": 0, "time_h": 9.0}, 422, "day", ["day = 0", "an integer >= 1"]),
    (
        "approach",
        {"day": 2, "time_h": 9.0, "position": 0},
        422,
        "position",
        ["position = 0", "an integer in 1..3", "numbered from 1"],
    ),
    (
        "approach",
        {"day": 2, "time_h": 9.0, "position": 4},
        422,
        "position",
        ["position = 4", "an integer in 1..3"],
    ),
    ("approach", {"day": 2, "time_h": 9.0, "position": "2"}, 422, "position", ["position = '2'"]),
    ("approach", {"day": 2, "time_h": 9.0, "request_id": ""}, 422, "request_id", ["non-empty"]),
    (
        "approach",
        {"day": 2, "time_h": 9.5, "request_id": "r-9"},
        409,
        "request_id",
        ["request_id = 'r-9'", "already used for a different request"],
    ),
    (
        "outcome",
        {"decision_id": "app-999999", "success": True},
        404,
        "decision_id",
        ["decision_id = 'app-999999'", "unknown", "app-000002 .. app-000007"],
    ),
    (
        "outcome",
        {"decision_id": "app-000002", "success": False},
        409,
        "decision_id",
        ["decision_id = 'app-000002'", "already answered (success = True)", "cannot change"],
    ),
    (
        "outcome",
        {"decision_id": "app-000004", "success": True},
        409,
        "decision_id",
        ["decision_id = 'app-000004'", "already answered (abandoned)"],
    ),
    ("outcome", {"decision_id": "app-000007", "success": 1}, 422, "success", ["success = 1"]),
    ("outcome", {"decision_id": "app-000007"}, 422, "success", ["missing field 'success'"]),
    ("outcome", {"decision_id": 6, "success": True}, 422, "decision_id", ["decision_id = 6"]),
    (
        "outcome",
        {"decision_id": "pos-000001", "success": True},
        422,
        "decision_id",
        ["decision_id = 'pos-000001'", "a position decision"],
    ),
    (
        "outcome",
        {"decision_id": "app-000099", "success": True},
        404,
        "decision_id",
        ["decision_id = 'app-000099'", "unknown (approaches are"],
    ),
    (
        "abandon",
        {"decision_id": "app-000002"},
        409,
        "decision_id",
        ["decision_id = 'app-000002'", "already has an outcome (success)"],
    ),
    ("abandon", {"decision_id": "app-7"}, 404, "decision_id", ["decision_id = 'app-7'"]),
]


@pytest.fixture()
def busy(served):
    """A learner with a success (app-2), an abandonment (app-4), a pending approach on day 2."""
    learner, http = served
    learner.position(day=1, time_h=9.0)
    learner.outcome(learner.approach(day=1, time_h=9.1)["decision_id"], True)
    learner.abandon(learner.approach(day=1, time_h=9.2)["decision_id"])
    learner.position(day=2, time_h=9.0)
    learner.approach(day=2, time_h=9.4, request_id="r-9")
    assert learner.core.seq == 7 and learner.core.pending() == ["app-000007"]
    return learner, http


@pytest.mark.parametrize(("kind", "body", "status", "field", "words"), BAD)
def test_a_bad_request_is_refused_and_changes_nothing(busy, kind, body, status, field, words):
    learner, http = busy
    files, events = folder_hashes(learner.folder), learner.core.seq
    if isinstance(body, bytes):
        answer = http.post(f"/{kind}", content=body, headers={"content-type": "application/json"})
    else:
        answer = http.post(f"/{kind}", json=body)
    assert answer.status_code == status
    error = answer.json()
    assert set(error) == {"error", "field"} and error["field"] == field
    for word in words:
        assert word in error["error"]
    if field is not None:
        assert error["error"].count("\n") == 0 and field in error["error"]
    assert learner.core.seq == events and folder_hashes(learner.folder) == files


def test_bad_views_and_paths(busy):
    learner, http = busy
    files = folder_hashes(learner.folder)
    answer = http.get("/surface", params={"time_h": "noon"})
    assert answer.status_code == 422
    assert answer.json() == {
        "error": "time_h = 'noon': must be a number of hours in [0, 12]",
        "field": "time_h",
    }
    answer = http.get("/surface", params={"time_h": 13})
    assert answer.status_code == 422 and "outside the scenario's day" in answer.json()["error"]
    answer = http.get("/nowhere")
    assert answer.status_code == 404 and "GET /nowhere" in answer.json()["error"]
    answer = http.get("/position")
    assert answer.status_code == 405 and "POST /position" in answer.json()["error"]
    assert folder_hashes(learner.folder) == files


def test_an_event_log_that_cannot_be_written_is_a_503(busy, monkeypatch):
    learner, http = busy

    def full_disk(self, event):
        raise StateError(f"{self.path}: cannot append an event (No space left on device)")

    monkeypatch.setattr(EventLog, "append", full_disk)
    files, events = folder_hashes(learner.folder), learner.core.seq
    answer = http.post("/outcome", json={"decision_id": "app-000007", "success": True})
    assert answer.status_code == 503
    assert answer.json()["field"] is None and "No space left" in answer.json()["error"]
    assert learner.core.seq == events and folder_hashes(learner.folder) == files
    assert learner.core.pending() == ["app-000007"]  # not applied: the learner was restored
    monkeypatch.undo()
    answer = http.post("/outcome", json={"decision_id": "app-000007", "success": True})
    assert answer.status_code == 200 and answer.json()["learned"] is True


def test_a_second_server_on_the_same_folder_is_refused(tmp_path, capsys):
    folder = tmp_path / "robot"
    with Learner.create(folder, "paper-mixed", seed=SEED) as robot:
        robot.approach(day=1, time_h=9.0)
    first = Server(folder, free_port(), tmp_path / "first.log")  # engage serve, a process
    try:
        assert first.wait_healthy() == {"ok": True, "events": 1}
        files = folder_hashes(folder)
        # the second: `engage serve` in this process (the CLI's code path, without paying for a
        # second interpreter's imports), refused by the first process's lock
        assert main(["serve", str(folder), "--port", str(free_port())]) == 2
        out, err = capsys.readouterr()
        lines = err.strip().splitlines()
        assert out == "" and len(lines) == 1 and lines[0].startswith("engage: error: ")
        assert str(folder) in lines[0] and "in use by another process" in lines[0]
        assert f"engage serve on 127.0.0.1:{first.port}" in lines[0]  # names the holder
        assert folder_hashes(folder) == files
        assert first.wait_healthy()["events"] == 1  # the first one still serves
    finally:
        status = first.stop()
    assert status == 0, first.stderr()
    assert "stopped (SIGTERM)" in first.stderr() and "Traceback" not in first.stderr()


def test_a_busy_port_is_a_one_line_error(tmp_path, capsys):
    folder = tmp_path / "robot"
    Learner.create(folder, "random").close()
    files = folder_hashes(folder)
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        assert main(["serve", str(folder), "--port", str(port)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("engage: error: --host 127.0.0.1 --port") and "\n" not in err
    assert "cannot listen there" in err and folder_hashes(folder) == files


def test_a_bug_is_a_json_500(tmp_path, monkeypatch):
    with Learner.create(tmp_path / "robot", "random") as learner:
        monkeypatch.setattr(learner, "status", lambda: 1 / 0)
        with TestClient(create_app(learner), raise_server_exceptions=False) as http:
            answer = http.get("/status")
    assert answer.status_code == 500
    assert answer.json() == {
        "error": "internal error: ZeroDivisionError: division by zero",
        "field": None,
    }


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--port", "70000"], "argument --port: '70000': must be a port number in 0..65535"),
        (["--port", "http"], "argument --port: 'http' is not an integer"),
        ([], "no such folder"),
    ],
)
def test_serve_refuses_bad_arguments_in_one_line(tmp_path, capsys, argv, words):
    assert main(["serve", str(tmp_path / "nowhere"), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("engage: error: ") and err.count("\n") == 1 and words in err
    assert not (tmp_path / "nowhere").exists()
