"""Validation of `servovalve diagnose` on records it has never seen (docs/diagnose.md).

HF runs of the 2-s built-in test (the paper's 1-s sequence, then a ±1 mm 2 Hz sine unloaded)
with 0, 1 or 2 faults among the nine modes of the issue, normalised severity 0.3–1, the ±5 %
manufacturing spread, sensor noise (20 µm XJ, 2 mm/s DXJ, 0.1 MPa P12, 1 µm xS, 10 µA current)
at 1 kHz, diagnosed with the SQ monitor. The calibration uses its own seeds (``--cal-seed``),
disjoint from the validation records' (``--seed``).

Scored on the faulty records whose noise-free signature (the same unit with and without the
fault) is at least 5 noise σ RMS on its most affected signal:
detection, false alarms (healthy records), isolation (true faults among those named present or
ambiguous, at most two extra), severity within 20 % of the true deviation (isolated singles),
time per record.

    python benchmarks/diagnose_validation.py --n 60 --n-cal 60 --json out.json
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np

FAULTS9 = ["leakage", "clearance", "land_wear", "friction", "demagnetisation",
           "air_entrainment", "null_bias", "hysteresis", "threshold"]
NOISE = {"xj_m": 20e-6, "dxj_m_s": 2e-3, "p12_pa": 1e5, "xs_m": 1e-6, "i_a": 1e-5}
COLS = ["xj_m", "dxj_m_s", "p12_pa", "xs_m", "i_a"]


def make_units(n: int, seed: int):
    """n units: a third healthy, a third single, a third double faults (seeded)."""
    from servovalve.diagnose import bit_scenario
    from servovalve.diagnose.calibration import spread_overrides
    from servovalve.faults import get_fault

    rng = np.random.default_rng(seed)
    bit = bit_scenario()
    units, spreads = [], []
    for i in range(n):
        k = i % 3
        names = list(rng.choice(FAULTS9, size=k, replace=False)) if k else []
        faults = {}
        for nm in names:
            f = get_fault(nm)
            s = rng.uniform(0.3, 1.0)
            faults[nm] = f.value_at(s)
        units.append(faults)
        spreads.append(spread_overrides(bit, rng))
    return bit, units, spreads


def signature(bit, units, spreads):
    """Noise-free signature of each unit: max over signals of RMS(faulty − healthy)/σ."""
    from servovalve.diagnose import real_records

    out = []
    for i0 in range(0, len(units), 8):
        u, sp = units[i0:i0 + 8], spreads[i0:i0 + 8]
        faulty = real_records(bit, u, sp)
        healthy = real_records(bit, [{}] * len(u), sp)
        for a, b in zip(faulty, healthy, strict=True):
            out.append(max(float(np.sqrt(np.mean((a[c] - b[c]) ** 2))) / NOISE[c]
                           for c in COLS))
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=60, help="validation records (1/3 healthy)")
    ap.add_argument("--seed", type=int, default=20261224, help="validation seed")
    ap.add_argument("--n-cal", type=int, default=None,
                    help="healthy calibration records (default: the tool's, N_CALIBRATION)")
    ap.add_argument("--cal-seed", type=int, default=1000, help="calibration seed")
    ap.add_argument("--cal-file", default=None,
                    help="read the calibration from this file if it exists, else save it there")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    from pathlib import Path

    import pandas as pd

    from servovalve.diagnose import N_CALIBRATION, Calibration, calibrate, diagnose, real_records
    from servovalve.diagnose.core import setup
    from servovalve.faults import get_fault

    bit, units, spreads = make_units(a.n, a.seed)
    sig = signature(bit, units, spreads)
    recs = []
    for i0 in range(0, a.n, 16):
        recs += real_records(bit, units[i0:i0 + 16], spreads[i0:i0 + 16], noise=NOISE,
                             seed=a.seed + i0)
    a.n_cal = a.n_cal or N_CALIBRATION
    t0 = time.perf_counter()
    if a.cal_file and Path(a.cal_file).is_file():
        cal = Calibration.load(a.cal_file)
        if (cal.n, cal.seed) != (a.n_cal, a.cal_seed):
            raise SystemExit(f"{a.cal_file}: calibration n = {cal.n}, seed {cal.seed}")
    else:
        st = setup(pd.DataFrame(recs[0]), "SQ", "all", None, NOISE, None)
        cal = calibrate(st, n=a.n_cal, seed=a.cal_seed)
        if a.cal_file:
            cal.save(a.cal_file)
    t_cal = time.perf_counter() - t0
    print(f"calibration: {a.n_cal} healthy HF records, seed {a.cal_seed}, T = "
          f"{cal.threshold:.3g} for alpha {cal.alpha}, {t_cal:.1f} s", flush=True)
    rows = []
    for i, (u, r) in enumerate(zip(units, recs, strict=True)):
        t1, c1 = time.perf_counter(), time.process_time()
        d = diagnose(pd.DataFrame(r), model="SQ", noise=NOISE, calibration=cal)
        wall, cpu = time.perf_counter() - t1, time.process_time() - c1
        tab = d.table.set_index("fault")
        named = [f for f in tab.index if tab.verdict[f] in ("present", "ambiguous")]
        truth = list(u)
        # a confident wrong answer: a fault named present that the unit does not have
        wrong = [f for f in tab.index if tab.verdict[f] == "present" and f not in truth]
        iso = bool(truth) and set(truth) <= set(named) and len(named) - len(truth) <= 2
        sev_err = covered = None
        if len(truth) == 1 and iso:
            f = get_fault(truth[0])
            dev = u[truth[0]] - f.healthy
            sev_err = abs(float(tab.severity[truth[0]]) - u[truth[0]]) / abs(dev)
            covered = bool(tab.ci_low[truth[0]] <= u[truth[0]] <= tab.ci_high[truth[0]])
        rows.append({"i": i, "truth": "+".join(truth) or "healthy", "n_true": len(truth),
                     "signature": sig[i], "status": d.status,
                     "named": "+".join(named) or "-", "wrong_present": len(wrong),
                     "isolated": iso, "sev_err": sev_err,
                     "ci_covers": covered, "time": wall, "cpu": cpu})
        print(f"{i:3d} {rows[-1]['truth']:35s} sig {sig[i]:7.1f}  {d.status:9s} "
              f"{rows[-1]['named']:40s} {wall:.2f} s ({cpu:.2f} s CPU)", flush=True)
    df = pd.DataFrame(rows)
    scored = df[(df.n_true > 0) & (df.signature >= 5)]
    healthy = df[df.n_true == 0]
    single = scored[scored.n_true == 1]
    double = scored[scored.n_true == 2]
    res = {
        "n": a.n, "seed": a.seed, "n_cal": a.n_cal, "cal_seed": a.cal_seed,
        "threshold": cal.threshold, "alpha": cal.alpha, "tail": cal.tail,
        "calibration_exceed": cal.empirical_rate(), "t_calibration": t_cal,
        "detection": float((scored.status != "healthy").mean()) if len(scored) else None,
        "n_scored": int(len(scored)),
        "false_alarms": float((healthy.status != "healthy").mean()) if len(healthy) else None,
        "n_healthy": int(len(healthy)),
        "isolation_single": float(single.isolated.mean()) if len(single) else None,
        "n_single": int(len(single)),
        "isolation_double": float(double.isolated.mean()) if len(double) else None,
        "n_double": int(len(double)),
        "severity_within_20pct": (float((single.sev_err.dropna() <= 0.2).mean())
                                  if single.sev_err.notna().any() else None),
        "n_severity": int(single.sev_err.notna().sum()),
        "sev_err_q95": (float(single.sev_err.dropna().quantile(0.95))
                        if single.sev_err.notna().any() else None),
        # the model-error term of the severity intervals this set implies (result.py)
        "severity_model_error": (float(single.sev_err.dropna().quantile(0.95)) / 1.96
                                 if single.sev_err.notna().any() else None),
        "sev_err_max": (float(single.sev_err.dropna().max())
                        if single.sev_err.notna().any() else None),
        "ci_coverage": (float(single.ci_covers.dropna().astype(bool).mean())
                        if single.ci_covers.notna().any() else None),
        "time_median": float(df.time.median()), "time_max": float(df.time.max()),
        "cpu_median": float(df.cpu.median()), "cpu_max": float(df.cpu.max()),
        "weak_faulty": int(((df.n_true > 0) & (df.signature < 5)).sum()),
        # records where a fault the unit does not have is named present (scored faulty ones)
        "wrong_present": int((scored.wrong_present > 0).sum()),
    }
    # confusion: true fault -> named faults (single scored records)
    conf: dict[str, dict[str, int]] = {}
    for r in single.itertuples():
        row = conf.setdefault(r.truth, {})
        for nm in (r.named.split("+") if r.named != "-" else ["none"]):
            row[nm] = row.get(nm, 0) + 1
    res["confusion_single"] = conf
    print(json.dumps(res, indent=1))
    if a.json:
        from servovalve.io import atomic_write

        atomic_write(a.json, json.dumps({"summary": res, "records": rows}, indent=1,
                                        default=float) + "\n")
    return res


if __name__ == "__main__":
    main()
