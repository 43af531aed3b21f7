import math

import numpy as np
import pytest
import torch
from botorch.acquisition.analytic import UpperConfidenceBound

from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies.ucb import PAPER_BETA, UCBStrategy, srinivas_beta
from engage.surrogates.botorch_model import SurrogateModel
from engage.surrogates.exact import ExactIncrementalGP
from engage.system.errors import ConfigError

G = 11
GRID = np.linspace(0.0, 5.0, G)


def _posterior():
    mean = np.stack([0.6 - 0.1 * GRID, 0.2 + 0.05 * GRID, np.full(G, 0.3)])
    var = np.stack([np.full(G, 0.01), np.full(G, 0.04), 0.01 + 0.02 * GRID])
    return mean, var


@pytest.fixture()
def stub(make_stub):
    mean, var = _posterior()
    return make_stub(mean, var=var)


def test_botorch_reference_case(paper_world, make_stub):
    # BoTorch's own UCB test: mean 0.5, variance 1, beta 1 -> 1.5.
    strategy = UCBStrategy(make_stub(np.full((3, G), 0.5), var=np.ones((3, G))), n_grid=G, beta=1.0)
    strategy.start(paper_world, 2)
    np.testing.assert_allclose(strategy.acquisition(np.array([1.0, 2.0])), 1.5, rtol=1e-12)


def test_ucb_is_mean_plus_196_sd_and_decisions_are_its_argmax(paper_world, stub):
    strategy = UCBStrategy(stub, n_grid=G)
    assert strategy.beta == pytest.approx(1.96**2) and PAPER_BETA == pytest.approx(3.8416)
    strategy.start(paper_world, 3)
    time_h = np.array([8.0, 9.0, 10.0])
    mean, var = _posterior()
    expected = mean + 1.96 * np.sqrt(var)
    ucb = strategy.acquisition(time_h)
    assert ucb.shape == (3, 3, G)
    np.testing.assert_allclose(ucb, np.broadcast_to(expected, ucb.shape), rtol=1e-12)
    np.testing.assert_array_equal(strategy.surrogate_.times_seen[-1], time_h)

    position = strategy.choose_position(time_h, np.zeros((3, 4)))
    best_p = int(np.unravel_index(expected.argmax(), expected.shape)[0])
    assert best_p == 2  # 0.3 + 1.96 sqrt(0.11) at 5 m beats 0.6 + 0.196 at 0 m
    assert position.value.tolist() == [best_p] * 3
    assert position.probability.tolist() == [1.0] * 3
    assert position.branch.tolist() == ["ucb"] * 3

    at = np.array([0, 1, 2])
    distance = strategy.choose_distance(at, time_h, np.zeros((3, 4)))
    np.testing.assert_allclose(distance.value, GRID[expected.argmax(-1)])
    assert np.isinf(distance.probability).all() and (distance.branch == "ucb").all()


def test_ucb_agrees_with_botorch_on_the_plain_surrogate_model(paper_world, stub):
    # The strategy's grid fast path and BoTorch's UCB on SurrogateModel (predict_points).
    strategy = UCBStrategy(stub, n_grid=G)
    strategy.start(paper_world, 2)
    time_h = np.array([3.0, 4.0])
    grid = torch.as_tensor(GRID)
    X = torch.stack(
        torch.broadcast_tensors(torch.as_tensor(time_h)[None, :, None], grid[:, None, None]), -1
    ).expand(G, 2, 3, 2)[..., None, :]
    # beta as a float64 tensor: a Python float becomes a float32 buffer in BoTorch (sqrt(beta)
    # off by 8e-8 relative), which the strategy avoids.
    beta = torch.tensor(PAPER_BETA, dtype=torch.float64)
    plain = UpperConfidenceBound(SurrogateModel(strategy.surrogate_), beta=beta)(X)
    np.testing.assert_allclose(
        strategy.acquisition(time_h), plain.permute(1, 2, 0).detach().numpy(), rtol=1e-12
    )


def test_srinivas_schedule_values():
    t = np.array([1, 2, 10, 100])
    expected = [2 * math.log(153 * k**2 * math.pi**2 / (6 * 0.1)) for k in t]
    np.testing.assert_allclose(srinivas_beta(153, t, 0.1), expected, rtol=1e-14)
    assert srinivas_beta(153, 1, 0.1) == pytest.approx(15.6614, abs=1e-4)
    assert np.all(np.diff(srinivas_beta(153, np.arange(1, 50), 0.05)) > 0)


def test_srinivas_beta_per_replicate(paper_world, stub):
    strategy = UCBStrategy(stub, n_grid=G, beta="srinivas", delta=0.2)
    strategy.start(paper_world, 2)
    strategy.surrogate_.counts[:] = [[0, 0, 0], [40, 30, 29]]  # 0 and 99 trials so far
    beta = strategy.beta_values(strategy.n_trials)
    expected_beta = 2 * np.log(3 * G * np.array([1, 100]) ** 2 * math.pi**2 / (6 * 0.2))
    np.testing.assert_allclose(beta, expected_beta, rtol=1e-14)
    mean, var = _posterior()
    ucb = strategy.acquisition(np.zeros(2))
    for b in range(2):
        np.testing.assert_allclose(ucb[b], mean + np.sqrt(expected_beta[b] * var), rtol=1e-12)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"beta": "gp-ucb"},
        {"beta": -1.0},
        {"beta": float("inf")},
        {"beta": "srinivas", "delta": 1.5},
    ],
)
def test_invalid_beta_is_a_config_error(paper_world, stub, kwargs):
    with pytest.raises(ConfigError):
        UCBStrategy(stub, n_grid=G, **kwargs).start(paper_world, 1)


def test_simulation_with_the_exact_gp_is_deterministic(paper_world):
    config = SimulationConfig(n_days=1, n_replicates=2, seed=5)
    runs = [
        simulate(paper_world, UCBStrategy(ExactIncrementalGP(), n_grid=26), config) for _ in "ab"
    ]
    assert runs[0].equals(runs[1])
    log = runs[0]
    assert (log["position_prob"] == 1.0).all() and np.isinf(log["distance_density"]).all()
    assert np.isin(log["distance_m"], np.linspace(0, 5, 26)).all()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"beta": "gp-ucb"}, "beta = 'gp-ucb'"), ({"beta": "srinivas", "delta": 0.0}, "delta = 0.0")],
)
def test_invalid_beta_is_refused_at_construction(stub, kwargs, match):
    with pytest.raises(ConfigError, match=match):
        UCBStrategy(stub, n_grid=G, **kwargs)
