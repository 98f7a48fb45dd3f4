"""Small-signal models against the nonlinear bench: the numbers and figure of docs/linear.md §6.

Run: ``python examples/linear_validation.py [FIGURE.png]`` (default docs/img/linear_validation.png).
For each case the bench runs a small multisine around its equilibrium (dry friction set to 0) and
the fundamentals are compared with the linear model of the same set-up.
"""

from __future__ import annotations

import sys

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from servovalve.bench.scenario import default_scenario  # noqa: E402
from servovalve.linear import bench_response  # noqa: E402

SC = default_scenario()
# model, load [N], command amplitude per component [m], set-up
CASES = [("C5q", 0.0, 1e-6, "closed_loop"), ("HF", 2000.0, 1e-7, "closed_loop"),
         ("C2", 1000.0, 1e-6, "closed_loop"), ("SQ", 2000.0, 3e-7, "closed_loop"),
         ("C5q", 0.0, 1e-6, "ehsv_valve"), ("HF", 2000.0, 1e-7, "ehsv_valve"),
         ("SQ", 2000.0, 3e-7, "ehsv_valve")]
COLOURS = {"C5q": "C0", "HF": "C1", "C2": "C2", "SQ": "C3"}


def main(path: str = "docs/img/linear_validation.png") -> None:
    fig, axes = plt.subplots(3, 2, figsize=(12, 10), sharex="col")
    for model, fr, amp, kind in CASES:
        if kind == "closed_loop":
            freqs = np.array([2, 4, 6, 10, 16, 24, 34])
            r = bench_response(model, freqs=freqs, amplitude=amp, fr=fr, settle=0.5)
            fl, io, col = np.geomspace(1, 100, 300), ("closed_loop", "xj", "com"), 0
        else:
            freqs = np.array([10, 20, 40, 70, 100, 150, 200, 250])
            r = bench_response(model, freqs=freqs, amplitude=amp, fr=fr, kind=kind, settle=0.1,
                               ga=4 * SC.controller.ga)
            fl, io, col = np.geomspace(5, 400, 300), ("ehsv_valve", "qj", "i"), 1
        ratio = r["measured"] / r["linear"]
        db, deg = 20 * np.log10(np.abs(ratio)), np.degrees(np.angle(ratio))
        print(f"{kind:12s} {model:4s} FR = {fr:6.0f} N, amplitude {amp:g} m: max |error| "
              f"{np.abs(db).max():.3f} dB, {np.abs(deg).max():.2f} deg")
        c = COLOURS[model]
        h = r["model"].response(*io, fl)
        axes[0, col].semilogx(fl, 20 * np.log10(np.abs(h)), color=c,
                              label=f"{model}, FR = {fr:g} N (linear)")
        axes[0, col].semilogx(freqs, 20 * np.log10(np.abs(r["measured"])), "o", color=c,
                              mfc="none", label=f"{model} bench, measured")
        axes[1, col].semilogx(fl, np.degrees(np.unwrap(np.angle(h))), color=c)
        axes[1, col].semilogx(freqs, np.degrees(np.angle(r["measured"])), "o", mfc="none",
                              color=c)
        axes[2, col].semilogx(freqs, db, "o-", ms=4, color=c, label=f"{model} magnitude [dB]")
        axes[2, col].semilogx(freqs, deg / 6, "s--", ms=4, color=c, mfc="none",
                              label=f"{model} phase [deg] / 6")
    axes[0, 0].set_title("closed loop XJ/Com: linear model (lines) vs nonlinear bench (circles)",
                         fontsize=9)
    axes[0, 1].set_title("EHSV + valve QJ/i at constant P12: linear (lines) vs bench (circles)",
                         fontsize=9)
    axes[0, 0].set_ylabel("magnitude [dB]")
    axes[0, 1].set_ylabel("magnitude [dB re 1 m^3/(s A)]")
    for ax in axes[0]:
        ax.legend(fontsize=7)
    for ax in axes[1]:
        ax.set_ylabel("phase [deg]")
    for ax in axes[2]:
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("bench / linear: error")
        ax.axhspan(-0.5, 0.5, color="0.9", zorder=0)
        ax.set_ylim(-0.6, 0.6)
        ax.legend(fontsize=7, ncol=2, loc="upper left")
        ax.set_title("error: band = ±0.5 dB (and ±3° on the phase/6 scale)", fontsize=9)
    for ax in axes.flat:
        ax.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    from servovalve.plotting import save_figure

    save_figure(fig, path, dpi=110)
    print(f"wrote {path}")


if __name__ == "__main__":
    main(*sys.argv[1:2])
