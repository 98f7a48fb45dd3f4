r"""High-fidelity (HF) four-edge servovalve: edge law, port flows, static and dynamic form.

The spool meters four edges. With laps ``o_k`` (> 0 overlap, < 0 underlap) the openings are

    h_S1 = xS − o_S1,  h_1R = −xS − o_1R,  h_S2 = −xS − o_S2,  h_2R = xS − o_2R.

**Edge law** [default]: a laminar and a turbulent resistance in series,

.. math:: \Delta p = R_l Q + R_t Q |Q|,\qquad
          Q = \frac{2\,\Delta p}{R_l + \sqrt{R_l^2 + 4 R_t |\Delta p|}}

with A = w·sqrt(max(h,0)² + c_r²), R_t = ρ/(2 Cd² A²) and
R_l = 12 μ max(−h,0)/(w c_r³) + Re_cr μ w/(4 Cd² A²). It is a turbulent orifice when open, the
laminar clearance leakage w c_r³ Δp/(12 μ |h|) when overlapped, continuous, odd and strictly
increasing in Δp, and its conductance dQ/dΔp = 1/sqrt(R_l² + 4 R_t |Δp|) is finite at Δp = 0.
Re_cr is floored at ``RE_CR_MIN`` so that the conductance stays finite even for ``re_cr = 0``.

**Static solution.** Port k carries an outflow q_o (port 1: QJ + q_L, port 2: −QJ − q_L, with the
port-to-port leak q_L = CLk·P12). Its continuity F(p) = Q_S(P_S − p) − Q_R(p − P_R) − q_o = 0 is
strictly decreasing in the port pressure p and is solved by a safeguarded Newton iteration
(bracket + bisection) from a closed-form start (taking the return-edge flow as unknown, the
pressure balance is exactly quadratic between its breakpoints). The start alone is not enough:
at small radial clearance a sealed edge (R ~ 1e25 Pa s/m^3 at c_r = 1e-9 m) sits in series
with an open one and the closed form loses digits. A port is converged when its flow residual
is below ``STATIC_RTOL`` = 1e-12 of the flows it balances, or when the bracket has shrunk to the
rounding of the pressure drops themselves, 4·eps·(|P_S| + |P_R| + |p|) (then p is resolved to
its last bits; only flows too small to change one rounding step of p remain unbalanced). With
CLk ≠ 0 the outer equation g(q_L) = q_L − CLk·(P1(QJ + q_L) − P2(−QJ − q_L)) is strictly
increasing and is solved the same way. Pressures below the cavitation floor P_cav
(``fluid.p_cav``, gauge; default Pvap − 101325 Pa) are clipped there and flagged 1; a point
that misses the tolerance within the iteration cap is flagged 2, never returned as good.

**Dynamic form.** On the bench the port pressures are states; their L-stable implicit step,
the cavitation floor and the void volumes are in :mod:`servovalve.formulations.hf` and
:mod:`servovalve.formulations.ports`, which use this module's edge law (:func:`edge_qg`). The
stiffness is real: β/V·dQ/dΔp ≈ 3e5–1e6 1/s at a stalled wide-open edge.

Kernels use ``error_model="numpy"``: divisions are guarded by construction (R_l > 0), and the
Python error model's zero-division checks would sit on the latency-bound dependency chain.
"""

from __future__ import annotations

import math

import numpy as np

from .._branch import rare
from .._jit import njit
from .._memo import disk_memo
from ..params import Fluid, HFGeometry, ParameterError, Supply

__all__ = [
    "RE_CR_MIN",
    "STATIC_RTOL",
    "OK",
    "CAVITATED",
    "NOT_CONVERGED",
    "hf_args",
    "edge_flow",
    "edge_flow_g",
    "port_flows",
    "static_solve",
    "static_map",
    "null_pressure_gain",
    "null_leakage",
]

RE_CR_MIN = 1e-9  # floor of Re_cr [-]: keeps R_l > 0, hence a finite conductance at Δp = 0

OK, CAVITATED, NOT_CONVERGED = 0, 1, 2

STATIC_RTOL = 1e-12  # static continuity: flow residual relative to the flows it balances [-]
_RESOLVED_RTOL = 1e-10  # leak residual accepted when q_L is resolved to rounding [-]
_EPS = 2.220446049250313e-16  # double-precision machine epsilon [-]
_PORT_MAXIT = 200  # safeguarded Newton on one port pressure (2-4 iterations typical)
_COUPLED_MAXIT = 200  # safeguarded Newton on the leak flow (bisection needs < 110 halvings)


