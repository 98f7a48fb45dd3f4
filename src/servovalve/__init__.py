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

# bench, batch, fault and study API, imported on first use (keeps `import servovalve` light)
_LAZY = {
    "simulate": "bench", "default_scenario": "bench", "load_scenario": "bench",
    "Scenario": "bench", "Result": "bench", "SimulationError": "bench",
    "simulate_batch": "batch", "BatchResult": "batch", "Feature": "features",
    "features_from_result": "features",
    "FAULTS": "faults", "FaultMode": "faults", "apply_faults": "faults",
    "Study": "study", "load_study": "study", "run_study": "study", "load_results": "study",
    "run_rig": "rig", "linearize": "linear", "identify": "identify", "diagnose": "diagnose",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'servovalve' has no attribute {name!r}")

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
    *_LAZY,
]
