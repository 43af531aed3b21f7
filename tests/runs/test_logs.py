import pandas as pd
import pytest

from engage.runs.logs import read_log, write_log
from engage.system.errors import LogFormatError

GOOD = pd.DataFrame(
    {"time_h": [1.0, 2.0], "position": [1, 3], "distance_m": [0.5, 4.0], "success": [True, False]}
)


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_roundtrip(tmp_path, suffix):
    path = tmp_path / f"log{suffix}"
    write_log(GOOD, path)
    log = read_log(path, n_positions=3, time_bounds_h=(0, 12), distance_bounds_m=(0, 5))
    assert log["position"].tolist() == [1, 3]
    assert log["success"].tolist() == [True, False]


@pytest.mark.parametrize(
    ("column", "value", "match"),
    [
        ("time_h", float("nan"), "row 1, column time_h"),
        ("time_h", float("inf"), "row 1, column time_h"),
        ("time_h", 13.0, "row 1, column time_h = 13.0"),
        ("distance_m", -1.0, "row 1, column distance_m"),
        ("position", 4, "row 1, column position = 4"),
        ("success", 0.5, "row 1, column success = .?0.5"),
    ],
)
def test_bad_values_name_row_and_column(tmp_path, column, value, match):
    log = GOOD.copy()
    log[column] = log[column].astype(object)
    log.loc[1, column] = value
    path = tmp_path / "log.csv"
    log.to_csv(path, index=False)
    with pytest.raises(LogFormatError, match=match):
        read_log(path, n_positions=3, time_bounds_h=(0, 12), distance_bounds_m=(0, 5))


def test_missing_column(tmp_path):
    path = tmp_path / "log.csv"
    GOOD.drop(columns="distance_m").to_csv(path, index=False)
    with pytest.raises(LogFormatError, match="missing column.*distance_m"):
        read_log(path)


@pytest.mark.parametrize(("name", "content"), [("e.csv", ""), ("x.parquet", "not parquet")])
def test_empty_or_not_a_table(tmp_path, name, content):
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(LogFormatError):
        read_log(path)


def test_missing_file(tmp_path):
    with pytest.raises(LogFormatError, match="no such file"):
        read_log(tmp_path / "nope.parquet")


def test_header_only(tmp_path):
    path = tmp_path / "h.csv"
    path.write_text("time_h,position,distance_m,success\n")
    with pytest.raises(LogFormatError, match="no rows"):
        read_log(path)


def test_a_gzipped_csv_log_is_read(tmp_path):
    """Issue 14: `engage predict --log log.csv.gz` said "not a readable Parquet table"."""
    path = tmp_path / "log.csv.gz"
    GOOD.to_csv(path, index=False, compression="gzip")
    pd.testing.assert_frame_equal(read_log(path), GOOD)


def test_a_csv_header_with_spaces_after_the_commas_is_read(tmp_path):
    """Issue 14: the README's column list, pasted as a header, gave "missing column(s)"."""
    path = tmp_path / "log.csv"
    path.write_text("time_h, position, distance_m, success\n1.0, 1, 0.5, 1\n2.0, 3, 4.0, 0\n")
    pd.testing.assert_frame_equal(read_log(path), GOOD)


def test_a_missing_column_message_shows_what_was_found(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("time;position;distance;success\n1;1;0.5;1\n")
    with pytest.raises(LogFormatError, match=r"found \['time;position;distance;success'\]"):
        read_log(path)


@pytest.mark.parametrize("name", ["log.txt", "log.gz", "log", ".csv"])
def test_an_unknown_file_ending_names_the_valid_ones(tmp_path, name):
    path = tmp_path / name
    GOOD.to_csv(path, index=False)
    with pytest.raises(
        LogFormatError, match=r"must end in \.parquet, \.csv, \.csv\.gz, \.csv\.bz2, \.csv\.xz"
    ):
        read_log(path)
    with pytest.raises(LogFormatError, match="must end in"):
        write_log(GOOD, path)


def test_a_parquet_named_file_that_is_a_gzip_says_what_its_ending_claims(tmp_path):
    path = tmp_path / "log.parquet"
    GOOD.to_csv(path, index=False, compression="gzip")
    with pytest.raises(LogFormatError, match="not a readable Parquet table .*ending says"):
        read_log(path)


def test_an_empty_file_name_is_refused(tmp_path):
    with pytest.raises(LogFormatError, match="empty file name"):
        read_log("")


def test_parquet_bytes_round_trips_a_simulated_log_and_skips_dictionaries_per_trial(paper_world):
    """Every column comes back as it was (categoricals included); the columns with a value per
    trial are written plainly, the others (but the boolean) dictionary-encoded."""
    import io

    import pyarrow.parquet as pq

    from engage.runs.logs import PER_TRIAL_COLUMNS, parquet_bytes
    from engage.runs.simulation import SimulationConfig, simulate
    from engage.strategies import make_strategy

    log = simulate(paper_world, make_strategy("paper-mixed"), SimulationConfig(n_days=2, seed=3))
    data = parquet_bytes(log)
    pd.testing.assert_frame_equal(pd.read_parquet(io.BytesIO(data)), log)
    meta = pq.ParquetFile(io.BytesIO(data)).metadata
    group = meta.row_group(0)
    encodings = {
        meta.schema.column(i).name: group.column(i).encodings for i in range(group.num_columns)
    }
    assert set(PER_TRIAL_COLUMNS) <= set(encodings)
    for name, used in encodings.items():
        if log[name].dtype != bool:  # Parquet has no dictionaries of booleans
            assert ("RLE_DICTIONARY" in used) == (name not in PER_TRIAL_COLUMNS), (name, used)
