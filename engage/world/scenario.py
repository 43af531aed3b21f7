"""The world the robot learns in: positions, ground-truth success probabilities and arrivals.

A :class:`Scenario` is the paper's Sec. III-C made concrete: a discrete set of waiting positions
``P``, a time-of-day domain ``T`` and an approach-distance domain ``D``, a ground-truth probability
of engagement ``p(position, t, d)`` for every position (Fig. 3), and an arrival-rate profile
``lambda(t)`` driving a non-homogeneous Poisson process (Eqs 13-15, see
:mod:`engage.world.arrivals`).

Use :func:`engage.world.scenario_file.load_scenario` to get one (the built-in ``"paper"`` scenario
or a TOML file of your own); use this module's classes directly when building scenarios in code.

Positions are numbered ``1..P`` in trial logs, as in the paper; arrays indexed by position use
``0..P-1``.

A world may change over days (:class:`Changes`: a calendar, day types, phases; the section at the
end of this module): :meth:`Scenario.on_day` is then each day's stationary world. A world without
changes is the same world every day.

Example:
    >>> from engage.world.scenario_file import load_scenario
    >>> world = load_scenario("paper")
    >>> round(float(world.probability([0], [2.0], [1.0])[0]), 3)
    0.9
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from dataclasses import dataclass
from typing import Protocol, cast
from zoneinfo import ZoneInfo

import numpy as np
from numpy.typing import ArrayLike, NDArray

from engage.system.errors import ConfigError
from engage.system.validation import show

__all__ = [
    "ArrivalProfile",
    "Place",
    "Site",
    "Bump",
    "BumpModel",
    "GridModel",
    "Position",
    "Scenario",
    "SuccessModel",
]

FloatArray = NDArray[np.float64]


class SuccessModel(Protocol):
    """Ground-truth probability of engagement at one position, as a function of (t, d)."""

    def probability(self, time_h: ArrayLike, distance_m: ArrayLike) -> FloatArray:
        """Success probability at broadcast arrays of times (h) and distances (m)."""
        ...

    def best_distance(self, time_h: ArrayLike, bounds_m: tuple[float, float]) -> FloatArray:
        """The distance in ``bounds_m`` that maximises the probability at each time."""
        ...

    def on_grid(self, time_h: ArrayLike, distance_m: ArrayLike) -> FloatArray:
        """``p`` on the outer grid ``time_h x distance_m`` (``nt x nd``)."""
        ...

    @property
    def max_probability(self) -> float:
        """The largest probability the model reaches anywhere."""
        ...


@dataclass(frozen=True)
class Bump:
    """One Gaussian bump of success probability over time of day and distance.

    ``p(t, d) = peak * exp(-(t - time_h)^2 / (2 time_width_h^2)
                           - (d - distance_m)^2 / (2 distance_width_m^2))``

    Args:
        peak: Probability at the bump's centre, in [0, 1].
        time_h: Time of day of the centre (hours).
        distance_m: Approach distance of the centre (metres).
        time_width_h: Standard deviation of the bump along time (hours, > 0).
        distance_width_m: Standard deviation of the bump along distance (metres, > 0).
    """

    peak: float
    time_h: float
    distance_m: float
    time_width_h: float
    distance_width_m: float

    def time_factor(self, time_h: ArrayLike) -> FloatArray:
        """The time part ``exp(-(t - time_h)^2 / (2 time_width_h^2))``."""
        z = (np.asarray(time_h, dtype=float) - self.time_h) / self.time_width_h
        return np.exp(-0.5 * z * z)

    def distance_factor(self, distance_m: ArrayLike) -> FloatArray:
        """The distance part ``exp(-(d - distance_m)^2 / (2 distance_width_m^2))``."""
        z = (np.asarray(distance_m, dtype=float) - self.distance_m) / self.distance_width_m
        return np.exp(-0.5 * z * z)


@dataclass(frozen=True)
class BumpModel:
    """Success probability as the upper envelope of Gaussian bumps: ``p = max_i bump_i(t, d)``.

    Taking the maximum (not the sum) keeps the peak probability exactly ``max_i peak_i`` and lets
    a position be good at two times of day with two different best distances.

    Args:
        bumps: One or more :class:`Bump`.
    """

    bumps: tuple[Bump, ...]

    def probability(self, time_h: ArrayLike, distance_m: ArrayLike) -> FloatArray:
        """``max_i peak_i * time_factor_i(t) * distance_factor_i(d)``, broadcast over inputs."""
        values = [
            b.peak * b.time_factor(time_h) * b.distance_factor(distance_m) for b in self.bumps
        ]
        return np.maximum.reduce(values) if len(values) > 1 else values[0]

    def on_grid(self, time_h: ArrayLike, distance_m: ArrayLike) -> FloatArray:
        """``p`` on the outer grid ``time_h x distance_m`` (``nt x nd``)."""
        t = np.asarray(time_h, float)[:, None]
        return self.probability(t, np.asarray(distance_m, float)[None, :])

    def best_distance(self, time_h: ArrayLike, bounds_m: tuple[float, float]) -> FloatArray:
        """Argmax over d in ``bounds_m``: the clipped centre of the bump that wins at time t.

        Each bump is maximised over d at its centre clipped to the domain, so the envelope's
        argmax is that of the best bump at this time; no grid search is needed.
        """
        t = np.asarray(time_h, dtype=float)
        centres = np.array([np.clip(b.distance_m, *bounds_m) for b in self.bumps])
        heights = np.stack(
            [
                b.peak * b.time_factor(t) * b.distance_factor(c)
                for b, c in zip(self.bumps, centres, strict=True)
            ]
        )
        return centres[np.argmax(heights, axis=0)]

    @property
    def max_probability(self) -> float:
        """The largest peak (reached if that bump's centre lies in the domain)."""
        return max(b.peak for b in self.bumps)


@dataclass(frozen=True)
class GridModel:
    """Success probability tabulated on a (time x distance) grid, bilinearly interpolated.

    Use this to drive the simulator with an empirical surface, e.g. success rates measured by a
    real robot in time and distance bins. Outside the grid the nearest edge value is used.

    Args:
        time_h: Strictly increasing grid times (hours), length ``nt >= 2``.
        distance_m: Strictly increasing grid distances (metres), length ``nd >= 2``.
        probability: ``nt x nd`` probabilities in [0, 1].
    """

    time_h: tuple[float, ...]
    distance_m: tuple[float, ...]
    probability_table: tuple[tuple[float, ...], ...]

    def _table(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        return self._arrays

    @functools.cached_property
    def _arrays(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The grid as arrays, built once (a learned world's are evaluated thousands of times)."""
        arrays = (
            np.asarray(self.time_h, dtype=float),
            np.asarray(self.distance_m, dtype=float),
            np.asarray(self.probability_table, dtype=float),
        )
        for a in arrays:
            a.flags.writeable = False
        return arrays

    def probability(self, time_h: ArrayLike, distance_m: ArrayLike) -> FloatArray:
        """Bilinear interpolation of the table at broadcast (t, d)."""
        tg, dg, table = self._table()
        t, d = np.broadcast_arrays(np.asarray(time_h, float), np.asarray(distance_m, float))
        t = np.clip(t, tg[0], tg[-1])
        d = np.clip(d, dg[0], dg[-1])
        i = np.clip(np.searchsorted(tg, t, side="right") - 1, 0, len(tg) - 2)
        j = np.clip(np.searchsorted(dg, d, side="right") - 1, 0, len(dg) - 2)
        wt = (t - tg[i]) / (tg[i + 1] - tg[i])
        wd = (d - dg[j]) / (dg[j + 1] - dg[j])
        return (
            (1 - wt) * (1 - wd) * table[i, j]
            + wt * (1 - wd) * table[i + 1, j]
            + (1 - wt) * wd * table[i, j + 1]
            + wt * wd * table[i + 1, j + 1]
        )

    def on_grid(self, time_h: ArrayLike, distance_m: ArrayLike) -> FloatArray:
        """The interpolant on the outer grid ``time_h x distance_m``: ``A_t P A_d^T``.

        Bilinear interpolation is separable: with ``A_t`` (``nt x`` grid times) and ``A_d``
        (``nd x`` grid distances) the linear interpolation weights along each axis, the values on
        an outer grid are the matrix product -- the values of :meth:`probability` at every
        pair, in ``O(nt nd)`` work per grid row instead of gathering four corners per point.

        Example:
            >>> g = GridModel((0.0, 1.0), (0.0, 2.0), ((0.0, 0.2), (0.4, 0.6)))
            >>> g.on_grid([0.5], [1.0]).round(6).tolist(), round(float(g.probability(0.5, 1.0)), 6)
            ([[0.3]], 0.3)
        """
        tg, dg, table = self._table()
        return _interpolation(tg, time_h) @ table @ _interpolation(dg, distance_m).T

    def best_distance(self, time_h: ArrayLike, bounds_m: tuple[float, float]) -> FloatArray:
        """Argmax over d: at fixed t the interpolant is piecewise linear in d, so a knot wins."""
        _, dg, _ = self._table()
        lo, hi = bounds_m
        candidates = np.unique(np.concatenate([[lo, hi], dg[(dg > lo) & (dg < hi)]]))
        t = np.asarray(time_h, dtype=float)
        values = self.probability(t[..., None], candidates)
        return candidates[np.argmax(values, axis=-1)]

    @property
    def max_probability(self) -> float:
        """The largest table entry (bilinear interpolation never exceeds it)."""
        return float(np.max(self._table()[2]))


def _interpolation(knots: FloatArray, x: ArrayLike) -> FloatArray:
    """``len(x) x len(knots)``: the linear interpolation weights of ``x`` (clipped to the knots)."""
    x = np.clip(np.asarray(x, float).ravel(), knots[0], knots[-1])
    i = np.clip(np.searchsorted(knots, x, side="right") - 1, 0, len(knots) - 2)
    w = (x - knots[i]) / (knots[i + 1] - knots[i])
    out = np.zeros((x.size, knots.size))
    rows = np.arange(x.size)
    out[rows, i] = 1 - w
    out[rows, i + 1] += w
    return out


@dataclass(frozen=True)
class Position:
    """A place where the robot can wait, with its ground-truth success model.

    Args:
        name: Human-readable name (e.g. ``"entrance"``).
        model: The position's :class:`SuccessModel`.
    """

    name: str
    model: BumpModel | GridModel


@dataclass(frozen=True)
class ArrivalProfile:
    """Piecewise-linear arrival rate ``lambda(t)`` of the non-homogeneous Poisson process.

    Rates are stated per ``rate_unit_s`` seconds (Table I gives 1/30 and 1/10 without a unit; the
    paper scenario reads them per 30 s simulation step) and converted to arrivals per hour.

    Args:
        knots_h: Strictly increasing times (hours) spanning the time domain.
        rates: Rate at each knot, per ``rate_unit_s`` seconds (> 0).
        rate_unit_s: The unit of ``rates`` in seconds.
    """

    knots_h: tuple[float, ...]
    rates: tuple[float, ...]
    rate_unit_s: float = 60.0

    @property
    def per_hour(self) -> float:
        """Conversion factor from the stated unit to arrivals per hour."""
        return 3600.0 / self.rate_unit_s

    def rate_per_hour(self, time_h: ArrayLike) -> FloatArray:
        """``lambda(t)`` in arrivals per hour."""
        return np.interp(np.asarray(time_h, float), self.knots_h, self.rates) * self.per_hour

    @property
    def max_rate_per_hour(self) -> float:
        """``max lambda(t)`` in arrivals per hour (the thinning envelope of Eq. 15)."""
        return max(self.rates) * self.per_hour

    @property
    def min_rate_per_hour(self) -> float:
        """``min lambda(t)`` in arrivals per hour."""
        return min(self.rates) * self.per_hour

    def expected_arrivals(self, start_h: float, end_h: float) -> float:
        """``integral of lambda(t) dt`` over [start_h, end_h]: exact for a piecewise-linear rate."""
        knots = np.asarray(self.knots_h, float)
        inner = knots[(knots > start_h) & (knots < end_h)]
        xs = np.concatenate([[start_h], inner, [end_h]])
        return float(np.trapezoid(self.rate_per_hour(xs), xs))


class Place:
    """What every place a robot waits in has: a name, a day, a distance range and its positions.

    The common ground of a :class:`Site` (a real place: positions, opening hours, distances and
    a time zone, no ground truth) and a :class:`Scenario` (a simulated world, with the truth).
    Strategies and a robot's learner need only this; simulating needs a :class:`Scenario`
    (:meth:`require_truth`).
    """

    name: str
    description: str
    time_bounds_h: tuple[float, float]
    distance_bounds_m: tuple[float, float]
    timezone: str

    @property
    def position_names(self) -> tuple[str, ...]:
        """The positions' names, in order (logged as 1..P)."""
        raise NotImplementedError

    @property
    def has_truth(self) -> bool:
        """Whether the place knows its ground truth (a :class:`Scenario`)."""
        return False

    @property
    def n_positions(self) -> int:
        """``|P|``, the number of waiting positions."""
        return len(self.position_names)

    @property
    def day_length_h(self) -> float:
        """Length of the time-of-day domain in hours."""
        return self.time_bounds_h[1] - self.time_bounds_h[0]

    @property
    def distance_range_m(self) -> float:
        """Length of the distance domain in metres."""
        return self.distance_bounds_m[1] - self.distance_bounds_m[0]

    @property
    def zone(self) -> ZoneInfo:
        """The place's time zone (IANA, e.g. ``Europe/London``): its clock hours are local."""
        return ZoneInfo(self.timezone)

    def require_truth(self, what: str) -> Scenario:
        """This place as a :class:`Scenario`, or a one-line :class:`ConfigError` saying why not.

        Args:
            what: What needs the truth (``"engage simulate"``), for the message.

        Raises:
            ConfigError: The place is a site: it has no ground truth.

        Example:
            >>> site = Site("my-mall", "", (10.0, 22.0), (0.5, 4.0), ("entrance", "food court"))
            >>> site.require_truth("engage simulate")
            Traceback (most recent call last):
            ...
            engage.system.errors.ConfigError: my-mall is a site, not a world: engage simulate ...
        """
        if isinstance(self, Scenario):
            return self
        raise ConfigError(
            f"{self.name} is a site, not a world: {what} needs its ground truth (each "
            "position's bumps or grid, and [arrivals]), which a site file does not have"
        )

    @property
    def time_rule(self) -> str:
        """What a time of day takes in this world, in words: ``a number of hours in [0, 12]``."""
        lo, hi = self.time_bounds_h
        return f"a number of hours in [{lo:g}, {hi:g}]"

    def check_time(
        self,
        time_h: object,
        name: str = "time_h",
        error: type[Exception] = ConfigError,
        **error_fields: object,
    ) -> float:
        """``time_h`` as a float if it is a time of this world's day, else ``error``.

        The one time-of-day check of engage (a request, a view, a command's ``--time``).

        Args:
            time_h: The time given.
            name: How the value is named in the message.
            error: The exception to raise (``RequestError`` for a request).
            **error_fields: Passed to ``error`` (``field="time_h"``).

        Raises:
            error: ``time_h = 'noon': must be a number of hours in [0, 12]``, or ``time_h = 12.5:
                outside the scenario's day [0, 12] h (the time domain)``.

        Example:
            >>> from engage.world.scenario_file import load_scenario
            >>> load_scenario("paper").check_time(13.0)  # doctest: +ELLIPSIS
            Traceback (most recent call last):
            ...
            engage.system.errors.ConfigError: time_h = 13.0: outside the scenario's day [0, 12] ...
        """
        lo, hi = self.time_bounds_h
        if not isinstance(time_h, numbers.Real) or isinstance(time_h, bool | np.bool_):
            raise error(f"{name} = {show(time_h)}: must be {self.time_rule}", **error_fields)
        if not (math.isfinite(time_h) and lo <= cast(float, time_h) <= hi):
            raise error(
                f"{name} = {show(time_h)}: outside the scenario's day [{lo:g}, {hi:g}] h "
                "(the time domain)",
                **error_fields,
            )
        return float(time_h)


@dataclass(frozen=True)
class Site(Place):
    """A real place a robot waits in: what its team knows before the robot starts.

    Its waiting positions (by name), its opening hours as local clock hours (the time domain
    ``T``, within [0, 24]), the approach distances (``D``) and the IANA time zone its clock
    hours are read in. No ground truth: the robot is there to learn it.

    Args:
        name: Short identifier.
        description: One line for humans.
        time_bounds_h: Opening hours, local clock hours (e.g. ``(10.0, 22.0)``).
        distance_bounds_m: The approach-distance domain (metres).
        positions: The waiting positions' names, in order (logged as 1..P).
        timezone: The IANA time zone of the clock hours (default ``"UTC"``).

    Example:
        >>> site = Site("my-mall", "", (10.0, 22.0), (0.5, 4.0), ("entrance", "food court"))
        >>> site.n_positions, site.has_truth, site.zone.key
        (2, False, 'UTC')
    """

    name: str
    description: str
    time_bounds_h: tuple[float, float]
    distance_bounds_m: tuple[float, float]
    positions: tuple[str, ...]
    timezone: str = "UTC"

    @property
    def position_names(self) -> tuple[str, ...]:
        """The positions' names, in order."""
        return self.positions


@dataclass(frozen=True)
class Scenario(Place):
    """A complete simulated world (paper Sec. III-C).

    Args:
        name: Short identifier (``"paper"`` for the built-in scenario).
        description: One line for humans.
        time_bounds_h: The time-of-day domain ``T`` (hours).
        distance_bounds_m: The approach-distance domain ``D`` (metres).
        positions: The waiting positions ``P``, in order (logged as 1..P).
        arrivals: The arrival-rate profile ``lambda(t)``.
        timezone: The IANA time zone in which a robot's clock reads this world's hours (default
            ``"UTC"``).
        changes: How the world changes over days (:class:`Changes`: a calendar, day types,
            phases), or ``None``: every day is this world.
    """

    name: str
    description: str
    time_bounds_h: tuple[float, float]
    distance_bounds_m: tuple[float, float]
    positions: tuple[Position, ...]
    arrivals: ArrivalProfile
    timezone: str = "UTC"
    changes: Changes | None = None

    def __repr__(self) -> str:
        """The fields' repr, ``changes`` only where the world has some.

        A world without changes reads as it always has, so digests of its repr (study folders,
        the OPE calibration's runs) do not move.
        """
        shown = [
            f"{f.name}={getattr(self, f.name)!r}"
            for f in dataclasses.fields(self)
            if f.name != "changes" or self.changes is not None
        ]
        return f"{type(self).__qualname__}({', '.join(shown)})"

    @property
    def changes_over_days(self) -> bool:
        """Whether some day's world differs from day 1's base (a day type or a phase)."""
        changes = self.changes
        return changes is not None and bool(changes.day_types or changes.phases or changes.drift)

    def on_day(self, day: int) -> Scenario:
        """The stationary world of ``day`` (1-based): this world itself when nothing changes.

        Example:
            >>> from engage.world.scenario_file import load_scenario
            >>> paper = load_scenario("paper")
            >>> paper.on_day(40) is paper
            True
        """
        return world_on_day(self, day)

    def weekday(self, day: int) -> str | None:
        """The English name of ``day``'s weekday, or ``None`` without a calendar."""
        return weekday_of(self.changes, day)

    @property
    def position_names(self) -> tuple[str, ...]:
        """The positions' names, in order."""
        return tuple(p.name for p in self.positions)

    @property
    def has_truth(self) -> bool:
        """A scenario knows its ground truth."""
        return True

    @property
    def site(self) -> Site:
        """The world as a robot's team would know it: its :class:`Site`, without the truth."""
        return Site(
            self.name,
            self.description,
            self.time_bounds_h,
            self.distance_bounds_m,
            self.position_names,
            self.timezone,
        )

    @property
    def max_probability(self) -> float:
        """The largest ground-truth success probability over all positions."""
        return max(p.model.max_probability for p in self.positions)

    def probability(
        self, position_index: ArrayLike, time_h: ArrayLike, distance_m: ArrayLike
    ) -> FloatArray:
        """Ground-truth ``p(position, t, d)`` for broadcast arrays (0-based position indices).

        Args:
            position_index: Integer array of positions in ``0..P-1``.
            time_h: Times of day (hours).
            distance_m: Approach distances (metres).

        Returns:
            Probabilities with the broadcast shape of the inputs.
        """
        k, t, d = np.broadcast_arrays(
            np.asarray(position_index), np.asarray(time_h, float), np.asarray(distance_m, float)
        )
        out = np.empty(k.shape, dtype=float)
        for index, position in enumerate(self.positions):
            mask = k == index
            if mask.any():
                out[mask] = position.model.probability(t[mask], d[mask])
        return out

    def surface(self, position_index: int, time_h: ArrayLike, distance_m: ArrayLike) -> FloatArray:
        """``p`` of one position on the outer grid ``time_h x distance_m`` (``nt x nd``)."""
        return self.positions[position_index].model.on_grid(time_h, distance_m)

    def best_distance(self, position_index: ArrayLike, time_h: ArrayLike) -> FloatArray:
        """The distance that maximises ``p`` at each (position, time) (0-based positions)."""
        k, t = np.broadcast_arrays(np.asarray(position_index), np.asarray(time_h, float))
        out = np.empty(k.shape, dtype=float)
        for index, position in enumerate(self.positions):
            mask = k == index
            if mask.any():
                out[mask] = position.model.best_distance(t[mask], self.distance_bounds_m)
        return out

    def best_probability_by_position(self, time_h: ArrayLike) -> FloatArray:
        """``max_d p(k, t, d)`` for every position: shape ``(P, *time_h.shape)``."""
        t = np.asarray(time_h, float)
        rows = []
        for position in self.positions:
            d_star = position.model.best_distance(t, self.distance_bounds_m)
            rows.append(position.model.probability(t, d_star))
        return np.stack(rows)

    def optimal_position(self, time_h: ArrayLike) -> NDArray[np.int64]:
        """The oracle's position at each time: ``argmax_k max_d p(k, t, d)`` (0-based)."""
        return np.argmax(self.best_probability_by_position(time_h), axis=0)

    def optimal_probability(self, time_h: ArrayLike) -> FloatArray:
        """``max_k max_d p(k, t, d)``: the success probability of the optimal policy at t."""
        return np.max(self.best_probability_by_position(time_h), axis=0)


# -- worlds that change over days ---------------------------------------------------------------
#
# The paper assumes that arrival rates "remain unchanged among days", and so does a world without
# changes: every day is the same world. A world with :class:`Changes` has one stationary world per
# day, :meth:`Scenario.on_day`, built from three optional parts: a calendar (the weekday of day 1),
# day types (e.g. weekend = saturday, sunday) with their own arrivals and/or surfaces, and phases
# (from day K on, some positions' truth and/or the arrivals are replaced). A day's world is the
# base, with the latest phase begun applied, then the day's type on top (a weekend stays a weekend).

#: The weekdays by their English names, Monday first (as ``datetime.date.weekday`` counts).
WEEKDAYS: tuple[str, ...] = (
    "monday",
    "tuesday",
    "wednesday",
    "thursday",
    "friday",
    "saturday",
    "sunday",
)


@dataclass(frozen=True)
class DayType:
    """Days of their own: on ``weekdays``, these arrivals and/or these positions' surfaces.

    Args:
        name: The day type's name (e.g. ``"weekend"``).
        weekdays: The weekdays it covers (names of :data:`WEEKDAYS`).
        arrivals: Its arrival profile, or ``None`` to keep the day's.
        positions: Replacement positions (matched by name), or none.
    """

    name: str
    weekdays: tuple[str, ...]
    arrivals: ArrivalProfile | None = None
    positions: tuple[Position, ...] = ()


@dataclass(frozen=True)
class Phase:
    """From day ``from_day`` on, these positions' truth and/or these arrivals.

    Args:
        from_day: The first day of the phase (``>= 2``).
        arrivals: The arrival profile from then on, or ``None`` to keep it.
        positions: Replacement positions (matched by name), or none.
    """

    from_day: int
    arrivals: ArrivalProfile | None = None
    positions: tuple[Position, ...] = ()


#: The fields of a bump that may drift, by the TOML key of their change a day.
DRIFT_FIELDS: dict[str, str] = {
    "peak_per_day": "peak",
    "time_h_per_day": "time_h",
    "distance_m_per_day": "distance_m",
    "time_width_h_per_day": "time_width_h",
    "distance_width_m_per_day": "distance_width_m",
}
#: The narrowest a drifting bump's width may become (hours or metres).
MIN_DRIFT_WIDTH = 1e-3


@dataclass(frozen=True)
class Drift:
    """A bump of the base world that moves a given amount a day (on day 1 it is as written).

    On day ``d`` each drifting field is its day-1 value plus ``(d - 1)`` times its change a day;
    the peak is kept in [0, 1] and the widths at least :data:`MIN_DRIFT_WIDTH`.

    Args:
        position: The position's name.
        bump: Which of its bumps (0-based).
        per_day: ``{field: change a day}`` for fields among ``peak``, ``time_h``, ``distance_m``,
            ``time_width_h``, ``distance_width_m``.
    """

    position: str
    bump: int
    per_day: tuple[tuple[str, float], ...]

    def moved(self, bump: Bump, day: int) -> Bump:
        """``bump`` as it is on ``day``."""
        values = {name: getattr(bump, name) + rate * (day - 1) for name, rate in self.per_day}
        if "peak" in values:
            values["peak"] = min(max(values["peak"], 0.0), 1.0)
        for width in ("time_width_h", "distance_width_m"):
            if width in values:
                values[width] = max(values[width], MIN_DRIFT_WIDTH)
        return dataclasses.replace(bump, **values)


@dataclass(frozen=True)
class Changes:
    """How a world changes over days (the section "worlds that change over days" of this module).

    Args:
        start_weekday: The weekday of day 1, or ``None`` without a calendar.
        day_types: Day types, on disjoint weekdays (need a calendar).
        phases: Phases, in increasing ``from_day``.
        drift: Bumps of the base world that move day by day.
    """

    start_weekday: str | None = None
    day_types: tuple[DayType, ...] = ()
    phases: tuple[Phase, ...] = ()
    drift: tuple[Drift, ...] = ()

    @property
    def is_empty(self) -> bool:
        """No calendar, no day type and no phase: every day is the base world."""
        return (
            self.start_weekday is None and not self.day_types and not self.phases and not self.drift
        )


def weekday_of(changes: Changes | None, day: int) -> str | None:
    """The weekday of ``day`` (1-based), or ``None`` without a calendar.

    Example:
        >>> weekday_of(Changes(start_weekday="friday"), 2)
        'saturday'
    """
    if changes is None or changes.start_weekday is None:
        return None
    return WEEKDAYS[(WEEKDAYS.index(changes.start_weekday) + day - 1) % 7]


def _replaced(positions: tuple[Position, ...], new: tuple[Position, ...]) -> tuple[Position, ...]:
    by_name = {p.name: p for p in new}
    return tuple(by_name.get(p.name, p) for p in positions)


def _drifted(
    positions: tuple[Position, ...], drift: tuple[Drift, ...], day: int
) -> tuple[Position, ...]:
    out = []
    for position in positions:
        moves = [d for d in drift if d.position == position.name]
        model = position.model
        if moves and isinstance(model, BumpModel):
            bumps = list(model.bumps)
            for move in moves:
                bumps[move.bump] = move.moved(bumps[move.bump], day)
            position = Position(position.name, BumpModel(tuple(bumps)))
        out.append(position)
    return tuple(out)


def world_on_day(scenario: Scenario, day: int) -> Scenario:
    """The stationary world of ``day``: the base, the latest begun phase, then the day type.

    Drift moves the base world's bumps first; the phases and the day type replace whole
    surfaces after it. A world without changes is returned as it is.
    """
    changes = scenario.changes
    if changes is None or changes.is_empty:
        return scenario
    positions, arrivals = scenario.positions, scenario.arrivals
    if changes.drift:
        positions = _drifted(positions, changes.drift, day)
    for phase in changes.phases:
        if phase.from_day <= day:
            positions = _replaced(positions, phase.positions)
            arrivals = phase.arrivals if phase.arrivals is not None else arrivals
    weekday = weekday_of(changes, day)
    for kind in changes.day_types:
        if weekday in kind.weekdays:
            positions = _replaced(positions, kind.positions)
            arrivals = kind.arrivals if kind.arrivals is not None else arrivals
    return dataclasses.replace(scenario, positions=positions, arrivals=arrivals, changes=None)
