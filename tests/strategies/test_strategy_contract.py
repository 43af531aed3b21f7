"""The contract every strategy keeps: one suite served to all, as the engines' contract is.

Every registered strategy, on the fast engine and on two worlds (the paper's, and the
four-position 16-hour world of ``tests/other_world.py``): the shapes and ranges of its decisions,
the input errors of ``start``, ``choose_position`` and ``choose_distance`` (one error type per
kind of mistake, a message naming the argument), its laws at its choices, reproducibility (the
same uniforms give the same decisions, a copy decides as the original) and the lifecycle
(``start`` forgets what was learned; ``end_day`` and ``observe`` keep the contract). The laws'
own mathematics is in ``test_laws.py``; each strategy's decision rule in its own module.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from engage.strategies import STRATEGIES, LearningStrategy, Strategy, strategy_from_label
from engage.strategies.registry import parse_label
from engage.system.errors import ConfigError, InputDataError

#: One label per registered strategy, each small enough for a contract test (a coarse grid; the
#: fitted preset, whose refits are tested elsewhere, left out).
LABELS: dict[str, str] = {
    "paper-mixed": "paper-mixed:n_grid=11",
    "decaying-mixed": "decaying-mixed:n_grid=11,n_half=20",
    "ucb": "ucb:preset=paper,n_grid=11",
    "thompson": "thompson:preset=paper,n_grid=11",
    "greedy": "greedy:preset=paper,n_grid=11",
    "random": "random",
    "oracle": "oracle",
}
B = 3
#: Strategies that log no propensity by default (Thompson sampling, without
#: ``propensity_draws``: its law has no closed form; ``test_thompson.py`` checks its estimates).
NO_PROPENSITY = {"thompson"}


def test_every_registered_strategy_is_in_the_contract():
    assert set(LABELS) == set(STRATEGIES)


@pytest.fixture(params=["paper", "other"])
def world(request, paper_world, other_scenario):
    return paper_world if request.param == "paper" else other_scenario


def _started(name: str, world, n: int = B) -> Strategy:
    strategy = strategy_from_label(LABELS[name])
    strategy.start(world, n)
    return strategy


def _teach(strategy: Strategy, world, n_trials: int = 12, seed: int = 0) -> None:
    """``n_trials`` random outcomes in every replicate, as Algorithm 1 would report them."""
    rng = np.random.default_rng(seed)
    n = strategy.n_replicates_
    for _ in range(n_trials):
        strategy.observe(
            rng.integers(0, world.n_positions, n),
            rng.uniform(*world.time_bounds_h, n),
            rng.uniform(*world.distance_bounds_m, n),
            rng.random(n) < 0.5,
            np.ones(n, bool),
        )


def _decide(strategy: Strategy, world, seed: int = 1):
    rng = np.random.default_rng(seed)
    n = strategy.n_replicates_
    t = rng.uniform(*world.time_bounds_h, n)
    u = rng.random((n, strategy.n_uniforms))
    position = strategy.choose_position(t, u)
    distance = strategy.choose_distance(position.value, t, u)
    return position, distance


@pytest.mark.parametrize("name", sorted(LABELS))
def test_names_descriptions_and_labels(name):
    cls = STRATEGIES[name]
    assert cls.name == name and cls.description.strip()
    canonical = parse_label(LABELS[name]).format()
    assert parse_label(canonical).format() == canonical  # the canonical label is stable
    assert parse_label(canonical).name == name
    strategy = strategy_from_label(LABELS[name])
    assert strategy.name == name and isinstance(strategy, Strategy)


@pytest.mark.parametrize("name", sorted(LABELS))
def test_decisions_have_the_batch_shape_and_lie_in_the_world(name, world):
    strategy = _started(name, world)
    assert strategy.n_uniforms >= 4
    _teach(strategy, world)
    for seed in range(5):
        position, distance = _decide(strategy, world, seed)
        for decision in (position, distance):
            assert decision.value.shape == decision.probability.shape == decision.branch.shape
            assert decision.value.shape == (B,)
            assert all(isinstance(b, str) and b for b in decision.branch.tolist())
        assert np.issubdtype(position.value.dtype, np.integer)
        assert ((0 <= position.value) & (position.value < world.n_positions)).all()
        lo, hi = world.distance_bounds_m
        assert ((lo <= distance.value) & (distance.value <= hi)).all()
        if name in NO_PROPENSITY:  # stated: NaN unless asked to estimate them
            assert np.isnan(position.probability).all() and np.isnan(distance.probability).all()
            continue
        assert ((0 < position.probability) & (position.probability <= 1)).all()
        assert (distance.probability > 0).all()  # a density, a grid point's mass, or inf


@pytest.mark.parametrize("name", sorted(LABELS))
def test_the_logged_propensities_are_the_laws_at_the_choices(name, world):
    strategy = _started(name, world)
    _teach(strategy, world)
    rng = np.random.default_rng(3)
    t = rng.uniform(*world.time_bounds_h, B)
    u = rng.random((B, strategy.n_uniforms))
    law = strategy.position_law(t)
    assert law.shape == (B, world.n_positions)
    np.testing.assert_allclose(law.sum(axis=1), 1.0, rtol=1e-12)
    position = strategy.choose_position(t, u)
    if name not in NO_PROPENSITY:
        np.testing.assert_allclose(position.probability, law[np.arange(B), position.value])
    distance_law = strategy.distance_law(position.value, t)
    assert distance_law.n == B and distance_law.bounds_m == world.distance_bounds_m
    total = distance_law.continuous_mass + distance_law.atom_mass.sum(axis=1)
    np.testing.assert_allclose(total, 1.0, rtol=1e-12)


@pytest.mark.parametrize("name", sorted(LABELS))
@pytest.mark.parametrize("bad", [0, -1, 2.5, True, "3"])
def test_start_refuses_a_bad_number_of_replicates(name, bad, paper_world):
    strategy = strategy_from_label(LABELS[name])
    with pytest.raises(ConfigError, match=r"n_replicates = .*: must be an integer >= 1"):
        strategy.start(paper_world, bad)


@pytest.mark.parametrize("name", sorted(LABELS))
def test_decisions_refuse_inputs_of_the_wrong_shape(name, world):
    strategy = _started(name, world)
    t = np.full(B, sum(world.time_bounds_h) / 2)
    u = np.full((B, strategy.n_uniforms), 0.5)
    position = np.zeros(B, np.int64)
    cases = [
        (lambda: strategy.choose_position(t[:2], u), "time_h has shape"),
        (lambda: strategy.choose_position(t, u[:2]), "u has shape"),
        (lambda: strategy.choose_position(t, u[:, :2]), "u has 2 columns"),
        (lambda: strategy.choose_distance(position[:2], t, u), "position has shape"),
        (lambda: strategy.choose_distance(position + world.n_positions, t, u), "0-based"),
        (lambda: strategy.choose_distance(position - 1, t, u), "0-based"),
    ]
    for call, words in cases:
        with pytest.raises(InputDataError, match=words):
            call()


@pytest.mark.parametrize("name", sorted(LABELS))
def test_the_same_uniforms_give_the_same_decisions(name, world):
    one, two = _started(name, world), _started(name, world)
    _teach(one, world)
    _teach(two, world)
    copied = copy.deepcopy(one)
    first, again, other = _decide(one, world), _decide(two, world), _decide(copied, world)
    for a, b, c in zip(first, again, other, strict=True):
        np.testing.assert_array_equal(a.value, b.value)
        np.testing.assert_array_equal(a.probability, b.probability)
        np.testing.assert_array_equal(a.value, c.value)
        np.testing.assert_array_equal(a.branch, c.branch)


@pytest.mark.parametrize("name", sorted(LABELS))
def test_start_forgets_what_was_learned(name, world):
    fresh = _started(name, world)
    used = _started(name, world)
    _teach(used, world, n_trials=20, seed=5)
    used.end_day(1)
    used.start(world, B)
    for a, b in zip(_decide(fresh, world), _decide(used, world), strict=True):
        np.testing.assert_array_equal(a.value, b.value)
        np.testing.assert_array_equal(a.probability, b.probability)


@pytest.mark.parametrize("name", sorted(LABELS))
def test_inactive_replicates_learn_nothing(name, world):
    """An observation with ``active`` false leaves that replicate's decisions as they were."""
    strategy = _started(name, world, n=2)
    before = _decide(strategy, world)
    rng = np.random.default_rng(9)
    for _ in range(10):
        strategy.observe(
            rng.integers(0, world.n_positions, 2),
            rng.uniform(*world.time_bounds_h, 2),
            rng.uniform(*world.distance_bounds_m, 2),
            np.ones(2, bool),
            np.array([True, False]),
        )
    after = _decide(strategy, world)
    for a, b in zip(before, after, strict=True):
        assert a.value[1] == b.value[1]
        np.testing.assert_array_equal(a.probability[1], b.probability[1])  # NaN equals NaN here
    if isinstance(strategy, LearningStrategy):
        observed = strategy.surrogate_.n_observations
        assert observed[0].sum() == 10 and observed[1].sum() == 0
