"""The exact GP engine: one Cholesky row per trial, constant-size grid predictions.

Use :class:`ExactIncrementalGP` when the predictions must be those of the exact GP (Eqs 5-6 of the
paper, to rounding error) at fixed hyperparameters -- the paper's Table I preset, or
hyperparameters refitted now and then (:meth:`~ExactIncrementalGP.set_hyperparameters`). It is the
default engine for reproducing the paper. Prefer a reduced-rank (HSGP) engine when
hyperparameters are refitted often or when many replicates must run in one process: the exact
engine's memory grows as ``n^2`` per GP (about ``4 n^2`` bytes, 10 MB at ``n = 1600``) and its
cost per trial as ``n^2``. Use :mod:`engage.surrogates.reference` (GPyTorch) to check it, never
inside the trial loop (``NOTES-performance.md`` Sec. 1 and 7).

Run one process per core with ``OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1``: every
operation here is a level-2 BLAS call on one GP, and multithreaded BLAS only adds overhead.
"""

from __future__ import annotations

import math
import warnings
from collections import OrderedDict
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import cholesky, solve_triangular
from scipy.linalg.blas import dtpsv
from scipy.linalg.lapack import dtpttr, dtrttp

from engage.errors import ConfigError, InputDataError
from engage.surrogates.base import PAPER_HYPERPARAMETERS, GPHyperparameters, Surrogate

__all__ = ["ExactIncrementalGP", "NumericalWarning"]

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


def _rbf(scale: float, lengthscale: float, a: FloatArray, b: FloatArray) -> FloatArray:
    """``scale * exp(-(a_i - b_j)^2 / (2 lengthscale^2))``, shape ``a.shape + b.shape``."""
    out = np.subtract.outer(a, b)
    out *= out
    out *= -0.5 / (lengthscale * lengthscale)
    np.exp(out, out=out)
    out *= scale
    return out


def _check_hyperparameters(hp: object, where: str) -> GPHyperparameters:
    """``hp`` if it is a valid :class:`GPHyperparameters`, else :class:`ConfigError`."""
    if not isinstance(hp, GPHyperparameters):
        raise ConfigError(f"{where} = {hp!r} is not a GPHyperparameters")
    values = vars(hp)
    if not all(math.isfinite(value) for value in values.values()):
        raise ConfigError(f"{where} = {hp!r}: every hyperparameter must be finite")
    for name in ("time_lengthscale_h", "distance_lengthscale_m"):
        if values[name] <= 0.0:
            raise ConfigError(f"{where}.{name} = {values[name]!r} must be > 0")
    for name in ("time_outputscale", "distance_outputscale", "noise_variance"):
        if values[name] < 0.0:
            raise ConfigError(f"{where}.{name} = {values[name]!r} must be >= 0")
    if hp.time_outputscale + hp.distance_outputscale + hp.noise_variance <= 0.0:
        raise ConfigError(f"{where} = {hp!r}: outputscales and noise cannot all be 0")
    return hp


def _packed_size(n: int) -> int:
    return n * (n + 1) // 2


class _GridCache:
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


