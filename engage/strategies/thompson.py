"""Thompson sampling on the grid: act greedily on one joint draw from the posterior.

Use :class:`ThompsonStrategy` for a randomised learner whose exploration fades by itself: each
decision draws one function from every position's GP posterior on the distance grid and takes its
best point, so a (position, distance) is chosen with the posterior probability that it is the
best one. Unlike the paper's policy it needs no exploration probabilities; unlike UCB it is
randomised. It is BoTorch's :class:`~botorch.generation.sampling.MaxPosteriorSampling` on the
candidate set ``P x x*``, computed in closed form from the surrogate's joint grid posterior.

The probability of a choice has no closed form, so it is estimated by Monte Carlo: when a log
is to be evaluated off-policy, give ``propensity_draws`` (the logged propensities, from the
strategy's own random stream), and evaluate a frozen Thompson target with
:meth:`ThompsonStrategy.position_law` and :meth:`ThompsonStrategy.distance_law` (from a fixed
seed). :func:`argmax_counts` is the one count both rest on.
"""

from __future__ import annotations

import math
from typing import cast

import numpy as np
import torch
from numpy.typing import NDArray
from scipy.special import ndtri

from engage.strategies.base import Decision
from engage.strategies.grid import (
    DEFAULT_GRID_POINTS,
    LearningStrategy,
    at_position,
    best_position,
)
from engage.strategies.laws import DistanceLaw
from engage.surrogates.base import Surrogate, WeightSpaceSampler
from engage.surrogates.presets import LearnerConfig
from engage.system.validation import Integer, check

__all__ = [
    "DEFAULT_LAW_DRAWS",
    "MC_CHUNK",
    "PROPENSITY_HITS",
    "SAMPLE_COLUMNS",
    "ThompsonStrategy",
    "argmax_counts",
    "robust_cholesky",
]

#: First column of the per-arrival uniforms that feeds the posterior draw.
SAMPLE_COLUMNS_START = 4
#: Columns ``4 ..`` of the uniforms: one standard normal per grid point (or weight) and
#: position, ``P G`` (or ``P M``) of them, then the Monte Carlo seed when ``propensity_draws > 0``.
SAMPLE_COLUMNS = slice(SAMPLE_COLUMNS_START, None)

#: Jitter added to each covariance's diagonal, relative to its mean diagonal: the first try, then
#: ten times more at each failure (GPyTorch's ``psd_safe_cholesky`` escalates the same way).
JITTER = 1e-10
MAX_JITTER = 1e-4

#: Hits of the chosen action at which a Monte Carlo propensity stops drawing: its relative
#: standard error ``sqrt((1 - p) / (S p))`` is then at most ``1 / sqrt(400) = 5%``.
PROPENSITY_HITS = 400
#: Posterior draws per Monte Carlo chunk, the step of the stopping rule (and of the laws' loop).
MC_CHUNK = 256
#: Default number of posterior draws behind :meth:`ThompsonStrategy.position_law` and
#: :meth:`ThompsonStrategy.distance_law` (a probability ``p`` to within ``sqrt(p (1-p) / 4096)``).
DEFAULT_LAW_DRAWS = 4096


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


