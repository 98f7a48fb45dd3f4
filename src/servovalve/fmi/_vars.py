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
           "parameter_variables", "fmi_unit", "io_layout", "input_limits", "FLOW_MARGIN",
           "CURRENT_MARGIN", "P_ABS_ZERO", "check_inputs"]

COMPONENTS = ("bench", "valve")
VALVE_INPUTS = ("spool", "current")

#: Scenario parameters that an FMU does not expose: the importer's stop time and communication
#: points take the place of the run length and of the recording interval, and the importer sets
#: oil.temperature when it changes (the interval of simulate()'s updates along a temperature
#: profile has no profile to follow).
_NOT_EXPOSED = {"numerics.t_end", "numerics.record_dt", "oil.dt_update"}

#: a delivered flow beyond this many times the valve's full-open no-load flow at the supply
#: needs, through an orifice (Q ~ sqrt(dP)), more than its square times the supply pressure drop:
#: beyond the oil model's range for any supply the scenario accepts
FLOW_MARGIN = 10.0
#: a current beyond this many times the rated current is a unit mistake (mA typed as A), as a
#: command beyond COM_STROKES strokes is
CURRENT_MARGIN = 10.0
#: absolute zero as a gauge pressure [Pa]: no oil pressure is below it (the lowest fluid.p_cav)
P_ABS_ZERO = -101325.0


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
    # the tables write the SI symbol Ohm (as FMI names it); pint spells the unit ohm
    q = ureg.Quantity(1.0, ureg.parse_units(unit.replace("Ohm", "ohm"))).to_base_units()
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
    # lo/hi: the declared min/max, only bounds that no tunable parameter moves (an FMI min/max
    # is fixed at export); the FMU checks the tighter bounds of input_limits at every step
    b = Bounds(lo, hi, False, False) if (math.isfinite(lo) or math.isfinite(hi)) else None
    return Var(name, causality, unit, f"{text} [{unit}]{_range_text(b)}", "real", b)


def _hook_io(causality: str, spec: tuple) -> Var:
    """A connector from a formulation's (name, unit, description, min or None, max or None)."""
    name, unit, text, lo, hi = spec
    return _io(name, causality, unit, text, -math.inf if lo is None else lo,
               math.inf if hi is None else hi)


def io_layout(component: str, model: Any, valve_input: str = "spool", scenario: Any = None
              ) -> tuple[list[Var], list[Var]]:
    """(inputs, outputs) of an FMU of ``component`` for the registered valve ``model`` (the
    valve's own connectors are its formulation's ``VALVE_FMU_INPUTS`` / ``VALVE_FMU_OUTPUTS``).

    ``scenario`` (default the paper's) gives the declared ranges that depend on parameters the
    valve FMU does not expose (``fluid.beta``, and ``ehsv.xs_stop`` with the spool as input)."""
    from ..bench.scenario import FR_MAX, OIL_FRACTION, PSR_MAX

    if component == "bench":
        ins = [_io("com", "input", "m", "position command"),
               _io("fr", "input", "N", "external load on the rod, > 0 opposes xj > 0",
                   -FR_MAX, FR_MAX),
               _io("psr", "input", "Pa", "supply minus return pressure", 0.0, PSR_MAX)]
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
    if scenario is None:
        from ..bench.scenario import default_scenario

        scenario = default_scenario()
    p_oil = OIL_FRACTION * scenario.fluid.beta
    if valve_input == "spool":
        stop = scenario.ehsv.xs_stop
        ins = [_io("xs", "input", "m", "spool displacement, > 0 opens S->1 and 2->R", -stop,
                   stop)]
    else:
        ins = [_io("current", "input", "A", "torque-motor current (saturated at ehsv.imax)")]
    outs = [] if valve_input == "spool" else [
        _io("xs", "output", "m", "spool displacement (EHSV inside the FMU)")]
    hooks = model.strategy.hooks
    psr = _io("psr", "input", "Pa", "supply minus return pressure", 0.0, min(PSR_MAX, p_oil))
    for spec in hooks.VALVE_FMU_INPUTS:
        if spec == "psr":
            ins.append(psr)
            continue
        if spec[1] == "Pa":  # a port or return pressure: within the oil model's range
            name, unit, text, lo, hi = spec
            spec = (name, unit, text, P_ABS_ZERO if lo is None else max(lo, P_ABS_ZERO),
                    p_oil if hi is None else min(hi, p_oil))
        ins.append(_hook_io("input", spec))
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
                                                 "controller", "jack", "numerics", "oil", "coil",
                                                 "line"))
    return ([(v, float(start[v.name])) for v in ins] + [(v, None) for v in outs]
            + parameter_variables(comps))


#: parameters with no effect on the valve FMU (the valve laws are steady: no capacity; the
#: entrained air changes only the oil's bulk modulus)
_VALVE_UNUSED = {"fluid.beta", "supply.pr", "numerics.cavitation", "numerics.variable_capacity",
                 "oil.air", "oil.n_air"}


def valve_variables(scenario: Any, model: Any, valve: Any, valve_input: str
                    ) -> list[tuple[Var, Any]]:
    """Every variable of a valve FMU with its start value (None for outputs)."""
    ins, outs = io_layout("valve", model, valve_input, scenario)
    start = {"xs": 0.0, "current": 0.0, "p1": 0.0, "p2": 0.0, "qj": 0.0,
             "psr": scenario.supply.psr_nom, "pr": scenario.supply.pr}
    # the named fluid sets the valve law's viscosity and density; the coil lags the current
    # the EHSV inside sees
    secs = ("fluid", "supply", "hf", "gains", "oil") + (("ehsv", "numerics", "coil")
                                                        if valve_input == "current" else ())
    params = [(v, x) for v, x in parameter_variables(_components(scenario, model, valve, secs))
              if v.name not in _VALVE_UNUSED]
    return [(v, float(start[v.name])) for v in ins] + [(v, None) for v in outs] + params


