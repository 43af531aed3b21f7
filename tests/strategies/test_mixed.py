"""The paper's mixed policy (Eqs 7-12) and its decaying variant, against a stub posterior.

Statistical checks use a fixed seed and ``n = 20000`` decisions; a frequency passes when it lies
within 4 binomial standard deviations of its expectation (a false alarm about once in 16000 per
check), a distribution when a Kolmogorov-Smirnov test against the exact CDF gives ``p > 1e-3``.
"""

import numpy as np
import pytest
from scipy import stats

from engage.paper import TABLE_I
from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies.laws import truncated_normal_pdf, truncated_normal_ppf
from engage.strategies.mixed import (
    PAPER_POLICY,
    DecayingMixedStrategy,
    MixedPolicy,
    PaperMixedStrategy,
)
from engage.surrogates.exact import ExactIncrementalGP
from engage.system.errors import ConfigError

N = 20000
G = 51
GRID = np.linspace(0.0, 5.0, G)
SD = 0.5  # sqrt(sigma_d^2 = 0.25)
# The stub's candidates, by construction (checked independently in test_stub_candidates):
P_MEAN, P_STD = 0, 1  # Eqs 7-8
D_MEAN, D_STD = 0.3, 5.0  # Eqs 10-11 at position 0, both near an end of D so truncation matters


def _stub_posterior():
    mean = np.stack(
        [
            0.6 * np.exp(-0.5 * (GRID - 0.3) ** 2),  # best mean, peak at 0.3 m
            0.3 * np.exp(-0.5 * (GRID - 4.0) ** 2),
            np.full(G, 0.1),
        ]
    )
    var = np.stack(
        [
            0.01 + 0.2 * (GRID / 5.0) ** 2,  # uncertain far away: d_std = 5 m
            np.full(G, 0.25),  # the most uncertain position: p_std = 1
            np.full(G, 0.04),
        ]
    )
    return mean, var


@pytest.fixture()
def stub(make_stub):
    mean, var = _stub_posterior()
    return make_stub(mean, var=var)


def _started(strategy, world, n=N):
    strategy.start(world, n)
    return strategy


def _within(count, n, p, sigmas=4.0):
    return abs(count / n - p) <= sigmas * np.sqrt(p * (1 - p) / n)


def _tn(mu, sd=SD, lo=0.0, hi=5.0):
    return stats.truncnorm((lo - mu) / sd, (hi - mu) / sd, loc=mu, scale=sd)


def test_stub_candidates():
    mean, var = _stub_posterior()
    upper = mean + 1.96 * np.sqrt(var)
    assert mean.max(-1).argmax() == P_MEAN and upper.max(-1).argmax() == P_STD
    assert GRID[mean[0].argmax()] == pytest.approx(D_MEAN)
    assert GRID[upper[0].argmax()] == pytest.approx(D_STD)


def test_table_i_preset():
    table = {parameter: float(value) for group, parameter, value in TABLE_I if group == "Policies"}
    assert PAPER_POLICY.probabilities("position") == (
        table["P_mean^p = P_mean^d"],
        table["P_ci^p = P_ci^d"],
    )
    assert PAPER_POLICY.probabilities("distance") == PAPER_POLICY.probabilities("position")
    assert PAPER_POLICY.sigma_d2 == table["sigma_d^2"] and PAPER_POLICY.z == 1.96
    s = PaperMixedStrategy()
    assert s.policy is PAPER_POLICY
    assert (s.policy.p_mean, s.policy.p_ci, s.policy.sigma_d2, s.policy.z) == (0.8, 0.9, 0.25, 1.96)


def test_position_branches_and_choices(paper_world, stub):
    strategy = _started(PaperMixedStrategy(stub, n_grid=G), paper_world)
    u = np.random.default_rng(1).random((N, 4))
    decision = strategy.choose_position(np.full(N, 9.0), u)
    branch, position = decision.branch, decision.value
    for name, p in (("mean", 0.8), ("ci", 0.1), ("uniform", 0.1)):
        assert _within((branch == name).sum(), N, p), name
    assert (position[branch == "mean"] == P_MEAN).all()
    assert (position[branch == "ci"] == P_STD).all()
    uniform = position[branch == "uniform"]
    for k in range(3):
        assert _within((uniform == k).sum(), uniform.size, 1 / 3), k
    # Overall frequencies of each position = its total probability.
    expected = {0: 0.8 + 0.1 / 3, 1: 0.1 + 0.1 / 3, 2: 0.1 / 3}
    for k, p in expected.items():
        assert _within((position == k).sum(), N, p), k


