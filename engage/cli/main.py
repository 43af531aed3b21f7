"""The ``engage`` command line.

Sub-commands:

- ``engage scenario [--scenario FILE] [--json]`` -- the world and its exact baseline rates;
- ``engage strategies`` -- the registered strategies, one line each;
- ``engage simulate --strategy LABEL --days N --replicates R --seed S --out FILE.parquet``;
- ``engage predict --log LOG --position P --time H [--preset …] [--engine …] --json`` -- what a
  learner makes of a trial log (simulated or a real robot's) at one position and time;
- ``engage robot init|position|approach|outcome|abandon|status|export|verify DIR ...`` -- a real
  robot's learner in a state folder (:mod:`engage.cli.robot`).
- ``engage ope --log LOG --target LABEL [--fit-days D] [--json]`` -- off-policy evaluation: how a
  strategy frozen after day ``D`` would have done on the log's later days (:mod:`engage.ope`).
- ``engage serve DIR [--host 127.0.0.1] [--port 8000] [--token-file F] [--read-token-file F]``
  -- a robot's learner over HTTP, with its operator page at ``/`` (:mod:`engage.robot.service`;
  beyond loopback a token is required, :mod:`engage.robot.access`).

A strategy (``--strategy`` of ``simulate`` and ``study``, ``--study`` of ``bench``) is a label of
:mod:`engage.strategies.registry`: a registry name with optional ``key=value`` options,
``paper-mixed:engine=exact,position_correlation=0.5``. ``--preset/--engine/--likelihood`` are
defaults that a key in the label overrides.

Every user error (bad scenario file, bad option value) prints one line ``engage: error: ...`` on
standard error and exits with status 2; nothing is written.

Example:
    $ engage scenario --json
    {"name": "paper", "random_expected": 0.1302, ...}
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from engage.cli.argtypes import PORT_TYPE, int_at_least, number, place_option, scenario_option
from engage.paper import Z_95
from engage.system.errors import ConfigError, EngageError
from engage.system.jsonio import dumps
from engage.system.validation import Real
from engage.world.scenario import Scenario

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit status 2."""

    def error(self, message: str) -> NoReturn:  # noqa: D102
        raise ConfigError(message)


