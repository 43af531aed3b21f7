"""Requests timed by ``at``: a clock stamp read in the site's time zone, as a day and an hour.

Day 1 is the local date of the robot's first clock request; ``time_h`` is the local clock hour.
The tests go through :class:`~engage.robot.core.RobotCore`, the :class:`Learner`, the HTTP
service and the command line, across both changes of the clocks in Europe/London in 2027
(28 March, 01:00 GMT -> 02:00 BST; 31 October, 02:00 BST -> 01:00 GMT), in a zone without
daylight saving (Asia/Kolkata, +05:30), and check that a replay reads the logged mapping, not
the time-zone database.
"""

from __future__ import annotations

import json
from datetime import date
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from robot_server import folder_hashes, refused_over_http

import engage.robot.core as core_module
from engage.cli.main import main
from engage.robot import Learner
from engage.robot.core import RobotCore
from engage.robot.events import EventLog
from engage.robot.people import SimulatedPeople
from engage.robot.service import create_app
from engage.system.errors import RequestError
from engage.world.scenario import Site
from engage.world.scenario_file import load_scenario, save_scenario

#: Open round the clock, so that the hours around both changes of the clocks are open.
LONDON_ALL_DAY = Site("london-24", "", (0.0, 24.0), (0.5, 4.0), ("a", "b"), "Europe/London")
#: A mall's hours.
LONDON_MALL = Site("london-mall", "", (10.0, 22.0), (0.5, 4.0), ("a", "b", "c"), "Europe/London")
KOLKATA = Site("kolkata", "", (0.0, 24.0), (0.5, 4.0), ("a", "b"), "Asia/Kolkata")


def _core(site: Site, seed: int = 0) -> RobotCore:
    return RobotCore("random", site, seed=seed)


def _where(answer: dict) -> tuple[int, float, str]:
    return answer["day"], answer["time_h"], answer["at"]


def _site_file(tmp_path: Path, site: Site) -> Path:
    return save_scenario(site, tmp_path / f"{site.name}.toml")


@pytest.fixture()
def mall_robot(tmp_path):
    """A learner on the London mall (10:00-22:00), no request yet."""
    with Learner.create(tmp_path / "robot", "paper-mixed", _site_file(tmp_path, LONDON_MALL)) as r:
        yield r


@pytest.fixture()
def mall_http(mall_robot):
    with TestClient(create_app(mall_robot, closing_poll_s=None)) as http:
        yield mall_robot, http


# -- day numbering and the local hour --------------------------------------------------------
def test_days_count_from_the_first_local_date():
    """Day 1 is the first request's date; later dates count calendar days, closed ones too."""
    core = _core(LONDON_MALL)
    first = core.apply("position", {"at": "2027-03-25T10:00:00"})
    assert _where(first) == (1, 10.0, "2027-03-25T10:00:00+00:00")
    assert core.first_date == "2027-03-25" and core.clock is True
    assert _where(core.apply("position", {"at": "2027-03-26T11:30:00"}))[:2] == (2, 11.5)
    # nothing on the 27th to the 29th: the 30th is day 6, in summer time
    later = core.apply("approach", {"at": "2027-03-30T12:45:00"})
    assert _where(later) == (6, 12.75, "2027-03-30T12:45:00+01:00")
    assert core.day == 6 and core.first_day == 1


def test_time_h_is_the_local_clock_hour_of_an_instant():
    """A stamp with an offset (or Z) is converted to the site's zone before its hour is read."""
    core = _core(LONDON_MALL)
    answer = core.apply("position", {"at": "2027-06-01T10:15:30+00:00"})
    assert answer["at"] == "2027-06-01T11:15:30+01:00"
    assert answer["time_h"] == pytest.approx(11 + 15 / 60 + 30 / 3600, abs=1e-12)
    zulu = core.apply("position", {"at": "2027-06-01T12:00:00Z"})
    assert _where(zulu) == (1, 13.0, "2027-06-01T13:00:00+01:00")
    new_york = core.apply("position", {"at": "2027-06-01T09:00:00-04:00"})
    assert _where(new_york) == (1, 14.0, "2027-06-01T14:00:00+01:00")
    micro = core.apply("position", {"at": "2027-06-01T15:00:00.000360"})
    assert micro["time_h"] == pytest.approx(15 + 0.00036 / 3600, abs=1e-15)


