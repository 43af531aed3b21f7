"""Sites: scenario files without the ground truth, and everything that refuses them.

A site names its positions, its opening hours (local clock hours within ``[0, 24]``), its
approach distances and its IANA time zone; it has no ``[arrivals]`` and no position's ``bumps``
or ``grid``. A robot can start from it (``engage robot init``); a simulation, a study, the exact
baselines, simulated people and the oracle need the truth and refuse it in one line.
"""

from __future__ import annotations

import hashlib
import json
import textwrap
from dataclasses import replace
from datetime import date
from pathlib import Path

import pytest
import tomllib

from engage.cli.main import main
from engage.robot.core import RobotCore
from engage.robot.learner import Learner
from engage.robot.people import SimulatedPeople
from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies import RandomStrategy
from engage.strategies.registry import strategy_from_label
from engage.system.errors import ConfigError
from engage.world import baselines
from engage.world.scenario import Scenario, Site
from engage.world.scenario_file import (
    is_site,
    load_place,
    load_scenario,
    parse_place,
    parse_scenario,
    place_from_text,
    save_scenario,
    scenario_from_text,
    scenario_to_toml,
)

SITE_TOML = textwrap.dedent(
    """\
    name = "my-mall"
    description = "A real mall: two waiting positions"
    timezone = "Europe/London"

    [domain]
    time_h = [10.0, 22.0]
    distance_m = [0.5, 4.0]

    [[positions]]
    name = "entrance"

    [[positions]]
    name = "food court"
    """
)

SITE = Site(
    "my-mall",
    "A real mall: two waiting positions",
    (10.0, 22.0),
    (0.5, 4.0),
    ("entrance", "food court"),
    "Europe/London",
)


def _site_text(
    time_h: str = "[10.0, 22.0]", timezone: str | None = "Europe/London", extra: str = ""
) -> str:
    """A site file, with the opening hours, time zone and extra position lines given."""
    zone = f'timezone = "{timezone}"\n' if timezone is not None else ""
    return (
        f'name = "my-mall"\n{zone}\n[domain]\ntime_h = {time_h}\ndistance_m = [0.5, 4.0]\n\n'
        f'[[positions]]\nname = "entrance"\n{extra}'
    )


def _fingerprint(folder: Path) -> dict[str, str]:
    """SHA-256 of every file under ``folder``."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _one_line(err: BaseException | str) -> str:
    text = str(err)
    assert "\n" not in text, text
    return text


def _engage(capsys, *args) -> tuple[int, str, str]:
    """``engage ARGS`` in this process: exit status, standard output, standard error."""
    capsys.readouterr()
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def _refused(capsys, tmp_path: Path, *args, match: list[str]) -> str:
    """``engage ARGS`` must exit 2 with one error line holding ``match``; nothing is written."""
    before = _fingerprint(tmp_path)
    code, out, err = _engage(capsys, *args)
    assert code == 2, (out, err)
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("engage: error: "), err
    for word in match:
        assert word in lines[0], lines[0]
    assert _fingerprint(tmp_path) == before
    return lines[0]


@pytest.fixture()
def site_file(tmp_path: Path) -> Path:
    path = tmp_path / "site.toml"
    path.write_text(SITE_TOML)
    return path


# -- parsing -------------------------------------------------------------------------------------
def test_a_file_without_truth_is_a_site(site_file):
    """A file with positions by name, no arrivals and no bumps or grids reads as a Site."""
    place = load_place(site_file)
    assert isinstance(place, Site) and not isinstance(place, Scenario)
    assert place == SITE
    assert place.positions == ("entrance", "food court") and place.n_positions == 2
    assert place.has_truth is False and place.zone.key == "Europe/London"
    assert place.day_length_h == 12.0 and place.distance_range_m == 3.5
    assert is_site(tomllib.loads(SITE_TOML)) is True


def test_a_world_file_is_not_a_site():
    """The paper world has its truth: load_place gives a Scenario and is_site says no."""
    paper_text = scenario_to_toml(load_scenario("paper"))
    assert is_site(tomllib.loads(paper_text)) is False
    place = place_from_text(paper_text)
    assert isinstance(place, Scenario) and place.has_truth and place == load_scenario("paper")


def test_a_site_defaults_to_utc():
    """Without a timezone key a site's clock hours are UTC."""
    site = place_from_text(_site_text(timezone=None))
    assert isinstance(site, Site) and site.timezone == "UTC" and site.zone.key == "UTC"


