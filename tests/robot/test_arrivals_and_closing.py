"""People seen but not approached, the end of a robot's day, and the arrival rate it learns.

``POST /arrival`` counts a person the robot did not approach; ``POST /close-day`` runs the day's
end-of-day work and snapshots; :class:`~engage.robot.closing.ClosingWatcher` closes a clock
robot's day at closing time by itself; :func:`~engage.robot.traffic.learn_traffic` estimates the
arrival rate from what the robot watched (overall, by position, weekdays against weekends). The
last test simulates twenty robots for a month and checks the learned rate against the world's.
"""

from __future__ import annotations

import json
import threading
import time
from datetime import datetime, timedelta, timezone
from pathlib import Path
from zoneinfo import ZoneInfo

import numpy as np
import pytest
from fastapi.testclient import TestClient
from robot_server import folder_hashes, refused_over_http

from engage.robot import Learner
from engage.robot.closing import ClosingWatcher, closing_time
from engage.robot.core import RobotCore
from engage.robot.people import SimulatedPeople
from engage.robot.service import create_app
from engage.robot.traffic import MIN_ARRIVALS, MIN_DAYS_PER_TYPE, Observed, learn_traffic
from engage.robot.verify import verify
from engage.runs.simulation import SimulationConfig
from engage.system.errors import RequestError
from engage.world.scenario import Site
from engage.world.scenario_file import load_scenario, save_scenario

LONDON = ZoneInfo("Europe/London")
MALL = Site("mall", "", (10.0, 22.0), (0.5, 4.0), ("a", "b", "c"), "Europe/London")
ALL_DAY = Site("all-day", "", (0.0, 24.0), (0.5, 4.0), ("a", "b"), "Europe/London")


def _utc(text: str) -> datetime:
    return datetime.fromisoformat(text).astimezone(timezone.utc)


def _snapshots(folder: Path) -> list[str]:
    return sorted(p.name for p in (folder / "snapshots").iterdir() if p.is_dir())


@pytest.fixture()
def served(tmp_path):
    """A paper-mixed learner on the paper world behind an in-process HTTP client."""
    learner = Learner.create(tmp_path / "robot", "paper-mixed:preset=fitted", seed=2)
    with TestClient(create_app(learner, closing_poll_s=None)) as http:
        yield learner, http
    learner.close()


@pytest.fixture()
def mall(tmp_path):
    """A learner on a London mall site (10:00-22:00), no request yet."""
    site = save_scenario(MALL, tmp_path / "mall.toml")
    with Learner.create(tmp_path / "robot", "paper-mixed:preset=fitted", site, seed=1) as r:
        yield r


# -- POST /arrival ------------------------------------------------------------------------------
def test_an_arrival_before_any_position_has_no_position(served):
    """Before a position decision the arrival's position is unknown (null), and counted."""
    learner, http = served
    answer = http.post("/arrival", json={"day": 1, "time_h": 9.0})
    assert answer.status_code == 200
    assert answer.json() == {
        "arrival": 1,
        "day": 1,
        "time_h": 9.0,
        "position": None,
        "repeat": False,
    }
    assert learner.core.arrivals == [[1, 9.0, 0, 0]] and learner.core.visits == []


def test_an_arrival_is_where_the_robot_was_told_to_wait(served):
    """Default position: the day's position decision; a given position wins; no trial made."""
    learner, http = served
    where = http.post("/position", json={"day": 1, "time_h": 9.0}).json()["position"]
    seen = http.post("/arrival", json={"day": 1, "time_h": 9.2}).json()
    assert seen["position"] == where and seen["arrival"] == 1
    other = 1 + where % 3
    moved = http.post("/arrival", json={"day": 1, "time_h": 9.4, "position": other}).json()
    assert moved["position"] == other and moved["arrival"] == 2
    status = http.get("/status").json()
    assert status["trials"] == 0 and status["approaches"] == 0 and status["pending"] == []
    # an approach is an arrival too
    http.post("/approach", json={"day": 1, "time_h": 9.5})
    assert http.post("/arrival", json={"day": 1, "time_h": 9.6}).json()["arrival"] == 4
    assert [a[3] for a in learner.core.arrivals] == [0, 0, 1, 0]


