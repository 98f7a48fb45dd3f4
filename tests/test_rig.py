"""The virtual test stand (servovalve rig) against independent references.

References are closed forms of the valve and EHSV equations (docs/theory.md §5.3-5.4, §7.2) and
the definitions of the standard tests (docs/rig.md), computed here without the rig's code.
"""

from __future__ import annotations

import csv
import functools
import math

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from servovalve.params import EHSV, Fluid, HFGeometry, ParameterError
from servovalve.rig import RigSettings, run_rig
from servovalve.valves.registry import Valve, model_names

E0 = EHSV()
G0 = HFGeometry()
F0 = Fluid()
PSR = 20e6  # supply of the default scenario [Pa]
DP_R = 7e6  # rated valve drop [Pa]


@functools.cache
def _hf():
    return run_rig("HF")


@pytest.fixture(scope="module")
def hf():
    return _hf()


# --------------------------------------------------------------------------------------------
# Rated flow
# --------------------------------------------------------------------------------------------


def _orifice_rated_flow(geom=G0, fluid=F0, xs=E0.xs_max, dp=DP_R):
    """Cd·w·xSmax·sqrt(Δp_R/ρ): the 4-way valve's no-load flow, the drop split over two lands."""
    return geom.cd * geom.w * xs * math.sqrt(dp / fluid.rho)


def test_rated_flow_turbulent_limit():
    # c_r -> 1e-10 m (the table's floor) and Re_cr -> 0 make each edge the ideal orifice; what
    # remains of the rig's departure is the spool's lag behind the triangle at the apex, a
    # relative rate·(1/ωSP)/imax = 0.1/s × 1.06 ms = 1.1e-4 of rated current
    sharp = Valve(geometry=HFGeometry(c_r=1e-10), fluid=Fluid(re_cr=0.0))
    r = run_rig("HF", valve=sharp, tests="no_load")
    ref = _orifice_rated_flow()
    assert r["rated_flow"] == pytest.approx(ref, rel=1e-3)
    assert r["rated_flow"] == pytest.approx(ref, rel=0.01)  # the acceptance bound of the issue


def test_rated_flow_default_law_departure(hf):
    # the default edge law (c_r = 2.5 µm, Re_cr = 12) passes less than the ideal orifice at full
    # opening: its laminar term R_l = Re_cr·μ·w/(4 Cd² A²) adds to the turbulent one. Per edge
    # at the rated drop (Δp = 3.5 MPa) the flow is 2Δp/(R_l + sqrt(R_l² + 4 R_t Δp)); the
    # no-load flow of the 4-way valve is one such edge (the other path is closed but leaks).
    ref = _orifice_rated_flow()
    a = G0.w * math.hypot(E0.xs_max, G0.c_r)
    rt = F0.rho / (2 * G0.cd**2 * a**2)
    rl = F0.re_cr * F0.mu * G0.w / (4 * G0.cd**2 * a**2)
    dp = DP_R / 2
    q_edge = 2 * dp / (rl + math.sqrt(rl * rl + 4 * rt * dp))
    departure = hf["rated_flow"] / ref - 1.0
    assert -0.005 < departure < 0.0  # documented in docs/rig.md: −0.16 %
    # the closing edge's clearance leak takes the rest: well under 0.1 % of rated flow
    assert hf["rated_flow"] == pytest.approx(q_edge, rel=1e-3)


@pytest.mark.parametrize("name", ["linear", "A", "C5", "C5q", "SQ"])
def test_rated_flow_of_the_other_models_follows_their_laws(name):
    v = Valve.from_hf()
    g = v.gains
    r = run_rig(name, valve=v, tests="no_load")
    xs = E0.xs_max
    if name == "linear":
        ref = g.gq * xs  # no supply dependence
    elif name == "SQ":
        # per-edge orifice K·h·φ(Δp), h+ − h− = xS, ports at PS/2: Q = K·xS·φ(Δp_R/2)
        dp0 = 1e-6 * g.psr_nom
        k = g.gq * math.sqrt(2 / g.psr_nom)
        ref = k * xs * (math.sqrt(DP_R / 2 + dp0) - math.sqrt(dp0))
    else:
        ref = g.gq * xs * DP_R / g.psr_nom  # linear in the drop (docs/theory.md §3.5)
    # the spool's lag at the triangle's apex: 1.1e-4 (see the turbulent-limit test)
    assert r["rated_flow"] == pytest.approx(ref, rel=3e-4)
    assert r["symmetry"] == pytest.approx(1.0, abs=1e-9)
    assert abs(r["null_bias"]) < 1e-6


