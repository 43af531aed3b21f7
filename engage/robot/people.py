"""Simulated people for a robot's learner: the simulator's arrivals and outcomes, one at a time.

:class:`SimulatedPeople` draws each day's people from the world stream of replicate 0 (the same
stream ``engage simulate`` uses, :func:`engage.runs.simulation.day_arrivals`) and plays them against
anything that answers like a robot's learner -- a :class:`~engage.robot.learner.Learner`, or
:class:`~engage.robot.client.RobotClient` talking to ``engage serve``: at the first arrival of a
decision interval it asks for a position (at the interval's start, as Algorithm 1 does), then
asks how close to approach, draws the outcome from the scenario's true probability and reports
it. Driven this way, a learner reproduces ``engage simulate --replicates 1`` trial for trial.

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

from collections.abc import Callable, Iterable
from typing import Any, Protocol

import numpy as np

from engage.runs.simulation import SimulationConfig, day_arrivals, replicate_generators
from engage.world.scenario import Scenario

__all__ = ["Robot", "SimulatedPeople"]


class Robot(Protocol):
    """What :class:`SimulatedPeople` talks to: a learner, or a client of its HTTP service."""

    def position(self, day: int, time_h: float, request_id: str | None = None) -> dict[str, Any]:
        """Where to wait now."""

    def approach(
        self, day: int, time_h: float, position: int | None = None, request_id: str | None = None
    ) -> dict[str, Any]:
        """How close to approach the person who is here."""

    def outcome(self, decision_id: str, success: bool) -> dict[str, Any]:
        """Learn from an approach's outcome."""


class SimulatedPeople:
    """The people of a scenario, day by day, drawn as the simulator draws replicate 0's.

    Args:
        scenario: The world (its arrivals and its true success probability).
        seed: The simulator's root seed.
        config: Time step and decision interval (``n_days``, ``n_replicates`` are not used).

    Attributes:
        n_approached: Approaches made so far.
        n_engaged: Of them, successes.
    """

    def __init__(
        self, scenario: Scenario, seed: int = 0, config: SimulationConfig | None = None
    ) -> None:
        self.scenario = scenario
        self.config = config or SimulationConfig(seed=seed)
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
            people = day_arrivals(self.scenario, self.config, self.world)
            for k in range(people.step.size):
                key = f"d{day}-k{k}"
                if people.new_decision[k]:
                    answer = robot.position(
                        day, float(people.decision_time_h[k]), request_id=f"{key}-position"
                    )
                    if on_answer is not None:
                        on_answer("position", answer)
                time_h = float(people.time_h[k])
                answer = robot.approach(day, time_h, request_id=f"{key}-approach")
                if on_answer is not None:
                    on_answer("approach", answer)
                p = self.scenario.probability(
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
