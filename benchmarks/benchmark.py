"""Throughput benchmarks: valve-map points per second and bench steps per second, per model.

Run from the repository root (after ``pip install -e .``)::

    python benchmarks/benchmark.py            # everything
    python benchmarks/benchmark.py --maps     # characteristic-map kernels only
    python benchmarks/benchmark.py --bench    # EHA bench only
    python benchmarks/benchmark.py --cold     # cold start of `servovalve simulate` to its CSV

Numbers are best-of-N wall times on one core, warm (compiled code loaded from the cache first).
Targets (issues #2, #3): simplified maps >= 1e8 points/s, HF static >= 1e6 points/s; bench
>= 4e7 steps/s for every simplified model, >= 1e7 steps/s for HF; cold start < 3 s.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from servovalve.bench import default_scenario, simulate  # noqa: E402
from servovalve.valves import Valve, get_model, model_names  # noqa: E402


def best_time(fn, repeat: int = 5) -> float:
    fn()  # warm
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_maps() -> None:
    valve = Valve()
    rng = np.random.default_rng(0)
    print("characteristic-map kernels (points/s, one core):")
    for name in model_names():
        m = get_model(name)
        n = 200_000 if m.formulation == "hf" else 5_000_000
        xs = rng.uniform(-5.5e-4, 5.5e-4, n)
        qj = rng.uniform(-2.5e-4, 2.5e-4, n)
        psr = np.full(n, 20e6)
        t = best_time(lambda m=m, xs=xs, qj=qj, psr=psr: m.steady_p12(xs, qj, psr, valve), 3)
        print(f"  {name:7s} {n / t:10.3g} points/s")
    hf = get_model("HF")
    n = 100_000
    xs = rng.uniform(-5.5e-4, 5.5e-4, n)
    qj = rng.uniform(-2.5e-4, 2.5e-4, n)
    leaky = Valve(valve.geometry.replace(clk=1e-12), valve.fluid, valve.supply, valve.gains)
    t = best_time(lambda: hf.steady_p12(xs, qj, 20e6, leaky), 3)
    print(f"  {'HF CLk≠0':7s} {n / t:10.3g} points/s (coupled 2x2 static solve)")


def bench_bench() -> None:
    sc = default_scenario()
    print(f"EHA bench, default scenario ({sc.n_steps} steps of {sc.numerics.dt:g} s), one core:")
    print(f"  {'model':7s} {'record 5e-5 s':>16s} {'record 1e-3 s':>16s}  1-s scenario")
    valve = sc.valve()
    for name in model_names():
        rates = []
        for rec in (sc.numerics.record_dt, 1e-3):
            s2 = sc.updated(numerics={"record_dt": rec})
            simulate(name, s2, valve=valve)
            rates.append(max(simulate(name, s2, valve=valve).steps_per_second
                             for _ in range(5)))
        print(f"  {name:7s} {rates[0]:12.3g} st/s {rates[1]:12.3g} st/s "
              f"{sc.n_steps / rates[0] * 1e3:8.2f} ms")


def bench_cold() -> None:
    exe = [sys.executable, "-m", "servovalve", "simulate", "--model", "C5q", "--no-plot"]
    with tempfile.TemporaryDirectory() as d:
        subprocess.run(exe + ["--out", d], check=True, capture_output=True)  # fill the cache
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            subprocess.run(exe + ["--out", d], check=True, capture_output=True)
            best = min(best, time.perf_counter() - t0)
    print(f"cold start `servovalve simulate --model C5q --no-plot` to its CSV: {best:.2f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--maps", action="store_true")
    ap.add_argument("--bench", action="store_true")
    ap.add_argument("--cold", action="store_true")
    a = ap.parse_args()
    every = not (a.maps or a.bench or a.cold)
    if a.maps or every:
        bench_maps()
    if a.bench or every:
        bench_bench()
    if a.cold or every:
        bench_cold()


if __name__ == "__main__":
    main()
