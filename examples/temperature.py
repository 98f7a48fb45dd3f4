"""The catalogue valve at -40 °C, 38 °C and 100 °C: what the oil's temperature changes.

The catalogue-class two-stage valve (15 mA, 38 L/min at 70 bar, 1.0 L/min null leakage at
210 bar, -90° at 100 Hz; tests/test_sheet_valves.py) on MIL-PRF-5606H. Its data sheet is read at
38 °C (``oil.t_ref``): the clearance and width derived there stay, and at another temperature
the oil's viscosity, density and bulk modulus change the flows through them. The torque-motor
coil (80 Ω at 20 °C, 0.25 H, a 1 kHz current loop) sits in the same oil, at its temperature.

Figures (docs/img/):

* ``temperature_null.png``: null leakage and null pressure gain over temperature (HF edge law,
  control ports blocked, at 210 bar), with the laminar clearance law's 1/μ and μ beside them;
* ``temperature_step.png``: the paper's bench scenario (position steps, a load step) with HF,
  jack position and load pressure at the three temperatures.

Run: ``python examples/temperature.py [DIR]`` (default docs/img).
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
from servovalve.datasheet import null_leakage, pressure_gain  # noqa: E402
from servovalve.plotting import save_figure  # noqa: E402

CATALOGUE = {"rated_current": "15 mA", "rated_flow": "38 L/min", "rated_dp": "70 bar",
             "null_leakage": "1.0 L/min", "f_90deg": "100 Hz", "f_3db": "120 Hz",
             "hysteresis": 3.0, "threshold": 0.5}
TEMPS_C = (-40.0, 38.0, 100.0)
COLORS = {-40.0: "tab:blue", 38.0: "tab:green", 100.0: "tab:red"}


def catalogue_at(t_c: float, coil: bool = True):
    """The catalogue valve on MIL-PRF-5606H at ``t_c`` [°C], its sheet read at 38 °C."""
    base = default_scenario().updated(supply={"psr_nom": 210e5},
                                      oil={"fluid": "MIL-PRF-5606H"}).with_datasheet(CATALOGUE)
    over = {"oil": {"temperature": t_c + 273.15}}
    if coil:
        over["coil"] = {"on": True, "temperature": t_c + 273.15}
    return base.updated(over)


def null_figure(path: Path) -> None:
    ts = np.union1d(np.linspace(-40.0, 100.0, 57), TEMPS_C)  # the three marked exactly
    ref = catalogue_at(38.0, coil=False)
    e = ref.valve().ehsv or ref.ehsv
    q, g, mu = [], [], []
    for t in ts:
        sc = catalogue_at(t, coil=False)
        q.append(null_leakage(sc.hf, sc.fluid, sc.supply, e))
        g.append(pressure_gain(sc.hf, sc.fluid, sc.supply, e))
        mu.append(sc.fluid.mu)
    q, g, mu = np.array(q), np.array(g), np.array(mu)
    q0 = null_leakage(ref.hf, ref.fluid, ref.supply, e)
    g0 = pressure_gain(ref.hf, ref.fluid, ref.supply, e)
    mu0 = ref.fluid.mu
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(11, 4.6))
    a0.semilogy(ts, q * 6e4, color="k", label="HF edge law (laminar + turbulent)")
    a0.semilogy(ts, q0 * 6e4 * mu0 / mu, "--", color="0.5",
                label="laminar clearance flow alone, Q ∝ 1/μ")
    a1.semilogy(ts, g * 1e-5 * 1e-3, color="k", label="HF edge law (laminar + turbulent)")
    a1.semilogy(ts, g0 * 1e-5 * 1e-3 * mu / mu0, "--", color="0.5",
                label="laminar clearance flow alone, ∝ μ")
    for t in TEMPS_C:
        k = int(np.argmin(abs(ts - t)))
        a0.plot(ts[k], q[k] * 6e4, "o", color=COLORS[t], label=f"{t:g} °C: {q[k] * 6e4:.3g} L/min")
        a1.plot(ts[k], g[k] * 1e-8, "o", color=COLORS[t],
                label=f"{t:g} °C: {g[k] * 1e-8:.3g} bar/mA")
    a0.set_ylabel("null leakage [L/min]")
    a1.set_ylabel("null pressure gain [bar/mA]")
    a0.set_title("null leakage (ports blocked, 210 bar)")
    a1.set_title("null pressure gain (ports blocked, 210 bar)")
    for a in (a0, a1):
        a.set_xlabel("oil temperature [°C]")
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=8)
    fig.suptitle("catalogue valve (sheet at 38 °C) on MIL-PRF-5606H: clearance fixed, "
                 "viscosity from the fluid's law", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def step_figure(path: Path) -> None:
    fig, (a0, a1) = plt.subplots(2, 1, figsize=(8, 6.4), sharex=True)
    for t in TEMPS_C:
        sc = catalogue_at(t).updated(numerics={"t_end": 0.6})
        r = simulate("HF", sc)
        lab = (f"{t:g} °C (ν = {sc.fluid.mu / sc.fluid.rho * 1e6:.3g} mm²/s, "
               f"coil {sc.coil.resistance:.0f} Ω)")
        a0.plot(r.t, r.XJ * 1e3, color=COLORS[t], lw=1.2, label=lab)
        a1.plot(r.t, r.P12 * 1e-5, color=COLORS[t], lw=1.0, label=lab)
    a0.plot(r.t, r.Com * 1e3, ":", color="0.4", lw=1.0, label="command")
    a0.set_ylabel("jack position XJ [mm]")
    a1.set_ylabel("load pressure P12 [bar]")
    a1.set_xlabel("time [s]")
    a0.set_title("paper's bench scenario, model HF, catalogue valve on MIL-PRF-5606H, coil on",
                 fontsize=10)
    for a in (a0, a1):
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc="best")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def main(out: str = "docs/img") -> None:
    d = Path(out)
    null_figure(d / "temperature_null.png")
    step_figure(d / "temperature_step.png")


if __name__ == "__main__":
    main(*sys.argv[1:])
