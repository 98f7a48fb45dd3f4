"""FMI 2.0 co-simulation export: the bench or the valve alone as an FMU (docs/fmi.md).

>>> from servovalve.fmi import export_fmu                       # doctest: +SKIP
>>> export_fmu("c5q_bench.fmu", model="C5q")                    # the EHA bench
>>> export_fmu("hf_valve.fmu", model="HF", component="valve")   # the valve law alone

The FMU is built with pythonfmu: it carries a small entry script, the pythonfmu wrapper binary
and ``resources/servovalve_fmu.json`` (model, component, the full scenario). It runs in the
Python that hosts it (or, in a non-Python host, the libpython preloaded into it), which must have
servovalve installed; the compiled kernels run inside it, one call per communication step.

Needs the optional extra ``servovalve[fmi]`` (pythonfmu; FMPy to simulate and validate).
"""

from __future__ import annotations

import json
import os
import re
import sys
import tempfile
from pathlib import Path
from typing import Any

from ..io import atomic_path
from ..params import ParameterError
from ._vars import COMPONENTS, VALVE_INPUTS, Var, io_layout

__all__ = ["export_fmu", "COMPONENTS", "VALVE_INPUTS", "Var", "io_layout", "fmu_variables"]

_SCRIPT = '''"""Entry point of a servovalve FMU, written by servovalve.fmi.export_fmu.

Model {model}, component {component}; everything else is in servovalve_fmu.json beside this
file. Needs a Python with servovalve installed (docs/fmi.md).
"""

from pythonfmu import Fmi2Slave

from servovalve.fmi import _runtime
from servovalve.fmi._runtime import SlaveMixin

# pythonfmu's wrapper (0.6-0.7) runs this file again at every instantiation and then releases
# one reference to the module's namespace that it never owned; without the reference added here
# on every run, the namespace is freed after the first instance and the next instantiation in
# the same process fails or crashes.
_runtime.KEEP_ALIVE.append(globals())


class {cls}(SlaveMixin, Fmi2Slave):
    author = "servovalve {version}"
    description = {description!r}
'''


def _pythonfmu():
    try:
        import pythonfmu
    except ImportError:
        raise ParameterError("FMU export needs pythonfmu: pip install 'servovalve[fmi]'"
                             ) from None
    return pythonfmu


def _config(model: str, scenario: Any, component: str, valve_input: str,
            gains: str | None) -> dict[str, Any]:
    from .. import __version__
    from ..bench.scenario import default_scenario, load_scenario
    from ..valves.registry import get_model

    m = get_model(model)
    if component not in COMPONENTS:
        raise ParameterError(f"component = {component!r}: choose one of {', '.join(COMPONENTS)}")
    if valve_input not in VALVE_INPUTS:
        raise ParameterError(f"valve_input = {valve_input!r}: choose one of "
                             f"{', '.join(VALVE_INPUTS)}")
    if component == "bench" and valve_input != "spool":
        raise ParameterError("valve_input applies to the valve FMU only (the bench FMU has the "
                             "EHSV inside and takes a position command)")
    if scenario is None:
        sc = default_scenario()
    elif isinstance(scenario, str | os.PathLike):
        sc = load_scenario(scenario)
    else:
        sc = scenario
    if gains is not None:
        sc = sc.updated(scenario={"gains": gains})
    d = sc.to_dict()
    d.pop("profiles")  # inputs come from the importer
    return {"format": 1, "component": component, "model": m.name, "valve_input": valve_input,
            "scenario": d, "servovalve_version": __version__}


def _identifier(model: str, component: str, valve_input: str) -> str:
    tail = "_current" if component == "valve" and valve_input == "current" else ""
    return re.sub(r"\W", "_", f"servovalve_{model}_{component}{tail}")


def fmu_variables(model: str = "C5q", scenario: Any = None, component: str = "bench",
                  valve_input: str = "spool") -> list[tuple[Var, Any]]:
    """The variables an FMU would expose, with start values (no pythonfmu needed)."""
    from ._runtime import make_runtime

    return make_runtime(_config(model, scenario, component, valve_input, None)).variables


def export_fmu(path: str | os.PathLike, model: str = "C5q", scenario: Any = None, *,
               component: str = "bench", valve_input: str = "spool",
               gains: str | None = None) -> Path:
    """Write an FMI 2.0 co-simulation FMU of the bench or of the valve.

    Parameters
    ----------
    path : path-like
        Output file (``.fmu``); written atomically.
    model : str
        Valve model (registry name, case-insensitive).
    scenario : Scenario or path-like, optional
        Parameters (a scenario or a scenario TOML file; default the paper's). Its profiles are
        not used: the FMU's inputs replace them.
    component : {"bench", "valve"}
        ``bench``: inputs com [m], fr [N], psr [Pa]; outputs xj, dxj, p12, xs (and p1, p2 for
        the models with port pressures, HF and SQ), qj, current. ``valve``: the valve law alone
        (see docs/fmi.md for its connectors).
    valve_input : {"spool", "current"}
        Valve FMU only: the spool position is an input, or the current is and the EHSV is
        inside the FMU.
    gains : {"analytic", "fit"}, optional
        How the simplified models' gains are derived from the HF valve (default: the
        scenario's).

    Returns
    -------
    Path
        The FMU written.

    Raises
    ------
    ParameterError
        Unknown model or component, a bad scenario, or pythonfmu missing.
    """
    from .. import __version__

    out = Path(path)
    if out.suffix.lower() != ".fmu":
        raise ParameterError(f"{str(out)!r}: an FMU file name must end in .fmu")
    cfg = _config(model, scenario, component, valve_input, gains)
    ident = _identifier(cfg["model"], component, valve_input)
    pfmu = _pythonfmu()
    if not pfmu.FmuBuilder.has_binary():
        raise ParameterError("pythonfmu has no wrapper binary for this platform")
    # validate everything (and compile nothing) before writing: build the runtime once here
    from ._runtime import make_runtime

    make_runtime(cfg)
    out.parent.mkdir(parents=True, exist_ok=True)
    desc = (f"servovalve {cfg['model']} {component}"
            + (" (current input, EHSV inside)" if ident.endswith("_current") else "")
            + f", scenario {cfg['scenario']['scenario']['name']!r}; FMI 2.0 co-simulation, "
            f"communication step a whole multiple of numerics.dt")
    with tempfile.TemporaryDirectory(prefix="servovalve_fmu_") as tmp:
        tmpd = Path(tmp)
        script = tmpd / f"{ident}.py"
        script.write_text(_SCRIPT.format(model=cfg["model"], component=component, cls=ident,
                                         version=__version__, description=desc))
        proj = tmpd / "servovalve_fmu.json"
        proj.write_text(json.dumps(cfg, indent=1))
        try:
            # written beside the target and moved over it, with the permissions of every other
            # output (0666 less the umask)
            with atomic_path(out) as part:
                pfmu.FmuBuilder.build_FMU(script, dest=part, project_files=[proj],
                                          needsExecutionTool="true")
        finally:
            # the builder imports the entry script from the temporary folder: forget it
            sys.modules.pop(ident, None)
            while str(tmpd) in sys.path:
                sys.path.remove(str(tmpd))
    return out
