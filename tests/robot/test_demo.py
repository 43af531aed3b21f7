"""engage.robot.demo, the pieces of notebook 07: recording, restarting, comparing, serving."""

from __future__ import annotations

import json

import numpy as np
import pytest

from engage.robot import Learner
from engage.robot.client import RobotClient
from engage.robot.demo import (
    RECORD_COLUMNS,
    RecordingRobot,
    RobotServer,
    compare_answers,
    posterior_difference,
    screenshot_operator_page,
)
from engage.robot.people import SimulatedPeople

LABEL, SEED = "paper-mixed", 4


def _week(folder, world, days=1, restart_at=None):
    """Records of ``days`` simulated days; the "restart" closes the learner and reopens it."""
    robot = Learner.create(folder, LABEL, seed=SEED)
    restarts = []

    def restart():
        recording.robot.close()  # like a SIGKILL after the last fsync'd event
        recording.robot = Learner.open(folder)
        restarts.append(recording.robot.recovery)

    recording = RecordingRobot(robot, restart_at, restart if restart_at else None)
    SimulatedPeople(world, seed=SEED).run(recording, range(1, days + 1))
    recording.robot.close()
    return recording, restarts


def test_a_restart_in_the_middle_of_the_day_changes_no_answer(tmp_path, paper_world):
    reference, _ = _week(tmp_path / "a", paper_world)
    restarted, restarts = _week(tmp_path / "b", paper_world, restart_at=(1, 6.0))
    records = restarted.records()
    assert list(records.columns) == list(RECORD_COLUMNS)
    assert len(restarts) == 1 and restarts[0]["replayed"] == restarted.restart_request - 1
    first = records.iloc[restarted.restart_request - 1]  # the first request at or after 6 h
    assert first["kind"] in ("position", "approach") and first["time_h"] >= 6.0
    assert records.iloc[restarted.restart_request - 2]["time_h"] < 6.0
    assert not records["after_restart"].iloc[: restarted.restart_request - 1].any()
    assert records["after_restart"].iloc[restarted.restart_request - 1 :].all()
    table = compare_answers(records, reference.records())
    assert (table["equal"] == table["requests"]).all()
    everything = table[(table["period"] == "all") & (table["kind"] == "all")].iloc[0]
    assert everything["requests"] == len(records)
    assert everything["max_abs_distance_diff_m"] == 0.0


def test_records_carry_each_answer_and_the_approach_of_each_outcome(tmp_path, paper_world):
    recording, _ = _week(tmp_path / "a", paper_world)
    records = recording.records()
    approach = records[records["kind"] == "approach"].iloc[0]
    outcome = records[records["kind"] == "outcome"].iloc[0]
    assert outcome["decision_id"] == approach["decision_id"]
    assert (outcome["day"], outcome["time_h"], outcome["distance_m"]) == (
        approach["day"],
        approach["time_h"],
        approach["distance_m"],
    )
    assert np.isnan(outcome["probability"]) and outcome["success"] in (True, False)
    assert json.loads(approach["answer"])["density"] == approach["probability"]
    assert "repeat" not in json.loads(approach["answer"])
    position = records[records["kind"] == "position"]
    assert position["success"].isna().all() and position["distance_m"].isna().all()
    assert (records["seconds"] > 0).all() and records["request"].tolist() == list(
        range(1, len(records) + 1)
    )


def test_compare_answers_finds_a_different_decision_and_refuses_other_requests(
    tmp_path, paper_world
):
    recording, _ = _week(tmp_path / "a", paper_world)
    records = recording.records()
    changed = records.copy()
    k = changed.index[changed["kind"] == "approach"][-1]
    changed.loc[k, "distance_m"] += 0.25
    changed.loc[k, "answer"] = changed.loc[k, "answer"].replace('"distance_m"', '"distance"')
    changed["after_restart"] = changed.index >= k
    table = compare_answers(changed, records).set_index(["period", "kind"])
    after, before = table.loc[("after restart", "approach")], table.loc[("before restart", "all")]
    assert after["equal"] == 0 and after["max_abs_distance_diff_m"] == pytest.approx(0.25)
    assert before["equal"] == before["requests"]
    with pytest.raises(ValueError, match="not of the same requests"):
        compare_answers(records.iloc[1:], records)
    with pytest.raises(ValueError, match="go together"):
        RecordingRobot(object(), restart_at=(1, 6.0))


def test_posterior_difference_is_zero_for_twins_and_not_after_one_more_trial(tmp_path):
    with (
        Learner.create(tmp_path / "a", LABEL, seed=SEED) as a,
        Learner.create(tmp_path / "b", LABEL, seed=SEED) as b,
    ):
        for robot in (a, b):
            robot.outcome(robot.approach(day=1, time_h=3.0)["decision_id"], True)
        same = posterior_difference(a, b, n_times=5, n_distances=11)
        assert same == {"mean": 0.0, "variance": 0.0, "points": 5 * 3 * 11}
        b.outcome(b.approach(day=1, time_h=3.5)["decision_id"], True)
        assert posterior_difference(a, b, n_times=5, n_distances=11)["mean"] > 1e-6


def test_no_screenshot_without_chromium(tmp_path, capsys):
    missing = tmp_path / "no-chromium"
    shot = screenshot_operator_page("http://127.0.0.1:9", tmp_path / "page.png", chromium=missing)
    assert shot is None
    assert f"{missing} is missing" in capsys.readouterr().out
    assert not (tmp_path / "page.png").exists()


@pytest.mark.slow  # a real server (its torch import); notebook 07's smoke run restarts one too
def test_the_server_starts_answers_and_stops_cleanly(tmp_path):
    Learner.create(tmp_path / "robot", "random", seed=SEED).close()
    server = RobotServer(tmp_path / "robot").start()
    try:
        assert server.wait_healthy() > 0
        with RobotClient(server.url) as client:
            assert client.position(day=1, time_h=9.0)["decision_id"] == "pos-000001"
    finally:
        assert server.stop() == 0
    assert (server.starts, server.kills) == (1, 0)
    assert "stopped (SIGTERM); 1 events" in server.log_tail()
    with pytest.raises(RuntimeError, match="exited"):
        server.wait_healthy()
