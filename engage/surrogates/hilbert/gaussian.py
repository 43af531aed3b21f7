"""The constant-cost engine: a reduced-rank Hilbert-space GP (Solin & Särkkä 2020), batched.

Use :class:`HilbertGP` for whole studies (hundreds of replicates x thousands of trials) and
whenever hyperparameters are refitted during a run: one trial costs ``O(M^2)`` per model and a
grid prediction ``O(M^2 + G m_d)``, whatever the number of trials ``n``, all ``B x P`` models
advancing together in a few batched torch operations; a marginal-likelihood refit works from
sufficient statistics, also independent of ``n``
(:func:`engage.surrogates.fitting.weight_space.fit_hilbert_gp`). Use the exact GP
(:mod:`engage.surrogates.exact`) as the reference: the Hilbert GP agrees with it only where its
basis matches the lengthscales (:mod:`engage.surrogates.hilbert.basis` gives the measured
errors of :data:`PAPER_BASIS` and :data:`FITTED_BASIS`).
"""

from __future__ import annotations

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor

from engage.surrogates.checks import Trials
from engage.surrogates.hilbert.basis import DTYPE
from engage.surrogates.hilbert.engine import BasisSurrogate
from engage.surrogates.hilbert.statistics import SufficientStatistics

__all__ = ["HilbertGP"]


