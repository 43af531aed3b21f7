"""Off-policy evaluation of a frozen strategy from a trial log: weights, estimates, intervals.

Use :func:`evaluate` to ask a log "what success rate would strategy X have had on the people of
days ``> D``, had it learned from days ``<= D`` and then been deployed unchanged?". For each
evaluation trial ``i`` (a logged position ``k_i``, distance ``d_i``, outcome ``r_i``, the logging
policy's probability ``mu(k_i)`` and density ``mu(d_i)``), the frozen target
(:mod:`engage.ope.targets`) gives its laws at the trial's time, and the importance weight is

``w_i = pi(k_i | t_i) / mu(k_i)  x  pi_h(d_i | k_i, t_i) / mu(d_i)``,

``pi_h(d | k, t) = density(d) + sum_a m_a K_h(d - a) / M_h(a)``:

- the position part uses the logged probability and the target's exact probability;
- the distance part is the exact density ratio for the target's continuous part (the mixed
  policies' truncated Normals and uniform, the random baseline), and for its point masses
  (greedy, UCB, the oracle; Thompson's grid distances) the boundary-corrected kernel of Kallus &
  Zhou (2018) (:mod:`engage.ope.smoothing`) with the automatic bandwidth of
  :mod:`engage.ope.bandwidth`;
- on a Thompson log (whose distances are grid points with logged probabilities) the distance part
  is the exact ratio of the two grid probabilities, and a target with a density is refused.

With these weights :mod:`engage.ope.estimators` gives IPS, self-normalised IPS and doubly robust
estimates (the reward model ``q_hat`` cross-fitted by :mod:`engage.ope.reward_model`), and
:mod:`engage.ope.bootstrap` their intervals, resampling whole days. Each result carries the
diagnostics that say whether to believe it: the effective sample size ``(sum w)^2 / sum w^2``,
the largest weight, the share of trials with weight 0, the mean weight (1 in expectation), and
warnings when the log cannot support the target.

Example:
    >>> from engage.world.scenario_file import load_scenario
    >>> from engage.runs.simulation import SimulationConfig, simulate
    >>> from engage.strategies import RandomStrategy
    >>> world = load_scenario("paper")
    >>> log = simulate(world, RandomStrategy(), SimulationConfig(n_days=4, seed=3))
    >>> [result] = evaluate(log, world, "random", fit_days=2, n_boot=200)
    >>> later = log[log.day > 2]
    >>> result.ess == result.n_trials, bool(result.estimates["ips"].mean == later.success.mean())
    (True, True)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from engage.analysis.intervals import Interval
from engage.ope.bandwidth import (
    bandwidth_grid,
    clustered_variance,
    select_bandwidth,
    truncated_moments,
)
from engage.ope.betting import betting_interval
from engage.ope.bootstrap import ESTIMATORS, MODEL_ESTIMATORS, DaySums, day_bootstrap, day_sums
from engage.ope.estimators import effective_sample_size, pareto_k
from engage.ope.logdata import OPELog, ope_log
from engage.ope.reward_model import DEFAULT_FOLDS, CrossFitRewardModel
from engage.ope.smoothing import KERNELS, smoothed_weight
from engage.ope.targets import FIT_DAYS, FrozenTarget, batch_columns, fit_target
from engage.ope.truth import distance_rule
from engage.strategies.laws import DistanceLaw
from engage.system.errors import ConfigError
from engage.system.threads import single_threaded
from engage.system.validation import AnyOf, OneOf, Real, check
from engage.world.scenario import Place

__all__ = [
    "INTERVAL_METHODS",
    "MAX_PARETO_K",
    "MIN_ESS",
    "MIN_ESS_SHARE",
    "Evaluation",
    "TrialTerms",
    "evaluate",
    "evaluate_target",
    "parse_estimators",
    "trial_terms",
    "warning_kind",
    "weight_warnings",
]

#: Below this effective sample size an estimate is flagged: it rests on a handful of trials.
MIN_ESS = 30.0
#: Below this effective sample size as a share of the evaluation trials an estimate is flagged:
#: the weights are so uneven that the day bootstrap's normal approximation fails. Set by the
#: calibration over 12 worlds x 8 (logging, target) pairs x 50 logs (docs/ope.md): the least
#: share at which the bootstrap's coverage over the unwarned runs is at least 0.9 in every cell
#: (0.05, the share first tried, left cells at 0.5-0.7).
MIN_ESS_SHARE = 0.25
#: Above this Pareto shape of the weights' tail an estimate is flagged (Vehtari et al.: beyond
#: 0.7 importance sampling is unreliable). In the calibration it adds little beside the ESS share
#: (0.02% more runs warned); it is kept as PSIS's convention, for logs unlike the family's.
MAX_PARETO_K = 0.7
#: How intervals are formed: ``"bootstrap"`` (the day bootstrap, :mod:`engage.ope.bootstrap`),
#: ``"betting"`` (the finite-sample betting interval, :mod:`engage.ope.betting`), or ``"auto"``:
#: the bootstrap where no warning is raised, the betting interval where one is.
INTERVAL_METHODS: tuple[str, ...] = ("auto", "bootstrap", "betting")
#: Share of the target's decisions at a position the log never supports before a warning.
SUPPORT_SHARE = 0.01
#: The exponent of ``n`` that turns the MSE-optimal bandwidth into the one used: ``n^(-1/3)``
#: rather than ``n^(-1/5)``, i.e. ``-(1/3 - 1/5)`` (undersmoothing for valid intervals).
UNDERSMOOTHING = -2.0 / 15.0
#: Points of the fine distance grid the reward model is read on (for values at any distance).
FINE_POINTS = 201


def parse_estimators(text: str | Sequence[str]) -> tuple[str, ...]:
    """``"ips,snips"`` -> ``("ips", "snips")``, checked against :data:`ESTIMATORS`.

    Example:
        >>> parse_estimators("dr, ips")
        ('dr', 'ips')
    """
    names = [s.strip() for s in (text.split(",") if isinstance(text, str) else text)]
    names = [n for n in names if n]
    bad = [n for n in names if n not in ESTIMATORS]
    if bad or not names:
        raise ConfigError(
            f"estimators = {','.join(names)!r}: each must be one of {', '.join(ESTIMATORS)}"
        )
    return tuple(dict.fromkeys(names))


def _interp_rows(
    values: NDArray[np.float64], grid: NDArray[np.float64], x: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Each row of ``values`` (``n x F`` on ``grid``) interpolated linearly at ``x`` (``n x A``)."""
    j = np.clip(np.searchsorted(grid, x, side="right") - 1, 0, grid.size - 2)
    frac = (x - grid[j]) / (grid[j + 1] - grid[j])
    rows = np.arange(values.shape[0])[:, None]
    return values[rows, j] * (1 - frac) + values[rows, j + 1] * frac


