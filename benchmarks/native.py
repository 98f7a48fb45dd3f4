"""Steps/s of the native C step beside the numba kernel, in one run, for every model.

    python benchmarks/native.py                  # every model, the `paper` scenario
    python benchmarks/native.py --models C5q,HF --repeats 5 --json native.json

For each model: the numba kernel (``simulate`` with recording as coarse as it gets, best of N,
``Result.wall_time``: the compiled loop only), the C export's ``step`` called once per solver step
through the scenario's inputs, and its ``run`` (one call of n steps with the inputs held, the
FMU's and a 1 kHz loop's way), both best of N in one process of the C harness
(``servovalve.native.export.harness_text``), with the host object for a generic CPU (the
default) and for this machine's CPU (``--cpu host``, as numba compiles), and whether the C
outputs equal simulate()'s bit for bit. HF is measured with both schemes; Newton's iteration
cap is printed. Numbers from a shared machine are noisy: compare columns of one run.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np


def measure(model: str, scheme: str, repeats: int, tmp: Path) -> dict:
    from servovalve.bench import default_scenario, simulate
    from servovalve.native.export import bench_inputs, prepare, run_harness

    sc = default_scenario()
    n = int(round(sc.numerics.t_end / sc.numerics.dt))
    u = bench_inputs(sc, n)
    ex = prepare(model, sc, scheme=scheme)
    out, w = run_harness(ex, tmp / f"{model}_{scheme}", *u, repeats=repeats)
    host = prepare(model, sc, scheme=scheme, cpu="host")
    out_h, w_h = run_harness(host, tmp / f"{model}_{scheme}_host", *u, repeats=repeats)
    ref = simulate(model, sc, record_dt=sc.numerics.dt, scheme=scheme)
    same = all(np.array_equal(np.asarray(ref.XJ)[1:], o["xj"])
               and np.array_equal(np.asarray(ref.P12)[1:], o["p12"]) for o in (out, out_h))
    simulate(model, sc, record_dt=sc.numerics.t_end, scheme=scheme)  # warm
    best = min(simulate(model, sc, record_dt=sc.numerics.t_end, scheme=scheme).wall_time
               for _ in range(repeats))
    return {"model": model, "scheme": scheme, "steps": n, "maxit": ex.maxit,
            "numba_steps_s": n / best, "c_step_steps_s": n / w["step"],
            "c_run_steps_s": n / w["run"], "c_step_host_steps_s": n / w_h["step"],
            "c_run_host_steps_s": n / w_h["run"], "bit_identical": same}


def main(argv=None) -> int:
    from servovalve.valves.registry import model_names

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="all", help="comma-separated models, or all")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", type=Path, default=None, help="write the rows here (atomically)")
    a = ap.parse_args(argv)
    models = model_names() if a.models == "all" else a.models.split(",")
    rows = []
    with tempfile.TemporaryDirectory(prefix="servovalve_native_bench_") as tmp:
        for m in models:
            # every scheme a model has beyond its default (HF: Newton)
            from servovalve.bench.run import scheme_kind, scheme_names
            from servovalve.valves.registry import get_model

            model = get_model(m)
            default = scheme_kind(model, "default")
            schemes = ["default"] + [s for s in scheme_names(model)[1:]
                                     if scheme_kind(model, s) != default]
            for s in schemes:
                rows.append(measure(m, s, a.repeats, Path(tmp)))
    print("| model | scheme | max iterations | numba kernel | C step | C run | C step, host "
          "CPU | C run, host CPU | best C / numba | bit-identical |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---|")
    for r in rows:
        best = max(r[k] for k in r if k.startswith("c_"))
        print(f"| {r['model']} | {r['scheme']} | {r['maxit']} | {r['numba_steps_s']:.3g} | "
              f"{r['c_step_steps_s']:.3g} | {r['c_run_steps_s']:.3g} | "
              f"{r['c_step_host_steps_s']:.3g} | {r['c_run_host_steps_s']:.3g} | "
              f"{best / r['numba_steps_s']:.2f} | {'yes' if r['bit_identical'] else 'NO'} |")
    print("\nsteps/s; C step: one call per solver step through the scenario's inputs; C run: one "
          "call of all the steps, inputs held; generic CPU unless 'host CPU'")
    if a.json:
        from servovalve.io import atomic_write

        atomic_write(a.json, json.dumps({"machine": platform.processor() or platform.machine(),
                                         "python": sys.version.split()[0], "rows": rows},
                                        indent=1))
    return 0 if all(r["bit_identical"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
