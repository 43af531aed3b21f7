"""engage.analysis.arrival_rate: the RW2 Poisson intensity by Laplace, against the exact MLE of a
constant rate, scipy's optimum and finite-difference Hessian of the same log posterior, the
coverage of its band over simulated robots, per-group rates and the one-rate test, partial
exposure, and its input errors and outputs (an ArrivalProfile a scenario file reads, strict JSON).
"""

import dataclasses
import json

import numpy as np
import pytest
from scipy import optimize, stats

from engage.analysis.arrival_rate import (
    KAPPA_GRID,
    PRIOR_SD,
    IntensityEstimate,
    agrees_with_one_rate,
    estimate_by_group,
    estimate_intensity,
)
from engage.system.errors import InputDataError
from engage.world.arrivals import sample_arrivals
from engage.world.scenario import ArrivalProfile
from engage.world.scenario_file import load_scenario, scenario_from_text, scenario_to_toml

WORLD = load_scenario("paper")
DAY = WORLD.time_bounds_h  # (0, 12)
TRUE_TOTAL = WORLD.arrivals.expected_arrivals(*DAY)  # 81.5 a day


def simulate(profile, days, rng, windows=None):
    """Arrival times and days of ``days`` days; ``windows[day]``: that day's watched interval."""
    times, day_of = [], []
    for day in days:
        start, end = (windows or {}).get(day, DAY)
        t = sample_arrivals(profile, start, end, rng)
        times.append(t)
        day_of.append(np.full(t.size, day))
    return np.concatenate(times), np.concatenate(day_of).astype(int)


def flat(rate_per_hour):
    return ArrivalProfile(knots_h=DAY, rates=(rate_per_hour / 60.0,) * 2, rate_unit_s=60.0)


# -- 1. a constant rate ----------------------------------------------------------------------------


def test_a_constant_rate_gives_the_exact_mle_and_a_band_that_covers_it():
    """30 days of 12 h at 6 an hour (~2160 arrivals), 10 robots.

    Under the weak level prior the fitted total is ``(N - mean(f) / PRIOR_SD^2) / days`` whatever
    ``kappa`` (the score equations' sum), so it equals the MLE ``N / days`` to ~1e-3 arrivals a
    day, far inside the MLE's Monte Carlo sd ``sqrt(N) / days`` (~1.5); its interval is the
    Poisson one's width within 10%.
    """
    rate, n_days = 6.0, 30
    grid = np.linspace(*DAY, 97)
    covered, inside = [], 0
    for seed in range(10):
        t, d = simulate(flat(rate), range(1, n_days + 1), np.random.default_rng(seed))
        est = estimate_intensity(t, d, DAY, days=n_days)
        mle = t.size / n_days
        mc_sd = np.sqrt(t.size) / n_days
        assert est.total_per_day.mean == pytest.approx(mle, abs=0.01 * mc_sd)
        width = est.total_per_day.high - est.total_per_day.low
        assert width == pytest.approx(2 * 1.96 * mc_sd, rel=0.10)
        inside += est.total_per_day.contains(rate * 12)
        low, high = est.band(grid)
        covered.append(np.mean((low <= rate) & (rate <= high)))
        assert est.kappa >= 1e3  # a flat rate: a smooth curve (1e4..1e6 over 40 seeds)
        assert est.n_days == n_days and est.n_arrivals == t.size and est.exposure_hours == 360.0
    assert inside >= 8  # 95% intervals: P(fewer than 8 of 10) = 0.012
    assert np.mean(covered) >= 0.9 and np.median(covered) == 1.0


# -- 2. against an independent answer --------------------------------------------------------------


def written_out_log_posterior(est, kappa):
    """The log posterior of the module's docstring, written out again, with its gradient."""
    y, e = est.counts.astype(float), est.exposure_h
    x = est.centres_h
    c = x - x.mean()

    def value(f):
        second = f[:-2] - 2 * f[1:-1] + f[2:]
        level, slope = f.mean(), (c @ f) / (c @ c)
        return (
            np.sum(y * f - e * np.exp(f))
            - 0.5 * kappa * np.sum(second**2)
            - 0.5 * (level**2 + slope**2) / PRIOR_SD**2
        )

    def gradient(f):
        second = f[:-2] - 2 * f[1:-1] + f[2:]
        g = y - e * np.exp(f)
        g[:-2] -= kappa * second
        g[1:-1] += 2 * kappa * second
        g[2:] -= kappa * second
        g -= f.mean() / f.size / PRIOR_SD**2
        g -= (c @ f) / (c @ c) * c / (c @ c) / PRIOR_SD**2
        return g

    return value, gradient


