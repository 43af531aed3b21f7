"""A robot's clock: an ISO 8601 time stamp read in its site's time zone, as a day and an hour.

A robot on a real site knows the time, not the simulator's day number. A request may carry
``at``, an ISO 8601 time stamp: with an offset (``2027-03-28T10:15:00+01:00``, ``...Z``), it is
an instant; without one (``2027-03-28T10:15:00``) it is read as the site's local wall time. The
instant is converted to the site's zone (:attr:`engage.world.scenario.Place.zone`, IANA, with its
daylight-saving rules), and gives

- ``day``: the local date counted from the robot's first clock request's local date, which is
  day 1 (the next date is day 2, whatever was open in between: a closed day is a day without
  requests);
- ``time_h``: the local clock hour, ``h + m / 60 + s / 3600`` (10:15 is 10.25).

A local wall time that does not exist (the hour the clocks skip in spring) is refused; one that
occurs twice (the hour repeated in autumn) is read as its first occurrence (``fold = 0``) --
send an offset to say which. The conversion uses the site's zone only, never the machine's, and
the event log keeps both the stamp as sent and what it mapped to (:mod:`engage.robot.learner`),
so a replay does not depend on the machine or on a later time-zone database.

Example:
    >>> from zoneinfo import ZoneInfo
    >>> london = ZoneInfo("Europe/London")
    >>> moment = read_at("2027-03-28T10:15:00+01:00", london)
    >>> moment.isoformat(), clock_hour(moment)
    ('2027-03-28T10:15:00+01:00', 10.25)
    >>> day_number(moment.date(), first=date(2027, 3, 27))
    2
"""

from __future__ import annotations

from datetime import date, datetime, timezone
from zoneinfo import ZoneInfo

from engage.system.errors import RequestError
from engage.system.validation import show

__all__ = ["clock_hour", "day_number", "local_date", "opening_hours", "read_at"]


def read_at(text: object, zone: ZoneInfo, field: str = "at") -> datetime:
    """The moment of an ISO 8601 stamp, as an aware datetime in ``zone``.

    Args:
        text: The stamp (a string).
        zone: The site's time zone.
        field: The request field, for messages.

    Raises:
        RequestError: Not a string, not ISO 8601, or a local wall time that does not exist in
            ``zone`` (the clocks went forward); the message names the field and the zone.
    """
    if not isinstance(text, str):
        raise RequestError(
            f"{field} = {show(text)}: must be an ISO 8601 time stamp such as "
            "'2027-03-28T10:15:00+01:00'",
            field=field,
        )
    try:
        moment = datetime.fromisoformat(text)
    except ValueError:
        raise RequestError(
            f"{field} = {show(text)}: not an ISO 8601 time stamp (e.g. '2027-03-28T10:15:00+01:00',"
            f" or without an offset for {zone.key} time)",
            field=field,
        ) from None
    if moment.utcoffset() is not None:
        return moment.astimezone(zone)
    local = moment.replace(tzinfo=zone, fold=0)
    if local.astimezone(timezone.utc).astimezone(zone).replace(tzinfo=None) != moment:
        raise RequestError(
            f"{field} = {show(text)}: {moment:%H:%M} does not exist on {moment:%Y-%m-%d} in "
            f"{zone.key} (the clocks went forward); send the time with its offset",
            field=field,
        )
    return local


def clock_hour(moment: datetime) -> float:
    """The local clock hour of ``moment``: ``h + m / 60 + (s + us / 1e6) / 3600``."""
    return moment.hour + moment.minute / 60 + (moment.second + moment.microsecond / 1e6) / 3600


def local_date(moment: datetime) -> date:
    """The local date of ``moment`` (in the zone it carries)."""
    return moment.date()


def day_number(today: date, first: date) -> int:
    """The robot's day of ``today`` when ``first`` was day 1 (calendar days, closed ones too)."""
    return today.toordinal() - first.toordinal() + 1


def opening_hours(time_bounds_h: tuple[float, float]) -> str:
    """``"10:00-22:00"``: opening hours as a person reads them."""
    return "-".join(_hhmm(h) for h in time_bounds_h)


def _hhmm(hours: float) -> str:
    minutes = round(hours * 60)
    return f"{minutes // 60:02d}:{minutes % 60:02d}"