@pytest.mark.parametrize("name", ["C5q", "HF"])
def test_a_centred_valve_reads_a_null_bias_of_exactly_zero(name):
    # a centred spool (xs_bias = 0): the zero crossing of the normal curve is the rounding of the
    # current grid and of the interpolated flows, ~1e-16 of rated current; it reads 0, as does
    # the linearity of a straight law (C5q), in the results, rig.csv, report.md and the CLI
    r = run_rig(name, tests="no_load")
    assert r["null_bias"] == 0.0
    if name == "C5q":
        assert r["linearity"] == 0.0
    # a real offset is kept: 1.5 % of rated current by the spool's bias
    import dataclasses

    e = dataclasses.replace(E0, xs_bias=-0.015 * E0.xs_max * E0.tm_gain)
    biased = run_rig(name, ehsv=e, tests="no_load")
    assert biased["null_bias"] == pytest.approx(1.5, rel=1e-3)


def test_zero_within_rounding_keeps_what_is_resolved():
    from servovalve.rig.metrics import ROUNDING_ULPS, zero_within_rounding

    eps = np.finfo(float).eps
    assert zero_within_rounding(1.7e-16, 1.0) == 0.0
    assert zero_within_rounding(-ROUNDING_ULPS * eps * 2.0, 2.0) == 0.0
    assert zero_within_rounding(1e-12, 1.0) == 1e-12
    assert zero_within_rounding(-3e-3, 0.01) == -3e-3
    assert math.isnan(zero_within_rounding(math.nan, 1.0))


def test_cli_prints_a_centred_null_bias_as_zero(tmp_path):
    from servovalve.cli import main

    out = tmp_path / "rig"
    r = CliRunner().invoke(main, ["rig", "--model", "C5q", "--tests", "no_load", "--out",
                                  str(out)])
    assert r.exit_code == 0, r.output
    line = next(x for x in r.output.splitlines() if x.strip().startswith("null_bias"))
    assert line.split()[1] == "0", line
    assert "| no_load | null_bias | 0 % | 0 % |" in (out / "report.md").read_text()
    rows = list(csv.reader((out / "rig.csv").open()))
    assert ["no_load", "null_bias", "0", "%"] in rows


# --------------------------------------------------------------------------------------------
# The engine: the flow at an imposed load pressure is the model's own static law inverted
# --------------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(["HF", "SQ", "A", "C2", "C5", "C5q", "linear"]),
       xs=st.floats(-5e-4, 5e-4), p=st.floats(-0.9, 0.9), psr=st.floats(2e6, 3e7))
def test_flow_at_p12_inverts_the_static_solver(name, xs, p, psr):
    from servovalve.rig.engine import flow_at_p12
    from servovalve.valves.registry import get_model

    m = get_model(name)
    v = Valve.from_hf()
    q, flag = flow_at_p12(m, np.array([xs]), np.array([p * psr]), psr, v)
    if flag[0] != 0:  # a port below the cavitation floor: the static solver clips there
        assert flag[0] == 1
        return
    p12, f2 = m.steady_p12(np.array([xs]), q, np.array([psr]), v)
    if f2[0] != 0:
        return
    # both solve the same continuity: agreement to the solvers' tolerances
    assert p12[0] == pytest.approx(p * psr, abs=1e-6 * psr)


# --------------------------------------------------------------------------------------------
# Frequency response
# --------------------------------------------------------------------------------------------


def _ehsv_tf(f, e=E0):
    s = 2j * math.pi * np.asarray(f)
    w, z, wsp = e.w_tm, e.zeta_tm, e.w_sp
    return w * w * wsp / (s**3 + 2 * z * w * s**2 + w * w * s + w * w * wsp)


