"""The GPyTorch reference GP and exact marginal-likelihood fitting.

Use this module to *check* a fast engine against GPyTorch (:func:`reference_predict`,
:func:`reference_joint`), to evaluate the exact marginal log likelihood (:func:`exact_mll`), and
to fit hyperparameters by it (:func:`fit_exact`, BoTorch's ``fit_gpytorch_mll``). Do not use it
inside the per-trial loop: rebuilding a GPyTorch model per trial costs hundreds of times more
than :class:`engage.surrogates.exact.ExactIncrementalGP` (``NOTES-performance.md`` Sec. 1).

Every computation here runs under :func:`exact_settings`, so results never depend on whether
botorch has been imported (importing botorch changes GPyTorch's global defaults; without it,
GPyTorch switches from Cholesky to conjugate gradients above 800 points). botorch itself is
imported only inside :func:`fit_exact`.

Example:
    >>> import numpy as np
    >>> from engage.surrogates.base import PAPER_HYPERPARAMETERS
    >>> x = np.array([[2.0, 1.0]])
    >>> mean, var = reference_predict(x, np.array([1.0]), PAPER_HYPERPARAMETERS, x)
    >>> round(float(mean[0]), 4), round(float(var[0]), 4)
    (0.3333, 0.6667)
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager

import gpytorch
import numpy as np
import torch
from gpytorch.constraints import GreaterThan, Interval
from gpytorch.distributions import MultivariateNormal
from gpytorch.kernels import RBFKernel, ScaleKernel
from gpytorch.likelihoods import GaussianLikelihood
from gpytorch.means import ConstantMean
from gpytorch.mlls import ExactMarginalLogLikelihood
from gpytorch.models import ExactGP
from gpytorch.utils.warnings import GPInputWarning
from numpy.typing import ArrayLike, NDArray
from torch import Tensor

from engage.errors import InputDataError, ModelFittingError
from engage.surrogates.base import GPHyperparameters
from engage.surrogates.fitting_bounds import DEFAULT_BOUNDS, HyperparameterBounds

__all__ = [
    "NOISE_FLOOR",
    "PARAMETER_NAMES",
    "AdditiveGP",
    "cold_start",
    "exact_mll",
    "exact_settings",
    "fit_exact",
    "reference_joint",
    "reference_model",
    "reference_predict",
]

FloatArray = NDArray[np.float64]

logger = logging.getLogger(__name__)

#: Lower bound of the noise constraint of an unbounded model. GPyTorch's default (1e-4) would
#: reject small noise variances; anything above this floor can be set.
NOISE_FLOOR = 1e-15

#: Dotted parameter names of :class:`AdditiveGP`, per field of :class:`GPHyperparameters`.
PARAMETER_NAMES = {
    "time_lengthscale_h": "covar_module.kernels.0.base_kernel.lengthscale",
    "time_outputscale": "covar_module.kernels.0.outputscale",
    "distance_lengthscale_m": "covar_module.kernels.1.base_kernel.lengthscale",
    "distance_outputscale": "covar_module.kernels.1.outputscale",
    "noise_variance": "likelihood.noise_covar.noise",
    "mean_constant": "mean_module.constant",
}


@contextmanager
def exact_settings() -> Iterator[None]:
    """GPyTorch settings for exact, Cholesky-based inference at any ``n`` up to 10^6.

    Sets ``max_cholesky_size(10**6)``, ``fast_pred_var(False)``, ``fast_pred_samples(False)`` and
    ``fast_computations(covar_root_decomposition=False, log_prob=False, solves=False)``.
    """
    with ExitStack() as stack:
        stack.enter_context(gpytorch.settings.max_cholesky_size(10**6))
        stack.enter_context(gpytorch.settings.fast_pred_var(False))
        stack.enter_context(gpytorch.settings.fast_pred_samples(False))
        stack.enter_context(
            gpytorch.settings.fast_computations(
                covar_root_decomposition=False, log_prob=False, solves=False
            )
        )
        yield


class AdditiveGP(ExactGP):
    """The paper's GP as a GPyTorch ``ExactGP``: ``K = s_t K_t + s_d K_d`` (Eq. 2), float64.

    ``mean_module = ConstantMean()``, ``covar_module = ScaleKernel(RBFKernel(active_dims=[0])) +
    ScaleKernel(RBFKernel(active_dims=[1]))`` (column 0 is time in hours, column 1 distance in
    metres), and a ``GaussianLikelihood``.

    Args:
        train_x: ``n x 2`` training inputs ``(time_h, distance_m)``.
        train_y: ``n`` training outcomes.
        bounds: if given, every hyperparameter gets an ``Interval`` constraint from it, enforced
            by the optimiser's box (for fitting, see :func:`fit_exact`); otherwise lengthscales
            and outputscales are only positive, the mean is free and the noise is above
            :data:`NOISE_FLOOR`.
    """

    def __init__(
        self,
        train_x: Tensor,
        train_y: Tensor,
        bounds: HyperparameterBounds | None = None,
    ):
        def interval(name: str) -> Interval | None:
            return None if bounds is None else _box(*getattr(bounds, name))

        noise = GreaterThan(NOISE_FLOOR) if bounds is None else interval("noise_variance")
        likelihood = GaussianLikelihood(noise_constraint=noise)
        super().__init__(train_x, train_y, likelihood)
        self.mean_module = ConstantMean(constant_constraint=interval("mean_constant"))
        self.covar_module = ScaleKernel(
            RBFKernel(active_dims=[0], lengthscale_constraint=interval("time_lengthscale_h")),
            outputscale_constraint=interval("time_outputscale"),
        ) + ScaleKernel(
            RBFKernel(active_dims=[1], lengthscale_constraint=interval("distance_lengthscale_m")),
            outputscale_constraint=interval("distance_outputscale"),
        )
        self.double()

    def forward(self, x: Tensor) -> MultivariateNormal:
        """The prior of the latent ``f`` at ``x`` (``q x 2``)."""
        return MultivariateNormal(self.mean_module(x), self.covar_module(x))

    def transform_inputs(self, X: Tensor, input_transform: object | None = None) -> Tensor:
        """Identity: BoTorch's fitting closure calls this; the reference has no input transform."""
        return X

    def hyperparameters(self) -> GPHyperparameters:
        """The current hyperparameters as a :class:`GPHyperparameters`."""
        values = {}
        for field, dotted in PARAMETER_NAMES.items():
            module = self
            *path, attribute = dotted.split(".")
            for part in path:
                module = module[int(part)] if part.isdigit() else getattr(module, part)
            values[field] = float(getattr(module, attribute).detach().reshape(-1)[0])
        return GPHyperparameters(**values)


