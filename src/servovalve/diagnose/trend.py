"""Severity trend over records in time order, and the time until a limit.

Method (docs/diagnose.md): each record is diagnosed; for each fault named present or ambiguous
in any record, its severity per record (absent records at the healthy value, with the
interval of the single-fault fit) is fitted by weighted least squares with a straight line
s(k) = a + b·k over the record index k (weights 1/σ_k², σ_k the half-width of the 95 % interval
/ 1.96); the time to the limit is k* = (limit − a)/b, counted from the last record, and its 95 %
interval comes from 4000 draws of (a, b) from their Gaussian covariance (draws whose line never
reaches the limit count as beyond any horizon: the upper end is then infinite).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["trend", "Trend", "RECORD_SUFFIXES"]

RECORD_SUFFIXES = (".csv", ".parquet", ".pq")


@dataclass
class Trend:
    """Severity per record, the fitted line and the time to the limit, per fault.

    Attributes
    ----------
    records : list of str
        The records, in the order used (their file names sorted).
    table : pandas.DataFrame
        ``record, index, fault, verdict, severity, ci_low, ci_high, unit``.
    fits : dict of str -> dict
        Per fault: ``slope`` [unit/record], ``intercept``, ``limit``, ``records_to_limit`` and
        its 95 % interval ``ttl_low``, ``ttl_high`` [records after the last one].
    """

    records: list[str]
    table: Any
    fits: dict[str, dict[str, float]]
    diagnoses: list[Any] = field(repr=False, default_factory=list)

    def plot(self):
        import matplotlib.pyplot as plt

        faults = list(self.fits) or sorted(set(self.table.fault))[:1]
        fig, axs = plt.subplots(len(faults), 1, figsize=(8, 2.4 * len(faults) + 0.5),
                                squeeze=False)
        for ax, f in zip(axs[:, 0], faults, strict=True):
            t = self.table[self.table.fault == f]
            ax.errorbar(t["index"], t.severity, yerr=[t.severity - t.ci_low,
                                                      t.ci_high - t.severity], fmt="o", ms=3)
            fit = self.fits.get(f)
            if fit:
                k = np.linspace(0, len(self.records) - 1 + max(0.0, min(
                    fit["records_to_limit"], 3 * len(self.records))), 50)
                ax.plot(k, fit["intercept"] + fit["slope"] * k, lw=1)
                ax.axhline(fit["limit"], color="r", lw=0.8, ls="--")
            ax.set_ylabel(f"{f} [{t.unit.iloc[0] if len(t) else ''}]")
        axs[-1, 0].set_xlabel("record")
        fig.tight_layout()
        return fig

    def report(self) -> str:
        lines = ["# Severity trend", "", f"{len(self.records)} records in this order: "
                 + ", ".join(self.records), "",
                 "Method: weighted least-squares line through the severities (weights from the "
                 "95 % intervals) over the record index; time to the limit from the line, its "
                 "95 % interval from 4000 draws of the line's parameters (Gaussian, their "
                 "covariance).", "",
                 "| fault | slope per record | limit | records to limit | 95 % interval |",
                 "|---|---:|---:|---:|---|"]
        for f, v in self.fits.items():
            lines.append(f"| {f} | {v['slope']:.4g} | {v['limit']:.4g} | "
                         f"{v['records_to_limit']:.3g} | {v['ttl_low']:.3g} .. "
                         f"{v['ttl_high']:.3g} |")
        if not self.fits:
            lines.append("| (no fault present in any record) | | | | |")
        lines += ["", "![trend](trend.png)", ""]
        return "\n".join(lines)

    def write(self, out: str | Path, force: bool = False) -> dict[str, Path]:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from ..io import OutputFolder, OutputFolderError, atomic_write
        from .core import DiagnoseError

        try:
            folder = OutputFolder.open(out, "diagnose --trend", force=force)
        except OutputFolderError as exc:
            raise DiagnoseError(str(exc)) from None
        paths = {}

        def put(name, content):
            paths[name] = atomic_write(folder.path / name, content)
            folder.add(paths[name])

        put("trend.csv", lambda p: self.table.to_csv(p, index=False, float_format="%.6g"))
        fig = self.plot()
        put("trend.png", lambda p: fig.savefig(p, dpi=110))
        plt.close(fig)
        put("trend.md", self.report())
        folder.finish()
        return paths


def _line_fit(k: np.ndarray, s: np.ndarray, sd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w = 1.0 / np.maximum(sd, 1e-300) ** 2
    a = np.stack([np.ones_like(k), k], axis=1)
    aw = a * w[:, None]
    cov = np.linalg.inv(a.T @ aw)
    beta = cov @ (aw.T @ s)
    # scale by the scatter about the line when it exceeds the intervals
    r = s - a @ beta
    chi = float((r ** 2 * w).sum()) / max(k.size - 2, 1)
    return beta, cov * max(chi, 1.0)


def time_to_limit(k: np.ndarray, s: np.ndarray, sd: np.ndarray, limit: float, seed: int = 0
                  ) -> dict[str, float]:
    """Line fit and records from the last one until ``limit`` (see the module docstring)."""
    beta, cov = _line_fit(k, s, sd)
    last = float(k[-1])
    up = limit >= s[0]

    def ttl(a, b):
        if b == 0 or (b > 0) != up:
            return math.inf
        return max((limit - a) / b - last, 0.0)

    rng = np.random.default_rng(seed)
    draws = rng.multivariate_normal(beta, cov, 4000)
    t = np.sort([ttl(a, b) for a, b in draws])
    # order statistics: draws that never reach the limit are +inf and stay ordered
    q_lo, q_hi = t[int(0.025 * (t.size - 1))], t[int(math.ceil(0.975 * (t.size - 1)))]
    return {"intercept": float(beta[0]), "slope": float(beta[1]), "limit": float(limit),
            "records_to_limit": ttl(*beta), "ttl_low": float(q_lo),
            "ttl_high": float(q_hi)}


def trend(folder: str | Path, limits: dict[str, float] | None = None, **kwargs) -> Trend:
    """Diagnose every record of ``folder`` (file names sorted = time order) and fit the trend.

    Parameters
    ----------
    folder : path
        A folder of records (CSV or Parquet) of one unit, their names sorting in time order.
    limits : dict, optional
        Fault -> limit in its unit (default: the fault table's severe value).
    **kwargs
        Passed to :func:`servovalve.diagnose.diagnose` (model, faults, scenario, ...).
    """
    import pandas as pd

    from ..faults import get_fault
    from . import diagnose
    from .core import DiagnoseError

    p = Path(folder)
    if not p.is_dir():
        raise DiagnoseError(f"trend: {str(p)!r} is not a folder of records")
    files = sorted(f for f in p.iterdir() if f.suffix.lower() in RECORD_SUFFIXES)
    if len(files) < 3:
        raise DiagnoseError(f"trend: {str(p)!r} holds {len(files)} records (CSV/Parquet); a "
                            "trend needs at least 3")
    rows, diags = [], []
    for i, f in enumerate(files):
        d = diagnose(f, **kwargs)
        diags.append(d)
        for r in d.table.itertuples():
            rows.append({"record": f.name, "index": i, "fault": r.fault, "verdict": r.verdict,
                         "severity": r.severity, "ci_low": r.ci_low, "ci_high": r.ci_high,
                         "unit": r.unit})
    table = pd.DataFrame(rows)
    fits = {}
    for fault in table.fault.unique():
        t = table[table.fault == fault]
        if not (t.verdict != "absent").any():
            continue
        fm = get_fault(fault)
        sd = np.maximum((t.ci_high - t.ci_low).to_numpy() / (2 * 1.96),
                        1e-6 * abs(fm.severe - fm.healthy))
        lim = (limits or {}).get(fault, fm.severe)
        fits[fault] = time_to_limit(t["index"].to_numpy(float), t.severity.to_numpy(float), sd,
                                    float(lim))
    return Trend([f.name for f in files], table, fits, diags)
