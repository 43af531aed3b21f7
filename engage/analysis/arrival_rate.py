"""The arrival rate ``lambda(t)`` a robot observes, by time of day, with its 95% band.

The paper's world draws people from a non-homogeneous Poisson process of rate ``lambda(t)``
(:class:`~engage.world.scenario.ArrivalProfile`); a robot can estimate that rate from whom it met.
The day ``[t0, t1]`` is split into ``B`` equal bins (of ``bin_minutes``, at most
:data:`MAX_BINS`); ``E_b`` is the hours the robot watched bin ``b``, summed over its days, and
``y_b`` the people who arrived in it. The model is a penalised spline (a Gaussian Markov random
field) on the log rate per hour ``f_b``::

    y_b ~ Poisson(E_b exp(f_b))
    log p(f) = -(kappa / 2) sum_b (f_{b-1} - 2 f_b + f_{b+1})^2 - a^2 / (2 s^2) - c^2 / (2 s^2)

a second-order random walk (RW2) of precision ``kappa`` plus a weak Normal prior (sd
``s =`` :data:`PRIOR_SD`, mean 0) on the level ``a = mean_b f_b`` and on the least-squares slope
``c`` of ``f`` against the bin centres (per hour), which makes the prior proper. ``f`` is fitted
by Newton's method on the log posterior and its posterior approximated by a Gaussian (Laplace:
``N(f_hat, (W + Q)^-1)``, ``W = diag(E_b exp(f_hat_b))``, ``Q`` the prior precision). ``kappa``
is the maximiser of the Laplace-approximate marginal likelihood over a log-spaced grid
(:data:`KAPPA_GRID`; no 1-D optimiser) unless given. Unwatched hours carry no counts and no
exposure, so a day open only in the afternoon, or a position visited only in the morning,
biases nothing: the prior alone fills hours never watched (and there the band is wide). With
exposure but no arrivals at all the estimate is returned with ``n_arrivals == 0`` and the
prior's wide band; with no exposure at all :func:`estimate_intensity` raises
:class:`~engage.system.errors.InputDataError`.

:func:`estimate_intensity` fits one curve; :func:`estimate_by_group` one per group (a waiting
position, weekday and weekend), each from its own exposure: ``lambda_k(t)`` = arrivals at ``k``
per hour spent at ``k``. :func:`agrees_with_one_rate` tests whether the groups' data agree with
one common curve -- the paper assumes one rate wherever the robot waits. An
:class:`IntensityEstimate` becomes a world's arrivals with
:meth:`IntensityEstimate.as_arrival_profile`.

Example:
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> n = rng.poisson(5.0 * 12, size=30)          # 5 people an hour, 12 h a day, 30 days
    >>> day = np.repeat(np.arange(1, 31), n)
    >>> time = rng.uniform(10.0, 22.0, size=day.size)
    >>> est = estimate_intensity(time, day, (10.0, 22.0), days=30)
    >>> est.n_arrivals == day.size, est.n_days, est.exposure_hours
    (True, 30, 360.0)
    >>> round(est.total_per_day.mean / 12, 1)      # people an hour, over the day
    5.0
    >>> low, high = est.band(16.0)
    >>> bool(low < 5.0 < high)
    True
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg

from engage.analysis.intervals import LEVEL, Interval, normal_quantile
from engage.system.errors import InputDataError
from engage.system.jsonio import jsonable
from engage.system.randomness import as_generator, stream
from engage.system.validation import Integer, Pair, Real, check, show
from engage.world.scenario import ArrivalProfile

__all__ = [
    "KAPPA_GRID",
    "MAX_BINS",
    "PRIOR_SD",
    "IntensityEstimate",
    "OneRateCheck",
    "agrees_with_one_rate",
    "estimate_by_group",
    "estimate_intensity",
    "log_posterior",
    "prior_precision",
]

FloatArray = NDArray[np.float64]

#: The most bins a day is split into (bins are widened to keep to it).
MAX_BINS = 96
#: The sd of the Normal priors on the level (mean log rate per hour) and on its slope per hour.
PRIOR_SD = 10.0
#: The RW2 precisions searched for the marginal likelihood's maximum: 10^-2 .. 10^6, four a decade.
KAPPA_GRID: tuple[float, ...] = tuple(10.0 ** (k / 4) for k in range(-8, 25))
#: Draws of the Laplace posterior behind the interval of the arrivals a day.
N_DRAWS = 4000

#: A day's exposure: one interval ``(start_h, end_h)`` or a list of them.
DayExposure = tuple[float, float] | Sequence[tuple[float, float]]


@dataclass(frozen=True, eq=False)
class IntensityEstimate:
    """The arrival rate ``lambda(t)`` by time of day, with its Laplace posterior.

    ``lambda(t)`` is piecewise linear through the bin centres' values ``exp(f_hat_b)`` and flat
    beyond the first and last centre; these values are posterior medians (the Laplace posterior
    of ``f_b`` is Normal, so ``exp`` of its mean is the median of the rate). The pointwise band
    is ``exp(f_hat_b +/- z sd_b)``, ``z = normal_quantile(level)``. The arrivals of a fully
    watched day, ``Lambda = integral lambda(t) dt = sum_b w_b exp(f_b)`` (``w_b`` the bin
    widths; the interpolant integrates to exactly that), are estimated by ``Lambda(f_hat)`` with
    the percentile interval of :data:`N_DRAWS` draws of ``f`` from the Laplace posterior.

    Args:
        time_bounds_h: The day ``(t0, t1)`` in hours.
        bin_edges_h: The ``B + 1`` bin edges (hours).
        counts: ``y_b``, the arrivals in each bin.
        exposure_h: ``E_b``, the hours watched in each bin, over all days.
        log_rate: ``f_hat_b``, the posterior mode of the log rate per hour.
        covariance: ``(W + Q)^-1``, the Laplace posterior covariance of ``f`` (``B x B``).
        kappa: The RW2 precision used.
        log_marginal: The Laplace-approximate log marginal likelihood at ``kappa``.
        total_per_day: ``Lambda``, the expected arrivals of a fully watched day, with interval.
        n_days: Days with some exposure.
        n_arrivals: Arrivals counted.
        level: Nominal coverage of the band and of ``total_per_day``.

    Estimates hold arrays (read-only) and compare by identity.
    """

    time_bounds_h: tuple[float, float]
    bin_edges_h: FloatArray
    counts: NDArray[np.int64]
    exposure_h: FloatArray
    log_rate: FloatArray
    covariance: FloatArray
    kappa: float
    log_marginal: float
    total_per_day: Interval
    n_days: int
    n_arrivals: int
    level: float = 0.95

    @property
    def n_bins(self) -> int:
        """``B``, the number of bins."""
        return int(self.log_rate.size)

    @property
    def centres_h(self) -> FloatArray:
        """The bin centres (hours)."""
        return 0.5 * (self.bin_edges_h[1:] + self.bin_edges_h[:-1])

    @property
    def exposure_hours(self) -> float:
        """``sum_b E_b``: the hours watched in all."""
        return float(self.exposure_h.sum())

    @property
    def log_rate_sd(self) -> FloatArray:
        """``sd_b``: the Laplace posterior sd of ``f_b``."""
        return np.sqrt(np.diag(self.covariance))

    @property
    def median_per_hour(self) -> FloatArray:
        """``exp(f_hat_b)``: the posterior median rate per hour at the bin centres."""
        return np.exp(self.log_rate)

    @property
    def band_per_hour(self) -> tuple[FloatArray, FloatArray]:
        """``exp(f_hat_b -/+ z sd_b)`` at the bin centres: the pointwise ``level`` band."""
        half = normal_quantile(self.level) * self.log_rate_sd
        return np.exp(self.log_rate - half), np.exp(self.log_rate + half)

    def _times(self, time_h: ArrayLike) -> FloatArray:
        t = np.asarray(time_h, dtype=float)
        t0, t1 = self.time_bounds_h
        bad = ~(np.isfinite(t) & (t >= t0) & (t <= t1))
        if bad.any():
            value = t[bad].flat[0] if t.ndim else t.item()
            raise InputDataError(
                f"time_h = {show(value)}: must be a number of hours in [{t0:g}, {t1:g}] "
                "(the estimate's day)"
            )
        return t

    def rate_per_hour(self, time_h: ArrayLike) -> FloatArray:
        """``lambda(t)`` per hour: the bin centres' medians, linearly interpolated.

        Raises:
            InputDataError: A time outside the day.
        """
        return np.interp(self._times(time_h), self.centres_h, self.median_per_hour)

    def band(self, time_h: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """The pointwise band ``(low, high)`` at ``time_h``, interpolated like the rate."""
        t = self._times(time_h)
        low, high = self.band_per_hour
        return np.interp(t, self.centres_h, low), np.interp(t, self.centres_h, high)

    def draw(self, k: int, rng: np.random.Generator | int | None = None) -> FloatArray:
        """``k`` plausible rate curves: ``exp(f)``, ``f ~ N(f_hat, covariance)``.

        Args:
            k: How many curves.
            rng: A generator or a seed.

        Returns:
            ``k x B`` rates per hour at :attr:`centres_h`.
        """
        k = check("k", k, Integer(0), error=InputDataError)
        root = _covariance_root(self.covariance)
        z = as_generator(rng).standard_normal((k, self.n_bins))
        return np.exp(self.log_rate + z @ root.T)

    def as_arrival_profile(self, rate_unit_s: float = 60.0) -> ArrivalProfile:
        """The median curve as a world's arrivals: knots at the bin centres and the day's ends.

        The profile's ``rate_per_hour`` equals :meth:`rate_per_hour` everywhere in the day.

        Args:
            rate_unit_s: The profile's rate unit in seconds (rates are per ``rate_unit_s``).
        """
        unit = check("rate_unit_s", rate_unit_s, Real(0, closed="neither"), error=InputDataError)
        t0, t1 = self.time_bounds_h
        rates = self.median_per_hour * (unit / 3600.0)
        knots = (t0, *self.centres_h.tolist(), t1)
        values = (float(rates[0]), *rates.tolist(), float(rates[-1]))
        return ArrivalProfile(knots_h=knots, rates=values, rate_unit_s=unit)

    def to_json(self) -> dict[str, Any]:
        """The estimate as a JSON-compatible dict (NaN and infinities ``None``; no covariance)."""
        low, high = self.band_per_hour
        return jsonable(
            {
                "time_bounds_h": list(self.time_bounds_h),
                "bin_edges_h": self.bin_edges_h.tolist(),
                "centres_h": self.centres_h.tolist(),
                "rate_per_hour": self.median_per_hour.tolist(),
                "rate": "posterior median",
                "band_low": low.tolist(),
                "band_high": high.tolist(),
                "log_rate": self.log_rate.tolist(),
                "log_rate_sd": self.log_rate_sd.tolist(),
                "counts": self.counts.tolist(),
                "exposure_h": self.exposure_h.tolist(),
                "total_per_day": self.total_per_day.as_json(),
                "n_days": self.n_days,
                "n_arrivals": self.n_arrivals,
                "exposure_hours": self.exposure_hours,
                "kappa": self.kappa,
                "log_marginal": self.log_marginal,
                "level": self.level,
            }
        )


def _covariance_root(covariance: FloatArray) -> FloatArray:
    """A square root ``L`` with ``L L' = covariance`` (Cholesky, or eigen where it fails)."""
    root: FloatArray
    try:
        root = np.asarray(np.linalg.cholesky(covariance), dtype=np.float64)
    except np.linalg.LinAlgError:
        values, vectors = np.linalg.eigh(covariance)
        root = vectors * np.sqrt(np.clip(values, 0.0, None))
    return root


