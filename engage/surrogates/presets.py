"""Choosing a learner: preset (``paper`` | ``fitted``) x engine (``exact`` | ``fast``), and refits.

- **Preset** ``paper``: Table I exactly (:data:`~engage.surrogates.base.PAPER_HYPERPARAMETERS`),
  never refitted. ``fitted``: the same kernel family with lengthscales, outputscales, noise and a
  constant mean fitted by maximising the marginal likelihood inside
  :class:`~engage.surrogates.fitting_bounds.HyperparameterBounds`, refitted every
  ``refit_every_days`` simulated days and warm-started from the previous fit. Before its first
  fit it starts from an uninformative point (:data:`FITTED_START`: the prior of a fair coin).
- **Engine** ``exact``: :class:`~engage.surrogates.exact.ExactIncrementalGP` (rank-1 Cholesky
  appends; fits with BoTorch's ``fit_gpytorch_mll``). ``fast``:
  :class:`~engage.surrogates.hsgp.HilbertGP`, the constant-cost reduced-rank engine batched over
  replicates (fits by the weight-space marginal likelihood from sufficient statistics), with the
  basis sized for the preset's lengthscales (:data:`~engage.surrogates.hsgp.PAPER_BASIS` for
  ``paper``, :data:`~engage.surrogates.hsgp.FITTED_BASIS` for the fitting bounds).

Use :class:`LearnerConfig` to pass the whole choice around (strategies take one), or
:func:`make_surrogate` for a bare surrogate.

Example:
    >>> config = LearnerConfig(preset="paper", engine="exact")
    >>> type(config.make_surrogate()).__name__, config.should_refit(day=1)
    ('ExactIncrementalGP', False)
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from engage.errors import ConfigError, ModelFittingError
from engage.surrogates.base import PAPER_HYPERPARAMETERS, GPHyperparameters, Surrogate
from engage.surrogates.fitting_bounds import DEFAULT_BOUNDS, HyperparameterBounds

__all__ = [
    "ENGINES",
    "FITTED_START",
    "LIKELIHOODS",
    "PRESETS",
    "LearnerConfig",
    "make_surrogate",
    "refit",
]

PRESETS = ("paper", "fitted")
ENGINES = ("exact", "fast")
LIKELIHOODS = ("gaussian", "bernoulli")

#: Start of the ``fitted`` preset before its first fit: lengthscales at the geometric middle of
#: the bounds (sqrt(1 * 4) = 2 h and m), mean 0.5 and the variance of a fair coin, 0.25,
#: split as noise 0.125 and 0.0625 per kernel component.
FITTED_START = GPHyperparameters(
    time_lengthscale_h=2.0,
    distance_lengthscale_m=2.0,
    time_outputscale=0.0625,
    distance_outputscale=0.0625,
    noise_variance=0.125,
    mean_constant=0.5,
)


def _check_choice(kind: str, value: str, valid: tuple[str, ...]) -> None:
    if value not in valid:
        raise ConfigError(f"unknown {kind} {value!r}; valid {kind}s: {', '.join(valid)}")


def make_surrogate(
    preset: str = "fitted", engine: str = "fast", position_correlation: float | None = None
) -> Surrogate:
    """A fresh (unstarted) surrogate for ``preset`` on ``engine``.

    Args:
        preset: ``"paper"`` or ``"fitted"``.
        engine: ``"exact"`` or ``"fast"``.
        position_correlation: ``None`` (default): one independent GP per position, as the paper.
            A number ``rho`` in [0, 1]: one GP per replicate shared across positions
            (:class:`~engage.surrogates.shared.SharedPositionGP`, exact engine, fixed
            hyperparameters), so trials at one position inform the others.

    Raises:
        ConfigError: An unknown preset or engine (the message lists the valid names), or a
            shared model asked of the fast engine or of the fitted preset.
    """
    _check_choice("preset", preset, PRESETS)
    _check_choice("engine", engine, ENGINES)
    hp = PAPER_HYPERPARAMETERS if preset == "paper" else FITTED_START
    if position_correlation is not None:
        if engine != "exact":
            raise ConfigError(
                f"position_correlation = {position_correlation!r}: the shared model runs on the "
                "exact engine only (valid engine: exact)"
            )
        from engage.surrogates.shared import SharedPositionGP

        return SharedPositionGP(hp, position_correlation=position_correlation)
    if engine == "exact":
        from engage.surrogates.exact import ExactIncrementalGP

        return ExactIncrementalGP(hp)
    from engage.surrogates.hsgp import FITTED_BASIS, PAPER_BASIS, HilbertGP

    return HilbertGP(hp, basis=PAPER_BASIS if preset == "paper" else FITTED_BASIS)


def refit(
    surrogate: Surrogate, bounds: HyperparameterBounds = DEFAULT_BOUNDS, min_trials: int = 10
) -> None:
    """Refit the hyperparameters of every model with at least ``min_trials`` trials.

    The fast engine fits all models at once from its sufficient statistics
    (:meth:`~engage.surrogates.hsgp.HilbertGP.fit`); the exact engine fits each model with
    BoTorch's ``fit_gpytorch_mll`` (:func:`~engage.surrogates.reference.fit_exact`),
    warm-started from its current hyperparameters. A model whose fit fails keeps its previous
    hyperparameters, with a warning; a refit never raises in the middle of a study.
    """
    fit = getattr(surrogate, "fit", None)
    if callable(fit):
        fit(bounds, min_trials=min_trials)
        return
    from engage.surrogates.reference import fit_exact

    current = surrogate.hyperparameters()
    counts = surrogate.n_observations
    updated = [list(row) for row in current]
    failures = []
    for b, row in enumerate(current):
        for p, hp in enumerate(row):
            if counts[b, p] < min_trials:
                continue
            x, y = surrogate.training_data(b, p)
            try:
                updated[b][p] = fit_exact(x, y, initial=bounds.clip(hp), bounds=bounds)
            except ModelFittingError as err:
                failures.append(((b, p), str(err)))
    if failures:
        warnings.warn(
            f"hyperparameter fit failed for {len(failures)} model(s) "
            f"{[where for where, _ in failures][:10]}; "
            f"they keep their previous hyperparameters. First error: {failures[0][1]}",
            RuntimeWarning,
            stacklevel=2,
        )
    surrogate.set_hyperparameters(updated)


@dataclass(frozen=True)
class LearnerConfig:
    """Everything that defines a strategy's learner.

    Args:
        preset: ``"paper"`` (Table I, fixed) or ``"fitted"`` (marginal likelihood).
        engine: ``"exact"`` (incremental Cholesky) or ``"fast"`` (reduced-rank, batched).
        likelihood: ``"gaussian"`` (the paper's GP regression on 0/1 outcomes) or
            ``"bernoulli"`` (probit likelihood, assumed-density filtering; fast engine only,
            hyperparameters fixed: see :mod:`engage.surrogates.bernoulli`).
        refit_every_days: With the ``fitted`` preset, refit after every this many days.
        bounds: Box bounds of the fit.
        min_trials_to_fit: Models with fewer trials keep their hyperparameters.
        position_correlation: ``None``: independent GPs per position (the paper). A number in
            [0, 1]: the shared model across positions (exact engine, ``paper`` preset).
    """

    preset: str = "fitted"
    engine: str = "fast"
    likelihood: str = "gaussian"
    refit_every_days: int = 1
    bounds: HyperparameterBounds = field(default_factory=HyperparameterBounds)
    min_trials_to_fit: int = 10
    position_correlation: float | None = None

    def __post_init__(self) -> None:
        _check_choice("preset", self.preset, PRESETS)
        _check_choice("engine", self.engine, ENGINES)
        _check_choice("likelihood", self.likelihood, LIKELIHOODS)
        if self.likelihood == "bernoulli" and self.engine != "fast":
            raise ConfigError(
                f"engine {self.engine!r} with likelihood 'bernoulli': the Bernoulli learner "
                "runs on "
                "the fast engine only (valid engine: fast)"
            )
        if self.position_correlation is not None and self.preset != "paper":
            raise ConfigError(
                f"position_correlation = {self.position_correlation!r} with preset "
                f"{self.preset!r}: the shared model keeps fixed hyperparameters (valid preset: "
                "paper); fitting its kernel is not implemented"
            )
        if isinstance(self.refit_every_days, bool) or not (
            isinstance(self.refit_every_days, int | np.integer) and self.refit_every_days >= 1
        ):
            raise ConfigError(
                f"refit_every_days = {self.refit_every_days!r}: must be an integer >= 1"
            )

    def make_surrogate(self) -> Surrogate:
        """A fresh surrogate for this configuration."""
        if self.likelihood == "bernoulli":
            from engage.surrogates.bernoulli import make_bernoulli_surrogate

            return make_bernoulli_surrogate(self.preset, self.engine)
        return make_surrogate(self.preset, self.engine, self.position_correlation)

    def should_refit(self, day: int) -> bool:
        """Whether to refit after day ``day`` (1-based): the Gaussian ``fitted`` preset only."""
        return (
            self.preset == "fitted"
            and self.likelihood == "gaussian"
            and day % self.refit_every_days == 0
        )

    def refit(self, surrogate: Surrogate) -> None:
        """Refit ``surrogate`` within :attr:`bounds` (see :func:`refit`)."""
        refit(surrogate, self.bounds, self.min_trials_to_fit)