def argmax_counts(
    mean: NDArray[np.float64], root: NDArray[np.float64], z: NDArray[np.float64]
) -> NDArray[np.int64]:
    r"""How often each position and each grid point is the best of draws ``f = m + A z``.

    For ``S`` draws ``f^(s)_p = m_p + A_p z^(s)_p`` of one replicate's ``P`` grid posteriors,

    ``counts[j, k, g] = #{s : argmax_p max_h f^(s)_p[h] = j  and  argmax_h f^(s)_k[h] = g}``,

    the number of draws whose best position is ``j`` and whose best grid point at position ``k``
    is ``g`` (ties go to the first index, as in the decisions). Every Monte Carlo probability of
    :class:`ThompsonStrategy` is a ratio of sums of these counts: ``P(k) = sum_g counts[k, 0, g]
    / S`` and ``P(g | k) = counts[k, k, g] / sum_h counts[k, k, h]``.

    Args:
        mean: ``P x G`` posterior means ``m``.
        root: ``P x G x r`` roots ``A`` of the covariances, ``A A^T = S_p``
            (e.g. :func:`robust_cholesky`, ``r = G``).
        z: ``S x P x r`` standard normals.

    Returns:
        ``P x P x G`` counts, summing to ``S`` over ``(j, g)`` for each ``k``.

    Example:
        >>> m = np.array([[0.0, 1.0], [0.5, 0.5]])  # no noise: position 0 and its point 1 win
        >>> counts = argmax_counts(m, np.zeros((2, 2, 2)), np.zeros((3, 2, 2)))
        >>> counts[0].tolist()  # best position 0; best point 1 at position 0, 0 at position 1
        [[0, 3], [3, 0]]
    """
    n_pos, n_grid = mean.shape
    f = np.matmul(z.transpose(1, 0, 2), root.transpose(0, 2, 1)) + mean[:, None, :]  # P x S x G
    grid = f.argmax(axis=-1)  # P x S
    top = np.take_along_axis(f, grid[..., None], axis=-1)[..., 0]
    position = top.argmax(axis=0)  # S
    cell = (position[None, :] * n_pos + np.arange(n_pos)[:, None]) * n_grid + grid
    counts = np.bincount(cell.ravel(), minlength=n_pos * n_pos * n_grid)
    return counts.reshape(n_pos, n_pos, n_grid)