def test_a_site_position_takes_only_a_name():
    """A site's position has a name and nothing else: another key is named and refused."""
    with pytest.raises(ConfigError) as err:
        place_from_text(_site_text(extra="colour = 'red'\n"), "site.toml")
    message = _one_line(err.value)
    assert message.startswith("site.toml: positions[0].colour = 'red'")
    assert "unknown key" in message and "['name']" in message


def test_a_site_position_name_must_be_a_string():
    """A position's name that is not a string is refused, naming the field."""
    text = _site_text().replace('name = "entrance"', "name = 3")
    with pytest.raises(ConfigError, match=r"positions\[0\]\.name = 3: a string"):
        place_from_text(text, "site.toml")


def test_a_site_needs_positions():
    """A site with an empty positions list is refused, saying what it takes."""
    text = 'name = "x"\npositions = []\n[domain]\ntime_h = [10.0, 22.0]\ndistance_m = [0.5, 4.0]\n'
    with pytest.raises(ConfigError) as err:
        place_from_text(text, "site.toml")
    assert _one_line(err.value) == "site.toml: positions = []: at least one [[positions]] table"


@pytest.mark.parametrize("hours", ["[-1.0, 10.0]", "[10.0, 25.0]", "[0.0, 24.5]", "[-0.5, 24.0]"])
def test_opening_hours_outside_a_clock_day_are_refused(hours):
    """A site's hours must lie within [0, 24]: the field and the rule are named."""
    with pytest.raises(ConfigError) as err:
        place_from_text(_site_text(time_h=hours), "site.toml")
    message = _one_line(err.value)
    assert message.startswith("site.toml: domain.time_h = ")
    assert "opening hours" in message and "within [0, 24]" in message


@pytest.mark.parametrize("hours", ["[0.0, 24.0]", "[0.0, 1.0]", "[23.5, 24.0]"])
def test_opening_hours_within_a_clock_day_are_accepted(hours):
    """The ends 0 and 24 themselves are within a clock day."""
    site = place_from_text(_site_text(time_h=hours))
    assert isinstance(site, Site) and site.time_bounds_h == tuple(json.loads(hours))


def test_a_world_may_have_hours_beyond_a_clock_day():
    """Only a site's hours are clock hours: a world's time domain may exceed 24 h."""
    text = scenario_to_toml(load_scenario("paper")).replace(
        "time_h = [0.0, 12.0]", "time_h = [0.0, 30.0]", 1
    )
    text = text.replace(
        "knots_h = [0.0, 2.0, 3.5, 5.0, 7.0, 8.5, 10.0, 12.0]",
        "knots_h = [0.0, 2.0, 3.5, 5.0, 7.0, 8.5, 10.0, 30.0]",
    )
    world = place_from_text(text)
    assert isinstance(world, Scenario) and world.time_bounds_h == (0.0, 30.0)


@pytest.mark.parametrize(
    ("zone", "hint"),
    [("Europe/Londn", "did you mean 'Europe/London'?"), ("Asia/Kolkatta", "'Asia/Kolkata'")],
)
def test_an_unknown_timezone_is_refused_with_a_hint(zone, hint):
    """An unknown IANA zone is named, with the closest known one."""
    with pytest.raises(ConfigError) as err:
        place_from_text(_site_text(timezone=zone), "site.toml")
    message = _one_line(err.value)
    assert message.startswith(f"site.toml: timezone = '{zone}'")
    assert "an IANA time zone" in message and hint in message


