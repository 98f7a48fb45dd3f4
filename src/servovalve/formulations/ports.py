r"""Two chambers with port pressures on the bench: the implicit update shared by HF and SQ.

Every model with port pressures has the same chamber continuity (docs/theory.md §5.8, §5.9),

.. math::

    \frac{V_1}{\beta}\dot P_1 - \dot V_{v1} = Q_1(x_S, P_1) - A_1 v - C_{Lk} P_{12},\qquad
    \frac{V_2}{\beta}\dot P_2 - \dot V_{v2} = Q_2(x_S, P_2) + A_2 v + C_{Lk} P_{12},

with Q_1 = Q_S1 − Q_1R, Q_2 = Q_S2 − Q_2R the valve's net flows into the ports, and differs only
in the valve's flow law. This module takes each port's net valve flow and its conductance at the
iterate and does the rest: the backward-Euler step of the two ports linearised about the
iterate (one 2×2 solve, the new jack speed v' kept symbolic, so the piston force
A1·P1' − A2·P2' is affine in v'), the cavitation floor P_cav, and the update once v' is known.

**Cavitation** (``cavitation`` = 1) is a complementarity condition per chamber: either the oil is
liquid (void volume Vv = 0, P ≥ P_cav) or the chamber holds a void (Vv > 0) at P = P_cav.

* ``cav_void`` = 1 (default), **mass-conserving void**: the void volumes are the formulation slots
  z2, z3. While Vv > 0 the pressure stays at P_cav and dVv/dt = −(net oil inflow); when the inflow
  has refilled the void, the pressure equation resumes, with the void of the start of the step
  absorbed first. In a step, the backward-Euler balance of each chamber,
  V/β·(P' − P) − (Vv' − Vv) = Δt·(net inflow at P'), holds exactly; the chamber is liquid
  (Vv' = 0) or cavitated (P' = P_cav, Vv' ≥ 0), whichever makes the pair consistent. The pair of
  chambers is a linear complementarity problem with an M-matrix (positive diagonal, non-positive
  coupling through the cross-port leak), solved exactly: the free (liquid) solution first; a
  chamber that falls below P_cav is held there and the other re-solved; if both fall below, the
  held pair is kept unless one of its voids comes out negative, in which case that chamber is
  liquid (Chandrasekaran's pivoting, which terminates in one step for two chambers).
* ``cav_void`` = 0, **clip**: a port whose update would go below P_cav is held there with no void
  recorded: the oil the chamber would have needed is created (not mass-conserving; kept to
  compare with tools that clip a port at the vapour pressure).

Chamber volumes are taken at the start of the step.
"""

from __future__ import annotations

import math

from numba import literally

from .._jit import njit
from ..bench.layout import prm
from . import dispatch as _D


@njit(cache=True, inline="always")
def volumes(c, xj):
    """Chamber volumes V1, V2 [m^3] at jack position ``xj`` (at mid-stroke if not variable)."""
    x = xj * prm(c, "varcap")
    return prm(c, "v0") + prm(c, "a1") * x, prm(c, "v0") - prm(c, "a2") * x


@njit(cache=True, inline="always")
def _modes(pc, x1, x2, d10, d20, d1v, d2v, j11, j22, c12, c21, r1, r2, k1a1, k2a2, v, void):
    """Held ports at speed ``v``: (hold1, hold2) from the free solution (see module docstring)."""
    p1 = x1 + d10 + d1v * v
    p2 = x2 + d20 + d2v * v
    h1 = p1 < pc
    h2 = p2 < pc
    if void and h1 and h2:
        # both below the floor: keep the pair held unless one of its voids would be negative
        w1 = j11 * (pc - x1) - c12 * (pc - x2) - (r1 - k1a1 * v)
        w2 = j22 * (pc - x2) - c21 * (pc - x1) - (r2 + k2a2 * v)
        if w1 < 0.0:
            h1 = False
        elif w2 < 0.0:
            h2 = False
    return h1, h2


