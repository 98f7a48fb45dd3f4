"""The catalogue valve with 2 m lines between valve and jack, against the same bench without.

The data-sheet valve of ``datasheet_example`` (a 19 L/min two-stage valve, docs/datasheet.md)
on the paper's bench, model HF, the first position step (20 mm at 10 ms): with lines of 2 m
(bore 6 mm, rigid wall) on both ports, and without (docs/theory.md §7.10). Two figures: the
jack's step response, and the pressures at both ends of each line (the valve's ports P1, P2
and the jack's chambers PJ1, PJ2).

Run: ``python examples/line.py [FOLDER]`` (default docs/img): writes line_step.png and
line_pressures.png.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

from servovalve.bench import load_scenario, simulate  # noqa: E402
from servovalve.io import atomic_write  # noqa: E402

LINES = {"l1": 2.0, "l2": 2.0, "bore": 6e-3}
T_END = 0.12


def main(folder: str = "docs/img") -> None:
    out = Path(folder)
    sc = load_scenario("datasheet_example").updated(numerics={"t_end": T_END})
    without = simulate("HF", sc)
    lined = simulate("HF", sc.updated(line=LINES))
    label = f"2 m lines (bore {LINES['bore'] * 1e3:g} mm)"

    fig, (a0, a1) = plt.subplots(2, 1, figsize=(8, 6.4), sharex=True)
    a0.plot(without.t * 1e3, without.Com * 1e3, color="0.6", lw=0.9, ls=":", label="command")
    a0.plot(without.t * 1e3, without.XJ * 1e3, color="black", label="no lines")
    a0.plot(lined.t * 1e3, lined.XJ * 1e3, color="tab:red", label=label)
    a0.set(ylabel="jack position XJ [mm]",
           title="catalogue valve (HF), the first position step: 20 mm at 10 ms")
    a1.plot(without.t * 1e3, without.DXJ * 1e3, color="black", label="no lines")
    a1.plot(lined.t * 1e3, lined.DXJ * 1e3, color="tab:red", label=label)
    a1.set(xlabel="time t [ms]", ylabel="jack speed DXJ [mm/s]")
    for a in (a0, a1):
        a.grid(True, alpha=0.4)
        a.legend(fontsize=9)
    fig.tight_layout()
    p = out / "line_step.png"
    atomic_write(p, lambda f: fig.savefig(f, dpi=110, format="png"))
    print(f"wrote {p}")

    fig, (b0, b1) = plt.subplots(2, 1, figsize=(8, 6.4), sharex=True)
    for a, k in ((b0, 1), (b1, 2)):
        a.plot(without.t * 1e3, without[f"P{k}"] / 1e6, color="black", lw=1.0,
               label=f"no lines: P{k} (port = chamber)")
        a.plot(lined.t * 1e3, lined[f"P{k}"] / 1e6, color="tab:blue", lw=1.0,
               label=f"2 m lines: P{k} at the valve's port")
        a.plot(lined.t * 1e3, lined[f"PJ{k}"] / 1e6, color="tab:red", lw=1.0,
               label=f"2 m lines: PJ{k} in chamber {k}")
        a.set(ylabel=f"port / chamber {k} pressure [MPa]")
        a.grid(True, alpha=0.4)
        a.legend(fontsize=8, loc="best")
    b0.set_title("both ends of each line (gauge pressures)")
    b1.set_xlabel("time t [ms]")
    fig.tight_layout()
    p = out / "line_pressures.png"
    atomic_write(p, lambda f: fig.savefig(f, dpi=110, format="png"))
    print(f"wrote {p}")


if __name__ == "__main__":
    main(*sys.argv[1:2])
