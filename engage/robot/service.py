"""The robot's HTTP service: ``engage serve DIR``, one learner behind a small JSON API.

A robot (or its operator) talks to one :class:`~engage.robot.learner.Learner` over HTTP:

============================  =========================================================
``POST /position``            ``{at | day, time_h; request_id?}`` -- where to wait now
``POST /approach``            ``{at | day, time_h; position?, request_id?}`` -- how close
``POST /outcome``             ``{decision_id, success}`` -- they engaged, or not
``POST /abandon``             ``{decision_id}`` -- they left before it was decided
``POST /arrival``             ``{at | day, time_h; position?}`` -- a person not approached
``POST /close-day``           ``{day | at}`` -- the site has closed: run the day's refits now
``GET /status``               trials, pending decisions, day, model version
``GET /healthz``              ``{"ok": true, "events": N}`` (cheap: the page polls it)
``GET /surface?time_h=``      what the robot has learned (:mod:`engage.robot.views`)
``GET /arrivals``             the arrival rate learned from its people (:mod:`.traffic`;
                              estimated again every 25 arrivals and each day)
``GET /``                     the operator page (:mod:`engage.robot.page`)
``GET /openapi.json``         the OpenAPI schema of all of the above
============================  =========================================================

A request is timed by ``at`` -- an ISO 8601 time stamp, read in the site's time zone
(:mod:`engage.robot.local_time`) -- or by ``day`` and ``time_h`` (a simulation's units); a robot
speaks one of the two. Answers to requests by ``at`` echo the local ``at``, with the ``day`` and
``time_h`` it mapped to. A clock robot's day is closed by the server at closing time
(:mod:`engage.robot.closing`).

Credentials (:mod:`engage.robot.access`): beyond loopback the service needs a token, sent as
``Authorization: Bearer <token>``; a wrong or missing one is 401.

Positions are numbered from 1. ``/position`` answers ``{decision_id, position, probability,
branch, ...}`` and ``/approach`` ``{decision_id, position, distance_m, density, branch, ...}``
(the response models below document every field). A ``request_id`` makes a request idempotent:
sent again -- a client that timed out, a robot that restarted -- it gets the first answer back
(``"repeat": true``) instead of a second decision. Outcomes and abandonments are idempotent by
their ``decision_id`` (the same answer again is a no-op); they accept a ``request_id`` too, for a
uniform client, and ignore it.

One writer. Every request that reaches the learner runs under one lock, so requests are
applied one at a time, in the order they take the lock; each is in the fsync'd event log before
its answer leaves. The state folder itself is locked too: a second ``engage serve`` (or
``engage robot`` command) on the same folder is refused.

Errors. Every error is JSON ``{"error": MESSAGE, "field": FIELD}``, and nothing is changed:

* 422 -- an invalid request: a missing or unknown field, a string where a number belongs (no
  coercion: ``"9"`` is not a time, ``true`` is not a day), malformed JSON, a time outside the
  scenario's day, a day that goes backwards, a position outside ``1..P``. The message names the
  field, the value and what would be valid, e.g. ``time_h = 'nine': must be a number of hours
  in [0, 12]``;
* 404 -- an unknown decision id; 409 -- a conflict with an earlier request (an outcome that
  changes, an outcome after an abandonment, a ``request_id`` reused for another request);
* 503 -- the state folder cannot be written (a full disk): the request was not applied; retry;
* 500 -- a bug (the message names the exception).

FastAPI's interactive documentation pages (``/docs``, ``/redoc``) are switched off: they load
their scripts from a CDN, and a robot's network may have no internet.

Example:
    Start a robot and serve it (``engage serve`` is :func:`serve`)::

        $ engage robot init robot-1 --strategy paper-mixed
        $ engage serve robot-1 --port 8000
        $ curl -s -X POST localhost:8000/position -d '{"day": 1, "time_h": 9.5}'
        {"decision_id":"pos-000001","day":1,"time_h":9.5,"position":3,"probability":0.9, ...}

    In Python, :class:`~engage.robot.client.RobotClient` speaks this API; in tests,
    :func:`create_app` serves a learner in process:

    >>> import tempfile, pathlib
    >>> from fastapi.testclient import TestClient
    >>> folder = pathlib.Path(tempfile.mkdtemp()) / "robot"
    >>> with Learner.create(folder, "random", seed=1) as robot:
    ...     http = TestClient(create_app(robot))
    ...     where = http.post("/position", json={"day": 1, "time_h": 9.5}).json()
    ...     bad = http.post("/position", json={"day": 1, "time_h": "nine"})
    >>> where["decision_id"], 1 <= where["position"] <= 3
    ('pos-000001', True)
    >>> bad.status_code, bad.json()["field"], bad.json()["error"]
    (422, 'time_h', "time_h = 'nine': must be a number of hours in [0, 12]")
"""

