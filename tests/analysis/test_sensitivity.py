"""engage.analysis.sensitivity: readings of the paper's open choices, their worlds and studies, and
the anchors each meets -- on the paper's world and on a second world."""

import math

import numpy as np
import pandas as pd
import pytest
from other_world import OTHER_WORLD_TOML

from engage.analysis.reproduction import anchor_verdicts
from engage.analysis.sensitivity import (
    READINGS,
    FitForm,
    Reading,
    reading_world,
    run_sensitivity,
    sensitivity_table,
    tau_answer,
)
from engage.analysis.summary import time_constant_interval
from engage.runs.study import load_study
from engage.system.errors import ConfigError
from engage.world.baselines import arrivals_per_day_expected, random_expected
from engage.world.family import WorldSpec, generate_world
from engage.world.scenario_file import load_scenario, scenario_from_text

PAPER = load_scenario("paper")
OTHER = scenario_from_text(OTHER_WORLD_TOML)

SMALL = (
    Reading("paper", "paper's reading", "defaults"),
    Reading("noise-1", "noise of Eq. 4", "noise 1", noise_variance=1.0),
    Reading("fit-ceiling", "fit form", "asymptote 0.4", fit=FitForm(r_inf=0.4)),
    Reading("fit-replicate", "fit form", "per replicate", fit=FitForm(per_replicate=True)),
    Reading("per-minute", "rate unit", "per minute", rate_unit_s=60.0),
)


# -- readings and their worlds -----------------------------------------------------------------


def test_the_readings_cover_every_open_choice_of_the_issue_once_each_key():
    keys = [r.key for r in READINGS]
    assert len(set(keys)) == len(keys)
    groups = {r.group for r in READINGS}
    assert {"paper's reading", "noise of Eq. 4", "rate unit", "Delta t", "position interval",
            "surface widths", "fit form", "combination"} <= groups  # fmt: skip
    (paper,) = [r for r in READINGS if r.group == "paper's reading"]
    assert paper.study_name == Reading("x", "y", "z").study_name  # engage's defaults
    assert reading_world(paper, PAPER) is PAPER


def test_readings_that_differ_only_in_the_fit_share_a_study():
    fits = [r for r in READINGS if r.group == "fit form"]
    assert len(fits) >= 5 and len({r.study_name for r in fits}) == 1
    others = [r for r in READINGS if r.group not in ("fit form",) and r.fit == FitForm()]
    assert len({r.study_name for r in others}) == len(others)


@pytest.mark.parametrize("world", [PAPER, OTHER], ids=["paper", "other"])
def test_the_rate_unit_scales_every_arrival_and_nothing_else(world):
    per_minute = reading_world(Reading("m", "g", "l", rate_unit_s=60.0), world)
    ratio = world.arrivals.rate_unit_s / 60.0
    assert arrivals_per_day_expected(per_minute) == pytest.approx(
        arrivals_per_day_expected(world) * ratio, rel=1e-12
    )
    assert per_minute.positions == world.positions
    assert per_minute.name == f"{world.name} (m)"


@pytest.mark.parametrize("world", [PAPER, OTHER], ids=["paper", "other"])
def test_width_scale_multiplies_every_bump_width_and_keeps_the_peaks(world):
    narrow = reading_world(Reading("n", "g", "l", width_scale=0.5), world)
    for before, after in zip(world.positions, narrow.positions, strict=True):
        for a, b in zip(before.model.bumps, after.model.bumps, strict=True):
            assert b.time_width_h == pytest.approx(0.5 * a.time_width_h)
            assert b.distance_width_m == pytest.approx(0.5 * a.distance_width_m)
            assert (b.peak, b.time_h, b.distance_m) == (a.peak, a.time_h, a.distance_m)
    assert narrow.max_probability == world.max_probability
    assert random_expected(narrow, 120, 60) < random_expected(world, 120, 60)


def test_width_scale_is_refused_on_a_world_with_a_measured_grid():
    spec = WorldSpec(grid_probability=1.0)
    world = generate_world(3, spec)
    with pytest.raises(ConfigError, match=r"reading 'n': width_scale = 0.5 on world "
                       r"'generated-3': position 'position 1' is a measured grid"):  # fmt: skip
        reading_world(Reading("n", "g", "l", width_scale=0.5), world)
    assert reading_world(Reading("m", "g", "l", rate_unit_s=60.0), world).positions == (
        world.positions
    )


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"noise_variance": 0.0}, "noise_variance = 0.0: must be > 0"),
        ({"step_minutes": -1.0}, "step_minutes = -1.0: must be > 0"),
        ({"width_scale": float("nan")}, "width_scale = nan: must be > 0"),
        ({"rate_unit_s": 0.0}, "rate_unit_s = 0.0: must be > 0 or None"),
    ],
)
def test_bad_readings_are_refused_naming_the_field(kwargs, message):
    with pytest.raises(ConfigError, match=f"reading 'bad': {message}"):
        Reading("bad", "g", "l", **kwargs)