def hf_args(geometry: HFGeometry, fluid: Fluid) -> tuple:
    """Pack the HF valve for the compiled kernels.

    Parameters
    ----------
    geometry : HFGeometry
        Spool-sleeve geometry.
    fluid : Fluid
        Oil properties.

    Returns
    -------
    args : tuple of 12 floats
        (w [m], c_r [m], cd [-], rho [kg/m^3], mu [Pa s], re_cr [-], lap_s1, lap_1r, lap_s2,
        lap_2r [m], clk [m^3/(s Pa)], p_cav [Pa]) with p_cav the cavitation floor (gauge,
        ``fluid.p_cav``).
    """
    if not isinstance(geometry, HFGeometry):
        raise ParameterError(f"geometry must be an HFGeometry, got {type(geometry).__name__}")
    if not isinstance(fluid, Fluid):
        raise ParameterError(f"fluid must be a Fluid, got {type(fluid).__name__}")
    g = geometry
    return tuple(float(v) for v in (
        g.w, g.c_r, g.cd, fluid.rho, fluid.mu, fluid.re_cr,
        g.lap_s1, g.lap_1r, g.lap_s2, g.lap_2r, g.clk, fluid.p_cav,
    ))


# --------------------------------------------------------------------------------------------
# Edge law
# --------------------------------------------------------------------------------------------


@njit(cache=True, inline="always", error_model="numpy")
def _edge_consts(w, c_r, cd, rho, mu, re_cr):
    """Geometry constants of the edge law: (k_lam, k_t, k_l, c_r^2).

    R_l = k_lam·max(−h,0) + k_l/(max(h,0)² + c_r²),  R_t = k_t/(max(h,0)² + c_r²).
    """
    cd2w = cd * cd * w
    k_lam = 12.0 * mu / (w * c_r * c_r * c_r)
    k_t = 0.5 * rho / (cd2w * w)
    k_l = 0.25 * max(re_cr, RE_CR_MIN) * mu / cd2w
    return k_lam, k_t, k_l, c_r * c_r


@njit(cache=True, inline="always", error_model="numpy")
def _edge_res(h, k_lam, k_t, k_l, c2):
    """Laminar [Pa s/m^3] and turbulent [Pa s^2/m^6] resistances (R_l, R_t) of an edge."""
    hp = h if h > 0.0 else 0.0
    inv = 1.0 / (hp * hp + c2)
    rl = k_l * inv
    if h < 0.0:
        rl += k_lam * (-h)
    return rl, k_t * inv


@njit(cache=True, inline="always", error_model="numpy")
def _q(dp, rl, rt):
    """Edge flow [m^3/s] from its resistances, cancellation-free root of Δp = R_l Q + R_t Q|Q|."""
    return 2.0 * dp / (rl + math.sqrt(rl * rl + 4.0 * rt * abs(dp)))


@njit(cache=True, inline="always", error_model="numpy")
def _qg(dp, rl, rt):
    """Edge flow [m^3/s] and conductance dQ/dΔp = 1/s [m^3/(s Pa)] with a single division."""
    s = math.sqrt(rl * rl + 4.0 * rt * abs(dp))
    d = rl + s
    inv = 1.0 / (s * d)
    return 2.0 * dp * s * inv, d * inv


@njit(cache=True, inline="always", error_model="numpy")
def _dp(q, rl, rt):
    """Pressure drop [Pa] of an edge carrying ``q``: the explicit inverse of the edge law."""
    return q * (rl + rt * abs(q))


def edge_partials(h: float, dp: float, k_lam: float, k_t: float, k_l: float, c2: float):
    """Edge flow q [m^3/s] and its partials ∂q/∂Δp [m^3/(s Pa)], ∂q/∂h [m^2/s], from the edge
    law's own resistances (:func:`_edge_res`) and flow (:func:`_qg`); theory.md §5.2.

    Δp = R_l·q + R_t·q·|q| gives ∂q/∂R_l = −q/s, ∂q/∂R_t = −q|q|/s and ∂q/∂Δp = 1/s with
    s = sqrt(R_l² + 4·R_t·|Δp|). With u = max(h, 0)² + c_r², ∂R_l/∂h = −k_l·2h/u² (h > 0) or
    −k_lam (h < 0) and ∂R_t/∂h = −k_t·2max(h, 0)/u². At h = 0 (a critical-centre edge at null)
    the overlap term max(−h, 0) has a kink; the mean of the two one-sided slopes is used, which
    is the exact slope of the port flow at a symmetric null (both one-sided slopes of the port
    agree there, theory.md §5.4).
    """
    rl, rt = _edge_res(h, k_lam, k_t, k_l, c2)
    q, g = _qg(dp, rl, rt)
    hp = max(h, 0.0)
    u = hp * hp + c2
    du = 2.0 * hp
    drt = -k_t * du / (u * u)
    if h > 0.0:
        drl = -k_l * du / (u * u)
    elif h < 0.0:
        drl = -k_lam
    else:
        drl = -0.5 * k_lam
    return q, g, -(q * drl + q * abs(q) * drt) * g


