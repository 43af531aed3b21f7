"""Tests of engage.surrogates.hilbert.bernoulli: the probit learner, by assumed-density filtering.

The update is checked three ways, from the most to the least exact:

- one trial: ADF *is* exact moment matching, so the latent posterior after one trial equals the
  tilted distribution's moments, computed by 1-D quadrature (to 1e-9);
- a few trials: the exact posterior of the same finite-basis model by importance sampling;
- a few hundred trials: GPyTorch's variational probit GP (``ApproximateGP`` +
  ``BernoulliLikelihood``) with the same kernel, fitted by maximising the ELBO.
"""

from __future__ import annotations

import math
from dataclasses import replace

import gpytorch
import numpy as np
import pytest
import torch
from scipy.special import log_ndtr, ndtr

from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies.mixed import PaperMixedStrategy
from engage.strategies.thompson import ThompsonStrategy
from engage.strategies.ucb import UCBStrategy
from engage.surrogates import make_bernoulli_surrogate
from engage.surrogates.fitting import refit
from engage.surrogates.hilbert import PAPER_BASIS, HilbertBasis, hyperparameter_tensor
from engage.surrogates.hilbert.bernoulli import (
    BERNOULLI_FITTED,
    BERNOULLI_PAPER,
    BernoulliHilbertGP,
)
from engage.surrogates.hyperparameters import GPHyperparameters
from engage.surrogates.presets import LearnerConfig
from engage.surrogates.reference import exact_settings
from engage.system.errors import ConfigError

T_BOUNDS = (0.0, 12.0)
D_BOUNDS = (0.0, 5.0)
GRID = np.linspace(*D_BOUNDS, 26)
TIMES = np.linspace(*T_BOUNDS, 13)
#: The paper's kernel with a non-zero prior mean, so the constant ``c`` is exercised everywhere.
HP = replace(BERNOULLI_PAPER, mean_constant=0.2)


def latent_truth(t, d):
    """A smooth latent surface: best at ``d = 1.5`` m, better in the afternoon."""
    return 1.5 * np.exp(-((d - 1.5) ** 2) / (2 * 0.8**2)) - 0.6 + 0.5 * np.sin(t / 2.0)


def binary_data(n, seed):
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(*T_BOUNDS, n), rng.uniform(*D_BOUNDS, n)])
    y = (rng.random(n) < ndtr(latent_truth(x[:, 0], x[:, 1]))).astype(float)
    return x, y


def fit_one(x, y, hp=HP, basis=PAPER_BASIS):
    """One model fed the trials one by one, in order."""
    gp = BernoulliHilbertGP(hp, basis=basis)
    gp.start(1, 1, T_BOUNDS, D_BOUNDS)
    for i in range(len(y)):
        gp.observe(
            np.zeros(1, int), x[i : i + 1, 0], x[i : i + 1, 1], y[i : i + 1], np.ones(1, bool)
        )
    return gp


def probability_table(gp):
    """Predictive probabilities of model (0, 0) on ``TIMES x GRID``, flattened time-major."""
    return np.concatenate([gp.predict_probability(np.array([t]), GRID)[0, 0] for t in TIMES])


def table_points():
    tg, dg = np.meshgrid(TIMES, GRID, indexing="ij")
    return np.column_stack([tg.ravel(), dg.ravel()])


def prior_variances(hp=HP):
    basis = HilbertBasis(PAPER_BASIS, T_BOUNDS, D_BOUNDS)
    return basis, torch.exp(basis.log_spectral_density(hyperparameter_tensor(hp))).numpy()


# -- the update against exact answers ---------------------------------------------------------


