import json
from pathlib import Path

import pytest
from engage_cli import run_cli

from engage.analysis.summary import SUMMARY_KEYS

FIELDS = (
    "day1",
    "day20",
    "day60",
    "ratio_to_random_day20",
    "time_constant_days",
    "time_constant_approaches",
    "approaches_per_day",
    "cumulative_regret",
)


#: The study of this module: two strategies, 4 robots, 21 days.
STUDY = ("study", "--strategy", "paper-mixed", "--strategy", "random", "--replicates", "4",
         "--days", "21")  # fmt: skip


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    folder = tmp_path_factory.mktemp("study") / "s"
    result = run_cli(*STUDY, "--out", str(folder), "--workers", "1", "--quiet")
    assert result.returncode == 0, result.stderr
    return folder


def test_summary_json_has_the_fields_with_intervals(study):
    result = run_cli("summary", str(study), "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert set(summary) == {"paper-mixed", "random"}
    row = summary["paper-mixed"]
    assert set(SUMMARY_KEYS) <= set(row)
    for key in FIELDS:
        assert key in row
        if key not in ("day60",):
            assert f"{key}_ci_low" in row and f"{key}_ci_high" in row
    assert row["day60"] is None  # a 21-day study has no day 60 (NaN -> null)
    assert row["ratio_reference"] == "simulated random"
    assert row["day20"] > 0 and row["approaches_per_day"] > 50


def test_summary_text(study):
    result = run_cli("summary", str(study))
    assert result.returncode == 0 and "paper-mixed:" in result.stdout and "day1" in result.stdout


def test_rerun_resumes_and_other_config_is_refused(study):
    again = run_cli(*STUDY, "--out", str(study), "--workers", "1")
    assert again.returncode == 0 and "0 units run" in again.stdout
    other = run_cli(
        "study",
        "--strategy",
        "random",
        "--replicates",
        "4",
        "--days",
        "5",
        "--out",
        str(study),
        "--quiet",
    )
    assert other.returncode == 2 and "different study" in other.stderr
    assert len(other.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--strategy", "nope"], "valid strategies"),
        (["--strategy", "random", "--replicates", "0"], "--replicates"),
        (["--strategy", "random", "--workers", "0"], "--workers"),
        (["--strategy", "random:preset=paper"], "baseline"),
    ],
)
def test_bad_study_values(tmp_path, args, match):
    out = tmp_path / "s"
    result = run_cli("study", *args, "--out", str(out), "--quiet")
    assert result.returncode == 2 and match in result.stderr
    assert not out.exists()


def test_summary_of_a_non_study(tmp_path):
    result = run_cli("summary", str(tmp_path))
    assert result.returncode == 2 and "not a study folder" in result.stderr


def _listing(folder):
    return sorted((p.relative_to(folder), p.read_bytes()) for p in folder.rglob("*") if p.is_file())


def test_study_out_an_existing_file_is_refused_and_left_alone(tmp_path):
    """Issue 14: a FileExistsError traceback."""
    notes = tmp_path / "notes"
    notes.write_text("my notes\n")
    result = run_cli("study", "--strategy", "random", "--out", notes, "--quiet")
    assert result.returncode == 2
    assert (
        result.stderr == f"engage: error: --out '{notes}': is a file, not a folder; give a folder\n"
    )
    assert notes.read_text() == "my notes\n" and _listing(tmp_path) == [
        (Path("notes"), b"my notes\n")
    ]


def test_study_out_empty_is_refused_and_writes_nothing(tmp_path, monkeypatch):
    """Issue 14: `--out ''` (an unset variable) exited 0 and wrote into the current folder."""
    monkeypatch.chdir(tmp_path)
    result = run_cli(
        "study", "--strategy", "random", "--replicates", "1", "--days", "1", "--out", ""
    )
    assert result.returncode == 2
    assert result.stderr == (
        "engage: error: --out '': empty (an unset variable?); give a folder name\n"
    )
    assert list(tmp_path.iterdir()) == []


def test_study_with_a_bad_scheduler_writes_nothing(tmp_path):
    """Issue 14: a ValueError traceback after the --out folder and its manifest were written."""
    out = tmp_path / "s"
    result = run_cli("study", "--strategy", "random", "--scheduler", "nonsense", "--out", out)
    assert result.returncode == 2
    assert result.stderr.startswith("engage: error: scheduler 'nonsense': cannot connect")
    assert result.stderr.count("\n") == 1 and "tcp://" in result.stderr
    assert not out.exists()


def test_summary_of_a_truncated_manifest_is_one_line(study, tmp_path):
    """Issue 14: a JSONDecodeError traceback (engage study on the same folder was clean)."""
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(study, copy)
    manifest = copy / "manifest.json"
    manifest.write_bytes(manifest.read_bytes()[:200])
    before = _listing(copy)
    for args in (("summary", copy), ("summary", copy, "--json")):
        result = run_cli(*args)
        assert result.returncode == 2 and result.stdout == ""
        assert result.stderr.startswith(f"engage: error: {manifest}: damaged, not valid JSON")
        assert result.stderr.count("\n") == 1
    assert _listing(copy) == before


def test_summary_of_a_study_with_a_damaged_unit_names_it(study, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(study, copy)
    unit = sorted((copy / "trials" / "random").glob("*.parquet"))[0]
    unit.write_bytes(unit.read_bytes()[:-10])
    result = run_cli("summary", copy)
    assert result.returncode == 2 and result.stderr.count("\n") == 1
    assert f"trials/random/{unit.name}: truncated: " in result.stderr
    assert f"engage study verify {copy}" in result.stderr
