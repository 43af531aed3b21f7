"""Faults of the robot's service, met through its commands: signals, retries, full disks, load.

Each test drives ``engage serve``, :class:`~engage.robot.client.RobotClient` or ``engage robot``
the way an operator or a robot would, makes one thing go wrong, and checks both what is said
(the exit status, the one-line message, the exception and its text) and what is kept: every
answer a client received is in the event log, no decision is made twice, the folder verifies
(:func:`~engage.robot.verify.verify` replays everything), and where nothing may change, the
SHA-256 of every file of the state folder is what it was before.

The faults:

* SIGINT while requests are in flight, and a second SIGINT while one request waits for its body;
* answers 502, 503 and 504 (an ``httpx.MockTransport``), 401 and 422 (never retried), and a real
  server SIGKILLed and restarted under a client that keeps sending;
* ``engage robot export --out`` into a read-only folder and onto a full disk;
* a full disk while a snapshot is written, and while an event is appended;
* eight clients sending 10,000 requests (marked ``slow``) or 800 to one server.

Servers run in their own processes (``tests/robot/robot_server.py`` starts ``python -m
engage.cli.main serve``; :class:`~engage.robot.demo.RobotServer` forks them from a warm
forkserver) and are stopped in ``finally`` blocks.
"""

from __future__ import annotations

import errno
import json
import os
import random
import signal
import socket
import threading
import time
import warnings
from collections import Counter
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from robot_server import Server, folder_hashes, free_port

import engage.robot.state as state_module
import engage.system.files as files_module
from engage.cli.main import main
from engage.robot import Learner
from engage.robot.client import RobotClient, ServiceError, ServiceUnavailableError
from engage.robot.demo import RobotServer
from engage.robot.events import EventLog
from engage.robot.service import create_app
from engage.robot.verify import verify
from engage.system.errors import RequestError, StateError

SEED = 5
NO_SPACE = "No space left on device"


# -- helpers ------------------------------------------------------------------------------------
def _events(folder: Path) -> list[dict[str, Any]]:
    """The verified events of ``folder``'s log."""
    return EventLog(folder / "events.jsonl").read().events


def _poll(condition, timeout_s: float = 30.0, what: str = "the condition") -> None:
    """Wait (polling every 10 ms) until ``condition()`` is true."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.01)


def _key(kind: str, request: dict[str, Any]) -> tuple[str, str]:
    """What identifies a request in the log: its request_id, or an outcome's decision id."""
    return (kind, request["decision_id"] if kind == "outcome" else request["request_id"])


def _check_answers_are_logged(folder: Path, answered: list[tuple[str, dict, dict]]) -> None:
    """Each answered request is in the log once, with the answer the client got.

    A repeat (an answer lost to a killed server, asked for again) is the logged answer with
    ``"repeat": true``; a repeated outcome says ``"learned": false`` (it was learned before).
    """
    logged: dict[tuple[str, str], dict[str, Any]] = {}
    for event in _events(folder):
        key = _key(event["kind"], event["request"])
        assert key not in logged, f"{key} is in the event log twice"
        logged[key] = event["answer"]
    for kind, request, answer in answered:
        key = _key(kind, request)
        assert key in logged, f"{key} was answered but is not in the event log"
        if answer["repeat"] and kind == "outcome":
            assert answer == {**logged[key], "learned": False, "repeat": True}, key
        else:
            assert {**answer, "repeat": False} == logged[key], key


def _cycle(prefix: str, i: int, rng: random.Random, last: str | None) -> tuple[str, dict]:
    """The ``i``-th request of a robot playing position, approach, outcome over and over."""
    step = i % 3
    if step == 0:
        return "position", {"day": 1, "time_h": rng.uniform(0, 12), "request_id": f"{prefix}{i}"}
    if step == 1:
        return "approach", {"day": 1, "time_h": rng.uniform(0, 12), "request_id": f"{prefix}{i}"}
    assert last is not None
    return "outcome", {"decision_id": last, "success": rng.random() < 0.5}