def test_frequency_response_matches_the_ehsv_transfer_function(hf):
    c = hf.curves("frequency")
    sel = c["amplitude_pct"] == 25.0
    f = c["frequency_hz"][sel]
    assert f.size >= 30
    h = _ehsv_tf(f)
    ph = np.degrees(np.unwrap(np.angle(h)))
    db = 20 * np.log10(np.abs(h) / np.abs(h[0]))
    # the EHSV is advanced exactly (zero-order hold) and the held staircase's fundamental is
    # divided out; what is left is aliasing of the 200-sample sine, far below these bounds
    assert np.max(np.abs(c["spool_phase_deg"][sel] - ph)) < 0.05
    assert np.max(np.abs(c["spool_ratio_db"][sel] - db)) < 0.01
    # static gain: xS = xSmax·i/imax
    assert c["spool_gain_m_per_a"][sel][0] == pytest.approx(
        E0.xs_max / E0.imax * abs(_ehsv_tf([f[0]])[0]), rel=1e-4)


def test_f90_against_the_closed_form(hf):
    omega = math.sqrt(E0.w_tm * E0.w_sp / (2 * E0.zeta_tm)) / (2 * math.pi)  # 250 Hz
    f = hf.curves("frequency")["frequency_hz"][:40]
    # the sweep resolves the crossing only by interpolation between its log-spaced points:
    # the exact phase, interpolated the same way, bounds what the sweep can give
    ph = np.degrees(np.unwrap(np.angle(_ehsv_tf(f))))
    k = int(np.nonzero(ph <= -90)[0][0])
    lf = np.interp(-90, [ph[k], ph[k - 1]], np.log([f[k], f[k - 1]]))
    f_interp = math.exp(lf)
    resolution = abs(f_interp / omega - 1)
    assert resolution < 0.01  # ratio 1.146 between points, phase nearly linear in log f there
    for name in ("f_90deg_spool_25", "f_90deg_spool_100", "f_90deg"):
        assert hf[name] == pytest.approx(omega, rel=resolution + 1e-4), name
    # −3 dB: |H| = 1/sqrt(2) of the 5 Hz value, solved on the exact transfer function
    from scipy.optimize import brentq

    h5 = abs(_ehsv_tf([5.0])[0])
    f3 = brentq(lambda x: abs(_ehsv_tf([x])[0]) / h5 - 10 ** (-3 / 20), 100, 1000)
    assert hf["f_3db_spool_25"] == pytest.approx(f3, rel=0.01)


# --------------------------------------------------------------------------------------------
# Pressure gain and leakage
# --------------------------------------------------------------------------------------------


def _null_edge_flow(geom=G0, fluid=F0, psr=PSR):
    """Flow of one edge at h = 0 and Δp = PSR/2 (all four edges at null): Cd·w·c_r·sqrt(PSR/ρ)·φ
    with the laminar correction φ (docs/theory.md §5.4)."""
    lam = fluid.re_cr * fluid.mu / (2 * geom.cd * geom.c_r * math.sqrt(fluid.rho * psr))
    phi = 2 / (lam + math.sqrt(lam * lam + 4))
    return geom.cd * geom.w * geom.c_r * math.sqrt(psr / fluid.rho) * phi


def test_pressure_gain_at_null_against_the_hf_geometry(hf):
    # dP12/dxS at null = Q0·12μ/(w c_r³) (the closing edge's overlap resistance), and the EHSV's
    # static gain xS/i = xSmax/imax
    gp_x = _null_edge_flow() * 12 * F0.mu / (G0.w * G0.c_r**3)
    ref = gp_x * E0.xs_max / E0.imax
    # the fit window (|P12| <= 2 % of supply, 0.2 µm) leaves an error O(window²) ~ 1e-4
    assert hf["pressure_gain"] == pytest.approx(ref, rel=1e-3)
    assert abs(hf["pressure_null_shift"]) < 1e-3


