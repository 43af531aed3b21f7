"""The paper's mixed exploration policy (Eqs 7-12) and a variant whose exploration decays.

Use :class:`PaperMixedStrategy` to reproduce the paper: with Table I's probabilities it exploits
the posterior mean 80% of the time, the 95% upper bound 10%, and explores uniformly 10%, for the
position and for the distance alike, and keeps doing so for ever. Use
:class:`DecayingMixedStrategy` for the variant the paper suggests in Sec. IV ("both could easily
be removed if we allow the policy to decrease the rate of exploration as it learns"): the same
rule, with the exploration probabilities (and optionally ``sigma_d^2``) shrinking as the replicate
accumulates trials.

Every decision logs its exact propensity: the total probability (position) or density (distance)
with which the policy, over all its branches, would have produced the logged choice, so logs can
be re-weighted for off-policy evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from engage.paper import Z_95
from engage.strategies.base import DISTANCE_COLUMNS, POSITION_COLUMNS, Decision
from engage.strategies.grid import (
    DEFAULT_GRID_POINTS,
    LearningStrategy,
    at_position,
    best_position,
)
from engage.strategies.laws import DistanceLaw, one_hot, truncated_normal_ppf
from engage.surrogates.base import Surrogate
from engage.surrogates.presets import LearnerConfig
from engage.system.errors import ConfigError
from engage.system.validation import PROBABILITY, Real, check
from engage.world.scenario import Place

__all__ = [
    "BRANCHES",
    "PAPER_POLICY",
    "DecayingMixedStrategy",
    "MixedPolicy",
    "PaperMixedStrategy",
]

#: Branch names of Eqs 9 and 12, by branch code 0, 1, 2.
BRANCHES = np.array(["mean", "ci", "uniform"])

DecisionKind = Literal["position", "distance"]


@dataclass(frozen=True)
class MixedPolicy:
    """The probabilities and spreads of the mixed policy (Eqs 9 and 12).

    Args:
        p_mean: ``P^p_mean``, probability of the mean branch for the position (Eq. 9).
        p_ci: ``P^p_ci``, cumulative probability of the mean and upper-bound branches (Eq. 9).
        p_mean_d: ``P^d_mean`` for the distance (Eq. 12); ``None``: the same as ``p_mean``.
        p_ci_d: ``P^d_ci`` for the distance (Eq. 12); ``None``: the same as ``p_ci``.
        sigma_d2: ``sigma_d^2``, variance (m^2) of the Normal around the chosen distance (Eq. 12).
        z: Multiplier of the standard deviation in the upper bound (Eqs 8 and 11; 1.96 = 95%).

    Raises:
        ConfigError: unless ``0 <= p_mean <= p_ci <= 1`` (each pair), ``sigma_d2 > 0`` and
            ``z >= 0``, all finite.

    Example:
        >>> MixedPolicy(p_mean_d=0.5, p_ci_d=0.7).probabilities("distance")
        (0.5, 0.7)
        >>> PAPER_POLICY.probabilities("position")
        (0.8, 0.9)
    """

    p_mean: float = 0.8
    p_ci: float = 0.9
    p_mean_d: float | None = None
    p_ci_d: float | None = None
    sigma_d2: float = 0.25
    z: float = Z_95

    def __post_init__(self) -> None:
        for decision, mean_name, ci_name in (
            ("position", "p_mean", "p_ci"),
            ("distance", "p_mean_d", "p_ci_d"),
        ):
            lo, hi = self.probabilities(cast(DecisionKind, decision))
            for name, value in ((mean_name, lo), (ci_name, hi)):
                check(name, value, PROBABILITY)
            if lo > hi:
                raise ConfigError(
                    f"{mean_name} = {lo!r} > {ci_name} = {hi!r}: P_ci is cumulative, so it "
                    f"must be >= P_mean (Table I: 0.8 and 0.9)"
                )
        check("sigma_d2", self.sigma_d2, Real(0, closed="neither"), why=" (a variance, m^2)")
        check("z", self.z, Real(0), why=" (1.96 for 95%)")

    def probabilities(self, decision: DecisionKind) -> tuple[float, float]:
        """``(P_mean, P_ci)`` of the ``"position"`` (Eq. 9) or ``"distance"`` (Eq. 12) rule."""
        if decision == "position":
            return self.p_mean, self.p_ci
        if decision != "distance":
            raise ConfigError(f"decision = {decision!r}: must be 'position' or 'distance'")
        p_mean = self.p_mean if self.p_mean_d is None else self.p_mean_d
        p_ci = self.p_ci if self.p_ci_d is None else self.p_ci_d
        return p_mean, p_ci


#: Table I of the paper: ``P_mean = 0.8``, ``P_ci = 0.9`` (position and distance),
#: ``sigma_d^2 = 0.25``, and the 95% bound ``z = 1.96`` of Eqs 8 and 11.
PAPER_POLICY = MixedPolicy()


def _branch(r: NDArray[np.float64], p_mean: NDArray, p_ci: NDArray) -> NDArray[np.int64]:
    """Branch codes of Eqs 9 and 12: 0 if ``r < P_mean``, 1 if ``r < P_ci``, else 2.

    ``r ~ U[0, 1)``, so ``P(r < P) = P`` exactly (``<`` rather than the paper's ``<=`` only makes
    ``P_mean = 0`` mean *never*).
    """
    return np.where(r < p_mean, 0, np.where(r < p_ci, 1, 2))


class PaperMixedStrategy(LearningStrategy):
    r"""The paper's policy: exploit the mean, the 95% upper bound, or explore uniformly.

    With the posterior ``y*`` of each position's GP on the test distances ``x*`` at the decision
    time, and ``r ~ U[0, 1)`` drawn afresh for each decision:

    **Position** (Eqs 7-9)::

        p_mean = argmax_i max(y*)^[i]                                        (7)
        p_std  = argmax_i max(y* + 1.96 sqrt(var(y*)))^[i]                   (8)
        p ~ p_mean if r <= P^p_mean; p_std if P^p_mean < r <= P^p_ci; U{1..|P|} otherwise  (9)

    **Distance** at the chosen position (Eqs 10-12)::

        d_mean = argmax_{x in x*} y*                                         (10)
        d_std  = argmax_{x in x*} (y* + 1.96 sqrt(var(y*)))                  (11)
        d ~ N(d_mean, sigma_d^2) if r <= P^d_mean; N(d_std, sigma_d^2) if P^d_mean < r <= P^d_ci;
            U(min D, max D) otherwise                                         (12)

    Table I: ``P_mean = 0.8``, ``P_ci = 0.9`` for both decisions, ``sigma_d^2 = 0.25``
    (:data:`PAPER_POLICY`).

    *Truncation.* The paper does not say what happens when a Normal draw of Eq. 12 falls outside
    ``D``. Here the Normal is **truncated to D**: the draw is the inverse CDF of the truncated
    Normal at the decision's uniform, so it lies in ``D`` and has exactly that law (no rejection
    loop, no clipping mass at the ends of ``D``).

    *Uniforms.* Position: ``u[:, 0]`` is ``r``, ``u[:, 1]`` picks the uniform position
    (``floor(u |P|)``). Distance: ``u[:, 2]`` is ``r``, ``u[:, 3]`` is the level of the inverse CDF
    (truncated Normal) or of the uniform on ``D``.

    *Propensities* (logged exactly). The probability of the chosen position ``p``, over all
    branches, is
    ``P_mean 1[p = p_mean] + (P_ci - P_mean) 1[p = p_std] + (1 - P_ci) / |P|``;
    the density of the chosen ``d`` is the full mixture of Eq. 12,
    ``P_mean TN(d; d_mean, sigma_d, D) + (P_ci - P_mean) TN(d; d_std, sigma_d, D)
    + (1 - P_ci) / |D|``. Branches are logged as ``"mean"``, ``"ci"``, ``"uniform"``.

    Args:
        surrogate: The surrogate to learn (copied at each :meth:`start`); see
            :class:`~engage.strategies.grid.LearningStrategy`.
        learner: Preset, engine and refit schedule of the surrogate built when ``surrogate`` is
            ``None`` (default: :attr:`default_preset` on the fast engine).
        n_grid: ``G``, the number of test distances ``x*`` (Eqs 10-11).
        policy: The probabilities, ``sigma_d^2`` and ``z`` of Eqs 9 and 12 (default: Table I),
            e.g. ``MixedPolicy(p_mean=0.7, p_ci=0.85)``.

    Raises:
        ConfigError: ``policy`` is not a :class:`MixedPolicy`.

    Example:
        >>> import numpy as np
        >>> from engage.world.scenario_file import load_scenario
        >>> from engage.surrogates.exact import ExactIncrementalGP
        >>> s = PaperMixedStrategy(ExactIncrementalGP())
        >>> s.start(load_scenario("paper"), n_replicates=3)
        >>> one = np.ones(3)
        >>> # one success at position 2 (index 1), 9 h, 1.5 m; then r = 0.5 / 0.85 / 0.95 picks
        >>> # the mean / ci / uniform branch, and u = 0.5 is the median of each distance law
        >>> s.observe(one.astype(int), 9 * one, 1.5 * one, one.astype(bool), one.astype(bool))
        >>> u = np.array([[0.5, 0.0, 0.5, 0.5], [0.85, 0.0, 0.85, 0.5], [0.95, 0.99, 0.95, 0.5]])
        >>> p = s.choose_position(9 * one, u)
        >>> p.value.tolist(), p.branch.tolist(), np.round(p.probability, 4).tolist()
        ([1, 1, 2], ['mean', 'ci', 'uniform'], [0.9333, 0.9333, 0.0333])
        >>> d = s.choose_distance(p.value, 9 * one, u)
        >>> np.round(d.value, 3).tolist(), d.branch.tolist()
        ([1.501, 4.663, 2.5], ['mean', 'ci', 'uniform'])
    """

    name = "paper-mixed"
    #: The paper's method learns with the paper's fixed hyperparameters (Table I) by default.
    default_preset = "paper"
    description = (
        "The paper's policy (Eqs 7-12, Table I): mean 80%, 95% bound 10%, uniform 10%; "
        "distance ~ N(best, 0.25) truncated to D."
    )

    def __init__(
        self,
        surrogate: Surrogate | None = None,
        *,
        learner: LearnerConfig | None = None,
        n_grid: int = DEFAULT_GRID_POINTS,
        policy: MixedPolicy = PAPER_POLICY,
    ):
        super().__init__(surrogate, learner=learner, n_grid=n_grid)
        if not isinstance(policy, MixedPolicy):
            raise ConfigError(f"policy = {policy!r}: must be a MixedPolicy (e.g. PAPER_POLICY)")
        self.policy = policy

    # -- the schedule: constant here, overridden by DecayingMixedStrategy ---------------------
    def branch_probabilities(
        self, n_trials: ArrayLike, decision: DecisionKind
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(P_mean, P_ci)`` after ``n_trials`` trials (broadcast to its shape); constant here."""
        n = np.asarray(n_trials, dtype=np.float64)
        p_mean, p_ci = self.policy.probabilities(decision)
        return np.full(n.shape, p_mean), np.full(n.shape, p_ci)

    def distance_variance(self, n_trials: ArrayLike) -> NDArray[np.float64]:
        """``sigma_d^2`` after ``n_trials`` trials (broadcast to its shape); constant here."""
        return np.full(np.shape(n_trials), float(self.policy.sigma_d2))

    # -- the laws (what the decisions draw from) ------------------------------------------
    def _position_rule(self, time_h: NDArray[np.float64]) -> _PositionRule:
        """The candidates of Eqs 7 and 8 and the branch probabilities of Eq. 9."""
        post = self.grid_posterior(time_h)
        p_mean, p_ci = self.branch_probabilities(self.n_trials, "position")
        return _PositionRule(
            best_position(post.mean),  # Eq. 7
            best_position(post.upper(self.policy.z)),  # Eq. 8
            post.mean.shape[1],
            p_mean,
            p_ci,
        )

    def position_law(self, time_h: NDArray[np.float64]) -> NDArray[np.float64]:
        """Eq. 9's law: ``P_mean 1[k = p_mean] + (P_ci - P_mean) 1[k = p_std] + (1 - P_ci)/|P|``."""
        return self._position_rule(time_h).law()

    def _distance_rule(
        self, position: NDArray[np.int64], time_h: NDArray[np.float64]
    ) -> _DistanceRule:
        """The centres of Eqs 10 and 11, ``sigma_d`` and the branch probabilities of Eq. 12."""
        post = self.grid_posterior(time_h)
        grid = self.grid_.distances
        mean = at_position(post.mean, position)  # B x G
        std = at_position(post.std, position)
        n = self.n_trials
        p_mean, p_ci = self.branch_probabilities(n, "distance")
        return _DistanceRule(
            grid[np.argmax(mean, axis=-1)],  # Eq. 10
            grid[np.argmax(mean + self.policy.z * std, axis=-1)],  # Eq. 11
            np.sqrt(self.distance_variance(n)),
            self.grid_.bounds_m,
            p_mean,
            p_ci,
        )

    def distance_law(self, position: NDArray[np.int64], time_h: NDArray[np.float64]) -> DistanceLaw:
        """Eq. 12's law: ``P_mean TN(d_mean) + (P_ci - P_mean) TN(d_std) + (1 - P_ci) U(D)``."""
        return self._distance_rule(position, time_h).law()

    # -- the decisions: a draw from each law, and the law at the draw -------------------------
    def choose_position(self, time_h: NDArray[np.float64], u: NDArray[np.float64]) -> Decision:
        """Eq. 9: the branch picks a candidate of Eqs 7-8 or a uniform position; its law's mass."""
        self.check_inputs(time_h, u)
        rule = self._position_rule(time_h)
        r, w = u[:, POSITION_COLUMNS.start], u[:, POSITION_COLUMNS.start + 1]
        uniform = np.minimum((w * rule.n_positions).astype(np.int64), rule.n_positions - 1)
        branch = _branch(r, rule.p_mean, rule.p_ci)
        position = np.choose(branch, [rule.mean_at, rule.upper_at, uniform])
        probability = rule.law()[np.arange(position.size), position]
        return Decision(position, probability, BRANCHES[branch])

    def choose_distance(
        self, position: NDArray[np.int64], time_h: NDArray[np.float64], u: NDArray[np.float64]
    ) -> Decision:
        """Eq. 12 (Normals truncated to D): a draw from the distance law, and its density there."""
        self.check_inputs(time_h, u, position)
        rule = self._distance_rule(position, time_h)
        lo, hi = rule.bounds_m
        r, w = u[:, DISTANCE_COLUMNS.start], u[:, DISTANCE_COLUMNS.start + 1]
        branch = _branch(r, rule.p_mean, rule.p_ci)
        centre = np.where(branch == 0, rule.mean_at, rule.upper_at)
        distance = np.where(
            branch == 2, lo + w * (hi - lo), truncated_normal_ppf(w, centre, rule.sigma, lo, hi)
        )
        return Decision(distance, rule.law().density(distance), BRANCHES[branch])


