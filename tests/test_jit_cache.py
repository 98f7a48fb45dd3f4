"""The compile cache: keyed per module on the sources its kernels can see, stored outside the
package, never stale. The sources are edited in copies of the package, never in place."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from servovalve import _jit

SRC = Path(_jit.__file__).resolve().parent


@pytest.fixture
def tree(tmp_path):
    """A copy of the servovalve package (``tmp_path/src/servovalve``)."""
    dst = tmp_path / "src" / "servovalve"
    shutil.copytree(SRC, dst, ignore=shutil.ignore_patterns("__pycache__"))
    return dst


def _kernel_modules(root: Path) -> list[str]:
    """Every module of the package that compiles something."""
    out = []
    for p in sorted(root.rglob("*.py")):
        text = p.read_text()
        if p.name != "_jit.py" and ("njit" in text or "vectorize" in text):
            out.append(_jit._module_name(str(SRC / p.relative_to(root))))
    assert "servovalve.bench.kernel" in out and "servovalve.valves.hf" in out
    return out


def _stamps(root: Path) -> dict[str, str]:
    return {m: _jit.source_stamp(m, root) for m in _kernel_modules(root)}


def _append(path: Path, text: str) -> None:
    path.write_text(path.read_text() + text)


@pytest.mark.parametrize("edited", ["cli/bench.py", "cli/__init__.py", "plotting.py",
                                    "compare.py"])
def test_an_edit_no_kernel_imports_changes_no_stamp(tree, edited):
    before = _stamps(tree)
    _append(tree / edited, '\n\nHELP_TEXT = "an edited help string"\n')
    assert _stamps(tree) == before
    mod = "servovalve." + edited[:-3].removesuffix("/__init__").replace("/", ".")
    assert _jit.source_stamp(mod, tree) != _jit.source_stamp(mod, SRC)


def test_an_edit_to_an_inlined_helper_changes_the_stamps_of_its_importers(tree):
    before = _stamps(tree)
    _append(tree / "valves" / "simplified.py", "\n\n# an edited helper\n")
    after = _stamps(tree)
    changed = {m for m in before if before[m] != after[m]}
    # the kernels that inline valves/simplified.py's helpers
    assert {"servovalve.valves.simplified", "servovalve.formulations.pressure",
            "servovalve.bench.kernel"} <= changed
    # modules that do not import it keep their compiled code (formulations.ports does: its rig
    # kernel reaches every formulation's edge law through the dispatch)
    assert not changed & {"servovalve.valves.hf", "servovalve.bench.jack",
                          "servovalve.bench.layout"}
    for m in changed:
        assert "servovalve.valves.simplified" in _jit.module_deps(m, tree)


def test_the_dispatch_depends_on_every_registered_formulation():
    from servovalve.formulations import FORMULATIONS

    deps = set(_jit.module_deps("servovalve.formulations.dispatch"))
    assert {f.module for f in FORMULATIONS.values()} <= deps
    kernel = set(_jit.module_deps("servovalve.bench.kernel"))
    assert {f.module for f in FORMULATIONS.values()} <= kernel
    assert "servovalve.cli" not in kernel and "servovalve.plotting" not in kernel


def test_relative_imports_are_resolved(tmp_path):
    pkg = tmp_path / "servovalve"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("def helper():\n    return 1\n")
    (pkg / "a.py").write_text("X = 1\n")
    (pkg / "b.py").write_text("Y = 'servovalve.a'\n")  # a module named by a string
    (pkg / "sub" / "c.py").write_text("Z = 3\n")
    (pkg / "sub" / "d.py").write_text(
        "from . import c\nfrom .. import a as _a\n\ndef f():\n    from ..b import Y\n")
    # a submodule imported from its package: the submodule, not the package's __init__
    assert _jit.module_imports("servovalve.sub.d", pkg) == {
        "servovalve.sub.c", "servovalve.a", "servovalve.b"}
    # a name the package's __init__ defines: the __init__
    (pkg / "sub" / "e.py").write_text("from . import helper\n")
    assert _jit.module_imports("servovalve.sub.e", pkg) == {"servovalve.sub"}
    assert "servovalve.a" in _jit.module_deps("servovalve.b", pkg)


def test_the_stamp_covers_the_versions(monkeypatch):
    s0 = _jit.source_stamp("servovalve.bench.jack")
    monkeypatch.setattr(_jit, "_VERSIONS", _jit._VERSIONS + "; numba 0.0")
    assert _jit.source_stamp("servovalve.bench.jack") != s0


def test_the_cache_is_outside_the_package_and_honours_numba_cache_dir(tmp_path, monkeypatch):
    from numba.core import config
    from platformdirs import user_cache_dir

    from servovalve.bench import jack

    monkeypatch.setattr(config, "CACHE_DIR", "")
    root = _jit.cache_root()
    assert root.is_relative_to(Path(user_cache_dir("servovalve", appauthor=False)))
    assert not root.resolve().is_relative_to(SRC)
    monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path))
    assert _jit.cache_root() == tmp_path / "servovalve"
    # a compiled function of the package is cached under its module's stamp
    disp = next(v for v in vars(jack).values() if hasattr(v, "_cache") and v._cache)
    path = Path(disp._cache.cache_path)
    assert path.name == _jit.source_stamp("servovalve.bench.jack")
    assert path.parent.name == "servovalve.bench.jack"
    assert not path.resolve().is_relative_to(SRC)


def test_old_stamps_are_pruned(tmp_path):
    mod = tmp_path / "servovalve.x"
    old = time.time() - 2 * _jit.KEEP_RECENT
    dirs = []
    for i in range(_jit.KEEP + 3):
        d = mod / f"stamp{i}"
        d.mkdir(parents=True)
        os.utime(d, (old + i, old + i))
        dirs.append(d)
    recent = mod / "recent"
    recent.mkdir()
    current = mod / "current"
    current.mkdir()
    _jit._prune(mod, current)
    left = {d.name for d in mod.iterdir()}
    # the one in use, the ones used recently, and the KEEP - 1 newest others
    assert left == {"current", "recent", *(d.name for d in dirs[-(_jit.KEEP - 2):])}


def test_run_time_formulations_from_outside_are_keyed_on_their_source(tmp_path, monkeypatch):
    from numba.core import types

    from servovalve import formulations

    toy = tmp_path / "toy_formulation.py"
    toy.write_text("X = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    import toy_formulation  # noqa: F401

    monkeypatch.setitem(formulations.FORMULATIONS, "toy", SimpleNamespace(
        name="toy", module="toy_formulation", kind=97,
        schemes=(("implicit", 97, "finish", "MAXIT"),)))
    sig_toy = (types.IntegerLiteral(97), types.float64)
    sig_pkg = (types.IntegerLiteral(0), types.float64)
    k0 = _jit._external_key(sig_toy)
    assert k0 and k0[0][0] == "toy_formulation"
    assert _jit._external_key(sig_pkg) == ()
    toy.write_text("X = 2\n")
    assert _jit._external_key(sig_toy) != k0

    def entry_of(kind):
        return lambda x: kind + x  # an entry point holds its kernel code in its closure

    k1 = _jit._external_key((types.float64,), entry_of(97))
    assert k1 and k1[0][0] == "toy_formulation"
    assert _jit._external_key((types.float64,), entry_of(0)) == ()
    monkeypatch.delitem(sys.modules, "toy_formulation")
    assert _jit._external_key(sig_toy) is None  # no source to key on: not cached


_PROBE = """
import json, sys
from servovalve.zz_probe import f
v = f(2.0)
print(json.dumps({"value": v, "hits": sum(f.stats.cache_hits.values()),
                  "misses": sum(f.stats.cache_misses.values()), "path": f._cache.cache_path}))
