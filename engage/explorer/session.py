"""Exploring one run by hand: the learned model and the decisions at any day and time of day.

:class:`Explorer` simulates one robot (one replicate, fast engine) the first time a strategy and a
preset are asked for, keeps the strategy as it stood at the end of every day, and draws with
:meth:`Explorer.show` what that strategy knew and would do at a chosen day and time (the figure
is :func:`engage.plots.explorer.plot_explorer`'s):

- for every position, the learned posterior mean over time x distance after that day (the
  approaches made so far as dots), with a vertical line at the chosen time of day;
- along distance at that time, the posterior mean and its 95% band beside the ground truth;
- where the policy would wait and how close it would approach at that time (marked), and the
  decisions it would make through the whole day beside the optimal ones.

:func:`engage.explorer.widget.widgets` wraps it in ipywidgets controls (strategy, preset, day,
time of day) for JupyterLab; notebook ``00-explore`` uses it. Runs, snapshots and
per-day posteriors are cached, so only the first draw of a (strategy, preset) simulates; later
redraws only draw.

Example:
    >>> explorer = Explorer(n_days=1, n_time=7, n_distance=6, n_decisions=5)
    >>> fig = explorer.show("paper-mixed", "paper", day=1, time_h=6.0)
    >>> len(fig.axes)  # 3 surfaces, 3 bands, their colour bar, 2 decision strips
    9
"""

from __future__ import annotations

import copy
import io
from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from numpy.typing import NDArray

from engage.analysis.inspection import Z95, decisions_through_day, posterior_grid
from engage.plots.explorer import ExplorerView, plot_explorer
from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies import STRATEGIES, LearningStrategy, Strategy, strategy_from_label
from engage.surrogates import PRESETS
from engage.system.errors import ConfigError
from engage.system.validation import Integer, check
from engage.world.scenario import Place, Scenario
from engage.world.scenario_file import load_scenario

__all__ = ["LEARNING_STRATEGIES", "Explorer", "ExplorerRun"]

#: The strategies that learn a model (the ones worth exploring), in registry order.
LEARNING_STRATEGIES: tuple[str, ...] = tuple(
    name for name, cls in STRATEGIES.items() if issubclass(cls, LearningStrategy)
)


@dataclass(frozen=True)
class ExplorerRun:
    """One simulated run and the strategy as it stood at the end of every day.

    Args:
        log: The trial log (one replicate).
        snapshots: ``snapshots[k]`` is a copy of the strategy after day ``k`` (``0``: the prior,
            before any approach); ``len(snapshots) == n_days + 1``.
    """

    log: pd.DataFrame
    snapshots: tuple[Strategy, ...]


@dataclass(frozen=True)
class _DayView:
    """What is drawn per day, computed once: posterior means on the grid and the day's decisions."""

    times: NDArray[np.float64]
    distances: NDArray[np.float64]
    mean: NDArray[np.float64]  # P x T x D
    n_observations: NDArray[np.int64]  # P
    decisions: pd.DataFrame


class _DailySnapshots(Strategy):
    """Runs ``inner`` unchanged and keeps a deep copy of it after ``start`` and after every day."""

    name = "snapshots"
    description = "records a strategy after every day"

    def __init__(self, inner: Strategy, on_day: Callable[[int], None] | None = None):
        self.inner = inner
        self.name = inner.name  # simulate keys the strategy's random stream by this name
        self.on_day = on_day
        self.snapshots: list[Strategy] = []

    def _snapshot(self) -> None:
        shared = {id(self.inner.scenario_): self.inner.scenario_}
        self.snapshots.append(copy.deepcopy(self.inner, shared))

    def start(self, scenario: Place, n_replicates: int) -> None:
        self.inner.start(scenario, n_replicates)
        self.snapshots = []
        self._snapshot()

    @property
    def n_uniforms(self) -> int:
        return self.inner.n_uniforms

    def choose_position(self, time_h, u):
        return self.inner.choose_position(time_h, u)

    def choose_distance(self, position, time_h, u):
        return self.inner.choose_distance(position, time_h, u)

    def observe(self, position, time_h, distance_m, success, active) -> None:
        self.inner.observe(position, time_h, distance_m, success, active)

    def end_day(self, day: int) -> None:
        self.inner.end_day(day)
        self._snapshot()
        if self.on_day is not None:
            self.on_day(day)


