"""A seeded family of worlds: random scenarios drawn from stated ranges.

Use this module when a result should hold beyond the paper's one world: to compare strategies
across many worlds (does a learner beat random everywhere, or only in the mall?), to look for the
worlds where it fails, or to feed property tests. The built-in scenarios (``narrow``,
``several-good``, ``flat``, beside ``paper``) are hand-picked corners of the same family; this
module draws the rest of it.

:func:`generate_world` draws one :class:`~engage.world.scenario.Scenario` from a :class:`WorldSpec`
with ``numpy.random.default_rng(seed)``: the same seed and spec always give the same world, bit for
bit. The default ranges (all draws uniform on the closed range unless said otherwise):

- **positions**: 2 to 6 (``n_positions``), named ``position 1`` ... ``position N``;
- **bumps per position**: 1 to 3 (``bumps_per_position``), each a Gaussian bump
  (:class:`~engage.world.scenario.Bump`) with
  - peak in [0.3, 0.95] (``peak``),
  - centre anywhere in the time and distance domains,
  - time width (standard deviation) in [0.05, 0.25] of the day's length (``time_width``: 0.6 h to
    3 h on the paper's 12 h day; the paper's reconstruction uses 1.16 h = 0.097),
  - distance width in [0.1, 0.4] of the distance range (``distance_width``: 0.5 m to 2 m on the
    paper's 5 m; the paper's uses 1.48 m = 0.296);
- **measured grids**: each position is, with probability 0.25 (``grid_probability``), given as a
  :class:`~engage.world.scenario.GridModel` instead: a bump model drawn as above, sampled on an
  evenly spaced 7 x 6 (time x distance) grid spanning the domains (``grid_shape``), plus Gaussian
  noise of standard deviation 0.03 (``grid_noise``), clipped to [0, 0.95] (0 to the top of ``peak``)
  and rounded to 3 decimals -- as a table of success rates measured in bins would look;
- **arrivals**: a base rate plus 1 or 2 (``arrival_peaks``) Gaussian peaks, each centred anywhere
  in the day, as high as 1 to 3 times the base (``arrival_peak_height``), with a width of 0.06 to
  0.2 of the day (``arrival_peak_width``); tabulated at 25 evenly spaced knots (``arrival_knots``;
  piecewise linear between them, as every scenario's profile is), per 30 s (``rate_unit_s``), and
  scaled so that the expected number of arrivals a day is drawn from [60, 100]
  (``arrivals_per_day``; the paper's world has 81.5);
- **domains**: the paper's, 0-12 h and 0-5 m (``time_bounds_h``, ``distance_bounds_m``); with
  ``day_length_h`` or ``max_distance_m`` set to a range, the day's length (from
  ``time_bounds_h[0]``) or the distance domain's upper end (from ``distance_bounds_m[0]``) is
  drawn from it instead.

Bump numbers are rounded to 4 decimals (and kept inside their ranges) so that a generated world
written with :func:`~engage.world.scenario_file.scenario_to_toml` reads well. Every world is built
by :func:`~engage.world.scenario_file.parse_scenario` from the mapping a TOML file would give, so
engage's own validator passes every one. Its ``description`` says what was drawn.

Example:
    >>> from engage.world.baselines import optimal_expected, random_expected
    >>> world = generate_world(7)
    >>> world.name, world == generate_world(7), world == generate_world(8)
    ('generated-7', True, False)
    >>> 2 <= world.n_positions <= 6
    True
    >>> random_expected(world) < optimal_expected(world) <= world.max_probability
    True
    >>> [w.name for w in generate_worlds(3, seed=10)]
    ['generated-10', 'generated-11', 'generated-12']
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from engage.system.validation import PROBABILITY, Integer, Pair, Real, check
from engage.world.scenario import Bump, BumpModel, Scenario
from engage.world.scenario_file import parse_scenario

__all__ = ["WorldSpec", "generate_world", "generate_worlds"]

#: Decimals kept in drawn bump numbers (peaks, centres, widths).
_BUMP_DECIMALS = 4
#: Decimals kept in a measured grid's probabilities.
_GRID_DECIMALS = 3

Range = tuple[float, float]
IntRange = tuple[int, int]


@dataclass(frozen=True)
class WorldSpec:
    """The ranges a generated world is drawn from (see the module docstring for the defaults).

    Every range is a closed ``(low, high)`` pair; ``low == high`` fixes the value.

    Args:
        n_positions: Number of waiting positions (integers, ``low >= 1``).
        bumps_per_position: Gaussian bumps per position (integers, ``low >= 1``).
        peak: Peak probability of a bump (in [0, 1]).
        time_width: A bump's time standard deviation, as a fraction of the day's length (> 0).
        distance_width: A bump's distance standard deviation, as a fraction of the distance
            range (> 0).
        grid_probability: Probability that a position is given as a measured grid, in [0, 1].
        grid_shape: ``(times, distances)`` knots of a measured grid (each >= 2).
        grid_noise: Standard deviation of the noise added to a measured grid (>= 0).
        arrival_peaks: Number of peaks of the arrival profile (integers, ``low >= 1``).
        arrival_peak_height: A peak's height above the base rate, as a multiple of it (>= 0).
        arrival_peak_width: A peak's standard deviation, as a fraction of the day's length (> 0).
        arrival_knots: Evenly spaced knots of the arrival profile (>= 2).
        arrivals_per_day: Expected arrivals a day (> 0).
        rate_unit_s: The unit the rates are written in, in seconds (> 0).
        time_bounds_h: The time domain; its start is kept when ``day_length_h`` is drawn.
        distance_bounds_m: The distance domain; its start is kept when ``max_distance_m`` is drawn.
        day_length_h: If set, the day's length in hours is drawn from this range (> 0).
        max_distance_m: If set, the distance domain's upper end is drawn from this range (above
            ``distance_bounds_m[0]``).

    Raises:
        ValueError: A range is reversed or out of its bounds.
    """

    n_positions: IntRange = (2, 6)
    bumps_per_position: IntRange = (1, 3)
    peak: Range = (0.3, 0.95)
    time_width: Range = (0.05, 0.25)
    distance_width: Range = (0.1, 0.4)
    grid_probability: float = 0.25
    grid_shape: tuple[int, int] = (7, 6)
    grid_noise: float = 0.03
    arrival_peaks: IntRange = (1, 2)
    arrival_peak_height: Range = (1.0, 3.0)
    arrival_peak_width: Range = (0.06, 0.2)
    arrival_knots: int = 25
    arrivals_per_day: Range = (60.0, 100.0)
    rate_unit_s: float = 30.0
    time_bounds_h: Range = (0.0, 12.0)
    distance_bounds_m: Range = (0.0, 5.0)
    day_length_h: Range | None = None
    max_distance_m: Range | None = None

    def __post_init__(self) -> None:
        """Check every range: ordered, finite and inside its bounds."""
        counts = Pair(Integer(1), strict=False)
        ranges = {
            "n_positions": counts,
            "bumps_per_position": counts,
            "peak": Pair(Real(0, 1), strict=False),
            "time_width": _POSITIVE_RANGE,
            "distance_width": _POSITIVE_RANGE,
            "arrival_peaks": counts,
            "arrival_peak_height": Pair(Real(0), strict=False),
            "arrival_peak_width": _POSITIVE_RANGE,
            "arrivals_per_day": _POSITIVE_RANGE,
            "time_bounds_h": Pair(Real()),
            "distance_bounds_m": Pair(Real()),
        }
        for name, constraint in ranges.items():
            check(name, getattr(self, name), constraint, error=ValueError)
        check("grid_probability", self.grid_probability, PROBABILITY, error=ValueError)
        check("grid_noise", self.grid_noise, Real(0), error=ValueError)
        check("grid_shape", self.grid_shape, Pair(Integer(2), ordered=False), error=ValueError)
        check("arrival_knots", self.arrival_knots, Integer(2), error=ValueError)
        check("rate_unit_s", self.rate_unit_s, Real(0, closed="neither"), error=ValueError)
        if self.day_length_h is not None:
            check("day_length_h", self.day_length_h, _POSITIVE_RANGE, error=ValueError)
        if self.max_distance_m is not None:
            above = Pair(Real(self.distance_bounds_m[0], closed="neither"), strict=False)
            check("max_distance_m", self.max_distance_m, above, error=ValueError)


#: A range ``(low, high)`` of positive numbers, ``low <= high``.
_POSITIVE_RANGE = Pair(Real(0, closed="neither"), strict=False)


def generate_world(seed: int, spec: WorldSpec | None = None) -> Scenario:
    """Draw one world from ``spec``'s ranges with ``numpy.random.default_rng(seed)``.

    Args:
        seed: A non-negative integer; the same seed (and spec) gives the same world.
        spec: The ranges to draw from; ``None`` for :class:`WorldSpec`'s defaults.

    Returns:
        A validated :class:`~engage.world.scenario.Scenario` named ``generated-<seed>`` whose
        description says what was drawn.

    Raises:
        ValueError: ``seed`` is not a non-negative integer.
    """
    check("seed", seed, Integer(0), error=ValueError)
    spec = spec or WorldSpec()
    seed = int(seed)
    rng = np.random.default_rng(seed)
    time_bounds = _domain(rng, spec.time_bounds_h, spec.day_length_h, length=True)
    distance_bounds = _domain(rng, spec.distance_bounds_m, spec.max_distance_m, length=False)

    n_positions = _integer(rng, spec.n_positions)
    positions = []
    n_grids = n_bumps = 0
    for k in range(n_positions):
        bumps = [
            _bump(rng, spec, time_bounds, distance_bounds)
            for _ in range(_integer(rng, spec.bumps_per_position))
        ]
        table: dict[str, Any] = {"name": f"position {k + 1}"}
        if rng.random() < spec.grid_probability:
            table["grid"] = _grid(rng, spec, bumps, time_bounds, distance_bounds)
            n_grids += 1
        else:
            table["bumps"] = bumps
            n_bumps += len(bumps)
        positions.append(table)

    arrivals, n_peaks, per_day = _arrivals(rng, spec, time_bounds)
    peaks = [b["peak"] for p in positions for b in p.get("bumps", [])]
    peak_text = f", bump peaks {min(peaks):.2f}-{max(peaks):.2f}" if peaks else ""
    description = (
        f"Generated world (seed {seed}): {n_positions} positions "
        f"({_count(n_grids, 'measured grid')}, {_count(n_bumps, 'bump')}{peak_text}), "
        f"{_count(n_peaks, 'arrival peak')}, "
        f"{per_day:.1f} arrivals a day, "
        f"T = [{time_bounds[0]:g}, {time_bounds[1]:g}] h, "
        f"D = [{distance_bounds[0]:g}, {distance_bounds[1]:g}] m"
    )
    data = {
        "name": f"generated-{seed}",
        "description": description,
        "domain": {"time_h": list(time_bounds), "distance_m": list(distance_bounds)},
        "arrivals": arrivals,
        "positions": positions,
    }
    return parse_scenario(data, label=f"generated world {seed}")


def generate_worlds(n: int, seed: int = 0, spec: WorldSpec | None = None) -> list[Scenario]:
    """``n`` worlds: ``generate_world(seed + i, spec)`` for ``i`` in ``0..n-1``.

    Each world is named by its own seed, so any one of them can be drawn again alone.

    Args:
        n: How many worlds (>= 0).
        seed: The first world's seed (>= 0).
        spec: The ranges to draw from; ``None`` for :class:`WorldSpec`'s defaults.

    Returns:
        The worlds, in seed order.

    Raises:
        ValueError: ``n`` or ``seed`` is not a non-negative integer.
    """
    check("n", n, Integer(0), error=ValueError)
    return [generate_world(seed + i, spec) for i in range(n)]


# -- drawing ------------------------------------------------------------------------------------


def _count(n: int, noun: str) -> str:
    """``1 bump``, ``2 bumps``."""
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _integer(rng: np.random.Generator, bounds: IntRange) -> int:
    """An integer uniform on the closed range ``bounds``."""
    return int(rng.integers(bounds[0], bounds[1], endpoint=True))


def _uniform(rng: np.random.Generator, bounds: Range) -> float:
    """A float uniform on ``bounds``."""
    return float(rng.uniform(bounds[0], bounds[1]))


def _rounded(x: float, low: float, high: float) -> float:
    """``x`` rounded to :data:`_BUMP_DECIMALS` decimals, kept inside ``[low, high]``."""
    return float(min(max(round(x, _BUMP_DECIMALS), low), high))


def _domain(
    rng: np.random.Generator, fixed: Range, drawn: Range | None, length: bool
) -> tuple[float, float]:
    """``fixed``, or from ``fixed[0]`` to an end drawn from ``drawn`` (rounded to 2 decimals).

    With ``length`` the drawn number is the domain's length (the day), else its upper end (the
    farthest distance).
    """
    low, high = float(fixed[0]), float(fixed[1])
    if drawn is None:
        return low, high
    value = round(_uniform(rng, drawn), 2)
    return (low, low + value) if length else (low, value)


def _bump(
    rng: np.random.Generator,
    spec: WorldSpec,
    time_bounds: tuple[float, float],
    distance_bounds: tuple[float, float],
) -> dict[str, float]:
    """One bump's TOML table: peak, centre and widths drawn from ``spec``'s ranges."""
    t0, t1 = time_bounds
    d0, d1 = distance_bounds
    day, reach = t1 - t0, d1 - d0
    tw = (spec.time_width[0] * day, spec.time_width[1] * day)
    dw = (spec.distance_width[0] * reach, spec.distance_width[1] * reach)
    return {
        "peak": _rounded(_uniform(rng, spec.peak), *spec.peak),
        "time_h": _rounded(_uniform(rng, time_bounds), t0, t1),
        "distance_m": _rounded(_uniform(rng, distance_bounds), d0, d1),
        "time_width_h": _rounded(_uniform(rng, tw), *tw),
        "distance_width_m": _rounded(_uniform(rng, dw), *dw),
    }


def _grid(
    rng: np.random.Generator,
    spec: WorldSpec,
    bumps: list[dict[str, float]],
    time_bounds: tuple[float, float],
    distance_bounds: tuple[float, float],
) -> dict[str, Any]:
    """A measured grid's TOML table: ``bumps`` sampled on a coarse grid, noisy, clipped."""
    nt, nd = spec.grid_shape
    tg = np.linspace(*time_bounds, nt)
    dg = np.linspace(*distance_bounds, nd)
    model = BumpModel(tuple(Bump(**b) for b in bumps))
    table = model.probability(tg[:, None], dg[None, :])
    table = table + rng.normal(0.0, spec.grid_noise, size=table.shape) if spec.grid_noise else table
    # np.round's stubs give float16 for a clipped float64 array
    table = cast(NDArray[np.float64], np.round(np.clip(table, 0.0, spec.peak[1]), _GRID_DECIMALS))
    table = np.clip(table, 0.0, spec.peak[1])  # rounding up must not pass the top
    return {
        "time_h": [round(float(x), 6) for x in tg],
        "distance_m": [round(float(x), 6) for x in dg],
        "probability": [[float(x) for x in row] for row in table],
    }


