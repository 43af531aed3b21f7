"""A dense exact GP written out in NumPy (Eqs 2, 4-6), the independent answer of the exact tests."""

from __future__ import annotations

import math

import numpy as np

from engage.surrogates.hyperparameters import GPHyperparameters

TIME_BOUNDS = (0.0, 12.0)
DISTANCE_BOUNDS = (0.0, 5.0)
GRID = np.linspace(0.0, 5.0, 51)

#: Typical marginal-likelihood fit on this kind of data ("fit A" of weight_space_data.py):
#: long distance lengthscale, small noise -- a worse-conditioned K than the paper preset.
FITTED = GPHyperparameters(
    time_lengthscale_h=3.44,
    distance_lengthscale_m=7.84,
    time_outputscale=0.026,
    distance_outputscale=0.67,
    noise_variance=0.176,
    mean_constant=0.4,
)


def numpy_kernel(hp: GPHyperparameters, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Eq. 2 with Eq. 4 RBF parts, written out directly."""
    dt = a[:, None, 0] - b[None, :, 0]
    dd = a[:, None, 1] - b[None, :, 1]
    return hp.time_outputscale * np.exp(
        -(dt**2) / (2 * hp.time_lengthscale_h**2)
    ) + hp.distance_outputscale * np.exp(-(dd**2) / (2 * hp.distance_lengthscale_m**2))


def numpy_posterior(
    hp: GPHyperparameters, x: np.ndarray, y: np.ndarray, x_test: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Eqs 5-6 by a dense solve: mean = c + K* Ky^-1 (y - c), cov = K** - K* Ky^-1 K*^T."""
    ky = numpy_kernel(hp, x, x) + hp.noise_variance * np.eye(len(x))
    ks = numpy_kernel(hp, x_test, x)
    mean = hp.mean_constant + ks @ np.linalg.solve(ky, y - hp.mean_constant)
    cov = numpy_kernel(hp, x_test, x_test) - ks @ np.linalg.solve(ky, ks.T)
    return mean, cov


def rbf(scale: float, lengthscale: float, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``scale exp(-(a - b)^2 / (2 lengthscale^2))``, ``len(a) x len(b)``."""
    return scale * np.exp(-0.5 * (np.subtract.outer(a, b) / lengthscale) ** 2)


def additive_kernel(hp: GPHyperparameters, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Eq. 2 on point sets ``a`` (``n x 2``) and ``b`` (``m x 2``)."""
    return rbf(hp.time_outputscale, hp.time_lengthscale_h, a[:, 0], b[:, 0]) + rbf(
        hp.distance_outputscale, hp.distance_lengthscale_m, a[:, 1], b[:, 1]
    )


def exact_posterior(x, y, xs, hp):
    """Eqs 5-6 with a constant mean: mean and latent variance at ``xs``, dense Cholesky."""
    k = additive_kernel(hp, x, x) + hp.noise_variance * np.eye(len(y))
    k_star = additive_kernel(hp, xs, x)
    chol = np.linalg.cholesky(k)
    alpha = np.linalg.solve(chol.T, np.linalg.solve(chol, y - hp.mean_constant))
    v = np.linalg.solve(chol, k_star.T)
    prior_var = hp.time_outputscale + hp.distance_outputscale
    return hp.mean_constant + k_star @ alpha, prior_var - (v * v).sum(0)


def exact_log_marginal(x, y, hp):
    """The exact log marginal likelihood by a dense Cholesky."""
    k = additive_kernel(hp, x, x) + hp.noise_variance * np.eye(len(y))
    chol = np.linalg.cholesky(k)
    r = np.linalg.solve(chol, y - hp.mean_constant)
    return -0.5 * r @ r - np.log(np.diag(chol)).sum() - 0.5 * len(y) * math.log(2 * math.pi)