@dataclass
class TrialTerms:
    """Per evaluation trial: everything the estimators need, for any bandwidth.

    Arrays have one entry per evaluation trial (``n``), atoms ``n x A``; ``smoothing_bias`` is
    ``n x H``: each trial's estimated smoothing bias at the ``H`` candidate bandwidths of
    :func:`~engage.ope.bandwidth.bandwidth_grid` (zero for targets without point masses).
    """

    replicate: NDArray[np.int64]
    day: NDArray[np.int64]
    reward: NDArray[np.float64]
    position: NDArray[np.int64]
    position_ratio: NDArray[np.float64]
    density_ratio: NDArray[np.float64]
    atom_value: NDArray[np.float64]
    atom_mass: NDArray[np.float64]
    logged_distance: NDArray[np.float64]
    logged_density: NDArray[np.float64]
    is_mass: NDArray[np.bool_]
    mass_ratio: NDArray[np.float64]
    q_logged: NDArray[np.float64]
    q_target: NDArray[np.float64]
    target_position_share: NDArray[np.float64]
    smoothing_bias: NDArray[np.float64]

    def weights(
        self, bandwidth: float | NDArray[np.float64], bounds: tuple[float, float], kernel: str
    ) -> NDArray[np.float64]:
        """``w_i`` (``n``) at one bandwidth per trial (a scalar or an ``n``-vector)."""
        distance = self.density_ratio.copy()
        if self.atom_value.shape[1]:
            h = np.broadcast_to(np.asarray(bandwidth, dtype=float), self.reward.shape)[:, None]
            smooth = smoothed_weight(
                self.logged_distance[:, None], self.atom_value, h, bounds, kernel
            )
            distance += np.sum(self.atom_mass * smooth, axis=1) / self.logged_density
        distance = np.where(self.is_mass, self.mass_ratio, distance)
        return self.position_ratio * distance


