"""The declarative argument checks: what each constraint takes, refuses, and says."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engage.system.errors import ConfigError, InputDataError, RequestError
from engage.system.validation import (
    PORT,
    PROBABILITY,
    AnyOf,
    Integer,
    OneOf,
    Pair,
    Real,
    check,
    show,
)


@pytest.mark.parametrize(
    ("constraint", "good", "bad"),
    [
        (Integer(1), [1, 7, np.int64(3), 10**30],
         [0, -1, 2.5, True, np.bool_(True), "3", None, 1.0]),
        (Integer(0, 3), [0, 3], [-1, 4]),
        (Integer(1, allow_none=True), [None, 2], [0]),
        (Real(), [0, -1.5, np.float64(2.0), 10**5], [math.nan, math.inf, True, "1", None, 10**400]),
        (Real(0, 1, closed="neither"), [0.5, 1e-300], [0, 1, 1.5]),
        (Real(0, closed="neither"), [1e-9, 7], [0, -1]),
        (Real(0), [0, 3], [-1e-12]),
        (PROBABILITY, [0, 1, 0.3], [1.0000001, -0.1]),
        (Pair(Real()), [(0, 1), [0.0, 12.0], np.array([1.0, 2.0])],
         [(1, 1), (2, 1), (1,), "ab", {0: 1}, (0, math.nan)]),
        (Pair(Integer(1), strict=False), [(1, 1), (2, 6)], [(0, 1), (3, 2), (1.5, 2)]),
        (Pair(Integer(2), ordered=False), [(7, 6), (2, 2)], [(1, 6), (7,)]),
        (OneOf("a", "b"), ["a", "b"], ["c", None, ["a"]]),
        (AnyOf(Real(0), OneOf("srinivas")), [0, 2.5, "srinivas"], [-1, "other", math.nan]),
    ],
)  # fmt: skip
def test_each_constraint_takes_what_it_describes_and_nothing_else(constraint, good, bad):
    for value in good:
        normal = check("x", value, constraint)
        sequence = isinstance(value, list | tuple | np.ndarray)
        assert normal == (tuple(value) if sequence else value)
    for value in bad:
        with pytest.raises(ConfigError, match=r"^x = .*: must be "):
            check("x", value, constraint)


def test_normal_forms_are_python_numbers_and_tuples():
    assert type(check("n", np.int64(3), Integer(1))) is int
    assert type(check("x", np.float32(0.5), Real())) is float
    assert check("bounds", [0, 12], Pair(Real())) == (0.0, 12.0)


@pytest.mark.parametrize(
    ("constraint", "words"),
    [
        (Integer(1), "an integer >= 1"),
        (Integer(0, 65535), "an integer in 0..65535"),
        (PORT, "a port number in 0..65535"),
        (Integer(1, allow_none=True), "an integer >= 1 or None"),
        (Real(), "a finite number"),
        (Real(0), "a number >= 0"),
        (Real(0, closed="neither"), "a positive number"),
        (Real(1, closed="neither"), "a number > 1"),
        (Real(0, 1, closed="neither"), "a number in (0, 1)"),
        (PROBABILITY, "a probability in [0, 1]"),
        (Pair(Real()), "a pair (low, high) of finite numbers with low < high"),
        (Pair(Real(0, closed="neither"), strict=False),
         "a pair (low, high) of positive numbers with low <= high"),
        (Pair(Integer(2), ordered=False), "a pair of integers >= 2"),
        (OneOf("expanded", "percentile"), "one of 'expanded', 'percentile'"),
        (AnyOf(Real(0), OneOf("srinivas")), "a number >= 0 or 'srinivas'"),
    ],
)  # fmt: skip
def test_the_rules_read_as_words(constraint, words):
    assert constraint.describe() == words


def test_the_error_is_the_callers_type_with_its_fields_and_reason():
    with pytest.raises(InputDataError, match=r"^last_day = 3: must be an integer >= 4 \(why\)$"):
        check("last_day", 3, Integer(4), error=InputDataError, why=" (why)")
    with pytest.raises(RequestError) as info:
        check("day", 0, Integer(1), error=RequestError, field="day")
    assert info.value.field == "day" and str(info.value) == "day = 0: must be an integer >= 1"
    with pytest.raises(ValueError, match="seed = -1"):
        check("seed", -1, Integer(0), error=ValueError)


def test_values_are_shown_as_a_person_reads_them():
    assert show(np.float64(12.5)) == "12.5" and show(np.int64(3)) == "3"
    assert show(float("nan")) == "nan" and show("high") == "'high'"
    assert show(10**400) == "1000…000 (401 digits)"
    assert show(-(10**25) - 7) == "-1000…007 (26 digits)"
    assert show((0.5, 2)) == "(0.5, 2)" and show([0.5, 2]) == "[0.5, 2]"
    assert show(list(range(20))).endswith(", …]")
    assert len(show("x" * 500)) == 120


def test_a_constraint_with_an_unknown_closure_is_refused():
    with pytest.raises(ValueError, match="closed"):
        Real(0, 1, closed="half")
