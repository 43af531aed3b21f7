"""The Hilbert-space basis of the reduced-rank engines: its sizing, features and spectral density.

Use :func:`basis_for_lengthscales` to size a basis for a range of lengthscales,
:data:`PAPER_BASIS` for the paper's fixed hyperparameters and :data:`FITTED_BASIS` for
hyperparameters fitted in the default box :data:`~engage.surrogates.bounds.DEFAULT_BOUNDS`;
:class:`HilbertBasis` evaluates the features on a domain, and :func:`log_spectral_density` is the
one formula of the prior weight variances that the engines and the marginal-likelihood fits share.
The Hilbert GP agrees with the exact GP only where its basis matches the lengthscales. Measured
largest errors on the whole 12 h x 5 m domain, n = 2000:

- :data:`PAPER_BASIS` ``(32, 1.5 | 16, 2.0)``, ``M = 48``, at the paper's hyperparameters: mean
  2.0e-6, std 1.4e-6; at fitted hyperparameters it is wrong (up to 0.4 on the mean).
- :data:`FITTED_BASIS` ``(51, 2.67 | 40, 5.0)``, ``M = 91``, for lengthscales in
  :data:`~engage.surrogates.bounds.DEFAULT_BOUNDS` (``[1, 4]`` h and m): at most 5.3e-5 / 6.4e-6
  at the corners of the box (outputscales 0.5, noise 0.17); below 1e-10 at two typical fits.
  Outside the box it degrades fast, and it also grows with ``s / sigma^2`` (see
  :func:`basis_for_lengthscales`).

The model. Each 1-D RBF component ``k(x, x') = s exp(-(x - x')^2 / (2 l^2))`` is approximated on
``[centre - L, centre + L]`` (``L = c x`` half the domain's range) by the Laplacian's Dirichlet
eigenfunctions and the RBF spectral density ``S``:

``phi_j(x) = L^(-1/2) sin(pi j (x - centre + L) / (2 L))``,  ``lambda_j = (pi j / (2 L))^2``,

``S(omega) = s sqrt(2 pi) l exp(-l^2 omega^2 / 2)``,  ``k(x, x') ~ sum_j S(sqrt(lambda_j))
phi_j(x) phi_j(x')``.

The additive GP ``f(t, d) = c + f_t(t) + f_d(d)`` is then Bayesian linear regression on the
concatenated features ``phi(t, d) = [phi^t(t) (m_t), phi^d(d) (m_d)]`` (``M = m_t + m_d``; additive,
not a tensor product) with prior weights ``w ~ N(0, Lambda)``, ``Lambda = diag(S)``. With ``Phi``
the ``n x M`` feature matrix the posterior is

``A = Phi^T Phi / sigma^2 + Lambda^-1``,  ``Sigma = A^-1``,  ``mu = Sigma Phi^T (y - c) / sigma^2``,

and predictions are ``mean(x) = c + phi(x)^T mu``, ``var(x) = phi(x)^T Sigma phi(x)``. The basis
does not depend on the hyperparameters, so the sufficient statistics ``Phi^T Phi``, ``Phi^T y``,
``Phi^T 1``, ``y^T y``, ``sum y``, ``n`` give the posterior and the marginal likelihood
(:func:`engage.surrogates.fitting.mll.weight_space_mll`) for any hyperparameters at a cost
independent of ``n``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from engage.surrogates.bounds import DEFAULT_BOUNDS
from engage.system.errors import ConfigError
from engage.system.validation import Integer, Pair, Real, check

#: What a range of lengthscales takes: ``0 < min <= max < inf``.
LENGTHSCALE_RANGE = Pair(Real(0, closed="neither"), strict=False)

__all__ = [
    "BOUNDARY_MARGIN",
    "DTYPE",
    "FITTED_BASIS",
    "HALF_LOG_2PI",
    "PAPER_BASIS",
    "SPECTRAL_CUTOFF",
    "BasisConfig",
    "HilbertBasis",
    "basis_for_lengthscales",
    "log_spectral_density",
]

#: The dtype of every tensor of the Hilbert engines and their fits.
DTYPE = torch.float64
#: ``log(2 pi) / 2``.
HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def log_spectral_density(
    log_outputscale: Tensor, log_lengthscale: Tensor, l_omega_sq: Tensor
) -> Tensor:
    """``log S(omega) = log s + log(2 pi) / 2 + log l - l^2 omega^2 / 2``, the RBF's log density.

    The one formula of the log prior weight variances ``log Lambda``, shared by the engines
    (:meth:`HilbertBasis.log_spectral_density`) and the batched fits
    (:mod:`engage.surrogates.fitting.mll`), which already hold ``log s``, ``log l`` and
    ``(l omega)^2``.

    Args:
        log_outputscale: ``log s``, broadcastable against the frequencies.
        log_lengthscale: ``log l``, likewise.
        l_omega_sq: ``(l omega_j)^2`` per frequency.

    Returns:
        ``log S(omega_j)``, the broadcast shape.
    """
    return log_outputscale + HALF_LOG_2PI + log_lengthscale - 0.5 * l_omega_sq


@dataclass(frozen=True)
class BasisConfig:
    """Size of the Hilbert-space basis: ``m`` eigenfunctions and boundary factor ``c`` per input.

    The box of each input is ``[centre - L, centre + L]`` with ``L = c x (half the domain range)``.
    ``c`` must leave room for the largest lengthscale beyond the domain (the approximation is
    forced to 0 at the box edges), and ``m`` must resolve the smallest lengthscale (the highest
    frequency is ``omega_m = pi m / (2 L)``): see :func:`basis_for_lengthscales`.

    Args:
        m_time: ``m_t``, number of time eigenfunctions.
        c_time: ``c_t > 1``, boundary factor along time.
        m_distance: ``m_d``, number of distance eigenfunctions.
        c_distance: ``c_d > 1``, boundary factor along distance.
    """

    m_time: int
    c_time: float
    m_distance: int
    c_distance: float

    def __post_init__(self) -> None:
        for name in ("m_time", "m_distance"):
            check(f"BasisConfig.{name}", getattr(self, name), Integer(1))
        for name in ("c_time", "c_distance"):
            check(f"BasisConfig.{name}", getattr(self, name), Real(1, closed="neither"))

    @property
    def n_features(self) -> int:
        """``M = m_t + m_d``, the length of the feature vector."""
        return self.m_time + self.m_distance


#: Lengthscale room and spectral reach of :func:`basis_for_lengthscales` (measured, see there).
BOUNDARY_MARGIN = 2.5
SPECTRAL_CUTOFF = 5.0


def basis_for_lengthscales(
    time_bounds: tuple[float, float],
    distance_bounds: tuple[float, float],
    min_lengthscale_t: float,
    max_lengthscale_t: float,
    min_lengthscale_d: float,
    max_lengthscale_d: float,
    *,
    boundary_margin: float = BOUNDARY_MARGIN,
    spectral_cutoff: float = SPECTRAL_CUTOFF,
) -> BasisConfig:
    """Size a basis for lengthscales in ``[min, max]`` along each input.

    Two rules per input, with ``S`` half the domain range:

    - the box extends ``boundary_margin`` largest lengthscales beyond the domain:
      ``L = S + boundary_margin x l_max``, ``c = L / S`` (at least 1.2);
    - the highest frequency reaches ``spectral_cutoff / l_min``, where the RBF spectral density
      has fallen to ``exp(-spectral_cutoff^2 / 2)`` of its peak:
      ``m = ceil(2 L spectral_cutoff / (pi l_min))``.

    The two errors separate. Measured against the exact GP (n = 2000 Bernoulli outcomes, whole
    12 h x 5 m domain, outputscale 0.5, noise 0.17), the mean error from truncation is 2e-3 /
    5e-5 / 1.5e-7 at ``l_min omega_m`` = 4 / 5 / 6, and from the boundary 3e-3 / 4e-5 / 1e-7 at a
    margin of 1.8 / 2.4 / 3.0 ``l_max`` (std errors are ~10x smaller). The defaults (2.5, 5.0)
    therefore meet 1e-4 over the whole range, with the outputscale at most ~0.5; the error grows
    with ``s / sigma^2`` (2e-3 at ``s = 2``, ``sigma^2 = 0.01``, ``l = 1``). PyMC's
    ``approx_hsgp_hyperparams`` (``c = max(3.2 l_max / S, 1.2)``, ``m = 1.75 c S / l_min``, i.e. a
    cutoff of 2.75) is only "adequate": ~0.2 on the mean at ``l = 1``.

    Args:
        time_bounds: ``(t0, t1)``, the time domain (hours).
        distance_bounds: ``(d0, d1)``, the distance domain (metres).
        min_lengthscale_t: Smallest time lengthscale to represent.
        max_lengthscale_t: Largest time lengthscale to represent.
        min_lengthscale_d: Smallest distance lengthscale to represent.
        max_lengthscale_d: Largest distance lengthscale to represent.
        boundary_margin: Largest lengthscales of room between the domain and the box edge.
        spectral_cutoff: ``l_min omega_m``, how far into the spectral tail the basis reaches.

    Returns:
        The :class:`BasisConfig`.

    Raises:
        ConfigError: If a domain is empty or a lengthscale range is not ``0 < min <= max``.

    Example:
        >>> basis_for_lengthscales((0.0, 12.0), (0.0, 5.0), 1.0, 1.0, 1.0, 1.0)
        BasisConfig(m_time=28, c_time=1.416667, m_distance=16, c_distance=2.0)
        >>> basis_for_lengthscales((0.0, 12.0), (0.0, 5.0), 0.5, 10.0, 0.5, 10.0).n_features
        374
    """
    sizes = []
    for name, (low, high), lo, hi in (
        ("time", time_bounds, min_lengthscale_t, max_lengthscale_t),
        ("distance", distance_bounds, min_lengthscale_d, max_lengthscale_d),
    ):
        check(f"{name} bounds", (low, high), Pair(Real()))
        check(f"{name} lengthscale range", (lo, hi), LENGTHSCALE_RANGE)
        half = 0.5 * (high - low)
        big_l = max(half + boundary_margin * hi, 1.2 * half)
        m = math.ceil(round(2.0 * big_l * spectral_cutoff / (math.pi * lo), 9))
        sizes.append((m, round(big_l / half, 6)))
    (m_t, c_t), (m_d, c_d) = sizes
    return BasisConfig(m_time=m_t, c_time=c_t, m_distance=m_d, c_distance=c_d)


#: Basis for the paper's fixed hyperparameters (``l_t = l_d = 1`` on 12 h x 5 m). Measured largest
#: error against the exact GP (n = 2000, whole domain, Table I noise 2): 2.0e-6 on the mean,
#: 1.4e-6 on the std.
PAPER_BASIS = BasisConfig(m_time=32, c_time=1.5, m_distance=16, c_distance=2.0)

#: Basis for hyperparameters fitted within :data:`~engage.surrogates.bounds.DEFAULT_BOUNDS`
#: (lengthscales in ``[1, 4]`` h and m) on the paper's 12 h x 5 m domain: ``(51, 2.67 | 40, 5.0)``,
#: ``M = 91``. A lower bound of 0.5 would need ``M = 374`` basis functions (about 1 GB of posterior
#: square roots for 300 x 3 models). Measured largest error against the exact GP (n = 2000,
#: whole domain, outputscales 0.5, noise 0.17) at the four lengthscale corners: 5.3e-5 on the
#: mean, 6.4e-6 on the std; at typical fits (1.47 h, 1.53 m and 1.86 h, 2.94 m) below 1e-10.
FITTED_BASIS = basis_for_lengthscales(
    (0.0, 12.0),
    (0.0, 5.0),
    *DEFAULT_BOUNDS.time_lengthscale_h,
    *DEFAULT_BOUNDS.distance_lengthscale_m,
)


class HilbertBasis:
    """The Laplacian eigenbasis of one :class:`BasisConfig` on a time x distance domain.

    Args:
        config: Number of functions and boundary factors.
        time_bounds: ``(t0, t1)`` hours.
        distance_bounds: ``(d0, d1)`` metres.

    Attributes:
        omega: ``M`` frequencies ``sqrt(lambda_j)``: ``m_t`` time ones, then ``m_d`` distance ones.
        time_half_width: ``L_t``; ``distance_half_width``: ``L_d``.
    """

    def __init__(
        self,
        config: BasisConfig,
        time_bounds: tuple[float, float],
        distance_bounds: tuple[float, float],
    ) -> None:
        self.config = config
        self.time_bounds = (float(time_bounds[0]), float(time_bounds[1]))
        self.distance_bounds = (float(distance_bounds[0]), float(distance_bounds[1]))
        for name, (low, high) in (("time", self.time_bounds), ("distance", self.distance_bounds)):
            if not (math.isfinite(low) and math.isfinite(high) and high > low):
                raise ConfigError(f"{name} bounds ({low}, {high}) must be finite with low < high")
        self.m_time = config.m_time
        self.m_distance = config.m_distance
        self.n_features = config.n_features
        self.time_centre = 0.5 * (self.time_bounds[0] + self.time_bounds[1])
        self.distance_centre = 0.5 * (self.distance_bounds[0] + self.distance_bounds[1])
        self.time_half_width = config.c_time * 0.5 * (self.time_bounds[1] - self.time_bounds[0])
        self.distance_half_width = (
            config.c_distance * 0.5 * (self.distance_bounds[1] - self.distance_bounds[0])
        )
        j_t = torch.arange(1, self.m_time + 1, dtype=DTYPE)
        j_d = torch.arange(1, self.m_distance + 1, dtype=DTYPE)
        self.omega_time = math.pi * j_t / (2.0 * self.time_half_width)
        self.omega_distance = math.pi * j_d / (2.0 * self.distance_half_width)
        self.omega = torch.cat([self.omega_time, self.omega_distance])

    def time_features(self, t: Tensor) -> Tensor:
        """``phi^t(t)``: ``... -> ... x m_t``."""
        shift = (t - self.time_centre + self.time_half_width).unsqueeze(-1)
        return torch.sin(shift * self.omega_time) / math.sqrt(self.time_half_width)

    def distance_features(self, d: Tensor) -> Tensor:
        """``phi^d(d)``: ``... -> ... x m_d``."""
        shift = (d - self.distance_centre + self.distance_half_width).unsqueeze(-1)
        return torch.sin(shift * self.omega_distance) / math.sqrt(self.distance_half_width)

    def features(self, t: Tensor, d: Tensor) -> Tensor:
        """``phi(t, d) = [phi^t(t), phi^d(d)]``: ``... -> ... x M``."""
        return torch.cat([self.time_features(t), self.distance_features(d)], dim=-1)

    def log_spectral_density(self, hp: Tensor) -> Tensor:
        """``log Lambda``, the log prior weight variances: ``... x 6 -> ... x M``.

        ``log S(omega_j) = log s + log(2 pi) / 2 + log l - l^2 omega_j^2 / 2`` with the time
        ``(l_t, s_t)`` for the first ``m_t`` features and ``(l_d, s_d)`` for the rest.
        """
        l_t, l_d, s_t, s_d = hp[..., 0:1], hp[..., 1:2], hp[..., 2:3], hp[..., 3:4]
        log_t = log_spectral_density(torch.log(s_t), torch.log(l_t), (l_t * self.omega_time) ** 2)
        log_d = log_spectral_density(
            torch.log(s_d), torch.log(l_d), (l_d * self.omega_distance) ** 2
        )
        return torch.cat([log_t, log_d], dim=-1)

    def supported_lengthscales(
        self, *, boundary_margin: float = BOUNDARY_MARGIN, spectral_cutoff: float = SPECTRAL_CUTOFF
    ) -> tuple[tuple[float, float], tuple[float, float]]:
        """Lengthscale ranges ``((lo_t, hi_t), (lo_d, hi_d))`` this basis resolves.

        The inverse of :func:`basis_for_lengthscales`'s rules: ``l_min = 2 L cutoff / (pi m)``,
        ``l_max = (L - S) / margin``.
        """
        out = []
        for m, big_l, (low, high) in (
            (self.m_time, self.time_half_width, self.time_bounds),
            (self.m_distance, self.distance_half_width, self.distance_bounds),
        ):
            half = 0.5 * (high - low)
            out.append(
                (2.0 * big_l * spectral_cutoff / (math.pi * m), (big_l - half) / boundary_margin)
            )
        return out[0], out[1]
