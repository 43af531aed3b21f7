"""engage: learn where a robot should wait and how close it should approach a person.

A reproduction of Macharet & Florencio, *Learning How to Increase the Chance of Human-Robot
Engagement*. Start with :func:`engage.scenario_file.load_scenario` (the world),
:func:`engage.strategies.make_strategy` (a policy) and :func:`engage.simulation.simulate`
(Algorithm 1), then :mod:`engage.analysis` and :mod:`engage.plots`.
"""

from importlib import metadata as _metadata

from engage.errors import ConfigError, EngageError, InputDataError, LogFormatError
from engage.scenario import Scenario
from engage.scenario_file import load_scenario
from engage.simulation import SimulationConfig, simulate

try:
    __version__ = _metadata.version("engage")
except _metadata.PackageNotFoundError:  # pragma: no cover - running from a bare checkout
    __version__ = "0.0.0"

__all__ = [
    "ConfigError",
    "EngageError",
    "InputDataError",
    "LogFormatError",
    "Scenario",
    "SimulationConfig",
    "__version__",
    "load_scenario",
    "simulate",
]
