"""Trial logs on disk: writing atomically, reading with validation.

A trial log is a table with one row per approach (see :data:`engage.runs.simulation.LOG_COLUMNS`),
stored as Parquet (preferred) or CSV, plain or compressed: the file ending says which
(:data:`LOG_SUFFIXES`; ``log.csv.gz`` is a gzip'd CSV). A CSV header may have spaces after its
commas (``time_h, position, distance_m, success``, as the README lists the columns). A real
robot's log needs only the columns a learner uses -- :data:`REQUIRED_COLUMNS` -- so it can be
inspected with the same tools as a simulated one.

:func:`write_log` writes to a temporary file beside the target and renames it
(:func:`engage.system.files.atomic_write`), so an interrupted write never leaves a half-written log;
:func:`check_log_destination` refuses a bad destination before any work is done.
:func:`read_log` raises :class:`~engage.system.errors.LogFormatError` naming the first offending row
and column.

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

import io
import math
from pathlib import Path

import numpy as np
import pandas as pd

from engage.system.errors import ConfigError, LogFormatError
from engage.system.files import atomic_write, check_writable
from engage.system.validation import show

__all__ = [
    "CATEGORICAL_COLUMNS",
    "LOG_SUFFIXES",
    "PER_TRIAL_COLUMNS",
    "REQUIRED_COLUMNS",
    "check_log_destination",
    "log_format",
    "parquet_bytes",
    "read_log",
    "validate_log",
    "write_log",
]

#: Columns every trial log must have: what a learner needs.
REQUIRED_COLUMNS = ("time_h", "position", "distance_m", "success")
#: Columns a simulated log holds as categoricals (restored when a CSV log is read).
CATEGORICAL_COLUMNS = ("strategy", "position_branch", "distance_branch")
#: The file endings of a trial log: ``(format, compression)`` for each.
LOG_SUFFIXES: dict[str, tuple[str, str | None]] = {
    ".parquet": ("parquet", None),
    ".csv": ("csv", None),
    ".csv.gz": ("csv", "gzip"),
    ".csv.bz2": ("csv", "bz2"),
    ".csv.xz": ("csv", "xz"),
}


def log_format(path: str | Path) -> tuple[str, str | None]:
    """``(format, compression)`` of a trial log, from its file ending (:data:`LOG_SUFFIXES`).

    Raises:
        LogFormatError: An ending that is not a trial log's, naming the valid ones.

    Example:
        >>> log_format("day1.csv.gz")
        ('csv', 'gzip')
    """
    name = Path(path).name.lower()
    for suffix in sorted(LOG_SUFFIXES, key=len, reverse=True):
        if name.endswith(suffix) and len(name) > len(suffix):
            return LOG_SUFFIXES[suffix]
    raise LogFormatError(
        f"{path}: not a trial log's file name; it must end in {', '.join(LOG_SUFFIXES)}"
    )


def check_log_destination(out: str | Path, option: str = "--out") -> Path:
    """Refuse, before any work, a destination :func:`write_log` could not write.

    Raises:
        ConfigError: An empty name, a folder, an ending not in :data:`LOG_SUFFIXES`, or a
            parent folder that does not exist -- naming ``option`` and the value.
        StorageError: A read-only folder or file (no write permission bit: refused even for
            root, as :func:`engage.system.files.check_writable` does).
    """
    text = str(out)
    if not text.strip():
        raise ConfigError(f"{option} {text!r}: empty; give a file name ending in .parquet or .csv")
    path = Path(out)
    endings = ", ".join(LOG_SUFFIXES)
    if path.is_dir():
        raise ConfigError(f"{option} {text!r}: is a folder; give a file name ending in {endings}")
    try:
        log_format(path)
    except LogFormatError:
        raise ConfigError(f"{option} {text!r}: the file name must end in {endings}") from None
    if not path.parent.is_dir():
        raise ConfigError(f"{option} {text!r}: folder {str(path.parent)!r} does not exist")
    check_writable(path.parent)  # a protected folder or file is refused even for root
    check_writable(path, "file")
    return path


#: Trial-log columns that hold a different value for nearly every trial. Parquet's dictionary
#: encoding gives up on them after its first megabyte, but only after building (and keeping, to
#: the end of the column) a hash table of their values: written plainly, a unit's write needs
#: about half the memory on top of the log, and its file is smaller (docs/performance.md).
PER_TRIAL_COLUMNS: tuple[str, ...] = ("distance_m", "p_true", "distance_density")


def parquet_bytes(log: pd.DataFrame) -> bytes:
    """``log`` as Parquet bytes: dictionary-encoded, except :data:`PER_TRIAL_COLUMNS`.

    Example:
        >>> frame = pd.DataFrame({"day": [1, 1, 2], "distance_m": [0.7, 1.9, 2.4]})
        >>> pd.read_parquet(io.BytesIO(parquet_bytes(frame))).equals(frame)
        True
    """
    buffer = io.BytesIO()
    dictionary = [str(c) for c in log.columns if c not in PER_TRIAL_COLUMNS]
    log.to_parquet(buffer, index=False, use_dictionary=dictionary)
    return buffer.getvalue()


def write_log(log: pd.DataFrame, path: str | Path) -> None:
    """Write ``log`` to ``path`` atomically (temporary file, then rename), in its ending's format.

    Raises:
        LogFormatError: ``path`` does not end in one of :data:`LOG_SUFFIXES`.
        StorageError: The operating system refused the write (``path`` is unchanged).
    """
    path = Path(path)
    kind, compression = log_format(path)
    if kind == "csv":
        buffer = io.BytesIO()
        log.to_csv(buffer, index=False, compression=compression)
        data = buffer.getvalue()
    else:
        data = parquet_bytes(log)
    atomic_write(path, data)


def read_log(
    path: str | Path,
    n_positions: int | None = None,
    time_bounds_h: tuple[float, float] | None = None,
    distance_bounds_m: tuple[float, float] | None = None,
) -> pd.DataFrame:
    """Read and validate a trial log.

    Args:
        path: A trial log file; its ending (:data:`LOG_SUFFIXES`) says its format.
        n_positions: If given, positions must be integers in ``1..n_positions``.
        time_bounds_h: If given, every ``time_h`` must lie in it.
        distance_bounds_m: If given, every ``distance_m`` must lie in it.

    Returns:
        The log, with ``position`` as int and ``success`` as bool.

    Raises:
        LogFormatError: Missing, empty or non-table file, an unknown file ending, missing
            columns, or a bad value.
    """
    if not str(path).strip():
        raise LogFormatError(f"{str(path)!r}: empty file name; give a trial log's path")
    path = Path(path)
    if not path.exists():
        raise LogFormatError(f"{path}: no such file")
    if not path.is_file() or path.stat().st_size == 0:
        raise LogFormatError(f"{path}: empty or not a file")
    kind, compression = log_format(path)
    try:
        if kind == "csv":
            # pandas >= 3 parses floats exactly (round trip) by default
            log = pd.read_csv(path, compression=compression, skipinitialspace=True)
            log.columns = [str(c).strip() for c in log.columns]
            for column in CATEGORICAL_COLUMNS:  # CSV has no dtypes; Parquet keeps these
                if column in log.columns and pd.api.types.is_string_dtype(log[column]):
                    log[column] = log[column].astype("category")
        else:
            log = pd.read_parquet(path)
    except Exception as err:  # pyarrow and pandas raise many types for non-table files
        shown = "CSV" if kind == "csv" else "Parquet"
        shown += f" ({compression})" if compression else ""
        raise LogFormatError(
            f"{path}: not a readable {shown} table ({type(err).__name__}); its file ending says "
            f"it is {shown}"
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
        found = [str(c) for c in log.columns][:12]
        raise LogFormatError(
            f"{label}: missing column(s) {missing}; a trial log needs {list(REQUIRED_COLUMNS)} "
            f"(found {found}{' …' if len(log.columns) > 12 else ''})"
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
                f"{label}: row {row}, column {column} = {show(log[column].iloc[row])}: {valid}"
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
            f"{label}: row {row}, column position = {show(log['position'].iloc[row])}: {valid}"
        )
    out["position"] = positions.astype(np.int64)
    success = out["success"]
    if success.dtype != bool:
        mapped = success.map(_as_outcome)
        bad = mapped.isna().to_numpy()
        if bad.any():
            row = int(np.argmax(bad))
            raise LogFormatError(
                f"{label}: row {row}, column success = {show(success.iloc[row])}: "
                "must be 0/1 or true/false"
            )
        out["success"] = mapped.astype(bool)
    return out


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