def test_pressure_gain_of_c5_is_psr_over_xss():
    v = Valve.from_hf()
    r = run_rig("C5", valve=v, tests="pressure_gain")
    ref = PSR / v.gains.xss * E0.xs_max / E0.imax
    assert r["pressure_gain"] == pytest.approx(ref, rel=1e-6)
    # the straight line reaches ±40 % of PSR at ±0.4·xSS
    assert r["pressure_span_40"] == pytest.approx(0.8 * v.gains.xss / E0.xs_max * 100, rel=1e-3)


def test_leakage_null_peak(hf):
    q0 = _null_edge_flow()
    # at null supply feeds both ports' inlet edges, each passing Q0 at PSR/2
    assert hf["leakage_at_null"] > 0
    assert hf["leakage_at_null"] == pytest.approx(2 * q0, rel=1e-3)
    # the null peak (the data sheet's null leakage) lies in the null region: within the current
    # span that swings P12 over ±40 % of supply, and it exceeds the leakage at null by at most a
    # few per cent (the HF curve has a cusp at null with shoulders where an inlet edge opens)
    assert abs(hf["leakage_peak_current"]) <= hf["pressure_span_40"]
    assert hf["leakage_at_null"] <= hf["null_leakage"] <= 1.05 * hf["leakage_at_null"]
    assert hf["tare_leakage"] < 0.05 * hf["null_leakage"]


def test_leakage_refused_for_models_without_a_supply_to_return_path():
    with pytest.raises(ParameterError, match="no supply-to-return path"):
        run_rig("C5", tests="leakage")
    r = run_rig("C5", tests="all", settings=RigSettings(freq_points=30))
    assert "leakage" in r.skipped and "leakage" not in r.outcomes
    with pytest.raises(KeyError):
        r.value("null_leakage")


# --------------------------------------------------------------------------------------------
# Hysteresis, threshold, step
# --------------------------------------------------------------------------------------------


def test_hysteresis_and_threshold_widths():
    # the EHSV table's widths (ehsv.hysteresis, ehsv.threshold): after a reversal the current
    # must move by the threshold before the spool moves; a slow full cycle shows the sum of
    # both widths as its loop. The triangle's own dynamic widening is 8/(period·ωSP) = 0.021 %.
    e = EHSV(hysteresis=2.0, threshold=0.5)
    r = run_rig("HF", ehsv=e, tests="no_load,threshold")
    lag = 8 / (RigSettings().cycle_period * E0.w_sp) * 100
    assert r["hysteresis"] == pytest.approx(2.5 + lag, rel=0.01)
    assert r["threshold"] == pytest.approx(0.5, rel=0.02)
    r0 = run_rig("HF", tests="no_load,threshold")
    assert r0["hysteresis"] == pytest.approx(lag, rel=0.05)
    assert r0["threshold"] < 0.01


def test_step_t90_against_the_linear_chain(hf):
    from scipy import signal

    w, z, wsp = E0.w_tm, E0.zeta_tm, E0.w_sp
    sys = signal.lti([w * w * wsp], [1, 2 * z * w, w * w, w * w * wsp])
    t = np.linspace(0, 0.01, 200001)
    _, y = signal.step(sys, T=t)
    k = int(np.nonzero(y >= 0.9)[0][0])
    t90 = t[k - 1] + (0.9 - y[k - 1]) * (t[k] - t[k - 1]) / (y[k] - y[k - 1])
    # the spool is sampled every 1 µs: t90 to that resolution; the flow follows the spool
    # within the HF valve's slight nonlinearity near null
    assert hf["t90_spool"] == pytest.approx(t90, abs=2e-6)
    assert hf["t90"] == pytest.approx(t90, rel=0.01)


def test_load_curves_follow_the_square_root_law(hf):
    # at 100 % current, a load of 2/3 supply leaves sqrt(1/3) of the no-load flow of an orifice
    # valve (docs/theory.md §3.5); the null leak and the laminar term shift it slightly
    assert hf["load_flow_ratio"] == pytest.approx(math.sqrt(1 / 3), rel=0.01)
    c5 = run_rig("C5", tests="load")
    assert c5["load_flow_ratio"] == pytest.approx(1 / 3, rel=1e-6)  # C5: linear in the load


