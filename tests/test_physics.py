"""Physics checks of the EHA bench against independent references.

Every reference here is written in this file from the equations of docs/theory.md (continuity of
the chambers, Newton's law of the jack with set-valued dry friction, the HF edge law, the paper's
valve laws, the hydraulic natural frequency, the order of the time-stepping scheme), evaluated
with numpy on the *recorded* signals of a run; nothing is compared with a value measured from
the code. Tolerances follow from the physics or from floating-point rounding, as each test says.

Index convention of a run recorded at every step (record_dt = dt): row j is the state after
step j, which went from t_{j-1} to t_j = j dt with the inputs (Com, FR, PSR) at t_j, the spool
position XS[j] of the end of the step, the chamber volumes of the start of the step (XJ[j-1]) and
the backward-Euler unknowns P12[j] (or P1[j], P2[j]) and DXJ[j].
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

import servovalve.batch as batch_mod
from servovalve.batch import DEFAULT_FEATURES, features_from_result, simulate_batch
from servovalve.bench import SimulationError, default_scenario, simulate
from servovalve.bench import run as run_mod
from servovalve.bench.layout import I
from servovalve.valves import model_names

ALL = model_names()
PRESSURE_MODELS = ("linear", "A", "C1", "C2", "C3", "C5")
EPS = np.finfo(float).eps
#: HF tests also run an asymmetric jack (A1 != A2: a swapped area cannot hide) with a
#: port-to-port leak (CLk != 0: a wrong leak term cannot hide)
ASYM = {"jack": {"a2": 8e-4}, "hf": {"clk": 2e-12}}


def short(t_end: float = 0.3, **over):
    return default_scenario().updated(numerics={"t_end": t_end}, **over)


def every_step(model, sc, **kw):
    """A run recorded at every solver step."""
    return simulate(model, sc, record_dt=sc.numerics.dt if "dt" not in kw else kw["dt"], **kw)


# --------------------------------------------------------------------------------------------
# Independent references, written from docs/theory.md
# --------------------------------------------------------------------------------------------


def edge_resistances(h, geo, fl):
    """Laminar R_l [Pa s/m^3] and turbulent R_t [Pa s^2/m^6] of a metering edge (theory §5.2):
    A = w sqrt(max(h,0)^2 + c_r^2), R_t = rho/(2 Cd^2 A^2),
    R_l = 12 mu max(-h,0)/(w c_r^3) + Re_cr mu w/(4 Cd^2 A^2) (Re_cr floored at 1e-9)."""
    area2 = geo.w ** 2 * (np.maximum(h, 0.0) ** 2 + geo.c_r ** 2)
    rt = fl.rho / (2.0 * geo.cd ** 2 * area2)
    rl = (12.0 * fl.mu * np.maximum(-h, 0.0) / (geo.w * geo.c_r ** 3)
          + max(fl.re_cr, 1e-9) * fl.mu * geo.w / (4.0 * geo.cd ** 2 * area2))
    return rl, rt


def edge_flow(h, dp, geo, fl):
    """Flow [m^3/s] and conductance dQ/ddp [m^3/(s Pa)] of the series law dp = R_l Q + R_t Q|Q|."""
    rl, rt = edge_resistances(h, geo, fl)
    s = np.sqrt(rl * rl + 4.0 * rt * np.abs(dp))
    return 2.0 * dp / (rl + s), 1.0 / s


def hf_edges(xs, p1, p2, ps, pr, geo, fl):
    """(Q_S1, g_S1), (Q_1R, g_1R), (Q_S2, g_S2), (Q_2R, g_2R) at the given port pressures."""
    return (edge_flow(xs - geo.lap_s1, ps - p1, geo, fl),
            edge_flow(-xs - geo.lap_1r, p1 - pr, geo, fl),
            edge_flow(-xs - geo.lap_s2, ps - p2, geo, fl),
            edge_flow(xs - geo.lap_2r, p2 - pr, geo, fl))


def paper_p12(name, xs, qj, psr, g, xss):
    """P12 of a pressure model as the paper's Eqs. 2-8 print it (min for the max typo)."""
    gp, gq, clk, pvap = g["gp"], g["gq"], g["clk"], g["pvap"]
    gpq = gp / gq
    u = xs / xss * psr - gpq * qj
    lk = 1.0 + gpq * clk
    if name == "linear":
        return gp * (xs - qj / gq)
    if name == "A":
        return u / lk
    if name == "C1":
        return np.sign(u) * np.minimum(psr, np.abs(u)) / lk
    if name == "C2":
        return np.sign(u / lk) * np.minimum(psr, np.abs(u / lk))
    if name == "C3":
        return np.sign(u) * np.minimum(psr, np.abs(u)) / (
            1.0 + gpq * clk * xss / np.maximum(np.abs(xs), xss))
    if name == "C5":
        xst = xs - qj * gpq * xss / np.maximum(psr, pvap)
        return xst * psr / (np.maximum(np.abs(xs), xss) + gpq * clk * xss)
    raise KeyError(name)


