"""The compiled layout is declared once: packing, compiled reads by name and the cache key agree."""

from __future__ import annotations

import ast
import math
import os
import shutil

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from servovalve.bench import default_scenario
from servovalve.bench import layout as LY
from servovalve.bench.run import pack, pack_values, run_valve
from servovalve.valves import hf
from servovalve.valves.registry import get_model, model_names

_NAMES = LY.PARAM_NAMES


def _reader():
    # one compiled function reading every parameter by its name, as the kernels read it: the
    # body is generated because prm() needs each name as a literal
    body = "".join(f"    out[{i}] = prm(c, {n!r})\n" for i, n in enumerate(_NAMES))
    src = f"def read(c):\n    out = np.empty({len(_NAMES)})\n{body}    return out\n"
    ns = {"np": np, "prm": LY.prm}
    exec(src, ns)  # noqa: S102 - test-only code generation from the layout's own names
    return njit(ns["read"])


_READ = _reader()


@njit
def _read_all(p):
    return _READ(LY.consts(p))


@njit
def _read_all_lanes(w, k):
    # the same through a batch block's work-array address, lane k
    return _READ((w.ctypes.data, k))


def _scenario():
    # distinct values, so that two swapped entries cannot agree by chance
    return default_scenario().updated(jack={"mass": 12.5, "cj": 812.0, "fsj": 321.0,
                                            "fdj": 123.0}, numerics={"dt": 2e-5})


def test_names_are_unique_and_indices_contiguous():
    assert len(set(_NAMES)) == len(_NAMES) == LY.N_PRM
    assert list(LY.I) == list(range(LY.N_PRM))
    assert len(set(LY.STATES)) == LY.N_STATE and len(set(LY.SIGNALS)) == LY.N_SIG


def test_every_model_packs_every_parameter_by_name():
    sc = _scenario()
    for name in model_names():
        m = get_model(name)
        v = run_valve(m, sc)
        vals = pack_values(m, sc, v)
        assert set(vals) == set(_NAMES)
        prm = pack(m, sc, v)
        for n in _NAMES:
            assert prm[getattr(LY.I, n)] == float(vals[n]), n


def test_compiled_reads_by_name_return_the_packed_values():
    sc = _scenario()
    m = get_model("HF")
    v = run_valve(m, sc)
    prm = pack(m, sc, v)
    vals = pack_values(m, sc, v)
    got = _read_all(prm)
    for i, n in enumerate(_NAMES):
        assert got[i] == float(vals[n]), n
    # the values come from where they should (a permuted packing would break these)
    assert got[_NAMES.index("dt")] == 2e-5
    assert got[_NAMES.index("m_dt")] == 12.5 / 2e-5
    assert got[_NAMES.index("fsj")] == 321.0 and got[_NAMES.index("fdj")] == 123.0
    assert got[_NAMES.index("den")] == 12.5 / 2e-5 + 812.0  # cj enters through den only
    assert got[_NAMES.index("inv_den")] == 1.0 / (12.5 / 2e-5 + 812.0)


def test_lane_reads_match_the_lane_fastest_layout():
    rng = np.random.default_rng(1)
    w = rng.standard_normal(LY.N_PRM * LY.LANES)
    for k in (0, 5, LY.LANES - 1):
        got = _read_all_lanes(w, k)
        np.testing.assert_array_equal(got, w[np.arange(LY.N_PRM) * LY.LANES + k])


@settings(max_examples=300, deadline=None)
@given(h=st.floats(-2e-4, 6e-4), dp=st.floats(-4e7, 4e7),
       c_r=st.floats(1e-9, 1e-4), re_cr=st.floats(0.0, 100.0))
