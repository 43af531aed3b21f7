"""Shared logs of the off-policy evaluation tests (small, simulated once per session)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def mixed_log(paper_world):
    """Four days of the paper's mixed policy, three robots, in the paper's world."""
    from engage.simulation import SimulationConfig, simulate
    from engage.strategies import strategy_from_label

    config = SimulationConfig(n_days=4, n_replicates=3, seed=11)
    return simulate(paper_world, strategy_from_label("paper-mixed"), config)


@pytest.fixture(scope="session")
def random_log(paper_world):
    """Four days of the random baseline, two robots."""
    from engage.simulation import SimulationConfig, simulate
    from engage.strategies import RandomStrategy

    return simulate(paper_world, RandomStrategy(), SimulationConfig(n_days=4, n_replicates=2))


@pytest.fixture(scope="session")
def other_mixed_log(other_scenario):
    """Four days of decaying-mixed in the four-position world of tests/other_world.py."""
    from engage.simulation import SimulationConfig, simulate
    from engage.strategies import strategy_from_label

    config = SimulationConfig(n_days=4, n_replicates=2, seed=3)
    return simulate(other_scenario, strategy_from_label("decaying-mixed:n_half=100"), config)
