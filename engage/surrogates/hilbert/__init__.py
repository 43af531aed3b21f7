"""The reduced-rank engines: GPs as Bayesian linear regression on a Hilbert-space basis.

Which to use:

- :class:`~engage.surrogates.hilbert.gaussian.HilbertGP` -- the constant-cost Gaussian engine
  for studies (Kalman steps, sufficient statistics for refits).
- :class:`~engage.surrogates.hilbert.bernoulli.BernoulliHilbertGP` -- a probit learner on the
  same basis, updated by assumed-density filtering.
- :mod:`engage.surrogates.hilbert.basis` -- sizing a basis (:func:`basis_for_lengthscales`,
  :data:`PAPER_BASIS`, :data:`FITTED_BASIS`) and its features.
- :mod:`engage.surrogates.hilbert.sizing` -- a domain-free :class:`BasisSpec`, resolved for each
  scenario's domain when an engine starts (how the presets size their bases).
- :mod:`engage.surrogates.hilbert.statistics` -- the sufficient statistics a fit works from.
- :mod:`engage.surrogates.hilbert.engine` -- the base both engines share.
"""

from engage.surrogates.hilbert.basis import (
    FITTED_BASIS,
    PAPER_BASIS,
    BasisConfig,
    HilbertBasis,
    basis_for_lengthscales,
)
from engage.surrogates.hilbert.bernoulli import BernoulliHilbertGP
from engage.surrogates.hilbert.gaussian import HilbertGP
from engage.surrogates.hilbert.sizing import PAPER_BASIS_SPEC, BasisSpec, spec_for_bounds
from engage.surrogates.hilbert.statistics import SufficientStatistics, hyperparameter_tensor

__all__ = [
    "FITTED_BASIS",
    "PAPER_BASIS",
    "PAPER_BASIS_SPEC",
    "BasisConfig",
    "BasisSpec",
    "BernoulliHilbertGP",
    "HilbertBasis",
    "HilbertGP",
    "SufficientStatistics",
    "basis_for_lengthscales",
    "hyperparameter_tensor",
    "spec_for_bounds",
]
