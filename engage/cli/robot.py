"""``engage robot ...``: the operator's command line for a robot's learner.

Each command opens a state folder (:class:`~engage.robot.learner.Learner`), does one thing and
closes it:

- ``engage robot init DIR --strategy LABEL [--scenario S] [--seed N] [--snapshot-every K]``
- ``engage robot position DIR (--at STAMP | --day D --time H) [--request-id ID]``
- ``engage robot approach DIR (--at STAMP | --day D --time H) [--position P] [--request-id ID]``
- ``engage robot outcome DIR --decision ID --success 0|1``
- ``engage robot abandon DIR --decision ID``
- ``engage robot arrival DIR (--at STAMP | --day D --time H) [--position P]``
- ``engage robot close-day DIR (--at STAMP | --day D)``
- ``engage robot status DIR``
- ``engage robot export DIR --out LOG.parquet|LOG.csv``
- ``engage robot verify DIR``
- ``engage robot world DIR --out learned.toml [--draws K] [--seed N]``

A timed request gives ``--at``, an ISO 8601 time stamp read in the site's time zone
(``2027-03-28T10:15:00+01:00``, or without an offset: local time), or ``--day`` and ``--time``
(a simulation's units); a robot speaks one of the two.

``--json`` prints exactly the learner's answer (``init``: the new folder's status; ``status``:
:meth:`~engage.robot.learner.Learner.status`; ``verify``: the report of
:func:`~engage.robot.verify.verify`; ``export``: what was written) as one strict JSON object;
without it each command prints a short line or an aligned table. ``--success`` takes ``0`` or
``1`` (``false``/``true`` are accepted as well, as in a trial log's ``success`` column).

The writing commands (``init``, ``position``, ``approach``, ``outcome``, ``abandon``,
``arrival``, ``close-day``) take the folder's lock as ``engage robot <command>``: while ``engage
serve`` holds a folder they fail with the lock's message. ``status``, ``export``, ``verify`` and
``world`` open it read-only and may run beside it. Every error is one line ``engage: error:
...`` naming the option, the value and what is valid, with exit status 2, and nothing
written: a refused request leaves the state folder as it was. Warnings of the learner (a torn
final event set aside, a snapshot that could not be written) are printed as ``engage: warning:
...`` lines on standard error.

Example:
    $ engage robot init robot --strategy paper-mixed --seed 1
    created robot: strategy paper-mixed, paper (3 positions, day 0-12 h, distances 0-5 m), ...
    $ engage robot approach robot --day 1 --time 9.2
    approach to 0.22 m at position 1, entrance (density 1.18, branch mean) -- decision app-000001
    $ engage robot outcome robot --decision app-000001 --success 1
    app-000001: success, learned (1 trial, model version 1)
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from engage.cli.argtypes import hours, int_at_least, outcome
from engage.system.errors import ConfigError, RequestError
from engage.system.jsonio import dumps

__all__ = ["add_robot_parser", "run_robot"]

#: The CLI option of each request field, for error messages.
_OPTIONS = {
    "at": "--at",
    "day": "--day",
    "time_h": "--time",
    "position": "--position",
    "request_id": "--request-id",
    "decision_id": "--decision",
    "success": "--success",
}


# -- argument types -------------------------------------------------------------------------
# -- the parser -----------------------------------------------------------------------------
def add_robot_parser(sub: Any, label_help: str) -> argparse.ArgumentParser:
    """Register ``engage robot`` and its sub-commands on ``engage``'s sub-parsers.

    Args:
        sub: The object returned by ``add_subparsers`` of the ``engage`` parser; the nested
            parsers are of its parser class (one-line errors).
        label_help: Help text of ``--strategy`` (the label syntax and the strategy names).

    Returns:
        The ``robot`` parser; :func:`run_robot` runs what it parsed.
    """
    robot = sub.add_parser(
        "robot",
        help="a real robot's learner in a state folder",
        description="A real robot's learner in a state folder: one request per command.",
    )
    commands = robot.add_subparsers(dest="robot_command", required=True, metavar="COMMAND")
    day: dict[str, Any] = {
        "type": int_at_least(1),
        "default": None,
        "metavar": "D",
        "help": "day, from 1 (or --at)",
    }
    time: dict[str, Any] = {
        "type": hours,
        "default": None,
        "metavar": "H",
        "help": "time of day in hours (with --day)",
    }
    at: dict[str, Any] = {
        "default": None,
        "metavar": "STAMP",
        "help": "ISO 8601 time stamp, e.g. 2027-03-28T10:15:00+01:00 (without an offset: the "
        "site's local time); instead of --day and --time",
    }
    where: dict[str, Any] = {
        "type": int_at_least(1),
        "default": None,
        "metavar": "P",
        "help": "where the robot stands, from 1 (default: the last position decision of the day)",
    }
    request_id: dict[str, Any] = {
        "default": None,
        "metavar": "ID",
        "help": "idempotency key: the same key again repeats the first answer",
    }

    def command(name: str, help_text: str) -> argparse.ArgumentParser:
        p = commands.add_parser(name, help=help_text, description=help_text)
        p.add_argument("folder", metavar="DIR", help="the robot's state folder")
        p.add_argument("--json", action="store_true", help="print one JSON object")
        return p

    p = command("init", "create a state folder for a new learner")
    p.add_argument("--strategy", required=True, metavar="LABEL", help=label_help)
    p.add_argument(
        "--scenario", default="paper", metavar="S", help="built-in name or TOML file (copied)"
    )
    p.add_argument(
        "--seed", type=int_at_least(0), default=0, metavar="N", help="root seed (default 0)"
    )
    p.add_argument(
        "--snapshot-every",
        type=int_at_least(1),
        default=None,
        metavar="K",
        help="events between snapshots (default 500)",
    )

    def timed(name: str, help_text: str) -> argparse.ArgumentParser:
        p = command(name, help_text)
        p.add_argument("--at", **at)
        p.add_argument("--day", **day)
        p.add_argument("--time", **time)
        return p

    p = timed("position", "where to wait now (a position decision)")
    p.add_argument("--request-id", **request_id)

    p = timed("approach", "a person is here: how close to approach (a distance decision)")
    p.add_argument("--position", **where)
    p.add_argument("--request-id", **request_id)

    p = timed("arrival", "a person seen but not approached (counted for the arrival rate)")
    p.add_argument("--position", **where)
    p.add_argument("--request-id", **request_id)

    p = command("close-day", "the site has closed: run the day's end-of-day work now")
    close_at: dict[str, Any] = {**at, "help": "a time stamp of the day to close"}
    close_day: dict[str, Any] = {**day, "help": "the day to close, from 1 (or --at)"}
    p.add_argument("--at", **close_at)
    p.add_argument("--day", **close_day)

    p = command("outcome", "report an approach's outcome; the learner learns from it")
    p.add_argument("--decision", required=True, metavar="ID", help="approach id, app-NNNNNN")
    p.add_argument(
        "--success", required=True, type=outcome, metavar="0|1", help="1 engaged, 0 did not"
    )

    p = command("abandon", "the person left before an outcome (logged, not learned)")
    p.add_argument("--decision", required=True, metavar="ID", help="approach id, app-NNNNNN")

    command("status", "trials, pending decisions, days, model version (read-only)")

    p = command("export", "write the learned trials as a simulator trial log (read-only)")
    p.add_argument("--out", required=True, metavar="LOG", help="trial log file, .parquet or .csv")

    command("verify", "check the whole folder by replaying its event log (read-only)")

    p = command("world", "write what the robot learned as a scenario file to simulate (read-only)")
    p.add_argument("--out", required=True, metavar="TOML", help="the learned world's file")
    p.add_argument(
        "--draws",
        type=int_at_least(0),
        default=0,
        metavar="K",
        help="also write K worlds drawn from the posterior, beside --out (default 0)",
    )
    p.add_argument(
        "--seed", type=int_at_least(0), default=0, metavar="N", help="the draws' seed (default 0)"
    )
    p.add_argument(
        "--force", action="store_true", help="replace files that exist (default: refuse)"
    )
    return robot


def run_robot(args: argparse.Namespace) -> int:
    """Run the ``engage robot`` sub-command parsed into ``args``; returns the exit status.

    Raises:
        EngageError: An invalid option or request, or a damaged, foreign or locked folder;
            nothing has been written.
    """
    handler = _HANDLERS[args.robot_command]
    with _warnings_as_lines():
        return handler(args)


# -- the commands ---------------------------------------------------------------------------
def _cmd_init(args: argparse.Namespace) -> int:
    from engage.cli.argtypes import place_option
    from engage.robot.learner import DEFAULT_SNAPSHOT_EVERY, Learner
    from engage.strategies.registry import parse_label

    try:
        parse_label(args.strategy)
    except ConfigError as err:
        raise ConfigError(f"--strategy: {err}") from None
    place_option(args.scenario)
    every = DEFAULT_SNAPSHOT_EVERY if args.snapshot_every is None else args.snapshot_every
    with Learner.create(args.folder, args.strategy, args.scenario, args.seed, every) as robot:
        status = robot.status()
        world = robot.core.scenario
    if args.json:
        return _print_json(status)
    print(
        f"created {status['folder']}: strategy {status['strategy']}, {_world(world)}, "
        f"seed {status['seed']}, a snapshot every {every} events"
    )
    return 0


def _when(args: argparse.Namespace, needs_time: bool = True) -> dict[str, Any]:
    """The request's time from ``--at``, or ``--day`` and ``--time``; one of the two forms.

    Raises:
        ConfigError: Both forms, or neither, or ``--day`` without ``--time``.
    """
    day, at = args.day, args.at
    time = getattr(args, "time", None)
    if at is not None:
        if day is not None or time is not None:
            raise ConfigError(
                f"--at {at!r}: give either --at or --day{' and --time' * needs_time}, not both"
            )
        return {"at": at}
    if day is None:
        form = "--day D --time H" if needs_time else "--day D"
        raise ConfigError(f"--at: missing; give --at STAMP (ISO 8601) or {form}")
    if needs_time and time is None:
        raise ConfigError(f"--time: missing; --day {day} needs --time H (hours), or give --at")
    return {"day": day, "time_h": time} if needs_time else {"day": day}


def _cmd_position(args: argparse.Namespace) -> int:
    when = _when(args)
    with _writing(args) as robot:
        answer = _request(robot.position, **when, request_id=args.request_id)
        names = _position_names(robot)
    if args.json:
        return _print_json(answer)
    print(
        f"position {answer['position']}, {names[answer['position'] - 1]} "
        f"(probability {_number(answer['probability'])}, branch {answer['branch']}) "
        f"-- decision {answer['decision_id']}{_stamp(answer)}{_repeat(answer)}"
    )
    return 0


def _cmd_approach(args: argparse.Namespace) -> int:
    when = _when(args)
    with _writing(args) as robot:
        answer = _request(
            robot.approach, **when, position=args.position, request_id=args.request_id
        )
        names = _position_names(robot)
    if args.json:
        return _print_json(answer)
    choice = "deterministic" if answer["deterministic"] else f"density {_number(answer['density'])}"
    where = f"position {answer['position']}, {names[answer['position'] - 1]}"
    if answer["position_branch"] == "override":
        where += ", the operator's choice"
    print(
        f"approach to {answer['distance_m']:.2f} m at {where} ({choice}, branch "
        f"{answer['branch']}) -- decision {answer['decision_id']}{_stamp(answer)}"
        f"{_repeat(answer)}"
    )
    return 0


def _cmd_arrival(args: argparse.Namespace) -> int:
    when = _when(args)
    with _writing(args) as robot:
        answer = _request(robot.arrival, **when, position=args.position, request_id=args.request_id)
        names = _position_names(robot)
    if args.json:
        return _print_json(answer)
    where = (
        f"at position {answer['position']}, {names[answer['position'] - 1]}"
        if answer["position"]
        else "(position not known yet: no position decision today)"
    )
    print(
        f"arrival {answer['arrival']} {where}, day {answer['day']} at {_clock(answer['time_h'])}"
        f"{_stamp(answer)}{_repeat(answer)}"
    )
    return 0


def _cmd_close_day(args: argparse.Namespace) -> int:
    when = _when(args, needs_time=False)
    with _writing(args) as robot:
        answer = _request(robot.close_day, **when)
    if args.json:
        return _print_json(answer)
    if answer["repeat"]:
        print(f"day {answer['day']}: was already closed; nothing changed")
    else:
        ended = answer["days_ended"]
        work = (
            f"the end-of-day work of day{'s' * (len(ended) > 1)} "
            f"{', '.join(str(d) for d in ended)} ran"
            if ended
            else "no end-of-day work was due"
        )
        print(f"day {answer['day']}: closed ({work}; snapshot written)")
    return 0


def _cmd_outcome(args: argparse.Namespace) -> int:
    with _writing(args) as robot:
        answer = _request(robot.outcome, args.decision, args.success)
        status = robot.status()
    if args.json:
        return _print_json(answer)
    what = "success" if answer["success"] else "failure"
    if answer["repeat"]:
        print(f"{answer['decision_id']}: {what} was already recorded; nothing changed")
    else:
        print(
            f"{answer['decision_id']}: {what}, learned ({_count(status['trials'], 'trial')}, "
            f"model version {status['model_version']})"
        )
    return 0


def _cmd_abandon(args: argparse.Namespace) -> int:
    with _writing(args) as robot:
        answer = _request(robot.abandon, args.decision)
    if args.json:
        return _print_json(answer)
    if answer["repeat"]:
        print(f"{answer['decision_id']}: was already abandoned; nothing changed")
    else:
        print(f"{answer['decision_id']}: abandoned (logged, not learned)")
    return 0


def _cmd_status(args: argparse.Namespace) -> int:
    from engage.robot.learner import Learner

    with Learner.open(args.folder, read_only=True) as robot:
        status = robot.status()
        world = robot.core.scenario
        traffic = robot.traffic()
    if args.json:
        return _print_json(status | {"arrivals": traffic.to_json()})
    rate = status["success_rate"]
    shown_rate = "n/a" if rate is None else f"{rate:.3f}"
    days = (
        "none yet"
        if status["day"] is None
        else f"{status['days']} (day {status['first_day']} to {status['day']})"
    )
    rows = [
        ("folder", status["folder"]),
        ("strategy", status["strategy"]),
        ("scenario", _world(world)),
        ("seed", status["seed"]),
        ("days", days),
        ("trials", f"{status['trials']} ({status['successes']} engaged, rate {shown_rate})"),
        ("approaches", f"{status['approaches']} ({status['abandoned']} abandoned)"),
        ("pending", ", ".join(status["pending"]) or "none"),
        ("position decisions", status["position_decisions"]),
        ("model version", status["model_version"]),
        ("events", f"{status['events']} (newest snapshot after event {status['snapshot_seq']})"),
    ]
    rows += _arrival_rows(traffic)
    torn = status["recovery"].get("torn_bytes")
    if torn:
        rows.append(("torn final record", f"{torn} bytes, set aside by the next request"))
    width = max(len(key) for key, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from engage.robot.learner import Learner
    from engage.runs.logs import check_log_destination, log_format, write_log

    out = check_log_destination(args.out)
    folder = Path(args.folder)
    if folder.is_dir() and out.parent.resolve().is_relative_to(folder.resolve()):
        raise ConfigError(f"--out {args.out!r}: inside the state folder; write the log elsewhere")
    with Learner.open(folder, read_only=True) as robot:
        log = robot.trial_log()
        status = robot.status()
    write_log(log, out)
    report = {
        "out": str(out),
        "format": log_format(out)[0],
        "trials": len(log),
        "successes": int(log["success"].sum()),
        "strategy": status["strategy"],
        "scenario": status["scenario"],
    }
    if args.json:
        return _print_json(report)
    note = " (no outcomes yet: engage predict needs at least one trial)" if not len(log) else ""
    print(f"wrote {_count(len(log), 'trial')} to {out}{note}")
    return 0


def _cmd_world(args: argparse.Namespace) -> int:
    from engage.robot.learned_world import learned_world, learned_worlds
    from engage.robot.learner import Learner
    from engage.world.scenario_file import save_scenario

    out = Path(args.out)
    if out.suffix != ".toml":
        raise ConfigError(f"--out {args.out!r}: must be a .toml file (a scenario file)")
    targets = [out] + [draw_path(out, i + 1, args.draws) for i in range(args.draws)]
    folder = Path(args.folder)
    for target in targets:
        if folder.is_dir() and target.parent.resolve().is_relative_to(folder.resolve()):
            raise ConfigError(f"--out {args.out!r}: inside the state folder; write it elsewhere")
        if target.exists() and not args.force:
            raise ConfigError(f"--out: {target} exists; give another path, or --force")
        if not target.parent.is_dir():
            raise ConfigError(f"--out {args.out!r}: the folder {target.parent} does not exist")
    with Learner.open(folder, read_only=True) as robot:
        traffic = robot.traffic()
        worlds = [learned_world(robot, traffic=traffic)]
        if args.draws:
            worlds += learned_worlds(robot, args.draws, seed=args.seed, traffic=traffic)
    for world, target in zip(worlds, targets, strict=True):
        save_scenario(world, target)
    report = {
        "out": [str(t) for t in targets],
        "draws": args.draws,
        "seed": args.seed,
        "trials": robot.status()["trials"],
        "arrivals": traffic.n_arrivals,
        "days": traffic.n_days,
    }
    if args.json:
        return _print_json(report)
    drawn = f" and {_count(args.draws, 'posterior draw')} beside it" if args.draws else ""
    print(
        f"wrote the learned world to {out}{drawn} ({_count(report['trials'], 'trial')}, "
        f"{_count(traffic.n_arrivals, 'arrival')} over {_count(traffic.n_days, 'day')}); "
        f"simulate it with: engage study --scenario {out} ..."
    )
    return 0


def draw_path(out: Path, i: int, k: int) -> Path:
    """The file of draw ``i`` of ``k`` beside ``out``: ``learned-draw-01.toml``."""
    return out.with_name(f"{out.stem}-draw-{i:0{len(str(k))}d}.toml")


def _cmd_verify(args: argparse.Namespace) -> int:
    from engage.robot.verify import verify

    report = verify(args.folder)
    if args.json:
        return _print_json(report)
    torn = report["torn_bytes"]
    note = f"; a torn final record of {torn} bytes (never answered)" if torn else ""
    print(
        f"OK {report['folder']}: {_count(report['events'], 'event')} replayed, "
        f"{_count(report['snapshots_checked'], 'snapshot')} checked, "
        f"{_count(report['trials'], 'trial')}{note}"
    )
    return 0


_HANDLERS: dict[str, Callable[[argparse.Namespace], int]] = {
    "init": _cmd_init,
    "position": _cmd_position,
    "approach": _cmd_approach,
    "outcome": _cmd_outcome,
    "abandon": _cmd_abandon,
    "arrival": _cmd_arrival,
    "close-day": _cmd_close_day,
    "status": _cmd_status,
    "export": _cmd_export,
    "verify": _cmd_verify,
    "world": _cmd_world,
}


# -- helpers --------------------------------------------------------------------------------
@contextmanager
def _writing(args: argparse.Namespace) -> Iterator[Any]:
    """The folder's learner, locked as ``engage robot <command>``, closed afterwards."""
    from engage.robot.learner import Learner

    with Learner.open(args.folder, holder=f"engage robot {args.robot_command}") as robot:
        yield robot


