"""The arrivals a robot has seen, and the arrival rate ``lambda(t)`` it learns from them.

A real place's foot traffic is not known in advance: the paper's world draws people at a rate
``lambda(t)`` (its Fig. 3), a robot in a real place has to learn it. Every approach is an
arrival, and so is every person the robot saw but did not approach (``POST /arrival``: it was
busy). What the robot watched is known too: on each day, from its first request to the day's end
-- closing time once the day has ended (a later day began, or ``close_day``), else its latest
request -- and at each position, from the time it went there to the time it left.

:func:`learn_traffic` estimates (:mod:`engage.analysis.arrival_rate`, a penalised Poisson spline
with a 95% Laplace band):

* the rate by time of day over all the robot's hours (``overall``);
* the rate at each position, from the arrivals there per hour spent there, and whether the
  positions agree with one rate (the paper assumes they do: people come to the robot wherever
  it waits);
* with clock time, the rate on weekdays and on weekend days (each needs
  :data:`MIN_DAYS_PER_TYPE` days), and whether they agree.

Within a day a robot's requests may come out of order (a retry, a clock that was reset); the
spans use the smallest and largest time seen, and an arrival outside the time its position
was watched is left out of that position's estimate (counted in ``unplaced``).

Example:
    >>> from engage.robot.core import RobotCore
    >>> from engage.world.scenario_file import load_scenario
    >>> core = RobotCore("random", load_scenario("paper"), seed=0)
    >>> for day in (1, 2):
    ...     for k in range(40):
    ...         _ = core.apply("arrival", {"day": day, "time_h": 0.25 * k + 0.1})
    >>> traffic = learn_traffic(Observed.from_core(core))
    >>> traffic.n_arrivals, traffic.n_days, round(traffic.exposure_hours, 2)
    (80, 2, 21.65)
    >>> traffic.overall.n_bins
    48
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Hashable, Mapping
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from engage.analysis.arrival_rate import (
    IntensityEstimate,
    OneRateCheck,
    agrees_with_one_rate,
    estimate_by_group,
    estimate_intensity,
)
from engage.system.jsonio import jsonable

__all__ = ["MIN_ARRIVALS", "MIN_DAYS_PER_TYPE", "Observed", "Traffic", "learn_traffic", "rates"]

#: Watched days each of weekdays and weekend days needs before their rates are told apart.
MIN_DAYS_PER_TYPE = 2
#: Arrivals below which the rate is shown as "not known yet" (its band is the prior's, wide).
MIN_ARRIVALS = 20

Intervals = dict[int, list[tuple[float, float]]]


@dataclass(frozen=True)
class Observed:
    """What a robot saw, copied out of its core (so it can be analysed outside the lock).

    Attributes:
        time_bounds_h: The opening hours ``(t0, t1)``.
        position_names: The positions' names (position ``k`` is ``position_names[k - 1]``).
        arrivals: ``n x 4``: day, time of day, position (0: not known), approached (1/0).
        visits: ``[day, time_h, position]``: the robot went to ``position`` at ``time_h``.
        watched: ``[day, first_h, last_h]``: each day's earliest and latest request.
        day: The robot's current day (``None``: no request yet).
        closed: The days closed by ``close_day``.
        first_date: The local date of day 1 (clock time), else ``None``.
    """

    time_bounds_h: tuple[float, float]
    position_names: tuple[str, ...]
    arrivals: np.ndarray
    visits: list[list[Any]]
    watched: list[list[Any]]
    day: int | None
    closed: tuple[int, ...] = ()
    first_date: str | None = None

    @classmethod
    def from_core(cls, core: Any) -> Observed:
        """Copy a :class:`~engage.robot.core.RobotCore`'s arrivals, visits and days."""
        arrivals = np.array(core.arrivals, dtype=float).reshape(-1, 4)
        return cls(
            time_bounds_h=tuple(core.scenario.time_bounds_h),
            position_names=tuple(core.scenario.position_names),
            arrivals=arrivals,
            visits=[list(v) for v in core.visits],
            watched=[list(w) for w in core.watched],
            day=core.day,
            closed=tuple(core.closed),
            first_date=core.first_date,
        )

    def ended(self, day: int) -> bool:
        """Whether ``day`` is over: a later day began, or it was closed."""
        return (self.day is not None and day < self.day) or day in self.closed

    def spans(self) -> Intervals:
        """Each watched day's hours: its first request to closing time (today: its latest)."""
        t1 = self.time_bounds_h[1]
        out: Intervals = {}
        for day, first, last in self.watched:
            end = float(t1 if self.ended(int(day)) else last)
            if end > first:  # a day of one request (or none yet) watched no hours
                out[int(day)] = [(float(first), end)]
        return out

    def position_hours(self) -> dict[int, Intervals]:
        """Per position, per day, the intervals the robot waited there (from :attr:`visits`)."""
        spans = self.spans()
        by_day: dict[int, list[tuple[float, int]]] = {}
        for day, time_h, position in self.visits:
            by_day.setdefault(int(day), []).append((float(time_h), int(position)))
        out: dict[int, Intervals] = {}
        for day, moves in by_day.items():
            if day not in spans:
                continue
            end = spans[day][0][1]
            moves.sort(key=lambda move: move[0])  # stable: same-time moves keep their order
            for (start, position), (stop, _) in zip(moves, [*moves[1:], (end, 0)], strict=True):
                if stop <= start:
                    continue  # left at once: no hours there
                hours = out.setdefault(position, {}).setdefault(day, [])
                if hours and hours[-1][1] == start:
                    hours[-1] = (hours[-1][0], stop)
                else:
                    hours.append((start, stop))
        return out

    def day_type(self, day: int) -> str | None:
        """``"weekday"`` or ``"weekend"`` (Saturday, Sunday) of ``day``, with clock time."""
        if self.first_date is None:
            return None
        date = dt.date.fromisoformat(self.first_date) + dt.timedelta(days=day - 1)
        return "weekend" if date.weekday() >= 5 else "weekday"


