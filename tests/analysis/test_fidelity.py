import numpy as np
import pandas as pd
import pytest
from scipy import stats

from engage.analysis.fidelity import (
    compare_learning_curves,
    decision_agreement,
    posterior_error_along_run,
)
from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies import make_strategy
from engage.surrogates import LearnerConfig
from engage.system.errors import ConfigError, LogFormatError


def synthetic_log(n_replicates=30, n_days=20, trials=80, rate=0.4, seed=0):
    """Independent Bernoulli(rate) outcomes, one block of ``trials`` per replicate-day."""
    rng = np.random.default_rng(seed)
    rep, day = np.meshgrid(np.arange(n_replicates), np.arange(1, n_days + 1), indexing="ij")
    rep = np.repeat(rep.ravel(), trials)
    day = np.repeat(day.ravel(), trials)
    return pd.DataFrame({"replicate": rep, "day": day, "success": rng.random(rep.size) < rate})


def test_identical_logs_have_zero_difference_and_are_equivalent():
    log = synthetic_log()
    result = compare_learning_curves(log, log)
    assert result.mean_difference == 0.0 and result.ci_low == result.ci_high == 0.0
    assert (result.daily["difference"] == 0).all()
    assert result.fraction_days_containing_zero == 1.0
    assert result.t_p_value == 1.0 and result.tost_p_value == 0.0
    assert result.equivalent and not result.different
    assert result.verdict == "indistinguishable"
    assert result.conclusion.startswith("A and b cannot be told apart")
    assert result.replicates == 30 and result.days == 20


def test_a_shifted_log_is_detected():
    """b succeeds 5 points more often on the same replicates: a difference, not equivalence."""
    a = synthetic_log(rate=0.40, seed=1)
    b = synthetic_log(rate=0.45, seed=2)
    result = compare_learning_curves(a, b, labels=("exact", "fast"))
    assert result.different and not result.equivalent and result.verdict == "different"
    assert result.t_p_value < 1e-6
    assert -0.07 < result.ci_low < result.mean_difference < result.ci_high < -0.03
    assert -0.06 < result.mean_difference < -0.04
    assert result.conclusion.startswith("Exact and fast differ")
    assert result.fraction_days_containing_zero < 0.5


def test_two_independent_runs_of_one_rate_are_equivalent_within_one_point():
    """Same rate, independent outcomes, 60 x 20 x 80 trials.

    sd(D_r) = sqrt(2 * 0.24 / 80 / 20) ~ 1.7 pp, so se ~ 0.22 pp: the 90% interval (+-0.37 pp)
    falls inside +-1 pp unless the mean is off by more than ~0.6 pp (~3 se, p ~ 0.4%).
    """
    result = compare_learning_curves(synthetic_log(60, seed=3), synthetic_log(60, seed=4))
    assert result.equivalent and not result.different
    assert result.ci_low < 0.0 < result.ci_high


def test_tost_matches_two_one_sided_scipy_tests():
    a, b = synthetic_log(rate=0.40, seed=5), synthetic_log(rate=0.405, seed=6)
    result = compare_learning_curves(a, b, margin=0.01)
    d = (
        (
            a.groupby(["replicate", "day"])["success"].mean()
            - b.groupby(["replicate", "day"])["success"].mean()
        )
        .groupby("replicate")
        .mean()
    )
    lower = stats.ttest_1samp(d, -0.01, alternative="greater").pvalue
    upper = stats.ttest_1samp(d, 0.01, alternative="less").pvalue
    assert result.tost_p_value == pytest.approx(max(lower, upper), rel=1e-10)
    assert result.t_p_value == pytest.approx(
        stats.ttest_rel(
            a.groupby(["replicate", "day"])["success"].mean().groupby("replicate").mean(),
            b.groupby(["replicate", "day"])["success"].mean().groupby("replicate").mean(),
        ).pvalue,
        rel=1e-10,
    )


def test_few_replicates_are_inconclusive_not_equivalent():
    result = compare_learning_curves(synthetic_log(3, seed=7), synthetic_log(3, seed=8))
    assert not result.equivalent and result.verdict == "inconclusive"