def volumes(sc, xj, varcap=True):
    """Chamber volumes V1 = V0 + A1 XJ, V2 = V0 - A2 XJ [m^3]."""
    j = sc.jack
    x = xj if varcap else 0.0 * xj
    return j.v0 + j.a1 * x, j.v0 - j.a2 * x


def omega_h(sc, xj):
    """Hydraulic natural frequency sqrt(beta A^2 (1/V1 + 1/V2)/M) [rad/s] (theory §7.8)."""
    v1, v2 = volumes(sc, xj)
    return math.sqrt(sc.fluid.beta * sc.jack.a1 ** 2 * (1.0 / v1 + 1.0 / v2) / sc.jack.mass)


def load_friction(fr, s, j):
    """Load-dependent dry friction for motion in direction s (theory §7.5)."""
    return np.where(s * fr > 0.0, np.abs(fr) * (1.0 / j.eta_opp - 1.0),
                    np.abs(fr) * (1.0 / j.eta_aid - 1.0))


def extrema(t, y):
    """Times [s] of the local extrema of a sampled signal, refined by a parabola through the
    three samples around each (sub-sample accuracy; the period is ~300 samples)."""
    d = np.diff(y)
    k = np.flatnonzero(np.sign(d[1:]) * np.sign(d[:-1]) < 0) + 1
    y0, y1, y2 = y[k - 1], y[k], y[k + 1]
    den = y0 - 2.0 * y1 + y2
    off = np.where(den != 0.0, 0.5 * (y0 - y2) / np.where(den != 0.0, den, 1.0), 0.0)
    return t[k] + off * (t[1] - t[0])


def ringing(res, t0=0.2):
    """Frequency [Hz] of the P12 ringing right after the load step at ``t0`` and the mean XJ [m]
    over it. Dry friction sticks the jack after a few periods, so only the first two full
    periods are read: peak-to-peak and trough-to-trough (the slowly varying local mean of P12
    does not move an extremum of a ~340 Hz oscillation measurably)."""
    i0 = int(np.searchsorted(res.t, t0 + 1e-4))
    i1 = int(np.searchsorted(res.t, t0 + 0.02))
    te = extrema(res.t[i0:i1], res.P12[i0:i1])
    assert te.size >= 4, "no ringing after the load step"
    f = 0.5 * (1.0 / (te[2] - te[0]) + 1.0 / (te[3] - te[1]))
    w = (res.t >= te[0]) & (res.t <= te[3])
    return f, float(np.mean(res.XJ[w]))


# --------------------------------------------------------------------------------------------
# 1. Continuity of the chambers on the bench
# --------------------------------------------------------------------------------------------


def test_c5q_bench_obeys_continuity_and_its_flow_law():
    """QJ - AJ DXJ = C_h(XJ) dP12/dt with C_h = V1 V2/(beta (V1 + V2)), V1,2 = V0 +- AJ XJ (theory
    §4.3): backward Euler, so the backward difference of P12 and the volumes of the start of the
    step. QJ itself must be the C5q law [P* xS - P12 (max(|xS|, xSS) + GPQ CLk xSS)]/(GPQ xSS)
    (theory §4.2) at the recorded xS, P12, PSR. A leak (CLk = 2e-12, 8e-6 m^3/s at 4 MPa, 2 % of
    the slew flow) makes a wrong leakage term visible.

    Both identities hold to rounding: P12 ~ 2e7 Pa is known to 2e7 eps = 4e-9 Pa, so the
    difference quotient carries 2 * 4e-9 Pa * C_h/dt ~ 2e-17 m^3/s, 1e-13 of the 3e-4 m^3/s
    flows; the tolerance 1e-11 of the largest flow is 100 times that and 1e-6 of any 1 % change
    of beta, the volumes or the leak."""
    sc = default_scenario().updated(hf={"clk": 2e-12})
    r = every_step("C5q", sc)
    assert r.status.ok
    j, dt = sc.jack, r.dt
    v1, v2 = volumes(sc, r.XJ[:-1])
    ch = v1 * v2 / (sc.fluid.beta * (v1 + v2))
    q = r.QJ[1:]
    scale = np.max(np.abs(r.QJ))
    free = np.abs(r.XJ[1:]) < j.xj_max  # an end stop zeroes DXJ after the update
    lhs = (q - j.a1 * r.DXJ[1:])[free]
    rhs = (ch * np.diff(r.P12) / dt)[free]
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-11 * scale)
    g, xss = r.meta["gains"], r.meta["xss"]
    assert g["clk"] == 2e-12
    gpq = g["gp"] / g["gq"]
    qj = (np.maximum(r.PSR, g["pvap"]) * r.XS
          - r.P12 * (np.maximum(np.abs(r.XS), xss) + gpq * g["clk"] * xss)) / (gpq * xss)
    np.testing.assert_allclose(r.QJ[1:], qj[1:], rtol=0, atol=1e-12 * scale)


