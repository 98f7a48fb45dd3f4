"""The EHA bench against Hopsan, side by side: speed per model and accuracy per cost.

Needs a ``hopsancli`` built from Hopsan's public source (docs/findings.md, "Cost against
Hopsan", says how it was built); found through ``SERVOVALVE_HOPSANCLI`` or on ``PATH``. Without
one the script says so and exits 0 (skipped). Run from the repository root::

    python benchmarks/peer_hopsan.py                       # speed + accuracy, ~1 min
    python benchmarks/peer_hopsan.py --pin 0 --rounds 5    # both pinned to CPU 0
    python benchmarks/peer_hopsan.py --json peer.json --markdown peer.md

The Hopsan model is generated here from the paper's scenario (``default_scenario``): a
pressure source following the supply dip PSR(t) and a tank, Hopsan's 4/3 servovalve
(``Hydraulic43Valve``: turbulent orifices of width w = pi d, the spool a 2nd-order lag
saturated at xSmax), a double-acting cylinder (``HydraulicCylinderC``, end stops, viscous
friction CJ, the chamber volumes of the bench), a mass with Coulomb friction FSJ/FDJ
(``MechanicTranslationalMassWithCoulombFriction``), the load step FR and a proportional
controller xv = sat(GA xSmax/imax (Com - XJ), +-xSmax). It is Hopsan's own valve and
EHSV, not one of the paper's models: the speed ratio compares the cost of one step of two
simulators of the same bench; the accuracy table says how far each is from its own fine-step
solution and from servovalve's fine-step HF run.

**Speed**: steps/s of the simulation loop, by CPU time, in both: the CPU time of a 2-s run
minus that of the 1-s run of the same scenario (Hopsan: of the whole ``hopsancli`` process, so
that loading and initialising cancel out; servovalve: of the calling thread around
``simulate(..., step_check=False)``), at dt = 1e-5 s with minimal logging (Hopsan: 2 samples of
one variable; servovalve: recording as coarse as it gets); best of ``--rounds`` alternating
rounds, each round Hopsan first, then every model. The loop is what both simulators share:
``simulate``'s step check (by default it runs the scenario again at 2·dt, half the steps, to
estimate the step's error; Hopsan has none) is left out of the ratio and its cost is reported
beside it, as the CPU time of a default ``simulate`` (check on) over that of the same run with
the check off (1-s runs). CPU time, because on a shared machine a wall time counts
the time a process waited for a core. The wall-time figures (Hopsan's ``SimulationTime``,
servovalve's ``Result.wall_time``) are printed beside them, and the whole ``hopsancli`` process
(load, simulate, write a CSV of 8 signals) is timed too. Each model's fast-math run
(``numerics.fast_math = true``: the loop compiled with FMA contraction, results differ at the
rounding level) is timed in the same rounds, right after its exact one, as the row
"<model> (fast math)" (``--no-fast`` leaves them out).

**Accuracy per cost**: for dt in 1e-3, 5e-4, 1e-4 s, every model's and Hopsan's XJ(t) on a 1-ms
grid against servovalve's HF run at dt = 1e-6 s (max |error|), with the CPU time one simulated
second costs at that step (1/dt steps at the speed table's CPU-time rate);
Hopsan also against its own run at dt = 1e-6 s (its self-convergence, which excludes the model
difference).
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

REPO = Path(__file__).resolve().parent.parent
DTS = (1e-3, 5e-4, 1e-4)
DT_FINE = 1e-6
GRID = 1e-3  # comparison grid of the accuracy table [s]


def hopsancli() -> str | None:
    """Path of the ``hopsancli`` to use (``SERVOVALVE_HOPSANCLI``, else ``PATH``), or None."""
    env = os.environ.get("SERVOVALVE_HOPSANCLI")
    if env:
        return env if os.path.isfile(env) and os.access(env, os.X_OK) else None
    return shutil.which("hopsancli")


# ---- the model file ---------------------------------------------------------------------------

def _component(typename: str, name: str, params: dict[str, float]) -> str:
    ps = "".join(f'<parameter name={quoteattr(k)} value="{v!r}" type="double"/>'
                 for k, v in params.items())
    return (f'<component typename="{typename}" name="{name}"><parameters>{ps}</parameters>'
            f"</component>")


def model_xml(sc, dt: float, t_end: float) -> str:
    """The HMF text of the EHA of scenario ``sc`` in Hopsan (see the module docstring).

    Supported profiles: steps (``initial`` and ``steps``) of Com, FR and PSR.
    """
    j, e, f = sc.jack, sc.ehsv, sc.fluid
    half = j.xj_max
    comps: list[str] = []
    conns: list[tuple[str, str, str, str]] = []

    def steps(prefix: str, prof, offset: float = 0.0) -> tuple[str, str]:
        """A sum of SignalStep components giving profile ``prof`` (+ offset), the initial value
        in the first one's base; returns the (component, port) that carries it."""
        pts = _steps_of(prof)
        base = pts[0][1] + offset
        if len(pts) == 1:
            comps.append(_component("SignalConstant", f"{prefix}_0", {"y#Value": base}))
            return f"{prefix}_0", "y"
        acc = None
        prev = pts[0][1]
        for i, (t, v) in enumerate(pts[1:]):
            n = f"{prefix}_step{i}"
            comps.append(_component("SignalStep", n, {"y_0#Value": base if i == 0 else 0.0,
                                                      "y_A#Value": v - prev, "t_step#Value": t}))
            prev = v
            if acc is None:
                acc = n
                continue
            s = f"{prefix}_sum{i}"
            comps.append(_component("SignalAdd", s, {}))
            conns.extend([(acc, "out", s, "in1"), (n, "out", s, "in2")])
            acc = s
        return acc, "out"

    com = steps("com", sc.com)
    fr = steps("fr", sc.fr)
    psr = steps("psr", sc.psr, sc.supply.pr)
    comps += [
        _component("HydraulicPressureSourceC", "supply", {}),
        _component("HydraulicTankC", "tank", {"p": sc.supply.pr}),
        _component("Hydraulic43Valve", "valve", {
            "C_q#Value": sc.hf.cd, "rho#Value": f.rho, "d#Value": sc.hf.w / np.pi,
            "f_pa#Value": 1.0, "f_pb#Value": 1.0, "f_at#Value": 1.0, "f_bt#Value": 1.0,
            "x_pa#Value": -sc.hf.lap_s1, "x_pb#Value": -sc.hf.lap_s2,
            "x_at#Value": -sc.hf.lap_1r, "x_bt#Value": -sc.hf.lap_2r,
            "x_vmax#Value": e.xs_max, "omega_h": e.w_sp, "delta_h": 1.0}),
        # no offset: the cylinder's own end stops off (the mass's limits are the bench's),
        # so its position may run from -XJmax; with stroke XJmax its volumes are
        # V1 = V_1 + A1 XJ and V2 = V_2 + A2 (XJmax - XJ), the bench's V0 +- A XJ
        _component("HydraulicCylinderC", "jack", {
            "use_sl": 0.0, "A_1#Value": j.a1, "A_2#Value": j.a2, "s_l#Value": half,
            "V_1#Value": j.v0, "V_2#Value": j.v0 - j.a2 * half,
            "B_p#Value": j.cj, "Beta_e#Value": f.beta, "c_leak#Value": 0.0}),
        _component("MechanicTranslationalMassWithCoulombFriction", "mass", {
            "m": j.mass, "b#Value": 0.0, "f_s#Value": j.fsj, "f_k#Value": j.fdj,
            "x_min#Value": -half, "x_max#Value": half}),
        _component("MechanicForceTransformer", "load", {}),
        _component("MechanicPositionSensor", "xj", {}),
        _component("SignalSubtract", "err", {}),
        _component("SignalGain", "ga", {"k#Value": sc.controller.ga * e.xs_max / e.imax}),
        _component("SignalSaturation", "imax", {"y_upper#Value": e.xs_max,
                                                "y_lower#Value": -e.xs_max}),
    ]
    conns += [
        (*psr, "supply", "p"), ("supply", "P1", "valve", "PP"),
        ("tank", "P1", "valve", "PT"), ("valve", "PA", "jack", "P1"),
        ("valve", "PB", "jack", "P2"), ("jack", "P3", "mass", "P1"),
        ("mass", "P2", "load", "P1"), (*fr, "load", "F"),
        ("mass", "P2", "xj", "P1"), (*com, "err", "in1"), ("xj", "out", "err", "in2"),
        ("err", "out", "ga", "in"), ("ga", "out", "imax", "in"), ("imax", "out", "valve", "in"),
    ]
    cx = "".join(f'<connect startcomponent="{a}" startport="{p}" endcomponent="{b}" '
                 f'endport="{q}"/>' for a, p, b, q in conns)
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            '<hopsanmodelfile hmfversion="0.4" hopsancoreversion="2.24.0">'
            "<requirements><componentlibrary>HopsanDefaultComponentLibrary</componentlibrary>"
            '</requirements><system typename="Subsystem" name="eha">'
            f'<simulationtime start="0" timestep="{dt!r}" stop="{t_end!r}" '
            'inherit_timestep="true"/><parameters/>'
            f"<objects>{''.join(comps)}</objects><connections>{cx}</connections>"
            "</system></hopsanmodelfile>\n")


