"""Conformance matrix: every registered valve model × every feature of the library.

The rows come from the registry (:func:`servovalve.valves.registry.model_names`), never from a
list written here, so a model added to the registry is run through every feature. A cell either
works and passes a physics check made independently of the code path it exercises (a force
balance, a symmetry, a null, a limit, a fitted value against the truth, a second code path giving
the same bits), or the feature refuses the model: it raises :class:`~servovalve.params.
ParameterError` naming the model and the reason. Which refusals are expected is not written here
either: the model's formulation declares them (:meth:`Formulation.refusal`), so an undeclared
refusal fails its cell, and so does a declared refusal that a feature does not raise.

The cell functions (``CELLS``) take the model's name and a scratch directory and return a short
note of what they checked; ``tests/test_toy_model.py`` runs them on a model registered at run
time, and ``benchmarks/conformance.py`` prints the matrix as a Markdown table. The expensive
cells (both FMUs, the fit, the rig of a valve solved from its geometry) are marked ``slow``.

Everything that loads an FMU's binary runs in a subprocess, as in ``tests/test_fmi.py`` (FMPy
unloads the pythonfmu wrapper when it frees an instance, and the hosting interpreter can crash
later): the helper prints one JSON line and leaves with ``os._exit``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import textwrap
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from servovalve.bench import Profile, simulate
from servovalve.bench import default_scenario as paper_scenario
from servovalve.params import ParameterError
from servovalve.valves.registry import get_model, model_names

#: The system components (issue 26), each switched on by an overlay of the paper's scenario; a
#: component's row of the matrix runs the cells that build their scenario from
#: :func:`default_scenario` with its overlay laid on (``COMPONENT_FEATURES``).
COMPONENTS: dict[str, dict] = {
    "oil": {"oil": {"fluid": "MIL-PRF-5606H", "temperature": 273.15}},
    "coil": {"coil": {"on": True, "temperature": 353.15}},
    "line": {"line": {"l1": 2.0, "l2": 2.0}},
}
#: a component a formulation may refuse: (the formulation's refusal key, the features the
#: component takes no part in). A model whose formulation refuses it refuses every other feature
#: of the component's row with that reason; the rig measures the valve alone and the valve FMU
#: is the valve alone, so the lines are not in them.
COMPONENT_NEEDS: dict[str, tuple[str, tuple[str, ...]]] = {"line": ("line", ("rig", "valve_fmu"))}
#: what a component's feature refuses, by name, for every model (``{model}``: the model's name)
COMPONENT_REFUSALS: dict[str, dict[str, str]] = {}
#: the overlay of the component whose row is running (empty: the plain matrix)
OVERLAY: list[dict] = []


def default_scenario():
    """The paper's scenario, with the overlay of the component under test laid on."""
    sc = paper_scenario()
    return sc.updated(OVERLAY[-1]) if OVERLAY else sc


#: constant inputs of the short bench runs: a held command, an opposing load, nominal supply
COM, FR, PSR = 0.01, 2000.0, 20e6
SIGS = ("XJ", "DXJ", "P12", "I", "XS", "QJ")


def held(t_end: float, dt: float | None = None, **over):
    """The paper's parameters with constant inputs (COM [m], FR [N], PSR [Pa]) for ``t_end`` [s]."""
    num = {"t_end": t_end}
    if dt is not None:
        num["dt"] = dt
    return default_scenario().updated(
        numerics=num,
        profiles={"com": Profile.constant(COM, "profiles.com", "m"),
                  "fr": Profile.constant(FR, "profiles.fr", "N"),
                  "psr": Profile.constant(PSR, "profiles.psr", "Pa")}, **over)


def expected_refusal(model: str, feature: str) -> str | None:
    """The reason the model's formulation declares for refusing ``feature`` (None: it applies)."""
    return get_model(model).refusal(feature)


def _finite(*arrays) -> bool:
    return all(np.all(np.isfinite(np.asarray(a, dtype=float))) for a in arrays)


# ---- cells: one function per feature --------------------------------------------------------


def cell_simulate(model: str, tmp: Path) -> str:
    """The bench holding a command against a load: status ok, finite, at the end the jack's force
    balance AJ·P12 = FR + CJ·v + dry friction (FDJ·sign v sliding, at most FSJ stuck)."""
    sc = held(0.3)
    r = simulate(model, sc)
    assert r.status.ok, r.status
    assert _finite(*(r[s] for s in SIGS))
    j = sc.jack
    aj = 0.5 * (j.a1 + j.a2)
    v = float(r.DXJ[-1])
    dry = aj * float(r.P12[-1]) - FR - j.cj * v
    if v == 0.0:
        assert abs(dry) <= j.fsj, dry
    else:
        # creeping at a steady speed: the residual is the (tiny) inertial force
        assert abs(dry - math.copysign(j.fdj, v)) <= 1e-2 * j.fdj, (dry, v)
    assert abs(float(r.XJ[-1]) - COM) < 0.05 * COM  # the position loop holds the command
    return "force balance at rest"


def cell_characteristic(model: str, tmp: Path) -> str:
    """P12–xS map: finite and converged (a port may reach the cavitation floor), through the null
    (P12(0, 0) = 0), odd in (xS, QJ), increasing in xS at zero flow, and a flow out of port 1
    lowers P12; equal to the model's own steady law."""
    from servovalve.characteristics import pressure_map

    xs = np.linspace(-3e-4, 3e-4, 61)
    q = 2e-5
    cm = pressure_map(model, xs, [-q, 0.0, q], psr=PSR)
    p = cm.p12_pa
    assert _finite(p) and cm.n_not_converged == 0, cm.flag_summary()
    assert np.all(cm.flag[1, 20:41] == 0)  # near null at zero flow no port cavitates
    scale = float(np.max(np.abs(p)))
    assert scale > 0.5 * PSR
    assert abs(p[1, 30]) <= 1e-9 * scale  # the null
    assert np.allclose(p[1], -p[1, ::-1], rtol=0, atol=1e-9 * scale)  # odd at zero flow
    assert np.allclose(p[2], -p[0, ::-1], rtol=0, atol=1e-9 * scale)  # P12(x, q) = −P12(−x, −q)
    assert np.all(np.diff(p[1]) >= -1e-9 * scale)
    assert np.all(p[2] <= p[1] + 1e-9 * scale) and np.any(p[2] < p[1])
    # the map and the model's own steady law are one source
    m = get_model(model)
    from servovalve.valves.valve import Valve

    v = Valve()
    ref, _ = m.steady_p12(xs, 0.0, PSR, v)
    assert np.array_equal(ref, p[1])
    # the flow–pressure map with P12 imposed: the steady law maps its flows back to that P12,
    # or the sweep is refused by name as the formulation declares
    from servovalve.characteristics import flow_map

    xc, pc = [-1e-4, 5e-5, 2e-4], np.linspace(-0.5 * PSR, 0.5 * PSR, 11)
    why = expected_refusal(model, "p12_sweep")
    if why:
        with pytest.raises(ParameterError) as e:
            flow_map(model, xc, p12=pc, psr=PSR, valve=v)
        assert m.name in str(e.value) and why in str(e.value)
        return f"null, odd, monotone, flow sign; P12 sweep refused: {why}"
    fm = flow_map(model, xc, p12=pc, psr=PSR, valve=v)
    assert np.all(fm.flag == 0) and _finite(fm.qj_m3s)
    back, _ = m.steady_p12(fm.xs_m, fm.qj_m3s, PSR, v)
    assert np.allclose(back, fm.p12_pa, rtol=1e-9, atol=1e-9 * PSR)
    assert np.all(np.sign(fm.qj_m3s[:, 5]) == np.sign(xc))  # at P12 = 0 the flow follows xS
    return "null, odd, monotone, flow sign; P12 sweep round trip"


