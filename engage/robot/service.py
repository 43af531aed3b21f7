"""The robot's HTTP service: ``engage serve DIR``, one learner behind a small JSON API.

A robot (or its operator) talks to one :class:`~engage.robot.learner.Learner` over HTTP:

============================  =========================================================
``POST /position``            ``{day, time_h, request_id?}`` -- where to wait now
``POST /approach``            ``{day, time_h, position?, request_id?}`` -- how close to go
``POST /outcome``             ``{decision_id, success}`` -- they engaged, or not
``POST /abandon``             ``{decision_id}`` -- they left before it was decided
``GET /status``               trials, pending decisions, day, model version
``GET /healthz``              ``{"ok": true, "events": N}`` (cheap: the page polls it)
``GET /surface?time_h=``      what the robot has learned (:mod:`engage.robot.views`)
``GET /``                     the operator page (:mod:`engage.robot.page`)
``GET /openapi.json``         the OpenAPI schema of all of the above
============================  =========================================================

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

import signal
import socket
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from types import FrameType
from typing import Any

import fastapi
import uvicorn
from fastapi import Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.exceptions import HTTPException

from engage.robot import page, views
from engage.robot.core import DAY, MAX_REQUEST_ID
from engage.robot.learner import Learner
from engage.runs.provenance import engage_version
from engage.system.errors import ConfigError, RequestError, StateError
from engage.system.threads import single_threaded
from engage.system.validation import PORT, Integer, check

__all__ = [
    "AbandonAnswer",
    "AbandonRequest",
    "ApproachAnswer",
    "ApproachRequest",
    "ErrorAnswer",
    "HealthAnswer",
    "OutcomeAnswer",
    "OutcomeRequest",
    "PositionAnswer",
    "PositionRequest",
    "StatusAnswer",
    "SurfaceAnswer",
    "create_app",
    "serve",
]

_REQUEST_ID = Field(
    None,
    min_length=1,
    max_length=MAX_REQUEST_ID,
    description="Idempotency key: the same key again returns the first answer.",
    examples=["d1-k7-approach"],
)


# -- request models ----------------------------------------------------------------------------
class _Request(BaseModel):
    """A request body: strict JSON types (no coercion), no unknown fields."""

    model_config = ConfigDict(extra="forbid", strict=True)


class PositionRequest(_Request):
    """``POST /position``: where should the robot wait now (Alg. 1, line 4)?"""

    day: int = Field(ge=1, description="The robot's day, from 1; never goes backwards.")
    time_h: float = Field(
        allow_inf_nan=False, description="Time of day in hours, inside the scenario's day."
    )
    request_id: str | None = _REQUEST_ID


class ApproachRequest(_Request):
    """``POST /approach``: a person is here -- how close should the robot approach (line 6)?"""

    day: int = Field(ge=1, description="The robot's day, from 1; never goes backwards.")
    time_h: float = Field(
        allow_inf_nan=False, description="Time of day in hours, inside the scenario's day."
    )
    position: int | None = Field(
        None,
        ge=1,
        description="Where the robot stands (from 1), if not where it was last told to wait: "
        "an operator override, logged with position_branch 'override'.",
    )
    request_id: str | None = _REQUEST_ID


class OutcomeRequest(_Request):
    """``POST /outcome``: the approach's outcome (line 8); the same answer again is a no-op."""

    decision_id: str = Field(description="An approach's decision id.", examples=["app-000002"])
    success: bool = Field(description="true: the person engaged.")
    request_id: str | None = Field(
        None, description="Accepted and ignored: an outcome is idempotent by its decision_id."
    )


class AbandonRequest(_Request):
    """``POST /abandon``: the person left before an outcome (logged, not learned)."""

    decision_id: str = Field(description="An approach's decision id.", examples=["app-000002"])
    request_id: str | None = Field(
        None, description="Accepted and ignored: an abandonment is idempotent by its decision_id."
    )


# -- response models ---------------------------------------------------------------------------
class PositionAnswer(BaseModel):
    """Where to wait: a position decision."""

    decision_id: str = Field(description="This decision's id, e.g. 'pos-000017'.")
    day: int
    time_h: float
    position: int = Field(description="The position to wait at, from 1.")
    probability: float | None = Field(
        description="The probability with which the policy chose it (null: no closed form, "
        "Thompson sampling)."
    )
    branch: str = Field(description="The policy branch that chose it (explore, exploit, ...).")
    repeat: bool = Field(description="true: the answer to an earlier request with this id.")


