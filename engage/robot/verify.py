"""Checking a robot's state folder without changing it: ``engage robot verify``.

:func:`verify` reads everything and trusts nothing: the manifest and scenario checksums, every
event's checksum and sequence number, every snapshot's checksums -- and then replays the whole
event log from the start on a fresh learner, checking that each replayed answer equals the
logged one and that each stored snapshot equals the replayed learner at its event, array for
array. It takes no lock and writes nothing, so it may run beside ``engage serve``.

Example:
    >>> import tempfile, pathlib
    >>> from engage.robot import Learner
    >>> folder = pathlib.Path(tempfile.mkdtemp()) / "robot"
    >>> with Learner.create(folder, "random") as robot:
    ...     _ = robot.approach(day=1, time_h=9.0)
    >>> report = verify(folder)
    >>> report["events"], report["snapshots_checked"]
    (1, 0)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from engage.robot.codec import encode
from engage.robot.core import RobotCore
from engage.robot.events import EventLog, canonical_json
from engage.robot.learner import Learner
from engage.robot.state import SCHEMA_VERSION, read_manifest, read_snapshot, snapshot_folders
from engage.system.errors import StateError
from engage.world.scenario_file import place_from_text

__all__ = ["verify"]


def verify(folder: str | Path) -> dict[str, Any]:
    """Verify a state folder end to end (read-only).

    Returns:
        ``{"folder", "state_id", "strategy", "events", "snapshots_checked",
        "snapshots_of_older_schema", "torn_bytes", "trials"}``: snapshots written by an engage of
        an older schema are counted, not compared (their classes are that engage's).

    Raises:
        StateError: The first problem found, naming the file and what is wrong.
    """
    folder = Path(folder)
    manifest = read_manifest(folder)
    contents = EventLog(folder / "events.jsonl").read()
    snapshots = {}
    for path in snapshot_folders(folder):
        found = read_snapshot(path, manifest["state_id"])
        snapshots[found.seq] = found
    text = (folder / manifest["scenario_file"]).read_text()
    scenario = place_from_text(text, str(folder / manifest["scenario_file"]))
    core = RobotCore(manifest["strategy"], scenario, manifest["seed"])
    if max(snapshots, default=0) > len(contents.events):
        raise StateError(
            f"{folder / 'events.jsonl'}: holds {len(contents.events)} events but a snapshot "
            f"includes {max(snapshots)}: the event log was truncated"
        )
    older = 0
    for event in contents.events:
        Learner._replay(core, event, folder)
        snapshot = snapshots.get(event["seq"])
        if snapshot is not None and snapshot.schema_version < SCHEMA_VERSION:
            older += 1  # the classes of an older engage: not comparable, never decoded
        elif snapshot is not None:
            _same_state(core, snapshot.tree, snapshot.arrays, snapshot.path)
            if snapshot.last_crc32 != event["crc32"]:
                raise StateError(f"{snapshot.path}: does not belong to this event log")
    return {
        "folder": str(folder),
        "state_id": manifest["state_id"],
        "strategy": manifest["strategy"],
        "events": len(contents.events),
        "snapshots_checked": len(snapshots) - older,
        "snapshots_of_older_schema": older,
        "torn_bytes": contents.torn_bytes,
        "trials": core.n_learned,
    }


def _same_state(
    core: RobotCore, tree: dict[str, Any], arrays: dict[str, np.ndarray], path: Path
) -> None:
    replayed_tree, replayed_arrays = encode(core, {"scenario": core.scenario})
    if canonical_json(replayed_tree) != canonical_json(tree) or replayed_arrays.keys() != (
        arrays.keys()
    ):
        raise StateError(f"{path}: differs from the learner replayed from the event log")
    for name, values in replayed_arrays.items():
        if not np.array_equal(values, arrays[name], equal_nan=True):
            raise StateError(
                f"{path}: array {name} differs from the learner replayed from the event log"
            )
