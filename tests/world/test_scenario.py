import re

import numpy as np
import pytest

from engage.world.scenario import ArrivalProfile, Bump, BumpModel, GridModel


def test_paper_world_shape(paper_world):
    assert paper_world.n_positions == 3
    assert paper_world.time_bounds_h == (0.0, 12.0)
    assert paper_world.distance_bounds_m == (0.0, 5.0)
    assert paper_world.max_probability == pytest.approx(0.9)


def test_every_position_peaks_at_90_percent(paper_world):
    t = np.linspace(0, 12, 601)
    d = np.linspace(0, 5, 501)
    for k in range(3):
        assert paper_world.surface(k, t, d).max() == pytest.approx(0.9, abs=1e-4)


def test_positions_differ_in_best_time_and_distance(paper_world):
    t = np.linspace(0, 12, 1201)
    best = paper_world.optimal_position(t)
    assert set(best.tolist()) == {0, 1, 2}  # each position is best at some time
    distances = {float(paper_world.best_distance(k, t[best == k][0])) for k in range(3)}
    assert len(distances) == 3  # with different best distances


def test_best_distance_matches_grid_search(paper_world):
    d = np.linspace(0, 5, 50001)
    for t in (0.0, 1.3, 4.0, 6.2, 9.9, 12.0):
        for k in range(3):
            brute = d[np.argmax(paper_world.surface(k, [t], d)[0])]
            assert float(paper_world.best_distance(k, t)) == pytest.approx(brute, abs=1e-3)


def test_probability_broadcasts_over_positions(paper_world):
    k = np.array([0, 1, 2])
    p = paper_world.probability(k, [2.0, 6.0, 10.0], [1.0, 2.5, 4.0])
    np.testing.assert_allclose(p, 0.9)


def test_bump_envelope_takes_the_max():
    a = Bump(0.9, 2.0, 1.0, 1.0, 1.0)
    b = Bump(0.5, 8.0, 4.0, 1.0, 1.0)
    model = BumpModel((a, b))
    assert model.probability(2.0, 1.0) == pytest.approx(0.9)
    assert model.probability(8.0, 4.0) == pytest.approx(0.5, abs=1e-6)
    assert model.best_distance(np.array([2.0, 8.0]), (0.0, 5.0)).tolist() == [1.0, 4.0]


def test_bump_best_distance_is_clipped_to_domain():
    model = BumpModel((Bump(0.9, 2.0, 7.0, 1.0, 1.0),))
    assert float(model.best_distance(2.0, (0.0, 5.0))) == 5.0


def test_grid_model_interpolates_bilinearly():
    model = GridModel((0.0, 10.0), (0.0, 4.0), ((0.0, 0.4), (0.2, 0.6)))
    assert model.probability(5.0, 2.0) == pytest.approx(0.3)
    assert model.probability(0.0, 4.0) == pytest.approx(0.4)
    assert model.probability(-1.0, 9.0) == pytest.approx(0.4)  # clamped to the edge
    assert model.max_probability == pytest.approx(0.6)
    assert float(model.best_distance(10.0, (0.0, 4.0))) == 4.0


def test_arrival_profile_integral_is_exact():
    profile = ArrivalProfile(
        knots_h=(0.0, 6.0, 12.0), rates=(1 / 30, 1 / 10, 1 / 30), rate_unit_s=30
    )
    # triangle: 120 * (12 * 1/30 + 0.5 * 12 * (1/10 - 1/30))
    expected = 120 * (12 / 30 + 6 * (1 / 10 - 1 / 30))
    assert profile.expected_arrivals(0.0, 12.0) == pytest.approx(expected)
    assert profile.max_rate_per_hour == pytest.approx(12.0)
    assert profile.min_rate_per_hour == pytest.approx(4.0)


def test_check_time_is_the_one_time_of_day_check(paper_world, other_scenario):
    from engage.system.errors import ConfigError, RequestError

    assert paper_world.check_time(0) == 0.0 and other_scenario.check_time(21.5) == 21.5
    assert paper_world.time_rule == "a number of hours in [0, 12]"
    for bad, words in (
        (12.5, "outside the scenario's day [0, 12] h"),
        (float("nan"), "outside"),
        ("noon", "must be a number of hours in [0, 12]"),
        (True, "must be"),
    ):
        with pytest.raises(ConfigError, match=re.escape(words)):
            paper_world.check_time(bad)
    with pytest.raises(RequestError) as info:
        other_scenario.check_time(5.0, name="time_h", error=RequestError, field="time_h")
    assert info.value.field == "time_h" and "[6, 22]" in str(info.value)
