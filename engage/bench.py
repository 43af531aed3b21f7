"""``engage bench`` / ``make bench``: what one trial costs on each GP update path, in one run.

For one GP with the paper's hyperparameters, at ``n`` = 100, 400, 1600 existing trials, one step
is "add one trial, then predict mean and variance on 51 test distances at the current time". The
paths measured side by side:

- **GPyTorch rebuild** -- a new ``ExactGP`` on all ``n + 1`` trials, then predict (exact Cholesky
  settings, :func:`engage.surrogates.reference.exact_settings`);
- **BoTorch condition_on_observations** -- a ``SingleTaskGP`` conditioned on the new trial (chained
  from step to step, as a sequential loop would), then ``posterior``;
- **exact incremental** -- :class:`~engage.surrogates.ExactIncrementalGP`, one Cholesky row
  appended, grid prediction by the additive-kernel trick;
- **fast (HSGP)** -- :class:`~engage.surrogates.HilbertGP` with
  :data:`~engage.surrogates.PAPER_BASIS`, one replicate; and per replicate when 300
  replicates advance together (the way studies run it), with the paper basis and with
  :data:`~engage.surrogates.FITTED_BASIS` (the ``fitted`` preset's).

Each number is the median over ``repeats`` consecutive steps after a warm-up; ratios are to the
rebuild measured in the same run. Run with one thread per process (``make bench`` sets it).

Then whole studies (:func:`bench_study`): ``engage study`` at 300 replicates x 60 days for the
paper's strategy with the ``paper`` and the ``fitted`` preset (refitted every day) and every other
strategy of the report (:data:`DEFAULT_STUDIES`), each in its own process tree (one worker per
core), timed end to end, with trials per second, the peak memory of the whole tree (the sum of
every process's proportional set size, sampled every 0.25 s) and the success rate.

``--against REV`` (``make bench`` passes the main this work started from) runs each study on
that revision's ``engage`` too, just before this one's, in the same environment, and prints both
with their ratio (:func:`format_comparison_table`): on a shared machine, wall times from
different runs differ by more than the changes being measured.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from engage.errors import ConfigError

__all__ = [
    "DEFAULT_STUDIES",
    "BenchRow",
    "StudyBench",
    "bench_study",
    "bench_update_paths",
    "checkout_engage",
    "format_comparison_table",
    "format_study_table",
    "format_table",
    "main",
]

GRID_POINTS = 51


@dataclass(frozen=True)
class BenchRow:
    """One measured path at one ``n``: median seconds per step."""

    path: str
    n: int
    seconds: float


def _data(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    x = np.column_stack([rng.uniform(0, 12, n), rng.uniform(0, 5, n)])
    p = 0.9 * np.exp(-0.5 * ((x[:, 0] - 6) / 2) ** 2 - 0.5 * ((x[:, 1] - 2.5) / 1.5) ** 2)
    return x, (rng.random(n) < p).astype(float)


def _median_time(step: Callable[[int], None], repeats: int, warmup: int = 1) -> float:
    for i in range(warmup):
        step(i)
    times = []
    for i in range(warmup, warmup + repeats):
        start = time.perf_counter()
        step(i)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def bench_update_paths(
    sizes: Sequence[int] = (100, 400, 1600), repeats: int = 5, seed: int = 0
) -> list[BenchRow]:
    """Measure every path at every ``n``; see the module docstring."""
    from engage.surrogates import FITTED_BASIS, PAPER_BASIS, HilbertGP
    from engage.surrogates import PAPER_HYPERPARAMETERS as HP

    rng = np.random.default_rng(seed)
    grid = np.linspace(0.0, 5.0, GRID_POINTS)
    rows: list[BenchRow] = []
    for n in sizes:
        x, y = _data(n + repeats + 2, rng)
        rows += _bench_size(n, x, y, grid, repeats)

    # the fast engine's cost does not depend on n: measure it once, batched over 300 replicates,
    # with the paper preset's basis and the fitted preset's (sized for the whole fitting box)
    batch = 300
    active = np.ones(batch, dtype=bool)
    for name, basis in (("paper basis", PAPER_BASIS), ("fitted basis", FITTED_BASIS)):
        hsgp = HilbertGP(HP, basis=basis)
        hsgp.start(batch, 3, (0.0, 12.0), (0.0, 5.0))

        def batched(i: int, hsgp: HilbertGP = hsgp) -> None:
            pos = rng.integers(0, 3, batch)
            t = rng.uniform(0, 12, batch)
            y_new = rng.integers(0, 2, batch).astype(float)
            hsgp.observe(pos, t, rng.uniform(0, 5, batch), y_new, active)
            hsgp.predict_grid(t, grid)

        per_step = _median_time(batched, max(repeats, 20), warmup=3)
        label = f"fast HSGP, {name} M = {basis.n_features}, per replicate of {batch}"
        rows += [BenchRow(label, n, per_step / batch) for n in sizes]
    return rows


def _bench_size(
    n: int, x: np.ndarray, y: np.ndarray, grid: np.ndarray, repeats: int
) -> list[BenchRow]:
    """All single-GP paths at one ``n`` (trials ``0..n-1`` present, ``n + i`` added at step i)."""
    import torch
    from botorch.models import SingleTaskGP

    from engage.surrogates import PAPER_BASIS, ExactIncrementalGP, HilbertGP
    from engage.surrogates import PAPER_HYPERPARAMETERS as HP
    from engage.surrogates.reference import (
        PARAMETER_NAMES,
        exact_settings,
        reference_model,
        reference_predict,
    )

    def test(i: int) -> np.ndarray:
        return np.column_stack([np.full(GRID_POINTS, x[n + i, 0]), grid])

    def rebuild(i: int) -> None:
        reference_predict(x[: n + i + 1], y[: n + i + 1], HP, test(i))

    rows = [BenchRow("GPyTorch rebuild", n, _median_time(rebuild, repeats))]

    base = reference_model(x[:n], y[:n], HP)
    model = SingleTaskGP(
        torch.as_tensor(x[:n]),
        torch.as_tensor(y[:n, None]),
        likelihood=base.likelihood,
        covar_module=base.covar_module,
        mean_module=base.mean_module,
        outcome_transform=None,
    )
    model.initialize(
        **{k: torch.tensor(getattr(HP, f), dtype=torch.float64) for f, k in PARAMETER_NAMES.items()}
    )
    model.eval()
    state = {"model": model}
    with exact_settings():
        model.posterior(torch.as_tensor(test(0)))  # caches needed before conditioning

    def condition(i: int) -> None:
        k = n + i
        with exact_settings(), torch.no_grad():
            new = state["model"].condition_on_observations(
                torch.as_tensor(x[k : k + 1]), torch.as_tensor(y[k : k + 1, None])
            )
            posterior = new.posterior(torch.as_tensor(test(i)))
            _ = posterior.mean, posterior.variance  # force evaluation
        state["model"] = new

    rows.append(BenchRow("BoTorch condition_on_observations", n, _median_time(condition, repeats)))

    one = np.ones(1, dtype=bool)
    zero = np.zeros(1, dtype=np.int64)
    for label, surrogate in (
        ("exact incremental (engage)", ExactIncrementalGP(HP)),
        ("fast HSGP, 1 replicate (engage)", HilbertGP(HP, basis=PAPER_BASIS)),
    ):
        surrogate.start(1, 1, (0.0, 12.0), (0.0, 5.0))
        for j in range(n):
            surrogate.observe(zero, x[j : j + 1, 0], x[j : j + 1, 1], y[j : j + 1], one)
        surrogate.predict_grid(x[n : n + 1, 0], grid)

        def step(i: int, s=surrogate) -> None:
            k = n + i
            s.observe(zero, x[k : k + 1, 0], x[k : k + 1, 1], y[k : k + 1], one)
            s.predict_grid(x[k : k + 1, 0], grid)

        rows.append(BenchRow(label, n, _median_time(step, repeats)))
    return rows


def format_table(rows: Sequence[BenchRow]) -> str:
    """A Markdown table: one line per path, ms per step at each n, and the ratio to the rebuild."""
    sizes = sorted({r.n for r in rows})
    paths = list(dict.fromkeys(r.path for r in rows))
    cost = {(r.path, r.n): r.seconds for r in rows}
    header = "| path (one trial + 51-point prediction) | " + " | ".join(
        f"n={n} ms (× faster than rebuild)" for n in sizes
    )
    lines = [header + " |", "|---" * (len(sizes) + 1) + "|"]
    for path in paths:
        cells = []
        for n in sizes:
            seconds = cost[(path, n)]
            ratio = cost[("GPyTorch rebuild", n)] / seconds
            cells.append(
                f"{1e3 * seconds:.3f} ({ratio:.0f}×)"
                if ratio >= 1.5
                else f"{1e3 * seconds:.3f} ({ratio:.2f}×)"
            )
        lines.append(f"| {path} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


@dataclass(frozen=True)
class StudyBench:
    """One whole study, timed end to end.

    Attributes:
        strategy: The strategy label (e.g. ``paper-mixed:preset=fitted``).
        n_replicates: Replicates.
        n_days: Days per replicate.
        workers: Worker processes.
        seconds: Wall time of ``engage study``, process start to exit.
        trials: Approaches simulated.
        peak_memory_bytes: Peak physical memory of the study's process tree (summed PSS).
        success_rate: Share of the approaches that succeeded (two versions of the code should
            agree to within the study's Monte Carlo error).
    """

    strategy: str
    n_replicates: int
    n_days: int
    workers: int
    seconds: float
    trials: int
    peak_memory_bytes: int
    success_rate: float = float("nan")

    @property
    def trials_per_second(self) -> float:
        """Simulated approaches per second of wall time."""
        return self.trials / self.seconds


def _tree_memory(process) -> int:
    """Physical memory of a process tree: the sum of proportional set sizes (PSS).

    PSS splits each shared page (torch's libraries, mapped by every worker) among the processes
    sharing it, so the sum is what the tree occupies; a sum of resident sets counts them once per
    process. Falls back to RSS where PSS is not available.
    """
    import psutil

    total = 0
    for proc in [process, *process.children(recursive=True)]:
        try:
            info = proc.memory_full_info()
            total += getattr(info, "pss", info.rss)
        except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
            pass
    return total


def bench_study(
    strategy: str = "paper-mixed:preset=paper",
    n_replicates: int = 300,
    n_days: int = 60,
    workers: int | None = None,
    seed: int = 0,
    code: str | Path | None = None,
) -> StudyBench:
    """Run ``engage study`` in a fresh process into a temporary folder; time it, sample memory.

    Args:
        strategy: Strategy label (:mod:`engage.strategies.registry`), e.g.
            ``paper-mixed:preset=fitted``.
        n_replicates: Replicates.
        n_days: Days.
        workers: Worker processes (default: one per core).
        seed: Root seed.
        code: A folder holding another version of the ``engage`` package (see
            :func:`checkout_engage`), put first on the study's ``PYTHONPATH``; default: this one.

    Returns:
        The :class:`StudyBench`.

    Raises:
        RuntimeError: The study exited with an error (its stderr is in the message).
    """
    import psutil
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    workers = workers or os.cpu_count() or 1
    with tempfile.TemporaryDirectory(prefix="engage-bench-") as folder:
        argv = ["study", "--strategy", strategy, "--replicates", str(n_replicates)]
        argv += ["--days", str(n_days), "--seed", str(seed), "--out", folder]
        argv += ["--workers", str(workers), "--quiet"]
        command = f"import sys; from engage.cli import main; sys.exit(main({argv!r}))"
        env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
        env["MKL_NUM_THREADS"] = "1"
        if code is not None:
            env["PYTHONPATH"] = os.pathsep.join([str(code), env.get("PYTHONPATH", "")]).rstrip(
                os.pathsep
            )
        start = time.perf_counter()
        child = subprocess.Popen(
            [sys.executable, "-c", command],
            env=env,
            stderr=subprocess.PIPE,
            text=True,
            cwd=folder,  # not the caller's: ``-c`` puts the working folder first on sys.path
        )
        peak = [0]
        done = threading.Event()

        def sample() -> None:
            process = psutil.Process(child.pid)
            while not done.is_set():
                try:
                    peak[0] = max(peak[0], _tree_memory(process))
                except psutil.NoSuchProcess:
                    return
                done.wait(0.25)

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        _, stderr = child.communicate()
        seconds = time.perf_counter() - start
        done.set()
        sampler.join()
        if child.returncode != 0:
            raise RuntimeError(f"engage {' '.join(argv)} failed: {stderr.strip()[-2000:]}")
        trials = successes = 0
        for path in Path(folder, "trials").rglob("*.parquet"):
            success = pq.read_table(path, columns=["success"]).column("success")
            trials += len(success)
            successes += int(pc.sum(success).as_py() or 0)
    return StudyBench(
        strategy, n_replicates, n_days, workers, seconds, trials, peak[0], successes / trials
    )


def format_study_table(rows: Sequence[StudyBench]) -> str:
    """A Markdown table of whole-study wall times, trials per second and peak memory."""
    lines = [
        "| study | replicates × days | workers | wall s | trials | trials/s | peak memory GB |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.strategy} | {r.n_replicates} × {r.n_days} | {r.workers} | {r.seconds:.1f} | "
            f"{r.trials} | {r.trials_per_second:.0f} | {r.peak_memory_bytes / 1e9:.2f} |"
        )
    return "\n".join(lines)


def checkout_engage(ref: str, into: str | Path, repository: str | Path | None = None) -> Path:
    """Extract the ``engage`` package as it was at git revision ``ref`` into folder ``into``.

    ``git archive`` of the ``engage/`` folder only: no work tree, no worktree metadata. The
    folder can then be given to :func:`bench_study` as ``code``, so both versions run in the
    same environment (the same torch and the same machine, minutes apart).

    Args:
        ref: A commit, branch or tag of the repository.
        into: An existing folder; ``into/engage`` is written.
        repository: The git repository (default: the one holding this package).

    Returns:
        ``into``.

    Raises:
        ConfigError: ``ref`` is not a revision of the repository, or it has no ``engage/``.
    """
    import io
    import tarfile

    repository = Path(repository or Path(__file__).resolve().parent.parent)
    done = subprocess.run(
        ["git", "-C", str(repository), "archive", "--format=tar", ref, "engage"],
        capture_output=True,
    )
    if done.returncode != 0:
        message = done.stderr.decode(errors="replace").strip().splitlines()
        raise ConfigError(
            f"--against {ref!r}: not a revision with engage/ in {repository}"
            + (f" ({message[-1]})" if message else "")
        )
    with tarfile.open(fileobj=io.BytesIO(done.stdout)) as archive:
        archive.extractall(into, filter="data")
    return Path(into)


def _median_run(runs: Sequence[StudyBench]) -> StudyBench:
    """The run of median wall time (the upper median of an even count)."""
    return sorted(runs, key=lambda r: r.seconds)[len(runs) // 2]


def format_comparison_table(pairs: Sequence[tuple[StudyBench, StudyBench]], ref: str) -> str:
    """Markdown: each study on ``ref`` and on this code, measured in one run, with the ratio."""
    lines = [
        f"| study | replicates × days | wall s ({ref}) | wall s (this) | ratio | "
        f"trials/s ({ref}) | trials/s (this) | peak GB ({ref}) | peak GB (this) | "
        f"success ({ref}) | success (this) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for old, new in pairs:
        lines.append(
            f"| {new.strategy} | {new.n_replicates} × {new.n_days} | {old.seconds:.1f} | "
            f"{new.seconds:.1f} | {new.seconds / old.seconds:.2f}× | "
            f"{old.trials_per_second:.0f} | {new.trials_per_second:.0f} | "
            f"{old.peak_memory_bytes / 1e9:.2f} | {new.peak_memory_bytes / 1e9:.2f} | "
            f"{old.success_rate:.4f} | {new.success_rate:.4f} |"
        )
    return "\n".join(lines)


#: The studies ``engage bench`` times by default: the paper's strategy with both presets, then
#: every other strategy of the report (notebook 04), on the paper preset.
DEFAULT_STUDIES = (
    "paper-mixed:preset=paper",
    "paper-mixed:preset=fitted",
    "decaying-mixed:preset=paper",
    "ucb:preset=paper",
    "thompson:preset=paper",
    "paper-mixed:likelihood=bernoulli,preset=paper",
    "random",
    "oracle",
)


#: The paper study's peak-memory target (GB), the dashed line of ``--plot``'s memory panel.
PEAK_MEMORY_TARGET_GB = 1.5


def _write_figure(
    path: str | Path,
    new: Sequence[StudyBench],
    old: Sequence[StudyBench] | None,
    against: str | None,
) -> None:
    """Draw the whole studies (:func:`~engage.plots.bench.plot_study_comparison`) into ``path``."""
    import io

    from engage.files import atomic_write
    from engage.plots.bench import plot_study_comparison

    fig = plot_study_comparison(new, old, against=against, memory_target_gb=PEAK_MEMORY_TARGET_GB)
    buffer = io.BytesIO()
    fig.savefig(buffer, format=Path(path).suffix[1:], dpi=150)
    atomic_write(path, buffer.getvalue())


def main(
    sizes: Sequence[int] = (100, 400, 1600),
    repeats: int = 5,
    studies: Sequence[str] = DEFAULT_STUDIES,
    n_replicates: int = 300,
    n_days: int = 60,
    workers: int | None = None,
    against: str | None = None,
    rounds: int = 1,
    plot: str | Path | None = None,
) -> int:
    """Print the benchmark (``engage bench``): per-trial paths, then whole studies.

    With ``against`` (a git revision), each study runs on that revision's ``engage``
    (:func:`checkout_engage`) and on this one, back to back, ``rounds`` times (the order
    alternating, so a drift of the machine falls on both), and the table gives the median of
    each and their ratio: on a shared machine only ratios measured in one run mean anything.
    With ``plot`` (a ``.png``, ``.svg`` or ``.pdf`` path), the whole studies are also drawn there
    (:func:`engage.plots.bench.plot_study_comparison`, the peak-memory target
    :data:`PEAK_MEMORY_TARGET_GB` marked), written atomically once every study has run.
    """
    import torch

    torch.set_num_threads(1)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="engage-against-") as old_code:
        if against is not None:
            checkout_engage(against, old_code)  # refused before anything is timed
        if sizes:
            rows = bench_update_paths(sizes, repeats)
            print(
                "## GP update paths: one trial, then predict 51 distances (median of",
                repeats,
                "steps)",
            )
            print()
            print(format_table(rows))
            print()
        if studies:
            print(f"## Whole studies: engage study, {n_replicates} replicates × {n_days} days")
            print()
            results, pairs = [], []
            for label in tqdm(studies, desc="studies", unit="study", leave=False):
                runs: dict[str, list[StudyBench]] = {"old": [], "new": []}
                for r in range(rounds if against is not None else 1):
                    order = ("old", "new") if r % 2 == 0 else ("new", "old")
                    for side in order if against is not None else ("new",):
                        code = old_code if side == "old" else None
                        run = bench_study(label, n_replicates, n_days, workers, code=code)
                        runs[side].append(run)
                        where = f" at {against}" if side == "old" else ""
                        print(f"- {label}{where}: {runs[side][-1].seconds:.1f} s", flush=True)
                results.append(_median_run(runs["new"]))
                if against is not None:
                    pairs.append((_median_run(runs["old"]), results[-1]))
            print()
            print(format_study_table(results))
            print()
            if pairs:
                print(f"## This code against {against}, measured in this run (median of {rounds})")
                print()
                print(format_comparison_table(pairs, against))
                print()
            if plot is not None:
                _write_figure(plot, results, [old for old, _ in pairs] or None, against)
                print(f"figure: {plot}")
                print()
    elapsed = time.perf_counter() - start
    print(f"torch threads: {torch.get_num_threads()}; benchmark wall time {elapsed:.1f} s")
    return 0
