"""Fitting a Hilbert GP's hyperparameters by its weight-space marginal likelihood.

Use :func:`fit_hilbert_gp` to refit every model of a
:class:`~engage.surrogates.hilbert.gaussian.HilbertGP` from its sufficient statistics (what
:func:`engage.surrogates.fitting.refit` does for that engine), and :func:`fit_hyperparameters` to
fit any :class:`~engage.surrogates.hilbert.statistics.SufficientStatistics` (e.g. to compare the
batched Newton method with the per-model scipy reference). :class:`FitSummary` reports what a fit
did per model; a fit never raises for a model that cannot be fitted (it keeps its start).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import numpy as np
import scipy.optimize
import torch
from numpy.typing import NDArray
from torch import Tensor

from engage.surrogates.bounds import DEFAULT_BOUNDS, HyperparameterBounds
from engage.surrogates.fitting.mll import mll_value_and_grad_batched
from engage.surrogates.fitting.newton import fit_batched
from engage.surrogates.hilbert.basis import DTYPE
from engage.surrogates.hilbert.gaussian import HilbertGP
from engage.surrogates.hilbert.statistics import SufficientStatistics
from engage.surrogates.hyperparameters import HYPERPARAMETER_FIELDS
from engage.system.errors import ConfigError

__all__ = ["FitSummary", "fit_hilbert_gp", "fit_hyperparameters", "optimiser_box"]


@dataclass(frozen=True)
class FitSummary:
    """What :func:`fit_hyperparameters` did, per model (batch shape ``N``).

    Args:
        mll_initial: Weight-space log marginal likelihood at the (clipped) starting point.
        mll_final: At the returned hyperparameters (the initial ones where the fit failed).
        converged: The optimiser reported convergence.
        failed: The fit failed (error, non-finite or worse result); the model keeps its initial
            hyperparameters. Models without data are neither fitted nor failed.
        fitted: The model had data and was fitted.
        n_evaluations: Objective evaluations per model.
        seconds: Wall time of the whole call.
        messages: Failure messages, ``(index, message)``.
    """

    mll_initial: NDArray[np.float64]
    mll_final: NDArray[np.float64]
    converged: NDArray[np.bool_]
    failed: NDArray[np.bool_]
    fitted: NDArray[np.bool_]
    n_evaluations: NDArray[np.int64]
    seconds: float
    messages: tuple[tuple[int, str], ...] = ()


def optimiser_box(bounds: HyperparameterBounds) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(low, high)`` in the optimiser's space: log for the five positive ones, linear for c."""
    pairs = [getattr(bounds, name) for name in HYPERPARAMETER_FIELDS]
    low = np.array([float(p[0]) for p in pairs])
    high = np.array([float(p[1]) for p in pairs])
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low <= high)):
        raise ConfigError(f"hyperparameter bounds {bounds} must be finite with low <= high")
    if np.any(low[:5] <= 0.0):
        raise ConfigError(
            f"hyperparameter bounds {bounds}: lengthscales, outputscales and noise "
            "must have positive lower bounds"
        )
    low[:5], high[:5] = np.log(low[:5]), np.log(high[:5])
    return low, high


def _result_problem(theta: NDArray[np.float64], start: float, final: float) -> str | None:
    """Why a fit's result is refused (non-finite, or ``log p`` fell), or ``None`` if it stands."""
    if not (np.all(np.isfinite(theta)) and math.isfinite(final)):
        return f"non-finite result {theta}, log p = {final}"
    if final < start - 1e-8 * max(1.0, abs(start)):
        return f"log p fell from {start} to {final}"
    return None


