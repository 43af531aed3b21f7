"""What produced a result: the package versions, the lock file they came from, the git revision.

A study records :func:`run_provenance` in its manifest, and the report prints it under "What
produced this report". ``make install`` installs every package at the exact version of the
repository's lock file (``requirements.lock``), so a result made today and one made in six months
from the same revision run on the same libraries; :func:`lock_status` says whether the running
environment still matches the lock, package by package, so that a drift is never silent.

Example:
    >>> info = run_provenance()
    >>> sorted(info)[:3]
    ['botorch', 'engage', 'git revision']
"""

from __future__ import annotations

import re
import subprocess
import sys
from importlib import metadata
from pathlib import Path

from engage.system.files import sha256
from engage.system.paths import project_root

__all__ = [
    "LOCK_FILE",
    "PACKAGES",
    "engage_version",
    "lock_status",
    "locked_versions",
    "run_provenance",
]

#: The packages whose versions a result records, beside Python and the lock file.
PACKAGES = ("engage", "torch", "gpytorch", "botorch", "numpy", "scipy", "pandas", "papermill")
#: The lock file ``make install`` installs from, at the project root.
LOCK_FILE = "requirements.lock"
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)(?:\[[^\]]*\])?==([^\s;#\\]+)")


def engage_version() -> str:
    """The installed engage's version (``"0.0.0"`` when it runs from a bare checkout)."""
    try:
        return metadata.version("engage")
    except metadata.PackageNotFoundError:  # pragma: no cover - not installed
        return "0.0.0"


def _canonical(name: str) -> str:
    """A distribution name as PEP 503 compares them (``Jinja2`` and ``jinja2`` are one package)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def locked_versions(text: str) -> dict[str, str]:
    r"""``{package: version}`` of every ``name==version`` line of a lock file's text.

    Example:
        >>> locked_versions("numpy==2.4.6\n    # via scipy\ntorch==2.13.0 ; python_version > '3'\n")
        {'numpy': '2.4.6', 'torch': '2.13.0'}
    """
    pins = {}
    for line in text.splitlines():
        match = _PIN.match(line.strip())
        if match:
            pins[_canonical(match.group(1))] = match.group(2)
    return pins


def lock_status(lock: str | Path | None = None) -> str:
    """One line: the lock file's digest, and whether every installed package matches it.

    A locked version ``2.13.0`` matches an installed ``2.13.0+cpu`` (a local build of it, as
    PEP 440 compares them).

    Args:
        lock: The lock file (default: :data:`LOCK_FILE` at the project root).

    Returns:
        ``"requirements.lock sha256 1a2b3c4d5e6f: 170 packages, all installed as locked"``, or
        the packages that differ (``"...: 2 of 170 differ from the lock: numpy 2.5.0 (locked
        2.4.6), ..."``), or why there is no lock to compare with.
    """
    path = Path(lock) if lock is not None else project_root() / LOCK_FILE
    try:
        data = path.read_bytes()
    except OSError:
        return f"no lock file ({path.name} not found)"
    pins = locked_versions(data.decode("utf-8", errors="replace"))
    differ = []
    for name, version in sorted(pins.items()):
        try:
            installed = metadata.version(name)
        except metadata.PackageNotFoundError:
            differ.append(f"{name} not installed (locked {version})")
            continue
        if installed.split("+")[0] != version.split("+")[0]:
            differ.append(f"{name} {installed} (locked {version})")
    head = f"{path.name} sha256 {sha256(data)[:12]}: {len(pins)} packages"
    if not differ:
        return f"{head}, all installed as locked"
    shown = ", ".join(differ[:5]) + (f", and {len(differ) - 5} more" if len(differ) > 5 else "")
    return f"{head}, {len(differ)} differ from the lock: {shown}"


def run_provenance() -> dict[str, str]:
    """Package versions, the lock file's status and the git revision of this run.

    Returns:
        ``{package: version}`` for :data:`PACKAGES`, then ``"python"``, ``"lock file"``
        (:func:`lock_status`) and ``"git revision"`` (with ``" (with uncommitted changes)"`` when
        the work tree differs from it).
    """
    info = {}
    for package in PACKAGES:
        try:
            info[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            info[package] = "not installed"
    info["python"] = sys.version.split()[0]
    info["lock file"] = lock_status()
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