@dataclass(frozen=True)
class Evaluation:
    """One log's off-policy estimates of one frozen target.

    Attributes:
        target: The target's canonical label.
        replicate: Which log (replicate id).
        fit_days: ``D``: the target learned from days ``<= D``.
        n_trials: Evaluation trials (days ``> D``).
        n_days: Evaluation days.
        ess: Effective sample size ``(sum w)^2 / sum w^2``.
        max_weight: The largest importance weight.
        zero_share: The share of evaluation trials with weight 0.
        mean_weight: The mean importance weight with its day-bootstrap interval. It is 1 in
            expectation for any target the log supports (the kernels integrate to 1 over ``D``),
            so an interval without 1 says the log has missed part of what the target does.
        pareto_k: The Pareto shape of the weights' tail (:func:`~engage.ope.estimators.pareto_k`),
            warned on above :data:`MAX_PARETO_K`.
        bandwidth: The kernel bandwidth (metres), or ``None`` for a target with a density.
        kernel: The kernel's name.
        estimates: ``{estimator: Interval}``, each with the interval ``interval`` names.
        warnings: Why an estimate may not be trusted (empty when none).
        interval: How the intervals of ``estimates`` were formed: ``"bootstrap"`` or
            ``"betting"`` (``"auto"`` resolves to one of them).
        bootstrap: ``{estimator: Interval}`` by the day bootstrap, whatever ``interval`` is.
        betting: The betting interval of the value (:mod:`engage.ope.betting`), centred on the
            IPS estimate: one interval for the value, whichever estimator is read.
        day_sums: The per-day sums every estimate is a ratio of (for joint resampling of
            several targets, :mod:`engage.ope.compare`); not part of :meth:`as_dict`.
        trials: The evaluation trials' days, rewards and weights (for the pooled betting
            interval, :mod:`engage.ope.pooled`); not part of :meth:`as_dict`.
    """

    target: str
    replicate: int
    fit_days: int
    n_trials: int
    n_days: int
    ess: float
    max_weight: float
    zero_share: float
    mean_weight: Interval
    pareto_k: float
    bandwidth: float | None
    kernel: str
    estimates: dict[str, Interval]
    warnings: tuple[str, ...]
    interval: str = "bootstrap"
    bootstrap: dict[str, Interval] | None = None
    betting: Interval | None = None
    day_sums: DaySums | None = None
    trials: tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]] | None = None

    @property
    def ess_share(self) -> float:
        """The effective sample size as a share of the evaluation trials."""
        return self.ess / self.n_trials if self.n_trials else float("nan")

    def as_dict(self) -> dict[str, object]:
        """The JSON form ``engage ope --json`` prints."""
        out: dict[str, object] = {
            "target": self.target,
            "replicate": self.replicate,
            "fit_days": self.fit_days,
            "n_trials": self.n_trials,
            "n_days": self.n_days,
            "ess": self.ess,
            "ess_share": self.ess_share,
            "max_weight": self.max_weight,
            "zero_share": self.zero_share,
            "mean_weight": self.mean_weight.as_json(),
            "pareto_k": self.pareto_k,
            "bandwidth_m": self.bandwidth,
            "kernel": self.kernel,
        }
        out["interval"] = self.interval
        out.update({name: interval.as_json() for name, interval in self.estimates.items()})
        if self.betting is not None:
            out["betting"] = self.betting.as_json()
        out["warnings"] = list(self.warnings)
        return out


def _smoothing_bias(
    q: NDArray[np.float64],
    fine: NDArray[np.float64],
    law: DistanceLaw,
    grid: NDArray[np.float64],
    kernel: str,
) -> NDArray[np.float64]:
    """``sum_a m_a (h mu_1 q'(a) + h^2 mu_2 q''(a) / 2)`` per row and bandwidth (``B x H``).

    ``q`` is the reward model on the ``fine`` distance grid (``B x F``) at one position.
    """
    slope = np.gradient(q, fine, axis=1)
    curve = np.gradient(slope, fine, axis=1)
    s = _interp_rows(slope, fine, law.atom_value)
    c = _interp_rows(curve, fine, law.atom_value)
    mu1, mu2 = truncated_moments(law.atom_value, grid, law.bounds_m, kernel)  # H x B x A
    h = grid[:, None, None]
    per_atom = h * mu1 * s + 0.5 * h**2 * mu2 * c
    return np.sum(law.atom_mass * per_atom, axis=-1).T


