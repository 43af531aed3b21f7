"""Thompson sampling against closed forms and BoTorch's MaxPosteriorSampling.

Frequencies use ``n = 20000`` draws with fixed seeds and pass within 4 binomial standard
deviations (of one proportion, or of the difference of two independent proportions).
"""

import numpy as np
import pytest
import torch
from botorch.generation.sampling import MaxPosteriorSampling
from botorch.models.model import Model
from botorch.posteriors.gpytorch import GPyTorchPosterior
from gpytorch.distributions import MultivariateNormal
from scipy.stats import norm

from engage.simulation import SimulationConfig, simulate
from engage.strategies.thompson import ThompsonStrategy, robust_cholesky
from engage.surrogates.exact import ExactIncrementalGP

N = 20000
P_BEST = norm.cdf((0.5 - 0.4) / np.sqrt(0.1**2 + 0.2**2))  # P(N(.5, .1^2) > N(.4, .2^2))


def _uniforms(strategy, seed, n=N):
    return np.random.default_rng(seed).random((n, strategy.n_uniforms))


def _within(count, n, p, sigmas=4.0):
    return abs(count / n - p) <= sigmas * np.sqrt(p * (1 - p) / n)


def test_two_distances_chosen_with_their_probability_of_being_best(paper_world, make_stub):
    mean = np.array([[0.5, 0.4], [-100.0, -100.0], [-100.0, -100.0]])
    var = np.array([[0.1**2, 0.2**2], [1e-4, 1e-4], [1e-4, 1e-4]])
    strategy = ThompsonStrategy(make_stub(mean, var=var), n_grid=2)
    strategy.start(paper_world, N)
    u = _uniforms(strategy, 11)
    position = strategy.choose_position(np.zeros(N), u)
    assert (position.value == 0).all()
    distance = strategy.choose_distance(position.value, np.zeros(N), u)
    assert _within((distance.value == 0.0).sum(), N, P_BEST)
    assert np.isnan(distance.probability).all() and (distance.branch == "thompson").all()
    assert np.isnan(position.probability).all() and (position.branch == "thompson").all()


def test_two_positions_chosen_with_their_probability_of_being_best(paper_world, make_stub):
    # Each position's two grid values are perfectly correlated (a singular covariance).
    mean = np.array([[0.5, 0.5], [0.4, 0.4], [-100.0, -100.0]])
    cov = np.array([0.1**2 * np.ones((2, 2)), 0.2**2 * np.ones((2, 2)), 1e-4 * np.eye(2)])
    strategy = ThompsonStrategy(make_stub(mean, cov=cov), n_grid=2)
    strategy.start(paper_world, N)
    position = strategy.choose_position(np.zeros(N), _uniforms(strategy, 12))
    assert _within((position.value == 0).sum(), N, P_BEST)
    assert (position.value != 2).all()


class _FixedPosterior(Model):
    """A BoTorch model whose posterior on candidate ``i`` (column 0 of X) is a fixed MVN."""

    def __init__(self, mean, cov):
        super().__init__()
        self.mean, self.cov = torch.as_tensor(mean), torch.as_tensor(cov)

    @property
    def num_outputs(self):
        return 1

    def posterior(self, X, output_indices=None, observation_noise=False, posterior_transform=None):
        i = X[..., 0].long()
        return GPyTorchPosterior(MultivariateNormal(self.mean[i], self.cov[i][..., i]))


def _correlated_stub_arrays():
    grid = np.linspace(0.0, 5.0, 4)
    rbf = np.exp(-((grid[:, None] - grid[None, :]) ** 2) / 8.0)
    mean = np.array([[0.5, 0.55, 0.5, 0.4], [0.45, 0.5, 0.6, 0.5], [0.3, 0.3, 0.3, 0.7]])
    cov = np.stack([s * rbf + 1e-3 * np.eye(4) for s in (0.01, 0.02, 0.05)])
    return mean, cov


def test_choice_frequencies_agree_with_botorch_max_posterior_sampling(paper_world, make_stub):
    mean, cov = _correlated_stub_arrays()
    n_pos, n_grid = mean.shape
    strategy = ThompsonStrategy(make_stub(mean, cov=cov), n_grid=n_grid)
    strategy.start(paper_world, N)
    u = _uniforms(strategy, 13)
    position = strategy.choose_position(np.zeros(N), u).value
    distance = strategy.choose_distance(position, np.zeros(N), u).value
    ours = np.bincount(position * n_grid + np.rint(distance / (5.0 / 3)).astype(int), minlength=12)

    # BoTorch: MaxPosteriorSampling over the P x G candidates, block-diagonal joint posterior.
    joint = np.zeros((12, 12))
    for p in range(n_pos):
        joint[p * n_grid : (p + 1) * n_grid, p * n_grid : (p + 1) * n_grid] = cov[p]
    model = _FixedPosterior(mean.reshape(-1), joint)
    candidates = torch.stack([torch.arange(12.0), torch.zeros(12)], -1).double()
    with torch.random.fork_rng():
        torch.manual_seed(0)
        chosen = MaxPosteriorSampling(model)(candidates, num_samples=N)
    theirs = np.bincount(chosen[:, 0].long().numpy(), minlength=12)

    assert (ours > 200).sum() >= 4, "the stub should spread the choices over several cells"
    pooled = (ours + theirs) / (2 * N)
    tolerance = 4 * np.sqrt(pooled * (1 - pooled) * 2 / N) + 1e-12
    assert np.all(np.abs(ours - theirs) / N <= tolerance), (ours, theirs)


