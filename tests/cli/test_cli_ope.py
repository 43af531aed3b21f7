"""``engage ope``: simulated and robot logs alike, JSON and text, clean refusals."""

from __future__ import annotations

import json

import pytest
from engage_cli import run_cli

from engage.runs.logs import write_log


@pytest.fixture(scope="module")
def one_log(tmp_path_factory, mixed_log):
    folder = tmp_path_factory.mktemp("ope")
    path = folder / "log.parquet"
    write_log(mixed_log[mixed_log.replicate == 1], path)
    write_log(mixed_log, folder / "three.parquet")
    return path


def test_json_has_the_issues_fields(one_log):
    done = run_cli("ope", "--log", one_log, "--target", "greedy", "--fit-days", "2", "--json",
                   "--boot", "300", in_process=False)  # fmt: skip
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["target"] == "greedy" and out["fit_days"] == 2
    assert out["n_trials"] > 0 and out["ess"] > 0 and out["bandwidth_m"] > 0
    for name in ("ips", "snips", "dr"):
        assert set(out[name]) == {"value", "ci_low", "ci_high"}
        assert out[name]["ci_low"] <= out[name]["value"] <= out[name]["ci_high"]


def test_text_output_and_estimator_choice(one_log):
    done = run_cli("ope", "--log", one_log, "--target", "random", "--estimators", "ips,snips",
                   "--boot", "200")  # fmt: skip
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith("random: learned from days 1-2, evaluated on days 3-4")
    assert lines[1].lstrip().startswith("ips") and lines[2].lstrip().startswith("snips")
    assert "dr " not in done.stdout and "effective sample size" in done.stdout


def test_a_robot_log_exported_by_engage_robot(tmp_path, paper_world):
    from engage.robot import Learner
    from engage.robot.people import SimulatedPeople

    folder = tmp_path / "robot"
    with Learner.create(folder, "paper-mixed", seed=2) as learner:
        SimulatedPeople(paper_world, seed=2).run(learner, range(1, 4))
    exported = tmp_path / "robot.csv"
    assert run_cli("robot", "export", folder, "--out", exported).returncode == 0
    done = run_cli("ope", "--log", exported, "--target", "ucb", "--fit-days", "1", "--json",
                   "--boot", "200")  # fmt: skip
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["n_trials"] > 0
    # the robot's path carries the same diagnostics and warnings as a simulated log's
    assert {"ess_share", "pareto_k", "interval", "betting", "warnings"} <= set(out)
    assert out["interval"] == ("betting" if out["warnings"] else "bootstrap")
    text = run_cli("ope", "--log", exported, "--target", "ucb", "--fit-days", "1",
                   "--boot", "200")  # fmt: skip
    assert text.stdout.count("warning: ") == len(out["warnings"])


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--target", "nope"], "unknown strategy 'nope'"),
        (["--target", "greedy", "--fit-days", "4"], "no day is left to evaluate"),
        (["--target", "greedy", "--estimators", "ips,x"], "estimators = 'ips,x'"),
        (["--target", "greedy", "--bandwidth", "-2"], "argument --bandwidth: '-2'"),
        (["--target", "greedy", "--level", "1.5"], "argument --level: '1.5'"),
        (["--target", "greedy", "--scenario", "nope"], "nope"),
    ],
)
def test_refusals_exit_2_with_one_line(one_log, args, match):
    done = run_cli("ope", "--log", one_log, *args)
    assert done.returncode == 2
    assert match in done.stderr and done.stderr.count("\n") == 1, done.stderr


def test_a_log_without_propensities_and_a_multi_robot_log(one_log, tmp_path, mixed_log):
    bare = tmp_path / "bare.csv"
    write_log(mixed_log[["day", "time_h", "position", "distance_m", "success"]], bare)
    done = run_cli("ope", "--log", bare, "--target", "greedy")
    assert done.returncode == 2 and "missing column(s) ['position_prob'" in done.stderr
    three = one_log.parent / "three.parquet"
    done = run_cli("ope", "--log", three, "--target", "greedy")
    assert done.returncode == 2 and "holds 3 logs (replicates 0..2)" in done.stderr
    done = run_cli("ope", "--log", three, "--target", "random", "--replicate", "2",
                   "--estimators", "ips", "--boot", "100")  # fmt: skip
    assert done.returncode == 0, done.stderr
    done = run_cli("ope", "--log", three, "--target", "random", "--replicate", "5")
    assert done.returncode == 2 and "--replicate 5: not in" in done.stderr


