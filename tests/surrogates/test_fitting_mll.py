"""Tests of engage.surrogates.fitting.mll: the weight-space likelihood and its derivatives."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from dense_gp import exact_log_marginal
from weight_space_data import (
    D_BOUNDS,
    FIELDS,
    FIT_B,
    FIT_C,
    T_BOUNDS,
    bernoulli_data,
    stack,
    statistics,
    stats_of,
)

from engage.surrogates.bounds import DEFAULT_BOUNDS
from engage.surrogates.fitting import mll, newton, weight_space
from engage.surrogates.fitting.mll import mll_value_and_grad_batched, weight_space_mll
from engage.surrogates.hilbert import (
    FITTED_BASIS,
    PAPER_BASIS,
    HilbertBasis,
    SufficientStatistics,
    hyperparameter_tensor,
)
from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS

GRID_TIMES = np.array([0.0, 0.25, 3.0, 6.0, 9.5, 11.75, 12.0])
GRID_DISTANCES = np.linspace(0.0, 5.0, 51)


def autograd_mll(s: SufficientStatistics, theta: torch.Tensor):
    def mll(t: torch.Tensor) -> torch.Tensor:
        return weight_space_mll(s, torch.cat([t[:5].exp(), t[5:]]))

    return mll


#: Eight models: sizes 30 ... 1500, log-hyperparameters across (and at the corners of) the box.
SIZES = [30, 75, 150, 300, 500, 800, 1100, 1500]
THETAS = torch.tensor(
    [
        [0.0, 0.0, -0.7, -0.7, -1.8, 0.5],
        [1.386, 1.386, -6.9, -6.9, 0.0, -1.0],
        [0.7, 1.1, -3.0, -1.5, -1.7, 0.3],
        [0.2, 0.5, -2.0, -2.5, -1.6, 0.1],
        [1.0, 0.3, 0.69, -6.0, -4.6, 2.0],
        [0.4, 0.4, -2.8, -2.8, -2.1, 0.5],
        [0.05, 1.3, -1.0, 0.5, -1.75, 0.45],
        [1.2, 0.1, -4.0, -3.0, -1.0, 0.0],
    ],
    dtype=torch.float64,
)


@pytest.fixture(scope="module")
def eight_models():
    basis = HilbertBasis(FITTED_BASIS, T_BOUNDS, D_BOUNDS)
    return statistics(basis, [bernoulli_data(n, seed=40 + k) for k, n in enumerate(SIZES)])


# -- the batched objective -------------------------------------------------------------------


def test_value_and_gradient_equal_autograd_of_the_definition(eight_models):
    singles, stats = eight_models
    value, grad, ok = mll.mll_value_and_grad_batched(THETAS, stats)
    assert ok.all()
    for k, s in enumerate(singles):
        theta = THETAS[k].clone().requires_grad_(True)
        auto = autograd_mll(s, theta)(theta)
        (auto_grad,) = torch.autograd.grad(auto, theta)
        scale = np.abs(auto_grad.numpy()).max()
        assert abs(float(value[k]) - float(auto)) <= 1e-10 * abs(float(auto))
        np.testing.assert_allclose(grad[k].numpy(), auto_grad.numpy(), rtol=1e-9, atol=1e-9 * scale)


def test_subsets_chunks_and_the_hessian_variant_agree(eight_models):
    _, stats = eight_models
    value, grad, _ = mll.mll_value_and_grad_batched(THETAS, stats)
    index = torch.tensor([6, 1, 3])
    v_sub, g_sub, ok_sub = mll.mll_value_and_grad_batched(
        THETAS[index], stats, index=index, chunk_size=2
    )
    assert ok_sub.all()
    np.testing.assert_allclose(v_sub.numpy(), value[index].numpy(), rtol=1e-13)
    np.testing.assert_allclose(g_sub.numpy(), grad[index].numpy(), rtol=1e-11, atol=1e-9)
    v_h, g_h, _, ok_h = mll.mll_value_grad_and_hessian_batched(THETAS, stats, chunk_size=3)
    assert ok_h.all()
    np.testing.assert_allclose(v_h.numpy(), value.numpy(), rtol=1e-10)
    scale = grad.abs().amax(-1, keepdim=True).numpy()
    assert np.all(np.abs(g_h.numpy() - grad.numpy()) <= 1e-10 * scale)
    # the statistics are left as they were (the matrix factorised is a copy)
    _, again = statistics(
        stats.basis, [bernoulli_data(n, seed=40 + k) for k, n in enumerate(SIZES)]
    )
    assert torch.equal(again.gram, stats.gram)


def test_hessian_equals_autograd(eight_models):
    singles, stats = eight_models
    _, _, hess, ok = mll.mll_value_grad_and_hessian_batched(THETAS, stats)
    assert ok.all()
    for k in (0, 2, 4, 7):
        auto = torch.autograd.functional.hessian(autograd_mll(singles[k], THETAS[k]), THETAS[k])
        scale = float(auto.abs().max())
        np.testing.assert_allclose(hess[k].numpy(), auto.numpy(), rtol=1e-8, atol=1e-9 * scale)


def test_a_model_that_is_not_positive_definite_is_flagged_and_isolated(eight_models):
    singles, stats = eight_models
    broken = SufficientStatistics(
        stats.basis,
        -1e6 * torch.eye(stats.basis.n_features, dtype=torch.float64),
        *(getattr(singles[2], f) for f in FIELDS[1:]),
    )
    mixed = stack([singles[0], broken, singles[3]])
    theta = THETAS[[0, 2, 3]]
    value, grad, ok = mll.mll_value_and_grad_batched(theta, mixed)
    assert ok.tolist() == [True, False, True]
    assert value[1] == -np.inf and torch.isnan(grad[1]).all()
    ref, ref_grad, _ = mll.mll_value_and_grad_batched(
        THETAS[[0, 3]], stack([singles[0], singles[3]])
    )
    torch.testing.assert_close(value[[0, 2]], ref, rtol=1e-13, atol=0.0)
    torch.testing.assert_close(grad[[0, 2]], ref_grad, rtol=1e-12, atol=1e-9)
    v_h, _, _, ok_h = mll.mll_value_grad_and_hessian_batched(theta, mixed)
    assert ok_h.tolist() == [True, False, True] and v_h[1] == -np.inf
    # and a fit: the broken model fails at its start, the others are fitted
    low, high = (torch.from_numpy(b) for b in weight_space.optimiser_box(DEFAULT_BOUNDS))
    result = newton.fit_batched(mixed, theta, low, high)
    assert result.failed.tolist() == [False, True, False]
    assert result.messages[0][0] == 1
    assert torch.equal(result.theta[1], torch.minimum(torch.maximum(theta[1], low), high))
    assert torch.all(result.mll_final[[0, 2]] > result.mll_initial[[0, 2]])


# -- the definition against the dense exact GP -----------------------------------------------


@pytest.mark.parametrize(
    ("hp", "config", "tolerance"),
    [
        (PAPER_HYPERPARAMETERS, PAPER_BASIS, 1e-4),
        (FIT_C, FITTED_BASIS, 1e-6),
        (FIT_B, FITTED_BASIS, 1e-6),
    ],
    ids=["paper", "fit-C", "fit-B"],
)
def test_weight_space_mll_matches_exact_gp(hp, config, tolerance):
    x, y = bernoulli_data(1000, seed=12)
    stats = stats_of(config, x, y)
    value = float(weight_space_mll(stats, hyperparameter_tensor(hp)))
    exact = exact_log_marginal(x, y, hp)
    assert abs(value - exact) < tolerance * abs(exact), (value, exact)
    # and exactly the dense finite-basis likelihood log N(y | c, Phi Lambda Phi' + s2 I)
    phi = stats.basis.features(torch.tensor(x[:, 0]), torch.tensor(x[:, 1])).numpy()
    lam = np.exp(stats.basis.log_spectral_density(hyperparameter_tensor(hp)).numpy())
    k = (phi * lam) @ phi.T + hp.noise_variance * np.eye(len(y))
    chol = np.linalg.cholesky(k)
    r = np.linalg.solve(chol, y - hp.mean_constant)
    dense = -0.5 * r @ r - np.log(np.diag(chol)).sum() - 0.5 * len(y) * math.log(2 * math.pi)
    assert abs(value - dense) < 1e-10 * abs(dense)


def test_weight_space_mll_is_batched_and_its_gradient_matches_closed_form():
    configs = [bernoulli_data(300, seed=s) for s in (13, 14)]
    basis = HilbertBasis(PAPER_BASIS, T_BOUNDS, D_BOUNDS)
    singles = [
        SufficientStatistics.from_data(basis, torch.tensor(x), torch.tensor(y)) for x, y in configs
    ]
    stacked = SufficientStatistics(
        basis,
        *(
            torch.stack([getattr(s, f) for s in singles])
            for f in ("gram", "phi_y", "phi_one", "yy", "sum_y", "n")
        ),
    )
    theta = torch.tensor(
        [[0.7, 1.1, -3.0, -1.5, -1.7, 0.3], [0.2, 0.5, -2.0, -2.5, -1.6, 0.1]],
        dtype=torch.float64,
        requires_grad=True,
    )
    hp = torch.cat([theta[:, :5].exp(), theta[:, 5:]], dim=1)
    values = weight_space_mll(stacked, hp)
    values.sum().backward()
    for k, s in enumerate(singles):
        single = weight_space_mll(s, hp[k].detach())
        assert float(values[k].detach()) == pytest.approx(float(single), rel=1e-13)
        value, grad, ok = mll_value_and_grad_batched(theta[k : k + 1].detach(), s.flatten())
        assert bool(ok[0])
        assert float(value[0]) == pytest.approx(float(values[k].detach()), rel=1e-12)
        np.testing.assert_allclose(grad[0].numpy(), theta.grad[k].numpy(), rtol=1e-8, atol=1e-8)
