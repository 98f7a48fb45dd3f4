"""servovalve diagnose: fault hypotheses fitted with a monitor model (docs/diagnose.md).

Quick tests use C5q as its own real system on a short record (cheap: no model error, the
uncalibrated χ² threshold); the slow ones use the issue's set-up: HF records of the 2-s
built-in test with the ±5 % manufacturing spread and sensor noise, diagnosed by SQ with a
threshold calibrated on healthy HF records of other seeds.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

from servovalve.bench.profiles import Profile
from servovalve.bench.run import simulate
from servovalve.bench.scenario import default_scenario
from servovalve.faults import apply_faults, get_fault

NOISE = {"xj_m": 20e-6, "dxj_m_s": 2e-3, "p12_pa": 1e5, "xs_m": 1e-6, "i_a": 1e-5}
COLS = {"XJ": "xj_m", "DXJ": "dxj_m_s", "P12": "p12_pa", "XS": "xs_m", "I": "i_a"}


def short_scenario():
    dt = 2e-4
    com = Profile.steps(0.0, [[0.01, 0.01], [0.2, -0.005]], "profiles.com", "m")
    fr = Profile.steps(0.0, [[0.1, 3000.0]], "profiles.fr", "N")
    psr = Profile.constant(20e6, "profiles.psr", "Pa")
    base = default_scenario().updated(numerics={"dt": dt, "t_end": 0.35, "record_dt": dt})
    return dataclasses.replace(base, com=com, fr=fr, psr=psr)


def own_record(model, sc, faults, seed):
    """The model's own run with faults, sampled at 1 kHz with the issue's noise."""
    r = simulate(model, apply_faults(sc, faults, model=model))
    ts = np.round(np.arange(0.0, sc.numerics.t_end + 5e-4, 1e-3), 12)
    idx = np.round(ts / sc.numerics.dt).astype(int)
    rng = np.random.default_rng(seed)
    d = {"t_s": ts, "com_m": sc.com(ts), "fr_n": sc.fr(ts), "psr_pa": sc.psr(ts)}
    for s, c in COLS.items():
        d[c] = r[s][idx] + rng.normal(0.0, NOISE[c], ts.size)
    return pd.DataFrame(d)


QUICK_FAULTS = ["leakage", "friction", "demagnetisation", "null_bias"]
FAULTS9 = ["leakage", "clearance", "land_wear", "friction", "demagnetisation",
           "air_entrainment", "null_bias", "hysteresis", "threshold"]


def quick(record, **kw):
    from servovalve.diagnose import diagnose

    return diagnose(record, model="C5q", faults=QUICK_FAULTS, scenario=short_scenario(),
                    noise=NOISE, dt=2e-4, calibration=None, **kw)


def test_a_healthy_record_is_healthy():
    d = quick(own_record("C5q", short_scenario(), {}, 1))
    assert d.status == "healthy", d.verdict
    assert set(d.table.verdict) == {"absent"}
    assert list(d.table.columns) == ["fault", "verdict", "severity", "ci_low", "ci_high", "unit"]
    # an absent fault is reported at its healthy value, inside its interval
    for r in d.table.itertuples():
        f = get_fault(r.fault)
        assert r.severity == f.healthy and r.ci_low <= f.healthy <= r.ci_high


@pytest.mark.parametrize("fault", ["demagnetisation", "null_bias"])
def test_a_fault_is_isolated_with_its_severity(fault):
    f = get_fault(fault)
    d = quick(own_record("C5q", short_scenario(), {fault: f.value_at(0.6)}, 2), pairs=False)
    tab = d.table.set_index("fault")
    assert d.present == [fault], (d.verdict, d.table)
    # within 20 % of the true deviation, the unit's spread fitted beside it
    assert abs(f.severity_of(tab.severity[fault]) - 0.6) < 0.12, d.table


def test_the_tail_model_recovers_a_heavy_tail():
    from scipy.stats import genpareto

    from servovalve.diagnose.calibration import tail_fit, tail_quantile, tail_rate

    xi = 0.5
    d = genpareto.rvs(xi, size=4000, random_state=np.random.default_rng(3))
    tail = tail_fit(d)
    # above the 75 % quantile a generalised Pareto sample is one again, of the same shape; the
    # maximum-likelihood shape has a standard error (1 + ξ)/√(exceedances) = 0.047
    assert abs(tail["xi"] - xi) < 4 * (1 + xi) / np.sqrt(0.25 * d.size), tail
    t = tail_quantile(tail, 0.005)
    assert tail_rate(tail, t) == pytest.approx(0.005, rel=1e-9)
    # the true rate at the fitted threshold, within a factor two of the target: the fitted
    # quantile's relative standard error at this size is about 10 %, a rate error of about ξ⁻¹
    # times that, so a factor two is more than three standard errors
    assert 0.0025 < genpareto.sf(t, xi) < 0.01


def test_a_calibration_for_other_inputs_is_refused():
    from servovalve.diagnose import Calibration, DiagnoseError, diagnose

    rec = own_record("C5q", short_scenario(), {}, 4)
    # a calibration carrying a model error measured on another record's inputs
    cal = Calibration("k", 0.005, 10.0, dict.fromkeys(QUICK_FAULTS, 2.7055), [], {}, 20, 0,
                      dict(NOISE), "C5q", "HF", [], [0.0], "other-inputs")
    with pytest.raises(DiagnoseError, match="other inputs"):
        diagnose(rec, model="C5q", faults=QUICK_FAULTS, scenario=short_scenario(), noise=NOISE,
                 dt=2e-4, calibration=cal)


@pytest.mark.slow
def test_the_api_object_and_its_files(tmp_path):
    import servovalve

    rec = own_record("C5q", short_scenario(), {"demagnetisation": 0.18}, 3)
    path = tmp_path / "rec.csv"
    rec.to_csv(path, index=False)
    d = servovalve.diagnose(path, model="C5q", faults=QUICK_FAULTS, scenario=short_scenario(),
                            noise=NOISE, dt=2e-4, calibration=None, pairs=False)
    assert "demagnetisation" in d.verdict and "not calibrated" in d.report()
    figs = d.figures
    assert set(figs) == {"signals.png", "residuals.png"}
    paths = d.write(tmp_path / "out")
    assert {p.name for p in paths.values()} == {"diagnosis.csv", "hypotheses.csv", "report.md",
                                                  "signals.png", "residuals.png"}
    back = pd.read_csv(paths["diagnosis.csv"])
    assert list(back.fault) == QUICK_FAULTS
    # the folder holds one run: writing again needs force
    from servovalve.diagnose import DiagnoseError

    with pytest.raises(DiagnoseError, match="not empty"):
        d.write(tmp_path / "out")
    d.write(tmp_path / "out", force=True)


def test_a_fault_the_monitor_cannot_represent_is_refused_by_name():
    from servovalve.diagnose import examined_faults
    from servovalve.valves.registry import get_model

    ok, refused = examined_faults(get_model("C5"), ["air_entrainment", "friction"], "analytic")
    assert [f.name for f in ok] == ["friction"]
    assert "C5" in refused["air_entrainment"]
    # the default leaves out a fault acting on a measured input (the supply pressure)
    ok, _ = examined_faults(get_model("C5q"), "all", "analytic")
    assert "supply_degradation" not in [f.name for f in ok]


def test_the_trend_fits_a_line_and_a_time_to_the_limit():
    from servovalve.diagnose.trend import time_to_limit

    k = np.arange(6.0)
    s = 0.1 + 0.2 * k
    out = time_to_limit(k, s, np.full(6, 0.01), limit=2.0)
    assert out["slope"] == pytest.approx(0.2, rel=1e-6)
    assert out["records_to_limit"] == pytest.approx((2.0 - 0.1) / 0.2 - 5, rel=1e-6)
    assert out["ttl_low"] <= out["records_to_limit"] <= out["ttl_high"]
    flat = time_to_limit(k, np.full(6, 0.1), np.full(6, 0.01), limit=2.0)
    assert flat["ttl_high"] == np.inf


@pytest.mark.slow
def test_trend_over_a_folder_from_the_cli(tmp_path):
    from click.testing import CliRunner

    from servovalve.cli import main

    sc = short_scenario()
    folder = tmp_path / "records"
    folder.mkdir()
    f = get_fault("demagnetisation")
    for i, sev in enumerate([0.0, 0.3, 0.6, 0.9]):
        own_record("C5q", sc, {"demagnetisation": f.value_at(sev)}, 10 + i).to_csv(
            folder / f"r{i:02d}.csv", index=False)
    scen = tmp_path / "sc.toml"
    from servovalve.identify.result import to_toml

    scen.write_text(to_toml(sc.to_dict()))
    res = CliRunner().invoke(main, ["diagnose", "--trend", str(folder), "--model", "C5q",
                                    "--faults", ",".join(QUICK_FAULTS), "--scenario", str(scen),
                                    "--dt", "2e-4", "--calibration", "none", "--noise",
                                    ",".join(f"{k}={v}" for k, v in NOISE.items()),
                                    "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    t = pd.read_csv(tmp_path / "out" / "trend.csv")
    demag = t[t.fault == "demagnetisation"].sort_values("index")
    assert np.all(np.diff(demag.severity) > 0)
    assert "demagnetisation" in (tmp_path / "out" / "trend.md").read_text()


# ---- the set-up: HF records, SQ monitor, calibrated threshold ------------------------


@pytest.fixture(scope="module")
def bit():
    from servovalve.diagnose import bit_scenario

    return bit_scenario()


def hf_records(bit, units, seed):
    from servovalve.diagnose import real_records
    from servovalve.diagnose.calibration import spread_overrides

    rng = np.random.default_rng(seed)
    return [pd.DataFrame(r) for r in real_records(
        bit, units, [spread_overrides(bit, rng) for _ in units], noise=NOISE, seed=seed)]


@pytest.fixture(scope="module")
def calibration(bit):
    from servovalve.diagnose import calibrate
    from servovalve.diagnose.core import setup

    rec = hf_records(bit, [{}], 999)[0]
    return calibrate(setup(rec, "SQ", "all", None, NOISE, None), n=30, seed=1000)


def sq(record, cal):
    from servovalve.diagnose import diagnose

    return diagnose(record, model="SQ", noise=NOISE, calibration=cal)


@pytest.mark.slow
def test_threshold_false_alarm_rate_against_its_calibration(bit, calibration):
    cal = calibration
    # the tail fit's threshold leaves at most what chance allows above it on its own sample
    # (expected n·α = 0.15; 3 or more has probability < 1e-3)
    assert np.sum(np.asarray(cal.d_healthy) > cal.threshold) <= 2
    assert cal.threshold > np.quantile(cal.d_healthy, 0.75)
    # the rate's bootstrap interval brackets the rate the threshold is set for
    assert cal.tail["rate_low"] <= cal.alpha <= cal.tail["rate_high"], cal.tail
    # the monitor's model error was measured on the record's five signals, 2001 samples each
    assert len(cal.model_error) == 5 * 2001
    # the goodness-of-fit threshold on the healthy Σr², set for 0.1 %: on its own 30 records
    # the expected count above it is 0.03 (2 or more has probability < 1e-3)
    g_thr, g = cal.omnibus()
    assert np.sum(np.asarray(cal.cost_healthy) > g_thr) <= 1
    assert g["rate_low"] <= g["alpha"] <= g["rate_high"], g
    # and on new healthy units (other seeds): no more false alarms than chance allows
    recs = hf_records(bit, [{}] * 8, 4242)
    alarms = [sq(r, cal).status != "healthy" for r in recs]
    assert sum(alarms) <= 1, alarms
    # the calibration round-trips through its file
    from servovalve.diagnose import Calibration

    back = Calibration.from_json(cal.to_json())
    assert back.threshold == cal.threshold and back.scale == cal.scale
    assert json.loads(cal.to_json())["n"] == 30


@pytest.mark.slow
@pytest.mark.parametrize("fault", ["leakage", "clearance", "land_wear", "friction",
                                   "demagnetisation", "air_entrainment", "null_bias",
                                   "hysteresis", "threshold"])
def test_each_fault_at_severity_06_is_isolated(bit, calibration, fault):
    f = get_fault(fault)
    rec = hf_records(bit, [{fault: f.value_at(0.6)}], 77)[0]
    d = sq(rec, calibration)
    named = d.present + d.ambiguous
    if d.detectable[fault] > 0.6:
        # the record cannot show it: the diagnosis says so instead of naming it
        assert "below what this record can show" in d.report().lower() or fault in named
        return
    assert fault in named and len(named) <= 3, (d.verdict, d.table)


@pytest.mark.slow
def test_land_wear_is_examined_by_sq_with_analytic_gains(bit, calibration):
    # SQ's null band reads the HF geometry's laps (its formulation's reads_laps): nothing of
    # the nine modes is refused, and a healthy record has land wear absent
    rec = hf_records(bit, [{}], 78)[0]
    d = sq(rec, calibration)
    assert d.refused == {}
    assert "not examined" not in d.report()
    assert d.table.set_index("fault").verdict["land_wear"] == "absent"


@pytest.mark.slow
def test_a_fault_outside_the_examined_modes_is_detected_unexplained(bit, calibration):
    # a land wear examined by none of the hypotheses asked for: no examined fault explains its
    # record, but the healthy monitor no longer fits it within its healthy distribution
    from servovalve.diagnose import diagnose

    rec = hf_records(bit, [{"land_wear": get_fault("land_wear").value_at(0.6)}], 80)[0]
    others = [f for f in FAULTS9 if f != "land_wear"]
    d = diagnose(rec, model="SQ", faults=others, noise=NOISE, calibration=calibration)
    assert d.status == "unexplained", d.verdict
    assert "outside the examined modes" in d.verdict
    # no examined fault is named for it (never a confident wrong answer)
    assert set(d.table.verdict) == {"absent"}, d.table


@pytest.mark.slow
def test_a_double_fault(bit, calibration):
    units = [{"leakage": get_fault("leakage").value_at(0.7),
              "demagnetisation": get_fault("demagnetisation").value_at(0.7)}]
    d = sq(hf_records(bit, units, 79)[0], calibration)
    named = d.present + d.ambiguous
    assert {"leakage", "demagnetisation"} <= set(named) and len(named) <= 4, d.verdict


@pytest.mark.slow
def test_a_confusable_pair_is_an_ambiguity_group(bit, calibration):
    # a radial clearance and a leak conductance both open a supply-to-port path at null; they
    # differ only off null (the clearance's leak closes as the spool's lap overlaps, a leak
    # does not), which a weak clearance fault barely shows on this record. With the model error
    # removed, they are the closest pair of single faults on it (at severity 0.6 their Σr²
    # differ by 5 q·T; the hysteresis and the threshold by 45 q·T), and at 0.25, near the
    # clearance's detection limit, either explains the record within the threshold
    rec = hf_records(bit, [{"clearance": get_fault("clearance").value_at(0.25)}], 80)[0]
    d = sq(rec, calibration)
    assert d.status == "ambiguous", d.verdict
    assert {"leakage", "clearance"} <= set(d.ambiguous), d.table
    assert "one of" in d.verdict
    # never a confident wrong answer: no fault other than the true one is named present
    assert set(d.present) <= {"clearance"}, d.table


@pytest.mark.slow
def test_a_healthy_hf_unit_is_healthy_from_the_cli(bit, calibration, tmp_path):
    from click.testing import CliRunner

    from servovalve.cli import main

    rec = hf_records(bit, [{}], 81)[0]
    rec.to_csv(tmp_path / "rec.csv", index=False)
    cal = tmp_path / "cal.json"
    calibration.save(cal)
    res = CliRunner().invoke(main, ["diagnose", str(tmp_path / "rec.csv"), "--calibration",
                                    str(cal), "--noise",
                                    ",".join(f"{k}={v}" for k, v in NOISE.items()),
                                    "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    tab = pd.read_csv(tmp_path / "out" / "diagnosis.csv")
    assert set(tab.verdict) == {"absent"}, tab
    assert "Healthy" in (tmp_path / "out" / "report.md").read_text()
