"""The one percentile bootstrap: resamples, counts, percentiles, the expanded interval."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from engage.analysis.resampling import (
    expanded_tail,
    percentile_interval,
    resample_counts,
    resample_indices,
)


def test_counts_are_the_indices_counted_from_the_same_draws():
    picks = resample_indices(6, 40, np.random.default_rng(3))
    counts = resample_counts(6, 40, np.random.default_rng(3))
    assert counts.shape == (40, 6) and (counts.sum(axis=1) == 6).all()
    for row, drawn in zip(counts, picks, strict=True):
        np.testing.assert_array_equal(row, np.bincount(drawn, minlength=6))


def test_the_interval_is_numpys_percentiles_of_the_defined_resamples():
    rng = np.random.default_rng(0)
    values = rng.normal(size=999)
    values[::10] = np.nan
    low, high = percentile_interval(values, 0.9)
    kept = values[np.isfinite(values)]
    assert (low, high) == tuple(np.percentile(kept, [5.0, 95.0]))
    assert percentile_interval(values, 0.9, tail=0.25) == tuple(np.percentile(kept, [25, 75]))


def test_too_few_defined_resamples_give_no_interval():
    values = np.array([1.0, 2.0, np.nan, np.nan, np.nan])
    assert all(math.isnan(x) for x in percentile_interval(values, 0.95))
    assert not math.isnan(percentile_interval(values, 0.95, min_defined=0.0)[0])
    assert all(math.isnan(x) for x in percentile_interval([1.0, np.inf], 0.95, min_defined=1.0))


@pytest.mark.parametrize("units", [2, 5, 10, 100])
def test_the_expanded_tail_is_hesterbergs(units):
    alpha = 0.05
    z = math.sqrt(units / (units - 1)) * stats.t.ppf(1 - alpha / 2, units - 1)
    assert expanded_tail(0.95, units) == pytest.approx(1 - stats.norm.cdf(z), rel=1e-12)
    assert expanded_tail(0.95, units) < alpha / 2  # wider than the plain interval


def test_the_bootstrap_of_a_mean_covers_it_about_as_often_as_it_claims():
    """200 samples of 30 normals: the 90% percentile interval of the mean covers 0 near 90%."""
    rng = np.random.default_rng(11)
    covered = 0
    for _ in range(200):
        x = rng.normal(size=30)
        counts = resample_counts(30, 400, rng)
        low, high = percentile_interval(counts @ x / 30, 0.9)
        covered += low <= 0.0 <= high
    assert 0.80 <= covered / 200 <= 0.97  # binomial sd 0.021 around a nominal 0.90 (~0.88 here)
