"""The family of worlds: the seeded generator (engage/world/family.py) and the built-in
scenarios."""

import json
import re

import numpy as np
import pytest
from engage_cli import run_cli

from engage.world.baselines import (
    arrivals_per_day_expected,
    optimal_expected,
    quadrature,
    random_expected,
)
from engage.world.family import WorldSpec, generate_world, generate_worlds
from engage.world.scenario import BumpModel, GridModel
from engage.world.scenario_file import builtin_scenarios, load_scenario, scenario_from_text
from engage.world.scenario_file import scenario_to_toml as to_toml

N_WORLDS = 200
SPEC = WorldSpec()
TOL = 1e-9


@pytest.fixture(scope="module")
def worlds():
    return generate_worlds(N_WORLDS, seed=0)


def _within(x, bounds, tol=TOL):
    return bounds[0] - tol <= x <= bounds[1] + tol


# -- the generator ------------------------------------------------------------------------------


def test_same_seed_same_world_other_seed_other_world():
    assert generate_world(5) == generate_world(5)
    assert to_toml(generate_world(5)) == to_toml(generate_world(5))
    assert generate_world(5) != generate_world(6)
    assert generate_world(5).name == "generated-5"
    assert generate_worlds(3, seed=5)[0] == generate_world(5)


def test_every_generated_world_is_valid_and_reads_back(worlds):
    assert [w.name for w in worlds] == [f"generated-{i}" for i in range(N_WORLDS)]
    assert len({to_toml(w) for w in worlds}) == N_WORLDS
    for w in worlds:
        assert scenario_from_text(to_toml(w), w.name) == w


def test_positions_and_bumps_within_the_stated_ranges(worlds):
    counts, bump_counts, kinds = set(), set(), []
    for w in worlds:
        assert w.time_bounds_h == SPEC.time_bounds_h
        assert w.distance_bounds_m == SPEC.distance_bounds_m
        assert _within(w.n_positions, SPEC.n_positions)
        counts.add(w.n_positions)
        day, reach = w.day_length_h, w.distance_range_m
        for position in w.positions:
            model = position.model
            kinds.append(isinstance(model, GridModel))
            if isinstance(model, GridModel):
                assert (len(model.time_h), len(model.distance_m)) == SPEC.grid_shape
                assert (model.time_h[0], model.time_h[-1]) == w.time_bounds_h
                assert (model.distance_m[0], model.distance_m[-1]) == w.distance_bounds_m
                table = np.asarray(model.probability_table)
                assert table.min() >= 0.0 and table.max() <= SPEC.peak[1]
                continue
            assert isinstance(model, BumpModel)
            assert _within(len(model.bumps), SPEC.bumps_per_position)
            bump_counts.add(len(model.bumps))
            for b in model.bumps:
                assert _within(b.peak, SPEC.peak)
                assert _within(b.time_h, w.time_bounds_h)
                assert _within(b.distance_m, w.distance_bounds_m)
                assert _within(b.time_width_h / day, SPEC.time_width)
                assert _within(b.distance_width_m / reach, SPEC.distance_width)
        assert w.max_probability <= SPEC.peak[1]
    # every value of the integer ranges is drawn, and no other
    assert counts == set(range(SPEC.n_positions[0], SPEC.n_positions[1] + 1))
    assert bump_counts == set(range(SPEC.bumps_per_position[0], SPEC.bumps_per_position[1] + 1))
    # ~900 positions: the share of measured grids is within ~4 standard deviations of 0.25
    assert abs(np.mean(kinds) - SPEC.grid_probability) < 0.06


def test_arrivals_have_one_or_two_peaks_and_the_stated_daily_count(worlds):
    drawn = []
    for w in worlds:
        rates = np.asarray(w.arrivals.rates)
        assert len(rates) == SPEC.arrival_knots and rates.min() > 0
        assert (w.arrivals.knots_h[0], w.arrivals.knots_h[-1]) == w.time_bounds_h
        assert w.arrivals.rate_unit_s == SPEC.rate_unit_s
        n = int(re.search(r"(\d) arrival peaks?", w.description).group(1))
        assert _within(n, SPEC.arrival_peaks)
        drawn.append(n)
        padded = np.concatenate([[-np.inf], rates, [-np.inf]])
        maxima = np.sum((padded[1:-1] > padded[:-2]) & (padded[1:-1] > padded[2:]))
        assert 1 <= maxima <= n  # two peaks may merge into one
        assert _within(arrivals_per_day_expected(w), SPEC.arrivals_per_day, tol=1e-6)
        assert f"{arrivals_per_day_expected(w):.1f} arrivals a day" in w.description
    assert set(drawn) == {1, 2}


def test_exact_baselines_of_generated_worlds(worlds):
    # coarse quadrature (the defaults take seconds a world); it agrees with them to < 1e-6 here
    for w in worlds:
        rand = random_expected(w, time_panels=40, distance_panels=20)
        best = optimal_expected(w, time_panels=200)
        assert 0.0 < rand < best <= w.max_probability + TOL, w.name


