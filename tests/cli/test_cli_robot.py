"""``engage robot ...``: the operator's command line, in-process, plus one subprocess smoke test.

Every refusal is checked twice: its one-line message (naming the option, the value and what is
valid), and that the state folder's files -- the lock file included, which names its holder only
while held -- are byte for byte what they were before.
"""

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from engage.cli.main import main
from engage.robot.learner import Learner
from engage.robot.state import _sealed
from engage.runs.logs import read_log
from engage.runs.simulation import LOG_COLUMNS
from engage.world.scenario_file import load_scenario

PLAZA_TOML = """\
name = "plaza"
description = "A test plaza: four waiting positions, an 8-20 h day, approaches 0.5-3 m"

[domain]
time_h = [8.0, 20.0]
distance_m = [0.5, 3.0]

[arrivals]
rate_unit_s = 30.0
knots_h = [8.0, 14.0, 20.0]
rates = [0.05, 0.1, 0.05]
""" + "".join(
    f"""
[[positions]]
name = "{name}"
[[positions.bumps]]
peak = 0.8
time_h = {time_h}
distance_m = {distance_m}
time_width_h = 2.0
distance_width_m = 0.8
"""
    for name, time_h, distance_m in [
        ("north", 10.0, 1.0),
        ("east", 13.0, 1.5),
        ("south", 16.0, 2.0),
        ("west", 19.0, 2.5),
    ]
)


