"""The bench step as native code: numba -> LLVM IR -> object code (llvmlite), one source.

:func:`step_function` is the function the native export compiles: one bench step of a
formulation kernel code, made of the *same* compiled pieces the numba kernels inline
(:func:`servovalve.bench.kernel._step`, the divergence guard
:func:`~servovalve.bench.kernel._health`, the generated state accessors of
:mod:`servovalve.bench.layout` and the formulation's ``linearize`` / ``finish`` through
:mod:`servovalve.formulations.dispatch`). It is compiled with :func:`numba.cfunc` under numpy's
error model (as :func:`~servovalve.bench.kernel.run_chunk`) and called through a small C-ABI
wrapper written in IR (:func:`_wrapper_ir`):

.. code-block:: c

    int32_t kernel(const double *prm, double *state, double com, double fr, double psr,
                   int64_t n, double *info);

It advances ``state`` (:data:`~servovalve.bench.layout.STATES` order) by ``n`` solver steps with
the inputs held, reading the packed parameters ``prm`` (:data:`~servovalve.bench.layout.PARAMS`
order), and stops at the first step the divergence guard refuses (the state is then the one
before that step). It returns the guard's status code (0 ok) and writes ``info[0]`` = steps done,
``info[1]`` = worst residual [Pa] and ``info[2]`` = unconverged steps of an iterated scheme (0
for a closed-form step), as :func:`~servovalve.bench.kernel.run_chunk` accounts them. Pointers
instead of arrays keep numba's runtime (reference counting, exceptions) out of the code: the
module's only external symbols are libm's ``sqrt`` and LLVM intrinsics, and it links into a plain
C program.

:func:`kernel_ir` returns that module's LLVM IR with the kernel renamed and everything but it and
what it calls removed; :func:`emit_object` compiles IR to an object file for a target triple.
The IR is cached per source stamp of this module (which covers every module the step inlines,
:func:`servovalve._jit.source_stamp`), so an edit to a formulation gives new IR.
"""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
from pathlib import Path

__all__ = ["step_function", "kernel_ir", "emit_object", "TRIPLES", "KERNEL_ARGS",
           "ptuple", "valve_function", "valve_ir", "VALVE_ARGS"]

#: Object files the C export ships: target triple -> (file tag, what it is for). The host is
#: added by the export; these are the embedded targets.
TRIPLES: dict[str, str] = {
    "x86_64-unknown-linux-gnu": "x86_64-linux",
    "aarch64-unknown-linux-gnu": "aarch64-linux",
    "armv7-unknown-linux-gnueabihf": "armv7-linux-gnueabihf",
}

#: The kernel's C arguments, in order (name, C type, meaning).
KERNEL_ARGS = (("prm", "const double *", "packed parameters (layout.PARAMS order)"),
               ("state", "double *", "run state (layout.STATES order), advanced in place"),
               ("com", "double", "position command at the end of the step [m]"),
               ("fr", "double", "external load at the end of the step [N]"),
               ("psr", "double", "supply minus return pressure at the end of the step [Pa]"),
               ("n", "int64_t", "solver steps to take with these inputs"),
               ("info", "double *", "out: steps done, worst residual [Pa], unconverged steps"))

_PTUPLE = None


def ptuple():
    """The compiled ``ptuple(p)``: the packed parameters behind pointer ``p`` as the tuple the
    single-run loop holds in registers (:func:`~servovalve.bench.layout.consts` of an array),
    generated with one load per parameter."""
    global _PTUPLE
    if _PTUPLE is None:
        from ..bench.layout import N_PRM, _compile

        _PTUPLE = _compile("ptuple", ["return (" + "".join(f"p[{i}], " for i in range(N_PRM))
                                      + ")"], ["p"])
    return _PTUPLE


