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

For an imposed P12 the flows are found as follows (each point by itself, compiled loops):

* HF and SQ (four edges): with P2 = P1 − P12 the flow out of port 1 must return into port 2,
  Q_S1 − Q_1R + Q_S2 − Q_2R = 0. Every term falls as P1 rises, so this has one root, found by a
  bracketed Illinois (regula-falsi) iteration to 1e-12 of the flows it balances; then
  QJ = Q_S1 − Q_1R − CLk·P12.
* linear, A, C1–C5: P12 = clip(α − r·QJ, ±Psat) (docs/theory.md §3.4), so
  QJ = (α − P12)/r where |P12| < Psat; at or beyond the saturation the flow is not determined by
  P12 and is returned as NaN (flagged).
* C5q: its flow law QJ = (P*·xS − K·P12)/g directly.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import njit
from ..formulations.sq import openings, orifice_phi
from ..params import EHSV, ParameterError
from ..valves.c5q import c5q_flow
from ..valves.hf import port_flows
from ..valves.registry import FLOW, HF, PRESSURE, Valve, ValveModel
from ..valves.simplified import pressure_affine

__all__ = ["spool_response", "flow_at_p12", "blocked_p12", "blocked_leakage", "has_edges"]

OK, CAVITATED, NOT_CONVERGED, SATURATED = 0, 1, 2, 3

_ROOT_RTOL = 1e-12  # port balance: residual relative to the flows it balances [-]
_ROOT_MAXIT = 200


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
# Valve at an imposed load pressure
# --------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _edges(kind, xs, p1, p2, ps, pr, a):
    """Edge flows (S1, 1R, S2, 2R) [m^3/s] of HF (kind 0, a = hf_args) or SQ (kind 1,
    a = (k, xss, dp0))."""
    if kind == 0:
        return port_flows(xs, p1, p2, ps, pr, a)
    # SQ's edge law, from its formulation module
    k, xss, dp0 = a[0], a[1], a[2]
    hp, hm = openings(xs, xss)
    sd = math.sqrt(dp0)
    return (k * hp * orifice_phi(ps - p1, dp0, sd), k * hm * orifice_phi(p1 - pr, dp0, sd),
            k * hm * orifice_phi(ps - p2, dp0, sd), k * hp * orifice_phi(p2 - pr, dp0, sd))


@njit(cache=True)
def _edge_flow_kernel(kind, xs, p12, ps, pr, a, clk, p_cav, qj, p1o, flag):  # pragma: no cover
    for j in range(xs.size):
        x, d = xs[j], p12[j]
        span = abs(ps - pr) + abs(d) + 1.0
        lo = min(pr, pr + d) - span
        hi = max(ps, ps + d) + span
        # f(p1) = port 1 net inflow + port 2 net inflow, strictly decreasing in p1
        a1, b1, c1, e1 = _edges(kind, x, lo, lo - d, ps, pr, a)
        flo = a1 - b1 + c1 - e1
        a1, b1, c1, e1 = _edges(kind, x, hi, hi - d, ps, pr, a)
        fhi = a1 - b1 + c1 - e1
        it = 0
        while flo < 0.0 and it < 60:
            lo -= span
            span *= 2.0
            a1, b1, c1, e1 = _edges(kind, x, lo, lo - d, ps, pr, a)
            flo = a1 - b1 + c1 - e1
            it += 1
        it = 0
        while fhi > 0.0 and it < 60:
            hi += span
            span *= 2.0
            a1, b1, c1, e1 = _edges(kind, x, hi, hi - d, ps, pr, a)
            fhi = a1 - b1 + c1 - e1
            it += 1
        ok = False
        side = 0
        p = 0.5 * (lo + hi)
        for _ in range(_ROOT_MAXIT):
            if flo == fhi:
                p = 0.5 * (lo + hi)
            else:
                p = hi - fhi * (hi - lo) / (fhi - flo)
                if not (lo < p < hi):
                    p = 0.5 * (lo + hi)
            a1, b1, c1, e1 = _edges(kind, x, p, p - d, ps, pr, a)
            f = a1 - b1 + c1 - e1
            scale = abs(a1) + abs(b1) + abs(c1) + abs(e1) + 1e-300
            if abs(f) <= _ROOT_RTOL * scale or hi - lo <= 4e-16 * (abs(ps) + abs(pr) + abs(p)):
                ok = True
                break
            if f > 0.0:
                lo, flo = p, f
                if side == 1:
                    fhi *= 0.5  # Illinois: keep the stale end from stalling the secant
                side = 1
            else:
                hi, fhi = p, f
                if side == -1:
                    flo *= 0.5
                side = -1
        a1, b1, c1, e1 = _edges(kind, x, p, p - d, ps, pr, a)
        qj[j] = a1 - b1 - clk * d
        p1o[j] = p
        if not ok or not math.isfinite(qj[j]):
            flag[j] = 2
        elif p <= p_cav or p - d <= p_cav:
            flag[j] = 1
        else:
            flag[j] = 0


@njit(cache=True)
def _pressure_flow_kernel(code, xs, p12, psr, gp, gq, xss, clk, pvap, qj, flag):  # pragma: no cover
    for j in range(xs.size):
        al, r, psat = pressure_affine(code, xs[j], psr[j], gp, gq, xss, clk, pvap)
        if abs(p12[j]) < psat:
            qj[j] = (al - p12[j]) / r
            flag[j] = 0
        else:
            qj[j] = math.nan
            flag[j] = 3


