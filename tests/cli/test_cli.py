import json
import os
import sys

import pandas as pd
import pytest
from engage_cli import run_cli

from engage.cli.main import main


def test_scenario_json_reports_the_anchors():
    result = run_cli("scenario", "--json", in_process=False)
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert 0.12 <= info["random_expected"] <= 0.14
    assert 0.595 <= info["optimal_expected"] <= 0.625
    assert 75 <= info["arrivals_per_day_expected"] <= 85
    assert info["max_probability"] == pytest.approx(0.9)
    assert info["positions"] == ["entrance", "food court", "cinema"]


def test_strategies_lists_one_line_each(capsys):
    assert main(["strategies"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    names = [line.split()[0] for line in lines]
    assert {"random", "oracle"} <= set(names)


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_simulate_writes_the_log(tmp_path, suffix, capsys):
    out = tmp_path / f"log{suffix}"
    code = main(
        [
            "simulate",
            "--strategy",
            "oracle",
            "--days",
            "2",
            "--replicates",
            "2",
            "--seed",
            "3",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0
    log = pd.read_parquet(out) if suffix == ".parquet" else pd.read_csv(out)
    assert set(log["replicate"]) == {0, 1} and set(log["day"]) == {1, 2}
    assert [p.name for p in tmp_path.iterdir()] == [out.name]  # no temporary file left behind


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (
            ["--strategy", "nope"],
            "valid strategies: paper-mixed, decaying-mixed, ucb, thompson, greedy, random, oracle",
        ),
        (["--strategy", "random", "--replicates", "0"], "--replicates"),
        (["--strategy", "random", "--days", "-3"], "--days"),
        (["--strategy", "random", "--days", "two"], "--days"),
        (["--strategy", "random", "--seed", "-1"], "--seed"),
        (["--strategy", "random", "--scenario", "missing.toml"], "no such file"),
    ],
)
def test_bad_simulate_values_exit_2_with_one_line(tmp_path, args, match):
    out = tmp_path / "log.parquet"
    result = run_cli("simulate", *args, "--out", str(out))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0]
    assert "Traceback" not in result.stderr
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("", "empty"),
        ("positions = [", "not valid TOML"),
        (None, "no such file"),
    ],
)
def test_bad_scenario_file_exit_2(tmp_path, content, match):
    path = tmp_path / "world.toml"
    if content is not None:
        path.write_text(content)
    result = run_cli("scenario", "--scenario", str(path), "--json")
    assert result.returncode == 2
    assert result.stdout == ""
    assert len(result.stderr.strip().splitlines()) == 1 and match in result.stderr


def test_bad_output_suffix(tmp_path):
    result = run_cli("simulate", "--strategy", "random", "--out", str(tmp_path / "log.txt"))
    assert result.returncode == 2 and "must end in .parquet, .csv, .csv.gz" in result.stderr


@pytest.mark.parametrize(
    ("out", "match"),
    [
        ("run.parquet", "--out '{tmp}/run.parquet': is a folder; give a file name ending in"),
        ("missing/run.parquet", "folder '{tmp}/missing' does not exist"),
        ("", "--out '': empty; give a file name"),
    ],
    ids=["an existing folder", "no parent folder", "empty"],
)
def test_simulate_checks_its_destination_before_simulating(tmp_path, monkeypatch, out, match):
    """Issue 14: `--out run.parquet` naming a folder simulated first, then a traceback."""
    import engage.runs.simulation

    (tmp_path / "run.parquet").mkdir()
    calls = []
    monkeypatch.setattr(engage.runs.simulation, "simulate", lambda *a, **k: calls.append(a))
    target = str(tmp_path / out) if out else ""
    result = run_cli("simulate", "--strategy", "random", "--days", "1", "--out", target)
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and match.format(tmp=tmp_path) in result.stderr
    assert calls == [], "the destination must be refused before any simulation"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.parquet"]
    assert list((tmp_path / "run.parquet").iterdir()) == []


@pytest.mark.parametrize("suffix", [".csv.gz", ".csv.bz2", ".csv.xz"])
def test_simulate_writes_a_compressed_csv_that_reads_back(tmp_path, suffix):
    from engage.runs.logs import read_log

    out = tmp_path / f"log{suffix}"
    result = run_cli("simulate", "--strategy", "random", "--days", "1", "--out", out, "--quiet")
    assert result.returncode == 0, result.stderr
    assert out.read_bytes()[:2] in (b"\x1f\x8b", b"BZ", b"\xfd7")  # gzip, bzip2, xz magic
    assert len(read_log(out)) > 10


