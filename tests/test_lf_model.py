"""Model SQ (per-port square-root orifices with a smooth null band) against closed forms and HF."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from servovalve.bench.run import simulate
from servovalve.bench.scenario import default_scenario, load_scenario
from servovalve.compare import error_metrics
from servovalve.formulations.sq import DP0_REL
from servovalve.params import ParameterError
from servovalve.valves.registry import Valve, get_model

ASYM = (__import__("pathlib").Path(__file__).resolve().parents[1] / "src" / "servovalve"
        / "scenarios" / "asymmetric.toml")


def test_sq_is_a_registered_port_model():
    m = get_model("sq")
    assert m.name == "SQ"
    assert m.strategy.has_ports and m.strategy.compressible and m.strategy.needs_gains


# ---- the static law against its closed forms -----------------------------------------------


@pytest.mark.parametrize("ql", [None, 0.0])
def test_null_pressure_gain_is_merritts(ql):
    """At null the four edges are equal (opening a) and each port is a divider:
    dP12/dxS = r·φ/(a·φ') at Δp = PSR/2, with φ = sqrt(Δp + Δp0) − sqrt(Δp0),
    φ' = 1/(2·sqrt(Δp + Δp0)) and r = D'(0); this is GP = PSR_nom·r/a up to the rounding Δp0,
    with the stated null leakage (a from gains.ql) and without it (ql = 0: a = xSS, r = 1)."""
    from servovalve.formulations.sq import null_constants

    v = Valve() if ql is None else Valve(gains=Valve().gains.replace(ql=ql))
    g, psr = v.gains, v.supply.psr_nom
    a, r, q2 = null_constants(v)
    if ql == 0.0:
        assert (a, r) == (g.xss, 1.0)
    else:
        assert a < 0.5 * g.xss and r < 0.5  # the clearance valve's null: narrow, low flow gain

    def secant(h):
        p12, flag = get_model("SQ").steady_p12(np.array([-h, h]), 0.0, psr, v)
        assert not flag.any()
        return (p12[1] - p12[0]) / (2 * h)

    # P12 is odd in xS: the secant's error is O(h²), removed by Richardson's extrapolation
    h = 1e-3 * min(a, math.sqrt(q2))
    slope = (4 * secant(h) - secant(2 * h)) / 3
    d0 = DP0_REL * psr
    s = math.sqrt(psr / 2 + d0)
    exact = 2 * s * (s - math.sqrt(d0)) * r / a
    assert slope == pytest.approx(exact, rel=1e-6)
    assert slope == pytest.approx(g.gp, rel=3e-3)


def test_null_leakage_is_the_stated_one():
    """Ports blocked at null, P1 = P2 = PR + PSR/2 by symmetry: the four edges of opening a pass
    ql = 2·K·a·φ(PSR/2), K = GQ·sqrt(2/PSR_nom) — the HF edges' own null leakage, derived."""
    from servovalve.valves.hf import null_leakage

    v = Valve.from_hf()
    ql, _p12, _flag = get_model("SQ").strategy.hooks.blocked_leakage(
        get_model("SQ"), v, np.array([0.0]), v.supply.psr_nom)
    assert v.gains.ql == pytest.approx(null_leakage(v.geometry, v.fluid, v.supply),
                                       rel=1e-12)
    assert float(ql[0]) == pytest.approx(v.gains.ql, rel=1e-9)


@settings(max_examples=200, deadline=None)
@given(r=st.floats(1e-3, 8.9), x=st.floats(-50.0, 50.0))
def test_null_displacement_is_increasing_odd_and_returns_to_the_spool(r, x):
    """D(xS) = xS·(xS² + r·q²)/(xS² + q²): odd, D'(0) = r, dD/dxS > 0 for r < 9, and
    D − xS = −(1 − r)·q²·xS/(xS² + q²), which falls as 1/xS beyond the band."""
    from servovalve.formulations.sq import null_displacement, null_displacement_slope

    q2 = 1.0
    d = null_displacement(x, r, q2)
    assert null_displacement(-x, r, q2) == -d
    assert null_displacement_slope(x, r, q2) > 0.0
    assert d - x == pytest.approx(-(1 - r) * q2 * x / (x * x + q2), rel=1e-9, abs=1e-12)
    assert null_displacement_slope(0.0, r, q2) == pytest.approx(r, rel=1e-15)
    e = 1e-6
    fd = (null_displacement(x + e, r, q2) - null_displacement(x - e, r, q2)) / (2 * e)
    assert null_displacement_slope(x, r, q2) == pytest.approx(fd, rel=1e-6, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(r=st.floats(1e-3, 8.9), u=st.floats(0.0, 5.0), x=st.floats(-50.0, 50.0))
def test_null_displacement_with_an_underlap_keeps_the_opening_ahead_by_it(r, u, x):
    """With an under-lap u: D = xS·(xS² + r·q²)/(xS² + q²) + u·xS/sqrt(xS² + q²) stays odd and
    increasing, D'(0) = r + u/q, and beyond the band the opening edge is ahead of the spool by
    u (D − xS → sgn(xS)·u)."""
    from servovalve.formulations.sq import null_displacement, null_displacement_slope

    q2 = 1.0
    d = null_displacement(x, r, q2, u)
    assert null_displacement(-x, r, q2, u) == -d
    assert null_displacement_slope(x, r, q2, u) > 0.0
    assert null_displacement_slope(0.0, r, q2, u) == pytest.approx(r + u, rel=1e-15)
    assert d == pytest.approx(null_displacement(x, r, q2) + u * x / math.sqrt(x * x + q2),
                              rel=1e-12, abs=1e-12)
    e = 1e-6
    fd = (null_displacement(x + e, r, q2, u) - null_displacement(x - e, r, q2, u)) / (2 * e)
    assert null_displacement_slope(x, r, q2, u) == pytest.approx(fd, rel=1e-6, abs=1e-9)
    far = 1e4
    assert null_displacement(far, r, q2, u) - far == pytest.approx(
        u + (r - 1.0) / far, abs=1e-6 * (1.0 + u))


@pytest.mark.parametrize("severity", [0.3, 0.6, 1.0])
def test_land_wear_reaches_sqs_null_band_as_the_worn_hf_valve_reads_on_the_stand(severity):
    """Land wear (an under-lap u of the four edges) with analytic gains: SQ's stand reads the
    worn HF valve's null leakage (gains.ql is read on the worn geometry) and its null pressure
    gain (gains.gp times the HF geometry's own lap ratio) with the healthy valve's offset
    between the two laws, and its opening edges keep the under-lap u beyond the band, so the
    no-load flow far from null grows as HF's does, by GQ·u."""
    from servovalve.faults import apply_faults, get_fault
    from servovalve.formulations.sq import (
        blocked_leakage_peak,
        edge_args,
        edge_flows,
        null_constants,
        null_underlap,
    )
    from servovalve.valves import hf as H

    base = default_scenario()
    u = get_fault("land_wear").value_at(severity)
    worn = apply_faults(base, {"land_wear": u}, model="SQ")
    readings = []
    for sc in (base, worn):
        v = sc.valve()
        a, r, q2 = null_constants(v)
        assert 0.0 < r < 9.0

        def secant(h, v=v):
            p12, flag = get_model("SQ").steady_p12(np.array([-h, h]), 0.0, v.supply.psr_nom, v)
            assert not flag.any()
            return (p12[1] - p12[0]) / (2 * h)

        h = 1e-3 * min(a, math.sqrt(q2))
        gp_sq = (4 * secant(h) - secant(2 * h)) / 3
        gp_hf = H.null_pressure_gain(v.geometry, v.fluid, v.supply)
        ql_hf = H.null_leakage(v.geometry, v.fluid, v.supply)
        assert blocked_leakage_peak(v, a, r, q2) == pytest.approx(ql_hf, rel=1e-6)
        readings.append(gp_sq / gp_hf)
    assert null_underlap(worn.valve()) == pytest.approx(u, rel=1e-12)
    # the lap ratio is HF's own: SQ's null gain over HF's is the healthy valve's, to the
    # secants' accuracy
    assert readings[1] == pytest.approx(readings[0], rel=2e-3)
    assert readings[1] > 0.95 and readings[1] < 1.05

    def no_load_flows(sc, xs):
        """(SQ, HF) flow through port 1 at P1 = P2 = (PS + PR)/2 (each edge at PSR/2)."""
        v = sc.valve()
        ga, _clk = edge_args(v)
        ps, pr = v.supply.pr + v.supply.psr_nom, v.supply.pr
        pm = 0.5 * (ps + pr)
        q = edge_flows(xs, pm, pm, ps, pr, ga)
        qh = H.port_flows(xs, pm, pm, ps, pr, H.hf_args(v.geometry, v.fluid))
        return q[0] - q[1], qh[0] - qh[1]

    gq = base.valve().gains.gq
    xs = 40.0 * math.sqrt(null_constants(worn.valve())[2])  # 40 band widths out
    (sq1, hf1), (sq0, hf0) = no_load_flows(worn, xs), no_load_flows(base, xs)
    # each edge at PSR/2 passes K·h·sqrt(PSR/2) = GQ·h: an opening ahead by u passes GQ·u more
    # (HF: the edge's laminar share at this opening is below 1e-3); SQ's band adds
    # (r − 1)·q²/xS to D, a fraction |r − 1|·q/(40·u) < 2 % of u here
    assert hf1 - hf0 == pytest.approx(gq * u, rel=1e-3)
    assert sq1 - sq0 == pytest.approx(gq * u, rel=0.02)


@pytest.mark.parametrize("load", [0.0, 0.3, 0.6])
def test_large_opening_is_the_ideal_critical_centre_orifice(load):
    """|xS| >> xSS: QJ = Cd·w·xS·sqrt((PSR − P12)/ρ) (the closing edges leak xSS²/xS)."""
    v = Valve()
    geo, fl, psr = v.geometry, v.fluid, v.supply.psr_nom
    xs = 5e-4
    qj = geo.cd * geo.w * xs * math.sqrt((1 - load) * psr / fl.rho)
    p12, flag = get_model("SQ").steady_p12(xs, qj, psr, v)
    assert not flag.any()
    # the rounding Δp0 and the closing edges' leak shift P12 by well under 0.5 % of PSR here
    assert float(p12[()] if np.ndim(p12) == 0 else p12[0]) == pytest.approx(load * psr,
                                                                            abs=5e-3 * psr)


# ---- against HF on generated scenarios -------------------------------------------------------


def generated(seed: int, n: int):
    """Seeded scenarios unlike the paper's: sine, ramp and step commands, aiding and opposing
    loads, supply dips of any depth and time, heavier masses, larger volumes, leaky valves and
    coarser steps."""
    rng = np.random.default_rng(seed)
    base = default_scenario()
    out = []
    for i in range(n):
        t_end = 0.6
        kind = ("sine", "ramp", "steps")[i % 3]
        amp = rng.uniform(0.005, 0.03)
        if kind == "sine":
            t = np.linspace(0, t_end, 241)
            com = {"t": t.tolist(), "v": (amp * np.sin(2 * np.pi * rng.uniform(1, 8) * t)).tolist()}
        elif kind == "ramp":
            t1, t2 = rng.uniform(0.02, 0.1), rng.uniform(0.3, 0.45)
            com = {"t": [0, t1, t2, t_end], "v": [0, 0, amp, -amp * rng.uniform(0, 1)]}
        else:
            ts = np.sort(rng.uniform(0.01, 0.5, 3))
            vs = rng.uniform(-0.035, 0.035, 3)
            com = {"initial": 0.0,
                   "steps": [[float(a), float(b)] for a, b in zip(ts, vs, strict=True)]}
        ps = float(rng.uniform(14e6, 28e6))
        td, wd = float(rng.uniform(0.15, 0.45)), float(rng.uniform(0.02, 0.12))
        out.append(base.updated(
            numerics={"t_end": t_end, "dt": float(rng.choice([1e-5, 2e-5, 5e-5])),
                      "record_dt": 1e-4},
            jack={"mass": float(rng.choice([10.0, 30.0, 100.0])),
                  "v0": float(rng.choice([7e-5, 1.5e-4, 4e-4]))},
            hf={"clk": float(rng.choice([0.0, 0.0, 2e-12, 1e-11]))},
            profiles={"com": com,
                      "fr": {"initial": 0.0, "steps": [[float(rng.uniform(0, 0.3)),
                                                        float(rng.uniform(-5000, 5000))]]},
                      "psr": {"initial": ps, "steps": [[td, float(rng.uniform(0.1, 0.6)) * ps],
                                                       [td + wd, ps]]}}))
    return out


def _errors(sc):
    ref = simulate("HF", sc)
    return {m: error_metrics(simulate(m, sc), ref) for m in ("C5q", "SQ")}


@pytest.mark.parametrize("k", range(6))
def test_sq_halves_c5q_error_on_generated_scenarios(k):
    sc = generated(20261215, 6)[k]
    e = _errors(sc)
    sq, c5q = e["SQ"], e["C5q"]
    assert sq["rms_XJ"] <= 0.5 * c5q["rms_XJ"], e
    assert sq["rms_DXJ"] < c5q["rms_DXJ"], e
    assert sq["rms_P12"] <= 1.2 * c5q["rms_P12"], e


def test_sq_halves_c5q_error_on_the_paper_scenario():
    e = _errors(default_scenario())
    sq, c5q = e["SQ"], e["C5q"]
    assert sq["rms_XJ"] <= 0.5 * c5q["rms_XJ"]
    assert sq["rms_DXJ"] < c5q["rms_DXJ"]
    assert sq["rms_P12"] <= 1.2 * c5q["rms_P12"]


# ---- the asymmetric jack ---------------------------------------------------------------------


def _steady_speed(a_fed, a_drained, ps, pr, force, xs, sc):
    """Closed-form steady speed [m/s] of a single-rod jack fed by a critical-centre valve of
    turbulent orifices (K = Cd·w·sqrt(2/ρ)) open by ``xs``: the fed chamber takes
    a_fed·v = K·xs·sqrt(PS − P_fed), the drained one gives a_drained·v = K·xs·sqrt(P_dr − PR),
    and a_fed·P_fed − a_drained·P_dr = F + FDJ + CJ·v, a quadratic in v."""
    geo, fl, j = sc.hf, sc.fluid, sc.jack
    kx = geo.cd * geo.w * math.sqrt(2 / fl.rho) * xs
    s = (a_fed ** 3 + a_drained ** 3) / kx ** 2
    rhs = a_fed * ps - a_drained * pr - force - j.fdj
    return (-j.cj + math.sqrt(j.cj ** 2 + 4 * s * rhs)) / (2 * s)


@pytest.mark.parametrize("model", ["HF", "SQ"])
@pytest.mark.parametrize("ratio", [0.6, 0.35])
def test_asymmetric_steady_speeds_match_the_closed_form(model, ratio):
    sc = load_scenario(ASYM)
    sc = sc.updated(jack={"a2": ratio * sc.jack.a1})
    r = simulate(model, sc)
    t, v, xs = r.t, r["DXJ"], r["XS"]
    j, ps, pr = sc.jack, sc.supply.pr + sc.psr(0.0), sc.supply.pr
    xs_max = sc.ehsv.xs_max
    # slewing windows of the scenario, after the accelerations, spool at its full opening
    for (t0, t1), sign, force in (((0.03, 0.045), 1, 0.0), ((0.22, 0.235), -1, 0.0),
                                  ((0.47, 0.485), 1, 2000.0), ((0.67, 0.685), -1, -2000.0)):
        w = (t > t0) & (t < t1)
        assert np.all(np.abs(xs[w]) > 0.999 * xs_max)
        meas = float(np.mean(v[w]))
        a_fed, a_dr = (j.a1, j.a2) if sign > 0 else (j.a2, j.a1)
        ref = sign * _steady_speed(a_fed, a_dr, ps, pr, force, xs_max, sc)
        # the laminar part of the edges and the null-band leak of the closing edges: < 1 %
        assert meas == pytest.approx(ref, rel=1e-2), (t0, meas, ref)
    ext = float(np.mean(v[(t > 0.03) & (t < 0.045)]))
    ret = float(np.mean(v[(t > 0.22) & (t < 0.235)]))
    ratio_ref = (_steady_speed(j.a1, j.a2, ps, pr, 0.0, xs_max, sc)
                 / _steady_speed(j.a2, j.a1, ps, pr, 0.0, xs_max, sc))
    assert -ext / ret == pytest.approx(ratio_ref, rel=1e-2)
    assert ratio_ref > 1.0  # the full bore is the faster stroke with one opening for both


def test_models_without_ports_refuse_the_asymmetric_jack():
    sc = load_scenario(ASYM)
    for name in ("C5q", "C5"):
        with pytest.raises(ParameterError, match="symmetric jack"):
            simulate(name, sc)


def test_sq_runs_the_asymmetric_jack_close_to_hf():
    sc = load_scenario(ASYM)
    hf, sq = simulate("HF", sc), simulate("SQ", sc)
    e = error_metrics(sq, hf)
    # both are turbulent orifices at full opening; they differ in the null band only
    assert e["rms_XJ"] < 0.01 * np.max(np.abs(hf["XJ"]))


@settings(max_examples=200, deadline=None)
@given(xs=st.floats(-6e-4, 6e-4), x1=st.floats(-0.4, 1.4), x2=st.floats(-0.4, 1.4),
       r=st.sampled_from([1.0, 0.1, 3.0]))
def test_sq_port_terms_are_the_orifice_law_and_its_exact_conductance(xs, x1, x2, r):
    """The step's port terms (the edge law regrouped for the dependency chain) equal the law
    written per edge (``openings`` of the displacement ``null_displacement``, ``orifice_phi``)
    and their conductance n/s equals −∂f/∂P by central differences; pressures as fractions of
    the supply, drops kept beyond 1e4 Pa."""
    from servovalve.formulations.sq import null_displacement, openings, orifice_phi, port_terms

    ps, pr, k, dp0, xss, q2 = 20e6, 0.0, 2.3e-6, 20.0, 5e-6, 8e-11
    p1, p2 = x1 * ps, x2 * ps
    assume(min(abs(ps - p1), abs(p1 - pr), abs(ps - p2), abs(p2 - pr)) > 1e4)
    s0 = math.sqrt(dp0)

    def law(p1, p2):
        hp, hm = openings(null_displacement(xs, r, q2), xss)
        return (k * hp * orifice_phi(ps - p1, dp0, s0) - k * hm * orifice_phi(p1 - pr, dp0, s0),
                k * hm * orifice_phi(ps - p2, dp0, s0) - k * hp * orifice_phi(p2 - pr, dp0, s0))

    f1, n1, s1, f2, n2, s2 = port_terms(xs, p1, p2, ps, pr, k, dp0, s0, xss, r, q2)
    e1, e2 = law(p1, p2)
    scale = k * 5e-4 * math.sqrt(ps)  # a wide-open edge's flow at the full supply drop
    assert abs(f1 - e1) <= 1e-12 * scale and abs(f2 - e2) <= 1e-12 * scale
    h = 1e-6 * min(abs(ps - p1), abs(p1 - pr), abs(ps - p2), abs(p2 - pr))
    g1 = -(law(p1 + h, p2)[0] - law(p1 - h, p2)[0]) / (2 * h)
    g2 = -(law(p1, p2 + h)[1] - law(p1, p2 - h)[1]) / (2 * h)
    # central differences: truncation (h/Δp)² ≤ 1e-12, cancellation ≈ 1e-16·f/(h·f') ≤ 1e-8
    assert n1 / s1 == pytest.approx(g1, rel=1e-6, abs=1e-9 * scale / ps)
    assert n2 / s2 == pytest.approx(g2, rel=1e-6, abs=1e-9 * scale / ps)
