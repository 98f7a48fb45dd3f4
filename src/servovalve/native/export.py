"""Build a native export: the C API around the compiled bench step, and the native FMU.

What is generated (``servovalve export --target c``, docs/native.md), for an identifier ``id``
(``sv_c5q`` for model C5q):

* ``id.h``: the status codes (the divergence guard's), the scenario struct (the tunable
  scenario parameters, :mod:`.derive`, with units and ranges), the parameter struct (the packed
  parameters of :data:`servovalve.bench.layout.PARAMS`, their units and meaning in comments), the
  state struct (:data:`~servovalve.bench.layout.STATES`), the output struct (the bench FMU's
  outputs, :func:`servovalve.fmi._vars.io_layout`), and the functions;
* ``id.c``: the C99 wrapper: the scenario's parameter values (exact hexadecimal literals), the
  state at rest, the range checks and ``derive``, the step;
* ``id_kernel.ll``: the LLVM IR of the step (:mod:`.codegen`) and of the derivation
  (:mod:`.derive`), the source the objects are built from (``clang -c`` compiles it for any
  target);
* ``id_kernel.<target>.o``: that IR compiled for the host and embedded targets;
* ``id_example.c``: a 1 kHz loop with the export's command, load and supply; ``README.md``.

No heap, no globals: the caller owns the structs.
"""

from __future__ import annotations

import dataclasses
import math
import platform
import re
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..params import ParameterError

__all__ = ["NativeExport", "prepare", "export_c", "export_native_fmu", "STATE_INFO",
           "status_codes", "bench_inputs", "identifier"]

#: Step states: name -> (unit, meaning); the formulation slots z0..z3 are named by the model's
#: formulation (its STATES) where used.
STATE_INFO: dict[str, tuple[str, str]] = {
    "theta": ("-", "EHSV first-stage state (fraction of the spool's travel)"),
    "theta_dot": ("1/s", "its rate (or the spool speed, EHSV order 2)"),
    "xs": ("m", "spool displacement"),
    "xj": ("m", "jack position from mid-stroke"),
    "dxj": ("m/s", "jack speed"),
    "i_com": ("-", "profile index of the Python loop (unused by the step)"),
    "i_fr": ("-", "profile index of the Python loop (unused by the step)"),
    "i_psr": ("-", "profile index of the Python loop (unused by the step)"),
    "p12": ("Pa", "load pressure P1 - P2"),
    "p1": ("Pa", "chamber-1 pressure (gauge; models with port pressures)"),
    "p2": ("Pa", "chamber-2 pressure (gauge; models with port pressures)"),
    "qj": ("m^3/s", "valve flow to the jack"),
    "current": ("A", "servo-amplifier current (saturated)"),
    "i_hys": ("A", "torque-motor hysteresis play centre"),
    "i_thr": ("A", "spool threshold play centre"),
    "pj1": ("Pa", "chamber-1 pressure at the jack end of line 1 (= p1 without lines)"),
    "pj2": ("Pa", "chamber-2 pressure at the jack end of line 2 (= p2 without lines)"),
    # lines between valve and jack (servovalve.formulations.line; 0 without lines)
}
#: line states (servovalve.formulations.line; 0 without lines): l{j}p{k}, l{j}q{k}
LINE_STATE_INFO = {"p": ("Pa", "line {j}: pressure of node {k} (the last one is chamber {j})"),
                   "q": ("m^3/s", "line {j}: flow of segment {k}, towards the jack")}


def _status_codes() -> tuple[tuple[str, int, str], ...]:
    from ..bench import kernel as K

    names = ("SV_OK", "SV_NONFINITE", "SV_DIVERGED", "SV_UNRESOLVED")
    codes = (K.STATUS_OK, K.STATUS_NONFINITE, K.STATUS_DIVERGED, K.STATUS_UNRESOLVED)
    return tuple((n, c, K.STATUS_NAMES[c]) for n, c in zip(names, codes, strict=True))


def status_codes() -> tuple[tuple[str, int, str], ...]:
    """(C macro, code, meaning) of the step's status: the divergence guard's codes."""
    return _status_codes()


def identifier(model: str) -> str:
    """C identifier prefix of an export: ``sv_`` + the model's name in lower case."""
    return "sv_" + re.sub(r"\W", "_", model.lower())


@dataclass
class NativeExport:
    """Everything an export writes, computed from one model and scenario."""

    model: Any
    scenario: Any
    scheme: str
    kind: int
    ident: str
    params: dict[str, float]
    state: list[float]
    outputs: list[Any]
    inputs: list[Any]
    limits: dict[str, tuple[float, float, str]]
    ir: str
    #: CPU the host object is compiled for: "generic" (every CPU of the triple) or "host"
    cpu: str = "generic"
    #: the scenario parameters tunable at instantiation (``section.name``, derive.INPUTS order)
    tunable: tuple = ()
    #: the export's values of every derive.INPUTS, and its derive.CONSTANTS
    u0: tuple = ()
    kconst: tuple = ()
    #: the export's values the cross-parameter rules read (derive.fixed_values)
    fixed: dict = None  # type: ignore[assignment]

    @property
    def maxit(self) -> int:
        from ..formulations.dispatch import kernel_entry

        return int(kernel_entry(self.kind)[2])


