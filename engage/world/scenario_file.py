"""Reading scenarios from TOML files, with validation that names the offending field; writing them.

Use :func:`load_scenario` with the name of a built-in scenario (``"paper"``) or a path to a TOML
file; :func:`parse_scenario` validates an already-parsed mapping. The format is documented in the
README ("Scenario files") and exemplified by ``engage/world/scenarios/paper.toml``.
:func:`scenario_to_toml` writes a scenario (one built or edited in code) in that format; reading
the text back gives the same scenario, every float bit for bit.

Every problem raises :class:`~engage.system.errors.ConfigError` with a one-line message of the form
``<file>: <field> = <value>: <what would be valid>`` (a value too long to show is cut, an integer
of more than 20 digits abbreviated: ``1000…000 (401 digits)``); a source that is empty, a
directory or missing is named, with the built-in scenarios.

Example:
    >>> world = load_scenario("paper")
    >>> world.n_positions, world.time_bounds_h, world.distance_bounds_m
    (3, (0.0, 12.0), (0.0, 5.0))
"""

from __future__ import annotations

import difflib
import math
import os
import re
import sys
from collections.abc import Mapping, Sequence
from collections.abc import Set as AbstractSet
from importlib import resources
from pathlib import Path
from typing import Any
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError, available_timezones

import tomllib

from engage.system.errors import ConfigError
from engage.system.files import atomic_write
from engage.system.validation import show
from engage.world.scenario import (
    DRIFT_FIELDS,
    WEEKDAYS,
    ArrivalProfile,
    Bump,
    BumpModel,
    Changes,
    DayType,
    Drift,
    GridModel,
    Phase,
    Position,
    Scenario,
    Site,
)

__all__ = [
    "builtin_scenarios",
    "is_site",
    "load_place",
    "load_scenario",
    "parse_place",
    "parse_scenario",
    "place_from_text",
    "read_scenario_text",
    "save_scenario",
    "scenario_from_text",
    "scenario_to_toml",
]

