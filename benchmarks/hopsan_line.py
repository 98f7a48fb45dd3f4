"""Produce the Hopsan reference of a long line (tests/data/hopsan_line.csv), once.

A 2 m line (bore 6 mm, the paper's oil: ρ = 850 kg/m³, μ = 0.012 Pa·s, β = 1.5 GPa, rigid
wall; Hopsan's wall-viscosity filter made negligible with eta_w = 1e-6 Pa·s) held at 10 MPa,
its far end blocked; at t = 1 ms the pressure at the near end steps to 11 MPa. Hopsan's
``HydraulicHose`` (a transmission-line element with distributed laminar friction) runs it,
driven by an ideal pressure source (``HydraulicPressureSourceQ`` fed by a ``SignalStep``), the
far end a ``HydraulicPlugQ``. This script writes the model file, runs ``hopsancli`` on it and
keeps the far end's pressure with the Hopsan version it came from; no Hopsan code is kept in
the project.

    python benchmarks/hopsan_line.py /path/to/hopsancli [--commit <Hopsan git commit>]
"""

from __future__ import annotations

import argparse
import csv
import datetime
import subprocess
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "tests" / "data" / "hopsan_line.csv"
CASE = {"l": 2.0, "d": 6e-3, "rho": 850.0, "eta": 0.012, "beta_e": 1.5e9, "p0": 10e6,
        "dp": 1e6, "t_step": 1e-3, "dt": 1e-6, "t_end": 0.02,
        "eta_w": 1e-6}


#: samples kept: every 10th step (10 µs; the wave takes 1.5 ms along the line)
KEEP_EVERY = 10


def _component(typename: str, name: str, params: dict[str, float], ports: list[str]) -> str:
    ps = "".join(f'<parameter value="{v!r}" type="double" name="{k}"/>' for k, v in params.items())
    po = "".join(f'<port name="{p}"/>' for p in ports)
    return (f'<component typename="{typename}" name="{name}"><parameters>{ps}</parameters>'
            f"<ports>{po}</ports></component>")


def model_file(c: dict[str, float]) -> str:
    """The Hopsan model (hmf XML) of the case ``c``."""
    n = int(round(c["t_end"] / c["dt"])) + 1
    comps = [
        _component("SignalStep", "Step", {"y_0#Value": c["p0"], "y_A#Value": c["dp"],
                                          "t_step#Value": c["t_step"]}, ["out"]),
        _component("HydraulicPressureSourceQ", "Source", {"P1#Pressure": c["p0"]},
                   ["P1", "p"]),
        _component("HydraulicHose", "Line", {
            "rho#Value": c["rho"], "eta#Value": c["eta"], "d#Value": c["d"], "l#Value": c["l"],
            "beta_e": c["beta_e"], "eta_w": c["eta_w"], "P1#Pressure": c["p0"],
            "P2#Pressure": c["p0"]}, ["P1", "P2"]),
        _component("HydraulicPlugQ", "Plug", {"P1#Pressure": c["p0"]}, ["P1"]),
    ]
    conns = [("Step", "out", "Source", "p"), ("Source", "P1", "Line", "P1"),
             ("Line", "P2", "Plug", "P1")]
    cx = "".join(f'<connect startcomponent="{a}" startport="{b}" endcomponent="{d}" '
                 f'endport="{e}"/>' for a, b, d, e in conns)
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            '<hopsanmodelfile hmfversion="0.4" hopsanguiversion="2.24.0" '
            'hopsancoreversion="2.24.0">'
            "<requirements><componentlibrary>HopsanDefaultComponentLibrary</componentlibrary>"
            '</requirements><system typename="Subsystem" name="line">'
            f'<simulationtime stop="{c["t_end"]!r}" timestep="{c["dt"]!r}" start="0" '
            'inherit_timestep="true"/>'
            f'<simulationlogsettings numsamples="{n}" starttime="0"/>'
            f"<parameters/><aliases/><objects>{''.join(comps)}</objects>"
            f"<connections>{cx}</connections></system></hopsanmodelfile>\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("hopsancli", type=Path)
    ap.add_argument("--commit", default="unknown", help="the Hopsan source's git commit")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="hopsan_line_") as tmp:
        hmf = Path(tmp) / "line.hmf"
        hmf.write_text(model_file(CASE))
        res = Path(tmp) / "full.csv"
        subprocess.run([str(a.hopsancli), "-m", str(hmf), "-s", "hmf", "--resultsFullCSV",
                        str(res), "--resultsCSVSort", "cols"], check=True, cwd=tmp,
                       timeout=600, capture_output=True)
        rows = [r for r in csv.reader(res.open()) if any(r)]
    version = subprocess.run([str(a.hopsancli), "--version"], capture_output=True,
                             text=True).stdout.strip().splitlines()
    head = rows[0]
    it, ip = head.index("Time"), head.index("Line#P2#Pressure")
    rows = rows[2:]  # the names, then the units
    when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    tmp_out = OUT.with_suffix(".tmp")
    with tmp_out.open("w", newline="") as f:
        f.write(f"# Hopsan HydraulicHose, case {CASE}\n")
        ver = version[-1].split("version:")[-1].strip() if version else "unknown"
        f.write(f"# hopsancli version {ver}, Hopsan commit {a.commit}, run {when}\n")
        w = csv.writer(f)
        w.writerow(["t_s", "p_far_pa"])
        for r in rows[::KEEP_EVERY]:
            w.writerow([r[it], r[ip]])
    tmp_out.replace(OUT)
    print(f"wrote {OUT} ({len(rows[::KEEP_EVERY])} samples)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
