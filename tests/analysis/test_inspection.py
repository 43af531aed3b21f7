import numpy as np
import pandas as pd
import pytest

from engage.analysis.inspection import posterior_grid, surrogate_from_log
from engage.plots import plot_learned_model
from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies import RandomStrategy
from engage.surrogates import make_surrogate


def test_posterior_grid_from_a_simulated_log(paper_world):
    log = simulate(paper_world, RandomStrategy(), SimulationConfig(n_days=3, n_replicates=2))
    gp = surrogate_from_log(log, paper_world, make_surrogate("paper", "exact"), replicate=1)
    counts = log[log["replicate"] == 1]["position"].value_counts()
    assert gp.n_observations[0].tolist() == [counts.get(k, 0) for k in (1, 2, 3)]
    frame = posterior_grid(gp, paper_world, n_time=7, n_distance=6)
    assert len(frame) == 3 * 7 * 6
    np.testing.assert_allclose(frame["upper"] - frame["mean"], 1.959963984540054 * frame["std"])
    assert frame["p_true"].max() <= 0.9 + 1e-12
    fig = plot_learned_model(frame, log[log["replicate"] == 1])
    assert len(fig.axes) == 9 + 3


def test_prior_grid_is_flat_with_prior_variance(paper_world):
    gp = make_surrogate("paper", "fast")
    gp.start(1, 3, paper_world.time_bounds_h, paper_world.distance_bounds_m)
    frame = posterior_grid(gp, paper_world, n_time=3, n_distance=4)
    assert frame["mean"].abs().max() < 1e-12
    np.testing.assert_allclose(frame["std"], 1.0, atol=1e-4)  # s_t + s_d = 0.5 + 0.5


def test_log_without_replicate_column(paper_world):
    log = pd.DataFrame(
        {"time_h": [1.0, 2.0], "position": [1, 1], "distance_m": [1.0, 1.5], "success": [1, 0]}
    )
    gp = surrogate_from_log(log, paper_world, make_surrogate("paper", "exact"))
    assert gp.n_observations.tolist() == [[2, 0, 0]]
    x, y = gp.training_data(0, 0)
    assert y.tolist() == [1.0, 0.0] and x[:, 0].tolist() == pytest.approx([1.0, 2.0])