@pytest.mark.parametrize(
    ("c", "y"), [(0.2, 1.0), (0.2, 0.0), (8.0, 0.0), (-60.0, 1.0), (-600.0, 1.0)]
)
def test_one_trial_is_exact_moment_matching(c, y):
    """After one trial ADF's Gaussian has the tilted distribution's exact mean and variance.

    With ``f_1`` the latent at the trial, ``p(f_1 | y) ~ Phi(s f_1) N(f_1 | c, v_1)`` (moments by
    quadrature, in log space so ``z = -424`` works); every other ``f*`` is jointly Gaussian with
    ``f_1`` under the prior, so its posterior mean and variance follow by linear regression on
    ``f_1``. ``(c, y) = (8, 0)``, ``(-60, 1)``, ``(-600, 1)`` put ``z`` at -5.6, -42 and -424 (the
    last two in the asymptotic branch of the moments).
    """
    hp = replace(HP, mean_constant=c)
    basis, lam = prior_variances(hp)
    x1 = np.array([[4.0, 2.0]])
    gp = fit_one(x1, np.array([y]), hp)
    x_test = np.array([[4.0, 2.0], [4.5, 1.0], [9.0, 4.0], [0.0, 5.0]])
    mean, var = gp.predict_points(x_test[None, None])

    phi = basis.features(torch.tensor(x_test[:, 0]), torch.tensor(x_test[:, 1])).numpy()
    k = (phi * lam) @ phi.T  # the finite-basis prior covariance
    v1, s = k[0, 0], 2.0 * y - 1.0
    sd = math.sqrt(v1)
    f = np.linspace(min(c, 0.0) - 15 * sd, max(c, 0.0) + 15 * sd, 400_001)  # covers the tilt
    log_w = log_ndtr(s * f) - 0.5 * (f - c) ** 2 / v1
    w = np.exp(log_w - log_w.max())
    w /= w.sum()
    m1 = w @ f
    s1 = w @ (f - m1) ** 2
    gain = k[0] / v1
    np.testing.assert_allclose(mean[0, 0], c + gain * (m1 - c), rtol=0, atol=1e-9)
    np.testing.assert_allclose(var[0, 0], np.diag(k) - gain * k[0] + gain**2 * s1, atol=1e-9)
    # the evidence of one trial is exact too: P(y) = Phi(s c / sqrt(1 + v_1))
    np.testing.assert_allclose(gp.log_evidence[0, 0], log_ndtr(s * c / math.sqrt(1 + v1)))


def test_agrees_with_importance_sampling_of_the_exact_posterior():
    """20 trials: ADF against the exact posterior of the same model, by importance sampling.

    Proposal = the weight prior (independent of ADF), 200 000 draws; the effective sample size
    is about 2000 and the Monte-Carlo standard error of each probability at most 0.006.
    Measured: max |ADF - exact| = 0.013, mean 0.0045; the log evidence agrees to 0.03.
    Tolerances 0.02 (max) and 0.007 (mean): the measured error plus the Monte-Carlo error. Broken
    updates fail them (measured): no covariance step 0.059 / 0.014, covariance step halved
    0.035 / 0.010, no ``sqrt(1 + v)`` in ``z`` 0.024 / 0.008 or in the mean step 0.077 / 0.043,
    lengthscales 1.3 instead of 1 0.071 / 0.028. (The one-trial test pins the formulas at 1e-9;
    this one checks the approximation as a whole.)
    """
    x, y = binary_data(20, seed=0)
    gp = fit_one(x, y)
    basis, lam = prior_variances()
    rng = np.random.default_rng(1)
    draws = rng.standard_normal((200_000, len(lam))) * np.sqrt(lam)
    phi = basis.features(torch.tensor(x[:, 0]), torch.tensor(x[:, 1])).numpy()
    log_w = log_ndtr((2 * y - 1) * (HP.mean_constant + draws @ phi.T)).sum(1)
    w = np.exp(log_w - log_w.max())
    log_z = log_w.max() + math.log(w.mean())
    w /= w.sum()
    assert 1.0 / (w @ w) > 1000  # effective sample size: the reference is meaningful
    pts = table_points()
    phi_g = basis.features(torch.tensor(pts[:, 0]), torch.tensor(pts[:, 1])).numpy()
    exact = w @ ndtr(HP.mean_constant + draws @ phi_g.T)
    diff = np.abs(probability_table(gp) - exact)
    assert diff.max() < 0.02 and diff.mean() < 0.007, (diff.max(), diff.mean())
    assert abs(gp.log_evidence[0, 0] - log_z) < 0.1


