"""The learned world (``engage robot world``) and a rehearsed deployment beside the truth."""

from __future__ import annotations

import datetime as dt
import json

import numpy as np
import pytest
from robot_server import folder_hashes

from engage.cli.main import main
from engage.robot import Learner
from engage.robot.learned_world import learned_world, learned_worlds
from engage.robot.people import SimulatedPeople
from engage.robot.rehearsal import (
    arrival_band_coverage,
    baseline_table,
    frozen_table,
    rehearse,
    strategy_table,
)
from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies import strategy_from_label
from engage.system.errors import ConfigError
from engage.world.baselines import optimal_expected, random_expected
from engage.world.scenario import GridModel
from engage.world.scenario_file import load_scenario, place_from_text, save_scenario

WORLD = "mall-london"


def _robot(tmp_path, label="paper-mixed", days=4, name="robot", world=WORLD, seed=5):
    truth = load_scenario(world)
    site = tmp_path / f"{name}-site.toml"
    save_scenario(truth.site, site)
    folder = tmp_path / name
    config = SimulationConfig(seed=seed, position_interval_minutes=15)
    people = SimulatedPeople(
        truth, seed=seed, config=config, start=dt.date(2027, 3, 25), close_days=True,
        every_interval=True,
    )  # fmt: skip
    with Learner.create(folder, label, scenario=site, seed=seed) as robot:
        people.run(robot, range(1, days + 1))
    return folder, truth


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    """A robot's four days in the clock mall, from its site only."""
    return _robot(tmp_path_factory.mktemp("learned"))


def test_the_learned_world_is_the_place_with_grids_and_the_learned_rate(learned):
    """Positions, hours, distances and zone of the site; a grid per position; the median rate."""
    folder, truth = learned
    with Learner.open(folder, read_only=True) as robot:
        world = learned_world(robot, n_times=9)
        traffic = robot.traffic()
        view = robot.model_view()
    assert world.name == "mall-london-learned" and world.has_truth
    assert world.position_names == truth.position_names and world.timezone == "Europe/London"
    assert world.time_bounds_h == truth.time_bounds_h
    assert world.distance_bounds_m == truth.distance_bounds_m
    for k, position in enumerate(world.positions):
        assert isinstance(position.model, GridModel)
        table = np.asarray(position.model.probability_table)
        assert table.shape == (9, view.grid_.n_points)
        assert (0 <= table).all() and (table <= 1).all()
        times = np.asarray(position.model.time_h)
        mean, _ = view.surrogate_.predict_grid(times[:1], view.grid_.distances)
        np.testing.assert_allclose(table[0], np.clip(mean[0, k], 0, 1))  # the posterior mean
    t = np.linspace(10, 22, 13)
    np.testing.assert_allclose(
        world.arrivals.rate_per_hour(t), traffic.overall.rate_per_hour(t), rtol=1e-12
    )


def test_it_round_trips_through_toml_and_can_be_simulated(learned, tmp_path):
    """Saved and read back it is the same world; the simulator and the baselines accept it."""
    folder, _ = learned
    with Learner.open(folder, read_only=True) as robot:
        world = learned_world(robot)
    path = save_scenario(world, tmp_path / "learned.toml")
    back = place_from_text(path.read_text(), str(path))
    assert back == world
    log = simulate(back, strategy_from_label("random"), SimulationConfig(n_days=2, n_replicates=2))
    assert len(log) > 0 and log["p_true"].between(0, 1).all()
    assert 0 < random_expected(back) < optimal_expected(back) <= 1


def test_draws_are_reproducible_by_seed_and_spread_around_the_mean(learned):
    """The same seed gives the same worlds; draws differ from each other and from the mean."""
    folder, _ = learned
    with Learner.open(folder, read_only=True) as robot:
        a = learned_worlds(robot, 3, seed=7, n_times=7)
        b = learned_worlds(robot, 3, seed=7, n_times=7)
        c = learned_worlds(robot, 1, seed=8, n_times=7)
        mean = learned_world(robot, n_times=7)
    assert [w.name for w in a] == ["mall-london-draw-1", "mall-london-draw-2", "mall-london-draw-3"]
    assert a == b and a[0] != c[0] and a[0] != a[1]
    tables = np.array([[np.asarray(p.model.probability_table) for p in w.positions] for w in a])
    assert ((0 <= tables) & (tables <= 1)).all()
    mean_table = np.array([np.asarray(p.model.probability_table) for p in mean.positions])
    assert not np.allclose(tables[0], mean_table)
    assert a[0].arrivals != mean.arrivals


def test_a_bernoulli_learner_gives_probabilities_through_phi(tmp_path):
    """A probit surrogate's world holds Phi(m / sqrt(1 + v)), strictly inside (0, 1)."""
    folder, _ = _robot(tmp_path, label="paper-mixed:likelihood=bernoulli", days=1)
    with Learner.open(folder, read_only=True) as robot:
        world = learned_world(robot, n_times=5)
        draws = learned_worlds(robot, 2, n_times=5)
    for w in (world, *draws):
        table = np.array([np.asarray(p.model.probability_table) for p in w.positions])
        assert ((0 < table) & (table < 1)).all()


