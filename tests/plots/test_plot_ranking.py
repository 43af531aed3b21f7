"""The ranking figures (engage/plots/ranking.py) draw what a hand-made ranking table holds."""

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.colors import to_hex
from matplotlib.figure import Figure

import engage.plots
from engage.analysis.ranking import rank_strategies, win_counts
from engage.plots.ranking import plot_rank_heatmap, plot_regret_across_worlds
from engage.plots.style import strategy_colour

#: Four worlds, listed out of order of ``optimal_over_random``; three learners, random, oracle.
WORLDS = {"w-a": 3.0, "w-b": 1.5, "w-c": 6.0, "w-d": 2.0}
REGRET = {
    "paper-mixed": [20.0, 30.0, 12.0, 40.0],
    "ucb": [25.0, 28.0, 30.0, 41.0],
    "thompson": [30.0, 29.0, 31.0, 30.0],
    "random": [60.0, 50.0, 90.0, 70.0],
    "oracle": [0.0, 0.0, 0.0, 0.0],
}


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def table(half=2.0):
    rows = [
        {
            "world": world,
            "strategy": label,
            "cumulative_regret": regrets[i],
            "cumulative_regret_ci_low": regrets[i] - half,
            "cumulative_regret_ci_high": regrets[i] + half,
            "optimal_over_random": ratio,
        }
        for label, regrets in REGRET.items()
        for i, (world, ratio) in enumerate(WORLDS.items())
    ]
    return rank_strategies(pd.DataFrame(rows))


def test_the_figures_are_exported():
    assert engage.plots.plot_rank_heatmap is plot_rank_heatmap
    assert engage.plots.plot_regret_across_worlds is plot_regret_across_worlds


def test_heat_map_annotates_every_rank_in_win_count_order():
    frame = table()
    fig = plot_rank_heatmap(frame)
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 2  # the map and its colour bar
    ax = fig.axes[0]
    strategies = win_counts(frame)["strategy"].tolist()
    assert "oracle" not in strategies
    assert [t.get_text() for t in ax.get_xticklabels()] == strategies
    # least to learn at the top: sorted by optimal / random
    assert [t.get_text() for t in ax.get_yticklabels()] == [
        "w-b (×1.5)",
        "w-d (×2.0)",
        "w-a (×3.0)",
        "w-c (×6.0)",
    ]
    assert len(ax.texts) == len(WORLDS) * len(strategies)
    by_cell = {(round(t.get_position()[1]), round(t.get_position()[0])): t for t in ax.texts}
    ranks = frame.set_index(["world", "strategy"])
    for i, world in enumerate(["w-b", "w-d", "w-a", "w-c"]):
        for j, label in enumerate(strategies):
            rank, clear = ranks.loc[(world, label), ["rank", "clear_best"]]
            assert by_cell[i, j].get_text() == f"{rank}{'*' if clear else ''}"
    # clear wins: w-a (20 +- 2 against 25 +- 2), w-c and w-d; not w-b (28 +- 2 against 29 +- 2)
    assert sorted(t.get_text() for t in ax.texts if t.get_text().endswith("*")) == ["1*"] * 3
    assert by_cell[0, strategies.index("ucb")].get_text() == "1"
    assert fig.axes[1].get_ylabel() == "Rank (1 = lowest regret)"
    assert ax.get_title().startswith("Rank by cumulative expected regret")


def test_regret_across_worlds_normalised_by_each_worlds_best():
    frame = table()
    fig = plot_regret_across_worlds(frame)
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    assert [t.get_text() for t in ax.get_xticklabels()] == ["w-b", "w-d", "w-a", "w-c"]
    learners = ["paper-mixed", "ucb", "thompson", "random"]
    assert [c.get_label() for c in ax.containers] == learners
    handles, labels = ax.get_legend_handles_labels()
    assert labels == learners
    order = [list(WORLDS).index(w) for w in ["w-b", "w-d", "w-a", "w-c"]]
    best = np.min([REGRET[s] for s in learners], axis=0)[order]
    for container, label in zip(ax.containers, learners, strict=True):
        line = container.lines[0]
        assert to_hex(line.get_color()) == strategy_colour(label)
        y = line.get_ydata()
        assert y == pytest.approx(np.array(REGRET[label])[order] / best)
    # each world's best sits at 1
    ys = np.array([c.lines[0].get_ydata() for c in ax.containers])
    assert ys.min(axis=0) == pytest.approx(1.0)


def test_regret_across_worlds_raw_and_with_a_wide_interval():
    frame = table(half=25.0)  # lower ends below 0: drawn on a linear scale, clipped on a log one
    fig = plot_regret_across_worlds(frame, normalise=False)
    ax = fig.axes[0]
    assert ax.get_yscale() == "linear"
    assert ax.get_ylim()[0] == 0
    y = ax.containers[0].lines[0].get_ydata()
    assert y == pytest.approx([30.0, 40.0, 20.0, 12.0])  # paper-mixed, worlds sorted
    assert ax.get_ylabel().startswith("Cumulative expected regret")
    plot_regret_across_worlds(frame).canvas.draw()  # the log scale copes with them


def test_a_table_without_the_ratio_keeps_its_world_order():
    frame = table().drop(columns="optimal_over_random")
    fig = plot_rank_heatmap(frame)
    assert [t.get_text() for t in fig.axes[0].get_yticklabels()] == list(WORLDS)
    fig = plot_regret_across_worlds(frame)
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == list(WORLDS)