def port_partials(xs: float, p1: float, p2: float, ps: float, pr: float, geometry, fluid
                  ) -> dict[str, float]:
    """Partials of the net valve flows into the ports, Q1 = q_S1 − q_1R and Q2 = q_S2 − q_2R
    (:func:`port_flows`), from :func:`edge_partials`: ∂Q1/∂xS, ∂Q1/∂P1, ∂Q1/∂PS, ∂Q2/∂xS,
    ∂Q2/∂P2, ∂Q2/∂PS (SI) and the cross-port leak ``clk`` [m^3/(s Pa)]."""
    from .._jit import python_twin

    g = geometry
    # interpreted, as the rest of this function: deriving a valve loads no compiled code
    k = python_twin(_edge_consts)(g.w, g.c_r, g.cd, fluid.rho, fluid.mu, fluid.re_cr)
    _q, g_s1, h_s1 = edge_partials(xs - g.lap_s1, ps - p1, *k)
    _q, g_1r, h_1r = edge_partials(-xs - g.lap_1r, p1 - pr, *k)
    _q, g_s2, h_s2 = edge_partials(-xs - g.lap_s2, ps - p2, *k)
    _q, g_2r, h_2r = edge_partials(xs - g.lap_2r, p2 - pr, *k)
    # Q1 = q_S1(h = xS − o, PS − P1) − q_1R(h = −xS − o, P1 − PR); Q2 likewise
    return {"dq1_dxs": h_s1 + h_1r, "dq1_dp1": -(g_s1 + g_1r), "dq1_dps": g_s1,
            "dq2_dxs": -(h_s2 + h_2r), "dq2_dp2": -(g_s2 + g_2r), "dq2_dps": g_s2,
            "clk": g.clk}


@njit(cache=True, error_model="numpy")
def edge_flow(h, dp, w, c_r, cd, rho, mu, re_cr):
    """Flow through one metering edge (default law: laminar and turbulent resistance in series).

    Parameters
    ----------
    h : float
        Edge opening [m]; < 0 is an overlap (closed edge, laminar clearance leakage).
    dp : float
        Pressure drop across the edge in its nominal direction [Pa].
    w, c_r : float
        Port width and radial clearance [m].
    cd : float
        Discharge coefficient [-].
    rho, mu : float
        Density [kg/m^3] and dynamic viscosity [Pa s].
    re_cr : float
        Critical Reynolds number of the laminar/turbulent crossover [-] (floored at RE_CR_MIN).

    Returns
    -------
    q : float
        Flow [m^3/s], same sign as ``dp``.
    """
    k_lam, k_t, k_l, c2 = _edge_consts(w, c_r, cd, rho, mu, re_cr)
    rl, rt = _edge_res(h, k_lam, k_t, k_l, c2)
    return _q(dp, rl, rt)


@njit(cache=True, error_model="numpy")
def edge_flow_g(h, dp, w, c_r, cd, rho, mu, re_cr):
    """Edge flow and its conductance, see :func:`edge_flow`.

    Returns
    -------
    q : float
        Flow [m^3/s].
    dq_ddp : float
        Conductance dQ/dΔp [m^3/(s Pa)], > 0 and finite at Δp = 0.
    """
    k_lam, k_t, k_l, c2 = _edge_consts(w, c_r, cd, rho, mu, re_cr)
    rl, rt = _edge_res(h, k_lam, k_t, k_l, c2)
    return _qg(dp, rl, rt)


@njit(cache=True, inline="always", error_model="numpy")
def _valve_res(xs, args):
    """Resistances (R_l, R_t) of the four edges S1, 1R, S2, 2R at spool position ``xs``."""
    k_lam, k_t, k_l, c2 = _edge_consts(args[0], args[1], args[2], args[3], args[4], args[5])
    l_s1, t_s1 = _edge_res(xs - args[6], k_lam, k_t, k_l, c2)
    l_1r, t_1r = _edge_res(-xs - args[7], k_lam, k_t, k_l, c2)
    l_s2, t_s2 = _edge_res(-xs - args[8], k_lam, k_t, k_l, c2)
    l_2r, t_2r = _edge_res(xs - args[9], k_lam, k_t, k_l, c2)
    return l_s1, t_s1, l_1r, t_1r, l_s2, t_s2, l_2r, t_2r


@njit(cache=True, error_model="numpy")
def port_flows(xs, p1, p2, ps, pr, args):
    """Flows through the four edges for given port pressures.

    Parameters
    ----------
    xs : float
        Spool displacement [m]; positive opens S→1 and 2→R.
    p1, p2 : float
        Control-port pressures [Pa].
    ps, pr : float
        Supply and return pressures [Pa].
    args : tuple
        From :func:`hf_args`.

    Returns
    -------
    q_s1, q_1r, q_s2, q_2r : float
        Edge flows [m^3/s], each positive in its nominal direction S→1, 1→R, S→2, 2→R.
    """
    l_s1, t_s1, l_1r, t_1r, l_s2, t_s2, l_2r, t_2r = _valve_res(xs, args)
    return (_q(ps - p1, l_s1, t_s1), _q(p1 - pr, l_1r, t_1r),
            _q(ps - p2, l_s2, t_s2), _q(p2 - pr, l_2r, t_2r))


