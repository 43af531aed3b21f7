"""``engage ope``: estimate from a trial log how a frozen strategy would have done.

::

    engage ope --log LOG --target LABEL [--fit-days D] [--estimators ips,snips,dr,cdr]
               [--scenario NAME|FILE] [--replicate R | --pooled] [--bandwidth auto|METRES]
               [--kernel gaussian|epanechnikov] [--interval auto|bootstrap|betting]
               [--boot N] [--level 0.95] [--seed S] [--json]
    engage ope-calibrate [--worlds N] [--logs N] [--days N] [--fit-days D] [--jobs N]
                         [--folder DIR] [--out TABLE.csv]

The log is a simulated one (``engage simulate``) or a robot's (``engage robot export``); the
target learns from its days ``<= D`` (default: the first half) and is evaluated on the rest
(:func:`engage.ope.evaluate.evaluate`); ``--pooled`` evaluates it on every log of a multi-robot file
with one interval (:func:`engage.ope.pooled.pool`). ``--interval auto`` (the default) gives the
day bootstrap's interval where no warning is raised and the finite-sample betting interval where
one is. ``--json`` prints one object::

    {"target": ..., "n_trials": ..., "ess": ..., "ips": {"value": ..., "ci_low": ...,
     "ci_high": ...}, "snips": {...}, "dr": {...}, ...}

``engage ope-calibrate`` runs the check of the estimators over the family of worlds
(:func:`engage.ope.calibration.family_calibration`), keeps its runs in ``--folder`` (a rerun reuses
them) and prints the coverage table.

Errors (a log without propensities, from another scenario, a bad option) are one line on standard
error with exit status 2.
"""

from __future__ import annotations

import argparse

from engage.analysis.intervals import LEVEL
from engage.cli.argtypes import int_at_least, number
from engage.system.errors import ConfigError
from engage.system.jsonio import dumps
from engage.system.validation import Real

__all__ = ["add_ope_calibrate_parser", "add_ope_parser", "run_ope", "run_ope_calibrate"]


def _bandwidth(text: str) -> float | str:
    return text if text == "auto" else _POSITIVE_METRES(text)


_POSITIVE_METRES = number(Real(0, closed="neither", what="'auto' or a number (m)"))
_LEVEL = number(LEVEL, example=", e.g. 0.95")


