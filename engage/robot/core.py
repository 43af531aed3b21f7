"""The robot's decision machine: a strategy answering one request at a time, with no I/O.

:class:`RobotCore` is what :class:`~engage.robot.learner.Learner` persists: it turns requests --
``position``, ``approach``, ``outcome``, ``abandon`` -- into answers, using the same strategy
objects, in the same order of calls, as the simulator's Algorithm 1 with one replicate
(:func:`engage.runs.simulation.simulate`). It never reads a clock or a file, so applying the same
requests to a fresh core gives the same answers and the same model, bit for bit: recovery after a
crash is a replay of the event log.

Randomness. The strategy consumes rows of ``n_uniforms`` uniforms from the strategy stream of
replicate 0 (:func:`engage.runs.simulation.replicate_generators`), as the simulator does: a position
decision draws a new row; an approach uses the row of the position decision just made if no
distance has used it yet (the simulator's first arrival of a decision interval), and draws a new
row otherwise. Driven with the simulator's arrivals, the robot therefore makes the simulator's
decisions (tested).

Days. The first request of a new day runs the strategy's end-of-day work (the daily refits of
the ``fitted`` preset) for every day from the previous request's day up to the day before,
as the simulator calls ``end_day`` after every day. Days never go backwards.

Propensities. Every position decision carries the probability with which the policy chose it and
its branch; every approach the density of its distance (``inf`` for a deterministic choice; NaN
where no closed form exists, Thompson sampling). A position given by the operator that differs
from the suggestion is logged with branch ``"override"`` and probability 1 (the operator's
choice, not the policy's).
"""

from __future__ import annotations

import math
from datetime import date, datetime
from typing import Any

import numpy as np

from engage.robot.local_time import clock_hour, day_number, opening_hours, read_at
from engage.runs.simulation import replicate_generators
from engage.strategies.base import Strategy
from engage.strategies.registry import strategy_from_label
from engage.system.errors import RequestError
from engage.system.jsonio import json_float
from engage.system.threads import one_torch_thread
from engage.system.validation import Integer, check, show
from engage.world.scenario import Place

__all__ = ["DAY", "OVERRIDE_BRANCH", "RobotCore", "position_answer"]

#: ``position_branch`` of an approach at a position the operator chose instead of the suggestion.
OVERRIDE_BRANCH = "override"
#: Longest accepted ``request_id``.
MAX_REQUEST_ID = 200
#: What a request's ``day`` takes: days count from 1.
DAY = Integer(1)