def _steps_of(prof) -> list[tuple[float, float]]:
    """[(0, initial), (t1, v1), ...] of a step profile (a ``Profile`` of the scenario)."""
    t, v = np.asarray(prof.t, float), np.asarray(prof.v, float)
    pts = [(0.0, float(v[0]))]
    for i in range(1, t.size):
        if v[i] != v[i - 1]:
            if t[i] != t[i - 1]:
                raise ValueError("peer_hopsan: only step profiles are supported")
            pts.append((float(t[i]), float(v[i])))
    return pts


# ---- running Hopsan ---------------------------------------------------------------------------

def run_hopsan(cli: str, hmf: Path, dt: float, t_end: float, pin: int | None,
               log_vars: list[str] | None, samples: int, csv: Path | None) -> dict:
    """One ``hopsancli`` run: its reported simulation time [s] (a wall time), the process's
    wall time and CPU time (user + system) [s], and (with ``csv``) the logged variables."""
    cmd = [cli, "-m", str(hmf), "-s", f"0,{dt!r},{t_end!r}", "-l", str(samples)]
    if log_vars:
        cmd += ["--logonly", ",".join(log_vars)]
    if csv is not None:
        cmd += ["--resultsFullCSV", str(csv)]
    if pin is not None and shutil.which("taskset"):
        cmd = ["taskset", "-c", str(pin), *cmd]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=hmf.parent)
    stdout, stderr = proc.communicate(timeout=600)
    wall = time.perf_counter() - t0
    m = re.search(r"SimulationTime:\s*([0-9.eE+-]+)", stdout)
    if proc.returncode != 0 or m is None:
        raise RuntimeError(f"hopsancli failed ({proc.returncode}): {stdout[-800:]}{stderr[-800:]}")
    out = {"sim_s": float(m.group(1)), "process_s": wall}
    if csv is not None:
        out["signals"] = _read_csv(csv)
    return out


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def hopsan_cpu_per_run(cli: str, sc, dt: float, pin: int | None, work: Path) -> float:
    """CPU time [s] of Hopsan's simulation of ``sc.numerics.t_end`` at step ``dt``: the
    difference of the CPU times of two whole processes, over twice and once the scenario's
    length, so that loading and initialising cancel out (a wall time on a shared machine counts
    the time the process waited for a core)."""
    t_end = sc.numerics.t_end
    cpu = []
    for k in (1, 2):
        hmf = work / f"cpu_{dt:g}_{k}.hmf"
        hmf.write_text(model_xml(sc, dt, k * t_end))
        c0 = _children_cpu()
        run_hopsan(cli, hmf, dt, k * t_end, pin, ["mass#P2#Position"], 2, None)
        cpu.append(_children_cpu() - c0)
    return cpu[1] - cpu[0]


