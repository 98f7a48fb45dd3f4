"""The compiled layout is declared once: packing, compiled reads by name and the cache key agree."""

from __future__ import annotations

import math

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
    assert got[_NAMES.index("cj")] == 812.0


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

