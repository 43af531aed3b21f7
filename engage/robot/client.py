"""A Python client of ``engage serve``: the learner's API, over HTTP, surviving restarts.

:class:`RobotClient` has the methods of the robot protocol that
:class:`~engage.robot.people.SimulatedPeople` drives (``position``, ``approach``, ``outcome``),
plus ``abandon``, ``arrival``, ``close_day``, ``arrivals``, ``status``, ``healthz`` and
``surface``; each returns the server's JSON answer as a dict, the answer a
:class:`~engage.robot.learner.Learner` would give. Timed requests take ``day`` and ``time_h``, or
``at`` (an ISO 8601 time stamp, for a robot on a real site's clock). A ``token`` is sent as
``Authorization: Bearer <token>`` (a service beyond loopback requires one; a 401 raises
:class:`~engage.system.errors.RequestError` with status 401 at once, never retried).

Errors. A 4xx answer raises :class:`~engage.system.errors.RequestError` with the server's message,
field and status (422, 404, 409) -- the error a learner would raise. A server that cannot be
reached (refused or dropped connection, a timeout) or that answers 502/503/504 is retried with a
growing pause (50 ms doubling to 1 s) until ``retry_for_s`` seconds have passed, so a client
carries on across a server restart; then :class:`ServiceUnavailableError` is raised (or, for a 503,
:class:`~engage.system.errors.StateError` with the server's message). Any other answer (a 500)
raises :class:`ServiceError` at once.

Retrying is safe. A position or approach request always carries a ``request_id`` -- the
caller's, or one the client makes up (a UUID) -- and the server answers a repeated id with the
first answer, so a request whose answer was lost (the server killed after writing its event) is
not decided twice. Outcomes and abandonments are idempotent by their decision id.

Example:
    With ``engage serve robot-1 --port 8000`` running::

        with RobotClient("http://127.0.0.1:8000") as robot:
            where = robot.position(day=1, time_h=9.5)  # {"decision_id": "pos-...", ...}
            person = robot.approach(day=1, time_h=9.6)
            robot.outcome(person["decision_id"], success=True)  # {"learned": True, ...}

    or let simulated people drive it: ``SimulatedPeople(world, seed).run(robot, range(1, 8))``.
"""

from __future__ import annotations

import time
import uuid
from typing import Any

import httpx

from engage.system.errors import EngageError, RequestError, StateError

__all__ = ["RETRIED_STATUSES", "RobotClient", "ServiceError", "ServiceUnavailableError"]

#: Answers retried like a lost connection (a server restarting, a proxy without its upstream).
RETRIED_STATUSES = frozenset({502, 503, 504})
_FIRST_PAUSE_S = 0.05
_LONGEST_PAUSE_S = 1.0


class ServiceError(EngageError, RuntimeError):
    """``engage serve`` failed to answer a request (an internal error: HTTP 500)."""


class ServiceUnavailableError(ServiceError, ConnectionError):
    """``engage serve`` could not be reached (or kept failing) for the whole retry period."""


