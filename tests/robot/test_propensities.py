"""The logged propensities are honest: at a fixed model, what is logged is what is drawn.

``N`` position requests at one model state and time: the frequency of each position matches
the probability logged with it (chi-square). 100,000 approaches at one position: the distances'
probability integral transform under the logged density is uniform (Kolmogorov-Smirnov), where
the CDF is the logged density integrated between the sorted draws (trapezoids) -- so the test
uses nothing but the log, and also checks that the logged density integrates to 1.

``N`` is 10,000 in the suite (about 15 s a case) and the issue's 100,000 with
``ENGAGE_PROPENSITY_REQUESTS=100000`` (docs/performance.md records that run).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from engage.robot import Learner
from engage.robot.people import SimulatedPeople
from engage.world.scenario_file import load_scenario, scenario_from_text

N = int(os.environ.get("ENGAGE_PROPENSITY_REQUESTS", "10000"))


def _trained_core(label, scenario_source, scenario, seed=2):
    folder = Path(tempfile.mkdtemp()) / "robot"
    with Learner.create(folder, label, scenario=scenario_source, seed=seed) as robot:
        SimulatedPeople(scenario, seed=seed).run(robot, range(1, 3))
        return robot.core  # requests below go to the core only: the model stays fixed


def _check(core, time_h, n_positions, lo, hi):
    day = core.day
    version = core.model_version
    answers = [core.apply("position", {"day": day, "time_h": time_h}) for _ in range(N)]
    position = np.array([a["position"] for a in answers])
    logged = np.array([a["probability"] for a in answers])
    expected = np.zeros(n_positions)
    for p in range(1, n_positions + 1):
        values = logged[position == p]
        assert values.size, f"position {p} never drawn"
        assert np.ptp(values) == 0  # one probability per position at a fixed state
        expected[p - 1] = values[0]
    assert expected.sum() == pytest.approx(1.0, abs=1e-12)
    counts = np.bincount(position - 1, minlength=n_positions)
    assert stats.chisquare(counts, N * expected).pvalue > 1e-3

    where = int(np.argmax(expected)) + 1
    approaches = [
        core.apply("approach", {"day": day, "time_h": time_h, "position": where}) for _ in range(N)
    ]
    distance = np.array([a["distance_m"] for a in approaches])
    density = np.array([a["density"] for a in approaches])
    assert (distance >= lo).all() and (distance <= hi).all()
    order = np.argsort(distance)
    x, f = distance[order], density[order]
    cdf = np.concatenate(
        [[f[0] * (x[0] - lo)], f[0] * (x[0] - lo) + np.cumsum(np.diff(x) * (f[1:] + f[:-1]) / 2)]
    )
    total = cdf[-1] + f[-1] * (hi - x[-1])
    assert total == pytest.approx(1.0, abs=2e-3)
    assert stats.kstest(cdf, "uniform").pvalue > 1e-3
    assert core.model_version == version  # nothing was learned meanwhile


@pytest.mark.slow
def test_paper_world():
    core = _trained_core("paper-mixed", "paper", load_scenario("paper"))
    _check(core, 9.5, 3, 0.0, 5.0)


@pytest.mark.slow
def test_another_world_and_decaying_exploration(other_world):
    scenario = scenario_from_text(other_world.read_text())
    core = _trained_core("decaying-mixed:n_half=50", other_world, scenario)
    _check(core, 15.0, 4, 0.5, 4.0)
