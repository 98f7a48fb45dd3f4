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

    @property
    def dt(self) -> float:
        return float(self.scenario.numerics.dt)

    @property
    def imax(self) -> float:
        return float(self.scenario.ehsv.imax)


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
    if not (hasattr(hooks, "valve_law") and hasattr(hooks, "valve_law_args")):
        raise ParameterError(
            f"export --component valve: model {m.name}'s formulation ({m.strategy.name}) has no "
            f"compiled valve law (hooks valve_law, valve_law_args): use `servovalve fmu "
            f"--component valve`, or export the bench")
    valve = run_valve(m, sc)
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
    ir = codegen.valve_ir(kind, f"{ident}_kernel") if compile_step else ""
    doc = " ".join((hooks.valve_law_args.__doc__ or "").split())
    return ValveExport(m, sc, kind, ident, valve_input,
                       [float(x) for x in ehsv_packed(sc.ehsv, sc.numerics.dt)],
                       [float(x) for x in law], doc, ins, outs, law_inputs, law_outputs, limits,
                       u0, ir, cpu)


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
    a(f"#define {up}_DT {_c_double(ex.dt)} /* EHSV solver step [s] = {ex.dt!r} */")
    a(f"#define {up}_IMAX {_c_double(ex.imax)} /* servo-amplifier limit of the current [A] = "
      f"{ex.imax!r} */")
    a(f"#define {up}_N_EHSV {LY.N_PRM}")
    a(f"#define {up}_N_LAW {len(ex.law)}")
    a("")
    a("/* Parameters, SI units: the EHSV's packed constants (the bench step's layout; its exact")
    a(" * discrete update for dt; unused with the spool as input) and the valve law's constants")
    a(f" * ({_comment(ex.law_doc)}).")
    a(" * Computed by servovalve at export: change a scenario parameter by exporting again. */")
    a("typedef struct {")
    a(f"    double ehsv[{LY.N_PRM}]; /* layout.PARAMS order */")
    a(f"    double law[{len(ex.law)}];")
    a(f"}} {i}_params;")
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
    a(f"void {i}_default_params({i}_params *p);")
    a("/* The EHSV at rest for a current held at `current` [A] (saturated at IMAX): spool at its")
    a(" * static position (clamped at its stops), plays centred on the current. */")
    a(f"void {i}_init(const {i}_params *p, {i}_state *s, double current);")
    a("/* The law at spool displacement xs [m]. Returns SV_OK or SV_NONFINITE. */")
    a(f"int {i}_eval_spool(const {i}_params *p, double xs, const {i}_inputs *u, "
      f"{i}_outputs *y);")
    a("/* Advance the EHSV by n solver steps DT with the current [A] held (saturated at IMAX,")
    a(" * as the servo-amplifier does), then the law at the new spool position. */")
    a(f"int {i}_step_current(const {i}_params *p, {i}_state *s, double current, long n,")
    a(f"    const {i}_inputs *u, {i}_outputs *y);")
    a("")
    a("/* The compiled component itself (the object file). */")
    args = ", ".join(f"{t}{'' if t.endswith('*') else ' '}{n}"
                     for n, t, _ in codegen.VALVE_ARGS)
    a(f"int32_t {i}_kernel({args});")
    a("")
    a("#ifdef __cplusplus")
    a("}")
    a("#endif")
    a("")
    a(f"#endif /* {up}_H */")
    return "\n".join(L) + "\n"


