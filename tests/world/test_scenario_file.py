import os
import textwrap
from dataclasses import replace

import pytest
from engage_cli import run_cli

from engage.system.errors import ConfigError
from engage.world.scenario_file import (
    builtin_scenarios,
    load_scenario,
    scenario_from_text,
    scenario_to_toml,
)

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


# -- numbers too large for a float ---------------------------------------------------------------

HUGE = "1" + "0" * 400  # 10**400: an integer TOML reads, too large for a float
HUGE_SHOWN = "1000…000 (401 digits)"
TOO_LARGE = "too large for a number (a float reaches about 1.8e308)"

_GRID = "time_h = [0.0, 10.0]\ndistance_m = [0.0, 4.0]\nprobability = [[0.1, 0.2], [0.3, 0.4]]"
_DOMAIN = "time_h = [0.0, 10.0]\ndistance_m = [0.0, 4.0]\n[arrivals]"

FINITE, POSITIVE, PROBABILITY = "a finite number", "a positive number", "a probability in [0, 1]"


def _in(context: str, old: str, new: str) -> tuple[str, str]:
    """``context`` (a unique text of VALID) and the same text with ``old`` replaced by ``new``."""
    return context, context.replace(old, new)


#: Every numeric field of a scenario file: (text in VALID, the same with {N}, field, valid).
NUMERIC_FIELDS = [
    (*_in(_DOMAIN, "[0.0, 10.0]", "[{N}, 10.0]"), "domain.time_h[0]", FINITE),
    (*_in(_DOMAIN, "[0.0, 10.0]", "[0.0, {N}]"), "domain.time_h[1]", FINITE),
    (*_in(_DOMAIN, "[0.0, 4.0]", "[{N}, 4.0]"), "domain.distance_m[0]", FINITE),
    (*_in(_DOMAIN, "[0.0, 4.0]", "[0.0, {N}]"), "domain.distance_m[1]", FINITE),
    ("rate_unit_s = 60.0", "rate_unit_s = {N}", "arrivals.rate_unit_s", POSITIVE),
    ("knots_h = [0.0, 10.0]", "knots_h = [{N}, 10.0]", "arrivals.knots_h[0]", FINITE),
    ("knots_h = [0.0, 10.0]", "knots_h = [0.0, {N}]", "arrivals.knots_h[1]", FINITE),
    ("rates = [0.1, 0.2]", "rates = [{N}, 0.2]", "arrivals.rates[0]", POSITIVE),
    ("rates = [0.1, 0.2]", "rates = [0.1, {N}]", "arrivals.rates[1]", POSITIVE),
    ("peak = 0.8", "peak = {N}", "positions[0].bumps[0].peak", PROBABILITY),
    ("time_h = 3.0", "time_h = {N}", "positions[0].bumps[0].time_h", FINITE),
    ("distance_m = 1.0", "distance_m = {N}", "positions[0].bumps[0].distance_m", FINITE),
    ("time_width_h = 1.0", "time_width_h = {N}", "positions[0].bumps[0].time_width_h", POSITIVE),
    (
        "distance_width_m = 1.0",
        "distance_width_m = {N}",
        "positions[0].bumps[0].distance_width_m",
        POSITIVE,
    ),
    (*_in(_GRID, "[0.0, 10.0]", "[0.0, {N}]"), "positions[1].grid.time_h[1]", FINITE),
    (*_in(_GRID, "[0.0, 4.0]", "[{N}, 4.0]"), "positions[1].grid.distance_m[0]", FINITE),
    (*_in(_GRID, "0.3, 0.4", "0.3, {N}"), "positions[1].grid.probability[1][1]", PROBABILITY),
]


@pytest.mark.parametrize(("old", "new", "field", "valid"), NUMERIC_FIELDS)
@pytest.mark.parametrize("sign", ["", "-"])
def test_an_integer_too_large_for_a_float_is_refused_naming_the_field(
    tmp_path, old, new, field, valid, sign
):
    assert old in VALID
    path = write(tmp_path, VALID.replace(old, new.format(N=sign + HUGE), 1))
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    assert str(err.value) == (f"{path}: {field} = {sign}{HUGE_SHOWN}: {TOO_LARGE}; valid: {valid}")