def test_answers_echo_the_local_at_through_the_learner(mall_robot):
    """Every timed answer carries the local stamp; outcomes carry none."""
    where = mall_robot.position(at="2027-03-28T10:15:00")
    person = mall_robot.approach(at="2027-03-28T09:20:00Z")
    seen = mall_robot.arrival(at="2027-03-28T10:25:00+01:00")
    assert _where(where) == (1, 10.25, "2027-03-28T10:15:00+01:00")
    assert _where(person) == (1, 10 + 20 / 60, "2027-03-28T10:20:00+01:00")
    assert _where(seen) == (1, 10 + 25 / 60, "2027-03-28T10:25:00+01:00")
    done = mall_robot.outcome(person["decision_id"], True)
    assert "at" not in done and done["learned"] is True


def test_answers_by_day_and_time_have_no_at(tmp_path):
    """A robot speaking day/time_h never sees an at in its answers (over HTTP either)."""
    with Learner.create(tmp_path / "robot", "random") as robot:
        with TestClient(create_app(robot, closing_poll_s=None)) as http:
            answer = http.post("/position", json={"day": 1, "time_h": 9.0}).json()
    assert "at" not in answer and answer["day"] == 1


# -- the changes of the clocks in London -----------------------------------------------------
def test_spring_forward_a_skipped_local_time_is_refused_naming_the_zone():
    """01:30 on 2027-03-28 does not exist in London: refused, nothing changed."""
    core = _core(LONDON_ALL_DAY)
    with pytest.raises(RequestError) as err:
        core.apply("position", {"at": "2027-03-28T01:30:00"})
    message = str(err.value)
    assert err.value.field == "at" and err.value.status == 422 and "\n" not in message
    assert "01:30 does not exist on 2027-03-28 in Europe/London" in message
    assert "send the time with its offset" in message
    assert core.seq == 0 and core.day is None and core.first_date is None


def test_spring_forward_offsets_across_the_change():
    """Around 01:00 GMT -> 02:00 BST, instants with offsets map to the right local hours."""
    core = _core(LONDON_ALL_DAY)
    stamps = [
        ("2027-03-28T00:30:00", (1, 0.5, "2027-03-28T00:30:00+00:00")),
        ("2027-03-28T00:59:00+00:00", (1, 0 + 59 / 60, "2027-03-28T00:59:00+00:00")),
        # one minute later the clocks jump: 01:00 GMT is 02:00 BST
        ("2027-03-28T01:00:00+00:00", (1, 2.0, "2027-03-28T02:00:00+01:00")),
        ("2027-03-28T01:30:00Z", (1, 2.5, "2027-03-28T02:30:00+01:00")),
        ("2027-03-28T03:00:00", (1, 3.0, "2027-03-28T03:00:00+01:00")),
        ("2027-03-28T23:30:00Z", (2, 0.5, "2027-03-29T00:30:00+01:00")),
        ("2027-03-29T00:45:00+01:00", (2, 0.75, "2027-03-29T00:45:00+01:00")),
    ]
    for stamp, expected in stamps:
        answer = core.apply("arrival", {"at": stamp})
        assert _where(answer) == pytest.approx(expected), stamp
    with pytest.raises(RequestError, match="does not exist on 2027-03-28"):
        _core(LONDON_ALL_DAY).apply("approach", {"at": "2027-03-28T01:00:00"})


