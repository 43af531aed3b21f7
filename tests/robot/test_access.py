"""Who may talk to ``engage serve``: bearer tokens, read tokens, and listening beyond loopback.

:mod:`engage.robot.access` loads the tokens (``--token-file``, ``--read-token-file``, or
``$ENGAGE_TOKEN`` / ``$ENGAGE_READ_TOKEN``) and refuses a non-loopback address without one;
:func:`~engage.robot.service.create_app`'s middleware answers a missing or wrong token with a
401 (JSON, ``WWW-Authenticate: Bearer``) and changes nothing. The last tests run ``engage serve``
itself: refused in one line without a token, started (in a subprocess) with one.
"""

from __future__ import annotations

import inspect
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from robot_server import ROOT, folder_hashes, server_env

from engage.cli.main import main
from engage.robot import Learner
from engage.robot import access as access_module
from engage.robot.access import (
    MIN_TOKEN_LENGTH,
    OPEN_PATHS,
    READ_TOKEN_VARIABLE,
    TOKEN_VARIABLE,
    AccessKeys,
    check_exposure,
    is_loopback,
    load_keys,
)
from engage.robot.service import create_app
from engage.system.errors import ConfigError

WRITE = "write-token-0123456789abcdef"
READ = "read-token-0123456789abcdef"


@pytest.fixture(autouse=True)
def no_token_in_the_environment(monkeypatch):
    """The tests say which tokens exist: none comes from the machine's environment."""
    monkeypatch.delenv(TOKEN_VARIABLE, raising=False)
    monkeypatch.delenv(READ_TOKEN_VARIABLE, raising=False)


