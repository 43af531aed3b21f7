"""Tests of engage.plots.style and of what engage.plots exports."""

import matplotlib.pyplot as plt

import engage.plots
from engage.plots.style import (
    POSITION_COLOURS,
    STRATEGY_COLOURS,
    draw_band,
    position_colour,
    strategy_colour,
)


def test_strategy_colours_are_the_table_or_a_stable_fallback():
    assert strategy_colour("random") == STRATEGY_COLOURS["random"]
    fallback = strategy_colour("not-a-strategy")
    assert fallback == strategy_colour("not-a-strategy") and fallback.startswith("#")
    assert fallback not in {"", None}


def test_position_colours_repeat_after_the_palette():
    assert position_colour(1) == POSITION_COLOURS[0]
    assert position_colour(len(POSITION_COLOURS) + 2) == POSITION_COLOURS[1]


def test_band_is_optional():
    fig, ax = plt.subplots()
    draw_band(ax, [1, 2], [0.5, 0.6], [0.4, 0.5], [0.6, 0.7], label="m")
    draw_band(ax, [1, 2], [0.5, 0.6], None, None)
    assert len(ax.get_lines()) == 2 and len(ax.collections) == 1
    assert ax.collections[0].get_label() == "95% interval"
    plt.close(fig)


def test_every_figure_is_re_exported():
    from engage.plots import explorer, fidelity, fixed_vs_fitted, runs, world

    for module in (explorer, fidelity, fixed_vs_fitted, runs, world):
        for name in module.__all__:
            if name.startswith("plot_"):
                assert getattr(engage.plots, name) is getattr(module, name)
                assert name in engage.plots.__all__