def test_a_large_integer_within_the_float_range_is_shown_abbreviated(tmp_path):
    path = write(tmp_path, VALID.replace("peak = 0.8", "peak = 1" + "0" * 300))
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    assert str(err.value) == (
        f"{path}: positions[0].bumps[0].peak = 1000…000 (301 digits): a probability in [0, 1]"
    )


def test_a_huge_integer_where_a_string_or_list_belongs_is_shown_abbreviated(tmp_path):
    path = write(tmp_path, VALID.replace('name = "tiny"', f"name = {HUGE}"))
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    assert str(err.value) == f"{path}: name = {HUGE_SHOWN}: a string"
    text = VALID.replace("[[0.1, 0.2], [0.3, 0.4]]", f"[[0.1, 0.2], [0.3, 0.4], [{HUGE}]]")
    with pytest.raises(ConfigError) as err:
        load_scenario(write(tmp_path, text))
    assert str(err.value) == (
        f"{path}: positions[1].grid.probability = [[0.1, 0.2], [0.3, 0.4], [{HUGE_SHOWN}]]: "
        "2 rows (one per grid time)"
    )


def test_a_hexadecimal_integer_too_large_for_a_float_is_refused(tmp_path):
    # 0x ffff...f (5000 hex digits) has 6021 decimal digits: more than Python turns into text.
    path = write(tmp_path, VALID.replace("peak = 0.8", "peak = 0x" + "f" * 5000))
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    assert str(err.value) == (
        f"{path}: positions[0].bumps[0].peak = 3980…375 (6021 digits): {TOO_LARGE}; "
        "valid: a probability in [0, 1]"
    )


def test_an_integer_longer_than_python_reads_is_refused_naming_its_line(tmp_path):
    # tomllib lets int()'s ValueError through for more than 4300 digits (no field path known).
    path = write(tmp_path, VALID.replace("peak = 0.8", "peak = 1" + "0" * 5000))
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    line = VALID.splitlines().index("peak = 0.8") + 1
    assert str(err.value) == f"{path}: line {line}: peak = 1000…000 (5001 digits): {TOO_LARGE}"


def test_arrays_nested_too_deeply_are_refused(tmp_path):
    path = write(tmp_path, "a = " + "[" * 5000 + "]" * 5000)
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    assert str(err.value) == f"{path}: not valid TOML (arrays or tables nested too deeply)"


@pytest.mark.parametrize(
    "text",
    [
        VALID.replace("peak = 0.8", f"peak = {HUGE}"),
        VALID.replace("peak = 0.8", "peak = 1" + "0" * 5000),
    ],
    ids=["401-digits", "5001-digits"],
)
def test_cli_refuses_a_huge_integer_with_one_line_and_status_2(tmp_path, text):
    path = write(tmp_path, text)
    result = run_cli("scenario", "--scenario", path)
    assert result.returncode == 2 and result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr
    assert lines[0].startswith(f"engage: error: --scenario: {path}: ")
    assert "digits): too large for a number" in lines[0]


# -- what --scenario names: empty, a directory, a missing path, an unknown name -----------------

BUILTINS = ", ".join(builtin_scenarios())
GIVE = "give a built-in scenario name or the path of a .toml file"


@pytest.mark.parametrize("source", ["", "   ", "\t\n"])
def test_an_empty_scenario_is_refused_listing_what_is_valid(source):
    with pytest.raises(ConfigError) as err:
        load_scenario(source)
    assert str(err.value) == (
        f"{source!r}: the scenario is empty; give a built-in scenario name ({BUILTINS}) "
        "or the path of a .toml file"
    )


