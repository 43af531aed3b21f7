import json

import numpy as np
import pandas as pd
import pytest
from engage_cli import run_cli

from engage.cli.main import main
from engage.runs.logs import write_log
from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies import RandomStrategy


@pytest.fixture(scope="module")
def log_path(tmp_path_factory, paper_world):
    path = tmp_path_factory.mktemp("logs") / "log.parquet"
    write_log(
        simulate(paper_world, RandomStrategy(), SimulationConfig(n_days=4, n_replicates=2)), path
    )
    return path


@pytest.mark.parametrize(
    ("preset", "engine"), [("paper", "exact"), ("paper", "fast"), ("fitted", "exact")]
)
def test_predict_json(log_path, capsys, preset, engine):
    code = main(
        [
            "predict",
            "--log",
            str(log_path),
            "--position",
            "2",
            "--time",
            "6",
            "--preset",
            preset,
            "--engine",
            engine,
            "--json",
        ]
    )
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert len(result["distance_m"]) == len(result["mean"]) == len(result["std"]) == 51
    assert result["distance_m"][0] == 0.0 and result["distance_m"][-1] == 5.0
    assert all(s > 0 for s in result["std"])
    assert set(result["hyperparameters"]) == {
        "time_lengthscale_h",
        "distance_lengthscale_m",
        "time_outputscale",
        "distance_outputscale",
        "noise_variance",
        "mean_constant",
    }
    if preset == "paper":
        assert result["hyperparameters"]["noise_variance"] == 2.0


def test_predict_paper_exact_and_fast_agree(log_path, capsys):
    out = {}
    for engine in ("exact", "fast"):
        main(
            [
                "predict",
                "--log",
                str(log_path),
                "--position",
                "1",
                "--time",
                "2.5",
                "--preset",
                "paper",
                "--engine",
                engine,
                "--json",
            ]
        )
        out[engine] = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(out["exact"]["mean"], out["fast"]["mean"], atol=1e-4)
    np.testing.assert_allclose(out["exact"]["std"], out["fast"]["std"], atol=1e-4)


def bad_log(tmp_path, column, value, suffix=".csv"):
    log = pd.DataFrame(
        {
            "time_h": [1.0, 2.0, 3.0],
            "position": [1, 2, 1],
            "distance_m": [1.0, 2.0, 3.0],
            "success": [1, 0, 1],
        }
    )
    if column is not None:
        log[column] = log[column].astype(object)
        log.loc[2, column] = value
    path = tmp_path / f"log{suffix}"
    log.to_csv(path, index=False)
    return path


@pytest.mark.parametrize(
    ("column", "value", "match"),
    [
        ("time_h", "nan", "row 2, column time_h"),
        ("time_h", "inf", "row 2, column time_h"),
        ("distance_m", 7.5, "row 2, column distance_m"),
        ("position", 9, "row 2, column position"),
        ("success", 2, "row 2, column success"),
    ],
)
def test_predict_bad_values(tmp_path, column, value, match):
    path = bad_log(tmp_path, column, value)
    args = ("predict", "--log", path, "--position", "1", "--time", "3", "--json")
    # one case through the console entry for real, the others in this process
    result = run_cli(*args, in_process=not (column == "time_h" and value == "nan"))
    assert result.returncode == 2 and result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0] and "Traceback" not in result.stderr


def test_predict_missing_columns(tmp_path):
    path = tmp_path / "log.csv"
    pd.DataFrame({"time_h": [1.0], "position": [1]}).to_csv(path, index=False)
    result = run_cli("predict", "--log", str(path), "--position", "1", "--time", "3")
    assert result.returncode == 2 and "missing column" in result.stderr


@pytest.mark.parametrize(
    ("name", "content"), [("e.csv", ""), ("x.parquet", "garbage"), ("none.csv", None)]
)
def test_predict_empty_missing_or_not_a_table(tmp_path, name, content):
    path = tmp_path / name
    if content is not None:
        path.write_text(content)
    result = run_cli("predict", "--log", str(path), "--position", "1", "--time", "3")
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--preset", "fancy"], "valid presets: paper, fitted"),
        (["--engine", "slow"], "valid engines: exact, fast"),
        (["--position", "4"], "valid positions are 1..3"),
        (["--time", "13"], "time domain"),
    ],
)
def test_predict_bad_options(log_path, args, match):
    base = {"--position": "1", "--time": "3"}
    for flag, value in zip(args[::2], args[1::2], strict=True):
        base[flag] = value
    flat = [x for kv in base.items() for x in kv]
    result = run_cli("predict", "--log", str(log_path), *flat)
    assert result.returncode == 2 and match in result.stderr


def _gzipped_csv(log, folder):
    log.to_csv(folder / "log.csv.gz", index=False)
    return folder / "log.csv.gz"


def _spaced_header_csv(log, folder):
    (folder / "log.csv").write_text(log.to_csv(index=False).replace(",", ", "))
    return folder / "log.csv"


@pytest.mark.parametrize(
    "write",
    [_gzipped_csv, _spaced_header_csv],
    ids=["a gzip'd CSV", "a header with spaces after the commas"],
)
def test_predict_reads_the_logs_it_used_to_refuse(log_path, tmp_path, capsys, write):
    """Issue 14: both were refused ("not a readable Parquet table", "missing column(s)")."""
    args = ["--position", "2", "--time", "5", "--engine", "fast", "--preset", "paper", "--json"]
    assert main(["predict", "--log", str(log_path), *args]) == 0
    expected = json.loads(capsys.readouterr().out)
    path = write(pd.read_parquet(log_path), tmp_path)
    assert main(["predict", "--log", str(path), *args]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["n_observations"] == expected["n_observations"] > 0
    np.testing.assert_allclose(got["mean"], expected["mean"], rtol=0, atol=1e-12)