def test_mismatched_logs_and_bad_arguments_raise():
    log = synthetic_log(4, 3)
    with pytest.raises(LogFormatError, match="same"):
        compare_learning_curves(log, log[log["replicate"] < 3])
    with pytest.raises(LogFormatError, match="success"):
        compare_learning_curves(log, log.drop(columns="success"))
    with pytest.raises(ConfigError, match="margin"):
        compare_learning_curves(log, log, margin=0.0)
    with pytest.raises(ConfigError, match="level"):
        compare_learning_curves(log, log, level=1.0)


def test_result_table_names_the_tests():
    table = compare_learning_curves(synthetic_log(), synthetic_log()).table()
    assert "TOST, margin ±1 pp: p" in table["quantity"].tolist()
    assert table["value"].iloc[-1] == "indistinguishable"


@pytest.fixture(scope="module")
def short_runs(paper_world):
    """The paper policy on both engines: 2 replicates x 2 days, the same people."""
    config = SimulationConfig(n_days=2, n_replicates=2, seed=3)
    logs = {}
    for engine in ("exact", "fast"):
        strategy = make_strategy(
            "paper-mixed", learner=LearnerConfig(preset="paper", engine=engine)
        )
        logs[engine] = simulate(paper_world, strategy, config)
    return logs


def test_decision_agreement_of_a_log_with_itself_and_across_engines(short_runs):
    same = decision_agreement(short_runs["exact"], short_runs["exact"])
    assert (same["same_decisions"] == 1.0).all() and (same["first_difference"] == -1).all()
    across = decision_agreement(short_runs["exact"], short_runs["fast"])
    assert across["replicate"].tolist() == [0, 1]
    assert (across["trials"] > 100).all() and (across["same_decisions"] > 0.9).all()
    with pytest.raises(LogFormatError, match="same people"):
        decision_agreement(short_runs["exact"], short_runs["exact"].iloc[:-1])


def test_replay_error_is_tiny_for_the_paper_preset(paper_world, short_runs):
    errors = posterior_error_along_run(paper_world, short_runs["exact"], n_checkpoints=4)
    assert sorted(errors["replicate"].unique()) == [0, 1]
    assert errors.groupby("replicate")["trials"].nunique().tolist() == [4, 4]
    assert len(errors) == 2 * 4 * paper_world.n_positions
    # n at each checkpoint sums to the trials observed so far
    assert (
        errors.groupby(["replicate", "trials"])["n"].sum().reset_index().eval("n == trials").all()
    )
    assert errors["max_abs_mean_error"].max() < 1e-4
    assert errors["max_abs_std_error"].max() < 1e-4
    assert (errors["max_abs_std_error"] > 0).any()  # two different engines, not one twice


def test_replay_of_one_replicate_and_bad_arguments(paper_world, short_runs):
    log = short_runs["fast"]
    one = posterior_error_along_run(paper_world, log, replicates=[1], n_checkpoints=2)
    assert one["replicate"].unique().tolist() == [1]
    assert one["trials"].max() == int((log["replicate"] == 1).sum())
    with pytest.raises(LogFormatError, match="replicates"):
        posterior_error_along_run(paper_world, log, replicates=[7])
    with pytest.raises(ConfigError, match="n_checkpoints"):
        posterior_error_along_run(paper_world, log, n_checkpoints=0)


@pytest.mark.slow
@pytest.mark.parametrize("likelihood", ["gaussian", "bernoulli"])
def test_the_two_posterior_forms_learn_alike(paper_world, likelihood):
    """Sigma kept by rank-1 steps (the default) against Potter's root (the form before issue 16).

    The same posterior to rounding, but rounding breaks the prior's exact ties differently, so
    the logs differ; the learning curves must be equivalent within one point (TOST).
    """
    learner = LearnerConfig(preset="paper", engine="fast", likelihood=likelihood)
    logs = []
    for root in (False, True):
        surrogate = learner.make_surrogate()
        if root:
            surrogate.keep_square_root()
        strategy = make_strategy("paper-mixed", surrogate=surrogate)
        logs.append(simulate(paper_world, strategy, SimulationConfig(n_days=8, n_replicates=60)))
    result = compare_learning_curves(*logs, labels=("covariance", "root"))
    assert result.equivalent, result.conclusion
    assert abs(result.mean_difference) < 0.01
