"""Strategies: how the robot chooses where to wait and how close to approach.

Use :func:`make_strategy` to build one by its registry name (``engage strategies`` lists them),
:func:`strategy_from_label` to build one from a label such as ``"ucb:preset=paper,beta=srinivas"``
(the grammar of :mod:`engage.strategies.registry`), and :data:`STRATEGIES` to enumerate them.
Every strategy implements :class:`Strategy`.
"""

from __future__ import annotations

from engage.strategies.base import DISTANCE_COLUMNS, POSITION_COLUMNS, Decision, Strategy
from engage.strategies.greedy import GreedyStrategy
from engage.strategies.grid import DistanceGrid, LearningStrategy
from engage.strategies.laws import DistanceLaw
from engage.strategies.mixed import DecayingMixedStrategy, MixedPolicy, PaperMixedStrategy
from engage.strategies.oracle import OracleStrategy
from engage.strategies.random import RandomStrategy
from engage.strategies.registry import (
    LEARNER_KEYS,
    STRATEGIES,
    StrategyLabel,
    label_keys,
    learner_from_label,
    make_strategy,
    parse_label,
    strategy_from_label,
)
from engage.strategies.thompson import ThompsonStrategy
from engage.strategies.ucb import UCBStrategy

__all__ = [
    "DISTANCE_COLUMNS",
    "LEARNER_KEYS",
    "POSITION_COLUMNS",
    "STRATEGIES",
    "DecayingMixedStrategy",
    "Decision",
    "DistanceGrid",
    "DistanceLaw",
    "GreedyStrategy",
    "LearningStrategy",
    "MixedPolicy",
    "OracleStrategy",
    "PaperMixedStrategy",
    "RandomStrategy",
    "Strategy",
    "StrategyLabel",
    "ThompsonStrategy",
    "UCBStrategy",
    "label_keys",
    "learner_from_label",
    "make_strategy",
    "parse_label",
    "strategy_from_label",
]