def test_fall_back_the_repeated_hour_is_fold_0_unless_an_offset_says_otherwise():
    """01:30 on 2027-10-31 happens twice: naive is the first (+01:00); +00:00 the second."""
    core = _core(LONDON_ALL_DAY)
    first = core.apply("position", {"at": "2027-10-31T01:30:00"})
    second = core.apply("position", {"at": "2027-10-31T01:30:00+00:00"})
    assert _where(first) == (1, 1.5, "2027-10-31T01:30:00+01:00")
    assert _where(second) == (1, 1.5, "2027-10-31T01:30:00+00:00")
    again = core.apply("position", {"at": "2027-10-31T00:30:00Z"})  # = the first 01:30
    assert _where(again) == (1, 1.5, "2027-10-31T01:30:00+01:00")
    later = core.apply("position", {"at": "2027-10-31T02:30:00"})
    assert _where(later) == (1, 2.5, "2027-10-31T02:30:00+00:00")
    night = core.apply("position", {"at": "2027-10-31T23:59:00Z"})
    assert _where(night)[:2] == (1, pytest.approx(23 + 59 / 60))
    next_day = core.apply("position", {"at": "2027-11-01T00:10:00Z"})
    assert _where(next_day)[:2] == (2, pytest.approx(10 / 60))


def test_both_changes_of_the_clocks_over_http(tmp_path):
    """The same mapping through a Learner behind HTTP; a skipped time is a 422, no change."""
    site = _site_file(tmp_path, LONDON_ALL_DAY)
    with Learner.create(tmp_path / "robot", "paper-mixed", site) as learner:
        with TestClient(create_app(learner, closing_poll_s=None)) as http:
            error = refused_over_http(
                learner,
                http,
                "/position",
                {"at": "2027-03-28T01:30:00"},
                422,
                ["01:30 does not exist on 2027-03-28 in Europe/London"],
            )
            assert error["field"] == "at"
            sent = [
                ("/position", "2027-03-28T00:30:00+00:00", (1, 0.5, "2027-03-28T00:30:00+00:00")),
                ("/approach", "2027-03-28T01:30:00+00:00", (1, 2.5, "2027-03-28T02:30:00+01:00")),
                ("/arrival", "2027-03-29T09:00:00", (2, 9.0, "2027-03-29T09:00:00+01:00")),
                ("/position", "2027-10-31T01:30:00", (218, 1.5, "2027-10-31T01:30:00+01:00")),
                ("/approach", "2027-10-31T01:30:00+00:00", (218, 1.5, "2027-10-31T01:30:00+00:00")),
                ("/arrival", "2027-10-31T23:30:00Z", (218, 23.5, "2027-10-31T23:30:00+00:00")),
            ]
            for path, stamp, expected in sent:
                answer = http.post(path, json={"at": stamp})
                assert answer.status_code == 200, answer.json()
                assert _where(answer.json()) == expected, stamp
        assert learner.status()["days"] == 218


def test_a_zone_without_daylight_saving_converts_offsets():
    """Asia/Kolkata is +05:30 all year: naive stamps are local, offsets are converted."""
    core = _core(KOLKATA)
    assert _where(core.apply("position", {"at": "2027-03-28T01:30:00"})) == (
        1,
        1.5,
        "2027-03-28T01:30:00+05:30",
    )
    assert _where(core.apply("position", {"at": "2027-03-28T10:00:00+00:00"})) == (
        1,
        15.5,
        "2027-03-28T15:30:00+05:30",
    )
    assert _where(core.apply("position", {"at": "2027-03-28T20:00:00Z"})) == (
        2,
        1.5,
        "2027-03-29T01:30:00+05:30",
    )
    assert _where(core.apply("position", {"at": "2027-10-31T01:30:00"}))[:2] == (218, 1.5)