def test_a_timezone_far_from_any_is_refused_without_a_hint():
    """Nothing close: no did-you-mean."""
    with pytest.raises(ConfigError) as err:
        place_from_text(_site_text(timezone="qqqqqqqqqqqqqqq"), "site.toml")
    message = _one_line(err.value)
    assert "timezone = 'qqqqqqqqqqqqqqq'" in message and "did you mean" not in message


def test_a_world_with_an_unknown_timezone_is_refused_too():
    """The time zone is checked for worlds as for sites."""
    text = 'timezone = "Europe/Pariss"\n' + scenario_to_toml(load_scenario("paper"))
    with pytest.raises(ConfigError) as err:
        scenario_from_text(text, "world.toml")
    assert "timezone = 'Europe/Pariss'" in _one_line(err.value)
    assert "'Europe/Paris'" in str(err.value)


def test_a_timezone_that_is_not_a_string_is_refused():
    """``timezone = 1`` is refused naming the field."""
    text = "timezone = 1\n" + _site_text(timezone=None)
    with pytest.raises(ConfigError, match="timezone = 1: a string"):
        place_from_text(text, "site.toml")


def test_arrivals_without_any_position_truth_names_the_position():
    """Partial truth (arrivals, no bumps or grid) is read as a world: the position is named."""
    text = _site_text() + textwrap.dedent(
        """
        [arrivals]
        knots_h = [10.0, 22.0]
        rates = [0.1, 0.1]
        """
    )
    with pytest.raises(ConfigError) as err:
        place_from_text(text, "partial.toml")
    message = _one_line(err.value)
    assert message.startswith("partial.toml: positions[0] = ")
    assert "exactly one of 'bumps'" in message and "'grid'" in message


def test_bumps_without_arrivals_name_the_arrivals():
    """Partial truth (one position's bumps, no arrivals) is refused naming [arrivals]."""
    text = _site_text() + textwrap.dedent(
        """
        [[positions.bumps]]
        peak = 0.5
        time_h = 12.0
        distance_m = 1.0
        time_width_h = 1.0
        distance_width_m = 1.0

        [[positions]]
        name = "food court"
        """
    )
    with pytest.raises(ConfigError) as err:
        place_from_text(text, "partial.toml")
    assert _one_line(err.value) == "partial.toml: arrivals is missing (required)"


def test_a_site_read_as_a_world_says_why_not(site_file):
    """load_scenario and parse_scenario refuse a site in one line naming what it lacks."""
    with pytest.raises(ConfigError) as err:
        load_scenario(site_file)
    message = _one_line(err.value)
    assert message.startswith(f"{site_file}: a site, not a world")
    assert "[arrivals]" in message and "bumps or a grid" in message
    assert "engage robot init" in message and "a simulation or study cannot" in message
    with pytest.raises(ConfigError, match="a site, not a world"):
        parse_scenario(tomllib.loads(SITE_TOML))
    assert parse_place(tomllib.loads(SITE_TOML)) == SITE


# -- a world's site ----------------------------------------------------------------------------
def test_a_world_knows_its_site():
    """Scenario.site keeps the name, hours, distances, position names and zone, not the truth."""
    mall = load_scenario("mall-london")
    site = mall.site
    assert isinstance(site, Site) and not site.has_truth and mall.has_truth
    assert site == Site(
        mall.name,
        mall.description,
        mall.time_bounds_h,
        mall.distance_bounds_m,
        mall.position_names,
        "Europe/London",
    )
    paper = load_scenario("paper")
    assert paper.site.timezone == "UTC" and paper.site.positions == paper.position_names
    with pytest.raises(ConfigError):
        site.require_truth("a check")
    assert mall.require_truth("a check") is mall