def _box(lower: float, upper: float) -> Interval:
    """``Interval(lower, upper, transform=None)`` with exact float64 bounds.

    As in BoTorch's own models, the raw parameter *is* the value and the bounds are enforced by
    the optimiser's box (L-BFGS-B), not by a sigmoid: a sigmoid's gradient vanishes near the
    bounds, so a fit started or resting there could not move. (GPyTorch stores bounds in the
    default dtype, float32, so they are replaced by exact float64 values.)
    """
    constraint = Interval(lower, upper, transform=None)
    constraint.lower_bound = torch.tensor(float(lower), dtype=torch.float64)
    constraint.upper_bound = torch.tensor(float(upper), dtype=torch.float64)
    return constraint


def _as_training_data(x: ArrayLike, y: ArrayLike) -> tuple[Tensor, Tensor]:
    x_arr = np.asarray(x, dtype=np.float64)
    y_arr = np.asarray(y, dtype=np.float64)
    if x_arr.ndim != 2 or x_arr.shape[1] != 2 or x_arr.shape[0] < 1:
        raise InputDataError(f"x has shape {x_arr.shape}, expected (n, 2) with n >= 1")
    if y_arr.shape != (x_arr.shape[0],):
        raise InputDataError(f"y has shape {y_arr.shape}, expected ({x_arr.shape[0]},)")
    for name, array in (("x", x_arr), ("y", y_arr)):
        bad = np.argwhere(~np.isfinite(array))
        if bad.size:
            idx = tuple(int(i) for i in bad[0])
            raise InputDataError(f"{name}{list(idx)} = {float(array[idx])!r} is not finite")
    return torch.from_numpy(x_arr.copy()), torch.from_numpy(y_arr.copy())


def _as_test_points(x_test: ArrayLike) -> Tensor:
    x_arr = np.asarray(x_test, dtype=np.float64)
    if x_arr.ndim != 2 or x_arr.shape[1] != 2:
        raise InputDataError(f"x_test has shape {x_arr.shape}, expected (q, 2)")
    if not np.all(np.isfinite(x_arr)):
        raise InputDataError("x_test contains a NaN or infinite value")
    return torch.from_numpy(x_arr.copy())


