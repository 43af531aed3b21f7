"""Fitting the exact GP's hyperparameters: BoTorch's ``fit_gpytorch_mll`` on the GPyTorch reference.

Use :func:`fit_exact` to fit one exact GP's hyperparameters by its exact marginal likelihood
(:func:`engage.surrogates.fitting.refit` does so for every model of an exact engine, warm-started
from its current hyperparameters), and :func:`cold_start` for the starting point of a fit without
a warm start. Each fit rebuilds a GPyTorch model: ``O(n^3)`` per model and evaluation.
"""

from __future__ import annotations

import logging
import math
import warnings

import numpy as np
from gpytorch.mlls import ExactMarginalLogLikelihood
from numpy.typing import ArrayLike

from engage.surrogates.bounds import DEFAULT_BOUNDS, HyperparameterBounds
from engage.surrogates.hyperparameters import GPHyperparameters
from engage.surrogates.reference import (
    PARAMETER_NAMES,
    additive_model,
    exact_settings,
    training_tensors,
)
from engage.system.errors import ModelFittingError

__all__ = ["cold_start", "fit_exact"]

logger = logging.getLogger(__name__)


def cold_start(y: ArrayLike, bounds: HyperparameterBounds = DEFAULT_BOUNDS) -> GPHyperparameters:
    """The starting point of a fit without a warm start.

    Lengthscales at the geometric midpoint of their bounds; the mean at the outcome average
    ``ybar``; noise ``0.5 v`` and each outputscale ``0.25 v`` with ``v = ybar (1 - ybar)``
    (the Bernoulli variance); all clipped into ``bounds``.
    """
    y_arr = np.asarray(y, dtype=np.float64)
    ybar = float(np.mean(y_arr)) if y_arr.size else 0.5
    spread = max(ybar * (1.0 - ybar), 0.0)
    start = GPHyperparameters(
        time_lengthscale_h=math.sqrt(math.prod(bounds.time_lengthscale_h)),
        distance_lengthscale_m=math.sqrt(math.prod(bounds.distance_lengthscale_m)),
        time_outputscale=0.25 * spread,
        distance_outputscale=0.25 * spread,
        noise_variance=0.5 * spread,
        mean_constant=ybar,
    )
    return bounds.clip(start)


def fit_exact(
    x: ArrayLike,
    y: ArrayLike,
    initial: GPHyperparameters | None = None,
    bounds: HyperparameterBounds = DEFAULT_BOUNDS,
) -> GPHyperparameters:
    """Maximise the exact marginal likelihood over the box ``bounds``.

    BoTorch's ``fit_gpytorch_mll`` (scipy L-BFGS-B) on an ``ExactMarginalLogLikelihood`` of an
    :class:`AdditiveGP` with ``Interval`` constraints, under :func:`exact_settings`. The bounds
    are L-BFGS-B's box on the untransformed parameters (BoTorch's ``transform=None`` idiom), so a
    parameter may rest exactly on a bound, and a warm start on a bound can still move off it.

    The model has no priors, so BoTorch's retries (which resample priors) would restart from the
    same point: one attempt is made, and optimiser warnings (e.g. an abnormal line-search end
    near the optimum) are logged at DEBUG level rather than treated as failure (L-BFGS-B never
    returns a point worse than its start). Other warnings are passed on.

    Args:
        x: ``n x 2`` inputs ``(time_h, distance_m)``.
        y: ``n`` outcomes.
        initial: warm start (clipped into ``bounds``); ``None`` uses :func:`cold_start`.
        bounds: the box to fit in.

    Returns:
        The fitted hyperparameters, inside ``bounds``.

    Raises:
        InputDataError: if the data are malformed or not finite.
        ModelFittingError: if the optimisation fails or returns non-finite values.

    Note:
        On a few cores, run one thread per process (``OMP_NUM_THREADS=1
        OPENBLAS_NUM_THREADS=1``, or ``torch.set_num_threads(1)``): torch's OpenMP threads and
        OpenBLAS's threads, left spinning by numpy calls, compete for the cores.
    """
    from botorch.exceptions.errors import ModelFittingError as BotorchFittingError
    from botorch.exceptions.warnings import OptimizationWarning
    from botorch.fit import fit_gpytorch_mll

    train_x, train_y = training_tensors(x, y)
    start = bounds.clip(cold_start(y, bounds) if initial is None else initial)
    model = additive_model(train_x, train_y, start, bounds)
    mll = ExactMarginalLogLikelihood(model.likelihood, model)

    def handle(message: warnings.WarningMessage) -> bool:
        if issubclass(message.category, OptimizationWarning):
            logger.debug("fit_exact: %s", message.message)
        else:
            warnings.warn_explicit(
                str(message.message), message.category, message.filename, message.lineno
            )
        return True

    try:
        with exact_settings():
            fit_gpytorch_mll(mll, max_attempts=1, warning_handler=handle)
    except (BotorchFittingError, RuntimeError, ValueError, ArithmeticError) as err:
        raise ModelFittingError(
            f"fit_exact: fitting {train_y.numel()} trials from {start} failed: {err}"
        ) from err
    fitted = model.hyperparameters()
    values = [getattr(fitted, name) for name in PARAMETER_NAMES]
    if not all(math.isfinite(value) for value in values):
        raise ModelFittingError(f"fit_exact: the fit returned non-finite values {fitted}")
    return bounds.clip(fitted)
