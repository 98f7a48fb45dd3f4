"""The position-control EHA virtual test bench (docs/theory.md §7): controller, EHSV, jack."""

from .profiles import Profile
from .result import Result
from .run import SimulationError, simulate
from .scenario import Scenario, default_scenario, load_scenario

__all__ = ["Profile", "Result", "Scenario", "SimulationError", "default_scenario",
           "load_scenario", "simulate"]
