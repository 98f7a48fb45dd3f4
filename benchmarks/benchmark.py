"""Speed benchmarks of servovalve: every figure of the speed goals in one run, printed and as JSON.

Run from the repository root (after ``pip install -e .``)::

    python benchmarks/benchmark.py                      # everything but the compile times
    python benchmarks/benchmark.py --json bench.json    # ... and write the results as JSON
    python benchmarks/benchmark.py --compile            # also first-run compile times (slow)
    python benchmarks/benchmark.py --quick              # few repeats, small batches (< 1 min)
    python benchmarks/benchmark.py --only bench,maps    # some sections only
    python benchmarks/benchmark.py --only bench --pin 1 # single runs pinned to CPU 1 (Linux)

What it measures (sections):

* ``bench``   -- single runs of the EHA bench, paper scenario, dt = 1e-5 s, one core, for every
  model of the registry: steps/s with the default recording (every 5e-5 s) and with recording as
  coarse as it gets (record_dt = t_end), and the cost of recording in percent;
* ``maps``    -- static-map points per second of every model (``ValveModel.steady_p12``);
* ``startup`` -- ``import servovalve`` in a fresh interpreter (minus ``python -c pass``, which is
  reported too) and the whole ``servovalve simulate --model C5q --no-plot`` process, warm cache;
* ``batch``   -- C5q lane kernel on two threads, 10 000 one-second C5q runs end to end through
  ``simulate_batch``, HF lanes on two threads;
* ``compile`` -- (``--compile`` only) first run of a model with an empty numba cache, minus the
  same run once the cache is filled.

Every timing is taken after a warm-up (compiled code loaded from numba's on-disk cache first, see
``warm_cache``), so no figure includes JIT compilation except the compile section. Each figure is
the best of N repeats; the spread over the repeats is printed and stored. The goals table at the
end compares the figures with the speed goals of the project (``GOALS``). This is a benchmark, not
a test: the machine may be shared, and one run's numbers are as noisy as the machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SCHEMA = "servovalve-benchmarks/1"
REPO = Path(__file__).resolve().parents[1]
SECTIONS = ("bench", "maps", "startup", "batch", "compile")
#: the registry's name for the high-fidelity model (its goals differ from the simplified ones)
HF_NAME = "HF"


@dataclass(frozen=True)
class Effort:
    """Repeats and sizes of one benchmark run (full or ``--quick``)."""

    bench_repeat: int         # repeats per process
    bench_processes: int      # fresh processes the single-run repeats are spread over
    maps_repeat: int
    maps_points: int          # points per simplified-model map call
    maps_points_hf: int       # points per HF map call (its static solve is iterative)
    import_repeat: int
    cli_repeat: int
    lanes_c5q_runs: int
    lanes_hf_runs: int
    lanes_repeat: int
    e2e_runs: int
    e2e_repeat: int


FULL = Effort(bench_repeat=4, bench_processes=3, maps_repeat=5, maps_points=5_000_000,
              maps_points_hf=200_000, import_repeat=10,
              cli_repeat=5, lanes_c5q_runs=10_000, lanes_hf_runs=640,
              lanes_repeat=3, e2e_runs=10_000, e2e_repeat=3)
QUICK = Effort(bench_repeat=3, bench_processes=1, maps_repeat=2, maps_points=500_000,
               maps_points_hf=20_000, import_repeat=3,
               cli_repeat=2, lanes_c5q_runs=512, lanes_hf_runs=64,
               lanes_repeat=1, e2e_runs=500, e2e_repeat=1)


# ---------------------------------------------------------------------------------------------
# the goals, declared once
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Goal:
    """One row of the speed goals: a figure taken from the results and its target.

    ``measure(results)`` returns ``(value or None, note)``; None means not measured in this run.
    """

    key: str
    what: str
    before: str                  # the figure when the goal was set, for context
    op: str                      # ">=" or "<="
    target: float
    unit: str
    measure: Callable[[dict], tuple[float | None, str]]


def _is_hf(name: str) -> bool:
    return name.upper() == HF_NAME


def _bench_rows(r: dict) -> dict:
    return (r.get("bench") or {}).get("models", {})


def _bench_simplified(r: dict) -> tuple[float | None, str]:
    rows = {m: v["record_default"]["best"] for m, v in _bench_rows(r).items() if not _is_hf(m)}
    if not rows:
        return None, ""
    worst = min(rows, key=rows.get)
    return rows[worst], f"slowest: {worst}"


def _bench_hf(r: dict) -> tuple[float | None, str]:
    row = _bench_rows(r).get(HF_NAME)
    return (row["record_default"]["best"], "") if row else (None, "")


def _record_cost(r: dict) -> tuple[float | None, str]:
    rows = {m: v["record_cost_pct"] for m, v in _bench_rows(r).items()}
    if not rows:
        return None, ""
    worst = max(rows, key=rows.get)
    return rows[worst], f"worst: {worst}"


def _import(r: dict) -> tuple[float | None, str]:
    s = r.get("startup")
    return (s["import_s"], "minus `python -c pass`") if s else (None, "")


def _cli(r: dict) -> tuple[float | None, str]:
    s = r.get("startup")
    return (s["cli_simulate_s"]["best"], "") if s else (None, "")


def _compile(r: dict) -> tuple[float | None, str]:
    rows = {m: v["first_run_s"] for m, v in ((r.get("compile") or {}).get("models")
                                              or {}).items()}
    if not rows:
        return None, "run with --compile"
    worst = max(rows, key=rows.get)
    if len(rows) == 1:
        return rows[worst], worst
    return rows[worst], f"worst of {', '.join(rows)}: {worst}"


def _demo(r: dict) -> tuple[float | None, str]:
    d = (r.get("compile") or {}).get("demo")
    if not d:
        return None, "run with --compile"
    return d["wall_s"], f"CPU {d['cpu_s']:.1f} s"


def _lanes(key: str, fallback: str) -> Callable[[dict], tuple[float | None, str]]:
    def measure(r: dict) -> tuple[float | None, str]:
        b = r.get("batch")
        if not b:
            return None, ""
        if b[key]["sample_steps_per_s"] is not None:
            return b[key]["sample_steps_per_s"], f"{b[key]['runs']} runs, {b['threads']} threads"
        # the internal lane-kernel call failed: use simulate_batch's compiled-call throughput
        return (b[fallback]["sample_steps_per_s"],
                f"lane kernel n/a; simulate_batch compiled calls, {b[fallback]['runs']} runs")
    return measure


def _e2e(r: dict) -> tuple[float | None, str]:
    b = r.get("batch")
    if not b:
        return None, ""
    e = b["c5q_end_to_end"]
    note = f"{b['threads']} threads"
    if e["runs"] != 10_000:
        note += f"; {e['runs']} runs scaled to 10 000"
    return e["total_s_per_10000"], note


GOALS: tuple[Goal, ...] = (
    Goal("bench_simplified", "bench, one core, dt 1e-5, paper scenario, default recording: every "
         "simplified model", "4.4-5.9e7", ">=", 7.5e7, "steps/s", _bench_simplified),
    Goal("bench_hf", "bench, HF", "1.4e7", ">=", 3.0e7, "steps/s", _bench_hf),
    Goal("record_cost", "recording every 5e-5 s vs none (throughput lost)", "up to 40", "<=",
         5.0, "%", _record_cost),
    Goal("import", "`import servovalve`", "0.87", "<=", 0.3, "s", _import),
    Goal("cli_simulate", "`servovalve simulate --model C5q --no-plot`, whole process, warm cache",
         "0.32-0.6", "<=", 0.3, "s", _cli),
    Goal("compile", "first `simulate` of any one model on a fresh install (cold cache), wall",
         "6.6 (C5q), 16.4 (HF)", "<=", 3.0, "s", _compile),
    Goal("demo", "`servovalve demo` on a fresh install (cold cache), wall", "42.7", "<=", 15.0,
         "s", _demo),
    Goal("batch_c5q_lanes", "batch C5q lane kernel, two cores", "2.47e8", ">=", 5e8,
         "sample-steps/s", _lanes("c5q_lanes", "c5q_end_to_end")),
    Goal("batch_c5q_10000", "batch C5q, 10 000 one-second runs, two cores, end to end through "
         "`simulate_batch`", "8.2", "<=", 3.5, "s", _e2e),
    Goal("batch_hf", "batch HF, two cores", "2.9e7", ">=", 5e7, "sample-steps/s",
         _lanes("hf_lanes", "hf_batch")),
)


def evaluate_goals(results: dict) -> list[dict]:
    """One row per goal: measured value, target, status ``pass`` / ``miss`` / ``n/a``."""
    rows = []
    for g in GOALS:
        value, note = g.measure(results)
        if value is None:
            status = "n/a"
        elif g.op == ">=":
            status = "pass" if value >= g.target else "miss"
        else:
            status = "pass" if value <= g.target else "miss"
        rows.append({"key": g.key, "what": g.what, "before": g.before, "op": g.op,
                     "goal": g.target, "unit": g.unit, "measured": value, "status": status,
                     "note": note})
    return rows


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------

def summary(samples: Sequence[float], higher_is_better: bool) -> dict:
    """Best, median and worst of repeated measurements; spread = |best - worst| / best [%]."""
    xs = [float(x) for x in samples]
    if not xs or not all(math.isfinite(x) and x > 0 for x in xs):
        raise RuntimeError(f"benchmark samples must be finite and positive, got {xs}")
    best, worst = (max(xs), min(xs)) if higher_is_better else (min(xs), max(xs))
    return {"best": best, "median": statistics.median(xs), "worst": worst,
            "spread_pct": abs(best - worst) / best * 100.0, "n": len(xs), "samples": xs}


def wall(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def run_quiet(cmd: Sequence[str], env: dict | None = None) -> str:
    """Run a subprocess; fail with its stderr if it fails; return its stdout."""
    p = subprocess.run(list(cmd), capture_output=True, text=True, env=env)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-2000:]}")
    return p.stdout


def model_list() -> list[str]:
    from servovalve.valves.registry import model_names

    return list(model_names())


def machine_info() -> dict:
    import numba

    import servovalve

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()

    def git(*args: str) -> str | None:
        try:
            p = subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True,
                               timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return p.stdout.strip() if p.returncode == 0 else None

    status = git("status", "--porcelain", "--untracked-files=no")
    return {
        "cpu_model": cpu,
        "logical_cores": os.cpu_count(),
        "usable_cores": usable,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "servovalve": servovalve.__version__,
        "servovalve_path": str(Path(servovalve.__file__).parent),
        "git_commit": git("rev-parse", "HEAD"),
        "git_dirty": None if status is None else bool(status),
        "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "numba_cache_dir": os.environ.get("NUMBA_CACHE_DIR"),
    }


WARM = """
from servovalve.batch import simulate_batch
from servovalve.bench import default_scenario, simulate
from servovalve import get_model
from servovalve.valves.registry import model_names
import numpy as np
s = default_scenario().updated(numerics={"t_end": 0.01})
for m in model_names():
    simulate(m, s)
    simulate(m, s, record_dt=s.numerics.t_end)
    simulate(m, s.updated(numerics={"fast_math": True}), record_dt=s.numerics.t_end)
    get_model(m).steady_p12(np.zeros(4), np.zeros(4), np.full(4, 20e6))