def prepare(model: str, scenario: Any = None, *, scheme: str = "default",
            gains: str | None = None, component: str = "bench",
            compile_step: bool = True, cpu: str = "generic", valve_input: str = "spool"
            ) -> Any:
    """Validate, pack and compile one export (nothing written); ``compile_step`` False leaves
    the step's IR empty (the C text alone, e.g. to check that it compiles); ``cpu`` "host"
    compiles the host's object for this machine's CPU (default "generic": any CPU of the triple).
    ``component`` "valve" gives a :class:`~servovalve.native.valve.ValveExport` (``valve_input``
    "spool" or "current" names the FMU's drive; the C API has both).

    Raises
    ------
    ParameterError
        Unknown model, a bad scenario, a component or scheme that does not apply.
    """
    from ..bench import layout as LY
    from ..bench.run import initial_state, initial_state_problem, pack, run_valve
    from ..bench.scenario import default_scenario, load_scenario
    from ..fmi._vars import input_limits, io_layout
    from ..valves.registry import get_model
    from . import codegen

    m = get_model(model)
    if component not in ("bench", "valve"):
        raise ParameterError(f"export --component {component}: choose bench or valve")
    if scenario is None:
        sc = default_scenario()
    elif isinstance(scenario, str | Path):
        sc = load_scenario(scenario)
    else:
        sc = scenario
    if gains is not None:
        sc = sc.updated(scenario={"gains": gains})
    if component == "valve":
        from .valve import prepare_valve

        if scheme != "default":
            raise ParameterError(f"export --component valve: scheme {scheme!r} applies to the "
                                 "bench's implicit step only (the valve law is steady)")
        return prepare_valve(m, sc, valve_input, compile_step, cpu)
    valve = run_valve(m, sc)
    prm = pack(m, sc, valve, scheme)
    kind = int(prm[LY.I.kind])  # the scheme's code, with lines its line variant's
    st = initial_state(m, sc, valve)
    why = initial_state_problem(m, st, prm)
    if why is not None:
        raise ParameterError(why)
    ident = identifier(m.name)
    ins, outs = io_layout("bench", m)
    u0 = {"com": sc.com(0.0), "fr": sc.fr(0.0), "psr": sc.psr(0.0)}
    limits = input_limits("bench", m, sc, valve, u0)
    ir = ""
    if compile_step:
        from .derive import derive_ir

        ir = link_ir(codegen.kernel_ir(kind, f"{ident}_kernel"),
                     derive_ir(kind, f"{ident}_derive_kernel"))
    from . import derive as D

    return NativeExport(m, sc, scheme, kind, ident,
                        {n: float(prm[i]) for i, n in enumerate(LY.PARAM_NAMES)},
                        [float(x) for x in st], outs, ins, limits, ir, cpu,
                        D.tunable(m, sc), tuple(D.input_values(m, sc, valve)),
                        tuple(D.constant_values(m, sc, valve)), D.fixed_values(m, sc, valve))


def link_ir(*texts: str) -> str:
    """One LLVM module of the modules ``texts`` (the step and the derivation)."""
    import llvmlite.binding as llvm

    mod = llvm.parse_assembly(texts[0])
    for t in texts[1:]:
        mod.link_in(llvm.parse_assembly(t))
    mod.verify()
    return str(mod)


def _field(name: str) -> str:
    return name.replace(".", "_")


def scenario_rows(ex: NativeExport) -> list[tuple[str, str, str, Any, float]]:
    """(name, unit, description, Bounds, the export's value) of the tunable parameters."""
    from .derive import INPUT_NAMES, input_rows

    vals = dict(zip(INPUT_NAMES, ex.u0, strict=True))
    return [(n, u, d, b, vals[n]) for n, u, d, b in input_rows(ex.tunable)]


def fixed_at_export(ex: NativeExport) -> list[str]:
    """The scenario parameters `servovalve params` lists that the export fixes (sections
    named, a whole table as ``section.*``)."""
    import dataclasses

    from ..params import DEFAULT_COMPONENTS

    out = []
    for cls in DEFAULT_COMPONENTS:
        names = [f"{cls.section}.{f.name}" for f in dataclasses.fields(cls)]
        fixed = [n for n in names if n not in ex.tunable]
        out += [f"{cls.section}.*"] if len(fixed) == len(names) else fixed
    return out


# ---- C text ----------------------------------------------------------------------------------


def _c_double(x: float) -> str:
    """An exact C99 double literal (hexadecimal), with the decimal value beside it."""
    if math.isnan(x):
        return "(0.0 / 0.0)"
    if math.isinf(x):
        return "(1.0 / 0.0)" if x > 0 else "(-1.0 / 0.0)"
    return float(x).hex()


def _comment(text: str) -> str:
    return text.replace("*/", "* /")


def _slot_names(ex: NativeExport) -> dict[str, str]:
    names = {}
    for k, n in enumerate(ex.model.strategy.states):
        names[f"z{k}"] = n
    return names


def _state_rows(ex: NativeExport) -> list[tuple[str, str, str]]:
    from ..bench import layout as LY

    slots = _slot_names(ex)
    rows = []
    for n in LY.STATES:
        if n in slots:
            unit = "Pa"
            text = f"formulation slot: {slots[n]} ({ex.model.strategy.name} formulation)"
        elif n.startswith("z"):
            unit, text = "-", "formulation slot (unused by this model)"
        elif n in LY.LINE_STATES:
            unit, text = LINE_STATE_INFO[n[2]]
            text = text.format(j=n[1], k=n[3:])
        else:
            unit, text = STATE_INFO[n]
        rows.append((n, unit, text))
    return rows