@pytest.mark.parametrize("kappa", [3.0, 300.0])
def test_the_newton_mode_and_laplace_sd_match_scipy_and_finite_differences(kappa):
    t, d = simulate(WORLD.arrivals, range(1, 11), np.random.default_rng(7))
    est = estimate_intensity(t, d, DAY, days=10, bin_minutes=20.0, kappa=kappa)
    assert est.kappa == kappa and est.n_bins == 36
    value, gradient = written_out_log_posterior(est, kappa)
    start = np.full(est.n_bins, np.log(t.size / est.exposure_hours))
    result = optimize.minimize(
        lambda f: -value(f),
        start,
        jac=lambda f: -gradient(f),
        method="BFGS",
        options={"gtol": 1e-9, "maxiter": 10000},
    )
    assert np.max(np.abs(result.x - est.log_rate)) < 1e-6
    step = 1e-5  # the Hessian by central differences of the written-out gradient
    eye = np.eye(est.n_bins)
    hessian = np.stack(
        [
            (gradient(est.log_rate + step * u) - gradient(est.log_rate - step * u)) / (2 * step)
            for u in eye
        ]
    )
    sd = np.sqrt(np.diag(np.linalg.inv(-0.5 * (hessian + hessian.T))))
    np.testing.assert_allclose(est.log_rate_sd, sd, rtol=1e-4)


def test_the_laplace_marginal_likelihood_matches_importance_sampling():
    """Three 4-hour bins of ~270 arrivals each: the Laplace log marginal is within 0.01 of the
    exact one (measured -0.001), estimated by importance sampling from the Laplace Gaussian
    (200000 draws; Monte Carlo error ~1e-3), with the prior written out here."""
    t, d = simulate(WORLD.arrivals, range(1, 11), np.random.default_rng(9))
    kappa = 2.0
    est = estimate_intensity(t, d, DAY, days=10, bin_minutes=240.0, kappa=kappa)
    y, e = est.counts.astype(float), est.exposure_h
    c = est.centres_h - est.centres_h.mean()
    second, level, slope = np.array([1.0, -2.0, 1.0]), np.full(3, 1 / 3), c / (c @ c)
    q = (
        kappa * np.outer(second, second)
        + (np.outer(level, level) + np.outer(slope, slope)) / PRIOR_SD**2
    )
    prior = stats.multivariate_normal(np.zeros(3), np.linalg.inv(q))
    proposal = stats.multivariate_normal(est.log_rate, est.covariance)
    f = proposal.rvs(200_000, random_state=np.random.default_rng(1))
    log_lik = stats.poisson.logpmf(y, e * np.exp(f)).sum(axis=1)
    log_w = log_lik + prior.logpdf(f) - proposal.logpdf(f)
    exact = np.log(np.mean(np.exp(log_w - log_w.max()))) + log_w.max()
    assert est.log_marginal == pytest.approx(exact, abs=0.01)


def test_kappa_is_the_grid_value_of_the_largest_laplace_marginal_likelihood():
    t, d = simulate(WORLD.arrivals, range(1, 11), np.random.default_rng(8))
    chosen = estimate_intensity(t, d, DAY, days=10)
    marginals = [estimate_intensity(t, d, DAY, days=10, kappa=k).log_marginal for k in KAPPA_GRID]
    assert chosen.kappa == KAPPA_GRID[int(np.argmax(marginals))]
    assert chosen.log_marginal == pytest.approx(max(marginals), abs=1e-9)
    assert KAPPA_GRID[0] < chosen.kappa < KAPPA_GRID[-1]  # a curved rate: inside the grid


# -- 3. coverage -----------------------------------------------------------------------------------


