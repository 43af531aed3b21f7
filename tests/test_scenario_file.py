import textwrap

import pytest

from engage.errors import ConfigError
from engage.scenario_file import builtin_scenarios, load_scenario

VALID = textwrap.dedent(
    """
    name = "tiny"
    [domain]
    time_h = [0.0, 10.0]
    distance_m = [0.0, 4.0]
    [arrivals]
    rate_unit_s = 60.0
    knots_h = [0.0, 10.0]
    rates = [0.1, 0.2]
    [[positions]]
    name = "a"
    [[positions.bumps]]
    peak = 0.8
    time_h = 3.0
    distance_m = 1.0
    time_width_h = 1.0
    distance_width_m = 1.0
    [[positions]]
    name = "b"
    [positions.grid]
    time_h = [0.0, 10.0]
    distance_m = [0.0, 4.0]
    probability = [[0.1, 0.2], [0.3, 0.4]]
    """
)


def write(tmp_path, text):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


def test_builtin_paper_is_listed():
    assert "paper" in builtin_scenarios()


def test_valid_file_with_bumps_and_grid(tmp_path):
    world = load_scenario(write(tmp_path, VALID))
    assert world.name == "tiny" and world.n_positions == 2
    assert world.max_probability == pytest.approx(0.8)
    assert world.arrivals.max_rate_per_hour == pytest.approx(12.0)


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("peak = 0.8", "peak = 1.2", "positions[0].bumps[0].peak = 1.2"),
        (
            "[[0.1, 0.2], [0.3, 0.4]]",
            "[[0.1, 0.2], [0.3, -0.4]]",
            "positions[1].grid.probability[1][1]",
        ),
        (
            "time_h = [0.0, 10.0]\ndistance_m = [0.0, 4.0]\n[arrivals]",
            "time_h = [10.0, 0.0]\ndistance_m = [0.0, 4.0]\n[arrivals]",
            "domain.time_h",
        ),
        ("rates = [0.1, 0.2]", "rates = [0.1, 0.0]", "arrivals.rates[1] = 0.0"),
        ("rates = [0.1, 0.2]", "rates = [0.1, -2]", "arrivals.rates[1] = -2"),
        ("time_width_h = 1.0\n", "", "positions[0].bumps[0].time_width_h is missing"),
        ('name = "a"', 'name = "a"\ncolour = "red"', "positions[0].colour"),
        ("rate_unit_s = 60.0", "rate_unit_s = 0", "arrivals.rate_unit_s = 0"),
        ("peak = 0.8", 'peak = "high"', "positions[0].bumps[0].peak = 'high'"),
    ],
)
def test_invalid_field_is_named(tmp_path, old, new, field):
    assert old in VALID
    with pytest.raises(ConfigError) as err:
        load_scenario(write(tmp_path, VALID.replace(old, new, 1)))
    message = str(err.value)
    assert field in message
    assert "\n" not in message


def test_missing_section(tmp_path):
    text = VALID.split("[arrivals]")[0]
    with pytest.raises(ConfigError, match="arrivals is missing"):
        load_scenario(write(tmp_path, text))


def test_unknown_top_level_key(tmp_path):
    with pytest.raises(ConfigError, match="seed.*unknown key"):
        load_scenario(write(tmp_path, "seed = 3\n" + VALID))


@pytest.mark.parametrize(
    ("text", "match"),
    [("", "empty"), ("   \n", "empty"), ("x = [", "not valid TOML"), ("a = 1\n", "unknown key")],
)
def test_not_a_scenario(tmp_path, text, match):
    with pytest.raises(ConfigError, match=match):
        load_scenario(write(tmp_path, text))


def test_missing_file_lists_builtins(tmp_path):
    with pytest.raises(ConfigError, match="no such file.*paper"):
        load_scenario(tmp_path / "nope.toml")
