"""The native export's derivation (``servovalve.native.derive``): scenario parameters -> the
packed parameters and the state at rest, compiled from the functions ``pack_values`` calls.

Compared with ``pack`` / ``initial_state`` bit for bit, except the EHSV's discrete update when
the EHSV or dt changes: Python's is scipy's matrix exponential, the export's a balanced Taylor
series (measured against 60-digit arithmetic: the export's entries within 6e-16 relative,
scipy's up to 3e-10 on the spool's input column), so those twelve values agree to scipy's
rounding (2e-9 relative bounds it here).
"""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from servovalve.bench import default_scenario
from servovalve.bench import layout as LY
from servovalve.bench.run import initial_state, pack, run_valve
from servovalve.native import derive as D
from servovalve.params import ParameterError
from servovalve.valves.registry import get_model, model_names

MODELS = model_names()
EHSV_UPDATE = {f"phi{r}{c}" for r in range(3) for c in range(3)} | {"gam0", "gam1", "gam2"}


def _compiled(kind):
    from numba import cfunc

    return cfunc(D._signature(), error_model="numpy", nopython=True)(D.derive_function(kind))


def _ptr(a):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def _derive(cf, model, sc0, sc):
    m = get_model(model)
    v0 = run_valve(m, sc0)
    base = np.concatenate([pack(m, sc0, v0), initial_state(m, sc0, v0)])
    u0 = np.array(D.input_values(m, sc0, v0))
    k = np.array(D.constant_values(m, sc0, v0))
    u = np.array(D.input_values(m, sc, run_valve(m, sc)))
    prm, st, w = np.zeros(LY.N_PRM), np.zeros(LY.N_STATE), np.zeros(68)
    status = cf.ctypes(_ptr(u), _ptr(u0), _ptr(k), _ptr(base), _ptr(prm), _ptr(st), _ptr(w))
    return status, prm, st


def _check(model, sc, prm, st):
    m = get_model(model)
    v = run_valve(m, sc)
    ref, rst = pack(m, sc, v), initial_state(m, sc, v)
    for i, n in enumerate(LY.PARAM_NAMES):
        if n in EHSV_UPDATE:
            assert prm[i] == pytest.approx(ref[i], rel=2e-9, abs=0.0), (model, n)
        else:
            assert prm[i] == ref[i], (model, n, prm[i], ref[i])
    assert np.array_equal(st, rst), (model, [n for n, a, b in zip(LY.STATES, st, rst,
                                                                  strict=True) if a != b])


def random_change(model, seed):
    """A seeded random change of the tunable parameters (jack, controller, EHSV, dt, oil, and
    the formulation's own) within their tables' ranges, keeping the spool's rest position."""
    rng = np.random.default_rng(seed)
    sc = default_scenario()
    fsj = float(rng.uniform(0.0, 600.0))
    a = float(rng.uniform(5e-4, 1.3e-3))  # a·xj_max stays below v0
    ports = get_model(model).strategy.has_ports
    changes = {
        "jack": {"mass": float(rng.uniform(1.0, 50.0)), "fsj": fsj,
                 "fdj": float(rng.uniform(0.0, fsj)), "cj": float(rng.uniform(0.0, 5000.0)),
                 "a1": a, "a2": float(rng.uniform(5e-4, 1.3e-3)) if ports else a,
                 "eta_opp": float(rng.uniform(0.5, 1.0)), "eta_aid": float(rng.uniform(0.5, 1.0))},
        "controller": {"ga": float(rng.uniform(0.5, 5.0))},
        "ehsv": {"w_tm": float(rng.uniform(1500.0, 6000.0)),
                 "hysteresis": float(rng.uniform(0.0, 3.0)),
                 "threshold": float(rng.uniform(0.0, 1.0))},
        "numerics": {"dt": float(rng.choice([5e-6, 1e-5, 2e-5]))},
        "fluid": {"beta": float(rng.uniform(8e8, 1.6e9))},
    }
    if "gains.gp" in D.tunable(get_model(model), sc):
        g = sc.valve().gains
        changes["gains"] = {"gp": g.gp * float(rng.uniform(0.5, 2.0)),
                            "gq": g.gq * float(rng.uniform(0.5, 2.0))}
    if "supply.pr" in D.tunable(get_model(model), sc):
        changes["supply"] = {"pr": float(rng.uniform(0.0, 5e5))}
    if "fluid.p_cav" in D.tunable(get_model(model), sc):
        changes["fluid"]["p_cav"] = float(rng.uniform(-1e5, -5e4))
    if "hf.c_r" in D.tunable(get_model(model), sc):  # the geometry and the oil of the edges
        changes["hf"] = {"c_r": float(rng.uniform(1e-6, 5e-6)), "w": float(rng.uniform(3e-3, 9e-3)),
                         "lap_s1": float(rng.uniform(-2e-6, 2e-6)),
                         "lap_2r": float(rng.uniform(-2e-6, 2e-6)),
                         "clk": float(rng.uniform(0.0, 1e-12))}
        changes["fluid"].update(rho=float(rng.uniform(800.0, 900.0)),
                                mu=float(rng.uniform(0.01, 0.04)))
        changes["ehsv"]["xs_bias"] = float(rng.uniform(-5e-6, 5e-6))
        changes["supply"] = {"pr": float(rng.uniform(0.0, 5e5))}
    return sc.updated(**changes)


