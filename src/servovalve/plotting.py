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
from collections.abc import Mapping, Sequence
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
    "model_color",
    "robust_limits",
    "mark_clipped",
    "hidden_under",
    "MODEL_COLORS",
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


class _ModelColours(Mapping):
    """Model name -> colour, read from the registry entries (``ValveModel.colour``) at the time
    of the lookup, so a model registered at run time has its own."""

    def _table(self) -> dict[str, str]:
        from .valves.registry import MODELS

        return {m.name: m.colour for m in MODELS.values() if m.colour is not None}

    def __getitem__(self, name: str) -> str:
        return self._table()[name]

    def __iter__(self):
        return iter(self._table())

    def __len__(self) -> int:
        return len(self._table())


#: One colour per model, used by every figure (HF, the reference, in black), from the registry.
#: Inputs (Com, FR, PSR) are drawn in :data:`INPUT_COLOR`.
MODEL_COLORS: Mapping[str, str] = _ModelColours()
INPUT_COLOR = "0.45"
_SPARE_COLORS = ("tab:cyan", "tab:pink", "tab:gray", "gold", "navy", "teal")


def model_color(name: str):
    """The colour of model ``name`` in every figure (a model outside the registry gets a spare
    colour chosen by its name, so that it too keeps one colour across figures)."""
    if name in MODEL_COLORS:
        return MODEL_COLORS[name]
    return _SPARE_COLORS[sum(map(ord, name)) % len(_SPARE_COLORS)]


def _line_width(name: str) -> float:
    """Line width of model ``name``'s curves [pt] (its registry entry's; 1.2 outside it)."""
    from .valves.registry import MODELS

    m = MODELS.get(name.lower())
    return m.line_width if m is not None else 1.2


#: Two curves closer than this fraction of the axis span everywhere are drawn one over the
#: other (a 1.2 pt line is ~0.5 % of a 3-inch axis): the lower one is marked as hidden.
HIDDEN_TOL = 2.5e-3


def robust_limits(values: Sequence[np.ndarray], reach: float = 0.3, margin: float = 0.05
                  ) -> tuple[float, float] | None:
    """Axis limits that a few samples (the spike of an incompressible model at an input step)
    do not set.

    The central range is taken between the quantiles ``q`` and ``1 - q`` of all finite values,
    ``q`` leaving out at least 3 samples of each curve on each side (at least 0.1 %); it is
    extended to the farthest samples that lie within ``reach`` times that range of it (so a
    real, brief excursion is shown whole, and a spike beyond has no say in the scale), and
    padded by ``margin``. Samples outside are clipped (mark them with :func:`mark_clipped`).

    Returns
    -------
    (lo, hi) or None
        None if there is nothing finite to scale on, or every value is equal.
    """
    arrays = [np.asarray(v, dtype=float).ravel() for v in values]
    arrays = [a[np.isfinite(a)] for a in arrays]
    arrays = [a for a in arrays if a.size]
    if not arrays:
        return None
    y = np.concatenate(arrays)
    q = min(0.05, max(1e-3, 3.0 / min(a.size for a in arrays)))
    lo_c, hi_c = (float(v) for v in np.quantile(y, [q, 1.0 - q]))
    y_min, y_max = float(y.min()), float(y.max())
    if hi_c <= lo_c:  # flat but for a few samples: scale on everything
        lo_c, hi_c = y_min, y_max
    span = hi_c - lo_c
    if span <= 0:
        return None
    lo = float(y[y >= lo_c - reach * span].min())
    hi = float(y[y <= hi_c + reach * span].max())
    pad = margin * (hi - lo)
    return lo - pad, hi + pad


def mark_clipped(ax, t: np.ndarray, y: np.ndarray, lim: tuple[float, float] | None, color
                 ) -> tuple[int, float, float]:
    """Mark samples of ``y`` outside ``lim`` with a triangle on the axis edge (▲ above,
    ▼ below, one per run of consecutive samples).

    Returns
    -------
    (count, low, high)
        Number of off-scale samples, the lowest value below the axis and the highest above it
        (NaN where none).
    """
    if lim is None:
        return 0, math.nan, math.nan
    lo, hi = lim
    n, low, high = 0, math.nan, math.nan
    for side, mask, marker in ((hi, y > hi, "^"), (lo, y < lo, "v")):
        if not np.any(mask):
            continue
        n += int(np.count_nonzero(mask))
        if marker == "^":
            high = float(np.max(y[mask]))
        else:
            low = float(np.min(y[mask]))
        starts = np.flatnonzero(mask & ~np.r_[False, mask[:-1]])
        ax.plot(t[starts], np.full(starts.size, side), ls="none", marker=marker, ms=6,
                color=color, mec="white", mew=0.5, clip_on=False, zorder=5)
    return n, low, high


