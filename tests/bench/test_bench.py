from pathlib import Path

import pytest

from engage.bench.update_paths import bench_update_paths, format_table


def test_bench_measures_every_path_with_ratios():
    rows = bench_update_paths(sizes=(30,), repeats=1)
    paths = {r.path for r in rows}
    assert {
        "GPyTorch rebuild",
        "BoTorch condition_on_observations",
        "exact incremental (engage)",
        "fast HSGP, 1 replicate (engage)",
        "fast HSGP, paper basis M = 48, per replicate of 300",
        "fast HSGP, fitted basis M = 91, per replicate of 300",
    } <= paths
    assert all(r.seconds > 0 for r in rows)
    table = format_table(rows)
    assert table.count("\n") == len(paths) + 1 and "×" in table


def test_bench_study_times_a_whole_study_with_trials_and_memory():
    from engage.bench.studies import bench_study, format_study_table

    row = bench_study("paper-mixed:preset=paper", n_replicates=2, n_days=1, workers=1)
    assert row.trials > 100 and row.seconds > 0
    assert row.trials_per_second == row.trials / row.seconds
    assert 50e6 < row.peak_memory_bytes < 4e9, "a Python process with torch loaded: 50 MB to 4 GB"
    table = format_study_table([row])
    assert "| paper-mixed:preset=paper | 2 × 1 |" in table


def test_bench_study_reports_a_failed_study():
    import pytest

    from engage.bench.studies import bench_study

    with pytest.raises(RuntimeError, match="unknown strategy"):
        bench_study("no-such-strategy", n_replicates=1, n_days=1, workers=1)


def test_cli_bench_prints_both_tables(capsys):
    from engage.cli.main import main

    code = main(["bench", "--sizes", "20", "--repeats", "1", "--study", "random",
                 "--study-replicates", "2", "--study-days", "1", "--workers", "1"])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0
    assert "GPyTorch rebuild" in out and "| random | 2 × 1 |" in out and "trials/s" in out


