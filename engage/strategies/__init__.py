"""Strategies: how the robot chooses where to wait and how close to approach.

Use :func:`make_strategy` to build one by its registry name (``engage strategies`` lists them) and
:data:`STRATEGIES` to enumerate them. Every strategy implements :class:`Strategy`.
"""

from __future__ import annotations

from engage.errors import ConfigError
from engage.strategies.base import DISTANCE_COLUMNS, POSITION_COLUMNS, Decision, Strategy
from engage.strategies.grid import DistanceGrid, LearningStrategy
from engage.strategies.mixed import DecayingMixedStrategy, MixedPolicy, PaperMixedStrategy
from engage.strategies.oracle import OracleStrategy
from engage.strategies.random import RandomStrategy
from engage.strategies.thompson import ThompsonStrategy
from engage.strategies.ucb import UCBStrategy

__all__ = [
    "DISTANCE_COLUMNS",
    "POSITION_COLUMNS",
    "STRATEGIES",
    "DecayingMixedStrategy",
    "Decision",
    "DistanceGrid",
    "LearningStrategy",
    "MixedPolicy",
    "OracleStrategy",
    "PaperMixedStrategy",
    "RandomStrategy",
    "Strategy",
    "ThompsonStrategy",
    "UCBStrategy",
    "make_strategy",
]

#: Registry of strategy classes by name, in the order ``engage strategies`` prints them.
STRATEGIES: dict[str, type[Strategy]] = {
    cls.name: cls
    for cls in (
        PaperMixedStrategy,
        DecayingMixedStrategy,
        UCBStrategy,
        ThompsonStrategy,
        RandomStrategy,
        OracleStrategy,
    )
}


def make_strategy(name: str, **kwargs) -> Strategy:
    """Build the strategy registered as ``name`` with keyword arguments ``kwargs``.

    Raises:
        ConfigError: ``name`` is not registered (the message lists the valid names).
    """
    if name not in STRATEGIES:
        raise ConfigError(f"unknown strategy {name!r}; valid strategies: {', '.join(STRATEGIES)}")
    return STRATEGIES[name](**kwargs)