def test_a_spec_with_drawn_domains_and_fixed_counts():
    spec = WorldSpec(
        n_positions=(4, 4),
        bumps_per_position=(2, 2),
        grid_probability=0.0,
        day_length_h=(8.0, 16.0),
        max_distance_m=(3.0, 6.0),
        time_bounds_h=(6.0, 18.0),
    )
    lengths = set()
    for w in generate_worlds(30, seed=100, spec=spec):
        assert w.n_positions == 4
        assert all(len(p.model.bumps) == 2 for p in w.positions)
        assert w.time_bounds_h[0] == 6.0 and _within(w.day_length_h, (8.0, 16.0), 0.01)
        assert w.distance_bounds_m[0] == 0.0 and _within(w.distance_bounds_m[1], (3.0, 6.0), 0.01)
        assert _within(arrivals_per_day_expected(w), spec.arrivals_per_day, tol=1e-6)
        lengths.add(w.day_length_h)
        for p in w.positions:
            for b in p.model.bumps:
                assert _within(b.time_h, w.time_bounds_h)
                assert _within(b.time_width_h / w.day_length_h, spec.time_width)
    assert len(lengths) > 1


def test_all_grids_when_asked():
    w = generate_world(3, WorldSpec(grid_probability=1.0, grid_noise=0.0))
    assert all(isinstance(p.model, GridModel) for p in w.positions)
    assert "0 bumps" in w.description


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_positions": (3, 2)},
        {"n_positions": (0, 2)},
        {"n_positions": (2.0, 3)},
        {"peak": (0.5, 1.5)},
        {"time_width": (0.0, 0.1)},
        {"grid_probability": 1.5},
        {"grid_shape": (1, 6)},
        {"arrival_peaks": (0, 2)},
        {"arrivals_per_day": (-1.0, 10.0)},
        {"time_bounds_h": (5.0, 5.0)},
        {"max_distance_m": (-1.0, 3.0)},
    ],
)
def test_an_invalid_spec_is_refused(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        WorldSpec(**kwargs)


@pytest.mark.parametrize("seed", [-1, 1.5, True, "3"])
def test_an_invalid_seed_is_refused(seed):
    with pytest.raises(ValueError, match="seed"):
        generate_world(seed)


# -- the built-in scenarios ---------------------------------------------------------------------

BUILTINS = ["flat", "narrow", "paper", "several-good"]


def test_the_built_in_scenarios_are_listed():
    assert set(BUILTINS) <= set(builtin_scenarios())


@pytest.mark.parametrize("name", BUILTINS)
def test_every_built_in_loads_and_reports_its_exact_baselines(name):
    world = load_scenario(name)
    assert world.name == name and world.description
    assert scenario_from_text(to_toml(world)) == world
    result = run_cli("scenario", "--scenario", name, "--json", in_process=True)
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert info["name"] == name and info["description"] == world.description
    assert info["random_expected"] == random_expected(world)
    assert info["optimal_expected"] == optimal_expected(world)
    assert info["arrivals_per_day_expected"] == arrivals_per_day_expected(world)
    assert 0 < info["random_expected"] < info["optimal_expected"] <= info["max_probability"]
    assert 60 <= info["arrivals_per_day_expected"] <= 100


def _arrival_rule(world, panels=2400):
    """Times and arrival weights (summing to 1) of the time quadrature."""
    t, w = quadrature(*world.time_bounds_h, panels, breaks=world.arrivals.knots_h)
    w = w * world.arrivals.rate_per_hour(t)
    return t, w / w.sum()


def _share_above(world, level):
    """The fraction of the (position, time, distance) domain where ``p > level``."""
    t = np.linspace(*world.time_bounds_h, 481)
    d = np.linspace(*world.distance_bounds_m, 201)
    return np.mean([np.mean(world.surface(k, t, d) > level) for k in range(world.n_positions)])


def test_flat_exploration_does_not_pay():
    world = load_scenario("flat")
    assert optimal_expected(world) / random_expected(world) < 1.3
    assert any(isinstance(p.model, GridModel) for p in world.positions)


def test_narrow_has_one_small_optimum():
    world = load_scenario("narrow")
    assert optimal_expected(world) / random_expected(world) > 4
    assert _share_above(world, 0.5) < 0.02
    assert _share_above(world, 0.5) < _share_above(load_scenario("paper"), 0.5) / 5


def test_several_good_positions_are_close_at_every_time():
    world = load_scenario("several-good")
    t, w = _arrival_rule(world)
    by_position = world.best_probability_by_position(t)
    ranked = np.sort(by_position, axis=0)
    assert np.min(ranked[-2] / ranked[-1]) >= 0.85  # a wrong ranking costs at most 15%
    share = np.bincount(world.optimal_position(t), weights=w, minlength=world.n_positions)
    assert world.n_positions >= 4 and share.min() >= 0.15  # each is the best for a while
    staying = by_position @ w  # stay at one position, at its best distance
    assert staying.min() >= 0.75 * optimal_expected(world)
