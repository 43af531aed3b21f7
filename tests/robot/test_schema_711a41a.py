"""A state folder written by engage at 711a41a (schema 1) opens, replays and serves unchanged.

The folders in ``tests/fixtures/robot-711a41a`` were written by that revision
(``tests/fixtures/robot-711a41a/make.py``): two days of requests on the fast and on the exact
engine, each with a snapshot of that engage's classes. ``next_answers.json`` holds what that
engage answered next on a copy of each.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from robot_server import folder_hashes

from engage.robot import Learner
from engage.robot.service import create_app
from engage.robot.state import SCHEMA_VERSION, read_manifest
from engage.robot.verify import verify

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "robot-711a41a"
NEXT = json.loads((FIXTURES / "next_answers.json").read_text())
NAMES = sorted(NEXT)


@pytest.fixture(params=NAMES)
def old_folder(request, tmp_path) -> Path:
    """A copy of one 711a41a folder (the fixture itself is never written)."""
    folder = tmp_path / request.param
    shutil.copytree(FIXTURES / request.param, folder)
    return folder


def test_the_fixtures_are_of_schema_1():
    """The folders are what an engage before clock time wrote: schema 1, with a snapshot."""
    for name in NAMES:
        assert read_manifest(FIXTURES / name)["schema_version"] == 1
        assert list((FIXTURES / name / "snapshots").iterdir())
    assert SCHEMA_VERSION == 2


def test_a_read_only_open_replays_every_event_and_changes_nothing(old_folder):
    """Read-only: the old snapshot is set aside, the whole log replays, nothing is written."""
    before = folder_hashes(old_folder)
    with Learner.open(old_folder, read_only=True) as robot:
        assert robot.recovery["replayed"] == robot.recovery["events"] == 37
        assert "schema 1" in robot.recovery["snapshot_skipped"]
        assert robot.status()["trials"] == 10 and len(robot.status()["pending"]) == 1
    assert folder_hashes(old_folder) == before


def test_verify_replays_it_and_counts_the_old_snapshot(old_folder):
    """``verify`` replays the log (every answer as logged) and does not compare old snapshots."""
    report = verify(old_folder)
    old = len(list((old_folder / "snapshots").iterdir()))
    assert report["events"] == 37 and report["trials"] == 10
    assert report["snapshots_checked"] == 0 and report["snapshots_of_older_schema"] == old >= 1


def test_a_writing_open_upgrades_it_and_answers_as_711a41a_did(old_folder):
    """The next answers are 711a41a's, bit for bit; the folder is schema 2 afterwards."""
    name = old_folder.name
    with Learner.open(old_folder) as robot:
        assert robot.recovery["upgraded_from_schema"] == 1
        answers = [
            robot.position(day=3, time_h=1.0),
            robot.approach(day=3, time_h=1.2),
        ]
    assert json.dumps(answers, sort_keys=True) == json.dumps(NEXT[name], sort_keys=True)
    assert read_manifest(old_folder)["schema_version"] == SCHEMA_VERSION
    with Learner.open(old_folder) as robot:  # from the new snapshot now, no full replay
        assert robot.recovery["snapshot_seq"] >= 37 and "snapshot_skipped" not in robot.recovery
    report = verify(old_folder)
    assert report["events"] == 39 and report["snapshots_checked"] >= 1


def test_it_serves_over_http(old_folder):
    """``engage serve`` on the old folder answers the next requests as 711a41a did."""
    name = old_folder.name
    with Learner.open(old_folder) as robot, TestClient(create_app(robot)) as http:
        position = http.post("/position", json={"day": 3, "time_h": 1.0})
        approach = http.post("/approach", json={"day": 3, "time_h": 1.2})
        status = http.get("/status").json()
    assert position.status_code == approach.status_code == 200
    assert position.json() == NEXT[name][0] and approach.json() == NEXT[name][1]
    assert status["trials"] == 10 and status["events"] == 39
