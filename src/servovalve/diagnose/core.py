"""Fault diagnosis of one record: which fault, how severe (docs/diagnose.md).

The monitor model runs on the record's measured inputs (the same reconstruction as
:func:`servovalve.identify`) with the fault modes of :mod:`servovalve.faults` applied. Every
single-fault hypothesis is fitted with its severity free (a coarse grid of severities, then
secant Gauss-Newton steps), then the double faults among the best singles (2-D Gauss-Newton
from the single estimates). Every evaluation of an iteration runs, for every hypothesis at
once, in one lane-batched call of the kernel (:func:`servovalve.batch.run_variants`).

The evidence of a hypothesis is the drop of the cost Σ r² (normalised residuals, each signal
divided by its noise level) from the healthy monitor; it is divided by its spread on healthy
records of the *real* system (noise and the manufacturing spread, model error included, from
:mod:`.calibration`) and compared with a threshold calibrated there for a false-alarm rate.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..params import InputWarning, ParameterError

__all__ = ["DiagnoseError", "Hypothesis", "examined_faults", "setup", "fit_hypotheses",
           "GRID", "MONITOR_DT"]

#: Normalised severities of the coarse search of each single fault (0 = healthy, 1 = the
#: fault table's "severe" value); the negative side only for two-sided faults.
GRID = (0.0, 0.2, 0.5, 1.0, 2.0)
#: Default solver step of the monitor [s]: SQ against HF on the built-in test stays within
#: about the sensor noise at this step (docs/diagnose.md).
MONITOR_DT = 1e-4
#: Upper end of the severity search (normalised), below the fault's own bound.
S_MAX = 4.0
#: Signals fitted, file column -> batch record name (the current only with a command column).
SIGNALS = {"xj_m": "XJ", "dxj_m_s": "DXJ", "p12_pa": "P12", "p1_pa": "P1", "p2_pa": "P2",
           "xs_m": "XS", "i_a": "I"}
#: How many of the next best single faults are paired with the best one (double faults):
#: all of them (eight of the nine modes besides the best), since a weak second fault is often
#: not among the next few singles when the first one dominates the record.
N_PAIR = 8
#: The manufacturing spread of a unit's nominal parameters: scenario parameters varied
#: together (one factor per group), uniform within ±SPREAD_FRACTION of nominal. The monitor
#: takes it as a Gaussian prior of the same standard deviation (nuisance parameters profiled
#: out of every hypothesis); the calibration draws real units from it.
SPREAD = {"friction": ("jack.fsj", "jack.fdj"), "damping": ("jack.cj",),
          "bulk modulus": ("fluid.beta",), "clearance": ("hf.c_r",), "port width": ("hf.w",),
          "torque-motor frequency": ("ehsv.w_tm",)}
SPREAD_FRACTION = 0.05
#: The spread's support in prior standard deviations: uniform ±SPREAD_FRACTION is ±√3 σ.
U_MAX = math.sqrt(3.0)


class DiagnoseError(ParameterError):
    """A diagnosis cannot be carried out (named reason)."""


@dataclass
class Hypothesis:
    """One fitted fault hypothesis.

    Attributes
    ----------
    faults : tuple of str
        Fault modes (empty: healthy).
    severity : tuple of float
        Fitted normalised severities (0 healthy, 1 the fault table's severe value).
    cost : float
        Σ r² of the normalised residuals at the fit [-].
    sd : tuple of float
        Standard errors of the severities from the secant Jacobian, noise only [-].
    """

    faults: tuple[str, ...]
    severity: tuple[float, ...]
    cost: float
    sd: tuple[float, ...] = ()
    y: np.ndarray | None = field(default=None, repr=False)

    @property
    def name(self) -> str:
        return " + ".join(self.faults) if self.faults else "healthy"


@dataclass
class Setup:
    """Everything fixed during a diagnosis: model, inputs, data, noise levels, sampling."""

    model: Any
    scenario: Any
    faults: list[Any]
    refused: dict[str, str]
    columns: list[str]
    sigma: dict[str, float]
    meas: np.ndarray
    scale: np.ndarray
    k: np.ndarray
    w: np.ndarray
    rec_every: int
    t: np.ndarray
    source: str
    notes: list[str]
    n_runs: int = 0
    kernel_wall: float = 0.0
    cache: dict = field(default_factory=dict, repr=False)
    #: nuisance Jacobian (normalised residuals per prior standard deviation), None: no spread
    nuisance: np.ndarray | None = field(default=None, repr=False)
    _m: np.ndarray | None = field(default=None, repr=False)
    _u0: np.ndarray | None = field(default=None, repr=False)
    #: the unit before its spread was fitted, and the fitted spread (prior σ)
    nominal: Any = field(default=None, repr=False)
    spread_u: np.ndarray | None = field(default=None, repr=False)

    def set_nuisance(self, jac: np.ndarray, u0: np.ndarray | None = None) -> None:
        """Profile the manufacturing spread out of every residual.

        ``jac``: the nuisance Jacobian (normalised residuals per prior σ of each spread
        factor) at the unit's fitted spread ``u0`` (in prior σ; the prior is centred on the
        nominal unit, u = 0). The cost of a residual r is then
        min_δ |r + Jδ|² + |u0 + δ|², the squared norm of the affine map
        L r = [r + Jδ*; u0 + δ*] with δ* = −M (Jᵀ r + u0), M = (JᵀJ + I)⁻¹."""
        self.nuisance = jac
        self._m = np.linalg.inv(jac.T @ jac + np.eye(jac.shape[1]))
        self._u0 = np.zeros(jac.shape[1]) if u0 is None else np.asarray(u0, dtype=float)

    def lin(self, dr: np.ndarray) -> np.ndarray:
        """The linear part of the map L, for differences of residuals (Jacobian columns)."""
        if self.nuisance is None:
            return dr
        d = self._m @ (self.nuisance.T @ dr)
        return np.concatenate([dr - self.nuisance @ d, -d])

    def resid(self, y: np.ndarray) -> np.ndarray:
        r = (y - self.meas) * self.scale
        if self.nuisance is None:
            return r
        d = -self._m @ (self.nuisance.T @ r + self._u0)
        return np.concatenate([r + self.nuisance @ d, self._u0 + d])

    def values(self, faults: tuple[str, ...], sev: tuple[float, ...]) -> dict[str, float]:
        fm = {f.name: f for f in self.faults}
        return {n: fm[n].value_at(s) for n, s in zip(faults, sev, strict=True)}

    def predict(self, points: list[tuple[tuple[str, ...], tuple[float, ...]]]
                ) -> list[np.ndarray | None]:
        """Model outputs at the sample times (stacked signals) for each (faults, severities);
        None for a point the tables refuse or whose run fails."""
        from ..batch import run_variants
        from ..faults import apply_faults

        out: list[np.ndarray | None] = [None] * len(points)
        todo, scs = [], []
        for i, (fs, sv) in enumerate(points):
            key = (fs, tuple(round(float(s), 12) for s in sv))
            if key in self.cache:
                out[i] = self.cache[key]
                continue
            try:
                scs.append(apply_faults(self.scenario, self.values(fs, sv), model=self.model))
                todo.append((i, key))
            except ParameterError:
                self.cache[key] = None
        if scs:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", InputWarning)
                rec, status, _tf, kw = run_variants(
                    self.model, scs, [SIGNALS[c] for c in self.columns],
                    rec_every=self.rec_every)
            self.n_runs += len(scs)
            self.kernel_wall += kw
            for j, (i, key) in enumerate(todo):
                y = None
                if status[j] == 0:
                    s = rec[j]
                    y = (s[self.k] * (1.0 - self.w)[:, None]
                         + s[self.k + 1] * self.w[:, None]).T.reshape(-1)
                    if not np.all(np.isfinite(y)):
                        y = None
                self.cache[key] = y
                out[i] = y
        return out

    def cost(self, y: np.ndarray | None) -> float:
        if y is None:
            return math.inf
        r = self.resid(y)
        return float(r @ r)

    def bounds(self, name: str) -> tuple[float, float]:
        """Normalised severity range searched for fault ``name``."""
        f = next(f for f in self.faults if f.name == name)
        a, b = sorted((f.severity_of(f.bounds[0]), f.severity_of(f.bounds[1])))
        return max(a, -S_MAX), min(b, S_MAX)


def examined_faults(model, faults: str | list[str] | None, gains_mode: str
                    ) -> tuple[list[Any], dict[str, str]]:
    """The fault modes to examine and, by name, those the monitor cannot represent (reason).

    ``None`` or ``"all"``: every fault mode except those that change a measured input (a
    ``profiles.*`` parameter such as the supply pressure, which the record carries itself)."""
    from ..faults import FAULTS, get_fault

    if faults is None or faults == "all" or faults == ["all"]:
        modes = [f for f in FAULTS.values()
                 if not all(c.startswith("profiles.") for c in f.changes)]
    else:
        names = faults.split(",") if isinstance(faults, str) else list(faults)
        modes = []
        for n in names:
            f = get_fault(n.strip())
            if f not in modes:
                modes.append(f)
    ok, refused = [], {}
    for f in modes:
        why = f.supports(model, gains_mode)
        if why:
            refused[f.name] = why
        else:
            ok.append(f)
    return ok, refused


def setup(record: Any, model: str = "SQ", faults: str | list[str] | None = None,
          scenario=None, noise: dict[str, float] | None = None, dt: float | None = None
          ) -> Setup:
    """Read and validate the record, rebuild its inputs, pick the signals and noise levels."""
    from ..bench.scenario import Scenario, load_scenario
    from ..identify.core import FitError, prepare
    from ..identify.data import load_measurements, noise_estimate, signal_key
    from ..valves.registry import get_model

    m = get_model(model)
    why = m.refusal("diagnose")
    if why:
        raise DiagnoseError(why)
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if dt is None:
        dt = MONITOR_DT
    meas = load_measurements(record)
    noise = {signal_key(k) if k not in ("i_a", "i", "current") else "i_a": float(v)
             for k, v in (noise or {}).items()}
    cur_noise = noise.pop("i_a", None)
    cols = [c for c in meas.outputs if c in SIGNALS and (m.strategy.has_ports or
                                                          c not in ("p1_pa", "p2_pa"))]
    if not cols:
        raise DiagnoseError(f"{meas.source}: no measured signal that model {m.name} computes")
    # the inputs through identify's reconstruction; the start-at-rest check is not asked of a
    # faulty unit, which may leave rest at once (a null bias), as the monitor then does too
    other = [c for c in cols if c != "xj_m"] or cols
    lean = dataclasses.replace(meas, outputs={other[0]: meas.outputs[other[0]]},
                               xj_for_command=meas.outputs.get("xj_m", meas.xj_for_command))
    try:
        prob = prepare(lean, m.name, ["jack.mass"], sc, None, None, "range", None, dt,
                       inputs="auto")
    except FitError as exc:
        raise DiagnoseError(str(exc)) from None
    modes, refused = examined_faults(m, faults, prob.scenario.gains_mode)
    if not modes:
        raise DiagnoseError(f"model {m.name} can represent none of the fault modes asked: "
                            + "; ".join(refused.values()))
    notes = list(prob.notes)
    outputs = dict(meas.outputs)
    if meas.current is not None and meas.inputs["com"] is not None:
        # the measured current is an output too when the command is known
        outputs["i_a"] = meas.current
        cols.append("i_a")
        if cur_noise is not None:
            noise["i_a"] = cur_noise
    sigma = {}
    for c in list(cols):
        if c in noise:
            sigma[c] = noise[c]
            continue
        est, noisy = noise_estimate(outputs[c])
        if noisy and est > 0:
            sigma[c] = est
        else:
            cols.remove(c)
            notes.append(f"{c} not used: no noise can be estimated on it (give --noise {c}=...)")
    if not cols:
        raise DiagnoseError(f"{meas.source}: no signal with a known or estimable noise level")
    y = np.concatenate([outputs[c] for c in cols])
    scale = np.concatenate([np.full(meas.n, 1.0 / sigma[c]) for c in cols])
    return Setup(m, prob.scenario, modes, refused, cols, sigma, y, scale, prob.k, prob.w,
                 prob.rec_every, meas.t, meas.source, notes)


def _grid(st: Setup, name: str) -> list[float]:
    lo, hi = st.bounds(name)
    pts = [s for s in GRID if lo <= s <= hi]
    pts += [-s for s in GRID if s > 0 and lo <= -s <= hi]
    return sorted(pts)


def _refine_1d(st: Setup, cands: dict[str, dict[float, float]], rounds: int = 2) -> None:
    """Secant Gauss-Newton steps from the best grid point of each single fault, all faults in
    one lane call per round."""
    for _ in range(rounds):
        pts, who = [], []
        for name, tab in cands.items():
            s_sorted = sorted(tab)
            best = min(tab, key=tab.get)
            i = s_sorted.index(best)
            lo, hi = st.bounds(name)
            # parabola through the best point and its neighbours (a one-sided step at a bound)
            nb = [s for s in s_sorted[max(0, i - 1): i + 2]]
            if len(nb) < 3:
                if i == 0:
                    nb = s_sorted[:3]
                else:
                    nb = s_sorted[-3:]
            if len(nb) < 3:
                continue
            x = np.array(nb)
            c = np.array([tab[s] for s in nb])
            try:
                a2, a1, _a0 = np.polyfit(x, c, 2)
            except (np.linalg.LinAlgError, ValueError):
                continue
            if a2 > 0:
                s_new = -a1 / (2 * a2)
            else:
                s_new = best
            s_new = float(np.clip(s_new, max(lo, x.min()), min(hi, x.max())))
            if all(abs(s_new - s) > 1e-4 for s in tab):
                pts.append(((name,), (s_new,)))
                who.append((name, s_new))
        if not pts:
            return
        for (name, s), y in zip(who, st.predict(pts), strict=True):
            cands[name][s] = st.cost(y)


def _sd_1d(st: Setup, name: str, s: float, tab: dict[float, float]) -> float:
    """Standard error of a single fault's severity (noise only) from a secant between the
    evaluated severities nearest to ``s`` (no new run)."""
    pts = sorted(tab, key=lambda x: abs(x - s))
    ys = {}
    for x in pts[:4]:
        ys[x] = st.cache.get(((), ()) if x == 0.0 else ((name,), (round(float(x), 12),)))
    near = [x for x in pts[:4] if ys[x] is not None]
    if len(near) < 2:
        return math.inf
    lo_, hi_ = min(near[:2]), max(near[:2])
    if hi_ <= lo_:
        return math.inf
    j = st.lin((ys[hi_] - ys[lo_]) * st.scale) / (hi_ - lo_)
    jj = float(j @ j)
    return 1.0 / math.sqrt(jj) if jj > 0 else math.inf


def _fit_pairs(st: Setup, singles: dict[str, Hypothesis], pairs: list[tuple[str, str]],
               iters: int = 3) -> dict[tuple[str, str], Hypothesis]:
    """2-D Gauss-Newton for each pair from the better of its single estimates, batched."""
    cur: dict[tuple[str, str], tuple[np.ndarray, float, np.ndarray | None]] = {}
    start_pts = []
    for a, b in pairs:
        start_pts.append(((a, b), (singles[a].severity[0], singles[b].severity[0])))
    ys = st.predict(start_pts)
    for (a, b), (_f, sv), y in zip(pairs, start_pts, ys, strict=True):
        opts = [(np.array(sv), st.cost(y), y),
                (np.array([singles[a].severity[0], 0.0]), singles[a].cost, singles[a].y),
                (np.array([0.0, singles[b].severity[0]]), singles[b].cost, singles[b].y)]
        cur[(a, b)] = min(opts, key=lambda o: o[1])
    h = 0.05
    lam = {p: 1e-3 for p in pairs}
    jac: dict[tuple[str, str], np.ndarray] = {}
    for _ in range(iters):
        pts, tags = [], []
        for p in pairs:
            u, _c, _y = cur[p]
            for j in range(2):
                lo, hi = st.bounds(p[j])
                v = u.copy()
                v[j] = u[j] + h if u[j] + h <= hi else u[j] - h
                pts.append((p, tuple(v)))
                tags.append((p, j, v[j] - u[j]))
        ys = st.predict(pts)
        for (p, j, d), y in zip(tags, ys, strict=True):
            y0 = cur[p][2]
            col = None if (y is None or y0 is None) else st.lin((y - y0) * st.scale) / d
            if p not in jac:
                jac[p] = np.zeros(((st.meas.size if col is None else col.size), 2))
            if col is not None:
                jac[p][:, j] = col
        steps, stags = [], []
        for p in pairs:
            u, _c, y0 = cur[p]
            if y0 is None:
                continue
            r = st.resid(y0)
            jm = jac[p]
            if jm.shape[0] != r.size:
                continue
            a_ = jm.T @ jm
            g = jm.T @ r
            try:
                du = -np.linalg.solve(a_ + lam[p] * np.diag(np.diag(a_) + 1e-12), g)
            except np.linalg.LinAlgError:
                continue
            lo = np.array([st.bounds(p[0])[0], st.bounds(p[1])[0]])
            hi = np.array([st.bounds(p[0])[1], st.bounds(p[1])[1]])
            du = np.clip(du, -1.0, 1.0)
            v = np.clip(u + du, lo, hi)
            steps.append((p, tuple(v)))
            stags.append((p, v))
        if not steps:
            break
        for (p, v), y in zip(stags, st.predict(steps), strict=True):
            c = st.cost(y)
            if c < cur[p][1]:
                cur[p] = (v, c, y)
                lam[p] = max(lam[p] / 10, 1e-6)
            else:
                lam[p] *= 10
    out = {}
    for p in pairs:
        u, c, y = cur[p]
        sd = (math.inf, math.inf)
        if p in jac:
            a_ = jac[p].T @ jac[p]
            try:
                cov = np.linalg.inv(a_)
                sd = tuple(float(math.sqrt(max(cov[i, i], 0.0))) for i in range(2))
            except np.linalg.LinAlgError:
                pass
        out[p] = Hypothesis(p, (float(u[0]), float(u[1])), c, sd, y)
    return out


def _spread_scenario(sc, factors: np.ndarray):
    over: dict[str, dict[str, float]] = {}
    for f, names in zip(factors, SPREAD.values(), strict=True):
        for n in names:
            sec, key = n.split(".")
            over.setdefault(sec, {})[key] = getattr(getattr(sc, sec), key) * float(f)
    return sc.updated(over)


def _outputs(st: Setup, scs: list) -> list[np.ndarray | None]:
    from ..batch import run_variants

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InputWarning)
        rec, status, _tf, kw = run_variants(st.model, scs, [SIGNALS[c] for c in st.columns],
                                            rec_every=st.rec_every)
    st.n_runs += len(scs)
    st.kernel_wall += kw
    out = []
    for j in range(len(scs)):
        if status[j] != 0:
            out.append(None)
            continue
        s = rec[j]
        out.append((s[st.k] * (1.0 - st.w)[:, None] + s[st.k + 1] * st.w[:, None]).T.reshape(-1))
    return out


def fit_unit(st: Setup, iters: int = 3) -> np.ndarray:
    """The unit's own nominal parameters within the manufacturing spread: Gauss-Newton on the
    healthy monitor with the spread factors free under their Gaussian prior (σ =
    SPREAD_FRACTION/√3 each), a secant over one σ per factor, all runs of an iteration in one
    lane call. Sets ``st.scenario`` to the fitted unit and its nuisance Jacobian there;
    returns the factors."""
    sd = SPREAD_FRACTION / math.sqrt(3.0)
    npar = len(SPREAD)
    u = np.zeros(npar)  # factors = 1 + sd*u
    base = st.scenario
    jac = None
    y0 = None
    for it in range(iters + 1):
        pts = [u] + [u + np.eye(npar)[j] for j in range(npar)]
        ys = _outputs(st, [_spread_scenario(base, 1 + sd * p) for p in pts])
        if ys[0] is None:
            break
        y0 = ys[0]
        jac = np.stack([np.zeros(y0.size) if y is None else (y - y0) * st.scale
                        for y in ys[1:]], axis=1)
        if it == iters:
            break
        r = (y0 - st.meas) * st.scale
        a = jac.T @ jac + np.eye(npar)
        du = -np.linalg.solve(a, jac.T @ r + u)
        u_new = np.clip(u + du, -U_MAX, U_MAX)
        y1 = _outputs(st, [_spread_scenario(base, 1 + sd * u_new)])[0]
        if y1 is None:
            break
        r1 = (y1 - st.meas) * st.scale
        if float(r1 @ r1 + u_new @ u_new) < float(r @ r + u @ u):
            u = u_new
        else:
            break
    st.nominal = base
    st.spread_u = u
    st.scenario = _spread_scenario(base, 1 + sd * u)
    st.cache.clear()
    if jac is not None:
        st.set_nuisance(jac, u)
    st.notes.append("unit's spread factors fitted: " + ", ".join(
        f"{k} {1 + sd * v:.4f}" for k, v in zip(SPREAD, u, strict=True)))
    return 1 + sd * u


def refine_joint(st: Setup, h: Hypothesis, iters: int = 3) -> Hypothesis:
    """The hypothesis' severities fitted together with the unit's spread: Gauss-Newton with
    Levenberg damping on [spread factors in prior σ, severities], the prior on the spread
    only. The spread's columns of the Jacobian are secants over one σ at the hypothesis'
    start, the severities' secants over 0.05 at the current point, so an iteration costs
    k + 1 runs (one lane call and a trial run). The standard errors are the
    severities' marginal ones, the spread's uncertainty included."""
    from ..faults import apply_faults

    if st.nominal is None or st.nuisance is None or not h.faults:
        return h
    sd = SPREAD_FRACTION / math.sqrt(3.0)
    nu, k = st.nuisance.shape[1], len(h.faults)
    if nu != len(SPREAD):
        return h
    lo = np.r_[np.full(nu, -U_MAX), [st.bounds(f)[0] for f in h.faults]]
    hi = np.r_[np.full(nu, U_MAX), [st.bounds(f)[1] for f in h.faults]]

    def scen(p):
        return apply_faults(_spread_scenario(st.nominal, 1 + sd * p[:nu]),
                            st.values(h.faults, tuple(p[nu:])), model=st.model)

    def total(y, p):
        r = (y - st.meas) * st.scale
        return float(r @ r + p[:nu] @ p[:nu]), r

    p = np.r_[st.spread_u, h.severity]
    try:
        y0 = _outputs(st, [scen(p)])[0]
    except ParameterError:
        return h
    if y0 is None:
        return h
    c0, r0 = total(y0, p)
    lam = 1e-3
    prior = np.r_[np.ones(nu), np.zeros(k)]
    jac = None
    # the spread's columns at the hypothesis' start (one σ each), kept for the iterations
    try:
        yn = _outputs(st, [scen(p + np.r_[np.eye(nu)[j], np.zeros(k)]) for j in range(nu)])
    except ParameterError:
        yn = [None]
    if any(y is None for y in yn):
        jn = st.nuisance
    else:
        jn = np.stack([(y - y0) * st.scale for y in yn], axis=1)
    for it in range(iters + 1):
        pts, dsv = [], []
        for j in range(k):
            q = p.copy()
            d = 0.05 if p[nu + j] + 0.05 <= hi[nu + j] else -0.05
            q[nu + j] += d
            pts.append(q)
            dsv.append(d)
        try:
            ys = _outputs(st, [scen(q) for q in pts])
        except ParameterError:
            break
        if any(y is None for y in ys):
            break
        jac = np.concatenate([jn, np.stack([(y - y0) * st.scale / d for y, d in
                                                     zip(ys, dsv, strict=True)], axis=1)],
                             axis=1)
        if it == iters:
            break
        a = jac.T @ jac + np.diag(prior)
        g = jac.T @ r0 + prior * p
        moved = False
        for _ in range(2):
            dp = -np.linalg.solve(a + lam * np.diag(np.diag(a) + 1e-12), g)
            q = np.clip(p + dp, lo, hi)
            try:
                y1 = _outputs(st, [scen(q)])[0]
            except ParameterError:
                y1 = None
            if y1 is not None:
                c1, r1 = total(y1, q)
                if c1 < c0:
                    p, y0, c0, r0, lam, moved = q, y1, c1, r1, max(lam / 10, 1e-6), True
                    break
            lam *= 10
        if not moved:
            break
    if jac is None:
        return h
    try:
        cov = np.linalg.inv(jac.T @ jac + np.diag(prior))
        sds = tuple(float(math.sqrt(max(cov[nu + i, nu + i], 0.0))) for i in range(k))
    except np.linalg.LinAlgError:
        sds = tuple(math.inf for _ in range(k))
    return Hypothesis(h.faults, tuple(float(x) for x in p[nu:]), c0, sds, y0)


def fit_hypotheses(st: Setup, pairs: bool = True, rank=None, spread: bool = True
                   ) -> tuple[Hypothesis, dict[str, Hypothesis], dict[tuple[str, str], Hypothesis],
                              dict[str, dict[float, float]]]:
    """Fit the healthy monitor, every single fault and the pairs among the best singles.

    ``rank(healthy, singles) -> list of names`` orders the singles for pairing (default: by
    cost); the first is paired with each of the next :data:`N_PAIR`.

    Returns
    -------
    healthy, singles, doubles, grid costs (fault -> severity -> cost).
    """
    y0 = st.predict([((), ())])[0]
    if y0 is None:
        raise DiagnoseError(f"model {st.model.name}: the healthy monitor's run on the record's "
                            "inputs fails; check the scenario (numerics.dt, parameters)")
    if spread and st.nuisance is None:
        fit_unit(st)
        y0 = st.predict([((), ())])[0]
    healthy = Hypothesis((), (), st.cost(y0), (), y0)
    pts, who = [], []
    for f in st.faults:
        for s in _grid(st, f.name):
            if s == 0.0:
                continue
            pts.append(((f.name,), (s,)))
            who.append((f.name, s))
    cands: dict[str, dict[float, float]] = {f.name: {0.0: healthy.cost} for f in st.faults}
    for (name, s), y in zip(who, st.predict(pts), strict=True):
        cands[name][s] = st.cost(y)
    _refine_1d(st, cands)
    singles: dict[str, Hypothesis] = {}
    for f in st.faults:
        tab = cands[f.name]
        s = min(tab, key=tab.get)
        y = y0 if s == 0.0 else st.predict([((f.name,), (s,))])[0]
        singles[f.name] = Hypothesis((f.name,), (s,), tab[s], (_sd_1d(st, f.name, s, tab),), y)
    doubles: dict[tuple[str, str], Hypothesis] = {}
    if pairs and len(singles) >= 2:
        # forward selection: the best single with each of the next N_PAIR singles
        order = rank(healthy, singles) if rank else sorted(singles, key=lambda n: singles[n].cost)
        plist = [(order[0], b) for b in order[1:N_PAIR + 1]]
        doubles = _fit_pairs(st, singles, plist)
    return healthy, singles, doubles, cands


def elapsed(t0: float) -> float:
    return time.perf_counter() - t0
