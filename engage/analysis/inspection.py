"""Inspecting what a surrogate has learned: its posterior on a time x distance grid (paper Fig. 5).

:func:`posterior_grid` evaluates one replicate's models for every position on a regular grid and
returns a tidy DataFrame (mean, standard deviation, 95% band and the ground truth where a scenario
is given); :func:`engage.plots.plot_learned_model` draws it. :func:`surrogate_from_log` rebuilds a
surrogate from a trial log -- a simulated one or a real robot's -- so both are inspected alike.

Example:
    >>> from engage.world.scenario_file import load_scenario
    >>> from engage.surrogates import make_surrogate
    >>> world = load_scenario("paper")
    >>> gp = make_surrogate("paper", "exact")
    >>> gp.start(1, world.n_positions, world.time_bounds_h, world.distance_bounds_m)
    >>> frame = posterior_grid(gp, world, n_time=5, n_distance=3)
    >>> sorted(frame.columns)[:4], len(frame)
    (['distance_m', 'lower', 'mean', 'n_observations'], 45)
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from engage.analysis.intervals import normal_quantile
from engage.runs.logs import validate_log
from engage.surrogates import Surrogate
from engage.world.scenario import Scenario

__all__ = ["decisions_through_day", "posterior_grid", "surrogate_from_log"]

#: 95% two-sided normal quantile (the band of the posterior on the grid).
Z95 = normal_quantile(0.95)


def posterior_grid(
    surrogate: Surrogate,
    scenario: Scenario,
    replicate: int = 0,
    n_time: int = 49,
    n_distance: int = 51,
) -> pd.DataFrame:
    """Posterior mean, sd and 95% band of each position's model on a ``n_time x n_distance`` grid.

    Args:
        surrogate: A started surrogate.
        scenario: Gives the domain, and the ground truth ``p_true`` for comparison.
        replicate: Which replicate's models to show.
        n_time: Grid points along time.
        n_distance: Grid points along distance.

    Returns:
        Columns ``position`` (1-based), ``time_h``, ``distance_m``, ``mean``, ``std``, ``lower``,
        ``upper`` (mean -/+ 1.96 sd), ``p_true``, ``n_observations``.
    """
    t = np.linspace(*scenario.time_bounds_h, n_time)
    d = np.linspace(*scenario.distance_bounds_m, n_distance)
    n_models = surrogate.n_observations.shape[0]
    frames = []
    for time_h in t:
        times = np.full(n_models, time_h)
        mean, var = surrogate.predict_grid(times, d)
        for k in range(scenario.n_positions):
            std = np.sqrt(np.maximum(var[replicate, k], 0.0))
            frames.append(
                pd.DataFrame(
                    {
                        "position": k + 1,
                        "time_h": time_h,
                        "distance_m": d,
                        "mean": mean[replicate, k],
                        "std": std,
                        "lower": mean[replicate, k] - Z95 * std,
                        "upper": mean[replicate, k] + Z95 * std,
                        "p_true": scenario.probability(k, time_h, d),
                        "n_observations": int(surrogate.n_observations[replicate, k]),
                    }
                )
            )
    return pd.concat(frames, ignore_index=True).sort_values(["position", "time_h", "distance_m"])


def surrogate_from_log(
    log: pd.DataFrame,
    scenario: Scenario,
    surrogate: Surrogate,
    replicate: int | None = None,
) -> Surrogate:
    """Start ``surrogate`` with one replicate and feed it the trials of ``log`` in order.

    Args:
        log: A trial log (needs ``time_h, position, distance_m, success``; validated here).
        scenario: Gives the domain and the number of positions.
        surrogate: The (unstarted or started) surrogate to fill; it is restarted.
        replicate: If the log has a ``replicate`` column, which one to use (default: the first).

    Returns:
        The surrogate, holding every trial of the chosen replicate.
    """
    log = validate_log(
        log, "log", scenario.n_positions, scenario.time_bounds_h, scenario.distance_bounds_m
    )
    if "replicate" in log.columns:
        chosen = log["replicate"].iloc[0] if replicate is None else replicate
        log = log[log["replicate"] == chosen]
    surrogate.start(1, scenario.n_positions, scenario.time_bounds_h, scenario.distance_bounds_m)
    active = np.ones(1, dtype=bool)
    for row in log.itertuples(index=False):
        surrogate.observe(
            np.array([row.position - 1]),
            np.array([row.time_h]),
            np.array([row.distance_m]),
            np.array([float(row.success)]),
            active,
        )
    return surrogate


def decisions_through_day(
    strategy,
    scenario: Scenario,
    n_times: int = 241,
    seed: int = 0,
    replicate: int = 0,
) -> pd.DataFrame:
    """What a started strategy would decide through a day with its current model (Fig. 6, 7).

    At each of ``n_times`` times of day the strategy chooses a position and, at that position, a
    distance, with fresh uniforms from ``seed``; its model is not updated. The optimal position
    and distance (the oracle's) are given for comparison.

    Args:
        strategy: A strategy after :func:`~engage.runs.simulation.simulate` (or ``start``).
        scenario: The world (for the optimal decisions).
        n_times: Times of day evaluated, evenly spaced over the time domain.
        seed: Seed of the uniforms handed to the strategy.
        replicate: Which replicate's model to ask.

    Returns:
        Columns ``time_h``, ``position`` (1-based), ``distance_m``, ``position_branch``,
        ``distance_branch``, ``optimal_position`` (1-based), ``optimal_distance_m``.
    """
    rng = np.random.default_rng(seed)
    n = strategy.n_replicates_
    times = np.linspace(*scenario.time_bounds_h, n_times)
    rows = []
    for t in times:
        u = rng.random((n, strategy.n_uniforms))
        t_all = np.full(n, t)
        position = strategy.choose_position(t_all, u)
        distance = strategy.choose_distance(position.value, t_all, u)
        rows.append(
            (
                t,
                int(position.value[replicate]) + 1,
                float(distance.value[replicate]),
                str(position.branch[replicate]),
                str(distance.branch[replicate]),
            )
        )
    frame = pd.DataFrame(
        rows, columns=["time_h", "position", "distance_m", "position_branch", "distance_branch"]
    )
    best = scenario.optimal_position(times)
    frame["optimal_position"] = best + 1
    frame["optimal_distance_m"] = scenario.best_distance(best, times)
    return frame