def _model(
    x: Tensor, y: Tensor, hp: GPHyperparameters, bounds: HyperparameterBounds | None = None
) -> AdditiveGP:
    model = AdditiveGP(x, y, bounds=bounds)
    # Tensors, not floats: GPyTorch turns a Python float into a float32 tensor first, which
    # would round every hyperparameter to 7 digits.
    model.initialize(
        **{
            dotted: torch.tensor(float(getattr(hp, name)), dtype=torch.float64)
            for name, dotted in PARAMETER_NAMES.items()
        }
    )
    return model


def reference_model(
    x: ArrayLike,
    y: ArrayLike,
    hp: GPHyperparameters,
    bounds: HyperparameterBounds | None = None,
) -> AdditiveGP:
    """An :class:`AdditiveGP` on ``(x, y)`` with hyperparameters ``hp``, in eval mode.

    Hyperparameters are set by dotted name with ``model.initialize(**{...})``
    (see :data:`PARAMETER_NAMES`).

    Args:
        x: ``n x 2`` inputs ``(time_h, distance_m)``.
        y: ``n`` outcomes.
        hp: the hyperparameters; with ``bounds``, they must lie strictly inside them.
        bounds: optional interval constraints (see :class:`AdditiveGP`).

    Returns:
        The model (its likelihood is ``model.likelihood``).

    Raises:
        InputDataError: if the data are malformed or not finite.
    """
    train_x, train_y = _as_training_data(x, y)
    return _model(train_x, train_y, hp, bounds).eval()


def reference_predict(
    x: ArrayLike, y: ArrayLike, hp: GPHyperparameters, x_test: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """GPyTorch's posterior mean and latent variance (Eqs 5-6) at ``x_test`` (``q x 2``).

    Returns:
        ``(mean, variance)``, each ``q`` (variance of ``f``, without the noise).
    """
    return _posterior(x, y, hp, x_test, full=False)


def reference_joint(
    x: ArrayLike, y: ArrayLike, hp: GPHyperparameters, x_test: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """GPyTorch's posterior mean (``q``) and joint latent covariance (``q x q``) at ``x_test``."""
    return _posterior(x, y, hp, x_test, full=True)


def _posterior(
    x: ArrayLike, y: ArrayLike, hp: GPHyperparameters, x_test: ArrayLike, full: bool
) -> tuple[FloatArray, FloatArray]:
    model = reference_model(x, y, hp)
    test = _as_test_points(x_test)
    with torch.no_grad(), exact_settings(), warnings.catch_warnings():
        # Predicting at the training inputs is deliberate when checking an engine.
        warnings.simplefilter("ignore", GPInputWarning)
        posterior = model(test)
        second = posterior.covariance_matrix if full else posterior.variance
        return posterior.mean.numpy().copy(), second.numpy().copy()


def exact_mll(x: ArrayLike, y: ArrayLike, hp: GPHyperparameters) -> float:
    """The exact marginal log likelihood ``log N(y | c, K + sigma^2 I)``, summed over trials.

    ``-0.5 (y - c)^T (K + sigma^2 I)^-1 (y - c) - 0.5 log|K + sigma^2 I| - 0.5 n log(2 pi)``.
    (GPyTorch's ``ExactMarginalLogLikelihood`` divides by ``n``; this does not.)
    """
    train_x, train_y = _as_training_data(x, y)
    model = _model(train_x, train_y, hp).train()
    mll = ExactMarginalLogLikelihood(model.likelihood, model)
    with torch.no_grad(), exact_settings():
        return float(mll(model(train_x), train_y)) * train_y.numel()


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
        OpenBLAS's threads, left spinning by numpy calls, compete for the cores and made fits
        about 10x slower on a 2-core machine.
    """
    from botorch.exceptions.errors import ModelFittingError as BotorchFittingError
    from botorch.exceptions.warnings import OptimizationWarning
    from botorch.fit import fit_gpytorch_mll

    train_x, train_y = _as_training_data(x, y)
    start = bounds.clip(cold_start(y, bounds) if initial is None else initial)
    model = _model(train_x, train_y, start, bounds)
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
