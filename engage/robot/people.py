"""Simulated people for a robot's learner: the simulator's arrivals and outcomes, one at a time.

:class:`SimulatedPeople` draws each day's people from the world stream of replicate 0 (the same
stream ``engage simulate`` uses, :func:`engage.runs.simulation.day_arrivals`) and plays them against
anything that answers like a robot's learner -- a :class:`~engage.robot.learner.Learner`, or
:class:`~engage.robot.client.RobotClient` talking to ``engage serve``: at the first arrival of a
decision interval it asks for a position (at the interval's start, as Algorithm 1 does), then
asks how close to approach, draws the outcome from the scenario's true probability and reports
it. Driven this way, a learner reproduces ``engage simulate --replicates 1`` trial for trial.

On a clock. Given a ``start`` date, the people speak clock time, as a robot on a real site
does: every request carries ``at``, the local time stamp (with its UTC offset, in the world's
time zone) of day ``d``'s time ``t`` -- the date ``start + d - 1`` at clock hour ``t`` -- and,
with ``close_days``, each day ends with ``close_day``. The robot then makes the simulator's
decisions up to the rounding of a time to the microsecond of its stamp (tested).

Asking at every interval. The simulator decides a position only at the first arrival of a
decision interval (timed at the interval's start): an interval nobody comes in needs no
decision, and the outcomes are those of deciding at every interval. A robot's hours at each
position -- the exposure behind its arrival rate by position (:mod:`engage.robot.traffic`) --
are not: a position chosen only when somebody came is credited with busy intervals only, and
looks busier than it is. With ``every_interval`` the people's robot asks where to wait at the
start of every decision interval of the day, as a real robot does, whether or not anyone
comes (then its decisions are no longer the simulator's: it draws more of them). Use it with a
decision interval of minutes (``SimulationConfig(position_interval_minutes=15)``), not the
30-second step.

Example:
    >>> import tempfile, pathlib
    >>> from engage.robot import Learner
    >>> from engage.world.scenario_file import load_scenario
    >>> folder = pathlib.Path(tempfile.mkdtemp()) / "robot"
    >>> people = SimulatedPeople(load_scenario("paper"), seed=3)
    >>> with Learner.create(folder, "random", seed=3) as robot:
    ...     people.run(robot, days=range(1, 3))
    ...     trials = robot.status()["trials"]
    >>> trials == people.n_approached
    True
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable, Iterable
from typing import Any, Protocol

import numpy as np

from engage.runs.simulation import SimulationConfig, day_arrivals, replicate_generators
from engage.world.scenario import Scenario

__all__ = ["Robot", "SimulatedPeople", "clock_stamp"]


class Robot(Protocol):
    """What :class:`SimulatedPeople` talks to: a learner, or a client of its HTTP service."""

    def position(
        self,
        day: int | None = None,
        time_h: float | None = None,
        request_id: str | None = None,
        at: str | None = None,
    ) -> dict[str, Any]:
        """Where to wait now."""

    def approach(
        self,
        day: int | None = None,
        time_h: float | None = None,
        position: int | None = None,
        request_id: str | None = None,
        at: str | None = None,
    ) -> dict[str, Any]:
        """How close to approach the person who is here."""

    def outcome(self, decision_id: str, success: bool) -> dict[str, Any]:
        """Learn from an approach's outcome."""

    def close_day(self, day: int | None = None, at: str | None = None) -> dict[str, Any]:
        """The site has closed."""


def clock_stamp(start: dt.date, day: int, time_h: float, zone: dt.tzinfo) -> str:
    """The local ISO 8601 stamp (with its UTC offset) of ``day``'s clock hour ``time_h``.

    Day 1 is ``start``; the time is rounded to the microsecond.

    Example:
        >>> from zoneinfo import ZoneInfo
        >>> clock_stamp(dt.date(2027, 3, 27), 2, 10.25, ZoneInfo("Europe/London"))
        '2027-03-28T10:15:00+01:00'
    """
    midnight = dt.datetime.combine(start + dt.timedelta(days=day - 1), dt.time())
    wall = midnight + dt.timedelta(microseconds=round(time_h * 3.6e9))
    return wall.replace(tzinfo=zone).isoformat()


