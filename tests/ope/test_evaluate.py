"""evaluate: weights, estimates, intervals and diagnostics of a frozen target on a log."""

from __future__ import annotations

import numpy as np
import pytest

from engage.ope.evaluate import evaluate, evaluate_target, parse_estimators, trial_terms
from engage.ope.logdata import ope_log
from engage.ope.reward_model import CrossFitRewardModel
from engage.ope.targets import fit_target
from engage.ope.truth import true_value
from engage.system.errors import ConfigError


def test_target_equal_to_the_logging_policy_gives_weights_one(random_log, paper_world):
    """random on a random log: every weight is exactly 1 and IPS is the sample mean, exactly."""
    data = ope_log(random_log, paper_world)
    terms = trial_terms(fit_target("random", paper_world, data, 2), data, None)
    weights = terms.weights(1.0, paper_world.distance_bounds_m, "gaussian")
    assert (weights == 1.0).all()
    results = evaluate(random_log, paper_world, "random", 2, n_boot=200)
    for result in results:
        later = random_log[(random_log.day > 2) & (random_log.replicate == result.replicate)]
        assert result.estimates["ips"].mean == later.success.mean()
        assert result.estimates["snips"].mean == later.success.mean()
        assert result.ess == result.n_trials == len(later) and result.max_weight == 1.0
        assert result.zero_share == 0.0 and result.bandwidth is None and not result.warnings


def test_a_frozen_mixed_target_reweights_by_its_exact_laws(mixed_log, paper_world):
    data = ope_log(mixed_log, paper_world)
    target = fit_target("paper-mixed", paper_world, data, 2)
    terms = trial_terms(target, data, None)
    i = 5  # one trial, by hand
    rows = np.flatnonzero((data.replicate == terms.replicate[i]) & (data.day > 2))
    row = rows[np.flatnonzero(terms.replicate == terms.replicate[i]).tolist().index(i)]
    b = int(np.flatnonzero(target.replicates == data.replicate[row])[0])
    t = np.full(3, data.time_h[row])
    k = np.full(3, data.position[row])
    pi_k = target.position_law(t)[b, data.position[row]]
    pi_d = target.distance_law(k, t).density(np.full(3, data.distance_m[row]))[b]
    expected = pi_k / data.position_prob[row] * pi_d / data.distance_density[row]
    got = terms.weights(1.0, paper_world.distance_bounds_m, "gaussian")[i]
    assert got == pytest.approx(expected, rel=1e-12)


def test_estimates_do_not_depend_on_the_order_of_evaluation_trials(mixed_log, paper_world):
    rng = np.random.default_rng(0)
    late = mixed_log.day > 2
    shuffled = mixed_log.copy()
    shuffled.loc[late] = mixed_log[late].sample(frac=1.0, random_state=1).to_numpy()
    shuffled = shuffled.astype(mixed_log.dtypes.to_dict())
    kwargs = dict(n_boot=300, seed=4, replicates=[1])
    for target in ("greedy", "paper-mixed"):
        [a] = evaluate(mixed_log, paper_world, target, 2, **kwargs)
        [b] = evaluate(shuffled, paper_world, target, 2, **kwargs)
        assert a.bandwidth == b.bandwidth
        for name in ("ips", "snips", "dr"):
            assert a.estimates[name].mean == pytest.approx(b.estimates[name].mean, rel=1e-9)
    del rng


def test_deterministic_targets_get_an_automatic_bandwidth(mixed_log, paper_world):
    [result] = evaluate(mixed_log, paper_world, "oracle", 2, n_boot=300, replicates=[0])
    assert 0.01 <= result.bandwidth <= 1.0
    [fixed] = evaluate(mixed_log, paper_world, "oracle", 2, bandwidth=0.2, n_boot=300,
                       replicates=[0])  # fmt: skip
    assert fixed.bandwidth == 0.2
    est = result.estimates
    for name in ("ips", "snips", "dr"):
        assert est[name].low <= est[name].mean <= est[name].high
    as_json = result.as_dict()
    assert set(as_json) >= {"target", "n_trials", "ess", "ips", "snips", "dr", "warnings"}
    assert set(as_json["dr"]) == {"value", "ci_low", "ci_high"}


class _TrueModel:
    """A reward model that *is* the ground truth (for DR's algebra)."""

    def __init__(self, world, n_rep):
        self.world, self.n_rep = world, n_rep

    def mean(self, time_h, day, distances_m, clip=True):
        k = np.arange(self.world.n_positions)[None, :, None]
        return self.world.probability(k, np.asarray(time_h)[:, None, None], distances_m[None, None])


def test_dr_with_the_true_reward_model_is_the_direct_method(mixed_log, paper_world):
    """q_hat = p and rewards = p: every residual is 0, and DR is the mean of the target's true
    conditional value at the trial times, which estimates its exact value."""
    log = mixed_log.copy()
    log["success"] = log["p_true"]  # expected rewards
    data = ope_log(log.assign(success=True), paper_world)
    data = type(data)(**{**{k: getattr(data, k) for k in data.__dataclass_fields__},
                         "reward": log["p_true"].to_numpy()})  # fmt: skip
    target = fit_target("paper-mixed", paper_world, data, 2)
    terms = trial_terms(target, data, _TrueModel(paper_world, 3))
    np.testing.assert_allclose(terms.q_logged, terms.reward, atol=2e-4)  # interpolation only
    from engage.ope.truth import true_value

    dr = [terms.q_target[terms.replicate == r].mean() for r in range(3)]
    np.testing.assert_allclose(dr, true_value(target), atol=0.02)