def cell_compare(model: str, tmp: Path) -> str:
    """compare() against its default reference: every run ok, the reference's own error 0, the
    model's XJ within 10 % of the command step of the reference's."""
    from servovalve.compare import compare

    sc = default_scenario().updated(numerics={"t_end": 0.1})
    c = compare([model], scenario=sc, warm=False)
    t = c.table().set_index("model")
    name = get_model(model).name
    assert name in t.index and (t["status"] == "ok").all(), t["status"]
    assert t.loc[c.reference, "max_XJ"] == 0.0
    assert math.isfinite(t.loc[name, "rms_XJ"])
    assert t.loc[name, "max_XJ"] < 0.1 * 0.02, t.loc[name, "max_XJ"]
    return f"vs {c.reference}: max |ΔXJ| {t.loc[name, 'max_XJ'] * 1e3:.2g} mm"


def cell_rig(model: str, tmp: Path) -> str:
    """The rig's no-load flow, pressure-gain and load tests: positive gains, a symmetric valve
    centred on null, load curves on the model's steady law; the internal-leakage test runs
    (positive leakage at null) or is refused by name as the formulation declares."""
    from servovalve.rig import run_rig

    r = run_rig(model, tests=["no_load", "pressure_gain", "load"], strict=True,
                scenario=default_scenario())
    assert r.value("rated_flow") > 0 and r.value("flow_gain") > 0
    assert r.value("symmetry") == pytest.approx(1.0, abs=1e-3)
    assert abs(r.value("null_bias")) < 0.1  # % of rated current
    assert r.value("pressure_gain") > 0
    assert abs(r.value("pressure_null_shift")) < 0.1
    # the load curves (flow at an imposed P12): the model's steady law maps each flow back to
    # its P12, and a load opposing the flow lowers it
    lc = r.curves("load")
    ok = lc["flag"] == 0
    assert ok.sum() > 0.5 * ok.size
    back, _ = get_model(model).steady_p12(lc["xs_m"][ok], lc["flow_m3s"][ok], r.psr, r.valve)
    assert np.allclose(back, lc["p12_pa"][ok], rtol=1e-6, atol=1e-6 * r.psr)
    assert 0.0 < r.value("load_flow_ratio") < 1.0
    why = expected_refusal(model, "leakage")
    if why:
        with pytest.raises(ParameterError) as e:
            run_rig(model, tests=["leakage"])
        assert get_model(model).name in str(e.value) and why in str(e.value)
        return f"leakage test refused: {why}"
    lk = run_rig(model, tests=["leakage"])
    vals = {q.name: q.value for q in lk.quantities}
    assert all(math.isfinite(v) for v in vals.values()), vals
    assert vals["leakage_at_null"] > 0
    assert vals["tare_leakage"] < vals["null_leakage"]  # an opened spool covers the other edges
    return "leakage measured"


def cell_linearize(model: str, tmp: Path) -> str:
    """Operating point holding a load: AJ·P12 = FR; the law's Kq > 0, Kc >= 0; the closed loop
    stable, with the static gains of an integrating plant (command to position 1, load to P12
    1/AJ, load to spool 1/(AJ·Kp)); the point on the model's own static map, and Kp = Kq/Kc its
    slope (central differences)."""
    from servovalve.linear import linearize

    sc = default_scenario()
    lm = linearize(model, sc, fr=FR, psr=PSR)
    op, vc = lm.point, lm.valve
    j = sc.jack
    aj = 0.5 * (j.a1 + j.a2)
    assert aj * op.p12 == pytest.approx(FR, rel=1e-9)
    assert vc.kq > 0 and vc.kc >= 0
    poles = lm.poles("closed_loop")
    assert _finite(poles.real) and np.all(poles.real < 0), poles

    def dc(output, input):  # the closed loop's static gain (at 1e-6 Hz)
        return lm.response("closed_loop", output, input, [1e-6])[0]

    assert abs(dc("xj", "com") - 1.0) < 1e-5
    # a load step, held: the load pressure carries it (δP12 = δFR/AJ) and the spool sits where
    # the law gives that pressure at zero flow (δxS = δP12/Kp)
    assert abs(dc("p12", "fr") * aj - 1.0) < 1e-5
    assert abs(dc("xs", "fr") * aj * vc.kp - 1.0) < 1e-5
    m, v = get_model(model), sc.valve()
    # the operating point lies on the model's static law: P12(xS, QJ = 0) = FR/AJ
    p_op, _ = m.steady_p12(op.xs, 0.0, op.psr, v)
    assert float(p_op) == pytest.approx(op.p12, rel=1e-6)
    h = 2e-3 * v.gains.xss  # well inside the null band (2.2e-8 m for the paper's valve)
    pp, _ = m.steady_p12(op.xs + h, 0.0, op.psr, v)
    pm, _ = m.steady_p12(op.xs - h, 0.0, op.psr, v)
    assert vc.kp == pytest.approx(float(pp - pm) / (2 * h), rel=1e-3)
    return "AJ·P12 = FR, stable, static gains of the loop"