CLIPPED_LABEL = "▲▼ off-scale samples (clipped at the axis)"


def _clipped_handle():
    from matplotlib.lines import Line2D

    return Line2D([], [], ls="none", marker="^", ms=6, color="0.3", label=CLIPPED_LABEL)


def hidden_under(curves: Sequence[tuple[str, Sequence[np.ndarray]]],
                 lims: Sequence[tuple[float, float] | None], tol: float = HIDDEN_TOL
                 ) -> dict[str, str]:
    """Which curves are drawn under another one, everywhere.

    Parameters
    ----------
    curves : sequence of (name, [y per panel])
        In drawing order (a later curve is drawn over an earlier one); each curve has one array
        per panel (all curves the same shape in a panel).
    lims : sequence of (lo, hi) or None
        The y-limits of each panel: curves are compared as drawn (clipped to the limits), with
        a tolerance of ``tol`` times the panel's span.

    Returns
    -------
    dict
        name -> name of the top-most curve it is indistinguishable from in every panel.
    """
    out: dict[str, str] = {}
    for i, (name, ys) in enumerate(curves):
        for other, zs in reversed(curves[i + 1:]):
            same = True
            for y, z, lim in zip(ys, zs, lims, strict=True):
                y, z = np.asarray(y, dtype=float), np.asarray(z, dtype=float)
                if y.shape != z.shape:
                    same = False
                    break
                if lim is None:
                    finite = np.isfinite(y) & np.isfinite(z)
                    if not np.any(finite):
                        continue
                    lo = float(min(y[finite].min(), z[finite].min()))
                    hi = float(max(y[finite].max(), z[finite].max()))
                else:
                    lo, hi = lim
                span = (hi - lo) or 1.0
                yc, zc = np.clip(y, lo, hi), np.clip(z, lo, hi)
                both_nan = np.isnan(yc) & np.isnan(zc)
                diff = np.where(both_nan, 0.0, np.abs(yc - zc))
                if not np.all(diff <= tol * span):  # NaN against a value counts as different
                    same = False
                    break
            if same:
                out[name] = other
                break
    return out


def hidden_label(name: str, hidden: dict[str, str], suffix: str = "") -> str:
    """Legend label of a curve: ``"C1 (= C3, hidden)"`` if it lies under another one."""
    return name + suffix + (f" (= {hidden[name]}, hidden)" if name in hidden else "")


# --------------------------------------------------------------------------------------------
# Characteristics: P12–xS (paper Figs. 2, 5-7, 11) and QJ–P12 families
# --------------------------------------------------------------------------------------------


CAVITATION_LABEL = "dotted: a port at the cavitation floor"
NOT_CONVERGED_LABEL = "red ×: not converged (P12 not trusted)"
#: Legend notes that go after the curves, in this order.
_NOTES = (CAVITATION_LABEL, NOT_CONVERGED_LABEL)


def _legend_entries(axes) -> tuple[list, list[str]]:
    """Unique (handle, label) pairs over ``axes``, in first-seen order, the flag notes last."""
    handles: dict[str, object] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    for note in _NOTES:
        if note in handles:
            handles[note] = handles.pop(note)
    return list(handles.values()), list(handles)


def _psr_lines(ax, psr: float, vertical: bool = False) -> None:
    line = ax.axvline if vertical else ax.axhline
    for s in (1, -1):
        line(s * psr * PA_TO_MPA, color="0.35", ls="--", lw=1.0,
             label="±PSR" if s == 1 else None, zorder=1)


