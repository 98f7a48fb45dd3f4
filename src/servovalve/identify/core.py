"""Time-domain identification: least squares on the bench driven by measured inputs.

The model is run on the measured inputs (profiles through the samples, steps where an input
jumps between constant runs, see :func:`.data.step_changes`) at the
scenario's solver step and compared with the measured outputs at their sample times. Each
evaluation runs the base point and every finite-difference neighbour of the Jacobian side by
side in the lane kernel (:func:`servovalve.batch.simulate_batch`, one compiled call), so a
Jacobian costs about as much as a few single runs, not one Python-level simulation per column.
The derivation of the intervals and of the identifiability warnings is in docs/identify.md.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..params import InputWarning, ParameterError
from .data import (
    INPUT_MODES,
    Measurements,
    load_measurements,
    noise_estimate,
    signal_key,
    step_changes,
)
from .space import FreeParameter, free_parameters, start_points

__all__ = ["identify", "FitError", "SIGNAL_OF", "prepare"]

#: Data column -> batch record signal.
SIGNAL_OF = {"xj_m": "XJ", "dxj_m_s": "DXJ", "p12_pa": "P12", "p1_pa": "P1", "p2_pa": "P2",
             "xs_m": "XS"}
_PORT_SIGNALS = ("p1_pa", "p2_pa")
#: Signals of the first stage of a staged search (the positions).
_POSITION_SIGNALS = ("xj_m", "xs_m")
_MAX_RECORD_BYTES = 2e9  # lanes x samples x signals of one evaluation
#: Near-singular combination: smallest singular value of the column-normalised Jacobian below
#: this fraction of the largest (columns closer than 1e-6 in angle squared: the data cannot
#: tell the parameters apart).
SINGULAR_TOL = 1e-3
#: Poorly determined: a parameter or a combination whose 95 % half-width in internal
#: coordinates exceeds this (a factor e = 2.7 for a log parameter, 100 % of the start value's
#: scale for a linear one).
WIDE_TOL = 1.0
#: Half-span of the secant Jacobian behind the intervals, in standard errors
#: (:func:`interval_jacobian`).
SECANT_SPAN = 3.0
#: Finite-difference steps (internal coordinates) of the coarse stages that precede the search
#: at ``fd_step`` on every fitted signal, widest first: slopes over a tenth and three hundredths
#: of a unit follow the trend of a cost that is rough on the scale of ``fd_step``.
COARSE_STEPS = (0.1, 0.03)
#: Lag-1 autocorrelation of a signal's residuals above which the errors are not independent.
AUTOCORR_TOL = 0.5


class FitError(ParameterError):
    """A fit cannot start or cannot be carried out (named reason)."""


@dataclass
class _Problem:
    """Everything fixed during a fit: model, base scenario, data, weights, sampling."""

    model: Any
    scenario: Any
    params: list[FreeParameter]
    meas: Measurements
    columns: list[str]
    sigma: dict[str, float]
    weights: dict[str, float]
    k: np.ndarray
    w: np.ndarray
    rec_every: int
    fd_step: float
    threads: int | None
    notes: list[str]


def _profiles(meas: Measurements, com: np.ndarray, inputs: str
              ) -> tuple[dict[str, Any], dict[str, int]]:
    """Input profiles through the samples, and the number of steps placed in each.

    A change of value between samples k − 1 and k is either a ramp (linear interpolation) or a
    step at t_k, the first sample that shows the new value (:func:`.data.step_changes` decides
    which for ``inputs``). Interior points of constant runs are dropped: no value the bench
    evaluates changes, so the profile is exact and the scenario file small."""
    from ..bench.profiles import Profile
    from ..bench.scenario import PROFILES

    out, n_steps = {}, {}
    for name, v in (("com", com), ("fr", meas.inputs["fr"]), ("psr", meas.inputs["psr"])):
        t = meas.t
        ch = step_changes(v, inputs)
        n_steps[name] = int(ch.size)
        if ch.size:
            t = np.insert(t, ch, t[ch])
            v = np.insert(v, ch, v[ch - 1])
        keep = np.ones(v.size, dtype=bool)
        keep[1:-1] = ~((v[1:-1] == v[:-2]) & (v[1:-1] == v[2:]))
        t, vv = t[keep], v[keep]
        if np.all(vv == vv[0]):
            t, vv = t[:1], vv[:1]
        out[name] = Profile(t, vv, f"profiles.{name}", PROFILES[name][0])
    return out, n_steps


def prepare(data: Any, model: str, free: list[str], scenario=None, signals=None,
            weights: dict[str, float] | None = None, normalise: str = "auto",
            noise: dict[str, float] | None = None, dt: float | None = None,
            fd_step: float = 1e-3, threads: int | None = 1, inputs: str = "auto"
            ) -> _Problem:
    """Validate everything a fit needs (data, model, parameters, weights) before any run."""

    from ..bench.run import run_valve
    from ..bench.scenario import Scenario, load_scenario
    from ..valves.registry import get_model

    m = get_model(model)
    if inputs not in INPUT_MODES:
        raise FitError(f"inputs = {inputs!r}: choose auto (a step where a value jumps between "
                       "constant runs, linear elsewhere), linear (interpolate between samples) "
                       "or hold (each value held until the next sample)")
    meas = data if isinstance(data, Measurements) else load_measurements(data, signals)
    notes = list(meas.notes)
    if scenario is None or not isinstance(scenario, Scenario):
        sc = load_scenario(scenario)
    else:
        sc = scenario
    if dt is not None:
        sc = sc.updated(numerics={"dt": dt})
    step = sc.numerics.dt
    cols = list(meas.outputs)
    if not m.strategy.has_ports:
        asked = [c for c in cols if c in _PORT_SIGNALS]
        if asked and signals is not None:
            raise FitError(f"model {m.name} has no port pressures; it cannot be fitted to "
                           f"{', '.join(asked)} (fit p12_pa, or use a model with ports)")
        if asked:
            notes.append(f"{', '.join(asked)} not fitted: model {m.name} has no port pressures")
        cols = [c for c in cols if c not in _PORT_SIGNALS]
    if not cols:
        raise FitError(f"no measured signal that model {m.name} computes")
    # the command: measured, or rebuilt from the current (see docs/identify.md)
    com = meas.inputs["com"]
    if com is None:
        if meas.current is None:
            raise FitError(f"{meas.source}: neither com_m nor i_a")
        xj = meas.outputs.get("xj_m", meas.xj_for_command)
        if xj is None:
            raise FitError(f"{meas.source}: a record with the current i_a instead of the command "
                           "com_m needs the measured position xj_m too (the command is rebuilt "
                           "as com = xj + i/GA)")
        if any(p == "controller.ga" for p in free):
            raise FitError("controller.ga cannot be fitted to a record without the command "
                           "com_m: the command rebuilt from the current depends on it")
        com = xj + meas.current / sc.controller.ga
        notes.append("no command column: com = xj_m + i_a/controller.ga rebuilt from the "
                     "measured current (the model's own position error is fed back)")
    t_last = float(meas.t[-1])
    n_steps = max(1, math.ceil(t_last / step - 1e-9))
    over = {"dt": step, "t_end": n_steps * step, "record_dt": step}
    try:
        # replace() validates the measured inputs against the scenario's bounds
        profs, n_held = _profiles(meas, com, inputs)
        sc = dataclasses.replace(sc.updated(numerics=over), **profs,
                                 name="fitted" if sc.name in ("custom", "paper") else sc.name)
    except ParameterError as exc:
        raise FitError(f"{meas.source}: the measured inputs cannot drive the bench: {exc}"
                       ) from None
    if inputs == "auto":
        held = [f"{name} {n} step{'s' if n != 1 else ''}" for name, n in n_held.items() if n]
        notes.append("inputs auto: a value that jumps between constant runs is a step at the "
                     "first sample showing the new value, any other change is interpolated "
                     "linearly" + (f" ({', '.join(held)} held)" if held else
                                   " (no step found: every input linear)"))
    if sc.n_steps != n_steps:
        raise FitError(f"internal: {n_steps} steps expected, scenario has {sc.n_steps}")
    n_lanes = 1 + 2 * len(free)
    rec_bytes = n_lanes * (n_steps + 1) * len(cols) * 8.0
    if rec_bytes > _MAX_RECORD_BYTES:
        raise FitError(f"the record ({t_last:g} s at numerics.dt = {step:g} s, {len(cols)} "
                       f"signals, {n_lanes} runs per evaluation) needs {rec_bytes / 1e9:.3g} GB; "
                       "fit a shorter record, fewer signals, or use a coarser numerics.dt")
    valve = run_valve(m, sc)
    params = free_parameters(list(free), sc, valve.gains if m.strategy.needs_gains else None)
    # sample times on the record grid: row j at j*m*dt. A record sampled on a whole multiple m
    # of the step is recorded every m steps and read exactly; any other one every step and
    # interpolated linearly between steps
    q = meas.t / step
    m_rec = max(1, int(round(float(np.min(np.diff(meas.t))) / step)))
    qm = q / m_rec
    if m_rec > 1 and not np.all(np.abs(qm - np.round(qm)) < 1e-6):
        m_rec, qm = 1, q
    n_rec = n_steps // m_rec + 1
    k = np.clip(np.floor(qm + 1e-9).astype(np.int64), 0, n_rec - 2)
    w = np.clip(qm - k, 0.0, 1.0)
    w[np.abs(w) < 1e-9] = 0.0
    # normalisation of each signal
    if normalise not in ("auto", "noise", "range"):
        raise FitError(f"normalise = {normalise!r}: choose auto, noise or range")
    sigma: dict[str, float] = {}
    noise = {signal_key(s): float(v) for s, v in (noise or {}).items()}
    for c in cols:
        y = meas.outputs[c]
        rng = float(y.max() - y.min())
        est, noisy = noise_estimate(y)
        if c in noise:
            if not (math.isfinite(noise[c]) and noise[c] > 0):
                raise FitError(f"noise of {c} = {noise[c]!r} must be > 0 (its unit)")
            sigma[c] = noise[c]
        elif normalise == "range" or (normalise == "auto" and not noisy):
            if not rng > 0:
                raise FitError(f"{meas.source}: signal {c} is constant ({y[0]:g}); it cannot be "
                               "normalised by its range: give its noise level or drop it "
                               "(--signals)")
            sigma[c] = rng
            if normalise == "auto":
                notes.append(f"{c} shows no white measurement noise (its second differences "
                             f"are not those of noise): normalised by its range, {rng:.4g}")
        else:
            if not (est > 0 and noisy):
                raise FitError(f"{meas.source}: no noise can be estimated on {c}; normalise by "
                               "range or give its noise level")
            sigma[c] = est
    wts = {c: 1.0 for c in cols}
    for s, v in (weights or {}).items():
        c = signal_key(s)
        if c not in wts:
            raise FitError(f"weight given for {c}, which is not fitted (fitted: "
                           f"{', '.join(cols)})")
        if not (math.isfinite(float(v)) and float(v) > 0):
            raise FitError(f"weight of {c} = {v!r} must be a number > 0")
        wts[c] = float(v)
    # the bench starts at rest at XJ = 0
    if "xj_m" in meas.outputs:
        y = meas.outputs["xj_m"]
        x0 = float(np.median(y[:min(5, y.size)]))
        tol = max(5.0 * noise_estimate(y)[0], 1e-3 * sc.jack.xj_max)
        if abs(x0) > tol:
            raise FitError(f"{meas.source}: the record starts at xj_m = {x0:.4g} m; the bench "
                           f"starts at rest at mid-stroke, XJ = 0 (tolerance {tol:.2g} m): "
                           "start the record at rest at mid-stroke (or subtract the offset)")
    if not (math.isfinite(fd_step) and 0 < fd_step <= 0.1):
        raise FitError(f"fd_step = {fd_step!r} must be in (0, 0.1]")
    return _Problem(m, sc, params, meas, cols, sigma, wts, k, w, m_rec, fd_step, threads,
                    notes)


class _Evaluator:
    """Residuals and their Jacobian from one lane-batched call per evaluation."""

    def __init__(self, prob: _Problem) -> None:
        self.p = prob
        self.cache: dict[bytes, tuple[np.ndarray, np.ndarray | None]] = {}
        self.n_runs = 0
        self.n_calls = 0
        self.n_failed = 0
        self.last_failure = ""
        self.max_cost = 1.0
        self.wall = 0.0
        self.kernel_wall = 0.0
        self.dead_columns: list[str] = []
        self.meas = np.concatenate([prob.meas.outputs[c] for c in prob.columns])
        self.scale = np.concatenate([np.full(prob.meas.n, prob.weights[c] / prob.sigma[c])
                                     for c in prob.columns])

    def scenario_at(self, u: np.ndarray):
        over: dict[str, dict[str, float]] = {}
        for p, ui in zip(self.p.params, u, strict=True):
            over.setdefault(p.section, {})[p.key] = p.to_x(float(ui))
        return self.p.scenario.updated(over)

    def values(self, u: np.ndarray) -> dict[str, float]:
        return {p.name: p.to_x(float(ui)) for p, ui in zip(self.p.params, u, strict=True)}

    def run(self, points: list[np.ndarray], keep_record: bool = False):
        """Predictions at the sample times for each point: list of (y or None, message)."""
        from ..bench.kernel import STATUS_NAMES

        prob = self.p
        runs, where = [], []
        out: list[tuple[np.ndarray | None, str]] = [(None, "")] * len(points)
        for i, u in enumerate(points):
            try:
                runs.append((prob.model, self.scenario_at(u)))
                where.append(i)
            except ParameterError as exc:  # a consistency check of the tables (e.g. fdj > fsj)
                out[i] = (None, f"parameters refused: {exc}")
        records = {}
        if runs:
            from ..batch import run_variants

            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", InputWarning)
                rec, status, t_fail, kwall = run_variants(
                    prob.model, [sc for _m, sc in runs], [SIGNAL_OF[c] for c in prob.columns],
                    rec_every=prob.rec_every, threads=prob.threads)
            self.wall += time.perf_counter() - t0
            self.kernel_wall += kwall
            self.n_calls += 1
            self.n_runs += len(runs)
            for j, i in enumerate(where):
                if status[j] != 0:
                    out[i] = (None, f"model run failed: {STATUS_NAMES[int(status[j])]} at t = "
                                    f"{t_fail[j]:.6g} s")
                    continue
                s = rec[j]
                y = (s[prob.k] * (1.0 - prob.w)[:, None]
                     + s[prob.k + 1] * prob.w[:, None]).T.reshape(-1)
                if not np.all(np.isfinite(y)):
                    out[i] = (None, "model run gave non-finite outputs")
                    continue
                out[i] = (y, "")
                if keep_record:
                    grid = np.arange(s.shape[0]) * (prob.rec_every * prob.scenario.numerics.dt)
                    records[i] = {"t": grid, **{SIGNAL_OF[c]: s[:, n].copy()
                                                for n, c in enumerate(prob.columns)}}
        return (out, records) if keep_record else out

    def residual_of(self, y: np.ndarray) -> np.ndarray:
        return (y - self.meas) * self.scale

    def penalty(self) -> np.ndarray:
        # constant residuals whose cost is 10x the worst seen: the trust region shrinks away
        n = self.meas.size
        c = math.sqrt(2.0 * 10.0 * self.max_cost / n)
        return np.full(n, c)

    def evaluate(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Residual vector and Jacobian at ``u`` (Jacobian None if the run at u failed)."""
        key = np.asarray(u, dtype=float).tobytes()
        hit = self.cache.get(key)
        if hit is not None:
            return hit
        prob = self.p
        npar = len(prob.params)
        lo = np.array([p.u_bounds[0] for p in prob.params])
        hi = np.array([p.u_bounds[1] for p in prob.params])
        central = 1 + 2 * npar <= 16  # one lane block (layout.LANES)
        h = prob.fd_step
        pts = [np.array(u, dtype=float)]
        pairs = []
        for j in range(npar):
            if central:
                a, b = max(u[j] - h, lo[j]), min(u[j] + h, hi[j])
            else:
                a, b = u[j], u[j] + h
                if b > hi[j]:  # stay inside the box: step the other way
                    a, b = max(u[j] - h, lo[j]), u[j]
            ia = ib = 0
            if a != u[j]:
                pa = pts[0].copy()
                pa[j] = a
                pts.append(pa)
                ia = len(pts) - 1
            if b != u[j]:
                pb = pts[0].copy()
                pb[j] = b
                pts.append(pb)
                ib = len(pts) - 1
            pairs.append((ia, ib, b - a))
        res = self.run(pts)
        y0, msg = res[0]
        if y0 is None:
            self.n_failed += 1
            self.last_failure = msg
            out = (self.penalty(), None)
            self.cache[key] = out
            return out
        r0 = self.residual_of(y0)
        cost = 0.5 * float(r0 @ r0)
        self.max_cost = max(self.max_cost, cost)
        jac = np.zeros((r0.size, npar))
        self.dead_columns = []
        for j, (ia, ib, d) in enumerate(pairs):
            ya, yb = res[ia][0], res[ib][0]
            if ya is not None and yb is not None and d > 0:
                jac[:, j] = (yb - ya) * self.scale / d
            elif yb is not None and ib != 0:  # one side failed: one-sided difference
                jac[:, j] = (yb - y0) * self.scale / (pts[ib][j] - u[j])
            elif ya is not None and ia != 0:
                jac[:, j] = (y0 - ya) * self.scale / (u[j] - pts[ia][j])
            else:
                self.dead_columns.append(prob.params[j].name)
        out = (r0, jac)
        if len(self.cache) > 64:
            self.cache.clear()
        self.cache[key] = out
        return out