def test_a_new_day_forgets_the_position_of_the_day_before(served):
    """The first arrival of a day, before its position decision, has no position."""
    learner, http = served
    http.post("/position", json={"day": 1, "time_h": 9.0})
    assert http.post("/arrival", json={"day": 2, "time_h": 1.0}).json()["position"] is None


def test_an_arrival_with_a_request_id_is_idempotent(served):
    """The same request_id: the first answer, repeat true, nothing on disk; another body: 409."""
    learner, http = served
    body = {"day": 1, "time_h": 9.0, "request_id": "person-7"}
    first = http.post("/arrival", json=body).json()
    files, events = folder_hashes(learner.folder), learner.core.seq
    again = http.post("/arrival", json=body).json()
    assert again == {**first, "repeat": True} and first["repeat"] is False
    assert folder_hashes(learner.folder) == files and learner.core.seq == events
    assert len(learner.core.arrivals) == 1
    refused_over_http(
        learner,
        http,
        "/arrival",
        {**body, "time_h": 9.5},
        409,
        ["request_id = 'person-7'", "already used for a different request"],
    )


@pytest.mark.parametrize(
    ("body", "field", "words"),
    [
        ({"day": 1, "time_h": 9.0, "position": 4}, "position", ["position = 4", "1..3"]),
        ({"day": 1, "time_h": 13.0}, "time_h", ["time_h = 13.0", "outside the scenario's day"]),
        ({"day": 1}, "time_h", ["missing field 'time_h'"]),
        ({"day": 1, "time_h": 9.0, "success": True}, "success", ["unknown field 'success'"]),
    ],
)
def test_a_bad_arrival_is_refused(served, body, field, words):
    """Bad arrivals: 422 naming the field; nothing changed."""
    learner, http = served
    assert refused_over_http(learner, http, "/arrival", body, 422, words)["field"] == field


def test_an_arrival_by_at_echoes_the_local_stamp(mall):
    """On a clock robot an arrival carries its local at."""
    seen = mall.arrival(at="2027-03-28T09:30:00Z", request_id="p1")
    assert (seen["day"], seen["time_h"], seen["at"]) == (1, 10.5, "2027-03-28T10:30:00+01:00")
    assert mall.arrival(at="2027-03-28T09:30:00Z", request_id="p1")["repeat"] is True


# -- POST /close-day ----------------------------------------------------------------------------
def test_closing_a_day_runs_its_end_of_day_work_and_snapshots(served):
    """days_ended, model version up, a new snapshot folder; the next morning does no refit."""
    learner, http = served
    http.post("/position", json={"day": 1, "time_h": 9.0})
    person = http.post("/approach", json={"day": 1, "time_h": 9.1}).json()
    http.post("/outcome", json={"decision_id": person["decision_id"], "success": True})
    version = http.get("/status").json()["model_version"]
    assert not (learner.folder / "snapshots").exists() or _snapshots(learner.folder) == []
    answer = http.post("/close-day", json={"day": 1})
    assert answer.status_code == 200
    assert answer.json() == {"day": 1, "closed": True, "days_ended": [1], "repeat": False}
    status = http.get("/status").json()
    assert status["model_version"] == version + 1 and status["snapshot_seq"] == 4
    assert _snapshots(learner.folder) == [f"{4:012d}"]
    assert learner.core.end_days == [1] and learner.core.closed == [1]
    morning = http.post("/position", json={"day": 2, "time_h": 0.5})
    assert morning.status_code == 200
    assert http.get("/status").json()["model_version"] == version + 1  # nothing left to refit
    assert learner.core.end_days == [1]


def test_requests_on_a_closed_day_are_a_conflict(served):
    """After close-day, position, approach and arrival of that day are 409; nothing changed."""
    learner, http = served
    http.post("/position", json={"day": 1, "time_h": 9.0})
    http.post("/close-day", json={"day": 1})
    for path in ("/position", "/approach", "/arrival"):
        error = refused_over_http(
            learner,
            http,
            path,
            {"day": 1, "time_h": 11.0},
            409,
            ["day = 1: day 1 was closed (close_day)", "a later day"],
        )
        assert error["field"] == "day"


