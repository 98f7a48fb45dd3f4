"""
The paper's comparison: every model against HF
==============================================

The bench of *"A new servovalve simplified fluid dynamic model sensitive to system hydraulic
capacities"* (its Figs. 8–13): a position command, a 4000 N load step and a supply dip, run with
a few valve models on the same valve and compared with the high-fidelity (HF) four-edge valve.
:func:`servovalve.compare.compare` runs them and tabulates the RMS errors against HF; the
figure overlays the jack position and the load pressure.
"""

import matplotlib.pyplot as plt

from servovalve.compare import compare

cmp = compare(models=["C5", "C5q", "SQ"], reference="HF")
table = cmp.table()
print("model    RMS XJ [mm]  RMS DXJ [m/s]  RMS P12 [MPa]  status")
for _, row in table.iterrows():
    print(f"{row['model']:<8} {row['rms_XJ'] * 1e3:11.3f}  {row['rms_DXJ']:13.4f}  "
          f"{row['rms_P12'] / 1e6:13.3f}  {row['status']}")

# %%
# The jack position XJ and the load pressure P12 of each model; HF in black.

fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
for name, res in cmp.results.items():
    style = {"color": "k", "lw": 2.0} if name == "HF" else {"lw": 1.0}
    ax1.plot(res.t, res.XJ * 1e3, label=name, **style)
    ax2.plot(res.t, res.P12 / 1e6, **style)
ax1.set_ylabel("XJ [mm]")
ax2.set_ylabel("P12 [MPa]")
ax2.set_xlabel("t [s]")
ax1.legend()
fig.tight_layout()