@dataclass(frozen=True)
class Traffic:
    """The arrival rate a robot learned, overall, by position and by type of day.

    Attributes:
        n_arrivals: People seen (approached or not).
        n_approached: People approached.
        n_days: Days watched.
        exposure_hours: Hours watched in all.
        overall: The rate over all watched hours (``None`` before any hour was watched).
        by_position: Per position (from 1) with watched hours, its rate.
        position_check: Whether the positions agree with one rate (``None``: fewer than two
            positions watched).
        unplaced: Arrivals left out of :attr:`by_position` (position not known, or outside the
            hours that position was watched).
        unwatched: Arrivals left out of every estimate: on a day that watched no hours (its
            only request).
        by_day_type: ``{"weekday": ..., "weekend": ...}`` with clock time and enough days.
        day_type_check: Whether weekdays and weekend days agree with one rate.
        notes: Why a part is missing, in words.
    """

    n_arrivals: int
    n_approached: int
    n_days: int
    exposure_hours: float
    overall: IntensityEstimate | None
    by_position: dict[int, IntensityEstimate] = field(default_factory=dict)
    position_check: OneRateCheck | None = None
    unplaced: int = 0
    unwatched: int = 0
    by_day_type: dict[str, IntensityEstimate] = field(default_factory=dict)
    day_type_check: OneRateCheck | None = None
    notes: tuple[str, ...] = ()

    def to_json(self) -> dict[str, Any]:
        """The estimates as JSON (``GET /arrivals``; each estimate without its covariance)."""

        def each(estimates: Mapping[Any, IntensityEstimate]) -> dict[str, Any]:
            return {str(k): v.to_json() for k, v in estimates.items()}

        return jsonable(
            {
                "n_arrivals": self.n_arrivals,
                "n_approached": self.n_approached,
                "n_days": self.n_days,
                "exposure_hours": self.exposure_hours,
                "overall": self.overall.to_json() if self.overall is not None else None,
                "by_position": each(self.by_position),
                "position_check": (
                    self.position_check.to_json() if self.position_check is not None else None
                ),
                "unplaced": self.unplaced,
                "unwatched": self.unwatched,
                "by_day_type": each(self.by_day_type),
                "day_type_check": (
                    self.day_type_check.to_json() if self.day_type_check is not None else None
                ),
                "notes": list(self.notes),
            }
        )


def _hours(intervals: Intervals) -> float:
    return sum(b - a for day in intervals.values() for a, b in day)


def _inside(hours: Intervals, day: int, time_h: float) -> bool:
    return any(a <= time_h <= b for a, b in hours.get(day, ()))


