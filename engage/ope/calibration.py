"""Are the off-policy estimates right? Many simulated logs, each estimate beside its exact truth.

Use :func:`calibration_runs` to check engage's estimators where the answer is known: it simulates
``n_logs`` logs of each logging strategy, fits every target on each log's days ``<= D``, estimates
its value on days ``> D`` (:func:`~engage.ope.evaluate.evaluate_target`) and computes its exact
value by quadrature (:func:`~engage.ope.truth.true_value`). :func:`calibration_table` summarises
the runs per (logging strategy, target, estimator): the bias with its Monte Carlo standard error,
the root mean squared error, the share of 95% intervals that cover the truth (with its own 95%
Wilson interval), the mean interval width and the mean effective sample size.
:func:`bandwidth_bias` shows the kernel estimators' smoothing bias shrinking with the bandwidth,
exactly (no sampling): ``smoothed_value(h) - true_value`` for a deterministic target.

Example:
    >>> from engage.world.scenario_file import load_scenario
    >>> config = CalibrationConfig(logging=("random",), targets=("random",), n_logs=2, n_days=2,
    ...                            fit_days=1, n_boot=100)
    >>> runs = calibration_runs(load_scenario("paper"), config)
    >>> sorted(runs.columns)[:4], len(runs)
    (['bandwidth_m', 'betting_high', 'betting_low', 'cdr'], 2)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import joblib
import numpy as np
import pandas as pd
from numpy.typing import NDArray
from tqdm.auto import tqdm

from engage.ope.bootstrap import ESTIMATORS
from engage.ope.evaluate import MAX_PARETO_K, MIN_ESS, MIN_ESS_SHARE, evaluate_target
from engage.ope.logdata import ope_log
from engage.ope.reward_model import DEFAULT_FOLDS, CrossFitRewardModel
from engage.ope.targets import FrozenTarget, fit_target
from engage.ope.truth import TIME_PANELS, smoothed_value, true_value
from engage.paper import Z_95
from engage.runs.logs import write_log
from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies.registry import strategy_from_label
from engage.system.errors import ConfigError
from engage.system.files import json_digest
from engage.world.scenario import Scenario

__all__ = [
    "FAMILY_TARGETS",
    "CalibrationConfig",
    "DEFAULT_TARGETS",
    "bandwidth_bias",
    "calibration_runs",
    "calibration_table",
    "calibration_worlds",
    "choose_thresholds",
    "family_calibration",
    "warning_mask",
    "wilson_interval",
]

#: The six frozen targets of the issue: greedy, the paper's mixed policy, UCB, Thompson sampling,
#: random and the oracle. Thompson's law is estimated from 1,024 posterior draws per time (its
#: default 4,096 costs four times as much); the target *is* that law, and its truth is computed
#: from the same law, so this changes which policy is evaluated, not the check.
DEFAULT_TARGETS = ("greedy", "paper-mixed", "ucb", "thompson:law_draws=1024", "random", "oracle")
#: The targets of the calibration across worlds: the baseline, the two deterministic learners a
#: team would deploy, and the best possible policy.
FAMILY_TARGETS = ("random", "greedy", "ucb", "oracle")
#: The built-in worlds of the family (the paper's, and the three that change one of its features).
FAMILY_BUILTINS = ("paper", "narrow", "several-good", "flat")


@dataclass(frozen=True)
class CalibrationConfig:
    """What to simulate and evaluate.

    Args:
        logging: Strategy labels that gather the logs.
        targets: Strategy labels evaluated from each log.
        n_logs: Logs per logging strategy (replicates of one simulation).
        n_days: Days per log.
        fit_days: ``D``: targets learn from days ``<= D``, are evaluated on the rest.
        seed: Seed of the simulation (and of the bootstrap).
        n_boot: Day-bootstrap resamples per estimate.
        n_folds: Folds of the doubly robust reward model.
    """

    logging: tuple[str, ...] = ("paper-mixed", "decaying-mixed")
    targets: tuple[str, ...] = DEFAULT_TARGETS
    n_logs: int = 100
    n_days: int = 20
    fit_days: int = 10
    seed: int = 0
    n_boot: int = 1000
    n_folds: int = DEFAULT_FOLDS

    def __post_init__(self) -> None:
        if not (0 <= self.fit_days < self.n_days):
            raise ConfigError(
                f"fit_days = {self.fit_days!r}: must lie in 0..n_days - 1 = {self.n_days - 1}"
            )


def _rows(frozen: FrozenTarget, results, truth, logging: str, world: str) -> list[dict]:
    rows = []
    for result, value in zip(results, truth, strict=True):
        support = any("cannot support" in w for w in result.warnings)
        row = {
            "world": world,
            "logging": logging,
            "target": frozen.label,
            "log": result.replicate,
            "true_value": float(value),
            "n_trials": result.n_trials,
            "ess": result.ess,
            "max_weight": result.max_weight,
            "zero_share": result.zero_share,
            "pareto_k": result.pareto_k,
            **result.mean_weight.columns("mean_weight", "_low", "_high"),
            "bandwidth_m": result.bandwidth,
            "warned": bool(result.warnings),
            "support_warned": support,
        }
        for name, interval in (result.bootstrap or result.estimates).items():
            row.update(interval.columns(name, "_low", "_high"))
        if result.betting is not None:
            row["betting_low"], row["betting_high"] = result.betting.low, result.betting.high
        rows.append(row)
    return rows


def _unit(
    scenario: Scenario, config: CalibrationConfig, logging: str, world: str = ""
) -> pd.DataFrame:
    """Every target on ``config.n_logs`` logs of one logging strategy in one world."""
    sim = SimulationConfig(n_days=config.n_days, n_replicates=config.n_logs, seed=config.seed)
    data = ope_log(simulate(scenario, strategy_from_label(logging), sim), scenario)
    model = CrossFitRewardModel(data, scenario, config.fit_days, config.n_folds)
    rows: list[dict] = []
    for target in config.targets:
        frozen = fit_target(target, scenario, data, config.fit_days)
        results = evaluate_target(
            frozen, data, model, estimators=ESTIMATORS, n_boot=config.n_boot, seed=config.seed
        )
        rows += _rows(frozen, results, true_value(frozen), logging, world or scenario.name)
    return pd.DataFrame(rows)


def _unit_path(folder: Path, scenario: Scenario, config: CalibrationConfig, logging: str) -> Path:
    """``<folder>/<logging>-<digest>.parquet``: the digest names the world and the settings."""
    settings = {**dataclasses.asdict(config), "logging": logging, "scenario": repr(scenario)}
    digest = json_digest(settings)[:12]
    name = "".join(c if c.isalnum() or c in "-_" else "_" for c in logging)
    return folder / f"{name}-{digest}.parquet"


def calibration_runs(
    scenario: Scenario,
    config: CalibrationConfig = CalibrationConfig(),
    folder: str | Path | None = None,
    n_jobs: int = 1,
    progress: bool = False,
) -> pd.DataFrame:
    """One row per (logging strategy, target, log): the truth, each estimate and its interval.

    Columns ``world`` (the scenario's name), ``logging``, ``target``, ``log``, ``true_value``,
    ``n_trials``, ``ess``, ``max_weight``, ``zero_share``, ``pareto_k``, ``bandwidth_m``,
    ``warned`` (the evaluation carried a warning), ``support_warned``, ``betting_low`` /
    ``betting_high``, and for each estimator ``ips``, ``ips_low``, ``ips_high`` (and ``snips``,
    ``dr``, ``cdr``): the bootstrap's intervals.

    Args:
        scenario: The world.
        config: What to simulate and evaluate.
        folder: Keep each logging strategy's rows there as Parquet (named by a digest of the
            world and the settings) and reuse them on the next call: a rerun computes only
            what is missing.
        n_jobs: Logging strategies evaluated side by side (joblib processes).
        progress: Show a progress bar (one step per logging strategy).
    """
    return family_calibration({scenario.name: scenario}, config, folder, n_jobs, progress)


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion.

    Example:
        >>> [round(x, 3) for x in wilson_interval(95, 100)]
        [0.888, 0.978]
    """
    if n == 0:
        return float("nan"), float("nan")
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return float(centre - half), float(centre + half)


