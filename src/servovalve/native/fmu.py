"""The native FMU: FMI 2.0 co-simulation around the compiled bench step, no Python inside.

The FMU holds ``binaries/<platform>/<id>.so`` (the FMI wrapper :func:`fmu_source`, the C API of
:mod:`.export` and the step's object code, linked by the machine's C compiler),
``sources/`` (the same C files, the step's LLVM IR, its objects for the embedded targets and the
FMI headers, so an importer can rebuild it) and ``modelDescription.xml``.

Its connectors are the bench FMU's (:func:`servovalve.fmi._vars.io_layout`: one declaration
with units and ranges for both FMUs); its parameters are the tunable scenario parameters by
name (``jack.mass``, ``controller.ga``, ..., :func:`servovalve.native.derive.tunable`) with
their units and their tables' ranges, all settable from instantiation to the end of
initialization (FMI variability "fixed"), where the FMU derives the packed parameters and the
state at rest from them (the C API's ``derive``) and refuses a bad value with ``fmi2Error``, the
reason (parameter, value, unit, range) logged; the valve component's likewise (the
scenario parameters its law and EHSV read, :func:`servovalve.native.derive.valve_tunable`).
An input that is not finite or outside its physical range
(:func:`servovalve.fmi._vars.input_limits`, at the export's parameters) makes ``fmi2DoStep``
return ``fmi2Discard`` with the reason logged, the state unchanged; a communication step that is
no whole multiple of dt, a step the divergence guard stops or a non-finite parameter gives
``fmi2Error``, logged likewise.
"""

from __future__ import annotations

import math
import platform
import subprocess
import tempfile
import uuid
import zipfile
from pathlib import Path
from string import Template
from xml.sax.saxutils import quoteattr

from ..params import ParameterError

__all__ = ["build_fmu", "fmu_source", "model_description", "fmi_platform", "FIXED_CODES"]

#: packed parameters that select the compiled law: not exposed (the FMU's code is for them)
FIXED_CODES = ("kind", "code")
_HERE = Path(__file__).resolve().parent
_HEADERS = _HERE / "fmi2"


def fmi_platform() -> str:
    """FMI 2.0 platform folder of this machine (``linux64``, ``darwin64``, ``win64``)."""
    bits = "64" if platform.architecture()[0] == "64bit" else "32"
    system = {"Linux": "linux", "Darwin": "darwin", "Windows": "win"}.get(platform.system())
    if system is None:
        raise ParameterError(f"native FMU: no FMI platform name for {platform.system()}")
    return system + bits


def _is_valve(ex) -> bool:
    return getattr(ex, "component", "bench") == "valve"


def _param_rows(ex) -> list[tuple[str, str, str, float, int]]:
    """(variable name, unit, text, start value, index in the scenario struct as doubles): the
    tunable scenario parameters, for the bench and the valve component alike."""
    from .export import scenario_rows

    return [(n, unit, text, x, k) for k, (n, unit, text, _b, x) in enumerate(
        scenario_rows(ex))]


def _starts(ex) -> dict[str, float]:
    if _is_valve(ex):
        return dict(ex.start)
    return {"com": ex.scenario.com(0.0), "fr": ex.scenario.fr(0.0), "psr": ex.scenario.psr(0.0)}


def _num(x: float) -> str:
    return repr(float(x))