def test_bench_edge_law_equals_the_resistance_form(h, dp, c_r, re_cr):
    k_lam, k_t, k_l, c2 = hf.edge_constants(6e-3, c_r, 0.61, 850.0, 0.012, re_cr)
    q, g = hf.edge_qg(h, dp, k_lam, k_t, k_l, c2)
    rl, rt = hf.edge_resistances(h, k_lam, k_t, k_l, c2)
    q0, g0 = hf.edge_flow_conductance(dp, rl, rt)
    # the two forms are the same algebra; they differ by rounding only
    assert math.isclose(q, q0, rel_tol=1e-12, abs_tol=1e-300)
    assert math.isclose(g, g0, rel_tol=1e-12)



# ---- state and signal layouts: every load and store derived from the declaration --------------


def test_lane_and_batch_layouts_are_derived_from_the_declaration():
    assert LY.STEP_STATES == tuple(n for n in LY.STATES if n not in LY.PROFILE_STATES)
    assert LY.LANE_STATES == LY.STEP_STATES + LY.STATS
    assert LY.BATCH_SIGNALS == tuple(n for n in LY.SIGNALS if n != "t") + ("err",)
    assert set(LY.Z_STATES) <= set(LY.STEP_STATES) and len(LY.Z_STATES) == LY.N_Z
    # a signal is a step state of its name or an input of the step, nothing else
    assert set(LY.INPUTS) == {"t", "com", "fr", "psr"}
    assert set(LY.BATCH_INPUTS) == {"com", "fr", "psr", "err"}
    w = LY.W_SIZE - LY.OFF_B
    assert LY.OFF_S == LY.N_PRM * LY.LANES and w == len(LY.BATCH_SIGNALS) * LY.LANES


def _accessor_roundtrip(fields):
    """Store distinct values through accessors generated for the state order ``fields`` and
    read them back by name."""
    off = {n: i for i, n in enumerate(fields) if n in LY.STEP_STATES}
    load = LY.gen_load("load", off, False)
    store = LY.gen_store("store", off, False, ())
    lane_off = {n: 3 + i * 4 for i, n in enumerate(fields) if n in LY.STEP_STATES}
    load_lane = LY.gen_load("load_lane", lane_off, True)
    store_lane = LY.gen_store("store_lane", lane_off, True, ())

    @njit
    def run(a, w):
        s = load(a)
        store_lane(w, 2, s)
        s2 = load_lane(w, 2)
        b = np.zeros_like(a)
        store(b, s2)
        return s, b

    a = np.arange(len(fields), dtype=float) + 0.5
    s, b = run(a, np.zeros(4 * len(fields) + 8))
    return off, a, s, b


def test_generated_accessors_follow_any_state_order():
    """The accessors generated from a reversed state declaration read and write every field at
    the index of its name (the order is the declaration's business only)."""
    for fields in (LY.STATES, tuple(reversed(LY.STATES))):
        off, a, s, b = _accessor_roundtrip(fields)
        for n, i in off.items():
            assert getattr(s, n) == a[i] and b[i] == a[i], n
        assert all(b[i] == 0.0 for n, i in zip(fields, range(len(fields)), strict=True)
                   if n not in off)


def test_step_state_is_built_by_name():
    zl = tuple(100.0 + k for k in range(len(LY.LINE_STATES)))

    @njit
    def build(z, zl):
        return LY.step_state(i_thr=1.0, i_hys=2.0, current=3.0, qj=4.0, p2=5.0, p1=6.0, p12=7.0,
                             z=z, dxj=8.0, xj=9.0, xs=10.0, theta_dot=11.0, theta=12.0, zl=zl,
                             pj2=17.0, pj1=18.0)

    s = build((13.0, 14.0, 15.0, 16.0), zl)
    want = {"i_thr": 1.0, "i_hys": 2.0, "current": 3.0, "qj": 4.0, "p2": 5.0, "p1": 6.0,
            "p12": 7.0, "dxj": 8.0, "xj": 9.0, "xs": 10.0, "theta_dot": 11.0, "theta": 12.0,
            "z0": 13.0, "z1": 14.0, "z2": 15.0, "z3": 16.0, "pj2": 17.0, "pj1": 18.0,
            **dict(zip(LY.LINE_STATES, zl, strict=True))}
    assert set(want) == set(LY.STEP_STATES)
    assert all(getattr(s, n) == v for n, v in want.items())
    assert LY.slots.py_func(s) == (13.0, 14.0, 15.0, 16.0)
    assert LY.line_slots.py_func(s) == zl


