"""Whole studies timed end to end, and the same studies on an older revision of engage.

:func:`bench_study` runs ``engage study`` (300 replicates x 60 days by default) in its own process
tree (one worker per core), timed from process start to exit, with trials per second, the peak
memory of the whole tree (the sum of every process's proportional set size, sampled every
0.25 s) and the success rate.

:func:`checkout_engage` extracts another revision's ``engage/`` so that :func:`bench_study` can run
it in the same environment (``--against REV``), and :func:`format_comparison_table` prints both
with their ratio: on a shared machine, wall times from different runs differ by more than the
changes being measured.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from engage.system.errors import ConfigError

__all__ = [
    "StudyBench",
    "bench_study",
    "checkout_engage",
    "format_comparison_table",
    "format_study_table",
    "median_run",
]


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
        env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
        env["MKL_NUM_THREADS"] = "1"
        if code is not None:
            env["PYTHONPATH"] = os.pathsep.join([str(code), env.get("PYTHONPATH", "")]).rstrip(
                os.pathsep
            )
        start = time.perf_counter()
        child = subprocess.Popen(
            [sys.executable, "-m", "engage.cli", *argv],
            env=env,
            stderr=subprocess.PIPE,
            text=True,
            cwd=folder,  # not the caller's: ``-m`` puts the working folder first on sys.path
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

    repository = Path(repository or Path(__file__).resolve().parents[2])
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


def median_run(runs: Sequence[StudyBench]) -> StudyBench:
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
