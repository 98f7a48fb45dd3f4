"""The decision from the fitted hypotheses, and the diagnosis as an object and as files."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .calibration import CHI2_90, Calibration
from .core import GRID, Hypothesis, Setup

__all__ = ["Diagnosis", "decide"]

#: Most faults named in one ambiguity group (the true one and at most two others).
MAX_GROUP = 3
#: Standard error of a named fault's severity from the monitor's model error, as a fraction of
#: its deviation from healthy: the 95 % quantile of the relative severity errors of the
#: isolated single faults of the validation benchmark's development records (docs/diagnose.md,
#: not the records it is scored on), over 1.96; added in quadrature to the statistical error.
SEVERITY_MODEL_ERROR = 0.073


def _uncalibrated_threshold(alpha: float, n_faults: int) -> float:
    from scipy.stats import chi2

    return float(chi2.ppf(1.0 - alpha / max(n_faults, 1), 1)) / CHI2_90


@dataclass
class Diagnosis:
    """The diagnosis of one record (``servovalve.diagnose``).

    Attributes
    ----------
    table : pandas.DataFrame
        One row per fault mode examined: ``fault, verdict, severity, ci_low, ci_high, unit``
        (``verdict`` present / absent / ambiguous; ``severity`` in the fault's unit, its
        healthy value for an absent fault; 95 % interval).
    verdict : str
        The verdict in one sentence.
    status : str
        ``healthy``, ``faulty``, ``ambiguous`` or ``unexplained`` (the healthy monitor does not
        fit the record and no examined fault explains it: every examined fault ``absent``).
    hypotheses : list of dict
        Every fitted hypothesis: faults, severities, cost, evidence D.
    threshold : float
        Detection threshold on D = max_f Δ_f / q_f.
    alpha : float
        False-alarm rate the threshold is calibrated for.
    """

    table: Any
    verdict: str
    status: str
    hypotheses: list[dict[str, Any]]
    threshold: float
    alpha: float
    calibration: Calibration | None
    chosen: tuple[Hypothesis, ...]
    healthy: Hypothesis
    detectable: dict[str, float]
    setup: Setup = field(repr=False)
    notes: list[str] = field(default_factory=list)
    wall_time: float = 0.0
    refused: dict[str, str] = field(default_factory=dict)

    @property
    def present(self) -> list[str]:
        return list(self.table.loc[self.table.verdict == "present", "fault"])

    @property
    def ambiguous(self) -> list[str]:
        return list(self.table.loc[self.table.verdict == "ambiguous", "fault"])

    @property
    def figures(self) -> dict[str, Any]:
        """Matplotlib figures by file name (``signals.png``: measured vs healthy vs
        diagnosed; ``residuals.png``)."""
        return {"signals.png": self.plot("signals"), "residuals.png": self.plot("residuals")}

    def plot(self, kind: str = "signals"):
        """``signals``: each measured signal with the healthy and the diagnosed monitor;
        ``residuals``: measured − monitor, healthy and diagnosed, in noise units."""
        import matplotlib.pyplot as plt

        st = self.setup
        n = st.t.size
        cols = st.columns
        fig, axs = plt.subplots(len(cols), 1, figsize=(9, 1.9 * len(cols) + 0.6), sharex=True,
                                squeeze=False)
        best = self.chosen[0] if self.chosen else self.healthy
        for i, c in enumerate(cols):
            ax = axs[i, 0]
            sl = slice(i * n, (i + 1) * n)
            if kind == "signals":
                ax.plot(st.t, st.meas[sl], ".", ms=1.5, color="0.5", label="measured")
                ax.plot(st.t, self.healthy.y[sl], lw=1.0, label="monitor, healthy")
                if best is not self.healthy and best.y is not None:
                    ax.plot(st.t, best.y[sl], lw=1.0, label=f"monitor, {best.name}")
            else:
                ax.plot(st.t, (st.meas[sl] - self.healthy.y[sl]) / st.sigma[c], lw=0.6,
                        label="healthy")
                if best is not self.healthy and best.y is not None:
                    ax.plot(st.t, (st.meas[sl] - best.y[sl]) / st.sigma[c], lw=0.6,
                            label=best.name)
                ax.axhline(2, color="0.7", lw=0.5)
                ax.axhline(-2, color="0.7", lw=0.5)
            ax.set_ylabel(c if kind == "signals" else f"{c} / σ")
        axs[0, 0].legend(fontsize=7, loc="best")
        axs[-1, 0].set_xlabel("t [s]")
        fig.suptitle(self.verdict, fontsize=8)
        fig.tight_layout()
        return fig

    def report(self) -> str:
        st = self.setup
        cal = self.calibration
        lines = [f"# Diagnosis of {st.source}", "", f"**{self.verdict}**", "",
                 f"Monitor model {st.model.name} at numerics.dt = "
                 f"{st.scenario.numerics.dt:g} s on the record's inputs; signals "
                 f"{', '.join(st.columns)} ({st.t.size} samples each).", "",
                 "| fault | verdict | severity | 95 % interval | unit |", "|---|---|---:|---|---|"]
        for r in self.table.itertuples():
            lines.append(f"| {r.fault} | {r.verdict} | {r.severity:.4g} | "
                         f"{r.ci_low:.4g} .. {r.ci_high:.4g} | {r.unit} |")
        for name, why in self.refused.items():
            lines.append(f"| {name} | not examined | | | {why} |")
        lines += ["", "## Detection", ""]
        if cal is not None:
            lines.append(f"Threshold T = {self.threshold:.4g} on D = max_f Δ_f / q_f, calibrated "
                         f"for a false-alarm rate of {self.alpha:g} per record on {cal.n} healthy "
                         f"{cal.reference} records (manufacturing spread ±5 %, the record's noise "
                         f"levels, seed {cal.seed}); on those records "
                         f"{100 * cal.empirical_rate():.1f} % exceed it.")
            tl = cal.tail
            if tl:
                lines.append("")
                lines.append(f"Tail model of D above its 75 % quantile u = {tl['u']:.3g}: "
                             f"generalised Pareto, shape ξ = {tl['xi']:.3g}, scale "
                             f"σ = {tl['sigma']:.3g}; the false-alarm rate at T is {self.alpha:g} "
                             f"under the fit, 90 % interval {tl['rate_low']:.2g} .. "
                             f"{tl['rate_high']:.2g} over {int(tl['n_boot'])} bootstrap "
                             "resamples of the calibration's healthy records.")
            if cal.model_error:
                g_thr, g = cal.omnibus()
                lines.append("")
                lines.append(f"Goodness of fit: the healthy monitor's Σr² against its "
                             f"distribution on the same healthy records, threshold "
                             f"{g_thr:.6g} for a false-alarm rate of {g.get('alpha', 0):g} "
                             f"(generalised Pareto tail, shape ξ = {g.get('xi', 0):.3g}); a "
                             "record beyond it that no examined fault explains is "
                             "*unexplained*. The two tests together call a healthy unit faulty "
                             f"with at most {self.alpha + g.get('alpha', 0):g}.")
                lines.append("")
                lines.append("The monitor's model error on these inputs (its mean residual on "
                             "the calibration's healthy units, their spread fitted) is removed "
                             "from the record before the hypotheses are fitted.")
        else:
            lines.append(f"Threshold T = {self.threshold:.4g} (**not calibrated**: the χ²(1) "
                         f"value for a false-alarm rate {self.alpha:g} with a monitor that "
                         "matches the real system; model error and the manufacturing spread "
                         "make false alarms more frequent than that).")
        lines += ["", f"Healthy monitor: Σr² = {self.healthy.cost:.6g} over "
                      f"{st.meas.size} residuals.", "",
                  "## Hypotheses", "",
                  "Δ = Σr²(healthy) − Σr²(hypothesis); D = Δ / q (q: the fault's spread on healthy "
                  "records); the information criterion is Σr² + q·T per free severity.", "",
                  "| hypothesis | severities (normalised) | Σr² | Δ | D |",
                  "|---|---|---:|---:|---:|"]
        for h in sorted(self.hypotheses, key=lambda h: h["cost"]):
            sv = ", ".join(f"{s:.3g}" for s in h["severity"])
            lines.append(f"| {h['name']} | {sv} | {h['cost']:.6g} | {h['delta']:.4g} | "
                         f"{h['d']:.3g} |")
        lines += ["", "## What the record can show", "",
                  "Smallest normalised severity whose noise-free signature on the monitor "
                  "reaches the threshold (inf: not within the searched range).", "",
                  "| fault | smallest detectable severity |", "|---|---:|"]
        for k, v in self.detectable.items():
            lines.append(f"| {k} | {v:.3g} |")
        weak = [k for k, v in self.detectable.items() if not v <= 1.0]
        if weak:
            lines += ["", f"Below what this record can show at the severe value: "
                          f"{', '.join(weak)}."]
        lines += ["", "## Residuals", "", "| signal | σ | RMS healthy / σ | RMS diagnosed / σ |",
                  "|---|---:|---:|---:|"]
        n = st.t.size
        best = self.chosen[0] if self.chosen else self.healthy
        for i, c in enumerate(st.columns):
            sl = slice(i * n, (i + 1) * n)
            rh = float(np.sqrt(np.mean((st.meas[sl] - self.healthy.y[sl]) ** 2))) / st.sigma[c]
            rb = float(np.sqrt(np.mean((st.meas[sl] - best.y[sl]) ** 2))) / st.sigma[c]
            lines.append(f"| {c} | {st.sigma[c]:.3g} | {rh:.3g} | {rb:.3g} |")
        lines += ["", "![signals](signals.png)", "", "![residuals](residuals.png)", "",
                  "## Notes", ""]
        lines += [f"- {s}" for s in self.notes + st.notes]
        lines.append(f"- {st.n_runs} monitor runs in lanes, {self.wall_time:.2f} s "
                     f"(compiled loops {st.kernel_wall:.2f} s)")
        return "\n".join(lines) + "\n"

    def write(self, out: str | Path, force: bool = False) -> dict[str, Path]:
        """Write diagnosis.csv, hypotheses.csv, report.md, signals.png and residuals.png into
        ``out`` (new or empty; ``force`` replaces a previous servovalve output), atomically."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import pandas as pd

        from ..io import OutputFolder, OutputFolderError, atomic_write
        from .core import DiagnoseError

        try:
            folder = OutputFolder.open(out, "diagnose", force=force)
        except OutputFolderError as exc:
            raise DiagnoseError(str(exc)) from None
        paths: dict[str, Path] = {}

        def put(name, content):
            paths[name] = atomic_write(folder.path / name, content)
            folder.add(paths[name])

        put("diagnosis.csv", lambda p: self.table.to_csv(p, index=False, float_format="%.6g"))
        hyp = pd.DataFrame([{"hypothesis": h["name"],
                             "severity": ";".join(f"{s:.6g}" for s in h["severity"]),
                             "cost": h["cost"], "delta": h["delta"], "d": h["d"]}
                            for h in self.hypotheses])
        put("hypotheses.csv", lambda p: hyp.to_csv(p, index=False, float_format="%.6g"))
        for name, fig in self.figures.items():
            put(name, lambda p, fig=fig: fig.savefig(p, dpi=110))
            plt.close(fig)
        put("report.md", self.report())
        folder.add(status={"diagnose": {"status": self.status, "verdict": self.verdict}})
        folder.finish()
        return paths


