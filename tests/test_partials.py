"""Each static law's partials, written beside the law, against central differences of the same
compiled law (hypothesis over the law's smooth region; a sign flip or a 1 % change fails).

The laws: the pressure laws (:func:`servovalve.valves.simplified.pressure_partials` of
``pressure_p12``), C5q (:func:`servovalve.valves.c5q.c5q_partials` of ``c5q_flow``), the HF edge
(:func:`servovalve.valves.hf.edge_partials` of its resistances and flow) and SQ's port flows
(:func:`servovalve.formulations.sq.port_partials` of ``edge_flows``). The pressure models come from
the registry: a model added there is checked too.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from servovalve.params import SimplifiedGains
from servovalve.valves.registry import MODELS, Valve

REL = 1e-5  # central differences of these smooth laws agree to ~1e-8; 1 % is far outside
G = SimplifiedGains()
ARGS = G.kernel_args()
GPQ = G.gp / G.gq


def _args(leak: float) -> tuple:
    """Kernel gains with a cross-port leak CLk = leak·0.5/GPQ (GPQ·CLk up to 0.5)."""
    return (G.gp, G.gq, G.xss, leak * 0.5 / GPQ, G.pvap)
PRESSURE_MODELS = [m.name for m in MODELS.values() if m.formulation == "pressure"]


def _close(a: float, b: float, scale: float) -> bool:
    return abs(a - b) <= REL * max(abs(a), abs(b)) + 1e-9 * scale


def test_the_pressure_models_are_found():
    assert PRESSURE_MODELS == ["linear", "A", "C1", "C2", "C3", "C5"]


@pytest.mark.parametrize("name", PRESSURE_MODELS)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(u=st.floats(-1.0, 1.0), q=st.floats(-1.0, 1.0), s=st.floats(0.2, 1.3),
       leak=st.sampled_from([0.0, 0.3, 1.0]))
def test_pressure_law_partials_match_differences(name, u, q, s, leak):
    from servovalve.valves.simplified import pressure_p12, pressure_partials

    args = _args(leak)
    code = MODELS[name.lower()].code
    xss = G.xss
    # a flow near the one the opening passes at zero load, so that the law is mostly unsaturated
    xs, psr = 4.0 * xss * u, G.psr_nom * s
    qj = G.gq * (xs * psr / G.psr_nom + 0.8 * q * xss * s)
    hx, hq, hp = 1e-4 * xss, 1e-10, 1e-3 * psr
    assume(abs(abs(xs) - xss) > 4 * hx)  # the kink of max(|xS|, xSS)
    fx, fq, fp, p_free, psat = pressure_partials(code, xs, qj, psr, *args)
    assume(abs(p_free) < 0.98 * psat)  # the law is saturated beyond

    def p(x, qq, pp):
        return pressure_p12(code, x, qq, pp, *args)

    scale = abs(p(xs, qj, psr)) + psr
    assert _close(fx, (p(xs + hx, qj, psr) - p(xs - hx, qj, psr)) / (2 * hx), scale / xss)
    assert _close(fq, (p(xs, qj + hq, psr) - p(xs, qj - hq, psr)) / (2 * hq), scale / 1e-4)
    assert _close(fp, (p(xs, qj, psr + hp) - p(xs, qj, psr - hp)) / (2 * hp), 1.0)


def test_an_unknown_pressure_law_code_raises():
    from servovalve.valves.simplified import pressure_partials

    with pytest.raises(ValueError, match="no pressure law has code 17"):
        pressure_partials(17, 1e-5, 0.0, 20e6, *ARGS)


@settings(max_examples=80, deadline=None)
@given(u=st.floats(-1.0, 1.0), p=st.floats(-1.0, 1.0), s=st.floats(0.2, 1.3),
       leak=st.sampled_from([0.0, 0.3, 1.0]))
def test_c5q_partials_match_differences(u, p, s, leak):
    from servovalve.valves.c5q import c5q_flow, c5q_partials

    args = _args(leak)
    xss = G.xss
    xs, p12, psr = 8.0 * xss * u, 0.9 * G.psr_nom * p, G.psr_nom * s
    hx, hp, hs = 1e-4 * xss, 1e-3 * G.psr_nom, 1e-3 * psr
    assume(abs(abs(xs) - xss) > 4 * hx)

    def f(x, pp, ss):
        return c5q_flow(x, pp, ss, *args)

    kq, kc, kpsr = c5q_partials(xs, p12, psr, *args)
    scale = G.gq * xss
    assert _close(kq, (f(xs + hx, p12, psr) - f(xs - hx, p12, psr)) / (2 * hx), scale / xss)
    assert _close(kc, -(f(xs, p12 + hp, psr) - f(xs, p12 - hp, psr)) / (2 * hp), scale / psr)
    assert _close(kpsr, (f(xs, p12, psr + hs) - f(xs, p12, psr - hs)) / (2 * hs), scale / psr)


@settings(max_examples=150, deadline=None)
@given(u=st.floats(-1.0, 1.0), d=st.floats(-1.0, 1.0))
def test_hf_edge_partials_match_differences_of_the_edge_law(u, d):
    from servovalve.params import Fluid, HFGeometry
    from servovalve.valves.hf import edge_constants, edge_flow, edge_partials, edge_resistances

    g, fl = HFGeometry(), Fluid()
    k = edge_constants(g.w, g.c_r, g.cd, fl.rho, fl.mu, fl.re_cr)
    h = 3e-4 * u * abs(u)  # openings and overlaps, dense near null
    dp = 25e6 * d * abs(d)
    hh = max(1e-4 * abs(h), 1e-10)
    assume(abs(h) > 4 * hh)  # the overlap term's kink at h = 0 (tested below)
    # the laminar-turbulent crossover drop R_l²/(4 R_t): a step far below it near Δp = 0, where
    # the law bends on that scale
    rl, rt = edge_resistances(h, *k)
    dpt = rl * rl / (4.0 * rt)
    hd = 1e-4 * abs(dp) if abs(dp) > 10.0 * dpt else 1e-7 * dpt

    def q(x, p):
        return edge_flow(x, p, g.w, g.c_r, g.cd, fl.rho, fl.mu, fl.re_cr)

    q0, dq_dp, dq_dh = edge_partials(h, dp, *k)
    assert q0 == pytest.approx(q(h, dp), rel=1e-14, abs=0.0)
    scale = abs(q0) + 1e-12
    assert _close(dq_dp, (q(h, dp + hd) - q(h, dp - hd)) / (2 * hd), scale / (abs(dp) + dpt))
    assert _close(dq_dh, (q(h + hh, dp) - q(h - hh, dp)) / (2 * hh), scale / (abs(h) + 1e-6))


def test_hf_edge_partial_at_null_is_the_mean_of_the_one_sided_slopes():
    from servovalve.params import Fluid, HFGeometry
    from servovalve.valves.hf import edge_constants, edge_flow, edge_partials

    g, fl = HFGeometry(), Fluid()
    k = edge_constants(g.w, g.c_r, g.cd, fl.rho, fl.mu, fl.re_cr)
    dp, hh = 10e6, 1e-10

    def q(x):
        return edge_flow(x, dp, g.w, g.c_r, g.cd, fl.rho, fl.mu, fl.re_cr)

    right, left = (q(hh) - q(0.0)) / hh, (q(0.0) - q(-hh)) / hh
    assert left != pytest.approx(right, rel=0.1)  # a real kink
    assert edge_partials(0.0, dp, *k)[2] == pytest.approx(0.5 * (left + right), rel=1e-4)


@pytest.mark.parametrize("wear", [0.0, 1.8e-6])  # healthy; land wear 0.6 (under-lap u)
@settings(max_examples=100, deadline=None)
@given(u=st.floats(-1.0, 1.0), a=st.floats(0.02, 0.98), b=st.floats(0.02, 0.98),
       s=st.floats(0.3, 1.3))
def test_sq_port_partials_match_differences_of_its_edge_flows(wear, u, a, b, s):
    from servovalve.formulations import sq

    v = Valve()
    if wear:
        v = Valve.from_hf(v.geometry.replace(lap_s1=-wear, lap_1r=-wear, lap_s2=-wear,
                                             lap_2r=-wear))
        assert sq.null_underlap(v) == pytest.approx(wear, rel=1e-12)
    xss = v.gains.xss
    psr = v.supply.psr_nom * s
    pr = v.supply.pr
    ps = pr + psr
    xs, p1, p2 = 8.0 * xss * u, pr + a * psr, pr + b * psr
    args, _clk = sq.edge_args(v)

    def flows(x, q1p, q2p, pps):
        e = sq.edge_flows(x, q1p, q2p, pps, pr, args)
        return e[0] - e[1], e[2] - e[3]

    d = sq.port_partials(xs, p1, p2, ps, pr, v)
    hx, hp = 1e-4 * xss, 1e-4 * psr
    scale = v.gains.gq * xss
    for i, (kx, kp, ks) in enumerate((("dq1_dxs", "dq1_dp1", "dq1_dps"),
                                      ("dq2_dxs", "dq2_dp2", "dq2_dps"))):
        fx = (flows(xs + hx, p1, p2, ps)[i] - flows(xs - hx, p1, p2, ps)[i]) / (2 * hx)
        if i == 0:
            fp = (flows(xs, p1 + hp, p2, ps)[0] - flows(xs, p1 - hp, p2, ps)[0]) / (2 * hp)
        else:
            fp = (flows(xs, p1, p2 + hp, ps)[1] - flows(xs, p1, p2 - hp, ps)[1]) / (2 * hp)
        fs = (flows(xs, p1, p2, ps + hp)[i] - flows(xs, p1, p2, ps - hp)[i]) / (2 * hp)
        assert _close(d[kx], fx, scale / xss), kx
        assert _close(d[kp], fp, scale / psr), kp
        assert _close(d[ks], fs, scale / psr), ks
    assert d["clk"] == v.gains.clk
    assert math.isfinite(sum(d.values()))