def model_description(ex, guid: str) -> str:
    """The FMU's modelDescription.xml text."""
    from .. import __version__
    from ..fmi._vars import fmi_unit

    i = ex.ident
    dt = ex.dt if _is_valve(ex) else ex.params["dt"]
    units: dict[str, tuple[dict[str, int], float]] = {}

    def unit_attr(u: str) -> str:
        try:
            name, exps, factor = fmi_unit(u)
        except (ValueError, Exception):  # a fractional exponent (Pa^0.5): no FMI base unit
            return ""
        units[name] = (exps, factor)
        return f" unit={quoteattr(name)}"

    rows = []
    vr = 0
    start = _starts(ex)
    out_idx = []
    for v in ex.inputs:
        b = v.bounds
        mm = ""
        if b is not None:
            mm += f' min="{_num(b.lo)}"' if math.isfinite(b.lo) else ""
            mm += f' max="{_num(b.hi)}"' if math.isfinite(b.hi) else ""
        rows.append(f'  <ScalarVariable name={quoteattr(v.name)} valueReference="{vr}" '
                    f'causality="input" variability="continuous" '
                    f'description={quoteattr(v.description)}>\n'
                    f'   <Real{unit_attr(v.unit)}{mm} start="{_num(start[v.name])}"/>\n'
                    "  </ScalarVariable>")
        vr += 1
    for v in ex.outputs:
        rows.append(f'  <ScalarVariable name={quoteattr(v.name)} valueReference="{vr}" '
                    f'causality="output" variability="continuous" initial="calculated" '
                    f'description={quoteattr(v.description)}>\n'
                    f'   <Real{unit_attr(v.unit)}/>\n'
                    "  </ScalarVariable>")
        vr += 1
        out_idx.append(vr)  # 1-based index of the variable in the list
    bounds = {n: b for n, _u, _t, b, _x in _scenario_rows(ex)}
    for n, unit, text, x, _k in _param_rows(ex):
        b = bounds.get(n)
        desc = f"{text} [{unit}]" + (f", allowed {b}" if b is not None else "")
        mm = ""
        if b is not None:
            mm += f' min="{_num(b.lo)}"' if math.isfinite(b.lo) else ""
            mm += f' max="{_num(b.hi)}"' if math.isfinite(b.hi) else ""
        rows.append(f'  <ScalarVariable name={quoteattr(n)} valueReference="{vr}" '
                    f'causality="parameter" variability="fixed" initial="exact" '
                    f'description={quoteattr(desc)}>\n'
                    f'   <Real{unit_attr(unit)}{mm} start="{_num(x)}"/>\n'
                    "  </ScalarVariable>")
        vr += 1
    ud = []
    for name in sorted(units):
        exps, factor = units[name]
        attrs = " ".join(f'{k}="{v}"' for k, v in exps.items())
        if factor != 1.0:
            attrs += f' factor="{_num(factor)}"'
        ud.append(f'  <Unit name={quoteattr(name)}><BaseUnit {attrs}/></Unit>')
    step = dt * max(1, round(1e-3 / dt))
    # the bench's outputs are its state's; the valve's follow its inputs at once (feedthrough:
    # no dependencies attribute, i.e. on every input)
    dep = "" if _is_valve(ex) else ' dependencies=""'
    outs = "\n".join(f'   <Unknown index="{k}"{dep}/>' for k in out_idx)
    init = "\n".join(f'   <Unknown index="{k}"/>' for k in out_idx)
    if _is_valve(ex):
        desc = (f"servovalve {ex.model.name} valve component, native (no Python): scenario "
                f"{ex.scenario.name!r}, {ex.model.strategy.name} formulation, driven by the "
                f"{'spool displacement' if ex.valve_input == 'spool' else 'coil current'}"
                + (f"; EHSV solver step dt = {dt!r} s, communication step a whole multiple "
                   "of dt" if ex.valve_input == "current" else "; steady law, any step"))
    else:
        desc = (f"servovalve {ex.model.name} bench, native (no Python): scenario "
                f"{ex.scenario.name!r}, kernel code {ex.kind}, solver step dt = {dt!r} s; "
                "communication step a whole multiple of dt")
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(i)} guid={quoteattr(guid)}
 description={quoteattr(desc)} generationTool="servovalve {__version__}"
 variableNamingConvention="structured" numberOfEventIndicators="0">
 <CoSimulation modelIdentifier={quoteattr(i)} canHandleVariableCommunicationStepSize="true"
  canInterpolateInputs="false" canBeInstantiatedOnlyOncePerProcess="false"
  canNotUseMemoryManagementFunctions="false" canGetAndSetFMUstate="false"
  canSerializeFMUstate="false" providesDirectionalDerivative="false">
  <SourceFiles>
   <File name="{i}_fmu.c"/>
   <File name="{i}.c"/>
  </SourceFiles>
 </CoSimulation>
 <UnitDefinitions>
{chr(10).join(ud)}
 </UnitDefinitions>
 <LogCategories>
  <Category name="logStatusError" description="errors: bad inputs, parameters, failed steps"/>
  <Category name="logStatusDiscard" description="refused inputs"/>
  <Category name="logStatusWarning" description="unconverged steps of an iterated scheme"/>
 </LogCategories>
 <DefaultExperiment startTime="0.0" stopTime="{_num(ex.scenario.numerics.t_end)}"
  stepSize="{_num(step)}"/>
 <ModelVariables>
{chr(10).join(rows)}
 </ModelVariables>
 <ModelStructure>
  <Outputs>
{outs}
  </Outputs>
  <InitialUnknowns>
{init}
  </InitialUnknowns>
 </ModelStructure>
