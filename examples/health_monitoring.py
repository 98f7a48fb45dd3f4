"""Online health monitoring of an EHA: track a growing leakage, predict when it reaches its limit.

A C5q actuator runs a repeated duty cycle (a slow position sine against a ±3 kN load that
changes sign) while its port-to-port leakage coefficient CLk grows linearly. A monitor samples
the jack position (5 µm noise) and the load pressure P12 (0.05 MPa noise) at 1 kHz and runs
progpy's UnscentedKalmanFilter on :func:`servovalve.progpy_adapter.progpy_model` with the
leakage and its drift rate as augmented states. From the estimate (mean and covariance of
leakage and rate) progpy's UnscentedTransformPredictor gives the time until the leakage reaches
its limit, which is compared with the truth.

The "plant" is the same bench at a ten times finer step (1e-4 s), so the monitor's 1-ms model
has the discretisation error a real monitor would have. Time is compressed: the leakage grows
from 0.5e-12 to 2.5e-12 m^3/(s Pa) in 3 s (a real unit takes hundreds of hours; the estimator
is told the drift time scale, ``drift_time``, not the rate).

Run::

    python examples/health_monitoring.py OUTDIR [--seed 0] [--duration 3.0]

writes ``OUTDIR/health_monitoring.png`` (atomically) and prints the convergence time and the
prediction errors. See docs/health.md.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

#: Leakage at the start and the end of the run [m^3/(s Pa)], and its limit (the severe value of
#: the leakage fault, 2.4 L/min at 20 MPa, times 1.5).
LEAK0, LEAK1, LIMIT = 0.5e-12, 2.5e-12, 3.0e-12
MONITOR_DT, TRUTH_DT = 1e-3, 1e-4
SENSORS = {"xj": 5e-6, "p12": 5e4}


def duty_cycle(t: float) -> dict[str, float]:
    """Inputs at time ``t`` [s]: com [m], fr [N], psr [Pa]."""
    return {"com": 0.01 * np.sin(2 * np.pi * 0.3 * t),
            "fr": 3000.0 * np.tanh(4.0 * np.sin(2 * np.pi * 0.5 * t)), "psr": 20e6}


def true_leak(t: np.ndarray | float, duration: float) -> np.ndarray | float:
    return LEAK0 + (LEAK1 - LEAK0) * np.asarray(t) / duration


def track(duration: float = 3.0, seed: int = 0, monitor_dt: float = MONITOR_DT,
          truth_dt: float = TRUTH_DT, name: str = "leak_coeff",
          start: float = LEAK0, end: float = LEAK1,
          threshold: float = LIMIT) -> dict[str, np.ndarray]:
    """Run plant and monitor while parameter ``name`` (a ``servovalve.progpy_adapter.TRACKED``
    state) drifts linearly from ``start`` to ``end``; return time, true and estimated parameter, its
    sd, rate and the 2×2 covariance of (parameter, rate) at every update."""
    from servovalve.bench import default_scenario
    from servovalve.progpy_adapter import progpy_model, progpy_ukf

    sc = default_scenario()
    plant = progpy_model("C5q", sc.updated(numerics={"dt": truth_dt}), track=name)
    mon = progpy_model("C5q", sc.updated(numerics={"dt": monitor_dt}), track=name,
                       drift=True, drift_time=duration, threshold=threshold,
                       outputs=list(SENSORS), sensor_noise=SENSORS)
    rng = np.random.default_rng(seed)
    u = plant.InputContainer(duty_cycle(0.0))
    x = plant.initialize(u)
    def truth(t: float) -> float:
        return start + (end - start) * t / duration

    x[name] = start
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ukf = progpy_ukf(mon, mon.initialize(u))
    n = int(round(duration / monitor_dt))
    il, ir = mon.states.index(name), mon.states.index(f"{name}_rate")
    out = {k: np.empty(n) for k in ("t", "true", "est", "sd", "rate", "rate_sd")}
    out["cov"] = np.empty((n, 2, 2))
    for k in range(n):
        t = (k + 1) * monitor_dt
        u = plant.InputContainer(duty_cycle(t))
        x = plant.next_state(x, u, monitor_dt)
        x[name] = truth(t)
        z = plant.output(x)
        zm = {o: z[o] + s * rng.standard_normal() for o, s in SENSORS.items()}
        ukf.estimate(t, u, zm)
        m, p = ukf.filter.x, ukf.filter.P
        out["t"][k], out["true"][k] = t, truth(t)
        out["est"][k], out["sd"][k] = m[il], np.sqrt(p[il, il])
        out["rate"][k], out["rate_sd"][k] = m[ir], np.sqrt(p[ir, ir])
        out["cov"][k] = p[np.ix_([il, ir], [il, ir])]
    out["mon"] = mon
    out["duration"] = duration
    return out


def convergence_time(t: np.ndarray, est: np.ndarray, true: np.ndarray,
                     band: float = 0.1) -> float:
    """First time from which the estimate stays within ``band`` (relative) of the truth
    (inf if it never does)."""
    bad = np.flatnonzero(np.abs(est - true) > band * np.abs(true))
    if bad.size == 0:
        return float(t[0])
    return float(t[bad[-1] + 1]) if bad[-1] + 1 < t.size else float("inf")


def predict(res: dict, times: list[float]) -> list[dict[str, float]]:
    """Time to the leakage limit predicted at ``times`` with progpy's UnscentedTransformPredictor
    on the degradation model, against the truth."""
    from progpy.predictors import UnscentedTransformPredictor
    from progpy.uncertain_data import MultivariateNormalDist

    from servovalve.progpy_adapter import progpy_degradation_model

    deg = progpy_degradation_model(res["mon"])
    dt = 0.01 * res["duration"]  # the parameter moves slowly: 100 prediction steps per run
    # positive sigma-point weights (progpy's default kappa = -1 weighs the centre negatively)
    pred = UnscentedTransformPredictor(deg, Q=deg.covariance(dt), alpha=1.0, beta=2.0,
                                       kappa=0.0)
    rate_true = (LEAK1 - LEAK0) / res["duration"]
    rows = []
    for tp in times:
        k = int(np.argmin(np.abs(res["t"] - tp)))
        state = MultivariateNormalDist(deg.states, [res["est"][k], res["rate"][k]],
                                       res["cov"][k])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = pred.predict(state, lambda t, x=None: deg.InputContainer({}), dt=dt,
                             horizon=20.0 * res["duration"])
        toe = r.time_of_event
        ev = deg.events[0]
        mean = float(toe.mean[ev])
        sd = float(np.sqrt(toe.cov[0, 0]))
        rows.append({"t": float(res["t"][k]), "rul": mean, "rul_sd": sd,
                     "rul_true": (LIMIT - true_leak(res["t"][k], res["duration"])) / rate_true})
    return rows


def plot(res: dict, preds: list[dict[str, float]], path: Path, tconv: float) -> Path:
    """Two panels: leakage true vs estimated with its 95 % band; time to the limit predicted
    (± 2σ) vs the truth, with a ±20 % accuracy cone. Written atomically to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from servovalve.io import atomic_path

    t, e12, dur = res["t"], 1e12, res["duration"]
    lpm = 20e6 * 6e4 / e12  # L/min of leakage at 20 MPa per 1e-12 m^3/(s Pa)
    with plt.rc_context({"font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9,
                         "legend.fontsize": 8, "xtick.labelsize": 8, "ytick.labelsize": 8}):
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(8.0, 7.0), sharex=True,
                                     gridspec_kw={"height_ratios": [1.25, 1.0]})
        a1.fill_between(t, 0.9 * res["true"] * e12, 1.1 * res["true"] * e12, color="0.85",
                        lw=0, label="true ± 10 %")
        a1.fill_between(t, (res["est"] - 2 * res["sd"]) * e12,
                        (res["est"] + 2 * res["sd"]) * e12, color="tab:blue", alpha=0.3, lw=0,
                        label="estimate ± 2σ (95 % band)")
        a1.plot(t, res["est"] * e12, color="tab:blue", lw=1.2, label="estimated (UKF)")
        a1.plot(t, res["true"] * e12, color="k", lw=1.4, ls="--", label="true")
        a1.axhline(LIMIT * e12, color="tab:red", lw=1.2)
        a1.text(dur, LIMIT * e12, f"limit {LIMIT * e12:g}e-12 ({LIMIT * e12 * lpm:.1f} "
                "L/min at 20 MPa)", color="tab:red", va="bottom", ha="right", fontsize=8)
        if np.isfinite(tconv):
            a1.axvline(tconv, color="tab:green", lw=1, ls=":")
            a1.text(tconv, 0.15, f" enters and stays within 10 % at {tconv:.2f} s",
                    color="tab:green", fontsize=8, va="bottom")
        a1.set_ylabel("leakage coefficient CLk [1e-12 m³/(s·Pa)]")
        a1.set_ylim(0, LIMIT * e12 * 1.15)
        sec = a1.secondary_yaxis("right", functions=(lambda v: v * lpm, lambda v: v / lpm))
        sec.set_ylabel("leakage flow at 20 MPa [L/min]")
        a1.legend(loc="upper left", bbox_to_anchor=(0.0, 0.86))
        a1.set_title("Internal leakage of a C5q EHA tracked online: progpy UKF at 1 kHz on "
                     "XJ (5 µm) and P12 (0.05 MPa)")
        a1.grid(alpha=0.3)

        tp = np.array([p["t"] for p in preds])
        rul = np.array([p["rul"] for p in preds])
        sd = np.array([p["rul_sd"] for p in preds])
        tt = np.linspace(0, t[-1], 50)
        truth = (LIMIT - true_leak(tt, dur)) / ((LEAK1 - LEAK0) / dur)
        a2.fill_between(tt, 0.8 * truth, 1.2 * truth, color="0.85", lw=0,
                        label="true ± 20 % (accuracy cone)")
        a2.plot(tt, truth, color="k", ls="--", lw=1.4, label="true time to limit")
        a2.errorbar(tp, rul, yerr=2 * sd, fmt="o", color="tab:purple", capsize=3, ms=4,
                    label="predicted (progpy UnscentedTransformPredictor), ± 2σ")
        a2.set_xlabel("operating time [s] (compressed: a drift of hundreds of hours shown in "
                      "seconds)")
        a2.set_ylabel("remaining time to the leakage limit [s]")
        top = np.nanmax(np.append(rul + 2 * sd, truth.max()))
        a2.set_ylim(0, min(top, 2.5 * truth.max()) * 1.05)
        a2.legend(loc="upper right")
        a2.grid(alpha=0.3)
        fig.tight_layout()
        path = Path(path)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=130, format="png")
        plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("outdir", type=Path)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=3.0)
    a = ap.parse_args(argv)
    if not a.outdir.is_dir():
        print(f"error: output folder {str(a.outdir)!r} does not exist", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    res = track(a.duration, a.seed)
    tconv = convergence_time(res["t"], res["est"], res["true"])
    preds = predict(res, [f * a.duration for f in (0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)])
    path = plot(res, preds, a.outdir / "health_monitoring.png", tconv)
    print(f"{res['t'].size} UKF updates; leakage within 10 % of the truth from t = {tconv:.3f} s "
          f"(of {a.duration:g} s)")
    err = np.abs(res["est"] - res["true"]) / res["true"]
    print(f"relative error after that: max {err[res['t'] >= tconv].max():.3f}" if np.isfinite(tconv)
          else "never stays within 10 %")
    for p in preds:
        print(f"t = {p['t']:.2f} s: predicted time to limit {p['rul']:.3f} ± {p['rul_sd']:.3f} s "
              f"(1σ), true {p['rul_true']:.3f} s, error {p['rul'] - p['rul_true']:+.3f} s")
    print(f"figure: {path} ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
