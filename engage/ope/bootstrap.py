"""Intervals for off-policy estimates that resample whole days (a cluster bootstrap).

The trials of one day are not independent: the same robot, with the same model, in the same
crowd, so they succeed and fail together. A bootstrap that resamples trials (as Open Bandit
Pipeline's ``estimate_confidence_interval_by_bootstrap`` does) treats them as independent and gives
intervals that are too narrow -- far too narrow when days differ. Resample days instead: what to
use when:

* :func:`day_bootstrap` -- from the trial arrays and each trial's day: the point estimates
  (``ips``, ``snips``, ``dr`` of :mod:`engage.ope.estimators`) with percentile intervals over
  days resampled with replacement.
* :func:`day_sums` and :func:`day_bootstrap_from_sums` -- the same in two steps, for sums kept
  per day as a log grows (each day's sums are computed once; the bootstrap needs nothing else).

Every estimator is a ratio of sums over trials -- ``IPS = sum w r / n``, ``SNIPS = sum w r /
sum w``, ``DR = sum dr / n`` -- so a resample of days is a count per day, and all ``n_boot``
resamples are one multinomial count matrix times the per-day sums. With fewer than two days there
is nothing to resample: the intervals are NaN and a :class:`BootstrapWarning` says so.

Example:
    >>> import numpy as np
    >>> day = np.repeat(np.arange(10), 20)
    >>> reward = (np.arange(200) % 3 == 0).astype(float)
    >>> out = day_bootstrap(day, reward, np.ones(200), estimators=("ips",), n_boot=200)
    >>> round(out["ips"].mean, 3), out["ips"].low < out["ips"].mean < out["ips"].high
    (0.335, True)
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from engage.analysis.intervals import LEVEL, Interval
from engage.analysis.resampling import (
    expanded_tail,
    percentile_interval,
    resample_counts,
)
from engage.ope.estimators import Vector, checked_trials, dr_terms
from engage.system.errors import ConfigError
from engage.system.randomness import as_generator
from engage.system.validation import Integer, OneOf, check

__all__ = [
    "ESTIMATORS",
    "MODEL_ESTIMATORS",
    "cdr_from_sums",
    "resampled_estimates",
    "INTERVALS",
    "BootstrapWarning",
    "DaySums",
    "day_bootstrap",
    "day_bootstrap_from_sums",
    "day_sums",
]

#: The kinds of interval: Hesterberg's expanded percentile (default) or the plain percentile.
INTERVALS: tuple[str, ...] = ("expanded", "percentile")

#: The estimators the day bootstrap knows, by name: IPS, self-normalised IPS, doubly robust, and
#: doubly robust with a fitted control-variate coefficient (:func:`cdr_from_sums`).
ESTIMATORS: tuple[str, ...] = ("ips", "snips", "dr", "cdr")
#: The estimators that need the reward model.
MODEL_ESTIMATORS: tuple[str, ...] = ("dr", "cdr")


class BootstrapWarning(UserWarning):
    """A bootstrap interval could not be formed (fewer than two days, or too few resamples)."""


@dataclass(frozen=True, eq=False)
class DaySums:
    """Per-day sums of a trial log, from which every estimator of a day resample follows.

    For days ``D`` (a resample, with repeats): ``IPS = sum_D sum_wr / sum_D n``, ``SNIPS =
    sum_D sum_wr / sum_D sum_w``, ``DR = sum_D sum_dr / sum_D n``.

    Args:
        days: ``n_days`` distinct day labels, sorted.
        n: ``n_days`` trial counts.
        sum_w: ``n_days`` sums of the weights ``w_i``.
        sum_wr: ``n_days`` sums of ``w_i r_i``.
        sum_dr: ``n_days`` sums of the doubly robust terms ``q_target_i + w_i (r_i -
            q_logged_i)``, or ``None`` when no reward model was given.

    Example:
        >>> s = day_sums([2, 1, 2], [1.0, 0.0, 1.0], [0.5, 2.0, 1.5])
        >>> s.days.tolist(), s.n.tolist(), s.sum_w.tolist(), s.sum_wr.tolist(), s.sum_dr
        ([1, 2], [1, 2], [2.0, 2.0], [0.0, 2.0], None)
    """

    days: NDArray
    n: NDArray[np.int64]
    sum_w: NDArray[np.float64]
    sum_wr: NDArray[np.float64]
    sum_dr: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        size = np.shape(self.days)
        named = [("n", self.n), ("sum_w", self.sum_w), ("sum_wr", self.sum_wr)]
        if self.sum_dr is not None:
            named.append(("sum_dr", self.sum_dr))
        if len(size) != 1:
            raise ConfigError(f"days: has shape {size}; it must be 1-D, one label per day")
        for name, values in named:
            if np.shape(values) != size:
                raise ConfigError(
                    f"{name}: has shape {np.shape(values)}, days {size}; give one value per day"
                )

    @property
    def n_days(self) -> int:
        """The number of days."""
        return int(np.shape(self.days)[0])


def day_sums(
    day: ArrayLike,
    reward: ArrayLike,
    weight: ArrayLike,
    q_logged: ArrayLike | None = None,
    q_target: ArrayLike | None = None,
) -> DaySums:
    """Per-day trial counts and sums of ``w``, ``w r`` and the doubly robust terms.

    Args:
        day: ``n`` day labels, one per trial (integers, strings, dates: anything sortable).
        reward: ``n`` rewards ``r_i``.
        weight: ``n`` importance weights ``w_i >= 0``.
        q_logged: ``n`` reward-model values at the logged action, or ``None``.
        q_target: ``n`` reward-model values averaged over the target, or ``None``; both or
            neither.

    Returns:
        The sums of each distinct day, days sorted; ``sum_dr`` is ``None`` without ``q``.

    Raises:
        ConfigError: An array is not 1-D, not finite, of another length than ``reward``, a weight
            is < 0, only one ``q`` array is given, or the day labels cannot be sorted.

    Example:
        >>> s = day_sums(["b", "a", "b"], [1, 1, 0], [1.0, 2.0, 3.0], [0.5] * 3, [0.5] * 3)
        >>> s.days.tolist(), s.sum_dr.tolist()  # a: 0.5 + 2 * 0.5; b: 1 + (0.5 + 3 * -0.5)
        (['a', 'b'], [1.5, 0.0])
    """
    r, w, ql, qt = checked_trials(reward, weight, q_logged, q_target)
    labels = np.asarray(day)
    if labels.ndim != 1:
        raise ConfigError(f"day: has shape {labels.shape}; it must be 1-D, one label per trial")
    if labels.size != r.size:
        raise ConfigError(
            f"day: has {labels.size} values, reward has {r.size}; give one day per trial"
        )
    if labels.dtype.kind in "fc" and not np.isfinite(labels).all():
        first = int(np.argmax(~np.isfinite(labels)))
        raise ConfigError(f"day: a non-finite label at index {first}; every trial needs a day")
    try:
        days, index = np.unique(labels, return_inverse=True)
    except TypeError as err:
        raise ConfigError(f"day: labels cannot be sorted ({err}); use one kind of label") from err
    index = index.reshape(-1)
    k = days.size
    dr = None  # np.bincount with weights gives float64 (its stubs say intp): the casts below
    if ql is not None and qt is not None:
        dr = cast(Vector, np.bincount(index, weights=dr_terms(r, w, ql, qt), minlength=k))
    return DaySums(
        days=days,
        n=np.bincount(index, minlength=k).astype(np.int64),
        sum_w=cast(Vector, np.bincount(index, weights=w, minlength=k)),
        sum_wr=cast(Vector, np.bincount(index, weights=w * r, minlength=k)),
        sum_dr=dr,
    )


def _estimator_names(estimators: Sequence[str]) -> tuple[str, ...]:
    names = (estimators,) if isinstance(estimators, str) else tuple(estimators)
    if not names:
        raise ConfigError(f"estimators: is empty; choose from {', '.join(ESTIMATORS)}")
    for name in names:
        if name not in ESTIMATORS:
            raise ConfigError(
                f"estimators: {name!r} is not an estimator; choose from {', '.join(ESTIMATORS)}"
            )
    return tuple(dict.fromkeys(names))


def _ratios(numerators: ArrayLike, denominators: ArrayLike) -> NDArray[np.float64]:
    """Element-wise ratios, NaN where the denominator is 0."""
    num = np.asarray(numerators, dtype=np.float64)
    den = np.asarray(denominators, dtype=np.float64)
    out = np.full(np.broadcast(num, den).shape, np.nan)
    np.divide(num, den, out=out, where=den != 0)
    return out


def cdr_from_sums(
    counts: NDArray[np.float64], sums: DaySums
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Doubly robust with a fitted coefficient: ``IPS - beta (mean of w q_logged - q_target)``.

    DR is ``(1/n) sum [w r - (w q_logged - q_target)]``: IPS minus a *control variate*, a term
    whose expectation is 0 for any reward model fitted without the trial (cross-fitting), since
    ``E[w q(k, d) | t] = q_target(t)``. Any coefficient keeps that expectation; ``beta = 1`` is DR
    and ``beta = 0`` is IPS. The one with the least variance is ``beta* = Cov(a, b) / Var(b)`` for
    ``a = w r`` and ``b = w q_logged - q_target``; estimated from the days (cluster covariances of
    the ratio estimator, ``sum_g (A_g - a n_g)(B_g - b n_g)`` over ``sum_g (B_g - b n_g)^2``)
    and clipped to [0, 1], it shrinks DR towards IPS where the reward model does not help: the
    estimator never does worse than the better of the two but for the noise of ``beta``, which
    each resample re-estimates (so the interval includes it). This is the control-variate view of
    DR (e.g. Kallus & Uehara 2019; Su et al. 2020's shrinkage acts on the weights instead).

    Args:
        counts: ``B x G`` day counts (one row per resample; a row of ones for the estimate).
        sums: The per-day sums, with ``sum_dr``.

    Returns:
        The estimates (``B``) and their coefficients ``beta`` (``B``).

    Example:
        >>> s = DaySums(np.arange(3), np.array([2, 2, 2]), np.array([2.0, 2, 2]),
        ...             np.array([1.0, 2.0, 0.0]), np.array([1.0, 1.0, 1.0]))
        >>> value, beta = cdr_from_sums(np.ones((1, 3)), s)
        >>> round(float(value[0]), 3), round(float(beta[0]), 3)  # the control variate is A - 1
        (0.5, 1.0)
    """
    if sums.sum_dr is None:
        raise ConfigError("estimators: 'cdr' needs the reward model (q_logged and q_target)")
    n = sums.n.astype(np.float64)
    a = sums.sum_wr
    b = sums.sum_wr - sums.sum_dr
    total = counts @ n
    a_bar = _ratios(counts @ a, total)
    b_bar = _ratios(counts @ b, total)
    s_ab = counts @ (a * b) - b_bar * (counts @ (a * n)) - a_bar * (counts @ (n * b))
    s_ab += a_bar * b_bar * (counts @ (n * n))
    s_bb = counts @ (b * b) - 2 * b_bar * (counts @ (b * n)) + b_bar**2 * (counts @ (n * n))
    beta = np.clip(_ratios(s_ab, s_bb), 0.0, 1.0)
    beta = np.where(np.isfinite(beta), beta, 0.0)
    return a_bar - beta * b_bar, beta


