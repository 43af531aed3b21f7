import hashlib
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
LONG_MODULES = ("tests/report/test_notebooks.py",)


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
    from engage.world.scenario_file import load_scenario

    return load_scenario("paper")


@pytest.fixture(scope="session")
def other_scenario():
    """``tests/other_world.py``'s world as a :class:`~engage.world.scenario.Scenario`."""
    from other_world import OTHER_WORLD_TOML

    from engage.world.scenario_file import scenario_from_text

    return scenario_from_text(OTHER_WORLD_TOML, "other.toml")


@pytest.fixture()
def reports_tmp(tmp_path, monkeypatch):
    """Send every report output of a test to a temporary folder."""
    monkeypatch.setenv("ENGAGE_REPORTS_DIR", str(tmp_path / "reports"))
    return tmp_path / "reports"


# -- shared logs of the off-policy evaluation tests (small, simulated once per session) ----------


@pytest.fixture(scope="session")
def mixed_log(paper_world):
    """Four days of the paper's mixed policy, three robots, in the paper's world."""
    from engage.runs.simulation import SimulationConfig, simulate
    from engage.strategies import strategy_from_label

    config = SimulationConfig(n_days=4, n_replicates=3, seed=11)
    return simulate(paper_world, strategy_from_label("paper-mixed"), config)


@pytest.fixture(scope="session")
def random_log(paper_world):
    """Four days of the random baseline, two robots."""
    from engage.runs.simulation import SimulationConfig, simulate
    from engage.strategies import RandomStrategy

    return simulate(paper_world, RandomStrategy(), SimulationConfig(n_days=4, n_replicates=2))


@pytest.fixture(scope="session")
def other_mixed_log(other_scenario):
    """Four days of decaying-mixed in the four-position world of tests/other_world.py."""
    from engage.runs.simulation import SimulationConfig, simulate
    from engage.strategies import strategy_from_label

    config = SimulationConfig(n_days=4, n_replicates=2, seed=3)
    return simulate(other_scenario, strategy_from_label("decaying-mixed:n_half=100"), config)


# -- a scenario file of the second world, and a digest of a folder (the robot and CLI tests) -----


def _digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture
def other_world(tmp_path: Path) -> Path:
    """A scenario file of tests/other_world.py's world."""
    from other_world import OTHER_WORLD_TOML

    path = tmp_path / "other.toml"
    path.write_text(OTHER_WORLD_TOML)
    return path


@pytest.fixture
def digest():
    """``digest(folder)``: SHA-256 of every file under it, by relative path (nothing changed?)."""
    return _digest