def test_fit_forms_describe_themselves():
    assert FitForm().describe() == "mean curve, all days"
    assert FitForm(30, 0.52, 0.18).describe() == "mean curve, days 1-30, asymptote 0.52, start 0.18"
    assert FitForm(per_replicate=True).describe() == "per replicate (median), all days"


# -- running them -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sensitivity")
    table = run_sensitivity(
        folder, SMALL, n_replicates=6, n_days=6, n_boot=20, progress=False, seed=3
    )
    return folder, table


def test_one_study_per_distinct_reading_and_one_row_per_reading(small):
    folder, table = small
    assert table["key"].tolist() == [r.key for r in SMALL]
    studies = sorted(p.name for p in folder.iterdir() if (p / "manifest.json").exists())
    assert studies == sorted({r.study_name for r in SMALL})
    assert (folder / "worlds" / f"{SMALL[-1].study_name}.toml").exists()  # the changed world


def test_each_row_is_what_the_analysis_gives_for_its_study(small):
    folder, table = small
    row = table.set_index("key").loc["fit-ceiling"]
    log = load_study(folder / SMALL[2].study_name)
    est = time_constant_interval(log, 20, 3, 0.95, None, 0.4, None)
    assert row["time_constant_days"] == pytest.approx(est.tau_days.mean, nan_ok=True)
    assert row["fit_r_inf"] == 0.4
    assert row["random"] == pytest.approx(random_expected(PAPER))
    per_minute = table.set_index("key").loc["per-minute"]
    assert per_minute["arrivals_per_day_expected"] == pytest.approx(81.5 / 2, rel=1e-3)
    assert (
        per_minute["approaches_per_day"] < table.set_index("key").loc["paper", "approaches_per_day"]
    )


def test_the_noise_reading_changes_the_learner_and_only_it(small):
    folder, table = small
    by_key = table.set_index("key")
    same_world = ["random", "optimal", "arrivals_per_day_expected", "approaches_per_day"]
    assert (by_key.loc["paper", same_world] == by_key.loc["noise-1", same_world]).all()
    logs = [load_study(folder / SMALL[i].study_name) for i in (0, 1)]
    assert logs[0]["time_h"].equals(logs[1]["time_h"])  # common random numbers: same people
    assert not logs[0]["distance_m"].equals(logs[1]["distance_m"])  # different decisions


def test_anchor_columns_agree_with_anchor_verdicts(small):
    _, table = small
    for _, row in table.iterrows():
        verdicts = anchor_verdicts(row.to_dict())
        assert row["anchors"] == len(verdicts)
        assert row["anchors_met"] == sum(v == "reproduced" for v in verdicts.values())
        missed = [k for k, v in verdicts.items() if v == "differs"]
        assert row["anchors_missed"] == (", ".join(missed) or "none")
        # six days: day 20 and day 30 are not measured
        assert "ratio_day20" in row["anchors_not_measured"]


def test_a_rerun_resumes_and_gives_the_same_table(small):
    folder, table = small
    again = run_sensitivity(folder, SMALL, n_replicates=6, n_days=6, n_boot=20, progress=False,
                            seed=3)  # fmt: skip
    pd.testing.assert_frame_equal(again, table)


def test_the_per_replicate_reading_is_the_median_of_the_replicates_fits(small):
    from engage.analysis.summary import replicate_day_matrix
    from engage.analysis.time_constant import per_replicate_time_constants

    folder, table = small
    days, rates, _ = replicate_day_matrix(load_study(folder / SMALL[0].study_name))
    taus = per_replicate_time_constants(days, rates)
    row = table.set_index("key").loc["fit-replicate"]
    if np.isfinite(taus).sum() >= 2:
        assert row["time_constant_days"] == pytest.approx(np.nanmedian(taus))
    else:
        assert math.isnan(row["time_constant_days"])


