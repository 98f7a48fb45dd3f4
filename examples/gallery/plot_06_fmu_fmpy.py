"""
An FMU of the bench, simulated in FMPy
======================================

:func:`servovalve.fmi.export_fmu` writes an FMI 2.0 co-simulation FMU of the bench (or of the
valve alone); any FMI importer runs it. Here FMPy, a real importer, simulates the C5q bench FMU
of the paper's scenario and its jack position is compared with :func:`servovalve.bench.simulate`.
The FMU needs the ``fmi`` extra (pythonfmu to build it, FMPy to run it); without FMPy this
example says so and stops. See docs/fmi.md.
"""

import importlib.util
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

if importlib.util.find_spec("fmpy") is None or importlib.util.find_spec("pythonfmu") is None:
    print("skipped: this example needs FMPy and pythonfmu (pip install 'servovalve[fmi]')")
else:
    import fmpy

    from servovalve.bench import simulate
    from servovalve.fmi import export_fmu

    with tempfile.TemporaryDirectory() as tmp:
        path = export_fmu(Path(tmp) / "c5q_bench.fmu", model="C5q")
        fmu = fmpy.simulate_fmu(str(path), stop_time=1.0, output_interval=1e-3,
                                output=["xj"])
    ref = simulate("C5q")
    print(f"FMU: {len(fmu)} samples to t = {fmu['time'][-1]:.3f} s")

    # %%
    # The jack position from the FMU (FMPy) and from the library.
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(ref.t, ref.XJ * 1e3, "k", lw=2, label="servovalve.bench.simulate")
    ax.plot(fmu["time"], fmu["xj"] * 1e3, "--", label="FMU in FMPy")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("XJ [mm]")
    ax.legend()
    fig.tight_layout()
