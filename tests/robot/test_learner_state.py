"""Learner: durable requests, recovery by snapshot + replay, and every damaged state refused."""

from __future__ import annotations

import errno
import json
import os
import shutil

import numpy as np
import pytest

from engage.robot import Learner
from engage.robot.events import checksum
from engage.robot.people import SimulatedPeople
from engage.robot.state import _sealed
from engage.robot.verify import verify
from engage.system.errors import ConfigError, RequestError, StateError
from engage.world.scenario_file import load_scenario


def _robot(tmp_path, label="paper-mixed", seed=3, snapshot_every=40, days=2, name="r"):
    folder = tmp_path / name
    with Learner.create(folder, label, seed=seed, snapshot_every=snapshot_every) as robot:
        SimulatedPeople(load_scenario("paper"), seed=seed).run(robot, range(1, days + 1))
    return folder


def _posterior(robot: Learner) -> tuple[np.ndarray, np.ndarray]:
    view = robot.model_view()  # never the live strategy: predictions fill its caches
    return view.surrogate_.predict_grid(np.array([9.5]), np.linspace(0, 5, 11))


def test_every_answer_is_on_disk_before_it_is_returned(tmp_path):
    folder = tmp_path / "r"
    with Learner.create(folder, "paper-mixed", seed=1) as robot:
        answer = robot.approach(day=1, time_h=9.0)
        lines = (folder / "events.jsonl").read_text().splitlines()
        event = json.loads(lines[-1])
        assert event["seq"] == 1 and event["kind"] == "approach"
        assert event["answer"] == answer and event["crc32"] == checksum(event)
        robot.outcome(answer["decision_id"], True)
        robot.outcome(answer["decision_id"], True)  # a repeat: no new event
        assert len((folder / "events.jsonl").read_text().splitlines()) == 2


def test_reopening_continues_exactly_as_an_uninterrupted_run(tmp_path):
    """Restarts between days (from snapshots + replay) give the same decisions and posterior."""
    whole = _robot(tmp_path, "paper-mixed:preset=fitted", days=3, name="whole")
    folder = tmp_path / "restarted"
    people = SimulatedPeople(load_scenario("paper"), seed=3)
    for day in (1, 2, 3):
        opener = Learner.create if day == 1 else Learner.open
        kwargs = {"strategy": "paper-mixed:preset=fitted", "seed": 3, "snapshot_every": 40}
        with opener(folder, **kwargs) if day == 1 else opener(folder) as robot:
            people.run(robot, [day])
    with Learner.open(whole) as a, Learner.open(folder) as b:
        assert b.recovery["snapshot_seq"] > 0 and b.recovery["replayed"] < 40
        assert a.trial_log().equals(b.trial_log())
        for x, y in zip(_posterior(a), _posterior(b), strict=True):
            np.testing.assert_array_equal(x, y)
        assert a.position(day=4, time_h=9.0) == b.position(day=4, time_h=9.0)
    assert verify(folder)["snapshots_checked"] >= 1


def test_create_refuses_bad_input_and_writes_nothing(tmp_path, other_world):
    cases = [
        ({"strategy": "nonsense"}, "unknown strategy 'nonsense'"),
        ({"strategy": "paper-mixed", "seed": -1}, "seed = -1"),
        ({"strategy": "paper-mixed", "snapshot_every": 0}, "snapshot_every = 0"),
        ({"strategy": "paper-mixed", "scenario": tmp_path / "none.toml"}, "no such file"),
    ]
    for kwargs, message in cases:
        with pytest.raises(ConfigError, match=message):
            Learner.create(tmp_path / "new", **kwargs)
        assert not (tmp_path / "new").exists()
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="not empty"):
        Learner.create(tmp_path / "full", "random")
    assert os.listdir(tmp_path / "full") == ["notes.txt"]
    with Learner.create(tmp_path / "other", "random", scenario=other_world) as robot:
        assert robot.status()["scenario"] == "other"
        assert robot.approach(day=1, time_h=21.0, position=4)["position"] == 4


