"""The strategy ranking across generated worlds (engage/analysis/ranking.py).

One tiny real ranking (3 worlds x 3 strategies x 2 replicates x 2 days, run once per module) for
the running, reading and resuming; hand-made tables, whose answers are known, for the summaries.
"""

import dataclasses
import itertools
import re

import numpy as np
import pandas as pd
import pytest
from other_world import OTHER_WORLD_TOML
from scipy import stats

import engage.runs.study
from engage.analysis.ranking import (
    EXPLOIT_SHARE,
    NEAR_CEILING,
    PAIR_COLUMNS,
    RANKING_COLUMNS,
    REPORT_STRATEGIES,
    WORLD_FEATURES,
    RankingConfig,
    conclusion_comparison,
    conclusion_features,
    conclusion_summary,
    feature_correlations,
    load_world_ranking,
    paper_conclusion,
    rank_comparison,
    rank_comparison_table,
    rank_strategies,
    ranking_flips,
    run_world_ranking,
    win_counts,
    world_features,
)
from engage.analysis.summary import daily_rates, summarize_study
from engage.runs.study import load_manifest, load_study
from engage.system.errors import ConfigError
from engage.world.baselines import arrivals_per_day_expected, optimal_expected, random_expected
from engage.world.family import generate_world
from engage.world.scenario_file import load_scenario, scenario_from_text

STRATEGIES = ("paper-mixed", "random", "oracle")
#: Worlds 112-114: two or three positions each, bumps and measured grids mixed.
CONFIG = RankingConfig(n_worlds=3, world_seed=112, strategies=STRATEGIES, n_replicates=2, n_days=2)
WORLD_NAMES = ["generated-112", "generated-113", "generated-114"]


@pytest.fixture(scope="module")
def ranked(tmp_path_factory):
    """``(folder, table)`` of the tiny ranking."""
    folder = tmp_path_factory.mktemp("ranking")
    return folder, run_world_ranking(CONFIG, folder, progress=False)


# -- the configuration --------------------------------------------------------------------------


def test_defaults_are_the_reports():
    config = RankingConfig()
    assert (config.n_worlds, config.world_seed, config.n_replicates, config.n_days) == (
        20,
        100,
        30,
        10,
    )
    assert config.strategies == REPORT_STRATEGIES
    assert {"oracle", "random", "paper-mixed"} <= set(REPORT_STRATEGIES)
    assert (config.seed, config.preset, config.engine) == (0, "paper", "fast")
    assert EXPLOIT_SHARE == pytest.approx(0.81)


