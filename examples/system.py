"""The catalogue valve in its system: -40 °C, 38 °C and 100 °C oil with 2 m lines to the jack.

The catalogue-class two-stage valve of ``examples/temperature.py`` (its data sheet read at 38 °C,
MIL-PRF-5606H, the torque-motor coil in the same oil) drives the paper's jack through two 2 m
lines of 6 mm bore (``examples/line.py``). The three components together, with HF:

* ``system_step.png``: the first position step (20 mm at 10 ms), jack position and the pressure
  drop along line 1 (valve port minus jack chamber) at the three temperatures, with and without
  the lines;

and the times to reach 10 mm and the slew speed, printed.

Run: ``python examples/system.py [DIR]`` (default docs/img).
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from servovalve import default_scenario  # noqa: E402
from servovalve.bench import simulate  # noqa: E402
from servovalve.plotting import save_figure  # noqa: E402

CATALOGUE = {"rated_current": "15 mA", "rated_flow": "38 L/min", "rated_dp": "70 bar",
             "null_leakage": "1.0 L/min", "f_90deg": "100 Hz", "f_3db": "120 Hz",
             "hysteresis": 3.0, "threshold": 0.5}
TEMPS_C = (-40.0, 38.0, 100.0)
COLORS = {-40.0: "tab:blue", 38.0: "tab:green", 100.0: "tab:red"}
LINES = {"l1": 2.0, "l2": 2.0, "bore": 6e-3}
T_END = 0.12


def system_at(t_c: float, lines: bool):
    """The catalogue valve on MIL-PRF-5606H at ``t_c`` [°C] (sheet read at 38 °C), the coil in
    the same oil, with or without the 2 m lines."""
    base = default_scenario().updated(supply={"psr_nom": 210e5},
                                      oil={"fluid": "MIL-PRF-5606H"}).with_datasheet(CATALOGUE)
    over = {"oil": {"temperature": t_c + 273.15},
            "coil": {"on": True, "temperature": t_c + 273.15},
            "numerics": {"t_end": T_END}}
    if lines:
        over["line"] = LINES
    return base.updated(over)


def first_crossing(t, x, level):
    k = int(np.argmax(x >= level))
    return float(t[k]) if x[k] >= level else float("nan")


def main(out: Path) -> None:
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8.5, 7.0), sharex=True)
    for t_c in TEMPS_C:
        c = COLORS[t_c]
        for lines, style in ((False, ":"), (True, "-")):
            r = simulate("HF", system_at(t_c, lines))
            t, xj = np.asarray(r["t"]), np.asarray(r["XJ"])
            label = f"{t_c:g} °C" + (", 2 m lines" if lines else ", no lines")
            ax1.plot(1e3 * t, 1e3 * xj, style, color=c, lw=1.4, label=label)
            fast = (t > 0.012) & (t < 0.03)
            print(f"{label:>20}: XJ = 10 mm at {1e3 * first_crossing(t, xj, 0.01):.2f} ms, "
                  f"slew {np.max(np.asarray(r['DXJ'])[fast]):.3f} m/s")
            if lines:
                drop = np.asarray(r["P1"]) - np.asarray(r["PJ1"])
                ax2.plot(1e3 * t, 1e-5 * drop, color=c, lw=1.2, label=f"{t_c:g} °C")
    ax1.set_ylabel("jack position XJ [mm]")
    ax1.set_title("catalogue valve (HF) on MIL-PRF-5606H, coil on: the first position step")
    ax1.legend(fontsize=8, ncol=2, loc="lower right")
    ax1.grid(alpha=0.4)
    ax2.set_ylabel("line 1 drop P1 - PJ1 [bar]")
    ax2.set_xlabel("time t [ms]")
    ax2.set_title("pressure drop along line 1 (valve port minus jack chamber), 2 m, 6 mm bore")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.4)
    fig.tight_layout()
    save_figure(fig, out / "system_step.png")
    plt.close(fig)


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parents[1]
         / "docs" / "img")
