"""Limits of the port-pressure models on the bench, against closed forms.

* The turbulent-orifice limit of the HF edge law (radial clearance c_r at its smallest, 1e-10 m,
  and Re_cr = 0): in steady slewing at full opening the HF bench must follow Merritt's
  critical-centre valve, QL = Cd·w·xS·sqrt((PS − sgn(xS)·PL)/ρ), with the load pressure PL fixed
  by the piston's force balance. The HF law's own departures from the ideal orifice are, at
  xS = 0.5 mm: area c_r²/xS² = 4e-14, laminar entrance Re_cr·μ·w/(2ρ·Q) < 2e-13 (Re_cr floored at
  1e-9), clearance leak through the sealed edges w·c_r³·Δp/(12·μ·xS) ≈ 2e-21 m³/s; the fixed
  point of the implicit step is the exact steady state (dP/dt = 0 and dv/dt = 0 make the
  linearisation exact). So the tolerance is set by what remains of the start transient, bounded by
  requiring the state to be stationary over 40 ms to the same tolerance.
* The cavitation floor at any gauge pressure (``fluid.p_cav``): the static maps clip at it, the
  bench's ports never go below it and hold it while a void exists.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from servovalve.bench.run import simulate
from servovalve.bench.scenario import default_scenario
from servovalve.params import Fluid, HFGeometry, ParameterError
from servovalve.valves import hf
from servovalve.valves.registry import Valve, get_model

SHARP = {"hf": {"c_r": 1e-10}, "fluid": {"re_cr": 0.0}}
REL = 1e-6  # the tolerance of the Merritt comparison [-] (see the module docstring)


def _slew(com, load, model="HF", sharp=True, **over):
    """Bench slewing to ``com`` [m] against a constant load ``load`` [N] (positive opposes
    extension), supply held at 20 MPa; the current saturates, so xS = xs_max while it slews."""
    sections = {k: dict(v) for k, v in SHARP.items()} if sharp else {}
    for k, v in over.items():
        sections.setdefault(k, {}).update(v)
    sc = default_scenario().updated(
        numerics={"t_end": 0.13},
        profiles={"com": {"initial": 0.0, "steps": [[0.001, com]]},
                  "fr": {"initial": load, "steps": []},
                  "psr": {"initial": 20e6, "steps": []}}, **sections)
    return sc, simulate(model, sc)


def _merritt(sc, xs, load):
    """Steady speed [m/s] and P12 [Pa] of a symmetric zero-lap critical-centre valve of ideal
    orifices driving the jack: A·v = Cd·w·|xS|·sqrt((PSR − s·P12)/ρ), s = sgn(xS), with the
    force balance A·P12 = load + s·(FDJ + CJ·|v|) (friction opposes the motion)."""
    g, fl, j = sc.hf, sc.fluid, sc.jack
    psr = 20e6
    k = g.cd * g.w * abs(xs)
    a = j.a1
    s = math.copysign(1.0, xs)
    # s·P12 = PSR − ρ·A²·u²/K² with u = |v|, and A·s·P12 = s·load + FDJ + CJ·u:
    # (ρ·A³/K²)·u² + CJ·u + (s·load + FDJ − A·PSR) = 0
    qa = fl.rho * a**3 / k**2
    qb = j.cj
    qc = s * load + j.fdj - a * psr
    u = (-qb + math.sqrt(qb * qb - 4.0 * qa * qc)) / (2.0 * qa)
    return s * u, s * (psr - fl.rho * a * a * u * u / k**2)


@pytest.mark.parametrize("com, load", [(0.045, 0.0), (0.045, 5000.0), (0.045, -4000.0),
                                       (-0.045, 3000.0), (-0.045, -6000.0)])
def test_hf_bench_in_the_turbulent_limit_is_merritts_critical_centre_valve(com, load):
    sc, r = _slew(com, load)
    assert sc.jack.a1 == sc.jack.a2 and sc.hf.clk == 0.0 and not any(sc.hf.laps)
    i0, i1 = np.searchsorted(r.t, [0.08, 0.12])
    xs = r["XS"][i1]
    assert abs(xs) == pytest.approx(sc.ehsv.xs_max, rel=1e-12)  # saturated current
    assert np.all(r["XS"][i0:i1 + 1] == xs)
    v, p12 = _merritt(sc, xs, load)
    # stationary over 40 ms: the start transient, decaying, is below the tolerance by then
    for sig in ("DXJ", "P12", "P1", "P2"):
        y = r[sig][i0:i1 + 1]
        assert np.ptp(y) <= REL * max(abs(y[-1]), 1e-3 * 20e6 if sig != "DXJ" else 0.0)
    assert r["DXJ"][i1] == pytest.approx(v, rel=REL)
    assert r["P12"][i1] == pytest.approx(p12, rel=REL, abs=REL * 20e6)
    # zero-lap symmetric valve: each open edge takes half the drop, so P1 + P2 = PS + PR
    p1 = 20e6 - 0.5 * (20e6 - p12) if xs > 0 else 0.5 * (20e6 + p12)
    assert r["P1"][i1] == pytest.approx(p1, abs=REL * 20e6)
    assert r["P1"][i1] + r["P2"][i1] == pytest.approx(20e6, abs=REL * 20e6)
    # the flow the bench reports is Merritt's load flow
    q = sc.hf.cd * sc.hf.w * xs * math.sqrt((20e6 - math.copysign(1.0, xs) * p12) / sc.fluid.rho)
    assert r["QJ"][i1] == pytest.approx(q, rel=REL)


@pytest.mark.parametrize("com, load", [(0.045, 5000.0), (-0.045, 3000.0), (0.045, -4000.0)])
def test_sq_bench_slews_at_the_steady_state_of_its_own_orifice_law(com, load):
    # SQ's bench in steady slewing against its static law (the numpy solver of
    # formulations.sq, not the kernel): the speed at which A·P12(QJ = A·v) balances the load
    # and friction. The fixed point of the implicit step is that steady state exactly, so the
    # tolerance is the transient's remainder, as for HF above. Far from null SQ is Merritt's
    # valve up to the closing edges' leak, (xSS/xS)^2 = 5e-4 of the flow, and the rounding of
    # its square root, which lowers each edge's flow by sqrt(Δp0/Δp) = 1.7e-3 at the 7 MPa
    # drops of the most loaded case: 3e-3 together (measured 1.2e-3 to 1.8e-3).
    from scipy.optimize import brentq

    from servovalve.formulations.sq import static_ports

    sc, r = _slew(com, load, model="SQ", sharp=False)
    i0, i1 = np.searchsorted(r.t, [0.08, 0.12])
    xs = r["XS"][i1]
    valve = sc.valve()
    j = sc.jack
    s = math.copysign(1.0, xs)

    def balance(v):
        p1, p2 = static_ports(xs, j.a1 * v, 20e6, valve)
        return j.a1 * float(p1 - p2) - (load + s * (j.fdj + j.cj * abs(v)))

    v_ref = brentq(balance, 0.0, s * 2.0, xtol=1e-14, rtol=1e-13)
    y = r["DXJ"][i0:i1 + 1]
    assert np.ptp(y) <= REL * abs(y[-1])
    assert r["DXJ"][i1] == pytest.approx(v_ref, rel=REL)
    p1, p2 = static_ports(xs, j.a1 * v_ref, 20e6, valve)
    assert r["P1"][i1] == pytest.approx(float(p1), abs=REL * 20e6)
    assert r["P2"][i1] == pytest.approx(float(p2), abs=REL * 20e6)
    v_merritt, _ = _merritt(sc, xs, load)
    assert r["DXJ"][i1] == pytest.approx(v_merritt, rel=3e-3)


def test_the_default_valve_is_measurably_not_the_turbulent_limit():
    # the comparison above can fail: the default clearance and Re_cr slow the loaded slew by
    # about 0.1 %, a thousand times the tolerance
    sc, r = _slew(0.045, 5000.0, hf={"c_r": 2.5e-6}, fluid={"re_cr": 12.0})
    i1 = np.searchsorted(r.t, 0.12)
    v, _p12 = _merritt(sc, r["XS"][i1], 5000.0)
    assert abs(r["DXJ"][i1] / v - 1.0) > 100 * REL


def test_the_turbulent_limit_runs_hf_alone():
    # c_r = 1e-10 m gives simplified gains far beyond their range: HF must not need them, the
    # models that do are refused with the parameter named
    sc = default_scenario().updated(numerics={"t_end": 0.01}, **SHARP)
    assert simulate("HF", sc).status.ok
    with pytest.raises(ParameterError, match=r"hf\.c_r"):
        simulate("SQ", sc)


# ---- the cavitation floor at any gauge pressure ---------------------------------------------


def test_cavitation_floor_is_a_parameter_with_unit_and_bounds():
    assert Fluid().p_cav == Fluid().pvap - 101325.0  # default: vapour pressure at 1 atm
    assert Fluid(p_cav=-101325.0).p_cav == -101325.0  # absolute zero is the lowest floor
    with pytest.raises(ParameterError,
                       match=r"fluid\.p_cav = -200000 Pa is out of range \[-101325, 1e\+06\] Pa"):
        Fluid(p_cav=-2e5)
    with pytest.raises(ParameterError, match=r"fluid\.p_cav .*supply\.pr"):
        default_scenario().updated(fluid={"p_cav": 0.0})  # not below the return pressure
    assert default_scenario().updated(fluid={"p_cav": 0.0}, supply={"pr": 1e5}).fluid.p_cav == 0


@pytest.mark.parametrize("floor", [-101325.0, -3e4])
def test_static_maps_clip_at_the_floor(floor):
    xs = np.linspace(-5e-4, 5e-4, 41)[:, None]
    qj = np.linspace(-3e-4, 3e-4, 41)[None, :]
    fl = Fluid(p_cav=floor)
    p1, p2, flag = hf.static_map(xs, qj, 20e6, 0.0, hf.hf_args(HFGeometry(), fl))
    cav = flag == 1
    assert cav.any() and np.all((p1[cav] == floor) | (p2[cav] == floor))
    assert np.all(p1 >= floor) and np.all(p2 >= floor)
    assert np.all((p1[~cav] > floor) & (p2[~cav] > floor))
    # SQ's static law too
    p12, f = get_model("SQ").steady_p12(xs, qj, 20e6, Valve(fluid=fl))
    assert np.any(f == 1)


@pytest.mark.parametrize("model", ["HF", "SQ"])
@pytest.mark.parametrize("void", [True, False], ids=["void", "clip"])
def test_bench_ports_hold_the_floor_through_the_supply_dip(model, void):
    floor = -101325.0
    sc = default_scenario().updated(fluid={"p_cav": floor}, numerics={
        "t_end": 0.5, "cavitation_void": void})
    r = simulate(model, sc)
    low = np.minimum(r["P1"], r["P2"])
    assert low.min() == floor  # reached, exactly, and never passed
    held = np.count_nonzero(low == floor)
    # the low chamber sits at the floor during the dip (0.35-0.45 s), not before it
    assert held > 100 and np.all(low[r.t < 0.35] > floor)
    base = simulate(model, default_scenario().updated(numerics={
        "t_end": 0.5, "cavitation_void": void}))
    assert np.minimum(base["P1"], base["P2"]).min() == Fluid().p_cav


def test_the_turbulent_limit_runs_hf_alone_from_the_cli(tmp_path):
    # simulate and compare derive the simplified gains only when a chosen model uses them
    from click.testing import CliRunner

    from servovalve.cli import main

    common = ["--set", "hf.c_r=1e-10", "--set", "fluid.re_cr=0", "--set",
              "numerics.t_end=0.002", "--no-plot"]
    runner = CliRunner()
    r = runner.invoke(main, ["simulate", "--model", "HF", *common, "--out",
                             str(tmp_path / "sim")])
    assert r.exit_code == 0, r.output
    assert "HF: status ok" in r.output
    r = runner.invoke(main, ["compare", "--models", "HF", *common, "--out",
                             str(tmp_path / "cmp")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(main, ["simulate", "--model", "HF,SQ", *common, "--out",
                             str(tmp_path / "both")])
    assert r.exit_code != 0 and "hf.c_r" in r.output and "Traceback" not in r.output