# --------------------------------------------------------------------------------------------
# Static solution
# --------------------------------------------------------------------------------------------


@njit(cache=True, inline="always", error_model="numpy")
def _port_start(rls, rts, rlr, rtr, qo, ps, pr):
    """Closed-form estimate of the pressure of a port delivering outflow ``qo`` [Pa].

    With the return-edge flow q as unknown, G(q) = Δ_S(qo + q) + Δ_R(q) − (ps − pr) is strictly
    increasing and exactly quadratic between its breakpoints q = 0 and q = −qo (the edge law is
    explicit in Δp); the signs of G at the breakpoints pick the interval. The root is exact in
    exact arithmetic but can lose many digits in floating point when one edge's resistance is
    many orders above the other's (small c_r: a closed edge with R ~ 1e25 in series with an open
    one), hence it is only the starting point of :func:`_port_solve`.
    """
    psr = ps - pr
    b1 = min(0.0, -qo)
    b2 = max(0.0, -qo)
    if _dp(qo + b1, rls, rts) + _dp(b1, rlr, rtr) >= psr:
        s1 = -1.0  # both edges reversed: supply edge and return edge flow into the port
        s2 = -1.0
    elif _dp(qo + b2, rls, rts) + _dp(b2, rlr, rtr) <= psr:
        s1 = 1.0
        s2 = 1.0
    elif qo >= 0.0:
        s1 = 1.0
        s2 = -1.0
    else:
        s1 = -1.0
        s2 = 1.0
    a = s1 * rts + s2 * rtr
    b = rls + rlr + 2.0 * s1 * rts * qo
    c = qo * (rls + s1 * rts * qo) - psr
    sq = math.sqrt(max(b * b - 4.0 * a * c, 0.0))
    # root with G' = 2 a q + b = +sqrt(disc) > 0 (G is increasing); pick the stable form
    if b >= 0.0:
        den = b + sq
        q = -2.0 * c / den if den > 0.0 else 0.0
    else:
        q = (sq - b) / (2.0 * a)
    dr = _dp(q, rlr, rtr)
    ds = _dp(qo + q, rls, rts)
    p = pr + dr if abs(dr) <= abs(ds) else ps - ds
    if not math.isfinite(p):
        p = 0.5 * (ps + pr)
    return p


@njit(cache=True, error_model="numpy")
def _port_solve(rls, rts, rlr, rtr, qo, ps, pr):
    """Pressure of one control port delivering outflow ``qo`` [m^3/s], unclipped.

    Solves port continuity F(p) = Q_S(ps − p) − Q_R(p − pr) − qo = 0, strictly decreasing in p,
    by Newton's method with the analytic conductances, safeguarded by a bracket (bisection when
    Newton leaves it or stops halving the step), from the closed-form start
    :func:`_port_start`. Converged when

    * the flow residual is small against the flows it balances,
      |F(p)| <= STATIC_RTOL·(|Q_S| + |Q_R| + |qo|), or
    * the bracket has shrunk to the rounding of the pressure drops themselves,
      4·eps·(|ps| + |pr| + |p|): the root is then resolved to the last bits of p, and a larger
      flow residual only means the flows change faster than one rounding step of p can follow
      (an open edge at Δp ≈ 0 in series with a nearly sealed one).

    Returns
    -------
    p : float
        Port pressure [Pa].
    kp : float
        −dp/dqo = 1/(dQ_S/dΔp + dQ_R/dΔp) [Pa s/m^3], the port's flow-pressure stiffness.
    scale : float
        |Q_S| + |Q_R| + |qo| [m^3/s], the flows the continuity balances.
    converged : bool
        One of the two criteria above was met within ``_PORT_MAXIT`` iterations.
    """
    p = _port_start(rls, rts, rlr, rtr, qo, ps, pr)
    lo = -math.inf  # F(lo) > 0: the root is above lo
    hi = math.inf  # F(hi) < 0
    dx_old = math.inf
    kp = 0.0
    f_lo = math.inf
    f_hi = -math.inf
    k_lo = 0.0
    k_hi = 0.0
    for _ in range(_PORT_MAXIT):
        q_s, g_s = _qg(ps - p, rls, rts)
        q_r, g_r = _qg(p - pr, rlr, rtr)
        f = q_s - q_r - qo
        gsum = g_s + g_r
        kp = 1.0 / gsum
        scale = abs(q_s) + abs(q_r) + abs(qo)
        if abs(f) <= STATIC_RTOL * scale:
            return p, kp, scale, True
        if f > 0.0:
            lo, f_lo, k_lo = p, f, kp
        else:
            hi, f_hi, k_hi = p, f, kp
        if hi - lo <= 4.0 * _EPS * (abs(ps) + abs(pr) + abs(p)):
            # resolved to rounding: the end with the smaller flow residual
            if f_lo <= -f_hi:
                return lo, k_lo, scale, True
            return hi, k_hi, scale, True
        dx = f * kp  # Newton step (F' = −gsum)
        res = 2.0 * _EPS * (abs(ps) + abs(pr) + abs(p))
        if abs(dx) < res:
            dx = math.copysign(res, dx)  # a step below rounding would not move p: probe past it
        pn = p + dx
        # bisect when Newton leaves the bracket or does not halve the step: the edge law is
        # concave on one side of Δp = 0 and convex on the other, where Newton can cycle
        if not (lo < pn < hi) or abs(dx) > 0.5 * dx_old:
            if math.isfinite(lo) and math.isfinite(hi):
                pn = 0.5 * (lo + hi)
                dx = hi - lo
            elif not (lo < pn < hi):
                # one side still open: Newton from the closed side always points into the
                # open side, so this only guards against a non-finite step
                return p, kp, 0.0, False
        dx_old = abs(dx)
        p = pn
    return p, kp, 0.0, False


