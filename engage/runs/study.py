"""Studies: replicates x strategies, reproducible, parallel, persisted to Parquet, resumable.

A study runs every strategy of a :class:`StudyConfig` for ``n_replicates`` robots x ``n_days`` days
and writes one Parquet file per *unit of work* -- a strategy and a contiguous block of replicates,
simulated together in one process (batched along the replicate axis) -- under ``DIR/trials/``,
with ``DIR/manifest.json`` describing the whole configuration.

- **Reproducible.** Replicate ``r`` of strategy ``s`` is seeded from ``(seed, s, r)`` (see
  :func:`engage.runs.simulation.replicate_generators`), so its trials do not depend on the block it
  ran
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
  (:class:`~engage.system.errors.ConfigError`), never mixed.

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
import json
import time
import warnings
from collections.abc import Generator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from engage.runs.logs import parquet_bytes
from engage.runs.manifest import (
    MANIFEST,
    TRIALS,
    Manifest,
    UnitName,
    UnitProblem,
    UnitRecord,
    check_units,
    folder_of,
    read_manifest,
    replicates_done,
    strategy_folder,
    unit_files,
    write_manifest,
)
from engage.runs.provenance import run_provenance
from engage.runs.simulation import SimulationConfig, simulate
from engage.surrogates.presets import LearnerConfig
from engage.system.clock import utc_timestamp
from engage.system.errors import (
    ConfigError,
    StudyIntegrityError,
    StudyIntegrityWarning,
    StudyInterruptedError,
)
from engage.system.files import (
    atomic_write,
    check_writable,
    json_digest,
    remove_temporaries,
    sha256,
    storage_error,
)
from engage.system.interrupts import Interrupt, ignore_interrupts, stop_on_signals
from engage.system.validation import Integer, check
from engage.world.scenario import Scenario
from engage.world.scenario_file import save_scenario

__all__ = [
    "EXACT_BLOCK_SIZE",
    "FAST_BLOCK_SIZE",
    "StudyConfig",
    "StudyResult",
    "StudyVerification",
    "Unit",
    "UnitOutcome",
    "check_study_folder",
    "load_manifest",
    "load_study",
    "plan_units",
    "run_study",
    "run_unit",
    "run_world_study",
    "verify_study",
]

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
        step_minutes: ``Delta t`` (see :class:`~engage.runs.simulation.SimulationConfig`).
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
        folders = [strategy_folder(label) for label in self.strategies]
        if len(set(folders)) != len(folders):
            raise ConfigError(
                f"strategies = {list(self.strategies)}: two labels share a folder name"
            )
        check("block_size", self.block_size, Integer(1, allow_none=True))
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
        """The per-unit :class:`~engage.runs.simulation.SimulationConfig`."""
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
        return json_digest(identity)[:16]


@dataclass(frozen=True)
class Unit:
    """One unit of work: a strategy and a block of replicates ``[start, stop)``."""

    strategy: str
    start: int
    stop: int

    @property
    def filename(self) -> str:
        """``<strategy folder>/replicates-<start>-<stop>.parquet`` (:class:`UnitName`)."""
        return str(UnitName(strategy_folder(self.strategy), self.start, self.stop))

    @classmethod
    def from_path(cls, path: Path) -> Unit | None:
        """The unit of a unit file's path (``None`` for anything else, e.g. temporary files).

        Its ``strategy`` is the file's strategy folder (the label itself for a plain name).
        """
        name = UnitName.parse(path)
        return None if name is None else cls(name.folder, name.start, name.stop)


@dataclass
class StudyResult:
    """What :func:`run_study` did.

    Args:
        folder: The study folder.
        units_run: Units simulated by this call.
        units_skipped: Units found on disk and skipped.
        seconds: Wall time of this call.
        trials: Approaches simulated by this call.
        success_rate: Successes per approach over this call's trials.
        per_strategy_seconds: Worker seconds per strategy label.
        recomputed: The unit files found damaged, missing or unrecorded, and recomputed (one
            line each: the file and why).
    """

    folder: Path
    units_run: int = 0
    units_skipped: int = 0
    seconds: float = 0.0
    trials: int = 0
    success_rate: float = float("nan")
    per_strategy_seconds: dict[str, float] = field(default_factory=dict)
    recomputed: list[str] = field(default_factory=list)


def plan_units(config: StudyConfig, folder: str | Path | None = None) -> list[Unit]:
    """The units still to run: every replicate not in a recorded unit, in blocks.

    A replicate counts as done when a unit file covering it is recorded in ``folder``'s
    manifest (checksums are verified by :func:`run_study` before it plans). Blocks of
    ``block_size_for(label)`` are aligned to multiples of the block size so that reruns find the
    same units.
    """
    manifest = read_manifest(folder) if folder is not None else None
    units = []
    for strategy in config.strategies:
        folder_name = strategy_folder(strategy)
        done = manifest.done_replicates(folder_name) if manifest is not None else set()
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


@dataclass(frozen=True)
class UnitOutcome:
    """What :func:`run_unit` did.

    Args:
        unit: The unit.
        trials: Approaches simulated.
        successes: Approaches that succeeded.
        seconds: Wall time in the worker.
        record: The written file's size and SHA-256, for the manifest.
    """

    unit: Unit
    trials: int
    successes: int
    seconds: float
    record: UnitRecord


def run_unit(config: StudyConfig, unit: Unit, folder: str | Path) -> UnitOutcome:
    """Simulate one unit and write its trials atomically, with the file's size and SHA-256.

    Runs in a worker process: it limits torch to one thread, because the study parallelises over
    processes and a thread pool per process would oversubscribe the cores. The checksum is of the
    bytes written, computed before the rename, so the manifest records what the unit produced.

    Raises:
        StorageError: The unit file could not be written (nothing is left behind).
    """
    import torch

    from engage.world.scenario_file import load_scenario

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
    log["strategy"] = pd.Categorical.from_codes(np.zeros(len(log), np.int8), [unit.strategy])
    path = Path(folder) / TRIALS / unit.filename
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise storage_error(path.parent, err, "cannot create folder") from None
    data = parquet_bytes(log)
    atomic_write(path, data)
    return UnitOutcome(
        unit=unit,
        trials=len(log),
        successes=int(log["success"].sum()),
        seconds=time.perf_counter() - start,
        record=UnitRecord(len(data), sha256(data)),
    )


def check_study_folder(folder: str | Path, name: str = "study folder") -> Path:
    """``folder`` as a path, refusing an empty name (an unset shell variable) and a file.

    Args:
        folder: The study folder.
        name: What to call it in the message (the command line: ``"--out"``).

    Raises:
        ConfigError: Naming ``name`` and the value.
    """
    if not str(folder).strip():
        raise ConfigError(f"{name} {str(folder)!r}: empty (an unset variable?); give a folder name")
    path = Path(folder)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{name} {str(folder)!r}: is a file, not a folder; give a folder")
    return path


def _nearest_existing(path: Path) -> Path:
    """The nearest folder above ``path`` that exists (where ``path`` would be created)."""
    for parent in path.absolute().parents:
        if parent.exists():
            return parent
    return Path("/")


def _check_same_study(config: StudyConfig, folder: Path, old: Manifest | None) -> None:
    """Refuse a folder that holds another study's results (or unlisted trial files)."""
    if old is None:
        if unit_files(folder):
            raise ConfigError(f"{folder}: holds trial files but no {MANIFEST}; refusing to mix")
        return
    if old.config_hash != config.hash():
        old_identity = old.identity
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


