"""Studies under faults: SIGINT/SIGTERM, a full disk, read-only folders, a lost Dask worker.

Each test asserts the outcome -- the exit status and message, the files left untouched and valid,
and results identical to an undisturbed run -- not only that nothing raised.
"""

import json
import os
import resource
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import psutil
import pytest

from engage.runs.manifest import read_manifest
from engage.runs.study import StudyConfig, load_study, run_study, verify_study
from engage.system.errors import StorageError, StudyInterruptedError

# paper-mixed units of one replicate: each takes long enough (~0.5 s) for a signal sent after the
# first to land mid-study
SLOW = StudyConfig(strategies=("paper-mixed",), n_replicates=8, n_days=2, block_size=1)
SLOW_ARGS = ["--strategy", "paper-mixed", "--replicates", "8", "--days", "2", "--block-size", "1"]
QUICK = StudyConfig(strategies=("random",), n_replicates=2, n_days=2, block_size=1)
ENV = os.environ | {"PYTHONWARNINGS": "ignore", "PYTHONDONTWRITEBYTECODE": "1"}


def _study_command(out, *args):
    return [sys.executable, "-m", "engage.cli.main", "study", *args, "--quiet", "--out", str(out)]


def _snapshot(folder):
    """Every file under ``folder`` with its bytes (what "untouched" means)."""
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _wait_for_units(folder, count, timeout=120):
    deadline = time.time() + timeout
    while time.time() < deadline:
        manifest = folder / "manifest.json"
        try:
            if manifest.exists() and len(json.loads(manifest.read_text())["units"]) >= count:
                return
        except (json.JSONDecodeError, KeyError):
            pass
        time.sleep(0.05)
    raise AssertionError(f"{folder}: fewer than {count} units after {timeout} s")


