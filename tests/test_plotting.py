"""Figures that hide nothing: one colour per model, hidden curves named, robust axis limits
with off-scale samples marked, not-converged characteristic points drawn apart."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.colors as mcolors  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from servovalve import plotting as P  # noqa: E402
from servovalve.bench.result import Result  # noqa: E402
from servovalve.characteristics import CharacteristicMap  # noqa: E402
from servovalve.valves import model_names  # noqa: E402

T = np.linspace(0.0, 0.3, 6001)


def result(name, **signals):
    base = {"t": T, "Com": 0.01 * (T > 0.01), "FR": 4000.0 * (T > 0.2),
            "PSR": np.full_like(T, 2e7), "XS": 1e-4 * np.sin(40 * T),
            "XJ": 0.01 * (1 - np.exp(-T / 0.02)),
            "DXJ": 0.5 * np.exp(-T / 0.02), "P12": 4e6 * (T > 0.2) + 1e5 * np.sin(300 * T)}
    base.update(signals)
    return Result(name, "synthetic", base, 1e-5, 30000, 1e-3)


def lines_by_label(fig):
    return {ln.get_label(): ln for ax in fig.axes for ln in ax.get_lines()
            if not ln.get_label().startswith("_")}


def legend_labels(fig):
    out = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    out += [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]
    return out


def test_every_registry_model_has_its_own_colour():
    colours = [mcolors.to_hex(P.model_color(n)) for n in model_names()]
    assert len(set(colours)) == len(colours)
    assert P.model_color("HF") == "black"
    assert P.model_color("Cx") == P.model_color("Cx")  # an unknown model keeps one colour too


def test_a_model_has_the_same_colour_in_the_overlay_the_transient_and_its_own_figure():
    res = {n: result(n, XJ=result(n).XJ * (1 + 0.1 * k))
           for k, n in enumerate(("C2", "C5", "C5q", "HF"))}
    figs = [P.plot_overlay(res), P.plot_p12_transient([res["C5q"], res["HF"]]),
            P.plot_bench(res["C5q"])]
    for fig in figs[:2]:
        got = {lab.split(" ")[0]: ln.get_color() for lab, ln in lines_by_label(fig).items()
               if lab.split(" ")[0] in res}
        for name, col in got.items():
            assert mcolors.to_hex(col) == mcolors.to_hex(P.model_color(name)), name
    xj = lines_by_label(figs[2])["XJ"]
    assert mcolors.to_hex(xj.get_color()) == mcolors.to_hex(P.model_color("C5q"))
    plt.close("all")


def test_a_curve_under_an_identical_one_is_named_hidden_and_a_distinct_one_is_not():
    same = result("C1")
    res = {"C1": same, "C2": result("C2"), "C3": result("C3"),
           "HF": result("HF", XJ=same.XJ * 1.2, P12=same.P12 * 0.5)}
    fig = P.plot_overlay(res)
    labels = legend_labels(fig)
    assert "C1 (= C3, hidden)" in labels and "C2 (= C3, hidden)" in labels
    assert "C3" in labels and "HF (ref)" in labels
    plt.close(fig)
    # off by ten times the tolerance somewhere: visible, so not marked
    p12 = same.P12.copy()
    p12[3000:3100] += 10 * P.HIDDEN_TOL * np.ptp(p12)
    fig = P.plot_p12_transient([result("C5", P12=p12), result("C2")], window=(0.0, 0.3))
    assert "C5" in legend_labels(fig) and not any("hidden" in x for x in legend_labels(fig))
    plt.close(fig)
    fig = P.plot_p12_transient([result("C5"), result("C2")], window=(0.0, 0.3))
    assert "C5 (= C2, hidden)" in legend_labels(fig)
    plt.close(fig)


@settings(max_examples=40, deadline=None)
@given(level=st.floats(-1e7, 1e7), amp=st.floats(1e3, 1e6), spike=st.floats(5, 1e3),
       where=st.integers(1, 5999))
def test_a_single_sample_spike_does_not_set_the_scale_but_is_marked(level, amp, spike, where):
    y = level + amp * np.sin(np.linspace(0, 20, 6001))
    lo, hi = P.robust_limits([y])
    assert lo <= y.min() and hi >= y.max()  # a clean signal is shown whole
    assert hi - lo <= 1.2 * np.ptp(y)  # ... and not shrunk by far
    z = y.copy()
    z[where] += spike * amp
    assert P.robust_limits([z]) == pytest.approx((lo, hi), rel=0, abs=1e-3 * amp)
    fig, ax = plt.subplots()
    n, low, high = P.mark_clipped(ax, np.arange(z.size), z, (lo, hi), "k")
    assert n == 1 and high == z[where] and np.isnan(low)
    plt.close(fig)


def test_the_spike_of_an_incompressible_model_is_clipped_in_its_figure():
    p12 = 4e6 * (T > 0.2)
    p12[int(0.1 / 0.3 * 6000)] = 1.9e7  # one sample at a PSR step
    fig = P.plot_bench(result("C5", P12=p12))
    ax = next(a for a in fig.axes if a.get_ylabel() == "P12 [MPa]")
    lo, hi = ax.get_ylim()
    assert hi < 6 and lo > -1
    assert ax.get_title(loc="right") == "off-scale: to +19 MPa"
    assert "off-scale samples" in fig._suptitle.get_text()
    plt.close(fig)


def _family(name, p12, flag):
    xs = np.tile(np.linspace(-3e-4, 3e-4, p12.shape[1]), (p12.shape[0], 1))
    qj = np.tile(np.array([-1e-4, 0.0, 1e-4])[:, None], (1, p12.shape[1]))
    return CharacteristicMap(name, "p12-xs", xs, qj, p12, flag, 2e7, 0.0, 1e-5)


def test_not_converged_points_are_red_crosses_apart_from_the_cavitation_floor():
    p12 = np.tile(np.linspace(-2e7, 2e7, 41), (3, 1))
    flag = np.zeros(p12.shape, dtype=np.int8)
    flag[0, 5:10] = 1
    flag[2, 30:33] = 2
    fig = P.plot_characteristic_grid([_family("HF", p12, flag)])
    ax = fig.axes[0]
    crosses = [ln for ln in ax.get_lines() if ln.get_marker() == "x" and len(ln.get_xdata())]
    assert len(crosses) == 1 and len(crosses[0].get_xdata()) == 3
    assert mcolors.to_hex(crosses[0].get_color()) == mcolors.to_hex("red")
    dotted = [ln for ln in ax.get_lines() if ln.get_linestyle() == ":" and len(ln.get_xdata())]
    assert len(dotted) == 1
    labels = legend_labels(fig)
    assert P.CAVITATION_LABEL in labels and P.NOT_CONVERGED_LABEL in labels
    assert labels[-2:] == [P.CAVITATION_LABEL, P.NOT_CONVERGED_LABEL]
    # the not-converged values are not part of the curve
    solid = next(ln for ln in ax.get_lines() if ln.get_label().startswith("+6"))
    assert np.all(np.isnan(np.asarray(solid.get_ydata(), dtype=float)[30:33]))
    plt.close(fig)


def test_identical_families_are_named_on_their_panels():
    p12 = np.tile(np.linspace(-2e7, 2e7, 41), (3, 1))
    flag = np.zeros(p12.shape, dtype=np.int8)
    maps = [_family("C1", p12, flag), _family("C2", p12, flag),
            _family("C5", p12 * 0.5, flag)]
    fig = P.plot_characteristic_grid(maps, ncols=3)
    titles = {ax.get_title(): ax.get_title(loc="right") for ax in fig.axes if ax.get_visible()}
    assert titles == {"C1": "same curves as C2", "C2": "same curves as C1", "C5": ""}
    plt.close(fig)