# -- the model ---------------------------------------------------------------------------------


def prior_precision(centres_h: ArrayLike, kappa: float) -> FloatArray:
    """``Q = kappa D'D + m m' / s^2 + g g' / s^2``: the prior precision of ``f``.

    ``D`` is the ``(B - 2) x B`` second-difference matrix (RW2); ``m = 1 / B`` (so ``m'f`` is the
    level) and ``g = c / (c'c)``, ``c`` the centred bin centres (so ``g'f`` is the slope per
    hour); ``s`` is :data:`PRIOR_SD`.
    """
    x = np.asarray(centres_h, dtype=float)
    n = x.size
    d = np.diff(np.eye(n), n=2, axis=0)
    q = kappa * d.T @ d
    m = np.full(n, 1.0 / n)
    q += np.outer(m, m) / PRIOR_SD**2
    c = x - x.mean()
    if n > 1:
        g = c / (c @ c)
        q += np.outer(g, g) / PRIOR_SD**2
    return q


def log_posterior(f: ArrayLike, counts: ArrayLike, exposure_h: ArrayLike, q: FloatArray) -> float:
    """``sum_b (y_b f_b - E_b exp(f_b)) - f'Qf / 2``: the log posterior of ``f`` (up to a constant).

    Args:
        f: The log rate per hour in each bin.
        counts: ``y_b``.
        exposure_h: ``E_b`` (hours).
        q: The prior precision (:func:`prior_precision`).
    """
    f = np.asarray(f, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        value = float(
            np.dot(np.asarray(counts, float), f)
            - np.dot(np.asarray(exposure_h, float), np.exp(f))
            - 0.5 * f @ q @ f
        )
    return value if math.isfinite(value) else -math.inf


@dataclass(frozen=True)
class _Fit:
    log_rate: FloatArray
    covariance: FloatArray
    kappa: float
    log_marginal: float


def _newton(y: FloatArray, e: FloatArray, q: FloatArray, f: FloatArray) -> tuple[FloatArray, Any]:
    """The mode of :func:`log_posterior` by Newton's method with step halving; its Cholesky."""
    value = log_posterior(f, y, e, q)
    for _ in range(200):
        w = e * np.exp(f)
        grad = y - w - q @ f
        factor = linalg.cho_factor(q + np.diag(w), lower=True)
        step = linalg.cho_solve(factor, grad)
        scale = 1.0
        while True:
            trial = f + scale * step
            new = log_posterior(trial, y, e, q)
            if new >= value - 1e-12 * abs(value) or scale < 1e-10:
                break
            scale *= 0.5
        f, value = trial, new
        if np.max(np.abs(scale * step)) < 1e-10:
            break
    w = e * np.exp(f)
    return f, linalg.cho_factor(q + np.diag(w), lower=True)


def _fit_at(
    y: FloatArray, e: FloatArray, centres: FloatArray, kappa: float, start: FloatArray
) -> tuple[FloatArray, Any, float]:
    """The Laplace fit at one ``kappa``: the mode, the Cholesky of ``W + Q``, the log marginal.

    ``log p(y | kappa) ~ log p(y | f_hat) + log p(f_hat) + (B / 2) log(2 pi) - log|W + Q| / 2``,
    i.e. ``sum_b (y_b f_b - E_b exp(f_b) + y_b log E_b - log y_b!) - f'Qf / 2
    + (log|Q| - log|W + Q|) / 2`` at ``f = f_hat`` (the ``2 pi``'s cancel).
    """
    q = prior_precision(centres, kappa)
    f, factor = _newton(y, e, q, start)
    seen = e > 0
    log_lik_const = float(
        np.sum(y[seen] * np.log(e[seen])) - np.sum([math.lgamma(v + 1.0) for v in y[seen]])
    )
    log_det_q = 2.0 * float(np.sum(np.log(np.diag(np.linalg.cholesky(q)))))
    log_det_h = 2.0 * float(np.sum(np.log(np.diag(factor[0]))))
    marginal = log_posterior(f, y, e, q) + log_lik_const + 0.5 * (log_det_q - log_det_h)
    return f, factor, marginal


def _fit(y: FloatArray, e: FloatArray, centres: FloatArray, kappa: float | None) -> _Fit:
    """The Laplace fit at ``kappa``, or at the grid value of the largest marginal likelihood.

    Each grid value's Newton iterations start from the previous value's mode.
    """
    start = np.full(y.size, math.log((y.sum() + 0.5) / float(e.sum())))
    best: tuple[FloatArray, Any, float, float] | None = None
    for value in KAPPA_GRID if kappa is None else (kappa,):
        f, factor, marginal = _fit_at(y, e, centres, value, start)
        if best is None or marginal > best[2]:
            best = (f, factor, marginal, value)
        start = f
    assert best is not None
    f, factor, marginal, value = best
    covariance = linalg.cho_solve(factor, np.eye(f.size))
    return _Fit(f, 0.5 * (covariance + covariance.T), value, marginal)


# -- the data ----------------------------------------------------------------------------------


def _reals(name: str, values: ArrayLike, constraint: Real) -> FloatArray:
    """``values`` as a 1-D float array, every element valid, or an error naming the first.

    ``constraint`` is a closed :class:`~engage.system.validation.Real` (its ends are tested
    vectorised; the first element outside gets the constraint's own message).
    """
    raw = np.asarray(values)
    if raw.ndim != 1:
        raise InputDataError(f"{name} = {show(values)}: must be a 1-D sequence of numbers")
    if raw.dtype.kind not in "iuf":
        for i, v in enumerate(np.asarray(values, dtype=object).tolist()):
            check(f"{name}[{i}]", v, constraint, error=InputDataError)
    x = raw.astype(float)
    low = -math.inf if constraint.low is None else constraint.low
    high = math.inf if constraint.high is None else constraint.high
    bad = ~(np.isfinite(x) & (x >= low) & (x <= high))
    if bad.any():  # the constraint's own words for the first
        i = int(np.flatnonzero(bad)[0])
        check(f"{name}[{i}]", raw[i].item(), constraint, error=InputDataError)
    return x


def _days(name: str, values: ArrayLike) -> NDArray[np.int64]:
    """``values`` as a 1-D array of day numbers ``>= 1``."""
    raw = np.asarray(values)
    if raw.ndim != 1:
        raise InputDataError(f"{name} = {show(values)}: must be a 1-D sequence of days (>= 1)")
    if raw.dtype.kind not in "iu" or (raw.size and raw.min() < 1):
        for i, v in enumerate(np.asarray(values, dtype=object).tolist()):
            check(f"{name}[{i}]", v, Integer(1), error=InputDataError)
    return raw.astype(np.int64)


def _bins(time_bounds_h: tuple[float, float], bin_minutes: float) -> FloatArray:
    """``B + 1`` equal edges over the day: ``B = min(ceil(length / bin), MAX_BINS)``."""
    t0, t1 = time_bounds_h
    n = min(MAX_BINS, max(1, math.ceil((t1 - t0) * 60.0 / bin_minutes - 1e-9)))
    return np.linspace(t0, t1, n + 1)


def _show_days(days: Mapping[int, object] | Sequence[int]) -> str:
    """``1..30`` for a run of days, else the list."""
    listed = sorted(days)
    if not listed:
        return "none"
    if listed == list(range(listed[0], listed[-1] + 1)) and len(listed) > 2:
        return f"{listed[0]}..{listed[-1]}"
    return show(listed)


def _intervals(name: str, value: object, bounds: tuple[float, float]) -> list[tuple[float, float]]:
    """A day's exposure as sorted, disjoint ``(start_h, end_h)`` intervals inside the day."""
    t0, t1 = bounds
    if Pair(Real()).normalise(value) is not None:
        value = [value]
    if isinstance(value, str | bytes | Mapping) or not isinstance(value, Sequence | np.ndarray):
        raise InputDataError(
            f"{name} = {show(value)}: must be a list of (start_h, end_h) intervals"
        )
    inside = Pair(Real(t0, t1))
    why = " (an interval of the day the robot watched)"
    pairs = sorted(
        check(f"{name}[{j}]", v, inside, error=InputDataError, why=why) for j, v in enumerate(value)
    )
    for (_, end), (start, _) in zip(pairs, pairs[1:], strict=False):
        if start < end:
            raise InputDataError(
                f"{name} = {show(pairs)}: intervals overlap; must be disjoint (hours counted "
                "twice would halve the rate)"
            )
    return pairs


def _exposure(
    name: str,
    days: int | Sequence[int] | None,
    exposure: Mapping[int, DayExposure] | None,
    arrival_day: NDArray[np.int64],
    bounds: tuple[float, float],
    days_name: str = "days",
) -> dict[int, list[tuple[float, float]]]:
    """Each observed day's intervals: ``exposure``'s where it names the day, else the whole day.

    The days observed are ``days`` (a count ``n``: days ``1..n``), else ``exposure``'s, else
    ``1..max(arrival_day)``.
    """
    if isinstance(days, int | np.integer) and not isinstance(days, bool):
        day_list = list(range(1, check(days_name, days, Integer(1), error=InputDataError) + 1))
    elif days is not None:
        day_list = _days(days_name, days).tolist()
        if len(set(day_list)) != len(day_list):
            raise InputDataError(f"{days_name} = {show(days)}: must be distinct days")
    elif exposure is not None:
        day_list = []
    else:
        day_list = list(range(1, int(arrival_day.max(initial=0)) + 1))
    out = {day: [bounds] for day in day_list}
    if exposure is None:
        return out
    if not isinstance(exposure, Mapping):
        raise InputDataError(
            f"{name} = {show(exposure)}: must be a mapping day -> (start_h, end_h) intervals"
        )
    for day, value in exposure.items():
        check(f"{name} key", day, Integer(1), error=InputDataError, why=" (a day)")
        if days is not None and day not in out:
            raise InputDataError(
                f"{name}[{show(day)}]: must be a day of days = {_show_days(out)} "
                f"(day {show(day)} is not one)"
            )
        out[int(day)] = _intervals(f"{name}[{show(day)}]", value, bounds)
    return out


def _arrivals(
    arrival_h: ArrayLike, arrival_day: ArrayLike, bounds: tuple[float, float]
) -> tuple[FloatArray, NDArray[np.int64]]:
    """The arrivals' times (inside the day) and days (``>= 1``), one day per time."""
    t0, t1 = bounds
    t = _reals("arrival_h", arrival_h, Real(t0, t1, what="a time of day"))
    d = _days("arrival_day", arrival_day)
    if d.size != t.size:
        raise InputDataError(
            f"arrival_day: {d.size} values for {t.size} arrival times: must be one day per arrival"
        )
    return t, d


def _bin_arrivals(
    t: FloatArray,
    d: NDArray[np.int64],
    index: NDArray[np.int64],
    watched: Mapping[int, list[tuple[float, float]]],
    edges: FloatArray,
    whose: str,
) -> NDArray[np.int64]:
    """``y_b``, each arrival checked to lie in an interval of its day's exposure.

    An arrival at the end of an interval counts in the bin left of it (which that interval
    watched), so no count falls in a bin without exposure.
    """
    counts = np.zeros(edges.size - 1, dtype=np.int64)
    for day in np.unique(d).tolist():
        sel = np.flatnonzero(d == day)
        intervals = watched.get(day, [])
        if not intervals:
            i = int(index[sel[0]])
            raise InputDataError(
                f"arrival_day[{i}] = {day}: a day with no exposure{whose}; must be a day "
                f"watched ({_show_days([k for k, v in watched.items() if v])})"
            )
        starts, ends = np.array(intervals).T
        tt = t[sel, None]
        inner = ((tt >= starts) & (tt < ends)).any(axis=1)
        at_end = (tt == ends).any(axis=1) & ~inner
        bad = ~(inner | at_end)
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            raise InputDataError(
                f"arrival_h[{int(index[sel[j]])}] = {show(t[sel[j]].item())} on day {day}: "
                f"outside{whose} exposure {show(intervals)}; must be a time the robot watched"
            )
        bins = np.where(
            at_end,
            np.searchsorted(edges, t[sel], side="left") - 1,
            np.searchsorted(edges, t[sel], side="right") - 1,
        )
        counts += np.bincount(np.clip(bins, 0, counts.size - 1), minlength=counts.size)
    return counts


def _exposure_per_bin(
    watched: Mapping[int, list[tuple[float, float]]], edges: FloatArray
) -> tuple[FloatArray, int]:
    """``E_b`` (hours watched in each bin over all days) and the days with some exposure."""
    e = np.zeros(edges.size - 1)
    n_days = 0
    for intervals in watched.values():
        n_days += any(end > start for start, end in intervals)
        for start, end in intervals:
            e += np.clip(np.minimum(end, edges[1:]) - np.maximum(start, edges[:-1]), 0.0, None)
    return e, n_days


def _from_bins(
    bounds: tuple[float, float],
    edges: FloatArray,
    y: NDArray[np.int64],
    e: FloatArray,
    n_days: int,
    level: float,
    kappa: float | None,
    rng: np.random.Generator,
) -> IntensityEstimate:
    """The estimate of binned counts and exposure."""
    if not e.sum() > 0:
        raise InputDataError(
            "exposure: 0 hours watched; must hold at least one interval of positive length "
            "(nothing was observed to estimate a rate from)"
        )
    centres = 0.5 * (edges[1:] + edges[:-1])
    fit = _fit(y.astype(float), e, centres, kappa)
    widths = np.diff(edges)
    draws = (
        fit.log_rate + rng.standard_normal((N_DRAWS, y.size)) @ _covariance_root(fit.covariance).T
    )
    totals = np.exp(draws) @ widths
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(totals, [tail, 1.0 - tail])
    total = Interval(float(np.exp(fit.log_rate) @ widths), float(low), float(high), None, level)
    for array in (edges, y, e, fit.log_rate, fit.covariance):
        array.setflags(write=False)
    return IntensityEstimate(
        time_bounds_h=bounds,
        bin_edges_h=edges,
        counts=y,
        exposure_h=e,
        log_rate=fit.log_rate,
        covariance=fit.covariance,
        kappa=fit.kappa,
        log_marginal=fit.log_marginal,
        total_per_day=total,
        n_days=n_days,
        n_arrivals=int(y.sum()),
        level=level,
    )


def _settings(
    time_bounds_h: tuple[float, float],
    bin_minutes: float,
    level: float,
    seed: int,
    kappa: float | None,
) -> tuple[tuple[float, float], FloatArray, float, int, float | None]:
    bounds = check("time_bounds_h", time_bounds_h, Pair(Real()), error=InputDataError)
    minutes = check("bin_minutes", bin_minutes, Real(0, closed="neither"), error=InputDataError)
    level = check("level", level, LEVEL, error=InputDataError)
    seed = check("seed", seed, Integer(0), error=InputDataError)
    if kappa is not None:
        kappa = check("kappa", kappa, Real(0, closed="neither"), error=InputDataError)
    return bounds, _bins(bounds, minutes), level, seed, kappa


def estimate_intensity(
    arrival_h: ArrayLike,
    arrival_day: ArrayLike,
    time_bounds_h: tuple[float, float],
    days: int | Sequence[int] | None = None,
    exposure: Mapping[int, DayExposure] | None = None,
    bin_minutes: float = 15.0,
    level: float = 0.95,
    seed: int = 0,
    kappa: float | None = None,
) -> IntensityEstimate:
    """The arrival rate ``lambda(t)`` by time of day, from the arrivals a robot saw.

    ``y_b ~ Poisson(E_b exp(f_b))`` with an RW2 prior on ``f`` (see the module's docstring),
    fitted by Newton's method and a Laplace approximation; ``kappa`` maximises the
    Laplace-approximate marginal likelihood over :data:`KAPPA_GRID` unless it is given.

    Args:
        arrival_h: Each arrival's time of day (hours, inside ``time_bounds_h``).
        arrival_day: Each arrival's day (an integer from 1).
        time_bounds_h: The day ``(t0, t1)`` the rate is estimated over (hours).
        days: The days the robot was open: a count ``n`` (days ``1..n``) or the day numbers.
            Default: ``exposure``'s days, else ``1..max(arrival_day)`` (pass ``days`` where the
            last days saw nobody).
        exposure: For days not fully watched, ``day -> [(start_h, end_h), ...]`` (or one
            interval); an empty list is a day not watched. Days of ``days`` it does not name are
            watched all day.
        bin_minutes: The bin width; the day gets ``min(ceil(length / bin), MAX_BINS)`` equal bins.
        level: The band's and the total's nominal coverage.
        seed: The seed of the draws behind the total's interval.
        kappa: A fixed RW2 precision (default: chosen by marginal likelihood).

    Returns:
        The :class:`IntensityEstimate`. With exposure but no arrivals it is still returned
        (``n_arrivals == 0``, a low median) but its band and total's interval are the prior's,
        wide: without counts the Laplace approximation rests on the prior alone, so read them
        as "not known", not as bounds (the counts and exposure still speak, e.g. to
        :func:`agrees_with_one_rate`). No exposure at all is an error.

    Raises:
        InputDataError: A time outside the day, days not integers ``>= 1``, an exposure interval
            reversed or outside the day, overlapping intervals, an arrival on a day without
            exposure or outside its day's intervals, no exposure at all, a bad ``bin_minutes``,
            ``level``, ``seed`` or ``kappa``.
    """
    bounds, edges, level, seed, kappa = _settings(time_bounds_h, bin_minutes, level, seed, kappa)
    t, d = _arrivals(arrival_h, arrival_day, bounds)
    watched = _exposure("exposure", days, exposure, d, bounds)
    y = _bin_arrivals(t, d, np.arange(t.size), watched, edges, "")
    e, n_days = _exposure_per_bin(watched, edges)
    return _from_bins(bounds, edges, y, e, n_days, level, kappa, np.random.default_rng(seed))


def estimate_by_group(
    arrival_h: ArrayLike,
    arrival_day: ArrayLike,
    group: Iterable[Hashable],
    exposure_by_group: Mapping[Hashable, Mapping[int, DayExposure] | Sequence[int]],
    time_bounds_h: tuple[float, float],
    bin_minutes: float = 15.0,
    level: float = 0.95,
    seed: int = 0,
    kappa: float | None = None,
) -> dict[Hashable, IntensityEstimate]:
    """One rate curve per group: ``lambda_k(t)`` = arrivals at ``k`` / hours spent at ``k``.

    Each group's curve is :func:`estimate_intensity` of its own arrivals over its own exposure
    (its own ``kappa``; the draws of group ``i``, in ``exposure_by_group``'s order, from
    ``stream(seed, i)``).

    Args:
        arrival_h: Each arrival's time of day (hours).
        arrival_day: Each arrival's day (from 1).
        group: Each arrival's group (a waiting position, ``"weekday"``): keys of
            ``exposure_by_group``.
        exposure_by_group: Per group, its exposure ``day -> [(start_h, end_h), ...]`` (the
            hours the robot spent there), or a list of days it was watched all day.
        time_bounds_h: The day ``(t0, t1)`` (hours).
        bin_minutes: The bin width (minutes).
        level: The bands' and totals' nominal coverage.
        seed: The root seed of the totals' draws.
        kappa: A fixed RW2 precision for every group (default: each group's own by marginal
            likelihood).

    Returns:
        ``{group: IntensityEstimate}`` in ``exposure_by_group``'s order.

    Raises:
        InputDataError: As :func:`estimate_intensity`; a group not in ``exposure_by_group``; an
            arrival outside its group's exposure.
    """
    bounds, edges, level, seed, kappa = _settings(time_bounds_h, bin_minutes, level, seed, kappa)
    t, d = _arrivals(arrival_h, arrival_day, bounds)
    labels = list(group)
    if len(labels) != t.size:
        raise InputDataError(
            f"group: {len(labels)} labels for {t.size} arrival times: must be one per arrival"
        )
    if not isinstance(exposure_by_group, Mapping) or not exposure_by_group:
        raise InputDataError(
            f"exposure_by_group = {show(exposure_by_group)}: must be a non-empty mapping "
            "group -> exposure"
        )
    keys = list(exposure_by_group)
    for i, label in enumerate(labels):
        try:
            known = label in exposure_by_group
        except TypeError:
            known = False
        if not known:
            raise InputDataError(
                f"group[{i}] = {show(label)}: must be a group of exposure_by_group "
                f"({', '.join(show(k) for k in keys)})"
            )
    out: dict[Hashable, IntensityEstimate] = {}
    for i, key in enumerate(keys):
        name = f"exposure_by_group[{show(key)}]"
        value = exposure_by_group[key]
        mask = np.array([label == key for label in labels], dtype=bool).reshape(t.size)
        if isinstance(value, Mapping):
            watched = _exposure(name, None, value, d[mask], bounds)
        else:
            if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
                raise InputDataError(
                    f"{name} = {show(value)}: must be a mapping day -> intervals or a list of days"
                )
            watched = _exposure(name, list(value), None, d[mask], bounds, days_name=name)
        index = np.flatnonzero(mask)
        y = _bin_arrivals(t[mask], d[mask], index, watched, edges, f" group {show(key)}'s")
        e, n_days = _exposure_per_bin(watched, edges)
        out[key] = _from_bins(bounds, edges, y, e, n_days, level, kappa, stream(seed, i))
    return out


# -- one rate for all groups? ------------------------------------------------------------------


@dataclass(frozen=True)
class OneRateCheck:
    """Whether several groups' arrivals agree with one common rate curve ``lambda(t)``.

    Args:
        p_value: The conditional Monte Carlo p-value of ``G`` (NaN where no block of the day was
            watched in two groups: then the data cannot tell).
        statistic: ``G = 2 sum_j sum_k y_kj log(y_kj / (n_j p_kj))`` over blocks ``j`` of the
            day.
        dof: ``sum_j (K_j - 1)``, ``K_j`` the groups watched in block ``j`` holding arrivals.
        agrees: ``p_value >= alpha`` (``None`` where the p-value is NaN).
        alpha: The test's level.
        ratio_to_common: Per group, its arrivals over those the common curve expects of its
            exposure (1: as the common rate says; 2: twice as busy).
        block_minutes: The blocks' length (minutes).
        n_sim: The Monte Carlo draws.
    """

    p_value: float
    statistic: float
    dof: int
    agrees: bool | None
    alpha: float
    ratio_to_common: dict[Hashable, float]
    block_minutes: float
    n_sim: int

    def to_json(self) -> dict[str, Any]:
        """The check as a JSON-compatible dict (group names as text)."""
        ratios = {str(k): v for k, v in self.ratio_to_common.items()}
        return jsonable(dataclasses.asdict(self) | {"ratio_to_common": ratios})


def _g(observed: FloatArray, expected: FloatArray) -> FloatArray:
    """``2 sum y log(y / mu)`` over the last axis (``0 log 0 = 0``)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(observed > 0, observed * np.log(observed / expected), 0.0)
    return 2.0 * terms.sum(axis=-1)


def agrees_with_one_rate(
    estimates: Mapping[Hashable, IntensityEstimate],
    alpha: float = 0.05,
    block_minutes: float = 60.0,
    n_sim: int = 2000,
    seed: int = 0,
) -> OneRateCheck:
    """Test "one intensity curve for all groups" against "one per group".

    The test is conditional on each block's total, so the common curve's level drops out:
    under one curve ``lambda(t)``, the ``n_j`` arrivals of block ``j`` (``block_minutes`` of
    consecutive bins) split among the groups as ``Multinomial(n_j, p_j)``, ``p_kj``
    proportional to ``sum_{b in j} E_kb lambda_b``, with ``lambda_b`` the common curve fitted to
    the pooled counts and exposure (only its shape within a block matters: where groups were
    watched at different times of it). The likelihood-ratio statistic of that split against free
    per-group rates, ``G = 2 sum_j sum_k y_kj log(y_kj / (n_j p_kj))``, is referred to ``n_sim``
    splits drawn from those multinomials (``p = (1 + #{G_sim >= G}) / (1 + n_sim)``: exact for
    any count, where the chi-square's ``dof`` would not be for a sparse block).

    Args:
        estimates: Per group, its :class:`IntensityEstimate` (all with the same bins), e.g. from
            :func:`estimate_by_group`.
        alpha: ``agrees`` is ``p >= alpha``.
        block_minutes: The blocks' length (rounded to whole bins).
        n_sim: Monte Carlo draws.
        seed: Their seed.

    Returns:
        The :class:`OneRateCheck`.

    Raises:
        InputDataError: Fewer than two groups, estimates of different bins, a bad ``alpha``,
            ``block_minutes``, ``n_sim`` or ``seed``.
    """
    alpha = check("alpha", alpha, Real(0, 1, closed="neither"), error=InputDataError)
    block = check("block_minutes", block_minutes, Real(0, closed="neither"), error=InputDataError)
    n_sim = check("n_sim", n_sim, Integer(1), error=InputDataError)
    seed = check("seed", seed, Integer(0), error=InputDataError)
    if not isinstance(estimates, Mapping) or len(estimates) < 2:
        raise InputDataError(
            f"estimates = {show(estimates)}: must be a mapping of two or more groups to their "
            "IntensityEstimate"
        )
    keys = list(estimates)
    first = estimates[keys[0]]
    for key in keys:
        est = estimates[key]
        if not isinstance(est, IntensityEstimate):
            raise InputDataError(
                f"estimates[{show(key)}] = {show(est)}: must be an IntensityEstimate"
            )
        if not np.array_equal(est.bin_edges_h, first.bin_edges_h):
            raise InputDataError(
                f"estimates[{show(key)}]: its bins differ from estimates[{show(keys[0])}]'s; must "
                "share the day and bin_minutes"
            )
    y = np.stack([estimates[k].counts for k in keys]).astype(float)
    e = np.stack([estimates[k].exposure_h for k in keys])
    edges = first.bin_edges_h
    common = _fit(y.sum(axis=0), e.sum(axis=0), 0.5 * (edges[1:] + edges[:-1]), None)
    mu = e * np.exp(common.log_rate)
    width = float(edges[1] - edges[0]) * 60.0
    per_block = max(1, round(block / width))
    starts = np.arange(0, mu.shape[1], per_block)
    observed = np.add.reduceat(y, starts, axis=1).T  # blocks x groups
    expected = np.add.reduceat(mu, starts, axis=1).T
    n = observed.sum(axis=1)
    watched = expected > 0
    informative = (n > 0) & (watched.sum(axis=1) > 1)
    ratio = {k: float(y[i].sum() / mu[i].sum()) for i, k in enumerate(keys)}
    dof = int((watched.sum(axis=1) - 1)[informative].sum())
    if dof == 0:
        nan = float("nan")
        return OneRateCheck(nan, nan, 0, None, alpha, ratio, per_block * width, n_sim)
    p = expected[informative] / expected[informative].sum(axis=1, keepdims=True)
    n_inf = n[informative]
    statistic = float(_g(observed[informative], n_inf[:, None] * p).sum())
    rng = np.random.default_rng(seed)
    simulated = np.zeros(n_sim)
    for j in range(n_inf.size):
        draws = rng.multinomial(int(n_inf[j]), p[j], size=n_sim).astype(float)
        simulated += _g(draws, n_inf[j] * p[j])
    p_value = float((1 + np.sum(simulated >= statistic * (1 - 1e-12))) / (1 + n_sim))
    return OneRateCheck(
        p_value, statistic, dof, p_value >= alpha, alpha, ratio, per_block * width, n_sim
    )
