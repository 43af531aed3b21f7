"""A study folder's manifest, its unit files' names, and the unit files checked against it.

A study folder (:mod:`engage.runs.study`) holds ``manifest.json`` and one Parquet file per unit of
work under ``trials/<strategy folder>/replicates-<start>-<stop>.parquet``. The manifest records
every unit file's size and SHA-256 when the unit is written, so a file that was truncated, had a
byte changed, went missing or was never recorded (copied in, written by an older engage, or left
by a run killed between writing the unit and recording it) is found by name -- as Parquet readers
verify their pages' checksums -- and is never used silently: :func:`engage.runs.study.run_study`
recomputes it and :func:`engage.runs.study.load_study` refuses the folder.

What lives here:

- :class:`Manifest` -- the manifest as a typed object (read with :func:`read_manifest`, written
  atomically with :func:`write_manifest`), and :class:`UnitRecord`, one file's size and digest;
- :class:`UnitName` and :func:`strategy_folder` -- the one grammar of unit files' names;
- :func:`check_units` -- a folder's files against a manifest's records.

Manifest (``manifest_version`` 2)::

    {"format": "engage-study", "manifest_version": 2,
     "config": {...}, "strategies": [...], "identity": {...}, "config_hash": "...",
     "provenance": {...}, "created": "...", "updated": "...", "complete": true, "runs": [...],
     "units": {"paper-mixed/replicates-00000-00150.parquet": {"size": 1234, "sha256": "..."}}}

Example:
    >>> import pathlib, tempfile
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> (folder / "trials" / "random").mkdir(parents=True)
    >>> _ = (folder / "trials" / "random" / "replicates-00000-00002.parquet").write_bytes(b"x")
    >>> good, problems = check_units(folder, {})
    >>> [str(p) for p in problems]
    ['trials/random/replicates-00000-00002.parquet: not in the manifest']
    >>> UnitName.parse("ucb__beta-2/replicates-00000-00150.parquet")
    UnitName(folder='ucb__beta-2', start=0, stop=150)
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from engage.system.errors import StudyIntegrityError
from engage.system.files import atomic_write, file_digest, storage_error

__all__ = [
    "FORMAT",
    "MANIFEST",
    "MANIFEST_VERSION",
    "TRIALS",
    "UNIT_GLOB",
    "Manifest",
    "UnitName",
    "UnitProblem",
    "UnitRecord",
    "check_units",
    "folder_of",
    "read_manifest",
    "replicates_done",
    "strategy_folder",
    "unit_files",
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
_PREFIX, _SUFFIX = "replicates-", ".parquet"


def strategy_folder(label: str) -> str:
    """The file-system-safe folder of a strategy label (``ucb:beta=2`` -> ``ucb__beta-2``)."""
    return label.replace(":", "__").replace("=", "-").replace(",", "_")


@dataclass(frozen=True)
class UnitName:
    """The name of a unit file relative to ``trials/``: its strategy folder and replicates.

    Args:
        folder: The strategy folder (:func:`strategy_folder` of the label).
        start: The first replicate.
        stop: One past the last replicate.
    """

    folder: str
    start: int
    stop: int

    def __str__(self) -> str:
        """``<folder>/replicates-<start>-<stop>.parquet`` (five digits each)."""
        return f"{self.folder}/{_PREFIX}{self.start:05d}-{self.stop:05d}{_SUFFIX}"

    @property
    def replicates(self) -> range:
        """The replicates the file holds."""
        return range(self.start, self.stop)

    @classmethod
    def parse(cls, name: str | Path) -> UnitName | None:
        """The name of a unit file (a path ending in its folder and file), or ``None``.

        ``None`` for anything else: a temporary file, another file, a name without a folder.
        """
        path = Path(name)
        stem = path.name
        if not (stem.startswith(_PREFIX) and stem.endswith(_SUFFIX)) or not path.parent.name:
            return None
        try:
            start, stop = (int(x) for x in stem[len(_PREFIX) : -len(_SUFFIX)].split("-"))
        except ValueError:
            return None
        return cls(path.parent.name, start, stop)


def folder_of(name: str) -> str:
    """The strategy folder a unit file's name (relative to ``trials/``) starts with."""
    return name.split("/", 1)[0]


def replicates_done(names: Iterable[str], folder: str) -> set[int]:
    """The replicates of one strategy folder covered by the unit files ``names``."""
    done: set[int] = set()
    for name in names:
        unit = UnitName.parse(name)
        if unit is not None and unit.folder == folder:
            done.update(unit.replicates)
    return done


@dataclass(frozen=True)
class UnitRecord:
    """What the manifest records of one unit file.

    Args:
        size: Its size in bytes.
        sha256: The hex SHA-256 of its bytes.
    """

    size: int
    sha256: str

    @classmethod
    def of_file(cls, path: str | Path) -> UnitRecord:
        """The record of the file at ``path``, read in chunks."""
        size, digest = file_digest(path)
        return cls(size, digest)

    def to_json(self) -> dict[str, Any]:
        """``{"size": ..., "sha256": ...}``."""
        return {"size": self.size, "sha256": self.sha256}


