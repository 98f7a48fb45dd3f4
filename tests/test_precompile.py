"""Cold kernels compile side by side in worker processes, into the on-disk cache."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from servovalve.bench.precompile import cold_kernels, compile_in_background
from servovalve.valves import parse_models


def test_a_warm_kernel_is_not_cold_and_nothing_is_started(paper_run):
    paper_run("C5q")  # compiled (or loaded) in this process
    models = parse_models("C5q")
    assert cold_kernels(models) == {}
    c = compile_in_background(models)
    assert c.models == []
    c.wait()  # a no-op


def test_no_workers_unless_asked(monkeypatch):
    # off by default and with one worker: the runs compile their kernels themselves
    for env in (None, "1"):
        if env is None:
            monkeypatch.delenv("SERVOVALVE_COMPILE_WORKERS", raising=False)
        else:
            monkeypatch.setenv("SERVOVALVE_COMPILE_WORKERS", env)
        c = compile_in_background(parse_models("C5q,HF,SQ"))
        assert c.models == [] and c._pool is None


_CHILD = """
import json, sys
from servovalve.bench.precompile import cold_kernels, compile_in_background
from servovalve.valves import parse_models
models = parse_models("C5q,C5,C3")
before = cold_kernels(models)
c = compile_in_background(models, workers=2)
started = c.models
c.wait()
print(json.dumps({"before": sorted(before.values()), "started": started,
                  "after": sorted(cold_kernels(models).values())}))
"""


def test_workers_fill_the_cache_of_every_cold_kernel(tmp_path):
    # an empty cache: C5q's kernel and the pressure formulation's (C5 and C3 share it) are cold;
    # two workers compile them, and the parent then finds both in the cache
    # (without the compiled code the package ships, which would serve both)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path), SERVOVALVE_SHIPPED="0")
    p = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, env=env,
                       timeout=900)
    assert p.returncode == 0, p.stderr[-2000:]
    r = json.loads(p.stdout.strip().splitlines()[-1])
    assert r["before"] == ["C5", "C5q"]
    assert sorted(r["started"]) == ["C5", "C5q"]
    assert r["after"] == []
