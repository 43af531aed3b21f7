"""What a robot's learner has learned, as JSON-compatible data: the operator page's three views.

Pure functions over a :class:`~engage.robot.learner.Learner` (no web code, no I/O):

* :func:`surface` -- per waiting position, the posterior mean and standard deviation of the
  success probability on the strategy's distance grid at one time of day, with its 95% band;
* :func:`policy_through_day` -- for times across the scenario's day, the position and distance
  the posterior mean prefers, and the last position decision actually made (with its branch);
* :func:`today` -- the current day's approaches, successes, failures, abandonments and pending
  approaches per position.

Positions are numbered from 1, as in every answer of the learner. The time of day defaults to
the time of the last request (:func:`current_time`), or the start of the day before any request.

The views never change the learner. Evaluating a surrogate can fill its caches (a grid's
features, built on first use), and those caches are part of what a snapshot stores; so the
posterior is evaluated on a copy of the surrogate, and a snapshot taken after a view is the one
taken without it, bit for bit (tested).

Baselines (``random``, ``oracle``) learn no model: their surface and policy say so
(``"model": false`` and a ``"reason"``) and carry no numbers.

A Bernoulli (probit) surrogate predicts a latent function; its ``mean`` here is the predictive
success probability ``Phi(m / sqrt(1 + v))`` and its band ``Phi(m -/+ 1.96 sqrt(v))``, while
``std`` stays the latent standard deviation (``"scale": "probit"``).

Example:
    >>> import tempfile, pathlib
    >>> from engage.robot import Learner
    >>> folder = pathlib.Path(tempfile.mkdtemp()) / "robot"
    >>> with Learner.create(folder, "paper-mixed", seed=1) as robot:
    ...     _ = robot.approach(day=1, time_h=9.0)
    ...     s = surface(robot)
    ...     p = policy_through_day(robot, n=5)
    ...     t = today(robot)
    >>> s["time_h"], [k["position"] for k in s["positions"]], len(s["positions"][0]["mean"])
    (9.0, [1, 2, 3], 51)
    >>> p["time_h"], p["last_decision"]["decision_id"]
    ([0.0, 3.0, 6.0, 9.0, 12.0], 'pos-000001')
    >>> t["totals"]["approaches"], t["totals"]["pending"]
    (1, 1)
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from scipy.special import ndtr

from engage.paper import Z_95
from engage.robot.core import position_answer
from engage.robot.learner import Learner
from engage.strategies.grid import LearningStrategy
from engage.surrogates.hilbert.bernoulli import BernoulliHilbertGP
from engage.system.errors import RequestError
from engage.system.jsonio import json_float
from engage.system.validation import Integer, check

__all__ = ["COUNT_COLUMNS", "current_time", "policy_through_day", "surface", "today"]

#: The counts :func:`today` gives per position, in order.
COUNT_COLUMNS = ("approaches", "successes", "failures", "abandoned", "pending")


def current_time(learner: Learner) -> float:
    """The time of day (hours) of the last position or approach request, else the day's start."""
    core = learner.core
    latest: tuple[int, float] | None = None
    if core.current_position is not None:
        latest = (_seq(core.current_position["decision_id"]), core.current_position["time_h"])
    if core.approach_order:
        last = core.approach_order[-1]
        if latest is None or _seq(last) > latest[0]:
            latest = (_seq(last), core.decisions[last]["time_h"])
    return float(latest[1]) if latest is not None else float(core.scenario.time_bounds_h[0])


def surface(learner: Learner, time_h: float | None = None) -> dict[str, Any]:
    """The success surfaces of every position at one time of day, with their uncertainty.

    Args:
        learner: The learner.
        time_h: Time of day in hours, inside the scenario's day (default :func:`current_time`).

    Returns:
        ``{"time_h", "day", "strategy", "model", "reason", "scale", "z", "positions"}``;
        ``positions`` holds one entry per position, from 1: ``{"position", "name", "trials",
        "distance_m", "mean", "std", "low", "high", "best_distance_m", "best_mean"}`` -- the
        grid distances and, at each, the posterior mean, standard deviation and the 95% band
        ``[low, high]`` (``mean -/+ z std``). Without a model (``"model": false``) the numbers
        are ``None`` and ``reason`` says why.

    Raises:
        RequestError: ``time_h`` is not a number inside the scenario's day (field ``time_h``).
    """
    core = learner.core
    scenario = learner.core.scenario
    t = current_time(learner)
    if time_h is not None:
        t = scenario.check_time(time_h, error=RequestError, field="time_h")
    trials = _trials_per_position(learner)
    result: dict[str, Any] = {
        "time_h": t,
        "day": core.day,
        "strategy": learner.manifest["strategy"],
        "model": False,
        "reason": _no_model_reason(learner),
        "scale": None,
        "z": Z_95,
        "positions": [],
    }
    strategy = core.strategy
    if isinstance(strategy, LearningStrategy):
        distances = strategy.grid_.distances
        mean, std, low, high, scale = _posterior(strategy, np.array([t]))
        result.update(model=True, reason=None, scale=scale)
    for k, name in enumerate(core.scenario.position_names):
        entry: dict[str, Any] = {"position": k + 1, "name": name, "trials": trials[k]}
        if result["model"]:
            best = int(np.argmax(mean[0, k]))
            entry.update(
                distance_m=_floats(distances),
                mean=_floats(mean[0, k]),
                std=_floats(std[0, k]),
                low=_floats(low[0, k]),
                high=_floats(high[0, k]),
                best_distance_m=float(distances[best]),
                best_mean=json_float(mean[0, k, best]),
            )
        else:
            entry.update(
                distance_m=None,
                mean=None,
                std=None,
                low=None,
                high=None,
                best_distance_m=None,
                best_mean=None,
            )
        result["positions"].append(entry)
    return result