@pytest.mark.parametrize("name", model_names())
def test_every_model_runs_the_tests_that_apply(name):
    r = run_rig(name, tests="all", settings=RigSettings(freq_points=30, cycle_points=2000,
                                                        pgain_points=4000))
    assert set(r.outcomes) | set(r.skipped) == {"no_load", "threshold", "leakage",
                                                 "pressure_gain", "load", "frequency", "step",
                                                 "coil"}
    assert "coil.on = false" in r.skipped["coil"]  # the electrics are off by default
    assert ("leakage" in r.outcomes) == (name in ("HF", "SQ"))
    for q in r.quantities:
        if q.name in ("rated_flow", "flow_gain", "pressure_gain", "f_90deg", "t90"):
            assert math.isfinite(q.value) and q.value > 0, (name, q)


# --------------------------------------------------------------------------------------------
# Outputs, limits, CLI
# --------------------------------------------------------------------------------------------

REQUIRED = {"rated_flow": "m^3/s", "flow_gain": "m^3/(s A)", "linearity": "%", "symmetry": "-",
            "hysteresis": "%", "threshold": "%", "null_bias": "%", "null_leakage": "m^3/s",
            "pressure_gain": "Pa/A", "f_3db": "Hz", "f_90deg": "Hz", "t90": "s"}
FIGURES = ("flow_vs_current.png", "leakage.png", "pressure_gain.png", "load_curves.png",
           "bode.png", "step_response.png")


def _limits(tmp_path, hi_flow: str) -> str:
    p = tmp_path / f"limits_{hi_flow.split()[0]}.toml"
    p.write_text("[limits]\n"
                 f'rated_flow = {{min = "9 L/min", max = "{hi_flow}"}}\n'
                 "hysteresis = {max = 1.0}\n"
                 'f_90deg = {min = "200 Hz"}\n')
    return str(p)