class RobotCore:
    """One robot's strategy, random stream and decisions; answers requests deterministically.

    Args:
        strategy: A study label (``"paper-mixed"``, ``"ucb:preset=fitted"``, ...).
        scenario: The world: its positions and its time and distance domain.
        seed: The root seed; the strategy stream is replicate 0's of ``engage simulate``.

    Example:
        >>> from engage.world.scenario_file import load_scenario
        >>> core = RobotCore("random", load_scenario("paper"), seed=0)
        >>> p = core.apply("position", {"day": 1, "time_h": 9.0})
        >>> a = core.apply("approach", {"day": 1, "time_h": 9.1})
        >>> a["position"] == p["position"], a["position_decision_id"] == p["decision_id"]
        (True, True)
        >>> core.apply("outcome", {"decision_id": a["decision_id"], "success": True})["learned"]
        True
    """

    def __init__(self, strategy: str, scenario: Place, seed: int) -> None:
        self.label = strategy
        self.scenario = scenario
        self.seed = seed
        self.strategy: Strategy = strategy_from_label(strategy)
        self.strategy.start(scenario, 1)
        self.rng = replicate_generators(seed, self.strategy.name, 0)[1]
        self.row: np.ndarray | None = None
        self.row_fresh = False
        self.seq = 0
        self.day: int | None = None
        self.first_day: int | None = None
        self.end_days: list[int] = []
        self.current_position: dict[str, Any] | None = None
        self.decisions: dict[str, dict[str, Any]] = {}
        self.approach_order: list[str] = []
        self.requests: dict[str, dict[str, Any]] = {}
        self.n_position_decisions = 0
        self.n_learned = 0
        self.n_successes = 0
        self.model_version = 0
        self._logged: dict[str, Any] | None = None  # a replayed answer, during its request only
        self.clock: bool | None = None  # True: requests by ``at``; False: by day and time_h
        self.first_date: str | None = None  # the local date of day 1 (requests by ``at``)
        self.ended_through: int | None = None  # the last day whose end-of-day work ran
        self.closed: list[int] = []  # days closed by a close_day request
        self.arrivals: list[list[Any]] = []  # [day, time_h, position (0: unknown), approached]
        self.visits: list[list[Any]] = []  # [day, time_h, position]: where the robot waited
        self.watched: list[list[Any]] = []  # [day, first_h, last_h]: the requests' times a day

    # -- persistence (engage.robot.codec) ---------------------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        """Attributes, with the random generator as its (JSON-able) bit-generator state."""
        state = dict(vars(self))
        state["rng"] = self.rng.bit_generator.state
        state.pop("_logged", None)  # a replay's look at the log, not the learner's state
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Restore the attributes and the random generator."""
        rng_state = state.pop("rng")
        self.__dict__.update(state)
        self._logged = None
        bit_generator = getattr(np.random, rng_state["bit_generator"])()
        bit_generator.state = rng_state
        self.rng = np.random.Generator(bit_generator)

    # -- requests --------------------------------------------------------------------------
    def apply(
        self, kind: str, request: dict[str, Any], logged: dict[str, Any] | None = None
    ) -> dict[str, Any]:
        """Answer one request, changing the state only if it is valid.

        Args:
            kind: ``"position"``, ``"approach"``, ``"arrival"``, ``"close_day"``, ``"outcome"``
                or ``"abandon"``.
            request: The request's fields (see :class:`~engage.robot.learner.Learner`).
            logged: When replaying a request by ``at``: the answer the log holds for it, whose
                ``day``, ``time_h`` and ``at`` are used instead of reading the stamp again (so
                a replay never depends on the time-zone database of the day).

        Returns:
            The answer (JSON-compatible). A repeated ``request_id``, a repeated outcome or
            abandonment returns the earlier answer and changes nothing; its ``"repeat"`` is true.

        Raises:
            RequestError: A missing, unknown or invalid field, an unknown decision id, a
                conflicting repeat, a day that goes backwards; nothing is changed.
        """
        handlers = {
            "position": self._position,
            "approach": self._approach,
            "arrival": self._arrival,
            "close_day": self._close_day,
            "outcome": self._outcome,
            "abandon": self._abandon,
        }
        if kind not in handlers:
            raise RequestError(f"unknown request {kind!r}; valid: {', '.join(handlers)}")
        self._logged = logged
        try:
            with one_torch_thread():  # results depend on the thread count: replays must match
                answer = handlers[kind](request)
        finally:
            self._logged = None  # never part of the state: a live learner has none
        if not answer["repeat"]:
            self.seq += 1
        return answer

    def _position(self, request: dict[str, Any]) -> dict[str, Any]:
        _timed_fields(request, "position", optional=("request_id",))
        repeat = self._repeat(request, "position")
        if repeat is not None:
            return repeat
        when = self._when(request)
        self._start_day(when)
        answer = when.stamp(self._decide_position(when.day, when.time_h))
        return self._remember(request, answer, "position")

    def _approach(self, request: dict[str, Any]) -> dict[str, Any]:
        _timed_fields(request, "approach", optional=("position", "request_id"))
        repeat = self._repeat(request, "approach")
        if repeat is not None:
            return repeat
        when = self._when(request)
        day, time_h = when.day, when.time_h
        given = self._given_position(request)
        self._start_day(when)
        current = self.current_position
        if given is None and current is None:
            current = self._decide_position(day, time_h)
        if given is not None and (current is None or current["position"] != given):
            position, prob, branch, from_id = given, 1.0, OVERRIDE_BRANCH, None
        else:
            assert current is not None
            position, prob = current["position"], current["probability"]
            branch, from_id = current["branch"], current["decision_id"]
        self._visit(day, time_h, position)
        u = self._row_for_distance()
        distance = self.strategy.choose_distance(np.array([position - 1]), np.array([time_h]), u)
        decision_id = f"app-{self.seq + 1:06d}"
        record = {
            "kind": "approach",
            "day": day,
            "time_h": time_h,
            "position": position,
            "distance_m": float(distance.value[0]),
            "density": float(distance.probability[0]),
            "branch": str(distance.branch[0]),
            "position_prob": float(prob) if prob is not None else math.nan,
            "position_branch": branch,
            "position_decision_id": from_id,
            "status": "pending",
        }
        self.decisions[decision_id] = record
        self.approach_order.append(decision_id)
        self.arrivals.append([day, time_h, position, 1])
        return self._remember(
            request, when.stamp(_approach_answer(decision_id, record)), "approach"
        )

    def _arrival(self, request: dict[str, Any]) -> dict[str, Any]:
        """A person seen but not approached (the robot was busy): an arrival, not a trial."""
        _timed_fields(request, "arrival", optional=("position", "request_id"))
        repeat = self._repeat(request, "arrival")
        if repeat is not None:
            return repeat
        when = self._when(request)
        given = self._given_position(request)
        self._start_day(when)
        current = self.current_position
        position = given if given is not None else (current["position"] if current else 0)
        if position:
            self._visit(when.day, when.time_h, position)
        self.arrivals.append([when.day, when.time_h, position, 0])
        answer = {
            "arrival": len(self.arrivals),
            "day": when.day,
            "time_h": when.time_h,
            "position": position or None,
        }
        return self._remember(request, when.stamp(answer), "arrival")

    def _close_day(self, request: dict[str, Any]) -> dict[str, Any]:
        """The site has closed: run the day's end-of-day work now (refits), not next morning."""
        if not isinstance(request, dict) or ("day" in request) == ("at" in request):
            raise RequestError(
                "close_day: give the day to close, either day (from 1) or at (a time stamp of "
                "that local date)",
                field="day",
            )
        _fields(request, "close_day", required=(), optional=("day", "at"))
        when: _When | None = None
        if "at" in request:
            when = self._clock_reading(request, check_hours=False)
            day = when.day
        else:
            day = check("day", request["day"], DAY, error=RequestError, field="day")

        def answer(days_ended: list[int], repeat: bool) -> dict[str, Any]:
            plain = {"day": day, "closed": True, "days_ended": days_ended}
            return {**(when.stamp(plain) if when else plain), "repeat": repeat}

        if day in self.closed or (self.ended_through is not None and day <= self.ended_through):
            return answer([], True)
        if self.day is None or day < self.day:
            raise RequestError(
                f"day = {day}: "
                + (
                    "no request has been made yet"
                    if self.day is None
                    else f"before the robot's day {self.day}"
                )
                + "; close the day the robot is on, or a later one",
                field="day",
            )
        before = len(self.end_days)
        self._end_days_through(day)
        self.closed.append(day)
        self.current_position = None
        return answer(self.end_days[before:], False)

    def _outcome(self, request: dict[str, Any]) -> dict[str, Any]:
        _fields(request, "outcome", required=("decision_id", "success"))
        success = request["success"]
        if not (isinstance(success, bool) or (type(success) is int and success in (0, 1))):
            raise RequestError(
                f"success = {success!r}: must be true/false (or 1/0)", field="success"
            )
        success = bool(success)
        decision_id, record = self._approach_record(request)
        status = "success" if success else "failure"
        if record["status"] == status:
            return {
                "decision_id": decision_id,
                "success": success,
                "learned": False,
                "repeat": True,
            }
        if record["status"] != "pending":
            was = "abandoned" if record["status"] == "abandoned" else f"success = {not success}"
            raise RequestError(
                f"decision_id = {decision_id!r}: already answered ({was}); an outcome cannot "
                "change",
                field="decision_id",
                status=409,
            )
        self.strategy.observe(
            np.array([record["position"] - 1]),
            np.array([record["time_h"]]),
            np.array([record["distance_m"]]),
            np.array([success]),
            np.array([True]),
        )
        record["status"] = status
        self.n_learned += 1
        self.n_successes += int(success)
        self.model_version += 1
        return {"decision_id": decision_id, "success": success, "learned": True, "repeat": False}

    def _abandon(self, request: dict[str, Any]) -> dict[str, Any]:
        _fields(request, "abandon", required=("decision_id",))
        decision_id, record = self._approach_record(request)
        if record["status"] == "abandoned":
            return {"decision_id": decision_id, "abandoned": True, "repeat": True}
        if record["status"] != "pending":
            raise RequestError(
                f"decision_id = {decision_id!r}: already has an outcome "
                f"({record['status']}); it cannot be abandoned",
                field="decision_id",
                status=409,
            )
        record["status"] = "abandoned"
        return {"decision_id": decision_id, "abandoned": True, "repeat": False}

    # -- helpers ---------------------------------------------------------------------------
    def _decide_position(self, day: int, time_h: float) -> dict[str, Any]:
        self.row = self.rng.random(self.strategy.n_uniforms)
        self.row_fresh = True
        decision = self.strategy.choose_position(np.array([time_h]), self.row[None, :])
        decision_id = f"pos-{self.seq + 1:06d}"
        self.current_position = {
            "kind": "position",
            "decision_id": decision_id,
            "day": day,
            "time_h": time_h,
            "position": int(decision.value[0]) + 1,
            "probability": float(decision.probability[0]),
            "branch": str(decision.branch[0]),
        }
        self.decisions[decision_id] = self.current_position
        self.n_position_decisions += 1
        self._visit(day, time_h, self.current_position["position"])
        return position_answer(self.current_position)

    def _row_for_distance(self) -> np.ndarray:
        if not (self.row_fresh and self.row is not None):
            self.row = self.rng.random(self.strategy.n_uniforms)
        self.row_fresh = False
        return self.row[None, :]

    def _start_day(self, when: _When) -> None:
        """Commit a valid request's time: the clock's anchor, and a new day's start."""
        self.clock = when.clock
        if when.first_date is not None and self.first_date is None:
            self.first_date = when.first_date
        day = when.day
        self._watch(day, when.time_h)
        if self.day == day:
            return
        if self.day is not None:
            self._end_days_through(day - 1)
        else:
            self.first_day = day
        self.day = day
        self.current_position = None
        self._forget_before(day)

    def _end_days_through(self, last: int) -> None:
        """The end-of-day work (``Strategy.end_day``) of every day up to ``last`` not yet ended.

        As the simulator calls ``end_day`` after every day, closed days included.
        """
        start = self.first_day if self.ended_through is None else self.ended_through + 1
        assert start is not None  # a day has started
        for finished in range(start, last + 1):
            self.strategy.end_day(finished)
            self.end_days.append(finished)
            self.model_version += 1
        if last >= start:
            self.ended_through = last

    def _watch(self, day: int, time_h: float) -> None:
        """Widen the day's watched span ``[first_h, last_h]`` to ``time_h``."""
        last = self.watched[-1] if self.watched else None
        if last is None or last[0] != day:
            self.watched.append([day, time_h, time_h])
        else:
            last[1], last[2] = min(last[1], time_h), max(last[2], time_h)

    def _visit(self, day: int, time_h: float, position: int) -> None:
        """Record where the robot waits from ``time_h`` on (only changes of place are kept)."""
        last = self.visits[-1] if self.visits else None
        if last is None or last[0] != day or last[2] != position:
            self.visits.append([day, time_h, position])

    def _forget_before(self, day: int) -> None:
        """Drop what a new day no longer needs, so memory and snapshots grow with trials only.

        Position decisions of earlier days (outcomes refer to approaches) and request ids older
        than yesterday (a retry comes within seconds, not days) are forgotten.
        """
        old = [d for d, r in self.decisions.items() if r["kind"] == "position" and r["day"] < day]
        for decision_id in old:
            del self.decisions[decision_id]
        stale = [k for k, r in self.requests.items() if r["day"] < day - 1]
        for request_id in stale:
            del self.requests[request_id]

    def _when(self, request: dict[str, Any]) -> _When:
        """The request's day and time of day, from ``day`` and ``time_h`` or from ``at``.

        Nothing is changed here: :meth:`_start_day` commits it once the request is valid.

        Raises:
            RequestError: Both forms or neither, a robot that switches forms, a time outside
                the day (the opening hours), a day that goes backwards, a closed day.
        """
        if "at" in request:
            when = self._clock_reading(request, check_hours=True)
        else:
            if self.clock:
                raise RequestError(
                    "day/time_h: this robot speaks clock time (its requests carry at); send at, "
                    "an ISO 8601 time stamp",
                    field="at",
                )
            day = check("day", request["day"], DAY, error=RequestError, field="day")
            time_h = self.scenario.check_time(request["time_h"], error=RequestError, field="time_h")
            when = _When(day, time_h, clock=False)
        if self.day is not None and when.day < self.day:
            if when.moment is not None:
                raise RequestError(
                    f"at = {show(request['at'])}: {when.moment:%Y-%m-%d} is day {when.day}, "
                    f"before the robot's day {self.day} (days never go backwards)",
                    field="at",
                )
            raise RequestError(
                f"day = {when.day}: goes backwards (the last request was on day {self.day})",
                field="day",
            )
        if when.day in self.closed:
            field, value = ("at", request["at"]) if when.moment is not None else ("day", when.day)
            raise RequestError(
                f"{field} = {show(value)}: day {when.day} was closed (close_day); the next "
                "request must be on a later day",
                field=field,
                status=409,
            )
        return when

    def _clock_reading(self, request: dict[str, Any], check_hours: bool) -> _When:
        """``at`` read in the site's zone: the day (day 1: the first request's date), the hour."""
        if self.clock is False:
            raise RequestError(
                "at: this robot's requests give day and time_h; send those (a robot speaks one "
                "of the two)",
                field="at",
            )
        logged = self._logged
        if logged is not None and "at" in logged:  # a replay: what the log says it mapped to
            moment = datetime.fromisoformat(logged["at"])
            day = int(logged["day"])
            time_h = float(logged.get("time_h", clock_hour(moment)))  # close_day: no time_h
            anchor = date.fromordinal(moment.date().toordinal() - day + 1).isoformat()
            return _When(day, time_h, True, moment, anchor)
        zone = self.scenario.zone
        moment = read_at(request["at"], zone)
        first = self.first_date or moment.date().isoformat()
        day = day_number(moment.date(), date.fromisoformat(first))
        time_h = clock_hour(moment)
        lo, hi = self.scenario.time_bounds_h
        if check_hours and not lo <= time_h <= hi:
            raise RequestError(
                f"at = {show(request['at'])}: {moment:%H:%M} local time ({zone.key}), outside "
                f"the opening hours {opening_hours((lo, hi))}",
                field="at",
            )
        if day < 1:
            raise RequestError(
                f"at = {show(request['at'])}: {moment:%Y-%m-%d} is before the robot's first day "
                f"({first})",
                field="at",
            )
        return _When(day, time_h, True, moment, first)

    def _given_position(self, request: dict[str, Any]) -> int | None:
        position = request.get("position")
        if position is None:
            return None
        return check(
            "position",
            position,
            Integer(1, self.scenario.n_positions),
            error=RequestError,
            why=" (positions are numbered from 1)",
            field="position",
        )

    def _approach_record(self, request: dict[str, Any]) -> tuple[str, dict[str, Any]]:
        decision_id = request["decision_id"]
        if not isinstance(decision_id, str):
            raise RequestError(
                f"decision_id = {decision_id!r}: must be a string such as 'app-000002'",
                field="decision_id",
            )
        record = self.decisions.get(decision_id)
        if record is None and decision_id.startswith("pos-"):
            record = {"kind": "position"}  # of an earlier day: forgotten, but a position still
        if record is None:
            known = (
                "no approach decided yet"
                if not self.approach_order
                else (f"approaches are {self.approach_order[0]} .. {self.approach_order[-1]}")
            )
            raise RequestError(
                f"decision_id = {decision_id!r}: unknown ({known})", field="decision_id", status=404
            )
        if record["kind"] != "approach":
            raise RequestError(
                f"decision_id = {decision_id!r}: a position decision; outcomes and abandonments "
                "belong to approach decisions",
                field="decision_id",
            )
        return decision_id, record

    def _repeat(self, request: dict[str, Any], kind: str) -> dict[str, Any] | None:
        request_id = request.get("request_id")
        if request_id is None:
            return None
        if not isinstance(request_id, str) or not 0 < len(request_id) <= MAX_REQUEST_ID:
            raise RequestError(
                f"request_id = {request_id!r}: must be a non-empty string of at most "
                f"{MAX_REQUEST_ID} characters",
                field="request_id",
            )
        earlier = self.requests.get(request_id)
        if earlier is None:
            return None
        if earlier["kind"] != kind or earlier["request"] != request:
            raise RequestError(
                f"request_id = {request_id!r}: already used for a different request "
                f"({earlier['kind']} {earlier['request']})",
                field="request_id",
                status=409,
            )
        return {**earlier["answer"], "repeat": True}

    def _remember(
        self, request: dict[str, Any], answer: dict[str, Any], kind: str
    ) -> dict[str, Any]:
        request_id = request.get("request_id")
        if request_id is not None:
            self.requests[request_id] = {
                "kind": kind,
                "request": dict(request),
                "answer": answer,
                "day": answer["day"],
            }
        return {**answer, "repeat": False}

    # -- views -----------------------------------------------------------------------------
    def pending(self) -> list[str]:
        """Ids of the approaches still waiting for an outcome or an abandonment."""
        return [d for d in self.approach_order if self.decisions[d]["status"] == "pending"]