class Explorer:
    """Simulates one robot per (strategy, preset) on demand and draws its model at any day and time.

    Args:
        scenario: A built-in scenario name, a TOML path, or a
        :class:`~engage.world.scenario.Scenario`. n_days: Days simulated per run (keep it <= 60 for
        quick first draws). seed: Root seed of the runs, and of the draws in the decision strips.
        engine: The learners' engine (``"fast"``: constant cost per trial).
        n_time: Grid points along time of the surfaces.
        n_distance: Grid points along distance of the surfaces and bands.
        n_decisions: Times of day at which the decision strips ask the policy.
        progress: Show a progress bar while a run is simulated.

    Attributes:
        runs: The cached runs, keyed by ``(strategy, preset, seed, n_days)``.

    Memory: every day's snapshot is a copy of the strategy (about 0.2 MB with the ``paper``
    preset's basis, 2 MB with the ``fitted`` one), so a 60-day run keeps 10-120 MB.
    """

    def __init__(
        self,
        scenario: str | Scenario = "paper",
        *,
        n_days: int = 60,
        seed: int = 0,
        engine: str = "fast",
        n_time: int = 49,
        n_distance: int = 51,
        n_decisions: int = 97,
        progress: bool = False,
    ):
        self.scenario = scenario
        self.n_days = n_days
        self.seed = seed
        self.engine = engine
        self.n_time = n_time
        self.n_distance = n_distance
        self.n_decisions = n_decisions
        self.progress = progress
        self.runs: dict[tuple[str, str, int, int], ExplorerRun] = {}
        self._views: dict[tuple, _DayView] = {}
        self._world: Scenario | None = None

    @property
    def world(self) -> Scenario:
        """The scenario (loaded on first use)."""
        if self._world is None:
            source = self.scenario
            self._world = source if isinstance(source, Scenario) else load_scenario(source)
        return self._world

    def _key(self, strategy: str, preset: str) -> tuple[str, str, int, int]:
        if strategy not in LEARNING_STRATEGIES:
            raise ConfigError(
                f"strategy = {strategy!r}: not a learning strategy; valid strategies: "
                f"{', '.join(LEARNING_STRATEGIES)}"
            )
        if preset not in PRESETS:
            raise ConfigError(f"preset = {preset!r}: valid presets: {', '.join(PRESETS)}")
        return strategy, preset, int(self.seed), int(self.n_days)

    def is_cached(self, strategy: str, preset: str) -> bool:
        """Whether the run of ``strategy`` with ``preset`` is already simulated."""
        return self._key(strategy, preset) in self.runs

    def run(
        self, strategy: str, preset: str, on_day: Callable[[int], None] | None = None
    ) -> ExplorerRun:
        """The run of ``strategy`` with ``preset``, simulated on first use and then cached.

        Args:
            strategy: A learning strategy (:data:`LEARNING_STRATEGIES`).
            preset: ``"paper"`` or ``"fitted"``.
            on_day: Called with each day number as a new run finishes it (a progress hook).

        Raises:
            ConfigError: ``strategy`` is not a learning strategy or ``preset`` is unknown.
        """
        key = self._key(strategy, preset)
        if key not in self.runs:
            learned = strategy_from_label(strategy, preset=preset, engine=self.engine)
            recorder = _DailySnapshots(learned, on_day)
            config = SimulationConfig(n_days=self.n_days, n_replicates=1, seed=self.seed)
            log = simulate(self.world, recorder, config, progress=self.progress)
            self.runs[key] = ExplorerRun(log, tuple(recorder.snapshots))
        return self.runs[key]

    def strategy_at(self, strategy: str, preset: str, day: int) -> Strategy:
        """The strategy after day ``day`` (``0``: before any approach), from the cached run.

        Raises:
            ConfigError: ``day`` is outside ``0..n_days``.
        """
        day = check("day", day, Integer(0, self.n_days), why=" (0: the prior)")
        return self.run(strategy, preset).snapshots[int(day)]

    def _view(self, strategy: str, preset: str, day: int) -> _DayView:
        key: tuple[str | int, ...] = (
            *self._key(strategy, preset),
            int(day),
            self.n_time,
            self.n_distance,
        )
        key += (self.n_decisions,)
        if key not in self._views:
            learned = cast(LearningStrategy, self.strategy_at(strategy, preset, day))
            grid = posterior_grid(
                learned.surrogate_, self.world, n_time=self.n_time, n_distance=self.n_distance
            )
            times = np.sort(grid["time_h"].unique())
            distances = np.sort(grid["distance_m"].unique())
            n_pos = self.world.n_positions
            mean = grid["mean"].to_numpy().reshape(n_pos, len(times), len(distances))
            counts = grid.groupby("position")["n_observations"].first().to_numpy()
            decisions = decisions_through_day(
                learned, self.world, n_times=self.n_decisions, seed=self.seed
            )
            self._views[key] = _DayView(times, distances, mean, counts, decisions)
        return self._views[key]

    def decision_at(self, strategy: str, preset: str, day: int, time_h: float) -> dict[str, object]:
        """What the strategy after day ``day`` would typically do at ``time_h``: its median draw.

        The policy is handed uniforms of 0.5, so the decision moves with the model only, not with
        the dice: the mixed policies take their exploiting (``mean``) branch and the median of its
        distance law, Thompson sampling acts on the posterior mean, UCB is deterministic anyway.
        (The decision strips of :meth:`show` are random draws, exploration included.)

        Returns:
            ``position`` (1-based), ``distance_m``, ``position_branch``, ``distance_branch``.
        """
        self.world.check_time(time_h)
        learned = self.strategy_at(strategy, preset, day)
        u = np.full((1, learned.n_uniforms), 0.5)
        t = np.array([float(time_h)])
        position = learned.choose_position(t, u)
        distance = learned.choose_distance(position.value, t, u)
        return {
            "position": int(position.value[0]) + 1,
            "distance_m": float(distance.value[0]),
            "position_branch": str(position.branch[0]),
            "distance_branch": str(distance.branch[0]),
        }

    def show(self, strategy: str, preset: str, day: int, time_h: float) -> Figure:
        """Draw the model of ``strategy`` (``preset``) after day ``day``, at time of day ``time_h``.

        Args:
            strategy: A learning strategy (:data:`LEARNING_STRATEGIES`).
            preset: ``"paper"`` or ``"fitted"``.
            day: ``0..n_days``; ``0`` shows the prior.
            time_h: A time of day in the scenario's time domain (hours).

        Returns:
            A Figure (not registered with pyplot): row 1 the posterior mean of every position over
            time x distance, with a colour bar; row 2 the mean and 95% band along distance at
            ``time_h`` beside the ground truth; rows 3-4 the position and distance decisions
            through the day (random draws) beside the optimal ones. The policy's median choice at
            ``time_h`` (:meth:`decision_at`) is circled.
        """
        view = self._view(strategy, preset, day)
        chosen = self.decision_at(strategy, preset, day, time_h)
        learned = cast(LearningStrategy, self.strategy_at(strategy, preset, day))
        mean_t, var_t = learned.surrogate_.predict_grid(np.array([float(time_h)]), view.distances)
        std_t = np.sqrt(np.maximum(var_t[0], 0.0))
        log = self.run(strategy, preset).log
        drawn = ExplorerView(
            strategy=strategy,
            preset=preset,
            day=day,
            n_days=self.n_days,
            time_h=time_h,
            times=view.times,
            distances=view.distances,
            mean=view.mean,
            n_observations=view.n_observations,
            band_mean=mean_t[0],
            band_low=mean_t[0] - Z95 * std_t,
            band_high=mean_t[0] + Z95 * std_t,
            seen=log[log["day"] <= day],
            decisions=view.decisions,
            chosen=chosen,
        )
        return plot_explorer(self.world, drawn)

    def png(self, strategy: str, preset: str, day: int, time_h: float, dpi: int = 80) -> bytes:
        """:meth:`show` rendered as PNG bytes (the figure is not kept)."""
        buffer = io.BytesIO()
        self.show(strategy, preset, day, time_h).savefig(buffer, format="png", dpi=dpi)
        return buffer.getvalue()
