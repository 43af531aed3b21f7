"""The root form's compiled step and grid draws against the same formulas in batched torch."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from engage.surrogates.hilbert.covariance_loops import rank_one_update
from engage.surrogates.hilbert.root_loops import root_grid_draws, root_products


@pytest.mark.parametrize(("k", "m", "n"), [(6, 5, 3), (450, 48, 150), (40, 17, 1)])
def test_potters_step_is_the_batched_torch_step(k, m, n):
    rng = np.random.default_rng(k + m)
    root, mean = rng.normal(size=(k, m, m)) / np.sqrt(m), rng.normal(size=(k, m))
    idx = rng.choice(k, size=n, replace=False)
    phi = rng.normal(size=(n, m))
    r = torch.from_numpy(root[idx])
    a_torch = torch.bmm(torch.from_numpy(phi)[:, None, :], r)  # (R^T phi)^T
    w_torch = torch.bmm(a_torch, r.transpose(1, 2))[:, 0]
    v_torch = (a_torch * a_torch).sum((1, 2))
    # a likelihood's kappa keeps kappa v in (0, 1): the step leaves Sigma positive definite
    kappa, step = rng.uniform(0.1, 0.9, n) / v_torch.numpy(), rng.normal(size=n)
    g = torch.from_numpy(kappa) / (1.0 + torch.sqrt(1.0 - torch.from_numpy(kappa) * v_torch))
    root_torch = r - g[:, None, None] * w_torch[:, :, None] * a_torch  # R -= g w a^T
    mean_torch = torch.from_numpy(mean[idx]) + torch.from_numpy(step)[:, None] * w_torch

    a, w = np.empty((n, m)), np.empty((n, m))
    v = root_products(root, idx, phi, a, w)
    np.testing.assert_allclose(a, a_torch[:, 0].numpy(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(w, w_torch.numpy(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(v, v_torch.numpy(), rtol=0, atol=1e-12)
    others = np.setdiff1d(np.arange(k), idx)
    untouched = root[others].copy(), mean[others].copy()
    rank_one_update(root, mean, idx, w, a, g.numpy(), step)
    np.testing.assert_allclose(root[idx], root_torch.numpy(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(mean[idx], mean_torch.numpy(), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(root[others], untouched[0])  # only the observed models move
    np.testing.assert_array_equal(mean[others], untouched[1])
    # the step is Sigma's: R R^T afterwards = Sigma - kappa w w^T
    assert np.isfinite(root).all() and np.isfinite(mean).all()
    sigma = np.einsum("kij,klj->kil", r.numpy(), r.numpy())
    expected = sigma - kappa[:, None, None] * w[:, :, None] * w[:, None, :]
    np.testing.assert_allclose(
        np.einsum("kij,klj->kil", root[idx], root[idx]), expected, atol=1e-10
    )


@pytest.mark.parametrize(
    ("s", "b", "p", "m_t", "m_d", "g"), [(1, 150, 3, 32, 16, 51), (4, 7, 5, 9, 4, 11)]
)
def test_the_grid_draws_are_the_batched_torch_draws(s, b, p, m_t, m_d, g):
    rng = np.random.default_rng(b * p + s)
    k, m = b * p, m_t + m_d
    root, mean = rng.normal(size=(k, m, m)) / np.sqrt(m), rng.normal(size=(k, m))
    constant, phi_t = rng.normal(size=k), rng.normal(size=(b, m_t))
    phi_d, z = rng.normal(size=(g, m_d)), rng.normal(size=(s, k, m))

    out = np.empty((s, k, g))
    root_grid_draws(root, mean, constant, z, phi_t, np.ascontiguousarray(phi_d.T), out)

    u = torch.from_numpy(mean) + (torch.from_numpy(root) @ torch.from_numpy(z)[..., None])[..., 0]
    phi_k = torch.from_numpy(phi_t).repeat_interleave(p, 0)  # K x m_t
    time_part = (u[..., :m_t] * phi_k).sum(-1, keepdim=True)
    expected = (
        torch.from_numpy(constant)[:, None] + time_part + u[..., m_t:] @ torch.from_numpy(phi_d).T
    )
    np.testing.assert_allclose(out, expected.numpy(), rtol=0, atol=1e-10)