def test_the_band_covers_the_paper_worlds_rate_at_most_times():
    """40 robots of 30 days in the paper world (~2450 arrivals each), 97 times of day.

    Measured: 0.956 of the 40 x 97 (robot, time) pairs covered (the shortfall at the profile's
    kinks, 2 h, 7 h and 10 h, which the RW2 prior rounds: 0.68 there); asserted >= 0.90. The
    interval of the arrivals a day covers the true 81.5 for 39 of 40 robots (asserted >= 35).
    """
    grid = np.linspace(*DAY, 97)
    truth = WORLD.arrivals.rate_per_hour(grid)
    covered, totals = [], 0
    for robot in range(40):
        t, d = simulate(WORLD.arrivals, range(1, 31), np.random.default_rng(1000 + robot))
        est = estimate_intensity(t, d, DAY, days=30)
        low, high = est.band(grid)
        covered.append((low <= truth) & (truth <= high))
        totals += est.total_per_day.contains(TRUE_TOTAL)
    share = float(np.mean(covered))
    assert share >= 0.90, share
    assert totals >= 35


# -- 4. per group ----------------------------------------------------------------------------------


def two_positions(rng, factor_b=1.0, n_days=20):
    """Position A mornings of odd days and afternoons of even days, B the other halves.

    Both see the paper's (non-constant) rate, B's times ``factor_b``.
    """
    faster = dataclasses.replace(
        WORLD.arrivals, rates=tuple(r * factor_b for r in WORLD.arrivals.rates)
    )
    morning, afternoon = (0.0, 6.0), (6.0, 12.0)
    times, days, groups = [], [], []
    exposure = {"A": {}, "B": {}}
    for day in range(1, n_days + 1):
        a, b = (morning, afternoon) if day % 2 else (afternoon, morning)
        exposure["A"][day], exposure["B"][day] = [a], [b]
        for name, window, profile in (("A", a, WORLD.arrivals), ("B", b, faster)):
            t = sample_arrivals(profile, *window, rng)
            times.append(t)
            days += [day] * t.size
            groups += [name] * t.size
    return np.concatenate(times), np.array(days), groups, exposure


def test_per_group_estimates_are_each_groups_own_estimate():
    t, d, g, exposure = two_positions(np.random.default_rng(3))
    both = estimate_by_group(t, d, g, exposure, DAY)
    assert list(both) == ["A", "B"]
    mask = np.array(g) == "A"
    alone = estimate_intensity(t[mask], d[mask], DAY, exposure=exposure["A"])
    np.testing.assert_array_equal(both["A"].log_rate, alone.log_rate)
    assert both["A"].exposure_hours == 20 * 6.0 and both["A"].n_days == 20


def test_groups_with_one_rate_agree_and_groups_twice_as_busy_do_not():
    """20 simulated robots with one rate: p-values uniform (KS p > 0.001), at most 4 of 20 below
    0.05 (P = 0.016 for a level-0.05 test). Twice the rate at B: p at its floor for every robot.
    """
    p_same = []
    for robot in range(20):
        t, d, g, exposure = two_positions(np.random.default_rng(100 + robot))
        check = agrees_with_one_rate(estimate_by_group(t, d, g, exposure, DAY), n_sim=500)
        p_same.append(check.p_value)
        assert check.dof > 0
    assert sum(p < 0.05 for p in p_same) <= 4
    assert stats.kstest(p_same, "uniform").pvalue > 0.001
    for robot in range(3):
        t, d, g, exposure = two_positions(np.random.default_rng(200 + robot), factor_b=2.0)
        check = agrees_with_one_rate(estimate_by_group(t, d, g, exposure, DAY), n_sim=500)
        assert check.p_value == pytest.approx(1 / 501) and check.agrees is False
        assert check.ratio_to_common["B"] / check.ratio_to_common["A"] == pytest.approx(2, rel=0.15)
        assert json.loads(json.dumps(check.to_json(), allow_nan=False))["agrees"] is False