def _connect(scheduler: str):
    """A Dask client of ``scheduler``, connected before anything is written."""
    from dask.distributed import Client

    try:
        return Client(scheduler, timeout="10s")
    except (ValueError, TypeError, OSError, TimeoutError) as err:
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ConfigError(
            f"scheduler {scheduler!r}: cannot connect to a Dask scheduler there ({reason}); give "
            "its address, e.g. tcp://10.0.0.5:8786"
        ) from None


def _dask_outcomes(
    client, config: StudyConfig, units: Sequence[Unit], folder: Path
) -> Generator[UnitOutcome, None, None]:
    """Run ``units`` on a Dask cluster; a worker that dies has its tasks rerun by the scheduler.

    Stopping early (an interrupt) cancels the tasks not yet finished.
    """
    from dask.distributed import as_completed

    futures = [client.submit(run_unit, config, u, str(folder), pure=False) for u in units]
    try:
        for future in as_completed(futures):
            yield future.result()
    finally:
        client.cancel(futures)


def _local_outcomes(
    config: StudyConfig, units: Sequence[Unit], folder: Path, workers: int
) -> Generator[UnitOutcome, None, None]:
    """Run ``units`` here (``workers == 1``) or in joblib worker processes.

    Stopping early (an interrupt) terminates the worker processes: joblib aborts when its
    generator is closed.
    """
    if workers == 1:
        for unit in units:
            yield run_unit(config, unit, folder)
        return
    from joblib import Parallel, delayed
    from joblib.parallel import LokyBackend

    # The workers ignore SIGINT (Ctrl-C reaches the whole group): the parent stops them.
    backend = LokyBackend(initializer=ignore_interrupts)
    parallel = Parallel(n_jobs=workers, return_as="generator_unordered", backend=backend)
    outcomes = parallel(delayed(run_unit)(config, u, str(folder)) for u in units)
    try:
        yield from outcomes
    finally:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # joblib warns that its generator exited early
            outcomes.close()


