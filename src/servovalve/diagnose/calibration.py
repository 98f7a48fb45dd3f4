"""Calibration of the detection threshold on healthy records of the real system, and the
built-in test the validation uses (docs/diagnose.md).

Healthy "real" records are runs of the reference model (HF by default) on the record's inputs,
each with its own manufacturing spread of the nominal parameters (:data:`SPREAD`, uniform
±5 %) and seeded Gaussian sensor noise at the record's noise levels.

* The monitor's model error on these inputs is what the healthy monitor, the unit's spread
  fitted, leaves on them, averaged over the records; it is removed from every record
  diagnosed with this calibration (from each calibration record leave-one-out).
* Each corrected record is diagnosed by the monitor with single faults only; the evidence
  Δ_f = cost(healthy) − cost(fault f) of every fault fixes its scale q_f: the 90 % quantile
  of Δ_f on healthy records, at least the χ²(1) value 2.71 (the value noise alone would give
  when the monitor matched the real system).
* The threshold T on D = max_f Δ_f / q_f for the false-alarm rate α: D is heavy-tailed (a
  one-sided fault explains nothing on most healthy units and a part of the unit's spread on a
  few), so its tail above the 75 % quantile u is fitted by a generalised Pareto distribution
  with its shape ξ free (maximum likelihood, peaks over threshold):
  P(D > x) = 0.25·(1 + ξ(x − u)/σ)^(−1/ξ), and T solves P(D > T) = α. The 90 % interval of the
  false-alarm rate at T is the spread of that rate over tails refitted to bootstrap resamples
  of the calibration sample.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..params import InputWarning, ParameterError
from .core import SPREAD, SPREAD_FRACTION

__all__ = ["Calibration", "calibrate", "SPREAD", "bit_scenario", "real_records",
           "CHI2_90", "spread_overrides", "N_CALIBRATION", "OMNIBUS_ALPHA"]

#: χ²(1) 90 % quantile: the healthy scale of Δ_f with white noise and an exact monitor.
CHI2_90 = 2.7055
#: Solver step of the reference model's records [s].
REFERENCE_DT = 1e-5
_TAIL_Q = 0.75
#: Healthy records of a calibration by default: the tail fit above the 75 % quantile then has
#: 30 exceedances, enough to fit a heavy tail's shape (its bootstrap interval is reported).
N_CALIBRATION = 120
#: False-alarm rate of the goodness-of-fit test (the healthy monitor's Σr² against its healthy
#: distribution), beside the threshold's α on D: by the union bound a healthy record is called
#: faulty with at most α + OMNIBUS_ALPHA.
OMNIBUS_ALPHA = 0.001


@dataclass
class Calibration:
    """A detection calibration (see the module docstring).

    Attributes
    ----------
    key : str
        What it was made for (model, reference, inputs, signals, noise, faults, source).
    alpha : float
        False-alarm rate the threshold is set for (per record).
    threshold : float
        T on D = max_f Δ_f / q_f.
    scale : dict of str -> float
        q_f per fault [-] (units of Σ r²).
    d_healthy : list of float
        D of every calibration record (the sample T was fitted to).
    sev_healthy : dict of str -> list of float
        Fitted normalised severity of each fault on the healthy records.
    n : int
        Number of healthy records.
    seed : int
        Seed of the calibration records.
    sigma : dict of str -> float
        Noise levels of the records [SI].
    """

    key: str
    alpha: float
    threshold: float
    scale: dict[str, float]
    d_healthy: list[float]
    sev_healthy: dict[str, list[float]]
    n: int
    seed: int
    sigma: dict[str, float]
    model: str = ""
    reference: str = ""
    #: Σ r² of the healthy monitor (its spread fitted) on each calibration record
    cost_healthy: list[float] = dataclasses.field(default_factory=list)
    #: the monitor's model error on these inputs: mean over the healthy records of measured −
    #: healthy monitor (the unit's spread fitted), the record's signals stacked [SI]; empty:
    #: none removed
    model_error: list[float] = dataclasses.field(default_factory=list)
    #: what the model error was measured for (monitor, unit, inputs, signals, sampling)
    inputs_key: str = ""
    #: Δ_f of every fault on every calibration record (fault -> list) [-]
    delta_healthy: dict[str, list[float]] = dataclasses.field(default_factory=dict)
    #: the tail model of D: threshold u, shape ξ, scale σ, exceedance fraction ζ, and the
    #: 90 % interval of the false-alarm rate at T from a bootstrap of the calibration sample
    tail: dict[str, float] = dataclasses.field(default_factory=dict)
    #: the goodness-of-fit test's threshold on the healthy Σr² and its tail (:meth:`omnibus`)
    gof: dict[str, float] = dataclasses.field(default_factory=dict)

    def correction(self, st) -> np.ndarray | None:
        """The model error to remove from setup ``st``'s record, None when it was measured
        for other inputs, signals or another unit (then the threshold does not hold either)."""
        if not self.model_error or self.inputs_key != inputs_key(st):
            return None
        e = np.asarray(self.model_error, dtype=float)
        return e if e.size == st.meas.size else None

    @property
    def cost_ref(self) -> float:
        """Median healthy Σ r²: the residual level the scales q_f were measured at."""
        return float(np.median(self.cost_healthy)) if self.cost_healthy else math.nan

    def inflation(self, fault: str) -> float:
        """Variance inflation of a fault's severity over what noise alone gives: q_f / 2.71."""
        return max(1.0, self.scale.get(fault, CHI2_90) / CHI2_90)

    def omnibus(self) -> tuple[float, dict[str, float]]:
        """The goodness-of-fit threshold on the healthy monitor's Σr² for the false-alarm rate
        :data:`OMNIBUS_ALPHA` (the tail model of :func:`threshold_model` on the calibration's
        healthy Σr²) and its tail; (inf, {}) without them. A record beyond it holds something
        the healthy monitor does not explain, whether or not an examined fault does."""
        if "threshold" in self.gof:
            return self.gof["threshold"], self.gof
        if len(self.cost_healthy) < 20:
            return math.inf, {}
        # a sum of squares has a tail of the exponential type (ξ = 0, the Gumbel domain of the
        # χ²): a negative shape fitted to a few tens of exceedances would put the threshold at
        # the sample's largest value
        thr, tail = threshold_model(np.asarray(self.cost_healthy), OMNIBUS_ALPHA,
                                    seed=self.seed, free_shape=False)
        self.gof = dict(tail, threshold=thr, alpha=OMNIBUS_ALPHA)
        return thr, self.gof

    def empirical_rate(self, threshold: float | None = None) -> float:
        """Fraction of the calibration records with D above ``threshold`` (default T)."""
        t = self.threshold if threshold is None else threshold
        d = np.asarray(self.d_healthy)
        return float(np.mean(d > t)) if d.size else math.nan

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=1)

    @classmethod
    def from_json(cls, text: str) -> Calibration:
        d = json.loads(text)
        return cls(**d)

    def save(self, path: str | Path) -> Path:
        from ..io import atomic_write

        return atomic_write(path, self.to_json() + "\n")

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        try:
            return cls.from_json(Path(path).read_text(encoding="utf-8"))
        except (OSError, ValueError, TypeError) as exc:
            raise ParameterError(f"calibration file {str(path)!r} cannot be read: {exc}"
                                 ) from None


