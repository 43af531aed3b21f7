"""The exact engine: one exact GP per (replicate, position), one Cholesky row per trial.

Use :class:`ExactIncrementalGP` when the predictions must be those of the exact GP (Eqs 5-6 of the
paper, to rounding error) at fixed hyperparameters -- the paper's Table I preset, or
hyperparameters refitted now and then (:meth:`~ExactIncrementalGP.set_hyperparameters`). It is the
default engine for reproducing the paper. Prefer a reduced-rank (Hilbert) engine when
hyperparameters are refitted often or when many replicates must run in one process: the exact
engine's memory grows as ``n^2`` per GP (about ``4 n^2`` bytes, 10 MB at ``n = 1600``) and its
cost per trial as ``n^2``. Use :mod:`engage.surrogates.reference` (GPyTorch) to check it, never
inside the trial loop.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from engage.surrogates.base import CheckedSurrogate
from engage.surrogates.checks import EXACT_RULE, Trials
from engage.surrogates.exact.cholesky import (
    CholeskyGP,
    append_trials,
    warn_jitter,
)
from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS, GPHyperparameters
from engage.system.validation import Integer, check

__all__ = ["ExactIncrementalGP"]

FloatArray = NDArray[np.float64]


class ExactIncrementalGP(CheckedSurrogate):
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

    hyperparameter_rule = EXACT_RULE
    predicts_outside_domain = True

    def __init__(
        self,
        hyperparameters: GPHyperparameters = PAPER_HYPERPARAMETERS,
        max_cached_grids: int = 2,
    ):
        self.initial_hyperparameters = hyperparameters
        self.max_cached_grids = max_cached_grids

    # -- lifecycle -------------------------------------------------------------------------
    def _start(self) -> None:
        """Create ``n_replicates x n_positions`` empty models (the GP prior)."""
        max_grids = check("max_cached_grids", self.max_cached_grids, Integer(1))
        self.models_ = [
            [CholeskyGP(self.initial_hyperparameters, max_grids) for _ in range(self.n_positions)]
            for _ in range(self.n_replicates)
        ]

    # -- observe ---------------------------------------------------------------------------
    def _observe(self, trials: Trials) -> None:
        """Append each active replicate's trial to model ``(b, position[b])``, O(n^2) each.

        Warns:
            NumericalWarning: if a new Cholesky pivot needed jitter.
        """
        models = self.models_
        append_trials(
            "ExactIncrementalGP", trials, lambda b, p, t, d, y: models[b][p].append(t, d, y)
        )

    # -- predictions -----------------------------------------------------------------------
    def _each_model(
        self,
        answer: Callable[[CholeskyGP, int, int], tuple[FloatArray, FloatArray]],
        shapes: tuple[tuple[int, ...], tuple[int, ...]],
    ) -> tuple[FloatArray, FloatArray]:
        """Stack ``answer(model)`` over every model into arrays ``B x P x shapes[i]``."""
        first = np.empty(self._shape + shapes[0])
        second = np.empty(self._shape + shapes[1])
        for b, row in enumerate(self.models_):
            for p, model in enumerate(row):
                first[b, p], second[b, p] = answer(model, b, p)
        return first, second

    def _predict_grid(self, t: FloatArray, grid: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Mean and latent variance, ``B x P x G``: O(n^2 + n G) per model once cached."""
        g = (grid.size,)
        return self._each_model(lambda model, b, p: model.predict_grid(float(t[b]), grid), (g, g))

    def _joint_grid(self, t: FloatArray, grid: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``Cov_gh = s_t + k_d(d_g, d_h) - (a + W_g)^T (a + W_h)``; O(n^2 + n G^2) per model."""
        g = grid.size
        return self._each_model(
            lambda model, b, p: model.joint_grid(float(t[b]), grid), ((g,), (g, g))
        )

    def _predict_points(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """One triangular solve with the ``n x q`` cross-covariance per model."""
        q = (x.shape[2],)
        return self._each_model(lambda model, b, p: model.predict_points(x[b, p]), (q, q))

    def _joint_points(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``Cov = K(x, x) - A^T A`` with ``A = L^-1 k(X, x)``."""
        q = x.shape[2]
        return self._each_model(lambda model, b, p: model.joint_points(x[b, p]), ((q,), (q, q)))

    # -- hyperparameters and data ----------------------------------------------------------
    def hyperparameters(self) -> list[list[GPHyperparameters]]:
        """Current hyperparameters, ``[replicate][position]``."""
        self._started()
        return [[model.hp for model in row] for row in self.models_]

    def _set_hyperparameters(self, hyperparameters: list[list[GPHyperparameters]]) -> None:
        """Refactorise every model from its stored trials under its new hyperparameters.

        O(n^3) per model (a batch Cholesky); grid caches are dropped and rebuilt on next use.

        Warns:
            NumericalWarning: if the new factor needed jitter.
        """
        repaired: list[tuple[int, int | None, float]] = []
        for b, (row, hp_row) in enumerate(zip(self.models_, hyperparameters, strict=True)):
            for p, (model, hp) in enumerate(zip(row, hp_row, strict=True)):
                repaired.extend((b, p, pivot) for pivot in model.refactorise(hp))
        if repaired:
            warn_jitter("ExactIncrementalGP", repaired)

    def _training_data(self, replicate: int, position: int) -> tuple[FloatArray, FloatArray]:
        model = self.models_[replicate][position]
        return model.inputs[: model.n].copy(), model.outcomes[: model.n].copy()

    @property
    def n_observations(self) -> NDArray[np.int64]:
        """Number of trials seen by each model, ``B x P``."""
        self._started()
        return np.array([[model.n for model in row] for row in self.models_], dtype=np.int64)
