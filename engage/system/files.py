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
import shutil
import stat
import tempfile
from pathlib import Path

from engage.system.errors import StorageError

__all__ = [
    "AppendOnlyFile",
    "atomic_write",
    "check_writable",
    "file_digest",
    "fsync_folder",
    "json_digest",
    "remove_temporaries",
    "replace_folder",
    "sha256",
    "storage_error",
    "truncate_file",
    "write_new_file",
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


def write_new_file(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` and fsync it, without a rename.

    For a file inside a temporary folder that :func:`replace_folder` then moves into place
    whole (a robot's snapshot): the folder's rename is what makes the change atomic.

    Raises:
        OSError: The write was refused.
    """
    with open(path, "wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())


def replace_folder(prepared: str | Path, target: str | Path) -> None:
    """Put the folder ``prepared`` (every file in it fsync'd) in the place of ``target``.

    ``prepared`` is fsync'd, any old ``target`` removed, ``prepared`` renamed to ``target`` and
    the parent fsync'd; a reader sees the old folder, no folder, or the new one, never half of
    the new one.

    Raises:
        OSError: A step was refused (``prepared`` is left for the caller to remove).
    """
    prepared, target = Path(prepared), Path(target)
    fsync_folder(prepared)
    if target.exists():
        shutil.rmtree(target)
    os.replace(prepared, target)
    fsync_folder(target.parent)


def truncate_file(path: str | Path, size: int) -> None:
    """Cut the file at ``path`` to ``size`` bytes, durably (the file and its folder fsync'd)."""
    with open(path, "r+b") as handle:
        handle.truncate(size)
        os.fsync(handle.fileno())
    fsync_folder(Path(path).parent)


class AppendOnlyFile:
    """A file that grows by whole records, each on disk before :meth:`append` returns.

    The file is opened for appending on the first record (and its folder fsync'd, so that the
    file's creation is durable too); each record is written with one ``write`` and fsync'd; a
    write that fails or is short is taken back (the file is truncated to where it was), so the
    file never ends in half a record that this process wrote.

    Args:
        path: The file (created if missing).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fd: int | None = None

    def append(self, data: bytes) -> None:
        """Append ``data`` and fsync it.

        Raises:
            OSError: The write failed (disk full, permissions); the file is as it was.
        """
        if self._fd is None:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            fsync_folder(self.path.parent)
        start = os.lseek(self._fd, 0, os.SEEK_END)
        try:
            written = os.write(self._fd, data)
            if written != len(data):
                raise OSError(f"short write ({written} of {len(data)} bytes)")
            os.fsync(self._fd)
        except OSError:
            os.ftruncate(self._fd, start)  # take back a partial record
            raise

    def close(self) -> None:
        """Close the file (a later :meth:`append` reopens it)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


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