def bit_scenario(base=None):
    """The 2-s built-in test: the paper's 1-s sequence (position steps, the 4 kN load from
    0.2 s, the supply dip on [0.35, 0.45] s), then 1 s of a ±1 mm, 2 Hz sine about the last
    position with the load removed, recorded at 1 kHz."""
    from ..bench.profiles import Profile
    from ..bench.scenario import load_scenario

    sc = load_scenario(base)
    t = np.round(np.arange(1001, 2001) * 1e-3, 9)
    last = float(sc.com.v[-1])
    com = Profile(np.concatenate([sc.com.t, [1.0], t]),
                  np.concatenate([sc.com.v, [last], last + 1e-3 * np.sin(2 * np.pi * 2 * (t - 1))]),
                  "profiles.com", "m")
    fr_v = sc.fr.v
    fr = Profile(np.concatenate([sc.fr.t, [1.0, 1.0]]),
                 np.concatenate([fr_v, [fr_v[-1], 0.0]]), "profiles.fr", "N")
    return dataclasses.replace(sc.updated(numerics={"t_end": 2.0, "record_dt": 1e-3}),
                               com=com, fr=fr, name="bit")


def spread_overrides(scenario, rng: np.random.Generator, fraction: float = SPREAD_FRACTION
                     ) -> dict[str, dict[str, float]]:
    """Scenario overrides drawing one manufacturing spread (uniform ±``fraction``)."""
    over: dict[str, dict[str, float]] = {}
    for names in SPREAD.values():
        f = 1.0 + rng.uniform(-fraction, fraction)
        for n in names:
            sec, key = n.split(".")
            over.setdefault(sec, {})[key] = getattr(getattr(scenario, sec), key) * f
    return over