def input_limits(component: str, model: Any, scenario: Any, valve: Any, u: dict[str, float],
                 valve_input: str = "spool") -> dict[str, tuple[float, float, str]]:
    """The physical range of every input of an FMU at the present parameters, with its reason.

    Parameters
    ----------
    component : {"bench", "valve"}
        FMU component.
    model : Model
        Registered valve model.
    scenario : Scenario
        The parameters in effect (the importer's changes included).
    valve : Any
        The valve the scenario gives (:func:`servovalve.bench.run.run_valve`).
    u : dict
        Present input values (the flow bound is taken at the present supply pressure).
    valve_input : {"spool", "current"}
        Valve FMU only.

    Returns
    -------
    dict
        name -> (lowest, highest value [the input's unit], what bounds it).
    """
    from ..bench.scenario import COM_STROKES, FR_MAX, OIL_FRACTION, PSR_MAX

    sc = scenario
    p_oil = OIL_FRACTION * sc.fluid.beta
    if component == "bench":
        xj = COM_STROKES * sc.jack.xj_max
        f_oil = p_oil * min(sc.jack.a1, sc.jack.a2)
        return {
            "com": (-xj, xj, f"{COM_STROKES:g} x jack.xj_max = {COM_STROKES:g} x "
                    f"{sc.jack.xj_max:g} m: a command beyond ten strokes is a unit mistake"),
            "fr": (-min(FR_MAX, f_oil), min(FR_MAX, f_oil),
                   f"the bound of the jack's friction forces ({FR_MAX:g} N) and the load that "
                   f"{OIL_FRACTION:g} x fluid.beta on the smaller jack area balances "
                   f"({f_oil:.4g} N), the oil's linear range"),
            "psr": (0.0, min(PSR_MAX, p_oil - sc.supply.pr),
                    f"0 (supply lost) to the range of supply.psr_nom ({PSR_MAX:g} Pa) and "
                    f"{OIL_FRACTION:g} x fluid.beta - supply.pr, the oil's linear range"),
        }
    lim: dict[str, tuple[float, float, str]] = {}
    if valve_input == "spool":
        stop = sc.ehsv.xs_stop
        lim["xs"] = (-stop, stop, f"the spool end stop ehsv.xs_stop = {stop:g} m")
    else:
        i = CURRENT_MARGIN * sc.ehsv.imax
        lim["current"] = (-i, i, f"{CURRENT_MARGIN:g} x the rated current ehsv.imax = "
                          f"{sc.ehsv.imax:g} A: beyond it, a unit mistake (the FMU saturates "
                          "the current at ehsv.imax)")
    lim["psr"] = (0.0, min(PSR_MAX, p_oil),
                  f"0 (supply lost) to the range of supply.psr_nom ({PSR_MAX:g} Pa) and "
                  f"{OIL_FRACTION:g} x fluid.beta, the oil's linear range")
    hooks = model.strategy.hooks
    for spec in hooks.VALVE_FMU_INPUTS:
        if spec == "psr":
            continue
        name, unit, _text, lo, hi = spec
        lo = -math.inf if lo is None else lo
        hi = math.inf if hi is None else hi
        if unit == "Pa":
            p_cav = sc.fluid.p_cav
            lim[name] = (max(lo, p_cav), min(hi, p_oil),
                         f"the oil model's range: the cavitation floor fluid.p_cav = {p_cav:g} "
                         f"Pa to {OIL_FRACTION:g} x fluid.beta = {p_oil:g} Pa"
                         + (f", within the connector's range [{lo:g}, {hi:g}] Pa"
                            if math.isfinite(lo) or math.isfinite(hi) else ""))
        elif unit == "m^3/s":
            psr = u.get("psr", sc.supply.psr_nom)
            psr = max(psr if math.isfinite(psr) else 0.0, sc.supply.psr_nom)
            stop = sc.ehsv.xs_stop
            q = FLOW_MARGIN * hooks.no_load_kq(model, sc, valve, psr) * stop
            lim[name] = (max(lo, -q), min(hi, q),
                         f"{FLOW_MARGIN:g} x the valve's no-load flow at full opening "
                         f"(ehsv.xs_stop = {stop:g} m) at the supply pressure {psr:g} Pa; "
                         "forcing more through its orifices needs a pressure drop beyond the "
                         "oil model's range")
        else:  # pragma: no cover - a formulation's connector of another unit
            lim[name] = (lo, hi, f"the formulation's declared range of {name}")
    return lim


def check_inputs(limits: dict[str, tuple[float, float, str]], u: dict[str, float],
                 units: dict[str, str], names: Any = None) -> None:
    """Raise :class:`ParameterError` naming the first input (of ``names``, default all) that is
    not finite or out of its range, with its value, unit and the range's reason."""
    for name in (limits if names is None else names):
        x, unit = u[name], units[name]
        lo, hi, why = limits[name]
        if not math.isfinite(x):
            raise ParameterError(f"input {name} = {x!r} {unit} is not finite (allowed "
                                 f"[{lo:.6g}, {hi:.6g}] {unit})")
        if not lo <= x <= hi:
            raise ParameterError(f"input {name} = {x!r} {unit} is out of range [{lo:.6g}, "
                                 f"{hi:.6g}] {unit}: {why}")