def header_text(ex: NativeExport) -> str:
    from .. import __version__
    from ..bench import layout as LY
    from . import codegen

    i, up = ex.ident, ex.ident.upper()
    sc = ex.scenario
    L = []
    a = L.append
    a(f"/* {i}.h: servovalve {ex.model.name} EHA bench step (C99).")
    a(" *")
    a(f" * Generated by servovalve {__version__} (`servovalve export`) from scenario "
      f"'{_comment(sc.name)}',")
    a(f" * kernel code {ex.kind} ({ex.model.strategy.name} formulation, scheme "
      f"'{ex.scheme}'), solver step dt = {ex.params['dt']!r} s.")
    a(" * The step is the numba kernel's own compiled code (LLVM IR in "
      f"{i}_kernel.ll, digest {codegen.ir_digest(ex.ir)}).")
    a(" * No heap, no globals: the caller owns the structs. README.md says how to build it.")
    a(" */")
    a(f"#ifndef {up}_H")
    a(f"#define {up}_H")
    a("")
    a("#include <stdint.h>")
    a("")
    a("#ifdef __cplusplus")
    a('extern "C" {')
    a("#endif")
    a("")
    a("/* Status of a step: the divergence guard's codes (the state is left at the start of a "
      "step that fails). */")
    a("#ifndef SV_STATUS_CODES")
    a("#define SV_STATUS_CODES")
    for name, code, text in _status_codes():
        a(f"#define {name} {code} /* {_comment(text)} */")
    a("#define SV_INTERNAL (-1) /* the compiled step reported an internal error */")
    a("#endif")
    a("")
    a(f"/* The solver step: one {i}_step call advances the state by it. */")
    a(f"#define {up}_DT {_c_double(ex.params['dt'])} /* solver step [s] = {ex.params['dt']!r} */")
    a(f"#define {up}_MAXIT {ex.maxit} /* most iterations of the implicit solve in one step "
      "(1: closed form, no iteration) */")
    a(f"#define {up}_N_PARAMS {LY.N_PRM}")
    a(f"#define {up}_N_STATES {LY.N_STATE}")
    a("")
    a("/* Parameters: every value the step reads, SI units, derived values included (the "
      "EHSV's exact discrete")
    a(f" * update for dt, the guard's bounds, ...): {i}_derive computes them from a scenario "
      "struct; kind and code")
    a(" * select the compiled law (do not change them). */")
    a("typedef struct {")
    for n, unit, text in LY.PARAMS:
        a(f"    double {n}; /* [{unit}] {_comment(text)} */")
    a(f"}} {i}_params;")
    a("")
    a("/* Run state, advanced by each step. */")
    a("typedef struct {")
    for n, unit, text in _state_rows(ex):
        a(f"    double {n}; /* [{unit}] {_comment(text)} */")
    a(f"}} {i}_state;")
    a("")
    a("/* Outputs of a step (the values at the end of the step). */")
    a("typedef struct {")
    for v in ex.outputs:
        text = re.sub(r"\s*\[[^\]]*\](, range .*)?$", "", v.description)  # the unit once
        a(f"    double {v.name}; /* [{v.unit}] {_comment(text)} */")
    a("    double residual; /* [Pa] worst residual of the call's iterated solves (0: closed "
      "form) */")
    a("    long unconverged; /* steps of the call whose iteration stopped at the cap unconverged "
      "*/")
    a("    long steps; /* solver steps the call did (fewer than asked: the guard stopped it) */")
    a(f"}} {i}_outputs;")
    a("")
    from .derive import fixed_reasons

    L.extend(scenario_decl(ex, fixed_reasons(ex.model, ex.scenario, ex.tunable)))
    a("/* The export's scenario values. */")
    a(f"void {i}_default_scenario({i}_scenario *sc);")
    a("/* The packed parameters and the state at rest of scenario *sc (the same derivation as "
      "servovalve's")
    a(" * pack_values, compiled). Returns SV_OK, or a code above (then *p and *s are untouched; "
      f"{i}_explain")
    a(" * says why). s may be NULL. */")
    a(f"int {i}_derive(const {i}_scenario *sc, {i}_params *p, {i}_state *s);")
    a("/* The reason for status st of a derive call on *sc, naming the parameter, its value, "
      "unit and range. */")
    a(f"void {i}_explain(const {i}_scenario *sc, int st, char *buf, unsigned long n);")
    a("")
    a("/* The scenario's parameter values. */")
    a(f"void {i}_default_params({i}_params *p);")
    a(f"/* The state at rest for the scenario's inputs at t = 0 (com = {sc.com(0.0)!r} m, "
      f"fr = {sc.fr(0.0)!r} N, psr = {sc.psr(0.0)!r} Pa). */")
    a(f"void {i}_init({i}_state *s);")
    a("/* Advance the state by one solver step dt, inputs at the end of the step: com [m] "
      "position command,")
    a(" * fr [N] load (> 0 opposes xj > 0), psr [Pa] supply minus return pressure. Returns SV_OK "
      "or the")
    a(" * guard's code (then *s is unchanged); fills *out (may be NULL) either way. */")
    a(f"int {i}_step({i}_state *s, const {i}_params *p, double com, double fr, double psr,")
    a(f"    {i}_outputs *out);")
    a("/* Advance by n solver steps with the inputs held (zero-order hold, e.g. one tick of a "
      "1 kHz loop).")
    a(" * Stops at the first step the guard refuses: *s is then the state before it and "
      "out->steps says")
    a(" * how many were done. Returns SV_OK or the guard's code. */")
    a(f"int {i}_run({i}_state *s, const {i}_params *p, double com, double fr, double psr, long n,")
    a(f"    {i}_outputs *out);")
    a("")
    a("/* The compiled step itself (the object file): parameters and state as arrays "
      "in struct order. */")
    args = ", ".join(f"{t}{'' if t.endswith('*') else ' '}{n}"
                     for n, t, _ in codegen.KERNEL_ARGS)
    a(f"int32_t {i}_kernel({args});")
    from .derive import DERIVE_ARGS

    dargs = ", ".join(f"{t}{'' if t.endswith('*') else ' '}{n}" for n, t, _ in DERIVE_ARGS)
    a(f"int32_t {i}_derive_kernel({dargs});")
    a("")
    a("#ifdef __cplusplus")
    a("}")
    a("#endif")
    a("")
    a(f"#endif /* {up}_H */")
    return "\n".join(L) + "\n"


def scenario_decl(ex: Any, reasons: list[tuple[str, str]]) -> list[str]:
    """The header's scenario struct (the tunable scenario parameters with unit and range, the
    fixed ones with ``reasons``) and derive's status codes, for the bench and the valve
    component."""
    i, up = ex.ident, ex.ident.upper()
    L: list[str] = []
    a = L.append
    a("/* The scenario parameters tunable at instantiation (servovalve params: section.name "
      "as section_name),")
    a(" * SI units, allowed range from the parameter tables. The rest of the scenario is fixed "
      "at export")
    a(" * (README.md lists it). Fixed, and why:")
    for what, why in reasons:
        a(f" *   {_comment(what)}: {_comment(why)}.")
    a(" */")
    a("typedef struct {")
    for n, unit, text, b, _x in scenario_rows(ex):
        a(f"    double {_field(n)}; /* [{unit}] {n}, {b}: {_comment(text)} */")
    if not ex.tunable:
        a("    double unused; /* nothing is tunable */")
    a(f"}} {i}_scenario;")
    a("")
    a(f"#define {up}_BAD_VALUE 100 /* + k: scenario field k (struct order) is not finite or "
      "out of its range */")
    a(f"#define {up}_BAD_COMBINATION 200 /* + r: a cross-parameter rule r is broken */")
    a(f"#define {up}_REST_MOVED 300 /* the spool's position at rest moved: the export's state "
      "at rest no longer holds */")
    a(f"#define {up}_LINE_DT 301 /* numerics.dt is too coarse for the lines */")
    a(f"#define {up}_REST_UNSOLVED 302 /* no converged port pressures at rest */")
    a(f"#define {up}_GAINS_REFUSED 303 /* the gains give a null band the model refuses */")
    a(f"#define {up}_BAND_KEPT 304 /* a gain moved the null band the export keeps */")
    a(f"#define {up}_GAINS_RANGE 305 /* the gains from the HF geometry leave their range */")
    a(f"#define {up}_OIL_RANGE 306 /* the named fluid's rho, mu or beta leave the [fluid] "
      "table's range */")
    a(f"#define {up}_OIL_BETA 307 /* the supply or the load is beyond the named fluid's linear "
      "compressibility */")
    a("")
    return L