def robot(capsys, *args):
    """``engage robot ARGS``: the exit status, standard output and standard error."""
    capsys.readouterr()
    code = main(["robot", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def ok(capsys, *args):
    """The standard output of ``engage robot ARGS``, which must succeed without a warning."""
    code, out, err = robot(capsys, *args)
    assert code == 0 and err == "", err
    return out


def answer(capsys, *args):
    """The one JSON object ``engage robot ARGS --json`` prints."""
    code, out, err = robot(capsys, *args, "--json")
    assert code == 0, err
    assert len(out.strip().splitlines()) == 1
    return json.loads(out, parse_constant=pytest.fail)  # strict: no NaN or Infinity


def fingerprint(folder: Path) -> dict[str, str]:
    """SHA-256 of every file under ``folder``."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def refused(capsys, folder: Path, *args, match: str) -> str:
    """Run a command that must fail: exit 2, one line naming the problem, nothing changed."""
    before = fingerprint(folder) if folder.is_dir() else None
    code, out, err = robot(capsys, *args)
    assert code == 2, (out, err)
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("engage: error: "), err
    assert match in lines[0], lines[0]
    if before is None:
        assert not folder.exists()
    else:
        assert fingerprint(folder) == before
    return lines[0]


@pytest.fixture()
def plaza(tmp_path):
    path = tmp_path / "plaza.toml"
    path.write_text(PLAZA_TOML)
    return path


@pytest.fixture()
def paper_robot(tmp_path, capsys):
    """A paper-world folder, a snapshot every 3 events: a trial on day 1, a pending approach
    on day 2 (events: pos-000001, app-000002, outcome, app-000004 on day 2; snapshots after
    events 3 and 4)."""
    folder = tmp_path / "robot"
    ok(capsys, "init", folder, "--strategy", "paper-mixed", "--seed", 1, "--snapshot-every", 3)
    ok(capsys, "position", folder, "--day", 1, "--time", 9.0)
    ok(capsys, "approach", folder, "--day", 1, "--time", 9.2)
    ok(capsys, "outcome", folder, "--decision", "app-000002", "--success", 1)
    ok(capsys, "approach", folder, "--day", 2, "--time", 3.0)
    assert (folder / "snapshots" / f"{3:012d}" / "arrays.npz").is_file()
    return folder


# -- the operator's loop ----------------------------------------------------------------------
def test_a_full_loop_on_a_four_position_world(tmp_path, plaza, capsys):
    folder = tmp_path / "robot"
    created = answer(
        capsys, "init", folder, "--strategy", "paper-mixed", "--scenario", plaza, "--seed", 5
    )
    assert created["scenario"] == "plaza" and created["strategy"] == "paper-mixed"
    assert (created["trials"], created["events"], created["pending"]) == (0, 0, [])

    where = answer(capsys, "position", folder, "--day", 1, "--time", 8.5)
    assert where["decision_id"] == "pos-000001" and where["repeat"] is False
    assert 1 <= where["position"] <= 4 and (where["day"], where["time_h"]) == (1, 8.5)
    person = answer(capsys, "approach", folder, "--day", 1, "--time", 8.75)
    assert person["decision_id"] == "app-000002"
    assert person["position"] == where["position"]
    assert person["position_decision_id"] == "pos-000001"
    assert 0.5 <= person["distance_m"] <= 3.0
    assert answer(capsys, "status", folder)["pending"] == ["app-000002"]
    learned = answer(capsys, "outcome", folder, "--decision", "app-000002", "--success", 1)
    assert learned == {
        "decision_id": "app-000002",
        "success": True,
        "learned": True,
        "repeat": False,
    }

    other = 4 if where["position"] != 4 else 1
    override = answer(capsys, "approach", folder, "--day", 1, "--time", 19.5, "--position", other)
    assert (override["position"], override["position_branch"]) == (other, "override")
    assert (
        answer(
            capsys, "outcome", folder, "--decision", override["decision_id"], "--success", "false"
        )["learned"]
        is True
    )

    status = answer(capsys, "status", folder)
    assert status["trials"] == 2 and status["successes"] == 1 and status["pending"] == []
    assert (status["days"], status["day"], status["strategy"]) == (1, 1, "paper-mixed")
    assert status["model_version"] == 2 and status["events"] == 5

    world = load_scenario(plaza)
    for suffix in (".parquet", ".csv"):
        out = tmp_path / f"trials{suffix}"
        report = answer(capsys, "export", folder, "--out", out)
        assert report["trials"] == 2 and report["format"] == suffix[1:]
        raw = pd.read_parquet(out) if suffix == ".parquet" else pd.read_csv(out)
        assert tuple(raw.columns) == LOG_COLUMNS
        log = read_log(out, world.n_positions, world.time_bounds_h, world.distance_bounds_m)
        assert log["position"].tolist() == [where["position"], other]
        assert log["success"].tolist() == [True, False]
        code = main(
            [
                "predict",
                "--log",
                str(out),
                "--position",
                str(other),
                "--time",
                "19",
                "--scenario",
                str(plaza),
                "--preset",
                "paper",
                "--json",
            ]
        )
        assert code == 0
        assert json.loads(capsys.readouterr().out)["n_observations"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "plaza.toml",
        "robot",
        "trials.csv",
        "trials.parquet",
    ]

    report = answer(capsys, "verify", folder)
    assert (report["events"], report["trials"], report["torn_bytes"]) == (5, 2, 0)


def test_the_exported_log_has_the_simulators_types(paper_robot, tmp_path, capsys):
    from engage.runs.simulation import SimulationConfig, simulate
    from engage.strategies import strategy_from_label

    out = tmp_path / "robot.parquet"
    assert robot(capsys, "export", paper_robot, "--out", out)[0] == 0
    simulated = simulate(
        load_scenario("paper"),
        strategy_from_label("paper-mixed"),
        SimulationConfig(n_days=1),
        progress=False,
    )
    exported = pd.read_parquet(out)
    kinds = {column: dtype.name for column, dtype in exported.dtypes.items()}
    assert kinds == {column: dtype.name for column, dtype in simulated.dtypes.items()}
    assert exported["p_true"].isna().all() and exported["replicate"].tolist() == [0]


def test_human_output_is_short_lines(paper_robot, tmp_path, plaza, capsys):
    out = ok(capsys, "init", tmp_path / "plaza-robot", "--strategy", "random", "--scenario", plaza)
    assert out == (
        f"created {tmp_path / 'plaza-robot'}: strategy random, plaza (4 positions, day 8-20 h, "
        "distances 0.5-3 m), seed 0, a snapshot every 500 events\n"
    )
    out = ok(capsys, "position", paper_robot, "--day", 2, "--time", 3.5)
    assert out.startswith("position ") and out.endswith("-- decision pos-000005\n")
    out = ok(capsys, "approach", paper_robot, "--day", 2, "--time", 3.6, "--position", 3)
    assert " m at position 3, cinema" in out and out.endswith("-- decision app-000006\n")
    out = ok(capsys, "outcome", paper_robot, "--decision", "app-000006", "--success", 0)
    assert out == "app-000006: failure, learned (2 trials, model version 3)\n"
    out = ok(capsys, "abandon", paper_robot, "--decision", "app-000004")
    assert out == "app-000004: abandoned (logged, not learned)\n"
    table = dict(line.split("  ", 1) for line in ok(capsys, "status", paper_robot).splitlines())
    assert table["strategy"].strip() == "paper-mixed"
    assert table["trials"].strip() == "2 (1 engaged, rate 0.500)"
    assert table["days"].strip() == "2 (day 1 to 2)" and table["pending"].strip() == "none"
    out = ok(capsys, "export", paper_robot, "--out", tmp_path / "log.csv")
    assert out == f"wrote 2 trials to {tmp_path / 'log.csv'}\n"
    out = ok(capsys, "verify", paper_robot)
    assert out == f"OK {paper_robot}: 8 events replayed, 3 snapshots checked, 2 trials\n"


def test_abandon_and_repeats(paper_robot, capsys):
    gone = answer(capsys, "abandon", paper_robot, "--decision", "app-000004")
    assert gone == {"decision_id": "app-000004", "abandoned": True, "repeat": False}
    before = fingerprint(paper_robot)
    assert answer(capsys, "abandon", paper_robot, "--decision", "app-000004")["repeat"] is True
    again = answer(capsys, "outcome", paper_robot, "--decision", "app-000002", "--success", "1")
    assert again["repeat"] is True and again["learned"] is False
    assert fingerprint(paper_robot) == before
    status = answer(capsys, "status", paper_robot)
    assert (status["abandoned"], status["pending"], status["trials"]) == (1, [], 1)
    refused(
        capsys,
        paper_robot,
        "outcome",
        paper_robot,
        "--decision",
        "app-000004",
        "--success",
        1,
        match="--decision: decision_id = 'app-000004': already answered (abandoned)",
    )


def test_a_request_id_repeats_the_first_answer(paper_robot, capsys):
    first = answer(capsys, "position", paper_robot, "--day", 2, "--time", 4, "--request-id", "r1")
    before = fingerprint(paper_robot)
    again = answer(capsys, "position", paper_robot, "--day", 2, "--time", 4, "--request-id", "r1")
    assert again == {**first, "repeat": True}
    assert fingerprint(paper_robot) == before
    refused(
        capsys,
        paper_robot,
        "position",
        paper_robot,
        "--day",
        2,
        "--time",
        5,
        "--request-id",
        "r1",
        match="--request-id: request_id = 'r1': already used for a different request",
    )


# -- refused requests leave the folder as it was -----------------------------------------------
@pytest.mark.parametrize(
    ("args", "match"),
    [
        (
            ["outcome", "--decision", "app-999999", "--success", 1],
            "--decision: decision_id = 'app-999999': unknown (approaches are app-000002 .. "
            "app-000004)",
        ),
        (
            ["outcome", "--decision", "app-000002", "--success", 0],
            "--decision: decision_id = 'app-000002': already answered (success = True); an outcome "
            "cannot change",
        ),
        (
            ["outcome", "--decision", "pos-000001", "--success", 1],
            "--decision: decision_id = 'pos-000001': a position decision; outcomes and "
            "abandonments belong to approach decisions",
        ),
        (
            ["abandon", "--decision", "app-000002"],
            "--decision: decision_id = 'app-000002': already has an outcome (success)",
        ),
        (
            ["outcome", "--decision", "app-000004", "--success", 2],
            "argument --success: '2': must be 1 (engaged) or 0 (did not engage)",
        ),
        (["outcome", "--decision", "app-000004", "--success", "yes"], "argument --success: 'yes'"),
        (
            ["position", "--day", 2, "--time", 12.5],
            "--time: time_h = 12.5: outside the scenario's day [0, 12] h",
        ),
        (["approach", "--day", 2, "--time", -1], "--time: time_h = -1.0: outside the scenario's"),
        (["position", "--day", 2, "--time", "nan"], "--time: time_h = nan: outside"),
        (
            ["position", "--day", 1, "--time", 9.0],
            "--day: day = 1: goes backwards (the last request was on day 2)",
        ),
        (
            ["position", "--day", 2, "--time", "abc"],
            "argument --time: 'abc' is not a number (the time of day in hours",
        ),
        (["position", "--day", 0, "--time", 3], "argument --day: '0': must be an integer >= 1"),
        (["position", "--day", "two", "--time", 3], "argument --day: 'two' is not an integer"),
        (["position", "--time", 3], "--at: missing; give --at STAMP (ISO 8601) or --day D"),
        (
            ["approach", "--day", 2, "--time", 3, "--position", 9],
            "--position: position = 9: must be an integer in 1..3 (positions are numbered from 1)",
        ),
        (
            ["approach", "--day", 2, "--time", 3, "--position", 0],
            "argument --position: '0': must be an integer >= 1",
        ),
        (
            ["position", "--day", 2, "--time", 3, "--request-id", ""],
            "--request-id: request_id = '': must be a non-empty string",
        ),
        (
            ["position", "--day", 2, "--time", 3, "--request-id", "x" * 201],
            "--request-id: request_id = 'xxxx",
        ),
    ],
)
def test_a_refused_request_changes_nothing(paper_robot, capsys, args, match):
    command, *rest = args
    refused(capsys, paper_robot, command, paper_robot, *rest, match=match)


@pytest.mark.parametrize(
    ("out", "match"),
    [
        ("log.txt", "--out '{tmp}/log.txt': the file name must end in .parquet, .csv, .csv.gz"),
        ("folder.parquet", "--out '{tmp}/folder.parquet': is a folder; give a file name ending"),
        ("missing/log.csv", "--out '{tmp}/missing/log.csv': folder '{tmp}/missing' does not exist"),
        ("robot/log.csv", "--out '{tmp}/robot/log.csv': inside the state folder"),
    ],
)
def test_a_refused_export_writes_nothing(paper_robot, tmp_path, capsys, out, match):
    (tmp_path / "folder.parquet").mkdir()
    listing = sorted(tmp_path.rglob("*"))
    refused(
        capsys,
        paper_robot,
        "export",
        paper_robot,
        "--out",
        tmp_path / out,
        match=match.format(tmp=tmp_path),
    )
    assert sorted(tmp_path.rglob("*")) == listing


def test_the_lock_refuses_a_second_writer(paper_robot, capsys):
    with Learner.open(paper_robot, holder="engage serve"):
        line = refused(
            capsys,
            paper_robot,
            "position",
            paper_robot,
            "--day",
            2,
            "--time",
            3,
            match="in use by another process",
        )
        assert "engage serve" in line
        assert answer(capsys, "status", paper_robot)["pending"] == ["app-000004"]
        assert answer(capsys, "verify", paper_robot)["events"] == 4


# -- init ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "match"),
    [
        (
            ["--strategy", "nope"],
            "--strategy: strategy 'nope': unknown strategy 'nope'; valid strategies: paper-mixed",
        ),
        (["--strategy", "ucb:beta"], "--strategy: strategy 'ucb:beta': 'beta' is not key=value"),
        (
            ["--strategy", "random", "--scenario", "mall"],
            "--scenario: mall: no such file "
            "(built-in scenarios: auckland, flat, mall-london, narrow, paper, paper-swap, "
            "paper-weekly, several-good)",
        ),
        (["--strategy", "random", "--scenario", "{tmp}/bad.toml"], "--scenario: {tmp}/bad.toml"),
        (["--strategy", "random", "--seed", -1], "argument --seed: '-1': must be an integer >= 0"),
        (
            ["--strategy", "random", "--snapshot-every", 0],
            "argument --snapshot-every: '0': must be an integer >= 1",
        ),
        (["--seed", 1], "the following arguments are required: --strategy"),
    ],
)
def test_a_refused_init_leaves_no_folder(tmp_path, capsys, args, match):
    (tmp_path / "bad.toml").write_text('name = "bad"\n[domain]\ntime_h = [3.0, 1.0]\n')
    args = [str(a).format(tmp=tmp_path) for a in args]
    refused(
        capsys,
        tmp_path / "new" / "robot",
        "init",
        tmp_path / "new" / "robot",
        *args,
        match=match.format(tmp=tmp_path),
    )
    assert not (tmp_path / "new").exists()


def test_init_refuses_a_folder_that_is_not_empty(tmp_path, paper_robot, capsys):
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "notes.txt").write_text("mine")
    refused(
        capsys,
        taken,
        "init",
        taken,
        "--strategy",
        "random",
        match=f"{taken}: is a folder that is not empty; give a new folder",
    )
    refused(
        capsys,
        paper_robot,
        "init",
        paper_robot,
        "--strategy",
        "random",
        match="is a folder that is not empty",
    )


# -- damaged, foreign and newer folders --------------------------------------------------------
def test_a_damaged_event_line_is_named(paper_robot, capsys):
    events = paper_robot / "events.jsonl"
    lines = events.read_bytes().splitlines(keepends=True)
    lines[1] = lines[1][: len(lines[1]) // 2] + b"\n"  # line 2 of 4 cut short
    events.write_bytes(b"".join(lines))
    message = f"{events}: line 2 is not valid JSON: the event log is damaged"
    for command in (["status"], ["verify"], ["export", "--out", paper_robot.parent / "x.csv"]):
        refused(capsys, paper_robot, command[0], paper_robot, *command[1:], match=message)
    refused(capsys, paper_robot, "position", paper_robot, "--day", 2, "--time", 3, match=message)
    assert not (paper_robot.parent / "x.csv").exists()


def test_a_damaged_snapshot_is_named(paper_robot, capsys):
    snapshots = sorted(p.name for p in (paper_robot / "snapshots").iterdir())
    assert snapshots == [f"{3:012d}", f"{4:012d}"]  # every 3 events, and after day 1's end
    npz = paper_robot / "snapshots" / snapshots[-1] / "arrays.npz"
    data = bytearray(npz.read_bytes())
    data[len(data) // 2] ^= 0xFF
    npz.write_bytes(bytes(data))
    message = f"{npz}: fails its sha256 checksum"
    refused(capsys, paper_robot, "verify", paper_robot, match=message)
    refused(capsys, paper_robot, "position", paper_robot, "--day", 2, "--time", 3, match=message)
    refused(capsys, paper_robot, "status", paper_robot, match=message)


def test_a_newer_schema_is_refused(paper_robot, capsys):
    manifest = paper_robot / "robot.json"
    body = {k: v for k, v in json.loads(manifest.read_text()).items() if k != "sha256"}
    manifest.write_bytes(_sealed({**body, "schema_version": 99}))
    for command in ("status", "verify"):
        refused(capsys, paper_robot, command, paper_robot, match="written by a newer engage")
    refused(
        capsys,
        paper_robot,
        "outcome",
        paper_robot,
        "--decision",
        "app-000004",
        "--success",
        1,
        match=f"{manifest}: schema_version = 99 was written by a newer engage",
    )


def test_a_folder_that_is_not_a_robot_state_folder(tmp_path, capsys):
    other = tmp_path / "other"
    other.mkdir()
    (other / "data.csv").write_text("a,b\n")
    for args in (["status"], ["verify"], ["position", "--day", 1, "--time", 3]):
        refused(
            capsys,
            other,
            args[0],
            other,
            *args[1:],
            match=f"{other}: not a robot state folder (no robot.json)",
        )
    assert sorted(p.name for p in other.iterdir()) == ["data.csv"]  # no lock file either
    missing = tmp_path / "missing"
    refused(
        capsys,
        missing,
        "approach",
        missing,
        "--day",
        1,
        "--time",
        3,
        match=f"{missing}: no such folder; create one with `engage robot init",
    )


def test_a_torn_final_record_is_reported_then_set_aside(paper_robot, capsys):
    events = paper_robot / "events.jsonl"
    good_bytes = events.stat().st_size
    with open(events, "ab") as f:
        f.write(b'{"seq": 5, "kind": "posi')  # a crash in the middle of the last write
    status = answer(capsys, "status", paper_robot)
    assert status["recovery"]["torn_bytes"] == 24 and status["events"] == 4
    code, out, _ = robot(capsys, "verify", paper_robot)
    assert code == 0 and "a torn final record of 24 bytes" in out
    code, out, err = robot(capsys, "position", paper_robot, "--day", 2, "--time", 3)
    assert code == 0 and "decision pos-000005" in out
    assert err.startswith("engage: warning: ") and err.count("\n") == 1
    assert "the last record was incomplete (24 bytes" in err
    aside = paper_robot / f"events.torn-{good_bytes}.jsonl"
    assert f"moved to {aside}" in err and aside.read_bytes() == b'{"seq": 5, "kind": "posi'
    assert answer(capsys, "verify", paper_robot)["events"] == 5


# -- the console entry ----------------------------------------------------------------------
def test_the_console_entry_runs_a_robot_command(paper_robot):
    root = Path(__file__).resolve().parents[2]
    env = os.environ | {"PYTHONPATH": str(root), "PYTHONWARNINGS": "ignore"}
    command = [
        sys.executable,
        "-m",
        "engage.cli.main",
        "robot",
        "approach",
        str(paper_robot),
        "--day",
        "3",
        "--time",
        "6.5",
        "--json",
    ]
    result = subprocess.run(command, capture_output=True, text=True, env=env, timeout=120)
    assert result.returncode == 0, result.stderr
    reply = json.loads(result.stdout)
    assert reply["decision_id"] == "app-000005" and reply["day"] == 3
