"""The GPyTorch reference GP: what every engine is checked against.

Use this module to *check* an engine against GPyTorch (:func:`reference_predict`,
:func:`reference_joint`) and to evaluate the exact marginal log likelihood (:func:`exact_mll`);
fitting by it is :func:`engage.surrogates.fitting.exact.fit_exact`, on :func:`additive_model`.
Do not use it inside the per-trial loop: it rebuilds a GPyTorch model, ``O(n^3)`` per trial,
where :class:`engage.surrogates.exact.independent.ExactIncrementalGP` appends a row in ``O(n^2)``.

Every computation here runs under :func:`exact_settings`, so results never depend on whether
botorch has been imported (importing botorch changes GPyTorch's global defaults; without it,
GPyTorch switches from Cholesky to conjugate gradients above 800 points).

Example:
    >>> import numpy as np
    >>> from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS
    >>> x = np.array([[2.0, 1.0]])
    >>> mean, var = reference_predict(x, np.array([1.0]), PAPER_HYPERPARAMETERS, x)
    >>> round(float(mean[0]), 4), round(float(var[0]), 4)
    (0.3333, 0.6667)
"""

from __future__ import annotations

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

from engage.surrogates.bounds import HyperparameterBounds
from engage.surrogates.hyperparameters import GPHyperparameters
from engage.system.errors import InputDataError

__all__ = [
    "NOISE_FLOOR",
    "PARAMETER_NAMES",
    "AdditiveGP",
    "additive_model",
    "exact_mll",
    "exact_settings",
    "training_tensors",
    "reference_joint",
    "reference_model",
    "reference_predict",
]

FloatArray = NDArray[np.float64]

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
            by the optimiser's box (for fitting, see
            :func:`engage.surrogates.fitting.exact.fit_exact`); otherwise lengthscales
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


def training_tensors(x: ArrayLike, y: ArrayLike) -> tuple[Tensor, Tensor]:
    """``(x, y)`` as float64 tensors ``n x 2`` and ``n``, checked.

    Raises:
        InputDataError: A shape is wrong, ``n < 1``, or a value is not finite.
    """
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


def additive_model(
    x: Tensor, y: Tensor, hp: GPHyperparameters, bounds: HyperparameterBounds | None = None
) -> AdditiveGP:
    """An :class:`AdditiveGP` on tensors ``(x, y)`` with hyperparameters ``hp`` (train mode)."""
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
    train_x, train_y = training_tensors(x, y)
    return additive_model(train_x, train_y, hp, bounds).eval()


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
    train_x, train_y = training_tensors(x, y)
    model = additive_model(train_x, train_y, hp).train()
    mll = ExactMarginalLogLikelihood(model.likelihood, model)
    with torch.no_grad(), exact_settings():
        return float(mll(model(train_x), train_y)) * train_y.numel()