def _hf_port_terms(sc, r):
    """Per-step continuity terms of the HF ports from a run recorded at every step."""
    j, fl, geo = sc.jack, sc.fluid, sc.hf
    pr = sc.supply.pr
    v1, v2 = volumes(sc, r.XJ[:-1])
    p1o, p2o, p1, p2 = r.P1[:-1], r.P2[:-1], r.P1[1:], r.P2[1:]
    ps = pr + r.PSR[1:]
    xs, v = r.XS[1:], r.DXJ[1:]
    # the cavitation clip is not mass conserving (theory §5.7) and an end stop zeroes DXJ after
    # the update: those steps are not continuity steps
    pc = fl.p_cav
    ok = ((np.minimum(p1, p1o) > pc) & (np.minimum(p2, p2o) > pc)
          & (np.abs(r.XJ[1:]) < j.xj_max))
    return dict(v1=v1, v2=v2, p1o=p1o, p2o=p2o, p1=p1, p2=p2, ps=ps, pr=pr, xs=xs, v=v, ok=ok,
                ql=geo.clk * (p1 - p2), store1=v1 / fl.beta * (p1 - p1o) / r.dt,
                store2=v2 / fl.beta * (p2 - p2o) / r.dt)


@pytest.mark.parametrize("over", [{}, ASYM], ids=["paper", "asymmetric-leaky"])
def test_hf_newton_ports_obey_continuity_with_the_edge_law(over):
    """Backward Euler solved by Newton: per port, V/beta dP/dt = net inflow at the end of the
    step (theory §5.8), the edge flows computed here from the series law with the recorded xS,
    P1, P2; QJ is the port-1 valve flow Q_S1 - Q_1R.

    Tolerance: Newton stops when the port residual (in Pa) is below
    tol = 1e-8 (|PS| + |PR|) + 1e-3 Pa, i.e. a flow defect of tol V/(beta dt) (~1e-9 m^3/s,
    3e-6 of the flows); a 1 % change of Cd moves the open-edge flows by 1 %, 3000 times more."""
    sc = default_scenario().updated(**over)
    r = every_step("HF", sc, scheme="newton")
    assert r.status.ok  # every step converged
    geo, fl, j = sc.hf, sc.fluid, sc.jack
    k = _hf_port_terms(sc, r)
    (qs1, _), (q1r, _), (qs2, _), (q2r, _) = hf_edges(k["xs"], k["p1"], k["p2"], k["ps"],
                                                      k["pr"], geo, fl)
    scale = np.max(np.abs(r.QJ))
    ok = k["ok"]
    assert ok.mean() > 0.8
    np.testing.assert_allclose(r.QJ[1:][ok], (qs1 - q1r)[ok], rtol=0, atol=1e-12 * scale)
    tol_p = 1e-8 * (np.abs(k["ps"]) + abs(k["pr"])) + 1e-3
    d1 = k["store1"] - (r.QJ[1:] - j.a1 * k["v"] - k["ql"])
    d2 = k["store2"] - (qs2 - q2r + j.a2 * k["v"] + k["ql"])
    lim1 = tol_p * k["v1"] / (fl.beta * r.dt) * 1.01 + 1e-12 * scale
    lim2 = tol_p * k["v2"] / (fl.beta * r.dt) * 1.01 + 1e-12 * scale
    assert np.all(np.abs(d1[ok]) <= lim1[ok]), np.max(np.abs(d1[ok]) / lim1[ok])
    assert np.all(np.abs(d2[ok]) <= lim2[ok]), np.max(np.abs(d2[ok]) / lim2[ok])