def _request(method: Callable[..., dict[str, Any]], *fields: Any, **options: Any) -> dict:
    """``method(...)``, its :class:`RequestError` naming the command-line option at fault."""
    try:
        return method(*fields, **options)
    except RequestError as err:
        option = _OPTIONS.get(err.field or "")
        if option is None:
            raise
        raise RequestError(f"{option}: {err}", err.field, err.status) from None


@contextmanager
def _warnings_as_lines() -> Iterator[None]:
    """Print the warnings raised inside as one ``engage: warning: ...`` line each."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        try:
            yield
        finally:
            seen = set()
            for warning in caught:
                line = " ".join(str(warning.message).split())
                if line not in seen:
                    seen.add(line)
                    print(f"engage: warning: {line}", file=sys.stderr)


def _print_json(value: dict[str, Any]) -> int:
    print(dumps(value))
    return 0


def _position_names(robot: Any) -> list[str]:
    return list(robot.core.scenario.position_names)


def _world(world: Any) -> str:
    t_lo, t_hi = world.time_bounds_h
    d_lo, d_hi = world.distance_bounds_m
    kind = "" if world.has_truth else f"a site in {world.timezone}, "
    return (
        f"{world.name} ({kind}{_count(world.n_positions, 'position')}, day {t_lo:g}-{t_hi:g} h, "
        f"distances {d_lo:g}-{d_hi:g} m)"
    )


def _arrival_rows(traffic: Any) -> list[tuple[str, Any]]:
    """``engage robot status``'s lines on the arrivals and the rate learned from them."""
    from engage.robot.traffic import MIN_ARRIVALS

    rows: list[tuple[str, Any]] = [
        (
            "arrivals",
            f"{traffic.n_arrivals} ({traffic.n_approached} approached) over "
            f"{traffic.exposure_hours:.1f} h watched on {_count(traffic.n_days, 'day')}",
        )
    ]
    if traffic.overall is not None and traffic.n_arrivals < MIN_ARRIVALS:
        rows.append(
            (
                "arrival rate",
                f"not known yet ({_count(traffic.n_arrivals, 'arrival')}; "
                f"{MIN_ARRIVALS} or more tell it)",
            )
        )
    elif traffic.overall is not None:
        total = traffic.overall.total_per_day
        rows.append(
            (
                "arrival rate",
                f"{total.mean:.1f} a day (95% {total.low:.1f}-{total.high:.1f}); "
                f"{traffic.overall.rate_per_hour(traffic.overall.centres_h).max():.1f} an hour "
                "at the busiest",
            )
        )
    for name, check in (
        ("positions", traffic.position_check),
        ("weekday/weekend", traffic.day_type_check),
    ):
        if check is not None and check.agrees is not None:
            verdict = "one rate" if check.agrees else "different rates"
            rows.append((f"{name} agree?", f"{verdict} (p = {check.p_value:.3f})"))
    return rows


def _clock(hours: float) -> str:
    minutes = round(hours * 60)
    return f"{minutes // 60:02d}:{minutes % 60:02d}"


def _stamp(answer: dict[str, Any]) -> str:
    return f" (at {answer['at']})" if answer.get("at") else ""


def _number(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3g}"


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _repeat(answer: dict[str, Any]) -> str:
    return " (a repeated request: the earlier answer, nothing changed)" if answer["repeat"] else ""
