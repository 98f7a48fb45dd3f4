"""The native export of the valve component: the valve law (and the EHSV in front of it) in C.

``servovalve export --component valve --target c`` (docs/native.md). What is generated, for an
identifier ``id`` (``sv_c5q_valve`` for model C5q):

* ``id.h``: the status codes, the parameter struct (the EHSV's packed constants, as the bench
  step reads them, and the valve law's constants), the EHSV state struct
  (:data:`~servovalve.bench.ehsv.EHSV_STATES`), the input struct (the formulation's
  ``VALVE_FMU_INPUTS``), the output struct (its ``VALVE_FMU_OUTPUTS`` and the spool
  displacement) and the functions;
* ``id.c``: the C99 wrapper: the scenario's values, the EHSV at rest, the evaluation;
* ``id_kernel.ll`` and ``id_kernel.<target>.o``: the compiled component
  (:func:`~servovalve.native.codegen.valve_function`): the bench's own EHSV step and the
  formulation's compiled ``valve_law``, the function the Python valve FMU calls;
* ``id_example.c`` and ``README.md``.

The law is steady (algebraic): with the spool as input one call evaluates it; with the current
as input the EHSV is advanced by ``n`` solver steps of ``dt`` first (zero-order hold), exactly as
the Python valve FMU does.
"""

from __future__ import annotations

import re
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..params import ParameterError

__all__ = ["ValveExport", "prepare_valve", "write_valve_c", "run_valve_harness",
           "valve_header_text", "valve_source_text"]


@dataclass
class ValveExport:
    """Everything a valve export writes, computed from one model and scenario."""

    model: Any
    scenario: Any
    kind: int
    ident: str
    valve_input: str
    ehsv: list[float]
    law: list[float]
    law_doc: str
    inputs: list[Any]
    outputs: list[Any]
    law_inputs: list[str]
    law_outputs: list[str]
    limits: dict[str, tuple[float, float, str]]
    start: dict[str, float]
    ir: str
    cpu: str = "generic"
    component: str = "valve"
    #: the scenario parameters tunable at instantiation (derive.valve_tunable)
    tunable: tuple = ()
    #: the export's values of every derive.INPUTS (the scenario's EHSV, as the Python valve FMU
    #: reads it), and its derive.CONSTANTS
    u0: tuple = ()
    kconst: tuple = ()
    #: the export's values the cross-parameter rules read (derive.fixed_values)
    fixed: dict = None  # type: ignore[assignment]
    #: the export's packed parameters (layout.PARAMS order; the EHSV's from the scenario's
    #: EHSV table), which the compiled derivation starts from
    base: list = None  # type: ignore[assignment]

    @property
    def dt(self) -> float:
        return float(self.scenario.numerics.dt)

    @property
    def imax(self) -> float:
        return float(self.scenario.ehsv.imax)

    @property
    def rest(self) -> list[float]:
        """The EHSV table's values its state at rest reads (``ehsv_rest_xs``): xs_max,
        tm_gain, imax, xs_bias, xs_stop."""
        e = self.scenario.ehsv
        return [float(x) for x in (e.xs_max, e.tm_gain, e.imax, e.xs_bias, e.xs_stop)]


