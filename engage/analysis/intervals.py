"""Estimates with confidence intervals: the one type every result carries its uncertainty in.

An :class:`Interval` is an estimate (``mean``: a mean success rate, an off-policy value, a time
constant), its interval ``[low, high]``, how many independent values it rests on (``n``) and its
nominal coverage (``level``). One type goes everywhere: a study's summary, an off-policy
evaluation, a time constant, a ranking. It is written out in one way each:

- as text, :meth:`Interval.format`: ``0.130 [0.128, 0.132]`` (``18.3% [17.9, 18.7]`` in
  percent; the estimate alone where the interval is undefined);
- as table columns, :meth:`Interval.columns`: ``x``, ``x_ci_low``, ``x_ci_high`` (read back with
  :meth:`Interval.from_columns`; :func:`format_interval` formats a row's columns);
- as JSON (``engage ope --json``), :meth:`Interval.as_json`: ``{"value", "ci_low", "ci_high"}``.

The intervals computed here are the Student-t interval of independent values
(:func:`mean_interval`, one per replicate -- the independent unit of every study, never pooled
trials), vectorised over groups (:func:`grouped_mean_interval`), and the delta-method interval of
a ratio of means (:func:`ratio_interval`); all take their quantile from :func:`t_quantile`, and
:func:`normal_quantile` gives ``z`` for a level (1.96 for 95% is the paper's rounding of
``normal_quantile(0.95)``, kept as :data:`engage.paper.Z_95` where the paper's Eqs 8 and 11 use
it). Resampled intervals are in :mod:`engage.analysis.resampling`.

Example:
    >>> mean_interval([0.1, 0.2, 0.3]).format(".2f")
    '0.20 [-0.05, 0.45]'
    >>> Interval(0.183, 0.179, 0.187).format(".1f", percent=True)
    '18.3% [17.9, 18.7]'
    >>> Interval(0.4, 0.3, 0.5).as_json()
    {'value': 0.4, 'ci_low': 0.3, 'ci_high': 0.5}
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from engage.system.validation import Real

__all__ = [
    "LEVEL",
    "Interval",
    "format_interval",
    "grouped_mean_interval",
    "mean_interval",
    "normal_quantile",
    "ratio_interval",
    "t_quantile",
]

#: What a coverage level takes: a number strictly between 0 and 1.
LEVEL = Real(0, 1, closed="neither")


@dataclass(frozen=True)
class Interval:
    """An estimate with its confidence interval.

    Args:
        mean: The estimate (a sample mean, an off-policy value, a fitted constant).
        low: Lower end of the interval (NaN where it is undefined).
        high: Upper end of the interval.
        n: Number of independent values it rests on (``None`` where that is not a count of
            values, e.g. an off-policy estimate over trials grouped in days).
        level: Nominal coverage.
    """

    mean: float
    low: float
    high: float
    n: int | None = None
    level: float = 0.95

    @property
    def defined(self) -> bool:
        """Both ends are finite."""
        return math.isfinite(self.low) and math.isfinite(self.high)

    def contains(self, value: float) -> bool:
        """``low <= value <= high`` (false where the interval is undefined)."""
        return bool(self.low <= value <= self.high)

    def format(
        self, fmt: str = ".3f", percent: bool = False, unit: str = "", undefined: bool = False
    ) -> str:
        """``"0.130 [0.128, 0.132]"``; ``percent=True``: ``"13.0% [12.8, 13.2]"``.

        Args:
            fmt: The format of each number.
            percent: Show ``100 x`` each number, with ``%`` after the estimate.
            unit: Written after the estimate (``"×"``, ``" days"``); ``%`` with ``percent``.
            undefined: Where the interval is undefined, show it as ``[nan, nan]`` (in a message
                the missing interval is news) rather than the estimate alone (in a table).

        Returns:
            The estimate and its interval.
        """
        scale, unit = (100.0, "%") if percent else (1.0, unit)
        text = f"{self.mean * scale:{fmt}}{unit}"
        if not (self.defined or undefined):
            return text
        return f"{text} [{self.low * scale:{fmt}}, {self.high * scale:{fmt}}]"

    def columns(self, name: str, low: str = "_ci_low", high: str = "_ci_high") -> dict[str, float]:
        """``{name: mean, name + low: low, name + high: high}``, as floats.

        Example:
            >>> Interval(0.5, 0.4, 0.6, 10).columns("day1")
            {'day1': 0.5, 'day1_ci_low': 0.4, 'day1_ci_high': 0.6}
        """
        return {name: float(self.mean), name + low: float(self.low), name + high: float(self.high)}

    @classmethod
    def from_columns(
        cls,
        row: Mapping[str, float] | pd.Series,
        name: str,
        low: str = "_ci_low",
        high: str = "_ci_high",
    ) -> Interval:
        """The interval :meth:`columns` wrote into ``row`` (ends missing from it: NaN)."""
        nan = float("nan")
        get = row.get
        ends = [get(name + low), get(name + high)]
        mean = float(row[name])
        ci_low, ci_high = (nan if e is None or pd.isna(e) else float(e) for e in ends)
        return cls(mean, ci_low, ci_high)

    def as_json(self) -> dict[str, float]:
        """``{"value": mean, "ci_low": low, "ci_high": high}``: the JSON of ``engage ope``."""
        return {"value": self.mean, "ci_low": self.low, "ci_high": self.high}


def format_interval(
    row: Mapping[str, float] | pd.Series,
    key: str,
    percent: bool = False,
    fmt: str = ".2f",
    unit: str = "",
) -> str:
    """``"18.3% [17.9, 18.7]"`` from ``row[key]`` and its ``_ci_low`` / ``_ci_high`` columns.

    :meth:`Interval.from_columns` then :meth:`Interval.format`.
    """
    return Interval.from_columns(row, key).format(fmt, percent=percent, unit=unit)


def t_quantile(level: float, dof: ArrayLike) -> NDArray[np.float64] | float:
    """The Student-t quantile of a two-sided ``level`` interval: ``t_{dof}((1 + level) / 2)``."""
    return stats.t.ppf(0.5 + level / 2, dof)


def normal_quantile(level: float) -> float:
    """``z`` of a two-sided normal ``level`` interval (1.95996... for 0.95)."""
    return float(stats.norm.ppf(0.5 + level / 2))


def mean_interval(values: ArrayLike, level: float = 0.95) -> Interval:
    """Mean and Student-t ``level`` interval of independent values (NaNs dropped).

    ``mean +/- t_{n-1}((1 + level) / 2) s / sqrt(n)``; with one value the interval is NaN, with
    none the mean too.
    """
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    n = x.size
    if n == 0:
        return Interval(float("nan"), float("nan"), float("nan"), 0, level)
    mean = float(x.mean())
    if n == 1:
        return Interval(mean, float("nan"), float("nan"), 1, level)
    half = float(t_quantile(level, n - 1) * x.std(ddof=1) / np.sqrt(n))
    return Interval(mean, mean - half, mean + half, n, level)


def grouped_mean_interval(
    frame: pd.DataFrame, keys: Sequence[str], column: str, level: float, prefix: str
) -> pd.DataFrame:
    """Per group of ``keys``: :func:`mean_interval` of ``column``, vectorised.

    Returns:
        One row per group (sorted): the keys, ``prefix`` (the mean), ``prefix_ci_low`` and
        ``prefix_ci_high`` (NaN for a group of one value).
    """
    keys = list(keys)
    moments = (
        frame.groupby(keys, observed=True, sort=True)[column]
        .agg(["mean", "std", "count"])
        .reset_index()
    )
    n = moments["count"].to_numpy(dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        q = t_quantile(level, np.where(n > 1, n - 1, np.nan))
        half = q * moments["std"].to_numpy() / np.sqrt(n)
    mean = moments["mean"].to_numpy()
    return moments[keys].assign(
        **{prefix: mean, f"{prefix}_ci_low": mean - half, f"{prefix}_ci_high": mean + half}
    )


def ratio_interval(num: NDArray, den: NDArray, level: float, paired: bool) -> Interval:
    """Ratio of means ``R = mean(num) / mean(den)`` with a delta-method Student-t interval.

    ``Var R ~ (Var m_n - 2 R Cov(m_n, m_d) + R^2 Var m_d) / m_d^2``, with ``Var m = s^2 / n``;
    ``Cov`` is the paired sample covariance over ``n`` when ``paired`` (the same replicate
    numbers: common random numbers make the two policies' replicates correlated), else 0.
    Degrees of freedom ``n - 1`` (paired) or ``min(n_n, n_d) - 1``.

    Example:
        >>> ratio_interval(np.array([2.0, 4.0, 6.0]), np.array([1.0, 2.0, 3.0]), 0.95, True).mean
        2.0
    """
    nan = float("nan")
    if paired:
        both = np.isfinite(num) & np.isfinite(den)
        num, den = num[both], den[both]
    else:
        num, den = num[np.isfinite(num)], den[np.isfinite(den)]
    n_n, n_d = num.size, den.size
    if n_n == 0 or n_d == 0:
        return Interval(nan, nan, nan, 0, level)
    m_n, m_d = float(num.mean()), float(den.mean())
    if m_d == 0:
        return Interval(nan, nan, nan, min(n_n, n_d), level)
    ratio = m_n / m_d
    if min(n_n, n_d) < 2:
        return Interval(ratio, nan, nan, min(n_n, n_d), level)
    if paired:
        (var_n, cov), (_, var_d) = np.cov(num, den, ddof=1) / n_n
    else:
        var_n, var_d, cov = num.var(ddof=1) / n_n, den.var(ddof=1) / n_d, 0.0
    var = max(var_n - 2.0 * ratio * cov + ratio * ratio * var_d, 0.0) / (m_d * m_d)
    half = float(t_quantile(level, min(n_n, n_d) - 1) * math.sqrt(var))
    return Interval(ratio, ratio - half, ratio + half, min(n_n, n_d), level)