</fmiModelDescription>
"""


def _scenario_rows(ex):
    from .export import scenario_rows

    return scenario_rows(ex)


def _c_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"').replace("%", "%%") + '"'


def _valve_blocks(ex) -> dict[str, str]:
    """The template's blocks for the valve component (:mod:`.valve`)."""
    from ..bench import layout as LY

    i = ex.ident
    law = f"(const {i}_inputs *)(c->u + 1)"
    outs = " ".join(f"c->y.{v.name} = NAN;" for v in ex.outputs)
    checks = []
    for k in range(len(ex.inputs)):
        checks.append(f"!isfinite(c->u[{k}]) || c->u[{k}] < limits[{k}].lo || "
                      f"c->u[{k}] > limits[{k}].hi")
    bad = " || ".join(checks) or "0"
    if ex.valve_input == "current":
        init = f"{i}_init(&c->p, &c->s, c->u[0]);"
        run = (f"status = {i}_step_current(&c->p, &c->s, c->u[0], n, {law}, &c->y);\n"
               "    k = n;")
        ev = f"{i}_eval_spool(&c->p, c->s.xs, {law}, &c->y)"
    else:
        init = ""
        run = f"status = {i}_eval_spool(&c->p, c->u[0], {law}, &c->y);\n    k = 0;"
        ev = f"{i}_eval_spool(&c->p, c->u[0], {law}, &c->y)"
    # an input out of its range: NaN outputs now, the step refuses it with the reason
    refresh = (f"    if ({bad}) {{ {outs} return; }}\n"
               f"    if ({ev} != SV_OK) {{ {outs} }}")
    return {"what": "valve component", "dt_expr": f"c->p.packed[{LY.I.dt}]",
            "whole_steps": "1" if ex.valve_input == "current" else "0",
            "init_call": init, "exit_init_call": init, "run_call": run,
            "refresh_body": refresh,
            "extra_fields": f"{i}_scenario sc; /* the scenario parameters, derived at the end "
                            "of initialization */",
            "prm_base": "&c->sc", "prm_what": "the scenario parameters (the scenario struct)",
            "default_params": (f"{i}_default_scenario(&c->sc);\n    "
                               f"{i}_default_params(&c->p);"),
            "derive_block": _derive_block(i, f"{i}_derive(&c->sc, &c->p)"),
            "copy_outputs": "", "unconverged": "0", "residual": "0.0",
            "n_packed": str(LY.N_PRM + len(ex.law) + 5)}


def _derive_block(i: str, call: str) -> str:
    """exitInitializationMode's derivation: ``call``, a refusal logged with the reason."""
    return ("    {\n"
            f"        int ds = {call};\n"
            "        if (ds != SV_OK) {\n"
            "            char why[512];\n"
            f"            {i}_explain(&c->sc, ds, why, sizeof why);\n"
            "            logf_(c, fmi2Error, \"logStatusError\", \"bad parameter: %s\", "
            "why);\n"
            "            return fmi2Error;\n"
            "        }\n"
            "    }\n")


def fmu_source(ex, guid: str) -> str:
    """The FMI 2.0 co-simulation wrapper (C99) of the export ``ex`` (the bench step, or the
    valve component)."""
    from .export import _c_double, status_codes

    i = ex.ident
    n_in = len(ex.inputs)
    n_out = len(ex.outputs)
    prm_idx = [k for *_, k in _param_rows(ex)]
    status_names = ", ".join(_c_str(t) for _n, _c, t in status_codes())
    lim = []
    for k, v in enumerate(ex.inputs):
        lo, hi, why = ex.limits[v.name]
        lim.append(f"    {{{_c_double(lo)}, {_c_double(hi)}, {_c_str(v.name)}, {_c_str(v.unit)}, "
                   f"{_c_str(why)}}}, /* [{k}] {lo!r} .. {hi!r} */")
    outs = "\n".join(f"        case {n_in + k}: value[j] = c->y.{v.name}; break;"
                     for k, v in enumerate(ex.outputs))
    prm_cases = ", ".join(str(k) for k in prm_idx)
    start = _starts(ex)
    values = {"ident": i, "model": ex.model.name, "n_in": n_in, "n_in_last": n_in - 1,
              "n_out_last": n_in + n_out - 1, "n_out": n_out, "n_prm": len(prm_idx),
              "guid": _c_str(guid), "prm_cases": prm_cases, "status_names": status_names,
              "limits": "\n".join(lim), "output_cases": outs,
              "start_inputs": " ".join(f"c->u[{k}] = {_c_double(start[v.name])};"
                                       for k, v in enumerate(ex.inputs))}
    if _is_valve(ex):
        values.update(_valve_blocks(ex))
    else:
        from ..bench import layout as LY

        values.update({
            "what": "bench step", "dt_expr": "c->p.dt", "whole_steps": "1",
            "init_call": f"{i}_init(&c->s);", "exit_init_call": "",
            "extra_fields": f"{i}_scenario sc; /* the scenario parameters, derived at the end "
                            "of initialization */",
            "prm_base": "&c->sc", "prm_what": "the scenario parameters (the scenario struct)",
            "default_params": (f"{i}_default_scenario(&c->sc);\n    "
                               f"{i}_default_params(&c->p);"),
            "derive_block": _derive_block(i, f"{i}_derive(&c->sc, &c->p, &c->s)"),
            "run_call": (f"status = {i}_run(&c->s, &c->p, c->u[0], c->u[1], c->u[2], n, "
                         "&c->y);\n    k = c->y.steps;"),
            "refresh_body": "    (void)c; /* the outputs are the state's */",
            "copy_outputs": "".join(f"c->y.{v.name} = c->s.{v.name}; " for v in ex.outputs),
            "unconverged": "c->y.unconverged", "residual": "c->y.residual",
            "n_packed": str(LY.N_PRM)})
    return Template((_HERE / "fmu_wrapper.c.in").read_text()).substitute(values)


