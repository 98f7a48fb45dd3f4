"""Models on valves built from data sheets (the catalogue-class sheet of tests/test_datasheet.py
and seeded sheets): the stand reads the sheet's null leakage on every model with a leakage path,
and SQ is the low-fidelity model closest to HF (docs/theory.md §5.9, docs/findings.md)."""

from __future__ import annotations

import importlib.util
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from servovalve import default_scenario
from servovalve.params import InputWarning, ParameterError
from servovalve.rig.core import run_rig
from servovalve.valves.registry import get_model, model_names

LPM = 1e-3 / 60
#: the catalogue-class two-stage valve (15 mA, 38 L/min at 70 bar, 1.0 L/min null leakage at
#: 210 bar, -90° at 100 Hz, -3 dB at 120 Hz, 3 % hysteresis, 0.5 % threshold)
CATALOGUE = {"rated_current": "15 mA", "rated_flow": "38 L/min", "rated_dp": "70 bar",
             "null_leakage": "1.0 L/min", "f_90deg": "100 Hz", "f_3db": "120 Hz",
             "hysteresis": 3.0, "threshold": 0.5}
#: the stand's reading of a stated figure: the sheet states 2 significant figures
STAND_RTOL = 0.02


@pytest.fixture(scope="module")
def catalogue():
    return default_scenario().updated(supply={"psr_nom": 210e5}).with_datasheet(CATALOGUE)


def _has_leakage_path(name: str) -> bool:
    return get_model(name).refusal("leakage") is None


@pytest.mark.parametrize("name", model_names())
def test_stand_reads_the_sheets_null_leakage_or_refuses_by_name(catalogue, name):
    if not _has_leakage_path(name):
        with pytest.raises(ParameterError, match=rf"\b{name}\b"):
            run_rig(name, scenario=catalogue, tests="leakage")
        return
    q = run_rig(name, scenario=catalogue, tests="leakage")["null_leakage"]
    assert q == pytest.approx(1.0 * LPM, rel=STAND_RTOL)


def test_a_model_without_a_leakage_path_is_not_every_model():
    # the parametrised test above must exercise both branches
    paths = [n for n in model_names() if _has_leakage_path(n)]
    assert "SQ" in paths and "HF" in paths and len(paths) < len(model_names())


def test_sq_null_band_comes_from_the_sheets_leakage_not_the_pressure_gain(catalogue):
    """Without gains.ql SQ's null band is that of GP alone, whose leak is several times the
    valve's (the defect this parameterisation removes): the stand shows the difference."""
    v = catalogue.valve()
    assert v.gains.ql == pytest.approx(1.0 * LPM, rel=STAND_RTOL)
    plain = catalogue.updated(gains={"ql": 0.0})
    q0 = run_rig("SQ", scenario=plain, tests="leakage")["null_leakage"]
    assert q0 > 3.0 * LPM


@pytest.mark.slow
def test_sq_and_hf_agree_on_the_whole_stand_for_the_catalogue_valve(catalogue):
    """Rated flow, hysteresis, threshold, null leakage, pressure gain: SQ's stand against HF's
    (one turbulent orifice law with the same Cd·w; the null band from the same leakage and gain)."""
    tests = "no_load,threshold,leakage,pressure_gain"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InputWarning)
        hf = run_rig("HF", scenario=catalogue, tests=tests)
        sq = run_rig("SQ", scenario=catalogue, tests=tests)
    for q in ("rated_flow", "hysteresis", "threshold", "null_leakage"):
        assert sq[q] == pytest.approx(hf[q], rel=STAND_RTOL), q
    # the null pressure gain is GP for both (HF's analytic slope, SQ by construction), read by
    # the stand over a ±current span where the S-curve and the tanh differ: 10 %
    assert sq["pressure_gain"] == pytest.approx(hf["pressure_gain"], rel=0.10)