_TOP_KEYS = {"name", "description", "timezone", "domain", "arrivals", "positions"}
#: A world's optional tables of change (:class:`~engage.world.scenario.Changes`); a site has none.
_CHANGE_KEYS = {"calendar", "day_types", "phases", "drift"}
_DRIFT_KEYS = {"position", "bump", *DRIFT_FIELDS}
_CALENDAR_KEYS = {"start"}
_DAY_TYPE_KEYS = {"name", "weekdays", "arrivals", "positions"}
_PHASE_KEYS = {"from_day", "arrivals", "positions"}
#: A replacement position: a name and its new truth, another base position's (``same_as``), or
#: none at all (``closed = true``).
_CHANGED_POSITION_KEYS = {"name", "bumps", "grid", "same_as", "closed"}
#: A site's clock: its opening hours lie within one local day.
_CLOCK_DAY = (0.0, 24.0)
_DOMAIN_KEYS = {"time_h", "distance_m"}
_ARRIVAL_KEYS = {"rate_unit_s", "knots_h", "rates"}
_POSITION_KEYS = {"name", "bumps", "grid"}
_BUMP_KEYS = {"peak", "time_h", "distance_m", "time_width_h", "distance_width_m"}
_GRID_KEYS = {"time_h", "distance_m", "probability"}


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped with engage (``engage/world/scenarios/*.toml``)."""
    folder = resources.files("engage.world") / "scenarios"
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_scenario(source: str | Path = "paper") -> Scenario:
    """Load a built-in scenario by name, or a scenario TOML file by path.

    Args:
        source: A built-in name (see :func:`builtin_scenarios`) or a path to a ``.toml`` file.

    Returns:
        The validated :class:`~engage.world.scenario.Scenario`.

    Raises:
        ConfigError: The file is missing, empty, not TOML, or fails validation.
    """
    text, label = read_scenario_text(source)
    return scenario_from_text(text, label)


def load_place(source: str | Path = "paper") -> Site | Scenario:
    """Load a built-in scenario, a scenario file or a site file (a file without the truth).

    What a robot starts from (``engage robot init``): a :class:`~engage.world.scenario.Site`
    when the file gives no truth, else the world.

    Raises:
        ConfigError: The file is missing, empty, not TOML, or fails validation.
    """
    text, label = read_scenario_text(source)
    return place_from_text(text, label)


def read_scenario_text(source: str | Path = "paper") -> tuple[str, str]:
    """The TOML text of a built-in scenario or a scenario file, and how to name it in errors.

    Args:
        source: A built-in name (see :func:`builtin_scenarios`) or a path to a ``.toml`` file.

    Returns:
        ``(text, label)``: the file's text and the name to put in front of its error messages
        (``scenario 'paper'`` for a built-in, the path as given for a file).

    Raises:
        ConfigError: ``source`` is empty, or names neither a built-in scenario nor a readable
            file (a directory, a path that does not exist, a file that is not text); the message
            names the value and lists the built-in scenarios.
    """
    names = builtin_scenarios()
    if isinstance(source, str) and source in names:
        text = (resources.files("engage.world") / "scenarios" / f"{source}.toml").read_text("utf-8")
        return text, f"scenario '{source}'"
    given = os.fspath(source)
    label = _label(given)
    valid = "give a built-in scenario name or the path of a .toml file"
    builtins = f"(built-in scenarios: {', '.join(names)})"
    if not given.strip():
        raise ConfigError(
            f"{label}: the scenario is empty; give a built-in scenario name "
            f"({', '.join(names)}) or the path of a .toml file"
        )
    path = Path(given)
    try:
        exists, is_dir, is_file = path.exists(), path.is_dir(), path.is_file()
    except (OSError, ValueError) as err:  # a name too long for the file system, a NUL byte
        reason = getattr(err, "strerror", None) or str(err)
        raise ConfigError(f"{label}: not a usable path ({reason}) {builtins}; {valid}") from None
    if not exists:
        close = difflib.get_close_matches(given, names, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ConfigError(f"{label}: no such file {builtins}; {valid}{hint}")
    if is_dir:
        raise ConfigError(f"{label}: a directory, not a scenario file {builtins}; {valid}")
    if not is_file:
        raise ConfigError(f"{label}: not a regular file {builtins}; {valid}")
    try:  # TOML is UTF-8 whatever the locale; a byte-order mark (some editors add one) is skipped
        return path.read_text(encoding="utf-8-sig"), label
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{label}: cannot be read as text ({err})") from None


def _label(text: str) -> str:
    """``text`` as it appears in messages: as given, or quoted if blank or unprintable; cut."""
    shown = text if text and text.isprintable() and text.strip() == text else repr(text)
    return shown if len(shown) <= 200 else f"{shown[:120]}…{shown[-40:]} ({len(text)} characters)"


_KEY_BEFORE = re.compile(r"([A-Za-z0-9_.\"' -]+?)\s*=\s*\[?\s*$")
#: What a number too large for a float is told.
_TOO_LARGE = "too large for a number (a float reaches about 1.8e308)"


def scenario_from_text(text: str, label: str = "scenario") -> Scenario:
    """Parse and validate a scenario's TOML text.

    Args:
        text: The TOML text.
        label: How to name the source in error messages.

    Returns:
        The validated :class:`~engage.world.scenario.Scenario`.

    Raises:
        ConfigError: The text is empty, not TOML, or fails validation.
    """
    return parse_scenario(_parsed(text, label), label=label)


def place_from_text(text: str, label: str = "scenario") -> Site | Scenario:
    """Parse and validate a site's or a scenario's TOML text (:func:`parse_place`).

    Raises:
        ConfigError: The text is empty, not TOML, or fails validation.
    """
    return parse_place(_parsed(text, label), label=label)


def _parsed(text: str, label: str) -> dict[str, Any]:
    """The TOML mapping of ``text``, or a one-line :class:`ConfigError` naming ``label``."""
    if not text.strip():
        raise ConfigError(f"{label}: the file is empty; see the README's 'Scenario files'")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{label}: not valid TOML ({err})") from None
    except RecursionError:
        raise ConfigError(f"{label}: not valid TOML (arrays or tables nested too deeply)") from None
    except ValueError as err:  # an integer literal of more than 4300 digits
        raise ConfigError(_long_integer_message(text, label, err)) from None


def _long_integer_message(text: str, label: str, err: ValueError) -> str:
    """The message for a TOML text that ``tomllib`` refused with a plain ``ValueError``.

    Python converts at most ``sys.get_int_max_str_digits()`` (4300) decimal digits to an ``int``;
    tomllib lets the ``ValueError`` of a longer integer literal through. The message names its
    line and key, and abbreviates it.
    """
    limit = sys.get_int_max_str_digits()
    pattern = rf"(?<![0-9A-Za-z_.])[+-]?[0-9](?:_?[0-9]){{{limit},}}"
    match = re.search(pattern, text) if limit else None
    if match is None:
        return f"{label}: not valid TOML ({err})"
    line = text.count("\n", 0, match.start()) + 1
    before = text[text.rfind("\n", 0, match.start()) + 1 : match.start()]
    key = _KEY_BEFORE.search(before)
    field = f"{key.group(1).strip()} = " if key else ""
    digits = match.group().lstrip("+-").replace("_", "")
    sign = "-" if match.group().startswith("-") else ""
    shown = f"{sign}{digits[:4]}…{digits[-3:]} ({len(digits)} digits)"
    return f"{label}: line {line}: {field}{shown}: {_TOO_LARGE}"


def is_site(data: Mapping[str, Any]) -> bool:
    """Whether a parsed scenario file describes a site: no ``[arrivals]``, no position's truth.

    A site names its positions, its opening hours and its distances, but gives neither the
    arrival rate nor any position's ``bumps`` or ``grid``. A file that gives some of the truth
    and not the rest is neither: it is read as a world, and the missing field is named.
    """
    positions = data.get("positions")
    if "arrivals" in data or not isinstance(positions, list):
        return False
    return not any(isinstance(p, Mapping) and ("bumps" in p or "grid" in p) for p in positions)


def parse_place(data: Mapping[str, Any], label: str = "scenario") -> Site | Scenario:
    """A :class:`~engage.world.scenario.Site` (a file without the truth) or a world.

    The same validator reads both (:func:`is_site`): every field of a site is checked as a
    world's is, its opening hours must lie within a clock day ``[0, 24]``, and ``timezone``
    (optional, default ``"UTC"``) must be an IANA time zone.

    Raises:
        ConfigError: On the first invalid, missing or unknown field.

    Example:
        >>> site = parse_place({"name": "my-mall", "timezone": "Europe/London",
        ...     "domain": {"time_h": [10.0, 22.0], "distance_m": [0.5, 4.0]},
        ...     "positions": [{"name": "entrance"}, {"name": "food court"}]})
        >>> site.positions, site.zone.key
        (('entrance', 'food court'), 'Europe/London')
    """
    if not is_site(data):
        return parse_scenario(data, label)
    v = _Validator(label)
    v.keys(data, _TOP_KEYS - {"arrivals"}, "", required={"domain", "positions"})
    name, description, timezone, time_bounds, distance_bounds = _header(v, data)
    low, high = _CLOCK_DAY
    if not (low <= time_bounds[0] and time_bounds[1] <= high):
        v.fail(
            "domain.time_h",
            list(time_bounds),
            "a site's opening hours, local clock hours within [0, 24] (e.g. [10.0, 22.0])",
        )
    raw_positions = data["positions"]
    if not isinstance(raw_positions, list) or not raw_positions:
        v.fail("positions", raw_positions, "at least one [[positions]] table")
    names = []
    for i, raw in enumerate(raw_positions):
        where = f"positions[{i}]"
        table = v.table(raw, where)
        v.keys(table, {"name"}, where)
        names.append(v.string(table.get("name", where), f"{where}.name"))
    return Site(name, description, time_bounds, distance_bounds, tuple(names), timezone)


def parse_scenario(data: Mapping[str, Any], label: str = "scenario") -> Scenario:
    """Validate a parsed TOML mapping and build a :class:`~engage.world.scenario.Scenario`.

    Args:
        data: The mapping (as returned by ``tomllib.loads``).
        label: How to name the source in error messages.

    Raises:
        ConfigError: On the first invalid, missing or unknown field; a site (a file without the
            truth, :func:`is_site`) is refused in one line naming what it lacks.
    """
    v = _Validator(label)
    if is_site(data):
        raise ConfigError(
            f"{label}: a site, not a world: it has no [arrivals] and no position has bumps or a "
            "grid (the ground truth a simulation needs); a robot can start from it (engage "
            "robot init), a simulation or study cannot"
        )
    v.keys(data, _TOP_KEYS | _CHANGE_KEYS, "", required={"domain", "arrivals", "positions"})
    name, description, timezone, time_bounds, distance_bounds = _header(v, data)
    arrivals = _parse_arrivals(v, data["arrivals"], "arrivals", time_bounds)

    raw_positions = data["positions"]
    if not isinstance(raw_positions, list) or not raw_positions:
        v.fail("positions", raw_positions, "at least one [[positions]] table")
    positions = tuple(
        _parse_position(v, p, f"positions[{i}]", time_bounds, distance_bounds)
        for i, p in enumerate(raw_positions)
    )
    names = [p.name for p in positions]
    if any(k in data for k in _CHANGE_KEYS) and len(set(names)) != len(names):
        twice = next(n for n in names if names.count(n) > 1)
        v.fail("positions", names, f"distinct names in a world that changes ({twice!r} twice)")
    changes = _parse_changes(v, data, positions, time_bounds, distance_bounds)
    return Scenario(
        name=name,
        description=description,
        time_bounds_h=time_bounds,
        distance_bounds_m=distance_bounds,
        positions=positions,
        arrivals=arrivals,
        timezone=timezone,
        changes=changes,
    )


def _parse_arrivals(
    v: _Validator, raw: Any, where: str, time_bounds: tuple[float, float]
) -> ArrivalProfile:
    arr = v.table(raw, where)
    v.keys(arr, _ARRIVAL_KEYS, where, required={"knots_h", "rates"})
    unit = v.number(arr.get("rate_unit_s", 60.0), f"{where}.rate_unit_s", positive=True)
    knots = v.increasing(arr["knots_h"], f"{where}.knots_h")
    rates = v.numbers(arr["rates"], f"{where}.rates", valid="a positive number")
    if len(rates) != len(knots):
        v.fail(f"{where}.rates", f"{len(rates)} values", f"one rate per knot ({len(knots)})")
    for i, r in enumerate(rates):
        if r <= 0:
            v.fail(f"{where}.rates[{i}]", r, "rates must be positive")
    if knots[0] > time_bounds[0] or knots[-1] < time_bounds[1]:
        v.fail(f"{where}.knots_h", list(knots), f"knots must span domain.time_h {time_bounds}")
    return ArrivalProfile(knots_h=knots, rates=rates, rate_unit_s=unit)


def _parse_changed_positions(
    v: _Validator,
    raw: Any,
    where: str,
    base: tuple[Position, ...],
    time_bounds: tuple[float, float],
    distance_bounds: tuple[float, float],
) -> tuple[Position, ...]:
    """Replacement positions: each names a base position and gives its new truth."""
    if not isinstance(raw, list) or not raw:
        v.fail(where, raw, f"a non-empty list of [[{where.split('[')[0]}]] tables")
    by_name = {p.name: p for p in base}
    out: list[Position] = []
    for i, item in enumerate(raw):
        here = f"{where}[{i}]"
        table = v.table(item, here)
        v.keys(table, _CHANGED_POSITION_KEYS, here, required={"name"})
        name = v.string(table["name"], f"{here}.name")
        if name not in by_name:
            v.fail(f"{here}.name", name, f"one of the world's positions: {', '.join(by_name)}")
        if name in (p.name for p in out):
            v.fail(f"{here}.name", name, "each position at most once in one table of change")
        ways = [k for k in ("bumps", "grid", "same_as", "closed") if k in table]
        if len(ways) != 1:
            v.fail(here, sorted(table), "the name and exactly one of bumps, grid, same_as, closed")
        if "same_as" in table:
            other = v.string(table["same_as"], f"{here}.same_as")
            if other not in by_name:
                v.fail(
                    f"{here}.same_as", other, f"one of the world's positions: {', '.join(by_name)}"
                )
            out.append(Position(name=name, model=by_name[other].model))
        elif "closed" in table:
            if table["closed"] is not True:
                v.fail(f"{here}.closed", table["closed"], "true (the position is closed: p = 0)")
            nobody = Bump(0.0, time_bounds[0], distance_bounds[0], 1.0, 1.0)
            out.append(Position(name=name, model=BumpModel((nobody,))))
        else:
            fields = {k: table[k] for k in ("name", "bumps", "grid") if k in table}
            out.append(_parse_position(v, fields, here, time_bounds, distance_bounds))
    return tuple(out)


def _parse_changes(
    v: _Validator,
    data: Mapping[str, Any],
    positions: tuple[Position, ...],
    time_bounds: tuple[float, float],
    distance_bounds: tuple[float, float],
) -> Changes | None:
    """``[calendar]``, ``[[day_types]]`` and ``[[phases]]``: a world's :class:`Changes`."""
    if not any(k in data for k in _CHANGE_KEYS):
        return None
    start = None
    if "calendar" in data:
        calendar = v.table(data["calendar"], "calendar")
        v.keys(calendar, _CALENDAR_KEYS, "calendar", required=_CALENDAR_KEYS)
        start = _weekday(v, calendar["start"], "calendar.start")
    day_types = []
    covered: dict[str, str] = {}
    for i, item in enumerate(_tables(v, data.get("day_types", []), "day_types")):
        here = f"day_types[{i}]"
        v.keys(item, _DAY_TYPE_KEYS, here, required={"name", "weekdays"})
        if start is None:
            v.fail(here, item.get("name"), "a [calendar] with the weekday of day 1 (start = ...)")
        kind = v.string(item["name"], f"{here}.name")
        raw_days = item["weekdays"]
        if not isinstance(raw_days, list) or not raw_days:
            v.fail(f"{here}.weekdays", raw_days, "a non-empty list of weekday names")
        weekdays = tuple(_weekday(v, d, f"{here}.weekdays[{j}]") for j, d in enumerate(raw_days))
        for day in weekdays:
            if day in covered:
                v.fail(
                    f"{here}.weekdays",
                    list(weekdays),
                    f"weekdays of no other day type ({day} is {covered[day]!r}'s)",
                )
            covered[day] = kind
        arrivals, changed = _what_changes(
            v, item, here, "of its own", positions, time_bounds, distance_bounds
        )
        day_types.append(DayType(kind, weekdays, arrivals, changed))
    phases: list[Phase] = []
    for i, item in enumerate(_tables(v, data.get("phases", []), "phases")):
        here = f"phases[{i}]"
        v.keys(item, _PHASE_KEYS, here, required={"from_day"})
        first = item["from_day"]
        if isinstance(first, bool) or not isinstance(first, int) or first < 2:
            v.fail(f"{here}.from_day", first, "an integer >= 2 (day 1 is the base world)")
        if phases and first <= phases[-1].from_day:
            v.fail(
                f"{here}.from_day", first, f"a day after the phase before's ({phases[-1].from_day})"
            )
        arrivals, changed = _what_changes(
            v, item, here, "that change", positions, time_bounds, distance_bounds
        )
        phases.append(Phase(first, arrivals, changed))
    drift: list[Drift] = []
    by_name = {p.name: p for p in positions}
    for i, item in enumerate(_tables(v, data.get("drift", []), "drift")):
        here = f"drift[{i}]"
        v.keys(item, _DRIFT_KEYS, here, required={"position"})
        name = v.string(item["position"], f"{here}.position")
        if name not in by_name:
            v.fail(f"{here}.position", name, f"one of the world's positions: {', '.join(by_name)}")
        model = by_name[name].model
        n_bumps = len(model.bumps) if isinstance(model, BumpModel) else 0
        if not n_bumps:
            v.fail(f"{here}.position", name, "a position of bumps (a measured grid cannot drift)")
        bump = item.get("bump", 0)
        if isinstance(bump, bool) or not isinstance(bump, int) or not 0 <= bump < n_bumps:
            v.fail(f"{here}.bump", bump, f"a bump index in 0..{n_bumps - 1}")
        rates = tuple(
            (field, v.number(item[key], f"{here}.{key}"))
            for key, field in DRIFT_FIELDS.items()
            if key in item
        )
        if not rates:
            v.fail(here, sorted(item), f"a change a day: one or more of {', '.join(DRIFT_FIELDS)}")
        if any((d.position, d.bump) == (name, bump) for d in drift):
            v.fail(here, f"{name} bump {bump}", "each bump in one [[drift]] table")
        drift.append(Drift(position=name, bump=bump, per_day=rates))
    return Changes(
        start_weekday=start, day_types=tuple(day_types), phases=tuple(phases), drift=tuple(drift)
    )


def _what_changes(
    v: _Validator,
    item: Mapping[str, Any],
    here: str,
    wording: str,
    positions: tuple[Position, ...],
    time_bounds: tuple[float, float],
    distance_bounds: tuple[float, float],
) -> tuple[ArrivalProfile | None, tuple[Position, ...]]:
    """A day type's or a phase's own arrivals and/or replacement positions (one at least)."""
    if "arrivals" not in item and "positions" not in item:
        v.fail(here, sorted(item), f"arrivals and/or positions {wording}")
    arrivals = (
        _parse_arrivals(v, item["arrivals"], f"{here}.arrivals", time_bounds)
        if "arrivals" in item
        else None
    )
    changed = (
        _parse_changed_positions(
            v, item["positions"], f"{here}.positions", positions, time_bounds, distance_bounds
        )
        if "positions" in item
        else ()
    )
    return arrivals, changed


def _weekday(v: _Validator, value: Any, field: str) -> str:
    if not isinstance(value, str) or value.lower() not in WEEKDAYS:
        close = difflib.get_close_matches(str(value).lower(), WEEKDAYS, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        v.fail(field, value, f"must be a weekday ({', '.join(WEEKDAYS)}){hint}")
    return str(value).lower()


def _tables(v: _Validator, raw: Any, field: str) -> list[Mapping[str, Any]]:
    if not isinstance(raw, list):
        v.fail(field, raw, f"a list of [[{field}]] tables")
    return [v.table(item, f"{field}[{i}]") for i, item in enumerate(raw)]


def _header(
    v: _Validator, data: Mapping[str, Any]
) -> tuple[str, str, str, tuple[float, float], tuple[float, float]]:
    """The fields a site and a world share: name, description, time zone and domain."""
    name = v.string(data.get("name", "custom"), "name")
    description = v.string(data.get("description", ""), "description")
    timezone = v.timezone(data.get("timezone", "UTC"), "timezone")
    domain = v.table(data["domain"], "domain")
    v.keys(domain, _DOMAIN_KEYS, "domain", required=_DOMAIN_KEYS)
    time_bounds = v.bounds(domain["time_h"], "domain.time_h")
    distance_bounds = v.bounds(domain["distance_m"], "domain.distance_m")
    return name, description, timezone, time_bounds, distance_bounds


def _parse_position(
    v: _Validator,
    raw: Any,
    where: str,
    time_bounds: tuple[float, float],
    distance_bounds: tuple[float, float],
) -> Position:
    table = v.table(raw, where)
    v.keys(table, _POSITION_KEYS, where)
    name = v.string(table.get("name", where), f"{where}.name")
    if ("bumps" in table) == ("grid" in table):
        v.fail(where, sorted(table), "exactly one of 'bumps' (list of tables) or 'grid' (table)")
    if "bumps" in table:
        raw_bumps = table["bumps"]
        if not isinstance(raw_bumps, list) or not raw_bumps:
            v.fail(f"{where}.bumps", raw_bumps, "a non-empty list of [[positions.bumps]] tables")
        bumps = []
        for j, rb in enumerate(raw_bumps):
            here = f"{where}.bumps[{j}]"
            b = v.table(rb, here)
            v.keys(b, _BUMP_KEYS, here, required=_BUMP_KEYS)
            bumps.append(
                Bump(
                    peak=v.probability(b["peak"], f"{here}.peak"),
                    time_h=v.number(b["time_h"], f"{here}.time_h"),
                    distance_m=v.number(b["distance_m"], f"{here}.distance_m"),
                    time_width_h=v.number(b["time_width_h"], f"{here}.time_width_h", positive=True),
                    distance_width_m=v.number(
                        b["distance_width_m"], f"{here}.distance_width_m", positive=True
                    ),
                )
            )
        return Position(name=name, model=BumpModel(tuple(bumps)))
    here = f"{where}.grid"
    g = v.table(table["grid"], here)
    v.keys(g, _GRID_KEYS, here, required=_GRID_KEYS)
    tg = v.increasing(g["time_h"], f"{here}.time_h")
    dg = v.increasing(g["distance_m"], f"{here}.distance_m")
    rows = g["probability"]
    if not isinstance(rows, list) or len(rows) != len(tg):
        v.fail(f"{here}.probability", rows, f"{len(tg)} rows (one per grid time)")
    table_values = []
    for i, row in enumerate(rows):
        values = v.numbers(row, f"{here}.probability[{i}]", valid="a probability in [0, 1]")
        if len(values) != len(dg):
            v.fail(f"{here}.probability[{i}]", list(values), f"{len(dg)} values (one per distance)")
        table_values.append(
            tuple(v.probability(x, f"{here}.probability[{i}][{j}]") for j, x in enumerate(values))
        )
    return Position(name=name, model=GridModel(tg, dg, tuple(table_values)))


class _Validator:
    """Small helpers that raise :class:`ConfigError` naming the field and the value."""

    def __init__(self, label: str) -> None:
        self.label = label

    def fail(self, field: str, value: Any, valid: str) -> None:
        raise ConfigError(f"{self.label}: {field} = {show(value)}: {valid}")

    def keys(
        self,
        table: Mapping[str, Any],
        allowed: set[str],
        where: str,
        required: AbstractSet[str] = frozenset(),
    ) -> None:
        prefix = f"{where}." if where else ""
        for key in table:
            if key not in allowed:
                self.fail(
                    f"{prefix}{key}", table[key], f"unknown key; valid keys: {sorted(allowed)}"
                )
        for key in sorted(required):
            if key not in table:
                raise ConfigError(f"{self.label}: {prefix}{key} is missing (required)")

    def table(self, value: Any, field: str) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            self.fail(field, value, "a table")
        return value

    def string(self, value: Any, field: str) -> str:
        if not isinstance(value, str):
            self.fail(field, value, "a string")
        return value

    def timezone(self, value: Any, field: str) -> str:
        """An IANA time zone's name (``Europe/London``, ``UTC``), checked against the database."""
        name = self.string(value, field)
        try:
            ZoneInfo(name)
        except (ZoneInfoNotFoundError, ValueError):
            close = difflib.get_close_matches(name, sorted(available_timezones()), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            self.fail(field, value, f"an IANA time zone such as 'Europe/London' or 'UTC'{hint}")
        return name

    def number(
        self, value: Any, field: str, positive: bool = False, valid: str | None = None
    ) -> float:
        """``value`` as a finite float; ``valid`` says what the field takes (for messages)."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(field, value, "a number")
        try:
            x = float(value)
        except OverflowError:  # an integer beyond the float range (1e400 written as digits)
            kind = valid or ("a positive number" if positive else "a finite number")
            self.fail(field, value, f"{_TOO_LARGE}; valid: {kind}")
        if not math.isfinite(x):
            self.fail(field, value, "a finite number")
        if positive and x <= 0:
            self.fail(field, value, "a positive number")
        return x

    def numbers(self, value: Any, field: str, valid: str | None = None) -> tuple[float, ...]:
        if not isinstance(value, list) or not value:
            self.fail(field, value, "a non-empty list of numbers")
        return tuple(self.number(x, f"{field}[{i}]", valid=valid) for i, x in enumerate(value))

    def probability(self, value: Any, field: str) -> float:
        x = self.number(value, field, valid="a probability in [0, 1]")
        if not 0.0 <= x <= 1.0:
            self.fail(field, value, "a probability in [0, 1]")
        return x

    def bounds(self, value: Any, field: str) -> tuple[float, float]:
        xs = self.numbers(value, field)
        if len(xs) != 2:
            self.fail(field, list(xs), "two numbers [low, high]")
        if not xs[0] < xs[1]:
            self.fail(field, list(xs), "an interval [low, high] with low < high")
        return xs[0], xs[1]

    def increasing(self, value: Any, field: str) -> tuple[float, ...]:
        xs = self.numbers(value, field)
        if len(xs) < 2:
            self.fail(field, list(xs), "at least two values")
        if any(b <= a for a, b in zip(xs, xs[1:], strict=False)):
            self.fail(field, list(xs), "strictly increasing values")
        return xs


# -- writing ------------------------------------------------------------------------------------


def scenario_to_toml(scenario: Scenario | Site) -> str:
    """The TOML text of ``scenario``, in the format :func:`scenario_from_text` reads.

    Reading the text back gives the same scenario: every float is written as its ``repr``, the
    shortest text that reads back as exactly the same float, and every string is escaped as a
    TOML basic string. Bump positions become ``[[positions.bumps]]`` tables and grid positions a
    ``[positions.grid]`` table.

    Args:
        scenario: The scenario to write (for example one built in code, or edited with
            :func:`dataclasses.replace`).

    Returns:
        The TOML text, ending with a newline.

    Raises:
        ConfigError: A name or description holds a character TOML cannot write (a lone
            surrogate).
        TypeError: A position's model is neither a :class:`~engage.world.scenario.BumpModel` nor a
            :class:`~engage.world.scenario.GridModel`.

    Example:
        >>> paper = load_scenario("paper")
        >>> text = scenario_to_toml(paper)
        >>> print(text.split("[[positions]]")[0].strip())  # doctest: +ELLIPSIS
        name = "paper"
        description = "Shopping mall, three waiting positions, ..."
        <BLANKLINE>
        [domain]
        time_h = [0.0, 12.0]
        distance_m = [0.0, 5.0]
        <BLANKLINE>
        [arrivals]
        rate_unit_s = 30.0
        knots_h = [0.0, 2.0, 3.5, 5.0, 7.0, 8.5, 10.0, 12.0]
        rates = [0.0333333333333333, ...]
        >>> scenario_from_text(text) == paper
        True
    """
    lines = [
        f"name = {_toml_string(scenario.name, 'name')}",
        f"description = {_toml_string(scenario.description, 'description')}",
    ]
    if scenario.timezone != "UTC":  # the default: written only when it says something
        lines.append(f"timezone = {_toml_string(scenario.timezone, 'timezone')}")
    lines += [
        "",
        "[domain]",
        f"time_h = {_toml_floats(scenario.time_bounds_h)}",
        f"distance_m = {_toml_floats(scenario.distance_bounds_m)}",
    ]
    if isinstance(scenario, Site):
        for i, name in enumerate(scenario.positions):
            lines += ["", "[[positions]]", f"name = {_toml_string(name, f'positions[{i}]')}"]
        return "\n".join(lines) + "\n"
    lines += ["", *_arrival_lines("arrivals", scenario.arrivals)]
    for i, position in enumerate(scenario.positions):
        lines += ["", *_position_lines("positions", position, f"positions[{i}]")]
    changes = scenario.changes
    if changes is not None:
        if changes.start_weekday is not None:
            lines += ["", "[calendar]", f"start = {_toml_string(changes.start_weekday, 'start')}"]
        for kind in changes.day_types:
            days = ", ".join(_toml_string(d, "weekdays") for d in kind.weekdays)
            lines += ["", "[[day_types]]", f"name = {_toml_string(kind.name, 'day_types')}"]
            lines += [f"weekdays = [{days}]"]
            lines += _change_lines("day_types", kind.arrivals, kind.positions)
        for phase in changes.phases:
            lines += ["", "[[phases]]", f"from_day = {phase.from_day}"]
            lines += _change_lines("phases", phase.arrivals, phase.positions)
        keys = {field: key for key, field in DRIFT_FIELDS.items()}
        for move in changes.drift:
            lines += ["", "[[drift]]", f"position = {_toml_string(move.position, 'drift')}"]
            lines += [f"bump = {move.bump}"]
            lines += [f"{keys[field]} = {_toml_float(rate)}" for field, rate in move.per_day]
    return "\n".join(lines) + "\n"


def _arrival_lines(header: str, arrivals: ArrivalProfile) -> list[str]:
    return [
        f"[{header}]",
        f"rate_unit_s = {_toml_float(arrivals.rate_unit_s)}",
        f"knots_h = {_toml_floats(arrivals.knots_h)}",
        f"rates = {_toml_floats(arrivals.rates)}",
    ]


def _change_lines(
    table: str, arrivals: ArrivalProfile | None, positions: tuple[Position, ...]
) -> list[str]:
    lines = _arrival_lines(f"{table}.arrivals", arrivals) if arrivals is not None else []
    for i, position in enumerate(positions):
        lines += _position_lines(f"{table}.positions", position, f"{table}.positions[{i}]")
    return lines


def _position_lines(table: str, position: Position, where: str) -> list[str]:
    lines = [f"[[{table}]]", f"name = {_toml_string(position.name, where)}"]
    model = position.model
    if isinstance(model, BumpModel):
        for bump in model.bumps:
            lines += [
                f"[[{table}.bumps]]",
                f"peak = {_toml_float(bump.peak)}",
                f"time_h = {_toml_float(bump.time_h)}",
                f"distance_m = {_toml_float(bump.distance_m)}",
                f"time_width_h = {_toml_float(bump.time_width_h)}",
                f"distance_width_m = {_toml_float(bump.distance_width_m)}",
            ]
    elif isinstance(model, GridModel):
        lines += [
            f"[{table}.grid]",
            f"time_h = {_toml_floats(model.time_h)}",
            f"distance_m = {_toml_floats(model.distance_m)}",
            "probability = [",
            *(f"    {_toml_floats(row)}," for row in model.probability_table),
            "]",
        ]
    else:
        raise TypeError(
            f"{where}.model: {type(model).__name__} cannot be written to a scenario "
            "file (valid: BumpModel or GridModel)"
        )
    return lines


def save_scenario(scenario: Scenario | Site, path: str | Path) -> Path:
    """Write ``scenario`` to ``path`` as TOML, unless the file already holds exactly that text.

    The write is atomic (:func:`engage.system.files.atomic_write`) and the folder is created;
    a file that already holds the text is left as it is (its time stamps too), so a resumed
    run that writes its worlds again changes nothing.

    Returns:
        ``path``, as a :class:`~pathlib.Path`.

    Raises:
        StorageError: The write was refused.
    """
    path = Path(path)
    text = scenario_to_toml(scenario)
    if not (path.is_file() and path.read_text(encoding="utf-8") == text):
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, text.encode("utf-8"))
    return path


def _toml_float(value: float) -> str:
    """A TOML float that reads back as exactly ``float(value)`` (``repr`` is the shortest)."""
    x = float(value)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(x)


def _toml_floats(values: Sequence[float]) -> str:
    return "[" + ", ".join(_toml_float(v) for v in values) + "]"


_TOML_ESCAPES = {
    '"': '\\"',
    "\\": "\\\\",
    "\b": "\\b",
    "\t": "\\t",
    "\n": "\\n",
    "\f": "\\f",
    "\r": "\\r",
}


def _toml_string(text: str, field: str) -> str:
    r"""``text`` as a TOML basic string: quotes, backslashes and control characters escaped.

    Example:
        >>> print(_toml_string('a "b"\n\x7f', "name"))
        "a \"b\"\n\u007F"
    """
    out = []
    for char in str(text):
        code = ord(char)
        if char in _TOML_ESCAPES:
            out.append(_TOML_ESCAPES[char])
        elif code < 0x20 or code == 0x7F:
            out.append(f"\\u{code:04X}")
        elif 0xD800 <= code <= 0xDFFF:
            raise ConfigError(
                f"{field} = {show(text)}: holds a lone surrogate ({code:#x}), which TOML cannot "
                "write; valid: a string of Unicode characters"
            )
        else:
            out.append(char)
    return '"' + "".join(out) + '"'