def ours_cpu_per_run(model: str, sc, dt: float) -> float:
    """The same for servovalve: CPU time of this thread, recording as coarse as it gets, the
    step check off (the loop only; see the module docstring)."""
    from servovalve.bench import simulate

    t_end = sc.numerics.t_end
    cpu = []
    for k in (1, 2):
        s = sc.updated(numerics={"t_end": k * t_end, "dt": dt, "record_dt": t_end})
        c0 = time.thread_time()
        simulate(model, s, step_check=False)
        cpu.append(time.thread_time() - c0)
    return cpu[1] - cpu[0]


def ours_check_cost(model: str, sc) -> tuple[float, float]:
    """CPU time [s] of this thread of one whole ``simulate`` of scenario ``sc`` (recording as
    coarse as it gets) with the step check off and on (the default)."""
    from servovalve.bench import simulate

    s = sc.updated(numerics={"record_dt": sc.numerics.t_end})
    out = []
    for check in (False, True):
        c0 = time.thread_time()
        simulate(model, s, step_check=check)
        out.append(time.thread_time() - c0)
    return out[0], out[1]


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    """Hopsan's full-results CSV: one row per variable (name, alias, unit, samples...)."""
    out = {}
    for line in path.read_text().splitlines():
        cells = line.split(",")
        if len(cells) > 3:
            out[cells[0].strip()] = np.array([float(x) for x in cells[3:]])
    return out