def test_worlds_and_the_study_each_world_runs():
    config = RankingConfig(n_worlds=2, world_seed=7, strategies=["ucb", "random", "oracle"])
    assert config.strategies == ("ucb", "random", "oracle")  # a list becomes a tuple
    assert [w.name for w in config.worlds()] == ["generated-7", "generated-8"]
    assert config.worlds()[1] == generate_world(8)
    study = config.study_config("/x/generated-7.toml")
    assert study.scenario == "/x/generated-7.toml"
    assert (study.strategies, study.n_replicates, study.n_days) == (config.strategies, 30, 10)
    assert (study.seed, study.preset, study.engine) == (0, "paper", "fast")


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"n_worlds": 1}, "n_worlds = 1: must be an integer >= 2"),
        ({"n_worlds": 2.0}, "n_worlds = 2.0: must be an integer >= 2"),
        ({"n_worlds": True}, "n_worlds = True: must be an integer >= 2"),
        ({"world_seed": -1}, "world_seed = -1: must be an integer >= 0"),
        (
            {"n_replicates": 1},
            "n_replicates = 1: must be an integer >= 2 (an interval needs two replicates)",
        ),
        ({"strategies": "random"}, "strategies = 'random': must be a tuple of labels"),
        (
            {"strategies": ("ucb", "random")},
            "strategies = ['ucb', 'random']: must include 'oracle' (the regret's reference) and "
            "'random' (the floor); 'oracle' is missing",
        ),
        ({"strategies": ("ucb", "oracle")}, "'random' is missing"),
        ({"strategies": ("bogus", "random", "oracle")}, "unknown strategy 'bogus'"),
        ({"n_days": 0}, "n_days = 0: must be an integer >= 1"),
        ({"seed": -1}, "seed = -1: must be an integer >= 0"),
        ({"engine": "warp"}, "unknown engine 'warp'; valid engines: exact, fast"),
        ({"preset": "lazy"}, "unknown preset 'lazy'; valid presets: paper, fitted"),
    ],
)
def test_invalid_configuration_is_refused_naming_the_field(kwargs, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        RankingConfig(**kwargs)


# -- the worlds' features -----------------------------------------------------------------------


def _good_fraction(world):
    """The share of a 60 x 50 grid per position with ``p >= max / 2``, point by point."""
    t = np.linspace(*world.time_bounds_h, 60)
    d = np.linspace(*world.distance_bounds_m, 50)
    k, tt, dd = np.meshgrid(np.arange(world.n_positions), t, d, indexing="ij")
    return float(np.mean(world.probability(k, tt, dd) >= 0.5 * world.max_probability))


def _switches(world, n=240_001):
    best = world.optimal_position(np.linspace(*world.time_bounds_h, n))
    return int(np.sum(best[1:] != best[:-1]))


def test_features_of_the_papers_world():
    world = load_scenario("paper")
    f = world_features(world)
    assert list(f) == list(WORLD_FEATURES)
    assert (f["n_positions"], f["n_bumps"], f["grid_positions"]) == (3, 3, 0)
    assert f["random"] == pytest.approx(0.13, abs=0.001)
    assert f["random"] == pytest.approx(random_expected(world), rel=1e-6)
    assert f["optimal"] == pytest.approx(0.61, abs=0.001)
    assert f["optimal"] == optimal_expected(world)
    assert f["optimal_over_random"] == pytest.approx(0.61 / 0.13, rel=0.01)
    assert f["ceiling"] == pytest.approx(0.81 * 0.61 + 0.19 * 0.13, abs=0.001)  # Sec. IV
    assert f["arrivals_per_day"] == pytest.approx(81.5)
    assert f["optimum_switches"] == 2  # entrance -> food court -> cinema
    assert f["good_fraction"] == pytest.approx(_good_fraction(world))
    assert 0 < f["good_fraction"] < 1


@pytest.mark.parametrize(
    "seed, positions, grids, bumps", [(3, 6, 0, 8), (107, 2, 2, 0), (108, 2, 1, 3)]
)
def test_features_of_generated_worlds(seed, positions, grids, bumps):
    world = generate_world(seed)
    stated = re.search(r"(\d+) measured grids?, (\d+) bumps?", world.description)
    assert (int(stated[1]), int(stated[2])) == (grids, bumps)  # what the generator drew
    f = world_features(world)
    assert (f["n_positions"], f["grid_positions"], f["n_bumps"]) == (positions, grids, bumps)
    finer = random_expected(world, time_panels=240, distance_panels=100)  # the default is slow
    assert f["random"] == pytest.approx(finer, rel=1e-6)
    assert f["optimal"] == pytest.approx(optimal_expected(world))
    assert f["optimal_over_random"] == pytest.approx(f["optimal"] / f["random"])
    assert f["ceiling"] == pytest.approx(0.81 * f["optimal"] + 0.19 * f["random"])
    assert f["random"] < f["ceiling"] < f["optimal"]
    assert f["arrivals_per_day"] == pytest.approx(arrivals_per_day_expected(world))
    assert f["optimum_switches"] == _switches(world) >= 1
    assert f["good_fraction"] == pytest.approx(_good_fraction(world))


# -- running, reading, resuming -----------------------------------------------------------------


def test_table_layout_and_world_files(ranked):
    folder, table = ranked
    assert list(table.columns) == [*RANKING_COLUMNS, *WORLD_FEATURES]
    assert table["world"].tolist() == [w for w in WORLD_NAMES for _ in STRATEGIES]
    assert table["strategy"].tolist() == list(STRATEGIES) * 3
    assert (table["replicates"] == 2).all()
    for seed, name in zip((112, 113, 114), WORLD_NAMES, strict=True):
        text = (folder / "worlds" / f"{name}.toml").read_text()
        assert scenario_from_text(text, name) == generate_world(seed)
        rows = table[table["world"] == name]
        for feature, value in world_features(generate_world(seed)).items():
            assert (rows[feature] == value).all()


def test_intervals_bracket_their_means(ranked):
    _, table = ranked
    for name in ("cumulative_regret", "regret_per_approach", "final_rate"):
        low, high = table[f"{name}_ci_low"], table[f"{name}_ci_high"]
        assert (low <= table[name]).all() and (table[name] <= high).all()
    assert table["final_rate"].between(0, 1).all()


def test_numbers_are_the_analysis_modules(ranked):
    folder, table = ranked
    world = generate_world(113)
    log = load_study(folder / "generated-113")
    summary = summarize_study(log, world, n_boot=10)
    rates = daily_rates(log)
    for label in STRATEGIES:
        row = table[(table["world"] == "generated-113") & (table["strategy"] == label)].iloc[0]
        assert row["cumulative_regret"] == pytest.approx(summary[label]["cumulative_regret"])
        assert row["regret_per_approach"] == pytest.approx(summary[label]["regret_per_approach"])
        assert row["cumulative_regret_ci_low"] == pytest.approx(
            summary[label]["cumulative_regret_ci_low"]
        )
        # the final rate: each replicate's mean daily rate over the last min(3, 2) = 2 days
        mine = rates[rates["strategy"] == label]
        per_replicate = mine.groupby("replicate")["success_rate"].mean()
        assert row["final_rate"] == pytest.approx(per_replicate.mean())


def test_the_oracle_has_no_regret_and_no_rank(ranked):
    _, table = ranked
    oracle = table[table["strategy"] == "oracle"]
    assert (oracle["cumulative_regret"] == 0).all()
    assert (oracle["regret_per_approach"] == 0).all()
    assert oracle["rank"].isna().all()
    assert not oracle["best"].any() and not oracle["clear_best"].any()


def test_ranks_are_a_permutation_ordered_by_regret(ranked):
    _, table = ranked
    assert table["rank"].dtype == "Int64"
    for _, rows in table[table["strategy"] != "oracle"].groupby("world"):
        assert sorted(rows["rank"]) == list(range(1, len(rows) + 1))
        by_rank = rows.sort_values("rank")["cumulative_regret"]
        assert by_rank.is_monotonic_increasing
        assert rows["best"].sum() == 1
        assert (rows["best"] == (rows["rank"] == 1)).all()


def test_resuming_recomputes_nothing(ranked, monkeypatch, capsys):
    folder, table = ranked

    def no_unit(*args, **kwargs):
        raise AssertionError("a finished unit was run again")

    monkeypatch.setattr(engage.runs.study, "run_unit", no_unit)
    again = run_world_ranking(CONFIG, folder, progress=True)
    pd.testing.assert_frame_equal(again, table)
    assert "worlds" in capsys.readouterr().err  # the bar over the worlds
    for name in WORLD_NAMES:
        assert load_manifest(folder / name).runs[-1]["units_run"] == 0


def test_the_same_config_gives_the_same_table_in_a_fresh_folder(ranked, tmp_path):
    _, table = ranked
    pd.testing.assert_frame_equal(run_world_ranking(CONFIG, tmp_path, progress=False), table)


def test_loading_reads_the_same_table_without_running(ranked, monkeypatch):
    folder, table = ranked
    monkeypatch.setattr(engage.runs.study, "run_unit", None)
    pd.testing.assert_frame_equal(load_world_ranking(CONFIG, folder), table)


def test_loading_refuses_a_missing_other_or_unfinished_study(ranked, tmp_path):
    folder, _ = ranked
    with pytest.raises(ConfigError, match="holds no study of this configuration"):
        load_world_ranking(CONFIG, tmp_path)
    other = RankingConfig(
        n_worlds=3, world_seed=112, strategies=STRATEGIES, n_replicates=2, n_days=3
    )
    with pytest.raises(ConfigError, match="holds no study of this configuration"):
        load_world_ranking(other, folder)
    more = RankingConfig(
        n_worlds=3, world_seed=112, strategies=STRATEGIES, n_replicates=3, n_days=2
    )
    with pytest.raises(ConfigError, match="replicates done .* of 3; run run_world_ranking"):
        load_world_ranking(more, folder)


def test_a_reference_world_runs_the_same_study(ranked, tmp_path, monkeypatch):
    _, table = ranked
    paper, other = load_scenario("paper"), scenario_from_text(OTHER_WORLD_TOML)
    reference = run_world_ranking(CONFIG, tmp_path, progress=False, worlds=[paper, other])
    assert reference["world"].unique().tolist() == ["paper", other.name]
    assert list(reference.columns) == list(table.columns)
    assert (tmp_path / "worlds" / "paper.toml").is_file()
    study = load_study(tmp_path / "paper")
    assert set(study["strategy"].astype(str)) == set(STRATEGIES)
    assert study["day"].max() == CONFIG.n_days
    assert load_manifest(tmp_path / "paper").config["n_replicates"] == CONFIG.n_replicates
    features = reference.drop_duplicates("world").set_index("world")
    assert features.loc["paper", "n_positions"] == 3
    assert features.loc[other.name, "n_positions"] == other.n_positions
    # Read back without running; a different world of the same name is refused.
    monkeypatch.setattr(engage.runs.study, "run_unit", None)
    pd.testing.assert_frame_equal(
        load_world_ranking(CONFIG, tmp_path, worlds=[paper, other]), reference
    )
    impostor = dataclasses.replace(generate_world(3), name="paper")
    with pytest.raises(ConfigError, match="holds another world named 'paper'"):
        load_world_ranking(CONFIG, tmp_path, worlds=[impostor])


@pytest.mark.parametrize(
    "worlds, message",
    [
        ([], "worlds = \\[\\]: must be a non-empty list of scenarios"),
        ("paper", "worlds = 'paper': must be a non-empty list of scenarios"),
        (["paper"], "worlds\\[0\\] = 'paper': must be a Scenario"),
        ("twice", "the name 'generated-3' is given 2 times"),
    ],
)
def test_invalid_reference_worlds_are_refused_before_anything_runs(worlds, message, tmp_path):
    if worlds == "twice":
        worlds = [generate_world(3), generate_world(3)]
    with pytest.raises(ConfigError, match=message):
        run_world_ranking(CONFIG, tmp_path / "out", progress=False, worlds=worlds)
    assert not (tmp_path / "out").exists()


def test_rank_comparison_of_a_run(ranked, tmp_path):
    _, table = ranked
    reference = run_world_ranking(CONFIG, tmp_path, progress=False, worlds=[load_scenario("paper")])
    comparison = rank_comparison(table, reference)
    pd.testing.assert_frame_equal(comparison[list(win_counts(table).columns)], win_counts(table))
    rows = reference.set_index("strategy").loc[comparison["strategy"]]
    assert comparison["paper_rank"].tolist() == rows["rank"].tolist()
    for suffix in ("", "_ci_low", "_ci_high"):
        expected = rows[f"cumulative_regret{suffix}"].to_numpy()
        assert comparison[f"paper_regret{suffix}"].to_numpy() == pytest.approx(expected)
    with pytest.raises(ConfigError, match="also one of the family's"):
        rank_comparison(table, table[table["world"] == WORLD_NAMES[0]])


def test_an_empty_folder_name_is_refused():
    with pytest.raises(ConfigError, match="ranking folder '': empty"):
        run_world_ranking(CONFIG, "", progress=False)


def test_win_counts_and_conclusion_of_the_run(ranked):
    _, table = ranked
    wins = win_counts(table)
    assert set(wins["strategy"]) == {"paper-mixed", "random"}
    assert wins["wins"].sum() == CONFIG.n_worlds
    assert (wins["worlds"] == CONFIG.n_worlds).all()
    conclusion = paper_conclusion(table)
    assert conclusion["world"].tolist() == WORLD_NAMES
    expected = conclusion["final_rate"] >= NEAR_CEILING * conclusion["ceiling"]
    assert (conclusion["near_ceiling"] == expected).all()
    assert conclusion_summary(conclusion)["worlds"] == 3


# -- summaries of a hand-made table -------------------------------------------------------------

WORLDS = ["w1", "w2", "w3", "w4", "w5"]
REGRET = {
    "ucb": [10, 20, 30, 40, 50],
    "thompson": [15, 18, 35, 38, 60],
    "paper-mixed": [12, 25, 28, 45, 44],
    "random": [40, 50, 60, 70, 80],
    "oracle": [0, 0, 0, 0, 0],
}
FINAL = {"paper-mixed": [0.46, 0.40, 0.39, 0.30, 0.29], "random": [0.10, 0.12, 0.20, 0.27, 0.10]}
CEILING = [0.5, 0.5, 0.4, 0.4, 0.3]
#: ucb - paper-mixed, rescaled: a feature whose Spearman rho with that difference is exactly 1.
DIFF_UCB_PAPER = np.subtract(REGRET["ucb"], REGRET["paper-mixed"])
FEATURES = {
    "n_positions": [2, 3, 4, 5, 6],
    "optimal": [0.5, 0.4, 0.7, 0.6, 0.3],
    "grid_positions": [0, 0, 0, 0, 0],  # constant: no correlation
    "good_fraction": list(0.5 + DIFF_UCB_PAPER / 100),
    "ceiling": CEILING,
}


def hand_table(half=1.5):
    rows = []
    for label, regrets in REGRET.items():
        for i, world in enumerate(WORLDS):
            final = FINAL.get(label, [0.3] * 5)[i]
            rows.append(
                {
                    "world": world,
                    "strategy": label,
                    "cumulative_regret": float(regrets[i]),
                    "cumulative_regret_ci_low": regrets[i] - half,
                    "cumulative_regret_ci_high": regrets[i] + half,
                    "final_rate": final,
                    "final_rate_ci_low": final - 0.02,
                    "final_rate_ci_high": final + 0.02,
                }
                | {name: values[i] for name, values in FEATURES.items()}
            )
    return rank_strategies(pd.DataFrame(rows))


def test_rank_strategies_by_hand():
    table = hand_table()
    rank = table.set_index(["world", "strategy"])["rank"]
    assert [rank["w1", s] for s in ("ucb", "paper-mixed", "thompson", "random")] == [1, 2, 3, 4]
    assert [rank["w2", s] for s in ("thompson", "ucb", "paper-mixed", "random")] == [1, 2, 3, 4]
    assert rank["w1", "oracle"] is pd.NA
    # only w5's best (paper-mixed, 44 + 1.5 < 50 - 1.5) clears every other interval
    clear = table[table["clear_best"]]
    assert clear[["world", "strategy"]].values.tolist() == [["w5", "paper-mixed"]]


def test_rank_ties_are_broken_by_row_order():
    table = pd.DataFrame(
        {
            "world": "w",
            "strategy": ["b", "a", "c", "oracle"],
            "cumulative_regret": [5.0, 5.0, 1.0, 0.0],
            "cumulative_regret_ci_low": [4.0, 4.0, 0.5, 0.0],
            "cumulative_regret_ci_high": [6.0, 6.0, 1.5, 0.0],
        }
    )
    ranked = rank_strategies(table)
    assert ranked["rank"].tolist()[:3] == [2, 3, 1]
    assert ranked["clear_best"].tolist() == [False, False, True, False]


def test_win_counts_by_hand():
    wins = win_counts(hand_table())
    assert wins["strategy"].tolist() == ["ucb", "paper-mixed", "thompson", "random"]
    got = wins.set_index("strategy")
    assert got["wins"].to_dict() == {"ucb": 1, "paper-mixed": 2, "thompson": 2, "random": 0}
    assert got["wins"].sum() == len(WORLDS)
    assert got["clear_wins"].to_dict() == {
        "ucb": 0,
        "paper-mixed": 1,
        "thompson": 0,
        "random": 0,
    }
    assert got["mean_rank"].tolist() == pytest.approx([1.8, 2.0, 2.2, 4.0])
    assert got["median_rank"].tolist() == [2.0, 2.0, 3.0, 4.0]
    assert got["worst_rank"].tolist() == [2, 3, 3, 4]
    best = np.min([REGRET[s] for s in ("ucb", "thompson", "paper-mixed")], axis=0)
    assert got.loc["ucb", "mean_regret_ratio"] == pytest.approx(np.mean(REGRET["ucb"] / best))
    assert (got["worlds"] == 5).all()


def test_rank_comparison_by_hand():
    family = hand_table()
    # One reference world whose order is the reverse of w1's (ucb < paper-mixed < thompson).
    regrets = {"ucb": 30.0, "paper-mixed": 20.0, "thompson": 10.0, "random": 50.0, "oracle": 0.0}
    reference = rank_strategies(
        pd.DataFrame(
            {
                "world": "paper",
                "strategy": list(regrets),
                "cumulative_regret": list(regrets.values()),
                "cumulative_regret_ci_low": [v - 1 for v in regrets.values()],
                "cumulative_regret_ci_high": [v + 1 for v in regrets.values()],
            }
        )
    )
    got = rank_comparison(family, reference)
    assert got["strategy"].tolist() == ["ucb", "paper-mixed", "thompson", "random"]  # family order
    assert got["paper_rank"].tolist() == [3, 2, 1, 4]
    assert got["paper_regret"].tolist() == [30.0, 20.0, 10.0, 50.0]
    assert got["paper_regret_ci_low"].tolist() == [29.0, 19.0, 9.0, 49.0]
    assert got["paper_regret_ci_high"].tolist() == [31.0, 21.0, 11.0, 51.0]
    shown = rank_comparison_table(got)
    assert list(shown.columns) == [
        "strategy",
        "wins (of 5)",
        "clear wins",
        "mean rank",
        "worst rank",
        "rank in the paper's world",
        "regret in the paper's world",
    ]
    assert shown["regret in the paper's world"].tolist() == [
        "30.0 [29.0, 31.0]",
        "20.0 [19.0, 21.0]",
        "10.0 [9.0, 11.0]",
        "50.0 [49.0, 51.0]",
    ]
    assert shown["rank in the paper's world"].tolist() == [3, 2, 1, 4]
    assert shown["wins (of 5)"].tolist() == got["wins"].tolist()
    two = rank_comparison(family, pd.concat([reference, reference.assign(world="mall-2")]))
    assert [c for c in rank_comparison_table(two).columns if "world" in c] == [
        "rank in the paper's world",
        "regret in the paper's world",
        "rank in world mall-2",
        "regret in world mall-2",
    ]
    fewer = reference[reference["strategy"] != "thompson"]
    with pytest.raises(ConfigError, match="ranks the strategies .*same RankingConfig"):
        rank_comparison(family, fewer)


def test_paper_conclusion_by_hand():
    conclusion = paper_conclusion(hand_table())
    assert conclusion["world"].tolist() == WORLDS
    assert (conclusion["strategy"] == "paper-mixed").all()
    final = np.array(FINAL["paper-mixed"])
    assert conclusion["final_over_ceiling"].tolist() == pytest.approx(final / CEILING)
    assert conclusion["over_random"].tolist() == pytest.approx(final / FINAL["random"])
    assert conclusion["near_ceiling"].tolist() == [True, False, True, False, True]
    assert conclusion["above_random"].tolist() == [True, True, True, False, True]
    summary = conclusion_summary(conclusion)
    assert (summary["worlds"], summary["near_ceiling"], summary["above_random"]) == (5, 3, 4)
    assert summary["median_over_random"] == pytest.approx(np.median(final / FINAL["random"]))
    assert summary["summary"].startswith(
        "paper-mixed ends near its ceiling (>= 90% of it) in 3 of 5 worlds and clearly above "
        "random in 4 of 5"
    )


def test_conclusion_comparison_by_hand():
    conclusion = paper_conclusion(hand_table())
    config = RankingConfig(n_worlds=5, n_replicates=10, n_days=40)
    row = conclusion_comparison(conclusion, config)
    assert row.key == "paper_conclusion_worlds"
    assert "(.81)61% + (.19)13%" in row.paper
    assert row.engage.startswith(conclusion_summary(conclusion)["summary"])
    # final / ceiling = 0.92, 0.80, 0.975, 0.75, 0.967: the short worlds are w2 and w4.
    assert "10 robots x 40 days per world, final rate 75-98% of the ceiling" in row.engage
    short = conclusion.loc[~conclusion["near_ceiling"], "final_over_ceiling"]
    assert short.median() == pytest.approx(0.775)  # 77.5%: printed 77% or 78% by rounding
    assert row.note == (
        "holds in 3 of 5 worlds after 40 days: in the other 2 it ends at "
        f"{short.median():.0%} of its ceiling (median; 75-80%)"
    )
    paper = paper_conclusion(hand_table().assign(world="paper").iloc[[0, 5, 10, 15, 20]])
    with_paper = conclusion_comparison(conclusion, config, reference=paper)
    assert with_paper.engage.endswith(
        "; in the paper's world: 46.0%, 92% of its ceiling, 4.6x random"
    )
    other = conclusion_comparison(conclusion, config, reference=paper.assign(world="mall-2"))
    assert other.engage.endswith("; in world mall-2: 46.0%, 92% of its ceiling, 4.6x random")
    one_short = conclusion[conclusion["world"] != "w4"]
    assert conclusion_comparison(one_short, config).note == (
        "holds in 3 of 4 worlds after 40 days: in the other world it ends at 80% of its ceiling"
    )
    everywhere = conclusion[conclusion["near_ceiling"]]
    assert conclusion_comparison(everywhere, config).note == "holds in 3 of 3 worlds after 40 days"


def test_conclusion_features_are_scipys_strongest_first():
    table = hand_table()
    conclusion = paper_conclusion(table)
    got = conclusion_features(conclusion, table).set_index("feature")
    assert set(got.index) == set(FEATURES)
    share = conclusion["final_over_ceiling"].to_numpy()
    for name, values in FEATURES.items():
        if name == "grid_positions":  # constant across the worlds
            assert np.isnan(got.loc[name, "rho"]) and np.isnan(got.loc[name, "p_value"])
            continue
        expected = stats.spearmanr(share, values)
        assert got.loc[name, "rho"] == pytest.approx(expected.statistic)
        assert got.loc[name, "p_value"] == pytest.approx(expected.pvalue)
    strength = got["rho"].abs().fillna(-1.0).to_numpy()
    assert (np.diff(strength) <= 0).all()
    assert got.index[-1] == "grid_positions"
    with pytest.raises(ConfigError, match="the world 'w5' is not in the ranking table"):
        conclusion_features(conclusion, table[table["world"] != "w5"])
    few = conclusion_features(conclusion.iloc[:2], table)
    assert few["rho"].isna().all()


def test_paper_conclusion_needs_its_strategy_and_random():
    table = hand_table()
    with pytest.raises(ConfigError, match="strategy 'greedy': not in the table"):
        paper_conclusion(table, "greedy")
    with pytest.raises(ConfigError, match="strategy 'random': not in the table"):
        paper_conclusion(table[table["strategy"] != "random"])


def test_feature_correlations_are_scipys():
    table = hand_table()
    full = feature_correlations(table)
    pairs = list(itertools.combinations(["ucb", "thompson", "paper-mixed"], 2))
    assert list(dict.fromkeys(zip(full["strategy_a"], full["strategy_b"], strict=True))) == pairs
    assert list(full.columns) == [*PAIR_COLUMNS, "feature", "rho", "p_value"]
    for (a, b), rows in full.groupby(["strategy_a", "strategy_b"], sort=False):
        diff = np.subtract(REGRET[a], REGRET[b])
        assert (rows["a_wins"] == np.sum(diff < 0)).all()
        assert (rows["b_wins"] == np.sum(diff > 0)).all()
        assert rows["mean_difference"].tolist() == pytest.approx([diff.mean()] * len(rows))
        for _, row in rows.iterrows():
            if row["feature"] == "grid_positions":
                assert np.isnan(row["rho"]) and np.isnan(row["p_value"])
                continue
            expected = stats.spearmanr(diff, FEATURES[row["feature"]])
            assert row["rho"] == pytest.approx(expected.statistic)
            assert row["p_value"] == pytest.approx(expected.pvalue)


def test_ranking_flips_picks_the_strongest_feature():
    flips = ranking_flips(hand_table())
    assert len(flips) == 3
    row = flips[(flips["strategy_a"] == "ucb") & (flips["strategy_b"] == "paper-mixed")].iloc[0]
    assert (row["a_wins"], row["b_wins"], row["flips"]) == (3, 2, True)
    assert row["feature"] == "good_fraction"
    assert row["rho"] == pytest.approx(1.0) and row["p_value"] == pytest.approx(0.0)
    for _, row in flips.iterrows():
        diff = np.subtract(REGRET[row["strategy_a"]], REGRET[row["strategy_b"]])
        rhos = {
            name: abs(stats.spearmanr(diff, values).statistic)
            for name, values in FEATURES.items()
            if name != "grid_positions"
        }
        assert row["feature"] == max(rhos, key=rhos.get)


def test_ranking_flips_of_chosen_pairs_and_columns():
    table = hand_table().assign(regret_per_approach=lambda t: t["cumulative_regret"] / 100)
    flips = ranking_flips(table, [("random", "ucb")], column="regret_per_approach")
    row = flips.iloc[0]
    assert (row["strategy_a"], row["strategy_b"], row["a_wins"], row["b_wins"]) == (
        "random",
        "ucb",
        0,
        5,
    )
    assert not row["flips"]
    assert row["mean_difference"] == pytest.approx(0.3)
    # random - ucb is a constant 0.3 (to rounding): nothing to correlate
    assert pd.isna(row["feature"]) and np.isnan(row["rho"]) and np.isnan(row["p_value"])
    with pytest.raises(ConfigError, match="strategy_pairs: 'greedy' is not in the table"):
        ranking_flips(table, [("ucb", "greedy")])
