"""The learner a real robot runs: a strategy in a crash-safe state folder.

A robot asks two questions and reports one answer, as in the paper's Algorithm 1:

* :meth:`Learner.position` -- "where should I wait now?" (line 4),
* :meth:`Learner.approach` -- "a person is here: how close should I approach?" (line 6),
* :meth:`Learner.outcome` -- "they engaged" or "they did not" (line 8), or
  :meth:`Learner.abandon` -- "they left before it was decided" (logged, not learned).

Every decision has an id (``pos-000017``, ``app-000018``), the probability (positions) or
density (distances) with which the policy chose it and the branch that chose it, as in the
simulator's trial logs; :meth:`Learner.trial_log` exports a log with exactly the simulator's
columns (:data:`engage.runs.simulation.LOG_COLUMNS`).

Durability. Each request that changes anything is appended to the event log and fsync'd
*before* its answer is returned (:mod:`engage.robot.events`); every ``snapshot_every`` events,
and after each end-of-day refit, the whole learner is snapshotted without pickle
(:mod:`engage.robot.codec`, :mod:`engage.robot.state`). :meth:`Learner.open` restores the newest
snapshot and replays the events after it, checking that every replayed answer equals the logged
one -- so the learner after a crash is the learner before it, bit for bit. A request may carry a
``request_id``: sent again (a client that timed out, a robot that restarted), it gets the first
answer back instead of a second decision.

Example:
    >>> import tempfile, pathlib
    >>> folder = pathlib.Path(tempfile.mkdtemp()) / "robot"
    >>> with Learner.create(folder, "paper-mixed", seed=1) as robot:
    ...     where = robot.position(day=1, time_h=9.0)
    ...     person = robot.approach(day=1, time_h=9.2)
    ...     _ = robot.outcome(person["decision_id"], success=True)
    >>> with Learner.open(folder) as robot:
    ...     robot.status()["trials"], robot.position(day=1, time_h=9.5)["decision_id"]
    (1, 'pos-000004')
"""

from __future__ import annotations

import copy
import math
import shutil
import uuid
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from engage.robot.codec import SnapshotError, decode, encode
from engage.robot.core import RobotCore
from engage.robot.events import EventLog, canonical_json
from engage.robot.state import (
    SCHEMA_VERSION,
    FolderLock,
    latest_snapshot,
    read_manifest,
    write_manifest,
    write_snapshot,
)
from engage.robot.traffic import Observed, Traffic, learn_traffic
from engage.runs.provenance import engage_version
from engage.runs.simulation import LOG_COLUMNS
from engage.strategies.base import Strategy
from engage.strategies.registry import parse_label
from engage.system.clock import utc_timestamp
from engage.system.errors import ConfigError, EngageError, RequestError, StateError
from engage.system.files import atomic_write, sha256
from engage.system.threads import single_threaded
from engage.system.validation import Integer, check
from engage.world.scenario_file import place_from_text, read_scenario_text

__all__ = ["DEFAULT_SNAPSHOT_EVERY", "Learner"]

#: Events between two snapshots (a restart replays at most this many).
DEFAULT_SNAPSHOT_EVERY = 500


