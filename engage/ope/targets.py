"""Target policies for off-policy evaluation: a strategy fitted on a log's first days, then frozen.

Use :func:`fit_target` to answer "what would strategy X have done on the days after day ``D``, had
it learned from this log until then?". The strategy named by a label (the grammar of
:mod:`engage.strategies.registry`: ``greedy``, ``paper-mixed``, ``ucb``, ``thompson``, ``random``,
``oracle``, with options) learns from the log's trials of days ``<= D`` exactly as it would have
in a run -- the same ``observe`` calls in the log's order, the same end-of-day refits -- and is
then held fixed: :class:`FrozenTarget` only asks it for its laws
(``position_law``, ``distance_law``), never tells it an outcome again. Evaluated on days ``> D``
only, the target never sees the data it is judged on (cross-fitting).

Several logs (the replicates of a simulated log) are fitted at once, one batch row each.

Example:
    >>> from engage.world.scenario_file import load_scenario
    >>> from engage.runs.simulation import SimulationConfig, simulate
    >>> from engage.strategies import RandomStrategy
    >>> world = load_scenario("paper")
    >>> log = simulate(world, RandomStrategy(), SimulationConfig(n_days=2, n_replicates=2))
    >>> target = fit_target("greedy", world, ope_log(log, world), fit_days=1)
    >>> target.replicates.tolist(), target.position_law(np.array([9.0, 9.0])).sum(axis=1).tolist()
    ([0, 1], [1.0, 1.0])
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from engage.ope.logdata import OPELog, ope_log  # noqa: F401  (ope_log: the doctest)
from engage.strategies.base import Decision, Strategy
from engage.strategies.laws import DistanceLaw
from engage.strategies.registry import parse_label, strategy_from_label
from engage.system.errors import ConfigError
from engage.system.threads import single_threaded
from engage.system.validation import Integer, check
from engage.world.scenario import Place

__all__ = ["FIT_DAYS", "FrozenStrategy", "FrozenTarget", "batch_columns", "fit_target"]

#: What ``fit_days`` takes: the days ``1..fit_days`` a target is fitted on (0: none, the prior).
FIT_DAYS = Integer(0, what="a whole number of days")


def batch_columns(
    data: OPELog, replicates: NDArray[np.int64], rows: NDArray[np.bool_]
) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """The trials ``rows`` of each replicate as a padded ``B x W`` index table, in log order.

    Returns:
        ``(index, active)``: ``index[b, k]`` is the ``k``-th selected trial of replicate
        ``replicates[b]`` (0 where ``active`` is false).
    """
    per = [np.flatnonzero(rows & (data.replicate == r)) for r in replicates]
    width = max((p.size for p in per), default=0)
    index = np.zeros((len(per), width), dtype=np.int64)
    active = np.zeros((len(per), width), dtype=bool)
    for b, p in enumerate(per):
        index[b, : p.size] = p
        active[b, : p.size] = True
    return index, active


def _columns(
    index: NDArray[np.int64], active: NDArray[np.bool_]
) -> Iterator[tuple[NDArray[np.int64], NDArray[np.bool_]]]:
    for k in range(index.shape[1]):
        yield index[:, k], active[:, k]


@dataclass
class FrozenTarget:
    """A strategy fitted on days ``<= fit_days`` of each log, asked only for its laws from now on.

    Call its laws inside :func:`engage.system.threads.single_threaded` when calling them many times
    (as :func:`~engage.ope.evaluate.evaluate` and :func:`~engage.ope.truth.true_value` do).

    Args:
        label: The strategy label it was built from.
        strategy: The fitted strategy (``B`` = the number of logs).
        replicates: ``B`` replicate ids, in batch order.
        fit_days: ``D``.
        scenario: The world.
    """

    label: str
    strategy: Strategy
    replicates: NDArray[np.int64]
    fit_days: int
    scenario: Place

    @property
    def deterministic(self) -> bool:
        """Whether the target's distance law is a point mass (it then needs a kernel)."""
        law = self.distance_law(np.zeros(len(self.replicates), np.int64), self._t0())
        return bool(law.is_deterministic.all())

    def _t0(self) -> NDArray[np.float64]:
        return np.full(len(self.replicates), float(self.scenario.time_bounds_h[0]))

    def as_strategy(self) -> FrozenStrategy:
        """The target as a strategy that decides but never learns (to simulate it)."""
        return FrozenStrategy(self.strategy)

    def position_law(self, time_h: NDArray[np.float64]) -> NDArray[np.float64]:
        """``B x P``: the target's probability of each position at each row's time."""
        return np.asarray(self.strategy.position_law(np.asarray(time_h, dtype=float)))

    def distance_law(self, position: NDArray[np.int64], time_h: NDArray[np.float64]) -> DistanceLaw:
        """The target's distance law at each row's position (0-based) and time."""
        return self.strategy.distance_law(
            np.asarray(position, dtype=np.int64), np.asarray(time_h, dtype=float)
        )