def cell_identify(model: str, tmp: Path) -> str:
    """identify() on a record of the model's own simulate output, one free parameter (the jack's
    mass, started 30 % off): recovers the truth."""
    from servovalve.identify import identify

    dt, fs, t_end = 2e-4, 1e-3, 0.15
    plain = default_scenario()
    if plain.line.on:  # lines need a step that resolves their first resonance
        from servovalve.formulations.line import max_dt

        dt = fs / math.ceil(fs / min(dt, max_dt(plain.line, plain.fluid)))
    com = Profile.steps(0.0, [[0.01, 0.005], [0.08, -0.003]], "profiles.com", "m")
    fr = Profile.steps(0.0, [[0.05, 2000.0]], "profiles.fr", "N")
    psr = Profile.constant(PSR, "profiles.psr", "Pa")
    base = plain.updated(numerics={"dt": dt, "t_end": t_end, "record_dt": dt})
    sc = dataclasses.replace(base, com=com, fr=fr, psr=psr)
    r = simulate(model, sc)
    ts = np.round(np.arange(0.0, t_end + fs / 2, fs), 12)
    idx = np.round(ts / dt).astype(int)
    data = {"t_s": ts, "com_m": com(ts), "fr_n": fr(ts), "psr_pa": psr(ts),
            "xj_m": r.XJ[idx], "p12_pa": r.P12[idx]}
    truth = sc.jack.mass
    f = identify(data, model=model, free=["jack.mass"],
                 scenario=sc.updated(jack={"mass": 1.3 * truth}), inputs="hold")
    assert f.values["jack.mass"] == pytest.approx(truth, rel=1e-5), f.values
    assert f.n_evaluations >= 2  # it moved from the start
    return (f"mass {f.values['jack.mass']:.6g} kg from {1.3 * truth:g} (truth {truth:g}), "
            f"{f.n_evaluations} evaluations")


def cell_diagnose(model: str, tmp: Path) -> str:
    """diagnose() with the model as monitor on a noisy record of its own run with a torque-motor
    gain loss (a fault every model represents): it is named present, the other examined
    fault absent."""
    from servovalve.diagnose import diagnose
    from servovalve.faults import apply_faults, get_fault

    dt, fs, t_end = 2e-4, 1e-3, 0.3
    com = Profile.steps(0.0, [[0.01, 0.005], [0.15, -0.003]], "profiles.com", "m")
    fr = Profile.steps(0.0, [[0.08, 2000.0]], "profiles.fr", "N")
    psr = Profile.constant(PSR, "profiles.psr", "Pa")
    base = default_scenario().updated(numerics={"dt": dt, "t_end": t_end, "record_dt": dt})
    sc = dataclasses.replace(base, com=com, fr=fr, psr=psr)
    f = get_fault("demagnetisation")
    r = simulate(model, apply_faults(sc, {"demagnetisation": f.value_at(0.6)}, model=model))
    ts = np.round(np.arange(0.0, t_end + fs / 2, fs), 12)
    idx = np.round(ts / dt).astype(int)
    noise = {"xj_m": 2e-5, "dxj_m_s": 2e-3}
    rng = np.random.default_rng(0)
    data = {"t_s": ts, "com_m": com(ts), "fr_n": fr(ts), "psr_pa": psr(ts),
            "xj_m": r.XJ[idx] + rng.normal(0, 2e-5, ts.size),
            "dxj_m_s": r.DXJ[idx] + rng.normal(0, 2e-3, ts.size)}
    d = diagnose(data, model=model, faults=["friction", "demagnetisation"], scenario=sc,
                 noise=noise, dt=dt, calibration=None, pairs=False)
    tab = d.table.set_index("fault")
    assert tab.verdict["demagnetisation"] == "present", d.verdict
    assert tab.verdict["friction"] == "absent", d.verdict
    return (f"demagnetisation {tab.severity['demagnetisation']:.3g} (truth "
            f"{f.value_at(0.6):.3g}) present")


def cell_study(model: str, tmp: Path) -> str:
    """A two-run study (jack mass 9 and 11 kg): both runs ok, each run's features equal a
    single simulate() of its (model, scenario) to the bit."""
    import pandas as pd  # noqa: F401  (the study's dataset)

    from servovalve.batch import features_from_result
    from servovalve.study import Study, load_results, run_study

    text = textwrap.dedent(f"""
        [study]
        name = "conformance"
        models = ["{get_model(model).name}"]
        scenario = "paper"
        seed = 1
        [overrides.numerics]
        t_end = 0.05
        {_overlay_toml()}
        [[design]]
        type = "grid"
        [design.factors]
        "jack.mass" = [9.0, 11.0]
        [features]
        e_rms = {{ kind = "rms", signal = "E" }}
        p12_peak = {{ kind = "peak", signal = "P12" }}
        """)
    st = Study.from_text(text)
    s = run_study(st, tmp / "study")
    d = load_results(s.out)
    assert d.complete and len(d.features) == 2 and (d.features.status == 0).all()
    for k in range(2):
        m, sc = st.run_setup(k)
        ref = features_from_result(simulate(m, sc, record_dt=sc.numerics.dt), st.features)
        for name, v in ref.items():
            assert d.features.loc[k, name] == v, (k, name)
    assert d.features.loc[0, "e_rms"] != d.features.loc[1, "e_rms"]  # the mass mattered
    return "features = simulate, bit for bit"


def _overlay_toml() -> str:
    """The running component's overlay as a study's ``[overrides.*]`` tables."""
    if OVERLAY:
        default_scenario()  # the overlay checked as a scenario (and counted as built)
    out = []
    for sec, vals in (OVERLAY[-1] if OVERLAY else {}).items():
        out.append(f"[overrides.{sec}]")
        out += [f"{k} = {json.dumps(v)}" for k, v in vals.items()]
    return "\n        ".join(out)


def cell_progpy(model: str, tmp: Path) -> str:
    """progpy's simulate_to over a few steps with held inputs equals a bench run to the bit, and
    the jack moves towards the command."""
    pytest.importorskip("progpy")
    from servovalve.progpy_adapter import progpy_model

    u = {"com": COM, "fr": FR, "psr": PSR}
    sc = held(0.005).updated(numerics={"record_dt": 1e-4})
    m = progpy_model(model, sc)
    res = m.simulate_to(0.005, lambda t, x=None: m.InputContainer(u), dt=1e-4, save_freq=1e-4,
                        x=m.initialize(m.InputContainer(u)))
    ref = simulate(model, sc)
    n = ref.t.size
    assert [o["xj"] for o in res.outputs][:n] == list(ref.XJ)
    assert ref.XJ[-1] > 0.0
    return f"{n - 1} progpy steps = bench"