def test_position_propensities_are_exact(paper_world, stub):
    strategy = _started(PaperMixedStrategy(stub, n_grid=G), paper_world, n=2000)
    u = np.random.default_rng(2).random((2000, 4))
    decision = strategy.choose_position(np.full(2000, 9.0), u)
    # Independent: P(p) = sum over branches of P(branch) P(p | branch).
    p_branch = np.array([0.8, 0.1, 0.1])
    given = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1 / 3, 1 / 3, 1 / 3]])
    total = p_branch @ given
    assert total.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(decision.probability, total[decision.value], rtol=1e-14)


def test_position_propensity_when_mean_and_bound_agree(paper_world, make_stub):
    mean = np.stack([np.full(G, 0.5), np.zeros(G), np.zeros(G)])
    strategy = _started(
        PaperMixedStrategy(make_stub(mean, var=np.ones((3, G))), n_grid=G), paper_world, 3
    )
    u = np.array([[0.1, 0.0, 0, 0], [0.85, 0.0, 0, 0], [0.95, 0.5, 0, 0]])
    decision = strategy.choose_position(np.zeros(3), u)
    assert decision.value.tolist() == [0, 0, 1]
    np.testing.assert_allclose(decision.probability, [0.9 + 0.1 / 3, 0.9 + 0.1 / 3, 0.1 / 3])


def test_distance_draws_are_truncated_normals_around_the_candidates(paper_world, stub):
    strategy = _started(PaperMixedStrategy(stub, n_grid=G), paper_world)
    u = np.random.default_rng(3).random((N, 4))
    decision = strategy.choose_distance(np.full(N, P_MEAN), np.full(N, 9.0), u)
    d, branch = decision.value, decision.branch
    assert ((d >= 0.0) & (d <= 5.0)).all()
    for name, p in (("mean", 0.8), ("ci", 0.1), ("uniform", 0.1)):
        assert _within((branch == name).sum(), N, p), name
    assert stats.kstest(d[branch == "mean"], _tn(D_MEAN).cdf).pvalue > 1e-3
    assert stats.kstest(d[branch == "ci"], _tn(D_STD).cdf).pvalue > 1e-3
    assert stats.kstest(d[branch == "uniform"], stats.uniform(0, 5).cdf).pvalue > 1e-3
    # The untruncated N(0.3, 0.25) would put 27% of the mean branch below 0 m.
    assert (d[branch == "mean"] < 0.3).mean() == pytest.approx(
        (stats.norm.cdf(0) - stats.norm.cdf(-0.6)) / (1 - stats.norm.cdf(-0.6)), abs=0.015
    )


def test_distance_density_is_the_full_mixture(paper_world, stub):
    strategy = _started(PaperMixedStrategy(stub, n_grid=G), paper_world, n=3000)
    u = np.random.default_rng(4).random((3000, 4))
    decision = strategy.choose_distance(np.zeros(3000, int), np.full(3000, 9.0), u)
    d = decision.value
    expected = 0.8 * _tn(D_MEAN).pdf(d) + 0.1 * _tn(D_STD).pdf(d) + 0.1 / 5.0
    np.testing.assert_allclose(decision.probability, expected, rtol=1e-10)


def test_distance_uses_its_own_probabilities(paper_world, stub):
    strategy = _started(
        PaperMixedStrategy(
            stub, n_grid=G, policy=MixedPolicy(p_mean_d=0.5, p_ci_d=0.7, sigma_d2=0.09)
        ),
        paper_world,
    )
    u = np.random.default_rng(5).random((N, 4))
    decision = strategy.choose_distance(np.zeros(N, int), np.full(N, 9.0), u)
    for name, p in (("mean", 0.5), ("ci", 0.2), ("uniform", 0.3)):
        assert _within((decision.branch == name).sum(), N, p), name
    d = decision.value
    expected = 0.5 * _tn(D_MEAN, 0.3).pdf(d) + 0.2 * _tn(D_STD, 0.3).pdf(d) + 0.3 / 5.0
    np.testing.assert_allclose(decision.probability, expected, rtol=1e-10)
    position = strategy.choose_position(np.full(N, 9.0), u)
    assert _within((position.branch == "mean").sum(), N, 0.8)