#: joblib's warning when an exception leaves its generator with tasks still running.
_JOBLIB_CANCELLED = r"\d+ tasks which were still being processed by the workers have been cancelled"


def _remove_unrecorded(folder: Path, manifest: Manifest) -> None:
    """Remove unit files a stopped worker finished after the study stopped recording.

    A worker can rename its finished file into place in the moment between the interrupt and its
    end; the parent never recorded it, so the folder keeps exactly the recorded units.
    """
    _, problems = check_units(folder, manifest)
    for problem in problems:
        if problem.reason == "not in the manifest":
            (folder / TRIALS / problem.name).unlink(missing_ok=True)


def _recompute(folder: Path, problems: Sequence[UnitProblem]) -> None:
    """Report each damaged unit (a ``StudyIntegrityWarning``) and remove it."""
    for problem in problems:
        warnings.warn(f"{folder}/{problem}; recomputing it", StudyIntegrityWarning, stacklevel=4)
        path = folder / TRIALS / problem.name
        try:
            path.unlink(missing_ok=True)
        except OSError as err:
            raise storage_error(path, err, "cannot remove a damaged unit") from None


def run_study(
    config: StudyConfig,
    folder: str | Path,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
) -> StudyResult:
    """Run (or resume) a study into ``folder``.

    Before any work, everything that can be checked is: the folder name (not empty, not a
    file), that it holds this study or nothing, that it and its manifest are writable, and the
    scheduler (connected to). Then every unit file already there is checked against the
    manifest's size and SHA-256: a damaged, missing or unrecorded one is reported (a
    :class:`~engage.system.errors.StudyIntegrityWarning`) and recomputed. Each finished unit is
    recorded in the manifest as it lands.

    SIGINT or SIGTERM stops the workers, removes partial files, keeps (and has recorded) every
    finished unit, and raises :class:`~engage.system.errors.StudyInterruptedError`; running the
    study again resumes it.

    Args:
        config: The study.
        folder: Output folder (created if missing). A folder holding a different study's results
            is refused.
        workers: Local worker processes (joblib); ignored with ``scheduler``.
        scheduler: Address of a Dask distributed scheduler, e.g. ``"tcp://10.0.0.5:8786"``. A
            worker lost mid-study has its units rerun by the scheduler; results are unchanged.
        progress: Show a tqdm bar (units, ETA, running success rate).

    Returns:
        A :class:`StudyResult`.

    Raises:
        ConfigError: Invalid workers, folder or scheduler, or ``folder`` holds a different study.
        StudyIntegrityError: The manifest is damaged (not valid JSON).
        StorageError: The folder or its manifest is read-only, or a write failed (a full disk);
            everything written before stays intact and recorded.
        StudyInterruptedError: SIGINT or SIGTERM arrived.
    """
    check("workers", workers, Integer(1))
    folder = check_study_folder(folder)
    old = read_manifest(folder) if folder.is_dir() else None
    _check_same_study(config, folder, old)
    check_writable(folder if folder.exists() else _nearest_existing(folder), "folder")
    check_writable(folder / MANIFEST, "study's manifest")
    check_writable(folder / TRIALS, "study's trials folder")
    client = _connect(scheduler) if scheduler is not None else None
    try:
        return _run(config, folder, old, workers, client, progress)
    finally:
        if client is not None:
            client.close()


