"""The core of both exact engines: one GP whose Cholesky factor grows one row per trial.

Use :class:`CholeskyGP` to build an exact engine: it holds one GP's trials, the packed lower
Cholesky factor ``L`` of ``K + sigma^2 I`` and ``v = L^-1 (y - c)``, appends a row per trial
(O(n^2)), refactorises after a hyperparameter change (O(n^3)) and keeps, per distance grid, the
cache ``W = L^-1 k_d(D, grid)`` (:class:`ExactGridCache`, held by the one rule of
:class:`~engage.surrogates.caches.GridCaches`).
:class:`~engage.surrogates.exact.independent.ExactIncrementalGP` keeps one per (replicate,
position); :class:`~engage.surrogates.exact.shared.SharedPositionGP` one per replicate, supplying
only its kernel column, Gram matrix and prior rows. Numerical breakdown
(a pivot at most :data:`PIVOT_TOLERANCE` of the prior variance) is repaired by :data:`JITTER`
and reported by :func:`warn_jitter` as a :class:`NumericalWarning`.

Run one process per core with ``OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1``: every
operation here is a level-2 BLAS call on one GP, and multithreaded BLAS only adds overhead.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cholesky, solve_triangular
from scipy.linalg.blas import dtpsv
from scipy.linalg.lapack import dtpttr, dtrttp

from engage.surrogates.caches import GridCaches
from engage.surrogates.checks import Trials
from engage.surrogates.hyperparameters import GPHyperparameters

__all__ = [
    "JITTER",
    "PIVOT_TOLERANCE",
    "CholeskyGP",
    "ExactGridCache",
    "NumericalWarning",
    "append_trials",
    "packed_size",
    "rbf",
    "warn_jitter",
]

FloatArray = NDArray[np.float64]

#: A new Cholesky pivot ``L_nn^2`` at or below this fraction of ``s_t + s_d + sigma^2`` is
#: treated as numerical breakdown (e.g. many duplicate inputs with a tiny noise variance).
PIVOT_TOLERANCE = 1e-10
#: Jitter added to such a pivot, as a fraction of ``s_t + s_d + sigma^2`` (GPyTorch's first
#: float64 jitter is 1e-8 too).
JITTER = 1e-8
_INITIAL_CAPACITY = 64
_MIN_GROWTH = 64
#: Buffers grow by this factor. The packed factor's memory goes as capacity^2, so doubling would
#: waste up to 4x right after a growth; 1.25 wastes at most 1.56x and still copies only O(n) per
#: trial on average.
_GROWTH = 1.25


class NumericalWarning(RuntimeWarning):
    """A surrogate hit numerical trouble and repaired it (e.g. by adding jitter)."""


def rbf(
    scale: float, lengthscale: float, a: FloatArray | float, b: FloatArray | float
) -> FloatArray:
    """``scale * exp(-(a_i - b_j)^2 / (2 lengthscale^2))``, shape ``a.shape + b.shape``."""
    out = np.subtract.outer(a, b)
    out *= out
    out *= -0.5 / (lengthscale * lengthscale)
    np.exp(out, out=out)
    out *= scale
    return out


def packed_size(n: int) -> int:
    """Length of the row-major packed lower triangle of an ``n x n`` matrix."""
    return n * (n + 1) // 2


class ExactGridCache:
    """``W = L^-1 k_d(D, grid)`` for one distance grid, kept up to date row by row.

    ``w`` is a row buffer (``capacity x G``); rows ``:n`` are valid. ``col_sq`` holds the squared
    column norms ``||W[:, g]||^2`` and ``wv`` holds ``W^T v``.
    """

    __slots__ = ("grid", "w", "col_sq", "wv")

    def __init__(self, grid: FloatArray, w: FloatArray, col_sq: FloatArray, wv: FloatArray):
        self.grid = grid
        self.w = w
        self.col_sq = col_sq
        self.wv = wv


class CholeskyGP:
    """One exact GP with an incrementally grown Cholesky factor.

    ``L`` (lower, of ``K + sigma^2 I``) is stored row-major packed in a 1-D buffer: row ``i``
    occupies ``[i (i + 1) / 2, (i + 1)(i + 2) / 2)``, so appending a row appends at the end and
    every prefix is contiguous. Row-major lower packed is column-major *upper* packed storage of
    ``L^T``, so ``L x = b`` is BLAS ``dtpsv('U', 'T')`` on the buffer, with no copy.
    """

    def __init__(self, hp: GPHyperparameters, max_grids: int):
        self.hp = hp
        self.max_grids = max_grids
        self.n = 0
        self._allocate(_INITIAL_CAPACITY)
        self.grids: GridCaches[ExactGridCache] = GridCaches(max_grids)

    # -- storage ---------------------------------------------------------------------------
    def _allocate(self, capacity: int) -> None:
        self.capacity = capacity
        self.inputs = np.zeros((capacity, 2))
        self.outcomes = np.zeros(capacity)
        self.v = np.zeros(capacity)
        self.packed = np.zeros(packed_size(capacity))

    def _grow(self) -> None:
        n, old = self.n, (self.inputs, self.outcomes, self.v, self.packed)
        self._allocate(max(self.capacity + _MIN_GROWTH, int(self.capacity * _GROWTH)))
        self.inputs[:n] = old[0][:n]
        self.outcomes[:n] = old[1][:n]
        self.v[:n] = old[2][:n]
        self.packed[: packed_size(n)] = old[3][: packed_size(n)]
        for cache in self.grids.values():
            w = np.zeros((self.capacity, cache.w.shape[1]))
            w[:n] = cache.w[:n]
            cache.w = w

    @property
    def diagonal(self) -> float:
        """Diagonal of ``K + sigma^2 I``: ``s_t + s_d + sigma^2``."""
        hp = self.hp
        return hp.time_outputscale + hp.distance_outputscale + hp.noise_variance

    def dense_factor_t(self) -> FloatArray:
        """``L^T`` as a dense Fortran-ordered ``n x n`` upper triangle (an O(n^2) copy)."""
        upper, info = dtpttr(self.n, self.packed[: packed_size(self.n)], uplo="U")
        if info != 0:  # pragma: no cover - only on invalid arguments
            raise RuntimeError(f"LAPACK dtpttr failed with info = {info}")
        return upper

    # -- kernels ---------------------------------------------------------------------------
    def k_time(self, t: FloatArray | float) -> FloatArray:
        """``k_t(T_train, t)``, ``n x len(t)`` (or ``n`` for scalar ``t``)."""
        hp = self.hp
        return rbf(hp.time_outputscale, hp.time_lengthscale_h, self.inputs[: self.n, 0], t)

    def k_distance(self, d: FloatArray | float) -> FloatArray:
        """``k_d(D_train, d)``, ``n x len(d)`` (or ``n`` for scalar ``d``)."""
        hp = self.hp
        return rbf(hp.distance_outputscale, hp.distance_lengthscale_m, self.inputs[: self.n, 1], d)

    def k_cross(self, x: FloatArray) -> FloatArray:
        """``k(X_train, x)`` for points ``x`` (``q x 2``), ``n x q``."""
        return self.k_time(x[:, 0]) + self.k_distance(x[:, 1])

    def solve(self, b: FloatArray, overwrite: bool = False) -> FloatArray:
        """``L^-1 b`` for a vector ``b`` (one packed triangular solve, O(n^2))."""
        return dtpsv(self.n, self.packed, b, lower=0, trans=1, overwrite_x=int(overwrite))

    def solve_many(self, b: FloatArray) -> FloatArray:
        """``L^-1 B`` for a matrix ``B`` (``n x m``) via a dense contiguous copy of ``L^T``."""
        return solve_triangular(
            self.dense_factor_t(), b, trans="T", lower=False, check_finite=False
        )

    # -- updates ---------------------------------------------------------------------------
    def append(self, t: float, d: float, y: float) -> float | None:
        """Add one trial; return the pivot before jitter if jitter was needed, else ``None``.

        With ``l = L^-1 k(X, x)``, the new row of ``L`` is ``[l^T, L_nn]``,
        ``L_nn = sqrt(k(x, x) + sigma^2 - l^T l)``; then ``v_n = (y - c - l^T v) / L_nn`` and each
        grid cache gains the row ``(k_d(d, grid) - l^T W) / L_nn``. Cost O(n^2 + n G).
        """
        hp = self.hp
        k = self.k_time(t) + self.k_distance(d) if self.n > 0 else None
        return self._append_row(
            t,
            d,
            y,
            k,
            lambda grid: rbf(hp.distance_outputscale, hp.distance_lengthscale_m, d, grid),
        )

    def _append_row(
        self,
        t: float,
        d: float,
        y: float,
        k: FloatArray | None,
        grid_prior_row: Callable[[FloatArray], FloatArray],
    ) -> float | None:
        """The core of :meth:`append`, shared with the position-shared GP.

        Given the new trial's kernel column ``k`` (``None`` when ``n = 0``) and the prior row of a
        grid cache (``grid -> row``); the jitter rule is applied here.
        """
        n, hp = self.n, self.hp
        if n == self.capacity:
            self._grow()
        if n > 0:
            assert k is not None  # the caller gives the kernel column whenever n > 0
            lvec = self.solve(k, overwrite=True)
            pivot_sq = self.diagonal - float(lvec @ lvec)
        else:
            lvec = np.empty(0)
            pivot_sq = self.diagonal
        repaired = None
        if not pivot_sq > PIVOT_TOLERANCE * self.diagonal:
            repaired = pivot_sq
            pivot_sq = max(pivot_sq, 0.0) + JITTER * self.diagonal
        pivot = math.sqrt(pivot_sq)
        start = packed_size(n)
        self.packed[start : start + n] = lvec
        self.packed[start + n] = pivot
        v_new = (y - hp.mean_constant - float(lvec @ self.v[:n])) / pivot
        self.v[n] = v_new
        self.inputs[n] = (t, d)
        self.outcomes[n] = y
        for cache in self.grids.values():
            row = grid_prior_row(cache.grid)
            if n > 0:
                row -= lvec @ cache.w[:n]
            row /= pivot
            cache.w[n] = row
            cache.col_sq += row * row
            cache.wv += row * v_new
        self.n = n + 1
        return repaired

    def refactorise(self, hp: GPHyperparameters) -> list[float]:
        """Adopt ``hp`` and recompute ``L`` and ``v`` from the stored trials (O(n^3)).

        Returns the pivots that needed jitter (empty if none). A batch Cholesky is tried first;
        if it fails or has a pivot below :data:`PIVOT_TOLERANCE`, the factor is rebuilt row by
        row with the same per-row jitter rule as :meth:`append`.
        """
        x, y = self.inputs[: self.n].copy(), self.outcomes[: self.n].copy()
        return self._refactorise(
            hp,
            lambda: self.k_cross(x),
            lambda: [
                self.append(float(t), float(d), float(o)) for (t, d), o in zip(x, y, strict=True)
            ],
        )

    def _refactorise(
        self,
        hp: GPHyperparameters,
        gram: Callable[[], FloatArray],
        replay: Callable[[], list[float | None]],
    ) -> list[float]:
        """The core of :meth:`refactorise`, shared with the position-shared GP.

        Given the training kernel matrix (``gram()``, evaluated under the new ``hp``) and a replay
        that re-appends every stored trial from ``n = 0``.
        """
        self.hp = hp
        self.grids.clear()
        n = self.n
        if n == 0:
            return []
        matrix = gram()
        matrix[np.diag_indices(n)] += hp.noise_variance
        try:
            lower = cholesky(matrix, lower=True, overwrite_a=True, check_finite=False)
            ok = bool(np.all(np.diagonal(lower) ** 2 > PIVOT_TOLERANCE * self.diagonal))
        except np.linalg.LinAlgError:
            ok = False
        if ok:
            packed, info = dtrttp(lower.T, uplo="U")
            if info != 0:  # pragma: no cover - only on invalid arguments
                raise RuntimeError(f"LAPACK dtrttp failed with info = {info}")
            self.packed[: packed.size] = packed
            r = self.outcomes[:n] - hp.mean_constant
            self.v[:n] = solve_triangular(lower, r, lower=True, check_finite=False)
            return []
        self.n = 0
        return [p for p in replay() if p is not None]

    # -- grid predictions ------------------------------------------------------------------
    def grid_cache(self, grid: FloatArray) -> ExactGridCache:
        """The cache for ``grid``, built in O(n^2 G) if it is not held (least recently used out)."""
        return self._grid_cache(grid, grid.size, lambda: self.k_distance(grid))

    def _grid_cache(
        self, grid: FloatArray, width: int, prior: Callable[[], FloatArray]
    ) -> ExactGridCache:
        """The core of :meth:`grid_cache`, shared with the position-shared GP.

        Given the cache's width and its prior block ``prior()`` (``n x width``), whose ``L^-1``
        the cache holds.
        """
        cache = self.grids.get(grid)
        if cache is not None:
            return cache
        n = self.n
        w = np.zeros((self.capacity, width))
        if n > 0:
            w[:n] = self.solve_many(prior())
        valid = w[:n]
        cache = ExactGridCache(
            grid.copy(), w, np.einsum("ij,ij->j", valid, valid), valid.T @ self.v[:n]
        )
        return self.grids.add(grid, cache)

    def _time_terms(self, t: float, cache: ExactGridCache) -> tuple[float, float, FloatArray]:
        """``(a^T v, ||a||^2, W^T a)`` with ``a = L^-1 k_t(T, t)``: one solve plus O(n G)."""
        n = self.n
        if n == 0:
            return 0.0, 0.0, np.zeros(cache.grid.size)
        a = self.solve(self.k_time(t), overwrite=True)
        return float(a @ self.v[:n]), float(a @ a), a @ cache.w[:n]

    def predict_grid(self, t: float, grid: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Mean and latent variance at time ``t`` on ``grid``, O(n^2 + n G) once cached."""
        hp = self.hp
        cache = self.grid_cache(grid)
        av, aa, wa = self._time_terms(t, cache)
        mean = hp.mean_constant + av + cache.wv
        var = hp.time_outputscale + hp.distance_outputscale - (aa + 2.0 * wa + cache.col_sq)
        return mean, np.maximum(var, 0.0)

    def joint_grid(self, t: float, grid: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Mean ``G`` and joint covariance ``G x G`` at time ``t`` on ``grid``."""
        hp = self.hp
        cache = self.grid_cache(grid)
        av, aa, wa = self._time_terms(t, cache)
        mean = hp.mean_constant + av + cache.wv
        w = cache.w[: self.n]
        prior = hp.time_outputscale + rbf(
            hp.distance_outputscale, hp.distance_lengthscale_m, grid, grid
        )
        cov = prior - (aa + wa[:, None] + wa[None, :] + w.T @ w)
        return mean, 0.5 * (cov + cov.T)

    # -- arbitrary points ------------------------------------------------------------------
    def _point_terms(self, x: FloatArray) -> FloatArray:
        """``A = L^-1 k(X, x)``, ``n x q``."""
        cross = self.k_cross(x)
        if x.shape[0] == 1:
            return self.solve(cross[:, 0], overwrite=True)[:, None]
        return self.solve_many(cross)

    def predict_points(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Marginal mean and latent variance at points ``x`` (``q x 2``)."""
        hp = self.hp
        prior = np.full(x.shape[0], hp.time_outputscale + hp.distance_outputscale)
        if self.n == 0 or x.shape[0] == 0:
            return np.full(x.shape[0], hp.mean_constant), prior
        a = self._point_terms(x)
        mean = hp.mean_constant + a.T @ self.v[: self.n]
        var = prior - np.einsum("ij,ij->j", a, a)
        return mean, np.maximum(var, 0.0)

    def joint_points(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Joint mean ``q`` and covariance ``q x q`` at points ``x`` (``q x 2``)."""
        hp = self.hp
        prior = rbf(hp.time_outputscale, hp.time_lengthscale_h, x[:, 0], x[:, 0]) + rbf(
            hp.distance_outputscale, hp.distance_lengthscale_m, x[:, 1], x[:, 1]
        )
        if self.n == 0 or x.shape[0] == 0:
            return np.full(x.shape[0], hp.mean_constant), prior
        a = self._point_terms(x)
        mean = hp.mean_constant + a.T @ self.v[: self.n]
        cov = prior - a.T @ a
        return mean, 0.5 * (cov + cov.T)


def warn_jitter(
    engine: str, repaired: list[tuple[int, int | None, float]], stacklevel: int = 4
) -> None:
    """One :class:`NumericalWarning` for the pivots that needed jitter.

    Args:
        engine: The engine's name, first in the message.
        repaired: ``(replicate, position, pivot^2 before jitter)``; position ``None`` for a
            refactorisation of a model shared by all positions.
        stacklevel: Of the warning: the default points at the caller of the engine's public
            method (which calls its hook, which calls this).
    """
    b, p, pivot = repaired[0]
    where = f"replicate {b}, position {p}" if p is not None else f"replicate {b} (refit)"
    more = f" (and {len(repaired) - 1} more)" if len(repaired) > 1 else ""
    warnings.warn(
        f"{engine}: {where}: Cholesky pivot^2 = {pivot:.3g} is at most "
        f"{PIVOT_TOLERANCE:g} x the prior variance (duplicate inputs with a small noise "
        f"variance?); added jitter {JITTER:g} x the prior variance{more}",
        NumericalWarning,
        stacklevel=stacklevel,
    )


def append_trials(
    engine: str, trials: Trials, append: Callable[[int, int, float, float, float], float | None]
) -> None:
    """Append each checked trial in order with ``append(b, p, t, d, y)``; one warning for jitter.

    Args:
        engine: The engine's name, for :func:`warn_jitter`.
        trials: The active replicates' trials.
        append: Adds one trial to the model of ``(b, p)``; returns the pivot before jitter if it
            needed jitter, else ``None``.
    """
    repaired: list[tuple[int, int | None, float]] = []
    for b, p, t, d, y in zip(*(a.tolist() for a in trials), strict=True):
        pivot = append(b, p, t, d, y)
        if pivot is not None:
            repaired.append((b, p, pivot))
    if repaired:
        warn_jitter(engine, repaired, stacklevel=5)
