"""The constant-cost engine: a reduced-rank Hilbert-space GP (Solin & Särkkä 2020), batched.

Use :class:`HilbertGP` for whole studies (hundreds of replicates x thousands of trials) and
whenever hyperparameters are refitted during a run: one trial costs ``O(M^2)`` per model and a
grid prediction ``O(M^2 + G m_d)``, whatever the number of trials ``n``, all ``B x P`` models
advancing together in a few batched torch operations; a marginal-likelihood refit works from
sufficient statistics, also independent of ``n`` (:func:`fit_hyperparameters`). Use the exact GP
(``engage.surrogates.exact``) as the reference: the Hilbert GP agrees with it only where its basis
matches the lengthscales (:func:`basis_for_lengthscales`). Measured largest errors on the whole
12 h x 5 m domain, n = 2000:

- :data:`PAPER_BASIS` ``(32, 1.5 | 16, 2.0)``, ``M = 48``, at the paper's hyperparameters: mean
  2.0e-6, std 1.4e-6; at fitted hyperparameters it is wrong (up to 0.4 on the mean).
- :data:`FITTED_BASIS` ``(51, 2.67 | 40, 5.0)``, ``M = 91``, for lengthscales in
  :data:`FITTED_BOUNDS` (``[1, 4]`` h and m): at most 5.3e-5 / 6.4e-6 at the corners of the box
  (outputscales 0.5, noise 0.17); below 1e-10 at two typical fits. Outside the box it degrades
  fast, and it also grows with ``s / sigma^2`` (see :func:`basis_for_lengthscales`).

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
(:func:`weight_space_mll`) for any hyperparameters at a cost independent of ``n``.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, fields

import numpy as np
import scipy.optimize
import torch
from numpy.typing import NDArray
from torch import Tensor

from engage.errors import ConfigError, InputDataError
from engage.surrogates import batch_fit
from engage.surrogates.base import PAPER_HYPERPARAMETERS, GPHyperparameters, Surrogate
from engage.surrogates.fitting_bounds import HyperparameterBounds

__all__ = [
    "BasisConfig",
    "BOUNDARY_MARGIN",
    "FITTED_BASIS",
    "FITTED_BOUNDS",
    "FitSummary",
    "HilbertBasis",
    "HilbertGP",
    "PAPER_BASIS",
    "SPECTRAL_CUTOFF",
    "SufficientStatistics",
    "basis_for_lengthscales",
    "fit_hyperparameters",
    "hyperparameter_tensor",
    "weight_space_mll",
]

#: Column order of hyperparameter tensors (``... x 6``): the fields of :class:`GPHyperparameters`.
HYPERPARAMETER_FIELDS = tuple(f.name for f in fields(GPHyperparameters))
_LOG_2PI = math.log(2.0 * math.pi)
_DTYPE = torch.float64


# --------------------------------------------------------------------------------------------
# Basis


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
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ConfigError(f"BasisConfig.{name} = {value!r} must be a positive integer")
        for name in ("c_time", "c_distance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 1.0):
                raise ConfigError(f"BasisConfig.{name} = {value!r} must be a finite number > 1")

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
        if not (math.isfinite(low) and math.isfinite(high) and high > low):
            raise ConfigError(f"{name} bounds ({low}, {high}) must be finite with low < high")
        if not (0.0 < lo <= hi and math.isfinite(hi)):
            raise ConfigError(
                f"{name} lengthscale range [{lo}, {hi}] must satisfy 0 < min <= max < inf"
            )
        half = 0.5 * (high - low)
        big_l = max(half + boundary_margin * hi, 1.2 * half)
        m = math.ceil(round(2.0 * big_l * spectral_cutoff / (math.pi * lo), 9))
        sizes.append((m, round(big_l / half, 6)))
    (m_t, c_t), (m_d, c_d) = sizes
    return BasisConfig(m_time=m_t, c_time=c_t, m_distance=m_d, c_distance=c_d)


#: Basis for the paper's fixed hyperparameters (``l_t = l_d = 1`` on 12 h x 5 m), from
#: ``NOTES-performance.md`` Sec. 3. Measured largest error against the exact GP (n = 2000,
#: whole domain, Table I noise 2): 2.0e-6 on the mean, 1.4e-6 on the std.
PAPER_BASIS = BasisConfig(m_time=32, c_time=1.5, m_distance=16, c_distance=2.0)

#: The lengthscale box :data:`FITTED_BASIS` resolves to 1e-4: the project's default
#: :class:`HyperparameterBounds` (lengthscales in ``[1, 4]`` h and m). A lower bound of 0.5 would
#: need ``M = 374`` basis functions (about 1 GB of posterior square roots for 300 x 3 models),
#: which this engine cannot run at useful speed.
FITTED_BOUNDS = HyperparameterBounds()

#: Basis for hyperparameters fitted within :data:`FITTED_BOUNDS` on the paper's 12 h x 5 m domain:
#: ``(51, 2.67 | 40, 5.0)``, ``M = 91``. Measured largest error against the exact GP (n = 2000,
#: whole domain, outputscales 0.5, noise 0.17) at the four lengthscale corners: 5.3e-5 on the
#: mean, 6.4e-6 on the std; at typical fits (1.47 h, 1.53 m and 1.86 h, 2.94 m) below 1e-10.
FITTED_BASIS = basis_for_lengthscales(
    (0.0, 12.0),
    (0.0, 5.0),
    *FITTED_BOUNDS.time_lengthscale_h,
    *FITTED_BOUNDS.distance_lengthscale_m,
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
        j_t = torch.arange(1, self.m_time + 1, dtype=_DTYPE)
        j_d = torch.arange(1, self.m_distance + 1, dtype=_DTYPE)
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
        log_t = (
            torch.log(s_t) + 0.5 * _LOG_2PI + torch.log(l_t) - 0.5 * (l_t * self.omega_time) ** 2
        )
        log_d = (
            torch.log(s_d)
            + 0.5 * _LOG_2PI
            + torch.log(l_d)
            - 0.5 * (l_d * self.omega_distance) ** 2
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


# --------------------------------------------------------------------------------------------
# Sufficient statistics and the weight-space marginal likelihood


@dataclass(frozen=True)
class SufficientStatistics:
    """Everything the data say about a finite-basis GP, for any hyperparameters.

    Batch shape ``...`` (e.g. ``B x P``), float64 tensors.

    Args:
        basis: The basis the features come from.
        gram: ``Phi^T Phi``, ``... x M x M``.
        phi_y: ``Phi^T y``, ``... x M``.
        phi_one: ``Phi^T 1``, ``... x M``.
        yy: ``y^T y``, ``...``.
        sum_y: ``sum y``, ``...``.
        n: number of trials, ``...``.
    """

    basis: HilbertBasis
    gram: Tensor
    phi_y: Tensor
    phi_one: Tensor
    yy: Tensor
    sum_y: Tensor
    n: Tensor

    @classmethod
    def from_data(cls, basis: HilbertBasis, x: Tensor, y: Tensor) -> SufficientStatistics:
        """Statistics of one model from its trials ``x`` (``n x 2``) and ``y`` (``n``)."""
        x = torch.as_tensor(x, dtype=_DTYPE)
        y = torch.as_tensor(y, dtype=_DTYPE)
        phi = basis.features(x[:, 0], x[:, 1])
        return cls(
            basis=basis,
            gram=phi.T @ phi,
            phi_y=phi.T @ y,
            phi_one=phi.sum(0),
            yy=y @ y,
            sum_y=y.sum(),
            n=torch.tensor(float(len(y)), dtype=_DTYPE),
        )

    @property
    def batch_shape(self) -> torch.Size:
        """The batch shape ``...``."""
        return self.yy.shape

    def flatten(self) -> SufficientStatistics:
        """The same statistics with the batch flattened to one axis ``N``."""
        m = self.basis.n_features
        return SufficientStatistics(
            basis=self.basis,
            gram=self.gram.reshape(-1, m, m),
            phi_y=self.phi_y.reshape(-1, m),
            phi_one=self.phi_one.reshape(-1, m),
            yy=self.yy.reshape(-1),
            sum_y=self.sum_y.reshape(-1),
            n=self.n.reshape(-1),
        )


def hyperparameter_tensor(
    hyperparameters: GPHyperparameters | list[GPHyperparameters] | list[list[GPHyperparameters]],
) -> Tensor:
    """Hyperparameters as a float64 tensor ``... x 6``, columns in :class:`GPHyperparameters` order.

    Example:
        >>> hyperparameter_tensor(PAPER_HYPERPARAMETERS).tolist()
        [1.0, 1.0, 0.5, 0.5, 2.0, 0.0]
    """

    def row(h: GPHyperparameters) -> list[float]:
        return [float(getattr(h, name)) for name in HYPERPARAMETER_FIELDS]

    if isinstance(hyperparameters, GPHyperparameters):
        return torch.tensor(row(hyperparameters), dtype=_DTYPE)
    if hyperparameters and isinstance(hyperparameters[0], GPHyperparameters):
        return torch.tensor([row(h) for h in hyperparameters], dtype=_DTYPE)
    return torch.tensor([[row(h) for h in r] for r in hyperparameters], dtype=_DTYPE)


def _tensor_to_hyperparameters(hp: Tensor) -> GPHyperparameters:
    values = hp.tolist()
    return GPHyperparameters(**dict(zip(HYPERPARAMETER_FIELDS, values, strict=True)))


def weight_space_mll(stats: SufficientStatistics, hp: Tensor) -> Tensor:
    """Exact log marginal likelihood of the finite-basis GP, from sufficient statistics.

    ``log N(y | c 1, Phi Lambda Phi^T + sigma^2 I)`` without forming any ``n x n`` matrix: with
    ``D = Lambda^(1/2)``, ``r = y - c``, ``z = D Phi^T r`` and ``A = I + D Phi^T Phi D / sigma^2``
    (Woodbury and the matrix determinant lemma),

    ``log p = -(r^T r / sigma^2 - z^T A^-1 z / sigma^4) / 2 - (n log sigma^2 + log|A|) / 2
    - n log(2 pi) / 2``,

    with ``r^T r = y^T y - 2 c sum y + c^2 n`` and ``Phi^T r = Phi^T y - c Phi^T 1``. Cost
    ``O(M^3)`` per model, independent of ``n``; differentiable in torch (pass ``hp`` built from
    log-parameters to get gradients in log space).

    Args:
        stats: Statistics with batch shape ``...``.
        hp: Hyperparameters ``... x 6`` (natural scale), broadcastable to the batch.

    Returns:
        ``...`` log marginal likelihoods.
    """
    noise = hp[..., 4]
    c = hp[..., 5]
    scale = torch.exp(0.5 * stats.basis.log_spectral_density(hp))
    m = stats.basis.n_features
    eye = torch.eye(m, dtype=scale.dtype)
    a = eye + scale.unsqueeze(-1) * stats.gram * scale.unsqueeze(-2) / noise[..., None, None]
    chol = torch.linalg.cholesky(a)
    z = scale * (stats.phi_y - c.unsqueeze(-1) * stats.phi_one)
    half = torch.linalg.solve_triangular(chol, z.unsqueeze(-1), upper=False).squeeze(-1)
    quad_w = (half * half).sum(-1)
    rr = stats.yy - 2.0 * c * stats.sum_y + c * c * stats.n
    logdet = 2.0 * torch.log(torch.diagonal(chol, dim1=-2, dim2=-1)).sum(-1)
    return (
        -0.5 * (rr / noise - quad_w / noise**2)
        - 0.5 * (stats.n * torch.log(noise) + logdet)
        - 0.5 * stats.n * _LOG_2PI
    )


def _mll_value_and_grad(
    theta: NDArray[np.float64],
    gram: NDArray[np.float64],
    phi_y: NDArray[np.float64],
    phi_one: NDArray[np.float64],
    yy: float,
    sum_y: float,
    n: float,
    omega: NDArray[np.float64],
    m_time: int,
    eye: Tensor,
) -> tuple[float, NDArray[np.float64]]:
    """Weight-space log marginal likelihood of one model and its analytic gradient.

    ``theta = [log l_t, log l_d, log s_t, log s_d, log sigma^2, c]``. With ``q = log Lambda``,
    ``alpha = A^-1 z``, ``Q = z^T alpha``:

    - ``d/dq_i = alpha_i^2 / (2 sigma^4) - (1 - [A^-1]_ii) / 2``, and ``dq_i/dlog s = 1``,
      ``dq_i/dlog l = 1 - l^2 omega_i^2`` over that input's features;
    - ``d/dlog sigma^2 = r^T r / (2 sigma^2) - (Q + |alpha|^2) / (2 sigma^4) - n / 2
      + (M - tr A^-1) / 2``;
    - ``d/dc = (sum y - c n) / sigma^2 - alpha^T D Phi^T 1 / sigma^4``.

    A numpy closed form rather than torch autograd: for one small model the torch graph's
    per-operation overhead is ~10x the arithmetic.
    """
    l_t, l_d, s_t, s_d, noise = np.exp(theta[:5])
    c = theta[5]
    lt2 = (l_t * omega[:m_time]) ** 2
    ld2 = (l_d * omega[m_time:]) ** 2
    half_log_2pi = 0.5 * _LOG_2PI
    q = np.concatenate(
        [
            np.log(s_t) + half_log_2pi + np.log(l_t) - 0.5 * lt2,
            np.log(s_d) + half_log_2pi + np.log(l_d) - 0.5 * ld2,
        ]
    )
    scale = np.exp(0.5 * q)
    m = len(scale)
    a = scale[:, None] * gram * (scale[None, :] / noise)
    a[np.diag_indices(m)] += 1.0
    # LAPACK through torch (MKL): about 2x OpenBLAS's potrf + trtri at these sizes.
    chol_t, info = torch.linalg.cholesky_ex(torch.from_numpy(a))
    if int(info) != 0:
        raise np.linalg.LinAlgError(f"I + D G D / sigma^2 is not positive definite (info {info})")
    inv_chol = torch.linalg.solve_triangular(chol_t, eye, upper=False).numpy()  # L^-1
    logdet = 2.0 * torch.log(torch.diagonal(chol_t)).sum().item()
    z = scale * (phi_y - c * phi_one)
    half = inv_chol @ z
    alpha = half @ inv_chol  # A^-1 z = L^-T L^-1 z
    quad = half @ half
    rr = yy - 2.0 * c * sum_y + c * c * n
    mll = -0.5 * (rr / noise - quad / noise**2) - 0.5 * (n * math.log(noise) + logdet)
    mll -= 0.5 * n * _LOG_2PI
    diag_inv = (inv_chol * inv_chol).sum(0)
    g_q = 0.5 * alpha * alpha / noise**2 - 0.5 * (1.0 - diag_inv)
    g_t, g_d = g_q[:m_time], g_q[m_time:]
    grad = np.array(
        [
            g_t @ (1.0 - lt2),
            g_d @ (1.0 - ld2),
            g_t.sum(),
            g_d.sum(),
            0.5 * rr / noise
            - 0.5 * (quad + alpha @ alpha) / noise**2
            - 0.5 * n
            + 0.5 * (m - diag_inv.sum()),
            (sum_y - c * n) / noise - alpha @ (scale * phi_one) / noise**2,
        ]
    )
    return float(mll), grad


@dataclass(frozen=True)
class FitSummary:
    """What :func:`fit_hyperparameters` did, per model (batch shape ``N``).

    Args:
        mll_initial: Weight-space log marginal likelihood at the (clipped) starting point.
        mll_final: At the returned hyperparameters (the initial ones where the fit failed).
        converged: The optimiser reported convergence.
        failed: The fit failed (error, non-finite or worse result); the model keeps its initial
            hyperparameters. Models without data are neither fitted nor failed.
        fitted: The model had data and was fitted.
        n_evaluations: Objective evaluations per model.
        seconds: Wall time of the whole call.
        messages: Failure messages, ``(index, message)``.
    """

    mll_initial: NDArray[np.float64]
    mll_final: NDArray[np.float64]
    converged: NDArray[np.bool_]
    failed: NDArray[np.bool_]
    fitted: NDArray[np.bool_]
    n_evaluations: NDArray[np.int64]
    seconds: float
    messages: tuple[tuple[int, str], ...] = ()


def _bounds_array(bounds: HyperparameterBounds) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(low, high)`` in the optimiser's space: log for the five positive ones, linear for c."""
    pairs = [getattr(bounds, name) for name in HYPERPARAMETER_FIELDS]
    low = np.array([float(p[0]) for p in pairs])
    high = np.array([float(p[1]) for p in pairs])
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low <= high)):
        raise ConfigError(f"hyperparameter bounds {bounds} must be finite with low <= high")
    if np.any(low[:5] <= 0.0):
        raise ConfigError(
            f"hyperparameter bounds {bounds}: lengthscales, outputscales and noise "
            "must have positive lower bounds"
        )
    low[:5], high[:5] = np.log(low[:5]), np.log(high[:5])
    return low, high


