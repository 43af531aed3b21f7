"""The figure of ``engage bench``'s whole studies: wall time and peak memory, old code beside new.

:func:`plot_study_comparison` draws what :func:`engage.bench.studies.format_comparison_table`
prints, for a reader who would rather look than read: per study, one bar for the revision compared
against (``--against REV``) and one for this code, with the ratio of their wall times written at the
end, and the same for the peak memory of the study's process tree. Without a revision it draws
this code's bars alone.

Example:
    >>> from engage.bench.studies import StudyBench
    >>> old = StudyBench("paper-mixed:preset=paper", 300, 60, 2, 95.4, 1_400_000, int(1.74e9))
    >>> new = StudyBench("paper-mixed:preset=paper", 300, 60, 2, 60.7, 1_400_000, int(1.25e9))
    >>> fig = plot_study_comparison([new], [old], against="9ffd9fa", memory_target_gb=1.5)
    >>> [ax.get_xlabel() for ax in fig.axes]
    ['wall time of engage study (s)', 'peak memory of the process tree (GB)']
    >>> sorted(t.get_text() for t in fig.axes[0].texts)  # the bar's value and the ratio
    ['0.64×', '61']
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from engage.system.errors import ConfigError

__all__ = ["StudyTiming", "plot_study_comparison"]


class StudyTiming(Protocol):
    """What the figure reads of a timed study (:class:`engage.bench.studies.StudyBench` has it)."""

    @property
    def strategy(self) -> str:
        """The strategy label."""
        ...

    @property
    def n_replicates(self) -> int:
        """Replicates."""
        ...

    @property
    def n_days(self) -> int:
        """Days per replicate."""
        ...

    @property
    def workers(self) -> int:
        """Worker processes."""
        ...

    @property
    def seconds(self) -> float:
        """Wall time (s)."""
        ...

    @property
    def peak_memory_bytes(self) -> int:
        """Peak physical memory (bytes)."""
        ...


#: Bar colours: the revision compared against, then this code.
OLD_COLOUR, NEW_COLOUR = "#b0b0b0", "#1f4e79"


def plot_study_comparison(
    new: Sequence[StudyTiming],
    old: Sequence[StudyTiming] | None = None,
    *,
    against: str | None = None,
    memory_target_gb: float | None = None,
) -> Figure:
    """Wall time and peak memory of each study: ``old`` (``against``) beside ``new``.

    The ratio written beside each pair is ``new.seconds / old.seconds`` (below 1: faster), the
    quantity ``engage bench --against`` prints; a dashed line marks ``memory_target_gb``.

    Args:
        new: This code's studies, one per label, in the order to draw (top to bottom).
        old: The same studies on the revision compared against, in the same order, or ``None``.
        against: That revision's name, for the legend.
        memory_target_gb: A peak-memory target to draw, or ``None``.

    Returns:
        A figure with two axes: wall time (s) and peak memory (GB).

    Raises:
        ConfigError: ``new`` is empty, or ``old`` does not pair with it label by label.
    """
    if not new:
        raise ConfigError("plot_study_comparison needs at least one study")
    if old is not None and [o.strategy for o in old] != [n.strategy for n in new]:
        raise ConfigError(
            f"old studies {[o.strategy for o in old]} do not pair with "
            f"new {[n.strategy for n in new]}"
        )
    labels = [f"{n.strategy}\n{n.n_replicates} × {n.n_days}, {n.workers} workers" for n in new]
    y = np.arange(len(new))[::-1].astype(float)
    height = 0.38 if old is not None else 0.6
    fig, axes = plt.subplots(
        1, 2, figsize=(11.0, 1.1 + 0.75 * len(new)), sharey=True, layout="constrained"
    )
    panels = (
        (axes[0], lambda r: r.seconds, "wall time of engage study (s)", "{:.0f}"),
        (axes[1], lambda r: r.peak_memory_bytes / 1e9, "peak memory of the process tree (GB)",
         "{:.2f}"),
    )  # fmt: skip
    for ax, value, xlabel, fmt in panels:
        new_values = np.array([value(r) for r in new])
        offset = height / 2 if old is not None else 0.0
        if old is not None:
            old_values = np.array([value(r) for r in old])
            ax.barh(y + offset, old_values, height, color=OLD_COLOUR, label=against or "before")
        bars = ax.barh(y - offset, new_values, height, color=NEW_COLOUR, label="this code")
        ax.bar_label(bars, [fmt.format(v) for v in new_values], padding=2, fontsize=8)
        top = max(new_values.max(), old_values.max() if old is not None else 0.0)
        ax.set_xlim(0.0, 1.25 * top)  # room for the value labels and the ratio
        ax.set_xlabel(xlabel)
        ax.grid(axis="x", alpha=0.3)
    if old is not None:
        for yi, o, n in zip(y, old, new, strict=True):
            ratio = n.seconds / o.seconds
            axes[0].text(
                0.99,
                yi,
                f"{ratio:.2f}×",
                ha="right",
                va="center",
                fontsize=10,
                fontweight="bold",
                color=NEW_COLOUR if ratio < 1.0 else "#c44e52",
                transform=axes[0].get_yaxis_transform(),  # x in the axes, y at the study
            )
    if memory_target_gb is not None:
        axes[1].axvline(memory_target_gb, color="#c44e52", linestyle="--", linewidth=1.0)
        axes[1].annotate(
            f"target {memory_target_gb:g} GB",
            (memory_target_gb, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(3, -10),
            textcoords="offset points",
            fontsize=8,
            color="#c44e52",
        )
        axes[1].set_xlim(0.0, max(axes[1].get_xlim()[1], 1.1 * memory_target_gb))
    axes[0].set_yticks(y, labels, fontsize=8)
    fig.legend(
        *axes[0].get_legend_handles_labels(), loc="outside lower center", ncols=2, frameon=False
    )
    title = "engage bench: whole studies"
    if old is not None:
        title += f", this code against {against or 'before'}, measured in one run"
    fig.suptitle(title, fontsize=11)
    return fig