from __future__ import annotations

import contextlib
import logging
import signal
import socket
import sys
import threading
from collections.abc import AsyncIterator, Callable, Sequence
from datetime import datetime
from pathlib import Path
from types import FrameType
from typing import Any

import fastapi
import uvicorn
from fastapi import Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse
from starlette.exceptions import HTTPException

from engage.robot import page, views
from engage.robot.access import OPEN_PATHS, AccessKeys, check_exposure, load_keys
from engage.robot.closing import ClosingWatcher
from engage.robot.core import DAY, MAX_REQUEST_ID
from engage.robot.learner import Learner
from engage.robot.schemas import (
    BODIES,
    ERRORS,
    AbandonAnswer,
    AbandonRequest,
    ApproachAnswer,
    ApproachRequest,
    ArrivalAnswer,
    ArrivalRequest,
    ArrivalsAnswer,
    CloseDayAnswer,
    CloseDayRequest,
    HealthAnswer,
    OutcomeAnswer,
    OutcomeRequest,
    PositionAnswer,
    PositionRequest,
    StatusAnswer,
    SurfaceAnswer,
)
from engage.robot.traffic import Observed, learn_traffic
from engage.runs.provenance import engage_version
from engage.system.errors import ConfigError, RequestError, StateError
from engage.system.threads import single_threaded
from engage.system.validation import PORT, Integer, check

__all__ = ["create_app", "serve"]

#: ``GET /arrivals`` is estimated again after this many more arrivals (or a new or closed day):
#: the fit takes a few hundred milliseconds of the interpreter that requests also need.
ARRIVALS_EVERY = 25

#: Answers to timed requests leave out ``at`` where the request gave day and time_h.
TIMED: dict[str, Any] = {"response_model_exclude_unset": True}

_ENDPOINTS = (
    "endpoints: POST /position, POST /approach, POST /outcome, POST /abandon, POST /arrival, "
    "POST /close-day, GET /status, GET /healthz, GET /surface, GET /arrivals, GET /, "
    "GET /openapi.json"
)


