"""engage.ope.smoothing: kernels, their moments and the boundary-corrected weight, by quadrature."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from engage.ope.smoothing import (
    KERNELS,
    boundary_mass,
    kernel,
    kernel_moments,
    smoothed_weight,
)
from engage.system.errors import ConfigError

BOUNDS = (0.5, 3.0)  # a distance domain D = [lo, hi] in metres
LO, HI = BOUNDS
BANDWIDTHS = (0.05, 0.2, 0.5, 1.0, 3.0)  # from far narrower than D to wider than it


def _centres(h: float) -> list[float]:
    """Centres at both ends, within h of them, and inside (kept in D when h is wide)."""
    raw = [LO, LO + 0.3 * h, LO + h, 0.5 * (LO + HI), HI - 0.7 * h, HI - 1e-9, HI]
    return sorted({min(max(c, LO), HI) for c in raw})


def _breaks(c: float, h: float, name: str) -> list[float]:
    """Points where the integrand bends (the kernel's peak and, Epanechnikov, its support)."""
    points = [c] if name == "gaussian" else [c - h, c, c + h]
    return [p for p in points if LO < p < HI]


def _quad(f, c, h, name):
    value, _ = integrate.quad(f, LO, HI, points=_breaks(c, h, name) or None, limit=200)
    return value


@pytest.mark.parametrize("name", KERNELS)
def test_kernels_are_densities_with_the_stated_moments(name):
    support = (-np.inf, np.inf) if name == "gaussian" else (-1.0, 1.0)
    mass, _ = integrate.quad(lambda u: float(kernel(u, name)), *support)
    kappa2_quad, _ = integrate.quad(lambda u: u * u * float(kernel(u, name)), *support)
    rough_quad, _ = integrate.quad(lambda u: float(kernel(u, name)) ** 2, *support)
    kappa2, roughness = kernel_moments(name)
    assert mass == pytest.approx(1.0, abs=1e-10)
    assert kappa2 == pytest.approx(kappa2_quad, rel=1e-10)
    assert roughness == pytest.approx(rough_quad, rel=1e-10)


def test_kernel_values():
    assert kernel(0.0, "gaussian") == pytest.approx(1 / math.sqrt(2 * math.pi), rel=1e-15)
    assert kernel(1.0, "gaussian") == pytest.approx(math.exp(-0.5) / math.sqrt(2 * math.pi))
    np.testing.assert_array_equal(
        kernel([-1.5, -1.0, 0.0, 0.5, 1.0, 1.5], "epanechnikov"),
        [0.0, 0.0, 0.75, 0.5625, 0.0, 0.0],
    )
    assert kernel(np.zeros((2, 3)), "gaussian").shape == (2, 3)
    assert kernel_moments("gaussian") == (1.0, 1 / (2 * math.sqrt(math.pi)))


@pytest.mark.parametrize("name", KERNELS)
@pytest.mark.parametrize("h", BANDWIDTHS)
def test_boundary_mass_matches_quadrature(name, h):
    for c in _centres(h):
        expected = _quad(lambda d, c=c: float(kernel((d - c) / h, name)) / h, c, h, name)
        assert float(boundary_mass(c, h, BOUNDS, name)) == pytest.approx(expected, abs=1e-10)


@pytest.mark.parametrize("name", KERNELS)
@pytest.mark.parametrize("h", BANDWIDTHS)
def test_smoothed_weight_integrates_to_one_over_the_domain(name, h):
    for c in _centres(h):
        total = _quad(lambda d, c=c: float(smoothed_weight(d, c, h, BOUNDS, name)), c, h, name)
        assert total == pytest.approx(1.0, abs=1e-9), (c, h)


@pytest.mark.parametrize("name", KERNELS)
def test_the_plain_kernel_loses_half_its_mass_at_an_edge(name):
    h = 0.05
    assert float(boundary_mass(LO, h, BOUNDS, name)) == pytest.approx(0.5, abs=1e-12)
    assert float(boundary_mass(HI, h, BOUNDS, name)) == pytest.approx(0.5, abs=1e-12)
    d = np.array([LO, LO + 0.5 * h])
    np.testing.assert_allclose(
        smoothed_weight(d, LO, h, BOUNDS, name), 2 * kernel((d - LO) / h, name) / h, rtol=1e-12
    )


@pytest.mark.parametrize("h", [0.02, 0.1, 0.2])
def test_far_inside_the_domain_the_weight_is_the_plain_kernel(h):
    d = np.linspace(LO, HI, 41)
    # Gaussian: c +- 5h inside D, so M_h(c) = Phi(>=5) - Phi(<=-5) is within 6e-7 of 1.
    c = LO + 5 * h + 0.01
    plain = kernel((d - c) / h, "gaussian") / h
    np.testing.assert_allclose(smoothed_weight(d, c, h, BOUNDS, "gaussian"), plain, rtol=6e-7)
    # Epanechnikov: c +- h inside D, so M_h(c) = 1 exactly.
    c = LO + h
    plain = kernel((d - c) / h, "epanechnikov") / h
    np.testing.assert_array_equal(smoothed_weight(d, c, h, BOUNDS, "epanechnikov"), plain)


def test_broadcasting_over_distances_centres_and_bandwidths():
    d = np.linspace(LO, HI, 5)[:, None]  # 5 x 1
    c = np.array([LO, 1.0, HI])  # 3
    h = np.array([0.1, 0.3, 1.0])  # 3, one per centre
    w = smoothed_weight(d, c, h, BOUNDS, "gaussian")
    assert w.shape == (5, 3)
    for j in range(3):
        np.testing.assert_allclose(
            w[:, j], smoothed_weight(d[:, 0], c[j], h[j], BOUNDS, "gaussian"), rtol=1e-15
        )
    masses = boundary_mass(c, h[:, None], BOUNDS, "epanechnikov")  # 3 bandwidths x 3 centres
    assert masses.shape == (3, 3)
    assert masses[0, 1] == 1.0 and masses[0, 0] == 0.5


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: kernel(0.0, "box"), r"name = 'box' is not a kernel; choose one of 'gaussian'"),
        (lambda: kernel_moments("cosine"), r"name = 'cosine' is not a kernel"),
        (
            lambda: smoothed_weight(1.0, 1.0, 0.0, BOUNDS, "gaussian"),
            r"bandwidth: 1 of 1 values are not finite and > 0 \(e.g. 0.0\)",
        ),
        (
            lambda: boundary_mass([1.0, 1.0], [0.1, np.inf], BOUNDS, "gaussian"),
            r"bandwidth: .*a bandwidth must be a finite number > 0",
        ),
        (
            lambda: boundary_mass(1.0, -0.1, BOUNDS, "epanechnikov"),
            r"bandwidth: .*\(e.g. -0.1\)",
        ),
        (
            lambda: smoothed_weight(1.0, 1.0, 0.1, (3.0, 0.5), "gaussian"),
            r"bounds = \(3.0, 0.5\) must be a pair \(lo, hi\) of finite numbers, lo < hi",
        ),
        (
            lambda: smoothed_weight(1.0, 1.0, 0.1, (0.0, np.inf), "gaussian"),
            r"bounds = .* must be a pair \(lo, hi\)",
        ),
        (lambda: boundary_mass(1.0, 0.1, (1.0,), "gaussian"), r"bounds = \(1.0,\) must be a pair"),
        (
            lambda: smoothed_weight([1.0, 3.5], 1.0, 0.1, BOUNDS, "gaussian"),
            r"d: 1 of 2 values lie outside the domain \[0.5, 3.0\] \(e.g. 3.5\)",
        ),
        (
            lambda: boundary_mass(np.nan, 0.1, BOUNDS, "gaussian"),
            r"centre: 1 of 1 values lie outside the domain",
        ),
    ],
)
def test_bad_inputs_raise_config_errors_naming_the_argument(call, match):
    with pytest.raises(ConfigError, match=match):
        call()
