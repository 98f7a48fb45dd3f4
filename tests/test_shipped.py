"""The compiled code shipped in the package (servovalve/_compiled, ``python -m
servovalve._shipped``): current, served on a cold cache, never to an edited tree, bit for bit
the code numba compiles for the host."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from servovalve import _jit, _shipped

SRC = Path(_jit.__file__).resolve().parent


def test_the_shipped_code_matches_the_sources():
    why = _shipped.check()
    assert not why, ("the compiled code shipped in servovalve/_compiled is stale; regenerate it "
                     "with `python -m servovalve._shipped` and commit it:\n" + "\n".join(why))


def test_the_shipped_code_serves_the_kernels_of_a_first_run():
    man = _shipped.manifest()
    kernel = man["modules"]["servovalve.bench.kernel"]
    files = list((_jit.shipped_root() / "servovalve.bench.kernel" / kernel["stamp"]).iterdir())
    assert any(f.name.startswith("kernel._chunk_entry") for f in files)
    assert man["cpu"] == _jit.SHIPPED_CPU and man["triple"] in _jit.SHIPPED_TRIPLES


def _needs_serving():
    """Skip unless the shipped code serves this interpreter (its versions and target)."""
    import llvmlite.binding as ll

    man = _shipped.manifest()
    if man["versions"] != _jit._VERSIONS or ll.get_process_triple() != man["triple"]:
        pytest.skip(f"the shipped code serves {man['versions']} on {man['triple']}, not this "
                    "interpreter (it compiles, as without shipped code)")


_PROBE = """
import json, os
from servovalve.bench import default_scenario, simulate
from servovalve.bench import kernel as K
from servovalve.bench.precompile import cold_kernels
from servovalve.valves import parse_models
models = parse_models(os.environ["PROBE_MODELS"])
cold = sorted(cold_kernels(models).values())
out = {"cold": cold}
if os.environ.get("PROBE_RUN"):
    sc = default_scenario().updated(numerics={"t_end": 0.05})
    seen = {}
    for m in models:
        r = simulate(m, sc)
        seen[m.name] = r.to_pandas(units=False).values.tolist()
    hits = sum(sum(e.stats.cache_hits.values()) for e in K.RUN_CHUNK_PLAIN.values())
    misses = sum(sum(e.stats.cache_misses.values()) for e in K.RUN_CHUNK_PLAIN.values())
    out.update(runs=seen, hits=hits, misses=misses)
print(json.dumps(out))
"""


def _probe(cache: Path, models: str, run: bool = False, shipped: bool = True,
           pythonpath: Path | None = None) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PROBE_MODELS=models,
               SERVOVALVE_SHIPPED="1" if shipped else "0")
    if run:
        env["PROBE_RUN"] = "1"
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    p = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                       timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_a_cold_cache_with_shipped_code_has_no_cold_kernel(tmp_path):
    _needs_serving()
    assert _probe(tmp_path / "a", "C5q,HF,SQ,C5")["cold"] == []
    # without the shipped code the same cache is cold (what the CLI announces as compiling)
    assert _probe(tmp_path / "b", "C5q,HF", shipped=False)["cold"] == ["C5q", "HF"]


@pytest.mark.slow
def test_a_source_edit_bypasses_the_shipped_code(tmp_path):
    _needs_serving()
    # the package as shipped, and a copy with one kernel source edited (a comment: the machine
    # code would be the same, but the stamp is not, and stale code must never be served)
    tree = tmp_path / "src" / "servovalve"
    shutil.copytree(SRC, tree, ignore=shutil.ignore_patterns("__pycache__"))
    same = _probe(tmp_path / "c0", "C5q", run=True, pythonpath=tree.parent)
    assert (same["cold"], same["hits"], same["misses"]) == ([], 1, 0)
    flow = tree / "formulations" / "flow.py"
    flow.write_text(flow.read_text() + "\n# an edit\n")
    assert _jit.source_stamp("servovalve.bench.kernel", tree) != _jit.source_stamp(
        "servovalve.bench.kernel", SRC)
    edited = _probe(tmp_path / "c1", "C5q", run=True, pythonpath=tree.parent)
    assert (edited["cold"], edited["hits"], edited["misses"]) == (["C5q"], 0, 1)
    assert edited["runs"] == same["runs"]


@pytest.mark.slow
def test_the_shipped_code_gives_the_bits_of_the_host_compiled_code(tmp_path):
    _needs_serving()
    # every kernel code the shipped code holds (the pressure laws, C5q, SQ, HF), each run from
    # the shipped code and compiled for this host from an empty cache
    models = "A,C3,C5q,SQ,HF"
    shipped = _probe(tmp_path / "s", models, run=True)
    host = _probe(tmp_path / "h", models, run=True, shipped=False)
    assert shipped["misses"] == 0 and host["hits"] == 0
    for m, ref in host["runs"].items():
        a, b = np.asarray(ref), np.asarray(shipped["runs"][m])
        assert a.shape == b.shape and np.array_equal(a, b), (m, np.max(np.abs(a - b)))
