"""The automatic bandwidth: truncated kernel moments, clustered variance, the MSE minimiser."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

from engage.ope.bandwidth import (
    bandwidth_grid,
    clustered_variance,
    select_bandwidth,
    truncated_moments,
)
from engage.ope.smoothing import kernel
from engage.system.errors import ConfigError


@pytest.mark.parametrize("name", ["gaussian", "epanechnikov"])
@pytest.mark.parametrize("centre", [0.0, 0.05, 1.0, 2.5, 4.97, 5.0])
def test_truncated_moments_match_quadrature(name, centre):
    h = 0.2
    lo, hi = (0.0 - centre) / h, (5.0 - centre) / h
    if name == "epanechnikov":
        lo, hi = max(lo, -1.0), min(hi, 1.0)
    else:
        lo, hi = max(lo, -12.0), min(hi, 12.0)
    mass = integrate.quad(lambda u: kernel(u, name), lo, hi)[0]
    m1 = integrate.quad(lambda u: u * kernel(u, name), lo, hi)[0] / mass
    m2 = integrate.quad(lambda u: u * u * kernel(u, name), lo, hi)[0] / mass
    mu1, mu2 = truncated_moments(np.array([centre]), h, (0.0, 5.0), name)
    assert mu1[0, 0] == pytest.approx(m1, abs=1e-9)
    assert mu2[0, 0] == pytest.approx(m2, abs=1e-9)


def test_moments_broadcast_over_a_bandwidth_grid():
    grid = bandwidth_grid(5.0, 4)
    mu1, mu2 = truncated_moments(np.zeros((2, 3)), grid, (0.0, 5.0), "gaussian")
    assert mu1.shape == mu2.shape == (4, 2, 3)
    with pytest.raises(ConfigError, match="kernel = 'box'"):
        truncated_moments(np.zeros(1), 0.1, (0.0, 5.0), "box")


def test_clustered_variance_is_the_sandwich():
    rng = np.random.default_rng(0)
    day = np.repeat(np.arange(8), 5)
    x = rng.random(40)
    sums = np.array([x[day == d].sum() for d in range(8)])
    expected = np.sum((sums - 5 * x.mean()) ** 2) / 40**2
    assert clustered_variance(x, day) == pytest.approx(expected, rel=1e-12)
    two = clustered_variance(np.stack([x, 2 * x], axis=1), day)
    np.testing.assert_allclose(two, [expected, 4 * expected], rtol=1e-12)


def test_select_bandwidth_minimises_bias_squared_plus_variance():
    grid = np.array([0.1, 0.2, 0.4, 0.8])
    bias = 0.1 * grid**2
    variance = 1e-5 / grid
    mse = bias**2 + variance
    assert select_bandwidth(grid, bias, variance) == grid[np.argmin(mse)]
    assert select_bandwidth(grid, bias, np.array([np.nan, 1, 1, 1])) == 0.2