def learn_traffic(
    observed: Observed, bin_minutes: float = 15.0, level: float = 0.95, seed: int = 0
) -> Traffic:
    """Estimate the arrival rate from what a robot saw (see the module's docstring).

    Args:
        observed: The robot's arrivals and hours (:meth:`Observed.from_core`).
        bin_minutes: The estimates' bin width.
        level: The bands' nominal coverage.
        seed: The seed of the estimates' draws and of the one-rate checks.

    Returns:
        The :class:`Traffic`; parts that cannot be estimated yet are empty, with a note.
    """
    bounds = observed.time_bounds_h
    arrivals = observed.arrivals
    spans = observed.spans()
    exposure = sum(b - a for hours in spans.values() for a, b in hours)
    day, time_h = arrivals[:, 0].astype(int), arrivals[:, 1]
    position, approached = arrivals[:, 2].astype(int), arrivals[:, 3]
    common: dict[str, Any] = {"bin_minutes": bin_minutes, "level": level, "seed": seed}
    notes: list[str] = []
    base: dict[str, Any] = {
        "n_arrivals": int(arrivals.shape[0]),
        "n_approached": int(approached.sum()),
        "n_days": len(spans),
        "exposure_hours": float(exposure),
    }
    if exposure <= 0:
        notes.append("no hours watched yet: the rate needs a day with two requests or more")
        return Traffic(overall=None, notes=tuple(notes), **base)
    seen = np.array([_inside(spans, d, t) for d, t in zip(day, time_h, strict=True)], dtype=bool)
    seen = seen.reshape(-1)
    overall = estimate_intensity(time_h[seen], day[seen], bounds, exposure=spans, **common)
    if overall.n_arrivals < MIN_ARRIVALS:
        notes.append(
            f"the rate is not known yet: {overall.n_arrivals} arrivals watched (its band is the "
            f"prior's until some {MIN_ARRIVALS})"
        )

    hours = observed.position_hours()
    placed = np.array(
        [
            p > 0 and _inside(hours.get(p, {}), d, t)
            for d, t, p in zip(day, time_h, position, strict=True)
        ],
        dtype=bool,
    ).reshape(-1)
    by_position: dict[int, IntensityEstimate] = {}
    position_check = None
    watched = {p: h for p, h in sorted(hours.items()) if _hours(h) > 0}
    placed &= np.isin(position, list(watched))
    if watched:
        found = estimate_by_group(
            time_h[placed],
            day[placed],
            position[placed].tolist(),
            cast(Mapping[Hashable, Any], watched),
            bounds,
            **common,
        )
        by_position = {int(k): v for k, v in found.items()}  # type: ignore[call-overload]
    if len(by_position) >= 2:
        position_check = agrees_with_one_rate(cast(Mapping[Hashable, Any], by_position), seed=seed)
    else:
        notes.append("positions: one rate each needs hours watched at two positions or more")

    by_day_type: dict[str, IntensityEstimate] = {}
    day_type_check = None
    if observed.first_date is None:
        notes.append("weekdays and weekends: need clock time (requests by at)")
    else:
        types: dict[str, Intervals] = {"weekday": {}, "weekend": {}}
        for d, span in spans.items():
            types[str(observed.day_type(d))][d] = span
        counts = {k: len(v) for k, v in types.items()}
        if min(counts.values()) < MIN_DAYS_PER_TYPE:
            notes.append(
                f"weekdays and weekends: need {MIN_DAYS_PER_TYPE} watched days of each (have "
                f"{counts['weekday']} weekdays, {counts['weekend']} weekend days)"
            )
        else:
            labels = [observed.day_type(int(d)) for d in day]
            exposures = cast(Mapping[Hashable, Any], types)
            found = estimate_by_group(
                time_h[seen],
                day[seen],
                [x for x, s in zip(labels, seen, strict=True) if s],
                exposures,
                bounds,
                **common,
            )
            by_day_type = {str(k): v for k, v in found.items()}
            day_type_check = agrees_with_one_rate(dict(found), seed=seed)
    return Traffic(
        overall=overall,
        by_position=by_position,
        position_check=position_check,
        unplaced=int((~placed).sum()),
        unwatched=int((~seen).sum()),
        by_day_type=by_day_type,
        day_type_check=day_type_check,
        notes=tuple(notes),
        **base,
    )


def rates(core: Any) -> dict[str, Any]:
    """:func:`learn_traffic` of a core, as JSON (what ``GET /arrivals`` answers)."""
    return learn_traffic(Observed.from_core(core)).to_json()
