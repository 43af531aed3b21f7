"""Studies: replicates x strategies, reproducible, parallel, persisted to Parquet, resumable.

A study runs every strategy of a :class:`StudyConfig` for ``n_replicates`` robots x ``n_days`` days
and writes one Parquet file per *unit of work* -- a strategy and a contiguous block of replicates,
simulated together in one process (batched along the replicate axis) -- under ``DIR/trials/``,
with ``DIR/manifest.json`` describing the whole configuration.

- **Reproducible.** Replicate ``r`` of strategy ``s`` is seeded from ``(seed, s, r)`` (see
  :func:`engage.simulation.replicate_generators`), so its trials do not depend on the block it ran
  in, the number of workers, the order units finish in, or on how many replicates the study has:
  extending a study from 300 to 400 replicates leaves the first 300 unchanged.
- **Variants.** A strategy entry is a label of :mod:`engage.strategies.registry`: a registry
  name, optionally with options, ``"paper-mixed:likelihood=bernoulli"`` or
  ``"ucb:preset=fitted,engine=exact,beta=srinivas"``; a key in the label overrides the study's
  ``preset``, ``engine`` and ``likelihood``. The label, as written, is what the trial log's
  ``strategy`` column holds and names the strategy's folder. Strategies can be added to an
  existing study folder: each label's results depend only on the study's other fields.
- **Parallel.** Units run in worker processes with joblib (``workers``), or on a Dask
  distributed cluster (``scheduler="tcp://host:port"``; the workers must see ``DIR``).
- **Persisted and resumable.** Each unit is written to a temporary file and renamed, so an
  interrupted study loses at most the units in flight; running the same study again skips the
  units already on disk. A ``DIR`` that holds results of a *different* configuration is refused
  (:class:`~engage.errors.ConfigError`), never mixed.

Example:
    >>> import tempfile
    >>> config = StudyConfig(strategies=("random",), n_replicates=4, n_days=2, block_size=2)
    >>> folder = tempfile.mkdtemp()
    >>> run_study(config, folder, progress=False).units_run
    2
    >>> run_study(config, folder, progress=False).units_run  # resumed: nothing left to do
    0
    >>> len(load_study(folder)["replicate"].unique())
    4
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
from tqdm.auto import tqdm

from engage.errors import ConfigError
from engage.logs import write_log
from engage.simulation import SimulationConfig, simulate
from engage.surrogates.presets import LearnerConfig

__all__ = [
    "EXACT_BLOCK_SIZE",
    "FAST_BLOCK_SIZE",
    "StudyConfig",
    "StudyResult",
    "Unit",
    "load_study",
    "plan_units",
    "run_study",
    "run_unit",
]

_MANIFEST = "manifest.json"
_TRIALS = "trials"
#: Fields that may differ between runs into the same folder: more replicates or strategies extend
#: a study, and the block size only changes how replicates are grouped, never their results.
_EXTENSIBLE = ("n_replicates", "block_size", "strategies")
#: Default replicates per unit on the fast engine: the paper's 300 replicates make two units, so
#: two cores stay busy, while each unit is still large enough for batching along the replicate
#: axis to pay (the per-replicate cost falls with the batch, and flattens out by about 150; the
#: memory of a unit grows with it). ``make bench`` measures both.
FAST_BLOCK_SIZE = 150
#: Default replicates per unit on the exact engine: its Cholesky factors grow with the square of
#: the trials, per replicate, and it gains nothing from batching, so its units stay small.
EXACT_BLOCK_SIZE = 10


def _folder_name(label: str) -> str:
    """A file-system-safe folder name for a strategy label."""
    return label.replace(":", "__").replace("=", "-").replace(",", "_")


@dataclass(frozen=True)
class StudyConfig:
    """Everything that defines a study's results.

    Args:
        strategies: Strategy labels (:mod:`engage.strategies.registry`): registry names, e.g.
            ``("paper-mixed", "random", "oracle")``, optionally with options
            (``"paper-mixed:likelihood=bernoulli"``, ``"ucb:beta=srinivas"``).
        n_replicates: Independent robots per strategy (the paper: 300).
        n_days: Days per robot (the paper: 60).
        seed: Root seed.
        scenario: Built-in scenario name or path to a scenario TOML file.
        preset: The learning strategies' preset (``"paper"`` | ``"fitted"``) unless a label sets
            one; ``None``: each strategy's default (``paper-mixed``: paper; the others: fitted).
        engine: The learners' engine (``"exact"`` | ``"fast"``) unless a label sets one.
        likelihood: The learners' likelihood (``"gaussian"`` | ``"bernoulli"``) unless a label
            sets one.
        step_minutes: ``Delta t`` (see :class:`~engage.simulation.SimulationConfig`).
        position_interval_minutes: Minutes between position decisions (``None``: every step).
        block_size: Replicates simulated together in one unit of work (batched in one process);
            ``None`` (default): :meth:`block_size_for` picks per strategy --
            :data:`FAST_BLOCK_SIZE` on the fast (batched) engine and for the baselines,
            :data:`EXACT_BLOCK_SIZE` on the exact engine, whose memory grows with the batch and
            which gains nothing from batching.
    """

    strategies: tuple[str, ...] = ("paper-mixed", "random", "oracle")
    n_replicates: int = 300
    n_days: int = 60
    seed: int = 0
    scenario: str = "paper"
    preset: str | None = None
    engine: str = "fast"
    likelihood: str = "gaussian"
    step_minutes: float = 0.5
    position_interval_minutes: float | None = None
    block_size: int | None = None

    def __post_init__(self) -> None:
        if not self.strategies:
            raise ConfigError("strategies is empty: give at least one strategy")
        if len(set(self.strategies)) != len(self.strategies):
            raise ConfigError(f"strategies = {list(self.strategies)}: a strategy is repeated")
        folders = [_folder_name(label) for label in self.strategies]
        if len(set(folders)) != len(folders):
            raise ConfigError(
                f"strategies = {list(self.strategies)}: two labels share a folder name"
            )
        if self.block_size is not None and not (
            isinstance(self.block_size, int)
            and not isinstance(self.block_size, bool)
            and self.block_size >= 1
        ):
            raise ConfigError(f"block_size = {self.block_size!r}: must be an integer >= 1 or None")
        self.simulation_config()  # validates days, replicates, seed and time steps
        for label in self.strategies:
            self.strategy_for(label)  # validates the label, its learner and its options

    def _learner_defaults(self) -> dict[str, str | None]:
        return {"preset": self.preset, "engine": self.engine, "likelihood": self.likelihood}

    def learner_for(self, label: str) -> LearnerConfig | None:
        """The learner of strategy ``label`` (``None`` for the baselines).

        Raises:
            ConfigError: An invalid label or learner settings.
        """
        from engage.strategies import learner_from_label

        return learner_from_label(label, **self._learner_defaults())

    def strategy_for(self, label: str):
        """A fresh strategy for ``label``, with the study's learner settings as defaults.

        Raises:
            ConfigError: An invalid label, learner settings or strategy option.
        """
        from engage.strategies import strategy_from_label

        return strategy_from_label(label, **self._learner_defaults())

    def block_size_for(self, label: str) -> int:
        """Replicates per unit of work for strategy ``label`` (see ``block_size``)."""
        if self.block_size is not None:
            return self.block_size
        learner = self.learner_for(label)
        if learner is not None and learner.engine == "exact":
            return EXACT_BLOCK_SIZE
        return FAST_BLOCK_SIZE

    def simulation_config(self) -> SimulationConfig:
        """The per-unit :class:`~engage.simulation.SimulationConfig`."""
        return SimulationConfig(
            n_days=self.n_days,
            n_replicates=self.n_replicates,
            seed=self.seed,
            step_minutes=self.step_minutes,
            position_interval_minutes=self.position_interval_minutes,
        )

    def to_dict(self) -> dict:
        """A JSON-serialisable description (nested dataclasses become dicts)."""
        return json.loads(json.dumps(dataclasses.asdict(self), default=str))

    def identity(self) -> dict:
        """The fields that must match for results to be combined (all but :data:`_EXTENSIBLE`)."""
        return {k: v for k, v in self.to_dict().items() if k not in _EXTENSIBLE}

    def hash(self) -> str:
        """A short hash of :meth:`identity` (with the scenario file's content, if it is a file)."""
        identity = self.identity()
        path = Path(self.scenario)
        if path.is_file():
            identity["scenario_content"] = path.read_text()
        text = json.dumps(identity, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Unit:
    """One unit of work: a strategy and a block of replicates ``[start, stop)``."""

    strategy: str
    start: int
    stop: int

    @property
    def filename(self) -> str:
        """``<strategy folder>/replicates-<start>-<stop>.parquet``."""
        return f"{_folder_name(self.strategy)}/replicates-{self.start:05d}-{self.stop:05d}.parquet"

    @classmethod
    def from_path(cls, path: Path) -> Unit | None:
        """Parse a unit file's path (``None`` for anything else, e.g. temporary files)."""
        stem = path.name
        if not (stem.startswith("replicates-") and stem.endswith(".parquet")):
            return None
        try:
            start, stop = (int(x) for x in stem[len("replicates-") : -len(".parquet")].split("-"))
        except ValueError:
            return None
        return cls(path.parent.name, start, stop)


@dataclass
class StudyResult:
    """What :func:`run_study` did.

    Args:
        folder: The study folder.
        units_run: Units simulated by this call.
        units_skipped: Units found on disk and skipped.
        seconds: Wall time of this call.
        trials: Approaches simulated by this call.
    """

    folder: Path
    units_run: int = 0
    units_skipped: int = 0
    seconds: float = 0.0
    trials: int = 0
    success_rate: float = float("nan")
    per_strategy_seconds: dict[str, float] = field(default_factory=dict)


def _done_replicates(folder: Path, strategy: str) -> set[int]:
    done: set[int] = set()
    for path in (folder / _TRIALS / _folder_name(strategy)).glob("replicates-*.parquet"):
        unit = Unit.from_path(path)
        if unit is not None:
            done.update(range(unit.start, unit.stop))
    return done


def plan_units(config: StudyConfig, folder: str | Path | None = None) -> list[Unit]:
    """The units still to run: every missing replicate, in blocks of ``block_size_for(label)``.

    Blocks are aligned to multiples of the block size so that reruns find the same units.
    """
    units = []
    for strategy in config.strategies:
        done = _done_replicates(Path(folder), strategy) if folder is not None else set()
        size = config.block_size_for(strategy)
        for start in range(0, config.n_replicates, size):
            stop = min(start + size, config.n_replicates)
            missing = [r for r in range(start, stop) if r not in done]
            # a partly done block (e.g. after the study was extended) runs only what is missing,
            # as contiguous runs
            while missing:
                first = missing[0]
                last = first
                while last + 1 in missing:
                    last += 1
                units.append(Unit(strategy, first, last + 1))
                missing = [r for r in missing if r > last]
    return units


def run_unit(config: StudyConfig, unit: Unit, folder: str | Path) -> tuple[Unit, int, int, float]:
    """Simulate one unit and write its trials atomically; returns (unit, trials, successes, s).

    Runs in a worker process: it limits torch to one thread, because the study parallelises over
    processes and a thread pool per process would oversubscribe the cores.
    """
    import torch

    from engage.scenario_file import load_scenario

    torch.set_num_threads(1)
    start = time.perf_counter()
    scenario = load_scenario(config.scenario)
    strategy = config.strategy_for(unit.strategy)
    log = simulate(
        scenario,
        strategy,
        config.simulation_config(),
        replicates=range(unit.start, unit.stop),
    )
    log["strategy"] = pd.Categorical([unit.strategy] * len(log))
    path = Path(folder) / _TRIALS / unit.filename
    path.parent.mkdir(parents=True, exist_ok=True)
    write_log(log, path)
    return unit, len(log), int(log["success"].sum()), time.perf_counter() - start


def _check_manifest(config: StudyConfig, folder: Path) -> None:
    path = folder / _MANIFEST
    if not path.exists():
        if any((folder / _TRIALS).glob("*/replicates-*.parquet")):
            raise ConfigError(f"{folder}: holds trial files but no {_MANIFEST}; refusing to mix")
        return
    try:
        old = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ConfigError(f"{path}: unreadable manifest ({err})") from None
    if old.get("config_hash") != config.hash():
        old_identity = old.get("identity", {})
        new_identity = config.identity()
        differing = sorted(
            k
            for k in set(old_identity) | set(new_identity)
            if old_identity.get(k) != new_identity.get(k)
        )
        raise ConfigError(
            f"{folder} holds results of a different study (differs in: "
            f"{', '.join(differing) or 'scenario file content'}); use another --out folder"
        )


def _write_manifest(config: StudyConfig, folder: Path, result: StudyResult | None) -> None:
    from engage.report import run_provenance

    path = folder / _MANIFEST
    old = json.loads(path.read_text()) if path.exists() else {}
    manifest = {
        "config": config.to_dict(),
        "strategies": list(dict.fromkeys([*old.get("strategies", []), *config.strategies])),
        "identity": config.identity(),
        "config_hash": config.hash(),
        "provenance": run_provenance(),
        "created": old.get("created", time.strftime("%Y-%m-%dT%H:%M:%S")),
        "updated": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "complete": result is not None,
        "runs": old.get("runs", []),
    }
    if result is not None:
        manifest["runs"] = manifest["runs"] + [
            {
                "finished": manifest["updated"],
                "units_run": result.units_run,
                "units_skipped": result.units_skipped,
                "seconds": round(result.seconds, 2),
                "n_replicates": config.n_replicates,
            }
        ]
    fd, tmp = tempfile.mkstemp(prefix=".manifest.", dir=folder)
    with os.fdopen(fd, "w") as handle:
        json.dump(manifest, handle, indent=2)
    os.replace(tmp, path)


def _execute(
    config: StudyConfig,
    units: Sequence[Unit],
    folder: Path,
    workers: int,
    scheduler: str | None,
) -> Iterator[tuple[Unit, int, int, float]]:
    if scheduler is not None:
        from dask.distributed import Client, as_completed

        with Client(scheduler) as client:
            futures = [client.submit(run_unit, config, u, str(folder), pure=False) for u in units]
            for future in as_completed(futures):
                yield future.result()
        return
    if workers == 1:
        for unit in units:
            yield run_unit(config, unit, folder)
        return
    from joblib import Parallel, delayed

    parallel = Parallel(n_jobs=workers, return_as="generator_unordered", backend="loky")
    yield from parallel(delayed(run_unit)(config, u, str(folder)) for u in units)


def run_study(
    config: StudyConfig,
    folder: str | Path,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
) -> StudyResult:
    """Run (or resume) a study into ``folder``.

    Args:
        config: The study.
        folder: Output folder (created if missing). A folder holding a different study's results
            is refused.
        workers: Local worker processes (joblib); ignored with ``scheduler``.
        scheduler: Address of a Dask distributed scheduler, e.g. ``"tcp://10.0.0.5:8786"``.
        progress: Show a tqdm bar (units, ETA, running success rate).

    Returns:
        A :class:`StudyResult`.

    Raises:
        ConfigError: Invalid workers, or ``folder`` holds a different study.
    """
    if isinstance(workers, bool) or not (isinstance(workers, int) and workers >= 1):
        raise ConfigError(f"workers = {workers!r}: must be an integer >= 1")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    _check_manifest(config, folder)
    for stale in (folder / _TRIALS).glob("*/.*.tmp"):
        stale.unlink()  # temporaries of units that were in flight when a run was killed
    _write_manifest(config, folder, None)
    units = plan_units(config, folder)
    total_units = sum(
        len(range(0, config.n_replicates, config.block_size_for(label)))
        for label in config.strategies
    )
    result = StudyResult(folder=folder, units_skipped=max(total_units - len(units), 0))
    start = time.perf_counter()
    successes = 0
    bar = tqdm(total=len(units), desc="study", unit="unit", disable=not progress)
    for unit, trials, ok, seconds in _execute(config, units, folder, workers, scheduler):
        result.units_run += 1
        result.trials += trials
        successes += ok
        result.per_strategy_seconds[unit.strategy] = (
            result.per_strategy_seconds.get(unit.strategy, 0.0) + seconds
        )
        bar.update(1)
        bar.set_postfix(success=f"{successes / max(result.trials, 1):.3f}", last=unit.strategy)
    bar.close()
    result.seconds = time.perf_counter() - start
    result.success_rate = successes / result.trials if result.trials else float("nan")
    _write_manifest(config, folder, result)
    return result


def load_manifest(folder: str | Path) -> dict:
    """The manifest of a study folder.

    Raises:
        ConfigError: No manifest (not a study folder).
    """
    path = Path(folder) / _MANIFEST
    if not path.exists():
        raise ConfigError(f"{folder}: not a study folder (no {_MANIFEST})")
    return json.loads(path.read_text())


def load_study(folder: str | Path, strategies: Sequence[str] | None = None) -> pd.DataFrame:
    """All trials of a study, sorted by strategy (in the study's order), replicate and trial.

    Raises:
        ConfigError: ``folder`` is not a study folder or holds no trials.
    """
    manifest = load_manifest(folder)
    order = list(manifest.get("strategies", manifest["config"]["strategies"]))
    wanted = order if strategies is None else list(strategies)
    unknown = [s for s in wanted if s not in order]
    if unknown:
        raise ConfigError(f"{folder}: no strategy {unknown[0]!r} (the study has {order})")
    paths = sorted(
        p
        for name in wanted
        for p in (Path(folder) / _TRIALS / _folder_name(name)).glob("replicates-*.parquet")
        if Unit.from_path(p) is not None
    )
    if not paths:
        raise ConfigError(f"{folder}: no trial files yet (run the study first)")
    log = pd.concat([pd.read_parquet(p) for p in paths], ignore_index=True)
    log["strategy"] = pd.Categorical(log["strategy"].astype(str), categories=wanted)
    return log.sort_values(["strategy", "replicate", "trial"], kind="stable").reset_index(drop=True)
