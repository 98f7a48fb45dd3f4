"""Where a bench step's time goes: the step rate with one part of the step taken out.

Run from the repository root::

    python benchmarks/ablate.py                    # C5q, A, SQ, HF single runs; C5q lanes
    python benchmarks/ablate.py --models C5q,SQ    # some models only
    python benchmarks/ablate.py --rounds 5         # more alternating rounds (less noise)

For every *ablation* (a named part of the step: the divergence guard, the jack's dry friction,
...) the script copies ``src/servovalve`` to a temporary folder, applies the ablation's textual
patch (it fails loudly if the code no longer contains the patched text), and measures, in fresh
processes with their own numba cache, the single-run steps/s of the paper scenario (dt = 1e-5 s,
default recording) and the C5q lane kernel on one thread. Rounds alternate the variants, so a
change in the machine's load hits them alike; each figure is the best over the rounds. The
change against the unpatched copy is the cost of that part: +20 % means the step runs 20 %
faster without it.

An ablated step is not a valid model (the numbers it produces are not checked); it only shows
what a part costs. Removing a part that lies on the step's dependency chain speeds a single run
up; removing one that does not only speeds up the batch lanes, which are bound by the number of
operations. This is a benchmark, not a test: the first run compiles every variant (minutes).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src" / "servovalve"


@dataclass(frozen=True)
class Ablation:
    """One part of the step, taken out by replacing ``old`` with ``new`` in ``path``."""

    name: str
    what: str
    #: (path under servovalve/, old, new, how many times ``old`` occurs: all are replaced)
    patches: tuple[tuple, ...]


ABLATIONS = (
    Ablation("guard", "no divergence guard (states, speed, pressures, step travel)", (
        ("bench/kernel.py",
         "        h = _health(c, s, s.xj - xj0)\n        if h",
         "        h = STATUS_OK\n        if h"),
        ("bench/kernel.py",
         "    h = _health(c, s, s.xj - xj0)\n    st =",
         "    h = STATUS_OK\n    st ="),
    )),
    Ablation("friction", "jack without dry friction: one linear solve for the speed", (
        ("bench/kernel.py",
         "        vr = jack_speed_for(c, v, an, bn, d, lo, hi, fr, prm(c, \"m_dt\"), "
         "prm(c, \"inv_den\"),",
         "        vr = ((prm(c, \"m_dt\") * v - fr) * d + an) / (prm(c, \"den\") * d + bn)\n"
         "        _unused = (c, v, an, bn, d, lo, hi, fr, prm(c, \"m_dt\"), "
         "prm(c, \"inv_den\"),"),
    )),
    Ablation("stops", "no end stops (current saturation, spool and jack stops)", (
        ("bench/kernel.py",
         "    cur = imax if cur > imax else cur\n    cur = -imax if cur < -imax else cur\n",
         ""),
        ("bench/kernel.py",
         "    xj = xmax if xj > xmax else xj\n    xj = -xmax if xj < -xmax else xj\n",
         ""),
        ("bench/kernel.py",
         "        vn = 0.0 if ((xn > xmax) & (vr > 0.0)) | ((xn < -xmax) & (vr < 0.0)) else vr\n",
         "        vn = vr\n"),
        ("bench/ehsv.py",
         "    xs = stop if xs > stop else xs\n    xs = -stop if xs < -stop else xs\n"
         "    return th, thd, xs, ih, it",
         "    return th, thd, xs, ih, it"),
    )),
    Ablation("ehsv", "static EHSV: the spool at xSmax·u at once (no torque-motor dynamics)", (
        ("bench/kernel.py",
         "    th, thd, xs, ih, it = ehsv_step(c, cur, s.theta, s.theta_dot, s.xs, s.i_hys, "
         "s.i_thr, plays)\n",
         "    th, thd, ih, it = s.theta, s.theta_dot, s.i_hys, s.i_thr\n"
         "    xs = 5e-4 * (prm(c, \"k_tm\") * cur + prm(c, \"u_bias\"))\n"),
    )),
    Ablation("cavitation", "no cavitation floor (models with port pressures)", (
        ("formulations/ports.py", "if prm(c, \"cavitation\") != 0.0:", "if False:", 2),
    )),
    Ablation("signals", "batch lanes: no per-step signal rows (records and features)", (
        ("bench/kernel.py",
         "    LY.store_lane_signals(w, k, s, com=com, fr=fr, psr=psr, err=com - s.xj)\n", ""),
    )),
)

MEASURE = r"""
import json, sys
from servovalve.bench import default_scenario, simulate
models, lanes, repeat = sys.argv[1].split(","), sys.argv[2] == "1", int(sys.argv[3])
sc = default_scenario(); valve = sc.valve(); out = {}
for m in models:
    for _ in range(2):
        simulate(m, sc, valve=valve)
    rates = []
    for _ in range(repeat):
        r = simulate(m, sc, valve=valve)
        rates.append(r.n_steps / r.wall_time)
    out[m] = max(rates)