@njit(cache=True, inline="always")
def linearize(c, clk, f1, n1, s1, f2, n2, s2, xj, z, zi, v_est):
    """Piston force (a − b·v')/d [N] with the ports linearised about the iterate ``zi``.

    Parameters
    ----------
    clk : float
        Cross-port leakage coefficient [m^3/(s Pa)].
    f1, f2 : float
        Net valve flows into ports 1 and 2 at the iterate, Q_S1 − Q_1R and Q_S2 − Q_2R [m^3/s].
    n1, s1, n2, s2 : float
        Their conductances −dQ/dP [m^3/(s Pa)] as fractions n/s with s > 0 (HF: s = 1): each
        port's equation is solved multiplied by its s, which gives the same update and lets a
        flow law with a common denominator (SQ) do without a division per edge.
    xj : float
        Jack position at the start of the step [m].
    z, zi : tuple
        Slots at the start of the step and at the iterate (P1, P2 [Pa], Vv1, Vv2 [m^3]).
    v_est : float
        Speed estimate [m/s] that decides which ports are held at the floor in the force.
    """
    a1, a2 = prm(c, "a1"), prm(c, "a2")
    v1, v2 = volumes(c, xj)
    kb = prm(c, "dt") * prm(c, "beta")
    # k = dt beta / V of both chambers with one division (the divider is the step's bottleneck)
    iv = kb / (v1 * v2)
    k1 = v2 * iv
    k2 = v1 * iv
    return linearize_k(c, clk, f1, n1, s1, f2, n2, s2, k1, k2, a1, a2, z, zi, v_est)


@njit(cache=True, inline="always")
def linearize_k(c, clk, f1, n1, s1, f2, n2, s2, k1, k2, a1, a2, z, zi, v_est):
    """:func:`linearize` with each port's stiffness ``k1``, ``k2`` = dt/C [Pa s/m^3] (C its
    capacity [m^3/Pa]) and the flows ``a1``·v', ``a2``·v' [m^3/s] the jack's speed draws from
    port 1 and gives to port 2 (the piston areas for ports that are the chambers; a line's
    transfer coefficients otherwise, :mod:`.line`). The force it returns is a1·P1' − a2·P2'."""
    idt = 1.0 / prm(c, "dt")  # loop-invariant
    x1, x2 = zi[0], zi[1]
    ql = clk * (x1 - x2)
    # Newton on r(P) = P - P_old - k (f(P) + g v') + (beta/V) Vv_old: J d = -r, v' symbolic;
    # row i multiplied by s_i (exact for s = 1)
    # (grouped so that the valve's terms, which wait for the spool position, enter last)
    j11 = s1 * (1.0 + k1 * clk) + k1 * n1
    j22 = s2 * (1.0 + k2 * clk) + k2 * n2
    c12 = k1 * clk * s1
    c21 = k2 * clk * s2
    k1a1 = k1 * a1 * s1
    k2a2 = k2 * a2 * s2
    # the void of the start of the step is refilled first (its slots stay 0 in clip mode)
    r1 = s1 * (z[0] - x1 - k1 * (ql + z[2] * idt)) + (s1 * k1) * f1  # -r1 at v' = 0
    r2 = s2 * (z[1] - x2 + k2 * (ql - z[3] * idt)) + (s2 * k2) * f2
    det = j11 * j22 - c12 * c21
    inv = 1.0 / det
    # d = d0 + dv v': the piston flow enters as -k1 A1 v' (port 1) and +k2 A2 v' (port 2);
    # n.. = det·d.. (Cramer's numerators)
    n10 = j22 * r1 + c12 * r2
    n20 = c21 * r1 + j11 * r2
    n1v = c12 * k2a2 - j22 * k1a1
    n2v = j11 * k2a2 - c21 * k1a1
    d10 = n10 * inv
    d20 = n20 * inv
    d1v = n1v * inv
    d2v = n2v * inv
    # the liquid force over the determinant, (fa - fb v')/det: the jack update then divides
    # once, and 1/det (for the ports' update) is computed beside it, off the dependency chain
    fa = (a1 * x1 - a2 * x2) * det + (a1 * n10 - a2 * n20)
    fb = a2 * n2v - a1 * n1v
    fd = det
    # the free (liquid) update, kept for the void model's pivoting in :func:`update`
    d10f, d20f, d1vf, d2vf = d10, d20, d1v, d2v
    if prm(c, "cavitation") != 0.0:
        pc = prm(c, "p_cav")
        if prm(c, "cav_void") != 0.0:
            pin1, pin2 = _modes(pc, x1, x2, d10, d20, d1v, d2v, j11, j22, c12, c21, r1, r2,
                                k1a1, k2a2, v_est, True)
        else:
            pin1 = x1 <= pc and x1 + d10 + d1v * v_est < pc
            pin2 = x2 <= pc and x2 + d20 + d2v * v_est < pc
        if pin1 or pin2:
            if pin1 and pin2:
                d10, d20, d1v, d2v = pc - x1, pc - x2, 0.0, 0.0
            elif pin2:
                d20, d2v = pc - x2, 0.0
                d10, d1v = (r1 + c12 * d20) / j11, -k1a1 / j11
            else:
                d10, d1v = pc - x1, 0.0
                d20, d2v = (r2 + c21 * d10) / j22, k2a2 / j22
            # a held port: the force as (fa - fb v')/1 (this update has divided already)
            fa = a1 * (x1 + d10) - a2 * (x2 + d20)
            fb = a2 * d2v - a1 * d1v
            fd = 1.0
    inf = 1e300 * 1e300
    return fa, fb, fd, -inf, inf, (x1, x2, d10, d20, d1v, d2v, j11, j22, c12, c21, r1, r2, k1, k2,
                                  clk, d10f, d20f, d1vf, d2vf, k1a1, k2a2, s1, s2)


