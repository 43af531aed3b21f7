"""Fixed (Table I) against fitted hyperparameters: the numbers of notebook 05.

Use this module to compare two variants of one learner run on the *same* replicates of a study
(e.g. ``"paper-mixed:preset=paper"`` and ``"paper-mixed:preset=fitted"``), and to summarise how
the fitted hyperparameters move over the days:

* :func:`per_replicate_outcomes` -- per (strategy, replicate): the day-1 success rate, the
  converged rate (mean of the last :data:`~engage.analysis.summary.CONVERGED_DAYS` days) and the
  cumulative expected regret, defined exactly as in :func:`engage.analysis.summary.summarize_study`.
* :func:`paired_differences` -- ``other - baseline`` of those values, paired by replicate. Both
  variants meet the same people at the same times (common random numbers), so the paired
  interval is much tighter than the difference of two independent intervals.
* :func:`paired_regret_by_day` -- the same paired difference of the cumulative regret, day by day.
* :func:`hyperparameter_bands` -- the median and a quantile band across models of each fitted
  hyperparameter after each daily refit
  (:meth:`engage.strategies.LearningStrategy.hyperparameter_trace`), per position.

:mod:`engage.plots.fixed_vs_fitted` draws the bands and the paired regret.

Every interval is a Student-t interval across replicates
(:func:`engage.analysis.summary.mean_interval`).

Example:
    >>> import pandas as pd
    >>> outcomes = pd.DataFrame({"strategy": ["a", "a", "b", "b"], "replicate": [0, 1, 0, 1],
    ...                          "day1": [0.1, 0.2, 0.2, 0.4], "converged": 0.5,
    ...                          "cumulative_regret": [10.0, 12.0, 8.0, 9.0]})
    >>> paired_differences(outcomes, "a", "b")["cumulative_regret"].mean
    -2.5
"""

from __future__ import annotations

import pandas as pd

from engage.analysis.intervals import Interval, mean_interval
from engage.analysis.summary import CONVERGED_DAYS, daily_rates, expected_regret
from engage.system.errors import InputDataError
from engage.world.scenario import Scenario

__all__ = [
    "HYPERPARAMETER_LABELS",
    "OUTCOMES",
    "hyperparameter_bands",
    "paired_differences",
    "paired_regret_by_day",
    "per_replicate_outcomes",
]

#: Axis label of each :class:`~engage.surrogates.base.GPHyperparameters` field, in field order.
HYPERPARAMETER_LABELS: dict[str, str] = {
    "time_lengthscale_h": "time lengthscale $l_t$ (h)",
    "distance_lengthscale_m": "distance lengthscale $l_d$ (m)",
    "time_outputscale": "time outputscale $s_t$",
    "distance_outputscale": "distance outputscale $s_d$",
    "noise_variance": "noise variance $\\sigma^2$",
    "mean_constant": "constant mean $c$",
}

#: The per-replicate outcomes of :func:`per_replicate_outcomes`, in order.
OUTCOMES: tuple[str, ...] = ("day1", "converged", "cumulative_regret")


def per_replicate_outcomes(log: pd.DataFrame, scenario: Scenario) -> pd.DataFrame:
    """Per (strategy, replicate): ``day1``, ``converged`` and ``cumulative_regret``.

    ``day1`` is the replicate's success rate on day 1 (NaN without an approach that day);
    ``converged`` the mean of its daily rates over the log's last
    :data:`~engage.analysis.summary.CONVERGED_DAYS` days (days without approaches skipped);
    ``cumulative_regret`` its expected regret against the oracle summed over the run
    (:func:`~engage.analysis.summary.expected_regret`). The means of these columns across replicates
    are :func:`~engage.analysis.summary.summarize_study`'s ``day1``, ``converged`` and
    ``cumulative_regret``.

    Args:
        log: Trial log with ``strategy, replicate, day, time_h, p_true, success``.
        scenario: The world that produced the log.

    Returns:
        One row per (strategy, replicate), sorted.
    """
    rates = daily_rates(log)
    keys = ["strategy", "replicate"]
    last = int(rates["day"].max())
    day1 = rates[rates["day"] == 1].set_index(keys)["success_rate"].rename("day1")
    window = rates[rates["day"] > last - CONVERGED_DAYS]
    converged = window.groupby(keys, observed=True)["success_rate"].mean().rename("converged")
    regret = expected_regret(log, scenario).groupby(keys, observed=True)["regret"].sum()
    out = pd.concat([day1, converged, regret.rename("cumulative_regret")], axis=1)
    return out.reset_index().sort_values(keys, kind="stable").reset_index(drop=True)


