"""Trial logs on disk: writing atomically, reading with validation.

A trial log is a table with one row per approach (see :data:`engage.simulation.LOG_COLUMNS`),
stored as Parquet (preferred) or CSV. A real robot's log needs only the columns a learner uses --
:data:`REQUIRED_COLUMNS` -- so it can be inspected with the same tools as a simulated one.

:func:`write_log` writes to a temporary file beside the target and renames it, so an interrupted
write never leaves a half-written log. :func:`read_log` raises
:class:`~engage.errors.LogFormatError` naming the first offending row and column.

Example:
    >>> import pandas as pd, tempfile, pathlib
    >>> log = pd.DataFrame(
    ...     {"time_h": [1.0], "position": [1], "distance_m": [2.0], "success": [True]}
    ... )
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "log.csv"
    >>> write_log(log, path)
    >>> read_log(path)["position"].tolist()
    [1]
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from engage.errors import LogFormatError

__all__ = ["REQUIRED_COLUMNS", "read_log", "validate_log", "write_log"]

#: Columns every trial log must have: what a learner needs.
REQUIRED_COLUMNS = ("time_h", "position", "distance_m", "success")


def write_log(log: pd.DataFrame, path: str | Path) -> None:
    """Write ``log`` to ``path`` (``.parquet`` or ``.csv``) atomically: temp file, then rename."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        if path.suffix == ".csv":
            log.to_csv(tmp, index=False)
        else:
            log.to_parquet(tmp, index=False)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_log(
    path: str | Path,
    n_positions: int | None = None,
    time_bounds_h: tuple[float, float] | None = None,
    distance_bounds_m: tuple[float, float] | None = None,
) -> pd.DataFrame:
    """Read and validate a trial log.

    Args:
        path: A ``.parquet`` or ``.csv`` file.
        n_positions: If given, positions must be integers in ``1..n_positions``.
        time_bounds_h: If given, every ``time_h`` must lie in it.
        distance_bounds_m: If given, every ``distance_m`` must lie in it.

    Returns:
        The log, with ``position`` as int and ``success`` as bool.

    Raises:
        LogFormatError: Missing, empty or non-table file, missing columns, or a bad value.
    """
    path = Path(path)
    if not path.exists():
        raise LogFormatError(f"{path}: no such file")
    if not path.is_file() or path.stat().st_size == 0:
        raise LogFormatError(f"{path}: empty or not a file")
    try:
        if path.suffix == ".csv":
            log = pd.read_csv(path)
        else:
            log = pd.read_parquet(path)
    except Exception as err:  # pyarrow and pandas raise many types for non-table files
        kind = "CSV" if path.suffix == ".csv" else "Parquet"
        raise LogFormatError(
            f"{path}: not a readable {kind} table ({type(err).__name__})"
        ) from None
    return validate_log(log, str(path), n_positions, time_bounds_h, distance_bounds_m)


def validate_log(
    log: pd.DataFrame,
    label: str = "log",
    n_positions: int | None = None,
    time_bounds_h: tuple[float, float] | None = None,
    distance_bounds_m: tuple[float, float] | None = None,
) -> pd.DataFrame:
    """Check a trial log's columns and values; see :func:`read_log`."""
    if len(log) == 0:
        raise LogFormatError(f"{label}: the log has no rows")
    missing = [c for c in REQUIRED_COLUMNS if c not in log.columns]
    if missing:
        raise LogFormatError(
            f"{label}: missing column(s) {missing}; a trial log needs {list(REQUIRED_COLUMNS)}"
        )
    out = log.copy()
    for column, bounds in (("time_h", time_bounds_h), ("distance_m", distance_bounds_m)):
        values = pd.to_numeric(out[column], errors="coerce").to_numpy(dtype=float)
        bad = ~np.isfinite(values)
        if bounds is not None:
            bad |= (values < bounds[0]) | (values > bounds[1])
        if bad.any():
            row = int(np.argmax(bad))
            valid = f"a finite number in {list(bounds)}" if bounds else "a finite number"
            raise LogFormatError(
                f"{label}: row {row}, column {column} = {_show(log[column].iloc[row])}: {valid}"
            )
        out[column] = values
    positions = pd.to_numeric(out["position"], errors="coerce").to_numpy(dtype=float)
    bad = ~np.isfinite(positions) | (positions != np.round(positions))
    if n_positions is not None:
        bad |= (positions < 1) | (positions > n_positions)
    if bad.any():
        row = int(np.argmax(bad))
        valid = f"an integer in 1..{n_positions}" if n_positions else "an integer"
        raise LogFormatError(
            f"{label}: row {row}, column position = {_show(log['position'].iloc[row])}: {valid}"
        )
    out["position"] = positions.astype(np.int64)
    success = out["success"]
    if success.dtype != bool:
        mapped = success.map(_as_outcome)
        bad = mapped.isna().to_numpy()
        if bad.any():
            row = int(np.argmax(bad))
            raise LogFormatError(
                f"{label}: row {row}, column success = {_show(success.iloc[row])}: "
                "must be 0/1 or true/false"
            )
        out["success"] = mapped.astype(bool)
    return out


def _show(value: object) -> str:
    """``repr`` of a cell value, without NumPy's ``np.float64(...)`` wrapper."""
    if isinstance(value, np.generic):
        value = value.item()
    return repr(value)


def _as_outcome(value: object) -> bool | None:
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, str):
        return {"true": True, "false": False, "1": True, "0": False}.get(value.strip().lower())
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    if math.isnan(x) or x not in (0.0, 1.0):
        return None
    return bool(x)
