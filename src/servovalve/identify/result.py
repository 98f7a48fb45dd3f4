"""The result of a fit: values, intervals, correlation, identifiability, residuals, files.

Intervals (docs/identify.md): with r the normalised residuals at the solution, J their
Jacobian in the internal coordinates u (ln x, or x/scale), N samples and p parameters, the
residual variance is s² = Σr²/(N − p) and cov(u) = s²·(JᵀJ)⁻¹ (Gauss–Newton, independent
errors). The 95 % interval of u is û ± t₀.₉₇₅(N − p)·sqrt(cov_jj), mapped back to the value
(for a log parameter it is multiplicative, exp(û ± δ)) and clipped to the declared range.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .core import AUTOCORR_TOL, SECANT_SPAN, SINGULAR_TOL, WIDE_TOL, FitError
from .space import FreeParameter

__all__ = ["FitResult", "to_toml"]

_DISPLAY = {"m": (1e3, "mm"), "Pa": (1e-6, "MPa"), "m/s": (1.0, "m/s")}
_UNIT_OF = {"xj_m": "m", "dxj_m_s": "m/s", "p12_pa": "Pa", "p1_pa": "Pa", "p2_pa": "Pa",
            "xs_m": "m"}


@dataclass
class FitResult:
    """A fitted model (see :func:`servovalve.identify.identify`).

    Attributes
    ----------
    model : str
        Valve model.
    parameters : list of FreeParameter
        The free parameters, with their start values and coordinates.
    values : dict
        Fitted value per parameter [its unit].
    ci : dict
        95 % interval (low, high) per parameter [its unit]; NaN where not determined.
    correlation : ndarray (p, p)
        Correlation of the estimates.
    status : str
        ``ok``, ``not converged``, ``not identifiable`` or ``at bound`` (the most severe).
    problems : list of str
        Every status label that applies.
    warnings : list of str
        Messages behind the status, and diagnostics of the residuals.
    notes : list of str
        Facts about the data and the set-up (normalisation, time origin, ...).
    residuals : dict
        Measured − model at the sample times, per signal column [its unit].
    scenario : Scenario
        The fitted scenario (measured inputs as profiles, fitted values).
    """

    model: str
    parameters: list[FreeParameter]
    values: dict[str, float]
    ci: dict[str, tuple[float, float]]
    std_u: np.ndarray
    covariance_u: np.ndarray
    correlation: np.ndarray
    status: str
    problems: list[str]
    warnings: list[str]
    notes: list[str]
    cost: float
    s2: float
    dof: int
    n_samples: int
    signals: list[str]
    sigma: dict[str, float]
    weights: dict[str, float]
    t: np.ndarray
    measured: dict[str, np.ndarray]
    predicted: dict[str, np.ndarray]
    start_prediction: dict[str, np.ndarray] | None
    residuals: dict[str, np.ndarray]
    residual_stats: list[dict[str, Any]]
    trace: dict[str, np.ndarray] | None
    starts: list[dict[str, Any]]
    scenario: Any
    singular_values: np.ndarray
    source: str
    t0: float
    wall_time: float
    kernel_time: float
    n_evaluations: int
    n_runs: int
    n_failed: int
    last_failure: str
    intervals_valid: bool = True
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]

    def __repr__(self) -> str:
        vals = ", ".join(f"{k}={v:.6g}" for k, v in self.values.items())
        return f"FitResult(model={self.model!r}, status={self.status!r}, {vals})"

    # ---- tables ------------------------------------------------------------------------
    def table(self):
        """DataFrame: parameter, value, ci_low, ci_high, unit (the rows of fit.csv)."""
        import pandas as pd

        return pd.DataFrame([{"parameter": p.name, "value": self.values[p.name],
                              "ci_low": self.ci[p.name][0], "ci_high": self.ci[p.name][1],
                              "unit": p.unit} for p in self.parameters])

    def correlation_frame(self):
        import pandas as pd

        return pd.DataFrame(self.correlation, index=self.names, columns=self.names)

    def rms(self, signal: str) -> float:
        """RMS of measured − model of a fitted signal column [its unit]."""
        r = self.residuals[signal]
        return float(np.sqrt(np.mean(r * r)))

    # ---- figures -----------------------------------------------------------------------
    def plot(self, kind: str = "overlay", path: str | Path | None = None):
        """Overlay of measured and model signals (``kind="overlay"``) or the residuals
        (``"residuals"``); written atomically to ``path`` if given. Returns the figure."""
        import matplotlib.pyplot as plt

        from ..io import atomic_write

        n = len(self.signals)
        if kind == "overlay":
            fig, axes = plt.subplots(n, 1, figsize=(9, 2.6 * n + 0.6), sharex=True,
                                     squeeze=False)
            for ax, c in zip(axes[:, 0], self.signals, strict=True):
                f, u = _DISPLAY.get(_UNIT_OF[c], (1.0, _UNIT_OF[c]))
                ax.plot(self.t, self.measured[c] * f, ".", ms=2, color="0.55", label="measured")
                if self.start_prediction is not None:
                    ax.plot(self.t, self.start_prediction[c] * f, "--", lw=1, color="tab:orange",
                            label="model at start values")
                if self.trace is not None:
                    ax.plot(self.trace["t"], self.trace[c] * f, lw=1.2, color="tab:blue",
                            label="fitted model")
                else:
                    ax.plot(self.t, self.predicted[c] * f, lw=1.2, color="tab:blue",
                            label="fitted model")
                ax.set_ylabel(f"{c} [{u}]")
                ax.grid(alpha=0.3)
            axes[0, 0].legend(loc="best", fontsize=8)
            axes[-1, 0].set_xlabel("t [s] (from the first sample)")
            fig.suptitle(f"fit of {self.model}: {self.status}", fontsize=11)
        elif kind == "residuals":
            fig, axes = plt.subplots(n, 2, figsize=(10, 2.6 * n + 0.6), squeeze=False,
                                     gridspec_kw={"width_ratios": [3, 1]})
            for row, c in zip(axes, self.signals, strict=True):
                f, u = _DISPLAY.get(_UNIT_OF[c], (1.0, _UNIT_OF[c]))
                r = self.residuals[c] * f
                sd = self.sigma[c] * f
                row[0].plot(self.t, r, lw=0.7, color="tab:blue")
                lim = max(1.15 * float(np.max(np.abs(r))), 1e-300)
                for s in (-2 * sd, 2 * sd):
                    row[0].axhline(s, color="tab:red", lw=0.8, ls="--")
                row[0].set_ylim(-max(lim, 2.3 * sd) if 2 * sd < 3 * lim else -lim,
                                max(lim, 2.3 * sd) if 2 * sd < 3 * lim else lim)
                if 2 * sd >= 3 * lim:
                    row[0].text(0.01, 0.9, f"±2 × scale = ±{2 * sd:.3g} {u} (off the axis)",
                                transform=row[0].transAxes, fontsize=7, color="tab:red")
                row[0].set_ylabel(f"{c} measured − model [{u}]", fontsize=8)
                row[0].grid(alpha=0.3)
                row[1].hist(r, bins=40, color="tab:blue", alpha=0.7, orientation="horizontal")
                row[1].set_xlabel("count", fontsize=8)
            axes[0, 0].set_title("residuals (dashed: ±2 × the normalisation scale)", fontsize=9)
            axes[-1, 0].set_xlabel("t [s] (from the first sample)")
            fig.suptitle(f"fit of {self.model}: residuals", fontsize=11)
        else:
            raise FitError(f"plot kind {kind!r}: choose overlay or residuals")
        fig.tight_layout()
        if path is not None:
            atomic_write(path, lambda p: fig.savefig(p, dpi=120))
        return fig

    # ---- files -------------------------------------------------------------------------
    def to_toml(self) -> str:
        """The fitted scenario as a scenario file (``simulate --scenario`` reproduces the fit)."""
        head = [f"# Scenario fitted by servovalve fit: model {self.model} to {self.source}.",
                f"# Reproduce the fitted run: servovalve simulate --model {self.model} "
                "--scenario fitted.toml",
                "# Time counts from the first sample of the data"
                + (f" (t_s = {self.t0:g} s there)." if self.t0 else "."),
                f"# Fit status: {self.status}."]
        for p in self.parameters:
            lo, hi = self.ci[p.name]
            head.append(f"# {p.name} = {self.values[p.name]:.6g} {p.unit} "
                        f"(95 % interval {lo:.4g} .. {hi:.4g})")
        return "\n".join(head) + "\n\n" + to_toml(self.scenario.to_dict())

    def report(self) -> str:
        """The report (Markdown)."""
        return _report(self)

    def write(self, out: str | Path, force: bool = False) -> dict[str, Path]:
        """Write fit.csv, correlation.csv, residuals.csv, overlay.png, residuals.png,
        report.md and fitted.toml into the folder ``out`` (new or empty; ``force`` replaces a
        previous servovalve output), each atomically. Returns name -> path."""
        import matplotlib

        from ..io import OutputFolder, OutputFolderError, atomic_write

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        try:
            folder = OutputFolder.open(out, "fit", force=force)
        except OutputFolderError as exc:
            raise FitError(str(exc)) from None
        d = folder.path
        paths: dict[str, Path] = {}

        def put(name: str, content) -> None:
            paths[name] = atomic_write(d / name, content)
            folder.add(paths[name])

        put("fit.csv", lambda p: self.table().to_csv(p, index=False, float_format="%.9g"))
        put("correlation.csv", lambda p: self.correlation_frame().to_csv(
            p, float_format="%.6g"))
        put("residuals.csv", lambda p: self._residual_frame().to_csv(p, index=False,
                                                                     float_format="%.9g"))
        for kind, name in (("overlay", "overlay.png"), ("residuals", "residuals.png")):
            fig = self.plot(kind)
            put(name, lambda p, fig=fig: fig.savefig(p, dpi=120))
            plt.close(fig)
        put("fitted.toml", self.to_toml())
        put("report.md", self.report())
        folder.add(status={"fit": {"status": self.status, "problems": list(self.problems)}})
        folder.finish()
        return paths

    def _residual_frame(self):
        import pandas as pd

        cols: dict[str, np.ndarray] = {"t_s": self.t + self.t0}
        for c in self.signals:
            cols[f"{c}_measured"] = self.measured[c]
            cols[f"{c}_model"] = self.predicted[c]
            cols[f"{c}_residual"] = self.residuals[c]
        return pd.DataFrame(cols)


# --------------------------------------------------------------------------------------------
# analysis at the solution
# --------------------------------------------------------------------------------------------


def _combination(params: list[FreeParameter], du: np.ndarray) -> str:
    """A direction of the internal coordinates as text, with what stays fixed along it."""
    big = [j for j in range(du.size) if abs(du[j]) >= 0.1 * np.abs(du).max()]
    du = du if du[big[0]] > 0 else -du  # a direction and its opposite are the same statement
    terms = " ".join(f"{'+' if du[j] >= 0 else '−'} {abs(du[j]):.2f}·{params[j].coordinate}"
                     for j in big)
    text = terms.lstrip("+ ")
    if len(big) == 2 and all(params[j].log for j in big):
        a, b = big
        # moving along du leaves x_a^(du_b)·x_b^(−du_a) unchanged
        ea, eb = du[b], -du[a]
        if abs(abs(ea) - abs(eb)) < 0.05 * max(abs(ea), abs(eb)):
            kind = "product" if ea * eb > 0 else "ratio"
            inv = (f"{params[a].name}·{params[b].name}" if kind == "product"
                   else f"{params[a].name}/{params[b].name}")
            return (f"{text} (the data determine only the {kind} {inv}, not each parameter)")
        return (f"{text} (the data determine only {params[a].name}^{ea / abs(eb):.2f}·"
                f"{params[b].name}, not each parameter)")
    return text


def analyse(cls, prob, ev, runs, best, r, jac, y, record, y_start, wall, h_ci=None
            ) -> FitResult:
    """Covariance, intervals, identifiability and residual diagnostics at the solution.

    ``jac`` is the Jacobian the intervals use (:func:`.core.interval_jacobian`, secant steps
    ``h_ci``)."""
    from scipy.special import stdtrit

    params = prob.params
    npar = len(params)
    n = r.size
    dof = n - npar
    if dof <= 0:
        raise FitError(f"{n} residuals for {npar} parameters: more samples are needed")
    cost = 0.5 * float(r @ r)
    s2 = 2.0 * cost / dof
    u = np.asarray(best["u"], dtype=float)
    problems: list[str] = []
    warns: list[str] = []
    notes = list(prob.notes)
    if h_ci is not None and np.any(h_ci > 1.01 * prob.fd_step):
        notes.append(f"intervals from a secant Jacobian over ± {SECANT_SPAN:g} standard errors "
                     "(steps "
                     + ", ".join(f"{p.name} {h:.2g}" for p, h in zip(params, h_ci, strict=True))
                     + " in internal coordinates): the cost is rough on the scale of fd_step")

    # --- covariance from the SVD of J (pseudo-inverse; a zero singular value -> infinite) ---
    _uu, sv, vt = np.linalg.svd(jac, full_matrices=False)
    inv2 = np.where(sv > sv.max() * 1e-13 if sv.size and sv.max() > 0 else False,
                    1.0 / np.where(sv > 0, sv, 1.0) ** 2, np.inf)
    with np.errstate(invalid="ignore"):
        cov = s2 * (vt.T * inv2) @ vt if np.all(np.isfinite(inv2)) else np.full(
            (npar, npar), np.nan)
    if not np.all(np.isfinite(inv2)):
        # singular: the finite part on the determined subspace, infinite variance otherwise
        fin = np.isfinite(inv2)
        cov = s2 * (vt[fin].T * inv2[fin]) @ vt[fin]
        undetermined = np.abs(vt[~fin]).max(axis=0) > 1e-8
        cov[undetermined, :] = np.nan
        cov[:, undetermined] = np.nan
    std = np.sqrt(np.diag(cov))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(std, std)
    tq = float(stdtrit(dof, 0.975))
    values, ci = {}, {}
    for j, p in enumerate(params):
        values[p.name] = p.to_x(u[j])
        if np.isfinite(std[j]):
            d = tq * std[j]
            a, b = p.u_bounds  # clipped to the range before mapping back (no overflow)
            lo_u, hi_u = max(u[j] - d, a), min(u[j] + d, b)
            lo = math.exp(lo_u) if p.log else p.x0 + lo_u * p.scale
            hi = math.exp(hi_u) if p.log else p.x0 + hi_u * p.scale
            ci[p.name] = (max(lo, p.lo), min(hi, p.hi))
        else:
            ci[p.name] = (math.nan, math.nan)

    # --- convergence -------------------------------------------------------------------------
    if best["status"] <= 0:
        problems.append("not converged")
        warns.append(f"the best start stopped without converging after {best['nfev']} "
                     f"evaluations ({best['message']}); raise max_nfev or check the start")
    refused = [s for s in runs if "refused" in s]
    if refused:
        warns.append(f"{len(refused)} of {len(runs)} starts refused: the run failed at the "
                     f"start ({refused[0]['refused']})")
    if ev.n_failed:
        notes.append(f"{ev.n_failed} trial points of the search failed ({ev.last_failure}) and "
                     "were penalised (cost set to 10 × the worst seen), so the search turned back")

    # --- identifiability ---------------------------------------------------------------------
    colnorm = np.linalg.norm(jac, axis=0)
    dead = colnorm <= 1e-12 * max(colnorm.max(), 1e-300)
    for j in np.flatnonzero(dead):
        if params[j].name in ev.dead_columns:
            warns.append(f"{params[j].name}: the runs of its finite differences failed on both "
                         f"sides ({ev.last_failure}): its sensitivity is unknown and it cannot be "
                         "identified here")
        else:
            warns.append(f"{params[j].name} has no effect on the fitted signals (zero "
                         "sensitivity): it cannot be identified from these data")
    alive = np.flatnonzero(~dead)
    sv_n = np.array([])
    if alive.size:
        jn = jac[:, alive] / colnorm[alive]
        _un, sv_n, vtn = np.linalg.svd(jn, full_matrices=False)
        for k in range(sv_n.size):
            if sv_n[k] < SINGULAR_TOL * sv_n[0]:
                du = np.zeros(npar)
                du[alive] = vtn[k] / colnorm[alive]
                du /= np.abs(du).max()
                warns.append(
                    f"near-singular combination (singular value {sv_n[k] / sv_n[0]:.2g} of the "
                    f"largest, column-normalised Jacobian): {_combination(params, du)}")
    wide = [j for j in alive if not np.isfinite(std[j]) or tq * std[j] > WIDE_TOL]
    for j in wide:
        p = params[j]
        what = ("more than a factor e = 2.7" if p.log else
                f"more than ±{p.scale:.3g} {p.unit}")
        warns.append(f"{p.name} is not determined by these data: its 95 % interval spans "
                     f"{what} ({ci[p.name][0]:.4g} .. {ci[p.name][1]:.4g} {p.unit})")
    if dead.any() or any("near-singular" in w for w in warns) or wide:
        problems.append("not identifiable")
    for a in range(npar):
        for b in range(a + 1, npar):
            if np.isfinite(corr[a, b]) and abs(corr[a, b]) > 0.95:
                notes.append(f"{params[a].name} and {params[b].name} are strongly correlated "
                             f"(ρ = {corr[a, b]:+.3f}): only their combination is well "
                             "determined")
    # other starts that reach the same cost elsewhere: several minima
    for s in runs:
        if s is best or "u" not in s or s["status"] <= 0:
            continue
        same = s["cost"] <= best["cost"] * (1 + 1e-3) + 1e-12
        far = np.isfinite(std).all() and np.any(np.abs(s["u"] - u) > 3 * tq * std + 1e-9)
        if same and far:
            problems.append("not identifiable")
            where = ", ".join(f"{p.name} = {p.to_x(v):.4g}"
                              for p, v in zip(params, s["u"], strict=True))
            warns.append(f"start {s['start']} ended at another point with the same cost "
                         f"({where}): several minima")
            break

    # --- bounds ------------------------------------------------------------------------------
    for j, p in enumerate(params):
        a, b = p.u_bounds
        if min(u[j] - a, b - u[j]) < 1e-6 * max(1.0, abs(b - a)):
            problems.append("at bound")
            warns.append(f"{p.name} = {values[p.name]:.4g} {p.unit} ends at its bound "
                         f"(declared range {p.bounds_text}): the data push it beyond, its "
                         "interval is not valid")

    # --- residuals ---------------------------------------------------------------------------
    nm = prob.meas.n
    pred, meas, res = {}, {}, {}
    stats = []
    valid = True
    for i, c in enumerate(prob.columns):
        yc = y[i * nm:(i + 1) * nm]
        pred[c] = yc
        meas[c] = prob.meas.outputs[c]
        rc = meas[c] - yc
        res[c] = rc
        rms = float(np.sqrt(np.mean(rc * rc)))
        rc0 = rc - rc.mean()
        den = float(rc0 @ rc0)
        ac = float(rc0[1:] @ rc0[:-1] / den) if den > 0 else 0.0
        stats.append({"signal": c, "rms": rms, "scale": prob.sigma[c], "rms_over_scale":
                      rms / prob.sigma[c], "lag1_autocorrelation": ac,
                      "weight": prob.weights[c]})
        if ac > AUTOCORR_TOL:
            valid = False
            warns.append(f"the residuals of {c} are correlated in time (lag-1 autocorrelation "
                         f"{ac:.2f}): the model does not explain the data down to independent "
                         "noise (model error or coloured noise), so the intervals, which assume "
                         "independent errors, are too narrow")
    start_pred = None
    if y_start is not None:
        start_pred = {c: y_start[i * nm:(i + 1) * nm] for i, c in enumerate(prob.columns)}
    trace = None
    if record is not None:
        from .core import SIGNAL_OF

        trace = {"t": record["t"]}
        for c in prob.columns:
            trace[c] = record[SIGNAL_OF[c]]
    sc = ev.scenario_at(u)
    order = ("not converged", "not identifiable", "at bound")
    problems = sorted(set(problems), key=order.index)
    status = problems[0] if problems else "ok"
    return cls(prob.model.name, params, values, ci, std, cov, corr, status, problems, warns,
               notes, cost, s2, dof, n, prob.columns, prob.sigma, prob.weights, prob.meas.t,
               meas, pred, start_pred, res, stats, trace, runs, sc, sv_n, prob.meas.source,
               prob.meas.t0, wall, ev.kernel_wall, ev.n_calls, ev.n_runs, ev.n_failed,
               ev.last_failure, valid)


# --------------------------------------------------------------------------------------------
# TOML and the report
# --------------------------------------------------------------------------------------------


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float, np.floating, np.integer)):
        return repr(float(v))  # shortest repr reads back to the same float
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        items = [_toml_value(x) for x in v]
        if len(items) <= 8:
            return "[" + ", ".join(items) + "]"
        rows = [", ".join(items[i:i + 8]) for i in range(0, len(items), 8)]
        return "[\n    " + ",\n    ".join(rows) + ",\n]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def to_toml(d: dict[str, Any], prefix: str = "") -> str:
    """A nested dict of numbers, booleans, strings and lists as TOML (tables last)."""
    lines = []
    flat = {k: v for k, v in d.items() if not isinstance(v, dict)}
    tables = {k: v for k, v in d.items() if isinstance(v, dict)}
    if prefix and (flat or not tables):
        lines.append(f"[{prefix}]")
    for k, v in flat.items():
        lines.append(f"{k} = {_toml_value(v)}")
    if flat:
        lines.append("")
    for k, v in tables.items():
        lines.append(to_toml(v, f"{prefix}.{k}" if prefix else k))
    return "\n".join(lines)


def _fmt(x: float) -> str:
    return "—" if not np.isfinite(x) else f"{x:.5g}"


def _report(f: FitResult) -> str:
    L = [f"# Fit of model {f.model}", ""]
    L.append(f"**Status: {f.status}**" + (f" ({', '.join(f.problems)})" if len(f.problems) > 1
                                         else ""))
    L.append("")
    if f.warnings:
        L += ["## Warnings", ""] + [f"- {w}" for w in f.warnings] + [""]
    L += [f"Data: {f.source}, {f.n_samples // max(len(f.signals), 1)} samples over "
          f"{f.t[-1]:g} s; fitted signals: {', '.join(f.signals)}; solver step "
          f"numerics.dt = {f.scenario.numerics.dt:g} s.", ""]
    L += ["## Parameters", "",
          "| parameter | start | fitted | 95 % interval | unit | coordinate |",
          "|---|---:|---:|---|---|---|"]
    for p in f.parameters:
        lo, hi = f.ci[p.name]
        L.append(f"| {p.name} | {p.x0:.5g} | {f.values[p.name]:.6g} | {_fmt(lo)} .. {_fmt(hi)} "
                 f"| {p.unit} | {'log' if p.log else 'linear'} |")
    L += ["", "Intervals: Gauss–Newton covariance s²·(JᵀJ)⁻¹ of the internal coordinates at the "
          f"solution, residual variance s² = {f.s2:.4g} with {f.dof} degrees of freedom, "
          "Student t quantile; they assume independent errors "
          + ("(the residual diagnostics below support it)." if f.intervals_valid else
             "(**not the case here**, see the warnings: they are too narrow)."), ""]
    if len(f.parameters) > 1:
        L += ["## Correlation", "", "| | " + " | ".join(f.names) + " |",
              "|---|" + "---:|" * len(f.names)]
        for i, n in enumerate(f.names):
            L.append(f"| {n} | " + " | ".join(_fmt(x) for x in f.correlation[i]) + " |")
        L += ["", "Singular values of the column-normalised Jacobian (relative to the largest; "
              f"a value below {SINGULAR_TOL:g} flags a combination the data cannot resolve): "
              + ", ".join(f"{s / f.singular_values[0]:.3g}" for s in f.singular_values), ""]
    L += ["## Residuals", "", "| signal | RMS (measured − model) | normalisation scale | RMS / "
          "scale | lag-1 autocorrelation | weight |", "|---|---:|---:|---:|---:|---:|"]
    for s in f.residual_stats:
        unit = _UNIT_OF[s["signal"]]
        L.append(f"| {s['signal']} | {s['rms']:.4g} {unit} | {s['scale']:.4g} {unit} | "
                 f"{s['rms_over_scale']:.3g} | {s['lag1_autocorrelation']:.3f} | "
                 f"{s['weight']:g} |")
    L += ["", "## Starts", "", "| start | outcome | cost | evaluations |", "|---:|---|---:|---:|"]
    for s in f.starts:
        if "refused" in s:
            L.append(f"| {s['start']} | refused: {s['refused']} | — | — |")
        else:
            L.append(f"| {s['start']} | {'converged' if s['status'] > 0 else 'not converged'}: "
                     f"{s['message']} | {s['cost']:.6g} | {s['nfev']} |")
    if f.notes:
        L += ["", "## Notes", ""] + [f"- {n}" for n in f.notes]
    L += ["", "## Files", "",
          "- `fit.csv`: parameter, value, ci_low, ci_high, unit",
          "- `correlation.csv`: correlation of the estimates",
          "- `residuals.csv`: measured, model and residual at each sample",
          "- `overlay.png`, `residuals.png`",
          f"- `fitted.toml`: `servovalve simulate --model {f.model} --scenario fitted.toml` "
          "reproduces the fitted run", "",
          f"Cost: {f.wall_time:.2f} s wall clock, {f.n_evaluations} lane-batched evaluations "
          f"({f.n_runs} runs, compiled loops {f.kernel_time:.2f} s).", ""]
    return "\n".join(L)
