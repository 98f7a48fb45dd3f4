"""Which model on which valve: every low-fidelity model against HF on valves it was not built on.

Seeded valves of two kinds, none of them the paper's:

* **data sheets** — rated current 10-40 mA, rated flow 5-60 L/min at 70 bar, null leakage
  λ = 0.5-6 % of the rated opening's flow at the supply, f_90deg 80-200 Hz (half of them with an
  f_3db 1.1-1.3× higher), hysteresis 0-3 %, threshold 0-0.5 %, supply 140-280 bar; the valve is
  derived from the sheet (``Scenario.with_datasheet``), the simplified gains from its geometry;
* **geometries** — port width 2-20 mm, radial clearance 1-8 µm, equal laps on the four edges
  from 2 µm underlap to 2 µm overlap, supply 140-280 bar.

Each runs the paper's bench profile (steps, 4 kN load, supply dip) with the controller gain set
so that the position loop's velocity gain GA·(xSmax/imax)·GQ/AJ is the paper's 40 1/s. Every
model's XJ, DXJ and P12 are compared with HF's (RMS over the record), and the stand's null
leakage of every model with a supply-to-return path is compared with the sheet's (or the HF
geometry's).

    python benchmarks/valves.py [--sheets 12] [--geometries 8] [--seed 2026] [--catalogue]
                                [--markdown FILE]

``--catalogue`` adds the catalogue-class sheets of :data:`CATALOGUE_SHEETS` (5-60 L/min,
140-280 bar, half of them with a cross-port leak CLk, with which the sheet's leakage is read).

Prints one row per valve and model, then the summary: median and worst RMS XJ per model, the
number of valves on which each model is the closest to HF, and the worst relative error of the
stand's null leakage.
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings

import numpy as np

from servovalve.bench import default_scenario, simulate
from servovalve.io import atomic_write
from servovalve.params import InputWarning, ParameterError
from servovalve.rig.core import run_rig
from servovalve.valves.registry import get_model, model_names

LPM = 1e-3 / 60.0
KV = 40.0  # position-loop velocity gain of the paper's bench [1/s]


def sheet_valves(n: int, rng: np.random.Generator):
    for i in range(n):
        psr = float(rng.uniform(140e5, 280e5))
        qr = float(rng.uniform(5.0, 60.0))
        lam = float(rng.uniform(0.005, 0.06))
        f90 = float(rng.uniform(80.0, 200.0))
        sheet = {"rated_current": f"{rng.uniform(10, 40):.3g} mA",
                 "rated_flow": f"{qr:.4g} L/min", "rated_dp": "70 bar",
                 # λ of the rated opening's flow scaled to the supply (datasheet.LEAKAGE_MAX)
                 "null_leakage": f"{lam * qr * math.sqrt(psr / 70e5):.4g} L/min",
                 "f_90deg": f"{f90:.4g} Hz",
                 "hysteresis": float(rng.uniform(0.0, 3.0)),
                 "threshold": float(rng.uniform(0.0, 0.5))}
        if i % 2:
            sheet["f_3db"] = f"{f90 * rng.uniform(1.1, 1.3):.4g} Hz"
        base = default_scenario().updated(supply={"psr_nom": psr})
        label = (f"sheet {i}: {qr:.1f} L/min, leak {lam * 100:.1f} %, {f90:.0f} Hz, "
                 f"{psr / 1e5:.0f} bar")
        yield label, base.with_datasheet(sheet), sheet


#: Catalogue-class sheets (figures of the kind catalogues give for two-stage servovalves, none a
#: real product's), each with the supply its leakage is stated at and the cross-port leak CLk
#: [m^3/(s Pa)] of the valve it describes: the issue's 38 L/min valve without and with a leak,
#: and four more across rated flow, supply, leakage and bandwidth.
#: the issue's catalogue-class 38 L/min sheet (run without and with a cross-port leak)
SHEET_38 = {"rated_current": "15 mA", "rated_flow": "38 L/min", "rated_dp": "70 bar",
            "null_leakage": "1.0 L/min", "f_90deg": "100 Hz", "f_3db": "120 Hz",
            "hysteresis": 3.0, "threshold": 0.5}
CATALOGUE_SHEETS: tuple[tuple[str, float, float, dict], ...] = (
    ("38 L/min, 210 bar", 210e5, 0.0,
     SHEET_38),
    ("38 L/min, 210 bar, CLk 2e-13", 210e5, 2e-13,
     SHEET_38),
    ("5 L/min, 140 bar", 140e5, 0.0,
     {"rated_current": "10 mA", "rated_flow": "5 L/min", "rated_dp": "70 bar",
      "null_leakage": "0.15 L/min", "f_90deg": "200 Hz", "f_3db": "240 Hz",
      "hysteresis": 2.0, "threshold": 0.3}),
    ("15 L/min, 280 bar, CLk 1e-13", 280e5, 1e-13,
     {"rated_current": "20 mA", "rated_flow": "15 L/min", "rated_dp": "70 bar",
      "null_leakage": "0.5 L/min", "f_90deg": "150 Hz", "hysteresis": 1.0,
      "threshold": 0.2}),
    ("25 L/min, 250 bar", 250e5, 0.0,
     {"rated_current": "15 mA", "rated_flow": "25 L/min", "rated_dp": "70 bar",
      "null_leakage": "0.8 L/min", "f_90deg": "120 Hz", "hysteresis": 2.5,
      "threshold": 0.4}),
    ("60 L/min, 175 bar, CLk 5e-13", 175e5, 5e-13,
     {"rated_current": "40 mA", "rated_flow": "60 L/min", "rated_dp": "70 bar",
      "null_leakage": "2.5 L/min", "f_90deg": "80 Hz", "f_3db": "95 Hz",
      "hysteresis": 3.0, "threshold": 0.5}),
)


def catalogue_valves():
    """The valves of :data:`CATALOGUE_SHEETS`, derived from their sheets with their leak."""
    for label, psr, clk, sheet in CATALOGUE_SHEETS:
        base = default_scenario().updated(supply={"psr_nom": psr}, hf={"clk": clk})
        yield f"catalogue {label}", base.with_datasheet(sheet), sheet


def geometry_valves(n: int, rng: np.random.Generator):
    for i in range(n):
        psr = float(rng.uniform(140e5, 280e5))
        w, c_r = float(rng.uniform(2e-3, 20e-3)), float(rng.uniform(1e-6, 8e-6))
        lap = float(rng.uniform(-2e-6, 2e-6))
        sc = default_scenario().updated(
            supply={"psr_nom": psr},
            hf={"w": w, "c_r": c_r, "lap_s1": lap, "lap_1r": lap, "lap_s2": lap, "lap_2r": lap})
        label = (f"geometry {i}: w {w * 1e3:.1f} mm, c_r {c_r * 1e6:.1f} um, lap "
                 f"{lap * 1e6:+.2f} um, {psr / 1e5:.0f} bar")
        yield label, sc, None


def with_loop_gain(sc):
    """The scenario with GA set for the paper's position-loop velocity gain KV."""
    v = sc.valve()
    e = v.ehsv or sc.ehsv
    aj = 0.5 * (sc.jack.a1 + sc.jack.a2)
    ga = KV * aj * e.imax / (e.xs_max * e.tm_gain * v.gains.gq)
    return sc.updated(controller={"ga": ga})


def rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def evaluate(label: str, sc, models: list[str]) -> dict:
    sc = with_loop_gain(sc)
    ref = simulate("HF", sc)
    if ref.status["status"] != "ok":
        return {"label": label, "skip": f"HF: {ref.status['status']}"}
    rows = {}
    for m in models:
        try:
            r = simulate(m, sc)
        except ParameterError as exc:
            rows[m] = {"refused": str(exc).split(";")[0]}
            continue
        n = min(r.t.size, ref.t.size)
        rows[m] = {"XJ": rms(r.XJ[:n], ref.XJ[:n]), "DXJ": rms(r.DXJ[:n], ref.DXJ[:n]),
                   "P12": rms(r.P12[:n], ref.P12[:n]), "status": r.status["status"]}
    leak = {}
    for m in ["HF", *models]:
        if get_model(m).strategy.refusal("leakage", m) or not hasattr(
                get_model(m).strategy.hooks, "blocked_leakage"):
            continue
        leak[m] = run_rig(m, scenario=sc, tests="leakage")["null_leakage"]
    return {"label": label, "rows": rows, "leak": leak}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sheets", type=int, default=12)
    ap.add_argument("--geometries", type=int, default=8)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--catalogue", action="store_true",
                    help="also run the catalogue-class sheets (CATALOGUE_SHEETS), with and "
                         "without a cross-port leak")
    ap.add_argument("--markdown", help="also write the tables to this file")
    a = ap.parse_args(argv)
    warnings.simplefilter("ignore", InputWarning)
    models = [m for m in model_names() if m != "HF"]
    rng = np.random.default_rng(a.seed)
    valves = list(sheet_valves(a.sheets, rng)) + list(geometry_valves(a.geometries, rng))
    if a.catalogue:
        valves += list(catalogue_valves())
    out = ["| valve | " + " | ".join(models) + " | null leakage, stand / stated |",
           "|---|" + "---:|" * len(models) + "---|"]
    results = []
    for label, sc, sheet in valves:
        res = evaluate(label, sc, models)
        results.append(res)
        if "skip" in res:
            out.append(f"| {label} | skipped ({res['skip']}) |")
            print(out[-1], flush=True)
            continue
        cells = []
        for m in models:
            r = res["rows"][m]
            cells.append("refused" if "refused" in r else f"{r['XJ'] * 1e3:.3f}")
        stated = (float(sheet["null_leakage"].split()[0]) * LPM if sheet is not None
                  else res["leak"].get("HF"))
        res["stated"] = stated
        lk = ", ".join(f"{m} {q / LPM:.3f}" for m, q in res["leak"].items())
        out.append(f"| {label} | " + " | ".join(cells) + f" | {lk} / {stated / LPM:.3f} L/min |")
        print(out[-1], flush=True)
    done = [r for r in results if "rows" in r]
    summ = ["", "| model | median RMS XJ [mm] | worst RMS XJ [mm] | median RMS P12 [MPa] | "
            "closest to HF on | worst stand leakage error |", "|---|---:|---:|---:|---:|---:|"]
    best = [min((m for m in models if "XJ" in r["rows"][m]), key=lambda m: r["rows"][m]["XJ"])
            for r in done]
    for m in models:
        xj = [r["rows"][m]["XJ"] for r in done if "XJ" in r["rows"][m]]
        p12 = [r["rows"][m]["P12"] for r in done if "P12" in r["rows"][m]]
        le = [abs(r["leak"][m] / r["stated"] - 1) for r in done if m in r["leak"]]
        summ.append(f"| {m} | {np.median(xj) * 1e3:.3f} | {max(xj) * 1e3:.3f} | "
                    f"{np.median(p12) / 1e6:.3f} | {best.count(m)} of {len(done)} | "
                    + (f"{max(le) * 100:.2f} %" if le else "no leakage path") + " |")
    le_hf = [abs(r["leak"]["HF"] / r["stated"] - 1) for r in done if "HF" in r["leak"]]
    summ.append(f"| HF (reference) | | | | | {max(le_hf) * 100:.2f} % |")
    print("\n".join(summ))
    if a.markdown:
        atomic_write(a.markdown, "\n".join(out + summ) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
