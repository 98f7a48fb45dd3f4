"""Physics of the high-fidelity four-edge valve: edge law, static solution, dynamic form."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from servovalve.params import Fluid, HFGeometry, ParameterError, Supply
from servovalve.valves import hf

PS = 20e6
PR = 0.0
PSR = PS - PR
RHO = 850.0
CD = 0.61
W = 6e-3

GEOM = HFGeometry()
FLUID = Fluid()
ARGS = hf.hf_args(GEOM, FLUID)
ARGS_LK = hf.hf_args(GEOM.replace(clk=1e-12), FLUID)
# sharp-edge limit: c_r -> 0 and Re_cr -> 0 make the law the ideal turbulent orifice; 1e-10 m is
# the smallest clearance the table allows
SHARP_CR, SHARP_RE = 1e-10, 1e-6
SHARP = hf.hf_args(HFGeometry(c_r=SHARP_CR), Fluid(re_cr=SHARP_RE))
MU = FLUID.mu
EPS = np.finfo(float).eps
P_CAV = FLUID.p_cav

V0 = 7e-5
BETA = 1.5e9
DT = 1e-5

settings.register_profile("hf", max_examples=50, deadline=None)
settings.load_profile("hf")


def _edge(h, dp, args=ARGS):
    return hf.edge_flow(h, dp, *args[:6])


def _continuity_residuals(xs, qj, p1, p2, args):
    """Relative continuity residuals of both ports at a static solution."""
    q_s1, q_1r, q_s2, q_2r = hf.port_flows(xs, p1, p2, PS, PR, args)
    ql = args[10] * (p1 - p2)
    scale1 = abs(q_s1) + abs(q_1r) + abs(qj) + abs(ql) + 1e-14
    scale2 = abs(q_s2) + abs(q_2r) + abs(qj) + abs(ql) + 1e-14
    return (abs(q_s1 - q_1r - qj - ql) / scale1, abs(q_s2 - q_2r + qj + ql) / scale2)


# --------------------------------------------------------------------------------------------
# Edge law
# --------------------------------------------------------------------------------------------


def _ideal_p12(xs, qj, ps=PS, pr=PR, cd=CD, w=W, rho=RHO):
    """Zero-lap critical-centre valve of ideal turbulent orifices (no leakage), both ports.

    xS > 0: S->1 and 2->R are open with area Cd w xS, 1->R and S->2 are sealed. Each open edge
    carries QJ: PS - P1 = rho QJ|QJ|/(2 (Cd w xS)^2) = P2 - PR, hence
    P12 = PSR - rho QJ|QJ|/(Cd w xS)^2. xS < 0 mirrors it (1->R and S->2 open):
    P1 - PR = -rho QJ|QJ|/(2 K^2) and PS - P2 = -rho QJ|QJ|/(2 K^2), P12 = -PSR - rho QJ|QJ|/K^2.
    Both: P12 = sgn(xS) PSR - rho QJ|QJ|/(Cd w xS)^2 (Merritt's QJ = Cd w xS
    sqrt((PS - sgn(xS) P12)/rho) for QJ of the sign of xS and PR = 0), water hammer included.
    """
    k2 = (cd * w * xs) ** 2
    return math.copysign(1.0, xs) * (ps - pr) - rho * qj * abs(qj) / k2


def _sharp_tolerance(xs, qj, ps=PS, pr=PR):
    """What the residual clearance and Re_cr change in P12 relative to the ideal orifice [Pa].

    Per open edge Δp = R_l Q + R_t Q|Q| with A = w sqrt(h^2 + c_r^2): (a) the area is larger by
    c_r^2/(2 h^2) relative, so the turbulent drop is lower by c_r^2/h^2 relative; (b) the entrance
    term R_l Q adds Re_cr mu w/(2 rho |Q|) of the turbulent drop; (c) the sealed edges leak
    w c_r^3 Δp/(12 mu |h|), a flow change of that size through an open edge of conductance
    dQ/dΔp = Q/(2 Δp). Two open edges in series double each; plus rounding of P [Pa].
    """
    h = abs(xs)
    turb = RHO * qj * qj / (CD * W * h) ** 2  # sum of the two open edges' drops [Pa]
    rel = 2.0 * (SHARP_CR / h) ** 2 + SHARP_RE * MU * W / (2.0 * RHO * max(abs(qj), 1e-300))
    leak = W * SHARP_CR**3 * 2.0 * (ps - pr) / (12.0 * MU * h)  # both sealed edges, at most
    dq_leak = 2.0 * leak * 2.0 * turb / max(abs(qj), 1e-300)  # = leak / (dQ/dΔp) per edge, x2
    return 2.0 * rel * turb + dq_leak + 64.0 * EPS * (abs(ps) + abs(pr))


@given(xs_mag=st.floats(1e-6, 5e-4), frac=st.floats(-1.5, 1.0), sign=st.sampled_from([-1, 1]))
def test_hf_matches_ideal_critical_centre_law_in_sharp_edge_limit(xs_mag, frac, sign):
    # c_r = 1e-10 m, Re_cr = 1e-6: the HF static map is the ideal turbulent critical-centre
    # valve, both ports, to the tolerance of the residual clearance and Re_cr effects (< 1e-6
    # relative here). frac < 0 is flow against the opening (water hammer).
    xs = sign * xs_mag
    q_noload = CD * W * xs * math.sqrt(PSR / RHO)  # P12 = 0: each open edge takes PSR/2
    qj = frac * q_noload
    p1, p2, flag = hf.static_solve(xs, qj, PS, PR, SHARP)
    p12_ideal = _ideal_p12(xs, qj)
    half = RHO * qj * abs(qj) / (2.0 * (CD * W * xs) ** 2)  # drop of one open edge [Pa]
    p1_ideal = PS - half if xs > 0 else PR - half
    if p1_ideal < P_CAV or PS + PR - p1_ideal < P_CAV:
        assert flag == 1  # the ideal valve would need a pressure below the floor there
        return
    assert flag == 0
    assert p1 - p2 == pytest.approx(p12_ideal, rel=0.0, abs=_sharp_tolerance(xs, qj))
    # each port separately, not only the difference
    assert p1 == pytest.approx(p1_ideal, rel=0.0, abs=_sharp_tolerance(xs, qj))


def test_sharp_edge_limit_tolerance_is_tight():
    # the physics tolerance above is small against the quantity tested: < 1e-6 relative of the
    # open-edge drops at a mid-range point (so the test above can fail on a 1 % law error)
    xs, qj = 1e-4, 0.5 * CD * W * 1e-4 * math.sqrt(PSR / RHO)
    turb = RHO * qj * qj / (CD * W * xs) ** 2
    assert _sharp_tolerance(xs, qj) < 1e-6 * turb


@pytest.mark.parametrize("p1", [0.0, 5e6, 15e6, 19.9e6, 25e6, 40e6])
def test_open_edge_flow_is_turbulent_orifice_in_sharp_edge_limit(p1):
    # ports held at fixed pressures; P1 > PS reverses the S->1 edge (negative Q_S1)
    xs = 2e-4
    p2 = 7e6
    q_s1, q_1r, q_s2, q_2r = hf.port_flows(xs, p1, p2, PS, PR, SHARP)

    def orifice(h, dp):
        return CD * W * h * math.copysign(math.sqrt(2.0 * abs(dp) / RHO), dp)

    assert q_s1 == pytest.approx(orifice(xs, PS - p1), rel=1e-4)
    assert q_2r == pytest.approx(orifice(xs, p2 - PR), rel=1e-4)
    if p1 > PS:
        assert q_s1 < 0.0
    # the closed edges (h = -xs) leak by laminar clearance flow only: negligible here
    assert abs(q_1r) < 1e-9 * abs(q_2r) and abs(q_s2) < 1e-9 * abs(q_2r)


@given(h_mag=st.floats(1e-4, 5e-4), dp=st.floats(1e4, 2e6))
def test_overlapped_edge_follows_laminar_clearance_law(h_mag, dp):
    c_r, mu, re_cr = GEOM.c_r, FLUID.mu, FLUID.re_cr
    q = _edge(-h_mag, dp)
    q_lam = W * c_r**3 * dp / (12.0 * mu * h_mag)
    # Tolerance: in series with the clearance resistance sit the Re_cr entrance term, relative
    # size Re_cr c_r/(48 Cd^2 |h|) <= 1.7 % at |h| = 100 um, and the turbulent term, relative
    # size R_t Q / R_l < 0.1 % at these Δp. Both only reduce the flow, so 2 % below is the bound.
    entrance = re_cr * c_r / (48.0 * CD**2 * h_mag)
    assert q <= q_lam
    assert q == pytest.approx(q_lam, rel=entrance + 1e-3, abs=0)
    assert q == pytest.approx(q_lam, rel=0.02, abs=0)


@pytest.mark.parametrize("dp", [-2e7, -1e5, -10.0, 10.0, 1e5, 2e7])
def test_edge_flow_is_continuous_across_zero_opening(dp):
    q0 = _edge(0.0, dp)
    for eps in (1e-12, 1e-10):
        assert _edge(eps, dp) == pytest.approx(q0, rel=1e-4, abs=0)
        assert _edge(-eps, dp) == pytest.approx(q0, rel=1e-4, abs=0)


@given(h=st.floats(-5e-4, 5e-4), dp=st.floats(1.0, 5e7), ddp=st.floats(1e-3, 1e6))
def test_edge_flow_is_odd_and_strictly_increasing_in_dp(h, dp, ddp):
    q = _edge(h, dp)
    assert _edge(h, -dp) == -q
    assert q > 0.0
    assert _edge(h, dp + ddp * max(1.0, 1e-9 * dp)) > q
    assert _edge(h, -dp - ddp * max(1.0, 1e-9 * dp)) < -q


@pytest.mark.parametrize("h", [-5e-4, -1e-5, 0.0, 1e-6, 5e-4])
def test_edge_conductance_is_finite_at_zero_dp_and_equals_flow_slope(h):
    q0, g0 = hf.edge_flow_g(h, 0.0, *ARGS[:6])
    assert q0 == 0.0
    assert math.isfinite(g0) and g0 > 0.0
    for dp in (0.0, 1e3, -3e5, 1e7):
        q, g = hf.edge_flow_g(h, dp, *ARGS[:6])
        assert q == pytest.approx(_edge(h, dp), rel=1e-14, abs=0.0)
        d = 1e-6 * max(abs(dp), 1.0)
        slope = (_edge(h, dp + d) - _edge(h, dp - d)) / (2.0 * d)
        assert g == pytest.approx(slope, rel=1e-5, abs=0)


def test_wide_open_stalled_edge_is_stiff_for_explicit_euler():
    # theory §5.8: beta/V dQ/dΔp ~ 3e5-1e6 1/s; explicit Euler would need dt below 2/that
    _, g0 = hf.edge_flow_g(5e-4, 0.0, *ARGS[:6])
    rate = BETA / V0 * g0
    assert 3e5 <= rate <= 1e6
    assert rate * DT > 2.0


# --------------------------------------------------------------------------------------------
# Static solution
# --------------------------------------------------------------------------------------------


def _null_gain_exact(c_r=GEOM.c_r, re_cr=FLUID.re_cr, mu=MU, psr=PSR, w=W, cd=CD, rho=RHO):
    """dP12/dxS at xS = 0, QJ = 0, CLk = 0, zero laps, derived by hand from the edge law.

    At xS = 0 the four edges are equal (h = 0, A0 = w c_r): each port sits at PR + PSR/2 and
    passes q0 with PSR/2 = R_l0 q0 + R_t0 q0^2, R_t0 = rho/(2 Cd^2 A0^2),
    R_l0 = Re_cr mu w/(4 Cd^2 A0^2). Port 1 with the common edge flow q:
    D_S(q, xS) + D_R(q, xS) = PSR, P1 = PR + D_R(q, xS), D = R_l q + R_t q|q|. The h-derivative
    of D at h = 0 is one-sided: the area terms depend on max(h,0)^2 (zero slope from both sides),
    the clearance term 12 mu max(-h,0) q/(w c_r^3) has slope -L q0 from h < 0 and 0 from h > 0,
    L = 12 mu/(w c_r^3). For xS > 0 only the return edge (h = -xS) is closing: dD_R/dxS = L q0,
    q' = -L q0/(2 D_q) and dP1/dxS = D_q q' + L q0 = L q0/2. For xS < 0 only the supply edge:
    dD_S/dxS = -L q0, q' = +L q0/(2 D_q), dP1/dxS = D_q q' = L q0/2. Both sides agree, so P1 is
    differentiable at null (its second derivative is not). Port 2 mirrors port 1 (P2(xS) =
    P1(-xS)), so dP12/dxS = L q0 = 12 mu q0/(w c_r^3). Evaluated here in 50-digit decimals.
    """
    from decimal import Decimal, localcontext

    with localcontext() as ctx:
        ctx.prec = 50
        c, w_, cd_, mu_, rho_ = (Decimal(repr(v)) for v in (c_r, w, cd, mu, rho))
        re = Decimal(repr(max(re_cr, hf.RE_CR_MIN)))
        a2 = (w_ * c) ** 2
        rl0 = re * mu_ * w_ / (4 * cd_ * cd_ * a2)
        rt0 = rho_ / (2 * cd_ * cd_ * a2)
        half = Decimal(repr(psr)) / 2
        q0 = 2 * half / (rl0 + (rl0 * rl0 + 4 * rt0 * half).sqrt())
        return float(12 * mu_ * q0 / (w_ * c**3))


def test_null_pressure_gain_equals_hand_derivation_for_default_valve():
    # Richardson-extrapolated secants leave O(dx^2) = O((dx/c_r)^2) ~ 1e-6 relative with
    # dx = 1e-3 c_r; rounding of P12 (~1e-8 Pa on ~5e3 Pa secant differences) is far below
    gain = hf.null_pressure_gain(GEOM, FLUID, Supply())
    exact = _null_gain_exact()
    assert exact == pytest.approx(1.80057e12, rel=1e-5)  # the number the derivation gives
    assert gain == pytest.approx(exact, rel=1e-5)
    # a plain 10 nm secant is 0.84 % high: the O(xS) term of the S-curve (not an error of the
    # extrapolated value); this is where a "1.82e12" reading came from
    p1, p2, _ = hf.static_solve(1e-8, 0.0, PS, PR, ARGS)
    assert (p1 - p2) / 1e-8 == pytest.approx(exact * 1.0084, rel=1e-3)


@given(c_r=st.floats(1e-10, 1e-4), re_cr=st.one_of(st.just(0.0), st.floats(1e-6, 1e3)),
       mu=st.floats(1e-3, 1.0), psr=st.floats(1e5, 1e8), cd=st.floats(0.3, 1.0))
# a wide clearance in thin oil: the turbulent edges steepen the S-curve within 1e-5 c_r of null
@example(c_r=9.035343269962206e-05, re_cr=0.0, mu=0.001, psr=81300901.0, cd=0.3125)
# a sealed valve in thick oil at a low supply: the step starts in saturation
@example(c_r=1e-10, re_cr=0.0, mu=0.99999, psr=100000.0, cd=0.43490414548369716)
def test_null_pressure_gain_equals_hand_derivation_over_the_ranges(c_r, re_cr, mu, psr, cd):
    geom = HFGeometry(c_r=c_r, cd=cd)
    fluid = Fluid(re_cr=re_cr, mu=mu)
    gain = hf.null_pressure_gain(geom, fluid, Supply(psr_nom=psr))
    assert gain == pytest.approx(_null_gain_exact(c_r, re_cr, mu, psr, W, cd), rel=1e-5)


@pytest.mark.parametrize("args", [ARGS, ARGS_LK], ids=["clk0", "clk1e-12"])
def test_static_solver_converges_everywhere_on_dense_grid(args):
    xs = np.linspace(-5.5e-4, 5.5e-4, 201)
    qj = np.linspace(-3e-4, 3e-4, 81)
    xg, qg = np.meshgrid(xs, qj, indexing="ij")
    p1, p2, flag = hf.static_map(xg, qg, PS, PR, args)
    assert flag.dtype == np.int8
    assert not np.any(flag == 2)
    assert np.all(np.isfinite(p1)) and np.all(np.isfinite(p2))
    assert np.all(p1 >= P_CAV) and np.all(p2 >= P_CAV)
    ok = np.argwhere(flag == 0)
    assert len(ok) > 1000
    worst = 0.0
    for i, j in ok[:: max(1, len(ok) // 1500)]:
        worst = max(worst, *_continuity_residuals(xg[i, j], qg[i, j], p1[i, j], p2[i, j], args))
    assert worst < 1e-9


def test_static_map_matches_scalar_solver_and_broadcasts_supply_pressure():
    xs = np.array([-3e-4, 1e-6, 2e-4])
    ps = np.array([[5e6], [20e6]])
    p1, p2, flag = hf.static_map(xs, 1e-5, ps, PR, ARGS_LK)
    assert p1.shape == (2, 3)
    for i in range(2):
        for j in range(3):
            assert (p1[i, j], p2[i, j], flag[i, j]) == hf.static_solve(
                xs[j], 1e-5, ps[i, 0], PR, ARGS_LK)


def test_water_hammer_when_load_drives_flow_back_at_small_opening():
    # xS > 0 feeds port 1 from S; the load pushes flow back INTO port 1 (QJ < 0) through a small
    # opening, so P1 rises above PS and P12 exceeds PSR
    # opening, so P1 rises above PS and P12 exceeds PSR. With leakage the back-flow must also
    # exceed the port-to-port leak CLk PSR = 2e-5 m^3/s before P1 can rise above PS.
    for args in (ARGS, ARGS_LK):
        for xs, qj in ((2e-5, -2e-5), (5e-5, -1e-4), (2e-4, -2.5e-4)):
            p1, p2, flag = hf.static_solve(xs, qj, PS, PR, args)
            if -qj < 2.0 * args[10] * PSR:
                continue
            assert flag in (0, 1)
            assert p1 > PS
            assert p1 - p2 > PSR
            m1, m2, _ = hf.static_solve(-xs, -qj, PS, PR, args)
            assert m1 - m2 == pytest.approx(-(p1 - p2), rel=1e-12)


def test_cavitated_points_are_clipped_at_floor_and_flagged():
    # flow demanded out of port 1 beyond what the small opening supplies: P1 would go far below
    # absolute zero
    p1, p2, flag = hf.static_solve(1e-5, 2e-4, PS, PR, ARGS)
    assert flag == 1
    assert p1 == P_CAV
    assert math.isfinite(p2)
    xs = np.linspace(-5.5e-4, 5.5e-4, 41)
    qj = np.linspace(-3e-4, 3e-4, 41)
    for args in (ARGS, ARGS_LK):
        p1, p2, flag = hf.static_map(xs[:, None], qj[None, :], PS, PR, args)
        cav = flag == 1
        assert cav.any()
        assert np.all((p1[cav] == P_CAV) | (p2[cav] == P_CAV))
        assert np.all(np.isfinite(p1)) and np.all(np.isfinite(p2))


def test_non_finite_input_is_flagged_not_converged():
    p1, p2, flag = hf.static_solve(math.nan, 0.0, PS, PR, ARGS)
    assert flag == 2 and math.isnan(p1) and math.isnan(p2)


def test_zero_flow_curve_is_odd_saturating_and_s_shaped():
    xs = np.linspace(0.0, 5e-4, 50001)
    p1, p2, flag = hf.static_map(xs, 0.0, PS, PR, ARGS)
    n1, n2, _ = hf.static_map(-xs, 0.0, PS, PR, ARGS)
    p12 = p1 - p2
    assert np.all(flag == 0)
    np.testing.assert_allclose(n1 - n2, -p12, rtol=1e-12, atol=1e-6 * PSR)
    assert np.all(np.diff(p12) >= 0.0)
    assert np.all(np.abs(p12) <= PSR * (1 + 1e-12))
    assert p12[-1] == pytest.approx(PSR, rel=1e-6)
    # S-shape: 90 % of PSR at ~7 um (theory §5.5; measured 6.72 um), where C5 with the analytic
    # xSS = 10.9 um would be at 60 %
    x90 = xs[np.argmax(p12 >= 0.9 * PSR)]
    assert 5e-6 <= x90 <= 9e-6
    # S-shape: slope = null gain at xS = 0, steepening (the closing edge's laminar resistance
    # grows with xS) to a maximum ~2.5x the null gain at ~1.6 um, then bending over to PSR
    gain = hf.null_pressure_gain(GEOM, FLUID, Supply())
    assert p12[1] / xs[1] == pytest.approx(gain, rel=1e-2)  # O(xS) secant error, see hf
    slope = np.gradient(p12, xs)
    i_max = int(np.argmax(slope))
    assert 0.5e-6 < xs[i_max] < x90
    assert slope[i_max] > 1.5 * gain
    assert slope[xs.searchsorted(2 * x90)] < 0.1 * gain


def test_static_leakage_lowers_the_pressure_gain():
    # the port-to-port leak CLk P12 acts like a load flow: lower |P12| at the same opening
    a1, a2, _ = hf.static_solve(3e-6, 0.0, PS, PR, ARGS)
    b1, b2, _ = hf.static_solve(3e-6, 0.0, PS, PR, ARGS_LK)
    assert 0.0 < b1 - b2 < a1 - a2


# --------------------------------------------------------------------------------------------
# Dynamic form: the bench's port update (servovalve.formulations.hf over .ports)
# --------------------------------------------------------------------------------------------
#
# The reference for every step is the chamber continuity V/β·(P' − P) = Δt·(Q_valve − A·v' −
# CLk·P12') per port, with the edge flows of the static law above (hf.port_flows), evaluated
# here from the pressures, not from the formulation's code.

A_J = 1e-3  # piston area of the default jack [m^2]: piston flow qp = A_J·v


def _bench(dt=DT, clk=0.0, void=True, cav=True):
    """Packed constants of an HF run (jack at mid-stroke: both chambers hold V0)."""
    from servovalve.bench import run as R
    from servovalve.bench.scenario import default_scenario
    from servovalve.valves.registry import get_model

    sc = default_scenario().updated(
        numerics={"dt": dt, "record_dt": dt, "cavitation": cav, "cavitation_void": void},
        hf={"clk": clk})
    assert sc.jack.v0 == V0 and sc.fluid.beta == BETA and sc.jack.a1 == sc.jack.a2 == A_J
    m = get_model("HF")
    return tuple(float(x) for x in R.pack(m, sc, R.run_valve(m, sc)))


_C = {}


def _consts(**kw):
    key = tuple(sorted(kw.items()))
    if key not in _C:
        _C[key] = _bench(**kw)
    return _C[key]


def _port_step(c, xs, z, v, newton=False):
    """One bench step of the ports at spool position ``xs`` and piston speed ``v`` [m/s]
    (the kernel's loop with the jack speed given): new slots and the reported QJ."""
    from servovalve.formulations import hf as FH

    zi = z
    for _ in range(FH.MAXIT_NEWTON if newton else FH.MAXIT):
        _a, _b, _d, _lo, _hi, aux = FH.linearize(c, xs, PSR, 0.0, z, zi, v)
        fin = FH.finish_newton if newton else FH.finish
        zi, _p12, _p1, _p2, qj, res = fin(c, aux, v, xs, PSR, 0.0, z, zi)
        if res <= FH.tolerance(c, PSR):
            break
    return zi, qj, res


def _run(xs, p1, p2, n, dt=DT, qp=0.0, newton=False, **kw):
    """``n`` port steps from (p1, p2) with piston flow ``qp`` = A·v held: (P1, P2, QJ, Vv1, Vv2)
    after each step."""
    c = _consts(dt=dt, **kw)
    z = (p1, p2, 0.0, 0.0)
    out = np.empty((n, 5))
    for k in range(n):
        x = xs(k * dt + dt) if callable(xs) else xs
        z, qj, _res = _port_step(c, x, z, qp / A_J, newton)
        out[k] = z[0], z[1], qj, z[2], z[3]
    return out


def _continuity_error(xs, old, new, qp, dt, clk=0.0):
    """|V/β·(P' − P) − Δt·(net inflow at P')| per port, relative to the terms, with the edge
    flows linearised about the start of the step (the linearly implicit scheme)."""
    args = hf.hf_args(GEOM.replace(clk=clk), FLUID)
    law = args[:6]
    (p1, p2), (n1, n2) = old, new
    g = [hf.edge_flow_g(h, dp, *law) for h, dp in
         ((xs, PS - p1), (-xs, p1 - PR), (-xs, PS - p2), (xs, p2 - PR))]
    q1 = g[0][0] - g[1][0] - (g[0][1] + g[1][1]) * (n1 - p1)
    q2 = g[2][0] - g[3][0] - (g[2][1] + g[3][1]) * (n2 - p2)
    leak = clk * (n1 - n2)
    errs = []
    for stored, inflow, terms in (
            (V0 / BETA * (n1 - p1), dt * (q1 - qp - leak),
             V0 / BETA * (abs(n1) + abs(p1)) + dt * (abs(g[0][0]) + abs(g[1][0]) + abs(qp))),
            (V0 / BETA * (n2 - p2), dt * (q2 + qp + leak),
             V0 / BETA * (abs(n2) + abs(p2)) + dt * (abs(g[2][0]) + abs(g[3][0]) + abs(qp)))):
        errs.append(abs(stored - inflow) / terms)
    return max(errs)


@pytest.mark.parametrize("clk", [0.0, 1e-12], ids=["clk0", "clk1e-12"])
@pytest.mark.parametrize("xs, qj", [(0.0, 0.0), (3e-6, 0.0), (1e-4, 3e-5), (-2e-4, -5e-5),
                                    (5e-4, 1e-4)])
@pytest.mark.parametrize("newton", [False, True], ids=["linimp", "newton"])
def test_static_solution_is_a_fixed_point_of_the_port_step(clk, xs, qj, newton):
    # symmetric jack moving steadily (piston flow QJ into chamber 2, out of chamber 1): at the
    # static solution every port's net inflow is zero, V/β·dP/dt = 0, so a step must not move
    # the ports, and the reported QJ is the static one
    args = hf.hf_args(GEOM.replace(clk=clk), FLUID)
    p1, p2, flag = hf.static_solve(xs, qj, PS, PR, args)
    assert flag == 0
    q_s1, q_1r, q_s2, q_2r = hf.port_flows(xs, p1, p2, PS, PR, args)
    # scale: the pressure change one edge's flow would give in a step, dt·β/V·Q_edge
    scale = DT * BETA / V0 * (abs(q_s1) + abs(q_1r) + abs(q_s2) + abs(q_2r) + 1e-12)
    tr = _run(xs, p1, p2, 3, qp=qj, newton=newton, clk=clk)
    assert np.all(np.abs(tr[:, 0] - p1) < 1e-9 * scale + 1e-6)
    assert np.all(np.abs(tr[:, 1] - p2) < 1e-9 * scale + 1e-6)
    assert tr[-1, 2] == pytest.approx(qj + clk * (p1 - p2), rel=1e-9, abs=1e-15)


@pytest.mark.parametrize("start", [(0.0, PS), (PS - 1e5, 1e5), (30e6, -5e4)])
def test_port_step_is_stable_and_monotone_at_stalled_wide_open_edge(start):
    # beta/V dQ/dΔp dt ~ 3.3 here: explicit Euler would oscillate; the L-stable step must
    # approach the static solution monotonically, without overshoot, each step keeping the
    # chamber continuity
    xs = 5e-4
    s1, s2, _ = hf.static_solve(xs, 0.0, PS, PR, ARGS)
    tr = _run(xs, *start, 3000)
    for col, target, p0 in ((0, s1, start[0]), (1, s2, start[1])):
        path = np.concatenate([[p0], tr[:, col]])
        direction = np.sign(target - p0)
        steps = np.diff(path) * direction
        assert np.all(steps >= -1e-6)  # monotone
        assert np.all((target - path) * direction >= -1e-3)  # no overshoot [Pa]
        assert path[-1] == pytest.approx(target, abs=1e-3)
    old = start
    for k in range(0, 50):
        new = tr[k, 0], tr[k, 1]
        assert _continuity_error(xs, old, new, 0.0, DT) < 1e-12
        old = new


@pytest.mark.parametrize("clk", [0.0, 1e-12, 1e-11], ids=["clk0", "clk1e-12", "clk1e-11"])
@pytest.mark.parametrize("xs, qp", [(2e-6, 0.0), (5e-5, 1e-5), (-3e-4, -4e-5)])
def test_port_step_converges_to_static_solution_with_piston_flow_held(clk, xs, qp):
    # piston flow held constant (qp = 0: piston held still). Near null the port time constant
    # V/(beta dQ/dΔp) is ~1 s, so take long (L-stable) steps
    args = hf.hf_args(GEOM.replace(clk=clk), FLUID)
    s1, s2, flag = hf.static_solve(xs, qp, PS, PR, args)
    assert flag == 0
    tr = _run(xs, 1e7, 1e7, 3000, dt=1e-2, qp=qp, clk=clk)
    assert tr[-1, 0] == pytest.approx(s1, abs=1.0)
    assert tr[-1, 1] == pytest.approx(s2, abs=1.0)
    q_s1, q_1r, _, _ = hf.port_flows(xs, tr[-1, 0], tr[-1, 1], PS, PR, args)
    # the reported QJ is the valve's flow out of port 1 (converged: the linearisation is exact)
    assert tr[-1, 2] == pytest.approx(q_s1 - q_1r, rel=1e-6, abs=1e-12)
    assert tr[-1, 2] == pytest.approx(qp + clk * (s1 - s2), rel=1e-6, abs=1e-12)
    old = (1e7, 1e7)
    for k in range(20):  # each step keeps the chamber continuity, also far from the solution
        new = tr[k, 0], tr[k, 1]
        assert _continuity_error(xs, old, new, qp, 1e-2, clk) < 1e-12
        old = new


@pytest.mark.parametrize("void", [True, False], ids=["void", "clip"])
def test_port_step_stays_at_cavitation_floor_when_enabled(void):
    # chamber 1 drained by the piston faster than the valve can refill it
    tr = _run(1e-5, 1e6, 1e6, 500, qp=2e-4, void=void)
    assert tr[-1, 0] == P_CAV
    assert np.all(tr[:, 0] >= P_CAV) and np.all(tr[:, 1] >= P_CAV)
    if void:
        # the void grows by what the valve does not supply: the drained volume less the inflow
        q_s1, q_1r, _, _ = hf.port_flows(1e-5, P_CAV, tr[-1, 1], PS, PR, ARGS)
        growth = tr[-1, 3] - tr[-2, 3]
        assert growth == pytest.approx(DT * (2e-4 - (q_s1 - q_1r)), rel=1e-9, abs=0)
    else:
        assert np.all(tr[:, 3] == 0.0)
    free = _run(1e-5, 1e6, 1e6, 50, qp=2e-4, cav=False)
    assert free[-1, 0] < P_CAV
    assert np.all(free[:, 3:] == 0.0)


@pytest.mark.parametrize("newton", [False, True], ids=["linimp", "newton"])
def test_halving_dt_gives_close_trajectories(newton):
    def xs(t):  # spool sweeps through null and out to nearly full opening
        return 4e-4 * math.sin(2 * math.pi * 20.0 * t)

    coarse = _run(xs, 1e7, 1e7, 2500, dt=DT, qp=2e-5, newton=newton)
    fine = _run(xs, 1e7, 1e7, 5000, dt=DT / 2, qp=2e-5, newton=newton)[1::2]
    err = np.max(np.abs(coarse[:, :2] - fine[:, :2]))
    assert err < 0.02 * PSR
    np.testing.assert_allclose(coarse[-1, :2], fine[-1, :2], atol=2e-3 * PSR)


def test_hf_args_rejects_wrong_types():
    with pytest.raises(ParameterError, match="HFGeometry"):
        hf.hf_args(Fluid(), FLUID)
    with pytest.raises(ParameterError, match="Fluid"):
        hf.hf_args(GEOM, GEOM)
    with pytest.raises(ParameterError, match="Supply"):
        hf.null_pressure_gain(GEOM, FLUID, None)


def test_hf_args_packs_twelve_floats_with_cavitation_floor():
    args = hf.hf_args(GEOM, FLUID)
    assert len(args) == 12 and all(isinstance(a, float) for a in args)
    assert args[11] == FLUID.p_cav == FLUID.pvap - 101325.0  # the default floor


def _flow(h, dp, w, c_r, cd, rho, mu, re_cr):
    """The documented edge law, written out here independently of the package's kernels."""
    hp = max(h, 0.0)
    a2 = w * w * (hp * hp + c_r * c_r)
    rt = rho / (2.0 * cd * cd * a2)
    rl = 12.0 * mu * max(-h, 0.0) / (w * c_r**3) + max(re_cr, hf.RE_CR_MIN) * mu * w / (
        4.0 * cd * cd * a2)
    return 2.0 * dp / (rl + math.sqrt(rl * rl + 4.0 * rt * abs(dp)))


def _port_balance(port, xs, p, other, qj, ps, pr, args):
    """Port continuity residual F(p) [m^3/s] and the flows it balances (scale)."""
    law = args[:6]
    clk = args[10]
    if port == 1:
        q_s = _flow(xs - args[6], ps - p, *law)
        q_r = _flow(-xs - args[7], p - pr, *law)
        qo = qj + clk * (p - other)
    else:
        q_s = _flow(-xs - args[8], ps - p, *law)
        q_r = _flow(xs - args[9], p - pr, *law)
        qo = -qj - clk * (other - p)
    return q_s - q_r - qo, abs(q_s) + abs(q_r) + abs(qo)


CONTINUITY_RTOL = 1e-10  # stated continuity tolerance of the static solution [-]


def _assert_port_continuity(port, xs, p, other, qj, ps, pr, args):
    # continuity to 1e-10 of the flows it balances, or else the root lies within a few
    # rounding units of the pressure drops (16 eps (|PS| + |PR| + |p|)): then the flows change
    # faster than one rounding step of p can follow and p is as exact as a double can be
    f, scale = _port_balance(port, xs, p, other, qj, ps, pr, args)
    if abs(f) <= CONTINUITY_RTOL * scale:
        return
    d = 16.0 * EPS * (abs(ps) + abs(pr) + abs(p))
    f_lo, _ = _port_balance(port, xs, p - d, other, qj, ps, pr, args)
    f_hi, _ = _port_balance(port, xs, p + d, other, qj, ps, pr, args)
    assert f_lo >= 0.0 >= f_hi, (port, xs, qj, p, f, scale)


@given(log_cr=st.floats(-10.0, -3.0), w=st.floats(1e-5, 1.0),
       re_cr=st.one_of(st.just(0.0), st.floats(1e-6, 1e4)),
       laps=st.lists(st.floats(-2e-5, 2e-5), min_size=4, max_size=4),
       clk=st.sampled_from([0.0, 1e-13, 1e-11, 1e-9]), seed=st.integers(0, 2**31))
@settings(max_examples=100)
def test_static_continuity_holds_over_the_declared_ranges(log_cr, w, re_cr, laps, clk, seed):
    # any clearance down to the sharp-edge limit (c_r = 1e-10 m, Re_cr = 0), width, laps,
    # leakage and supply (down to PS < PR): never unconverged, never NaN, and both ports'
    # continuity holds at every point not clipped at the cavitation floor
    c_r = 10.0**log_cr
    geom = HFGeometry(w=w, c_r=c_r, clk=clk, lap_s1=laps[0], lap_1r=laps[1], lap_s2=laps[2],
                      lap_2r=laps[3])
    args = hf.hf_args(geom, Fluid(re_cr=re_cr))
    rng = np.random.default_rng(seed)
    n = 60
    xs = rng.uniform(-6e-4, 6e-4, n)
    xs[:10] *= 1e-4  # near null, where the clearance matters most
    qj = rng.uniform(-3e-4, 3e-4, n) * rng.choice([1.0, 1e-3, 0.0], n)
    ps = rng.uniform(-1e5, 3e7, n)
    pr = rng.uniform(-5e4, 1e6, n)
    p1, p2, flag = hf.static_map(xs, qj, ps, pr, args)
    # without leakage every point converges; with it, a nearly sealed, stiff port (CLk times its
    # flow-pressure stiffness >> 1) can make the leak flow unresolvable in double precision:
    # such points must say so (flag 2) rather than return a wrong pressure
    if clk == 0.0:
        assert not np.any(flag == 2)
    assert np.all(np.isfinite(p1)) and np.all(np.isfinite(p2))
    assert np.all(p1 >= args[11]) and np.all(p2 >= args[11])
    for i in range(n):
        if flag[i] == 2:
            continue
        if p1[i] > args[11] and p2[i] > args[11]:  # a clipped port also shifts the leak
            _assert_port_continuity(1, xs[i], p1[i], p2[i], qj[i], ps[i], pr[i], args)
            _assert_port_continuity(2, xs[i], p2[i], p1[i], qj[i], ps[i], pr[i], args)
        elif args[10] == 0.0:
            for port, p, other in ((1, p1[i], p2[i]), (2, p2[i], p1[i])):
                if p > args[11]:
                    _assert_port_continuity(port, xs[i], p, other, qj[i], ps[i], pr[i], args)


@pytest.mark.parametrize("xs", [-4e-4, -1e-5, 3e-7, 4e-4])
@pytest.mark.parametrize("clk", [0.0, 1e-12])
def test_static_continuity_at_small_clearance_where_the_closed_form_failed(xs, clk):
    # c_r = 1e-9 m: a sealed edge (R ~ 1e25 Pa s/m^3) in series with an open one; the former
    # closed-form solution broke continuity by 2e-3 relative here and moved P12 by 0.23 MPa
    args = hf.hf_args(HFGeometry(c_r=1e-9, clk=clk), Fluid())
    for qj in np.linspace(-2e-4, 2e-4, 21):
        p1, p2, flag = hf.static_solve(xs, qj, PS, PR, args)
        # with leakage a few points near a sealed, stiff port are flagged 2 (the leak flow is
        # not resolvable in double precision there); without, none
        assert flag != 2 or clk > 0.0
        if flag == 0:
            _assert_port_continuity(1, xs, p1, p2, qj, PS, PR, args)
            _assert_port_continuity(2, xs, p2, p1, qj, PS, PR, args)
