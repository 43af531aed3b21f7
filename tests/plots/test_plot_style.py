"""Tests of engage.plots.style and of the package's shape: who draws, what it exports."""

import ast
from pathlib import Path

import matplotlib.pyplot as plt
import pytest

import engage.plots
from engage.plots.style import (
    POSITION_COLOURS,
    STRATEGY_COLOURS,
    draw_band,
    position_colour,
    strategy_colour,
)

PACKAGE = Path(engage.plots.__file__).parents[1]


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


def imports(path):
    """``(module, names)`` of every import statement of a source file."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            yield from ((alias.name, []) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module, [alias.name for alias in node.names]


#: The figure and analysis modules: no private name imported across them, none over 900 lines.
FIGURES_AND_ANALYSIS = [
    *sorted((PACKAGE / "plots").glob("*.py")),
    *(
        PACKAGE / f"{name}.py"
        for name in (
            "analysis",
            "explore",
            "fidelity",
            "hyperparameters",
            "inspection",
            "report",
            "reproduction",
        )
    ),
]


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")), ids=lambda p: p.name)
def test_only_the_plots_package_and_the_explorer_draw(path):
    drawing = {m for m, _ in imports(path) if m.split(".")[0] in {"matplotlib", "seaborn"}}
    if path.parent.name != "plots" and path.name != "explore.py":
        assert not drawing, f"{path.relative_to(PACKAGE)} imports {drawing}"


@pytest.mark.parametrize("path", FIGURES_AND_ANALYSIS, ids=lambda p: p.name)
def test_figure_and_analysis_modules_are_small_and_use_public_names(path):
    private = [
        (m, n)
        for m, names in imports(path)
        for n in names
        if m.startswith("engage.") and n[0] == "_"
    ]
    assert not private, f"{path.relative_to(PACKAGE)} imports private names {private}"
    assert len(path.read_text().splitlines()) <= 900


def test_every_figure_is_re_exported():
    from engage.plots import explorer, fidelity, hyperparameters, runs, world

    for module in (explorer, fidelity, hyperparameters, runs, world):
        for name in module.__all__:
            if name.startswith("plot_"):
                assert getattr(engage.plots, name) is getattr(module, name)
                assert name in engage.plots.__all__
