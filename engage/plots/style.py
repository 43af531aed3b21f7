"""The colours and colour maps every figure shares, and the band every interval is drawn as.

Kept apart from the figures so that each figure module takes them from one place (and
:mod:`engage.plots` re-exports them).

Example:
    >>> strategy_colour("random"), position_colour(1)
    ('#d62728', '#4c72b0')
"""

from __future__ import annotations

from typing import cast

import matplotlib
import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from numpy.typing import ArrayLike

__all__ = [
    "POSITION_COLOURS",
    "RUN_COLOURS",
    "STRATEGY_COLOURS",
    "SURFACE_CMAP",
    "UNCERTAINTY_CMAP",
    "draw_band",
    "position_colour",
    "strategy_colour",
]

#: One colour per strategy, used by every figure (random red and optimal blue, as in Fig. 4).
STRATEGY_COLOURS: dict[str, str] = {
    "random": "#d62728",
    "oracle": "#1f77b4",
    "optimal": "#1f77b4",
    "paper-mixed": "#000000",
    "decaying-mixed": "#2ca02c",
    "ucb": "#ff7f0e",
    "thompson": "#9467bd",
    "paper-mixed-bernoulli": "#8c564b",
    "paper-mixed:likelihood=bernoulli": "#8c564b",
    "paper-mixed:preset=paper": "#000000",
    "paper-mixed:preset=fitted": "#e377c2",
    "ucb:preset=fitted": "#bcbd22",
}

#: One colour per waiting position (position ``k``, 1-based, is ``POSITION_COLOURS[k - 1]``).
POSITION_COLOURS: tuple[str, ...] = (
    "#4c72b0",
    "#dd8452",
    "#55a868",
    "#c44e52",
    "#8172b3",
    "#937860",
)

#: The two runs of a paired comparison, ``a`` and ``b`` (:mod:`engage.plots.fidelity`).
RUN_COLOURS: tuple[str, str] = ("#000000", "#17becf")

#: Colour map of every success-probability surface (ground truth and learned means). The paper's
#: Fig. 3 uses a rainbow map; engage uses a perceptually uniform one, whose lightness rises
#: steadily with the probability, so that no band of the scale stands out that the data do not.
SURFACE_CMAP = "viridis"

#: Colour map of uncertainty (the 95% band width), perceptually uniform and unlike
#: :data:`SURFACE_CMAP`, so that a width is not read as a probability.
UNCERTAINTY_CMAP = "magma"


def strategy_colour(name: str) -> str:
    """The colour of strategy ``name`` (a stable fallback for names not in the table)."""
    if name in STRATEGY_COLOURS:
        return STRATEGY_COLOURS[name]
    palette = plt.get_cmap("tab10").colors  # type: ignore[attr-defined]  # stubs: a ListedColormap
    return matplotlib.colors.to_hex(palette[sum(map(ord, name)) % len(palette)])


def position_colour(position: int) -> str:
    """The colour of waiting position ``position`` (1-based; the palette repeats after six)."""
    return POSITION_COLOURS[(int(position) - 1) % len(POSITION_COLOURS)]


def draw_band(
    ax: Axes,
    x: ArrayLike,
    mean: ArrayLike,
    low: ArrayLike | None,
    high: ArrayLike | None,
    label: str = "mean over replicates",
    band_label: str = "95% interval",
) -> None:
    """A black mean line and, unless ``low`` is None, a grey band from ``low`` to ``high``."""
    ax.plot(x, mean, color="black", lw=1.5, label=label)
    if low is not None:
        # ``high`` is given with ``low``
        ax.fill_between(
            x, low, cast(ArrayLike, high), color="grey", alpha=0.3, lw=0, label=band_label
        )
