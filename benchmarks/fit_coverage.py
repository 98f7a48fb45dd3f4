"""Coverage of the 95 % intervals of ``servovalve fit`` over seeded noisy trials.

    python benchmarks/fit_coverage.py [--model C5q] [--trials 50] [--record-dt 5e-5]
        [--dt 1e-5] [--free jack.mass,jack.cj,jack.fdj,gains.gq] [--seed 0]
        [--starts 1] [--spread 1.0] [--json FILE]

The record is ``servovalve simulate``'s own run of the paper's scenario (the truth: the
scenario's values), sampled every ``record_dt``; each trial adds seeded Gaussian sensor noise
(20 µm on XJ, 0.1 MPa on P12, 2 mm/s on DXJ, 1 µm on XS, 10 µA on the current when it is
fitted instead of the command) and fits the free parameters from a start 20 % away from the
truth with the defaults of ``servovalve fit`` (``inputs="auto"``, noise estimated from the
data). A correct 95 % interval contains the truth in 95 % of trials; the script prints, per
parameter, the number of hits, the coverage and its binomial standard error
sqrt(c(1 − c)/n), and the time per fit. The trials are reproducible: trial k uses
``numpy.random.default_rng(seed + k)``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

import numpy as np

#: Sensor noise standard deviation per record column [SI].
NOISE = {"xj_m": 20e-6, "p12_pa": 0.1e6, "dxj_m_s": 2e-3, "xs_m": 1e-6, "i_a": 10e-6}
#: Free parameters fitted by default: the jack's mass, damping and dry friction, and a valve
#: gain.
FREE = ("jack.mass", "jack.cj", "jack.fdj", "gains.gq")


def clean_record(model: str = "C5q", record_dt: float = 5e-5, dt: float | None = None,
                 t_end: float | None = None, scenario: Any = None):
    """The noise-free record of ``model`` on the paper's scenario as ``simulate`` writes it.

    Returns
    -------
    frame : DataFrame
        The record's columns (``t_s``, ``com_m``, ..., ``p12_pa``).
    scenario : Scenario
        The scenario it was made with (its values are the truth).
    """
    from servovalve.bench import default_scenario, simulate

    sc = scenario if scenario is not None else default_scenario()
    num = {"record_dt": record_dt}
    if dt is not None:
        num["dt"] = dt
    if t_end is not None:
        num["t_end"] = t_end
    sc = sc.updated(numerics=num)
    res = simulate(model, sc)
    if res.status["status"] != "ok":
        raise RuntimeError(f"the run of {model} failed: {res.status}")
    cols = ["t_s", "com_m", "fr_n", "psr_pa", "xs_m", "xj_m", "dxj_m_s", "p12_pa"]
    return res.to_pandas()[cols], sc


def truth_of(model: str, scenario: Any, free: list[str]) -> dict[str, float]:
    """The values the record was made with (the derived gains for ``gains.*``)."""
    from servovalve.bench.run import run_valve
    from servovalve.valves.registry import get_model

    m = get_model(model)
    valve = run_valve(m, scenario)
    out = {}
    for name in free:
        section, key = name.split(".", 1)
        if section == "gains":
            out[name] = float(scenario.gains_overrides.get(key, getattr(valve.gains, key)))
        else:
            out[name] = float(getattr(getattr(scenario, section), key))
    return out


def run_trials(model: str = "C5q", trials: int = 50, record_dt: float = 5e-5,
               dt: float | None = None, t_end: float | None = None,
               free: tuple[str, ...] | list[str] = FREE, seed: int = 0, offset: float = 0.2,
               noise: dict[str, float] | None = None, signals: list[str] | None = None,
               starts: int = 1, spread: float = 1.0, verbose: bool = True) -> dict[str, Any]:
    """Fit ``trials`` noisy copies of the record; count the intervals that contain the truth.

    Parameters
    ----------
    offset : float
        Relative distance of the start from the truth (every free parameter × (1 + offset)).
    noise : dict, optional
        Noise standard deviation per column [SI] (default :data:`NOISE`); a column without an
        entry stays noise-free.
    starts, spread : int, float
        Starting points and their spread, as ``servovalve fit --starts --spread``.

    Returns
    -------
    dict
        ``truth``, ``hits`` and ``coverage`` per parameter, ``n``, ``ok`` (fits with status
        ok), ``seconds`` (wall time per fit), ``values`` (fitted values per trial).
    """
    from servovalve.identify import identify

    free = list(free)
    noise = dict(NOISE if noise is None else noise)
    clean, sc = clean_record(model, record_dt, dt, t_end)
    truth = truth_of(model, sc, free)
    over: dict[str, dict[str, float]] = {}
    for name, v in truth.items():
        section, key = name.split(".", 1)
        over.setdefault(section, {})[key] = v * (1.0 + offset)
    start = sc.updated(**over)
    hits = dict.fromkeys(free, 0)
    values: dict[str, list[float]] = {p: [] for p in free}
    seconds, ok = [], 0
    for k in range(trials):
        rng = np.random.default_rng(seed + k)
        d = clean.copy()
        for c in d.columns:
            if c in noise:
                d[c] = d[c] + rng.normal(0.0, noise[c], len(d))
        t0 = time.perf_counter()
        f = identify(d, model=model, free=free, scenario=start, signals=signals,
                     starts=starts, spread=spread)
        seconds.append(time.perf_counter() - t0)
        ok += f.ok
        line = []
        for p in free:
            lo, hi = f.ci[p]
            inside = bool(lo <= truth[p] <= hi)
            hits[p] += inside
            values[p].append(f.values[p])
            line.append(f"{p} {f.values[p]:.6g} [{lo:.6g}, {hi:.6g}]{'' if inside else ' MISS'}")
        if verbose:
            print(f"trial {k:3d} ({seconds[-1]:.1f} s, {f.status}): " + "; ".join(line),
                  flush=True)
    cov = {p: h / trials for p, h in hits.items()}
    return {"model": model, "record_dt": record_dt, "dt": sc.numerics.dt, "truth": truth,
            "hits": hits, "coverage": cov, "n": trials, "ok": ok, "seconds": seconds,
            "values": values, "noise": noise, "starts": starts, "spread": spread}


def summary(r: dict[str, Any]) -> str:
    """Coverage per parameter with its binomial standard error, and the time per fit."""
    n = r["n"]
    lines = [f"{r['model']}: {n} trials, record every {r['record_dt']:g} s, solver step "
             f"{r['dt']:g} s, {r['starts']} start(s) (spread {r['spread']:g}); status ok in "
             f"{r['ok']} of {n}"]
    for p, c in r["coverage"].items():
        se = math.sqrt(c * (1.0 - c) / n)
        v = np.asarray(r["values"][p])
        lines.append(f"  {p:12s} truth {r['truth'][p]:.6g}: covered {r['hits'][p]:3d}/{n} = "
                     f"{100 * c:5.1f} % ± {100 * se:.1f} %  (mean fitted {v.mean():.6g}, "
                     f"std {v.std(ddof=1) if n > 1 else 0.0:.3g})")
    s = np.asarray(r["seconds"])
    lines.append(f"  time per fit: median {np.median(s):.1f} s (min {s.min():.1f}, max "
                 f"{s.max():.1f})")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="C5q")
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--record-dt", type=float, default=5e-5)
    ap.add_argument("--dt", type=float, default=None, help="solver step (default the paper's)")
    ap.add_argument("--t-end", type=float, default=None)
    ap.add_argument("--free", default=",".join(FREE))
    ap.add_argument("--signals", default=None, help="fitted outputs (default all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--starts", type=int, default=1, help="starting points per fit")
    ap.add_argument("--spread", type=float, default=1.0, help="spread of the random starts")
    ap.add_argument("--json", default=None, help="also write the results to this file")
    a = ap.parse_args()
    r = run_trials(a.model, a.trials, a.record_dt, a.dt, a.t_end,
                   [s for s in a.free.split(",") if s], a.seed,
                   signals=a.signals.split(",") if a.signals else None, starts=a.starts,
                   spread=a.spread)
    print(summary(r))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(r, fh, indent=1)


if __name__ == "__main__":
    main()
