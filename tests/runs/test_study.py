import json
import os
import re
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

from engage.runs.study import (
    EXACT_BLOCK_SIZE,
    FAST_BLOCK_SIZE,
    StudyConfig,
    Unit,
    load_manifest,
    load_study,
    plan_units,
    run_study,
    verify_study,
)
from engage.surrogates.presets import LearnerConfig
from engage.system.errors import ConfigError

SMALL = StudyConfig(strategies=("paper-mixed", "random"), n_replicates=6, n_days=3, block_size=2)


def test_one_worker_equals_two_workers(tmp_path):
    run_study(SMALL, tmp_path / "a", workers=1, progress=False)
    run_study(SMALL, tmp_path / "b", workers=2, progress=False)
    pd.testing.assert_frame_equal(load_study(tmp_path / "a"), load_study(tmp_path / "b"))


def test_dask_local_cluster_equals_local_run(tmp_path):
    from dask.distributed import LocalCluster

    run_study(SMALL, tmp_path / "local", progress=False)
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        run_study(SMALL, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False)
    pd.testing.assert_frame_equal(load_study(tmp_path / "local"), load_study(tmp_path / "dask"))


def test_block_size_and_order_do_not_change_results(tmp_path):
    run_study(SMALL, tmp_path / "a", progress=False)
    other = StudyConfig(**{**SMALL.__dict__, "block_size": 5})
    run_study(other, tmp_path / "b", progress=False)
    pd.testing.assert_frame_equal(load_study(tmp_path / "a"), load_study(tmp_path / "b"))


def test_adding_replicates_leaves_the_first_unchanged(tmp_path):
    run_study(SMALL, tmp_path / "s", progress=False)
    first = load_study(tmp_path / "s")
    files = {p: p.stat().st_mtime_ns for p in (tmp_path / "s").rglob("*.parquet")}
    bigger = StudyConfig(**{**SMALL.__dict__, "n_replicates": 9})
    result = run_study(bigger, tmp_path / "s", progress=False)
    assert result.units_run == 4  # replicates 6-7 and 8 of each strategy
    assert all(p.stat().st_mtime_ns == t for p, t in files.items())  # nothing rewritten
    extended = load_study(tmp_path / "s")
    again = extended[extended["replicate"] < 6].reset_index(drop=True)
    pd.testing.assert_frame_equal(again, first)
    run_study(bigger, tmp_path / "fresh", progress=False)
    pd.testing.assert_frame_equal(extended, load_study(tmp_path / "fresh"))


def test_rerun_skips_done_units_and_cleans_temporaries(tmp_path):
    run_study(SMALL, tmp_path, progress=False)
    stale = tmp_path / "trials" / "random" / ".replicates-00000-00002.parquet.x.tmp"
    stale.write_text("half a file")
    result = run_study(SMALL, tmp_path, progress=False)
    assert result.units_run == 0 and result.units_skipped == 6
    assert not stale.exists()
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["complete"] and len(manifest["runs"]) == 2
    assert manifest["config"]["strategies"] == ["paper-mixed", "random"]
    assert "git revision" in manifest["provenance"] and "torch" in manifest["provenance"]


def test_a_different_study_is_refused(tmp_path):
    run_study(SMALL, tmp_path, progress=False)
    other = StudyConfig(**{**SMALL.__dict__, "seed": 1})
    with pytest.raises(ConfigError, match="different study.*seed"):
        run_study(other, tmp_path, progress=False)
    assert len(load_study(tmp_path)) > 0


