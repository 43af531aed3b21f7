"""engage.robot.views: surfaces, policy through the day and today's counts of a live learner."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest

from engage.robot import Learner
from engage.robot.codec import encode
from engage.robot.events import canonical_json
from engage.robot.people import SimulatedPeople
from engage.robot.views import current_time, policy_through_day, surface, today
from engage.system.errors import ConfigError, RequestError
from engage.world.scenario_file import load_scenario

SMALL_WORLD = """
name = "four-corners"
description = "Four waiting positions, a 6-20 h day, approaches of 0.5-3 m"

[domain]
time_h = [6.0, 20.0]
distance_m = [0.5, 3.0]

[arrivals]
rate_unit_s = 60.0
knots_h = [6.0, 13.0, 20.0]
rates = [0.05, 0.15, 0.05]

[[positions]]
name = "north"
[[positions.bumps]]
peak = 0.8
time_h = 8.0
distance_m = 1.0
time_width_h = 2.0
distance_width_m = 0.8

[[positions]]
name = "east"
[[positions.bumps]]
peak = 0.7
time_h = 12.0
distance_m = 2.0
time_width_h = 2.0
distance_width_m = 0.8

[[positions]]
name = "south"
[[positions.bumps]]
peak = 0.6
time_h = 16.0
distance_m = 2.5
time_width_h = 2.0
distance_width_m = 0.8