def _plot_curve(ax, x, y, flag, color, label, clip: tuple[float, float] | None = None,
                swap: bool = False) -> None:
    """Solid where the solver is clean; dotted (same colour) at the cavitation floor (flag 1);
    red crosses, off the curve, where it did not converge (flag 2: the value is not trusted).

    ``swap`` draws ``y`` on the horizontal axis (QJ–P12 maps, ``clip`` then bounds ``y``)."""
    cav, nc = flag == 1, flag == 2

    def draw(a, b, **kw):
        return ax.plot(b, a, **kw) if swap else ax.plot(a, b, **kw)

    if not np.any(cav | nc):
        draw(x, y, color=color, lw=1.5, label=label, zorder=2)
        return
    # widen the cavitation mask by one point so the dotted part joins the solid part
    near = cav | np.r_[cav[1:], False] | np.r_[False, cav[:-1]]
    draw(x, np.where(cav | nc, np.nan, y), color=color, lw=1.5, label=label, zorder=2)
    if np.any(cav):
        draw(x, np.where(near & ~nc, y, np.nan), color=color, lw=1.5, ls=":", zorder=2)
        ax.plot([], [], color="0.3", lw=1.5, ls=":", label=CAVITATION_LABEL)
    if np.any(nc):
        yc = y[nc] if clip is None else np.clip(y[nc], *clip)
        draw(x[nc], yc, ls="none", marker="x", ms=5, mew=1.2, color="red", zorder=4,
             clip_on=False)
        ax.plot([], [], ls="none", marker="x", ms=5, mew=1.2, color="red",
                label=NOT_CONVERGED_LABEL)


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
    lim = None if ylim_psr is None else (-ylim_psr * family.psr_pa * PA_TO_MPA,
                                         ylim_psr * family.psr_pa * PA_TO_MPA)
    for i, color in enumerate(_signed_colors(qj)):
        _plot_curve(ax, xs_um[i], p_mpa[i], family.flag[i], color, _flow_label(qj[i]), lim)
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
        lim = None if xlim_psr is None else (-xlim_psr * family.psr_pa * PA_TO_MPA,
                                             xlim_psr * family.psr_pa * PA_TO_MPA)
        _plot_curve(ax, q_lpm[i], p_mpa[i], family.flag[i], color, label, lim, swap=True)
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


def _same_families(maps: Sequence, ylim_psr: float | None) -> dict[str, list[str]]:
    """model -> the other models whose P12–xS family is the same as drawn (equal within
    :data:`HIDDEN_TOL` of the P12 axis span, on the same grid)."""
    out: dict[str, list[str]] = {}
    for a in maps:
        for b in maps:
            if a is b or a.p12_pa.shape != b.p12_pa.shape or not np.array_equal(a.xs_m, b.xs_m) \
                    or not np.array_equal(a.qj_m3s, b.qj_m3s):
                continue
            lim = None if ylim_psr is None else (-ylim_psr * a.psr_pa, ylim_psr * a.psr_pa)
            ya = [np.where(a.flag == 2, np.nan, a.p12_pa)]
            yb = [np.where(b.flag == 2, np.nan, b.p12_pa)]
            if hidden_under([(a.model, ya), (b.model, yb)], [lim]):
                out.setdefault(a.model, []).append(b.model)
    return out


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
    # identical families (C1, C2, C3 at CLk = 0) would pass for a plotting slip: say so
    same = _same_families(maps, ylim_psr)
    for k, m in enumerate(maps):
        if same.get(m.model):
            axes.flat[k].set_title(f"same curves as {', '.join(same[m.model])}", loc="right",
                                   fontsize=8, color="0.3")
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
#: Bench inputs (the same for every model): drawn in grey.
INPUT_SIGNALS = ("Com", "FR", "PSR")


def _unit_of(label: str) -> str:
    """``"P12 [MPa]"`` -> ``"MPa"``."""
    return label[label.rfind("[") + 1:label.rfind("]")] if "[" in label else ""


def _clip_note(ax, clipped: list[tuple[str, int, float, float]], unit: str) -> None:
    """Name, on the panel, what runs off-scale and how far: ``off-scale: C5 to −10.2 and
    +19.1 MPa``."""
    if not clipped:
        return
    parts = []
    for name, _n, low, high in clipped:
        ends = " and ".join(f"{v:+.3g}" for v in (low, high) if not math.isnan(v))
        parts.append(f"{name + ' ' if name else ''}to {ends}")
    text = "off-scale: " + "; ".join(parts[:4]) + ("; …" if len(parts) > 4 else "") + f" {unit}"
    ax.set_title(text, loc="right", fontsize=7.5, color="0.25")


def _window(t: np.ndarray, zoom: tuple[float, float] | None) -> slice:
    if zoom is None:
        return slice(None)
    i0, i1 = np.searchsorted(t, zoom)
    return slice(int(i0), int(i1))