def trial_terms(
    target: FrozenTarget,
    data: OPELog,
    reward_model: CrossFitRewardModel | None,
    kernel: str = "gaussian",
    bandwidths: NDArray[np.float64] | None = None,
) -> TrialTerms:
    """The target's laws and the reward model at every evaluation trial (days ``> D``).

    Without a reward model, ``q_logged``/``q_target`` are NaN and the smoothing bias 0.
    ``bandwidths`` are the candidates the smoothing bias is computed at (default
    :func:`~engage.ope.bandwidth.bandwidth_grid`).

    Raises:
        ConfigError: The log's distances were chosen among grid points (Thompson) and the target
            chooses with a density, or its point masses miss the logged grid.
    """
    scenario = target.scenario
    bounds = scenario.distance_bounds_m
    n_pos = scenario.n_positions
    nodes, node_weights = distance_rule(scenario, panels=20)
    fine = np.linspace(*bounds, FINE_POINTS)
    index, active = batch_columns(data, target.replicates, data.day > target.fit_days)
    n_cols = index.shape[1]
    grid = bandwidth_grid(bounds[1] - bounds[0]) if bandwidths is None else np.asarray(bandwidths)
    parts: dict[str, list[NDArray]] = {}
    t0 = scenario.time_bounds_h[0]

    def keep(name: str, values: NDArray, on: NDArray) -> None:
        parts.setdefault(name, []).append(np.asarray(values)[on])

    for column in range(n_cols):
        rows, on = index[:, column], active[:, column]
        t = np.where(on, data.time_h[rows], t0)
        k = np.where(on, data.position[rows], 0)
        d = data.distance_m[rows]
        position_law = target.position_law(t)
        law = target.distance_law(k, t)
        mu_p, mu_d = data.position_prob[rows], data.distance_density[rows]
        is_mass = data.distance_is_mass[rows] & on
        if is_mass.any():
            if (law.continuous_mass[is_mass] > 0).any():
                raise ConfigError(
                    f"target {target.label!r} chooses distances with a density, but the log's "
                    "distances were chosen among grid points (Thompson sampling): the log cannot "
                    "support it; evaluate a target that chooses grid distances (greedy, ucb, "
                    "thompson)"
                )
        keep("replicate", data.replicate[rows], on)
        keep("day", data.day[rows], on)
        keep("reward", data.reward[rows], on)
        keep("position", k, on)
        keep("position_ratio", position_law[np.arange(k.size), k] / mu_p, on)
        keep("density_ratio", law.density(d) / mu_d, on)
        keep("atom_value", law.atom_value, on)
        keep("atom_mass", law.atom_mass, on)
        keep("logged_distance", d, on)
        keep("logged_density", mu_d, on)
        keep("is_mass", is_mass, on)
        keep("mass_ratio", law.mass_at(d, atol=1e-6) / mu_d, on)
        keep("position_law", position_law, on)
        if reward_model is None:
            continue
        raw = reward_model.mean(t, data.day[rows], np.concatenate([nodes, fine]), clip=False)
        q = np.clip(raw, 0.0, 1.0)
        q_nodes, q_fine, raw_fine = (
            q[..., : nodes.size],
            q[..., nodes.size :],
            raw[..., nodes.size :],
        )
        keep("q_logged", _interp_rows(q_fine[np.arange(k.size), k], fine, d[:, None])[:, 0], on)
        q_target = np.zeros(k.size)
        smoothing = np.zeros((k.size, grid.size))
        for j in range(n_pos):
            at_j = np.full(k.size, j, dtype=np.int64)
            law_j = law if np.array_equal(k, at_j) else target.distance_law(at_j, t)
            q_atoms = _interp_rows(q_fine[:, j], fine, law_j.atom_value)
            expected = law_j.expectation(q_nodes[:, j], nodes, node_weights, q_atoms)
            q_target += position_law[:, j] * expected
            if law_j.atom_value.shape[1]:
                smoothing += position_law[:, j, None] * _smoothing_bias(
                    raw_fine[:, j], fine, law_j, grid, kernel
                )
        keep("q_target", q_target, on)
        keep("smoothing_bias", smoothing, on)

    def joined(name: str, width: int | None = None) -> NDArray:
        if name in parts and parts[name]:
            return np.concatenate(parts[name])
        return np.zeros((0, width) if width is not None else 0)

    n_atoms = parts["atom_value"][0].shape[1] if parts.get("atom_value") else 0
    n_trials = int(active.sum())
    terms = TrialTerms(
        replicate=joined("replicate").astype(np.int64),
        day=joined("day").astype(np.int64),
        reward=joined("reward"),
        position=joined("position").astype(np.int64),
        position_ratio=joined("position_ratio"),
        density_ratio=joined("density_ratio"),
        atom_value=joined("atom_value", n_atoms),
        atom_mass=joined("atom_mass", n_atoms),
        logged_distance=joined("logged_distance"),
        logged_density=joined("logged_density"),
        is_mass=joined("is_mass").astype(bool),
        mass_ratio=joined("mass_ratio"),
        q_logged=joined("q_logged") if reward_model is not None else np.full(n_trials, np.nan),
        q_target=joined("q_target") if reward_model is not None else np.full(n_trials, np.nan),
        target_position_share=joined("position_law", n_pos),
        smoothing_bias=(
            joined("smoothing_bias", grid.size)
            if reward_model is not None
            else np.zeros((n_trials, grid.size))
        ),
    )
    return terms


