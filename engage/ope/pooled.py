"""One estimate over many robots: would a strategy have done better across the whole fleet of logs?

A study asks "would UCB have done better across our 40 robots?", not "on robot 17". Use
:func:`pool` on the per-robot evaluations of one target (:func:`~engage.ope.evaluate.evaluate`
over every replicate of a log: a fixed target such as ``random`` or ``oracle`` is the same for
every robot; a learning target is fitted on each robot's own first ``D`` days). The estimand is
the average over the robots of each one's value,

``V_bar = (1/R) sum_r V_r``,

and its estimate the average of the robots' estimates. Its intervals:

* *bootstrap* -- each robot's days are resampled on their own (a stratified day bootstrap: the
  robots are the ones there are, their days a sample), the robots' resampled estimates averaged,
  and the percentiles taken with Hesterberg's expansion for the total number of robot-days;
* *betting* -- :func:`~engage.ope.betting.betting_interval` over every robot's trials, the trials
  of one day of all robots sharing that day's bet: an interval for ``V_bar`` in finite samples
  (the module :mod:`engage.ope.betting` says why the average is what it bounds).

The diagnostics are the pooled weights' (effective sample size and its share, Pareto k, the mean
weight) and every robot's own warnings, counted.

Example:
    >>> from engage.world.scenario_file import load_scenario
    >>> from engage.runs.simulation import SimulationConfig, simulate
    >>> from engage.strategies import RandomStrategy
    >>> from engage.ope import evaluate
    >>> world = load_scenario("paper")
    >>> log = simulate(world, RandomStrategy(), SimulationConfig(n_days=4, n_replicates=3, seed=3))
    >>> each = evaluate(log, world, "random", fit_days=2, n_boot=200, estimators=("ips",))
    >>> fleet = pool(each, n_boot=200)
    >>> fleet.replicate, fleet.n_trials == sum(e.n_trials for e in each)
    (-1, True)
    >>> robots = np.mean([e.estimates["ips"].mean for e in each])
    >>> bool(abs(fleet.estimates["ips"].mean - robots) < 1e-12)
    True
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

import numpy as np

from engage.analysis.intervals import Interval
from engage.analysis.resampling import expanded_tail, percentile_interval, resample_counts
from engage.ope.betting import betting_interval
from engage.ope.bootstrap import resampled_estimates
from engage.ope.estimators import effective_sample_size, pareto_k
from engage.ope.evaluate import INTERVAL_METHODS, Evaluation, warning_kind, weight_warnings
from engage.system.errors import ConfigError
from engage.system.randomness import as_generator
from engage.system.validation import Integer, OneOf, check

__all__ = ["POOLED", "pool"]

#: The replicate id of a pooled evaluation (it is every replicate's).
POOLED = -1


def pool(
    evaluations: Sequence[Evaluation],
    *,
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int | np.random.Generator = 0,
    interval: str = "auto",
) -> Evaluation:
    """The robots' evaluations of one target, pooled into one estimate with one interval.

    Args:
        evaluations: One :class:`~engage.ope.evaluate.Evaluation` per robot (replicate), all of
            the same target and ``D``, as :func:`~engage.ope.evaluate.evaluate` returns them.
        n_boot: Bootstrap resamples.
        level: Interval coverage.
        seed: Seed or generator of the resampling.
        interval: ``"auto"`` (the bootstrap unless a warning is raised, then the betting
            interval), ``"bootstrap"`` or ``"betting"``.

    Returns:
        An :class:`~engage.ope.evaluate.Evaluation` with ``replicate = -1``: its counts are the
        robots' totals, its ``n_days`` the robot-days, its warnings the pooled weights' and a
        count of the robots' own.

    Raises:
        ConfigError: No evaluations, evaluations of different targets or ``D``, or evaluations
            without their day sums and trials.
    """
    check("interval", interval, OneOf(*INTERVAL_METHODS))
    n_boot = check("n_boot", n_boot, Integer(1))
    if not evaluations:
        raise ConfigError("evaluations: none to pool; evaluate the target on a log first")
    first = evaluations[0]
    for e in evaluations:
        if (e.target, e.fit_days) != (first.target, first.fit_days):
            raise ConfigError(
                f"evaluations: {e.target!r} (D = {e.fit_days}) beside {first.target!r} (D = "
                f"{first.fit_days}); pool the evaluations of one target and one D"
            )
        if e.day_sums is None or e.trials is None:
            raise ConfigError(
                f"evaluations: replicate {e.replicate} has no day sums or trials; pool what "
                "engage.ope.evaluate returned"
            )
    names = tuple(first.estimates)
    rng = as_generator(seed)
    total_days = sum(e.day_sums.n_days for e in evaluations if e.day_sums is not None)
    tail = expanded_tail(level, total_days) if total_days > 1 else None
    draws = {name: np.zeros(n_boot) for name in names}
    for e in evaluations:
        assert e.day_sums is not None
        counts = resample_counts(e.day_sums.n_days, n_boot, rng)
        for name in names:
            draws[name] += resampled_estimates(e.day_sums, counts, name) / len(evaluations)
    boot = {}
    for name in names:
        low, high = percentile_interval(draws[name], level, tail)
        value = float(np.mean([e.estimates[name].mean for e in evaluations]))
        boot[name] = Interval(value, low, high, len(evaluations), level)
    day = np.concatenate([e.trials[0] for e in evaluations if e.trials is not None])
    reward = np.concatenate([e.trials[1] for e in evaluations if e.trials is not None])
    weight = np.concatenate([e.trials[2] for e in evaluations if e.trials is not None])
    bet = betting_interval(day, reward, weight, level)
    ones = np.zeros(n_boot)
    for e in evaluations:
        assert e.day_sums is not None
        counts = resample_counts(e.day_sums.n_days, n_boot, rng)
        ones += (counts @ e.day_sums.sum_w) / (counts @ e.day_sums.n) / len(evaluations)
    mean_weight = Interval(
        float(np.mean([e.mean_weight.mean for e in evaluations])),
        *percentile_interval(ones, level, tail),
        len(evaluations),
        level,
    )
    ess = effective_sample_size(weight)
    k = pareto_k(weight)
    warn = weight_warnings(ess, weight.size, k)
    if not mean_weight.contains(1.0):
        warn.append(
            f"the robots' mean importance weight is {mean_weight.format('.2f', undefined=True)}, "
            "not 1 as it is in expectation: the logs have seen too little of what the target does"
        )
    robots = Counter(warning_kind(w) for e in evaluations for w in set(e.warnings))
    warn += [f"{n} of {len(evaluations)} robots warned: {kind}" for kind, n in robots.items()]
    method = ("betting" if warn else "bootstrap") if interval == "auto" else interval
    chosen = (
        boot
        if method == "bootstrap"
        else {k_: Interval(v.mean, bet.low, bet.high, v.n, level) for k_, v in boot.items()}
    )
    return Evaluation(
        target=first.target,
        replicate=POOLED,
        fit_days=first.fit_days,
        n_trials=int(weight.size),
        n_days=total_days,
        ess=float(ess),
        max_weight=float(weight.max(initial=0.0)),
        zero_share=float(np.mean(weight == 0)) if weight.size else float("nan"),
        mean_weight=mean_weight,
        pareto_k=k,
        bandwidth=(
            float(np.mean([e.bandwidth for e in evaluations if e.bandwidth is not None]))
            if first.bandwidth is not None
            else None
        ),
        kernel=first.kernel,
        estimates=chosen,
        warnings=tuple(warn),
        interval=method,
        bootstrap=boot,
        betting=bet,
    )
