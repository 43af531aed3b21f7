"""Which strategy to deploy next, and how sure to be: several frozen targets on one log, jointly.

Use :func:`compare_targets` after a robot has run one strategy for a while: every candidate is
fitted on the same days ``<= D``, evaluated on the same later days, and the day bootstrap resamples
*the same days for every candidate*, so the uncertainty of their differences is not that of each
estimate added up (the same people met every candidate, and a good day was good for all). The
table it returns holds each candidate's estimate with its interval, the probability (over
resampled days) that it is the best of the candidates, and its difference from the logging
policy's own success rate on the evaluation days (the on-policy mean, exact from the log).

Example:
    >>> from engage.world.scenario_file import load_scenario
    >>> from engage.runs.simulation import SimulationConfig, simulate
    >>> from engage.strategies import strategy_from_label
    >>> world = load_scenario("paper")
    >>> log = simulate(world, strategy_from_label("paper-mixed"), SimulationConfig(n_days=4))
    >>> table = compare_targets(log, world, ["random", "oracle"], fit_days=2, n_boot=200)
    >>> table["target"].tolist(), round(float(table["p_best"].sum()), 6)
    (['oracle', 'random'], 1.0)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from engage.analysis.intervals import Interval
from engage.analysis.resampling import percentile_interval, resample_counts
from engage.ope.evaluate import evaluate_target
from engage.ope.logdata import OPELog, ope_log
from engage.ope.reward_model import DEFAULT_FOLDS, CrossFitRewardModel
from engage.ope.targets import fit_target
from engage.system.errors import ConfigError
from engage.system.randomness import as_generator
from engage.world.scenario import Place

__all__ = ["compare_targets"]


def compare_targets(
    log: pd.DataFrame | OPELog,
    scenario: Place,
    targets: Sequence[str],
    fit_days: int,
    *,
    estimator: str = "dr",
    replicate: int | None = None,
    n_folds: int = DEFAULT_FOLDS,
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int = 0,
) -> pd.DataFrame:
    """Every target's estimate on one log, and the probability that it is the best.

    Args:
        log: One robot's trial log with propensities (or a multi-replicate log and
            ``replicate``).
        scenario: Its world.
        targets: Strategy labels (at least two).
        fit_days: ``D``.
        estimator: ``"ips"``, ``"snips"`` or ``"dr"``: the one the ranking uses.
        replicate: Which log of a multi-replicate file.
        n_folds: Folds of the reward model.
        n_boot: Joint day resamples.
        level: Interval coverage.
        seed: Seed of the resampling.

    Returns:
        One row per target, best estimate first: ``target``, ``value``, ``ci_low``,
        ``ci_high`` (its own interval, as :func:`~engage.ope.evaluate.evaluate`), ``p_best``
        (share of joint resamples in which it has the highest estimate), ``vs_logging`` (its
        estimate minus the logging policy's mean success on the evaluation days),
        ``vs_logging_low``, ``vs_logging_high`` (the joint interval of that difference), ``ess``
        and ``warnings``.

    Raises:
        ConfigError: Fewer than two targets, an unknown estimator, or a multi-replicate log
            without ``replicate``.
    """
    if len(targets) < 2:
        raise ConfigError(f"targets = {list(targets)!r}: compare at least two strategies")
    if estimator not in ("ips", "snips", "dr"):
        raise ConfigError(f"estimator = {estimator!r}: must be ips, snips or dr")
    data = log if isinstance(log, OPELog) else ope_log(log, scenario)
    if replicate is None:
        if data.replicates.size > 1:
            raise ConfigError(f"replicate: the log holds {data.replicates.size} logs; choose one")
        replicate = int(data.replicates[0])
    data = data.rows(data.replicate == replicate)
    model = CrossFitRewardModel(data, scenario, fit_days, n_folds)
    evaluation = data.rows(data.day > fit_days)
    days, inverse = np.unique(evaluation.day, return_inverse=True)
    counts_per_day = np.bincount(inverse, minlength=days.size).astype(float)
    success_per_day = np.bincount(inverse, weights=evaluation.reward, minlength=days.size)
    counts = resample_counts(days.size, n_boot, as_generator(seed))
    logging_boot = (counts @ success_per_day) / (counts @ counts_per_day)
    logging_mean = float(success_per_day.sum() / counts_per_day.sum())
    rows: list[dict[str, Any]] = []
    boots = []
    for label in targets:
        frozen = fit_target(label, scenario, data, fit_days)
        [result] = evaluate_target(
            frozen, data, model, estimators=(estimator,), n_boot=n_boot, level=level, seed=seed
        )
        sums = result.day_sums  # per evaluation day, in the order of `days`
        assert sums is not None  # evaluate_target always sets them
        numerator = {"ips": sums.sum_wr, "snips": sums.sum_wr, "dr": sums.sum_dr}[estimator]
        assert numerator is not None  # with the reward model, sum_dr is set
        denominator = sums.sum_w if estimator == "snips" else sums.n.astype(float)
        with np.errstate(invalid="ignore", divide="ignore"):
            boot = (counts @ numerator) / (counts @ denominator)
        boots.append(boot)
        interval: Interval = result.estimates[estimator]
        rows.append(
            {
                "target": result.target,
                **interval.as_json(),
                "ess": result.ess,
                "warnings": "; ".join(result.warnings),
            }
        )
    boot = np.stack(boots)  # T x n_boot
    best = np.nanargmax(np.where(np.isfinite(boot), boot, -np.inf), axis=0)
    for i, row in enumerate(rows):
        row["p_best"] = float(np.mean(best == i))
        diff = boot[i] - logging_boot
        row["vs_logging"] = row["value"] - logging_mean
        row["vs_logging_low"], row["vs_logging_high"] = percentile_interval(
            diff, level, min_defined=0.0
        )
    table = pd.DataFrame(rows)
    order = ["target", "value", "ci_low", "ci_high", "p_best", "vs_logging", "vs_logging_low",
             "vs_logging_high", "ess", "warnings"]  # fmt: skip
    return table[order].sort_values("value", ascending=False, ignore_index=True)
