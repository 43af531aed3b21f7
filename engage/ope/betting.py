"""Betting confidence intervals for a target's value: valid in finite samples, whatever the weights.

The day bootstrap (:mod:`engage.ope.bootstrap`) rests on asymptotics: with heavy-tailed weights and
ten days it covers too rarely. This module gives an interval that does not. For every evaluation
trial ``i`` (day ``g``, weight ``w_i >= 0``, reward ``r_i`` in [0, 1]):

* ``X_i = w_i r_i >= 0``, and given the trials before and the trial's time ``t_i``, its expectation
  is ``V(t_i)``, the target's value at that time: the logging policy's law at the trial is fixed
  by the past and the target is frozen;
* ``Y_i = w_i (1 - r_i) >= 0``, with expectation ``s(t_i) - V(t_i) <= 1 - V(t_i)``, where
  ``s = E[w] <= 1`` is the share of the target the log supports (``s = 1`` for every target the
  log supports: the kernels integrate to 1 over the distances).

A gambler who doubts that the value is at least ``m`` stakes, on every trial of day ``g``, the
same fraction ``lambda_g(m) in [0, 1/m)`` of its wealth on ``X_i > m``, set from the days before
``g`` only. Its wealth

``K(m) = prod_g prod_{i in g} (1 + lambda_g(m) (X_i - m))``

has expectation at most 1 when ``V <= m``: given the day's arrival times, the factors' conditional
means multiply to ``prod_i (1 + lambda_g (V(t_i) - m))``; given their number ``n_g`` the times are
independent draws from ``lambda(t) / Lambda``, so that product's expectation is
``E (1 + lambda_g (V - m))^(n_g) <= 1``. By Ville's inequality ``P(K(m) >= 2/alpha) <= alpha/2``,
and ``L = inf {m : K(m) < 2/alpha}`` is a lower bound at level ``1 - alpha/2``. The same bound on
``Y`` gives ``V <= 1 - L_Y``. Neither needs the largest weight, and the upper bound stays valid
where the log misses part of the target (``s < 1``). With several robots, their trials of one day
share the day's bet; with Poisson arrivals at one rate the product's expectation is
``exp(Lambda lambda_g sum_r (V_r - m))``, at most 1 when the robots' average value is at most ``m``,
so the interval is one for that average.

This is the betting construction of Waudby-Smith & Ramdas (*Estimating means of bounded random
variables by betting*, JRSS B 2023; Sect. 5 for nonnegative values bounded on one side) with the
off-policy use of ``E[w] = 1`` of Karampatziakis, Mineiro & Ramdas (*Off-policy confidence
sequences*, ICML 2021). The bets are WSR's predictable plug-in for a fixed number of trials ``n``,

``lambda_g(m) = min( sqrt(2 log(2/alpha) / (n sigma2_g(m))), c/m )``, ``c = 1/2``,

with ``sigma2_g(m)`` the variance of the trials of the days before ``g`` around the running mean
(started from a mean ``m`` and a variance ``m``, one pseudo-trial).

Example:
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> day = np.repeat(np.arange(10), 80)
    >>> w = rng.exponential(1.0, 800)                  # E[w] = 1
    >>> r = (rng.random(800) < 0.3).astype(float)      # V = 0.3
    >>> iv = betting_interval(day, r, w)
    >>> bool(iv.low < 0.3 < iv.high), bool(iv.high - iv.low < 0.25)
    (True, True)
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from engage.analysis.intervals import LEVEL, Interval
from engage.system.errors import ConfigError
from engage.system.validation import check

__all__ = ["BET_CAP", "betting_interval", "betting_lower_bound", "wealth"]

#: The largest fraction ``c`` of ``1/m`` a bet may stake (Waudby-Smith & Ramdas's truncation):
#: no trial can take more than a share ``c`` of the wealth.
BET_CAP = 0.5
#: Candidate means scanned between 0 and the sample mean before the bound is refined by bisection.
GRID_POINTS = 128
#: Bisection steps that refine the bound between two candidates.
BISECTIONS = 30


def _round_starts(rounds: NDArray[np.int64]) -> NDArray[np.int64]:
    """For each value, the index of the first value of its round (rounds sorted)."""
    first = np.r_[True, rounds[1:] != rounds[:-1]]
    return np.maximum.accumulate(np.where(first, np.arange(rounds.size), 0))


def _log_wealth(
    x: NDArray[np.float64], start: NDArray[np.int64], m: NDArray[np.float64], alpha: float
) -> NDArray[np.float64]:
    """``log K(m)`` for candidates ``m`` (``M``): the bets of the module docstring."""
    cum_x = np.r_[0.0, np.cumsum(x)]  # cum_x[s]: the sum of the first s values
    before = start.astype(np.float64)
    mean_before = (m[:, None] + cum_x[start][None, :]) / (before + 1.0)  # M x N
    dev = (x[None, :] - mean_before) ** 2
    cum_dev = np.concatenate([np.zeros((m.size, 1)), np.cumsum(dev, axis=1)], axis=1)
    sigma2 = (m[:, None] + cum_dev[:, start]) / (before + 1.0)
    sigma2 = np.maximum(sigma2, 1e-24)
    plug_in = np.sqrt(2.0 * math.log(2.0 / alpha) / (x.size * sigma2))
    lam = np.minimum(plug_in, BET_CAP / np.maximum(m[:, None], 1e-300))
    return np.sum(np.log1p(lam * (x[None, :] - m[:, None])), axis=1)


def _sorted(x: ArrayLike, rounds: ArrayLike | None) -> tuple[NDArray, NDArray[np.int64]]:
    values = np.asarray(x, dtype=np.float64).reshape(-1)
    if rounds is None:
        return values, np.arange(values.size)
    labels = np.asarray(rounds).reshape(-1)
    if labels.size != values.size:
        raise ConfigError(f"rounds: {labels.size} labels for {values.size} values; give one each")
    order = np.argsort(labels, kind="stable")
    _, index = np.unique(labels[order], return_inverse=True)
    return values[order], _round_starts(index.reshape(-1).astype(np.int64))


def wealth(
    x: ArrayLike, m: ArrayLike, alpha: float = 0.05, rounds: ArrayLike | None = None
) -> NDArray[np.float64]:
    """``K(m)``: the gambler's wealth after the values ``x`` for each candidate mean ``m``.

    ``rounds`` (one label per value) groups values that share a bet: a value's bet depends on
    the values of earlier rounds only. By default each value is its own round, in order.

    Example:
        >>> [round(float(k), 3) for k in wealth([1.0, 1.0], [0.5, 1.0])]
        [2.25, 1.0]
    """
    values, start = _sorted(x, rounds)
    m = np.atleast_1d(np.asarray(m, dtype=float))
    return np.exp(_log_wealth(values, start, m, alpha))


def betting_lower_bound(
    x: ArrayLike, alpha: float = 0.05, rounds: ArrayLike | None = None
) -> float:
    """``inf {m >= 0 : K(m) < 2/alpha}``: a lower bound on the mean at level ``1 - alpha/2``.

    ``x`` are nonnegative values whose conditional means (given the rounds before) are at least
    the mean bounded, on average over a round (module docstring). The first candidate of a grid
    from 0 to the sample mean that is not rejected is refined by bisection with the one before
    it. NaN without values.

    Raises:
        ConfigError: A value is negative or not finite.

    Example:
        >>> round(betting_lower_bound(np.full(400, 0.5)), 3)
        0.491
    """
    values, start = _sorted(x, rounds)
    if values.size == 0:
        return float("nan")
    if not np.all(np.isfinite(values)) or np.any(values < 0):
        raise ConfigError("x: the betting bound needs finite nonnegative values")
    top = float(values.mean())
    if top <= 0:
        return 0.0
    threshold = math.log(2.0 / alpha)
    grid = np.linspace(0.0, top, GRID_POINTS + 1)[1:]
    rejected = _log_wealth(values, start, grid, alpha) >= threshold
    if rejected.all():  # every candidate below the mean is ruled out
        return top
    first = int(np.argmin(rejected))
    low, high = (0.0 if first == 0 else float(grid[first - 1])), float(grid[first])
    for _ in range(BISECTIONS):
        mid = 0.5 * (low + high)
        if _log_wealth(values, start, np.array([mid]), alpha)[0] >= threshold:
            low = mid
        else:
            high = mid
    return low


def betting_interval(
    day: ArrayLike,
    reward: ArrayLike,
    weight: ArrayLike,
    level: float = 0.95,
) -> Interval:
    """The betting interval of a target's value from the evaluation trials.

    Its ``mean`` is the IPS estimate ``sum w r / n``; ``low`` and ``high`` are the bounds of the
    module docstring (each at level ``1 - alpha/2``), clipped to [0, 1]; ``n`` is the number of
    days.

    Args:
        day: ``n`` day labels: the trials of one day (of every robot, for a pooled interval)
            share a bet, set from the earlier days.
        reward: ``n`` rewards in [0, 1].
        weight: ``n`` importance weights ``>= 0``.
        level: The two-sided level ``1 - alpha``.

    Raises:
        ConfigError: Arrays of different lengths, a reward outside [0, 1], a negative or
            non-finite weight, or a level outside (0, 1).

    Example:
        >>> iv = betting_interval([1] * 10 + [2] * 10, [1.0, 0.0] * 10, [1.0] * 20)
        >>> iv.mean, 0.0 <= iv.low < 0.5 < iv.high <= 1.0
        (0.5, True)
    """
    level = check("level", level, LEVEL)
    r = np.asarray(reward, dtype=np.float64).reshape(-1)
    w = np.asarray(weight, dtype=np.float64).reshape(-1)
    labels = np.asarray(day).reshape(-1)
    if not (r.size == w.size == labels.size):
        raise ConfigError(
            f"day, reward, weight: {labels.size}, {r.size}, {w.size} values; give one per trial"
        )
    if r.size and (not np.all(np.isfinite(r)) or r.min() < 0 or r.max() > 1):
        raise ConfigError("reward: the betting interval needs rewards in [0, 1]")
    if w.size and (not np.all(np.isfinite(w)) or w.min() < 0):
        raise ConfigError("weight: the betting interval needs finite weights >= 0")
    n_days = int(np.unique(labels).size)
    if not r.size:
        return Interval(float("nan"), float("nan"), float("nan"), 0, level)
    alpha = 1.0 - level
    low = betting_lower_bound(w * r, alpha, labels)
    # rewards <= 1 make w (1 - r) >= 0; its mean is s - V with s = E[w] <= 1, so V <= 1 - bound
    high = 1.0 - betting_lower_bound(w * (1.0 - r), alpha, labels)
    return Interval(float(np.mean(w * r)), max(low, 0.0), min(high, 1.0), n_days, level)