def step_function(kind: int):
    """The Python function of one bench step of kernel code ``kind`` (to compile as a cfunc)."""
    from ..bench import kernel as K
    from ..bench import layout as LY
    from ..formulations import dispatch as F

    pt = ptuple()
    plays = 1  # the general step: threshold, hysteresis and 2nd-order speed stop included
    ok = K.STATUS_OK
    step_, health = K._step, K._health
    load, store = LY.load_state, LY.store_state
    maxit, tolerance = F.maxit, F.tolerance

    def step(p, st, com, fr, psr, n, info):
        c = pt(p)
        s = load(st)
        h = ok
        # counted in doubles: a 64-bit integer's conversion is a runtime-library call on armv7
        done = 0.0
        bad = 0.0
        worst = 0.0
        for _k in range(n):
            xj0 = s.xj
            s2, res = step_(kind, c, com, fr, psr, s, plays)
            if maxit(kind) > 1:  # as run_chunk: only iterated schemes account a residual
                if res > tolerance(kind, c, psr):
                    bad += 1.0
                worst = res if res > worst else worst
            h = health(c, s2, s2.xj - xj0)
            if h != ok:
                break
            s = s2
            done += 1.0
        store(st, s)
        info[0] = done
        info[1] = worst
        info[2] = bad
        return h

    return step


def _signature():
    from numba import types

    f8p = types.CPointer(types.float64)
    return types.int32(f8p, f8p, types.float64, types.float64, types.float64, types.int64, f8p)


#: The valve component's C arguments, in order (name, C type, meaning).
VALVE_ARGS = (("prm", "const double *", "the EHSV's packed parameters (layout.PARAMS order)"),
              ("law", "const double *", "the valve law's constants"),
              ("state", "double *", "EHSV state (bench.ehsv.EHSV_STATES order), advanced in "
                                     "place"),
              ("drive", "double", "coil current [A] when n > 0, else the spool displacement "
                                  "[m]"),
              ("u", "const double *", "the valve's inputs (the formulation's VALVE_FMU_INPUTS "
                                      "order)"),
              ("n", "int64_t", "EHSV solver steps with the current held (0: drive is the "
                               "spool displacement)"),
              ("out", "double *", "out: the law's two outputs, then the spool displacement "
                                  "[m]"))


def valve_function(kind: int):
    """The Python function of the valve component of kernel code ``kind`` (to compile as a
    cfunc): the EHSV advanced ``n`` steps by the bench's own step with the current held
    (:func:`~servovalve.bench.ehsv.ehsv_step`, as ``spool_held``), then the formulation's
    compiled valve law (its ``valve_law`` hook, the Python valve FMU's law) at the spool
    position. Status 0, or the guard's non-finite code when an output is not finite."""
    from ..bench import kernel as K
    from ..bench.ehsv import ehsv_step
    from ..formulations.dispatch import kernel_entry

    mod = kernel_entry(kind)[5]
    law = mod.valve_law
    pt = ptuple()
    ok, nonfinite = K.STATUS_OK, K.STATUS_NONFINITE
    inf = float("inf")

    def valve(p, g, st, drive, u, n, out):
        xs = drive
        if n > 0:
            c = pt(p)
            th, thd, x, ih, it = st[0], st[1], st[2], st[3], st[4]
            for _k in range(n):
                th, thd, x, ih, it = ehsv_step(c, drive, th, thd, x, ih, it, 1)
            st[0], st[1], st[2], st[3], st[4] = th, thd, x, ih, it
            xs = x
        o0, o1 = law(xs, u, g)
        out[0] = o0
        out[1] = o1
        out[2] = xs
        return ok if abs(o0 + o1 + xs) < inf else nonfinite

    return valve


def _valve_signature():
    from numba import types

    f8p = types.CPointer(types.float64)
    return types.int32(f8p, f8p, f8p, types.float64, f8p, types.int64, f8p)


_DEF = re.compile(r'^define [^@]*@("[^"]+"|[\w.$]+)\(', re.M)
_SYM = r'@("[^"]+"|[\w.$]+)'


def _split_top(ir_text: str) -> tuple[list[str], list[tuple[str, str, str]]]:
    """(header lines, [(kind, symbol, text)]) of a textual LLVM module: each function
    definition, declaration, global and attribute group as one entry."""
    lines = ir_text.splitlines()
    header: list[str] = []
    items: list[tuple[str, str, str]] = []
    i = 0
    while i < len(lines):
        ln = lines[i]
        if ln.startswith("define "):
            j = i
            while lines[j] != "}":
                j += 1
            name = _DEF.match(ln).group(1)
            items.append(("define", name, "\n".join(lines[i:j + 1])))
            i = j + 1
            continue
        if ln.startswith("declare "):
            name = re.search(r"@([\w.$]+)\(", ln).group(1)
            items.append(("declare", name, ln))
        elif ln.startswith("@"):
            name = re.match(_SYM, ln).group(1)
            items.append(("global", name, ln))
        elif ln.startswith("attributes ") or ln.startswith("!"):
            items.append(("meta", "", ln))
        elif ln.startswith(("target ", "source_filename", "; ModuleID")):
            header.append(ln)
        i += 1
    return header, items