def secant_jacobian(ev: _Evaluator, u: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Central-difference Jacobian at ``u`` with a step ``h[j]`` per parameter (inside the
    box), all neighbours in one lane call; the names of parameters whose both sides failed."""
    prob = ev.p
    npar = len(prob.params)
    lo = np.array([p.u_bounds[0] for p in prob.params])
    hi = np.array([p.u_bounds[1] for p in prob.params])
    u = np.asarray(u, dtype=float)
    pts, pairs = [u.copy()], []
    for j in range(npar):
        a, b = max(u[j] - h[j], lo[j]), min(u[j] + h[j], hi[j])
        ia = ib = 0
        for side in (a, b):
            if side != u[j]:
                q = u.copy()
                q[j] = side
                pts.append(q)
                if side == a:
                    ia = len(pts) - 1
                else:
                    ib = len(pts) - 1
        pairs.append((ia, ib))
    res = ev.run(pts)
    y0 = res[0][0]
    jac = np.zeros((ev.meas.size, npar))
    dead = []
    for j, (ia, ib) in enumerate(pairs):
        ya = res[ia][0] if ia else y0
        yb = res[ib][0] if ib else y0
        ua = pts[ia][j] if ia else u[j]
        ub = pts[ib][j] if ib else u[j]
        if ya is None and yb is not None and ib:
            ya, ua = y0, u[j]
        if yb is None and ya is not None and ia:
            yb, ub = y0, u[j]
        if ya is None or yb is None or y0 is None or ub <= ua:
            dead.append(prob.params[j].name)
            continue
        jac[:, j] = (yb - ya) * ev.scale / (ub - ua)
    return jac, dead


def _std_u(jac: np.ndarray, s2: float) -> np.ndarray:
    """Standard errors in internal coordinates, s²·(JᵀJ)⁻¹ (inf where J is singular)."""
    _uu, sv, vt = np.linalg.svd(jac, full_matrices=False)
    if not sv.size or not sv.max() > 0:
        return np.full(jac.shape[1], np.inf)
    ok = sv > sv.max() * 1e-13
    var = (vt[ok] ** 2 / sv[ok, None] ** 2).sum(axis=0) * s2
    undetermined = (np.abs(vt[~ok]) > 1e-8).any(axis=0)
    return np.where(undetermined, np.inf, np.sqrt(var))


def interval_jacobian(ev: _Evaluator, u: np.ndarray, r: np.ndarray, jac: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The Jacobian the intervals are computed from: a secant over ± :data:`SECANT_SPAN`
    standard errors.

    A fixed-step run moves its events (a jack that sticks, a stick-slip burst) by whole steps,
    so the cost is rough on small scales, and a derivative over the search's step ``fd_step``
    can see more sensitivity than the data have over the width of an interval (the cost is
    flatter there than its local slopes say). A secant over ± a few standard errors measures
    the change across the interval itself, its ends and a little beyond; its step is found by
    fixed-point iteration (at most three secants), never below ``fd_step`` (a smooth cost
    gives the same intervals).

    Returns
    -------
    jac : ndarray
        The Jacobian at ``u`` (normalised residuals, internal coordinates).
    h : ndarray
        The step used per parameter (internal coordinates).
    """
    prob = ev.p
    npar = len(prob.params)
    s2 = float(r @ r) / max(r.size - npar, 1)
    h = np.full(npar, prob.fd_step)
    for _ in range(3):
        sd = _std_u(jac, s2)
        h_new = np.clip(np.where(np.isfinite(sd), SECANT_SPAN * sd, 0.1), prob.fd_step, 0.1)
        if np.all(np.abs(np.log(h_new / h)) < math.log(1.5)):
            break
        h = h_new
        jac_new, dead = secant_jacobian(ev, u, h)
        if dead:  # a secant that fails: keep the local derivative
            break
        jac = jac_new
    return jac, h


def _search(ev: _Evaluator, u0: np.ndarray, lo: np.ndarray, hi: np.ndarray, nfev: int,
            npar: int):
    """One trust-region-reflective least-squares search from ``u0`` inside [lo, hi]."""
    from scipy.optimize import least_squares

    def fun(u):
        return ev.evaluate(u)[0]

    def jac(u):
        r, jj = ev.evaluate(u)  # computed with the residual, in the same lane call
        return jj if jj is not None else np.zeros((r.size, npar))

    return least_squares(fun, u0, jac=jac, bounds=(lo, hi), method="trf", x_scale=1.0,
                         ftol=1e-8, xtol=1e-8, gtol=1e-8, max_nfev=nfev)


def identify(data: Any, model: str = "C5q", free: list[str] | tuple[str, ...] = (), *,
             scenario=None, signals: list[str] | None = None,
             weights: dict[str, float] | None = None, normalise: str = "auto",
             noise: dict[str, float] | None = None, starts: int = 1, seed: int | None = 0,
             spread: float = 1.0, dt: float | None = None, fd_step: float = 1e-3,
             max_nfev: int | None = None, threads: int | None = 1, inputs: str = "auto",
             staged: bool = True, coarse: bool = True):
    """Fit free parameters of a model to a measured record (time domain, least squares).

    Parameters
    ----------
    data : path, DataFrame, dict, Result or Measurements
        CSV/Parquet with the column names ``servovalve simulate`` writes: inputs ``t_s`` [s],
        ``com_m`` [m] (or the current ``i_a`` [A]), ``fr_n`` [N], ``psr_pa`` [Pa]; measured
        outputs any of ``xj_m``, ``dxj_m_s``, ``p12_pa``, ``p1_pa``, ``p2_pa``, ``xs_m``. Any,
        also irregular, sampling; the record must start at rest at mid-stroke.
    model : str
        Registry model (``servovalve models``).
    free : list of str
        Parameters to fit, ``section.name`` (``jack.mass``, ``gains.gq``); bounded by their
        declared ranges.
    scenario : Scenario or path, optional
        Every other parameter (default: the paper's scenario); its profiles are replaced by the
        measured inputs, its ``numerics.dt`` is the solver step.
    signals : list of str, optional
        Outputs to fit (default: every output column present).
    weights : dict, optional
        Extra weight per signal (``{"p12": 0.5}``), multiplying the normalised residuals.
    normalise : {"auto", "noise", "range"}
        Divide each signal's residual by its estimated noise level (``noise``), by its range
        (``range``), or by the noise unless the signal looks noise-free (``auto``).
    noise : dict, optional
        Known noise standard deviation per signal [its unit], instead of the estimate.
    starts : int
        Number of starting points: the scenario's values, then seeded random points (each
        start costs about as much as the first; 1, the default, starts from the scenario).
    seed : int, optional
        Seed of the random starting points.
    spread : float
        Spread of the random starts: log parameters within a factor 10**spread of the start,
        linear ones within spread × 50 % of it (or × 5 % of the range).
    dt : float, optional
        Solver step [s] (default: the scenario's).
    fd_step : float
        Finite-difference step in internal coordinates (relative for log parameters).
    max_nfev : int, optional
        Evaluations per start (default 30 + 15 × number of parameters).
    threads : int, optional
        Numba threads (default 1; ``None``: all cores).
    inputs : {"auto", "linear", "hold"}
        Measured inputs between samples. ``auto``: an isolated jump between constant runs is a
        step at the first sample that shows the new value, every other change is interpolated
        linearly (exact for the step and ramp profiles of a ``simulate`` record whose steps lie
        on its recording grid); ``linear``: every change interpolated; ``hold``: each value
        held until the next sample.

    staged : bool
        Search each start on the position signals (``xj_m``, ``xs_m``) first, then on all the
        fitted signals from there (when both kinds are fitted).
    coarse : bool
        Before the search at ``fd_step`` on all the fitted signals, search with the slopes taken
        over the wider steps :data:`COARSE_STEPS` (those above ``fd_step``), each from where the
        last ended: they follow the trend of a cost that is rough on small scales.

    Returns
    -------
    FitResult
        Values, 95 % intervals, correlation, status and warnings, residuals; ``plot()``,
        ``write(dir)``.

    Raises
    ------
    FitError
        Bad data, parameters, or a model run that fails at every starting point.
    """
    from .result import FitResult, analyse

    t_start = time.perf_counter()
    if isinstance(free, str):
        free = [s for s in free.split(",") if s.strip()]
    if not isinstance(starts, int) or starts < 1:
        raise FitError(f"starts = {starts!r} must be a whole number >= 1")
    prob = prepare(data, model, list(free), scenario, signals, weights, normalise, noise, dt,
                   fd_step, threads, inputs)
    ev = _Evaluator(prob)
    npar = len(prob.params)
    lo = np.array([p.u_bounds[0] for p in prob.params])
    hi = np.array([p.u_bounds[1] for p in prob.params])
    nfev = max_nfev or (30 + 15 * npar)
    stage1 = [c for c in prob.columns if c in _POSITION_SIGNALS]
    ev1 = (_Evaluator(dataclasses.replace(prob, columns=stage1))
           if staged and 0 < len(stage1) < len(prob.columns) else None)
    # coarse stages: the same cost, its slopes taken over wide steps (docs/identify.md, Search)
    evcs = [_Evaluator(dataclasses.replace(prob, fd_step=c)) for c in COARSE_STEPS
            if coarse and c > prob.fd_step]
    runs = []
    pts = start_points(prob.params, starts, seed, spread)
    rng = np.random.default_rng(None if seed is None else seed + 7919)
    for i, u0 in enumerate(pts):
        r0, j0 = ev.evaluate(u0)
        # a random start the tables refuse (e.g. fdj > fsj, an unstable EHSV) is drawn again
        tries = 0
        while j0 is None and i > 0 and ev.last_failure.startswith("parameters refused") and \
                tries < 50:
            u0 = start_points(prob.params, 2, int(rng.integers(2**31)), spread)[1]
            r0, j0 = ev.evaluate(u0)
            tries += 1
        if j0 is None:
            runs.append({"start": i, "u0": u0, "refused": ev.last_failure})
            continue

        if ev1 is not None:
            # positions first: they integrate the stick-slip bursts that make the velocity and
            # pressure costs rough far from the truth (docs/identify.md, Search)
            sol1 = _search(ev1, u0, lo, hi, nfev, npar)
            if ev.evaluate(sol1.x)[1] is not None:
                u0 = sol1.x
        for evc in evcs:
            # the slopes over wide steps follow the trend of a cost that is rough on small
            # scales (stick-slip bursts seen a few samples each), where the fine ones stop on a
            # bump; the fine search then pins the minimum of the basin they lead to
            solc = _search(evc, u0, lo, hi, nfev, npar)
            if ev.evaluate(solc.x)[1] is not None:
                u0 = solc.x
        sol = _search(ev, u0, lo, hi, nfev, npar)
        runs.append({"start": i, "u0": u0, "u": sol.x, "cost": float(sol.cost),
                     "status": int(sol.status), "message": str(sol.message),
                     "nfev": int(sol.nfev)})
    ok = [r for r in runs if "u" in r]
    if not ok:
        raise FitError(f"model {prob.model.name}: the run fails at every starting point "
                       f"({runs[0]['refused']}); check the scenario and the free parameters' "
                       "start values")
    best = min(ok, key=lambda r: r["cost"])
    if best["status"] <= 0:
        # the lowest point was reached by a search that ran out of evaluations: continue the
        # search from there once, with a fresh budget
        sol = _search(ev, best["u"], lo, hi, nfev, npar)
        if sol.cost <= best["cost"]:
            best.update(u=sol.x, cost=float(sol.cost), status=int(sol.status),
                        message=f"continued from its end point: {sol.message}",
                        nfev=best["nfev"] + int(sol.nfev))
    u = np.asarray(best["u"], dtype=float)
    r, jmat = ev.evaluate(u)
    h_ci = None
    if jmat is not None:
        jmat, h_ci = interval_jacobian(ev, u, r, jmat)
        # Gauss-Newton steps on the secant while they lower the cost: the descent at the scale
        # of the intervals, which the rough local slopes can hide from the search
        for _ in range(3):
            step = np.linalg.lstsq(jmat, -r, rcond=None)[0]
            un = np.clip(u + step, lo, hi)
            rn, jn = ev.evaluate(un)
            if jn is None or not float(rn @ rn) < float(r @ r):
                break
            u, r = un, rn
            jmat, h_ci = interval_jacobian(ev, u, r, jn)
        if u is not best["u"]:
            best.update(u=u, cost=0.5 * float(r @ r))
    (y_list, recs) = ev.run([best["u"]], keep_record=True)
    y = y_list[0][0]
    if y is None or jmat is None:  # the best point is a penalised (failed) run
        raise FitError(f"model {prob.model.name}: every search ended on a failed run "
                       f"({ev.last_failure})")
    y_start_list = ev.run([ok[0]["u0"]])
    return analyse(FitResult, prob, ev, runs, best, r, jmat, y, recs.get(0),
                   y_start_list[0][0], time.perf_counter() - t_start, h_ci)
