"""Analysis of trial logs: the paper's Sec. IV numbers, with intervals across replicates.

Replicates are the independent unit: every interval here is over per-replicate values (e.g. one
robot's success rate on day 20), never over pooled trials. What to use when:

* :func:`daily_rates`, :func:`overall_rates` -- per-replicate success rates (``|T_s| / |T|``) by
  day or over the whole run; :func:`mean_interval` -- the Student-t interval of such values.
* :func:`summarize_days` -- the mean learning curve with its band (Fig. 4 / Fig. 8);
  :func:`learning_curves` adds approaches per day (Fig. 9) and the cumulative expected regret.
* :func:`expected_regret` -- per replicate and day, the expected regret against the oracle
  ``pi*(t)``, computed from the true probabilities (not from the noisy outcomes).
* :func:`fit_time_constant` -- the paper's "learning time constant": an exponential fitted to a
  mean learning curve; :func:`bootstrap_time_constant` / :func:`time_constant_interval` add a
  bootstrap interval over replicates and the constant in approaches (7 days ~ 560 approaches).
* :func:`summarize_study` -- every Sec. IV number of a study, per strategy, as plain floats
  (the keys are :data:`SUMMARY_KEYS`); what ``engage summary`` prints.

Example:
    >>> import pandas as pd
    >>> log = pd.DataFrame({"strategy": "random", "replicate": [0, 0, 1, 1], "day": 1,
    ...                     "success": [True, False, True, True]})
    >>> daily_rates(log)["success_rate"].tolist()
    [0.5, 1.0]
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from engage.analysis.intervals import (
    Interval,
    grouped_mean_interval,
    mean_interval,
    ratio_interval,
)
from engage.analysis.time_constant import (
    TimeConstantInterval,
    bootstrap_time_constant,
)
from engage.system.errors import InputDataError, LogFormatError
from engage.system.randomness import stream
from engage.system.validation import Integer, check
from engage.world.baselines import random_expected
from engage.world.scenario import Scenario

__all__ = [
    "CONVERGED_DAYS",
    "SUMMARY_KEYS",
    "SUMMARY_KEY_HELP",
    "daily_rates",
    "expected_regret",
    "learning_curves",
    "overall_rates",
    "replicate_day_matrix",
    "summarize_days",
    "summarize_study",
    "time_constant_interval",
]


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


# --------------------------------------------------------------------------------------------
# Expected regret against the oracle


def _require_columns(log: pd.DataFrame, columns: Sequence[str], what: str) -> None:
    missing = [c for c in columns if c not in log.columns]
    if missing:
        raise LogFormatError(
            f"{what}: the trial log lacks column(s) {', '.join(missing)}; it has "
            f"{', '.join(map(str, log.columns)) or 'no columns'} "
            "(see engage.runs.simulation.LOG_COLUMNS)"
        )


def expected_regret(log: pd.DataFrame, scenario: Scenario) -> pd.DataFrame:
    """Per (strategy, replicate, day): the expected regret against the oracle, and the successes.

    For the approaches ``i`` of one replicate on day ``d``, made at times ``t_i`` with true
    success probabilities ``p_i = p(k_i, t_i, d_i)`` (the log's ``p_true``),

    ``regret_d = sum_i (p*(t_i) - p_i)``,  ``p*(t) = max_k max_d p(k, t, d)``

    (:meth:`~engage.world.scenario.Scenario.optimal_probability`): the contextual regret against the
    oracle ``pi*(t)``, which meets the same people at the same times. In a world that
    changes (:class:`~engage.world.scenario.Changes`) ``p*`` is each day's own (the *dynamic*
    regret). It is computed from the true probabilities, so it carries none of the outcome noise;
    ``cumulative_regret`` sums it over the replicate's days so far. Realised counts come
    alongside: ``successes`` is ``|T_s|`` of the day.

    With the default ``SimulationConfig`` (a position decision at every ``Delta t``) the oracle's
    regret is exactly 0; with a coarser ``position_interval_minutes`` it places itself for the
    decision time before the arrival, and its regret is small but positive.

    Args:
        log: Trial log with columns ``replicate, day, time_h, p_true, success`` (and
            ``strategy``, kept as a key when present).
        scenario: The world that produced the log.

    Returns:
        One row per (strategy, replicate, day) with an approach, sorted; columns the keys,
        ``approaches``, ``successes``, ``expected_successes`` (``sum p_i``),
        ``optimal_successes`` (``sum p*(t_i)``), ``regret``, and the running sums
        ``cumulative_approaches``, ``cumulative_successes``, ``cumulative_regret``.

    Raises:
        LogFormatError: A required column is missing.

    Example:
        Two approaches on day 1 and one on day 2, each at a time where the best approach has
        ``p* = 0.9``:

        >>> from engage import load_scenario
        >>> log = pd.DataFrame({"replicate": 0, "day": [1, 1, 2], "time_h": [2.0, 6.0, 2.0],
        ...                     "p_true": [0.9, 0.4, 0.7], "success": [True, False, True]})
        >>> regret = expected_regret(log, load_scenario("paper"))
        >>> regret[["day", "approaches", "regret", "cumulative_regret"]].round(3).values.tolist()
        [[1.0, 2.0, 0.5, 0.5], [2.0, 1.0, 0.2, 0.7]]
    """
    _require_columns(log, ("replicate", "day", "time_h", "p_true", "success"), "expected_regret")
    keys = [k for k in ("strategy", "replicate", "day") if k in log.columns]
    # The log's times lie on the Delta-t grid: evaluate p* once per distinct time (and, in a
    # world that changes, per day's world: the regret is then against each day's own oracle).
    time_h = log["time_h"].to_numpy(dtype=float)
    optimal = np.empty(time_h.size)
    if scenario.changes_over_days:
        day = log["day"].to_numpy()
        for d in np.unique(day):
            on = day == d
            times, inverse = np.unique(time_h[on], return_inverse=True)
            best = scenario.on_day(int(d)).optimal_probability(times)
            optimal[on] = np.asarray(best, dtype=float)[inverse.ravel()]
    else:
        times, inverse = np.unique(time_h, return_inverse=True)
        optimal = np.asarray(scenario.optimal_probability(times), dtype=float)[inverse.ravel()]
    p_true = log["p_true"].to_numpy(dtype=float)
    frame = log[keys].copy()
    frame["success"] = log["success"].to_numpy(dtype=bool)
    frame["p_true"] = p_true
    frame["optimal"] = optimal
    frame["gap"] = optimal - p_true
    out = (
        frame.groupby(keys, observed=True, sort=True)
        .agg(
            approaches=("success", "size"),
            successes=("success", "sum"),
            expected_successes=("p_true", "sum"),
            optimal_successes=("optimal", "sum"),
            regret=("gap", "sum"),
        )
        .reset_index()
    )
    out["successes"] = out["successes"].astype(np.int64)
    running = out.groupby(keys[:-1], observed=True, sort=False) if len(keys) > 1 else None
    for column in ("approaches", "successes", "regret"):
        total = running[column].cumsum() if running is not None else out[column].cumsum()
        out[f"cumulative_{column}"] = total
    return out


def _matrices(daily: pd.DataFrame) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """``(replicates, days, rates, approaches)`` from one strategy's per-replicate-day rows.

    ``days`` is ``1..last day``; ``rates`` is ``R x D`` with NaN where a replicate made no
    approach that day, ``approaches`` the same with 0 there.
    """
    reps, row = np.unique(daily["replicate"].to_numpy(), return_inverse=True)
    day = daily["day"].to_numpy(dtype=np.int64)
    last = int(day.max()) if day.size else 0
    days = np.arange(1, last + 1)
    rates = np.full((reps.size, last), np.nan)
    counts = np.zeros((reps.size, last))
    n = daily["approaches"].to_numpy(dtype=float)
    rates[row.ravel(), day - 1] = daily["successes"].to_numpy(dtype=float) / n
    counts[row.ravel(), day - 1] = n
    return reps, days, rates, counts


def _one_strategy(log: pd.DataFrame, what: str) -> None:
    if "strategy" in log.columns:
        names = pd.unique(log["strategy"].astype(str))
        if len(names) > 1:
            raise LogFormatError(
                f"{what}: the log holds strategies {', '.join(names)}; give the rows of one "
                "(e.g. log[log['strategy'] == 'paper-mixed'])"
            )


def replicate_day_matrix(
    log_one_strategy: pd.DataFrame, last_day: int | None = None
) -> tuple[NDArray, NDArray, NDArray]:
    """``(days, rates, approaches)`` of one strategy's log: the ``replicates x days`` matrices.

    ``days`` is ``1..last day`` (or ``1..last_day`` when given: the days a fit may be cut to);
    ``rates[r, d - 1]`` is replicate ``r``'s ``|T_s| / |T|`` on day ``d`` (NaN on a day without
    approaches) and ``approaches`` its count (0 there); replicates in ascending order. What
    :func:`bootstrap_time_constant` and
    :func:`~engage.analysis.time_constant.per_replicate_time_constants` take.

    Raises:
        LogFormatError: A column is missing or the log holds several strategies.
        InputDataError: ``last_day`` is not an integer >= 4 (an exponential needs 4 days).

    Example:
        >>> log = pd.DataFrame({"replicate": [0, 0, 1], "day": [1, 2, 2],
        ...                     "success": [True, False, True]})
        >>> days, rates, approaches = replicate_day_matrix(log)
        >>> days.tolist(), rates.tolist(), approaches.tolist()
        ([1, 2], [[1.0, 0.0], [nan, 1.0]], [[1.0, 1.0], [0.0, 1.0]])
    """
    _require_columns(log_one_strategy, ("replicate", "day", "success"), "replicate_day_matrix")
    _one_strategy(log_one_strategy, "replicate_day_matrix")
    _, days, rates, counts = _matrices(daily_rates(log_one_strategy))
    if last_day is not None:
        why = " (three parameters and a degree of freedom)"
        check("last_day", last_day, Integer(4), error=InputDataError, why=why)
        keep = days <= last_day
        days, rates, counts = days[keep], rates[:, keep], counts[:, keep]
    return days, rates, counts


def time_constant_interval(
    log_one_strategy: pd.DataFrame,
    n_boot: int = 200,
    seed: int | np.random.Generator = 0,
    level: float = 0.95,
    last_day: int | None = None,
    r_inf: float | None = None,
    r_1: float | None = None,
) -> TimeConstantInterval:
    """The learning time constant of one strategy's log, in days and in approaches.

    Builds the ``replicates x days`` matrix of daily success rates (:func:`replicate_day_matrix`)
    once and hands it to :func:`bootstrap_time_constant`: the fit of
    ``r(d) = r_inf - (r_inf - r_1) exp(-(d - 1) / tau)`` to the mean curve across replicates, a
    percentile bootstrap over replicates, and ``tau_approaches = tau_days x`` mean approaches
    per replicate-day (the paper: 7 days ~ 560 approaches at ~80 a day).

    Args:
        log_one_strategy: Trial log of one strategy (``replicate, day, success``).
        n_boot: Bootstrap resamples.
        seed: Seed or generator of the resampling.
        level: Coverage of the intervals.
        last_day: Fit days ``1..last_day`` only (e.g. 30 of 60); ``None``: every day.
        r_inf: A fixed asymptote (``None``: fitted).
        r_1: A fixed day-1 value (``None``: fitted).

    Returns:
        The fit and its intervals (NaN where ``tau`` is undefined, e.g. a random policy).

    Raises:
        LogFormatError: A column is missing or the log holds several strategies.
        InputDataError: ``last_day`` is not an integer >= 4 (an exponential needs 4 days).
    """
    days, rates, counts = replicate_day_matrix(log_one_strategy, last_day)
    return bootstrap_time_constant(days, rates, counts, n_boot, seed, level, r_inf=r_inf, r_1=r_1)


# --------------------------------------------------------------------------------------------
# The Sec. IV summary

#: Days over which ``converged`` averages each replicate's daily rate (the run's last days).
CONVERGED_DAYS = 10
_DAYS_REPORTED = (1, 20, 30, 60)


def _with_ci(*names: str) -> tuple[str, ...]:
    return tuple(k for name in names for k in (name, f"{name}_ci_low", f"{name}_ci_high"))


#: Keys of each strategy's entry in :func:`summarize_study`, in order.
SUMMARY_KEYS: tuple[str, ...] = (
    *_with_ci(*(f"day{d}" for d in _DAYS_REPORTED), "final"),
    "last_day",
    *_with_ci("converged", "ratio_to_random_day20", "ratio_to_random_day30"),
    "ratio_reference",
    *_with_ci("day1_gain_over_random"),
    "days_to_50",
    *_with_ci(
        "time_constant_days",
        "time_constant_approaches",
        "approaches_per_day",
        "cumulative_regret",
        "regret_per_approach",
    ),
    "time_constant_r_1",
    "time_constant_r_inf",
    "replicates",
    "days",
)

#: One line per key of :data:`SUMMARY_KEYS` (``*_ci_low`` / ``*_ci_high`` are its interval).
SUMMARY_KEY_HELP: dict[str, str] = {
    "day1": "mean daily success rate on day 1 across replicates (paper: ~18%)",
    "day20": "mean daily success rate on day 20 (NaN if the run is shorter)",
    "day30": "mean daily success rate on day 30 (paper: 50% in under 30 days)",
    "day60": "mean daily success rate on day 60 (NaN if the run is shorter)",
    "final": "mean daily success rate on the last simulated day",
    "last_day": "the last simulated day",
    "converged": (
        f"mean over replicates of each one's mean rate over the last {CONVERGED_DAYS} days"
    ),
    "ratio_to_random_day20": "day-20 success / the random policy's (paper: 3.5x); delta method",
    "ratio_to_random_day30": "day-30 success / the random policy's (paper: ~4x); delta method",
    "ratio_reference": "'simulated random' (the log's random strategy) or 'exact random'",
    "day1_gain_over_random": "day-1 success / random's - 1 (paper: ~40%)",
    "days_to_50": "first day the mean curve reaches 0.5 (NaN if never)",
    "time_constant_days": "tau of r(d) = r_inf - (r_inf - r_1) exp(-(d-1)/tau) (paper: 7 days); "
    "percentile bootstrap over replicates; NaN if the curve is flat",
    "time_constant_approaches": "tau x mean approaches per day (paper: ~560); bootstrap",
    "approaches_per_day": "mean approaches per replicate-day (paper Fig. 9: ~80)",
    "cumulative_regret": "total expected regret sum(p*(t) - p_true) per replicate, whole run",
    "regret_per_approach": "per replicate: total expected regret / its approaches",
    "time_constant_r_1": "fitted day-1 level r_1 of the exponential",
    "time_constant_r_inf": "fitted asymptote r_inf of the exponential (paper: ~46%)",
    "replicates": "number of replicates",
    "days": "number of distinct days in the log",
}


def _column(rates: NDArray, day: int) -> NDArray:
    """Column of ``day`` (1-based), or all-NaN beyond the matrix."""
    if 1 <= day <= rates.shape[1]:
        return rates[:, day - 1]
    return np.full(rates.shape[0], np.nan)


def summarize_study(
    log: pd.DataFrame,
    scenario: Scenario,
    level: float = 0.95,
    n_boot: int = 200,
    seed: int = 0,
) -> dict[str, dict[str, float | str]]:
    """The paper's Sec. IV numbers for each strategy of a study, with intervals.

    Per strategy, the keys :data:`SUMMARY_KEYS` (described in :data:`SUMMARY_KEY_HELP`). Daily
    rates are per replicate (``|T_s| / |T|`` of that day) and averaged across replicates with a
    Student-t interval (:func:`mean_interval`); days beyond the log's last day are NaN.

    Ratios to random (``ratio_to_random_day20/30``, ``day1_gain_over_random = day1 / random - 1``)
    are ratios of means. With a strategy named ``"random"`` in the log the denominator is its
    per-replicate rates on that day, and the interval is the delta method (paired by replicate
    number when both strategies ran the same replicates -- common random numbers correlate them
    -- else independent); ``ratio_reference = "simulated random"``. Otherwise the denominator is
    the exact :func:`~engage.world.baselines.random_expected` and the interval is the numerator's
    divided by it; ``ratio_reference = "exact random"``.

    The time constant is :func:`bootstrap_time_constant` on the replicate x day matrix (a
    percentile bootstrap over replicates, seeded per strategy from ``seed``), and the regret is
    :func:`expected_regret` summed per replicate over the run.

    Args:
        log: Trial log of one or more strategies (``strategy, replicate, day, time_h, success,
            p_true``); a log without ``strategy`` is one strategy named ``"all"``.
        scenario: The world that produced the log (for the regret and the exact random rate).
        level: Coverage of every interval.
        n_boot: Bootstrap resamples for the time constant.
        seed: Seed of the bootstrap.

    Returns:
        ``{strategy: {key: value}}``, strategies sorted (in category order for a categorical
        ``strategy`` column, as :func:`engage.runs.study.load_study` gives); every value a ``float``
        (NaN allowed) except ``ratio_reference``, a string. JSON-serialisable.

    Raises:
        LogFormatError: A required column is missing.

    Example:
        >>> from engage import SimulationConfig, load_scenario, simulate
        >>> from engage.strategies import make_strategy
        >>> world = load_scenario("paper")
        >>> config = SimulationConfig(n_days=3, n_replicates=4)
        >>> log = pd.concat([simulate(world, make_strategy(s), config)
        ...                  for s in ("random", "oracle")], ignore_index=True)
        >>> summary = summarize_study(log, world, n_boot=20)
        >>> summary["oracle"]["ratio_reference"], summary["oracle"]["cumulative_regret"]
        ('simulated random', 0.0)
        >>> summary["oracle"]["day20"]  # the run has 3 days
        nan
    """
    _require_columns(log, ("replicate", "day", "time_h", "success", "p_true"), "summarize_study")
    if "strategy" not in log.columns:
        log = log.assign(strategy="all")
    regret = expected_regret(log, scenario)
    groups = {
        str(name): group for name, group in regret.groupby("strategy", observed=True, sort=True)
    }
    reference = None
    if "random" in groups:
        reference = _matrices(groups["random"])
    exact_random = None if reference is not None else random_expected(scenario)
    nan = float("nan")

    summary: dict[str, dict[str, float | str]] = {}
    for name, group in groups.items():
        reps, days, rates, counts = _matrices(group)
        row: dict[str, float | str] = {}
        for day in _DAYS_REPORTED:
            row.update(mean_interval(_column(rates, day), level).columns(f"day{day}"))
        last = int(days[-1]) if days.size else 0
        row.update(mean_interval(_column(rates, last), level).columns("final"))
        row["last_day"] = float(last) if last else nan
        window = rates[:, max(0, last - CONVERGED_DAYS) :]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows -> NaN
            per_rep = np.nanmean(window, axis=1) if window.size else np.array([])
        row.update(mean_interval(per_rep, level).columns("converged"))

        def ratio(day: int, reps=reps, rates=rates) -> Interval:
            if reference is None:
                assert exact_random is not None  # set whenever there is no reference
                ci = mean_interval(_column(rates, day), level)
                return Interval(
                    ci.mean / exact_random, ci.low / exact_random, ci.high / exact_random, ci.n
                )
            ref_reps, _, ref_rates, _ = reference
            num, den = _column(rates, day), _column(ref_rates, day)
            if np.array_equal(reps, ref_reps):
                return ratio_interval(num, den, level, paired=True)
            return ratio_interval(num, den, level, paired=False)

        for day in (20, 30):
            row.update(ratio(day).columns(f"ratio_to_random_day{day}"))
        row["ratio_reference"] = "exact random" if reference is None else "simulated random"
        r1 = ratio(1)
        gain = Interval(r1.mean - 1, r1.low - 1, r1.high - 1, r1.n)
        row.update(gain.columns("day1_gain_over_random"))

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            curve = np.nanmean(rates, axis=0) if rates.size else np.array([])
        reached = np.nonzero(curve >= 0.5)[0]
        row["days_to_50"] = float(days[reached[0]]) if reached.size else nan

        rng = stream(seed, name)
        tau = bootstrap_time_constant(days, rates, counts, n_boot, rng, level)
        row.update(tau.tau_days.columns("time_constant_days"))
        row.update(tau.tau_approaches.columns("time_constant_approaches"))
        row.update(mean_interval(counts.mean(axis=1), level).columns("approaches_per_day"))
        totals = group.groupby("replicate", sort=True)[["regret", "approaches"]].sum()
        row.update(mean_interval(totals["regret"], level).columns("cumulative_regret"))
        per_approach = mean_interval(totals["regret"] / totals["approaches"], level)
        row.update(per_approach.columns("regret_per_approach"))
        row["time_constant_r_1"] = float(tau.fit.r_1)
        row["time_constant_r_inf"] = float(tau.fit.r_inf)
        row["replicates"] = float(reps.size)
        row["days"] = float(group["day"].nunique())
        summary[name] = {key: row[key] for key in SUMMARY_KEYS}
    return summary


# --------------------------------------------------------------------------------------------
# Learning curves


def learning_curves(
    log: pd.DataFrame, level: float = 0.95, scenario: Scenario | None = None
) -> pd.DataFrame:
    """Per (strategy, day): the mean learning curve (Fig. 8), approaches (Fig. 9) and regret.

    The success-rate and approach columns are :func:`summarize_days` (``success_rate``,
    ``ci_low``, ``ci_high``, ``approaches``, ``approaches_ci_low/high``, ``replicates``). With a
    ``scenario``, the expected regret of :func:`expected_regret` is merged in: ``regret`` (the
    day's, mean across replicates) and ``cumulative_regret`` (up to and including the day), each
    with its Student-t ``*_ci_low`` / ``*_ci_high``. Without one there are no regret columns.

    Args:
        log: Trial log.
        level: Coverage of every interval.
        scenario: The world that produced the log; needed for the regret columns.

    Returns:
        One row per (strategy, day).

    Example:
        >>> from engage import SimulationConfig, load_scenario, simulate
        >>> from engage.strategies import make_strategy
        >>> world = load_scenario("paper")
        >>> log = simulate(world, make_strategy("random"), SimulationConfig(n_days=3,
        ...                n_replicates=4))
        >>> curves = learning_curves(log, scenario=world)
        >>> curves["day"].tolist(), bool(curves["cumulative_regret"].is_monotonic_increasing)
        ([1, 2, 3], True)
    """
    curves = summarize_days(log, level)
    if scenario is None:
        return curves
    regret = expected_regret(log, scenario)
    keys = [k for k in ("strategy", "day") if k in regret.columns]
    for column in ("regret", "cumulative_regret"):
        interval = grouped_mean_interval(regret, keys, column, level, column)
        interval = interval.astype({k: curves[k].dtype for k in keys})  # keep summarize_days'
        curves = curves.merge(interval, on=keys, how="left")
    return curves