def policy_through_day(learner: Learner, n: int = 49) -> dict[str, Any]:
    """What the posterior mean prefers through the day, and the last position decision.

    At ``n`` evenly spaced times across the scenario's day: the position and grid distance of
    the largest posterior mean over all positions and distances (the exploiting choice of the
    paper's Eqs 7 and 10), and that mean.

    Args:
        learner: The learner.
        n: Number of times (an integer >= 2; the day's first and last hour included).

    Returns:
        ``{"time_h", "model", "reason", "position", "distance_m", "mean", "now_h",
        "last_decision"}``: lists of ``n`` (``None`` without a model); ``now_h`` is
        :func:`current_time`; ``last_decision`` is ``{"decision_id", "day", "time_h",
        "position", "probability", "branch"}`` of the current day's last position decision, or
        ``None``.

    Raises:
        ConfigError: ``n`` is not an integer >= 2.
    """
    n = check("n", n, Integer(2))
    core = learner.core
    times = np.linspace(*core.scenario.time_bounds_h, n)
    last = core.current_position
    result: dict[str, Any] = {
        "time_h": _floats(times),
        "model": False,
        "reason": _no_model_reason(learner),
        "position": None,
        "distance_m": None,
        "mean": None,
        "now_h": current_time(learner),
        "last_decision": None if last is None else position_answer(last),
    }
    strategy = core.strategy
    if isinstance(strategy, LearningStrategy):
        means = _posterior(strategy, times)[0]  # n x P x G
        flat = means.reshape(n, -1).argmax(axis=1)
        position, grid_index = np.unravel_index(flat, means.shape[1:])
        result.update(
            model=True,
            reason=None,
            position=[int(p) + 1 for p in position],
            distance_m=_floats(strategy.grid_.distances[grid_index]),
            mean=_floats(means[np.arange(n), position, grid_index]),
        )
    return result


def today(learner: Learner) -> dict[str, Any]:
    """The current day's counts per position (approaches, outcomes, abandoned, pending).

    Returns:
        ``{"day", "positions", "totals"}``: ``positions`` has one entry per position, from 1,
        ``{"position", "name", "approaches", "successes", "failures", "abandoned", "pending",
        "success_rate"}`` (``success_rate`` over the approaches with an outcome, ``None``
        without one); ``totals`` the same counts over all positions. Before any request
        ``day`` is ``None`` and every count is 0.
    """
    core = learner.core
    rows: list[dict[str, Any]] = [
        {"position": k + 1, "name": name, **dict.fromkeys(COUNT_COLUMNS, 0)}
        for k, name in enumerate(core.scenario.position_names)
    ]
    column = {
        "success": "successes",
        "failure": "failures",
        "abandoned": "abandoned",
        "pending": "pending",
    }
    for decision_id in core.approach_order:
        record = core.decisions[decision_id]
        if record["day"] != core.day:
            continue
        row = rows[record["position"] - 1]
        row["approaches"] += 1
        row[column[record["status"]]] += 1
    totals = {key: sum(row[key] for row in rows) for key in COUNT_COLUMNS}
    for counts in (*rows, totals):
        decided = counts["successes"] + counts["failures"]
        counts["success_rate"] = counts["successes"] / decided if decided else None
    return {"day": core.day, "positions": rows, "totals": totals}


# -- helpers -----------------------------------------------------------------------------------
def _posterior(
    strategy: LearningStrategy, times: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, str]:
    """Mean, std, band low and high (``n x P x G``, one row per time) and the scale.

    Evaluated on a copy of the surrogate: its caches are snapshot state, left as they were.
    """
    surrogate = copy.deepcopy(strategy.surrogate_)
    moments = [surrogate.predict_grid(np.array([t]), strategy.grid_.distances) for t in times]
    mean = np.concatenate([m for m, _ in moments])
    var = np.maximum(np.concatenate([v for _, v in moments]), 0.0)
    std = np.sqrt(var)
    if isinstance(surrogate, BernoulliHilbertGP):
        probability = ndtr(mean / np.sqrt(1.0 + var))
        return probability, std, ndtr(mean - Z_95 * std), ndtr(mean + Z_95 * std), "probit"
    return mean, std, mean - Z_95 * std, mean + Z_95 * std, "probability"


def _no_model_reason(learner: Learner) -> str | None:
    strategy = learner.core.strategy
    if isinstance(strategy, LearningStrategy):
        return None
    return (
        f"strategy {learner.manifest['strategy']!r} is a baseline: it learns no model "
        "(nothing to show but its counts)"
    )


def _trials_per_position(learner: Learner) -> list[int]:
    core = learner.core
    counts = [0] * core.scenario.n_positions
    for decision_id in core.approach_order:
        record = core.decisions[decision_id]
        if record["status"] in ("success", "failure"):
            counts[record["position"] - 1] += 1
    return counts


def _floats(values: np.ndarray) -> list[float | None]:
    return [json_float(v) for v in np.asarray(values, dtype=float).ravel()]


def _seq(decision_id: str) -> int:
    return int(decision_id.rsplit("-", 1)[1])
