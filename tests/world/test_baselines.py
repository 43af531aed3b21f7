import numpy as np
import pytest
from scipy import integrate

from engage.world.baselines import (
    arrivals_per_day_expected,
    optimal_expected,
    quadrature,
    random_expected,
)


def test_paper_anchors(paper_world):
    assert 0.12 <= random_expected(paper_world) <= 0.14
    assert 0.595 <= optimal_expected(paper_world) <= 0.625
    assert 75 <= arrivals_per_day_expected(paper_world) <= 85


def test_quadrature_integrates_polynomials_exactly():
    x, w = quadrature(0.0, 3.0, panels=4, breaks=(1.1,))
    assert w.sum() == pytest.approx(3.0)
    assert w @ x**5 == pytest.approx(3.0**6 / 6)


@pytest.mark.filterwarnings("ignore::scipy.integrate.IntegrationWarning")
def test_random_expected_against_scipy_dblquad(paper_world):
    lam = paper_world.arrivals.rate_per_hour
    total = integrate.quad(lam, 0, 12, points=paper_world.arrivals.knots_h[1:-1], limit=200)[0]
    value = 0.0
    for k in range(3):
        inner = integrate.dblquad(
            lambda d, t, k=k: lam(t) * paper_world.probability(k, t, d) / 5.0,
            0,
            12,
            0,
            5,
            epsabs=1e-11,
            epsrel=1e-11,
        )[0]
        value += inner / 3
    assert random_expected(paper_world) == pytest.approx(value / total, abs=1e-7)


def test_optimal_expected_against_dense_grid(paper_world):
    t = np.linspace(0, 12, 240001)
    lam = paper_world.arrivals.rate_per_hour(t)
    d = np.linspace(0, 5, 2001)
    best = np.max([paper_world.surface(k, t[::100], d).max(axis=1) for k in range(3)], axis=0)
    brute = np.trapezoid(np.interp(t, t[::100], best) * lam, t) / np.trapezoid(lam, t)
    assert optimal_expected(paper_world) == pytest.approx(brute, abs=2e-4)
