"""The laws every strategy states, and the propensities it logs: one contract for all."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

from engage.strategies import STRATEGIES, DistanceLaw, strategy_from_label
from engage.strategies.laws import one_hot, truncated_normal_pdf

WITH_DENSITY = ["paper-mixed", "decaying-mixed:n_half=50", "random"]
DETERMINISTIC = ["greedy", "ucb", "oracle"]


def _learned(label, world, n_rep=4, n_trials=40, seed=0):
    """A strategy that has seen ``n_trials`` random trials in each of ``n_rep`` replicates."""
    strategy = strategy_from_label(label)
    strategy.start(world, n_rep)
    rng = np.random.default_rng(seed)
    lo, hi = world.time_bounds_h
    d_lo, d_hi = world.distance_bounds_m
    for _ in range(n_trials):
        strategy.observe(
            rng.integers(0, world.n_positions, n_rep), rng.uniform(lo, hi, n_rep),
            rng.uniform(d_lo, d_hi, n_rep), rng.random(n_rep) < 0.4, np.ones(n_rep, bool),
        )  # fmt: skip
    return strategy


def test_every_registered_strategy_is_covered():
    covered = {label.partition(":")[0] for label in WITH_DENSITY + DETERMINISTIC}
    assert covered | {"thompson"} == set(STRATEGIES)


@pytest.mark.parametrize("label", WITH_DENSITY + DETERMINISTIC)
@pytest.mark.parametrize("world_name", ["paper", "other"])
def test_logged_propensities_are_the_laws_at_the_choices(label, world_name, paper_world, request):
    world = paper_world if world_name == "paper" else request.getfixturevalue("other_scenario")
    strategy = _learned(label, world)
    rng = np.random.default_rng(1)
    for _ in range(20):
        t = rng.uniform(*world.time_bounds_h, 4)
        u = rng.random((4, strategy.n_uniforms))
        law = strategy.position_law(t)
        assert law.shape == (4, world.n_positions)
        np.testing.assert_allclose(law.sum(axis=1), 1.0, rtol=1e-12)
        chosen = strategy.choose_position(t, u)
        np.testing.assert_allclose(chosen.probability, law[np.arange(4), chosen.value], rtol=1e-12)
        distance = strategy.choose_distance(chosen.value, t, u)
        dlaw = strategy.distance_law(chosen.value, t)
        total = dlaw.continuous_mass + dlaw.atom_mass.sum(axis=1)
        np.testing.assert_allclose(total, 1.0, rtol=1e-12)
        if label in DETERMINISTIC:
            assert dlaw.is_deterministic.all() and np.isinf(distance.probability).all()
            np.testing.assert_allclose(dlaw.atom_value[:, 0], distance.value)
        else:
            density = dlaw.density(distance.value)
            np.testing.assert_allclose(distance.probability, density, rtol=1e-12)


def test_mixed_distance_density_integrates_to_one(paper_world):
    strategy = _learned("paper-mixed", paper_world, n_rep=2)
    law = strategy.distance_law(np.array([0, 2]), np.array([9.0, 11.5]))
    for i in range(2):
        row = law.rows(np.array([i]))
        total, _ = integrate.quad(
            lambda d, row=row: float(row.density(np.array([d]))[0]), 0, 5, limit=200
        )
        assert total == pytest.approx(1.0, abs=1e-8)


def test_expectation_matches_monte_carlo():
    law = DistanceLaw.mixture((0.0, 5.0), [[0.6, 0.2]], [[0.3, 4.0]], 0.5, [0.2])
    f = np.cos
    nodes, weights = np.polynomial.legendre.leggauss(64)
    nodes, weights = 2.5 + 2.5 * nodes, 2.5 * weights
    exact = law.expectation(f(nodes)[None], nodes, weights, np.zeros((1, 0)))[0]
    rng = np.random.default_rng(0)
    # draw from the mixture by rejection against a flat envelope
    x = rng.uniform(0, 5, 400_000)
    keep = (
        rng.random(x.size) * law.density(np.full((1, 1), 0.3)).max() * 1.01
        < law.density(x[None])[0]
    )
    sample = x[keep]
    assert abs(exact - f(sample).mean()) < 4 * f(sample).std() / np.sqrt(sample.size)


def test_atoms_and_point_masses():
    law = DistanceLaw.atoms([[1.0, 2.0]], [[0.25, 0.75]], (0.0, 5.0))
    assert law.mass_at(np.array([2.0])).tolist() == [0.75]
    assert law.density(np.array([2.0])).tolist() == [0.0]
    assert not law.is_deterministic[0]
    assert law.expectation(np.zeros((1, 3)), np.array([1.0, 2.0, 3.0]), np.ones(3),
                           np.array([[4.0, 8.0]]))[0] == 7.0  # fmt: skip
    assert DistanceLaw.uniform(2, (1.0, 3.0)).density(np.array([2.0, 5.0])).tolist() == [0.5, 0.0]
    assert one_hot(np.array([1]), 3, 0.5).tolist() == [[0.0, 0.5, 0.0]]


def test_truncated_normal_pdf_is_the_scipy_law():
    from scipy.stats import truncnorm

    d = np.linspace(0, 5, 11)
    expected = truncnorm.pdf(d, (0 - 4.6) / 0.5, (5 - 4.6) / 0.5, loc=4.6, scale=0.5)
    np.testing.assert_allclose(truncated_normal_pdf(d, 4.6, 0.5, 0.0, 5.0), expected, rtol=1e-12)
