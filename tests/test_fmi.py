"""FMI export: FMUs that a real importer (FMPy) validates, simulates and drives.

Everything that loads an FMU's binary runs in a subprocess (the helper script below): FMPy
unloads the pythonfmu wrapper library when it frees an instance, and the hosting interpreter can
then crash in a later garbage collection or at exit. The helper prints one JSON line and leaves
with ``os._exit``, so such a crash can never fail a test for the wrong reason — and a real
failure still shows, as a missing or wrong JSON result. Exporting and reading the
modelDescription.xml need no binary and run in the test process.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest

pytest.importorskip("pythonfmu")
pytest.importorskip("fmpy")

from servovalve.bench import default_scenario  # noqa: E402
from servovalve.fmi import export_fmu  # noqa: E402
from servovalve.params import ParameterError, parameter_rows  # noqa: E402

HELPER = textwrap.dedent(r'''
    import json, math, os, sys
    import numpy as np

    def open_fmu(path):
        from ctypes import c_char_p, c_int, c_void_p
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy.fmi2 import defaultCallbacks
        d = extract(path)
        md = read_model_description(d)
        msgs = []
        def log(comp, inst, status, cat, msg):
            msgs.append(msg.decode())
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(log)
        cb.allocateMemory = defaultCallbacks.allocateMemory
        cb.freeMemory = defaultCallbacks.freeMemory
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=d,
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="t")
        fmu.instantiate(callbacks=cb, loggingOn=True)
        fmu._keep = (cb, log)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        return fmu, vr, msgs

    def shifted_table(sc, h):
        # the bench takes the inputs of the step t_n -> t_n+1 at t_n+1; an FMU holds the inputs
        # set at t_n over [t_n, t_n+1]: the row at t_n carries u(t_n+1)
        ts = sorted(set(np.concatenate([sc.com.t, sc.fr.t, sc.psr.t, [sc.numerics.t_end]])))
        rows = []
        for tb in ts:
            if tb == 0.0:
                rows.append((0.0, sc.com(0.0), sc.fr(0.0), sc.psr(0.0)))
                continue
            left = [float(p.v[np.searchsorted(p.t, tb, side="left") - 1]
                          + p.slopes()[np.searchsorted(p.t, tb, side="left") - 1]
                          * (tb - p.t[np.searchsorted(p.t, tb, side="left") - 1]))
                    for p in (sc.com, sc.fr, sc.psr)]
            right = [sc.com(tb), sc.fr(tb), sc.psr(tb)]
            rows.append((tb - h, *left))
            if right != left:
                rows.append((tb - h, *right))
        return np.array(rows, dtype=[("time", float), ("com", float), ("fr", float),
                                     ("psr", float)])

    def bench_match(a):
        from fmpy import simulate_fmu
        from servovalve.bench import default_scenario, simulate
        sc = default_scenario().updated(numerics={"t_end": a["t_end"], "record_dt": 1e-5})
        h = sc.numerics.dt
        ref = simulate(a["model"], sc)          # before any FMU is loaded
        sig = shifted_table(sc, h)
        r = simulate_fmu(a["fmu"], stop_time=sc.numerics.t_end, step_size=h, output_interval=h,
                         input=sig, output=["xj", "p12", "xs"])
        n = len(ref.XJ)
        out = {"n_fmu": len(r), "n_ref": n}
        for k, ref_sig in (("xj", ref.XJ), ("p12", ref.P12), ("xs", ref.XS)):
            d = np.abs(r[k][:n] - ref_sig)
            out[k] = {"max_diff": float(d.max()), "scale": float(np.abs(ref_sig).max())}
        out["t_match"] = bool(np.allclose(r["time"][:n], ref.t, rtol=0, atol=1e-12))
        return out

    def comm_steps(a):
        # the bench FMU at communication steps of k dt vs EHAModel at the same held inputs
        from servovalve.model import EHAModel
        fmu, vr, msgs = open_fmu(a["fmu"])
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([vr["psr"]], [20e6])
        fmu.exitInitializationMode()
        m = EHAModel(a["model"])
        x = m.initialize({"com": 0.0, "fr": 0.0, "psr": 20e6})
        t, worst = 0.0, 0.0
        for k, h in enumerate(a["steps"]):
            u = {"com": 0.01 * math.sin(40.0 * t), "fr": 500.0, "psr": 20e6}
            fmu.setReal([vr["com"], vr["fr"], vr["psr"]], [u["com"], u["fr"], u["psr"]])
            fmu.doStep(t, h)
            x = m.next_state(x, u, dt=h)
            t += h
            got = fmu.getReal([vr["xj"], vr["p12"]])
            worst = max(worst, abs(got[0] - x["xj"]) / 0.05, abs(got[1] - x["p12"]) / 20e6)
        res = {"worst": worst, "t": t, "xj": x["xj"]}
        try:
            fmu.doStep(t, a["bad_step"])
            res["bad"] = "accepted"
        except Exception as exc:
            res["bad"] = str(exc)
        res["log"] = msgs
        return res

    def tune(a):
        # a tunable parameter set before initialization, and one out of its range
        from servovalve.bench import default_scenario
        from servovalve.model import EHAModel
        fmu, vr, msgs = open_fmu(a["fmu"])
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([vr["jack.mass"]], [a["mass"]])
        try:
            fmu.setReal([vr["jack.mass"]], [-1.0])
            bad = "accepted"
        except Exception as exc:
            bad = str(exc)
        mass_read = fmu.getReal([vr["jack.mass"]])[0]
        fmu.setReal([vr["psr"]], [20e6])
        fmu.exitInitializationMode()
        try:  # a refused value fails the next step (fmi2Discard: pythonfmu's only non-fatal
            fmu.doStep(0.0, 1e-3)  # error status), until a valid value replaces it
            step_after_refusal = "accepted"
        except Exception as exc:
            step_after_refusal = str(exc)
        fmu.setReal([vr["jack.mass"]], [a["mass"]])
        m = EHAModel(a["model"], default_scenario().updated(jack={"mass": a["mass"]}))
        x = m.initialize({"com": 0.0, "fr": 0.0, "psr": 20e6})
        u = {"com": 0.02, "fr": 0.0, "psr": 20e6}
        fmu.setReal([vr["com"]], [0.02])
        t = 0.0
        for _ in range(20):
            fmu.doStep(t, 1e-3)
            x = m.next_state(x, u, dt=1e-3)
            t += 1e-3
        return {"xj_fmu": fmu.getReal([vr["xj"]])[0], "xj_ref": x["xj"], "bad": bad,
                "mass_read": mass_read, "step_after_refusal": step_after_refusal, "log": msgs}

    def components(a):
        # the components' parameters through FMI: bad values refused with the reason logged
        fmu, vr, msgs = open_fmu(a["fmu"])
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        out = {}
        for name, value in a["bad"]:
            n0 = len(msgs)
            fmu.setReal([vr[name]], [value])
            out[name] = {"read": fmu.getReal([vr[name]])[0], "log": msgs[n0:]}
            fmu.setReal([vr[name]], [fmu.getReal([vr[name]])[0]])  # the value kept: accepted
        for name, value in a["good"].items():
            fmu.setReal([vr[name]], [value])
        fmu.setBoolean([vr["coil.on"]], [True])
        fmu.setReal([vr["psr"]], [20e6])
        fmu.exitInitializationMode()
        t = 0.0
        for _ in range(5):
            fmu.doStep(t, 1e-3)
            t += 1e-3
        res = {"bad": out, "xj": fmu.getReal([vr["xj"]])[0]}
        # the lines switched on after initialization: refused, the step fails with the reason
        n0 = len(msgs)
        fmu.setReal([vr["line.l1"], vr["line.l2"]], [2.0, 2.0])
        try:
            fmu.doStep(t, 1e-3)
            res["late_line"] = "accepted"
        except Exception as exc:
            res["late_line"] = str(exc)
        res["late_line_log"] = msgs[n0:]
        return res

    def valve_points(a):
        # set inputs, read outputs (direct feedthrough), at every sample point
        fmu, vr, msgs = open_fmu(a["fmu"])
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        for name, value in a.get("params", {}).items():
            fmu.setReal([vr[name]], [value])
        fmu.exitInitializationMode()
        rows = []
        for pt in a["points"]:
            names = sorted(pt)
            fmu.setReal([vr[n] for n in names], [pt[n] for n in names])
            rows.append(fmu.getReal([vr[n] for n in a["outputs"]]))
        try:  # a steady law has no state: any communication step will do
            fmu.doStep(0.0, 1.234e-4)
            free_step = "ok"
        except Exception as exc:
            free_step = str(exc)
        return {"rows": rows, "free_step": free_step, "log": msgs}

    def valve_current(a):
        # EHSV inside: the spool after k communication steps at a held current
        fmu, vr, msgs = open_fmu(a["fmu"])
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        for name, value in a.get("params", {}).items():
            fmu.setReal([vr[name]], [value])
        fmu.setReal([vr["current"]], [0.0])
        fmu.exitInitializationMode()
        fmu.setReal([vr["current"]], [a["current"]])
        t, xs = 0.0, []
        for _ in range(a["n"]):
            fmu.doStep(t, a["h"])
            t += a["h"]
            xs.append(fmu.getReal([vr["xs"]])[0])
        return {"xs": xs}

    def cosim(a):
        # a C5q valve FMU (current in, EHSV inside) in a loop with a hand-written controller,
        # chamber capacity and jack, against the bench
        from servovalve.bench import default_scenario, simulate
        sc = default_scenario().updated(a["over"])
        ref = simulate("C5q", sc)
        fmu, vr, msgs = open_fmu(a["fmu"])
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([vr["current"], vr["p1"], vr["p2"], vr["psr"]],
                    [0.0, 0.0, 0.0, sc.psr(0.0)])
        fmu.exitInitializationMode()
        j, fl, dt = sc.jack, sc.fluid, sc.numerics.dt
        aj, ga, imax = 0.5 * (j.a1 + j.a2), sc.controller.ga, sc.ehsv.imax
        xj = v = 0.0
        p12 = 0.0  # at rest with xS = 0: the zero-flow pressure
        dp = 1e6
        out = [xj]
        for n in range(sc.n_steps):
            t1 = (n + 1) * dt
            com, fr, psr = sc.com(t1), sc.fr(t1), sc.psr(t1)
            cur = ga * (com - xj)
            fmu.setReal([vr["current"], vr["psr"], vr["p1"], vr["p2"]], [cur, psr, 0.0, 0.0])
            fmu.doStep(n * dt, dt)
            q0 = fmu.getReal([vr["q1"]])[0]                 # valve flow at P12 = 0
            fmu.setReal([vr["p1"]], [dp])
            kc = (q0 - fmu.getReal([vr["q1"]])[0]) / dp     # -dQ/dP12 (the law is affine)
            # backward Euler on C_h dP12/dt = q0 - kc P12 - AJ v and m dv/dt = AJ P12 - fr - cj v
            v1, v2 = j.v0 + j.a1 * xj, j.v0 - j.a2 * xj
            ch = v1 * v2 / (fl.beta * (v1 + v2))
            m_dt = j.mass / dt
            a11, a12, b1 = ch / dt + kc, aj, ch / dt * p12 + q0
            a21, a22, b2 = -aj, m_dt + j.cj, m_dt * v - fr
            det = a11 * a22 - a12 * a21
            p12n = (b1 * a22 - a12 * b2) / det
            vn = (a11 * b2 - a21 * b1) / det
            xj += 0.5 * dt * (v + vn)
            v, p12 = vn, p12n
            out.append(xj)
        out = np.array(out)
        return {"max_diff": float(np.abs(out - ref.XJ).max()),
                "scale": float(np.abs(ref.XJ).max()), "log": msgs}

    def bad_inputs(a):
        # each bad input value: the step is refused with a logged reason, the outputs of a
        # direct-feedthrough law are never a finite-looking result, and once the value is
        # restored the FMU steps as before
        fmu, vr, msgs = open_fmu(a["fmu"])
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        good = a["good"]
        names = sorted(good)
        init = good | a.get("init", {})
        fmu.setReal([vr[n] for n in names], [init[n] for n in names])
        fmu.exitInitializationMode()
        fmu.setReal([vr[n] for n in names], [good[n] for n in names])
        outs = [vr[n] for n in a["outputs"]]
        t, h = 0.0, a["h"]
        fmu.doStep(t, h)
        t += h
        before = fmu.getReal(outs)
        cases = []
        for name, value in a["cases"]:
            n0 = len(msgs)
            fmu.setReal([vr[name]], [value])
            read = fmu.getReal(outs) if a["feedthrough"] else None
            try:
                fmu.doStep(t, h)
                status = "ok"
                t += h
            except Exception as exc:
                status = str(exc)
            fmu.setReal([vr[name]], [good[name]])
            cases.append({"name": name, "value": repr(value), "status": status,
                          "read": None if read is None else [repr(x) for x in read],
                          "log": msgs[n0:]})
        fmu.doStep(t, h)
        return {"cases": cases, "before": before, "after": fmu.getReal(outs)}

    a = json.loads(sys.argv[1])
    try:
        res = globals()[a["task"]](a)
    except Exception as exc:
        import traceback
        res = {"error": f"{type(exc).__name__}: {exc}", "trace": traceback.format_exc()}
    sys.stdout.write("RESULT " + json.dumps(res) + "\n")
    sys.stdout.flush()
    os._exit(0)
''')


C_HOST = r'''
/* Minimal non-Python FMI 2.0 co-simulation host: load, step the bench FMU, print xj. */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
typedef void* C;
typedef void (*Logger)(void*, const char*, int, const char*, const char*, ...);
typedef struct { Logger logger; void* (*alloc)(size_t, size_t); void (*freem)(void*);
                 void* stepFinished; void* env; } Callbacks;
static void logger(void* e, const char* inst, int status, const char* cat, const char* msg, ...) {
    va_list ap;
    va_start(ap, msg);
    printf("[log %d] ", status);
    vprintf(msg, ap);
    printf("\n");
    va_end(ap);
}
int main(int argc, char** argv) {
    /* argv: so path, resource uri, guid, vr_com, vr_xj, n_steps, h */
    void* lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { printf("dlopen failed: %s\n", dlerror()); return 2; }
    C (*inst)(const char*, int, const char*, const char*, const Callbacks*, int, int) =
        dlsym(lib, "fmi2Instantiate");
    int (*setup)(C, int, double, double, int, double) = dlsym(lib, "fmi2SetupExperiment");
    int (*enter)(C) = dlsym(lib, "fmi2EnterInitializationMode");
    int (*exitm)(C) = dlsym(lib, "fmi2ExitInitializationMode");
    int (*step)(C, double, double, int) = dlsym(lib, "fmi2DoStep");
    int (*setr)(C, const unsigned*, size_t, const double*) = dlsym(lib, "fmi2SetReal");
    int (*getr)(C, const unsigned*, size_t, double*) = dlsym(lib, "fmi2GetReal");
    void (*freei)(C) = dlsym(lib, "fmi2FreeInstance");
    Callbacks cb = { logger, calloc, free, NULL, NULL };
    C c = inst("host", 1, argv[3], argv[2], &cb, 0, 1);
    if (!c) { printf("instantiate failed\n"); return 3; }
    unsigned vcom = atoi(argv[4]), vxj = atoi(argv[5]);
    int n = atoi(argv[6]); double h = atof(argv[7]);
    setup(c, 0, 0.0, 0.0, 0, 0.0); enter(c); exitm(c);
    double com = 0.02, xj = 0.0; setr(c, &vcom, 1, &com);
    for (int k = 0; k < n; k++) {
        int s = step(c, k * h, h, 1);
        if (s) { printf("step status %d\n", s); return 4; }
    }
    getr(c, &vxj, 1, &xj);
    printf("xj %.17g\n", xj);
    fflush(stdout);
    freei(c);
    printf("freed\n");
    fflush(stdout);
    return 0;
}
'''


def run_helper(tmp_path: Path, **args) -> dict:
    """Run one helper task in a fresh interpreter and return its JSON result."""
    script = tmp_path / "fmu_helper.py"
    script.write_text(HELPER)
    env = dict(os.environ)
    proc = subprocess.run([sys.executable, str(script), json.dumps(args)], capture_output=True,
                          text=True, timeout=900, env=env)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert lines, f"helper gave no result (exit {proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    res = json.loads(lines[-1][len("RESULT "):])
    assert "error" not in res, res.get("trace", res)
    return res


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("fmus")
    spec = {"c5q_bench": ("C5q", "bench", "spool"), "hf_bench": ("HF", "bench", "spool"),
            "c5_bench": ("C5", "bench", "spool"),
            "hf_valve": ("HF", "valve", "spool"), "c5q_valve": ("C5q", "valve", "spool"),
            "linear_valve": ("linear", "valve", "spool"), "c5_valve": ("C5", "valve", "spool"),
            "c5q_valve_current": ("C5q", "valve", "current"),
            "sq_valve": ("SQ", "valve", "spool"), "sq_bench": ("SQ", "bench", "spool")}
    return {k: export_fmu(d / f"{k}.fmu", m, component=c, valve_input=vi)
            for k, (m, c, vi) in spec.items()}


def _md(path: Path) -> ElementTree.Element:
    with zipfile.ZipFile(path) as z:
        return ElementTree.fromstring(z.read("modelDescription.xml"))


def _variables(root) -> dict[str, ElementTree.Element]:
    return {sv.get("name"): sv for sv in root.find("ModelVariables")}


# ---- modelDescription.xml ------------------------------------------------------------------


def test_fmpy_validates_every_fmu(fmus):
    from fmpy.validation import validate_fmu

    for name, path in fmus.items():
        assert validate_fmu(str(path)) == [], name


def test_bench_interface_units_and_variability(fmus):
    expect = {"com": ("input", "m"), "fr": ("input", "N"), "psr": ("input", "Pa"),
              "xj": ("output", "m"), "dxj": ("output", "m/s"), "p12": ("output", "Pa"),
              "xs": ("output", "m")}
    for key in ("c5q_bench", "hf_bench", "c5_bench"):
        sv = _variables(_md(fmus[key]))
        for name, (caus, unit) in expect.items():
            assert sv[name].get("causality") == caus, (key, name)
            assert sv[name].get("variability") == "continuous", (key, name)
            assert sv[name].find("Real").get("unit") == unit, (key, name)
            if caus == "output":
                assert sv[name].get("initial") == "calculated"
                assert sv[name].find("Real").get("start") is None
        # port pressures exist only where the model has them
        assert ("p1" in sv and "p2" in sv) == (key == "hf_bench"), key
        # the importer's default: the scenario's run, a communication step of 100 solver steps
        de = _md(fmus[key]).find("DefaultExperiment").attrib
        assert float(de["stopTime"]) == 1.0 and float(de["stepSize"]) == 100 * 1e-5


def test_unit_definitions_give_si_base_units(fmus):
    root = _md(fmus["hf_bench"])
    units = {u.get("name"): {k: int(v) for k, v in u.find("BaseUnit").attrib.items()
                             if k != "factor"}
             for u in root.find("UnitDefinitions")}
    factors = {u.get("name"): float(u.find("BaseUnit").get("factor", "1"))
               for u in root.find("UnitDefinitions")}
    if "%" in units:  # the EHSV's hysteresis and threshold widths: 1 % = 0.01
        assert units["%"] == {} and factors["%"] == 0.01
    # independent: the SI definitions of the derived units
    assert units["Pa"] == {"kg": 1, "m": -1, "s": -2}
    assert units["N"] == {"kg": 1, "m": 1, "s": -2}
    assert units["m3/(s.Pa)"] == {"kg": -1, "m": 4, "s": 1}
    assert units["N.s/m"] == {"kg": 1, "s": -1}
    assert units["rad/s"] == {"rad": 1, "s": -1}
    assert units["1"] == {}
    used = {r.get("unit") for r in root.iter("Real")}
    assert used <= set(units)
    # the schema's order: UnitDefinitions before ModelVariables
    tags = [c.tag for c in root]
    assert tags.index("UnitDefinitions") < tags.index("ModelVariables")


def test_every_scenario_parameter_is_a_tunable_parameter_with_its_table_entry(fmus):
    sc = default_scenario()
    for key, has_gains in (("c5q_bench", True), ("hf_bench", False)):
        sv = _variables(_md(fmus[key]))
        params = {n: v for n, v in sv.items() if v.get("causality") == "parameter"}
        rows = {r["name"]: r for r in parameter_rows(
            (sc.fluid, sc.supply, sc.hf, sc.valve().gains, sc.ehsv, sc.controller, sc.jack,
             sc.numerics, sc.oil, sc.coil, sc.line))}
        # the components (oil, coil, lines) too; the importer's run length, communication
        # points and oil.temperature take the place of t_end, record_dt and oil.dt_update
        want = {n for n in rows if n not in ("numerics.t_end", "numerics.record_dt",
                                             "oil.dt_update")
                and (has_gains or not n.startswith("gains."))}
        assert {"oil.fluid", "oil.temperature", "coil.on", "coil.r20", "line.l1"} <= want
        assert set(params) == want, key
        for name, v in params.items():
            row = rows[name]
            assert v.get("variability") == "tunable" and v.get("initial") == "exact"
            assert row["description"] in v.get("description")
            if row["bounds"] == "true/false":
                assert v.find("Boolean").get("start") == str(row["value"]).lower()
                continue
            r = v.find("Real")
            assert float(r.get("start")) == row["value"], name  # exact, not rounded
            lo, hi = row["bounds"].strip("[]()").split(",")
            assert float(r.get("min")) == float(lo) and float(r.get("max")) == float(hi), name
            assert row["bounds"] in v.get("description")
            assert r.get("unit") == row["unit"].replace("^", "").replace(" ", ".") or (
                row["unit"] == "-" and r.get("unit") == "1")


def test_valve_interfaces(fmus):
    def names(key, caus):
        return {n for n, v in _variables(_md(fmus[key])).items() if v.get("causality") == caus}

    assert names("hf_valve", "input") == {"xs", "p1", "p2", "psr", "pr"}
    assert names("hf_valve", "output") == {"q1", "q2"}
    assert names("c5q_valve", "input") == {"xs", "p1", "p2", "psr"}
    assert names("c5q_valve", "output") == {"q1", "q2"}
    assert names("linear_valve", "input") == {"xs", "qj", "psr"}
    assert names("linear_valve", "output") == {"p12"}
    # SQ has port pressures like HF: the same connectors (its formulation's hooks)
    assert names("sq_valve", "input") == {"xs", "p1", "p2", "psr", "pr"}
    assert names("sq_valve", "output") == {"q1", "q2"}
    assert {"p1", "p2"} <= names("sq_bench", "output")
    assert names("c5q_valve_current", "input") == {"current", "p1", "p2", "psr"}
    assert names("c5q_valve_current", "output") == {"xs", "q1", "q2"}
    # outputs of a steady law depend directly on the inputs; the spool (a state) on none
    root = _md(fmus["c5q_valve_current"])
    order = [sv.get("name") for sv in root.find("ModelVariables")]
    deps = {order[int(u.get("index")) - 1]: u.get("dependencies")
            for u in root.find("ModelStructure/Outputs")}
    assert deps["xs"] == ""
    assert {order[int(i) - 1] for i in deps["q1"].split()} == {"p1", "p2", "psr"}
    # the bench's outputs are states: no direct feedthrough
    root = _md(fmus["c5q_bench"])
    assert all(u.get("dependencies") == "" for u in root.find("ModelStructure/Outputs"))


# ---- bad inputs ----------------------------------------------------------------------------


def _bad_cases(fmu_path, component, model, valve_input="spool", extra=()):
    """(name, value) pairs: NaN, inf and a value beyond the physical range of every input."""
    from servovalve.bench.run import run_valve
    from servovalve.fmi._vars import input_limits
    from servovalve.valves import get_model

    sc = default_scenario()
    m = get_model(model)
    good = {n: float(v.get("start")) for n, v in ((n, sv.find("Real"))
            for n, sv in _variables(_md(fmu_path)).items()
            if sv.get("causality") == "input")}
    lim = input_limits(component, m, sc, run_valve(m, sc), good, valve_input)
    assert set(lim) == set(good)
    cases = []
    for name, (lo, hi, _why) in lim.items():
        beyond = hi + max(abs(hi), 1.0) if math.isfinite(hi) else lo - max(abs(lo), 1.0)
        cases += [(name, math.nan), (name, math.inf), (name, -math.inf), (name, beyond)]
    return good, lim, cases + list(extra)


def _check_refusals(res, lim, units, ref=None):
    for c in res["cases"]:
        name, value = c["name"], float(c["value"])
        assert "discard" in c["status"], c
        lo, hi, why = lim[name]
        text = "not finite" if not math.isfinite(value) else "out of range"
        want = f"input {name} = {value!r} {units[name]} is {text}"
        assert any(want in m for m in c["log"]), (want, c)
        if math.isfinite(value):
            assert any(f"[{lo:.6g}, {hi:.6g}] {units[name]}: {why}" in m for m in c["log"]), c
        if c["read"] is not None:  # direct feedthrough: the outputs read are NaN, never a value
            assert all(math.isnan(float(x)) for x in c["read"]), c
    # the valid inputs restored, the FMU steps as before: as a steady law at the same inputs,
    # or (a state inside) as the same FMU run without the refused steps
    assert res["after"] == (res["before"] if ref is None else ref["after"])
    assert all(math.isfinite(x) for x in res["after"])


def _units(component, model, valve_input="spool"):
    """The inputs' units as the FMU's messages write them (the parameter tables' syntax)."""
    from servovalve.fmi import io_layout
    from servovalve.valves import get_model

    return {v.name: v.unit for v in io_layout(component, get_model(model), valve_input)[0]}


def test_bench_fmu_refuses_non_finite_and_out_of_range_inputs(fmus, tmp_path):
    good, lim, cases = _bad_cases(fmus["c5q_bench"], "bench", "C5q",
                                  extra=[("com", 1e6), ("psr", 1e12)])
    assert lim["com"][1] == pytest.approx(10 * default_scenario().jack.xj_max)
    good.update({"com": 0.01, "fr": 500.0})  # the jack moves: the state matters
    args = dict(task="bad_inputs", fmu=str(fmus["c5q_bench"]), good=good,
                outputs=["xj", "p12", "xs"], h=1e-3, feedthrough=False)
    res = run_helper(tmp_path, cases=cases, **args)
    ref = run_helper(tmp_path, cases=[], **args)
    assert ref["after"] != ref["before"]
    _check_refusals(res, lim, _units("bench", "C5q"), ref)


@pytest.mark.parametrize("key,model", [("c5_valve", "C5"), ("c5q_valve", "C5q"),
                                       ("sq_valve", "SQ"), ("hf_valve", "HF")])
def test_valve_fmu_refuses_non_finite_and_out_of_range_inputs(fmus, tmp_path, key, model):
    extra = [("xs", 1e-2), ("psr", 1e12)]
    if model == "C5":  # the user's measured case: qj = 1e3 m^3/s gave -3.6e14 Pa with OK
        extra.append(("qj", 1e3))
    else:  # below the cavitation floor: no oil holds a gauge pressure under it
        extra.append(("p1", -2e5))
    good, lim, cases = _bad_cases(fmus[key], "valve", model, extra=extra)
    good.update({"xs": 2e-4, "psr": 20e6})
    outs = sorted(n for n, sv in _variables(_md(fmus[key])).items()
                  if sv.get("causality") == "output")
    res = run_helper(tmp_path, task="bad_inputs", fmu=str(fmus[key]), good=good, cases=cases,
                     outputs=outs, h=1e-3, feedthrough=True)
    _check_refusals(res, lim, _units("valve", model))
    assert all(math.isfinite(x) and x != 0.0 for x in res["before"])  # an open valve flows


def test_valve_fmu_with_the_ehsv_inside_refuses_bad_currents(fmus, tmp_path):
    good, lim, cases = _bad_cases(fmus["c5q_valve_current"], "valve", "C5q", "current")
    args = dict(task="bad_inputs", fmu=str(fmus["c5q_valve_current"]),
                good=good | {"current": 0.3 * default_scenario().ehsv.imax},
                init={"current": 0.0}, outputs=["xs", "q1"], h=1e-3, feedthrough=False)
    res = run_helper(tmp_path, cases=[c for c in cases if c[0] == "current"], **args)
    ref = run_helper(tmp_path, cases=[], **args)
    assert ref["after"] != ref["before"]  # the spool is moving
    _check_refusals(res, lim, _units("valve", "C5q", "current"), ref)


def test_input_ranges_are_declared_where_no_tunable_parameter_moves_them(fmus):
    sc = default_scenario()
    p_oil = 0.5 * sc.fluid.beta

    def rng(key):
        return {n: (sv.find("Real").get("min"), sv.find("Real").get("max"))
                for n, sv in _variables(_md(fmus[key])).items() if sv.get("causality") == "input"}

    v = rng("sq_valve")
    stop = sc.ehsv.xs_stop
    assert v["xs"] == (repr(-stop), repr(stop))
    assert v["psr"] == ("0.0", repr(p_oil))
    assert v["p1"] == v["p2"] == ("-101325.0", repr(p_oil))
    assert v["pr"] == ("-100000.0", "100000000.0")
    # the flow bound moves with the tunable gains: checked at every step, not declared
    assert rng("c5_valve")["qj"] == (None, None)
    # the command's bound moves with the tunable jack.xj_max; the current's with ehsv.imax
    b = rng("c5q_bench")
    assert b["com"] == (None, None) and b["fr"] == ("-100000000.0", "100000000.0")
    assert rng("c5q_valve_current")["current"] == (None, None)


def test_fmu_file_has_the_permissions_of_every_other_output(tmp_path):
    old = os.umask(0o022)
    try:
        path = export_fmu(tmp_path / "c5.fmu", "C5", component="valve")
    finally:
        os.umask(old)
    assert (path.stat().st_mode & 0o777) == 0o644
    assert [p.name for p in tmp_path.iterdir()] == ["c5.fmu"]  # no temporary left


def test_export_errors_are_parameter_errors(tmp_path):
    with pytest.raises(ParameterError, match="unknown valve model"):
        export_fmu(tmp_path / "x.fmu", "C4")
    with pytest.raises(ParameterError, match="must end in .fmu"):
        export_fmu(tmp_path / "x.zip", "C5q")
    with pytest.raises(ParameterError, match="component"):
        export_fmu(tmp_path / "x.fmu", "C5q", component="jack")
    with pytest.raises(ParameterError, match="valve_input"):
        export_fmu(tmp_path / "x.fmu", "C5q", component="valve", valve_input="torque")
    assert not list(tmp_path.iterdir())  # nothing half-written


def test_cli_writes_an_fmu_and_reports_errors(tmp_path):
    from click.testing import CliRunner

    from servovalve.cli import main

    out = tmp_path / "hf.fmu"
    r = CliRunner().invoke(main, ["fmu", "--model", "hf", "--component", "valve",
                                  "--set", "hf.w=5 mm", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "wrote" in r.output and out.is_file()
    sv = _variables(_md(out))
    assert float(sv["hf.w"].find("Real").get("start")) == 5e-3
    r = CliRunner().invoke(main, ["fmu", "--model", "C4", "--out", str(tmp_path / "y.fmu")])
    assert r.exit_code == 1 and "unknown valve model" in r.output
    assert "Traceback" not in r.output
    r = CliRunner().invoke(main, ["fmu", "--valve-input", "current",
                                  "--out", str(tmp_path / "y.fmu")])
    assert r.exit_code == 2 and "--valve-input" in r.output
    assert not (tmp_path / "y.fmu").exists()


# ---- simulated by FMPy (subprocess) --------------------------------------------------------


def test_fmpy_bench_matches_simulate_on_the_paper_scenario(fmus, tmp_path):
    """The paper's inputs as an FMPy input table, at the solver step: XJ as simulate's to 1e-9.

    Input timing: the bench's step t_n -> t_n+1 uses the inputs at t_n+1 (implicit step); an FMU
    holds over [t_n, t_n+1] the inputs set at t_n. The table therefore carries at t_n the value
    at t_n+1 (each step of the paper's profiles one solver step earlier); without that shift
    every input step would act one sample late.
    """
    res = run_helper(tmp_path, task="bench_match", fmu=str(fmus["c5q_bench"]), model="C5q",
                     t_end=1.0)
    assert res["n_fmu"] >= res["n_ref"] == 100_001
    assert res["t_match"]
    for k in ("xj", "p12", "xs"):
        assert res[k]["max_diff"] <= 1e-9 * res[k]["scale"], (k, res[k])
    assert res["xj"]["scale"] > 0.03  # it followed the 0.04 m command


def test_fmu_communication_steps_are_whole_multiples_of_dt(fmus, tmp_path):
    dt = 1e-5
    steps = [dt, 100 * dt, 1e-3, 37 * dt, 3e-4]
    res = run_helper(tmp_path, task="comm_steps", fmu=str(fmus["hf_bench"]), model="HF",
                     steps=steps, bad_step=1.5e-5)
    assert res["worst"] <= 1e-12, res
    assert res["xj"] != 0.0
    assert res["bad"] != "accepted"
    assert any("not a whole multiple of the solver step numerics.dt = 1e-05 s" in m
               for m in res["log"]), res["log"]


def test_fmu_parameters_are_tunable_and_checked(fmus, tmp_path):
    res = run_helper(tmp_path, task="tune", fmu=str(fmus["c5q_bench"]), model="C5q", mass=40.0)
    assert res["bad"] == "accepted"  # pythonfmu setters have no error status: logged instead
    assert res["mass_read"] == 40.0  # the refused value was not taken
    assert "discard" in res["step_after_refusal"]
    m10 = res["xj_ref"]
    assert res["xj_fmu"] == pytest.approx(m10, rel=1e-12, abs=0.0)
    assert any("jack.mass = -1.0 kg is out of range (0, 1e+06] kg" in m and "refused" in m
               for m in res["log"]), res["log"]
    # the mass mattered: the default 10 kg moves differently
    ref10 = run_helper(tmp_path, task="tune", fmu=str(fmus["c5q_bench"]), model="C5q",
                       mass=10.0)["xj_ref"]
    assert abs(ref10 - m10) > 1e-6 * abs(m10)


def test_component_parameters_are_checked_and_the_lines_fixed_after_initialization(
        fmus, tmp_path):
    # each bad value of a component's parameter: refused at once, logged with its name, value,
    # unit and range, and the FMU keeps its value; valid values then run
    bad = [("coil.r20", -1.0), ("oil.temperature", 100.0), ("line.bore", 1.0),
           ("oil.fluid", 7.0)]
    good = {"oil.fluid": 1.0, "oil.temperature": 273.15, "coil.temperature": 353.15}
    res = run_helper(tmp_path, task="components", fmu=str(fmus["hf_bench"]), bad=bad,
                     good=good)
    want = {"coil.r20": "coil.r20 = -1.0 Ohm is out of range (0, 100000] Ohm",
            "oil.temperature": "oil.temperature = 100.0 K is out of range [200, 500] K",
            "line.bore": "line.bore = 1.0 m is out of range [0.0001, 0.2] m",
            "oil.fluid": "oil.fluid = 7.0 - is out of range [0, 3] -"}
    sc = default_scenario()
    for name, text in want.items():
        got = res["bad"][name]
        assert any(text in m and "refused" in m for m in got["log"]), (name, got["log"])
        sec, key = name.split(".")
        assert got["read"] == getattr(getattr(sc, sec), key), name  # the value kept
    assert math.isfinite(res["xj"])
    assert "discard" in res["late_line"]
    assert any("line.l1 = 2.0 m, line.l2 = 2.0 m (range [0, 100] m) switches the lines" in m
               and "before exitInitializationMode" in m for m in res["late_line_log"]), res


def test_valve_fmus_reproduce_the_steady_laws(fmus, tmp_path):
    import numpy as np

    from servovalve.bench.run import run_valve
    from servovalve.valves import get_model
    from servovalve.valves.c5q import c5q_flow
    from servovalve.valves.hf import hf_args, port_flows

    sc = default_scenario()
    rng = np.random.default_rng(7)
    xs = rng.uniform(-5.5e-4, 5.5e-4, 12)
    p1 = rng.uniform(0.0, 20e6, 12)
    p2 = rng.uniform(0.0, 20e6, 12)
    psr = rng.uniform(1e6, 25e6, 12)
    qj = rng.uniform(-3e-4, 3e-4, 12)
    pr = rng.uniform(0.0, 5e5, 12)

    # HF: the four edges plus the cross-port leakage; mass is conserved
    pts = [{"xs": xs[i], "p1": p1[i], "p2": p2[i], "psr": psr[i], "pr": pr[i]}
           for i in range(12)]
    res = run_helper(tmp_path, task="valve_points", fmu=str(fmus["hf_valve"]), points=pts,
                     outputs=["q1", "q2"])
    assert res["free_step"] == "ok", res
    rows = res["rows"]
    v = run_valve(get_model("HF"), sc)
    args = hf_args(v.geometry, v.fluid)
    for pt, (q1, q2) in zip(pts, rows, strict=True):
        qs1, q1r, qs2, q2r = port_flows(pt["xs"], pt["p1"], pt["p2"], pt["psr"] + pt["pr"],
                                        pt["pr"], args)
        ql = v.geometry.clk * (pt["p1"] - pt["p2"])
        assert q1 == pytest.approx(qs1 - q1r - ql, rel=1e-12, abs=1e-18)
        assert q2 == pytest.approx(qs2 - q2r + ql, rel=1e-12, abs=1e-18)
        # continuity of the valve: what the supply gives minus what returns goes to the jack
        assert q1 + q2 == pytest.approx(qs1 + qs2 - q1r - q2r, rel=1e-9,
                                        abs=1e-12 * (abs(qs1) + abs(qs2)))

    # C5q: QJ = Kq xS - Kc P12 into chamber 1, out of chamber 2
    pts = [{"xs": xs[i], "p1": p1[i], "p2": p2[i], "psr": psr[i]} for i in range(12)]
    rows = run_helper(tmp_path, task="valve_points", fmu=str(fmus["c5q_valve"]), points=pts,
                      outputs=["q1", "q2"])["rows"]
    g = sc.valve().gains
    for pt, (q1, q2) in zip(pts, rows, strict=True):
        ref = c5q_flow(pt["xs"], pt["p1"] - pt["p2"], pt["psr"], *g.kernel_args())
        assert q1 == pytest.approx(ref, rel=1e-12) and q2 == -q1
        # closed form (paper §4): P* = max(PSR, Pvap), K = max(|xS|, xSS) + CLk GPQ xSS
        gpq_xss = g.gp / g.gq * g.xss
        k = max(abs(pt["xs"]), g.xss) + g.clk * gpq_xss
        closed = (max(pt["psr"], g.pvap) * pt["xs"] - k * (pt["p1"] - pt["p2"])) / gpq_xss
        assert q1 == pytest.approx(closed, rel=1e-9)

    # pressure models: the steady P12(xS, QJ, PSR); linear has the closed form GP xS - GPQ QJ
    pts = [{"xs": xs[i], "qj": qj[i], "psr": psr[i]} for i in range(12)]
    for key, name in (("linear_valve", "linear"), ("c5_valve", "C5")):
        rows = run_helper(tmp_path, task="valve_points", fmu=str(fmus[key]), points=pts,
                          outputs=["p12"])["rows"]
        m = get_model(name)
        for pt, (p12,) in zip(pts, rows, strict=True):
            ref = float(m.steady_p12(pt["xs"], pt["qj"], pt["psr"], sc.valve())[0])
            assert p12 == pytest.approx(ref, rel=1e-12, abs=1e-6)
            if name == "linear":
                assert p12 == pytest.approx(g.gp * pt["xs"] - g.gp / g.gq * pt["qj"],
                                            rel=1e-9, abs=1e-3)


def test_sq_valve_fmu_is_valid_and_reproduces_its_orifice_law(tmp_path):
    """The SQ valve FMU (a CLI export, as a user writes it): FMPy accepts it, and simulated it
    gives the SQ orifices plus the cross-port leak, whose sign a non-zero CLk tests."""
    import numpy as np
    from fmpy.validation import validate_fmu

    from servovalve.bench.run import run_valve
    from servovalve.formulations import sq
    from servovalve.valves import get_model

    sc = default_scenario().updated(hf={"clk": 3e-12})
    fmu = export_fmu(tmp_path / "sq.fmu", "SQ", sc, component="valve")
    assert validate_fmu(str(fmu)) == []
    v = run_valve(get_model("SQ"), sc)
    assert v.gains.clk == pytest.approx(3e-12)
    a, clk = sq.edge_args(v)
    rng = np.random.default_rng(11)
    pts = [{"xs": float(rng.uniform(-5e-4, 5e-4)), "p1": float(rng.uniform(0.0, 20e6)),
            "p2": float(rng.uniform(0.0, 20e6)), "psr": float(rng.uniform(1e6, 25e6)),
            "pr": float(rng.uniform(0.0, 5e5))} for _ in range(10)]
    res = run_helper(tmp_path, task="valve_points", fmu=str(fmu), points=pts,
                     outputs=["q1", "q2"])
    assert res["free_step"] == "ok", res
    for pt, (q1, q2) in zip(pts, res["rows"], strict=True):
        qs1, q1r, qs2, q2r = sq.edge_flows(pt["xs"], pt["p1"], pt["p2"], pt["psr"] + pt["pr"],
                                           pt["pr"], a)
        ql = clk * (pt["p1"] - pt["p2"])  # 1 -> 2 inside the valve
        assert abs(ql) > 1e-9 * (abs(qs1) + abs(q1r))  # the leak is seen
        assert q1 == pytest.approx(qs1 - q1r - ql, rel=1e-12, abs=1e-18)
        assert q2 == pytest.approx(qs2 - q2r + ql, rel=1e-12, abs=1e-18)


def test_cli_sq_valve_fmu_has_outputs(tmp_path):
    """``servovalve fmu --model SQ --component valve`` writes an FMU FMPy accepts, with outputs."""
    from click.testing import CliRunner
    from fmpy.validation import validate_fmu

    from servovalve.cli import main

    out = tmp_path / "x.fmu"
    r = CliRunner().invoke(main, ["fmu", "--model", "SQ", "--component", "valve", "--out",
                                  str(out)])
    assert r.exit_code == 0, r.output
    assert validate_fmu(str(out)) == []
    outs = {n for n, v in _variables(_md(out)).items() if v.get("causality") == "output"}
    assert outs == {"q1", "q2"}


def test_valve_fmu_with_the_ehsv_inside_settles_at_the_static_gain(fmus, tmp_path):
    sc = default_scenario()
    e = sc.ehsv
    i = 0.4 * e.imax
    res = run_helper(tmp_path, task="valve_current", fmu=str(fmus["c5q_valve_current"]),
                     current=i, h=1e-3, n=60)
    xs = res["xs"]
    # static gain xS = xSmax (tm_gain i/imax + bias/xSmax); the slowest pole is w_sp-ish
    assert xs[-1] == pytest.approx(e.xs_max * (e.tm_gain * i / e.imax) + e.xs_bias, rel=1e-6)
    assert 0.0 < xs[0] < xs[-1]
    # above the rated current the current saturates: the spool ends at xSmax
    res = run_helper(tmp_path, task="valve_current", fmu=str(fmus["c5q_valve_current"]),
                     current=5 * e.imax, h=1e-3, n=60)
    assert res["xs"][-1] == pytest.approx(min(e.xs_max, e.xs_stop), rel=1e-6)



def test_valve_fmu_spool_rests_on_each_end_stop(fmus, tmp_path):
    """With a torque-motor gain of 1.5 set in the FMU, a current beyond rated (saturated at
    ±imax) commands xS = ±1.5 xSmax, beyond the stops at ±xs_stop: the FMU's spool ends on the
    stop of the current's sign, exactly, and never passes either."""
    e = default_scenario().ehsv
    assert e.xs_stop < 1.5 * e.xs_max
    for sign in (1.0, -1.0):
        xs = run_helper(tmp_path, task="valve_current", fmu=str(fmus["c5q_valve_current"]),
                        params={"ehsv.tm_gain": 1.5}, current=sign * 5 * e.imax, h=1e-3,
                        n=60)["xs"]
        assert xs[-1] == sign * e.xs_stop
        assert max(abs(x) for x in xs) <= e.xs_stop


def test_valve_fmus_cross_port_leak_takes_clk_p12_from_port_1_to_port_2(fmus, tmp_path):
    """A cross-port leakage CLk inside the valve carries CLk·(P1 − P2) from port 1 to port 2:
    at the same inputs the FMU's port-1 flow drops by exactly that and its port-2 flow rises by
    it (HF: hf.clk; C5q: gains.clk, whose K gains CLk·GPQ·xSS, i.e. QJ loses CLk·P12), with
    P1 above P2 at some points and below at others so that the sign matters."""
    import numpy as np

    rng = np.random.default_rng(11)
    n = 10
    xs = rng.uniform(-5e-4, 5e-4, n)
    p1 = rng.uniform(0.0, 20e6, n)
    p2 = rng.uniform(0.0, 20e6, n)
    assert (p1 > p2).any() and (p1 < p2).any()
    psr = rng.uniform(5e6, 25e6, n)
    for key, param, clk, extra in (("hf_valve", "hf.clk", 2e-11, {"pr": 2e5}),
                                   ("c5q_valve", "gains.clk", 3e-12, {})):
        pts = [{"xs": xs[i], "p1": p1[i], "p2": p2[i], "psr": psr[i], **extra}
               for i in range(n)]
        tight = run_helper(tmp_path, task="valve_points", fmu=str(fmus[key]), points=pts,
                           outputs=["q1", "q2"])["rows"]
        leaky = run_helper(tmp_path, task="valve_points", fmu=str(fmus[key]), points=pts,
                           outputs=["q1", "q2"], params={param: clk})["rows"]
        for pt, (q1, q2), (q1l, q2l) in zip(pts, tight, leaky, strict=True):
            ql = clk * (pt["p1"] - pt["p2"])  # the leak from port 1 to port 2 [m^3/s]
            scale = abs(q1) + abs(q2) + abs(ql)
            assert q1l - q1 == pytest.approx(-ql, rel=1e-9, abs=1e-12 * scale), key
            assert q2l - q2 == pytest.approx(ql, rel=1e-9, abs=1e-12 * scale), key


def test_valve_fmu_in_a_hand_written_actuator_loop_reproduces_the_bench(fmus, tmp_path):
    """C5q valve FMU (current in, EHSV inside) + a hand-written controller, chamber capacity
    and jack (backward Euler, as the bench), one FMPy doStep per solver step.

    Without dry friction (a set-valued force the hand-written jack does not model) the loop is
    the bench's discretisation written independently: XJ agrees to 1e-9 of its range (the two
    differ only by rounding and by the valve's flow-pressure coefficient read back from the FMU
    by a finite difference, exact for the affine law up to rounding).
    """
    over = {"jack": {"fsj": 0.0, "fdj": 0.0}, "numerics": {"t_end": 0.3, "record_dt": 1e-5}}
    res = run_helper(tmp_path, task="cosim", fmu=str(fmus["c5q_valve_current"]), over=over)
    assert res["scale"] > 0.03
    assert res["max_diff"] <= 1e-9 * res["scale"], res


def test_no_fmu_step_reenters_python_per_solver_step():
    """An FMU step costs the same Python calls whatever its number of solver steps: the
    compiled kernel advances them all in one call."""
    from servovalve.fmi import _config
    from servovalve.fmi import _runtime as rt

    def python_calls(component, valve_input, n):
        r = rt.make_runtime(_config("C5q", None, component, valve_input, None))
        r.initialize(0.0)
        r.step(0.0, 1e-5)  # compiled (or loaded) outside the count
        count = [0]

        def prof(frame, event, arg):
            if event == "call":
                count[0] += 1

        sys.setprofile(prof)
        try:
            r.step(1e-5, n * 1e-5)
        finally:
            sys.setprofile(None)
        return count[0]

    for comp, vi in (("bench", "spool"), ("valve", "current")):
        c1, c1000 = python_calls(comp, vi, 1), python_calls(comp, vi, 1000)
        assert c1000 == c1, (comp, c1, c1000)

    r = rt.make_runtime(_config("C5q", None, "bench", "spool", None))
    r.initialize(0.0)
    with pytest.raises(ParameterError, match="not a whole multiple of the solver step"):
        r.step(0.0, 2.5e-5)
    with pytest.raises(ParameterError, match="communication points must follow"):
        r.step(1e-3, 1e-5)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux host")
def test_bench_fmu_runs_in_a_non_python_host(fmus, tmp_path):
    """A minimal C host (dlopen + the FMI 2.0 calls): the documented target requirements.

    Without libpython preloaded the wrapper cannot be loaded; with it and PYTHONPATH reaching
    servovalve, the FMU steps exactly as EHAModel does. (The host may abort at exit, when the
    wrapper finalizes an interpreter that imported numpy: a pythonfmu limitation, documented;
    only the printed result is asserted.)
    """
    import shutil
    import sysconfig

    from servovalve.model import EHAModel

    cc = shutil.which("cc") or shutil.which("gcc")
    libdir, ldlib = sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("LDLIBRARY")
    libpy = Path(libdir or "") / (ldlib or "")
    if cc is None or not libpy.name.endswith(".so") or not libpy.is_file():
        pytest.skip("needs a C compiler and a shared libpython")
    (tmp_path / "host.c").write_text(C_HOST)
    subprocess.run([cc, "-O1", "-o", str(tmp_path / "host"), str(tmp_path / "host.c"), "-ldl"],
                   check=True, capture_output=True)
    d = tmp_path / "fmu"
    with zipfile.ZipFile(fmus["c5q_bench"]) as z:
        z.extractall(d)
    root = ElementTree.parse(d / "modelDescription.xml").getroot()
    vr = {sv.get("name"): sv.get("valueReference") for sv in root.find("ModelVariables")}
    so = d / "binaries" / "linux64" / f"{root.get('modelName')}.so"
    cmd = [str(tmp_path / "host"), str(so), (d / "resources").as_uri(), root.get("guid"),
           vr["com"], vr["xj"], "100", "1e-3"]
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONPATH")}
    bare = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert "undefined symbol" in bare.stdout, bare.stdout + bare.stderr
    env.update(LD_PRELOAD=str(libpy),
               PYTHONPATH=os.pathsep.join(p for p in sys.path if p and os.path.isdir(p)))
    run = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    got = [ln for ln in run.stdout.splitlines() if ln.startswith("xj ")]
    assert got, run.stdout + run.stderr
    m = EHAModel("C5q")
    x = m.initialize()
    for _ in range(100):
        x = m.next_state(x, {"com": 0.02, "fr": 0.0, "psr": 20e6}, dt=1e-3)
    assert float(got[0].split()[1]) == x["xj"] and x["xj"] > 0.01
