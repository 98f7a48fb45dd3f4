"""
Online health estimation: tracking a growing leakage
====================================================

A C5q actuator runs a duty cycle (a slow position sine against a load that changes sign) while
its port-to-port leakage grows. A monitor samples the jack position and the load pressure at
1 kHz with noise and runs progpy's unscented Kalman filter on
:func:`servovalve.progpy_adapter.progpy_model`, with the leakage and its drift rate as
augmented states. The plant is the same bench at a ten times finer step. This is a short run
of ``examples/health_monitoring.py`` (docs/health.md), which also predicts the time to a limit;
it needs the ``progpy`` extra.
"""

import warnings

import matplotlib.pyplot as plt
import numpy as np

from servovalve.bench import default_scenario
from servovalve.progpy_adapter import progpy_model, progpy_ukf

DURATION, MONITOR_DT, TRUTH_DT = 1.0, 1e-3, 1e-4
LEAK0, LEAK1 = 0.5e-12, 2.5e-12        # leakage at start and end [m^3/(s Pa)]
SENSORS = {"xj": 5e-6, "p12": 5e4}     # noise sd: 5 um, 0.05 MPa


def duty_cycle(t):
    return {"com": 0.01 * np.sin(2 * np.pi * 0.3 * t),
            "fr": 3000.0 * np.tanh(4.0 * np.sin(2 * np.pi * 0.5 * t)), "psr": 20e6}


def truth(t):
    return LEAK0 + (LEAK1 - LEAK0) * t / DURATION


sc = default_scenario()
plant = progpy_model("C5q", sc.updated(numerics={"dt": TRUTH_DT}), track="leak_coeff")
monitor = progpy_model("C5q", sc.updated(numerics={"dt": MONITOR_DT}), track="leak_coeff",
                       drift=True, drift_time=DURATION, outputs=list(SENSORS),
                       sensor_noise=SENSORS)
u = plant.InputContainer(duty_cycle(0.0))
x = plant.initialize(u)
x["leak_coeff"] = LEAK0
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    ukf = progpy_ukf(monitor, monitor.initialize(u))
il = monitor.states.index("leak_coeff")
rng = np.random.default_rng(0)
n = int(round(DURATION / MONITOR_DT))
t_k, est, sd = np.empty(n), np.empty(n), np.empty(n)
for k in range(n):
    t = (k + 1) * MONITOR_DT
    u = plant.InputContainer(duty_cycle(t))
    x = plant.next_state(x, u, MONITOR_DT)
    x["leak_coeff"] = truth(t)
    z = plant.output(x)
    ukf.estimate(t, u, {o: z[o] + s * rng.standard_normal() for o, s in SENSORS.items()})
    t_k[k], est[k], sd[k] = t, ukf.filter.x[il], np.sqrt(ukf.filter.P[il, il])

err = np.abs(est - truth(t_k)) / truth(t_k)
print(f"relative error over the last half: median {np.median(err[n // 2:]):.1%}")

# %%
# The estimate with its 2-sigma band against the true leakage.

plt.rcdefaults()  # progpy's import changes matplotlib's style
fig, ax = plt.subplots(figsize=(7, 4))
ax.plot(t_k, truth(t_k) * 1e12, "k", label="true")
ax.plot(t_k, est * 1e12, label="UKF estimate")
ax.fill_between(t_k, (est - 2 * sd) * 1e12, (est + 2 * sd) * 1e12, alpha=0.3, label="±2 sd")
ax.set_xlabel("t [s]")
ax.set_ylabel("leakage coefficient [1e-12 m^3/(s Pa)]")
ax.set_ylim(0.0, 1.5 * LEAK1 * 1e12)
ax.legend()
fig.tight_layout()
