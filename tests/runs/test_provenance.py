"""What produced a result: the versions, the lock file they were installed from, the revision."""

from __future__ import annotations

import re
from importlib import metadata
from pathlib import Path

from engage.runs.provenance import (
    LOCK_FILE,
    PACKAGES,
    engage_version,
    lock_status,
    locked_versions,
    run_provenance,
)

ROOT = Path(__file__).resolve().parents[2]


def test_the_repository_has_a_lock_file_of_exact_versions_that_make_install_uses():
    lock = ROOT / LOCK_FILE
    pins = locked_versions(lock.read_text())
    assert len(pins) > 100 and pins["torch"].startswith("2.13.0")
    for name in ("numpy", "scipy", "pandas", "botorch", "gpytorch", "ruff", "mypy", "pytest"):
        assert name in pins, name
    lines = [line.strip() for line in lock.read_text().splitlines()]
    requirements = [line for line in lines if line and not line.startswith("#")]
    assert all("==" in line for line in requirements)  # pins only, no ranges
    makefile = (ROOT / "Makefile").read_text()
    assert f"pip install --quiet -r {LOCK_FILE}" in makefile
    assert "pip install --quiet --no-deps -e ." in makefile


def test_this_environment_is_installed_as_locked():
    """``make install`` installs the lock; this suite runs in what it installed."""
    status = lock_status(ROOT / LOCK_FILE)
    assert status.endswith("all installed as locked"), status


def test_a_drift_from_the_lock_is_named(tmp_path):
    numpy = metadata.version("numpy")
    lock = tmp_path / "requirements.lock"
    lock.write_text(f"numpy=={numpy}\nscipy==0.0.1\n    # via engage\nno-such-package==1.0\n")
    status = lock_status(lock)
    assert re.fullmatch(r"requirements\.lock sha256 [0-9a-f]{12}: 3 packages, 2 differ .*", status)
    assert "scipy " in status and "(locked 0.0.1)" in status
    assert "no-such-package not installed (locked 1.0)" in status
    assert lock_status(tmp_path / "missing.lock") == "no lock file (missing.lock not found)"


def test_locked_versions_reads_pins_with_extras_markers_and_local_builds():
    text = "Jinja2==3.1.6\ntorch==2.13.0+cpu ; sys_platform == 'linux'\ndask[distributed]==2024.1\n"
    assert locked_versions(text) == {
        "jinja2": "3.1.6",
        "torch": "2.13.0+cpu",
        "dask": "2024.1",
    }


def test_run_provenance_records_packages_the_lock_and_the_revision():
    info = run_provenance()
    assert set(PACKAGES) <= set(info) and {"python", "lock file", "git revision"} <= set(info)
    assert info["engage"] == engage_version()
    assert info["lock file"].startswith(LOCK_FILE)
