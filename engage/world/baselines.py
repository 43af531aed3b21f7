"""Exact expected success rates of the two reference policies, by numerical quadrature.

The paper compares its learner against a random policy (~13%) and the optimal policy (~61%)
(Fig. 4). engage computes both *exactly* -- by Gauss-Legendre quadrature over ``T x D`` weighted by
the arrival rate, not by sampling -- so that simulations can be checked against them:

``E[success | random]  = int lambda(t) (1/|P|) sum_k (1/|D|) int p(k, t, d) dd dt / Lambda``

``E[success | optimal] = int lambda(t) max_k max_d p(k, t, d) dt / Lambda``,

with ``Lambda = int lambda(t) dt``, the expected number of arrivals a day.

Both are per-approach rates: the expected fraction of approaches that succeed, each arrival
weighted equally (which is what a day's success rate estimates).

Example:
    >>> from engage.world.scenario_file import load_scenario
    >>> world = load_scenario("paper")
    >>> round(random_expected(world), 3), round(optimal_expected(world), 3)
    (0.13, 0.61)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from engage.world.scenario import Scenario

__all__ = [
    "daily_baselines",
    "arrivals_per_day_expected",
    "optimal_expected",
    "quadrature",
    "random_expected",
]

_NODES = 8


def quadrature(low: float, high: float, panels: int, breaks=()) -> tuple[NDArray, NDArray]:
    """Composite Gauss-Legendre nodes and weights on [low, high].

    Args:
        low: Lower end.
        high: Upper end.
        panels: Number of equal panels (each gets 8 nodes).
        breaks: Extra panel boundaries (e.g. the knots of a piecewise-linear rate), so that no
            panel straddles a kink.

    Returns:
        ``(nodes, weights)``; ``weights.sum() == high - low``.
    """
    edges = np.unique(
        np.concatenate([np.linspace(low, high, panels + 1), [b for b in breaks if low < b < high]])
    )
    x, w = np.polynomial.legendre.leggauss(_NODES)
    mid = 0.5 * (edges[1:] + edges[:-1])
    half = 0.5 * (edges[1:] - edges[:-1])
    nodes = (mid[:, None] + half[:, None] * x[None, :]).ravel()
    weights = (half[:, None] * w[None, :]).ravel()
    return nodes, weights


def _time_rule(scenario: Scenario, panels: int) -> tuple[NDArray, NDArray]:
    scenario = scenario.require_truth("the exact baselines")  # a site has no truth to integrate
    t, w = quadrature(*scenario.time_bounds_h, panels, breaks=scenario.arrivals.knots_h)
    lam = scenario.arrivals.rate_per_hour(t)
    return t, w * lam / np.sum(w * lam)


def random_expected(
    scenario: Scenario, time_panels: int = 480, distance_panels: int = 200
) -> float:
    """Expected success rate of the uniform-position, uniform-distance policy."""
    t, wt = _time_rule(scenario, time_panels)
    d, wd = quadrature(*scenario.distance_bounds_m, distance_panels)
    wd = wd / wd.sum()
    mean_over_d = np.mean(
        [scenario.surface(k, t, d) @ wd for k in range(scenario.n_positions)], axis=0
    )
    return float(wt @ mean_over_d)


def optimal_expected(scenario: Scenario, time_panels: int = 2400) -> float:
    """Expected success rate of the policy that always takes the best position and distance.

    The inner maximum over distance is taken by each success model's exact ``best_distance``;
    the envelope ``max_k`` has kinks where the best position changes, hence the many panels.
    """
    t, wt = _time_rule(scenario, time_panels)
    return float(wt @ scenario.optimal_probability(t))


def arrivals_per_day_expected(scenario: Scenario) -> float:
    """``int lambda(t) dt`` over the day: the expected number of approaches a day (Fig. 9)."""
    scenario = scenario.require_truth("the exact baselines")  # a site has no arrival rate
    return scenario.arrivals.expected_arrivals(*scenario.time_bounds_h)


def daily_baselines(scenario: Scenario, n_days: int) -> list[dict[str, object]]:
    """Each day's exact baselines in a world that may change (:class:`~.scenario.Changes`).

    One dictionary per day ``1..n_days``: ``day``, ``weekday`` (its English name, or ``None``
    without a calendar), ``random_expected``, ``optimal_expected`` and ``arrivals_expected``,
    each of that day's world (:meth:`~engage.world.scenario.Scenario.on_day`). Days whose worlds
    are the same are computed once.

    Example:
        >>> from engage.world.scenario_file import load_scenario
        >>> days = daily_baselines(load_scenario("paper-weekly"), 7)
        >>> [d["weekday"] for d in days][4:], [round(d["arrivals_expected"], 1) for d in days][4:]
        (['friday', 'saturday', 'sunday'], [81.5, 122.2, 122.2])
    """
    from engage.system.validation import Integer, check

    n_days = check("n_days", n_days, Integer(1))
    scenario = scenario.require_truth("the exact baselines")
    seen: dict[str, tuple[float, float, float]] = {}
    out: list[dict[str, object]] = []
    for day in range(1, n_days + 1):
        world = scenario.on_day(day)
        key = repr((world.positions, world.arrivals))
        if key not in seen:
            seen[key] = (
                random_expected(world),
                optimal_expected(world),
                arrivals_per_day_expected(world),
            )
        random_rate, optimal_rate, arrivals = seen[key]
        out.append(
            {
                "day": day,
                "weekday": scenario.weekday(day),
                "random_expected": random_rate,
                "optimal_expected": optimal_rate,
                "arrivals_expected": arrivals,
            }
        )
    return out
