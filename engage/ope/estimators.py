"""Importance-weighted estimates of a target policy's success rate from logged trials.

Use these to score a frozen strategy (the *target* policy) on trials that another strategy (the
*logging* policy) chose, once each trial's importance weight ``w_i`` is known -- the target's
probability (a position) or smoothed density (a distance, :mod:`engage.ope.smoothing`) over the
logging one's, both recorded in the trial log. What to use when:

* :func:`ips` -- inverse propensity scoring: unbiased when the weights are exact, but its variance
  grows with the weights, and it can leave ``[0, 1]``.
* :func:`snips` -- self-normalised IPS: divides by ``sum w`` instead of ``n``; stays within the
  rewards' range, is slightly biased (consistent), and is usually steadier when a few weights
  dominate.
* :func:`doubly_robust` -- uses a reward model (e.g. the surrogate's predicted success
  probability) as a control variate: unbiased when either the weights or the model are right.
* :func:`effective_sample_size` -- Kish's ``n_eff``: how many unweighted trials the estimate is
  worth. Report it beside every estimate; a small ``n_eff`` means the log says little about the
  target.
* :func:`pareto_k` -- the shape of the weights' upper tail (Pareto-smoothed importance
  sampling's diagnostic; above 0.7 PSIS calls the tail too heavy to trust).
* :class:`OPESums` -- all of the above from running sums, for a log read in pieces (days, files,
  workers) and merged afterwards.

Intervals that respect the dependence of one day's trials are in :mod:`engage.ope.bootstrap`.

Every function checks its arrays (1-D, one value per trial, finite, weights ``>= 0``) and raises
:class:`~engage.system.errors.ConfigError` naming the argument; empty arrays give NaN estimates.

Example:
    >>> ips([1.0, 0.0, 1.0], [2.0, 2.0, 0.25])
    0.75
    >>> round(snips([1.0, 0.0, 1.0], [2.0, 2.0, 0.25]), 4)
    0.5294
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

from engage.system.errors import ConfigError

__all__ = [
    "OPESums",
    "checked_trials",
    "doubly_robust",
    "dr_terms",
    "effective_sample_size",
    "ips",
    "pareto_k",
    "snips",
]

#: Above this Pareto shape the weights' tail is too heavy to trust an importance-weighted
#: estimate (Vehtari, Simpson, Gelman, Yao & Gabry, "Pareto smoothed importance sampling", 2024).
PARETO_K_LIMIT = 0.7

Vector = NDArray[np.float64]


def _plural(count: int, noun: str) -> str:
    return f"{count} {noun}" if count == 1 else f"{count} {noun}s"


def _vector(name: str, values: ArrayLike) -> Vector:
    """``values`` as a finite 1-D float64 array, or a :class:`ConfigError` naming ``name``."""
    try:
        x = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ConfigError(
            f"{name}: cannot be read as numbers ({err}); give one number per trial"
        ) from err
    if x.ndim != 1:
        raise ConfigError(f"{name}: has shape {x.shape}; it must be 1-D, one value per trial")
    bad = ~np.isfinite(x)
    if bad.any():
        raise ConfigError(
            f"{name}: {_plural(int(bad.sum()), 'non-finite value')} (first at index "
            f"{int(np.argmax(bad))}); every value must be finite"
        )
    return x


def _weights(weight: ArrayLike) -> Vector:
    """``weight`` as a finite 1-D float64 array of values ``>= 0``, or a :class:`ConfigError`."""
    w = _vector("weight", weight)
    negative = w < 0
    if negative.any():
        raise ConfigError(
            f"weight: {_plural(int(negative.sum()), 'negative value')} (first at index "
            f"{int(np.argmax(negative))}); importance weights must be >= 0"
        )
    return w


def checked_trials(
    reward: ArrayLike,
    weight: ArrayLike,
    q_logged: ArrayLike | None = None,
    q_target: ArrayLike | None = None,
) -> tuple[Vector, Vector, Vector | None, Vector | None]:
    """The trial arrays as float64 vectors, checked; the two reward-model arrays both or neither.

    Raises:
        ConfigError: An array is not 1-D, not finite, of another length than ``reward``, a weight
            is negative, or only one of ``q_logged`` and ``q_target`` is given.
    """
    r = _vector("reward", reward)
    w = _weights(weight)
    if w.size != r.size:
        raise ConfigError(
            f"weight: has {w.size} values, reward has {r.size}; give one value per trial"
        )
    if (q_logged is None) != (q_target is None):
        given, missing = ("q_logged", "q_target") if q_target is None else ("q_target", "q_logged")
        raise ConfigError(
            f"{given}: given without {missing}; the doubly robust terms need both (or neither)"
        )
    if q_logged is None or q_target is None:
        return r, w, None, None
    checked = []
    for name, values in (("q_logged", q_logged), ("q_target", q_target)):
        q = _vector(name, values)
        if q.size != r.size:
            raise ConfigError(
                f"{name}: has {q.size} values, reward has {r.size}; give one value per trial"
            )
        checked.append(q)
    return r, w, checked[0], checked[1]


def dr_terms(r: Vector, w: Vector, q_logged: Vector, q_target: Vector) -> Vector:
    """Per-trial doubly robust terms ``q_target + w (r - q_logged)``, shape ``n``."""
    return q_target + w * (r - q_logged)


def _ratio(numerator: float, denominator: float) -> float:
    """``numerator / denominator``, NaN when the denominator is 0."""
    return float(numerator) / float(denominator) if denominator != 0 else math.nan


def ips(reward: ArrayLike, weight: ArrayLike) -> float:
    """Inverse propensity scoring (IPS) estimate of the target policy's mean reward.

    ``V_IPS = (1 / n) sum_i w_i r_i``, as Open Bandit Pipeline's ``InverseProbabilityWeighting``
    (with ``w_i = pi_e(a_i | x_i) / pi_b(a_i | x_i)``) and, with kernel weights ``w_i = K_h(d_i -
    c_i) / pi_b(d_i | x_i)``, its ``KernelizedInverseProbabilityWeighting``.

    Args:
        reward: ``n`` rewards ``r_i`` (0/1 successes in engage; any finite reals are accepted).
        weight: ``n`` importance weights ``w_i >= 0``.

    Returns:
        The estimate; NaN when ``n = 0``.

    Raises:
        ConfigError: The arrays are not 1-D, not finite, of unequal length, or a weight is < 0.

    Example:
        >>> ips([1.0, 0.0, 1.0], [2.0, 2.0, 0.25])  # (2 + 0 + 0.25) / 3
        0.75
    """
    r, w, _, _ = checked_trials(reward, weight)
    return _ratio(np.sum(w * r), r.size)


def snips(reward: ArrayLike, weight: ArrayLike) -> float:
    """Self-normalised IPS (SNIPS) estimate of the target policy's mean reward.

    ``V_SNIPS = sum_i w_i r_i / sum_i w_i``, as Open Bandit Pipeline's
    ``SelfNormalizedInverseProbabilityWeighting`` (and, with kernel weights,
    ``KernelizedSelfNormalizedInverseProbabilityWeighting``), and the ratio Vowpal Wabbit's
    ``estimators`` SNIPS keeps as two running sums.

    Args:
        reward: ``n`` rewards ``r_i``.
        weight: ``n`` importance weights ``w_i >= 0``.

    Returns:
        The estimate; NaN when ``sum w = 0`` (no trial the target could have made, or ``n = 0``).

    Raises:
        ConfigError: The arrays are not 1-D, not finite, of unequal length, or a weight is < 0.

    Example:
        >>> snips([1.0, 0.0, 1.0], [2.0, 2.0, 0.25])  # 2.25 / 4.25 = 9 / 17
        0.5294117647058824
    """
    r, w, _, _ = checked_trials(reward, weight)
    return _ratio(np.sum(w * r), np.sum(w))


def doubly_robust(
    reward: ArrayLike, weight: ArrayLike, q_logged: ArrayLike, q_target: ArrayLike
) -> float:
    """Doubly robust (DR) estimate of the target policy's mean reward.

    ``V_DR = (1 / n) sum_i [q_pi(x_i) + w_i (r_i - q(a_i, x_i))]``, with ``q(a, x)`` the reward
    model and ``q_pi(x) = E_{a ~ pi(. | x)} q(a, x)`` its average over the target policy, as Open
    Bandit Pipeline's ``DoublyRobust`` (Dudik et al., 2014). For a deterministic target
    over a continuous action smoothed by a kernel, Open Bandit Pipeline's
    ``KernelizedDoublyRobust`` uses the reward model at the target action in both places:
    pass ``q_logged = q_target = q(c_i, x_i)`` to reproduce it.

    Args:
        reward: ``n`` rewards ``r_i``.
        weight: ``n`` importance weights ``w_i >= 0``.
        q_logged: ``n`` reward-model values at the logged action, ``q(a_i, x_i)``.
        q_target: ``n`` reward-model values averaged over the target policy, ``q_pi(x_i)``.

    Returns:
        The estimate; NaN when ``n = 0``.

    Raises:
        ConfigError: An array is not 1-D, not finite, of another length than ``reward``, or a
            weight is < 0.

    Example:
        >>> # (0.6 + 2 * 0.4) + (0.35 + 2 * (0 - 0.2)) + (0.22 + 0.25 * 0.3), over 3
        >>> round(doubly_robust([1, 0, 1], [2, 2, 0.25], [0.6, 0.2, 0.7], [0.6, 0.35, 0.22]), 6)
        0.548333
    """
    if q_logged is None or q_target is None:
        missing = "q_logged" if q_logged is None else "q_target"
        raise ConfigError(f"{missing}: is None; the doubly robust estimate needs both q arrays")
    r, w, ql, qt = checked_trials(reward, weight, q_logged, q_target)
    assert ql is not None and qt is not None  # both q arrays given: checked_trials returns both
    return _ratio(np.sum(dr_terms(r, w, ql, qt)), r.size)


def effective_sample_size(weight: ArrayLike) -> float:
    """Kish's effective sample size of importance weights.

    ``n_eff = (sum_i w_i)^2 / sum_i w_i^2``: ``n`` for equal weights, 1 when one weight carries
    everything. Computed on ``w / max w`` so that large weights do not overflow.

    Args:
        weight: ``n`` importance weights ``w_i >= 0``.

    Returns:
        ``n_eff`` in ``[1, n]``; 0 when every weight is 0 (or ``n = 0``).

    Raises:
        ConfigError: ``weight`` is not 1-D, not finite, or has a negative value.

    Example:
        >>> effective_sample_size([1.0, 1.0, 1.0, 1.0])
        4.0
        >>> effective_sample_size([0.0, 0.0, 3.0])
        1.0
    """
    w = _weights(weight)
    top = float(w.max()) if w.size else 0.0
    if top == 0.0:
        return 0.0
    s = w / top
    return float(np.sum(s) ** 2 / np.sum(s * s))


def _gpd_shape(x: Vector) -> float:
    """Zhang & Stephens (2009)'s estimate of a generalised Pareto shape from excesses ``x > 0``.

    The profile-likelihood-weighted estimator used by Pareto-smoothed importance sampling, with
    its weakly informative prior pulling ``k`` towards 0.5 by ``10 / (n + 10)``.
    """
    x = np.sort(x)
    n = x.size
    m = 30 + int(math.sqrt(n))
    b = 1.0 - np.sqrt(m / (np.arange(1, m + 1) - 0.5))
    b = b / (3.0 * x[int(n / 4 + 0.5) - 1]) + 1.0 / x[-1]
    k = np.mean(np.log1p(-b[:, None] * x[None, :]), axis=1)
    log_l = n * (np.log(b / -k) - k - 1.0)
    weight = 1.0 / np.exp(log_l[None, :] - log_l[:, None]).sum(axis=1)
    weight /= weight.sum()
    b_hat = float(np.sum(b * weight))
    k_hat = float(np.mean(np.log1p(-b_hat * x)))
    return (k_hat * n + 10 * 0.5) / (n + 10)


def pareto_k(weight: ArrayLike) -> float:
    """The Pareto shape ``k`` of the largest importance weights (PSIS's reliability diagnostic).

    A generalised Pareto law is fitted (Zhang & Stephens 2009) to the excesses of the largest
    ``M = min(n / 5, 3 sqrt(n))`` weights over the next one, as Pareto-smoothed importance
    sampling does (Vehtari et al. 2024). ``k < 0.5``: the weights have a finite variance;
    ``0.5 <= k < 0.7``: PSIS still trusts the estimate; ``k >= 0.7`` (:data:`PARETO_K_LIMIT`):
    too heavy a tail. :func:`engage.ope.evaluate.evaluate` warns above 0.7; on engage's
    simulated logs the effective sample size's share of the trials separated covering intervals
    from failing ones better (docs/ope.md).

    Args:
        weight: ``n`` importance weights ``w_i >= 0``.

    Returns:
        ``k``, or NaN when fewer than 5 distinct tail weights exist (``n`` below about 25).

    Example:
        >>> rng = np.random.default_rng(0)
        >>> round(pareto_k((1 - rng.random(4000)) ** -0.8), 1)  # a tail of shape 0.8
        0.8
    """
    w = _weights(weight)
    n = w.size
    tail = int(min(math.ceil(0.2 * n), math.ceil(3 * math.sqrt(n))))
    if n < 25 or tail < 5:
        return math.nan
    ordered = np.sort(w)
    excess = ordered[-tail:] - ordered[-tail - 1]
    excess = excess[excess > 0]
    if excess.size < 5:
        return math.nan
    return _gpd_shape(excess)


@dataclass(frozen=True)
class OPESums:
    """Running sums from which IPS, SNIPS, DR and Kish's ESS follow; mergeable.

    The estimates are ratios of sums, so a log read in pieces gives the same estimates as the
    whole once the pieces' sums are added -- as Vowpal Wabbit's ``estimators`` keep IPS and SNIPS
    (an example count and weighted sums, updated by ``add_example`` and added with ``+``):
    ``IPS = S_wr / n``, ``SNIPS = S_wr / S_w``, ``DR = S_dr / n``, ``ESS = S_w^2 / S_w2``,

    with ``S_w = sum w_i``, ``S_w2 = sum w_i^2``, ``S_wr = sum w_i r_i`` and ``S_dr =
    sum_i [q_target_i + w_i (r_i - q_logged_i)]``. Merging adds the sums and counts and takes the
    larger maximum: associative and commutative up to float rounding, with :meth:`empty` as its
    identity. Build from arrays with :meth:`from_arrays`.

    Args:
        n: Number of trials.
        sum_w: ``S_w``.
        sum_w2: ``S_w2``.
        sum_wr: ``S_wr``.
        sum_dr: ``S_dr`` over the trials that came with reward-model values.
        n_dr: How many trials came with reward-model values; :attr:`dr` is NaN unless all did.
        max_w: Largest weight seen (0 when none).
        n_zero: How many trials had weight 0.

    Example:
        >>> a = OPESums.from_arrays([1.0, 0.0], [2.0, 2.0])
        >>> b = OPESums.from_arrays([1.0], [0.25])
        >>> (a + b).ips, (a + b).n, (a + b).max_weight
        (0.75, 3, 2.0)
    """

    n: int = 0
    sum_w: float = 0.0
    sum_w2: float = 0.0
    sum_wr: float = 0.0
    sum_dr: float = 0.0
    n_dr: int = 0
    max_w: float = 0.0
    n_zero: int = 0

    @classmethod
    def empty(cls) -> OPESums:
        """The sums of no trials, the identity of :meth:`merge`.

        Example:
            >>> OPESums.empty().n, OPESums.empty().ess
            (0, 0.0)
        """
        return cls()

    @classmethod
    def from_arrays(
        cls,
        reward: ArrayLike,
        weight: ArrayLike,
        q_logged: ArrayLike | None = None,
        q_target: ArrayLike | None = None,
    ) -> OPESums:
        """The sums of ``n`` trials.

        Args:
            reward: ``n`` rewards ``r_i``.
            weight: ``n`` importance weights ``w_i >= 0``.
            q_logged: ``n`` reward-model values at the logged action, or ``None``.
            q_target: ``n`` reward-model values averaged over the target, or ``None``; give both
                or neither.

        Returns:
            The sums; ``sum_dr`` and ``n_dr`` are 0 without reward-model values.

        Raises:
            ConfigError: As :func:`doubly_robust` does.

        Example:
            >>> s = OPESums.from_arrays([1, 0, 1], [2, 2, 0.25], [0.6, 0.2, 0.7], [0.6, 0.35, 0.22])
            >>> round(s.dr, 6), round(s.snips, 6)
            (0.548333, 0.529412)
        """
        r, w, ql, qt = checked_trials(reward, weight, q_logged, q_target)
        has_dr = ql is not None and qt is not None
        return cls(
            n=int(r.size),
            sum_w=float(np.sum(w)),
            sum_w2=float(np.sum(w * w)),
            sum_wr=float(np.sum(w * r)),
            sum_dr=(
                float(np.sum(dr_terms(r, w, ql, qt))) if ql is not None and qt is not None else 0.0
            ),
            n_dr=int(r.size) if has_dr else 0,
            max_w=float(w.max()) if w.size else 0.0,
            n_zero=int(np.count_nonzero(w == 0)),
        )

    def merge(self, other: OPESums) -> OPESums:
        """The sums of both sets of trials.

        Args:
            other: Sums of other trials.

        Returns:
            New sums: counts and sums added, ``max_w`` the larger.

        Example:
            >>> OPESums.from_arrays([1.0], [3.0]).merge(OPESums.empty()).ips
            3.0
        """
        if not isinstance(other, OPESums):
            raise ConfigError(f"other: is a {type(other).__name__}; only OPESums merge")
        added = {
            f.name: getattr(self, f.name) + getattr(other, f.name)
            for f in fields(self)
            if f.name != "max_w"
        }
        return OPESums(max_w=max(self.max_w, other.max_w), **added)

    def __add__(self, other: object) -> OPESums:
        if not isinstance(other, OPESums):
            return NotImplemented
        return self.merge(other)

    @property
    def ips(self) -> float:
        """``S_wr / n``, as :func:`ips`; NaN when ``n = 0``."""
        return _ratio(self.sum_wr, self.n)

    @property
    def snips(self) -> float:
        """``S_wr / S_w``, as :func:`snips`; NaN when ``S_w = 0``."""
        return _ratio(self.sum_wr, self.sum_w)

    @property
    def dr(self) -> float:
        """``S_dr / n``, as :func:`doubly_robust`; NaN unless every trial had model values."""
        if self.n == 0 or self.n_dr != self.n:
            return math.nan
        return _ratio(self.sum_dr, self.n)

    @property
    def ess(self) -> float:
        """``S_w^2 / S_w2``, as :func:`effective_sample_size`; 0 when every weight is 0."""
        return self.sum_w**2 / self.sum_w2 if self.sum_w2 > 0 else 0.0

    @property
    def max_weight(self) -> float:
        """The largest weight; NaN when ``n = 0``."""
        return self.max_w if self.n > 0 else math.nan

    @property
    def zero_share(self) -> float:
        """Share of trials with weight 0 (ones the target would never make); NaN if ``n = 0``."""
        return _ratio(self.n_zero, self.n)