@njit(cache=True, inline="always", error_model="numpy")
def _port_clipped(rls, rts, rlr, rtr, qo, ps, pr, p_cav):
    """:func:`_port_solve`, then the cavitation floor (a clipped port has zero stiffness and
    no continuity to hold: its flow scale is returned as inf)."""
    p, kp, scale, ok = _port_solve(rls, rts, rlr, rtr, qo, ps, pr)
    if p < p_cav:
        return p_cav, 0.0, math.inf, ok
    return p, kp, scale, ok


@njit(cache=True, error_model="numpy")
def _coupled(ls1, ts1, l1r, t1r, ls2, ts2, l2r, t2r, qj, ps, pr, clk, p_cav):
    """Both ports with the leak q_L = CLk·P12: safeguarded Newton on g(q_L) (strictly increasing).

    g(q_L) = q_L − CLk·(P1(QJ + q_L) − P2(−QJ − q_L)); P1 falls and P2 rises with q_L, so g' =
    1 + CLk·(k1 + k2) >= 1. g enters each port's continuity as a flow error, so it is converged
    when |g| <= STATIC_RTOL·(the smaller of the two ports' flow scales, unclipped ports only)
    or when the bracket is down to rounding, and both port solutions converged.
    """
    p1, k1, sc1, ok1 = _port_clipped(ls1, ts1, l1r, t1r, qj, ps, pr, p_cav)
    p2, k2, sc2, ok2 = _port_clipped(ls2, ts2, l2r, t2r, -qj, ps, pr, p_cav)
    ql = 0.0
    f = -clk * (p1 - p2)
    lo = -math.inf  # g(lo) < 0
    hi = math.inf  # g(hi) > 0
    dx_old = math.inf
    best_f, b1, b2, b_ok, b_scale = math.inf, p1, p2, False, 0.0
    for _ in range(_COUPLED_MAXIT):
        # the leak residual g enters each port's continuity: small against its flows
        scale = min(sc1, sc2)
        if scale == math.inf:  # both ports clipped: the leak flow itself
            scale = abs(ql) + abs(qj)
        if abs(f) <= STATIC_RTOL * scale:
            return p1, p2, ok1 and ok2
        if abs(f) < best_f:  # the best iterate so far, returned if q_L is resolved first
            best_f, b1, b2, b_ok, b_scale = abs(f), p1, p2, ok1 and ok2, scale
        if f > 0.0:
            hi = ql
        else:
            lo = ql
        if hi - lo <= 4.0 * _EPS * (abs(ql) + abs(qj)):
            # q_L resolved to rounding; a stiff, nearly sealed port can still turn one rounding
            # step of q_L into a visible residual (its CLk·k >> 1): the best iterate, flagged
            # not converged unless it meets the looser _RESOLVED_RTOL
            return b1, b2, b_ok and best_f <= _RESOLVED_RTOL * b_scale
        dx = -f / (1.0 + clk * (k1 + k2))
        res = 2.0 * _EPS * (abs(ql) + abs(qj))
        if abs(dx) < res:
            dx = math.copysign(res, dx)  # a step below rounding would not move q_L: probe past it
        qn = ql + dx
        # bisect when Newton leaves the bracket or does not halve the step (the kink where a
        # port reaches the cavitation floor can stall plain Newton on one side of the root)
        if not (lo < qn < hi) or abs(dx) > 0.5 * dx_old:
            if math.isfinite(lo) and math.isfinite(hi):
                qn = 0.5 * (lo + hi)
                dx = hi - lo
            elif not (lo < qn < hi):
                return p1, p2, False
        dx_old = abs(dx)
        ql = qn
        p1, k1, sc1, ok1 = _port_clipped(ls1, ts1, l1r, t1r, qj + ql, ps, pr, p_cav)
        p2, k2, sc2, ok2 = _port_clipped(ls2, ts2, l2r, t2r, -qj - ql, ps, pr, p_cav)
        f = ql - clk * (p1 - p2)
    return p1, p2, False


