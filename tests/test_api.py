"""The top-level API: every lazily exported name resolves to its module's object, and
``import servovalve`` stays light (no numba, no matplotlib, no pandas until a name is used)."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

import servovalve


@pytest.mark.parametrize("name", sorted(servovalve._LAZY))
def test_lazy_name_is_the_modules_object(name):
    mod = importlib.import_module(f"servovalve.{servovalve._LAZY[name]}")
    obj = getattr(servovalve, name)
    if name == servovalve._LAZY[name]:  # a function named like its subpackage: callable module
        assert callable(obj) and obj is mod
    else:
        assert obj is getattr(mod, name)
    assert name in servovalve.__all__


def test_bench_entry_points_are_top_level():
    from servovalve.bench import default_scenario, simulate

    assert servovalve.simulate is simulate
    assert servovalve.default_scenario is default_scenario


def test_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'simulat'"):
        servovalve.simulat  # noqa: B018


def test_import_is_light():
    code = ("import sys, servovalve\n"
            "heavy = [m for m in ('numba', 'matplotlib', 'pandas', 'scipy') if m in sys.modules]\n"
            "print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == ""


def test_a_signal_is_reached_by_its_name_its_kernel_column_or_its_file_column():
    import numpy as np

    from servovalve.bench.result import SIGNAL_INFO, Result

    sig = {k: np.full(3, float(i)) for i, k in enumerate(SIGNAL_INFO)}
    res = Result("C5q", "paper", sig, 1e-5, 2, 0.0)
    for name, (col, _unit, fcol, _doc) in SIGNAL_INFO.items():
        for alias in (name, name.lower(), col, fcol):
            assert res[alias] is sig[name], alias
    assert res.current is res.I and res.com is res.Com and res.i_a is res.I
    with pytest.raises(KeyError, match="no signal 'volts'"):
        res["volts"]
