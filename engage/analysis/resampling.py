"""The percentile bootstrap, once: resamples of independent units, and the interval they give.

Every resampled interval of engage -- the learning time constant over replicates
(:mod:`engage.analysis.time_constant`), the median per-replicate constant of the sensitivity study
(:mod:`engage.analysis.sensitivity`), off-policy estimates over days
(:mod:`engage.ope.bootstrap`, :mod:`engage.ope.compare`) -- resamples its independent units
(replicates, days) with replacement and takes percentiles of the resampled statistic:

- :func:`resample_indices` -- ``n_boot`` resamples of ``n`` units, as unit indices (for a
  statistic such as a median that needs the values themselves);
- :func:`resample_counts` -- the same draws as how often each unit is drawn: a row of counts
  ``c ~ Multinomial(n, 1 / n)``, so that a statistic that is a ratio of sums over units is one
  matrix product for all resamples (``c . numerator / c . denominator``);
- :func:`percentile_interval` -- the ``(1 - level) / 2`` and ``(1 + level) / 2`` percentiles of
  the resampled values, or Hesterberg's *expanded* percentile interval for few units
  (:func:`expanded_tail`).

Randomness comes in as a seed or a generator (:func:`engage.system.randomness.as_generator`); the
same seed gives the same resamples.

Example:
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> values = np.arange(10.0)
    >>> counts = resample_counts(10, 1000, rng)
    >>> means = counts @ values / 10
    >>> low, high = percentile_interval(means, 0.95)
    >>> bool(low < 4.5 < high)
    True
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

__all__ = ["expanded_tail", "percentile_interval", "resample_counts", "resample_indices"]


def resample_indices(n: int, n_boot: int, rng: np.random.Generator) -> NDArray[np.int64]:
    """``n_boot x n`` indices of units drawn uniformly with replacement (one row a resample)."""
    return rng.integers(0, n, size=(n_boot, n))


def resample_counts(n: int, n_boot: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """How often each of ``n`` units is drawn in each of ``n_boot`` resamples (``n_boot x n``).

    The draws of :func:`resample_indices`, counted: each row is ``Multinomial(n, 1 / n)``,
    without ``Generator.multinomial``'s one binomial draw per cell. The same matrix applied to
    several statistics' per-unit sums resamples the same units for all of them.

    Example:
        >>> c = resample_counts(4, 3, np.random.default_rng(0))
        >>> c.shape, c.sum(axis=1).tolist()
        ((3, 4), [4.0, 4.0, 4.0])
    """
    picks = resample_indices(n, n_boot, rng) + n * np.arange(n_boot)[:, None]
    counts = np.bincount(picks.ravel(), minlength=n_boot * n)
    return counts.reshape(n_boot, n).astype(np.float64)


def expanded_tail(level: float, n_units: int) -> float:
    """The tail probability of Hesterberg's expanded percentile interval over ``n_units`` units.

    A percentile interval over ``G`` resampled units is too narrow when ``G`` is small: the
    bootstrap's variance is ``(G - 1) / G`` of the unbiased one, and its quantiles are normal
    where a ``t_{G-1}`` belongs. The expanded interval (Hesterberg 2015, "What teachers should know
    about the bootstrap", Sec. 5.2) takes the percentiles at ``alpha' / 2`` and ``1 - alpha' / 2``
    with ``Phi^-1(1 - alpha' / 2) = sqrt(G / (G - 1)) t_{G-1}(1 - alpha / 2)``.

    Example:
        >>> round(expanded_tail(0.95, 10), 4)  # the 0.86% and 99.14% percentiles
        0.0086
    """
    tail = (1.0 - level) / 2.0
    return float(stats.norm.sf(math.sqrt(n_units / (n_units - 1)) * stats.t.isf(tail, n_units - 1)))


def percentile_interval(
    replicates: ArrayLike, level: float, tail: float | None = None, min_defined: float = 0.5
) -> tuple[float, float]:
    """The percentile interval of resampled values: ``(low, high)``.

    Args:
        replicates: The statistic of each resample; NaN and infinite ones (a resample where it
            is undefined) are left out.
        level: Nominal coverage.
        tail: The probability below ``low`` (and above ``high``); ``None``: ``(1 - level) / 2``.
            :func:`expanded_tail` for the expanded interval.
        min_defined: The share of resamples that must be defined; below it the interval is
            ``(nan, nan)``.

    Returns:
        The ``tail`` and ``1 - tail`` percentiles of the defined resamples.
    """
    values = np.asarray(replicates, dtype=float)
    defined = values[np.isfinite(values)]
    if defined.size == 0 or defined.size < min_defined * values.size:
        return math.nan, math.nan
    if tail is None:
        tail = (1.0 - level) / 2.0
    low, high = np.percentile(defined, 100.0 * np.array([tail, 1.0 - tail]))
    return float(low), float(high)