class Learner:
    """A strategy, a scenario and a seed, living in a state folder.

    Create one with :meth:`create`, reopen it with :meth:`open` (which recovers after a crash).
    A writing learner holds the folder's lock; use it as a context manager, or :meth:`close` it.

    Attributes:
        folder: The state folder.
        core: The :class:`~engage.robot.core.RobotCore` answering requests.
        manifest: The folder's ``robot.json``.
        recovery: What :meth:`open` did (snapshot used, events replayed, a torn final record
            set aside).
    """

    def __init__(
        self,
        folder: Path,
        manifest: dict[str, Any],
        core: RobotCore,
        last_crc32: int | None,
        lock: FolderLock | None,
        recovery: dict[str, Any],
    ) -> None:
        self.folder = folder
        self.manifest = manifest
        self.core = core
        self.recovery = recovery
        self._last_crc32 = last_crc32
        self._lock = lock
        self._log = EventLog(folder / "events.jsonl")
        self._snapshot_seq = recovery.get("snapshot_seq", 0)
        self._snapshot_tried = self._snapshot_seq  # the event of the last try (failed or not)

    # -- creating and opening ------------------------------------------------------------
    @classmethod
    def create(
        cls,
        folder: str | Path,
        strategy: str,
        scenario: str | Path = "paper",
        seed: int = 0,
        snapshot_every: int = DEFAULT_SNAPSHOT_EVERY,
    ) -> Learner:
        """Initialise a new state folder and return its (locked) learner.

        Args:
            folder: A folder that does not exist yet, or an empty one.
            strategy: A study label (``engage strategies`` lists them).
            scenario: A built-in scenario name or a scenario TOML file (copied into the folder).
            seed: Root seed (an integer >= 0).
            snapshot_every: Events between snapshots (an integer >= 1).

        Raises:
            ConfigError: A bad label, scenario, seed or interval, or a folder in use; nothing
                is written.
        """
        folder = Path(folder)
        seed = check("seed", seed, Integer(0))
        snapshot_every = check("snapshot_every", snapshot_every, Integer(1))
        label = parse_label(strategy).format()
        text, name = read_scenario_text(scenario)
        world = place_from_text(text, name)
        RobotCore(label, world, seed)  # the strategy starts on this place, or raises
        if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
            what = "a file" if not folder.is_dir() else "a folder that is not empty"
            raise ConfigError(f"{folder}: is {what}; give a new folder for the robot's state")
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write(folder / "scenario.toml", text.encode())
        write_manifest(
            folder,
            {
                "state_id": uuid.uuid4().hex,
                "created": utc_timestamp(),
                "engage_version": engage_version(),
                "strategy": label,
                "scenario_name": world.name,
                "scenario_file": "scenario.toml",
                "scenario_sha256": sha256(text.encode()),
                "seed": seed,
                "snapshot_every": snapshot_every,
            },
        )
        return cls.open(folder)

    @classmethod
    def open(cls, folder: str | Path, read_only: bool = False, holder: str = "engage") -> Learner:
        """Open a state folder: the newest snapshot, then a replay of the events after it.

        Args:
            folder: The state folder.
            read_only: Take no lock and write nothing (``status``, ``export``, ``verify``; a
                torn final record is then only reported).
            holder: Who holds the lock, for the refusal message of a second writer.

        Raises:
            StateError: The folder is missing, foreign, damaged, of a newer schema, or locked by
                another process; nothing on disk is changed.
        """
        folder = Path(folder)
        manifest = read_manifest(folder)
        lock = None if read_only else FolderLock(folder, holder)
        if lock is not None:
            lock.acquire()
        try:
            return cls._recover(folder, manifest, lock, read_only)
        except BaseException:
            if lock is not None:
                lock.release()
            raise

    @classmethod
    def _recover(
        cls, folder: Path, manifest: dict[str, Any], lock: FolderLock | None, read_only: bool
    ) -> Learner:
        text = (folder / manifest["scenario_file"]).read_text()
        scenario = place_from_text(text, str(folder / manifest["scenario_file"]))
        if not read_only:  # a snapshot being written when the process died: never renamed
            for stale in (folder / "snapshots").glob(".tmp-*"):
                shutil.rmtree(stale, ignore_errors=True)
        log = EventLog(folder / "events.jsonl")
        contents = log.read()
        events = contents.events
        snapshot = latest_snapshot(folder, manifest["state_id"])
        recovery: dict[str, Any] = {"events": len(events), "snapshot_seq": 0, "replayed": 0}
        if snapshot is not None and snapshot.schema_version < SCHEMA_VERSION:
            recovery["snapshot_skipped"] = (
                f"{snapshot.path.name}: of schema {snapshot.schema_version} (an older engage); "
                "rebuilt by replaying the event log from the start"
            )
            snapshot = None
        if snapshot is not None:
            if snapshot.seq > len(events):
                raise StateError(
                    f"{folder / 'events.jsonl'}: holds {len(events)} events but snapshot "
                    f"{snapshot.path.name} includes {snapshot.seq}: the event log was truncated"
                )
            if snapshot.seq and events[snapshot.seq - 1]["crc32"] != snapshot.last_crc32:
                raise StateError(
                    f"{snapshot.path}: was taken after a different event {snapshot.seq} than "
                    f"the one in {folder / 'events.jsonl'}: snapshot and log do not belong together"
                )
            try:
                core = decode(snapshot.tree, snapshot.arrays, {"scenario": scenario})
            except (SnapshotError, KeyError, TypeError) as err:
                raise StateError(f"{snapshot.path}: cannot be restored ({err})") from None
            recovery["snapshot_seq"] = snapshot.seq
        else:
            core = RobotCore(manifest["strategy"], scenario, manifest["seed"])
        with single_threaded():
            for event in events[recovery["snapshot_seq"] :]:
                cls._replay(core, event, folder)
        recovery["replayed"] = len(events) - recovery["snapshot_seq"]
        if contents.torn_bytes:
            recovery["torn_bytes"] = contents.torn_bytes
            if not read_only:
                aside = log.set_aside_torn_tail(contents)
                recovery["torn_record_moved_to"] = str(aside)
                warnings.warn(
                    f"{folder / 'events.jsonl'}: the last record was incomplete "
                    f"({contents.torn_bytes} bytes; the process stopped while writing it, before "
                    f"answering); moved to {aside}",
                    RuntimeWarning,
                    stacklevel=3,
                )
        last_crc32 = events[-1]["crc32"] if events else None
        learner = cls(folder, manifest, core, last_crc32, lock, recovery)
        if not read_only and manifest.get("schema_version", SCHEMA_VERSION) < SCHEMA_VERSION:
            learner._upgrade()
        return learner

    def _upgrade(self) -> None:
        """Mark a folder of an older schema as this one's, with a snapshot in this schema.

        Its events are unchanged (they replay as they are); the snapshot spares the next open
        the replay from the start. The manifest is rewritten atomically, its other fields as
        they were.
        """
        old = self.manifest["schema_version"]
        body = {k: v for k, v in self.manifest.items() if k not in ("format", "schema_version")}
        if self.core.seq:
            self.snapshot()
        write_manifest(self.folder, body)
        self.manifest = read_manifest(self.folder)
        self.recovery["upgraded_from_schema"] = old

    @staticmethod
    def _replay(core: RobotCore, event: dict[str, Any], folder: Path) -> None:
        where = f"{folder / 'events.jsonl'}: event {event['seq']} ({event.get('kind')})"
        logged = event["answer"] if "at" in event["request"] else None
        try:
            answer = core.apply(event["kind"], event["request"], logged)
        except (EngageError, KeyError, TypeError) as err:
            raise StateError(f"{where} cannot be replayed: {err}") from None
        if canonical_json(answer) != canonical_json(event["answer"]):
            raise StateError(
                f"{where}: replaying it gives {canonical_json(answer)}, the log says "
                f"{canonical_json(event['answer'])} -- the state was written by another version "
                "of engage, or edited"
            )

    # -- requests ------------------------------------------------------------------------
    def position(
        self,
        day: int | None = None,
        time_h: float | None = None,
        request_id: str | None = None,
        at: str | None = None,
    ) -> dict[str, Any]:
        """Where to wait now (Alg. 1, line 4).

        A request is timed by ``day`` and ``time_h`` (a simulation's units) or by ``at``, a
        clock time stamp read in the site's time zone (:mod:`engage.robot.local_time`); a robot
        speaks one of the two.

        Args:
            day: The robot's day, from 1; never smaller than the last request's.
            time_h: Time of day in hours, inside the scenario's day.
            request_id: Optional idempotency key: the same key again returns this answer.
            at: An ISO 8601 time stamp (``2027-03-28T09:30:00+01:00``; without an offset:
                the site's local time) instead of ``day`` and ``time_h``.

        Returns:
            ``{"decision_id", "day", "time_h", "position" (from 1), "probability", "branch",
            "repeat"}`` (and the local ``at`` for a request by ``at``); ``probability`` is
            ``None`` where the policy has no closed form (Thompson sampling).

        Raises:
            RequestError: An invalid field or a day that goes backwards; nothing is changed.
        """
        fields = _without_none(at=at, day=day, time_h=time_h, request_id=request_id)
        return self.request("position", fields)

    def approach(
        self,
        day: int | None = None,
        time_h: float | None = None,
        position: int | None = None,
        request_id: str | None = None,
        at: str | None = None,
    ) -> dict[str, Any]:
        """How close to approach the person who is here (Alg. 1, line 6).

        Args:
            day: The robot's day (or ``at``, as for :meth:`position`).
            time_h: Time of day in hours.
            position: Where the robot stands (from 1) if not where it was last told to wait --
                an operator override, logged with ``position_branch = "override"``. Without it
                the last position decision of the day is used (one is made now if there is none).
            request_id: Optional idempotency key.
            at: A clock time stamp instead of ``day`` and ``time_h``.

        Returns:
            ``{"decision_id", "day", "time_h", "position", "distance_m", "density",
            "deterministic", "branch", "position_probability", "position_branch",
            "position_decision_id", "repeat"}``; ``density`` is ``None`` for a deterministic
            distance (``deterministic`` true) or where there is no closed form.
        """
        return self.request(
            "approach",
            _without_none(at=at, day=day, time_h=time_h, position=position, request_id=request_id),
        )

    def outcome(self, decision_id: str, success: bool) -> dict[str, Any]:
        """Learn from an approach's outcome (Alg. 1, line 8); the same answer again is a no-op.

        Raises:
            RequestError: An unknown id (404), an id answered differently or abandoned (409).
        """
        return self.request("outcome", {"decision_id": decision_id, "success": success})

    def abandon(self, decision_id: str) -> dict[str, Any]:
        """The person left before an outcome: logged, not learned; again is a no-op."""
        return self.request("abandon", {"decision_id": decision_id})

    def arrival(
        self,
        day: int | None = None,
        time_h: float | None = None,
        at: str | None = None,
        position: int | None = None,
        request_id: str | None = None,
    ) -> dict[str, Any]:
        """A person seen but not approached (the robot was busy): an arrival, not a trial.

        Every approach is an arrival too; :meth:`traffic` estimates the rate from both.

        Args:
            day: The robot's day (or ``at``).
            time_h: Time of day in hours.
            at: A clock time stamp instead of ``day`` and ``time_h``.
            position: Where the robot waits (default: where it was last told to).
            request_id: Optional idempotency key.

        Returns:
            ``{"arrival" (its number), "day", "time_h", "position", "repeat"}``.
        """
        fields = _without_none(
            at=at, day=day, time_h=time_h, position=position, request_id=request_id
        )
        return self.request("arrival", fields)

    def close_day(self, day: int | None = None, at: str | None = None) -> dict[str, Any]:
        """The site has closed: run the day's end-of-day work (refits) and snapshot now.

        Requests of that day are refused afterwards; closing a closed day again is a no-op.
        """
        return self.request("close_day", _without_none(day=day, at=at))

    def traffic(self) -> Traffic:
        """The arrival rate learned from the robot's people (:mod:`engage.robot.traffic`)."""
        return learn_traffic(Observed.from_core(self.core))

    def request(self, kind: str, request: dict[str, Any]) -> dict[str, Any]:
        """Apply one request, log it durably, then answer it.

        If the event cannot be written (a full disk), the learner is restored from the folder
        and :class:`StateError` is raised: the request was not applied.
        """
        if self._lock is None:
            raise StateError(f"{self.folder}: opened read-only; requests need Learner.open()")
        days_ended = len(self.core.end_days)
        try:
            answer = self.core.apply(kind, dict(request))
        except RequestError:
            raise  # refused before anything changed
        except Exception:
            self._reload()  # failed halfway: back to what the folder holds
            raise
        if answer["repeat"]:
            return answer
        event = {"seq": self.core.seq, "kind": kind, "request": request, "answer": answer}
        try:
            self._last_crc32 = self._log.append(event)
        except StateError:
            self._reload()
            raise
        refitted = len(self.core.end_days) > days_ended
        if refitted or self.core.seq - self._snapshot_tried >= int(self.manifest["snapshot_every"]):
            self.snapshot()
        return answer

    def snapshot(self) -> None:
        """Snapshot the learner as it stands; a failure to write one is a warning, not an error.

        Written in the request that triggers it (every ``snapshot_every`` events, and after each
        day's end-of-day work): writing it in a background thread was measured slower, since
        encoding holds the interpreter lock the next requests need (docs/performance.md). After
        a failure (a full disk) the next try is ``snapshot_every`` events later (or at the next
        day's end), not at every request: each try encodes the whole learner, and warns.
        """
        self._snapshot_tried = self.core.seq
        tree, arrays = encode(self.core, {"scenario": self.core.scenario})
        try:
            write_snapshot(
                self.folder,
                self.manifest["state_id"],
                self.core.seq,
                self._last_crc32,
                tree,
                arrays,
            )
        except OSError as err:
            warnings.warn(
                f"{self.folder}: could not write a snapshot ({err})", RuntimeWarning, stacklevel=2
            )
            return
        self._snapshot_seq = self.core.seq

    def _reload(self) -> None:
        fresh = Learner._recover(self.folder, self.manifest, self._lock, read_only=True)
        self.core, self._last_crc32 = fresh.core, fresh._last_crc32

    # -- views ---------------------------------------------------------------------------
    def model_view(self) -> Strategy:
        """A copy of the strategy as it stands, for looking at (posteriors, plots).

        Never evaluate the live strategy outside a request: predictions fill its grid caches
        (and may evict the one it decides with), so the live learner would no longer be the
        one a replay of the event log rebuilds. The copy is made once per event.
        """
        cached = getattr(self, "_view", None)
        if cached is None or cached[0] != self.core.seq:
            cached = (self.core.seq, copy.deepcopy(self.core.strategy))
            self._view = cached
        return cached[1]

    def status(self) -> dict[str, Any]:
        """Trials, pending decisions, days, model version, strategy (JSON-compatible)."""
        core = self.core
        decisions = [core.decisions[d] for d in core.approach_order]
        days = 0
        if core.day is not None:
            assert core.first_day is not None  # set with the first day
            days = core.day - core.first_day + 1
        return {
            "folder": str(self.folder),
            "state_id": self.manifest["state_id"],
            "strategy": self.manifest["strategy"],
            "scenario": self.manifest["scenario_name"],
            "seed": self.manifest["seed"],
            "day": core.day,
            "first_day": core.first_day,
            "days": days,
            "events": core.seq,
            "position_decisions": core.n_position_decisions,
            "approaches": len(decisions),
            "trials": core.n_learned,
            "successes": core.n_successes,
            "success_rate": core.n_successes / core.n_learned if core.n_learned else None,
            "abandoned": sum(d["status"] == "abandoned" for d in decisions),
            "pending": core.pending(),
            "model_version": core.model_version,
            "snapshot_seq": self._snapshot_seq,
            "recovery": self.recovery,
        }

    def trial_log(self) -> pd.DataFrame:
        """The learned trials as a simulator trial log (``engage.runs.simulation.LOG_COLUMNS``).

        One row per approach with an outcome, in the order of the approaches; ``replicate`` is
        0, ``trial`` counts from 0, ``p_true`` is NaN (a robot does not know the truth).
        """
        core = self.core
        rows = [
            core.decisions[d]
            for d in core.approach_order
            if core.decisions[d]["status"] in ("success", "failure")
        ]
        frame = pd.DataFrame(
            {
                "replicate": np.zeros(len(rows), np.int64),
                "day": np.array([r["day"] for r in rows], np.int64),
                "trial": np.arange(len(rows), dtype=np.int64),
                "time_h": np.array([r["time_h"] for r in rows], float),
                "position": np.array([r["position"] for r in rows], np.int64),
                "distance_m": np.array([r["distance_m"] for r in rows], float),
                "success": np.array([r["status"] == "success" for r in rows], bool),
                "p_true": np.full(len(rows), math.nan),
                "strategy": pd.Categorical([core.strategy.name] * len(rows)),
                "position_prob": np.array([r["position_prob"] for r in rows], float),
                "distance_density": np.array([r["density"] for r in rows], float),
                "position_branch": pd.Categorical([r["position_branch"] for r in rows]),
                "distance_branch": pd.Categorical([r["branch"] for r in rows]),
            }
        )
        return frame[list(LOG_COLUMNS)]

    def close(self) -> None:
        """Close the event log and release the lock (idempotent)."""
        self._log.close()
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def __enter__(self) -> Learner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _without_none(**fields: Any) -> dict[str, Any]:
    return {k: v for k, v in fields.items() if v is not None}
