"""engage: learn where a robot should wait and how close it should approach a person.

A reproduction of Macharet & Florencio, *Learning How to Increase the Chance of Human-Robot
Engagement*. Start with :func:`engage.world.scenario_file.load_scenario` (the world),
:func:`engage.strategies.make_strategy` (a policy) and :func:`engage.runs.simulation.simulate`
(Algorithm 1), then :mod:`engage.analysis.summary` and :mod:`engage.plots`.
"""

from engage.runs.provenance import engage_version
from engage.runs.simulation import SimulationConfig, simulate
from engage.system.errors import ConfigError, EngageError, InputDataError, LogFormatError
from engage.world.scenario import Scenario
from engage.world.scenario_file import load_scenario

__version__ = engage_version()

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