# ---- the comparison ---------------------------------------------------------------------------

def machine() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass

    def git(*a: str) -> str | None:
        try:
            p = subprocess.run(["git", "-C", str(REPO), *a], capture_output=True, text=True,
                               timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return p.stdout.strip() or None

    return {"cpu_model": cpu, "logical_cores": os.cpu_count(), "python": platform.python_version(),
            "git_commit": git("rev-parse", "HEAD"),
            "load_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
            "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")}


def hopsan_version(cli: str) -> str:
    p = subprocess.run([cli, "--version"], capture_output=True, text=True, timeout=60)
    m = re.search(r"version:\s*(\S+)", p.stdout + p.stderr)
    return m.group(1) if m else "?"


#: The row label of a model's fast-math run (``numerics.fast_math = true``) in the speed table.
FAST_LABEL = "{} (fast math)"


def speed(cli: str, models: list[str], rounds: int, pin: int | None, work: Path,
          fast: bool = True) -> dict:
    """Steps/s of Hopsan and of each model in alternating rounds; with ``fast`` each model's
    fast-math run (``numerics.fast_math``) too, in the same rounds, beside its exact one."""
    from servovalve.bench import default_scenario, simulate

    sc = default_scenario()
    fast_sc = sc.updated(numerics={"fast_math": True})
    dt, t_end = sc.numerics.dt, sc.numerics.t_end
    n = sc.n_steps
    hmf = work / "eha.hmf"
    hmf.write_text(model_xml(sc, dt, t_end))
    for m in models:  # compile or load outside the timed rounds (the step check's 2·dt too)
        simulate(m, sc, record_dt=t_end)
        simulate(m, sc.updated(numerics={"t_end": 2 * t_end}), record_dt=t_end,
                 step_check=False)
        if fast:
            simulate(m, fast_sc, record_dt=t_end, step_check=False)
    eight = ["mass#P2#Position", "mass#P2#Velocity", "jack#P1#Pressure", "jack#P2#Pressure",
             "valve#xv", "valve#PA#Flow", "supply#P1#Pressure", "load#P1#Force"]
    cpu: dict[str, float] = {}
    wall: dict[str, float] = {}
    check_off: dict[str, float] = {}
    check_on: dict[str, float] = {}
    proc = []

    def keep(table: dict, key: str, value: float) -> None:
        table[key] = min(table.get(key, np.inf), value)

    for _ in range(rounds):
        keep(cpu, "Hopsan", hopsan_cpu_per_run(cli, sc, dt, pin, work))
        h = run_hopsan(cli, hmf, dt, t_end, pin, ["mass#P2#Position"], 2, None)
        keep(wall, "Hopsan", h["sim_s"])
        h8 = run_hopsan(cli, hmf, dt, t_end, pin, eight, 2001, work / "eight.csv")
        keep(wall, "Hopsan, 8 signals logged", h8["sim_s"])
        proc.append(h8["process_s"])
        for m in models:
            keep(cpu, m, ours_cpu_per_run(m, sc, dt))
            keep(wall, m, simulate(m, sc, record_dt=t_end, step_check=False).wall_time)
            off, on = ours_check_cost(m, sc)
            keep(check_off, m, off)
            keep(check_on, m, on)
            if fast:
                f = FAST_LABEL.format(m)
                keep(cpu, f, ours_cpu_per_run(m, fast_sc, dt))
                keep(wall, f, simulate(m, fast_sc, record_dt=t_end, step_check=False).wall_time)
    rates = {k: n / v for k, v in cpu.items()}
    return {"steps": n, "dt": dt, "steps_per_s": rates,
            "ratio_to_hopsan": {k: rates[k] / rates["Hopsan"] for k in rates if k != "Hopsan"},
            "steps_per_s_wall": {k: n / v for k, v in wall.items()},
            "simulate_cpu_s": {m: {"step_check_off": check_off[m], "step_check_on": check_on[m]}
                               for m in models},
            "hopsan_process_s_best": min(proc)}


