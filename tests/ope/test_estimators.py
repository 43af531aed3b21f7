"""engage.ope.estimators: IPS, SNIPS, DR and ESS against hand-computed values; running sums."""

from __future__ import annotations

import math
from functools import reduce

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engage.ope.estimators import (
    OPESums,
    doubly_robust,
    effective_sample_size,
    ips,
    snips,
)
from engage.ope.smoothing import kernel, smoothed_weight
from engage.system.errors import ConfigError

# --- three discrete trials, two actions (Open Bandit Pipeline's IPW, SNIPW and DR by hand) ---
# trial  a  pi_b(a)  pi_e(a)  w     r   q(x, .)      pi_e(. | x)  q_pi = sum pi_e q   q(a, x)
#   1    0   0.5      1.0     2.0   1   [0.6, 0.3]   [1.0, 0.0]   0.6                0.6
#   2    1   0.25     0.5     2.0   0   [0.5, 0.2]   [0.5, 0.5]   0.35               0.2
#   3    0   0.8      0.2     0.25  1   [0.7, 0.1]   [0.2, 0.8]   0.14 + 0.08 = 0.22 0.7
# IPS   = (2 + 0 + 0.25) / 3 = 0.75
# SNIPS = 2.25 / (2 + 2 + 0.25) = 2.25 / 4.25 = 9 / 17
# DR    = [(0.6 + 2 (1 - 0.6)) + (0.35 + 2 (0 - 0.2)) + (0.22 + 0.25 (1 - 0.7))] / 3
#       = (1.4 - 0.05 + 0.295) / 3 = 1.645 / 3
# ESS   = 4.25^2 / (4 + 4 + 0.0625) = 18.0625 / 8.0625
ACTION = np.array([0, 1, 0])
PI_B = np.array([0.5, 0.25, 0.8])
PI_E = np.array([[1.0, 0.0], [0.5, 0.5], [0.2, 0.8]])
Q = np.array([[0.6, 0.3], [0.5, 0.2], [0.7, 0.1]])
REWARD = np.array([1.0, 0.0, 1.0])
WEIGHT = PI_E[np.arange(3), ACTION] / PI_B
Q_LOGGED = Q[np.arange(3), ACTION]
Q_TARGET = (PI_E * Q).sum(axis=1)


def test_discrete_trials_by_hand():
    np.testing.assert_allclose(WEIGHT, [2.0, 2.0, 0.25], rtol=1e-15)
    np.testing.assert_allclose(Q_TARGET, [0.6, 0.35, 0.22], rtol=1e-15)
    assert ips(REWARD, WEIGHT) == pytest.approx(0.75, rel=1e-14)
    assert snips(REWARD, WEIGHT) == pytest.approx(9 / 17, rel=1e-14)
    assert doubly_robust(REWARD, WEIGHT, Q_LOGGED, Q_TARGET) == pytest.approx(1.645 / 3, rel=1e-14)
    assert effective_sample_size(WEIGHT) == pytest.approx(18.0625 / 8.0625, rel=1e-14)


# --- four trials with a deterministic target distance: Open Bandit Pipeline's kernelized
# estimators. Epanechnikov kernel, h = 1, D = [0, 4], logging density pi_b(d) = 1/4 (uniform).
# trial  d    c    r   u = (d - c)/h  K(u)               plain w = K/h/pi_b   M_h(c)  smoothed w
#   1    1.0  1.5  1   -0.5           0.75 * 0.75=0.5625  2.25                1       2.25
#   2    2.0  2.0  0    0.0           0.75                3.0                 1       3.0
#   3    3.5  2.0  1    1.5           0                   0                   1       0
#   4    0.2  0.0  1    0.2           0.75 * 0.96=0.72    2.88                1/2     5.76
# (M_h(0) = F(4) - F(0) = 1 - 1/2: the target sits at the edge.)
# Kernel IPS   = (2.25 + 2.88) / 4 = 5.13 / 4 = 1.2825; smoothed: (2.25 + 5.76) / 4 = 2.0025
# Kernel SNIPS = 5.13 / (2.25 + 3 + 2.88) = 5.13 / 8.13;   smoothed: 8.01 / 11.01
# Kernel DR (OBP: q(x_i, c_i) in both places, q = [0.5, 0.4, 0.6, 0.8]):
#   [0.5 + 2.25 * 0.5] + [0.4 + 3 * (-0.4)] + [0.6 + 0] + [0.8 + 2.88 * 0.2]
#   = 1.625 - 0.8 + 0.6 + 1.376 = 2.801, / 4 = 0.70025
#   smoothed: 1.625 - 0.8 + 0.6 + (0.8 + 5.76 * 0.2 = 1.952) = 3.377, / 4 = 0.84425
D_LOGGED = np.array([1.0, 2.0, 3.5, 0.2])
D_TARGET = np.array([1.5, 2.0, 2.0, 0.0])
K_REWARD = np.array([1.0, 0.0, 1.0, 1.0])
K_Q = np.array([0.5, 0.4, 0.6, 0.8])
PSCORE = np.full(4, 0.25)
H = 1.0
BOUNDS = (0.0, 4.0)


