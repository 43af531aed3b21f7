import numpy as np
import pytest
from scipy import stats

from engage.world.arrivals import sample_arrivals
from engage.world.scenario import ArrivalProfile

N_DAYS = 4000


def test_daily_counts_are_poisson_with_the_integrated_rate(paper_world):
    rng = np.random.default_rng(12345)
    profile = paper_world.arrivals
    counts = np.array([sample_arrivals(profile, 0, 12, rng).size for _ in range(N_DAYS)])
    lam = profile.expected_arrivals(0, 12)
    # mean: sd = sqrt(lam / N); variance: sd of s^2 = sqrt((lam + 2 lam^2) / N) for a Poisson
    assert abs(counts.mean() - lam) < 4 * np.sqrt(lam / N_DAYS)
    assert abs(counts.var(ddof=1) - lam) < 4 * np.sqrt((lam + 2 * lam**2) / N_DAYS)


def test_arrival_times_follow_the_rate_profile(paper_world):
    profile = paper_world.arrivals
    rng = np.random.default_rng(7)
    times = np.concatenate([sample_arrivals(profile, 0, 12, rng) for _ in range(300)])
    grid = np.linspace(0, 12, 2401)
    cdf_grid = np.concatenate(
        [
            [0.0],
            np.cumsum(
                np.diff(grid)
                * 0.5
                * (profile.rate_per_hour(grid[1:]) + profile.rate_per_hour(grid[:-1]))
            ),
        ]
    )
    cdf_grid /= cdf_grid[-1]
    result = stats.kstest(times, lambda x: np.interp(x, grid, cdf_grid))
    assert result.pvalue > 0.01


def test_constant_rate_gives_exponential_gaps():
    profile = ArrivalProfile(knots_h=(0.0, 12.0), rates=(0.1, 0.1), rate_unit_s=30.0)
    rng = np.random.default_rng(3)
    times = sample_arrivals(profile, 0.0, 12.0 * 50, rng)
    gaps = np.diff(times)
    result = stats.kstest(gaps, "expon", args=(0, 1 / profile.max_rate_per_hour))
    assert result.pvalue > 0.01
    assert gaps.mean() == pytest.approx(1 / 12.0, rel=0.05)


def test_arrivals_are_sorted_in_window_and_reproducible(paper_world):
    a = sample_arrivals(paper_world.arrivals, 2.0, 5.0, np.random.default_rng(1))
    b = sample_arrivals(paper_world.arrivals, 2.0, 5.0, np.random.default_rng(1))
    c = sample_arrivals(paper_world.arrivals, 2.0, 5.0, np.random.default_rng(2))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.all(np.diff(a) > 0) and a.min() >= 2.0 and a.max() < 5.0