def test_a_second_writer_is_refused(tmp_path, digest):
    folder = _robot(tmp_path, days=1)
    with Learner.open(folder, holder="engage serve on 127.0.0.1:8000"):
        before = digest(folder)
        with pytest.raises(StateError, match="in use by another process .*engage serve on 127"):
            Learner.open(folder)
        assert digest(folder) == before
        with Learner.open(folder, read_only=True) as reader:  # readers need no lock
            assert reader.status()["trials"] > 0
            with pytest.raises(StateError, match="opened read-only"):
                reader.position(day=2, time_h=9.0)


def _damage_and_expect(folder, digest, damage, message):
    damage(folder)
    before = digest(folder)
    for attempt in (lambda: Learner.open(folder), lambda: verify(folder)):
        with pytest.raises(StateError, match=message):
            attempt()
        assert digest(folder) == before


def test_a_flipped_byte_in_a_snapshot_is_refused(tmp_path, digest):
    folder = _robot(tmp_path, days=1)

    def flip(folder):
        npz = sorted((folder / "snapshots").iterdir())[-1] / "arrays.npz"
        data = bytearray(npz.read_bytes())
        data[len(data) // 2] ^= 0x01
        npz.write_bytes(bytes(data))

    _damage_and_expect(folder, digest, flip, "arrays.npz: fails its sha256 checksum")


def test_a_damaged_snapshot_meta_is_refused(tmp_path, digest):
    folder = _robot(tmp_path, days=1)

    def edit(folder):
        meta = sorted((folder / "snapshots").iterdir())[-1] / "meta.json"
        meta.write_text(meta.read_text().replace('"seq":', '"seq":1', 1))

    _damage_and_expect(folder, digest, edit, "meta.json: fails its sha256 checksum")


def test_an_event_log_truncated_below_the_snapshot_is_refused(tmp_path, digest):
    folder = _robot(tmp_path, days=1)

    def cut(folder):
        lines = (folder / "events.jsonl").read_bytes().splitlines(keepends=True)
        (folder / "events.jsonl").write_bytes(b"".join(lines[:20]))

    _damage_and_expect(folder, digest, cut, "holds 20 events but .*the event log was truncated")


def test_a_line_cut_in_the_middle_of_the_log_is_refused(tmp_path, digest):
    folder = _robot(tmp_path, days=1)

    def cut(folder):
        lines = (folder / "events.jsonl").read_bytes().splitlines(keepends=True)
        lines[10] = lines[10][:30] + b"\n"
        (folder / "events.jsonl").write_bytes(b"".join(lines))

    _damage_and_expect(folder, digest, cut, "events.jsonl: line 11 is not valid JSON")


def test_an_edited_event_fails_its_checksum_and_a_resealed_one_its_replay(tmp_path, digest):
    folder = _robot(tmp_path, days=1, snapshot_every=10_000)
    path = folder / "events.jsonl"
    lines = path.read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if json.loads(line)["kind"] == "approach")
    event = json.loads(lines[k])
    event["answer"]["distance_m"] += 0.5
    path.write_text("\n".join(lines[:k] + [json.dumps(event)] + lines[k + 1 :]) + "\n")
    _damage_and_expect(folder, digest, lambda f: None, f"line {k + 1} fails its checksum")
    event["crc32"] = checksum(event)
    path.write_text("\n".join(lines[:k] + [json.dumps(event)] + lines[k + 1 :]) + "\n")
    _damage_and_expect(folder, digest, lambda f: None, f"event {k + 1} .*replaying it gives")


def test_a_newer_schema_is_refused(tmp_path, digest):
    folder = _robot(tmp_path, days=1)

    def bump(folder):
        body = json.loads((folder / "robot.json").read_text())
        body.pop("sha256")
        body["schema_version"] = 99
        (folder / "robot.json").write_bytes(_sealed(body))

    _damage_and_expect(folder, digest, bump, "schema_version = 99 was written by a newer engage")


