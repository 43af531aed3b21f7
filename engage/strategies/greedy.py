"""Greedy on the posterior mean: the best (position, distance) the model believes in, always.

Use :class:`GreedyStrategy` as the pure-exploitation reference: the paper's Eqs 7 and 10 taken
every time, with neither the upper-bound branch nor the uniform branch of Eqs 9 and 12, and the
distance taken at the grid point itself rather than drawn from a Normal around it. It is what a
mixed policy becomes once exploration is switched off, and the natural first candidate when a
learned model is frozen and deployed (off-policy evaluation, :mod:`engage.ope`, asks how it would
have done). Without exploration it can lock onto a position early; it is a target to evaluate
more than a learner to run.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from engage.strategies.base import Decision
from engage.strategies.grid import LearningStrategy, at_position, best_position
from engage.strategies.laws import DistanceLaw, one_hot

__all__ = ["GreedyStrategy"]


class GreedyStrategy(LearningStrategy):
    r"""Choose ``argmax_p max_d mean_p(t, d)``, then ``argmax_{d in x*} mean_p(t, d)``.

    ``p = argmax_i max(y*)^[i]`` (Eq. 7) and ``d = argmax_{x in x*} y*`` (Eq. 10), with the
    posterior mean ``y*`` on the distance grid ``x*`` at the decision time. Deterministic: each
    choice is logged with probability 1 (position) and a point-mass density ``inf`` (distance),
    branch ``"greedy"``. Ties go to the first position and the smallest distance.

    Args:
        surrogate, learner, n_grid: As :class:`~engage.strategies.grid.LearningStrategy` (the
            default learner is the ``fitted`` preset on the fast engine).

    Example:
        >>> import numpy as np
        >>> from engage.world.scenario_file import load_scenario
        >>> from engage.surrogates.exact import ExactIncrementalGP
        >>> s = GreedyStrategy(ExactIncrementalGP())
        >>> s.start(load_scenario("paper"), n_replicates=1)
        >>> s.observe(np.array([1]), np.array([9.0]), np.array([1.5]), np.array([True]),
        ...           np.array([True]))
        >>> p = s.choose_position(np.array([9.0]), np.zeros((1, 4)))
        >>> d = s.choose_distance(p.value, np.array([9.0]), np.zeros((1, 4)))
        >>> int(p.value[0]), float(d.value[0]), str(d.branch[0])
        (1, 1.5, 'greedy')
    """

    name = "greedy"
    description = (
        "Greedy on the posterior mean: Eqs 7 and 10 every time, no exploration "
        "(what a frozen model would deploy)."
    )

    def position_law(self, time_h: NDArray[np.float64]) -> NDArray[np.float64]:
        """Probability 1 at ``argmax_p max_d mean``."""
        post = self.grid_posterior(time_h)
        return one_hot(best_position(post.mean), post.mean.shape[1])

    def distance_law(self, position: NDArray[np.int64], time_h: NDArray[np.float64]) -> DistanceLaw:
        """A point mass at ``argmax_d mean`` at the position."""
        mean = at_position(self.grid_posterior(time_h).mean, position)
        return DistanceLaw.point(
            self.grid_.distances[np.argmax(mean, axis=-1)], self.grid_.bounds_m
        )

    def choose_position(self, time_h: NDArray[np.float64], u: NDArray[np.float64]) -> Decision:
        """Eq. 7 every time."""
        self.check_inputs(time_h, u)
        return Decision.constant(best_position(self.grid_posterior(time_h).mean), 1.0, "greedy")

    def choose_distance(
        self, position: NDArray[np.int64], time_h: NDArray[np.float64], u: NDArray[np.float64]
    ) -> Decision:
        """Eq. 10 every time, at the grid point itself."""
        self.check_inputs(time_h, u, position)
        mean = at_position(self.grid_posterior(time_h).mean, position)
        return Decision.constant(self.grid_.distances[np.argmax(mean, axis=-1)], np.inf, "greedy")