def cell_lanes(model: str, tmp: Path) -> str:
    """simulate_batch lanes (two runs that differ) give a single run's records to the bit."""
    from servovalve.batch import simulate_batch

    runs = [(model, held(0.05, jack={"mass": mass})) for mass in (9.0, 11.0)]
    b = simulate_batch(runs, record=SIGS, record_dt=2e-4, threads=1)
    assert b.ok.all()
    for i, (m, sc) in enumerate(runs):
        r = simulate(m, sc, record_dt=2e-4)
        for s in ("t",) + SIGS:
            assert np.array_equal(r[s], b.records[i][s]), (i, s)
    assert not np.array_equal(b.records[0]["XJ"], b.records[1]["XJ"])
    return "lanes = single, bit for bit"


def cell_fast_math(model: str, tmp: Path) -> str:
    """numerics.fast_math: a run and a batch lane in fast mode are ok, recorded as fast, and
    differ from the exact run by rounding only (at most n_steps · eps · max|x| in XJ and P12:
    one rounding of the signal's size per step, see tests/test_fast_math.py)."""
    from servovalve.batch import simulate_batch

    sc = held(0.05)
    fast = sc.updated(numerics={"fast_math": True})
    e = simulate(model, sc, record_dt=2e-4, step_check=False)
    f = simulate(model, fast, record_dt=2e-4, step_check=False)
    b = simulate_batch([(model, fast)], record=("XJ", "P12"), record_dt=2e-4, threads=1)
    assert f.status.ok and b.ok.all() and f.meta["math"] == "fast" == b.result(0).meta["math"]
    worst = 0.0
    for s in ("XJ", "P12"):
        bound = sc.n_steps * np.finfo(float).eps * float(np.max(np.abs(e[s])))
        for got in (f[s], b.records[0][s]):
            d = float(np.max(np.abs(got - e[s])))
            assert d <= bound, (s, d, bound)
            worst = max(worst, d / bound) if bound > 0 else worst
    return f"single and lane within {worst:.1g} of the rounding bound"


def cell_step_check(model: str, tmp: Path) -> str:
    """The step check (bench/steperror.py): a run's estimate is |XJ(dt) − XJ(2·dt)| of the two
    runs, the same in a batch lane, and a resolved run is not announced."""
    from servovalve.batch import simulate_batch

    sc = held(0.05)
    r = simulate(model, sc, record_dt=2e-4)
    r2 = simulate(model, sc, dt=2 * sc.numerics.dt, record_dt=2e-4, step_check=False)
    n = min(r.XJ.size, r2.XJ.size)
    est = r.status["step_error"]
    assert est == pytest.approx(float(np.max(np.abs(r.XJ[:n] - r2.XJ[:n]))), rel=1e-9,
                                abs=1e-15)
    b = simulate_batch([(model, sc)], record=("XJ",), record_dt=2e-4, threads=1)
    assert b.step_errors[0] == est
    # (an unbounded law's note on its stalled P12 may be there: not the step's)
    assert not [w for w in (r.status.get("warning"), b.warnings[0])
                if w and ("step too coarse" in w or "step error not estimated" in w)]
    return f"estimate {est:.2g} m, lanes = single"


# ---- FMUs (binary in a subprocess) ----------------------------------------------------------

HELPER = textwrap.dedent(r'''
    import importlib, json, os, sys
    import numpy as np

    LOG = []

    def open_fmu(path):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy.fmi2 import defaultCallbacks
        d = extract(path)
        md = read_model_description(d)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=d,
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="t")
        def log(comp, inst, status, cat, msg):
            LOG.append(msg.decode())
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(log)
        cb.allocateMemory = defaultCallbacks.allocateMemory
        cb.freeMemory = defaultCallbacks.freeMemory
        fmu.instantiate(callbacks=cb, loggingOn=True)
        fmu._keep = (cb, log)
        return fmu, {v.name: v.valueReference for v in md.modelVariables}

    def set_params(fmu, vr, a):
        # the tunable parameters of a component's overlay, set as an importer sets them
        for k, v in a.get("params", {}).items():
            fmu.setReal([vr[k]], [v])
        for k, v in a.get("bools", {}).items():
            fmu.setBoolean([vr[k]], [v])

    def bench(a):
        # held inputs over n communication steps of h; the FMU's outputs at each step
        fmu, vr = open_fmu(a["fmu"])
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        set_params(fmu, vr, a)
        names = sorted(a["inputs"])
        fmu.setReal([vr[k] for k in names], [a["inputs"][k] for k in names])
        fmu.exitInitializationMode()
        t, rows = 0.0, []
        for _ in range(a["n"]):
            fmu.doStep(t, a["h"])
            t += a["h"]
            rows.append(fmu.getReal([vr[k] for k in a["outputs"]]))
        return {"rows": rows}

    def valve(a):
        # set the inputs of each point, read the outputs (a steady law: direct feedthrough)
        fmu, vr = open_fmu(a["fmu"])
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        set_params(fmu, vr, a)
        fmu.exitInitializationMode()
        rows = []
        for pt in a["points"]:
            names = sorted(pt)
            fmu.setReal([vr[k] for k in names], [pt[k] for k in names])
            rows.append(fmu.getReal([vr[k] for k in a["outputs"]]))
        return {"rows": rows}

    def valve_current(a):
        # the valve FMU with the EHSV inside: the spool after each step at a held current
        fmu, vr = open_fmu(a["fmu"])
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        set_params(fmu, vr, a)
        fmu.setReal([vr["current"]], [0.0])
        fmu.exitInitializationMode()
        fmu.setReal([vr["current"], vr["psr"]], [a["current"], a["psr"]])
        t, xs = 0.0, []
        for _ in range(a["n"]):
            fmu.doStep(t, a["h"])
            t += a["h"]
            xs.append(fmu.getReal([vr["xs"]])[0])
        return {"xs": xs}

    a = json.loads(sys.argv[1])
    try:
        if a.get("setup"):  # a model registered at run time: register it in this process too
            path, mod, fn = a["setup"]
            sys.path.insert(0, path)
            getattr(importlib.import_module(mod), fn)()
        res = globals()[a["task"]](a)
    except Exception as exc:
        import traceback
        res = {"error": f"{type(exc).__name__}: {exc}", "trace": traceback.format_exc(),
               "log": LOG}
    sys.stdout.write("RESULT " + json.dumps(res) + "\n")
    sys.stdout.flush()
    os._exit(0)
''')

#: (directory, module, function) that registers run-time models in the FMU subprocess; set by a
#: test that registers a model (tests/test_toy_model.py)
FMU_SETUP: list[tuple[str, str, str]] = []


