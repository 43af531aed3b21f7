"""Properties of every strategy's laws, for random times, random trial histories and two worlds.

For every registered strategy (:data:`engage.strategies.STRATEGIES`, built from its bare label
with its defaults), after Hypothesis feeds it a random history of trials -- random positions,
times in ``T``, distances in ``D``, outcomes and active replicates, possibly followed by the end
of a day (a hyperparameter refit for the ``fitted`` learners) -- and at random times of day:

- the position law ``position_law(t)`` is a ``B x P`` table of non-negative numbers whose rows
  sum to one (within 1e-12);
- the distance law ``distance_law(k, t)`` is a probability law on ``D``: non-negative weights,
  positive spreads, atoms inside ``D``, a non-negative density, and the density's integral over
  ``D`` (adaptive quadrature, independent of the law's own normalisation) plus the atoms' masses
  is one (within 1e-9);

on the paper's world (3 positions, 0-12 h, 0-5 m) and on ``tests/other_world.py``'s (4 positions,
6-22 h, 0.5-4 m).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from other_world import OTHER_WORLD_TOML
from scipy import integrate

from engage.strategies import STRATEGIES, DistanceLaw, Strategy, strategy_from_label
from engage.world.scenario import Scenario
from engage.world.scenario_file import load_scenario, scenario_from_text

#: Loaded once here: Hypothesis refuses function-scoped fixtures such as ``other_scenario``.
WORLDS: dict[str, Scenario] = {
    "paper": load_scenario("paper"),
    "other": scenario_from_text(OTHER_WORLD_TOML, "other.toml"),
}
#: Every registered strategy, by its bare label (its own defaults: preset, engine, policy) ...
LABELS = list(STRATEGIES)
#: ... and learners that take other code paths: the exact engine, the shared model across
#: positions, the probit likelihood, and refits after a few trials.
VARIANTS = [
    "paper-mixed:engine=exact",
    "paper-mixed:engine=exact,position_correlation=0.5",
    "paper-mixed:likelihood=bernoulli",
    "thompson:engine=exact,preset=paper",
    "ucb:min_trials_to_fit=3",
]


@st.composite
def histories(draw: st.DrawFn, world: Scenario, n_rep: int) -> list[tuple[np.ndarray, ...]]:
    """Up to 20 rounds of ``observe`` arguments for ``n_rep`` replicates in ``world``."""
    t_lo, t_hi = world.time_bounds_h
    d_lo, d_hi = world.distance_bounds_m

    def column(elements: st.SearchStrategy) -> st.SearchStrategy:
        return st.lists(elements, min_size=n_rep, max_size=n_rep)

    rounds = []
    for _ in range(draw(st.integers(min_value=0, max_value=20))):
        rounds.append(
            (
                np.array(draw(column(st.integers(0, world.n_positions - 1))), dtype=np.int64),
                np.array(draw(column(st.floats(t_lo, t_hi)))),
                np.array(draw(column(st.floats(d_lo, d_hi)))),
                np.array(draw(column(st.booleans())), dtype=bool),
                np.array(draw(column(st.booleans())), dtype=bool),
            )
        )
    return rounds


@st.composite
def learned_cases(draw: st.DrawFn, label: str, world: Scenario):
    """A strategy after a random history, and the times and positions to ask its laws at."""
    n_rep = draw(st.integers(min_value=1, max_value=3))
    strategy = strategy_from_label(label)
    strategy.start(world, n_rep)
    for position, time_h, distance_m, success, active in draw(histories(world, n_rep)):
        strategy.observe(position, time_h, distance_m, success, active)
    if draw(st.booleans()):
        strategy.end_day(1)  # a refit for the fitted learners; nothing for the others
    times = np.array(
        draw(st.lists(st.floats(*world.time_bounds_h), min_size=n_rep, max_size=n_rep))
    )
    positions = draw(
        st.lists(st.integers(0, world.n_positions - 1), min_size=n_rep, max_size=n_rep)
    )
    return strategy, times, np.array(positions, dtype=np.int64)


def test_every_registered_strategy_is_covered():
    assert set(LABELS) == set(STRATEGIES) and len(STRATEGIES) >= 7


def assert_position_law(law: np.ndarray, n_rep: int, n_positions: int) -> None:
    assert law.shape == (n_rep, n_positions)
    assert np.all(np.isfinite(law)) and np.all(law >= 0.0)
    np.testing.assert_allclose(law.sum(axis=1), 1.0, rtol=0.0, atol=1e-12)


def assert_distance_law(law: DistanceLaw, n_rep: int, bounds: tuple[float, float]) -> None:
    lo, hi = bounds
    assert law.n == n_rep and law.bounds_m == bounds
    assert np.all(law.normal_weight >= 0.0) and np.all(law.uniform_weight >= 0.0)
    assert np.all(law.atom_mass >= 0.0)
    assert np.all(law.normal_sigma[law.normal_weight > 0] > 0.0)
    assert np.all((law.atom_value >= lo) & (law.atom_value <= hi))
    assert np.all(law.density(np.broadcast_to(np.linspace(lo, hi, 201), (n_rep, 201))) >= 0.0)
    for i in range(n_rep):
        row = law.rows(np.array([i]))
        centres = row.normal_centre[0][(row.normal_centre[0] > lo) & (row.normal_centre[0] < hi)]
        continuous, _ = integrate.quad(
            lambda d, row=row: float(row.density(np.array([d]))[0]),
            lo,
            hi,
            points=sorted(set(centres.tolist())) or None,
            limit=200,
            epsabs=1e-12,
            epsrel=1e-12,
        )
        total = continuous + float(row.atom_mass.sum())
        assert abs(total - 1.0) <= 1e-9, (i, continuous, row)


def check_laws(strategy: Strategy, times: np.ndarray, positions: np.ndarray) -> None:
    world = strategy.scenario_
    n_rep = len(times)
    assert_position_law(strategy.position_law(times), n_rep, world.n_positions)
    assert_distance_law(strategy.distance_law(positions, times), n_rep, world.distance_bounds_m)


@pytest.mark.parametrize("label", LABELS + VARIANTS)
@settings(max_examples=8, deadline=None)
@given(data=st.data())
def test_laws_on_the_paper_world_are_probability_laws(label, data):
    check_laws(*data.draw(learned_cases(label, WORLDS["paper"])))


@pytest.mark.parametrize("label", LABELS + VARIANTS)
@settings(max_examples=8, deadline=None)
@given(data=st.data())
def test_laws_on_the_other_world_are_probability_laws(label, data):
    check_laws(*data.draw(learned_cases(label, WORLDS["other"])))