def test_closing_a_closed_day_again_changes_nothing(served):
    """A repeated close: repeat true, no days ended, nothing changed on disk."""
    learner, http = served
    http.post("/position", json={"day": 1, "time_h": 9.0})
    http.post("/close-day", json={"day": 1})
    files, events = folder_hashes(learner.folder), learner.core.seq
    again = http.post("/close-day", json={"day": 1})
    assert again.status_code == 200
    assert again.json() == {"day": 1, "closed": True, "days_ended": [], "repeat": True}
    assert folder_hashes(learner.folder) == files and learner.core.seq == events


def test_a_day_ended_by_the_next_days_request_counts_as_closed(served):
    """Day 1 ended when day 2 began: closing it is a no-op repeat."""
    learner, http = served
    http.post("/position", json={"day": 1, "time_h": 9.0})
    http.post("/position", json={"day": 2, "time_h": 9.0})
    files = folder_hashes(learner.folder)
    assert http.post("/close-day", json={"day": 1}).json()["repeat"] is True
    assert folder_hashes(learner.folder) == files


@pytest.mark.parametrize(
    ("body", "field", "words"),
    [
        ({"day": 1}, "day", ["day = 1: no request has been made yet"]),
        ({"at": "2027-03-28T23:00:00"}, "day", ["no request has been made yet"]),
        ({}, "day", ["close_day: give the day to close, either day (from 1) or at"]),
        ({"day": 0}, "day", ["day = 0"]),
    ],
)
def test_closing_before_any_request_is_refused(served, body, field, words):
    """Nothing to close yet: 422, nothing changed."""
    learner, http = served
    assert refused_over_http(learner, http, "/close-day", body, 422, words)["field"] == field


def test_closing_an_earlier_day_is_refused(served):
    """Closing a day before the robot's first day (never ended, never watched): 422."""
    learner, http = served
    http.post("/position", json={"day": 3, "time_h": 9.0})
    error = refused_over_http(
        learner, http, "/close-day", {"day": 2}, 422, ["day = 2: before the robot's day 3"]
    )
    assert error["field"] == "day"


def test_closing_by_at(tmp_path, mall):
    """A clock robot closes its day by a stamp of that date, and the answer echoes it."""
    with TestClient(create_app(mall, closing_poll_s=None)) as http:
        http.post("/position", json={"at": "2027-03-28T10:00:00"})
        answer = http.post("/close-day", json={"at": "2027-03-28T22:15:00"}).json()
        assert answer == {
            "day": 1,
            "closed": True,
            "days_ended": [1],
            "at": "2027-03-28T22:15:00+01:00",
            "repeat": False,
        }
        refused_over_http(
            mall, http, "/position", {"at": "2027-03-28T21:00:00"}, 409, ["was closed"]
        )
        again = http.post("/close-day", json={"at": "2027-03-28T23:00:00"}).json()
        assert again["repeat"] is True and again["days_ended"] == []
        assert http.post("/position", json={"at": "2027-03-29T10:00:00"}).json()["day"] == 2


# -- closing time -------------------------------------------------------------------------------
def test_closing_time_is_local_and_follows_the_clocks():
    """22:00 local on each day: GMT before 2027-03-28, BST from it, GMT again after 10-31."""
    assert closing_time("2027-03-27", 1, (10.0, 22.0), LONDON).isoformat() == (
        "2027-03-27T22:00:00+00:00"
    )
    assert closing_time("2027-03-27", 2, (10.0, 22.0), LONDON).isoformat() == (
        "2027-03-28T22:00:00+01:00"
    )
    assert _utc(closing_time("2027-03-27", 2, (10.0, 22.0), LONDON).isoformat()) == datetime(
        2027, 3, 28, 21, tzinfo=timezone.utc
    )
    assert closing_time("2027-10-30", 2, (10.0, 21.5), LONDON).isoformat() == (
        "2027-10-31T21:30:00+00:00"
    )
    kolkata = closing_time("2027-03-28", 1, (9.0, 17.25), ZoneInfo("Asia/Kolkata"))
    assert kolkata.isoformat() == "2027-03-28T17:15:00+05:30"