_OUT = {"t": "t_s", "Com": "com_m", "FR": "fr_n", "PSR": "psr_pa", "XJ": "xj_m",
        "DXJ": "dxj_m_s", "P12": "p12_pa", "XS": "xs_m", "I": "i_a"}


def real_records(scenario, units: list[dict[str, float]], spreads: list[dict], *,
                 reference: str = "HF", noise: dict[str, float] | None = None,
                 seed: int = 0, dt: float = REFERENCE_DT, sample_dt: float = 1e-3
                 ) -> list[dict[str, np.ndarray]]:
    """Records of the reference ("real") model: one per unit, with its faults (``units[i]``:
    fault name -> value) and its spread (``spreads[i]``: scenario overrides), sampled every
    ``sample_dt`` with seeded Gaussian noise ``noise`` (file column -> σ; None: noise-free).

    Returns a list of dicts of columns (the column names ``simulate`` writes, with ``i_a``)."""
    from ..batch import run_variants
    from ..faults import apply_faults

    m_rec = int(round(sample_dt / dt))
    sc = scenario.updated(numerics={"dt": dt, "record_dt": sample_dt})
    scs = []
    for faults, sp in zip(units, spreads, strict=True):
        base = sc.updated(sp) if sp else sc
        scs.append(apply_faults(base, faults, model=reference))
    sig = ["Com", "FR", "PSR", "XJ", "DXJ", "P12", "XS", "I"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InputWarning)
        rec, status, t_fail, _w = run_variants(reference, scs, sig, rec_every=m_rec)
    rng = np.random.default_rng(seed)
    out = []
    for i in range(len(scs)):
        if status[i] != 0:
            raise ParameterError(f"reference run {i} failed at t = {t_fail[i]:.4g} s")
        n = rec.shape[1]
        d = {"t_s": np.arange(n) * m_rec * dt}
        for j, s in enumerate(sig):
            v = rec[i, :, j].copy()
            col = _OUT[s]
            if noise and col in noise and noise[col] > 0:
                v = v + rng.normal(0.0, noise[col], v.size)
            d[col] = v
        out.append(d)
    return out


def _stamp() -> str:
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode() + b"\0" + p.read_bytes())
    return h.hexdigest()[:16]


def inputs_key(st) -> str:
    """Fingerprint of what a monitor's model error depends on: monitor, the unit's nominal
    parameters and the record's inputs (the scenario), the signals and the sample times."""
    from ..identify.result import to_toml

    h = hashlib.sha256()
    sc = st.nominal if getattr(st, "nominal", None) is not None else st.scenario
    for part in (st.model.name, to_toml(sc.to_dict()), ",".join(st.columns),
                 f"{st.t.size}:{float(st.t[0]):.9g}:{float(st.t[-1]):.9g}"):
        h.update(part.encode() + b"\0")
    return h.hexdigest()[:20]


def calibration_key(st, reference: str, n: int, seed: int, alpha: float) -> str:
    from ..identify.result import to_toml

    sig = {c: float(f"{v:.2g}") for c, v in st.sigma.items()}
    h = hashlib.sha256()
    for part in (st.model.name, reference, to_toml(st.scenario.to_dict()), json.dumps(sig),
                 ",".join(f.name for f in st.faults), str(n), str(seed), f"{alpha:g}",
                 _stamp()):
        h.update(part.encode() + b"\0")
    return h.hexdigest()[:20]


def cache_dir() -> Path:
    from .._jit import cache_root

    return cache_root().parent / "diagnose"


