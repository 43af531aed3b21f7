"""Fitting surrogates' hyperparameters: one :func:`refit` for every engine.

Use :func:`refit` to refit a surrogate during a study (what
:meth:`~engage.surrogates.presets.LearnerConfig.refit` does): it picks the engine's fit by the
surrogate's type, the way BoTorch's ``fit_gpytorch_mll`` dispatches on the model and likelihood
types, and warns once about the models whose fit failed (they keep their previous
hyperparameters; a refit never raises in the middle of a study). The fits themselves:

- :class:`~engage.surrogates.hilbert.gaussian.HilbertGP`: every model at once from its
  sufficient statistics (:func:`engage.surrogates.fitting.weight_space.fit_hilbert_gp`, the
  batched Newton method of :mod:`engage.surrogates.fitting.newton` on the marginal likelihood of
  :mod:`engage.surrogates.fitting.mll`);
- :class:`~engage.surrogates.hilbert.bernoulli.BernoulliHilbertGP`: nothing (its hyperparameters
  stay fixed: ADF has no sufficient statistics, so each evaluation would replay the history);
- any other :class:`~engage.surrogates.base.Surrogate` (the exact engines): each model with
  enough trials by BoTorch's ``fit_gpytorch_mll`` on its trials
  (:func:`engage.surrogates.fitting.exact.fit_exact`), warm-started from its hyperparameters.

Register the fit of a new engine with :func:`register_refit`.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np

from engage.surrogates.base import Surrogate
from engage.surrogates.bounds import DEFAULT_BOUNDS, HyperparameterBounds
from engage.surrogates.fitting.exact import fit_exact
from engage.surrogates.fitting.weight_space import fit_hilbert_gp
from engage.surrogates.hilbert.bernoulli import BernoulliHilbertGP
from engage.surrogates.hilbert.gaussian import HilbertGP
from engage.system.errors import ConfigError, ModelFittingError

__all__ = ["Failures", "RefitFunction", "refit", "refit_function", "register_refit"]

#: ``((replicate, position), message)`` of each model whose fit failed.
Failures = list[tuple[tuple[int, int], str]]
#: An engine's fit: ``(surrogate, bounds, min_trials) -> failures``.
RefitFunction = Callable[[Surrogate, HyperparameterBounds, int], Failures]

_REFITS: dict[type, RefitFunction] = {}


def register_refit(engine: type) -> Callable[[RefitFunction], RefitFunction]:
    """Register the decorated function as the fit of ``engine`` and its subclasses.

    Example:
        >>> from engage.surrogates.exact import SharedPositionGP
        >>> refit_function(SharedPositionGP).__name__
        '_refit_each_model'
    """

    def register(function: RefitFunction) -> RefitFunction:
        _REFITS[engine] = function
        return function

    return register


def refit_function(engine: type) -> RefitFunction:
    """The fit :func:`refit` uses for surrogates of type ``engine`` (nearest registered base).

    Raises:
        ConfigError: No base of ``engine`` has a registered fit.
    """
    for cls in engine.__mro__:
        if cls in _REFITS:
            return _REFITS[cls]
    registered = ", ".join(sorted(cls.__name__ for cls in _REFITS))
    raise ConfigError(
        f"surrogate type {engine.__name__} has no registered hyperparameter fit; "
        f"registered: {registered} (and their subclasses)"
    )


def refit(
    surrogate: Surrogate, bounds: HyperparameterBounds = DEFAULT_BOUNDS, min_trials: int = 10
) -> None:
    """Refit the hyperparameters of every model with at least ``min_trials`` trials.

    Dispatches on the type of ``surrogate`` (module docstring). A model whose fit fails keeps
    its previous hyperparameters; one ``RuntimeWarning`` names how many and which.

    Args:
        surrogate: A started surrogate.
        bounds: The box to fit in.
        min_trials: Models with fewer trials keep their hyperparameters.
    """
    failures = refit_function(type(surrogate))(surrogate, bounds, min_trials)
    if failures:
        warnings.warn(
            f"hyperparameter fit failed for {len(failures)} model(s) (replicate, position) "
            f"{[where for where, _ in failures][:10]}{' ...' if len(failures) > 10 else ''}; "
            f"they keep their previous hyperparameters. First error: {failures[0][1]}",
            RuntimeWarning,
            stacklevel=2,
        )


@register_refit(Surrogate)
def _refit_each_model(
    surrogate: Surrogate, bounds: HyperparameterBounds, min_trials: int
) -> Failures:
    """Fit each model with enough trials by :func:`fit_exact`, warm-started and clipped."""
    current = surrogate.hyperparameters()
    counts = surrogate.n_observations
    updated = [list(row) for row in current]
    failures: Failures = []
    for b, row in enumerate(current):
        for p, hp in enumerate(row):
            if counts[b, p] < min_trials:
                continue
            x, y = surrogate.training_data(b, p)
            try:
                updated[b][p] = fit_exact(x, y, initial=bounds.clip(hp), bounds=bounds)
            except ModelFittingError as err:
                failures.append(((b, p), str(err)))
    surrogate.set_hyperparameters(updated)
    return failures


@register_refit(HilbertGP)
def _refit_hilbert(surrogate: Surrogate, bounds: HyperparameterBounds, min_trials: int) -> Failures:
    """Fit every model at once from the sufficient statistics (:func:`fit_hilbert_gp`)."""
    assert isinstance(surrogate, HilbertGP)
    summary = fit_hilbert_gp(surrogate, bounds, min_trials=min_trials)
    messages = dict(summary.messages)
    return [
        (divmod(int(k), surrogate.n_positions), messages.get(int(k), "failed"))
        for k in np.flatnonzero(summary.failed)
    ]


@register_refit(BernoulliHilbertGP)
def _refit_nothing(surrogate: Surrogate, bounds: HyperparameterBounds, min_trials: int) -> Failures:
    """Keep the probit learner's hyperparameters (see the module docstring)."""
    del surrogate, bounds, min_trials
    return []