def fit_hyperparameters(
    stats: SufficientStatistics,
    initial: Tensor,
    bounds: HyperparameterBounds | None = None,
    *,
    min_trials: int = 1,
    max_iterations: int = 200,
    method: str = "batched",
) -> tuple[Tensor, FitSummary]:
    """Maximise :func:`weight_space_mll` per model, within bounds, warm-started from ``initial``.

    Over ``(log l_t, log l_d, log s_t, log s_d, log sigma^2, c)`` with box bounds, on the
    objective ``-log p / n`` and its closed-form gradient
    (:func:`~engage.surrogates.fitting.mll.mll_value_and_grad_batched`; it agrees with torch
    autograd of :func:`~engage.surrogates.fitting.mll.weight_space_mll`). Each model is optimised
    on its own: one optimiser run on the summed objective of many models converges poorly per
    model. Two methods:

    - ``"batched"`` (default): :func:`engage.surrogates.fitting.newton.fit_batched`, a projected
      Newton method (exact ``6 x 6`` Hessian) run on all fitted models at once in batched torch,
      with per-model steps, line searches and convergence tests and scipy L-BFGS-B's default
      tolerances. It reaches scipy's optimum (final ``log p`` equal within 1e-6, relative) for
      all warm refits measured and 97% of cold fits; the rest are other local optima, as often
      better as worse.
    - ``"scipy"``: one scipy L-BFGS-B run per model (the reference).

    Models with fewer than ``min_trials`` trials keep ``initial``; so does a model whose fit
    raises or cannot be evaluated (e.g. not positive definite at the start), returns non-finite
    values, or ends below its starting likelihood (reported in the summary, never raised).

    The cost is independent of the number of trials; ``"batched"`` needs about a fifth of
    ``"scipy"``'s evaluations per model.

    Args:
        stats: Statistics with batch shape ``...``.
        initial: Starting hyperparameters ``... x 6`` (clipped into the bounds).
        bounds: Box bounds; default :data:`~engage.surrogates.bounds.DEFAULT_BOUNDS`.
        min_trials: Fit only models with at least this many trials (at least 1).
        max_iterations: Iteration limit per model.
        method: ``"batched"`` or ``"scipy"``.

    Returns:
        ``(hyperparameters ... x 6, summary)``; the summary is over the flattened batch.

    Raises:
        ConfigError: for an unknown ``method`` or invalid bounds.
    """
    if method not in ("batched", "scipy"):
        raise ConfigError(f"unknown fit method {method!r}; valid methods: batched, scipy")
    start_time = time.perf_counter()
    bounds = DEFAULT_BOUNDS if bounds is None else bounds
    low, high = optimiser_box(bounds)
    natural_low = np.array([float(getattr(bounds, f)[0]) for f in HYPERPARAMETER_FIELDS])
    natural_high = np.array([float(getattr(bounds, f)[1]) for f in HYPERPARAMETER_FIELDS])
    batch_shape = stats.batch_shape
    flat = stats.flatten()
    init = torch.as_tensor(initial, dtype=DTYPE).expand(*batch_shape, 6).reshape(-1, 6)
    theta0 = init.numpy().copy()
    theta0[:, :5] = np.log(theta0[:, :5])
    theta0 = np.clip(theta0, low, high)
    n = flat.n.numpy()
    count = len(n)
    result = init.numpy().copy()
    mll_initial = np.full(count, np.nan)
    mll_final = np.full(count, np.nan)
    converged = np.zeros(count, dtype=bool)
    failed = np.zeros(count, dtype=bool)
    fitted = n >= max(1, min_trials)
    n_evaluations = np.zeros(count, dtype=np.int64)
    messages: list[tuple[int, str]] = []
    box = list(zip(low, high, strict=True))
    index = np.flatnonzero(fitted)
    if method == "batched" and len(index) > 0:
        subset = flat
        if len(index) < count:
            rows = torch.from_numpy(index)
            subset = SufficientStatistics(
                flat.basis,
                *(getattr(flat, f)[rows] for f in ("gram", "phi_y", "phi_one", "yy", "sum_y", "n")),
            )
        fit = fit_batched(
            subset,
            torch.from_numpy(theta0[index]),
            torch.from_numpy(low),
            torch.from_numpy(high),
            max_iterations=max_iterations,
        )
        start_values, final_values = fit.mll_initial.numpy(), fit.mll_final.numpy()
        thetas = fit.theta.numpy().copy()
        mll_initial[index] = np.where(np.isfinite(start_values), start_values, np.nan)
        n_evaluations[index] = fit.n_evaluations.numpy()
        reasons = dict(fit.messages)
        for j in np.flatnonzero(~fit.failed.numpy()):
            if problem := _result_problem(thetas[j], start_values[j], final_values[j]):
                reasons[cast(int, j)] = f"FloatingPointError: {problem}"  # an np.intp key
        bad = np.zeros(len(index), dtype=bool)
        bad[list(reasons)] = True
        failed[index] = bad
        messages = [(int(index[j]), reasons[j]) for j in sorted(reasons)]
        good = index[~bad]
        mll_final[index[bad]] = mll_initial[index[bad]]
        mll_final[good] = final_values[~bad]
        converged[good] = fit.converged.numpy()[~bad]
        thetas[:, :5] = np.exp(thetas[:, :5])
        result[good] = np.clip(thetas[~bad], natural_low, natural_high)
    for k in index if method == "scipy" else ():
        row = torch.tensor([int(k)])
        scale = 1.0 / n[k]

        def value_and_grad(
            theta: NDArray[np.float64], row: Tensor = row
        ) -> tuple[float, NDArray[np.float64]]:
            value, grad, ok = mll_value_and_grad_batched(
                torch.from_numpy(np.asarray(theta, dtype=np.float64).reshape(1, 6)), flat, index=row
            )
            if not bool(ok[0]):
                raise np.linalg.LinAlgError("I + D G D / sigma^2 is not positive definite")
            return float(value[0]), grad[0].numpy()

        def objective(
            theta: NDArray[np.float64],
            value_and_grad: Callable = value_and_grad,
            scale: float = scale,
        ) -> tuple[float, NDArray[np.float64]]:
            value, grad = value_and_grad(theta)
            return -value * scale, -grad * scale

        try:
            start_value, _ = value_and_grad(theta0[k])
            mll_initial[k] = start_value
            opt = scipy.optimize.minimize(
                objective,
                theta0[k],
                jac=True,
                method="L-BFGS-B",
                bounds=box,
                options={"maxiter": max_iterations},
            )
            n_evaluations[k] = opt.nfev
            final_value = -opt.fun / scale
            if problem := _result_problem(opt.x, start_value, final_value):
                raise FloatingPointError(problem)
        except (np.linalg.LinAlgError, ArithmeticError, ValueError, RuntimeError) as err:
            failed[k] = True
            messages.append((int(k), f"{type(err).__name__}: {err}"))
            mll_final[k] = mll_initial[k]
            continue
        theta = opt.x.copy()
        converged[k] = bool(opt.success)
        mll_final[k] = final_value
        theta[:5] = np.exp(theta[:5])
        result[k] = np.clip(theta, natural_low, natural_high)  # exp(log(b)) can overshoot b
    summary = FitSummary(
        mll_initial=mll_initial,
        mll_final=mll_final,
        converged=converged,
        failed=failed,
        fitted=fitted,
        n_evaluations=n_evaluations,
        seconds=time.perf_counter() - start_time,
        messages=tuple(messages),
    )
    return torch.from_numpy(result).reshape(*batch_shape, 6), summary