@dataclass(frozen=True)
class _DistanceRule:
    """Eq. 12 at one decision, per replicate: its two centres, ``sigma_d`` and probabilities.

    Args:
        mean_at: ``B`` distances of Eq. 10 (the best posterior mean).
        upper_at: ``B`` distances of Eq. 11 (the best upper bound).
        sigma: ``B`` standard deviations ``sigma_d`` of the Normals.
        bounds_m: ``D``.
        p_mean: ``B`` probabilities of the mean branch.
        p_ci: ``B`` cumulative probabilities of the mean and ci branches.
    """

    mean_at: NDArray[np.float64]
    upper_at: NDArray[np.float64]
    sigma: NDArray[np.float64]
    bounds_m: tuple[float, float]
    p_mean: NDArray[np.float64]
    p_ci: NDArray[np.float64]

    def law(self) -> DistanceLaw:
        """The :class:`~engage.strategies.laws.DistanceLaw` of Eq. 12."""
        return DistanceLaw.mixture(
            self.bounds_m,
            weights=np.stack([self.p_mean, self.p_ci - self.p_mean], axis=1),
            centres=np.stack([self.mean_at, self.upper_at], axis=1),
            sigma=self.sigma,
            uniform=1.0 - self.p_ci,
        )


@dataclass(frozen=True)
class _PositionRule:
    """Eq. 9 at one decision time, per replicate: its two candidates and branch probabilities.

    Args:
        mean_at: ``B`` positions of Eq. 7 (the best posterior mean).
        upper_at: ``B`` positions of Eq. 8 (the best upper bound).
        n_positions: ``|P|``.
        p_mean: ``B`` probabilities of the mean branch.
        p_ci: ``B`` cumulative probabilities of the mean and ci branches.
    """

    mean_at: NDArray[np.int64]
    upper_at: NDArray[np.int64]
    n_positions: int
    p_mean: NDArray[np.float64]
    p_ci: NDArray[np.float64]

    def law(self) -> NDArray[np.float64]:
        """The ``B x P`` table of Eq. 9's probabilities."""
        return (
            one_hot(self.mean_at, self.n_positions, self.p_mean)
            + one_hot(self.upper_at, self.n_positions, self.p_ci - self.p_mean)
            + ((1.0 - self.p_ci) / self.n_positions)[:, None]
        )


