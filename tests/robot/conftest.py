"""Shared helpers of the robot tests: a second scenario and a digest of a state folder."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from other_world import OTHER_WORLD_TOML

#: The second world of the whole suite (tests/other_world.py).
OTHER_WORLD = OTHER_WORLD_TOML


def _digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture
def other_world(tmp_path: Path) -> Path:
    """A scenario file of :data:`OTHER_WORLD`."""
    path = tmp_path / "other.toml"
    path.write_text(OTHER_WORLD)
    return path


@pytest.fixture
def digest():
    """``digest(folder)``: SHA-256 of every file under it, by relative path (nothing changed?)."""
    return _digest
