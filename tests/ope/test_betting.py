"""engage.ope.betting: the finite-sample interval holds where the bootstrap's asymptotics do not."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engage.ope.betting import BET_CAP, betting_interval, betting_lower_bound, wealth
from engage.ope.bootstrap import day_bootstrap
from engage.system.errors import ConfigError


def _wealth_by_loop(x, m, alpha, rounds):
    """The gambler's wealth trial by trial, bets set at each round's start (independent code)."""
    log_k, seen, dev_sum = 0.0, [], 0.0
    means_before = []
    i = 0
    while i < len(x):
        j = i
        while j < len(x) and rounds[j] == rounds[i]:
            j += 1
        count = len(seen)
        mean_before = (m + sum(seen)) / (count + 1)
        sigma2 = max((m + dev_sum) / (count + 1), 1e-24)
        lam = min(math.sqrt(2 * math.log(2 / alpha) / (len(x) * sigma2)), BET_CAP / m)
        for v in x[i:j]:
            log_k += math.log1p(lam * (v - m))
            dev_sum += (v - mean_before) ** 2
            means_before.append(mean_before)
        seen.extend(x[i:j])
        i = j
    return math.exp(log_k)


@pytest.mark.parametrize("rounds", [None, "days"])
def test_the_wealth_matches_a_plain_loop(rounds):
    rng = np.random.default_rng(4)
    x = rng.exponential(0.3, 60)
    labels = np.repeat(np.arange(6), 10) if rounds else np.arange(60)
    for m in (0.1, 0.25, 0.4):
        fast = wealth(x, [m], 0.05, labels if rounds else None)[0]
        assert fast == pytest.approx(_wealth_by_loop(list(x), m, 0.05, list(labels)), rel=1e-10)


def test_the_bound_is_where_the_wealth_crosses_the_threshold():
    rng = np.random.default_rng(5)
    x = rng.exponential(0.3, 400)
    low = betting_lower_bound(x, 0.05)
    threshold = 2 / 0.05
    assert 0 < low < x.mean()
    assert wealth(x, [low * (1 - 1e-6)], 0.05)[0] >= threshold * (1 - 1e-6)
    assert wealth(x, [low * 1.001], 0.05)[0] < threshold


def _adaptive_day(rng, n, v_of_t, logger_state):
    """A day of an adaptive two-action logger with a time-varying value (ordered arrival times).

    Action 1 succeeds with ``v_of_t(t)``, action 0 never; the target always takes action 1, so
    its value is ``E v(t)``. The logger's probability of action 1 moves with its successes.
    """
    times = np.sort(rng.random(n))
    w, r = np.zeros(n), np.zeros(n)
    for i, t in enumerate(times):
        p1 = logger_state["p1"]
        took = rng.random() < p1
        success = took and rng.random() < v_of_t(t)
        w[i] = 1.0 / p1 if took else 0.0
        r[i] = float(success)
        logger_state["p1"] = float(np.clip(p1 + (0.02 if success else -0.01), 0.05, 0.95))
    return w, r


def test_coverage_at_least_nominal_with_an_adaptive_logger_and_a_value_that_varies():
    rng = np.random.default_rng(6)
    v_of_t = lambda t: 0.05 + 0.5 * np.exp(-(((t - 0.3) / 0.1) ** 2))  # noqa: E731
    grid = np.linspace(0, 1, 20001)
    truth = float(np.mean(v_of_t(grid)))
    covered, widths = 0, []
    reps = 200
    for _ in range(reps):
        state = {"p1": 0.5}
        days = [_adaptive_day(rng, int(rng.poisson(40)), v_of_t, state) for _ in range(10)]
        day = np.concatenate([np.full(len(w), g) for g, (w, _) in enumerate(days)])
        w = np.concatenate([w for w, _ in days])
        r = np.concatenate([r for _, r in days])
        iv = betting_interval(day, r, w)
        covered += iv.low <= truth <= iv.high
        widths.append(iv.high - iv.low)
    assert covered / reps >= 0.95
    assert np.mean(widths) < 0.6  # informative: far narrower than [0, 1]


def test_heavy_weights_the_bootstrap_undercovers_and_betting_does_not():
    """Weights of 100 with probability 1/100 (ESS a few percent): the day bootstrap fails."""
    rng = np.random.default_rng(7)
    value, reps, bet, boot = 0.3, 300, 0, 0
    for _ in range(reps):
        day = np.repeat(np.arange(10), 80)
        w = (rng.random(800) < 0.01) * 100.0
        r = (rng.random(800) < value).astype(float)
        iv = betting_interval(day, r, w)
        bet += iv.low <= value <= iv.high
        b = day_bootstrap(day, r, w, estimators=("ips",), n_boot=300, seed=rng)["ips"]
        boot += b.low <= value <= b.high
    assert bet / reps >= 0.95
    assert boot / reps < 0.9


def test_the_upper_bound_holds_where_the_log_misses_part_of_the_target():
    """The target takes an action the logger never does half the time: E[w] = 1/2 < 1."""
    rng = np.random.default_rng(8)
    reps, covered = 200, 0
    truth = 0.5 * 0.4 + 0.5 * 0.9  # 0.4 where logged, 0.9 where the log never went
    for _ in range(reps):
        day = np.repeat(np.arange(10), 60)
        w = np.full(600, 0.5)  # pi(a) / mu(a) for the logged action only
        r = (rng.random(600) < 0.4).astype(float)
        iv = betting_interval(day, r, w)
        covered += iv.low <= truth <= iv.high
    assert covered / reps >= 0.95


def test_pooled_rounds_bound_the_average_of_different_values():
    rng = np.random.default_rng(9)
    values = np.array([0.1, 0.3, 0.5, 0.7])
    reps, covered = 150, 0
    for _ in range(reps):
        days, rewards, weights = [], [], []
        for v in values:
            day = np.repeat(np.arange(8), rng.poisson(30, 8))
            days.append(day)
            rewards.append((rng.random(day.size) < v).astype(float))
            weights.append(rng.exponential(1.0, day.size))
        iv = betting_interval(
            np.concatenate(days), np.concatenate(rewards), np.concatenate(weights)
        )
        covered += iv.low <= values.mean() <= iv.high
    assert covered / reps >= 0.95


def test_edges_and_refusals():
    assert math.isnan(betting_lower_bound([]))
    assert betting_lower_bound([0.0, 0.0]) == 0.0
    iv = betting_interval([], [], [])
    assert math.isnan(iv.low) and math.isnan(iv.mean)
    iv = betting_interval([1, 1, 2], [1.0, 1.0, 1.0], [1.0, 1.0, 1.0])
    assert iv.high == 1.0 and 0 <= iv.low < 1 and iv.n == 2
    with pytest.raises(ConfigError, match="nonnegative"):
        betting_lower_bound([1.0, -0.5])
    with pytest.raises(ConfigError, match="rewards in"):
        betting_interval([1, 1], [0.5, 2.0], [1.0, 1.0])
    with pytest.raises(ConfigError, match="weights >= 0"):
        betting_interval([1, 1], [0.5, 1.0], [1.0, -1.0])
    with pytest.raises(ConfigError, match="one per trial"):
        betting_interval([1], [0.5, 1.0], [1.0, 1.0])
    with pytest.raises(ConfigError, match="level"):
        betting_interval([1], [0.5], [1.0], level=1.5)