def source_text(ex: NativeExport) -> str:
    from ..bench import layout as LY

    i = ex.ident
    L = []
    a = L.append
    a(f"/* {i}.c: the C99 wrapper of the compiled {ex.model.name} bench step ({i}.h). */")
    a("#include <math.h>")
    a("#include <stdio.h>")
    a("#include <string.h>")
    a(f'#include "{i}.h"')
    a("")
    a("/* the structs are read by the compiled step as arrays of doubles */")
    a(f"typedef char {i}_params_are_packed[(sizeof({i}_params) == {LY.N_PRM} * sizeof(double)) "
      "? 1 : -1];")
    a(f"typedef char {i}_state_is_packed[(sizeof({i}_state) == {LY.N_STATE} * sizeof(double)) "
      "? 1 : -1];")
    a("")
    a(f"void {i}_default_params({i}_params *p)")
    a("{")
    for n in LY.PARAM_NAMES:
        x = ex.params[n]
        a(f"    p->{n} = {_c_double(x)}; /* {x!r} */")
    a("}")
    a("")
    a(f"void {i}_init({i}_state *s)")
    a("{")
    for n, x in zip(LY.STATES, ex.state, strict=True):
        a(f"    s->{n} = {_c_double(x)}; /* {x!r} */")
    a("}")
    a("")
    L.extend(_derive_text(ex))
    a(f"int {i}_run({i}_state *s, const {i}_params *p, double com, double fr, double psr, long n,")
    a(f"    {i}_outputs *out)")
    a("{")
    a("    double info[3] = {0.0, 0.0, 0.0};")
    a(f"    int32_t status = {i}_kernel((const double *)p, (double *)s, com, fr, psr, "
      "(int64_t)n, info);")
    a("    if (out) {")
    for v in ex.outputs:
        a(f"        out->{v.name} = s->{v.name};")
    a("        out->steps = (long)info[0];")
    a("        out->residual = info[1];")
    a("        out->unconverged = (long)info[2];")
    a("    }")
    a("    return status < 0 ? SV_INTERNAL : (int)status;")
    a("}")
    a("")
    a(f"int {i}_step({i}_state *s, const {i}_params *p, double com, double fr, double psr,")
    a(f"    {i}_outputs *out)")
    a("{")
    a(f"    return {i}_run(s, p, com, fr, psr, 1, out);")
    a("}")
    return "\n".join(L) + "\n"


