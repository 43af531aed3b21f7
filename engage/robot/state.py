"""A robot's state folder on disk: manifest, scenario, event log, snapshots and lock.

Layout (``schema_version`` 1)::

    DIR/
      robot.json          what this robot is: format, schema_version, state_id, strategy label,
                          seed, scenario file name and SHA-256, snapshot interval (checksummed)
      scenario.toml       the world, copied at init so the folder stands alone
      events.jsonl        the append-only event log (engage.robot.events)
      snapshots/<seq>/    the learner after event <seq>: meta.json (tree, checksums) and
                          arrays.npz (NumPy arrays, read with allow_pickle=False)
      lock                held (flock) by the one process writing the folder

Every file is written atomically -- to a temporary name, fsync'd, renamed, the folder fsync'd --
except the event log, which is only ever appended to. Reading verifies everything: the format
name, the schema version (a newer one is refused: "written by a newer engage"), the ``state_id``
that ties snapshots to their folder, SHA-256 checksums. Nothing here repairs anything silently.
"""

from __future__ import annotations

import fcntl
import io
import json
import os
import shutil
import tempfile
from contextlib import suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from engage.system.errors import StateError
from engage.system.files import atomic_write, replace_folder, sha256, write_new_file

__all__ = [
    "FORMAT",
    "SCHEMA_VERSION",
    "SNAPSHOT_FORMAT",
    "FolderLock",
    "Snapshot",
    "latest_snapshot",
    "read_manifest",
    "write_manifest",
    "write_snapshot",
]

#: ``format`` of ``robot.json``.
FORMAT = "engage-robot-state"
#: ``format`` of a snapshot's ``meta.json``.
SNAPSHOT_FORMAT = "engage-robot-snapshot"
#: The layout version this engage writes (it reads this one and every older one).
#:
#: 2: requests by clock time (``at``), ``arrival`` and ``close_day`` events, a core that keeps
#: the arrivals it saw. A folder of schema 1 opens as it is: its events replay unchanged, its
#: snapshots (of the classes of that engage) are not decoded but rebuilt by replaying the log
#: from the start, and the first writing open marks the folder schema 2 (so an older engage,
#: which cannot read the new events, refuses it).
SCHEMA_VERSION = 2
#: Snapshots kept; older ones are removed after a new one is written.
KEEP_SNAPSHOTS = 3


def _compact(body: dict[str, Any]) -> str:
    """``body`` as compact JSON, keys in their order (a snapshot's dicts keep their order)."""
    return json.dumps(body, separators=(",", ":"), allow_nan=False)


def _sealed(body: dict[str, Any], pretty: bool = False) -> bytes:
    """``body`` plus the ``sha256`` of :func:`_compact` of it, as JSON (indented if ``pretty``)."""
    text = _compact(body)  # encoded once unless pretty: a snapshot's tree is large
    digest = sha256(text.encode())
    if pretty:
        return (json.dumps({**body, "sha256": digest}, indent=1, allow_nan=False) + "\n").encode()
    sealed = f'{text[:-1]},"sha256":"{digest}"}}' if body else f'{{"sha256":"{digest}"}}'
    return (sealed + "\n").encode()


def _unseal(path: Path, what: str) -> dict[str, Any]:
    try:
        data = json.loads(path.read_bytes())
    except FileNotFoundError:
        raise StateError(f"{path}: missing; {what}") from None
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise StateError(f"{path}: not valid JSON (truncated or damaged)") from None
    if not isinstance(data, dict) or "sha256" not in data:
        raise StateError(f"{path}: no sha256 checksum; not written by engage")
    body = {k: v for k, v in data.items() if k != "sha256"}
    if sha256(_compact(body).encode()) != data["sha256"]:
        raise StateError(f"{path}: fails its sha256 checksum (the file is damaged)")
    return body


def _check_format(body: dict[str, Any], path: Path, expected: str) -> None:
    if body.get("format") != expected:
        raise StateError(f"{path}: format = {body.get('format')!r}, expected {expected!r}")
    version = body.get("schema_version")
    if not isinstance(version, int) or version > SCHEMA_VERSION:
        raise StateError(
            f"{path}: schema_version = {version!r} was written by a newer engage (this engage "
            f"reads schema_version {SCHEMA_VERSION}); upgrade engage to open it"
        )
    if version < 1:
        raise StateError(f"{path}: schema_version = {version!r} is not valid")


def write_manifest(folder: Path, body: dict[str, Any]) -> None:
    """Write ``robot.json`` (with ``format``, ``schema_version`` and a checksum)."""
    atomic_write(
        folder / "robot.json",
        _sealed({"format": FORMAT, "schema_version": SCHEMA_VERSION, **body}, pretty=True),
    )


def read_manifest(folder: Path) -> dict[str, Any]:
    """Read and verify ``robot.json``.

    Raises:
        StateError: No such folder, not a robot state folder, damaged, or a newer schema.
    """
    if not folder.is_dir():
        raise StateError(f"{folder}: no such folder; create one with `engage robot init {folder}`")
    path = folder / "robot.json"
    if not path.exists():
        raise StateError(
            f"{folder}: not a robot state folder (no robot.json); create one with "
            f"`engage robot init {folder} --strategy LABEL`"
        )
    body = _unseal(path, "not a robot state folder")
    _check_format(body, path, FORMAT)
    scenario = folder / str(body.get("scenario_file", "scenario.toml"))
    if not scenario.is_file():
        raise StateError(f"{scenario}: missing; the state folder is incomplete")
    if sha256(scenario.read_bytes()) != body.get("scenario_sha256"):
        raise StateError(f"{scenario}: changed since `engage robot init` (sha256 mismatch)")
    return body