@njit(cache=True, inline="always")
def update(c, aux, v):
    """New port pressures [Pa] and void volumes [m^3] for speed ``v`` (module docstring)."""
    (x1, x2, d10, d20, d1v, d2v, j11, j22, c12, c21, r1, r2, k1, k2, clk,
     d10f, d20f, d1vf, d2vf, k1a1, k2a2, s1, s2) = aux
    p1 = x1 + d10 + d1v * v
    p2 = x2 + d20 + d2v * v
    vv1 = 0.0
    vv2 = 0.0
    if prm(c, "cavitation") != 0.0:
        pc = prm(c, "p_cav")
        if prm(c, "cav_void") != 0.0:
            # pivot from the free update (the force's held ports were chosen at the estimate)
            h1, h2 = _modes(pc, x1, x2, d10f, d20f, d1vf, d2vf, j11, j22, c12, c21, r1, r2, k1a1,
                            k2a2, v, True)
            p1 = x1 + d10f + d1vf * v
            p2 = x2 + d20f + d2vf * v
            if h1 and h2:
                p1 = pc
                p2 = pc
            elif h2:
                p2 = pc
                p1 = x1 + (r1 - k1a1 * v + c12 * (pc - x2)) / j11
            elif h1:
                p1 = pc
                p2 = x2 + (r2 + k2a2 * v + c21 * (pc - x1)) / j22
            # a held chamber's void is what its linearised balance leaves unfilled:
            # Vv' = -(V/beta) rho, rho the liquid residual at the held pressure (row scale s)
            dt = prm(c, "dt")
            if h1:
                vv1 = (j11 * (pc - x1) - c12 * (p2 - x2) - (r1 - k1a1 * v)) * dt / (k1 * s1)
                vv1 = vv1 if vv1 > 0.0 else 0.0  # rounding only: the pivoting makes it >= 0
            if h2:
                vv2 = (j22 * (pc - x2) - c21 * (p1 - x1) - (r2 + k2a2 * v)) * dt / (k2 * s2)
                vv2 = vv2 if vv2 > 0.0 else 0.0
        elif p1 < pc and p2 < pc:
            p1 = pc
            p2 = pc
        elif p2 < pc:
            p2 = pc
            p1 = x1 + (r1 - k1a1 * v + c12 * (pc - x2)) / j11
            p1 = p1 if p1 > pc else pc
        elif p1 < pc:
            p1 = pc
            p2 = x2 + (r2 + k2a2 * v + c21 * (pc - x1)) / j22
            p2 = p2 if p2 > pc else pc
    return p1, p2, vv1, vv2