def test_cli_full_rig_writes_every_output(tmp_path):
    from servovalve.cli import main

    out = tmp_path / "hf"
    res = CliRunner().invoke(main, ["rig", "--model", "HF", "--spec",
                                    _limits(tmp_path, "11 L/min"), "--out", str(out)])
    assert res.exit_code == 0, res.output
    with open(out / "rig.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["test", "quantity", "value", "unit"]
    got = {r["quantity"]: r for r in rows}
    for name, unit in REQUIRED.items():
        assert got[name]["unit"] == unit
        assert math.isfinite(float(got[name]["value"]))
    # the CSV holds the API's numbers at full precision
    assert float(got["rated_flow"]["value"]) == _hf()["rated_flow"]
    for test in ("no_load", "threshold", "leakage", "pressure_gain", "load", "frequency",
                 "step"):
        assert (out / f"curves_{test}.csv").stat().st_size > 1000
    for png in FIGURES:
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20000, png
    report = (out / "report.md").read_text()
    assert "PASS (3 of 3 passed)" in report
    assert "limits: 3 of 3 passed" in res.output


def test_cli_spec_failure_exits_nonzero(tmp_path):
    from servovalve.cli import main

    out = tmp_path / "fail"
    res = CliRunner().invoke(main, ["rig", "--model", "HF", "--tests", "no_load", "--spec",
                                    _limits(tmp_path, "9.5 L/min"), "--out", str(out)])
    assert res.exit_code == 3, res.output
    assert "rated_flow" in res.output and "FAIL (above max)" in res.output
    # f_90deg was not measured (its test not run): an acceptance test not done is not passed
    assert "f_90deg" in res.output and "not measured" in res.output
    with open(out / "limits.csv", newline="") as fh:
        verdict = {r["quantity"]: r["passed"] for r in csv.DictReader(fh)}
    assert verdict == {"rated_flow": "false", "hysteresis": "true", "f_90deg": "false"}


def test_cli_user_mistakes_are_clean_errors(tmp_path):
    from servovalve.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text("[limits]\nrated_flw = {max = 1}\n")
    r = CliRunner().invoke(main, ["rig", "--spec", str(bad), "--out", str(tmp_path / "a")])
    assert r.exit_code == 1 and "unknown rig quantity 'rated_flw'" in r.output
    r = CliRunner().invoke(main, ["rig", "--model", "C5", "--tests", "leakage", "--out",
                                  str(tmp_path / "b")])
    assert r.exit_code == 1 and "no supply-to-return path" in r.output
    assert "Traceback" not in r.output
    r = CliRunner().invoke(main, ["rig", "--tests", "bode,nope", "--out", str(tmp_path / "c")])
    assert r.exit_code == 1 and "unknown rig test 'nope'" in r.output


def test_figures_are_one_call_away(hf, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    fig = hf.plot("frequency", path=tmp_path / "b.png")
    a1, a2 = fig.axes[:2]
    assert a1.get_xscale() == "log" and "dB" in a1.get_ylabel() and "deg" in a2.get_ylabel()
    assert (tmp_path / "b.png").stat().st_size > 20000


# --------------------------------------------------------------------------------------------
# Data sheet round trip
# --------------------------------------------------------------------------------------------


def _from_datasheet():
    return getattr(Valve, "from_datasheet", None)


needs_datasheet = pytest.mark.skipif(
    _from_datasheet() is None,
    reason="Valve.from_datasheet does not exist in this version (no data-sheet "
           "parameterisation to round-trip)")

#: An illustrative data sheet (our own numbers, not a catalogue's).
SHEET = {"rated_flow": "12 L/min", "null_leakage": "0.2 L/min", "f_90deg": "180 Hz"}


@needs_datasheet
def test_datasheet_round_trip_flow_leakage_f90():
    from servovalve.units import parse_quantity

    v = Valve.from_datasheet(SHEET)
    r = run_rig("HF", valve=v, tests="no_load,leakage,frequency")
    assert r["rated_flow"] == pytest.approx(parse_quantity("12 L/min", "m^3/s", "q"), rel=0.02)
    assert r["null_leakage"] == pytest.approx(parse_quantity("0.2 L/min", "m^3/s", "q"),
                                              rel=0.02)
    assert r["f_90deg"] == pytest.approx(180.0, rel=0.02)


@needs_datasheet
def test_datasheet_round_trip_hysteresis_threshold():
    from servovalve.units import parse_quantity

    v = Valve.from_datasheet({**SHEET, "hysteresis": 2.0, "threshold": 0.4})
    r = run_rig("HF", valve=v, tests="no_load,threshold,leakage,frequency")
    assert r["hysteresis"] == pytest.approx(2.0, rel=0.10)
    assert r["threshold"] == pytest.approx(0.4, rel=0.10)
    # at the cycle's apex the plays still lag the current by threshold/2 + (hysteresis −
    # threshold)/2 = 1 % of rated current: the measured rated flow is that much below the
    # static value the sheet was solved for
    q_r = parse_quantity("12 L/min", "m^3/s", "q")
    assert r["rated_flow"] == pytest.approx(q_r * (1 - 0.01), rel=2e-3)
    assert r["rated_flow"] == pytest.approx(q_r, rel=0.02)
    assert r["null_leakage"] == pytest.approx(parse_quantity("0.2 L/min", "m^3/s", "q"),
                                              rel=0.02)
    # the plays add phase lag, more at small amplitude; the sheet's f_90deg is read at ±25 %
    # rated current (the catalogue condition), so the derived spool is fast enough to give it
    # there, and at ±100 % (less lag) the −90° frequency lies higher
    assert r["f_90deg_spool_25"] == pytest.approx(180.0, rel=0.02)
    assert r["f_90deg_spool_100"] > r["f_90deg_spool_25"]


@needs_datasheet
def test_default_valve_rig_metrics_rebuild_its_parameters(hf):
    sheet = {k: hf[k] for k in ("rated_flow", "null_leakage", "f_90deg", "f_3db")}
    v = Valve.from_datasheet(sheet)
    assert v.geometry.w == pytest.approx(G0.w, rel=0.02)
    assert v.geometry.c_r == pytest.approx(G0.c_r, rel=0.02)
    assert v.ehsv.w_sp == pytest.approx(E0.w_sp, rel=0.02)
    assert v.ehsv.w_tm == pytest.approx(E0.w_tm, rel=0.02)
    # the sheet's hysteresis and threshold: the triangle's own widening only, ~0.02 %
    v2 = Valve.from_datasheet({**sheet, "hysteresis": hf["hysteresis"],
                               "threshold": hf["threshold"]})
    assert v2.ehsv.hysteresis < 0.05 and v2.ehsv.threshold < 0.01


@needs_datasheet
def test_cli_rig_with_a_datasheet(tmp_path):
    from servovalve.cli import main

    ds = tmp_path / "sheet.toml"
    ds.write_text("[datasheet]\n" + "".join(f'{k} = "{v}"\n' for k, v in SHEET.items()))
    out = tmp_path / "ds"
    res = CliRunner().invoke(main, ["rig", "--datasheet", str(ds), "--tests",
                                    "no_load,frequency", "--out", str(out)])
    assert res.exit_code == 0, res.output
    with open(out / "rig.csv", newline="") as fh:
        got = {r["quantity"]: float(r["value"]) for r in csv.DictReader(fh)}
    assert got["rated_flow"] * 6e4 == pytest.approx(12.0, rel=0.02)
    assert got["f_90deg"] == pytest.approx(180.0, rel=0.02)


def test_report_figures_are_the_csv_values_converted_by_hand(hf, tmp_path):
    """report.md's data-sheet column shows rig.csv's value in data-sheet units, converted here
    from the unit definitions (1 L = 1e-3 m^3, 1 min = 60 s, 1 bar = 1e5 Pa, 1 mA = 1e-3 A,
    1 ms = 1e-3 s), to its 4 significant digits (half a unit of the 4th: 5e-4 of the value);
    the SI column and the per-test tables show it to 6 (5e-6)."""
    from servovalve.rig.report import write_outputs

    write_outputs(hf, tmp_path, plot=False)
    with open(tmp_path / "rig.csv", newline="") as fh:
        csv_rows = {(r["test"], r["quantity"]): (float(r["value"]), r["unit"])
                    for r in csv.DictReader(fh)}
    by_hand = {"m^3/s": ("L/min", 1e3 * 60.0), "m^3/(s A)": ("L/(min mA)", 1e3 * 60.0 * 1e-3),
               "Pa/A": ("bar/mA", 1e-5 * 1e-3), "s": ("ms", 1e3)}
    report = (tmp_path / "report.md").read_text()
    sheet = report.split("## Data-sheet quantities", 1)[1].split("\n## ", 1)[0]
    seen = set()
    for line in sheet.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 4 or (cells[0], cells[1]) not in csv_rows:
            continue
        value, unit = csv_rows[(cells[0], cells[1])]
        shown_num, shown_unit = cells[2].split(" ", 1)
        si_num, si_unit = cells[3].split(" ", 1)
        assert si_unit == unit and float(si_num) == pytest.approx(value, rel=5e-6, abs=0)
        want_unit, factor = by_hand.get(unit, (unit, 1.0))
        assert shown_unit == want_unit, cells
        assert float(shown_num) == pytest.approx(value * factor, rel=5e-4, abs=0), cells
        seen.add((cells[1], unit))
    assert {("pressure_gain", "Pa/A"), ("rated_flow", "m^3/s"), ("flow_gain", "m^3/(s A)"),
            ("null_leakage", "m^3/s"), ("t90", "s")} <= seen
    # the per-test tables: the SI value of every quantity of rig.csv
    for (test, name), (value, unit) in csv_rows.items():
        section = report.split(f"\n## {test}\n", 1)[1].split("\n## ", 1)[0]
        row = next(ln for ln in section.splitlines() if ln.startswith(f"| {name} |"))
        cells = [c.strip() for c in row.strip().strip("|").split("|")]
        assert cells[2] == unit
        if math.isfinite(value):
            assert float(cells[1]) == pytest.approx(value, rel=5e-6, abs=0), (test, name)