def resampled_estimates(sums: DaySums, counts: NDArray, name: str) -> NDArray[np.float64]:
    """One estimator on each resample of days: ``counts`` is ``B x G`` (a row per resample).

    Example:
        >>> s = day_sums([1, 2], [1.0, 0.0], [1.0, 1.0])
        >>> resampled_estimates(s, np.array([[2, 0], [1, 1]]), "ips").tolist()
        [1.0, 0.5]
    """
    counts = np.asarray(counts, dtype=np.float64)
    if name == "cdr":
        return cdr_from_sums(counts, sums)[0]
    if name in MODEL_ESTIMATORS and sums.sum_dr is None:
        raise ConfigError(f"estimators: {name!r} needs the reward model (q_logged and q_target)")
    numerator, denominator = {
        "ips": (sums.sum_wr, sums.n),
        "snips": (sums.sum_wr, sums.sum_w),
        "dr": (sums.sum_dr, sums.n),
    }[name]
    return _ratios(counts @ numerator, counts @ denominator)


def day_bootstrap_from_sums(
    sums: DaySums,
    *,
    estimators: Sequence[str] = ESTIMATORS,
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int | np.random.Generator = 0,
    interval: str = "expanded",
) -> dict[str, Interval]:
    """Point estimates and percentile intervals over days resampled with replacement.

    Each of ``n_boot`` resamples draws ``n_days`` days with replacement, i.e. a row of counts
    ``c ~ Multinomial(n_days, 1 / n_days)`` (counted from uniform draws); its estimates are
    ratios of count-weighted sums (``IPS* = c . sum_wr / c . n`` and so on), so all resamples
    are one ``n_boot x n_days`` count matrix times the per-day sums. The interval is the
    ``(1 - level) / 2`` and ``(1 + level) / 2`` percentiles of the resampled estimates; a
    resample whose denominator is 0 (SNIPS over days whose weights are all 0) is left out, and
    the interval is NaN when more than half are.

    *Few days.* A percentile interval over ``G`` resampled clusters is too narrow when ``G`` is
    small: the bootstrap's variance is ``(G - 1) / G`` of the unbiased one, and its quantiles are
    normal where a ``t_{G-1}`` belongs. ``interval="expanded"`` (the default) takes Hesterberg's
    *expanded percentile* interval instead (Hesterberg 2015, "What teachers should know about the
    bootstrap", Sec. 5.2): the percentiles at ``alpha' / 2`` and ``1 - alpha' / 2`` with
    ``Phi^-1(1 - alpha' / 2) = sqrt(G / (G - 1)) t_{G-1}(1 - alpha / 2)`` (with 10 days and
    ``alpha = 0.05``: the 0.86% and 99.14% percentiles). ``interval="percentile"`` keeps the plain
    one. Measured on simulated logs (``engage.ope.calibration``), the expanded interval brings the
    coverage of 10-day evaluations from about 0.89 to the nominal 0.95.

    Args:
        sums: Per-day sums, from :func:`day_sums`.
        estimators: Names among :data:`ESTIMATORS` (``"ips"``, ``"snips"``, ``"dr"``).
        n_boot: Bootstrap resamples, >= 1.
        level: Nominal coverage, in ``(0, 1)``.
        seed: Seed or generator of the resampling; the same seed gives the same intervals.
        interval: ``"expanded"`` (the small-sample correction above) or ``"percentile"``.

    Returns:
        ``{name: Interval}`` in the order asked; the values are the estimates from all trials
        (equal to :func:`~engage.ope.estimators.ips` etc. up to float rounding).

    Raises:
        ConfigError: An unknown estimator, ``"dr"`` without reward-model sums, ``n_boot < 1``,
            ``level`` outside ``(0, 1)`` or an unknown ``interval``.

    Warns:
        BootstrapWarning: Fewer than two days (the intervals are NaN), or too many undefined
            resamples.

    Example:
        >>> s = day_sums([1, 1, 2, 2, 3, 3], [1, 0, 1, 1, 0, 0], [1.0] * 6)
        >>> out = day_bootstrap_from_sums(s, estimators=("snips",), n_boot=500, seed=1)
        >>> out["snips"].mean, 0.0 <= out["snips"].low <= 0.5 <= out["snips"].high <= 1
        (0.5, True)
    """
    names = _estimator_names(estimators)
    for name in MODEL_ESTIMATORS:
        if name in names and sums.sum_dr is None:
            raise ConfigError(
                f"estimators: {name!r} needs the reward model; give q_logged and q_target, or "
                "ask for estimators=('ips', 'snips')"
            )
    n_boot = check("n_boot", n_boot, Integer(1))
    level = check("level", level, LEVEL)
    check("interval", interval, OneOf(*INTERVALS))
    parts: dict[str, tuple[NDArray, NDArray]] = {
        "ips": (sums.sum_wr, sums.n),
        "snips": (sums.sum_wr, sums.sum_w),
    }
    if sums.sum_dr is not None:
        parts["dr"] = (sums.sum_dr, sums.n)
    values = {
        name: float(_ratios(np.sum(parts[name][0]), np.sum(parts[name][1])))
        for name in names
        if name in parts
    }
    if "cdr" in names:
        values["cdr"] = float(cdr_from_sums(np.ones((1, sums.n_days)), sums)[0][0])
    nan = math.nan
    k = sums.n_days
    if k < 2:
        warnings.warn(
            f"day_bootstrap: {k} day{'' if k == 1 else 's'} cannot give an interval "
            f"({'every resample is that day' if k == 1 else 'there is nothing to resample'}); "
            "the intervals are NaN",
            BootstrapWarning,
            stacklevel=2,
        )
        return {name: Interval(values[name], nan, nan, level=level) for name in names}
    counts = resample_counts(k, n_boot, as_generator(seed))
    tail = expanded_tail(level, k) if interval == "expanded" else None
    out = {}
    for name in names:
        replicates = resampled_estimates(sums, counts, name)
        low, high = percentile_interval(replicates, level, tail)
        if math.isnan(low):
            undefined = int(np.count_nonzero(~np.isfinite(replicates)))
            warnings.warn(
                f"day_bootstrap: {undefined} of {replicates.size} resamples leave {name} "
                "undefined (no weight); its interval is NaN",
                BootstrapWarning,
                stacklevel=2,
            )
        out[name] = Interval(values[name], low, high, level=level)
    return out


