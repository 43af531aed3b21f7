"""Figures of the strategy ranking across generated worlds (:mod:`engage.analysis.ranking`).

Both take the ranking table (:func:`engage.analysis.ranking.run_world_ranking`, or any table through
:func:`engage.analysis.ranking.rank_strategies`), leave the oracle out (its regret is 0 by
construction), and order the worlds alike: by how much there is to learn in them
(``optimal_over_random``) when the table has it, else as the table lists them.

Example:
    >>> import pandas as pd
    >>> from engage.analysis.ranking import rank_strategies
    >>> table = rank_strategies(pd.DataFrame({
    ...     "world": ["a", "a", "b", "b"], "strategy": ["ucb", "random"] * 2,
    ...     "cumulative_regret": [10.0, 40.0, 30.0, 20.0],
    ...     "cumulative_regret_ci_low": [8.0, 35.0, 25.0, 18.0],
    ...     "cumulative_regret_ci_high": [12.0, 45.0, 35.0, 22.0]}))
    >>> fig = plot_rank_heatmap(table)
    >>> len(fig.axes), [text.get_text() for text in fig.axes[0].texts]
    (2, ['1*', '2', '2', '1*'])
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter

from engage.analysis.ranking import win_counts
from engage.plots.style import strategy_colour

__all__ = ["plot_rank_heatmap", "plot_regret_across_worlds"]

#: The ranked strategies' colour map: rank 1 (lowest regret) brightest.
RANK_CMAP = "viridis_r"
#: The feature both figures order the worlds by.
_SORT = "optimal_over_random"


def _worlds(table: pd.DataFrame) -> list[str]:
    """The table's worlds, by ``optimal_over_random`` (least to learn first) when it has it."""
    first = table.drop_duplicates("world")
    if _SORT in first.columns:
        first = first.sort_values(_SORT, kind="stable")
    return first["world"].tolist()


def _world_label(table: pd.DataFrame, world: str) -> str:
    """``generated-3 (x5.5)``: the world and its ``optimal_over_random`` when known."""
    if _SORT not in table.columns:
        return world
    ratio = table.loc[table["world"] == world, _SORT].iloc[0]
    return f"{world} (×{ratio:.1f})"


def _minor_tick(value: float, _position: int) -> str:
    """A log axis' minor tick as a plain number (``0.3``, ``2``), only at 2, 3 and 5 x 10^k."""
    lead = round(value / 10 ** np.floor(np.log10(value))) if value > 0 else 0
    return f"{value:g}" if lead in (2, 3, 5) else ""


def plot_rank_heatmap(table: pd.DataFrame) -> Figure:
    """Each strategy's rank in each world, as a heat map annotated with the ranks.

    Rows are worlds (least to learn at the top, ``optimal / random`` in brackets), columns the
    strategies in :func:`~engage.analysis.ranking.win_counts` order (best mean rank first). A rank
    marked ``*`` is a clear win: its regret interval lies below every other strategy's.

    Args:
        table: A ranking table (columns ``world``, ``strategy``, ``rank``, ``clear_best``).

    Returns:
        The heat map and its colour bar.
    """
    strategies = win_counts(table)["strategy"].tolist()
    worlds = _worlds(table)
    rows = table[table["strategy"] != "oracle"]
    ranks = rows.pivot(index="world", columns="strategy", values="rank").astype(float)
    clear = rows.pivot(index="world", columns="strategy", values="clear_best").astype(bool)
    ranks, clear = ranks.loc[worlds, strategies], clear.loc[worlds, strategies]
    n = len(strategies)
    fig, ax = plt.subplots(
        figsize=(2.0 + 1.1 * n, 2.6 + 0.38 * len(worlds)), constrained_layout=True
    )
    cmap = plt.get_cmap(RANK_CMAP).resampled(n)
    image = ax.imshow(ranks.to_numpy(), cmap=cmap, vmin=0.5, vmax=n + 0.5, aspect="auto")
    for i, world in enumerate(worlds):
        for j, label in enumerate(strategies):
            rank = ranks.loc[world, label]
            if np.isnan(rank):
                continue
            text = f"{int(rank)}{'*' if clear.loc[world, label] else ''}"
            dark = (rank - 0.5) / n > 0.55  # viridis_r is dark at the high ranks
            ax.text(j, i, text, ha="center", va="center", color="white" if dark else "black")
    ax.set_xticks(range(n), strategies, rotation=30, ha="right")
    ax.set_yticks(range(len(worlds)), [_world_label(table, w) for w in worlds])
    ax.set_xlabel("Strategy (best mean rank first)")
    ax.set_ylabel("World" + (" (optimal / random)" if _SORT in table.columns else ""))
    ax.set_title("Rank by cumulative expected regret (* clear win)")
    bar = fig.colorbar(image, ax=ax, ticks=range(1, n + 1))
    bar.set_label("Rank (1 = lowest regret)")
    bar.ax.invert_yaxis()
    return fig


def plot_regret_across_worlds(table: pd.DataFrame, normalise: bool = True) -> Figure:
    """Each strategy's cumulative regret in each world, with 95% intervals.

    Args:
        table: A ranking table (columns ``world``, ``strategy``, ``cumulative_regret`` and its
            ``_ci_low`` / ``_ci_high``).
        normalise: Divide each world's regrets (and intervals) by its best strategy's mean
            regret, on a log scale, so that worlds of different sizes compare (the best
            strategy's own uncertainty is not propagated); else the raw regret.

    Returns:
        One axes: worlds along x, one coloured marker per strategy (the shared
        :data:`~engage.plots.style.STRATEGY_COLOURS`) with its interval.
    """
    worlds = _worlds(table)
    rows = table[table["strategy"] != "oracle"]
    strategies = list(dict.fromkeys(rows["strategy"]))
    best = rows.groupby("world")["cumulative_regret"].min() if normalise else None
    fig, ax = plt.subplots(
        figsize=(min(13.0, max(6.5, 2.5 + 0.55 * len(worlds))), 4.8), constrained_layout=True
    )
    width = 0.8 / len(strategies)
    x = np.arange(len(worlds), dtype=float)
    for k, label in enumerate(strategies):
        mine = rows[rows["strategy"] == label].set_index("world").reindex(worlds)
        scale = best.reindex(worlds).to_numpy() if best is not None else 1.0
        mean = mine["cumulative_regret"].to_numpy() / scale
        low = mine["cumulative_regret_ci_low"].to_numpy() / scale
        high = mine["cumulative_regret_ci_high"].to_numpy() / scale
        ax.errorbar(
            x + (k - (len(strategies) - 1) / 2) * width,
            mean,
            yerr=np.vstack([mean - low, high - mean]),
            fmt="o",
            ms=4,
            capsize=2,
            lw=1,
            color=strategy_colour(label),
            label=label,
        )
    for edge in x[:-1] + 0.5:
        ax.axvline(edge, color="lightgrey", lw=0.6)
    ax.set_xticks(x, worlds, rotation=30, ha="right")
    ax.set_xlim(-0.5, len(worlds) - 0.5)
    ax.set_xlabel("World" + (" (least to learn on the left)" if _SORT in table.columns else ""))
    if normalise:
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
        ax.yaxis.set_minor_formatter(FuncFormatter(_minor_tick))
        ax.axhline(1.0, color="grey", lw=0.8, ls="--")
        ax.set_ylabel("Cumulative regret / the world's best")
    else:
        ax.set_ylim(bottom=0)
        ax.set_ylabel("Cumulative expected regret (lost engagements)")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.28), ncol=3, frameon=False)
    ax.set_title("Regret against the oracle in each world (mean, 95% interval)")
    return fig