simulate_batch([(m, s) for m in model_names()])  # every lane-kernel kind
"""


def warm_cache() -> None:
    """Compile (or load) every kernel the harness uses in a subprocess, filling the disk cache.

    The timed code then loads its kernels from numba's on-disk cache, as a user's second run
    does. (A process that compiled a kernel itself has been seen running different machine code
    from one that loaded it: see docs/studies.md, "Throughput".)
    """
    run_quiet([sys.executable, "-c", WARM])


# ---------------------------------------------------------------------------------------------
# sections
# ---------------------------------------------------------------------------------------------

def bench_samples(models: Sequence[str], repeat: int) -> dict:
    """Raw steps/s samples of single runs in this process: default recording vs record_dt =
    t_end, and the latter in fast-math mode (``numerics.fast_math``), interleaved repeats."""
    from servovalve.bench import default_scenario, simulate

    sc = default_scenario()
    fast = sc.updated(numerics={"fast_math": True})
    valve = sc.valve()
    coarse = sc.numerics.t_end  # one recorded sample at the end: as close to "none" as it gets
    out = {}
    for name in models:
        def rate(record_dt: float | None, name: str = name, s=sc) -> float:
            r = simulate(name, s, record_dt=record_dt, valve=valve)
            if not r.wall_time > 0:
                raise RuntimeError(f"{name}: wall_time = {r.wall_time!r}")
            return r.n_steps / r.wall_time
        for _ in range(2):  # warm-up: loads the kernel, touches the buffers, wakes the core
            rate(None), rate(coarse), rate(coarse, s=fast)
        rec, norec, fnorec = [], [], []
        for _ in range(repeat):  # interleaved, so that a load change hits all alike
            rec.append(rate(None))
            norec.append(rate(coarse))
            fnorec.append(rate(coarse, s=fast))
        out[name] = {"record_default": rec, "record_none": norec, "fast_record_none": fnorec}
    return out


def measure_bench(models: Sequence[str], repeat: int, processes: int = 1,
                  pin: int | None = None) -> dict:
    """Steps/s of single runs, ``repeat`` interleaved repeats in each of ``processes`` fresh
    processes (each pinned to CPU ``pin`` if given: Linux only).

    Fresh processes because the rate of one process is not that of the next: on the
    development machine about one process in eight ran every repeat of a model 25-35 % slower
    than the others (same machine code, loaded from the cache). On a 2-vCPU AMD machine, pinning
    (``pin``) removed most of the slow processes. The best over processes is the machine's rate;
    ``process_best`` shows the spread between processes.
    """
    from servovalve.bench import default_scenario

    sc = default_scenario()
    code = ("import json, os, sys; sys.path.insert(0, sys.argv[1]); import benchmark as B; "
            "pin = int(sys.argv[4]); pin < 0 or os.sched_setaffinity(0, {pin}); "
            "print(json.dumps(B.bench_samples(sys.argv[2].split(','), int(sys.argv[3]))))")
    runs = [json.loads(run_quiet([sys.executable, "-c", code, str(Path(__file__).parent),
                                  ",".join(models), str(repeat),
                                  str(-1 if pin is None else pin)]).strip().splitlines()[-1])
            for _ in range(max(1, processes))]
    out = {}
    for name in models:
        rec = [x for r in runs for x in r[name]["record_default"]]
        norec = [x for r in runs for x in r[name]["record_none"]]
        a, b = summary(rec, True), summary(norec, True)
        fast = [x for r in runs for x in r[name]["fast_record_none"]]
        f = summary(fast, True)
        out[name] = {
            "record_default": a,
            "record_none": b,
            # throughput lost to recording every record_dt: 100 (1 - rate_rec / rate_none) [%]
            "record_cost_pct": (1.0 - a["best"] / b["best"]) * 100.0,
            "run_1s_ms": sc.n_steps / a["best"] * 1e3,
            # numerics.fast_math, recording as coarse as it gets: beside record_none
            "fast_record_none": f,
            "fast_speedup": f["best"] / b["best"],
            "process_best": [max(r[name]["record_default"]) for r in runs],
        }
    return {"scenario": sc.name, "dt": sc.numerics.dt, "t_end": sc.numerics.t_end,
            "n_steps": sc.n_steps, "record_dt_default": sc.numerics.record_dt,
            "record_dt_none": sc.numerics.t_end, "processes": max(1, processes), "pin": pin,
            "models": out}


def measure_maps(models: Sequence[str], effort: Effort) -> dict:
    """Static-map points/s of each model (random xS, QJ at PSR = 20 MPa), and HF with leakage."""
    from servovalve import Valve, get_model
    from servovalve.characteristics import make_valve

    valve = Valve()
    rng = np.random.default_rng(0)

    def rate(m, n: int, v) -> dict:
        xs = rng.uniform(-5.5e-4, 5.5e-4, n)
        qj = rng.uniform(-2.5e-4, 2.5e-4, n)
        psr = np.full(n, 20e6)
        m.steady_p12(xs, qj, psr, v)  # warm-up
        ts = [wall(lambda: m.steady_p12(xs, qj, psr, v)) for _ in range(effort.maps_repeat)]
        s = summary([n / t for t in ts], True)
        return {"points": n, "points_per_s": s}

    def points(name: str) -> int:
        # the port models (HF, SQ) solve each point; SQ's static map is numpy, not compiled
        if _is_hf(name):
            return effort.maps_points_hf
        if get_model(name).strategy.has_ports:
            return max(effort.maps_points_hf // 100, 200)
        return effort.maps_points

    out = {name: rate(get_model(name), points(name), valve) for name in models}
    extra = None
    if HF_NAME in models:
        # port-to-port leakage couples the two ports: a 2x2 static solve per point
        extra = rate(get_model(HF_NAME), max(effort.maps_points_hf // 2, 1000),
                     make_valve(clk=1e-12))
    return {"psr_pa": 20e6, "models": out, "hf_with_leakage": extra}


def cli_command() -> list[str]:
    exe = Path(sys.executable).with_name("servovalve")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "servovalve"]


def measure_startup(effort: Effort) -> dict:
    """Fresh-interpreter wall times: ``import servovalve`` and the whole ``simulate`` command."""
    py = sys.executable
    run_quiet([py, "-c", "import servovalve"])  # warm the OS file cache and bytecode
    t_pass, t_imp = [], []
    for _ in range(effort.import_repeat):
        t_pass.append(wall(lambda: run_quiet([py, "-c", "pass"])))
        t_imp.append(wall(lambda: run_quiet([py, "-c", "import servovalve"])))
    a, b = summary(t_pass, False), summary(t_imp, False)
    cmd = [*cli_command(), "simulate", "--model", "C5q", "--no-plot", "--force"]
    with tempfile.TemporaryDirectory() as d:
        full = [*cmd, "--out", d]
        run_quiet(full)  # warm cache
        # the command's first run with numba has its kernel's shared library built after it
        # ends (servovalve.native.warm): the timed runs are the warm runs that find it
        run_quiet([py, "-c", "from servovalve.native import warm; warm.wait_for_builds()"])
        t_cli = [wall(lambda: run_quiet(full)) for _ in range(effort.cli_repeat)]
        if not list(Path(d).glob("*.csv")):
            raise RuntimeError(f"{' '.join(full)} wrote no CSV file")
    return {"python_pass_s": a, "import_raw_s": b, "import_s": b["best"] - a["best"],
            "cli_command": [*cmd, "--out", "TMP"], "cli_simulate_s": summary(t_cli, False)}


COMPILE = """
import json, sys, time
t0 = time.perf_counter()
import servovalve
from servovalve.bench import simulate
t1 = time.perf_counter()
simulate(sys.argv[1])
t2 = time.perf_counter()
simulate(sys.argv[1])
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_s": t2 - t1, "second_s": t3 - t2}))
"""


def measure_compile(models: Sequence[str]) -> dict:
    """First run of each model on an empty user cache, as after a fresh installation, with the
    compiled code the package ships (what a new user meets) and without it (what an edited tree
    or other versions meet: everything compiles), and a cold ``servovalve demo``.

    Each model gets fresh cache folders, so what its first run compiles or loads (including
    whatever ``import servovalve`` does) is counted for it. ``first_run_s`` = import + first
    ``simulate`` in the cold process with the shipped code (wall); ``compile_s`` = the same
    without it minus the same once the cache is filled; ``in_process_s`` = first minus second
    ``simulate`` in the cold process without the shipped code. ``demo`` is the whole cold
    ``servovalve demo`` process with the shipped code (wall and CPU).
    """
    out: dict = {}
    for name in models:
        with tempfile.TemporaryDirectory(prefix="nbcache-cold-") as d:
            shipped = json.loads(run_quiet([sys.executable, "-c", COMPILE, name],
                                           {**os.environ, "NUMBA_CACHE_DIR": f"{d}/s"}))
            env = {**os.environ, "NUMBA_CACHE_DIR": f"{d}/c", "SERVOVALVE_SHIPPED": "0"}
            t0 = time.perf_counter()
            cold = json.loads(run_quiet([sys.executable, "-c", COMPILE, name], env))
            t_proc = time.perf_counter() - t0
            warm = json.loads(run_quiet([sys.executable, "-c", COMPILE, name], env))
        out[name] = {
            "first_run_s": shipped["import_s"] + shipped["first_s"],
            "compile_s": (cold["import_s"] + cold["first_s"]) - (warm["import_s"]
                                                                  + warm["first_s"]),
            "in_process_s": cold["first_s"] - cold["second_s"],
            "cold_process_s": t_proc,
            "shipped": shipped,
            "cold": cold,
            "warm_cache": warm,
        }
    with tempfile.TemporaryDirectory(prefix="nbcache-demo-") as d:
        env = {**os.environ, "NUMBA_CACHE_DIR": f"{d}/cache", "MPLBACKEND": "Agg"}
        c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        run_quiet([sys.executable, "-m", "servovalve", "demo", "--out", f"{d}/demo"], env)
        wall_s = time.perf_counter() - t0
        c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
    return {"models": out, "demo": {"wall_s": wall_s, "cpu_s": cpu}}


def lane_kernel_rate(model: str, n: int, threads: int, repeat: int) -> dict:
    """Sample-steps/s of the compiled lane kernel alone: n default-scenario runs, two features.

    INTERNAL API: this is the one place that calls the kernel internals (``bench.kernel``
    ``lanes_entry``, ``LANES``, ``B``, ``FEATURE_OPS``, ``N_STATS``; ``bench.layout.I``;
    ``bench.run`` ``pack``, ``initial_state``, ``profile_arrays``, ``run_valve``). Adapt it when
    they change; until then the caller reports "n/a" and falls back to ``simulate_batch``'s
    compiled-call throughput.
    The runs differ in dry friction (FSJ 300-600 N, FDJ 200-400 N) so that lanes do not all
    follow one trajectory; nothing is recorded.
    """
    import numba

    from servovalve import get_model
    from servovalve.bench import default_scenario
    from servovalve.bench import kernel as K
    from servovalve.bench.layout import I
    from servovalve.bench.run import initial_state, pack, profile_arrays, run_valve

    sc = default_scenario()
    m = get_model(model)
    v = run_valve(m, sc)
    prm2 = np.tile(pack(m, sc, v), (n, 1))
    prm2[:, I.fsj] = np.linspace(300.0, 600.0, n)
    prm2[:, I.fdj] = np.linspace(200.0, 400.0, n)
    st0 = np.tile(initial_state(m, sc, v), (n, 1))
    profs = profile_arrays(sc)
    ops = K.FEATURE_OPS
    fspec = np.array([[K.B.err, ops.index("sumsq"), 0, sc.n_steps],
                      [K.B.p12, ops.index("maxabs"), 0, sc.n_steps]], dtype=np.int64)
    run = K.lanes_entry(int(prm2[0, I.kind]), prm2)  # the entry simulate_batch takes

    def once(rows: int) -> float:
        states = st0[:rows].copy()
        facc = np.zeros((rows, 2))
        status = np.zeros((rows, K.N_STATS))
        t0 = time.perf_counter()
        run(K.LANES, np.ascontiguousarray(prm2[:rows]), *profs, states, sc.n_steps, sc.n_steps,
            np.zeros(0, dtype=np.int64), np.zeros((rows, 1, 0)), fspec, np.zeros(2), facc,
            status)
        t = time.perf_counter() - t0
        if not (status[:, 0] == 0).all():
            raise RuntimeError(f"{model}: a lane run failed (status {status[:, 0].max()})")
        return t

    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        once(min(n, K.LANES))  # warm-up
        ts = [once(n) for _ in range(repeat)]
    finally:
        numba.set_num_threads(before)
    best = min(ts)
    return {"runs": n, "seconds": best, "sample_steps_per_s": n * sc.n_steps / best,
            "spread_pct": (max(ts) - best) / best * 100.0, "n": len(ts), "error": None}


def lanes_or_na(model: str, n: int, threads: int, repeat: int) -> dict:
    try:
        return lane_kernel_rate(model, n, threads, repeat)
    except Exception as e:  # noqa: BLE001 -- internal API changed: report n/a, don't stop
        return {"runs": n, "seconds": None, "sample_steps_per_s": None, "spread_pct": None,
                "n": 0, "error": f"{type(e).__name__}: {e}"}


def measure_batch(effort: Effort) -> dict:
    """Lane kernel (C5q, HF), C5q end to end through simulate_batch, HF through simulate_batch."""
    import numba

    from servovalve.batch import simulate_batch
    from servovalve.bench import default_scenario

    threads = min(2, numba.config.NUMBA_NUM_THREADS)
    sc = default_scenario()

    def runs(model: str, n: int) -> list:
        return [(model, sc.updated(jack={"fsj": 300.0 + 0.03 * i, "fdj": 200.0}))
                for i in range(n)]

    simulate_batch(runs("C5q", 32), threads=threads)  # warm-up (kernel load, valve caches)
    simulate_batch(runs("HF", 16), threads=threads)
    out: dict = {"threads": threads}
    out["c5q_lanes"] = lanes_or_na("C5q", effort.lanes_c5q_runs, threads, effort.lanes_repeat)
    out["hf_lanes"] = lanes_or_na("HF", effort.lanes_hf_runs, threads, effort.lanes_repeat)

    # end to end, as a user does it: build n validated scenarios, then one simulate_batch call
    best = None
    for _ in range(effort.e2e_repeat):
        t0 = time.perf_counter()
        rr = runs("C5q", effort.e2e_runs)
        t1 = time.perf_counter()
        b = simulate_batch(rr, threads=threads)
        t2 = time.perf_counter()
        if not b.ok.all():
            raise RuntimeError("simulate_batch: some C5q runs failed")
        if best is None or t2 - t0 < best["total_s"]:
            best = {"runs": effort.e2e_runs, "prepare_s": t1 - t0, "kernel_s": b.wall_time,
                    "total_s": t2 - t0, "sample_steps_per_s": b.throughput}
    best["total_s_per_10000"] = best["total_s"] * 10_000 / best["runs"]
    best["n"] = effort.e2e_repeat
    out["c5q_end_to_end"] = best

    b = simulate_batch(runs("HF", effort.lanes_hf_runs), threads=threads)
    if not b.ok.all():
        raise RuntimeError("simulate_batch: some HF runs failed")
    out["hf_batch"] = {"runs": effort.lanes_hf_runs, "kernel_s": b.wall_time,
                       "sample_steps_per_s": b.throughput}
    return out


# ---------------------------------------------------------------------------------------------
# output
# ---------------------------------------------------------------------------------------------

def _fmt(x: float | None, unit: str = "") -> str:
    """A measured value: seconds and percent to 0.01, rates to 3 significant digits."""
    if x is None:
        return "n/a"
    if unit in ("s", "%"):
        return f"{x:.2f}" if abs(x) < 100 else f"{x:.0f}"
    return f"{x:.3g}"


def print_report(r: dict) -> None:
    m = r["machine"]
    print(f"servovalve {m['servovalve']} @ {(m['git_commit'] or '?')[:10]}"
          f"{' (dirty)' if m['git_dirty'] else ''}, {m['date_utc']}")
    print(f"{m['cpu_model']}, {m['usable_cores']}/{m['logical_cores']} cores; Python "
          f"{m['python']}, numpy {m['numpy']}, numba {m['numba']}"
          f"{'; QUICK mode' if r['quick'] else ''}")
    bench, maps = r.get("bench"), r.get("maps")
    if bench or maps:
        names = list((bench or maps)["models"])
        print()
        if bench:
            print(f"single runs, one core: {bench['scenario']} scenario, {bench['n_steps']} steps "
                  f"of {bench['dt']:g} s; best of {r['effort']['bench_repeat']} repeats in each "
                  f"of {bench.get('processes', 1)} processes (spread)")
        head = f"  {'model':7s}"
        if bench:
            head += (f" {'rec ' + format(bench['record_dt_default'], 'g') + ' s':>18s}"
                     f" {'rec none':>18s} {'rec cost':>8s} {'1-s run':>8s}"
                     f" {'fast math, rec none':>26s}")
        if maps:
            head += f" {'map points/s':>18s}"
        print(head)
        for n in names:
            line = f"  {n:7s}"
            if bench:
                b = bench["models"][n]
                a, c = b["record_default"], b["record_none"]
                line += (f" {a['best']:9.3g} st/s ±{a['spread_pct']:2.0f}%"
                         f" {c['best']:9.3g} st/s ±{c['spread_pct']:2.0f}%"
                         f" {b['record_cost_pct']:+7.1f}% {b['run_1s_ms']:6.2f}ms")
                f = b.get("fast_record_none")
                if f:
                    line += (f" {f['best']:9.3g} st/s ±{f['spread_pct']:2.0f}%"
                             f" x{b['fast_speedup']:.2f}")
            if maps:
                p = maps["models"][n]["points_per_s"]
                line += f" {p['best']:11.3g} ±{p['spread_pct']:2.0f}%"
            print(line)
        if maps and maps["hf_with_leakage"]:
            p = maps["hf_with_leakage"]["points_per_s"]
            print(f"  HF map with port-to-port leakage (coupled 2x2 static solve): "
                  f"{p['best']:.3g} points/s")
    s = r.get("startup")
    if s:
        print()
        print("start-up (fresh interpreter, best of N):")
        print(f"  python -c pass                    {s['python_pass_s']['best']:6.3f} s")
        print(f"  import servovalve (minus pass)    {s['import_s']:6.3f} s "
              f"(raw {s['import_raw_s']['best']:.3f} s)")
        c = s["cli_simulate_s"]
        print(f"  servovalve simulate --model C5q --no-plot, whole process, warm cache "
              f"{c['best']:6.2f} s (±{c['spread_pct']:.0f}%)")
    c = r.get("compile")
    if c:
        print()
        print("first run on an empty user cache: with the shipped code (import + first simulate, "
              "wall); without it, minus the same with the cache filled (compile):")
        for n, v in c["models"].items():
            print(f"  {n:7s} shipped {v['first_run_s']:6.2f} s   compile {v['compile_s']:6.1f} s"
                  f"  (in-process first - second simulate {v['in_process_s']:.1f} s; cold "
                  f"process {v['cold_process_s']:.1f} s)")
        d = c["demo"]
        print(f"  servovalve demo, cold cache, shipped code: {d['wall_s']:.1f} s wall, "
              f"{d['cpu_s']:.1f} s CPU")
    b = r.get("batch")
    if b:
        print()
        print(f"batches, {b['threads']} threads, default scenario (one sample-step = one run "
              "advanced one step):")
        for key, label in (("c5q_lanes", "C5q lane kernel"), ("hf_lanes", "HF  lane kernel")):
            x = b[key]
            if x["sample_steps_per_s"] is None:
                print(f"  {label}: n/a ({x['error']})")
            else:
                print(f"  {label} {x['runs']:6d} runs: {x['seconds']:7.3f} s "
                      f"{x['sample_steps_per_s']:9.3g} sample-steps/s")
        e = b["c5q_end_to_end"]
        print(f"  simulate_batch, {e['runs']} C5q scenarios: prepare {e['prepare_s']:.2f} s, "
              f"kernel {e['kernel_s']:.2f} s, total {e['total_s']:.2f} s "
              f"({e['total_s_per_10000']:.2f} s per 10 000; {e['sample_steps_per_s']:.3g} "
              "sample-steps/s in the compiled calls)")
        h = b["hf_batch"]
        print(f"  simulate_batch, {h['runs']} HF scenarios: kernel {h['kernel_s']:.2f} s, "
              f"{h['sample_steps_per_s']:.3g} sample-steps/s")
    print()
    print("speed goals:")
    w = max(len(g["what"]) for g in r["goals"])
    for g in r["goals"]:
        print(f"  {g['what']:{w}s} {_fmt(g['measured'], g['unit']):>9s} "
              f"{g['op']} {g['goal']:>6g} {g['unit']:14s} {g['status']:4s}"
              f"{'  (' + g['note'] + ')' if g['note'] else ''}")


def goals_markdown(r: dict) -> str:
    """The goals table in Markdown (for the README), with the machine it was measured on."""
    m = r["machine"]
    lines = [f"Measured with `python benchmarks/benchmark.py{' --quick' if r['quick'] else ''}` "
             f"on {m['cpu_model']} ({m['usable_cores']} cores), Python {m['python']}, numba "
             f"{m['numba']}, commit {(m['git_commit'] or '?')[:10]}, {m['date_utc'][:10]}.", "",
             "| what | goal | measured | |", "|---|---|---|---|"]
    for g in r["goals"]:
        meas = _fmt(g["measured"], g["unit"])
        if g["note"]:
            meas += f" ({g['note']})"
        lines.append(f"| {g['what']} | {g['op'].replace('>=', '≥').replace('<=', '≤')} "
                     f"{g['goal']:g} {g['unit']} | {meas} | {g['status']} |")
    return "\n".join(lines) + "\n"


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file in the same folder and ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def run(sections: Sequence[str], effort: Effort, quick: bool,
        compile_models: Sequence[str], pin: int | None = None) -> dict:
    models = model_list()
    results: dict = {"schema": SCHEMA, "quick": quick, "sections": list(sections),
                     "machine": machine_info(), "effort": dataclasses.asdict(effort),
                     "models": models}
    if set(sections) & {"bench", "maps", "batch"}:
        warm_cache()
    if "bench" in sections:
        results["bench"] = measure_bench(models, effort.bench_repeat, effort.bench_processes,
                                         pin)
    if "maps" in sections:
        results["maps"] = measure_maps(models, effort)
    if "startup" in sections:
        results["startup"] = measure_startup(effort)
    if "batch" in sections:
        results["batch"] = measure_batch(effort)
    if "compile" in sections:
        results["compile"] = measure_compile(compile_models)
    results["goals"] = evaluate_goals(results)
    return results


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", type=Path, metavar="PATH", help="write the results here (JSON)")
    ap.add_argument("--markdown", type=Path, metavar="PATH",
                    help="write the goals table here (Markdown, for the README)")
    ap.add_argument("--quick", action="store_true", help="few repeats, small batches")
    ap.add_argument("--compile", action="store_true",
                    help="also measure first-run compile times (slow: an empty cache per model)")
    ap.add_argument("--compile-models", default=f"C5q,{HF_NAME}", metavar="NAMES",
                    help="models for --compile, comma-separated, or 'all' [default: C5q,HF]")
    ap.add_argument("--only", metavar="SECTIONS",
                    help=f"comma-separated subset of {','.join(SECTIONS)}")
    ap.add_argument("--pin", type=int, metavar="CPU",
                    help="pin the single-run processes (section bench) to this CPU (Linux): "
                         "steadier figures on a virtual machine")
    # the flags of the earlier script, still quoted in docs: shorthands for --only
    for flag, section in (("--bench", "bench"), ("--maps", "maps"), ("--cold", "startup")):
        ap.add_argument(flag, action="append_const", const=section, dest="legacy",
                        help=f"same as --only {section}")
    a = ap.parse_args(argv)
    if a.legacy:
        a.only = ",".join([*(a.only.split(",") if a.only else []), *a.legacy])
    if a.only:
        sections = [s.strip() for s in a.only.split(",") if s.strip()]
        bad = sorted(set(sections) - set(SECTIONS))
        if bad:
            ap.error(f"unknown section(s) {', '.join(bad)}; choose from {', '.join(SECTIONS)}")
    else:
        sections = [s for s in SECTIONS if s != "compile" or a.compile]
    if a.compile and "compile" not in sections:
        sections.append("compile")
    models = model_list()
    if a.compile_models.strip().lower() == "all":
        compile_models = models
    else:
        from servovalve import get_model

        try:
            compile_models = [get_model(n.strip()).name for n in a.compile_models.split(",")
                              if n.strip()]
        except Exception as e:  # noqa: BLE001 -- the registry's message names the model
            ap.error(f"--compile-models: {e}")
    if a.pin is not None:
        if not hasattr(os, "sched_setaffinity"):
            ap.error("--pin needs os.sched_setaffinity (Linux)")
        if a.pin not in os.sched_getaffinity(0):
            ap.error(f"--pin {a.pin}: not one of this process's CPUs "
                     f"{sorted(os.sched_getaffinity(0))}")
    results = run(sections, QUICK if a.quick else FULL, a.quick, compile_models, a.pin)
    print_report(results)
    if a.json:
        write_atomic(a.json, json.dumps(results, indent=1, allow_nan=False) + "\n")
        print(f"\nwrote {a.json}")
    if a.markdown:
        write_atomic(a.markdown, goals_markdown(results))
        print(f"wrote {a.markdown}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