_DIAGNOSTICS = ("ess", "n_trials", "pareto_k", "mean_weight_low", "mean_weight_high")


def _warned(group: pd.DataFrame) -> NDArray[np.bool_]:
    """Which runs warn under the thresholds in force (or as recorded, without diagnostics)."""
    if all(c in group for c in _DIAGNOSTICS):
        return warning_mask(group, MIN_ESS_SHARE, MAX_PARETO_K, MIN_ESS)
    if "warned" in group:
        return group["warned"].to_numpy(dtype=bool)
    return np.zeros(len(group), dtype=bool)


def calibration_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Per (logging, target, estimator): bias +- its Monte Carlo error, RMSE, coverage, width.

    Columns ``logging``, ``target``, ``estimator``, ``n_logs``, ``bias``, ``bias_se`` (the
    standard error of the mean error over logs), ``bias_z`` (``bias / bias_se``), ``rmse``,
    ``coverage`` (share of intervals holding the truth), ``coverage_low``/``coverage_high`` (its
    Wilson 95% interval), ``width`` (mean interval width), ``ess`` (mean effective sample size),
    ``bandwidth_m`` (mean bandwidth, NaN for targets with a density), ``warned`` (share of logs
    whose evaluation carried a warning), ``coverage_unwarned`` (coverage over the others) and
    ``coverage_auto`` (coverage of ``interval="auto"``: the betting interval where a run warned,
    this estimator's bootstrap interval where it did not). Where the runs hold the diagnostics,
    ``warned`` is recomputed with the thresholds in force
    (:data:`~engage.ope.evaluate.MIN_ESS_SHARE`, :data:`~engage.ope.evaluate.MAX_PARETO_K`).
    With a ``world`` column (the family's runs) the cells are (world, logging, target). The
    estimator ``betting`` is IPS's estimate with the betting interval (:mod:`engage.ope.betting`).
    """
    out = []
    keys = (["world"] if "world" in runs else []) + ["logging", "target"]
    for key, group in runs.groupby(keys, sort=False):
        cell = dict(zip(keys, key, strict=True))
        for name in (*ESTIMATORS, "betting"):
            point = "ips" if name == "betting" else name
            if f"{name}_low" not in group or point not in group:
                continue
            error = (group[point] - group["true_value"]).to_numpy()
            ok = np.isfinite(error)
            error = error[ok]
            covered = (
                (group[f"{name}_low"] <= group["true_value"])
                & (group["true_value"] <= group[f"{name}_high"])
            ).to_numpy()[ok]
            n = int(ok.sum())
            warned = _warned(group)[ok]
            betting = (
                (
                    (group["betting_low"] <= group["true_value"])
                    & (group["true_value"] <= group["betting_high"])
                ).to_numpy()[ok]
                if "betting_low" in group
                else covered
            )
            auto = np.where(warned, betting, covered)
            se = float(error.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
            low, high = wilson_interval(int(covered.sum()), n)
            out.append(
                {
                    **cell,
                    "estimator": name,
                    "n_logs": n,
                    "bias": float(error.mean()) if n else float("nan"),
                    "bias_se": se,
                    "bias_z": float(error.mean() / se) if n > 1 and se > 0 else float("nan"),
                    "rmse": float(np.sqrt(np.mean(error**2))) if n else float("nan"),
                    "coverage": float(covered.mean()) if n else float("nan"),
                    "coverage_low": low,
                    "coverage_high": high,
                    "width": float(
                        (group[f"{name}_high"] - group[f"{name}_low"]).to_numpy()[ok].mean()
                    ),
                    "ess": float(group["ess"].mean()),
                    "ess_share": (
                        float((group["ess"] / group["n_trials"]).mean())
                        if "n_trials" in group
                        else float("nan")
                    ),
                    "bandwidth_m": float(pd.to_numeric(group["bandwidth_m"]).mean()),
                    "warned": float(warned.mean()) if n else float("nan"),
                    "coverage_unwarned": (
                        float(covered[~warned].mean()) if (~warned).any() else float("nan")
                    ),
                    "coverage_auto": float(auto.mean()) if n else float("nan"),
                }
            )
    return pd.DataFrame(out)


def bandwidth_bias(
    frozen: FrozenTarget,
    bandwidths: np.ndarray,
    kernel: str = "gaussian",
    time_panels: int = TIME_PANELS,
) -> pd.DataFrame:
    """The kernel estimators' exact smoothing bias at each bandwidth, averaged over the logs.

    ``smoothed_value(h) - true_value`` per log (:mod:`engage.ope.truth`), with exact propensities:
    the bias of kernel IPS in expectation. Columns ``bandwidth_m``, ``bias`` (mean over logs),
    ``abs_bias`` (mean of its absolute value), and ``slope``: the local log-log slope of
    ``abs_bias`` against ``h`` (2 for point masses inside ``D``, 1 for those at an end).
    """
    truth = true_value(frozen, time_panels)
    rows = []
    for h in np.asarray(bandwidths, dtype=float):
        bias = smoothed_value(frozen, float(h), kernel, time_panels) - truth
        rows.append(
            {"bandwidth_m": h, "bias": float(bias.mean()), "abs_bias": float(np.abs(bias).mean())}
        )
    table = pd.DataFrame(rows)
    log_h, log_b = np.log(table["bandwidth_m"]), np.log(table["abs_bias"].clip(lower=1e-300))
    table["slope"] = np.gradient(log_b, log_h) if len(table) > 1 else np.nan
    return table


def calibration_worlds(n_generated: int = 8, seed: int = 0) -> dict[str, Scenario]:
    """The family the estimators are checked on: the built-ins and ``n_generated`` drawn worlds.

    The drawn worlds (:func:`engage.world.family.generate_world`) have 4-6 positions, days of
    8-16 hours and distance ranges of 3-5 m, so that no promise rests on the paper's 12-hour,
    3-position, 3.5-metre world. Names are ``gen-<seed>``.

    Example:
        >>> worlds = calibration_worlds(2)
        >>> list(worlds)
        ['paper', 'narrow', 'several-good', 'flat', 'gen-0', 'gen-1']
    """
    from engage.world.family import WorldSpec, generate_world
    from engage.world.scenario_file import load_scenario

    worlds = {name: load_scenario(name) for name in FAMILY_BUILTINS}
    spec = WorldSpec(n_positions=(4, 6), day_length_h=(8.0, 16.0), max_distance_m=(3.0, 5.0))
    for k in range(n_generated):
        worlds[f"gen-{seed + k}"] = generate_world(seed + k, spec)
    return worlds


def family_calibration(
    worlds: dict[str, Scenario],
    config: CalibrationConfig | None = None,
    folder: str | Path | None = None,
    n_jobs: int = 1,
    progress: bool = False,
) -> pd.DataFrame:
    """:func:`calibration_runs` over several worlds: one unit per (world, logging strategy).

    The rows carry a ``world`` column (the dictionary's keys). Units are kept in ``folder`` as
    :func:`calibration_runs` keeps them, and run side by side in ``n_jobs`` processes. The
    default configuration: :data:`FAMILY_TARGETS`, 50 logs per logging strategy.
    """
    if config is None:
        config = CalibrationConfig(targets=FAMILY_TARGETS, n_logs=50)
    units = [(name, lg) for name in worlds for lg in config.logging]
    paths: dict[tuple[str, str], Path] = {}
    if folder is not None:
        Path(folder).mkdir(parents=True, exist_ok=True)
        paths = {u: _unit_path(Path(folder), worlds[u[0]], config, u[1]) for u in units}
    done = {u: pd.read_parquet(p) for u, p in paths.items() if p.exists()}
    todo = [u for u in units if u not in done]
    bar = tqdm(total=len(units), initial=len(done), desc="ope family", disable=not progress)
    if todo:
        results = joblib.Parallel(n_jobs=min(n_jobs, len(todo)), return_as="generator")(
            joblib.delayed(_unit)(worlds[name], config, lg, name) for name, lg in todo
        )
        for unit, frame in zip(todo, results, strict=True):
            if unit in paths:
                write_log(frame, paths[unit])
            done[unit] = frame
            bar.update()
    bar.close()
    return pd.concat([done[u] for u in units], ignore_index=True)


def warning_mask(
    runs: pd.DataFrame, min_ess_share: float, max_pareto_k: float, min_ess: float = 30.0
) -> NDArray[np.bool_]:
    """Which runs a rule warns on, as :func:`engage.ope.evaluate.evaluate_target` does.

    A run is warned when its effective sample size is below ``min_ess`` or below the share
    ``min_ess_share`` of its trials, when its weights' Pareto k exceeds ``max_pareto_k``, when
    its mean weight's interval leaves out 1, or when the log cannot support a position the
    target chooses.
    """
    share = (runs["ess"] / runs["n_trials"]).to_numpy()
    k = runs["pareto_k"].to_numpy(dtype=float)
    mean_weight = ~((runs["mean_weight_low"] <= 1.0) & (1.0 <= runs["mean_weight_high"]))
    support = (
        runs["support_warned"].to_numpy(dtype=bool)
        if "support_warned" in runs
        else np.zeros(len(runs), dtype=bool)
    )
    return (
        (runs["ess"].to_numpy() < min_ess)
        | (share < min_ess_share)
        | (np.isfinite(k) & (k > max_pareto_k))
        | mean_weight.to_numpy()
        | support
    )


def choose_thresholds(
    runs: pd.DataFrame,
    estimators: tuple[str, ...] = ("ips", "snips", "dr", "cdr"),
    floor: float = 0.9,
    shares: tuple[float, ...] = (0.0, 0.02, 0.03, 0.05, 0.075, 0.1, 0.15, 0.2),
    ks: tuple[float, ...] = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0, float("inf")),
    min_runs: int = 10,
) -> pd.DataFrame:
    """Every (ESS share, Pareto k) rule with its worst unwarned cell and its share of warnings.

    A cell is a (world, logging, target). A rule *holds* when, in every cell with at least
    ``min_runs`` unwarned runs, the day bootstrap's coverage over the unwarned runs is at least
    ``floor`` for each estimator. Sorted by holding first, then by the fewest warnings: the first
    row is the rule to choose.
    """
    keys = [c for c in ("world", "logging", "target") if c in runs]
    covered = {
        name: (runs[f"{name}_low"] <= runs["true_value"])
        & (runs["true_value"] <= runs[f"{name}_high"])
        for name in estimators
        if f"{name}_low" in runs
    }
    rows = []
    for share in shares:
        for k in ks:
            warned = warning_mask(runs, share, k)
            frame = runs[keys].assign(warned=warned, **covered)
            quiet = frame[~frame.warned]
            sizes = quiet.groupby(keys).size()
            per_cell = quiet.groupby(keys)[list(covered)].mean()
            per_cell = per_cell.loc[sizes[sizes >= min_runs].index]
            worst = float(per_cell.min().min()) if len(per_cell) else float("nan")
            rows.append(
                {
                    "min_ess_share": share,
                    "max_pareto_k": k,
                    "warned": float(warned.mean()),
                    "worst_unwarned_coverage": worst,
                    "holds": bool(worst >= floor),
                }
            )
    table = pd.DataFrame(rows)
    return table.sort_values(["holds", "warned"], ascending=[False, True], ignore_index=True)
