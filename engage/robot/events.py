"""The append-only event log of a robot's learner: one checksummed JSON line per request.

Every request that changes the learner (a position or approach decision, an outcome, an
abandonment) is appended to ``events.jsonl`` with its answer *before* the answer is returned:
the line is written with one ``write`` and made durable with ``fsync``. A line is

``{"seq": 17, "at": "2026-12-16T09:30:00.123456+00:00", "kind": "approach",
"request": {...}, "answer": {...}, "crc32": 1234567890}``

where ``seq`` counts events from 1 and ``crc32`` is the CRC-32 of the line's canonical JSON
without the ``crc32`` field (sorted keys, no spaces). Reading checks every line: valid JSON, the
checksum, and ``seq`` following on from the line before. Wall-clock times (``at``) are recorded,
never used to decide anything, so a replay gives the same answers.

A crash can interrupt only the last ``write``: a final line without its newline was never
acknowledged (the answer is returned only after the ``fsync``), so :meth:`EventLog.read` reports
it as a *torn tail* instead of failing, and :meth:`EventLog.set_aside_torn_tail` moves its bytes
to ``events.torn-<offset>.jsonl`` (nothing is deleted). Any other damage -- a bad checksum, a
malformed line, a gap in ``seq`` -- is an :class:`~engage.system.errors.StateError` naming the line.

Example:
    >>> import pathlib, tempfile
    >>> log = EventLog(pathlib.Path(tempfile.mkdtemp()) / "events.jsonl")
    >>> crc = log.append({"seq": 1, "kind": "abandon", "request": {}, "answer": {}})
    >>> [e["kind"] for e in log.read().events]
    ['abandon']
"""

from __future__ import annotations

import json
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from engage.system.clock import utc_timestamp
from engage.system.errors import StateError
from engage.system.files import AppendOnlyFile, atomic_write, truncate_file

__all__ = ["EventLog", "LogContents", "canonical_json", "checksum"]


def canonical_json(value: Any) -> str:
    """``value`` as compact JSON with sorted keys (strict: no NaN or infinity literals)."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def checksum(record: dict[str, Any]) -> int:
    """CRC-32 of ``record``'s canonical JSON, ignoring any ``crc32`` field."""
    body = {k: v for k, v in record.items() if k != "crc32"}
    return zlib.crc32(canonical_json(body).encode())


@dataclass(frozen=True)
class LogContents:
    """What :meth:`EventLog.read` found.

    Args:
        events: The complete, verified events, in order.
        good_bytes: Length of the file's verified prefix (the complete lines).
        torn_bytes: Length of an unacknowledged final fragment after it (0 if none).
    """

    events: list[dict[str, Any]]
    good_bytes: int
    torn_bytes: int


class EventLog:
    """An append-only, fsync'd, checksummed JSON-lines file.

    Args:
        path: The log file (created on the first append).
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file = AppendOnlyFile(self.path)

    def append(self, record: dict[str, Any]) -> int:
        """Write ``record`` (plus ``at`` and ``crc32``) as one line, flush and fsync it.

        Returns:
            The record's ``crc32``.

        Raises:
            StateError: The write failed (disk full, permissions); the file is left as it was.
        """
        record = dict(record)
        record.setdefault("at", utc_timestamp())
        record["crc32"] = checksum(record)
        line = (canonical_json(record) + "\n").encode()
        try:
            self._file.append(line)
        except OSError as err:
            raise StateError(
                f"{self.path}: could not append event {record.get('seq')}: {err}"
            ) from None
        return record["crc32"]

    def close(self) -> None:
        """Close the file descriptor (appending reopens it)."""
        self._file.close()

    def read(self) -> LogContents:
        """Read and verify every line.

        Raises:
            StateError: A complete line is not valid JSON, fails its checksum, or breaks the
                ``seq`` sequence; the message names the line number.
        """
        if not self.path.exists():
            return LogContents([], 0, 0)
        data = self.path.read_bytes()
        end = data.rfind(b"\n") + 1
        events: list[dict[str, Any]] = []
        for number, raw in enumerate(data[:end].splitlines(), start=1):
            events.append(self._verify(raw, number, len(events) + 1))
        return LogContents(events, end, len(data) - end)

    def _verify(self, raw: bytes, number: int, expected_seq: int) -> dict[str, Any]:
        where = f"{self.path}: line {number}"
        try:
            record = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise StateError(f"{where} is not valid JSON: the event log is damaged") from None
        if not isinstance(record, dict) or not isinstance(record.get("crc32"), int):
            raise StateError(f"{where} has no crc32 checksum: the event log is damaged")
        if checksum(record) != record["crc32"]:
            raise StateError(
                f"{where} fails its checksum (crc32 {checksum(record)} != {record['crc32']}): "
                "the event log is damaged"
            )
        if record.get("seq") != expected_seq:
            raise StateError(
                f"{where} has seq = {record.get('seq')!r}, expected {expected_seq}: events are "
                "missing or out of order"
            )
        return record

    def set_aside_torn_tail(self, contents: LogContents) -> Path | None:
        """Move an unacknowledged final fragment to ``events.torn-<offset>.jsonl``.

        Returns:
            The file the fragment was moved to, or ``None`` if there was none.
        """
        if not contents.torn_bytes:
            return None
        with open(self.path, "rb") as f:
            f.seek(contents.good_bytes)
            fragment = f.read()
        aside = self.path.with_name(f"events.torn-{contents.good_bytes}.jsonl")
        atomic_write(aside, fragment)
        truncate_file(self.path, contents.good_bytes)
        return aside
