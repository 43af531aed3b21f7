"""The compiled rank-1 step and grid prediction against the same formulas in batched torch."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from engage.surrogates.hilbert.covariance_loops import (
    covariance_products,
    grid_moments,
    rank_one_update,
)


def _spd(rng: np.random.Generator, k: int, m: int) -> np.ndarray:
    a = rng.normal(size=(k, m, m))
    return a @ np.swapaxes(a, 1, 2) / m + 0.1 * np.eye(m)


@pytest.mark.parametrize(("k", "m", "n"), [(6, 5, 3), (450, 48, 150), (40, 17, 1)])
def test_the_rank_one_step_is_the_batched_torch_step(k, m, n):
    rng = np.random.default_rng(k + m)
    cov, mean = _spd(rng, k, m), rng.normal(size=(k, m))
    idx = rng.choice(k, size=n, replace=False)
    phi = rng.normal(size=(n, m))
    kappa, step = rng.uniform(0.1, 0.5, n), rng.normal(size=n)

    sigma = torch.from_numpy(cov[idx])
    w_torch = torch.bmm(sigma, torch.from_numpy(phi)[:, :, None])[:, :, 0]
    v_torch = (w_torch * torch.from_numpy(phi)).sum(-1)
    cov_torch = (
        sigma - torch.from_numpy(kappa)[:, None, None] * w_torch[:, :, None] * w_torch[:, None, :]
    )
    mean_torch = torch.from_numpy(mean[idx]) + torch.from_numpy(step)[:, None] * w_torch

    w = np.empty((n, m))
    v = covariance_products(cov, idx, phi, w)
    np.testing.assert_allclose(w, w_torch.numpy(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(v, v_torch.numpy(), rtol=0, atol=1e-12)
    others = np.setdiff1d(np.arange(k), idx)
    untouched = cov[others].copy(), mean[others].copy()
    rank_one_update(cov, mean, idx, w, w, kappa, step)
    np.testing.assert_allclose(cov[idx], cov_torch.numpy(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(mean[idx], mean_torch.numpy(), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(cov[others], untouched[0])  # only the observed models move
    np.testing.assert_array_equal(mean[others], untouched[1])


@pytest.mark.parametrize(("b", "p", "m_t", "m_d", "g"), [(150, 3, 32, 16, 51), (7, 5, 9, 4, 11)])
def test_the_grid_prediction_is_the_batched_torch_prediction(b, p, m_t, m_d, g):
    rng = np.random.default_rng(b * p)
    k, m = b * p, m_t + m_d
    cov, mean = _spd(rng, k, m), rng.normal(size=(k, m))
    constant, phi_t = rng.normal(size=k), rng.normal(size=(b, m_t))
    phi_d = rng.normal(size=(g, m_d))
    v = np.einsum("gi,kij,gj->kg", phi_d, cov[:, m_t:, m_t:], phi_d)

    out_mean, out_var = np.empty((k, g)), np.empty((k, g))
    grid_moments(cov, mean, constant, phi_t, np.ascontiguousarray(phi_d.T), v, out_mean, out_var)

    # the whole feature vector [phi^t(t_b), Phi^d_g] of every grid point, in torch
    phi = torch.cat(
        [
            torch.from_numpy(phi_t)[:, None, :].expand(b, g, m_t),
            torch.from_numpy(phi_d)[None].expand(b, g, m_d),
        ],
        dim=-1,
    ).repeat_interleave(p, 0)  # K x G x M
    sigma, mu = torch.from_numpy(cov), torch.from_numpy(mean)
    expected_mean = torch.from_numpy(constant)[:, None] + (phi * mu[:, None, :]).sum(-1)
    expected_var = ((phi @ sigma) * phi).sum(-1).clamp_min(0.0)
    np.testing.assert_allclose(out_mean, expected_mean.numpy(), rtol=0, atol=1e-10)
    np.testing.assert_allclose(out_var, expected_var.numpy(), rtol=0, atol=1e-10)


def test_a_negative_variance_from_rounding_is_clipped_to_zero():
    cov = np.zeros((1, 2, 2))
    mean = np.zeros((1, 2))
    out_mean, out_var = np.empty((1, 3)), np.empty((1, 3))
    v = np.array([[-1e-15, 0.0, 2.0]])
    grid_moments(cov, mean, np.zeros(1), np.ones((1, 1)), np.ones((1, 3)), v, out_mean, out_var)
    assert out_var.tolist() == [[0.0, 0.0, 2.0]]
