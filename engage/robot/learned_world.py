"""What a robot learned, as a world to simulate: ``engage robot world DIR --out learned.toml``.

A robot on a real site starts from its site file (positions, opening hours, distances, time
zone: no truth). After a month it knows more: a posterior over each position's success
probability ``p(t, d)`` and the arrival rate ``lambda(t)`` (:mod:`engage.robot.traffic`). Written
as a :class:`~engage.world.scenario.Scenario`, that knowledge can be simulated: which strategy
would have done best *there*, what random and optimal policies would score, how many days a new
strategy needs -- every study of engage, on the robot's own place.

The learned world's truth is:

* each position's surface: a :class:`~engage.world.scenario.GridModel` on ``n_times`` times
  across the day and the strategy's distance grid, holding the posterior mean of the success
  probability (a Gaussian surrogate's mean clipped to [0, 1]; a Bernoulli surrogate's predictive
  probability ``Phi(m / sqrt(1 + v))``);
* the arrivals: the posterior median rate ``lambda(t)`` (an
  :class:`~engage.world.scenario.ArrivalProfile` through the bin centres).

One world is a point estimate. :func:`learned_worlds` also draws ``k`` plausible worlds from the
posteriors -- each position's surface from the GP's joint posterior over the whole grid (times
and distances together: a draw is a smooth surface, not noise), the rate from the Laplace
posterior of ``lambda(t)`` -- so that a number computed on the learned world (a baseline, a
ranking) carries the robot's uncertainty: its spread over the draws.

Example:
    >>> import tempfile, pathlib
    >>> from engage.robot import Learner
    >>> from engage.robot.people import SimulatedPeople
    >>> from engage.world.scenario_file import load_scenario
    >>> folder = pathlib.Path(tempfile.mkdtemp()) / "robot"
    >>> with Learner.create(folder, "paper-mixed", seed=2) as robot:
    ...     SimulatedPeople(load_scenario("paper"), seed=2).run(robot, range(1, 3))
    ...     world = learned_world(robot)
    >>> world.name, world.n_positions, world.has_truth
    ('paper-learned', 3, True)
"""

from __future__ import annotations

import copy

import numpy as np
from scipy.special import ndtr

from engage.analysis.arrival_rate import IntensityEstimate
from engage.robot.learner import Learner
from engage.robot.traffic import Traffic
from engage.strategies.grid import LearningStrategy
from engage.surrogates.hilbert.bernoulli import BernoulliHilbertGP
from engage.system.errors import ConfigError
from engage.system.randomness import as_generator
from engage.system.validation import Integer, check
from engage.world.scenario import ArrivalProfile, GridModel, Position, Scenario

__all__ = ["DEFAULT_TIMES", "learned_world", "learned_worlds"]

#: Times across the day at which a learned surface is tabulated.
DEFAULT_TIMES = 25
#: Jitter added to a joint covariance's diagonal before its Cholesky factor.
_JITTER = 1e-9


def _model(learner: Learner) -> LearningStrategy:
    strategy = learner.model_view()
    if not isinstance(strategy, LearningStrategy):
        raise ConfigError(
            f"{learner.folder}: strategy {learner.manifest['strategy']!r} is a baseline; it "
            "learns no model, so there is no learned world to write"
        )
    return strategy


def _rate(traffic: Traffic, learner: Learner) -> IntensityEstimate:
    if traffic.overall is None:
        raise ConfigError(
            f"{learner.folder}: the robot has watched no hours yet ({'; '.join(traffic.notes)}); "
            "a learned world needs its arrival rate"
        )
    return traffic.overall


def _grid(learner: Learner, strategy: LearningStrategy, n_times: int) -> tuple[np.ndarray, ...]:
    n_times = check("n_times", n_times, Integer(2))
    times = np.linspace(*learner.core.scenario.time_bounds_h, n_times)
    return times, strategy.grid_.distances


def _probability(surrogate: object, mean: np.ndarray, var: np.ndarray) -> np.ndarray:
    """Success probability from the latent moments (probit for a Bernoulli surrogate)."""
    if isinstance(surrogate, BernoulliHilbertGP):
        return ndtr(mean / np.sqrt(1.0 + np.maximum(var, 0.0)))
    return np.clip(mean, 0.0, 1.0)


def _profile(estimate: IntensityEstimate, per_hour: np.ndarray, unit_s: float) -> ArrivalProfile:
    """A rate curve at the estimate's bin centres (per hour) as a world's arrival profile."""
    t0, t1 = estimate.time_bounds_h
    rates = np.asarray(per_hour, float) * (unit_s / 3600.0)
    knots = (t0, *estimate.centres_h.tolist(), t1)
    values = (float(rates[0]), *rates.tolist(), float(rates[-1]))
    return ArrivalProfile(knots_h=knots, rates=values, rate_unit_s=unit_s)