def _derive_text(ex: Any, base: list[float] | None = None, n_out: int | None = None,
                 proto: str | None = None, store: tuple[str, ...] | None = None) -> list[str]:
    """The C of default_scenario, derive and explain; for the bench by default, or (the valve
    component) with the compiled derivation's ``base`` values, the size ``n_out`` of its
    second output, the prototype ``proto`` of derive and the C lines ``store`` that copy
    ``prm`` and ``st`` into the caller's structs."""
    from ..bench import layout as LY
    from .derive import INPUT_NAMES, consistency_rules

    i, up = ex.ident, ex.ident.upper()
    if base is None:
        base = [ex.params[n] for n in LY.PARAM_NAMES] + list(ex.state)
        n_out = LY.N_STATE
        proto = f"int {i}_derive(const {i}_scenario *sc, {i}_params *p, {i}_state *s)"
        store = (f"    for (k = 0; k < {LY.N_PRM}; ++k)",
                 "        ((double *)p)[k] = prm[k];",
                 "    if (s)",
                 f"        for (k = 0; k < {LY.N_STATE}; ++k)",
                 "            ((double *)s)[k] = st[k];")
    rows = scenario_rows(ex)
    rules = consistency_rules(ex.model, ex.tunable, ex.fixed)
    dt_expr = ("sc->numerics_dt" if "numerics.dt" in ex.tunable
               else f"{i}_u0[{INPUT_NAMES.index('numerics.dt')}]")
    L = []
    a = L.append

    def arr(name: str, xs) -> None:
        a(f"static const double {name}[{max(1, len(xs))}] = {{")
        for x in xs:
            a(f"    {_c_double(x)}, /* {x!r} */")
        if not xs:
            a("    0.0")
        a("};")

    a("/* the export's values of every scenario parameter the derivation reads "
      "(servovalve.native.derive.INPUTS) */")
    arr(f"{i}_u0", list(ex.u0))
    a("/* the export's constants (servovalve.native.derive.CONSTANTS) */")
    arr(f"{i}_k", list(ex.kconst))
    a("/* the export's packed parameters, then its state at rest */")
    arr(f"{i}_base", base)
    a("static const struct { const char *name, *unit; double lo, hi; int lo_open, hi_open; } "
      f"{i}_ranges[{max(1, len(rows))}] = {{")
    for n, unit, _t, b, _x in rows:
        a(f'    {{"{n}", "{_comment(unit)}", {_c_double(b.lo)}, {_c_double(b.hi)}, '
          f"{int(b.lo_open)}, {int(b.hi_open)}}},")
    if not rows:
        a('    {"", "", 0.0, 0.0, 0, 0}')
    a("};")
    a(f"static const char *const {i}_rules[{max(1, len(rules))}][2] = {{")
    for _c, n, why in rules:
        a(f'    {{"{n}", "{_comment(why)}"}},')
    if not rules:
        a('    {"", ""}')
    a("};")
    a("")
    a(f"void {i}_default_scenario({i}_scenario *sc)")
    a("{")
    for n, _u, _t, _b, x in rows:
        a(f"    sc->{_field(n)} = {_c_double(x)}; /* {x!r} */")
    if not rows:
        a("    sc->unused = 0.0;")
    a("}")
    a("")
    a(proto)
    a("{")
    a("    const double *x = (const double *)sc;")
    a(f"    double u[{len(INPUT_NAMES)}], prm[{LY.N_PRM}], st[{n_out}], work[68];")
    a("    int k;")
    a(f"    for (k = 0; k < {len(rows)}; ++k) {{")
    a(f"        double v = x[k], lo = {i}_ranges[k].lo, hi = {i}_ranges[k].hi;")
    a(f"        if (!isfinite(v) || ({i}_ranges[k].lo_open ? !(v > lo) : !(v >= lo))")
    a(f"                || ({i}_ranges[k].hi_open ? !(v < hi) : !(v <= hi)))")
    a(f"            return {up}_BAD_VALUE + k;")
    a("    }")
    for r, (cond, _n, _w) in enumerate(rules):
        a(f"    if ({cond})")
        a(f"        return {up}_BAD_COMBINATION + {r};")
    a(f"    for (k = 0; k < {len(INPUT_NAMES)}; ++k)")
    a(f"        u[k] = {i}_u0[k];")
    for n, *_r in rows:
        a(f"    u[{INPUT_NAMES.index(n)}] = sc->{_field(n)};")
    a(f"    k = (int){i}_derive_kernel(u, {i}_u0, {i}_k, {i}_base, prm, st, work);")
    a("    if (k != 0)")
    a(f"        return k == 1 ? {up}_REST_MOVED : k == 2 ? {up}_LINE_DT : k == 3 ? "
      f"{up}_REST_UNSOLVED : k == 4 ? {up}_GAINS_REFUSED : k == 5 ? {up}_BAND_KEPT : "
      f"k == 6 ? {up}_GAINS_RANGE : k == 7 ? {up}_OIL_RANGE : k == 8 ? {up}_OIL_BETA : "
      "SV_INTERNAL;")
    L.extend(store)
    a("    return SV_OK;")
    a("}")
    a("")
    a(f"void {i}_explain(const {i}_scenario *sc, int st, char *buf, unsigned long n)")
    a("{")
    a("    const double *x = (const double *)sc;")
    a("    if (!buf || n == 0)")
    a("        return;")
    a(f"    if (st >= {up}_BAD_VALUE && st < {up}_BAD_VALUE + {len(rows)}) {{")
    a(f"        int k = st - {up}_BAD_VALUE;")
    a("        snprintf(buf, n, \"%s = %.17g %s is out of range %s%g, %g%s %s\", "
      f"{i}_ranges[k].name,")
    a(f"                 x[k], {i}_ranges[k].unit, {i}_ranges[k].lo_open ? \"(\" : \"[\", "
      f"{i}_ranges[k].lo,")
    a(f"                 {i}_ranges[k].hi, {i}_ranges[k].hi_open ? \")\" : \"]\", "
      f"{i}_ranges[k].unit);")
    a(f"    }} else if (st >= {up}_BAD_COMBINATION && st < {up}_BAD_COMBINATION + "
      f"{len(rules)}) {{")
    a(f"        int r = st - {up}_BAD_COMBINATION, k;")
    a("        double v = 0.0;")
    a(f"        for (k = 0; k < {len(rows)}; ++k)")
    a(f"            if (strcmp({i}_ranges[k].name, {i}_rules[r][0]) == 0)")
    a("                v = x[k];")
    a(f"        snprintf(buf, n, \"%s = %.17g: %s\", {i}_rules[r][0], v, {i}_rules[r][1]);")
    a(f"    }} else if (st == {up}_REST_MOVED) {{")
    a("        snprintf(buf, n, \"the spool's position at rest moves (ehsv.xs_bias, ehsv.tm_gain, "
      "ehsv.imax, controller.ga with com(0) != 0, the coil): this model's state at rest is "
      "the export's (its static solve is not compiled); export again with these values\");")
    a(f"    }} else if (st == {up}_LINE_DT) {{")
    a("        snprintf(buf, n, \"numerics.dt = %.17g s is too coarse for the lines (line.l1, "
      "line.l2, line.bore, line.wall, fluid.beta): the step must keep omega*dt <= 0.1 at their "
      f"first resonance\", {dt_expr});")
    a(f"    }} else if (st == {up}_REST_UNSOLVED) {{")
    a("        snprintf(buf, n, \"the static solver found no converged port pressures at rest "
      "or, for SQ's lap ratio, at null (hf.c_r, hf.w, the laps hf.lap_*, hf.clk, "
      "fluid.re_cr): a nearly sealed valve; raise hf.c_r or reduce the laps\");")
    a(f"    }} else if (st == {up}_GAINS_REFUSED) {{")
    a("        snprintf(buf, n, \"the null band of gains.gp with gains.ql has a flow-gain ratio "
      "r = GP*a/PSR_nom - u/q outside (0, 9): at or above 9 square-root edges cannot give "
      "this pressure gain with this leakage (lower gains.gp or raise gains.ql); at or below 0 "
      "the under-lap u of the laps hf.lap_* is too large for it (use model HF)\");")
    a(f"    }} else if (st == {up}_BAND_KEPT) {{")
    a("        snprintf(buf, n, \"with gains.ql_clk > 0 the null band is the root of the "
      "stand's reading, which the export keeps: gains.gp, gains.gq, gains.psr_nom, gains.ql, "
      "gains.ql_clk, supply.psr_nom, hf.*, fluid.rho, fluid.mu, fluid.re_cr (with laps also "
      "supply.pr and fluid.p_cav) are then the export's; export again with these values\");")
    from ..valves.gains import _gain_bounds

    a(f"    }} else if (st == {up}_GAINS_RANGE) {{")
    a("        snprintf(buf, n, \"the simplified gains from the HF geometry, GP = "
      f"32*mu*Cd*sqrt(PSR_nom/rho)/(pi*c_r^2) in {_gain_bounds('gp')} Pa/m and GQ = "
      f"Cd*w*sqrt(PSR_nom/rho) in {_gain_bounds('gq')} m^2/s, leave their range (hf.c_r, "
      "hf.w, hf.cd, fluid.rho, fluid.mu, supply.psr_nom): the simplified models cannot "
      "represent this valve\");")
    from ..bench.scenario import OIL_FRACTION as _OF
    from ..params import Fluid as _Fl

    _fb = {f.name: f.metadata["bounds"] for f in dataclasses.fields(_Fl)}
    a(f"    }} else if (st == {up}_OIL_RANGE) {{")
    a("        snprintf(buf, n, \"the named fluid (oil.fluid) at oil.temperature and the chambers' "
      "null pressure supply.pr + supply.psr_nom/2 gives fluid.rho, fluid.mu or fluid.beta "
      f"outside the [fluid] table's range (rho {_fb['rho']} kg/m^3, mu {_fb['mu']} Pa s, "
      f"beta {_fb['beta']} Pa)\");")
    a(f"    }} else if (st == {up}_OIL_BETA) {{")
    a("        snprintf(buf, n, \"the supply supply.pr + max(profiles.psr, supply.psr_nom) or the "
      "largest load on the smaller jack area needs a pressure beyond "
      f"{_OF:g} x the named fluid's fluid.beta (oil.temperature, oil.air, oil.n_air): the "
      "oil's linear compressibility does not hold\");")
    a("    } else if (st == SV_OK) {")
    a("        snprintf(buf, n, \"ok\");")
    a("    } else {")
    a("        snprintf(buf, n, \"internal error %d of the compiled derivation\", st);")
    a("    }")
    a("}")
    a("")
    return L


