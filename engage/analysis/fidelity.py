"""Fidelity of the constant-cost engine: does it learn like the exact GP?

Use these functions to check that a study run on :class:`~engage.surrogates.HilbertGP` (the
``fast`` engine) says what the paper's exact GP would have said. Two questions, two tools:

- :func:`compare_learning_curves` -- *outcomes*. Two logs of one strategy on the same replicates
  (same seed, so the same people and the same uniforms, :mod:`engage.runs.simulation`), one per
  engine: are their learning curves distinguishable? Replicates are the unit: every statistic is
  over per-replicate paired differences. The headline test is an equivalence test (TOST), because
  "no significant difference" alone would reward running too few replicates.
- :func:`posterior_error_along_run` -- *posteriors*. One log replayed into both engines at the
  same hyperparameters: the largest difference of posterior mean and standard deviation over
  the whole time x distance domain, at checkpoints along the run. Replaying one log isolates
  the approximation error from the divergence of decisions that it may cause.

:func:`decision_agreement` says how often the two runs' decisions coincide trial for trial;
:func:`engage.plots.fidelity.plot_learning_curve_comparison` and
:func:`engage.plots.fidelity.plot_posterior_error` draw the two answers.

Example:
    >>> import pandas as pd
    >>> log = pd.DataFrame({"replicate": [0, 0, 1, 1, 2, 2], "day": [1, 2] * 3,
    ...                     "success": [True, False, False, True, True, True]})
    >>> result = compare_learning_curves(log, log)
    >>> result.mean_difference, result.equivalent, result.fraction_days_containing_zero
    (0.0, True, 1.0)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

from engage.analysis.intervals import mean_interval
from engage.runs.logs import validate_log
from engage.surrogates import Surrogate, make_surrogate
from engage.system.errors import ConfigError, LogFormatError
from engage.system.threads import single_threaded
from engage.system.validation import Integer, check
from engage.world.scenario import Scenario

__all__ = [
    "DEFAULT_MARGIN",
    "POSTERIOR_TOLERANCE",
    "LearningCurveComparison",
    "compare_learning_curves",
    "decision_agreement",
    "posterior_error_along_run",
]

#: Equivalence margin of :func:`compare_learning_curves`: one percentage point of success rate.
DEFAULT_MARGIN = 0.01

#: The tolerance the constant-cost engine is built to meet against the exact GP
#: (:mod:`engage.surrogates.hilbert`): drawn on :func:`engage.plots.fidelity.plot_posterior_error`.
POSTERIOR_TOLERANCE = 1e-4


@dataclass(frozen=True)
class LearningCurveComparison:
    """Paired comparison of two engines' learning curves (:func:`compare_learning_curves`).

    Differences are ``a - b``, in success-rate units (0.01 = one percentage point).

    Args:
        daily: One row per day: ``day``; ``success_a``, ``success_b`` (mean daily success rate
            across replicates) with their Student-t ``level`` intervals ``success_a_ci_low``,
            ``success_a_ci_high``, ``success_b_ci_low``, ``success_b_ci_high``; ``difference``
            (mean paired difference) with its paired interval ``ci_low``, ``ci_high``;
            ``contains_zero`` (False where the interval is undefined: one replicate);
            ``replicates``.
        replicates: ``R``, the number of paired replicates.
        days: Number of days compared.
        level: Coverage of the intervals; the tests are at ``alpha = 1 - level``.
        margin: Equivalence margin ``delta``.
        success_a: Mean over replicates of the per-replicate mean success over all days, ``a``.
        success_b: The same for ``b``.
        mean_difference: Mean over replicates of ``D_r`` (see
            :func:`compare_learning_curves`).
        ci_low: Lower end of the paired Student-t ``level`` interval of the mean of ``D_r``.
        ci_high: Upper end of that interval.
        t_p_value: Two-sided paired t-test p-value of ``H0: E[D] = 0``.
        tost_p_value: TOST p-value of ``H0: |E[D]| >= margin``.
        equivalent: ``tost_p_value < alpha``: the curves are equivalent within ``margin``.
        different: ``t_p_value < alpha``: a difference is detected.
        fraction_days_containing_zero: Share of days whose paired interval contains 0.
        conclusion: The verdict in one sentence, with the numbers.
        labels: Names of the two runs ``(a, b)``.
    """

    daily: pd.DataFrame
    replicates: int
    days: int
    level: float
    margin: float
    success_a: float
    success_b: float
    mean_difference: float
    ci_low: float
    ci_high: float
    t_p_value: float
    tost_p_value: float
    equivalent: bool
    different: bool
    fraction_days_containing_zero: float
    conclusion: str
    labels: tuple[str, str] = ("a", "b")

    @property
    def verdict(self) -> str:
        """The verdict: equivalent and not different means indistinguishable.

        One of ``"indistinguishable"``, ``"equivalent but different"``, ``"different"``, or
        ``"inconclusive"`` (neither equivalence nor a difference shown).
        """
        if self.equivalent:
            return "equivalent but different" if self.different else "indistinguishable"
        return "different" if self.different else "inconclusive"

    def table(self) -> pd.DataFrame:
        """The overall numbers as a two-column table (``quantity``, ``value``), for a report."""
        pp = 100.0
        a, b = self.labels
        rows = [
            ("paired replicates", f"{self.replicates}"),
            ("days", f"{self.days}"),
            (f"mean success, {a} (all days)", f"{pp * self.success_a:.2f}%"),
            (f"mean success, {b} (all days)", f"{pp * self.success_b:.2f}%"),
            (
                f"mean difference {a} - {b} [{100 * self.level:.0f}% paired t interval]",
                f"{pp * self.mean_difference:+.3f} pp [{pp * self.ci_low:+.3f}, "
                f"{pp * self.ci_high:+.3f}]",
            ),
            ("paired t-test of no difference: p", f"{self.t_p_value:.3g}"),
            (
                f"TOST, margin ±{pp * self.margin:g} pp: p",
                f"{self.tost_p_value:.3g} ({'equivalent' if self.equivalent else 'not shown'}"
                f" at alpha = {1 - self.level:.2g})",
            ),
            (
                f"days whose {100 * self.level:.0f}% paired interval contains 0",
                f"{round(self.fraction_days_containing_zero * self.days)} / {self.days}",
            ),
            ("verdict", self.verdict),
        ]
        return pd.DataFrame(rows, columns=["quantity", "value"])


def _paired_daily(log_a: pd.DataFrame, log_b: pd.DataFrame) -> pd.DataFrame:
    """Per (replicate, day): success rates ``rate_a`` and ``rate_b`` of the two logs."""
    rates = []
    for label, log in (("a", log_a), ("b", log_b)):
        missing = [c for c in ("replicate", "day", "success") if c not in log.columns]
        if missing:
            raise LogFormatError(
                f"compare_learning_curves: log_{label} lacks column(s) {', '.join(missing)}; "
                "it needs replicate, day and success (see engage.runs.simulation.LOG_COLUMNS)"
            )
        if len(log) == 0:
            raise LogFormatError(f"compare_learning_curves: log_{label} has no rows")
        success = log["success"].astype(float)
        frame = success.groupby([log["replicate"], log["day"]]).mean().rename(f"rate_{label}")
        rates.append(frame)
    keys_a, keys_b = set(rates[0].index), set(rates[1].index)
    if keys_a != keys_b:
        only = sorted(keys_a ^ keys_b)[:5]
        raise LogFormatError(
            "compare_learning_curves: the logs must cover the same (replicate, day) pairs "
            f"(the same replicates run for the same days); they differ at {only}"
        )
    return pd.concat(rates, axis=1).reset_index()


def _tost(d: np.ndarray, margin: float) -> tuple[float, float]:
    """Paired t-test p-value of ``E[d] = 0`` and TOST p-value of ``|E[d]| >= margin``."""
    n = d.size
    mean = float(d.mean())
    sd = float(d.std(ddof=1))
    if sd == 0.0:  # every replicate differs by the same amount (e.g. identical logs)
        p_t = 1.0 if mean == 0.0 else 0.0
        return p_t, 0.0 if abs(mean) < margin else 1.0
    se = sd / math.sqrt(n)
    p_t = float(2.0 * stats.t.sf(abs(mean) / se, n - 1))
    p_lower = float(stats.t.sf((mean + margin) / se, n - 1))  # H0: E[d] <= -margin
    p_upper = float(stats.t.cdf((mean - margin) / se, n - 1))  # H0: E[d] >= +margin
    return p_t, max(p_lower, p_upper)


def compare_learning_curves(
    log_a: pd.DataFrame,
    log_b: pd.DataFrame,
    level: float = 0.95,
    margin: float = DEFAULT_MARGIN,
    labels: tuple[str, str] = ("a", "b"),
) -> LearningCurveComparison:
    """Paired comparison of two learning curves over the same replicates and days.

    For replicate ``r`` and day ``d`` let ``s^a_rd`` and ``s^b_rd`` be the two runs' daily
    success rates ``|T_s| / |T|``. Per day, the paired differences ``s^a_rd - s^b_rd`` over the
    ``R`` replicates give the mean difference and its Student-t ``level`` interval. Overall, each
    replicate's mean over days ``D_r = mean_d (s^a_rd - s^b_rd)`` (the gap between its two
    learning curves, averaged over the run) is tested two ways, at ``alpha = 1 - level``:

    - **equivalence** (TOST, Schuirmann 1987): ``H0: |E[D]| >= margin`` against
      ``H1: |E[D]| < margin``, rejected when both one-sided t-tests reject -- equivalently, when
      the ``1 - 2 alpha`` interval of the mean lies inside ``(-margin, margin)``. This is the
      test that the curves *cannot be told apart*: it can only pass with enough replicates;
    - **difference**: the two-sided paired t-test of ``H0: E[D] = 0``.

    With zero spread (every ``D_r`` equal, e.g. identical logs) the tests are decided exactly:
    the t-test p-value is 1 if the difference is 0 (else 0), the TOST p-value 0 if it lies
    inside the margin (else 1).

    Args:
        log_a: Trial log of the first run (columns ``replicate``, ``day``, ``success``).
        log_b: Trial log of the second run, on the same replicates and days.
        level: Coverage of the intervals, ``1 - alpha`` of the tests.
        margin: Equivalence margin on ``E[D]`` in success-rate units (default 0.01: one
            percentage point).
        labels: Names of the two runs in the ``conclusion``.

    Returns:
        The :class:`LearningCurveComparison`.

    Raises:
        LogFormatError: A log lacks a column or is empty, or the logs cover different
            (replicate, day) pairs.
        ConfigError: ``level`` is not in (0, 1) or ``margin`` is not positive.

    Example:
        >>> import pandas as pd
        >>> a = pd.DataFrame({"replicate": [0, 1, 2, 3], "day": 1,
        ...                   "success": [True, False, True, True]})
        >>> b = a.assign(success=[False, False, False, True])
        >>> result = compare_learning_curves(a, b, margin=0.05)
        >>> round(result.mean_difference, 2), result.verdict
        (0.5, 'inconclusive')
    """
    if not 0.0 < level < 1.0:
        raise ConfigError(f"level = {level!r}: must lie in (0, 1)")
    if not (math.isfinite(margin) and margin > 0.0):
        raise ConfigError(f"margin = {margin!r}: must be a positive number")
    paired = _paired_daily(log_a, log_b)
    paired["difference"] = paired["rate_a"] - paired["rate_b"]
    alpha = 1.0 - level

    rows = []
    for day, group in paired.groupby("day", sort=True):
        ci = mean_interval(group["difference"], level)
        run_a = mean_interval(group["rate_a"], level)
        run_b = mean_interval(group["rate_b"], level)
        rows.append(
            {
                "day": int(day),
                "success_a": run_a.mean,
                "success_a_ci_low": run_a.low,
                "success_a_ci_high": run_a.high,
                "success_b": run_b.mean,
                "success_b_ci_low": run_b.low,
                "success_b_ci_high": run_b.high,
                "difference": ci.mean,
                "ci_low": ci.low,
                "ci_high": ci.high,
                "contains_zero": bool(ci.low <= 0.0 <= ci.high),
                "replicates": ci.n,
            }
        )
    daily = pd.DataFrame(rows)

    per_replicate = paired.groupby("replicate")[["rate_a", "rate_b", "difference"]].mean()
    d = per_replicate["difference"].to_numpy(dtype=float)
    n = d.size
    overall = mean_interval(d, level)
    p_t, p_tost = _tost(d, margin) if n >= 2 else (float("nan"), float("nan"))
    equivalent = bool(p_tost < alpha)
    different = bool(p_t < alpha)
    fraction = float(daily["contains_zero"].mean())

    result = LearningCurveComparison(
        daily=daily,
        replicates=n,
        days=len(daily),
        level=level,
        margin=margin,
        success_a=float(per_replicate["rate_a"].mean()),
        success_b=float(per_replicate["rate_b"].mean()),
        mean_difference=overall.mean,
        ci_low=overall.low,
        ci_high=overall.high,
        t_p_value=p_t,
        tost_p_value=p_tost,
        equivalent=equivalent,
        different=different,
        fraction_days_containing_zero=fraction,
        conclusion="",
        labels=labels,
    )
    return _with_conclusion(result)


def _with_conclusion(result: LearningCurveComparison) -> LearningCurveComparison:
    a, b = result.labels
    pp = 100.0
    if result.replicates < 2:
        text = f"Inconclusive: {result.replicates} paired replicate(s); the tests need at least 2."
    else:
        lead = {
            "indistinguishable": f"{a} and {b} cannot be told apart",
            "equivalent but different": (
                f"{a} and {b} differ detectably, but by less than ±{pp * result.margin:g} pp"
            ),
            "different": f"{a} and {b} differ",
            "inconclusive": (
                f"inconclusive: no difference detected, but equivalence within "
                f"±{pp * result.margin:g} pp is not shown either (too few replicates?)"
            ),
        }[result.verdict]
        text = (
            f"{lead[0].upper()}{lead[1:]}: mean success difference {a} - {b} "
            f"{pp * result.mean_difference:+.3f} pp [{pp * result.ci_low:+.3f}, "
            f"{pp * result.ci_high:+.3f}] ({100 * result.level:.0f}%, {result.replicates} paired "
            f"replicates x {result.days} days); TOST (margin ±{pp * result.margin:g} pp) "
            f"p = {result.tost_p_value:.2g}; paired t-test p = {result.t_p_value:.2g}; "
            f"{round(result.fraction_days_containing_zero * result.days)} of {result.days} daily "
            "intervals contain 0."
        )
    return LearningCurveComparison(**{**result.__dict__, "conclusion": text})


def decision_agreement(log_a: pd.DataFrame, log_b: pd.DataFrame) -> pd.DataFrame:
    """Per replicate: how long two runs of one strategy make the same decisions.

    Both runs meet the same people (one world stream per replicate), so trial ``k`` of a
    replicate is the same person at the same time in both logs; the decisions (position and
    distance) coincide until the two models first disagree enough to change one.

    Args:
        log_a: Trial log (columns ``replicate``, ``trial``, ``time_h``, ``position``,
            ``distance_m``).
        log_b: Trial log of the same replicates and days.

    Returns:
        One row per replicate: ``trials``, ``same_decisions`` (share of trials with the same
        position and distance, to 1e-9 m), ``first_difference`` (the first trial that differs,
        ``-1`` if none).

    Raises:
        LogFormatError: A column is missing, or the logs' trials are not the same people (their
            replicates, trial numbers or times differ).
    """
    columns = ["replicate", "trial", "time_h", "position", "distance_m"]
    for label, log in (("a", log_a), ("b", log_b)):
        missing = [c for c in columns if c not in log.columns]
        if missing:
            raise LogFormatError(
                f"decision_agreement: log_{label} lacks column(s) {', '.join(missing)}"
            )
    a = log_a[columns].sort_values(["replicate", "trial"]).reset_index(drop=True)
    b = log_b[columns].sort_values(["replicate", "trial"]).reset_index(drop=True)
    same_people = len(a) == len(b) and bool(
        (a["replicate"].to_numpy() == b["replicate"].to_numpy()).all()
        and (a["trial"].to_numpy() == b["trial"].to_numpy()).all()
        and np.allclose(a["time_h"].to_numpy(), b["time_h"].to_numpy(), rtol=0, atol=1e-9)
    )
    if not same_people:
        raise LogFormatError(
            "decision_agreement: the logs do not meet the same people (replicates, trial numbers "
            "or times differ); run both with the same seed, replicates and days"
        )
    same = (a["position"].to_numpy() == b["position"].to_numpy()) & np.isclose(
        a["distance_m"].to_numpy(), b["distance_m"].to_numpy(), rtol=0.0, atol=1e-9
    )
    frame = a[["replicate", "trial"]].assign(same=same)
    rows = []
    for replicate, group in frame.groupby("replicate", sort=True):
        differ = group.loc[~group["same"], "trial"]
        rows.append(
            {
                "replicate": int(replicate),
                "trials": len(group),
                "same_decisions": float(group["same"].mean()),
                "first_difference": int(differ.iloc[0]) if len(differ) else -1,
            }
        )
    return pd.DataFrame(rows)


def posterior_error_along_run(
    scenario: Scenario,
    log: pd.DataFrame,
    preset: str = "paper",
    n_checkpoints: int = 24,
    replicates: Sequence[int] | None = None,
    n_time: int = 13,
    n_distance: int = 51,
) -> pd.DataFrame:
    """Replay a trial log into the exact GP and the constant-cost engine; compare posteriors.

    The trials of each chosen replicate are fed, in order, to an
    :class:`~engage.surrogates.ExactIncrementalGP` and to a
    :class:`~engage.surrogates.HilbertGP` (both from :func:`make_surrogate` with
    ``preset``: the same hyperparameters, and for ``paper`` the
    :data:`~engage.surrogates.PAPER_BASIS`), all replicates batched together. At each
    checkpoint -- after the same number ``n`` of trials in every replicate -- both are evaluated
    on an ``n_time x n_distance`` grid spanning the whole time x distance domain, for every
    position, and the largest absolute differences of the posterior mean and standard
    deviation (the latent ``f``'s, Eqs 5-6) are recorded.

    Both models see exactly the same data, so this isolates the approximation error from the
    decision divergence it may cause in a simulation. Hyperparameters stay at the preset's
    starting values (the ``fitted`` preset's refits are not replayed).

    Args:
        scenario: The world of the log (domain and positions).
        log: Trial log (``time_h``, ``position``, ``distance_m``, ``success``; ``replicate`` and
            ``trial``/``day`` when present).
        preset: ``"paper"`` or ``"fitted"`` (:func:`~engage.surrogates.make_surrogate`).
        n_checkpoints: Number of checkpoints, equally spaced in trials up to the shortest of the
            chosen replicates' runs (which ends the replay).
        replicates: Replicates to replay (default: all in the log).
        n_time: Grid times, equally spaced over the time domain, ends included.
        n_distance: Grid distances, likewise.

    Returns:
        One row per (replicate, checkpoint, position): ``replicate``, ``trials`` (observed so
        far, over all positions), ``day`` (of the last of them; NaN without a ``day`` column),
        ``position`` (1-based), ``n`` (trials at that position), ``max_abs_mean_error``,
        ``max_abs_std_error``.

    Raises:
        LogFormatError: The log is malformed or holds none of the chosen replicates.
        ConfigError: An unknown preset, or ``n_checkpoints``, ``n_time`` or ``n_distance``
            below 1, 2 and 2.

    Example:
        >>> from engage import SimulationConfig, load_scenario, simulate
        >>> from engage.strategies import make_strategy
        >>> world = load_scenario("paper")
        >>> log = simulate(world, make_strategy("random"), SimulationConfig(n_days=1,
        ...                n_replicates=2))
        >>> errors = posterior_error_along_run(world, log, n_checkpoints=2)
        >>> sorted(errors["replicate"].unique().tolist()), len(errors)
        ([0, 1], 12)
        >>> bool(errors["max_abs_mean_error"].max() < 1e-4)
        True
    """
    for name, value, minimum in (
        ("n_checkpoints", n_checkpoints, 1),
        ("n_time", n_time, 2),
        ("n_distance", n_distance, 2),
    ):
        check(name, value, Integer(minimum))
    log = validate_log(
        log, "log", scenario.n_positions, scenario.time_bounds_h, scenario.distance_bounds_m
    )
    if "replicate" not in log.columns:
        log = log.assign(replicate=0)
    chosen = sorted(log["replicate"].unique().tolist()) if replicates is None else list(replicates)
    order = ["replicate", "trial"] if "trial" in log.columns else ["replicate"]
    log = log[log["replicate"].isin(chosen)].sort_values(order, kind="stable")
    present = [r for r in chosen if r in set(log["replicate"].tolist())]
    if len(present) != len(chosen) or not chosen:
        raise LogFormatError(
            f"posterior_error_along_run: replicates {chosen} requested; the log holds "
            f"{sorted(set(log['replicate'].tolist()))[:10]}"
        )

    groups = [log[log["replicate"] == r] for r in chosen]
    n_reps, n_pos = len(chosen), scenario.n_positions
    n_stop = min(len(g) for g in groups)
    checkpoints = np.unique(np.round(np.linspace(0, n_stop, n_checkpoints + 1)[1:]).astype(int))
    checkpoints = checkpoints[checkpoints > 0]

    position = _stack(groups, "position", n_stop, np.int64) - 1
    time_h = _stack(groups, "time_h", n_stop, np.float64)
    distance_m = _stack(groups, "distance_m", n_stop, np.float64)
    y = _stack(groups, "success", n_stop, np.float64)
    if "day" in log.columns:
        day = _stack(groups, "day", n_stop, np.float64)
    else:
        day = np.full((n_reps, n_stop), np.nan)

    grid_t = np.linspace(*scenario.time_bounds_h, n_time)
    grid_d = np.linspace(*scenario.distance_bounds_m, n_distance)
    trials = (position, time_h, distance_m, y)
    with single_threaded():
        # The fast engine batches over replicates; the exact one runs a replicate at a time, so
        # its factors stay in cache (batched, it would stream them from memory).
        fast = make_surrogate(preset, "fast")
        fast.start(n_reps, n_pos, scenario.time_bounds_h, scenario.distance_bounds_m)
        mean_f, std_f, _ = _replay(fast, trials, checkpoints, grid_t, grid_d)
        mean_err = np.empty((checkpoints.size, n_reps, n_pos))
        std_err = np.empty_like(mean_err)
        counts = np.empty((checkpoints.size, n_reps, n_pos), dtype=np.int64)
        for b in range(n_reps):
            exact = make_surrogate(preset, "exact")
            exact.start(1, n_pos, scenario.time_bounds_h, scenario.distance_bounds_m)
            p_b, t_b, d_b, y_b = (column[b : b + 1] for column in trials)
            one = (p_b, t_b, d_b, y_b)
            mean_e, std_e, counts[:, b : b + 1] = _replay(exact, one, checkpoints, grid_t, grid_d)
            # max over grid times and distances: C x T x 1 x P x G -> C x P
            mean_err[:, b] = np.abs(mean_e - mean_f[:, :, b : b + 1]).max(axis=(1, 4))[:, 0]
            std_err[:, b] = np.abs(std_e - std_f[:, :, b : b + 1]).max(axis=(1, 4))[:, 0]

    rows = [
        {
            "replicate": replicate,
            "trials": int(stop),
            "day": day[b, stop - 1],
            "position": p + 1,
            "n": int(counts[c, b, p]),
            "max_abs_mean_error": float(mean_err[c, b, p]),
            "max_abs_std_error": float(std_err[c, b, p]),
        }
        for b, replicate in enumerate(chosen)
        for c, stop in enumerate(checkpoints)
        for p in range(n_pos)
    ]
    return pd.DataFrame(rows)


def _stack(groups: list[pd.DataFrame], name: str, n: int, dtype: type) -> np.ndarray:
    """The first ``n`` values of column ``name`` of each group, ``B x n``."""
    return np.stack([g[name].to_numpy(dtype=dtype)[:n] for g in groups])


def _replay(
    model: Surrogate,
    trials: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    checkpoints: np.ndarray,
    grid_t: np.ndarray,
    grid_d: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Feed ``(position, time, distance, y)`` (each ``B x n``) to a started ``model``.

    Returns:
        At each checkpoint, on the grid: means and standard deviations ``C x T x B x P x G``
        (``T`` grid times, ``G`` grid distances), and the trial counts ``C x B x P``.
    """
    position, time_h, distance_m, y = trials
    n_reps = position.shape[0]
    active = np.ones(n_reps, dtype=bool)
    means, stds, counts = [], [], []
    done = 0
    for stop in checkpoints:
        for k in range(done, stop):
            model.observe(position[:, k], time_h[:, k], distance_m[:, k], y[:, k], active)
        done = stop
        mean_c, std_c = [], []
        for t in grid_t:
            mean, var = model.predict_grid(np.full(n_reps, t), grid_d)
            mean_c.append(mean)
            std_c.append(np.sqrt(np.maximum(var, 0.0)))
        means.append(mean_c)
        stds.append(std_c)
        counts.append(np.asarray(model.n_observations))
    return np.asarray(means), np.asarray(stds), np.asarray(counts)