def test_hours_ending_at_24_close_at_the_next_midnight():
    """Open until 24: the next date's 00:00; the day of the autumn change lasts 25 hours."""
    day1 = closing_time("2027-10-30", 1, (0.0, 24.0), LONDON)
    day2 = closing_time("2027-10-30", 2, (0.0, 24.0), LONDON)
    assert day1.isoformat() == "2027-10-31T00:00:00+01:00"
    assert day2.isoformat() == "2027-11-01T00:00:00+00:00"
    assert day2.astimezone(timezone.utc) - day1.astimezone(timezone.utc) == timedelta(hours=25)
    spring = [closing_time("2027-03-27", d, (0.0, 24.0), LONDON) for d in (1, 2)]
    gap = spring[1].astimezone(timezone.utc) - spring[0].astimezone(timezone.utc)
    assert gap == timedelta(hours=23)


# -- the closing watcher -------------------------------------------------------------------------
class _Clock:
    """A wall clock a test sets."""

    def __init__(self, text: str) -> None:
        self.now = datetime.fromisoformat(text)

    def __call__(self) -> datetime:
        return self.now


def test_the_watcher_closes_the_day_once_after_closing_time(mall):
    """due() is None before 22:00 local, the day after; run_once closes it exactly once."""
    clock = _Clock("2027-03-28T12:00:00+00:00")
    watcher = ClosingWatcher(mall, threading.Lock(), clock=clock)
    assert watcher.due(clock.now) is None  # no request yet
    mall.position(at="2027-03-28T10:00:00")
    mall.approach(at="2027-03-28T12:00:00")
    assert watcher.due(_utc("2027-03-28T21:59:59+01:00")) is None
    assert watcher.due(_utc("2027-03-28T22:00:00+01:00")) == 1
    assert watcher.run_once() is None  # its clock says noon
    events = mall.core.seq
    clock.now = datetime.fromisoformat("2027-03-28T21:00:00+00:00")  # 22:00 BST
    assert watcher.run_once() == 1
    assert watcher.run_once() is None and watcher.closed == [1]
    assert mall.core.closed == [1] and mall.core.end_days == [1]
    assert mall.core.seq == events + 1
    assert watcher.due(clock.now + timedelta(days=5)) is None  # closed: nothing more to do
    with pytest.raises(RequestError, match="was closed"):
        mall.arrival(at="2027-03-28T21:30:00")
    assert mall.position(at="2027-03-29T10:00:00")["day"] == 2
    assert watcher.due(_utc("2027-03-29T22:00:00+01:00")) == 2


def test_the_watchers_close_is_an_event_that_replays(tmp_path, mall):
    """The close is logged as close_day {day}; reopening and verify replay the same answers."""
    clock = _Clock("2027-03-28T21:30:00+00:00")
    watcher = ClosingWatcher(mall, threading.Lock(), clock=clock)
    mall.position(at="2027-03-28T10:00:00")
    person = mall.approach(at="2027-03-28T11:00:00")
    mall.outcome(person["decision_id"], True)
    assert watcher.run_once() == 1
    lines = (mall.folder / "events.jsonl").read_text().splitlines()
    last = json.loads(lines[-1])
    assert last["kind"] == "close_day" and last["request"] == {"day": 1}
    assert last["answer"] == {"day": 1, "closed": True, "days_ended": [1], "repeat": False}
    assert _snapshots(mall.folder) == [f"{4:012d}"]
    morning = mall.position(at="2027-03-29T10:00:00")
    status = mall.status()
    mall.close()
    with Learner.open(mall.folder) as again:
        mine = again.status()
        for key in ("recovery", "snapshot_seq"):
            mine.pop(key), status.pop(key)
        assert mine == status and again.core.closed == [1]
        assert again.position(at="2027-03-29T10:00:00", request_id=None)["day"] == morning["day"]
    report = verify(mall.folder)
    assert report["events"] == 6 and report["snapshots_checked"] == 1 and report["trials"] == 1


def test_the_watcher_never_closes_a_day_and_time_robot(tmp_path):
    """A robot speaking day and time_h is closed by its next day's request, never by a clock."""
    with Learner.create(tmp_path / "robot", "random") as robot:
        robot.position(day=1, time_h=11.9)
        watcher = ClosingWatcher(robot, threading.Lock(), clock=_Clock("2099-01-01T00:00:00Z"))
        assert watcher.due(datetime(2099, 1, 1, tzinfo=timezone.utc)) is None
        assert watcher.run_once() is None and robot.core.closed == [] and robot.core.seq == 1


