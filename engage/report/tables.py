"""What a notebook saves for the report: its tables, and its rows of the "paper vs engage" table.

Notebooks never type paths: :func:`save_table` writes ``reports/tables/<name>.md`` and ``.csv``,
:func:`record_comparison` a notebook's :class:`~engage.analysis.reproduction.Comparison` rows,
which :func:`engage.report.index.build_index` gathers into the front page.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from engage.analysis.reproduction import Comparison
from engage.system.files import atomic_write
from engage.system.paths import tables_dir

__all__ = ["record_comparison", "save_table"]


def save_table(frame: pd.DataFrame, name: str, floatfmt: str = ".4g") -> Path:
    """Write ``frame`` to ``reports/tables/<name>.csv`` and ``.md``; returns the Markdown path."""
    folder = tables_dir()
    atomic_write(folder / f"{name}.csv", frame.to_csv(index=False).encode("utf-8"))
    path = folder / f"{name}.md"
    atomic_write(path, (frame.to_markdown(index=False, floatfmt=floatfmt) + "\n").encode("utf-8"))
    return path


def record_comparison(notebook: str, rows: Sequence[Comparison]) -> Path:
    """Save a notebook's rows of the "paper vs engage" table for :func:`build_index`."""
    frame = pd.DataFrame([r.__dict__ for r in rows], columns=list(Comparison.__dataclass_fields__))
    path = tables_dir() / f"comparison-{notebook}.csv"
    atomic_write(path, frame.to_csv(index=False).encode("utf-8"))
    return path