def test_draws_have_the_posterior_moments(paper_world, make_stub):
    mean, cov = _correlated_stub_arrays()
    strategy = ThompsonStrategy(make_stub(mean, cov=cov), n_grid=4)
    strategy.start(paper_world, N)
    f = strategy.sample_grid(np.zeros(N), _uniforms(strategy, 14))
    sd = np.sqrt(np.diagonal(cov, axis1=-2, axis2=-1))
    assert np.all(np.abs(f.mean(0) - mean) <= 4 * sd / np.sqrt(N))
    for p in range(3):
        np.testing.assert_allclose(np.cov(f[:, p].T), cov[p], atol=5 * cov[p].max() / np.sqrt(N))


def test_n_uniforms_and_reproducibility(paper_world, make_stub):
    mean, cov = _correlated_stub_arrays()
    strategy = ThompsonStrategy(make_stub(mean, cov=cov), n_grid=4)
    with pytest.raises(RuntimeError, match="start"):
        _ = strategy.n_uniforms
    strategy.start(paper_world, 30)
    assert strategy.n_uniforms == 4 + 3 * 4
    u = _uniforms(strategy, 15, n=30)
    a = strategy.choose_position(np.zeros(30), u).value
    np.testing.assert_array_equal(a, strategy.choose_position(np.zeros(30), u.copy()).value)
    with pytest.raises(ValueError, match="n_uniforms"):
        strategy.choose_position(np.zeros(30), u[:, :10])
    # Uniforms of exactly 0 (possible from Generator.random) give finite draws.
    assert np.isfinite(strategy.sample_grid(np.zeros(30), np.zeros_like(u))).all()


def test_robust_cholesky():
    rng = np.random.default_rng(16)
    a = rng.normal(size=(5, 4, 4))
    spd = a @ a.transpose(0, 2, 1) + np.eye(4)
    scale = np.diagonal(spd, axis1=1, axis2=2).mean(-1)[:, None, None]
    expected = np.linalg.cholesky(spd + 1e-10 * scale * np.eye(4))
    np.testing.assert_allclose(robust_cholesky(spd), expected, rtol=1e-12, atol=1e-14)

    grid = np.linspace(0, 5, 51)
    rbf = 0.5 * np.exp(-0.5 * (grid[:, None] - grid[None, :]) ** 2)  # numerically singular
    odd = np.diag([1.0, 1.0, -1e-3])  # not PSD: eigen-fallback
    for cov, tol in ((rbf, 1e-6), (np.zeros((3, 3)), 1e-12), (odd, 1e-3 + 1e-6)):
        root = robust_cholesky(cov)
        assert np.isfinite(root).all()
        np.testing.assert_allclose(root @ root.T, cov, atol=tol * max(np.abs(cov).max(), 1.0))


def test_simulation_with_the_exact_gp_is_reproducible(paper_world):
    config = SimulationConfig(n_days=1, n_replicates=2, seed=7)
    runs = [
        simulate(paper_world, ThompsonStrategy(ExactIncrementalGP(), n_grid=26), config)
        for _ in "ab"
    ]
    assert runs[0].equals(runs[1])
    log = runs[0]
    assert log["position_prob"].isna().all() and log["distance_density"].isna().all()
    assert np.isin(log["distance_m"], np.linspace(0, 5, 26)).all()
    assert log["position"].nunique() > 1, "Thompson sampling explores the positions"


def test_weight_space_draws_match_grid_draws(paper_world):
    """The fast engine's weight-space draw and a G x G Cholesky draw pick alike (4 sigma)."""
    from engage.surrogates import make_surrogate

    gp = make_surrogate("paper", "fast")
    gp.start(1, 3, paper_world.time_bounds_h, paper_world.distance_bounds_m)
    rng = np.random.default_rng(1)
    for _ in range(200):
        t = rng.uniform(0, 12, 1)
        gp.observe(
            rng.integers(0, 3, 1),
            t,
            rng.uniform(0, 5, 1),
            (rng.random(1) < 0.4) * 1.0,
            np.ones(1, bool),
        )

    class GridOnly:  # the same surrogate, without its weight-space sampler
        def __init__(self, inner):
            self.inner = inner

        def __getattr__(self, name):
            if name in ("sample_grid", "n_features") or name.startswith("__"):
                raise AttributeError(name)
            return getattr(self.__dict__["inner"], name)

    n = 4000
    counts = {}
    for label, surrogate in (("weights", gp), ("grid", GridOnly(gp))):
        strategy = ThompsonStrategy(gp, n_grid=11)
        strategy.start(paper_world, 1)
        strategy.surrogate_ = surrogate  # keep the trained state (start restarts a copy)
        u = np.random.default_rng(7).random((n, strategy.n_uniforms))
        chosen = [
            int(strategy.choose_position(np.array([3.9]), u[i : i + 1]).value[0]) for i in range(n)
        ]
        counts[label] = np.bincount(chosen, minlength=3) / n
    p = 0.5 * (counts["weights"] + counts["grid"])
    sigma = np.sqrt(2 * p * (1 - p) / n) + 1e-12
    assert np.all(np.abs(counts["weights"] - counts["grid"]) < 4 * sigma)
    assert counts["weights"].max() < 0.99  # the test is not trivial: choices do vary
