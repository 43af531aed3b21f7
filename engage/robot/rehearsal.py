"""A robot's month in a simulated real place, and what it learned, checked against the truth.

Before a robot goes to a real site, its team can rehearse the deployment on a world whose truth
is known: the robot starts from the world's *site* only (positions, hours, distances, zone -- no
surfaces, no arrivals), people come from the truth (:class:`~engage.robot.people.SimulatedPeople`
on a clock: ISO time stamps in the site's zone, ``close_day`` each evening, a position asked at
every decision interval as a real robot does), and after ``days`` days what the robot learned
is compared with what is true:

* its arrival rate (:mod:`engage.robot.traffic`): the share of the day where the 95% band
  covers the true ``lambda(t)`` (:func:`arrival_band_coverage`);
* its learned world (:mod:`engage.robot.learned_world`): the exact random and optimal success
  rates of the posterior-mean world and the 95% band of ``k`` posterior draws, beside the true
  world's (:func:`baseline_table`);
* which strategy would do best there (:func:`strategy_table`): each strategy simulated from
  scratch in the true world and in the learned ones;
* what a strategy frozen after ``D`` days would score on the later days (:func:`frozen_table`):
  by the model (the frozen target's exact value in the learned worlds), by off-policy evaluation
  of the robot's own log (:func:`engage.ope.evaluate`, by the propensities), and the truth.

Example:
    >>> from engage.world.scenario_file import load_scenario
    >>> month = rehearse(load_scenario("mall-london"), "paper-mixed", seed=1, days=2, draws=2)
    >>> month.learned.name, len(month.draws), int(month.log["day"].max())
    ('mall-london-learned', 2, 2)
    >>> 0.0 <= arrival_band_coverage(month.traffic, month.world) <= 1.0
    True
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from engage.analysis.intervals import mean_interval
from engage.ope import evaluate, fit_target, ope_log, true_value
from engage.robot.learned_world import learned_world, learned_worlds
from engage.robot.learner import Learner
from engage.robot.people import SimulatedPeople
from engage.robot.traffic import Traffic
from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies.registry import strategy_from_label
from engage.system.threads import single_threaded
from engage.world.baselines import optimal_expected, random_expected
from engage.world.scenario import Scenario
from engage.world.scenario_file import save_scenario

__all__ = [
    "DECISION_MINUTES",
    "Rehearsal",
    "arrival_band_coverage",
    "baseline_table",
    "frozen_table",
    "rehearse",
    "rehearse_many",
    "robot_checks",
    "strategy_table",
]

#: How often the rehearsed robot asks where to wait (minutes).
DECISION_MINUTES = 15.0


@dataclass(frozen=True)
class Rehearsal:
    """One rehearsed deployment: the truth, and what the robot learned.

    Attributes:
        world: The true world the people came from.
        strategy: The robot's strategy label.
        seed: The robot's (and its people's) seed.
        folder: The robot's state folder.
        traffic: The arrival rate it learned.
        log: Its trial log (the simulator's columns, with propensities).
        learned: The posterior-mean learned world.
        draws: Worlds drawn from its posterior.
    """

    world: Scenario
    strategy: str
    seed: int
    folder: Path
    traffic: Traffic
    log: pd.DataFrame
    learned: Scenario
    draws: tuple[Scenario, ...]


def rehearse(
    world: Scenario,
    strategy: str = "paper-mixed",
    seed: int = 0,
    days: int = 30,
    start: dt.date = dt.date(2027, 3, 15),
    draws: int = 20,
    folder: str | Path | None = None,
) -> Rehearsal:
    """Run a robot for ``days`` days in ``world``, knowing only its site, and read what it learned.

    Args:
        world: The true world.
        strategy: The robot's strategy label.
        seed: The seed of the robot and of its people.
        days: Days to run (from ``start``; they are calendar days, weekends included).
        start: The local date of day 1 (the default month crosses Europe/London's change to
            summer time on 2027-03-28).
        draws: Posterior draws of the learned world.
        folder: The robot's state folder (default: a new temporary one).

    Returns:
        The :class:`Rehearsal`.
    """
    folder = Path(folder) if folder is not None else Path(tempfile.mkdtemp()) / "robot"
    site = Path(tempfile.mkdtemp()) / f"{world.name}-site.toml"
    save_scenario(world.site, site)
    config = SimulationConfig(seed=seed, position_interval_minutes=DECISION_MINUTES)
    people = SimulatedPeople(
        world, seed=seed, config=config, start=start, close_days=True, every_interval=True
    )
    with Learner.create(folder, strategy, scenario=site, seed=seed) as robot:
        people.run(robot, range(1, days + 1))
        traffic = robot.traffic()
        log = robot.trial_log()
        mean = learned_world(robot, traffic=traffic, name=f"{world.name}-learned")
        drawn = learned_worlds(robot, draws, seed=seed, traffic=traffic) if draws else []
    return Rehearsal(world, strategy, seed, folder, traffic, log, mean, tuple(drawn))


def arrival_band_coverage(traffic: Traffic, world: Scenario, n_times: int = 97) -> float:
    """The share of ``n_times`` evenly spaced times of day where the band covers the true rate."""
    if traffic.overall is None:
        return float("nan")
    times = np.linspace(*world.time_bounds_h, n_times)
    low, high = traffic.overall.band(times)
    truth = world.arrivals.rate_per_hour(times)
    return float(np.mean((low <= truth) & (truth <= high)))


def _band(values: Sequence[float]) -> tuple[float, float]:
    if not len(values):
        return float("nan"), float("nan")
    low, high = np.percentile(np.asarray(values, float), [2.5, 97.5])
    return float(low), float(high)


def baseline_table(month: Rehearsal) -> pd.DataFrame:
    """Exact random and optimal success rates: the truth, the learned world, the draws' band.

    Returns:
        One row per baseline (``random``, ``optimal``): ``truth``, ``learned`` (the posterior
        mean world), ``draws_low``/``draws_high`` (the 2.5 and 97.5 percentiles over the draws)
        and ``covered`` (whether that band holds the truth).
    """
    rows = []
    for name, rule in (("random", random_expected), ("optimal", optimal_expected)):
        truth = rule(month.world)
        low, high = _band([rule(w) for w in month.draws])
        rows.append(
            {
                "baseline": name,
                "truth": truth,
                "learned": rule(month.learned),
                "draws_low": low,
                "draws_high": high,
                "covered": bool(low <= truth <= high),
            }
        )
    return pd.DataFrame(rows)


def strategy_table(
    worlds: dict[str, Scenario],
    strategies: Sequence[str],
    days: int = 30,
    replicates: int = 8,
    seed: int = 0,
) -> pd.DataFrame:
    """Each strategy simulated from scratch in each world: its success rate and rank there.

    Returns:
        One row per (world, strategy): ``rate`` (trials engaged, mean over replicates), its 95%
        interval ``low``/``high`` (over replicates) and ``rank`` (1: best in that world).
    """
    rows = []
    config = SimulationConfig(n_days=days, n_replicates=replicates, seed=seed)
    for world_name, world in worlds.items():
        for label in strategies:
            log = simulate(world, strategy_from_label(label), config)
            per_replicate = log.groupby("replicate", observed=True)["success"].mean()
            interval = mean_interval(per_replicate.to_numpy())
            rows.append(
                {
                    "world": world_name,
                    "strategy": label,
                    "rate": interval.mean,
                    "low": interval.low,
                    "high": interval.high,
                }
            )
    table = pd.DataFrame(rows)
    table["rank"] = table.groupby("world")["rate"].rank(ascending=False, method="min").astype(int)
    return table


def frozen_table(
    month: Rehearsal, targets: Sequence[str], fit_days: int, n_boot: int = 1000
) -> pd.DataFrame:
    """A strategy frozen after ``fit_days`` days of the robot's log: model, OPE and truth.

    Each target learns from the robot's trials of days ``<= fit_days`` and is then frozen; its
    value is its expected success rate per approach. ``truth`` is that value in the true world,
    ``model`` in the posterior-mean learned world (``model_low``/``model_high``: the draws'
    band), ``ope``/``ope_low``/``ope_high`` the doubly robust estimate from the log's later days
    with its day-bootstrap interval.
    """
    data = ope_log(month.log, month.learned)
    rows = []
    for label in targets:
        with single_threaded():
            frozen = fit_target(label, month.learned, data, fit_days, np.array([0]))
            truth = float(true_value(dataclasses.replace(frozen, scenario=month.world))[0])
            model = float(true_value(frozen)[0])
            drawn = [
                float(true_value(dataclasses.replace(frozen, scenario=w))[0]) for w in month.draws
            ]
        [estimate] = evaluate(data, month.learned, label, fit_days, estimators=("dr",),
                              n_boot=n_boot, seed=month.seed)  # fmt: skip
        dr = estimate.estimates["dr"]
        low, high = _band(drawn)
        rows.append(
            {
                "strategy": label,
                "truth": truth,
                "model": model,
                "model_low": low,
                "model_high": high,
                "ope": dr.mean,
                "ope_low": dr.low,
                "ope_high": dr.high,
            }
        )
    return pd.DataFrame(rows)


def robot_checks(month: Rehearsal) -> dict[str, object]:
    """One rehearsed robot's checks as one row: arrival coverage, baselines and their bands."""
    baselines = baseline_table(month).set_index("baseline")
    row: dict[str, object] = {
        "seed": month.seed,
        "trials": len(month.log),
        "arrivals": month.traffic.n_arrivals,
        "arrival_coverage": arrival_band_coverage(month.traffic, month.world),
        "positions_agree": (
            month.traffic.position_check.agrees if month.traffic.position_check else None
        ),
    }
    for name in ("random", "optimal"):
        b = baselines.loc[name]
        row |= {
            f"{name}_truth": b["truth"],
            f"{name}_learned": b["learned"],
            f"{name}_draws_low": b["draws_low"],
            f"{name}_draws_high": b["draws_high"],
            f"{name}_covered": bool(b["covered"]),
        }
    return row


def _checks_of_one(
    world: Scenario, strategy: str, seed: int, days: int, draws: int
) -> dict[str, object]:
    with tempfile.TemporaryDirectory() as folder:
        month = rehearse(world, strategy, seed, days, draws=draws, folder=Path(folder) / "r")
        return robot_checks(month)


def rehearse_many(
    world: Scenario,
    strategy: str = "paper-mixed",
    seeds: Sequence[int] = range(20),
    days: int = 30,
    draws: int = 20,
    workers: int = 2,
    progress: bool = True,
) -> pd.DataFrame:
    """:func:`robot_checks` of one rehearsed robot per seed (in ``workers`` processes).

    Returns:
        One row per robot (see :func:`robot_checks`), in seed order.
    """
    from joblib import Parallel, delayed
    from tqdm.auto import tqdm

    jobs = (delayed(_checks_of_one)(world, strategy, int(s), days, draws) for s in seeds)
    rows = Parallel(n_jobs=workers, return_as="generator")(jobs)
    return pd.DataFrame(list(tqdm(rows, total=len(seeds), disable=not progress, desc="robots")))
