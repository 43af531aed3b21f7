"""Batched marginal-likelihood fits of the Hilbert-space GP's hyperparameters, in torch.

:func:`engage.surrogates.hsgp.fit_hyperparameters` fits, per model, the six hyperparameters

``theta = [log l_t, log l_d, log s_t, log s_d, log sigma^2, c]``

by maximising the weight-space log marginal likelihood ``log p`` computed from sufficient
statistics (:func:`~engage.surrogates.hsgp.weight_space_mll`). A study refits 900 models
(300 replicates x 3 positions) every simulated day. This module fits all of them at once:

- :func:`mll_value_and_grad_batched`: ``log p`` and its closed-form gradient for ``K`` models in a
  few batched torch operations (the formulas of ``hsgp._mll_value_and_grad``), ``O(K M^3)``;
- :func:`mll_value_grad_and_hessian_batched`: the same plus the exact ``6 x 6`` Hessian, for one
  more ``M^3`` product per model;
- :func:`fit_batched`: a batched projected Newton method (or BFGS) with box constraints and
  Armijo backtracking in lockstep on ``f = -log p / n``, whose batch shrinks as models converge.

Each model is still optimised on its own (its own step, line search, curvature and convergence
test, scipy L-BFGS-B's default tolerances); only the arithmetic is shared.

Measured (1 thread, 2-core VM shared with other work; 300 x 3 models at ``M = 91``,
:data:`~engage.surrogates.hsgp.FITTED_BASIS`, 1235-1422 trials per model from a smooth success
surface): a cold fit from :data:`~engage.surrogates.presets.FITTED_START` takes 0.9 s
(6.3 evaluations per model) against 7.3 s for one scipy L-BFGS-B per model (29.9); a warm refit
after 80 more trials per replicate 0.39 s (2.6) against 4.3 s (18.2). The final ``log p`` equals
scipy's within 1e-6 (relative) for all warm fits and 97% of cold ones; the others are different
local optima, as often better as worse (cold: 1.2% lower, 1.7% higher, at most 1.3e-3
relative). The evaluations themselves bound the speed: about 0.1 ms per model at ``M = 91`` (one
Cholesky and one inverse), so BFGS (``hessian="bfgs"``: 23 warm / 39 cold evaluations, 3.4 s /
6.3 s) is hardly faster than scipy; Newton needs a fifth of the evaluations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from torch import Tensor

if TYPE_CHECKING:
    from engage.surrogates.hsgp import SufficientStatistics

__all__ = [
    "FTOL",
    "BatchFitResult",
    "fit_batched",
    "mll_value_and_grad_batched",
    "mll_value_grad_and_hessian_batched",
]

_DTYPE = torch.float64
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
_N_THETA = 6

#: Relative-decrease tolerance of :func:`fit_batched`: scipy L-BFGS-B's default
#: ``factr = 1e7`` times the float64 machine epsilon.
FTOL = 1e7 * 2.220446049250313e-16

#: Models per batched linear-algebra call. A chunk of ``32 x 91 x 91`` float64 matrices (2 MB)
#: stays in a core's L2 cache; one call over all 900 models is about 2x slower (memory-bound).
_CHUNK = 32

#: Floor on ``log Lambda_j``: ``Lambda^-1`` enters the factorised matrix, and below ``e^-600`` a
#: feature's prior variance is already 0 to double precision (``A_jj = 1 + Lambda_j G_jj /
#: sigma^2``); the floor keeps ``Lambda^-1`` and products of ``Lambda^(1/2)`` finite and normal.
_LOG_LAMBDA_MIN = -600.0


def _value_and_grad_chunk(
    theta: Tensor,
    gram: Tensor,
    phi_y: Tensor,
    phi_one: Tensor,
    yy: Tensor,
    sum_y: Tensor,
    n: Tensor,
    omega: Tensor,
    m_time: int,
    hessian: bool = False,
) -> tuple[Tensor, Tensor, Tensor, Tensor | None]:
    """:func:`mll_value_and_grad_batched` on one chunk; ``gram`` is a copy and is overwritten.

    Factorises ``B = Phi^T Phi + sigma^2 Lambda^-1 = sigma^2 D^-1 A D^-1`` rather than ``A``: the
    same Cholesky up to the diagonal scaling (to rounding), without the two scaling passes over
    ``M x M``. Then ``log|A| = log|B| + sum q - M log sigma^2``, ``A^-1 = sigma^2 D^-1 B^-1 D^-1``
    and ``alpha = A^-1 z = sigma^2 D^-1 B^-1 Phi^T r``.
    """
    m = gram.shape[-1]
    count = theta.shape[0]
    eye = torch.eye(m, dtype=_DTYPE)
    log_noise = theta[:, 4]
    noise = torch.exp(log_noise)
    c = theta[:, 5]
    lt2 = (torch.exp(theta[:, 0:1]) * omega[:m_time]) ** 2
    ld2 = (torch.exp(theta[:, 1:2]) * omega[m_time:]) ** 2
    q = torch.cat(
        [
            theta[:, 2:3] + _HALF_LOG_2PI + theta[:, 0:1] - 0.5 * lt2,
            theta[:, 3:4] + _HALF_LOG_2PI + theta[:, 1:2] - 0.5 * ld2,
        ],
        dim=-1,
    ).clamp_min(_LOG_LAMBDA_MIN)  # q = log Lambda
    inv_lam = torch.exp(-q)
    b = gram
    b.diagonal(dim1=-2, dim2=-1).add_(noise.unsqueeze(-1) * inv_lam)
    chol, info = torch.linalg.cholesky_ex(b)
    ok = info == 0
    if not bool(ok.all()):
        chol = torch.where(ok[:, None, None], chol, eye)  # placeholders, discarded below
    log_diag = torch.log(torch.diagonal(chol, dim1=-2, dim2=-1))
    logdet = 2.0 * log_diag.sum(-1) + q.sum(-1) - m * log_noise  # log|A|
    phi_r = phi_y - c.unsqueeze(-1) * phi_one  # Phi^T r
    if hessian:
        b_inv = torch.cholesky_inverse(chol)
        u = (b_inv @ phi_r.unsqueeze(-1)).squeeze(-1)  # B^-1 Phi^T r
        b_inv_diag = torch.diagonal(b_inv, dim1=-2, dim2=-1)
    else:
        inv_chol = torch.linalg.solve_triangular(chol, eye, upper=False)  # L_B^-1
        half = (inv_chol @ phi_r.unsqueeze(-1)).squeeze(-1)
        u = (half.unsqueeze(-2) @ inv_chol).squeeze(-2)
        b_inv_diag = inv_chol.square().sum(-2)
    scale = torch.exp(0.5 * q)  # D = Lambda^(1/2)
    noise_ = noise.unsqueeze(-1)
    alpha = noise_ * u / scale  # A^-1 z
    quad = noise * (phi_r * u).sum(-1)  # z^T A^-1 z
    diag_inv = noise_ * b_inv_diag * inv_lam  # [A^-1]_ii
    rr = yy - 2.0 * c * sum_y + c * c * n
    noise2 = noise * noise
    value = -0.5 * (rr / noise - quad / noise2) - 0.5 * (n * log_noise + logdet) - n * _HALF_LOG_2PI
    g_q = 0.5 * alpha * alpha / noise2.unsqueeze(-1) - 0.5 * (1.0 - diag_inv)
    g_t, g_d = g_q[:, :m_time], g_q[:, m_time:]
    alpha2 = (alpha * alpha).sum(-1)
    z1 = scale * phi_one  # D Phi^T 1
    z1_alpha = (z1 * alpha).sum(-1)
    grad = torch.stack(
        [
            (g_t * (1.0 - lt2)).sum(-1),
            (g_d * (1.0 - ld2)).sum(-1),
            g_t.sum(-1),
            g_d.sum(-1),
            0.5 * rr / noise
            - 0.5 * (quad + alpha2) / noise2
            - 0.5 * n
            + 0.5 * (m - diag_inv.sum(-1)),
            (sum_y - c * n) / noise - z1_alpha / noise2,
        ],
        dim=-1,
    )
    ok = ok & torch.isfinite(value) & torch.isfinite(grad).all(-1)
    value = torch.where(ok, value, -math.inf)
    grad = torch.where(ok.unsqueeze(-1), grad, math.nan)
    if not hessian:
        return value, grad, ok, None
    # -- the Hessian, from A^-1 = sigma^2 D^-1 B^-1 D^-1 (see mll_value_grad_and_hessian_batched)
    inv_scale = torch.sqrt(noise_) / scale
    a_inv = b_inv.mul_(inv_scale.unsqueeze(-1)).mul_(inv_scale.unsqueeze(-2))
    jac = torch.zeros(count, m, 5, dtype=_DTYPE)  # dq/d(log l_t, log l_d, log s_t, log s_d), 1
    jac[:, :m_time, 0] = 1.0 - lt2
    jac[:, m_time:, 1] = 1.0 - ld2
    jac[:, :m_time, 2] = 1.0
    jac[:, m_time:, 3] = 1.0
    jac[:, :, 4] = 1.0
    squares = a_inv.square() @ jac  # (A^-1 o A^-1) [J, 1]
    rhs = torch.cat(
        [alpha.unsqueeze(-1) * jac[:, :, :4], alpha.unsqueeze(-1), z1.unsqueeze(-1)], -1
    )
    products = a_inv @ rhs  # A^-1 [alpha o J, alpha, D Phi^T 1]
    jac = jac[:, :, :4]
    a_inv_alpha, beta = products[:, :, 4], products[:, :, 5]
    row_squares = squares[:, :, 4]  # [A^-2]_ii
    alpha_s = alpha / noise2.unsqueeze(-1)
    # H_qq J = alpha o (A^-1 (alpha o J)) / sigma^4 + (A^-1 o A^-1) J / 2 - diag(v) J
    v = 0.5 * (alpha * alpha_s + diag_inv)
    h_qj = alpha_s.unsqueeze(-1) * products[:, :, :4] + 0.5 * squares[:, :, :4]
    h_qj -= v.unsqueeze(-1) * jac
    hess = torch.empty(count, _N_THETA, _N_THETA, dtype=_DTYPE)
    hess[:, :4, :4] = jac.mT @ h_qj
    hess[:, 0, 0] -= 2.0 * (g_t * lt2).sum(-1)  # d^2 q / d(log l)^2 = -2 l^2 omega^2
    hess[:, 1, 1] -= 2.0 * (g_d * ld2).sum(-1)
    h_q_noise = -alpha_s * a_inv_alpha + 0.5 * (diag_inv - row_squares)
    h_q_c = -beta * alpha_s
    hess[:, :4, 4] = (jac * h_q_noise.unsqueeze(-1)).sum(-2)
    hess[:, :4, 5] = (jac * h_q_c.unsqueeze(-1)).sum(-2)
    vv = rr - (quad + alpha2) / noise  # |C^-1 r|^2 sigma^4
    hess[:, 4, 4] = (
        -0.5 * vv / noise
        + (alpha_s * a_inv_alpha).sum(-1)
        + 0.5 * (row_squares.sum(-1) - diag_inv.sum(-1))
    )
    beta_alpha = (beta * alpha).sum(-1)
    hess[:, 4, 5] = -((sum_y - c * n) - (z1_alpha + beta_alpha) / noise) / noise
    hess[:, 5, 5] = -(n - (z1 * beta).sum(-1) / noise) / noise
    hess[:, 4:, :4] = hess[:, :4, 4:].mT
    hess[:, 5, 4] = hess[:, 4, 5]
    ok = ok & torch.isfinite(hess).all((-2, -1))
    return value, grad, ok, hess


def _evaluate(
    theta: Tensor,
    stats: tuple[Tensor, ...],
    omega: Tensor,
    m_time: int,
    index: Tensor | None,
    chunk_size: int,
    hessian: bool,
) -> tuple[Tensor, Tensor, Tensor, Tensor | None]:
    """Chunked evaluation of :func:`_value_and_grad_chunk` over ``K`` models."""
    theta = torch.as_tensor(theta, dtype=_DTYPE)
    count = theta.shape[0]
    value = torch.empty(count, dtype=_DTYPE)
    grad = torch.empty(count, _N_THETA, dtype=_DTYPE)
    ok = torch.empty(count, dtype=torch.bool)
    hess = torch.empty(count, _N_THETA, _N_THETA, dtype=_DTYPE) if hessian else None
    for start in range(0, count, chunk_size):
        part = slice(start, min(start + chunk_size, count))
        rows = torch.arange(part.start, part.stop) if index is None else index[part]
        v, g, o, h = _value_and_grad_chunk(
            theta[part], *(t[rows] for t in stats), omega, m_time, hessian
        )
        value[part], grad[part], ok[part] = v, g, o
        if hess is not None and h is not None:
            hess[part] = h
    return value, grad, ok, hess


def mll_value_and_grad_batched(
    theta: Tensor,
    gram: Tensor,
    phi_y: Tensor,
    phi_one: Tensor,
    yy: Tensor,
    sum_y: Tensor,
    n: Tensor,
    omega: Tensor,
    m_time: int,
    *,
    index: Tensor | None = None,
    chunk_size: int = _CHUNK,
) -> tuple[Tensor, Tensor, Tensor]:
    """Weight-space log marginal likelihoods of ``K`` models and their closed-form gradients.

    ``theta = [log l_t, log l_d, log s_t, log s_d, log sigma^2, c]`` per model. With
    ``q = log Lambda`` (``q_i = log s + log(2 pi) / 2 + log l - l^2 omega_i^2 / 2`` with that
    input's ``(l, s)``), ``D = Lambda^(1/2)``, ``r = y - c``, ``z = D Phi^T r``,
    ``A = I + D Phi^T Phi D / sigma^2 = L L^T``, ``alpha = A^-1 z`` and ``Q = z^T alpha``:

    ``log p = -(r^T r / sigma^2 - Q / sigma^4) / 2 - (n log sigma^2 + log|A|) / 2
    - n log(2 pi) / 2``, with ``r^T r = y^T y - 2 c sum y + c^2 n``,

    - ``d/dq_i = alpha_i^2 / (2 sigma^4) - (1 - [A^-1]_ii) / 2``, ``dq_i/dlog s = 1`` and
      ``dq_i/dlog l = 1 - l^2 omega_i^2`` over that input's features;
    - ``d/dlog sigma^2 = r^T r / (2 sigma^2) - (Q + |alpha|^2) / (2 sigma^4) - n / 2
      + (M - tr A^-1) / 2``;
    - ``d/dc = (sum y - c n) / sigma^2 - alpha^T D Phi^T 1 / sigma^4``.

    These are the formulas of ``hsgp._mll_value_and_grad`` (one model, numpy). ``[A^-1]_ii`` are
    the column sums of squares of ``L^-1``. Nothing ``n x n`` is formed; the cost is ``O(K M^3)``
    (one Cholesky and one triangular inverse per model), in chunks of ``chunk_size`` models so
    that each chunk's matrices stay in cache. A model whose ``A`` is not positive definite (or
    whose result is not finite) gets ``ok = False``, value ``-inf`` and a NaN gradient; nothing is
    raised and the other models are unaffected.

    Args:
        theta: ``K x 6`` log-hyperparameters (``c`` linear), float64.
        gram: ``Phi^T Phi``, ``N x M x M`` (``N = K`` without ``index``).
        phi_y: ``Phi^T y``, ``N x M``.
        phi_one: ``Phi^T 1``, ``N x M``.
        yy: ``y^T y``, ``N``.
        sum_y: ``sum y``, ``N``.
        n: Numbers of trials, ``N``.
        omega: The basis' ``M`` frequencies, ``m_time`` time ones first.
        m_time: Number of time features.
        index: Optional ``K`` rows of the statistics to use (model ``k`` is row ``index[k]``),
            so that a subset is evaluated without copying the whole ``gram``.
        chunk_size: Models per batched linear-algebra call.

    Returns:
        ``(value K, grad K x 6, ok K)``: ``log p``, ``d log p / d theta`` and whether ``A`` was
        positive definite with finite results.

    Example:
        >>> from engage.surrogates.hsgp import PAPER_BASIS, HilbertBasis, SufficientStatistics
        >>> basis = HilbertBasis(PAPER_BASIS, (0.0, 12.0), (0.0, 5.0))
        >>> x = torch.tensor([[1.0, 2.0], [6.0, 3.0], [9.0, 1.0]], dtype=torch.float64)
        >>> s = SufficientStatistics.from_data(basis, x, torch.tensor([1.0, 0.0, 1.0]))
        >>> theta = torch.tensor([[0.0, 0.0, -0.7, -0.7, 0.7, 0.0]], dtype=torch.float64)
        >>> value, grad, ok = mll_value_and_grad_batched(
        ...     theta, s.gram[None], s.phi_y[None], s.phi_one[None], s.yy[None], s.sum_y[None],
        ...     s.n[None], basis.omega, basis.m_time)
        >>> value.shape, grad.shape, ok.tolist()
        (torch.Size([1]), torch.Size([1, 6]), [True])
    """
    stats = (gram, phi_y, phi_one, yy, sum_y, n)
    value, grad, ok, _ = _evaluate(theta, stats, omega, m_time, index, chunk_size, False)
    return value, grad, ok


def mll_value_grad_and_hessian_batched(
    theta: Tensor,
    gram: Tensor,
    phi_y: Tensor,
    phi_one: Tensor,
    yy: Tensor,
    sum_y: Tensor,
    n: Tensor,
    omega: Tensor,
    m_time: int,
    *,
    index: Tensor | None = None,
    chunk_size: int = _CHUNK,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """:func:`mll_value_and_grad_batched` plus the exact ``6 x 6`` Hessian of ``log p``.

    With the notation there, ``A^-1 = L^-T L^-1``, ``beta = A^-1 D Phi^T 1``,
    ``C = Phi Lambda Phi^T + sigma^2 I`` and ``|C^-1 r|^2 sigma^4 = r^T r - (Q + |alpha|^2)
    / sigma^2``, from ``d^2 log p / da db = -r^T C^-1 C_a C^-1 C_b C^-1 r
    + r^T C^-1 C_ab C^-1 r / 2 + tr(C^-1 C_a C^-1 C_b) / 2 - tr(C^-1 C_ab) / 2`` in weight space:

    - ``d^2/dq_i dq_j = [A^-1]_ij (alpha_i alpha_j / sigma^4 + [A^-1]_ij / 2)
      - delta_ij (alpha_i^2 / sigma^4 + [A^-1]_ii) / 2``, mapped to ``(log l, log s)`` through
      ``dq/dtheta`` plus ``sum_i (d/dq_i) d^2 q_i / d(log l)^2`` (``= -2 l^2 omega_i^2``);
    - ``d^2/dq_i dlog sigma^2 = -alpha_i (A^-1 alpha)_i / sigma^4 + ([A^-1]_ii - [A^-2]_ii) / 2``;
    - ``d^2/d(log sigma^2)^2 = -|C^-1 r|^2 sigma^2 / 2 + alpha^T A^-1 alpha / sigma^4
      + (|A^-1|_F^2 - tr A^-1) / 2``;
    - ``d^2/dq_i dc = -beta_i alpha_i / sigma^4``, ``d^2/dc^2 = -(n - beta^T D Phi^T 1 / sigma^2)
      / sigma^2`` and ``d^2/dlog sigma^2 dc = -(sum y - c n - alpha^T (D Phi^T 1 + beta)
      / sigma^2) / sigma^2``.

    One more ``M^3`` product per model (``A^-1``) than the gradient alone.

    Args:
        theta: ``K x 6`` log-hyperparameters.
        gram: ``Phi^T Phi``, ``N x M x M``.
        phi_y: ``Phi^T y``, ``N x M``.
        phi_one: ``Phi^T 1``, ``N x M``.
        yy: ``y^T y``, ``N``.
        sum_y: ``sum y``, ``N``.
        n: Numbers of trials, ``N``.
        omega: The basis' ``M`` frequencies.
        m_time: Number of time features.
        index: Optional ``K`` rows of the statistics to use.
        chunk_size: Models per batched linear-algebra call.

    Returns:
        ``(value K, grad K x 6, hess K x 6 x 6, ok K)``; ``hess`` is meaningless where not ``ok``.
    """
    stats = (gram, phi_y, phi_one, yy, sum_y, n)
    value, grad, ok, hess = _evaluate(theta, stats, omega, m_time, index, chunk_size, True)
    assert hess is not None
    return value, grad, hess, ok


@dataclass(frozen=True)
class BatchFitResult:
    """What :func:`fit_batched` did, per model (``K``).

    Args:
        theta: Final ``K x 6`` log-hyperparameters (the clipped start where the fit failed).
        mll_initial: ``log p`` at the start (``-inf`` where it could not be evaluated).
        mll_final: ``log p`` at ``theta``.
        converged: The projected-gradient or relative-decrease test was met.
        failed: The start could not be evaluated (not positive definite or not finite).
        n_evaluations: Objective evaluations, the one at the start included.
        n_iterations: Accepted steps.
        messages: ``(index, message)`` per failed model.
    """

    theta: Tensor
    mll_initial: Tensor
    mll_final: Tensor
    converged: Tensor
    failed: Tensor
    n_evaluations: Tensor
    n_iterations: Tensor
    messages: tuple[tuple[int, str], ...] = ()


def _clip(x: Tensor, low: Tensor, high: Tensor) -> Tensor:
    return torch.minimum(torch.maximum(x, low), high)


def fit_batched(
    stats: SufficientStatistics,
    theta0: Tensor,
    low: Tensor,
    high: Tensor,
    *,
    hessian: str = "exact",
    max_iterations: int = 200,
    pgtol: float = 1e-5,
    ftol: float = FTOL,
    armijo: float = 1e-4,
    max_backtracks: int = 30,
    max_step: float = 1.0,
    lazy_hessian: float = 1e-7,
    chunk_size: int = _CHUNK,
) -> BatchFitResult:
    """Maximise the weight-space ``log p`` of ``K`` models within a box, all models at once.

    Minimises ``f = -log p / n`` per model over ``theta`` (see :func:`mll_value_and_grad_batched`)
    subject to ``low <= theta <= high`` by a projected Newton or quasi-Newton method, every model
    with its own dense ``6 x 6`` Hessian ``B`` of ``f`` (exact, ``hessian="exact"``, or its BFGS
    approximation, ``hessian="bfgs"``), step, line search and convergence test:

    1. Variables at a bound whose gradient pushes outward (``theta_i = low_i, g_i > 0`` or
       ``theta_i = high_i, g_i < 0``) are held; ``P`` zeroes them, ``F`` are the others. The
       direction is ``p_F = -(B_FF)^-1 g_F``, ``p = 0`` on the held ones, i.e. the inverse of the
       *reduced* Hessian; ``B_FF``'s eigenvalues are replaced by their absolute values (at least
       ``1e-8`` of the largest) so that ``p`` descends where ``B`` is indefinite. (Zeroing the
       held rows and columns of an inverse-Hessian approximation ``H``, ``-P H P g``, is not the
       same where a held variable is coupled to free ones: ``(H)_FF = (B / B_hh)^-1``, the inverse
       of a Schur complement, overshoots; with a lengthscale held at its bound it made BFGS stall
       for 200 iterations on a test model.)
    2. Trial ``theta' = clip(theta + a p, low, high)`` with ``a = 1``, shortened so that no
       variable moves by more than ``max_step`` in Newton steps and in BFGS steps with ``B = I``;
       ``s = theta' - theta``; accepted when ``f(theta') <= f(theta) + armijo g^T s`` (Armijo)
       with ``g^T s < 0``. Where a trial fails, ``a`` shrinks to the safeguarded minimiser of the
       quadratic through ``f(theta)``, ``g^T s`` and ``f(theta')`` (within ``[a/10, a/2]``; ``a/2``
       where ``f(theta')`` is not finite, e.g. not positive definite). Every round evaluates each
       model still in the fit once, at its current trial: backtracking runs in lockstep.
    3. BFGS, on acceptance, with ``y = g' - g``: ``B <- B - B s s^T B / s^T B s + y y^T / s^T y``,
       skipped where ``s^T y <= 1e-10 |s| |y|``; before the first update ``B = (y^T y / s^T y) I``
       (the inverse of scipy's ``H0 = s^T y / y^T y I``). Newton: the Hessian at the new point;
       it is not computed where the step's predicted decrease ``g^T B^-1 g / 2`` is below
       ``lazy_hessian`` of ``max(|f|, 1)`` (that evaluation is nearly always the last; should it
       not be, the next step reuses the previous Hessian).
    4. A model stops, converged, when its projected gradient
       ``|clip(theta - g, low, high) - theta|_inf < pgtol`` or its relative decrease
       ``(f - f') / max(|f|, |f'|, 1) <= ftol`` (scipy L-BFGS-B's defaults); unconverged after
       ``max_iterations`` steps, or when a line search fails twice (the second time along the
       projected gradient ``-P g``, after a BFGS reset to ``B = I``). Stopped models leave the
       batch, so each round's evaluation shrinks with the number of models still running.

    Args:
        stats: Statistics with batch shape ``K`` (see
            :meth:`~engage.surrogates.hsgp.SufficientStatistics.flatten`).
        theta0: Starting points ``K x 6`` (clipped into the box).
        low: Lower bounds, ``6`` or ``K x 6``, in ``theta``'s units (log for the first five).
        high: Upper bounds, likewise.
        hessian: ``"exact"`` (the default: Newton with
            :func:`mll_value_grad_and_hessian_batched`, about 1.3x the cost of an evaluation of
            :func:`mll_value_and_grad_batched`, a fifth of BFGS's evaluations) or ``"bfgs"``.
        max_iterations: Steps per model.
        pgtol: Projected-gradient tolerance (max-norm, on ``f = -log p / n``).
        ftol: Relative-decrease tolerance.
        armijo: Sufficient-decrease constant.
        max_backtracks: Trials per line search before it is declared failed.
        max_step: Largest change of one variable in a step (Newton; BFGS while ``H = I``).
        lazy_hessian: Newton: skip the Hessian at trials whose predicted decrease
            ``g^T H^-1 g / 2`` is below this fraction of ``max(|f|, 1)`` (almost always the last
            evaluation); a further step then reuses the current Hessian.
        chunk_size: Models per batched linear-algebra call.

    Returns:
        A :class:`BatchFitResult`. ``log p`` never decreases, so a model that is not ``failed``
        ends at least at its starting likelihood.

    Raises:
        ValueError: for an unknown ``hessian``.

    Example:
        >>> from engage.surrogates.hsgp import PAPER_BASIS, HilbertBasis, SufficientStatistics
        >>> basis = HilbertBasis(PAPER_BASIS, (0.0, 12.0), (0.0, 5.0))
        >>> g = torch.Generator().manual_seed(0)
        >>> x = torch.rand(200, 2, generator=g, dtype=torch.float64) * torch.tensor([12.0, 5.0])
        >>> y = (torch.rand(200, generator=g, dtype=torch.float64) < 0.4).double()
        >>> s = SufficientStatistics.from_data(basis, x, y)
        >>> stats = SufficientStatistics(basis, s.gram[None], s.phi_y[None], s.phi_one[None],
        ...                              s.yy[None], s.sum_y[None], s.n[None])
        >>> low = torch.tensor([0.0, 0.0, -6.9, -6.9, -4.6, -1.0], dtype=torch.float64)
        >>> high = torch.tensor([1.4, 1.4, 0.7, 0.7, 0.0, 2.0], dtype=torch.float64)
        >>> start = torch.tensor([[0.7, 0.7, -2.8, -2.8, -2.1, 0.5]], dtype=torch.float64)
        >>> result = fit_batched(stats, start, low, high)
        >>> bool(result.converged[0]), bool(result.mll_final[0] > result.mll_initial[0])
        (True, True)
    """
    if hessian not in ("exact", "bfgs"):
        raise ValueError(f"hessian must be 'exact' or 'bfgs', not {hessian!r}")
    newton = hessian == "exact"
    flat = stats.flatten()
    gram, phi_y, phi_one = flat.gram, flat.phi_y, flat.phi_one
    yy, sum_y, n = flat.yy, flat.sum_y, flat.n
    omega, m_time = stats.basis.omega, stats.basis.m_time
    count = n.shape[0]
    low = torch.as_tensor(low, dtype=_DTYPE).expand(count, _N_THETA)
    high = torch.as_tensor(high, dtype=_DTYPE).expand(count, _N_THETA)
    x = _clip(torch.as_tensor(theta0, dtype=_DTYPE), low, high).clone()
    eye = torch.eye(_N_THETA, dtype=_DTYPE)

    def evaluate(
        points: Tensor, rows: Tensor, with_hessian: Tensor | None
    ) -> tuple[Tensor, Tensor, Tensor, Tensor | None]:
        """``f``, its gradient, ``ok`` and the Hessian of ``f`` (zero where not computed).

        The Hessian is computed for the models flagged in ``with_hessian`` (none if ``None``).
        The objective functions are looked up at call time.
        """
        args = (gram, phi_y, phi_one, yy, sum_y, n, omega, m_time)
        size = points.shape[0]
        value = torch.empty(size, dtype=_DTYPE)
        grad = torch.empty(size, _N_THETA, dtype=_DTYPE)
        ok = torch.empty(size, dtype=torch.bool)
        hess = None
        plain = torch.ones(size, dtype=torch.bool)
        if with_hessian is not None and bool(with_hessian.any()):
            hess = torch.zeros(size, _N_THETA, _N_THETA, dtype=_DTYPE)
            part = torch.nonzero(with_hessian).flatten()
            v, gr, h, o = mll_value_grad_and_hessian_batched(
                points[part], *args, index=rows[part], chunk_size=chunk_size
            )
            value[part], grad[part], hess[part], ok[part] = v, gr, h, o
            plain = ~with_hessian
        if bool(plain.any()):
            part = torch.nonzero(plain).flatten()
            v, gr, o = mll_value_and_grad_batched(
                points[part], *args, index=rows[part], chunk_size=chunk_size
            )
            value[part], grad[part], ok[part] = v, gr, o
        ok = ok & torch.isfinite(value) & torch.isfinite(grad).all(-1)
        scale = n[rows]
        if hess is not None:
            hess = -hess / scale[:, None, None]
        return -value / scale, -grad / scale.unsqueeze(-1), ok, hess

    everyone = torch.arange(count)
    f, g, ok0, hess0 = evaluate(x, everyone, torch.full((count,), newton))
    mll_initial = torch.where(ok0, -f * n, -math.inf)
    failed = ~ok0
    messages = tuple(
        (int(k), "the start is not positive definite or not finite (log p or its gradient)")
        for k in torch.nonzero(failed).flatten().tolist()
    )
    f = torch.where(ok0, f, math.inf)
    g = torch.where(ok0.unsqueeze(-1), g, 0.0)
    # the Hessian of f: exact (Newton) or its BFGS approximation
    curvature = eye.expand(count, _N_THETA, _N_THETA).clone()
    if hess0 is not None:
        curvature = torch.where(ok0[:, None, None], hess0, curvature)
    scaled = torch.zeros(count, dtype=torch.bool)  # BFGS: B has had its first, scaled update
    steepest = torch.zeros(count, dtype=torch.bool)  # this line search is along -P g
    n_evaluations = torch.ones(count, dtype=torch.int64)
    n_iterations = torch.zeros(count, dtype=torch.int64)
    n_backtracks = torch.zeros(count, dtype=torch.int64)
    converged = torch.zeros(count, dtype=torch.bool)
    fresh = torch.full((count,), newton)  # Newton: compute the Hessian at this line search's trials
    p = torch.zeros(count, _N_THETA, dtype=_DTYPE)
    step = torch.ones(count, dtype=_DTYPE)

    def projected_gradient_norm(rows: Tensor) -> Tensor:
        xr = x[rows]
        return (_clip(xr - g[rows], low[rows], high[rows]) - xr).abs().amax(-1)

    def start_line_search(rows: Tensor) -> None:
        """Directions and first steps for ``rows`` from their current points."""
        xr, gr = x[rows], g[rows]
        held = ((xr <= low[rows]) & (gr > 0.0)) | ((xr >= high[rows]) & (gr < 0.0))
        free = (~held).to(_DTYPE)
        fg = free * gr
        reduced = curvature[rows] * (free.unsqueeze(-1) * free.unsqueeze(-2))
        reduced = reduced + torch.diag_embed(1.0 - free)
        lam, vec = torch.linalg.eigh(reduced)
        lam = lam.abs()
        lam = torch.maximum(lam, 1e-8 * lam.amax(-1, keepdim=True)).clamp_min(1e-300)
        coef = (vec.mT @ fg.unsqueeze(-1)).squeeze(-1) / lam
        direction = -free * (vec @ coef.unsqueeze(-1)).squeeze(-1)
        sd = steepest[rows]
        direction = torch.where(sd.unsqueeze(-1), -fg, direction)
        capped = torch.clamp(max_step / direction.abs().amax(-1).clamp_min(1e-300), max=1.0)
        informed = torch.zeros_like(sd) if newton else ~sd & scaled[rows]
        p[rows] = direction
        step[rows] = torch.where(informed, torch.ones_like(capped), capped)
        n_backtracks[rows] = 0
        if newton:
            # the decrease the quadratic model predicts, g^T B^-1 g / 2: where it is below
            # lazy_hessian of |f| the trial is very likely the last one, and should it not be, the
            # Hessian of this point serves the next step
            predicted = 0.5 * (coef * coef * lam).sum(-1)
            small = predicted <= lazy_hessian * torch.clamp(f[rows].abs(), min=1.0)
            fresh[rows] = ~(small & (capped >= 1.0) & ~sd)

    converged |= ok0 & (projected_gradient_norm(everyone) < pgtol)
    active = torch.nonzero(ok0 & ~converged).flatten()
    start_line_search(active)
    while active.numel() > 0:
        xa, fa, ga = x[active], f[active], g[active]
        trial = _clip(xa + step[active].unsqueeze(-1) * p[active], low[active], high[active])
        ft, gt, ok, ht = evaluate(trial, active, fresh[active] if newton else None)
        n_evaluations[active] += 1
        s = trial - xa
        gts = (ga * s).sum(-1)
        accept = ok & (gts < 0.0) & (ft <= fa + armijo * gts)

        # -- accepted steps: curvature update, convergence tests, new directions
        rows = active[accept]
        keep_accepted = accept[accept]
        if rows.numel() > 0:
            if newton:
                if ht is not None:
                    renewed = fresh[rows]
                    curvature[rows[renewed]] = ht[accept][renewed]
            else:
                s_a, y_a = s[accept], gt[accept] - ga[accept]
                sty = (s_a * y_a).sum(-1)
                yty = (y_a * y_a).sum(-1)
                good = sty > 1e-10 * torch.sqrt((s_a * s_a).sum(-1) * yty)
                b_a = curvature[rows]
                first = good & ~scaled[rows]
                gamma = torch.where(first, yty / sty.clamp_min(1e-300), 1.0)
                b_a = torch.where(first[:, None, None], gamma[:, None, None] * eye, b_a)
                bs = (b_a @ s_a.unsqueeze(-1)).squeeze(-1)
                sbs = (s_a * bs).sum(-1)
                good &= sbs > 0.0
                update = (
                    y_a.unsqueeze(-1) * y_a.unsqueeze(-2) / sty.clamp_min(1e-300)[:, None, None]
                )
                update -= bs.unsqueeze(-1) * bs.unsqueeze(-2) / sbs.clamp_min(1e-300)[:, None, None]
                curvature[rows] = torch.where(good[:, None, None], b_a + update, b_a)
                scaled[rows] |= good
            f_old, f_new = fa[accept], ft[accept]
            x[rows], f[rows], g[rows] = trial[accept], f_new, gt[accept]
            n_iterations[rows] += 1
            steepest[rows] = False
            biggest = torch.maximum(torch.maximum(f_old.abs(), f_new.abs()), torch.ones_like(f_new))
            done = ((f_old - f_new) / biggest <= ftol) | (projected_gradient_norm(rows) < pgtol)
            converged[rows[done]] = True
            keep_accepted = ~done & (n_iterations[rows] < max_iterations)
            start_line_search(rows[keep_accepted])

        # -- failed trials: shorter steps; a failed line search is retried once along -P g
        reject = ~accept
        back = active[reject]
        keep_rejected = reject[reject]
        if back.numel() > 0:
            a = step[back]
            ftr, gtsr = ft[reject], gts[reject]
            curve = ftr - fa[reject] - gtsr
            quadratic = -gtsr * a / (2.0 * curve.clamp_min(1e-300))
            usable = ok[reject] & (gtsr < 0.0) & (curve > 0.0)
            shorter = torch.minimum(torch.maximum(quadratic, 0.1 * a), 0.5 * a)
            step[back] = torch.where(usable, shorter, 0.5 * a)
            n_backtracks[back] += 1
            exhausted = n_backtracks[back] >= max_backtracks
            if bool(exhausted.any()):
                again = exhausted & ~steepest[back]
                retry = back[again]
                steepest[retry] = True
                if not newton:
                    curvature[retry] = eye
                    scaled[retry] = False
                start_line_search(retry)
                keep_rejected = ~exhausted | again
        active = torch.cat([rows[keep_accepted], back[keep_rejected]])
    mll_final = torch.where(failed, mll_initial, -f * n)
    return BatchFitResult(
        theta=x,
        mll_initial=mll_initial,
        mll_final=mll_final,
        converged=converged,
        failed=failed,
        n_evaluations=n_evaluations,
        n_iterations=n_iterations,
        messages=messages,
    )
