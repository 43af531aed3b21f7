"""The whole-study figure of ``engage bench`` (engage/plots/bench.py) draws what it is given."""

import matplotlib.pyplot as plt
import pytest

from engage.bench.studies import StudyBench
from engage.plots.bench import NEW_COLOUR, OLD_COLOUR, plot_study_comparison
from engage.system.errors import ConfigError

OLD = [
    StudyBench("paper-mixed:preset=paper", 300, 60, 2, 95.4, 1_400_000, int(1.74e9), 0.487),
    StudyBench("random", 300, 60, 2, 20.0, 1_500_000, int(1.55e9), 0.130),
]
NEW = [
    StudyBench("paper-mixed:preset=paper", 300, 60, 2, 60.7, 1_400_000, int(1.25e9), 0.487),
    StudyBench("random", 300, 60, 2, 24.0, 1_500_000, int(1.03e9), 0.130),
]


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _bars(ax, colour):
    from matplotlib.colors import to_hex

    return [p for p in ax.patches if to_hex(p.get_facecolor()) == colour]


def test_each_study_has_both_bars_at_its_values_and_its_ratio():
    fig = plot_study_comparison(NEW, OLD, against="abc123", memory_target_gb=1.5)
    wall, memory = fig.axes
    # drawn top to bottom in the order given: the first study has the highest bar
    new_wall = sorted(_bars(wall, NEW_COLOUR), key=lambda p: -p.get_y())
    old_wall = sorted(_bars(wall, OLD_COLOUR), key=lambda p: -p.get_y())
    assert [p.get_width() for p in new_wall] == [60.7, 24.0]
    assert [p.get_width() for p in old_wall] == [95.4, 20.0]
    new_memory = sorted(_bars(memory, NEW_COLOUR), key=lambda p: -p.get_y())
    assert [round(p.get_width(), 2) for p in new_memory] == [1.25, 1.03]
    ratios = [t for t in wall.texts if t.get_text().endswith("×")]
    assert [t.get_text() for t in sorted(ratios, key=lambda t: -t.get_position()[1])] == [
        "0.64×",
        "1.20×",
    ]
    assert ratios[0].get_color() != ratios[1].get_color()  # slower is drawn in another colour
    assert any(line.get_xdata()[0] == 1.5 for line in memory.lines)  # the memory target
    labels = [t.get_text() for t in wall.get_yticklabels()]
    assert labels[0].startswith("paper-mixed:preset=paper\n300 × 60, 2 workers")
    assert "abc123" in fig.get_suptitle()
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["abc123", "this code"]


def test_without_a_revision_only_this_codes_bars_are_drawn():
    fig = plot_study_comparison(NEW)
    wall, memory = fig.axes
    assert len(_bars(wall, NEW_COLOUR)) == 2 and not _bars(wall, OLD_COLOUR)
    assert not [t for t in wall.texts if t.get_text().endswith("×")]
    assert not memory.lines


@pytest.mark.parametrize(
    ("new", "old", "message"),
    [
        ([], None, "at least one study"),
        (NEW, OLD[::-1], "do not pair"),
        (NEW, OLD[:1], "do not pair"),
    ],
)
def test_bad_input_is_refused(new, old, message):
    with pytest.raises(ConfigError, match=message):
        plot_study_comparison(new, old)