def test_groups_never_watched_in_the_same_hours_cannot_be_told_apart():
    rng = np.random.default_rng(4)
    t_a, d_a = simulate(WORLD.arrivals, range(1, 11), rng, {d: (0.0, 6.0) for d in range(1, 11)})
    t_b, d_b = simulate(WORLD.arrivals, range(1, 11), rng, {d: (6.0, 12.0) for d in range(1, 11)})
    exposure = {
        "A": {d: (0.0, 6.0) for d in range(1, 11)},
        "B": {d: (6.0, 12.0) for d in range(1, 11)},
    }
    estimates = estimate_by_group(
        np.concatenate([t_a, t_b]),
        np.concatenate([d_a, d_b]),
        ["A"] * t_a.size + ["B"] * t_b.size,
        exposure,
        DAY,
    )
    check = agrees_with_one_rate(estimates)
    assert check.agrees is None and np.isnan(check.p_value) and check.dof == 0


# -- 5. partial exposure ---------------------------------------------------------------------------


def test_days_watched_half_the_hours_bias_nothing():
    """Days 16-30 watched only 6-12 h, 20 robots: the mean total a day is the truth within 3
    Monte Carlo sds (measured 80.74 against 81.5, sd 0.48; over 200 robots -0.03 +/- 0.15), and
    the band covers the rate at >= 0.9 of (robot, time) pairs (measured 0.947); counting those
    days as whole days would put the total 28% low.
    """
    grid = np.linspace(*DAY, 49)
    truth = WORLD.arrivals.rate_per_hour(grid)
    half = {day: (6.0, 12.0) for day in range(16, 31)}
    totals, covered = [], []
    for robot in range(20):
        t, d = simulate(WORLD.arrivals, range(1, 31), np.random.default_rng(500 + robot), half)
        est = estimate_intensity(t, d, DAY, days=30, exposure=half)
        assert est.exposure_hours == pytest.approx(15 * 12 + 15 * 6)
        totals.append(est.total_per_day.mean)
        low, high = est.band(grid)
        covered.append((low <= truth) & (truth <= high))
        assert t.size / 30 < 0.85 * TRUE_TOTAL  # the naive count per day
    sd = np.std(totals, ddof=1) / np.sqrt(len(totals))
    assert abs(np.mean(totals) - TRUE_TOTAL) < 3 * sd
    assert np.mean(covered) >= 0.9


def test_a_group_seen_only_in_the_afternoon_gets_the_afternoon_rate():
    afternoon = {day: (6.0, 12.0) for day in range(1, 31)}
    t, d = simulate(WORLD.arrivals, range(1, 31), np.random.default_rng(11), afternoon)
    (est,) = estimate_by_group(t, d, ["cinema"] * t.size, {"cinema": afternoon}, DAY).values()
    seen = np.linspace(6.5, 11.5, 21)
    low, high = est.band(seen)
    truth = WORLD.arrivals.rate_per_hour(seen)
    assert np.mean((low <= truth) & (truth <= high)) >= 0.9
    assert np.all(est.exposure_h[est.centres_h < 6.0] == 0)
    assert np.all(est.counts[est.centres_h < 6.0] == 0)
    # the morning was never watched: the prior alone speaks there, with a much wider band
    assert est.log_rate_sd[0] > 5 * est.log_rate_sd[est.centres_h > 6.0].max()


def test_an_arrival_at_the_end_of_its_interval_counts_in_a_watched_bin():
    est = estimate_intensity(
        [11.0, 12.5, 12.0], [1, 1, 2], (10.0, 22.0), exposure={1: [(10.0, 12.5)], 2: [(12.0, 13.0)]}
    )
    assert est.n_arrivals == 3
    assert np.all(est.exposure_h[est.counts > 0] > 0)


def test_no_arrivals_give_a_low_median_and_the_priors_wide_band():
    """What the docstring promises of a robot that saw nobody: n_arrivals 0, a low median, and
    a band and total's interval wide (the Laplace approximation rests on the prior: its upper
    end is far above the exact Poisson bound ``3.7 / 30`` a day); the one-rate check still reads
    the zero counts against another group's.
    """
    est = estimate_intensity([], [], (10.0, 22.0), days=30)
    assert est.n_arrivals == 0 and est.exposure_hours == 360.0
    assert est.total_per_day.mean < 0.05 < 3.7 / 30 < est.total_per_day.high
    assert np.all(est.median_per_hour < 0.01)
    t, d = simulate(flat(6.0), range(1, 31), np.random.default_rng(2))
    busy = estimate_intensity(t, d, DAY, days=30)
    empty = estimate_intensity([], [], DAY, days=30)
    assert agrees_with_one_rate({"busy": busy, "empty": empty}, n_sim=200).agrees is False