@pytest.mark.parametrize("over", [{}, ASYM], ids=["paper", "asymmetric-leaky"])
def test_hf_linearly_implicit_ports_obey_continuity_with_linearised_edges(over):
    """The default scheme linearises each edge flow about the port pressure of the start of the
    step: Q(p') ~ Q(p) + dQ/dp (p' - p), with xS and PS of the end of the step. Per port,
    V/beta dP/dt = (linearised net valve inflow) -+ A DXJ -+ CLk P12' exactly, and QJ is the
    linearised port-1 valve flow.

    Tolerance: rounding of the pressure difference, 16 eps max|P| V/(beta dt) (+1e-12 of the
    flows for the edge arithmetic)."""
    sc = default_scenario().updated(**over)
    r = every_step("HF", sc)
    assert r.status.ok
    geo, fl, j = sc.hf, sc.fluid, sc.jack
    k = _hf_port_terms(sc, r)
    (qs1, gs1), (q1r, g1r), (qs2, gs2), (q2r, g2r) = hf_edges(k["xs"], k["p1o"], k["p2o"],
                                                              k["ps"], k["pr"], geo, fl)
    dp1, dp2 = k["p1"] - k["p1o"], k["p2"] - k["p2o"]
    n1 = (qs1 - gs1 * dp1) - (q1r + g1r * dp1)
    n2 = (qs2 - gs2 * dp2) - (q2r + g2r * dp2)
    ok = k["ok"]
    scale = np.max(np.abs(r.QJ))
    pmax = max(np.max(np.abs(r.P1)), np.max(np.abs(r.P2)))
    atol = 16 * EPS * pmax * max(np.max(k["v1"]), np.max(k["v2"])) / (fl.beta * r.dt) \
        + 1e-12 * scale
    np.testing.assert_allclose(r.QJ[1:][ok], n1[ok], rtol=0, atol=atol)
    np.testing.assert_allclose(k["store1"][ok], (n1 - j.a1 * k["v"] - k["ql"])[ok], rtol=0,
                               atol=atol)
    np.testing.assert_allclose(k["store2"][ok], (n2 + j.a2 * k["v"] + k["ql"])[ok], rtol=0,
                               atol=atol)


def test_hf_linearly_implicit_is_as_accurate_as_converged_backward_euler():
    """The linearisation error of one step is quadratic in the pressure change of the step, so
    the linearly implicit trajectory must stay far inside the first-order discretisation error
    of backward Euler itself: XJ within 5 % of the change that halving dt makes."""
    sc = default_scenario().updated(**ASYM)
    li = simulate("HF", sc, record_dt=1e-4)
    nw = simulate("HF", sc, record_dt=1e-4, scheme="newton")
    nw2 = simulate("HF", sc, dt=5e-6, record_dt=1e-4, scheme="newton")
    assert li.status.ok and nw.status.ok and nw2.status.ok
    disc = np.max(np.abs(nw.XJ - nw2.XJ))
    assert np.max(np.abs(li.XJ - nw.XJ)) <= 0.05 * disc


# --------------------------------------------------------------------------------------------
# 2-3. The hydraulic resonance
# --------------------------------------------------------------------------------------------


def _damping_ratio(sc, res, xj):
    """zeta = (Kc/C_h + CJ/MJ)/(2 wh) of the (P12, DXJ) pair (theory §7.8), Kc of C5q at the
    mean |xS| of the ringing (inside the null band, Kc = 1/GPQ + CLk; HF's null coefficient is
    the same to a few %, and zeta enters only as sqrt(1 - zeta^2))."""
    g, xss = res.meta["gains"], res.meta["xss"]
    i0, i1 = np.searchsorted(res.t, [0.2, 0.21])
    xs = float(np.mean(np.abs(res.XS[i0:i1])))
    kc = max(xs, xss) / (g["gp"] / g["gq"] * xss) + g["clk"]
    v1, v2 = volumes(sc, xj)
    ch = v1 * v2 / (sc.fluid.beta * (v1 + v2))
    return (kc / ch + sc.jack.cj / sc.jack.mass) / (2.0 * omega_h(sc, xj))


@pytest.mark.parametrize("model", ["C5q", "HF"])
def test_load_step_ringing_is_the_hydraulic_natural_frequency(model):
    """After the 4 kN load step at 0.2 s, P12 rings at the damped hydraulic natural frequency
    wh sqrt(1 - zeta^2), wh = sqrt(beta A^2 (1/V1 + 1/V2)/M) at the XJ where it rings, to 3 %.
    zeta ~ 0.03 moves it by 4e-4; backward Euler at dt = 1e-5 (wh dt = 0.02) by (wh dt)^2/3 ~
    1e-4; the position loop through the EHSV is what remains (measured < 1 %)."""
    sc = short(0.24)
    r = simulate(model, sc, record_dt=1e-5)
    f, xj = ringing(r)
    zeta = _damping_ratio(sc, r, xj)
    assert zeta < 0.1
    f_ref = omega_h(sc, xj) * math.sqrt(1.0 - zeta ** 2) / (2.0 * math.pi)
    assert f == pytest.approx(f_ref, rel=0.03)


