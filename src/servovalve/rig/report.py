"""Files of a rig run: rig.csv (long form), one CSV of raw curves per test, figures, report.md.

Every file is written atomically (:mod:`servovalve.io`); report.md is written last, so a folder
with a report is a complete run.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from ..io import atomic_write

__all__ = ["write_outputs", "rig_csv_text", "curves_csv_text", "report_text", "SETUPS",
           "STANDARDS", "RIG_OUTPUTS"]

#: Set-up of each test, one line (report.md and docs/rig.md say the same).
SETUPS = {
    "no_load": "control ports connected (P12 = 0), slow ±100 % current triangle, at the rated "
               "valve drop",
    "threshold": "control ports connected, slow small current reversals about the operating "
                 "point, at the rated valve drop",
    "leakage": "control ports blocked (QJ = 0), slow ±100 % current triangle, at the supply",
    "pressure_gain": "control ports blocked, slow current sweep through null, at the supply",
    "load": "held currents, load pressure P12 imposed from −supply to +supply",
    "frequency": "sine current about null, no load, at the supply; fundamentals of spool "
                 "position and flow",
    "step": "current step from 0, no load, at the supply",
    "coil": "voltage step on the coil, amplifier loop open; a 10 % current step through the "
            "amplifier",
}
STANDARDS = {
    "no_load": "ISO 10770-1 (flow tests), SAE ARP490",
    "threshold": "ISO 10770-1, SAE ARP490",
    "leakage": "ISO 10770-1 (internal leakage), SAE ARP490",
    "pressure_gain": "ISO 10770-1 (pressure gain), SAE ARP490",
    "load": "ISO 10770-1 (load flow), SAE ARP490",
    "frequency": "ISO 10770-1 (frequency response), SAE ARP490",
    "step": "ISO 10770-1 (step response)",
    "coil": "ISO 10770-1 (electrical tests: coil resistance, inductance)",
}
#: File names a rig run writes (besides the figures of :data:`.figures.FIGURES`).
RIG_OUTPUTS = ("rig.csv", "report.md", "limits.csv")

_DISPLAY = {  # SI unit -> (data-sheet unit, factor)
    "m^3/s": ("L/min", 6e4),
    "m^3/(s A)": ("L/(min mA)", 6e4 * 1e-3),
    "Pa/A": ("bar/mA", 1e-5 * 1e-3),
    "s": ("ms", 1e3),
}


def _fmt(v: float) -> str:
    if not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return f"{v:.17g}"


def rig_csv_text(res) -> str:
    """rig.csv: ``test,quantity,value,unit``, full precision."""
    lines = ["test,quantity,value,unit"]
    for q in res.quantities:
        lines.append(f"{q.test},{q.name},{_fmt(q.value)},{q.unit}")
    return "\n".join(lines) + "\n"


def curves_csv_text(curves: dict[str, np.ndarray]) -> str:
    """One CSV of equal-length columns (the raw curves of a test)."""
    names = list(curves)
    data = np.column_stack([np.asarray(curves[n], dtype=float) for n in names])
    buf = io.StringIO()
    buf.write(",".join(names) + "\n")
    np.savetxt(buf, data, delimiter=",", fmt="%.17g")
    return buf.getvalue()


def _show(v: float, unit: str) -> str:
    if unit in _DISPLAY and math.isfinite(v):
        u, f = _DISPLAY[unit]
        return f"{v * f:.4g} {u}"
    return f"{v:.4g} {unit}" if math.isfinite(v) else "—"


def report_text(res, checks=None, files: dict[str, str] | None = None) -> str:
    """report.md of a run (Markdown)."""
    from .core import REQUIRED_QUANTITIES, STATED_RTOL

    files = files or {}
    e, v, s = res.ehsv, res.valve, res.settings
    lines = [
        f"# Virtual test stand: model {res.model}",
        "",
        "Standard servovalve tests after SAE ARP490 and ISO 10770-1/-2, run on the model's "
        "equations (see docs/rig.md for the set-ups and definitions).",
        "",
        f"- rated current {e.imax * 1e3:g} mA; rated spool travel {e.xs_max * 1e6:g} µm; "
        f"EHSV order {e.order:g}, hysteresis {e.hysteresis:g} %, threshold {e.threshold:g} %",
        f"- rated valve drop (no-load flow, threshold) {s.rated_dp / 1e5:g} bar; supply of the "
        f"other tests {res.psr / 1e5:g} bar; return {v.supply.pr / 1e5:g} bar",
        f"- EHSV driven by {res.spool_model}",
        f"- run time {res.seconds:.2f} s",
        "",
        "## Data-sheet quantities",
        "",
    ]
    dev = res.deviations()
    if res.stated:
        lines += [f"The valve was derived from a data sheet; its figures are beside the stand's "
                  f"readings (a deviation beyond {STATED_RTOL * 100:g} % is marked).", "",
                  "| test | quantity | value | SI value | data sheet | deviation |",
                  "|---|---|---:|---:|---:|---:|"]
    else:
        lines += ["| test | quantity | value | SI value |", "|---|---|---:|---:|"]
    for test, name, unit in REQUIRED_QUANTITIES:
        try:
            val = res.value(name, test)
            si = f"{val:.6g} {unit}"
            shown = _show(val, unit)
        except KeyError:
            shown, si = "not measured", ""
        row = f"| {test} | {name} | {shown} | {si} |"
        if res.stated:
            if name in dev:
                _got, want, d = dev[name]
                flag = "" if abs(d) <= STATED_RTOL else " **differs**"
                row += f" {_show(want, unit)} | {d * 100:+.1f} %{flag} |"
            elif name in res.stated:
                row += f" {_show(res.stated[name], unit)} | not measured |"
            else:
                row += " | |"
        lines.append(row)
    if checks:
        n_fail = sum(not c.passed for c in checks)
        lines += ["", f"## Acceptance limits: {'PASS' if n_fail == 0 else 'FAIL'} "
                      f"({len(checks) - n_fail} of {len(checks)} passed)", "",
                  "| quantity | value | min | max | unit | verdict |",
                  "|---|---:|---:|---:|---|---|"]
        for c in checks:
            lim = c.limit
            lines.append(f"| {lim.quantity} | {c.value:.6g} | {lim.lo:.6g} | {lim.hi:.6g} | "
                         f"{lim.unit} | {'pass' if c.passed else 'FAIL: ' + c.reason} |")
    for name, o in res.outcomes.items():
        lines += ["", f"## {name}", "", f"Set-up: {SETUPS[name]}. Standard: {STANDARDS[name]}.",
                  ""]
        if name in res.caveats:
            lines += [f"Note: {res.caveats[name]}.", ""]
        lines += ["| quantity | value | unit | meaning |", "|---|---:|---|---|"]
        for q in o.quantities:
            lines.append(f"| {q.name} | {q.value:.6g} | {q.unit} | {q.description} |")
        for n in o.notes:
            lines += ["", f"- {n}"]
        if name in files:
            lines += ["", f"![{name}]({files[name]})"]
        if f"{name}.csv" in files:
            lines += ["", f"Raw curves: [{files[name + '.csv']}]({files[name + '.csv']})"]
    if res.skipped:
        lines += ["", "## Tests not run", ""]
        for n, why in res.skipped.items():
            lines.append(f"- {n}: {why}")
    return "\n".join(lines) + "\n"


def write_outputs(res, out: Path, checks=None, folder=None, plot: bool = True) -> list[Path]:
    """Write every file of a run to ``out`` (which must exist); returns the paths written.

    ``folder``: an :class:`~servovalve.io.OutputFolder` to record the files in (CLI).
    """
    from .figures import FIGURES

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def note(p: Path) -> None:
        written.append(p)
        if folder is not None:
            folder.add(p)

    note(atomic_write(out / "rig.csv", rig_csv_text(res)))
    files: dict[str, str] = {}
    for name, o in res.outcomes.items():
        fn = f"curves_{name}.csv"
        note(atomic_write(out / fn, curves_csv_text(o.curves)))
        files[name + ".csv"] = fn
    if plot:
        import matplotlib

        if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "ps", "cairo"):
            matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from ..plotting import save_figure

        for name in res.outcomes:
            fn_, png = FIGURES[name]
            fig = fn_(res)
            note(save_figure(fig, out / png))
            plt.close(fig)
            files[name] = png
    if checks:
        lines = ["quantity,value,min,max,unit,passed,reason"]
        for c in checks:
            lines.append(f"{c.limit.quantity},{_fmt(c.value)},{_fmt(c.limit.lo)},"
                         f"{_fmt(c.limit.hi)},{c.limit.unit},{str(c.passed).lower()},{c.reason}")
        note(atomic_write(out / "limits.csv", "\n".join(lines) + "\n"))
    note(atomic_write(out / "report.md", report_text(res, checks, files)))
    return written