def test_decisions_are_functions_of_the_uniforms(paper_world, stub):
    strategy = _started(PaperMixedStrategy(stub, n_grid=G), paper_world, n=50)
    u = np.random.default_rng(6).random((50, 4))
    a = strategy.choose_distance(np.zeros(50, int), np.zeros(50), u)
    b = strategy.choose_distance(np.zeros(50, int), np.zeros(50), u.copy())
    np.testing.assert_array_equal(a.value, b.value)
    np.testing.assert_array_equal(a.probability, b.probability)


def test_truncated_normal_matches_an_exact_reference_including_tails():
    mp = pytest.importorskip("mpmath")
    mp.mp.dps = 60

    def reference(w, mu, sd):  # the inverse CDF in 60-digit arithmetic
        a, b = mp.ncdf((0 - mp.mpf(mu)) / sd), mp.ncdf((5 - mp.mpf(mu)) / sd)
        return float(mu + sd * mp.sqrt(2) * mp.erfinv(2 * (a + mp.mpf(w) * (b - a)) - 1))

    w = np.concatenate([[1e-12, 1e-6], np.linspace(0.01, 0.99, 9), [1 - 1e-9, 1 - 2**-53]])
    for mu, sd in ((0.0, 0.5), (0.3, 0.5), (2.5, 0.5), (5.0, 0.5), (5.0, 0.05), (0.0, 0.01)):
        ours = truncated_normal_ppf(w, mu, sd, 0.0, 5.0)
        exact = [reference(x, mu, sd) for x in w]
        np.testing.assert_allclose(ours, exact, rtol=1e-12, atol=1e-15)
        assert truncated_normal_ppf(0.0, mu, sd, 0.0, 5.0) == 0.0  # w = 0 is the lower end
        d = np.linspace(-1, 6, 71)
        np.testing.assert_allclose(
            truncated_normal_pdf(d, mu, sd, 0.0, 5.0), _tn(mu, sd).pdf(d), rtol=1e-9, atol=1e-300
        )


@pytest.mark.parametrize(
    "kwargs",
    [
        {"p_mean": 0.95, "p_ci": 0.9},
        {"p_ci": 1.2},
        {"p_mean": -0.1},
        {"p_mean_d": 0.8, "p_ci_d": 0.5},
        {"sigma_d2": 0.0},
        {"z": float("nan")},
    ],
)
def test_invalid_settings_are_config_errors(kwargs):
    with pytest.raises(ConfigError, match=next(iter(kwargs))):
        MixedPolicy(**kwargs)


def test_policy_must_be_a_mixed_policy(stub):
    with pytest.raises(ConfigError, match="policy = 0.8: must be a MixedPolicy"):
        PaperMixedStrategy(stub, policy=0.8)


def test_mixed_policy_validates_on_construction():
    with pytest.raises(ConfigError, match="p_ci"):
        MixedPolicy(p_mean=0.9, p_ci=0.8)


def test_simulation_with_the_exact_gp_is_reproducible_and_logs_valid_propensities(paper_world):
    config = SimulationConfig(n_days=1, n_replicates=2, seed=3)
    runs = [
        simulate(paper_world, PaperMixedStrategy(ExactIncrementalGP(), n_grid=26), config)
        for _ in range(2)
    ]
    log = runs[0]
    assert log.equals(runs[1])
    assert set(log["position_branch"].unique()) <= {"mean", "ci", "uniform"}
    assert log["distance_m"].between(0.0, 5.0).all()
    # Each position probability is one of the values the rule can give with |P| = 3.
    allowed = [0.1 / 3, 0.1 + 0.1 / 3, 0.8 + 0.1 / 3, 0.9 + 0.1 / 3]
    assert np.isclose(log["position_prob"].to_numpy()[:, None], allowed).any(axis=1).all()
    assert (log["distance_density"] >= 0.1 / 5.0 - 1e-12).all()


# -- the decaying variant -------------------------------------------------------------------


