"""Round-trip properties of engage's two file formats: scenario TOML files and trial logs.

- **Scenarios.** For every valid scenario Hypothesis can build -- 1 to 6 positions, each a
  :class:`~engage.world.scenario.BumpModel` (1-3 bumps, peaks in [0, 1], any finite centres,
  positive widths) or a :class:`~engage.world.scenario.GridModel` (2-4 x 2-4 probabilities on
  strictly increasing grids); any finite domains ``low < high``; arrival knots strictly increasing
  and spanning the time domain with positive rates; any names and descriptions (quotes, backslashes,
  control characters, non-ASCII) -- ``scenario_from_text(scenario_to_toml(s)) == s``, with every
  float bit for bit (``repr`` equal: ``-0.0``, subnormals, ``1e308``), and the text written to a
  UTF-8 file loads back with ``load_scenario(path)``.
- **Trial logs.** For random logs with the columns of :data:`engage.runs.simulation.LOG_COLUMNS` and
  the
  dtypes :func:`engage.runs.simulation.simulate` gives them (integers, bools, floats -- any finite
  ``time_h`` and ``distance_m``; any float, ``nan`` and ``inf`` included, in ``p_true``,
  ``position_prob`` and ``distance_density`` -- and categorical strategy and branch names),
  ``write_log`` then ``read_log`` gives an identical frame for ``.parquet``; for ``.csv`` (plain
  and gzip'd) every value comes back exactly (floats bit for bit) and ``read_log`` restores the
  three categorical columns.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
from hypothesis import example, given, settings
from hypothesis import strategies as st

from engage.runs.logs import read_log, write_log
from engage.runs.simulation import LOG_COLUMNS
from engage.strategies import STRATEGIES
from engage.world.scenario import ArrivalProfile, Bump, BumpModel, GridModel, Position, Scenario
from engage.world.scenario_file import load_scenario, scenario_from_text, scenario_to_toml

# -- scenarios ------------------------------------------------------------------------------------

FINITE = st.floats(allow_nan=False, allow_infinity=False)
POSITIVE = st.floats(min_value=0.0, exclude_min=True, allow_infinity=False)
PROBABILITY = st.floats(min_value=0.0, max_value=1.0)


def increasing(min_size: int, max_size: int) -> st.SearchStrategy[tuple[float, ...]]:
    """Strictly increasing finite floats (``-0.0`` and ``0.0`` count as one value)."""
    return st.lists(FINITE, min_size=min_size, max_size=max_size, unique_by=lambda x: x + 0.0).map(
        lambda xs: tuple(sorted(xs))
    )


@st.composite
def bump_models(draw: st.DrawFn) -> BumpModel:
    bump = st.builds(Bump, PROBABILITY, FINITE, FINITE, POSITIVE, POSITIVE)
    return BumpModel(tuple(draw(st.lists(bump, min_size=1, max_size=3))))


@st.composite
def grid_models(draw: st.DrawFn) -> GridModel:
    time_h = draw(increasing(2, 4))
    distance_m = draw(increasing(2, 4))
    row = st.lists(PROBABILITY, min_size=len(distance_m), max_size=len(distance_m)).map(tuple)
    table = draw(st.lists(row, min_size=len(time_h), max_size=len(time_h)))
    return GridModel(time_h, distance_m, tuple(table))


@st.composite
def scenarios(draw: st.DrawFn) -> Scenario:
    """Valid scenarios: what ``parse_scenario`` accepts, as the values it would give."""
    time_bounds = draw(increasing(2, 2))
    distance_bounds = draw(increasing(2, 2))
    inner = draw(st.lists(FINITE, max_size=4))
    knots = tuple(sorted(set((*inner, *time_bounds))))  # -0.0 and 0.0: one knot
    rates = tuple(draw(st.lists(POSITIVE, min_size=len(knots), max_size=len(knots))))
    position = st.builds(Position, st.text(max_size=12), st.one_of(bump_models(), grid_models()))
    return Scenario(
        name=draw(st.text(max_size=20)),
        description=draw(st.text(max_size=40)),
        time_bounds_h=time_bounds,
        distance_bounds_m=distance_bounds,
        positions=tuple(draw(st.lists(position, min_size=1, max_size=6))),
        arrivals=ArrivalProfile(knots, rates, draw(POSITIVE)),
    )


#: A scenario with the awkward values the generator reaches only now and then.
AWKWARD = Scenario(
    name='quote " backslash \\ tab \t newline \n del \x7f nul \x00 ünï 🙂',
    description="",
    time_bounds_h=(-0.0, 1e308),
    distance_bounds_m=(5e-324, 2.2250738585072014e-308),
    positions=(
        Position("", BumpModel((Bump(0.0, -1e308, -0.0, 5e-324, 1.7976931348623157e308),))),
        Position("\u2028", GridModel((-1.5, 0.1 + 0.2), (0.0, 1.0, 2.0), ((1.0, 0.0, -0.0),) * 2)),
    ),
    arrivals=ArrivalProfile((-1e-300, 1e308), (5e-324, 1e308), 1e-300),
)


@settings(max_examples=80, deadline=None)
@example(AWKWARD)
@example(load_scenario("paper"))
@given(scenarios())
def test_a_scenario_written_to_toml_reads_back_equal(world):
    text = scenario_to_toml(world)
    back = scenario_from_text(text, "written.toml")
    assert back == world
    assert repr(back) == repr(world)  # every float bit for bit: -0.0 stays -0.0
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "world.toml"
        path.write_text(text, encoding="utf-8")
        assert load_scenario(path) == world


def test_the_scenario_generator_builds_both_models():
    """The generator above is not vacuous: it builds bump and grid positions."""
    seen: set[str] = set()

    @settings(max_examples=60, deadline=None, database=None)
    @given(scenarios())
    def collect(world):
        seen.update(type(p.model).__name__ for p in world.positions)

    collect()
    assert seen == {"BumpModel", "GridModel"}


# -- trial logs -----------------------------------------------------------------------------------

STRATEGY_NAMES = list(STRATEGIES)
BRANCHES = ["mean", "ci", "uniform", "thompson", "greedy", "ucb", "optimal", "override"]
INT64 = st.integers(min_value=-(2**63), max_value=2**63 - 1)
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)


@st.composite
def trial_logs(draw: st.DrawFn) -> pd.DataFrame:
    """A log with :data:`LOG_COLUMNS` and ``simulate``'s dtypes (1 to 12 rows)."""
    n = draw(st.integers(min_value=1, max_value=12))

    def column(elements: st.SearchStrategy) -> list:
        return draw(st.lists(elements, min_size=n, max_size=n))

    log = pd.DataFrame(
        {
            "replicate": np.array(column(INT64), dtype=np.int64),
            "day": np.array(column(INT64), dtype=np.int64),
            "trial": np.array(column(INT64), dtype=np.int64),
            "time_h": np.array(column(FINITE), dtype=np.float64),
            "position": np.array(column(st.integers(-(2**53), 2**53)), dtype=np.int64),
            "distance_m": np.array(column(FINITE), dtype=np.float64),
            "success": np.array(column(st.booleans()), dtype=bool),
            "p_true": np.array(column(ANY_FLOAT), dtype=np.float64),
            "strategy": pd.Categorical(column(st.sampled_from(STRATEGY_NAMES))),
            "position_prob": np.array(column(ANY_FLOAT), dtype=np.float64),
            "distance_density": np.array(column(ANY_FLOAT), dtype=np.float64),
            "position_branch": pd.Categorical(column(st.sampled_from(BRANCHES))),
            "distance_branch": pd.Categorical(column(st.sampled_from(BRANCHES))),
        }
    )
    assert tuple(log.columns) == LOG_COLUMNS
    return log


