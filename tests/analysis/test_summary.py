"""Tests of engage.analysis.summary: regret, the learning time constant, the Sec. IV summary."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from engage.analysis.intervals import mean_interval, ratio_interval
from engage.analysis.summary import (
    SUMMARY_KEY_HELP,
    SUMMARY_KEYS,
    daily_rates,
    expected_regret,
    learning_curves,
    replicate_day_matrix,
    summarize_days,
    summarize_study,
    time_constant_interval,
)
from engage.analysis.time_constant import bootstrap_time_constant, fit_time_constant
from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies import make_strategy
from engage.surrogates import LearnerConfig
from engage.system.errors import InputDataError, LogFormatError
from engage.world.baselines import optimal_expected, random_expected

DAYS = np.arange(1, 61)


def curve(days, r_inf=0.48, r_1=0.18, tau=7.0):
    return r_inf - (r_inf - r_1) * np.exp(-(np.asarray(days, float) - 1) / tau)


def synthetic_matrix(seed, n_rep=300, n_days=60, tau=7.0, per_day=80.0):
    """Replicate x day success rates: Poisson(per_day) approaches, Binomial successes."""
    rng = np.random.default_rng(seed)
    counts = rng.poisson(per_day, size=(n_rep, n_days)).astype(float)
    successes = rng.binomial(counts.astype(int), curve(np.arange(1, n_days + 1), tau=tau))
    return successes / counts, counts, successes


def log_from_matrix(counts, successes, strategy="synthetic"):
    """Expand a replicate x day matrix of counts into trial-log rows."""
    n_rep, n_days = counts.shape
    rep, day = np.meshgrid(np.arange(n_rep), np.arange(1, n_days + 1), indexing="ij")
    n = counts.astype(int).ravel()
    k = successes.astype(int).ravel()
    rows_rep = np.repeat(rep.ravel(), n)
    rows_day = np.repeat(day.ravel(), n)
    rank = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    return pd.DataFrame(
        {
            "strategy": strategy,
            "replicate": rows_rep,
            "day": rows_day,
            "success": rank < np.repeat(k, n),
        }
    )


# ---------------------------------------------------------------------------- fit_time_constant


@pytest.mark.parametrize("tau", [0.5, 3.0, 7.0, 20.0, 45.0])
def test_fit_recovers_noiseless_curve(tau):
    fit = fit_time_constant(DAYS, curve(DAYS, tau=tau))
    assert fit.ok
    assert fit.tau_days == pytest.approx(tau, abs=1e-6)
    assert fit.r_1 == pytest.approx(0.18, abs=1e-6)
    assert fit.r_inf == pytest.approx(0.48, abs=1e-6)
    np.testing.assert_allclose(fit.predict(DAYS), curve(DAYS, tau=tau), atol=1e-8)


def test_fit_recovers_decreasing_curve_and_unsorted_days_with_nans():
    days = DAYS[::-1].astype(float)
    rates = curve(days, r_inf=0.2, r_1=0.6, tau=4.0)
    rates[[3, 17]] = np.nan
    fit = fit_time_constant(days, rates)
    assert fit.ok and fit.tau_days == pytest.approx(4.0, abs=1e-6)
    assert fit.r_1 == pytest.approx(0.6, abs=1e-6)


def test_fit_on_noisy_curves_matches_the_asymptotic_standard_error():
    # Noise 0.005 per day ~ a 300-replicate mean (per-replicate daily s.d. ~0.055).
    sd, n_curves = 0.005, 200
    rng = np.random.default_rng(11)
    taus = np.array(
        [
            fit_time_constant(DAYS, curve(DAYS) + sd * rng.standard_normal(60)).tau_days
            for _ in range(n_curves)
        ]
    )
    assert np.isfinite(taus).all()
    # Asymptotic s.e. of tau from the Jacobian at the truth: sd^2 (J'J)^-1.
    p, eps = np.array([0.48, 0.18, 7.0]), 1e-6
    J = np.stack(
        [
            (curve(DAYS, *(p + eps * e)) - curve(DAYS, *(p - eps * e))) / (2 * eps)
            for e in np.eye(3)
        ],
        axis=1,
    )
    se = sd * math.sqrt(np.linalg.inv(J.T @ J)[2, 2])  # ~0.14 days
    assert abs(taus.mean() - 7.0) < 4 * se / math.sqrt(n_curves)  # unbiased to ~0.04 days
    assert taus.std(ddof=1) == pytest.approx(se, rel=0.2)
    assert np.abs(taus - 7.0).max() < 5 * se  # every single fit within 0.7 days


def test_flat_curves_give_nan_without_raising():
    fit = fit_time_constant(DAYS, np.full(60, 0.13))
    assert fit.status == "flat" and math.isnan(fit.tau_days) and fit.r_inf == pytest.approx(0.13)
    # A random policy's mean curve: pure noise around 0.13. The F-test (alpha 0.01) calls it
    # flat; measured false-positive rate 3/1000 at this noise, so <= 10 of 200 is generous.
    rng = np.random.default_rng(3)
    fits = [fit_time_constant(DAYS, 0.13 + 0.003 * rng.standard_normal(60)) for _ in range(200)]
    assert sum(f.ok for f in fits) <= 10
    assert all(math.isnan(f.tau_days) for f in fits if not f.ok)


def test_degenerate_inputs():
    assert fit_time_constant([1, 2, 3], [0.1, 0.2, 0.3]).status == "too few days"
    assert fit_time_constant(DAYS, np.full(60, np.nan)).status == "too few days"
    # A step after day 1, flat afterwards: tau runs to the smallest resolvable value.
    step = np.where(DAYS == 1, 0.1, 0.5)
    assert fit_time_constant(DAYS, step).status == "tau at bound"
    with pytest.raises(InputDataError, match="shape"):
        fit_time_constant(DAYS, np.zeros(5))


# ------------------------------------------------------------------------ bootstrap interval


def test_bootstrap_interval_contains_the_true_tau():
    rates, counts, _ = synthetic_matrix(seed=5)
    est = bootstrap_time_constant(DAYS, rates, counts, n_boot=200, seed=0)
    assert est.fit.ok and est.n_failed == 0
    assert est.tau_days.low < 7.0 < est.tau_days.high
    assert est.tau_days.low < est.tau_days.mean < est.tau_days.high
    assert est.tau_days.high - est.tau_days.low < 1.5  # 300 replicates pin tau to ~+-0.4 days
    assert est.approaches_per_day == pytest.approx(counts.mean())
    assert est.tau_approaches.mean == pytest.approx(est.fit.tau_days * counts.mean())
    assert est.tau_approaches.low < 7.0 * 80 < est.tau_approaches.high
    again = bootstrap_time_constant(DAYS, rates, counts, n_boot=200, seed=0)
    assert again == est


def test_bootstrap_coverage_over_synthetic_studies():
    # 40 independent studies of 60 replicates x 30 days: a 95% interval misses ~2 of them
    # (measured separately: 94.7% coverage over 150 studies of 100 replicates). P(more than 6
    # misses) = 1.4% under Binomial(40, 0.05).
    misses = 0
    for seed in range(40):
        rates, counts, _ = synthetic_matrix(seed=100 + seed, n_rep=60, n_days=30)
        est = bootstrap_time_constant(DAYS[:30], rates, counts, n_boot=60, seed=seed)
        misses += not (est.tau_days.low < 7.0 < est.tau_days.high)
    assert misses <= 6


def test_bootstrap_of_a_flat_matrix_is_nan():
    rng = np.random.default_rng(2)
    rates = rng.binomial(80, 0.13, size=(100, 30)) / 80
    est = bootstrap_time_constant(DAYS[:30], rates, np.full((100, 30), 80.0), n_boot=50)
    assert not est.fit.ok
    assert all(math.isnan(v) for v in (est.tau_days.mean, est.tau_days.low, est.tau_days.high))
    assert math.isnan(est.tau_approaches.low) and est.approaches_per_day == 80.0


def test_time_constant_interval_of_a_log_equals_the_matrix_bootstrap():
    rates, counts, successes = synthetic_matrix(seed=8, n_rep=40, n_days=30)
    log = log_from_matrix(counts, successes)
    est = time_constant_interval(log, n_boot=60, seed=4)
    direct = bootstrap_time_constant(DAYS[:30], rates, counts, n_boot=60, seed=4)
    assert est.tau_days.mean == pytest.approx(direct.tau_days.mean, rel=1e-12)
    assert est.tau_days.low == pytest.approx(direct.tau_days.low, rel=1e-12)
    assert est.tau_approaches.high == pytest.approx(direct.tau_approaches.high, rel=1e-12)
    two = pd.concat([log, log.assign(strategy="other")])
    with pytest.raises(LogFormatError, match="strategies"):
        time_constant_interval(two)


def test_time_constant_interval_fits_the_reading_it_is_given():
    """last_day, r_inf and r_1 reach the fit: the same as the bootstrap of the cut matrix."""
    rates, counts, successes = synthetic_matrix(seed=8, n_rep=40, n_days=30)
    log = log_from_matrix(counts, successes)
    est = time_constant_interval(log, n_boot=30, seed=4, last_day=20, r_inf=0.5, r_1=0.2)
    cut = bootstrap_time_constant(
        DAYS[:20], rates[:, :20], counts[:, :20], n_boot=30, seed=4, r_inf=0.5, r_1=0.2
    )
    assert est.fit.tau_days == pytest.approx(cut.fit.tau_days, rel=1e-6)
    assert est.tau_days.low == pytest.approx(cut.tau_days.low, rel=1e-6)
    assert est.fit.status == "ok" and math.isnan(est.fit.p_flat)  # both fixed: no F-test
    assert est.fit.r_inf == 0.5 and est.fit.r_1 == 0.2
    with pytest.raises(InputDataError, match=r"last_day = 3: must be an integer >= 4"):
        time_constant_interval(log, last_day=3)


def test_replicate_day_matrix_matches_the_matrices_it_was_built_from():
    rates, counts, successes = synthetic_matrix(seed=3, n_rep=5, n_days=7)
    days, got_rates, got_counts = replicate_day_matrix(log_from_matrix(counts, successes))
    assert days.tolist() == list(range(1, 8))
    np.testing.assert_array_equal(got_counts, counts)
    np.testing.assert_allclose(got_rates, rates, equal_nan=True)


# ---------------------------------------------------------------------------------- regret


@pytest.fixture(scope="module")
def baseline_logs(paper_world):
    config = SimulationConfig(n_days=4, n_replicates=40, seed=3)
    return {
        name: simulate(paper_world, make_strategy(name), config) for name in ("random", "oracle")
    }


def test_oracle_regret_is_zero(paper_world, baseline_logs):
    regret = expected_regret(baseline_logs["oracle"], paper_world)
    # It decides at every Delta t, at the arrival's own time: identical to p*(t).
    assert (regret["regret"] == 0).all() and (regret["cumulative_regret"] == 0).all()


def test_oracle_regret_with_a_coarse_decision_step_is_small_and_positive(paper_world):
    # Placed for the decision time up to 5 min before the arrival: measured 3e-4 per approach
    # on average, 0.045 at most (arrivals just after the best position changes).
    config = SimulationConfig(n_days=3, n_replicates=10, position_interval_minutes=5.0)
    log = simulate(paper_world, make_strategy("oracle"), config)
    gap = paper_world.optimal_probability(log["time_h"].to_numpy()) - log["p_true"].to_numpy()
    assert gap.min() >= 0 and gap.max() < 0.06
    regret = expected_regret(log, paper_world)
    per_approach = regret["regret"].sum() / regret["approaches"].sum()
    assert 0 < per_approach < 2e-3


def test_random_regret_matches_the_exact_gap(paper_world, baseline_logs):
    log = baseline_logs["random"]
    regret = expected_regret(log, paper_world)
    totals = regret.groupby("replicate")[["regret", "approaches"]].sum()
    gap = optimal_expected(paper_world) - random_expected(paper_world)  # ~0.48
    # Per replicate: regret - gap * approaches has mean ~0 (the time grid shifts it by ~1e-3
    # per approach); 4 standard errors of the replicate mean.
    excess = totals["regret"] - gap * totals["approaches"]
    ci = mean_interval(excess)
    assert abs(ci.mean) < 4 * (ci.high - ci.mean) / 1.96 + 1e-3 * totals["approaches"].mean()
    assert (regret["regret"] > 0).all()
    # Bookkeeping: counts agree with daily_rates, cumulative columns are running sums.
    daily = daily_rates(log)
    np.testing.assert_array_equal(regret["successes"], daily["successes"])
    np.testing.assert_array_equal(regret["approaches"], daily["approaches"])
    running = regret.groupby(["strategy", "replicate"], observed=True)["regret"].cumsum()
    np.testing.assert_allclose(regret["cumulative_regret"], running)
    p_true = log.groupby(["replicate", "day"])["p_true"].sum().to_numpy()
    np.testing.assert_allclose(regret["expected_successes"], p_true)


def test_regret_requires_its_columns(paper_world, baseline_logs):
    with pytest.raises(LogFormatError, match="p_true"):
        expected_regret(baseline_logs["random"].drop(columns="p_true"), paper_world)


# ------------------------------------------------------------------------------- the summary


@pytest.fixture(scope="module")
def study(paper_world):
    config = SimulationConfig(n_days=21, n_replicates=6, seed=1)
    learner = LearnerConfig(preset="paper", engine="fast")
    logs = [
        simulate(paper_world, make_strategy("paper-mixed", learner=learner), config),
        simulate(paper_world, make_strategy("random"), config),
        simulate(paper_world, make_strategy("oracle"), config),
    ]
    log = pd.concat(logs, ignore_index=True)
    log["strategy"] = pd.Categorical(
        log["strategy"].astype(str), categories=["paper-mixed", "random", "oracle"]
    )
    return log


@pytest.fixture(scope="module")
def summary(study, paper_world):
    return summarize_study(study, paper_world, n_boot=50)


def test_summary_has_every_key_as_a_float(summary):
    assert list(summary) == ["paper-mixed", "random", "oracle"]
    assert set(SUMMARY_KEY_HELP) == {k for k in SUMMARY_KEYS if not k.endswith(("_low", "_high"))}
    for row in summary.values():
        assert tuple(row) == SUMMARY_KEYS
        for key, value in row.items():
            assert type(value) is (str if key == "ratio_reference" else float), key
        assert row["replicates"] == 6.0 and row["days"] == 21.0 and row["last_day"] == 21.0
    json.loads(json.dumps(summary))  # NaN allowed (JSON's NaN extension)


def test_summary_days_beyond_the_run_are_nan(summary, study):
    for row in summary.values():
        for key in ("day30", "day30_ci_low", "day60", "day60_ci_high", "ratio_to_random_day30"):
            assert math.isnan(row[key]), key
        assert math.isfinite(row["day20"]) and math.isfinite(row["day1_ci_low"])
    daily = daily_rates(study)
    mixed = daily[(daily["strategy"] == "paper-mixed") & (daily["day"] == 21)]
    assert summary["paper-mixed"]["final"] == pytest.approx(mixed["success_rate"].mean())
    assert summary["oracle"]["days_to_50"] == 1.0 and math.isnan(summary["random"]["days_to_50"])


def test_summary_numbers(summary, study, paper_world):
    oracle, random, mixed = summary["oracle"], summary["random"], summary["paper-mixed"]
    assert oracle["cumulative_regret"] == 0.0 and oracle["regret_per_approach"] == 0.0
    gap = optimal_expected(paper_world) - random_expected(paper_world)
    assert random["regret_per_approach"] == pytest.approx(gap, abs=0.01)
    assert 0 < mixed["regret_per_approach"] < random["regret_per_approach"]
    for row in (oracle, random):  # flat curves: no time constant
        assert math.isnan(row["time_constant_days"]) and math.isnan(row["time_constant_approaches"])
    for row in summary.values():
        assert 70 < row["approaches_per_day"] < 95  # Fig. 9: ~80 a day
        assert row["day1_ci_low"] <= row["day1"] <= row["day1_ci_high"]
    # The learner's curve rises: a finite time constant, its interval around it.
    assert mixed["time_constant_days_ci_low"] < mixed["time_constant_days"]
    assert mixed["time_constant_days"] < mixed["time_constant_days_ci_high"]
    assert mixed["time_constant_approaches"] == pytest.approx(
        mixed["time_constant_days"] * mixed["approaches_per_day"]
    )


def test_ratio_to_random_uses_the_simulated_random(summary, study):
    daily = daily_rates(study)
    day20 = daily[daily["day"] == 20].pivot(
        index="replicate", columns="strategy", values="success_rate"
    )
    for name in ("paper-mixed", "oracle"):
        row = summary[name]
        assert row["ratio_reference"] == "simulated random"
        expected = day20[name].mean() / day20["random"].mean()
        assert row["ratio_to_random_day20"] == pytest.approx(expected, rel=1e-12)
        assert row["ratio_to_random_day20_ci_low"] < expected < row["ratio_to_random_day20_ci_high"]
    assert summary["random"]["ratio_to_random_day20"] == pytest.approx(1.0)
    assert summary["random"]["day1_gain_over_random"] == pytest.approx(0.0, abs=1e-12)


def test_ratio_to_random_unpaired_when_replicates_differ(study, paper_world):
    # Drop replicate 0 of the learner: the two strategies no longer share replicate numbers.
    log = study[~((study["strategy"] == "paper-mixed") & (study["replicate"] == 0))]
    row = summarize_study(log, paper_world, n_boot=10)["paper-mixed"]
    daily = daily_rates(log)
    day20 = daily[daily["day"] == 20]
    mixed = day20.loc[day20["strategy"] == "paper-mixed", "success_rate"]
    random = day20.loc[day20["strategy"] == "random", "success_rate"]
    assert len(mixed) == 5 and len(random) == 6
    expected = mixed.mean() / random.mean()
    assert row["ratio_to_random_day20"] == pytest.approx(expected, rel=1e-12)
    assert row["ratio_to_random_day20_ci_low"] < expected < row["ratio_to_random_day20_ci_high"]


def test_ratio_to_random_falls_back_to_the_exact_rate(study, paper_world):
    without = study[study["strategy"] != "random"]
    summary = summarize_study(without, paper_world, n_boot=20)
    assert list(summary) == ["paper-mixed", "oracle"]
    exact = random_expected(paper_world)
    for row in summary.values():
        assert row["ratio_reference"] == "exact random"
        assert row["ratio_to_random_day20"] == pytest.approx(row["day20"] / exact, rel=1e-12)
        assert row["ratio_to_random_day20_ci_high"] == pytest.approx(
            row["day20_ci_high"] / exact, rel=1e-12
        )
        assert row["day1_gain_over_random"] == pytest.approx(row["day1"] / exact - 1, rel=1e-12)


def test_summary_is_deterministic(study, paper_world, summary):
    again = summarize_study(study, paper_world, n_boot=50)
    assert json.dumps(again) == json.dumps(summary)


def test_ratio_interval_covers_the_true_ratio():
    # Delta method against a known ratio of means, paired and correlated (as common random
    # numbers make two policies' replicates): 95% nominal, 400 trials, tolerance +-3.3 s.e.
    rng = np.random.default_rng(9)
    covered = {True: 0, False: 0}
    for _ in range(400):
        den = rng.normal(0.13, 0.04, size=30)
        num = 3.5 * den + rng.normal(0.0, 0.05, size=30) + 0.0
        for paired in (True, False):
            ci = ratio_interval(num, den, 0.95, paired=paired)
            covered[paired] += ci.low < 3.5 < ci.high
    assert 0.92 * 400 <= covered[True] <= 0.98 * 400
    assert covered[False] >= covered[True]  # ignoring the correlation only widens it here


# ------------------------------------------------------------------------- learning curves


def test_learning_curves_reuse_summarize_days_and_add_regret(study, paper_world):
    curves = learning_curves(study, scenario=paper_world)
    days = summarize_days(study)
    pd.testing.assert_frame_equal(curves[list(days.columns)], days)
    regret = expected_regret(study, paper_world)
    mean = regret.groupby(["strategy", "day"], observed=True)["cumulative_regret"].mean()
    np.testing.assert_allclose(curves["cumulative_regret"], mean.to_numpy())
    one = regret[(regret["strategy"] == "random") & (regret["day"] == 7)]
    ci = mean_interval(one["cumulative_regret"])
    row = curves[(curves["strategy"] == "random") & (curves["day"] == 7)].iloc[0]
    assert (row["cumulative_regret_ci_low"], row["cumulative_regret_ci_high"]) == pytest.approx(
        (ci.low, ci.high), rel=1e-12
    )
    oracle = curves[curves["strategy"] == "oracle"]
    assert (oracle["cumulative_regret"] == 0).all()
    assert list(learning_curves(study).columns) == list(days.columns)