@njit(cache=True, error_model="numpy")
def static_solve(xs, qj, ps, pr, args):
    """Static port pressures for spool position ``xs`` and regulated flow ``qj``.

    Continuity at the ports: Q_S1 − Q_1R = QJ + CLk·P12 and Q_S2 − Q_2R = −QJ − CLk·P12, each
    met to ``STATIC_RTOL`` of the flows it balances or to the rounding of the port pressure
    (see the module notes).

    Parameters
    ----------
    xs : float
        Spool displacement [m].
    qj : float
        Regulated flow out of port 1 (back into port 2) [m^3/s].
    ps, pr : float
        Supply and return pressures [Pa].
    args : tuple
        From :func:`hf_args`.

    Returns
    -------
    p1, p2 : float
        Port pressures [Pa]; may lie outside [PR, PS] (water hammer), never below P_cav.
    flag : int
        0 ok, 1 cavitation floor reached (pressure clipped at P_cav; that port's continuity
        then does not hold), 2 not converged within the iteration cap or non-finite input
        (pressures are the last iterate, not to be trusted).
    """
    if not (math.isfinite(xs) and math.isfinite(qj) and math.isfinite(ps)
            and math.isfinite(pr)):
        return math.nan, math.nan, NOT_CONVERGED
    clk = args[10]
    p_cav = args[11]
    ls1, ts1, l1r, t1r, ls2, ts2, l2r, t2r = _valve_res(xs, args)
    if clk == 0.0:
        p1, _, _, ok1 = _port_solve(ls1, ts1, l1r, t1r, qj, ps, pr)
        p2, _, _, ok2 = _port_solve(ls2, ts2, l2r, t2r, -qj, ps, pr)
        converged = ok1 and ok2
    else:
        p1, p2, converged = _coupled(ls1, ts1, l1r, t1r, ls2, ts2, l2r, t2r, qj, ps, pr, clk,
                                     p_cav)
    flag = OK
    if p1 <= p_cav:
        p1 = p_cav
        flag = CAVITATED
    if p2 <= p_cav:
        p2 = p_cav
        flag = CAVITATED
    if not (converged and math.isfinite(p1) and math.isfinite(p2)):
        flag = NOT_CONVERGED
    return p1, p2, flag


@njit(cache=True, error_model="numpy")
def _static_map_kernel(xs, qj, ps, pr, args, p1, p2, flag):
    for i in range(xs.size):
        a, b, f = static_solve(xs[i], qj[i], ps[i], pr[i], args)
        p1[i] = a
        p2[i] = b
        flag[i] = f


def static_map(xs, qj, ps, pr, args):
    """Static solution over broadcast arrays (compiled loop, no Python loop per point).

    Parameters
    ----------
    xs : array_like
        Spool displacements [m].
    qj : array_like
        Regulated flows [m^3/s].
    ps, pr : array_like
        Supply and return pressures [Pa].
    args : tuple
        From :func:`hf_args`.

    Returns
    -------
    p1, p2 : ndarray
        Port pressures [Pa], broadcast shape.
    flag : ndarray of int8
        See :func:`static_solve`.
    """
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (xs, qj, ps, pr)))
    shape = arrs[0].shape
    flat = [np.ascontiguousarray(a).ravel() for a in arrs]
    n = flat[0].size
    p1 = np.empty(n)
    p2 = np.empty(n)
    flag = np.empty(n, dtype=np.int8)
    _static_map_kernel(*flat, tuple(float(a) for a in args), p1, p2, flag)
    return p1.reshape(shape), p2.reshape(shape), flag.reshape(shape)


def null_pressure_gain(geometry: HFGeometry, fluid: Fluid, supply: Supply) -> float:
    """Null pressure gain dP12/dxS at xS = 0, QJ = 0 [Pa/m] of the HF static solution.

    Symmetric secants with Richardson extrapolation. The max(−h, 0) in the edge law makes the
    zero-flow curve P12 = s0·xS + c·xS·|xS| + O(xS³) (not C²: the closing edge's laminar
    resistance grows with |xS|), so a secant S(dx) = (P12(dx) − P12(−dx))/(2 dx) has an O(dx)
    error (0.84 % at dx = 10 nm for the default valve) and 2·S(dx) − S(2 dx) leaves O(dx²).
    The step is 1e-3 of the smallest length of the null region: c_r, any nonzero lap and the
    saturation displacement PSR/GP (the step shrinks until P12(dx) <= 1e-3·PSR).

    For zero laps and CLk = 0 the exact value is 12·μ·q0/(w·c_r³), q0 the null flow through
    one edge at Δp = PSR/2 (tests/test_hf.py derives it).

    Raises
    ------
    ParameterError
        When the static solution at null does not converge (names the valve's parameters).
    """
    if not isinstance(supply, Supply):
        raise ParameterError(f"supply must be a Supply, got {type(supply).__name__}")
    gain, ok = null_pressure_gain_of(hf_args(geometry, fluid), float(supply.pr),
                                     float(supply.psr_nom))
    if not ok:
        raise ParameterError(
            f"HF static solution did not converge at null for hf = {geometry.as_dict()}, "
            f"fluid.re_cr = {fluid.re_cr:g}, supply.psr_nom = {supply.psr_nom:g} Pa")
    return gain


