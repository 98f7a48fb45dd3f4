"""The single-run kernel as a shared library, so that a warm process calls it without numba.

A warm ``servovalve simulate`` spends most of its time in numba before and around the run: the
first call of any compiled function initialises numba's target (its registries, numba's numpy
support, scipy.linalg), which costs a process more than everything the package does. This module
keeps, beside numba's cache, a shared library of the bench's single-run loop
(:func:`servovalve.bench.kernel.run_chunk`) per kernel code and variant, compiled from the same
source by numba into LLVM IR and by llvmlite into object code for this host's CPU, as the native
export does (:mod:`servovalve.native.codegen`), then linked by the C compiler
(:func:`servovalve.native.find_c_compiler`). A run whose library is there calls it through
:mod:`ctypes`; numba's target is never initialised for it.

Same bits: the library is the numba kernel's own code (``run_chunk`` inlined into a C-ABI
function of pointers), compiled with the same flags (numpy's error model, no fast-math, so no
pass may reorder or contract a floating-point operation), so its records, state and statistics
are the numba entry point's bit for bit (tested).

Where: ``<cache_root>/native-warm/<stamp>/chunk<kind>-<plays>-<cpu>.so``, the stamp a digest of
the kernel module's source stamp (:func:`servovalve._jit.source_stamp`: the sources of every
module the kernel inlines and the versions of Python, numba, llvmlite and numpy), of this module
and of the code generator, ``cpu`` a digest of the host CPU's name and features. An edit or an
upgrade changes the stamp, so a library of other sources is never found; a missing, unloadable
or foreign library makes the run use numba, as without this module. A process that ran a kernel
with numba for want of its library has it built when it ends, by one detached low-priority
process (one build at a time per library; a failed build leaves a marker and is not retried for
these sources), so the next warm run finds it; :func:`wait_for_builds` waits for such builds
(the benchmarks do). Formulations registered from outside the package are not covered (their
sources are not in the stamp).

The command line's ``simulate`` uses it (:func:`use`): its process is the one whose start-up
matters. A library user's runs keep numba's entry points (the loop rates the benchmarks and the
documentation quote are numba's), unless the process calls :func:`use`.
``SERVOVALVE_NATIVE_KERNEL=0`` turns it off: every run uses numba and nothing is built.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import functools
import hashlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["enabled", "use", "in_use", "library_path", "load_entry", "build",
           "build_in_background", "pending", "wait_for_builds", "ENV", "SYMBOL", "BUILD_TIMEOUT"]

#: Environment variable: "0" makes every run use numba (nothing is loaded or built).
ENV = "SERVOVALVE_NATIVE_KERNEL"
#: The library's one exported function.
SYMBOL = "servovalve_run_chunk"
#: A build older than this [s] that left no library is taken as dead (its lock is ignored).
BUILD_TIMEOUT = 900.0

#: The entry point's C arguments after the profiles' and the record table's sizes, in the
#: order of :func:`~servovalve.bench.kernel.run_chunk` (less ``kind`` and ``plays``).
_ARRAYS = ("prm", "tc", "vc", "sc", "tf", "vf", "sf", "tp", "vp", "sp")

_LOADED: dict[tuple[int, int], object] = {}


_IN_USE = False


def enabled() -> bool:
    """Whether runs may use (and build) the shared libraries (``SERVOVALVE_NATIVE_KERNEL``)."""
    return os.environ.get(ENV, "1").strip() != "0"


def use(on: bool = True) -> None:
    """Run this process's single runs through the libraries (the ``simulate`` command does; a
    library user's process keeps numba's entry points unless it asks)."""
    global _IN_USE
    _IN_USE = bool(on)


def in_use() -> bool:
    """Whether this process runs its single runs through the libraries (:func:`use`, and not
    turned off by ``SERVOVALVE_NATIVE_KERNEL=0``)."""
    return _IN_USE and enabled()


def _cpu_tag() -> str:
    import llvmlite.binding as llvm

    key = f"{llvm.get_process_triple()} {llvm.get_host_cpu_name()} " \
          f"{llvm.get_host_cpu_features().flatten()}"
    return hashlib.sha256(key.encode()).hexdigest()[:12]


#: This module's name (also when it runs as ``python -m``, a build in the background).
_MODULE = "servovalve.native.warm"


@functools.cache
def _folder() -> Path:
    """The folder of the libraries of the current sources: keyed on the kernel module's stamp
    (every module the kernel inlines, and the versions; :func:`servovalve._jit.source_stamp`,
    computed once per process as numba's locator does), this module's and the codegen's."""
    from .._jit import _STAMPS, cache_root, source_stamp

    kernel = "servovalve.bench.kernel"
    h = hashlib.sha256((_STAMPS.get(kernel) or source_stamp(kernel)).encode())
    for f in (Path(__file__), Path(__file__).with_name("codegen.py")):
        h.update(b"\0" + f.read_bytes())
    return cache_root() / "native-warm" / h.hexdigest()[:16]


def library_path(kind: int, plays: int) -> Path:
    """Where the library of kernel code ``kind`` and variant ``plays`` (1: with the EHSV's
    threshold, hysteresis and 2nd-order speed stop; 0: without) is for the current sources."""
    return _folder() / f"chunk{int(kind)}-{int(plays)}-{_cpu_tag()}.so"


def _in_package(kind: int) -> bool:
    from .codegen import _in_package

    return _in_package(kind)


def load_entry(kind: int, plays: int):
    """A callable with the arguments of the numba entry point
    (:data:`~servovalve.bench.kernel.RUN_CHUNK`) that runs the library of ``kind`` and
    ``plays``, or None when there is none to use (off, not built, not loadable, a formulation
    from outside the package)."""
    if not enabled():
        return None
    key = (int(kind), int(plays))
    if key in _LOADED:
        return _LOADED[key]
    fn = None
    if _in_package(kind):
        path = library_path(kind, plays)
        if path.is_file():
            try:
                fn = _bind(ctypes.CDLL(str(path)))
            except (OSError, AttributeError):  # foreign, truncated or stripped: numba runs it
                fn = None
    _LOADED[key] = fn
    return fn


def _bind(lib):
    import numpy as np

    from ..bench.layout import N_SIG

    f = getattr(lib, SYMBOL)
    i64, ptr = ctypes.c_int64, ctypes.c_void_p
    f.restype = i64
    f.argtypes = [ptr] * 10 + [i64] * 3 + [ptr, i64, i64, i64, i64, ptr, i64, ptr]

    def address(a, writable: bool = False) -> int:
        # the compiled loop reads and writes raw memory: only C-ordered float64 arrays
        if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous
                and (a.flags.writeable or not writable)):
            raise TypeError("the native kernel takes C-contiguous float64 arrays")
        return a.ctypes.data

    def entry(prm_vec, tc, vc, sc, tf, vf, sf, tp, vp, sp, state, n0, n1, rec_every, out, row,
              stats):
        arrays = (prm_vec, tc, vc, sc, tf, vf, sf, tp, vp, sp)
        if out.ndim != 2 or out.shape[1] != N_SIG:
            raise TypeError(f"out must have {N_SIG} columns")
        r = f(*(address(a) for a in arrays), tc.size, tf.size, tp.size,
              address(state, True), n0, n1, rec_every, out.shape[0], address(out, True), row,
              address(stats, True))
        if r < 0:  # the compiled code raised: an internal error, never a run's outcome
            raise RuntimeError("the native single-run kernel failed")
        return r

    entry.native = True
    return entry


