"""Must show (issue 4): with the paper preset, 50 replicates x 30 days, every learning strategy's
mean success rate over days 20-30 is at least 3x the random policy's (the paper: 3.5x after 20
days); so is paper-mixed with the Bernoulli likelihood."""

import pytest

from engage.analysis.summary import daily_rates
from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies import make_strategy
from engage.surrogates import LearnerConfig

CONFIG = SimulationConfig(n_days=30, n_replicates=50, seed=2026)


def late_rate(world, strategy):
    rates = daily_rates(simulate(world, strategy, CONFIG))
    return rates[rates["day"].between(20, 30)]["success_rate"].mean()


@pytest.fixture(scope="module")
def random_rate(paper_world):
    return late_rate(paper_world, make_strategy("random"))


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "likelihood"),
    [
        ("paper-mixed", "gaussian"),
        ("decaying-mixed", "gaussian"),
        ("ucb", "gaussian"),
        ("thompson", "gaussian"),
        ("paper-mixed", "bernoulli"),
    ],
)
def test_learning_beats_random_threefold(paper_world, random_rate, name, likelihood):
    learner = LearnerConfig(preset="paper", engine="fast", likelihood=likelihood)
    rate = late_rate(paper_world, make_strategy(name, learner=learner))
    assert 0.12 < random_rate < 0.14
    assert rate >= 3 * random_rate, f"{name}/{likelihood}: {rate:.3f} vs random {random_rate:.3f}"
