"""Declarative argument checks: what a valid count, number, range, pair or choice is, said once.

A function that takes a count, a level, a ``(low, high)`` pair or a name from a fixed set states
the constraint instead of writing the test (as scikit-learn's ``_param_validation`` does with
``Interval(Integral, 0, None)``)::

    n_boot = check("n_boot", n_boot, Integer(1))
    level = check("level", level, Real(0, 1, closed="neither"))
    low, high = check("bounds", bounds, Pair(Real()))
    interval = check("interval", interval, OneOf("expanded", "percentile"))

:func:`check` returns the value normalised (an ``int``, a ``float``, a ``tuple``) or raises one
line naming the field, the value (:func:`show`) and what is valid::

    n_boot = 0: must be an integer >= 1

The error type is the caller's (:class:`~engage.system.errors.ConfigError` by default;
``InputDataError`` for data, ``RequestError`` for a request, ``ValueError``), so the one wording
serves every layer. A boolean is never an integer or a number here, though Python says it is.

Example:
    >>> check("n_days", 60, Integer(1))
    60
    >>> check("level", 0.95, Real(0, 1, closed="neither"))
    0.95
    >>> check("port", 70000, Integer(0, 65535))
    Traceback (most recent call last):
    ...
    engage.system.errors.ConfigError: port = 70000: must be an integer in 0..65535
    >>> check("seed", True, Integer(0))
    Traceback (most recent call last):
    ...
    engage.system.errors.ConfigError: seed = True: must be an integer >= 0
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

import numpy as np

from engage.system.errors import ConfigError

__all__ = [
    "AnyOf",
    "Constraint",
    "Integer",
    "OneOf",
    "PORT",
    "PROBABILITY",
    "Pair",
    "Real",
    "check",
    "show",
]

T = TypeVar("T")

#: Integers with more digits than this are shown abbreviated in messages.
SHOWN_DIGITS = 20
#: The longest value a message shows before cutting it with "…".
SHOWN_CHARS = 120


def show(value: object) -> str:
    """``value`` as a one-line message shows it.

    Its ``repr``, with NumPy scalars as the Python number they hold (``12.5``, not
    ``np.float64(12.5)``), huge integers abbreviated (counted without converting them to text,
    which Python refuses beyond 4300 digits) and long values cut with "…".

    Example:
        >>> show(10**400), show(-(10**25) - 7), show([0.5, 2]), show("high")
        ('1000…000 (401 digits)', '-1000…007 (26 digits)', '[0.5, 2]', "'high'")
        >>> show(np.float64(12.5)), show(float("nan")), show(np.int64(3))
        ('12.5', 'nan', '3')
    """
    shown = _shown(value, depth=0)
    return shown if len(shown) <= SHOWN_CHARS else shown[: SHOWN_CHARS - 1] + "…"


def _shown(value: object, depth: int) -> str:
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, int) and not isinstance(value, bool):
        return _show_int(value)
    if isinstance(value, Mapping | list | tuple):
        if depth >= 3:
            return "{…}" if isinstance(value, Mapping) else "[…]"
        if isinstance(value, Mapping):
            items = [f"{k!r}: {_shown(v, depth + 1)}" for k, v in list(value.items())[:8]]
            more = ", …" if len(value) > 8 else ""
            return "{" + ", ".join(items) + more + "}"
        items = [_shown(v, depth + 1) for v in value[:8]]
        more = ", …" if len(value) > 8 else ""
        opening, closing = ("(", ")") if isinstance(value, tuple) else ("[", "]")
        return opening + ", ".join(items) + more + closing
    text = repr(value)
    return text if len(text) <= SHOWN_CHARS else text[: SHOWN_CHARS - 1] + "…"


def _show_int(value: int) -> str:
    """An integer as it is, or ``1000…000 (401 digits)`` beyond :data:`SHOWN_DIGITS` digits."""
    x = abs(value)
    if x < 10**SHOWN_DIGITS:
        return str(value)
    digits = int(x.bit_length() * math.log10(2))  # the count, or one less
    if 10**digits <= x:
        digits += 1
    head = x // 10 ** (digits - 4)
    sign = "-" if value < 0 else ""
    return f"{sign}{head}…{x % 1000:03d} ({digits} digits)"


class Constraint(Protocol):
    """What :func:`check` asks of a constraint."""

    def normalise(self, value: Any) -> Any:
        """``value`` in its normal form (an ``int``, a ``float``, a ``tuple``), or ``None``."""
        ...

    def describe(self) -> str:
        """What is valid, in words (``"an integer >= 1"``)."""
        ...


def _is_number(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


@dataclass(frozen=True)
class Integer:
    """An integer (a Python or NumPy integer, not a bool) in ``low..high``.

    Args:
        low: The smallest valid value (``None``: no lower bound).
        high: The largest valid value (``None``: no upper bound).
        allow_none: ``None`` is valid too (and returned as it is).
        what: What the value is, for messages (``"a port number"``; default ``"an integer"``).
    """

    low: int | None = None
    high: int | None = None
    allow_none: bool = False
    what: str = "an integer"

    def normalise(self, value: Any) -> int | None:
        """``int(value)`` if valid, else ``None``."""
        if not isinstance(value, numbers.Integral) or isinstance(value, bool | np.bool_):
            return None
        number = int(value)
        if self.low is not None and number < self.low:
            return None
        if self.high is not None and number > self.high:
            return None
        return number

    def describe(self) -> str:
        """``"an integer >= 1"``, ``"an integer in 0..65535"`` (``"... or None"``)."""
        if self.low is not None and self.high is not None:
            text = f"{self.what} in {self.low}..{self.high}"
        elif self.low is not None:
            text = f"{self.what} >= {self.low}"
        elif self.high is not None:
            text = f"{self.what} <= {self.high}"
        else:
            text = self.what
        return text + (" or None" if self.allow_none else "")


_BRACKETS = {"both": "[]", "left": "[)", "right": "(]", "neither": "()"}


@dataclass(frozen=True)
class Real:
    """A finite number (not a bool) in an interval.

    Args:
        low: The lower end (``None``: unbounded below).
        high: The upper end (``None``: unbounded above).
        closed: Which ends belong to the interval: ``"both"``, ``"left"``, ``"right"`` or
            ``"neither"``.
        finite: Refuse ``nan`` and infinities (default); with ``False`` an unbounded end admits
            its infinity.
        what: What the value is, for messages (``"a probability"``; default ``"a number"``).
    """

    low: float | None = None
    high: float | None = None
    closed: str = "both"
    finite: bool = True
    what: str = "a number"

    def __post_init__(self) -> None:
        if self.closed not in _BRACKETS:
            raise ValueError(f"closed = {self.closed!r}: one of {', '.join(_BRACKETS)}")

    def normalise(self, value: Any) -> float | None:
        """``float(value)`` if valid, else ``None``."""
        if not _is_number(value):
            return None
        try:
            x = float(value)
        except OverflowError:  # an integer beyond the float range
            return None
        if math.isnan(x) or (self.finite and math.isinf(x)):
            return None
        left, right = self.closed in ("both", "left"), self.closed in ("both", "right")
        if self.low is not None and (x < self.low or (x == self.low and not left)):
            return None
        if self.high is not None and (x > self.high or (x == self.high and not right)):
            return None
        return x

    def describe(self) -> str:
        """``"a number in [0, 1]"``, ``"a positive number"``, ``"a finite number"``."""
        low, high, what = self.low, self.high, self.what
        if low is not None and high is not None:
            brackets = _BRACKETS[self.closed]
            opening, closing = brackets[0], brackets[1]
            return f"{what} in {opening}{low:g}, {high:g}{closing}"
        if low == 0 and self.closed in ("neither", "right"):
            return what.replace("a ", "a positive ", 1)
        if low is not None:
            return f"{what} {'>=' if self.closed in ('both', 'left') else '>'} {low:g}"
        if high is not None:
            return f"{what} {'<=' if self.closed in ('both', 'right') else '<'} {high:g}"
        return what.replace("a ", "a finite ", 1) if self.finite else what


@dataclass(frozen=True)
class Pair:
    """A pair ``(low, high)`` whose members satisfy ``element``, in order.

    Args:
        element: The constraint of each member (default: any finite number).
        strict: ``low < high`` (default); ``False`` allows ``low == high``.
        ordered: The members are a range (default); ``False``: any two valid members (a shape).
    """

    element: Integer | Real = Real()
    strict: bool = True
    ordered: bool = True

    def normalise(self, value: Any) -> tuple[Any, Any] | None:
        """``(low, high)`` with each member normalised, if valid, else ``None``."""
        if isinstance(value, str | bytes | Mapping) or not isinstance(value, Sequence | np.ndarray):
            return None
        if len(value) != 2:
            return None
        low, high = (self.element.normalise(v) for v in value)
        if low is None or high is None:
            return None
        if self.ordered and (high < low or (self.strict and high == low)):
            return None
        return low, high

    def describe(self) -> str:
        """``"a pair (low, high) of numbers > 0 with low < high"``."""
        kind = self.element.describe()
        for article in ("an ", "a "):
            if kind.startswith(article):
                kind = kind[len(article) :]
                break
        kind = kind.replace("integer", "integers", 1).replace("number", "numbers", 1)
        if not self.ordered:
            return f"a pair of {kind}"
        order = "low < high" if self.strict else "low <= high"
        return f"a pair (low, high) of {kind} with {order}"


@dataclass(frozen=True)
class OneOf:
    """One of a fixed set of values (compared with ``==``)."""

    values: tuple[Any, ...]

    def __init__(self, *values: Any) -> None:
        object.__setattr__(self, "values", tuple(values))

    def normalise(self, value: Any) -> Any:
        """``value`` if it is one of :attr:`values`, else ``None``."""
        try:
            return value if value in self.values else None
        except TypeError:  # an unhashable or uncomparable value
            return None

    def describe(self) -> str:
        """``"one of 'expanded', 'percentile'"``."""
        return "one of " + ", ".join(repr(v) for v in self.values)


@dataclass(frozen=True)
class AnyOf:
    """A value that satisfies one of several constraints (the first that takes it normalises it)."""

    options: tuple[Any, ...]

    def __init__(self, *options: Any) -> None:
        object.__setattr__(self, "options", tuple(options))

    def normalise(self, value: Any) -> Any:
        """The first option's normal form of ``value``, or ``None``."""
        for option in self.options:
            normal = option.normalise(value)
            if normal is not None:
                return normal
        return None

    def describe(self) -> str:
        """``"a number >= 0 or 'srinivas'"``."""
        return " or ".join(
            option.describe().removeprefix("one of ")
            if isinstance(option, OneOf)
            else option.describe()
            for option in self.options
        )


