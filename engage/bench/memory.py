"""Resident memory over many replicates run one after another in one process: is there a leak?

Use :func:`memory_profile` to check that a long-lived process -- a study worker running unit after
unit (:func:`engage.runs.study.run_unit`), a notebook, a sweep -- does not grow as it runs
replicates: for each strategy label it builds the strategy from the label and simulates one
replicate per call, replicate after replicate, as a study worker does, and records the process's
resident set size (RSS) every ``every`` replicates, after ``gc.collect()`` and glibc's
``malloc_trim(0)`` (so that freed memory the allocator keeps for reuse is not counted, and cannot
hide a leak). :func:`memory_summary` reduces that to one row per label: the RSS after the
``every``-th replicate (the baseline: by then the imports, first-use allocations and the allocator's
pools are in place) and after the last, the growth between them, and the least-squares slope in KB
per replicate. A leak of ``k`` KB per replicate shows as a slope of about ``k`` and a growth of
about ``k (n - every)`` KB; without one both stay near 0.

Run ``python -m engage.bench.memory`` to print the table for :data:`DEFAULT_LABELS`, 300 replicates
of one paper day each (``--help`` lists the options; about 12 minutes on 2 cores, 5 of them the
exact engine's BoTorch fits).

GPyTorch and BoTorch have known leaks in long loops (autograd graphs or caches kept alive by a
model, settings contexts left entered); engage builds a fresh GPyTorch model per fit
(:func:`engage.surrogates.fitting.exact.fit_exact`) and a fresh BoTorch acquisition per decision
(:class:`~engage.strategies.ucb.UCBStrategy`) and keeps neither. Measured (2 cores, 300 replicates
of one paper day each, about 82 trials each), RSS after replicate 10 -> after replicate 300:

- ``paper-mixed``: 355.52 -> 355.90 MiB (+0.38 MiB, 1.2 KB per replicate; over 1,000
  replicates the RSS levels off: +0.13 MiB from replicate 50 to 1,000);
- ``paper-mixed:engine=exact``: 356.25 -> 356.28 MiB (+0.03 MiB, 0.1 KB);
- ``paper-mixed:preset=fitted``: 363.07 -> 363.11 MiB (+0.04 MiB, 0.1 KB);
- ``paper-mixed:preset=fitted,engine=exact``: 402.31 -> 402.63 MiB (+0.32 MiB, 0.8 KB);
- ``ucb:preset=paper``: 402.75 -> 402.59 MiB (-0.15 MiB, -0.5 KB).

Example:
    >>> profile = memory_profile(["paper-mixed"], n_replicates=4, every=2, arrival_scale=0.05)
    >>> profile[["label", "replicates"]].values.tolist()
    [['paper-mixed', 2], ['paper-mixed', 4]]
    >>> summary = memory_summary(profile)
    >>> summary.columns.tolist()[:4]
    ['label', 'replicates', 'trials_per_replicate', 'rss_first_mb']
    >>> bool(abs(summary["growth_mb"].iloc[0]) < 100.0)
    True
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import psutil

from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies.registry import parse_label, strategy_from_label
from engage.system.errors import ConfigError
from engage.system.heap import release_free_memory
from engage.system.validation import Integer, check
from engage.world.scenario import Scenario
from engage.world.scenario_file import load_scenario

__all__ = [
    "DEFAULT_LABELS",
    "PROFILE_COLUMNS",
    "SUMMARY_COLUMNS",
    "memory_profile",
    "memory_summary",
]

#: What ``python -m engage.bench.memory`` measures: the paper preset and the fitted preset (refitted
#   at
#: the end of every day: the weight-space Newton fit, BoTorch's ``fit_gpytorch_mll``) on the fast
#: and on the exact engine, and GP-UCB (BoTorch's ``UpperConfidenceBound`` at every decision).
DEFAULT_LABELS = (
    "paper-mixed",
    "paper-mixed:engine=exact",
    "paper-mixed:preset=fitted",
    "paper-mixed:preset=fitted,engine=exact",
    "ucb:preset=paper",
)

#: Columns of :func:`memory_profile`'s table.
PROFILE_COLUMNS = ("label", "replicates", "trials", "rss_mb", "seconds")
#: Columns of :func:`memory_summary`'s table.
SUMMARY_COLUMNS = (
    "label",
    "replicates",
    "trials_per_replicate",
    "rss_first_mb",
    "rss_last_mb",
    "growth_mb",
    "slope_kb_per_replicate",
    "seconds",
)

_MB = 2.0**20


def scaled_arrivals(scenario: Scenario, factor: float) -> Scenario:
    """``scenario`` with every arrival rate multiplied by ``factor`` (fewer or more people a day).

    Raises:
        ConfigError: ``factor`` is not a finite number > 0.
    """
    if not (isinstance(factor, int | float) and math.isfinite(factor) and factor > 0):
        raise ConfigError(f"arrival_scale = {factor!r}: must be a finite number > 0")
    arrivals = scenario.arrivals
    rates = tuple(rate * factor for rate in arrivals.rates)
    return dataclasses.replace(scenario, arrivals=dataclasses.replace(arrivals, rates=rates))


def _rss_mb(process: psutil.Process, trim: Callable[[], object] | None) -> float:
    """The RSS (MiB) after ``gc.collect()`` and, if given, ``trim()``."""
    gc.collect()
    if trim is not None:
        trim()
    return process.memory_info().rss / _MB


def memory_profile(
    labels: Sequence[str] = DEFAULT_LABELS,
    n_replicates: int = 300,
    *,
    n_days: int = 1,
    scenario: str | Path | Scenario = "paper",
    arrival_scale: float = 1.0,
    every: int = 10,
    seed: int = 0,
    trim: bool = True,
) -> pd.DataFrame:
    """RSS every ``every`` replicates while ``n_replicates`` run one after another, per label.

    For each label in turn, replicate ``r = 0 .. n_replicates - 1``: build the strategy from the
    label (:func:`~engage.strategies.registry.strategy_from_label`, as a study worker does per
    unit), simulate that one replicate (:func:`~engage.runs.simulation.simulate` with
    ``replicates=[r]``), drop both; after every ``every``-th replicate, ``gc.collect()`` and read
    the process's RSS. What the process held before the first replicate is frozen out of those
    collections (``gc.freeze()``, undone at the end; skipped if the caller has frozen objects
    itself): a leak is made of objects the replicates create, and a full collection over every
    module torch, pandas and the rest have loaded costs 0.2-0.4 s a reading.

    Args:
        labels: Strategy labels, measured in this order in this process.
        n_replicates: Replicates per label (the issue's check: 300).
        n_days: Simulated days per replicate (a ``fitted`` preset refits at the end of each).
        scenario: A built-in scenario name, a scenario file, or a :class:`Scenario`.
        arrival_scale: Multiplies the scenario's arrival rates: below 1 for cheaper replicates
            that run the same code (``0.1``: about 8 people a paper day instead of 82).
        every: Read the RSS after every this many replicates; the first reading is the baseline
            of :func:`memory_summary`.
        seed: The simulation's root seed.
        trim: Before each reading, hand the allocator's free pages back to the OS (glibc's
            ``malloc_trim(0)``; ignored elsewhere), so that the RSS counts the memory in use and
            not what the allocator keeps for reuse: memory freed before the run (by whatever the
            process did earlier) would otherwise absorb a leak until it is used up.

    Returns:
        One row per reading, columns :data:`PROFILE_COLUMNS`: ``replicates`` run so far for that
        label, their cumulative ``trials``, ``rss_mb`` (MiB) and the label's cumulative wall
        ``seconds``.

    Raises:
        ConfigError: An invalid label, count, scale or scenario.
    """
    n_replicates = check("n_replicates", n_replicates, Integer(1))
    every = check("every", every, Integer(1))
    if every > n_replicates:
        raise ConfigError(f"every = {every}: must be at most n_replicates = {n_replicates}")
    config = SimulationConfig(n_days=n_days, seed=seed)
    for label in labels:
        parse_label(label)  # every label is checked before anything runs
    world = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    world = scaled_arrivals(world, arrival_scale)
    process = psutil.Process()
    trimmer = release_free_memory if trim else None
    rows = []
    gc.collect()
    freeze = gc.get_freeze_count() == 0  # a caller's own frozen objects stay as they are
    if freeze:
        gc.freeze()
    try:
        for label in labels:
            start, trials = time.perf_counter(), 0
            for replicate in range(n_replicates):
                strategy = strategy_from_label(label)
                trials += len(simulate(world, strategy, config, replicates=[replicate]))
                del strategy
                if (replicate + 1) % every == 0:
                    rss = _rss_mb(process, trimmer)
                    seconds = time.perf_counter() - start
                    rows.append((label, replicate + 1, trials, rss, seconds))
    finally:
        if freeze:
            gc.unfreeze()
    return pd.DataFrame(rows, columns=list(PROFILE_COLUMNS))


def memory_summary(profile: pd.DataFrame) -> pd.DataFrame:
    """One row per label of a :func:`memory_profile` table: first and last RSS, growth, slope.

    Returns:
        Columns :data:`SUMMARY_COLUMNS`: ``replicates`` run, ``trials_per_replicate``,
        ``rss_first_mb`` (after the first reading's replicates, e.g. 10), ``rss_last_mb`` (after
        the last), ``growth_mb`` (their difference), ``slope_kb_per_replicate`` (least squares over
        every reading) and the label's wall ``seconds``.
    """
    rows = []
    for label, part in profile.groupby("label", sort=False):
        part = part.sort_values("replicates")
        count = part["replicates"].to_numpy(dtype=float)
        rss = part["rss_mb"].to_numpy(dtype=float)
        slope = float(np.polyfit(count, rss, 1)[0]) * 1024.0 if len(part) > 1 else 0.0
        last = part.iloc[-1]
        rows.append(
            (
                label,
                int(last["replicates"]),
                float(last["trials"]) / float(last["replicates"]),
                float(rss[0]),
                float(rss[-1]),
                float(rss[-1] - rss[0]),
                slope,
                float(last["seconds"]),
            )
        )
    return pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m engage.bench.memory [LABEL ...] [--replicates N] ...``: print the summary."""
    parser = argparse.ArgumentParser(
        prog="python -m engage.bench.memory",
        description="Resident memory while replicates run one after another in this process.",
    )
    parser.add_argument("labels", nargs="*", default=list(DEFAULT_LABELS), help="strategy labels")
    parser.add_argument("--replicates", type=int, default=300, help="replicates per label (300)")
    parser.add_argument("--days", type=int, default=1, help="days per replicate (1)")
    parser.add_argument("--scenario", default="paper", help="scenario name or file (paper)")
    parser.add_argument("--arrival-scale", type=float, default=1.0, help="arrival rate factor")
    parser.add_argument("--every", type=int, default=10, help="replicates between readings (10)")
    parser.add_argument("--seed", type=int, default=0, help="root seed (0)")
    args = parser.parse_args(argv)
    try:
        profile = memory_profile(
            args.labels,
            args.replicates,
            n_days=args.days,
            scenario=args.scenario,
            arrival_scale=args.arrival_scale,
            every=args.every,
            seed=args.seed,
        )
    except ConfigError as err:
        parser.error(str(err))
    summary = memory_summary(profile)
    print(
        f"RSS after replicate {args.every} and after replicate {args.replicates}, "
        f"{args.days} day(s) each, scenario {args.scenario}, arrival scale {args.arrival_scale:g}"
    )
    print(summary.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    return 0


if __name__ == "__main__":  # pragma: no cover - the command line
    raise SystemExit(main())