def _valves_benchmark():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "valves.py"
    spec = importlib.util.spec_from_file_location("servovalve_bench_valves", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def _sq_closest_and_sheet_leak(bench, label, sc, sheet) -> None:
    """SQ's RMS XJ against HF is below every other low-fidelity model's and at most half
    C5q's, and the stand reads the sheet's null leakage on SQ and HF."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InputWarning)
        res = bench.evaluate(label, sc, [m for m in model_names() if m != "HF"])
    xj = {m: r["XJ"] for m, r in res["rows"].items() if "XJ" in r}
    assert min(xj, key=xj.get) == "SQ", xj
    assert xj["SQ"] <= 0.5 * xj["C5q"], xj
    stated = float(sheet["null_leakage"].split()[0]) * LPM
    for name in ("SQ", "HF"):
        assert res["leak"][name] == pytest.approx(stated, rel=STAND_RTOL), name


@pytest.mark.slow
@pytest.mark.parametrize("k", range(3))
def test_sq_is_the_closest_low_fidelity_model_on_seeded_sheet_valves(k):
    """Seeded data sheets (another seed than the benchmark's): SQ's RMS XJ against HF is below
    every other low-fidelity model's and at most half C5q's; its stand reads the sheet's leak."""
    bench = _valves_benchmark()
    rng = np.random.default_rng(4242)
    _sq_closest_and_sheet_leak(bench, *list(bench.sheet_valves(3, rng))[k])


# ---- the stand's report puts the sheet's figures beside its readings ------------------------


def test_rig_flags_a_reading_that_differs_from_the_sheet(catalogue, tmp_path):
    """SQ with the null band of GP alone (gains.ql = 0) leaks several times the sheet's figure:
    the result, report.md and the CLI say so, naming the quantity."""
    from click.testing import CliRunner

    from servovalve.cli import main
    from servovalve.rig.core import STATED_RTOL

    plain = catalogue.updated(gains={"ql": 0.0})
    res = run_rig("SQ", scenario=plain, tests="leakage")
    got, want, dev = res.deviations()["null_leakage"]
    assert want == pytest.approx(1.0 * LPM) and dev > STATED_RTOL
    res.write(tmp_path / "r", plot=False)
    report = (tmp_path / "r" / "report.md").read_text()
    assert "| leakage | null_leakage |" in report and "**differs**" in report
    ok = run_rig("SQ", scenario=catalogue, tests="leakage")
    assert abs(ok.deviations()["null_leakage"][2]) <= STATED_RTOL
    sheet = tmp_path / "cat.toml"
    sheet.write_text("\n".join(f"{k} = {v!r}".replace("'", '"') for k, v in CATALOGUE.items()))
    r = CliRunner().invoke(main, ["rig", "-m", "SQ", "--datasheet", str(sheet), "--set",
                                  "supply.psr_nom=210 bar", "--set", "gains.ql=0", "--tests",
                                  "leakage", "--no-plot", "--out", str(tmp_path / "cli")])
    assert r.exit_code == 0, r.output
    assert "differs from the data sheet: null_leakage" in r.output


def test_rig_measures_the_rated_flow_at_the_sheets_rated_drop(tmp_path):
    """A sheet rated at 140 bar is put on the stand at 140 bar (the rating condition), and its
    rated flow is read back; a stated null bias of 0 is compared as a fraction of rated
    current."""
    sc = default_scenario().with_datasheet({"rated_flow": "38 L/min", "rated_dp": "140 bar",
                                            "null_leakage": "1.0 L/min", "null_bias": 0.0})
    res = run_rig("HF", scenario=sc, tests="no_load,leakage")
    assert res.settings.rated_dp == pytest.approx(140e5)
    dev = res.deviations()
    assert abs(dev["rated_flow"][2]) <= 0.01 and abs(dev["null_leakage"][2]) <= STAND_RTOL
    assert abs(dev["null_bias"][2]) < 1e-6


@pytest.mark.parametrize("name", ["HF", "SQ"])
def test_stand_reads_a_small_valves_narrow_leakage_peak(name):
    """A 1.2 L/min valve with 0.0064 L/min of null leakage at 350 bar has a clearance of about
    a micrometre: its leakage peak is narrower than the spacing of a ±100 % sweep's samples,
    and the stand still reads the sheet's figure."""
    sheet = {"rated_current": "40 mA", "rated_flow": "1.246 L/min", "f_90deg": "153 Hz",
             "null_leakage": "0.006384 L/min"}
    sc = default_scenario().updated(supply={"psr_nom": 350e5}).with_datasheet(sheet)
    q = run_rig(name, scenario=sc, tests="leakage")["null_leakage"]
    assert q == pytest.approx(0.006384 * LPM, rel=STAND_RTOL / 4)


def test_a_sheet_with_a_cross_port_leak_is_derived_and_read_back_on_hf():
    """With hf.clk > 0 the derivation's bracket starts at the clearance the scenario has (a
    clearance of one molecule, the range's end, is where the coupled static solution cannot
    converge), and the stand reads the null leakage in the null region, not the tare the
    cross-port leak adds as the blocked ports saturate."""
    for clk in (2e-13, 1e-12):
        sc = default_scenario().updated(supply={"psr_nom": 210e5},
                                        hf={"clk": clk}).with_datasheet(CATALOGUE)
        res = run_rig("HF", scenario=sc, tests="leakage")
        assert res["null_leakage"] == pytest.approx(1.0 * LPM, rel=STAND_RTOL)


@pytest.mark.parametrize("clk", [2e-13, pytest.param(1e-12, marks=pytest.mark.slow)])
def test_sq_reads_the_sheets_null_leakage_with_a_cross_port_leak(clk):
    """With CLk > 0 HF's blocked-port curve peaks off null, above its edges' own null leakage
    (the leak carries nothing at null, where P1 = P2): the sheet rates the valve at its leak
    (hf.clk_rated = hf.clk) and SQ's null opening is solved on its own stand reading with it, so
    both read the sheet's figure. 2e-13 m^3/(s Pa): the peak off null; 1e-12: the curve rises
    to the null region's edge (the leak's tare)."""
    sc = default_scenario().updated(supply={"psr_nom": 210e5}, hf={"clk": clk}).with_datasheet(
        CATALOGUE)
    assert sc.hf.clk_rated == clk and sc.provenance["hf.clk_rated"] == "datasheet"
    v = sc.valve()
    assert v.gains.ql == pytest.approx(1.0 * LPM, rel=STAND_RTOL) and v.gains.ql_clk == clk
    for name in ("SQ", "HF"):
        q = run_rig(name, scenario=sc, tests="leakage")["null_leakage"]
        assert q == pytest.approx(1.0 * LPM, rel=STAND_RTOL), name


def test_a_leak_grown_after_the_sheet_leaves_sqs_null_band_as_rated():
    """A leakage fault (or any later hf.clk) on a sheet valve is a growing leak and nothing
    else: the rated leak, gains.ql and SQ's null band stay those of the valve as the sheet
    derived it, exactly, and only gains.clk grows; the same holds through the scenario's file
    form (to_dict / from_dict), where the rating is hf.clk_rated."""
    from servovalve.bench.scenario import Scenario
    from servovalve.faults import apply_faults
    from servovalve.formulations.sq import null_constants

    sc = default_scenario().updated(supply={"psr_nom": 210e5}, hf={"clk": 2e-13}).with_datasheet(
        CATALOGUE)
    v = sc.valve()
    band = null_constants(v)
    for worn in (apply_faults(sc, {"leakage": 2e-12}, model="SQ"),
                 sc.updated(hf={"clk": 1e-12}), Scenario.from_dict(sc.to_dict())):
        w = worn.valve()
        assert w.geometry.clk_rated == 2e-13 and w.gains.ql_clk == 2e-13
        assert w.gains.ql == v.gains.ql
        assert null_constants(w) == band
    assert apply_faults(sc, {"leakage": 2e-12}, model="SQ").valve().gains.clk == 2.2e-12


def test_a_clearance_fault_on_a_sheet_valve_reads_its_larger_leakage_at_the_rated_leak():
    """Wear of the clearance changes the edges: gains.ql is the worn HF valve's reading with
    the rated leak, larger than the sheet's, and SQ's band follows it."""
    from servovalve.faults import apply_faults
    from servovalve.formulations.sq import null_constants
    from servovalve.valves.hf import null_leakage

    sc = default_scenario().updated(supply={"psr_nom": 210e5}, hf={"clk": 2e-13}).with_datasheet(
        CATALOGUE)
    worn = apply_faults(sc, {"clearance": 1e-6}, model="SQ")
    w = worn.valve()
    assert w.gains.ql == pytest.approx(null_leakage(worn.hf, worn.fluid, worn.supply), rel=1e-12)
    assert w.gains.ql > 1.2 * sc.valve().gains.ql
    assert null_constants(w)[0] > null_constants(sc.valve())[0]


def test_sq_null_opening_in_the_tare_regime_passes_the_edges_own_null_leakage():
    """The paper's valve rated with CLk = 1e-11 m^3/(s Pa): the stand's reading is the leak's
    tare at the null region's edge (several times the edges' null leakage), so SQ's null opening
    is the one whose edges pass the HF edges' own null leakage — the opening of the same valve
    without the leak, or rated without it."""
    from servovalve.formulations.sq import blocked_leakage_peak, null_constants

    v0 = default_scenario().valve()
    v = default_scenario().updated(hf={"clk": 1e-11, "clk_rated": 1e-11}).valve()
    assert v.gains.ql > 5.0 * v0.gains.ql
    a0, r0, q20 = null_constants(v0)
    a, r, q2 = null_constants(v)
    assert a == pytest.approx(a0, rel=1e-9) and r == pytest.approx(r0, rel=1e-9)
    # and SQ's stand still reads the valve's figure within the stated tolerance
    assert blocked_leakage_peak(v, a, r, q2) == pytest.approx(v.gains.ql, rel=STAND_RTOL)
    # a valve with the same leak, rated without it: the edges' own reading and opening
    v_unrated = default_scenario().updated(hf={"clk": 1e-11}).valve()
    assert v_unrated.gains.ql == v0.gains.ql and null_constants(v_unrated)[0] == a0


def test_a_leak_whose_tare_exceeds_the_stated_leakage_on_sq_warns_and_keeps_the_edges_opening():
    """The catalogue valve with CLk = 2e-12 m^3/(s Pa): SQ's sharp open edges pass 4 % more of
    the leak's tare than the valve's laminar-limited ones, so no null band reads the sheet's
    figure: SQ keeps the opening whose edges pass the valve edges' own null leakage,
    2·K·a·φ(PSR_nom/2) = ql_edges, and says so, naming both parameters (each time the band is
    built, though it is solved once)."""
    import math

    from servovalve.formulations.sq import DP0_REL, null_constants, orifice_constants
    from servovalve.valves.hf import null_leakage

    sc = default_scenario().updated(supply={"psr_nom": 210e5}, hf={"clk": 2e-12}).with_datasheet(
        CATALOGUE)
    v = sc.valve()
    for _ in range(2):
        with pytest.warns(InputWarning, match=r"gains\.ql_clk = 2e-12.*gains\.ql"):
            a, _r, _q2 = null_constants(v)
    k, _dp0, _s0 = orifice_constants(v)
    psr = v.supply.psr_nom
    q_edges = null_leakage(v.geometry.replace(clk=0.0), v.fluid, v.supply)
    d0 = DP0_REL * psr
    assert a == pytest.approx(q_edges / (2 * k * (math.sqrt(psr / 2 + d0) - math.sqrt(d0))),
                              rel=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("k", range(6))
def test_sq_is_the_closest_low_fidelity_model_on_catalogue_sheets(k):
    """The catalogue-class sheets of benchmarks/valves.py (5-60 L/min, 140-280 bar, three of
    them with a cross-port leak the sheet's leakage is read with): the stand reads the sheet's
    null leakage on SQ and HF, and SQ's RMS XJ against HF is below every other low-fidelity
    model's and at most half C5q's."""
    bench = _valves_benchmark()
    _sq_closest_and_sheet_leak(bench, *list(bench.catalogue_valves())[k])