def _arrivals(
    rng: np.random.Generator, spec: WorldSpec, time_bounds: tuple[float, float]
) -> tuple[dict[str, Any], int, float]:
    """The arrivals table, the number of peaks drawn and the expected arrivals a day.

    The shape ``1 + sum_j h_j exp(-(t - c_j)^2 / (2 w_j^2))`` is tabulated at evenly spaced
    knots and scaled so that its piecewise-linear integral is the drawn number a day.
    """
    t0, t1 = time_bounds
    day = t1 - t0
    knots = np.linspace(t0, t1, spec.arrival_knots)
    knots[0], knots[-1] = t0, t1  # exactly the domain's ends
    shape = np.ones_like(knots)
    n_peaks = _integer(rng, spec.arrival_peaks)
    for _ in range(n_peaks):
        centre = _uniform(rng, time_bounds)
        height = _uniform(rng, spec.arrival_peak_height)
        width = _uniform(rng, spec.arrival_peak_width) * day
        shape += height * np.exp(-0.5 * ((knots - centre) / width) ** 2)
    per_day = _uniform(rng, spec.arrivals_per_day)
    per_hour = 3600.0 / spec.rate_unit_s
    integral = float(np.trapezoid(shape, knots)) * per_hour  # arrivals a day at rate = shape
    rates = shape * (per_day / integral)
    table = {
        "rate_unit_s": float(spec.rate_unit_s),
        "knots_h": [float(x) for x in knots],
        "rates": [float(r) for r in rates],
    }
    return table, n_peaks, per_day