def test_a_baseline_or_an_idle_robot_has_no_learned_world(tmp_path):
    """A baseline learns no model; a robot that watched no hours knows no arrival rate."""
    folder, _ = _robot(tmp_path, label="random", days=1)
    with Learner.open(folder, read_only=True) as robot:
        with pytest.raises(ConfigError, match="baseline"):
            learned_world(robot)
    idle = tmp_path / "idle"
    with Learner.create(idle, "paper-mixed") as robot:
        robot.position(day=1, time_h=3.0)  # one request: no hours watched
        with pytest.raises(ConfigError, match="watched no hours"):
            learned_world(robot)


def _cli(capsys, *args):
    code = main(["robot", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def test_engage_robot_world_writes_the_mean_and_the_draws(learned, tmp_path, capsys):
    """``--out`` and ``--draws K``: K + 1 scenario files; ``engage study`` runs on one."""
    folder, _ = learned
    before = folder_hashes(folder)
    out = tmp_path / "learned.toml"
    code, stdout, err = _cli(capsys, "world", folder, "--out", out, "--draws", 2, "--json")
    assert code == 0, err
    report = json.loads(stdout)
    assert report["out"] == [str(out), str(tmp_path / "learned-draw-1.toml"),
                             str(tmp_path / "learned-draw-2.toml")]  # fmt: skip
    for path in report["out"]:
        assert place_from_text(open(path).read(), path).has_truth
    assert folder_hashes(folder) == before  # read-only
    study = tmp_path / "study"
    code = main(["study", "--scenario", str(out), "--strategy", "random", "--days", "2",
                 "--replicates", "2", "--out", str(study), "--quiet"])  # fmt: skip
    assert code == 0 and (study / "manifest.json").is_file()


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--out", "{tmp}/learned.txt"], "must be a .toml file"),
        (["--out", "{folder}/learned.toml"], "inside the state folder"),
        (["--out", "{tmp}/nowhere/learned.toml"], "does not exist"),
        (["--out", "{tmp}/exists.toml"], "exists; give another path, or --force"),
        (["--out", "{tmp}/x.toml", "--draws", "-1"], "--draws"),
    ],
)
def test_engage_robot_world_refuses_bad_destinations(learned, tmp_path, capsys, args, words):
    """Exit 2, one line naming the problem, nothing written anywhere."""
    folder, _ = learned
    (tmp_path / "exists.toml").write_text("keep")
    args = [a.format(tmp=tmp_path, folder=folder) for a in args]
    before, files = folder_hashes(folder), sorted(tmp_path.rglob("*"))
    code, out, err = _cli(capsys, "world", folder, *args)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and words in err, err
    assert folder_hashes(folder) == before and sorted(tmp_path.rglob("*")) == files
    assert (tmp_path / "exists.toml").read_text() == "keep"


def test_a_rehearsal_checks_what_was_learned_against_the_truth(tmp_path):
    """The tables of a short rehearsal: baselines, frozen targets (model, OPE, truth), ranking."""
    truth = load_scenario(WORLD)
    month = rehearse(truth, "paper-mixed", seed=2, days=4, draws=3, folder=tmp_path / "r")
    assert month.log["day"].max() == 4 and month.traffic.n_days == 4
    assert 0 <= arrival_band_coverage(month.traffic, truth) <= 1
    baselines = baseline_table(month)
    assert baselines["baseline"].tolist() == ["random", "optimal"]
    np.testing.assert_allclose(
        baselines["truth"], [random_expected(truth), optimal_expected(truth)]
    )
    assert (baselines["draws_low"] <= baselines["draws_high"]).all()
    frozen = frozen_table(month, ["random", "greedy"], fit_days=2, n_boot=100)
    random_row = frozen.set_index("strategy").loc["random"]
    assert random_row["truth"] == pytest.approx(random_expected(truth), abs=1e-6)
    assert random_row["model"] == pytest.approx(random_expected(month.learned), abs=1e-6)
    assert random_row["ope_low"] <= random_row["ope"] <= random_row["ope_high"]
    table = strategy_table({"true": truth, "learned": month.learned}, ["random", "greedy"],
                           days=2, replicates=2)  # fmt: skip
    assert set(table["world"]) == {"true", "learned"} and set(table["rank"]) == {1, 2}


def test_engage_ope_reads_a_robot_log_with_its_site_file(learned, tmp_path, capsys):
    """OPE needs the domain, not the truth: ``engage ope --scenario site.toml`` evaluates."""
    folder, truth = learned
    site = save_scenario(truth.site, tmp_path / "site.toml")
    log = tmp_path / "robot.csv"
    code, _, err = _cli(capsys, "export", folder, "--out", log)
    assert code == 0, err
    code = main(["ope", "--log", str(log), "--scenario", str(site), "--target", "random",
                 "--fit-days", "2", "--boot", "200", "--json"])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0, err
    result = json.loads(out)
    assert result["target"] == "random" and 0 <= result["dr"]["value"] <= 1
