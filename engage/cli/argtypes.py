"""argparse value types shared by the ``engage`` command and its sub-commands.

Each type turns a bad value into an :class:`argparse.ArgumentTypeError` with a one-line message
naming the value and what is valid; the command's parser reports it with exit status 2.

Example:
    >>> int_at_least(1)("3")
    3
    >>> int_at_least(1)("0")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: '0': must be an integer >= 1
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import TYPE_CHECKING

from engage.system.errors import ConfigError
from engage.system.validation import PORT, Integer, Real

if TYPE_CHECKING:
    from engage.world.scenario import Scenario, Site

__all__ = [
    "PORT_TYPE",
    "hours",
    "int_at_least",
    "integer",
    "number",
    "outcome",
    "place_option",
    "scenario_option",
]

_ANY_INTEGER, _ANY_NUMBER = Integer(), Real()


def integer(constraint: Integer = _ANY_INTEGER) -> Callable[[str], int]:
    """An argparse type: an integer satisfying ``constraint``, a one-line error otherwise.

    Example:
        >>> integer(PORT)("70000")
        Traceback (most recent call last):
        ...
        argparse.ArgumentTypeError: '70000': must be a port number in 0..65535
    """

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        normal = constraint.normalise(value)
        if normal is None:
            raise argparse.ArgumentTypeError(f"{text!r}: must be {constraint.describe()}")
        return normal

    return parse


def int_at_least(minimum: int) -> Callable[[str], int]:
    """An argparse type: an integer ``>= minimum`` (``integer(Integer(minimum))``)."""
    return integer(Integer(minimum))


def number(constraint: Real = _ANY_NUMBER, example: str = "") -> Callable[[str], float]:
    """An argparse type: a number satisfying ``constraint``, a one-line error otherwise.

    Args:
        constraint: What is valid.
        example: Said after the rule in the message (``", e.g. 0.95"``).

    Example:
        >>> number(Real(0, closed="neither"))("0")
        Traceback (most recent call last):
        ...
        argparse.ArgumentTypeError: '0': must be a positive number
    """

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r}: must be {constraint.describe()}{example}"
            ) from None
        normal = constraint.normalise(value)
        if normal is None:
            raise argparse.ArgumentTypeError(f"{text!r}: must be {constraint.describe()}{example}")
        return normal

    return parse


#: ``--port``: a TCP port (0: any free port).
PORT_TYPE = integer(PORT)


def hours(text: str) -> float:
    """An argparse type: a time of day in hours (the world checks its own day later)."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a number (the time of day in hours, e.g. 9.5)"
        ) from None


#: What ``outcome`` reads: 1 or 0, true or false.
OUTCOMES = {"1": True, "0": False, "true": True, "false": False}


def outcome(text: str) -> bool:
    """An argparse type: an approach's outcome, ``1`` (engaged) or ``0`` (did not)."""
    value = OUTCOMES.get(text.strip().lower())
    if value is None:
        raise argparse.ArgumentTypeError(
            f"{text!r}: must be 1 (engaged) or 0 (did not engage); true/false also accepted"
        )
    return value


def scenario_option(text: str, option: str = "--scenario") -> Scenario:
    """The :class:`~engage.world.scenario.Scenario` a command-line option names, errors prefixed.

    Raises:
        ConfigError: ``"--scenario: <what load_scenario says>"``, so the one line names the option
            as well as the value.

    Example:
        >>> scenario_option("paper").n_positions
        3
    """
    from engage.world.scenario_file import load_scenario

    try:
        return load_scenario(text)
    except ConfigError as err:
        raise ConfigError(f"{option}: {err}") from None


def place_option(text: str, option: str = "--scenario") -> Site | Scenario:
    """The site or world a command-line option names (``engage robot init``, ``engage scenario``).

    Raises:
        ConfigError: ``"--scenario: <what load_place says>"``.

    Example:
        >>> place_option("paper").has_truth
        True
    """
    from engage.world.scenario_file import load_place

    try:
        return load_place(text)
    except ConfigError as err:
        raise ConfigError(f"{option}: {err}") from None
