"""Simplified gains from the HF valve: analytic derivation and least-squares fit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from servovalve.params import Fluid, HFGeometry, ParameterError, SimplifiedGains, Supply
from servovalve.valves import c5q, hf
from servovalve.valves import simplified as s
from servovalve.valves.gains import (
    GainFit,
    analytic_gains,
    default_fit_grid,
    fit_gains,
    fit_gains_to_data,
)

GEOM = HFGeometry()
FLUID = Fluid()
SUPPLY = Supply()
PSR = SUPPLY.psr_nom


def test_analytic_gains_of_default_valve_equal_the_default_gains():
    g = analytic_gains(GEOM, FLUID, SUPPLY)
    d = SimplifiedGains()
    assert g.gp == pytest.approx(1.83e12, rel=2e-3)
    assert g.xss == pytest.approx(1.09e-5, rel=3e-3)
    assert g.gq == pytest.approx(0.561, rel=1e-3)
    assert g.gpq == pytest.approx(3.26e12, rel=2e-3)
    for name in ("gp", "gq", "xss", "clk", "ql", "psr_nom", "pvap"):
        assert getattr(g, name) == pytest.approx(getattr(d, name), rel=1e-6)


@pytest.mark.parametrize("geom", [GEOM, HFGeometry(c_r=6e-6, w=0.012),
                                  HFGeometry(lap_s1=1e-6, lap_1r=1e-6, lap_s2=1e-6, lap_2r=1e-6),
                                  HFGeometry(clk=1e-11),
                                  HFGeometry(clk=1e-11, clk_rated=1e-11),
                                  HFGeometry(clk=1e-11, clk_rated=2e-13)])
def test_null_leakage_gain_is_the_peak_of_the_hf_edges_blocked_leakage(geom):
    """gains.ql: the largest supply-to-return flow of the HF edges with the ports blocked over a
    dense sweep of ±40·c_r about null (every port balanced by the static solver), with the
    cross-port leak the valve is rated at, hf.clk_rated (0: left out, whatever hf.clk is; with
    one the curve may rise to the region's edge: the peak is the value there); the peak is
    flat, so 4001 samples find it to far below 1e-4."""
    g = analytic_gains(geom, FLUID, SUPPLY)
    assert g.ql_clk == geom.clk_rated and g.clk == geom.clk
    args = hf.hf_args(geom.replace(clk=geom.clk_rated), FLUID)
    ps = SUPPLY.pr + SUPPLY.psr_nom
    span = 40 * geom.c_r + max(abs(x) for x in geom.laps)
    q = []
    for x in np.linspace(-span, span, 4001):
        p1, p2, flag = hf.static_solve(float(x), 0.0, ps, SUPPLY.pr, args)
        assert flag != hf.NOT_CONVERGED
        a, _b, c, _d = hf.port_flows(float(x), p1, p2, ps, SUPPLY.pr, args)
        q.append(a + c)
    assert g.ql == pytest.approx(max(q), rel=1e-4)
    # at null itself each blocked edge pair is a divider: with equal laps the edges at
    # Δp = PSR/2 each, the closed form 2·q(PSR/2), which the peak cannot be below
    if len(set(geom.laps)) == 1:
        k = hf._edge_consts.py_func(*args[:6])
        rl, rt = hf._edge_res.py_func(-geom.laps[0], *k)
        q0 = 2 * hf._q.py_func(0.5 * SUPPLY.psr_nom, rl, rt)
        assert g.ql >= q0 * (1 - 1e-12)


def test_analytic_gains_scale_with_sqrt_psr_and_inverse_clearance_squared():
    g = analytic_gains(GEOM, FLUID, SUPPLY)
    g4 = analytic_gains(GEOM, FLUID, Supply(psr_nom=4 * PSR))
    assert g4.gq == pytest.approx(2 * g.gq) and g4.gp == pytest.approx(2 * g.gp)
    # xSS = PSR/GP grows with sqrt(PSR)
    assert g4.xss == pytest.approx(2 * g.xss)
    gc = analytic_gains(GEOM.replace(c_r=2 * GEOM.c_r), FLUID, SUPPLY)
    assert gc.gp == pytest.approx(g.gp / 4) and gc.gq == pytest.approx(g.gq)


def test_analytic_gains_take_leakage_from_geometry_unless_given():
    assert analytic_gains(GEOM.replace(clk=2e-12), FLUID, SUPPLY).clk == 2e-12
    assert analytic_gains(GEOM.replace(clk=2e-12), FLUID, SUPPLY, clk=5e-13).clk == 5e-13
    with pytest.raises(ParameterError, match="clk"):
        analytic_gains(GEOM, FLUID, SUPPLY, clk=-1.0)


def _synthetic(model, xss, gq, clk):
    xs, qj = default_fit_grid()
    xg, qg = np.meshgrid(xs, qj, indexing="ij")
    if model == "C5q":
        p12 = c5q.c5q_steady_p12_ufunc(xg, qg, PSR, PSR / xss, gq, xss, clk, 1e4)
    else:
        p12 = s.pressure_p12_ufunc(s.C5, xg, qg, PSR, PSR / xss, gq, xss, clk, 1e4)
    return xg, qg, p12


@pytest.mark.parametrize("model", ["C5", "C5q"])
def test_fit_recovers_known_gains_from_synthetic_map(model):
    xss, gq = 7.3e-6, 0.48
    xg, qg, p12 = _synthetic(model, xss, gq, 0.0)
    fit = fit_gains_to_data(xg, qg, PSR, p12, model=model)
    assert isinstance(fit, GainFit) and fit.success
    assert fit.gains.xss == pytest.approx(xss, rel=1e-6)
    assert fit.gains.gq == pytest.approx(gq, rel=1e-6)
    assert fit.rms < 1e-8
    assert fit.n_points == xg.size


def test_fit_recovers_known_leakage_from_synthetic_map():
    xss, gq, clk = 1.4e-5, 0.6, 3e-12
    xg, qg, p12 = _synthetic("C5", xss, gq, clk)
    fit = fit_gains_to_data(xg, qg, PSR, p12, model="C5", fit_clk=True)
    assert fit.success
    assert fit.gains.xss == pytest.approx(xss, rel=1e-5)
    assert fit.gains.gq == pytest.approx(gq, rel=1e-5)
    assert fit.gains.clk == pytest.approx(clk, rel=1e-4, abs=0)


def test_fit_to_hf_map_succeeds_with_gq_near_analytic():
    fit = fit_gains(GEOM, FLUID, SUPPLY)
    ana = analytic_gains(GEOM, FLUID, SUPPLY)
    assert fit.success, fit.message
    assert fit.gains.gq == pytest.approx(ana.gq, rel=0.2)
    # the HF S-curve saturates earlier than C5 with the analytic xSS: the fit takes a
    # smaller xSS; the residual is the orifice square root that C5's linear flow law cannot follow
    assert fit.gains.xss < ana.xss
    assert 0.0 < fit.rms < 0.3
    # C5 fitted to HF beats C5 with the analytic gains on the same points
    xs, qj = default_fit_grid()
    xg, qg = np.meshgrid(xs, qj, indexing="ij")
    p1, p2, flag = hf.static_map(xg, qg, PSR, 0.0, hf.hf_args(GEOM, FLUID))
    p12 = p1 - p2
    keep = (flag == 0) & (np.abs(p12) <= 1.5 * PSR)
    assert fit.n_points == keep.sum() < xg.size
    ana_res = (s.pressure_p12_ufunc(s.C5, xg, qg, PSR, *ana.kernel_args()) - p12)[keep] / PSR
    assert fit.rms < math.sqrt(np.mean(ana_res**2))


def test_fit_of_leakage_to_hf_map_succeeds():
    fit = fit_gains(GEOM.replace(clk=1e-12), FLUID, SUPPLY, model="C5", fit_clk=True)
    assert fit.success, fit.message
    assert math.isfinite(fit.rms) and fit.gains.clk >= 0.0


def test_fit_works_for_every_simplified_model():
    for model in ("linear", "A", "C1", "C2", "C3", "C5", "C5q"):
        fit = fit_gains(GEOM, FLUID, SUPPLY, model=model)
        assert math.isfinite(fit.rms), model
        assert model in fit.message


@pytest.mark.parametrize("kwargs, match", [
    ({"model": "C9"}, "unknown valve model"),
    ({"model": "HF"}, "HF reference"),
    ({"xs": [0.0, math.nan, 1e-4]}, "xs grid contains non-finite"),
    ({"qj": [0.0, math.inf]}, "qj grid contains non-finite"),
    ({"xs": []}, "xs grid is empty"),
    ({"xs": ["a", "b"]}, "xs grid must be numbers"),
    ({"xs": [1e-4], "qj": [0.0]}, "usable fit points"),
    ({"start": 1.0}, "start must be SimplifiedGains"),
])
def test_bad_fit_input_raises_parameter_error(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        fit_gains(GEOM, FLUID, SUPPLY, **kwargs)


def test_bad_components_raise_parameter_error():
    with pytest.raises(ParameterError, match="geometry must be a HFGeometry"):
        analytic_gains(FLUID, FLUID, SUPPLY)
    with pytest.raises(ParameterError, match="supply must be a Supply"):
        fit_gains(GEOM, FLUID, 20e6)


def test_bad_fit_data_raise_parameter_error():
    xg, qg, p12 = _synthetic("C5", 1e-5, 0.5, 0.0)
    with pytest.raises(ParameterError, match="broadcast"):
        fit_gains_to_data(xg, qg[:3], PSR, p12)
    with pytest.raises(ParameterError, match="psr must be > 0"):
        fit_gains_to_data(xg, qg, 0.0, p12)
    with pytest.raises(ParameterError, match="xs contains non-finite"):
        fit_gains_to_data(np.where(xg > 0, np.nan, xg), qg, PSR, p12)


@pytest.mark.parametrize("c_r", [1e-10, 1e-9, 3e-8])
def test_gains_of_a_valve_beyond_the_simplified_range_name_the_users_parameter(c_r):
    # GP = 32 mu Cd sqrt(PSR/rho)/(pi c_r^2) > 1e16 Pa/m below c_r ~ 3.38e-8 m: a named error
    # with the remedy, from the analytic derivation, the fit and derive_gains alike
    from servovalve.valves.gains import derive_gains

    geom = GEOM.replace(c_r=c_r)
    gp = 32 * FLUID.mu * GEOM.cd * math.sqrt(PSR / FLUID.rho) / (math.pi * c_r**2)
    c_min = math.sqrt(gp * c_r**2 / 1e16)
    for call in (lambda: analytic_gains(geom, FLUID, SUPPLY),
                 lambda: fit_gains(geom, FLUID, SUPPLY),
                 lambda: derive_gains(geom, FLUID, SUPPLY, method="fit")):
        with pytest.raises(ParameterError, match=r"hf\.c_r = .* use model HF") as e:
            call()
        assert f"{gp:.3g}" in str(e.value) and f"{c_min:.3g}" in str(e.value)
    # the HF valve itself is fine
    assert math.isfinite(hf.null_pressure_gain(geom, FLUID, SUPPLY))


def test_gq_beyond_range_names_the_port_width():
    with pytest.raises(ParameterError, match=r"hf\.w = 1 m .*GQ.*lower hf\.w"):
        analytic_gains(GEOM.replace(w=1.0), Fluid(rho=101.0), Supply(psr_nom=1e9))


def test_needs_gains_is_false_only_for_hf():
    from servovalve.valves import model_names
    from servovalve.valves.gains import needs_gains

    assert [m for m in model_names() if not needs_gains(m)] == ["HF"]


def test_too_few_usable_points_names_the_valve():
    with pytest.raises(ParameterError, match=r"usable fit points.*hf\.c_r = .*supply\.psr_nom"):
        fit_gains(GEOM, FLUID, SUPPLY, xs=[1e-4], qj=[3e-4])