def fit_hilbert_gp(
    gp: HilbertGP, bounds: HyperparameterBounds | None = None, *, min_trials: int = 1
) -> FitSummary:
    """Refit every model of ``gp`` that has data by weight-space marginal likelihood, then rebuild.

    Warm-started from the current hyperparameters (:func:`fit_hyperparameters`, all models at
    once with its batched Newton method). A model whose fit fails keeps its hyperparameters and
    is reported in the summary (:func:`engage.surrogates.fitting.refit` warns about it).

    Args:
        gp: A started :class:`~engage.surrogates.hilbert.gaussian.HilbertGP`.
        bounds: Box bounds; default :data:`~engage.surrogates.bounds.DEFAULT_BOUNDS`. Warns if
            they reach lengthscales the basis does not resolve.
        min_trials: Fit only models with at least this many trials.

    Returns:
        The :class:`FitSummary` (batch flattened to ``B * P``, index ``b * P + p``).
    """
    bounds = DEFAULT_BOUNDS if bounds is None else bounds
    (lo_t, hi_t), (lo_d, hi_d) = gp.basis_.supported_lengthscales()
    bt, bd = bounds.time_lengthscale_h, bounds.distance_lengthscale_m
    slack = 1.0 - 1e-9
    if (
        bt[0] < lo_t * slack
        or bt[1] > hi_t / slack
        or bd[0] < lo_d * slack
        or (bd[1] > hi_d / slack)
    ):
        warnings.warn(
            f"lengthscale bounds time {bt}, distance {bd} exceed what the basis "
            f"{gp.basis_.config} resolves well (time [{lo_t:.3g}, {hi_t:.3g}], "
            f"distance [{lo_d:.3g}, {hi_d:.3g}]); size it with basis_for_lengthscales",
            RuntimeWarning,
            stacklevel=2,
        )
    stats = gp.sufficient_statistics().flatten()
    hp, summary = fit_hyperparameters(stats, gp.hp_, bounds, min_trials=min_trials)
    gp.set_hyperparameter_tensor(hp)
    return summary