def test_first_row_and_records_read_each_signal_from_its_state():
    """Consistency check by name (a hand-permuted store would fail it): the t = 0 row holds the
    initial state of each signal's name, and the last recorded row of a single run and of a
    batch lane the final state of that name."""
    from servovalve.bench import kernel as K
    from servovalve.bench.run import first_row, initial_state, profile_arrays

    sc = default_scenario().updated(numerics={"t_end": 0.02})
    m = get_model("HF")
    v = run_valve(m, sc)
    st0 = initial_state(m, sc, v)
    st0[:] = np.where(st0 == 0.0, np.arange(LY.N_STATE) + 0.25, st0)  # distinct values
    row = first_row(st0, sc)
    inputs = {"t": 0.0, "com": sc.com(0.0), "fr": sc.fr(0.0), "psr": sc.psr(0.0)}
    for n in LY.SIGNALS:
        assert row[getattr(LY.G, n)] == (inputs[n] if n in inputs else st0[getattr(LY.S, n)]), n
    prm = pack(m, sc, v)
    st = initial_state(m, sc, v)
    out = np.zeros((sc.n_steps + 1, LY.N_SIG))
    stats = np.zeros(LY.N_STATS)
    last = K.chunk_entry(m.strategy.kind, prm)(prm, *profile_arrays(sc), st, 0, sc.n_steps, 1,
                                                out, 1, stats) - 1
    assert last == sc.n_steps and stats[LY.T.status] == 0
    assert out[last, LY.G.t] == sc.n_steps * sc.numerics.dt
    for n in set(LY.SIGNALS) & set(LY.STATES):
        assert out[last, getattr(LY.G, n)] == st[getattr(LY.S, n)], n
    # the lanes: the record of every batch signal against the final states, by name
    prm2 = np.tile(prm, (3, 1))
    states = np.tile(initial_state(m, sc, v), (3, 1))
    sel = np.arange(len(LY.BATCH_SIGNALS), dtype=np.int64)
    rec = np.zeros((3, sc.n_steps + 1, sel.size))
    K.lanes_entry(m.strategy.kind, prm2)(K.LANES, prm2, *profile_arrays(sc), states, sc.n_steps,
                                         1, sel, rec, np.zeros((0, 4), dtype=np.int64),
                                         np.zeros(0), np.zeros((3, 0)), np.zeros((3, 4)))
    for n in LY.BATCH_SIGNALS:
        got = rec[0, -1, getattr(LY.B, n)]
        if n == "err":
            assert got == out[last, LY.G.com] - out[last, LY.G.xj]
        else:
            assert got == out[last, getattr(LY.G, n)], n
    assert np.array_equal(states[0], st)


# ---- a permuted declaration gives the same bits --------------------------------------------

_REVERSED = ("PARAMS", "PROFILE_STATES", "STATES", "SIGNALS")


def _reverse_declarations(src: str, names: tuple[str, ...] = _REVERSED) -> str:
    """``layout.py``'s source with the tuples ``names`` declared in reverse order."""
    raw = src.encode()
    starts = [0]
    for line in raw.splitlines(keepends=True):
        starts.append(starts[-1] + len(line))
    edits = []
    for node in ast.parse(src).body:
        if isinstance(node, ast.AnnAssign) and getattr(node.target, "id", None) in names:
            segs = [ast.get_source_segment(src, e) for e in node.value.elts]
            v = node.value
            edits.append((starts[v.lineno - 1] + v.col_offset,
                          starts[v.end_lineno - 1] + v.end_col_offset,
                          ("(" + ", ".join(reversed(segs)) + ",)").encode()))
    assert len(edits) == len(names)
    for a, b, text in sorted(edits, reverse=True):
        raw = raw[:a] + text + raw[b:]
    return raw.decode()


