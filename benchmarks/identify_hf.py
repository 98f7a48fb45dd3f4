"""Numbers of docs/identify.md: C5q's gains fitted to HF runs, and the cost of a fit.

    python benchmarks/identify_hf.py [--out DIR]

1. HF runs (the reference) on the paper's scenario and on a sine-command scenario;
2. RMS of XJ against HF of C5q with the analytic gains, with the gains fitted to the HF static
   map (valves/gains.py, ``gains = "fit"``) and with the gains fitted in the time domain to the
   HF paper run (``servovalve.identify``), on both scenarios (fit on one, validate on the other);
3. the wall time of a 5-parameter fit to a 1-s record at dt = 1e-5 s on one core.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from servovalve.bench import default_scenario, simulate
from servovalve.bench.profiles import Profile
from servovalve.identify import identify


def sine_scenario(base):
    """1 s: com = 15 mm·sin(2π·1.5 t) (sampled every 1 ms), a constant 2 kN opposing load."""
    t = np.round(np.arange(0.0, 1.0 + 5e-4, 1e-3), 12)
    com = 0.015 * np.sin(2 * np.pi * 1.5 * t)
    return dataclasses.replace(base, name="sine", com=Profile(t, com, "profiles.com", "m"),
                               fr=Profile.constant(2000.0, "profiles.fr", "N"),
                               psr=Profile.constant(20e6, "profiles.psr", "Pa"))


def rms_xj(res, ref) -> float:
    return float(np.sqrt(np.mean((np.interp(ref.t, res.t, res.XJ) - ref.XJ) ** 2)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=None, help="write the fit folder here")
    args = ap.parse_args()
    paper = default_scenario()
    sine = sine_scenario(paper)
    hf = {s.name: simulate("HF", s, record_dt=1e-4) for s in (paper, sine)}
    fits = {}
    # (label, record fitted, free parameters, signals)
    plan = [("GP, GQ to XJ", "paper", ["gains.gp", "gains.gq"], ["xj"]),
            ("GP, GQ to XJ and P12", "paper", ["gains.gp", "gains.gq"], ["xj", "p12"]),
            ("GQ to XJ and P12", "paper", ["gains.gq"], ["xj", "p12"]),
            ("GQ to XJ and P12, sine run", "sine", ["gains.gq"], ["xj", "p12"])]
    for label, on, free, sig in plan:
        t0 = time.perf_counter()
        f = identify(hf[on], model="C5q", free=free, signals=sig, starts=4, seed=0,
                     inputs="hold")
        fits[label] = f
        print(f"time-domain fit ({label}) to the HF {on} run: {time.perf_counter() - t0:.1f} s, "
              f"status {f.status}")
        for p in f.parameters:
            print(f"   {p.name} = {f.values[p.name]:.5g} {p.unit}, 95 % {f.ci[p.name][0]:.4g} .. "
                  f"{f.ci[p.name][1]:.4g}")
        for w in f.warnings:
            print("   warning:", w)
    print()
    print("| C5q gains | GP [Pa/m] | GQ [m^2/s] | RMS XJ err, paper [mm] | RMS XJ err, sine [mm] |")
    print("|---|---:|---:|---:|---:|")
    rows = [("analytic (Merritt)", "analytic", {}), ("static-map fit", "fit", {})]
    for key, f in fits.items():
        rows.append((f"time-domain fit: {key}", "analytic",
                     {"gains": {k.split(".")[1]: v for k, v in f.values.items()}}))
    for label, mode, over in rows:
        errs = []
        for s in (paper, sine):
            sc = s.updated(over) if over else s
            sc = dataclasses.replace(sc, gains_mode=mode)
            errs.append(rms_xj(simulate("C5q", sc), hf[s.name]) * 1e3)
        g = sc.valve().gains
        print(f"| {label} | {g.gp:.4g} | {g.gq:.4g} | {errs[0]:.4f} | {errs[1]:.4f} |")
    if args.out:
        fits["GP, GQ to XJ and P12"].write(args.out, force=True)

    # cost of a 5-parameter fit: C5q data with noise, 1 s at dt = 1e-5 s, one core
    truth = paper.updated({"jack": {"mass": 12.0, "cj": 1300.0, "fdj": 250.0},
                           "gains": {"gq": 0.6}, "ehsv": {"w_sp": 2 * np.pi * 130}})
    r = simulate("C5q", truth, record_dt=1e-4)
    df = r.to_pandas()[["t_s", "com_m", "fr_n", "psr_pa", "xj_m", "p12_pa"]]
    rng = np.random.default_rng(1)
    df["xj_m"] += rng.normal(0.0, 2e-5, len(df))
    df["p12_pa"] += rng.normal(0.0, 1e5, len(df))
    free5 = ["jack.mass", "jack.cj", "jack.fdj", "gains.gq", "ehsv.w_sp"]
    for starts in (1, 4):
        t0 = time.perf_counter()
        f = identify(df, model="C5q", free=free5, starts=starts, threads=1, inputs="hold")
        wall = time.perf_counter() - t0
        print(f"5-parameter fit, 1 s at dt = 1e-5 s, {starts} start(s): {wall:.2f} s wall "
              f"({f.n_evaluations} lane-batched evaluations, {f.n_runs} runs, compiled loops "
              f"{f.kernel_time:.2f} s), status {f.status}")
        for p in f.parameters:
            print(f"   {p.name} = {f.values[p.name]:.5g} ({f.ci[p.name][0]:.5g} .. "
                  f"{f.ci[p.name][1]:.5g}) {p.unit}")


if __name__ == "__main__":
    main()
