"""The JSON shapes of ``engage serve``: every request body and every answer, as pydantic models.

The models document the API (``GET /openapi.json``) and check what a request body may hold
before the learner sees it: strict JSON types (no coercion: ``"9"`` is not a time, ``true`` is
not a day) and no unknown field. What a value must be -- a time inside the opening hours, a day
that does not go backwards, ``at`` *or* ``day`` and ``time_h`` -- is the learner's to say
(:class:`~engage.robot.core.RobotCore`), in one message naming the field.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from engage.robot.core import MAX_REQUEST_ID

__all__ = [
    "BODIES",
    "ERRORS",
    "AbandonAnswer",
    "AbandonRequest",
    "ApproachAnswer",
    "ApproachRequest",
    "ArrivalAnswer",
    "ArrivalRequest",
    "ArrivalsAnswer",
    "CloseDayAnswer",
    "CloseDayRequest",
    "ErrorAnswer",
    "HealthAnswer",
    "OutcomeAnswer",
    "OutcomeRequest",
    "PositionAnswer",
    "PositionRequest",
    "StatusAnswer",
    "SurfaceAnswer",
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


_AT = Field(
    None,
    description="When, as an ISO 8601 time stamp: with an offset ('2027-03-28T10:15:00+01:00', "
    "'...Z'), or without one for the site's local time. Instead of day and time_h: the site's "
    "time zone gives the local date (the first request's date is day 1) and the clock hour.",
    examples=["2027-03-28T10:15:00+01:00"],
)
_DAY = Field(None, ge=1, description="The robot's day, from 1; never goes backwards (or: at).")
_TIME = Field(
    None,
    allow_inf_nan=False,
    description="Time of day in hours, inside the site's day (or: at).",
)


class _Timed(_Request):
    """A request timed by ``at`` or by ``day`` and ``time_h`` (one form, not both)."""

    at: str | None = _AT
    day: int | None = _DAY
    time_h: float | None = _TIME


class PositionRequest(_Timed):
    """``POST /position``: where should the robot wait now (Alg. 1, line 4)?"""

    request_id: str | None = _REQUEST_ID


class ApproachRequest(_Timed):
    """``POST /approach``: a person is here -- how close should the robot approach (line 6)?"""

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


class ArrivalRequest(_Timed):
    """``POST /arrival``: a person seen but not approached (the robot was busy): an arrival."""

    position: int | None = Field(
        None, ge=1, description="Where the robot was (from 1); default: where it was told to wait."
    )
    request_id: str | None = _REQUEST_ID


class CloseDayRequest(_Request):
    """``POST /close-day``: the site has closed; run the day's end-of-day work now."""

    day: int | None = Field(None, ge=1, description="The day to close (or: at).")
    at: str | None = Field(
        None,
        description="A time stamp of the local date to close (ISO 8601).",
        examples=["2027-03-28T22:05:00+01:00"],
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
    at: str | None = Field(
        None, description="The request's time stamp in the site's local time (requests by at)."
    )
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
    at: str | None = Field(None, description="The request's local time stamp (requests by at).")
    repeat: bool


class ArrivalAnswer(BaseModel):
    """An arrival, recorded (it counts towards the learned arrival rate, not the model)."""

    arrival: int = Field(description="How many arrivals the robot has recorded, this one too.")
    day: int
    time_h: float
    position: int | None = Field(description="Where the robot was (null: not known yet).")
    at: str | None = None
    repeat: bool


class CloseDayAnswer(BaseModel):
    """A day closed: its end-of-day work (refits) ran, and a snapshot was written."""

    day: int
    closed: bool
    days_ended: list[int] = Field(description="The days whose end-of-day work ran now.")
    at: str | None = Field(None, description="The request's local time stamp (requests by at).")
    repeat: bool = Field(description="true: the day was already closed (nothing ran).")


class ArrivalsAnswer(BaseModel):
    """The arrival rate learned from the robot's own people (:mod:`engage.robot.traffic`)."""

    n_arrivals: int = Field(description="People seen, approached or not.")
    n_approached: int
    n_days: int = Field(description="Days with hours watched.")
    exposure_hours: float = Field(description="Hours watched in all.")
    overall: dict[str, Any] | None = Field(
        description="The rate over all watched hours: bin centres, rate_per_hour (posterior "
        "median), band_low/band_high (95%), total_per_day {mean, low, high}, counts, exposure; "
        "null before any hour was watched."
    )
    by_position: dict[str, Any] = Field(description="Per position (from 1): its own estimate.")
    position_check: dict[str, Any] | None = Field(
        description="Whether the positions agree with one rate: p_value, agrees, "
        "ratio_to_common (null: fewer than two positions watched)."
    )
    unplaced: int
    unwatched: int
    by_day_type: dict[str, Any] = Field(description="weekday and weekend (clock time only).")
    day_type_check: dict[str, Any] | None
    notes: list[str] = Field(description="Why a part is missing.")
    as_of_event: int = Field(description="The event the estimate was made after.")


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


#: The error answers every writing endpoint documents.
ERRORS: dict[int | str, dict[str, Any]] = {
    status: {"model": ErrorAnswer, "description": text}
    for status, text in (
        (404, "Unknown decision id."),
        (409, "Conflicts with an earlier request."),
        (422, "Invalid request (field, value, what is valid)."),
        (503, "The state folder cannot be written; the request was not applied."),
    )
}


#: The request body of each writing endpoint.
BODIES: dict[str, type[_Request]] = {
    "/position": PositionRequest,
    "/approach": ApproachRequest,
    "/outcome": OutcomeRequest,
    "/abandon": AbandonRequest,
    "/arrival": ArrivalRequest,
    "/close-day": CloseDayRequest,
}
