"""What an FMU exposes: its variables (name, causality, unit, range, description) and units.

Pure Python and light (no pythonfmu, no numba): the exporter, the FMU runtime and the tests read
the same declarations, so the modelDescription.xml and the behaviour of the FMU cannot drift.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..params import Bounds, ParameterError, parameter_rows

__all__ = ["Var", "COMPONENTS", "VALVE_INPUTS", "bench_variables", "valve_variables",
           "parameter_variables", "fmi_unit", "io_layout"]

COMPONENTS = ("bench", "valve")
VALVE_INPUTS = ("spool", "current")

#: Scenario parameters that an FMU does not expose: the importer's stop time and communication
#: points take the place of the run length and of the recording interval.
_NOT_EXPOSED = {"numerics.t_end", "numerics.record_dt"}

# physical bounds of the bench inputs (the scenario's profile bounds)
_FR_MAX = 1e8
_PSR_MAX = 1e9


@dataclass(frozen=True)
class Var:
    """One FMU variable.

    Attributes
    ----------
    name : str
        FMI name (structured: ``jack.mass``).
    causality : {"input", "output", "parameter"}
        FMI causality.
    unit : str
        Unit as the parameter tables write it (``"m^3/(s Pa)"``, ``"-"``).
    description : str
        One line, with the unit and, for parameters, the allowed range.
    kind : {"real", "boolean"}
        FMI type.
    bounds : Bounds or None
        Allowed range (min/max attributes; open ends are enforced by the FMU itself).
    """

    name: str
    causality: str
    unit: str
    description: str
    kind: str = "real"
    bounds: Bounds | None = None


def fmi_unit(unit: str) -> tuple[str, dict[str, int], float]:
    """An FMI unit name, its SI base-unit exponents and factor for a table unit string.

    ``"m^3/(s Pa)"`` -> ``("m3/(s.Pa)", {"kg": -1, "m": 4, "s": 1}, 1.0)`` (Modelica unit
    syntax, which importers display); ``"-"`` -> ``("1", {}, 1.0)``. Radians are kept as
    their own base unit (``rad/s`` -> ``{"rad": 1, "s": -1}``), as FMI allows.
    """
    if unit in ("-", "", "1"):
        return "1", {}, 1.0
    from ..units import _registry

    ureg = _registry()
    q = ureg.Quantity(1.0, ureg.parse_units(unit)).to_base_units()
    names = {"[mass]": "kg", "[length]": "m", "[time]": "s", "[current]": "A",
             "[temperature]": "K", "[substance]": "mol", "[luminosity]": "cd"}
    exps: dict[str, int] = {}
    for dim, e in q.dimensionality.items():
        if dim not in names or e != int(e):
            raise ValueError(f"unit {unit!r}: dimension {dim}^{e} has no FMI base unit")
        exps[names[dim]] = int(e)
    if "rad" in unit.replace("/", " / ").split():
        exps["rad"] = 1 if unit.split("/")[0].strip() == "rad" else -1
    name = unit.replace("^", "").replace(" ", ".")
    return name, exps, float(q.magnitude)


def _range_text(b: Bounds | None) -> str:
    return f", range {b}" if b is not None else ""


def parameter_variables(components: tuple[Any, ...]) -> list[tuple[Var, Any]]:
    """Tunable parameters (and their start values) of the given parameter-table instances."""
    out = []
    for row in parameter_rows(components):
        if row["name"] in _NOT_EXPOSED:
            continue
        boolean = row["bounds"] == "true/false"
        b = None if boolean else Bounds.parse(row["bounds"])
        unit = "-" if boolean else row["unit"]
        desc = f"{row['description']} [{unit}]{_range_text(b)} {row['tag']}"
        out.append((Var(row["name"], "parameter", unit, desc,
                        "boolean" if boolean else "real", b), row["value"]))
    return out


def _io(name: str, causality: str, unit: str, text: str, lo: float = -math.inf,
        hi: float = math.inf) -> Var:
    b = Bounds(lo, hi, False, False) if (math.isfinite(lo) or math.isfinite(hi)) else None
    return Var(name, causality, unit, f"{text} [{unit}]{_range_text(b)}", "real", b)


def _hook_io(causality: str, spec: tuple) -> Var:
    """A connector from a formulation's (name, unit, description, min or None, max or None)."""
    name, unit, text, lo, hi = spec
    return _io(name, causality, unit, text, -math.inf if lo is None else lo,
               math.inf if hi is None else hi)