@pytest.mark.parametrize("model", ["C5q", "HF"])
def test_variable_capacity_shifts_the_ringing_as_the_chamber_volumes_predict(model):
    """With the chamber volumes following XJ (V0 +- A XJ) instead of frozen at V0, the ringing
    frequency changes by sqrt((1/V1 + 1/V2)/(2/V0)) at the XJ where it rings: +4.3 % at
    XJ = 20 mm. The ratio cancels what both runs share (the position loop's detuning, BE's
    phase error); what is left is the change of zeta with C_h (sqrt(1 - zeta^2), < 1e-3), so
    0.5 % is enough and a frozen volume (ratio 1) fails by 8 times the tolerance."""
    sc = short(0.24)
    on = simulate(model, sc, record_dt=1e-5)
    off = simulate(model, sc.updated(numerics={"variable_capacity": False}), record_dt=1e-5)
    f_on, xj = ringing(on)
    f_off, _ = ringing(off)
    v1, v2 = volumes(sc, xj)
    predicted = math.sqrt((1.0 / v1 + 1.0 / v2) * sc.jack.v0 / 2.0)
    assert predicted > 1.03  # the effect is large enough to be measured
    assert f_on / f_off == pytest.approx(predicted, rel=5e-3)


# --------------------------------------------------------------------------------------------
# Newton's law of the jack, kinematics, controller and the valve laws on the bench
# --------------------------------------------------------------------------------------------


def _piston_force(model, sc, r):
    """Hydraulic force at the end of each step [N]: A1 P1 - A2 P2 (HF) or AJ P12."""
    j = sc.jack
    if model == "HF":
        return j.a1 * r.P1[1:] - j.a2 * r.P2[1:]
    return j.a1 * r.P12[1:]


@pytest.mark.parametrize("model, scheme, over", [
    ("C2", "default", {}), ("C5", "default", {}), ("C5q", "default", {}),
    ("HF", "default", ASYM), ("HF", "newton", ASYM)])
def test_jack_obeys_newtons_law_with_set_valued_dry_friction(model, scheme, over):
    """Backward Euler on MJ dv/dt = F_h - CJ v - FR - FF (theory §7.4-7.5), with load-dependent
    friction switched on (EtO = 0.9, EtA = 0.95):

    * a step that ends moving: MJ (v' - v)/dt = F_h' - CJ v' - FR - s' (FDJ + Fl(FR, s')),
      s' = sgn v' (dynamic friction opposes the new motion);
    * a step that ends at rest: static friction holds what stopping within the step needs,
      |F_h' - FR + MJ v/dt| <= FSJ + Fl.

    Tolerance: rounding of the largest term MJ |v|/dt (~3e5 N): 1e-9 of it."""
    sc = default_scenario().updated({"jack": {"eta_opp": 0.9, "eta_aid": 0.95}}, **over)
    r = every_step(model, sc, scheme=scheme)
    assert r.status.ok
    j, dt = sc.jack, r.dt
    fh = _piston_force(model, sc, r)
    v0, v1 = r.DXJ[:-1], r.DXJ[1:]
    fr = r.FR[1:]
    free = np.abs(r.XJ[1:]) < j.xj_max
    if model == "HF":  # a port held at the cavitation floor is not on the linearised branch
        pc = sc.fluid.p_cav
        free &= (r.P1[1:] > pc) & (r.P2[1:] > pc)
    tol = 1e-9 * (j.mass * np.max(np.abs(r.DXJ)) / dt + np.max(np.abs(fh)))
    moving = free & (v1 != 0.0)
    s = np.sign(v1)
    resid = j.mass * (v1 - v0) / dt - (fh - j.cj * v1 - fr - s * (j.fdj + load_friction(fr, s, j)))
    assert moving.sum() > 1000
    assert np.max(np.abs(resid[moving])) <= tol
    rest = free & (v1 == 0.0)
    assert rest.sum() > 100  # the paper scenario sticks after each transient
    hold = fh - fr + j.mass * v0 / dt
    assert np.all(np.abs(hold[rest]) <= j.fsj + load_friction(fr, np.sign(hold), j)[rest] + tol)


