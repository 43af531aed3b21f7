"""What both weight-space engines share: the basis, the batch layout, the trial log, predictions.

Use :class:`BasisSurrogate` to build an engine that keeps ``B x P`` models as Gaussian
posteriors over the weights of one :class:`~engage.surrogates.hilbert.basis.HilbertBasis`:
:class:`~engage.surrogates.hilbert.gaussian.HilbertGP` (Gaussian likelihood, Kalman steps) and
:class:`~engage.surrogates.hilbert.bernoulli.BernoulliHilbertGP` (probit likelihood, ADF). The
subclass learns (``_start``, ``_observe``, ``_set_hyperparameters``) and keeps the posterior
``mean_``, ``root_`` and the grid caches up to date; every prediction of the latent
``f = c + phi^T w``, every weight-space draw and the trial log live here.
"""

from __future__ import annotations

from abc import abstractmethod

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray
from torch import Tensor

from engage.errors import InputDataError
from engage.surrogates.base import (
    PAPER_HYPERPARAMETERS,
    CheckedSurrogate,
    GPHyperparameters,
    WeightSpaceSampler,
)
from engage.surrogates.caches import GridCaches
from engage.surrogates.checks import Trials, check_hyperparameter_rows
from engage.surrogates.hilbert.basis import (
    DTYPE,
    BasisConfig,
    HilbertBasis,
    basis_for_lengthscales,
)
from engage.surrogates.hilbert.sizing import BasisSpec
from engage.surrogates.hilbert.statistics import hyperparameter_tensor, tensor_to_hyperparameters

__all__ = ["BasisSurrogate", "WeightGridCache"]


class WeightGridCache:
    """The distance-only part of the grid variance, kept up to date by every observation.

    ``v_g = Phi^d_g Sigma_dd Phi^d_g'`` (``K x G``) for the ``G x m_d`` grid features ``Phi^d``; a
    rank-1 step ``Sigma -= kappa w w'`` (Kalman: ``kappa = 1 / beta``; ADF: ``kappa = beta``) makes
    it ``v -= kappa (Phi^d w_d)^2``, ``O(G m_d)``.
    """

    def __init__(self, distances: NDArray[np.float64], phi_d: Tensor) -> None:
        self.distances = distances
        self.phi_d = phi_d
        self.v: Tensor | None = None

    def rebuild(self, root: Tensor, m_time: int) -> None:
        """Recompute ``v`` from the square roots ``R`` (``K x M x M``), ``O(K G m_d M)``."""
        rows = torch.matmul(self.phi_d, root[:, m_time:, :])
        self.v = (rows * rows).sum(-1)

    def update(self, idx: Tensor, w: Tensor, kappa: Tensor, m_time: int) -> None:
        """Apply ``Sigma -= kappa w w'`` of models ``idx`` to their cached variances."""
        wd_grid = w[:, m_time:] @ self.phi_d.T
        self.v.index_add_(0, idx, wd_grid * wd_grid * (-kappa).unsqueeze(-1))