def _ir(kind: int, plays: int) -> str:
    """LLVM IR of the C-ABI function :data:`SYMBOL` running ``run_chunk(kind, plays, ...)`` on
    arrays built from pointers (numba's cfunc, its calling convention wrapped)."""
    import re

    from numba import carray, cfunc, types

    from ..bench import kernel as K
    from ..bench.layout import N_PRM, N_SIG, N_STATE, N_STATS
    from . import codegen as CG

    run_chunk = K.run_chunk
    f8p, i64 = types.CPointer(types.float64), types.int64
    sig = i64(*([f8p] * 10), i64, i64, i64, f8p, i64, i64, i64, i64, f8p, i64, f8p)
    kind, plays = int(kind), int(plays)

    def chunk(p, tc, vc, sc, tf, vf, sf, tp, vp, sp, nc, nf, np_, st, n0, n1, every, nrows, out,
              row, stats):
        return run_chunk(kind, plays, carray(p, (N_PRM,)), carray(tc, (nc,)), carray(vc, (nc,)),
                         carray(sc, (nc,)), carray(tf, (nf,)), carray(vf, (nf,)),
                         carray(sf, (nf,)), carray(tp, (np_,)), carray(vp, (np_,)),
                         carray(sp, (np_,)), carray(st, (N_STATE,)), n0, n1, every,
                         carray(out, (nrows, N_SIG)), row, carray(stats, (N_STATS,)))

    cf = cfunc(sig, error_model="numpy", nopython=True)(chunk)
    text = cf._library.get_llvm_str()
    inner = cf.native_name.removeprefix("cfunc.")
    names = ["p", *_ARRAYS[1:], "nc", "nf", "np", "state", "n0", "n1", "every", "nrows", "out",
             "row", "stats"]
    kinds = ["double *"] * 10 + ["int64_t"] * 3 + ["double *"] + ["int64_t"] * 4 + [
        "double *", "int64_t", "double *"]
    # numba's calling convention (status, pointer to the return value, exception info, args)
    # behind a C function returning the loop's int64 result, -1 if the compiled code raised
    wrapper = CG._wrapper_ir(SYMBOL, inner, tuple((n, k, "") for n, k in zip(names, kinds,
                                                                              strict=True)),
                             ret="i64")
    text = CG._prune(text + wrapper, SYMBOL)
    # the arrays are views of the caller's memory without a meminfo (null), and numba's
    # reference counting skips a null one: its destructor call is never reached, but must link
    text = re.sub(r"^declare void @NRT_MemInfo_call_dtor\(ptr[^)]*\)[^\n]*$",
                  "define internal void @NRT_MemInfo_call_dtor(ptr %m) {\n  ret void\n}",
                  text, flags=re.M)

    def linkage(m: re.Match) -> str:
        return m.group(0) if f"@{SYMBOL}(" in m.group(0) else "define internal " + m.group(2)

    text = re.sub(r"^define (linkonce_odr |internal |private )?(.*)$", linkage, text, flags=re.M)
    return CG._inline(text)


