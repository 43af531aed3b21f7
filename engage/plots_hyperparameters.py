"""Fixed (Table I) against fitted hyperparameters: the numbers and figures of notebook 05.

Use this module to compare two variants of one learner run on the *same* replicates of a study
(e.g. ``"paper-mixed:preset=paper"`` and ``"paper-mixed:preset=fitted"``), and to show how the
fitted hyperparameters move over the days:

* :func:`per_replicate_outcomes` -- per (strategy, replicate): the day-1 success rate, the
  converged rate (mean of the last :data:`~engage.analysis.CONVERGED_DAYS` days) and the
  cumulative expected regret, defined exactly as in :func:`engage.analysis.summarize_study`.
* :func:`paired_differences` -- ``other - baseline`` of those values, paired by replicate. Both
  variants meet the same people at the same times (common random numbers), so the paired
  interval is much tighter than the difference of two independent intervals.
* :func:`paired_regret_by_day` -- the same paired difference of the cumulative regret, day by day.
* :func:`hyperparameter_bands` / :func:`plot_hyperparameter_trajectories` -- the median and a
  quantile band across models of each fitted hyperparameter after each daily refit
  (:meth:`engage.strategies.LearningStrategy.hyperparameter_trace`), per position, with the
  paper's fixed value and the fitting box.
* :func:`plot_paired_regret` -- that paired difference by day with its 95% band (the regret of
  each strategy is :func:`engage.plots.plot_cumulative_regret`).

Every interval is a Student-t interval across replicates (:func:`engage.analysis.mean_interval`).

Example:
    >>> import pandas as pd
    >>> outcomes = pd.DataFrame({"strategy": ["a", "a", "b", "b"], "replicate": [0, 1, 0, 1],
    ...                          "day1": [0.1, 0.2, 0.2, 0.4], "converged": 0.5,
    ...                          "cumulative_regret": [10.0, 12.0, 8.0, 9.0]})
    >>> paired_differences(outcomes, "a", "b")["cumulative_regret"].mean
    -2.5
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from engage.analysis import (
    CONVERGED_DAYS,
    Interval,
    daily_rates,
    expected_regret,
    mean_interval,
)
from engage.errors import InputDataError
from engage.plots import _POSITION_COLOURS
from engage.scenario import Scenario
from engage.surrogates import (
    DEFAULT_BOUNDS,
    PAPER_HYPERPARAMETERS,
    GPHyperparameters,
    HyperparameterBounds,
)

__all__ = [
    "HYPERPARAMETER_LABELS",
    "OUTCOMES",
    "hyperparameter_bands",
    "paired_differences",
    "paired_regret_by_day",
    "per_replicate_outcomes",
    "plot_hyperparameter_trajectories",
    "plot_paired_regret",
]

#: Axis label of each :class:`~engage.surrogates.base.GPHyperparameters` field, in field order.
HYPERPARAMETER_LABELS: dict[str, str] = {
    "time_lengthscale_h": "time lengthscale $l_t$ (h)",
    "distance_lengthscale_m": "distance lengthscale $l_d$ (m)",
    "time_outputscale": "time outputscale $s_t$",
    "distance_outputscale": "distance outputscale $s_d$",
    "noise_variance": "noise variance $\\sigma^2$",
    "mean_constant": "constant mean $c$",
}

#: The per-replicate outcomes of :func:`per_replicate_outcomes`, in order.
OUTCOMES: tuple[str, ...] = ("day1", "converged", "cumulative_regret")


def per_replicate_outcomes(log: pd.DataFrame, scenario: Scenario) -> pd.DataFrame:
    """Per (strategy, replicate): ``day1``, ``converged`` and ``cumulative_regret``.

    ``day1`` is the replicate's success rate on day 1 (NaN without an approach that day);
    ``converged`` the mean of its daily rates over the log's last
    :data:`~engage.analysis.CONVERGED_DAYS` days (days without approaches skipped);
    ``cumulative_regret`` its expected regret against the oracle summed over the run
    (:func:`~engage.analysis.expected_regret`). The means of these columns across replicates are
    :func:`~engage.analysis.summarize_study`'s ``day1``, ``converged`` and ``cumulative_regret``.

    Args:
        log: Trial log with ``strategy, replicate, day, time_h, p_true, success``.
        scenario: The world that produced the log.

    Returns:
        One row per (strategy, replicate), sorted.
    """
    rates = daily_rates(log)
    keys = ["strategy", "replicate"]
    last = int(rates["day"].max())
    day1 = rates[rates["day"] == 1].set_index(keys)["success_rate"].rename("day1")
    window = rates[rates["day"] > last - CONVERGED_DAYS]
    converged = window.groupby(keys, observed=True)["success_rate"].mean().rename("converged")
    regret = expected_regret(log, scenario).groupby(keys, observed=True)["regret"].sum()
    out = pd.concat([day1, converged, regret.rename("cumulative_regret")], axis=1)
    return out.reset_index().sort_values(keys, kind="stable").reset_index(drop=True)


def _paired(frame: pd.DataFrame, column: str, baseline: str, other: str) -> pd.Series:
    """``other - baseline`` of ``column`` per replicate (replicates both have, NaNs dropped)."""
    names = set(frame["strategy"].astype(str))
    missing = [s for s in (baseline, other) if s not in names]
    if missing:
        raise InputDataError(f"no strategy {missing[0]!r} to pair; the frame holds {sorted(names)}")
    wide = frame.assign(strategy=frame["strategy"].astype(str)).pivot(
        index="replicate", columns="strategy", values=column
    )
    return (wide[other] - wide[baseline]).dropna()


def paired_differences(
    outcomes: pd.DataFrame, baseline: str, other: str, level: float = 0.95
) -> dict[str, Interval]:
    """``other - baseline`` of each of :data:`OUTCOMES`, paired by replicate, with intervals.

    Args:
        outcomes: :func:`per_replicate_outcomes` of a log holding both strategies.
        baseline: The reference strategy label (e.g. ``"paper-mixed:preset=paper"``).
        other: The compared label (e.g. ``"paper-mixed:preset=fitted"``).
        level: Coverage of the Student-t intervals of the mean paired difference.

    Returns:
        ``{outcome: Interval}``; ``n`` counts the replicates both strategies ran.

    Raises:
        InputDataError: ``baseline`` or ``other`` is not in ``outcomes``.
    """
    return {
        column: mean_interval(_paired(outcomes, column, baseline, other), level)
        for column in OUTCOMES
    }


def paired_regret_by_day(
    log: pd.DataFrame, scenario: Scenario, baseline: str, other: str, level: float = 0.95
) -> pd.DataFrame:
    """Per day: the mean paired difference ``other - baseline`` of the cumulative regret.

    Returns:
        Columns ``day``, ``difference``, ``ci_low``, ``ci_high``, ``replicates``.

    Raises:
        InputDataError: ``baseline`` or ``other`` is not in ``log``.
    """
    regret = expected_regret(log, scenario)
    rows = []
    for day, group in regret.groupby("day", sort=True):
        ci = mean_interval(_paired(group, "cumulative_regret", baseline, other), level)
        rows.append(
            {
                "day": int(day),
                "difference": ci.mean,
                "ci_low": ci.low,
                "ci_high": ci.high,
                "replicates": ci.n,
            }
        )
    return pd.DataFrame(rows, columns=["day", "difference", "ci_low", "ci_high", "replicates"])


def hyperparameter_bands(trace: pd.DataFrame, low: float = 0.1, high: float = 0.9) -> pd.DataFrame:
    """Per (position, day, hyperparameter): the median and ``low``/``high`` quantiles over models.

    Args:
        trace: :meth:`~engage.strategies.LearningStrategy.hyperparameter_trace` (columns ``day``,
            ``replicate``, ``position`` and the :data:`HYPERPARAMETER_LABELS` fields).
        low: Lower quantile of the band.
        high: Upper quantile of the band.

    Returns:
        Long format: ``position, day, hyperparameter, median, low, high, models``.

    Raises:
        InputDataError: The trace is empty (a fixed preset) or lacks a column.
    """
    needed = ["day", "position", *HYPERPARAMETER_LABELS]
    missing = [c for c in needed if c not in trace.columns]
    if trace.empty or missing:
        raise InputDataError(
            "hyperparameter_bands: the trace is empty or lacks "
            f"{', '.join(missing) or 'rows'}; give the hyperparameter_trace() of a strategy "
            "with the fitted preset after simulate()"
        )
    long = trace.melt(
        id_vars=["position", "day"],
        value_vars=list(HYPERPARAMETER_LABELS),
        var_name="hyperparameter",
    )
    grouped = long.groupby(["position", "day", "hyperparameter"], sort=True)["value"]
    out = grouped.agg(
        median="median",
        low=lambda v: v.quantile(low),
        high=lambda v: v.quantile(high),
        models="size",
    )
    return out.reset_index()


def plot_hyperparameter_trajectories(
    trace: pd.DataFrame,
    paper: GPHyperparameters = PAPER_HYPERPARAMETERS,
    bounds: HyperparameterBounds = DEFAULT_BOUNDS,
    position_names: list[str] | None = None,
    low: float = 0.1,
    high: float = 0.9,
) -> Figure:
    """The fitted hyperparameters by day: median and quantile band across models, per position.

    One panel per hyperparameter. The fitting box is shaded grey at its ends (dotted lines), and
    the paper's fixed value is a dashed black line where it lies inside the box; where it does
    not (Table I's total noise variance 2 against the box ``[0.01, 1]``) the panel says so.
    Positive hyperparameters whose box spans more than a decade are drawn on a log axis.

    Args:
        trace: :meth:`~engage.strategies.LearningStrategy.hyperparameter_trace`.
        paper: The fixed values to compare with (default Table I).
        bounds: The fitting box.
        position_names: Names of positions ``1..P`` for the legend (default ``"position k"``).
        low: Lower quantile of the band.
        high: Upper quantile of the band.
    """
    bands = hyperparameter_bands(trace, low, high)
    box = dict(bounds.items())
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.8), sharex=True, constrained_layout=True)
    positions = sorted(bands["position"].unique())
    models = int(bands["models"].max())
    for ax, (name, label) in zip(axes.ravel(), HYPERPARAMETER_LABELS.items(), strict=True):
        lower, upper = box[name]
        for k in positions:
            sub = bands[(bands["hyperparameter"] == name) & (bands["position"] == k)]
            colour = _POSITION_COLOURS[(int(k) - 1) % len(_POSITION_COLOURS)]
            title = position_names[int(k) - 1] if position_names else f"position {k}"
            ax.plot(sub["day"], sub["median"], color=colour, lw=1.6, label=f"{k}: {title}")
            ax.fill_between(sub["day"], sub["low"], sub["high"], color=colour, alpha=0.2, lw=0)
        for end in (lower, upper):
            ax.axhline(end, color="grey", ls=":", lw=1)
        value = float(getattr(paper, name))
        if lower <= value <= upper:
            ax.axhline(value, color="black", ls="--", lw=1.2, label="paper (Table I)")
            note = f"paper: {value:g}"
        else:
            note = f"paper: {value:g}, outside the fitting box [{lower:g}, {upper:g}]"
        ax.text(
            0.98,
            0.88,
            note,
            transform=ax.transAxes,
            ha="right",
            va="top",
            fontsize=8,
            bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 1.5},
        )
        if lower > 0 and upper / lower > 10:
            ax.set_yscale("log")
        pad = 0.05 * (upper - lower)
        ax.set_ylim(
            *(
                (lower / 1.3, upper * 1.3)
                if ax.get_yscale() == "log"
                else (lower - pad, upper + pad)
            )
        )
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel(label)
        ax.set_title(label.split(" $")[0].capitalize(), fontsize=10)
    axes[0, 0].set_xlim(1, max(float(bands["day"].max()), 2.0))
    for ax in axes[-1]:
        ax.set_xlabel("Day (hyperparameters after that day's refit)")
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=9)
    fig.suptitle(
        f"Fitted hyperparameters: median and {100 * low:.0f}–{100 * high:.0f}% band across "
        f"{models} models per position (dotted: fitting box)",
        fontsize=11,
    )
    return fig


def plot_paired_regret(difference: pd.DataFrame, label: str = "") -> Figure:
    """The paired difference of the cumulative regret by day, with its 95% band.

    The regret of each strategy by day is :func:`engage.plots.plot_cumulative_regret`; this
    figure shows what that one cannot: the difference per replicate, whose interval is far
    tighter than the two strategies' bands suggest (common random numbers).

    Args:
        difference: :func:`paired_regret_by_day`.
        label: What was subtracted from what, for the y-axis (e.g. ``"fitted − paper"``).
    """
    fig, ax = plt.subplots(figsize=(7.5, 4.2), constrained_layout=True)
    ax.plot(
        difference["day"],
        difference["difference"],
        color="black",
        lw=1.5,
        label="mean paired difference",
    )
    ax.fill_between(
        difference["day"],
        difference["ci_low"],
        difference["ci_high"],
        color="grey",
        alpha=0.3,
        lw=0,
        label="95% interval",
    )
    ax.axhline(0.0, color="grey", ls="--", lw=1)
    ax.set_xlabel("Day")
    ax.set_ylabel(f"Cumulative regret difference {f'({label})' if label else ''}".strip())
    ax.set_title("Cumulative expected regret, paired by replicate (same people, same times)")
    ax.set_xlim(left=1)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(loc="best", fontsize=9)
    return fig