def fit_hyperparameters(
    stats: SufficientStatistics,
    initial: Tensor,
    bounds: HyperparameterBounds | None = None,
    *,
    min_trials: int = 1,
    max_iterations: int = 200,
    method: str = "batched",
) -> tuple[Tensor, FitSummary]:
    """Maximise :func:`weight_space_mll` per model, within bounds, warm-started from ``initial``.

    Over ``(log l_t, log l_d, log s_t, log s_d, log sigma^2, c)`` with box bounds, on the
    objective ``-log p / n`` and its closed-form gradient (see :func:`_mll_value_and_grad`; it
    agrees with torch autograd of :func:`weight_space_mll`). Each model is optimised on its own:
    one optimiser run on the summed objective of many models converges poorly per model
    (``NOTES-performance.md`` Sec. 4). Two methods:

    - ``"batched"`` (default): :func:`engage.surrogates.batch_fit.fit_batched`, a projected
      Newton method (exact ``6 x 6`` Hessian) run on all fitted models at once in batched torch,
      with per-model steps, line searches and convergence tests and scipy L-BFGS-B's default
      tolerances. It reaches scipy's optimum (final ``log p`` equal within 1e-6, relative) for
      all warm refits measured and 97% of cold fits; the rest are other local optima, as often
      better as worse.
    - ``"scipy"``: one scipy L-BFGS-B run per model (the reference).

    Models with fewer than ``min_trials`` trials keep ``initial``; so does a model whose fit
    raises or cannot be evaluated (e.g. not positive definite at the start), returns non-finite
    values, or ends below its starting likelihood (reported in the summary, never raised).

    Cost (1 thread, n-independent), 300 x 3 models at ``M = 91`` (:data:`FITTED_BASIS`), ~1300
    trials each, 2-core VM: ``"batched"`` 0.9 s cold (from the ``fitted`` preset's start, 6.3
    evaluations per model) and 0.39 s warm (after 80 more trials per replicate, 2.6
    evaluations); ``"scipy"`` 7.3 s cold (30 evaluations) and 4.3 s warm (18).

    Args:
        stats: Statistics with batch shape ``...``.
        initial: Starting hyperparameters ``... x 6`` (clipped into the bounds).
        bounds: Box bounds; default :data:`FITTED_BOUNDS`.
        min_trials: Fit only models with at least this many trials (at least 1).
        max_iterations: Iteration limit per model.
        method: ``"batched"`` or ``"scipy"``.

    Returns:
        ``(hyperparameters ... x 6, summary)``; the summary is over the flattened batch.

    Raises:
        ConfigError: for an unknown ``method`` or invalid bounds.
    """
    if method not in ("batched", "scipy"):
        raise ConfigError(f"unknown fit method {method!r}; valid methods: batched, scipy")
    start_time = time.perf_counter()
    bounds = FITTED_BOUNDS if bounds is None else bounds
    low, high = _bounds_array(bounds)
    natural_low = np.array([float(getattr(bounds, f)[0]) for f in HYPERPARAMETER_FIELDS])
    natural_high = np.array([float(getattr(bounds, f)[1]) for f in HYPERPARAMETER_FIELDS])
    batch_shape = stats.batch_shape
    flat = stats.flatten()
    init = torch.as_tensor(initial, dtype=_DTYPE).expand(*batch_shape, 6).reshape(-1, 6)
    theta0 = init.numpy().copy()
    theta0[:, :5] = np.log(theta0[:, :5])
    theta0 = np.clip(theta0, low, high)
    gram = flat.gram.numpy()
    phi_y, phi_one = flat.phi_y.numpy(), flat.phi_one.numpy()
    yy, sum_y, n = flat.yy.numpy(), flat.sum_y.numpy(), flat.n.numpy()
    omega = stats.basis.omega.numpy()
    m_time = stats.basis.m_time
    eye = torch.eye(stats.basis.n_features, dtype=_DTYPE)
    count = len(n)
    result = init.numpy().copy()
    mll_initial = np.full(count, np.nan)
    mll_final = np.full(count, np.nan)
    converged = np.zeros(count, dtype=bool)
    failed = np.zeros(count, dtype=bool)
    fitted = n >= max(1, min_trials)
    n_evaluations = np.zeros(count, dtype=np.int64)
    messages: list[tuple[int, str]] = []
    box = list(zip(low, high, strict=True))
    index = np.flatnonzero(fitted)
    if method == "batched" and len(index) > 0:
        subset = flat
        if len(index) < count:
            rows = torch.from_numpy(index)
            subset = SufficientStatistics(
                flat.basis,
                *(getattr(flat, f)[rows] for f in ("gram", "phi_y", "phi_one", "yy", "sum_y", "n")),
            )
        fit = batch_fit.fit_batched(
            subset,
            torch.from_numpy(theta0[index]),
            torch.from_numpy(low),
            torch.from_numpy(high),
            max_iterations=max_iterations,
        )
        start_values, final_values = fit.mll_initial.numpy(), fit.mll_final.numpy()
        thetas = fit.theta.numpy().copy()
        mll_initial[index] = np.where(np.isfinite(start_values), start_values, np.nan)
        n_evaluations[index] = fit.n_evaluations.numpy()
        reasons = dict(fit.messages)
        for j in np.flatnonzero(~fit.failed.numpy()):
            start_value, final_value = start_values[j], final_values[j]
            if not (np.all(np.isfinite(thetas[j])) and math.isfinite(final_value)):
                reasons[j] = f"FloatingPointError: non-finite result {thetas[j]}, log p = "
                reasons[j] += str(final_value)
            elif final_value < start_value - 1e-8 * max(1.0, abs(start_value)):
                reasons[j] = f"FloatingPointError: log p fell from {start_value} to {final_value}"
        bad = np.zeros(len(index), dtype=bool)
        bad[list(reasons)] = True
        failed[index] = bad
        messages = [(int(index[j]), reasons[j]) for j in sorted(reasons)]
        good = index[~bad]
        mll_final[index[bad]] = mll_initial[index[bad]]
        mll_final[good] = final_values[~bad]
        converged[good] = fit.converged.numpy()[~bad]
        thetas[:, :5] = np.exp(thetas[:, :5])
        result[good] = np.clip(thetas[~bad], natural_low, natural_high)
    for k in index if method == "scipy" else ():
        args = (gram[k], phi_y[k], phi_one[k], yy[k], sum_y[k], n[k], omega, m_time, eye)
        scale = 1.0 / n[k]

        def objective(theta: NDArray[np.float64], args: tuple = args, scale: float = scale):
            value, grad = _mll_value_and_grad(theta, *args)
            return -value * scale, -grad * scale

        try:
            start_value, _ = _mll_value_and_grad(theta0[k], *args)
            mll_initial[k] = start_value
            opt = scipy.optimize.minimize(
                objective,
                theta0[k],
                jac=True,
                method="L-BFGS-B",
                bounds=box,
                options={"maxiter": max_iterations},
            )
            n_evaluations[k] = opt.nfev
            final_value = -opt.fun / scale
            if not (np.all(np.isfinite(opt.x)) and math.isfinite(final_value)):
                raise FloatingPointError(f"non-finite result {opt.x}, log p = {final_value}")
            if final_value < start_value - 1e-8 * max(1.0, abs(start_value)):
                raise FloatingPointError(f"log p fell from {start_value} to {final_value}")
        except (np.linalg.LinAlgError, ArithmeticError, ValueError, RuntimeError) as err:
            failed[k] = True
            messages.append((int(k), f"{type(err).__name__}: {err}"))
            mll_final[k] = mll_initial[k]
            continue
        theta = opt.x.copy()
        converged[k] = bool(opt.success)
        mll_final[k] = final_value
        theta[:5] = np.exp(theta[:5])
        result[k] = np.clip(theta, natural_low, natural_high)  # exp(log(b)) can overshoot b
    summary = FitSummary(
        mll_initial=mll_initial,
        mll_final=mll_final,
        converged=converged,
        failed=failed,
        fitted=fitted,
        n_evaluations=n_evaluations,
        seconds=time.perf_counter() - start_time,
        messages=tuple(messages),
    )
    return torch.from_numpy(result).reshape(*batch_shape, 6), summary