class _ExactGP:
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
        self.grids: OrderedDict[bytes, _GridCache] = OrderedDict()

    # -- storage ---------------------------------------------------------------------------
    def _allocate(self, capacity: int) -> None:
        self.capacity = capacity
        self.inputs = np.empty((capacity, 2))
        self.outcomes = np.empty(capacity)
        self.v = np.empty(capacity)
        self.packed = np.empty(_packed_size(capacity))

    def _grow(self) -> None:
        n, old = self.n, (self.inputs, self.outcomes, self.v, self.packed)
        self._allocate(max(self.capacity + _MIN_GROWTH, int(self.capacity * _GROWTH)))
        self.inputs[:n] = old[0][:n]
        self.outcomes[:n] = old[1][:n]
        self.v[:n] = old[2][:n]
        self.packed[: _packed_size(n)] = old[3][: _packed_size(n)]
        for cache in self.grids.values():
            w = np.empty((self.capacity, cache.w.shape[1]))
            w[:n] = cache.w[:n]
            cache.w = w

    @property
    def diagonal(self) -> float:
        """Diagonal of ``K + sigma^2 I``: ``s_t + s_d + sigma^2``."""
        hp = self.hp
        return hp.time_outputscale + hp.distance_outputscale + hp.noise_variance

    def dense_factor_t(self) -> FloatArray:
        """``L^T`` as a dense Fortran-ordered ``n x n`` upper triangle (an O(n^2) copy)."""
        upper, info = dtpttr(self.n, self.packed[: _packed_size(self.n)], uplo="U")
        if info != 0:  # pragma: no cover - only on invalid arguments
            raise RuntimeError(f"LAPACK dtpttr failed with info = {info}")
        return upper

    # -- kernels ---------------------------------------------------------------------------
    def k_time(self, t: FloatArray) -> FloatArray:
        """``k_t(T_train, t)``, ``n x len(t)`` (or ``n`` for scalar ``t``)."""
        hp = self.hp
        return _rbf(hp.time_outputscale, hp.time_lengthscale_h, self.inputs[: self.n, 0], t)

    def k_distance(self, d: FloatArray) -> FloatArray:
        """``k_d(D_train, d)``, ``n x len(d)`` (or ``n`` for scalar ``d``)."""
        hp = self.hp
        return _rbf(hp.distance_outputscale, hp.distance_lengthscale_m, self.inputs[: self.n, 1], d)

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
            lambda grid: _rbf(hp.distance_outputscale, hp.distance_lengthscale_m, d, grid),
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
        start = _packed_size(n)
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
    def grid_cache(self, grid: FloatArray) -> _GridCache:
        """The cache for ``grid``, built in O(n^2 G) if it is not held (least recently used out)."""
        return self._grid_cache(grid, grid.size, lambda: self.k_distance(grid))

    def _grid_cache(
        self, grid: FloatArray, width: int, prior: Callable[[], FloatArray]
    ) -> _GridCache:
        """The core of :meth:`grid_cache`, shared with the position-shared GP.

        Given the cache's width and its prior block ``prior()`` (``n x width``), whose ``L^-1``
        the cache holds.
        """
        key = grid.tobytes()
        cache = self.grids.get(key)
        if cache is not None:
            self.grids.move_to_end(key)
            return cache
        n = self.n
        w = np.empty((self.capacity, width))
        if n > 0:
            w[:n] = self.solve_many(prior())
        valid = w[:n]
        cache = _GridCache(
            grid.copy(), w, np.einsum("ij,ij->j", valid, valid), valid.T @ self.v[:n]
        )
        self.grids[key] = cache
        while len(self.grids) > self.max_grids:
            self.grids.popitem(last=False)
        return cache

    def _time_terms(self, t: float, cache: _GridCache) -> tuple[float, float, FloatArray]:
        """``(a^T v, ||a||^2, W^T a)`` with ``a = L^-1 k_t(T, t)``: one solve plus O(n G)."""
        n = self.n
        if n == 0:
            return 0.0, 0.0, np.zeros(cache.grid.size)
        a = self.solve(self.k_time(t), overwrite=True)
        return float(a @ self.v[:n]), float(a @ a), a @ cache.w[:n]

    def predict_grid(self, t: float, grid: FloatArray) -> tuple[FloatArray, FloatArray]:
        hp = self.hp
        cache = self.grid_cache(grid)
        av, aa, wa = self._time_terms(t, cache)
        mean = hp.mean_constant + av + cache.wv
        var = hp.time_outputscale + hp.distance_outputscale - (aa + 2.0 * wa + cache.col_sq)
        return mean, np.maximum(var, 0.0)

    def joint_grid(self, t: float, grid: FloatArray) -> tuple[FloatArray, FloatArray]:
        hp = self.hp
        cache = self.grid_cache(grid)
        av, aa, wa = self._time_terms(t, cache)
        mean = hp.mean_constant + av + cache.wv
        w = cache.w[: self.n]
        prior = hp.time_outputscale + _rbf(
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
        hp = self.hp
        prior = np.full(x.shape[0], hp.time_outputscale + hp.distance_outputscale)
        if self.n == 0 or x.shape[0] == 0:
            return np.full(x.shape[0], hp.mean_constant), prior
        a = self._point_terms(x)
        mean = hp.mean_constant + a.T @ self.v[: self.n]
        var = prior - np.einsum("ij,ij->j", a, a)
        return mean, np.maximum(var, 0.0)

    def joint_points(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        hp = self.hp
        prior = _rbf(hp.time_outputscale, hp.time_lengthscale_h, x[:, 0], x[:, 0]) + _rbf(
            hp.distance_outputscale, hp.distance_lengthscale_m, x[:, 1], x[:, 1]
        )
        if self.n == 0 or x.shape[0] == 0:
            return np.full(x.shape[0], hp.mean_constant), prior
        a = self._point_terms(x)
        mean = hp.mean_constant + a.T @ self.v[: self.n]
        cov = prior - a.T @ a
        return mean, 0.5 * (cov + cov.T)


class ExactIncrementalGP(Surrogate):
    r"""``B x P`` exact GPs, each updated by appending one row to its Cholesky factor.

    Every model ``(b, p)`` is the paper's GP (Eqs 2 and 4) with kernel
    ``k = s_t k_t + s_d k_d``, noise ``sigma^2`` and constant mean ``c``. With ``L`` the lower
    Cholesky factor of ``K + sigma^2 I`` and ``v = L^-1 (y - c)``, Eqs 5-6 read

    ``mean(x*) = c + (L^-1 k*)^T v``,  ``var(x*) = k(x*, x*) - ||L^-1 k*||^2``.

    A trial appends one row to ``L`` and one entry to ``v`` (one triangular solve, O(n^2));
    nothing is refactorised except in :meth:`set_hyperparameters`.

    Grid predictions use the additive kernel. At time ``t`` and grid distances ``d_g`` the
    cross-covariance is ``k* = k_t(T, t) + k_d(D, d_g)``, so with ``a = L^-1 k_t(T, t)`` (one
    solve, shared by the whole grid) and ``W = L^-1 k_d(D, grid)`` (kept up to date row by row,
    with its squared column norms and ``W^T v``):

    ``mean_g = c + a^T v + (W^T v)_g``,
    ``var_g = s_t + s_d - (||a||^2 + 2 a^T W_g + ||W_g||^2)``,

    O(n^2 + n G) per call. ``W`` is built (O(n^2 G)) the first time a grid is used; the
    ``max_cached_grids`` most recently used grids are maintained.

    Numerical breakdown (a new pivot ``L_nn^2 <= 1e-10 (s_t + s_d + sigma^2)``, e.g. many duplicate
    inputs with a tiny noise) is repaired by adding ``1e-8 (s_t + s_d + sigma^2)`` to that pivot,
    with a :class:`NumericalWarning`. Variances are clipped at 0.

    Args:
        hyperparameters: the hyperparameters of every model at :meth:`start` (Table I by default).
        max_cached_grids: how many distance grids to keep ``W`` for (each costs O(n G) per trial).

    Example:
        >>> import numpy as np
        >>> gp = ExactIncrementalGP()
        >>> gp.start(n_replicates=1, n_positions=2, time_bounds_h=(0.0, 12.0),
        ...          distance_bounds_m=(0.0, 5.0))
        >>> gp.observe(np.array([1]), np.array([2.0]), np.array([1.0]), np.array([1.0]),
        ...            np.array([True]))
        >>> mean, var = gp.predict_grid(np.array([2.0]), np.array([1.0, 5.0]))
        >>> mean.shape
        (1, 2, 2)
        >>> np.round(mean[0], 4).tolist(), np.round(var[0], 4).tolist()
        ([[0.0, 0.0], [0.3333, 0.1667]], [[1.0, 1.0], [0.6667, 0.9166]])
    """

    def __init__(
        self,
        hyperparameters: GPHyperparameters = PAPER_HYPERPARAMETERS,
        max_cached_grids: int = 2,
    ):
        self.default_hyperparameters = hyperparameters
        self.max_cached_grids = max_cached_grids

    # -- lifecycle -------------------------------------------------------------------------
    def start(
        self,
        n_replicates: int,
        n_positions: int,
        time_bounds_h: tuple[float, float],
        distance_bounds_m: tuple[float, float],
    ) -> None:
        """Create ``n_replicates x n_positions`` empty models (the GP prior).

        Raises:
            ValueError: if a count is below 1 or a bound is not a finite ``lower < upper``.
            ConfigError: if the hyperparameters are not finite, or a lengthscale is not positive,
                or an outputscale or the noise is negative.
        """
        for name, count in (("n_replicates", n_replicates), ("n_positions", n_positions)):
            if int(count) != count or count < 1:
                raise ValueError(f"{name} = {count!r} must be a positive integer")
        for name, (lower, upper) in (
            ("time_bounds_h", time_bounds_h),
            ("distance_bounds_m", distance_bounds_m),
        ):
            if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
                raise ValueError(f"{name} = ({lower!r}, {upper!r}) must be finite, lower < upper")
        _check_hyperparameters(self.default_hyperparameters, "hyperparameters")
        if self.max_cached_grids < 1:
            raise ValueError(f"max_cached_grids = {self.max_cached_grids!r} must be at least 1")
        self.time_bounds_h_ = (float(time_bounds_h[0]), float(time_bounds_h[1]))
        self.distance_bounds_m_ = (float(distance_bounds_m[0]), float(distance_bounds_m[1]))
        self.models_ = [
            [
                _ExactGP(self.default_hyperparameters, self.max_cached_grids)
                for _ in range(int(n_positions))
            ]
            for _ in range(int(n_replicates))
        ]

    @property
    def n_replicates(self) -> int:
        """``B``, the number of replicates (after :meth:`start`)."""
        return len(self._models())

    @property
    def n_positions(self) -> int:
        """``P``, the number of positions (after :meth:`start`)."""
        return len(self._models()[0])

    def _models(self) -> list[list[_ExactGP]]:
        try:
            return self.models_
        except AttributeError:
            raise RuntimeError("ExactIncrementalGP: call start() before using the model") from None

    # -- observe ---------------------------------------------------------------------------
    def observe(
        self,
        position: ArrayLike,
        time_h: ArrayLike,
        distance_m: ArrayLike,
        y: ArrayLike,
        active: ArrayLike,
    ) -> None:
        """Append trial ``(time_h[b], distance_m[b]) -> y[b]`` to model ``(b, position[b])``.

        Only replicates with ``active[b]`` are validated and updated. All are validated before
        any model changes, so a bad value leaves the surrogate as it was.

        Args:
            position: ``B`` 0-based positions.
            time_h: ``B`` times (hours), within ``time_bounds_h``.
            distance_m: ``B`` distances (metres), within ``distance_bounds_m``.
            y: ``B`` outcomes, each 0 or 1.
            active: ``B`` booleans.

        Raises:
            InputDataError: an active entry is NaN or infinite, outside the domain, a position
                out of range, or an outcome other than 0/1; the message names it.

        Warns:
            NumericalWarning: if a new Cholesky pivot needed jitter.
        """
        models = self._models()
        n_rep = len(models)
        pos, t, d, y_arr, rows = _checked_trials(
            self, n_rep, position, time_h, distance_m, y, active
        )
        repaired = []
        for b in rows:
            p = int(pos[b])
            pivot = models[b][p].append(float(t[b]), float(d[b]), float(y_arr[b]))
            if pivot is not None:
                repaired.append((int(b), p, pivot))
        if repaired:
            _warn_jitter(repaired)

    def _validate_trial(self, b: int, p: object, t: float, d: float, y: float) -> None:
        n_pos = self.n_positions
        try:
            p_ok = float(p) == int(p) and 0 <= int(p) < n_pos
        except (TypeError, ValueError, OverflowError):
            p_ok = False
        if not p_ok:
            raise InputDataError(
                f"observe: position[{b}] = {p!r} for replicate {b} must be an integer in "
                f"[0, {n_pos - 1}]"
            )
        for name, value, (lower, upper), unit in (
            ("time_h", t, self.time_bounds_h_, "h"),
            ("distance_m", d, self.distance_bounds_m_, "m"),
        ):
            if not math.isfinite(value):
                raise InputDataError(
                    f"observe: {name}[{b}] = {value!r} for replicate {b} is not finite; it must "
                    f"lie in [{lower}, {upper}] {unit}"
                )
            if not lower <= value <= upper:
                raise InputDataError(
                    f"observe: {name}[{b}] = {value!r} for replicate {b} is outside the domain "
                    f"[{lower}, {upper}] {unit}"
                )
        if y not in (0.0, 1.0):
            raise InputDataError(f"observe: y[{b}] = {y!r} for replicate {b} must be 0 or 1")

    # -- predictions -----------------------------------------------------------------------
    def _grid_inputs(
        self, time_h: ArrayLike, distances_m: ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        models = self._models()
        t = np.asarray(time_h, dtype=np.float64)
        grid = np.ascontiguousarray(distances_m, dtype=np.float64)
        if t.shape != (len(models),):
            raise InputDataError(
                f"time_h has shape {t.shape}, expected ({len(models)},) (one time per replicate)"
            )
        if grid.ndim != 1:
            raise InputDataError(f"distances_m has shape {grid.shape}, expected (G,)")
        for name, array in (("time_h", t), ("distances_m", grid)):
            bad = np.flatnonzero(~np.isfinite(array))
            if bad.size:
                raise InputDataError(
                    f"{name}[{bad[0]}] = {float(array[bad[0]])!r} is not finite; predictions "
                    "need finite inputs"
                )
        return t, grid

    def predict_grid(
        self, time_h: ArrayLike, distances_m: ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """Posterior mean and latent variance on a distance grid at each replicate's time.

        O(n^2 + n G) per model once the grid's cache exists (see the class docstring).

        Args:
            time_h: ``B`` times (hours), one per replicate.
            distances_m: ``G`` test distances (metres), shared by every model.

        Returns:
            ``(mean, variance)``, each ``B x P x G``.
        """
        t, grid = self._grid_inputs(time_h, distances_m)
        models = self.models_
        mean = np.empty((len(models), self.n_positions, grid.size))
        var = np.empty_like(mean)
        for b, row in enumerate(models):
            for p, model in enumerate(row):
                mean[b, p], var[b, p] = model.predict_grid(float(t[b]), grid)
        return mean, var

    def joint_grid(
        self, time_h: ArrayLike, distances_m: ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """Posterior mean (``B x P x G``) and joint covariance (``B x P x G x G``) on the grid.

        ``Cov_gh = s_t + k_d(d_g, d_h) - (a + W_g)^T (a + W_h)``; O(n^2 + n G^2) per model.
        """
        t, grid = self._grid_inputs(time_h, distances_m)
        models = self.models_
        n_grid = grid.size
        mean = np.empty((len(models), self.n_positions, n_grid))
        cov = np.empty((len(models), self.n_positions, n_grid, n_grid))
        for b, row in enumerate(models):
            for p, model in enumerate(row):
                mean[b, p], cov[b, p] = model.joint_grid(float(t[b]), grid)
        return mean, cov

    def _points(self, x: ArrayLike) -> FloatArray:
        models = self._models()
        points = np.asarray(x, dtype=np.float64)
        expected = (len(models), self.n_positions)
        if points.ndim != 4 or points.shape[:2] != expected or points.shape[3] != 2:
            raise InputDataError(
                f"x has shape {points.shape}, expected ({expected[0]}, {expected[1]}, n, 2)"
            )
        bad = np.argwhere(~np.isfinite(points))
        if bad.size:
            idx = tuple(int(i) for i in bad[0])
            raise InputDataError(f"x{list(idx)} = {float(points[idx])!r} is not finite")
        return points

    def predict_points(self, x: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Marginal posterior mean and latent variance at arbitrary points of every model.

        One triangular solve with the ``n x q`` cross-covariance per model.

        Args:
            x: ``B x P x q x 2`` points ``(time_h, distance_m)``.

        Returns:
            ``(mean, variance)``, each ``B x P x q``.
        """
        points = self._points(x)
        mean = np.empty(points.shape[:3])
        var = np.empty_like(mean)
        for b, row in enumerate(self.models_):
            for p, model in enumerate(row):
                mean[b, p], var[b, p] = model.predict_points(points[b, p])
        return mean, var

    def joint_points(self, x: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Joint posterior at arbitrary points: mean ``B x P x q``, covariance ``B x P x q x q``.

        ``Cov = K(x, x) - A^T A`` with ``A = L^-1 k(X, x)``.
        """
        points = self._points(x)
        q = points.shape[2]
        mean = np.empty(points.shape[:3])
        cov = np.empty(points.shape[:3] + (q,))
        for b, row in enumerate(self.models_):
            for p, model in enumerate(row):
                mean[b, p], cov[b, p] = model.joint_points(points[b, p])
        return mean, cov

    # -- hyperparameters and data ----------------------------------------------------------
    def hyperparameters(self) -> list[list[GPHyperparameters]]:
        """Current hyperparameters, ``[replicate][position]``."""
        return [[model.hp for model in row] for row in self._models()]

    def set_hyperparameters(self, hyperparameters: list[list[GPHyperparameters]]) -> None:
        """Replace every model's hyperparameters and refactorise from its stored trials.

        O(n^3) per model (a batch Cholesky); grid caches are dropped and rebuilt on next use.

        Args:
            hyperparameters: ``[replicate][position]`` nested lists of :class:`GPHyperparameters`.

        Raises:
            InputDataError: if the nesting does not match ``B x P``.
            ConfigError: if an entry is not a valid :class:`GPHyperparameters` (nothing changes).

        Warns:
            NumericalWarning: if the new factor needed jitter.
        """
        models = self._models()
        if len(hyperparameters) != len(models) or any(
            len(row) != self.n_positions for row in hyperparameters
        ):
            raise InputDataError(
                f"set_hyperparameters: expected [replicate][position] lists of shape "
                f"{len(models)} x {self.n_positions}"
            )
        repaired = []
        for b, hp_row in enumerate(hyperparameters):
            for p, hp in enumerate(hp_row):
                _check_hyperparameters(hp, f"set_hyperparameters: hyperparameters[{b}][{p}]")
        for b, (row, hp_row) in enumerate(zip(models, hyperparameters, strict=True)):
            for p, (model, hp) in enumerate(zip(row, hp_row, strict=True)):
                repaired.extend((b, p, pivot) for pivot in model.refactorise(hp))
        if repaired:
            _warn_jitter(repaired)

    def training_data(self, replicate: int, position: int) -> tuple[FloatArray, FloatArray]:
        """The trials of model ``(replicate, position)``: inputs ``n x 2`` and outcomes ``n``."""
        model = self._models()[replicate][position]
        return model.inputs[: model.n].copy(), model.outcomes[: model.n].copy()

    @property
    def n_observations(self) -> NDArray[np.int64]:
        """Number of trials seen by each model, ``B x P``."""
        return np.array([[model.n for model in row] for row in self._models()], dtype=np.int64)


def _warn_jitter(repaired: list[tuple[int, int, float]]) -> None:
    b, p, pivot = repaired[0]
    more = f" (and {len(repaired) - 1} more)" if len(repaired) > 1 else ""
    warnings.warn(
        f"ExactIncrementalGP: replicate {b}, position {p}: Cholesky pivot^2 = {pivot:.3g} is at "
        f"most {PIVOT_TOLERANCE:g} x the prior variance (duplicate inputs with a small noise "
        f"variance?); added jitter {JITTER:g} x the prior variance{more}",
        NumericalWarning,
        stacklevel=3,
    )


def _checked_trials(
    surrogate, n_rep: int, position, time_h, distance_m, y, active
) -> tuple[NDArray, FloatArray, FloatArray, FloatArray, NDArray]:
    """Shape-check one ``observe`` call and validate its active rows (before any update).

    Returns ``(position, time_h, distance_m, y, active_rows)`` as arrays.

    Raises:
        InputDataError: An array is not ``(n_rep,)``, or an active trial is invalid
            (``surrogate._validate_trial`` names it).
    """
    arrays = {
        "position": np.asarray(position),
        "time_h": np.asarray(time_h, dtype=np.float64),
        "distance_m": np.asarray(distance_m, dtype=np.float64),
        "y": np.asarray(y, dtype=np.float64),
        "active": np.asarray(active, dtype=bool),
    }
    for name, array in arrays.items():
        if array.shape != (n_rep,):
            raise InputDataError(
                f"observe: {name} has shape {array.shape}, expected ({n_rep},) "
                "(one entry per replicate)"
            )
    pos, t, d, y_arr, act = arrays.values()
    rows = np.flatnonzero(act)
    for b in rows:
        surrogate._validate_trial(int(b), pos[b].item(), float(t[b]), float(d[b]), float(y_arr[b]))
    return pos, t, d, y_arr, rows
