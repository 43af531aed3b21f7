"""Timestamps, in one form: UTC, ISO 8601, to the millisecond.

Every time engage writes down when something happened -- a study's manifest, a robot's event log
and state, a notebook's run, the report's front page -- it is :func:`utc_timestamp`: the same
instant reads the same on every machine, whatever its time zone, and sorts as text.
:func:`datetime.datetime.fromisoformat` reads it back on every Python engage supports.

Example:
    >>> import datetime
    >>> stamp = utc_timestamp()
    >>> stamp.endswith("+00:00"), len(stamp)
    (True, 29)
    >>> datetime.datetime.fromisoformat(stamp).utcoffset()
    datetime.timedelta(0)
"""

from __future__ import annotations

from datetime import datetime, timezone

__all__ = ["utc_timestamp"]


def utc_timestamp(when: datetime | None = None) -> str:
    """``when`` (default: now) as ``YYYY-MM-DDTHH:MM:SS.mmm+00:00``.

    Args:
        when: An aware datetime (converted to UTC); ``None`` for the current time.

    Raises:
        ValueError: ``when`` is naive (its zone would be a guess).

    Example:
        >>> from datetime import timedelta
        >>> utc_timestamp(datetime(2027, 3, 28, 10, 15, tzinfo=timezone(timedelta(hours=1))))
        '2027-03-28T09:15:00.000+00:00'
    """
    if when is None:
        when = datetime.now(timezone.utc)
    elif when.utcoffset() is None:
        raise ValueError(f"when = {when!r}: give an aware datetime (with its time zone)")
    return when.astimezone(timezone.utc).isoformat(timespec="milliseconds")