def _null_secant(x, ps, pr, args):
    """(P12(x) − P12(−x))/(2x) [Pa/m] at zero flow and whether both solves converged."""
    pa, pb, fa = static_solve(x, 0.0, ps, pr, args)
    pc, pd, fb = static_solve(-x, 0.0, ps, pr, args)
    return ((pa - pb) - (pc - pd)) / (2.0 * x), fa != NOT_CONVERGED and fb != NOT_CONVERGED


def null_pressure_gain_of(args, pr, psr_nom):
    """(:func:`null_pressure_gain` [Pa/m], converged) of plain floats: ``args`` of
    :func:`hf_args`, return ``pr`` and nominal supply ``psr_nom`` [Pa]. The native export
    compiles it (SQ's lap ratio)."""
    ps = pr + psr_nom
    scale = args[1]
    for lap in (args[6], args[7], args[8], args[9]):
        if lap != 0.0:
            scale = min(scale, abs(lap))
    dx = 1e-3 * scale
    s0 = s1 = 0.0
    for _ in range(60):
        # a secant over a step already in saturation underestimates the slope, so shrink the
        # step to P12(dx) = 1e-3 PSR (dx = 1e-3 PSR/GP): each shrink reads a steeper secant,
        # so the step approaches it from above; within 2e-3 PSR it is below saturation
        s0, good = _null_secant(dx, ps, pr, args)
        if not good:
            return s0, False
        if s0 * dx > 2e-3 * psr_nom:
            dx = 1e-3 * psr_nom / s0
            continue
        s1, good = _null_secant(2.0 * dx, ps, pr, args)
        if not good:
            return s1, False
        # the extrapolation leaves O(dx^2) only while the secant's O(dx) term is small against
        # the slope: a wide, thin-oil valve's turbulent edges steepen the S-curve within far
        # less than c_r of null, so the step shrinks until the two secants agree to 1 %
        if abs(s1 - s0) <= 1e-2 * abs(s0):
            return 2.0 * s0 - s1, True
        dx *= 0.25
    return 2.0 * s0 - s1, False


def leakage_peak(leak, span: float) -> float:
    """Peak [m^3/s] of a leakage curve ``leak(xs)`` over xS in [−span, span] [m], as the stand
    reads a data sheet's null leakage: the largest of 161 samples, refined by a bounded search
    between its neighbours."""
    import numpy as np
    from scipy.optimize import minimize_scalar

    xs = np.linspace(-span, span, 161)
    q = np.array([leak(float(x)) for x in xs])
    k = int(np.argmax(q))
    lo, hi = xs[max(k - 1, 0)], xs[min(k + 1, xs.size - 1)]
    if hi <= lo:
        return float(q[k])
    r = minimize_scalar(lambda x: -leak(x), bounds=(lo, hi), method="bounded",
                        options={"xatol": 1e-6 * span})
    return max(float(q[k]), -float(r.fun))


def blocked_leakage_at(args: tuple, xs: float, ps: float, pr: float) -> float:
    """Supply-to-return flow Q_S1 + Q_S2 [m^3/s] with the control ports blocked (QJ = 0) at
    spool position ``xs`` [m], supply ``ps`` and return ``pr`` [Pa] (:func:`static_solve`)."""
    p1, p2, flag = static_solve(xs, 0.0, ps, pr, args)
    if flag == NOT_CONVERGED:
        raise ParameterError(f"HF static solution did not converge at xs = {xs:g} m "
                             "(leakage with the control ports blocked)")
    q_s1, _q_1r, q_s2, _q_2r = port_flows(xs, p1, p2, ps, pr, args)
    return q_s1 + q_s2


def null_region_span(args: tuple) -> float:
    """Half-width [m] of the null region searched for the leakage peak: 40·c_r plus the
    largest lap (``args`` of :func:`hf_args`)."""
    return 40.0 * args[1] + max(abs(a) for a in args[6:10])


def null_leakage(geometry: HFGeometry, fluid: Fluid, supply: Supply) -> float:
    """Null leakage of the valve [m^3/s]: the peak near null of the supply-to-return flow with
    the control ports blocked, at PS = PR + PSR_nom, the cross-port leak ``geometry.clk``
    included — the stand's reading (:func:`leakage_peak` over ±:func:`null_region_span`), as a
    data sheet states it. Cached per valve, on disk too (:mod:`servovalve._memo`).
    """
    if not isinstance(supply, Supply):
        raise ParameterError(f"supply must be a Supply, got {type(supply).__name__}")
    return _null_leakage(hf_args(geometry, fluid), float(supply.pr), float(supply.psr_nom))