class RobotClient:
    """A client of ``engage serve`` at ``base_url``.

    Args:
        base_url: The server, e.g. ``"http://127.0.0.1:8000"``.
        timeout: Seconds to wait for one answer.
        retry_for_s: Seconds to keep retrying an unreachable or unavailable server
            (0: try once).
        longest_pause_s: The longest pause between two tries (they start at 50 ms and double).
        token: The service's token (``engage serve --token-file``), sent with every request.

    Use it as a context manager, or :meth:`close` it.
    """

    def __init__(
        self,
        base_url: str,
        timeout: float = 5.0,
        retry_for_s: float = 30.0,
        longest_pause_s: float = _LONGEST_PAUSE_S,
        token: str | None = None,
    ) -> None:
        self.base_url = base_url.rstrip("/")
        self.timeout = timeout
        self.retry_for_s = retry_for_s
        self.longest_pause_s = longest_pause_s
        headers = {"Authorization": f"Bearer {token}"} if token else None
        self._http = httpx.Client(base_url=self.base_url, timeout=timeout, headers=headers)

    # -- the robot protocol ----------------------------------------------------------------
    def position(
        self,
        day: int | None = None,
        time_h: float | None = None,
        request_id: str | None = None,
        at: str | None = None,
    ) -> dict[str, Any]:
        """Where to wait now (``POST /position``); see :meth:`Learner.position`.

        Raises:
            RequestError: The server refused the request (the message names the field).
            ServiceUnavailableError: No server answered within ``retry_for_s``.
        """
        body = _timed(at, day, time_h) | {"request_id": request_id or _new_id()}
        return self._call("POST", "/position", body)

    def approach(
        self,
        day: int | None = None,
        time_h: float | None = None,
        position: int | None = None,
        request_id: str | None = None,
        at: str | None = None,
    ) -> dict[str, Any]:
        """How close to approach (``POST /approach``); see :meth:`Learner.approach`.

        Raises:
            RequestError: The server refused the request.
            ServiceUnavailableError: No server answered within ``retry_for_s``.
        """
        body = _timed(at, day, time_h)
        if position is not None:
            body["position"] = position
        body["request_id"] = request_id or _new_id()
        return self._call("POST", "/approach", body)

    def arrival(
        self,
        day: int | None = None,
        time_h: float | None = None,
        at: str | None = None,
        position: int | None = None,
        request_id: str | None = None,
    ) -> dict[str, Any]:
        """A person seen but not approached (``POST /arrival``); see :meth:`Learner.arrival`."""
        body = _timed(at, day, time_h)
        if position is not None:
            body["position"] = position
        body["request_id"] = request_id or _new_id()
        return self._call("POST", "/arrival", body)

    def close_day(self, day: int | None = None, at: str | None = None) -> dict[str, Any]:
        """The site has closed (``POST /close-day``): the day's refits run now; again: a no-op."""
        body: dict[str, Any] = {"at": at} if at is not None else {"day": day}
        return self._call("POST", "/close-day", body)

    def outcome(self, decision_id: str, success: bool) -> dict[str, Any]:
        """Report an approach's outcome (``POST /outcome``); the same again is a no-op.

        Raises:
            RequestError: An unknown id (404), a changed or abandoned outcome (409).
            ServiceUnavailableError: No server answered within ``retry_for_s``.
        """
        return self._call("POST", "/outcome", {"decision_id": decision_id, "success": success})

    def abandon(self, decision_id: str) -> dict[str, Any]:
        """The person left before an outcome (``POST /abandon``).

        Raises:
            RequestError: An unknown id (404) or one with an outcome (409).
            ServiceUnavailableError: No server answered within ``retry_for_s``.
        """
        return self._call("POST", "/abandon", {"decision_id": decision_id})

    # -- views -----------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        """The learner's status (``GET /status``)."""
        return self._call("GET", "/status")

    def arrivals(self) -> dict[str, Any]:
        """The arrival rate the robot learned (``GET /arrivals``)."""
        return self._call("GET", "/arrivals")

    def healthz(self) -> dict[str, Any]:
        """``{"ok": true, "events": N}`` (``GET /healthz``)."""
        return self._call("GET", "/healthz")

    def surface(self, time_h: float | None = None) -> dict[str, Any]:
        """What the robot has learned (``GET /surface``): status, surface, policy, today.

        Args:
            time_h: Time of day of the surfaces (default: the last request's time).
        """
        params = None if time_h is None else {"time_h": time_h}
        return self._call("GET", "/surface", params=params)

    # -- plumbing --------------------------------------------------------------------------
    def _call(
        self,
        method: str,
        path: str,
        body: dict[str, Any] | None = None,
        params: dict[str, Any] | None = None,
    ) -> dict[str, Any]:
        deadline = time.monotonic() + self.retry_for_s
        pause = min(_FIRST_PAUSE_S, self.longest_pause_s)
        while True:
            try:
                answer = self._http.request(method, path, json=body, params=params)
            except httpx.TransportError as err:
                problem: str = f"{type(err).__name__}: {err}"
                unavailable: dict[str, Any] | None = None
            else:
                if answer.status_code not in RETRIED_STATUSES:
                    return _result(method, path, answer)
                unavailable = _json(answer)
                problem = f"HTTP {answer.status_code}: {unavailable.get('error', answer.text)}"
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            time.sleep(min(pause, remaining))  # the last try is at the deadline
            pause = min(2 * pause, self.longest_pause_s)
        where = f"{method} {self.base_url}{path}"
        if unavailable is not None and "error" in unavailable:
            retried = f"retried for {self.retry_for_s:g} s"
            raise StateError(f"{where}: {unavailable['error']} ({retried})")
        raise ServiceUnavailableError(
            f"{where}: no answer after retrying for {self.retry_for_s:g} s ({problem}); is "
            "`engage serve` running?"
        )

    def close(self) -> None:
        """Close the connection pool."""
        self._http.close()

    def __enter__(self) -> RobotClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _timed(at: str | None, day: int | None, time_h: float | None) -> dict[str, Any]:
    """A request's time: ``at``, or ``day`` and ``time_h`` (the server refuses a mixture)."""
    if at is not None:
        return {"at": at}
    return {"day": day, "time_h": time_h}


def _new_id() -> str:
    return f"client-{uuid.uuid4().hex}"


def _json(answer: httpx.Response) -> dict[str, Any]:
    try:
        data = answer.json()
    except ValueError:
        return {}
    return data if isinstance(data, dict) else {}


def _result(method: str, path: str, answer: httpx.Response) -> dict[str, Any]:
    data = _json(answer)
    if answer.is_success:
        return data
    message = data.get("error") or f"{method} {path}: HTTP {answer.status_code} {answer.text}"
    if 400 <= answer.status_code < 500:
        raise RequestError(message, field=data.get("field"), status=answer.status_code)
    raise ServiceError(f"{method} {path}: HTTP {answer.status_code}: {message}")
