"""The random baseline: uniform position at every decision, uniform distance (paper Fig. 4, red).

Its expected success rate is :func:`engage.world.baselines.random_expected` (~13% in the paper
scenario).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from engage.strategies.base import DISTANCE_COLUMNS, POSITION_COLUMNS, Decision, Strategy
from engage.strategies.laws import DistanceLaw

__all__ = ["RandomStrategy"]


class RandomStrategy(Strategy):
    """Choose ``p ~ U{1..|P|}`` and ``d ~ U(min D, max D)``, ignoring all outcomes.

    Every choice is logged with its propensity: ``1 / |P|`` for the position and the uniform
    density ``1 / (max D - min D)`` for the distance.

    Example:
        >>> import numpy as np
        >>> from engage import load_scenario
        >>> s = RandomStrategy()
        >>> s.start(load_scenario("paper"), n_replicates=2)
        >>> u = np.array([[0.5, 0.5, 0.5, 0.5], [0.9, 0.9, 0.9, 0.9]])
        >>> d = s.choose_distance(np.array([0, 2]), np.array([3.0, 9.0]), u)
        >>> d.value.tolist(), d.probability.tolist(), d.branch.tolist()
        ([2.5, 4.5], [0.2, 0.2], ['uniform', 'uniform'])
    """

    name = "random"
    description = (
        "Baseline: uniform position at every decision, uniform distance (paper Fig. 4, red)."
    )

    def position_law(self, time_h: NDArray[np.float64]) -> NDArray[np.float64]:
        """``1 / |P|`` for every position."""
        n = self.scenario_.n_positions
        return np.full((np.size(time_h), n), 1.0 / n)

    def distance_law(self, position: NDArray[np.int64], time_h: NDArray[np.float64]) -> DistanceLaw:
        """The uniform law on ``D``."""
        return DistanceLaw.uniform(np.size(position), self.scenario_.distance_bounds_m)

    def choose_position(self, time_h: NDArray[np.float64], u: NDArray[np.float64]) -> Decision:
        """``p = floor(u * |P|)``, each position with probability ``1/|P|``."""
        self.check_inputs(time_h, u)
        n = self.scenario_.n_positions
        position = np.minimum((u[:, POSITION_COLUMNS.start] * n).astype(np.int64), n - 1)
        return Decision.constant(position, 1.0 / n, "uniform")

    def choose_distance(
        self, position: NDArray[np.int64], time_h: NDArray[np.float64], u: NDArray[np.float64]
    ) -> Decision:
        """``d = min D + u * |D|``, with density ``1/|D|``."""
        self.check_inputs(time_h, u, position)
        lo, _ = self.scenario_.distance_bounds_m
        width = self.scenario_.distance_range_m
        distance = lo + u[:, DISTANCE_COLUMNS.start] * width
        return Decision.constant(distance, 1.0 / width, "uniform")
