"""engage.ope.bootstrap: day sums, the day (cluster) bootstrap, and why it resamples days."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from engage.analysis.intervals import Interval
from engage.ope.bootstrap import (
    BootstrapWarning,
    DaySums,
    day_bootstrap,
    day_bootstrap_from_sums,
    day_sums,
)
from engage.ope.estimators import doubly_robust, ips, snips
from engage.system.errors import ConfigError

TRUE_MEAN = 0.4  # E p_d for p_d ~ Beta(0.6, 0.9)


def _days(rng: np.random.Generator, n_days: int = 30, per_day: int = 20):
    """A log of ``n_days`` i.i.d. days whose trials share the day's success probability.

    Each day draws its own ``p_d ~ Beta(0.6, 0.9)`` (mean 0.4, sd 0.33): a strong within-day
    correlation. Weights ``U(0.5, 1.5)`` (mean 1) and a reward model ``U(0.2, 0.6)`` are drawn
    independently of the rewards, so IPS, SNIPS and DR all estimate ``E r = 0.4``.
    """
    p = rng.beta(0.6, 0.9, size=n_days)
    day = np.repeat(np.arange(n_days), per_day)
    reward = (rng.uniform(size=day.size) < p[day]).astype(float)
    weight = rng.uniform(0.5, 1.5, size=day.size)
    q = rng.uniform(0.2, 0.6, size=day.size)
    return day, reward, weight, q


def test_day_sums_by_hand():
    # day 1: trials 1, 3; day 5: trial 0; day 7: trials 2, 4.
    day = [5, 1, 7, 1, 7]
    reward = [1.0, 0.0, 1.0, 1.0, 0.0]
    weight = [2.0, 1.0, 0.5, 3.0, 1.0]
    q_logged = [0.5, 0.5, 0.2, 0.4, 0.1]
    q_target = [0.3, 0.6, 0.6, 0.2, 0.3]
    s = day_sums(day, reward, weight, q_logged, q_target)
    assert s.days.tolist() == [1, 5, 7] and s.n_days == 3
    assert s.n.tolist() == [2, 1, 2]
    np.testing.assert_allclose(s.sum_w, [4.0, 2.0, 1.5], rtol=1e-15)
    np.testing.assert_allclose(s.sum_wr, [3.0, 2.0, 0.5], rtol=1e-15)
    # dr terms q_target + w (r - q_logged):
    #   t0 0.3 + 2 (0.5) = 1.3; t1 0.6 + 1 (-0.5) = 0.1; t2 0.6 + 0.5 (0.8) = 1.0;
    #   t3 0.2 + 3 (0.6) = 2.0; t4 0.3 + 1 (-0.1) = 0.2
    np.testing.assert_allclose(s.sum_dr, [0.1 + 2.0, 1.3, 1.0 + 0.2], rtol=1e-14)
    assert day_sums(day, reward, weight).sum_dr is None


def test_point_estimates_are_the_estimators_on_all_trials():
    day, r, w, q = _days(np.random.default_rng(7))
    out = day_bootstrap(day, r, w, q, q, n_boot=200)
    assert list(out) == ["ips", "snips", "dr", "cdr"]
    assert out["ips"].mean == pytest.approx(ips(r, w), rel=1e-12)
    assert out["snips"].mean == pytest.approx(snips(r, w), rel=1e-12)
    assert out["dr"].mean == pytest.approx(doubly_robust(r, w, q, q), rel=1e-12)
    for iv in out.values():
        assert iv.low < iv.mean < iv.high and iv.level == 0.95
        assert iv.as_json() == {"value": iv.mean, "ci_low": iv.low, "ci_high": iv.high}


def test_a_resample_is_a_ratio_of_count_weighted_day_sums():
    """``c . sum_wr / c . n`` etc. are the estimators on the resampled days' trials, stacked."""
    day, r, w, q = _days(np.random.default_rng(8), n_days=6, per_day=5)
    s = day_sums(day, r, w, q, q)
    drawn = np.array([0, 0, 3, 5, 5, 5])  # a resample of six days, with repeats
    counts = np.bincount(drawn, minlength=6).astype(float)
    trials = np.concatenate([np.flatnonzero(day == s.days[i]) for i in drawn])
    rr, ww, qq = r[trials], w[trials], q[trials]
    assert counts @ s.sum_wr / (counts @ s.n) == pytest.approx(ips(rr, ww), rel=1e-12)
    assert counts @ s.sum_wr / (counts @ s.sum_w) == pytest.approx(snips(rr, ww), rel=1e-12)
    assert counts @ s.sum_dr / (counts @ s.n) == pytest.approx(
        doubly_robust(rr, ww, qq, qq), rel=1e-12
    )