class ApproachAnswer(BaseModel):
    """How close to approach: an approach decision (its id is what /outcome reports on)."""

    decision_id: str = Field(description="This decision's id, e.g. 'app-000018'.")
    day: int
    time_h: float
    position: int = Field(description="Where the robot approaches from, from 1.")
    distance_m: float = Field(description="The approach distance in metres.")
    density: float | None = Field(
        description="Probability density of the distance under the policy (null: deterministic "
        "or no closed form)."
    )
    deterministic: bool = Field(description="true: the distance was chosen deterministically.")
    branch: str = Field(description="The policy branch that chose the distance.")
    position_probability: float | None = Field(
        description="Probability of the position decision (1 for an operator override)."
    )
    position_branch: str = Field(description="Branch of the position decision, or 'override'.")
    position_decision_id: str | None = Field(
        description="The position decision this approach followed (null for an override)."
    )
    repeat: bool


class OutcomeAnswer(BaseModel):
    """An outcome, learned (or already known)."""

    decision_id: str
    success: bool
    learned: bool = Field(description="true: the model learned from it now.")
    repeat: bool = Field(description="true: the same outcome was reported before.")


class AbandonAnswer(BaseModel):
    """An abandonment, logged."""

    decision_id: str
    abandoned: bool
    repeat: bool


class HealthAnswer(BaseModel):
    """The service is up; ``events`` changes whenever the learner does."""

    ok: bool
    events: int = Field(description="Events in the learner's log.")


class StatusAnswer(BaseModel):
    """The learner's status (:meth:`~engage.robot.learner.Learner.status`)."""

    model_config = ConfigDict(extra="allow")

    folder: str
    state_id: str
    strategy: str = Field(description="The strategy label.")
    scenario: str
    seed: int
    day: int | None = Field(description="The current day (null before any request).")
    first_day: int | None
    days: int
    events: int
    position_decisions: int
    approaches: int
    trials: int = Field(description="Approaches with an outcome (learned).")
    successes: int
    success_rate: float | None
    abandoned: int
    pending: list[str] = Field(description="Approaches still waiting for an outcome.")
    model_version: int
    snapshot_seq: int
    recovery: dict[str, Any]


class PositionSurface(BaseModel):
    """One position's success surface at one time (:func:`engage.robot.views.surface`)."""

    position: int
    name: str
    trials: int
    distance_m: list[float] | None
    mean: list[float | None] | None
    std: list[float | None] | None
    low: list[float | None] | None = Field(description="mean - z std (the 95% band).")
    high: list[float | None] | None = Field(description="mean + z std.")
    best_distance_m: float | None
    best_mean: float | None


class Surface(BaseModel):
    """The success surfaces of every position at one time of day."""

    time_h: float
    day: int | None
    strategy: str
    model: bool = Field(description="false: a baseline with no model (see reason).")
    reason: str | None
    scale: str | None = Field(description="'probability', or 'probit' (a Bernoulli surrogate).")
    z: float
    positions: list[PositionSurface]


class LastDecision(BaseModel):
    """The current day's last position decision."""

    decision_id: str
    day: int
    time_h: float
    position: int
    probability: float | None
    branch: str


class Policy(BaseModel):
    """What the posterior mean prefers through the day (:func:`~.views.policy_through_day`)."""

    time_h: list[float]
    model: bool
    reason: str | None
    position: list[int] | None
    distance_m: list[float | None] | None
    mean: list[float | None] | None
    now_h: float
    last_decision: LastDecision | None


class Counts(BaseModel):
    """Counts of one position (or all) today."""

    approaches: int
    successes: int
    failures: int
    abandoned: int
    pending: int
    success_rate: float | None


class PositionCounts(Counts):
    """Today's counts at one position."""

    position: int
    name: str


class Today(BaseModel):
    """The current day's counts per position (:func:`engage.robot.views.today`)."""

    day: int | None
    positions: list[PositionCounts]
    totals: Counts


class SurfaceAnswer(BaseModel):
    """Everything the operator page shows, in one answer."""

    status: StatusAnswer
    surface: Surface
    policy: Policy
    today: Today


class ErrorAnswer(BaseModel):
    """Every error: nothing was changed."""

    error: str = Field(description="One line naming the field, the value and what is valid.")
    field: str | None = Field(description="The request field at fault (null: none in particular).")


_ERRORS: dict[int | str, dict[str, Any]] = {
    status: {"model": ErrorAnswer, "description": text}
    for status, text in (
        (404, "Unknown decision id."),
        (409, "Conflicts with an earlier request."),
        (422, "Invalid request (field, value, what is valid)."),
        (503, "The state folder cannot be written; the request was not applied."),
    )
}