def _sender(url: str, prefix: str, answered: list, errors: list, stop: threading.Event) -> None:
    """Send requests on one kept-alive connection until the server goes away (no retries).

    Appends ``(kind, body, answer, when)`` to ``answered`` for each answer.
    """
    rng, last, i = random.Random(prefix), None, 0
    with httpx.Client(base_url=url, timeout=10.0) as http:
        while not stop.is_set():
            kind, body = _cycle(prefix, i, rng, last)
            try:
                response = http.post(f"/{kind}", json=body)
            except httpx.TransportError:
                return  # the server stopped listening or closed the connection
            if response.status_code != 200:
                errors.append((kind, body, response.status_code, response.text))
                return
            answer = response.json()
            answered.append((kind, body, answer, time.monotonic()))
            if kind == "approach":
                last = answer["decision_id"]
            i += 1


# -- 1. SIGINT ----------------------------------------------------------------------------------
def test_sigint_during_requests_answers_them_logs_them_and_exits_0(tmp_path):
    """SIGINT mid-request: exit 0 in seconds, "stopped (SIGINT)", every answer logged."""
    folder = tmp_path / "robot"
    Learner.create(folder, "random", seed=SEED).close()
    server = Server(folder, free_port(), tmp_path / "server.log")
    answered: list[tuple[str, dict, dict, float]] = []
    errors: list[tuple] = []
    stop = threading.Event()
    senders = [
        threading.Thread(target=_sender, args=(server.url, f"t{k}-", answered, errors, stop))
        for k in range(2)
    ]
    try:
        server.wait_healthy()
        for sender in senders:
            sender.start()
        _poll(lambda: len(answered) >= 40 or errors, what="40 answers")
        server.proc.send_signal(signal.SIGINT)  # two senders: a request is always in flight
        signalled = time.monotonic()
        code = server.proc.wait(10)
        took = time.monotonic() - signalled
        for sender in senders:
            sender.join(10)
            assert not sender.is_alive()
    finally:
        stop.set()
        server.stop()
    assert errors == []
    assert code == 0, server.stderr()
    assert took < 5.0, took
    events = _events(folder)
    lines = server.stderr().strip().splitlines()
    assert "Traceback" not in server.stderr()
    assert lines[-1] == f"engage serve: stopped (SIGINT); {len(events)} events in {folder}"
    _check_answers_are_logged(folder, [(k, b, a) for k, b, a, _ in answered])
    # and nothing beyond them: a request the server had read was answered before it exited
    assert len(events) == len(answered) >= 40
    # requests were in flight at the signal: answered (and logged) after it, before the exit
    assert sum(when > signalled for *_, when in answered) >= 1
    report = verify(folder)
    assert report["events"] == len(events) and report["torn_bytes"] == 0
    with Learner.open(folder) as again:  # the lock was released: a writer may open it
        assert again.status()["events"] == len(events)
        assert again.recovery["replayed"] == len(events) and "torn_bytes" not in again.recovery


def _forced_stop(tmp_path: Path) -> str:
    """SIGINT twice a server waiting for a request's body; checks the stop, returns its log."""
    folder = tmp_path / "robot"
    Learner.create(folder, "random", seed=SEED).close()
    files = folder_hashes(folder)
    server = RobotServer(folder, log=tmp_path / "server.log").start()
    try:
        server.wait_healthy()
        with socket.create_connection(("127.0.0.1", server.port), timeout=10) as slow:
            slow.sendall(
                b"POST /position HTTP/1.1\r\nHost: robot\r\nContent-Type: application/json\r\n"
                b"Content-Length: 40\r\nExpect: 100-continue\r\n\r\n"
            )
            # "100 Continue" comes when the app asks for the body: the request is in flight
            assert slow.recv(100).startswith(b"HTTP/1.1 100 Continue")
            slow.sendall(b'{"day": 1, ')  # ... and the rest never comes
            process = server.process
            assert process is not None
            os.kill(process.pid, signal.SIGINT)
            process.join(1.0)
            assert process.is_alive()  # the first SIGINT waits for the request in flight
            os.kill(process.pid, signal.SIGINT)
            signalled = time.monotonic()
            process.join(5.0)
            took = time.monotonic() - signalled
            assert not process.is_alive() and process.exitcode == 0, server.log_tail()
    finally:
        server.stop()
    assert took < 3.0, took
    log = server.log_tail()
    assert log.strip().splitlines()[-1] == f"engage serve: stopped (SIGINT); 0 events in {folder}"
    assert folder_hashes(folder) == files
    return log


