"""The report: execute the notebooks with papermill and write ``reports/index.md``.

``make report`` calls ``python -m engage.report all``: every ``notebooks/*.ipynb`` is executed by
papermill (each in its own process, ``--jobs`` side by side, the notebooks of each
:data:`SEQUENTIAL_GROUPS` entry in order) into ``reports/notebooks/`` (with ``smoke`` passed as
a parameter), exported to HTML in ``reports/html/``, timed, and then :func:`build_index` writes
``reports/index.md`` from what the notebooks saved:

- tables under ``reports/tables/`` (:func:`save_table`: Markdown and CSV);
- the "paper vs engage" rows each notebook records with :func:`record_comparison`;
- figures under ``reports/figures/`` (:func:`engage.plots.save_figure`);
- the deviations of :data:`engage.deviations.DEVIATIONS`.

If a notebook fails, the command exits non-zero naming it (the partially executed notebook is
kept in ``reports/notebooks/`` for inspection).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import pandas as pd

from engage.paths import project_root, reports_dir, tables_dir

__all__ = [
    "Comparison",
    "build_index",
    "execute_notebook",
    "record_comparison",
    "run_provenance",
    "save_table",
]

_RUNS_DIR = "runs"
#: Notebooks that must run one after the other (04 and 05 extend the study folder 03 writes, and
#: 05 reuses 03's paper-preset robots); all other notebooks are independent and may run side by
#: side (``--jobs``).
SEQUENTIAL_GROUPS: tuple[tuple[str, ...], ...] = (
    ("03-study", "04-strategies", "05-hyperparameters"),
)
#: Tables shown whole on the front page, in this order: (section title, table name).
_INDEX_TABLES: tuple[tuple[str, str], ...] = (
    ("Strategy comparison", "04-strategy-comparison"),
    ("What the paper's numbers depend on: every reading of its open choices", "09-sensitivity"),
    ("The time constants the paper's anchors allow", "09-anchor-bounds"),
    (
        "Strategies across generated worlds: cumulative regret [95% interval] (rank)",
        "09-across-worlds",
    ),
    (
        "How often each strategy wins across worlds, and its rank in the paper's world over the "
        "same run",
        "09-rank-comparison",
    ),
)
_PACKAGES = ("engage", "torch", "gpytorch", "botorch", "numpy", "scipy", "pandas", "papermill")


@dataclass(frozen=True)
class Comparison:
    """One row of the "paper vs engage" table.

    Args:
        key: Identifier (rows are ordered by the notebook that records them, then as given).
        row: What is compared, in words.
        paper: The paper's value, as text.
        engage: engage's value (with its 95% interval where there is one), as text.
        note: A verdict or explanation.
    """

    key: str
    row: str
    paper: str
    engage: str
    note: str


def save_table(frame: pd.DataFrame, name: str, floatfmt: str = ".4g") -> Path:
    """Write ``frame`` to ``reports/tables/<name>.csv`` and ``.md``; returns the Markdown path."""
    folder = tables_dir()
    frame.to_csv(folder / f"{name}.csv", index=False)
    path = folder / f"{name}.md"
    path.write_text(frame.to_markdown(index=False, floatfmt=floatfmt) + "\n")
    return path


def record_comparison(notebook: str, rows: Sequence[Comparison]) -> Path:
    """Save a notebook's rows of the "paper vs engage" table for :func:`build_index`."""
    frame = pd.DataFrame([r.__dict__ for r in rows], columns=list(Comparison.__dataclass_fields__))
    path = tables_dir() / f"comparison-{notebook}.csv"
    frame.to_csv(path, index=False)
    return path