def _obp_kernel_ipw(reward, a, pscore, target, h):
    """Open Bandit Pipeline's KernelizedInverseProbabilityWeighting, restated."""
    return float(np.mean(kernel((target - a) / h, "epanechnikov") * reward / pscore / h))


def _obp_kernel_snipw(reward, a, pscore, target, h):
    k = kernel((target - a) / h, "epanechnikov") / pscore
    return float(np.mean(k * reward) / np.mean(k))


def _obp_kernel_dr(reward, a, pscore, target, h, q):
    k = kernel((target - a) / h, "epanechnikov")
    return float(np.mean(k * (reward - q) / pscore / h + q))


def test_kernelized_trials_by_hand_plain_kernel():
    w = kernel((D_LOGGED - D_TARGET) / H, "epanechnikov") / H / PSCORE
    np.testing.assert_allclose(w, [2.25, 3.0, 0.0, 2.88], rtol=1e-14)
    assert ips(K_REWARD, w) == pytest.approx(1.2825, rel=1e-14)
    assert snips(K_REWARD, w) == pytest.approx(5.13 / 8.13, rel=1e-14)
    assert doubly_robust(K_REWARD, w, K_Q, K_Q) == pytest.approx(0.70025, rel=1e-14)
    # ... which are Open Bandit Pipeline's formulas:
    args = (K_REWARD, D_LOGGED, PSCORE, D_TARGET, H)
    assert ips(K_REWARD, w) == pytest.approx(_obp_kernel_ipw(*args), rel=1e-14)
    assert snips(K_REWARD, w) == pytest.approx(_obp_kernel_snipw(*args), rel=1e-14)
    assert doubly_robust(K_REWARD, w, K_Q, K_Q) == pytest.approx(
        _obp_kernel_dr(*args, K_Q), rel=1e-14
    )


def test_kernelized_trials_by_hand_smoothed_kernel():
    w = smoothed_weight(D_LOGGED, D_TARGET, H, BOUNDS, "epanechnikov") / PSCORE
    np.testing.assert_allclose(w, [2.25, 3.0, 0.0, 5.76], rtol=1e-14)
    assert ips(K_REWARD, w) == pytest.approx(2.0025, rel=1e-14)
    assert snips(K_REWARD, w) == pytest.approx(8.01 / 11.01, rel=1e-14)
    assert doubly_robust(K_REWARD, w, K_Q, K_Q) == pytest.approx(0.84425, rel=1e-14)


def test_unit_weights_give_the_sample_mean_exactly():
    rng = np.random.default_rng(3)
    r = rng.integers(0, 2, size=37).astype(float)
    w = np.ones(37)
    assert ips(r, w) == r.mean()
    assert snips(r, w) == r.mean()
    assert effective_sample_size(w) == 37.0
    sums = OPESums.from_arrays(r, w)
    assert sums.ips == r.mean() and sums.snips == r.mean() and sums.ess == 37.0
    # DR with unit weights: sum q_target / n + mean(r - q_logged); with q_logged = q_target it
    # is the sample mean up to rounding.
    q = rng.uniform(size=37)
    assert doubly_robust(r, w, q, q) == pytest.approx(r.mean(), rel=1e-13)


def test_effective_sample_size_edges():
    assert effective_sample_size([]) == 0.0
    assert effective_sample_size([0.0, 0.0]) == 0.0
    assert effective_sample_size([0.0, 5.0, 0.0]) == 1.0
    assert effective_sample_size([1e200, 1e200]) == 2.0  # no overflow
    assert OPESums.from_arrays([0.0, 0.0], [0.0, 0.0]).ess == 0.0