@pytest.mark.parametrize("model", ["C5", "C5q", "HF"])
def test_position_is_the_trapezoidal_integral_of_speed_and_current_follows_the_error(model):
    """XJ' = XJ + dt/2 (DXJ + DXJ') (the kernel's trapezoidal rule, exact to rounding) and the
    servo-amplifier i = sat(GA (Com - XJ), +-imax) reads the position of the start of the step."""
    sc = short(0.5)
    r = every_step(model, sc)
    j, dt = sc.jack, r.dt
    free = (np.abs(r.XJ[1:]) < j.xj_max) & (np.abs(r.XJ[:-1]) < j.xj_max)
    trap = r.XJ[:-1] + 0.5 * dt * (r.DXJ[:-1] + r.DXJ[1:])
    np.testing.assert_allclose(r.XJ[1:][free], trap[free], rtol=0, atol=4 * EPS * j.xj_max)
    e = sc.ehsv
    cur = np.clip(sc.controller.ga * (r.Com[1:] - r.XJ[:-1]), -e.imax, e.imax)
    np.testing.assert_allclose(r.I[1:], cur, rtol=4 * EPS, atol=0)
    assert np.max(np.abs(r.I)) == e.imax  # the 20 mm steps saturate the current


@pytest.mark.parametrize("model", PRESSURE_MODELS)
def test_pressure_models_on_the_bench_follow_the_papers_equations(model):
    """On the bench, QJ = AJ DXJ (incompressible) and P12 is the paper's equation of the model at
    the recorded xS, QJ and PSR, with a leak (CLk = 2e-13, GPQ CLk = 0.65) so that every term
    counts. Rounding:
    the equation subtracts two terms of up to |xS/xSS PSR| + |GPQ QJ| (~1e9 Pa); 1e-12 of that."""
    sc = default_scenario().updated(hf={"clk": 2e-13})
    r = every_step(model, sc)
    g, xss = r.meta["gains"], r.meta["xss"]
    assert g["clk"] == 2e-13
    aj = sc.jack.a1
    np.testing.assert_array_equal(r.QJ[1:], aj * r.DXJ[1:])
    p = paper_p12(model, r.XS[1:], r.QJ[1:], r.PSR[1:], g, xss)
    scale = np.abs(r.XS[1:] / xss * r.PSR[1:]) + np.abs(g["gp"] / g["gq"] * r.QJ[1:])
    assert np.all(np.abs(r.P12[1:] - p) <= 1e-12 * scale + 1e-9)


END_STOP = {"numerics": {"t_end": 0.3},
            "profiles": {"com": {"initial": 0.0, "steps": [[0.01, 0.06]]}, "fr": 0.0,
                         "psr": 20e6}}


@pytest.mark.parametrize("dt", [1e-5, 1e-3])
@pytest.mark.parametrize("model", ["C2", "C5", "C5q", "HF"])
def test_a_jack_against_its_end_stop_stalls_the_valve(model, dt):
    """A command beyond the stroke (60 mm > XJmax = 50 mm) drives the jack into its stop with
    the spool wide open. At rest against the stop no oil can enter the jack: QJ -> 0 and P12 ->
    the stall pressure, PSR (xS = xSmax >> xSS; HF: P1 -> PS, P2 -> PR up to the laminar
    leak of the closed edges, ~3e-8 m^3/s). Bounds: 1 % of PSR, 1e-6 m^3/s (0.4 % of the
    slew flow)."""
    sc = default_scenario().updated(END_STOP)
    r = simulate(model, sc, dt=dt, record_dt=1e-3)
    w = r.t > 0.25
    assert np.all(r.XJ[w] == sc.jack.xj_max) and np.all(r.DXJ[w] == 0.0)
    assert np.max(np.abs(r.QJ[w])) <= 1e-6
    assert np.max(np.abs(r.P12[w] - r.PSR[w])) <= 0.01 * 20e6


# --------------------------------------------------------------------------------------------
# 4. Order of accuracy
# --------------------------------------------------------------------------------------------

CONV_DT = (4e-5, 2e-5, 1e-5)
CONV_REF = 3.125e-7
MODEL_SCHEMES = [(m, "default") for m in ALL] + [("HF", "newton")]


def _order(model, scheme, sc, dts):
    """Least-squares slope of log max|XJ - XJ_ref| against log dt (XJ compared at every step
    of the coarsest dt, over the whole run)."""
    rec = max(dts)
    ref = simulate(model, sc, dt=CONV_REF, record_dt=rec, scheme=scheme)
    err = []
    for dt in dts:
        r = simulate(model, sc, dt=dt, record_dt=rec, scheme=scheme)
        assert r.t.shape == ref.t.shape
        err.append(np.max(np.abs(r.XJ - ref.XJ)))
    return float(np.polyfit(np.log(dts), np.log(err), 1)[0]), err