@dataclass
class Manifest:
    """A study folder's manifest: what the study is, what produced it, which unit files it has.

    Args:
        config: The study's configuration (``StudyConfig.to_dict()``).
        identity: The fields that must match for results to be combined.
        config_hash: The digest of ``identity`` (``StudyConfig.hash()``).
        strategies: Every strategy label the folder holds, in the order they were added.
        provenance: Package versions, the lock file and the git revision of the last run.
        created: When the study was first run (:func:`engage.system.clock.utc_timestamp`).
        updated: When a unit was last recorded.
        complete: The last run finished (every unit of its configuration is recorded).
        runs: One record per finished run (units run, skipped and recomputed, seconds).
        units: Each unit file's record, by name relative to ``trials/``.
    """

    config: dict[str, Any]
    identity: dict[str, Any]
    config_hash: str
    strategies: list[str]
    provenance: dict[str, Any] = field(default_factory=dict)
    created: str = ""
    updated: str = ""
    complete: bool = False
    runs: list[dict[str, Any]] = field(default_factory=list)
    units: dict[str, UnitRecord] = field(default_factory=dict)

    def units_of(self, folders: Iterable[str] | None = None) -> dict[str, UnitRecord]:
        """The records of the unit files of these strategy folders (default: all), by name."""
        wanted = None if folders is None else set(folders)
        return {
            name: record
            for name, record in self.units.items()
            if wanted is None or folder_of(name) in wanted
        }

    def done_replicates(self, folder: str) -> set[int]:
        """The replicates of one strategy folder covered by recorded unit files."""
        return replicates_done(self.units, folder)

    def to_json(self) -> dict[str, Any]:
        """The manifest's JSON object, ``format`` and ``manifest_version`` first."""
        return {
            "format": FORMAT,
            "manifest_version": MANIFEST_VERSION,
            "config": self.config,
            "strategies": self.strategies,
            "identity": self.identity,
            "config_hash": self.config_hash,
            "provenance": self.provenance,
            "created": self.created,
            "updated": self.updated,
            "complete": self.complete,
            "runs": self.runs,
            "units": {name: record.to_json() for name, record in self.units.items()},
        }

    @classmethod
    def from_json(cls, data: object, path: Path) -> Manifest:
        """A manifest from its JSON object (version 1 or 2).

        Raises:
            StudyIntegrityError: It is not an engage study manifest, was written by a newer
                engage, or its units table is damaged (``path`` is named).
        """
        if not isinstance(data, dict) or not isinstance(data.get("config"), dict):
            raise StudyIntegrityError(f"{path}: not an engage study manifest (no config)")
        version = data.get("manifest_version", 1)
        if not isinstance(version, int) or version > MANIFEST_VERSION:
            raise StudyIntegrityError(
                f"{path}: manifest_version = {version!r}, written by a newer engage (this one "
                f"reads up to {MANIFEST_VERSION}); upgrade engage"
            )
        units = data.get("units", {})
        if not isinstance(units, Mapping) or not all(
            isinstance(r, Mapping)
            and isinstance(r.get("size"), int)
            and isinstance(r.get("sha256"), str)
            for r in units.values()
        ):
            raise StudyIntegrityError(
                f"{path}: damaged units table (each needs a size and a sha256)"
            )
        config = data["config"]
        return cls(
            config=config,
            identity=dict(data.get("identity", {})),
            config_hash=str(data.get("config_hash", "")),
            strategies=list(data.get("strategies", config.get("strategies", []))),
            provenance=dict(data.get("provenance", {})),
            created=str(data.get("created", "")),
            updated=str(data.get("updated", "")),
            complete=bool(data.get("complete", False)),
            runs=list(data.get("runs", [])),
            units={n: UnitRecord(r["size"], r["sha256"]) for n, r in units.items()},
        )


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


def read_manifest(folder: str | Path) -> Manifest | None:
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
    return Manifest.from_json(data, path)


def write_manifest(folder: str | Path, manifest: Manifest) -> None:
    """Replace ``folder``'s manifest atomically (:func:`engage.system.files.atomic_write`).

    Raises:
        StorageError: The write was refused; the previous manifest is unchanged.
    """
    text = json.dumps(manifest.to_json(), indent=2)
    atomic_write(Path(folder) / MANIFEST, (text + "\n").encode())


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
    manifest: Manifest | None,
    strategy_folders: Iterable[str] | None = None,
) -> tuple[dict[str, UnitRecord], list[UnitProblem]]:
    """Compare the unit files of ``folder`` with ``manifest``'s records.

    Every recorded file must exist with the recorded size and SHA-256; every unit file on disk
    must be recorded.

    Args:
        folder: A study folder.
        manifest: Its manifest (:func:`read_manifest`; ``None`` or ``{}``: nothing recorded).
        strategy_folders: Only the units of these strategy folders (default: all).

    Returns:
        ``(good, problems)``: the records of the files that match, by name relative to
        ``trials/``; and a :class:`UnitProblem` for every other file, in name order.
    """
    root = Path(folder) / TRIALS
    wanted = None if strategy_folders is None else set(strategy_folders)
    recorded = manifest.units_of(wanted) if isinstance(manifest, Manifest) else {}
    good: dict[str, UnitRecord] = {}
    problems: list[UnitProblem] = []
    for name, record in sorted(recorded.items()):
        path = root / name
        if not path.is_file():
            problems.append(UnitProblem(name, "missing: recorded in the manifest, not on disk"))
            continue
        size = path.stat().st_size
        if size != record.size:
            kind = "truncated" if size < record.size else "altered"
            problems.append(
                UnitProblem(name, f"{kind}: {size} bytes, the manifest records {record.size}")
            )
            continue
        if UnitRecord.of_file(path).sha256 != record.sha256:
            problems.append(
                UnitProblem(name, "altered: its SHA-256 differs from the manifest's (same size)")
            )
            continue
        good[name] = record
    for name in unit_files(folder, wanted):
        if name not in recorded:
            problems.append(UnitProblem(name, "not in the manifest"))
    return good, sorted(problems, key=lambda p: p.name)