def run_helper(tmp: Path, **args) -> dict:
    """One helper task in a fresh interpreter; its JSON result."""
    script = tmp / "conformance_fmu_helper.py"
    script.write_text(HELPER)
    if FMU_SETUP:
        args["setup"] = list(FMU_SETUP[-1])
    proc = subprocess.run([sys.executable, str(script), json.dumps(args)], capture_output=True,
                          text=True, timeout=900, env=dict(os.environ))
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert lines, f"helper gave no result (exit {proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    res = json.loads(lines[-1][len("RESULT "):])
    refused = [m.split("ParameterError: ", 1)[1] for m in res.get("log", [])
               if "ParameterError: " in m]
    if "error" in res and refused:  # the FMU refused, with its reason logged: a refusal
        raise ParameterError(refused[0])
    assert "error" not in res, res.get("trace", res)
    return res


def fmu_parameters(overlay: dict | None = None, names=None) -> dict:
    """The running component's overlay as FMU parameter values: ``params`` (reals) and
    ``bools``, each in the unit the FMU declares (a fluid's name as its code); with ``names``
    (an FMU's variables) only those it has."""
    over = (OVERLAY[-1] if OVERLAY else {}) if overlay is None else overlay
    sc = paper_scenario().updated(over)
    reals, bools = {}, {}
    for sec, keys in over.items():
        for key in keys:
            if names is not None and f"{sec}.{key}" not in names:
                continue
            v = getattr(getattr(sc, sec), key)
            (bools if isinstance(v, bool) else reals)[f"{sec}.{key}"] = v
    return {"params": reals, "bools": bools}


def _export_validated(tmp: Path, model: str, component: str, valve_input: str = "spool"
                      ) -> tuple[Path, list, list]:
    """Export an FMU, have FMPy validate it, return it with its (inputs, outputs) names."""
    pytest.importorskip("pythonfmu")
    pytest.importorskip("fmpy")
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    from servovalve.fmi import export_fmu

    path = export_fmu(tmp / f"{get_model(model).name}_{component}_{valve_input}.fmu", model,
                      component=component, valve_input=valve_input)
    problems = validate_fmu(str(path))
    assert problems == [], problems
    md = read_model_description(str(path))
    ins = [v.name for v in md.modelVariables if v.causality == "input"]
    outs = [v.name for v in md.modelVariables if v.causality == "output"]
    assert ins and outs, (ins, outs)
    _export_validated.names = {v.name for v in md.modelVariables}
    return path, ins, outs


def cell_bench_fmu(model: str, tmp: Path) -> str:
    """The bench FMU, validated by FMPy, stepped by FMPy with held inputs: its position and load
    pressure equal simulate()'s at every communication point (to 1e-9 of their range). In a
    component's row the FMU is the paper's and the component's parameters are set through FMI
    before initialization, as an importer sets them."""
    path, ins, outs = _export_validated(tmp, model, "bench")
    assert set(ins) == {"com", "fr", "psr"} and {"xj", "p12", "xs"} <= set(outs)
    h, n = 1e-3, 30
    sc = held(n * h).updated(numerics={"record_dt": h})
    res = run_helper(tmp, task="bench", fmu=str(path), n=n, h=h,
                     inputs={"com": COM, "fr": FR, "psr": PSR}, outputs=["xj", "p12"],
                     **fmu_parameters())
    ref = simulate(model, sc)
    got = np.array(res["rows"])
    for k, sig in enumerate(("XJ", "P12")):
        want = ref[sig][1:]
        assert np.max(np.abs(got[:, k] - want)) <= 1e-9 * np.max(np.abs(want)), sig
    assert ref.XJ[-1] > 0.0
    return f"{n} FMPy steps = simulate"


def cell_valve_fmu(model: str, tmp: Path) -> str:
    """The valve FMU, validated by FMPy, evaluated at a few points through FMPy. A P12 output
    equals the model's steady law; flow outputs at load pressure P12 with P1 + P2 = PS + PR are a
    load flow (Q2 = −Q1) that the model's steady law maps back to that P12. In a component's
    row its parameters are set through FMI and the law is the valve of that scenario; with the
    coil on, the FMU with the EHSV inside (current input) settles at the hot coil's static gain."""
    from servovalve.bench.run import run_valve
    from servovalve.valves.valve import Valve

    sc = default_scenario()
    if sc.coil.on:
        return _valve_fmu_coil(model, tmp, sc)
    path, ins, outs = _export_validated(tmp, model, "valve")
    m = get_model(model)
    v = run_valve(m, sc) if OVERLAY else Valve()
    prm = fmu_parameters(names=_export_validated.names)  # the lines are not the valve's
    xs = [-2e-4, -5e-5, 0.0, 5e-5, 2e-4]
    if "p12" in outs:
        qj = [1e-5, -2e-5, 0.0, 2e-5, -1e-5]
        pts = [{"xs": x, "qj": q, "psr": PSR} for x, q in zip(xs, qj, strict=True)]
        rows = run_helper(tmp, task="valve", fmu=str(path), points=pts, outputs=["p12"],
                          **prm)["rows"]
        for pt, (p12,) in zip(pts, rows, strict=True):
            ref = float(m.steady_p12(pt["xs"], pt["qj"], PSR, v)[0])
            assert p12 == pytest.approx(ref, rel=1e-12, abs=1e-6), pt
        return "P12 = steady law"
    assert {"q1", "q2"} <= set(outs), outs
    pr = 2e5 if "pr" in ins else 0.0
    mid = 0.5 * (PSR + pr + pr)  # (PS + PR)/2 with PS = PSR + PR
    dp = [3e6, -2e6, 0.0, 0.0, -3e6]
    pts = []
    for x, d in zip(xs, dp, strict=True):
        pt = {"xs": x, "psr": PSR, "p1": mid + 0.5 * d, "p2": mid - 0.5 * d}
        if "pr" in ins:
            pt["pr"] = pr
        pts.append({k: val for k, val in pt.items() if k in ins})
    rows = run_helper(tmp, task="valve", fmu=str(path), points=pts, outputs=["q1", "q2"],
                      **prm)["rows"]
    for pt, d, (q1, q2) in zip(pts, dp, rows, strict=True):
        assert _finite(q1, q2)
        assert q2 == pytest.approx(-q1, rel=1e-9, abs=1e-15), pt
        if pt["xs"] == 0.0 and d == 0.0:
            assert abs(q1) <= 1e-15
            continue
        p12, flag = m.steady_p12(pt["xs"], q1, PSR, v)
        assert int(flag) == 0 and float(p12) == pytest.approx(d, rel=1e-6, abs=1e-6 * PSR)
        if d == 0.0:  # no load: a spool opened towards port 1 sends flow into port 1
            assert math.copysign(1.0, q1) == math.copysign(1.0, pt["xs"])
    return "load flow ↔ steady law"


