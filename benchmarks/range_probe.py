"""Probe every parameter's declared range at its ends: can every model run there?

For each parameter of the tables Fluid, Supply, HFGeometry, SimplifiedGains, EHSV, Controller and
Jack (``servovalve.params``), the paper's scenario is run with that one parameter at each end of
its declared range (a closed end itself; an open end just inside it, the next float towards the
other end, and for an open end at zero also 1e-200 and 1e-100) and every other parameter at its
default, for every model of the registry, over a short run (``t_end`` 0.02 s, ``dt`` 1e-5 s).
Each run is classified:

* ``refused``  — a ParameterError (the scenario, or the run, names what is wrong);
* ``failed``   — a SimulationError (the run reports its divergence or non-finite state);
* ``ok``       — it ran with status ok and every recorded value is finite and inside the
  divergence guard's bounds (``servovalve.bench.run.guard_limits``);
* ``silent``   — it ran with status ok but a recorded value is non-finite or beyond the guard's
  bounds: a silently wrong result, what a declared range must not allow;
* ``crashed``  — any other exception (a traceback instead of a named error).

Run ``python benchmarks/range_probe.py`` (``--models C5q,SQ`` to restrict, ``--only gains``
for one table); the exit code is 1 when any run is silent or crashed.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import warnings
from collections import Counter

import numpy as np

from servovalve.bench import SimulationError, default_scenario, simulate
from servovalve.bench.run import guard_limits, run_valve
from servovalve.params import (
    EHSV,
    Controller,
    Fluid,
    HFGeometry,
    Jack,
    ParameterError,
    SimplifiedGains,
    Supply,
)
from servovalve.valves.registry import get_model, model_names

TABLES = (Fluid, Supply, HFGeometry, SimplifiedGains, EHSV, Controller, Jack)


#: extra values probed inside an open end at zero: a value no float rounding reaches, typed as
#: a number (1e-200) or an exponent slip (1e-100), far from the subnormal next float
TINY = (1e-200, 1e-100)


def range_ends(b) -> list[float]:
    """The values probed for bounds ``b``: each finite end, or the next float inside an open one
    (and, inside an open end at zero, the :data:`TINY` values)."""
    out = []
    for end, is_open, towards in ((b.lo, b.lo_open, b.hi), (b.hi, b.hi_open, b.lo)):
        if not math.isfinite(end):
            continue
        if not is_open:
            out.append(end)
            continue
        out.append(float(np.nextafter(end, towards)))
        if end == 0.0:
            tiny = [math.copysign(t, towards) for t in TINY]
            out += [t for t in tiny if b.contains(t)]
    return out


def classify(model: str, sc) -> tuple[str, str]:
    """(class, detail) of one run of ``model`` on scenario ``sc``."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = simulate(model, sc)
    except ParameterError as exc:
        return "refused", str(exc)
    except SimulationError as exc:
        return "failed", str(exc)
    except Exception as exc:  # noqa: BLE001 - a traceback is what the probe looks for
        return "crashed", f"{type(exc).__name__}: {exc}"
    m = get_model(model)
    p_abs, v_abs = guard_limits(m, sc, run_valve(m, sc))
    for name in ("XS", "XJ", "DXJ", "P12", "P1", "P2", "QJ"):
        if name not in res.signals:
            continue
        v = np.asarray(res.signals[name])
        if not np.isfinite(v).all():
            k = int(np.argmax(~np.isfinite(v)))
            return "silent", f"{name} = {v[k]} at t = {res.signals['t'][k]:g} s"
        lim = v_abs if name == "DXJ" else p_abs if name.startswith("P") else math.inf
        if np.abs(v).max() > lim:
            return "silent", f"max |{name}| = {np.abs(v).max():.3g} beyond the guard's {lim:.3g}"
    return "ok", ""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="all", help="comma-separated models (default all)")
    ap.add_argument("--only", default="", help="one table's section (e.g. gains)")
    args = ap.parse_args(argv)
    models = model_names() if args.models == "all" else args.models.split(",")
    base = default_scenario().updated(numerics={"t_end": 0.02, "dt": 1e-5, "record_dt": 1e-5})
    counts: Counter[str] = Counter()
    for table in TABLES:
        if args.only and table.section != args.only:
            continue
        for f in dataclasses.fields(table):
            b = f.metadata["bounds"]
            if b is None:
                continue
            for x in range_ends(b):
                where = f"{table.section}.{f.name} = {x:.17g}"
                try:
                    sc = base.updated({table.section: {f.name: x}})
                except ParameterError:
                    counts["refused"] += len(models)
                    continue
                except Exception as exc:  # noqa: BLE001
                    counts["crashed"] += len(models)
                    print(f"crashed  {where} (scenario): {type(exc).__name__}: {exc}")
                    continue
                for model in models:
                    kind, detail = classify(model, sc)
                    counts[kind] += 1
                    if kind in ("silent", "crashed", "failed"):
                        print(f"{kind:8s} {where} {model}: {detail[:200]}", flush=True)
    total = sum(counts.values())
    print(f"runs {total}: " + ", ".join(f"{k} {counts[k]}" for k in
                                        ("ok", "refused", "failed", "silent", "crashed")))
    return 1 if counts["silent"] or counts["crashed"] else 0


if __name__ == "__main__":
    sys.exit(main())