#: A probability: a number in ``[0, 1]``.
PROBABILITY = Real(0, 1, what="a probability")
#: A TCP port (0: any free port).
PORT = Integer(0, 65535, what="a port number")


def check(
    name: str,
    value: Any,
    constraint: Constraint,
    *,
    error: type[Exception] = ConfigError,
    why: str = "",
    **error_fields: Any,
) -> Any:
    """``value`` normalised by ``constraint``, or ``error`` naming the field, the value, the rule.

    Args:
        name: The field as the user knows it (``"n_boot"``, ``"--port"``, ``"time_h"``).
        value: What was given.
        constraint: An :class:`Integer`, :class:`Real`, :class:`Pair`, :class:`OneOf` (or any
            object with ``normalise`` and ``describe``).
        error: The exception type to raise (called with the message, then ``error_fields``).
        why: Said after the rule, e.g. ``" (an interval needs two replicates)"``.
        **error_fields: Passed to ``error`` (``field="day"`` for a ``RequestError``).

    Returns:
        The normalised value (``None`` where :class:`Integer` allows it).

    Raises:
        error: ``"<name> = <value>: must be <what is valid><why>"``.
    """
    if value is None and getattr(constraint, "allow_none", False):
        return None
    normal = constraint.normalise(value)
    if normal is None:
        raise error(f"{name} = {show(value)}: must be {constraint.describe()}{why}", **error_fields)
    return normal