# --------------------------------------------------------------------------------------------
# The surrogate


class _GridCache:
    """The distance-only part of the grid variance, kept up to date by every observation.

    ``v_g = Phi^d_g Sigma_dd Phi^d_g'`` (``K x G``) for the ``G x m_d`` grid features ``Phi^d``; a
    rank-1 step ``Sigma -= kappa w w'`` (Kalman: ``kappa = 1 / beta``; ADF: ``kappa = beta``) makes
    it ``v -= kappa (Phi^d w_d)^2``, ``O(G m_d)``.
    """

    def __init__(self, distances: NDArray[np.float64], phi_d: Tensor) -> None:
        self.distances = distances
        self.phi_d = phi_d
        self.v: Tensor | None = None

    def rebuild(self, root: Tensor, m_time: int) -> None:
        rows = torch.matmul(self.phi_d, root[:, m_time:, :])
        self.v = (rows * rows).sum(-1)

    def update(self, idx: Tensor, w: Tensor, kappa: Tensor, m_time: int) -> None:
        """Apply ``Sigma -= kappa w w'`` of models ``idx`` to their cached variances."""
        wd_grid = w[:, m_time:] @ self.phi_d.T
        self.v.index_add_(0, idx, wd_grid * wd_grid * (-kappa).unsqueeze(-1))