def test_the_paper_scenario_derives_bit_for_bit_for_c5q():
    sc = default_scenario()
    m = get_model("C5q")
    cf = _compiled(int(pack(m, sc, run_valve(m, sc))[LY.I.kind]))
    status, prm, st = _derive(cf, "C5q", sc, sc)
    assert status == 0
    assert np.array_equal(prm, pack(m, sc, run_valve(m, sc)))
    sc2 = sc.updated(jack={"mass": 12.0}, controller={"ga": 2.0})
    status, prm, st = _derive(cf, "C5q", sc, sc2)
    assert status == 0
    _check("C5q", sc2, prm, st)
    # the EHSV and dt unchanged: the export's discrete update (scipy's) is kept, so every
    # value is bit-identical
    assert np.array_equal(prm, pack(m, sc2, run_valve(m, sc2)))


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_derived_values_equal_pack_values_on_20_random_changes(model):
    sc = default_scenario()
    m = get_model(model)
    cf = _compiled(int(pack(m, sc, run_valve(m, sc))[LY.I.kind]))
    status, prm, st = _derive(cf, model, sc, sc)
    assert status == 0 and np.array_equal(prm, pack(m, sc, run_valve(m, sc)))
    for seed in range(20):
        sc2 = random_change(model, seed)
        status, prm, st = _derive(cf, model, sc, sc2)
        assert status == 0, (model, seed)
        _check(model, sc2, prm, st)


@pytest.mark.slow
def test_coil_and_lines_derive_as_pack_does():
    for model, change in (("C5q", {"coil": {"on": True}}), ("HF", {"line": {"l1": 0.5,
                                                                           "l2": 0.7}})):
        sc = default_scenario().updated(**change)
        m = get_model(model)
        cf = _compiled(int(pack(m, sc, run_valve(m, sc))[LY.I.kind]))
        extra = ({"coil": {"r20": 60.0, "temperature": 350.0, "v_max": 10.0}}
                 if "coil" in change else {"line": {"l1": 0.9, "l2": 0.6, "bore": 8e-3}})
        sc2 = sc.updated(jack={"mass": 20.0}, **extra)
        status, prm, st = _derive(cf, model, sc, sc2)
        assert status == 0
        _check(model, sc2, prm, st)
        if "line" in change:  # a line too short for dt: refused as pack refuses it
            bad = {"line": {"l1": 0.9, "l2": 0.3}}
            with pytest.raises(ParameterError, match="too coarse for the lines"):
                pack(m, sc.updated(**bad), run_valve(m, sc))
            status, *_ = _derive(cf, model, sc, sc.updated(**bad))
            assert status == D.LINE_DT


@pytest.mark.slow
def test_a_moved_rest_position_is_refused_where_the_rest_state_is_kept():
    """SQ's state at rest (its nested bisection) is the export's: a moved spool is refused."""
    sc = default_scenario()
    m = get_model("SQ")
    cf = _compiled(int(pack(m, sc, run_valve(m, sc))[LY.I.kind]))
    status, _p, _s = _derive(cf, "SQ", sc, sc.updated(ehsv={"xs_bias": 1e-6}))
    assert status == D.REST_MOVED


