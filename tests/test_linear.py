"""Small-signal models (servovalve.linear) against closed forms, independent numerics and the
nonlinear bench's measured small-amplitude response."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from servovalve.bench.scenario import default_scenario
from servovalve.linear import (
    bandwidth_on_grid,
    bench_response,
    ehsv_ss,
    freq_resp,
    linearize,
    margins_on_grid,
    operating_point,
    valve_coefficients,
)
from servovalve.params import EHSV, ParameterError
from servovalve.valves.registry import MODELS, Valve, get_model

SC = default_scenario()
#: from the registry: a model added there is linearised and checked too
PRESSURE_MODELS = [m.name for m in MODELS.values() if m.formulation == "pressure"]
CAPACITY_MODELS = [m.name for m in MODELS.values() if m.has_capacity]


def _valve(model):
    from servovalve.bench.run import run_valve

    return run_valve(get_model(model), SC)


# ---- EHSV -----------------------------------------------------------------------------------


def _ehsv_closed_form(e: EHSV, w: np.ndarray) -> np.ndarray:
    s = 1j * w
    num = e.xs_max * e.tm_gain / e.imax * e.w_tm ** 2 * e.w_sp
    return num / (s ** 3 + 2 * e.zeta_tm * e.w_tm * s ** 2 + e.w_tm ** 2 * s
                  + e.w_tm ** 2 * e.w_sp)


def test_ehsv_default_against_closed_form():
    e = EHSV()
    sys = ehsv_ss(e)
    w90 = math.sqrt(e.w_tm * e.w_sp / (2 * e.zeta_tm))
    h = freq_resp(sys, "xs", "i", [w90 / (2 * math.pi)])[0]
    assert np.degrees(np.angle(h)) == pytest.approx(-90.0, abs=1e-9)
    assert w90 / (2 * math.pi) == pytest.approx(250.0, rel=1e-12)  # the defaults' 250 Hz
    w = np.geomspace(1.0, 1e5, 50)
    np.testing.assert_allclose(freq_resp(sys, "xs", "i", w / (2 * math.pi)),
                               _ehsv_closed_form(e, w), rtol=1e-10)
    lin = linearize("C5q")
    assert lin.ehsv_frequencies()["f_90deg_hz"] == pytest.approx(250.0, rel=1e-9)


@settings(max_examples=25, deadline=None)
@given(w_tm=st.floats(50.0, 2e4), zeta=st.floats(0.2, 2.0), ratio=st.floats(0.02, 0.95))
def test_ehsv_minus_90_frequency_property(w_tm, zeta, ratio):
    # any stable chain (w_sp < 2 ζ w_tm): the phase is −90° at sqrt(w_tm w_sp / (2 ζ))
    e = EHSV(w_tm=w_tm, zeta_tm=zeta, w_sp=ratio * 2 * zeta * w_tm)
    w90 = math.sqrt(e.w_tm * e.w_sp / (2 * e.zeta_tm))
    h = freq_resp(ehsv_ss(e), "xs", "i", [w90 / (2 * math.pi)])[0]
    assert np.degrees(np.angle(h)) == pytest.approx(-90.0, abs=1e-6)
    assert abs(h) == pytest.approx(abs(_ehsv_closed_form(e, np.array([w90]))[0]), rel=1e-9)


# ---- valve coefficients: analytic against differences of the compiled laws -------------------


@pytest.mark.parametrize("model", PRESSURE_MODELS)
@pytest.mark.parametrize("fr", [0.0, 1500.0, -8000.0])
def test_pressure_model_coefficients_against_differences(model, fr):
    from servovalve.valves.simplified import pressure_p12

    v = _valve(model)
    # a leak, so that every model's own L / M / D matters
    v = Valve(v.geometry, v.fluid, v.supply, v.gains.replace(clk=2e-13))
    op = operating_point(model, SC, fr=fr, psr=15e6, valve=v)
    c = valve_coefficients(model, op, SC, valve=v)
    code = get_model(model).code
    g = v.gains.kernel_args()

    def p(xs, q, psr):
        return pressure_p12(code, xs, q, psr, *g)

    hx, hq, hp = 1e-10, 1e-9, 1e2
    fx = (p(op.xs + hx, 0, op.psr) - p(op.xs - hx, 0, op.psr)) / (2 * hx)
    fq = (p(op.xs, hq, op.psr) - p(op.xs, -hq, op.psr)) / (2 * hq)
    fp = (p(op.xs, 0, op.psr + hp) - p(op.xs, 0, op.psr - hp)) / (2 * hp)
    assert c.kq == pytest.approx(-fx / fq, rel=1e-6)
    assert c.kc == pytest.approx(-1 / fq, rel=1e-6)
    assert c.kpsr == pytest.approx(-fp / fq, rel=1e-5, abs=1e-22)
    assert p(op.xs, 0.0, op.psr) == pytest.approx(fr / SC.jack.area, abs=1e-3)


def test_c5q_coefficients_closed_form_and_differences():
    from servovalve.valves.c5q import c5q_flow

    v = _valve("C5q")
    g = v.gains
    op = operating_point("C5q", SC, fr=0.0, psr=20e6, valve=v)
    c = valve_coefficients("C5q", op, SC, valve=v)
    # at null: Kq = GQ·PSR/PSR_nom, Kc = 1/GPQ (+ CLk = 0): Merritt's null coefficients
    assert c.kq == pytest.approx(g.gq * 20e6 / g.psr_nom, rel=1e-12)
    assert c.kc == pytest.approx(g.gq / g.gp, rel=1e-12)
    # beyond the null band (a point of the law, not an equilibrium): differences
    xs, p12, psr = 30e-6, 4e6, 18e6
    from servovalve.linear import OperatingPoint

    op2 = OperatingPoint("C5q", 0.0, 0.0, psr, xs, 0.0, 0.0, p12)
    c2 = valve_coefficients("C5q", op2, SC, valve=v)
    a = g.kernel_args()
    dq_dx = (c5q_flow(xs + 1e-10, p12, psr, *a) - c5q_flow(xs - 1e-10, p12, psr, *a)) / 2e-10
    dq_dp = (c5q_flow(xs, p12 + 10, psr, *a) - c5q_flow(xs, p12 - 10, psr, *a)) / 20
    assert c2.kq == pytest.approx(dq_dx, rel=1e-7)
    assert c2.kc == pytest.approx(-dq_dp, rel=1e-7)


@pytest.mark.parametrize("model", ["HF", "SQ"])
@pytest.mark.parametrize("fr", [0.0, 2000.0, -6000.0])
def test_port_partials_against_differences(model, fr):
    from servovalve.linear import _port_partials

    v = _valve(model)
    op = operating_point(model, SC, fr=fr, valve=v)
    d = _port_partials(get_model(model), v, op.xs, op.p1, op.p2, op.psr)
    if model == "HF":
        from servovalve.valves.hf import hf_args, port_flows

        args = hf_args(v.geometry, v.fluid)

        def flows(xs, p1, p2, ps):
            a, b, c, e = port_flows(xs, p1, p2, ps, 0.0, args)
            return a - b, c - e
    else:
        from servovalve.formulations.sq import DP0_REL, NULL_WIDTH, openings_np

        k = v.gains.gq * math.sqrt(2 / v.supply.psr_nom)
        dp0 = DP0_REL * v.supply.psr_nom
        # the null band: opening a passing ql at PSR/2 per edge, GP's ratio r, width 1.8·a
        na = v.gains.ql / (2 * k * (math.sqrt(v.supply.psr_nom / 2 + dp0) - math.sqrt(dp0)))
        nr, nq2 = v.gains.gp * na / v.supply.psr_nom, (NULL_WIDTH * na) ** 2

        def phi(dp):
            return math.copysign(math.sqrt(abs(dp) + dp0) - math.sqrt(dp0), dp)

        def flows(xs, p1, p2, ps):
            d = xs * (xs * xs + nr * nq2) / (xs * xs + nq2)
            hp, hm = (float(x) for x in openings_np(np.float64(d), na))
            return (k * (hp * phi(ps - p1) - hm * phi(p1)),
                    k * (hm * phi(ps - p2) - hp * phi(p2)))

    ps = op.psr
    hx = 1e-11 if op.xs == 0 else min(1e-11, 1e-4 * abs(op.xs))
    fd = {
        "dq1_dxs": (flows(op.xs + hx, op.p1, op.p2, ps)[0]
                    - flows(op.xs - hx, op.p1, op.p2, ps)[0]) / (2 * hx),
        "dq2_dxs": (flows(op.xs + hx, op.p1, op.p2, ps)[1]
                    - flows(op.xs - hx, op.p1, op.p2, ps)[1]) / (2 * hx),
        "dq1_dp1": (flows(op.xs, op.p1 + 10, op.p2, ps)[0]
                    - flows(op.xs, op.p1 - 10, op.p2, ps)[0]) / 20,
        "dq2_dp2": (flows(op.xs, op.p1, op.p2 + 10, ps)[1]
                    - flows(op.xs, op.p1, op.p2 - 10, ps)[1]) / 20,
        "dq1_dps": (flows(op.xs, op.p1, op.p2, ps + 10)[0]
                    - flows(op.xs, op.p1, op.p2, ps - 10)[0]) / 20,
        "dq2_dps": (flows(op.xs, op.p1, op.p2, ps + 10)[1]
                    - flows(op.xs, op.p1, op.p2, ps - 10)[1]) / 20,
    }
    # the HF edge law is not twice differentiable at h = 0: a difference of step h has an
    # O(h) error there (theory.md §5.4); elsewhere it is smooth
    tol = 1e-3 if (model == "HF" and op.xs == 0.0) else 1e-6
    for k_, val in fd.items():
        # abs = 0: the conductances are ~1e-13 m^3/(s Pa), below approx's default abs 1e-12
        assert d[k_] == pytest.approx(val, rel=tol, abs=0.0), k_


def test_hf_null_pressure_gain_is_kq_over_kc():
    # Kp = Kq/Kc at a blocked symmetric null is the slope of the zero-flow curve, which the
    # library computes independently (Richardson-extrapolated secants of the static solver)
    from servovalve.valves.hf import null_pressure_gain

    lin = linearize("HF", fr=0.0, psr=SC.supply.psr_nom)
    ref = null_pressure_gain(SC.hf, SC.fluid, SC.supply)
    assert lin.valve.kp == pytest.approx(ref, rel=1e-5)


# ---- hydraulic natural frequency ------------------------------------------------------------


@pytest.mark.parametrize("model", CAPACITY_MODELS)
@pytest.mark.parametrize("xj", [0.0, 0.02, -0.035])
def test_hydraulic_natural_frequency(model, xj):
    j, beta = SC.jack, SC.fluid.beta
    v1, v2 = j.v0 + j.a1 * xj, j.v0 - j.a2 * xj
    wh = math.sqrt(beta * j.area ** 2 * (1 / v1 + 1 / v2) / j.mass)
    lin = linearize(model, xj=xj, fr=1000.0)
    hyd = lin.hydraulic_mode()
    assert hyd["w_n"] == pytest.approx(wh, rel=0.01)
    assert 0.0 < hyd["zeta"] < 0.2  # lightly damped (theory.md §7.8)
    if model == "C5q":
        # characteristic equation of (P12, DXJ): 2ζωn = Kc/C_h + CJ/MJ, ωn² = (AJ² + Kc·CJ)/(C_h·MJ)
        ch = 1 / (beta * (1 / v1 + 1 / v2))
        kc = lin.valve.kc
        wn = math.sqrt((j.area ** 2 + kc * j.cj) / (ch * j.mass))
        assert hyd["w_n"] == pytest.approx(wn, rel=1e-9)
        assert hyd["zeta"] == pytest.approx((kc / ch + j.cj / j.mass) / (2 * wn), rel=1e-9)


def test_pressure_models_have_no_hydraulic_mode():
    lin = linearize("C5", fr=1000.0)
    assert lin.hydraulic_mode() is None
    g = _valve("C5").gains
    # the one jack pole with the spool held: −(AJ²·GPQ + CJ)/MJ (the counter-reaction damper)
    pole = -(SC.jack.area ** 2 * g.gp / g.gq + SC.jack.cj) / SC.jack.mass
    assert lin.hydraulic_poles()[0].real == pytest.approx(pole, rel=1e-9)


# ---- loop: static checks, margins, bandwidth -------------------------------------------------


@pytest.mark.parametrize("model", ["C2", "C5q", "HF"])
def test_closed_loop_statics(model):
    lin = linearize(model, fr=2000.0)
    e = SC.ehsv
    t0 = freq_resp(lin.closed_loop, "xj", "com", [1e-6])[0]
    assert t0 == pytest.approx(1.0, abs=1e-6)  # a type-1 loop follows a constant command
    # a load step is held by a position error: δXJ = −δFR/(AJ·Kp·GA·xSmax/imax)
    comp = freq_resp(lin.closed_loop, "xj", "fr", [1e-7])[0].real
    ref = -1.0 / (SC.jack.area * lin.valve.kp * SC.controller.ga * e.xs_max * e.tm_gain / e.imax)
    assert comp == pytest.approx(ref, rel=1e-4)
    # velocity gain: the free jack speed Kq·xS/(AJ·(1 + Kc·CJ/AJ²)) (the valve's Kc lets the
    # viscous friction's pressure slow it), times GA·xSmax/imax
    aj, cj = SC.jack.area, SC.jack.cj
    kv = (SC.controller.ga * e.xs_max / e.imax * lin.valve.kq / aj
          / (1 + lin.valve.kc * cj / aj ** 2))
    assert lin.velocity_gain() == pytest.approx(kv, rel=1e-4)
    assert np.all(lin.poles().real < 0)


@pytest.mark.parametrize("model,fr", [("C2", 0.0), ("C5q", 1000.0), ("HF", 2000.0),
                                      ("SQ", -3000.0)])
def test_margins_and_bandwidth_against_grid(model, fr):
    lin = linearize(model, fr=fr)
    f = np.geomspace(0.01, 1e4, 40001)
    grid = margins_on_grid(lin.response("open_loop", "xj", "e", f), f)
    pc = lin.margins()
    assert pc["gain_margin_db"] == pytest.approx(grid["gain_margin_db"], abs=0.01)
    assert pc["phase_margin_deg"] == pytest.approx(grid["phase_margin_deg"], abs=0.01)
    assert pc["gain_crossover_hz"] == pytest.approx(grid["gain_crossover_hz"], rel=1e-3)
    assert pc["phase_crossover_hz"] == pytest.approx(grid["phase_crossover_hz"], rel=1e-3)
    h = lin.response("closed_loop", "xj", "com", f)
    h0 = lin.response("closed_loop", "xj", "com", [1e-6])[0]
    assert lin.bandwidth() == pytest.approx(bandwidth_on_grid(h, f, h0), rel=1e-3)


def test_transfer_function_channel_matches_state_space():
    lin = linearize("C5q", fr=500.0)
    tf = lin.tf("closed_loop", "xj", "com")
    f = np.array([0.5, 5.0, 50.0, 300.0])
    np.testing.assert_allclose(tf(2j * np.pi * f), lin.response("closed_loop", "xj", "com", f),
                               rtol=1e-6)
    assert lin.closed_loop.input_labels == ["com", "fr", "psr"]
    assert "qj" in lin.plant.output_labels


# ---- dry friction and bad operating points ---------------------------------------------------


def test_dry_friction_choice():
    a = linearize("C5q", fr=500.0)
    b = linearize("C5q", fr=500.0, dry_friction="equivalent", dry_velocity=0.01)
    assert a.c_eq == 0.0 and "omitted" in a.dry_friction
    assert b.c_eq == pytest.approx(4 * SC.jack.fdj / (math.pi * 0.01))
    # the equivalent viscous term damps the hydraulic mode: 2ζωn grows by c_eq/MJ
    da = 2 * a.hydraulic_mode()["zeta"] * a.hydraulic_mode()["w_n"]
    db = 2 * b.hydraulic_mode()["zeta"] * b.hydraulic_mode()["w_n"]
    assert db - da == pytest.approx(b.c_eq / SC.jack.mass, rel=1e-3)
    with pytest.raises(ParameterError, match="dry_velocity"):
        linearize("C5q", dry_friction="equivalent")
    with pytest.raises(ParameterError, match="dry_friction"):
        linearize("C5q", dry_friction="coulomb")


def test_impossible_operating_points():
    with pytest.raises(ParameterError, match="cannot hold the load"):
        operating_point("C2", SC, fr=30_000.0)  # AJ·PSR = 20 kN
    with pytest.raises(ParameterError, match="outside the stroke"):
        operating_point("C5q", SC, xj=0.06)
    with pytest.raises(ParameterError, match="symmetric jack"):
        operating_point("C5q", SC.updated(jack={"a2": 6e-4}))


def test_asymmetric_jack_hf():
    sc = SC.updated(jack={"a2": 6e-4})
    lin = linearize("HF", sc, fr=1000.0)
    op = lin.point
    assert sc.jack.a1 * op.p1 - sc.jack.a2 * op.p2 == pytest.approx(1000.0, abs=1e-3)
    j = sc.jack
    wh = math.sqrt(SC.fluid.beta * (j.a1 ** 2 / j.v0 + j.a2 ** 2 / j.v0) / j.mass)
    assert lin.hydraulic_mode()["w_n"] == pytest.approx(wh, rel=0.01)


# ---- against the nonlinear bench ------------------------------------------------------------


def _f90(lin, system, out, inp):
    f = np.geomspace(0.5, 1000, 4000)
    ph = np.degrees(np.unwrap(np.angle(lin.response(system, out, inp, f))))
    return f[np.argmax(ph < -90.0)]


def _errors(r):
    ratio = r["measured"] / r["linear"]
    return 20 * np.log10(np.abs(ratio)), np.degrees(np.angle(ratio))


# Small amplitudes: the HF zero-flow curve bends within ~1 µm of spool travel (theory.md §5.5),
# so the spool excursion is kept to a few percent of that. Dry friction is set to 0 for these
# runs (it has no small-signal model; below breakaway the real jack would not move at all).
@pytest.mark.parametrize("model,fr,amp,settle", [("C5q", 0.0, 1e-6, 0.3),
                                                 ("HF", 2000.0, 1e-7, 0.5),
                                                 ("C2", 1000.0, 1e-6, 0.3)])
def test_closed_loop_against_bench(model, fr, amp, settle):
    freqs = np.array([2, 4, 6, 10, 16, 24, 34])
    r = bench_response(model, freqs=freqs, amplitude=amp, fr=fr, settle=settle)
    f90 = _f90(r["model"], "closed_loop", "xj", "com")
    assert 15.0 < f90 < 34.0  # the grid reaches past the closed loop's −90° frequency
    db, deg = _errors(r)
    assert np.all(np.abs(db) < 0.5), db
    assert np.all(np.abs(deg) < 3.0), deg


@pytest.mark.parametrize("model,fr,amp", [("C5q", 0.0, 1e-6), ("HF", 2000.0, 1e-7)])
def test_ehsv_valve_against_bench(model, fr, amp):
    # QJ/I at constant load pressure: a negligible jack mass keeps P12 at FR/AJ
    freqs = np.array([10, 20, 40, 70, 100, 150, 200, 250])
    r = bench_response(model, freqs=freqs, amplitude=amp, fr=fr, kind="ehsv_valve",
                       settle=0.1, ga=4 * SC.controller.ga)
    assert _f90(r["model"], "ehsv_valve", "qj", "i") == pytest.approx(250.0, rel=0.01)
    res = r["result"]
    tail = slice(len(res["t"]) // 2, None)
    # the load pressure is constant for the valve: its flow effect Kc·ΔP12 is negligible
    assert r["model"].valve.kc * np.ptp(res["P12"][tail]) < 1e-3 * np.ptp(res["QJ"][tail])
    db, deg = _errors(r)
    assert np.all(np.abs(db) < 0.5), db
    assert np.all(np.abs(deg) < 3.0), deg


# ---- command line ---------------------------------------------------------------------------


def test_cli_linearize(tmp_path):
    from click.testing import CliRunner

    from servovalve.cli import main

    out = tmp_path / "lin"
    r = CliRunner().invoke(main, ["linearize", "--model", "C5q", "--load", "1 kN", "--xj",
                                  "20 mm", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "Hz" in r.output and "phase margin" in r.output and "m^2/s" in r.output
    data = json.loads((out / "linear.json").read_text())
    assert data["operating_point"]["fr"] == 1000.0
    assert data["hydraulic"]["f_n_hz"] == pytest.approx(linearize(
        "C5q", xj=0.02, fr=1000.0).hydraulic_mode()["f_n_hz"], rel=1e-12)
    rows = (out / "linear.csv").read_text().splitlines()
    assert rows[0].startswith("f_hz,ehsv_mag_m_a") and len(rows) == 601
    assert (out / "linear_bode.png").stat().st_size > 10_000
    # again without --force: refused; with --force: replaced
    r2 = CliRunner().invoke(main, ["linearize", "--out", str(out)])
    assert r2.exit_code != 0 and "not empty" in r2.output
    r3 = CliRunner().invoke(main, ["linearize", "--out", str(out), "--force", "--no-plot"])
    assert r3.exit_code == 0, r3.output


@pytest.mark.parametrize("args,msg", [
    (["--model", "C2", "--load", "50 kN"], "cannot hold the load"),
    (["--dry-friction", "equivalent"], "--dry-velocity"),
    (["--xj", "1 m"], "outside the stroke"),
    (["--fmin", "100", "--fmax", "10"], "--fmin"),
])
def test_cli_linearize_errors(tmp_path, args, msg):
    from click.testing import CliRunner

    from servovalve.cli import main

    r = CliRunner().invoke(main, ["linearize", *args, "--out", str(tmp_path / "x")])
    assert r.exit_code != 0
    assert msg in r.output
    assert "Traceback" not in r.output


@pytest.mark.parametrize("model", [m.name for m in MODELS.values() if m.strategy.has_ports])
def test_port_models_cross_port_leak_adds_to_kc(model):
    """Kc of the load flow QL = (Q1 − Q2)/2 − CLk·P12 carries + CLk, at the same point."""
    import dataclasses

    from servovalve.linear import OperatingPoint

    v0 = _valve(model)
    op = operating_point(model, SC, fr=2000.0, valve=v0)
    clk = 2e-12
    v1 = dataclasses.replace(v0, geometry=dataclasses.replace(v0.geometry, clk=clk),
                             gains=dataclasses.replace(v0.gains, clk=clk))
    pt = OperatingPoint(model, 0.0, 2000.0, op.psr, op.xs, 0.0, 0.0, op.p12, op.p1, op.p2)
    c0 = valve_coefficients(model, pt, SC, valve=v0)
    c1 = valve_coefficients(model, pt, SC, valve=v1)
    assert c1.kc - c0.kc == pytest.approx(clk, rel=1e-6)
    assert c1.ports["clk"] == clk and c1.kq == c0.kq


@pytest.mark.parametrize("model", [m.name for m in MODELS.values() if m.strategy.has_ports])
@pytest.mark.parametrize("clk", [0.0, 2e-12])
def test_port_plant_qj_channel_is_chamber_1_continuity(model, clk):
    """The plant's qj (the valve's flow out of port 1) obeys chamber 1's continuity at every
    frequency, QJ = A1·DXJ + V1/β·s·P1 + CLk·P12, with and without the cross-port leak."""
    lm = linearize(model, SC.updated(hf={"clk": clk}), fr=2000.0)
    assert lm.valve.ports["clk"] == clk
    j, beta = SC.jack, SC.fluid.beta
    f = np.array([0.5, 20.0, 300.0, 2000.0])
    s = 2j * np.pi * f
    for inp in ("i", "fr", "psr"):
        q = lm.response("plant", "qj", inp, f)
        rhs = (j.a1 * lm.response("plant", "dxj", inp, f)
               + j.v0 / beta * s * lm.response("plant", "p1", inp, f)
               + lm.valve.ports["clk"] * lm.response("plant", "p12", inp, f))
        np.testing.assert_allclose(q, rhs, rtol=1e-8, atol=1e-12 * np.abs(q).max())
