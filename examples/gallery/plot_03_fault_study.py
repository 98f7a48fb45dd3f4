"""
A fault study: leakage in many runs at once
===========================================

Fault modes are physical parameters (:data:`servovalve.faults.FAULTS`):
:func:`servovalve.faults.apply_faults` sets a fault's severity on a scenario, and
:func:`servovalve.batch.simulate_batch` runs many scenarios in one compiled call, computing the
features (tracking-error RMS, peak load pressure, ...) at every step. Here the port-to-port
leakage of a C5q valve grows from none to severe: the position loop hides it in the tracking
error, and the controller's current (``i_rms``) rises to make up for the leaked flow.
"""

import matplotlib.pyplot as plt
import numpy as np

from servovalve.batch import simulate_batch
from servovalve.bench import default_scenario
from servovalve.faults import apply_faults

sc = default_scenario()
leaks = np.linspace(0.0, 3e-12, 7)                      # [m^3/(s Pa)]
runs = [("C5q", apply_faults(sc, {"leakage": v}, model="C5q")) for v in leaks]
batch = simulate_batch(runs)
print(batch.features.to_string())

# %%
# Each feature against the leakage, relative to the healthy run.

feats = batch.features.select_dtypes("number")
fig, ax = plt.subplots(figsize=(7, 4))
for col in feats.columns[:6]:
    base = feats[col].iloc[0]
    if np.isfinite(base) and base != 0:
        ax.plot(leaks * 1e12, feats[col] / base, marker="o", label=col)
ax.set_xlabel("leakage coefficient [1e-12 m^3/(s Pa)]")
ax.set_ylabel("feature / healthy value")
ax.legend(fontsize=8)
fig.tight_layout()