def test_console_script_is_installed():
    script = os.path.join(os.path.dirname(sys.executable), "engage")
    assert os.path.exists(script)


# -- strategy labels ---------------------------------------------------------------------------

SHARED = "paper-mixed:engine=exact,position_correlation=0.5"


def test_simulate_takes_a_label_with_every_learner_key(tmp_path):
    """The README's shared-model label runs, and its log is that of the shared model."""
    from engage.runs.simulation import SimulationConfig, simulate
    from engage.strategies import make_strategy
    from engage.surrogates import LearnerConfig
    from engage.world.scenario_file import load_scenario

    out = tmp_path / "shared.parquet"
    args = ["--days", "1", "--replicates", "2", "--seed", "4", "--out", str(out), "--quiet"]
    result = run_cli("simulate", "--strategy", SHARED, *args)
    assert result.returncode == 0, result.stderr
    shared = LearnerConfig(preset="paper", engine="exact", position_correlation=0.5)
    config = SimulationConfig(n_days=1, n_replicates=2, seed=4)
    world = load_scenario("paper")
    expected = simulate(world, make_strategy("paper-mixed", learner=shared), config)
    pd.testing.assert_frame_equal(pd.read_parquet(out), expected)
    independent = simulate(world, make_strategy("paper-mixed"), config)
    assert not pd.read_parquet(out).equals(independent)


def test_label_keys_override_the_learner_options():
    import argparse

    from engage.cli.main import strategy_from_args

    args = argparse.Namespace(preset="fitted", engine="fast", likelihood=None)
    learner = strategy_from_args("ucb:engine=exact,refit_every_days=2", args).learner
    assert (learner.preset, learner.engine, learner.refit_every_days) == ("fitted", "exact", 2)
    none = argparse.Namespace(preset=None, engine=None, likelihood=None)
    assert strategy_from_args("paper-mixed", none).learner.preset == "paper"
    assert strategy_from_args("paper-mixed", args).learner.preset == "fitted"
    assert strategy_from_args("random", none).name == "random"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--strategy", "paper-mixed:colour=red"], "engage: error: strategy "
         "'paper-mixed:colour=red': unknown key 'colour'; valid keys for 'paper-mixed': preset, "
         "engine, likelihood, position_correlation"),
        (["--strategy", "paper-mixed:engine=exact,position_correlation=high"], "engage: error: "
         "strategy 'paper-mixed:engine=exact,position_correlation=high': position_correlation = "
         "'high' is not a finite number"),
        (["--strategy", "ucb:beta=-1"], "engage: error: strategy 'ucb:beta=-1': beta = -1.0: "
         "must be a number >= 0 or 'srinivas'"),
        (["--strategy", "ucb:engine=exact", "--likelihood", "bernoulli"], "engage: error: "
         "strategy 'ucb:engine=exact': engine 'exact' with likelihood 'bernoulli'"),
        (["--strategy", "random:engine=exact"], "engage: error: strategy 'random:engine=exact': "
         "unknown key 'engine'; 'random' is a baseline: it has no learner and takes no keys"),
        (["--strategy", "random", "--engine", "exact"], "engage: error: --engine: strategy "
         "'random' has no learner (a baseline)"),
        (["--strategy", "paper-mixed:position_correlation=0.5"], "engage: error: strategy "
         "'paper-mixed:position_correlation=0.5': position_correlation = 0.5 with engine 'fast': "
         "the shared model runs on the exact engine only (valid engine: exact)"),
    ],
)  # fmt: skip
def test_a_bad_label_exits_2_with_one_line_and_writes_nothing(tmp_path, args, message):
    out = tmp_path / "log.parquet"
    result = run_cli("simulate", *args, "--days", "1", "--out", str(out), "--quiet")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(message), lines
    assert list(tmp_path.iterdir()) == []


def test_simulate_onto_a_full_disk_is_one_line_and_leaves_no_file(tmp_path):
    """RLIMIT_FSIZE below the log's size: the write gets EFBIG, as on a full disk."""
    import resource
    import subprocess

    out = tmp_path / "run.parquet"

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (4000, 4000))

    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "engage.cli.main",
            "simulate",
            "--strategy",
            "random",
            "--days",
            "2",
            "--out",
            str(out),
            "--quiet",
        ],  # fmt: skip
        capture_output=True,
        text=True,
        env=os.environ | {"PYTHONWARNINGS": "ignore", "PYTHONDONTWRITEBYTECODE": "1"},
        preexec_fn=limit,
    )
    assert done.returncode == 2
    assert done.stderr == f"engage: error: {out}: cannot write: File too large (EFBIG)\n"
    assert list(tmp_path.iterdir()) == []
