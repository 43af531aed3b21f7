"""Surrogates: the robot's knowledge, one additive time + distance GP per (replicate, position).

Which to use:

- :class:`ExactIncrementalGP` -- exact GP regression (paper Eqs 5-6), updated by appending one
  Cholesky row per trial: O(n^2) per update and per grid prediction. The reference engine; use it
  for single runs, for validation, and wherever exactness matters more than speed.
- :class:`HilbertGP` -- the constant-cost engine: a reduced-rank Hilbert-space GP whose cost per
  trial does not grow with n, batched over replicates (torch). Matches the exact GP within 1e-4 on
  the scenario's domain for lengthscales in its basis' range and signal-to-noise ratios of the
  fits engage makes (the paper's and the fitted presets'; at the fitting box's extreme corner,
  signal/noise variance 200 on 600 duplicated trials, the gap measured 5e-4): the presets size
  the basis for each scenario's domain from a domain-free :class:`BasisSpec` (a world that
  would need more than 192 basis functions is refused). Use it for studies.
- :class:`SharedPositionGP` -- one exact GP per replicate across positions, with the kernel
  ``(s_t k_t + s_d k_d) (rho + (1 - rho) [p = p'])``: what is seen at one position informs the
  others (``rho = 0`` is the paper's independent models).
- :class:`BernoulliHilbertGP` -- a probit (Bernoulli-likelihood) learner on the same basis,
  updated by assumed-density filtering: the alternative to regressing 0/1 outcomes.
- :class:`SurrogateModel` -- either of them as a BoTorch ``Model`` (acquisition functions run
  unchanged).
- :mod:`engage.surrogates.reference` -- the GPyTorch ``ExactGP`` every engine is tested against.
- :func:`refit` (:mod:`engage.surrogates.fitting`) -- refit any engine's hyperparameters by
  marginal likelihood within :class:`HyperparameterBounds` (default :data:`DEFAULT_BOUNDS`).

Pick them by name with :func:`make_surrogate` or :class:`LearnerConfig` (``preset`` x ``engine``
x ``likelihood``).

Layout, one concept per module: :mod:`~engage.surrogates.base` (the interface and its checked
base), :mod:`~engage.surrogates.checks` (the one error contract), :mod:`~engage.surrogates.bounds`,
:mod:`~engage.surrogates.exact` (Cholesky engines), :mod:`~engage.surrogates.hilbert` (basis
engines), :mod:`~engage.surrogates.fitting` (every fit), :mod:`~engage.surrogates.presets`.
"""

from engage.surrogates.base import Surrogate
from engage.surrogates.botorch_model import SurrogateModel
from engage.surrogates.bounds import DEFAULT_BOUNDS, HyperparameterBounds
from engage.surrogates.exact import ExactIncrementalGP, NumericalWarning, SharedPositionGP
from engage.surrogates.fitting import refit
from engage.surrogates.hilbert import (
    FITTED_BASIS,
    PAPER_BASIS,
    PAPER_BASIS_SPEC,
    BasisConfig,
    BasisSpec,
    BernoulliHilbertGP,
    HilbertGP,
    spec_for_bounds,
)
from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS, GPHyperparameters
from engage.surrogates.presets import (
    ENGINES,
    FITTED_START,
    PRESETS,
    LearnerConfig,
    make_bernoulli_surrogate,
    make_surrogate,
)

__all__ = [
    "DEFAULT_BOUNDS",
    "ENGINES",
    "FITTED_BASIS",
    "FITTED_START",
    "PAPER_BASIS",
    "PAPER_BASIS_SPEC",
    "PAPER_HYPERPARAMETERS",
    "PRESETS",
    "BasisConfig",
    "BasisSpec",
    "BernoulliHilbertGP",
    "ExactIncrementalGP",
    "GPHyperparameters",
    "HilbertGP",
    "HyperparameterBounds",
    "LearnerConfig",
    "NumericalWarning",
    "SharedPositionGP",
    "Surrogate",
    "SurrogateModel",
    "make_bernoulli_surrogate",
    "make_surrogate",
    "refit",
    "spec_for_bounds",
]