_positive_int = int_at_least(1)
_non_negative_int = int_at_least(0)
_positive_number = number(Real(0, closed="neither"))


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``engage`` command."""
    from engage.strategies import STRATEGIES

    label_help = f"NAME[:key=value,...], NAME one of: {', '.join(STRATEGIES)}"
    parser = _Parser(prog="engage", description="Learn where to wait and how close to approach.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("scenario", help="describe a scenario and its exact baseline rates")
    p.add_argument(
        "--scenario", default="paper", help="built-in name or TOML file (default: paper)"
    )
    p.add_argument(
        "--days",
        type=_positive_int,
        default=None,
        help="also each day's exact baselines and expected arrivals, days 1..N (a world that "
        "changes: its calendar, day types and phases)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")

    sub.add_parser("strategies", help="list the registered strategies")

    p = sub.add_parser("simulate", help="simulate robots and write the trial log")
    p.add_argument("--strategy", required=True, help=label_help)
    p.add_argument("--scenario", default="paper", help="built-in name or TOML file")
    p.add_argument("--days", type=_positive_int, default=60, help="simulated days (default 60)")
    p.add_argument("--replicates", type=_positive_int, default=1, help="independent robots")
    p.add_argument("--seed", type=_non_negative_int, default=0, help="root seed (default 0)")
    p.add_argument("--step-minutes", type=_positive_number, default=0.5, help="Delta t (min)")
    p.add_argument(
        "--position-interval-minutes",
        type=_positive_number,
        default=None,
        help="minutes between position decisions (default: every step)",
    )
    _learner_options(p)
    p.add_argument("--out", required=True, help="output trial log (.parquet or .csv)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser(
        "study",
        help="replicates x strategies into a resumable folder (study verify DIR: check one)",
        usage="engage study --strategy LABEL [--strategy LABEL ...] --out DIR [options]\n"
        "       engage study verify DIR [--json]",
    )
    p.add_argument(
        "action", nargs="?", choices=["verify"], help="verify: check DIR's unit files, run nothing"
    )
    p.add_argument("folder", nargs="?", help="the study folder to verify")
    p.add_argument("--strategy", action="append", help=f"{label_help} (repeatable)")
    p.add_argument("--replicates", type=_positive_int, default=300, help="robots per strategy")
    p.add_argument("--days", type=_positive_int, default=60, help="days per robot (default 60)")
    p.add_argument("--seed", type=_non_negative_int, default=0, help="root seed (default 0)")
    p.add_argument("--out", help="study folder (created; rerun to resume)")
    p.add_argument("--json", action="store_true", help="verify: print one JSON object")
    p.add_argument("--scenario", default="paper", help="built-in name or TOML file")
    _learner_options(p)
    p.add_argument(
        "--workers",
        type=_positive_int,
        default=os.cpu_count() or 1,
        help="local worker processes (default: one per core)",
    )
    p.add_argument("--scheduler", default=None, help="Dask scheduler address, tcp://host:port")
    p.add_argument(
        "--block-size",
        type=_positive_int,
        default=None,
        help="replicates per unit of work (default: 150 on the fast engine, 10 on the exact)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser("summary", help="the paper's Sec. IV numbers for a study folder")
    p.add_argument("folder", help="a folder written by engage study")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    p = sub.add_parser("predict", help="posterior on a distance grid from a trial log")
    p.add_argument("--log", required=True, help="trial log (.parquet or .csv)")
    p.add_argument("--position", required=True, type=_positive_int, help="position, 1..P")
    p.add_argument("--time", required=True, type=float, help="time of day (hours)")
    p.add_argument("--preset", default="fitted", help="paper | fitted (default fitted)")
    p.add_argument("--engine", default="exact", help="exact | fast (default exact)")
    p.add_argument("--scenario", default="paper", help="gives the domain and positions")
    p.add_argument("--replicate", type=_non_negative_int, default=None, help="which replicate")
    p.add_argument("--grid-points", type=_positive_int, default=51, help="distances (default 51)")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    p = sub.add_parser("bench", help="benchmark GP update paths and whole studies (make bench)")
    p.add_argument("--repeats", type=_positive_int, default=5, help="steps per median")
    p.add_argument(
        "--sizes", type=_positive_int, nargs="+", default=[100, 400, 1600], help="trial counts n"
    )
    p.add_argument(
        "--study",
        action="append",
        metavar="LABEL",
        help="a whole study to time, a strategy label (repeatable; default: the paper's "
        "strategy with both presets and every other strategy of the report)",
    )
    p.add_argument("--no-studies", action="store_true", help="only the per-trial table")
    p.add_argument("--no-paths", action="store_true", help="only the whole studies")
    p.add_argument(
        "--against",
        metavar="REV",
        default=None,
        help="also run each study on git revision REV's engage, back to back, and print the "
        "ratio (make bench: the main this work started from)",
    )
    p.add_argument(
        "--rounds",
        type=_positive_int,
        default=1,
        help="with --against: run each pair this many times, order alternating; medians",
    )
    p.add_argument(
        "--plot",
        metavar="PATH",
        default=None,
        help="also draw the whole studies (wall time, peak memory; with --against, both "
        "revisions and their ratio) into PATH (.png, .svg or .pdf)",
    )
    p.add_argument(
        "--study-replicates", type=_positive_int, default=300, help="replicates (default 300)"
    )
    p.add_argument("--study-days", type=_positive_int, default=60, help="days (default 60)")
    p.add_argument(
        "--workers", type=_positive_int, default=None, help="study workers (default: one per core)"
    )
    p.add_argument(
        "--robot",
        action="store_true",
        help="instead: p50/p99 latency of engage serve with --robot-days of data behind it",
    )
    p.add_argument(
        "--robot-strategy",
        action="append",
        metavar="LABEL",
        help="a strategy for --robot (repeatable; default: paper-mixed on the fast and the exact "
        "engine)",
    )
    p.add_argument(
        "--robot-days", type=_positive_int, default=60, help="days behind --robot (default 60)"
    )

    from engage.cli.robot import add_robot_parser

    add_robot_parser(sub, label_help)

    from engage.cli.ope import add_ope_calibrate_parser, add_ope_parser

    add_ope_parser(sub, label_help)
    add_ope_calibrate_parser(sub)

    p = sub.add_parser("serve", help="serve a robot's learner over HTTP (and its operator page)")
    p.add_argument("folder", help="a robot state folder (engage robot init)")
    p.add_argument("--host", default="127.0.0.1", help="address (default 127.0.0.1)")
    p.add_argument(
        "--port", type=PORT_TYPE, default=8000, help="port (default 8000; 0: any free port)"
    )
    p.add_argument(
        "--token-file",
        default=None,
        metavar="FILE",
        help="a file whose first line is the token every request needs (Authorization: Bearer); "
        "default $ENGAGE_TOKEN; required with a --host beyond loopback",
    )
    p.add_argument(
        "--read-token-file",
        default=None,
        metavar="FILE",
        help="a file whose first line is a token that may only read (GET); default "
        "$ENGAGE_READ_TOKEN; needs --token-file too",
    )
    return parser


def _learner_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--preset", default=None, help="paper | fitted (learning strategies; default per strategy)"
    )
    p.add_argument("--engine", default=None, help="exact | fast (default fast)")
    p.add_argument("--likelihood", default=None, help="gaussian | bernoulli (default gaussian)")


def strategy_from_args(label: str, args: argparse.Namespace):
    """The strategy of ``label``, with ``--preset/--engine/--likelihood`` as learner defaults.

    A key in the label overrides the option, which overrides the strategy's own default.

    Raises:
        ConfigError: An invalid label or learner, or learner options given to a baseline that
            has no learner.
    """
    from engage.strategies import parse_label

    strategy = parse_label(label)
    defaults = {key: getattr(args, key, None) for key in ("preset", "engine", "likelihood")}
    given = [f"--{key}" for key, value in defaults.items() if value is not None]
    if given and not strategy.is_learning:
        raise ConfigError(f"{', '.join(given)}: strategy {label!r} has no learner (a baseline)")
    return strategy.build(**defaults)


def _cmd_scenario(args: argparse.Namespace) -> int:
    from engage.world.baselines import arrivals_per_day_expected, optimal_expected, random_expected

    place = place_option(args.scenario)
    info: dict[str, Any] = {
        "name": place.name,
        "description": place.description,
        "positions": list(place.position_names),
        "time_bounds_h": list(place.time_bounds_h),
        "distance_bounds_m": list(place.distance_bounds_m),
        "timezone": place.timezone,
        "truth": place.has_truth,
    }
    if not isinstance(place, Scenario):
        info["note"] = (
            "a site: no ground truth (no surfaces, no arrivals), so no exact baselines; a robot "
            "can start from it (engage robot init) and learn them"
        )
        return _print_info(info, args.json)
    world = place
    info |= {
        "max_probability": world.max_probability,
        "random_expected": random_expected(world),
        "optimal_expected": optimal_expected(world),
        "arrivals_per_day_expected": arrivals_per_day_expected(world),
        "arrival_rate_per_hour": [
            world.arrivals.min_rate_per_hour,
            world.arrivals.max_rate_per_hour,
        ],
        "changes_over_days": world.changes_over_days,
    }
    if world.changes is not None and world.changes.start_weekday is not None:
        info["day_1_weekday"] = world.changes.start_weekday
    if args.days is not None:
        from engage.world.baselines import daily_baselines

        info["days"] = daily_baselines(world, args.days)
        if not args.json:
            _print_info({k: v for k, v in info.items() if k != "days"}, False)
            print(f"{'day':>5} {'weekday':<10} {'random':>8} {'optimal':>8} {'arrivals':>9}")
            for d in info["days"]:
                print(
                    f"{d['day']:>5} {d['weekday'] or '-':<10} {d['random_expected']:>8.4f} "
                    f"{d['optimal_expected']:>8.4f} {d['arrivals_expected']:>9.1f}"
                )
            return 0
    return _print_info(info, args.json)


def _print_info(info: dict[str, Any], as_json: bool) -> int:
    """``info`` as one JSON object, or one ``key: value`` line per field."""
    if as_json:
        print(dumps(info))
    else:
        for key, value in info.items():
            print(f"{key:>26}: {value}")
    return 0


def _cmd_strategies(args: argparse.Namespace) -> int:
    from engage.strategies import STRATEGIES

    width = max(len(name) for name in STRATEGIES)
    for name, cls in STRATEGIES.items():
        print(f"{name:<{width}}  {cls.description}")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from engage.runs.logs import check_log_destination, write_log
    from engage.runs.simulation import SimulationConfig, simulate

    out = check_log_destination(args.out)  # before the work: a folder, a bad ending, no parent
    strategy = strategy_from_args(args.strategy, args)
    world = scenario_option(args.scenario)
    config = SimulationConfig(
        n_days=args.days,
        n_replicates=args.replicates,
        seed=args.seed,
        step_minutes=args.step_minutes,
        position_interval_minutes=args.position_interval_minutes,
    )
    log = simulate(world, strategy, config, progress=not args.quiet)
    write_log(log, out)
    if not args.quiet:
        print(f"wrote {len(log)} trials to {out} (success rate {log['success'].mean():.3f})")
    return 0


def _cmd_study_verify(args: argparse.Namespace) -> int:
    from engage.runs.study import verify_study
    from engage.system.errors import StudyIntegrityError

    if args.folder is None:
        raise ConfigError("study verify: give the study folder, engage study verify DIR")
    given = [f"--{k}" for k in ("strategy", "out") if getattr(args, k) is not None]
    if given:
        raise ConfigError(f"study verify: {', '.join(given)} not allowed; it only reads DIR")
    try:
        report = verify_study(args.folder)
    except StudyIntegrityError as err:  # a damaged manifest: the check failed, not the usage
        if args.json:
            print(dumps({"folder": args.folder, "ok": False, "error": str(err)}))
        else:
            print(f"engage: verify failed: {err}", file=sys.stderr)
        return 1
    if args.json:
        print(dumps(report.to_dict()))
    else:
        print("\n".join(report.lines()))
    return 0 if report.ok else 1


def _cmd_study(args: argparse.Namespace) -> int:
    from engage.runs.study import StudyConfig, check_study_folder, run_study

    if args.action == "verify":
        return _cmd_study_verify(args)
    if args.folder is not None:
        raise ConfigError(f"study: unexpected argument {args.folder!r} (did you mean --out?)")
    if not args.strategy:
        raise ConfigError("study: --strategy is required (repeatable), e.g. --strategy paper-mixed")
    if args.out is None:
        raise ConfigError("study: --out is required: the study folder")
    if args.json:
        raise ConfigError("study: --json is only for engage study verify")
    check_study_folder(args.out, "--out")
    config = StudyConfig(
        strategies=tuple(args.strategy),
        n_replicates=args.replicates,
        n_days=args.days,
        seed=args.seed,
        scenario=args.scenario,
        preset=args.preset,
        engine=args.engine or "fast",
        likelihood=args.likelihood or "gaussian",
        block_size=args.block_size,
    )

    scenario_option(args.scenario)  # fail early, before any folder is created
    result = run_study(
        config, args.out, workers=args.workers, scheduler=args.scheduler, progress=not args.quiet
    )
    if not args.quiet:
        print(
            f"{args.out}: {result.units_run} units run, {result.units_skipped} already done, "
            f"{result.trials} trials in {result.seconds:.1f} s"
        )
    return 0


def _cmd_summary(args: argparse.Namespace) -> int:

    from engage.analysis.summary import summarize_study
    from engage.runs.study import load_manifest, load_study
    from engage.world.scenario_file import load_scenario

    manifest = load_manifest(args.folder)
    world = load_scenario(manifest.config["scenario"])
    summary = summarize_study(load_study(args.folder), world)
    if args.json:
        print(dumps(summary))
        return 0
    for strategy, row in summary.items():
        print(f"{strategy}:")
        for key, value in row.items():
            if key.endswith(("_ci_low", "_ci_high")):
                continue
            low, high = row.get(f"{key}_ci_low"), row.get(f"{key}_ci_high")
            interval = f"  [{low:.4g}, {high:.4g}]" if low is not None and high is not None else ""
            shown = f"{value:.4g}" if isinstance(value, float) else str(value)
            print(f"  {key:>26}: {shown}{interval}")
    return 0


def _cmd_predict(args: argparse.Namespace) -> int:
    import dataclasses

    import numpy as np

    from engage.analysis.inspection import surrogate_from_log
    from engage.runs.logs import read_log
    from engage.surrogates import LearnerConfig

    learner = LearnerConfig(preset=args.preset, engine=args.engine)
    world = scenario_option(args.scenario)
    if args.position > world.n_positions:
        raise ConfigError(f"--position {args.position}: valid positions are 1..{world.n_positions}")
    world.check_time(args.time, name="--time")
    log = read_log(args.log, world.n_positions, world.time_bounds_h, world.distance_bounds_m)
    if args.replicate is not None and "replicate" in log.columns:
        if args.replicate not in set(log["replicate"]):
            raise ConfigError(f"--replicate {args.replicate}: not in the log")
    surrogate = surrogate_from_log(log, world, learner.make_surrogate(), args.replicate)
    if args.preset == "fitted":
        learner.refit(surrogate)
    grid = np.linspace(*world.distance_bounds_m, args.grid_points)
    mean, var = surrogate.predict_grid(np.array([args.time]), grid)
    k = args.position - 1
    result = {
        "position": args.position,
        "time_h": args.time,
        "preset": args.preset,
        "engine": args.engine,
        "n_observations": int(surrogate.n_observations[0, k]),
        "distance_m": grid.tolist(),
        "mean": mean[0, k].tolist(),
        "std": np.sqrt(np.maximum(var[0, k], 0.0)).tolist(),
        "hyperparameters": dataclasses.asdict(surrogate.hyperparameters()[0][k]),
    }
    if args.json:
        print(dumps(result))
    else:
        best = int(np.argmax(result["mean"]))
        print(
            f"position {args.position} at {args.time:g} h ({result['n_observations']} trials): "
            f"best distance {grid[best]:.2f} m, mean {result['mean'][best]:.3f} "
            f"± {Z_95 * result['std'][best]:.3f} (95%)"
        )
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from engage.bench.suite import DEFAULT_STUDIES
    from engage.bench.suite import main as bench_main
    from engage.strategies import strategy_from_label

    if args.robot:
        from engage.bench.robot import DEFAULT_ROBOT_LABELS
        from engage.bench.robot import main as robot_bench

        labels = args.robot_strategy or list(DEFAULT_ROBOT_LABELS)
        for label in labels:
            try:
                strategy_from_label(label)
            except ConfigError as err:
                raise ConfigError(f"--robot-strategy: {err}") from None
        return robot_bench(labels, days=args.robot_days)

    studies: list[str] = []
    for label in args.study or []:
        if "@" in label:
            strategy, _, preset = label.partition("@")
            label_form = f"{strategy}{',' if ':' in strategy else ':'}preset={preset}"
            raise ConfigError(
                f"--study {label!r}: STRATEGY@PRESET is no longer accepted; write the strategy "
                f"label {label_form!r}"
            )
        try:
            strategy_from_label(label)  # every value checked before anything is timed
        except ConfigError as err:
            raise ConfigError(f"--study: {err}") from None
        studies.append(label)
    if args.no_studies:
        studies = []
    elif not studies:
        studies = list(DEFAULT_STUDIES)
    if args.against is not None and not studies:
        raise ConfigError("--against compares whole studies: drop --no-studies")
    if args.plot is not None:
        _check_plot_path(args.plot, studies)
    return bench_main(
        [] if args.no_paths else args.sizes,
        args.repeats,
        studies=studies,
        n_replicates=args.study_replicates,
        n_days=args.study_days,
        workers=args.workers,
        against=args.against,
        rounds=args.rounds,
        plot=args.plot,
    )


#: What ``engage bench --plot`` can write.
_PLOT_SUFFIXES = (".png", ".svg", ".pdf")


def _check_plot_path(path: str, studies: list[str]) -> None:
    """Refuse a ``--plot`` path before anything is timed (a bench can run for an hour)."""
    from engage.system.files import check_writable

    target = Path(path)
    if not studies:
        raise ConfigError("--plot draws the whole studies: drop --no-studies")
    if target.suffix.lower() not in _PLOT_SUFFIXES:
        raise ConfigError(
            f"--plot {path!r}: the suffix {target.suffix or '(none)'!r} is not one engage "
            f"writes; valid: {', '.join(_PLOT_SUFFIXES)}"
        )
    if not target.parent.is_dir():
        raise ConfigError(f"--plot {path!r}: the folder {str(target.parent)!r} does not exist")
    if target.is_dir():
        raise ConfigError(f"--plot {path!r} is a folder; give a file name ending in .png")
    check_writable(target.parent)
    check_writable(target, "file")


def _cmd_robot(args: argparse.Namespace) -> int:
    from engage.cli.robot import run_robot

    return run_robot(args)


def _cmd_ope(args: argparse.Namespace) -> int:
    from engage.cli.ope import run_ope

    return run_ope(args)


def _cmd_ope_calibrate(args: argparse.Namespace) -> int:
    from engage.cli.ope import run_ope_calibrate

    return run_ope_calibrate(args)


def _cmd_serve(args: argparse.Namespace) -> int:
    from engage.robot.service import serve

    serve(
        args.folder,
        host=args.host,
        port=args.port,
        token_file=args.token_file,
        read_token_file=args.read_token_file,
    )
    return 0


_COMMANDS = {
    "bench": _cmd_bench,
    "ope": _cmd_ope,
    "ope-calibrate": _cmd_ope_calibrate,
    "robot": _cmd_robot,
    "scenario": _cmd_scenario,
    "strategies": _cmd_strategies,
    "simulate": _cmd_simulate,
    "predict": _cmd_predict,
    "serve": _cmd_serve,
    "study": _cmd_study,
    "summary": _cmd_summary,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``engage`` console script; returns the exit status."""
    from engage.system.errors import StudyInterruptedError

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    # multiprocessing's resource tracker (a helper process that inherits these options) warns of
    # "leaked semaphore objects" when an interrupted study's workers are killed, then cleans them
    # up itself: noise after the one line that says what was kept
    sys.warnoptions.append("ignore:resource_tracker:UserWarning")
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        try:
            args = build_parser().parse_args(argv)
            return _COMMANDS[args.command](args)
        except StudyInterruptedError as err:
            print(f"engage: {err}", file=sys.stderr)
            return 128 + err.signal_number
        except EngageError as err:
            print(f"engage: error: {err}", file=sys.stderr)
            return 2
        except OSError as err:  # an I/O fault outside engage's own writes: one line, the path
            where = f"{err.filename}: " if err.filename else ""
            print(f"engage: error: {where}{err.strerror or err}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print("engage: interrupted", file=sys.stderr)
            return 130


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Print engage's warnings as one line ``engage: warning: ...``, others as Python does."""
    from engage.system.errors import StudyIntegrityWarning

    if issubclass(category, StudyIntegrityWarning):
        print(f"engage: warning: {message}", file=sys.stderr)
    else:
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
