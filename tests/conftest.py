import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def paper_world():
    from engage.scenario_file import load_scenario

    return load_scenario("paper")


@pytest.fixture()
def reports_tmp(tmp_path, monkeypatch):
    """Send every report output of a test to a temporary folder."""
    monkeypatch.setenv("ENGAGE_REPORTS_DIR", str(tmp_path / "reports"))
    return tmp_path / "reports"
