"""Box bounds on the GP hyperparameters for marginal-likelihood fitting.

Use :class:`HyperparameterBounds` whenever hyperparameters are *fitted* (by
:func:`engage.surrogates.fitting.refit`, whichever the engine): every engine fits
inside the same box, so fits are comparable across engines. The paper's fixed preset
(:data:`engage.surrogates.hyperparameters.PAPER_HYPERPARAMETERS`) is *not* required to lie inside
it -- its total noise variance of 2 is far above anything a fit on 0/1 outcomes should return.

Why the default box looks the way it does:

- **Noise** ``sigma^2 in [0.01, 1]``. Outcomes are Bernoulli, so the residual variance around the
  success probability ``p`` is ``p (1 - p) <= 0.25``; fits on this kind of data land near 0.17. The
  upper bound 1 leaves room above 0.25; the lower bound 0.01 stops the fit from interpolating 0/1
  outcomes with a near-noiseless GP (which also ruins the conditioning of ``K + sigma^2 I``).
- **Outputscales** ``s_t, s_d in [1e-3, 2]``. The latent ``f`` models a probability, so its prior
  standard deviation need not exceed about 1.4; the small lower bound lets a fit switch a
  component (almost) off without the log-parameter running away to ``-inf``.
- **Lengthscales** ``l_t in [1, 4]`` h, ``l_d in [1, 4]`` m. Features narrower than an hour or a
  metre cannot be resolved from a few dozen approaches a day. Measured on the paper scenario
  (paper-mixed, fitted preset, 40 replicates x 30 days, 120 models per day): after day 10 the
  99th percentiles are 3.5 h and 2.4 m, and by day 30 every fit lies in [1, 1.9] h x [1, 2.4] m
  (medians 1.47 h, 1.53 m); only the first days' fits, on a handful of trials and with
  outputscales near 0, run to long lengthscales (where a component is almost constant anyway).
  Bounded lengthscales are also what the reduced-rank (HSGP) basis engine needs: its number of
  basis functions is set by the smallest lengthscale and its boundary factor by the largest.
  Its ``FITTED_BASIS`` (M = 91) resolves this box to 1e-4 (5.3e-5 at the worst corner,
  measured); the earlier box [1, 10] needed M = 187 (issue 7), and a lower bound of 0.5 would
  need M = 374 (:mod:`engage.surrogates.hilbert.basis`).
  Every engine fits in the same box, so fitted results are comparable across engines.
- **Constant mean** ``c in [-1, 2]``. A prior mean for a probability has no business far outside
  ``[0, 1]``; the box is a little wider so the optimum is not pinned at 0 or 1.

Example:
    >>> from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS
    >>> bounds = HyperparameterBounds()
    >>> bounds.contains(PAPER_HYPERPARAMETERS)
    False
    >>> bounds.clip(PAPER_HYPERPARAMETERS).noise_variance
    1.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from engage.surrogates.hyperparameters import GPHyperparameters
from engage.system.errors import ConfigError

__all__ = ["DEFAULT_BOUNDS", "HyperparameterBounds"]

_POSITIVE = (
    "time_lengthscale_h",
    "distance_lengthscale_m",
    "time_outputscale",
    "distance_outputscale",
    "noise_variance",
)


@dataclass(frozen=True)
class HyperparameterBounds:
    """Closed intervals ``(lower, upper)`` for each field of :class:`GPHyperparameters`.

    Field names match :class:`~engage.surrogates.hyperparameters.GPHyperparameters` one for one.

    Args:
        time_lengthscale_h: bounds on ``l_t`` (hours).
        distance_lengthscale_m: bounds on ``l_d`` (metres).
        time_outputscale: bounds on ``s_t``.
        distance_outputscale: bounds on ``s_d``.
        noise_variance: bounds on ``sigma^2``.
        mean_constant: bounds on ``c``.

    Raises:
        ConfigError: if an interval is empty, not finite, or (for the positive parameters) does
            not lie above 0.
    """

    time_lengthscale_h: tuple[float, float] = (1.0, 4.0)
    distance_lengthscale_m: tuple[float, float] = (1.0, 4.0)
    time_outputscale: tuple[float, float] = (1e-3, 2.0)
    distance_outputscale: tuple[float, float] = (1e-3, 2.0)
    noise_variance: tuple[float, float] = (0.01, 1.0)
    mean_constant: tuple[float, float] = (-1.0, 2.0)

    def __post_init__(self) -> None:
        for field in fields(self):
            lower, upper = getattr(self, field.name)
            if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
                raise ConfigError(
                    f"{field.name} = ({lower!r}, {upper!r}) must be finite with lower < upper"
                )
            if field.name in _POSITIVE and lower <= 0.0:
                raise ConfigError(f"{field.name} = ({lower!r}, {upper!r}) must have lower > 0")

    def contains(self, hyperparameters: GPHyperparameters) -> bool:
        """Whether every field of ``hyperparameters`` lies in its closed interval."""
        return all(
            lower <= getattr(hyperparameters, name) <= upper
            for name, (lower, upper) in self.items()
        )

    def clip(self, hyperparameters: GPHyperparameters, margin: float = 0.0) -> GPHyperparameters:
        """Move each field of ``hyperparameters`` into its interval.

        Args:
            hyperparameters: the values to clip.
            margin: keep this fraction of each interval's width clear of both ends (a value
                exactly on the bound of a sigmoid-transformed constraint has an infinite raw
                parameter, so fitting starts a little inside).

        Returns:
            The clipped hyperparameters.
        """
        clipped = {}
        for name, (lower, upper) in self.items():
            pad = margin * (upper - lower)
            clipped[name] = min(
                max(float(getattr(hyperparameters, name)), lower + pad), upper - pad
            )
        return GPHyperparameters(**clipped)

    def items(self) -> list[tuple[str, tuple[float, float]]]:
        """``(field name, (lower, upper))`` for every hyperparameter, in declaration order."""
        return [(field.name, getattr(self, field.name)) for field in fields(self)]


#: The default box, as documented in this module: the one every fit uses unless told otherwise,
#: and the box :data:`~engage.surrogates.hilbert.basis.FITTED_BASIS` is sized for.
DEFAULT_BOUNDS = HyperparameterBounds()
