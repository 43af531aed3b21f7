"""Unit files checked against the manifest: every kind of damage is named, refused on load,
recomputed on resume, and listed by ``engage study verify``."""

import json
import re
import shutil
from pathlib import Path

import pandas as pd
import pytest
from engage_cli import run_cli

from engage.runs.manifest import (
    MANIFEST_VERSION,
    UnitName,
    check_units,
    read_manifest,
    strategy_folder,
)
from engage.runs.study import StudyConfig, load_study, run_study, verify_study
from engage.system.errors import StudyIntegrityError, StudyIntegrityWarning

CONFIG = StudyConfig(strategies=("random", "oracle"), n_replicates=4, n_days=2, block_size=2)
UNIT = "random/replicates-00002-00004.parquet"


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    folder = tmp_path_factory.mktemp("clean") / "study"
    run_study(CONFIG, folder, progress=False)
    return folder


@pytest.fixture
def study(clean, tmp_path):
    folder = tmp_path / "study"
    shutil.copytree(clean, folder)
    return folder


def _truncate(path):
    path.write_bytes(path.read_bytes()[:-100])


def _flip_a_byte(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))


def _delete(path):
    path.unlink()


def _copy_in(path):
    """A unit that is not in the manifest: copied in under another block's name."""
    shutil.copy(path, path.with_name("replicates-00004-00006.parquet"))


DAMAGE = {
    "truncated": (_truncate, UNIT, r"truncated: \d+ bytes, the manifest records \d+"),
    "flipped byte": (
        _flip_a_byte,
        UNIT,
        r"altered: its SHA-256 differs from the manifest's \(same size\)",
    ),
    "missing": (_delete, UNIT, "missing: recorded in the manifest, not on disk"),
    "unrecorded": (_copy_in, "random/replicates-00004-00006.parquet", "not in the manifest"),
}


def test_the_manifest_records_every_unit_with_its_size_and_checksum(clean):
    raw = json.loads((clean / "manifest.json").read_text())
    assert raw["format"] == "engage-study"
    assert raw["manifest_version"] == MANIFEST_VERSION
    manifest = read_manifest(clean)
    assert manifest.to_json() == raw  # the typed manifest writes back what it read
    files = sorted(p.relative_to(clean / "trials").as_posix() for p in clean.rglob("*.parquet"))
    assert sorted(manifest.units) == files
    for name, record in manifest.units.items():
        assert record.size == (clean / "trials" / name).stat().st_size
        assert len(record.sha256) == 64
    assert verify_study(clean).ok


def test_unit_names_parse_back_and_reject_other_files():
    name = UnitName("ucb__beta-2", 150, 300)
    assert str(name) == "ucb__beta-2/replicates-00150-00300.parquet"
    assert UnitName.parse(str(name)) == name and UnitName.parse(Path("x") / str(name)) == name
    assert name.replicates == range(150, 300)
    for other in (
        "ucb/.replicates-00000-00002.parquet.tmp",
        "replicates-00000-00002.parquet",
        "ucb/replicates-a-b.parquet",
        "ucb/manifest.json",
    ):
        assert UnitName.parse(other) is None
    assert strategy_folder("ucb:beta=2,delta=0.1") == "ucb__beta-2_delta-0.1"


def test_a_version_1_manifest_reads_with_nothing_recorded(tmp_path):
    (tmp_path / "manifest.json").write_text(json.dumps({"config": {"strategies": ["random"]}}))
    manifest = read_manifest(tmp_path)
    assert manifest.strategies == ["random"] and manifest.units == {} and not manifest.complete


@pytest.mark.parametrize("kind", list(DAMAGE))
def test_load_refuses_a_damaged_unit_naming_it(study, kind):
    damage, name, reason = DAMAGE[kind]
    damage(study / "trials" / UNIT)
    with pytest.raises(StudyIntegrityError, match=rf"trials/{name}: {reason}"):
        load_study(study)
    load_study(study, strategies=["oracle"])  # the undamaged strategy still loads
    report = verify_study(study)
    assert not report.ok
    assert [f"trials/{p.name}" for p in report.problems] == [f"trials/{name}"]


