"""Reading scenarios from TOML files, with validation that names the offending field.

Use :func:`load_scenario` with the name of a built-in scenario (``"paper"``) or a path to a TOML
file; :func:`parse_scenario` validates an already-parsed mapping. The format is documented in the
README ("Scenario files") and exemplified by ``engage/scenarios/paper.toml``.

Every problem raises :class:`~engage.errors.ConfigError` with a one-line message of the form
``<file>: <field> = <value>: <what would be valid>``.

Example:
    >>> world = load_scenario("paper")
    >>> world.n_positions, world.time_bounds_h, world.distance_bounds_m
    (3, (0.0, 12.0), (0.0, 5.0))
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import tomllib

from engage.errors import ConfigError
from engage.scenario import ArrivalProfile, Bump, BumpModel, GridModel, Position, Scenario

__all__ = [
    "builtin_scenarios",
    "load_scenario",
    "parse_scenario",
    "read_scenario_text",
    "scenario_from_text",
]

_TOP_KEYS = {"name", "description", "domain", "arrivals", "positions"}
_DOMAIN_KEYS = {"time_h", "distance_m"}
_ARRIVAL_KEYS = {"rate_unit_s", "knots_h", "rates"}
_POSITION_KEYS = {"name", "bumps", "grid"}
_BUMP_KEYS = {"peak", "time_h", "distance_m", "time_width_h", "distance_width_m"}
_GRID_KEYS = {"time_h", "distance_m", "probability"}


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped with engage (``engage/scenarios/*.toml``)."""
    folder = resources.files("engage") / "scenarios"
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_scenario(source: str | Path = "paper") -> Scenario:
    """Load a built-in scenario by name, or a scenario TOML file by path.

    Args:
        source: A built-in name (see :func:`builtin_scenarios`) or a path to a ``.toml`` file.

    Returns:
        The validated :class:`~engage.scenario.Scenario`.

    Raises:
        ConfigError: The file is missing, empty, not TOML, or fails validation.
    """
    text, label = read_scenario_text(source)
    return scenario_from_text(text, label)


def read_scenario_text(source: str | Path = "paper") -> tuple[str, str]:
    """The TOML text of a built-in scenario or a scenario file, and how to name it in errors.

    Raises:
        ConfigError: The file is missing, not a file, or not readable text.
    """
    if isinstance(source, str) and source in builtin_scenarios():
        text = (resources.files("engage") / "scenarios" / f"{source}.toml").read_text()
        return text, f"scenario '{source}'"
    path = Path(source)
    label = str(path)
    if not path.exists():
        names = ", ".join(builtin_scenarios())
        raise ConfigError(f"{label}: no such file (built-in scenarios: {names})")
    if not path.is_file():
        raise ConfigError(f"{label}: not a file")
    try:
        return path.read_text(), label
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{label}: cannot be read as text ({err})") from None


def scenario_from_text(text: str, label: str = "scenario") -> Scenario:
    """Parse and validate a scenario's TOML text.

    Raises:
        ConfigError: The text is empty, not TOML, or fails validation.
    """
    if not text.strip():
        raise ConfigError(f"{label}: the file is empty; see the README's 'Scenario files'")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{label}: not valid TOML ({err})") from None
    return parse_scenario(data, label=label)


def parse_scenario(data: Mapping[str, Any], label: str = "scenario") -> Scenario:
    """Validate a parsed TOML mapping and build a :class:`~engage.scenario.Scenario`.

    Args:
        data: The mapping (as returned by ``tomllib.loads``).
        label: How to name the source in error messages.

    Raises:
        ConfigError: On the first invalid, missing or unknown field.
    """
    v = _Validator(label)
    v.keys(data, _TOP_KEYS, "", required={"domain", "arrivals", "positions"})
    name = v.string(data.get("name", "custom"), "name")
    description = v.string(data.get("description", ""), "description")

    domain = v.table(data["domain"], "domain")
    v.keys(domain, _DOMAIN_KEYS, "domain", required=_DOMAIN_KEYS)
    time_bounds = v.bounds(domain["time_h"], "domain.time_h")
    distance_bounds = v.bounds(domain["distance_m"], "domain.distance_m")

    arr = v.table(data["arrivals"], "arrivals")
    v.keys(arr, _ARRIVAL_KEYS, "arrivals", required={"knots_h", "rates"})
    unit = v.number(arr.get("rate_unit_s", 60.0), "arrivals.rate_unit_s", positive=True)
    knots = v.increasing(arr["knots_h"], "arrivals.knots_h")
    rates = v.numbers(arr["rates"], "arrivals.rates")
    if len(rates) != len(knots):
        v.fail("arrivals.rates", f"{len(rates)} values", f"one rate per knot ({len(knots)})")
    for i, r in enumerate(rates):
        if r <= 0:
            v.fail(f"arrivals.rates[{i}]", r, "rates must be positive")
    if knots[0] > time_bounds[0] or knots[-1] < time_bounds[1]:
        v.fail("arrivals.knots_h", list(knots), f"knots must span domain.time_h {time_bounds}")

    raw_positions = data["positions"]
    if not isinstance(raw_positions, list) or not raw_positions:
        v.fail("positions", raw_positions, "at least one [[positions]] table")
    positions = tuple(
        _parse_position(v, p, f"positions[{i}]", time_bounds, distance_bounds)
        for i, p in enumerate(raw_positions)
    )
    return Scenario(
        name=name,
        description=description,
        time_bounds_h=time_bounds,
        distance_bounds_m=distance_bounds,
        positions=positions,
        arrivals=ArrivalProfile(knots_h=knots, rates=rates, rate_unit_s=unit),
    )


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
        values = v.numbers(row, f"{here}.probability[{i}]")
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
        raise ConfigError(f"{self.label}: {field} = {value!r}: {valid}")

    def keys(
        self,
        table: Mapping[str, Any],
        allowed: set[str],
        where: str,
        required: set[str] = frozenset(),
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

    def number(self, value: Any, field: str, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(field, value, "a number")
        x = float(value)
        if not math.isfinite(x):
            self.fail(field, value, "a finite number")
        if positive and x <= 0:
            self.fail(field, value, "a positive number")
        return x

    def numbers(self, value: Any, field: str) -> tuple[float, ...]:
        if not isinstance(value, list) or not value:
            self.fail(field, value, "a non-empty list of numbers")
        return tuple(self.number(x, f"{field}[{i}]") for i, x in enumerate(value))

    def probability(self, value: Any, field: str) -> float:
        x = self.number(value, field)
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