class VariationalProbitGP(gpytorch.models.ApproximateGP):
    """GPyTorch's variational probit GP with the paper's additive kernel, hyperparameters fixed."""

    def __init__(self, inducing: torch.Tensor, hp: GPHyperparameters):
        distribution = gpytorch.variational.CholeskyVariationalDistribution(inducing.shape[0])
        strategy = gpytorch.variational.VariationalStrategy(
            self, inducing, distribution, learn_inducing_locations=False
        )
        super().__init__(strategy)
        kernels = gpytorch.kernels
        self.mean_module = gpytorch.means.ConstantMean()
        self.covar_module = kernels.ScaleKernel(
            kernels.RBFKernel(active_dims=[0])
        ) + kernels.ScaleKernel(kernels.RBFKernel(active_dims=[1]))
        self.initialize(
            **{
                "mean_module.constant": hp.mean_constant,
                "covar_module.kernels.0.base_kernel.lengthscale": hp.time_lengthscale_h,
                "covar_module.kernels.0.outputscale": hp.time_outputscale,
                "covar_module.kernels.1.base_kernel.lengthscale": hp.distance_lengthscale_m,
                "covar_module.kernels.1.outputscale": hp.distance_outputscale,
            }
        )
        self.mean_module.requires_grad_(False)
        self.covar_module.requires_grad_(False)

    def forward(self, x):
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


def variational_probabilities(x, y, hp, x_test):
    """Fit only the variational parameters (ELBO, L-BFGS to convergence); ``P(y* = 1)``."""
    with exact_settings():
        train_x, train_y = torch.tensor(x), torch.tensor(y)
        model = VariationalProbitGP(train_x.clone(), hp).double()
        likelihood = gpytorch.likelihoods.BernoulliLikelihood().double()
        elbo = gpytorch.mlls.VariationalELBO(likelihood, model, num_data=len(y))
        params = [p for p in model.parameters() if p.requires_grad]
        optimizer = torch.optim.LBFGS(
            params,
            max_iter=1000,
            tolerance_grad=1e-9,
            tolerance_change=1e-12,
            history_size=50,
            line_search_fn="strong_wolfe",
        )

        def closure():
            optimizer.zero_grad()
            loss = -elbo(model(train_x), train_y)
            loss.backward()
            return loss

        model.train()
        likelihood.train()
        optimizer.step(closure)
        gradient = max(p.grad.abs().max().item() for p in params)
        assert gradient < 1e-3, f"ELBO not converged: largest gradient {gradient}"
        model.eval()
        likelihood.eval()
        with torch.no_grad():
            return likelihood(model(torch.tensor(x_test))).mean.numpy()


def test_agrees_with_gpytorch_variational_probit_gp():
    """250 trials: ADF against GPyTorch's ``ApproximateGP`` + ``BernoulliLikelihood`` (VI).

    Inducing points are all the training inputs (not learned), so VI's only approximation is its
    Gaussian posterior; ADF's are its Gaussian posterior, one pass in order, and the Hilbert basis
    (3e-6 error on the kernel). Both approximate the same exact posterior; against elliptical
    slice sampling of it (100 000 draws, two such data sets) ADF is off by max 0.012-0.017 /
    mean 0.004, VI by max 0.007 / mean 0.002. Measured ADF vs VI on this data set: max 0.009,
    mean 0.003 (over 9 data sets with n = 200-300: max 0.006-0.017, mean 0.003-0.006).
    Tolerances 0.02 (max) and 0.007 (mean), on a grid where the probability ranges 0.1-0.9.
    Broken updates fail them (measured): no covariance step 0.36 / 0.11, covariance step halved
    0.12 / 0.04, no ``sqrt(1 + v)`` in ``z`` 0.029 / 0.011 or in the mean step 0.027 / 0.009,
    lengthscales 1.3 instead of 1 0.081 / 0.025.
    """
    x, y = binary_data(250, seed=0)
    gp = fit_one(x, y)
    reference = variational_probabilities(x, y, HP, table_points())
    ours = probability_table(gp)
    diff = np.abs(ours - reference)
    assert reference.min() < 0.25 and reference.max() > 0.75  # a surface worth comparing
    assert diff.max() < 0.02 and diff.mean() < 0.007, (diff.max(), diff.mean())


# -- batching, replay, determinism -------------------------------------------------------------