class FrozenStrategy(Strategy):
    """A fitted strategy run without ever being taught again: the frozen policy, deployed.

    Use it to simulate what a :class:`FrozenTarget` *does* (e.g. to check
    :func:`~engage.ope.truth.true_value` by simulation, or to gather a log whose logging policy is
    the target itself). :meth:`start` keeps the fitted state; the replicate count must be the
    target's.

    Args:
        inner: The fitted strategy (``FrozenTarget.strategy``).
    """

    name = "frozen"
    description = "a fitted strategy held fixed (it observes nothing)"

    def __init__(self, inner: Strategy):
        self.inner = inner

    def start(self, scenario: Place, n_replicates: int) -> None:
        """Keep the fitted state; only check that the batch matches it."""
        expected = getattr(self.inner, "n_replicates_", n_replicates)
        if n_replicates != expected:
            raise ConfigError(
                f"n_replicates = {n_replicates}: the frozen strategy was fitted for {expected}"
            )
        self.scenario_ = scenario
        self.n_replicates_ = n_replicates

    @property
    def n_uniforms(self) -> int:
        """The fitted strategy's."""
        return self.inner.n_uniforms

    def choose_position(self, time_h: NDArray[np.float64], u: NDArray[np.float64]) -> Decision:
        """The fitted strategy's position decision."""
        return self.inner.choose_position(time_h, u)

    def choose_distance(
        self, position: NDArray[np.int64], time_h: NDArray[np.float64], u: NDArray[np.float64]
    ) -> Decision:
        """The fitted strategy's distance decision."""
        return self.inner.choose_distance(position, time_h, u)

    def position_law(self, time_h: NDArray[np.float64]) -> NDArray[np.float64]:
        """The fitted strategy's position law."""
        return self.inner.position_law(time_h)

    def distance_law(self, position: NDArray[np.int64], time_h: NDArray[np.float64]) -> DistanceLaw:
        """The fitted strategy's distance law."""
        return self.inner.distance_law(position, time_h)


def fit_target(
    label: str,
    scenario: Place,
    data: OPELog,
    fit_days: int,
    replicates: NDArray[np.int64] | None = None,
    **defaults: object,
) -> FrozenTarget:
    """Build the strategy ``label`` and fit it on each log's trials of days ``1..fit_days``.

    Args:
        label: A strategy label (``engage strategies`` lists the names).
        scenario: The world the logs come from.
        data: The logs (:func:`~engage.ope.logdata.ope_log`).
        fit_days: ``D``: the target learns from days ``<= D`` (0: from nothing, the prior).
        replicates: Which logs (default: all, sorted).
        **defaults: Learner defaults for the label (``preset``, ``engine``, ``likelihood``).

    Raises:
        ConfigError: An unknown label or option, or ``fit_days`` < 0.
    """
    fit_days = check("fit_days", fit_days, FIT_DAYS)
    parsed = parse_label(label)
    strategy = strategy_from_label(parsed, **defaults)
    reps = data.replicates if replicates is None else np.asarray(replicates, dtype=np.int64)
    with single_threaded():
        strategy.start(scenario, len(reps))
        for day in range(1, int(fit_days) + 1):
            index, active = batch_columns(data, reps, data.day == day)
            for k, on in _columns(index, active):
                strategy.observe(
                    data.position[k],
                    data.time_h[k],
                    data.distance_m[k],
                    data.reward[k] > 0.5,
                    on,
                )
            strategy.end_day(day)
    return FrozenTarget(parsed.format(), strategy, reps, int(fit_days), scenario)