@disk_memo("servovalve.valves.hf")
def _null_leakage(args: tuple, pr: float, psr: float) -> float:
    a = np.array(args, dtype=float)
    return leakage_peak(lambda x: _edges_blocked_leak(x, psr, a), null_region_span(args))


@njit(cache=True, inline="always", error_model="numpy")
def _balanced_port(psr, q, li, ti, lo_, to):
    """Pressure above return [Pa] of a blocked port whose edges (resistances ``li, ti`` from
    supply, ``lo_, to`` to return) deliver ``q`` [m^3/s] into the cross-port leak: the root of
    Q_in(PSR − p) − Q_out(p) = q, decreasing in p, by bisection over [0, PSR] to rounding."""
    a, b = 0.0, psr
    for _ in range(200):
        m = 0.5 * (a + b)
        if m <= a or m >= b:
            break
        if _q(psr - m, li, ti) - _q(m, lo_, to) > q:
            a = m
        else:
            b = m
    return 0.5 * (a + b)


@njit(cache=True, error_model="numpy")
def _edges_blocked_leak(xs, psr, args):
    """Supply-to-return flow Q_S1 + Q_S2 [m^3/s] of the valve at spool position ``xs`` with
    the control ports blocked: each port pressure balances its own two edges and the leak
    q_L = clk·(P1 − P2) from port 1 to port 2 (``args[10]``); g(q) = q − clk·(P1(q) − P2(q)) is
    strictly increasing, so q_L is found by bisection between 0 and clk·(P1(0) − P2(0)). A
    small kernel of its own, so that deriving a valve's null leakage does not compile the static
    solver."""
    k_lam, k_t, k_l, c2 = _edge_consts(args[0], args[1], args[2], args[3], args[4], args[5])
    l_s1, t_s1 = _edge_res(xs - args[6], k_lam, k_t, k_l, c2)
    l_1r, t_1r = _edge_res(-xs - args[7], k_lam, k_t, k_l, c2)
    l_s2, t_s2 = _edge_res(-xs - args[8], k_lam, k_t, k_l, c2)
    l_2r, t_2r = _edge_res(xs - args[9], k_lam, k_t, k_l, c2)
    clk = args[10]
    ql = 0.0
    p1 = _balanced_port(psr, 0.0, l_s1, t_s1, l_1r, t_1r)
    p2 = _balanced_port(psr, 0.0, l_s2, t_s2, l_2r, t_2r)
    if clk > 0.0:
        lo, hi = min(0.0, clk * (p1 - p2)), max(0.0, clk * (p1 - p2))
        for _ in range(200):
            m = 0.5 * (lo + hi)
            if m <= lo or m >= hi:
                break
            d = (_balanced_port(psr, m, l_s1, t_s1, l_1r, t_1r)
                 - _balanced_port(psr, -m, l_s2, t_s2, l_2r, t_2r))
            if m - clk * d < 0.0:
                lo = m
            else:
                hi = m
        ql = 0.5 * (lo + hi)
        p1 = _balanced_port(psr, ql, l_s1, t_s1, l_1r, t_1r)
        p2 = _balanced_port(psr, -ql, l_s2, t_s2, l_2r, t_2r)
    return _q(psr - p1, l_s1, t_s1) + _q(psr - p2, l_s2, t_s2)


# Public names of the edge law for the bench's HF formulation (servovalve.formulations.hf).
edge_constants = _edge_consts
edge_resistances = _edge_res
edge_flow_conductance = _qg


@njit(cache=True, inline="always", error_model="numpy")
def edge_qg(h, dp, k_lam, k_t, k_l, c2):
    """Edge flow [m^3/s] and conductance dQ/dΔp [m^3/(s Pa)] from the edge-law constants of
    :func:`_edge_consts`, with one square root and one division (the bench's form).

    With u = max(h, 0)² + c_r² and κ = k_l + k_lam·max(−h, 0)·u, the resistances are R_l = κ/u
    and R_t = k_t/u, so sqrt(R_l² + 4 R_t |Δp|) = σ/u with σ = sqrt(κ² + 4 k_t |Δp| u), and

        Q = 2 Δp u / (κ + σ),   dQ/dΔp = 1/sqrt(R_l² + 4 R_t |Δp|) = u / σ,

    identical to :func:`_qg` of :func:`_edge_res` (tested) without their three divisions.
    """
    # an edge opens or closes only when the spool crosses its lap: rare() lets a single run
    # branch on it (the select's value either way)
    hp = rare(not (h > 0.0), 0.0, h)
    u = hp * hp + c2
    kk = k_l + k_lam * rare(h < 0.0, -h, 0.0) * u
    sq = math.sqrt(kk * kk + 4.0 * k_t * abs(dp) * u)
    r = 1.0 / (sq * (kk + sq))
    return 2.0 * dp * u * sq * r, u * (kk + sq) * r
