"""A formulation's own share of a bench step: the bare step loop, side by side in one process.

Run from the repository root (after ``pip install -e .``)::

    python benchmarks/chain.py                       # C5q, SQ, HF; 7 alternating rounds
    python benchmarks/chain.py --models C5q,SQ,A --rounds 11
    taskset -c 1 python benchmarks/chain.py          # pinned to one core: steadier figures

The bare loop keeps, of the bench step (:func:`servovalve.bench.kernel._step`), only what every
formulation needs: the controller with its current limit, a first-order spool, the
formulation's own implicit update (``linearize`` and ``finish``, the very functions the bench
kernel inlines) and the jack's linear backward-Euler solve, then the trapezoidal position. No
dry friction, end stops, cavitation floor, EHSV dynamics, divergence guard or recording. The
formulation's share of the step therefore weighs more here than in the full step, and the ratio
of two formulations' bare steps says how far apart their own arithmetic is, whatever the shared
parts cost.

The command is a step to 1 mm; the loop runs ``--steps`` steps per repeat from the scenario's
rest state, so after the transient it holds the jack at rest. At rest it does the same operations
as in motion, except the cavitation floor's held-port branches, which a jack at rest never takes
(in the full step they cost SQ about 5 %, ``benchmarks/ablate.py``). Rounds alternate the
models in this one process, so a change in the machine's speed hits them alike; each figure is
the best over the rounds. This is a benchmark, not a test: the numbers are as noisy as the machine.
"""

from __future__ import annotations

import argparse
import time

from numba import literally, njit

from servovalve.bench import default_scenario
from servovalve.bench import layout as LY
from servovalve.bench.layout import PARAM_NAMES, S, consts, prm
from servovalve.bench.run import initial_state, pack
from servovalve.formulations import dispatch as F
from servovalve.valves.registry import get_model

#: spool gain [m/A] of the bare loop's first-order spool, per ampere of the current limit, and
#: its per-step relaxation [-] (a 2 ms time constant at dt = 1e-5 s: the spool of a real EHSV)
SPOOL_PER_IMAX = 2e-4
SPOOL_RELAX = 0.005


@njit(error_model="numpy")
def bare_loop(kind, pv, st, n, com, psr):
    """``n`` bare steps of formulation ``kind`` at command ``com`` [m] and supply ``psr`` [Pa]
    (module docstring); returns (XJ, DXJ, slot 0)."""
    literally(kind)
    c = consts(pv)
    xj, v, xs = st[S.xj], st[S.dxj], st[S.xs]
    z = (st[S.z0], st[S.z1], st[S.z2], st[S.z3])
    zl = LY.line_slots(LY.load_state(st))  # no lines here: the states pass through
    ga, imax = prm(c, "ga"), prm(c, "imax")
    hdt = 0.5 * prm(c, "dt")
    keep = 1.0 - SPOOL_RELAX
    gx = SPOOL_RELAX * SPOOL_PER_IMAX / imax
    for _ in range(n):
        cur = ga * (com - xj)
        cur = imax if cur > imax else cur
        cur = -imax if cur < -imax else cur
        xs = keep * xs + gx * cur  # the current enters by one multiply-add, as in the EHSV
        an, bn, d, lo, hi, aux = F.linearize(kind, c, xs, psr, xj, z, z, v, zl)
        # m/dt (v' - v) = (an - bn v')/d - cj v': the jack's linear solve, one division (written
        # out: jack._solve called with a run-time ``sat`` keeps its saturated branch in the loop,
        # which the kernel compiles out with a compile-time constant)
        vn = (prm(c, "m_dt") * v * d + an) / (prm(c, "den") * d + bn)
        z, p12, p1, p2, qj, res, zl, _pj1, _pj2 = F.finish(kind, c, aux, vn, xs, psr, xj, z, z,
                                                             zl)
        xj = (xj + hdt * v) + hdt * vn
        v = vn
    return xj, v, z[0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="C5q,SQ,HF", help="comma-separated registry names")
    ap.add_argument("--rounds", type=int, default=7, help="alternating rounds (best is kept)")
    ap.add_argument("--steps", type=int, default=2_000_000, help="steps per repeat")
    a = ap.parse_args(argv)
    sc = default_scenario()
    valve = sc.valve()
    psr = valve.supply.psr_nom
    runs = {}
    for name in a.models.split(","):
        model = get_model(name)
        pv = pack(model, sc, valve)
        st = initial_state(model, sc, valve)
        kind = int(pv[PARAM_NAMES.index("kind")])
        bare_loop(kind, pv, st.copy(), 10, 1e-3, psr)  # compile (not cached: a scratch kernel)
        runs[name] = (kind, pv, st)
    best = dict.fromkeys(runs, 0.0)
    for _ in range(a.rounds):
        for name, (kind, pv, st) in runs.items():
            t0 = time.perf_counter()
            bare_loop(kind, pv, st.copy(), a.steps, 1e-3, psr)
            best[name] = max(best[name], a.steps / (time.perf_counter() - t0))
    ref = best.get("C5q")
    print(f"bare step loop, best of {a.rounds} alternating rounds of {a.steps} steps")
    print(f"{'model':8s} {'steps/s':>10s} {'ns/step':>8s} {'x C5q':>6s}")
    for name, rate in best.items():
        ratio = f"{ref / rate:6.2f}" if ref else "     -"
        print(f"{name:8s} {rate:10.3e} {1e9 / rate:8.1f} {ratio}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
