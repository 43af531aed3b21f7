"""How a learner meets a world that changes: how long it takes to recover, replicate by replicate.

Use :func:`recovery_days` on the daily success rates of many replicates
(:func:`~engage.analysis.summary.daily_rates`) to ask, for a change at day ``K``: how many days
until the trailing ``window``-day mean success is within ``tolerance`` of a level -- the new
optimum (:func:`~engage.world.baselines.daily_baselines`), or the learner's own level before the
change. A replicate that never gets there within the log is *censored*: its recovery is NaN, and
:func:`recovery_summary` counts it rather than average it away. The dynamic regret (against each
day's own oracle) is :func:`~engage.analysis.summary.expected_regret` on a world that changes.

Example:
    >>> import pandas as pd
    >>> daily = pd.DataFrame({"replicate": 0, "day": range(1, 11),
    ...                       "success_rate": [.5, .5, .5, .1, .2, .3, .4, .5, .5, .5]})
    >>> recovery_days(daily, change_day=4, level=0.5, window=2, tolerance=0.05).tolist()
    [6.0]
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from engage.analysis.intervals import Interval, mean_interval
from engage.system.errors import ConfigError
from engage.system.validation import Integer, Real, check

__all__ = ["RECOVERY_TOLERANCE", "RECOVERY_WINDOW", "recovery_days", "recovery_summary"]

#: Days in the trailing mean that must come within the tolerance (the issue's 7-day mean).
RECOVERY_WINDOW = 7
#: How close to the level the trailing mean must come (5 points of success rate).
RECOVERY_TOLERANCE = 0.05


def recovery_days(
    daily: pd.DataFrame,
    change_day: int,
    level: float,
    window: int = RECOVERY_WINDOW,
    tolerance: float = RECOVERY_TOLERANCE,
) -> NDArray[np.float64]:
    """Per replicate: days from ``change_day`` until the trailing mean is within ``tolerance``.

    The trailing mean of day ``D`` averages the daily success rates of days ``D - window + 1 ..
    D``, all on or after ``change_day``; the recovery is ``D - change_day + 1`` for the first such
    ``D`` whose mean is at least ``level - tolerance`` (so a learner unharmed by the change
    recovers in ``window`` days). NaN where no day of the log gets there.

    Args:
        daily: Columns ``replicate``, ``day``, ``success_rate`` (one row per replicate and day).
        change_day: The first day of the new world.
        level: The success rate to come back to.
        window: Days in the trailing mean.
        tolerance: How close to ``level``.

    Returns:
        One value per replicate, in replicate order.
    """
    check("change_day", change_day, Integer(1))
    check("window", window, Integer(1))
    check("tolerance", tolerance, Real(0))
    missing = {"replicate", "day", "success_rate"} - set(daily.columns)
    if missing:
        raise ConfigError(f"daily: missing column(s) {sorted(missing)}; pass daily_rates(log)")
    table = daily.pivot_table(index="replicate", columns="day", values="success_rate")
    after = table.loc[:, [d for d in table.columns if d >= change_day]]
    trailing = after.T.rolling(window, min_periods=window).mean().T.to_numpy()
    reached = trailing >= level - tolerance
    out = np.full(len(table), np.nan)
    for i, row in enumerate(reached):
        hits = np.flatnonzero(row)
        if hits.size:
            out[i] = float(hits[0] + 1)
    return out


def recovery_summary(recovery: NDArray[np.float64], level: float = 0.95) -> dict[str, object]:
    """The mean recovery with its interval over the recovered replicates, and how many did not.

    Example:
        >>> out = recovery_summary(np.array([6.0, 8.0, np.nan]))
        >>> out["recovered"], out["censored"], round(out["mean"].mean, 1)
        (2, 1, 7.0)
    """
    done = recovery[np.isfinite(recovery)]
    mean: Interval = (
        mean_interval(done, level)
        if done.size > 1
        else Interval(float("nan"), float("nan"), float("nan"), int(done.size), level)
    )
    return {"recovered": int(done.size), "censored": int(recovery.size - done.size), "mean": mean}