class SimulatedPeople:
    """The people of a scenario, day by day, drawn as the simulator draws replicate 0's.

    Args:
        scenario: The world (its arrivals and its true success probability).
        seed: The simulator's root seed.
        config: Time step and decision interval (``n_days``, ``n_replicates`` are not used).
        start: The local date of day 1: requests carry ``at`` (clock time in the world's zone)
            instead of ``day`` and ``time_h``.
        close_days: End each day with ``close_day`` (as a site's closing time does).
        every_interval: Ask where to wait at every decision interval's start, not only at the
            first arrival of one (see the module's docstring).

    Attributes:
        n_approached: Approaches made so far.
        n_engaged: Of them, successes.
    """

    def __init__(
        self,
        scenario: Scenario,
        seed: int = 0,
        config: SimulationConfig | None = None,
        start: dt.date | None = None,
        close_days: bool = False,
        every_interval: bool = False,
    ) -> None:
        self.scenario = scenario.require_truth("simulated people")
        self.config = config or SimulationConfig(seed=seed)
        self.start = start
        self.close_days = close_days
        self.every_interval = every_interval
        self.world, _ = replicate_generators(seed, "", 0)
        self.n_approached = 0
        self.n_engaged = 0
        self._next_day = 1

    def run(
        self,
        robot: Robot,
        days: Iterable[int],
        on_answer: Callable[[str, dict[str, Any]], None] | None = None,
    ) -> None:
        """Play the people of ``days`` (consecutive, from the next unplayed day) against ``robot``.

        Args:
            robot: The learner or client.
            days: Days to play, e.g. ``range(1, 8)``; each must be the next day in turn, since the
                world stream is drawn day after day.
            on_answer: Called with ``(kind, answer)`` after each request.
        """
        for day in days:
            if day != self._next_day:
                raise ValueError(f"day = {day}: the next day to play is {self._next_day}")
            self._next_day += 1
            people = day_arrivals(self.scenario.on_day(day), self.config, self.world)
            starts = self._interval_starts(people)
            for step, on_arrival in starts.items():
                if not on_arrival:  # every_interval: where to wait, at the interval's start
                    self._ask(robot, day, step, on_answer)
                for k in np.flatnonzero(people.decision_step == step):
                    self._person(robot, day, people, int(k), on_answer)
            if self.close_days:
                closed = robot.close_day(day=day)  # day numbers are the clock's too
                if on_answer is not None:
                    on_answer("close_day", closed)

    def _interval_starts(self, people: Any) -> dict[int, bool]:
        """The decision steps to play, in order; ``True``: its first person asks the position."""
        lazy = {int(s): True for s in np.unique(people.decision_step)}
        if not self.every_interval:
            return lazy
        t0, t1 = self.scenario.time_bounds_h
        step_h = self.config.step_minutes / 60.0
        n = int(np.ceil((t1 - t0) / step_h - 1e-9))
        every = {s: False for s in range(0, n, self.config.steps_per_decision)}
        return dict(sorted((every | {s: False for s in lazy}).items()))

    def _ask(
        self,
        robot: Robot,
        day: int,
        step: int,
        on_answer: Callable[[str, dict[str, Any]], None] | None,
    ) -> None:
        time_h = self.scenario.time_bounds_h[0] + step * self.config.step_minutes / 60.0
        answer = robot.position(**self._when(day, time_h), request_id=f"d{day}-s{step}-position")
        if on_answer is not None:
            on_answer("position", answer)

    def _person(
        self,
        robot: Robot,
        day: int,
        people: Any,
        k: int,
        on_answer: Callable[[str, dict[str, Any]], None] | None,
    ) -> None:
        """Person ``k`` of the day: a position first if it opens its interval, then an approach."""
        key = f"d{day}-k{k}"
        if people.new_decision[k] and not self.every_interval:
            when = self._when(day, float(people.decision_time_h[k]))
            answer = robot.position(**when, request_id=f"{key}-position")
            if on_answer is not None:
                on_answer("position", answer)
        time_h = float(people.time_h[k])
        answer = robot.approach(**self._when(day, time_h), request_id=f"{key}-approach")
        if on_answer is not None:
            on_answer("approach", answer)
        p = self.scenario.on_day(day).probability(
            np.array([answer["position"] - 1]),
            np.array([time_h]),
            np.array([answer["distance_m"]]),
        )
        success = bool(people.outcome_u[k] < p[0])
        result = robot.outcome(answer["decision_id"], success)
        if on_answer is not None:
            on_answer("outcome", result)
        self.n_approached += 1
        self.n_engaged += int(success)

    def _when(self, day: int, time_h: float) -> dict[str, Any]:
        """A request's time: ``at`` on a clock, else ``day`` and ``time_h``."""
        if self.start is None:
            return {"day": day, "time_h": time_h}
        return {"at": clock_stamp(self.start, day, time_h, self.scenario.zone)}