def _ignores_sigint(pid: int) -> bool:
    """Whether process ``pid`` ignores SIGINT (the ``SigIgn`` mask of ``/proc/PID/status``)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return True  # gone: nothing left to signal
    mask = next(line.split()[1] for line in status.splitlines() if line.startswith("SigIgn:"))
    return bool(int(mask, 16) & (1 << (signal.SIGINT - 1)))


def _start_slow_study_on_two_workers(folder):
    """``engage study`` of :data:`SLOW` in its own process group, once its first unit is done.

    Returns the process (stderr piped, warnings shown: a clean stop writes one line) and its
    worker processes.
    """
    process = subprocess.Popen(
        _study_command(folder, *SLOW_ARGS, "--workers", "2"),
        env=os.environ | {"PYTHONDONTWRITEBYTECODE": "1"},
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    _wait_for_units(folder, 1)
    workers = psutil.Process(process.pid).children(recursive=True)
    assert workers, "the study should run in worker processes"
    return process, workers


@pytest.fixture(scope="module")
def slow_clean(tmp_path_factory):
    folder = tmp_path_factory.mktemp("slow") / "clean"
    run_study(SLOW, folder, workers=1, progress=False)
    return load_study(folder)


def test_sigterm_in_process_keeps_finished_units_and_raises(tmp_path, slow_clean):
    folder = tmp_path / "s"

    def terminate_after_the_first_unit():
        _wait_for_units(folder, 1)
        os.kill(os.getpid(), signal.SIGTERM)

    thread = threading.Thread(target=terminate_after_the_first_unit, daemon=True)
    thread.start()
    with pytest.raises(StudyInterruptedError, match=r"interrupted by SIGTERM: \d of 8 units done"):
        run_study(SLOW, folder, workers=1, progress=False)
    thread.join()
    report = verify_study(folder)
    assert report.ok and not report.temporaries
    assert 1 <= len(report.good) < 8
    assert read_manifest(folder).complete is False
    result = run_study(SLOW, folder, workers=1, progress=False)
    assert result.units_skipped == len(report.good)
    pd.testing.assert_frame_equal(load_study(folder), slow_clean)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("signal_number", "status", "to_group"),
    [(signal.SIGINT, 130, True), (signal.SIGTERM, 143, False)],
    ids=["SIGINT-to-the-group (Ctrl-C)", "SIGTERM-to-the-parent (kill)"],
)
def test_a_signal_stops_the_workers_keeps_the_units_and_exits_128_plus_n(
    tmp_path, slow_clean, signal_number, status, to_group
):
    folder = tmp_path / "s"
    process, workers = _start_slow_study_on_two_workers(folder)
    if to_group:
        os.killpg(process.pid, signal_number)
    else:
        process.send_signal(signal_number)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == status, stderr
    name = signal.Signals(signal_number).name
    assert stderr.count("\n") == 1, stderr  # no traceback, no warning from the killed workers
    line = stderr.strip()
    assert line.startswith(f"engage: interrupted by {name}: ")
    assert "units done and kept in" in line and "to resume" in line
    gone, alive = psutil.wait_procs(workers, timeout=10)
    assert not alive, f"worker processes left running: {alive}"
    report = verify_study(folder)
    assert report.ok and not report.temporaries, report.lines()
    assert 1 <= len(report.good) < 8
    result = run_study(SLOW, folder, progress=False)  # resumes what the command line started
    assert result.units_skipped == len(report.good)
    pd.testing.assert_frame_equal(load_study(folder), slow_clean)


@pytest.mark.slow
def test_workers_ignore_sigint_the_parent_alone_answers_it(tmp_path, slow_clean):
    """A SIGINT that reaches only the workers (between tasks or inside one) changes nothing.

    Ctrl-C reaches the whole group; were a worker to answer it, it could print a traceback of its
    own (seen once, when the signal caught a worker between two tasks).
    """
    folder = tmp_path / "s"
    process, workers = _start_slow_study_on_two_workers(folder)
    # A worker still starting (importing torch) has not run the initializer yet; Ctrl-C then
    # reaches the parent too, which stops everything. Here only workers past it are signalled.
    deadline = time.time() + 60
    while not all(_ignores_sigint(w.pid) for w in workers) and time.time() < deadline:
        time.sleep(0.05)
        workers = psutil.Process(process.pid).children(recursive=True)
    assert all(_ignores_sigint(w.pid) for w in workers), "every worker should ignore SIGINT"
    for _ in range(5):
        for worker in workers:
            try:
                worker.send_signal(signal.SIGINT)
            except psutil.NoSuchProcess:
                pass
        time.sleep(0.1)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 0, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    pd.testing.assert_frame_equal(load_study(folder), slow_clean)


@pytest.fixture
def quick(tmp_path):
    """A finished 2-unit study to extend."""
    folder = tmp_path / "quick"
    run_study(QUICK, folder, progress=False)
    return folder


def _limited(limit_bytes):
    def set_limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return set_limit


@pytest.mark.parametrize("workers", ["1", "2"])
def test_a_full_disk_fails_in_one_line_naming_the_unit_and_keeps_what_was_written(quick, workers):
    """RLIMIT_FSIZE below a unit's size (above the manifest's): writing the unit gets EFBIG."""
    before = _snapshot(quick)
    unit_bytes = min(len(b) for p, b in before.items() if p.suffix == ".parquet")
    manifest_bytes = len(before[next(p for p in before if p.name == "manifest.json")])
    limit = (unit_bytes + manifest_bytes) // 2
    assert manifest_bytes + 1000 < limit < unit_bytes
    args = ["--strategy", "random", "--replicates", "4", "--days", "2", "--block-size", "1"]
    done = subprocess.run(
        _study_command(quick, *args, "--workers", workers),
        env=ENV,
        capture_output=True,
        text=True,
        preexec_fn=_limited(limit),
    )
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1
    assert done.stderr.startswith(f"engage: error: {quick}/trials/random/replicates-0000")
    assert done.stderr.strip().endswith(".parquet: cannot write: File too large (EFBIG)")
    after = _snapshot(quick)
    assert {p: after[p] for p in before if p.suffix == ".parquet"} == {
        p: b for p, b in before.items() if p.suffix == ".parquet"
    }
    assert set(after) == set(before)  # no partial file, no new unit
    report = verify_study(quick)
    assert report.ok and len(report.good) == 2 and not report.temporaries


def test_a_manifest_that_cannot_be_rewritten_stays_as_it_was(quick):
    before = _snapshot(quick)
    done = subprocess.run(
        _study_command(quick, "--strategy", "random", "--replicates", "4", "--days", "2"),
        env=ENV,
        capture_output=True,
        text=True,
        preexec_fn=_limited(500),  # below the manifest's size
    )
    assert done.returncode == 2
    assert done.stderr.strip() == (
        f"engage: error: {quick}/manifest.json: cannot write: File too large (EFBIG)"
    )
    assert _snapshot(quick) == before


@pytest.mark.parametrize(
    ("protect", "what"),
    [
        (lambda folder: folder.chmod(0o555), "folder"),
        (lambda folder: (folder / "manifest.json").chmod(0o444), "study's manifest"),
        (lambda folder: (folder / "trials").chmod(0o555), "study's trials folder"),
    ],
    ids=["folder", "manifest", "trials"],
)
def test_a_read_only_study_is_refused_before_any_work_and_left_as_it_is(quick, protect, what):
    before = _snapshot(quick)
    protect(quick)
    extended = StudyConfig(strategies=("random",), n_replicates=4, n_days=2, block_size=1)
    try:
        with pytest.raises(StorageError, match=rf"the {what} is read-only \(mode 0(555|444)\)"):
            run_study(extended, quick, progress=False)
        assert _snapshot(quick) == before
        pd.testing.assert_frame_equal(load_study(quick), load_study(quick))  # still readable
        assert verify_study(quick).ok
    finally:
        for path in (quick, quick / "trials", quick / "manifest.json"):
            path.chmod(0o755 if path.is_dir() else 0o644)


def test_a_new_study_under_a_read_only_folder_is_refused(tmp_path):
    parent = tmp_path / "ro"
    parent.mkdir()
    parent.chmod(0o555)
    try:
        with pytest.raises(StorageError, match=r"ro: the folder is read-only \(mode 0555\)"):
            run_study(QUICK, parent / "new" / "study", progress=False)
        assert not (parent / "new").exists()
    finally:
        parent.chmod(0o755)


@pytest.mark.slow
def test_a_lost_dask_worker_leaves_the_results_identical(tmp_path, slow_clean):
    """SIGKILL one worker process of a LocalCluster mid-study: its units are rerun elsewhere."""
    from dask.distributed import Client, LocalCluster

    folder = tmp_path / "dask"
    killed = {}
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        with Client(cluster) as client:
            pids = list(client.run(os.getpid).values())

        def kill_one_worker():
            _wait_for_units(folder, 1)
            killed["units_done"] = len(json.loads((folder / "manifest.json").read_text())["units"])
            os.kill(pids[0], signal.SIGKILL)
            killed["pid"] = pids[0]

        thread = threading.Thread(target=kill_one_worker, daemon=True)
        thread.start()
        result = run_study(SLOW, folder, scheduler=cluster.scheduler_address, progress=False)
        thread.join()
    assert killed["units_done"] < 8, "the worker should be killed mid-study"
    assert not psutil.pid_exists(killed["pid"]) or psutil.Process(killed["pid"]).status() in (
        psutil.STATUS_ZOMBIE,
        psutil.STATUS_DEAD,
    )
    assert result.units_run == 8
    report = verify_study(folder)
    assert report.ok and not report.temporaries and len(report.good) == 8
    pd.testing.assert_frame_equal(load_study(folder), slow_clean)


def test_the_joblib_cancellation_warning_the_study_silences_is_joblibs_own_text():
    """The filter of run_study matches the message joblib emits when an interrupt leaves its
    generator with tasks running (a timing-dependent warning the signal tests met once)."""
    import inspect
    import re

    import joblib.parallel

    from engage.runs.study import _JOBLIB_CANCELLED

    source = re.sub(r'"\s*\n\s*f?"', "", inspect.getsource(joblib.parallel))  # join literals
    assert "tasks which were still being processed by the workers have been cancelled" in source
    assert re.match(_JOBLIB_CANCELLED, "4 tasks which were still being processed by the workers "
                    "have been cancelled. You could benefit from ...")  # fmt: skip


def test_an_interrupted_study_removes_a_unit_file_no_one_recorded(quick):
    """A worker may rename its finished file into place between the interrupt and its end: the
    parent never recorded it, so the interrupt path removes it and keeps the recorded units."""
    from engage.runs.study import _remove_unrecorded

    recorded = sorted(p for p in (quick / "trials").rglob("*.parquet"))
    stray = recorded[0].with_name("replicates-00090-00091.parquet")
    stray.write_bytes(recorded[0].read_bytes())
    _remove_unrecorded(quick, read_manifest(quick))
    assert not stray.exists()
    assert sorted((quick / "trials").rglob("*.parquet")) == recorded
    assert verify_study(quick).ok
