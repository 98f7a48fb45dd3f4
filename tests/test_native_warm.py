"""The single-run kernel as a shared library (servovalve/native/warm.py): the numba kernel's bits,
its status and the step check's; numba runs whatever has no usable library; nothing is built
when it is off."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

from servovalve.bench import default_scenario, simulate
from servovalve.bench import layout as LY
from servovalve.bench import run as R
from servovalve.bench.kernel import N_STATS, _plain, chunk_entry
from servovalve.native import find_c_compiler, warm
from servovalve.valves import get_model


@pytest.fixture()
def lib_dir(tmp_path, monkeypatch):
    monkeypatch.setattr(warm, "_folder", lambda: tmp_path)
    monkeypatch.setattr(warm, "_LOADED", {})
    monkeypatch.setattr(warm, "_WANTED", [])
    monkeypatch.setenv(warm.ENV, "1")
    monkeypatch.setattr(warm, "_IN_USE", True)
    return tmp_path


def _packed(model: str, sc):
    m = get_model(model)
    v = sc.valve()
    prm = R.pack(m, sc, v, "default")
    return m, v, prm, int(prm[LY.I.kind]), 0 if _plain(prm) else 1


def test_absent_unloadable_or_off_runs_numba(lib_dir, monkeypatch):
    _m, _v, _prm, kind, plays = _packed("C5q", default_scenario())
    assert warm.load_entry(kind, plays) is None  # absent
    assert warm.build_in_background(kind, plays) and warm._WANTED == [(kind, plays)]
    warm._WANTED.clear()
    path = warm.library_path(kind, plays)
    assert path.parent == lib_dir
    path.write_bytes(b"not a shared library")
    warm._LOADED.clear()
    assert warm.load_entry(kind, plays) is None  # unloadable: numba runs it
    assert not warm.build_in_background(kind, plays)  # it exists: nothing to build
    path.unlink()
    warm._marker(kind, plays, "failed").write_text("x")
    assert not warm.build_in_background(kind, plays)  # failed before: not retried
    monkeypatch.setenv(warm.ENV, "0")
    assert warm.load_entry(kind, plays) is None and not warm.build_in_background(kind, plays)
    assert not warm.in_use()
    assert warm.wait_for_builds(0.0)


def test_a_library_users_runs_keep_numba(lib_dir, monkeypatch):
    _m, _v, prm, kind, _plays = _packed("C5q", default_scenario())
    monkeypatch.setattr(warm, "_IN_USE", False)
    assert R.single_run_entry(kind, prm) is chunk_entry(kind, prm)
    assert warm._WANTED == []  # and nothing is asked to be built


def test_a_build_lock_is_taken_once(lib_dir):
    assert warm._claim(1, 0)
    assert not warm._claim(1, 0)  # another process is building it
    assert warm.pending() == [warm._marker(1, 0, "building")]
    assert not warm.wait_for_builds(0.0)


def _run_both(model: str, sc, n: int, p_abs: float | None = None):
    """(numba's, the library's) records, state, stats and next row of one run of ``n`` steps
    (``p_abs``: the guard's pressure limit instead of the run's)."""
    _m, v, prm, kind, plays = _packed(model, sc)
    if p_abs is not None:
        prm[LY.I.p_abs] = p_abs
    if warm.library_path(kind, plays).is_file() is False:
        assert warm.build(kind, plays) is not None
    native = warm.load_entry(kind, plays)
    assert native is not None and native.native
    st0 = R.initial_state(get_model(model), sc, v)
    profs = R.profile_arrays(sc)
    every = sc.rec_every
    out = []
    for entry in (chunk_entry(kind, prm), native):
        st, rec, stats = st0.copy(), np.full((n // every + 1, LY.N_SIG), np.nan), np.zeros(N_STATS)
        row = entry(prm, *profs, st, 0, 0, every, rec, 1, stats)  # the zero-step warm-up call
        row = entry(prm, *profs, st, 0, n // 2, every, rec, row, stats)
        row = entry(prm, *profs, st, n // 2, n, every, rec, row, stats)
        out.append((rec.tobytes(), st.tobytes(), stats.tobytes(), row))
    return out


@pytest.mark.slow
@pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")
@pytest.mark.parametrize("model, ehsv", [("C5q", {}), ("C5q", {"hysteresis": 0.02}),
                                         ("SQ", {})])
def test_the_library_gives_the_numba_kernels_bits(lib_dir, model, ehsv):
    sc = default_scenario()
    if ehsv:
        sc = sc.updated(ehsv=ehsv)
    a, b = _run_both(model, sc, sc.n_steps)
    assert a == b


@pytest.mark.slow
@pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")
def test_a_failing_run_reports_the_same_step_and_status(lib_dir):
    sc = default_scenario()
    # a guard limit the load pressure passes: the guard stops the run at that step
    a, b = _run_both("C5q", sc, sc.n_steps, p_abs=1e5)
    assert a == b
    stats = np.frombuffer(a[2])
    assert stats[LY.T.status] == 2 and 0 < stats[LY.T.n_fail] < sc.n_steps


@pytest.mark.slow
@pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")
def test_simulate_with_the_library_is_simulate_with_numba(lib_dir, monkeypatch):
    sc = default_scenario()
    _m, _v, _prm, kind, plays = _packed("C5q", sc)
    warm.build(kind, plays)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        runs = []
        for on in ("1", "0"):
            monkeypatch.setenv(warm.ENV, on)
            runs.append(simulate("C5q", sc))
    a, b = runs
    assert a.signals.keys() == b.signals.keys()
    assert all(a.signals[k].tobytes() == b.signals[k].tobytes() for k in a.signals)
    assert dict(a.status) == dict(b.status)  # the step check's estimate included
    assert a.status["step_error"] == b.status["step_error"]


@pytest.mark.slow
@pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")
def test_a_warm_simulate_initialises_no_numba_target(tmp_path):
    # the library built where the command looks for it (the user's cache, as a first run does)
    _m, _v, _prm, kind, plays = _packed("C5q", default_scenario())
    if not warm.library_path(kind, plays).is_file():
        warm.build(kind, plays)
    code = ("import gc, json, sys\n"
            "from numba.core.dispatcher import Dispatcher\n"
            "from servovalve.cli import main\n"
            "try:\n"
            f"    main(['simulate', '--model', 'C5q', '--no-plot', '--out', {str(tmp_path)!r}],\n"
            "         standalone_mode=False)\n"
            "except SystemExit:\n"
            "    pass\n"
            "print(json.dumps(sorted(d.py_func.__qualname__ for d in gc.get_objects()\n"
            "                        if isinstance(d, Dispatcher) and d.signatures)))\n")
    env = {**os.environ, warm.ENV: "1"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       check=True)
    assert json.loads(r.stdout.strip().splitlines()[-1]) == []
    assert (tmp_path / "c5q.csv").is_file()


def test_the_interpreted_scalars_pack_the_compiled_ones(monkeypatch):
    # packing a run and deriving its valve evaluate a few compiled scalars interpreted (so that
    # a warm run initialises no numba target): the packed vector and the state at rest are the
    # compiled ones bit for bit, for every model
    from servovalve import _jit
    from servovalve.valves.registry import model_names

    sc = default_scenario()

    def packed():
        out = {}
        for name in model_names():
            m = get_model(name)
            v = sc.valve(None)
            out[name] = (R.pack(m, sc, v, "default").tobytes(),
                         R.initial_state(m, sc, v).tobytes(), repr(v.gains.as_dict()))
        return out

    interpreted = packed()
    monkeypatch.setattr(_jit, "python_twin", lambda fn: fn)
    assert packed() == interpreted


def test_an_interpreted_scalar_refused_by_python_is_the_compiled_value():
    from servovalve._jit import python_twin
    from servovalve.valves.hf import edge_constants

    args = (1e-3, 0.0, 0.6, 850.0, 0.03, 10.0)  # no radial clearance: 1/0 in the laminar term
    assert [v.hex() for v in python_twin(edge_constants)(*args)] == \
        [float(v).hex() for v in edge_constants(*args)]
