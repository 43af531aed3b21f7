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
from typing import Any

import numpy as np

from engage.runs.simulation import replicate_generators
from engage.strategies.base import Strategy
from engage.strategies.registry import strategy_from_label
from engage.system.errors import RequestError
from engage.system.jsonio import json_float
from engage.system.threads import one_torch_thread
from engage.system.validation import Integer, check
from engage.world.scenario import Scenario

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

    def __init__(self, strategy: str, scenario: Scenario, seed: int) -> None:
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

    # -- persistence (engage.robot.codec) ---------------------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        """Attributes, with the random generator as its (JSON-able) bit-generator state."""
        state = dict(vars(self))
        state["rng"] = self.rng.bit_generator.state
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Restore the attributes and the random generator."""
        rng_state = state.pop("rng")
        self.__dict__.update(state)
        bit_generator = getattr(np.random, rng_state["bit_generator"])()
        bit_generator.state = rng_state
        self.rng = np.random.Generator(bit_generator)

    # -- requests --------------------------------------------------------------------------
    def apply(self, kind: str, request: dict[str, Any]) -> dict[str, Any]:
        """Answer one request, changing the state only if it is valid.

        Args:
            kind: ``"position"``, ``"approach"``, ``"outcome"`` or ``"abandon"``.
            request: The request's fields (see :class:`~engage.robot.learner.Learner`).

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
            "outcome": self._outcome,
            "abandon": self._abandon,
        }
        if kind not in handlers:
            raise RequestError(f"unknown request {kind!r}; valid: {', '.join(handlers)}")
        with one_torch_thread():  # results depend on the thread count: replays must match
            answer = handlers[kind](request)
        if not answer["repeat"]:
            self.seq += 1
        return answer

    def _position(self, request: dict[str, Any]) -> dict[str, Any]:
        _fields(request, "position", required=("day", "time_h"), optional=("request_id",))
        repeat = self._repeat(request, "position")
        if repeat is not None:
            return repeat
        day, time_h = self._day(request), self._time(request)
        self._start_day(day)
        answer = self._decide_position(day, time_h)
        return self._remember(request, answer)

    def _approach(self, request: dict[str, Any]) -> dict[str, Any]:
        _fields(
            request, "approach", required=("day", "time_h"), optional=("position", "request_id")
        )
        repeat = self._repeat(request, "approach")
        if repeat is not None:
            return repeat
        day, time_h = self._day(request), self._time(request)
        given = self._given_position(request)
        self._start_day(day)
        current = self.current_position
        if given is None and current is None:
            current = self._decide_position(day, time_h)
        if given is not None and (current is None or current["position"] != given):
            position, prob, branch, from_id = given, 1.0, OVERRIDE_BRANCH, None
        else:
            assert current is not None
            position, prob = current["position"], current["probability"]
            branch, from_id = current["branch"], current["decision_id"]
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
        return self._remember(request, _approach_answer(decision_id, record))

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
        return position_answer(self.current_position)

    def _row_for_distance(self) -> np.ndarray:
        if not (self.row_fresh and self.row is not None):
            self.row = self.rng.random(self.strategy.n_uniforms)
        self.row_fresh = False
        return self.row[None, :]

    def _start_day(self, day: int) -> None:
        if self.day == day:
            return
        if self.day is not None:
            for finished in range(self.day, day):
                self.strategy.end_day(finished)
                self.end_days.append(finished)
                self.model_version += 1
        else:
            self.first_day = day
        self.day = day
        self.current_position = None
        self._forget_before(day)

    def _forget_before(self, day: int) -> None:
        """Drop what a new day no longer needs, so memory and snapshots grow with trials only.

        Position decisions of earlier days (outcomes refer to approaches) and request ids older
        than yesterday (a retry comes within seconds, not days) are forgotten.
        """
        old = [d for d, r in self.decisions.items() if r["kind"] == "position" and r["day"] < day]
        for decision_id in old:
            del self.decisions[decision_id]
        stale = [k for k, r in self.requests.items() if r["request"]["day"] < day - 1]
        for request_id in stale:
            del self.requests[request_id]

    def _day(self, request: dict[str, Any]) -> int:
        day = check("day", request["day"], DAY, error=RequestError, field="day")
        if self.day is not None and day < self.day:
            raise RequestError(
                f"day = {day}: goes backwards (the last request was on day {self.day})",
                field="day",
            )
        return day

    def _time(self, request: dict[str, Any]) -> float:
        return self.scenario.check_time(request["time_h"], error=RequestError, field="time_h")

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

    def _remember(self, request: dict[str, Any], answer: dict[str, Any]) -> dict[str, Any]:
        request_id = request.get("request_id")
        if request_id is not None:
            kind = "position" if answer["decision_id"].startswith("pos-") else "approach"
            self.requests[request_id] = {"kind": kind, "request": dict(request), "answer": answer}
        return {**answer, "repeat": False}

    # -- views -----------------------------------------------------------------------------
    def pending(self) -> list[str]:
        """Ids of the approaches still waiting for an outcome or an abandonment."""
        return [d for d in self.approach_order if self.decisions[d]["status"] == "pending"]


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
