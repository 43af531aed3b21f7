"""Strategies ranked across a seeded family of generated worlds, and what flips the ranking.

Do the paper's conclusions (its policy learns, ends near its ceiling, beats random several times
over) and the ranking of engage's strategies hold beyond its one world? :func:`run_world_ranking`
runs a seeded, resumable study in each world of :func:`engage.world.family.generate_worlds` and
returns one row per (world, strategy): regret and final rate with 95% intervals, the rank
(:func:`rank_strategies`) and the world's :func:`world_features`; :func:`load_world_ranking` reads
it back. :func:`win_counts` says how often each strategy wins, :func:`paper_conclusion` (and
:func:`conclusion_summary`) where the paper's policy ends near its ceiling and above random, and
:func:`ranking_flips` (in full :func:`feature_correlations`) which world features go with one
strategy beating another.

Example:
    >>> from engage.world.scenario_file import load_scenario
    >>> features = world_features(load_scenario("paper"))
    >>> features["n_positions"], features["optimum_switches"], round(features["random"], 2)
    (3, 2, 0.13)
    >>> RankingConfig(n_worlds=3, n_replicates=2, n_days=2).study_config("paper").n_days
    2
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats
from tqdm.auto import tqdm

from engage.analysis.intervals import format_interval, mean_interval
from engage.analysis.reproduction import Comparison
from engage.analysis.summary import daily_rates, expected_regret
from engage.runs.study import (
    StudyConfig,
    check_study_folder,
    load_manifest,
    load_study,
    run_world_study,
)
from engage.strategies import MixedPolicy
from engage.system.errors import ConfigError
from engage.system.validation import Integer, check
from engage.world.baselines import arrivals_per_day_expected, optimal_expected, random_expected
from engage.world.family import generate_worlds
from engage.world.scenario import BumpModel, GridModel, Scenario
from engage.world.scenario_file import load_scenario

__all__ = [
    "EXPLOIT_SHARE", "FINAL_DAYS", "NEAR_CEILING", "PAIR_COLUMNS", "RANKING_COLUMNS",
    "REPORT_STRATEGIES", "WORLD_FEATURES", "RankingConfig", "conclusion_comparison",
    "conclusion_features", "conclusion_summary", "feature_correlations", "load_world_ranking",
    "paper_conclusion", "rank_comparison", "rank_comparison_table", "rank_strategies",
    "ranking_flips", "regret_table", "run_world_ranking", "win_counts", "world_features",
]  # fmt: skip

#: The report's strategy set: the paper's policy, its variants, two other learners, the baselines.
REPORT_STRATEGIES: tuple[str, ...] = (
    "paper-mixed", "decaying-mixed", "ucb", "thompson", "paper-mixed:likelihood=bernoulli",
    "random", "oracle",
)  # fmt: skip
#: Days at the end of a run whose success rates make its final rate.
FINAL_DAYS = 3
#: A policy "ends near its ceiling" when its final rate is at least this share of the ceiling.
NEAR_CEILING = 0.9
#: Share of the mixed policy's decisions whose position and distance both follow the model (its
#: mean or upper-bound branch, not the uniform one): ``P^p_ci x P^d_ci`` = 0.9 x 0.9 = 0.81
#: (Table I); the paper's ceiling is ``(.81)61% + (.19)13%`` (Sec. IV).
EXPLOIT_SHARE: float = (
    MixedPolicy().probabilities("position")[1] * MixedPolicy().probabilities("distance")[1]
)
#: The features :func:`world_features` gives, each a column of the ranking table.
WORLD_FEATURES: tuple[str, ...] = (
    "n_positions", "n_bumps", "grid_positions", "random", "optimal", "optimal_over_random",
    "ceiling", "arrivals_per_day", "optimum_switches", "good_fraction",
)  # fmt: skip
#: The ranking table's columns before the world features.
RANKING_COLUMNS: tuple[str, ...] = (
    "world", "strategy",
    *(f"{name}{suffix}" for name in ("cumulative_regret", "regret_per_approach", "final_rate")
      for suffix in ("", "_ci_low", "_ci_high")),
    "replicates", "rank", "best", "clear_best",
)  # fmt: skip
#: The per-pair columns of :func:`feature_correlations` and :func:`ranking_flips`.
PAIR_COLUMNS: tuple[str, ...] = (
    "strategy_a", "strategy_b", "worlds", "a_wins", "b_wins", "flips", "mean_difference",
)  # fmt: skip
ORACLE, RANDOM = "oracle", "random"
#: The sub-folder of a ranking folder that holds the worlds' TOML files.
WORLDS = "worlds"


@dataclass(frozen=True)
class RankingConfig:
    """Everything that defines a ranking across generated worlds.

    Every world (``generate_worlds(n_worlds, world_seed)``) runs the same study: ``strategies``
    for ``n_replicates`` robots x ``n_days`` days, seeded from ``seed``. The defaults are smaller
    than the paper's 300 x 60 on purpose: a study's cost is per arrival and almost independent of
    the number of replicates (simulated as one batch), so worlds x strategies x days is the budget
    (``docs/performance.md`` has timings). Ten days cover the learning phase (on the paper's world
    its policy is within about 8% of its converged rate by day 10); thirty replicates give
    intervals.

    Args:
        n_worlds: How many generated worlds (an integer >= 2).
        world_seed: The first world's seed (world ``i`` is ``generate_world(world_seed + i)``).
        strategies: Strategy labels (:mod:`engage.strategies.registry`); must include
            ``"oracle"`` (the regret's reference) and ``"random"`` (the floor).
        n_replicates: Robots per strategy and world (an integer >= 2, for intervals).
        n_days: Days per robot.
        seed: Root seed of every world's study.
        preset: The learners' preset unless a label sets one
        (:class:`~engage.runs.study.StudyConfig`). engine: The learners' engine unless a label sets
        one.

    Raises:
        ConfigError: A field is invalid (the message names it, its value and what is valid).
    """

    n_worlds: int = 20
    world_seed: int = 100
    strategies: tuple[str, ...] = REPORT_STRATEGIES
    n_replicates: int = 30
    n_days: int = 10
    seed: int = 0
    preset: str = "paper"
    engine: str = "fast"

    def __post_init__(self) -> None:
        check("n_worlds", self.n_worlds, Integer(2))
        check("world_seed", self.world_seed, Integer(0))
        check(
            "n_replicates", self.n_replicates, Integer(2), why=" (an interval needs two replicates)"
        )
        if isinstance(self.strategies, str) or not isinstance(self.strategies, Sequence):
            raise ConfigError(f"strategies = {self.strategies!r}: must be a tuple of labels")
        object.__setattr__(self, "strategies", tuple(self.strategies))
        missing = [name for name in (ORACLE, RANDOM) if name not in self.strategies]
        if missing:
            raise ConfigError(
                f"strategies = {list(self.strategies)}: must include 'oracle' (the regret's "
                f"reference) and 'random' (the floor); {missing[0]!r} is missing"
            )
        self.study_config("paper")  # days, seed, labels, preset and engine, as a study checks

    def worlds(self) -> list[Scenario]:
        """The generated worlds, in seed order."""
        return generate_worlds(self.n_worlds, self.world_seed)

    def study_config(self, scenario: str) -> StudyConfig:
        """The study every world runs, on ``scenario`` (a built-in name or a TOML file's path)."""
        shared = ("strategies", "n_replicates", "n_days", "seed", "preset", "engine")
        return StudyConfig(scenario=scenario, **{name: getattr(self, name) for name in shared})


def world_features(scenario: Scenario) -> dict[str, float]:
    """What distinguishes one world from another, as numbers (the :data:`WORLD_FEATURES`).

    - ``n_positions``; ``n_bumps``, over the bump positions; ``grid_positions``, measured grids;
    - ``random``, ``optimal``: the exact rates of the baselines (:mod:`engage.world.baselines`;
      random on
      a coarser rule than its default, exact to about 1e-8 and far cheaper on grids), and
      ``optimal_over_random``, how much there is to learn;
    - ``ceiling``: ``EXPLOIT_SHARE * optimal + (1 - EXPLOIT_SHARE) * random``, the paper's
      estimate of its mixed policy's ceiling (Sec. IV: "(.81)61% + (.19)13%"): knowing the world,
      it still decides at random 19% of the time;
    - ``arrivals_per_day``: expected approaches a day;
    - ``optimum_switches``: how often the oracle's position changes over the day
      (:meth:`~engage.world.scenario.Scenario.optimal_position` on 2401 times): 0 is easy to
      exploit;
    - ``good_fraction``: the share of a 60 x 50 (time x distance) grid over every position where
      ``p >= 0.5 * max_probability``: small when the good region is a needle to find.

    Args:
        scenario: The world.

    Returns:
        ``{feature: value}`` in the order of :data:`WORLD_FEATURES`, counts as ``int``.
    """
    models = [position.model for position in scenario.positions]
    random = random_expected(scenario, time_panels=120, distance_panels=50)
    optimal = optimal_expected(scenario)
    best = scenario.optimal_position(np.linspace(*scenario.time_bounds_h, 2401))
    t, d = np.linspace(*scenario.time_bounds_h, 60), np.linspace(*scenario.distance_bounds_m, 50)
    surfaces = [scenario.surface(k, t, d) for k in range(scenario.n_positions)]
    return {
        "n_positions": scenario.n_positions,
        "n_bumps": sum(len(m.bumps) for m in models if isinstance(m, BumpModel)),
        "grid_positions": sum(isinstance(m, GridModel) for m in models),
        "random": random,
        "optimal": optimal,
        "optimal_over_random": optimal / random,
        "ceiling": EXPLOIT_SHARE * optimal + (1.0 - EXPLOIT_SHARE) * random,
        "arrivals_per_day": arrivals_per_day_expected(scenario),
        "optimum_switches": int(np.count_nonzero(np.diff(best))),
        "good_fraction": float(np.mean(np.array(surfaces) >= 0.5 * scenario.max_probability)),
    }


def run_world_ranking(
    config: RankingConfig,
    folder: str | Path,
    workers: int = 1,
    progress: bool = True,
    worlds: Sequence[Scenario] | None = None,
) -> pd.DataFrame:
    """Run (or resume) every world's study into ``folder`` and rank the strategies in each.

    Each world is written to ``folder/worlds/<name>.toml`` and its study runs into
    ``folder/<name>/`` (:func:`~engage.runs.study.run_study`, on the world file's absolute path): a
    second call skips every finished unit, so an interrupted ranking resumes where it stopped.

    Args:
        config: The ranking.
        folder: Output folder (created if missing).
        workers: Worker processes for each study.
        progress: Show a tqdm bar over the worlds.
        worlds: Rank in these worlds instead of the generated ones (``config.worlds()``), with
            the same study in each: e.g. ``[load_scenario("paper")]`` for a reference beside
            the family (names must differ; they name the folders).

    Returns:
        One row per (world, strategy), in seed and config order; the columns
        :data:`RANKING_COLUMNS` (the last three: :func:`rank_strategies`), then
        :data:`WORLD_FEATURES`. ``cumulative_regret`` is a replicate's expected regret
        (:func:`~engage.analysis.summary.expected_regret`) summed over its run,
        ``regret_per_approach`` the same over its approaches, ``final_rate`` its mean daily success
        rate over the last ``min(FINAL_DAYS, n_days)`` days; each a mean over ``replicates``, with
        its 95% interval.

    Raises:
        ConfigError: An invalid folder or workers, or the folder holds another ranking's studies.
        StorageError: A write failed.
        StudyInterruptedError: SIGINT or SIGTERM arrived (the finished units are kept).
    """
    return _collect(config, folder, workers, progress, run=True, worlds=worlds)


def load_world_ranking(
    config: RankingConfig, folder: str | Path, worlds: Sequence[Scenario] | None = None
) -> pd.DataFrame:
    """The table of :func:`run_world_ranking`, read from ``folder`` without running anything.

    Args:
        config: The ranking.
        folder: The folder :func:`run_world_ranking` wrote.
        worlds: The worlds it was given (``None``: the generated ones).

    Raises:
        ConfigError: A world's study is missing, of another configuration or unfinished.
        StudyIntegrityError: A unit file is damaged.
    """
    return _collect(config, folder, 1, False, run=False, worlds=worlds)


def _check_worlds(worlds: Sequence[Scenario]) -> list[Scenario]:
    """``worlds`` as a list if it is a non-empty sequence of scenarios with distinct names."""
    if isinstance(worlds, Scenario | str) or not isinstance(worlds, Sequence) or not worlds:
        raise ConfigError(f"worlds = {worlds!r}: must be a non-empty list of scenarios")
    for i, world in enumerate(worlds):
        if not isinstance(world, Scenario):
            raise ConfigError(f"worlds[{i}] = {world!r}: must be a Scenario (load_scenario)")
    names = [world.name for world in worlds]
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise ConfigError(
            f"worlds: the name {repeated[0]!r} is given {names.count(repeated[0])} times; each "
            "world needs its own name (it names the world's study folder)"
        )
    return list(worlds)


def _collect(
    config: RankingConfig,
    folder: str | Path,
    workers: int,
    progress: bool,
    run: bool,
    worlds: Sequence[Scenario] | None = None,
) -> pd.DataFrame:
    """Every world's rows, each study run first (``run``) or checked finished, then ranked."""
    chosen = config.worlds() if worlds is None else _check_worlds(worlds)
    folder = check_study_folder(folder, "ranking folder")
    tables = []
    for world in tqdm(chosen, desc="worlds", unit="world", disable=not progress):
        path, study = folder.absolute() / WORLDS / f"{world.name}.toml", folder / world.name
        if run:
            config_ = config.study_config(str(path))
            log = run_world_study(config_, world, path, study, workers, config.strategies)
        else:
            world = _check_study(config, path, study, world)
            log = load_study(study, config.strategies)
        log = log[log["replicate"] < config.n_replicates]  # a study extended beyond the config
        done = log.groupby("strategy", observed=False)["replicate"].nunique().to_dict()
        if min(done.values()) < config.n_replicates:
            raise ConfigError(
                f"{study}: replicates done {done} of {config.n_replicates}; run run_world_ranking"
            )
        tables.append(_world_table(config, world, log))
    table = rank_strategies(pd.concat(tables, ignore_index=True))
    return table[[*RANKING_COLUMNS, *WORLD_FEATURES]]


def _check_study(config: RankingConfig, path: Path, study: Path, world: Scenario) -> Scenario:
    """The world of ``study`` if it is ``world`` under ``config``; ``ConfigError`` otherwise."""
    expected = config.study_config(str(path))
    if not path.is_file() or load_manifest(study).config_hash != expected.hash():
        raise ConfigError(f"{study}: holds no study of this configuration; run run_world_ranking")
    written = load_scenario(path)
    if written != world:
        raise ConfigError(
            f"{path}: holds another world named {world.name!r} than the one given; "
            "run run_world_ranking in another folder"
        )
    return written


def _world_table(config: RankingConfig, world: Scenario, log: pd.DataFrame) -> pd.DataFrame:
    """One world's rows, before ranking: intervals over replicates, then the world's features."""
    log = log.assign(strategy=log["strategy"].astype(str))
    regret = expected_regret(log, world).groupby(["strategy", "replicate"])
    totals = regret[["regret", "approaches"]].sum()
    rates = daily_rates(log)
    window = rates[rates["day"] > config.n_days - min(FINAL_DAYS, config.n_days)]
    final = window.groupby(["strategy", "replicate"])["success_rate"].mean()
    features = world_features(world)
    rows = []
    for label in config.strategies:
        mine = totals.loc[label]
        row: dict = {"world": world.name, "strategy": label}
        row.update(mean_interval(mine["regret"]).columns("cumulative_regret"))
        row.update(
            mean_interval(mine["regret"] / mine["approaches"]).columns("regret_per_approach")
        )
        row.update(mean_interval(final.loc[label]).columns("final_rate"))
        row["replicates"] = len(mine)
        rows.append(row | features)
    return pd.DataFrame(rows)


def rank_strategies(table: pd.DataFrame) -> pd.DataFrame:
    """``table`` with each world's strategies ranked by mean cumulative regret.

    The oracle (regret 0 by construction) is not ranked. Ties are broken by the order of the
    rows, so the ranks of a world are always ``1..n``.

    Args:
        table: Columns ``world``, ``strategy``, ``cumulative_regret`` and its
            ``cumulative_regret_ci_low`` / ``_ci_high``.

    Returns:
        A copy with ``rank`` (``Int64``, 1 = lowest regret, missing for the oracle), ``best``
        (rank 1) and ``clear_best`` (best, and its interval's upper end lies below every other
        ranked strategy's lower end).
    """
    table = table.copy()
    ranked = table["strategy"] != ORACLE
    ranks = table[ranked].groupby("world", sort=False)["cumulative_regret"].rank(method="first")
    table["rank"] = ranks.reindex(table.index).astype("Int64")
    table["best"] = (table["rank"] == 1).fillna(False).astype(bool)
    table["clear_best"] = False
    for _, rows in table[ranked].groupby("world", sort=False):
        best, others = rows[rows["best"]], rows[~rows["best"]]
        if len(best) and len(others):
            clear = best["cumulative_regret_ci_high"].iloc[0] < others["cumulative_regret_ci_low"]
            table.loc[best.index, "clear_best"] = bool(clear.all())
    return table


def win_counts(table: pd.DataFrame) -> pd.DataFrame:
    """Per strategy (the oracle excluded): how often it is best, and its ranks across worlds.

    Args:
        table: A ranking table (:func:`run_world_ranking`, or any table through
            :func:`rank_strategies`).

    Returns:
        One row per strategy, sorted by mean rank: ``worlds``, ``wins`` (worlds where it has the
        lowest mean regret), ``clear_wins`` (where it is ``clear_best``), ``mean_rank``,
        ``median_rank``, ``worst_rank`` and ``mean_regret_ratio`` (its regret over the world's
        best strategy's, averaged over worlds).
    """
    rows = table[table["strategy"] != ORACLE]
    best = rows.groupby("world", sort=False)["cumulative_regret"].transform("min")
    rows = rows.assign(rank=rows["rank"].astype(float), ratio=rows["cumulative_regret"] / best)
    out = rows.groupby("strategy", sort=False).agg(
        worlds=("world", "nunique"),
        wins=("best", "sum"),
        clear_wins=("clear_best", "sum"),
        mean_rank=("rank", "mean"),
        median_rank=("rank", "median"),
        worst_rank=("rank", "max"),
        mean_regret_ratio=("ratio", "mean"),
    )
    out = out.astype({"wins": int, "clear_wins": int, "worst_rank": int})
    return out.sort_values("mean_rank", kind="stable").reset_index()


def rank_comparison(table: pd.DataFrame, reference: pd.DataFrame) -> pd.DataFrame:
    """The family's ranking beside one in each reference world, run the same way.

    Tells a change of world from a change of horizon: the report ranks the strategies on the
    paper's world over 60 days (notebook 04), the family over a shorter run; the paper's world
    ranked over that same run (:func:`run_world_ranking` with ``worlds=[load_scenario("paper")]``)
    says which of the two moved the ranking.

    Args:
        table: The family's ranking table.
        reference: A ranking table of the reference worlds (the same strategies).

    Returns:
        :func:`win_counts` of ``table`` (sorted by mean rank), then for each reference world
        ``W``: ``W_rank`` and ``W_regret`` with ``W_regret_ci_low`` / ``W_regret_ci_high``.

    Raises:
        ConfigError: The two tables rank different strategies, or a reference world is also
            one of the family's.

    Example:
        >>> family = rank_strategies(pd.DataFrame({
        ...     "world": ["w1", "w1", "w2", "w2"], "strategy": ["a", "b"] * 2,
        ...     "cumulative_regret": [1.0, 2.0, 3.0, 2.5],
        ...     "cumulative_regret_ci_low": [0.5, 1.5, 2.5, 2.0],
        ...     "cumulative_regret_ci_high": [1.5, 2.5, 3.5, 3.0]}))
        >>> paper = rank_strategies(family[family["world"] == "w1"].assign(world="paper"))
        >>> rank_comparison(family, paper)[["strategy", "wins", "mean_rank", "paper_rank"]]
          strategy  wins  mean_rank  paper_rank
        0        a     1        1.5           1
        1        b     1        1.5           2
    """
    ranked = table[table["strategy"] != ORACLE]
    mine = list(dict.fromkeys(ranked["strategy"]))
    theirs = list(dict.fromkeys(reference.loc[reference["strategy"] != ORACLE, "strategy"]))
    if sorted(mine) != sorted(theirs):
        raise ConfigError(
            f"reference: ranks the strategies {theirs}, the family {mine}; run both with the "
            "same RankingConfig"
        )
    shared = sorted(set(ranked["world"]) & set(reference["world"]))
    if shared:
        raise ConfigError(f"reference: the world {shared[0]!r} is also one of the family's")
    out = win_counts(table)
    for world, rows in reference.groupby("world", sort=False):
        rows = rows.set_index("strategy").reindex(out["strategy"])
        out[f"{world}_rank"] = rows["rank"].to_numpy()
        for suffix in ("", "_ci_low", "_ci_high"):
            out[f"{world}_regret{suffix}"] = rows[f"cumulative_regret{suffix}"].to_numpy()
    return out


def rank_comparison_table(comparison: pd.DataFrame) -> pd.DataFrame:
    """:func:`rank_comparison` for the report: one column per question, regrets as text.

    Example:
        >>> comparison = pd.DataFrame({"strategy": ["ucb"], "worlds": [20], "wins": [3],
        ...     "clear_wins": [1], "mean_rank": [1.85], "median_rank": [2.0], "worst_rank": [3],
        ...     "mean_regret_ratio": [1.1], "paper_rank": [2], "paper_regret": [141.02],
        ...     "paper_regret_ci_low": [137.7], "paper_regret_ci_high": [144.34]})
        >>> rank_comparison_table(comparison).iloc[0].to_dict()  # doctest: +NORMALIZE_WHITESPACE
        {'strategy': 'ucb', 'wins (of 20)': 3, 'clear wins': 1, 'mean rank': 1.85,
         'worst rank': 3, "rank in the paper's world": 2,
         "regret in the paper's world": '141.0 [137.7, 144.3]'}
    """
    out = pd.DataFrame({"strategy": comparison["strategy"]})
    worlds = comparison["worlds"].max() if len(comparison) else 0
    out[f"wins (of {worlds})"] = comparison["wins"]
    out["clear wins"] = comparison["clear_wins"]
    out["mean rank"] = comparison["mean_rank"]
    out["worst rank"] = comparison["worst_rank"]
    for column in comparison.columns:
        if column.endswith("_regret") and f"{column}_ci_low" in comparison:
            world = _world_label(column.removesuffix("_regret"))
            out[f"rank in {world}"] = comparison[f"{column.removesuffix('_regret')}_rank"]
            out[f"regret in {world}"] = [
                format_interval(row, column, fmt=".1f") for _, row in comparison.iterrows()
            ]
    return out


def paper_conclusion(table: pd.DataFrame, strategy: str = "paper-mixed") -> pd.DataFrame:
    """Per world: does ``strategy`` end near its ceiling, and above random?

    Args:
        table: A ranking table with ``strategy``'s and random's rows and the ``ceiling``.
        strategy: The policy whose conclusion is checked (the paper's).

    Returns:
        One row per world: ``strategy``, ``final_rate`` (and its interval), ``ceiling``,
        ``final_over_ceiling``, ``random_final_rate``, ``over_random`` (the ratio of the two final
        rates), ``near_ceiling`` (``final_rate >= NEAR_CEILING * ceiling``) and ``above_random``
        (its interval lies wholly above random's). After a short run (the default 10 days) the
        policy is still a few percent below its converged rate, which ``near_ceiling`` allows.

    Raises:
        ConfigError: ``table`` has no ``strategy`` or no ``"random"`` rows.
    """
    present = list(dict.fromkeys(table["strategy"]))
    for needed in (strategy, RANDOM):
        if needed not in present:
            raise ConfigError(f"strategy {needed!r}: not in the table (it has {present})")
    mine = table[table["strategy"] == strategy].set_index("world")
    rand = table[table["strategy"] == RANDOM].set_index("world").reindex(mine.index)
    out = mine[["final_rate", "final_rate_ci_low", "final_rate_ci_high", "ceiling"]].assign(
        final_over_ceiling=mine["final_rate"] / mine["ceiling"],
        random_final_rate=rand["final_rate"],
        over_random=mine["final_rate"] / rand["final_rate"],
        near_ceiling=mine["final_rate"] >= NEAR_CEILING * mine["ceiling"],
        above_random=mine["final_rate_ci_low"] > rand["final_rate_ci_high"],
    )
    out.insert(0, "strategy", strategy)
    return out.reset_index()


def conclusion_summary(conclusion: pd.DataFrame) -> dict[str, int | float | str]:
    """How many worlds hold the paper's conclusion, with a one-line ``summary``.

    Args:
        conclusion: :func:`paper_conclusion`'s table.

    Returns:
        ``worlds``, ``near_ceiling``, ``above_random`` (counts of worlds),
        ``median_over_random`` and ``summary``, a sentence saying all of it.
    """
    n, near = len(conclusion), int(conclusion["near_ceiling"].sum())
    above, median = int(conclusion["above_random"].sum()), float(conclusion["over_random"].median())
    name = conclusion["strategy"].iloc[0] if n else "the policy"
    summary = (
        f"{name} ends near its ceiling (>= {NEAR_CEILING:.0%} of it) in {near} of {n} worlds and "
        f"clearly above random in {above} of {n} (median {median:.1f}x random's final rate)"
    )
    counts = {"worlds": n, "near_ceiling": near, "above_random": above}
    return counts | {"median_over_random": median, "summary": summary}


def conclusion_features(conclusion: pd.DataFrame, table: pd.DataFrame) -> pd.DataFrame:
    """Which world features go with the paper's policy ending short of its ceiling.

    The Spearman correlation (:func:`scipy.stats.spearmanr`) across worlds of
    ``final_over_ceiling`` with each of :data:`WORLD_FEATURES`: a negative ``rho`` means the
    policy ends further below its ceiling as the feature grows. Uncorrected p-values; with a
    few tens of worlds, leads rather than findings.

    Args:
        conclusion: :func:`paper_conclusion`'s table.
        table: The ranking table it came from (for the worlds' features).

    Returns:
        One row per feature the table has, strongest first: ``feature``, ``rho``, ``p_value``
        (NaN where the feature is constant across the worlds or under 3 worlds compare).

    Raises:
        ConfigError: A world of ``conclusion`` is not in ``table``.
    """
    features = _world_feature_frame(table)
    missing = sorted(set(conclusion["world"]) - set(features.index))
    if missing:
        raise ConfigError(f"conclusion: the world {missing[0]!r} is not in the ranking table")
    share = conclusion.set_index("world")["final_over_ceiling"].astype(float)
    rows = []
    for name in features.columns:
        rho, p = _spearman(share, features.loc[share.index, name].astype(float))
        rows.append({"feature": name, "rho": rho, "p_value": p})
    out = pd.DataFrame(rows, columns=["feature", "rho", "p_value"])
    strength = out["rho"].abs().fillna(-1.0)
    return out.iloc[strength.sort_values(ascending=False, kind="stable").index].reset_index(
        drop=True
    )


def conclusion_comparison(
    conclusion: pd.DataFrame, config: RankingConfig, reference: pd.DataFrame | None = None
) -> Comparison:
    """The report's row on whether the paper's conclusion holds across the generated worlds.

    The paper (Sec. IV): its policy ends near ``(.81)61% + (.19)13%``, what is left when it still
    picks a random position and a random distance 10% of the time each, far above random.

    Args:
        conclusion: :func:`paper_conclusion` of the family's run.
        config: The run's configuration (its robots and days are quoted).
        reference: :func:`paper_conclusion` of the same run in reference worlds (e.g. the
            paper's), quoted beside the family.

    Returns:
        A :class:`~engage.analysis.reproduction.Comparison` row, key ``"paper_conclusion_worlds"``.

    Example:
        >>> table = pd.DataFrame({
        ...     "world": ["a", "b", "c"], "strategy": "paper-mixed", "final_rate": [0.5, 0.3, 0.2],
        ...     "final_over_ceiling": [0.95, 0.6, 0.8], "over_random": [3.0, 2.0, 1.5],
        ...     "near_ceiling": [True, False, False], "above_random": [True, True, True]})
        >>> row = conclusion_comparison(table, RankingConfig(n_worlds=3, n_days=40))
        >>> held, others = row.note.split(": ")
        >>> held
        'holds in 1 of 3 worlds after 40 days'
        >>> others
        'in the other 2 it ends at 70% of its ceiling (median; 60-80%)'
    """
    counts = conclusion_summary(conclusion)
    n, near = counts["worlds"], counts["near_ceiling"]
    share = conclusion["final_over_ceiling"]
    engage = (
        f"{counts['summary']}; {config.n_replicates} robots x {config.n_days} days per world, "
        f"final rate {_percent_range(share)} of the ceiling"
    )
    if reference is not None and len(reference):
        engage += "; " + "; ".join(
            f"in {_world_label(row['world'])}: {row['final_rate']:.1%}, "
            f"{row['final_over_ceiling']:.0%} of its ceiling, {row['over_random']:.1f}x random"
            for _, row in reference.iterrows()
        )
    short = share[~conclusion["near_ceiling"].to_numpy(dtype=bool)]
    note = f"holds in {near} of {n} worlds after {config.n_days} days"
    if len(short) == 1:
        note += f": in the other world it ends at {short.iloc[0]:.0%} of its ceiling"
    elif len(short):
        note += (
            f": in the other {len(short)} it ends at {short.median():.0%} of its ceiling "
            f"(median; {_percent_range(short)})"
        )
    paper = "ends near (.81)61% + (.19)13% ≈ 52%, about 4x random (Sec. IV)"
    return Comparison("paper_conclusion_worlds", _CONCLUSION_ROW, paper, engage, note)


def _world_label(name: str) -> str:
    """How a world is named in the report's text: ``"the paper's world"`` or ``"world NAME"``."""
    return "the paper's world" if name == "paper" else f"world {name}"


def _percent_range(values: pd.Series) -> str:
    """``"75-93%"``: the smallest and largest of ``values`` as whole percentages."""
    return f"{100 * values.min():.0f}-{100 * values.max():.0f}%"


#: The "paper vs engage" row :func:`conclusion_comparison` fills.
_CONCLUSION_ROW = "The paper's policy ends near its ceiling, across generated worlds (notebook 09)"


def feature_correlations(
    table: pd.DataFrame,
    strategy_pairs: Sequence[tuple[str, str]] | None = None,
    column: str = "cumulative_regret",
) -> pd.DataFrame:
    """Per pair of strategies and world feature: the Spearman correlation with their difference.

    For a pair ``(a, b)`` the per-world difference is ``column[a] - column[b]`` (negative where
    ``a`` does better); its Spearman correlation (:func:`scipy.stats.spearmanr`) with a feature
    says whether ``a``'s advantage grows or shrinks along it. The p-values are uncorrected for
    the many tests and, with a few tens of worlds, only indicative.

    Args:
        table: A ranking table with ``column`` and the :data:`WORLD_FEATURES` columns it has.
        strategy_pairs: The pairs; ``None``: every pair of learning strategies (neither the
            oracle nor random), in the table's order.
        column: The quantity compared, e.g. ``"regret_per_approach"``.

    Returns:
        One row per (pair, feature): :data:`PAIR_COLUMNS` (``a_wins``: worlds where ``a`` is
        lower; ``flips``: each side wins somewhere), ``feature``, ``rho`` and ``p_value`` (NaN
        where the difference (to rounding) or the feature is constant, or under 3 worlds compare).

    Raises:
        ConfigError: A pair names a strategy the table lacks.
    """
    wide = table.pivot(index="world", columns="strategy", values=column)
    features = _world_feature_frame(table)
    names = list(features.columns)
    present = list(dict.fromkeys(table["strategy"]))
    learners = [name for name in present if name not in (ORACLE, RANDOM)]
    pairs = list(itertools.combinations(learners, 2) if strategy_pairs is None else strategy_pairs)
    for name in (name for pair in pairs for name in pair):
        if name not in present:
            raise ConfigError(f"strategy_pairs: {name!r} is not in the table (it has {present})")
    rows = []
    for a, b in pairs:
        diff = (wide[a] - wide[b]).dropna()
        wins = int((diff < 0).sum()), int((diff > 0).sum())
        values = (a, b, len(diff), *wins, min(wins) > 0, float(diff.mean()))
        base = dict(zip(PAIR_COLUMNS, values, strict=True))
        for name in names:
            rho, p = _spearman(diff, features.loc[diff.index, name].astype(float))
            rows.append(base | {"feature": name, "rho": rho, "p_value": p})
        if not names:
            rows.append(base | {"feature": None, "rho": float("nan"), "p_value": float("nan")})
    return pd.DataFrame(rows, columns=[*PAIR_COLUMNS, "feature", "rho", "p_value"])


def _world_feature_frame(table: pd.DataFrame) -> pd.DataFrame:
    """One row per world of ``table``: the :data:`WORLD_FEATURES` it has, indexed by world."""
    names = [f for f in WORLD_FEATURES if f in table.columns]
    return table.drop_duplicates("world").set_index("world")[names]


def _spearman(y: pd.Series, x: pd.Series) -> tuple[float, float]:
    """Spearman's ``(rho, p)`` of ``y`` with ``x`` across worlds (:func:`scipy.stats.spearmanr`).

    NaN for both where fewer than 3 worlds compare, ``x`` is constant, or ``y`` is constant to
    rounding (its range under 1e-12 of its largest magnitude).
    """
    if len(y) < 3 or x.nunique() < 2 or not np.ptp(y) > 1e-12 * y.abs().max():
        return float("nan"), float("nan")
    result = stats.spearmanr(y.to_numpy(), x.to_numpy())
    return float(result.statistic), float(result.pvalue)


def ranking_flips(
    table: pd.DataFrame,
    strategy_pairs: Sequence[tuple[str, str]] | None = None,
    column: str = "cumulative_regret",
) -> pd.DataFrame:
    """Per pair of strategies: who wins where, and the world feature that goes with it most.

    :func:`feature_correlations` reduced to the strongest feature (largest ``|rho|``) of each
    pair (its arguments). A lead to follow, not a finding: the p-value is uncorrected for the
    features tried and, with 20 worlds, only indicative.

    Returns:
        One row per pair: the columns :data:`PAIR_COLUMNS`, then ``feature``, ``rho`` and
        ``p_value`` (all missing where no feature correlates).

    Example:
        >>> table = pd.DataFrame({"world": list("abcd"), "strategy": "ucb",
        ...                       "cumulative_regret": [1.0, 2.0, 3.0, 4.0],
        ...                       "n_positions": [2, 3, 4, 6], "optimal": [0.5, 0.7, 0.6, 0.4]})
        >>> table = pd.concat([table, table.assign(strategy="thompson", cumulative_regret=2.5)])
        >>> ranking_flips(table)[["a_wins", "b_wins", "feature", "rho"]]
           a_wins  b_wins      feature  rho
        0       2       2  n_positions  1.0
    """
    full = feature_correlations(table, strategy_pairs, column)
    strength = full["rho"].abs().fillna(-1.0)
    order = full.assign(strength=strength).sort_values("strength", ascending=False, kind="stable")
    out = order.drop_duplicates(["strategy_a", "strategy_b"]).sort_index()
    out.loc[out["strength"] < 0, "feature"] = None
    return out.drop(columns="strength").reset_index(drop=True)


def regret_table(table: pd.DataFrame) -> pd.DataFrame:
    """Worlds as rows, strategies as columns: ``"mean [low, high] (rank)"`` of cumulative regret.

    The oracle's column is left out (0 by construction); rows follow the table's world order,
    columns its strategy order. For the report's cross-world table.

    Example:
        >>> t = pd.DataFrame({"world": ["w", "w"], "strategy": ["a", "oracle"],
        ...                   "cumulative_regret": [12.3, 0.0], "cumulative_regret_ci_low":
        ...                   [10.0, 0.0], "cumulative_regret_ci_high": [14.6, 0.0],
        ...                   "rank": pd.array([1, None], dtype="Int64")})
        >>> regret_table(t).to_dict("records")
        [{'world': 'w', 'a': '12.3 [10.0, 14.6] (1)'}]
    """
    rows = table[table["strategy"] != ORACLE]
    text = [
        f"{m:.1f} [{lo:.1f}, {hi:.1f}] ({int(r)})"
        for m, lo, hi, r in zip(rows["cumulative_regret"], rows["cumulative_regret_ci_low"],
                                rows["cumulative_regret_ci_high"], rows["rank"], strict=True)
    ]  # fmt: skip
    cells = rows.assign(cell=text)
    out = cells.pivot(index="world", columns="strategy", values="cell")
    out = out.loc[list(dict.fromkeys(rows["world"])), list(dict.fromkeys(rows["strategy"]))]
    out.columns.name = None
    return out.reset_index()