def test_the_app_runs_the_watcher_in_its_lifespan(mall):
    """create_app's watcher thread closes the day by the injected clock, and stops with it."""
    mall.position(at="2027-03-28T10:00:00")
    app = create_app(mall, clock=_Clock("2027-03-28T23:00:00+01:00"), closing_poll_s=0.02)
    assert create_app(mall, closing_poll_s=None).state.watcher is None
    with TestClient(app) as http:
        deadline = time.monotonic() + 10
        while not app.state.watcher.closed and time.monotonic() < deadline:
            time.sleep(0.02)
        assert app.state.watcher.closed == [1] and mall.core.closed == [1]
        assert http.get("/status").json()["events"] == 2
    assert app.state.watcher._thread is None  # stopped with the app


# -- learn_traffic on hand-built cores -----------------------------------------------------------
def test_spans_run_from_the_first_request_to_closing_or_the_latest():
    """Today: first to latest request; an ended day (closed or followed): to closing time."""
    core = RobotCore("random", load_scenario("paper"), seed=0)
    core.apply("arrival", {"day": 1, "time_h": 2.0})
    core.apply("arrival", {"day": 1, "time_h": 5.0})
    assert Observed.from_core(core).spans() == {1: [(2.0, 5.0)]}
    core.apply("close_day", {"day": 1})
    assert Observed.from_core(core).spans() == {1: [(2.0, 12.0)]}
    core.apply("arrival", {"day": 2, "time_h": 4.0})
    core.apply("arrival", {"day": 2, "time_h": 3.0})  # out of order: the smallest counts
    core.apply("arrival", {"day": 2, "time_h": 6.5})
    core.apply("arrival", {"day": 3, "time_h": 1.0})  # day 2 ends; day 3 watched no hours yet
    observed = Observed.from_core(core)
    assert observed.spans() == {1: [(2.0, 12.0)], 2: [(3.0, 12.0)]}
    traffic = learn_traffic(observed)
    assert traffic.n_days == 2 and traffic.exposure_hours == pytest.approx(19.0)
    assert traffic.n_arrivals == 6 and traffic.n_approached == 0
    assert traffic.unwatched == 1  # day 3's only request


def test_position_hours_follow_the_visits():
    """Hours at each position: from each move to the next, the last to the day's end."""
    core = RobotCore("random", load_scenario("paper"), seed=0)
    where = core.apply("position", {"day": 1, "time_h": 2.0})["position"]
    other = 1 + where % 3
    core.apply("approach", {"day": 1, "time_h": 4.0, "position": other})  # an override: moved
    core.apply("arrival", {"day": 1, "time_h": 5.0})  # back at the decision's position
    core.apply("close_day", {"day": 1})
    hours = Observed.from_core(core).position_hours()
    assert hours[other] == {1: [(4.0, 5.0)]}
    assert hours[where] == {1: [(2.0, 4.0), (5.0, 12.0)]}


def test_unplaced_and_unwatched_arrivals_are_counted():
    """No position yet: unplaced; a day of one request: unwatched (and unplaced)."""
    core = RobotCore("random", load_scenario("paper"), seed=0)
    core.apply("arrival", {"day": 1, "time_h": 1.0})  # before any position: unplaced
    core.apply("position", {"day": 1, "time_h": 2.0})
    for t in (3.0, 4.0, 5.0):
        core.apply("arrival", {"day": 1, "time_h": t})
    core.apply("arrival", {"day": 2, "time_h": 6.0})  # the day's only request: unwatched
    traffic = learn_traffic(Observed.from_core(core))
    assert (traffic.n_arrivals, traffic.unplaced, traffic.unwatched) == (5, 2, 1)
    assert traffic.overall is not None and traffic.overall.n_arrivals == 4
    assert list(traffic.by_position) == [core.visits[0][2]]
    assert traffic.position_check is None
    assert any("two positions or more" in note for note in traffic.notes)