def prepare_valve(m: Any, sc: Any, valve_input: str = "spool", compile_step: bool = True,
                  cpu: str = "generic") -> ValveExport:
    """Validate and compile one valve export of model ``m`` (registered) on scenario ``sc``.

    Raises
    ------
    ParameterError
        A formulation without a compiled valve law, an unknown valve input.
    """
    import numpy as np

    from ..bench.ehsv import ehsv_packed
    from ..bench.run import run_valve
    from ..fmi._vars import VALVE_INPUTS, input_limits, io_layout
    from . import codegen
    from .export import identifier

    if valve_input not in VALVE_INPUTS:
        raise ParameterError(f"valve input = {valve_input!r}: choose one of "
                             f"{', '.join(VALVE_INPUTS)}")
    hooks = m.strategy.hooks
    if not all(hasattr(hooks, h) for h in ("valve_law", "valve_law_args", "valve_law_values")):
        raise ParameterError(
            f"export --component valve: model {m.name}'s formulation ({m.strategy.name}) has no "
            f"compiled valve law (hooks valve_law, valve_law_args, valve_law_values): use "
            f"`servovalve fmu --component valve`, or export the bench")
    if valve_input == "current" and sc.coil is not None and sc.coil.on:
        raise ParameterError(
            "export --component valve --valve-input current: the scenario has the coil on "
            "(coil.on), whose lag the native valve component does not include: switch the "
            "coil off, drive the spool, or use `servovalve fmu --component valve`")
    from ..bench import layout as LY
    from ..bench.ehsv import ehsv_values
    from ..bench.run import pack
    from . import derive as D

    valve = run_valve(m, sc)
    # the packed values the derivation starts from, the EHSV's from the scenario's table (the
    # Python valve FMU's EHSV)
    # packed without the lines: they are the bench's, and a model without port pressures
    # refuses them
    sc_pack = sc.updated(line={"l1": 0.0, "l2": 0.0}) if sc.line.on else sc
    base = np.array(pack(m, sc_pack, run_valve(m, sc_pack)), dtype=float)
    for n, x in ehsv_values(sc.ehsv, sc.numerics.dt).items():
        base[LY.PARAM_NAMES.index(n)] = x
    uv = D.input_values(m, sc, valve)
    fixed = D.fixed_values(m, sc, valve)
    for n in D.INPUT_NAMES:
        if n.startswith("ehsv."):
            x = float(getattr(sc.ehsv, n.removeprefix("ehsv.")))
            uv[D.INPUT_NAMES.index(n)] = x
            fixed[n] = x
    law = np.ascontiguousarray(hooks.valve_law_args(m, valve), dtype=float)
    ins, outs = io_layout("valve", m, valve_input, sc)
    # the Python valve FMU's start values; the ranges are taken there (a flow's at psr_nom)
    u0 = {"xs": 0.0, "current": 0.0, "p1": 0.0, "p2": 0.0, "qj": 0.0,
          "psr": float(sc.supply.psr_nom), "pr": float(sc.supply.pr)}
    u0 = {v.name: u0[v.name] for v in ins}
    limits = input_limits("valve", m, sc, valve, u0, valve_input)
    law_inputs = [s if isinstance(s, str) else s[0] for s in hooks.VALVE_FMU_INPUTS]
    law_outputs = [s[0] for s in hooks.VALVE_FMU_OUTPUTS]
    kind = int(m.strategy.kind)
    ident = identifier(m.name) + "_valve"
    ir = ""
    if compile_step:
        from .export import link_ir

        ir = link_ir(codegen.valve_ir(kind, f"{ident}_kernel"),
                     D.derive_ir(kind, f"{ident}_derive_kernel", "valve"))
    doc = " ".join((hooks.valve_law_args.__doc__ or "").split())
    return ValveExport(m, sc, kind, ident, valve_input,
                       [float(x) for x in ehsv_packed(sc.ehsv, sc.numerics.dt)],
                       [float(x) for x in law], doc, ins, outs, law_inputs, law_outputs, limits,
                       u0, ir, cpu, "valve", D.valve_tunable(m, sc, valve_input), tuple(uv),
                       tuple(D.constant_values(m, sc, valve)), fixed,
                       [float(x) for x in base])


def _c_double(x: float) -> str:
    from .export import _c_double as f

    return f(x)


def _comment(text: str) -> str:
    return text.replace("*/", "* /")


def _unit_text(v: Any) -> tuple[str, str]:
    return v.unit, re.sub(r"\s*\[[^\]]*\](, range .*)?$", "", v.description)


