"""``make report``: execute every notebook with papermill, then write the front page.

``make report`` calls ``python -m engage.report all``: every ``notebooks/*.ipynb`` is executed by
papermill (each in its own process, ``--jobs`` side by side, the notebooks of each
:data:`SEQUENTIAL_GROUPS` entry in order) into ``reports/notebooks/`` (with ``smoke`` passed as
a parameter), exported to HTML in ``reports/html/``, timed, and then
:func:`engage.report.index.build_index` writes ``reports/index.md`` from what the notebooks saved
(:mod:`engage.report.tables`, :func:`engage.plots.save_figure`).

If a notebook fails, the command exits non-zero naming it (the partially executed notebook is
kept in ``reports/notebooks/`` for inspection).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from engage.report.index import RUNS_DIR, build_index
from engage.system.clock import utc_timestamp
from engage.system.files import atomic_write
from engage.system.paths import project_root, reports_dir

__all__ = ["SEQUENTIAL_GROUPS", "execute_notebook", "main"]

#: Notebooks that must run one after the other (04 and 05 extend the study folder 03 writes, and
#: 05 reuses 03's paper-preset robots); all other notebooks are independent and may run side by
#: side (``--jobs``).
SEQUENTIAL_GROUPS: tuple[tuple[str, ...], ...] = (
    ("03-study", "04-strategies", "05-hyperparameters"),
)


def execute_notebook(notebook: Path, smoke: bool = False) -> float:
    """Execute one notebook with papermill into ``reports/notebooks`` and export it to HTML.

    Args:
        notebook: Path of a notebook under ``notebooks/``.
        smoke: Passed as the notebook's ``smoke`` parameter (tiny loops).

    Returns:
        Wall time of the execution in seconds.

    Raises:
        RuntimeError: The notebook failed; the message names it.
    """
    import nbformat
    import papermill
    from nbconvert import HTMLExporter

    out_dir = reports_dir() / "notebooks"
    html_dir = reports_dir() / "html"
    out_dir.mkdir(parents=True, exist_ok=True)
    html_dir.mkdir(parents=True, exist_ok=True)
    output = out_dir / notebook.name
    start = time.perf_counter()
    try:
        papermill.execute_notebook(
            str(notebook),
            str(output),
            parameters={"smoke": bool(smoke)},
            cwd=str(notebook.parent),
            kernel_name="python3",
            progress_bar=False,
        )
    except Exception as err:
        raise RuntimeError(f"notebook {notebook.name} failed: {type(err).__name__}: {err}") from err
    elapsed = time.perf_counter() - start
    body, _ = HTMLExporter().from_notebook_node(nbformat.read(output, as_version=4))
    atomic_write(html_dir / f"{notebook.stem}.html", body.encode("utf-8"))
    runs_dir = reports_dir() / RUNS_DIR
    runs_dir.mkdir(exist_ok=True)
    record = {
        "seconds": round(elapsed, 1),
        "smoke": bool(smoke),
        "finished": utc_timestamp(),
    }
    atomic_write(runs_dir / f"{notebook.stem}.json", json.dumps(record, indent=2).encode())
    return elapsed


def _groups(notebooks: list[Path]) -> list[list[Path]]:
    """Notebooks grouped into lanes: each :data:`SEQUENTIAL_GROUPS` entry is one lane."""
    by_stem = {nb.stem: nb for nb in notebooks}
    lanes: list[list[Path]] = []
    grouped: set[str] = set()
    for group in SEQUENTIAL_GROUPS:
        lane = [by_stem[s] for s in group if s in by_stem]
        if lane:
            lanes.append(lane)
            grouped.update(nb.stem for nb in lane)
    lanes += [[nb] for nb in notebooks if nb.stem not in grouped]
    return lanes


def _run_lane(lane: list[Path], smoke: bool) -> list[str]:
    """Execute a lane's notebooks in order, each in its own process; return the failures."""
    failed = []
    for nb in lane:
        print(f"[report] executing {nb.name} (smoke={smoke})", flush=True)
        command = [
            sys.executable,
            "-m",
            "engage.report",
            "run",
            str(nb),
            "--smoke",
            str(int(smoke)),
        ]
        done = subprocess.run(command, capture_output=True, text=True)
        if done.returncode != 0:
            print(f"[report] FAILED: {nb.name}\n{done.stderr[-3000:]}", file=sys.stderr, flush=True)
            failed.append(nb.name)
        else:
            finished = [line for line in done.stdout.splitlines() if line.startswith("[report]")]
            print(finished[0] if finished else f"[report] {nb.name} done", flush=True)
    return failed


def _run_groups(lanes: list[list[Path]], smoke: bool, jobs: int) -> list[str]:
    from concurrent.futures import ThreadPoolExecutor

    # longest lanes first, so the short notebooks fill in beside them
    lanes = sorted(lanes, key=len, reverse=True)
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        results = list(pool.map(lambda lane: _run_lane(lane, smoke), lanes))
    return [name for failed in results for name in failed]


def _notebooks() -> list[Path]:
    return sorted((project_root() / "notebooks").glob("*.ipynb"))


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m engage.report {all | run NOTEBOOK | index} [--smoke 0|1]``."""
    parser = argparse.ArgumentParser(prog="python -m engage.report")
    parser.add_argument("action", choices=["all", "run", "index"])
    parser.add_argument("notebook", nargs="?", help="with 'run': the notebook to execute")
    parser.add_argument("--smoke", type=int, choices=[0, 1], default=0)
    parser.add_argument("--jobs", type=int, default=2, help="notebooks executed side by side")
    args = parser.parse_args(argv)
    smoke = bool(args.smoke)
    if args.action == "run" and not args.notebook:
        parser.error("'run' needs a notebook path")
    failed: list[str] = []
    if args.action == "run":
        notebook = Path(args.notebook)
        try:
            seconds = execute_notebook(notebook, smoke=smoke)
            print(f"[report] {notebook.name}: {seconds:.1f} s", flush=True)
        except RuntimeError as err:
            print(f"[report] FAILED: {err}", file=sys.stderr, flush=True)
            failed.append(notebook.name)
    if args.action == "all":
        for stale in [
            *(reports_dir() / RUNS_DIR).glob("*.json"),
            *(reports_dir() / "tables").glob("comparison-*.csv"),
        ]:
            stale.unlink()
        start = time.perf_counter()
        failed = _run_groups(_groups(_notebooks()), smoke, max(1, args.jobs))
        print(f"[report] notebooks done in {time.perf_counter() - start:.1f} s", flush=True)
    index = build_index(smoke=smoke)
    print(f"[report] wrote {index}")
    if failed:
        print(f"[report] failed notebooks: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