@pytest.mark.parametrize("model, scheme", MODEL_SCHEMES)
def test_convergence_is_first_order_on_the_paper_scenario(model, scheme):
    """Backward Euler (speed with the pressures) + zero-order hold of the current is first
    order: error ~ C dt. Reference dt = 3.125e-7 (32 times finer than 1e-5, so its own error
    lowers a measured slope by < 0.02).

    * Incompressible models: slope over dt = 4e-5, 2e-5, 1e-5 in [0.8, 1.3] (1 up to the
      non-smooth events of the run: valve saturation switching, supply steps).
    * C5q and HF: after each transient the jack rings on the oil spring (k = MJ wh^2) and
      sticks; whether it sticks at a reversal is a threshold decision (|F| <= FSJ), and one
      decision going the other way moves the jack by one stick-slip amplitude,
      delta = 2 (FSJ - FDJ)/(MJ wh^2) (4.7 um at mid-stroke), whatever dt. So the errors at
      dt = 4e-5 ... 2.5e-6 must be C dt to within delta for one C > 0, and the coarsest one
      must be well above delta so that this says something (a dt-independent error of 2 delta
      fails). The order itself is measured without friction (next test). Measured: the
      incompressible models 1.02-1.14; C5q 1.8e-5, 1.0e-5, 5.4e-6, 4.2e-6, 2.4e-6 m."""
    sc = default_scenario()
    if model not in ("C5q", "HF"):
        p, err = _order(model, scheme, sc, CONV_DT)
        assert 0.8 <= p <= 1.3, (p, err)
        return
    dts = np.array(CONV_DT + (5e-6, 2.5e-6))
    _p, err = _order(model, scheme, sc, tuple(dts))
    j = sc.jack
    delta = 2.0 * (j.fsj - j.fdj) / (j.mass * omega_h(sc, 0.0) ** 2)
    e = np.array(err)
    assert e[0] >= 2.0 * delta, (e, delta)
    c_lo = np.max((e - delta) / dts)
    c_hi = np.min((e + delta) / dts)
    assert 0.0 < c_lo <= c_hi, (e, delta)


@pytest.mark.parametrize("model, scheme", MODEL_SCHEMES)
def test_convergence_is_first_order_without_dry_friction(model, scheme):
    """Without dry friction no threshold event remains (only the smooth dynamics, the valve
    saturations and the supply steps), so the slope is measured over dt = 4e-5 ... 2.5e-6: the
    same band [0.8, 1.3] of a first-order scheme (C5q and HF approach 1 from below as the
    numerical damping of the ringing, wh^2 dt t/2, becomes small)."""
    sc = default_scenario().updated(jack={"fsj": 0.0, "fdj": 0.0})
    p, err = _order(model, scheme, sc, CONV_DT + (5e-6, 2.5e-6))
    assert 0.8 <= p <= 1.3, (p, err)


# --------------------------------------------------------------------------------------------
# 5. Coarse steps (1-4 kHz monitors)
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("model", ALL)
def test_coarse_steps_stay_accurate_and_pressures_physical(model, paper_run):
    """At dt = 1e-3, 5e-4, 2.5e-4 s XJ stays within 1.0, 0.5, 0.3 mm of the dt = 1e-5 run.
    Pressure bounds:

    * C1, C2, C3 saturate: |P12| <= PSR(t) (exactly, up to rounding);
    * every model: beyond the supply, only what the jack pushes back with can pressurise the
      oil (water hammer): |P12| <= PSR(t) + (|FR| + FSJ + CJ |DXJ| + MJ |dDXJ|/dt)/AJ;
    * every model: the L-stable step damps, it cannot create a pressure peak that the converged
      run (dt = 1e-5) does not have: max |P12| <= that run's max |P12|;
    * HF: the port pressures stay at or above the cavitation floor.
    """
    sc = default_scenario()
    ref = paper_run(model)  # dt = 1e-5, recorded every 5e-5 s
    ref_fine = every_step(model, sc, dt=1e-5)
    j = sc.jack
    for dt, tol in ((1e-3, 1.0e-3), (5e-4, 0.5e-3), (2.5e-4, 0.3e-3)):
        r = every_step(model, sc, dt=dt)
        assert r.status.ok
        idx = np.rint(r.t / (ref.t[1] - ref.t[0])).astype(int)
        np.testing.assert_allclose(ref.t[idx], r.t, rtol=0, atol=1e-9)
        err = np.max(np.abs(r.XJ - ref.XJ[idx]))
        assert err <= tol, f"{model} dt = {dt:g}: max |dXJ| = {err * 1e3:.3f} mm"
        p = np.abs(r.P12)
        if model in ("C1", "C2", "C3"):
            assert np.all(p <= r.PSR * (1.0 + 4 * EPS))
        dv = np.abs(np.diff(r.DXJ, prepend=r.DXJ[0]))
        bound = r.PSR + (np.abs(r.FR) + j.fsj + j.cj * np.abs(r.DXJ) + j.mass * dv / dt) / j.a1
        assert np.all(p <= bound)
        assert p.max() <= np.max(np.abs(ref_fine.P12))
        if model == "HF":
            assert min(r.P1.min(), r.P2.min()) >= sc.fluid.p_cav