def test_a_second_sigint_stops_a_server_waiting_for_a_slow_request(tmp_path):
    """A second SIGINT: no wait for a request whose body never comes; exit 0, nothing changed."""
    _forced_stop(tmp_path)


def test_a_second_sigint_prints_no_traceback(tmp_path):
    """A forced stop says what it did, in one line, without a traceback."""
    log = _forced_stop(tmp_path)
    assert "Traceback" not in log and "ERROR" not in log, log
    assert "a second SIGINT: stopping without waiting for open requests" in log


# -- 2. the client's retries --------------------------------------------------------------------
class _Answers:
    """An ``httpx.MockTransport`` handler answering from a script, recording every request."""

    def __init__(self, *script: tuple[int, Any]) -> None:
        self.script = list(script)
        self.requests: list[dict[str, Any]] = []

    def __call__(self, request: httpx.Request) -> httpx.Response:
        body = json.loads(request.content) if request.content else None
        self.requests.append({"method": request.method, "path": request.url.path, "body": body})
        status, content = self.script.pop(0) if len(self.script) > 1 else self.script[0]
        if isinstance(content, BaseException):
            raise content
        if content is None:
            return httpx.Response(status)
        return httpx.Response(status, json=content)


def _mocked(handler: _Answers, retry_for_s: float) -> RobotClient:
    client = RobotClient("http://robot.test", retry_for_s=retry_for_s, longest_pause_s=0.01)
    client._http.close()
    client._http = httpx.Client(base_url=client.base_url, transport=httpx.MockTransport(handler))
    return client


APPROACH = {"decision_id": "app-000001", "day": 1, "time_h": 9.0, "position": 2}


@pytest.mark.parametrize(
    "failures",
    [
        [(502, None), (503, None), (504, None)],
        [(503, {"error": "robot: the disk is full", "field": None})] * 2,
        [(504, {"error": "gateway timeout"}), (0, httpx.ConnectError("refused"))],
    ],
    ids=["502-503-504", "503-with-error", "504-then-refused"],
)
def test_the_client_retries_502_503_504_with_the_same_request_id(failures):
    """502/503/504 and transport errors are retried; the answer returns, one request_id."""
    handler = _Answers(*failures, (200, APPROACH))
    with _mocked(handler, retry_for_s=10) as client:
        assert client.approach(1, 9.0) == APPROACH
    assert len(handler.requests) == len(failures) + 1
    ids = {r["body"]["request_id"] for r in handler.requests}
    assert len(ids) == 1 and ids.pop().startswith("client-")
    assert {(r["method"], r["path"]) for r in handler.requests} == {("POST", "/approach")}


def test_a_503_with_an_error_is_a_state_error_after_the_retry_period():
    """Always 503 with an error body: StateError with the server's message, after retrying."""
    error = "robot/events.jsonl: could not append event 4: No space left on device"
    handler = _Answers((503, {"error": error, "field": None}))
    started = time.monotonic()
    with _mocked(handler, retry_for_s=0.3) as client, pytest.raises(StateError) as err:
        client.outcome("app-000002", True)
    assert 0.3 <= time.monotonic() - started < 3.0
    assert not isinstance(err.value, ServiceError)
    assert str(err.value) == f"POST http://robot.test/outcome: {error} (retried for 0.3 s)"
    assert len(handler.requests) > 3  # tried again and again (pauses of at most 10 ms)