def _auto_bandwidth(
    sub: TrialTerms, grid: NDArray[np.float64], bounds: tuple[float, float], kernel: str
) -> int:
    """The index in ``grid`` of the undersmoothed plug-in bandwidth.

    ``h_MSE`` minimises the kernel IPS's estimated MSE (:mod:`engage.ope.bandwidth`); the
    bandwidth used is ``h_MSE n^(-2/15)`` (the nearest candidate), i.e. ``h ~ n^(-1/3)``
    instead of the MSE rate ``n^(-1/5)``: undersmoothing, so that the smoothing bias is small
    beside the standard error and the intervals hold their coverage (Hall 1992). At ``h_MSE``
    the bias is of the order of the standard error -- more so as the reward model's curvature,
    which the plug-in reads, is flatter than the truth's -- and the 95% intervals of
    deterministic targets covered the truth too rarely in simulated logs
    (:mod:`engage.ope.calibration`; docs/ope.md gives the coverage).
    """
    bias = sub.smoothing_bias.mean(axis=0)
    weights = np.stack([sub.weights(h, bounds, kernel) for h in grid], axis=1)  # n x H
    variance = clustered_variance(weights * sub.reward[:, None], sub.day)
    h = select_bandwidth(grid, bias, variance) * max(sub.reward.size, 1) ** UNDERSMOOTHING
    return int(np.argmin(np.abs(np.log(grid) - np.log(h))))


_TRIAL_FIELDS = tuple(TrialTerms.__dataclass_fields__)
#: What ``bandwidth`` takes: ``"auto"`` (the plug-in choice) or a positive width in metres.
BANDWIDTH = AnyOf(OneOf("auto"), Real(0, closed="neither", what="a width (m)"))


def _check_smoothing(bandwidth: float | str, kernel: str) -> None:
    check("kernel", kernel, OneOf(*KERNELS))
    check("bandwidth", bandwidth, BANDWIDTH)


