"""The weight-space marginal likelihood of a Hilbert GP, from sufficient statistics.

Use :func:`weight_space_mll` to evaluate ``log p(y)`` of any batch of models at any
hyperparameters (differentiable by torch autograd: the definition), and
:func:`mll_value_and_grad_batched` / :func:`mll_value_grad_and_hessian_batched` where speed
matters: ``log p`` with its closed-form gradient (and exact ``6 x 6`` Hessian) for ``K`` models in
a few batched torch operations, ``O(K M^3)``, on the optimiser's parameters

``theta = [log l_t, log l_d, log s_t, log s_d, log sigma^2, c]``.

Both fits (:mod:`engage.surrogates.fitting.newton` and the scipy reference path of
:func:`engage.surrogates.fitting.weight_space.fit_hyperparameters`) evaluate the batched
functions; the prior weight variances come from the one formula
:func:`~engage.surrogates.hilbert.basis.log_spectral_density`. Nothing ``n x n`` is formed.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from engage.surrogates.hilbert.basis import DTYPE, HALF_LOG_2PI, log_spectral_density
from engage.surrogates.hilbert.statistics import SufficientStatistics

__all__ = [
    "CHUNK",
    "N_THETA",
    "mll_value_and_grad_batched",
    "mll_value_grad_and_hessian_batched",
    "weight_space_mll",
]

_LOG_2PI = math.log(2.0 * math.pi)

#: Number of optimised parameters per model (the length of ``theta``).
N_THETA = 6

#: Models per batched linear-algebra call. A chunk of ``32 x 91 x 91`` float64 matrices (2 MB)
#: stays in a core's L2 cache; one call over all models would be memory-bound.
CHUNK = 32

#: Floor on ``log Lambda_j``: ``Lambda^-1`` enters the factorised matrix, and below ``e^-600`` a
#: feature's prior variance is already 0 to double precision (``A_jj = 1 + Lambda_j G_jj /
#: sigma^2``); the floor keeps ``Lambda^-1`` and products of ``Lambda^(1/2)`` finite and normal.
_LOG_LAMBDA_MIN = -600.0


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
    eye = torch.eye(m, dtype=DTYPE)
    log_noise = theta[:, 4]
    noise = torch.exp(log_noise)
    c = theta[:, 5]
    lt2 = (torch.exp(theta[:, 0:1]) * omega[:m_time]) ** 2
    ld2 = (torch.exp(theta[:, 1:2]) * omega[m_time:]) ** 2
    q = torch.cat(
        [
            log_spectral_density(theta[:, 2:3], theta[:, 0:1], lt2),
            log_spectral_density(theta[:, 3:4], theta[:, 1:2], ld2),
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
    value = -0.5 * (rr / noise - quad / noise2) - 0.5 * (n * log_noise + logdet) - n * HALF_LOG_2PI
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
    jac = torch.zeros(count, m, 5, dtype=DTYPE)  # dq/d(log l_t, log l_d, log s_t, log s_d), 1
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
    hess = torch.empty(count, N_THETA, N_THETA, dtype=DTYPE)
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
    stats: SufficientStatistics,
    index: Tensor | None,
    chunk_size: int,
    hessian: bool,
) -> tuple[Tensor, Tensor, Tensor, Tensor | None]:
    """Chunked evaluation of :func:`_value_and_grad_chunk` over ``K`` models."""
    omega, m_time = stats.basis.omega, stats.basis.m_time
    fields = (stats.gram, stats.phi_y, stats.phi_one, stats.yy, stats.sum_y, stats.n)
    theta = torch.as_tensor(theta, dtype=DTYPE)
    count = theta.shape[0]
    value = torch.empty(count, dtype=DTYPE)
    grad = torch.empty(count, N_THETA, dtype=DTYPE)
    ok = torch.empty(count, dtype=torch.bool)
    hess = torch.empty(count, N_THETA, N_THETA, dtype=DTYPE) if hessian else None
    for start in range(0, count, chunk_size):
        part = slice(start, min(start + chunk_size, count))
        rows = torch.arange(part.start, part.stop) if index is None else index[part]
        gram, phi_y, phi_one, yy, sum_y, n = (t[rows] for t in fields)
        v, g, o, h = _value_and_grad_chunk(
            theta[part], gram, phi_y, phi_one, yy, sum_y, n, omega, m_time, hessian
        )
        value[part], grad[part], ok[part] = v, g, o
        if hess is not None and h is not None:
            hess[part] = h
    return value, grad, ok, hess


def mll_value_and_grad_batched(
    theta: Tensor,
    stats: SufficientStatistics,
    *,
    index: Tensor | None = None,
    chunk_size: int = CHUNK,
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

    ``[A^-1]_ii`` are the column sums of squares of ``L^-1``. Nothing ``n x n`` is formed; the
    cost is ``O(K M^3)``
    (one Cholesky and one triangular inverse per model), in chunks of ``chunk_size`` models so
    that each chunk's matrices stay in cache. A model whose ``A`` is not positive definite (or
    whose result is not finite) gets ``ok = False``, value ``-inf`` and a NaN gradient; nothing is
    raised and the other models are unaffected.

    Args:
        theta: ``K x 6`` log-hyperparameters (``c`` linear), float64.
        stats: Statistics with one batch axis ``N`` (``N = K`` without ``index``; see
            :meth:`~engage.surrogates.hilbert.statistics.SufficientStatistics.flatten`).
        index: Optional ``K`` rows of the statistics to use (model ``k`` is row ``index[k]``),
            so that a subset is evaluated without copying the whole ``gram``.
        chunk_size: Models per batched linear-algebra call.

    Returns:
        ``(value K, grad K x 6, ok K)``: ``log p``, ``d log p / d theta`` and whether ``A`` was
        positive definite with finite results.

    Example:
        >>> from engage.surrogates.hilbert import PAPER_BASIS, HilbertBasis, SufficientStatistics
        >>> basis = HilbertBasis(PAPER_BASIS, (0.0, 12.0), (0.0, 5.0))
        >>> x = torch.tensor([[1.0, 2.0], [6.0, 3.0], [9.0, 1.0]], dtype=torch.float64)
        >>> s = SufficientStatistics.from_data(basis, x, torch.tensor([1.0, 0.0, 1.0]))
        >>> theta = torch.tensor([[0.0, 0.0, -0.7, -0.7, 0.7, 0.0]], dtype=torch.float64)
        >>> value, grad, ok = mll_value_and_grad_batched(theta, s.flatten())
        >>> value.shape, grad.shape, ok.tolist()
        (torch.Size([1]), torch.Size([1, 6]), [True])
    """
    value, grad, ok, _ = _evaluate(theta, stats, index, chunk_size, False)
    return value, grad, ok


def mll_value_grad_and_hessian_batched(
    theta: Tensor,
    stats: SufficientStatistics,
    *,
    index: Tensor | None = None,
    chunk_size: int = CHUNK,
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
        stats: Statistics with one batch axis ``N``.
        index: Optional ``K`` rows of the statistics to use.
        chunk_size: Models per batched linear-algebra call.

    Returns:
        ``(value K, grad K x 6, hess K x 6 x 6, ok K)``; ``hess`` is meaningless where not ``ok``.
    """
    value, grad, ok, hess = _evaluate(theta, stats, index, chunk_size, True)
    assert hess is not None
    return value, grad, hess, ok