def _paired(frame: pd.DataFrame, column: str, baseline: str, other: str) -> pd.Series:
    """``other - baseline`` of ``column`` per replicate (replicates both have, NaNs dropped)."""
    names = set(frame["strategy"].astype(str))
    missing = [s for s in (baseline, other) if s not in names]
    if missing:
        raise InputDataError(f"no strategy {missing[0]!r} to pair; the frame holds {sorted(names)}")
    wide = frame.assign(strategy=frame["strategy"].astype(str)).pivot(
        index="replicate", columns="strategy", values=column
    )
    return (wide[other] - wide[baseline]).dropna()


def paired_differences(
    outcomes: pd.DataFrame, baseline: str, other: str, level: float = 0.95
) -> dict[str, Interval]:
    """``other - baseline`` of each of :data:`OUTCOMES`, paired by replicate, with intervals.

    Args:
        outcomes: :func:`per_replicate_outcomes` of a log holding both strategies.
        baseline: The reference strategy label (e.g. ``"paper-mixed:preset=paper"``).
        other: The compared label (e.g. ``"paper-mixed:preset=fitted"``).
        level: Coverage of the Student-t intervals of the mean paired difference.

    Returns:
        ``{outcome: Interval}``; ``n`` counts the replicates both strategies ran.

    Raises:
        InputDataError: ``baseline`` or ``other`` is not in ``outcomes``.
    """
    return {
        column: mean_interval(_paired(outcomes, column, baseline, other), level)
        for column in OUTCOMES
    }


def paired_regret_by_day(
    log: pd.DataFrame, scenario: Scenario, baseline: str, other: str, level: float = 0.95
) -> pd.DataFrame:
    """Per day: the mean paired difference ``other - baseline`` of the cumulative regret.

    Returns:
        Columns ``day``, ``difference``, ``ci_low``, ``ci_high``, ``replicates``.

    Raises:
        InputDataError: ``baseline`` or ``other`` is not in ``log``.
    """
    regret = expected_regret(log, scenario)
    rows = []
    for day, group in regret.groupby("day", sort=True):
        ci = mean_interval(_paired(group, "cumulative_regret", baseline, other), level)
        rows.append(
            {
                "day": int(day),
                "difference": ci.mean,
                "ci_low": ci.low,
                "ci_high": ci.high,
                "replicates": ci.n,
            }
        )
    return pd.DataFrame(rows, columns=["day", "difference", "ci_low", "ci_high", "replicates"])


def hyperparameter_bands(trace: pd.DataFrame, low: float = 0.1, high: float = 0.9) -> pd.DataFrame:
    """Per (position, day, hyperparameter): the median and ``low``/``high`` quantiles over models.

    Args:
        trace: :meth:`~engage.strategies.LearningStrategy.hyperparameter_trace` (columns ``day``,
            ``replicate``, ``position`` and the :data:`HYPERPARAMETER_LABELS` fields).
        low: Lower quantile of the band.
        high: Upper quantile of the band.

    Returns:
        Long format: ``position, day, hyperparameter, median, low, high, models``.

    Raises:
        InputDataError: The trace is empty (a fixed preset) or lacks a column.
    """
    needed = ["day", "position", *HYPERPARAMETER_LABELS]
    missing = [c for c in needed if c not in trace.columns]
    if trace.empty or missing:
        raise InputDataError(
            "hyperparameter_bands: the trace is empty or lacks "
            f"{', '.join(missing) or 'rows'}; give the hyperparameter_trace() of a strategy "
            "with the fitted preset after simulate()"
        )
    long = trace.melt(
        id_vars=["position", "day"],
        value_vars=list(HYPERPARAMETER_LABELS),
        var_name="hyperparameter",
    )
    grouped = long.groupby(["position", "day", "hyperparameter"], sort=True)["value"]
    out = grouped.agg(
        median="median",
        low=lambda v: v.quantile(low),
        high=lambda v: v.quantile(high),
        models="size",
    )
    return out.reset_index()
