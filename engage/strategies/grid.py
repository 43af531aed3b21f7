"""Shared mechanics of the learning strategies: the distance grid and the surrogate they learn.

Use :class:`LearningStrategy` as the base class of any strategy that keeps a
:class:`~engage.surrogates.base.Surrogate` (the paper's mixed policy, UCB, Thompson sampling): it
builds and resets the surrogate in :meth:`~LearningStrategy.start`, forwards every outcome to it
(Alg. 1, line 8), and evaluates the posterior on the distance grid ``x*`` of Eqs 10-11, with every
array in the ``B x P x G`` layout (replicates x positions x grid distances). A subclass then only
states its decision rule. :class:`DistanceGrid` is that grid: ``G`` equally spaced test distances
spanning ``D`` (51 by default, 0.1 m apart over the paper's ``D = [0 m, 5 m]``).

Ties in an argmax over the grid or over positions go to the first index (the smallest distance,
the first position), as ``numpy.argmax`` and Matlab's ``max`` do; before any data every position
and distance ties.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar, cast

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from engage.strategies.base import Strategy
from engage.surrogates import LearnerConfig, Surrogate
from engage.system.errors import ConfigError
from engage.system.validation import Integer, check
from engage.world.scenario import Place

__all__ = [
    "DEFAULT_GRID_POINTS",
    "DistanceGrid",
    "GridPosterior",
    "LearningStrategy",
    "at_position",
    "best_position",
]

_T = TypeVar("_T")

#: Default number of test distances ``G`` in ``x*`` (0.1 m apart over ``D = [0 m, 5 m]``).
DEFAULT_GRID_POINTS = 51


def _check_grid_points(n: object) -> None:
    check("n_grid", n, Integer(2), why=" (test distances over D)")


@functools.lru_cache(maxsize=64)
def _grid_distances(lower: float, upper: float, n_points: int) -> NDArray[np.float64]:
    """``np.linspace(lower, upper, n_points)``, computed once (read-only: it is shared)."""
    distances = np.linspace(lower, upper, n_points)
    distances.setflags(write=False)
    return distances


@dataclass(frozen=True)
class DistanceGrid:
    """The test distances ``x*`` (Eqs 10-11): ``n_points`` equally spaced values spanning ``D``.

    Args:
        bounds_m: ``(min D, max D)`` in metres.
        n_points: ``G``, the number of test distances (at least 2, so both ends are included).

    Example:
        >>> DistanceGrid((0.0, 5.0), n_points=6).distances.tolist()
        [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    """

    bounds_m: tuple[float, float]
    n_points: int = DEFAULT_GRID_POINTS

    def __post_init__(self) -> None:
        _check_grid_points(self.n_points)
        lo, hi = self.bounds_m
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ConfigError(
                f"distance_bounds_m = ({lo!r}, {hi!r}): must be finite with lower < upper"
            )

    @property
    def distances(self) -> NDArray[np.float64]:
        """The ``G`` test distances (metres), from ``min D`` to ``max D`` inclusive (read-only)."""
        return _grid_distances(float(self.bounds_m[0]), float(self.bounds_m[1]), self.n_points)

    @property
    def width(self) -> float:
        """``|D| = max D - min D`` (metres)."""
        return self.bounds_m[1] - self.bounds_m[0]


@dataclass(frozen=True)
class GridPosterior:
    """The posterior of every replicate's models on the distance grid at one time each.

    Args:
        mean: ``B x P x G`` posterior means ``y*`` (Eq. 5).
        std: ``B x P x G`` posterior standard deviations ``sqrt(var(y*))`` (Eq. 6).

    Example:
        >>> import numpy as np
        >>> GridPosterior(np.full((1, 1, 2), 0.5), np.ones((1, 1, 2))).upper(1.96).tolist()
        [[[2.46, 2.46]]]
    """

    mean: NDArray[np.float64]
    std: NDArray[np.float64]

    def upper(self, z: float | NDArray[np.float64]) -> NDArray[np.float64]:
        """``mean + z * std`` (``B x P x G``); ``z = 1.96`` is the 95% bound of Eqs 8 and 11.

        ``z`` may be a scalar or an array broadcasting against ``B x P x G``.
        """
        return self.mean + z * self.std


def best_position(score: NDArray[np.float64]) -> NDArray[np.int64]:
    """``argmax_i max_g score[b, i, g]`` for each replicate (the outer argmax of Eqs 7-8).

    Args:
        score: ``B x P x G`` values.

    Returns:
        ``B`` 0-based positions.
    """
    return np.argmax(score.max(axis=-1), axis=-1)


def at_position(values: NDArray, position: NDArray[np.int64]) -> NDArray:
    """The slice ``values[b, position[b]]`` of each replicate: ``B x P x ...`` -> ``B x ...``."""
    return values[np.arange(values.shape[0]), position]


class LearningStrategy(Strategy):
    """Base class of the strategies that learn a surrogate and decide on the distance grid.

    Args:
        surrogate: A surrogate to copy. :meth:`start` deep-copies it and calls the copy's
            :meth:`~engage.surrogates.base.Surrogate.start`, so the instance passed in is never
            modified and every run starts from the prior.
        learner: Preset, engine and refit schedule of the surrogate built when ``surrogate`` is
            ``None`` (default: :attr:`default_preset` on the fast engine). With a learner, the
            ``fitted`` preset's hyperparameters are refitted at the end of the days it says.
        n_grid: ``G``, the number of test distances ``x*`` over ``D``.

    Attributes set by :meth:`start`:
        grid_: The :class:`DistanceGrid`.
        surrogate_: The surrogate being learned (``B`` replicates x ``P`` positions).

    Raises:
        ConfigError: ``n_grid`` is not an integer >= 2.

    Example:
        >>> import numpy as np
        >>> from engage.world.scenario_file import load_scenario
        >>> from engage.strategies.mixed import PaperMixedStrategy
        >>> from engage.surrogates.exact import ExactIncrementalGP
        >>> gp = ExactIncrementalGP()
        >>> s = PaperMixedStrategy(gp)  # any LearningStrategy
        >>> s.start(load_scenario("paper"), n_replicates=2)
        >>> s.surrogate_ is gp, s.grid_.n_points
        (False, 51)
        >>> s.grid_posterior(np.array([9.0, 10.0])).mean.shape  # B x P x G
        (2, 3, 51)
    """

    #: The preset of the default learner (``"fitted"``: marginal-likelihood hyperparameters).
    default_preset: str = "fitted"

    def __init__(
        self,
        surrogate: Surrogate | None = None,
        *,
        learner: LearnerConfig | None = None,
        n_grid: int = DEFAULT_GRID_POINTS,
    ):
        _check_grid_points(n_grid)
        self.surrogate = surrogate
        self.learner = learner
        self.n_grid = n_grid

    def _learner(self) -> LearnerConfig | None:
        if self.learner is not None:
            return self.learner
        if self.surrogate is not None:
            return None  # a hand-made surrogate: no refits unless a learner says so
        return LearnerConfig(preset=self.default_preset)

    def _new_surrogate(self) -> Surrogate:
        if self.surrogate is not None:
            return copy.deepcopy(self.surrogate)
        assert self.learner_ is not None  # without a surrogate, _learner gives a config
        return self.learner_.make_surrogate()

    def start(self, scenario: Place, n_replicates: int) -> None:
        """Reset: a fresh surrogate (the GP prior) for ``n_replicates x |P|`` models."""
        super().start(scenario, n_replicates)
        bounds = cast(tuple[float, float], tuple(scenario.distance_bounds_m))
        self.grid_ = DistanceGrid(bounds, self.n_grid)
        self.learner_ = self._learner()
        self.hyperparameter_history_: list[tuple[int, list]] = []
        surrogate = self._new_surrogate()
        surrogate.start(
            n_replicates, scenario.n_positions, scenario.time_bounds_h, scenario.distance_bounds_m
        )
        self.surrogate_ = surrogate
        self._step_cache: dict[str, tuple[tuple[NDArray, ...], object]] = {}

    @property
    def n_trials(self) -> NDArray[np.int64]:
        """``B`` numbers of trials each replicate has observed so far (over all positions)."""
        return np.asarray(self.surrogate_.n_observations).sum(axis=1)

    def observe(
        self,
        position: NDArray[np.int64],
        time_h: NDArray[np.float64],
        distance_m: NDArray[np.float64],
        success: NDArray[np.bool_],
        active: NDArray[np.bool_],
    ) -> None:
        """Add each active replicate's outcome (success -> ``y = 1.0``) to its surrogate."""
        self._step_cache.clear()
        self.surrogate_.observe(
            position, time_h, distance_m, np.asarray(success, dtype=np.float64), active
        )

    def end_day(self, day: int) -> None:
        """Refit the hyperparameters if the learner's schedule says so (``fitted`` preset).

        After each refit the new hyperparameters of every model are appended to
        :attr:`hyperparameter_history_` (see :meth:`hyperparameter_trace`).
        """
        if self.learner_ is not None and self.learner_.should_refit(day):
            self._step_cache.clear()
            self.learner_.refit(self.surrogate_)
            self.hyperparameter_history_.append((day, self.surrogate_.hyperparameters()))

    def hyperparameter_trace(self) -> pd.DataFrame:
        """The fitted hyperparameters after each refit: one row per (day, replicate, position).

        Columns ``day``, ``replicate`` (0-based within this run), ``position`` (1-based), one
        column per :class:`~engage.surrogates.base.GPHyperparameters` field.
        Empty for fixed presets.
        """
        rows = [
            {"day": day, "replicate": b, "position": p + 1, **dataclasses.asdict(hp)}
            for day, table in self.hyperparameter_history_
            for b, row in enumerate(table)
            for p, hp in enumerate(row)
        ]
        return pd.DataFrame(rows)

    def grid_posterior(self, time_h: NDArray[np.float64]) -> GridPosterior:
        """Posterior mean and standard deviation on the grid, ``B x P x G``, at times ``time_h``.

        Negative variances from rounding are clipped to 0. The last result is kept until the
        strategy next observes (or refits): Algorithm 1 asks for the posterior at the same times
        twice per arrival when the position is reconsidered every step (line 4, then line 6 with
        no observation between), and the second call is then free. A surrogate changed other
        than through :meth:`observe` / :meth:`end_day` needs :meth:`clear_cache`.
        """

        def compute() -> GridPosterior:
            mean, var = self.surrogate_.predict_grid(time_h, self.grid_.distances)
            return GridPosterior(mean, np.sqrt(np.maximum(var, 0.0)))

        return self.cached("posterior", compute, time_h)

    def cached(self, name: str, compute: Callable[[], _T], *key: ArrayLike) -> _T:
        """``compute()``, or its last result if the arrays ``key`` are unchanged since then.

        The entry ``name`` is kept until the strategy next observes or refits (the model changes
        only then), so a decision rule evaluated twice at the same inputs in one step -- Alg. 1's
        position (line 4) and distance (line 6) at the same time -- costs one evaluation.
        """
        arrays = tuple(np.asarray(k) for k in key)
        hit = self._step_cache.get(name)
        if hit is not None and all(
            a.shape == b.shape and np.array_equal(a, b) for a, b in zip(hit[0], arrays, strict=True)
        ):
            return cast(_T, hit[1])  # stored by compute() under this name
        value = compute()
        self._step_cache[name] = (tuple(a.copy() for a in arrays), value)
        return value

    def clear_cache(self) -> None:
        """Forget cached evaluations (needed only after changing :attr:`surrogate_` directly)."""
        self._step_cache.clear()

    def grid_joint(
        self, time_h: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Posterior mean (``B x P x G``) and joint covariance (``B x P x G x G``) on the grid."""
        return self.cached(
            "joint", lambda: self.surrogate_.joint_grid(time_h, self.grid_.distances), time_h
        )