def _outcome(path: str) -> None:
    """Every observable of a C5q single run, a batch and the stepwise model, saved to ``path``
    by name (so that the file does not depend on any layout order)."""
    import warnings

    import numpy as np

    from servovalve.batch import BATCH_SIGNALS, simulate_batch
    from servovalve.bench import default_scenario, simulate
    from servovalve.bench import layout as LY
    from servovalve.model import EHAModel

    warnings.simplefilter("ignore")
    sc = default_scenario().updated(numerics={"t_end": 0.05})
    out = {}
    r = simulate("C5q", sc, record_dt=sc.numerics.dt)
    out.update({f"sim/{k}": v for k, v in r.signals.items()})
    b = simulate_batch([("C5q", sc.updated(jack={"mass": 9.0 + k})) for k in range(3)],
                       record=tuple(BATCH_SIGNALS), record_dt=1e-4)
    out.update({f"feat/{c}": b.features[c].to_numpy() for c in b.features.columns})
    for i, rec in enumerate(b.records):
        out.update({f"batch{i}/{k}": v for k, v in rec.items()})
    em = EHAModel("C5q", sc)
    x = em.initialize({"com": 0.01})
    for _ in range(3):
        x = em.next_state(x, {"com": 0.01, "fr": 500.0}, 1e-3)
    out.update({f"model/{k}": np.float64(v) for k, v in x.items()})
    lay = {"params": LY.PARAM_NAMES, "states": LY.STATES, "signals": LY.SIGNALS}
    np.savez(path, **out, **{f"layout/{k}": np.array(v) for k, v in lay.items()})


def test_reversed_declarations_give_bit_identical_results(tmp_path):
    """The permutation test, by construction: a copy of the package whose ``layout.py`` declares
    PARAMS, PROFILE_STATES, STATES and SIGNALS in reverse order (every state, signal and
    parameter at another index, the kernels generated from it and compiled afresh) gives the
    same bits as this layout for a single run, a batch (records, features) and the stepwise
    model. Every index the compiled code and the packing use is derived from the declaration,
    so its order cannot matter."""
    import inspect
    import subprocess
    import sys
    import textwrap
    from pathlib import Path

    import servovalve

    pkg = Path(servovalve.__file__).resolve().parent
    dst = tmp_path / "src" / "servovalve"
    shutil.copytree(pkg, dst, ignore=shutil.ignore_patterns("__pycache__"))
    lay = dst / "bench" / "layout.py"
    lay.write_text(_reverse_declarations(lay.read_text()))
    code = textwrap.dedent(inspect.getsource(_outcome)) + "\nimport sys\n_outcome(sys.argv[1])\n"
    # a cache of its own: the permuted kernels must neither meet nor displace the real ones
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "src"), "MPLBACKEND": "Agg",
           "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    env.pop("NUMBA_DISABLE_JIT", None)
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "rev.npz")], env=env, check=True,
                   timeout=1200, cwd=tmp_path)
    _outcome(str(tmp_path / "ref.npz"))
    rev, ref = np.load(tmp_path / "rev.npz"), np.load(tmp_path / "ref.npz")
    for k in ("params", "states", "signals"):  # the copy really was permuted
        a, b = list(ref[f"layout/{k}"]), list(rev[f"layout/{k}"])
        assert sorted(a) == sorted(b) and a != b, k
        # every field moved but the middle one and the formulation slots (their order is the
        # formulations' own: a group in STATES)
        moved = sum(x != y for x, y in zip(a, b, strict=True))
        assert moved >= len(a) - 1 - (LY.N_Z if k == "states" else 0), k
    keys = [k for k in ref.files if not k.startswith("layout/")]
    assert set(keys) == {k for k in rev.files if not k.startswith("layout/")}
    for k in keys:
        assert np.array_equal(ref[k], rev[k], equal_nan=True), k
