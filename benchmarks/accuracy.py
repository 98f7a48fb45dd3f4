"""Step-size accuracy table: every model at dt = 1e-3 ... 2e-6 s against a dt = 1e-6 s run.

Prints, per model and step, the largest error over the paper scenario in XJ [mm], DXJ [m/s] and
P12 [MPa] at the samples every 1 ms, and the observed order of accuracy in XJ between successive
steps (log2 of the error ratio per halving, log(ratio)/log(dt ratio) in general). Also the
difference between HF's linearly implicit scheme and Newton-solved backward Euler at the same step.

    python benchmarks/accuracy.py [--markdown FILE] [--models A,C5q,HF]
"""

from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np

from servovalve.bench import default_scenario, simulate
from servovalve.io import atomic_write
from servovalve.valves.registry import model_names

DTS = (1e-3, 5e-4, 2.5e-4, 1e-4, 5e-5, 2e-5, 1e-5, 5e-6, 2e-6)
DT_REF = 1e-6
REC = 1e-3


def errors(model: str, dt: float, ref, scheme: str = "default") -> tuple[float, float, float]:
    r = simulate(model, default_scenario(), dt=dt, record_dt=REC, scheme=scheme)
    n = min(r.t.size, ref.t.size)
    if not np.allclose(r.t[:n], ref.t[:n], rtol=0, atol=dt * 1e-6):
        raise RuntimeError("sample times differ")
    return (float(np.max(np.abs(r.XJ[:n] - ref.XJ[:n]))),
            float(np.max(np.abs(r.DXJ[:n] - ref.DXJ[:n]))),
            float(np.max(np.abs(r.P12[:n] - ref.P12[:n]))))


def table(models: list[str]) -> str:
    lines = ["| model | dt [s] | max XJ err [mm] | max DXJ err [m/s] | max P12 err [MPa] |"
             " order (XJ) |", "|---|---:|---:|---:|---:|---:|"]
    for m in models:
        ref = simulate(m, default_scenario(), dt=DT_REF, record_dt=REC)
        prev = None
        for dt in DTS:
            ex, ev, ep = errors(m, dt, ref)
            order = "" if prev is None else f"{math.log(prev[1] / ex) / math.log(prev[0] / dt):.2f}"
            lines.append(f"| {m} | {dt:g} | {ex * 1e3:.4f} | {ev:.4f} | {ep / 1e6:.3f} | {order} |")
            prev = (dt, ex)
            print(lines[-1], flush=True)
    if "HF" in models:
        lines += ["", "HF: linearly implicit Euler (default) against Newton-solved backward Euler"
                  " at the same step:", "",
                  "| dt [s] | max XJ diff [mm] | max P12 diff [MPa] | Newton unconverged steps |",
                  "|---:|---:|---:|---:|"]
        for dt in (1e-3, 1e-4, 1e-5):
            a = simulate("HF", default_scenario(), dt=dt, record_dt=REC)
            b = simulate("HF", default_scenario(), dt=dt, record_dt=REC, scheme="newton")
            lines.append(f"| {dt:g} | {np.max(np.abs(a.XJ - b.XJ)) * 1e3:.2e} | "
                         f"{np.max(np.abs(a.P12 - b.P12)) / 1e6:.2e} | "
                         f"{b.status['n_unconverged']} |")
            print(lines[-1], flush=True)
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default=",".join(model_names()))
    ap.add_argument("--markdown", default=None, help="write the table to this file")
    a = ap.parse_args(argv)
    text = table([m.strip() for m in a.models.split(",") if m.strip()])
    if a.markdown:
        atomic_write(a.markdown, text)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    sys.exit(main())