def _prune(ir_text: str, root: str) -> str:
    """The module with only ``root`` and the symbols it reaches (the rest of numba's module:
    the Python-facing wrapper's definitions, its environment global)."""
    header, items = _split_top(ir_text)
    by_name = {name: (kind, text) for kind, name, text in items if kind != "meta"}
    keep: set[str] = set()
    todo = [root]
    while todo:
        n = todo.pop()
        if n in keep or n not in by_name:
            continue
        keep.add(n)
        todo.extend(re.findall(_SYM, by_name[n][1]))
    out = header + [""]
    out += [text for kind, name, text in items if kind != "meta" and name in keep]
    out += [text for kind, _n, text in items if kind == "meta"]
    return "\n".join(out) + "\n"




#: LLVM types of the C arguments of :data:`KERNEL_ARGS` and :data:`VALVE_ARGS`
_LLVM = {"const double *": "ptr", "double *": "ptr", "double": "double", "int64_t": "i64"}


def _wrapper_ir(symbol: str, inner: str, args: tuple = KERNEL_ARGS, ret: str = "i32") -> str:
    """A C-ABI function ``symbol`` (arguments ``args``, :data:`KERNEL_ARGS` by default) calling
    numba's compiled function ``inner`` through numba's calling convention (status, pointer to
    the return value, exception-info pointer, then the arguments): the function's status, or
    -1 if the compiled code raised (an internal error: validated parameters never make it
    raise). It cannot unwind, which keeps an unwinder's personality routine out of the ARM
    objects."""
    params = ", ".join(f"{_LLVM[t]} %{n}" for n, t, _ in args)
    align = {"i32": 4, "i64": 8}[ret]
    return f"""
define {ret} @{symbol}({params})
    nounwind {{
entry:
  %ret = alloca {ret}, align {align}
  %exc = alloca ptr, align 8
  store {ret} 0, ptr %ret, align {align}
  %st = call i32 @{inner}(ptr %ret, ptr %exc, {params})
  %ok = icmp eq i32 %st, 0
  br i1 %ok, label %done, label %fail
done:
  %v = load {ret}, ptr %ret, align {align}
  ret {ret} %v
fail:
  ret {ret} -1
}}
"""


def _compile_ir(kind: int, symbol: str, component: str = "bench") -> str:
    from numba import cfunc

    fn, sig, args = ((step_function(kind), _signature(), KERNEL_ARGS) if component == "bench"
                     else (valve_function(kind), _valve_signature(), VALVE_ARGS))
    cf = cfunc(sig, error_model="numpy", nopython=True)(fn)
    text = cf._library.get_llvm_str()
    inner = cf.native_name.removeprefix("cfunc.")
    if f"@{inner}(" not in text:  # pragma: no cover - numba's naming changed
        raise RuntimeError("native export: numba's compiled function is not in its module")
    # numba's own C-ABI wrapper reports a raised exception through the Python C-API; ours
    # returns a status instead, so the module needs nothing from Python
    text = _prune(text + _wrapper_ir(symbol, inner, args), symbol)

    # the wrapper is the module's one exported symbol (what it calls becomes internal); numba's
    # IR names no CPU, so the module retargets by its triple and data layout alone
    def linkage(m: re.Match) -> str:
        return m.group(0) if f"@{symbol}(" in m.group(0) else "define internal " + m.group(2)

    text = re.sub(r"^define (linkonce_odr |internal |private )?(.*)$", linkage, text, flags=re.M)
    return _inline(text)


def _inline(text: str) -> str:
    """The module after LLVM's -O3 module pipeline (generic CPU): numba's function is inlined
    into the wrapper, one function is left. Without fast-math flags in the IR no pass may
    reorder or contract a floating-point operation, so the bits stay."""
    import llvmlite.binding as llvm

    llvm.initialize_all_targets()
    llvm.initialize_all_asmprinters()
    tm = llvm.Target.from_default_triple().create_target_machine(opt=3)
    mod = llvm.parse_assembly(text)
    mod.verify()
    pb = llvm.create_pass_builder(tm, llvm.create_pipeline_tuning_options(speed_level=3))
    pb.getModulePassManager().run(mod, pb)
    return str(mod)