def random_run(gp, n_steps, seed, n_replicates=4, n_positions=3):
    rng = np.random.default_rng(seed)
    steps = []
    for _ in range(n_steps):
        steps.append(
            (
                rng.integers(0, n_positions, n_replicates),
                rng.uniform(*T_BOUNDS, n_replicates),
                rng.uniform(*D_BOUNDS, n_replicates),
                (rng.random(n_replicates) < 0.4).astype(float),
                rng.random(n_replicates) < 0.8,
            )
        )
    gp.start(n_replicates, n_positions, T_BOUNDS, D_BOUNDS)
    for step in steps:
        gp.observe(*step)
    return steps


def test_batched_equals_unbatched():
    batched = BernoulliHilbertGP(HP, basis=PAPER_BASIS)
    steps = random_run(batched, 60, seed=3)
    times = np.array([1.0, 5.0, 8.5, 11.0])
    mean, var = batched.predict_grid(times, GRID)
    prob = batched.predict_probability(times, GRID)
    for b in range(4):
        single = BernoulliHilbertGP(HP, basis=PAPER_BASIS)
        single.start(1, 3, T_BOUNDS, D_BOUNDS)
        for pos, t, d, y, active in steps:
            sl = slice(b, b + 1)
            single.observe(pos[sl], t[sl], d[sl], y[sl], active[sl])
        m1, v1 = single.predict_grid(times[b : b + 1], GRID)
        np.testing.assert_allclose(m1[0], mean[b], rtol=0, atol=1e-12)
        np.testing.assert_allclose(v1[0], var[b], rtol=0, atol=1e-12)
        np.testing.assert_allclose(single.predict_probability(times[b : b + 1], GRID)[0], prob[b])
        np.testing.assert_array_equal(single.n_observations[0], batched.n_observations[b])
        np.testing.assert_allclose(single.log_evidence[0], batched.log_evidence[b], atol=1e-12)


def test_same_inputs_same_results():
    a, b = BernoulliHilbertGP(HP, basis=PAPER_BASIS), BernoulliHilbertGP(HP, basis=PAPER_BASIS)
    random_run(a, 30, seed=4)
    random_run(b, 30, seed=4)
    times = np.full(4, 6.0)
    np.testing.assert_array_equal(a.joint_grid(times, GRID)[1], b.joint_grid(times, GRID)[1])


def test_set_hyperparameters_replays_the_trials_in_order():
    gp = BernoulliHilbertGP(HP, basis=PAPER_BASIS)
    steps = random_run(gp, 50, seed=5)
    times = np.array([2.0, 4.0, 6.0, 8.0])
    online = gp.predict_grid(times, GRID)  # also caches the grid, which the replay must rebuild
    evidence = gp.log_evidence
    gp.set_hyperparameters(gp.hyperparameters())
    for got, want in zip(gp.predict_grid(times, GRID), online, strict=True):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(gp.log_evidence, evidence, atol=1e-12)

    # new hyperparameters: as if the trials had been seen with them from the start
    other = replace(HP, time_lengthscale_h=1.5, distance_outputscale=0.3, mean_constant=-0.1)
    hps = gp.hyperparameters()
    hps[1][2] = other
    gp.set_hyperparameters(hps)
    fresh = BernoulliHilbertGP(HP, basis=PAPER_BASIS)
    fresh.start(4, 3, T_BOUNDS, D_BOUNDS)
    fresh.set_hyperparameters(hps)
    for step in steps:
        fresh.observe(*step)
    for got, want in zip(
        gp.predict_grid(times, GRID), fresh.predict_grid(times, GRID), strict=True
    ):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert gp.hyperparameters()[1][2] == other and gp.hyperparameters()[0][0] == HP

    # ADF depends on the order, so the replay must keep it: the reversed order differs
    x, y = gp.training_data(1, 2)
    assert len(y) == gp.n_observations[1, 2] > 5
    forward, backward = fit_one(x, y, other), fit_one(x[::-1], y[::-1], other)
    np.testing.assert_allclose(
        forward.predict_grid(times[1:2], GRID)[0][0, 0], gp.predict_grid(times, GRID)[0][1, 2]
    )
    gap = np.abs(
        forward.predict_grid(times[1:2], GRID)[0] - backward.predict_grid(times[1:2], GRID)[0]
    )
    assert gap.max() > 1e-6


