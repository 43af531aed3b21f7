"""engage.analysis.time_constant: the exponential fit with its asymptote or its start fixed (the
readings of "fit an exponential to the learning curve" the paper leaves open), against scipy
directly."""

import numpy as np
import pytest
from scipy import optimize

from engage.analysis.time_constant import (
    bootstrap_time_constant,
    fit_time_constant,
    per_replicate_time_constants,
    tau_reaching,
)
from engage.system.errors import InputDataError

DAYS = np.arange(1, 61, dtype=float)
TRUE = {"r_inf": 0.48, "r_1": 0.18, "tau": 7.0}
CURVE = TRUE["r_inf"] - (TRUE["r_inf"] - TRUE["r_1"]) * np.exp(-(DAYS - 1) / TRUE["tau"])


@pytest.mark.parametrize(
    "fixed",
    [{}, {"r_inf": 0.48}, {"r_1": 0.18}, {"r_inf": 0.48, "r_1": 0.18}],
    ids=["free", "asymptote fixed", "start fixed", "both fixed"],
)
def test_a_noise_free_curve_gives_its_time_constant_whatever_is_fixed(fixed):
    fit = fit_time_constant(DAYS, CURVE, **fixed)
    assert fit.ok
    assert fit.tau_days == pytest.approx(7.0, abs=1e-6)
    assert fit.r_inf == pytest.approx(0.48, abs=1e-8) and fit.r_1 == pytest.approx(0.18, abs=1e-8)
    if "r_inf" in fixed:
        assert fit.r_inf == fixed["r_inf"]  # held, not refitted


def _scipy_fit(days, rates, r_inf=None, r_1=None):
    """The same least squares written out with scipy alone (an independent answer)."""

    def model(d, *p):
        p = list(p)
        a = r_inf if r_inf is not None else p.pop(0)
        b = r_1 if r_1 is not None else p.pop(0)
        return a - (a - b) * np.exp(-(d - 1) / p[0])

    p0 = [v for v, f in ((0.5, r_inf), (0.2, r_1)) if f is None] + [5.0]
    params, _ = optimize.curve_fit(
        model, days, rates, p0=p0, maxfev=100000, ftol=1e-15, xtol=1e-15, gtol=1e-15
    )
    return params[-1]


@pytest.mark.parametrize(
    "fixed",
    [{}, {"r_inf": 0.52}, {"r_inf": 0.61}, {"r_1": 0.13}, {"r_inf": 0.52, "r_1": 0.13}],
    ids=["free", "ceiling 0.52", "optimum 0.61", "start at random", "both"],
)
def test_a_noisy_curve_matches_scipy_written_out(fixed):
    rng = np.random.default_rng(3)
    rates = CURVE + rng.normal(0, 0.01, DAYS.size)
    fit = fit_time_constant(DAYS, rates, **fixed)
    assert fit.ok
    assert fit.tau_days == pytest.approx(_scipy_fit(DAYS, rates, **fixed), rel=1e-5)


def test_a_higher_fixed_asymptote_gives_a_longer_time_constant():
    taus = [fit_time_constant(DAYS, CURVE, r_inf=r).tau_days for r in (0.48, 0.52, 0.56, 0.6)]
    assert all(a < b for a, b in zip(taus, taus[1:], strict=False)), taus


def test_the_flatness_test_counts_the_free_parameters():
    rng = np.random.default_rng(0)
    noise = 0.13 + rng.normal(0, 0.01, DAYS.size)
    assert fit_time_constant(DAYS, noise).status == "flat"
    assert fit_time_constant(DAYS, noise, r_1=0.13).status == "flat"  # 1 and n - 2 df
    both = fit_time_constant(DAYS, CURVE + rng.normal(0, 0.01, DAYS.size), r_inf=0.48, r_1=0.18)
    assert np.isnan(both.p_flat)  # nothing left to test the constant against
    assert both.ok and both.tau_days == pytest.approx(7.0, rel=0.05)


def test_the_bootstrap_holds_a_fixed_asymptote_in_every_resample():
    rng = np.random.default_rng(1)
    rates = rng.binomial(80, CURVE, size=(60, DAYS.size)) / 80
    free = bootstrap_time_constant(DAYS, rates, n_boot=100)
    held = bootstrap_time_constant(DAYS, rates, n_boot=100, r_inf=0.48)
    assert held.fit.r_inf == 0.48
    for est in (free, held):
        assert est.tau_days.low < 7.0 < est.tau_days.high
    assert held.tau_days.high - held.tau_days.low < free.tau_days.high - free.tau_days.low


# -- per-replicate fits and the bound a reported point puts on tau ----------------------------


def test_per_replicate_fits_recover_each_replicates_constant_and_skip_flat_rows():
    taus = np.array([2.0, 5.0, 11.0])
    rates = np.stack([0.5 - 0.3 * np.exp(-(DAYS - 1) / t) for t in taus] + [np.full(60, 0.2)])
    got = per_replicate_time_constants(DAYS, rates)
    np.testing.assert_allclose(got[:3], taus, rtol=1e-6)
    assert np.isnan(got[3])  # a flat robot has no time constant


def test_per_replicate_fits_take_the_fixed_asymptote():
    rates = np.stack([0.5 - 0.3 * np.exp(-(DAYS - 1) / 4.0)] * 2)
    got = per_replicate_time_constants(DAYS, rates, r_inf=0.5)
    np.testing.assert_allclose(got, 4.0, rtol=1e-6)


def test_per_replicate_fits_refuse_a_matrix_of_the_wrong_width():
    with pytest.raises(InputDataError, match=r"rates has shape \(2, 5\).*60 columns"):
        per_replicate_time_constants(DAYS, np.zeros((2, 5)))


@pytest.mark.parametrize(("day", "level"), [(30, 0.5), (20, 0.455), (2, 0.2), (61, 0.519)])
def test_tau_reaching_puts_the_curve_exactly_at_the_level(day, level):
    tau = tau_reaching(day, level, r_1=0.18, r_inf=0.52)
    curve = 0.52 - 0.34 * np.exp(-(day - 1) / tau)
    assert curve == pytest.approx(level, abs=1e-12)
    # and r(day) falls as tau grows: a larger tau is below the level
    assert 0.52 - 0.34 * np.exp(-(day - 1) / (1.01 * tau)) < level


def test_tau_reaching_edges_and_errors():
    assert tau_reaching(30, 0.18, 0.18, 0.52) == float("inf")
    assert tau_reaching(30, 0.52, 0.18, 0.52) == 0.0
    with pytest.raises(InputDataError, match=r"day = 1: must be > 1"):
        tau_reaching(1, 0.3, 0.18, 0.52)
    with pytest.raises(InputDataError, match=r"r_1 = 0.6, r_inf = 0.52: the curve must rise"):
        tau_reaching(10, 0.3, 0.6, 0.52)
