"""Constants kept on disk between processes (servovalve/_memo.py): the value read back is, bit
for bit, the value computed; a stale or broken file is never served."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from servovalve import _memo
from servovalve.bench import default_scenario
from servovalve.valves import hf as H


@pytest.fixture()
def memo_dir(tmp_path, monkeypatch):
    monkeypatch.setattr(_memo, "_folder", lambda: tmp_path)
    return tmp_path


def _counted(calls: list):
    @_memo.disk_memo("servovalve.valves.hf")
    def f(x: float, xs: tuple) -> tuple:
        calls.append(x)
        return (x / 3.0, math.sqrt(x), *(v * 0.1 for v in xs))
    return f


def test_a_value_read_back_is_the_value_computed(memo_dir):
    calls: list = []
    f = _counted(calls)
    want = (1.0 / 3.0, math.sqrt(1.0), 0.1 * 0.7, 5e-324 * 0.1)
    got = f(1.0, (0.7, 5e-324))
    assert got == want and calls == [1.0]
    assert f(1.0, (0.7, 5e-324)) == want and calls == [1.0]  # held in the process
    f.cache_clear()
    again = f(1.0, (0.7, 5e-324))  # read from the file
    assert calls == [1.0]
    assert [v.hex() for v in again] == [v.hex() for v in want]
    assert f.path().parent == memo_dir / "servovalve.valves.hf"
    # another function of the same name and module (another process): the same file
    g = _counted(calls)
    g.cache_clear()
    assert g(1.0, (0.7, 5e-324)) == want
    assert calls == [1.0]


def test_a_broken_file_is_ignored_and_rewritten(memo_dir):
    calls: list = []
    f = _counted(calls)
    f.path().parent.mkdir(parents=True)
    f.path().write_text("{not json")
    assert f(2.0, ()) == (2.0 / 3.0, math.sqrt(2.0))
    assert calls == [2.0]
    assert set(json.loads(f.path().read_text())) == {repr((2.0, ()))}
    f.path().write_text(json.dumps({repr((3.0, ())): "x"}))  # a malformed value
    f.cache_clear()
    assert f(3.0, ()) == (1.0, math.sqrt(3.0))
    assert calls == [2.0, 3.0]


def test_the_stamp_follows_the_sources_and_scipy(memo_dir):
    from servovalve._jit import source_stamp

    stamp = _memo._stamp("servovalve.valves.hf")
    assert stamp.startswith(source_stamp("servovalve.valves.hf") + "-scipy")
    assert _memo._stamp("servovalve.valves.hf") != _memo._stamp("servovalve.bench.kernel")


def test_a_full_file_keeps_the_values_in_the_process(memo_dir, monkeypatch):
    monkeypatch.setattr(_memo, "MAX_ENTRIES", 2)
    calls: list = []
    f = _counted(calls)
    for x in (1.0, 2.0, 3.0):
        f(x, ())
    assert len(json.loads(f.path().read_text())) == 2
    assert f(3.0, ()) == (1.0, math.sqrt(3.0)) and calls == [1.0, 2.0, 3.0]


def test_the_values_held_in_the_process_are_bounded(memo_dir, monkeypatch):
    monkeypatch.setattr(_memo, "MAX_HELD", 3)
    monkeypatch.setattr(_memo, "MAX_ENTRIES", 0)  # nothing on disk: every miss computes
    calls: list = []
    f = _counted(calls)
    for x in (1.0, 2.0, 3.0, 4.0, 4.0, 1.0):
        f(x, ())
    assert calls == [1.0, 2.0, 3.0, 4.0, 1.0]  # 1.0 was dropped for 4.0, 4.0 was held


def test_the_null_leakage_is_the_same_computed_or_read_back(memo_dir):
    sc = default_scenario()
    H._null_leakage.cache_clear()
    args = (H.hf_args(sc.hf, sc.fluid), float(sc.supply.pr), float(sc.supply.psr_nom))
    a = np.array(args[0])
    direct = H.leakage_peak(lambda x: H._edges_blocked_leak(x, args[2], a),
                            H.null_region_span(args[0]))
    first = H.null_leakage(sc.hf, sc.fluid, sc.supply)
    H._null_leakage.cache_clear()
    second = H.null_leakage(sc.hf, sc.fluid, sc.supply)
    H._null_leakage.cache_clear()
    assert first.hex() == direct.hex() == second.hex()
    assert Path(H._null_leakage.path()).is_file()


@pytest.mark.slow
def test_a_warm_valve_needs_no_scipy_optimize(tmp_path):
    # two processes on one empty cache (the leakage kernel compiles in the first): the second
    # reads the null leakage instead of searching for it
    code = ("import sys; from servovalve.bench import default_scenario; "
            "v = default_scenario().valve(); "
            "print(v.gains.ql.hex(), 'scipy.optimize' in sys.modules)")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, check=True).stdout.split() for _ in range(2)]
    assert out[0][0] == out[1][0]
    assert out[1][1] == "False"


def test_the_ehsv_update_is_the_same_computed_or_read_back(memo_dir):
    from scipy.linalg import expm

    from servovalve.bench import ehsv as E

    e = default_scenario().ehsv
    for order, dt in ((e.order, 1e-5), (e.order, 3e-4), (2.0 if e.order == 3.0 else 3.0, 1e-5)):
        ee = dataclasses.replace(e, order=order)
        a, b = E.ehsv_matrices(ee)
        m = np.zeros((4, 4))
        m[:3, :3] = a * dt
        m[:3, 3] = b * dt
        em = expm(m)  # the exact update as scipy gives it
        for _ in range(2):  # computed, then read back from the file
            E.ehsv_discrete.cache_clear()
            E._zoh.cache_clear()
            phi, gam = E.ehsv_discrete(ee, dt)
            assert [v.hex() for v in phi.ravel()] == [v.hex() for v in em[:3, :3].ravel()]
            assert [v.hex() for v in gam] == [v.hex() for v in em[:3, 3]]
            assert not phi.flags.writeable and not gam.flags.writeable
        assert Path(E._zoh.path()).is_file()
