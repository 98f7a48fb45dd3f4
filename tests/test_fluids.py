"""Named fluids over temperature and pressure (servovalve.fluids, the [oil] table): the viscosity
law against the published tables, the density and the effective bulk modulus against their
definitions, the scenario's derived oil, and the paper's scenario bit-identical with no fluid."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from servovalve import default_scenario
from servovalve.bench import simulate
from servovalve.bench.run import pack_values, run_valve
from servovalve.bench.scenario import Scenario
from servovalve.fluids import (
    FLUIDS,
    P_ATM,
    air_fraction,
    density,
    effective_bulk_modulus,
    fluid_data,
    kinematic_viscosity,
    liquid_bulk_modulus,
    properties,
)
from servovalve.params import Oil, ParameterError
from servovalve.valves.hf import null_leakage
from servovalve.valves.registry import get_model

REF = Path(__file__).parent / "data" / "paper_reference_main.npz"
#: the catalogue-class valve of tests/test_sheet_valves.py, its figures stated at 38 °C
CATALOGUE = {"rated_current": "15 mA", "rated_flow": "38 L/min", "rated_dp": "70 bar",
             "null_leakage": "1.0 L/min", "f_90deg": "100 Hz", "f_3db": "120 Hz",
             "hysteresis": 3.0, "threshold": 0.5}
COLD, REF_T, HOT = 233.15, 311.15, 373.15


@pytest.mark.parametrize("f", FLUIDS, ids=lambda f: f.name)
def test_viscosity_law_meets_the_published_table_within_3_percent(f):
    for t, nu in f.viscosity:
        assert kinematic_viscosity(f.code, t) == pytest.approx(nu, rel=0.03), (t, nu)


def test_a_conforming_products_typical_viscosities_meet_the_transcribed_limits():
    """The requirement limits of a specification (a minimum hot, a maximum cold) against the
    published typical values of a product that conforms to it (servovalve.fluids
    .CONFORMING_TYPICAL): each typical value lies on the conforming side of the limit at the
    same temperature (a check of the transcribed limits' plausibility, not of their digits)."""
    from servovalve.fluids import CONFORMING_TYPICAL

    assert CONFORMING_TYPICAL
    for code, (_product, source, table) in CONFORMING_TYPICAL.items():
        f = fluid_data(code)
        assert f.table_kind == "requirement limits" and "https://" in source
        limits = dict(f.viscosity)
        for t, nu in table:
            lim = limits[t]
            if t < 273.15:  # cold: a maximum
                assert nu <= lim, (f.name, t - 273.15, nu, lim)
            else:  # hot: a minimum
                assert nu >= lim, (f.name, t - 273.15, nu, lim)
    assert {f.table_kind for f in FLUIDS} <= {"requirement limits", "typical values"}


@pytest.mark.parametrize("f", FLUIDS, ids=lambda f: f.name)
def test_viscosity_falls_with_temperature_by_orders_of_magnitude(f):
    lo, hi = f.t_range
    ts = np.linspace(lo, hi, 200)
    nu = np.array([kinematic_viscosity(f.code, t) for t in ts])
    assert np.all(np.diff(nu) < 0)
    assert nu[0] / nu[-1] > 100.0  # -54/-40 °C against 100/205 °C: two orders and more


@pytest.mark.parametrize("f", FLUIDS, ids=lambda f: f.name)
def test_density_is_the_integral_of_the_tangent_bulk_modulus(f):
    """β = ρ·dp/dρ at every pressure (Murnaghan), and ρ falls with temperature at α."""
    t = 300.0
    for p in (0.0, 5e6, 20e6, 30e6):
        h = 1e4
        drho = (density(f.code, t, p + h) - density(f.code, t, p - h)) / (2 * h)
        beta = density(f.code, t, p) / drho
        assert beta == pytest.approx(liquid_bulk_modulus(f.code, t, p), rel=1e-6)
    assert density(f.code, f.t_rho, 0.0) == pytest.approx(f.rho_ref, rel=1e-15)
    dt = 1e-3
    slope = (density(f.code, t + dt) - density(f.code, t - dt)) / (2 * dt)
    rho = density(f.code, t)
    # ρ = ρ_ref/(1 + α(T − T_ρ)): −dρ/dT / ρ = α/(1 + α(T − T_ρ))
    assert -slope / rho == pytest.approx(f.alpha / (1 + f.alpha * (t - f.t_rho)), rel=1e-6)


@pytest.mark.parametrize("n", [1.0, 1.4])
@pytest.mark.parametrize("air", [0.001, 0.01, 0.05])
def test_effective_bulk_modulus_is_the_mixtures_compliance(air, n):
    """−V·dp/dV of a volume of liquid (constant β_l) and air (p·V^n constant): the closed form
    leaves the liquid's own compression out of the air's fraction, a relative error of order
    p/β_l."""
    beta_l = 1.5e9

    def volume(p_abs):
        liquid = (1.0 - air) * math.exp(-(p_abs - P_ATM) / beta_l)
        return liquid + air * (P_ATM / p_abs) ** (1.0 / n)

    for p in (1e5, 1e6, 5e6, 20e6):
        pa = p + P_ATM
        h = 1e-6 * pa
        dv = (volume(pa + h) - volume(pa - h)) / (2 * h)
        exact = -volume(pa) / dv
        got = effective_bulk_modulus(beta_l, air, p, n)
        assert got == pytest.approx(exact, rel=2 * p / beta_l + 1e-6), p
    # limits: no air, the liquid's; the air dominates at low pressure, the liquid at high
    assert effective_bulk_modulus(beta_l, 0.0, 1e6, n) == beta_l
    assert effective_bulk_modulus(beta_l, air, 0.0, n) < 0.5 * beta_l
    assert air_fraction(air, 0.0, n) == pytest.approx(air, rel=1e-15)
    assert air_fraction(air, 30e6, n) < air


def test_air_lowers_the_bulk_modulus_most_at_low_pressure():
    b = [properties(1, REF_T, p, air=0.01)["beta"] / properties(1, REF_T, p)["beta"]
         for p in (1e5, 1e6, 1e7)]
    assert b[0] < b[1] < b[2] < 1.0
    assert b[0] < 0.05  # 1 % air at 2 bar absolute: the mixture is mostly as soft as the air


def test_oil_table_takes_names_and_refuses_what_it_cannot_represent():
    assert Oil(fluid="MIL-PRF-5606H").fluid == 1.0
    assert Oil(fluid="skydrol ld-4").fluid == 3.0
    assert Oil(temperature="-40 degC").temperature == pytest.approx(233.15, abs=1e-12)
    with pytest.raises(ParameterError, match=r"oil\.fluid = 'Mobil DTE'.*MIL-PRF-83282"):
        Oil(fluid="Mobil DTE")
    with pytest.raises(ParameterError, match=r"oil\.fluid = 1\.5 -: must be a whole code"):
        Oil(fluid=1.5)
    # MIL-PRF-83282's table starts at -40 °C: -54 °C is beyond its data (and the margin)
    with pytest.raises(ParameterError, match=r"oil\.temperature = 219\.15 K.*MIL-PRF-83282"):
        Oil(fluid=2, temperature=219.15)
    assert fluid_data("Skydrol LD-4").code == 3


def test_a_named_fluid_derives_the_fluid_table_at_the_scenarios_temperature():
    sc = default_scenario().updated(oil={"fluid": "MIL-PRF-5606H", "temperature": "-40 degC"})
    p = sc.supply.pr + 0.5 * sc.supply.psr_nom  # the chambers' null pressure
    want = properties(1, COLD, p)
    assert sc.fluid.rho == want["rho"] and sc.fluid.mu == want["mu"]
    assert sc.fluid.beta == want["beta"]
    assert {sc.provenance[f"fluid.{k}"] for k in ("rho", "mu", "beta")} == {"oil"}
    # the bench packs the derived oil: edge law, capacity
    m = get_model("HF")
    v = pack_values(m, sc, run_valve(m, sc))
    assert v["beta"] == sc.fluid.beta
    assert v["k_lam"] == pytest.approx(12 * sc.fluid.mu / (sc.hf.w * sc.hf.c_r ** 3), rel=1e-14)
    # a round trip through the file structure keeps it; switching the fluid off restores the table
    assert Scenario.from_dict(sc.to_dict()).fluid == sc.fluid
    off = sc.updated(oil={"fluid": 0})
    assert off.fluid == default_scenario().fluid
    assert "fluid.mu" not in off.provenance
    with pytest.raises(ParameterError, match=r"over-determined: fluid\.mu"):
        sc.updated(fluid={"mu": 0.02})


def test_without_the_components_the_paper_scenario_packs_and_runs_as_main_did():
    """Off by default (no named fluid, no coil): the packed parameters are the same with [oil]
    and [coil] untouched or written off, and the paper's runs equal, bit for bit, the arrays
    recorded with main before either existed (0f9af78, ``record_dt`` 1e-2 s): C5q and HF on
    the plain kernel, and C5q with hysteresis and threshold on the general one (where the
    coil's update is a branch, not compiled out). Regenerate the file only for a deliberate
    change of a model."""
    ref = np.load(REF)
    plays = default_scenario().updated(ehsv={"hysteresis": 2.0, "threshold": 0.5})
    for key, name, plain in (("C5q", "C5q", default_scenario()), ("HF", "HF", default_scenario()),
                             ("C5q-plays", "C5q", plays)):
        off = plain.updated(oil={"fluid": 0, "temperature": 300.0},
                            coil={"on": False, "r20": 50.0})
        assert off.fluid == plain.fluid
        m = get_model(name)
        assert pack_values(m, off, run_valve(m, off)) == pack_values(m, plain,
                                                                     run_valve(m, plain))
        r = simulate(name, plain, record_dt=1e-2)
        for sig, arr in r.signals.items():
            assert np.array_equal(arr, ref[f"{key}.{sig}"]), (key, sig)


@pytest.fixture(scope="module")
def catalogue():
    """The catalogue valve on MIL-PRF-5606H, its data sheet read at 38 °C (oil.t_ref)."""
    return default_scenario().updated(
        supply={"psr_nom": 210e5}, oil={"fluid": "MIL-PRF-5606H"}).with_datasheet(CATALOGUE)


def test_a_data_sheet_valve_keeps_its_geometry_and_its_flows_follow_the_viscosity(catalogue):
    """Stated at 38 °C, run at -40 °C: clearance and width fixed; the null leakage falls and the
    pressure gain rises. The laminar clearance flow Q ∝ 1/μ bounds the change (the edge law's
    turbulent part does not change with μ): μ38/μ-40 < Q-40/Q38 < 1, and the analytic pressure
    gain GP ∝ μ·ρ^-1/2 exactly."""
    cold = catalogue.updated(oil={"temperature": COLD})
    hot = catalogue.updated(oil={"temperature": HOT})
    assert cold.hf == catalogue.hf == hot.hf
    mu_ratio = catalogue.fluid.mu / cold.fluid.mu
    assert mu_ratio < 0.03  # MIL-PRF-5606H: 13 mm^2/s at 40 °C, 600 at -40 °C
    q = {k: null_leakage(s.hf, s.fluid, s.supply)
         for k, s in (("ref", catalogue), ("cold", cold), ("hot", hot))}
    assert q["ref"] == pytest.approx(1.0e-3 / 60, rel=1e-6)  # the sheet's 1.0 L/min
    assert mu_ratio < q["cold"] / q["ref"] < 1.0
    assert q["cold"] / q["ref"] < 0.5  # well below: the clearance flow is mostly laminar
    assert 1.0 < q["hot"] / q["ref"] < catalogue.fluid.mu / hot.fluid.mu
    g = {k: s.valve().gains.gp for k, s in (("ref", catalogue), ("cold", cold))}
    want = (cold.fluid.mu / catalogue.fluid.mu) * math.sqrt(catalogue.fluid.rho / cold.fluid.rho)
    assert g["cold"] / g["ref"] == pytest.approx(want, rel=1e-12)


@pytest.mark.slow
def test_the_rig_reads_the_cold_valves_leakage_and_pressure_gain(catalogue):
    """The stand's ISO 10770 leakage and pressure-gain tests on HF at -40 °C and 38 °C: the
    leakage reading equals the edge law's null leakage (the stand's 2 % reading tolerance), falls
    by less than the laminar 1/μ and the pressure gain rises by less than μ."""
    from servovalve.rig.core import run_rig

    cold = catalogue.updated(oil={"temperature": COLD})
    r = {k: run_rig("HF", scenario=s, tests="leakage,pressure_gain")
         for k, s in (("ref", catalogue), ("cold", cold))}
    for k, s in (("ref", catalogue), ("cold", cold)):
        assert r[k]["null_leakage"] == pytest.approx(null_leakage(s.hf, s.fluid, s.supply),
                                                     rel=0.02)
    mu = cold.fluid.mu / catalogue.fluid.mu
    assert 1.0 / mu < r["cold"]["null_leakage"] / r["ref"]["null_leakage"] < 1.0
    assert 1.0 < r["cold"]["pressure_gain"] / r["ref"]["pressure_gain"] < mu


def test_a_temperature_profile_is_followed_by_simulate_and_refused_elsewhere():
    """A profile that holds one temperature is ``oil.temperature``; one that varies is packed
    again every ``oil.dt_update`` with the state carried over (a variation of 1e-9 K gives the
    constant run to 1e-9); every other feature refuses it by name."""
    base = default_scenario().updated(oil={"fluid": "MIL-PRF-5606H", "temperature": 253.15},
                                      numerics={"t_end": 0.2})
    held = base.updated(profiles={"temperature": {"t": [0.0, 1.0], "v": [263.15, 263.15]}})
    assert held.temperature is None and held.oil.temperature == 263.15
    drift = base.updated(profiles={"temperature": {"t": [0.0, 1.0], "v": [253.15, 253.15 + 1e-9]}})
    assert drift.temperature is not None
    a, b = simulate("C5q", base), simulate("C5q", drift)
    for s in ("XJ", "P12", "XS"):
        assert np.allclose(b[s], a[s], rtol=0, atol=1e-9 * np.max(np.abs(a[s])))
    with pytest.raises(ParameterError, match=r"profiles\.temperature varies over the run"):
        drift.valve()
    with pytest.raises(ParameterError, match=r"profiles\.temperature needs a named fluid"):
        default_scenario().updated(profiles={"temperature": 250.0})
    with pytest.raises(ParameterError, match=r"oil\.temperature = 500 K.*MIL-PRF-5606H"):
        base.updated(profiles={"temperature": {"t": [0.0, 1.0], "v": [253.15, 500.0]}})
    back = Scenario.from_dict(drift.to_dict()).temperature
    assert np.array_equal(back.t, drift.temperature.t)
    assert np.array_equal(back.v, drift.temperature.v)