@njit(cache=True, inline="always")
def finish(c, aux, v, xj, z):
    """Linearly implicit Euler: new slots, P12, P1, P2, QJ and residual 0 (no iteration)."""
    clk = aux[14]
    p1, p2, vv1, vv2 = update(c, aux, v)
    # the reported QJ is the port-1 balance of the linearised update (no extra edge evaluation):
    # V1/beta (P1' - P1) - (Vv1' - Vv1) = dt (QJ - A1 v' - CLk P12')
    # (multiplications by loop-invariant reciprocals: no division in the step)
    idt = 1.0 / prm(c, "dt")
    v1b = (prm(c, "v0") + prm(c, "a1") * (xj * prm(c, "varcap"))) * (1.0 / prm(c, "beta"))
    qj = ((p1 - z[0]) * v1b - (vv1 - z[2])) * idt + prm(c, "a1") * v + clk * (p1 - p2)
    return (p1, p2, vv1, vv2), p1 - p2, p1, p2, qj, 0.0


# --------------------------------------------------------------------------------------------
# Hooks shared by the formulations with port pressures (see servovalve.formulations)
# --------------------------------------------------------------------------------------------

LINEAR_OUTPUTS: tuple[str, ...] = ("p1", "p2")
PROGPY_SLOTS: tuple[tuple[str, str], ...] = (("p1", "z0"), ("p2", "z1"), ("void1", "z2"),
                                             ("void2", "z3"))
PROGPY_OUTPUTS: tuple[str, ...] = ("p12", "p1", "p2")
#: valve FMU connectors of a valve with four metering edges: port pressures in, flows out, and
#: the return pressure (its supply is pr + psr)
VALVE_FMU_INPUTS = (("p1", "Pa", "chamber-1 (port A) pressure (gauge)", None, None),
                    ("p2", "Pa", "chamber-2 (port B) pressure (gauge)", None, None),
                    "psr", ("pr", "Pa", "return pressure (gauge)", -1e5, 1e8))
VALVE_FMU_OUTPUTS = (("q1", "m^3/s", "flow from the valve into chamber 1", None, None),
                     ("q2", "m^3/s", "flow from the valve into chamber 2", None, None))


def port_force(jack, p1: float, p2: float, flag: int):
    """(A1·P1 − A2·P2 [N], P1, P2, flag) of a static port solution."""
    return jack.a1 * p1 - jack.a2 * p2, p1, p2, flag


def operating_p12(model, valve, jack, xs: float, psr: float, point) -> float:
    """P12 = P1 − P2 of the static port solution."""
    return point[1] - point[2]


def coefficients(d: dict[str, float]) -> tuple[float, float, float]:
    """(Kq, Kc, Kpsr) of the load flow QL = (Q1 − Q2)/2 − CLk·P12 with P1 = Pm + P12/2,
    P2 = Pm − P12/2, from the port partials ``d`` (keys dq1_dxs, dq1_dp1, dq1_dps, dq2_dxs,
    dq2_dp2, dq2_dps, clk)."""
    kq = 0.5 * (d["dq1_dxs"] - d["dq2_dxs"])
    kc = -0.25 * (d["dq1_dp1"] + d["dq2_dp2"]) + d["clk"]
    kpsr = 0.5 * (d["dq1_dps"] - d["dq2_dps"])
    return kq, kc, kpsr


