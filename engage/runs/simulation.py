"""Algorithm 1 of the paper: simulate robots day by day and return the trial log.

:func:`simulate` runs ``Algorithm 1 SimulationLoop()`` for many independent replicates at once.
Time advances in steps of ``Delta t`` (``SimulationConfig.step_minutes``). At every
position-decision step (every ``position_interval_minutes``, by default every step, as in the
paper) the strategy chooses a position (line 4); when a person arrives (line 5) it chooses a
distance (line 6), the approach succeeds with the true probability ``p(position, t, d)`` (line 7),
and the strategy observes the outcome (line 8).

Between two arrivals nothing is observed and the model does not change, so only the *last*
position decision before an arrival can affect the log. The loop therefore evaluates exactly
those decisions (at the decision step that precedes each arrival, with the model as it stood
then) and skips the others; two arrivals within one decision interval share its position. The
result is identical to stepping through every ``Delta t``, at a fraction of the cost.

Randomness. Replicate ``r`` has two generators seeded from ``(seed, r)``: the *world* stream
(arrivals, outcome draws), shared by all strategies so they meet the same people (common random
numbers), and the *strategy* stream seeded from ``(seed, strategy name, r)``. A replicate's log is
therefore the same whichever other replicates run beside it.

Example:
    >>> from engage.world.scenario_file import load_scenario
    >>> from engage.strategies import RandomStrategy
    >>> config = SimulationConfig(n_days=2, n_replicates=3)
    >>> log = simulate(load_scenario("paper"), RandomStrategy(), config)
    >>> sorted(log["replicate"].unique().tolist()), sorted(log["day"].unique().tolist())
    ([0, 1, 2], [1, 2])
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from tqdm.auto import tqdm

from engage.strategies.base import Strategy
from engage.system.errors import ConfigError
from engage.system.heap import release_free_memory
from engage.system.randomness import stream
from engage.system.threads import single_threaded
from engage.system.validation import Integer, Real, check
from engage.world.arrivals import sample_arrivals
from engage.world.scenario import Scenario

__all__ = [
    "LOG_COLUMNS",
    "DayArrivals",
    "SimulationConfig",
    "day_arrivals",
    "replicate_generators",
    "simulate",
]

#: Columns of the trial log, in order.
LOG_COLUMNS = (
    "replicate",
    "day",
    "trial",
    "time_h",
    "position",
    "distance_m",
    "success",
    "p_true",
    "strategy",
    "position_prob",
    "distance_density",
    "position_branch",
    "distance_branch",
)


@dataclass(frozen=True)
class SimulationConfig:
    """How long, how many robots, and how finely time advances.

    Args:
        n_days: Simulated days (the paper: 60).
        n_replicates: Independent robots (the paper's Fig. 8: 300); replicates ``0..n-1``.
        seed: Root seed; replicate ``r`` is seeded from ``(seed, r)``.
        step_minutes: ``Delta t`` of Algorithm 1; arrivals are handled at the step at which they
            occur (their time rounded up to the step grid). Default 0.5 min (30 s), the unit in
            which the paper scenario reads Table I's arrival rates.
        position_interval_minutes: How often the robot reconsiders its position; a multiple of
            ``step_minutes``. Default ``None``: every step, as in Algorithm 1.
    """

    n_days: int = 60
    n_replicates: int = 1
    seed: int = 0
    step_minutes: float = 0.5
    position_interval_minutes: float | None = None

    def __post_init__(self) -> None:
        check("n_days", self.n_days, Integer(1))
        check("n_replicates", self.n_replicates, Integer(1))
        check("seed", self.seed, Integer(0))
        check("step_minutes", self.step_minutes, Real(0, closed="neither"))
        if self.position_interval_minutes is None:
            return
        ratio = self.position_interval_minutes / self.step_minutes
        if not (math.isfinite(ratio) and ratio >= 1 and abs(ratio - round(ratio)) < 1e-9):
            raise ConfigError(
                f"position_interval_minutes = {self.position_interval_minutes!r}: must be a "
                f"positive multiple of step_minutes = {self.step_minutes!r}"
            )

    @property
    def steps_per_decision(self) -> int:
        """Number of ``Delta t`` steps between position decisions."""
        if self.position_interval_minutes is None:
            return 1
        return round(self.position_interval_minutes / self.step_minutes)


def replicate_generators(
    seed: int, strategy_name: str, replicate: int
) -> tuple[np.random.Generator, np.random.Generator]:
    """The (world, strategy) generators of one replicate.

    Args:
        seed: The study's root seed.
        strategy_name: Registry name of the strategy (keys its stream).
        replicate: Replicate number.

    Returns:
        ``(world_rng, strategy_rng)``: the world stream depends on ``(seed, replicate)`` only.
    """
    return stream(seed, 0, replicate), stream(seed, 1, strategy_name, replicate)


@dataclass(frozen=True)
class DayArrivals:
    """One replicate's people of one day, as Algorithm 1 meets them.

    Args:
        step: ``n`` step indices of the arrivals (arrival times rounded up to the ``Delta t``
            grid).
        time_h: ``n`` approach times (hours), on the step grid.
        decision_step: ``n`` steps of the position decision each arrival falls under.
        decision_time_h: ``n`` times of those decisions (hours).
        outcome_u: ``n`` uniforms; approach ``k`` succeeds when ``outcome_u[k] < p``.
    """

    step: NDArray[np.int64]
    time_h: NDArray[np.float64]
    decision_step: NDArray[np.int64]
    decision_time_h: NDArray[np.float64]
    outcome_u: NDArray[np.float64]

    @property
    def new_decision(self) -> NDArray[np.bool_]:
        """``n`` flags: the arrival is the first of its decision interval (a position is chosen)."""
        flags = np.ones(self.step.size, dtype=bool)
        flags[1:] = self.decision_step[1:] != self.decision_step[:-1]
        return flags


def day_arrivals(
    scenario: Scenario, config: SimulationConfig, world: np.random.Generator
) -> DayArrivals:
    """Draw one day's arrivals and outcome uniforms from a replicate's world stream.

    Example:
        >>> from engage.world.scenario_file import load_scenario
        >>> world, _ = replicate_generators(0, "random", 0)
        >>> people = day_arrivals(load_scenario("paper"), SimulationConfig(), world)
        >>> people.time_h.size, int(people.new_decision.sum())  # two people came in one step
        (59, 58)
    """
    t0, t1 = scenario.time_bounds_h
    step_h = config.step_minutes / 60.0
    times = sample_arrivals(scenario.arrivals, t0, t1, world)
    step = np.ceil((times - t0) / step_h - 1e-9).astype(np.int64)
    outcome_u = world.random(times.size)
    decision_step = (step // config.steps_per_decision) * config.steps_per_decision
    return DayArrivals(
        step=step,
        time_h=np.minimum(t0 + step * step_h, t1),
        decision_step=decision_step,
        decision_time_h=np.minimum(t0 + decision_step * step_h, t1),
        outcome_u=outcome_u,
    )


def simulate(
    scenario: Scenario,
    strategy: Strategy,
    config: SimulationConfig = SimulationConfig(),
    replicates: Sequence[int] | None = None,
    progress: bool = False,
) -> pd.DataFrame:
    """Run Algorithm 1 for a batch of replicates and return the trial log.

    Runs with one thread per pool (:func:`engage.system.threads.single_threaded`).

    Args:
        scenario: The world.
        strategy: The strategy (reset here with :meth:`~engage.strategies.Strategy.start`).
        config: Days, replicates, seed, time step.
        replicates: Replicate numbers to run (default ``range(config.n_replicates)``); running a
            subset gives exactly those replicates' rows of the full run.
        progress: Show a tqdm bar over days with the running success rate.

    Returns:
        One row per approach, columns :data:`LOG_COLUMNS`; ``position`` is 1-based as in the
        paper, ``day`` is 1-based, ``trial`` counts a replicate's approaches from 0.
    """
    scenario = scenario.require_truth("a simulation")  # a site (no truth) is refused here
    ids = list(range(config.n_replicates)) if replicates is None else [int(r) for r in replicates]
    if not ids:
        raise ConfigError("replicates is empty: give at least one replicate number")
    with single_threaded():
        return _simulate(scenario, strategy, config, ids, progress)


def _simulate(
    scenario: Scenario, strategy: Strategy, config: SimulationConfig, ids: list[int], progress: bool
) -> pd.DataFrame:
    n = len(ids)
    strategy.start(scenario, n)
    generators = [replicate_generators(config.seed, strategy.name, r) for r in ids]
    step_h = config.step_minutes / 60.0
    t0, t1 = scenario.time_bounds_h
    n_u = strategy.n_uniforms

    columns: dict[str, list[np.ndarray]] = {c: [] for c in LOG_COLUMNS if c != "strategy"}
    branches = {name: _Names() for name in ("position_branch", "distance_branch")}
    trials_so_far = np.zeros(n, dtype=np.int64)
    successes = total = 0
    days = tqdm(range(1, config.n_days + 1), desc=strategy.name, unit="day", disable=not progress)
    for day in days:
        today = scenario.on_day(day)  # the base world itself unless the world changes
        strategy.begin_day(day, today)
        people = [day_arrivals(today, config, world) for world, _ in generators]
        counts = np.array([p.step.size for p in people])
        width = int(counts.max(initial=0))
        mask = np.arange(width)[None, :] < counts[:, None]
        step = np.zeros((n, width), dtype=np.int64)
        outcome_u = np.ones((n, width))
        strategy_u = np.zeros((n, width, n_u))
        for i, (p, (_, strat_rng)) in enumerate(zip(people, generators, strict=True)):
            step[i, : p.step.size] = p.step
            outcome_u[i, : p.step.size] = p.outcome_u
            strategy_u[i, : p.step.size] = strat_rng.random((p.step.size, n_u))
        time_h = np.minimum(t0 + step * step_h, t1)
        decision_step = (step // config.steps_per_decision) * config.steps_per_decision
        decision_time = np.minimum(t0 + decision_step * step_h, t1)

        day_cols = {
            "position": np.zeros((width, n), np.int64),
            "distance_m": np.zeros((width, n)),
            "success": np.zeros((width, n), bool),
            "p_true": np.zeros((width, n)),
            "position_prob": np.zeros((width, n)),
            "distance_density": np.zeros((width, n)),
            "position_branch": np.zeros((width, n), np.int16),  # codes of branches' names
            "distance_branch": np.zeros((width, n), np.int16),
        }
        position = np.zeros(n, np.int64)
        position_prob = np.zeros(n)
        position_branch = np.zeros(n, np.int16)
        for k in range(width):
            active = mask[:, k]
            u = strategy_u[:, k]
            new = active if k == 0 else active & (decision_step[:, k] != decision_step[:, k - 1])
            if new.any():
                chosen = strategy.choose_position(decision_time[:, k], u)
                np.copyto(position, chosen.value, where=new)
                np.copyto(position_prob, chosen.probability, where=new)
                codes = branches["position_branch"].encode(chosen.branch)
                np.copyto(position_branch, codes, where=new)
            t = time_h[:, k]
            dist = strategy.choose_distance(position, t, u)
            p_true = today.probability(position, t, dist.value)
            success = outcome_u[:, k] < p_true
            strategy.observe(position, t, dist.value, success, active)
            day_cols["position"][k] = position  # rows of width x n: one contiguous write each
            day_cols["distance_m"][k] = dist.value
            day_cols["success"][k] = success
            day_cols["p_true"][k] = p_true
            day_cols["position_prob"][k] = position_prob
            day_cols["distance_density"][k] = dist.probability
            day_cols["position_branch"][k] = position_branch
            day_cols["distance_branch"][k] = branches["distance_branch"].encode(dist.branch)
        strategy.end_day(day)

        rows = np.nonzero(mask)
        columns["replicate"].append(np.asarray(ids)[rows[0]])
        columns["day"].append(np.full(rows[0].size, day))
        columns["trial"].append(trials_so_far[rows[0]] + rows[1])
        columns["time_h"].append(time_h[rows])
        for name, values in day_cols.items():
            columns[name].append(values.T[rows])
        trials_so_far += counts
        successes += int(columns["success"][-1].sum())
        total += rows[0].size
        days.set_postfix(success=f"{successes / max(total, 1):.3f}")

    return _assemble(columns, branches, strategy.name)


def _assemble(
    columns: dict[str, list[np.ndarray]], branches: dict[str, _Names], strategy_name: str
) -> pd.DataFrame:
    """The log, sorted by (replicate, trial): one column at a time, each day's parts freed."""
    replicate = np.concatenate(columns.pop("replicate")).astype(np.int64, copy=False)
    trial = np.concatenate(columns.pop("trial")).astype(np.int64, copy=False)
    order = np.lexsort((trial, replicate))  # stable, as sort_values(kind="stable")

    def column(name: str) -> NDArray:
        values = np.concatenate(columns.pop(name))[order]
        release_free_memory()  # the day's parts of this column, freed, leave the process
        return values

    data: dict[str, object] = {
        "replicate": replicate[order],
        "day": column("day").astype(np.int64, copy=False),
        "trial": trial[order],
    }
    del replicate, trial
    data["time_h"] = column("time_h")
    data["position"] = column("position").astype(np.int64, copy=False) + 1
    data["distance_m"] = column("distance_m")
    data["success"] = column("success").astype(bool, copy=False)
    data["p_true"] = column("p_true")
    data["strategy"] = pd.Categorical.from_codes(np.zeros(order.size, np.int8), [strategy_name])
    data["position_prob"] = column("position_prob")
    data["distance_density"] = column("distance_density")
    for name, names in branches.items():
        data[name] = names.categorical(column(name))
    return pd.DataFrame(data, copy=False)  # one block per column: no consolidating copy


class _Names:
    """A column of a few distinct names (a decision's branches), kept as codes during a run."""

    def __init__(self) -> None:
        self.names: dict[str, int] = {}

    def encode(self, values: ArrayLike) -> NDArray[np.int16]:
        """Codes of the names ``values``; names not seen before get the next codes (sorted)."""
        names = np.asarray(values)
        if names.dtype.kind != "U":  # e.g. a list or an object array of str
            names = names.astype(str)
        codes = np.full(names.shape, -1, np.int16)
        for name, code in self.names.items():  # a few known names: one comparison each
            codes[names == name] = code
        unseen = codes < 0
        if unseen.any():
            distinct, inverse = np.unique(names[unseen], return_inverse=True)
            ids = [self.names.setdefault(str(v), len(self.names)) for v in distinct]
            codes[unseen] = np.asarray(ids, np.int16)[inverse.reshape(-1)]
        return codes

    def categorical(self, codes: NDArray[np.int16]) -> pd.Categorical:
        """``pd.Categorical`` of the names the codes stand for (categories sorted, as pandas)."""
        ordered = sorted(self.names)
        recode = np.empty(len(ordered), np.int16)
        recode[[self.names[v] for v in ordered]] = np.arange(len(ordered))
        return pd.Categorical.from_codes(recode[codes], ordered)