def test_a_directory_is_refused(tmp_path):
    with pytest.raises(ConfigError) as err:
        load_scenario(tmp_path)
    assert str(err.value) == (
        f"{tmp_path}: a directory, not a scenario file (built-in scenarios: {BUILTINS}); {GIVE}"
    )


def test_a_missing_path_is_refused(tmp_path):
    path = tmp_path / "nope.toml"
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    assert str(err.value) == f"{path}: no such file (built-in scenarios: {BUILTINS}); {GIVE}"


@pytest.mark.parametrize(("source", "hint"), [("papr", " (did you mean 'paper'?)"), ("mall", "")])
def test_a_name_that_is_not_a_builtin_is_refused_listing_them(source, hint):
    with pytest.raises(ConfigError) as err:
        load_scenario(source)
    assert str(err.value) == (
        f"{source}: no such file (built-in scenarios: {BUILTINS}); {GIVE}{hint}"
    )


@pytest.mark.parametrize("source", ["a\x00b", "two\nlines", " padded "])
def test_an_unprintable_or_padded_source_is_quoted_on_one_line(source):
    with pytest.raises(ConfigError) as err:
        load_scenario(source)
    assert str(err.value).startswith(f"{source!r}: no such file")
    assert "\n" not in str(err.value)


def test_a_name_too_long_for_the_file_system_is_refused():
    with pytest.raises(ConfigError) as err:
        load_scenario("x" * 5000)
    message = str(err.value)
    assert "(5000 characters): not a usable path" in message and len(message) < 400


@pytest.mark.parametrize(
    ("source", "message"),
    [
        ("", f"'': the scenario is empty; give a built-in scenario name ({BUILTINS})"),
        ("papr", f"papr: no such file (built-in scenarios: {BUILTINS})"),
        ("{tmp}", f"{{tmp}}: a directory, not a scenario file (built-in scenarios: {BUILTINS})"),
    ],
)
def test_cli_names_a_bad_scenario_with_one_line_and_status_2(tmp_path, source, message):
    result = run_cli("scenario", "--scenario", source.format(tmp=tmp_path))
    assert result.returncode == 2 and result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("engage: error: --scenario: " + message.format(tmp=tmp_path))


# -- writing a scenario ---------------------------------------------------------------------------


def test_the_paper_scenario_round_trips_through_toml(tmp_path):
    paper = load_scenario("paper")
    text = scenario_to_toml(paper)
    assert scenario_from_text(text) == paper
    path = tmp_path / "paper.toml"
    path.write_text(text, encoding="utf-8")
    assert load_scenario(path) == paper


def test_bumps_and_grids_round_trip_with_exact_floats(tmp_path):
    world = load_scenario(write(tmp_path, VALID))
    world = replace(
        world,
        name='odd "name" \\ with\ttab\nnewline \x7f and ünïcödé 🙂',
        time_bounds_h=(-0.0, 10.0),
        arrivals=replace(world.arrivals, rates=(0.1 + 0.2, 5e-324), rate_unit_s=1e300),
    )
    back = scenario_from_text(scenario_to_toml(world))
    assert back == world
    assert repr(back) == repr(world)  # the same floats, bit for bit (-0.0 included)


def test_a_lone_surrogate_cannot_be_written():
    world = replace(load_scenario("paper"), description="bad \ud800")
    with pytest.raises(ConfigError, match="description = 'bad \\\\ud800': holds a lone surrogate"):
        scenario_to_toml(world)


def test_save_scenario_writes_a_world_once_and_reads_back(tmp_path, other_scenario):
    from engage.world.scenario_file import save_scenario

    path = save_scenario(other_scenario, tmp_path / "worlds" / "other.toml")
    assert load_scenario(path) == other_scenario
    first = path.stat().st_mtime_ns
    os.utime(path, ns=(first - 10**9, first - 10**9))  # an older time stamp, kept if unchanged
    save_scenario(other_scenario, path)
    assert path.stat().st_mtime_ns == first - 10**9
    save_scenario(load_scenario("paper"), path)
    assert load_scenario(path).name == "paper"