@pytest.mark.parametrize("kind", list(DAMAGE))
def test_resume_recomputes_only_the_damaged_unit(study, clean, kind):
    damage, name, reason = DAMAGE[kind]
    damage(study / "trials" / UNIT)
    with pytest.warns(StudyIntegrityWarning, match=rf"trials/{name}: {reason}; recomputing it"):
        result = run_study(CONFIG, study, progress=False)
    assert len(result.recomputed) == 1 and name in result.recomputed[0]
    # a missing or damaged unit is rerun; an unrecorded one is removed (its replicates are
    # beyond the study's 4)
    assert result.units_run == (0 if kind == "unrecorded" else 1)
    assert verify_study(study).ok
    pd.testing.assert_frame_equal(load_study(study), load_study(clean))
    assert (study / "trials" / UNIT).read_bytes() == (clean / "trials" / UNIT).read_bytes()


def test_a_study_written_before_checksums_is_recomputed_not_trusted(study, clean):
    manifest = json.loads((study / "manifest.json").read_text())
    for key in ("units", "format", "manifest_version"):
        del manifest[key]
    (study / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(StudyIntegrityError, match="4 unit file.*not in the manifest"):
        load_study(study)
    with pytest.warns(StudyIntegrityWarning, match="not in the manifest; recomputing it"):
        result = run_study(CONFIG, study, progress=False)
    assert result.units_run == 4
    pd.testing.assert_frame_equal(load_study(study), load_study(clean))


def test_check_units_restricted_to_some_strategies(study):
    _flip_a_byte(study / "trials" / UNIT)
    good, problems = check_units(study, read_manifest(study), ["oracle"])
    assert problems == [] and sorted(good) == [
        "oracle/replicates-00000-00002.parquet",
        "oracle/replicates-00002-00004.parquet",
    ]


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (lambda text: text[: len(text) // 2], r"damaged, not valid JSON \(.*: line \d+ column \d+"),
        (lambda text: "[1, 2]", "not an engage study manifest"),
        (
            lambda text: text.replace('"manifest_version": 2', '"manifest_version": 99'),
            "written by a newer engage",
        ),
        (lambda text: text.replace('"sha256": "', '"sha": "', 1), "damaged units table"),
    ],
)
def test_a_damaged_manifest_is_refused_everywhere_in_one_line(study, content, match):
    path = study / "manifest.json"
    path.write_text(content(path.read_text()))
    before = sorted((p, p.read_bytes()) for p in study.rglob("*") if p.is_file())
    for call in (lambda: load_study(study), lambda: run_study(CONFIG, study, progress=False)):
        with pytest.raises(StudyIntegrityError, match=match):
            call()
    for args in (("summary", study), ("study", "--strategy", "random", "--out", study)):
        result = run_cli(*args, "--quiet" if args[0] == "study" else "--json")
        assert result.returncode == 2
        assert result.stderr.count("\n") == 1 and re.search(match, result.stderr)
    assert sorted((p, p.read_bytes()) for p in study.rglob("*") if p.is_file()) == before


def test_verify_command_exit_status_and_json(study):
    result = run_cli("study", "verify", study)
    assert result.returncode == 0
    assert "random: 2 unit(s) ok, 0 damaged; replicates done 4 of 4 (complete)" in result.stdout
    _truncate(study / "trials" / UNIT)
    result = run_cli("study", "verify", study, "--json")
    assert result.returncode == 1
    report = json.loads(result.stdout)
    assert report["ok"] is False and report["units_ok"] == 3
    assert report["problems"][0]["file"] == f"trials/{UNIT}"
    assert report["problems"][0]["reason"].startswith("truncated: ")
    assert report["replicates_done"] == {"random": 2, "oracle": 4}
    text = run_cli("study", "verify", study, in_process=False)
    assert text.returncode == 1
    assert f"trials/{UNIT}: truncated" in text.stdout
    assert "run the study again (the same command) to recompute them" in text.stdout


def test_verify_reports_a_damaged_manifest_and_partial_files(study):
    (study / "trials" / "random" / ".replicates-00000-00002.parquet.x.tmp").write_bytes(b"part")
    report = verify_study(study)
    assert report.ok and report.temporaries == [
        "trials/random/.replicates-00000-00002.parquet.x.tmp"
    ]
    (study / "manifest.json").write_text("{")
    result = run_cli("study", "verify", study)
    assert result.returncode == 1 and "damaged, not valid JSON" in result.stderr


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("study", "verify"), "study verify: give the study folder"),
        (("study", "verify", "{d}", "--strategy", "random"), "--strategy not allowed"),
        (("study", "verify", "{d}/nothing"), "not a study folder"),
        (("study", "{d}"), "invalid choice: "),  # a folder where verify would go
    ],
)
def test_verify_usage_errors_exit_2(study, args, match):
    result = run_cli(*(str(a).format(d=study) for a in args))
    assert result.returncode == 2 and match in result.stderr
