"""RobotCore: the request contract -- answers, repeats, overrides, days, and every refusal."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engage.robot.core import OVERRIDE_BRANCH, RobotCore
from engage.strategies.registry import strategy_from_label
from engage.system.errors import RequestError
from engage.world.scenario_file import load_scenario, scenario_from_text


@pytest.fixture
def core() -> RobotCore:
    return RobotCore("paper-mixed", load_scenario("paper"), seed=4)


def test_position_then_approach_uses_the_suggestion(core):
    p = core.apply("position", {"day": 1, "time_h": 9.0})
    a = core.apply("approach", {"day": 1, "time_h": 9.25})
    assert p["decision_id"] == "pos-000001" and a["decision_id"] == "app-000002"
    assert 1 <= p["position"] <= 3 and a["position"] == p["position"]
    assert a["position_decision_id"] == p["decision_id"]
    assert a["position_probability"] == p["probability"] and a["position_branch"] == p["branch"]
    assert 0.0 <= a["distance_m"] <= 5.0 and a["density"] > 0 and not a["deterministic"]
    assert core.seq == 2 and core.pending() == ["app-000002"]


def test_approach_without_a_position_decides_one_now(core):
    a = core.apply("approach", {"day": 1, "time_h": 9.0})
    assert a["position_decision_id"] == "pos-000001" and a["decision_id"] == "app-000001"
    assert core.n_position_decisions == 1


def test_an_operator_override_is_logged_as_such(core):
    p = core.apply("position", {"day": 1, "time_h": 9.0})
    other = p["position"] % 3 + 1
    a = core.apply("approach", {"day": 1, "time_h": 9.1, "position": other})
    assert a["position"] == other and a["position_branch"] == OVERRIDE_BRANCH
    assert a["position_probability"] == 1.0 and a["position_decision_id"] is None
    same = core.apply("approach", {"day": 1, "time_h": 9.2, "position": p["position"]})
    assert same["position_branch"] == p["branch"]


def test_outcome_learns_once_and_repeats_are_no_ops(core):
    a = core.apply("approach", {"day": 1, "time_h": 9.0})
    first = core.apply("outcome", {"decision_id": a["decision_id"], "success": True})
    seq = core.seq
    again = core.apply("outcome", {"decision_id": a["decision_id"], "success": 1})
    assert first["learned"] and not first["repeat"] and again["repeat"] and not again["learned"]
    assert core.seq == seq and core.n_learned == 1 and core.model_version == 1
    with pytest.raises(RequestError, match="already answered.*cannot change") as err:
        core.apply("outcome", {"decision_id": a["decision_id"], "success": False})
    assert err.value.status == 409 and err.value.field == "decision_id"


def test_abandon_is_logged_not_learned(core):
    a = core.apply("approach", {"day": 1, "time_h": 9.0})
    assert not core.apply("abandon", {"decision_id": a["decision_id"]})["repeat"]
    assert core.apply("abandon", {"decision_id": a["decision_id"]})["repeat"]
    assert core.n_learned == 0 and core.pending() == []
    with pytest.raises(RequestError, match="already answered \\(abandoned\\)") as err:
        core.apply("outcome", {"decision_id": a["decision_id"], "success": True})
    assert err.value.status == 409
    b = core.apply("approach", {"day": 1, "time_h": 9.5})
    core.apply("outcome", {"decision_id": b["decision_id"], "success": False})
    with pytest.raises(RequestError, match="already has an outcome \\(failure\\)"):
        core.apply("abandon", {"decision_id": b["decision_id"]})


def test_request_ids_return_the_first_answer(core):
    first = core.apply("position", {"day": 1, "time_h": 9.0, "request_id": "r1"})
    state = (core.seq, core.rng.bit_generator.state["state"]["state"])
    again = core.apply("position", {"day": 1, "time_h": 9.0, "request_id": "r1"})
    assert again == {**first, "repeat": True}
    assert (core.seq, core.rng.bit_generator.state["state"]["state"]) == state
    with pytest.raises(RequestError, match="'r1': already used for a different request") as err:
        core.apply("position", {"day": 1, "time_h": 9.5, "request_id": "r1"})
    assert err.value.status == 409


@pytest.mark.parametrize(
    ("kind", "request_", "field", "message"),
    [
        ("position", {"time_h": 9.0}, "day", "missing field 'day'"),
        ("position", {"day": 1}, "time_h", "missing field 'time_h'"),
        ("position", {"day": 1, "time_h": "nine"}, "time_h", "time_h = 'nine': must be a number"),
        ("position", {"day": 1, "time_h": True}, "time_h", "time_h = True: must be a number"),
        (
            "position",
            {"day": 1, "time_h": 12.5},
            "time_h",
            "outside the scenario's day \\[0, 12\\]",
        ),
        ("position", {"day": 1, "time_h": math.nan}, "time_h", "time_h = nan: outside"),
        ("position", {"day": 0, "time_h": 9.0}, "day", "day = 0: must be an integer >= 1"),
        ("position", {"day": 1.5, "time_h": 9.0}, "day", "day = 1.5: must be an integer"),
        ("position", {"day": "1", "time_h": 9.0}, "day", "day = '1': must be an integer"),
        ("position", {"day": 1, "time_h": 9.0, "when": 3}, "when", "unknown field 'when'"),
        ("position", {"day": 1, "time_h": 9.0, "request_id": ""}, "request_id", "non-empty"),
        ("approach", {"day": 1, "time_h": 9.0, "position": 0}, "position", "in 1..3"),
        ("approach", {"day": 1, "time_h": 9.0, "position": 4}, "position", "position = 4"),
        ("approach", {"day": 1, "time_h": 9.0, "position": "2"}, "position", "position = '2'"),
        ("outcome", {"decision_id": "app-000009", "success": True}, "decision_id", "unknown"),
        ("outcome", {"decision_id": 7, "success": True}, "decision_id", "must be a string"),
        ("outcome", {"decision_id": "pos-000001", "success": 2}, "success", "success = 2"),
        ("outcome", {"decision_id": "pos-000001"}, "success", "missing field 'success'"),
        ("abandon", {"decision_id": "pos-000001"}, "decision_id", "a position decision"),
        ("abandon", {}, "decision_id", "missing field 'decision_id'"),
    ],
)
def test_bad_requests_name_the_field_and_change_nothing(core, kind, request_, field, message):
    core.apply("position", {"day": 1, "time_h": 8.0})
    before = (core.seq, core.rng.bit_generator.state["state"]["state"], len(core.decisions))
    with pytest.raises(RequestError, match=message) as err:
        core.apply(kind, request_)
    assert err.value.field == field
    assert (core.seq, core.rng.bit_generator.state["state"]["state"], len(core.decisions)) == (
        before
    )


def test_unknown_decision_is_404_and_unknown_kind_refused(core):
    with pytest.raises(RequestError, match="no approach decided yet") as err:
        core.apply("outcome", {"decision_id": "app-000001", "success": True})
    assert err.value.status == 404
    with pytest.raises(RequestError, match="unknown request 'wait'"):
        core.apply("wait", {})


def test_days_never_go_backwards_and_end_days_run_on_the_next_day():
    core = RobotCore("paper-mixed:preset=fitted", load_scenario("paper"), seed=1)
    for k in range(36):
        a = core.apply("approach", {"day": 2, "time_h": 1.0 + k / 4})
        core.apply("outcome", {"decision_id": a["decision_id"], "success": k % 3 == 0})
    before = core.strategy.surrogate_.hyperparameters()
    core.apply("position", {"day": 4, "time_h": 9.0})
    assert core.end_days == [2, 3] and core.first_day == 2 and core.day == 4
    assert [day for day, _ in core.strategy.hyperparameter_history_] == [2, 3]
    assert core.strategy.surrogate_.hyperparameters() != before  # the daily refit ran
    assert core.model_version == 36 + 2
    with pytest.raises(
        RequestError, match="day = 3: goes backwards \\(the last request was on day 4\\)"
    ):
        core.apply("position", {"day": 3, "time_h": 9.0})


def test_thompson_and_ucb_propensities_in_json():
    scenario = load_scenario("paper")
    t = RobotCore("thompson", scenario, seed=0).apply("approach", {"day": 1, "time_h": 9.0})
    assert t["density"] is None and t["position_probability"] is None and not t["deterministic"]
    u = RobotCore("ucb", scenario, seed=0).apply("approach", {"day": 1, "time_h": 9.0})
    assert u["density"] is None and u["deterministic"] and u["position_probability"] == 1.0


def test_another_world_numbers_positions_from_one(other_world):
    scenario = scenario_from_text(other_world.read_text())
    core = RobotCore("random", scenario, seed=2)
    positions = {
        core.apply("position", {"day": 1, "time_h": 6.0 + 0.4 * k})["position"] for k in range(40)
    }
    assert positions == {1, 2, 3, 4}
    a = core.apply("approach", {"day": 1, "time_h": 21.5, "position": 4})
    assert 0.5 <= a["distance_m"] <= 4.0
    with pytest.raises(RequestError, match="outside the scenario's day \\[6, 22\\]"):
        core.apply("position", {"day": 1, "time_h": 5.0})
    with pytest.raises(RequestError, match="in 1..4"):
        core.apply("approach", {"day": 1, "time_h": 7.0, "position": 5})


def test_the_core_calls_the_strategy_as_the_simulator_does():
    """Same rows of the strategy stream as simulate(): position and first distance share one."""
    scenario = load_scenario("paper")
    core = RobotCore("paper-mixed", scenario, seed=9)
    p = core.apply("position", {"day": 1, "time_h": 9.0})
    a = core.apply("approach", {"day": 1, "time_h": 9.0})
    b = core.apply("approach", {"day": 1, "time_h": 9.0})
    strategy = strategy_from_label("paper-mixed")
    strategy.start(scenario, 1)
    from engage.runs.simulation import replicate_generators

    rows = replicate_generators(9, strategy.name, 0)[1].random((2, strategy.n_uniforms))
    t = np.array([9.0])
    position = strategy.choose_position(t, rows[:1])
    assert p["position"] == int(position.value[0]) + 1
    assert a["distance_m"] == strategy.choose_distance(position.value, t, rows[:1]).value[0]
    assert b["distance_m"] == strategy.choose_distance(position.value, t, rows[1:]).value[0]
