"""Complete the modelDescription.xml that pythonfmu writes.

pythonfmu declares names, causality, variability and start values only. An importer also needs
each Real's unit (with a ``UnitDefinitions`` entry giving its SI base units, so tools can check
connections), its range, start values written exactly, the outputs' input dependencies (none for
the bench: its outputs are states, so connecting them in a loop makes no algebraic loop) and the
``InitialUnknowns`` that FMI 2.0 requires for outputs whose ``initial`` is ``calculated``.
"""

from __future__ import annotations

import math
from typing import Any
from xml.etree.ElementTree import Element, SubElement

from ._vars import Var, fmi_unit

__all__ = ["complete_model_description"]

# order of the children of fmiModelDescription (FMI 2.0 schema)
_ORDER = ("ModelExchange", "CoSimulation", "UnitDefinitions", "TypeDefinitions", "LogCategories",
          "DefaultExperiment", "VendorAnnotations", "ModelVariables", "ModelStructure")


def _num(x: float) -> str:
    return repr(float(x))  # shortest text that reads back to the same double


def complete_model_description(root: Element, info: dict[str, Var], rt: Any) -> None:
    """Add units, ranges, exact starts, dependencies and InitialUnknowns to ``root`` in place."""
    units: dict[str, tuple[dict[str, int], float]] = {}
    index: dict[str, int] = {}
    inputs: list[int] = []
    mv = root.find("ModelVariables")
    for i, sv in enumerate(mv.findall("ScalarVariable"), start=1):
        name = sv.get("name")
        var = info[name]
        index[name] = i
        if var.causality == "input":
            inputs.append(i)
        typ = sv.find("Real")
        if typ is None:
            continue
        uname, exps, factor = fmi_unit(var.unit)
        units[uname] = (exps, factor)
        typ.set("unit", uname)
        b = var.bounds
        if b is not None:
            if math.isfinite(b.lo):
                typ.set("min", _num(b.lo))
            if math.isfinite(b.hi):
                typ.set("max", _num(b.hi))
        if typ.get("start") is not None:
            start = rt.get_param(name) if var.causality == "parameter" else rt.u[name]
            typ.set("start", _num(start))

    ud = Element("UnitDefinitions")
    for uname in sorted(units):
        exps, factor = units[uname]
        u = SubElement(ud, "Unit", name=uname)
        attrs = {k: str(v) for k, v in exps.items()}
        if factor != 1.0:
            attrs["factor"] = _num(factor)
        SubElement(u, "BaseUnit", attrs)
    root.append(ud)

    # the bench's outputs are states: no direct feedthrough; the valve's are the valve law
    # (and the spool, a state, when the EHSV is inside)
    ms = root.find("ModelStructure")
    for unk in ms.findall("Outputs/Unknown"):
        name = mv.findall("ScalarVariable")[int(unk.get("index")) - 1].get("name")
        deps = _dependencies(rt, name, index)
        unk.set("dependencies", " ".join(str(d) for d in deps))
    init = SubElement(ms, "InitialUnknowns")
    for unk in ms.findall("Outputs/Unknown"):
        # no dependencies attribute: at initialization the outputs may depend on every input
        # and parameter (the bench starts at rest for its initial inputs)
        SubElement(init, "Unknown", index=unk.get("index"))

    children = list(root)
    for c in children:
        root.remove(c)
    children.sort(key=lambda c: _ORDER.index(c.tag) if c.tag in _ORDER else len(_ORDER))
    root.extend(children)


def _dependencies(rt: Any, name: str, index: dict[str, int]) -> list[int]:
    """Inputs an output depends on directly (at the same communication point)."""
    from ._runtime import ValveRuntime

    if not isinstance(rt, ValveRuntime) or name == "xs":
        return []
    direct = [n for n in ("xs", "p1", "p2", "qj", "psr", "pr") if n in rt.u]
    return sorted(index[n] for n in direct)