def test_a_foreign_snapshot_is_refused(tmp_path, digest):
    ours = _robot(tmp_path, days=1, name="ours")
    theirs = _robot(tmp_path, days=1, seed=4, name="theirs")

    def swap(folder):
        shutil.rmtree(folder / "snapshots")
        shutil.copytree(theirs / "snapshots", folder / "snapshots")

    _damage_and_expect(ours, digest, swap, "belongs to another robot state")


def test_not_a_state_folder_and_a_changed_scenario(tmp_path, digest):
    (tmp_path / "plain").mkdir()
    with pytest.raises(StateError, match="not a robot state folder \\(no robot.json\\)"):
        Learner.open(tmp_path / "plain")
    with pytest.raises(StateError, match="no such folder"):
        Learner.open(tmp_path / "missing")
    folder = _robot(tmp_path, days=1)

    def edit(folder):
        toml = folder / "scenario.toml"
        toml.write_text(toml.read_text() + "\n# edited\n")

    _damage_and_expect(folder, digest, edit, "scenario.toml: changed since `engage robot init`")


def test_a_torn_final_record_is_set_aside_not_lost(tmp_path):
    folder = _robot(tmp_path, days=1, snapshot_every=10_000)
    with Learner.open(folder) as robot:
        expected = robot.position(day=1, time_h=11.9)
    path = folder / "events.jsonl"
    data = path.read_bytes()
    last = data[:-1].rfind(b"\n") + 1
    path.write_bytes(data[: last + 25])  # the crash came mid-write: never acknowledged
    with pytest.warns(RuntimeWarning, match="the last record was incomplete"):
        robot = Learner.open(folder)
    with robot:
        aside = robot.recovery["torn_record_moved_to"]
        assert open(aside, "rb").read() == data[last : last + 25]
        assert path.read_bytes() == data[:last]
        assert robot.position(day=1, time_h=11.9) == expected  # the same decision, made again
    assert verify(folder)["torn_bytes"] == 0


def test_a_failed_write_is_not_applied(tmp_path, monkeypatch, digest):
    """A full disk: the request fails with the path, memory is restored from the folder."""
    folder = _robot(tmp_path, days=1)
    with Learner.open(folder) as robot:
        before = digest(folder)
        real_write = os.write

        def full(fd, data):
            raise OSError(errno.ENOSPC, "No space left on device")

        monkeypatch.setattr(os, "write", full)
        with pytest.raises(
            StateError, match="events.jsonl: could not append event .*No space left"
        ):
            robot.position(day=2, time_h=9.0)
        monkeypatch.setattr(os, "write", real_write)
        assert digest(folder) == before
        answer = robot.position(day=2, time_h=9.0)
    with Learner.open(tmp_path / "r", read_only=True) as again:
        assert again.core.decisions[answer["decision_id"]]["position"] == answer["position"]


def test_request_errors_change_nothing_on_disk(tmp_path, digest):
    folder = _robot(tmp_path, days=1)
    with Learner.open(folder) as robot:
        pending = robot.approach(day=1, time_h=11.0)
        done = robot.status()["trials"]
        before = digest(folder)
        bad = [
            lambda: robot.position(day=1, time_h=13.0),
            lambda: robot.position(day=0, time_h=9.0),
            lambda: robot.approach(day=1, time_h=9.0, position=7),
            lambda: robot.outcome("app-999999", True),
            lambda: robot.request("position", {"day": 1}),
            lambda: robot.request("position", {"day": 1, "time_h": "9"}),
        ]
        for call in bad:
            with pytest.raises(RequestError):
                call()
        assert digest(folder) == before
        robot.outcome(pending["decision_id"], False)
        robot.position(day=2, time_h=9.0)
        before = digest(folder)
        with pytest.raises(RequestError, match="already answered"):
            robot.outcome(pending["decision_id"], True)
        with pytest.raises(RequestError, match="day = 1: goes backwards"):
            robot.position(day=1, time_h=9.0)
        assert digest(folder) == before and robot.status()["trials"] == done + 1
