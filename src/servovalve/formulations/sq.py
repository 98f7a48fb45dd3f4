r"""Model SQ: a low-fidelity valve with per-port square-root orifices and two chamber capacities.

The valve is Merritt's critical-centre four-way valve written per metering edge, with the null
band of a real valve put in as a smooth opening (docs/theory.md §5.9):

.. math::

    Q_{S1} = K\,h_+\,\varphi(P_S - P_1),\quad Q_{1R} = K\,h_-\,\varphi(P_1 - P_R),\quad
    Q_{S2} = K\,h_-\,\varphi(P_S - P_2),\quad Q_{2R} = K\,h_+\,\varphi(P_2 - P_R),

    h_\pm = \tfrac12\left(\sqrt{x_S^2 + 4x_{SS}^2} \pm x_S\right),\qquad
    \varphi(\Delta p) = \operatorname{sgn}(\Delta p)
        \left(\sqrt{|\Delta p| + \Delta p_0} - \sqrt{\Delta p_0}\right),\qquad
    K = G_Q\sqrt{2/P_{SR,nom}}.

Far from null (|xS| ≫ xSS) h₊ → |xS| on the opening edges and h₋ → xSS²/|xS| → 0 on the closing
ones: the ideal turbulent orifice Cd·w·xS·sqrt(2Δp/ρ), so the flow follows the square root of the
load pressure, reverses through the supply edge when the load drives the jack (water hammer), and
the port that draws from return meets the cavitation floor. At null the four edges are equal
(h₊ = h₋ = xSS) and the law has Merritt's null coefficients Kq0 = GQ, Kc0 = 1/GPQ and pressure
gain GP: it is parameterised by the same two gains GQ, xSS = PSR_nom/GP as the simplified models
(derived from the HF geometry or a data sheet), and the cross-port leakage CLk. Δp0
(:data:`DP0_REL` of PSR_nom) rounds the square root at zero drop, where its conductance would be
infinite; the flow is within sqrt(Δp0/|Δp|) of the square root (1 % at 0.2 MPa).

The chambers, the cavitation floor with its void volumes and the implicit step are those of HF
(:mod:`.ports`): the same continuity, capacities V/β and asymmetric areas. The step is cheap: the
four orifice terms need one square root each of the port pressures at the start of the step and no
division, their conductances 1/(2s) are passed over a common denominator, and the opening needs
one square root of xS.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .._jit import njit
from ..bench import layout as _layout
from ..bench.layout import prm
from ..valves.hf import null_pressure_gain_of
from . import flow as _flow
from . import line as _line
from . import ports as _ports

KIND = 4
STATES: tuple[str, ...] = ("p1", "p2")
MAXIT = 1
#: the piston force has bounds (port pressures are states, unbounded)
SATURATES = False

#: Δp0 / PSR_nom: the rounding of the orifice law at zero pressure drop [-]; 20 Pa at 20 MPa,
#: the drop below which HF's wide-open edge is laminar (docs/theory.md §5.9)
DP0_REL = 1e-6


#: q / a: the null band's width over its opening [-], from the HF edge law of a critical-centre
#: valve with radial clearance: D(xS) of :func:`null_displacement` fitted by least squares to the
#: edges' own no-load flow difference (Q_S1 − Q_1R at Δp = PSR/2 per edge, over 0 < xS < 20·a)
#: gives 1.76-1.92 for clearances of 2.5-12 µm (docs/theory.md §5.9)
NULL_WIDTH = 1.8

#: how far above gains.ql SQ's stand reading may be when the cross-port leak's tare sets it
#: (no null band reads ql exactly): the tolerance of a stated two-figure leakage
TARE_RTOL = 0.02

#: the largest null flow-gain ratio r for which D(xS) is strictly increasing (r < 9)
R_MAX = 9.0


def null_constants(valve) -> tuple[float, float, float]:
    """The null band of SQ: opening a [m], flow-gain ratio r [-] and width² q² [m²].

    With a stated null leakage ``gains.ql`` > 0 SQ's stand reads it with the cross-port leak it
    is read with, ``gains.ql_clk``: with none the four edges at null, each at Δp = PSR_nom/2,
    pass it, ql = 2·K·a·φ(PSR_nom/2); with one a is the root of SQ's own blocked-port leakage
    peak over the null region with that leak (:func:`blocked_leakage_peak`) = ql. The null
    pressure gain GP = PSR_nom·r/a gives r; and q = :data:`NULL_WIDTH`·a. With ``gains.ql`` = 0
    the null band is that of the pressure gain alone: a = xSS = PSR_nom/GP, r = 1 (D(xS) = xS).
    The laps of the valve's HF geometry (an under-lap: land wear) reach the band three times:
    through ``gains.ql``, which analytic gains read on the lapped geometry; through GP, which is
    ``gains.gp`` times :func:`lap_gain_ratio` (1 for a zero-lap geometry); and through the
    under-lap u (:func:`null_underlap`) the opening edges keep beyond the band, whose share
    u/q of the null slope D'(0) = r + u/q is taken from r (r = GP·a/PSR_nom − u/q).
    The band depends on ``gains.clk`` not at all: a leak beyond the rated one (a leakage fault)
    only adds CLk·P12 to the fixed edges.

    Raises
    ------
    ParameterError
        When r reaches :data:`R_MAX` (a pressure gain above what square-root edges with this
        leakage can give), naming gains.gp and gains.ql.

    Warns
    -----
    InputWarning
        When the rated leak alone passes more than ql through SQ's open edges (its stand then
        reads more than the valve's), naming gains.ql_clk and gains.ql.
    """
    from ..params import ParameterError

    g = valve.gains
    ratio = lap_gain_ratio(valve)
    u = null_underlap(valve)
    k, dp0, s0 = orifice_constants(valve)
    psr = valve.supply.psr_nom
    a, r, q2 = null_band(g.gp, g.xss, g.ql, psr, k, dp0, s0, -1.0, ratio, u)
    if g.ql <= 0.0:
        return a, r, q2
    if g.ql_clk > 0.0:
        a, why = _opening_for_leakage(k, dp0, float(psr), float(g.gp * ratio), float(g.ql),
                                      float(g.ql_clk), _null_span(valve), a,
                                      _edges_null_leakage(valve), u)
        if why:
            import warnings

            from ..params import InputWarning

            warnings.warn(why, InputWarning, stacklevel=2)
        a, r, q2 = null_band(g.gp, g.xss, g.ql, psr, k, dp0, s0, a, ratio, u)
    if not 0.0 < r:
        raise ParameterError(
            f"model SQ cannot have the under-lap u = {u:g} m of hf.lap_* = "
            f"{valve.geometry.laps} m with gains.gp = {g.gp * ratio:g} Pa/m and gains.ql = "
            f"{g.ql:g} m^3/s: its null flow-gain ratio r = GP·a/PSR_nom − u/q = {r:.3g} must "
            f"be positive (a = {a:.3g} m); use model HF")
    if not r < R_MAX:
        raise ParameterError(
            f"model SQ cannot have gains.gp = {g.gp:g} Pa/m with gains.ql = {g.ql:g} m^3/s: "
            f"its null flow-gain ratio r = GP·a/PSR_nom = {r:.3g} must stay below {R_MAX:g} "
            f"(a = {a:.3g} m, the null opening that passes ql); lower gains.gp or raise "
            f"gains.ql (gains.ql = 0: the null band of GP alone)")
    return a, r, q2


def null_band(gp, xss, ql, psr_nom, k, dp0, s0, a, ratio, u):
    """The null band (opening a [m], flow-gain ratio r [-], width² q² [m²]) of plain floats
    (:func:`null_constants` and the native export call it): with ``ql`` [m^3/s] <= 0 that of
    the pressure gain alone (a = ``xss``/``ratio`` [m], r = 1); otherwise
    r = GP·a/PSR_nom − u/q (:func:`_flow_gain_ratio`, GP = ``gp``·``ratio``) and
    q = :data:`NULL_WIDTH`·a with the opening ``a`` [m] given, or for ``a`` <= 0 the one whose
    four edges at null, each at Δp = PSR_nom/2, pass ``ql`` (no cross-port leak on the stand).
    ``gp`` [Pa/m], ``psr_nom`` [Pa], ``k``, ``dp0``, ``s0``: :func:`orifice_terms`; ``ratio``
    [-]: :func:`lap_gain_ratio`; ``u`` [m]: :func:`null_underlap`."""
    if ql <= 0.0:
        x = xss / ratio
        return x, 1.0, x * x
    if not a > 0.0:
        a = ql / (2.0 * k * (math.sqrt(0.5 * psr_nom + dp0) - s0))
    q = NULL_WIDTH * a
    return a, _flow_gain_ratio(gp * ratio, a, psr_nom, u), q * q


def lap_gain_ratio(valve) -> float:
    """GP of the valve's HF geometry over GP of the same geometry with zero laps [-] (both
    :func:`~servovalve.valves.hf.null_pressure_gain`, the cross-port leak left out): how far
    the laps move the null pressure gain from the critical-centre gains.gp. 1 for zero laps.

    An under-lap shorter than the null band of the radial clearance raises it (the four edges
    open at null are turbulent orifices, steeper than the clearance's laminar band)."""
    geo = valve.geometry
    if not any(geo.laps):
        return 1.0
    return _lap_gain_ratio(geo.replace(clk=0.0), valve.fluid, valve.supply)


@functools.lru_cache(maxsize=256)
def _lap_gain_ratio(geo, fluid, supply) -> float:
    from ..valves.hf import hf_args, null_pressure_gain

    ratio, ok = lap_ratio_of(hf_args(geo, fluid), float(supply.pr), float(supply.psr_nom))
    if not ok:  # the static solution at null did not converge: null_pressure_gain names it
        zero = geo.replace(lap_s1=0.0, lap_1r=0.0, lap_s2=0.0, lap_2r=0.0)
        null_pressure_gain(geo, fluid, supply)
        null_pressure_gain(zero, fluid, supply)
    return ratio


def lap_ratio_of(args, pr, psr_nom):
    """(:func:`lap_gain_ratio` [-], converged) of plain floats: ``args`` the HF valve's
    ``hf_args`` (its cross-port leak left out here), return ``pr`` and nominal supply
    ``psr_nom`` [Pa] (:func:`~servovalve.valves.hf.null_pressure_gain_of` of the geometry and
    of the same geometry with zero laps). The native export compiles it."""
    if args[6] == 0.0 and args[7] == 0.0 and args[8] == 0.0 and args[9] == 0.0:
        return 1.0, True
    lapped = (args[0], args[1], args[2], args[3], args[4], args[5], args[6], args[7], args[8],
              args[9], 0.0, args[11])
    zero = (args[0], args[1], args[2], args[3], args[4], args[5], 0.0, 0.0, 0.0, 0.0, 0.0,
            args[11])
    g1, ok1 = null_pressure_gain_of(lapped, pr, psr_nom)
    g0, ok0 = null_pressure_gain_of(zero, pr, psr_nom)
    return g1 / g0, ok1 and ok0


def null_underlap(valve) -> float:
    """Under-lap u [m] of the opening edges: the mean of the HF geometry's four laps with its
    sign turned, 0 for an overlapped or zero-lap geometry. An under-lapped edge opens
    ``|xS| + u`` beyond null (hf.lap_k -> −u), which SQ's :func:`null_displacement` keeps."""
    return underlap_of(*valve.geometry.laps)


def underlap_of(lap_s1, lap_1r, lap_s2, lap_2r):
    """:func:`null_underlap` [m] of the four laps [m], plain floats (the native export
    compiles it)."""
    u = -(lap_s1 + lap_1r + lap_s2 + lap_2r) / 4.0
    return u if u > 0.0 else 0.0


def _flow_gain_ratio(gp: float, a: float, psr: float, u: float) -> float:
    """r [-] whose null slope D'(0) = r + u/q gives the null pressure gain GP = PSR·D'(0)/a."""
    return gp * a / psr - (u / (NULL_WIDTH * a) if u > 0.0 else 0.0)


def _null_span(valve) -> float:
    """Half-width [m] of the null region the stand reads the leakage peak in (the valve's HF
    geometry's, :func:`~servovalve.valves.hf.null_region_span`)."""
    from ..valves.hf import hf_args, null_region_span

    return null_region_span(hf_args(valve.geometry, valve.fluid))


def blocked_leakage_peak(valve, a: float, r: float, q2: float, clk: float | None = None,
                         u: float | None = None) -> float:
    """Peak [m^3/s] of SQ's supply-to-return flow with the control ports blocked over the null
    region, as the stand reads it (:func:`~servovalve.valves.hf.leakage_peak`), for the null
    band (``a``, ``r``, ``q2``), the cross-port leak ``clk`` [m^3/(s Pa)] (default
    ``gains.clk``, the valve's leak) and the under-lap ``u`` [m] (default
    :func:`null_underlap`)."""
    k, dp0, _s0 = orifice_constants(valve)
    clk = float(valve.gains.clk) if clk is None else float(clk)
    u = null_underlap(valve) if u is None else float(u)
    return _leakage_peak(k, dp0, float(valve.supply.psr_nom), a, r, q2, clk, _null_span(valve),
                         u)


def _leakage_peak(k, dp0, psr, a, r, q2, clk, span, u=0.0) -> float:
    from ..valves.hf import leakage_peak

    return leakage_peak(lambda x: _blocked_leak(x, psr, k, dp0, a, r, q2, clk, u), span)


@functools.lru_cache(maxsize=256)
def _opening_for_leakage(k: float, dp0: float, psr: float, gp: float, ql: float, clk: float,
                         span: float, a0: float, q_edges: float, u: float = 0.0
                         ) -> tuple[float, str]:
    """SQ's null opening a [m] whose blocked-port leakage peak with the cross-port leak ``clk``
    is ``ql``, and a warning ('' if none); ``a0`` is the opening without the leak (an upper
    bound: the leak adds flow), ``q_edges`` the valve's edges' own null leakage [m^3/s].
    Cached: a valve's band is solved once, whatever runs on it."""
    from scipy.optimize import brentq

    def excess(a):
        return _leakage_peak(k, dp0, psr, a, _flow_gain_ratio(gp, a, psr, u),
                             (NULL_WIDTH * a) ** 2, clk, span, u) - ql

    lo = 1e-6 * a0
    e_lo = excess(lo)
    if e_lo >= 0.0:
        # the reading is the cross-port leak's tare at the null region's edge, which the null
        # band hardly changes: the band is then the one whose edges pass the valve's edges'
        # own null leakage (the leak left out), as far as the reading allows
        a_t = min(a0, a0 * q_edges / ql)
        if e_lo >= TARE_RTOL * ql:
            return a_t, (
                f"model SQ: with gains.ql_clk = {clk:g} m^3/(s Pa) the cross-port leak alone "
                f"passes {e_lo + ql:.4g} m^3/s through SQ's open edges on the stand, "
                f"{100 * e_lo / ql:.3g} % above gains.ql = {ql:.4g} m^3/s (the valve's "
                f"reading, whose edges pass less): SQ's null band is the valve edges' own, and "
                f"its stand reads {excess(a_t) + ql:.4g} m^3/s")
        if excess(a_t) > TARE_RTOL * ql:
            a_t = brentq(lambda a: excess(a) - TARE_RTOL * ql, lo, a_t, xtol=1e-12 * a0,
                         rtol=1e-13, maxiter=200)
        return a_t, ""
    if excess(a0) <= 0.0:
        return a0, ""
    return brentq(excess, lo, a0, xtol=1e-12 * a0, rtol=1e-13, maxiter=200), ""


def _edges_null_leakage(valve) -> float:
    """The null leakage [m^3/s] of the valve's HF edges alone, the cross-port leak left out
    (:func:`~servovalve.valves.hf.null_leakage` of the geometry with CLk = 0)."""
    from ..valves.hf import null_leakage

    return null_leakage(valve.geometry.replace(clk=0.0), valve.fluid, valve.supply)


@njit(cache=True, error_model="numpy")
def _blocked_port(q, hi_, ho, psr, k, dp0, s0):
    """Pressure above return [Pa] of a blocked SQ port delivering ``q`` [m^3/s] into the
    cross-port leak through edges of openings ``hi_`` (from supply) and ``ho`` (to return):
    bisection over [0, PSR] to rounding (the balance is decreasing in the pressure)."""
    lo, hi = 0.0, psr
    for _ in range(200):
        m = 0.5 * (lo + hi)
        if m <= lo or m >= hi:
            break
        if k * (hi_ * orifice_phi(psr - m, dp0, s0) - ho * orifice_phi(m, dp0, s0)) > q:
            lo = m
        else:
            hi = m
    return 0.5 * (lo + hi)


@njit(cache=True, error_model="numpy")
def _blocked_leak(xs, psr, k, dp0, a, r, q2, clk, u):
    """SQ's supply-to-return flow [m^3/s] at ``xs`` with the ports blocked and the leak
    q_L = clk·(P1 − P2) from port 1 to port 2 (root of the increasing q − clk·(P1(q) − P2(q)),
    bisected between 0 and clk·(P1(0) − P2(0)))."""
    s0 = math.sqrt(dp0)
    d = null_displacement(xs, r, q2, u)
    so = math.sqrt(d * d + 4.0 * a * a)
    hp, hm = 0.5 * (so + d), 0.5 * (so - d)
    p1 = _blocked_port(0.0, hp, hm, psr, k, dp0, s0)
    p2 = _blocked_port(0.0, hm, hp, psr, k, dp0, s0)
    lo, hi = min(0.0, clk * (p1 - p2)), max(0.0, clk * (p1 - p2))
    for _ in range(200):
        m = 0.5 * (lo + hi)
        if m <= lo or m >= hi:
            break
        if m - clk * (_blocked_port(m, hp, hm, psr, k, dp0, s0)
                      - _blocked_port(-m, hm, hp, psr, k, dp0, s0)) < 0.0:
            lo = m
        else:
            hi = m
    ql = 0.5 * (lo + hi)
    p1 = _blocked_port(ql, hp, hm, psr, k, dp0, s0)
    p2 = _blocked_port(-ql, hm, hp, psr, k, dp0, s0)
    return k * (hp * orifice_phi(psr - p1, dp0, s0) + hm * orifice_phi(psr - p2, dp0, s0))


@njit(cache=True, inline="always")
def null_displacement(xs, r, q2, u=0.0):
    """D(xS) = xS·(xS² + r·q²)/(xS² + q²) + u·xS/sqrt(xS² + q²) [m]: the spool displacement
    the edges' openings see, with the null band's flow gain (D'(0) = r + u/q) returning to GQ
    beyond |xS| ≈ q, where the opening edge is ahead of the spool by the under-lap u."""
    x2 = xs * xs
    d = xs * (x2 + r * q2) / (x2 + q2)
    if u > 0.0:
        d += u * xs / math.sqrt(x2 + q2)
    return d


def null_displacement_slope(xs: float, r: float, q2: float, u: float = 0.0) -> float:
    """dD/dxS [-] of :func:`null_displacement`:
    (xS⁴ + (3 − r)·q²·xS² + r·q⁴)/(xS² + q²)² + u·q²/(xS² + q²)^1.5, > 0 for 0 < r < 9 and
    u >= 0."""
    x2 = xs * xs
    d = (x2 * x2 + (3.0 - r) * q2 * x2 + r * q2 * q2) / (x2 + q2) ** 2
    if u > 0.0:
        d += u * q2 / (x2 + q2) ** 1.5
    return d


#: the kernel parameters of SQ (layout names) that :func:`packed_values` computes
PACKED = ("sq_k", "sq_dp0", "sq_s0", "sq_a", "sq_r", "sq_q2", "sq_u")
_I_SQ_A = _layout.I.sq_a


def packed_values(valve) -> dict[str, float]:
    """SQ's kernel parameters by layout name: :func:`orifice_constants`,
    :func:`null_constants` and :func:`null_underlap`."""
    return dict(zip(PACKED, (*orifice_constants(valve), *null_constants(valve),
                             null_underlap(valve)), strict=True))


def orifice_constants(valve) -> tuple[float, float, float]:
    """The orifice constants of SQ, written once: K = GQ·sqrt(2/PSR_nom) [m^2/(s Pa^0.5)],
    Δp0 = DP0_REL·PSR_nom [Pa] and sqrt(Δp0) [Pa^0.5]."""
    return orifice_terms(valve.gains.gq, valve.supply.psr_nom)


def orifice_terms(gq, psr_nom):
    """(K [m^2/(s Pa^0.5)], Δp0 [Pa], sqrt(Δp0) [Pa^0.5]) of plain floats: flow gain ``gq``
    [m^2/s], nominal supply ``psr_nom`` [Pa] (:func:`orifice_constants`; the native export
    compiles it)."""
    dp0 = DP0_REL * psr_nom
    return gq * math.sqrt(2.0 / psr_nom), dp0, math.sqrt(dp0)


@njit(cache=True, inline="always")
def opening_root(xs, xss):
    """s = sqrt(xS² + 4 xSS²) [m], with which h± = (s ± xS)/2."""
    return math.sqrt(xs * xs + 4.0 * xss * xss)


@njit(cache=True, inline="always")
def openings(xs, xss):
    """Effective openings (h₊, h₋) [m] of the edges opened and closed by ``xs`` [m]."""
    s = opening_root(xs, xss)
    return 0.5 * (s + xs), 0.5 * (s - xs)


@njit(cache=True, inline="always")
def orifice_phi(dp, dp0, s0):
    """φ(Δp) = sgn(Δp)·(sqrt(|Δp| + Δp0) − sqrt(Δp0)) [Pa^0.5] of one edge (``s0`` = sqrt(Δp0));
    the bench's step computes the same with its square roots hoisted."""
    return math.sqrt(dp + dp0) - s0 if dp >= 0.0 else s0 - math.sqrt(-dp + dp0)


@njit(cache=True, inline="always")
def port_terms(xs, x1, x2, ps, pr, k, dp0, s0, a, r, q2, u=0.0):
    """Net valve flows into ports 1 and 2 and their conductances, the SQ law of one step.

    Parameters
    ----------
    xs : float
        Spool position [m].
    x1, x2 : float
        Port pressures [Pa].
    ps, pr : float
        Supply and return pressures [Pa].
    k, dp0, s0 : float
        K [m^2/(s Pa^0.5)], Δp0 [Pa] and sqrt(Δp0) [Pa^0.5].
    a, r, q2 : float
        The null band (:func:`null_constants`): opening [m], flow-gain ratio [-], width² [m²].
    u : float
        Under-lap of the opening edges [m] (:func:`null_underlap`).

    Returns
    -------
    f1, n1, s1, f2, n2, s2 : float
        f1 = Q_S1 − Q_1R, f2 = Q_S2 − Q_2R [m^3/s] and −∂f_i/∂P_i = n_i/s_i [m^3/(s Pa)].

    With s = sqrt(|Δp| + Δp0) per edge, φ = sgn(Δp)·(s − sqrt(Δp0)) needs no division and
    φ' = 1/(2s); each port's two conductances are passed over their common denominator
    s_S·s_R, so the whole step has one division (the 2×2 solve) besides the chambers'.
    """
    # the four square roots need only the pressures: computed while the spool is updated
    da, db, dc, dd = ps - x1, x1 - pr, ps - x2, x2 - pr
    sa = math.sqrt(abs(da) + dp0)
    sb = math.sqrt(abs(db) + dp0)
    sc = math.sqrt(abs(dc) + dp0)
    sd = math.sqrt(abs(dd) + dp0)
    # with K h± = (K/2)(s ± D), s = sqrt(D² + 4a²) (:func:`openings`), every edge term is
    # s·P + D·Q with P, Q from the pressures alone: the spool position, which arrives last,
    # then takes one multiply-add to reach each port's flow and conductance
    xs = null_displacement(xs, r, q2, u)
    so = opening_root(xs, a)
    kh = 0.5 * k
    pa, pb = math.copysign(sa - s0, da), math.copysign(sb - s0, db)
    pc, pd = math.copysign(sc - s0, dc), math.copysign(sd - s0, dd)
    f1 = so * (kh * (pa - pb)) + xs * (kh * (pa + pb))  # K h+ φa − K h− φb (xs: D)
    f2 = so * (kh * (pc - pd)) - xs * (kh * (pc + pd))  # K h− φc − K h+ φd
    n1 = so * (0.5 * kh * (sb + sa)) + xs * (0.5 * kh * (sb - sa))  # (K h+ sb + K h− sa)/2
    n2 = so * (0.5 * kh * (sd + sc)) + xs * (0.5 * kh * (sc - sd))  # (K h− sd + K h+ sc)/2
    return f1, n1, sa * sb, f2, n2, sc * sd


@njit(cache=True, inline="always")
def linearize(c, xs, psr, xj, z, zi, v_est):
    """Piston force (a − b·v')/d [N] (:func:`~servovalve.formulations.ports.linearize`) with
    the ports' flows and conductances of :func:`port_terms`."""
    pr = prm(c, "pr")
    f1, n1, s1, f2, n2, s2 = port_terms(xs, zi[0], zi[1], pr + psr, pr, prm(c, "sq_k"),
                                        prm(c, "sq_dp0"), prm(c, "sq_s0"), prm(c, "sq_a"),
                                        prm(c, "sq_r"), prm(c, "sq_q2"), prm(c, "sq_u"))
    return _ports.linearize(c, prm(c, "clk"), f1, n1, s1, f2, n2, s2, xj, z, zi, v_est)


@njit(cache=True, inline="always")
def linearize_line(c, xs, psr, xj, z, zi, v_est, zl):
    """:func:`linearize` with lines between the ports and the chambers (:mod:`.line`)."""
    pr = prm(c, "pr")
    f1, n1, s1, f2, n2, s2 = port_terms(xs, zi[0], zi[1], pr + psr, pr, prm(c, "sq_k"),
                                        prm(c, "sq_dp0"), prm(c, "sq_s0"), prm(c, "sq_a"),
                                        prm(c, "sq_r"), prm(c, "sq_q2"), prm(c, "sq_u"))
    return _line.linearize(c, prm(c, "clk"), f1, n1, s1, f2, n2, s2, xj, z, zi, v_est, zl)


@njit(cache=True, inline="always")
def finish_line(c, aux, v, xs, psr, xj, z, zi, zl):
    """:func:`finish` with lines (:mod:`.line`)."""
    return _line.finish(c, aux, v, xj, z, zl)


@njit(cache=True, inline="always")
def finish(c, aux, v, xs, psr, xj, z, zi):
    """Linearly implicit Euler, as HF's default scheme (no residual)."""
    return _ports.finish(c, aux, v, xj, z)


# --------------------------------------------------------------------------------------------
# Static solution (characteristic maps, initial state); numpy, vectorised
# --------------------------------------------------------------------------------------------

_BISECT = 200  # halvings of a 2e13 Pa bracket: far below one rounding step of any pressure


def _phi_np(dp, dp0):
    return np.sign(dp) * (np.sqrt(np.abs(dp) + dp0) - math.sqrt(dp0))


def _port(q, h_in, h_out, ps, pr, k, dp0):
    """Pressure [Pa] of a port delivering outflow ``q`` through edges of openings ``h_in``
    (from supply) and ``h_out`` (to return): the root of k·(h_in φ(PS − p) − h_out φ(p − PR)) = q,
    strictly decreasing in p, by bisection."""
    lo = np.full(np.shape(q), -1e13)
    hi = np.full(np.shape(q), 1e13)
    for _ in range(_BISECT):
        mid = 0.5 * (lo + hi)
        if np.all((mid == lo) | (mid == hi)):  # every bracket at rounding: halving changes nothing
            break
        f = k * (h_in * _phi_np(ps - mid, dp0) - h_out * _phi_np(mid - pr, dp0)) - q
        up = f > 0.0
        lo = np.where(up, mid, lo)
        hi = np.where(up, hi, mid)
    return 0.5 * (lo + hi)


def static_ports(xs, qj, psr, valve):
    """Steady port pressures (P1, P2) [Pa] of SQ at spool position ``xs`` [m], regulated flow
    ``qj`` [m^3/s] and supply ``psr`` [Pa] (broadcast arrays), with the cross-port leak, not yet
    clipped at the floor."""
    g, sup = valve.gains, valve.supply
    k, dp0, _s0 = orifice_constants(valve)
    xs, qj, psr = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (xs, qj, psr)))
    a, r, q2 = null_constants(valve)
    d = xs * (xs * xs + r * q2) / (xs * xs + q2)
    u = null_underlap(valve)
    if u > 0.0:
        d = d + u * xs / np.sqrt(xs * xs + q2)
    hp, hm = openings_np(d, a)
    pr = sup.pr
    ps = pr + psr

    def ports(ql):
        return (_port(qj + ql, hp, hm, ps, pr, k, dp0), _port(-qj - ql, hm, hp, ps, pr, k, dp0))

    p1, p2 = ports(0.0)
    if g.clk > 0.0:
        # leak flow q_L = CLk·P12(q_L): g(q) = q − CLk·P12(q) is strictly increasing, with its
        # root between 0 and CLk·P12(0)
        a = np.zeros(xs.shape)
        b = g.clk * (p1 - p2)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        for _ in range(_BISECT // 2):
            mid = 0.5 * (lo + hi)
            if np.all((mid == lo) | (mid == hi)):
                break
            m1, m2 = ports(mid)
            up = mid - g.clk * (m1 - m2) < 0.0
            lo = np.where(up, mid, lo)
            hi = np.where(up, hi, mid)
        p1, p2 = ports(0.5 * (lo + hi))
    return p1, p2


def openings_np(xs, xss):
    """:func:`openings` over arrays (``xs``: the displacement D of :func:`null_displacement`)."""
    s = np.sqrt(xs * xs + 4.0 * xss * xss)
    return 0.5 * (s + xs), 0.5 * (s - xs)


def steady_p12(model, valve, xs, qj, psr):
    """Steady P12 [Pa] and flags (0 ok, 1 a port at the cavitation floor, clipped there)."""
    p1, p2 = static_ports(xs, qj, psr, valve)
    pc = valve.fluid.p_cav
    flag = ((p1 < pc) | (p2 < pc)).astype(np.int8)
    return np.maximum(p1, pc) - np.maximum(p2, pc), flag


def initial_slots(valve, xs0: float, psr0: float) -> dict[str, float]:
    """Port pressures at rest: the static solution at zero flow (:func:`native_rest_packed`,
    which the native export compiles)."""
    vals = tuple(float(v) for v in packed_values(valve).values())
    p1, p2, _ok = native_rest_packed(float(xs0), float(psr0), float(valve.supply.pr), vals,
                                     float(valve.gains.clk))
    return {"p1": p1, "p2": p2}


def _phi_f(dp, dp0):
    """:func:`_phi_np` of one float (the same operations, so the same rounding)."""
    s = 1.0 if dp > 0.0 else -1.0 if dp < 0.0 else 0.0
    return s * (math.sqrt(abs(dp) + dp0) - math.sqrt(dp0))


def _port_f(q, h_in, h_out, ps, pr, k, dp0):
    """:func:`_port` of one float."""
    lo, hi = -1e13, 1e13
    for _ in range(_BISECT):
        mid = 0.5 * (lo + hi)
        if mid == lo or mid == hi:
            break
        if k * (h_in * _phi_f(ps - mid, dp0) - h_out * _phi_f(mid - pr, dp0)) - q > 0.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def native_rest_packed(xs0, psr0, pr, vals, clk):
    """(P1, P2 [Pa], True) at rest of plain floats: :func:`static_ports` at zero flow, spool
    at ``xs0`` [m], supply ``psr0`` [Pa] over return ``pr`` [Pa], ``vals`` SQ's packed values
    (:data:`PACKED` order), cross-port leak ``clk`` [m^3/(s Pa)]. :func:`initial_slots` calls
    it and the native export compiles it."""
    k, dp0, a, r, q2, u = vals[0], vals[1], vals[3], vals[4], vals[5], vals[6]
    d = xs0 * (xs0 * xs0 + r * q2) / (xs0 * xs0 + q2)
    if u > 0.0:
        d = d + u * xs0 / math.sqrt(xs0 * xs0 + q2)
    so = math.sqrt(d * d + 4.0 * a * a)
    hp, hm = 0.5 * (so + d), 0.5 * (so - d)
    ps = pr + psr0
    p1 = _port_f(0.0 + 0.0, hp, hm, ps, pr, k, dp0)
    p2 = _port_f(-0.0 - 0.0, hm, hp, ps, pr, k, dp0)
    if clk > 0.0:
        b = clk * (p1 - p2)
        lo, hi = min(0.0, b), max(0.0, b)
        for _ in range(_BISECT // 2):
            mid = 0.5 * (lo + hi)
            if mid == lo or mid == hi:
                break
            m1 = _port_f(0.0 + mid, hp, hm, ps, pr, k, dp0)
            m2 = _port_f(-0.0 - mid, hm, hp, ps, pr, k, dp0)
            if mid - clk * (m1 - m2) < 0.0:
                lo = mid
            else:
                hi = mid
        ql = 0.5 * (lo + hi)
        p1 = _port_f(0.0 + ql, hp, hm, ps, pr, k, dp0)
        p2 = _port_f(-0.0 - ql, hm, hp, ps, pr, k, dp0)
    return p1, p2, True


def native_packed(c, gp, gq, xss, ql, ql_clk, psr_nom, pr, args):
    """SQ's packed values (:data:`PACKED` order) of plain floats and a code: 0 derived, 1 the
    null flow-gain ratio leaves (0, :data:`R_MAX`) (:func:`null_constants` refuses it), 2 the
    null opening is the export's (read from its packed values ``c``): with ``ql_clk`` > 0 it is
    the root of the stand's reading (:func:`_opening_for_leakage`), which the export does not
    compile; 3 the HF static solution at null of :func:`lap_ratio_of` did not converge.
    ``pr`` [Pa] the return pressure, ``args`` the HF valve's ``hf_args`` (its laps: the lap
    ratio and the under-lap). The native export compiles it."""
    k, dp0, s0 = orifice_terms(gq, psr_nom)
    ratio, ok = lap_ratio_of(args, pr, psr_nom)
    u = underlap_of(args[6], args[7], args[8], args[9])
    code = 0 if ok else 3
    a = -1.0
    if code == 0 and ql > 0.0 and ql_clk > 0.0:
        a = c[_I_SQ_A]
        code = 2
    a, r, q2 = null_band(gp, xss, ql, psr_nom, k, dp0, s0, a, ratio, u)
    if code == 0 and not (0.0 < r and r < R_MAX):
        code = 1
    return (k, dp0, s0, a, r, q2, u), code


# --------------------------------------------------------------------------------------------
# Hooks of the features (see servovalve.formulations); Python, numpy
# --------------------------------------------------------------------------------------------

# delegated to the implementations shared by the formulations with port pressures
guard_pressure = _flow.guard_pressure  # the water hammer of every compressible model
guard_law = _flow.guard_law
#: Scenario parameters the native export lets a user tune besides the bench's own
#: (servovalve.native.derive): the gains, the return pressure, the cavitation floor. The
#: orifice constants and the null band come from :func:`native_packed` (with a cross-port
#: leak on the stand, gains.ql_clk > 0, the band's opening is the export's), the port pressures
#: at rest from :func:`native_rest_packed`.
NATIVE_TUNABLE = ("gains.gp", "gains.gq", "gains.clk", "gains.pvap", "gains.psr_nom",
                  "gains.ql", "gains.ql_clk", "fluid.p_cav", "supply.pr")
#: Tunable besides where the scenario sets the gain named itself (gains.ql: analytic gains
#: read it on the HF valve as the stand does, a search the export does not compile): the HF
#: geometry and the oil its lap ratio (HF's static solve at null, compiled), its under-lap and
#: the analytic gains read
NATIVE_TUNABLE_GIVEN = {"gains.ql": ("hf.w", "hf.c_r", "hf.cd", "hf.lap_s1", "hf.lap_1r",
                                     "hf.lap_s2", "hf.lap_2r", "hf.clk", "fluid.rho",
                                     "fluid.mu", "fluid.re_cr")}
native_rest_p12 = None
#: the plain-float functions :func:`native_packed` and :func:`native_rest_packed` call (the
#: native export registers them with numba)
NATIVE_HELPERS = ("orifice_terms", "null_band", "_flow_gain_ratio", "lap_ratio_of",
                  "underlap_of", "_phi_f", "_port_f")
LINEAR_OUTPUTS = _ports.LINEAR_OUTPUTS
PROGPY_OUTPUTS = _ports.PROGPY_OUTPUTS
PROGPY_SLOTS = _ports.PROGPY_SLOTS
VALVE_FMU_INPUTS = _ports.VALVE_FMU_INPUTS
VALVE_FMU_OUTPUTS = _ports.VALVE_FMU_OUTPUTS
flow_at_p12 = _ports.flow_at_p12
linear_rows = _ports.linear_rows
#: the plant with lines between the ports and the chambers (servovalve.linear)
linear_line_rows = _line.linear_rows
no_load_kq = _ports.no_load_kq
operating_p12 = _ports.operating_p12
rig_caveat = _ports.rig_caveat

REFUSALS = {
    "fit": ("model {model} (sq formulation) has no gains to fit to the HF map: fit a "
            "pressure-formulation model or C5q"),
    "p12_sweep": ("model {model} is a sq-formulation model: sweep qj, not p12 (only "
                  "flow-formulation models take P12 as input)"),
}


@njit(cache=True, inline="always")
def edge_flows(xs, p1, p2, ps, pr, a):
    """Edge flows (S1, 1R, S2, 2R) [m^3/s] of the SQ orifices, ``a`` = (K, null opening,
    Δp0, r, q², u) (:func:`edge_args`)."""
    k, na, dp0 = a[0], a[1], a[2]
    hp, hm = openings(null_displacement(xs, a[3], a[4], a[5]), na)
    sd = math.sqrt(dp0)
    return (k * hp * orifice_phi(ps - p1, dp0, sd), k * hm * orifice_phi(p1 - pr, dp0, sd),
            k * hm * orifice_phi(ps - p2, dp0, sd), k * hp * orifice_phi(p2 - pr, dp0, sd))


def edge_args(valve):
    """((K, a, Δp0, r, q², u) for :func:`edge_flows`, cross-port leak CLk [m^3/(s Pa)])."""
    k, dp0, _s0 = orifice_constants(valve)
    a, r, q2 = null_constants(valve)
    return np.array([k, a, dp0, r, q2, null_underlap(valve)]), float(valve.gains.clk)


def orifice_dphi(dp: float, dp0: float) -> float:
    """dφ/dΔp = 1/(2·sqrt(|Δp| + Δp0)) [Pa^-0.5] of :func:`orifice_phi`."""
    return 0.5 / math.sqrt(abs(dp) + dp0)


def port_partials(xs: float, p1: float, p2: float, ps: float, pr: float, valve
                  ) -> dict[str, float]:
    """Partials of the net flows into the ports of :func:`port_terms` (SI): their
    conductances −∂f_i/∂P_i = n_i/s_i are :func:`port_terms`' own; ∂/∂xS from the openings'
    slopes dh±/dxS = (D/s ± 1)/2·dD/dxS; ∂/∂PS from :func:`orifice_dphi`; and ``clk``."""
    k, dp0, s0 = orifice_constants(valve)
    a, r, q2 = null_constants(valve)
    u = null_underlap(valve)
    _f1, n1, s1, _f2, n2, s2 = port_terms(xs, p1, p2, ps, pr, k, dp0, s0, a, r, q2, u)
    d = null_displacement(xs, r, q2, u)
    hp, hm = openings(d, a)
    so = opening_root(d, a)
    dd = null_displacement_slope(xs, r, q2, u)
    dhp, dhm = 0.5 * (d / so + 1.0) * dd, 0.5 * (d / so - 1.0) * dd
    f_s1, f_1r = orifice_phi(ps - p1, dp0, s0), orifice_phi(p1 - pr, dp0, s0)
    f_s2, f_2r = orifice_phi(ps - p2, dp0, s0), orifice_phi(p2 - pr, dp0, s0)
    return {"dq1_dxs": k * (f_s1 * dhp - f_1r * dhm), "dq1_dp1": -n1 / s1,
            "dq1_dps": k * hp * orifice_dphi(ps - p1, dp0),
            "dq2_dxs": k * (f_s2 * dhm - f_2r * dhp), "dq2_dp2": -n2 / s2,
            "dq2_dps": k * hm * orifice_dphi(ps - p2, dp0), "clk": valve.gains.clk}


def zero_flow_force(model, valve, jack, psr: float):
    """xs -> (A1·P1 − A2·P2 [N], P1, P2, flag 1 if a port is below the cavitation floor)."""
    from .ports import port_force

    def f(xs):
        p1, p2 = static_ports(xs, 0.0, psr, valve)
        p1, p2 = float(p1), float(p2)
        return port_force(jack, p1, p2, int(min(p1, p2) < valve.fluid.p_cav))
    return f


def valve_coefficients(model, valve, op):
    """Kq, Kc, Kpsr of the load flow from :func:`port_partials`."""
    from .ports import coefficients

    pr = valve.supply.pr
    d = port_partials(op.xs, op.p1, op.p2, pr + op.psr, pr, valve)
    return (*coefficients(d), f"analytic ({model.name} square-root orifice law; static port "
            "pressures from the library's static solver)", d)


def blocked_leakage(model, valve, xs, psr: float):
    """(Q_S1 + Q_S2 [m^3/s], P12 [Pa], flag 0) with the ports blocked (static solution)."""
    from .ports import leakage

    p1, p2 = static_ports(xs, 0.0, float(psr), valve)
    qs = leakage(model, valve, xs, psr, p1, p2)
    return qs, np.asarray(p1 - p2, dtype=float), np.zeros(xs.size, dtype=np.int8)


@njit(cache=True)
def valve_law(xs, u, g):
    """The valve FMU's law, compiled (the Python FMU and the native export call it): flows
    into the ports (q1, q2) [m^3/s] at spool position ``xs`` [m], cross-port leak 1 -> 2
    included; ``u`` = (p1, p2, psr, pr) [Pa] (``VALVE_FMU_INPUTS`` order), ``g`` =
    :func:`edge_args` (K, a, Δp0, r, q², u) then CLk (:func:`valve_law_args`)."""
    p1, p2, pr = u[0], u[1], u[3]
    q_s1, q_1r, q_s2, q_2r = edge_flows(xs, p1, p2, u[2] + pr, pr, g)
    q_l = g[6] * (p1 - p2)
    return q_s1 - q_1r - q_l, q_s2 - q_2r + q_l


def valve_law_values(code, gains, hfa, own):
    """The constants of :func:`valve_law` of plain floats: the edge-law arguments (K, a, Δp0,
    r, q², u) from ``own``, SQ's packed values (:data:`PACKED` order), then CLk = gains[3]
    [m^3/(s Pa)] of ``gains`` = (gp, gq, xss, clk, pvap). :func:`valve_law_args` calls it and
    the native valve export compiles it."""
    return (own[0], own[3], own[1], own[4], own[5], own[6], gains[3])


def valve_law_args(model, valve):
    """The constants of :func:`valve_law`: the edge-law arguments, then CLk [m^3/(s Pa)]."""
    own = packed_values(valve)
    return np.array(valve_law_values(model.code, valve.gains.kernel_args(), (),
                                     tuple(own[n] for n in PACKED)), dtype=float)


def valve_fmu_law(model, valve):
    """(xs, inputs) -> flows into the ports (:func:`valve_law`)."""
    from . import compiled_fmu_law

    return compiled_fmu_law(model, valve)