class _When:
    """A request's day and time of day, and the clock stamp it was read from (if any)."""

    def __init__(
        self,
        day: int,
        time_h: float,
        clock: bool,
        moment: datetime | None = None,
        first_date: str | None = None,
    ) -> None:
        self.day, self.time_h, self.clock = day, time_h, clock
        self.moment, self.first_date = moment, first_date

    def stamp(self, answer: dict[str, Any]) -> dict[str, Any]:
        """``answer`` with the local ``at`` it was read from (requests by day and time_h: as is)."""
        if self.moment is None:
            return answer
        return {**answer, "at": self.moment.isoformat()}


def position_answer(record: dict[str, Any]) -> dict[str, Any]:
    """The JSON answer of a position decision ``record`` (also what the operator page shows)."""
    return {
        "decision_id": record["decision_id"],
        "day": record["day"],
        "time_h": record["time_h"],
        "position": record["position"],
        "probability": json_float(record["probability"]),
        "branch": record["branch"],
    }


def _approach_answer(decision_id: str, record: dict[str, Any]) -> dict[str, Any]:
    return {
        "decision_id": decision_id,
        "day": record["day"],
        "time_h": record["time_h"],
        "position": record["position"],
        "distance_m": record["distance_m"],
        "density": json_float(record["density"]),
        "deterministic": math.isinf(record["density"]),
        "branch": record["branch"],
        "position_probability": json_float(record["position_prob"]),
        "position_branch": record["position_branch"],
        "position_decision_id": record["position_decision_id"],
    }


def _timed_fields(request: dict[str, Any], kind: str, optional: tuple[str, ...]) -> None:
    """A request timed by ``at`` or by ``day`` and ``time_h`` (not both, not neither)."""
    if isinstance(request, dict) and "at" in request:
        if "day" in request or "time_h" in request:
            raise RequestError(
                f"{kind}: give either at (a time stamp) or day and time_h, not both",
                field="at",
            )
        _fields(request, kind, required=("at",), optional=optional)
    else:
        _fields(request, kind, required=("day", "time_h"), optional=optional)


def _fields(
    request: dict[str, Any], kind: str, required: tuple[str, ...], optional: tuple[str, ...] = ()
) -> None:
    if not isinstance(request, dict):
        raise RequestError(f"a {kind} request must be a JSON object, not {request!r}")
    missing = [f for f in required if request.get(f) is None]
    if missing:
        raise RequestError(
            f"{kind}: missing field {missing[0]!r} (required: {', '.join(required)})",
            field=missing[0],
        )
    unknown = sorted(set(request) - set(required) - set(optional))
    if unknown:
        valid = ", ".join(required + optional)
        raise RequestError(
            f"{kind}: unknown field {unknown[0]!r} (valid: {valid})", field=unknown[0]
        )