"""


def _probe(tree: Path, cache: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree.parent), NUMBA_CACHE_DIR=str(cache))
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                         timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_kernel_is_reused_across_unrelated_edits_and_never_stale(tree, tmp_path):
    (tree / "zz_helper.py").write_text(textwrap.dedent("""
        from ._jit import njit

        @njit(cache=True, inline="always")
        def scale(x):
            return 2.0 * x
    """))
    (tree / "zz_probe.py").write_text(textwrap.dedent("""
        from ._jit import njit
        from .zz_helper import scale

        @njit(cache=True)
        def f(x):
            return scale(x) + 1.0
    """))
    cache = tmp_path / "cache"
    first = _probe(tree, cache)
    assert (first["value"], first["misses"], first["hits"]) == (5.0, 1, 0)
    assert Path(first["path"]).is_relative_to(cache)
    assert _probe(tree, cache)["hits"] == 1
    _append(tree / "cli" / "bench.py", "\n# an edit no kernel imports\n")
    assert _probe(tree, cache)["hits"] == 1
    # the helper is inlined from another file: numba's own cache would serve 5.0 here
    helper = tree / "zz_helper.py"
    helper.write_text(helper.read_text().replace("2.0 * x", "3.0 * x"))
    edited = _probe(tree, cache)
    assert (edited["value"], edited["misses"], edited["hits"]) == (7.0, 1, 0)
    assert edited["path"] != first["path"]