def linear_rows(model, valve, scenario, op, vc, cv, a, b, c, d) -> None:
    """V1/β·dP1/dt = Q1 − A1·DXJ − CLk·P12, V2/β·dP2/dt = Q2 + A2·DXJ + CLk·P12 with the port
    partials of ``vc.ports``; outputs p12, qj (the valve's flow out of port 1), p1, p2."""
    j, fl = scenario.jack, valve.fluid
    p = vc.ports
    x = op.xj if scenario.numerics.variable_capacity else 0.0
    v1, v2 = j.v0 + j.a1 * x, j.v0 - j.a2 * x
    k1, k2, lk = fl.beta / v1, fl.beta / v2, p["clk"]
    a[4, 4] = -cv / j.mass
    a[4, 5], a[4, 6] = j.a1 / j.mass, -j.a2 / j.mass
    a[5, 2], a[5, 4] = k1 * p["dq1_dxs"], -k1 * j.a1
    a[5, 5], a[5, 6] = k1 * (p["dq1_dp1"] - lk), k1 * lk
    b[5, 2] = k1 * p["dq1_dps"]
    a[6, 2], a[6, 4] = k2 * p["dq2_dxs"], k2 * j.a2
    a[6, 5], a[6, 6] = k2 * lk, k2 * (p["dq2_dp2"] - lk)
    b[6, 2] = k2 * p["dq2_dps"]
    c[3, 5], c[3, 6] = 1.0, -1.0
    # the bench's QJ signal is the valve's flow out of port 1, Q_S1 − Q_1R
    c[4, 2], c[4, 5], d[4, 2] = p["dq1_dxs"], p["dq1_dp1"], p["dq1_dps"]
    c[5, 5] = c[6, 6] = 1.0


def no_load_kq(model, scenario, valve, psr: float) -> float:
    """Turbulent orifice flow gain of the HF geometry, Cd·w·sqrt(PSR/ρ) [m^2/s]."""
    import math

    sc = scenario
    return sc.hf.cd * sc.hf.w * math.sqrt(psr / sc.fluid.rho)


def rig_caveat(model) -> str | None:
    """The orifice laws need no caveat."""
    return None


# ---- the rig with an imposed P12, and the internal leakage (compiled) ------------------------
# ``kind`` is the formulation's kernel code, a compile-time literal: the edge law is its
# ``edge_flows`` hook (servovalve.formulations.dispatch.edge_flows)

_ROOT_RTOL = 1e-12  # port balance: residual relative to the flows it balances [-]
_ROOT_MAXIT = 200


@njit(cache=True)
def _edge_flow_kernel(kind, xs, p12, ps, pr, a, clk, p_cav, qj, p1o, flag):  # pragma: no cover
    literally(kind)
    for j in range(xs.size):
        x, d = xs[j], p12[j]
        span = abs(ps - pr) + abs(d) + 1.0
        lo = min(pr, pr + d) - span
        hi = max(ps, ps + d) + span
        # f(p1) = port 1 net inflow + port 2 net inflow, strictly decreasing in p1
        a1, b1, c1, e1 = _D.edge_flows(kind, x, lo, lo - d, ps, pr, a)
        flo = a1 - b1 + c1 - e1
        a1, b1, c1, e1 = _D.edge_flows(kind, x, hi, hi - d, ps, pr, a)
        fhi = a1 - b1 + c1 - e1
        it = 0
        while flo < 0.0 and it < 60:
            lo -= span
            span *= 2.0
            a1, b1, c1, e1 = _D.edge_flows(kind, x, lo, lo - d, ps, pr, a)
            flo = a1 - b1 + c1 - e1
            it += 1
        it = 0
        while fhi > 0.0 and it < 60:
            hi += span
            span *= 2.0
            a1, b1, c1, e1 = _D.edge_flows(kind, x, hi, hi - d, ps, pr, a)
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
            a1, b1, c1, e1 = _D.edge_flows(kind, x, p, p - d, ps, pr, a)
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
        a1, b1, c1, e1 = _D.edge_flows(kind, x, p, p - d, ps, pr, a)
        qj[j] = a1 - b1 - clk * d
        p1o[j] = p
        if not ok or not math.isfinite(qj[j]):
            flag[j] = 2
        elif p <= p_cav or p - d <= p_cav:
            flag[j] = 1
        else:
            flag[j] = 0