def test_the_tunable_list_names_table_parameters_only():
    rows = {n for n, *_ in D.input_rows(D.INPUT_NAMES)}
    assert rows == set(D.INPUT_NAMES)
    for model in MODELS:
        t = D.tunable(get_model(model), default_scenario())
        assert "jack.mass" in t and "controller.ga" in t and "numerics.dt" in t
        assert not any(n.startswith("oil.") for n in t)
        # the HF geometry is tunable where the model's own law reads it (HF)
        assert any(n.startswith("hf.") for n in t) == (model == "HF")


def _py(cond: str) -> str:
    """A generated C condition as Python (hex literals, !, &&, ||)."""
    import re

    cond = re.sub(r"\(([-+]?0x[0-9a-f.]+p[-+]\d+)\)", lambda m: repr(float.fromhex(m.group(1))),
                  cond)
    cond = cond.replace("sc->", "").replace("||", " or ").replace("&&", " and ")
    return re.sub(r"!(?!=)", " not ", cond)


@pytest.mark.parametrize("model, name, change", [
    ("C5q", "jack.fdj", {"jack": {"fdj": 400.0}}),
    ("C5q", "jack.v0", {"jack": {"v0": 1e-5}}),
    ("C5q", "ehsv.xs_stop", {"ehsv": {"xs_stop": 4e-4}}),
    ("C5q", "ehsv.w_sp", {"ehsv": {"w_sp": 2 * 0.6 * 2 * np.pi * 500 * 1.01}}),
    ("C5q", "jack.xj_max", {"jack": {"xj_max": 1e-3, "v0": 7e-5}}),
    ("HF", "fluid.p_cav", {"fluid": {"p_cav": 1e4}}),
    ("C5q", "supply.pr", {"supply": {"pr": -2e5}}),
    ("C5q", "jack.a2", {"jack": {"a2": 1.1e-3}}),
])
def test_consistency_rules_refuse_what_the_python_side_refuses(model, name, change):
    """Each C rule's condition holds exactly where the Python tables, the scenario or
    pack_values refuse (the rule named by the parameter it reports)."""
    m = get_model(model)
    sc = default_scenario()
    v = run_valve(m, sc)
    with pytest.raises(ParameterError):
        sc2 = sc.updated(**change)
        pack(m, sc2, run_valve(m, sc2))
    rules = [c for c, n, _w in D.consistency_rules(m, D.tunable(m, sc),
                                                  D.fixed_values(m, sc, v)) if n == name]
    assert len(rules) == 1, (name, rules)
    ok = {n.replace(".", "_"): x for n, x in zip(D.INPUT_NAMES, D.input_values(m, sc, v),
                                                 strict=True)}
    bad = dict(ok)
    for sec, kv in change.items():
        for k, x in kv.items():
            bad[f"{sec}_{k}"] = x
    cond = _py(rules[0])
    assert eval(cond, {}, bad), (name, cond)  # noqa: S307 - our own generated condition
    assert not eval(cond, {}, ok), (name, cond)  # noqa: S307


def _mutated_derivation(out):
    """Save pack_values and the compiled derivation of the C5q export with jack.mass changed
    (run in the package under test)."""
    import ctypes

    import numpy as np
    from numba import cfunc

    from servovalve.bench import default_scenario
    from servovalve.bench import layout as LY
    from servovalve.bench.run import initial_state, pack, run_valve
    from servovalve.native import derive as D
    from servovalve.valves.registry import get_model

    m = get_model("C5q")
    sc = default_scenario()
    sc2 = sc.updated(jack={"mass": 12.0, "cj": 1500.0})
    v = run_valve(m, sc)
    base = np.concatenate([pack(m, sc, v), initial_state(m, sc, v)])
    cf = cfunc(D._signature(), error_model="numpy", nopython=True)(
        D.derive_function(int(base[LY.I.kind])))
    u0 = np.array(D.input_values(m, sc, v))
    k = np.array(D.constant_values(m, sc, v))
    u = np.array(D.input_values(m, sc2, run_valve(m, sc2)))
    prm, st, w = np.zeros(LY.N_PRM), np.zeros(LY.N_STATE), np.zeros(68)

    def p(a):
        return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    assert cf.ctypes(p(u), p(u0), p(k), p(base), p(prm), p(st), p(w)) == 0
    np.savez(out, pack=pack(m, sc2, run_valve(m, sc2)), derived=prm)


