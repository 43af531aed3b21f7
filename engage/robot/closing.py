"""End of day at closing time: the server closes the robot's day itself, by the wall clock.

A robot that speaks clock time (its requests carry ``at``) has a site with opening hours. After
the site closes, :class:`ClosingWatcher` -- a daemon thread of ``engage serve`` -- sends the
learner a ``close_day`` request for the robot's current day: the strategy's end-of-day work (the
``fitted`` preset's refits) runs then, and a snapshot is written, so the first request of the
next morning is as fast as any other. The request is an event of the log like any other, so a
replay closes the day at the same point. A site with irregular hours sends ``POST /close-day``
itself; a robot that speaks day and time_h (a simulation) closes a day by its next day's first
request, as the simulator does, or by ``POST /close-day``.

Example:
    >>> from datetime import datetime, timezone
    >>> from zoneinfo import ZoneInfo
    >>> closing_time("2027-03-28", 1, (10.0, 22.0), ZoneInfo("Europe/London")).isoformat()
    '2027-03-28T22:00:00+01:00'
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable
from datetime import date, datetime, time, timedelta, timezone
from zoneinfo import ZoneInfo

from engage.robot.learner import Learner
from engage.system.errors import EngageError

__all__ = ["ClosingWatcher", "closing_time"]


def closing_time(
    first_date: str, day: int, time_bounds_h: tuple[float, float], zone: ZoneInfo
) -> datetime:
    """The instant the site closes on the robot's day ``day`` (day 1 is ``first_date``)."""
    local = date.fromisoformat(first_date) + timedelta(days=day - 1)
    minutes = round(time_bounds_h[1] * 60)
    if minutes >= 24 * 60:  # open until midnight: the next date's 00:00
        return datetime.combine(local + timedelta(days=1), time(0), tzinfo=zone)
    return datetime.combine(local, time(minutes // 60, minutes % 60), tzinfo=zone)


class ClosingWatcher:
    """Closes the learner's current day once its site has closed (clock-time robots only).

    Args:
        learner: The served learner.
        lock: The lock every request to the learner takes (the watcher's request takes it too).
        clock: The wall clock (an aware datetime; tests pass their own).
        poll_s: Seconds between two looks at the clock.
    """

    def __init__(
        self,
        learner: Learner,
        lock: threading.Lock,
        clock: Callable[[], datetime] | None = None,
        poll_s: float = 30.0,
    ) -> None:
        self.learner = learner
        self.lock = lock
        self.clock = clock or (lambda: datetime.now(timezone.utc))
        self.poll_s = poll_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.closed: list[int] = []

    def due(self, now: datetime) -> int | None:
        """The day to close at ``now``, if any: the current day of a clock robot, after hours."""
        core = self.learner.core
        if not core.clock or core.day is None or core.first_date is None:
            return None
        if core.day in core.closed or (
            core.ended_through is not None and core.day <= core.ended_through
        ):
            return None
        scenario = core.scenario
        if now < closing_time(core.first_date, core.day, scenario.time_bounds_h, scenario.zone):
            return None
        return core.day

    def run_once(self) -> int | None:
        """Close the current day if it is due; returns the day closed (``None``: none)."""
        with self.lock:
            day = self.due(self.clock())
            if day is None:
                return None
            try:
                self.learner.request("close_day", {"day": day})
            except EngageError as err:  # a full disk: said, and tried again at the next look
                print(f"engage serve: could not close day {day}: {err}", file=sys.stderr)
                return None
        self.closed.append(day)
        return day

    def start(self) -> None:
        """Look at the clock every ``poll_s`` seconds, in a daemon thread, until :meth:`stop`."""
        if self._thread is not None:
            return
        self._stop.clear()

        def watch() -> None:
            while not self._stop.wait(self.poll_s):
                self.run_once()

        self._thread = threading.Thread(target=watch, name="engage closing watcher", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop looking (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