def round_trip(log: pd.DataFrame, suffix: str) -> pd.DataFrame:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"log{suffix}"
        write_log(log, path)
        return read_log(path)


def assert_floats_bit_for_bit(back: pd.DataFrame, log: pd.DataFrame) -> None:
    """``assert_frame_equal`` calls ``nan == nan`` and ``-0.0 == 0.0`` equal: compare the bits."""
    for column in log.columns:
        if log[column].dtype == np.float64:
            got = back[column].to_numpy(dtype=np.float64).view(np.int64)
            expected = log[column].to_numpy(dtype=np.float64).view(np.int64)
            nan = np.isnan(log[column].to_numpy())
            np.testing.assert_array_equal(got[~nan], expected[~nan], err_msg=column)
            assert np.isnan(back[column].to_numpy()[nan]).all(), column


@settings(max_examples=40, deadline=None)
@given(trial_logs())
def test_a_parquet_log_reads_back_identical(log):
    back = round_trip(log, ".parquet")
    pd.testing.assert_frame_equal(back, log, check_exact=True)
    assert_floats_bit_for_bit(back, log)


@settings(max_examples=40, deadline=None)
@given(trial_logs(), st.sampled_from([".csv", ".csv.gz"]))
def test_a_csv_log_reads_back_every_value_exactly(log, suffix):
    back = round_trip(log, suffix)
    categorical = [c for c in log.columns if isinstance(log[c].dtype, pd.CategoricalDtype)]
    as_text = {c: log[c].astype(str) for c in categorical}
    expected = log.assign(**as_text)
    got = back.assign(**{c: back[c].astype(str) for c in categorical})
    pd.testing.assert_frame_equal(got, expected, check_exact=True)
    assert_floats_bit_for_bit(back, log)


def test_a_csv_log_reads_back_identical_dtypes_included():
    log = _simulated_like_log()
    back = round_trip(log, ".csv")
    pd.testing.assert_frame_equal(back, log, check_exact=True)


def _simulated_like_log() -> pd.DataFrame:
    """Two rows as :func:`engage.runs.simulation.simulate` writes them."""
    return pd.DataFrame(
        {
            "replicate": np.array([0, 0], dtype=np.int64),
            "day": np.array([1, 1], dtype=np.int64),
            "trial": np.array([0, 1], dtype=np.int64),
            "time_h": [0.1, 0.2],
            "position": np.array([1, 3], dtype=np.int64),
            "distance_m": [1.5, 4.25],
            "success": [True, False],
            "p_true": [0.3, 0.7],
            "strategy": pd.Categorical(["paper-mixed", "paper-mixed"]),
            "position_prob": [0.9, 0.05],
            "distance_density": [1.2, np.inf],
            "position_branch": pd.Categorical(["mean", "uniform"]),
            "distance_branch": pd.Categorical(["ci", "mean"]),
        }
    )
