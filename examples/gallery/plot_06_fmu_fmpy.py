"""
An FMU of the bench, simulated in FMPy
======================================

:func:`servovalve.fmi.export_fmu` writes an FMI 2.0 co-simulation FMU of the bench (or of the
valve alone); any FMI importer runs it. Here FMPy, a real importer, simulates the C5q bench FMU
with the paper's command, load and supply profiles as its inputs, and its jack position is
compared with :func:`servovalve.bench.simulate`. The FMU needs the ``fmi`` extra (pythonfmu to
build it, FMPy to run it); without them this example says so and stops. See docs/fmi.md.
"""

import importlib.util
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

HAVE_FMI = all(importlib.util.find_spec(m) for m in ("fmpy", "pythonfmu"))
if not HAVE_FMI:
    print("skipped: this example needs FMPy and pythonfmu (pip install 'servovalve[fmi]')")

# %%
# The inputs are the scenario's profiles sampled every communication step H. An FMU holds the
# inputs set at t over the step [t, t + H], while the bench takes a step's inputs at its end,
# so the row at t carries the profiles' values at t + H (docs/fmi.md, "Steps and input timing").

if HAVE_FMI:
    import fmpy

    from servovalve.bench import default_scenario, simulate
    from servovalve.fmi import export_fmu

    sc = default_scenario()
    H = 1e-3  # communication step [s]
    t = np.arange(0.0, sc.numerics.t_end + H / 2, H)
    rows = [(tk, sc.com(tk + H), sc.fr(tk + H), sc.psr(tk + H)) for tk in t]
    names = [("time", float), ("com", float), ("fr", float), ("psr", float)]
    inputs = np.array(rows, dtype=names)
    with tempfile.TemporaryDirectory() as tmp:
        path = export_fmu(Path(tmp) / "c5q_bench.fmu", model="C5q", scenario=sc)
        fmu = fmpy.simulate_fmu(str(path), stop_time=sc.numerics.t_end, step_size=H,
                                output_interval=H, input=inputs, output=["xj"])
    ref = simulate("C5q", sc)
    xj_ref = np.interp(fmu["time"], ref.t, ref.XJ)
    print(f"FMU: {len(fmu)} samples to t = {fmu['time'][-1]:.3f} s")
    print(f"largest difference in XJ from simulate: {np.abs(fmu['xj'] - xj_ref).max() * 1e3:.3f}"
          " mm (inputs held over each 1-ms step)")

# %%
# The jack position from the FMU in FMPy and from the library.

if HAVE_FMI:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(ref.t, ref.XJ * 1e3, "k", lw=2, label="servovalve.bench.simulate")
    ax.plot(fmu["time"], fmu["xj"] * 1e3, "--", label="FMU in FMPy")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("XJ [mm]")
    ax.legend()
    fig.tight_layout()