def _in_package(kind: int) -> bool:
    from ..formulations import kind_owner
    from ..formulations.dispatch import LINE_OFFSET

    k = int(kind)
    owner = kind_owner(k - LINE_OFFSET if k >= LINE_OFFSET else k)  # a line variant: its scheme's
    return owner is not None and owner[0].module.startswith("servovalve.")


def _cache_file(kind: int, component: str = "bench") -> Path | None:
    from .._jit import _prune, cache_root, source_stamp

    stamp = source_stamp(__name__)
    d = cache_root() / "native" / stamp
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    _prune(d.parent, d)  # old stamps go as the kernels' do (the recent ones stay)
    # the code in memory names the file too: a process that imported this module before an
    # edit on disk (whose stamp it then reads) never serves or stores IR of another signature
    if component == "bench":
        code, sig, args = step_function.__code__, _signature(), KERNEL_ARGS
    else:
        code, sig, args = valve_function.__code__, _valve_signature(), VALVE_ARGS
    live = hashlib.sha256(repr((code.co_code, code.co_consts, _wrapper_ir("k", "i", args),
                                sig)).encode()).hexdigest()[:12]
    return d / f"{'kernel' if component == 'bench' else 'valve'}{int(kind)}-{live}.ll"


def _cached_ir(kind: int, symbol: str, component: str) -> str:
    cached = _cache_file(kind, component) if _in_package(kind) else None
    if cached is not None and cached.is_file():
        text = cached.read_text()
    else:
        text = _compile_ir(kind, "servovalve_kernel", component)
        if cached is not None:
            fd, tmp = tempfile.mkstemp(dir=cached.parent, suffix=".tmp")
            with os.fdopen(fd, "w") as fh:
                fh.write(text)
            os.replace(tmp, cached)
    return text.replace("@servovalve_kernel(", f"@{symbol}(")


def kernel_ir(kind: int, symbol: str) -> str:
    """LLVM IR (text) of the bench step of kernel code ``kind``, its one external function
    named ``symbol`` (C ABI, :data:`KERNEL_ARGS`).

    Cached under this module's source stamp for the package's formulations; a formulation
    registered from outside the package is compiled every time."""
    return _cached_ir(kind, symbol, "bench")


def valve_ir(kind: int, symbol: str) -> str:
    """LLVM IR (text) of the valve component of kernel code ``kind`` (:func:`valve_function`),
    its one external function named ``symbol`` (C ABI, :data:`VALVE_ARGS`); cached as
    :func:`kernel_ir`."""
    return _cached_ir(kind, symbol, "valve")


def ir_digest(text: str) -> str:
    """A short digest of IR text (the export's README names it)."""
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def emit_object(ir_text: str, triple: str, pic: bool = True, cpu: str = "generic") -> bytes:
    """Compile LLVM IR ``ir_text`` to an ELF object for ``triple`` (llvmlite's LLVM, -O3, no
    fast-math: IEEE operations in the IR's order, so every CPU gives the same bits).

    ``cpu``: "generic" (the target's baseline: runs on every CPU of the triple) or "host" (this
    machine's CPU and its features, as numba compiles; for the host triple only)."""
    import llvmlite.binding as llvm

    llvm.initialize_all_targets()
    llvm.initialize_all_asmprinters()
    target = llvm.Target.from_triple(triple)
    if cpu == "host":
        if triple != llvm.get_process_triple():
            raise ValueError(f"cpu = 'host' applies to the host triple only, not {triple}")
        name, features = llvm.get_host_cpu_name(), llvm.get_host_cpu_features().flatten()
    elif cpu == "generic":
        name, features = "", ""
    else:
        raise ValueError(f"cpu = {cpu!r}: choose 'generic' or 'host'")
    tm = target.create_target_machine(cpu=name, features=features, opt=3,
                                      reloc="pic" if pic else "static", codemodel="default")
    text = re.sub(r'^target triple = ".*"$', f'target triple = "{triple}"', ir_text, flags=re.M)
    text = re.sub(r'^target datalayout = ".*"$', f'target datalayout = "{tm.target_data}"',
                  text, flags=re.M)
    mod = llvm.parse_assembly(text)
    mod.verify()
    return tm.emit_object(mod)