def test_interval_choice_and_the_betting_interval_in_json(one_log):
    out = {}
    for how in ("bootstrap", "betting", "auto"):
        done = run_cli("ope", "--log", one_log, "--target", "random", "--fit-days", "2",
                       "--json", "--boot", "200", "--interval", how)  # fmt: skip
        assert done.returncode == 0, done.stderr
        out[how] = json.loads(done.stdout)
    assert out["bootstrap"]["interval"] == "bootstrap"
    assert out["betting"]["interval"] == "betting"
    assert out["auto"]["interval"] == ("betting" if out["auto"]["warnings"] else "bootstrap")
    bet = out["bootstrap"]["betting"]
    for name in ("ips", "snips", "dr", "cdr"):
        assert out["betting"][name]["ci_low"] == bet["ci_low"]
        assert out["betting"][name]["value"] == out["bootstrap"][name]["value"]
    assert 0 < out["bootstrap"]["ess_share"] <= 1


def test_text_names_the_interval_and_the_diagnostics(one_log):
    done = run_cli("ope", "--log", one_log, "--target", "random", "--fit-days", "2",
                   "--boot", "200", "--interval", "bootstrap")  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "days resampled" in done.stdout and "betting interval [" in done.stdout
    assert "Pareto k" in done.stdout and "of the trials)" in done.stdout


def test_pooled_over_the_robots_of_a_file(one_log):
    three = one_log.parent / "three.parquet"
    done = run_cli("ope", "--log", three, "--target", "random", "--pooled", "--json",
                   "--boot", "200", "--estimators", "ips,snips")  # fmt: skip
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["replicate"] == "pooled" and out["robots"] == 3
    assert out["ips"]["ci_low"] <= out["ips"]["value"] <= out["ips"]["ci_high"]
    done = run_cli("ope", "--log", three, "--target", "random", "--pooled", "--boot", "100",
                   "--estimators", "ips")  # fmt: skip
    assert done.returncode == 0 and "3 robots pooled" in done.stdout
    done = run_cli("ope", "--log", three, "--target", "random", "--pooled", "--replicate", "1")
    assert done.returncode == 2 and "not allowed with argument" in done.stderr


def test_ope_calibrate_writes_the_table(tmp_path):
    folder, table = tmp_path / "runs", tmp_path / "table.csv"
    done = run_cli("ope-calibrate", "--worlds", "1", "--logs", "2", "--days", "3", "--fit-days",
                   "2", "--boot", "50", "--jobs", "2", "--folder", folder, "--out", table,
                   in_process=False)  # fmt: skip
    assert done.returncode == 0, done.stderr
    import pandas as pd

    frame = pd.read_csv(table)
    assert set(frame.world) == {"paper", "narrow", "several-good", "flat", "gen-0"}
    assert set(frame.estimator) == {"ips", "snips", "dr", "cdr", "betting"}
    assert "coverage of the runs without a warning" in done.stdout
    again = run_cli("ope-calibrate", "--worlds", "1", "--logs", "2", "--days", "3",
                    "--fit-days", "2", "--boot", "50", "--folder", folder)  # fmt: skip
    assert again.returncode == 0  # from the kept runs


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--days", "3", "--fit-days", "3"], "--fit-days 3: must be below --days 3"),
        (["--out", "table.txt"], "write the table as .csv"),
        (["--logs", "1"], "argument --logs"),
    ],
)
def test_ope_calibrate_refusals(tmp_path, args, match):
    done = run_cli("ope-calibrate", "--folder", tmp_path / "runs", *args)
    assert done.returncode == 2 and match in done.stderr, done.stderr
    assert not (tmp_path / "runs").exists()