def test_empty_arrays_give_nan_estimates():
    assert math.isnan(ips([], []))
    assert math.isnan(snips([], []))
    assert math.isnan(doubly_robust([], [], [], []))
    empty = OPESums.from_arrays([], [], [], [])
    assert empty.n == 0
    for value in (empty.ips, empty.snips, empty.dr, empty.max_weight, empty.zero_share):
        assert math.isnan(value)
    assert empty == OPESums.empty() + OPESums.empty()


def test_snips_is_nan_when_every_weight_is_zero():
    assert math.isnan(snips([1.0, 0.0], [0.0, 0.0]))
    assert ips([1.0, 0.0], [0.0, 0.0]) == 0.0
    sums = OPESums.from_arrays([1.0, 0.0], [0.0, 0.0])
    assert math.isnan(sums.snips) and sums.zero_share == 1.0 and sums.max_weight == 0.0


def test_sums_reproduce_the_functions():
    sums = OPESums.from_arrays(REWARD, WEIGHT, Q_LOGGED, Q_TARGET)
    assert sums.ips == ips(REWARD, WEIGHT)
    assert sums.snips == snips(REWARD, WEIGHT)
    assert sums.dr == doubly_robust(REWARD, WEIGHT, Q_LOGGED, Q_TARGET)
    assert sums.ess == pytest.approx(effective_sample_size(WEIGHT), rel=1e-14)
    assert sums.max_weight == 2.0 and sums.zero_share == 0.0
    assert math.isnan(OPESums.from_arrays(REWARD, WEIGHT).dr)


def test_dr_is_nan_when_a_merged_part_lacks_the_reward_model():
    with_q = OPESums.from_arrays(REWARD, WEIGHT, Q_LOGGED, Q_TARGET)
    without = OPESums.from_arrays(REWARD, WEIGHT)
    assert math.isnan((with_q + without).dr)
    assert not math.isnan((with_q + with_q).dr)
    assert (with_q + without).ips == pytest.approx(ips(REWARD, WEIGHT), rel=1e-14)


# --- properties: permutation invariance and merging (Hypothesis) ---


@st.composite
def trial_arrays(draw, max_size: int = 30):
    n = draw(st.integers(min_value=1, max_value=max_size))
    seed = draw(st.integers(min_value=0, max_value=2**32 - 1))
    rng = np.random.default_rng(seed)
    reward = rng.integers(0, 2, size=n).astype(float)
    weight = rng.exponential(2.0, size=n) * (rng.uniform(size=n) > 0.2)  # some exact zeros
    q_logged = rng.uniform(size=n)
    q_target = rng.uniform(size=n)
    return reward, weight, q_logged, q_target, rng


def _close(a: float, b: float, scale: float = 1.0) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return bool(np.isclose(a, b, rtol=1e-12, atol=1e-12 * scale))


@settings(max_examples=50, deadline=None)
@given(trial_arrays())
def test_estimates_do_not_depend_on_the_order_of_trials(data):
    reward, weight, q_logged, q_target, rng = data
    p = rng.permutation(reward.size)
    scale = float(np.sum(np.abs(q_target) + weight))  # the size of the DR terms
    assert _close(ips(reward, weight), ips(reward[p], weight[p]))
    assert _close(snips(reward, weight), snips(reward[p], weight[p]))
    assert _close(
        doubly_robust(reward, weight, q_logged, q_target),
        doubly_robust(reward[p], weight[p], q_logged[p], q_target[p]),
        scale,
    )
    assert _close(effective_sample_size(weight), effective_sample_size(weight[p]))


FIELDS = ("n", "sum_w", "sum_w2", "sum_wr", "sum_dr", "n_dr", "max_w", "n_zero")


def _same_sums(a: OPESums, b: OPESums, scale: float) -> bool:
    return all(_close(float(getattr(a, f)), float(getattr(b, f)), scale) for f in FIELDS)