@pytest.mark.parametrize(
    ("status", "content", "problem"),
    [
        (502, None, "HTTP 502: "),
        (504, None, "HTTP 504: "),
        (503, None, "HTTP 503: "),  # a 503 without an error body: a proxy, not engage
        (0, httpx.ReadTimeout("timed out"), "ReadTimeout: timed out"),
    ],
    ids=["502", "504", "503-no-body", "timeout"],
)
def test_an_unavailable_server_is_named_after_the_retry_period(status, content, problem):
    """Always 502/504 (or a bare 503, a timeout): ServiceUnavailableError naming the URL."""
    handler = _Answers((status, content))
    with _mocked(handler, retry_for_s=0.2) as client:
        with pytest.raises(ServiceUnavailableError) as err:
            client.position(1, 9.0, request_id="r-1")
    message = str(err.value)
    assert message.startswith("POST http://robot.test/position: no answer after retrying for 0.2 s")
    assert problem in message and message.endswith("is `engage serve` running?")
    assert len(handler.requests) > 2
    assert {r["body"]["request_id"] for r in handler.requests} == {"r-1"}


@pytest.mark.parametrize(
    ("status", "body", "field", "kind"),
    [
        (422, {"error": "time_h = 99.0: outside the scenario's day [0, 12] h", "field": "time_h"},
         "time_h", RequestError),
        (401, {"error": "POST /position: a writing request needs a token: send "
               "Authorization: Bearer <token>", "field": None}, None, RequestError),
        (409, {"error": "request_id = 'r-1': already used for a different request",
               "field": "request_id"}, "request_id", RequestError),
        (500, {"error": "internal error: ZeroDivisionError: division by zero", "field": None},
         None, ServiceError),
    ],
    ids=["422", "401", "409", "500"],
)  # fmt: skip
def test_refusals_and_bugs_are_never_retried(status, body, field, kind):
    """A 4xx is a RequestError with its status and field, a 500 a ServiceError: one try."""
    handler = _Answers((status, body), (200, APPROACH))  # a retry would succeed: none is made
    with _mocked(handler, retry_for_s=10) as client, pytest.raises(kind) as err:
        client.position(1, 99.0, request_id="r-1")
    assert len(handler.requests) == 1
    assert body["error"] in str(err.value)
    if kind is RequestError:
        assert (err.value.status, err.value.field) == (status, field)
        assert str(err.value) == body["error"]
    else:
        assert not isinstance(err.value, ServiceUnavailableError)
        assert str(err.value) == f"POST /position: HTTP 500: {body['error']}"


def test_a_client_carries_on_across_killed_and_restarted_servers(tmp_path):
    """SIGKILL and restart under a sending client: each request answered once, logged once."""
    folder = tmp_path / "robot"
    Learner.create(folder, "random", seed=SEED, snapshot_every=20).close()
    server = RobotServer(folder, log=tmp_path / "server.log").start()
    n_requests, kills_at = 240, (40, 100, 170)
    answered: list[tuple[str, dict, dict]] = []
    failures: list[str] = []
    crashed: list[BaseException] = []

    def play(client: RobotClient) -> None:
        rng, last = random.Random(1), None
        try:
            for i in range(n_requests):
                kind, body = _cycle("r-", i, rng, last)
                answer = getattr(client, kind)(**body)
                answered.append((kind, body, answer))
                last = answer["decision_id"] if kind == "approach" else last
        except BaseException as err:  # noqa: BLE001 - re-raised by the test below
            crashed.append(err)

    try:
        server.wait_healthy()
        with RobotClient(server.url, retry_for_s=60, longest_pause_s=0.05) as client:
            real = client._http.request

            def counting(*args, **kwargs):
                try:
                    return real(*args, **kwargs)
                except httpx.TransportError as err:
                    failures.append(type(err).__name__)
                    raise

            client._http.request = counting  # type: ignore[method-assign]
            robot = threading.Thread(target=play, args=(client,))
            robot.start()
            for at in kills_at:
                _poll(lambda at=at: len(answered) >= at or crashed, what=f"{at} answers")
                seen = len(failures)
                server.kill()
                _poll(lambda seen=seen: len(failures) > seen or crashed, what="a failed try")
                server.restart()
            robot.join(120)
            assert not robot.is_alive()
        status = server.stop()
    finally:
        server.stop()
    assert crashed == [] and status == 0 and server.kills == len(kills_at)
    assert len(failures) >= len(kills_at)
    assert len(answered) == n_requests  # each request got its one answer
    decisions = [a["decision_id"] for kind, _, a in answered if kind != "outcome"]
    assert len(set(decisions)) == len(decisions)
    events = _events(folder)
    ids = Counter(e["request"].get("request_id") for e in events if e["kind"] != "outcome")
    assert set(ids.values()) == {1} and len(ids) == len(decisions)
    assert len(events) == n_requests  # no decision made twice, none lost
    _check_answers_are_logged(folder, answered)  # an answer lost to a kill: a repeat
    report = verify(folder)
    assert report["events"] == n_requests and report["trials"] == n_requests // 3


