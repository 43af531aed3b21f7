"""The surrogate interface: per-position GPs over (time of day, distance), batched over replicates.

A surrogate is the robot's knowledge (paper Sec. III-B): for each of ``B`` independent replicates
and each of ``P`` positions, a Gaussian process ``f(t, d)`` with the paper's additive kernel
(Eq. 2, each part an RBF as Eq. 4)

``k((t, d), (t', d')) = s_t exp(-(t - t')^2 / (2 l_t^2)) + s_d exp(-(d - d')^2 / (2 l_d^2))``

plus Gaussian observation noise ``sigma^2``, and a constant prior mean ``c``. Outcomes ``y`` are the
0/1 results of approaches. Predictions are Eqs 5-6:

``mean(x*) = c + K* (K + sigma^2 I)^-1 (y - c)``,  ``var(x*) = K** - K* (K + sigma^2 I)^-1 K*^T``

(the variance of the latent ``f``, without the noise term).

Every implementation keeps this interface so strategies can use any of them:

- :meth:`Surrogate.start` -- fresh, empty models for ``B`` replicates x ``P`` positions;
- :meth:`Surrogate.observe` -- add one trial per active replicate (at its chosen position),
  incrementally;
- :meth:`Surrogate.predict_grid` -- marginal mean and variance on a distance grid at each
  replicate's current time, for every position: what the paper's policy (Eqs 7-12) needs;
- :meth:`Surrogate.joint_grid` -- the joint covariance over that grid, for Thompson sampling.

Hyperparameters live in :class:`GPHyperparameters`; :data:`PAPER_HYPERPARAMETERS` is Table I.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["GPHyperparameters", "PAPER_HYPERPARAMETERS", "Surrogate"]


@dataclass(frozen=True)
class GPHyperparameters:
    """Hyperparameters of one additive time + distance GP.

    Args:
        time_lengthscale_h: ``l_t``, RBF lengthscale along time of day (hours).
        distance_lengthscale_m: ``l_d``, RBF lengthscale along distance (metres).
        time_outputscale: ``s_t = alpha_1 sigma_f^2``, variance of the time component.
        distance_outputscale: ``s_d = alpha_2 sigma_f^2``, variance of the distance component.
        noise_variance: ``sigma^2``, Gaussian observation noise variance.
        mean_constant: ``c``, the constant prior mean.
    """

    time_lengthscale_h: float = 1.0
    distance_lengthscale_m: float = 1.0
    time_outputscale: float = 0.5
    distance_outputscale: float = 0.5
    noise_variance: float = 2.0
    mean_constant: float = 0.0


#: Table I of the paper: sigma_f^2 = 0.5, l = 1, sigma_n^2 = 1, alpha_1 = alpha_2 = 1, zero mean.
#: Eq. 4 places the noise term sigma_n^2 inside *each* component kernel, so with
#: alpha_1 = alpha_2 = 1 the sum K = K_t + K_d carries a total noise variance 2 sigma_n^2 = 2.
PAPER_HYPERPARAMETERS = GPHyperparameters()


class Surrogate(ABC):
    """``B x P`` independent GPs over ``x = (time_h, distance_m)``.

    Subclasses store their configuration in ``__init__`` and create state in :meth:`start`.
    """

    @abstractmethod
    def start(
        self,
        n_replicates: int,
        n_positions: int,
        time_bounds_h: tuple[float, float],
        distance_bounds_m: tuple[float, float],
    ) -> None:
        """Create empty models (the GP prior) for every replicate and position."""

    @abstractmethod
    def observe(
        self,
        position: NDArray[np.int64],
        time_h: NDArray[np.float64],
        distance_m: NDArray[np.float64],
        y: NDArray[np.float64],
        active: NDArray[np.bool_],
    ) -> None:
        """Add trial ``(time_h[b], distance_m[b]) -> y[b]`` to model ``(b, position[b])``.

        Args:
            position: ``B`` 0-based positions.
            time_h: ``B`` times (hours).
            distance_m: ``B`` distances (metres).
            y: ``B`` outcomes in {0, 1}.
            active: ``B`` booleans; inactive replicates are left unchanged.
        """

    @abstractmethod
    def predict_grid(
        self, time_h: NDArray[np.float64], distances_m: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Posterior mean and latent variance at ``(time_h[b], distances_m[g])`` for every position.

        Args:
            time_h: ``B`` times (hours), one per replicate.
            distances_m: ``G`` test distances (metres), shared.

        Returns:
            ``(mean, variance)``, each ``B x P x G``.
        """

    @abstractmethod
    def joint_grid(
        self, time_h: NDArray[np.float64], distances_m: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Posterior mean (``B x P x G``) and joint covariance (``B x P x G x G``) on the grid."""

    @abstractmethod
    def predict_points(
        self, x: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Marginal posterior mean and latent variance at arbitrary points of every model.

        Args:
            x: ``B x P x n x 2`` points ``(time_h, distance_m)``; model ``(b, p)`` is evaluated at
                ``x[b, p]``.

        Returns:
            ``(mean, variance)``, each ``B x P x n``.
        """

    @abstractmethod
    def joint_points(
        self, x: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Joint posterior at arbitrary points: mean ``B x P x q``, covariance ``B x P x q x q``."""

    @abstractmethod
    def hyperparameters(self) -> list[list[GPHyperparameters]]:
        """Current hyperparameters, ``[replicate][position]``."""

    @abstractmethod
    def set_hyperparameters(self, hyperparameters: list[list[GPHyperparameters]]) -> None:
        """Replace every model's hyperparameters (``[replicate][position]``), keeping its data.

        The posterior is recomputed from the stored trials (the one place where a surrogate may
        refactorise: after a hyperparameter refit).
        """

    @abstractmethod
    def training_data(
        self, replicate: int, position: int
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The trials of model ``(replicate, position)``: inputs ``n x 2`` and outcomes ``n``."""

    @property
    @abstractmethod
    def n_observations(self) -> NDArray[np.int64]:
        """Number of trials seen by each model, ``B x P``."""
