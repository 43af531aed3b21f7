"""Analysis of trial logs: daily success rates, and means with 95% intervals across replicates.

Replicates are the independent unit: every interval here is a Student-t interval over
per-replicate values (e.g. one robot's success rate on day 20), never over pooled trials.

Example:
    >>> import pandas as pd
    >>> log = pd.DataFrame({"strategy": "random", "replicate": [0, 0, 1, 1], "day": 1,
    ...                     "success": [True, False, True, True]})
    >>> daily_rates(log)["success_rate"].tolist()
    [0.5, 1.0]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike
from scipy import stats

__all__ = ["Interval", "daily_rates", "mean_interval", "overall_rates", "summarize_days"]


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


def daily_rates(log: pd.DataFrame) -> pd.DataFrame:
    """Per (strategy, replicate, day): number of approaches and success rate ``|T_s| / |T|``."""
    keys = [k for k in ("strategy", "replicate", "day") if k in log.columns]
    grouped = log.groupby(keys, observed=True)["success"]
    out = grouped.agg(approaches="size", successes="sum").reset_index()
    out["success_rate"] = out["successes"] / out["approaches"]
    return out


def overall_rates(log: pd.DataFrame) -> pd.DataFrame:
    """Per (strategy, replicate): success rate over all its approaches."""
    keys = [k for k in ("strategy", "replicate") if k in log.columns]
    out = log.groupby(keys, observed=True)["success"].agg(approaches="size", successes="sum")
    out = out.reset_index()
    out["success_rate"] = out["successes"] / out["approaches"]
    return out


def summarize_days(log: pd.DataFrame, level: float = 0.95) -> pd.DataFrame:
    """Per (strategy, day): mean daily success rate across replicates with its interval."""
    rates = daily_rates(log)
    rows = []
    keys = [k for k in ("strategy", "day") if k in rates.columns]
    for key, group in rates.groupby(keys, observed=True):
        key = key if isinstance(key, tuple) else (key,)
        ci = mean_interval(group["success_rate"], level)
        approaches = mean_interval(group["approaches"], level)
        rows.append(
            dict(zip(keys, key, strict=True))
            | {
                "success_rate": ci.mean,
                "ci_low": ci.low,
                "ci_high": ci.high,
                "approaches": approaches.mean,
                "approaches_ci_low": approaches.low,
                "approaches_ci_high": approaches.high,
                "replicates": ci.n,
            }
        )
    return pd.DataFrame(rows)
