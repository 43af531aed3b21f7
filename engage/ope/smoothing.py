"""Kernel smoothing of a deterministic target distance over the bounded distance domain.

A strategy that chooses its distance deterministically (the mean branch, the oracle) puts a point
mass at ``c``; a logged distance ``d`` drawn from a density almost never equals ``c``, so the
importance weight ``pi_e / pi_b`` does not exist. Kallus & Zhou ("Policy Evaluation and
Optimization with Continuous Treatments", AISTATS 2018) smooth the point mass with a kernel
``K_h(u) = K(u / h) / h`` and weight a trial by ``K_h(d - c) / pi_b(d)``; Open Bandit Pipeline's
``KernelizedInverseProbabilityWeighting`` and its siblings do exactly that, with the plain kernel.

On a bounded domain ``D = [lo, hi]`` the plain kernel loses the mass that falls outside ``D``,
where no trial can be: for a target at an edge, half of it, so the estimate is biased towards 0 by
up to half. What to use when:

* :func:`smoothed_weight` -- the kernel renormalised over ``D``, ``K_h(d - c) / M_h(c)``: a proper
  density on ``D`` for every ``c`` in ``D``. Use it for the distance part of an importance weight
  (divide by the logging density ``pi_b(d)`` afterwards). Far from the edges it is the plain
  kernel.
* :func:`kernel` -- the plain kernel ``K(u)``, for the unnormalised weights of Open Bandit Pipeline.
* :func:`boundary_mass` -- ``M_h(c)``, the share of ``K_h(. - c)`` inside ``D``, in closed form.
* :func:`kernel_moments` -- ``int u^2 K`` and ``int K^2``, the constants of a bandwidth rule.

The kernels are the Gaussian and the Epanechnikov (:data:`KERNELS`). Renormalising removes the
edge's loss of mass, not all of its bias: within ``h`` of an edge the renormalised kernel is
one-sided, so the smoothing bias there is of order ``h`` rather than ``h^2``.

Example:
    >>> round(float(smoothed_weight(0.0, 0.0, 0.5, (0.0, 4.0), "gaussian")), 4)  # 2 phi(0) / h
    1.5958
    >>> round(float(kernel(0.0, "gaussian") / 0.5), 4)  # the plain kernel: half of it
    0.7979
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr

from engage.system.errors import ConfigError

__all__ = [
    "KERNELS",
    "boundary_mass",
    "kernel",
    "kernel_moments",
    "smoothed_weight",
]

#: The kernels :func:`kernel` knows, by name.
KERNELS: tuple[str, ...] = ("gaussian", "epanechnikov")

_SQRT_2PI = math.sqrt(2.0 * math.pi)


def _check_name(name: str) -> None:
    if name not in KERNELS:
        valid = ", ".join(repr(k) for k in KERNELS)
        raise ConfigError(f"name = {name!r} is not a kernel; choose one of {valid}")


def _bandwidth(bandwidth: ArrayLike) -> NDArray[np.float64]:
    try:
        h = np.asarray(bandwidth, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"bandwidth: cannot be read as numbers ({err})") from err
    bad = ~(np.isfinite(h) & (h > 0))
    if bad.any():
        first = float(h.reshape(-1)[int(np.argmax(bad.reshape(-1)))])
        raise ConfigError(
            f"bandwidth: {int(bad.sum())} of {h.size} values are not finite and > 0 "
            f"(e.g. {first!r}); a bandwidth must be a finite number > 0"
        )
    return h


def _bounds(bounds: tuple[float, float]) -> tuple[float, float]:
    try:
        lo, hi = (float(b) for b in bounds)
    except (TypeError, ValueError) as err:
        raise ConfigError(
            f"bounds = {bounds!r} must be a pair (lo, hi) of finite numbers, lo < hi"
        ) from err
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ConfigError(f"bounds = {bounds!r} must be a pair (lo, hi) of finite numbers, lo < hi")
    return lo, hi


def _in_domain(name: str, values: ArrayLike, lo: float, hi: float) -> NDArray[np.float64]:
    try:
        x = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{name}: cannot be read as numbers ({err})") from err
    bad = ~((x >= lo) & (x <= hi))  # NaN is bad too
    if bad.any():
        first = float(x.reshape(-1)[int(np.argmax(bad.reshape(-1)))])
        raise ConfigError(
            f"{name}: {int(bad.sum())} of {x.size} values lie outside the domain [{lo}, {hi}] "
            f"(e.g. {first!r}); distances must lie in the bounds"
        )
    return x


def _cdf(u: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    """The kernel's distribution function ``int_{-inf}^u K``."""
    if name == "gaussian":
        return ndtr(u)
    v = np.clip(u, -1.0, 1.0)
    return 0.5 + v * (0.75 - 0.25 * v * v)


def kernel(u: ArrayLike, name: str) -> NDArray[np.float64]:
    """The standard kernel density ``K(u)``.

    Gaussian ``K(u) = exp(-u^2 / 2) / sqrt(2 pi)``; Epanechnikov ``K(u) = 3/4 (1 - u^2)`` on
    ``|u| <= 1`` and 0 elsewhere -- the two of Open Bandit Pipeline's kernel functions in
    ``estimators_continuous``. Each integrates to 1 over the real line.

    Args:
        u: Scaled offsets ``(d - c) / h``, any shape.
        name: One of :data:`KERNELS`.

    Returns:
        ``K(u)``, the shape of ``u``.

    Raises:
        ConfigError: ``name`` is not one of :data:`KERNELS`.

    Example:
        >>> kernel([0.0, 0.5, 2.0], "epanechnikov").tolist()
        [0.75, 0.5625, 0.0]
    """
    _check_name(name)
    x = np.asarray(u, dtype=np.float64)
    if name == "gaussian":
        return np.exp(-0.5 * x * x) / _SQRT_2PI
    return np.where(np.abs(x) <= 1.0, 0.75 * (1.0 - x * x), 0.0)