# -- writing ---------------------------------------------------------------------------------
def test_a_site_round_trips_through_its_file(tmp_path):
    """save_scenario writes a site that load_place reads back equal; timezone kept."""
    path = save_scenario(SITE, tmp_path / "out" / "site.toml")
    text = path.read_text()
    assert 'timezone = "Europe/London"' in text
    assert "[arrivals]" not in text and "bumps" not in text and "grid" not in text
    assert load_place(path) == SITE
    assert place_from_text(scenario_to_toml(SITE)) == SITE


def test_a_utc_site_writes_no_timezone(tmp_path):
    """The default zone is not written; reading back gives UTC."""
    utc = replace(SITE, timezone="UTC", positions=('a "quoted" name', "b\\c"))
    text = scenario_to_toml(utc)
    assert "timezone" not in text
    assert place_from_text(text) == utc


def test_a_world_with_a_timezone_round_trips():
    """A world's non-UTC zone is written and read back; a UTC world writes none."""
    mall = load_scenario("mall-london")
    text = scenario_to_toml(mall)
    assert text.count('timezone = "Europe/London"') == 1
    assert scenario_from_text(text) == mall
    kolkata = replace(load_scenario("paper"), timezone="Asia/Kolkata")
    back = scenario_from_text(scenario_to_toml(kolkata))
    assert back == kolkata and back.timezone == "Asia/Kolkata"
    assert "timezone" not in scenario_to_toml(load_scenario("paper"))


# -- everything that needs the truth ---------------------------------------------------------
TRUTH_NEEDED = [
    (
        "simulate",
        lambda site: simulate(site, RandomStrategy(), SimulationConfig(n_days=1)),
        "a simulation",
    ),
    ("random_expected", baselines.random_expected, "the exact baselines"),
    ("optimal_expected", baselines.optimal_expected, "the exact baselines"),
    ("arrivals_per_day_expected", baselines.arrivals_per_day_expected, "the exact baselines"),
    ("simulated people", lambda site: SimulatedPeople(site, seed=1), "simulated people"),
    (
        "simulated people on a clock",
        lambda site: SimulatedPeople(site, start=date(2027, 3, 28), close_days=True),
        "simulated people",
    ),
    ("oracle", lambda site: strategy_from_label("oracle").start(site, 1), "the oracle"),
    ("oracle robot", lambda site: RobotCore("oracle", site, seed=0), "the oracle"),
]


@pytest.mark.parametrize(("name", "call", "what"), TRUTH_NEEDED, ids=[t[0] for t in TRUTH_NEEDED])
def test_everything_needing_truth_refuses_a_site(name, call, what):
    """Each refusal is one ConfigError line naming the site, what needs the truth, and why."""
    with pytest.raises(ConfigError) as err:
        call(SITE)
    message = _one_line(err.value)
    assert message.startswith("my-mall is a site, not a world: ")
    assert what in message and "ground truth" in message
    assert "[arrivals]" in message and "bumps or grid" in message


def test_learner_create_with_the_oracle_on_a_site_writes_nothing(tmp_path, site_file):
    """Learner.create refuses the oracle on a site before it makes the folder."""
    with pytest.raises(ConfigError, match="the oracle needs its ground truth"):
        Learner.create(tmp_path / "robot", "oracle", scenario=site_file)
    assert not (tmp_path / "robot").exists()


def test_engage_simulate_refuses_a_site(capsys, tmp_path, site_file):
    """``engage simulate --scenario site.toml``: exit 2, one line, no log written."""
    out = tmp_path / "log.parquet"
    _refused(
        capsys,
        tmp_path,
        "simulate",
        "--scenario",
        site_file,
        "--strategy",
        "random",
        "--days",
        1,
        "--out",
        out,
        "--quiet",
        match=["--scenario: ", str(site_file), "a site, not a world", "[arrivals]"],
    )
    assert not out.exists()


