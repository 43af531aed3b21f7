"""The oracle baseline: the true best position and distance at every time (paper Fig. 4, blue).

It knows the ground truth, so it is an upper reference, not a learner. Its expected success rate
is :func:`engage.world.baselines.optimal_expected` (~61% in the paper scenario). It is
deterministic: each choice has probability 1 and the distance a point-mass density (logged as
``inf``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from engage.strategies.base import Decision, Strategy
from engage.strategies.laws import DistanceLaw, one_hot
from engage.world.scenario import Place, Scenario

__all__ = ["OracleStrategy"]


class OracleStrategy(Strategy):
    """Choose ``argmax_k max_d p(k, t, d)`` and then ``argmax_d p(k, t, d)`` from the ground truth.

    Example:
        >>> import numpy as np
        >>> from engage.world.scenario_file import load_scenario
        >>> s = OracleStrategy()
        >>> s.start(load_scenario("paper"), n_replicates=1)
        >>> int(s.choose_position(np.array([10.0]), np.zeros((1, 4))).value[0])
        2
    """

    name = "oracle"
    description = (
        "Baseline: the ground-truth best position and distance at each time (Fig. 4, blue)."
    )

    def start(self, scenario: Place, n_replicates: int) -> None:
        """Reset for ``n_replicates`` robots; the oracle needs the world's truth.

        Raises:
            ConfigError: ``scenario`` is a site (no ground truth), or ``n_replicates`` is bad.
        """
        super().start(scenario, n_replicates)
        self.world_ = scenario.require_truth("the oracle")

    def begin_day(self, day: int, world: Scenario) -> None:
        """The oracle knows each day's truth: in a world that changes, its optimum is the day's."""
        self.world_ = world

    def position_law(self, time_h: NDArray[np.float64]) -> NDArray[np.float64]:
        """Probability 1 at the true best position."""
        return one_hot(self.world_.optimal_position(time_h), self.world_.n_positions)

    def distance_law(self, position: NDArray[np.int64], time_h: NDArray[np.float64]) -> DistanceLaw:
        """A point mass at the true best distance."""
        best = self.world_.best_distance(position, time_h)
        return DistanceLaw.point(best, self.world_.distance_bounds_m)

    def choose_position(self, time_h: NDArray[np.float64], u: NDArray[np.float64]) -> Decision:
        """The position whose best achievable probability at ``t`` is highest."""
        self.check_inputs(time_h, u)
        return Decision.constant(self.world_.optimal_position(time_h), 1.0, "optimal")

    def choose_distance(
        self, position: NDArray[np.int64], time_h: NDArray[np.float64], u: NDArray[np.float64]
    ) -> Decision:
        """The distance that maximises the true probability at this position and time."""
        self.check_inputs(time_h, u, position)
        return Decision.constant(self.world_.best_distance(position, time_h), np.inf, "optimal")
