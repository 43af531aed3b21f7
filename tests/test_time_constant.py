"""engage.time_constant: the exponential fit with its asymptote or its start fixed (the readings
of "fit an exponential to the learning curve" the paper leaves open), against scipy directly."""

import numpy as np
import pytest
from scipy import optimize

from engage.time_constant import bootstrap_time_constant, fit_time_constant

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