def _valve_fmu_coil(model: str, tmp: Path, sc) -> str:
    """The current-driven valve FMU with the coil switched on through FMI: the spool lags the
    FMU without the coil (the current loop's first-order lag), and settles where the EHSV's
    static gain puts the hot coil's current, (R20 + Ka)/(R + Ka) of the command (bench.coil)."""
    path, ins, outs = _export_validated(tmp, model, "valve", "current")
    assert "current" in ins and "xs" in outs
    e, c = sc.ehsv, sc.coil
    cur, h, n = 0.5 * e.imax, 1e-3, 60
    args = dict(fmu=str(path), current=cur, psr=PSR, h=h, n=n)
    on = run_helper(tmp, task="valve_current", **args, **fmu_parameters())["xs"]
    off = run_helper(tmp, task="valve_current", **args)["xs"]
    g = (c.r20 + c.ka) / (c.resistance + c.ka)  # the loop's static gain at coil.temperature
    xs_static = e.xs_max * (e.tm_gain * g * cur / e.imax + e.xs_bias / e.xs_max)
    assert g < 1.0 and on[-1] == pytest.approx(xs_static, rel=1e-6), (on[-1], xs_static)
    assert off[-1] == pytest.approx(xs_static / g, rel=1e-6)
    # one communication step in: the coil's lag, 1/(2π·bandwidth) = 0.16 ms, is still felt
    assert 0.0 < on[0] < off[0], (on[0], off[0])
    return f"EHSV inside, coil on through FMI: static gain {g:.4f}, lags the coil-less FMU"


def _native_outputs(model: str, sc) -> tuple[int, dict]:
    n = int(round(sc.numerics.t_end / sc.numerics.dt))
    ref = simulate(model, sc, record_dt=sc.numerics.dt)
    assert ref.status["status"] == "ok", ref.status
    return n, {sig: np.asarray(ref[sig])[1:] for sig in ("XJ", "P12")}


def cell_export_c(model: str, tmp: Path) -> str:
    """``servovalve export --target c``: the bench step compiled from the kernel's own IR,
    linked into a C program, gives simulate()'s XJ and P12 bit for bit at every step of a held
    run; the valve component (``--component valve``) gives the Python valve FMU's outputs bit
    for bit on seeded spool and current rows, and so it does with its scenario parameters
    (its law's and the EHSV's, ``test_native.valve_tune``) set in its scenario struct and
    derived in C."""
    from test_native import _valve_agree, _valve_agree_tuned, valve_tune

    from servovalve.native import NO_COMPILER, find_c_compiler
    from servovalve.native.export import bench_inputs, prepare, run_harness

    if find_c_compiler() is None:
        pytest.skip(NO_COMPILER)
    sc = held(0.03)
    n, ref = _native_outputs(model, sc)
    out, _ = run_harness(prepare(model, sc), tmp / "c", *bench_inputs(sc, n))
    assert np.all(out["status"] == 0)
    for sig, col in (("XJ", "xj"), ("P12", "p12")):
        assert np.array_equal(ref[sig], out[col]), sig
    hooks = get_model(model).strategy.hooks
    if not all(hasattr(hooks, h) for h in ("valve_law", "valve_law_args", "valve_law_values")):
        # a formulation without the compiled valve law: the valve component refuses it by name
        from servovalve.native.export import prepare as native_prepare

        with pytest.raises(ParameterError, match=rf"model {get_model(model).name}\b.*valve law"):
            native_prepare(model, component="valve", compile_step=False)
        return f"{n} C steps = simulate, bit for bit; the valve component refused by name"
    nv = _valve_agree(model, default_scenario(), tmp / "valve", seed=7)
    sc0, drive, refused = default_scenario(), "current", ""
    if sc0.coil.on:
        # the native valve component has no coil lag: with the current as input it refuses the
        # scenario by name, so the tuned check drives the spool
        from servovalve.native.export import prepare as native_prepare

        with pytest.raises(ParameterError, match=r"coil\.on"):
            native_prepare(model, sc0, component="valve", valve_input="current",
                           compile_step=False)
        drive, refused = "spool", "; the current drive refused by name (coil on)"
    tune = valve_tune(model, sc0, drive)
    nt = _valve_agree_tuned(model, sc0, drive, tune, tmp / "valve_tuned", seed=8)
    return (f"{n} C steps = simulate, {nv} valve rows = the valve FMU, bit for bit, also {nt} "
            f"with {', '.join(tune)} tuned{refused}")


def cell_export_fmu(model: str, tmp: Path) -> str:
    """``servovalve export --target fmu``: FMPy, in an environment without servovalve, validates
    the native FMU and steps it (communication step = dt): XJ and P12 equal simulate()'s bit for
    bit, and so they do with scenario parameters set at instantiation (jack.mass,
    controller.ga: the FMU derives its packed values); a non-finite input is discarded with the
    reason logged."""
    from test_native import _run_fmu

    from servovalve.native import NO_COMPILER, find_c_compiler
    from servovalve.native.export import export_native_fmu

    if find_c_compiler() is None:
        pytest.skip(NO_COMPILER)
    sc = held(0.03)
    n, ref = _native_outputs(model, sc)
    fmu = export_native_fmu(tmp / "native.fmu", model, sc)
    res, y = _run_fmu(fmu, tmp, sc, 1, ["xj", "p12"])
    assert res["problems"] == [], res["problems"]
    for k, sig in enumerate(("XJ", "P12")):
        assert np.array_equal(ref[sig], y[:, k]), sig
    assert "discard" in res["nan_input"].lower() and "is not finite" in res["log"]
    from servovalve.native.derive import tunable

    if not tunable(get_model(model), sc):  # a formulation without the plain-float guard_law
        assert "jack.mass" not in res["causality"]
        return (f"{n} FMPy steps = simulate, bit for bit; no scenario parameter tunable (no "
                "guard_law)")
    tuned = {"jack.mass": 12.0, "controller.ga": 2.0}
    sc2 = sc.updated(jack={"mass": 12.0}, controller={"ga": 2.0})
    t = tunable(get_model(model), sc)
    oil = {n: x for n, x in (("oil.air", 0.01), ("oil.temperature", 290.0)) if n in t}
    if oil:  # a named fluid: its ρ, μ, β derived at instantiation
        tuned.update(oil)
        sc2 = sc2.updated(oil={n.removeprefix("oil."): x for n, x in oil.items()})
    _n, ref2 = _native_outputs(model, sc2)
    _res, y2 = _run_fmu(fmu, tmp, sc2, 1, ["xj", "p12"], params=tuned)
    for k, sig in enumerate(("XJ", "P12")):
        assert np.array_equal(ref2[sig], y2[:, k]), sig
    return (f"{n} FMPy steps = simulate, bit for bit, also with "
            f"{', '.join(tuned)} tuned")


