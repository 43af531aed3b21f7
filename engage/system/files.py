"""Durable files: atomic writes, checksums, and the checks made before anything is written.

Every file engage keeps -- a study's unit files and manifest, a trial log, a robot's state -- is
written by :func:`atomic_write`: to a temporary name beside the target, flushed and fsync'd, then
renamed over the target, and the folder fsync'd. A reader therefore sees the old file or the new
one, never half of one, whatever happens to the process (SIGKILL, a full disk, a power cut after
the rename). A write the operating system refuses (a full disk, ``EFBIG`` under ``RLIMIT_FSIZE``,
a folder without write permission) raises :class:`~engage.system.errors.StorageError` naming the
path; the temporary file is removed and the target is left as it was. A new file gets the usual
permissions (``0666`` less the umask), a replaced one keeps its own.

:func:`file_digest` gives the ``(size, sha256)`` pair a study's manifest records per unit, and
:func:`check_writable` refuses, before any work, a folder or file that is protected (no write
permission bit) or not writable by this process. Engage honours the permission bits even for root:
``chmod a-w manifest.json`` protects a finished study from being extended by mistake.

Example:
    >>> import pathlib, tempfile
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
    >>> atomic_write(path, b"hello")
    >>> file_digest(path)
    (5, '2cf24dba5fb0a30e26e83b2ac5b9e29e1b161e5c1fa7425e73043362938b9824')
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import stat
import tempfile
from pathlib import Path

from engage.system.errors import StorageError

__all__ = [
    "atomic_write",
    "check_writable",
    "file_digest",
    "fsync_folder",
    "json_digest",
    "remove_temporaries",
    "sha256",
    "storage_error",
]

#: Suffix of :func:`atomic_write`'s temporary files (``.<name>.<random>.tmp``).
TEMPORARY_SUFFIX = ".tmp"


def sha256(data: bytes) -> str:
    """Hex SHA-256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def json_digest(value: object) -> str:
    """Hex SHA-256 of ``value``'s JSON with sorted keys: a digest of a configuration.

    Example:
        >>> json_digest({"b": 1, "a": [2, 3]}) == json_digest({"a": [2, 3], "b": 1})
        True
    """
    return sha256(json.dumps(value, sort_keys=True).encode())


def file_digest(path: str | Path, chunk_bytes: int = 1 << 20) -> tuple[int, str]:
    """``(size in bytes, hex SHA-256)`` of the file at ``path``, read in chunks."""
    digest = hashlib.sha256()
    size = 0
    with open(path, "rb") as handle:
        while block := handle.read(chunk_bytes):
            digest.update(block)
            size += len(block)
    return size, digest.hexdigest()


def storage_error(path: str | Path, err: OSError, doing: str = "cannot write") -> StorageError:
    """A one-line :class:`~engage.system.errors.StorageError` for ``err`` at ``path``.

    Example:
        >>> print(storage_error("/x/y", OSError(errno.EFBIG, "File too large")))
        /x/y: cannot write: File too large (EFBIG)
    """
    code = errno.errorcode.get(err.errno or 0)
    reason = err.strerror or str(err) or type(err).__name__
    return StorageError(f"{path}: {doing}: {reason}" + (f" ({code})" if code else ""))


def atomic_write(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a fsync'd temporary file and a rename, then fsync the folder.

    Raises:
        StorageError: The operating system refused the write (the target is unchanged and no
            temporary file is left).
    """
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(
            prefix=f".{path.name}.", suffix=TEMPORARY_SUFFIX, dir=path.parent
        )
    except OSError as err:
        raise storage_error(path, err) from None
    try:
        os.fchmod(fd, _new_file_mode(path))  # mkstemp's 0600 would hide results from the group
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
        fsync_folder(path.parent)
    except OSError as err:
        Path(tmp).unlink(missing_ok=True)
        raise storage_error(path, err) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _new_file_mode(path: Path) -> int:
    """The permission bits for ``path``: its current ones, or ``0666`` less the umask."""
    try:
        return stat.S_IMODE(path.stat().st_mode)
    except OSError:
        mask = os.umask(0)
        os.umask(mask)
        return 0o666 & ~mask


def fsync_folder(folder: str | Path) -> None:
    """Make creations and renames in ``folder`` durable."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def remove_temporaries(folder: str | Path, pattern: str = "**/.*" + TEMPORARY_SUFFIX) -> list[Path]:
    """Remove :func:`atomic_write`'s leftover temporary files under ``folder``; returns them.

    A temporary is left only by a process killed mid-write (SIGKILL, a lost worker).
    """
    removed = []
    for path in Path(folder).glob(pattern):
        if path.is_file():
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


def check_writable(path: str | Path, what: str = "folder") -> None:
    """Refuse, before any work, a ``path`` that engage may not write to.

    A path is refused if it has no write permission bit at all (``chmod a-w``: protected, even
    from root) or if this process may not write to it (``os.access``). A missing path is fine.

    Raises:
        StorageError: Naming the path, its mode and how to allow writing.
    """
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        return
    except OSError as err:
        raise storage_error(path, err, "cannot read") from None
    if not mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH) or not os.access(path, os.W_OK):
        raise StorageError(
            f"{path}: the {what} is read-only (mode {stat.S_IMODE(mode):04o}); make it writable "
            f"(chmod u+w) to write to it, or choose another"
        )
