"""What the paper's numbers depend on: its open readings varied one at a time and together.

The paper leaves several readings open (``engage.report.deviations`` lists them): the noise term of
Eq. 4 (one per kernel component, total 2, or one for the sum, 1), the unit of Table I's arrival
rates (per 30-s step or per minute), the simulation step ``Delta t`` and how often the position
is reconsidered, the width of Fig. 3's surfaces, and the form of "fit an exponential to the
learning curve". A :class:`Reading` fixes one choice of each; :data:`READINGS` holds the
paper's reading (engage's defaults), each alternative alone, and the combinations that bear on
the time constant. :func:`run_sensitivity` runs the study each reading needs (readings that
differ only in the fit share one) and measures, per reading, everything the paper reports:
the exact random and optimal rates, day 1, day 20, day 30, the converged rate, the ratio to
random at day 20, days to 50%, and ``tau`` in days and approaches, each with its 95% interval,
and which of the paper's anchors hold (:func:`engage.analysis.reproduction.anchor_verdicts`).

Example:
    >>> reading = Reading("noise-1", "noise of Eq. 4", "one noise term (total 1)",
    ...                   noise_variance=1.0)
    >>> reading.strategy_label, reading.study_name
    ('paper-mixed:noise_variance=1.0', 'noise1-dt0.5-posstep-width1')
    >>> Reading("fit-30", "fit form", "days 1-30", fit=FitForm(last_day=30)).study_name
    'noise2-dt0.5-posstep-width1'
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from engage.analysis.intervals import Interval, format_interval
from engage.analysis.reproduction import (
    Comparison,
    anchor_tau_bounds,
    anchor_verdicts,
)
from engage.analysis.resampling import percentile_interval, resample_indices
from engage.analysis.summary import replicate_day_matrix, summarize_study, time_constant_interval
from engage.analysis.time_constant import per_replicate_time_constants
from engage.paper import PAPER_VALUES
from engage.runs.study import StudyConfig, load_study, run_study, run_world_study
from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS
from engage.system.errors import ConfigError
from engage.system.randomness import as_generator
from engage.world.baselines import arrivals_per_day_expected, optimal_expected, random_expected
from engage.world.scenario import BumpModel, Scenario
from engage.world.scenario_file import load_scenario

__all__ = [
    "READINGS",
    "FitForm",
    "Reading",
    "reading_world",
    "run_sensitivity",
    "sensitivity_table",
    "tau_answer",
]

#: The paper's reading of Eq. 4's noise (engage's paper preset): one term per component.
_LITERAL_NOISE = PAPER_HYPERPARAMETERS.noise_variance


@dataclass(frozen=True)
class FitForm:
    """How "fit an exponential to the learning curve" is read.

    ``r(d) = r_inf - (r_inf - r_1) exp(-(d - 1) / tau)`` (:mod:`engage.analysis.time_constant`),
    fitted

    Args:
        last_day: to days ``1..last_day`` (``None``: every day of the run);
        r_inf: with the asymptote fixed at this rate (``None``: fitted);
        r_1: with the day-1 value fixed (``None``: fitted);
        per_replicate: to each replicate's curve, reporting the median ``tau`` across replicates
            (a percentile bootstrap of the median for its interval), instead of one fit to the
            mean curve.
    """

    last_day: int | None = None
    r_inf: float | None = None
    r_1: float | None = None
    per_replicate: bool = False

    def describe(self) -> str:
        """The form in words, e.g. ``"mean curve, days 1-30, asymptote 0.52"``."""
        parts = ["per replicate (median)" if self.per_replicate else "mean curve"]
        parts.append(f"days 1-{self.last_day}" if self.last_day else "all days")
        if self.r_inf is not None:
            parts.append(f"asymptote {self.r_inf:g}")
        if self.r_1 is not None:
            parts.append(f"start {self.r_1:g}")
        return ", ".join(parts)


@dataclass(frozen=True)
class Reading:
    """One reading of the paper's open choices.

    Args:
        key: Short identifier (a table row).
        group: Which choice it varies (``"paper's reading"``, ``"noise of Eq. 4"``, ...).
        label: The reading in words.
        noise_variance: The learner's total noise variance (the paper preset's is 2, Eq. 4 read
            literally; 1 is one noise term for the sum).
        rate_unit_s: The unit of the world's arrival rates in seconds (``None``: the world's;
            the paper's world reads Table I per 30-s step, 60 is per minute).
        step_minutes: ``Delta t`` of Algorithm 1.
        position_interval_minutes: Minutes between position decisions (``None``: every step).
        width_scale: Every bump's time and distance widths multiplied by this (Fig. 3's
            surfaces are a picture; 1 is engage's calibration to random 13% / optimal 61%).
        fit: How the exponential is fitted (:class:`FitForm`).
    """

    key: str
    group: str
    label: str
    noise_variance: float = _LITERAL_NOISE
    rate_unit_s: float | None = None
    step_minutes: float = 0.5
    position_interval_minutes: float | None = None
    width_scale: float = 1.0
    fit: FitForm = field(default_factory=FitForm)

    def __post_init__(self) -> None:
        for name in ("noise_variance", "step_minutes", "width_scale"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f"reading {self.key!r}: {name} = {value!r}: must be > 0")
        if self.rate_unit_s is not None and not (
            math.isfinite(self.rate_unit_s) and self.rate_unit_s > 0
        ):
            raise ConfigError(
                f"reading {self.key!r}: rate_unit_s = {self.rate_unit_s!r}: must be > 0 or None"
            )

    @property
    def strategy_label(self) -> str:
        """The paper's strategy with this reading's noise (a registry label)."""
        if self.noise_variance == _LITERAL_NOISE:
            return "paper-mixed"
        return f"paper-mixed:noise_variance={float(self.noise_variance)!r}"

    @property
    def study_name(self) -> str:
        """The folder of the study this reading needs (shared by readings differing in fit)."""
        parts = [f"noise{self.noise_variance:g}"]
        if self.rate_unit_s is not None:
            parts.append(f"unit{self.rate_unit_s:g}s")
        parts.append(f"dt{self.step_minutes:g}")
        interval = self.position_interval_minutes
        parts.append("posstep" if interval is None else f"pos{interval:g}min")
        parts.append(f"width{self.width_scale:g}")
        return "-".join(parts)


#: The paper's reading, every alternative alone, and the combinations that bear on ``tau``.
READINGS: tuple[Reading, ...] = (
    Reading("paper", "paper's reading", "Eq. 4 literal (noise 2), per 30 s, Delta t 30 s"),
    Reading("noise-1", "noise of Eq. 4", "one noise term for the sum (total 1)", 1.0),
    Reading("per-minute", "rate unit", "Table I's rates per minute (~41 a day)", rate_unit_s=60.0),
    Reading("dt-2", "Delta t", "Delta t = 2 min", step_minutes=2.0),
    Reading(
        "position-15", "position interval", "position reconsidered every 15 min",
        position_interval_minutes=15.0,
    ),
    Reading(
        "position-60", "position interval", "position reconsidered every hour",
        position_interval_minutes=60.0,
    ),
    Reading("narrow", "surface widths", "bumps 0.75x as wide", width_scale=0.75),
    Reading("wide", "surface widths", "bumps 1.25x as wide", width_scale=1.25),
    Reading("fit-30", "fit form", "fitted to days 1-30", fit=FitForm(last_day=30)),
    Reading("fit-ceiling", "fit form", "asymptote fixed at 52%", fit=FitForm(r_inf=0.52)),
    Reading("fit-start", "fit form", "start fixed at 18% (day 1)", fit=FitForm(r_1=0.18)),
    Reading("fit-random-start", "fit form", "start fixed at 13% (random)", fit=FitForm(r_1=0.13)),
    Reading(
        "fit-both", "fit form", "start 18% and asymptote 52% fixed",
        fit=FitForm(r_inf=0.52, r_1=0.18),
    ),
    Reading(
        "fit-replicate", "fit form", "one fit per replicate (median)",
        fit=FitForm(per_replicate=True),
    ),
    Reading(
        "per-minute+noise-1", "combination", "per minute and noise 1", 1.0, rate_unit_s=60.0
    ),
    Reading(
        "per-minute+ceiling", "combination", "per minute, asymptote fixed at 52%",
        rate_unit_s=60.0, fit=FitForm(r_inf=0.52),
    ),
)  # fmt: skip


def reading_world(reading: Reading, base: Scenario) -> Scenario:
    """``base`` with the reading's rate unit and bump widths.

    Raises:
        ConfigError: ``width_scale != 1`` on a world with a measured-grid position (a grid has
            no width to scale).

    Example:
        >>> world = reading_world(Reading("w", "g", "l", width_scale=0.5), load_scenario())
        >>> world.positions[0].model.bumps[0].time_width_h, world.name
        (0.58, 'paper (w)')
    """
    positions = base.positions
    if reading.width_scale != 1.0:
        scaled = []
        for position in base.positions:
            if not isinstance(position.model, BumpModel):
                raise ConfigError(
                    f"reading {reading.key!r}: width_scale = {reading.width_scale!r} on world "
                    f"{base.name!r}: position {position.name!r} is a measured grid, which has no "
                    "width to scale (valid: width_scale = 1, or a world of bumps)"
                )
            bumps = tuple(
                dataclasses.replace(
                    b,
                    time_width_h=b.time_width_h * reading.width_scale,
                    distance_width_m=b.distance_width_m * reading.width_scale,
                )
                for b in position.model.bumps
            )
            scaled.append(dataclasses.replace(position, model=BumpModel(bumps)))
        positions = tuple(scaled)
    arrivals = base.arrivals
    if reading.rate_unit_s is not None:
        arrivals = dataclasses.replace(arrivals, rate_unit_s=float(reading.rate_unit_s))
    if positions is base.positions and arrivals is base.arrivals:
        return base
    return dataclasses.replace(
        base, name=f"{base.name} ({reading.key})", positions=positions, arrivals=arrivals
    )


def _median_tau(
    log: pd.DataFrame, fit: FitForm, n_boot: int, seed: int, level: float
) -> tuple[Interval, Interval]:
    """Median per-replicate ``tau`` (days, approaches) with a percentile bootstrap interval."""
    days, rates, counts = replicate_day_matrix(log, fit.last_day)
    taus = per_replicate_time_constants(days, rates, r_inf=fit.r_inf, r_1=fit.r_1)
    per_day = counts.mean(axis=1)
    good = np.isfinite(taus)
    n = int(good.sum())
    nan = float("nan")
    if n < 2:
        return Interval(nan, nan, nan, n), Interval(nan, nan, nan, n)
    taus, per_day = taus[good], per_day[good]
    picks = resample_indices(n, n_boot, as_generator(seed))
    boot_days = np.median(taus[picks], axis=1)
    boot_appr = np.median(taus[picks] * per_day[picks], axis=1)
    low, high = percentile_interval(boot_days, level, min_defined=0.0)
    a_low, a_high = percentile_interval(boot_appr, level, min_defined=0.0)
    return (
        Interval(float(np.median(taus)), float(low), float(high), n),
        Interval(float(np.median(taus * per_day)), float(a_low), float(a_high), n),
    )


def _measure(
    reading: Reading,
    log: pd.DataFrame,
    world: Scenario,
    exact: dict[str, float],
    n_boot: int,
    seed: int,
    level: float,
) -> dict[str, object]:
    summary = summarize_study(log, world, level=level, n_boot=2, seed=seed)
    (values,) = summary.values()
    row: dict[str, object] = {
        "key": reading.key,
        "group": reading.group,
        "reading": reading.label,
        "fit_form": reading.fit.describe(),
        **exact,
    }
    for key in ("day1", "day20", "day30", "converged", "ratio_to_random_day20",
                "ratio_to_random_day30", "approaches_per_day"):  # fmt: skip
        for suffix in ("", "_ci_low", "_ci_high"):
            row[f"{key}{suffix}"] = float(values[f"{key}{suffix}"])
    row["days_to_50"] = float(values["days_to_50"])
    if reading.fit.per_replicate:
        tau_days, tau_appr = _median_tau(log, reading.fit, n_boot, seed, level)
        r_1, r_inf = float("nan"), float("nan")
    else:
        est = time_constant_interval(
            log, n_boot, seed, level, reading.fit.last_day, reading.fit.r_inf, reading.fit.r_1
        )
        tau_days, tau_appr = est.tau_days, est.tau_approaches
        r_1, r_inf = float(est.fit.r_1), float(est.fit.r_inf)
    row.update(tau_days.columns("time_constant_days"))
    row.update(tau_appr.columns("time_constant_approaches"))
    row["fit_r_1"], row["fit_r_inf"] = r_1, r_inf
    verdicts = anchor_verdicts(row)
    missed = [key for key, verdict in verdicts.items() if verdict == "differs"]
    row["anchors_met"] = sum(v == "reproduced" for v in verdicts.values())
    row["anchors"] = len(verdicts)
    row["anchors_missed"] = ", ".join(missed) if missed else "none"
    unmeasured = [key for key, verdict in verdicts.items() if verdict == "not measured"]
    row["anchors_not_measured"] = ", ".join(unmeasured) if unmeasured else "none"
    return row


def run_sensitivity(
    folder: str | Path,
    readings: Sequence[Reading] = READINGS,
    scenario: str | Path | Scenario = "paper",
    n_replicates: int = 300,
    n_days: int = 60,
    seed: int = 0,
    workers: int = 1,
    n_boot: int = 200,
    level: float = 0.95,
    engine: str = "fast",
    block_size: int | None = None,
    progress: bool = True,
) -> pd.DataFrame:
    """Run (or resume) the study of every reading and measure the paper's numbers under each.

    Each distinct study (:attr:`Reading.study_name`: world, noise, ``Delta t``, position
    interval) is one :func:`~engage.runs.study.run_study` of the paper's strategy (paper preset) in
    ``folder / study_name`` -- resumable, checksummed, shared by readings that differ only in
    the fit; a changed world is written to ``folder / "worlds" / <study_name>.toml`` first.
    The ratios to random divide by the exact random rate of the reading's world.

    Args:
        folder: Where the studies go (created if missing).
        readings: The readings (default :data:`READINGS`); keys must be unique.
        scenario: The base world: a built-in name, a TOML path or a :class:`Scenario`.
        n_replicates: Robots per study (the paper: 300).
        n_days: Days per robot (the paper: 60).
        seed: Root seed of every study (common random numbers across readings) and of the
            bootstraps.
        workers: Local worker processes per study.
        n_boot: Bootstrap resamples of each time constant.
        level: Coverage of every interval.
        engine: The learner's engine.
        block_size: Replicates per unit of work (:class:`~engage.runs.study.StudyConfig`; ``None``:
            its default). Fewer replicates than two default blocks run on one worker; a smaller
            block lets ``workers`` share them.
        progress: A tqdm bar over the studies.

    Returns:
        One row per reading, in the order given: ``key, group, reading, fit_form``, the world's
        exact ``random``, ``optimal`` and ``arrivals_per_day_expected``, then ``day1``,
        ``day20``, ``day30``, ``converged``, ``ratio_to_random_day20``,
        ``ratio_to_random_day30``, ``approaches_per_day``, ``time_constant_days`` and
        ``time_constant_approaches`` (each with ``_ci_low`` / ``_ci_high``), ``days_to_50``,
        the fit's ``fit_r_1`` and ``fit_r_inf``, and the anchor verdicts: ``anchors_met`` of
        ``anchors``, ``anchors_missed`` (the keys of :data:`engage.paper.PAPER_VALUES` missed) and
        ``anchors_not_measured`` (e.g. day 30 in a shorter run).

    Raises:
        ConfigError: Repeated reading keys, or a reading the world cannot take.
    """
    keys = [r.key for r in readings]
    if len(set(keys)) != len(keys):
        raise ConfigError(f"readings: keys {keys} repeat one (each row needs its own key)")
    base = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    folder = Path(folder)
    studies: dict[str, list[Reading]] = {}
    for reading in readings:
        reading_world(reading, base)  # refuse what the world cannot take before any work
        studies.setdefault(reading.study_name, []).append(reading)
    rows: dict[str, dict[str, object]] = {}
    bar = tqdm(studies.items(), desc="sensitivity studies", unit="study", disable=not progress)
    for name, group in bar:
        first = group[0]
        bar.set_postfix_str(name)
        world = reading_world(first, base)
        named = world is base and not isinstance(
            scenario, Scenario
        )  # the world as the user named it
        world_file = folder / "worlds" / f"{name}.toml"
        config = StudyConfig(
            strategies=(first.strategy_label,),
            n_replicates=n_replicates,
            n_days=n_days,
            seed=seed,
            scenario=str(scenario if named else world_file),
            preset="paper",
            engine=engine,
            step_minutes=first.step_minutes,
            position_interval_minutes=first.position_interval_minutes,
            block_size=block_size,
        )
        if named:
            run_study(config, folder / name, workers=workers, progress=False)
            log = load_study(folder / name)
        else:
            log = run_world_study(config, world, world_file, folder / name, workers)
        exact = {
            "random": random_expected(world),
            "optimal": optimal_expected(world),
            "arrivals_per_day_expected": arrivals_per_day_expected(world),
        }
        for reading in group:
            rows[reading.key] = _measure(reading, log, world, exact, n_boot, seed, level)
    return pd.DataFrame([rows[key] for key in keys])


def sensitivity_table(table: pd.DataFrame) -> pd.DataFrame:
    """:func:`run_sensitivity`'s result as the report shows it: one formatted row per reading.

    Rates in percent, every measured value with its 95% interval ``"x [low, high]"``.

    Example:
        >>> row = {"reading": "r", "fit_form": "f", "random": 0.13, "optimal": 0.61,
        ...        "days_to_50": float("nan"), "anchors_met": 7, "anchors": 10,
        ...        "anchors_missed": "day1"}
        >>> for k in ("day1", "day20", "day30", "converged", "ratio_to_random_day20",
        ...           "time_constant_days", "time_constant_approaches", "approaches_per_day"):
        ...     row |= {k: 0.5, f"{k}_ci_low": 0.4, f"{k}_ci_high": 0.6}
        >>> sensitivity_table(pd.DataFrame([row])).iloc[0]["Days to 50%"]
        'never'
    """
    rows = []
    for _, row in table.iterrows():
        days_to_50 = row["days_to_50"]
        rows.append(
            {
                "Reading": row["reading"],
                "Fit": row["fit_form"],
                "Random": f"{100 * row['random']:.1f}%",
                "Optimal": f"{100 * row['optimal']:.1f}%",
                "Day 1": format_interval(row, "day1", percent=True, fmt=".1f"),
                "Day 20": format_interval(row, "day20", percent=True, fmt=".1f"),
                "Day 30": format_interval(row, "day30", percent=True, fmt=".1f"),
                "Converged": format_interval(row, "converged", percent=True, fmt=".1f"),
                "× random, day 20": format_interval(row, "ratio_to_random_day20"),
                "Days to 50%": "never" if not math.isfinite(days_to_50) else f"{days_to_50:.0f}",
                "τ (days)": format_interval(row, "time_constant_days", fmt=".1f"),
                "τ (approaches)": format_interval(row, "time_constant_approaches", fmt=".0f"),
                "Approaches/day": format_interval(row, "approaches_per_day", fmt=".1f"),
                "Anchors met": f"{int(row['anchors_met'])}/{int(row['anchors'])}",
                "Missed": row["anchors_missed"],
            }
        )
    return pd.DataFrame(rows)


def tau_answer(table: pd.DataFrame, r_inf: float = 0.52) -> Comparison:
    """The report's answer about the time constant, from a sensitivity table and the anchors.

    "Reproduced under reading X" if some reading meets every anchor of the paper
    (:func:`~engage.analysis.reproduction.anchor_verdicts`), ``tau`` included; otherwise which
    readings reach 7 days and what they miss, the paper's reading's ``tau``, and the range of
    ``tau`` the paper's own anchors allow (:func:`~engage.analysis.reproduction.anchor_tau_bounds`,
    an exponential from day 1's ~18% to the ceiling ``r_inf``).

    Args:
        table: :func:`run_sensitivity`'s result; its first row is taken as the paper's reading.
        r_inf: The ceiling assumed for the anchors' bounds (the paper's estimate: 52%).

    Returns:
        A :class:`~engage.analysis.reproduction.Comparison` row, key ``"time_constant_readings"``.
    """
    bounds = anchor_tau_bounds(r_inf=r_inf)
    curve_only, together = bounds[-2], bounds[-1]
    paper = table.iloc[0]
    tau_days = format_interval(paper, "time_constant_days", fmt=".1f")
    tau_approaches = format_interval(paper, "time_constant_approaches", fmt=".0f")
    engage = (
        f"{tau_days} days, {tau_approaches} approaches ({paper['reading']}); "
        f"{table['time_constant_days'].min():.1f}-{table['time_constant_days'].max():.1f} days "
        f"over {len(table)} readings"
    )
    complete = table[table["anchors_met"] == table["anchors"]]
    if len(complete):
        note = "reproduced under " + "; ".join(
            f"{r['reading']} ({r['fit_form']})" for _, r in complete.iterrows()
        )
        return Comparison("time_constant_readings", _TAU_ROW, _TAU_PAPER, engage, note)
    meets_tau = [
        "time_constant_days" not in str(missed).split(", ") and math.isfinite(tau)
        for missed, tau in zip(table["anchors_missed"], table["time_constant_days"], strict=True)
    ]
    seven = table[meets_tau]
    if len(seven):
        reach = "; ".join(
            f"{r['reading']} ({format_interval(r, 'time_constant_days', fmt='.1f')} days), "
            f"incompatible with {_missed_with_values(r)}"
            for _, r in seven.iterrows()
        )
        reach = f"7 days is reached only by: {reach}"
    else:
        reach = "no reading reaches 7 days"
    width = float(together["width"])
    allowed = (
        f"tau in [{together['tau_low']:.1f}, {together['tau_high']:.1f}] days"
        if width >= 0
        else f"no tau (they miss by {-width:.1f} days)"
    )
    world_ok = [
        not {"random", "optimal", "arrivals_per_day"} & set(str(m).split(", "))
        for m in table["anchors_missed"]
    ]
    kept = table[world_ok]["time_constant_approaches"].dropna()
    in_approaches = (
        f"Readings that keep random 13%, optimal 61% and ~80 approaches a day give "
        f"{kept.min():.0f}-{kept.max():.0f} approaches (the paper: 560). "
        if len(kept)
        else ""
    )
    note = (
        f"not reproduced under any of {len(table)} readings: {reach}. {in_approaches}"
        f"The paper's anchors, read as one exponential from 18% to {r_inf:.0%}, allow {allowed}; "
        f"its three points of the curve alone (3.5x at day 20, ~4x at day 30, 50% before day 30) "
        f"allow [{curve_only['tau_low']:.1f}, {curve_only['tau_high']:.1f}] days. engage's curve "
        f"(the paper's reading) meets {int(paper['anchors_met'])} of {int(paper['anchors'])} "
        f"anchors and misses {paper['anchors_missed']}: it rises faster in its first week than "
        "an exponential through the paper's points, and the fit follows that week"
    )
    return Comparison("time_constant_readings", _TAU_ROW, _TAU_PAPER, engage, note)


#: How each anchor's measured value is shown, by :data:`engage.paper.PAPER_VALUES` key:
#: (row column, scale, format, unit).
_ANCHOR_SHOWN: dict[str, tuple[str, float, str, str]] = {
    "random": ("random", 100.0, ".1f", "%"),
    "optimal": ("optimal", 100.0, ".1f", "%"),
    "arrivals_per_day": ("approaches_per_day", 1.0, ".1f", " a day"),
    "day1": ("day1", 100.0, ".1f", "%"),
    "ratio_day20": ("ratio_to_random_day20", 1.0, ".2f", "x"),
    "ratio_day30": ("ratio_to_random_day30", 1.0, ".2f", "x"),
    "time_constant_days": ("time_constant_days", 1.0, ".1f", " days"),
    "time_constant_approaches": ("time_constant_approaches", 1.0, ".0f", ""),
    "converged": ("converged", 100.0, ".1f", "%"),
}


def _missed_with_values(row: pd.Series) -> str:
    """``"arrivals_per_day (40.8 a day; the paper: ~80), ..."`` for a row's missed anchors."""
    parts = []
    for key in str(row["anchors_missed"]).split(", "):
        if key == "days_to_50":
            days = float(row["days_to_50"])
            shown = "never" if not math.isfinite(days) else f"day {days:.0f}"
        elif key in _ANCHOR_SHOWN:
            column, scale, fmt, unit = _ANCHOR_SHOWN[key]
            shown = f"{scale * float(row[column]):{fmt}}{unit}"
        else:
            continue
        parts.append(f"{key} ({shown}; the paper: {PAPER_VALUES[key].text})")
    return ", ".join(parts) if parts else "no anchor"


_TAU_ROW = "Learning time constant under every reading of the open choices (notebook 09)"
_TAU_PAPER = "7 days (~560 approaches)"