def test_decay_schedule_values():
    s = DecayingMixedStrategy(n_half=500)
    n = np.array([0, 250, 500, 1500, 10**6])
    f = 1 / (1 + n / 500)
    np.testing.assert_allclose(s.decay_factor(n), f)
    p_mean, p_ci = s.branch_probabilities(n, "position")
    np.testing.assert_allclose(1 - p_mean, 0.2 * f)  # epsilon(n) = epsilon_0 f(n)
    np.testing.assert_allclose(p_ci - p_mean, 0.1 * f)  # ci and uniform keep their 1:1 ratio
    np.testing.assert_allclose(1 - p_ci, 0.1 * f)
    assert np.all(np.diff(1 - p_mean) < 0), "exploration falls with n"
    s2 = DecayingMixedStrategy(n_half=100, power=2.0, policy=MixedPolicy(p_mean_d=0.6))
    p_mean_d, _ = s2.branch_probabilities(np.array([100]), "distance")
    np.testing.assert_allclose(1 - p_mean_d, 0.4 / 4)


def _with_trials(strategy, counts):
    strategy.surrogate_.counts[:, 0] = counts
    return strategy


def test_decaying_exploration_falls_with_n(paper_world, stub):
    n = np.where(np.arange(N) % 2 == 0, 0, 1500)  # half the replicates after 1500 trials
    strategy = _with_trials(_started(DecayingMixedStrategy(stub, n_grid=G), paper_world), n)
    u = np.random.default_rng(7).random((N, 4))
    decision = strategy.choose_position(np.full(N, 9.0), u)
    for group, eps in ((n == 0, 0.2), (n == 1500, 0.05)):
        branch = decision.branch[group]
        assert _within((branch != "mean").sum(), branch.size, eps)
        assert _within((branch == "ci").sum(), branch.size, eps / 2)
    # Propensities, computed independently for each replicate's n.
    eps = 0.2 / (1 + n / 500)
    total = np.stack([1 - eps + eps / 6, eps / 2 + eps / 6, eps / 6], axis=1)
    np.testing.assert_allclose(
        decision.probability, total[np.arange(N), decision.value], rtol=1e-12
    )


def test_decaying_distance_and_sigma(paper_world, stub):
    n = np.full(N, 1500)
    strategy = DecayingMixedStrategy(stub, n_grid=G, decay_sigma_d=True)
    strategy = _with_trials(_started(strategy, paper_world), n)
    u = np.random.default_rng(8).random((N, 4))
    decision = strategy.choose_distance(np.zeros(N, int), np.full(N, 9.0), u)
    d, branch = decision.value, decision.branch
    assert _within((branch == "uniform").sum(), N, 0.025)
    sd = np.sqrt(0.25 / 4)  # f(1500) = 1/4
    assert stats.kstest(d[branch == "mean"], _tn(D_MEAN, sd).cdf).pvalue > 1e-3
    expected = 0.95 * _tn(D_MEAN, sd).pdf(d) + 0.025 * _tn(D_STD, sd).pdf(d) + 0.025 / 5.0
    np.testing.assert_allclose(decision.probability, expected, rtol=1e-10)


def test_decaying_without_sigma_decay_keeps_sigma(paper_world, stub):
    strategy = _with_trials(
        _started(DecayingMixedStrategy(stub, n_grid=G), paper_world, n=4), np.full(4, 10**4)
    )
    np.testing.assert_allclose(strategy.distance_variance(strategy.n_trials), 0.25)


@pytest.mark.parametrize(
    "kwargs", [{"n_half": 0}, {"n_half": -5.0}, {"power": 0.0}, {"power": True}]
)
def test_decaying_invalid_schedule(stub, kwargs):
    with pytest.raises(ConfigError, match=f"{next(iter(kwargs))} = .*: must be a positive number"):
        DecayingMixedStrategy(stub, n_grid=G, **kwargs)


def test_decaying_schedule_changed_after_construction_fails_at_start(paper_world, stub):
    strategy = DecayingMixedStrategy(stub, n_grid=G)
    strategy.n_half = 0
    with pytest.raises(ConfigError, match="n_half = 0"):
        strategy.start(paper_world, 1)


def test_decaying_forwards_the_policy_and_the_learner(paper_world, stub):
    policy = MixedPolicy(p_mean=0.5, p_ci=0.75, sigma_d2=0.04)
    strategy = DecayingMixedStrategy(stub, n_grid=G, policy=policy, n_half=10.0)
    assert strategy.policy is policy and strategy.n_grid == G and strategy.surrogate is stub
    np.testing.assert_allclose(strategy.branch_probabilities(np.array([10]), "position"),
                               ([0.75], [0.875]))  # fmt: skip
    with pytest.raises(TypeError, match="p_mean"):
        DecayingMixedStrategy(stub, p_mean=0.5)  # policy fields go through policy= only