def _chunk_normals(entropy: int, chunk: int, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """The standard normals of chunk ``chunk`` of the stream ``entropy`` (its own generator)."""
    seed = np.random.SeedSequence(entropy, spawn_key=(chunk,))
    return np.random.Generator(np.random.PCG64(seed)).standard_normal(shape)


class _RowDraws:
    """One replicate's Monte Carlo draws at one (time, ``u``), as argmax counts per chunk.

    Chunk ``j`` holds draws ``j C .. (j + 1) C - 1`` (``C = MC_CHUNK``; the last one is cut at
    the cap) from its own generator, ``SeedSequence(entropy, spawn_key=(j,))``: a prefix of
    chunks is the same however far the stream was drawn, and whatever the other replicates do.
    """

    def __init__(self, entropy: int, n_positions: int, n_grid: int):
        self.entropy = entropy
        self.sizes = np.zeros(0, dtype=np.int64)
        self.counts = np.zeros((0, n_positions, n_positions, n_grid), dtype=np.int32)

    def _extend(self, mean: NDArray, root: NDArray, cap: int) -> bool:
        drawn = int(self.sizes.sum())
        if drawn >= cap:
            return False
        size = min(MC_CHUNK, cap - drawn)
        z = _chunk_normals(self.entropy, self.sizes.size, (size, *root.shape[::2]))
        counts = argmax_counts(mean, root, z).astype(np.int32)
        self.sizes = np.append(self.sizes, size)
        self.counts = np.concatenate([self.counts, counts[None]])
        return True

    def until(
        self, hit: NDArray[np.bool_], mean: NDArray, root: NDArray, cap: int
    ) -> tuple[NDArray[np.int64], int]:
        """Counts (``P x P x G``) and size of the shortest prefix with enough hits in ``hit``.

        The prefix of chunks whose cells ``hit`` hold :data:`PROPENSITY_HITS` draws, drawing more
        chunks as needed; all ``cap`` draws if none does.
        """
        while True:
            hits = np.cumsum(self.counts[:, hit].sum(axis=1))
            done = np.flatnonzero(hits >= PROPENSITY_HITS)
            if done.size or not self._extend(mean, root, cap):
                last = int(done[0]) + 1 if done.size else self.sizes.size
                return self.counts[:last].sum(axis=0, dtype=np.int64), int(self.sizes[:last].sum())


class ThompsonStrategy(LearningStrategy):
    r"""Choose the best point of one joint posterior draw on the grid.

    At time ``t`` the posterior of position ``p``'s GP on the test distances ``x*`` is
    ``N(m_p, S_p)`` (``G``-dimensional; positions are independent models). With ``L_p`` a Cholesky
    factor of ``S_p`` (plus jitter, :func:`robust_cholesky`) and standard normals
    ``z = Phi^-1(u[:, 4 : 4 + P G])`` reshaped ``P x G``, the draw is

    ``f_p = m_p + L_p z_p``,

    the position is ``argmax_p max_g f_p[g]`` and the distance ``x*[argmax_g f_p[g]]`` at the
    chosen position. This is BoTorch's ``MaxPosteriorSampling`` on the candidate set ``P x x*``.

    Surrogates that can draw in weight space
    (:class:`~engage.surrogates.base.WeightSpaceSampler`, e.g. the fast engine's
    ``f = c + Phi_g (mu + R z)`` with ``z`` of size ``M`` per model) are sampled that way: the same
    distribution on the grid (``Phi_g Sigma Phi_g^T`` is its joint covariance), without a ``G x G``
    Cholesky per decision; ``z`` then has ``P M`` entries instead of ``P G``.

    The strategy uses ``n_uniforms = 4 + P G`` (or ``4 + P M``) uniforms per arrival, plus one
    with ``propensity_draws > 0`` (known after :meth:`start`);
    the position and distance decisions of one arrival share the same ``z``, so when both are made
    at the same time (the default simulation) they are the joint argmax ``(p, d)`` of one draw.

    *Propensities.* The probability that a point is a draw's argmax has no closed form for
    correlated Gaussians (a ``P G``-dimensional orthant integral). With ``propensity_draws = 0``
    (the default) both are logged as ``NaN``. With ``propensity_draws = S_max > 0`` they are
    estimated from fresh draws ``f^(s) = m + L z^(s)`` of the same posterior (on the grid, for
    every engine), whose normals come from a generator seeded by the arrival's last uniform
    (``SeedSequence(floor(2^53 u_last), spawn_key=(chunk,))``), so a log stays reproducible and
    independent of batching. Draws are made in chunks of :data:`MC_CHUNK` until the chosen
    action has ``H >= 400`` hits (:data:`PROPENSITY_HITS`) or ``S_max`` draws were made:

    - position, from ``S`` draws at the decision time: ``p^ = (H + 1) / (S + 1)``, with ``H``
      the draws whose best position is the chosen ``k`` (the ``+ 1`` is the arrival's own draw);
    - distance (branch ``"thompson"`` is in :data:`~engage.strategies.laws.MASS_BRANCHES`: the
      logged ``distance_density`` is a *probability*): among the draws at the approach time
      whose best position is ``k`` (event ``E``), the fraction ``q^`` whose best grid point at
      ``k`` is the chosen one, ``g``; ``H`` counts the draws in ``E`` with best point ``g``.
      When the position was chosen from this arrival's own draw at this time (the default
      simulation), ``q^`` estimates ``P(k, g) / P(k)`` and ``p^ q^`` the joint probability of
      the logged ``(k, g)``. An arrival that kept an earlier position decision (two arrivals in
      one step, ``position_interval_minutes``) drew its distance from normals independent of
      that decision; when its own draw does not pick ``k``, it is given the fraction among the
      draws *not* in ``E`` -- in both cases the law of ``g`` given what the arrival's own draw
      did, which keeps importance weights unbiased. Only a position decided at another time
      than the approach (``position_interval_minutes``) makes ``q^`` approximate.

    The relative standard error of a fraction ``p`` of ``S`` draws is ``sqrt((1 - p) / (S p))``,
    about ``1 / sqrt(H)``: at most 5% once ``H = 400``; with fewer hits at ``S_max`` it is
    ``sqrt((1 - p) / (S_max p))`` (for 5% at every ``p >= p_min`` take ``S_max >= 400 / p_min``).
    The data-dependent stop biases ``p^`` by ``O(1 / H)``, about 0.25%. The arrival's own draw,
    which made the logged choice, is counted as one more draw of the same posterior:
    ``p^ = (H + 1) / (S + 1)`` (and ``q^`` likewise), so a logged propensity is never 0 -- an
    action seldom drawn in ``S_max`` draws gets at least ``1 / (S_max + 1)`` -- at the price of
    an upward bias of ``(1 - p) / (S + 1)``, below ``1 / H`` relatively. The decisions are the
    same whatever ``propensity_draws``: the columns before the last keep their meaning.

    *Laws.* :meth:`position_law` and :meth:`distance_law` (what a frozen Thompson target is
    evaluated with) are the same fractions over ``law_draws`` draws ``f = m + L z`` whose normals
    come from ``law_seed`` alone: a deterministic function of the posterior and the time, with
    common random numbers across times and replicates. The distance law is ``P(g | E)`` at the
    same time, falling back to the marginal best point at ``k`` when no draw chose ``k``.

    Args:
        surrogate: The surrogate to learn (copied at each :meth:`start`).
        learner: Preset, engine and refit schedule of the surrogate built when ``surrogate`` is
            ``None`` (default: :attr:`default_preset` on the fast engine).
        n_grid: ``G``, the number of test distances.
        propensity_draws: ``S_max``, the most posterior draws per logged propensity (``0``: log
            ``NaN``, no Monte Carlo, one uniform fewer per arrival).
        law_draws: The number of draws behind :meth:`position_law` and :meth:`distance_law`.
        law_seed: The seed of the laws' normals.

    Raises:
        ConfigError: ``propensity_draws`` or ``law_seed`` is not an integer ``>= 0``, or
            ``law_draws`` is not an integer ``>= 1``.

    Example:
        >>> import numpy as np
        >>> from engage.world.scenario_file import load_scenario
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
        >>> s = ThompsonStrategy(ExactIncrementalGP(), n_grid=11, propensity_draws=20000)
        >>> s.start(load_scenario("paper"), n_replicates=1)
        >>> u = np.random.default_rng(0).random((1, s.n_uniforms))  # one more column: 38
        >>> p = s.choose_position(np.array([9.0]), u)  # the prior: each position 1/3, +- 5%
        >>> bool(abs(p.probability[0] - 1 / 3) < 0.05), s.position_law(np.array([9.0])).shape
        (True, (1, 3))
    """

    name = "thompson"
    description = (
        "Thompson sampling on the grid: the argmax of one joint posterior draw per decision "
        "(BoTorch MaxPosteriorSampling on P x x*)."
    )

    # Class-level defaults: a learner snapshot written before these options existed decodes
    # with the behaviour it had (no Monte Carlo propensities).
    propensity_draws: int = 0
    law_draws: int = DEFAULT_LAW_DRAWS
    law_seed: int = 0

    def __init__(
        self,
        surrogate: Surrogate | None = None,
        *,
        learner: LearnerConfig | None = None,
        n_grid: int = DEFAULT_GRID_POINTS,
        propensity_draws: int = 0,
        law_draws: int = DEFAULT_LAW_DRAWS,
        law_seed: int = 0,
    ):
        super().__init__(surrogate, learner=learner, n_grid=n_grid)
        check("propensity_draws", propensity_draws, Integer(0))
        check("law_draws", law_draws, Integer(1))
        check("law_seed", law_seed, Integer(0))
        self.propensity_draws = propensity_draws
        self.law_draws = law_draws
        self.law_seed = law_seed

    @property
    def n_uniforms(self) -> int:
        """``4 + P G`` (or ``4 + P M``), then one more seeding the Monte Carlo propensities."""
        try:
            scenario, _ = self.scenario_, self.grid_
        except AttributeError:
            raise RuntimeError(
                "ThompsonStrategy.n_uniforms depends on the scenario and the grid: call start()"
            ) from None
        extra = 1 if self.propensity_draws else 0
        return SAMPLE_COLUMNS_START + scenario.n_positions * self._draw_size() + extra

    def _new_surrogate(self) -> Surrogate:
        """The learner's surrogate, asked to keep the square root it samples with every step."""
        surrogate = super()._new_surrogate()
        if isinstance(surrogate, WeightSpaceSampler):
            surrogate.keep_square_root()
        return surrogate

    def _weight_space(self) -> bool:
        return isinstance(self.surrogate_, WeightSpaceSampler)

    def _draw_size(self) -> int:
        if self._weight_space():  # the surrogate is a WeightSpaceSampler
            return int(cast(WeightSpaceSampler, self.surrogate_).n_features)
        return self.grid_.n_points

    def _normals(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """``Phi^-1`` of the sample columns, ``B x P x G`` or ``B x P x M`` (clipped off 0, 1)."""
        n_pos, n_grid = self.scenario_.n_positions, self._draw_size()
        columns = u[:, SAMPLE_COLUMNS_START : SAMPLE_COLUMNS_START + n_pos * n_grid]
        tiny = 2.0**-60
        return ndtri(np.clip(columns, tiny, 1.0 - 2.0**-53)).reshape(-1, n_pos, n_grid)

    def grid_root(
        self, time_h: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Posterior mean (``B x P x G``) and a root ``L`` of its covariance (``B x P x G x G``).

        ``L L^T = S + jitter I`` (:func:`robust_cholesky`); kept until the strategy observes.
        """
        mean, cov = self.grid_joint(time_h)
        return mean, self.cached("root", lambda: robust_cholesky(cov), time_h)

    def sample_grid(self, time_h: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray:
        """The posterior draw ``f`` on the grid at each replicate's time, ``B x P x G``.

        The same ``(time_h, u)`` gives the same draw; within a step it is drawn once.
        """
        return self.cached("draw", lambda: self._sample_grid(time_h, u), time_h, u)

    def _sample_grid(self, time_h: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray:
        if self._weight_space():
            sampler = cast(WeightSpaceSampler, self.surrogate_)
            return sampler.sample_grid(time_h, self.grid_.distances, self._normals(u))
        mean, root = self.grid_root(time_h)
        return mean + np.einsum("bpgh,bph->bpg", root, self._normals(u))

    # -- the laws (Monte Carlo from a fixed seed) ------------------------------------------
    def law_counts(self, time_h: NDArray[np.float64]) -> NDArray[np.int64]:
        """:func:`argmax_counts` of ``law_draws`` draws at each replicate's time, ``B x P x P x G``.

        The normals (chunk ``j``: ``SeedSequence(law_seed, spawn_key=(j,))``) are the same for
        every replicate and time. Kept until the strategy observes.
        """
        return self.cached("law", lambda: self._law_counts(time_h), time_h)

    def _law_counts(self, time_h: NDArray[np.float64]) -> NDArray[np.int64]:
        mean, root = self.grid_root(time_h)
        n_rep, n_pos, n_grid = mean.shape
        counts = np.zeros((n_rep, n_pos, n_pos, n_grid), dtype=np.int64)
        for chunk, start in enumerate(range(0, self.law_draws, MC_CHUNK)):
            size = min(MC_CHUNK, self.law_draws - start)
            z = _chunk_normals(self.law_seed, chunk, (size, n_pos, n_grid))
            for b in range(n_rep):
                counts[b] += argmax_counts(mean[b], root[b], z)
        return counts

    def position_law(self, time_h: NDArray[np.float64]) -> NDArray[np.float64]:
        """``P(k) ~ #{s : argmax_p max_g f^(s)_p[g] = k} / law_draws``, ``B x P``."""
        return self.law_counts(time_h)[:, :, 0, :].sum(axis=-1) / self.law_draws

    def distance_law(self, position: NDArray[np.int64], time_h: NDArray[np.float64]) -> DistanceLaw:
        """Masses ``P(g | k)`` on ``x*``: the best point at ``k`` of the draws choosing ``k``.

        The marginal best point at ``k`` (over all draws) where no draw chose ``k``.
        """
        rows = np.arange(len(position))
        at_k = self.law_counts(time_h)[rows, :, position]  # B x P x G: best position j, point g
        joint, marginal = at_k[rows, position], at_k.sum(axis=1)
        chose = joint.sum(axis=1, keepdims=True)
        masses = np.where(chose > 0, joint / np.maximum(chose, 1), marginal / self.law_draws)
        grid = np.broadcast_to(self.grid_.distances, masses.shape)
        return DistanceLaw.atoms(grid, masses, self.grid_.bounds_m)

    # -- the propensities (Monte Carlo from the arrival's stream) ---------------------------
    def _streams(self, time_h: NDArray[np.float64], u: NDArray[np.float64]) -> list[_RowDraws]:
        """Each replicate's Monte Carlo draws at ``time_h``, seeded by the last column of ``u``."""
        seeds = u[:, self.n_uniforms - 1]
        n_pos, n_grid = self.scenario_.n_positions, self.grid_.n_points

        def fresh() -> list[_RowDraws]:
            return [_RowDraws(int(s * 2.0**53), n_pos, n_grid) for s in seeds]

        return self.cached("propensity", fresh, time_h, u)

    def _position_probability(
        self, position: NDArray[np.int64], time_h: NDArray[np.float64], u: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        n = len(position)
        if not self.propensity_draws:
            return np.full(n, np.nan)
        mean, root = self.grid_root(time_h)
        out = np.empty(n)
        for b, (stream, k) in enumerate(zip(self._streams(time_h, u), position, strict=True)):
            hit = np.zeros(stream.counts.shape[1:], dtype=bool)
            hit[k, 0] = True  # the draws whose best position is k (at any one position's point)
            counts, drawn = stream.until(hit, mean[b], root[b], self.propensity_draws)
            out[b] = (counts[hit].sum() + 1) / (drawn + 1)  # the own draw is a hit
        return out

    def _distance_mass(
        self,
        position: NDArray[np.int64],
        index: NDArray[np.int64],
        time_h: NDArray[np.float64],
        u: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        n = len(position)
        if not self.propensity_draws:
            return np.full(n, np.nan)
        own = best_position(self.sample_grid(time_h, u)) == position
        mean, root = self.grid_root(time_h)
        out = np.empty(n)
        streams = self._streams(time_h, u)
        for b, (stream, k, g) in enumerate(zip(streams, position, index, strict=True)):
            event = np.arange(stream.counts.shape[1]) == k
            if not own[b]:
                event = ~event
            hit = np.zeros(stream.counts.shape[1:], dtype=bool)
            hit[event, k, g] = True
            counts, drawn = stream.until(hit, mean[b], root[b], self.propensity_draws)
            given = counts[event, k].sum()
            out[b] = (counts[hit].sum() + 1) / (given + 1)  # the own draw is in E, a hit
        return out

    # -- the decisions ---------------------------------------------------------------------
    def choose_position(self, time_h: NDArray[np.float64], u: NDArray[np.float64]) -> Decision:
        """``argmax_p max_g f_p[g]`` of one draw at the decision time."""
        self.check_inputs(time_h, u)
        position = best_position(self.sample_grid(time_h, u))
        probability = self._position_probability(position, time_h, u)
        return Decision(position, probability, np.full(len(position), "thompson"))

    def choose_distance(
        self, position: NDArray[np.int64], time_h: NDArray[np.float64], u: NDArray[np.float64]
    ) -> Decision:
        """``x*[argmax_g f_p[g]]`` at the chosen position, from a draw at the approach time."""
        self.check_inputs(time_h, u, position)
        if self._weight_space():
            draw = at_position(self.sample_grid(time_h, u), position)
        else:
            mean, cov = self.grid_joint(time_h)
            mean, cov = at_position(mean, position), at_position(cov, position)  # B x G (x G)
            z = at_position(self._normals(u), position)
            draw = mean + np.einsum("bgh,bh->bg", robust_cholesky(cov), z)
        index = np.argmax(draw, axis=-1)
        mass = self._distance_mass(position, index, time_h, u)
        return Decision(self.grid_.distances[index], mass, np.full(len(index), "thompson"))