def kernel_moments(name: str) -> tuple[float, float]:
    """The kernel's second moment and roughness, ``(kappa2, R) = (int u^2 K, int K^2)``.

    Gaussian: ``(1, 1 / (2 sqrt(pi)))``; Epanechnikov: ``(1/5, 3/5)``. A kernel estimate's
    smoothing bias is ``~ kappa2 h^2 / 2`` times a curvature and its variance ``~ R / (n h)``
    times a density ratio, so bandwidth rules (``h ~ (R / kappa2^2)^(1/5) n^(-1/5)``) need both.

    Args:
        name: One of :data:`KERNELS`.

    Returns:
        ``(kappa2, R)``.

    Raises:
        ConfigError: ``name`` is not one of :data:`KERNELS`.

    Example:
        >>> kernel_moments("epanechnikov")
        (0.2, 0.6)
    """
    _check_name(name)
    if name == "gaussian":
        return 1.0, 1.0 / (2.0 * math.sqrt(math.pi))
    return 0.2, 0.6


def boundary_mass(
    centre: ArrayLike, bandwidth: ArrayLike, bounds: tuple[float, float], name: str
) -> NDArray[np.float64]:
    """The share of the kernel at ``c`` that lies inside ``D``.

    ``M_h(c) = int_lo^hi K_h(d - c) dd = F((hi - c) / h) - F((lo - c) / h)``, with ``F`` the
    kernel's distribution function (``Phi`` for the Gaussian, ``1/2 + 3u/4 - u^3/4`` on ``[-1,
    1]`` for the Epanechnikov). ``1/2`` at an edge when ``h`` is small next to ``hi - lo``;
    1 (Epanechnikov) or within ``1e-6`` of 1 (Gaussian) once ``c +- h`` (``c +- 5h``) lies in
    ``D``.

    Args:
        centre: Target distances ``c`` in ``D``, any shape.
        bandwidth: Bandwidths ``h > 0``, broadcasting with ``centre``.
        bounds: ``D = (lo, hi)``.
        name: One of :data:`KERNELS`.

    Returns:
        ``M_h(c)`` in ``(0, 1]``, the broadcast shape of ``centre`` and ``bandwidth``.

    Raises:
        ConfigError: A centre lies outside ``D``, a bandwidth is not finite and > 0, the bounds
            are not finite with ``lo < hi``, or ``name`` is not one of :data:`KERNELS`.

    Example:
        >>> boundary_mass([0.0, 2.0, 4.0], 0.5, (0.0, 4.0), "epanechnikov").tolist()
        [0.5, 1.0, 0.5]
    """
    _check_name(name)
    lo, hi = _bounds(bounds)
    c = _in_domain("centre", centre, lo, hi)
    h = _bandwidth(bandwidth)
    return _mass(c, h, lo, hi, name)


def _mass(
    c: NDArray[np.float64], h: NDArray[np.float64], lo: float, hi: float, name: str
) -> NDArray[np.float64]:
    return _cdf((hi - c) / h, name) - _cdf((lo - c) / h, name)


def smoothed_weight(
    d: ArrayLike,
    centre: ArrayLike,
    bandwidth: ArrayLike,
    bounds: tuple[float, float],
    name: str,
) -> NDArray[np.float64]:
    """The boundary-corrected kernel weight of a logged distance for a target at ``c``.

    ``K_h(d - c) / M_h(c)`` with ``K_h(u) = K(u / h) / h`` and ``M_h(c)`` the
    :func:`boundary_mass`: the kernel of Kallus & Zhou (2018), as in Open Bandit Pipeline's
    ``KernelizedInverseProbabilityWeighting``, renormalised over ``D`` (the renormalisation
    boundary correction of kernel density estimation). As a function of ``d`` it is a density
    on ``D`` -- it integrates to 1 for every ``c`` in ``D`` -- so a target at an edge of ``D``
    is not under-weighted by half, as it is with the plain kernel. Where ``M_h(c) = 1`` (``c``
    more than ``h``, Gaussian ``~5h``, inside ``D``) it is the plain kernel. The importance
    weight of a trial is this divided by the logging density ``pi_b(d)``.

    Args:
        d: Logged distances in ``D``, any shape.
        centre: Target distances ``c`` in ``D``, broadcasting with ``d``.
        bandwidth: Bandwidths ``h > 0``, broadcasting with ``d`` and ``centre``.
        bounds: ``D = (lo, hi)``.
        name: One of :data:`KERNELS`.

    Returns:
        ``K_h(d - c) / M_h(c) >= 0``, the broadcast shape of the three arrays.

    Raises:
        ConfigError: A distance or centre lies outside ``D``, a bandwidth is not finite and > 0,
            the bounds are not finite with ``lo < hi``, or ``name`` is not one of
            :data:`KERNELS`.

    Example:
        >>> # Epanechnikov, h = 1, D = [0, 4]: inside, K(0.5) = 0.5625; at the edge, 0.72 / 0.5
        >>> smoothed_weight([1.0, 0.2], [1.5, 0.0], 1.0, (0.0, 4.0), "epanechnikov").tolist()
        [0.5625, 1.44]
    """
    _check_name(name)
    lo, hi = _bounds(bounds)
    x = _in_domain("d", d, lo, hi)
    c = _in_domain("centre", centre, lo, hi)
    h = _bandwidth(bandwidth)
    return kernel((x - c) / h, name) / h / _mass(c, h, lo, hi, name)