# ---- lines between valve and jack -----------------------------------------------------------

#: 2 m lines on both ports (servovalve.formulations.line); the default dt of 1e-5 s resolves them
LINES = {"line": {"l1": 2.0, "l2": 2.0}}


def cell_line(model: str, tmp: Path) -> str:
    """The bench with 2 m lines holding a command against a load: status ok, at rest the jack's
    force balance on the chambers' pressures (A1·PJ1 − A2·PJ2 = FR + friction) and both ends of
    each line equal; lanes (the batch engine of studies) give the single run's records to the
    bit, and so does the sample-by-sample model (progpy, the FMU's runtime); linearize carries
    the lines' states: the operating point without lines, a stable loop, the held load on the
    chambers (A1·δPJ1 − A2·δPJ2 = δFR); the rig measures the valve alone (the lines are the
    installation's), so its flow gain is the one without lines."""
    from servovalve.batch import simulate_batch
    from servovalve.linear import linearize
    from servovalve.model import EHAModel
    from servovalve.rig import run_rig

    sc = held(0.3, **LINES)
    r = simulate(model, sc)
    assert r.status.ok, r.status
    assert _finite(*(r[s] for s in SIGS + ("PJ1", "PJ2")))
    j = sc.jack
    v = float(r.DXJ[-1])
    dry = j.a1 * float(r.PJ1[-1]) - j.a2 * float(r.PJ2[-1]) - FR - j.cj * v
    if v == 0.0:
        assert abs(dry) <= j.fsj, dry
    else:
        assert abs(dry - math.copysign(j.fdj, v)) <= 1e-2 * j.fdj, (dry, v)
    assert abs(float(r.P1[-1] - r.PJ1[-1])) < 1e-4 * PSR
    assert abs(float(r.XJ[-1]) - COM) < 0.05 * COM
    # lanes = single
    runs = [(model, held(0.05, jack={"mass": mass}, **LINES)) for mass in (9.0, 11.0)]
    b = simulate_batch(runs, record=SIGS, record_dt=2e-4, threads=1)
    assert b.ok.all()
    for i, (m, s2) in enumerate(runs):
        ri = simulate(m, s2, record_dt=2e-4)
        for s in ("t",) + SIGS:
            assert np.array_equal(ri[s], b.records[i][s]), (i, s)
    # stepped sample by sample = simulate
    sh = held(0.005, **LINES).updated(numerics={"record_dt": 1e-4})
    em = EHAModel(model, sh)
    u = {"com": COM, "fr": FR, "psr": PSR}
    x = em.initialize(u)
    xs = []
    for _ in range(50):
        x = em.next_state(x, u, 1e-4)
        xs.append(em.output(x)["xj"])
    assert xs == list(simulate(model, sh).XJ[1:])
    lm = linearize(model, sc, fr=FR, psr=PSR)
    assert lm.point == linearize(model, held(0.3), fr=FR, psr=PSR).point
    assert np.all(lm.poles("closed_loop").real < 0)

    def dc(out, inp):
        return lm.response("closed_loop", out, inp, [1e-6])[0].real

    assert abs(dc("xj", "com") - 1.0) < 1e-5
    assert abs(j.a1 * dc("pj1", "fr") - j.a2 * dc("pj2", "fr") - 1.0) < 1e-5
    rig_l = run_rig(model, tests=["no_load"], scenario=sc)
    rig_0 = run_rig(model, tests=["no_load"], scenario=held(0.3))
    assert rig_l.value("flow_gain") == rig_0.value("flow_gain")
    return (f"force balance on PJ; lanes, stepped model = bench; linearized; rig "
            f"without lines; ΔXJ(t_end) {abs(r.XJ[-1] - COM) * 1e3:.2g} mm")


def cell_line_fmu(model: str, tmp: Path) -> str:
    """The bench FMU built from a scenario with 2 m lines, and the paper's bench FMU with the
    lines set through FMI (line.l1, line.l2 before initialization), stepped by FMPy: XJ and P12
    equal simulate()'s (to 1e-9 of their range); the native C export gives them bit for bit."""
    pytest.importorskip("pythonfmu")
    pytest.importorskip("fmpy")
    from servovalve.fmi import export_fmu
    from servovalve.native import NO_COMPILER, find_c_compiler
    from servovalve.native.export import bench_inputs, prepare, run_harness

    h, n = 1e-3, 20
    sc = held(n * h, **LINES).updated(numerics={"record_dt": h})
    path = export_fmu(tmp / "line_bench.fmu", model, sc, component="bench")
    res = run_helper(tmp, task="bench", fmu=str(path), n=n, h=h,
                     inputs={"com": COM, "fr": FR, "psr": PSR}, outputs=["xj", "p12"])
    ref = simulate(model, sc)
    got = np.array(res["rows"])
    for k, sig in enumerate(("XJ", "P12")):
        want = ref[sig][1:]
        assert np.max(np.abs(got[:, k] - want)) <= 1e-9 * np.max(np.abs(want)), sig
    plain = export_fmu(tmp / "plain_bench.fmu", model, component="bench")
    tuned = run_helper(tmp, task="bench", fmu=str(plain), n=n, h=h,
                       inputs={"com": COM, "fr": FR, "psr": PSR}, outputs=["xj", "p12"],
                       **fmu_parameters(LINES))
    assert tuned["rows"] == res["rows"]  # the same bench, whichever way the lines came in
    if find_c_compiler() is None:
        return f"{n} FMPy steps = simulate (no C compiler: {NO_COMPILER})"
    sn = held(0.01, **LINES)
    nn, refn = _native_outputs(model, sn)
    out, _ = run_harness(prepare(model, sn), tmp / "c", *bench_inputs(sn, nn))
    assert np.all(out["status"] == 0)
    for sig, col in (("XJ", "xj"), ("P12", "p12")):
        assert np.array_equal(refn[sig], out[col]), sig
    return f"{n} FMPy steps = simulate; {nn} C steps = simulate, bit for bit"


# ---- the matrix -----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Cell:
    """One feature of the matrix: its check and whether it is expensive for a model."""

    run: Callable[[str, Path], str]
    slow: Callable[[str], bool]
    #: the formulation's refusal this feature raises (default: the feature's own name)
    refusal: str | None = None


def _always(model: str) -> bool:
    return True


def _never(model: str) -> bool:
    return False


