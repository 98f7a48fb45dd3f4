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
