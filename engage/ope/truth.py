"""The exact success rate of a frozen policy in a scenario, by quadrature: the truth for OPE.

Use :func:`true_value` to know what an off-policy estimate *should* have found: the expected success
rate per approach of a :class:`~engage.ope.targets.FrozenTarget` in the world the log came from,

``V(pi) = int w(t) sum_k pi(k | t) int_D pi(d | k, t) p(k, t, d) dd dt``,
``w(t) = lambda(t) / Lambda``,

computed like :func:`engage.world.baselines.random_expected` (Gauss-Legendre over ``T``, with panel
breaks at the arrival profile's knots, weighted by the arrival rate; Gauss-Legendre over ``D`` for
the law's density; the ground truth at its point masses). :func:`smoothed_value` is the same with
every point mass ``a`` replaced by the boundary-corrected kernel ``K_h(d - a) / M_h(a)``: the
expectation of the kernel estimators (:mod:`engage.ope.smoothing`) with exact propensities, so
``smoothed_value(h) - true_value`` is their smoothing bias, which shrinks like ``h^2`` for point
masses inside ``D`` (Kallus & Zhou 2018, Theorem 1) and like ``h`` at its ends.

Example:
    >>> from engage.world.scenario_file import load_scenario
    >>> from engage.world.baselines import random_expected
    >>> from engage.ope.logdata import ope_log
    >>> from engage.ope.targets import fit_target
    >>> from engage.runs.simulation import SimulationConfig, simulate
    >>> from engage.strategies import RandomStrategy
    >>> world = load_scenario("paper")
    >>> log = simulate(world, RandomStrategy(), SimulationConfig(n_days=1, n_replicates=1))
    >>> target = fit_target("random", world, ope_log(log, world), fit_days=0)
    >>> abs(float(true_value(target)[0]) - random_expected(world)) < 1e-6
    True
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from engage.ope.smoothing import boundary_mass, kernel
from engage.ope.targets import FrozenTarget
from engage.system.threads import single_threaded
from engage.world.baselines import quadrature
from engage.world.scenario import Place, Scenario

__all__ = ["distance_rule", "smoothed_value", "time_rule", "true_value"]

#: Gauss-Legendre panels over ``T`` (8 nodes each) for the frozen policies' values.
TIME_PANELS = 120
#: Gauss-Legendre panels over ``D`` (8 nodes each) for a law's density.
DISTANCE_PANELS = 40
#: Gauss-Legendre nodes over the kernel's window ``[a - 6h, a + 6h]`` intersected with ``D``.
KERNEL_NODES = 48


def time_rule(scenario: Scenario, panels: int = TIME_PANELS) -> tuple[NDArray, NDArray]:
    """Nodes over ``T`` and weights ``w(t_j)`` summing to 1 (the arrival-rate weighting)."""
    t, w = quadrature(*scenario.time_bounds_h, panels, breaks=scenario.arrivals.knots_h)
    lam = scenario.arrivals.rate_per_hour(t)
    return t, w * lam / np.sum(w * lam)


def distance_rule(scenario: Place, panels: int = DISTANCE_PANELS) -> tuple[NDArray, NDArray]:
    """Gauss-Legendre nodes over ``D`` and weights summing to ``|D|``."""
    return quadrature(*scenario.distance_bounds_m, panels)


def _smoothed_truth(
    scenario: Scenario,
    position: int,
    time_h: float,
    atoms: NDArray[np.float64],
    bandwidth: float,
    kernel_name: str,
) -> NDArray[np.float64]:
    """``int_D K_h(d - a) / M_h(a) p(k, t, d) dd`` for every atom ``a`` (any shape)."""
    lo, hi = scenario.distance_bounds_m
    a = np.asarray(atoms, dtype=np.float64)
    left = np.maximum(lo, a - 6 * bandwidth)
    right = np.minimum(hi, a + 6 * bandwidth)
    x, w = np.polynomial.legendre.leggauss(KERNEL_NODES)
    mid, half = 0.5 * (left + right), 0.5 * (right - left)
    d = mid[..., None] + half[..., None] * x  # ... x nodes
    weights = half[..., None] * w * kernel((d - a[..., None]) / bandwidth, kernel_name) / bandwidth
    p = scenario.probability(np.full(d.shape, position), time_h, d)
    mass = boundary_mass(a, bandwidth, (lo, hi), kernel_name)
    return np.sum(weights * p, axis=-1) / mass


def _value_at(
    target: FrozenTarget,
    t: float,
    bandwidth: float | None,
    kernel_name: str,
    nodes: NDArray[np.float64],
    node_weights: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``sum_k pi(k | t) int pi(d | k, t) p(k, t, d) dd`` for each log at one time ``t``."""
    scenario = target.scenario.require_truth("the exact value of a frozen target")
    n = len(target.replicates)
    tt = np.full(n, t)
    position_law = target.position_law(tt)
    value = np.zeros(n)
    for k in range(scenario.n_positions):
        if not position_law[:, k].any():
            continue
        law = target.distance_law(np.full(n, k, dtype=np.int64), tt)
        p_nodes = np.broadcast_to(scenario.probability(k, t, nodes), (n, nodes.size))
        if bandwidth is None or law.atom_value.shape[1] == 0:
            p_atoms = scenario.probability(k, t, law.atom_value)
        else:
            p_atoms = _smoothed_truth(scenario, k, t, law.atom_value, bandwidth, kernel_name)
        value += position_law[:, k] * law.expectation(p_nodes, nodes, node_weights, p_atoms)
    return value


def _value(
    target: FrozenTarget, bandwidth: float | None, kernel_name: str, time_panels: int
) -> NDArray[np.float64]:
    scenario = target.scenario.require_truth("the exact value of a frozen target")
    n = len(target.replicates)
    times, time_weights = time_rule(scenario, time_panels)
    nodes, node_weights = distance_rule(scenario)
    value = np.zeros(n)
    with single_threaded():
        for t, wt in zip(times, time_weights, strict=True):
            value += wt * _value_at(target, t, bandwidth, kernel_name, nodes, node_weights)
    return value


def true_value(target: FrozenTarget, time_panels: int = TIME_PANELS) -> NDArray[np.float64]:
    """The exact expected success rate per approach of each log's frozen target (``B``)."""
    return _value(target, None, "gaussian", time_panels)


def smoothed_value(
    target: FrozenTarget,
    bandwidth: float,
    kernel_name: str = "gaussian",
    time_panels: int = TIME_PANELS,
) -> NDArray[np.float64]:
    """The expectation of the kernel estimators at ``bandwidth`` with exact propensities (``B``).

    Equal to :func:`true_value` for targets without point masses.
    """
    return _value(target, float(bandwidth), kernel_name, time_panels)