def valve_source_text(ex: ValveExport) -> str:
    from ..bench import layout as LY

    i, up = ex.ident, ex.ident.upper()
    e = ex.scenario.ehsv
    L: list[str] = []
    a = L.append
    a(f"/* {i}.c: the C99 wrapper of the compiled {ex.model.name} valve component ({i}.h). */")
    a(f'#include "{i}.h"')
    a("")
    a(f"typedef char {i}_state_is_packed[(sizeof({i}_state) == 5 * sizeof(double)) ? 1 : -1];")
    a(f"typedef char {i}_inputs_are_packed[(sizeof({i}_inputs) == {len(ex.law_inputs)} * "
      "sizeof(double)) ? 1 : -1];")
    a("")
    a(f"void {i}_default_params({i}_params *p)")
    a("{")
    for k, (n, x) in enumerate(zip(LY.PARAM_NAMES, ex.ehsv, strict=True)):
        if x != 0.0:
            a(f"    p->ehsv[{k}] = {_c_double(x)}; /* {n} = {x!r} */")
        else:
            a(f"    p->ehsv[{k}] = 0.0; /* {n} */")
    for k, x in enumerate(ex.law):
        a(f"    p->law[{k}] = {_c_double(x)}; /* {x!r} */")
    a("}")
    a("")
    a(f"static double {i}_sat(double current)")
    a("{")
    a(f"    return current > {up}_IMAX ? {up}_IMAX : (current < -{up}_IMAX ? -{up}_IMAX : "
      "current);")
    a("}")
    a("")
    a(f"void {i}_init(const {i}_params *p, {i}_state *s, double current)")
    a("{")
    a("    /* the static gain of the EHSV: xs = xs_max (tm_gain i / imax + xs_bias / xs_max) */")
    a(f"    double c = {i}_sat(current);")
    a(f"    double xs = {_c_double(e.xs_max)} * ({_c_double(e.tm_gain)} * c / "
      f"{_c_double(e.imax)} + {_c_double(e.xs_bias)} / {_c_double(e.xs_max)});")
    a("    (void)p;")
    a(f"    xs = xs > {_c_double(e.xs_stop)} ? {_c_double(e.xs_stop)} : xs;")
    a(f"    xs = xs < -{_c_double(e.xs_stop)} ? -{_c_double(e.xs_stop)} : xs;")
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
    a(f"    int32_t status = {i}_kernel(p->ehsv, p->law, st, drive, (const double *)u, "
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
    a(f"    return {i}_call(p, (double *)s, {i}_sat(current), n < 1 ? 1 : n, u, y);")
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
{i}_params p;  {i}_state s;  {i}_inputs u;  {i}_outputs y;
{i}_default_params(&p);
/* the spool as input: the law alone */
int status = {i}_eval_spool(&p, xs_m, &u, &y);
/* the current as input: the EHSV advanced n steps of dt with it held, then the law */
{i}_init(&p, &s, i0_a);
status = {i}_step_current(&p, &s, current_a, n, &u, &y);
```

The law is algebraic and does a fixed amount of work (no iteration); the EHSV step is the
bench's exact discrete update with its threshold and hysteresis. No heap, no globals, no I/O.
The parameters are packed values computed by servovalve: change a scenario parameter by
exporting again.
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


def valve_harness_text(ex: ValveExport) -> str:
    """A C program for agreement tests: ``harness IN OUT`` reads n, then n rows of (drive,
    steps, inputs...) as doubles; steps = 0 evaluates the law at spool displacement ``drive``,
    steps > 0 advances the EHSV (from rest at the first row's current) and evaluates; writes per
    row the status, the law's outputs and xs."""
    i = ex.ident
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
    {i}_default_params(&p);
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


def run_valve_harness(ex: ValveExport, folder: Path, rows, cc: list[str] | None = None
                      ) -> dict[str, Any]:
    """Build the valve export in ``folder`` (if not there), evaluate ``rows`` (n × (2 + inputs):
    drive, EHSV steps, the law's inputs) with :func:`valve_harness_text`; returns {output name:
    array, "xs": array, "status": array}."""
    import numpy as np

    from .export import build_program

    folder = Path(folder)
    i = ex.ident
    if not (folder / f"{i}.h").is_file():
        write_valve_c(ex, folder, ())
    exe = build_program(ex, folder, f"{i}_harness", valve_harness_text(ex), cc)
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