def io_layout(component: str, model: Any, valve_input: str = "spool"
              ) -> tuple[list[Var], list[Var]]:
    """(inputs, outputs) of an FMU of ``component`` for the registered valve ``model`` (the
    valve's own connectors are its formulation's ``VALVE_FMU_INPUTS`` / ``VALVE_FMU_OUTPUTS``)."""
    if component == "bench":
        ins = [_io("com", "input", "m", "position command"),
               _io("fr", "input", "N", "external load on the rod, > 0 opposes xj > 0",
                   -_FR_MAX, _FR_MAX),
               _io("psr", "input", "Pa", "supply minus return pressure", 0.0, _PSR_MAX)]
        outs = [_io("xj", "output", "m", "jack position from mid-stroke"),
                _io("dxj", "output", "m/s", "jack speed"),
                _io("p12", "output", "Pa", "load pressure P1 - P2"),
                _io("xs", "output", "m", "spool displacement")]
        if model.strategy.has_ports:
            outs += [_io("p1", "output", "Pa", "chamber-1 pressure (gauge)"),
                     _io("p2", "output", "Pa", "chamber-2 pressure (gauge)")]
        outs += [_io("qj", "output", "m^3/s", "valve flow to the jack (chamber-1 side)"),
                 _io("current", "output", "A", "servo-amplifier current (saturated)")]
        return ins, outs
    if component != "valve":
        raise ParameterError(f"component = {component!r}: choose one of {', '.join(COMPONENTS)}")
    if valve_input not in VALVE_INPUTS:
        raise ParameterError(f"valve input = {valve_input!r}: choose one of "
                             f"{', '.join(VALVE_INPUTS)}")
    if valve_input == "spool":
        ins = [_io("xs", "input", "m", "spool displacement, > 0 opens S->1 and 2->R")]
    else:
        ins = [_io("current", "input", "A", "torque-motor current (saturated at ehsv.imax)")]
    outs = [] if valve_input == "spool" else [
        _io("xs", "output", "m", "spool displacement (EHSV inside the FMU)")]
    hooks = model.strategy.hooks
    psr = _io("psr", "input", "Pa", "supply minus return pressure", 0.0, _PSR_MAX)
    for spec in hooks.VALVE_FMU_INPUTS:
        ins.append(psr if spec == "psr" else _hook_io("input", spec))
    outs += [_hook_io("output", spec) for spec in hooks.VALVE_FMU_OUTPUTS]
    return ins, outs


def _components(scenario: Any, model: Any, valve: Any, sections: tuple[str, ...]) -> tuple:
    comps = []
    for sec in sections:
        if sec == "gains":
            if model.strategy.needs_gains:
                comps.append(valve.gains)
        else:
            comps.append(getattr(scenario, sec))
    return tuple(comps)


def bench_variables(scenario: Any, model: Any, valve: Any) -> list[tuple[Var, Any]]:
    """Every variable of a bench FMU with its start value (None for outputs)."""
    ins, outs = io_layout("bench", model)
    start = {"com": scenario.com(0.0), "fr": scenario.fr(0.0), "psr": scenario.psr(0.0)}
    comps = _components(scenario, model, valve, ("fluid", "supply", "hf", "gains", "ehsv",
                                                 "controller", "jack", "numerics"))
    return ([(v, float(start[v.name])) for v in ins] + [(v, None) for v in outs]
            + parameter_variables(comps))


#: parameters with no effect on the valve FMU (the valve laws are steady: no capacity)
_VALVE_UNUSED = {"fluid.beta", "supply.pr", "numerics.cavitation", "numerics.variable_capacity"}


def valve_variables(scenario: Any, model: Any, valve: Any, valve_input: str
                    ) -> list[tuple[Var, Any]]:
    """Every variable of a valve FMU with its start value (None for outputs)."""
    ins, outs = io_layout("valve", model, valve_input)
    start = {"xs": 0.0, "current": 0.0, "p1": 0.0, "p2": 0.0, "qj": 0.0,
             "psr": scenario.supply.psr_nom, "pr": scenario.supply.pr}
    secs = ("fluid", "supply", "hf", "gains") + (("ehsv", "numerics")
                                                 if valve_input == "current" else ())
    params = [(v, x) for v, x in parameter_variables(_components(scenario, model, valve, secs))
              if v.name not in _VALVE_UNUSED]
    return [(v, float(start[v.name])) for v in ins] + [(v, None) for v in outs] + params