class BasisSurrogate(CheckedSurrogate, WeightSpaceSampler):
    """``B x P`` Gaussian weight posteriors on one Hilbert basis, flattened to ``K = B P`` rows.

    Each model ``k = b P + p`` has a posterior ``N(mu, Sigma)`` over the weights, kept as
    ``mean_`` (``mu``, ``K x M``) and a square root ``root_`` (``R``, ``K x M x M``,
    ``Sigma = R R^T``), a constant ``c = hp_[:, 5]`` and the distance-grid caches ``_grids``
    (:class:`WeightGridCache`, the ``max_cached_grids`` most recently used). Trials are logged
    in order (:meth:`_log_trials`) for :meth:`training_data` and for rebuilds.

    Args:
        hyperparameters: Initial hyperparameters of every model (kept as
            ``initial_hyperparameters``; :meth:`hyperparameters` returns the current ones).
        basis: Basis size; default :func:`~engage.surrogates.hilbert.basis.basis_for_lengthscales`
            for the initial lengthscales (fixed at those values), computed in :meth:`start`. A
            domain-free :class:`~engage.surrogates.hilbert.sizing.BasisSpec` is resolved for the
            domain in :meth:`start` (how the presets size it; a domain it cannot serve is refused
            there with a :class:`~engage.errors.ConfigError`). A :class:`BasisConfig` is taken as
            it is, relative to whatever domain the engine starts on.
    """

    #: Number of distance grids whose variance caches are kept up to date.
    max_cached_grids = 4

    def __init__(
        self,
        hyperparameters: GPHyperparameters = PAPER_HYPERPARAMETERS,
        basis: BasisConfig | BasisSpec | None = None,
    ) -> None:
        self.initial_hyperparameters = hyperparameters
        self.basis = basis

    def _start_basis(self) -> int:
        """Build the basis, the hyperparameter rows, the log and the grid caches; return ``K``."""
        h = self.initial_hyperparameters
        time_bounds_h, distance_bounds_m = self.time_bounds_h_, self.distance_bounds_m_
        config = self.basis
        if isinstance(config, BasisSpec):  # domain-free: sized for this domain (or refused)
            config = config.resolve(time_bounds_h, distance_bounds_m)
        if config is None:
            config = basis_for_lengthscales(
                time_bounds_h,
                distance_bounds_m,
                h.time_lengthscale_h,
                h.time_lengthscale_h,
                h.distance_lengthscale_m,
                h.distance_lengthscale_m,
            )
        self.basis_ = HilbertBasis(config, time_bounds_h, distance_bounds_m)
        k = self.n_replicates * self.n_positions
        self.hp_ = hyperparameter_tensor(h).expand(k, 6).clone()
        self.n_ = np.zeros(k, dtype=np.int64)
        self._log: list[tuple[NDArray, NDArray, NDArray, NDArray]] = []
        self._grids: GridCaches[WeightGridCache] = GridCaches(self.max_cached_grids)
        return k

    @property
    def n_features(self) -> int:
        """``M = m_t + m_d``, the weight dimension (last axis of :meth:`sample_grid`'s ``z``)."""
        return self.basis_.n_features

    @property
    def n_observations(self) -> NDArray[np.int64]:
        """Number of trials seen by each model, ``B x P``."""
        return self.n_.reshape(self._started()).copy()

    def _log_trials(self, trials: Trials) -> tuple[NDArray[np.int64], NDArray, NDArray, NDArray]:
        """Log and count the checked trials; ``(flat model index b P + p, time, distance, y)``."""
        flat = trials.replicate * self.n_positions + trials.position
        self._log.append((flat, trials.time_h, trials.distance_m, trials.y))
        self.n_[flat] += 1
        return flat, trials.time_h, trials.distance_m, trials.y

    # -- hyperparameters -------------------------------------------------------------------

    def hyperparameters(self) -> list[list[GPHyperparameters]]:
        """Current hyperparameters, ``[replicate][position]``."""
        hp = self.hp_.reshape(*self._started(), 6)
        return [
            [tensor_to_hyperparameters(hp[b, p]) for p in range(hp.shape[1])]
            for b in range(hp.shape[0])
        ]

    def _set_hyperparameters(self, hyperparameters: list[list[GPHyperparameters]]) -> None:
        self.set_hyperparameter_tensor(hyperparameter_tensor(hyperparameters).reshape(-1, 6))

    def set_hyperparameter_tensor(self, hp: Tensor) -> None:
        """Replace the hyperparameter rows (``K x 6``, row ``b P + p``) and rebuild the posteriors.

        Raises:
            ConfigError: A row is invalid for this engine (nothing changes).
        """
        check_hyperparameter_rows(hp.numpy(), "hyperparameters", self.hyperparameter_rule)
        self.hp_ = hp.clone()
        self._rebuild()

    @abstractmethod
    def _rebuild(self) -> None:
        """Recompute the posteriors from the data under the current ``hp_``."""

    # -- prediction ----------------------------------------------------------------------------

    def _grid(self, distances: NDArray[np.float64]) -> WeightGridCache:
        grid = self._grids.get(distances)
        if grid is None:
            grid = WeightGridCache(
                distances.copy(), self.basis_.distance_features(torch.from_numpy(distances))
            )
            grid.rebuild(self.root_, self.basis_.m_time)
            self._grids.add(distances, grid)
        return grid

    def _grid_mean(self, phi_t: Tensor, grid: WeightGridCache) -> Tensor:
        b, p, m_t = self.n_replicates, self.n_positions, self.basis_.m_time
        mean = self.mean_.reshape(b, p, -1)
        c = self.hp_[:, 5].reshape(b, p, 1)
        time_part = (mean[..., :m_t] * phi_t.unsqueeze(1)).sum(-1, keepdim=True)
        return c + time_part + mean[..., m_t:] @ grid.phi_d.T

    def _grid_moments(self, t: NDArray, d: NDArray) -> tuple[Tensor, Tensor]:
        """Mean and variance tensors ``B x P x G`` on checked inputs (see :meth:`_predict_grid`)."""
        grid = self._grid(d)
        b, p, m, m_t = self.n_replicates, self.n_positions, self.n_features, self.basis_.m_time
        phi_t = self.basis_.time_features(torch.from_numpy(t))
        mean = self._grid_mean(phi_t, grid)
        root = self.root_.view(b, p, m, m)
        u = torch.matmul(phi_t.view(b, 1, 1, m_t), root[..., :m_t, :])  # (R_t^T phi^t)^T
        rd_u = torch.matmul(root[..., m_t:, :], u.transpose(-1, -2)).squeeze(-1)
        var = (u * u).sum(-1) + 2.0 * rd_u @ grid.phi_d.T + grid.v.view(b, p, -1)
        return mean, var.clamp_min_(0.0)

    def _predict_grid(
        self, t: NDArray[np.float64], d: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Posterior mean and latent variance at ``(time_h[b], distances_m[g])``, ``B x P x G``.

        With ``u = R_t^T phi^t(t_b)`` (``R_t``, ``R_d``: the time and distance rows of ``R``),
        ``var_g = |u|^2 + 2 (R_d u) . Phi^d_g + Phi^d_g Sigma_dd Phi^d_g'``, the last term from the
        grid's cache: ``O(M^2 + G m_d)`` per model instead of ``O(G M^2)``.
        """
        mean, var = self._grid_moments(t, d)
        return mean.numpy(), var.numpy()

    def _grid_root(self, t: NDArray[np.float64], grid: WeightGridCache) -> tuple[Tensor, Tensor]:
        """``phi^t(t_b)`` (``B x m_t``) and ``Phi_g R`` (``B x P x G x M``)."""
        b, p, m_t = self.n_replicates, self.n_positions, self.basis_.m_time
        phi_t = self.basis_.time_features(torch.from_numpy(t))
        root = self.root_.reshape(b, p, self.n_features, self.n_features)
        time_rows = torch.matmul(phi_t.reshape(b, 1, 1, m_t), root[..., :m_t, :])
        dist_rows = torch.matmul(grid.phi_d, root[..., m_t:, :])
        return phi_t, time_rows + dist_rows

    def _joint_grid(
        self, t: NDArray[np.float64], d: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Mean ``B x P x G`` and joint covariance ``Phi_g Sigma Phi_g^T`` (``B x P x G x G``)."""
        grid = self._grid(d)
        phi_t, rows = self._grid_root(t, grid)
        cov = rows @ rows.transpose(-1, -2)
        return self._grid_mean(phi_t, grid).numpy(), cov.numpy()

    def sample_grid(
        self,
        time_h: ArrayLike,
        distances_m: ArrayLike,
        z: ArrayLike | Tensor,
    ) -> NDArray[np.float64]:
        """Joint posterior draws on the grid, in weight space: ``f = c + Phi_g (mu + R z)``.

        Args:
            time_h: ``B`` times.
            distances_m: ``G`` distances.
            z: standard normals ``... x B x P x M`` (any leading sample axes), supplied by the
                caller so the draw is reproducible from its generator.

        Returns:
            ``... x B x P x G`` draws of the latent ``f``.

        Raises:
            InputDataError: As :meth:`predict_grid`, or ``z`` is not ``... x B x P x M``.
        """
        t, d = self._checked_grid(time_h, distances_m)
        grid = self._grid(d)
        b, p, m, m_t = self.n_replicates, self.n_positions, self.n_features, self.basis_.m_time
        z_t = torch.as_tensor(z, dtype=DTYPE)
        if z_t.shape[-3:] != (b, p, m):
            raise InputDataError(f"z has shape {tuple(z_t.shape)}; expected (..., {b}, {p}, {m})")
        root = self.root_.reshape(b, p, m, m)
        weights = self.mean_.reshape(b, p, m) + (root @ z_t.unsqueeze(-1)).squeeze(-1)
        phi_t = self.basis_.time_features(torch.from_numpy(t))
        c = self.hp_[:, 5].reshape(b, p, 1)
        time_part = (weights[..., :m_t] * phi_t.unsqueeze(1)).sum(-1, keepdim=True)
        return (c + time_part + weights[..., m_t:] @ grid.phi_d.T).numpy()

    def _point_features(self, x: NDArray[np.float64]) -> Tensor:
        xt = torch.from_numpy(x)
        return self.basis_.features(xt[..., 0], xt[..., 1])

    def _point_mean_rows(self, x: NDArray[np.float64]) -> tuple[Tensor, Tensor]:
        phi = self._point_features(x)
        b, p, m = self.n_replicates, self.n_positions, self.n_features
        mean = self.hp_[:, 5].reshape(b, p, 1) + (phi @ self.mean_.reshape(b, p, m, 1)).squeeze(-1)
        rows = phi @ self.root_.reshape(b, p, m, m)
        return mean, rows

    def _predict_points(
        self, x: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Marginal mean and latent variance at ``x`` (``B x P x n x 2``): ``B x P x n`` each."""
        mean, rows = self._point_mean_rows(x)
        return mean.numpy(), (rows * rows).sum(-1).numpy()

    def _joint_points(
        self, x: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Joint posterior at ``x`` (``B x P x q x 2``): mean ``B x P x q``, cov ``B x P x q x q``.

        ``cov = (Phi R)(Phi R)^T`` per model.
        """
        mean, rows = self._point_mean_rows(x)
        return mean.numpy(), (rows @ rows.transpose(-1, -2)).numpy()

    # -- data ----------------------------------------------------------------------------------

    def _trial_log(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Every trial so far as ``(model index, time, distance, y)`` arrays, in order."""
        if len(self._log) > 1:
            self._log = [tuple(np.concatenate([p[i] for p in self._log]) for i in range(4))]
        return self._log[0]

    def _training_data(
        self, replicate: int, position: int
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if not self._log:
            return np.zeros((0, 2)), np.zeros(0)
        flat, t, d, yv = self._trial_log()
        sel = flat == replicate * self.n_positions + position
        return np.stack([t[sel], d[sel]], axis=1), yv[sel].copy()
