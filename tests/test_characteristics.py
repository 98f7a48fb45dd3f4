"""Characteristic maps (paper §4.1): shapes, long-format tables and the paper's statements."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from servovalve.characteristics import (  # noqa: E402
    CSV_COLUMNS,
    DEFAULT_QJ,
    DEFAULT_XS,
    flow_map,
    make_valve,
    maps_to_frame,
    pressure_map,
    pressure_maps,
)
from servovalve.params import ParameterError, SimplifiedGains  # noqa: E402
from servovalve.plotting import plot_characteristic_grid  # noqa: E402
from servovalve.valves import Valve, model_names  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
XS = np.linspace(-3e-4, 3e-4, 61)
QJ = np.array([-1e-4, 0.0, 1e-4])


@pytest.fixture(scope="module")
def all_maps():
    return pressure_maps(model_names(), XS, QJ, psr=20e6, valve=make_valve())


def test_defaults_follow_the_paper_section_4_1():
    m = pressure_map("C5")
    assert m.shape == (5, 601)
    np.testing.assert_array_equal(m.xs_m[0], DEFAULT_XS)
    np.testing.assert_array_equal(m.curve_values, DEFAULT_QJ)
    assert m.psr_pa == 20e6 and m.clk == 0.0
    assert DEFAULT_XS[0] == -3e-4 and DEFAULT_XS[-1] == 3e-4


def test_pressure_map_has_one_curve_per_flow(all_maps):
    for m in all_maps:
        assert m.kind == "p12-xs"
        assert m.shape == (QJ.size, XS.size)
        for a in (m.xs_m, m.qj_m3s, m.p12_pa, m.flag):
            assert a.shape == m.shape
        np.testing.assert_array_equal(m.qj_m3s[:, 0], QJ)
        np.testing.assert_array_equal(m.xs_m[1], XS)
        assert np.all(np.isfinite(m.p12_pa))
    assert [m.model for m in all_maps] == model_names()


def test_map_equals_the_models_steady_state_pointwise(all_maps):
    valve = make_valve()
    from servovalve.valves import get_model

    for m in all_maps:
        i, j = 2, 45
        p, _ = get_model(m.model).steady_p12(XS[j], QJ[i], 20e6, valve)
        assert m.p12_pa[i, j] == pytest.approx(float(p), rel=1e-12, abs=1e-6)


def test_long_frame_has_exactly_the_four_columns(all_maps):
    frame = maps_to_frame(all_maps)
    assert list(frame.columns) == list(CSV_COLUMNS) == ["model", "xs_m", "qj_m3s", "p12_pa"]
    assert len(frame) == len(all_maps) * QJ.size * XS.size
    assert list(frame["model"].unique()) == model_names()


def test_csv_round_trips_at_full_precision(tmp_path, all_maps):
    m = all_maps[model_names().index("C5")]
    path = m.to_csv(tmp_path / "c5.csv")
    back = pd.read_csv(path)
    assert list(back.columns) == list(CSV_COLUMNS)
    np.testing.assert_array_equal(back["p12_pa"].to_numpy(), m.p12_pa.ravel())
    np.testing.assert_array_equal(back["xs_m"].to_numpy(), m.xs_m.ravel())
    assert set(back["model"]) == {"C5"}
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind


def test_c5q_steady_map_is_identical_to_c5(all_maps):
    """Paper §4.1: 'the P12-XS characteristic of the new Model C5q is identical to Model C5'."""
    by = {m.model: m for m in all_maps}
    np.testing.assert_allclose(by["C5q"].p12_pa, by["C5"].p12_pa, rtol=1e-10, atol=1e-3)


def test_model_a_is_linear_and_c2_saturates_without_water_hammer(all_maps):
    by = {m.model: m for m in all_maps}
    zero = int(np.flatnonzero(QJ == 0)[0])
    a = by["A"].p12_pa[zero]
    assert np.abs(a).max() > 10 * 20e6  # unbounded
    np.testing.assert_allclose(np.diff(a, 2), 0.0, atol=1e-6 * np.abs(a).max())
    assert np.abs(by["C2"].p12_pa).max() == pytest.approx(20e6, rel=1e-15)


def test_c5_and_hf_show_water_hammer_when_flow_opposes_opening(all_maps):
    by = {m.model: m for m in all_maps}
    i = int(np.flatnonzero(QJ < 0)[0])  # QJ < 0 opposes xS > 0
    opening = (XS > 2e-5) & (XS < 1e-4)
    for name in ("C5", "C5q", "HF"):
        assert np.all(by[name].p12_pa[i, opening] > 20e6), name


def test_hf_zero_flow_curve_saturates_at_psr(all_maps):
    hf = {m.model: m for m in all_maps}["HF"]
    zero = int(np.flatnonzero(QJ == 0)[0])
    p = hf.p12_pa[zero]
    assert p[-1] == pytest.approx(20e6, rel=1e-3) and p[0] == pytest.approx(-20e6, rel=1e-3)
    assert not hf.flag[zero].any()


def test_leakage_reaches_both_the_gains_and_the_hf_geometry():
    valve = make_valve(clk=1e-12)
    assert valve.gains.clk == 1e-12 and valve.geometry.clk == 1e-12
    m0 = pressure_map("C5", XS, [0.0], valve=make_valve())
    m1 = pressure_map("C5", XS, [0.0], valve=valve)
    assert np.abs(m1.p12_pa).max() < np.abs(m0.p12_pa).max()  # leakage lowers saturation
    with pytest.raises(ParameterError, match=r"hf\.clk"):
        make_valve(clk=-1.0)


def test_map_at_low_supply_pressure_scales_with_psr():
    m = pressure_map("C2", XS, [0.0], psr=2e6)
    assert np.abs(m.p12_pa).max() == pytest.approx(2e6, rel=1e-15)
    assert m.psr_pa == 2e6


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"xs": [0.0, np.nan]}, "xs"),
    ({"xs": []}, "xs"),
    ({"qj_values": [np.inf]}, "qj"),
    ({"psr": 0.0}, "psr"),
    ({"psr": -1.0}, "psr"),
    ({"psr": np.nan}, "psr"),
])
def test_pressure_map_rejects_bad_inputs(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        pressure_map("C5", **kwargs)


def test_unknown_model_is_a_parameter_error():
    with pytest.raises(ParameterError, match="unknown valve model"):
        pressure_map("C4")


def test_flow_map_sweeps_flow_for_pressure_models():
    xs = [-1e-4, 0.0, 5e-5, 1e-4]
    m = flow_map("C5", xs, qj=np.linspace(-1e-4, 1e-4, 21))
    assert m.kind == "qj-p12" and m.shape == (4, 21)
    np.testing.assert_array_equal(m.curve_values, xs)
    # the flow counter-reaction: P12 falls as the delivered flow rises
    assert np.all(np.diff(m.p12_pa, axis=1) < 0)
    default = flow_map("HF", xs)
    assert default.shape == (4, 301)
    assert list(default.to_frame().columns) == list(CSV_COLUMNS)


def test_flow_map_of_c5q_from_pressure_inverts_its_pressure_map():
    gains = SimplifiedGains(clk=2e-13)
    valve = Valve(gains=gains)
    xs = np.array([-2e-4, 5e-6, 1e-4])
    p12 = np.linspace(-30e6, 30e6, 13)
    fm = flow_map("C5q", xs, p12=p12, valve=valve)
    assert fm.shape == (3, 13)
    from servovalve.valves import get_model

    p_back, _ = get_model("C5q").steady_p12(fm.xs_m, fm.qj_m3s, 20e6, valve)
    np.testing.assert_allclose(p_back, fm.p12_pa, rtol=1e-10, atol=1e-3)


def test_flow_map_pressure_sweep_is_only_for_flow_models():
    with pytest.raises(ParameterError, match="sweep qj"):
        flow_map("C5", [1e-4], p12=[0.0])
    with pytest.raises(ParameterError, match="not both"):
        flow_map("C5q", [1e-4], qj=[0.0], p12=[0.0])


def test_plot_returns_axes_in_paper_units():
    m = pressure_map("C5", XS, QJ)
    ax = m.plot()
    assert "µm" in ax.get_xlabel() and "MPa" in ax.get_ylabel()
    assert ax.get_title() == "C5"
    assert ax.get_ylim() == pytest.approx((-40.0, 40.0))
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "±PSR" in labels and "+6 (+1.0e-04)" in labels
    plt.close(ax.figure)
    ax2 = flow_map("C5", [1e-4]).plot()
    assert "L/min" in ax2.get_ylabel()
    plt.close(ax2.figure)


def test_grid_figure_has_a_panel_per_model(tmp_path, all_maps):
    path = tmp_path / "grid.png"
    fig = plot_characteristic_grid(all_maps, path=path)
    assert path.read_bytes()[:8] == PNG_MAGIC
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in visible] == model_names()
    assert "PSR = 20 MPa" in fig._suptitle.get_text()
    assert "CLk = 0" in fig._suptitle.get_text()
    assert len(fig.legends) == 1


def test_grid_hides_unused_panels():
    fig = plot_characteristic_grid(pressure_maps(["A", "C2", "C5"], XS, QJ), ncols=2)
    assert sum(ax.get_visible() for ax in fig.axes) == 3
    assert len(fig.axes) == 4
    plt.close(fig)


def test_flags_are_counted_separately():
    from servovalve.params import HFGeometry

    valve = make_valve(clk=1e-12, geometry=HFGeometry(c_r=1e-6))
    m = pressure_map("HF", np.linspace(-5e-4, 5e-4, 41), [-2.5e-4, 0.0, 2.5e-4], valve=valve)
    assert m.n_cavitated == int(np.sum(m.flag == 1)) > 0
    assert m.n_not_converged == int(np.sum(m.flag == 2))
    assert m.n_flagged == m.n_cavitated + m.n_not_converged
    assert f"{m.n_cavitated} at the cavitation floor" in m.flag_summary()