# -- the event log and the replay --------------------------------------------------------------
def test_the_log_keeps_the_stamp_as_sent_and_the_mapping_in_the_answer(mall_robot):
    """The request's at stays as the robot sent it; the answer holds day, time_h and local at."""
    mall_robot.position(at="2027-03-28T10:15:00")
    mall_robot.approach(at="2027-03-28T09:20:00Z", request_id="r-1")
    mall_robot.close_day(at="2027-03-28T23:00:00")
    events = EventLog(mall_robot.folder / "events.jsonl").read().events
    assert [e["request"] for e in events] == [
        {"at": "2027-03-28T10:15:00"},
        {"at": "2027-03-28T09:20:00Z", "request_id": "r-1"},
        {"at": "2027-03-28T23:00:00"},
    ]
    assert [(e["answer"]["day"], e["answer"]["at"]) for e in events] == [
        (1, "2027-03-28T10:15:00+01:00"),
        (1, "2027-03-28T10:20:00+01:00"),
        (1, "2027-03-28T23:00:00+01:00"),
    ]
    assert events[0]["answer"]["time_h"] == 10.25
    assert events[1]["answer"]["time_h"] == pytest.approx(10 + 1 / 3)


def _write_clock_events(folder: Path, site_file: Path) -> dict:
    """Two days of requests by at, across the spring change; the status before closing."""
    with Learner.create(folder, "paper-mixed", site_file, seed=3, snapshot_every=1000) as robot:
        robot.position(at="2027-03-27T10:00:00")
        a = robot.approach(at="2027-03-27T10:30:00Z")
        robot.outcome(a["decision_id"], True)
        robot.arrival(at="2027-03-27T11:00:00+00:00")
        robot.close_day(day=1)  # by day: see test_verify_passes_after_a_day_closed_by_at
        robot.position(at="2027-03-28T10:00:00")
        b = robot.approach(at="2027-03-28T09:45:00Z", request_id="b")
        robot.outcome(b["decision_id"], False)
        robot.arrival(at="2027-03-28T11:15:00")
        return robot.status()