def evaluate(
    log: pd.DataFrame | OPELog,
    scenario: Place,
    target: str,
    fit_days: int | None = None,
    *,
    estimators: Sequence[str] = ESTIMATORS,
    bandwidth: float | str = "auto",
    kernel: str = "gaussian",
    n_folds: int = DEFAULT_FOLDS,
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int = 0,
    replicates: Sequence[int] | None = None,
    interval: str = "auto",
    **defaults: object,
) -> list[Evaluation]:
    """Evaluate the frozen strategy ``target`` on each log (replicate) of ``log``.

    Args:
        log: A trial log with propensities (or its :class:`~engage.ope.logdata.OPELog`).
        scenario: The world the log was gathered in.
        target: A strategy label; the target learns from days ``<= fit_days``.
        fit_days: ``D`` (default: half the log's days, rounded down).
        estimators: Among ``ips``, ``snips``, ``dr``.
        bandwidth: ``"auto"`` (:mod:`engage.ope.bandwidth`) or a bandwidth in metres, for targets
            with point masses.
        kernel: ``"gaussian"`` or ``"epanechnikov"``.
        n_folds: Folds of the reward model (for ``dr``).
        n_boot: Day-bootstrap resamples.
        level: Interval coverage.
        seed: Seed of the bootstrap.
        replicates: Which logs (default: all).
        interval: ``"auto"``, ``"bootstrap"`` or ``"betting"`` (:data:`INTERVAL_METHODS`).
        **defaults: Learner defaults for the target label (``preset``, ``engine``).

    Returns:
        One :class:`Evaluation` per log, in replicate order.

    Raises:
        LogFormatError: The log lacks propensities or does not fit the scenario.
        ConfigError: A bad option, or no evaluation day after ``fit_days``.
    """
    data = log if isinstance(log, OPELog) else ope_log(log, scenario)
    names = parse_estimators(estimators)
    _check_smoothing(bandwidth, kernel)
    last_day = int(data.day.max())
    if fit_days is None:
        fit_days = last_day // 2
    fit_days = check("fit_days", fit_days, FIT_DAYS)
    if fit_days >= last_day:
        raise ConfigError(
            f"fit_days = {fit_days}: the log's last day is {last_day}, so no day is left to "
            f"evaluate on; choose fit_days < {last_day}"
        )
    reps = data.replicates if replicates is None else np.asarray(replicates, dtype=np.int64)
    unknown = sorted(set(reps.tolist()) - set(data.replicates.tolist()))
    if unknown:
        raise ConfigError(
            f"replicates {unknown}: not in the log (it holds {data.replicates.tolist()[:10]})"
        )
    frozen = fit_target(target, scenario, data, int(fit_days), reps, **defaults)
    model = CrossFitRewardModel(data, scenario, int(fit_days), n_folds, reps)
    return evaluate_target(
        frozen,
        data,
        model,
        estimators=names,
        bandwidth=bandwidth,
        kernel=kernel,
        n_boot=n_boot,
        level=level,
        seed=seed,
        interval=interval,
    )


def evaluate_target(
    frozen: FrozenTarget,
    data: OPELog,
    model: CrossFitRewardModel | None,
    *,
    estimators: Sequence[str] = ESTIMATORS,
    bandwidth: float | str = "auto",
    kernel: str = "gaussian",
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int = 0,
    interval: str = "auto",
) -> list[Evaluation]:
    """:func:`evaluate` for a target already fitted, with a reward model already fitted.

    One reward model serves every target evaluated on the same log and ``D`` (it depends on
    neither); ``model`` may be ``None`` when ``"dr"`` and ``"cdr"`` are not among ``estimators``.
    """
    names = parse_estimators(estimators)
    check("interval", interval, OneOf(*INTERVAL_METHODS))
    if model is None and (set(names) & set(MODEL_ESTIMATORS) or bandwidth == "auto"):
        raise ConfigError(
            "model = None: the doubly robust estimator and the automatic bandwidth need the "
            "reward model (CrossFitRewardModel)"
        )
    _check_smoothing(bandwidth, kernel)
    scenario, fit_days, reps = frozen.scenario, frozen.fit_days, frozen.replicates
    bounds = scenario.distance_bounds_m
    grid = (
        bandwidth_grid(bounds[1] - bounds[0])
        if bandwidth == "auto"
        else np.array([float(bandwidth)])
    )
    with single_threaded():
        terms = trial_terms(frozen, data, model, kernel, grid)
    has_atoms = terms.atom_value.shape[1] > 0 and not terms.is_mass.all()
    results = []
    rng = np.random.default_rng(seed)
    for replicate in reps:
        mask = terms.replicate == replicate
        n = int(mask.sum())
        sub = TrialTerms(**{k: getattr(terms, k)[mask] for k in _TRIAL_FIELDS})
        h, q_target = None, sub.q_target
        if has_atoms:
            j = _auto_bandwidth(sub, grid, bounds, kernel) if bandwidth == "auto" else 0
            h = float(grid[j])
            # the direct method smoothed like the weights: DR's bias is then the kernel's alone
            q_target = sub.q_target + np.where(sub.is_mass, 0.0, sub.smoothing_bias[:, j])
        weight = sub.weights(h if h is not None else 1.0, bounds, kernel)
        boot = day_bootstrap(
            sub.day,
            sub.reward,
            weight,
            sub.q_logged if model is not None else None,
            q_target if model is not None else None,
            estimators=names,
            n_boot=n_boot,
            level=level,
            seed=rng,
        )
        ess = effective_sample_size(weight)
        tail = pareto_k(weight)
        warn = weight_warnings(ess, n, tail)
        mean_weight = day_bootstrap(
            sub.day, np.ones(n), weight, estimators=("ips",), n_boot=n_boot, level=level,
            seed=rng,
        )["ips"]  # fmt: skip
        if not mean_weight.contains(1.0):
            warn.append(
                f"the mean importance weight is {mean_weight.format('.2f', undefined=True)}, not 1 "
                "as it is in expectation: the log has seen too little of what the target does, and "
                "IPS and DR are off (SNIPS divides by the mean weight)"
            )
        warn += _support(sub, weight, scenario.n_positions)
        bet = betting_interval(sub.day, sub.reward, weight, level)
        method = ("betting" if warn else "bootstrap") if interval == "auto" else interval
        chosen = (
            boot
            if method == "bootstrap"
            else {k: Interval(v.mean, bet.low, bet.high, v.n, level) for k, v in boot.items()}
        )
        results.append(
            Evaluation(
                target=frozen.label,
                replicate=int(replicate),
                fit_days=int(fit_days),
                n_trials=n,
                n_days=int(np.unique(sub.day).size),
                ess=float(ess),
                max_weight=float(weight.max(initial=0.0)),
                zero_share=float(np.mean(weight == 0)) if n else float("nan"),
                mean_weight=mean_weight,
                pareto_k=tail,
                bandwidth=h,
                kernel=kernel,
                estimates=chosen,
                warnings=tuple(warn),
                interval=method,
                bootstrap=boot,
                betting=bet,
                day_sums=day_sums(
                    sub.day,
                    sub.reward,
                    weight,
                    sub.q_logged if model is not None else None,
                    q_target if model is not None else None,
                ),
                trials=(sub.day, sub.reward, weight),
            )
        )
    return results