def scales(st: Setup, cal: Calibration | None, alpha: float
           ) -> tuple[dict[str, float], float]:
    """The healthy scale q_f of each fault's evidence and the threshold T on D."""
    names = [f.name for f in st.faults]
    if cal is not None:
        return {k: cal.scale.get(k, CHI2_90) for k in names}, cal.threshold
    return {k: CHI2_90 for k in names}, _uncalibrated_threshold(alpha, len(names))


def _ci(fm, s: float, sd: float, infl: float, rel: float = 0.0) -> tuple[float, float]:
    half = 1.96 * math.sqrt(sd * sd * infl + (rel * s) ** 2)
    lo, hi = s - half, s + half
    v = sorted((fm.value_at(lo), fm.value_at(hi))) if math.isfinite(half) else \
        list(fm.bounds)
    return max(v[0], fm.bounds[0]), min(v[1], fm.bounds[1])


def _detectable(st: Setup, name: str, q: float, thr: float, y0: np.ndarray) -> float:
    """Smallest normalised severity whose noise-free signature E(s) = |Δy/σ|² reaches q·T."""
    prev_s, prev_e = 0.0, 0.0
    for s in sorted(x for x in GRID if x > 0):
        y = st.cache.get(((name,), (round(s, 12),)))
        if y is None:
            y = st.cache.get(((name,), (round(-s, 12),)))
        if y is None:
            continue
        e = float((((y - y0) * st.scale) ** 2).sum())
        if e >= q * thr:
            # linear in sqrt(E) between grid points
            a, b = math.sqrt(prev_e), math.sqrt(e)
            goal = math.sqrt(q * thr)
            return prev_s + (s - prev_s) * (goal - a) / (b - a) if b > a else s
        prev_s, prev_e = s, e
    return math.inf