class DecayingMixedStrategy(PaperMixedStrategy):
    r"""The mixed policy of Eqs 7-12 with exploration that decays as the replicate learns.

    Sec. IV attributes most of the gap to the optimum to exploration that never stops ("could
    easily be removed if we allow the policy to decrease the rate of exploration as it learns").
    Here the exploration probability ``epsilon = 1 - P_mean`` (the ci and uniform branches
    together) shrinks with the replicate's number of trials so far ``n``, both branches by the
    same factor so their ratio is kept:

    ``f(n) = (1 + n / n_half)^(-power)``,
    ``epsilon(n) = epsilon_0 f(n)`` with ``epsilon_0 = 1 - P_mean`` (Table I: 0.2),
    ``P_mean(n) = 1 - (1 - P_mean) f(n)``,  ``P_ci(n) = 1 - (1 - P_ci) f(n)``,

    for the position (Eq. 9) and the distance (Eq. 12) alike. With ``power = 1`` exploration halves
    after ``n_half`` trials and the total number of exploratory choices still grows without bound
    (as ``log n``), so every position keeps being revisited. With ``decay_sigma_d`` the
    variance of the distance Normal shrinks the same way, ``sigma_d^2(n) = sigma_d^2 f(n)``.
    Decisions and logged propensities are those of :class:`PaperMixedStrategy` with these
    probabilities, so they stay exact.

    Args:
        surrogate: As :class:`PaperMixedStrategy`.
        n_half: Trials after which exploration has fallen by ``2^-power`` (default 500, about
            six days of the paper scenario's ~80 approaches a day).
        power: Exponent of the schedule (1: ``epsilon ~ 1/n`` eventually).
        decay_sigma_d: Shrink ``sigma_d^2`` with the same factor.
        **mixed: ``learner``, ``n_grid`` and ``policy``, as :class:`PaperMixedStrategy`; the
            policy's ``P_mean``, ``P_ci`` and ``sigma_d^2`` are the values at ``n = 0`` (so
            ``epsilon_0 = 1 - P_mean``).

    Raises:
        ConfigError: ``n_half`` or ``power`` is not a positive number, or ``policy`` is invalid.

    Example:
        >>> import numpy as np
        >>> s = DecayingMixedStrategy(n_half=500)
        >>> p_mean, p_ci = s.branch_probabilities(np.array([0, 500, 1500]), "position")
        >>> np.round(1 - p_mean, 3).tolist(), np.round(p_ci - p_mean, 3).tolist()
        ([0.2, 0.1, 0.05], [0.1, 0.05, 0.025])
    """

    name = "decaying-mixed"
    description = (
        "The paper's policy with exploration (ci + uniform) shrinking as "
        "(1 + n/n_half)^-power with the replicate's trials n (Sec. IV's suggested fix)."
    )

    def __init__(
        self,
        surrogate: Surrogate | None = None,
        *,
        n_half: float = 500.0,
        power: float = 1.0,
        decay_sigma_d: bool = False,
        **mixed: Any,
    ):
        super().__init__(surrogate, **mixed)
        self.n_half = n_half
        self.power = power
        self.decay_sigma_d = decay_sigma_d
        self._check_schedule()

    def _check_schedule(self) -> None:
        for name in ("n_half", "power"):
            check(name, getattr(self, name), Real(0, closed="neither"))

    def start(self, scenario: Place, n_replicates: int) -> None:
        """Validate the schedule (raising :class:`ConfigError`), then reset."""
        self._check_schedule()
        super().start(scenario, n_replicates)

    def decay_factor(self, n_trials: ArrayLike) -> NDArray[np.float64]:
        """``f(n) = (1 + n / n_half)^(-power)``: 1 at ``n = 0``, falling towards 0."""
        n = np.asarray(n_trials, dtype=np.float64)
        return (1.0 + n / self.n_half) ** (-self.power)

    def branch_probabilities(
        self, n_trials: ArrayLike, decision: DecisionKind
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(1 - (1 - P_mean) f(n), 1 - (1 - P_ci) f(n))`` for each ``n`` in ``n_trials``."""
        p_mean, p_ci = self.policy.probabilities(decision)
        f = self.decay_factor(n_trials)
        return 1.0 - (1.0 - p_mean) * f, 1.0 - (1.0 - p_ci) * f

    def distance_variance(self, n_trials: ArrayLike) -> NDArray[np.float64]:
        """``sigma_d^2 f(n)`` with ``decay_sigma_d``, else ``sigma_d^2``."""
        if not self.decay_sigma_d:
            return super().distance_variance(n_trials)
        return float(self.policy.sigma_d2) * self.decay_factor(n_trials)