def test_cli_bench_times_a_label(monkeypatch, capsys):
    """``--study`` takes the label grammar; the label reaches engage study unchanged."""
    import engage.bench.suite as bench
    from engage.cli.main import main

    timed = []
    monkeypatch.setattr(bench, "bench_update_paths", lambda sizes, repeats: [])
    monkeypatch.setattr(bench, "format_table", lambda rows: "")

    def fake(label, n_replicates, n_days, workers, code=None):
        timed.append(label)
        return bench.StudyBench(label, n_replicates, n_days, 1, 1.0, 10, 1)

    monkeypatch.setattr(bench, "bench_study", fake)
    assert main(["bench", "--study", "paper-mixed:preset=fitted,engine=exact"]) == 0
    assert timed == ["paper-mixed:preset=fitted,engine=exact"]
    assert main(["bench"]) == 0
    assert timed[1:] == list(bench.DEFAULT_STUDIES)
    assert timed[1:3] == ["paper-mixed:preset=paper", "paper-mixed:preset=fitted"]
    assert "| paper-mixed:preset=fitted |" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("study", "message"),
    [
        ("ucb@fitted", "--study 'ucb@fitted': STRATEGY@PRESET is no longer accepted; write the "
         "strategy label 'ucb:preset=fitted'"),
        ("ucb:engine=exact@paper", "write the strategy label 'ucb:engine=exact,preset=paper'"),
        ("ucb:preset=nonsense", "--study: strategy 'ucb:preset=nonsense': unknown preset "
         "'nonsense'; valid presets: paper, fitted"),
        ("nope", "--study: strategy 'nope': unknown strategy 'nope'"),
    ],
)  # fmt: skip
def test_cli_bench_rejects_a_bad_study(capsys, study, message):
    from engage.cli.main import main

    assert main(["bench", "--no-studies", "--study", study]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


def test_checkout_engage_extracts_the_package_of_a_revision(tmp_path):
    from engage.bench.studies import checkout_engage

    if not (Path(__file__).resolve().parents[2] / ".git").exists():
        pytest.skip("not a git checkout")
    out = checkout_engage("HEAD", tmp_path)
    assert out == tmp_path
    assert (tmp_path / "engage" / "__init__.py").is_file()
    assert (
        tmp_path / "engage" / "world" / "scenarios" / "paper.toml"
    ).is_file()  # package data too
    assert not (tmp_path / "tests").exists()


def test_checkout_engage_refuses_an_unknown_revision(tmp_path):
    from engage.bench.studies import checkout_engage
    from engage.system.errors import ConfigError

    with pytest.raises(ConfigError, match=r"--against 'no-such-rev': not a revision"):
        checkout_engage("no-such-rev", tmp_path)
    assert not any(tmp_path.iterdir())


def test_comparison_table_gives_both_versions_and_the_ratio():
    from engage.bench.studies import StudyBench, format_comparison_table

    old = StudyBench("paper-mixed:preset=paper", 300, 60, 2, 100.0, 1_000_000, 1_700_000_000, 0.4)
    new = StudyBench("paper-mixed:preset=paper", 300, 60, 2, 62.5, 1_000_000, 1_200_000_000, 0.41)
    table = format_comparison_table([(old, new)], "abc123")
    header, _, row = table.splitlines()
    assert "wall s (abc123)" in header and "wall s (this)" in header
    assert "| 100.0 | 62.5 | 0.62× | 10000 | 16000 | 1.70 | 1.20 | 0.4000 | 0.4100 |" in row


def test_cli_bench_against_needs_studies(capsys):
    from engage.cli.main import main

    assert main(["bench", "--no-studies", "--against", "HEAD"]) == 2
    assert "--against compares whole studies" in capsys.readouterr().err


def test_bench_against_runs_each_study_on_both_versions(monkeypatch, capsys, tmp_path):
    import engage.bench.suite as bench

    calls = []

    def fake_study(label, n_replicates, n_days, workers, code=None):
        calls.append((label, code))
        seconds = 10.0 if code is not None else 5.0
        return bench.StudyBench(label, n_replicates, n_days, 1, seconds, 100, 10**8, 0.5)

    monkeypatch.setattr(bench, "bench_study", fake_study)
    monkeypatch.setattr(bench, "checkout_engage", lambda ref, into: Path(into))
    assert bench.main(sizes=[], studies=["random", "oracle"], against="rev0") == 0
    assert [label for label, _ in calls] == ["random", "random", "oracle", "oracle"]
    assert [code is None for _, code in calls] == [False, True, False, True]
    out = capsys.readouterr().out
    assert "## This code against rev0" in out and out.count("| 0.50× |") == 2
    calls.clear()
    assert bench.main(sizes=[], studies=["random"], against="rev0", rounds=3) == 0
    assert [code is None for _, code in calls] == [False, True, True, False, False, True]
    assert "(median of 3)" in capsys.readouterr().out


def test_median_run_is_the_run_of_median_wall_time():
    from engage.bench.studies import StudyBench, median_run

    runs = [StudyBench("random", 1, 1, 1, s, 10, 1) for s in (9.0, 3.0, 5.0)]
    assert median_run(runs).seconds == 5.0
    assert median_run(runs[:2]).seconds == 9.0


def test_bench_study_runs_the_engage_it_is_given(tmp_path):
    """``code=`` puts that folder's ``engage`` first: here a stand-in that fails on purpose."""
    from engage.bench.studies import bench_study

    fake = tmp_path / "engage"
    fake.mkdir()
    (fake / "__init__.py").write_text("")
    (fake / "cli.py").write_text(
        "import sys\n\ndef main(argv):\n    print('the stand-in ran', file=sys.stderr)\n"
        "    return 3\n\nif __name__ == '__main__':\n    sys.exit(main(sys.argv[1:]))\n"
    )
    with pytest.raises(RuntimeError, match="the stand-in ran"):
        bench_study("random", n_replicates=1, n_days=1, workers=1, code=tmp_path)


def test_cli_bench_plot_writes_the_figure_of_both_revisions(monkeypatch, capsys, tmp_path):
    import engage.bench.suite as bench
    from engage.cli.main import main

    def fake_study(label, n_replicates, n_days, workers, code=None):
        seconds = 10.0 if code is not None else 6.0
        return bench.StudyBench(label, n_replicates, n_days, 2, seconds, 100, 10**9, 0.5)

    monkeypatch.setattr(bench, "bench_study", fake_study)
    monkeypatch.setattr(bench, "checkout_engage", lambda ref, into: Path(into))
    path = tmp_path / "studies.png"
    argv = ["bench", "--no-paths", "--study", "random", "--against", "rev0", "--plot", str(path)]
    assert main(argv) == 0
    assert f"figure: {path}" in capsys.readouterr().out
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["studies.png"]  # no temporary left


@pytest.mark.parametrize(
    ("plot", "extra", "message"),
    [
        ("{tmp}/studies.txt", [], "the suffix '.txt' is not one engage writes; valid: .png, "
         ".svg, .pdf"),
        ("{tmp}/studies", [], "the suffix '(none)'"),
        ("{tmp}/missing/studies.png", [], "the folder '{tmp}/missing' does not exist"),
        ("{tmp}/studies.png", ["--no-studies"], "--plot draws the whole studies"),
        ("{tmp}/folder.png", [], "is a folder"),
    ],
)  # fmt: skip
def test_cli_bench_refuses_a_bad_plot_path_before_timing(
    monkeypatch, capsys, tmp_path, plot, extra, message
):
    import engage.bench.suite as bench
    from engage.cli.main import main

    (tmp_path / "folder.png").mkdir()
    monkeypatch.setattr(bench, "main", lambda *a, **k: pytest.fail("nothing should be timed"))
    plot = plot.format(tmp=tmp_path)
    assert main(["bench", "--no-paths", "--plot", plot, *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message.format(tmp=tmp_path) in err
    assert [p.name for p in tmp_path.iterdir()] == ["folder.png"]  # nothing written


def test_cli_bench_refuses_a_read_only_plot_folder(monkeypatch, capsys, tmp_path):
    import engage.bench.suite as bench
    from engage.cli.main import main

    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    monkeypatch.setattr(bench, "main", lambda *a, **k: pytest.fail("nothing should be timed"))
    try:
        assert main(["bench", "--no-paths", "--plot", str(folder / "s.png")]) == 2
    finally:
        folder.chmod(0o755)
    assert "read-only" in capsys.readouterr().err and not any(folder.iterdir())