# -- the app -----------------------------------------------------------------------------------
def create_app(
    learner: Learner,
    keys: AccessKeys | None = None,
    clock: Callable[[], datetime] | None = None,
    closing_poll_s: float | None = 30.0,
) -> fastapi.FastAPI:
    """A FastAPI app serving ``learner`` (which the caller opened, and closes).

    Args:
        learner: A writing learner (:meth:`Learner.open` or :meth:`Learner.create`).
        keys: The tokens requests must carry (default: none, as on loopback).
        clock: The wall clock of the closing watcher (default: the system's, in UTC).
        closing_poll_s: Seconds between the closing watcher's looks at the clock (``None``: no
            watcher; the days of a clock robot are then closed by ``POST /close-day``).

    Returns:
        The app: the endpoints of this module's docstring, every call to the learner under one
        lock. The closing watcher runs while the app does (its lifespan).
    """
    lock = threading.Lock()
    keys = keys or AccessKeys()
    watcher = ClosingWatcher(learner, lock, clock, closing_poll_s) if closing_poll_s else None

    @contextlib.asynccontextmanager
    async def lifespan(app: fastapi.FastAPI) -> AsyncIterator[None]:
        if watcher is not None:
            watcher.start()
        try:
            yield
        finally:
            if watcher is not None:
                watcher.stop()

    app = fastapi.FastAPI(
        title="engage robot",
        version=engage_version(),
        summary="Where to wait and how close to approach: a robot's online learner.",
        docs_url=None,
        redoc_url=None,
        lifespan=lifespan,
    )
    app.state.watcher = watcher
    cache: dict[str, Any] = {}
    valid = _valid_values(learner)

    def locked(call: Callable[[], Any]) -> Any:
        with lock:
            return call()

    def fields(body: Any) -> dict[str, Any]:
        return body.model_dump(exclude_none=True)

    @app.middleware("http")
    async def credentials(request: Request, call_next: Callable[[Request], Any]) -> Any:
        if request.url.path in OPEN_PATHS or keys.allows(
            request.method,
            request.headers.get("authorization")
            or (_query_token(request) if request.method in ("GET", "HEAD") else None),
        ):
            return await call_next(request)
        what = "a writing request" if request.method not in ("GET", "HEAD") else "reading"
        return _error(
            401,
            f"{request.method} {request.url.path}: {what} needs a token: send "
            "Authorization: Bearer <token>"
            + (" (the read token reads only)" if keys.read and what != "reading" else ""),
            None,
            headers={"WWW-Authenticate": "Bearer"},
        )

    @app.post("/position", response_model=PositionAnswer, responses=ERRORS, **TIMED)
    def position(body: PositionRequest) -> dict[str, Any]:
        """Where to wait now (Alg. 1, line 4)."""
        return locked(lambda: learner.request("position", fields(body)))

    @app.post("/approach", response_model=ApproachAnswer, responses=ERRORS, **TIMED)
    def approach(body: ApproachRequest) -> dict[str, Any]:
        """How close to approach the person who is here (Alg. 1, line 6)."""
        return locked(lambda: learner.request("approach", fields(body)))

    @app.post("/outcome", response_model=OutcomeAnswer, responses=ERRORS)
    def outcome(body: OutcomeRequest) -> dict[str, Any]:
        """Learn from an approach's outcome (Alg. 1, line 8)."""
        return locked(lambda: learner.outcome(body.decision_id, body.success))

    @app.post("/abandon", response_model=AbandonAnswer, responses=ERRORS)
    def abandon(body: AbandonRequest) -> dict[str, Any]:
        """The person left before an outcome: logged, not learned."""
        return locked(lambda: learner.abandon(body.decision_id))

    @app.post("/arrival", response_model=ArrivalAnswer, responses=ERRORS, **TIMED)
    def arrival(body: ArrivalRequest) -> dict[str, Any]:
        """A person seen but not approached: counted as an arrival, not learned from."""
        return locked(lambda: learner.request("arrival", fields(body)))

    @app.post("/close-day", response_model=CloseDayAnswer, responses=ERRORS, **TIMED)
    def close_day(body: CloseDayRequest) -> dict[str, Any]:
        """The site has closed: run the day's end-of-day work (refits) and snapshot now."""
        return locked(lambda: learner.request("close_day", fields(body)))

    @app.get("/arrivals", response_model=ArrivalsAnswer)
    def arrivals() -> dict[str, Any]:
        """The arrival rate by time of day learned from the robot's own people."""

        def observe() -> tuple[int, Observed]:
            return learner.core.seq, Observed.from_core(learner.core)

        seq, observed = locked(observe)  # a copy: the estimate runs outside the lock
        key = (observed.day, len(observed.arrivals) // ARRIVALS_EVERY, observed.closed)
        if cache.get("arrivals_key") != key:
            cache["arrivals"] = learn_traffic(observed).to_json() | {"as_of_event": seq}
            cache["arrivals_key"] = key
        return cache["arrivals"]

    @app.get("/status", response_model=StatusAnswer)
    def status() -> dict[str, Any]:
        """Trials, pending decisions, days, model version, strategy."""
        return locked(learner.status)

    @app.get("/healthz", response_model=HealthAnswer)
    def healthz() -> dict[str, Any]:
        """Up, and how many events the learner has (changes whenever it does)."""
        return {"ok": True, "events": learner.core.seq}

    @app.get("/surface", response_model=SurfaceAnswer, responses={422: ERRORS[422]})
    def surface(
        time_h: float | None = Query(
            None, description="Time of day in hours (default: the last request's time)."
        ),
    ) -> dict[str, Any]:
        """What the robot has learned: surfaces now, the policy through the day, today's counts."""

        def compute() -> dict[str, Any]:
            key = (learner.core.seq, learner.core.model_version, time_h)
            if cache.get("key") != key:
                cache["answer"] = {
                    "status": learner.status(),
                    "surface": views.surface(learner, time_h),
                    "policy": views.policy_through_day(learner),
                    "today": views.today(learner),
                }
                cache["key"] = key
            return cache["answer"]

        return locked(compute)

    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    def operator_page() -> HTMLResponse:
        """The operator page."""
        return HTMLResponse(
            page.PAGE_HTML, headers={"Content-Security-Policy": page.CONTENT_SECURITY_POLICY}
        )

    @app.exception_handler(RequestError)
    def request_error(request: Request, err: RequestError) -> JSONResponse:
        return _error(err.status, str(err), err.field)

    @app.exception_handler(StateError)
    def state_error(request: Request, err: StateError) -> JSONResponse:
        return _error(503, str(err), None)

    @app.exception_handler(RequestValidationError)
    def validation_error(request: Request, err: RequestValidationError) -> JSONResponse:
        message, field = _validation_message(request.url.path, err.errors(), valid)
        return _error(422, message, field)

    @app.exception_handler(Exception)
    def internal_error(request: Request, err: Exception) -> JSONResponse:
        return _error(500, f"internal error: {type(err).__name__}: {err}", None)

    @app.exception_handler(HTTPException)
    def http_error(request: Request, err: HTTPException) -> JSONResponse:
        message = str(err.detail)
        if err.status_code in (404, 405):
            message = f"{request.method} {request.url.path}: {message.lower()} ({_ENDPOINTS})"
        return _error(err.status_code, message, None, headers=getattr(err, "headers", None))

    return app


def _query_token(request: Request) -> str | None:
    """The ``?token=`` of the operator page's address, as a bearer header (reading only).

    A browser sends no header when a person opens the page from its address. A writing request
    must send the header: a token in a URL ends up in histories and access logs.
    """
    token = request.query_params.get("token")
    return f"Bearer {token}" if token else None


def _error(
    status: int, message: str, field: str | None, headers: dict[str, str] | None = None
) -> JSONResponse:
    return JSONResponse({"error": message, "field": field}, status_code=status, headers=headers)


def _valid_values(learner: Learner) -> dict[str, str]:
    """What each field accepts, in words, for the messages of invalid requests."""
    scenario = learner.core.scenario
    return {
        "at": "an ISO 8601 time stamp such as '2027-03-28T10:15:00+01:00'",
        "day": DAY.describe(),
        "time_h": scenario.time_rule,
        "position": (
            f"{Integer(1, scenario.n_positions).describe()} (positions are numbered from 1)"
        ),
        "decision_id": "a string such as 'app-000002'",
        "success": "true or false",
        "request_id": f"a non-empty string of at most {MAX_REQUEST_ID} characters",
    }


def _shown(value: Any) -> str:
    if isinstance(value, bytes):
        value = value.decode(errors="replace")
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _validation_message(
    path: str, errors: Sequence[dict[str, Any]], valid: dict[str, str]
) -> tuple[str, str | None]:
    """One line (and the field) for the first of FastAPI's validation errors."""
    kind = path.strip("/") or "request"
    model = BODIES.get(path)
    names = list(model.model_fields) if model is not None else []
    required = [n for n in names if model is not None and model.model_fields[n].is_required()]
    first = errors[0]
    kind_of_error, loc, value = first["type"], first.get("loc", ()), first.get("input")
    if kind_of_error == "json_invalid":
        where = f" at character {loc[1]}" if len(loc) > 1 else ""
        reason = first.get("ctx", {}).get("error", "JSON decode error")
        return f"{kind}: the request body is not valid JSON ({reason}{where})", None
    if tuple(loc) == ("body",):
        wanted = "{" + ", ".join(names) + "}"
        if kind_of_error == "missing":
            return f"{kind}: no request body; send a JSON object {wanted}", None
        return (
            f"{kind}: the request body must be a JSON object {wanted} (Content-Type: "
            f"application/json), not {_shown(value)}",
            None,
        )
    field = str(loc[-1]) if loc else None
    if kind_of_error == "missing":
        return (
            f"{kind}: missing field {field!r} (required: {', '.join(required)})",
            field,
        )
    if kind_of_error == "extra_forbidden":
        return (
            f"{kind}: unknown field {field!r} = {_shown(value)} (valid: {', '.join(names)})",
            field,
        )
    what = valid.get(field or "", first.get("msg", "valid").lower())
    if kind_of_error == "finite_number":
        what = what.replace("a number", "a finite number")
    return f"{field} = {_shown(value)}: must be {what}", field


# -- serving -----------------------------------------------------------------------------------
class _Server(uvicorn.Server):
    """A uvicorn server that stops on SIGTERM/SIGINT and returns (no re-raised signal)."""

    stopped_by: str | None = None

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        self.stopped_by = signal.Signals(sig).name
        if self.should_exit and sig == signal.SIGINT:
            self.force_exit = True  # a second Ctrl-C: do not wait for open connections
            # uvicorn then cancels the waiting request and its lifespan task and logs each
            # cancellation with a traceback: the operator asked for it, so they are not errors
            logging.getLogger("uvicorn.error").setLevel(logging.CRITICAL)
            print(
                "engage serve: a second SIGINT: stopping without waiting for open requests",
                file=sys.stderr,
                flush=True,
            )
        self.should_exit = True


def _listen(host: str, port: int) -> socket.socket:
    check("--port", port, PORT)
    try:
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
        sock = socket.create_server((host, port), family=family)
    except OSError as err:
        raise ConfigError(
            f"--host {host} --port {port}: cannot listen there ({err.strerror or err})"
        ) from None
    # Accepted connections inherit this: without it, on a kept-alive connection each answer
    # waits for Nagle's algorithm against the client's delayed ACK (docs/performance.md, "The
    # robot's service").
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return sock


def serve(
    folder: str | Path,
    host: str = "127.0.0.1",
    port: int = 8000,
    token_file: str | Path | None = None,
    read_token_file: str | Path | None = None,
) -> None:
    """Serve the learner of ``folder`` over HTTP until SIGTERM or SIGINT (``engage serve``).

    The folder is locked for as long as the service runs (holder ``engage serve on
    HOST:PORT``); on SIGTERM or SIGINT the requests in flight are answered, the learner is
    closed and the function returns.

    Args:
        folder: A robot state folder (``engage robot init``).
        host: The address to listen on (default: this machine only).
        port: The port (0: any free port; the one chosen is printed).
        token_file: A file whose first line is the token every request needs (default:
            ``$ENGAGE_TOKEN``; none on loopback).
        read_token_file: A file holding a token that may only read (default:
            ``$ENGAGE_READ_TOKEN``).

    Raises:
        StateError: The folder is missing, damaged, or in use by another process (a second
            server); nothing is changed.
        ConfigError: The address cannot be listened on (a port in use), or a non-loopback
            address without a token (:func:`engage.robot.access.check_exposure`).
    """
    folder = Path(folder)
    keys = load_keys(token_file, read_token_file)
    check_exposure(host, keys)  # before the folder is opened or a port taken
    sock = _listen(host, port)
    try:
        bound = sock.getsockname()[1]
        learner = Learner.open(folder, holder=f"engage serve on {host}:{bound}")
    except BaseException:
        sock.close()
        raise
    try:
        config = uvicorn.Config(
            create_app(learner, keys),
            host=host,
            port=bound,
            log_level="warning",
            access_log=False,
            timeout_graceful_shutdown=10,
        )
        server = _Server(config)
        info = learner.status()
        guarded = "a token required" if keys.required else "no token (loopback)"
        print(
            f"engage serve: {folder} ({info['strategy']}, {info['events']} events) on "
            f"http://{host}:{bound}/ ({guarded}) -- SIGINT or SIGTERM stops it",
            file=sys.stderr,
            flush=True,
        )
        with single_threaded():  # the learner's small linear algebra, on one thread
            server.run(sockets=[sock])
        print(
            f"engage serve: stopped ({server.stopped_by or 'shut down'}); "
            f"{learner.core.seq} events in {folder}",
            file=sys.stderr,
            flush=True,
        )
    finally:
        learner.close()
        sock.close()