def example_text(ex: NativeExport) -> str:
    i = ex.ident
    sc = ex.scenario
    n_tick = max(1, round(1e-3 / ex.params["dt"]))
    return f"""/* {i}_example.c: the {ex.model.name} bench in a 1 kHz loop ({n_tick} solver steps of
 * dt = {ex.params['dt']!r} s per tick); prints t, xj, p12 every 10 ms and stops on a bad status. */
#include <stdio.h>
#include "{i}.h"

int main(void)
{{
    {i}_params p;
    {i}_state s;
    {i}_outputs y;
    int tick, k, status = SV_OK;
    const double com = {0.1 * sc.jack.xj_max!r}; /* a step to 10 % of the stroke [m] */
    const double fr = {sc.fr(0.0)!r}, psr = {sc.psr(0.0)!r};

    {i}_default_params(&p);
    {i}_init(&s);
    for (tick = 0; tick < 200 && status == SV_OK; ++tick) {{ /* 0.2 s at 1 kHz */
        for (k = 0; k < {n_tick} && status == SV_OK; ++k)
            status = {i}_step(&s, &p, com, fr, psr, &y);
        if (tick % 10 == 9)
            printf("%.3f %.9e %.9e\\n", (tick + 1) * 1e-3, y.xj, y.p12);
    }}
    if (status != SV_OK) {{
        fprintf(stderr, "step failed with status %d\\n", status);
        return 1;
    }}
    return 0;
}}
"""


def readme_text(ex: NativeExport, objects: list[tuple[str, str]]) -> str:
    from .. import __version__

    i = ex.ident
    host = objects[0][1]
    host_cpu = ("tuned to the exporting machine's CPU" if ex.cpu == "host"
                else "any CPU of the triple")
    tunable_md = "\n".join(f"* `{n}` [{u}] in {b}, export value {x!r}: {d}"
                           for n, u, d, b, x in scenario_rows(ex)) or "* none"
    from .derive import DERIVED_GAINS, gains_derived

    derived = gains_derived(ex.model, ex.scenario) if ex.tunable else ()
    if derived:
        tunable_md += ("\n\nThe simplified gains " + ", ".join(f"`gains.{g}`" for g in derived)
                       + " are derived at instantiation from the parameters they follow from ("
                       + "; ".join(f"{g}: " + ", ".join(f"`{n}`" for n in DERIVED_GAINS[g])
                                   for g in derived)
                       + "), as the analytic gains of `servovalve.valves.gains.analytic_gains`.")
    from .derive import fixed_reasons

    why_md = "\n".join(f"* {what}: {why}." for what, why in
                       fixed_reasons(ex.model, ex.scenario, ex.tunable))
    lines = "\n".join(f"| `{f}` | the step compiled for {t}"
                      + (f" (the host; {host_cpu})" if k == 0 else "") + " |"
                      for k, (t, f) in enumerate(objects))
    return f"""# {i}: servovalve {ex.model.name} EHA bench step in C

Generated by servovalve {__version__} (`servovalve export --model {ex.model.name} --target c`)
from scenario `{ex.scenario.name}`: kernel code {ex.kind} ({ex.model.strategy.name}
formulation, scheme `{ex.scheme}`), solver step dt = {ex.params['dt']!r} s.

| file | what it is |
|---|---|
| `{i}.h` | the API: status codes, parameter, state and output structs, functions |
| `{i}.c` | C99 wrapper: the scenario's values, the state at rest, the step |
| `{i}_kernel.ll` | the step's LLVM IR: the numba kernel's own compiled code |
{lines}
| `{i}_example.c` | a 1 kHz loop |

## Build

```sh
gcc -std=c99 -Wall -Werror -O2 -c {i}.c
gcc -std=c99 -Wall -Werror -O2 {i}_example.c {i}.o {host} -lm -o example
./example
```

Cross-compiling: the same with `aarch64-linux-gnu-gcc` and the aarch64 object (or
`arm-linux-gnueabihf-gcc` and the armv7 object). For any other target, compile the IR with clang:
`clang --target=<triple> -O2 -c {i}_kernel.ll -o {i}_kernel.o` (it names the target in its
first lines; clang overrides it). The objects need `sqrt`, `exp`, `pow` and `log10` from libm (and
`memset`, `memcpy`) and nothing else.

## Call

```c
#include "{i}.h"
{i}_scenario sc;  {i}_params p;  {i}_state s;  {i}_outputs y;  char why[512];
{i}_default_scenario(&sc);   /* the export's scenario values (SI) */
sc.jack_mass = 12.0;         /* a tunable scenario parameter (below) */
int bad = {i}_derive(&sc, &p, &s);   /* packed parameters, state at rest */
if (bad != SV_OK) {{ {i}_explain(&sc, bad, why, sizeof why); /* parameter, value, unit, range */ }}
/* or the export's values as they are: {i}_default_params(&p); {i}_init(&s); */
/* every dt = {ex.params['dt']!r} s: inputs at the end of the step */
int status = {i}_step(&s, &p, com_m, load_n, supply_pa, &y);
if (status != SV_OK) {{ /* SV_NONFINITE, SV_DIVERGED, SV_UNRESOLVED: the state is unchanged */ }}
```

One call is one solver step dt (a 1 kHz controller calls it
{max(1, round(1e-3 / ex.params['dt']))} times per tick). The step does a fixed amount of
work: at most {ex.maxit} iteration(s) of its implicit solve. No heap, no globals, no I/O; the
structs belong to the caller (one state per simulated bench).

## Scenario parameters

Tunable ({i}_scenario, checked against these ranges by {i}_derive):

{tunable_md}

Fixed at export (export again to change them): {", ".join(f"`{n}`" for n in fixed_at_export(ex))}.

Why:

{why_md}
"""


