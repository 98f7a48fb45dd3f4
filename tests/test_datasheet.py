"""Data sheet -> model: rated flow against the turbulent closed form, round trips sheet -> valve
-> sheet quantities and default valve -> sheet -> default parameters, clear errors for
impossible or conflicting sheets, scenario / CLI integration with provenance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from servovalve.bench import default_scenario, simulate
from servovalve.bench.scenario import Scenario
from servovalve.cli import main
from servovalve.datasheet import (
    DataSheet,
    derive,
    f_3db,
    f_90deg,
    null_leakage,
    pressure_gain,
    rated_flow,
)
from servovalve.params import EHSV, Fluid, HFGeometry, ParameterError, Supply
from servovalve.valves.valve import Valve

LPM = 1.0 / 60000.0  # [m^3/s] per L/min


def _turbulent(g: HFGeometry, fl: Fluid, e: EHSV, dp: float = 7e6) -> float:
    # the 4-way valve's drop splits over two equal lands: Q = Cd·w·xS·sqrt(2·(dp/2)/ρ)
    return g.cd * g.w * e.xs_max * math.sqrt(dp / fl.rho)


# ---- rated flow -------------------------------------------------------------------------------

def test_rated_flow_in_the_turbulent_limit_is_the_closed_form():
    """c_r -> 1e-10 m (the table's floor) and Re_cr = 0 (floored at 1e-9 in the law): the HF
    law is the ideal orifice, and the rated flow is Cd·w·xSmax·sqrt(Δp_R/ρ)."""
    g, fl, e = HFGeometry(c_r=1e-10), Fluid(re_cr=0.0), EHSV()
    q = rated_flow(g, fl, e)
    assert q == pytest.approx(_turbulent(g, fl, e), rel=1e-6)
    assert q == pytest.approx(1.6607e-4, rel=1e-4)  # 9.96 L/min


def test_default_law_departs_from_the_turbulent_closed_form_by_its_laminar_part():
    """At the default c_r = 2.5 µm, Re_cr = 12 the open edge carries a laminar resistance in
    series (its crossover flow Re_cr·μ·w/(2ρ)) and the closed edges leak: the rated flow is a
    little below the turbulent value. The series law predicts the open edge's deficit:
    Q = 2Δp/(R_l + sqrt(R_l² + 4 R_t Δp)) at Δp = 3.5 MPa per land."""
    g, fl, e = HFGeometry(), Fluid(), EHSV()
    q = rated_flow(g, fl, e)
    qt = _turbulent(g, fl, e)
    a2 = (g.w ** 2) * (e.xs_max ** 2 + g.c_r ** 2)
    rt = fl.rho / (2 * g.cd ** 2 * a2)
    rl = fl.re_cr * fl.mu * g.w / (4 * g.cd ** 2 * a2)
    dp = 3.5e6
    q_edge = 2 * dp / (rl + math.sqrt(rl * rl + 4 * rt * dp))
    assert q / qt - 1 == pytest.approx(-1.54e-3, abs=0.2e-3)  # the documented departure
    assert q == pytest.approx(q_edge, rel=2e-4)  # closed edges' leakage: ~1e-5 of Q_R


def test_rated_flow_scales_as_sqrt_of_the_drop_in_the_turbulent_limit():
    g, fl, e = HFGeometry(c_r=1e-10), Fluid(re_cr=0.0), EHSV()
    assert rated_flow(g, fl, e, 28e6) / rated_flow(g, fl, e, 7e6) == pytest.approx(2.0, 1e-9)


# ---- round trips --------------------------------------------------------------------------

def test_default_valve_as_a_sheet_rebuilds_its_parameters():
    g, fl, sup, e = HFGeometry(), Fluid(), Supply(), EHSV()
    sheet = DataSheet(rated_current=e.imax, rated_flow=rated_flow(g, fl, e),
                      null_leakage=null_leakage(g, fl, sup, e), f_90deg=f_90deg(e),
                      f_3db=f_3db(e))
    # start from a different valve, so that nothing is kept by accident
    start_g = HFGeometry(w=3e-3, c_r=6e-6)
    start_e = EHSV(imax=0.02, w_tm=2 * math.pi * 800, w_sp=2 * math.pi * 100)
    d = derive(sheet, start_g, fl, sup, start_e)
    for got, want in ((d.hf.w, g.w), (d.hf.c_r, g.c_r), (d.ehsv.imax, e.imax),
                      (d.ehsv.w_tm, e.w_tm), (d.ehsv.w_sp, e.w_sp)):
        assert got == pytest.approx(want, rel=0.02)
    assert set(d.derived) >= {"hf.w", "hf.c_r", "ehsv.imax", "ehsv.w_tm", "ehsv.w_sp"}


@settings(max_examples=12, deadline=None)
@given(q_r=st.floats(2.0, 60.0), leak=st.floats(0.05, 1.0), f90=st.floats(60.0, 450.0),
       cur=st.sampled_from([0.008, 0.015, 0.04]))
def test_valve_from_a_sheet_meets_the_sheet(q_r, leak, f90, cur):
    sheet = DataSheet(rated_flow=q_r * LPM, null_leakage=leak * LPM, f_90deg=f90,
                      rated_current=cur)
    v = Valve.from_datasheet(sheet)
    e = v.ehsv
    assert e.imax == cur
    assert rated_flow(v.geometry, v.fluid, e) == pytest.approx(q_r * LPM, rel=0.01)
    assert null_leakage(v.geometry, v.fluid, v.supply, e) == pytest.approx(leak * LPM, rel=0.01)
    assert f_90deg(e) == pytest.approx(f90, rel=0.01)
    # the gains of the simplified models follow the derived geometry (Merritt)
    vel = math.sqrt(v.supply.psr_nom / v.fluid.rho)
    assert v.gains.gq == pytest.approx(v.geometry.cd * v.geometry.w * vel, rel=1e-12)


def test_sheet_with_pressure_gain_meets_it():
    sheet = DataSheet(rated_flow="15 L/min", pressure_gain="6e10 Pa/A")
    d = derive(sheet)
    assert d.achieved["pressure_gain"] == pytest.approx(6e10, rel=0.01)
    assert pressure_gain(d.hf, Fluid(), Supply(), d.ehsv) == pytest.approx(6e10, rel=0.01)


def test_f_3db_and_damping_set_the_torque_motor():
    d = derive(DataSheet(f_90deg=200.0, f_3db=260.0, damping=0.7))
    assert d.ehsv.zeta_tm == 0.7
    assert f_90deg(d.ehsv) == pytest.approx(200.0, rel=1e-6)
    assert f_3db(d.ehsv) == pytest.approx(260.0, rel=1e-6)


def test_second_order_variant_from_the_sheet():
    e2 = EHSV(order=2)
    d = derive(DataSheet(f_90deg=150.0, f_3db=180.0), ehsv=e2)
    assert f_90deg(d.ehsv) == pytest.approx(150.0, rel=1e-6)
    assert f_3db(d.ehsv) == pytest.approx(180.0, rel=1e-6)
    with pytest.raises(ParameterError, match="over-determine"):
        derive(DataSheet(f_90deg=150.0, f_3db=180.0, damping=0.5), ehsv=e2)


def test_hysteresis_threshold_and_null_bias_from_the_sheet():
    d = derive(DataSheet(hysteresis=3.0, threshold=0.5, null_bias=2.0))
    e = d.ehsv
    # the loop a slow cycle shows is the torque motor's own plus the threshold's dead band
    assert (e.hysteresis, e.threshold) == (2.5, 0.5)
    # zero spool opening at +2 % rated current
    assert e.tm_gain * 0.02 + e.xs_bias / e.xs_max == pytest.approx(0.0, abs=1e-15)


# ---- errors ---------------------------------------------------------------------------------

@pytest.mark.parametrize("fields, pattern", [
    ({"rated_flow": "5000 L/min"},
     r"datasheet\.rated_flow = 0\.0833333 m\^3/s cannot be reached: it needs hf\.w outside its "
     r"range \[1e-05, 1\] m; .* reachable rated_flow is \[.*\] m\^3/s"),
    ({"null_leakage": "300 L/min"}, r"datasheet\.null_leakage = .* m\^3/s cannot be reached.*"
                                   r"hf\.c_r.*reachable null_leakage"),
    ({"hysteresis": 0.5, "threshold": 1.0}, r"datasheet\.hysteresis = 0\.5 %.*threshold"),
    ({"null_leakage": "0.3 L/min", "pressure_gain": 1e12},
     r"datasheet\.null_leakage and datasheet\.pressure_gain conflict"),
    ({"rated_dp": 7e6}, r"datasheet\.rated_dp is given without datasheet\.rated_flow"),
    ({"rated_flw": 1e-4}, r"unknown data-sheet field\(s\) datasheet\.rated_flw"),
    ({"rated_flow": "10 bar"}, r"datasheet\.rated_flow = '10 bar' is a pressure"),
    ({"threshold": 80.0}, r"datasheet\.threshold = 80 % is out of range \[0, 50\] %"),
])
def test_impossible_or_conflicting_sheets_are_named(fields, pattern):
    with pytest.raises(ParameterError, match=pattern):
        Valve.from_datasheet(**fields)


def test_a_scenario_that_writes_a_derived_parameter_is_over_determined():
    with pytest.raises(ParameterError, match=r"over-determined: hf\.w.*datasheet\.rated_flow"):
        Scenario.from_dict({"hf": {"w": 5e-3}, "datasheet": {"rated_flow": "12 L/min"}})


# ---- scenario, provenance, CLI ----------------------------------------------------------------

def test_datasheet_section_derives_the_valve_with_provenance():
    sc = Scenario.from_dict({"datasheet": {"rated_flow": "12 L/min", "f_90deg": "180 Hz",
                                           "threshold": 0.5}})
    assert sc.provenance["hf.w"] == "datasheet" and sc.provenance["ehsv.w_sp"] == "datasheet"
    assert sc.provenance["gains.gq"] == "datasheet"
    assert rated_flow(sc.hf, sc.fluid, sc.ehsv) == pytest.approx(12 * LPM, rel=1e-6)
    rows = {r["name"]: r for r in sc.parameter_rows()}
    assert rows["hf.w"]["tag"] == "[datasheet]" and rows["hf.c_r"]["tag"] == "[default]"
    assert rows["gains.gq"]["value"] == pytest.approx(sc.valve().gains.gq)
    # a value written later wins: it is the scenario's, no longer derived
    sc2 = sc.updated(hf={"w": 5e-3})
    assert sc2.provenance["hf.w"] == "scenario" and sc2.hf.w == 5e-3


def test_valve_from_a_sheet_runs_its_own_ehsv_on_the_bench():
    sc = default_scenario().updated(numerics={"t_end": 0.05})
    v = Valve.from_datasheet(f_90deg=120.0)
    r_v = simulate("C5q", sc, valve=v)
    r_s = simulate("C5q", sc.with_datasheet({"f_90deg": 120.0}))
    assert np.array_equal(r_v.XS, r_s.XS)
    assert not np.array_equal(r_v.XS, simulate("C5q", sc).XS)


def test_cli_datasheet_option_on_params_and_simulate(tmp_path):
    f = tmp_path / "sheet.toml"
    f.write_text('[datasheet]\nrated_flow = "12 L/min"\nnull_leakage = "0.3 L/min"\n'
                 'f_90deg = "180 Hz"\nhysteresis = 3.0\nthreshold = 0.5\n')
    run = CliRunner().invoke(main, ["params", "--datasheet", str(f)])
    assert run.exit_code == 0, run.output
    tagged = {ln.split()[0] for ln in run.output.splitlines() if "[datasheet]" in ln}
    # f_90deg alone scales the EHSV's torque motor and spool together; the stated leakage
    # rates the valve at its cross-port leak (hf.clk_rated)
    assert tagged == {"hf.w", "hf.c_r", "hf.clk_rated", "gains.gp", "gains.gq", "ehsv.w_sp",
                      "ehsv.w_tm", "ehsv.hysteresis", "ehsv.threshold"}
    out = tmp_path / "sim"
    run = CliRunner().invoke(main, ["simulate", "-m", "C5q", "--datasheet", str(f),
                                    "--set", "numerics.t_end=0.02", "--no-plot", "--out",
                                    str(out)])
    assert run.exit_code == 0, run.output
    assert (out / "c5q.csv").is_file()
    bad = tmp_path / "bad.toml"
    bad.write_text('rated_flow = "4000 L/min"\n')
    run = CliRunner().invoke(main, ["simulate", "-m", "C5q", "--datasheet", str(bad),
                                    "--no-plot", "--out", str(tmp_path / "x")])
    assert run.exit_code != 0 and "Traceback" not in run.output
    assert "datasheet.rated_flow" in run.output and "reachable" in run.output


def test_a_stated_lap_is_applied_before_the_leakage_is_met():
    """An overlap throttles the null leakage, so the same leakage needs a wider clearance than
    the critical-centre valve; both valves meet the sheet."""
    base = derive(DataSheet(rated_flow="10 L/min", null_leakage="0.1 L/min"))
    lapped = derive(DataSheet(rated_flow="10 L/min", null_leakage="0.1 L/min", lap="1 um"))
    assert lapped.hf.laps == (1e-6,) * 4
    assert lapped.hf.c_r > base.hf.c_r
    for d in (base, lapped):
        assert null_leakage(d.hf, Fluid(), Supply(), d.ehsv) == pytest.approx(0.1 * LPM, 1e-6)
        assert rated_flow(d.hf, Fluid(), d.ehsv) == pytest.approx(10 * LPM, rel=1e-6)


def test_f90_is_read_at_25_percent_current_when_the_plays_add_lag():
    """With hysteresis and threshold the spool's phase at ±25 % rated current is −90° at the
    sheet's f_90deg (measured on the compiled EHSV step, independently of how ωSP was solved),
    and the small-signal −90° frequency lies above it (the plays only add lag)."""
    from servovalve.datasheet import DataSheet, derive, f_90deg, spool_phase

    e = derive(DataSheet(f_90deg=180.0, hysteresis=2.0, threshold=0.4)).ehsv
    assert spool_phase(e, 180.0, 0.25) == pytest.approx(-90.0, abs=0.05)
    assert f_90deg(e) > 180.0 * 1.01
    lin = derive(DataSheet(f_90deg=180.0)).ehsv  # no plays: the closed form, no correction
    assert f_90deg(lin) == pytest.approx(180.0, rel=1e-9)
    assert spool_phase(lin, 180.0, 0.25) == pytest.approx(-90.0, abs=0.05)


# ---- a sheet checked against itself (docs/datasheet.md, "Checks") ----------------------------

#: A catalogue-class two-stage valve (illustrative figures of the kind catalogues state).
CATALOGUE = {"rated_current": "15 mA", "rated_flow": "38 L/min", "rated_dp": "70 bar",
             "null_leakage": "1.0 L/min", "f_90deg": "100 Hz", "f_3db": "120 Hz",
             "hysteresis": 3.0, "threshold": 0.5}
SUPPLY_210 = Supply(psr_nom=210e5)


def _no_warnings():
    import warnings

    from servovalve.params import InputWarning

    ctx = warnings.catch_warnings()
    ctx.__enter__()
    warnings.simplefilter("error", InputWarning)
    return ctx


def _tf_frequencies(e: EHSV) -> tuple[float, float]:
    """(−90°, −3 dB) frequencies [Hz] of xS/(xSmax·u) from the EHSV's state-space matrices,
    C (jωI − A)⁻¹ B on a fine grid refined by bisection (none of the derivation's formulas)."""
    from scipy.optimize import brentq

    from servovalve.bench.ehsv import ehsv_matrices

    a, b = ehsv_matrices(e)

    def h(f: float) -> complex:
        return complex(np.linalg.solve(2j * math.pi * f * np.eye(3) - a, b)[2]) / e.xs_max

    f = np.logspace(0, 4, 4001)
    hs = np.array([h(x) for x in f])
    ph = np.unwrap(np.angle(hs))
    k90 = int(np.argmax(ph < -math.pi / 2))
    k3 = int(np.argmax(np.abs(hs) < 1 / math.sqrt(2)))
    f90 = brentq(lambda x: np.angle(h(x)) + math.pi / 2, f[k90 - 1], f[k90], xtol=1e-9)
    f3 = brentq(lambda x: abs(h(x)) - 1 / math.sqrt(2), f[k3 - 1], f[k3], xtol=1e-9)
    return f90, f3


def test_catalogue_sheet_is_accepted_without_warnings_and_met():
    from servovalve.datasheet import FREQ_RTOL

    ctx = _no_warnings()
    try:
        d = derive(DataSheet.from_dict(CATALOGUE), supply=SUPPLY_210)
    finally:
        ctx.__exit__(None, None, None)
    f90, f3 = _tf_frequencies(d.ehsv)
    assert f90 == pytest.approx(100.0, rel=FREQ_RTOL)
    assert f3 == pytest.approx(120.0, rel=FREQ_RTOL)
    assert rated_flow(d.hf, Fluid(), d.ehsv) == pytest.approx(38 * LPM, rel=1e-6)
    assert null_leakage(d.hf, Fluid(), SUPPLY_210, d.ehsv) == pytest.approx(1.0 * LPM, rel=1e-6)


@pytest.mark.parametrize("fields, names", [
    # the loop makes the stand read the sheet's rated flow loop/2 % low: 25 % for a 50 % loop
    ({"rated_flow": "19 L/min", "hysteresis": 50.0},
     [r"datasheet\.hysteresis = 50 %", r"datasheet\.rated_flow", r"25 % low"]),
    ({"rated_flow": "19 L/min", "hysteresis": 50.0, "threshold": 49.0},
     [r"datasheet\.hysteresis = 50 %", r"datasheet\.threshold = 49 %"]),
    ({"threshold": 12.0}, [r"datasheet\.threshold = 12 %"]),
    ({"rated_flow": "19 L/min", "null_leakage": "100 L/min"},
     [r"datasheet\.null_leakage = 0\.00166667 m\^3/s", r"datasheet\.rated_flow",
      r"supply\.psr_nom", r"3\.11 x the rated flow"]),
    ({"f_90deg": "160 Hz", "f_3db": "10 Hz"},
     [r"datasheet\.f_3db = 10 Hz", r"datasheet\.f_90deg = 160 Hz", r"-24 dB"]),
    # 12 % of 0.5 mm on top of the rated travel passes the 0.55 mm end stop
    ({"null_bias": 12.0}, [r"datasheet\.null_bias = 12 %", r"ehsv\.xs_stop = 0\.00055 m"]),
])
def test_self_contradicting_sheets_are_refused_naming_every_field(fields, names):
    with pytest.raises(ParameterError) as exc:
        derive(DataSheet.from_dict(fields))
    for pat in names:
        assert __import__("re").search(pat, str(exc.value)), (pat, str(exc.value))


@pytest.mark.parametrize("fields, names", [
    ({"rated_flow": "19 L/min", "hysteresis": 8.0},
     [r"datasheet\.hysteresis = 8 %", r"rated flow 4 % below"]),
    ({"hysteresis": 4.0, "threshold": 3.0}, [r"datasheet\.threshold = 3 %"]),
    ({"rated_flow": "19 L/min", "null_leakage": "4 L/min"},
     [r"datasheet\.null_leakage", r"datasheet\.rated_flow", r"0\.125 x the rated flow"]),
    ({"f_90deg": "160 Hz", "f_3db": "60 Hz"},
     [r"datasheet\.f_3db = 60 Hz and datasheet\.f_90deg = 160 Hz", r"one real pole"]),
])
def test_unusual_sheets_warn_naming_the_fields(fields, names):
    from servovalve.params import InputWarning

    with pytest.warns(InputWarning) as rec:
        derive(DataSheet.from_dict(fields))
    text = " | ".join(str(w.message) for w in rec)
    for pat in names:
        assert __import__("re").search(pat, text), (pat, text)


def test_f90_alone_scales_the_ehsv_design_and_keeps_a_servovalve_bandwidth():
    """With only f_90deg the torque motor and the spool are scaled together: the derived valve
    keeps the default EHSV's ratio f_3db/f_90deg (1.28), not a 26 Hz spool behind a 500 Hz
    torque motor; no warning."""
    e0 = EHSV()
    ctx = _no_warnings()
    try:
        e = derive(DataSheet(f_90deg=100.0)).ehsv
        e7 = derive(DataSheet(f_90deg=700.0)).ehsv  # beyond the default torque motor: scaled
    finally:
        ctx.__exit__(None, None, None)
    f90, f3 = _tf_frequencies(e)
    assert f90 == pytest.approx(100.0, rel=1e-6)
    assert f3 / f90 == pytest.approx(f_3db(e0) / f_90deg(e0), rel=1e-6)
    assert e.w_tm / e.w_sp == pytest.approx(e0.w_tm / e0.w_sp, rel=1e-12)
    assert f_90deg(e7) == pytest.approx(700.0, rel=1e-6)


def test_f90_alone_with_the_users_torque_motor_warns_what_the_stand_reads():
    from servovalve.params import InputWarning

    with pytest.warns(InputWarning, match=r"datasheet\.f_90deg = 100 Hz.*ehsv\.w_tm = 3141\.6 "
                                          r"rad/s.*-3 dB at 25\.5[0-9]* Hz.*90 % in"):
        e = derive(DataSheet(f_90deg=100.0), torque_motor_given=True).ehsv
    assert e.w_tm == EHSV().w_tm and f_90deg(e) == pytest.approx(100.0, rel=1e-9)
    with pytest.raises(ParameterError,
                       match=r"datasheet\.f_90deg = 700 Hz.*reachable f_90deg is \(0, 500\) Hz"):
        derive(DataSheet(f_90deg=700.0), torque_motor_given=True)
    # a scenario that writes the torque motor keeps it
    sc = Scenario.from_dict({"ehsv": {"w_tm": 2 * math.pi * 400}})
    sc2 = sc.with_datasheet({"f_90deg": 200.0})
    assert sc2.ehsv.w_tm == 2 * math.pi * 400 and sc2.provenance["ehsv.w_tm"] == "scenario"


# ---- the order of --datasheet and --set ---------------------------------------------------------

def _sheet_file(tmp_path):
    f = tmp_path / "cat.toml"
    f.write_text("[datasheet]\n" + "".join(
        f"{k} = {v!r}\n".replace("'", '"') for k, v in CATALOGUE.items()))
    return f


def test_derivation_does_not_depend_on_the_order_of_datasheet_and_set(tmp_path):
    from servovalve.cli.options import cli_scenario
    from servovalve.rig import run_rig

    sheet = _sheet_file(tmp_path)
    scen = tmp_path / "scen.toml"
    scen.write_text('[supply]\npsr_nom = "210 bar"\n\n' + sheet.read_text())
    a = cli_scenario(None, sets={"supply": {"psr_nom": "210 bar"}}, datasheet=sheet)
    b = cli_scenario(scen)
    # the same sheet, derived at the rating supply and overridden after it (Python API)
    c = default_scenario().with_datasheet(CATALOGUE).updated(supply={"psr_nom": "210 bar"})
    # a file's [datasheet] with a --set of the supply: derived again at the new supply
    d = cli_scenario(sheet, sets={"supply": {"psr_nom": "210 bar"}})
    for other in (b, c, d):
        assert other.supply == a.supply
        assert other.hf.w == pytest.approx(a.hf.w, rel=1e-9)
        assert other.hf.c_r == pytest.approx(a.hf.c_r, rel=1e-9)
        assert other.ehsv.w_sp == pytest.approx(a.ehsv.w_sp, rel=1e-9)
        assert other.ehsv.w_tm == pytest.approx(a.ehsv.w_tm, rel=1e-9)
    assert c.provenance["hf.c_r"] == "datasheet" and c.provenance["supply.psr_nom"] == "scenario"
    r = run_rig("HF", scenario=a, tests="leakage")
    assert r["null_leakage"] == pytest.approx(1.0 * LPM, rel=0.02)


def test_a_set_of_a_derived_value_with_a_datasheet_is_over_determined(tmp_path):
    sheet = _sheet_file(tmp_path)
    run = CliRunner().invoke(main, ["params", "--datasheet", str(sheet), "--set", "hf.w=5e-3"])
    assert run.exit_code != 0 and "Traceback" not in run.output
    assert "over-determined: hf.w" in run.output and "datasheet.rated_flow" in run.output


def test_a_value_written_after_the_sheet_is_kept_when_the_supply_changes():
    from servovalve.params import InputWarning

    sc = default_scenario().with_datasheet({"rated_flow": "12 L/min",
                                            "null_leakage": "0.3 L/min"})
    sc = sc.updated(hf={"w": 5e-3})
    with pytest.warns(InputWarning, match=r"datasheet\.rated_flow = .* not met.*hf\.w written "
                                          r"after the data sheet"):
        sc2 = sc.updated(supply={"psr_nom": "210 bar"})
    assert sc2.hf.w == 5e-3 and sc2.provenance["hf.w"] == "scenario"
    # the leakage, stated at the supply, is met at the new one with the kept width
    assert null_leakage(sc2.hf, sc2.fluid, sc2.supply, sc2.ehsv) == pytest.approx(0.3 * LPM,
                                                                                  rel=1e-6)


def test_cli_prints_a_sheets_warning_and_runs(tmp_path):
    f = tmp_path / "loose.toml"
    f.write_text('rated_flow = "19 L/min"\nhysteresis = 8.0\n')
    run = CliRunner().invoke(main, ["params", "--datasheet", str(f)])
    assert run.exit_code == 0, run.output
    err = getattr(run, "stderr", "") or run.output
    assert "warning: datasheet.hysteresis = 8 %" in err
    assert "rated flow 4 % below its static value" in err


def test_a_second_sheet_replaces_the_first_ones_related_fields():
    """A second sheet's rated flow is at its own drop (70 bar unless stated), also when the
    valve is derived again for a new supply."""
    sc = default_scenario().with_datasheet({"rated_flow": "10 L/min", "rated_dp": "100 bar",
                                            "null_leakage": "0.2 L/min"})
    sc = sc.with_datasheet({"rated_flow": "20 L/min"})
    assert sc.datasheet.rated_dp is None and sc.datasheet.null_leakage == pytest.approx(
        0.2 * LPM)
    for s2 in (sc, sc.updated(supply={"psr_nom": "150 bar"})):
        # both sheets' figures hold: the leakage is solved again with the new width
        assert rated_flow(s2.hf, s2.fluid, s2.ehsv) == pytest.approx(20 * LPM, rel=1e-6)
        assert null_leakage(s2.hf, s2.fluid, s2.supply, s2.ehsv) == pytest.approx(0.2 * LPM,
                                                                                  rel=1e-6)