def build(kind: int, plays: int) -> Path | None:
    """Compile and link the library of ``kind`` and ``plays`` into the cache (atomically); its
    path, or None when there is no C compiler or the link fails."""
    import llvmlite.binding as llvm

    from . import find_c_compiler
    from .codegen import emit_object

    cc = find_c_compiler()
    if cc is None:
        return None
    path = library_path(kind, plays)
    path.parent.mkdir(parents=True, exist_ok=True)
    obj = emit_object(_ir(kind, plays), llvm.get_process_triple(), pic=True, cpu="host")
    with tempfile.TemporaryDirectory(dir=path.parent) as d:
        o, so = Path(d) / "chunk.o", Path(d) / path.name
        o.write_bytes(obj)
        r = subprocess.run([*cc, "-shared", "-o", str(so), str(o), "-lm"], capture_output=True,
                           text=True)
        if r.returncode != 0 or not so.is_file():
            return None
        os.replace(so, path)
    return path


def _marker(kind: int, plays: int, what: str) -> Path:
    p = library_path(kind, plays)
    return p.with_name(p.name + f".{what}")


_WANTED: list[tuple[int, int]] = []


def build_in_background(kind: int, plays: int) -> bool:
    """Ask for the library of ``kind`` and ``plays`` to be built after this process ends (one
    detached, low-priority process builds every library asked for, one after the other, so a
    build never competes with the command that asked for it), unless it exists, failed before
    for these sources, or is off; True if asked."""
    if not enabled() or not _in_package(kind):
        return False
    key = (int(kind), int(plays))
    if key in _WANTED:
        return True
    try:
        if library_path(*key).is_file() or _marker(*key, "failed").exists():
            return False
    except OSError:
        return False
    if not _WANTED:
        atexit.register(_start_builds)
    _WANTED.append(key)
    return True


def _claim(kind: int, plays: int) -> bool:
    """Take the build lock of a library (False: another process is building it)."""
    lock = _marker(kind, plays, "building")
    try:
        lock.parent.mkdir(parents=True, exist_ok=True)
        try:
            with open(lock, "x") as fh:
                fh.write(str(os.getpid()))
            return True
        except FileExistsError:
            if time.time() - lock.stat().st_mtime < BUILD_TIMEOUT:
                return False
            lock.write_text(str(os.getpid()))  # a dead build's lock
            return True
    except OSError:
        return False


def _start_builds() -> None:
    try:
        keys = [k for k in _WANTED if enabled() and not library_path(*k).is_file()
                and _claim(*k)]
    except OSError:  # at exit: a cache that cannot be read builds nothing, silently
        keys = []
    _WANTED.clear()
    if not keys:
        return
    src = str(Path(__file__).resolve().parents[2])  # the tree this process runs
    path = os.pathsep.join(p for p in (src, os.environ.get("PYTHONPATH", "")) if p)
    try:
        subprocess.Popen([sys.executable, "-m", _MODULE, *(str(v) for k in keys for v in k)],
                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, start_new_session=True,
                         env={**os.environ, "PYTHONPATH": path})
    except OSError:
        for k in keys:
            _marker(*k, "building").unlink(missing_ok=True)


def pending() -> list[Path]:
    """The build locks of libraries being built for the current sources."""
    try:
        return sorted(_folder().glob("*.building"))
    except OSError:
        return []


def wait_for_builds(timeout: float = BUILD_TIMEOUT) -> bool:
    """Wait until no library of the current sources is being built; True if none is left."""
    end = time.monotonic() + timeout
    while pending():
        if time.monotonic() > end:
            return False
        time.sleep(0.2)
    return True


def _main(keys: list[tuple[int, int]]) -> int:
    with contextlib.suppress(OSError, AttributeError):
        os.nice(10)  # a background build yields to the user's commands
    bad = 0
    for kind, plays in keys:
        try:
            ok = build(kind, plays) is not None
        except Exception:  # noqa: BLE001 - any failure: numba keeps running it, say so on disk
            ok = False
        with contextlib.suppress(OSError):
            if not ok:
                bad += 1
                _marker(kind, plays, "failed").write_text(
                    "the build failed; numba runs this kernel\n")
            _marker(kind, plays, "building").unlink(missing_ok=True)
    return 1 if bad else 0


if __name__ == "__main__":
    from servovalve.native import warm as _warm  # the module itself, not a copy as __main__

    _args = [int(a) for a in sys.argv[1:]]
    sys.exit(_warm._main(list(zip(_args[::2], _args[1::2], strict=True))))
