"""The hyperparameters of one additive time + distance GP, and the paper's values (Table I).

Use :class:`GPHyperparameters` wherever hyperparameters are passed around (every engine, the
GPyTorch reference, the fits); :data:`PAPER_HYPERPARAMETERS` is Table I of the paper, and
:data:`HYPERPARAMETER_FIELDS` the column order of hyperparameter arrays (``... x 6``). The
surrogate interface (:mod:`engage.surrogates.base`) re-exports all three.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

__all__ = ["HYPERPARAMETER_FIELDS", "PAPER_HYPERPARAMETERS", "GPHyperparameters"]


@dataclass(frozen=True)
class GPHyperparameters:
    """Hyperparameters of one additive time + distance GP.

    Args:
        time_lengthscale_h: ``l_t``, RBF lengthscale along time of day (hours).
        distance_lengthscale_m: ``l_d``, RBF lengthscale along distance (metres).
        time_outputscale: ``s_t = alpha_1 sigma_f^2``, variance of the time component.
        distance_outputscale: ``s_d = alpha_2 sigma_f^2``, variance of the distance component.
        noise_variance: ``sigma^2``, Gaussian observation noise variance.
        mean_constant: ``c``, the constant prior mean.
    """

    time_lengthscale_h: float = 1.0
    distance_lengthscale_m: float = 1.0
    time_outputscale: float = 0.5
    distance_outputscale: float = 0.5
    noise_variance: float = 2.0
    mean_constant: float = 0.0


#: Table I of the paper: sigma_f^2 = 0.5, l = 1, sigma_n^2 = 1, alpha_1 = alpha_2 = 1, zero mean.
#: Eq. 4 places the noise term sigma_n^2 inside *each* component kernel, so with
#: alpha_1 = alpha_2 = 1 the sum K = K_t + K_d carries a total noise variance 2 sigma_n^2 = 2.
PAPER_HYPERPARAMETERS = GPHyperparameters()

#: Column order of hyperparameter arrays and tensors (``... x 6``): the fields of
#: :class:`GPHyperparameters`.
HYPERPARAMETER_FIELDS = tuple(f.name for f in fields(GPHyperparameters))