@pytest.mark.slow
def test_one_source_a_mutated_derivation_changes_pack_and_the_export_alike(tmp_path):
    """A copy of the package with one coefficient of the jack's derivation changed (the viscous
    friction in ``den`` and ``inv_den`` scaled by 1.01 in ``bench.run.jack_packed``):
    ``pack_values`` and the export's compiled derivation both change, and still agree bit for
    bit."""
    import inspect
    import os
    import shutil
    import subprocess
    import sys
    import textwrap
    from pathlib import Path

    import servovalve

    pkg = Path(servovalve.__file__).resolve().parent
    dst = tmp_path / "src" / "servovalve"
    shutil.copytree(pkg, dst, ignore=shutil.ignore_patterns("__pycache__"))
    run = dst / "bench" / "run.py"
    text = run.read_text()
    old = "mass / dt + cj, 1.0 / (mass / dt + cj)"
    assert text.count(old) == 1
    run.write_text(text.replace(old, "mass / dt + 1.01 * cj, 1.0 / (mass / dt + 1.01 * cj)"))
    code = (textwrap.dedent(inspect.getsource(_mutated_derivation))
            + "\nimport sys\n_mutated_derivation(sys.argv[1])\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "src"),
           "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    env.pop("NUMBA_DISABLE_JIT", None)
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "mut")], env=env, check=True,
                   timeout=1200, cwd=tmp_path)
    _mutated_derivation(str(tmp_path / "ref"))
    mut, ref = np.load(tmp_path / "mut.npz"), np.load(tmp_path / "ref.npz")
    assert np.array_equal(ref["pack"], ref["derived"])
    assert np.array_equal(mut["pack"], mut["derived"])
    i = [LY.PARAM_NAMES.index("den"), LY.PARAM_NAMES.index("inv_den")]
    assert np.all(mut["pack"][i] != ref["pack"][i])
    assert np.all(mut["derived"][i] != ref["derived"][i])


_C_DERIVE = r"""#include <stdio.h>
#include <stdlib.h>
#include "{i}.h"
int main(int argc, char **argv)
{{
    FILE *f = fopen(argv[1], "rb"), *g;
    long n, k;
    {i}_scenario sc;
    {i}_params p;
    {i}_state s;
    double status;
    if (argc < 3 || !f || fread(&n, sizeof n, 1, f) != 1 || !(g = fopen(argv[2], "wb")))
        return 2;
    for (k = 0; k < n; ++k) {{
        if (fread(&sc, sizeof sc, 1, f) != 1)
            return 2;
        status = {i}_derive(&sc, &p, &s);
        fwrite(&status, sizeof status, 1, g);
        fwrite(&p, sizeof p, 1, g);
        fwrite(&s, sizeof s, 1, g);
    }}
    fclose(f);
    fclose(g);
    return 0;
}}
"""


@pytest.mark.slow
@pytest.mark.parametrize("model", ["C5q", "HF", "C3", "SQ"])
def test_the_c_derive_of_the_export_equals_pack_values(model, tmp_path):
    """The C export's own ``derive`` (the emitted object, called from C) gives pack_values and
    initial_state for the paper scenario and 20 seeded random changes (as the in-process
    compile above)."""
    import subprocess

    from servovalve.native import NO_COMPILER, find_c_compiler
    from servovalve.native.export import build_program, prepare, write_c

    if find_c_compiler() is None:
        pytest.skip(NO_COMPILER)
    sc = default_scenario()
    ex = prepare(model, sc)
    write_c(ex, tmp_path, ())
    exe = build_program(ex, tmp_path, "derive_harness", _C_DERIVE.format(i=ex.ident))
    m = get_model(model)
    scs = [sc] + [random_change(model, seed) for seed in range(20)]
    rows = []
    for s in scs:
        vals = dict(zip(D.INPUT_NAMES, D.input_values(m, s, run_valve(m, s)), strict=True))
        rows.append([vals[n] for n in ex.tunable])
    with open(tmp_path / "in.bin", "wb") as fh:
        fh.write(np.int64(len(rows)).tobytes())
        fh.write(np.array(rows, dtype=np.float64).tobytes())
    subprocess.run([str(exe), str(tmp_path / "in.bin"), str(tmp_path / "out.bin")], check=True)
    out = np.fromfile(tmp_path / "out.bin").reshape(len(rows), 1 + LY.N_PRM + LY.N_STATE)
    for s, row in zip(scs, out, strict=True):
        assert row[0] == 0
        _check(model, s, row[1:1 + LY.N_PRM], row[1 + LY.N_PRM:])
    assert np.array_equal(out[0, 1:1 + LY.N_PRM], pack(m, sc, run_valve(m, sc)))
