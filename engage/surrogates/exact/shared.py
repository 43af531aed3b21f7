"""A shared exact GP across positions: what is seen at one position informs the others.

Use :class:`SharedPositionGP` when the positions are believed to be alike -- the same mall, the
same passers-by -- so that trials at one position should also move the posterior at the others
(issue 3). Per replicate it is *one* exact GP over ``(position, time, distance)`` whose kernel
multiplies the paper's additive kernel (Eq. 2) by a categorical position kernel, in the spirit of
BoTorch's ``MixedSingleTaskGP``. With ``position_correlation = 0`` it is the paper's model (one
independent GP per position,
:class:`~engage.surrogates.exact.independent.ExactIncrementalGP`, to rounding); with ``1`` the
position is ignored. Prefer :class:`~engage.surrogates.exact.independent.ExactIncrementalGP` for
reproducing the paper: it is cheaper (its ``n`` counts the trials of one position only).

The engine is the exact engine's, generalised: one Cholesky row per trial and grid caches kept
row by row (see :mod:`engage.surrogates.exact.cholesky`); run it one thread per process too.
Hyperparameters are one :class:`~engage.surrogates.base.GPHyperparameters` per replicate, so
:func:`engage.surrogates.fitting.refit` (which fits each position alone) does not apply.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from engage.surrogates.base import CheckedSurrogate
from engage.surrogates.checks import EXACT_RULE, Trials, check_correlation
from engage.surrogates.exact.cholesky import (
    CholeskyGP,
    ExactGridCache,
    append_trials,
    rbf,
    warn_jitter,
)
from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS, GPHyperparameters
from engage.system.errors import ConfigError
from engage.system.validation import Integer, check

__all__ = ["SharedPositionGP"]

FloatArray = NDArray[np.float64]


class _SharedGP(CholeskyGP):
    """One replicate's exact GP over ``(position, t, d)``, grown one Cholesky row per trial.

    Storage, packed solves and the component kernels are :class:`CholeskyGP`'s; every method whose
    answer depends on the kernel is overridden to multiply by the position factor
    ``c(p, p') = rho + (1 - rho) [p = p']``; those that need the test position take it as an
    extra trailing argument, so a call in the base form fails instead of ignoring positions.
    The grid cache of a grid ``g`` (``G`` points) holds ``M = [M_0 | ... | M_{P-1}]``
    (``n x P G``), ``M_p = L^-1 diag(c_p) k_d(D, g)`` with ``c_p[i] = c(p_i, p)``, with its
    column norms and ``M^T v``.
    """

    def __init__(self, hp: GPHyperparameters, n_positions: int, correlation: float, max_grids: int):
        self.n_positions = n_positions
        self.correlation = correlation
        super().__init__(hp, max_grids)

    # -- storage ---------------------------------------------------------------------------
    def _allocate(self, capacity: int) -> None:
        super()._allocate(capacity)
        self.positions = np.zeros(capacity, dtype=np.int64)

    def _grow(self) -> None:
        n, positions = self.n, self.positions
        super()._grow()
        self.positions[:n] = positions[:n]

    # -- kernels ---------------------------------------------------------------------------
    def position_factor(self, position: ArrayLike) -> FloatArray:
        """``c(p_i, position_j)`` for the training positions ``p_i``, ``n x len(position)``."""
        rho = self.correlation
        same = self.positions[: self.n, None] == np.asarray(position)[None, :]
        return rho + (1.0 - rho) * same

    def k_cross(  # type: ignore[override]  # by design: takes the position too
        self, x: FloatArray, position: ArrayLike
    ) -> FloatArray:
        """``k(X_train, x)`` for points ``x`` (``q x 2``) at ``position`` (``q``), ``n x q``."""
        return (self.k_time(x[:, 0]) + self.k_distance(x[:, 1])) * self.position_factor(position)

    # -- updates ---------------------------------------------------------------------------
    def append(  # type: ignore[override]  # by design: takes the position too
        self, t: float, d: float, y: float, position: int
    ) -> float | None:
        """Add one trial at ``position``; return the pivot before jitter if it needed jitter.

        As :meth:`CholeskyGP.append` with ``k = c_p (k_t(T, t) + k_d(D, d))``; the grid cache gains
        the row ``(c(position, q) k_d(d, g) - l^T M_q) / L_nn`` in each block ``q``.
        Cost O(n^2 + n P G).
        """
        hp = self.hp
        k = self.k_cross(np.array([[t, d]]), [position])[:, 0] if self.n > 0 else None
        scale = np.full(self.n_positions, self.correlation)
        scale[position] = 1.0

        def prior_row(grid: FloatArray) -> FloatArray:
            kd = rbf(hp.distance_outputscale, hp.distance_lengthscale_m, d, grid)
            return np.multiply.outer(scale, kd).ravel()

        repaired = self._append_row(t, d, y, k, prior_row)
        self.positions[self.n - 1] = position
        return repaired

    def refactorise(self, hp: GPHyperparameters) -> list[float]:
        """Adopt ``hp`` and recompute ``L`` and ``v`` from the stored trials (O(n^3)).

        :meth:`CholeskyGP.refactorise` with the position factor in the Gram matrix: a batch
        Cholesky, or, if it fails or has a pivot below :data:`PIVOT_TOLERANCE`, a row-by-row
        rebuild with the jitter rule of :meth:`append`. Returns the pivots that needed jitter.
        """
        n = self.n
        x = self.inputs[:n].copy()
        y = self.outcomes[:n].copy()
        positions = self.positions[:n].copy()
        return self._refactorise(
            hp,
            lambda: self.k_cross(x, positions),
            lambda: [
                self.append(float(t), float(d), float(o), int(p))
                for (t, d), o, p in zip(x, y, positions, strict=True)
            ],
        )

    # -- grid predictions ------------------------------------------------------------------
    def grid_cache(self, grid: FloatArray) -> ExactGridCache:
        """The cache of ``M`` for ``grid``, built in O(n^2 P G) if not held (LRU out)."""
        width = self.n_positions * grid.size

        def prior() -> FloatArray:
            factor = self.position_factor(np.arange(self.n_positions))  # n x P
            cross = factor[:, :, None] * self.k_distance(grid)[:, None, :]
            return cross.reshape(self.n, width)

        return self._grid_cache(grid, width, prior)

    def _time_terms(  # type: ignore[override]  # by design: one term per position
        self, t: float, cache: ExactGridCache
    ) -> list[tuple[float, float, FloatArray]]:
        """Per position ``p``: ``(a^T v, ||a||^2, M_p^T a)``, ``a = L^-1 (c_p k_t(T, t))``.

        One triangular solve per position plus O(n P G).
        """
        n, size = self.n, cache.grid.size
        if n == 0:
            return [(0.0, 0.0, np.zeros(size))] * self.n_positions
        kt = self.k_time(t)
        factor = self.position_factor(np.arange(self.n_positions))
        w, v, terms = cache.w[:n], self.v[:n], []
        for p in range(self.n_positions):
            a = self.solve(kt * factor[:, p], overwrite=True)
            terms.append((float(a @ v), float(a @ a), a @ w[:, p * size : (p + 1) * size]))
        return terms

    def predict_grid(self, t: float, grid: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Mean and latent variance, ``P x G``, at time ``t`` on ``grid`` for every position."""
        hp = self.hp
        cache = self.grid_cache(grid)
        shape = (self.n_positions, grid.size)
        terms = self._time_terms(t, cache)
        av, aa = (np.array([term[i] for term in terms])[:, None] for i in (0, 1))
        wa = np.stack([term[2] for term in terms])
        mean = hp.mean_constant + av + cache.wv.reshape(shape)
        var = hp.time_outputscale + hp.distance_outputscale
        var = var - (aa + 2.0 * wa + cache.col_sq.reshape(shape))
        return mean, np.maximum(var, 0.0)

    def joint_grid(self, t: float, grid: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Mean ``P x G`` and joint covariance within each position ``P x G x G``."""
        hp = self.hp
        cache = self.grid_cache(grid)
        size, n = grid.size, self.n
        prior = hp.time_outputscale + rbf(
            hp.distance_outputscale, hp.distance_lengthscale_m, grid, grid
        )
        mean = np.empty((self.n_positions, size))
        cov = np.empty((self.n_positions, size, size))
        for p, (av, aa, wa) in enumerate(self._time_terms(t, cache)):
            block = slice(p * size, (p + 1) * size)
            w = cache.w[:n, block]
            mean[p] = hp.mean_constant + av + cache.wv[block]
            cov_p = prior - (aa + wa[:, None] + wa[None, :] + w.T @ w)
            cov[p] = 0.5 * (cov_p + cov_p.T)
        return mean, cov

    # -- arbitrary points ------------------------------------------------------------------
    def _point_terms(  # type: ignore[override]  # by design: takes the position too
        self, x: FloatArray, position: NDArray[np.int64]
    ) -> FloatArray:
        """``A = L^-1 k(X, x)`` for points ``x`` (``q x 2``) at ``position`` (``q``), ``n x q``."""
        cross = self.k_cross(x, position)
        if x.shape[0] == 1:
            return self.solve(cross[:, 0], overwrite=True)[:, None]
        return self.solve_many(cross)

    def predict_points(  # type: ignore[override]  # by design: takes the position too
        self, x: FloatArray, position: NDArray[np.int64]
    ) -> tuple[FloatArray, FloatArray]:
        """Marginal mean and latent variance at points ``x`` (``q x 2``) at ``position`` (``q``)."""
        hp = self.hp
        prior = np.full(x.shape[0], hp.time_outputscale + hp.distance_outputscale)
        if self.n == 0 or x.shape[0] == 0:
            return np.full(x.shape[0], hp.mean_constant), prior
        a = self._point_terms(x, position)
        mean = hp.mean_constant + a.T @ self.v[: self.n]
        var = prior - np.einsum("ij,ij->j", a, a)
        return mean, np.maximum(var, 0.0)

    def joint_points(  # type: ignore[override]  # by design: takes the position too
        self, x: FloatArray, position: NDArray[np.int64]
    ) -> tuple[FloatArray, FloatArray]:
        """Joint mean and covariance at points ``x`` (``q x 2``) at ``position`` (``q``)."""
        hp = self.hp
        rho = self.correlation
        prior = rbf(hp.time_outputscale, hp.time_lengthscale_h, x[:, 0], x[:, 0]) + rbf(
            hp.distance_outputscale, hp.distance_lengthscale_m, x[:, 1], x[:, 1]
        )
        prior *= rho + (1.0 - rho) * np.equal.outer(position, position)
        if self.n == 0 or x.shape[0] == 0:
            return np.full(x.shape[0], hp.mean_constant), prior
        a = self._point_terms(x, position)
        mean = hp.mean_constant + a.T @ self.v[: self.n]
        cov = prior - a.T @ a
        return mean, 0.5 * (cov + cov.T)


class SharedPositionGP(CheckedSurrogate):
    r"""Per replicate, one exact GP over ``(position, time, distance)`` shared by all positions.

    The kernel of replicate ``b`` is the paper's additive kernel (Eqs 2 and 4) times a position
    factor:

    ``k((p, t, d), (p', t', d')) = [s_t k_t(t, t') + s_d k_d(d, d')] (rho + (1 - rho) [p = p'])``

    with noise ``sigma^2`` and constant mean ``c``. ``rho`` (``position_correlation``) is the
    prior correlation of the success surfaces of two different positions: ``rho = 0`` gives the
    paper's independent GPs, ``rho = 1`` one surface for all positions. The factor is BoTorch's
    ``IndexKernel`` with ``B = rho 1 1^T + (1 - rho) I``, and for one categorical input the
    Hamming ``CategoricalKernel`` of ``MixedSingleTaskGP`` with ``rho = exp(-1 / l)``.

    With ``L`` the lower Cholesky factor of ``K + sigma^2 I`` over the replicate's ``n`` trials
    (all positions) and ``v = L^-1 (y - c)``, a trial appends one row to ``L`` (one triangular
    solve, O(n^2)). For position ``p`` at time ``t`` the grid cross-covariance is
    ``c_p * (k_t(T, t) 1^T + K_d(D, grid))`` with ``c_p[i] = rho + (1 - rho) [p_i = p]``, so with
    ``a_p = L^-1 (c_p * k_t(T, t))`` (one solve per position) and the cached
    ``M_p = L^-1 diag(c_p) K_d(D, grid) = rho W_all + (1 - rho) W_p`` (kept row by row, with its
    squared column norms and ``M_p^T v``):

    ``mean_pg = c + a_p^T v + (M_p^T v)_g``,
    ``var_pg = s_t + s_d - (||a_p||^2 + 2 a_p^T M_pg + ||M_pg||^2)``.

    An update costs O(n^2 + n P G) and a grid prediction O(P n^2 + n P G); the first use of a
    grid builds its cache in O(n^2 P G). Memory is about ``4 n^2 + 8 n P G`` bytes per replicate
    and cached grid. Numerical breakdown is repaired with jitter and a :class:`NumericalWarning`,
    as in :class:`~engage.surrogates.exact.independent.ExactIncrementalGP`.

    :meth:`joint_grid` and :meth:`joint_points` give the joint posterior *within* each position
    (the :class:`~engage.surrogates.base.Surrogate` interface); positions are correlated a
    posteriori too, but that cross-covariance is not returned.

    Args:
        hyperparameters: the hyperparameters of every replicate at :meth:`start` (Table I by
            default).
        position_correlation: ``rho`` in ``[0, 1]``.
        max_cached_grids: how many distance grids to keep ``M`` for (each costs O(n P G) per
            trial).

    Example:
        >>> import numpy as np
        >>> gp = SharedPositionGP(position_correlation=0.5)
        >>> gp.start(1, 2, (0.0, 12.0), (0.0, 5.0))
        >>> one = np.ones(1)
        >>> gp.observe(one.astype(int), 2.0 * one, one, one, one.astype(bool))  # at position 1
        >>> mean, var = gp.predict_grid(2.0 * one, np.array([1.0, 5.0]))
        >>> np.round(mean[0], 4).tolist()  # position 0 learns half as much as position 1
        [[0.1667, 0.0834], [0.3333, 0.1667]]
        >>> np.round(var[0], 4).tolist()
        [[0.9167, 0.9792], [0.6667, 0.9166]]
    """

    hyperparameter_rule = EXACT_RULE
    predicts_outside_domain = True

    def __init__(
        self,
        hyperparameters: GPHyperparameters = PAPER_HYPERPARAMETERS,
        position_correlation: float = 0.5,
        max_cached_grids: int = 2,
    ):
        self.initial_hyperparameters = hyperparameters
        self.position_correlation = position_correlation
        self.max_cached_grids = max_cached_grids

    # -- lifecycle -------------------------------------------------------------------------
    def _start(self) -> None:
        """Create ``n_replicates`` empty shared models over ``n_positions`` positions (the prior).

        Raises:
            ConfigError: if ``position_correlation`` is not in ``[0, 1]``.
        """
        rho = check_correlation(self.position_correlation)
        max_grids = check("max_cached_grids", self.max_cached_grids, Integer(1))
        self.models_ = [
            _SharedGP(self.initial_hyperparameters, self.n_positions, rho, max_grids)
            for _ in range(self.n_replicates)
        ]

    # -- observe ---------------------------------------------------------------------------
    def _observe(self, trials: Trials) -> None:
        """Append trial ``(position[b], time_h[b], distance_m[b]) -> y[b]`` to replicate ``b``.

        Warns:
            NumericalWarning: if a new Cholesky pivot needed jitter.
        """
        models = self.models_
        append_trials(
            "SharedPositionGP", trials, lambda b, p, t, d, y: models[b].append(t, d, y, p)
        )

    # -- predictions -----------------------------------------------------------------------
    def _predict_grid(self, t: FloatArray, grid: FloatArray) -> tuple[FloatArray, FloatArray]:
        """One triangular solve per position plus O(n P G) per replicate once cached."""
        mean = np.empty((len(self.models_), self.n_positions, grid.size))
        var = np.empty_like(mean)
        for b, model in enumerate(self.models_):
            mean[b], var[b] = model.predict_grid(float(t[b]), grid)
        return mean, var

    def _joint_grid(self, t: FloatArray, grid: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``Cov_pgh = s_t + k_d(d_g, d_h) - (a_p + M_pg)^T (a_p + M_ph)``; O(P (n^2 + n G^2))."""
        n_grid = grid.size
        mean = np.empty((len(self.models_), self.n_positions, n_grid))
        cov = np.empty((len(self.models_), self.n_positions, n_grid, n_grid))
        for b, model in enumerate(self.models_):
            mean[b], cov[b] = model.joint_grid(float(t[b]), grid)
        return mean, cov

    def _predict_points(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """One triangular solve with the ``n x P q`` cross-covariance per replicate."""
        n_pos, q = points.shape[1], points.shape[2]
        position = np.repeat(np.arange(n_pos), q)
        mean = np.empty(points.shape[:3])
        var = np.empty_like(mean)
        for b, model in enumerate(self.models_):
            m, v = model.predict_points(points[b].reshape(n_pos * q, 2), position)
            mean[b], var[b] = m.reshape(n_pos, q), v.reshape(n_pos, q)
        return mean, var

    def _joint_points(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Joint posterior within each position: ``Cov = K(x, x) - A^T A``."""
        q = points.shape[2]
        mean = np.empty(points.shape[:3])
        cov = np.empty(points.shape[:3] + (q,))
        for b, model in enumerate(self.models_):
            for p in range(self.n_positions):
                mean[b, p], cov[b, p] = model.joint_points(points[b, p], np.full(q, p))
        return mean, cov

    # -- hyperparameters and data ----------------------------------------------------------
    def hyperparameters(self) -> list[list[GPHyperparameters]]:
        """Current hyperparameters, ``[replicate][position]`` (one set repeated per position)."""
        self._started()
        return [[model.hp] * model.n_positions for model in self.models_]

    def _set_hyperparameters(self, hyperparameters: list[list[GPHyperparameters]]) -> None:
        """Refactorise every replicate from its stored trials under its new hyperparameters.

        O(n^3) per replicate (a batch Cholesky); grid caches are dropped and rebuilt on next use.
        ``position_correlation`` is not changed. The entries of one replicate must be equal (one
        shared model per replicate).

        Raises:
            ConfigError: if the entries of a replicate differ (nothing changes).

        Warns:
            NumericalWarning: if the new factor needed jitter.
        """
        for b, hp_row in enumerate(hyperparameters):
            for p, hp in enumerate(hp_row):
                if hp != hp_row[0]:
                    raise ConfigError(
                        f"hyperparameters[{b}][{p}] = {hp!r} differs from "
                        f"hyperparameters[{b}][0] = {hp_row[0]!r}; SharedPositionGP has one set "
                        "per replicate, shared by its positions"
                    )
        repaired: list[tuple[int, int | None, float]] = []
        for b, (model, hp_row) in enumerate(zip(self.models_, hyperparameters, strict=True)):
            repaired.extend((b, None, pivot) for pivot in model.refactorise(hp_row[0]))
        if repaired:
            warn_jitter("SharedPositionGP", repaired)

    def _training_data(self, replicate: int, position: int) -> tuple[FloatArray, FloatArray]:
        model = self.models_[replicate]
        mask = model.positions[: model.n] == position
        return model.inputs[: model.n][mask].copy(), model.outcomes[: model.n][mask].copy()

    @property
    def n_observations(self) -> NDArray[np.int64]:
        """Number of trials seen at each position of each replicate, ``B x P``."""
        self._started()
        return np.array(
            [np.bincount(m.positions[: m.n], minlength=m.n_positions) for m in self.models_],
            dtype=np.int64,
        ).reshape(self._shape)