def test_engage_study_refuses_a_site(capsys, tmp_path, site_file):
    """``engage study --scenario site.toml``: exit 2, one line, no study folder."""
    folder = tmp_path / "study"
    _refused(
        capsys,
        tmp_path,
        "study",
        "--scenario",
        site_file,
        "--strategy",
        "random",
        "--replicates",
        1,
        "--days",
        1,
        "--workers",
        1,
        "--out",
        folder,
        "--quiet",
        match=["--scenario: ", "a site, not a world", "a simulation or study cannot"],
    )
    assert not folder.exists()


def test_engage_robot_init_with_the_oracle_on_a_site_is_refused(capsys, tmp_path, site_file):
    """The oracle needs the truth: exit 2, one line, no folder."""
    folder = tmp_path / "robot"
    _refused(
        capsys,
        tmp_path,
        "robot",
        "init",
        folder,
        "--strategy",
        "oracle",
        "--scenario",
        site_file,
        match=["my-mall is a site, not a world", "the oracle"],
    )
    assert not folder.exists()


# -- engage scenario and engage robot init ------------------------------------------------------
def test_engage_scenario_describes_a_site(capsys, site_file):
    """The text output: truth False, the zone, a note, and no baselines."""
    code, out, err = _engage(capsys, "scenario", "--scenario", site_file)
    assert code == 0 and err == ""
    rows = {}
    for line in out.strip().splitlines():
        key, _, value = line.partition(": ")
        rows[key.strip()] = value
    assert rows["name"] == "my-mall"
    assert rows["truth"] == "False"
    assert rows["timezone"] == "Europe/London"
    assert rows["positions"] == "['entrance', 'food court']"
    assert rows["time_bounds_h"] == "[10.0, 22.0]"
    assert "a site: no ground truth" in rows["note"] and "engage robot init" in rows["note"]
    assert "random_expected" not in rows and "optimal_expected" not in rows


def test_engage_scenario_json_of_a_site(capsys, site_file):
    """``--json``: one object with exactly the site's fields."""
    code, out, err = _engage(capsys, "scenario", "--scenario", site_file, "--json")
    assert code == 0 and err == "" and len(out.strip().splitlines()) == 1
    info = json.loads(out)
    assert set(info) == {
        "name",
        "description",
        "positions",
        "time_bounds_h",
        "distance_bounds_m",
        "timezone",
        "truth",
        "note",
    }
    assert info["truth"] is False and info["timezone"] == "Europe/London"
    assert info["positions"] == ["entrance", "food court"]
    assert info["distance_bounds_m"] == [0.5, 4.0]
    assert "no ground truth" in info["note"]


def test_engage_scenario_json_of_a_world_with_a_timezone(capsys):
    """A world says its zone and truth True, with its baselines."""
    code, out, _ = _engage(capsys, "scenario", "--scenario", "mall-london", "--json")
    info = json.loads(out)
    assert code == 0 and info["truth"] is True and info["timezone"] == "Europe/London"
    assert "note" not in info and 0.12 < info["random_expected"] < 0.14


def test_engage_robot_init_from_a_site(capsys, tmp_path, site_file):
    """A robot starts from a site: the file is copied, its scenario is the Site, at works."""
    folder = tmp_path / "robot"
    code, out, err = _engage(
        capsys, "robot", "init", folder, "--strategy", "paper-mixed", "--scenario", site_file
    )
    assert code == 0 and err == "", err
    assert "my-mall (a site in Europe/London, 2 positions, day 10-22 h" in out
    assert (folder / "scenario.toml").read_text() == SITE_TOML
    with Learner.open(folder, read_only=True) as robot:
        assert robot.core.scenario == SITE and robot.manifest["scenario_name"] == "my-mall"
    code, out, err = _engage(
        capsys, "robot", "position", folder, "--at", "2027-03-28T10:15:00", "--json"
    )
    assert code == 0, err
    answer = json.loads(out)
    assert (answer["day"], answer["time_h"]) == (1, 10.25)
    assert answer["at"] == "2027-03-28T10:15:00+01:00" and answer["position"] in (1, 2)
    code, out, err = _engage(capsys, "robot", "status", folder)
    assert code == 0 and "a site in Europe/London" in out
