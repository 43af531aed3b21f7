"""The automatic kernel bandwidth: the ``h`` that minimises the kernel estimator's estimated MSE.

A target that chooses its distance deterministically (greedy, UCB, the oracle) or among grid
points (Thompson) is evaluated by smoothing each of its point masses ``a`` with a kernel of
bandwidth ``h`` (:mod:`engage.ope.smoothing`). Smoothing trades bias for variance (Kallus & Zhou
2018, Sec. 3): the estimator's bias is that of the smoothed reward,

``B(h) = E_x sum_k pi(k | x) sum_a m_a (E_{d ~ K_h(. - a) / M_h(a)} q(k, x, d) - q(k, x, a))``
``     ~ E_x sum_k pi(k | x) sum_a m_a (h mu_1(a, h) q'(a) + h^2 mu_2(a, h) q''(a) / 2)``,

with ``mu_j`` the ``j``-th moment of the kernel truncated to ``D`` (``mu_1 = 0`` and
``mu_2 = kappa_2`` inside ``D``: bias ``O(h^2)``; ``mu_1 != 0`` within ``h`` of an end: ``O(h)``);
its variance falls like ``1 / (n h)``. :func:`select_bandwidth` plugs in the cross-fitted reward
model's derivatives for ``q'`` and ``q''`` (Kallus & Zhou's plug-in rule, with the boundary
moments added), the day-clustered variance of the estimator's terms for the variance, and takes
the ``h`` of :func:`bandwidth_grid` that minimises ``B(h)^2 + V(h)``;
:func:`engage.ope.evaluate.evaluate` then undersmooths it (``h n^(-2/15)``) so that the intervals
are not shifted by the bias.

Example:
    >>> import numpy as np
    >>> mu1, mu2 = truncated_moments(np.array([2.5, 0.0]), 0.1, (0.0, 5.0), "gaussian")
    >>> np.round(mu1, 3).tolist(), np.round(mu2, 3).tolist()  # inside D; at its lower end
    ([[0.0, 0.798]], [[1.0, 1.0]])
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr

from engage.ope.smoothing import KERNELS
from engage.system.errors import ConfigError

__all__ = ["bandwidth_grid", "clustered_variance", "select_bandwidth", "truncated_moments"]


def bandwidth_grid(width_m: float, n: int = 24) -> NDArray[np.float64]:
    """Candidate bandwidths ``|D| x geomspace(1/100, 1/5, n)`` (0.05 m to 1 m on ``[0, 5]``).

    Narrower than ``|D| / 100`` a kernel holds too few logged trials for its variance to be
    estimated (the plug-in would trust a handful of trials); wider than ``|D| / 5`` it no longer
    describes a point mass.

    Example:
        >>> bandwidth_grid(5.0, 3).round(3).tolist()
        [0.05, 0.224, 1.0]
    """
    return float(width_m) * np.geomspace(1 / 100, 1 / 5, n)


def truncated_moments(
    centre: ArrayLike, bandwidth: ArrayLike, bounds: tuple[float, float], name: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``mu_1, mu_2``: moments of ``u`` under ``K`` restricted to ``[(lo - a)/h, (hi - a)/h]``.

    ``mu_j = int u^j K(u) du / int K(u) du`` over that interval; arrays broadcast (``h`` along a
    new leading axis when it is an array, so a ``H``-grid gives ``H x ...``).
    """
    if name not in KERNELS:
        raise ConfigError(f"kernel = {name!r}: must be one of {list(KERNELS)}")
    a = np.asarray(centre, dtype=np.float64)
    h = np.asarray(bandwidth, dtype=np.float64).reshape((-1,) + (1,) * a.ndim)
    alpha, beta = (bounds[0] - a) / h, (bounds[1] - a) / h
    if name == "gaussian":
        pa, pb = np.exp(-0.5 * alpha**2), np.exp(-0.5 * beta**2)
        pa, pb = pa / np.sqrt(2 * np.pi), pb / np.sqrt(2 * np.pi)
        z = ndtr(beta) - ndtr(alpha)
        mu1 = (pa - pb) / z
        mu2 = 1.0 + (np.where(np.isfinite(alpha), alpha * pa, 0.0) - beta * pb) / z
        return mu1, mu2
    lo, hi = np.clip(alpha, -1.0, 1.0), np.clip(beta, -1.0, 1.0)

    def integral(f):
        return f(hi) - f(lo)

    z = integral(lambda u: 0.75 * (u - u**3 / 3))
    mu1 = integral(lambda u: 0.75 * (u**2 / 2 - u**4 / 4)) / z
    mu2 = integral(lambda u: 0.75 * (u**3 / 3 - u**5 / 5)) / z
    return mu1, mu2


def clustered_variance(terms: NDArray[np.float64], day: NDArray[np.int64]) -> NDArray[np.float64]:
    """The variance of the mean of ``terms`` (``n`` or ``n x H``) with whole days as clusters.

    ``sum_days (S_d - n_d x_bar)^2 / n^2``, with ``S_d`` the day's sum: the sandwich estimator of
    a mean over dependent days.

    Example:
        >>> float(clustered_variance(np.array([1.0, 1.0, 0.0, 0.0]), np.array([1, 1, 2, 2])))
        0.125
    """
    x = np.asarray(terms, dtype=np.float64)
    column = x.ndim == 1
    x = x[:, None] if column else x
    n = x.shape[0]
    days, inverse = np.unique(day, return_inverse=True)
    sums = np.zeros((days.size, x.shape[1]))
    np.add.at(sums, inverse, x)
    counts = np.bincount(inverse, minlength=days.size)[:, None]
    mean = x.mean(axis=0, keepdims=True)
    out = np.sum((sums - counts * mean) ** 2, axis=0) / n**2
    return out[0] if column else out


def select_bandwidth(
    candidates: NDArray[np.float64], bias: NDArray[np.float64], variance: NDArray[np.float64]
) -> float:
    """The candidate ``h`` minimising ``bias(h)^2 + variance(h)`` (each an ``H``-vector).

    Example:
        >>> select_bandwidth(np.array([0.1, 0.2, 0.4]), np.array([0.0, 0.01, 0.1]),
        ...                  np.array([0.01, 0.002, 0.001]))
        0.2
    """
    mse = np.asarray(bias, dtype=float) ** 2 + np.asarray(variance, dtype=float)
    mse = np.where(np.isfinite(mse), mse, np.inf)
    return float(np.asarray(candidates)[int(np.argmin(mse))])