def test_evaluate_target_needs_a_model_for_dr(mixed_log, paper_world):
    data = ope_log(mixed_log, paper_world)
    target = fit_target("paper-mixed", paper_world, data, 2)
    with pytest.raises(ConfigError, match="need the reward model"):
        evaluate_target(target, data, None)
    model = CrossFitRewardModel(data, paper_world, 2, n_folds=2)
    assert len(evaluate_target(target, data, model, n_boot=100)) == 3


def test_support_warnings(mixed_log, paper_world):
    """A log whose evaluation days never visit position 3, for a target that goes there."""
    log = mixed_log[~((mixed_log.day > 2) & (mixed_log.position == 3))]
    [result] = evaluate(log, paper_world, "random", 2, n_boot=200, replicates=[0],
                        estimators="ips")  # fmt: skip
    assert any("position 3" in w and "cannot support" in w for w in result.warnings)


def test_bad_options(mixed_log, paper_world):
    with pytest.raises(ConfigError, match="no day is left to evaluate"):
        evaluate(mixed_log, paper_world, "greedy", 4)
    with pytest.raises(ConfigError, match="estimators = 'ips,nope'"):
        evaluate(mixed_log, paper_world, "greedy", 2, estimators="ips,nope")
    with pytest.raises(ConfigError, match="kernel = 'box'"):
        evaluate(mixed_log, paper_world, "greedy", 2, kernel="box")
    with pytest.raises(ConfigError, match="bandwidth = -1"):
        evaluate(mixed_log, paper_world, "greedy", 2, bandwidth=-1)
    with pytest.raises(ConfigError, match=r"replicates \[7\]"):
        evaluate(mixed_log, paper_world, "greedy", 2, replicates=[7])
    assert parse_estimators(" dr,ips,dr") == ("dr", "ips")


def test_thompson_logs_support_grid_targets_only(mixed_log, paper_world):
    """A log whose distances are grid masses: a density target is refused by name."""
    log = mixed_log.copy()
    log["distance_branch"] = "thompson"
    log["distance_density"] = 0.5
    with pytest.raises(ConfigError, match="chooses distances with a density"):
        evaluate(log, paper_world, "paper-mixed", 2, estimators="ips,snips", bandwidth=0.1)


def test_a_log_of_the_frozen_target_itself_gives_weights_one(paper_world):
    """Days 1-2 by paper-mixed, then the target fitted on them runs frozen: weights are all 1."""
    import pandas as pd

    from engage.runs.simulation import SimulationConfig, simulate
    from engage.strategies import strategy_from_label

    first = simulate(paper_world, strategy_from_label("paper-mixed"), SimulationConfig(n_days=2))
    target = fit_target("paper-mixed", paper_world, ope_log(first, paper_world), 2)
    later = simulate(paper_world, target.as_strategy(), SimulationConfig(n_days=1, seed=5))
    log = pd.concat([first, later.assign(day=3)], ignore_index=True)
    terms = trial_terms(target, ope_log(log, paper_world), None)
    np.testing.assert_allclose(terms.weights(1.0, (0.0, 5.0), "gaussian"), 1.0, rtol=1e-12)


def test_a_mean_weight_far_from_one_warns(mixed_log, paper_world):
    """Dropping the rarely chosen trials (the large weights) leaves a mean weight well below 1."""
    late = mixed_log.day > 2
    keep = ~late | (mixed_log.position_prob > 0.5)
    [full] = evaluate(mixed_log, paper_world, "paper-mixed", 2, n_boot=300, replicates=[0],
                      estimators="ips", bandwidth=0.2)  # fmt: skip
    [cut] = evaluate(mixed_log[keep], paper_world, "random", 2, n_boot=300, replicates=[0],
                     estimators="ips", bandwidth=0.2)  # fmt: skip
    assert cut.mean_weight.high < 1.0
    assert full.mean_weight.low <= 1.0 <= full.mean_weight.high
    assert any("mean importance weight" in w for w in cut.warnings)
    assert not any("mean importance weight" in w for w in full.warnings)
    assert set(cut.as_dict()["mean_weight"]) == {"value", "ci_low", "ci_high"}


def test_another_world_four_positions_and_a_shorter_distance_range(other_mixed_log, other_scenario):
    """The same promises on the 4-position, 6-22 h, 0.5-4 m world: laws over P = 4, kernels on D."""
    data = ope_log(other_mixed_log, other_scenario)
    [result] = evaluate(data, other_scenario, "greedy", 2, n_boot=200, replicates=[1])
    truth = true_value(fit_target("greedy", other_scenario, data, 2, np.array([1])), 24)[0]
    for interval in result.estimates.values():
        assert interval.low <= interval.mean <= interval.high
        assert abs(interval.mean - truth) < 0.35
    assert 0.035 <= result.bandwidth <= 0.7  # the candidates on D = [0.5, 4]: |D| / 100 to |D| / 5
