r"""The rig's engine: the EHSV driven by a current waveform, the valve's law at the port conditions.

A test stand drives the servovalve's coil with a current i(t) and measures at fixed port
conditions. The rig does the same in two steps:

1. **EHSV.** :func:`spool_response` runs the EHSV chain (torque motor, first stage, spool with
   its end stops, hysteresis and threshold of the EHSV table) over the current samples with the
   same compiled step as the bench (:func:`servovalve.bench.ehsv.spool_response`). Each
   current sample is held over one step (zero-order hold); the test waveforms sample the
   current at the middle of each step, which puts the fundamental of the held staircase in
   phase with the sine (its amplitude is sinc(ω·dt/2) of the sine's, which the frequency
   response divides out).
2. **Valve.** The valve's static law is evaluated at the spool positions and at the port
   conditions of the test: a load pressure P12 imposed (no load: P12 = 0; load curves: the
   swept P12) → :func:`flow_at_p12`; control ports blocked (QJ = 0) → P12 from the model's own
   static solver (:meth:`~servovalve.valves.registry.ValveModel.steady_p12`) and, for the models
   with four metering edges, the supply-to-return flow → :func:`blocked_leakage`.

Step 2 is static: the valve's ports see the test's fixed pressures, so the oil volumes between
valve and stand (the bench's capacities) play no part, as on a stand whose ports are connected
by a short line (no load) or plugged at the valve (blocked).

For an imposed P12 the flows come from the formulation's ``flow_at_p12`` hook (each point by
itself, compiled loops):

* HF and SQ (four edges, :func:`~servovalve.formulations.ports.flow_at_p12`): with
  P2 = P1 − P12 the flow out of port 1 must return into port 2, Q_S1 − Q_1R + Q_S2 − Q_2R = 0.
  Every term falls as P1 rises, so this has one root, found by a bracketed Illinois
  (regula-falsi) iteration to 1e-12 of the flows it balances; then QJ = Q_S1 − Q_1R − CLk·P12.
* linear, A, C1–C5: P12 = clip(α − r·QJ, ±Psat) (docs/theory.md §3.4), so
  QJ = (α − P12)/r where |P12| < Psat; at or beyond the saturation the flow is not determined by
  P12 and is returned as NaN (flagged).
* C5q: its flow law QJ = (P*·xS − K·P12)/g directly.
"""

from __future__ import annotations

import numpy as np

from ..params import EHSV, ParameterError
from ..valves.registry import Valve, ValveModel

__all__ = ["spool_response", "flow_at_p12", "blocked_p12", "blocked_leakage"]

OK, CAVITATED, NOT_CONVERGED, SATURATED = 0, 1, 2, 3


# --------------------------------------------------------------------------------------------
# EHSV
# --------------------------------------------------------------------------------------------


def spool_response(ehsv: EHSV, current, dt: float, state0=None):
    """Spool positions [m] for current samples [A], each held over one step ``dt`` [s].

    The bench's own compiled EHSV step (:func:`servovalve.bench.ehsv.spool_response`: the
    chain of order 2 or 3, its end stops, the threshold and hysteresis of the EHSV table), so
    that the rig measures the valve the bench simulates. ``state0`` None: at rest for the first
    sample.

    Returns
    -------
    xs : ndarray
        Spool position at the end of each step [m].
    state : ndarray
        The EHSV state after the last step (pass it as ``state0`` to continue).
    """
    from ..bench.ehsv import spool_response as _bench_spool_response

    xs, state = _bench_spool_response(ehsv, current, float(dt), state0)
    return np.asarray(xs, dtype=float), state


# --------------------------------------------------------------------------------------------
# Valve at an imposed load pressure (the formulation's hooks)
# --------------------------------------------------------------------------------------------


def flow_at_p12(model: ValveModel, xs, p12, psr: float, valve: Valve):
    """Regulated flow QJ [m^3/s] at spool positions ``xs`` [m] with the load pressure P12 [Pa]
    imposed, at supply-minus-return ``psr`` [Pa] (broadcast arrays); the formulation's
    ``flow_at_p12`` hook.

    Returns
    -------
    qj : ndarray
        Flow out of port 1 and back into port 2 [m^3/s].
    flag : ndarray of int8
        0 ok; 1 a port below the cavitation floor (the value assumes liquid oil);
        2 not converged; 3 P12 at or beyond the model's saturation (flow undetermined, NaN).
    """
    xs, p12 = np.broadcast_arrays(np.asarray(xs, dtype=float), np.asarray(p12, dtype=float))
    shape = xs.shape
    # owned copies: a broadcast view handed to a compiled hook warns (its writeable flag)
    xs1 = np.array(xs, dtype=float).ravel()
    p1 = np.array(p12, dtype=float).ravel()
    qj, flag = model.strategy.hooks.flow_at_p12(model, valve, xs1, p1, float(psr))
    return (np.asarray(qj, dtype=float).reshape(shape),
            np.asarray(flag, dtype=np.int8).reshape(shape))


def blocked_p12(model: ValveModel, xs, psr: float, valve: Valve):
    """P12 [Pa] with the control ports blocked (QJ = 0), from the model's static solver."""
    xs = np.asarray(xs, dtype=float)
    p12, flag = model.steady_p12(xs, np.zeros(xs.shape), np.full(xs.shape, float(psr)), valve)
    return np.asarray(p12, dtype=float), np.asarray(flag, dtype=np.int8)


def blocked_leakage(model: ValveModel, xs, psr: float, valve: Valve):
    """Internal (supply-to-return) leakage [m^3/s] with the control ports blocked.

    The port pressures come from the model's static solution at QJ = 0; the leakage is the
    supply flow Q_S1 + Q_S2 (equal to the return flow Q_1R + Q_2R at blocked ports); the
    formulation's ``blocked_leakage`` hook, refused by the formulations without that path.

    Returns
    -------
    q_leak, p12 : ndarray
        Leakage [m^3/s] and P12 [Pa].
    flag : ndarray of int8
        As :func:`flow_at_p12`.
    """
    why = model.refusal("leakage")
    if why:
        raise ParameterError(why)
    xs = np.ascontiguousarray(xs, dtype=float).ravel()
    return model.strategy.hooks.blocked_leakage(model, valve, xs, float(psr))
