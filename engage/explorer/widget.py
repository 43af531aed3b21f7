"""The explorer in JupyterLab: ipywidgets controls (strategy, preset, day, time) and its figure.

:func:`widgets` builds an :class:`ExplorerWidget` around an
:class:`~engage.explorer.session.Explorer`; notebook ``00-explore`` shows it. Every control redraws
the figure; the first draw of a (strategy, preset) simulates its run (with a progress bar), later
ones only draw.

Example:
    >>> from engage.explorer.session import Explorer
    >>> widget = widgets(Explorer(n_days=1, n_time=7, n_distance=6, n_decisions=5))
    >>> widget.day.max, len(widget.image.value) > 0
    (1, True)
"""

from __future__ import annotations

import html
import time

import ipywidgets

from engage.explorer.session import LEARNING_STRATEGIES, Explorer
from engage.surrogates import PRESETS
from engage.system.errors import EngageError

__all__ = ["ExplorerWidget", "widgets"]


class ExplorerWidget(ipywidgets.VBox):
    """The explorer's controls and its figure, for JupyterLab (built by :func:`widgets`).

    Two dropdowns (strategy among :data:`LEARNING_STRATEGIES`, preset), an ``IntSlider`` for the
    day (``0..n_days``) and a ``FloatSlider`` for the time of day; a progress bar and a status
    line; the figure, as an ``ipywidgets.Image`` redrawn whenever a control changes.

    The figure is an Image widget rather than the output of an ``ipywidgets.interactive``: an
    ``interactive`` writes into an ``Output`` widget, which the headless executors (nbclient,
    under papermill and nbconvert) emulate by sending messages back to the kernel while they wait
    for its reply -- a race that can hang the execution (jupyter/nbclient#312). Updating
    an Image only sends widget state from the kernel, so the notebook executes headless.

    Attributes:
        explorer: The :class:`Explorer` drawn with.
        strategy, preset: The dropdowns.
        day, time_h: The sliders.
        progress, status: Progress of a new run, and what was drawn (or what went wrong).
        image: The figure (PNG).
    """

    def __init__(
        self,
        explorer: Explorer,
        strategy: str = "paper-mixed",
        preset: str = "paper",
        day: int | None = None,
        time_h: float | None = None,
        dpi: int = 80,
    ):
        lo, hi = explorer.world.time_bounds_h
        self.explorer = explorer
        self.dpi = dpi
        self.strategy = ipywidgets.Dropdown(
            options=list(LEARNING_STRATEGIES), value=strategy, description="strategy"
        )
        self.preset = ipywidgets.Dropdown(options=list(PRESETS), value=preset, description="preset")
        self.day = ipywidgets.IntSlider(
            value=explorer.n_days if day is None else int(day),
            min=0,
            max=explorer.n_days,
            description="day",
            continuous_update=False,
        )
        self.time_h = ipywidgets.FloatSlider(
            value=(lo + hi) / 2 if time_h is None else float(time_h),
            min=lo,
            max=hi,
            step=0.25,
            description="time (h)",
            continuous_update=False,
        )
        self.progress = ipywidgets.IntProgress(value=0, min=0, max=explorer.n_days)
        self.status = ipywidgets.HTML()
        self.image = ipywidgets.Image(format="png")
        super().__init__(
            [
                ipywidgets.HBox([self.strategy, self.preset]),
                ipywidgets.HBox([self.day, self.time_h]),
                ipywidgets.HBox([self.progress, self.status]),
                self.image,
            ]
        )
        for control in (self.strategy, self.preset, self.day, self.time_h):
            control.observe(self.redraw, names="value")
        self.redraw()

    def _on_day(self, day: int) -> None:
        self.progress.value = day
        self.status.value = f"simulating {self.strategy.value} ({self.preset.value}): day {day}"

    def redraw(self, change: object = None) -> None:
        """Draw the figure for the controls' current values (simulating the run if needed)."""
        strategy, preset = self.strategy.value, self.preset.value
        start = time.perf_counter()
        try:
            if not self.explorer.is_cached(strategy, preset):
                self.progress.value = 0
                self._on_day(0)
                self.explorer.run(strategy, preset, on_day=self._on_day)
            self.progress.value = self.progress.max
            self.image.value = self.explorer.png(
                strategy, preset, self.day.value, self.time_h.value, dpi=self.dpi
            )
        except EngageError as err:
            self.status.value = f"<span style='color: #b00'>{html.escape(str(err))}</span>"
            return
        self.status.value = f"drawn in {time.perf_counter() - start:.2f} s"


def widgets(
    explorer: Explorer,
    strategy: str = "paper-mixed",
    preset: str = "paper",
    day: int | None = None,
    time_h: float | None = None,
) -> ExplorerWidget:
    """The :class:`ExplorerWidget` of ``explorer``, to show in JupyterLab.

    Building it draws the first figure (and simulates that run if it is not cached).

    Args:
        explorer: The explorer to draw with.
        strategy: Initial strategy.
        preset: Initial preset.
        day: Initial day (default: the last).
        time_h: Initial time of day (default: the middle of the day).
    """
    return ExplorerWidget(explorer, strategy, preset, day, time_h)