# --------------------------------------------------------------------------------------------
# 6. Failed runs
# --------------------------------------------------------------------------------------------

MARK_MASS = 11.0  # the run that fails is marked by its mass


def _negative_bulk_modulus(real_pack):
    """pack() that gives the marked run a negative bulk modulus: the oil spring pushes instead of
    pulling, the hydraulic mode grows as exp(wh t) (wh ~ 2e3 1/s), a real divergence that no
    parameter check stops (it is injected after the checks)."""

    def pack(model, scenario, valve, scheme="default"):
        prm = real_pack(model, scenario, valve, scheme)
        if scenario.jack.mass == MARK_MASS:
            prm[I.beta] = -prm[I.beta]
        return prm

    return pack


def test_a_run_that_diverges_fails_alone_in_a_batch_and_raises_alone(monkeypatch):
    sc = short(0.3)
    runs = [(m, sc.updated(jack={"mass": mass})) for m in ("C5q", "HF")
            for mass in (10.0, MARK_MASS, 12.0)]
    good = [i for i, (_m, s) in enumerate(runs) if s.jack.mass != MARK_MASS]
    # the good runs, before any monkeypatching
    singles = {i: simulate(runs[i][0], runs[i][1], record_dt=sc.numerics.dt) for i in good}
    monkeypatch.setattr(batch_mod, "pack", _negative_bulk_modulus(batch_mod.pack))
    monkeypatch.setattr(run_mod, "pack", _negative_bulk_modulus(run_mod.pack))
    b = simulate_batch(runs, record=("XJ", "P12", "DXJ"), record_dt=sc.numerics.dt)
    for i, (model, s) in enumerate(runs):
        if i in good:
            assert b.status[i] == 0 and math.isnan(b.t_fail[i])
            ref = features_from_result(singles[i], DEFAULT_FEATURES)
            for name, v in ref.items():
                assert b.features.loc[i, name] == v, (i, name)
            for sig in ("XJ", "P12", "DXJ"):
                assert np.array_equal(b.records[i][sig], singles[i][sig]), (i, sig)
            continue
        assert b.status[i] != 0
        assert b.features.loc[i].isna().all()
        assert 0.0 < b.t_fail[i] < s.numerics.t_end
        # the same run alone: SimulationError naming time, model and state; same failure time
        with pytest.raises(SimulationError) as exc:
            simulate(model, s)
        msg = str(exc.value)
        assert f"model {model}:" in msg and "xj = " in msg and "p12 = " in msg
        t_single = float(re.search(r"at t = ([0-9.eE+-]+) s", msg).group(1))
        assert t_single == pytest.approx(b.t_fail[i], abs=0.5 * s.numerics.dt)
    first_bad = min(set(range(len(runs))) - set(good))
    with pytest.raises(SimulationError, match=rf"2 run\(s\) failed, first: run {first_bad} "
                                              rf"\(model {runs[first_bad][0]}\)"):
        b.check()


# --------------------------------------------------------------------------------------------
# 7. Determinism
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("model, scheme", MODEL_SCHEMES)
def test_the_same_run_twice_is_bit_identical(model, scheme):
    sc = short(0.3)
    a = every_step(model, sc, scheme=scheme)
    b = every_step(model, sc, scheme=scheme)
    assert a.signals.keys() == b.signals.keys()
    for k in a.signals:
        assert np.array_equal(a.signals[k], b.signals[k]), k
    assert a.status == b.status


#: more than one lane block (16 lanes), the second one partial
LANE_RUNS = 18


@pytest.mark.parametrize("model", ALL)
def test_lanes_equal_single_runs_bit_for_bit(model):
    """Every model in the batch kernel: 18 runs that differ in mass and friction (two lane
    blocks, one partial), each recorded at every step, equal to its single run bit for bit."""
    sc = short(0.3)
    runs = [(model, sc.updated(jack={"mass": 9.0 + 0.5 * k, "fsj": 280.0 + 10 * k}))
            for k in range(LANE_RUNS)]
    sigs = ("XJ", "DXJ", "P12", "QJ", "XS", "I") + (("P1", "P2") if model == "HF" else ())
    bt = simulate_batch(runs, record=sigs, record_dt=sc.numerics.dt)
    assert bt.ok.all()
    for i, (m, s) in enumerate(runs):
        r = every_step(m, s)
        for k in sigs:
            assert np.array_equal(bt.records[i][k], r[k]), (i, k)
