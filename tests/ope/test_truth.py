"""true_value: the exact value of a frozen policy, checked against closed forms and simulation."""

from __future__ import annotations

import numpy as np
import pytest

from engage.ope.logdata import ope_log
from engage.ope.targets import fit_target
from engage.ope.truth import smoothed_value, true_value
from engage.runs.simulation import SimulationConfig, simulate
from engage.world.baselines import optimal_expected, random_expected


@pytest.mark.parametrize("world_name", ["paper", "other"])
def test_baselines_equal_the_exact_rates(world_name, request, paper_world):
    world = paper_world if world_name == "paper" else request.getfixturevalue("other_scenario")
    log = simulate(world, _random(), SimulationConfig(n_days=1))
    data = ope_log(log, world)
    assert true_value(fit_target("random", world, data, 0))[0] == pytest.approx(
        random_expected(world), abs=1e-6
    )
    assert true_value(fit_target("oracle", world, data, 0))[0] == pytest.approx(
        optimal_expected(world), abs=2e-4
    )


def _random():
    from engage.strategies import RandomStrategy

    return RandomStrategy()


@pytest.mark.parametrize("label", ["paper-mixed", "greedy"])
def test_the_truth_is_what_the_frozen_policy_achieves(label, mixed_log, paper_world):
    """Simulating the frozen policy on fresh people: mean p_true within 4 standard errors."""
    data = ope_log(mixed_log, paper_world)
    target = fit_target(label, paper_world, data, fit_days=3)
    truth = true_value(target)
    run = simulate(paper_world, target.as_strategy(), SimulationConfig(n_days=6, n_replicates=3))
    mean = run.groupby("replicate").p_true.agg(["mean", "std", "size"])
    z = (mean["mean"] - truth) / (mean["std"] / np.sqrt(mean["size"]))
    assert (np.abs(z) < 4).all(), z.tolist()


def test_the_kernel_bias_shrinks_like_h_squared_inside_d(mixed_log, paper_world):
    """Kallus & Zhou: the smoothing bias of an interior point mass is O(h^2)."""
    data = ope_log(mixed_log, paper_world)
    target = fit_target("oracle", paper_world, data, 0)
    truth = true_value(target, time_panels=24)
    h = np.array([0.05, 0.1, 0.2])
    bias = np.array([smoothed_value(target, x, time_panels=24)[0] - truth[0] for x in h])
    slopes = np.diff(np.log(np.abs(bias))) / np.diff(np.log(h))
    np.testing.assert_allclose(slopes, 2.0, atol=0.15)
    assert (bias < 0).all()  # smoothing a maximum lowers it
    # no point masses: the smoothed value is the value
    mixed = fit_target("paper-mixed", paper_world, data, 2)
    np.testing.assert_allclose(
        smoothed_value(mixed, 0.3, time_panels=12), true_value(mixed, time_panels=12)
    )