def add_ope_parser(sub: argparse._SubParsersAction, label_help: str) -> None:
    """Add ``engage ope`` to the ``engage`` command's subparsers."""
    p = sub.add_parser(
        "ope", help="off-policy evaluation: a frozen strategy's success rate from a trial log"
    )
    p.add_argument("--log", required=True, help="trial log with propensities (.parquet or .csv)")
    p.add_argument("--target", required=True, help=f"the strategy to evaluate: {label_help}")
    p.add_argument(
        "--fit-days",
        type=int_at_least(0),
        default=None,
        help="the target learns from days <= D, is evaluated on the rest (default: half)",
    )
    p.add_argument(
        "--estimators",
        default="ips,snips,dr,cdr",
        help="comma-separated: ips, snips, dr, cdr (default all)",
    )
    p.add_argument(
        "--scenario",
        default="paper",
        help="the log's site or world (a robot's site file will do): built-in name or TOML",
    )
    which = p.add_mutually_exclusive_group()
    which.add_argument(
        "--replicate", type=int_at_least(0), default=None, help="which log of a multi-robot file"
    )
    which.add_argument(
        "--pooled",
        action="store_true",
        help="every log of a multi-robot file, one estimate of the robots' average value",
    )
    p.add_argument(
        "--interval",
        choices=("auto", "bootstrap", "betting"),
        default="auto",
        help="auto (default: the day bootstrap unless a warning is raised, then betting), "
        "bootstrap, or betting (finite-sample)",
    )
    p.add_argument(
        "--bandwidth",
        type=_bandwidth,
        default="auto",
        help="kernel bandwidth (m) for targets with deterministic distances (default auto)",
    )
    p.add_argument("--kernel", default="gaussian", help="gaussian | epanechnikov")
    p.add_argument(
        "--boot", type=int_at_least(1), default=2000, help="day-bootstrap resamples (2000)"
    )
    p.add_argument("--level", type=_LEVEL, default=0.95, help="interval coverage (default 0.95)")
    p.add_argument("--seed", type=int_at_least(0), default=0, help="bootstrap seed (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def run_ope(args: argparse.Namespace) -> int:
    """Run ``engage ope``; returns the exit status."""
    from engage.cli.argtypes import place_option
    from engage.ope.evaluate import evaluate, parse_estimators
    from engage.ope.logdata import ope_log
    from engage.ope.pooled import pool
    from engage.runs.logs import read_log
    from engage.strategies import parse_label

    names = parse_estimators(args.estimators)
    parse_label(args.target)  # a bad label is refused before the log is read
    world = place_option(args.scenario)  # a site will do: OPE needs the domain, not the truth
    log = read_log(args.log, world.n_positions, world.time_bounds_h, world.distance_bounds_m)
    data = ope_log(log, world, str(args.log))
    replicates = data.replicates.tolist()
    if not args.pooled:
        if args.replicate is None and len(replicates) > 1:
            raise ConfigError(
                f"--replicate: {args.log} holds {len(replicates)} logs (replicates "
                f"{replicates[0]}..{replicates[-1]}); choose one with --replicate R, or --pooled"
            )
        replicate = replicates[0] if args.replicate is None else args.replicate
        if replicate not in replicates:
            raise ConfigError(
                f"--replicate {replicate}: not in {args.log} (replicates "
                f"{replicates[0]}..{replicates[-1]})"
            )
        data = data.rows(data.replicate == replicate)
    each = evaluate(
        data,
        world,
        args.target,
        args.fit_days,
        estimators=names,
        bandwidth=args.bandwidth,
        kernel=args.kernel,
        n_boot=args.boot,
        level=args.level,
        seed=args.seed,
        interval=args.interval,
    )
    if not args.pooled:
        return _report(args, each[0], int(data.day.max()), 1)
    fleet = pool(each, n_boot=args.boot, level=args.level, seed=args.seed, interval=args.interval)
    return _report(args, fleet, int(data.day.max()), len(each))


_HOW = {"bootstrap": "days resampled", "betting": "betting, finite-sample"}


def _report(args: argparse.Namespace, result, last: int, robots: int) -> int:
    """Print one evaluation (pooled when ``robots > 1``) as text or JSON; returns 0."""
    if args.json:
        out = result.as_dict()
        if robots > 1:
            out["replicate"] = "pooled"
            out["robots"] = robots
        print(dumps(out))
        return 0
    who = f"{robots} robots pooled, " if robots > 1 else ""
    print(
        f"{result.target}: learned from days 1-{result.fit_days}, evaluated on days "
        f"{result.fit_days + 1}-{last} ({who}{result.n_trials} trials, {result.n_days} days)"
    )
    for name, interval in result.estimates.items():
        print(
            f"  {name:<6} {interval.format('.3f', undefined=True)}"
            f"  ({args.level:.0%}, {_HOW[result.interval]})"
        )
    if result.interval == "bootstrap" and result.betting is not None:
        print(
            f"  betting interval [{result.betting.low:.3f}, {result.betting.high:.3f}] "
            f"({args.level:.0%}, finite-sample)"
        )
    smoothing = (
        f", bandwidth {result.bandwidth:.3f} m ({result.kernel})" if result.bandwidth else ""
    )
    print(
        f"  effective sample size {result.ess:.1f} ({result.ess_share:.1%} of the trials), "
        f"largest weight {result.max_weight:.3g}, Pareto k {result.pareto_k:.2f}, "
        f"weight 0 in {result.zero_share:.1%} of trials{smoothing}"
    )
    for warning in result.warnings:
        print(f"warning: {warning}")
    if result.warnings and result.interval == "betting" and args.interval == "auto":
        print("  (the intervals above are the betting interval, because of the warnings)")
    return 0


def add_ope_calibrate_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``engage ope-calibrate`` to the ``engage`` command's subparsers."""
    p = sub.add_parser(
        "ope-calibrate",
        help="check the off-policy intervals over a family of worlds (coverage per cell)",
    )
    p.add_argument(
        "--worlds",
        type=int_at_least(0),
        default=8,
        help="generated worlds beside the built-ins (8)",
    )
    p.add_argument("--logs", type=int_at_least(2), default=50, help="logs per cell (50)")
    p.add_argument("--days", type=int_at_least(2), default=20, help="days per log (20)")
    p.add_argument(
        "--fit-days", type=int_at_least(1), default=10, help="D: targets learn from days <= D"
    )
    p.add_argument("--boot", type=int_at_least(1), default=1000, help="bootstrap resamples")
    p.add_argument("--seed", type=int_at_least(0), default=0, help="seed of the logs (0)")
    p.add_argument("--jobs", type=int_at_least(1), default=2, help="processes (2)")
    p.add_argument(
        "--folder", default=None, help="keep the runs here (default reports/studies/ope-family)"
    )
    p.add_argument("--out", default=None, help="write the coverage table here (.csv)")


def run_ope_calibrate(args: argparse.Namespace) -> int:
    """Run ``engage ope-calibrate``; returns the exit status."""
    from engage.ope.calibration import (
        FAMILY_TARGETS,
        CalibrationConfig,
        calibration_table,
        calibration_worlds,
        family_calibration,
    )
    from engage.runs.logs import check_log_destination
    from engage.system.paths import study_dir

    if args.fit_days >= args.days:
        raise ConfigError(
            f"--fit-days {args.fit_days}: must be below --days {args.days}, so that days are "
            "left to evaluate on"
        )
    if args.out is not None:
        if not str(args.out).endswith(".csv"):
            raise ConfigError(f"--out {args.out!r}: write the table as .csv")
        check_log_destination(args.out)
    config = CalibrationConfig(
        targets=FAMILY_TARGETS,
        n_logs=args.logs,
        n_days=args.days,
        fit_days=args.fit_days,
        seed=args.seed,
        n_boot=args.boot,
    )
    folder = args.folder if args.folder is not None else study_dir("ope-family")
    runs = family_calibration(
        calibration_worlds(args.worlds), config, folder=folder, n_jobs=args.jobs, progress=True
    )
    table = calibration_table(runs)
    if args.out is not None:
        table.to_csv(args.out, index=False)
    shown = table.pivot_table(
        index=["world", "logging", "target"],
        columns="estimator",
        values="coverage_unwarned",
        sort=False,
    )
    print("coverage of the runs without a warning (bootstrap; betting: every run)")
    print(shown.round(2).to_string())
    return 0
