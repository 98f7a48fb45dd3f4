"""Model SQ's null band against HF's: the zero-flow curve P12(xS) and its slope near null.

The paper's valve (analytic gains). SQ's null band takes the valve's null leakage, its null
pressure gain GP and its reduced null flow gain (docs/theory.md §5.9); with ``gains.ql = 0`` it
is the band of GP alone. HF is the four-edge valve with radial clearance.

Run: ``python examples/sq_null_band.py [FIGURE.png]`` (default docs/img/sq_null_band.png).
"""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from servovalve.io import atomic_write  # noqa: E402
from servovalve.plotting import model_color  # noqa: E402
from servovalve.valves.registry import Valve, get_model  # noqa: E402


def main(path: str = "docs/img/sq_null_band.png") -> None:
    v = Valve.from_hf()
    psr = v.supply.psr_nom
    x = np.linspace(-15e-6, 15e-6, 1201)
    curves = [("HF", v, "-", "HF (four edges, radial clearance 2.5 µm)"),
              ("SQ", v, "-", f"SQ, null band from the null leakage "
                             f"{v.gains.ql * 6e4:.3f} L/min"),
              ("SQ", Valve(v.geometry, v.fluid, v.supply, v.gains.replace(ql=0.0)), "--",
               "SQ with gains.ql = 0 (band of GP alone)")]
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(11, 4.8))
    for name, valve, ls, label in curves:
        p12, _flag = get_model(name).steady_p12(x, 0.0, psr, valve)
        c = model_color(name)
        a0.plot(x * 1e6, p12 / 1e6, ls, color=c, label=label)
        xm = 0.5 * (x[1:] + x[:-1])
        a1.plot(xm * 1e6, np.diff(p12) / np.diff(x) / 1e12, ls, color=c, label=label)
    a1.axhline(v.gains.gp / 1e12, color="0.5", lw=0.8, ls=":", label="GP (null pressure gain)")
    a0.set(xlabel="spool displacement xS [µm]", ylabel="P12 at QJ = 0 [MPa]",
           title="zero-flow curve, PSR = 20 MPa")
    a1.set(xlabel="spool displacement xS [µm]", ylabel="dP12/dxS [10¹² Pa/m]",
           title="its slope: the S-shape of the clearance valve")
    for a in (a0, a1):
        a.grid(True, alpha=0.4)
    h, lab = a1.get_legend_handles_labels()
    fig.legend(h, lab, loc="lower center", ncol=2, fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    atomic_write(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    print(f"wrote {path}")


if __name__ == "__main__":
    main(*sys.argv[1:2])
