"""servovalve: fluid-dynamic models of electrohydraulic servovalves and the EHA bench they drive.

Public names only; see the README for a tour.
"""

from .params import (
    EHSV,
    Controller,
    Fluid,
    HFGeometry,
    Jack,
    Numerics,
    ParameterError,
    SimplifiedGains,
    Supply,
)
from .valves import MODELS, Valve, ValveModel, get_model, model_names

__version__ = "0.1.0"

__all__ = [
    "EHSV",
    "Controller",
    "Fluid",
    "HFGeometry",
    "Jack",
    "Numerics",
    "ParameterError",
    "SimplifiedGains",
    "Supply",
    "MODELS",
    "Valve",
    "ValveModel",
    "get_model",
    "model_names",
]