def _world(
    learner: Learner,
    name: str,
    description: str,
    times: np.ndarray,
    distances: np.ndarray,
    tables: np.ndarray,
    arrivals: ArrivalProfile,
) -> Scenario:
    place = learner.core.scenario
    positions = tuple(
        Position(
            place_name,
            GridModel(
                tuple(float(t) for t in times),
                tuple(float(d) for d in distances),
                tuple(tuple(float(p) for p in row) for row in tables[k]),
            ),
        )
        for k, place_name in enumerate(place.position_names)
    )
    return Scenario(
        name=name,
        description=description,
        time_bounds_h=place.time_bounds_h,
        distance_bounds_m=place.distance_bounds_m,
        positions=positions,
        arrivals=arrivals,
        timezone=place.timezone,
    )


def _describe(learner: Learner, traffic: Traffic, what: str) -> str:
    status = learner.status()
    return (
        f"{what} of robot {status['state_id'][:8]} ({status['strategy']}) after {status['days']} "
        f"days: {status['trials']} trials, {traffic.n_arrivals} arrivals"
    )


def _rate_unit_s(learner: Learner) -> float:
    """The place's arrival-rate unit if it has one (a world), else per minute (a site)."""
    arrivals = getattr(learner.core.scenario, "arrivals", None)
    return float(arrivals.rate_unit_s) if arrivals is not None else 60.0


def learned_world(
    learner: Learner,
    n_times: int = DEFAULT_TIMES,
    name: str | None = None,
    traffic: Traffic | None = None,
) -> Scenario:
    """The world a robot learned: posterior mean surfaces and the median arrival rate.

    Args:
        learner: The robot's learner (opened read-only is enough).
        n_times: Times across the day at which each surface is tabulated (``>= 2``).
        name: The world's name (default: the place's, plus ``-learned``).
        traffic: The robot's :meth:`~engage.robot.learner.Learner.traffic` (computed if not
            given).

    Returns:
        A :class:`~engage.world.scenario.Scenario` on the robot's place: its positions, hours,
        distances and time zone.

    Raises:
        ConfigError: The strategy is a baseline (no model), or no hours were watched yet.
    """
    strategy = _model(learner)
    traffic = traffic or learner.traffic()
    rate = _rate(traffic, learner)
    times, distances = _grid(learner, strategy, n_times)
    surrogate = copy.deepcopy(strategy.surrogate_)
    mean, var = zip(*(surrogate.predict_grid(np.array([t]), distances) for t in times), strict=True)
    tables = _probability(surrogate, np.concatenate(mean), np.concatenate(var))  # T x P x G
    return _world(
        learner,
        name or f"{learner.core.scenario.name}-learned",
        _describe(learner, traffic, "The posterior mean"),
        times,
        distances,
        np.transpose(tables, (1, 0, 2)),
        _profile(rate, rate.median_per_hour, _rate_unit_s(learner)),
    )


def learned_worlds(
    learner: Learner,
    k: int,
    seed: int = 0,
    n_times: int = DEFAULT_TIMES,
    traffic: Traffic | None = None,
) -> list[Scenario]:
    """``k`` plausible worlds drawn from what the robot learned.

    Each draw takes every position's surface from its GP's joint posterior over the
    ``n_times x G`` grid (a Gaussian draw clipped to [0, 1]; a Bernoulli draw through ``Phi``)
    and the arrival rate from the Laplace posterior of ``lambda(t)``; positions are independent
    (one GP each, as the learner has).

    Args:
        learner: The robot's learner.
        k: How many worlds (``>= 1``).
        seed: The draws' seed (the same seed, the same worlds).
        n_times: As :func:`learned_world`.
        traffic: As :func:`learned_world`.

    Returns:
        ``k`` scenarios named ``<place>-draw-1`` .. ``<place>-draw-k``.
    """
    k = check("k", k, Integer(1))
    strategy = _model(learner)
    traffic = traffic or learner.traffic()
    rate = _rate(traffic, learner)
    times, distances = _grid(learner, strategy, n_times)
    n_t, n_d = times.size, distances.size
    points = np.stack(np.meshgrid(times, distances, indexing="ij"), axis=-1).reshape(-1, 2)
    n_p = learner.core.scenario.n_positions
    surrogate = copy.deepcopy(strategy.surrogate_)
    mean, cov = surrogate.joint_points(np.broadcast_to(points, (1, n_p, *points.shape)).copy())
    rng = as_generator(seed)
    latent = np.empty((k, n_p, n_t * n_d))
    for p in range(n_p):
        c = 0.5 * (cov[0, p] + cov[0, p].T)
        root = np.linalg.cholesky(c + _JITTER * max(1.0, float(np.diag(c).max())) * np.eye(len(c)))
        latent[:, p] = mean[0, p] + rng.standard_normal((k, len(c))) @ root.T
    if isinstance(surrogate, BernoulliHilbertGP):
        surfaces = ndtr(latent)
    else:
        surfaces = np.clip(latent, 0.0, 1.0)
    rates = rate.draw(k, rng)
    base = learner.core.scenario.name
    return [
        _world(
            learner,
            f"{base}-draw-{i + 1}",
            _describe(learner, traffic, f"Posterior draw {i + 1} of {k} (seed {seed})"),
            times,
            distances,
            surfaces[i].reshape(n_p, n_t, n_d),
            _profile(rate, rates[i], _rate_unit_s(learner)),
        )
        for i in range(k)
    ]
