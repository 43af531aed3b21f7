"""Time stamps in one form: UTC, ISO 8601, milliseconds."""

from __future__ import annotations

import re
from datetime import datetime, timedelta, timezone

import pytest

from engage.system.clock import utc_timestamp


def test_now_is_utc_to_the_millisecond_and_reads_back():
    stamp = utc_timestamp()
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}\+00:00", stamp)
    assert abs(datetime.fromisoformat(stamp) - datetime.now(timezone.utc)) < timedelta(seconds=5)


def test_an_aware_time_is_converted_and_a_naive_one_refused():
    london_summer = timezone(timedelta(hours=1))
    assert utc_timestamp(datetime(2027, 3, 28, 10, 15, 0, 123456, london_summer)) == (
        "2027-03-28T09:15:00.123+00:00"
    )
    with pytest.raises(ValueError, match="aware"):
        utc_timestamp(datetime(2027, 3, 28, 10, 15))


def test_stamps_sort_as_the_instants_they_name():
    plus_one = timezone(timedelta(hours=1))
    new_year_utc = utc_timestamp(datetime(2026, 12, 31, 23, 59, 59, tzinfo=timezone.utc))
    earlier = utc_timestamp(datetime(2027, 1, 1, 0, 30, tzinfo=plus_one))  # 23:30 UTC
    later = utc_timestamp(datetime(2027, 1, 1, 1, 30, tzinfo=plus_one))  # 00:30 UTC
    assert earlier < new_year_utc < later
