"""Tests of engage.analysis.fixed_vs_fitted: paired comparisons and hyperparameter bands."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from engage.analysis.fixed_vs_fitted import (
    HYPERPARAMETER_LABELS,
    OUTCOMES,
    hyperparameter_bands,
    paired_differences,
    paired_regret_by_day,
    per_replicate_outcomes,
)
from engage.analysis.summary import CONVERGED_DAYS, summarize_study
from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies import make_strategy
from engage.system.errors import InputDataError


@pytest.fixture(scope="module")
def two_policies(paper_world):
    """Random and oracle on the same 4 replicates x 12 days (common random numbers)."""
    config = SimulationConfig(n_days=12, n_replicates=4, seed=3)
    logs = []
    for name in ("random", "oracle"):
        log = simulate(paper_world, make_strategy(name), config)
        logs.append(log.assign(strategy=name))
    log = pd.concat(logs, ignore_index=True)
    log["strategy"] = pd.Categorical(log["strategy"], categories=["random", "oracle"])
    return log


def synthetic_trace(n_days=4, n_replicates=5, n_positions=3, seed=0):
    rng = np.random.default_rng(seed)
    rows = []
    for day in range(1, n_days + 1):
        for b in range(n_replicates):
            for p in range(1, n_positions + 1):
                rows.append(
                    {
                        "day": day,
                        "replicate": b,
                        "position": p,
                        "time_lengthscale_h": 1.0 + p + 0.1 * b,
                        "distance_lengthscale_m": rng.uniform(1, 10),
                        "time_outputscale": rng.uniform(0.01, 0.5),
                        "distance_outputscale": rng.uniform(0.01, 0.5),
                        "noise_variance": rng.uniform(0.1, 0.2),
                        "mean_constant": rng.uniform(0, 0.5),
                    }
                )
    return pd.DataFrame(rows)


def test_outcomes_match_summarize_study(two_policies, paper_world):
    outcomes = per_replicate_outcomes(two_policies, paper_world)
    assert list(outcomes.columns) == ["strategy", "replicate", *OUTCOMES]
    assert len(outcomes) == 8
    summary = summarize_study(two_policies, paper_world, n_boot=5)
    for name, group in outcomes.groupby("strategy", observed=True):
        for key in OUTCOMES:
            assert group[key].mean() == pytest.approx(summary[name][key], rel=1e-12, abs=1e-12)


def test_converged_averages_the_last_days(two_policies, paper_world):
    outcomes = per_replicate_outcomes(two_policies, paper_world)
    one = two_policies[(two_policies["strategy"] == "random") & (two_policies["replicate"] == 2)]
    late = one[one["day"] > 12 - CONVERGED_DAYS]
    by_day = late.groupby("day")["success"].mean()
    row = outcomes[(outcomes["strategy"] == "random") & (outcomes["replicate"] == 2)].iloc[0]
    assert row["converged"] == pytest.approx(by_day.mean())
    assert row["day1"] == pytest.approx(one[one["day"] == 1]["success"].mean())


def test_paired_difference_is_a_paired_t_interval(two_policies, paper_world):
    outcomes = per_replicate_outcomes(two_policies, paper_world)
    paired = paired_differences(outcomes, "random", "oracle")
    wide = outcomes.pivot(index="replicate", columns="strategy", values="cumulative_regret")
    diff = (wide["oracle"] - wide["random"]).to_numpy()
    half = stats.t.ppf(0.975, diff.size - 1) * diff.std(ddof=1) / math.sqrt(diff.size)
    got = paired["cumulative_regret"]
    assert got.n == 4
    assert got.mean == pytest.approx(diff.mean())
    assert (got.low, got.high) == pytest.approx((diff.mean() - half, diff.mean() + half))
    # the oracle has zero regret, so the difference is minus random's regret, clearly below 0
    assert got.high < 0
    # a strategy against itself: exactly zero
    same = paired_differences(outcomes, "random", "random")
    assert same["converged"].mean == 0.0 and same["converged"].high == 0.0


def test_paired_difference_names_a_missing_strategy(two_policies, paper_world):
    outcomes = per_replicate_outcomes(two_policies, paper_world)
    with pytest.raises(InputDataError, match="'ucb'"):
        paired_differences(outcomes, "random", "ucb")


def test_paired_regret_by_day_ends_at_the_total(two_policies, paper_world):
    by_day = paired_regret_by_day(two_policies, paper_world, "random", "oracle")
    assert by_day["day"].tolist() == list(range(1, 13))
    assert bool((by_day["difference"].diff().dropna() <= 1e-12).all())  # regret only accrues
    total = paired_differences(
        per_replicate_outcomes(two_policies, paper_world), "random", "oracle"
    )
    assert by_day["difference"].iloc[-1] == pytest.approx(total["cumulative_regret"].mean)
    assert (by_day["replicates"] == 4).all()


def test_bands_are_quantiles_across_models():
    trace = synthetic_trace()
    bands = hyperparameter_bands(trace, low=0.1, high=0.9)
    assert len(bands) == 4 * 3 * len(HYPERPARAMETER_LABELS)
    row = bands[
        (bands["position"] == 2)
        & (bands["day"] == 3)
        & (bands["hyperparameter"] == "mean_constant")
    ].iloc[0]
    values = trace[(trace["position"] == 2) & (trace["day"] == 3)]["mean_constant"]
    assert row["median"] == pytest.approx(values.median())
    assert row["low"] == pytest.approx(values.quantile(0.1))
    assert row["high"] == pytest.approx(values.quantile(0.9))
    assert row["models"] == 5
    assert (bands["low"] <= bands["median"]).all() and (bands["median"] <= bands["high"]).all()


def test_bands_refuse_an_empty_trace():
    with pytest.raises(InputDataError, match="fitted preset"):
        hyperparameter_bands(pd.DataFrame())