# -- 3. engage robot export onto a read-only folder and a full disk -----------------------------
@pytest.fixture()
def trials(tmp_path):
    """A random robot's folder: 3 trials and a pending approach."""
    folder = tmp_path / "robot"
    with Learner.create(folder, "random", seed=SEED) as robot:
        for k in range(3):
            robot.outcome(robot.approach(day=1, time_h=8.0 + k)["decision_id"], k != 1)
        robot.approach(day=1, time_h=11.0)
    return folder


def _export(capsys, folder: Path, out: Path) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main(["robot", "export", str(folder), "--out", str(out)])
    out_text, err = capsys.readouterr()
    return code, out_text, err


def _one_error_line(code: int, out: str, err: str) -> str:
    assert code == 2, (out, err)
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("engage: error: "), err
    return lines[0]


def test_export_into_a_read_only_folder_is_one_line_and_writes_nothing(
    trials, tmp_path, capsys, monkeypatch
):
    """export --out into a 0555 folder: exit 2, one line naming the folder, nothing written.

    The folder's mode is checked before the log is read (as for studies), so root is refused
    too; a refusal by the kernel at the write itself is the next test's path (ENOSPC).
    """
    destination = tmp_path / "exports"
    destination.mkdir()
    out = destination / "log.parquet"
    files = folder_hashes(trials)
    destination.chmod(0o555)
    try:
        line = _one_error_line(*_export(capsys, trials, out))
        assert line == (
            f"engage: error: {destination}: the folder is read-only (mode 0555); make it "
            "writable (chmod u+w) to write to it, or choose another"
        )
        assert list(destination.iterdir()) == []
    finally:
        destination.chmod(0o755)
    assert folder_hashes(trials) == files


def test_export_onto_a_read_only_log_is_refused_and_keeps_it(trials, tmp_path, capsys):
    """export --out onto a 0444 file: exit 2, one line naming the file, the file unchanged."""
    out = tmp_path / "log.csv"
    out.write_text("keep\n")
    out.chmod(0o444)
    files = folder_hashes(trials)
    try:
        line = _one_error_line(*_export(capsys, trials, out))
        assert line.startswith(f"engage: error: {out}: the file is read-only (mode 0444)")
        assert out.read_text() == "keep\n"
    finally:
        out.chmod(0o644)
    assert folder_hashes(trials) == files