def test_training_data_in_order():
    gp = BernoulliHilbertGP(HP, basis=PAPER_BASIS)
    steps = random_run(gp, 20, seed=6)
    x, y = gp.training_data(2, 1)
    rows = [(t[2], d[2], yy[2]) for pos, t, d, yy, act in steps if act[2] and pos[2] == 1]
    np.testing.assert_array_equal(np.column_stack([x, y]), np.array(rows))
    empty = BernoulliHilbertGP(HP, basis=PAPER_BASIS)
    empty.start(1, 1, T_BOUNDS, D_BOUNDS)
    assert empty.training_data(0, 0)[0].shape == (0, 2)


# -- what the strategies see -------------------------------------------------------------------


def test_prior_and_probabilities_in_unit_interval():
    gp = make_bernoulli_surrogate("paper")
    gp.start(2, 3, T_BOUNDS, D_BOUNDS)
    np.testing.assert_allclose(gp.predict_probability(np.array([1.0, 7.0]), GRID), 0.5)
    _, var = gp.predict_grid(np.array([1.0, 7.0]), GRID)
    np.testing.assert_allclose(var, 1.0, atol=1e-5)  # latent prior sd 1 (s_t + s_d)
    # 300 successes at one point and 300 failures at another: near 1 and 0, but inside (0, 1)
    for _ in range(300):
        gp.observe(np.array([0, 0]), np.array([3.0, 3.0]), np.array([1.0, 4.0]),
                   np.array([1.0, 0.0]), np.array([True, True]))  # fmt: skip
    prob = gp.predict_probability(np.array([3.0, 3.0]), GRID)
    assert np.all((prob > 0.0) & (prob < 1.0)) and np.all(np.isfinite(prob))
    assert prob[0, 0, 5] > 0.97 and prob[1, 0, 20] < 0.03  # d = 1 m and 4 m


def test_learns_where_the_peak_is():
    """400 trials from ``Phi(-1.5 + 1.5 exp(-(t - 6)^2 / 8) + 1.5 exp(-(d - 2)^2))``: an additive
    latent surface peaked at ``(6 h, 2 m)`` with ``P = 0.93`` there and 0.07 in the far corner.
    With seed 0 the model puts its mean's argmax within 0.4 m of the peak, and its predictive
    probability there well above that far from it."""
    rng = np.random.default_rng(0)
    gp = BernoulliHilbertGP(BERNOULLI_PAPER, basis=PAPER_BASIS)
    gp.start(1, 1, T_BOUNDS, D_BOUNDS)
    early = None
    for i in range(400):
        t, d = rng.uniform(*T_BOUNDS), rng.uniform(*D_BOUNDS)
        f = -1.5 + 1.5 * math.exp(-((t - 6) ** 2) / 8) + 1.5 * math.exp(-((d - 2) ** 2))
        y = float(rng.random() < ndtr(f))
        gp.observe(np.zeros(1, int), np.array([t]), np.array([d]), np.array([y]), np.ones(1, bool))
        if i == 19:
            early = gp.predict_probability(np.array([6.0]), GRID)[0, 0]
    prob = gp.predict_probability(np.array([6.0]), GRID)[0, 0]
    mean, _ = gp.predict_grid(np.array([6.0]), GRID)
    assert abs(GRID[np.argmax(mean[0, 0])] - 2.0) <= 0.4
    assert np.argmax(mean[0, 0]) == np.argmax(prob)  # argmax of f = argmax of P(y = 1)
    far = gp.predict_probability(np.array([0.5]), GRID)[0, 0][-1]
    peak = prob[np.argmin(np.abs(GRID - 2.0))]
    assert peak > 0.75 and far < 0.3 and peak - far > 0.5, (peak, far)  # measured 0.85, 0.21
    assert peak > early[np.argmin(np.abs(GRID - 2.0))] + 0.1  # it rose with the data


