"""ope_log: a log checked for off-policy evaluation, and every refusal naming column and rows."""

from __future__ import annotations

import numpy as np
import pytest

from engage.ope.logdata import ope_log
from engage.system.errors import LogFormatError


def test_arrays_match_the_log(mixed_log, paper_world):
    data = ope_log(mixed_log, paper_world)
    assert data.n == len(mixed_log)
    np.testing.assert_array_equal(data.position, mixed_log["position"] - 1)
    np.testing.assert_array_equal(data.reward, mixed_log["success"].astype(float))
    np.testing.assert_array_equal(data.position_prob, mixed_log["position_prob"])
    assert data.replicates.tolist() == [0, 1, 2]
    assert not data.distance_is_mass.any()
    sub = data.rows(data.replicate == 1)
    assert sub.replicates.tolist() == [1] and sub.n == int((mixed_log.replicate == 1).sum())


@pytest.mark.parametrize("column", ["position_prob", "distance_density", "day"])
def test_a_missing_column_is_named(mixed_log, paper_world, column):
    with pytest.raises(LogFormatError, match=rf"missing column\(s\) \['{column}'\]"):
        ope_log(mixed_log.drop(columns=column), paper_world)


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("position_prob", np.nan, r"position_prob is missing \(NaN\) in 2 row\(s\) \(3, 7\)"),
        ("position_prob", 0.0, r"column position_prob is <= 0 in 2 row\(s\) \(3, 7\)"),
        ("distance_density", -1.0, r"column distance_density is <= 0 in 2 row"),
        ("position_prob", 1.5, r"column position_prob is above 1 in 2 row"),
        ("distance_density", np.inf, r"inf \(a deterministic distance\) in 2 row\(s\) \(3, 7\)"),
        ("day", 0, r"column day is not a whole number >= 1 in 2 row"),
    ],
)
def test_bad_propensities_name_the_rows(mixed_log, paper_world, column, value, message):
    log = mixed_log.copy()
    log[column] = log[column].astype(float)
    log.loc[[3, 7], column] = value
    with pytest.raises(LogFormatError, match=message):
        ope_log(log, paper_world)


def test_a_thompson_log_without_propensities_says_how_to_get_them(mixed_log, paper_world):
    log = mixed_log.copy()
    log["position_prob"] = np.nan
    log["distance_branch"] = "thompson"
    with pytest.raises(LogFormatError, match="thompson:propensity_draws=N"):
        ope_log(log, paper_world)


def test_a_log_from_another_world_is_refused(other_mixed_log, paper_world, other_scenario):
    ope_log(other_mixed_log, other_scenario)  # its own world: fine
    with pytest.raises(LogFormatError, match="column position = 4: an integer in 1..3"):
        log = other_mixed_log
        ope_log(log[(log.position == 4) & (log.time_h <= 12)], paper_world)
    with pytest.raises(LogFormatError, match=r"column time_h = .*: a finite number in \[0.0, 12"):
        ope_log(other_mixed_log[other_mixed_log.time_h > 18], paper_world)


def test_thompson_rows_are_flagged_as_masses(mixed_log, paper_world):
    log = mixed_log.copy()
    log["distance_branch"] = "thompson"
    log["distance_density"] = 0.5
    assert ope_log(log, paper_world).distance_is_mass.all()
    log.loc[2, "distance_density"] = 2.0
    with pytest.raises(LogFormatError, match="above 1 in 1 row.*logs a probability"):
        ope_log(log, paper_world)