class _FullDiskOS:
    """``os`` as :mod:`engage.system.files` sees it on a full disk (the real ``os`` elsewhere).

    Each write -- ``os.write``, or a write to a file opened by ``os.fdopen`` -- puts half of its
    bytes down and then fails with ENOSPC, ``failures`` times; then the disk has room again.
    ``written`` lists the file and size of each failed write.
    """

    def __init__(self, failures: int = 1_000_000) -> None:
        self.failures = failures
        self.written: list[tuple[str, int]] = []

    def full(self, fd: int, data: bytes) -> bool:
        """Whether this write fails (having written half of ``data``)."""
        if len(self.written) >= self.failures:
            return False
        os.write(fd, data[: len(data) // 2])
        self.written.append((os.readlink(f"/proc/self/fd/{fd}"), len(data)))
        return True

    def write(self, fd: int, data: bytes) -> int:
        if self.full(fd, data):
            raise OSError(errno.ENOSPC, NO_SPACE)
        return os.write(fd, data)

    def fdopen(self, fd: int, *args: Any, **kwargs: Any) -> _FullDiskFile:
        return _FullDiskFile(os.fdopen(fd, *args, **kwargs), self)

    def __getattr__(self, name: str) -> Any:
        return getattr(os, name)


class _FullDiskFile:
    """A file opened by :meth:`_FullDiskOS.fdopen`: its writes go through the full disk."""

    def __init__(self, handle: Any, disk: _FullDiskOS) -> None:
        self.handle, self.disk = handle, disk

    def write(self, data: bytes) -> int:
        self.handle.flush()
        if self.disk.full(self.handle.fileno(), bytes(data)):
            raise OSError(errno.ENOSPC, NO_SPACE)
        return self.handle.write(data)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.handle, name)

    def __enter__(self) -> _FullDiskFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.handle.close()


@pytest.mark.parametrize("name", ["log.parquet", "log.csv.gz"])
def test_export_onto_a_full_disk_is_one_line_and_keeps_the_old_log(
    trials, tmp_path, capsys, monkeypatch, name
):
    """export --out onto a full disk: exit 2, one line, the old log kept, no partial file."""
    destination = tmp_path / "exports"
    destination.mkdir()
    out = destination / name
    assert _export(capsys, trials, out)[0] == 0  # an earlier export, to be replaced
    old = out.read_bytes()
    with Learner.open(trials) as robot:  # a new trial: the new export would differ
        robot.outcome(robot.core.pending()[0], True)
    files = folder_hashes(trials)
    full = _FullDiskOS()
    monkeypatch.setattr(files_module, "os", full)
    line = _one_error_line(*_export(capsys, trials, out))
    monkeypatch.undo()
    assert line == f"engage: error: {out}: cannot write: {NO_SPACE} (ENOSPC)"
    assert len(full.written) == 1  # the temporary file got half of the log, then was removed
    partial, _ = full.written[0]
    assert Path(partial).parent == destination and not Path(partial).exists()
    assert [p.name for p in destination.iterdir()] == [name] and out.read_bytes() == old
    assert folder_hashes(trials) == files
    assert _export(capsys, trials, out)[0] == 0  # room again: the export now succeeds
    assert out.read_bytes() != old


# -- 4. a full disk under the learner -----------------------------------------------------------
REQUESTS = [
    ("position", {"day": 1, "time_h": 9.0, "request_id": "r-1"}),
    ("approach", {"day": 1, "time_h": 9.2, "request_id": "r-2"}),
    ("outcome", {"decision_id": "app-000002", "success": True}),  # event 3: a snapshot is due
    ("approach", {"day": 1, "time_h": 9.5, "request_id": "r-4"}),
    ("outcome", {"decision_id": "app-000004", "success": False}),
    ("position", {"day": 2, "time_h": 8.0, "request_id": "r-6"}),  # a new day: refits
    ("approach", {"day": 2, "time_h": 8.5, "request_id": "r-7"}),
]


def _logged(folder: Path) -> list[tuple]:
    """The events without their wall-clock time and checksum (which differ between folders)."""
    return [(e["seq"], e["kind"], e["request"], e["answer"]) for e in _events(folder)]


def test_a_full_disk_during_a_snapshot_answers_warns_and_replays(tmp_path, monkeypatch):
    """ENOSPC writing a snapshot: answered, RuntimeWarning, no partial snapshot, same replay."""
    fine, full = tmp_path / "fine", tmp_path / "full"
    written: list[Path] = []
    real = state_module.write_new_file

    def no_space(path, data):
        if not Path(path).is_relative_to(full):
            return real(path, data)  # the reference folder's disk has room
        with open(path, "wb") as handle:
            handle.write(data[: len(data) // 2])
        written.append(Path(path))
        raise OSError(errno.ENOSPC, NO_SPACE)

    with (
        Learner.create(fine, "paper-mixed", seed=SEED, snapshot_every=3) as reference,
        Learner.create(full, "paper-mixed", seed=SEED, snapshot_every=3) as robot,
    ):
        monkeypatch.setattr(state_module, "write_new_file", no_space)
        for n, (kind, body) in enumerate(REQUESTS[:-1], start=1):
            expected = getattr(reference, kind)(**body)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                assert getattr(robot, kind)(**body) == expected  # answered all the same
            # a snapshot is due at events 3 and 6; after the failure at 3 the learner waits
            # snapshot_every events before it tries again (not every request)
            due = [f"{full}: could not write a snapshot ([Errno 28] {NO_SPACE})"]
            assert [str(w.message) for w in caught] == (due if n in (3, 6) else [])
            assert _logged(full)[-1] == (n, kind, body, expected)  # ... and logged
            if (full / "snapshots").exists():
                assert list((full / "snapshots").iterdir()) == []  # no partial snapshot folder
        assert len(written) == 2 and all(p.parent.name.startswith(".tmp-") for p in written)
        assert robot.status()["snapshot_seq"] == 0 < reference.status()["snapshot_seq"]
    monkeypatch.undo()
    assert _logged(full) == _logged(fine)
    with Learner.open(full) as again, Learner.open(fine) as reference:
        assert again.recovery["snapshot_seq"] == 0 and again.recovery["replayed"] == 6
        assert again.trial_log().equals(reference.trial_log())
        kind, body = REQUESTS[-1]
        assert getattr(again, kind)(**body) == getattr(reference, kind)(**body)
        assert again.position(day=2, time_h=9.0) == reference.position(day=2, time_h=9.0)
        assert again.status()["snapshot_seq"] == 7  # room again: the next request snapshotted
    assert verify(full)["snapshots_checked"] == 1 and verify(full)["events"] == 8


def test_a_full_disk_on_the_event_log_applies_nothing(tmp_path, monkeypatch):
    """ENOSPC half-way through an append: StateError, nothing applied, the same id later."""
    fine, full = tmp_path / "fine", tmp_path / "full"
    with (
        Learner.create(fine, "paper-mixed", seed=SEED, snapshot_every=3) as reference,
        Learner.create(full, "paper-mixed", seed=SEED, snapshot_every=3) as robot,
    ):
        for kind, body in REQUESTS[:3]:
            assert getattr(robot, kind)(**body) == getattr(reference, kind)(**body)
        kind, body = REQUESTS[3]
        status, files = robot.status(), folder_hashes(full)
        disk = _FullDiskOS()
        monkeypatch.setattr(files_module, "os", disk)
        with pytest.raises(StateError) as err:
            robot.approach(**body)
        monkeypatch.undo()
        assert str(err.value) == (
            f"{full / 'events.jsonl'}: could not append event 4: [Errno 28] {NO_SPACE}"
        )
        assert len(disk.written) == 1  # half a record was written, and taken back
        assert robot.status() == status and folder_hashes(full) == files
        expected = reference.approach(**body)
        assert robot.approach(**body) == expected and expected["decision_id"] == "app-000004"
    assert _logged(full) == _logged(fine)
    assert verify(full)["events"] == 4


def test_a_client_retries_a_full_event_log_until_there_is_room(tmp_path, monkeypatch):
    """503 while the disk is full, retried by the client with its request_id: one decision."""
    fine, full = tmp_path / "fine", tmp_path / "full"
    with (
        Learner.create(fine, "paper-mixed", seed=SEED) as reference,
        Learner.create(full, "paper-mixed", seed=SEED) as robot,
        TestClient(create_app(robot, closing_poll_s=None)) as http,
        RobotClient(str(http.base_url), retry_for_s=30, longest_pause_s=0.01) as client,
    ):
        client._http.close()
        client._http = http  # the service in this process (a TestClient is an httpx.Client)
        for kind, body in REQUESTS[:3]:
            assert getattr(client, kind)(**body) == getattr(reference, kind)(**body)
        disk = _FullDiskOS(failures=3)  # three tries fail, the fourth finds room
        monkeypatch.setattr(files_module, "os", disk)
        answer = client.approach(**REQUESTS[3][1])
        monkeypatch.undo()
        assert len(disk.written) == 3
        assert answer == reference.approach(**REQUESTS[3][1])
        assert answer["decision_id"] == "app-000004" and answer["repeat"] is False
        disk = _FullDiskOS()  # and a disk that stays full: the server's message, after retrying
        monkeypatch.setattr(files_module, "os", disk)
        client.retry_for_s = 0.2
        with pytest.raises(StateError) as err:
            client.outcome("app-000004", True)
        monkeypatch.undo()
        assert f"could not append event 5: [Errno 28] {NO_SPACE} (retried for 0.2 s)" in str(
            err.value
        )
        assert len(disk.written) > 1 and robot.status()["pending"] == ["app-000004"]
    assert _logged(full) == _logged(fine)


# -- 5. many clients at once --------------------------------------------------------------------
def _many_clients(tmp_path: Path, n_clients: int, n_requests: int) -> float:
    """``n_requests`` from ``n_clients`` threads to one ``engage serve``; checks; the wall time."""
    folder = tmp_path / "robot"
    Learner.create(folder, "random", seed=SEED).close()
    server = RobotServer(folder, log=tmp_path / "server.log").start()
    per_client = [n_requests // n_clients + (k < n_requests % n_clients) for k in range(n_clients)]
    answered: list[list[tuple[str, dict, dict]]] = [[] for _ in range(n_clients)]
    crashed: list[BaseException] = []

    def play(k: int) -> None:
        rng, last = random.Random(k), None
        try:
            with RobotClient(server.url, retry_for_s=0) as client:
                for i in range(per_client[k]):
                    kind, body = _cycle(f"c{k}-", i, rng, last)
                    answer = getattr(client, kind)(**body)
                    answered[k].append((kind, body, answer))
                    last = answer["decision_id"] if kind == "approach" else last
        except BaseException as err:  # noqa: BLE001 - re-raised by the test
            crashed.append(err)

    try:
        server.wait_healthy()
        robots = [threading.Thread(target=play, args=(k,)) for k in range(n_clients)]
        started = time.perf_counter()
        for robot in robots:
            robot.start()
        for robot in robots:
            robot.join(600)
        wall_s = time.perf_counter() - started
        with RobotClient(server.url) as client:
            status = client.status()
    finally:
        server.stop()
    assert crashed == []
    everything = [row for rows in answered for row in rows]
    assert len(everything) == n_requests
    sent = Counter(kind for kind, _, _ in everything)
    decisions = [a["decision_id"] for kind, _, a in everything if kind != "outcome"]
    assert len(set(decisions)) == len(decisions) == sent["position"] + sent["approach"]
    assert not any(a["repeat"] for _, _, a in everything)
    events = _events(folder)
    assert Counter(e["kind"] for e in events) == sent and len(events) == n_requests
    _check_answers_are_logged(folder, everything)
    report = verify(folder)
    assert report["events"] == n_requests and report["trials"] == sent["outcome"]
    assert status["trials"] == sent["outcome"] and status["events"] == n_requests
    assert len(status["pending"]) == sent["approach"] - sent["outcome"]
    print(f"{n_clients} clients, {n_requests} requests: {wall_s:.1f} s")
    return wall_s


def test_eight_clients_800_requests_one_server(tmp_path):
    """8 clients, 800 requests: unique decisions, one event per answer, the folder verifies."""
    _many_clients(tmp_path, 8, 800)


@pytest.mark.slow  # 36-53 s on 2 cores (fsync-bound): under the ~60 s that would make it soak
def test_eight_clients_10000_requests_one_server(tmp_path):
    """8 clients, 10,000 requests (31-40 s of requests here, fsync-bound): the same checks."""
    _many_clients(tmp_path, 8, 10_000)
