"""Compiled rank-1 steps of the covariance form: every observed ``Sigma`` updated where it lies.

The weight-space engines absorb one trial per replicate and step by a rank-1 update of the
observed models' covariances (``BasisSurrogate._rank_one_step``):

``w = Sigma phi``,  ``v = phi^T w``,  then, with ``(kappa, step)`` from the likelihood,
``Sigma -= kappa w w^T``  and  ``mu += step w``.

Batched torch needs to gather the ``n`` observed ``M x M`` matrices out of the ``K`` models,
multiply, and scatter them back: each ``Sigma`` is read three times and written twice, and about
ten small tensor calls are dispatched per step. The two loops here (compiled by Numba, the LLVM
JIT for NumPy code) read each observed ``Sigma`` once for ``w`` and once more to update it in
place, with no copy and one call each. The likelihood's part, between them, stays in torch.

Both functions work on NumPy views of the engine's tensors (``Tensor.numpy()`` shares memory),
and are checked against the batched torch step in
``tests/surrogates/test_hilbert_covariance_loops.py`` (agreement to rounding, 1e-13, on both
likelihoods and on another world). The compiled code is cached next to this file (``cache=True``):
the first process compiles it (once per checkout), later ones load it (once per process: importing
Numba and the first call; docs/performance.md gives the cost). The engine imports this module at
its first covariance-form step, so a process that never runs one pays nothing.

Example:
    >>> import numpy as np
    >>> cov = np.stack([np.eye(2), 2 * np.eye(2)])
    >>> w = np.empty((1, 2))
    >>> covariance_products(cov, np.array([1]), np.array([[1.0, 0.0]]), w), w
    (array([2.]), array([[2., 0.]]))
    >>> mean = np.zeros((2, 2))
    >>> rank_one_update(cov, mean, np.array([1]), w, w, np.array([0.25]), np.array([0.5]))
    >>> cov[1].tolist(), mean[1].tolist()
    ([[1.0, 0.0], [0.0, 2.0]], [1.0, 0.0])
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

__all__ = ["REORDER", "covariance_products", "grid_moments", "rank_one_update"]

#: The floating-point liberties the prediction takes: reordered sums and fused multiply-adds, so
#: that its loops vectorise (no assumption that values are finite).
REORDER = {"reassoc", "contract"}


@njit(cache=True, nogil=True)
def covariance_products(
    cov: NDArray[np.float64],
    idx: NDArray[np.int64],
    phi: NDArray[np.float64],
    w: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``w[i] = Sigma_k phi[i]`` (written into ``w``) and ``v[i] = phi[i]^T w[i]`` (returned).

    Args:
        cov: ``K x M x M`` covariances (symmetric), read only.
        idx: ``n`` model indices ``k`` (rows of ``cov``).
        phi: ``n x M`` features.
        w: ``n x M`` output.

    Returns:
        ``n`` quadratic forms ``v``.
    """
    n, m = phi.shape
    v = np.empty(n)
    for i in range(n):
        sigma = cov[idx[i]]
        w[i, :] = 0.0
        for b in range(m):  # w = sum_b phi_b Sigma[b, :] (Sigma symmetric): rows, vectorised
            scale = phi[i, b]
            for a in range(m):
                w[i, a] += scale * sigma[b, a]
        total = 0.0
        for a in range(m):
            total += w[i, a] * phi[i, a]
        v[i] = total
    return v


@njit(cache=True, nogil=True)
def rank_one_update(
    matrix: NDArray[np.float64],
    mean: NDArray[np.float64],
    idx: NDArray[np.int64],
    w: NDArray[np.float64],
    right: NDArray[np.float64],
    factor: NDArray[np.float64],
    step: NDArray[np.float64],
) -> None:
    """``X_k -= factor[i] w[i] right[i]^T`` and ``mu_k += step[i] w[i]`` in place, ``k = idx[i]``.

    The covariance form's step is ``right = w``, ``factor = kappa`` (``Sigma -= kappa w w^T``);
    the root form's (:mod:`engage.surrogates.hilbert.root_loops`) is ``X = R``, ``right = a``,
    ``factor = g`` (Potter's ``R -= g w a^T``). The models ``idx`` must be distinct (one trial
    per replicate and step).

    Args:
        matrix: ``K x M x M`` covariances or square roots, updated in place.
        mean: ``K x M`` means, updated in place.
        idx: ``n`` distinct model indices.
        w: ``n x M`` vectors ``Sigma_k phi`` (:func:`covariance_products`).
        right: ``n x M`` right-hand vectors of the outer products.
        factor: ``n`` factors of the outer products.
        step: ``n`` mean steps.
    """
    n, m = w.shape
    for i in range(n):
        k = idx[i]
        x = matrix[k]
        for a in range(m):
            scaled = factor[i] * w[i, a]
            for b in range(m):
                x[a, b] -= scaled * right[i, b]
            mean[k, a] += step[i] * w[i, a]


@njit(cache=True, nogil=True, fastmath=REORDER)
def grid_moments(
    cov: NDArray[np.float64],
    mean: NDArray[np.float64],
    constant: NDArray[np.float64],
    phi_t: NDArray[np.float64],
    phi_d_t: NDArray[np.float64],
    distance_variance: NDArray[np.float64],
    out_mean: NDArray[np.float64],
    out_var: NDArray[np.float64],
) -> None:
    """Mean and variance of every model on the distance grid, at its replicate's time.

    For model ``k`` of replicate ``b = k // P`` (``P = K / B``), with ``phi^t = phi_t[b]``,
    ``r = phi^t' Sigma[:m_t, :]`` (the time rows only):

    ``mean_g = c_k + mu_t . phi^t + mu_d . Phi^d_g``,
    ``var_g = max(r_t . phi^t + 2 r_d . Phi^d_g + v_g, 0)``,

    where ``v_g = Phi^d_g Sigma_dd Phi^d_g'`` is the grid's cached distance variance.

    Args:
        cov: ``K x M x M`` covariances.
        mean: ``K x M`` means.
        constant: ``K`` constants ``c``.
        phi_t: ``B x m_t`` time features of each replicate's time.
        phi_d_t: ``m_d x G`` distance features of the grid, transposed.
        distance_variance: ``K x G`` cached ``v``.
        out_mean: ``K x G`` output.
        out_var: ``K x G`` output.
    """
    n_models, m, _ = cov.shape
    n_rep, m_t = phi_t.shape
    m_d, n_grid = phi_d_t.shape
    per_replicate = n_models // n_rep
    rows = np.empty(m)
    for k in range(n_models):
        b = k // per_replicate
        sigma = cov[k]
        rows[:] = 0.0
        for a in range(m_t):  # r = sum_a phi^t_a Sigma[a, :]
            scale = phi_t[b, a]
            for j in range(m):
                rows[j] += scale * sigma[a, j]
        time_var = 0.0
        time_mean = constant[k]
        for a in range(m_t):
            time_var += rows[a] * phi_t[b, a]
            time_mean += mean[k, a] * phi_t[b, a]
        for g in range(n_grid):
            out_mean[k, g] = time_mean
            out_var[k, g] = time_var + distance_variance[k, g]
        for a in range(m_d):
            mu_a = mean[k, m_t + a]
            cross_a = 2.0 * rows[m_t + a]
            for g in range(n_grid):
                out_mean[k, g] += mu_a * phi_d_t[a, g]
                out_var[k, g] += cross_a * phi_d_t[a, g]
        for g in range(n_grid):
            out_var[k, g] = max(out_var[k, g], 0.0)
