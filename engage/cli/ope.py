"""``engage ope``: estimate from a trial log how a frozen strategy would have done.

::

    engage ope --log LOG --target LABEL [--fit-days D] [--estimators ips,snips,dr]
               [--scenario NAME|FILE] [--replicate R] [--bandwidth auto|METRES]
               [--kernel gaussian|epanechnikov] [--boot N] [--level 0.95] [--seed S] [--json]

The log is a simulated one (``engage simulate``) or a robot's (``engage robot export``); the
target learns from its days ``<= D`` (default: the first half) and is evaluated on the rest
(:func:`engage.ope.evaluate.evaluate`). ``--json`` prints one object::

    {"target": ..., "n_trials": ..., "ess": ..., "ips": {"value": ..., "ci_low": ...,
     "ci_high": ...}, "snips": {...}, "dr": {...}, ...}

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

__all__ = ["add_ope_parser", "run_ope"]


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
        "--estimators", default="ips,snips,dr", help="comma-separated: ips, snips, dr (default all)"
    )
    p.add_argument(
        "--scenario",
        default="paper",
        help="the log's site or world (a robot's site file will do): built-in name or TOML",
    )
    p.add_argument(
        "--replicate", type=int_at_least(0), default=None, help="which log of a multi-robot file"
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
    from engage.runs.logs import read_log
    from engage.strategies import parse_label

    names = parse_estimators(args.estimators)
    parse_label(args.target)  # a bad label is refused before the log is read
    world = place_option(args.scenario)  # a site will do: OPE needs the domain, not the truth
    log = read_log(args.log, world.n_positions, world.time_bounds_h, world.distance_bounds_m)
    data = ope_log(log, world, str(args.log))
    replicates = data.replicates.tolist()
    if args.replicate is None and len(replicates) > 1:
        raise ConfigError(
            f"--replicate: {args.log} holds {len(replicates)} logs (replicates "
            f"{replicates[0]}..{replicates[-1]}); choose one with --replicate R"
        )
    replicate = replicates[0] if args.replicate is None else args.replicate
    if replicate not in replicates:
        raise ConfigError(
            f"--replicate {replicate}: not in {args.log} (replicates "
            f"{replicates[0]}..{replicates[-1]})"
        )
    [result] = evaluate(
        data.rows(data.replicate == replicate),
        world,
        args.target,
        args.fit_days,
        estimators=names,
        bandwidth=args.bandwidth,
        kernel=args.kernel,
        n_boot=args.boot,
        level=args.level,
        seed=args.seed,
    )
    if args.json:
        print(dumps(result.as_dict()))
        return 0
    last = int(data.day.max())
    print(
        f"{result.target}: learned from days 1-{result.fit_days}, evaluated on days "
        f"{result.fit_days + 1}-{last} ({result.n_trials} trials, {result.n_days} days)"
    )
    for name, interval in result.estimates.items():
        print(
            f"  {name:<6} {interval.format('.3f', undefined=True)}"
            f"  ({args.level:.0%}, days resampled)"
        )
    smoothing = (
        f", bandwidth {result.bandwidth:.3f} m ({result.kernel})" if result.bandwidth else ""
    )
    print(
        f"  effective sample size {result.ess:.1f}, largest weight {result.max_weight:.3g}, "
        f"weight 0 in {result.zero_share:.1%} of trials{smoothing}"
    )
    for warning in result.warnings:
        print(f"warning: {warning}")
    return 0