def test_replay_uses_the_logged_mapping_not_the_time_zone_database(tmp_path, monkeypatch, capsys):
    """With read_at broken, Learner.open replays the log and engage robot verify passes."""
    folder = tmp_path / "robot"
    before = _write_clock_events(folder, _site_file(tmp_path, LONDON_MALL))
    files = folder_hashes(folder)

    def no_time_zones(*args, **kwargs):
        raise RuntimeError("the time-zone database must not be read in a replay")

    monkeypatch.setattr(core_module, "read_at", no_time_zones)
    with Learner.open(folder, read_only=True) as robot:
        assert robot.recovery["replayed"] == 4  # after the snapshot of the close
        again = robot.status()
    for key in ("recovery", "snapshot_seq"):
        again.pop(key), before.pop(key)
    assert again == before and again["trials"] == 2 and again["day"] == 2
    capsys.readouterr()
    assert main(["robot", "verify", str(folder)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"OK {folder}: 9 events replayed") and "2 trials" in out
    assert folder_hashes(folder) == files
    # the patch bites: a new request by at reads the stamp, and fails
    with Learner.open(folder) as robot, pytest.raises(RuntimeError, match="must not be read"):
        robot.position(at="2027-03-28T12:00:00")


def test_verify_passes_after_a_day_closed_by_at(tmp_path, capsys):
    """A snapshot taken at a request by at (a close by at) verifies like any other."""
    folder = tmp_path / "robot"
    with Learner.create(folder, "random", _site_file(tmp_path, LONDON_MALL)) as robot:
        robot.position(at="2027-03-27T10:00:00")
        robot.close_day(at="2027-03-27T22:30:00")
    capsys.readouterr()
    code = main(["robot", "verify", str(folder)])
    err = capsys.readouterr().err
    assert code == 0, err


# -- refusals -----------------------------------------------------------------------------------
def test_mixing_the_two_forms_in_one_request_is_refused(mall_http):
    """at with day or time_h in the same request: 422, nothing changed."""
    learner, http = mall_http
    http.post("/position", json={"at": "2027-03-28T10:00:00"})
    for path in ("/position", "/approach", "/arrival"):
        for extra in ({"day": 1}, {"time_h": 10.5}, {"day": 1, "time_h": 10.5}):
            body = {"at": "2027-03-28T10:30:00"} | extra
            error = refused_over_http(learner, http, path, body, 422, ["not both"])
            assert error["field"] == "at"
    error = refused_over_http(
        learner, http, "/close-day", {"day": 1, "at": "2027-03-28T23:00:00"}, 422, ["either day"]
    )
    assert error["field"] == "day"


def test_a_clock_robot_refuses_day_and_time_h(mall_http):
    """Once it speaks clock time a robot refuses the other form, and the other way round."""
    learner, http = mall_http
    assert http.post("/position", json={"at": "2027-03-28T10:00:00"}).status_code == 200
    error = refused_over_http(
        learner, http, "/approach", {"day": 1, "time_h": 10.5}, 422, ["speaks clock time", "at"]
    )
    assert error["field"] == "at"


def test_a_day_and_time_robot_refuses_at(tmp_path):
    """A robot that spoke day and time_h refuses a stamp: 422, nothing changed."""
    with Learner.create(tmp_path / "robot", "random") as learner:
        with TestClient(create_app(learner, closing_poll_s=None)) as http:
            assert http.post("/position", json={"day": 1, "time_h": 9.0}).status_code == 200
            for path in ("/position", "/approach", "/arrival", "/close-day"):
                error = refused_over_http(
                    learner,
                    http,
                    path,
                    {"at": "2027-03-28T10:00:00"},
                    422,
                    ["requests give day and time_h"],
                )
                assert error["field"] == "at"


@pytest.mark.parametrize(
    ("stamp", "shown"),
    [
        ("2027-03-28T09:59:00", "09:59 local time (Europe/London)"),
        ("2027-03-28T21:30:00Z", "22:30 local time (Europe/London)"),
        ("2027-03-28T22:00:01", "22:00 local time"),
        ("2027-03-29T03:00:00+05:30", "22:30 local time"),
    ],
)
def test_a_stamp_outside_the_opening_hours_is_refused(mall_http, stamp, shown):
    """Outside 10:00-22:00 local time: 422 naming the local time and the hours."""
    learner, http = mall_http
    http.post("/position", json={"at": "2027-03-28T10:00:00"})
    error = refused_over_http(
        learner, http, "/approach", {"at": stamp}, 422, [shown, "opening hours 10:00-22:00"]
    )
    assert error["field"] == "at"


def test_the_ends_of_the_opening_hours_are_open(mall_robot):
    """10:00 and 22:00 exactly are inside the hours."""
    assert mall_robot.position(at="2027-03-28T10:00:00")["time_h"] == 10.0
    assert mall_robot.position(at="2027-03-28T21:00:00Z")["time_h"] == 22.0


def test_a_first_request_outside_the_hours_sets_no_first_day(mall_http):
    """A refused first stamp leaves the robot without a day 1."""
    learner, http = mall_http
    refused_over_http(learner, http, "/position", {"at": "2027-03-27T08:00:00"}, 422, ["08:00"])
    assert learner.core.first_date is None
    assert http.post("/position", json={"at": "2027-03-28T10:00:00"}).json()["day"] == 1


def test_a_stamp_before_the_first_day_or_going_backwards_is_refused(mall_http):
    """A date before day 1, or before the current day: 422, nothing changed."""
    learner, http = mall_http
    http.post("/position", json={"at": "2027-03-28T12:00:00"})
    error = refused_over_http(
        learner,
        http,
        "/position",
        {"at": "2027-03-27T12:00:00"},
        422,
        ["2027-03-27 is before the robot's first day (2027-03-28)"],
    )
    assert error["field"] == "at"
    http.post("/position", json={"at": "2027-03-30T12:00:00"})
    refused_over_http(
        learner,
        http,
        "/approach",
        {"at": "2027-03-29T12:00:00+01:00"},
        422,
        ["2027-03-29 is day 2, before the robot's day 3", "never go backwards"],
    )


@pytest.mark.parametrize(
    ("stamp", "words"),
    [
        ("28/03/2027 10:00", ["at = '28/03/2027 10:00'", "not an ISO 8601 time stamp"]),
        ("", ["at = ''", "not an ISO 8601"]),
        (10.5, ["at = 10.5", "must be an ISO 8601 time stamp"]),
    ],
)
def test_a_stamp_that_is_not_iso_8601_is_refused(mall_http, stamp, words):
    """Not a stamp: 422 naming the field and the value."""
    learner, http = mall_http
    answer = http.post("/position", json={"at": stamp})
    assert answer.status_code == 422
    error = answer.json()
    assert error["field"] == "at"
    for word in words:
        assert word in error["error"]
    assert learner.core.seq == 0


def test_a_stamp_that_is_not_a_string_is_refused_by_the_core():
    """RobotCore refuses a number for at, naming the field and an example stamp."""
    core = _core(LONDON_MALL)
    with pytest.raises(RequestError) as err:
        core.apply("position", {"at": 10.5})
    assert err.value.field == "at" and core.seq == 0
    assert str(err.value).startswith("at = 10.5: must be an ISO 8601 time stamp such as '2027-")


# -- the command line -----------------------------------------------------------------------
def _cli(capsys, *args) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main(["robot", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def _cli_refused(capsys, folder: Path, *args, match: list[str]) -> None:
    """exit 2, one line ``engage: error: ...`` with ``match``, the folder unchanged."""
    before = folder_hashes(folder)
    code, out, err = _cli(capsys, *args)
    assert code == 2 and out == "", (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("engage: error: "), err
    for word in match:
        assert word in lines[0], lines[0]
    assert folder_hashes(folder) == before


@pytest.fixture()
def cli_robot(tmp_path, capsys):
    """A folder on the London mall, made by engage robot init."""
    folder = tmp_path / "robot"
    site = _site_file(tmp_path, LONDON_MALL)
    code, _, err = _cli(capsys, "init", folder, "--strategy", "paper-mixed", "--scenario", site)
    assert code == 0, err
    return folder


def test_the_cli_speaks_clock_time(capsys, cli_robot):
    """--at for position, approach, arrival and close-day; the answers echo the local stamp."""
    code, out, err = _cli(capsys, "position", cli_robot, "--at", "2027-03-28T10:15:00")
    assert code == 0 and err == ""
    assert out.rstrip().endswith("-- decision pos-000001 (at 2027-03-28T10:15:00+01:00)")
    code, out, _ = _cli(capsys, "approach", cli_robot, "--at", "2027-03-28T09:30:00Z", "--json")
    person = json.loads(out)
    assert code == 0 and _where(person) == (1, 10.5, "2027-03-28T10:30:00+01:00")
    code, out, _ = _cli(capsys, "arrival", cli_robot, "--at", "2027-03-28T10:45:00")
    assert code == 0 and "day 1 at 10:45 (at 2027-03-28T10:45:00+01:00)" in out
    code, out, _ = _cli(capsys, "close-day", cli_robot, "--at", "2027-03-28T22:30:00", "--json")
    closed = json.loads(out)
    assert code == 0 and closed["day"] == 1 and closed["days_ended"] == [1]
    assert closed["at"] == "2027-03-28T22:30:00+01:00" and closed["repeat"] is False
    code, out, _ = _cli(capsys, "close-day", cli_robot, "--at", "2027-03-28T23:00:00")
    assert code == 0 and "day 1: was already closed; nothing changed" in out
    code, out, _ = _cli(capsys, "position", cli_robot, "--at", "2027-03-29T10:00:00", "--json")
    assert json.loads(out)["day"] == 2


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (
            ["position", "--at", "2027-03-28T10:00:00", "--day", 1, "--time", 10.0],
            ["--at '2027-03-28T10:00:00'", "give either --at or --day and --time, not both"],
        ),
        (
            ["approach", "--at", "2027-03-28T10:00:00", "--time", 10.0],
            ["not both"],
        ),
        (["position"], ["--at: missing", "give --at STAMP (ISO 8601) or --day D --time H"]),
        (["arrival"], ["--at: missing"]),
        (["approach", "--day", 1], ["--time: missing", "--day 1 needs --time H", "or give --at"]),
        (["close-day"], ["--at: missing", "or --day D"]),
        (
            ["close-day", "--day", 1, "--at", "2027-03-28T22:00:00"],
            ["give either --at or --day, not both"],
        ),
        (
            ["position", "--at", "2027-03-28T09:00:00"],
            ["--at: at = '2027-03-28T09:00:00'", "outside the opening hours 10:00-22:00"],
        ),
        (
            ["arrival", "--at", "2027-03-28T01:30:00"],
            ["--at: ", "01:30"],
        ),
        (["position", "--at", "soon"], ["--at: at = 'soon'", "not an ISO 8601 time stamp"]),
    ],
)
def test_the_cli_refuses_a_bad_time_in_one_line(capsys, cli_robot, args, match):
    """Both forms, neither, --day without --time, a bad stamp: exit 2, one line, no change."""
    kind, *options = args
    _cli_refused(capsys, cli_robot, kind, cli_robot, *options, match=match)


def test_the_cli_refuses_day_and_time_on_a_clock_robot(capsys, cli_robot):
    """After a request by --at, --day/--time are refused, naming --at."""
    assert _cli(capsys, "position", cli_robot, "--at", "2027-03-28T10:00:00")[0] == 0
    _cli_refused(
        capsys,
        cli_robot,
        "approach",
        cli_robot,
        "--day",
        1,
        "--time",
        10.5,
        match=["--at: day/time_h: this robot speaks clock time"],
    )


# -- the simulator's decisions on a clock -----------------------------------------------------
def test_people_on_a_clock_make_the_simulators_decisions_across_the_spring_change(tmp_path):
    """Five days from 2027-03-25 by at (with close_day) equal five days by day and time_h."""
    world = load_scenario("mall-london")

    def play(folder: Path, **clock) -> tuple[list, object, list]:
        answers: list = []
        with Learner.create(folder, "paper-mixed", scenario="mall-london", seed=4) as robot:
            people = SimulatedPeople(world, seed=4, **clock)
            people.run(robot, range(1, 6), on_answer=lambda kind, a: answers.append((kind, a)))
            return answers, robot.trial_log(), robot.core.end_days

    by_clock, clock_log, clock_ended = play(
        tmp_path / "clock", start=date(2027, 3, 25), close_days=True
    )
    by_day, day_log, day_ended = play(tmp_path / "days")
    offsets = {a["at"][-6:] for kind, a in by_clock if "at" in a}
    assert offsets == {"+00:00", "+01:00"}  # the five days cross the change of the clocks
    assert clock_ended == [1, 2, 3, 4, 5] and day_ended == [1, 2, 3, 4]
    assert len(clock_log) == len(day_log) > 100
    assert clock_log["day"].tolist() == day_log["day"].tolist()
    assert clock_log["position"].tolist() == day_log["position"].tolist()
    assert clock_log["success"].tolist() == day_log["success"].tolist()
    for column in ("position_branch", "distance_branch"):
        assert clock_log[column].astype(str).tolist() == day_log[column].astype(str).tolist()
    for column in ("distance_m", "time_h", "position_prob"):
        assert np.allclose(clock_log[column], day_log[column], rtol=1e-9, atol=0), column
    positions = [(a["position"], a["branch"]) for kind, a in by_clock if kind == "position"]
    assert positions == [(a["position"], a["branch"]) for kind, a in by_day if kind == "position"]
