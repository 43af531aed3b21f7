"""The one interval type, written one way each, and the t and ratio intervals it comes from."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from engage.analysis.intervals import (
    Interval,
    format_interval,
    grouped_mean_interval,
    mean_interval,
    normal_quantile,
    ratio_interval,
    t_quantile,
)


def test_text_columns_and_json():
    ci = Interval(0.183, 0.179, 0.187, 40)
    assert ci.format(".3f") == "0.183 [0.179, 0.187]"
    assert ci.format(".1f", percent=True) == "18.3% [17.9, 18.7]"
    assert ci.format(".1f", unit=" days") == "0.2 days [0.2, 0.2]"
    assert ci.columns("day1") == {"day1": 0.183, "day1_ci_low": 0.179, "day1_ci_high": 0.187}
    assert ci.columns("ips", "_low", "_high") == {"ips": 0.183, "ips_low": 0.179, "ips_high": 0.187}
    assert ci.as_json() == {"value": 0.183, "ci_low": 0.179, "ci_high": 0.187}
    assert Interval.from_columns(ci.columns("day1"), "day1") == Interval(0.183, 0.179, 0.187)


def test_an_undefined_interval_shows_the_estimate_alone_unless_asked():
    ci = Interval(2.57, math.nan, math.nan)
    assert not ci.defined and not ci.contains(2.57)
    assert ci.format(".2f") == "2.57" and ci.format(".2f", undefined=True) == "2.57 [nan, nan]"
    row = pd.Series({"x": 0.5, "x_ci_low": np.nan})
    assert format_interval(row, "x") == "0.50" and format_interval({"x": 0.5}, "x") == "0.50"


def test_mean_interval_is_scipys_student_t_interval():
    x = np.array([0.1, 0.4, 0.35, 0.2, 0.6])
    ci = mean_interval(x, 0.9)
    low, high = stats.t.interval(0.9, x.size - 1, loc=x.mean(), scale=stats.sem(x))
    assert ci.mean == pytest.approx(x.mean()) and ci.n == 5 and ci.level == 0.9
    assert (ci.low, ci.high) == pytest.approx((low, high), rel=1e-12)
    assert math.isnan(mean_interval([0.5]).low) and mean_interval([]).n == 0


def test_grouped_intervals_equal_one_interval_per_group():
    frame = pd.DataFrame({"g": [1, 1, 1, 2, 2, 3], "v": [0.1, 0.5, 0.3, 1.0, 2.0, 4.0]})
    out = grouped_mean_interval(frame, ["g"], "v", 0.95, "v")
    for _, row in out.iterrows():
        ci = mean_interval(frame.loc[frame["g"] == row["g"], "v"])
        assert row["v"] == pytest.approx(ci.mean)
        if ci.defined:
            assert (row["v_ci_low"], row["v_ci_high"]) == pytest.approx((ci.low, ci.high))
        else:
            assert math.isnan(row["v_ci_low"])


def test_ratio_interval_against_the_delta_method_by_hand():
    rng = np.random.default_rng(2)
    num, den = rng.normal(4, 1, 50), rng.normal(2, 0.5, 50)
    ci = ratio_interval(num, den, 0.95, paired=False)
    r = num.mean() / den.mean()
    var = (num.var(ddof=1) / 50 + r * r * den.var(ddof=1) / 50) / den.mean() ** 2
    half = stats.t.ppf(0.975, 49) * math.sqrt(var)
    assert (ci.mean, ci.low, ci.high) == pytest.approx((r, r - half, r + half), rel=1e-12)


def test_quantiles():
    assert normal_quantile(0.95) == pytest.approx(1.959963984540054, rel=1e-15)
    assert t_quantile(0.95, 10) == pytest.approx(stats.t.ppf(0.975, 10))