def _on_grid(t: np.ndarray, x: np.ndarray, grid: np.ndarray) -> np.ndarray:
    return np.interp(grid, t, x)


def accuracy(cli: str, models: list[str], pin: int | None, work: Path) -> dict:
    from servovalve.bench import default_scenario, simulate

    sc = default_scenario()
    t_end = sc.numerics.t_end
    grid = np.arange(0.0, t_end + GRID / 2, GRID)
    ref = simulate("HF", sc, dt=DT_FINE, record_dt=GRID)
    x_ref = _on_grid(ref.t, ref.XJ, grid)
    rows: dict[str, dict] = {}
    for m in models:
        for dt in DTS:
            key = f"{dt:g}"
            try:
                r = simulate(m, sc, dt=dt, record_dt=max(dt, GRID))
                err = float(np.max(np.abs(_on_grid(r.t, r.XJ, grid) - x_ref)))
                rows.setdefault(m, {})[key] = {"max_err_m": err, "status": r.status["status"]}
            except Exception as e:  # noqa: BLE001 -- a refused or failed run is a table entry
                rows.setdefault(m, {})[key] = {"max_err_m": None,
                                               "status": f"{type(e).__name__}: {e}"[:160]}

    def hop(dt: float) -> np.ndarray:
        hmf = work / f"acc_{dt:g}.hmf"
        hmf.write_text(model_xml(sc, dt, t_end))
        samples = int(round(t_end / max(dt, GRID))) + 1
        r = run_hopsan(cli, hmf, dt, t_end, pin, ["mass#P2#Position"], samples,
                       work / f"acc_{dt:g}.csv")
        sig = r["signals"]
        return _on_grid(sig["Time"], sig["mass#P2#Position"], grid)

    x_hfine = hop(DT_FINE)
    for dt in DTS:
        x = hop(dt)
        rows.setdefault("Hopsan", {})[f"{dt:g}"] = {
            "max_err_m": float(np.max(np.abs(x - x_ref))),
            "max_err_self_m": float(np.max(np.abs(x - x_hfine))), "status": "ok"}
    hop_vs_hf = float(np.max(np.abs(x_hfine - x_ref)))
    return {"reference": f"HF, dt = {DT_FINE:g} s", "grid_s": GRID, "rows": rows,
            "hopsan_fine_vs_hf_fine_m": hop_vs_hf}


