"""The batched projected-Newton fit of many Hilbert GPs' hyperparameters at once, in torch.

Use :func:`fit_batched` to maximise the weight-space ``log p`` of ``K`` models within a box, all
models at once (:func:`engage.surrogates.fitting.weight_space.fit_hyperparameters` calls it; call
it directly only to tune the optimiser). It fits, per model, the six parameters

``theta = [log l_t, log l_d, log s_t, log s_d, log sigma^2, c]``

by a batched projected Newton method (or BFGS) with box constraints and Armijo backtracking in
lockstep on ``f = -log p / n``, evaluating
:func:`~engage.surrogates.fitting.mll.mll_value_and_grad_batched` and
:func:`~engage.surrogates.fitting.mll.mll_value_grad_and_hessian_batched`; the batch shrinks
as models converge. Each model is still optimised on its own (its own step, line search,
curvature and convergence test, scipy L-BFGS-B's default tolerances); only the arithmetic is
shared. The final ``log p`` equals scipy L-BFGS-B's within 1e-6 (relative) for the warm refits
measured and 97% of cold fits; the others are different local optima, as often better as worse.
Newton needs about a fifth of BFGS's evaluations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from engage.surrogates.fitting.mll import (
    CHUNK,
    N_THETA,
    mll_value_and_grad_batched,
    mll_value_grad_and_hessian_batched,
)
from engage.surrogates.hilbert.basis import DTYPE
from engage.surrogates.hilbert.statistics import SufficientStatistics
from engage.system.errors import ConfigError

__all__ = ["FTOL", "BatchFitResult", "fit_batched"]

#: Relative-decrease tolerance of :func:`fit_batched`: scipy L-BFGS-B's default
#: ``factr = 1e7`` times the float64 machine epsilon.
FTOL = 1e7 * 2.220446049250313e-16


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
    chunk_size: int = CHUNK,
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
            :meth:`~engage.surrogates.hilbert.statistics.SufficientStatistics.flatten`).
        theta0: Starting points ``K x 6`` (clipped into the box).
        low: Lower bounds, ``6`` or ``K x 6``, in ``theta``'s units (log for the first five).
        high: Upper bounds, likewise.
        hessian: ``"exact"`` (the default: Newton with the exact Hessian of
            :func:`~engage.surrogates.fitting.mll.mll_value_grad_and_hessian_batched`, one more
            ``M^3`` product per evaluation, a fifth of BFGS's evaluations) or ``"bfgs"``.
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
        ConfigError: for an unknown ``hessian``.

    Example:
        >>> from engage.surrogates.hilbert import PAPER_BASIS, HilbertBasis, SufficientStatistics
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
        raise ConfigError(f"hessian = {hessian!r} is unknown; valid: 'exact', 'bfgs'")
    newton = hessian == "exact"
    flat = stats.flatten()
    n = flat.n
    count = n.shape[0]
    low = torch.as_tensor(low, dtype=DTYPE).expand(count, N_THETA)
    high = torch.as_tensor(high, dtype=DTYPE).expand(count, N_THETA)
    x = _clip(torch.as_tensor(theta0, dtype=DTYPE), low, high).clone()
    eye = torch.eye(N_THETA, dtype=DTYPE)

    def evaluate(
        points: Tensor, rows: Tensor, with_hessian: Tensor | None
    ) -> tuple[Tensor, Tensor, Tensor, Tensor | None]:
        """``f``, its gradient, ``ok`` and the Hessian of ``f`` (zero where not computed).

        The Hessian is computed for the models flagged in ``with_hessian`` (none if ``None``).
        The objective functions are looked up at call time.
        """
        size = points.shape[0]
        value = torch.empty(size, dtype=DTYPE)
        grad = torch.empty(size, N_THETA, dtype=DTYPE)
        ok = torch.empty(size, dtype=torch.bool)
        hess = None
        plain = torch.ones(size, dtype=torch.bool)
        if with_hessian is not None and bool(with_hessian.any()):
            hess = torch.zeros(size, N_THETA, N_THETA, dtype=DTYPE)
            part = torch.nonzero(with_hessian).flatten()
            v, gr, h, o = mll_value_grad_and_hessian_batched(
                points[part], flat, index=rows[part], chunk_size=chunk_size
            )
            value[part], grad[part], hess[part], ok[part] = v, gr, h, o
            plain = ~with_hessian
        if bool(plain.any()):
            part = torch.nonzero(plain).flatten()
            v, gr, o = mll_value_and_grad_batched(
                points[part], flat, index=rows[part], chunk_size=chunk_size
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
    curvature = eye.expand(count, N_THETA, N_THETA).clone()
    if hess0 is not None:
        curvature = torch.where(ok0[:, None, None], hess0, curvature)
    scaled = torch.zeros(count, dtype=torch.bool)  # BFGS: B has had its first, scaled update
    steepest = torch.zeros(count, dtype=torch.bool)  # this line search is along -P g
    n_evaluations = torch.ones(count, dtype=torch.int64)
    n_iterations = torch.zeros(count, dtype=torch.int64)
    n_backtracks = torch.zeros(count, dtype=torch.int64)
    converged = torch.zeros(count, dtype=torch.bool)
    fresh = torch.full((count,), newton)  # Newton: compute the Hessian at this line search's trials
    p = torch.zeros(count, N_THETA, dtype=DTYPE)
    step = torch.ones(count, dtype=DTYPE)

    def projected_gradient_norm(rows: Tensor) -> Tensor:
        xr = x[rows]
        return (_clip(xr - g[rows], low[rows], high[rows]) - xr).abs().amax(-1)

    def start_line_search(rows: Tensor) -> None:
        """Directions and first steps for ``rows`` from their current points."""
        xr, gr = x[rows], g[rows]
        held = ((xr <= low[rows]) & (gr > 0.0)) | ((xr >= high[rows]) & (gr < 0.0))
        free = (~held).to(DTYPE)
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