def test_nothing_watched_yet():
    """No request, or one: no estimate, and a note saying what it needs."""
    core = RobotCore("random", load_scenario("paper"), seed=0)
    empty = learn_traffic(Observed.from_core(core))
    assert empty.overall is None and empty.n_arrivals == 0 and empty.exposure_hours == 0
    assert empty.notes == ("no hours watched yet: the rate needs a day with two requests or more",)
    core.apply("arrival", {"day": 1, "time_h": 3.0})
    one = learn_traffic(Observed.from_core(core))
    assert one.overall is None and one.n_arrivals == 1 and one.unwatched == 0


def test_few_arrivals_say_the_rate_is_not_known_yet():
    """Below MIN_ARRIVALS the note says so; from it on, no such note."""
    core = RobotCore("random", load_scenario("paper"), seed=0)
    for k in range(MIN_ARRIVALS - 1):
        core.apply("arrival", {"day": 1, "time_h": 0.5 * k})
    few = learn_traffic(Observed.from_core(core))
    assert any(
        f"the rate is not known yet: {MIN_ARRIVALS - 1} arrivals watched" in n for n in few.notes
    )
    core.apply("arrival", {"day": 1, "time_h": 11.0})
    enough = learn_traffic(Observed.from_core(core))
    assert not any("not known yet" in n for n in enough.notes)
    assert enough.overall.n_arrivals == MIN_ARRIVALS


def _clock_days(dates: list[str], per_day: int = 24) -> RobotCore:
    """A clock robot on a 10-22 London site, ``per_day`` arrivals on each date, each closed."""
    core = RobotCore("random", MALL, seed=0)
    for day in dates:
        core.apply("position", {"at": f"{day}T10:00:00"})
        for k in range(per_day):
            minutes = 10 * 60 + 5 + k * 29
            core.apply("arrival", {"at": f"{day}T{minutes // 60:02d}:{minutes % 60:02d}:00"})
        core.apply("close_day", {"at": f"{day}T22:30:00"})
    return core


def test_weekdays_and_weekends_are_told_apart_with_clock_time():
    """Fri, Sat, Sun, Mon (2 of each type): a rate for each, and a check of agreement."""
    assert MIN_DAYS_PER_TYPE == 2
    core = _clock_days(["2027-03-26", "2027-03-27", "2027-03-28", "2027-03-29"])
    observed = Observed.from_core(core)
    assert [observed.day_type(d) for d in (1, 2, 3, 4)] == [
        "weekday",
        "weekend",
        "weekend",
        "weekday",
    ]
    traffic = learn_traffic(observed)
    assert set(traffic.by_day_type) == {"weekday", "weekend"}
    assert traffic.by_day_type["weekday"].n_days == 2
    assert traffic.by_day_type["weekend"].n_arrivals == 2 * 24
    assert traffic.day_type_check is not None and traffic.day_type_check.agrees is True
    assert not any("weekdays and weekends" in n for n in traffic.notes)


def test_weekdays_and_weekends_need_enough_days_of_each():
    """One weekend day: no split, a note counting the days of each type."""
    core = _clock_days(["2027-03-26", "2027-03-27", "2027-03-29"])
    traffic = learn_traffic(Observed.from_core(core))
    assert traffic.by_day_type == {} and traffic.day_type_check is None
    assert (
        "weekdays and weekends: need 2 watched days of each (have 2 weekdays, 1 weekend days)"
        in traffic.notes
    )


def test_weekdays_and_weekends_need_clock_time():
    """A robot speaking day and time_h has no calendar: a note, no split."""
    core = RobotCore("random", load_scenario("paper"), seed=0)
    for day in (1, 2, 3, 4, 5):
        for k in range(10):
            core.apply("arrival", {"day": day, "time_h": 1.0 + k})
    traffic = learn_traffic(Observed.from_core(core))
    assert traffic.by_day_type == {} and traffic.day_type_check is None
    assert "weekdays and weekends: need clock time (requests by at)" in traffic.notes
    assert Observed.from_core(core).day_type(1) is None


