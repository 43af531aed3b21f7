import os

# One thread per process, before NumPy/torch load their thread pools (torch's OpenMP and
# OpenBLAS fighting over 2 cores made fits ~10x slower: docs/performance.md).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MPLBACKEND", "Agg")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)

#: Modules started first whatever their names, besides those with a test marked ``slow``: the
#: notebooks in smoke mode (17-45 s each).
LONG_MODULES = ("tests/test_notebooks.py",)


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(config, items):
    """Run the modules holding the longest tests first, each module's tests kept together.

    In collection (alphabetical) order the longest tests -- notebooks, memory, studies under
    signals -- come last, and the two xdist workers ended the suite one long test at a time. A
    stable sort on the module keeps its tests in order and its module-scoped fixtures set up once.
    """
    long = {item.nodeid.split("::")[0] for item in items if item.get_closest_marker("slow")}
    long.update(LONG_MODULES)
    items.sort(key=lambda item: item.nodeid.split("::")[0] not in long)


#: Debian's chromium, which the browser tests drive (make install adds it, as root).
CHROMIUM = Path("/usr/bin/chromium")


@pytest.fixture()
def chromium():
    """Headless Debian Chromium through Playwright; skips when either is missing."""
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} is missing: install Debian's chromium package (make install does)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=str(CHROMIUM),
            headless=True,
            args=["--no-sandbox", "--disable-background-networking"],
        )
        try:
            yield browser
        finally:
            browser.close()


@pytest.fixture(scope="session")
def paper_world():
    from engage.scenario_file import load_scenario

    return load_scenario("paper")


@pytest.fixture(scope="session")
def other_scenario():
    """``tests/other_world.py``'s world as a :class:`~engage.scenario.Scenario`."""
    from other_world import OTHER_WORLD_TOML

    from engage.scenario_file import scenario_from_text

    return scenario_from_text(OTHER_WORLD_TOML, "other.toml")


@pytest.fixture()
def reports_tmp(tmp_path, monkeypatch):
    """Send every report output of a test to a temporary folder."""
    monkeypatch.setenv("ENGAGE_REPORTS_DIR", str(tmp_path / "reports"))
    return tmp_path / "reports"
