"""The strategy interface: how a policy chooses a position and a distance, batched over replicates.

A strategy answers the two questions of Algorithm 1 -- ``choosePosition(t)`` (line 4) and
``chooseDistanceToApproach(p, t)`` (line 6) -- and learns from each outcome (line 8). Every call
works on a *batch* of ``B`` independent replicates at once (arrays with a leading replicate axis),
so that a 300-replicate study advances all robots together; a single run is the case ``B = 1``.

Strategies draw no random numbers themselves: the simulation loop hands each arrival a row of
uniform numbers ``u`` (``B x n_uniforms``) drawn from the replicate's own generator. Columns 0-1
are for the position decision, 2-3 for the distance decision, 4 onwards for anything else a
strategy needs (e.g. Thompson sampling). This keeps every run reproducible from its seed, and
independent of how replicates are batched.

Each decision is returned with the probability (position) or probability density (distance) with
which the strategy chose it, so logs can be used for off-policy evaluation, and with the branch
of the policy that produced it (e.g. ``"mean"``, ``"ci"``, ``"uniform"`` for the paper's Eq. 9).
A deterministic distance choice has a point-mass density, logged as ``inf``.

Example:
    >>> import numpy as np
    >>> from engage.world.scenario_file import load_scenario
    >>> from engage.strategies import RandomStrategy
    >>> strategy = RandomStrategy()
    >>> strategy.start(load_scenario("paper"), n_replicates=2)
    >>> decision = strategy.choose_position(np.array([1.0, 2.0]), np.full((2, 4), 0.5))
    >>> decision.value.tolist(), decision.probability.tolist()
    ([1, 1], [0.3333333333333333, 0.3333333333333333])
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from engage.strategies.laws import DistanceLaw
from engage.system.errors import InputDataError
from engage.system.validation import Integer, check, show
from engage.world.scenario import Place, Scenario

__all__ = ["Decision", "Strategy", "POSITION_COLUMNS", "DISTANCE_COLUMNS"]

#: Columns of the per-arrival uniforms reserved for the position decision.
POSITION_COLUMNS = slice(0, 2)
#: Columns of the per-arrival uniforms reserved for the distance decision.
DISTANCE_COLUMNS = slice(2, 4)


@dataclass(frozen=True)
class Decision:
    """A batch of decisions, one per replicate.

    Args:
        value: ``B`` chosen positions (0-based ``int``) or distances (metres).
        probability: ``B`` probabilities (positions) or densities (distances) of the choices.
        branch: ``B`` names of the policy branch that made each choice.
    """

    value: NDArray
    probability: NDArray[np.float64]
    branch: NDArray[np.str_]

    @classmethod
    def constant(cls, value: NDArray, probability: float, branch: str) -> Decision:
        """Decisions ``value`` that all share one probability (or density) and one branch.

        Example:
            >>> Decision.constant(np.array([2, 0]), 1.0, "optimal").branch.tolist()
            ['optimal', 'optimal']
        """
        n = len(value)
        return cls(value, np.full(n, probability, dtype=np.float64), np.full(n, branch))


class Strategy(ABC):
    """Base class of every strategy.

    Subclasses set ``name`` and ``description`` (shown by ``engage strategies``), store their
    keyword arguments in ``__init__``, create learned state in :meth:`start` (attributes with a
    trailing underscore), and implement :meth:`choose_position` and :meth:`choose_distance`.
    """

    name: str  # a class attribute; a wrapper strategy may set its own (explorer snapshots)
    description: ClassVar[str]

    def start(self, scenario: Place, n_replicates: int) -> None:
        """Reset all learned state for ``n_replicates`` fresh robots in ``scenario``.

        Raises:
            ConfigError: ``n_replicates`` is not an integer >= 1.
        """
        self.n_replicates_ = check("n_replicates", n_replicates, Integer(1))
        self.scenario_ = scenario

    def check_inputs(
        self,
        time_h: NDArray[np.float64],
        u: NDArray[np.float64],
        position: NDArray[np.int64] | None = None,
    ) -> None:
        """The input contract of :meth:`choose_position` and :meth:`choose_distance`.

        Every strategy calls it first: ``B`` times, ``B x n_uniforms`` (or more) uniforms and,
        for a distance, ``B`` positions in ``0..P-1``, for the ``B`` replicates of :meth:`start`.

        Raises:
            InputDataError: Naming the argument, its shape or value and what is expected.
        """
        n = self.n_replicates_
        if np.shape(time_h) != (n,):
            raise InputDataError(
                f"time_h has shape {np.shape(time_h)}; expected ({n},) (one time per replicate)"
            )
        if np.ndim(u) != 2 or np.shape(u)[0] != n:
            raise InputDataError(
                f"u has shape {np.shape(u)}; expected ({n}, {self.n_uniforms}) (a row of uniforms "
                "per replicate)"
            )
        if np.shape(u)[1] < self.n_uniforms:
            raise InputDataError(
                f"u has {np.shape(u)[1]} columns; {type(self).__name__} needs n_uniforms = "
                f"{self.n_uniforms}"
            )
        if position is not None:
            n_pos = self.scenario_.n_positions
            if np.shape(position) != (n,):
                raise InputDataError(
                    f"position has shape {np.shape(position)}; expected ({n},) (one per replicate)"
                )
            if n and not (0 <= int(np.min(position)) and int(np.max(position)) < n_pos):
                raise InputDataError(
                    f"position = {show(np.asarray(position).tolist())}: every position must lie in "
                    f"0..{n_pos - 1} (0-based)"
                )

    @property
    def n_uniforms(self) -> int:
        """How many uniform numbers the strategy consumes per arrival (at least 4)."""
        return 4

    @abstractmethod
    def choose_position(self, time_h: NDArray[np.float64], u: NDArray[np.float64]) -> Decision:
        """Choose a waiting position for each replicate at times ``time_h`` (``B``).

        Args:
            time_h: ``B`` times of day of the decision (hours).
            u: ``B x n_uniforms`` uniform numbers on [0, 1).

        Returns:
            A :class:`Decision` with 0-based positions.
        """

    @abstractmethod
    def choose_distance(
        self, position: NDArray[np.int64], time_h: NDArray[np.float64], u: NDArray[np.float64]
    ) -> Decision:
        """Choose an approach distance for each replicate, at its position and time.

        Args:
            position: ``B`` 0-based positions.
            time_h: ``B`` times of the approach (hours).
            u: ``B x n_uniforms`` uniform numbers on [0, 1).

        Returns:
            A :class:`Decision` with distances in the scenario's domain.
        """

    def position_law(self, time_h: NDArray[np.float64]) -> NDArray[np.float64]:
        """The probability of every position, ``B x P``, if the strategy decided at ``time_h``.

        What :meth:`choose_position` draws from: its logged probability is this table at the
        chosen position. Off-policy evaluation (:mod:`engage.ope`) weighs a log with it.
        Strategies without a stated law raise ``NotImplementedError``.
        """
        raise NotImplementedError(f"strategy {self.name!r} states no position law")

    def distance_law(self, position: NDArray[np.int64], time_h: NDArray[np.float64]) -> DistanceLaw:
        """The law of the distance :meth:`choose_distance` would draw at ``position``, ``time_h``.

        One row per replicate (a :class:`~engage.strategies.laws.DistanceLaw`); its logged
        density is this law's density at the choice (``inf`` for a point mass).
        """
        raise NotImplementedError(f"strategy {self.name!r} states no distance law")

    def observe(
        self,
        position: NDArray[np.int64],
        time_h: NDArray[np.float64],
        distance_m: NDArray[np.float64],
        success: NDArray[np.bool_],
        active: NDArray[np.bool_],
    ) -> None:
        """Learn from the outcomes of the replicates where ``active`` is true (Alg. 1, line 8).

        The baselines learn nothing; learning strategies override this.
        """
        return None

    def begin_day(self, day: int, world: Scenario) -> None:
        """Called before the first arrival of day ``day`` with that day's world.

        Only a strategy that is given the truth (the oracle) reads it: in a world that changes
        (:class:`~engage.world.scenario.Changes`) its optimum is the day's. Learners ignore it.
        """
        return None

    def end_day(self, day: int) -> None:
        """Called after the last arrival of day ``day`` (1-based), e.g. to refit hyperparameters."""
        return None
