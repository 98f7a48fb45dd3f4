"""Compile the bench kernels a command needs side by side, in worker processes (opt-in).

A command that runs several models (``servovalve demo``, ``compare``) meets one cold kernel per
formulation after an install or an edit, and numba compiles them one after the other in one
process, on one core. With ``SERVOVALVE_COMPILE_WORKERS=N`` (N >= 2),
:func:`compile_in_background` compiles each cold kernel in a worker process of its own (at most
N, at most one per usable core) into the on-disk cache, while the caller goes on (the demo
computes its static maps meanwhile); :meth:`Compiling.wait` returns when they are cached, and
the caller's runs then load them. It is off by default: on the shared 2-core development
machine the workers spent about four times the system time of one process and a cold
``servovalve demo`` took longer with them (docs/development.md, "What compiles when"). Nothing
is started when fewer than two kernels are cold or only one core is usable: the first run
compiles its kernel as it always does. A worker
that fails leaves its kernel to the caller's run, which compiles it and reports any error as
usual.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence

__all__ = ["kernel_ready", "cold_kernels", "compile_in_background", "Compiling"]


def kernel_ready(dispatcher) -> bool | None:
    """Is a compiled entry point ready: in memory, or in numba's on-disk cache (None: unknown)?

    Reads numba's cache index, and that of the compiled code shipped in the package, the way
    numba does when it loads (same key: signature, target, code and closure hashes), without
    compiling or loading anything.
    """
    if dispatcher.signatures:
        return True
    try:
        cache = dispatcher._cache
        codegen = dispatcher.targetctx.codegen()
        shipped = getattr(cache, "shipped_keys", None)  # numba's own cache: none shipped
        index = [*cache._cache_file._load_index(), *(shipped(codegen) if shipped else ())]
        return any(cache._index_key(key[0], codegen) == key for key in index)
    except Exception:  # a numba without these internals: say nothing rather than guess
        return None


def kernel_code(model, scheme: str = "default") -> int:
    """Kernel code a model runs with (``scheme`` applies to HF, the model with port states)."""
    return model.strategy.kind_for(scheme if model.strategy.has_ports else "default")


def cold_kernels(models, scheme: str = "default", ideal: bool = True) -> dict[int, str]:
    """Kernel code -> the first model of ``models`` (``ValveModel``) that needs it, for every
    single-run kernel that is neither compiled nor cached (``ideal``: the kernel of an EHSV
    without threshold, hysteresis and 2nd order, see ``EHSV.ideal``)."""
    from .kernel import RUN_CHUNK, RUN_CHUNK_PLAIN

    entries = RUN_CHUNK_PLAIN if ideal else RUN_CHUNK
    out: dict[int, str] = {}
    for m in models:
        code = kernel_code(m, scheme)
        if code not in out and kernel_ready(entries[code]) is False:
            out[code] = m.name
    return out


def _usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _compile_one(model: str, scenario, scheme: str) -> str:
    """Worker: run ``model`` on ``scenario`` shortened to a few steps (the kernel is the same,
    whatever the run's length), which compiles its kernel into the on-disk cache."""
    from .run import simulate

    warnings.simplefilter("ignore")
    dt = scenario.numerics.dt
    sc = scenario.updated(numerics={"t_end": 10 * dt, "record_dt": dt})
    simulate(model, sc, scheme=scheme)
    return model


class Compiling:
    """Kernels being compiled in worker processes (see :func:`compile_in_background`)."""

    def __init__(self, pool=None, futures: Sequence = ()):
        self._pool = pool
        self._futures = list(futures)

    @property
    def models(self) -> list[str]:
        """The models whose kernels are compiled in the workers (one per kernel)."""
        return [f.model for f in self._futures]

    def wait(self) -> None:
        """Return when every worker has finished (a failed one is ignored, see the module)."""
        for f in self._futures:
            try:
                f.result()
            except Exception:  # noqa: BLE001 -- the caller's run compiles it and reports
                pass
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        self._futures = []


def compile_in_background(models, scenario=None, scheme: str = "default",
                          workers: int | None = None) -> Compiling:
    """Start compiling the cold single-run kernels of ``models`` for ``scenario`` in worker
    processes; returns at once (see the module docstring).

    Parameters
    ----------
    models : sequence of ValveModel
        The models the command will run.
    scenario : Scenario, optional
        The scenario they run (its EHSV decides which kernel variant); default the paper's.
    scheme : str
        Integration scheme, as for :func:`~servovalve.bench.simulate`.
    workers : int, optional
        At most this many worker processes, and at most the usable cores (default:
        ``SERVOVALVE_COMPILE_WORKERS`` if set, else 1: none, see the module docstring).

    Returns
    -------
    Compiling
        Call its ``wait()`` before the runs.
    """
    from .scenario import default_scenario

    sc = scenario if scenario is not None else default_scenario()
    cold = cold_kernels(models, scheme, sc.ehsv.ideal)
    if workers is None:
        env = os.environ.get("SERVOVALVE_COMPILE_WORKERS", "").strip()
        workers = int(env) if env.isdigit() else 1
    n = min(len(cold), workers, _usable_cores())
    if len(cold) < 2 or n < 2:
        return Compiling()
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    # spawn, not fork: the parent may hold threads (numba's, a plotting backend's)
    pool = ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn"))
    futures = []
    for name in cold.values():
        f = pool.submit(_compile_one, name, sc, scheme)
        f.model = name
        futures.append(f)
    return Compiling(pool, futures)
