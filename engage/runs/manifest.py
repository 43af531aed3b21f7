"""A study folder's manifest, and the unit files checked against it.

A study folder (:mod:`engage.runs.study`) holds ``manifest.json`` and one Parquet file per unit of
work under ``trials/<strategy folder>/``. The manifest records every unit file's size and
SHA-256 when the unit is written, so a file that was truncated, had a byte changed, went missing
or was never recorded (copied in, written by an older engage, or left by a run killed between
writing the unit and recording it) is found by name -- as Parquet readers verify their pages'
checksums -- and is never used silently: :func:`engage.runs.study.run_study` recomputes it and
:func:`engage.runs.study.load_study` refuses the folder.

Use :func:`check_units` to compare a folder with its manifest, :func:`read_manifest` to read one
with a clear error when it is damaged, and :func:`write_manifest` to replace one atomically.

Manifest (``manifest_version`` 2)::

    {"format": "engage-study", "manifest_version": 2,
     "config": {...}, "identity": {...}, "config_hash": "...", "strategies": [...],
     "provenance": {...}, "created": "...", "updated": "...", "complete": true, "runs": [...],
     "units": {"paper-mixed/replicates-00000-00150.parquet": {"size": 1234, "sha256": "..."}}}

Example:
    >>> import pathlib, tempfile
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> (folder / "trials" / "random").mkdir(parents=True)
    >>> _ = (folder / "trials" / "random" / "replicates-00000-00002.parquet").write_bytes(b"x")
    >>> good, problems = check_units(folder, {"units": {}})
    >>> [str(p) for p in problems]
    ['trials/random/replicates-00000-00002.parquet: not in the manifest']
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from engage.system.errors import StudyIntegrityError
from engage.system.files import atomic_write, file_digest, storage_error

__all__ = [
    "FORMAT",
    "MANIFEST",
    "MANIFEST_VERSION",
    "TRIALS",
    "UnitProblem",
    "check_units",
    "read_manifest",
    "unit_files",
    "unit_record",
    "write_manifest",
]

#: The manifest's file name in a study folder.
MANIFEST = "manifest.json"
#: The folder of unit files in a study folder.
TRIALS = "trials"
#: ``format`` of a study manifest.
FORMAT = "engage-study"
#: The manifest layout this engage writes: 2 added ``format``, this field and ``units``
#: (version 1, before checksums, has neither; its unit files count as "not in the manifest").
MANIFEST_VERSION = 2
#: The glob of unit files under ``trials/``.
UNIT_GLOB = "*/replicates-*.parquet"


@dataclass(frozen=True)
class UnitProblem:
    """A unit file that cannot be used.

    Args:
        name: The file, relative to ``trials/`` (``<strategy folder>/replicates-A-B.parquet``).
        reason: Why: ``"truncated: ..."``, ``"altered: ..."``, ``"missing: ..."`` or
            ``"not in the manifest"``.
    """

    name: str
    reason: str

    def __str__(self) -> str:
        return f"{TRIALS}/{self.name}: {self.reason}"


def read_manifest(folder: str | Path) -> dict[str, Any] | None:
    """The manifest of ``folder`` (``None`` if it has none).

    Raises:
        StudyIntegrityError: The manifest is not valid JSON (e.g. truncated), is not an engage
            study manifest, or was written by a newer engage.
        StorageError: It cannot be read (permissions).
    """
    path = Path(folder) / MANIFEST
    if not path.exists():
        return None
    if not path.is_file():
        raise StudyIntegrityError(f"{path}: not a file; a study's manifest is a JSON file")
    try:
        text = path.read_bytes()
    except OSError as err:
        raise storage_error(path, err, "cannot read") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise StudyIntegrityError(
            f"{path}: damaged, not valid JSON ({err.msg}: line {err.lineno} column "
            f"{err.colno} of {len(text)} bytes); restore it from a copy, or run the study into a "
            "new --out folder"
        ) from None
    except UnicodeDecodeError:
        raise StudyIntegrityError(f"{path}: damaged, not UTF-8 text") from None
    if not isinstance(data, dict) or not isinstance(data.get("config"), dict):
        raise StudyIntegrityError(f"{path}: not an engage study manifest (no config)")
    version = data.get("manifest_version", 1)
    if not isinstance(version, int) or version > MANIFEST_VERSION:
        raise StudyIntegrityError(
            f"{path}: manifest_version = {version!r}, written by a newer engage (this one reads "
            f"up to {MANIFEST_VERSION}); upgrade engage"
        )
    units = data.get("units", {})
    if not isinstance(units, dict) or not all(
        isinstance(r, dict) and isinstance(r.get("size"), int) and isinstance(r.get("sha256"), str)
        for r in units.values()
    ):
        raise StudyIntegrityError(f"{path}: damaged units table (each needs a size and a sha256)")
    return data


def write_manifest(folder: str | Path, manifest: dict[str, Any]) -> None:
    """Replace ``folder``'s manifest atomically (:func:`engage.system.files.atomic_write`).

    Raises:
        StorageError: The write was refused; the previous manifest is unchanged.
    """
    header = {"format": FORMAT, "manifest_version": MANIFEST_VERSION}
    text = json.dumps({**header, **manifest}, indent=2)
    atomic_write(Path(folder) / MANIFEST, (text + "\n").encode())


def unit_record(path: str | Path) -> dict[str, Any]:
    """``{"size": bytes, "sha256": hex}`` of a unit file, as the manifest records it."""
    size, digest = file_digest(path)
    return {"size": size, "sha256": digest}


def unit_files(folder: str | Path, strategy_folders: Iterable[str] | None = None) -> list[str]:
    """The unit files on disk under ``folder/trials``, relative to it, sorted.

    Args:
        folder: A study folder.
        strategy_folders: Only these strategy folders (default: all).
    """
    root = Path(folder) / TRIALS
    if strategy_folders is None:
        paths = root.glob(UNIT_GLOB)
    else:
        paths = (p for name in strategy_folders for p in (root / name).glob("replicates-*.parquet"))
    return sorted(p.relative_to(root).as_posix() for p in paths if p.is_file())


def check_units(
    folder: str | Path,
    manifest: dict[str, Any],
    strategy_folders: Iterable[str] | None = None,
) -> tuple[dict[str, dict[str, Any]], list[UnitProblem]]:
    """Compare the unit files of ``folder`` with ``manifest``'s records.

    Every recorded file must exist with the recorded size and SHA-256; every unit file on disk
    must be recorded.

    Args:
        folder: A study folder.
        manifest: Its manifest (:func:`read_manifest`).
        strategy_folders: Only the units of these strategy folders (default: all).

    Returns:
        ``(good, problems)``: the records of the files that match, by name relative to
        ``trials/``; and a :class:`UnitProblem` for every other file, in name order.
    """
    root = Path(folder) / TRIALS
    wanted = None if strategy_folders is None else set(strategy_folders)
    recorded = {
        name: record
        for name, record in manifest.get("units", {}).items()
        if wanted is None or name.split("/", 1)[0] in wanted
    }
    good: dict[str, dict[str, Any]] = {}
    problems: list[UnitProblem] = []
    for name, record in sorted(recorded.items()):
        path = root / name
        if not path.is_file():
            problems.append(UnitProblem(name, "missing: recorded in the manifest, not on disk"))
            continue
        size = path.stat().st_size
        if size != record["size"]:
            kind = "truncated" if size < record["size"] else "altered"
            problems.append(
                UnitProblem(name, f"{kind}: {size} bytes, the manifest records {record['size']}")
            )
            continue
        if unit_record(path)["sha256"] != record["sha256"]:
            problems.append(
                UnitProblem(name, "altered: its SHA-256 differs from the manifest's (same size)")
            )
            continue
        good[name] = record
    for name in unit_files(folder, wanted):
        if name not in recorded:
            problems.append(UnitProblem(name, "not in the manifest"))
    return good, sorted(problems, key=lambda p: p.name)