def day_bootstrap(
    day: ArrayLike,
    reward: ArrayLike,
    weight: ArrayLike,
    q_logged: ArrayLike | None = None,
    q_target: ArrayLike | None = None,
    *,
    estimators: Sequence[str] = ESTIMATORS,
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int | np.random.Generator = 0,
    interval: str = "expanded",
) -> dict[str, Interval]:
    """IPS, SNIPS and DR estimates with intervals over days resampled with replacement.

    :func:`day_sums` followed by :func:`day_bootstrap_from_sums`; see there for the method.
    Trials may come in any order: the result depends only on which trials each day holds.

    Args:
        day: ``n`` day labels, one per trial.
        reward: ``n`` rewards ``r_i``.
        weight: ``n`` importance weights ``w_i >= 0``.
        q_logged: ``n`` reward-model values at the logged action (for ``"dr"``), or ``None``.
        q_target: ``n`` reward-model values averaged over the target (for ``"dr"``), or ``None``.
        estimators: Names among :data:`ESTIMATORS`; ask for ``("ips", "snips")`` without ``q``.
        n_boot: Bootstrap resamples, >= 1.
        level: Nominal coverage, in ``(0, 1)``.
        seed: Seed or generator of the resampling.
        interval: ``"expanded"`` (default) or ``"percentile"``; see
            :func:`day_bootstrap_from_sums`.

    Returns:
        ``{name: Interval}`` in the order asked.

    Raises:
        ConfigError: As :func:`day_sums` and :func:`day_bootstrap_from_sums` do; in particular
            ``"dr"`` asked for without ``q_logged`` and ``q_target``.

    Warns:
        BootstrapWarning: Fewer than two days (the intervals are NaN).

    Example:
        >>> day = [1, 1, 2, 2, 3, 3, 4, 4]
        >>> reward = [1, 0, 1, 1, 0, 1, 1, 0]
        >>> weight = [2.0, 0.5, 1.0, 1.0, 0.0, 2.0, 1.5, 1.0]
        >>> out = day_bootstrap(day, reward, weight, [0.5] * 8, [0.5] * 8, n_boot=500)
        >>> list(out), out["ips"].mean  # 7.5 / 8
        (['ips', 'snips', 'dr', 'cdr'], 0.9375)
        >>> out["ips"].contains(out["ips"].mean)
        True
    """
    sums = day_sums(day, reward, weight, q_logged, q_target)
    return day_bootstrap_from_sums(
        sums, estimators=estimators, n_boot=n_boot, level=level, seed=seed, interval=interval
    )
