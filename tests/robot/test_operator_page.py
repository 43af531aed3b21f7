"""The operator page in a real browser: headless Chromium (Debian's package), Playwright."""

from __future__ import annotations

import shutil
import signal
from pathlib import Path
from urllib.parse import urlsplit

import pytest
from robot_server import Server, free_port

from engage.robot import Learner
from engage.robot.client import RobotClient
from engage.robot.people import SimulatedPeople
from engage.world.scenario_file import load_scenario

CHROMIUM = Path("/usr/bin/chromium")
SCREENSHOT = Path("/tmp/operator-page.png")

pytestmark = pytest.mark.skipif(
    not CHROMIUM.exists(),
    reason=f"{CHROMIUM} is missing: install Debian's chromium package (make install does, as root)",
)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """A paper-mixed robot after one simulated day, with two approaches pending on day 2."""
    root = tmp_path_factory.mktemp("page")
    with Learner.create(root / "robot", "paper-mixed", seed=8) as robot:
        SimulatedPeople(load_scenario("paper"), seed=8).run(robot, range(1, 2))
        robot.position(day=2, time_h=5.5)
        robot.outcome(robot.approach(day=2, time_h=5.6)["decision_id"], True)
        robot.approach(day=2, time_h=5.75)
        robot.approach(day=2, time_h=5.8, position=1)
    served = Server(root / "robot", free_port(), root / "server.log")
    served.wait_healthy()
    yield served
    assert served.stop(signal.SIGINT) == 0  # Ctrl-C: a clean stop too
    assert "stopped (SIGINT)" in served.stderr() and "Traceback" not in served.stderr()


def test_the_page_shows_what_the_robot_learned_and_follows_outcomes(server, tmp_path, chromium):
    sync_api = pytest.importorskip("playwright.sync_api")
    requests, problems = [], []
    page = chromium.new_page(viewport={"width": 1280, "height": 800})
    page.on("request", lambda r: requests.append(r.url))
    page.on("console", lambda m: m.type == "error" and problems.append(m.text))
    page.on("pageerror", lambda err: problems.append(str(err)))
    page.goto(server.url + "/")
    page.wait_for_selector("svg.surface-chart >> nth=2")

    assert page.locator("h1").inner_text() == "engage · robot operator"
    assert page.locator("svg.surface-chart").count() == 3  # one chart per position
    for k in (1, 2, 3):
        chart = page.locator(f"svg.surface-chart[data-position='{k}']")
        assert f"position {k}" in chart.get_attribute("aria-label")
        assert chart.locator("polygon.band").count() == 1
        assert chart.locator("polyline.mean").count() == 1
    assert page.locator("#surfaces-title").inner_text() == ("Success surfaces at 5.80 h (day 2)")
    policy = page.locator("#policy-svg")
    assert policy.get_attribute("role") == "img"
    assert policy.locator("circle.policy-point").count() == 49
    assert "Last position decision: pos-" in page.locator("#policy-note").inner_text()
    assert page.locator("#today tbody tr").count() == 3
    assert page.locator("#today thead th").count() == 7
    assert page.locator("#today-title").inner_text() == "Today (day 2)"
    total = page.locator("td[data-total='successes']")
    pending = page.locator("td[data-total='pending']")
    assert (total.inner_text(), pending.inner_text()) == ("1", "2")
    assert page.locator("dd[data-fact='strategy']").inner_text() == "paper-mixed"
    page.wait_for_selector("#arrivals-svg")
    arrivals = page.locator("#arrivals-svg")
    assert "arrival rate per hour" in arrivals.get_attribute("aria-label")
    assert arrivals.locator("polygon.band").count() == 1
    assert arrivals.locator("#arrivals-rate").count() == 1
    assert "people seen" in page.locator("#arrivals-note").inner_text()
    width = page.evaluate("() => document.documentElement.scrollWidth")
    assert width <= 1280  # readable at 1280 x 800: nothing runs off to the side

    with RobotClient(server.url) as robot:
        waiting = robot.status()["pending"]
        robot.outcome(waiting[0], True)
    # the page polls every 2 s and redraws when the events changed
    sync_api.expect(total).to_have_text("2", timeout=6000)
    assert pending.inner_text() == "1"
    page.screenshot(path=str(tmp_path / "operator-page.png"), full_page=True)
    shutil.copyfile(tmp_path / "operator-page.png", SCREENSHOT)
    assert problems == []
    ours = urlsplit(server.url).netloc
    assert requests and all(urlsplit(url).netloc == ours for url in requests), requests
    assert any(url.endswith("/surface") for url in requests)
    assert any(url.endswith("/arrivals") for url in requests)