# ---- building ----------------------------------------------------------------------------------


def host_triple() -> str:
    """The LLVM triple of the machine running the export."""
    import llvmlite.binding as llvm

    return llvm.get_process_triple()


def _tag(triple: str) -> str:
    from .codegen import TRIPLES

    if triple in TRIPLES:
        return TRIPLES[triple]
    arch = triple.split("-")[0]
    return f"{arch}-{platform.system().lower()}"


def write_export(ex: Any, out: Path, triples: tuple[str, ...] | None, texts) -> list[Path]:
    """Write an export into folder ``out`` (made if missing), each file atomically: the step's
    object code for the host and ``triples`` (default :data:`.codegen.TRIPLES`), then the
    files ``texts(objects)`` gives as (name, text) pairs, ``objects`` the (triple, file name)
    of each object, the host's first. Returns the files written."""
    from ..io import atomic_write
    from .codegen import TRIPLES, emit_object

    out.mkdir(parents=True, exist_ok=True)
    host = host_triple()
    trs = list(dict.fromkeys([host, *(TRIPLES if triples is None else triples)]))
    objects: list[tuple[str, str]] = []
    written = []
    for tr in trs:
        name = f"{ex.ident}_kernel.{_tag(tr)}.o"
        written.append(atomic_write(out / name, emit_object(
            ex.ir, tr, cpu=ex.cpu if tr == host else "generic")))
        objects.append((tr, name))
    for name, text in texts(objects):
        written.append(atomic_write(out / name, text))
    return written


def write_c(ex: NativeExport, out: Path, triples: tuple[str, ...] | None = None) -> list[Path]:
    """Write the C export of ``ex`` into folder ``out`` (made if missing); each file atomically.
    Returns the files written."""
    i = ex.ident
    return write_export(ex, out, triples, lambda objects: (
        (f"{i}.h", header_text(ex)), (f"{i}.c", source_text(ex)), (f"{i}_kernel.ll", ex.ir),
        (f"{i}_example.c", example_text(ex)), ("README.md", readme_text(ex, objects))))