def _file(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _one_line(err: BaseException) -> str:
    text = str(err)
    assert "\n" not in text, text
    return text


# -- load_keys ------------------------------------------------------------------------------------
def test_tokens_come_from_the_first_line_of_their_files(tmp_path):
    """The first line, stripped; the rest of the file is ignored."""
    write = _file(tmp_path, "write", f"  {WRITE}  \nanother line\n")
    read = _file(tmp_path, "read", f"{READ}\r\n")
    assert load_keys(write, read) == AccessKeys(WRITE, READ)
    assert load_keys(write) == AccessKeys(WRITE, None)
    assert load_keys(str(write)).required is True


def test_tokens_come_from_the_environment(monkeypatch, tmp_path):
    """$ENGAGE_TOKEN and $ENGAGE_READ_TOKEN; a file given wins over the variable."""
    monkeypatch.setenv(TOKEN_VARIABLE, f" {WRITE} ")
    monkeypatch.setenv(READ_TOKEN_VARIABLE, READ)
    assert load_keys() == AccessKeys(WRITE, READ)
    other = "from-a-file-0123456789"
    assert load_keys(_file(tmp_path, "w", other)) == AccessKeys(other, READ)


def test_no_token_anywhere_asks_for_none():
    """Nothing given: no credential is required (loopback only, see check_exposure)."""
    keys = load_keys()
    assert keys == AccessKeys() and keys.required is False
    assert keys.allows("POST", None) and keys.allows("GET", None)


@pytest.mark.parametrize("token", ["short", "x" * (MIN_TOKEN_LENGTH - 1), ""])
def test_a_short_token_in_a_file_is_refused(tmp_path, token):
    """Fewer than 16 characters: refused, naming the option, the file and the length."""
    path = _file(tmp_path, "token", token + "\n")
    with pytest.raises(ConfigError) as err:
        load_keys(path)
    message = _one_line(err.value)
    assert message.startswith(f"--token-file {str(path)!r}: the token has {len(token)} characters")
    assert f"at least {MIN_TOKEN_LENGTH}" in message and "secrets" in message


def test_a_short_token_in_the_environment_is_refused(monkeypatch):
    """$ENGAGE_READ_TOKEN too short: the variable is named."""
    monkeypatch.setenv(TOKEN_VARIABLE, WRITE)
    monkeypatch.setenv(READ_TOKEN_VARIABLE, "abc")
    with pytest.raises(ConfigError) as err:
        load_keys()
    assert _one_line(err.value).startswith("$ENGAGE_READ_TOKEN: the token has 3 characters")


def test_a_missing_token_file_is_refused_naming_it(tmp_path):
    """A file that cannot be read: the option and the path, and why."""
    path = tmp_path / "nowhere" / "token"
    with pytest.raises(ConfigError) as err:
        load_keys(None, path)
    message = _one_line(err.value)
    assert message.startswith(f"--read-token-file {str(path)!r}: cannot be read")
    assert "No such file" in message


def test_a_read_token_needs_a_write_token(tmp_path):
    """A read token alone would leave writing open: refused."""
    with pytest.raises(ConfigError) as err:
        load_keys(None, _file(tmp_path, "read", READ))
    message = _one_line(err.value)
    assert "a read token needs a write token too" in message and "--token-file" in message


@pytest.mark.parametrize("token", ["caf\u00e9-0123456789abcdef", "tab\there-0123456789abcdef"])
def test_a_token_that_is_not_printable_ascii_is_refused(tmp_path, token):
    """A bearer token travels in an HTTP header: printable ASCII only."""
    path = tmp_path / "token"
    path.write_text(token, encoding="utf-8")
    with pytest.raises(ConfigError) as err:
        load_keys(path)
    assert "not printable ASCII" in _one_line(err.value)


# -- check_exposure ---------------------------------------------------------------------------
@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.20", "10.0.0.5", "::", "robot.example"])
def test_listening_beyond_loopback_needs_a_token(host):
    """Any other address without a token: one line naming the host and what to give."""
    with pytest.raises(ConfigError) as err:
        check_exposure(host, AccessKeys())
    message = _one_line(err.value)
    assert message.startswith(f"--host {host}: listening beyond this machine needs a token")
    assert "--token-file FILE" in message and "$ENGAGE_TOKEN" in message and "TLS" in message
    check_exposure(host, AccessKeys(WRITE))  # with a token: fine


@pytest.mark.parametrize("host", ["127.0.0.1", "127.3.2.1", "::1", "localhost"])
def test_loopback_needs_no_token(host):
    """Loopback addresses run without a token."""
    assert is_loopback(host)
    check_exposure(host, AccessKeys())


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.168.0.1", "localhost.example", "", "x"])
def test_other_hosts_are_not_loopback(host):
    """Everything else is reachable from elsewhere (or unknown)."""
    assert not is_loopback(host)


# -- the service with tokens -------------------------------------------------------------------
@pytest.fixture()
def guarded(tmp_path):
    """A learner with a pending approach (app-000002, day 1), served with both tokens."""
    learner = Learner.create(tmp_path / "robot", "random", seed=4)
    learner.position(day=1, time_h=9.0)
    learner.approach(day=1, time_h=9.1)
    learner.approach(day=1, time_h=9.2)
    with TestClient(create_app(learner, AccessKeys(WRITE, READ), closing_poll_s=None)) as http:
        yield learner, http
    learner.close()


#: Every writing endpoint with a body it would accept.
WRITES = [
    ("/position", {"day": 1, "time_h": 9.5}),
    ("/approach", {"day": 1, "time_h": 9.6}),
    ("/outcome", {"decision_id": "app-000002", "success": True}),
    ("/abandon", {"decision_id": "app-000003"}),
    ("/arrival", {"day": 1, "time_h": 9.7}),
    ("/close-day", {"day": 1}),
]

BAD_CREDENTIALS = [
    None,
    "Bearer wrong-token-0123456789abcdef",
    f"Bearer {WRITE}x",
    f"Basic {WRITE}",
    f"{WRITE}",
    "Bearer ",
    f"Bearer {READ}",
]


def _headers(authorization: str | None) -> dict[str, str]:
    return {} if authorization is None else {"Authorization": authorization}


def _unauthorized(answer: httpx.Response) -> str:
    assert answer.status_code == 401, answer.text
    assert answer.headers["www-authenticate"] == "Bearer"
    error = answer.json()
    assert set(error) == {"error", "field"} and error["field"] is None
    assert "\n" not in error["error"]
    return error["error"]


@pytest.mark.parametrize("authorization", BAD_CREDENTIALS)
@pytest.mark.parametrize(("path", "body"), WRITES, ids=[p for p, _ in WRITES])
def test_a_write_without_the_write_token_is_401_and_changes_nothing(
    guarded, path, body, authorization
):
    """Missing, wrong, of another scheme, or the read token: 401, nothing on disk changed."""
    learner, http = guarded
    files, events = folder_hashes(learner.folder), learner.core.seq
    message = _unauthorized(http.post(path, json=body, headers=_headers(authorization)))
    assert message.startswith(f"POST {path}: a writing request needs a token")
    assert "Authorization: Bearer <token>" in message
    assert "(the read token reads only)" in message  # this service has a read token
    assert folder_hashes(learner.folder) == files and learner.core.seq == events


def test_every_write_with_the_write_token_is_applied(guarded):
    """The right token: each endpoint answers 200 and the event is logged."""
    learner, http = guarded
    auth = _headers(f"Bearer {WRITE}")
    for n, (path, body) in enumerate(WRITES, start=1):
        answer = http.post(path, json=body, headers=auth)
        assert answer.status_code == 200, (path, answer.json())
        assert learner.core.seq == 3 + n
    lowercase = http.post(
        "/position", json={"day": 2, "time_h": 1.0}, headers={"authorization": f"bearer {WRITE}"}
    )
    assert lowercase.status_code == 200  # the scheme is case-insensitive


def test_the_read_token_reads_but_does_not_write(guarded):
    """GET /status, /surface, /arrivals and / with the read token; POST stays 401."""
    learner, http = guarded
    auth = _headers(f"Bearer {READ}")
    assert http.get("/status", headers=auth).json()["events"] == 3
    assert http.get("/surface", headers=auth).status_code == 200
    assert http.get("/arrivals", headers=auth).status_code == 200
    page = http.get("/", headers=auth)
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    files = folder_hashes(learner.folder)
    message = _unauthorized(http.post("/position", json={"day": 1, "time_h": 9.5}, headers=auth))
    assert "(the read token reads only)" in message
    assert folder_hashes(learner.folder) == files
    assert http.get("/status", headers=_headers(f"Bearer {WRITE}")).status_code == 200


@pytest.mark.parametrize("path", ["/status", "/surface", "/arrivals", "/", "/openapi.json"])
@pytest.mark.parametrize("authorization", [None, "Bearer wrong-token-0123456789abcdef"])
def test_reading_without_a_token_is_401(guarded, path, authorization):
    """Every reading endpoint but the liveness check needs a token."""
    _, http = guarded
    message = _unauthorized(http.get(path, headers=_headers(authorization)))
    assert message.startswith(f"GET {path}: reading needs a token")
    assert "read token reads only" not in message


def test_the_page_takes_the_token_from_its_address(guarded):
    """``/?token=`` opens the operator page (a browser sends no header), a wrong one does not."""
    _, http = guarded
    assert http.get("/", params={"token": READ}).status_code == 200
    assert http.get("/status", params={"token": READ}).status_code == 200
    _unauthorized(http.get("/", params={"token": "wrong-token-0123456789abcdef"}))
    _unauthorized(http.get("/", params={"token": ""}))


def test_healthz_is_open(guarded):
    """The liveness check needs no token (OPEN_PATHS)."""
    _, http = guarded
    assert OPEN_PATHS == ("/healthz",)
    assert http.get("/healthz").json() == {"ok": True, "events": 3}


@pytest.mark.parametrize(
    "how",
    [
        {"params": {"token": "caf\u00e9-0123456789abcdef"}},
        {"headers": {"authorization": "Bearer caf\u00e9-0123456789abcdef".encode("latin-1")}},
        {"headers": {"authorization": "Bearer \u00ff\u00fe\u00fd".encode("latin-1")}},
    ],
    ids=["query", "header", "bytes"],
)
def test_a_non_ascii_token_is_a_401_not_a_500(guarded, how):
    """A presented token of any text is compared, never crashes the comparison."""
    _, http = guarded
    _unauthorized(http.get("/status", **how))


def test_without_keys_every_request_may_write(tmp_path):
    """create_app without keys (loopback): no token needed, as before."""
    with Learner.create(tmp_path / "robot", "random") as learner:
        with TestClient(create_app(learner, closing_poll_s=None)) as http:
            assert http.post("/position", json={"day": 1, "time_h": 1.0}).status_code == 200
            assert http.get("/status").status_code == 200


def test_tokens_are_compared_in_constant_time(monkeypatch):
    """allows() compares with hmac.compare_digest, against every candidate whatever matches."""
    source = inspect.getsource(AccessKeys.allows)
    assert "hmac.compare_digest(" in source and "==" not in source
    calls = []
    real = access_module.hmac.compare_digest

    def spy(a, b):
        calls.append((a, b))
        return real(a, b)

    monkeypatch.setattr(access_module.hmac, "compare_digest", spy)
    keys = AccessKeys(WRITE, READ)
    assert keys.allows("GET", f"Bearer {WRITE}") is True
    assert len(calls) == 2  # the read token is compared too, though the write token matched
    calls.clear()
    assert keys.allows("POST", f"Bearer {READ}") is False
    assert len(calls) == 1 and calls[0] == (READ.encode(), WRITE.encode())
    calls.clear()
    assert keys.allows("POST", None) is False and calls == []  # nothing presented


# -- engage serve ------------------------------------------------------------------------------
def _engage(capsys, *args) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture()
def folder(tmp_path):
    path = tmp_path / "robot"
    with Learner.create(path, "random", seed=1) as robot:
        robot.position(day=1, time_h=9.0)
    return path


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.20"])
def test_serve_beyond_loopback_without_a_token_is_refused(capsys, folder, host):
    """Exit 2, one line, no lock taken, nothing written."""
    files = folder_hashes(folder)
    code, out, err = _engage(capsys, "serve", folder, "--host", host, "--port", 0)
    lines = err.strip().splitlines()
    assert code == 2 and out == "" and len(lines) == 1, err
    assert lines[0].startswith(f"engage: error: --host {host}: listening beyond this machine")
    assert "--token-file" in lines[0]
    assert folder_hashes(folder) == files
    with Learner.open(folder) as robot:  # no lock was left behind
        assert robot.core.seq == 1


@pytest.mark.parametrize(
    ("options", "words"),
    [
        (["--token-file", "short.txt"], ["--token-file", "the token has 5 characters"]),
        (["--token-file", "missing.txt"], ["--token-file", "cannot be read"]),
        (["--read-token-file", "read.txt"], ["a read token needs a write token too"]),
    ],
)
def test_serve_refuses_bad_token_options_in_one_line(capsys, tmp_path, folder, options, words):
    """Bad token files: exit 2, one line, nothing written."""
    _file(tmp_path, "short.txt", "short")
    _file(tmp_path, "read.txt", READ)
    options = [str(tmp_path / o) if o.endswith(".txt") else o for o in options]
    files = folder_hashes(folder)
    code, out, err = _engage(capsys, "serve", folder, "--port", 0, *options)
    lines = err.strip().splitlines()
    assert code == 2 and out == "" and len(lines) == 1, err
    for word in words:
        assert word in lines[0], lines[0]
    assert folder_hashes(folder) == files


def test_serve_help_names_the_token_options(capsys):
    """``engage serve --help`` lists --token-file and --read-token-file."""
    with pytest.raises(SystemExit):
        main(["serve", "--help"])
    out = capsys.readouterr().out
    assert "--token-file FILE" in out and "--read-token-file FILE" in out


def _wait_for_url(log: Path, proc: subprocess.Popen, timeout: float = 90.0) -> str:
    """The ``http://HOST:PORT/`` that ``engage serve`` printed on standard error."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = re.search(r"on (http://[^/\s]+/) \(", log.read_text(errors="replace"))
        if found:
            return found.group(1)
        if proc.poll() is not None:
            raise AssertionError(f"engage serve exited {proc.returncode}: {log.read_text()}")
        time.sleep(0.1)
    raise AssertionError(f"no address printed after {timeout} s: {log.read_text()}")


def test_serve_with_a_token_file_starts_beyond_loopback(tmp_path, folder):
    """``--host 0.0.0.0 --token-file F --read-token-file F2 --port 0``: it serves, guarded."""
    write, read = _file(tmp_path, "write", WRITE + "\n"), _file(tmp_path, "read", READ + "\n")
    log = tmp_path / "serve.log"
    env = server_env()
    env.pop(TOKEN_VARIABLE, None)
    env.pop(READ_TOKEN_VARIABLE, None)
    command = [sys.executable, "-m", "engage.cli.main", "serve", str(folder), "--host", "0.0.0.0"]
    command += ["--port", "0", "--token-file", str(write), "--read-token-file", str(read)]
    with open(log, "wb") as stderr:
        proc = subprocess.Popen(
            command, stdout=subprocess.DEVNULL, stderr=stderr, env=env, cwd=ROOT
        )
    try:
        url = _wait_for_url(log, proc)
        assert url.startswith("http://0.0.0.0:") and "(a token required)" in log.read_text()
        port = int(url.rstrip("/").rsplit(":", 1)[1])
        base = f"http://127.0.0.1:{port}"
        assert httpx.get(f"{base}/healthz", timeout=5).json() == {"ok": True, "events": 1}
        refused = httpx.post(f"{base}/position", json={"day": 1, "time_h": 9.5}, timeout=5)
        assert refused.status_code == 401 and refused.headers["www-authenticate"] == "Bearer"
        as_reader = {"Authorization": f"Bearer {READ}"}
        assert httpx.get(f"{base}/status", headers=as_reader, timeout=5).status_code == 200
        no = httpx.post(f"{base}/position", json={"day": 1, "time_h": 9.5}, headers=as_reader)
        assert no.status_code == 401
        as_writer = {"Authorization": f"Bearer {WRITE}"}
        yes = httpx.post(f"{base}/position", json={"day": 1, "time_h": 9.5}, headers=as_writer)
        assert yes.status_code == 200 and yes.json()["decision_id"] == "pos-000002"
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            code = proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait(30)
    text = log.read_text()
    assert code == 0, text
    assert "stopped (SIGTERM)" in text and "2 events" in text and "Traceback" not in text
