"""Choosing a learner: preset (``paper`` | ``fitted``) x engine (``exact`` | ``fast``), and refits.

- **Preset** ``paper``: Table I exactly (:data:`~engage.surrogates.base.PAPER_HYPERPARAMETERS`),
  never refitted. ``fitted``: the same kernel family with lengthscales, outputscales, noise and a
  constant mean fitted by maximising the marginal likelihood inside
  :class:`~engage.surrogates.bounds.HyperparameterBounds`, refitted every
  ``refit_every_days`` simulated days and warm-started from the previous fit. Before its first
  fit it starts from an uninformative point (:data:`FITTED_START`: the prior of a fair coin).
- **Engine** ``exact``: :class:`~engage.surrogates.exact.independent.ExactIncrementalGP` (rank-1
  Cholesky appends; fits with BoTorch's ``fit_gpytorch_mll``). ``fast``:
  :class:`~engage.surrogates.hilbert.gaussian.HilbertGP`, the constant-cost reduced-rank engine
  batched over replicates (fits by the weight-space marginal likelihood from sufficient
  statistics), with the basis sized for the preset's lengthscales on the scenario's domain
  (:mod:`engage.surrogates.hilbert.sizing`; on the paper's 12 h x 5 m exactly
  :data:`~engage.surrogates.hilbert.basis.PAPER_BASIS` for ``paper`` and
  :data:`~engage.surrogates.hilbert.basis.FITTED_BASIS` for the fitting bounds).
- **Likelihood** ``gaussian`` (the paper's regression on 0/1 outcomes) or ``bernoulli``
  (:class:`~engage.surrogates.hilbert.bernoulli.BernoulliHilbertGP`, fast engine only,
  hyperparameters fixed).

Refits go through :func:`engage.surrogates.fitting.refit` (re-exported here).

Use :class:`LearnerConfig` to pass the whole choice around (strategies take one), or
:func:`make_surrogate` for a bare surrogate.

Example:
    >>> config = LearnerConfig(preset="paper", engine="exact")
    >>> type(config.make_surrogate()).__name__, config.should_refit(day=1)
    ('ExactIncrementalGP', False)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from engage.surrogates.base import Surrogate
from engage.surrogates.bounds import DEFAULT_BOUNDS, HyperparameterBounds
from engage.surrogates.checks import check_correlation
from engage.surrogates.exact import ExactIncrementalGP, SharedPositionGP
from engage.surrogates.fitting import refit
from engage.surrogates.hilbert.bernoulli import (
    BERNOULLI_ENGINES,
    BERNOULLI_FITTED,
    BERNOULLI_PAPER,
    BernoulliHilbertGP,
)
from engage.surrogates.hilbert.gaussian import HilbertGP
from engage.surrogates.hilbert.sizing import PAPER_BASIS_SPEC, spec_for_bounds
from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS, GPHyperparameters
from engage.system.errors import ConfigError
from engage.system.validation import Integer, Real, check

__all__ = [
    "ENGINES",
    "FITTED_START",
    "LIKELIHOODS",
    "PRESETS",
    "LearnerConfig",
    "check_noise_variance",
    "make_bernoulli_surrogate",
    "make_surrogate",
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
    preset: str = "fitted",
    engine: str = "fast",
    position_correlation: float | None = None,
    likelihood: str = "gaussian",
    bounds: HyperparameterBounds = DEFAULT_BOUNDS,
    noise_variance: float | None = None,
) -> Surrogate:
    """A fresh (unstarted) surrogate for ``preset`` on ``engine`` with ``likelihood``.

    Args:
        preset: ``"paper"`` or ``"fitted"``.
        engine: ``"exact"`` or ``"fast"``.
        position_correlation: ``None`` (default): one independent GP per position, as the paper.
            A number ``rho`` in [0, 1]: one GP per replicate shared across positions
            (:class:`~engage.surrogates.exact.shared.SharedPositionGP`, exact engine, fixed
            hyperparameters), so trials at one position inform the others.
        likelihood: ``"gaussian"`` or ``"bernoulli"`` (:func:`make_bernoulli_surrogate`).
        bounds: The ``fitted`` preset's fitting box: the fast engine's basis is sized for its
            lengthscales on the scenario's domain when the surrogate starts.
        noise_variance: ``None`` (default): the preset's. A positive number: the total noise
            variance of the ``paper`` preset instead of Table I's reading of Eq. 4 (``2``;
            ``1`` is the other reading, one noise term for the sum). The Gaussian ``paper``
            preset only: the ``fitted`` preset fits its noise.

    Raises:
        ConfigError: An unknown preset, engine or likelihood (the message lists the valid
            names), a shared model asked of the fast engine, or a Bernoulli likelihood asked of
            another engine than ``fast`` or with a shared model.
    """
    _check_choice("likelihood", likelihood, LIKELIHOODS)
    if likelihood == "bernoulli":
        if position_correlation is not None:
            raise ConfigError(
                f"position_correlation = {position_correlation!r} with likelihood 'bernoulli': "
                "the shared model has a Gaussian likelihood only (valid: None)"
            )
        if noise_variance is not None:
            check_noise_variance(noise_variance, preset, likelihood)
        return make_bernoulli_surrogate(preset, engine)
    _check_choice("preset", preset, PRESETS)
    _check_choice("engine", engine, ENGINES)
    hp = PAPER_HYPERPARAMETERS if preset == "paper" else FITTED_START
    if noise_variance is not None:
        check_noise_variance(noise_variance, preset, likelihood)
        hp = dataclasses.replace(hp, noise_variance=float(noise_variance))
    if position_correlation is not None:
        if engine != "exact":
            raise ConfigError(
                f"position_correlation = {position_correlation!r}: the shared model runs on the "
                "exact engine only (valid engine: exact)"
            )
        return SharedPositionGP(hp, position_correlation=position_correlation)
    if engine == "exact":
        return ExactIncrementalGP(hp)
    # Domain-free specs, resolved in start() for the scenario's domain (or refused there); on
    # the paper's 12 h x 5 m they resolve to exactly PAPER_BASIS and FITTED_BASIS.
    return HilbertGP(hp, basis=PAPER_BASIS_SPEC if preset == "paper" else spec_for_bounds(bounds))


def check_noise_variance(noise_variance: object, preset: str, likelihood: str) -> None:
    """Refuse a noise override that is not a positive number or that its learner cannot take.

    Raises:
        ConfigError: ``noise_variance`` is not a finite number > 0, or is given with the
            ``fitted`` preset (which fits its noise) or the Bernoulli likelihood (which has none).

    Example:
        >>> check_noise_variance(1.0, "paper", "gaussian")
        >>> check_noise_variance(1.0, "fitted", "gaussian")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        engage.system.errors.ConfigError: noise_variance = 1.0 with preset 'fitted': ...: paper)
    """
    check("noise_variance", noise_variance, Real(0, closed="neither"))
    if likelihood == "bernoulli":
        raise ConfigError(
            f"noise_variance = {noise_variance!r} with likelihood 'bernoulli': the probit "
            "likelihood has no noise variance (valid likelihood: gaussian)"
        )
    if preset != "paper":
        raise ConfigError(
            f"noise_variance = {noise_variance!r} with preset {preset!r}: that preset fits its "
            "noise by marginal likelihood (valid preset: paper)"
        )


def make_bernoulli_surrogate(preset: str = "fitted", engine: str = "fast") -> BernoulliHilbertGP:
    """A fresh (unstarted) probit learner for ``preset`` on ``engine``.

    - ``paper``: the paper's kernel (``l_t = l_d = 1``, ``s_t = s_d = 0.5``), zero mean (prior
      success probability 0.5), the Gaussian paper preset's basis
      (:data:`~engage.surrogates.hilbert.sizing.PAPER_BASIS_SPEC`, sized for the scenario's
      domain; :data:`~engage.surrogates.hilbert.basis.PAPER_BASIS` on the paper's).
    - ``fitted``: :data:`~engage.surrogates.hilbert.bernoulli.BERNOULLI_FITTED` (lengthscales
      2.24, latent prior sd 1, zero mean). Despite the name it is *not* refitted (:func:`refit`
      leaves it); the name says its lengthscales are near the Gaussian preset's start and fits
      (about 1.5-2 h and m). Because the lengthscales never move, the basis is sized for them on
      the scenario's domain in :meth:`BernoulliHilbertGP.start`
      (:func:`~engage.surrogates.hilbert.basis.basis_for_lengthscales`; ``M = 29`` on
      12 h x 5 m, largest error of the prior kernel 3e-6) rather than the Gaussian engine's
      :data:`~engage.surrogates.hilbert.basis.FITTED_BASIS`, which resolves the whole fitting box
      (``M = 91``, about 10 times the memory per model) for no benefit here.

    Args:
        preset: ``"paper"`` or ``"fitted"``.
        engine: ``"fast"`` (the Hilbert basis engine), the only engine with a probit likelihood.

    Raises:
        ConfigError: An unknown preset, or an engine other than ``"fast"``.

    Example:
        >>> make_bernoulli_surrogate("paper").basis == PAPER_BASIS_SPEC
        True
        >>> make_bernoulli_surrogate("paper", "exact")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        engage.system.errors.ConfigError: engine 'exact' has no Bernoulli (probit) likelihood; ...
    """
    _check_choice("preset", preset, PRESETS)
    if engine not in BERNOULLI_ENGINES:
        raise ConfigError(
            f"engine {engine!r} has no Bernoulli (probit) likelihood; valid engine for "
            f"likelihood 'bernoulli': {', '.join(BERNOULLI_ENGINES)}"
        )
    if preset == "paper":
        return BernoulliHilbertGP(BERNOULLI_PAPER, basis=PAPER_BASIS_SPEC)
    return BernoulliHilbertGP(BERNOULLI_FITTED)


@dataclass(frozen=True)
class LearnerConfig:
    """Everything that defines a strategy's learner.

    Args:
        preset: ``"paper"`` (Table I, fixed) or ``"fitted"`` (marginal likelihood).
        engine: ``"exact"`` (incremental Cholesky) or ``"fast"`` (reduced-rank, batched).
        likelihood: ``"gaussian"`` (the paper's GP regression on 0/1 outcomes) or
            ``"bernoulli"`` (probit likelihood, assumed-density filtering; fast engine only,
            hyperparameters fixed: see :mod:`engage.surrogates.hilbert.bernoulli`).
        refit_every_days: With the ``fitted`` preset, refit after every this many days.
        bounds: Box bounds of the fit.
        min_trials_to_fit: Models with fewer trials keep their hyperparameters.
        position_correlation: ``None``: independent GPs per position (the paper). A number in
            [0, 1]: the shared model across positions (exact engine, ``paper`` preset).
        noise_variance: ``None``: the preset's. A number > 0: the ``paper`` preset's total noise
            variance (Gaussian likelihood; see :func:`make_surrogate`).
    """

    preset: str = "fitted"
    engine: str = "fast"
    likelihood: str = "gaussian"
    refit_every_days: int = 1
    bounds: HyperparameterBounds = field(default_factory=HyperparameterBounds)
    min_trials_to_fit: int = 10
    position_correlation: float | None = None
    noise_variance: float | None = None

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
        if self.position_correlation is not None:
            check_correlation(self.position_correlation)
            if self.engine != "exact":
                raise ConfigError(
                    f"position_correlation = {self.position_correlation!r} with engine "
                    f"{self.engine!r}: the shared model runs on the exact engine only (valid "
                    "engine: exact)"
                )
        if self.noise_variance is not None:
            check_noise_variance(self.noise_variance, self.preset, self.likelihood)
        check("min_trials_to_fit", self.min_trials_to_fit, Integer(0))
        check("refit_every_days", self.refit_every_days, Integer(1))

    def make_surrogate(self) -> Surrogate:
        """A fresh surrogate for this configuration."""
        return make_surrogate(
            self.preset,
            self.engine,
            self.position_correlation,
            self.likelihood,
            self.bounds,
            self.noise_variance,
        )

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
