"""The paper's "learning time constant": an exponential fitted to a learning curve.

The paper (Sec. IV): "if we fit an exponential to the learning curve ... a learning time
constant of 7 days". Use :func:`fit_time_constant` for one curve, :func:`bootstrap_time_constant`
for the mean curve of ``replicates x days`` with a replicate bootstrap interval and the constant
in approaches; :func:`engage.analysis.summary.time_constant_interval` does the same from a trial
log. The fit's form is an open reading of the paper: ``r_inf`` (the asymptote) and ``r_1`` (day 1)
are fitted unless given, and the days fitted are the caller's choice.

Example:
    >>> import numpy as np
    >>> d = np.arange(1, 31)
    >>> round(fit_time_constant(d, 0.5 - 0.3 * np.exp(-(d - 1) / 4.0)).tau_days, 6)
    4.0
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize, stats

from engage.analysis.intervals import Interval
from engage.analysis.resampling import percentile_interval, resample_counts
from engage.system.errors import InputDataError
from engage.system.randomness import as_generator

__all__ = [
    "TimeConstantFit",
    "TimeConstantInterval",
    "bootstrap_time_constant",
    "fit_time_constant",
    "per_replicate_time_constants",
    "tau_reaching",
]

#: Time constants closer than this to the fit's bounds are reported as undetermined (NaN).
_BOUND_TOLERANCE = 1e-3


@dataclass(frozen=True)
class TimeConstantFit:
    """An exponential learning curve fitted to a mean success rate by day.

    ``r(d) = r_inf - (r_inf - r_1) * exp(-(d - 1) / tau)``, with ``d`` the 1-based day: the curve
    starts at ``r_1`` on day 1 and closes ``1 - 1/e`` (63%) of the gap to ``r_inf`` in ``tau`` days
    (the paper's "learning time constant" of 7 days, Sec. IV).

    Args:
        r_inf: Asymptotic success rate (the constant level of a flat curve).
        r_1: Success rate on day 1 (the constant level of a flat curve).
        tau_days: Time constant in days; NaN unless ``status == "ok"``.
        status: ``"ok"``; ``"flat"`` (the exponential does not explain the curve better than a
            constant, at the F-test level ``flat_alpha``: e.g. a random or oracle policy, whose
            ``tau`` is undefined); ``"tau at bound"`` (``tau`` ran to the smallest resolvable
            value -- a step at day 1 -- or to the largest allowed); ``"too few days"`` (fewer
            than 4 finite points); ``"fit failed"`` (the optimiser raised).
        p_flat: p-value of the F-test of the constant curve against the exponential
            (2 extra parameters); small means the curve clearly moves. NaN when not computed.
    """

    r_inf: float
    r_1: float
    tau_days: float
    status: str
    p_flat: float = float("nan")

    @property
    def ok(self) -> bool:
        """Whether ``tau_days`` is a finite, fitted value."""
        return self.status == "ok"

    def predict(self, days: ArrayLike) -> NDArray[np.float64]:
        """The fitted curve ``r(d)`` at ``days`` (the constant ``r_inf`` unless ``ok``)."""
        d = np.asarray(days, dtype=float)
        if not self.ok:
            return np.full(d.shape, self.r_inf)
        return self.r_inf - (self.r_inf - self.r_1) * np.exp(-(d - 1.0) / self.tau_days)


def _exponential(d: NDArray, r_inf: float, r_1: float, tau: float) -> NDArray:
    return r_inf - (r_inf - r_1) * np.exp(-(d - 1.0) / tau)


def _grid_start(
    d: NDArray, y: NDArray, taus: NDArray, r_inf: float | None = None, r_1: float | None = None
) -> tuple[float, float, float]:
    """Best ``(r_inf, r_1, tau)`` over a grid of ``tau``: for fixed ``tau`` the model is linear.

    ``y = a + b e`` with ``e = exp(-(d - 1) / tau)``, ``a = r_inf``, ``b = r_1 - r_inf``; a fixed
    ``r_inf`` or ``r_1`` leaves one coefficient (or none) to solve for.
    """
    e = np.exp(-(d[None, :] - 1.0) / taus[:, None])  # G x n
    if r_inf is None and r_1 is None:
        e_c = e - e.mean(axis=1, keepdims=True)
        y_c = y - y.mean()
        var = np.einsum("gn,gn->g", e_c, e_c)
        b = np.where(var > 1e-12, (e_c @ y_c) / np.maximum(var, 1e-300), 0.0)
        a = y.mean() - b * e.mean(axis=1)
    elif r_1 is None:  # y - r_inf = b e
        assert r_inf is not None  # not both None: the first branch
        a = np.full(len(taus), float(r_inf))
        b = (e @ (y - r_inf)) / np.maximum(np.einsum("gn,gn->g", e, e), 1e-300)
    elif r_inf is None:  # y - r_1 e = a (1 - e)
        u = 1.0 - e
        a = np.einsum("gn,gn->g", u, y[None, :] - r_1 * e) / np.maximum(
            np.einsum("gn,gn->g", u, u), 1e-300
        )
        b = r_1 - a
    else:
        a = np.full(len(taus), float(r_inf))
        b = np.full(len(taus), float(r_1) - float(r_inf))
    sse = ((y[None, :] - a[:, None] - b[:, None] * e) ** 2).sum(axis=1)
    g = int(np.argmin(sse))
    return float(a[g]), float(a[g] + b[g]), float(taus[g])


def fit_time_constant(
    days: ArrayLike,
    rates: ArrayLike,
    flat_alpha: float = 0.01,
    r_inf: float | None = None,
    r_1: float | None = None,
) -> TimeConstantFit:
    """Least-squares fit of ``r(d) = r_inf - (r_inf - r_1) exp(-(d - 1) / tau)`` to a curve.

    The start comes from a grid over ``tau`` (for fixed ``tau`` the model is linear in ``r_inf``
    and ``r_1``, solved in closed form); :func:`scipy.optimize.curve_fit` (trust-region,
    bounded) then polishes it. Bounds: ``r_inf, r_1`` in ``[min(0, min r), max(1, max r)]``,
    ``tau`` in ``[0.1 h_d, 100 S]`` with ``h_d`` the median day spacing and ``S`` the span of
    days. The curve is declared flat -- ``tau`` undefined, NaN -- when the F-test of the
    constant against the exponential, ``F = ((SSE_0 - SSE_1) / 2) / (SSE_1 / (n - 3))``, has
    a p-value above ``flat_alpha``. It never raises for data it cannot fit: the status says why.

    ``r_inf`` and ``r_1`` may be fixed instead of fitted -- the readings of "fit an exponential
    to the learning curve" that the paper leaves open: an asymptote fixed at a known ceiling, a
    start fixed at the random rate. With ``k`` free parameters the F-test has ``k - 1`` and
    ``n - k`` degrees of freedom; with both fixed there is no flatness test (``p_flat`` NaN).

    Args:
        days: ``n`` days (1-based; the model's ``r_1`` is the value at day 1).
        rates: ``n`` mean success rates; NaN points are dropped.
        flat_alpha: Level of the flatness F-test.
        r_inf: The asymptote, fixed; ``None`` (default): fitted.
        r_1: The day-1 value, fixed; ``None`` (default): fitted.

    Returns:
        The fit; ``tau_days`` is NaN unless ``fit.ok``.

    Raises:
        InputDataError: ``days`` and ``rates`` are not 1-D arrays of one length.

    Example:
        >>> import numpy as np
        >>> d = np.arange(1, 61)
        >>> fit = fit_time_constant(d, 0.48 - (0.48 - 0.18) * np.exp(-(d - 1) / 7.0))
        >>> round(fit.tau_days, 6), round(fit.r_1, 6), round(fit.r_inf, 6)
        (7.0, 0.18, 0.48)
        >>> fit_time_constant(d, np.full(60, 0.13)).status
        'flat'
        >>> curve = 0.48 - 0.30 * np.exp(-(d - 1) / 7.0)
        >>> round(fit_time_constant(d, curve, r_inf=0.48).tau_days, 6)
        7.0
    """
    d = np.asarray(days, dtype=float)
    y = np.asarray(rates, dtype=float)
    if d.ndim != 1 or d.shape != y.shape:
        raise InputDataError(
            f"fit_time_constant: days has shape {d.shape} and rates {y.shape}; "
            "give two 1-D arrays of one length"
        )
    keep = np.isfinite(d) & np.isfinite(y)
    order = np.argsort(d[keep], kind="stable")
    d, y = d[keep][order], y[keep][order]
    nan = float("nan")
    n = d.size
    if n < 4:
        return TimeConstantFit(nan, nan, nan, "too few days")
    mean = float(y.mean())
    sse_0 = float(((y - mean) ** 2).sum())
    if sse_0 <= 1e-24 * max(1.0, mean * mean) * n:
        return TimeConstantFit(mean, mean, nan, "flat", 1.0)
    spacing = float(np.median(np.diff(d))) if n > 1 else 1.0
    tau_lo, tau_hi = 0.1 * max(spacing, 1e-12), 100.0 * max(float(d[-1] - d[0]), spacing)
    r_lo = min(0.0, float(y.min()), *(v for v in (r_inf, r_1) if v is not None))
    r_hi = max(1.0, float(y.max()), *(v for v in (r_inf, r_1) if v is not None))
    start = _grid_start(d, y, np.geomspace(tau_lo, tau_hi, 64), r_inf, r_1)
    free = [r_inf is None, r_1 is None, True]
    fixed = [r_inf, r_1, None]

    def model(x: NDArray, *p: float) -> NDArray:
        values = iter(p)
        full = [next(values) if f else v for f, v in zip(free, fixed, strict=True)]
        return _exponential(x, *cast(list[float], full))  # fixed entries are not None

    lower = np.array([r_lo, r_lo, tau_lo])[free]
    upper = np.array([r_hi, r_hi, tau_hi])[free]
    # Strictly inside the bounds, as the trust-region method requires.
    inner_lo = np.array([r_lo, r_lo, tau_lo * 1.01])[free]
    inner_hi = np.array([r_hi, r_hi, tau_hi * 0.99])[free]
    p0 = np.clip(np.array(start)[free], inner_lo, inner_hi)
    scale = np.array([0.1, 0.1, max(start[2], 1.0)])[free]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optimize.OptimizeWarning)
            params, _ = optimize.curve_fit(
                model,
                d,
                y,
                p0=p0,
                bounds=(lower, upper),
                method="trf",
                x_scale=scale,
                ftol=1e-12,
                xtol=1e-12,
                gtol=1e-12,
            )
    except (RuntimeError, ValueError, np.linalg.LinAlgError):
        return TimeConstantFit(nan, nan, nan, "fit failed")
    values = iter(float(v) for v in params)
    r_inf_fit, r_1_fit, tau = (next(values) if f else v for f, v in zip(free, fixed, strict=True))
    assert r_inf_fit is not None and r_1_fit is not None and tau is not None  # fixed: not None
    sse_1 = float(((y - _exponential(d, r_inf_fit, r_1_fit, tau)) ** 2).sum())
    k = sum(free)
    if k < 2:
        p_flat = nan
    elif sse_1 <= 1e-24 * sse_0:
        p_flat = 0.0
    else:
        f_stat = max(sse_0 - sse_1, 0.0) / (k - 1) / (sse_1 / (n - k))
        p_flat = float(stats.f.sf(f_stat, k - 1, n - k))
    if k >= 2 and not p_flat <= flat_alpha:
        return TimeConstantFit(mean, mean, nan, "flat", p_flat)
    if tau <= tau_lo * (1 + _BOUND_TOLERANCE) or tau >= tau_hi * (1 - _BOUND_TOLERANCE):
        return TimeConstantFit(r_inf_fit, r_1_fit, nan, "tau at bound", p_flat)
    return TimeConstantFit(r_inf_fit, r_1_fit, tau, "ok", p_flat)


@dataclass(frozen=True)
class TimeConstantInterval:
    """The time constant of a mean learning curve with bootstrap intervals over replicates.

    Args:
        fit: The fit to the mean curve across all replicates.
        tau_days: ``mean`` holds the point estimate ``fit.tau_days`` (not a bootstrap mean);
            ``low``/``high`` the percentile bootstrap interval; ``n`` the replicates.
        tau_approaches: The same for ``tau_days x approaches_per_day`` (the paper: 7 days x
            80 a day ~ 560 approaches), bootstrapped jointly (both from each resample).
        approaches_per_day: Mean approaches over all replicate-days.
        n_boot: Bootstrap resamples drawn.
        n_failed: Resamples whose fit was not ``ok`` (left out of the percentiles; the interval
            is NaN when more than half fail, or when the point fit is not ``ok``, or with fewer
            than 2 replicates).
        level: Coverage of the intervals.
    """

    fit: TimeConstantFit
    tau_days: Interval
    tau_approaches: Interval
    approaches_per_day: float
    n_boot: int
    n_failed: int
    level: float


def bootstrap_time_constant(
    days: ArrayLike,
    rates: ArrayLike,
    approaches: ArrayLike | None = None,
    n_boot: int = 200,
    seed: int | np.random.Generator = 0,
    level: float = 0.95,
    flat_alpha: float = 0.01,
    r_inf: float | None = None,
    r_1: float | None = None,
) -> TimeConstantInterval:
    """Time constant of the mean of a ``replicates x days`` matrix, with a replicate bootstrap.

    The point estimate fits :func:`fit_time_constant` to the mean curve ``r_bar(d) =
    mean_r rates[r, d]`` (NaN cells -- replicate-days without approaches -- skipped). Each of
    ``n_boot`` resamples draws ``R`` replicates (rows) with replacement, forms its mean curve
    (one matrix product over the resample counts) and refits; the interval is the
    ``(1 - level) / 2`` and ``(1 + level) / 2`` percentiles of the refitted ``tau``.

    Args:
        days: ``D`` day numbers (1-based), the matrix columns.
        rates: ``R x D`` daily success rates per replicate.
        approaches: ``R x D`` approach counts (missing cells 0); ``None``: the approach-scaled
            constant is NaN.
        n_boot: Bootstrap resamples.
        seed: Seed or generator of the resampling.
        level: Coverage of the percentile interval.
        flat_alpha: Passed to :func:`fit_time_constant`.
        r_inf: A fixed asymptote (the same in every resample), or ``None``: fitted.
        r_1: A fixed day-1 value, or ``None``: fitted.

    Returns:
        The fit and its intervals.

    Example:
        >>> import numpy as np
        >>> d = np.arange(1, 41)
        >>> rng = np.random.default_rng(1)
        >>> curve = 0.5 - 0.3 * np.exp(-(d - 1) / 5.0)
        >>> rates = rng.binomial(80, curve, size=(50, 40)) / 80
        >>> est = bootstrap_time_constant(d, rates, np.full((50, 40), 80.0), n_boot=50)
        >>> est.tau_days.low < 5.0 < est.tau_days.high, round(est.approaches_per_day)
        (True, 80)
    """
    d = np.asarray(days, dtype=float)
    x = np.asarray(rates, dtype=float)
    if x.ndim != 2 or x.shape[1] != d.size:
        raise InputDataError(
            f"bootstrap_time_constant: rates has shape {x.shape}; it must be replicates x days "
            f"with {d.size} columns (one per day)"
        )
    n_rep = x.shape[0]
    nan = float("nan")
    if approaches is None:
        counts = np.full(x.shape, np.nan)
    else:
        counts = np.asarray(approaches, dtype=float)
        if counts.shape != x.shape:
            raise InputDataError(
                f"bootstrap_time_constant: approaches has shape {counts.shape}, rates {x.shape}; "
                "give one count per replicate-day"
            )
    seen = np.isfinite(x)
    filled = np.where(seen, x, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_curve = filled.sum(axis=0) / seen.sum(axis=0)
    fit = fit_time_constant(d, mean_curve, flat_alpha, r_inf, r_1)
    per_day = float(counts.mean()) if counts.size else nan
    rng = as_generator(seed)
    if n_rep < 2 or n_boot < 1 or not fit.ok:
        empty = Interval(fit.tau_days, nan, nan, n_rep)
        point_appr = fit.tau_days * per_day
        return TimeConstantInterval(
            fit, empty, Interval(point_appr, nan, nan, n_rep), per_day, 0, 0, level
        )
    weights = resample_counts(n_rep, n_boot, rng)
    with np.errstate(invalid="ignore", divide="ignore"):
        curves = (weights @ filled) / (weights @ seen.astype(float))
    boot_per_day = (weights @ counts.sum(axis=1)) / (n_rep * d.size)
    taus = np.array([fit_time_constant(d, c, flat_alpha, r_inf, r_1).tau_days for c in curves])
    good = np.isfinite(taus)
    n_failed = int((~good).sum())
    days_ci = percentile_interval(taus, level)  # NaN when fewer than half the refits succeed
    appr_ci = (nan, nan)
    if math.isfinite(days_ci[0]):  # every refit that succeeded, scaled, or none
        appr_ci = percentile_interval(taus[good] * boot_per_day[good], level, min_defined=1.0)
    return TimeConstantInterval(
        fit,
        Interval(fit.tau_days, days_ci[0], days_ci[1], n_rep),
        Interval(fit.tau_days * per_day, appr_ci[0], appr_ci[1], n_rep),
        per_day,
        n_boot,
        n_failed,
        level,
    )


def per_replicate_time_constants(
    days: ArrayLike,
    rates: ArrayLike,
    flat_alpha: float = 0.01,
    r_inf: float | None = None,
    r_1: float | None = None,
) -> NDArray[np.float64]:
    """:func:`fit_time_constant` on each replicate's own curve (a row of ``rates``).

    The other reading of "fit an exponential to the learning curve": one fit per robot, then a
    summary across robots (their median is robust to the replicates whose noisy curve runs to
    a bound), against one fit to the mean curve (:func:`bootstrap_time_constant`). The two differ
    because the mean of exponentials with different ``tau`` is not an exponential.

    Args:
        days: ``D`` day numbers (1-based).
        rates: ``R x D`` daily success rates (NaN: a day without approaches, skipped).
        flat_alpha: Passed to :func:`fit_time_constant`.
        r_inf: A fixed asymptote, or ``None``: fitted per replicate.
        r_1: A fixed day-1 value, or ``None``: fitted per replicate.

    Returns:
        ``R`` time constants in days, NaN where a replicate's fit is not ``ok``.

    Raises:
        InputDataError: ``rates`` is not ``R x D``.

    Example:
        >>> import numpy as np
        >>> d = np.arange(1, 31)
        >>> rates = np.stack([0.5 - 0.3 * np.exp(-(d - 1) / t) for t in (2.0, 4.0, 8.0)])
        >>> per_replicate_time_constants(d, rates).round(6).tolist()
        [2.0, 4.0, 8.0]
    """
    d = np.asarray(days, dtype=float)
    x = np.asarray(rates, dtype=float)
    if x.ndim != 2 or x.shape[1] != d.size:
        raise InputDataError(
            f"per_replicate_time_constants: rates has shape {x.shape}; it must be replicates x "
            f"days with {d.size} columns (one per day)"
        )
    return np.array([fit_time_constant(d, row, flat_alpha, r_inf, r_1).tau_days for row in x])


def tau_reaching(day: float, level: float, r_1: float, r_inf: float) -> float:
    """The ``tau`` at which the exponential from ``r_1`` to ``r_inf`` is at ``level`` on ``day``.

    Solving ``r(day) = r_inf - (r_inf - r_1) exp(-(day - 1) / tau) = level`` for ``tau``:

    ``tau = (day - 1) / ln((r_inf - r_1) / (r_inf - level))``.

    ``r(day)`` falls as ``tau`` grows, so "at least ``level`` by ``day``" means ``tau <=`` this
    value, and "at most ``level``" means ``tau >=`` it. This is how a reported point of a
    learning curve ("50% in less than 30 days") bounds its time constant.

    Args:
        day: The day (> 1).
        level: The success rate there.
        r_1: The curve's day-1 value.
        r_inf: Its asymptote (``r_1 < r_inf``).

    Returns:
        ``tau`` in days: ``inf`` if ``level <= r_1`` (every ``tau`` is above it on ``day``) and
        ``0.0`` if ``level >= r_inf`` (every ``tau`` is below it).

    Raises:
        InputDataError: ``day <= 1`` or ``r_1 >= r_inf``.

    Example:
        >>> round(tau_reaching(30, 0.50, r_1=0.18, r_inf=0.52), 2)  # 50% by day 30
        10.24
        >>> tau_reaching(30, 0.60, r_1=0.18, r_inf=0.52), tau_reaching(30, 0.1, 0.18, 0.52)
        (0.0, inf)
    """
    if not day > 1:
        raise InputDataError(f"tau_reaching: day = {day!r}: must be > 1 (r(1) = r_1 always)")
    if not r_1 < r_inf:
        raise InputDataError(
            f"tau_reaching: r_1 = {r_1!r}, r_inf = {r_inf!r}: the curve must rise (r_1 < r_inf)"
        )
    if level <= r_1:
        return float("inf")
    if level >= r_inf:
        return 0.0
    return float((day - 1.0) / np.log((r_inf - r_1) / (r_inf - level)))
