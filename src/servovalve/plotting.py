"""Paper-style figures.

matplotlib is imported lazily inside the functions and no backend is forced: a library user keeps
their own; the CLI selects the headless ``Agg`` backend before calling in here.

Units on the axes follow the paper: spool displacement in µm, pressures in MPa, flows in L/min
(with the SI value m^3/s in the legend, so both readings are at hand).

Sections
--------
* helpers (units, colours, saving)
* characteristics: P12–xS and QJ–P12 families (paper Figs. 2, 5-7, 11)
* bench: time-domain responses (Figs. 8-10), P12 transient (Figs. 12-13), model overlays
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

__all__ = [
    "plot_pressure_map",
    "plot_flow_map",
    "plot_characteristic_grid",
    "plot_bench",
    "plot_p12_transient",
    "plot_overlay",
    "save_figure",
    "M_TO_UM",
    "PA_TO_MPA",
    "M3S_TO_LPM",
]

M_TO_UM = 1e6  #: m -> µm
PA_TO_MPA = 1e-6  #: Pa -> MPa
M3S_TO_LPM = 6e4  #: m^3/s -> L/min

#: Default half-height of the pressure axis, in units of PSR. Model A is unbounded and the
#: water hammer of C5/C5q/HF reaches hundreds of MPa at small openings; clipping at ±2 PSR keeps
#: the saturation at PSR readable.
YLIM_PSR = 2.0


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------


def _pyplot():
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path, dpi: int = 150) -> Path:
    """Save ``fig`` to ``path`` atomically (format from the extension) and return the path."""
    from .io import atomic_write

    return atomic_write(path, lambda p: fig.savefig(p, dpi=dpi, bbox_inches="tight"))


def _flow_label(q: float) -> str:
    """Legend label of a flow: L/min first, SI in brackets."""
    if q == 0:
        return "0"
    return f"{q * M3S_TO_LPM:+.3g} ({q:+.1e})"


def _signed_colors(values: np.ndarray) -> list:
    """Blue for negative, red for positive, black for zero; darker with magnitude."""
    plt = _pyplot()
    colormap = plt.get_cmap("coolwarm")
    vmax = float(np.max(np.abs(values))) or 1.0
    out = []
    for v in values:
        if v == 0:
            out.append("k")
        else:
            r = 0.35 + 0.65 * abs(v) / vmax  # keep small |v| away from the pale centre
            out.append(colormap(0.5 + 0.5 * math.copysign(r, v)))
    return out


def _psr_text(psr: float) -> str:
    return f"PSR = {psr * PA_TO_MPA:g} MPa"


def _clk_text(clk: float) -> str:
    return "CLk = 0" if clk == 0 else f"CLk = {clk:.3g} m³/(s·Pa)"


# --------------------------------------------------------------------------------------------
# Characteristics: P12–xS (paper Figs. 2, 5-7, 11) and QJ–P12 families
# --------------------------------------------------------------------------------------------


def _legend_entries(axes) -> tuple[list, list[str]]:
    """Unique (handle, label) pairs over ``axes``, in first-seen order."""
    handles: dict[str, object] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    if FLAGGED_LABEL in handles:  # the flag note goes last
        handles[FLAGGED_LABEL] = handles.pop(FLAGGED_LABEL)
    return list(handles.values()), list(handles)


def _psr_lines(ax, psr: float, vertical: bool = False) -> None:
    line = ax.axvline if vertical else ax.axhline
    for s in (1, -1):
        line(s * psr * PA_TO_MPA, color="0.35", ls="--", lw=1.0,
             label="±PSR" if s == 1 else None, zorder=1)


FLAGGED_LABEL = "dotted: cavitation floor / not converged"


def _plot_curve(ax, x, y, flag, color, label) -> None:
    """Solid where the solver is clean, dotted (same colour) where it flagged the point."""
    bad = flag != 0
    if not np.any(bad):
        ax.plot(x, y, color=color, lw=1.5, label=label, zorder=2)
        return
    # widen the flagged mask by one point so the dotted part joins the solid part
    near = bad | np.r_[bad[1:], False] | np.r_[False, bad[:-1]]
    ax.plot(x, np.where(bad, np.nan, y), color=color, lw=1.5, label=label, zorder=2)
    ax.plot(x, np.where(near, y, np.nan), color=color, lw=1.5, ls=":", zorder=2)
    ax.plot([], [], color="0.3", lw=1.5, ls=":", label=FLAGGED_LABEL)


def plot_pressure_map(family, ax=None, ylim_psr: float | None = YLIM_PSR, legend: bool = True):
    """Draw a P12–xS family: one curve per QJ, xS in µm, P12 in MPa, dashed lines at ±PSR.

    Parameters
    ----------
    family : CharacteristicMap
        A ``p12-xs`` map from :func:`servovalve.characteristics.pressure_map`.
    ax : matplotlib Axes, optional
        Where to draw; a new figure if None.
    ylim_psr : float or None
        Clip the P12 axis to ±``ylim_psr``·PSR (None: autoscale).
    legend : bool
        Draw the QJ legend on the axes.

    Returns
    -------
    ax : matplotlib Axes
    """
    if ax is None:
        _, ax = _pyplot().subplots(figsize=(7, 5))
    qj = family.qj_m3s[:, 0]
    xs_um = family.xs_m * M_TO_UM
    p_mpa = family.p12_pa * PA_TO_MPA
    for i, color in enumerate(_signed_colors(qj)):
        _plot_curve(ax, xs_um[i], p_mpa[i], family.flag[i], color, _flow_label(qj[i]))
    _psr_lines(ax, family.psr_pa)
    ax.axhline(0, color="0.8", lw=0.6, zorder=0)
    ax.axvline(0, color="0.8", lw=0.6, zorder=0)
    ax.set_xlim(xs_um.min(), xs_um.max())
    if ylim_psr is not None:
        ax.set_ylim(-ylim_psr * family.psr_pa * PA_TO_MPA, ylim_psr * family.psr_pa * PA_TO_MPA)
    ax.set_title(family.model)
    ax.set_xlabel("spool displacement xS [µm]")
    ax.set_ylabel("P12 = P1 − P2 [MPa]")
    ax.grid(True, alpha=0.3)
    if legend:
        ax.legend(*_legend_entries([ax]), title="QJ [L/min] (m³/s)", fontsize=8,
                  title_fontsize=8, loc="upper left")
    return ax


def plot_flow_map(family, ax=None, xlim_psr: float | None = YLIM_PSR, legend: bool = True):
    """Draw a QJ–P12 family: one curve per xS (µm), P12 in MPa, QJ in L/min, dashed ±PSR.

    Parameters
    ----------
    family : CharacteristicMap
        A ``qj-p12`` map from :func:`servovalve.characteristics.flow_map`.
    ax : matplotlib Axes, optional
        Where to draw; a new figure if None.
    xlim_psr : float or None
        Clip the P12 axis to ±``xlim_psr``·PSR (None: autoscale).
    legend : bool
        Draw the xS legend.
    """
    if ax is None:
        _, ax = _pyplot().subplots(figsize=(7, 5))
    xs = family.xs_m[:, 0]
    p_mpa = family.p12_pa * PA_TO_MPA
    q_lpm = family.qj_m3s * M3S_TO_LPM
    for i, color in enumerate(_signed_colors(xs)):
        label = "0" if xs[i] == 0 else f"{xs[i] * M_TO_UM:+.3g}"
        _plot_curve(ax, p_mpa[i], q_lpm[i], family.flag[i], color, label)
    _psr_lines(ax, family.psr_pa, vertical=True)
    if xlim_psr is not None:
        ax.set_xlim(-xlim_psr * family.psr_pa * PA_TO_MPA, xlim_psr * family.psr_pa * PA_TO_MPA)
    ax.set_title(family.model)
    ax.set_xlabel("P12 = P1 − P2 [MPa]")
    ax.set_ylabel("regulated flow QJ [L/min]")
    ax.grid(True, alpha=0.3)
    if legend:
        ax.legend(*_legend_entries([ax]), title="xS [µm]", fontsize=8, title_fontsize=8)
    return ax


def plot_characteristic_grid(maps: Sequence, path: str | Path | None = None, ncols: int = 4,
                             ylim_psr: float | None = YLIM_PSR):
    """Every model's P12–xS family side by side (2 × 4 for the eight registry models).

    Panels share both axes; the title of each panel is the model name, the figure title gives PSR
    and CLk, and one legend (QJ in L/min and m^3/s) serves all panels. Dashed lines at ±PSR make
    the saturation (C1–C3) and the water hammer above PSR (C5, C5q, HF) visible.

    Parameters
    ----------
    maps : sequence of CharacteristicMap
        ``p12-xs`` maps, all with the same QJ values and PSR.
    path : str or Path, optional
        If given, save the figure there atomically (format from the extension) and close it.
    ncols : int
        Panels per row (fewer if there are fewer maps).
    ylim_psr : float or None
        Clip the P12 axis to ±``ylim_psr``·PSR (None: autoscale).

    Returns
    -------
    fig : matplotlib Figure
    """
    plt = _pyplot()
    maps = list(maps)
    if not maps:
        raise ValueError("no characteristic maps to plot")
    n = len(maps)
    ncols = max(1, min(ncols, n))
    nrows = math.ceil(n / ncols)
    size = (9.0, 5.2) if n == 1 else (4.0 * ncols + 1.0, 3.6 * nrows + 1.4)
    fig, axes = plt.subplots(nrows, ncols, figsize=size,
                             sharex=True, sharey=True, squeeze=False, layout="constrained")
    for k, ax in enumerate(axes.flat):
        if k >= n:
            ax.set_visible(False)
            continue
        plot_pressure_map(maps[k], ax=ax, ylim_psr=ylim_psr, legend=False)
        if k % ncols:
            ax.set_ylabel("")
        if k < n - ncols:
            ax.set_xlabel("")
            ax.tick_params(labelbottom=False)
        else:
            ax.tick_params(labelbottom=True)
    first = maps[0]
    clip = "" if ylim_psr is None else (f"P12 axis clipped at ±{ylim_psr:g}·PSR: unbounded and "
                                        "water-hammer branches run off-scale")
    fig.suptitle(f"P12–xS characteristics: {_psr_text(first.psr_pa)}, {_clk_text(first.clk)}"
                 + (f"\n{clip}" if clip else ""), fontsize=12 if n > 1 else 10)
    # one legend for all panels, collected over every panel (only some have flagged points)
    handles, labels = _legend_entries(axes.flat[:n])
    legend = {"handles": handles, "labels": labels,
              "title": "QJ [L/min] (m³/s)", "fontsize": 9, "title_fontsize": 9}
    if n == 1:  # a single family: legend beside the axes
        axes[0, 0].legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), **legend)
    else:
        fig.legend(loc="outside lower center", ncol=min(len(labels), 8), frameon=False, **legend)
    if path is not None:
        save_figure(fig, path)
        plt.close(fig)
    return fig


# --------------------------------------------------------------------------------------------
# Bench: time-domain responses (paper Figs. 8-10) and the P12 transient (Figs. 12-13)
# --------------------------------------------------------------------------------------------

#: (signal, scale, axis label) of the six panels, in the paper's reading order.
BENCH_PANELS = (
    (("Com", "XJ"), 1e3, "Com, XJ [mm]"),
    (("XS",), M_TO_UM, "XS [µm]"),
    (("DXJ",), 1.0, "DXJ [m/s]"),
    (("FR",), 1e-3, "FR [kN]"),
    (("PSR",), PA_TO_MPA, "PSR [MPa]"),
    (("P12",), PA_TO_MPA, "P12 [MPa]"),
)
#: Window of the P12 transient after the load step (paper Figs. 12-13) [s].
LOAD_STEP_ZOOM = (0.195, 0.235)


def _model_colors(names: Sequence[str]) -> dict[str, object]:
    plt = _pyplot()
    cmap = plt.get_cmap("tab10")
    out, k = {}, 0
    for n in names:
        if n == "HF":
            out[n] = "black"
        else:
            out[n] = cmap(k % 10)
            k += 1
    return out


def plot_bench(res, path: str | Path | None = None, zoom: tuple[float, float] | None = None):
    """The paper's panels for one run: Com and XJ; XS; DXJ; FR; PSR; P12 (Figs. 8-10).

    Parameters
    ----------
    res : Result
        A bench run.
    path : str or Path, optional
        Save the figure there (atomically).
    zoom : (t0, t1), optional
        Restrict the time axis [s].
    """
    plt = _pyplot()
    fig, axes = plt.subplots(3, 2, figsize=(12, 8.5), sharex=True, constrained_layout=True)
    for ax, (sigs, scale, label) in zip(axes.T.ravel(), BENCH_PANELS, strict=True):
        for s in sigs:
            style = {"ls": "--", "color": "0.4", "lw": 1.2} if s == "Com" else {"lw": 1.2}
            ax.plot(res.t, res[s] * scale, label=s, **style)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        if len(sigs) > 1:
            ax.legend(loc="best", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    if zoom:
        axes[0, 0].set_xlim(*zoom)
    fig.suptitle(f"EHA test bench, model {res.model} — scenario '{res.scenario}' "
                 f"(dt = {res.dt:g} s)")
    if path is not None:
        save_figure(fig, path)
        plt.close(fig)
    return fig


def plot_p12_transient(results, path: str | Path | None = None,
                       window: tuple[float, float] = LOAD_STEP_ZOOM, title: str | None = None):
    """P12 after the load step (paper Figs. 12-13) for one or several runs.

    Parameters
    ----------
    results : Result or sequence of Result
    window : (t0, t1)
        Time window [s]; default the 4000 N load step at 0.2 s.
    """
    plt = _pyplot()
    if not isinstance(results, Sequence):
        results = [results]
    colors = _model_colors([r.model for r in results])
    fig, ax = plt.subplots(figsize=(8, 4.2), constrained_layout=True)
    for r in results:
        i0, i1 = np.searchsorted(r.t, window)
        lw = 1.8 if r.model == "HF" else 1.2
        ax.plot(r.t[i0:i1] * 1e3, r.P12[i0:i1] * PA_TO_MPA, color=colors[r.model], lw=lw,
                label=r.model)
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("P12 [MPa]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=9)
    ax.set_title(title or "P12 transient after the load step (FR = 4000 N at t = 0.2 s)")
    if path is not None:
        save_figure(fig, path)
        plt.close(fig)
    return fig


def plot_overlay(results, path: str | Path | None = None, reference: str = "HF",
                 zoom: tuple[float, float] | None = None):
    """Every model's response on the paper's panels, the reference in black."""
    plt = _pyplot()
    if isinstance(results, dict):
        results = list(results.values())
    names = [r.model for r in results]
    colors = _model_colors(names)
    fig, axes = plt.subplots(3, 2, figsize=(13, 9), sharex=True, constrained_layout=True)
    panels = (((("XJ",), 1e3, "XJ [mm]")),) + BENCH_PANELS[1:]
    for ax, (sigs, scale, label) in zip(axes.T.ravel(), panels, strict=True):
        s = sigs[-1]
        for r in results:
            ref = r.model == reference
            ax.plot(r.t, r[s] * scale, color=colors[r.model], lw=2.0 if ref else 1.0,
                    alpha=1.0 if ref else 0.85, label=r.model + (" (ref)" if ref else ""),
                    zorder=3 if ref else 2)
        if s == "XJ":
            ax.plot(results[0].t, results[0].Com * scale, ls=":", color="0.5", lw=1, label="Com")
        refs = [r for r in results if r.model == reference]
        if refs and s in ("DXJ", "P12"):
            # C1-C3 run back at ~1.8 m/s into the end stop and the incompressible models spike
            # at the PSR steps: keep the axis on the reference's range so the others stay legible
            lo, hi = np.min(refs[0][s]) * scale, np.max(refs[0][s]) * scale
            pad = 0.35 * (hi - lo)
            ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="lower left", fontsize=7, ncol=3)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    if zoom:
        axes[0, 0].set_xlim(*zoom)
    fig.suptitle("EHA test bench: every valve model on the same scenario and valve "
                 f"(reference {reference} in black; DXJ and P12 axes span the reference's range)")
    if path is not None:
        save_figure(fig, path)
        plt.close(fig)
    return fig


# --------------------------------------------------------------------------------------------
# Studies: fault signatures (how each fault mode shifts the measurable features)
# --------------------------------------------------------------------------------------------

def _severe_text(fault) -> str:
    """The value at severity 1 in words: '30 % loss', 'x4', '5 µm', '2e-12 m^3/(s Pa)'."""
    v = fault.severe
    if fault.unit == "-":
        return f"×{v:g}" if fault.healthy == 1.0 else f"{100 * v:g} % loss"
    if fault.unit == "m":
        return f"{v * M_TO_UM:g} µm"
    return f"{v:g} {fault.unit}"


#: SI unit -> (display factor, display unit) for study features.
_DISPLAY_UNITS = {"m": (1e3, "mm"), "Pa": (PA_TO_MPA, "MPa"), "A": (1e3, "mA"),
                  "s": (1e3, "ms"), "m/s": (1e3, "mm/s"), "m^3/s": (M3S_TO_LPM, "L/min"),
                  "N": (1e-3, "kN")}


def plot_fault_signatures(data, study, path: str | Path | None = None,
                          features: Sequence[str] | None = None, ncols: int = 3):
    """Fault-signature figure of a study: one panel per feature, x = normalised fault severity,
    one line per fault mode (colour) and model (line style).

    Parameters
    ----------
    data : pandas.DataFrame
        A study's dataset (:func:`servovalve.study.load_results`); the rows of its ``sweep``
        design blocks over ``fault.*`` factors are used.
    study : Study
        The study (feature definitions and units).
    path : str or Path, optional
        Write the figure there (atomically; format from the extension).
    features : sequence of str, optional
        Feature names, one panel each (default: the study's first six).
    ncols : int
        Panels per row.
    """
    plt = _pyplot()
    df = data
    names = list(features or [f.name for f in study.features][:6])
    fdefs = {f.name: f for f in study.features}
    sweep = df[df["sweep"].astype(str).str.startswith("fault.")]
    if sweep.empty:
        raise ValueError("the study has no sweep block over fault.* factors to plot")
    modes = list(dict.fromkeys(sweep["sweep"]))
    models = list(dict.fromkeys(sweep["model"]))
    cmap = plt.get_cmap("tab10")
    styles = ["-", "--", ":", "-."]
    markers = ["o", "s", "^", "v"]
    nrows = math.ceil(len(names) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 3.5 * nrows + 1.0),
                             squeeze=False, sharex=True)
    from .faults import FAULTS

    for ax, name in zip(axes.ravel(), names, strict=False):
        f = fdefs[name]
        scale, unit = _DISPLAY_UNITS.get(f.unit, (1.0, f.unit))
        for ci, mode in enumerate(modes):
            fault = mode.split(".", 1)[1]
            for mi, model in enumerate(models):
                sel = sweep[(sweep["sweep"] == mode) & (sweep["model"] == model)]
                if sel.empty:
                    continue
                sel = sel.sort_values(f"severity.{fault}")
                ax.plot(sel[f"severity.{fault}"], sel[name] * scale, color=cmap(ci % 10),
                        ls=styles[mi % 4], marker=markers[mi % 4], ms=3, lw=1.3)
        ax.set_title(f"{name}: {f.kind} of {f.signal}" +
                     ("" if f.window is None else f" on [{f.window[0]:g}, {f.window[1]:g}) s"),
                     fontsize=9)
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(True, alpha=0.3)
    for ax in axes.ravel()[len(names):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("fault severity (0 healthy, 1 severe) [-]")
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=cmap(ci % 10), lw=2,
                      label=f"{FAULTS[m.split('.', 1)[1]].label} "
                            f"(1 = {_severe_text(FAULTS[m.split('.', 1)[1]])})")
               for ci, m in enumerate(modes)]
    handles += [Line2D([], [], color="0.3", ls=styles[mi % 4], marker=markers[mi % 4], ms=4,
                       label=f"model {model}") for mi, model in enumerate(models)]
    fig.legend(handles=handles, loc="lower center", ncol=min(5, len(handles)), fontsize=8,
               frameon=False)
    fig.suptitle(f"Fault signatures — study {study.name!r}, scenario "
                 f"{study.scenario.name!r}: each fault alone, others healthy "
                 "(E = Com − XJ, tracking error; I = servo-amplifier current)")
    fig.tight_layout(rect=(0, 0.04 + 0.025 * math.ceil(len(handles) / 5), 1, 0.97))
    if path is not None:
        save_figure(fig, path)
        plt.close(fig)
    return fig
