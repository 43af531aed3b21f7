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
from collections.abc import Callable

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray
from torch import Tensor

from engage.surrogates.base import CheckedSurrogate, WeightSpaceSampler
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
from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS, GPHyperparameters
from engage.system.errors import InputDataError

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
        self.phi_d_t = phi_d.T.contiguous().numpy()  # m_d x G, for the compiled prediction
        self.v: Tensor | None = None

    def update(self, idx: Tensor, w: Tensor, kappa: Tensor, m_time: int) -> None:
        """Apply ``Sigma -= kappa w w'`` of models ``idx`` to their cached variances."""
        wd_grid = w[:, m_time:] @ self.phi_d.T
        assert self.v is not None  # set when the cache is made (BasisSurrogate._grid)
        self.v.index_add_(0, idx, wd_grid * wd_grid * (-kappa).unsqueeze(-1))


class BasisSurrogate(CheckedSurrogate, WeightSpaceSampler):
    """``B x P`` Gaussian weight posteriors on one Hilbert basis, flattened to ``K = B P`` rows.

    Each model ``k = b P + p`` has a posterior ``N(mu, Sigma)`` over the weights, kept as
    ``mean_`` (``mu``, ``K x M``) and, by :attr:`posterior_form`, either the covariance itself
    (``"covariance"``, the default: ``cov_``, ``K x M x M``) or a square root (``"root"``:
    ``root_``, ``Sigma = R R^T``), with a constant ``c = hp_[:, 5]`` and the distance-grid caches
    ``_grids`` (:class:`WeightGridCache`, the ``max_cached_grids`` most recently used). Trials are
    logged in order (:meth:`_log_trials`) for :meth:`training_data` and for rebuilds.

    Both forms absorb a trial by the same rank-1 step (:meth:`_rank_one_step`,
    ``Sigma -= kappa w w^T``, ``mu += step w``, ``w = Sigma phi``; the engine's likelihood gives
    ``kappa`` and ``step``). The covariance form reads and writes ``Sigma`` directly: one
    matrix-vector product per trial, and a grid prediction reads only the ``m_t x M`` time rows
    of ``Sigma``; both are compiled loops that work in place
    (:mod:`engage.surrogates.hilbert.covariance_loops`, imported at their first use). The root form
    (Potter's step, ``R -= g w a^T``) needs two products per trial and
    all ``M x M`` entries of ``R`` per prediction, but keeps ``R``, which a weight-space sampler
    (:meth:`sample_grid`) multiplies by its normals every step; in the covariance form
    :meth:`sample_grid` factorises ``Sigma`` each call. Thompson sampling therefore asks for the
    root form (:meth:`keep_square_root`); every other strategy runs on the covariance form.

    Args:
        hyperparameters: Initial hyperparameters of every model (kept as
            ``initial_hyperparameters``; :meth:`hyperparameters` returns the current ones).
        basis: Basis size; default :func:`~engage.surrogates.hilbert.basis.basis_for_lengthscales`
            for the initial lengthscales (fixed at those values), computed in :meth:`start`. A
            domain-free :class:`~engage.surrogates.hilbert.sizing.BasisSpec` is resolved for the
            domain in :meth:`start` (how the presets size it; a domain it cannot serve is refused
            there with a :class:`~engage.system.errors.ConfigError`). A :class:`BasisConfig` is
            taken as it is, relative to whatever domain the engine starts on.
    """

    #: Number of distance grids whose variance caches are kept up to date.
    max_cached_grids = 4

    #: ``"covariance"`` (keep ``Sigma``) or ``"root"`` (keep ``R``, ``Sigma = R R^T``).
    posterior_form: str = "covariance"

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
        self._last_time_features: tuple[NDArray, Tensor] | None = None
        return k

    def __getstate__(self) -> dict:
        """The attributes less the scratch space (the last time features)."""
        state = dict(self.__dict__)
        state.pop("_last_time_features", None)
        return state

    def __setstate__(self, state: dict) -> None:
        """Restore the attributes; the scratch space starts empty."""
        self.__dict__.update(state)
        if "basis_" in state:
            self._last_time_features = None

    def _time_features(self, t: NDArray[np.float64]) -> Tensor:
        """``phi^t(t)``; the last result is reused for the same times (never modify it).

        A step of Algorithm 1 predicts at the replicates' times and then observes at the same
        times: one evaluation serves both.
        """
        last = self._last_time_features
        if last is not None and last[0].shape == t.shape and np.array_equal(last[0], t):
            return last[1]
        phi_t = self.basis_.time_features(torch.from_numpy(t))
        self._last_time_features = (t.copy(), phi_t)
        return phi_t

    def _features(self, t: NDArray[np.float64], d: NDArray[np.float64]) -> Tensor:
        """``phi(t, d) = [phi^t(t), phi^d(d)]`` of checked trials, ``n x M``."""
        phi_d = self.basis_.distance_features(torch.from_numpy(d))
        return torch.cat([self._time_features(t), phi_d], dim=-1)

    @property
    def n_features(self) -> int:
        """``M = m_t + m_d``, the weight dimension (last axis of :meth:`sample_grid`'s ``z``)."""
        return self.basis_.n_features

    def keep_square_root(self) -> None:
        """Keep the posterior as a square root ``R`` (Potter's form) from now on.

        A weight-space sampler draws ``mu + R z`` at every step, and a root kept up to date costs
        less than factorising ``Sigma`` each time. Called before :meth:`start`, the models start
        in the root form; after it, the current ``Sigma`` is factorised once.
        """
        if self.posterior_form == "root":
            return
        if hasattr(self, "cov_"):
            self.root_ = self._square_root()
            del self.cov_
        self.posterior_form = "root"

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

    # -- the posterior: its two forms -----------------------------------------------------

    def _set_posterior(self, mean: Tensor, spread: Tensor) -> None:
        """Replace ``mu`` and ``Sigma`` and rebuild the grid caches.

        ``spread`` is in this surrogate's :attr:`posterior_form`: ``Sigma`` or its root ``R``.
        """
        self.mean_ = mean.contiguous()  # the compiled steps write into NumPy views of these
        if self.posterior_form == "root":
            self.root_ = spread
        else:
            self.cov_ = spread.contiguous()
        self._rebuild_grids()

    def _set_prior(self) -> None:
        """Every model at its prior ``N(0, Lambda)`` (``Lambda``: the spectral densities)."""
        k, m = self.hp_.shape[0], self.basis_.n_features
        scale = torch.exp(0.5 * self.basis_.log_spectral_density(self.hp_))
        if self.posterior_form != "root":
            scale = scale * scale
        self._set_posterior(torch.zeros(k, m, dtype=DTYPE), torch.diag_embed(scale).contiguous())

    @staticmethod
    def _factor(cov: Tensor) -> Tensor:
        """A square root ``R`` of each ``Sigma`` (``R R^T = Sigma``), eigenvalues clipped at 0.

        ``Sigma`` kept by rank-1 steps is positive semi-definite only to rounding (the prior
        variances of high frequencies are tiny), so a Cholesky factorisation can fail; the
        symmetric root ``Q diag(sqrt(max(lambda, 0))) Q^T`` cannot.
        """
        values, vectors = torch.linalg.eigh(0.5 * (cov + cov.transpose(-1, -2)))
        return (vectors * values.clamp_min(0.0).sqrt().unsqueeze(-2)) @ vectors.transpose(-1, -2)

    def _square_root(self) -> Tensor:
        """``R`` with ``R R^T = Sigma``: ``root_`` itself, or a factor of ``cov_``."""
        return self.root_ if self.posterior_form == "root" else self._factor(self.cov_)

    def _rank_one_step(
        self,
        idx: Tensor,
        phi: Tensor,
        moments: Callable[[Tensor], tuple[Tensor, Tensor]],
    ) -> tuple[Tensor, Tensor]:
        """One rank-1 step for each of the (distinct) models ``idx`` at features ``phi``.

        With ``w = Sigma phi`` and ``v = phi^T Sigma phi``, ``(kappa, step) = moments(v)`` (the
        likelihood's part) and ``Sigma -= kappa w w^T``, ``mu += step w``. In the root form,
        ``a = R^T phi``, ``w = R a`` and ``R -= g w a^T`` with ``g = kappa / (1 + sqrt(1 - kappa
        v))`` (Potter), which is the same ``Sigma`` step. The grid caches are not touched.

        Returns:
            ``w`` (``n x M``) and ``kappa`` (``n``).
        """
        n, m = len(idx), self.basis_.n_features
        if (
            self.posterior_form != "root"
        ):  # in place, no gather (engage.surrogates.hilbert.covariance_loops)
            from engage.surrogates.hilbert.covariance_loops import (
                covariance_products,
                rank_one_update,
            )

            cov, rows = self.cov_.numpy(), idx.numpy()
            w = torch.empty(n, m, dtype=DTYPE)
            w_np = w.numpy()
            v_np = covariance_products(cov, rows, phi.contiguous().numpy(), w_np)
            kappa, step = moments(torch.from_numpy(v_np))
            kappa, step = kappa.contiguous(), step.contiguous()
            rank_one_update(cov, self.mean_.numpy(), rows, w_np, w_np, kappa.numpy(), step.numpy())
            return w, kappa
        # the root form, in place likewise (engage.surrogates.hilbert.root_loops)
        from engage.surrogates.hilbert.covariance_loops import rank_one_update
        from engage.surrogates.hilbert.root_loops import root_products

        root, rows = self.root_.numpy(), idx.numpy()
        a, w = torch.empty(n, m, dtype=DTYPE), torch.empty(n, m, dtype=DTYPE)
        v = torch.from_numpy(
            root_products(root, rows, phi.contiguous().numpy(), a.numpy(), w.numpy())
        )
        kappa, step = moments(v)
        g = kappa / (1.0 + torch.sqrt((1.0 - kappa * v).clamp_min(0.0)))
        rank_one_update(  # R -= g w a^T
            root,
            self.mean_.numpy(),
            rows,
            w.numpy(),
            a.numpy(),
            g.contiguous().numpy(),
            step.contiguous().numpy(),
        )
        return w, kappa

    def _update_grids(self, idx: Tensor, w: Tensor, kappa: Tensor) -> None:
        """Apply the steps ``Sigma -= kappa w w^T`` of models ``idx`` to every grid cache."""
        for grid in self._grids.values():
            grid.update(idx, w, kappa, self.basis_.m_time)

    def _quadratic(self, phi: Tensor, *, joint: bool) -> Tensor:
        """``phi Sigma phi^T`` per model: its diagonal or the whole matrix.

        ``phi`` is ``B x P x n x M`` (or ``n x M``, shared); the result ``B x P x n`` (diagonal)
        or ``B x P x n x n`` (``joint``).
        """
        b, p, m = self.n_replicates, self.n_positions, self.n_features
        if self.posterior_form == "root":
            rows = phi @ self.root_.view(b, p, m, m)
            return rows @ rows.transpose(-1, -2) if joint else (rows * rows).sum(-1)
        left = phi @ self.cov_.view(b, p, m, m)
        return left @ phi.transpose(-1, -2) if joint else (left * phi).sum(-1)

    def _distance_variance(self, phi_d: Tensor) -> Tensor:
        """``Phi^d_g Sigma_dd Phi^d_g'`` of every model at grid features ``phi_d``: ``K x G``."""
        m_t = self.basis_.m_time
        if self.posterior_form == "root":
            rows = torch.matmul(phi_d, self.root_[:, m_t:, :])
            return (rows * rows).sum(-1)
        left = torch.matmul(phi_d, self.cov_[:, m_t:, m_t:])
        return (left * phi_d).sum(-1)

    def _rebuild_grids(self) -> None:
        """Recompute every grid cache from the posterior, ``O(K G m_d M)``."""
        for grid in self._grids.values():
            grid.v = self._distance_variance(grid.phi_d)

    # -- prediction ----------------------------------------------------------------------------

    def _grid(self, distances: NDArray[np.float64]) -> WeightGridCache:
        grid = self._grids.get(distances)
        if grid is None:
            grid = WeightGridCache(
                distances.copy(), self.basis_.distance_features(torch.from_numpy(distances))
            )
            grid.v = self._distance_variance(grid.phi_d)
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
        assert grid.v is not None  # set when the cache is made
        b, p, m_t = self.n_replicates, self.n_positions, self.basis_.m_time
        phi_t = self._time_features(t)
        if (
            self.posterior_form != "root"
        ):  # one compiled pass (engage.surrogates.hilbert.covariance_loops)
            from engage.surrogates.hilbert.covariance_loops import grid_moments

            mean = torch.empty(b * p, len(d), dtype=DTYPE)
            var = torch.empty_like(mean)
            grid_moments(
                self.cov_.numpy(),
                self.mean_.numpy(),
                self.hp_[:, 5].contiguous().numpy(),
                phi_t.contiguous().numpy(),
                grid.phi_d_t,
                grid.v.contiguous().numpy(),
                mean.numpy(),
                var.numpy(),
            )
            return mean.view(b, p, -1), var.view(b, p, -1)
        mean = self._grid_mean(phi_t, grid)
        phi_k = phi_t.repeat_interleave(p, 0).unsqueeze(1)  # K x 1 x m_t
        u = torch.bmm(phi_k, self.root_[:, :m_t, :])  # (R_t^T phi^t)^T
        cross = torch.bmm(u, self.root_[:, m_t:, :].transpose(1, 2)).squeeze(1)  # R_d u
        time_var = (u * u).sum((1, 2)).unsqueeze(-1)
        var = time_var + 2.0 * cross @ grid.phi_d.T + grid.v
        return mean, var.view(b, p, -1).clamp_min_(0.0)

    def _predict_grid(
        self, t: NDArray[np.float64], d: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Posterior mean and latent variance at ``(time_h[b], distances_m[g])``, ``B x P x G``.

        ``var_g = phi^t' S_tt phi^t + 2 (S_dt phi^t) . Phi^d_g + Phi^d_g S_dd Phi^d_g'``, the last
        term from the grid's cache: ``O(m_t M + G m_d)`` per model instead of ``O(G M^2)`` (the
        root form: ``u = R_t^T phi^t``, ``S_dt phi^t = R_d u``, ``O(M^2 + G m_d)``).
        """
        mean, var = self._grid_moments(t, d)
        return mean.numpy(), var.numpy()

    def _grid_features(self, t: NDArray[np.float64], grid: WeightGridCache) -> Tensor:
        """``Phi_g = [phi^t(t_b), Phi^d_g]`` of each replicate's grid, ``B x 1 x G x M``."""
        phi_t = self._time_features(t)
        n_grid = grid.phi_d.shape[0]
        time_part = phi_t.unsqueeze(1).expand(-1, n_grid, -1)
        dist_part = grid.phi_d.unsqueeze(0).expand(len(t), -1, -1)
        return torch.cat([time_part, dist_part], dim=-1).unsqueeze(1)

    def _joint_grid(
        self, t: NDArray[np.float64], d: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Mean ``B x P x G`` and joint covariance ``Phi_g Sigma Phi_g^T`` (``B x P x G x G``)."""
        grid = self._grid(d)
        phi_g = self._grid_features(t, grid)
        cov = self._quadratic(phi_g, joint=True)
        phi_t = phi_g[:, 0, 0, : self.basis_.m_time]
        return self._grid_mean(phi_t, grid).numpy(), cov.numpy()

    def sample_grid(
        self,
        time_h: ArrayLike,
        distances_m: ArrayLike,
        z: ArrayLike | Tensor,
    ) -> NDArray[np.float64]:
        """Joint posterior draws on the grid, in weight space: ``f = c + Phi_g (mu + R z)``.

        ``R`` is ``root_`` in the root form; in the covariance form a square root of ``Sigma`` is
        computed each call (:meth:`keep_square_root` avoids that for a sampler).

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
        b, p, m = self.n_replicates, self.n_positions, self.n_features
        z_t = torch.as_tensor(z, dtype=DTYPE)
        if z_t.shape[-3:] != (b, p, m):
            raise InputDataError(f"z has shape {tuple(z_t.shape)}; expected (..., {b}, {p}, {m})")
        from engage.surrogates.hilbert.root_loops import root_grid_draws

        lead = z_t.shape[:-3]
        normals = z_t.reshape(-1, b * p, m).contiguous().numpy()
        out = np.empty((normals.shape[0], b * p, len(d)))
        root_grid_draws(
            self._square_root().contiguous().numpy(),
            self.mean_.numpy(),
            self.hp_[:, 5].contiguous().numpy(),
            normals,
            self._time_features(t).contiguous().numpy(),
            grid.phi_d_t,
            out,
        )
        return out.reshape(*lead, b, p, len(d))

    def _point_features(self, x: NDArray[np.float64]) -> Tensor:
        xt = torch.from_numpy(x)
        return self.basis_.features(xt[..., 0], xt[..., 1])

    def _point_mean(self, phi: Tensor) -> Tensor:
        b, p, m = self.n_replicates, self.n_positions, self.n_features
        return self.hp_[:, 5].reshape(b, p, 1) + (phi @ self.mean_.reshape(b, p, m, 1)).squeeze(-1)

    def _predict_points(
        self, x: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Marginal mean and latent variance at ``x`` (``B x P x n x 2``): ``B x P x n`` each."""
        phi = self._point_features(x)
        return self._point_mean(phi).numpy(), self._quadratic(phi, joint=False).numpy()

    def _joint_points(
        self, x: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Joint posterior at ``x`` (``B x P x q x 2``): mean ``B x P x q``, cov ``B x P x q x q``.

        ``cov = Phi Sigma Phi^T`` per model.
        """
        phi = self._point_features(x)
        return self._point_mean(phi).numpy(), self._quadratic(phi, joint=True).numpy()

    # -- data ----------------------------------------------------------------------------------

    def _trial_log(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Every trial so far as ``(model index, time, distance, y)`` arrays, in order."""
        if len(self._log) > 1:
            flat, t, d, y = (np.concatenate([p[i] for p in self._log]) for i in range(4))
            self._log = [(flat, t, d, y)]
        return self._log[0]

    def _training_data(
        self, replicate: int, position: int
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if not self._log:
            return np.zeros((0, 2)), np.zeros(0)
        flat, t, d, yv = self._trial_log()
        sel = flat == replicate * self.n_positions + position
        return np.stack([t[sel], d[sel]], axis=1), yv[sel].copy()