#: The kinds of warning an evaluation raises, by a phrase each one's text holds.
WARNING_KINDS: dict[str, str] = {
    "effective sample size": "small effective sample size",
    "Pareto k": "heavy-tailed weights (Pareto k)",
    "mean importance weight": "mean weight away from 1",
    "cannot support": "a position the log cannot support",
}


def warning_kind(text: str) -> str:
    """The kind of an evaluation's warning (a key of :data:`WARNING_KINDS`'s values).

    Example:
        >>> warning_kind("the weights' tail has Pareto k = 0.91 (> 0.7): ...")
        'heavy-tailed weights (Pareto k)'
    """
    for phrase, kind in WARNING_KINDS.items():
        if phrase in text:
            return kind
    return text


def weight_warnings(ess: float, n: int, tail: float) -> list[str]:
    """Warnings from the weights alone: too small an effective sample, too heavy a tail.

    Example:
        >>> [warning_kind(w) for w in weight_warnings(20.0, 1000, 0.9)]
        ['small effective sample size', 'heavy-tailed weights (Pareto k)']
    """
    out = []
    if ess < MIN_ESS:
        out.append(
            f"effective sample size {ess:.1f} of {n} trials (< {MIN_ESS:g}): the estimate rests "
            "on a handful of trials"
        )
    elif n and ess / n < MIN_ESS_SHARE:
        out.append(
            f"effective sample size {ess:.1f} is {ess / n:.1%} of the {n} trials (< "
            f"{MIN_ESS_SHARE:.0%}): the weights are too uneven for the day bootstrap"
        )
    if np.isfinite(tail) and tail > MAX_PARETO_K:
        out.append(
            f"the weights' tail has Pareto k = {tail:.2f} (> {MAX_PARETO_K:g}): a few trials "
            "carry the estimate and its variance may not be finite"
        )
    return out


def _support(sub: TrialTerms, weight: NDArray[np.float64], n_pos: int) -> list[str]:
    """Warnings where the target chooses positions no weighted evaluation trial was logged at."""
    if not sub.reward.size:
        return []
    share = sub.target_position_share.mean(axis=0)
    out = []
    for k in range(n_pos):
        supported = np.any((sub.position == k) & (weight > 0))
        if share[k] >= SUPPORT_SHARE and not supported:
            out.append(
                f"the target chooses position {k + 1} in {share[k]:.0%} of its decisions, but no "
                "evaluation trial there has a positive weight: the log cannot support the target"
            )
    return out