def test_traffic_json_has_every_part():
    """Traffic.to_json: the counts, the estimates by key, the checks and the notes."""
    core = _clock_days(["2027-03-26", "2027-03-27", "2027-03-28", "2027-03-29"])
    data = learn_traffic(Observed.from_core(core)).to_json()
    assert set(data) == {
        "n_arrivals",
        "n_approached",
        "n_days",
        "exposure_hours",
        "overall",
        "by_position",
        "position_check",
        "unplaced",
        "unwatched",
        "by_day_type",
        "day_type_check",
        "notes",
    }
    assert data["n_arrivals"] == 4 * 24 and data["n_days"] == 4
    assert set(data["by_day_type"]) == {"weekday", "weekend"}
    assert {"rate_per_hour", "band_low", "band_high", "centres_h"} <= set(data["overall"])
    assert "covariance" not in data["overall"]
    assert {"p_value", "agrees", "ratio_to_common"} <= set(data["day_type_check"])


def test_get_arrivals_answers_the_traffic_json(served):
    """GET /arrivals: Traffic.to_json of the robot's core, as JSON."""
    learner, http = served
    for day in (1, 2):
        http.post("/position", json={"day": day, "time_h": 0.0})
        for k in range(15):
            http.post("/arrival", json={"day": day, "time_h": 0.1 + 0.7 * k})
    answer = http.get("/arrivals")
    assert answer.status_code == 200, answer.json()
    data = answer.json()
    assert data.pop("as_of_event") == learner.core.seq == 32
    assert data == learn_traffic(Observed.from_core(learner.core)).to_json()
    assert data["n_arrivals"] == 30 and data["n_days"] == 2
    assert data["overall"]["n_arrivals"] == 30 and data["notes"][-1].startswith("weekdays")
    # closing the day extends its watched hours to closing time: a new estimate says so
    http.post("/close-day", json={"day": 2})
    again = http.get("/arrivals").json()
    assert again["as_of_event"] == 33
    assert data["exposure_hours"] == pytest.approx(12.0 + 9.9)
    assert again["exposure_hours"] == pytest.approx(2 * 12.0)


# -- a month of twenty robots ----------------------------------------------------------------
class _CoreRobot:
    """A RobotCore in memory, with the learner's request methods (what SimulatedPeople calls)."""

    def __init__(self, core: RobotCore) -> None:
        self.core = core

    def _request(self, kind: str, **fields) -> dict:
        return self.core.apply(kind, {k: v for k, v in fields.items() if v is not None})

    def position(self, day=None, time_h=None, request_id=None, at=None):
        return self._request("position", day=day, time_h=time_h, request_id=request_id, at=at)

    def approach(self, day=None, time_h=None, position=None, request_id=None, at=None):
        return self._request(
            "approach", day=day, time_h=time_h, position=position, request_id=request_id, at=at
        )

    def outcome(self, decision_id, success):
        return self._request("outcome", decision_id=decision_id, success=success)

    def close_day(self, day=None, at=None):
        return self._request("close_day", day=day, at=at)


N_ROBOTS, N_DAYS = 20, 30


@pytest.mark.slow
def test_twenty_robots_learn_the_worlds_arrival_rate():
    """A month each: the overall band covers the true rate; positions mostly agree on one."""
    world = load_scenario("paper")
    times = np.linspace(*world.time_bounds_h, 97)
    truth = world.arrivals.rate_per_hour(times)
    coverage, p_values = [], []
    for seed in range(N_ROBOTS):
        core = RobotCore("random", world, seed=seed)
        config = SimulationConfig(seed=seed, position_interval_minutes=15)
        # the people's stream follows SimulatedPeople's seed, not config.seed: give both
        people = SimulatedPeople(
            world, seed=seed, config=config, close_days=True, every_interval=True
        )
        people.run(_CoreRobot(core), range(1, N_DAYS + 1))
        assert core.closed == list(range(1, N_DAYS + 1))
        traffic = learn_traffic(Observed.from_core(core))
        assert traffic.n_days == N_DAYS and traffic.n_approached == people.n_approached
        assert traffic.exposure_hours == pytest.approx(N_DAYS * world.day_length_h)
        assert len(traffic.by_position) == 3 and traffic.unwatched == 0
        low, high = traffic.overall.band(times)
        coverage.append(float(np.mean((low <= truth) & (truth <= high))))
        p_values.append(traffic.position_check.p_value)
    share = float(np.mean(coverage))
    rejected = sum(p < 0.05 for p in p_values)
    print(f"coverage {share:.3f}, rejections {rejected}/{N_ROBOTS}")
    assert share >= 0.85, coverage
    assert rejected <= 4, p_values
