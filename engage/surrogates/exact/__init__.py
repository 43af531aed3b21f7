"""The exact engines: GP regression by a Cholesky factor grown one row per trial.

Which to use:

- :class:`~engage.surrogates.exact.independent.ExactIncrementalGP` -- one exact GP per
  (replicate, position), the paper's model; the reference engine.
- :class:`~engage.surrogates.exact.shared.SharedPositionGP` -- one exact GP per replicate across
  positions, so trials at one position inform the others.
- :mod:`engage.surrogates.exact.cholesky` -- the one-GP core both are built on.
"""

from engage.surrogates.exact.cholesky import NumericalWarning
from engage.surrogates.exact.independent import ExactIncrementalGP
from engage.surrogates.exact.shared import SharedPositionGP

__all__ = ["ExactIncrementalGP", "NumericalWarning", "SharedPositionGP"]