def test_sums_kept_per_day_as_the_log_grows_give_the_same_intervals():
    day, r, w, q = _days(np.random.default_rng(16), n_days=12, per_day=6)
    early, late = day < 5, day >= 5
    a = day_sums(day[early], r[early], w[early], q[early], q[early])
    b = day_sums(day[late], r[late], w[late], q[late], q[late])
    grown = DaySums(
        *(np.concatenate([getattr(a, f), getattr(b, f)]) for f in ("days", "n", "sum_w")),
        sum_wr=np.concatenate([a.sum_wr, b.sum_wr]),
        sum_dr=np.concatenate([a.sum_dr, b.sum_dr]),
    )
    from_sums = day_bootstrap_from_sums(grown, n_boot=400, seed=5)
    assert from_sums == day_bootstrap(day, r, w, q, q, n_boot=400, seed=5)


def test_same_seed_same_intervals_and_another_seed_others():
    day, r, w, q = _days(np.random.default_rng(9))
    a = day_bootstrap(day, r, w, q, q, n_boot=300, seed=11)
    b = day_bootstrap(day, r, w, q, q, n_boot=300, seed=11)
    c = day_bootstrap(day, r, w, q, q, n_boot=300, seed=12)
    assert a == b
    assert a["ips"] != c["ips"]
    g = day_bootstrap(day, r, w, q, q, n_boot=300, seed=np.random.default_rng(11))
    assert g == a  # a seed and a generator seeded alike draw the same resamples


def test_the_order_of_trials_does_not_matter():
    day, r, w, q = _days(np.random.default_rng(10))
    p = np.random.default_rng(0).permutation(day.size)
    a = day_bootstrap(day, r, w, q, q, n_boot=300, seed=3)
    b = day_bootstrap(day[p], r[p], w[p], q[p], q[p], n_boot=300, seed=3)
    for name in a:
        np.testing.assert_allclose(
            [b[name].mean, b[name].low, b[name].high],
            [a[name].mean, a[name].low, a[name].high],
            rtol=1e-12,
        )


def test_day_labels_may_be_strings_or_dates():
    day, r, w, _ = _days(np.random.default_rng(12), n_days=5, per_day=4)
    as_int = day_bootstrap(day, r, w, estimators=("ips",), n_boot=100)
    as_str = day_bootstrap(day.astype(str), r, w, estimators=("ips",), n_boot=100)
    dates = np.datetime64("2026-01-01") + day.astype("timedelta64[D]")
    as_date = day_bootstrap(dates, r, w, estimators=("ips",), n_boot=100)
    assert as_int == as_str == as_date


def test_identical_days_give_a_zero_width_interval():
    day = np.repeat(np.arange(8), 3)
    r = np.tile([1.0, 0.0, 1.0], 8)
    w = np.tile([0.5, 1.0, 2.0], 8)
    out = day_bootstrap(day, r, w, estimators=("ips", "snips"), n_boot=100)
    for iv in out.values():
        assert iv.low == pytest.approx(iv.mean, rel=1e-12)
        assert iv.high == pytest.approx(iv.mean, rel=1e-12)


def test_a_higher_level_gives_a_wider_interval():
    day, r, w, _ = _days(np.random.default_rng(13))
    narrow = day_bootstrap(day, r, w, estimators=("snips",), n_boot=500, level=0.5)["snips"]
    wide = day_bootstrap(day, r, w, estimators=("snips",), n_boot=500, level=0.99)["snips"]
    assert wide.low < narrow.low < narrow.high < wide.high
    assert narrow.level == 0.5 and wide.level == 0.99