def _solved_from_geometry(model: str) -> bool:
    # a valve evaluated from its geometry (no simplified gains) solves a static equation per
    # rig sample: its rig is an expensive cell
    return not get_model(model).strategy.needs_gains


CELLS: dict[str, Cell] = {
    "simulate": Cell(cell_simulate, _never),
    "characteristic": Cell(cell_characteristic, _never),
    "compare": Cell(cell_compare, _never),
    "rig": Cell(cell_rig, _solved_from_geometry),
    "linearize": Cell(cell_linearize, _never),
    # the key is the library's feature name ("fit" names the gains' fit to the HF map there)
    "identify": Cell(cell_identify, _always),
    "study": Cell(cell_study, _never),
    "diagnose": Cell(cell_diagnose, _always),
    "progpy": Cell(cell_progpy, _never),
    "lanes": Cell(cell_lanes, _never),
    "step_check": Cell(cell_step_check, _never),
    # compiles the fast variants of the single-run and lane loops (tests/test_fast_math.py
    # keeps C5q's in the quick run)
    "fast_math": Cell(cell_fast_math, _always),
    "bench_fmu": Cell(cell_bench_fmu, _always),
    "valve_fmu": Cell(cell_valve_fmu, _always),
    "export_c": Cell(cell_export_c, _always),
    "export_fmu": Cell(cell_export_fmu, _always),
    "line": Cell(cell_line, lambda m: expected_refusal(m, "line") is None),
    "line_fmu": Cell(cell_line_fmu, _always, "line"),
}


def check_cell(model: str, feature: str, tmp: Path) -> str:
    """Run one cell: ``"pass: <note>"``, or ``"refuses: <reason>"`` when the model's formulation
    declares that it refuses the feature (and the feature then raised exactly that)."""
    why = expected_refusal(model, CELLS[feature].refusal or feature)
    if why:
        with pytest.raises(ParameterError) as e:
            CELLS[feature].run(model, tmp)
        msg = str(e.value)
        assert get_model(model).name in msg and why in msg, msg
        return f"refuses: {why}"
    return f"pass: {CELLS[feature].run(model, tmp)}"


def matrix_params(models=None):
    """pytest params (model, feature) of the matrix, the expensive cells marked ``slow``."""
    out = []
    for model in models or model_names():
        for feature, cell in CELLS.items():
            marks = [pytest.mark.slow] if cell.slow(model) else []
            out.append(pytest.param(model, feature, marks=marks, id=f"{model}-{feature}"))
    return out


@pytest.mark.parametrize(("model", "feature"), matrix_params())
def test_cell(model, feature, tmp_path, record_property):
    outcome = check_cell(model, feature, tmp_path)
    record_property("outcome", outcome)


def test_the_matrix_covers_every_registered_model_and_feature():
    ids = {(p.values[0], p.values[1]) for p in matrix_params()}
    assert ids == {(m, f) for m in model_names() for f in CELLS}
    # with the native exports (C, FMU), diagnose, the lines (bench, FMU), the step check and
    # the fast math
    assert len(CELLS) == 18


def test_the_documented_matrix_has_every_feature_and_model():
    # docs/development.md prints the matrix of the release (benchmarks/conformance.py --toy):
    # a feature or a model added without it there leaves the docs behind the code
    text = (Path(__file__).resolve().parents[1] / "docs" / "development.md").read_text()
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| model | simulate |"))
    end = next(i for i in range(start, len(lines)) if not lines[i].startswith("|"))
    header, _rule, *body = (line.strip("|").split("|") for line in lines[start:end])
    assert [c.strip() for c in header[1:]] == list(CELLS)
    assert [r[0].strip() for r in body] == [*model_names(), "C5x09"]
    assert all(len(r) == len(header) for r in body)


#: The features a component's row runs: those that build their scenario from
#: :func:`default_scenario` (the Python FMUs' cells set the component's parameters through FMI,
#: :func:`fmu_parameters`). The others take no scenario (the characteristic evaluates a bare
#: valve; the lines' cells lay their own lines on), or are not in the rows yet: diagnose's fault
#: set writes fluid.beta, over-determined with a named fluid (oil), and moves the lines' wave
#: speed past the step the cell chose.
COMPONENT_FEATURES = ("simulate", "compare", "rig", "linearize", "identify", "study", "progpy",
                      "lanes", "bench_fmu", "valve_fmu", "export_c", "export_fmu")
#: a component's cells that the quick suite runs (the rest are marked slow): the oil changes only
#: packed values, so its runs use the plain matrix's kernels; the coil's runs compile the general
#: kernel of every formulation, which only C5q's quick tests (test_coil.py) already need
QUICK_COMPONENT_FEATURES: dict[str, tuple[str, ...]] = {"oil": ("simulate", "linearize"),
                                                        "coil": ("linearize",),
                                                        "line": ("linearize",)}


def check_component_cell(component: str, model: str, feature: str, tmp: Path) -> str:
    """One cell with a component switched on: the overlay is laid on every scenario the cell
    builds, and the cell must have built one."""
    calls = []

    def spy():
        calls.append(1)
        return paper_scenario().updated(COMPONENTS[component])

    global default_scenario
    plain = default_scenario
    OVERLAY.append(COMPONENTS[component])
    default_scenario = spy
    try:
        why = COMPONENT_REFUSALS.get(component, {}).get(feature)
        need = COMPONENT_NEEDS.get(component)
        if need and feature not in need[1] and expected_refusal(model, need[0]):
            why = expected_refusal(model, need[0])
        if why and not expected_refusal(model, feature):
            with pytest.raises(ParameterError) as e:
                CELLS[feature].run(model, tmp)
            assert get_model(model).name in str(e.value) and why in str(e.value), str(e.value)
            out = f"refuses: {why}"
        else:
            out = check_cell(model, feature, tmp)
    finally:
        default_scenario = plain
        OVERLAY.pop()
    assert calls, f"{feature} built no scenario from default_scenario(): {component} not run"
    return out


def component_params(models=None):
    """pytest params (component, model, feature) of the components' rows."""
    out = []
    for comp in COMPONENTS:
        for model in models or model_names():
            for feature in COMPONENT_FEATURES:
                slow = (feature not in QUICK_COMPONENT_FEATURES.get(comp, ())
                        or CELLS[feature].slow(model))
                out.append(pytest.param(comp, model, feature,
                                        marks=[pytest.mark.slow] if slow else [],
                                        id=f"{comp}-{model}-{feature}"))
    return out


@pytest.mark.parametrize(("component", "model", "feature"), component_params())
def test_component_cell(component, model, feature, tmp_path, record_property):
    record_property("outcome", check_component_cell(component, model, feature, tmp_path))
