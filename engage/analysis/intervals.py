"""Means with confidence intervals: the one type every result of engage carries its uncertainty in.

Use :class:`Interval` for a mean and its interval (``format`` prints ``0.130 [0.128, 0.132]``) and
:func:`mean_interval` for the Student-t interval of independent values -- one per replicate, the
independent unit of every study (never pooled trials).

Example:
    >>> mean_interval([0.1, 0.2, 0.3]).format(".2f")
    '0.20 [-0.05, 0.45]'
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

__all__ = ["Interval", "mean_interval"]


@dataclass(frozen=True)
class Interval:
    """A mean with its confidence interval.

    Args:
        mean: The sample mean.
        low: Lower end of the interval.
        high: Upper end of the interval.
        n: Number of values.
    """

    mean: float
    low: float
    high: float
    n: int

    def format(self, fmt: str = ".3f", percent: bool = False) -> str:
        """``"0.130 [0.128, 0.132]"`` (or in percent with ``percent=True``)."""
        scale, unit = (100.0, "%") if percent else (1.0, "")
        return (
            f"{self.mean * scale:{fmt}}{unit} "
            f"[{self.low * scale:{fmt}}, {self.high * scale:{fmt}}]{unit}"
        )


def mean_interval(values: ArrayLike, level: float = 0.95) -> Interval:
    """Mean and Student-t ``level`` interval of independent values (NaNs dropped)."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    n = x.size
    if n == 0:
        return Interval(float("nan"), float("nan"), float("nan"), 0)
    mean = float(x.mean())
    if n == 1:
        return Interval(mean, float("nan"), float("nan"), 1)
    half = float(stats.t.ppf(0.5 + level / 2, n - 1) * x.std(ddof=1) / np.sqrt(n))
    return Interval(mean, mean - half, mean + half, n)
