"""``engage bench`` / ``make bench``: per-trial update paths, then whole studies, in one run.

:func:`main` prints :mod:`engage.bench.update_paths`' table, then times every study of
:data:`DEFAULT_STUDIES` (:mod:`engage.bench.studies`): the paper's strategy with the ``paper`` and
the ``fitted`` preset (refitted every day) and every other strategy of the report. With
``against`` (``make bench`` passes the main this work started from) each study also runs on that
revision's ``engage``, back to back with this one, and the table gives their ratio; with ``plot``
the whole studies are drawn too (:func:`engage.plots.bench.plot_study_comparison`).
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from tqdm.auto import tqdm

from engage.bench.studies import (
    StudyBench,
    bench_study,
    checkout_engage,
    format_comparison_table,
    format_study_table,
    median_run,
)
from engage.bench.update_paths import bench_update_paths, format_table

__all__ = ["DEFAULT_STUDIES", "PEAK_MEMORY_TARGET_GB", "main"]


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
    from engage.plots import write_figure
    from engage.plots.bench import plot_study_comparison

    fig = plot_study_comparison(new, old, against=against, memory_target_gb=PEAK_MEMORY_TARGET_GB)
    write_figure(fig, path, dpi=150, tight=False)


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
                results.append(median_run(runs["new"]))
                if against is not None:
                    pairs.append((median_run(runs["old"]), results[-1]))
            print()
            print(format_study_table(results))
            print()
            if pairs:
                assert against is not None  # pairs are measured only against a revision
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
