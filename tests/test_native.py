"""Native export (``servovalve export``): the C99 API and the native FMU against ``simulate``.

The step in the export is the numba kernel's own compiled code (``servovalve.native.codegen``),
so agreement is asserted bit for bit: the same IR, compiled by the same LLVM, with IEEE
operations in the same order (no fast-math, no FMA contraction) on the same inputs. The heavy
tests (a C compiler, FMPy in a virtual environment of its own without servovalve) are slow; the
quick ones check the C text and the refusals.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from servovalve.bench import Profile, default_scenario, simulate
from servovalve.cli import main
from servovalve.native import NO_COMPILER, find_c_compiler
from servovalve.native.export import bench_inputs, prepare, run_harness, write_c
from servovalve.params import ParameterError
from servovalve.valves.registry import model_names

CC = find_c_compiler()
needs_cc = pytest.mark.skipif(CC is None, reason=NO_COMPILER)
MODELS = model_names()
N_RANDOM = 20


def _agree(model, sc, tmp, scheme="default"):
    """Run ``sc`` through ``simulate`` (every step recorded) and the C export; assert XJ and P12
    are bit-identical at every step and the statuses agree. Returns the C outputs."""
    ex = prepare(model, sc, scheme=scheme)
    n = int(round(sc.numerics.t_end / sc.numerics.dt))
    com, fr, psr = bench_inputs(sc, n)
    out, _ = run_harness(ex, tmp, com, fr, psr)
    r = simulate(model, sc, record_dt=sc.numerics.dt, scheme=scheme)
    assert r.status["status"] == "ok", r.status
    assert np.all(out["status"] == 0)
    for sig, col in (("XJ", "xj"), ("P12", "p12"), ("XS", "xs"), ("DXJ", "dxj")):
        ref = np.asarray(r[sig])[1:]
        assert ref.shape == out[col].shape
        assert np.array_equal(ref, out[col]), (model, sig, np.max(np.abs(ref - out[col])))
    return out


def random_scenario(seed: int, t_end: float = 0.08):
    """A seeded random scenario: command steps within a third of the stroke, load and supply
    steps, jack mass, friction, controller gain and the EHSV's plays drawn in the range the
    scenario tables accept."""
    rng = np.random.default_rng(seed)
    sc = default_scenario()
    fdj = float(rng.uniform(0.0, 300.0))
    xmax = sc.jack.xj_max
    ts = np.sort(rng.uniform(0.002, t_end, 3))
    com = Profile.steps(0.0, [[float(t), float(rng.uniform(-xmax / 3, xmax / 3))] for t in ts],
                        "profiles.com", "m")
    fr = Profile.steps(float(rng.uniform(-2000, 2000)),
                       [[float(rng.uniform(0.01, t_end)), float(rng.uniform(-4000, 4000))]],
                       "profiles.fr", "N")
    t0 = float(rng.uniform(0.01, t_end / 2))
    psr = Profile.steps(float(rng.uniform(12e6, 21e6)),
                        [[t0, float(rng.uniform(4e6, 21e6))], [t0 + 0.01, 20e6]],
                        "profiles.psr", "Pa")
    return sc.updated(
        jack={"mass": float(rng.uniform(5.0, 30.0)), "fdj": fdj,
              "fsj": fdj + float(rng.uniform(0.0, 300.0))},
        controller={"ga": float(sc.controller.ga * rng.uniform(0.5, 1.5))},
        ehsv={"hysteresis": float(rng.uniform(0.0, 0.03)),
              "threshold": float(rng.uniform(0.0, 0.01))},
        numerics={"t_end": t_end}, profiles={"com": com, "fr": fr, "psr": psr})


# ---- quick: the C text, the refusals ---------------------------------------------------------


@needs_cc
@pytest.mark.parametrize("model", MODELS)
def test_the_c_api_compiles_with_c99_wall_werror(model, tmp_path):
    """The header and the wrapper of every model compile as C99 with every warning an error
    (the step's object code is checked by the slow tests)."""
    ex = prepare(model, compile_step=False)
    write_c(ex, tmp_path, triples=())
    i = ex.ident
    h = (tmp_path / f"{i}.h").read_text()
    for field in ("double dt; /* [s]", "double xj; /* [m]", f"int {i}_step(", "SV_DIVERGED",
                  f"void {i}_init(", f"{i.upper()}_MAXIT"):
        assert field in h
    for f in (f"{i}.c", f"{i}_example.c"):
        r = subprocess.run([*CC, "-std=c99", "-Wall", "-Werror", "-pedantic", "-c",
                            str(tmp_path / f), "-o", str(tmp_path / (f + ".o"))],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    assert "malloc" not in (tmp_path / f"{i}.c").read_text()


@needs_cc
@pytest.mark.parametrize("model", MODELS)
def test_the_valve_components_c_api_compiles_with_c99_wall_werror(model, tmp_path):
    """The valve component's header and wrapper: the formulation's own connectors as struct
    fields, C99 with every warning an error."""
    from servovalve.native.valve import write_valve_c
    from servovalve.valves.registry import get_model

    ex = prepare(model, component="valve", compile_step=False)
    write_valve_c(ex, tmp_path, triples=())
    i = ex.ident
    h = (tmp_path / f"{i}.h").read_text()
    hooks = get_model(model).strategy.hooks
    for spec in (*hooks.VALVE_FMU_INPUTS, *hooks.VALVE_FMU_OUTPUTS):
        name = spec if isinstance(spec, str) else spec[0]
        assert f"double {name}; /* [" in h, name
    for field in (f"int {i}_eval_spool(", f"int {i}_step_current(", f"{i.upper()}_IMAX"):
        assert field in h
    for f in (f"{i}.c", f"{i}_example.c"):
        r = subprocess.run([*CC, "-std=c99", "-Wall", "-Werror", "-pedantic", "-c",
                            str(tmp_path / f), "-o", str(tmp_path / (f + ".o"))],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    assert "malloc" not in (tmp_path / f"{i}.c").read_text()


def test_the_valve_component_of_a_formulation_without_a_compiled_law_is_refused_by_name(
        monkeypatch):
    from servovalve.valves.registry import get_model

    hooks = get_model("C5q").strategy.hooks
    monkeypatch.delattr(hooks, "valve_law")
    with pytest.raises(ParameterError, match="model C5q.*no compiled valve law"):
        prepare("C5q", component="valve", compile_step=False)
    r = CliRunner().invoke(main, ["export", "--model", "C5q", "--component", "valve",
                                  "--target", "c", "--out", "x"])
    assert r.exit_code != 0 and "model C5q" in r.output


def test_the_valve_components_parameters_are_the_scenario_parameters_its_law_reads():
    """The valve component's tunable list is the bench export's restricted to what its law
    (and, with the current as input, its EHSV) reads, every other parameter fixed with a
    reason; the lines (the bench's) leave it as it is; the coil's lag, which it does not
    include, is refused by name with the current as input."""
    from servovalve.native.derive import valve_fixed_reasons

    sc = default_scenario()
    for model in ("C5q", "HF", "SQ"):
        spool = prepare(model, sc, component="valve", compile_step=False)
        cur = prepare(model, sc, component="valve", valve_input="current", compile_step=False)
        assert not any(n.startswith(("jack.", "controller.", "ehsv.", "numerics."))
                       for n in spool.tunable)
        assert {"ehsv.w_tm", "ehsv.imax", "numerics.dt"} <= set(cur.tunable)
        assert set(spool.tunable) == {n for n in cur.tunable
                                      if not n.startswith(("ehsv.", "numerics."))}
        why = " ".join(w for w, _r in valve_fixed_reasons(spool.model, sc, "spool"))
        assert "ehsv.*" in why and "jack.*" in why and "fluid.beta" in why
        # the HF geometry and the oil: C5q's analytic gains, HF's edges (SQ's gains.ql is read
        # from the HF valve, a search the export does not compile: its gains are tunable)
        own = {"gains.gq", "gains.gp"} if model == "SQ" else {"hf.w", "hf.c_r", "fluid.mu"}
        assert own <= set(cur.tunable), model
    lined = prepare("C5q", sc.updated(line={"l1": 2.0, "l2": 2.0}), component="valve",
                    compile_step=False)
    plain = prepare("C5q", sc, component="valve", compile_step=False)
    assert lined.law == plain.law and lined.base == plain.base
    with pytest.raises(ParameterError, match="coil on.*does not include"):
        prepare("C5q", sc.updated(coil={"on": True}), component="valve", valve_input="current",
                compile_step=False)


def valve_rows(model, sc, seed: int, n: int = 60):
    """Seeded rows (drive, EHSV steps, inputs...) for the valve component: first spool
    positions over the stroke with random port pressures and flows, then a current sequence
    with 1-20 EHSV steps per row (the plays and the stops visited)."""
    from servovalve.valves.registry import get_model

    rng = np.random.default_rng(seed)
    hooks = get_model(model).strategy.hooks
    names = [s if isinstance(s, str) else s[0] for s in hooks.VALVE_FMU_INPUTS]
    psr = float(sc.psr(0.0))
    e = sc.ehsv
    rows = []
    for k in range(2 * n):
        u = {"psr": float(rng.uniform(0.1, 1.0)) * psr, "pr": float(rng.uniform(0.0, 5e5)),
             "p1": float(rng.uniform(-9e4, 1.2 * psr)), "p2": float(rng.uniform(-9e4, 1.2 * psr)),
             "qj": float(rng.uniform(-1e-4, 1e-4))}
        if k < n:
            drive, steps = float(rng.uniform(-e.xs_stop, e.xs_stop)), 0.0
        else:
            drive, steps = float(rng.uniform(-1.3, 1.3) * e.imax), float(rng.integers(1, 21))
        rows.append([drive, steps, *(u[nm] for nm in names)])
    return np.array(rows), names


def valve_reference(model, sc, rows, names):
    """What the Python valve FMU computes for ``rows``: its law (the formulation's compiled
    ``valve_law``) at the spool input, or after the bench's EHSV step held over the row's
    steps (``spool_held``, from rest at the first current row's saturated current)."""
    from servovalve.bench.ehsv import ehsv_packed, ehsv_rest_state, spool_held
    from servovalve.bench.run import run_valve
    from servovalve.valves.registry import get_model

    m = get_model(model)
    law = m.strategy.hooks.valve_fmu_law(m, run_valve(m, sc))
    outs = [s[0] for s in m.strategy.hooks.VALVE_FMU_OUTPUTS]
    e = sc.ehsv
    packed = ehsv_packed(e, sc.numerics.dt)
    sat = lambda i: min(max(i, -e.imax), e.imax)  # noqa: E731
    state = ehsv_rest_state(e, sat(rows[0, 0]))
    ref = {nm: [] for nm in (*outs, "xs")}
    for r in rows:
        if r[1] > 0:
            xs = spool_held(packed, sat(r[0]), int(r[1]), state)
        else:
            xs = r[0]
        y = law(xs, dict(zip(names, r[2:], strict=True)))
        for nm in outs:
            ref[nm].append(y[nm])
        ref["xs"].append(xs)
    return {k: np.array(v) for k, v in ref.items()}


def _valve_agree(model, sc, tmp, seed):
    from servovalve.native.valve import run_valve_harness

    rows, names = valve_rows(model, sc, seed)
    rows = np.vstack([rows[len(rows) // 2:], rows[:len(rows) // 2]])  # the current rows first
    ex = prepare(model, sc, component="valve")
    out = run_valve_harness(ex, tmp, rows)
    ref = valve_reference(model, sc, rows, names)
    assert np.all(out["status"] == 0)
    for k, v in ref.items():
        assert np.array_equal(v, out[k]), (model, k, np.max(np.abs(v - out[k])))
    return len(rows)


def _updated(sc, tune):
    """``sc`` with the scenario parameters ``tune`` (``section.name`` -> SI value) changed."""
    over: dict = {}
    for n, x in tune.items():
        sec, name = n.split(".")
        over.setdefault(sec, {})[name] = x
    return sc.updated(over)


def valve_tune(model, sc, drive):
    """A change of what the valve component of ``model`` on ``sc`` lets tune (its law's
    geometry, oil, gains; with the current as input the EHSV's limit and plays): the values
    its derivation takes without a matrix exponential, so bit for bit."""
    from servovalve.native.derive import valve_tunable
    from servovalve.valves.registry import get_model

    t = valve_tunable(get_model(model), sc, drive)
    tune = {}
    if "hf.w" in t:
        tune.update({"hf.w": 7e-3, "hf.c_r": 3e-6})
    if "fluid.mu" in t:
        tune["fluid.mu"] = 0.02
    if "oil.temperature" in t:
        tune["oil.temperature"] = 330.0
    if "gains.gq" in t:
        g = sc.valve().gains
        tune.update({"gains.gq": 0.9 * g.gq, "gains.gp": 1.2 * g.gp})
    if drive == "current":
        tune.update({"ehsv.imax": 0.012, "ehsv.hysteresis": 2.0, "ehsv.threshold": 0.5})
    assert set(tune) <= set(t), set(tune) - set(t)
    return tune


def _valve_agree_tuned(model, sc, drive, tune, tmp, seed, span_rel=None):
    """The C valve component exported from ``sc``, the scenario parameters ``tune`` set in its
    scenario struct and derived, against the Python valve FMU's computation on ``sc`` with
    them: bit for bit, or (``span_rel``) within that fraction of each output's range."""
    from servovalve.native.valve import run_valve_harness

    sc1 = _updated(sc, tune)
    rows, names = valve_rows(model, sc1, seed)
    if drive == "current":
        rows = np.vstack([rows[len(rows) // 2:], rows[:len(rows) // 2]])
    else:
        rows = rows[:len(rows) // 2]
    ex = prepare(model, sc, component="valve", valve_input=drive)
    assert set(tune) <= set(ex.tunable)
    out = run_valve_harness(ex, tmp, rows, tune=tune)
    ref = valve_reference(model, sc1, rows, names)
    before = valve_reference(model, sc, rows, names)
    assert np.all(out["status"] == 0)
    moved = False
    for k, v in ref.items():
        if span_rel is None:
            assert np.array_equal(v, out[k]), (model, k, np.max(np.abs(v - out[k])))
        else:
            err = np.max(np.abs(v - out[k]))
            assert err <= span_rel * np.ptp(v), (model, k, err / np.ptp(v))
        moved = moved or not np.array_equal(v, before[k])
    assert moved  # the change acts
    return len(rows)


def test_export_says_how_to_get_a_compiler(monkeypatch):
    monkeypatch.setenv("PATH", "/nonexistent")
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setitem(sys.modules, "ziglang", None)
    assert find_c_compiler() is None
    assert "pip install ziglang" in NO_COMPILER


def test_the_fmu_target_without_a_compiler_says_how_to_get_one(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", "/nonexistent")
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setitem(sys.modules, "ziglang", None)
    r = CliRunner().invoke(main, ["export", "--target", "fmu", "--out", str(tmp_path / "a.fmu")])
    assert r.exit_code != 0 and "pip install ziglang" in r.output
    assert not (tmp_path / "a.fmu").exists()


def test_the_module_keeps_only_what_the_kernel_reaches():
    """The IR surgery: numba's Python-facing wrapper and its globals go, the kernel and what it
    calls stay (a synthetic module; quoted and plain symbol names)."""
    from servovalve.native.codegen import _prune

    ir = textwrap.dedent('''\
        target triple = "x86_64-unknown-linux-gnu"
        @env = common global ptr null
        @".const.msg" = internal constant [2 x i8] c"x\\00"
        declare ptr @PyUnicode_FromString(ptr)
        declare double @sqrt(double)
        define internal double @inner(double %x) {
          %r = call double @sqrt(double %x)
          ret double %r
        }
        define i32 @py_wrapper(ptr %a) {
          %s = call ptr @PyUnicode_FromString(ptr @".const.msg")
          %e = load ptr, ptr @env
          ret i32 0
        }
        define double @kernel(double %x) {
          %r = call double @inner(double %x)
          ret double %r
        }
        attributes #0 = { nounwind }
        ''')
    out = _prune(ir, "kernel")
    assert "@kernel(" in out and "@inner(" in out and "@sqrt(" in out
    for gone in ("py_wrapper", "PyUnicode_FromString", "@env", ".const.msg"):
        assert gone not in out
    assert 'target triple = "x86_64-unknown-linux-gnu"' in out and "attributes #0" in out


def test_the_fmu_target_needs_an_fmu_name(tmp_path):
    r = CliRunner().invoke(main, ["export", "--target", "fmu", "--out", str(tmp_path / "x")])
    assert r.exit_code != 0 and ".fmu" in r.output


# ---- slow: the C export against simulate -----------------------------------------------------


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("model", MODELS)
def test_c_step_is_bit_identical_to_simulate_on_the_paper_scenario(model, tmp_path):
    _agree(model, default_scenario(), tmp_path)


@pytest.mark.slow
@needs_cc
def test_hf_newton_c_step_is_bit_identical(tmp_path):
    sc = default_scenario().updated(numerics={"t_end": 0.3})
    _agree("HF", sc, tmp_path, scheme="newton")
    h = (tmp_path / "sv_hf.h").read_text()
    assert "#define SV_HF_MAXIT 20" in h


@pytest.mark.slow
@needs_cc
# model A's law does not bound P12: simulate flags a stalled jack's pressure, the comparison holds
@pytest.mark.filterwarnings("ignore:model A. .P12. reaches")
@pytest.mark.parametrize("model", MODELS)
def test_c_step_is_bit_identical_on_random_scenarios(model, tmp_path):
    for seed in range(N_RANDOM):
        _agree(model, random_scenario(seed), tmp_path / str(seed))


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("model", MODELS)
def test_the_valve_component_in_c_is_bit_identical_to_the_python_valve_fmu(model, tmp_path):
    """The C valve component against the Python valve FMU's own computation, on seeded rows:
    the spool as input over the stroke, then a current sequence through the EHSV (its plays of
    a scenario with hysteresis and threshold, currents beyond the saturation): bit for bit."""
    sc = default_scenario().updated(ehsv={"hysteresis": 3.0, "threshold": 0.8})
    _valve_agree(model, sc, tmp_path, seed=2026)


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("drive", ["spool", "current"])
@pytest.mark.parametrize("model", MODELS)
def test_the_valve_components_scenario_parameters_are_tunable_in_c(model, drive, tmp_path):
    """The valve component's scenario parameters set in its scenario struct and derived in C
    (:func:`valve_tune`: the HF geometry and the oil the analytic gains or the edge law follow,
    SQ's gains, the EHSV's limit and plays) give the Python valve FMU's computation for the
    scenario with those values, bit for bit, and the change acts."""
    sc = default_scenario()
    _valve_agree_tuned(model, sc, drive, valve_tune(model, sc, drive), tmp_path, seed=5)


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("model, drive", [("C5q", "current"), ("HF", "spool"),
                                          ("C3", "spool")])
def test_the_valve_components_oil_temperature_is_tunable_in_c(model, drive, tmp_path):
    """With a named fluid at export (MIL-PRF-5606H) the valve component's ρ and μ follow
    oil.temperature as ``Scenario.fluid_at`` gives them: bit for bit."""
    sc = default_scenario().updated(oil={"fluid": 1})
    tune = {"oil.temperature": 340.0}
    if drive == "current":
        tune["ehsv.hysteresis"] = 2.0
    _valve_agree_tuned(model, sc, drive, tune, tmp_path, seed=9)


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("model", ["C5q", "HF"])
def test_the_valve_components_ehsv_frequency_is_tunable_in_c(model, tmp_path):
    """ehsv.w_tm moves the EHSV's exact discrete update, which the derivation forms with its
    own matrix exponential (a balanced Taylor series) where Python uses scipy's: the entries
    agree to scipy's rounding, up to 3e-10 relative on the spool's input column
    (tests/test_native_derive.py); the EHSV carries that relative error into xS and the law
    into the flows, so they agree to 1e-9 of their range (3x the update's discrepancy)."""
    sc = default_scenario()
    _valve_agree_tuned(model, sc, "current", {"ehsv.w_tm": 2 * np.pi * 700}, tmp_path, seed=3,
                       span_rel=1e-9)


@pytest.mark.slow
@needs_cc
def test_the_valve_component_refuses_a_bad_scenario_parameter_with_the_reason(tmp_path):
    """derive refuses a value out of its table's range and a broken cross-parameter rule
    (the supply beyond half the bulk modulus) with a status explain names."""
    from servovalve.native.valve import run_valve_harness

    sc = default_scenario()
    ex = prepare("HF", sc, component="valve", valve_input="current")
    rows, _names = valve_rows("HF", sc, 1, n=2)
    with pytest.raises(RuntimeError, match=r"hf.w = -0.001 m is out of range \[1e-05, 1\] m"):
        run_valve_harness(ex, tmp_path, rows, tune={"hf.w": -1e-3})
    with pytest.raises(RuntimeError, match="supply.psr_nom = .*beyond 0.5 x fluid.beta"):
        run_valve_harness(ex, tmp_path / "b", rows, tune={"supply.psr_nom": 9e8})


@pytest.mark.slow
@needs_cc
def test_the_export_builds_and_runs_as_its_readme_says(tmp_path):
    r = CliRunner().invoke(main, ["export", "--model", "C5q", "--target", "c", "--out",
                                  str(tmp_path / "c5q")])
    assert r.exit_code == 0, r.output
    d = tmp_path / "c5q"
    names = {p.name for p in d.iterdir()}
    assert {"sv_c5q.h", "sv_c5q.c", "sv_c5q_kernel.ll", "README.md", "sv_c5q_example.c",
            "sv_c5q_kernel.x86_64-linux.o", "sv_c5q_kernel.aarch64-linux.o",
            "sv_c5q_kernel.armv7-linux-gnueabihf.o"} <= names
    readme = (d / "README.md").read_text()
    cmds = [ln for ln in readme.splitlines() if ln.startswith(("gcc ", "./"))]
    for cmd in cmds[:2]:
        subprocess.run(cmd, shell=True, cwd=d, check=True)  # noqa: S602 - the README's lines
    out = subprocess.run(["./example"], cwd=d, capture_output=True, text=True, check=True)
    rows = [list(map(float, ln.split())) for ln in out.stdout.split("\n") if ln]
    assert len(rows) == 20 and abs(rows[-1][1] - 0.1 * default_scenario().jack.xj_max) < 2e-3
    # the objects hold the step and the derivation and need nothing but libm (the derivation's
    # exp for the coil, pow for the lines, log10 for a named fluid's viscosity) and the C
    # library's memset / memcpy
    nm = shutil.which("nm")
    if nm:
        for o in d.glob("*_kernel.*.o"):
            und = subprocess.run([nm, "-u", str(o)], capture_output=True, text=True).stdout
            assert set(und.split()) - {"U", "sqrt", "exp", "pow", "log10", "memset", "memcpy",
                                       "_GLOBAL_OFFSET_TABLE_"} == set(), o


def _mutated_valve(out: str, model: str, change: str) -> None:
    """Save the Python valve FMU's law constants (``valve_law_args``) of the paper scenario
    updated with ``change`` (JSON) and the valve component's compiled derivation of them from
    an export of the paper scenario (run in the package under test)."""
    import ctypes
    import json

    import numpy as np
    from numba import cfunc

    from servovalve.bench import default_scenario
    from servovalve.bench import layout as LY
    from servovalve.bench.run import run_valve
    from servovalve.native import derive as D
    from servovalve.native.export import prepare
    from servovalve.valves.registry import get_model

    m = get_model(model)
    sc = default_scenario()
    sc2 = sc.updated(json.loads(change))
    ex = prepare(model, sc, component="valve", valve_input="current", compile_step=False)
    cf = cfunc(D._signature(), error_model="numpy", nopython=True)(
        D.derive_function(ex.kind, "valve"))
    u0, k, base = np.array(ex.u0), np.array(ex.kconst), np.array(ex.base)
    u = np.array(D.input_values(m, sc2, run_valve(m, sc2)))
    prm, law, w = np.zeros(LY.N_PRM), np.zeros(len(ex.law) + 5), np.zeros(68)

    def p(a):
        return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    assert cf.ctypes(p(u), p(u0), p(k), p(base), p(prm), p(law), p(w)) == 0
    ref = m.strategy.hooks.valve_law_args(m, run_valve(m, sc2))
    np.savez(out, python=ref, derived=law[:len(ex.law)])


@pytest.mark.slow
@pytest.mark.parametrize("model", ["C5q", "C2"])
def test_one_source_a_mutated_derivation_moves_the_python_and_the_native_valve_alike(
        tmp_path, model):
    """A copy of the package with the analytic flow gain's coefficient scaled by 1.01
    (``valves.gains.analytic_gp_gq``, which the Python valve FMU's gains and the native
    derivation share): the law constants of the Python valve FMU and of the native valve
    component's derivation both move, and still agree bit for bit."""
    import inspect
    import textwrap

    import servovalve

    old, new = "gq = cd * w * v\n", "gq = 1.01 * cd * w * v\n"
    pkg = Path(servovalve.__file__).resolve().parent
    dst = tmp_path / "src" / "servovalve"
    shutil.copytree(pkg, dst, ignore=shutil.ignore_patterns("__pycache__"))
    f = dst / "valves" / "gains.py"
    text = f.read_text()
    assert text.count(old) == 1
    f.write_text(text.replace(old, new))
    change = json.dumps({"hf": {"w": 7e-3}})
    code = (textwrap.dedent(inspect.getsource(_mutated_valve))
            + "\nimport sys\n_mutated_valve(*sys.argv[1:])\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "src"),
           "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    env.pop("NUMBA_DISABLE_JIT", None)
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "mut"), model, change], env=env,
                   check=True, timeout=1800, cwd=tmp_path)
    _mutated_valve(str(tmp_path / "ref"), model, change)
    mut, ref = np.load(tmp_path / "mut.npz"), np.load(tmp_path / "ref.npz")
    for r in (ref, mut):
        assert np.array_equal(r["python"], r["derived"])
    assert not np.array_equal(mut["python"], ref["python"])
    assert not np.array_equal(mut["derived"], ref["derived"])


def _mutated_outcome(out: str) -> None:
    import numpy as np

    from servovalve.bench import default_scenario, simulate
    from servovalve.native.export import bench_inputs, prepare, run_harness

    sc = default_scenario().updated(numerics={"t_end": 0.05})
    r = simulate("C5q", sc, record_dt=sc.numerics.dt)
    ex = prepare("C5q", sc)
    n = int(round(0.05 / sc.numerics.dt))
    c, _ = run_harness(ex, out + "_c", *bench_inputs(sc, n))
    np.savez(out, numba=np.asarray(r.XJ)[1:], c=c["xj"])


@pytest.mark.slow
@needs_cc
def test_one_source_a_mutated_coefficient_changes_numba_and_c_alike(tmp_path):
    """A copy of the package with one coefficient of the C5q law changed (g = GP/GQ·xSS scaled
    by 1.01 in ``c5q_terms``, valves/c5q.py, the law the bench step inlines): its numba kernel
    and its C export both change, and still agree bit for bit."""
    import inspect

    import servovalve

    pkg = Path(servovalve.__file__).resolve().parent
    dst = tmp_path / "src" / "servovalve"
    shutil.copytree(pkg, dst, ignore=shutil.ignore_patterns("__pycache__"))
    law = dst / "valves" / "c5q.py"
    text = law.read_text()
    head, sep, tail = text.partition("def c5q_terms(")
    assert sep and "    g = gp / gq * xss\n" in tail
    law.write_text(head + sep + tail.replace("    g = gp / gq * xss\n",
                                             "    g = 1.01 * gp / gq * xss\n", 1))
    code = (textwrap.dedent(inspect.getsource(_mutated_outcome))
            + "\nimport sys\n_mutated_outcome(sys.argv[1])\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "src"),
           "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    env.pop("NUMBA_DISABLE_JIT", None)
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "mut")], env=env, check=True,
                   timeout=1200, cwd=tmp_path)
    _mutated_outcome(str(tmp_path / "ref"))
    mut, ref = np.load(tmp_path / "mut.npz"), np.load(tmp_path / "ref.npz")
    assert np.array_equal(ref["numba"], ref["c"])
    assert np.array_equal(mut["numba"], mut["c"])
    assert not np.array_equal(mut["numba"], ref["numba"])
    assert not np.array_equal(mut["c"], ref["c"])


# ---- slow: the native FMU in FMPy, in an environment without servovalve ------------------------

FMPY_VENV = Path(os.environ.get("SERVOVALVE_FMPY_VENV", "/tmp/servovalve-fmpy-venv"))


def clean_env() -> dict[str, str]:
    """The environment without PYTHONPATH: the FMPy environment cannot see servovalve's sources."""
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}


def fmpy_python() -> str:
    """A Python with FMPy and without servovalve (a virtual environment made on first use)."""
    py = FMPY_VENV / "bin" / "python"
    if not py.exists():
        r = subprocess.run([sys.executable, "-m", "venv", str(FMPY_VENV)], capture_output=True)
        if r.returncode == 0:
            r = subprocess.run([str(py), "-m", "pip", "install", "-q", "fmpy"],
                               capture_output=True, text=True, timeout=600, env=clean_env())
        if r.returncode != 0:
            shutil.rmtree(FMPY_VENV, ignore_errors=True)
            pytest.skip(f"no virtual environment with FMPy: {r.stderr!s:.300}")
    r = subprocess.run([str(py), "-c", "import servovalve"], capture_output=True,
                       env=clean_env())
    assert r.returncode != 0, "the FMPy environment must not have servovalve"
    return str(py)


#: The drivers' common part: instantiate the extracted FMU ``d``, set the task's parameters
#: and initialize (a refused parameter ends the driver with the reason in ``out``).
_INSTANTIATE = r'''
s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
              instanceName="a")
s.instantiate(loggingOn=True, callbacks=None)
for name, value in task.get("params", {}).items():
    s.setReal([vr[name]], [value])
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
try:
    s.exitInitializationMode()
except Exception as e:  # a refused parameter: fmi2Error, the reason in the log
    out["init"] = str(e)
    print(json.dumps(out))
    sys.exit(0)
out["init"] = "ok"
'''.lstrip("\n")

_DRIVER = r'''
import json, sys
import numpy as np
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

task = json.loads(sys.argv[1])
fmu = task["fmu"]
out = {"problems": [str(p) for p in validate_fmu(fmu)]}
res = simulate_fmu(fmu, stop_time=0.02)
out["simulate_names"] = list(res.dtype.names)
out["simulate_rows"] = len(res)
md = read_model_description(fmu)
vr = {v.name: v.valueReference for v in md.modelVariables}
units = {v.name: v.unit for v in md.modelVariables}
out["units"] = units
out["causality"] = {v.name: v.causality for v in md.modelVariables}
d = extract(fmu)
''' + _INSTANTIATE + r'''u = np.fromfile(task["inputs"]).reshape(-1, 3)
names = task["outputs"]
rows = []
h = task["h"]
t = 0.0
for k in range(len(u)):
    s.setReal([vr["com"], vr["fr"], vr["psr"]], list(u[k]))
    s.doStep(currentCommunicationPoint=t, communicationStepSize=h)
    t += h
    rows.append(s.getReal([vr[n] for n in names]))
np.save(task["out"], np.array(rows))
def status_of(call):
    try:
        call()
        return "ok"
    except Exception as e:
        return str(e)
# bad inputs: not finite, out of range; a step that is no multiple of dt
s.setReal([vr["com"]], [float("nan")])
def step(size):
    return status_of(lambda: s.doStep(currentCommunicationPoint=t, communicationStepSize=size))
out["nan_input"] = step(h)
s.setReal([vr["com"]], [1e3])
out["range_input"] = step(h)
s.setReal([vr["com"]], [0.0])
out["odd_step"] = step(h * 0.5)
s.terminate()
s.freeInstance()
print(json.dumps(out))
'''


def _run_fmu(fmu: Path, tmp: Path, sc, h_steps: int, outputs, params=None):
    n = int(round(sc.numerics.t_end / sc.numerics.dt))
    com, fr, psr = bench_inputs(sc, n)
    # FMI co-simulation holds the inputs over a communication step: the kernel's inputs at the
    # end of each step, sampled once per communication step
    u = np.column_stack([com, fr, psr])[h_steps - 1::h_steps]
    (tmp / "u.bin").write_bytes(u.astype(np.float64).tobytes())
    task = {"fmu": str(fmu), "inputs": str(tmp / "u.bin"), "out": str(tmp / "y.npy"),
            "outputs": list(outputs), "h": h_steps * sc.numerics.dt, "params": params or {}}
    r = subprocess.run([fmpy_python(), "-c", _DRIVER, json.dumps(task)], capture_output=True,
                       text=True, timeout=900, env=clean_env(), cwd=tmp)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    res["log"] = r.stdout  # FMPy's default logger prints the FMU's messages
    return res, (np.load(tmp / "y.npy") if res["init"] == "ok" else None)


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("model", MODELS)
def test_native_fmu_in_fmpy_without_servovalve(model, tmp_path):
    """FMPy, in an environment without servovalve, validates the native FMU, simulates it, and
    steps it through the paper's inputs (communication step = dt) bit-identically to simulate;
    bad inputs and steps are refused with a logged reason."""
    from servovalve.native.export import export_native_fmu

    sc = default_scenario().updated(numerics={"t_end": 0.5})
    fmu = export_native_fmu(tmp_path / f"{model}.fmu", model, sc)
    outs = ["xj", "p12", "xs", "dxj"]
    res, y = _run_fmu(fmu, tmp_path, sc, 1, outs)
    assert res["problems"] == []
    assert res["simulate_rows"] > 1 and "xj" in res["simulate_names"]
    assert res["units"]["xj"] == "m" and res["units"]["p12"] == "Pa"
    assert res["causality"]["controller.ga"] == "parameter"
    assert res["units"]["jack.mass"] == "kg" and res["units"]["controller.ga"] == "A/m"
    r = simulate(model, sc, record_dt=sc.numerics.dt)
    for k, name in enumerate(outs):
        ref = np.asarray(r[{"xj": "XJ", "p12": "P12", "xs": "XS", "dxj": "DXJ"}[name]])[1:]
        assert np.array_equal(ref, y[:, k]), (model, name)
    assert "discard" in res["nan_input"].lower()
    assert "discard" in res["range_input"].lower()
    assert "error" in res["odd_step"].lower()
    log = res["log"]
    assert "input com = nan m is not finite" in log
    assert "input com = 1000 m is out of range" in log and "unit mistake" in log
    assert "is not a whole multiple of the solver step numerics.dt" in log


_VALVE_DRIVER = r'''
import json, sys
import numpy as np
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

task = json.loads(sys.argv[1])
fmu = task["fmu"]
out = {"problems": [str(p) for p in validate_fmu(fmu)]}
res = simulate_fmu(fmu, stop_time=0.02)
out["simulate_rows"] = len(res)
md = read_model_description(fmu)
vr = {v.name: v.valueReference for v in md.modelVariables}
out["units"] = {v.name: v.unit for v in md.modelVariables}
d = extract(fmu)
''' + _INSTANTIATE + r'''out["causality"] = {v.name: v.causality for v in md.modelVariables}
ins, names, h = task["inputs"], task["outputs"], task["h"]
rows = np.array(task["rows"])
t = 0.0
y = []
for r in rows:
    s.setReal([vr[n] for n in ins], list(r))
    s.doStep(currentCommunicationPoint=t, communicationStepSize=h)
    t += h
    y.append(s.getReal([vr[n] for n in names]))
out["y"] = [list(map(float, row)) for row in y]
s.setReal([vr[ins[-1]]], [float("nan")])
try:
    s.doStep(currentCommunicationPoint=t, communicationStepSize=h)
    out["nan_input"] = "ok"
except Exception as e:
    out["nan_input"] = str(e)
s.terminate()
s.freeInstance()
print(json.dumps(out))
'''


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("model, drive", [("C5", "current"), ("C5q", "current"),
                                          ("SQ", "spool"), ("HF", "current")])
def test_native_valve_fmu_in_fmpy_without_servovalve(model, drive, tmp_path):
    """The native valve FMU (the formulations' compiled laws: pressure, flow, four edges), in
    FMPy without servovalve: it validates, and on seeded rows gives the Python valve FMU's
    computation bit for bit (the current held over each communication step through the
    EHSV); a non-finite input is discarded."""
    from servovalve.native.fmu import build_fmu

    sc = default_scenario().updated(ehsv={"hysteresis": 3.0, "threshold": 0.8})
    ex = prepare(model, sc, component="valve", valve_input=drive)
    fmu = build_fmu(ex, tmp_path / f"{model}_valve.fmu", cross=False)
    res, task, ref = _valve_fmu_rows(model, sc, drive, {}, fmu, tmp_path, seed=11)
    assert res["problems"] == [] and res["simulate_rows"] > 1
    y = np.array(res["y"])
    for k, name in enumerate(task["outputs"]):
        assert np.array_equal(ref[name], y[:, k]), (model, name)
    assert "discard" in res["nan_input"].lower()
    assert "is not finite" in res["log"]


def _valve_fmu_rows(model, sc, drive, tune, fmu, tmp, reference=True, seed=13):
    """Seeded rows through the native valve FMU in FMPy (scenario parameters ``tune`` set
    before initialization) and (``reference``) the Python valve FMU's computation on ``sc``
    with them."""
    from servovalve.valves.registry import get_model

    sc1 = _updated(sc, tune) if reference else sc
    rows, names = valve_rows(model, sc1, seed=seed, n=30)
    n_h = 10
    if drive == "current":
        rows = rows[30:]
        rows[:, 1] = n_h
        rows[0, 0] = 0.0  # the FMU starts at rest at the current's start value, 0 A
    else:
        rows = rows[:30]
    task = {"fmu": str(fmu), "inputs": ["current" if drive == "current" else "xs", *names],
            "rows": np.delete(rows, 1, axis=1).tolist(), "h": n_h * sc.numerics.dt,
            "outputs": [s[0] for s in get_model(model).strategy.hooks.VALVE_FMU_OUTPUTS],
            "params": tune}
    task["outputs"] += ["xs"] if drive == "current" else []
    r = subprocess.run([fmpy_python(), "-c", _VALVE_DRIVER, json.dumps(task)],
                       capture_output=True, text=True, timeout=900, env=clean_env(), cwd=tmp)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    res["log"] = r.stdout
    return res, task, valve_reference(model, sc1, rows, names) if reference else None


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("model, drive", [("C5", "current"), ("SQ", "spool"),
                                          ("HF", "current")])
def test_native_valve_fmus_scenario_parameters_are_tunable_at_instantiation(model, drive,
                                                                            tmp_path):
    """The native valve FMU's parameters are the scenario's (no packed law constants): set
    before initialization (:func:`valve_tune`), FMPy without servovalve gives the Python valve
    FMU's computation for the scenario with those values bit for bit; a value out of its
    table's range is refused at the end of initialization with fmi2Error and the reason
    logged."""
    from servovalve.native.fmu import build_fmu

    sc = default_scenario()
    ex = prepare(model, sc, component="valve", valve_input=drive)
    fmu = build_fmu(ex, tmp_path / f"{model}_valve.fmu", cross=False)
    tune = valve_tune(model, sc, drive)
    res, task, ref = _valve_fmu_rows(model, sc, drive, tune, fmu, tmp_path)
    assert res["problems"] == [] and res["init"] == "ok"
    params = {n for n, c in res["causality"].items() if c == "parameter"}
    assert params == set(ex.tunable) and not any(n.startswith("law[") for n in params)
    y = np.array(res["y"])
    for k, name in enumerate(task["outputs"]):
        assert np.array_equal(ref[name], y[:, k]), (model, name)
    bad = "hf.w" if "hf.w" in ex.tunable else "gains.gq"
    res, _task, _ref = _valve_fmu_rows(model, sc, drive, {bad: -1.0}, fmu, tmp_path,
                                       reference=False)
    assert "error" in res["init"].lower()
    assert f"bad parameter: {bad} = -1 " in res["log"] and "is out of range" in res["log"]


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("model", ["C5q", "HF", "SQ"])
def test_native_fmu_scenario_parameters_are_tunable_at_instantiation(model, tmp_path):
    """Scenario parameters set before initialization (jack.mass, controller.ga; for HF and C5q
    the clearance and the oil's viscosity, and the nominal supply, which C5q's analytic gains
    follow; for SQ its pressure gain, null leakage and the spool's bias, which
    move its null band and its port pressures at rest; then the EHSV's frequency ehsv.w_tm) give
    simulate()'s run of that scenario: bit for bit with the EHSV unchanged; with the EHSV
    changed, the native derivation's matrix exponential (a balanced Taylor series) differs from
    scipy's in the EHSV update by up to 3e-10 relative (scipy's rounding,
    tests/test_native_derive.py); the loop carries that relative error into XJ and P12, so they
    agree to 1e-9 of their range (3x the update's discrepancy). A value out of its table's
    range, or a broken cross-parameter rule, is refused at the end of initialization with
    fmi2Error and the reason (parameter, value, unit, range) logged."""
    from servovalve.native.export import export_native_fmu

    sc = default_scenario().updated(numerics={"t_end": 0.1})
    fmu = export_native_fmu(tmp_path / f"{model}.fmu", model, sc)
    outs = ["xj", "p12"]
    sigs = {"xj": "XJ", "p12": "P12"}
    from servovalve.native.derive import tunable
    from servovalve.valves.registry import get_model

    p1 = {"jack.mass": 12.0, "controller.ga": 2.0}
    sc1 = sc.updated(jack={"mass": 12.0}, controller={"ga": 2.0})
    if "hf.c_r" in tunable(get_model(model), sc):  # HF: its geometry and oil too
        p1.update({"hf.c_r": 3e-6, "fluid.mu": 0.03})
        sc1 = sc1.updated(hf={"c_r": 3e-6}, fluid={"mu": 0.03})
    if "supply.psr_nom" in tunable(get_model(model), sc):  # C5q: its gains from it too
        p1["supply.psr_nom"] = 1.8e7
        sc1 = sc1.updated(supply={"psr_nom": 1.8e7})
    if "gains.ql" in tunable(get_model(model), sc):  # SQ: its null band and its rest
        g = sc.valve().gains
        p1.update({"gains.gp": 1.5 * g.gp, "gains.ql": 0.7 * g.ql, "ehsv.xs_bias": 1e-6})
        sc1 = sc1.updated(gains={"gp": 1.5 * g.gp, "ql": 0.7 * g.ql}, ehsv={"xs_bias": 1e-6})
    _res, y1 = _run_fmu(fmu, tmp_path, sc1, 1, outs, params=p1)
    r1 = simulate(model, sc1, record_dt=sc.numerics.dt)
    for k, name in enumerate(outs):
        assert np.array_equal(np.asarray(r1[sigs[name]])[1:], y1[:, k]), (model, name)
    sc2 = sc1.updated(ehsv={"w_tm": 2 * np.pi * 700})
    _res, y2 = _run_fmu(fmu, tmp_path, sc2, 1, outs,
                        params={**p1, "ehsv.w_tm": 2 * np.pi * 700})
    r2 = simulate(model, sc2, record_dt=sc.numerics.dt)
    for k, name in enumerate(outs):
        ref = np.asarray(r2[sigs[name]])[1:]
        span = np.ptp(ref)
        assert np.max(np.abs(ref - y2[:, k])) <= 1e-9 * span, (model, name)
        assert not np.array_equal(np.asarray(r1[sigs[name]])[1:], ref)  # the change acts
    res, y = _run_fmu(fmu, tmp_path, sc, 1, outs, params={"jack.mass": -1.0})
    assert y is None and "error" in res["init"].lower()
    assert "bad parameter: jack.mass = -1 kg is out of range (0, 1e+06] kg" in res["log"]
    res, y = _run_fmu(fmu, tmp_path, sc, 1, outs, params={"jack.fdj": 500.0})
    assert y is None and "jack.fdj = 500: must be <= jack.fsj" in res["log"]


_WORN = {"lap_s1": -3e-7, "lap_1r": -2e-7, "lap_s2": -3e-7, "lap_2r": -4e-7}


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("model, base, change", [
    ("C5q", {"oil": {"fluid": 1}},
     {"oil": {"temperature": 340.0, "air": 0.01}, "supply": {"pr": 2e5}}),
    ("SQ", {"gains": {"ql": 2.4e-6}}, {"hf": {**_WORN, "c_r": 2.8e-6}, "fluid": {"mu": 0.015}}),
])
def test_native_fmu_takes_the_oil_and_sqs_geometry_at_instantiation(model, base, change,
                                                                     tmp_path):
    """With a named fluid the FMU takes oil.temperature, oil.air and the supply (ρ, μ, β
    derived as Scenario.fluid_at gives them); SQ with gains.ql stated takes its laps (land
    wear: its lap ratio and under-lap), clearance and viscosity: FMPy validates it, and the run
    of the changed scenario is simulate()'s bit for bit; a temperature outside the named
    fluid's data is refused with the reason logged."""
    from servovalve.native.export import export_native_fmu

    sc = default_scenario().updated(numerics={"t_end": 0.1}, **base)
    fmu = export_native_fmu(tmp_path / f"{model}.fmu", model, sc)
    params = {f"{sec}.{k}": v for sec, kv in change.items() for k, v in kv.items()}
    sc1 = sc.updated(**change)
    res, y = _run_fmu(fmu, tmp_path, sc1, 1, ["xj", "p12"], params=params)
    assert res["problems"] == []
    assert all(res["causality"][n] == "parameter" for n in params)
    if "oil" in base:  # derived from the named fluid, or its table: not parameters
        assert not any(res["causality"].get(n) for n in ("fluid.rho", "oil.fluid", "oil.t_ref"))
    r = simulate(model, sc1, record_dt=sc.numerics.dt)
    for k, name in enumerate(("XJ", "P12")):
        assert np.array_equal(np.asarray(r[name])[1:], y[:, k]), (model, name)
    if "oil" in base:
        res, y = _run_fmu(fmu, tmp_path, sc, 1, ["xj"], params={"oil.temperature": 450.0})
        assert y is None and "error" in res["init"].lower()
        assert "oil.temperature = 450: is outside the named fluid's viscosity data" in res["log"]


def test_the_header_says_why_fitted_gains_and_sqs_geometry_are_fixed():
    """Fitted gains are not tunable (an identification run) and the header says so; SQ's HF
    geometry is fixed with the reason while gains.ql is the stand's reading of it."""
    import dataclasses

    from servovalve.native.export import header_text, prepare

    fit = dataclasses.replace(default_scenario(), gains_mode="fit")
    ex = prepare("C5", fit, compile_step=False)
    assert not any(n.startswith("gains.") for n in ex.tunable)
    text = header_text(ex)
    assert "gains.gp" not in text.split("typedef struct")[-1].split("}")[0]
    assert "identification run" in text
    ex = prepare("SQ", default_scenario(), compile_step=False)
    assert "gains.ql is the HF valve's null leakage" in header_text(ex)


@pytest.mark.slow
def test_the_c_export_builds_with_clang_for_the_host_and_cross(tmp_path):
    """zig's clang (``pip install ziglang``, the export's fallback compiler) builds the C API as
    C99 with every warning an error for the host (same output as the gcc build: the object does
    the arithmetic) and links the aarch64 and armv7 objects for their targets; it compiles the IR
    for aarch64 too."""
    pytest.importorskip("ziglang")
    zig = [sys.executable, "-m", "ziglang", "cc"]
    ex = prepare("HF")
    write_c(ex, tmp_path)
    i = ex.ident
    base = ["-std=c99", "-Wall", "-Werror", "-pedantic", "-O2", f"{i}_example.c", f"{i}.c"]

    def cc(*args, compiler=zig):
        r = subprocess.run([*compiler, *args], cwd=tmp_path, capture_output=True, text=True,
                           timeout=600)
        assert r.returncode == 0, r.stderr

    cc(*base, f"{i}_kernel.x86_64-linux.o", "-lm", "-o", "ex_clang")
    if CC is not None:
        cc(*base, f"{i}_kernel.x86_64-linux.o", "-lm", "-o", "ex_gcc", compiler=CC)
        a, b = (subprocess.run([str(tmp_path / e)], capture_output=True, text=True, check=True)
                .stdout for e in ("ex_clang", "ex_gcc"))
        assert a == b and len(a.splitlines()) == 20
    cc("-target", "aarch64-linux-gnu", *base, f"{i}_kernel.aarch64-linux.o", "-lm", "-o",
       "ex_aarch64")
    cc("-target", "arm-linux-gnueabihf", "-mcpu=cortex_a7", *base,
       f"{i}_kernel.armv7-linux-gnueabihf.o", "-lm", "-o", "ex_armv7")
    cc("-target", "aarch64-linux-gnu", "-O2", "-Wno-override-module", "-c", f"{i}_kernel.ll",
       "-o", "from_ir.o")
    for exe, magic in (("ex_aarch64", b"\xb7\x00"), ("ex_armv7", b"\x28\x00")):
        head = (tmp_path / exe).read_bytes()[:20]
        assert head[:4] == b"\x7fELF" and head[18:20] == magic, exe  # e_machine


@pytest.mark.slow
@needs_cc
def test_the_native_fmu_is_cross_built_for_windows_and_macos(tmp_path):
    """With zig's compiler there, the FMU also holds win64 and darwin64 binaries (built from the
    same IR, emitted for their triples; not run here), and the CLI names the platforms."""
    import zipfile

    pytest.importorskip("ziglang")
    r = CliRunner().invoke(main, ["export", "--model", "SQ", "--target", "fmu", "--out",
                                  str(tmp_path / "sq.fmu")])
    assert r.exit_code == 0, r.output
    assert "binaries for darwin64, linux64, win64" in r.output
    with zipfile.ZipFile(tmp_path / "sq.fmu") as z:
        dll = z.read("binaries/win64/sv_sq.dll")
        dylib = z.read("binaries/darwin64/sv_sq.dylib")
        so = z.read("binaries/linux64/sv_sq.so")
        names = z.namelist()
    assert dll[:2] == b"MZ" and dylib[:4] == b"\xcf\xfa\xed\xfe" and so[:4] == b"\x7fELF"
    assert "sources/sv_sq_kernel.x86_64-win64.o" in names and "sources/sv_sq_fmu.c" in names
    assert b"fmi2DoStep" in dll and b"fmi2DoStep" in dylib  # the FMI functions are exported


@pytest.mark.slow
@needs_cc
def test_the_export_takes_the_scenario_and_set_values(tmp_path):
    """--set reaches the packed values: jack.mass = 20 kg gives m_dt = 20 kg / dt, written
    exactly (a hexadecimal literal)."""
    r = CliRunner().invoke(main, ["export", "--model", "C5", "--set", "jack.mass=20 kg",
                                  "--target", "c", "--out", str(tmp_path / "c5")])
    assert r.exit_code == 0, r.output
    c = (tmp_path / "c5" / "sv_c5.c").read_text()
    dt = default_scenario().numerics.dt
    assert f"p->m_dt = {(20.0 / dt).hex()}; /* {20.0 / dt!r} */" in c


@pytest.mark.slow
@needs_cc
def test_the_native_benchmark_prints_both_rates(tmp_path):
    """benchmarks/native.py: one row per model with the numba and C rates, bit-identical."""
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, str(root / "benchmarks" / "native.py"), "--models",
                        "C5q", "--repeats", "1", "--json", str(tmp_path / "n.json")],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    assert "| C5q | default | 1 |" in r.stdout
    rows = json.loads((tmp_path / "n.json").read_text())["rows"]
    assert [row["model"] for row in rows] == ["C5q"] and rows[0]["bit_identical"]
    for k in ("numba_steps_s", "c_step_steps_s", "c_run_steps_s", "c_run_host_steps_s"):
        assert rows[0][k] > 0
