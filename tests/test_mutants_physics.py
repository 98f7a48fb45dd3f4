"""Physics checks of the valve laws, their linearisation and the bench that a mutated law fails.

Each reference is independent of the code under test: a closed form of the law, a finite
difference of the valve's own flow law written here, or a conservation balance. Comparisons of
the tiny SI quantities (flow-pressure coefficients ~1e-13 m^3/(s Pa)) pass ``abs=0``:
``pytest.approx``'s default absolute tolerance of 1e-12 would accept any value of that size.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from servovalve.bench.run import run_valve
from servovalve.bench.scenario import default_scenario
from servovalve.linear import linearize, operating_point, valve_coefficients
from servovalve.valves.registry import get_model, model_names

CLK = 2e-13  # cross-port leakage [m^3/(s Pa)]: the size of the valve's own Kc at null
SC = default_scenario().updated(hf={"clk": CLK})


def _port_flows(name: str, valve):
    """(f1, f2)(xs, p1, p2, ps, pr): the valve's net flows into ports 1 and 2 [m^3/s] without
    the cross-port leak — HF's four edges, or SQ's square-root orifices written out here."""
    if get_model(name).formulation == "hf":
        from servovalve.valves.hf import hf_args, port_flows

        args = hf_args(valve.geometry, valve.fluid)

        def flows(xs, p1, p2, ps, pr):
            a, b, c, d = port_flows(xs, p1, p2, ps, pr, args)
            return a - b, c - d

        return flows
    g, sup = valve.gains, valve.supply
    k = g.gq * math.sqrt(2.0 / sup.psr_nom)  # K = GQ·sqrt(2/PSR_nom): Kq0 = GQ at null
    dp0 = 1e-6 * sup.psr_nom  # the rounding of the orifice at zero drop (docs/theory.md §5.9)

    def phi(dp):
        return math.copysign(math.sqrt(abs(dp) + dp0) - math.sqrt(dp0), dp)

    # the null band (docs/theory.md §5.9): the four edges at null pass the stated leakage ql at
    # Δp = PSR/2 each, the null pressure gain is GP, the band's width NULL_WIDTH·a
    from servovalve.formulations.sq import NULL_WIDTH

    psr = sup.psr_nom
    a = g.ql / (2.0 * k * (math.sqrt(0.5 * psr + dp0) - math.sqrt(dp0)))
    r, q2 = g.gp * a / psr, (NULL_WIDTH * a) ** 2

    def flows(xs, p1, p2, ps, pr):
        d = xs * (xs * xs + r * q2) / (xs * xs + q2)
        s = math.sqrt(d * d + 4.0 * a * a)
        hp, hm = 0.5 * (s + d), 0.5 * (s - d)
        return (k * (hp * phi(ps - p1) - hm * phi(p1 - pr)),
                k * (hm * phi(ps - p2) - hp * phi(p2 - pr)))

    return flows


def _load_flow_law(name: str, valve, op):
    """QJ(xs, P12, PSR) of model ``name`` about ``op``, from its law written independently (the
    pressure models through their P12 law, inverted by the differences of the caller)."""
    f = get_model(name).formulation
    if f == "flow":  # C5q, paper §4: QJ = (P*·xS − K·P12)/g, K = max(|xS|, xSS) + CLk·g
        g = valve.gains
        gg = g.gp / g.gq * g.xss

        def qj(xs, p12, psr):
            k = max(abs(xs), g.xss) + g.clk * gg
            return (max(psr, g.pvap) * xs - k * p12) / gg

        return qj
    flows = _port_flows(name, valve)
    pr = valve.supply.pr
    pm = 0.5 * (op.p1 + op.p2)

    def ql(xs, p12, psr):
        # load flow (Q1 − Q2)/2 with the leak CLk·P12 from port 1 to port 2, P1 + P2 held
        f1, f2 = flows(xs, pm + 0.5 * p12, pm - 0.5 * p12, pr + psr, pr)
        leak = valve.geometry.clk * p12 if f == "hf" else valve.gains.clk * p12
        return 0.5 * ((f1 - leak) - (f2 + leak))

    return ql


@pytest.mark.parametrize("name", model_names())
@pytest.mark.parametrize("fr", [0.0, 2000.0, -6000.0])
def test_valve_coefficients_are_the_slopes_of_the_law_with_a_leak(name, fr):
    """Kq = ∂QJ/∂xS, Kc = −∂QJ/∂P12, Kpsr = ∂QJ/∂PSR at the operating point, with a cross-port
    leak as large as Kc itself, against central differences of the law (every model)."""
    m = get_model(name)
    valve = run_valve(m, SC)
    assert (valve.geometry.clk if m.formulation == "hf" else valve.gains.clk) == CLK
    op = operating_point(name, SC, fr=fr, valve=valve)
    c = valve_coefficients(name, op, SC, valve=valve)
    hx = 1e-11 if op.xs == 0 else min(1e-11, 1e-4 * abs(op.xs))
    if m.formulation == "pressure":
        def p(xs, q, psr):
            return float(m.steady_p12(xs, q, psr, valve)[0])

        hq, hp = 1e-9, 1e2
        fx = (p(op.xs + hx, 0.0, op.psr) - p(op.xs - hx, 0.0, op.psr)) / (2 * hx)
        fq = (p(op.xs, hq, op.psr) - p(op.xs, -hq, op.psr)) / (2 * hq)
        fp = (p(op.xs, 0.0, op.psr + hp) - p(op.xs, 0.0, op.psr - hp)) / (2 * hp)
        want = {"kq": -fx / fq, "kc": -1.0 / fq, "kpsr": -fp / fq}
        tol = 1e-6
    else:
        q = _load_flow_law(name, valve, op)
        p12 = op.p12
        want = {"kq": (q(op.xs + hx, p12, op.psr) - q(op.xs - hx, p12, op.psr)) / (2 * hx),
                "kc": -(q(op.xs, p12 + 10.0, op.psr) - q(op.xs, p12 - 10.0, op.psr)) / 20.0,
                "kpsr": (q(op.xs, p12, op.psr + 10.0) - q(op.xs, p12, op.psr - 10.0)) / 20.0}
        # HF's edge law is not twice differentiable at h = 0 (theory.md §5.4): O(h) there
        tol = 1e-3 if (m.formulation == "hf" and op.xs == 0.0) else 1e-6
    assert want["kc"] > 0
    for k, v in want.items():
        # Kpsr vanishes with xS (at null): there a rounding floor far below its size elsewhere
        floor = 1e-22 if k == "kpsr" else 0.0
        assert getattr(c, k) == pytest.approx(v, rel=tol, abs=floor), (name, k)


@pytest.mark.parametrize("name", [n for n in model_names()
                                  if get_model(n).formulation in ("hf", "sq")])
@pytest.mark.parametrize("fr", [2000.0, -6000.0])
def test_port_pressure_rows_of_the_plant_are_the_chamber_balances(name, fr):
    """The plant's P1, P2 rows are the Jacobian of the chamber balances
    dP1/dt = β/V1·(Q1 − A1·v − CLk·(P1 − P2)), dP2/dt = β/V2·(Q2 + A2·v + CLk·(P1 − P2)),
    with Q1, Q2 the valve's net port flows (differenced here) and the leak's sign mattering."""
    m = get_model(name)
    valve = run_valve(m, SC)
    lm = linearize(name, SC, fr=fr)
    op = lm.point
    assert op.xs != 0.0
    a, b = np.asarray(lm.plant.A), np.asarray(lm.plant.B)
    st = list(lm.plant.state_labels)
    inp = list(lm.plant.input_labels)
    j, fl = SC.jack, SC.fluid
    x = op.xj if SC.numerics.variable_capacity else 0.0
    k1, k2 = fl.beta / (j.v0 + j.a1 * x), fl.beta / (j.v0 - j.a2 * x)
    flows = _port_flows(name, valve)
    pr = valve.supply.pr
    ps = pr + op.psr
    hx, hp = min(1e-11, 1e-4 * abs(op.xs)), 10.0

    def d(i, dxs=0.0, dp1=0.0, dp2=0.0, dps=0.0, h=1.0):
        hi = flows(op.xs + dxs, op.p1 + dp1, op.p2 + dp2, ps + dps, pr)[i]
        lo = flows(op.xs - dxs, op.p1 - dp1, op.p2 - dp2, ps - dps, pr)[i]
        return (hi - lo) / (2 * h)

    rows = {
        "p1": (k1, 0, -j.a1, -CLK, CLK),
        "p2": (k2, 1, j.a2, CLK, -CLK),
    }
    for row, (k, i, av, l1, l2) in rows.items():
        r = st.index(row)
        assert a[r, st.index("xs")] == pytest.approx(k * d(i, dxs=hx, h=hx), rel=1e-6, abs=0)
        assert a[r, st.index("dxj")] == pytest.approx(k * av, rel=1e-12, abs=0)
        own = {"p1": d(i, dp1=hp, h=hp), "p2": d(i, dp2=hp, h=hp)}[row]
        assert a[r, st.index(row)] == pytest.approx(
            k * (own + (l1 if row == "p1" else l2)), rel=1e-6, abs=0), row
        other = "p2" if row == "p1" else "p1"
        assert a[r, st.index(other)] == pytest.approx(
            k * (l2 if row == "p1" else l1), rel=1e-12, abs=0), row
        assert b[r, inp.index("psr")] == pytest.approx(k * d(i, dps=hp, h=hp), rel=1e-6, abs=0)


@pytest.mark.parametrize("xj", [0.0, 0.03, -0.04])
def test_c5q_plant_pressure_row_is_the_capacity_balance(xj):
    """C5q's P12 row is C_h·dP12/dt = Kq·δxS − Kc·δP12 − AJ·δv, C_h = 1/(β(1/V1 + 1/V2)) of the
    two chambers at the jack's position (V1 = V0 + A1·xJ, V2 = V0 − A2·xJ), with the closed-form
    C5q coefficients (paper §4) and a leak."""
    lm = linearize("C5q", SC, xj=xj, fr=1500.0)
    op = lm.point
    st = list(lm.plant.state_labels)
    a = np.asarray(lm.plant.A)
    j, fl = SC.jack, SC.fluid
    assert SC.numerics.variable_capacity
    v1, v2 = j.v0 + j.a1 * xj, j.v0 - j.a2 * xj
    ch = 1.0 / (fl.beta * (1.0 / v1 + 1.0 / v2))
    g = run_valve(get_model("C5q"), SC).gains
    gg = g.gp / g.gq * g.xss
    dm = math.copysign(1.0, op.xs) if abs(op.xs) > g.xss else 0.0
    kq = (max(op.psr, g.pvap) - op.p12 * dm) / gg
    kc = (max(abs(op.xs), g.xss) + g.clk * gg) / gg
    r = st.index("p12")
    assert a[r, st.index("xs")] == pytest.approx(kq / ch, rel=1e-12, abs=0)
    assert a[r, st.index("p12")] == pytest.approx(-kc / ch, rel=1e-12, abs=0)
    assert a[r, st.index("dxj")] == pytest.approx(-j.area / ch, rel=1e-12, abs=0)
    # the capacity itself, as the linear model's C5q law uses it (two chambers in series)
    from servovalve.valves.c5q import capacity

    assert capacity(xj, j.a1, j.a2, j.v0, fl.beta, True) == pytest.approx(ch, rel=1e-14, abs=0)


def test_recorded_current_is_the_saturated_controller_law():
    """Each step's current is i = sat(GA·(Com − XJ), ±imax) with the command at the step's end
    and the jack position measured at its start (the digital controller's one-sample hold)."""
    from servovalve.bench import simulate

    sc = default_scenario().updated(numerics={"t_end": 0.05, "record_dt": 1e-5})
    assert sc.numerics.dt == 1e-5
    r = simulate("C5q", sc)
    ga, imax = sc.controller.ga, sc.ehsv.imax
    want = np.clip(ga * (r.Com[1:] - r.XJ[:-1]), -imax, imax)
    assert np.abs(r.I[1:]).max() == imax and (np.abs(r.I[1:]) < imax).any()  # both branches
    assert r.I[1:] == pytest.approx(want, rel=1e-12, abs=1e-15 * imax)


@pytest.mark.parametrize("name", [n for n in model_names()
                                  if get_model(n).formulation in ("hf", "sq")])
def test_reported_flow_closes_the_port_1_balance_with_a_leak(name):
    """Port 1's oil balance, step by step: QJ = V1/β·dP1/dt + A1·v + CLk·(P1 − P2) (backward
    Euler, chamber volume at the start of the step), with a cross-port leak and no void."""
    from servovalve.bench import simulate

    sc = SC.updated(numerics={"t_end": 0.05, "record_dt": 1e-5})
    h = sc.numerics.dt
    assert h == 1e-5
    r = simulate(name, sc)
    j, fl = sc.jack, sc.fluid
    assert r.P1.min() > sc.fluid.p_cav and r.P2.min() > sc.fluid.p_cav  # liquid throughout
    v1 = j.v0 + j.a1 * r.XJ[:-1]
    want = (v1 / fl.beta * np.diff(r.P1) / h + j.a1 * r.DXJ[1:]
            + CLK * (r.P1[1:] - r.P2[1:]))
    scale = np.abs(r.QJ).max()
    assert scale > 1e-5
    # the recorded signals are the step's own: the identity holds to rounding
    assert r.QJ[1:] == pytest.approx(want, rel=0, abs=1e-12 * scale)
    assert np.abs(CLK * (r.P1 - r.P2)).max() > 1e-3 * scale  # the leak is not negligible


@pytest.mark.parametrize("name", [n for n in model_names()
                                  if get_model(n).formulation in ("hf", "sq")])
@pytest.mark.parametrize("void", [True, False])
def test_port_pressures_never_go_below_the_cavitation_floor(name, void):
    """Through the paper's supply dip chamber 2 cavitates: with the void model or with clipping,
    no recorded port pressure is below the floor P_cav, and chamber 2 reaches it."""
    from servovalve.bench import simulate

    sc = default_scenario().updated(numerics={"cavitation_void": void, "t_end": 0.5})
    r = simulate(name, sc)
    pc = sc.fluid.p_cav
    assert r.P1.min() >= pc and r.P2.min() >= pc
    assert r.P2.min() == pc