def test_shapes_and_joint_posterior():
    gp = BernoulliHilbertGP(HP, basis=PAPER_BASIS)
    random_run(gp, 40, seed=7)
    times, grid = np.array([1.0, 4.0, 7.0, 10.0]), np.linspace(0.0, 5.0, 51)
    mean, var = gp.predict_grid(times, grid)
    jmean, cov = gp.joint_grid(times, grid)
    for a in (mean, var, jmean, gp.predict_probability(times, grid)):
        assert isinstance(a, np.ndarray) and a.shape == (4, 3, 51) and a.dtype == np.float64
    assert cov.shape == (4, 3, 51, 51)
    np.testing.assert_allclose(jmean, mean, atol=1e-12)
    np.testing.assert_allclose(np.diagonal(cov, axis1=-2, axis2=-1), var, atol=1e-12)
    np.testing.assert_allclose(cov, np.swapaxes(cov, -1, -2), atol=1e-14)
    eigenvalues = np.linalg.eigvalsh(cov)
    assert eigenvalues.min() > -1e-10 * eigenvalues.max()
    # arbitrary points agree with the grid
    x = np.stack(np.broadcast_arrays(times[:, None, None], grid[None, None, :]), -1)
    x = np.broadcast_to(x, (4, 3, 51, 2))
    pmean, pvar = gp.predict_points(x)
    np.testing.assert_allclose(pmean, mean, atol=1e-12)
    np.testing.assert_allclose(pvar, var, atol=1e-12)
    np.testing.assert_allclose(gp.joint_points(x[:, :, :5])[1], cov[..., :5, :5], atol=1e-12)
    # weight-space draws: z = 0 is the mean; the empirical covariance matches
    z = np.random.default_rng(0).standard_normal((4000, 4, 3, gp.n_features))
    np.testing.assert_allclose(gp.sample_grid(times, grid, 0 * z[0]), mean, atol=1e-12)
    draws = gp.sample_grid(times, grid, z)
    assert draws.shape == (4000, 4, 3, 51)
    np.testing.assert_allclose(draws.var(0), var, rtol=0.1)


@pytest.mark.parametrize("strategy", [ThompsonStrategy, UCBStrategy, PaperMixedStrategy])
def test_runs_under_every_strategy(paper_world, strategy):
    learner = LearnerConfig(preset="fitted")  # its daily refit calls the learner's no-op fit
    s = strategy(make_bernoulli_surrogate("fitted"), learner=learner, n_grid=21)
    log = simulate(paper_world, s, SimulationConfig(n_days=2, n_replicates=2, seed=0))
    assert len(log) > 50 and log["distance_m"].between(0, 5).all()
    assert s.surrogate_.n_observations.sum() == len(log)
    assert s.surrogate_.hyperparameters()[0][0] == BERNOULLI_FITTED


def test_fit_is_a_no_op():
    gp = make_bernoulli_surrogate("paper")
    random_run(gp, 20, seed=8, n_replicates=2)
    before = gp.predict_grid(np.array([3.0, 9.0]), GRID)
    refit(gp)
    after = gp.predict_grid(np.array([3.0, 9.0]), GRID)
    np.testing.assert_array_equal(before[0], after[0])
    assert gp.hyperparameters()[1][2] == BERNOULLI_PAPER


# -- configuration and bad inputs --------------------------------------------------------------


def test_factory():
    paper = make_bernoulli_surrogate("paper", "fast")
    assert paper.initial_hyperparameters == BERNOULLI_PAPER
    paper.start(1, 1, T_BOUNDS, D_BOUNDS)
    assert paper.basis_.config == PAPER_BASIS  # its spec, resolved on the paper's domain
    fitted = make_bernoulli_surrogate("fitted")
    fitted.start(1, 1, T_BOUNDS, D_BOUNDS)
    assert fitted.hyperparameters()[0][0] == BERNOULLI_FITTED
    assert fitted.n_features < PAPER_BASIS.n_features  # sized for the fixed lengthscales 2.24
    with pytest.raises(ConfigError, match="exact.*valid engine for likelihood 'bernoulli': fast"):
        make_bernoulli_surrogate("paper", "exact")
    with pytest.raises(ConfigError, match="unknown preset 'table1'.*paper, fitted"):
        make_bernoulli_surrogate("table1")