def _run(
    config: StudyConfig, folder: Path, old: Manifest | None, workers: int, client, progress: bool
) -> StudyResult:

    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise storage_error(folder, err, "cannot create folder") from None
    remove_temporaries(folder / TRIALS)  # left by units in flight when a run was killed
    folders = [strategy_folder(label) for label in config.strategies]
    good, problems = check_units(folder, old, folders)
    _recompute(folder, problems)
    now = utc_timestamp()
    others = {n: r for n, r in (old.units if old else {}).items() if folder_of(n) not in folders}
    manifest = Manifest(
        config=config.to_dict(),
        identity=config.identity(),
        config_hash=config.hash(),
        strategies=list(dict.fromkeys([*(old.strategies if old else []), *config.strategies])),
        provenance=run_provenance(),
        created=old.created if old else now,
        updated=now,
        complete=False,
        runs=old.runs if old else [],
        units={**others, **good},
    )
    write_manifest(folder, manifest)
    units = plan_units(config, folder)
    total_units = len(good) + len(units)
    result = StudyResult(
        folder=folder, units_skipped=len(good), recomputed=[str(p) for p in problems]
    )
    start = time.perf_counter()
    successes = 0
    bar = tqdm(total=len(units), desc="study", unit="unit", disable=not progress)
    outcomes = (
        _dask_outcomes(client, config, units, folder)
        if client is not None
        else _local_outcomes(config, units, folder, workers)
    )
    try:
        with stop_on_signals(), warnings.catch_warnings():
            # An interrupt reaches joblib's generator first, which warns that it cancelled the
            # tasks still running; the study says so itself, in one line.
            warnings.filterwarnings("ignore", _JOBLIB_CANCELLED, UserWarning)
            for outcome in outcomes:
                manifest.units[outcome.unit.filename] = outcome.record
                manifest.updated = utc_timestamp()
                write_manifest(folder, manifest)
                result.units_run += 1
                result.trials += outcome.trials
                successes += outcome.successes
                label = outcome.unit.strategy
                result.per_strategy_seconds[label] = (
                    result.per_strategy_seconds.get(label, 0.0) + outcome.seconds
                )
                bar.update(1)
                bar.set_postfix(success=f"{successes / max(result.trials, 1):.3f}", last=label)
    except Interrupt as stop:
        outcomes.close()  # stops the workers before their partial files are removed
        remove_temporaries(folder / TRIALS)
        _remove_unrecorded(folder, manifest)
        done = len(good) + result.units_run
        raise StudyInterruptedError(
            f"interrupted by {stop.name}: {done} of {total_units} units done and kept in "
            f"{folder}; run the study again (the same command) to resume",
            stop.signal_number,
        ) from None
    finally:
        outcomes.close()
        bar.close()
    remove_temporaries(folder / TRIALS)  # a lost Dask worker's partial file
    result.seconds = time.perf_counter() - start
    result.success_rate = successes / result.trials if result.trials else float("nan")
    manifest.complete = True
    manifest.runs = manifest.runs + [
        {
            "finished": manifest.updated,
            "units_run": result.units_run,
            "units_skipped": result.units_skipped,
            "units_recomputed": len(problems),
            "seconds": round(result.seconds, 2),
            "n_replicates": config.n_replicates,
        }
    ]
    write_manifest(folder, manifest)
    return result


def run_world_study(
    config: StudyConfig,
    world: Scenario,
    world_file: str | Path,
    folder: str | Path,
    workers: int = 1,
    strategies: Sequence[str] | None = None,
) -> pd.DataFrame:
    """One study in a world given in code: the world written to a file, the study run, its log.

    ``world`` is saved to ``world_file`` (:func:`~engage.world.scenario_file.save_scenario`:
    unchanged if it already holds it), ``config`` runs with that file as its scenario into
    ``folder`` (resuming what is done), and the trials are loaded. The sensitivity study (one
    study per reading's world) and the ranking across worlds (one per world) run through it.

    Args:
        config: The study; its ``scenario`` is replaced by ``world_file``.
        world: The world.
        world_file: Where the world's TOML goes; the study's identity records this path as
            given, so give the same one to resume.
        folder: The study folder.
        workers: Local worker processes.
        strategies: Load only these strategies (default: all).

    Returns:
        :func:`load_study` of the folder.
    """
    path = save_scenario(world, world_file)
    run_study(dataclasses.replace(config, scenario=str(path)), folder, workers, progress=False)
    return load_study(folder, strategies)


def load_manifest(folder: str | Path) -> Manifest:
    """The manifest of a study folder.

    Raises:
        ConfigError: No manifest (not a study folder).
        StudyIntegrityError: The manifest is damaged.
    """
    manifest = read_manifest(folder)
    if manifest is None:
        raise ConfigError(f"{folder}: not a study folder (no {MANIFEST})")
    return manifest


