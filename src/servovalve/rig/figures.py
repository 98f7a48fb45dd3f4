"""Data-sheet-style figures of a rig run (matplotlib, imported on use).

Flows in L/min, currents in % of rated current (the rated current named on the axis), pressures
in % of supply or MPa, frequency on a log axis. Each function draws one test on a new figure and
returns it; :func:`plot` dispatches by test name and saves when given a path.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["plot", "FIGURES"]

LPM = 6e4  # m^3/s -> L/min


def _plt():
    import matplotlib.pyplot as plt

    return plt


def _pct_label(res) -> str:
    return f"current [% of rated current, {res.imax * 1e3:g} mA]"


def _title(res, text: str) -> str:
    return f"{res.model}: {text}"


def _q(res, name):
    try:
        return res.value(name)
    except KeyError:
        return math.nan


def fig_no_load(res):
    plt = _plt()
    o = res.outcomes["no_load"]
    c, x = o.curves, o.extra
    imax = res.imax
    t, i, q = c["time_s"], c["current_a"], c["flow_m3s"]
    period = res.settings.cycle_period
    down = (t > 0.25 * period) & (t <= 0.75 * period)
    up = t > 0.75 * period
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 4.8))
    ax.plot(i[up] / imax * 100, q[up] * LPM, color="tab:blue", lw=1.4, label="current rising")
    ax.plot(i[down] / imax * 100, q[down] * LPM, color="tab:red", lw=1.0, ls="--",
            label="current falling")
    g = x["grid"]
    i0 = x["i0"] if math.isfinite(x["i0"]) else 0.0
    line = np.where(g >= i0, x["k_pos"], x["k_neg"]) * (g - i0)
    ax.plot(g / imax * 100, line * LPM, color="0.4", lw=0.8, ls=":", label="flow gain lines")
    ax.axhline(0, color="0.7", lw=0.6)
    ax.axvline(0, color="0.7", lw=0.6)
    ax.set_xlabel(_pct_label(res))
    ax.set_ylabel("no-load flow [L/min]")
    ax.set_title(_title(res, f"no-load flow at {res.settings.rated_dp / 1e5:g} bar valve drop"))
    txt = (f"rated flow {_q(res, 'rated_flow') * LPM:.3f} L/min\n"
           f"hysteresis {_q(res, 'hysteresis'):.3g} %\n"
           f"linearity {_q(res, 'linearity'):.3g} %\nsymmetry {_q(res, 'symmetry'):.4f}\n"
           f"null bias {_q(res, 'null_bias'):.3f} %")
    ax.text(0.03, 0.97, txt, transform=ax.transAxes, va="top", fontsize=8,
            bbox=dict(boxstyle="round", fc="white", ec="0.8"))
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    # the loop magnified: each branch's departure from the gain line, % of rated flow
    rated = x["rated"]
    for sel, col, ls, lab in ((up, "tab:blue", "-", "rising"), (down, "tab:red", "--",
                                                                  "falling")):
        ib = i[sel]
        ln = np.where(ib >= i0, x["k_pos"], x["k_neg"]) * (ib - i0)
        ax2.plot(ib / imax * 100, (q[sel] - ln) / rated * 100, color=col, ls=ls, lw=1.2,
                 label=f"current {lab}")
    ax2.plot(g / imax * 100, (x["q_normal"] - line) / rated * 100, color="k", lw=0.8,
             label="normal curve (mid-points)")
    ax2.axhline(0, color="0.7", lw=0.6)
    ax2.set_xlabel(_pct_label(res))
    ax2.set_ylabel("flow − gain line [% of rated flow]")
    ax2.set_title("hysteresis loop and linearity, magnified")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def fig_threshold(res):
    plt = _plt()
    c = res.outcomes["threshold"].curves
    imax = res.imax
    i, q = c["current_a"] / imax * 100, c["flow_m3s"] * LPM
    th = _q(res, "threshold")
    fig, (ax, az) = plt.subplots(1, 2, figsize=(12, 4.8))
    ax.plot(i, q, lw=1.0)
    ax.set_xlabel(_pct_label(res))
    ax.set_ylabel("no-load flow [L/min]")
    ax.set_title(_title(res, f"threshold: small reversals, threshold {th:.3g} %"))
    ax.grid(alpha=0.3)
    # zoom on the last reversal at the top of the cycle
    k = int(np.argmax(i[i.size // 2:])) + i.size // 2
    width = max(4 * th if math.isfinite(th) else 0.0, 0.2)
    sel = (np.arange(i.size) >= k) & (i >= i[k] - width)
    stop = np.nonzero(~sel[k:])[0]
    end = k + (stop[0] if stop.size else i.size - k)
    j0 = max(k - (end - k), 0)
    az.plot(i[j0:k + 1], q[j0:k + 1], color="tab:blue", lw=1.2, label="current rising")
    az.plot(i[k:end], q[k:end], color="tab:red", lw=1.2, ls="--", label="after the reversal")
    if math.isfinite(th) and th > 0:
        az.axvspan(i[k] - th, i[k], color="0.85", label=f"threshold {th:.3g} %")
    az.set_xlim(i[k] - width, i[k] + 0.1 * width)
    lo, hi = np.nanmin(q[j0:end]), np.nanmax(q[j0:end])
    az.set_ylim(lo - 0.05 * (hi - lo + 1e-12), hi + 0.05 * (hi - lo + 1e-12))
    az.set_xlabel(_pct_label(res))
    az.set_ylabel("no-load flow [L/min]")
    az.set_title("the reversal at the top, magnified")
    az.legend(fontsize=8, loc="lower right")
    az.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def fig_leakage(res):
    plt = _plt()
    c = res.outcomes["leakage"].curves
    imax = res.imax
    t = c["time_s"]
    meas = t > 0.25 * res.settings.cycle_period
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    ax.plot(c["current_a"][meas] / imax * 100, c["leakage_m3s"][meas] * LPM, lw=1.2)
    qn = _q(res, "null_leakage")
    ax.plot([_q(res, "leakage_peak_current")], [qn * LPM], "v", color="tab:red",
            label=f"null peak: {qn * LPM:.4g} L/min ({qn:.3g} m³/s)")
    q0 = _q(res, "leakage_at_null")
    i0 = res.outcomes["leakage"].extra.get("i_null", 0.0)
    ax.plot([i0 / imax * 100], [q0 * LPM], "o", color="k", ms=4,
            label=f"at null (P12 = 0): {q0 * LPM:.4g} L/min")
    tare = _q(res, "tare_leakage")
    ax.axhline(tare * LPM, color="0.5", ls=":", lw=0.8,
               label=f"at ±100 %: {tare * LPM:.3g} L/min")
    ax.set_xlabel(_pct_label(res))
    ax.set_ylabel("internal leakage, supply to return [L/min]")
    ax.set_ylim(bottom=0)
    ax.set_title(_title(res, f"internal leakage, ports blocked, supply {res.psr / 1e5:g} bar"))
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def fig_pressure_gain(res):
    plt = _plt()
    c = res.outcomes["pressure_gain"].curves
    imax, psr = res.imax, res.psr
    t = c["time_s"]
    i, p = c["current_a"], c["p12_pa"]
    period = res.settings.cycle_period / 2.0
    meas = t > 0.25 * period
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    ax.plot(i[meas] / imax * 100, p[meas] / psr * 100, lw=1.2, label="P12 (ports blocked)")
    g0 = _q(res, "pressure_gain")
    span = _q(res, "pressure_span_40")
    ii = np.linspace(-0.6, 0.6, 3) * 0.4 * psr / g0
    ax.plot(ii / imax * 100, g0 * ii / psr * 100, color="tab:red", ls="--", lw=1.0,
            label=f"slope at null {g0:.3g} Pa/A")
    for lev in (-40, 40):
        ax.axhline(lev, color="0.5", ls=":", lw=0.8)
    ax.set_xlim(-3 * span, 3 * span)
    ax.set_ylim(-110, 110)
    ax.set_xlabel(_pct_label(res))
    ax.set_ylabel("load pressure P12 [% of supply]")
    ax.set_title(_title(res, f"pressure gain, supply {psr / 1e5:g} bar"))
    ax.text(0.03, 0.97, f"±40 % of supply within {span:.3g} % of rated current",
            transform=ax.transAxes, va="top", fontsize=8)
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def fig_load(res):
    plt = _plt()
    c = res.outcomes["load"].curves
    imax, psr = res.imax, res.psr
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    cur = c["current_a"]
    levels = list(dict.fromkeys(cur.tolist()))
    cmap = plt.get_cmap("coolwarm")
    for lv in sorted(levels):
        sel = cur == lv
        col = cmap(0.5 + 0.5 * lv / imax)
        ax.plot(c["p12_pa"][sel] / psr * 100, c["flow_m3s"][sel] * LPM, color=col, lw=1.2,
                label=f"{lv / imax * 100:+.0f} %")
    ax.axhline(0, color="0.7", lw=0.6)
    ax.axvline(0, color="0.7", lw=0.6)
    ax.set_xlabel(f"load pressure P12 = P1 − P2 [% of supply, {psr / 1e5:g} bar]")
    ax.set_ylabel("load flow QJ [L/min]")
    ax.set_title(_title(res, "pressure–flow (load) curves"))
    ax.legend(title="current", fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def fig_bode(res):
    plt = _plt()
    c = res.outcomes["frequency"].curves
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.5, 7), sharex=True)
    amps = list(dict.fromkeys(c["amplitude_pct"].tolist()))
    styles = {"flow": "-", "spool": "--"}
    colors = plt.get_cmap("tab10")
    for k, a in enumerate(amps):
        sel = c["amplitude_pct"] == a
        f = c["frequency_hz"][sel]
        for key, ls in styles.items():
            lab = f"{key} at ±{a:g} %"
            a1.semilogx(f, c[f"{key}_ratio_db"][sel], ls=ls, color=colors(k), lw=1.2,
                        marker="o" if key == "flow" else None, ms=2.5, label=lab)
            a2.semilogx(f, c[f"{key}_phase_deg"][sel], ls=ls, color=colors(k), lw=1.2,
                        marker="o" if key == "flow" else None, ms=2.5, label=lab)
    a1.axhline(-3, color="0.5", ls=":", lw=0.8)
    a2.axhline(-90, color="0.5", ls=":", lw=0.8)
    f3, f90 = _q(res, "f_3db"), _q(res, "f_90deg")
    if math.isfinite(f3):
        a1.axvline(f3, color="tab:red", lw=0.7, ls=":")
    if math.isfinite(f90):
        a2.axvline(f90, color="tab:red", lw=0.7, ls=":")
    a1.set_ylabel(f"amplitude ratio [dB, 0 dB at {res.settings.freq_min:g} Hz]")
    a2.set_ylabel("phase [deg]")
    a2.set_xlabel("frequency [Hz]")
    lo = float(np.nanmin(c["flow_phase_deg"]))
    a2.set_ylim(min(-180, 30 * math.floor(lo / 30)), 10)
    a2.set_yticks(np.arange(0, a2.get_ylim()[0] - 1, -45))
    lo_db = float(np.nanmin([np.nanmin(c["flow_ratio_db"]), np.nanmin(c["spool_ratio_db"])]))
    a1.set_ylim(max(-60.0, 5 * math.floor((lo_db - 2) / 5)), 3)
    a1.set_title(_title(res, f"frequency response, no load, supply {res.psr / 1e5:g} bar: "
                             f"−3 dB at {f3:.4g} Hz, −90° at {f90:.4g} Hz"), fontsize=10)
    for a in (a1, a2):
        a.grid(which="both", alpha=0.3)
    a1.legend(fontsize=8)
    fig.tight_layout()
    return fig


def fig_step(res):
    plt = _plt()
    c = res.outcomes["step"].curves
    t = c["time_s"] * 1e3
    q, x = c["flow_m3s"], c["xs_m"]
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    ax.plot(t, (q - q[0]) / (q[-1] - q[0]) * 100, lw=1.4, label="flow")
    ax.plot(t, (x - x[0]) / (x[-1] - x[0]) * 100, lw=1.0, ls="--", label="spool position")
    ax.axhline(90, color="0.5", ls=":", lw=0.8)
    t90 = _q(res, "t90")
    ax.axvline(t90 * 1e3, color="tab:red", ls=":", lw=0.8, label=f"t90 = {t90 * 1e3:.3g} ms")
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("response [% of final value]")
    ax.set_title(_title(res, f"step response 0 → {res.settings.step_amplitude:g} % rated "
                             "current, no load"))
    ax.set_xlim(0, min(t[-1], 6 * t90 * 1e3) if math.isfinite(t90) else t[-1])
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def fig_coil(res):
    plt = _plt()
    c = res.outcomes["coil"].curves
    t = c["time_s"] * 1e3
    r, ll = _q(res, "coil_resistance"), _q(res, "coil_inductance")
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    ax.plot(t, c["current_a"] * 1e3, lw=1.4, label="coil current")
    v = float(c["voltage_v"][0])
    ax.axhline(v / r * 1e3, color="0.5", ls=":", lw=0.8, label=f"V/R, R = {r:.4g} Ω")
    ax.axvline(ll / r * 1e3, color="tab:red", ls=":", lw=0.8,
               label=f"L/R = {ll / r * 1e3:.3g} ms, L = {ll:.4g} H")
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("coil current [mA]")
    ax.set_title(_title(res, f"coil: voltage step {v:.3g} V, amplifier loop open"))
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


#: test name -> (figure function, file name)
FIGURES = {
    "no_load": (fig_no_load, "flow_vs_current.png"),
    "threshold": (fig_threshold, "threshold.png"),
    "leakage": (fig_leakage, "leakage.png"),
    "pressure_gain": (fig_pressure_gain, "pressure_gain.png"),
    "load": (fig_load, "load_curves.png"),
    "frequency": (fig_bode, "bode.png"),
    "step": (fig_step, "step_response.png"),
    "coil": (fig_coil, "coil_step.png"),
}


def plot(res, test: str | None = None, path: str | Path | None = None):
    """Figure of ``test`` (None: the first test run); saved atomically to ``path`` if given."""
    name = test or next(iter(res.outcomes))
    if name not in res.outcomes:
        raise KeyError(f"test {name!r} was not run (run: {', '.join(res.outcomes)})")
    fig = FIGURES[name][0](res)
    if path is not None:
        from ..plotting import save_figure

        save_figure(fig, path)
    return fig
