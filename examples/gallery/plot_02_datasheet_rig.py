"""
Your valve from its data sheet, on the test stand
=================================================

A valve is built from what its data sheet states (rated flow at 70 bar, null leakage, the −90°
frequency, rated current): :meth:`servovalve.valves.Valve.from_datasheet` derives the port
width, radial clearance, gains and EHSV frequencies. :func:`servovalve.rig.run_rig` then puts
it on the virtual test stand (SAE ARP490, ISO 10770) with the SQ model and measures what the
sheet stated — the round trip a user checks first. The same in three commands:
``servovalve params --datasheet my_valve.toml``, ``servovalve rig --datasheet my_valve.toml``,
``servovalve compare --datasheet my_valve.toml``.
"""

from servovalve.rig import run_rig
from servovalve.valves import Valve

valve = Valve.from_datasheet(rated_current="15 mA", rated_flow="19 L/min",
                             null_leakage="0.45 L/min", f_90deg="160 Hz")
print(f"port width {valve.geometry.w * 1e3:.2f} mm, radial clearance "
      f"{valve.geometry.c_r * 1e6:.2f} um, flow gain {valve.gains.gq:.3f} m^2/s")

rig = run_rig("SQ", valve=valve, tests="no_load,frequency")
table = rig.to_frame().set_index("quantity")["value"]
print("quantity            sheet    stand")
print(f"rated flow [L/min]  {19.0:6.2f}   {table['rated_flow'] * 6e4:6.2f}")
print(f"f_90deg [Hz]        {160.0:6.1f}   {table['f_90deg']:6.1f}")
print(f"f_3db [Hz]               -   {table['f_3db']:6.1f}")
print(f"linearity [%]            -   {table['linearity']:6.2f}")

# %%
# The stand's data-sheet figures: the no-load flow curve ...

fig = rig.plot("no_load")

# %%
# ... and the frequency response of the spool and of the no-load flow.

fig = rig.plot("frequency")
