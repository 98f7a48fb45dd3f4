"""Parameter identification (servovalve fit / servovalve.identify): validation.

Synthetic records are made by the model itself (short, at a coarse but accurate step, so the
tests stay quick), with seeded Gaussian measurement noise. The checks are statistical
(interval coverage), physical (C5q's gains fitted to HF runs against the static-map fit) and
about honesty: an unidentifiable combination, a failed run and bad data rows are reported, never
returned as a plausible fit.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

import servovalve.identify as ident
from servovalve.bench import default_scenario, load_scenario, simulate
from servovalve.bench.profiles import Profile
from servovalve.cli import main
from servovalve.identify import FitError, identify
from servovalve.identify.core import _Evaluator, prepare
from servovalve.identify.data import noise_estimate
from servovalve.params import ParameterError

DT = 2e-4  # solver step of the synthetic records [s]
FS = 1e-3  # sample interval [s] (1 kHz)
T_END = 0.3  # record length [s]
TS = np.round(np.arange(0.0, T_END + FS / 2, FS), 12)
COLS = ("t_s", "com_m", "fr_n", "psr_pa", "xj_m", "dxj_m_s", "p12_pa", "xs_m")
SIG = {"xj_m": "XJ", "dxj_m_s": "DXJ", "p12_pa": "P12", "xs_m": "XS"}


def step_inputs(com_steps=((0.01, 0.005), (0.15, -0.003)), fr_steps=((0.08, 2000.0),)):
    """Step profiles at sample times (the record then holds them exactly, inputs="hold")."""
    com = Profile.steps(0.0, [list(s) for s in com_steps], "profiles.com", "m")
    fr = Profile.steps(0.0, [list(s) for s in fr_steps], "profiles.fr", "N")
    psr = Profile.constant(20e6, "profiles.psr", "Pa")
    return com, fr, psr


def record(model, sc, com, fr, psr, t_end=T_END, dt=DT):
    """A 1 kHz record of ``model`` on ``sc`` with the given input profiles (noise-free)."""
    sc = dataclasses.replace(sc.updated(numerics={"dt": dt, "t_end": t_end, "record_dt": dt}),
                             com=com, fr=fr, psr=psr)
    r = simulate(model, sc)
    ts = np.round(np.arange(0.0, t_end + FS / 2, FS), 12)
    idx = np.round(ts / dt).astype(int)
    d = {"t_s": ts, "com_m": com(ts), "fr_n": fr(ts), "psr_pa": psr(ts)}
    for c, s in SIG.items():
        d[c] = r[s][idx]
    return pd.DataFrame(d)


BASE = default_scenario().updated(numerics={"dt": DT})


@pytest.fixture(scope="module")
def clean():
    return record("C5q", BASE, *step_inputs())


# --------------------------------------------------------------------------------------------
# statistics: coverage of the 95 % intervals
# --------------------------------------------------------------------------------------------


def test_intervals_cover_the_true_values_in_at_least_90_percent_of_seeded_trials(clean):
    """Data from the model itself with seeded Gaussian noise on XJ and P12; the fit starts away
    from the truth. A correct 95 % interval contains the truth in 95 % of trials; over 60
    trials fewer than 54 hits (90 %) would happen by chance with probability 3 %, so this is a
    real check of the interval formula (and of the noise estimate behind the weights)."""
    truth = {"jack.mass": 10.0, "jack.cj": 1000.0, "jack.fdj": 200.0}
    start = BASE.updated(jack={"mass": 8.0, "cj": 1400.0, "fdj": 150.0})
    noise = {"xj_m": 2e-5, "p12_pa": 2e5}  # 20 µm, 0.2 MPa
    n_trials = 60
    hits = dict.fromkeys(truth, 0)
    ok = 0
    for k in range(n_trials):
        rng = np.random.default_rng(1000 + k)
        d = clean[["t_s", "com_m", "fr_n", "psr_pa", "xj_m", "p12_pa"]].copy()
        for c, s in noise.items():
            d[c] = d[c] + rng.normal(0.0, s, len(d))
        f = identify(d, model="C5q", free=list(truth), scenario=start, starts=1,
                     inputs="hold")
        ok += f.ok
        for p, v in truth.items():
            lo, hi = f.ci[p]
            hits[p] += bool(lo <= v <= hi)
    print(f"coverage of the 95 % intervals over {n_trials} seeded trials: {hits}; "
          f"status ok in {ok}")
    for p, h in hits.items():
        assert h >= 0.9 * n_trials, (p, h)
    assert ok >= 0.9 * n_trials


def test_noise_free_fit_recovers_the_truth_and_noise_estimate_is_calibrated(clean):
    f = identify(clean[["t_s", "com_m", "fr_n", "psr_pa", "xj_m", "p12_pa"]], model="C5q",
                 free=["jack.mass", "gains.gq"], scenario=BASE.updated(jack={"mass": 13.0}),
                 starts=1, inputs="hold")
    assert f.values["jack.mass"] == pytest.approx(10.0, rel=1e-6)
    assert f.values["gains.gq"] == pytest.approx(BASE.valve().gains.gq, rel=1e-6)
    # noise-free signals are recognised as such (normalised by their range)
    assert any("normalised by its range" in n for n in f.notes)
    # white noise on a smooth signal: the MAD of 5000 second differences has a relative
    # standard error near 1.7 % (a 10 % tolerance is 6 of them)
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 1.0, 5000)
    y = 0.02 * np.sin(2 * np.pi * 3 * t) + rng.normal(0.0, 1e-5, t.size)
    sigma, noisy = noise_estimate(y)
    assert noisy and sigma == pytest.approx(1e-5, rel=0.1)
    assert not noise_estimate(clean["xj_m"].to_numpy())[1]


# --------------------------------------------------------------------------------------------
# the fitted scenario reproduces the fitted run
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("inputs", ["linear", "hold"])
def test_fitted_toml_reproduces_the_fitted_run(clean, tmp_path, inputs):
    rng = np.random.default_rng(7)
    d = clean[["t_s", "com_m", "fr_n", "psr_pa", "xj_m", "p12_pa"]].copy()
    d["xj_m"] += rng.normal(0.0, 2e-5, len(d))
    d["t_s"] += 5.0  # a record that does not start at t = 0
    f = identify(d, model="C5q", free=["jack.mass", "jack.cj"], scenario=BASE, starts=1,
                 inputs=inputs)
    paths = f.write(tmp_path / "fit")
    sc = load_scenario(paths["fitted.toml"])
    assert sc.jack.mass == f.values["jack.mass"] and sc.jack.cj == f.values["jack.cj"]
    r = simulate("C5q", sc)
    t = f.t
    k = np.round(t / sc.numerics.dt).astype(int)
    assert np.allclose(r.t[k], t, rtol=0, atol=1e-12)
    for c, s in (("xj_m", "XJ"), ("p12_pa", "P12")):
        np.testing.assert_array_equal(r[s][k], f.predicted[c])  # lanes == single run, bit for bit
    table = pd.read_csv(paths["fit.csv"])
    assert list(table.columns) == ["parameter", "value", "ci_low", "ci_high", "unit"]
    assert list(table.parameter) == ["jack.mass", "jack.cj"]
    assert (table.ci_low <= table.value).all() and (table.value <= table.ci_high).all()
    corr = pd.read_csv(paths["correlation.csv"], index_col=0)
    assert corr.shape == (2, 2) and np.allclose(np.diag(corr.to_numpy()), 1.0)
    for name in ("overlay.png", "residuals.png"):
        assert paths[name].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = paths["report.md"].read_text()
    assert "Status: ok" in text and "jack.mass" in text


def test_servovalve_identify_is_callable():
    assert callable(ident) and ident.identify is identify


# --------------------------------------------------------------------------------------------
# identifiability and failures are reported
# --------------------------------------------------------------------------------------------


def test_a_product_of_two_parameters_is_flagged():
    """With the current below saturation everywhere, the EHSV input is
    tm_gain/imax · GA·(Com − XJ): controller.ga and ehsv.tm_gain appear only as a product."""
    com, fr, psr = step_inputs(com_steps=((0.01, 0.002), (0.15, -0.001)))
    d = record("C5q", BASE, com, fr, psr)
    sc = BASE.updated(controller={"ga": 1.2})
    assert np.max(np.abs(d.com_m - d.xj_m)) * 1.425 < sc.ehsv.imax  # never saturates
    f = identify(d[["t_s", "com_m", "fr_n", "psr_pa", "xj_m", "p12_pa"]], model="C5q",
                 free=["controller.ga", "ehsv.tm_gain"], scenario=sc, starts=1, inputs="hold")
    assert f.status == "not identifiable" and not f.ok
    combo = [w for w in f.warnings if "near-singular" in w]
    assert combo and "product controller.ga·ehsv.tm_gain" in combo[0]
    # ... while the product itself is fitted exactly
    assert f.values["controller.ga"] * f.values["ehsv.tm_gain"] == pytest.approx(1.425, rel=1e-4)


def test_a_parameter_without_effect_is_flagged(clean):
    f = identify(clean[["t_s", "com_m", "fr_n", "psr_pa", "xj_m"]], model="C5q",
                 free=["jack.mass", "hf.lap_s1"], scenario=BASE, starts=1, inputs="hold")
    assert f.status == "not identifiable"
    assert any("hf.lap_s1 has no effect" in w for w in f.warnings)


def test_a_run_that_fails_at_the_start_is_refused_and_failed_trials_are_penalised(clean):
    d = clean[["t_s", "com_m", "fr_n", "psr_pa", "xj_m"]]
    # a 10 ms step and a 6 mm stroke: the jack crosses 1.2 mm (a tenth of the stroke) within
    # one step -> the kernel stops the run as "step too coarse"
    coarse = BASE.updated(numerics={"dt": 1e-2})
    bad = coarse.updated(jack={"xj_max": 6e-3})
    with pytest.raises(FitError, match="fails at every starting point.*step too coarse"):
        identify(d, model="C5q", free=["jack.mass"], scenario=bad, starts=2, inputs="hold")
    prob = prepare(d, "C5q", ["jack.xj_max"], coarse, inputs="hold")
    ev = _Evaluator(prob)
    u0 = np.array([prob.params[0].to_u(0.05)])
    r0, j0 = ev.evaluate(u0)
    assert j0 is not None
    rp, jp = ev.evaluate(np.array([math.log(6e-3)]))
    assert jp is None and ev.n_failed == 1 and "step too coarse" in ev.last_failure
    # ten times worse than anything seen: the search turns back
    assert 0.5 * rp @ rp == pytest.approx(10 * 0.5 * r0 @ r0, rel=1e-9)


def test_a_fit_stopped_early_says_not_converged(clean):
    f = identify(clean[["t_s", "com_m", "fr_n", "psr_pa", "xj_m"]], model="C5q",
                 free=["jack.mass", "jack.cj"], scenario=BASE.updated(jack={"mass": 30.0}),
                 starts=1, max_nfev=1, inputs="hold")
    assert f.status == "not converged" and any("without converging" in w for w in f.warnings)


# --------------------------------------------------------------------------------------------
# bad data
# --------------------------------------------------------------------------------------------


def _write(tmp_path, df, name="d.csv"):
    p = tmp_path / name
    df.to_csv(p, index=False)
    return p


def test_bad_rows_are_named(clean, tmp_path):
    d = clean[["t_s", "com_m", "fr_n", "psr_pa", "xj_m"]].copy()
    nan = d.copy()
    nan.loc[3, "xj_m"] = np.nan
    with pytest.raises(ParameterError, match=r"row 3 \(line 5 of the file\): column xj_m"):
        identify(_write(tmp_path, nan), free=["jack.mass"])
    back = d.copy()
    back.loc[10, "t_s"] = back.loc[8, "t_s"]
    with pytest.raises(ParameterError, match=r"row 10 \(line 12 of the file\): time t_s"):
        identify(_write(tmp_path, back), free=["jack.mass"])
    text = d.astype(object)
    text.loc[4, "fr_n"] = "abc"
    with pytest.raises(ParameterError, match="row 4.*fr_n = 'abc' is not a number"):
        identify(_write(tmp_path, text), free=["jack.mass"])
    with pytest.raises(ParameterError, match="missing input column.*psr_pa"):
        identify(d.drop(columns="psr_pa"), free=["jack.mass"])
    with pytest.raises(ParameterError, match="no measured output"):
        identify(d.drop(columns="xj_m"), free=["jack.mass"])
    with pytest.raises(ParameterError, match="unknown section"):
        identify(d, free=["jak.mass"])
    with pytest.raises(ParameterError, match="numerics"):
        identify(d, free=["numerics.dt"])
    with pytest.raises(ParameterError, match="no port pressures"):
        identify(d.assign(p1_pa=0.0), model="C5q", free=["jack.mass"], signals=["p1"])
    moved = d.assign(xj_m=d.xj_m + 0.01)
    with pytest.raises(ParameterError, match="starts at rest at mid-stroke"):
        identify(moved, free=["jack.mass"])


def test_parquet_and_irregular_sampling(tmp_path):
    """An irregular record (samples dropped at random and moved off the solver grid) of a
    smooth command is read from Parquet and fitted: the model is interpolated between its
    steps at the sample times, the inputs between the samples (accurate for a smooth input:
    a 3 Hz, 5 mm sine sampled every 1.5 ms on average is interpolated within 2 µm)."""
    tf = np.round(np.arange(0.0, T_END + 1e-5, 1e-4), 12)
    com = Profile(tf, 0.005 * np.sin(2 * np.pi * 3 * tf), "profiles.com", "m")
    fr = Profile.constant(1000.0, "profiles.fr", "N")
    psr = Profile.constant(20e6, "profiles.psr", "Pa")
    truth = BASE.updated(gains={"gq": 0.5})
    sc = dataclasses.replace(truth.updated(numerics={"t_end": T_END, "record_dt": DT}),
                             com=com, fr=fr, psr=psr)
    r = simulate("C5q", sc)
    rng = np.random.default_rng(5)
    t = np.sort(np.r_[0.0, rng.uniform(0.0, T_END - DT, 200)])
    d = pd.DataFrame({"t_s": t, "com_m": com(t), "fr_n": fr(t), "psr_pa": psr(t),
                      "xj_m": np.interp(t, r.t, r.XJ)})
    p = tmp_path / "d.parquet"
    d.to_parquet(p)
    f = identify(p, model="C5q", free=["gains.gq"], scenario=BASE, starts=1)
    assert f.n_samples == len(d)
    assert f.values["gains.gq"] == pytest.approx(0.5, rel=0.01)


# --------------------------------------------------------------------------------------------
# C5q's gains fitted to HF runs
# --------------------------------------------------------------------------------------------


def _sine(base):
    t = np.round(np.arange(0.0, 1.0 + 5e-4, 1e-3), 12)
    return dataclasses.replace(base, name="sine",
                               com=Profile(t, 0.015 * np.sin(2 * np.pi * 1.5 * t),
                                           "profiles.com", "m"),
                               fr=Profile.constant(2000.0, "profiles.fr", "N"),
                               psr=Profile.constant(20e6, "profiles.psr", "Pa"))


def _rms_xj(res, ref):
    return float(np.sqrt(np.mean((np.interp(ref.t, res.t, res.XJ) - ref.XJ) ** 2)))


def test_c5q_gains_fitted_to_hf_runs_better_the_static_map_fit():
    """The paper's bench run of HF is the measurement. RMS XJ error against HF of C5q with
    the analytic gains, with the gains fitted to the HF static map, and with the gains fitted in
    the time domain: the time-domain fit must do at least as well as the static-map fit on the
    run it was fitted to. XJ alone cannot determine xSS (for |xS| > xSS the C5q flow does not
    contain it, docs/theory.md §6.3): that is flagged, not hidden. On another run (a sine
    command under a constant load) the fitted gains are validated: they must not be worse
    than the analytic gains by more than the paper run gained."""
    dt = 1e-4  # the model error (~1 mm) is far above the step's own error (< 0.1 mm)
    paper = default_scenario().updated(numerics={"dt": dt, "record_dt": dt})
    sine = _sine(paper)
    hf = {s.name: simulate("HF", s, record_dt=2e-4) for s in (paper, sine)}
    f = identify(hf["paper"], model="C5q", free=["gains.gp", "gains.gq"], signals=["xj", "p12"],
                 scenario=paper, starts=2, inputs="hold")
    over = {"gains": {"gp": f.values["gains.gp"], "gq": f.values["gains.gq"]}}
    err = {}
    for s in (paper, sine):
        err[("analytic", s.name)] = _rms_xj(simulate("C5q", s), hf[s.name])
        err[("static", s.name)] = _rms_xj(simulate("C5q", s, gains="fit"), hf[s.name])
        err[("time", s.name)] = _rms_xj(simulate("C5q", s.updated(over)), hf[s.name])
    print({k: round(v * 1e3, 4) for k, v in err.items()}, f.values, f.status)
    assert err[("static", "paper")] < 0.85 * err[("analytic", "paper")]
    assert err[("time", "paper")] <= err[("static", "paper")]
    assert f.rms("xj_m") == pytest.approx(err[("time", "paper")], rel=0.05)
    gain = err[("analytic", "paper")] - err[("time", "paper")]
    assert err[("time", "sine")] - err[("analytic", "sine")] < gain
    # model error, not noise: the intervals are declared too narrow, and xSS is not determined
    assert not f.intervals_valid and any("correlated in time" in w for w in f.warnings)
    assert f.status == "not identifiable" and any("gains.gp" in w for w in f.warnings)


# --------------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------------


def test_cli_fit_end_to_end(clean, tmp_path):
    rng = np.random.default_rng(11)
    d = clean[["t_s", "com_m", "fr_n", "psr_pa", "xj_m", "p12_pa"]].copy()
    d["xj_m"] += rng.normal(0.0, 2e-5, len(d))
    data = _write(tmp_path, d)
    sc = tmp_path / "base.toml"
    sc.write_text(f"[numerics]\ndt = {DT!r}\n[jack]\nmass = 12.0\n")
    runner = CliRunner()
    out = tmp_path / "out"
    res = runner.invoke(main, ["fit", str(data), "--model", "C5q", "--free",
                               "jack.mass,jack.cj", "--scenario", str(sc), "--inputs", "hold",
                               "--starts", "2", "--seed", "3", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "status ok" in res.output and "jack.mass" in res.output
    for name in ("fit.csv", "correlation.csv", "residuals.csv", "overlay.png", "residuals.png",
                 "report.md", "fitted.toml"):
        assert (out / name).is_file(), name
    table = pd.read_csv(out / "fit.csv")
    lo, hi = table.loc[0, ["ci_low", "ci_high"]]
    assert lo <= 10.0 <= hi
    # the fitted scenario runs from the command line and reproduces the fitted run
    sim = tmp_path / "sim"
    res2 = runner.invoke(main, ["simulate", "--model", "C5q", "--scenario",
                                str(out / "fitted.toml"), "--no-plot", "--out", str(sim)])
    assert res2.exit_code == 0, res2.output
    rerun = pd.read_csv(sim / "c5q.csv")
    fitted = pd.read_csv(out / "residuals.csv")
    k = np.round(fitted.t_s.to_numpy() / DT).astype(int)
    np.testing.assert_allclose(rerun.xj_m.to_numpy()[k], fitted.xj_m_model, rtol=1e-8,
                               atol=1e-12)
    # an output folder that is not empty is refused before fitting
    res3 = runner.invoke(main, ["fit", str(data), "--free", "jack.mass", "--out", str(out)])
    assert res3.exit_code == 1 and "not empty" in res3.output
    # not identifiable: exit code 3, a warning, the files still written (and say so)
    out4 = tmp_path / "out4"
    res4 = runner.invoke(main, ["fit", str(data), "--free", "jack.mass,hf.lap_s1", "--scenario",
                                str(sc), "--inputs", "hold", "--starts", "1", "--out",
                                str(out4)])
    assert res4.exit_code == 3, res4.output
    assert "warning: hf.lap_s1 has no effect" in res4.output
    assert "Status: not identifiable" in (out4 / "report.md").read_text()
    # a user error: clean message, exit 1, no traceback
    res5 = runner.invoke(main, ["fit", str(data), "--free", "jack.weight", "--out",
                                str(tmp_path / "out5")])
    assert res5.exit_code == 1 and "jack has no parameter 'weight'" in res5.output
    assert "Traceback" not in res5.output


def test_a_record_with_the_current_instead_of_the_command():
    """Without com_m the command is rebuilt from the current, com = XJ + i/GA: exact when the
    model follows the record, up to the one step of travel by which the controller's position
    lags (v·dt = 0.28 m/s × 2e-4 s = 56 µm at full speed, i.e. 80 µA of 10 mA)."""
    com, fr, psr = step_inputs()
    sc = dataclasses.replace(BASE.updated(numerics={"t_end": T_END, "record_dt": DT}),
                             com=com, fr=fr, psr=psr)
    r = simulate("C5q", sc)
    idx = np.round(TS / DT).astype(int)
    d = pd.DataFrame({"t_s": TS, "i_a": r.I[idx], "fr_n": fr(TS), "psr_pa": psr(TS),
                      "xj_m": r.XJ[idx]})
    f = identify(d, model="C5q", free=["gains.gq"], scenario=BASE, starts=1, inputs="hold")
    assert any("rebuilt from the measured current" in n for n in f.notes)
    assert f.values["gains.gq"] == pytest.approx(BASE.valve().gains.gq, rel=0.02)
    with pytest.raises(FitError, match="controller.ga cannot be fitted"):
        identify(d, model="C5q", free=["controller.ga"], scenario=BASE)
    with pytest.raises(FitError, match="needs the measured position"):
        identify(d.assign(dxj_m_s=0.0).drop(columns="xj_m"), model="C5q", free=["gains.gq"],
                 scenario=BASE)


def test_weights_and_known_noise(clean):
    d = clean[["t_s", "com_m", "fr_n", "psr_pa", "xj_m", "p12_pa"]]
    f = identify(d, model="C5q", free=["jack.mass"], scenario=BASE, inputs="hold",
                 noise={"xj": 1e-5, "p12_pa": 1e5}, weights={"p12": 0.5})
    assert f.sigma == {"xj_m": 1e-5, "p12_pa": 1e5}
    assert f.weights == {"xj_m": 1.0, "p12_pa": 0.5}
    with pytest.raises(FitError, match="weight of p12_pa"):
        identify(d, free=["jack.mass"], scenario=BASE, weights={"p12": 0.0})
    with pytest.raises(FitError, match="not fitted"):
        identify(d, free=["jack.mass"], scenario=BASE, signals=["xj"], weights={"p12": 1.0})
    res = CliRunner().invoke(main, ["fit", "x.csv", "--free", "jack.mass", "--weights", "xj",
                                    "--out", "o"])
    assert res.exit_code == 2 and "expected SIGNAL=NUMBER" in res.output


# --------------------------------------------------------------------------------------------
# inputs between samples: steps found in the record (inputs="auto", the default)
# --------------------------------------------------------------------------------------------


def test_step_changes_finds_isolated_jumps_and_leaves_ramps_linear():
    from servovalve.identify.data import step_changes

    steps = np.array([0.0, 0.0, 0.0, 2.0, 2.0, 2.0, -1.0, -1.0])
    np.testing.assert_array_equal(step_changes(steps), [3, 6])
    ramp = np.array([0.0, 0.0, 1.0, 2.0, 3.0, 3.0, 3.0])
    assert step_changes(ramp).size == 0
    mixed = np.r_[ramp, 7.0, 7.0]  # a ramp, then a jump between constant runs
    np.testing.assert_array_equal(step_changes(mixed), [7])
    assert step_changes(np.array([0.0, 1.0, 1.0]))[0] == 1  # the record's ends count as constant
    noisy = np.random.default_rng(1).normal(size=50)
    assert step_changes(noisy).size == 0
    np.testing.assert_array_equal(step_changes(ramp, "hold"), [2, 3, 4])
    assert step_changes(steps, "linear").size == 0


@pytest.mark.parametrize("record_dt", [1e-3, 5e-5])
def test_auto_inputs_reproduce_what_simulate_saw(record_dt, tmp_path):
    """simulate records each input at the sample time after its step evaluation, so a step
    at t_s on the recording grid first shows at the sample t_k = t_s; the profiles rebuilt by
    inputs="auto" then drive the model exactly as in the run that wrote the record, and the
    residual of the true parameters is the CSV's 9-digit rounding. Linear interpolation
    instead makes each step a ramp over one sample."""
    sc = default_scenario().updated(numerics={"record_dt": record_dt})
    path = simulate("C5q", sc).to_csv(tmp_path / "c5q.csv")
    worst = {}
    for mode in ("auto", "linear"):
        prob = prepare(path, "C5q", ["jack.mass"], sc, inputs=mode)
        ev = _Evaluator(prob)
        (y, msg), = ev.run([np.array([prob.params[0].to_u(10.0)])])
        assert msg == ""
        n = prob.meas.n
        worst[mode] = {c: float(np.abs(y[i * n:(i + 1) * n] - prob.meas.outputs[c]).max()
                                / np.ptp(prob.meas.outputs[c]))
                       for i, c in enumerate(prob.columns)}
        if mode == "auto":
            assert any("com 3 steps, fr 1 step, psr 2 steps held" in x for x in prob.notes)
    assert max(worst["auto"].values()) < 1e-8, worst["auto"]  # rounding of the CSV only
    assert max(worst["linear"].values()) > 1e-3, worst["linear"]


@pytest.mark.slow
@pytest.mark.parametrize("model", ["C5q", "C1"])
@pytest.mark.parametrize("record_dt", [1e-3, 5e-5])
def test_noise_free_simulate_record_is_fitted_to_the_truth(model, record_dt, tmp_path):
    """The defaults of `fit` on simulate's own CSV (paper's scenario) recover the parameters
    it was made with from a start 20 % away: within 0.1 % (the target; the residual floor is
    the 9-digit CSV, so the errors are far smaller)."""
    free = ["jack.mass", "jack.cj", "jack.fdj", "ehsv.w_sp"]
    sc = default_scenario().updated(numerics={"record_dt": record_dt})
    path = simulate(model, sc).to_csv(tmp_path / "r.csv")
    truth = {"jack.mass": sc.jack.mass, "jack.cj": sc.jack.cj, "jack.fdj": sc.jack.fdj,
             "ehsv.w_sp": sc.ehsv.w_sp}
    start = sc.updated(jack={k.split(".")[1]: 1.2 * v for k, v in truth.items()
                             if k.startswith("jack")}, ehsv={"w_sp": 1.2 * sc.ehsv.w_sp})
    f = identify(path, model=model, free=free, scenario=start)
    for p, v in truth.items():
        assert f.values[p] == pytest.approx(v, rel=1e-3), (p, f.values[p], v)
    assert "not converged" not in f.problems


# --------------------------------------------------------------------------------------------
# coverage benchmark (benchmarks/fit_coverage.py): the machinery on a few trials
# --------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_fit_coverage_benchmark_machinery():
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "fit_coverage", Path(__file__).resolve().parents[1] / "benchmarks" / "fit_coverage.py")
    fc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fc)
    kw = dict(model="C5q", trials=3, record_dt=1e-3, dt=1e-4, t_end=0.3,
              free=["jack.mass", "jack.cj"], seed=11, verbose=False)
    r = fc.run_trials(**kw)
    assert r["n"] == 3 and set(r["hits"]) == {"jack.mass", "jack.cj"}
    assert all(0 <= h <= 3 for h in r["hits"].values())
    assert r["truth"] == {"jack.mass": 10.0, "jack.cj": 1000.0}
    # seeded: the same trials give the same fits
    assert fc.run_trials(**{**kw, "trials": 1})["values"]["jack.mass"][0] == \
        r["values"]["jack.mass"][0]
    # the fits are near the truth (20 µm on a 60 mm stroke): within 2 % of the mass
    assert abs(np.mean(r["values"]["jack.mass"]) - 10.0) < 0.2
    text = fc.summary(r)
    assert "jack.mass" in text and "covered" in text and "time per fit" in text


# --------------------------------------------------------------------------------------------
# unit hints: ms time, bar pressures
# --------------------------------------------------------------------------------------------


def test_time_in_ms_is_refused_with_a_unit_hint(clean):
    from servovalve.identify.data import load_measurements

    ms = clean.assign(t_s=clean.t_s * 1000.0)
    with pytest.raises(ParameterError, match=r"column t_s.*1 s apart.*did you mean 1 ms"):
        load_measurements(ms)
    slow = clean.assign(t_s=clean.t_s * 20.0)
    from servovalve.units import ImplausibleValueWarning
    with pytest.warns(ImplausibleValueWarning, match=r"column t_s.*0\.02 s apart"):
        load_measurements(slow)


def test_pressures_in_bar_get_unit_hints(clean):
    from servovalve.identify.data import load_measurements
    from servovalve.units import ImplausibleValueWarning

    bar = clean.assign(psr_pa=clean.psr_pa / 1e5)
    with pytest.raises(ParameterError, match=r"column psr_pa.*200.*did you mean 200 bar"):
        load_measurements(bar)
    p12 = clean.assign(p12_pa=clean.p12_pa / 1e5)
    with pytest.warns(ImplausibleValueWarning, match=r"column p12_pa.*bar"):
        load_measurements(p12)
    mm = clean.assign(xj_m=clean.xj_m * 1e3)
    with pytest.warns(ImplausibleValueWarning, match=r"column xj_m"):
        load_measurements(mm)


@pytest.mark.slow  # 50 fits of the paper's 1-s record
def test_default_fit_intervals_cover_the_truth_on_simulates_1ms_record():
    """The issue's target with every default of `fit` (one start): on `simulate`'s 1 ms record
    of the paper's scenario with sensor noise, each 95 % interval contains the truth in at
    least 90 % of 50 seeded trials (benchmarks/fit_coverage.py)."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "fit_coverage", Path(__file__).resolve().parents[1] / "benchmarks" / "fit_coverage.py")
    fc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fc)
    r = fc.run_trials(model="C5q", trials=50, record_dt=1e-3, seed=0, verbose=False)
    assert r["ok"] == 50
    for p, h in r["hits"].items():
        assert h >= 45, (p, r["hits"])