def test_run_sensitivity_on_a_second_world(tmp_path):
    readings = (Reading("base", "g", "l"), Reading("wide", "g", "l", width_scale=1.5))
    table = run_sensitivity(tmp_path, readings, scenario=OTHER, n_replicates=3, n_days=4,
                            n_boot=5, progress=False)  # fmt: skip
    assert table["random"].iloc[1] > table["random"].iloc[0]
    assert (tmp_path / "worlds" / f"{readings[0].study_name}.toml").exists()  # a Scenario given


def test_repeated_keys_and_impossible_readings_are_refused_before_any_work(tmp_path):
    with pytest.raises(ConfigError, match="keys .* repeat one"):
        run_sensitivity(tmp_path, (Reading("a", "g", "l"), Reading("a", "g", "m")))
    grid_world = generate_world(3, WorldSpec(grid_probability=1.0))
    with pytest.raises(ConfigError, match="measured grid"):
        run_sensitivity(tmp_path / "x", (Reading("n", "g", "l", width_scale=0.5),),
                        scenario=grid_world)  # fmt: skip
    assert not (tmp_path / "x").exists() and list(tmp_path.iterdir()) == []


# -- the report's table and the answer about tau (hand-made tables: no simulation) ------------


def _made_row(key, tau, missed, per_day=81.5, met=None):
    row = {"key": key, "group": "g", "reading": f"reading {key}", "fit_form": "mean curve",
           "random": 0.13, "optimal": 0.61, "days_to_50": 19.0, "anchors": 10,
           "anchors_missed": missed,
           "anchors_met": met if met is not None else 10 - len([m for m in missed.split(", ")
                                                                 if m != "none"])}  # fmt: skip
    for name, value in (("day1", 0.19), ("day20", 0.497), ("day30", 0.508), ("converged", 0.516),
                        ("ratio_to_random_day20", 3.81), ("time_constant_days", tau),
                        ("time_constant_approaches", tau * per_day),
                        ("approaches_per_day", per_day)):  # fmt: skip
        row |= {name: value, f"{name}_ci_low": 0.9 * value, f"{name}_ci_high": 1.1 * value}
    return row


def test_sensitivity_table_formats_every_value_with_its_interval():
    table = pd.DataFrame([_made_row("paper", 3.6, "time_constant_days")])
    shown = sensitivity_table(table).iloc[0]
    assert shown["Day 20"] == "49.7% [44.7, 54.7]"
    assert shown["τ (days)"] == "3.6 [3.2, 4.0]"
    assert shown["Random"] == "13.0%" and shown["Anchors met"] == "9/10"
    assert shown["Days to 50%"] == "19" and shown["Missed"] == "time_constant_days"


def test_tau_answer_names_the_reading_that_reproduces_every_anchor():
    table = pd.DataFrame([_made_row("paper", 3.6, "time_constant_days"),
                          _made_row("slow", 7.1, "none")])  # fmt: skip
    answer = tau_answer(table)
    assert answer.key == "time_constant_readings"
    assert answer.note == "reproduced under reading slow (mean curve)"
    assert answer.engage.startswith(
        "3.6 [3.2, 4.0] days, 293 [264, 323] approaches (reading paper)"
    )


def test_tau_answer_says_what_the_readings_reaching_seven_days_miss():
    table = pd.DataFrame([
        _made_row("paper", 3.6, "time_constant_days, time_constant_approaches"),
        _made_row("per-minute", 6.6, "arrivals_per_day, time_constant_approaches", per_day=40.8),
        _made_row("narrow", 5.2, "random, optimal, time_constant_days"),
    ])  # fmt: skip
    note = tau_answer(table).note
    assert note.startswith("not reproduced under any of 3 readings: 7 days is reached only by: "
                           "reading per-minute (6.6 [5.9, 7.3] days), incompatible with "
                           "arrivals_per_day (40.8 a day; the paper: ~80), "
                           "time_constant_approaches (269; the paper: ~560).")  # fmt: skip
    # only the paper's reading keeps random, optimal and ~80 a day: 3.6 x 81.5 = 293 approaches
    assert "keep random 13%, optimal 61% and ~80 approaches a day give 293-293 approaches" in note
    assert "allow tau in [7.4, 8.0] days" in note and "allow [7.4, 10.2] days" in note
    assert "meets 8 of 10 anchors and misses time_constant_days, time_constant_approaches" in note


def test_tau_answer_when_the_anchors_miss_each_other():
    table = pd.DataFrame([_made_row("paper", 3.6, "time_constant_days")])
    note = tau_answer(table, r_inf=0.54).note
    assert "no reading reaches 7 days" in note
    assert "allow no tau (they miss by 1.2 days)" in note