def build_program(ex: Any, folder: Path, name: str, text: str,
                  cc: list[str] | None = None) -> Path:
    """Compile the C program ``text`` (file ``folder/name.c``) with the export's wrapper and
    host object, C99 with every warning an error; returns the executable."""
    from . import NO_COMPILER, find_c_compiler

    cc = cc or find_c_compiler()
    if cc is None:
        raise ParameterError(NO_COMPILER)
    i = ex.ident
    src = folder / f"{name}.c"
    src.write_text(text)
    exe = folder / name
    obj = folder / f"{i}_kernel.{_tag(host_triple())}.o"
    cmd = [*cc, "-std=c99", "-Wall", "-Werror", "-O2", str(src), str(folder / f"{i}.c"),
           str(obj), "-lm", "-o", str(exe)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode:
        raise ParameterError(f"C compile failed ({' '.join(cmd)}):\n{r.stderr}")
    return exe


def compile_check(out: Path, ex: NativeExport, cc: list[str] | None = None) -> Path:
    """Compile and link the export's example with the C compiler; returns the executable."""
    from . import NO_COMPILER, find_c_compiler

    cc = cc or find_c_compiler()
    if cc is None:
        raise ParameterError(NO_COMPILER)
    i = ex.ident
    obj = f"{i}_kernel.{_tag(host_triple())}.o"
    exe = out / f"{i}_example"
    cmd = [*cc, "-std=c99", "-Wall", "-Werror", "-O2", str(out / f"{i}_example.c"),
           str(out / f"{i}.c"), str(out / obj), "-lm", "-o", str(exe)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode:
        raise ParameterError(f"C compile failed ({' '.join(cmd)}):\n{r.stderr}")
    return exe


def export_c(out: str | Path, model: str = "C5q", scenario: Any = None, *,
             scheme: str = "default", gains: str | None = None, component: str = "bench",
             triples: tuple[str, ...] | None = None, cpu: str = "generic",
             valve_input: str = "spool") -> list[Path]:
    """Write the C export of the bench step of ``model`` into folder ``out``.

    Parameters
    ----------
    out : path-like
        Output folder (made if missing).
    model : str
        Valve model (registry name).
    scenario : Scenario or path-like, optional
        Parameters (default the paper's); its profiles give only the state at rest (t = 0).
    scheme : str
        Integration scheme ("default"; HF: "linearly-implicit" or "newton").
    gains : {"analytic", "fit"}, optional
        How the simplified gains are derived (default: the scenario's).
    component : {"bench", "valve"}
        The bench step, or the valve component (the steady valve law with the EHSV in front
        of it, :mod:`.valve`).
    triples : tuple of str, optional
        Embedded targets besides the host (default :data:`.codegen.TRIPLES`).
    cpu : {"generic", "host"}
        The host object for any CPU of its triple, or tuned to this machine's CPU (the numba
        kernel's choice; the same bits, faster here, perhaps not runnable elsewhere).
    valve_input : {"spool", "current"}
        The valve component's drive named in its example (its C API has both).

    Returns
    -------
    list of Path
        The files written.
    """
    ex = prepare(model, scenario, scheme=scheme, gains=gains, component=component, cpu=cpu,
                 valve_input=valve_input)
    if component == "valve":
        from .valve import write_valve_c

        return write_valve_c(ex, Path(out), triples)
    return write_c(ex, Path(out), triples)


def export_native_fmu(path: str | Path, model: str = "C5q", scenario: Any = None, *,
                      scheme: str = "default", gains: str | None = None,
                      component: str = "bench", cpu: str = "generic",
                      valve_input: str = "spool") -> Path:
    """Write a native FMI 2.0 co-simulation FMU of the bench of ``model`` (see
    :mod:`.fmu`), or of its valve component driven by ``valve_input``."""
    from . import NO_COMPILER, find_c_compiler
    from .fmu import build_fmu

    out = Path(path)
    if out.suffix.lower() != ".fmu":
        raise ParameterError(f"{str(out)!r}: an FMU file name must end in .fmu")
    if find_c_compiler() is None:  # before anything is compiled: the FMU's binary needs one
        raise ParameterError(f"native FMU: {NO_COMPILER}")
    ex = prepare(model, scenario, scheme=scheme, gains=gains, component=component, cpu=cpu,
                 valve_input=valve_input)
    return build_fmu(ex, out)


def bench_inputs(scenario: Any, n: int) -> tuple[list[float], list[float], list[float]]:
    """The inputs (com [m], fr [N], psr [Pa]) of steps 0..n-1 as the bench kernel evaluates
    them (at t = (k + 1) dt, the kernel's profile look-up)."""
    from ..bench.profiles import profile_value
    from ..bench.run import profile_arrays

    f = profile_value.py_func
    arrs = profile_arrays(scenario)
    dt = scenario.numerics.dt
    out = ([], [], [])
    idx = [0, 0, 0]
    for k in range(n):
        t = (k + 1) * dt
        for j in range(3):
            v, idx[j] = f(t, *arrs[3 * j:3 * j + 3], idx[j])
            out[j].append(float(v))
    return out


def harness_text(ex: NativeExport) -> str:
    """A C program that steps the export through given inputs (for agreement and speed
    measurements): ``harness IN OUT [REPEATS]`` reads n, then n triples (com, fr, psr) as
    doubles from IN, writes per step the status and the outputs as doubles to OUT, and prints
    the wall time [s] of the best of REPEATS passes over the inputs (from the state at rest), one
    ``step`` call per solver step, then that of the best of REPEATS single ``run`` calls of n
    steps with the last input triple held (a step response)."""
    i = ex.ident
    names = [v.name for v in ex.outputs]
    stores = " ".join(f"o[{k}] = y.{n};" for k, n in enumerate(names))
    no = len(names) + 1
    return f"""#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "{i}.h"

int main(int argc, char **argv)
{{
    FILE *f;
    long n, k;
    int r, repeats = argc > 3 ? atoi(argv[3]) : 1, status = SV_OK;
    double *u, *res, best = 1e300, best_run = 1e300;
    {i}_params p;
    {i}_state s;
    {i}_outputs y;

    if (argc < 3 || !(f = fopen(argv[1], "rb")) || fread(&n, sizeof n, 1, f) != 1)
        return 2;
    u = malloc(sizeof(double) * 3 * (size_t)n);
    res = malloc(sizeof(double) * {no} * (size_t)n);
    if (!u || !res || fread(u, sizeof(double), 3 * (size_t)n, f) != 3 * (size_t)n)
        return 2;
    fclose(f);
    {i}_default_params(&p);
    for (r = 0; r < repeats; ++r) {{
        struct timespec t0, t1;
        double w;
        {i}_init(&s);
        status = SV_OK;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (k = 0; k < n && status == SV_OK; ++k)
            status = {i}_step(&s, &p, u[3 * k], u[3 * k + 1], u[3 * k + 2], &y);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        w = (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec);
        best = w < best ? w : best;
    }}
    for (r = 0; r < repeats; ++r) {{
        struct timespec t0, t1;
        double w;
        {i}_init(&s);
        clock_gettime(CLOCK_MONOTONIC, &t0);
        {i}_run(&s, &p, u[3 * n - 3], u[3 * n - 2], u[3 * n - 1], n, &y);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        w = (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec);
        best_run = w < best_run ? w : best_run;
    }}
    {i}_init(&s);
    status = SV_OK;
    for (k = 0; k < n; ++k) {{
        double *o = res + {no} * k;
        if (status == SV_OK)
            status = {i}_step(&s, &p, u[3 * k], u[3 * k + 1], u[3 * k + 2], &y);
        o[{no - 1}] = status;
        {stores}
    }}
    if (!(f = fopen(argv[2], "wb")) || fwrite(res, sizeof(double), {no} * (size_t)n, f)
            != {no} * (size_t)n)
        return 2;
    fclose(f);
    printf("%.9e %.9e\\n", best, best_run);
    free(u);
    free(res);
    return 0;
}}
"""


def run_harness(ex: NativeExport, folder: Path, com, fr, psr, repeats: int = 1,
                cc: list[str] | None = None) -> tuple[dict[str, Any], dict[str, float]]:
    """Build the export in ``folder`` (if not there), step it through the inputs with
    :func:`harness_text` and return ({output name: array, "status": array}, {"step": best wall
    time of ``repeats`` passes of one step call per solver step [s], "run": best of one run
    call over as many steps, inputs held [s]})."""
    import numpy as np


    folder = Path(folder)
    i = ex.ident
    if not (folder / f"{i}.h").is_file():
        write_c(ex, folder, ())
    exe = build_program(ex, folder, f"{i}_harness", harness_text(ex), cc)
    u = np.column_stack([com, fr, psr]).astype(np.float64)
    fin, fout = folder / "inputs.bin", folder / "outputs.bin"
    with open(fin, "wb") as fh:
        fh.write(np.int64(len(u)).tobytes())
        fh.write(u.tobytes())
    r = subprocess.run([str(exe), str(fin), str(fout), str(repeats)], capture_output=True,
                       text=True, timeout=600 + 60 * repeats)
    if r.returncode:
        raise RuntimeError(f"harness failed ({r.returncode}): {r.stderr}")
    names = [v.name for v in ex.outputs]
    res = np.fromfile(fout, dtype=np.float64).reshape(len(u), len(names) + 1)
    out = {n: res[:, k] for k, n in enumerate(names)}
    out["status"] = res[:, -1]
    w = r.stdout.split()
    return out, {"step": float(w[0]), "run": float(w[1])}
