"""Physics of the high-fidelity four-edge valve (SPEC §4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from servovalve.params import Fluid, HFGeometry, ParameterError, Supply
from servovalve.valves import hf
from servovalve.valves.gains import analytic_gains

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
# sharp-edge limit: c_r -> 0 and Re_cr -> 0 make the law the ideal turbulent orifice (SPEC §4)
SHARP = hf.hf_args(HFGeometry(c_r=1e-9), Fluid(re_cr=1e-6))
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


@given(xs_mag=st.floats(2e-5, 5e-4), frac=st.floats(0.05, 0.95), sign=st.sampled_from([-1, 1]))
def test_hf_matches_ideal_critical_centre_law_in_sharp_edge_limit(xs_mag, frac, sign):
    # QJ = Cd w xS sqrt((PS - sgn(xS) P12)/rho): both open edges pass QJ, closed edges leak ~0
    xs = sign * xs_mag
    q_noload = CD * W * xs * math.sqrt(PS / RHO)
    qj = frac * q_noload
    p1, p2, flag = hf.static_solve(xs, qj, PS, PR, SHARP)
    assert flag == 0
    p12 = p1 - p2
    q_ideal = CD * W * xs * math.sqrt((PS - math.copysign(1.0, xs) * p12) / RHO)
    assert q_ideal == pytest.approx(qj, rel=5e-3)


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
    assert q == pytest.approx(q_lam, rel=entrance + 1e-3)
    assert q == pytest.approx(q_lam, rel=0.02)


@pytest.mark.parametrize("dp", [-2e7, -1e5, -10.0, 10.0, 1e5, 2e7])
def test_edge_flow_is_continuous_across_zero_opening(dp):
    q0 = _edge(0.0, dp)
    for eps in (1e-12, 1e-10):
        assert _edge(eps, dp) == pytest.approx(q0, rel=1e-4)
        assert _edge(-eps, dp) == pytest.approx(q0, rel=1e-4)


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
        assert g == pytest.approx(slope, rel=1e-5)


def test_wide_open_stalled_edge_is_stiff_for_explicit_euler():
    # SPEC §4: beta/V dQ/dΔp ~ 3e5-1e6 1/s; explicit Euler would need dt below 2/that
    _, g0 = hf.edge_flow_g(5e-4, 0.0, *ARGS[:6])
    rate = BETA / V0 * g0
    assert 3e5 <= rate <= 1e6
    assert rate * DT > 2.0


# --------------------------------------------------------------------------------------------
# Static solution
# --------------------------------------------------------------------------------------------


def test_null_pressure_gain_close_to_analytic_gp():
    gain = hf.null_pressure_gain(GEOM, FLUID, Supply())
    gp = analytic_gains(GEOM, FLUID, Supply()).gp
    # SPEC §4: about 1.82e12 Pa/m with the defaults (measured 1.8006e12, Richardson-extrapolated
    # slope at xS = 0; a plain central difference at dx = 10 nm gives 1.8156e12)
    assert gain == pytest.approx(1.82e12, rel=0.02)
    assert gain == pytest.approx(gp, rel=0.25)


def test_null_pressure_gain_depends_on_re_cr_as_documented():
    # SPEC §4: about +18 % at Re_cr = 0.1 and -40 % at Re_cr = 50, relative to Re_cr = 12
    # (measured +19.6 % and -40.3 %)
    g12 = hf.null_pressure_gain(GEOM, FLUID, Supply())
    g01 = hf.null_pressure_gain(GEOM, Fluid(re_cr=0.1), Supply())
    g50 = hf.null_pressure_gain(GEOM, Fluid(re_cr=50.0), Supply())
    assert g01 / g12 - 1.0 == pytest.approx(0.18, abs=0.05)
    assert g50 / g12 - 1.0 == pytest.approx(-0.40, abs=0.05)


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
    # S-shape: 90 % of PSR at ~7 um (SPEC §4; measured 6.72 um), where C5 with the analytic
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
# Dynamic form
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("args", [ARGS, ARGS_LK], ids=["clk0", "clk1e-12"])
@pytest.mark.parametrize("xs, qj", [(0.0, 0.0), (3e-6, 0.0), (1e-4, 3e-5), (-2e-4, -5e-5),
                                    (5e-4, 1e-4)])
def test_port_derivatives_vanish_at_static_solution(args, xs, qj):
    # symmetric jack moving steadily: q1_piston = q2_piston = QJ
    p1, p2, flag = hf.static_solve(xs, qj, PS, PR, args)
    assert flag == 0
    d1, d2 = hf.port_derivatives(xs, p1, p2, PS, PR, qj, qj, V0, V0, BETA, args)
    # scale: the rate one edge's flow would give, beta/V Q_edge
    q_s1, q_1r, q_s2, q_2r = hf.port_flows(xs, p1, p2, PS, PR, args)
    scale = BETA / V0 * (abs(q_s1) + abs(q_1r) + abs(q_s2) + abs(q_2r) + 1e-12)
    assert abs(d1) < 1e-9 * scale and abs(d2) < 1e-9 * scale


def _run(xs, p1, p2, n, dt=DT, args=ARGS, qp=0.0, cav=True):
    out = np.empty((n, 3))
    for k in range(n):
        p1, p2, qj = hf.implicit_port_step(xs(k * dt + dt) if callable(xs) else xs, p1, p2, PS,
                                           PR, qp, qp, V0, V0, BETA, dt, args, cav)
        out[k] = p1, p2, qj
    return out


@pytest.mark.parametrize("start", [(0.0, PS), (PS - 1e5, 1e5), (30e6, -5e4)])
def test_implicit_step_is_stable_and_monotone_at_stalled_wide_open_edge(start):
    # beta/V dQ/dΔp dt ~ 3.3 here: explicit Euler would oscillate; backward Euler must approach
    # the static solution monotonically, without overshoot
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


@pytest.mark.parametrize("args", [ARGS, ARGS_LK, hf.hf_args(GEOM.replace(clk=1e-11), FLUID)],
                         ids=["clk0", "clk1e-12", "clk1e-11"])
@pytest.mark.parametrize("xs, qp", [(2e-6, 0.0), (5e-5, 1e-5), (-3e-4, -4e-5)])
def test_implicit_step_converges_to_static_solution_with_piston_held(args, xs, qp):
    # piston flow held constant (qp = 0: piston held still). Near null the port time constant
    # V/(beta dQ/dΔp) is ~1 s, so take long (L-stable) steps
    s1, s2, flag = hf.static_solve(xs, qp, PS, PR, args)
    assert flag == 0
    tr = _run(xs, 1e7, 1e7, 3000, dt=1e-2, args=args, qp=qp)
    assert tr[-1, 0] == pytest.approx(s1, abs=1.0)
    assert tr[-1, 1] == pytest.approx(s2, abs=1.0)
    q_s1, q_1r, _, _ = hf.port_flows(xs, tr[-1, 0], tr[-1, 1], PS, PR, args)
    assert tr[-1, 2] == pytest.approx(q_s1 - q_1r, rel=1e-12, abs=1e-18)
    assert tr[-1, 2] == pytest.approx(qp + args[10] * (s1 - s2), rel=1e-6, abs=1e-12)


def test_implicit_step_stays_at_cavitation_floor_when_enabled():
    # chamber 1 drained by the piston faster than the valve can refill it
    tr = _run(1e-5, 1e6, 1e6, 500, qp=2e-4)
    assert tr[-1, 0] == P_CAV
    assert np.all(tr[:, 0] >= P_CAV) and np.all(tr[:, 1] >= P_CAV)
    free = _run(1e-5, 1e6, 1e6, 50, qp=2e-4, cav=False)
    assert free[-1, 0] < P_CAV


def test_halving_dt_gives_close_trajectories():
    def xs(t):  # spool sweeps through null and out to nearly full opening
        return 4e-4 * math.sin(2 * math.pi * 20.0 * t)

    coarse = _run(xs, 1e7, 1e7, 2500, dt=DT, qp=2e-5)
    fine = _run(xs, 1e7, 1e7, 5000, dt=DT / 2, qp=2e-5)[1::2]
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
    assert args[11] == pytest.approx(FLUID.pvap - 101325.0)


@given(c_r=st.floats(1e-8, 1e-4), w=st.floats(1e-3, 1e-1), re_cr=st.floats(1e-3, 1e3),
       laps=st.lists(st.floats(-2e-5, 2e-5), min_size=4, max_size=4),
       clk=st.sampled_from([0.0, 1e-13, 1e-11, 1e-9]), seed=st.integers(0, 2**31))
def test_static_solver_never_fails_for_any_valid_valve(c_r, w, re_cr, laps, clk, seed):
    # any geometry, laps, leakage and supply (down to PS < PR): converged or flagged
    # cavitation, never NaN
    geom = HFGeometry(w=w, c_r=c_r, clk=clk, lap_s1=laps[0], lap_1r=laps[1], lap_s2=laps[2],
                      lap_2r=laps[3])
    args = hf.hf_args(geom, Fluid(re_cr=re_cr))
    rng = np.random.default_rng(seed)
    n = 300
    xs = rng.uniform(-6e-4, 6e-4, n)
    qj = rng.uniform(-3e-4, 3e-4, n)
    ps = rng.uniform(-1e5, 3e7, n)
    pr = rng.uniform(-5e4, 1e6, n)
    p1, p2, flag = hf.static_map(xs, qj, ps, pr, args)
    assert not np.any(flag == 2)
    assert np.all(np.isfinite(p1)) and np.all(np.isfinite(p2))
    assert np.all(p1 >= args[11]) and np.all(p2 >= args[11])