# -- 6. input errors, profiles, JSON, draws --------------------------------------------------------

T, D = [11.0, 12.0, 15.0], [1, 1, 2]
ERRORS = {
    "time outside the day": (
        dict(arrival_h=[11.0, 12.0, 23.0]),
        r"arrival_h\[2\] = 23\.0: must be a time of day in \[10, 22\]",
    ),
    "time NaN": (dict(arrival_h=[11.0, float("nan"), 15.0]), r"arrival_h\[1\] = nan"),
    "time text": (dict(arrival_h=[11.0, "noon", 15.0]), r"arrival_h\[1\] = 'noon'"),
    "day 0": (dict(arrival_day=[0, 1, 2]), r"arrival_day\[0\] = 0: must be an integer >= 1"),
    "day not an integer": (dict(arrival_day=[1, 1.5, 2]), r"arrival_day\[1\] = 1\.5"),
    "one day per time": (dict(arrival_day=[1, 2]), r"arrival_day: 2 values for 3 arrival times"),
    "day reversed": (dict(time_bounds_h=(22.0, 10.0)), r"time_bounds_h = \(22\.0, 10\.0\)"),
    "bin size": (dict(bin_minutes=0), r"bin_minutes = 0: must be a positive number"),
    "level": (dict(level=1.5), r"level = 1\.5: must be a number in \(0, 1\)"),
    "kappa": (dict(kappa=-1.0), r"kappa = -1\.0: must be a positive number"),
    "seed": (dict(seed=-1), r"seed = -1: must be an integer >= 0"),
    "days": (dict(days=0), r"days = 0: must be an integer >= 1"),
    "interval reversed": (
        dict(exposure={2: [(16.0, 14.0)]}),
        r"exposure\[2\]\[0\] = \(16\.0, 14\.0\): must be a pair \(low, high\) of numbers in "
        r"\[10, 22\] with low < high",
    ),
    "interval outside the day": (
        dict(exposure={2: (8.0, 16.0)}),
        r"exposure\[2\]\[0\] = \(8\.0, 16\.0\)",
    ),
    "intervals overlap": (
        dict(exposure={2: [(10.0, 16.0), (15.0, 18.0)]}),
        r"exposure\[2\] = .*: intervals overlap",
    ),
    "exposure of a day not open": (
        dict(days=[1, 2], exposure={3: (10.0, 12.0)}),
        r"exposure\[3\]: must be a day of days = \[1, 2\]",
    ),
    "arrival on a day not open": (
        dict(arrival_day=[1, 1, 5], days=3),
        r"arrival_day\[2\] = 5: a day with no exposure; must be a day watched \(1\.\.3\)",
    ),
    "arrival outside its day's exposure": (
        dict(days=2, exposure={2: [(10.0, 14.0)]}),
        r"arrival_h\[2\] = 15\.0 on day 2: outside exposure \[\(10\.0, 14\.0\)\]",
    ),
    "nothing watched": (
        dict(arrival_h=[], arrival_day=[], exposure={1: []}),
        r"exposure: 0 hours watched",
    ),
}


@pytest.mark.parametrize("change", ERRORS.values(), ids=ERRORS.keys())
def test_input_errors_name_the_field_the_value_and_what_is_valid(change):
    arguments, message = change
    given = dict(arrival_h=T, arrival_day=D, time_bounds_h=(10.0, 22.0)) | arguments
    with pytest.raises(InputDataError, match=message):
        estimate_intensity(**given)


def test_group_errors_name_the_group():
    exposure = {"A": [1], "B": {2: [(10.0, 14.0)]}}
    with pytest.raises(
        InputDataError, match=r"group\[1\] = 'C': must be a group of exposure_by_group \('A', 'B'\)"
    ):
        estimate_by_group(T, D, ["A", "C", "B"], exposure, (10.0, 22.0))
    with pytest.raises(
        InputDataError, match=r"arrival_h\[2\] = 15\.0 on day 2: outside group 'B''s exposure"
    ):
        estimate_by_group(T, D, ["A", "A", "B"], exposure, (10.0, 22.0))
    with pytest.raises(
        InputDataError, match=r"arrival_day\[1\] = 1: a day with no exposure group 'B'"
    ):
        estimate_by_group(T, D, ["A", "B", "B"], exposure, (10.0, 22.0))
    with pytest.raises(InputDataError, match=r"group: 2 labels for 3 arrival times"):
        estimate_by_group(T, D, ["A", "B"], exposure, (10.0, 22.0))


