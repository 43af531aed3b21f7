"""The event log: fsync'd checksummed lines; damage named by line; a torn tail kept aside."""

from __future__ import annotations

import json

import pytest

from engage.robot.events import EventLog, canonical_json, checksum
from engage.system.errors import StateError


def _log(tmp_path, n=3):
    log = EventLog(tmp_path / "events.jsonl")
    for seq in range(1, n + 1):
        log.append({"seq": seq, "kind": "abandon", "request": {"k": seq}, "answer": {}})
    log.close()
    return log


def test_lines_are_checksummed_canonical_json(tmp_path):
    log = _log(tmp_path)
    contents = log.read()
    assert [e["seq"] for e in contents.events] == [1, 2, 3]
    assert contents.torn_bytes == 0 and contents.good_bytes == log.path.stat().st_size
    for line, event in zip(log.path.read_text().splitlines(), contents.events, strict=True):
        assert line == canonical_json(event) and event["crc32"] == checksum(event)
        assert "at" in event  # wall-clock time, recorded but never used to decide


def test_strict_json_only(tmp_path):
    log = EventLog(tmp_path / "events.jsonl")
    with pytest.raises(ValueError):
        log.append({"seq": 1, "answer": {"x": float("nan")}})
    assert not log.path.exists() or log.path.read_bytes() == b""


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda lines: lines[:1] + lines[2:], "line 2 has seq = 3, expected 2"),
        (lambda lines: [lines[0], lines[0], *lines[1:]], "line 2 has seq = 1, expected 2"),
        (
            lambda lines: [lines[0].replace('"k":1', '"k":7'), *lines[1:]],
            "line 1 fails its checksum",
        ),
        (lambda lines: [lines[0][:-9], *lines[1:]], "line 1 is not valid JSON"),
        (lambda lines: [json.dumps({"seq": 1}), *lines[1:]], "line 1 has no crc32"),
    ],
)
def test_damage_is_named_by_line(tmp_path, edit, message):
    log = _log(tmp_path)
    lines = log.path.read_text().splitlines()
    log.path.write_text("\n".join(edit(lines)) + "\n")
    with pytest.raises(StateError, match=message):
        log.read()


def test_a_torn_tail_is_reported_then_set_aside(tmp_path):
    log = _log(tmp_path)
    whole = log.path.read_bytes()
    log.path.write_bytes(whole + b'{"seq":4,"kind":"abandon","req')
    contents = log.read()
    assert len(contents.events) == 3 and contents.torn_bytes == 30
    aside = log.set_aside_torn_tail(contents)
    assert aside.name == f"events.torn-{len(whole)}.jsonl" and aside.read_bytes().startswith(
        b'{"seq":4'
    )
    assert log.path.read_bytes() == whole and log.set_aside_torn_tail(log.read()) is None