def load_study(folder: str | Path, strategies: Sequence[str] | None = None) -> pd.DataFrame:
    """All trials of a study, sorted by strategy (in the study's order), replicate and trial.

    Every unit file read is first checked against the manifest's size and SHA-256.

    Raises:
        ConfigError: ``folder`` is not a study folder or holds no trials.
        StudyIntegrityError: A unit file is truncated, altered, missing or not in the manifest
            (each named); rerunning the study recomputes them.
    """
    manifest = load_manifest(folder)
    order = list(manifest.strategies)
    wanted = order if strategies is None else list(strategies)
    unknown = [s for s in wanted if s not in order]
    if unknown:
        raise ConfigError(f"{folder}: no strategy {unknown[0]!r} (the study has {order})")
    good, problems = check_units(folder, manifest, [strategy_folder(name) for name in wanted])
    if problems:
        shown = "; ".join(str(p) for p in problems[:3])
        more = f" (and {len(problems) - 3} more)" if len(problems) > 3 else ""
        raise StudyIntegrityError(
            f"{folder}: {len(problems)} unit file(s) cannot be used: {shown}{more}; run the "
            f"study again to recompute them (engage study verify {folder} lists them all)"
        )
    if not good:
        raise ConfigError(f"{folder}: no trial files yet (run the study first)")
    root = Path(folder) / TRIALS
    log = pd.concat([pd.read_parquet(root / name) for name in sorted(good)], ignore_index=True)
    log["strategy"] = pd.Categorical(log["strategy"].astype(str), categories=wanted)
    return log.sort_values(["strategy", "replicate", "trial"], kind="stable").reset_index(drop=True)


@dataclass
class StudyVerification:
    """What :func:`verify_study` found in a study folder.

    Args:
        folder: The study folder.
        strategies: Its strategy labels, in the study's order.
        n_replicates: Replicates per strategy in its latest configuration.
        good: Unit files matching the manifest (name relative to ``trials/`` -> record).
        problems: Unit files that cannot be used, each with why.
        temporaries: Partial files left by a killed run (removed by the next run; harmless).
        done: Replicates per strategy covered by good units.
    """

    folder: Path
    strategies: list[str]
    n_replicates: int
    good: dict[str, UnitRecord]
    problems: list[UnitProblem]
    temporaries: list[str]
    done: dict[str, int]

    @property
    def ok(self) -> bool:
        """No unit file is damaged, missing or unrecorded."""
        return not self.problems

    def to_dict(self) -> dict:
        """A JSON-serialisable summary."""
        return {
            "folder": str(self.folder),
            "ok": self.ok,
            "units_ok": len(self.good),
            "problems": [{"file": f"{TRIALS}/{p.name}", "reason": p.reason} for p in self.problems],
            "temporaries": self.temporaries,
            "replicates_done": self.done,
            "n_replicates": self.n_replicates,
        }

    def lines(self) -> list[str]:
        """A human-readable report, one line per strategy and per problem."""
        out = [f"{self.folder}: {len(self.strategies)} strategies, {self.n_replicates} replicates"]
        for label in self.strategies:
            here = strategy_folder(label)
            units = sum(folder_of(name) == here for name in self.good)
            bad = [p for p in self.problems if folder_of(p.name) == here]
            done = self.done[label]
            state = "complete" if done >= self.n_replicates else "incomplete"
            out.append(
                f"  {label}: {units} unit(s) ok, {len(bad)} damaged; replicates done "
                f"{done} of {self.n_replicates} ({state})"
            )
            out.extend(f"    {p}" for p in bad)
        if self.temporaries:
            out.append(f"  {len(self.temporaries)} partial file(s) of a killed run (harmless)")
        if self.ok:
            out.append("ok: every unit file matches the manifest's size and SHA-256")
        else:
            out.append(
                f"{len(self.problems)} unit file(s) cannot be used; run the study again (the same "
                "command) to recompute them"
            )
        return out


def verify_study(folder: str | Path) -> StudyVerification:
    """Check every unit file of a study folder against its manifest, without running anything.

    Example:
        >>> import tempfile
        >>> folder = tempfile.mkdtemp()
        >>> config = StudyConfig(strategies=("random",), n_replicates=2, n_days=1)
        >>> _ = run_study(config, folder, progress=False)
        >>> verify_study(folder).ok
        True

    Raises:
        ConfigError: ``folder`` is not a study folder.
        StudyIntegrityError: Its manifest is damaged.
    """
    folder = Path(folder)
    manifest = load_manifest(folder)
    strategies = list(manifest.strategies)
    good, problems = check_units(folder, manifest)
    known = {strategy_folder(label) for label in strategies}
    problems += [  # a unit recorded for a strategy the manifest does not list
        UnitProblem(name, "recorded for a strategy the study does not have")
        for name in good
        if folder_of(name) not in known
    ]
    good = {name: r for name, r in good.items() if folder_of(name) in known}
    temporaries = sorted(
        p.relative_to(folder).as_posix() for p in (folder / TRIALS).glob("*/.*.tmp")
    )
    return StudyVerification(
        folder=folder,
        strategies=strategies,
        n_replicates=int(manifest.config.get("n_replicates", 0)),
        good=good,
        problems=sorted(problems, key=lambda p: p.name),
        temporaries=temporaries,
        done={label: len(replicates_done(good, strategy_folder(label))) for label in strategies},
    )
