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

__all__ = ["int_at_least", "scenario_option"]


def int_at_least(minimum: int) -> Callable[[str], int]:
    """An argparse type: an integer ``>= minimum``, with a one-line error otherwise."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{text!r}: must be an integer >= {minimum}")
        return value

    return parse


def scenario_option(text: str, option: str = "--scenario"):
    """The :class:`~engage.world.scenario.Scenario` a command-line option names, errors prefixed.

    Raises:
        ConfigError: ``"--scenario: <what load_scenario says>"``, so the one line names the option
            as well as the value.

    Example:
        >>> scenario_option("paper").n_positions
        3
    """
    from engage.system.errors import ConfigError
    from engage.world.scenario_file import load_scenario

    try:
        return load_scenario(text)
    except ConfigError as err:
        raise ConfigError(f"{option}: {err}") from None