def test_one_day_cannot_give_an_interval():
    with pytest.warns(BootstrapWarning, match="1 day cannot give an interval"):
        out = day_bootstrap([4, 4, 4], [1.0, 0.0, 1.0], [1.0, 2.0, 1.0], estimators=["ips"])
    assert out["ips"].mean == pytest.approx(2 / 3, rel=1e-12)  # (1 + 0 + 1) / 3
    assert math.isnan(out["ips"].low) and math.isnan(out["ips"].high)
    with pytest.warns(BootstrapWarning, match="0 days cannot give an interval"):
        empty = day_bootstrap([], [], [], estimators=["ips", "snips"])
    assert all(math.isnan(v) for iv in empty.values() for v in iv.as_json().values())


def test_no_weight_anywhere_leaves_snips_undefined():
    day = np.repeat(np.arange(5), 2)
    with pytest.warns(BootstrapWarning, match="leave snips undefined"):
        out = day_bootstrap(day, np.ones(10), np.zeros(10), estimators=("ips", "snips"))
    assert out["ips"] == Interval(0.0, 0.0, 0.0, level=0.95)
    assert math.isnan(out["snips"].mean) and math.isnan(out["snips"].low)


def test_no_warning_with_several_days():
    day, r, w, q = _days(np.random.default_rng(14), n_days=3, per_day=2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        day_bootstrap(day, r, w, q, q, n_boot=50)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"estimators": ("dr",)}, r"estimators: 'dr' needs the reward model"),
        ({}, r"estimators: 'dr' needs the reward model; give q_logged and q_target"),
        ({"estimators": ("ips", "mean")}, r"estimators: 'mean' is not an estimator"),
        ({"estimators": ()}, r"estimators: is empty"),
        ({"estimators": ("ips",), "n_boot": 0}, r"n_boot = 0: must be an integer >= 1"),
        ({"estimators": ("ips",), "n_boot": 10.5}, r"n_boot = 10.5: must be an integer"),
        ({"estimators": ("ips",), "level": 1.0}, r"level = 1.0: must be a number in \(0, 1\)"),
        ({"estimators": ("ips",), "level": 0}, r"level = 0: must be a number in \(0, 1\)"),
    ],
)
def test_bad_options_raise_config_errors(kwargs, match):
    day, r, w, _ = _days(np.random.default_rng(15), n_days=4, per_day=2)
    with pytest.raises(ConfigError, match=match):
        day_bootstrap(day, r, w, **kwargs)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: day_sums([1, 1], [1.0, 0.0, 1.0], [1.0] * 3), r"day: has 2 values, reward has 3"),
        (lambda: day_sums([[1, 1]], [1.0, 0.0], [1.0] * 2), r"day: has shape \(1, 2\)"),
        (
            lambda: day_sums([1.0, np.nan], [1.0, 0.0], [1.0] * 2),
            r"day: a non-finite label at index 1",
        ),
        (
            lambda: day_sums(np.array([1, "a"], dtype=object), [1.0, 0.0], [1.0] * 2),
            r"day: labels cannot be sorted",
        ),
        (lambda: day_sums([1, 2], [1.0, 0.0], [1.0, -1.0]), r"weight: 1 negative value"),
        (
            lambda: day_sums([1, 2], [1.0, 0.0], [1.0, 1.0], q_logged=[0.5, 0.5]),
            r"q_logged: given without q_target",
        ),
        (
            lambda: DaySums(np.arange(3), np.ones(3, int), np.ones(2), np.ones(3)),
            r"sum_w: has shape \(2,\), days \(3,\)",
        ),
    ],
)
def test_bad_arrays_raise_config_errors(call, match):
    with pytest.raises(ConfigError, match=match):
        call()


# --- the reason for this module: coverage with dependent days ---

N_SETS = 400  # simulated logs; the coverage's binomial sd is ~0.012 at 0.94


def test_day_bootstrap_covers_the_true_mean_at_about_the_nominal_rate():
    covered = dict.fromkeys(("ips", "snips", "dr", "cdr"), 0)
    for k in range(N_SETS):
        day, r, w, q = _days(np.random.default_rng(1000 + k))
        out = day_bootstrap(day, r, w, q, q, n_boot=500, seed=k)
        for name, iv in out.items():
            covered[name] += iv.low <= TRUE_MEAN <= iv.high
    for name, hits in covered.items():
        # A percentile interval from 30 clusters covers a little under 95%.
        assert 0.90 <= hits / N_SETS <= 0.99, (name, hits / N_SETS)


