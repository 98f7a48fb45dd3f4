"""Batch throughput in detail: the lane kernel on 1 and 2 threads, and the Dask overhead.

Run from the repository root (after ``pip install -e '.[dask]'``)::

    python benchmarks/batch.py              # everything (~1-2 min on 2 cores)
    python benchmarks/batch.py --kernel     # lane kernel only (C5q, HF; 1 and 2 threads)
    python benchmarks/batch.py --dask       # Dask LocalCluster against the local path

One sample-step = one run advanced by one solver step (dt = 1e-5 s). Target (issue #24): 10 000
C5q runs of the 1-s default scenario end to end in under 3.5 s on 2 cores; the end-to-end rows are
given with the step check (the default: each run's companion at 2·dt) and without it. The
kernel is warmed in a subprocess first so that this process loads it from numba's on-disk cache
(see docs/studies.md, "Throughput", for why that matters). The headline batch figures are also
part of ``benchmarks/benchmark.py`` (and its JSON); this script adds the 1-thread and C5 rows,
the split of the end-to-end time and the Dask comparison.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchmark import lane_kernel_rate, warm_cache  # noqa: E402  (the one lane-kernel caller)


def end_to_end(n: int, threads: int, step_check: bool = True) -> dict[str, float]:
    """simulate_batch on n validated scenarios, as a user does it: the wall time [s] of
    building the scenarios (``build``), of the compiled calls (``kernel``: the runs and, with
    the step check, their companions at 2·dt), of everything else (``python``: validation,
    packing, the pre-run checks, the step check's companions and estimates, the result) and the
    ``total``; ``cpu`` the process's CPU time over the total [s] (both threads)."""
    from servovalve.batch import simulate_batch
    from servovalve.bench import default_scenario
    from servovalve.bench import kernel as K

    sc = default_scenario()
    spent = [0.0]
    entry = K.lanes_entry

    def timed(*a):  # every compiled call of the batch, its companions' included
        run = entry(*a)

        def call(*args):
            t0 = time.perf_counter()
            out = run(*args)
            spent[0] += time.perf_counter() - t0
            return out
        return call

    K.lanes_entry = timed
    try:
        c0, t0 = time.process_time(), time.perf_counter()
        runs = [("C5q", sc.updated(jack={"fsj": 300.0 + 0.03 * i, "fdj": 200.0}))
                for i in range(n)]
        t1 = time.perf_counter()
        b = simulate_batch(runs, threads=threads, step_check=step_check)
        t2, c2 = time.perf_counter(), time.process_time()
    finally:
        K.lanes_entry = entry
    if not b.ok.all():
        raise RuntimeError("simulate_batch: some C5q runs failed")
    return {"build": t1 - t0, "kernel": spent[0], "python": t2 - t1 - spent[0],
            "total": t2 - t0, "cpu": c2 - c0}


def bench_kernel() -> None:
    import numba

    cores = numba.config.NUMBA_NUM_THREADS
    print("lane kernel, default scenario, 1e5 steps of 1e-5 s per run:")
    for model, n in (("C5q", 10_000), ("C5", 2_000), ("HF", 640)):
        for thr in sorted({1, min(2, cores)}):
            try:
                r = lane_kernel_rate(model, n, thr, repeat=2)
            except Exception as e:  # noqa: BLE001 -- kernel internals changed
                print(f"  {model:4s} {n:6d} runs, {thr} thread(s): n/a ({type(e).__name__}: {e})")
                continue
            print(f"  {model:4s} {n:6d} runs, {thr} thread(s): {r['seconds']:7.3f} s  "
                  f"{r['sample_steps_per_s']:9.3g} sample-steps/s")
    n = 10_000
    thr = min(2, cores)
    for check in (True, False):
        e = end_to_end(n, thr, check)
        print(f"  simulate_batch, {n} C5q scenarios, {thr} threads, step check "
              f"{'on' if check else 'off'}: build {e['build']:.2f} s (Scenario.updated), "
              f"compiled calls {e['kernel']:.2f} s, the rest {e['python']:.2f} s (validation, "
              f"packing, pre-run checks, companions, result), total {e['total']:.2f} s "
              f"(CPU {e['cpu']:.2f} s)")


STUDY = """
[study]
name = "bench_dask"
models = ["C5q"]
seed = 3
chunk_size = {chunk}
[[design]]
type = "sample"
n = {n}
[design.factors]
"fault.leakage" = {{ dist = "uniform" }}
"fault.friction" = {{ dist = "uniform" }}
"""


def bench_dask(n: int = 2_000, chunk: int = 250) -> None:
    import distributed

    from servovalve.study import Study, run_study

    text = STUDY.format(n=n, chunk=chunk)
    print(f"study of {n} C5q runs (1-s scenario) in chunks of {chunk}:")
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        loc = run_study(Study.from_text(text), Path(d) / "local", workers=2)
        t_local = time.perf_counter() - t0
        print(f"  local, 2 threads:               {t_local:6.2f} s "
              f"(kernel {loc.kernel_time:.2f} s, {loc.throughput:.3g} sample-steps/s)")
        t0 = time.perf_counter()
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      host="127.0.0.1", dashboard_address=None,
                                      silence_logs=40) as cluster:
            t_up = time.perf_counter() - t0
            # warm the workers (import + load the compiled kernel from the cache)
            with distributed.Client(cluster) as c:
                c.run(lambda: __import__("servovalve.study"))
            t1 = time.perf_counter()
            das = run_study(Study.from_text(text), Path(d) / "dask",
                            scheduler=cluster.scheduler_address, workers=1)
            t_dask = time.perf_counter() - t1
        print(f"  Dask LocalCluster, 2 workers x 1 thread: {t_dask:6.2f} s "
              f"(+ {t_up:.1f} s cluster start-up; kernel {das.kernel_time:.2f} s summed "
              "over workers)")
        print(f"  overhead of the Dask path: {t_dask - t_local:+.2f} s "
              f"({(t_dask / t_local - 1) * 100:+.0f} %) for {n // chunk} tasks")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kernel", action="store_true")
    ap.add_argument("--dask", action="store_true")
    a = ap.parse_args()
    every = not (a.kernel or a.dask)
    warm_cache()
    if a.kernel or every:
        bench_kernel()
    if a.dask or every:
        bench_dask()


if __name__ == "__main__":
    main()