_ENDPOINTS = (
    "endpoints: POST /position, POST /approach, POST /outcome, POST /abandon, GET /status, "
    "GET /healthz, GET /surface, GET /, GET /openapi.json"
)

_BODIES: dict[str, type[_Request]] = {
    "/position": PositionRequest,
    "/approach": ApproachRequest,
    "/outcome": OutcomeRequest,
    "/abandon": AbandonRequest,
}


# -- the app -----------------------------------------------------------------------------------
def create_app(learner: Learner) -> fastapi.FastAPI:
    """A FastAPI app serving ``learner`` (which the caller opened, and closes).

    Args:
        learner: A writing learner (:meth:`Learner.open` or :meth:`Learner.create`).

    Returns:
        The app: the endpoints of this module's docstring, every call to the learner under one
        lock.
    """
    app = fastapi.FastAPI(
        title="engage robot",
        version=engage_version(),
        summary="Where to wait and how close to approach: a robot's online learner.",
        docs_url=None,
        redoc_url=None,
    )
    lock = threading.Lock()
    cache: dict[str, Any] = {}
    valid = _valid_values(learner)

    def locked(call: Callable[[], Any]) -> Any:
        with lock:
            return call()

    @app.post("/position", response_model=PositionAnswer, responses=_ERRORS)
    def position(body: PositionRequest) -> dict[str, Any]:
        """Where to wait now (Alg. 1, line 4)."""
        return locked(lambda: learner.position(body.day, body.time_h, request_id=body.request_id))

    @app.post("/approach", response_model=ApproachAnswer, responses=_ERRORS)
    def approach(body: ApproachRequest) -> dict[str, Any]:
        """How close to approach the person who is here (Alg. 1, line 6)."""
        return locked(
            lambda: learner.approach(
                body.day, body.time_h, position=body.position, request_id=body.request_id
            )
        )

    @app.post("/outcome", response_model=OutcomeAnswer, responses=_ERRORS)
    def outcome(body: OutcomeRequest) -> dict[str, Any]:
        """Learn from an approach's outcome (Alg. 1, line 8)."""
        return locked(lambda: learner.outcome(body.decision_id, body.success))

    @app.post("/abandon", response_model=AbandonAnswer, responses=_ERRORS)
    def abandon(body: AbandonRequest) -> dict[str, Any]:
        """The person left before an outcome: logged, not learned."""
        return locked(lambda: learner.abandon(body.decision_id))

    @app.get("/status", response_model=StatusAnswer)
    def status() -> dict[str, Any]:
        """Trials, pending decisions, days, model version, strategy."""
        return locked(learner.status)

    @app.get("/healthz", response_model=HealthAnswer)
    def healthz() -> dict[str, Any]:
        """Up, and how many events the learner has (changes whenever it does)."""
        return {"ok": True, "events": learner.core.seq}

    @app.get("/surface", response_model=SurfaceAnswer, responses={422: _ERRORS[422]})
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


def _error(
    status: int, message: str, field: str | None, headers: dict[str, str] | None = None
) -> JSONResponse:
    return JSONResponse({"error": message, "field": field}, status_code=status, headers=headers)


def _valid_values(learner: Learner) -> dict[str, str]:
    """What each field accepts, in words, for the messages of invalid requests."""
    scenario = learner.core.scenario
    return {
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
    model = _BODIES.get(path)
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


def serve(folder: str | Path, host: str = "127.0.0.1", port: int = 8000) -> None:
    """Serve the learner of ``folder`` over HTTP until SIGTERM or SIGINT (``engage serve``).

    The folder is locked for as long as the service runs (holder ``engage serve on
    HOST:PORT``); on SIGTERM or SIGINT the requests in flight are answered, the learner is
    closed and the function returns.

    Args:
        folder: A robot state folder (``engage robot init``).
        host: The address to listen on (default: this machine only).
        port: The port (0: any free port; the one chosen is printed).

    Raises:
        StateError: The folder is missing, damaged, or in use by another process (a second
            server); nothing is changed.
        ConfigError: The address cannot be listened on (a port in use).
    """
    folder = Path(folder)
    sock = _listen(host, port)
    try:
        bound = sock.getsockname()[1]
        learner = Learner.open(folder, holder=f"engage serve on {host}:{bound}")
    except BaseException:
        sock.close()
        raise
    try:
        config = uvicorn.Config(
            create_app(learner),
            host=host,
            port=bound,
            log_level="warning",
            access_log=False,
            timeout_graceful_shutdown=10,
        )
        server = _Server(config)
        info = learner.status()
        print(
            f"engage serve: {folder} ({info['strategy']}, {info['events']} events) on "
            f"http://{host}:{bound}/ -- SIGINT or SIGTERM stops it",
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