@dataclass(frozen=True)
class Snapshot:
    """A stored learner: the codec tree and arrays of its state after event ``seq``.

    Args:
        seq: The last event it includes.
        last_crc32: The checksum of that event (ties the snapshot to its event log).
        tree: The codec tree (:func:`engage.robot.codec.encode`).
        arrays: The codec's array table.
        path: Its folder.
        schema_version: The layout version that wrote it.
    """

    seq: int
    last_crc32: int | None
    tree: dict[str, Any]
    arrays: dict[str, np.ndarray]
    path: Path
    schema_version: int = SCHEMA_VERSION


def write_snapshot(
    folder: Path,
    state_id: str,
    seq: int,
    last_crc32: int | None,
    tree: dict[str, Any],
    arrays: dict[str, np.ndarray],
) -> Path:
    """Write ``snapshots/<seq>/`` atomically (a temporary folder renamed), keep the newest few.

    Returns:
        The snapshot's folder.
    """
    root = folder / "snapshots"
    root.mkdir(exist_ok=True)
    final = root / f"{seq:012d}"
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{seq:012d}-", dir=root))
    try:
        buffer = io.BytesIO()
        np.savez(buffer, **cast(dict[str, Any], arrays))  # stubs: a key could be allow_pickle
        data = buffer.getvalue()
        meta = {
            "format": SNAPSHOT_FORMAT,
            "schema_version": SCHEMA_VERSION,
            "state_id": state_id,
            "seq": seq,
            "last_crc32": last_crc32,
            "arrays_sha256": sha256(data),
            "arrays_bytes": len(data),
            "tree": tree,
        }
        for name, payload in (("arrays.npz", data), ("meta.json", _sealed(meta))):
            write_new_file(tmp / name, payload)
        replace_folder(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    for old in sorted(p for p in root.iterdir() if p.name.isdigit())[:-KEEP_SNAPSHOTS]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def snapshot_folders(folder: Path) -> list[Path]:
    """The snapshot folders, oldest first (temporary folders of interrupted writes excluded)."""
    root = folder / "snapshots"
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if p.is_dir() and p.name.isdigit())


def read_snapshot(path: Path, state_id: str) -> Snapshot:
    """Read and verify one snapshot folder.

    Raises:
        StateError: Damaged (checksum, JSON, missing file), foreign (another folder's
            ``state_id``) or of a newer schema.
    """
    meta = _unseal(path / "meta.json", "the snapshot is incomplete")
    _check_format(meta, path / "meta.json", SNAPSHOT_FORMAT)
    if meta.get("state_id") != state_id:
        raise StateError(
            f"{path}: belongs to another robot state (state_id {meta.get('state_id')!r}, this "
            f"folder is {state_id!r})"
        )
    npz = path / "arrays.npz"
    try:
        data = npz.read_bytes()
    except FileNotFoundError:
        raise StateError(f"{npz}: missing; the snapshot is incomplete") from None
    if len(data) != meta["arrays_bytes"] or sha256(data) != meta["arrays_sha256"]:
        raise StateError(
            f"{npz}: fails its sha256 checksum ({len(data)} bytes, expected "
            f"{meta['arrays_bytes']}): the snapshot is damaged. The event log still holds "
            f"everything: move {path.name} out of {path.parent} to recover from the snapshot "
            "before it (or from the start) by replay"
        )
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npzfile:
            arrays = {k: npzfile[k] for k in npzfile.files}
    except (ValueError, OSError) as err:
        raise StateError(f"{npz}: not a readable array file ({err})") from None
    return Snapshot(
        int(meta["seq"]),
        meta.get("last_crc32"),
        meta["tree"],
        arrays,
        path,
        int(meta["schema_version"]),
    )


def latest_snapshot(folder: Path, state_id: str) -> Snapshot | None:
    """The newest snapshot, verified; ``None`` if there is none.

    Raises:
        StateError: The newest snapshot is damaged or foreign (never skipped silently).
    """
    folders = snapshot_folders(folder)
    return read_snapshot(folders[-1], state_id) if folders else None


class FolderLock:
    """An exclusive ``flock`` on ``DIR/lock``: one writing process per state folder.

    The lock dies with its process (also on SIGKILL), so a crash never leaves it stale. The file
    names the holder (pid and command) for the refusal message.

    Args:
        folder: The state folder.
        holder: What is taking the lock (e.g. ``"engage serve"``).
    """

    def __init__(self, folder: Path, holder: str) -> None:
        self.path = folder / "lock"
        self.holder = holder
        self._fd: int | None = None

    def acquire(self) -> None:
        """Take the lock or raise :class:`StateError` naming the process that holds it."""
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            who = ""
            with suppress(OSError):
                who = os.pread(fd, 200, 0).decode(errors="replace").strip()
            os.close(fd)
            raise StateError(
                f"{self.path.parent}: in use by another process ({who or 'unknown'}); one "
                "process writes a state folder at a time -- while `engage serve` runs, send "
                "requests over HTTP"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} ({self.holder})\n".encode(), 0)
        self._fd = fd

    def release(self) -> None:
        """Empty the holder's name and release the lock (idempotent).

        Emptying it keeps a folder byte-identical across a command that changed nothing.
        """
        if self._fd is not None:
            with suppress(OSError):
                os.ftruncate(self._fd, 0)
            os.close(self._fd)
            self._fd = None
