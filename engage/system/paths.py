"""Where the report's outputs go: ``reports/`` of the repository, or ``$ENGAGE_REPORTS_DIR``.

Notebooks never type paths: they call :func:`engage.plots.save_figure` and
:func:`engage.report.tables.save_table`, which write under :func:`reports_dir`.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["figures_dir", "project_root", "reports_dir", "study_dir", "tables_dir"]


def project_root() -> Path:
    """The repository root: the nearest folder above the working directory with a pyproject.toml.

    Falls back to the folder above this package (an editable install), then to the working
    directory.
    """
    for folder in [Path.cwd(), *Path.cwd().parents]:
        if (folder / "pyproject.toml").exists() and (folder / "engage").is_dir():
            return folder
    here = Path(__file__).resolve().parents[2]
    if (here / "pyproject.toml").exists():
        return here
    return Path.cwd()


def reports_dir() -> Path:
    """``$ENGAGE_REPORTS_DIR`` if set, else ``<project root>/reports``; created if missing."""
    folder = Path(os.environ.get("ENGAGE_REPORTS_DIR") or project_root() / "reports")
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def figures_dir() -> Path:
    """``reports/figures``, created if missing."""
    folder = reports_dir() / "figures"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def tables_dir() -> Path:
    """``reports/tables``, created if missing."""
    folder = reports_dir() / "tables"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def study_dir(name: str) -> Path:
    """``reports/studies/<name>``: where a notebook's study keeps its (resumable) results."""
    folder = reports_dir() / "studies" / name
    folder.mkdir(parents=True, exist_ok=True)
    return folder