def plot_bench(res, path: str | Path | None = None, zoom: tuple[float, float] | None = None):
    """The paper's panels for one run: Com and XJ; XS; DXJ; FR; PSR; P12 (Figs. 8-10).

    The model's outputs are drawn in its colour (:data:`MODEL_COLORS`), the inputs (Com, FR,
    PSR) in grey. Each axis is scaled by :func:`robust_limits`, so that the one-sample spike of
    an incompressible model at a supply-pressure step does not flatten the rest; off-scale
    samples are marked on the axis edge and their range is written on the panel.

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
    color = model_color(res.model)
    win = _window(res.t, zoom)
    fig, axes = plt.subplots(3, 2, figsize=(12, 8.5), sharex=True, constrained_layout=True)
    any_clipped = False
    for ax, (sigs, scale, label) in zip(axes.T.ravel(), BENCH_PANELS, strict=True):
        ys = {s: res[s][win] * scale for s in sigs}
        t = res.t[win]
        for s, y in ys.items():
            if s in INPUT_SIGNALS:
                style = {"ls": "--" if s == "Com" else "-", "color": INPUT_COLOR, "lw": 1.2}
            else:
                style = {"color": color, "lw": 1.2}
            ax.plot(t, y, label=s + (" (input)" if s in INPUT_SIGNALS else ""), **style)
        lim = robust_limits(list(ys.values()))
        clipped = []
        for s, y in ys.items():
            n, lo, hi = mark_clipped(ax, t, y, lim, INPUT_COLOR if s in INPUT_SIGNALS else color)
            if n:
                clipped.append(("" if len(ys) == 1 else s, n, lo, hi))
        if lim is not None:
            ax.set_ylim(*lim)
        _clip_note(ax, clipped, _unit_of(label))
        any_clipped |= bool(clipped)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        if len(sigs) > 1:
            ax.legend(loc="best", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    if zoom:
        axes[0, 0].set_xlim(*zoom)
    note = "; ▲▼ on an axis edge: off-scale samples" if any_clipped else ""
    fig.suptitle(f"EHA test bench, model {res.model} — scenario '{res.scenario}' "
                 f"(dt = {res.dt:g} s){note}")
    if path is not None:
        save_figure(fig, path)
        plt.close(fig)
    return fig


def plot_p12_transient(results, path: str | Path | None = None,
                       window: tuple[float, float] = LOAD_STEP_ZOOM, title: str | None = None):
    """P12 after the load step (paper Figs. 12-13) for one or several runs.

    One colour per model (:data:`MODEL_COLORS`); a curve that lies under another one over the
    whole window is marked in the legend (``"C5 (= C2, hidden)"``); robust axis limits with
    off-scale samples marked (see :func:`plot_bench`).

    Parameters
    ----------
    results : Result or sequence of Result
    window : (t0, t1)
        Time window [s]; default the 4000 N load step at 0.2 s.
    """
    plt = _pyplot()
    if not isinstance(results, Sequence):
        results = [results]
    fig, ax = plt.subplots(figsize=(8, 4.2), constrained_layout=True)
    curves = []
    for r in results:
        w = _window(r.t, window)
        curves.append((r.model, r.t[w] * 1e3, r.P12[w] * PA_TO_MPA))
    lim = robust_limits([y for _n, _t, y in curves])
    hidden = hidden_under([(n, [y]) for n, _t, y in curves], [lim])
    clipped = []
    for name, t, y in curves:
        lw = _line_width(name)
        ax.plot(t, y, color=model_color(name), lw=lw, label=hidden_label(name, hidden))
        n, lo, hi = mark_clipped(ax, t, y, lim, model_color(name))
        if n:
            clipped.append((name if len(curves) > 1 else "", n, lo, hi))
    if lim is not None:
        ax.set_ylim(*lim)
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("P12 [MPa]")
    ax.grid(True, alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    if clipped:
        handles.append(_clipped_handle())
        labels.append(CLIPPED_LABEL)
    ax.legend(handles, labels, loc="best", fontsize=9)
    ax.set_title(title or "P12 transient after the load step (FR = 4000 N at t = 0.2 s)")
    _clip_note(ax, clipped, "MPa")
    if path is not None:
        save_figure(fig, path)
        plt.close(fig)
    return fig


def plot_overlay(results, path: str | Path | None = None, reference: str = "HF",
                 zoom: tuple[float, float] | None = None):
    """Every model's response on the paper's panels, the reference in black.

    One colour per model (:data:`MODEL_COLORS`). The inputs (Com, FR, PSR), the same for every
    model, are drawn once in grey. A model whose curves lie under another model's in every
    output panel is marked in the legend (``"C1 (= C3, hidden)"``). The XJ and XS axes are
    scaled robustly on every model (:func:`robust_limits`); DXJ and P12 on the reference's
    range, so that models running away (C1–C3 into the end stop) or spiking (incompressible
    models at the PSR steps) do not flatten it: their off-scale samples are marked on the axis
    edge and their range written on the panel.
    """
    plt = _pyplot()
    if isinstance(results, dict):
        results = list(results.values())
    refs = [r for r in results if r.model == reference]
    # the reference on top of the others, whatever its place in the list
    order = [r for r in results if r.model != reference] + refs
    t_all = results[0].t
    win = _window(t_all, zoom)
    fig, axes = plt.subplots(3, 2, figsize=(13, 9.5), sharex=True, layout="constrained")
    panels = dict(zip(("XJ", "XS", "DXJ", "FR", "PSR", "P12"), axes.T.ravel(), strict=True))
    scales = {sigs[-1]: (scale, label) for sigs, scale, label in BENCH_PANELS}
    scales["XJ"] = (1e3, "XJ [mm]")
    outputs = ("XJ", "XS", "DXJ", "P12")
    data = {s: [r[s][win] * scales[s][0] for r in order] for s in outputs}
    lims = {}
    for s in outputs:
        base = [refs[0][s][win] * scales[s][0]] if refs and s in ("DXJ", "P12") else data[s]
        if s == "XJ":
            base = [*base, results[0].Com[win] * 1e3]
        lims[s] = robust_limits(base, margin=0.08)
    hidden = hidden_under([(r.model, [data[s][k] for s in outputs]) for k, r in enumerate(order)],
                          [lims[s] for s in outputs])
    t = t_all[win]
    any_clipped = False
    for s in outputs:
        ax = panels[s]
        clipped = []
        for k, r in enumerate(order):
            ref = r.model == reference
            ax.plot(t, data[s][k], color=model_color(r.model), lw=2.0 if ref else 1.1,
                    alpha=1.0 if ref else 0.9, zorder=3 if ref else 2,
                    label=hidden_label(r.model, hidden, " (ref)" if ref else ""))
            n, lo, hi = mark_clipped(ax, t, data[s][k], lims[s], model_color(r.model))
            if n:
                clipped.append((r.model, n, lo, hi))
        if s == "XJ":
            ax.plot(t, results[0].Com[win] * 1e3, ls=":", color=INPUT_COLOR, lw=1,
                    label="Com (input)")
        if lims[s] is not None:
            ax.set_ylim(*lims[s])
        _clip_note(ax, _merge_clipped(clipped), _unit_of(scales[s][1]))
        any_clipped |= bool(clipped)
    for s in ("FR", "PSR"):  # inputs: the same for every model, drawn once
        ax = panels[s]
        ys = [r[s][win] for r in results]
        if all(np.array_equal(ys[0], y) for y in ys[1:]):
            ax.plot(t, ys[0] * scales[s][0], color=INPUT_COLOR, lw=1.5,
                    label=f"{s} (input, the same for every model)")
        else:
            for r, y in zip(results, ys, strict=True):
                ax.plot(t, y * scales[s][0], color=model_color(r.model), lw=1.1, label=r.model)
        ax.legend(loc="best", fontsize=8)
    for s, ax in panels.items():
        ax.set_ylabel(scales[s][1])
        ax.grid(True, alpha=0.3)
    handles, labels = panels["XJ"].get_legend_handles_labels()
    if any_clipped:
        handles.append(_clipped_handle())
        labels.append(CLIPPED_LABEL)
    # below the panels: inside one, the legend would hide the curves it names
    fig.legend(handles, labels, loc="outside lower center", fontsize=8, ncol=min(6, len(labels)),
               frameon=False)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    if zoom:
        axes[0, 0].set_xlim(*zoom)
    fig.suptitle("EHA test bench: every valve model on the same scenario and valve "
                 f"(reference {reference} in black; DXJ and P12 axes span the reference's range, "
                 "▲▼ mark off-scale samples)")
    if path is not None:
        save_figure(fig, path)
        plt.close(fig)
    return fig


def _merge_clipped(clipped: list[tuple[str, int, float, float]]
                   ) -> list[tuple[str, int, float, float]]:
    """Group off-scale entries of the same reach (C1, C2, C3) into one: ``"C1, C2, C3"``."""
    groups: dict[str, list] = {}
    for name, n, low, high in clipped:
        g = groups.setdefault(f"{low:.3g}|{high:.3g}", [[], 0, low, high])
        g[0].append(name)
        g[1] += n
    return [(", ".join(names), n, low, high) for names, n, low, high in groups.values()]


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