@settings(max_examples=50, deadline=None)
@given(trial_arrays(max_size=40), st.integers(min_value=1, max_value=6))
def test_merged_chunks_equal_the_bulk_sums(data, n_chunks):
    reward, weight, q_logged, q_target, rng = data
    n = reward.size
    cuts = np.sort(rng.integers(0, n + 1, size=n_chunks - 1))  # empty chunks allowed
    pieces = [
        OPESums.from_arrays(r, w, ql, qt)
        for r, w, ql, qt in zip(
            *(np.split(x, cuts) for x in (reward, weight, q_logged, q_target)), strict=True
        )
    ]
    bulk = OPESums.from_arrays(reward, weight, q_logged, q_target)
    scale = float(np.sum(np.abs(q_target) + weight + weight**2))
    left = reduce(OPESums.merge, pieces, OPESums.empty())
    right = reduce(lambda acc, s: s + acc, reversed(pieces), OPESums.empty())
    shuffled = sum((pieces[i] for i in rng.permutation(len(pieces))), OPESums.empty())
    assert isinstance(shuffled, OPESums)
    for merged in (left, right, shuffled):
        assert _same_sums(merged, bulk, scale)
        for prop in ("ips", "snips", "dr", "ess", "max_weight", "zero_share"):
            assert _close(getattr(merged, prop), getattr(bulk, prop), scale), prop


@settings(max_examples=50, deadline=None)
@given(trial_arrays(max_size=12), trial_arrays(max_size=12), trial_arrays(max_size=12))
def test_merge_is_associative(a, b, c):
    x, y, z = (OPESums.from_arrays(*t[:4]) for t in (a, b, c))
    scale = sum(float(np.sum(np.abs(t[3]) + t[1] + t[1] ** 2)) for t in (a, b, c))
    assert _same_sums((x + y) + z, x + (y + z), scale)
    assert _same_sums(x + OPESums.empty(), x, scale)


# --- input checks ---


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: ips([1, 0, 1], [1, -1, 1]), r"weight: 1 negative value \(first at index 1\)"),
        (
            lambda: snips(np.ones(9), [1, 1, 1, 1, 1, 1, 1, -2, -1]),
            r"weight: 2 negative values \(first at index 7\); importance weights must be >= 0",
        ),
        (lambda: ips([1, 0], [1.0, np.nan]), r"weight: 1 non-finite value \(first at index 1\)"),
        (lambda: ips([np.inf, 0], [1.0, 1.0]), r"reward: 1 non-finite value \(first at index 0\)"),
        (lambda: ips([1, 0, 1], [1, 1]), r"weight: has 2 values, reward has 3"),
        (lambda: ips([[1, 0]], [1, 1]), r"reward: has shape \(1, 2\); it must be 1-D"),
        (lambda: ips(1.0, 1.0), r"reward: has shape \(\); it must be 1-D"),
        (lambda: ips(["a"], [1.0]), r"reward: cannot be read as numbers"),
        (
            lambda: doubly_robust([1, 0], [1, 1], [0.5], [0.5, 0.5]),
            r"q_logged: has 1 values, reward has 2",
        ),
        (
            lambda: doubly_robust([1, 0], [1, 1], None, [0.5, 0.5]),
            r"q_logged: is None; the doubly robust estimate needs both",
        ),
        (
            lambda: OPESums.from_arrays([1, 0], [1, 1], q_target=[0.5, 0.5]),
            r"q_target: given without q_logged",
        ),
        (
            lambda: OPESums.from_arrays([1, 0], [1, 1], [0.5, np.nan], [0.5, 0.5]),
            r"q_logged: 1 non-finite value \(first at index 1\)",
        ),
        (lambda: effective_sample_size([1.0, -0.5]), r"weight: 1 negative value"),
        (lambda: OPESums.empty().merge(3), r"other: is a int; only OPESums merge"),
    ],
)
def test_bad_inputs_raise_config_errors_naming_the_argument(call, match):
    with pytest.raises(ConfigError, match=match):
        call()


def test_adding_something_else_is_a_type_error():
    with pytest.raises(TypeError):
        OPESums.empty() + 1.0  # noqa: B018


def test_pareto_k_reads_the_tail_shape():
    """Weights with a generalised Pareto tail of shape k: k recovered within its noise."""
    from engage.ope.estimators import PARETO_K_LIMIT, pareto_k

    rng = np.random.default_rng(3)
    light = pareto_k(np.exp(0.3 * rng.normal(size=2000)))
    heavy = pareto_k((1 - rng.random(5000)) ** -1.0)
    assert light < 0.3 < PARETO_K_LIMIT < heavy
    assert abs(pareto_k((1 - rng.random(20000)) ** -0.5) - 0.5) < 0.15
    assert np.isnan(pareto_k(np.ones(100))) and np.isnan(pareto_k(np.ones(10)))