def markdown(res: dict) -> str:
    s = res["speed"]
    lines = [f"Measured {res['machine']['date_utc']} on {res['machine']['cpu_model']} "
             f"({res['machine']['logical_cores']} logical cores, 1-min load "
             f"{res['machine']['load_1min']:.1f}), Hopsan {res['hopsan']['version']} "
             f"(commit {res['hopsan']['commit']}), servovalve {res['machine']['git_commit']}; "
             f"pinned to CPU {res['pin']}, best of {res['rounds']} alternating rounds.", "",
             "The loop of both simulators (servovalve: `simulate(..., step_check=False)`); the "
             "last column is the CPU time of one whole 1-s `simulate` with its default step "
             "check (the same scenario again at 2·dt) over that with the check off.", "",
             "| bench, dt 1e-5 s, 1 s | steps/s (CPU time) | × Hopsan | steps/s (wall time) | "
             "simulate, check on / off |",
             "|---|---:|---:|---:|---:|"]
    cost = s.get("simulate_cpu_s", {})
    for k, v in s["steps_per_s_wall"].items():
        rate = s["steps_per_s"].get(k)
        ratio = s["ratio_to_hopsan"].get(k)
        c = cost.get(k)
        chk = "" if c is None else (f"{c['step_check_on'] * 1e3:.3g} / "
                                    f"{c['step_check_off'] * 1e3:.3g} ms")
        lines.append(f"| {k} | {'' if rate is None else f'{rate:.3g}'} | "
                     f"{'' if ratio is None else f'{ratio:.2f}'} | {v:.3g} | {chk} |")
    proc = s["hopsan_process_s_best"]
    lines += ["", f"Whole `hopsancli` process (8 signals, CSV): {proc:.3f} s.", ""]
    if "accuracy" in res:
        a = res["accuracy"]
        head = ("| model | " + " | ".join(f"dt {d:g} s: max error, CPU per simulated s"
                                          for d in DTS) + " |")
        lines += [f"Max |XJ error| on a {a['grid_s'] * 1e3:g}-ms grid against {a['reference']} "
                  f"(Hopsan in brackets: against its own run at dt {DT_FINE:g} s; its fine run "
                  f"differs from HF's by {a['hopsan_fine_vs_hf_fine_m'] * 1e3:.3g} mm), and the "
                  f"CPU time one simulated second costs at that step (1/dt steps at the CPU-time "
                  f"rate of the speed table, measured at dt 1e-5 s: the cost of a step does not "
                  f"depend on dt):", "", head, "|---|" + "---:|" * len(DTS)]
        for m, row in a["rows"].items():
            cells = []
            for d in DTS:
                c = row[f"{d:g}"]
                if c["max_err_m"] is None:
                    cells.append(f"failed ({c['status'][:40]})")
                    continue
                selfe = (f" ({c['max_err_self_m'] * 1e3:.3g})" if "max_err_self_m" in c else "")
                st = "" if c["status"] == "ok" else f", {c['status']}"
                cost = 1e3 / (d * s["steps_per_s"][m]) if m in s["steps_per_s"] else math.nan
                cells.append(f"{c['max_err_m'] * 1e3:.3g} mm{selfe}, {cost:.3g} ms{st}")
            lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", default="all", help="comma-separated models, or all")
    ap.add_argument("--rounds", type=int, default=5, help="alternating speed rounds")
    ap.add_argument("--pin", type=int, default=None, help="pin both to this CPU (Linux)")
    ap.add_argument("--no-accuracy", action="store_true", help="speed only")
    ap.add_argument("--no-fast", action="store_true",
                    help="exact mode only (no numerics.fast_math rows)")
    ap.add_argument("--hopsan-commit", default="?",
                    help="the Hopsan source commit the hopsancli was built from (for the record)")
    ap.add_argument("--json", type=Path, help="write the results as JSON")
    ap.add_argument("--markdown", type=Path, help="write the tables as Markdown")
    a = ap.parse_args(argv)
    from servovalve.params import InputWarning

    warnings.simplefilter("ignore", InputWarning)  # coarse steps are the point of the table
    cli = hopsancli()
    if cli is None:
        env = os.environ.get("SERVOVALVE_HOPSANCLI")
        why = (f"SERVOVALVE_HOPSANCLI={env} is not an executable file" if env else
               "no hopsancli on PATH and SERVOVALVE_HOPSANCLI unset")
        print(f"peer_hopsan: skipped ({why})")
        return 0
    from servovalve.valves.registry import model_names

    models = list(model_names()) if a.models == "all" else a.models.split(",")
    if a.pin is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {a.pin})
    res = {"machine": machine(), "pin": a.pin, "rounds": a.rounds,
           "hopsan": {"path": cli, "version": hopsan_version(cli), "commit": a.hopsan_commit}}
    with tempfile.TemporaryDirectory(prefix="peer-hopsan-") as tmp:
        work = Path(tmp)
        res["speed"] = speed(cli, models, a.rounds, a.pin, work, fast=not a.no_fast)
        if not a.no_accuracy:
            res["accuracy"] = accuracy(cli, models, a.pin, work)
    text = markdown(res)
    print(text)
    if a.json:
        a.json.write_text(json.dumps(res, indent=1, default=float))
    if a.markdown:
        a.markdown.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