def test_plan_units_aligns_blocks_and_fills_gaps(tmp_path):
    units = plan_units(StudyConfig(strategies=("random",), n_replicates=5, block_size=2))
    assert units == [Unit("random", 0, 2), Unit("random", 2, 4), Unit("random", 4, 5)]
    assert Unit.from_path(tmp_path / "random" / "replicates-00002-00004.parquet") == units[1]
    assert Unit.from_path(tmp_path / "random" / ".replicates-00002-00004.parquet.tmp") is None


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"strategies": ("nope",)}, "valid strategies"),
        ({"strategies": ()}, "at least one"),
        ({"strategies": ("random", "random")}, "repeated"),
        ({"n_replicates": 0}, "n_replicates"),
        ({"block_size": 0}, "block_size"),
        ({"engine": "warp"}, "valid engines"),
    ],
)
def test_config_validation(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        StudyConfig(**kwargs)


@pytest.mark.slow
def test_sigkill_then_resume_gives_identical_results(tmp_path):
    """Must show: a study killed with SIGKILL mid-run and rerun equals an uninterrupted run."""
    args = [
        "--strategy",
        "paper-mixed",
        "--strategy",
        "random",
        "--replicates",
        "8",
        "--days",
        "3",
        "--block-size",
        "1",
        "--workers",
        "1",  # the worker processes' stop is tested with SIGINT/SIGTERM (test_study_faults.py)
        "--quiet",
    ]
    killed = tmp_path / "killed"
    command = [sys.executable, "-m", "engage.cli.main", "study", *args, "--out", str(killed)]
    env = os.environ | {"PYTHONWARNINGS": "ignore"}
    # its own session, so that the kill reaches its worker processes too, as a batch system's
    # kill of a job does (a SIGKILL'd parent cannot stop its workers)
    process = subprocess.Popen(command, env=env, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(killed.glob("trials/*/replicates-*.parquet"))) < 2:
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    done = len(list(killed.glob("trials/*/replicates-*.parquet")))
    assert 2 <= done < 16, f"the kill should land mid-study ({done} of 16 units done)"
    subprocess.run(command, env=env, check=True)
    assert verify_study(killed).ok
    clean = StudyConfig(
        strategies=("paper-mixed", "random"), n_replicates=8, n_days=3, block_size=1
    )  # the same study as the command's, run undisturbed in this process
    run_study(clean, tmp_path / "clean", progress=False)
    pd.testing.assert_frame_equal(load_study(killed), load_study(tmp_path / "clean"))


def test_variants_and_added_strategies_share_a_folder(tmp_path):
    base = StudyConfig(strategies=("paper-mixed",), n_replicates=3, n_days=2)
    run_study(base, tmp_path, progress=False)
    more = StudyConfig(
        strategies=("paper-mixed", "paper-mixed:likelihood=bernoulli", "random"),
        n_replicates=3,
        n_days=2,
    )
    result = run_study(more, tmp_path, progress=False)
    assert result.units_run == 2  # paper-mixed was already done
    log = load_study(tmp_path)
    assert list(log["strategy"].cat.categories) == list(more.strategies)
    assert set(log["strategy"]) == set(more.strategies)
    assert more.learner_for("paper-mixed:likelihood=bernoulli").likelihood == "bernoulli"
    assert more.learner_for("random") is None
    only = load_study(tmp_path, strategies=["random"])
    assert set(only["strategy"]) == {"random"}


@pytest.mark.parametrize(
    ("label", "match"),
    [
        ("paper-mixed:colour=red", "strategy 'paper-mixed:colour=red': unknown key 'colour'"),
        ("paper-mixed:engine", "'engine' is not key=value"),
        ("random:preset=paper", "'random' is a baseline"),
        ("ucb:engine=warp", "strategy 'ucb:engine=warp': unknown engine 'warp'; valid engines"),
        ("ucb:beta=-1", "strategy 'ucb:beta=-1': beta = -1.0: must be a number >= 0"),
        ("paper-mixed:p_mean=2", "strategy 'paper-mixed:p_mean=2': p_mean = 2.0: must be a prob"),
    ],
)
def test_bad_variant_labels(label, match):
    with pytest.raises(ConfigError, match=re.escape(match)):
        StudyConfig(strategies=(label,))


def test_labels_override_the_study_defaults_which_override_the_strategys():
    config = StudyConfig(
        strategies=("paper-mixed", "ucb", "paper-mixed:preset=paper,engine=exact", "random"),
        preset="fitted",
        engine="fast",
        likelihood="gaussian",
    )
    assert config.learner_for("paper-mixed") == LearnerConfig(preset="fitted")
    assert config.learner_for("paper-mixed:preset=paper,engine=exact") == LearnerConfig(
        preset="paper", engine="exact"
    )
    assert config.learner_for("random") is None
    assert StudyConfig(strategies=("paper-mixed",)).learner_for("paper-mixed").preset == "paper"
    strategy = config.strategy_for("paper-mixed:preset=paper,engine=exact")
    assert strategy.learner == LearnerConfig(preset="paper", engine="exact")
    assert StudyConfig(strategies=("ucb:beta=srinivas",)).strategy_for(
        "ucb:beta=srinivas"
    ).beta == ("srinivas")


def test_existing_labels_keep_their_folders_and_hash():
    """Studies on disk are resumed: the folder of each label and the manifest hash must not move."""
    config = StudyConfig(
        strategies=(
            "paper-mixed",
            "paper-mixed:likelihood=bernoulli",
            "ucb:preset=paper",
            "random",
        ),
        n_replicates=300,
        n_days=60,
    )
    assert config.hash() == "afeb9a153e6fd1b7"  # the hash of this study before the registry
    assert StudyConfig(preset="fitted", engine="exact").hash() == "6a64e9f1bbab8b05"
    assert [Unit(s, 0, 150).filename.split("/")[0] for s in config.strategies] == [
        "paper-mixed",
        "paper-mixed__likelihood-bernoulli",
        "ucb__preset-paper",
        "random",
    ]


def test_labels_sharing_a_folder_are_refused():
    with pytest.raises(ConfigError, match="two labels share a folder name"):
        StudyConfig(strategies=("ucb:n_grid=11", "ucb__n_grid-11"))


def test_default_block_size_depends_on_the_engine():
    config = StudyConfig(
        strategies=("paper-mixed", "ucb:engine=exact", "random"), n_replicates=400, n_days=2
    )
    assert config.block_size_for("paper-mixed") == FAST_BLOCK_SIZE == 150
    assert config.block_size_for("random") == FAST_BLOCK_SIZE
    assert config.block_size_for("ucb:engine=exact") == EXACT_BLOCK_SIZE == 10
    units = plan_units(config)
    sizes = {label: [u.stop - u.start for u in units if u.strategy == label] for label in
             config.strategies}  # fmt: skip
    assert sizes["paper-mixed"] == [150, 150, 100]
    assert sizes["ucb:engine=exact"] == [10] * 40
    fixed = StudyConfig(strategies=("paper-mixed",), n_replicates=5, block_size=2)
    assert [u.stop - u.start for u in plan_units(fixed)] == [2, 2, 1]


def test_a_study_in_a_world_given_in_code_writes_it_runs_and_resumes(tmp_path, other_scenario):
    from engage.runs.study import run_world_study

    config = StudyConfig(strategies=("random",), n_replicates=2, n_days=1)
    world_file = tmp_path / "worlds" / "other.toml"
    log = run_world_study(config, other_scenario, world_file, tmp_path / "study")
    assert set(log["position"]) <= {1, 2, 3, 4} and log["time_h"].min() >= 6.0
    assert load_manifest(tmp_path / "study").config["scenario"] == str(world_file)
    again = run_world_study(config, other_scenario, world_file, tmp_path / "study")
    pd.testing.assert_frame_equal(log, again)
    assert load_manifest(tmp_path / "study").runs[-1]["units_run"] == 0