def test_a_trial_level_bootstrap_covers_far_less():
    """Resampling trials as if independent (Open Bandit Pipeline's bootstrap) is too narrow."""
    covered_days = covered_trials = 0
    for k in range(N_SETS):
        rng = np.random.default_rng(1000 + k)
        day, r, w, _ = _days(rng)
        wr = w * r
        picks = rng.integers(0, wr.size, size=(200, wr.size))
        low, high = np.percentile(wr[picks].mean(axis=1), [2.5, 97.5])
        covered_trials += low <= TRUE_MEAN <= high
        iv = day_bootstrap(day, r, w, estimators=("ips",), n_boot=200, seed=k)["ips"]
        covered_days += iv.low <= TRUE_MEAN <= iv.high
    assert covered_trials / N_SETS < 0.75
    assert covered_days / N_SETS - covered_trials / N_SETS > 0.25


def _cdr_by_hand(day, reward, weight, q_logged, q_target):
    """The control-variate DR from day totals, by least squares on the day residuals."""
    days = np.unique(day)
    a = np.array([np.sum((weight * reward)[day == g]) for g in days])
    b = np.array([np.sum((weight * q_logged - q_target)[day == g]) for g in days])
    n = np.array([np.sum(day == g) for g in days], dtype=float)
    a_bar, b_bar = a.sum() / n.sum(), b.sum() / n.sum()
    e, f = a - a_bar * n, b - b_bar * n
    beta = float(np.clip(np.linalg.lstsq(f[:, None], e, rcond=None)[0][0], 0, 1))
    return a_bar - beta * b_bar, beta


def test_cdr_is_the_least_squares_control_variate():
    from engage.ope.bootstrap import cdr_from_sums

    rng = np.random.default_rng(3)
    day, reward, weight, _ = _days(rng)
    q_good = np.clip(reward * 0.6 + 0.2 + rng.normal(0, 0.05, reward.size), 0, 1)
    for q in (q_good, rng.uniform(0, 1, reward.size)):
        q_target = q * rng.uniform(0.8, 1.2, q.size)
        sums = day_sums(day, reward, weight, q, q_target)
        value, beta = cdr_from_sums(np.ones((1, sums.n_days)), sums)
        expected, expected_beta = _cdr_by_hand(day, reward, weight, q, q_target)
        assert value[0] == pytest.approx(expected, rel=1e-12)
        assert beta[0] == pytest.approx(expected_beta, abs=1e-12)
    out = day_bootstrap(day, reward, weight, q, q_target, n_boot=200)
    assert list(out) == ["ips", "snips", "dr", "cdr"]
    assert out["cdr"].low <= out["cdr"].mean <= out["cdr"].high


def test_cdr_does_not_lose_to_ips_when_the_reward_model_misleads():
    """A reward model that predicts failure where trials succeed makes DR worse than IPS; the
    fitted coefficient (clipped at 0) does not."""
    rng = np.random.default_rng(4)
    errors = {"ips": [], "dr": [], "cdr": []}
    for _ in range(300):
        day = np.repeat(np.arange(15), 20)
        reward = (rng.random(day.size) < TRUE_MEAN).astype(float)
        weight = rng.exponential(1.0, reward.size)
        q = np.clip(1.0 - reward + rng.normal(0, 0.1, reward.size), 0, 1)
        # q_target: the model's own expectation under the target (its mean at the logged times)
        out = day_bootstrap(day, reward, weight, q, np.full(q.size, 1 - TRUE_MEAN), n_boot=1)
        for name in errors:
            errors[name].append(out[name].mean - TRUE_MEAN)
    mse = {k: float(np.mean(np.square(v))) for k, v in errors.items()}
    assert mse["dr"] > 1.2 * mse["ips"]
    assert mse["cdr"] < 1.05 * mse["ips"]


def test_cdr_needs_the_reward_model():
    sums = day_sums([1, 2], [1.0, 0.0], [1.0, 1.0])
    with pytest.raises(ConfigError, match="'cdr' needs the reward model"):
        day_bootstrap_from_sums(sums, estimators=("cdr",))
