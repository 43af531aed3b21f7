"""Compiled loops of the root form: Potter's rank-1 step and the weight-space grid draws.

A Thompson sampler keeps every model's posterior as a square root ``R`` (``Sigma = R R^T``,
``BasisSurrogate.keep_square_root``) and, at each step, draws every model's weights and steps the
observed models:

- the step (``BasisSurrogate._rank_one_step``): ``a = R^T phi``, ``w = R a`` (``= Sigma phi``),
  ``v = a^T a``; then, with ``(kappa, step)`` from the likelihood and
  ``g = kappa / (1 + sqrt(1 - kappa v))``, ``R -= g w a^T`` and ``mu += step w``;
- the draw (``BasisSurrogate.sample_grid``): ``f_g = c + phi^t . u_t + Phi^d_g . u_d`` with
  ``u = mu + R z``.

Batched torch gathered the observed ``R`` into a buffer, multiplied, updated and scattered them
back (each read three times and written twice), and the draw formed every ``u`` before its grid
product. Here the step reads each observed ``R`` once for ``a, w`` (:func:`root_products`) and
once to update it in place (the covariance form's
:func:`~engage.surrogates.hilbert.covariance_loops.rank_one_update` with ``right = a``),
and the draw reads each ``R`` once, with no intermediate ``K x M`` weights. As in
:mod:`engage.surrogates.hilbert.covariance_loops` (the covariance form's loops), the functions work
on NumPy views of the engine's tensors and the likelihood's part stays in torch; they are checked
against the batched torch formulas in ``tests/surrogates/test_hilbert_root_loops.py``.

Example:
    >>> import numpy as np
    >>> root = np.stack([np.eye(2), 2 * np.eye(2)])
    >>> a, w = np.empty((1, 2)), np.empty((1, 2))
    >>> root_products(root, np.array([1]), np.array([[1.0, 0.0]]), a, w), w
    (array([4.]), array([[4., 0.]]))
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

# the draw takes the covariance form's prediction's liberties (reordered sums, fused multiply-adds)
from engage.surrogates.hilbert.covariance_loops import REORDER

__all__ = ["root_grid_draws", "root_products"]


@njit(cache=True, nogil=True)
def root_products(
    root: NDArray[np.float64],
    idx: NDArray[np.int64],
    phi: NDArray[np.float64],
    a: NDArray[np.float64],
    w: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``a[i] = R_k^T phi[i]``, ``w[i] = R_k a[i]`` (written) and ``v[i] = a[i] . a[i]`` (returned).

    Args:
        root: ``K x M x M`` square roots, read only.
        idx: ``n`` model indices ``k``.
        phi: ``n x M`` features.
        a: ``n x M`` output.
        w: ``n x M`` output.
    """
    n, m = phi.shape
    v = np.empty(n)
    for i in range(n):
        r = root[idx[i]]
        a[i, :] = 0.0
        for row in range(m):
            scale = phi[i, row]
            for j in range(m):
                a[i, j] += scale * r[row, j]
        for row in range(m):
            total = 0.0
            for j in range(m):
                total += r[row, j] * a[i, j]
            w[i, row] = total
        total = 0.0
        for j in range(m):
            total += a[i, j] * a[i, j]
        v[i] = total
    return v


@njit(cache=True, nogil=True, fastmath=REORDER)
def root_grid_draws(
    root: NDArray[np.float64],
    mean: NDArray[np.float64],
    constant: NDArray[np.float64],
    z: NDArray[np.float64],
    phi_t: NDArray[np.float64],
    phi_d_t: NDArray[np.float64],
    out: NDArray[np.float64],
) -> None:
    """Draws of every model on the distance grid at its replicate's time, from normals ``z``.

    For draw ``s`` and model ``k`` of replicate ``b = k // P``: ``u = mean_k + R_k z[s, k]`` and
    ``out[s, k, g] = c_k + phi^t_b . u[:m_t] + Phi^d_g . u[m_t:]``.

    Args:
        root: ``K x M x M`` square roots.
        mean: ``K x M`` means.
        constant: ``K`` constants ``c``.
        z: ``S x K x M`` standard normals.
        phi_t: ``B x m_t`` time features of each replicate's time.
        phi_d_t: ``m_d x G`` distance features of the grid, transposed.
        out: ``S x K x G`` output.
    """
    n_draws, n_models, m = z.shape
    n_rep, m_t = phi_t.shape
    m_d, n_grid = phi_d_t.shape
    per_replicate = n_models // n_rep
    u = np.empty(m)
    for s in range(n_draws):
        for k in range(n_models):
            b = k // per_replicate
            r = root[k]
            for row in range(m):
                total = mean[k, row]
                for j in range(m):
                    total += r[row, j] * z[s, k, j]
                u[row] = total
            time_part = constant[k]
            for j in range(m_t):
                time_part += u[j] * phi_t[b, j]
            for g in range(n_grid):
                out[s, k, g] = time_part
            for j in range(m_d):
                weight = u[m_t + j]
                for g in range(n_grid):
                    out[s, k, g] += weight * phi_d_t[j, g]