@njit(cache=True)
def _leak_kernel(kind, xs, p1, p2, ps, pr, a, qs):  # pragma: no cover - compiled
    literally(kind)
    for j in range(xs.size):
        q_s1, q_1r, q_s2, q_2r = _D.edge_flows(kind, xs[j], p1[j], p2[j], ps, pr, a)
        qs[j] = q_s1 + q_s2


def flow_at_p12(model, valve, xs, p12, psr: float):
    """With P2 = P1 − P12 the flow out of port 1 must return into port 2,
    Q_S1 − Q_1R + Q_S2 − Q_2R = 0: every term falls as P1 rises, so it has one root, found by a
    bracketed Illinois (regula-falsi) iteration to 1e-12 of the flows it balances; then
    QJ = Q_S1 − Q_1R − CLk·P12 (the formulation's ``edge_flows`` and ``edge_args`` hooks)."""
    import numpy as np

    hooks = model.strategy.hooks
    a, clk = hooks.edge_args(valve)
    qj = np.empty(xs.size)
    p1o = np.empty(xs.size)
    flag = np.zeros(xs.size, dtype=np.int8)
    pr = float(valve.supply.pr)
    _edge_flow_entry(model.strategy.kind)(xs, p12, pr + float(psr), pr, a, clk,
                                          float(valve.fluid.p_cav), qj, p1o, flag)
    return qj, flag


def leakage(model, valve, xs, psr: float, p1, p2):
    """Supply flow Q_S1 + Q_S2 [m^3/s] at the port pressures ``p1``, ``p2`` [Pa]."""
    import numpy as np

    a, _clk = model.strategy.hooks.edge_args(valve)
    pr = float(valve.supply.pr)
    qs = np.empty(xs.size)
    _leak_entry(model.strategy.kind)(xs, np.ascontiguousarray(p1, dtype=float),
                                     np.ascontiguousarray(p2, dtype=float), pr + float(psr), pr,
                                     a, qs)
    return qs


# A kernel called from Python with ``kind`` as a plain int re-runs numba's type inference on
# every call (``literally`` forces a retry with the literal); an entry point per kernel code
# passes its code as a constant, so a call dispatches at once (as the bench's entry points).
_EDGE_FLOW: dict = {}
_LEAK: dict = {}


def _edge_flow_entry(kind: int):
    """The compiled :func:`_edge_flow_kernel` of kernel code ``kind`` (less that argument)."""
    e = _EDGE_FLOW.get(kind)
    if e is None:
        @njit(cache=True)
        def e(xs, p12, ps, pr, a, clk, p_cav, qj, p1o, flag):  # pragma: no cover - compiled
            _edge_flow_kernel(kind, xs, p12, ps, pr, a, clk, p_cav, qj, p1o, flag)

        _EDGE_FLOW[kind] = e
    return e


def _leak_entry(kind: int):
    """The compiled :func:`_leak_kernel` of kernel code ``kind`` (less that argument)."""
    e = _LEAK.get(kind)
    if e is None:
        @njit(cache=True)
        def e(xs, p1, p2, ps, pr, a, qs):  # pragma: no cover - compiled
            _leak_kernel(kind, xs, p1, p2, ps, pr, a, qs)

        _LEAK[kind] = e
    return e