def decide(st: Setup, healthy: Hypothesis, singles: dict[str, Hypothesis],
           doubles: dict[tuple[str, str], Hypothesis], cal: Calibration | None,
           alpha: float, refine=None) -> dict[str, Any]:
    """Detection, the chosen hypothesis, its ambiguity group and the table rows.

    ``refine(h) -> Hypothesis`` re-fits the severities of each hypothesis of the group (the
    unit's spread free with them) before they are reported."""
    import pandas as pd

    fm = {f.name: f for f in st.faults}
    q, thr = scales(st, cal, alpha)
    if cal is not None:
        alpha = cal.alpha
    d = {k: (healthy.cost - h.cost) / q[k] for k, h in singles.items()}
    hyps = [{"name": healthy.name, "faults": (), "severity": (), "cost": healthy.cost,
             "delta": 0.0, "d": 0.0}]
    for k, h in singles.items():
        hyps.append({"name": h.name, "faults": h.faults, "severity": h.severity, "cost": h.cost,
                     "delta": healthy.cost - h.cost, "d": d[k]})
    for p, h in doubles.items():
        hyps.append({"name": h.name, "faults": p, "severity": h.severity, "cost": h.cost,
                     "delta": healthy.cost - h.cost,
                     "d": min((singles[p[1]].cost - h.cost) / q[p[0]],
                              (singles[p[0]].cost - h.cost) / q[p[1]])})
    detected = bool(d) and max(d.values()) > thr
    group: list[Hypothesis] = []
    # the scales q_f hold at the healthy residual level c_ref; a fitted hypothesis that leaves
    # more (model error grows with the fault) needs proportionally more evidence (an F-test's
    # variance ratio) before a second fault is added or two hypotheses are told apart
    c_ref = (cal.cost_ref if cal is not None and cal.cost_healthy else float(st.meas.size))
    if detected:
        # detection by the calibrated evidence, isolation by the likelihood: among the single
        # faults past the threshold, the one that explains the record best (equal numbers of
        # free severities: the lowest Σr² is the best information criterion)
        best = min((k for k in d if d[k] > thr), key=lambda k: singles[k].cost)
        chosen: Hypothesis = singles[best]
        ratio = max(1.0, chosen.cost / c_ref)
        # each fault of a pair significant given the other, against the better fit of the
        # other alone (its single fit, or the pair's own fit with this one held at healthy)
        ok_pairs = [h for p, h in doubles.items()
                    if all(abs(sv) > 2.0 * sd for sv, sd in zip(h.severity, h.sd, strict=True))
                    and (singles[p[1]].cost - h.cost) / (q[p[0]] * ratio) > thr
                    and (singles[p[0]].cost - h.cost) / (q[p[1]] * ratio) > thr]
        if ok_pairs:
            chosen = min(ok_pairs, key=lambda h: h.cost)
            pool = list(doubles.values())
        else:
            pool = list(singles.values())
        qmax = {h.name: max(q[f] for f in h.faults + chosen.faults) for h in pool}
        ratio = max(1.0, chosen.cost / c_ref)
        group = sorted([h for h in pool if h is not chosen
                        and (h.cost - chosen.cost) / (qmax[h.name] * ratio) < thr],
                       key=lambda h: h.cost)
        group.insert(0, chosen)
        if not ok_pairs:
            # a second fault significant at the healthy residual level but not at the level
            # the single leaves: possible, not established -- named with the single, as an
            # alternative (the pair), never as present
            maybe = sorted((h for p, h in doubles.items() if p[0] == chosen.faults[0]
                            and (singles[p[0]].cost - h.cost) / q[p[1]] > thr
                            and abs(h.severity[1]) > 2.0 * h.sd[1]), key=lambda h: h.cost)
            group += maybe[:1]
        # at most MAX_GROUP faults named: the best hypotheses first
        names: list[str] = []
        kept = []
        for h in group:
            new = [f for f in h.faults if f not in names]
            if len(names) + len(new) > MAX_GROUP and kept:
                break
            names += new
            kept.append(h)
        group = kept
    if refine is not None:
        group = [refine(h) for h in group]
    in_all = set(group[0].faults).intersection(*(h.faults for h in group)) if group else set()
    in_any = {f for h in group for f in h.faults}
    rows = []
    for name, f in fm.items():
        if name in in_all:
            verdict = "present"
        elif name in in_any:
            verdict = "ambiguous"
        else:
            verdict = "absent"
        infl = cal.inflation(name) if cal is not None else 1.0
        if verdict != "absent":
            h = next(h for h in group if name in h.faults)
            # the residual level the hypothesis leaves, over the healthy one: the model error
            # widens the interval as it raises the evidence needed (an F-test's variance ratio)
            infl *= max(1.0, h.cost / c_ref)
            j = h.faults.index(name)
            s, sd = h.severity[j], h.sd[j] if h.sd else math.inf
            lo, hi = _ci(f, s, sd, infl, SEVERITY_MODEL_ERROR)
            sev = f.value_at(s)
        else:
            h = singles[name]
            lo, hi = _ci(f, h.severity[0], h.sd[0], infl)
            sev = f.healthy
            lo, hi = min(lo, f.healthy), max(hi, f.healthy)
        rows.append({"fault": name, "verdict": verdict, "severity": sev, "ci_low": lo,
                     "ci_high": hi, "unit": f.unit})
    table = pd.DataFrame(rows, columns=["fault", "verdict", "severity", "ci_low", "ci_high",
                                        "unit"])
    pres = [r["fault"] for r in rows if r["verdict"] == "present"]
    amb = [r["fault"] for r in rows if r["verdict"] == "ambiguous"]

    def sev_text(n):
        r = next(r for r in rows if r["fault"] == n)
        return f"{n} {r['severity']:.3g} {r['unit']} ({r['ci_low']:.3g} .. {r['ci_high']:.3g})"

    # goodness of fit: the healthy monitor's Σr² against its distribution on the calibration's
    # healthy units (the model error removed as there); only a calibration that removed it
    # measured that distribution
    gof = cal.omnibus()[0] if cal is not None and cal.model_error else math.inf
    if not detected and healthy.cost > gof:
        status = "unexplained"
        why = (f"fault modes not examined: {', '.join(st.refused)}" if st.refused else
               "a fault outside the examined modes, or a unit outside the calibrated spread")
        verdict = (f"Faulty, unexplained: the healthy monitor leaves Σr² = {healthy.cost:.6g}, "
                   f"beyond its healthy distribution (goodness-of-fit threshold {gof:.6g}, "
                   f"false-alarm rate {cal.gof['alpha']:g}), and no examined fault explains it "
                   f"beyond the threshold (max D = {max(d.values()):.3g} ≤ T = {thr:.3g}); "
                   f"{why}.")
    elif not detected:
        status = "healthy"
        verdict = (f"Healthy: no fault hypothesis explains the record better than the healthy "
                   f"monitor beyond the threshold (max D = {max(d.values()):.3g} ≤ T = "
                   f"{thr:.3g}).")
    elif amb:
        status = "ambiguous"
        verdict = ("Faulty, ambiguous: " + (f"{', '.join(sev_text(n) for n in pres)} present; "
                                           if pres else "")
                   + f"one of {' / '.join(amb)} (the record cannot tell them apart: "
                     f"{' or '.join(h.name for h in group)} explain it equally well).")
    else:
        status = "faulty"
        verdict = f"Faulty: {' and '.join(sev_text(n) for n in pres)}."
    det = {name: _detectable(st, name, q[name], thr, healthy.y) for name in fm}
    return {"table": table, "verdict": verdict, "status": status, "hypotheses": hyps,
            "threshold": thr, "alpha": alpha, "chosen": tuple(group), "detectable": det}