if lanes:
    sys.path.insert(0, sys.argv[4])
    import benchmark as B
    out["C5q lanes, 1 thread"] = B.lane_kernel_rate("C5q", 512, 1, 2)["sample_steps_per_s"]
print(json.dumps(out))
"""


def make_variant(root: Path, ab: Ablation | None) -> Path:
    """A copy of the package (patched by ``ab``) under ``root``; returns its ``src`` folder."""
    src = root / (ab.name if ab else "base") / "src"
    shutil.copytree(SRC, src / "servovalve", ignore=shutil.ignore_patterns("__pycache__"))
    for rel, old, new, *times in (ab.patches if ab else ()):
        p = src / "servovalve" / rel
        text = p.read_text()
        n = times[0] if times else 1
        if text.count(old) != n:
            raise SystemExit(f"ablation {ab.name}: {rel} no longer contains the patched text "
                             f"{n} time(s) ({text.count(old)}x):\n{old}")
        p.write_text(text.replace(old, new))
    return src


def measure(src: Path, cache: Path, models: list[str], lanes: bool, repeat: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src), NUMBA_CACHE_DIR=str(cache))
    p = subprocess.run([sys.executable, "-c", MEASURE, ",".join(models), "1" if lanes else "0",
                        str(repeat), str(REPO / "benchmarks")], env=env, capture_output=True,
                       text=True)
    if p.returncode != 0:
        raise RuntimeError(f"measurement failed ({src}):\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default="C5q,A,SQ,HF", help="comma-separated [C5q,A,SQ,HF]")
    ap.add_argument("--only", default=None, help="comma-separated ablation names [all]")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds [3]")
    ap.add_argument("--repeat", type=int, default=5, help="runs per model and process [5]")
    ap.add_argument("--no-lanes", action="store_true", help="skip the C5q lane kernel")
    ap.add_argument("--json", type=Path, default=None, help="write the table here (JSON)")
    a = ap.parse_args(argv)
    models = [m.strip() for m in a.models.split(",") if m.strip()]
    chosen = [ab for ab in ABLATIONS if a.only is None or ab.name in a.only.split(",")]
    with tempfile.TemporaryDirectory(prefix="sv-ablate-") as tmp:
        root = Path(tmp)
        variants = {"base": make_variant(root, None)}
        variants.update({ab.name: make_variant(root, ab) for ab in chosen})
        best: dict[str, dict[str, float]] = {v: {} for v in variants}
        for k in range(a.rounds + 1):  # round 0 compiles (and fills each variant's cache)
            for name, src in variants.items():
                r = measure(src, root / f"cache-{name}", models, not a.no_lanes, a.repeat)
                print(f"round {k}: {name} done", file=sys.stderr, flush=True)
                if k:
                    for m, x in r.items():
                        best[name][m] = max(best[name].get(m, 0.0), x)
    cols = list(best["base"])
    print(f"{'ablation':11s}" + "".join(f"{c:>22s}" for c in cols))
    print(f"{'base':11s}" + "".join(f"{best['base'][c]:>16.3e} st/s" for c in cols))
    for ab in chosen:
        row = "".join(f"{100 * (best[ab.name][c] / best['base'][c] - 1):>21.0f}%" for c in cols)
        print(f"{ab.name:11s}{row}   {ab.what}")
    if a.json:
        a.json.write_text(json.dumps({"best": best, "what": {ab.name: ab.what for ab in chosen}},
                                     indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