#: FMI platforms the FMU is cross-built for when zig's C compiler is there (``pip install
#: ziglang``): platform -> (LLVM triple of the step's object, zig target, library suffix)
CROSS_PLATFORMS = {"linux64": ("x86_64-unknown-linux-gnu", "x86_64-linux-gnu", ".so"),
                   "win64": ("x86_64-pc-windows-gnu", "x86_64-windows-gnu", ".dll"),
                   "darwin64": ("x86_64-apple-darwin", "x86_64-macos", ".dylib")}


def _zig_cc() -> list[str] | None:
    import importlib.util
    import sys

    if importlib.util.find_spec("ziglang") is None:
        return None
    return [sys.executable, "-m", "ziglang", "cc"]


def _link(cmd: list[str]) -> None:
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    if r.returncode:
        raise ParameterError(f"native FMU: the C compile failed ({' '.join(cmd)}):\n{r.stderr}")


def build_fmu(ex, out: Path, cc: list[str] | None = None, cross: bool | None = None) -> Path:
    """Compile and zip the native FMU of export ``ex`` into ``out`` (atomically).

    The binary for this machine's platform is linked by its C compiler; with ``cross`` (default:
    when zig's compiler is installed) the other platforms of :data:`CROSS_PLATFORMS` are
    cross-built by zig too, their objects emitted from the same IR (built, not run, here)."""
    from ..io import atomic_path
    from . import NO_COMPILER, find_c_compiler
    from .codegen import emit_object
    from .export import _tag, host_triple, write_c
    from .valve import write_valve_c

    cc = cc or find_c_compiler()
    if cc is None:
        raise ParameterError(NO_COMPILER)
    zig = _zig_cc() if cross in (None, True) else None
    if cross and zig is None:
        raise ParameterError("native FMU: cross-building needs zig's C compiler: "
                             "pip install ziglang")
    values = (repr((ex.valve_input, ex.ehsv, ex.law)) if _is_valve(ex)
              else repr(sorted(ex.params.items())))
    guid = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "servovalve:" + ex.ident + ":" + ex.ir
                                + values)) + "}"
    i = ex.ident
    plat = fmi_platform()
    ext = {"linux": ".so", "darwin": ".dylib", "win": ".dll"}[plat.rstrip("0123456789")]
    with tempfile.TemporaryDirectory(prefix="servovalve_native_") as tmp:
        src = Path(tmp) / "sources"
        (write_valve_c if _is_valve(ex) else write_c)(ex, src)
        (src / f"{i}_fmu.c").write_text(fmu_source(ex, guid))
        for h in sorted(_HEADERS.glob("fmi2*.h")):
            (src / h.name).write_bytes(h.read_bytes())
        (src / "FMI_HEADERS.md").write_bytes((_HEADERS / "README.md").read_bytes())
        c_files = [str(src / f"{i}_fmu.c"), str(src / f"{i}.c")]
        libs = {plat: Path(tmp) / f"{i}{ext}"}
        obj = src / f"{i}_kernel.{_tag(host_triple())}.o"
        _link([*cc, "-std=c99", "-Wall", "-Werror", "-O2", "-fPIC", "-shared",
               "-fvisibility=default", *c_files, str(obj), "-I", str(src), "-lm", "-o",
               str(libs[plat])])
        for other, (triple, target, suffix) in CROSS_PLATFORMS.items():
            if zig is None or other == plat:
                continue
            o = src / f"{i}_kernel.{triple.split('-')[0]}-{other}.o"
            if not o.exists():
                o.write_bytes(emit_object(ex.ir, triple))
            libs[other] = Path(tmp) / other / f"{i}{suffix}"
            libs[other].parent.mkdir()
            _link([*zig, "-target", target, "-std=c99", "-Wall", "-Werror", "-O2", "-shared",
                   *c_files, str(o), "-I", str(src)] + (["-lm"] if other != "win64" else [])
                  + ["-o", str(libs[other])])
        out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(out) as part:
            with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
                z.writestr("modelDescription.xml", model_description(ex, guid))
                for p_, lib in libs.items():
                    z.write(lib, f"binaries/{p_}/{lib.name}")
                for f in sorted(src.iterdir()):
                    if f.is_file():
                        z.write(f, f"sources/{f.name}")
    return out
