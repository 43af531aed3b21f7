"""Thompson sampling on the grid: act greedily on one joint draw from the posterior.

Use :class:`ThompsonStrategy` for a randomised learner whose exploration fades by itself: each
decision draws one function from every position's GP posterior on the distance grid and takes its
best point, so a (position, distance) is chosen with the posterior probability that it is the
best one. Unlike the paper's policy it needs no exploration probabilities; unlike UCB it is
randomised. It is BoTorch's :class:`~botorch.generation.sampling.MaxPosteriorSampling` on the
candidate set ``P x x*``, computed in closed form from the surrogate's joint grid posterior.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from numpy.typing import NDArray
from scipy.special import ndtri

from engage.strategies.base import Decision
from engage.strategies.grid import (
    LearningStrategy,
    at_position,
    best_position,
)
from engage.surrogates.base import WeightSpaceSampler

__all__ = ["SAMPLE_COLUMNS", "ThompsonStrategy", "robust_cholesky"]

#: First column of the per-arrival uniforms that feeds the posterior draw.
SAMPLE_COLUMNS_START = 4
#: Columns ``4 .. 4 + P G`` of the uniforms: one standard normal per grid point and position.
SAMPLE_COLUMNS = slice(SAMPLE_COLUMNS_START, None)

#: Jitter added to each covariance's diagonal, relative to its mean diagonal: the first try, then
#: ten times more at each failure (GPyTorch's ``psd_safe_cholesky`` escalates the same way).
JITTER = 1e-10
MAX_JITTER = 1e-4


def robust_cholesky(cov: NDArray[np.float64]) -> NDArray[np.float64]:
    """A root ``L`` with ``L L^T = cov + jitter I`` for each matrix of a batch (``... x G x G``).

    The grid covariance of a smooth GP is numerically singular (distances 0.1 m apart against a
    1 m lengthscale), so a jitter of ``1e-10`` times the mean diagonal is always added, raised
    tenfold for the matrices that still fail, up to ``1e-4``; a matrix that fails even then gets the
    symmetric root ``V sqrt(max(Lambda, 0))`` of its eigendecomposition. The jitter adds
    independent noise of standard deviation at most ``1e-2`` (typically ``1e-5``) of the posterior
    sd to each grid value, far below anything that changes an argmax in practice.
    """
    cov = np.asarray(cov, dtype=np.float64)
    a = torch.as_tensor(cov).reshape(-1, *cov.shape[-2:])  # only the lower triangle is read
    diagonal = a.diagonal(dim1=-2, dim2=-1)
    scale = diagonal.mean(-1, keepdim=True).clamp_min(1e-12)
    shifted = a.clone()
    shifted.diagonal(dim1=-2, dim2=-1).add_(JITTER * scale)
    root, info = torch.linalg.cholesky_ex(shifted)
    todo = torch.nonzero(info).reshape(-1)
    for jitter in JITTER * 10.0 ** np.arange(1, round(math.log10(MAX_JITTER / JITTER)) + 1):
        if not todo.numel():
            break
        retry = a[todo].clone()
        retry.diagonal(dim1=-2, dim2=-1).add_(float(jitter) * scale[todo])
        factor, info = torch.linalg.cholesky_ex(retry)
        ok = info == 0
        root[todo[ok]] = factor[ok]
        todo = todo[~ok]
    if todo.numel():
        values, vectors = torch.linalg.eigh(a[todo])
        root[todo] = vectors * values.clamp_min(0.0).sqrt()[..., None, :]
    return root.reshape(cov.shape).numpy()


class ThompsonStrategy(LearningStrategy):
    r"""Choose the best point of one joint posterior draw on the grid.

    At time ``t`` the posterior of position ``p``'s GP on the test distances ``x*`` is
    ``N(m_p, S_p)`` (``G``-dimensional; positions are independent models). With ``L_p`` a Cholesky
    factor of ``S_p`` (plus jitter, :func:`robust_cholesky`) and standard normals
    ``z = Phi^-1(u[:, 4:])`` reshaped ``P x G``, the draw is

    ``f_p = m_p + L_p z_p``,

    the position is ``argmax_p max_g f_p[g]`` and the distance ``x*[argmax_g f_p[g]]`` at the
    chosen position. This is BoTorch's ``MaxPosteriorSampling`` on the candidate set ``P x x*``.

    Surrogates that can draw in weight space
    (:class:`~engage.surrogates.base.WeightSpaceSampler`, e.g. the fast engine's
    ``f = c + Phi_g (mu + R z)`` with ``z`` of size ``M`` per model) are sampled that way: the same
    distribution on the grid (``Phi_g Sigma Phi_g^T`` is its joint covariance), without a ``G x G``
    Cholesky per decision; ``z`` then has ``P M`` entries instead of ``P G``.

    The strategy uses ``n_uniforms = 4 + P G`` (or ``4 + P M``) uniforms per arrival (known after
    :meth:`start`);
    the position and distance decisions of one arrival share the same ``z``, so when both are made
    at the same time (the default simulation) they are the joint argmax ``(p, d)`` of one draw.

    *Propensities.* The probability that a given point is a draw's argmax has no closed form for
    correlated Gaussians (a ``P G``-dimensional orthant integral), so both are logged as ``NaN``;
    estimate them by Monte Carlo if needed. Branch ``"thompson"``.

    Args:
        surrogate: The surrogate to learn (copied at each :meth:`start`).
        learner: Preset, engine and refit schedule of the surrogate built when ``surrogate`` is
            ``None`` (default: :attr:`default_preset` on the fast engine).
        n_grid: ``G``, the number of test distances.

    Example:
        >>> import numpy as np
        >>> from engage.scenario_file import load_scenario
        >>> from engage.surrogates.exact import ExactIncrementalGP
        >>> s = ThompsonStrategy(ExactIncrementalGP(), n_grid=11)
        >>> s.start(load_scenario("paper"), n_replicates=2)
        >>> s.n_uniforms
        37
        >>> u = np.random.default_rng(0).random((2, s.n_uniforms))
        >>> p = s.choose_position(np.array([9.0, 9.0]), u)
        >>> d = s.choose_distance(p.value, np.array([9.0, 9.0]), u)
        >>> p.value.tolist(), d.value.tolist(), d.branch.tolist()
        ([2, 1], [1.0, 0.0], ['thompson', 'thompson'])
    """

    name = "thompson"
    description = (
        "Thompson sampling on the grid: the argmax of one joint posterior draw per decision "
        "(BoTorch MaxPosteriorSampling on P x x*)."
    )

    @property
    def n_uniforms(self) -> int:
        """``4 + P G`` (or ``4 + P M``): the base columns, then one per draw coordinate."""
        try:
            scenario, _ = self.scenario_, self.grid_
        except AttributeError:
            raise RuntimeError(
                "ThompsonStrategy.n_uniforms depends on the scenario and the grid: call start()"
            ) from None
        return SAMPLE_COLUMNS_START + scenario.n_positions * self._draw_size()

    def _weight_space(self) -> bool:
        return isinstance(self.surrogate_, WeightSpaceSampler)

    def _draw_size(self) -> int:
        return int(self.surrogate_.n_features) if self._weight_space() else self.grid_.n_points

    def _normals(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """``Phi^-1`` of the sample columns, ``B x P x G`` or ``B x P x M`` (clipped off 0, 1)."""
        n_pos, n_grid = self.scenario_.n_positions, self._draw_size()
        columns = u[:, SAMPLE_COLUMNS_START : SAMPLE_COLUMNS_START + n_pos * n_grid]
        if columns.shape[1] != n_pos * n_grid:
            raise ValueError(
                f"u has {u.shape[1]} columns; ThompsonStrategy needs n_uniforms = {self.n_uniforms}"
            )
        tiny = 2.0**-60
        return ndtri(np.clip(columns, tiny, 1.0 - 2.0**-53)).reshape(-1, n_pos, n_grid)

    def sample_grid(self, time_h: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray:
        """The posterior draw ``f`` on the grid at each replicate's time, ``B x P x G``.

        The same ``(time_h, u)`` gives the same draw; within a step it is drawn once.
        """
        return self.cached("draw", lambda: self._sample_grid(time_h, u), time_h, u)

    def _sample_grid(self, time_h: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray:
        if self._weight_space():
            return self.surrogate_.sample_grid(time_h, self.grid_.distances, self._normals(u))
        mean, cov = self.grid_joint(time_h)
        root = robust_cholesky(cov)
        return mean + np.einsum("bpgh,bph->bpg", root, self._normals(u))

    def choose_position(self, time_h: NDArray[np.float64], u: NDArray[np.float64]) -> Decision:
        """``argmax_p max_g f_p[g]`` of one draw at the decision time."""
        position = best_position(self.sample_grid(time_h, u))
        n = len(position)
        return Decision(position, np.full(n, np.nan), np.full(n, "thompson"))

    def choose_distance(
        self, position: NDArray[np.int64], time_h: NDArray[np.float64], u: NDArray[np.float64]
    ) -> Decision:
        """``x*[argmax_g f_p[g]]`` at the chosen position, from a draw at the approach time."""
        if self._weight_space():
            draw = at_position(self.sample_grid(time_h, u), position)
            distance = self.grid_.distances[np.argmax(draw, axis=-1)]
            return Decision(
                distance, np.full(len(distance), np.nan), np.full(len(distance), "thompson")
            )
        mean, cov = self.grid_joint(time_h)
        mean, cov = at_position(mean, position), at_position(cov, position)  # B x G (x G)
        z = at_position(self._normals(u), position)
        draw = mean + np.einsum("bgh,bh->bg", robust_cholesky(cov), z)
        distance = self.grid_.distances[np.argmax(draw, axis=-1)]
        n = len(distance)
        return Decision(distance, np.full(n, np.nan), np.full(n, "thompson"))