def run_provenance() -> dict[str, str]:
    """Package versions and the git revision, for the report's "what produced it" section."""
    info = {}
    for package in _PACKAGES:
        try:
            info[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            info[package] = "not installed"
    info["python"] = sys.version.split()[0]
    info["git revision"] = _git_revision()
    return info


def _git(*args: str) -> str:
    """The stripped output of ``git *args`` in the project root (raises if git fails)."""
    done = subprocess.run(
        ["git", *args], cwd=project_root(), capture_output=True, text=True, check=True
    )
    return done.stdout.strip()


def _git_revision() -> str:
    try:
        rev = _git("rev-parse", "--short", "HEAD")
        dirty = _git("status", "--porcelain", "--untracked-files=no")
        return rev + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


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
    (html_dir / f"{notebook.stem}.html").write_text(body)
    runs_dir = reports_dir() / _RUNS_DIR
    runs_dir.mkdir(exist_ok=True)
    record = {
        "seconds": round(elapsed, 1),
        "smoke": bool(smoke),
        "finished": _dt.datetime.now().isoformat(timespec="seconds"),
    }
    (runs_dir / f"{notebook.stem}.json").write_text(json.dumps(record, indent=2))
    return elapsed


def build_index(smoke: bool = False) -> Path:
    """Write ``reports/index.md`` and ``reports/index.html`` from what the notebooks saved.

    Returns:
        The Markdown page's path.
    """
    from engage.deviations import DEVIATIONS
    from engage.report_html import write_index_html

    root = reports_dir()
    lines = ["# engage report", ""]
    lines += [
        "A reproduction of Macharet & Florencio, *Learning How to Increase the Chance of "
        "Human-Robot Engagement*, generated by `make report`"
        + (" in **smoke mode** (tiny runs: numbers are not meaningful)." if smoke else "."),
        "",
    ]
    comparisons = sorted((root / "tables").glob("comparison-*.csv"))
    lines += ["## Paper vs engage", ""]
    if comparisons:
        frame = pd.concat([pd.read_csv(p, dtype=str).fillna("") for p in comparisons])
        frame = frame[["row", "paper", "engage", "note"]]
        frame.columns = ["Row", "Paper", "engage", "Note"]
        lines += [_markdown(frame), ""]
    else:
        lines += ["(no notebook recorded a comparison)", ""]

    for title, name in _INDEX_TABLES:
        table = root / "tables" / f"{name}.md"
        if table.exists():
            lines += [f"## {title}", "", table.read_text(), ""]

    lines += ["## Deviations from the paper", ""]
    dev = pd.DataFrame(
        [(d.topic, d.paper, d.engage, d.why) for d in DEVIATIONS],
        columns=["Topic", "The paper", "engage", "Why"],
    )
    lines += [_markdown(dev), ""]

    runs = {p.stem: json.loads(p.read_text()) for p in sorted((root / _RUNS_DIR).glob("*.json"))}
    lines += [
        "## Notebooks",
        "",
        "| Notebook | Executed | HTML | Wall time (s) | Mode |",
        "|---|---|---|---|---|",
    ]
    for name, run in sorted(runs.items()):
        mode = "smoke" if run["smoke"] else "full"
        lines.append(
            f"| {name} | [ipynb](notebooks/{name}.ipynb) | [html](html/{name}.html) "
            f"| {run['seconds']} | {mode} |"
        )
    lines.append("")

    tables = sorted(p for p in (root / "tables").glob("*.md"))
    if tables:
        lines += ["## Tables", ""]
        lines += [f"- [{p.stem}](tables/{p.name}) ([csv](tables/{p.stem}.csv))" for p in tables]
        lines.append("")
    figures = sorted((root / "figures").glob("*.png"))
    if figures:
        lines += ["## Figures", ""]
        for p in figures:
            lines += [f"### {p.stem}", "", f"![{p.stem}](figures/{p.name})", ""]

    lines += ["## What produced this report", "", "| | |", "|---|---|"]
    for key, value in run_provenance().items():
        lines.append(f"| {key} | {value} |")
    lines.append(f"| generated | {_dt.datetime.now().isoformat(timespec='seconds')} |")
    lines.append(
        f"| parameters | smoke={smoke}; each notebook's parameters are in its first cells |"
    )
    lines.append("")
    path = root / "index.md"
    path.write_text("\n".join(lines))
    write_index_html(root)  # the same page, read offline in a browser
    return path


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


def _markdown(frame: pd.DataFrame) -> str:
    """A Markdown table with ``|`` inside cells escaped."""
    escaped = frame.apply(lambda col: col.astype(str).str.replace("|", r"\|", regex=False))
    return escaped.to_markdown(index=False)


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
            *(reports_dir() / _RUNS_DIR).glob("*.json"),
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