class _BasisSurrogate(Surrogate):
    """What both weight-space engines share: basis, batch layout, input checks, predictions.

    :class:`HilbertGP` (Gaussian likelihood) and
    :class:`~engage.surrogates.bernoulli.BernoulliHilbertGP` (probit, ADF) keep ``B x P``
    models flattened to ``K = B P`` rows on one :class:`HilbertBasis`, each with a Gaussian
    posterior over the weights kept as ``mean_`` (``mu``, ``K x M``) and a square root
    ``root_`` (``R``, ``K x M x M``, ``Sigma = R R^T``), a constant ``c = hp_[:, 5]`` and the
    distance-grid caches ``_grids``; a subclass learns (``start``, ``observe``) and keeps these
    up to date, and every prediction of the latent ``f = c + phi^T w`` is made here.
    """

    #: Number of distance grids whose variance caches are kept up to date.
    max_cached_grids = 4

    def __init__(
        self,
        hyperparameters: GPHyperparameters = PAPER_HYPERPARAMETERS,
        basis: BasisConfig | None = None,
    ) -> None:
        self.initial_hyperparameters = hyperparameters
        self.basis = basis

    def _start_basis(
        self,
        n_replicates: int,
        n_positions: int,
        time_bounds_h: tuple[float, float],
        distance_bounds_m: tuple[float, float],
    ) -> int:
        """Build the basis, the batch layout and the hyperparameter rows; return ``K``."""
        if n_replicates < 1 or n_positions < 1:
            raise ConfigError(
                f"n_replicates = {n_replicates}, n_positions = {n_positions} must be >= 1"
            )
        h = self.initial_hyperparameters
        config = self.basis
        if config is None:
            config = basis_for_lengthscales(
                time_bounds_h,
                distance_bounds_m,
                h.time_lengthscale_h,
                h.time_lengthscale_h,
                h.distance_lengthscale_m,
                h.distance_lengthscale_m,
            )
        self.basis_ = HilbertBasis(config, time_bounds_h, distance_bounds_m)
        self.n_replicates_ = n_replicates
        self.n_positions_ = n_positions
        k = n_replicates * n_positions
        hp = hyperparameter_tensor(h).expand(k, 6).clone()
        self._check_hyperparameters(hp)
        self.hp_ = hp
        self.n_ = np.zeros(k, dtype=np.int64)
        self._log: list[tuple[NDArray, NDArray, NDArray, NDArray]] = []
        return k

    @staticmethod
    def _check_hyperparameters(hp: Tensor) -> None:
        """Raise :class:`ConfigError` for invalid hyperparameter rows (engines may relax it)."""
        _check_hyperparameters(hp)

    @property
    def n_features(self) -> int:
        """``M = m_t + m_d``, the weight dimension (last axis of :meth:`sample_grid`'s ``z``)."""
        return self.basis_.n_features

    @property
    def n_observations(self) -> NDArray[np.int64]:
        """Number of trials seen by each model, ``B x P``."""
        return self.n_.reshape(self.n_replicates_, self.n_positions_).copy()

    def _check_inside(
        self, name: str, values: NDArray[np.float64], bounds: tuple[float, float], rows: NDArray
    ) -> None:
        ok = np.isfinite(values) & (values >= bounds[0]) & (values <= bounds[1])
        if not np.all(ok):
            k = np.flatnonzero(~ok)[0]
            raise InputDataError(
                f"{name} = {_show(values[k])} (replicate {rows[k]}) must be finite and in "
                f"[{bounds[0]}, {bounds[1]}]"
            )

    def _record_trials(
        self,
        position: NDArray,
        time_h: NDArray,
        distance_m: NDArray,
        y: NDArray,
        active: NDArray,
    ) -> tuple[NDArray[np.int64], NDArray, NDArray, NDArray] | None:
        """Check the active replicates' trials, log and count them; ``None`` if none is active.

        Returns:
            ``(flat model index b P + p, time, distance, y)`` of the active replicates.

        Raises:
            InputDataError: A shape, or an active replicate's position, time, distance or
                outcome, is invalid (nothing is logged then).
        """
        b_count, p_count = self.n_replicates_, self.n_positions_
        arrays = {}
        for name, value in (
            ("position", position),
            ("time_h", time_h),
            ("distance_m", distance_m),
            ("y", y),
            ("active", active),
        ):
            arr = np.asarray(value)
            if arr.shape != (b_count,):
                raise InputDataError(f"{name} has shape {arr.shape}; expected ({b_count},)")
            arrays[name] = arr
        rows = np.flatnonzero(arrays["active"].astype(bool))
        if rows.size == 0:
            return None
        pos = arrays["position"][rows]
        t = arrays["time_h"][rows].astype(np.float64)
        d = arrays["distance_m"][rows].astype(np.float64)
        yv = arrays["y"][rows].astype(np.float64)
        ok = np.isfinite(pos) & (pos >= 0) & (pos < p_count) & (pos == np.floor(pos))
        if not np.all(ok):
            bad = rows[np.flatnonzero(~ok)[0]]
            raise InputDataError(
                f"position = {_show(arrays['position'][bad])} (replicate {bad}) must be an integer "
                f"in [0, {p_count - 1}]"
            )
        self._check_inside("time_h", t, self.basis_.time_bounds, rows)
        self._check_inside("distance_m", d, self.basis_.distance_bounds, rows)
        if not np.all((yv == 0.0) | (yv == 1.0)):
            bad = rows[np.flatnonzero(~((yv == 0.0) | (yv == 1.0)))[0]]
            raise InputDataError(f"y = {_show(arrays['y'][bad])} (replicate {bad}) must be 0 or 1")
        flat = rows * p_count + pos.astype(np.int64)
        self._log.append((flat, t, d, yv))
        self.n_[flat] += 1
        return flat, t, d, yv

    def _grid_inputs(
        self, time_h: NDArray[np.float64], distances_m: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        t = np.array(time_h, dtype=np.float64)
        d = np.array(distances_m, dtype=np.float64)
        if t.shape != (self.n_replicates_,):
            raise InputDataError(f"time_h has shape {t.shape}; expected ({self.n_replicates_},)")
        if d.ndim != 1 or d.size == 0:
            raise InputDataError(f"distances_m has shape {d.shape}; expected (G,) with G >= 1")
        self._check_inside("time_h", t, self.basis_.time_bounds, np.arange(len(t)))
        ok = (
            np.isfinite(d)
            & (d >= self.basis_.distance_bounds[0])
            & (d <= self.basis_.distance_bounds[1])
        )
        if not ok.all():
            k = np.flatnonzero(~ok)[0]
            raise InputDataError(
                f"distances_m[{k}] = {_show(d[k])} must be finite and in "
                f"[{self.basis_.distance_bounds[0]}, {self.basis_.distance_bounds[1]}]"
            )
        return t, d

    # -- prediction ----------------------------------------------------------------------------

    def _grid(self, distances: NDArray[np.float64]) -> _GridCache:
        for grid in self._grids:
            if grid.distances.shape == distances.shape and np.array_equal(
                grid.distances, distances
            ):
                return grid
        grid = _GridCache(
            distances.copy(), self.basis_.distance_features(torch.from_numpy(distances))
        )
        grid.rebuild(self.root_, self.basis_.m_time)
        self._grids.append(grid)
        if len(self._grids) > self.max_cached_grids:
            self._grids.pop(0)
        return grid

    def _grid_mean(self, phi_t: Tensor, grid: _GridCache) -> Tensor:
        b, p, m_t = self.n_replicates_, self.n_positions_, self.basis_.m_time
        mean = self.mean_.reshape(b, p, -1)
        c = self.hp_[:, 5].reshape(b, p, 1)
        time_part = (mean[..., :m_t] * phi_t.unsqueeze(1)).sum(-1, keepdim=True)
        return c + time_part + mean[..., m_t:] @ grid.phi_d.T

    def _grid_moments(self, time_h: NDArray, distances_m: NDArray) -> tuple[Tensor, Tensor]:
        t, d = self._grid_inputs(time_h, distances_m)
        grid = self._grid(d)
        b, p, m, m_t = self.n_replicates_, self.n_positions_, self.n_features, self.basis_.m_time
        phi_t = self.basis_.time_features(torch.from_numpy(t))
        mean = self._grid_mean(phi_t, grid)
        root = self.root_.view(b, p, m, m)
        u = torch.matmul(phi_t.view(b, 1, 1, m_t), root[..., :m_t, :])  # (R_t^T phi^t)^T
        rd_u = torch.matmul(root[..., m_t:, :], u.transpose(-1, -2)).squeeze(-1)
        var = (u * u).sum(-1) + 2.0 * rd_u @ grid.phi_d.T + grid.v.view(b, p, -1)
        return mean, var.clamp_min_(0.0)

    def predict_grid(
        self, time_h: NDArray[np.float64], distances_m: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Posterior mean and latent variance at ``(time_h[b], distances_m[g])``, ``B x P x G``.

        With ``u = R_t^T phi^t(t_b)`` (``R_t``, ``R_d``: the time and distance rows of ``R``),
        ``var_g = |u|^2 + 2 (R_d u) . Phi^d_g + Phi^d_g Sigma_dd Phi^d_g'``, the last term from the
        grid's cache: ``O(M^2 + G m_d)`` per model instead of ``O(G M^2)``.
        """
        mean, var = self._grid_moments(time_h, distances_m)
        return mean.numpy(), var.numpy()

    def _grid_root(self, t: NDArray[np.float64], grid: _GridCache) -> tuple[Tensor, Tensor]:
        """``phi^t(t_b)`` (``B x m_t``) and ``Phi_g R`` (``B x P x G x M``)."""
        b, p, m_t = self.n_replicates_, self.n_positions_, self.basis_.m_time
        phi_t = self.basis_.time_features(torch.from_numpy(t))
        root = self.root_.reshape(b, p, self.n_features, self.n_features)
        time_rows = torch.matmul(phi_t.reshape(b, 1, 1, m_t), root[..., :m_t, :])
        dist_rows = torch.matmul(grid.phi_d, root[..., m_t:, :])
        return phi_t, time_rows + dist_rows

    def joint_grid(
        self, time_h: NDArray[np.float64], distances_m: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Mean ``B x P x G`` and joint covariance ``Phi_g Sigma Phi_g^T`` (``B x P x G x G``)."""
        t, d = self._grid_inputs(time_h, distances_m)
        grid = self._grid(d)
        phi_t, rows = self._grid_root(t, grid)
        cov = rows @ rows.transpose(-1, -2)
        return self._grid_mean(phi_t, grid).numpy(), cov.numpy()

    def sample_grid(
        self,
        time_h: NDArray[np.float64],
        distances_m: NDArray[np.float64],
        z: NDArray[np.float64] | Tensor,
    ) -> NDArray[np.float64]:
        """Joint posterior draws on the grid, in weight space: ``f = c + Phi_g (mu + R z)``.

        Args:
            time_h: ``B`` times.
            distances_m: ``G`` distances.
            z: standard normals ``... x B x P x M`` (any leading sample axes), supplied by the
                caller so the draw is reproducible from its generator.

        Returns:
            ``... x B x P x G`` draws of the latent ``f``.
        """
        t, d = self._grid_inputs(time_h, distances_m)
        grid = self._grid(d)
        b, p, m, m_t = self.n_replicates_, self.n_positions_, self.n_features, self.basis_.m_time
        z_t = torch.as_tensor(z, dtype=_DTYPE)
        if z_t.shape[-3:] != (b, p, m):
            raise InputDataError(f"z has shape {tuple(z_t.shape)}; expected (..., {b}, {p}, {m})")
        root = self.root_.reshape(b, p, m, m)
        weights = self.mean_.reshape(b, p, m) + (root @ z_t.unsqueeze(-1)).squeeze(-1)
        phi_t = self.basis_.time_features(torch.from_numpy(t))
        c = self.hp_[:, 5].reshape(b, p, 1)
        time_part = (weights[..., :m_t] * phi_t.unsqueeze(1)).sum(-1, keepdim=True)
        return (c + time_part + weights[..., m_t:] @ grid.phi_d.T).numpy()

    def _point_features(self, x: NDArray[np.float64]) -> Tensor:
        x = np.array(x, dtype=np.float64)
        b, p = self.n_replicates_, self.n_positions_
        if x.ndim != 4 or x.shape[:2] != (b, p) or x.shape[-1] != 2:
            raise InputDataError(f"x has shape {x.shape}; expected ({b}, {p}, n, 2)")
        for col, name, bounds in (
            (0, "time_h", self.basis_.time_bounds),
            (1, "distance_m", self.basis_.distance_bounds),
        ):
            v = x[..., col]
            ok = np.isfinite(v) & (v >= bounds[0]) & (v <= bounds[1])
            if not ok.all():
                bad = np.argwhere(~ok)[0]
                raise InputDataError(
                    f"x[{', '.join(map(str, bad))}, {col}] = {_show(v[tuple(bad)])} ({name}, "
                    f"replicate {bad[0]}) must be finite and in [{bounds[0]}, {bounds[1]}]"
                )
        xt = torch.from_numpy(x)
        return self.basis_.features(xt[..., 0], xt[..., 1])

    def _point_mean_rows(self, x: NDArray[np.float64]) -> tuple[Tensor, Tensor]:
        phi = self._point_features(x)
        b, p, m = self.n_replicates_, self.n_positions_, self.n_features
        mean = self.hp_[:, 5].reshape(b, p, 1) + (phi @ self.mean_.reshape(b, p, m, 1)).squeeze(-1)
        rows = phi @ self.root_.reshape(b, p, m, m)
        return mean, rows

    def predict_points(
        self, x: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Marginal mean and latent variance at ``x`` (``B x P x n x 2``): ``B x P x n`` each."""
        mean, rows = self._point_mean_rows(x)
        return mean.numpy(), (rows * rows).sum(-1).numpy()

    def joint_points(
        self, x: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Joint posterior at ``x`` (``B x P x q x 2``): mean ``B x P x q``, cov ``B x P x q x q``.

        ``cov = (Phi R)(Phi R)^T`` per model.
        """
        mean, rows = self._point_mean_rows(x)
        return mean.numpy(), (rows @ rows.transpose(-1, -2)).numpy()

    def _trial_log(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Every trial so far as ``(model index, time, distance, y)`` arrays, in order."""
        raise NotImplementedError

    def training_data(
        self, replicate: int, position: int
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The trials of model ``(replicate, position)``, in order: ``x`` ``n x 2``, ``y`` ``n``."""
        if not (0 <= replicate < self.n_replicates_ and 0 <= position < self.n_positions_):
            raise InputDataError(
                f"(replicate, position) = ({replicate}, {position}) must lie in "
                f"[0, {self.n_replicates_ - 1}] x [0, {self.n_positions_ - 1}]"
            )
        if not self._log:
            return np.zeros((0, 2)), np.zeros(0)
        flat, t, d, yv = self._trial_log()
        sel = flat == replicate * self.n_positions_ + position
        return np.stack([t[sel], d[sel]], axis=1), yv[sel].copy()


class HilbertGP(_BasisSurrogate):
    """``B x P`` reduced-rank additive GPs in weight space (Solin & Särkkä 2020), batched.

    Per model, features ``phi(t, d) = [phi^t(t), phi^d(d)]`` (see the module docstring) and prior
    ``w ~ N(0, Lambda)``; the posterior ``N(mu, Sigma)`` is kept as ``mu`` and a square root
    ``R`` (``Sigma = R R^T``), updated per trial by Potter's square-root (Kalman) step

    ``a = R^T phi``, ``beta = sigma^2 + a^T a``, ``w = R a = Sigma phi``,
    ``mu += w (y - c - phi^T mu) / beta``,
    ``R -= w a^T / (beta + sqrt(sigma^2 beta))``,

    which is ``Sigma -= w w^T / beta``, Eqs 5-6 of the paper in weight space. Predictions are
    ``mean = c + phi^T mu`` and ``var = |R^T phi|^2``; on a distance grid at one time per replicate
    they cost ``O(M^2 + G m_d)`` per model (:meth:`predict_grid`, with the per-grid cache
    :class:`_GridCache`) instead of ``O(G M^2)``.
    Thompson samples are ``Phi_g (mu + R z)`` (:meth:`sample_grid`).

    The sufficient statistics (``Phi^T Phi`` ...) are accumulated lazily from the trial log, in
    large batched chunks, when :meth:`sufficient_statistics`, :meth:`set_hyperparameters` or
    :meth:`fit` need them; the posterior is then rebuilt exactly (a Cholesky of
    ``I + D Phi^T Phi D / sigma^2``, ``D = Lambda^(1/2)``).

    Cost per batched step (B = 300, P = 3, G = 51, 1 thread, 2-core VM): observe + predict_grid
    about 4-5 ms with :data:`PAPER_BASIS` (``M = 48``), 14 ms at ``M = 80`` and 80 ms with
    :data:`FITTED_BASIS` (``M = 187``, memory-bound: R alone is 250 MB); :meth:`sample_grid`
    1.3 ms / 36 ms. Thread settings are the caller's (one thread per process is fastest here).

    Args:
        hyperparameters: Initial hyperparameters of every model (kept as
            ``initial_hyperparameters``; :meth:`hyperparameters` returns the current ones).
        basis: Basis size; default :func:`basis_for_lengthscales` for the initial lengthscales
            (fixed at those values), computed in :meth:`start`. Use :data:`FITTED_BASIS` (or size
            one for your bounds) before calling :meth:`fit`.

    Example:
        >>> import numpy as np
        >>> gp = HilbertGP(basis=PAPER_BASIS)
        >>> gp.start(2, 3, (0.0, 12.0), (0.0, 5.0))
        >>> gp.observe(np.array([0, 2]), np.array([1.0, 6.0]), np.array([2.0, 3.0]),
        ...            np.array([1.0, 0.0]), np.array([True, True]))
        >>> mean, var = gp.predict_grid(np.array([1.0, 6.0]), np.linspace(0.0, 5.0, 51))
        >>> mean.shape, gp.n_observations.tolist()
        ((2, 3, 51), [[1, 0, 0], [0, 0, 1]])
        >>> bool(mean[0, 0, 20] > 0.0), bool(abs(mean[0, 1, 20]) < 1e-12)
        (True, True)
    """

    # -- lifecycle -----------------------------------------------------------------------

    def start(
        self,
        n_replicates: int,
        n_positions: int,
        time_bounds_h: tuple[float, float],
        distance_bounds_m: tuple[float, float],
    ) -> None:
        """Create empty models (the prior) for ``n_replicates x n_positions``."""
        k = self._start_basis(n_replicates, n_positions, time_bounds_h, distance_bounds_m)
        m = self.basis_.n_features
        self.gram_ = torch.zeros(k, m, m, dtype=_DTYPE)
        self.phi_y_ = torch.zeros(k, m, dtype=_DTYPE)
        self.phi_one_ = torch.zeros(k, m, dtype=_DTYPE)
        self.yy_ = torch.zeros(k, dtype=_DTYPE)
        self.sum_y_ = torch.zeros(k, dtype=_DTYPE)
        self._n_flushed = 0
        self._grids: list[_GridCache] = []
        self._rebuild_posterior(from_prior=True)

    # -- learning --------------------------------------------------------------------------

    def observe(
        self,
        position: NDArray[np.int64],
        time_h: NDArray[np.float64],
        distance_m: NDArray[np.float64],
        y: NDArray[np.float64],
        active: NDArray[np.bool_],
    ) -> None:
        """Add trial ``(time_h[b], distance_m[b]) -> y[b]`` to model ``(b, position[b])``.

        Inactive replicates are left unchanged (and their values not checked). One Potter step
        per active replicate, all replicates in a few batched operations.

        Raises:
            InputDataError: An active replicate's position, time, distance or outcome is invalid.
        """
        trials = self._record_trials(position, time_h, distance_m, y, active)
        if trials is None:
            return
        flat, t, d, yv = trials
        idx = torch.from_numpy(flat)
        phi = self.basis_.features(torch.from_numpy(t), torch.from_numpy(d))
        y_t = torch.from_numpy(yv)
        hp = self.hp_.index_select(0, idx)
        noise, c = hp[:, 4], hp[:, 5]
        # Potter steps in blocks of ~1 MB of R, so each block stays in cache across its passes.
        m = self.basis_.n_features
        block = max(8, (1 << 17) // (m * m))
        ws, betas = [], []
        for start in range(0, len(flat), block):
            sl = slice(start, start + block)
            root = self.root_.index_select(0, idx[sl])
            a = torch.bmm(phi[sl].unsqueeze(1), root)  # (R^T phi)^T
            w = torch.bmm(root, a.transpose(1, 2))  # Sigma phi
            beta = noise[sl] + (a * a).sum((1, 2))
            gamma = 1.0 / (beta + torch.sqrt(noise[sl] * beta))
            root.baddbmm_(w * gamma[:, None, None], a, alpha=-1.0)
            self.root_.index_copy_(0, idx[sl], root)
            ws.append(w.squeeze(-1))
            betas.append(beta)
        w = torch.cat(ws) if len(ws) > 1 else ws[0]
        inv_beta = 1.0 / (torch.cat(betas) if len(betas) > 1 else betas[0])
        resid = y_t - c - (phi * self.mean_.index_select(0, idx)).sum(-1)
        self.mean_.index_add_(0, idx, w * (resid * inv_beta).unsqueeze(-1))
        m_time = self.basis_.m_time
        for grid in self._grids:
            grid.update(idx, w, inv_beta, m_time)

    def sufficient_statistics(self) -> SufficientStatistics:
        """The sufficient statistics of every model (batch ``B x P``), brought up to date."""
        self._flush()
        b, p, m = self.n_replicates_, self.n_positions_, self.basis_.n_features
        return SufficientStatistics(
            basis=self.basis_,
            gram=self.gram_.reshape(b, p, m, m),
            phi_y=self.phi_y_.reshape(b, p, m),
            phi_one=self.phi_one_.reshape(b, p, m),
            yy=self.yy_.reshape(b, p),
            sum_y=self.sum_y_.reshape(b, p),
            n=torch.from_numpy(self.n_.astype(np.float64)).reshape(b, p),
        )

    def _flush(self) -> None:
        """Fold the trials logged since the last flush into the sufficient statistics."""
        pending = self._log[self._n_flushed :]
        if not pending:
            return
        flat = np.concatenate([p[0] for p in pending])
        t = np.concatenate([p[1] for p in pending])
        d = np.concatenate([p[2] for p in pending])
        yv = np.concatenate([p[3] for p in pending])
        self._log[self._n_flushed :] = [(flat, t, d, yv)]
        self._n_flushed = len(self._log)
        order = np.argsort(flat, kind="stable")
        models, starts, counts = np.unique(flat[order], return_index=True, return_counts=True)
        y_t = torch.from_numpy(yv[order])
        idx = torch.from_numpy(flat[order])
        phi = self.basis_.features(torch.from_numpy(t[order]), torch.from_numpy(d[order]))
        # Phi_k^T Phi_k per model on its contiguous block of sorted rows: compute-bound GEMMs
        # instead of a memory-bound scatter of n outer products.
        for k, start, count in zip(models.tolist(), starts.tolist(), counts.tolist(), strict=True):
            block = phi[start : start + count]
            self.gram_[k].addmm_(block.T, block)
        self.phi_y_.index_add_(0, idx, phi * y_t.unsqueeze(-1))
        self.phi_one_.index_add_(0, idx, phi)
        self.yy_.index_add_(0, idx, y_t * y_t)
        self.sum_y_.index_add_(0, idx, y_t)

    def _rebuild_posterior(self, *, from_prior: bool = False) -> None:
        """Rebuild ``R`` and ``mu`` exactly from the statistics, ``O(M^3)`` per model.

        With ``A_v = I + D G D / sigma^2 = L L^T``: ``Sigma = D A_v^-1 D = (D L^-T)(D L^-T)^T`` and
        ``mu = Sigma (Phi^T y - c Phi^T 1) / sigma^2``.
        """
        k, m = self.hp_.shape[0], self.basis_.n_features
        scale = torch.exp(0.5 * self.basis_.log_spectral_density(self.hp_))
        if from_prior:
            self.root_ = torch.diag_embed(scale)
            self.mean_ = torch.zeros(k, m, dtype=_DTYPE)
        else:
            self._flush()
            noise, c = self.hp_[:, 4], self.hp_[:, 5]
            a = scale.unsqueeze(-1) * self.gram_ * (scale / noise.unsqueeze(-1)).unsqueeze(-2)
            a.diagonal(dim1=-2, dim2=-1).add_(1.0)
            chol = torch.linalg.cholesky(a)
            eye = torch.eye(m, dtype=_DTYPE).expand(k, m, m)
            inv_chol_t = torch.linalg.solve_triangular(chol, eye, upper=False).transpose(-1, -2)
            self.root_ = (scale.unsqueeze(-1) * inv_chol_t).contiguous()
            rhs = (self.phi_y_ - c.unsqueeze(-1) * self.phi_one_) / noise.unsqueeze(-1)
            tmp = torch.bmm(self.root_.transpose(-1, -2), rhs.unsqueeze(-1))
            self.mean_ = torch.bmm(self.root_, tmp).squeeze(-1)
        for grid in self._grids:
            grid.rebuild(self.root_, self.basis_.m_time)

    # -- hyperparameters ---------------------------------------------------------------------

    def hyperparameters(self) -> list[list[GPHyperparameters]]:
        """Current hyperparameters, ``[replicate][position]``."""
        hp = self.hp_.reshape(self.n_replicates_, self.n_positions_, 6)
        return [
            [_tensor_to_hyperparameters(hp[b, p]) for p in range(hp.shape[1])]
            for b in range(hp.shape[0])
        ]

    def set_hyperparameters(self, hyperparameters: list[list[GPHyperparameters]]) -> None:
        """Replace every model's hyperparameters and rebuild the posteriors from the statistics."""
        hp = hyperparameter_tensor(hyperparameters)
        if hp.shape != (self.n_replicates_, self.n_positions_, 6):
            raise ConfigError(
                f"hyperparameters have shape {tuple(hp.shape[:2])}; expected "
                f"({self.n_replicates_}, {self.n_positions_}) [replicate][position]"
            )
        self._set_hyperparameter_tensor(hp.reshape(-1, 6))

    def _set_hyperparameter_tensor(self, hp: Tensor) -> None:
        self._check_hyperparameters(hp)
        self.hp_ = hp.clone()
        self._rebuild_posterior()

    def fit(self, bounds: HyperparameterBounds | None = None, *, min_trials: int = 1) -> FitSummary:
        """Refit every model that has data by weight-space marginal likelihood, then rebuild.

        Warm-started from the current hyperparameters (:func:`fit_hyperparameters`). A model
        whose fit fails keeps its hyperparameters; a warning names how many and which. All models
        are fitted at once (the batched Newton method of :func:`fit_hyperparameters`). Cost for
        300 x 3 models with :data:`FITTED_BASIS` (~1300 trials each, 1 thread): 1.2 s cold and
        0.66 s warm after a day's data, the posterior rebuild included.

        Args:
            bounds: Box bounds; default :data:`FITTED_BOUNDS`. Warns if they reach lengthscales
                the basis does not resolve.
            min_trials: Fit only models with at least this many trials.

        Returns:
            The :class:`FitSummary` (batch flattened to ``B * P``, index ``b * P + p``).
        """
        bounds = FITTED_BOUNDS if bounds is None else bounds
        (lo_t, hi_t), (lo_d, hi_d) = self.basis_.supported_lengthscales()
        bt, bd = bounds.time_lengthscale_h, bounds.distance_lengthscale_m
        slack = 1.0 - 1e-9
        if (
            bt[0] < lo_t * slack
            or bt[1] > hi_t / slack
            or bd[0] < lo_d * slack
            or (bd[1] > hi_d / slack)
        ):
            warnings.warn(
                f"lengthscale bounds time {bt}, distance {bd} exceed what the basis "
                f"{self.basis_.config} resolves well (time [{lo_t:.3g}, {hi_t:.3g}], "
                f"distance [{lo_d:.3g}, {hi_d:.3g}]); size it with basis_for_lengthscales",
                RuntimeWarning,
                stacklevel=2,
            )
        stats = self.sufficient_statistics().flatten()
        hp, summary = fit_hyperparameters(stats, self.hp_, bounds, min_trials=min_trials)
        if summary.failed.any():
            where = [divmod(int(i), self.n_positions_) for i in np.flatnonzero(summary.failed)]
            warnings.warn(
                f"hyperparameter fit failed for {len(where)} model(s) (replicate, position) "
                f"{where[:10]}{' ...' if len(where) > 10 else ''}; they keep their previous "
                f"hyperparameters. First error: {summary.messages[0][1]}",
                RuntimeWarning,
                stacklevel=2,
            )
        self._set_hyperparameter_tensor(hp)
        return summary

    def _trial_log(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        self._flush()
        return self._log[0] if len(self._log) == 1 else self._consolidate()

    def _consolidate(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        merged = tuple(np.concatenate([p[i] for p in self._log]) for i in range(4))
        self._log = [merged]
        self._n_flushed = 1
        return merged


def _show(value: object) -> str:
    """A value as a message shows it: ``nan``, ``12.5``, ``3`` (not ``np.float64(12.5)``)."""
    return repr(value.item() if isinstance(value, np.generic) else value)


def _check_hyperparameters(hp: Tensor) -> None:
    """Raise :class:`ConfigError` unless lengthscales, outputscales, noise > 0 and all finite."""
    if not bool(torch.isfinite(hp).all()) or bool((hp[..., :5] <= 0).any()):
        bad = hp[~torch.isfinite(hp).all(-1) | (hp[..., :5] <= 0).any(-1)][0].tolist()
        raise ConfigError(
            f"hyperparameters {dict(zip(HYPERPARAMETER_FIELDS, bad, strict=True))} must be "
            "finite, with positive lengthscales, outputscales and noise variance"
        )