def test_one_rate_check_errors():
    est = estimate_intensity(T, D, (10.0, 22.0))
    with pytest.raises(InputDataError, match=r"two or more groups"):
        agrees_with_one_rate({"A": est})
    other = estimate_intensity(T, D, (10.0, 22.0), bin_minutes=30.0)
    with pytest.raises(InputDataError, match=r"estimates\['B'\]: its bins differ"):
        agrees_with_one_rate({"A": est, "B": other})
    with pytest.raises(InputDataError, match=r"alpha = 0: must be a number in \(0, 1\)"):
        agrees_with_one_rate({"A": est, "B": est}, alpha=0)


def test_rates_at_times_outside_the_day_are_refused():
    est = estimate_intensity(T, D, (10.0, 22.0))
    with pytest.raises(
        InputDataError, match=r"time_h = 23\.0: must be a number of hours in \[10, 22\]"
    ):
        est.rate_per_hour([12.0, 23.0])
    with pytest.raises(InputDataError, match=r"time_h = 9\.0"):
        est.band(9.0)


@pytest.fixture(scope="module")
def paper_estimate():
    t, d = simulate(WORLD.arrivals, range(1, 31), np.random.default_rng(21))
    return estimate_intensity(t, d, DAY, days=30)


def test_the_arrival_profile_has_the_estimates_rates_and_a_scenario_file_reads_it(paper_estimate):
    est = paper_estimate
    profile = est.as_arrival_profile(rate_unit_s=30.0)
    assert profile.knots_h == (DAY[0], *est.centres_h.tolist(), DAY[1])
    knots = np.asarray(profile.knots_h)
    np.testing.assert_allclose(profile.rate_per_hour(knots), est.rate_per_hour(knots), rtol=1e-12)
    fine = np.linspace(*DAY, 1001)
    np.testing.assert_allclose(profile.rate_per_hour(fine), est.rate_per_hour(fine), rtol=1e-12)
    assert profile.expected_arrivals(*DAY) == pytest.approx(est.total_per_day.mean, rel=1e-12)
    world = dataclasses.replace(WORLD, arrivals=profile)
    back = scenario_from_text(scenario_to_toml(world))
    assert back.arrivals == profile
    np.testing.assert_allclose(
        est.rate_per_hour(fine), WORLD.arrivals.rate_per_hour(fine), rtol=0.35
    )


def test_to_json_is_strict_json(paper_estimate):
    text = json.dumps(paper_estimate.to_json(), allow_nan=False)
    data = json.loads(text)
    assert data["rate_per_hour"] == paper_estimate.median_per_hour.tolist()
    assert data["n_arrivals"] == paper_estimate.n_arrivals and data["rate"] == "posterior median"
    assert (
        data["total_per_day"]["ci_low"]
        < data["total_per_day"]["value"]
        < data["total_per_day"]["ci_high"]
    )
    assert len(data["bin_edges_h"]) == paper_estimate.n_bins + 1 == 49


def test_draws_follow_the_laplace_posterior(paper_estimate):
    """4000 draws: the log draws' mean within 4 Monte Carlo sds of the mode, their sds within 5%."""
    est = paper_estimate
    draws = est.draw(4000, np.random.default_rng(5))
    assert draws.shape == (4000, est.n_bins) and np.all(draws > 0)
    np.testing.assert_array_equal(est.draw(10, 5), est.draw(10, np.random.default_rng(5)))
    logs = np.log(draws)
    assert np.all(np.abs(logs.mean(axis=0) - est.log_rate) < 4 * est.log_rate_sd / np.sqrt(4000))
    np.testing.assert_allclose(logs.std(axis=0), est.log_rate_sd, rtol=0.05)
    assert isinstance(est, IntensityEstimate) and est.covariance.flags.writeable is False