class HilbertGP(BasisSurrogate):
    """``B x P`` reduced-rank additive GPs in weight space (Solin & Särkkä 2020), batched.

    Per model, features ``phi(t, d) = [phi^t(t), phi^d(d)]`` (see the module docstring) and prior
    ``w ~ N(0, Lambda)``; the posterior ``N(mu, Sigma)`` is updated per trial by the Kalman step

    ``w = Sigma phi``, ``beta = sigma^2 + phi^T w``,
    ``mu += w (y - c - phi^T mu) / beta``,  ``Sigma -= w w^T / beta``,

    Eqs 5-6 of the paper in weight space. ``Sigma`` is kept as it is (the default covariance
    form) or as a square root ``R`` updated by Potter's step ``R -= w a^T / (beta +
    sqrt(sigma^2 beta))``, ``a = R^T phi`` (the root form, which Thompson sampling asks for:
    :meth:`keep_square_root`). Predictions are ``mean = c + phi^T mu`` and ``var = phi^T Sigma
    phi``; on a distance grid at one time per replicate they cost ``O(m_t M + G m_d)`` per model
    (:meth:`predict_grid`, with the per-grid cache
    :class:`~engage.surrogates.hilbert.engine.WeightGridCache`) instead of ``O(G M^2)``.
    Thompson samples are ``Phi_g (mu + R z)`` (:meth:`sample_grid`).

    The sufficient statistics (``Phi^T Phi`` ...) are accumulated lazily from the trial log, in
    large batched chunks, when :meth:`sufficient_statistics` or :meth:`set_hyperparameters` need
    them (as a refit does: :func:`engage.surrogates.fitting.refit`); the posterior is then rebuilt
    exactly (a Cholesky of ``I + D Phi^T Phi D / sigma^2``, ``D = Lambda^(1/2)``).

    Thread settings are the caller's (one thread per process is fastest here).

    Args:
        hyperparameters: Initial hyperparameters of every model (kept as
            ``initial_hyperparameters``; :meth:`hyperparameters` returns the current ones).
        basis: Basis size; default :func:`basis_for_lengthscales` for the initial lengthscales
            (fixed at those values), computed in :meth:`start`. Use :data:`FITTED_BASIS` (or size
            one for your bounds) for a surrogate whose hyperparameters are refitted.

    Example:
        >>> import numpy as np
        >>> from engage.surrogates.hilbert.basis import PAPER_BASIS
        >>> gp = HilbertGP(basis=PAPER_BASIS)
        >>> gp.start(2, 3, (0.0, 12.0), (0.0, 5.0))
        >>> gp.observe(np.array([0, 2]), np.array([1.0, 6.0]), np.array([2.0, 3.0]),
        ...            np.array([1.0, 0.0]), np.array([True, True]))
        >>> mean, var = gp.predict_grid(np.array([1.0, 6.0]), np.linspace(0.0, 5.0, 51))
        >>> mean.shape, gp.n_observations.tolist()
        ((2, 3, 51), [[1, 0, 0], [0, 0, 1]])
        >>> bool(mean[0, 0, 20] > 0.0), bool(abs(mean[0, 1, 20]) < 1e-12)
        (True, True)
    """

    # -- lifecycle -----------------------------------------------------------------------

    def _start(self) -> None:
        """Create empty models (the prior) for ``n_replicates x n_positions``."""
        k = self._start_basis()
        m = self.basis_.n_features
        self.gram_ = torch.zeros(k, m, m, dtype=DTYPE)
        self.phi_y_ = torch.zeros(k, m, dtype=DTYPE)
        self.phi_one_ = torch.zeros(k, m, dtype=DTYPE)
        self.yy_ = torch.zeros(k, dtype=DTYPE)
        self.sum_y_ = torch.zeros(k, dtype=DTYPE)
        self._n_flushed = 0
        self._rebuild_posterior(from_prior=True)

    # -- learning --------------------------------------------------------------------------

    def _observe(self, trials: Trials) -> None:
        """Add trial ``(time_h[b], distance_m[b]) -> y[b]`` to model ``(b, position[b])``.

        One Kalman step per active replicate, all replicates in a few batched operations:
        ``kappa = 1 / beta``, ``step = (y - c - phi^T mu) / beta``
        (:meth:`~engage.surrogates.hilbert.engine.BasisSurrogate._rank_one_step`).
        """
        flat, t, d, yv = self._log_trials(trials)
        idx = torch.from_numpy(flat)
        phi = self._features(t, d)
        hp = self.hp_.index_select(0, idx)
        noise = hp[:, 4]
        resid = torch.from_numpy(yv) - hp[:, 5] - (phi * self.mean_.index_select(0, idx)).sum(-1)

        def moments(v: Tensor) -> tuple[Tensor, Tensor]:
            inv_beta = 1.0 / (noise + v)
            return inv_beta, resid * inv_beta

        w, kappa = self._rank_one_step(idx, phi, moments)
        self._update_grids(idx, w, kappa)

    def sufficient_statistics(self) -> SufficientStatistics:
        """The sufficient statistics of every model (batch ``B x P``), brought up to date."""
        self._flush()
        b, p, m = self.n_replicates, self.n_positions, self.basis_.n_features
        return SufficientStatistics(
            basis=self.basis_,
            gram=self.gram_.reshape(b, p, m, m),
            phi_y=self.phi_y_.reshape(b, p, m),
            phi_one=self.phi_one_.reshape(b, p, m),
            yy=self.yy_.reshape(b, p),
            sum_y=self.sum_y_.reshape(b, p),
            n=torch.from_numpy(self.n_.astype(np.float64)).reshape(b, p),
        )

    def _flush(self) -> None:
        """Fold the trials logged since the last flush into the sufficient statistics."""
        pending = self._log[self._n_flushed :]
        if not pending:
            return
        flat = np.concatenate([p[0] for p in pending])
        t = np.concatenate([p[1] for p in pending])
        d = np.concatenate([p[2] for p in pending])
        yv = np.concatenate([p[3] for p in pending])
        self._log[self._n_flushed :] = [(flat, t, d, yv)]
        self._n_flushed = len(self._log)
        order = np.argsort(flat, kind="stable")
        models, starts, counts = np.unique(flat[order], return_index=True, return_counts=True)
        y_t = torch.from_numpy(yv[order])
        idx = torch.from_numpy(flat[order])
        phi = self.basis_.features(torch.from_numpy(t[order]), torch.from_numpy(d[order]))
        # Phi_k^T Phi_k per model on its contiguous block of sorted rows: compute-bound GEMMs
        # instead of a memory-bound scatter of n outer products.
        for k, start, count in zip(models.tolist(), starts.tolist(), counts.tolist(), strict=True):
            block = phi[start : start + count]
            self.gram_[k].addmm_(block.T, block)
        self.phi_y_.index_add_(0, idx, phi * y_t.unsqueeze(-1))
        self.phi_one_.index_add_(0, idx, phi)
        self.yy_.index_add_(0, idx, y_t * y_t)
        self.sum_y_.index_add_(0, idx, y_t)

    def _rebuild_posterior(self, *, from_prior: bool = False) -> None:
        """Rebuild ``Sigma`` (or ``R``) and ``mu`` exactly from the statistics, ``O(M^3)`` a model.

        With ``A_v = I + D G D / sigma^2 = L L^T``: ``Sigma = D A_v^-1 D`` (covariance form;
        ``A_v^-1`` from ``L``), ``R = D L^-T`` (root form) and
        ``mu = Sigma (Phi^T y - c Phi^T 1) / sigma^2``.
        """
        if from_prior:
            self._set_prior()
            return
        self._flush()
        m = self.basis_.n_features
        scale = torch.exp(0.5 * self.basis_.log_spectral_density(self.hp_))
        noise, c = self.hp_[:, 4], self.hp_[:, 5]
        a = scale.unsqueeze(-1) * self.gram_ * (scale / noise.unsqueeze(-1)).unsqueeze(-2)
        a.diagonal(dim1=-2, dim2=-1).add_(1.0)
        chol = torch.linalg.cholesky(a)
        del a  # K x M x M each: the fewer alive at once, the lower a refit's peak memory
        rhs = (self.phi_y_ - c.unsqueeze(-1) * self.phi_one_) / noise.unsqueeze(-1)
        if self.posterior_form == "root":
            eye = torch.eye(m, dtype=DTYPE).expand(len(chol), m, m)
            inv_chol_t = torch.linalg.solve_triangular(chol, eye, upper=False).transpose(-1, -2)
            del chol
            root = (scale.unsqueeze(-1) * inv_chol_t).contiguous()
            del inv_chol_t
            tmp = torch.bmm(root.transpose(-1, -2), rhs.unsqueeze(-1))
            self._set_posterior(torch.bmm(root, tmp).squeeze(-1), root)
        else:
            cov = torch.cholesky_inverse(chol)  # A_v^-1, then D A_v^-1 D in place
            del chol
            cov.mul_(scale.unsqueeze(-1)).mul_(scale.unsqueeze(-2))
            self._set_posterior(torch.bmm(cov, rhs.unsqueeze(-1)).squeeze(-1), cov)

    def _rebuild(self) -> None:
        self._rebuild_posterior()

    def _trial_log(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        self._flush()
        return self._log[0] if len(self._log) == 1 else self._consolidate()

    def _consolidate(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        flat, t, d, y = (np.concatenate([p[i] for p in self._log]) for i in range(4))
        merged = (flat, t, d, y)
        self._log = [merged]
        self._n_flushed = 1
        return merged