@njit(cache=True)
def _c5q_flow_kernel(xs, p12, psr, gp, gq, xss, clk, pvap, qj):  # pragma: no cover
    for j in range(xs.size):
        qj[j] = c5q_flow(xs[j], p12[j], psr[j], gp, gq, xss, clk, pvap)


def has_edges(model: ValveModel) -> bool:
    """True for the models with four metering edges (a supply-to-return path): HF and SQ."""
    return model.formulation in (HF, "sq")


def _edge_args(model: ValveModel, valve: Valve) -> tuple[int, np.ndarray, float]:
    if model.formulation == HF:
        from ..valves.hf import hf_args

        return 0, np.array(hf_args(valve.geometry, valve.fluid)), float(valve.geometry.clk)
    from ..formulations.sq import DP0_REL

    g, sup = valve.gains, valve.supply
    k = g.gq * math.sqrt(2.0 / sup.psr_nom)
    return 1, np.array([k, g.xss, DP0_REL * sup.psr_nom]), float(g.clk)


def flow_at_p12(model: ValveModel, xs, p12, psr: float, valve: Valve):
    """Regulated flow QJ [m^3/s] at spool positions ``xs`` [m] with the load pressure P12 [Pa]
    imposed, at supply-minus-return ``psr`` [Pa] (broadcast arrays).

    Returns
    -------
    qj : ndarray
        Flow out of port 1 and back into port 2 [m^3/s].
    flag : ndarray of int8
        0 ok; 1 a port below the cavitation floor (HF, SQ; the value assumes liquid oil);
        2 not converged; 3 P12 at or beyond the model's saturation (flow undetermined, NaN).
    """
    xs, p12 = np.broadcast_arrays(np.asarray(xs, dtype=float), np.asarray(p12, dtype=float))
    shape = xs.shape
    xs1 = np.ascontiguousarray(xs).ravel()
    p1 = np.ascontiguousarray(p12).ravel()
    qj = np.empty(xs1.size)
    flag = np.zeros(xs1.size, dtype=np.int8)
    pr = float(valve.supply.pr)
    if has_edges(model):
        kind, a, clk = _edge_args(model, valve)
        p1o = np.empty(xs1.size)
        _edge_flow_kernel(kind, xs1, p1, pr + float(psr), pr, a, clk,
                          float(valve.fluid.p_cav), qj, p1o, flag)
    elif model.formulation == PRESSURE:
        _pressure_flow_kernel(model.code, xs1, p1, np.full(xs1.size, float(psr)),
                              *valve.gains.kernel_args(), qj, flag)
    elif model.formulation == FLOW:
        _c5q_flow_kernel(xs1, p1, np.full(xs1.size, float(psr)), *valve.gains.kernel_args(), qj)
    else:  # pragma: no cover - a formulation added to the registry without a rig law
        raise ParameterError(f"the rig has no flow law for model {model.name} "
                             f"(formulation {model.formulation!r})")
    return qj.reshape(shape), flag.reshape(shape)


def blocked_p12(model: ValveModel, xs, psr: float, valve: Valve):
    """P12 [Pa] with the control ports blocked (QJ = 0), from the model's static solver."""
    xs = np.asarray(xs, dtype=float)
    p12, flag = model.steady_p12(xs, np.zeros(xs.shape), np.full(xs.shape, float(psr)), valve)
    return np.asarray(p12, dtype=float), np.asarray(flag, dtype=np.int8)


@njit(cache=True)
def _leak_kernel(kind, xs, p1, p2, ps, pr, a, qs):  # pragma: no cover - compiled
    for j in range(xs.size):
        q_s1, q_1r, q_s2, q_2r = _edges(kind, xs[j], p1[j], p2[j], ps, pr, a)
        qs[j] = q_s1 + q_s2


def blocked_leakage(model: ValveModel, xs, psr: float, valve: Valve):
    """Internal (supply-to-return) leakage [m^3/s] with the control ports blocked.

    The port pressures come from the model's static solution at QJ = 0; the leakage is the
    supply flow Q_S1 + Q_S2 (equal to the return flow Q_1R + Q_2R at blocked ports).

    Returns
    -------
    q_leak, p12 : ndarray
        Leakage [m^3/s] and P12 [Pa].
    flag : ndarray of int8
        As :func:`flow_at_p12`.
    """
    if not has_edges(model):
        raise ParameterError(
            f"model {model.name} has no supply-to-return path: its leak CLk·P12 runs between "
            "the control ports and vanishes at null, so it has no internal-leakage curve; "
            "the models with four metering edges (HF, SQ) have one")
    xs = np.ascontiguousarray(xs, dtype=float).ravel()
    pr = float(valve.supply.pr)
    ps = pr + float(psr)
    if model.formulation == HF:
        from ..valves.hf import hf_args, static_map

        p1, p2, flag = static_map(xs, 0.0, ps, pr, hf_args(valve.geometry, valve.fluid))
    else:
        from ..formulations.sq import static_ports

        p1, p2 = static_ports(xs, 0.0, float(psr), valve)
        flag = np.zeros(xs.size, dtype=np.int8)
    kind, a, _ = _edge_args(model, valve)
    qs = np.empty(xs.size)
    _leak_kernel(kind, xs, np.ascontiguousarray(p1, dtype=float),
                 np.ascontiguousarray(p2, dtype=float), ps, pr, a, qs)
    return qs, np.asarray(p1 - p2, dtype=float), np.asarray(flag, dtype=np.int8)