[[positions]]
name = "west"
[[positions.bumps]]
peak = 0.9
time_h = 19.0
distance_m = 1.5
time_width_h = 1.5
distance_width_m = 0.8
"""


def state_hash(learner: Learner) -> str:
    """The learner as a snapshot would store it."""
    tree, arrays = encode(learner.core, {"scenario": learner.core.scenario})
    digest = hashlib.sha256(canonical_json(tree).encode())
    for name in sorted(arrays):
        digest.update(name.encode() + np.ascontiguousarray(arrays[name]).tobytes())
    return digest.hexdigest()


@pytest.fixture(scope="module")
def day_one(tmp_path_factory):
    """A paper-mixed learner after one simulated day, then a pending approach on day 2."""
    folder = tmp_path_factory.mktemp("views") / "robot"
    learner = Learner.create(folder, "paper-mixed", seed=4)
    SimulatedPeople(load_scenario("paper"), seed=4).run(learner, range(1, 2))
    learner.position(day=2, time_h=7.25)
    learner.approach(day=2, time_h=7.5)
    yield learner
    learner.close()


def test_surface_is_the_posterior_at_the_last_requests_time(day_one):
    s = surface(day_one)
    assert s["time_h"] == 7.5 == current_time(day_one)
    assert s["model"] is True and s["reason"] is None and s["scale"] == "probability"
    assert [p["position"] for p in s["positions"]] == [1, 2, 3]
    assert [p["name"] for p in s["positions"]] == ["entrance", "food court", "cinema"]
    strategy = day_one.core.strategy
    mean, var = strategy.surrogate_.predict_grid(np.array([7.5]), strategy.grid_.distances)
    for k, p in enumerate(s["positions"]):
        assert p["distance_m"] == strategy.grid_.distances.tolist()
        np.testing.assert_allclose(p["mean"], mean[0, k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(p["std"], np.sqrt(var[0, k]), rtol=0, atol=1e-12)
        np.testing.assert_allclose(p["low"], np.array(p["mean"]) - 1.96 * np.array(p["std"]))
        np.testing.assert_allclose(p["high"], np.array(p["mean"]) + 1.96 * np.array(p["std"]))
        assert p["best_mean"] == max(p["mean"])
        assert p["best_distance_m"] == p["distance_m"][int(np.argmax(p["mean"]))]
    trials = day_one.trial_log()
    assert [p["trials"] for p in s["positions"]] == [
        int((trials["position"] == k).sum()) for k in (1, 2, 3)
    ]
    json.dumps(s, allow_nan=False)


def test_surface_at_a_given_time_and_outside_the_day(day_one):
    assert surface(day_one, 3)["time_h"] == 3.0
    for bad, words in ((12.5, "outside the scenario's day [0, 12]"), ("9", "must be a number")):
        with pytest.raises(RequestError, match=r"time_h = .*") as err:
            surface(day_one, bad)
        assert words in str(err.value) and err.value.field == "time_h"
        assert err.value.status == 422


def test_policy_through_the_day(day_one):
    p = policy_through_day(day_one, n=13)
    assert p["time_h"] == np.linspace(0, 12, 13).tolist() and p["model"] is True
    assert p["now_h"] == 7.5
    assert set(p["position"]) <= {1, 2, 3} and len(p["position"]) == 13
    for i in (0, 6, 12):
        s = surface(day_one, p["time_h"][i])
        means = [max(q["mean"]) for q in s["positions"]]
        assert p["mean"][i] == pytest.approx(max(means), abs=1e-12)
        best = s["positions"][p["position"][i] - 1]
        assert p["distance_m"][i] == best["best_distance_m"]
    last = p["last_decision"]
    assert last["decision_id"] == day_one.core.current_position["decision_id"]
    assert (last["day"], last["time_h"]) == (2, 7.25) and last["branch"]
    assert 1 <= last["position"] <= 3
    with pytest.raises(ConfigError, match="n = 1: must be an integer >= 2"):
        policy_through_day(day_one, n=1)


def test_today_counts_the_current_day_only(tmp_path):
    with Learner.create(tmp_path / "robot", "random", seed=2) as robot:
        a = [robot.approach(day=1, time_h=8.0 + i / 10, position=1 + i % 3) for i in range(3)]
        robot.outcome(a[0]["decision_id"], True)
        robot.outcome(a[1]["decision_id"], False)
        assert today(robot)["totals"] == {
            "approaches": 3,
            "successes": 1,
            "failures": 1,
            "abandoned": 0,
            "pending": 1,
            "success_rate": 0.5,
        }
        b = [robot.approach(day=2, time_h=9.0, position=p) for p in (2, 2, 2, 3)]
        robot.outcome(b[0]["decision_id"], True)
        robot.outcome(b[1]["decision_id"], True)
        robot.abandon(b[2]["decision_id"])
        robot.outcome(a[2]["decision_id"], True)  # yesterday's, answered late
        t = today(robot)
    assert t["day"] == 2
    rows = {r["position"]: r for r in t["positions"]}
    assert rows[1]["approaches"] == 0 and rows[1]["success_rate"] is None
    assert rows[2] == {
        "position": 2,
        "name": "food court",
        "approaches": 3,
        "successes": 2,
        "failures": 0,
        "abandoned": 1,
        "pending": 0,
        "success_rate": 1.0,
    }
    assert rows[3]["pending"] == 1
    assert t["totals"]["approaches"] == 4 and t["totals"]["pending"] == 1


def test_a_baseline_has_no_model(tmp_path):
    with Learner.create(tmp_path / "robot", "random", seed=2) as robot:
        before = today(robot)
        assert before["day"] is None and before["totals"]["approaches"] == 0
        assert current_time(robot) == 0.0
        robot.position(day=1, time_h=10.0)
        s, p = surface(robot), policy_through_day(robot)
    assert s["model"] is False and "baseline" in s["reason"] and s["time_h"] == 10.0
    assert all(q["mean"] is None and q["distance_m"] is None for q in s["positions"])
    assert p["model"] is False and p["position"] is None and len(p["time_h"]) == 49
    assert p["last_decision"]["time_h"] == 10.0


def test_views_change_nothing_a_snapshot_stores(tmp_path):
    with Learner.create(tmp_path / "robot", "paper-mixed", seed=3) as robot:
        for step in range(2):
            before = state_hash(robot)
            surface(robot), surface(robot, 11.0), policy_through_day(robot), today(robot)
            assert state_hash(robot) == before, f"step {step}"
            robot.outcome(robot.approach(day=1, time_h=9.0)["decision_id"], True)


def test_another_scenario(tmp_path):
    world = tmp_path / "four.toml"
    world.write_text(SMALL_WORLD)
    with Learner.create(tmp_path / "robot", "paper-mixed", scenario=world, seed=1) as robot:
        assert current_time(robot) == 6.0
        assert surface(robot)["time_h"] == 6.0
        SimulatedPeople(load_scenario(world), seed=1).run(robot, range(1, 2))
        s, p, t = surface(robot), policy_through_day(robot, n=15), today(robot)
        with pytest.raises(RequestError, match=r"time_h = 5\.0: outside .* \[6, 20\] h"):
            surface(robot, 5.0)
    assert [q["name"] for q in s["positions"]] == ["north", "east", "south", "west"]
    for q in s["positions"]:
        assert q["distance_m"][0] == 0.5 and q["distance_m"][-1] == 3.0
        assert all(math.isfinite(v) for v in q["mean"] + q["std"])
    assert p["time_h"][0] == 6.0 and p["time_h"][-1] == 20.0 and p["time_h"][1] == 7.0
    assert set(p["position"]) <= {1, 2, 3, 4}
    assert all(0.5 <= d <= 3.0 for d in p["distance_m"])
    assert [r["position"] for r in t["positions"]] == [1, 2, 3, 4]
    assert t["totals"]["approaches"] == sum(r["approaches"] for r in t["positions"]) > 0


def test_a_bernoulli_surrogate_is_shown_as_probabilities(tmp_path):
    label = "paper-mixed:likelihood=bernoulli"
    with Learner.create(tmp_path / "robot", label, seed=1) as robot:
        for i in range(5):
            answer = robot.approach(day=1, time_h=8.0 + i / 4)
            robot.outcome(answer["decision_id"], i % 2 == 0)
        s = surface(robot)
    assert s["scale"] == "probit"
    for q in s["positions"]:
        low, mean, high = (np.array(q[k]) for k in ("low", "mean", "high"))
        assert np.all((low >= 0) & (low <= mean) & (mean <= high) & (high <= 1))