def valve_header_text(ex: ValveExport) -> str:
    from .. import __version__
    from ..bench import layout as LY
    from ..bench.ehsv import EHSV_STATES
    from . import codegen
    from .export import STATE_INFO, _status_codes

    i, up = ex.ident, ex.ident.upper()
    sc = ex.scenario
    by_name = {v.name: v for v in ex.inputs}
    L: list[str] = []
    a = L.append
    a(f"/* {i}.h: servovalve {ex.model.name} valve component (C99): the steady valve law with")
    a(" * the EHSV in front of it.")
    a(" *")
    a(f" * Generated by servovalve {__version__} (`servovalve export --component valve`) from "
      f"scenario '{_comment(sc.name)}',")
    a(f" * {ex.model.strategy.name} formulation, EHSV solver step dt = {ex.dt!r} s. The law and")
    a(" * the EHSV step are the numba kernels' own compiled code (LLVM IR in "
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
    a("#ifndef SV_STATUS_CODES")
    a("#define SV_STATUS_CODES")
    for name, code, text in _status_codes():
        a(f"#define {name} {code} /* {_comment(text)} */")
    a("#define SV_INTERNAL (-1) /* the compiled step reported an internal error */")
    a("#endif")
    a("")
    a(f"#define {up}_DT {_c_double(ex.dt)} /* the export's EHSV solver step [s] = {ex.dt!r} "
      "(numerics.dt) */")
    a(f"#define {up}_IMAX {_c_double(ex.imax)} /* the export's servo-amplifier limit of the "
      f"current [A] = {ex.imax!r} (ehsv.imax) */")
    a(f"#define {up}_N_PACKED {LY.N_PRM}")
    a(f"#define {up}_N_LAW {len(ex.law)}")
    a(f"#define {up}_I_DT {LY.I.dt} /* packed[{up}_I_DT]: the solver step dt [s] */")
    a("")
    a("/* Packed parameters, SI units, derived: the bench step's packed values (the EHSV's")
    a(" * constants, its exact discrete update for dt, unused with the spool as input; dt), the")
    a(f" * valve law's constants ({_comment(ex.law_doc)})")
    a(" * and the EHSV table's values its state at rest reads (ehsv.xs_max, tm_gain, imax,")
    a(f" * xs_bias, xs_stop). {i}_derive computes them from a scenario struct; "
      f"{i}_default_params gives the export's. */")
    a("typedef struct {")
    a(f"    double packed[{LY.N_PRM}]; /* layout.PARAMS order */")
    a(f"    double law[{len(ex.law)}];")
    a("    double rest[5];")
    a(f"}} {i}_params;")
    a("")
    from .derive import valve_fixed_reasons
    from .export import scenario_decl

    L.extend(scenario_decl(ex, valve_fixed_reasons(ex.model, sc, ex.valve_input, ex.tunable)))
    a("/* The export's scenario values. */")
    a(f"void {i}_default_scenario({i}_scenario *sc);")
    a("/* The packed parameters of scenario *sc (the same derivation as servovalve's pack_values")
    a(" * and valve_law_args, compiled). Returns SV_OK, or a code above (then *p is untouched; "
      f"{i}_explain")
    a(" * says why). */")
    a(f"int {i}_derive(const {i}_scenario *sc, {i}_params *p);")
    a("/* The reason for status st of a derive call on *sc, naming the parameter, its value, "
      "unit and range. */")
    a(f"void {i}_explain(const {i}_scenario *sc, int st, char *buf, unsigned long n);")
    a("")
    a("/* EHSV state (used with the current as input). */")
    a("typedef struct {")
    for n in EHSV_STATES:
        unit, text = STATE_INFO[n] if n in STATE_INFO else ("A", n)
        a(f"    double {n}; /* [{unit}] {_comment(text)} */")
    a(f"}} {i}_state;")
    a("")
    a("/* Inputs of the law. */")
    a("typedef struct {")
    for n in ex.law_inputs:
        unit, text = _unit_text(by_name[n])
        a(f"    double {n}; /* [{unit}] {_comment(text)} */")
    a(f"}} {i}_inputs;")
    a("")
    a("/* Outputs (the law's, then the spool displacement it was evaluated at). */")
    a("typedef struct {")
    outs = {v.name: v for v in ex.outputs}
    for n in ex.law_outputs:
        unit, text = _unit_text(outs[n])
        a(f"    double {n}; /* [{unit}] {_comment(text)} */")
    a("    double xs; /* [m] spool displacement */")
    a(f"}} {i}_outputs;")
    a("")
    a(f"/* The export's packed parameters (a derive call on {i}_default_scenario's values gives "
      "them). */")
    a(f"void {i}_default_params({i}_params *p);")
    a("/* The EHSV at rest for a current held at `current` [A] (saturated at ehsv.imax): spool at "
      "its")
    a(" * static position (clamped at its stops), plays centred on the current. */")
    a(f"void {i}_init(const {i}_params *p, {i}_state *s, double current);")
    a("/* The law at spool displacement xs [m]. Returns SV_OK or SV_NONFINITE. */")
    a(f"int {i}_eval_spool(const {i}_params *p, double xs, const {i}_inputs *u, "
      f"{i}_outputs *y);")
    a("/* Advance the EHSV by n solver steps dt with the current [A] held (saturated at "
      "ehsv.imax,")
    a(" * as the servo-amplifier does), then the law at the new spool position. */")
    a(f"int {i}_step_current(const {i}_params *p, {i}_state *s, double current, long n,")
    a(f"    const {i}_inputs *u, {i}_outputs *y);")
    a("")
    a("/* The compiled component itself (the object file). */")
    args = ", ".join(f"{t}{'' if t.endswith('*') else ' '}{n}"
                     for n, t, _ in codegen.VALVE_ARGS)
    a(f"int32_t {i}_kernel({args});")
    from .derive import VALVE_DERIVE_ARGS

    dargs = ", ".join(f"{t}{'' if t.endswith('*') else ' '}{n}" for n, t, _ in VALVE_DERIVE_ARGS)
    a(f"int32_t {i}_derive_kernel({dargs});")
    a("")
    a("#ifdef __cplusplus")
    a("}")
    a("#endif")
    a("")
    a(f"#endif /* {up}_H */")
    return "\n".join(L) + "\n"


def valve_source_text(ex: ValveExport) -> str:
    from ..bench import layout as LY

    i = ex.ident
    L: list[str] = []
    a = L.append
    a(f"/* {i}.c: the C99 wrapper of the compiled {ex.model.name} valve component ({i}.h). */")
    a("#include <math.h>")
    a("#include <stdio.h>")
    a("#include <string.h>")
    a(f'#include "{i}.h"')
    a("")
    a(f"typedef char {i}_state_is_packed[(sizeof({i}_state) == 5 * sizeof(double)) ? 1 : -1];")
    a(f"typedef char {i}_inputs_are_packed[(sizeof({i}_inputs) == {len(ex.law_inputs)} * "
      "sizeof(double)) ? 1 : -1];")
    a("")
    a(f"void {i}_default_params({i}_params *p)")
    a("{")
    for k, (n, x) in enumerate(zip(LY.PARAM_NAMES, ex.base, strict=True)):
        if x != 0.0:
            a(f"    p->packed[{k}] = {_c_double(x)}; /* {n} = {x!r} */")
        else:
            a(f"    p->packed[{k}] = 0.0; /* {n} */")
    for k, x in enumerate(ex.law):
        a(f"    p->law[{k}] = {_c_double(x)}; /* {x!r} */")
    for k, (n, x) in enumerate(zip(("xs_max", "tm_gain", "imax", "xs_bias", "xs_stop"),
                                   ex.rest, strict=True)):
        a(f"    p->rest[{k}] = {_c_double(x)}; /* ehsv.{n} = {x!r} */")
    a("}")
    a("")
    from .export import _derive_text

    n_law = len(ex.law)
    L.extend(_derive_text(
        ex, list(ex.base), n_law + 5, f"int {i}_derive(const {i}_scenario *sc, {i}_params *p)",
        (f"    for (k = 0; k < {LY.N_PRM}; ++k)",
         "        p->packed[k] = prm[k];",
         f"    for (k = 0; k < {n_law}; ++k)",
         "        p->law[k] = st[k];",
         "    for (k = 0; k < 5; ++k)",
         f"        p->rest[k] = st[{n_law} + k];")))
    a(f"static double {i}_sat(const {i}_params *p, double current)")
    a("{")
    a("    double imax = p->rest[2]; /* ehsv.imax */")
    a("    return current > imax ? imax : (current < -imax ? -imax : current);")
    a("}")
    a("")
    a(f"void {i}_init(const {i}_params *p, {i}_state *s, double current)")
    a("{")
    a("    /* the static gain of the EHSV (bench.ehsv.ehsv_rest_xs): xs = xs_max (tm_gain i / imax")
    a("     * + xs_bias / xs_max), clamped at the stops xs_stop */")
    a(f"    double c = {i}_sat(p, current);")
    a("    double xs = p->rest[0] * (p->rest[1] * c / p->rest[2] + p->rest[3] / p->rest[0]);")
    a("    xs = xs > p->rest[4] ? p->rest[4] : xs;")
    a("    xs = xs < -p->rest[4] ? -p->rest[4] : xs;")
    a("    s->theta = 0.0;")
    a("    s->theta_dot = 0.0;")
    a("    s->xs = xs;")
    a("    s->i_hys = c;")
    a("    s->i_thr = c;")
    a("}")
    a("")
    law_out = ", ".join(f"y->{n} = o[{k}]" for k, n in enumerate(ex.law_outputs))
    a(f"static int {i}_call(const {i}_params *p, double *st, double drive, long n,")
    a(f"    const {i}_inputs *u, {i}_outputs *y)")
    a("{")
    a("    double o[3];")
    a(f"    int32_t status = {i}_kernel(p->packed, p->law, st, drive, (const double *)u, "
      "(int64_t)n, o);")
    a("    if (y) {")
    a(f"        {law_out};")
    a("        y->xs = o[2];")
    a("    }")
    a("    return status < 0 ? SV_INTERNAL : (int)status;")
    a("}")
    a("")
    a(f"int {i}_eval_spool(const {i}_params *p, double xs, const {i}_inputs *u, "
      f"{i}_outputs *y)")
    a("{")
    a("    double st[5] = {0.0, 0.0, 0.0, 0.0, 0.0};")
    a(f"    return {i}_call(p, st, xs, 0, u, y);")
    a("}")
    a("")
    a(f"int {i}_step_current(const {i}_params *p, {i}_state *s, double current, long n,")
    a(f"    const {i}_inputs *u, {i}_outputs *y)")
    a("{")
    a(f"    return {i}_call(p, (double *)s, {i}_sat(p, current), n < 1 ? 1 : n, u, y);")
    a("}")
    return "\n".join(L) + "\n"


def _example_inputs(ex: ValveExport) -> dict[str, float]:
    psr = float(ex.scenario.psr(0.0))
    vals = {"psr": psr, "pr": 0.0, "p1": 0.6 * psr, "p2": 0.4 * psr, "qj": 0.0}
    return {n: vals.get(n, 0.0) for n in ex.law_inputs}


def valve_example_text(ex: ValveExport) -> str:
    i = ex.ident
    u = _example_inputs(ex)
    init = ", ".join(repr(u[n]) for n in ex.law_inputs)
    fields = " ".join(f"y.{n}" for n in ex.law_outputs)
    fmt = " ".join("%.9e" for _ in ex.law_outputs)
    n_tick = max(1, round(1e-3 / ex.dt))
    shown = ", ".join(ex.law_outputs)
    return f"""/* {i}_example.c: the {ex.model.name} valve driven by a current ramp at 1 kHz
 * ({n_tick} EHSV steps of dt = {ex.dt!r} s per tick); prints t, xs and {shown}. */
#include <stdio.h>
#include "{i}.h"

int main(void)
{{
    {i}_params p;
    {i}_state s;
    {i}_outputs y;
    {i}_inputs u = {{{init}}};
    int tick, status = SV_OK;

    {i}_default_params(&p);
    {i}_init(&p, &s, 0.0);
    for (tick = 0; tick < 100 && status == SV_OK; ++tick) {{
        double current = 0.5 * {ex.imax!r} * (tick + 1) / 100.0;
        status = {i}_step_current(&p, &s, current, {n_tick}, &u, &y);
        if (tick % 10 == 9)
            printf("%.3f %.9e {fmt}\\n", (tick + 1) * 1e-3, y.xs, {fields.replace(' ', ', ')});
    }}
    if (status != SV_OK) {{
        fprintf(stderr, "evaluation failed with status %d\\n", status);
        return 1;
    }}
    return 0;
}}
"""


def valve_readme_text(ex: ValveExport, objects: list[tuple[str, str]]) -> str:
    from .. import __version__

    i = ex.ident
    host = objects[0][1]
    lines = "\n".join(f"| `{f}` | the component compiled for {t}"
                      + (" (the host)" if k == 0 else "") + " |"
                      for k, (t, f) in enumerate(objects))
    ins = ", ".join(f"`{n}`" for n in ex.law_inputs)
    outs = ", ".join(f"`{n}`" for n in ex.law_outputs)
    from .derive import valve_fixed_reasons
    from .export import fixed_at_export, scenario_rows

    tunable_md = "\n".join(f"* `{n}` [{u}] in {b}, export value {x!r}: {d}"
                           for n, u, d, b, x in scenario_rows(ex)) or "* none"
    why_md = "\n".join(f"* {what}: {why}." for what, why in
                       valve_fixed_reasons(ex.model, ex.scenario, ex.valve_input, ex.tunable))
    fixed_md = ", ".join(f"`{n}`" for n in fixed_at_export(ex))
    return f"""# {i}: servovalve {ex.model.name} valve component in C

Generated by servovalve {__version__} (`servovalve export --model {ex.model.name} --component
valve --target c`) from scenario `{ex.scenario.name}`: the {ex.model.strategy.name}
formulation's steady valve law (inputs {ins}; outputs {outs}) with the EHSV in front of it
(solver step dt = {ex.dt!r} s). Both are the numba kernels' own compiled code: the law is the
function the Python valve FMU (`servovalve fmu --component valve`) evaluates, the EHSV step the
bench's.

| file | what it is |
|---|---|
| `{i}.h` | the API: status codes, parameter, state, input and output structs, functions |
| `{i}.c` | C99 wrapper: the scenario's values, the EHSV at rest, the calls |
| `{i}_kernel.ll` | the component's LLVM IR |
{lines}
| `{i}_example.c` | a current ramp at 1 kHz |

## Build

```sh
gcc -std=c99 -Wall -Werror -O2 -c {i}.c
gcc -std=c99 -Wall -Werror -O2 {i}_example.c {i}.o {host} -lm -o example
./example
```

Other targets: the embedded objects with their cross compilers, or
`clang --target=<triple> -O2 -c {i}_kernel.ll`.

## Call

```c
#include "{i}.h"
{i}_scenario sc;  {i}_params p;  {i}_state s;  {i}_inputs u;  {i}_outputs y;  char why[512];
{i}_default_scenario(&sc);   /* the export's scenario values (SI) */
/* set any tunable scenario parameter (below), e.g. sc.hf_w, then: */
int bad = {i}_derive(&sc, &p);   /* the law's constants and the EHSV's packed values */
if (bad != SV_OK) {{ {i}_explain(&sc, bad, why, sizeof why); /* parameter, value, unit, range */ }}
/* or the export's values as they are: {i}_default_params(&p); */
/* the spool as input: the law alone */
int status = {i}_eval_spool(&p, xs_m, &u, &y);
/* the current as input: the EHSV advanced n steps of dt with it held, then the law */
{i}_init(&p, &s, i0_a);
status = {i}_step_current(&p, &s, current_a, n, &u, &y);
```

The law is algebraic and does a fixed amount of work (no iteration); the EHSV step is the
bench's exact discrete update with its threshold and hysteresis. No heap, no globals, no I/O.

## Scenario parameters

Tunable ({i}_scenario, checked against these ranges by {i}_derive, which derives the packed
values with the functions servovalve's own packing runs, compiled):

{tunable_md}

Fixed at export (export again to change them): {fixed_md}.

Why:

{why_md}
"""


def write_valve_c(ex: ValveExport, out: Path, triples: tuple[str, ...] | None = None
                  ) -> list[Path]:
    """Write the C export of the valve component ``ex`` into folder ``out``; each file
    atomically. Returns the files written."""
    from .export import write_export

    i = ex.ident
    return write_export(ex, out, triples, lambda objects: (
        (f"{i}.h", valve_header_text(ex)), (f"{i}.c", valve_source_text(ex)),
        (f"{i}_kernel.ll", ex.ir), (f"{i}_example.c", valve_example_text(ex)),
        ("README.md", valve_readme_text(ex, objects))))


def valve_harness_text(ex: ValveExport, tune: dict[str, float] | None = None) -> str:
    """A C program for agreement tests: ``harness IN OUT`` reads n, then n rows of (drive,
    steps, inputs...) as doubles; steps = 0 evaluates the law at spool displacement ``drive``,
    steps > 0 advances the EHSV (from rest at the first row's current) and evaluates; writes per
    row the status, the law's outputs and xs. ``tune``: scenario parameters (``section.name``)
    set in the scenario struct and derived before the rows (the default: the export's packed
    parameters); a refused derivation exits with status 3, the reason on stderr."""
    from .export import _field

    i = ex.ident
    if tune:
        sets = " ".join(f"sc.{_field(n)} = {float(x).hex()};" for n, x in tune.items())
        params = (f"{{ {i}_scenario sc; int ds; char why[512]; {i}_default_scenario(&sc); "
                  f"{sets} ds = {i}_derive(&sc, &p); if (ds != SV_OK) {{ "
                  f"{i}_explain(&sc, ds, why, sizeof why); fprintf(stderr, \"%d %s\\n\", ds, "
                  "why); return 3; } }")
    else:
        params = f"{i}_default_params(&p);"
    nin = len(ex.law_inputs)
    nout = len(ex.law_outputs)
    fill = " ".join(f"((double *)&u)[{k}] = r[{2 + k}];" for k in range(nin))
    store = " ".join(f"o[{1 + k}] = y.{n};" for k, n in enumerate(ex.law_outputs))
    w = 2 + nin
    no = 2 + nout
    return f"""#include <stdio.h>
#include <stdlib.h>
#include "{i}.h"

int main(int argc, char **argv)
{{
    FILE *f;
    long n, k;
    double *rows, *res;
    {i}_params p;
    {i}_state s;
    {i}_inputs u;
    {i}_outputs y;

    if (argc < 3 || !(f = fopen(argv[1], "rb")) || fread(&n, sizeof n, 1, f) != 1)
        return 2;
    rows = malloc(sizeof(double) * {w} * (size_t)n);
    res = malloc(sizeof(double) * {no} * (size_t)n);
    if (!rows || !res || fread(rows, sizeof(double), {w} * (size_t)n, f) != {w} * (size_t)n)
        return 2;
    fclose(f);
    {params}
    {i}_init(&p, &s, rows[0]);
    for (k = 0; k < n; ++k) {{
        const double *r = rows + {w} * k;
        double *o = res + {no} * k;
        int status;
        {fill}
        if (r[1] > 0)
            status = {i}_step_current(&p, &s, r[0], (long)r[1], &u, &y);
        else
            status = {i}_eval_spool(&p, r[0], &u, &y);
        o[0] = status;
        {store}
        o[{no - 1}] = y.xs;
    }}
    if (!(f = fopen(argv[2], "wb")) || fwrite(res, sizeof(double), {no} * (size_t)n, f)
            != {no} * (size_t)n)
        return 2;
    fclose(f);
    free(rows);
    free(res);
    return 0;
}}
"""


def run_valve_harness(ex: ValveExport, folder: Path, rows, cc: list[str] | None = None,
                      tune: dict[str, float] | None = None) -> dict[str, Any]:
    """Build the valve export in ``folder`` (if not there), evaluate ``rows`` (n × (2 + inputs):
    drive, EHSV steps, the law's inputs) with :func:`valve_harness_text` (the scenario
    parameters ``tune`` derived first); returns {output name: array, "xs": array, "status":
    array}."""
    import numpy as np

    from .export import build_program

    folder = Path(folder)
    i = ex.ident
    if not (folder / f"{i}.h").is_file():
        write_valve_c(ex, folder, ())
    exe = build_program(ex, folder, f"{i}_harness", valve_harness_text(ex, tune), cc)
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    fin, fout = folder / "inputs.bin", folder / "outputs.bin"
    with open(fin, "wb") as fh:
        fh.write(np.int64(len(rows)).tobytes())
        fh.write(rows.tobytes())
    r = subprocess.run([str(exe), str(fin), str(fout)], capture_output=True, text=True,
                       timeout=600)
    if r.returncode:
        raise RuntimeError(f"harness failed ({r.returncode}): {r.stderr}")
    res = np.fromfile(fout, dtype=np.float64).reshape(len(rows), 2 + len(ex.law_outputs))
    out = {n: res[:, 1 + k] for k, n in enumerate(ex.law_outputs)}
    out["xs"] = res[:, -1]
    out["status"] = res[:, 0]
    return out