def tail_fit(d: np.ndarray, free_shape: bool = True) -> dict[str, float]:
    """Generalised Pareto fit (maximum likelihood) to the exceedances of the sample ``d`` over
    its :data:`_TAIL_Q` quantile: P(D > x) = ζ·(1 + ξ(x − u)/σ)^(−1/ξ); ``free_shape`` False:
    the exponential (ξ = 0, σ the mean excess)."""
    from scipy.stats import genpareto

    d = np.asarray(d, dtype=float)
    u = float(np.quantile(d, _TAIL_Q))
    exc = d[d > u] - u
    zeta = exc.size / d.size
    if exc.size < 5 or float(exc.mean()) <= 0 or not free_shape:
        return {"u": u, "xi": 0.0, "sigma": max(float(exc.mean()) if exc.size else 0.0, 1e-12),
                "zeta": max(zeta, 1e-12)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        xi, _loc, sig = genpareto.fit(exc, floc=0.0)
    # a shape below -0.5 is outside the regular maximum-likelihood range: the exponential
    if not (np.isfinite(xi) and np.isfinite(sig)) or xi < -0.5 or sig <= 0:
        xi, sig = 0.0, float(exc.mean())
    return {"u": u, "xi": float(xi), "sigma": float(sig), "zeta": float(zeta)}


def tail_quantile(tail: dict[str, float], alpha: float) -> float:
    """x with P(D > x) = alpha under the tail model (alpha below its exceedance fraction)."""
    u, xi, sig, zeta = tail["u"], tail["xi"], tail["sigma"], tail["zeta"]
    if abs(xi) < 1e-6:
        return u + sig * math.log(zeta / alpha)
    return u + sig / xi * ((zeta / alpha) ** xi - 1.0)


def tail_rate(tail: dict[str, float], x: float) -> float:
    """P(D > x) under the tail model (x above its threshold u)."""
    u, xi, sig, zeta = tail["u"], tail["xi"], tail["sigma"], tail["zeta"]
    z = max(x - u, 0.0) / sig
    if abs(xi) < 1e-6:
        return zeta * math.exp(-z)
    base = 1.0 + xi * z
    return 0.0 if base <= 0 else zeta * base ** (-1.0 / xi)


def threshold_model(d: np.ndarray, alpha: float, n_boot: int = 300, seed: int = 0,
                    free_shape: bool = True) -> tuple[float, dict[str, float]]:
    """The threshold T for the false-alarm rate ``alpha`` on the healthy sample ``d`` (a
    generalised Pareto tail, :func:`tail_fit`), and the tail with the 90 % interval of the
    false-alarm rate at T (bootstrap of ``d``: the rate each resampled tail gives at T)."""
    tail = tail_fit(d, free_shape)
    thr = tail_quantile(tail, alpha)
    rng = np.random.default_rng(seed)
    rates = []
    for _ in range(n_boot):
        rates.append(tail_rate(tail_fit(rng.choice(d, d.size, replace=True), free_shape), thr))
    lo, hi = np.quantile(rates, [0.05, 0.95]) if rates else (math.nan, math.nan)
    tail.update(rate_low=float(lo), rate_high=float(hi), n_boot=float(n_boot))
    return thr, tail


def calibrate(st, *, reference: str = "HF", n: int = N_CALIBRATION, seed: int = 1000,
              alpha: float = 0.005, progress=None) -> Calibration:
    """Calibrate the detection of setup ``st`` (a :class:`~.core.Setup`) on ``n`` healthy
    records of ``reference`` with the manufacturing spread and the record's noise levels.

    The record's inputs drive every run; the records differ only in spread and noise. The
    monitor's model error on these inputs (the mean over the records of measured − healthy
    monitor with the unit's spread fitted) is removed from each record, leave-one-out (the
    record's own noise not in its correction), before its hypotheses are fitted, as
    :func:`~servovalve.diagnose` removes it from the record it diagnoses."""
    from .core import fit_hypotheses, fit_unit

    if not 20 <= n:
        raise ParameterError(f"calibration n = {n} must be >= 20 healthy records")
    if not 0 < alpha < 0.25:
        raise ParameterError(f"false-alarm rate alpha = {alpha} must be in (0, 0.25)")
    rng = np.random.default_rng(seed)
    t = st.t
    steps = np.diff(t)
    sample_dt = float(np.median(steps))
    if not np.allclose(steps, sample_dt, rtol=1e-6, atol=1e-12):
        raise ParameterError("the calibration needs a record sampled at a constant interval")
    sc_ref = st.nominal if st.nominal is not None else st.scenario
    spreads = [spread_overrides(sc_ref, rng) for _ in range(n)]
    recs = []
    for i0 in range(0, n, 16):
        recs += real_records(sc_ref, [{}] * len(spreads[i0:i0 + 16]), spreads[i0:i0 + 16],
                             reference=reference, noise=st.sigma, seed=seed * 7919 + i0,
                             sample_dt=sample_dt)
    base = dataclasses.replace(st, scenario=sc_ref, cache={}, n_runs=0, kernel_wall=0.0,
                               nuisance=None, nominal=None, spread_u=None)
    ys = np.array([np.concatenate([r[c][: t.size] for c in st.columns]) for r in recs])
    # the model error: what the healthy monitor, its spread fitted to the unit, leaves on
    # each record, averaged over the units (a mean of the raw records would blur the spread's
    # timing shifts into it)
    res = np.empty_like(ys)
    for i, y in enumerate(ys):
        s1 = dataclasses.replace(base, meas=y, cache={}, notes=[])
        fit_unit(s1)
        y_h = s1.predict([((), ())])[0]
        if y_h is None:
            raise ParameterError(f"model {st.model.name}: the healthy monitor's run on "
                                 f"calibration record {i} fails")
        res[i] = y - y_h
    total = res.sum(axis=0)
    err = total / n
    # the leave-one-out correction carries the noise of n − 1 records
    scale = st.scale / math.sqrt(1.0 + 1.0 / (n - 1))
    deltas: dict[str, list[float]] = {f.name: [] for f in st.faults}
    sevs: dict[str, list[float]] = {f.name: [] for f in st.faults}
    c_h: list[float] = []
    for i, y in enumerate(ys):
        e_i = (total - res[i]) / (n - 1)
        s2 = dataclasses.replace(base, meas=y - e_i, scale=scale, cache={}, notes=[])
        healthy, singles, _d, _g = fit_hypotheses(s2, pairs=False)
        c_h.append(float(healthy.cost))
        for name, h in singles.items():
            deltas[name].append(float(healthy.cost - h.cost))
            sevs[name].append(float(h.severity[0]))
        if progress:
            progress(i + 1, n)
    q = {k: max(CHI2_90, float(np.quantile(v, 0.9))) for k, v in deltas.items()}
    d = np.max(np.array([np.asarray(deltas[k]) / q[k] for k in deltas]), axis=0)
    thr, tail = threshold_model(d, alpha, seed=seed)
    cal = Calibration(calibration_key(st, reference, n, seed, alpha), alpha, thr, q,
                      [float(x) for x in d], sevs, n, seed, dict(st.sigma), st.model.name,
                      reference, c_h, [float(x) for x in err], inputs_key(base), deltas, tail)
    cal.omnibus()
    return cal


def cached_calibration(st, *, reference: str = "HF", n: int = N_CALIBRATION,
                       seed: int = 1000,
                       alpha: float = 0.005, compute: bool = True) -> tuple[Calibration | None,
                                                                            str]:
    """The calibration for ``st`` from the cache, or computed and cached (``compute``).

    Returns the calibration (None if absent and not computed) and a note for the report."""
    key = calibration_key(st, reference, n, seed, alpha)
    path = cache_dir() / f"{key}.json"
    if path.is_file():
        try:
            return Calibration.load(path), f"calibration {key} read from the cache ({path})"
        except ParameterError:
            pass
    if not compute:
        return None, "no calibration"
    cal = calibrate(st, reference=reference, n=n, seed=seed, alpha=alpha)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        cal.save(path)
        note = f"calibration {key} computed ({n} healthy {reference} records) and cached"
    except OSError:
        note = f"calibration {key} computed ({n} healthy {reference} records), not cached"
    return cal, note


def describe(cal: Calibration) -> dict[str, Any]:
    return {"alpha": cal.alpha, "threshold": cal.threshold, "n": cal.n,
            "empirical": cal.empirical_rate()}
