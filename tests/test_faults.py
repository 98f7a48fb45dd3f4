"""Fault modes: each changes exactly its documented parameters, maps to the simplified models as
documented (or is rejected naming model and fault), and shifts the physics the right way."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import window
from scipy.signal import find_peaks

from servovalve.bench import default_scenario, simulate
from servovalve.faults import FAULTS, apply_faults, fault_names, get_fault
from servovalve.params import ParameterError
from servovalve.valves import model_names
from servovalve.valves.registry import MODELS


def _flat(sc):
    d = sc.to_dict()
    out = {}
    for sec, vals in d.items():
        if sec == "profiles":
            out.update({f"profiles.{k}": str(v) for k, v in vals.items()})
        elif isinstance(vals, dict):
            out.update({f"{sec}.{k}": v for k, v in vals.items()})
    return out


@pytest.mark.parametrize("name", fault_names())
def test_each_fault_changes_exactly_its_documented_parameters(name):
    f = get_fault(name)
    base = default_scenario()
    assert apply_faults(base, {name: f.healthy}) == base
    faulty = apply_faults(base, {name: f.severe}, model="HF")
    a, b = _flat(base), _flat(faulty)
    changed = {k for k in a if a[k] != b[k]}
    documented = {c for c in f.changes if not c.startswith("gains.")}
    assert changed == documented
    assert f.value_at(f.severity_of(0.3 * f.severe)) == pytest.approx(0.3 * f.severe)


def test_fault_values_out_of_range_name_the_fault():
    with pytest.raises(ParameterError, match=r"fault\.leakage = -1e-12 .* out of range"):
        apply_faults(default_scenario(), {"leakage": -1e-12})
    with pytest.raises(ParameterError, match="unknown fault mode 'wear'"):
        apply_faults(default_scenario(), {"wear": 1.0})


def test_leakage_reaches_simplified_gains_directly():
    sc = apply_faults(default_scenario(), {"leakage": 2e-12})
    assert sc.hf.clk == 2e-12 and sc.valve().gains.clk == 2e-12


def test_clearance_lowers_analytic_pressure_gain_as_inverse_square():
    base = default_scenario()
    sc = apply_faults(base, {"clearance": 2.5e-6})  # 2.5 -> 5 µm
    ratio = base.valve().gains.gp / sc.valve().gains.gp
    assert ratio == pytest.approx(4.0, rel=1e-12)
    assert sc.valve().gains.gq == base.valve().gains.gq


def test_land_wear_needs_fitted_gains_for_simplified_models():
    base = default_scenario()
    for m in ("C5q", "C5", "linear"):
        with pytest.raises(ParameterError, match=rf"fault\.land_wear.*model {m}.*gains = \"fit\""):
            apply_faults(base, {"land_wear": 2e-6}, model=m)
    worn = apply_faults(base, {"land_wear": 2e-6}, model="HF")
    assert worn.hf.laps == (-2e-6,) * 4
    fitted = apply_faults(base, {"land_wear": 2e-6}, model="C5q", gains="fit")
    g0, g1 = base.valve("fit").gains, fitted.valve("fit").gains
    assert g1.gp < g0.gp  # an under-lapped valve has a lower fitted null pressure gain


def test_land_wear_reaches_sq_with_analytic_gains_through_its_null_band():
    """SQ's null band is derived from the HF geometry's laps (formulation reads_laps): land wear
    applies to it with analytic gains, and only to the models whose formulation reads laps."""
    base = default_scenario()
    readers = [m.name for m in MODELS.values()
               if m.strategy.needs_gains and m.strategy.reads_laps]
    assert readers == ["SQ"]
    worn = apply_faults(base, {"land_wear": 2e-6}, model="SQ")
    assert worn.hf.laps == (-2e-6,) * 4
    assert get_fault("land_wear").supports("SQ", "analytic") is None
    assert worn.valve().gains.ql > base.valve().gains.ql


@pytest.mark.parametrize("model", [m.name for m in MODELS.values() if not m.has_capacity])
def test_bulk_modulus_drop_is_rejected_by_incompressible_models(model):
    # the reason names the model and every model that has a bulk modulus
    comp = ", ".join(m.name for m in MODELS.values() if m.has_capacity)
    assert comp == "C5q, SQ, HF"
    with pytest.raises(ParameterError, match=rf"air_entrainment.*model {model}.*use one of "
                                             rf"{comp}"):
        apply_faults(default_scenario(), {"air_entrainment": 0.5}, model=model)


def test_gain_derived_faults_refuse_gain_overrides():
    sc = default_scenario().updated(gains={"gp": 2e12})
    with pytest.raises(ParameterError, match=r"overrides gains\.gp"):
        apply_faults(sc, {"clearance": 1e-6}, model="C5q")
    apply_faults(sc, {"clearance": 1e-6}, model="HF")  # HF uses the geometry itself


def test_faults_compose_and_stay_valid():
    sc = apply_faults(default_scenario(), {"friction": 3.0, "demagnetisation": 0.2,
                                           "null_bias": 1e-5, "supply_degradation": 0.25})
    assert (sc.jack.fsj, sc.jack.fdj) == (900.0, 600.0)
    assert sc.ehsv.tm_gain == pytest.approx(0.8) and sc.ehsv.xs_bias == 1e-5
    psr = default_scenario().psr
    assert np.allclose(sc.psr.v, 0.75 * psr.v) and np.array_equal(sc.psr.t, psr.t)


def _ring_frequency(res, t0=0.2, t1=0.235):
    w = window(res, t0 + 1e-4, t1)
    pk, _ = find_peaks(res.P12[w], prominence=50e3)
    return 1.0 / np.mean(np.diff(res.t[w][pk]))


@pytest.mark.parametrize("model", ["C5q", "HF"])
def test_air_entrainment_slows_the_load_step_ringing(model):
    """The hydraulic spring stiffness scales with beta, so the P12 ringing after the load step
    slows monotonically with the bulk-modulus drop. (The ringing is the jack mass on the oil
    spring coupled to the valve's flow-pressure lag, so its frequency falls less steeply than
    the bare sqrt(beta) of the undamped spring-mass: about 0.6-0.7 of it at a 75 % drop.)"""
    sc = default_scenario().updated(numerics={"t_end": 0.24})
    f = [_ring_frequency(simulate(model, apply_faults(sc, {"air_entrainment": a}, model=model)))
         for a in (0.0, 0.25, 0.5, 0.75)]
    assert f[0] > f[1] > f[2] > f[3]
    assert math.sqrt(0.25) - 0.02 < f[3] / f[0] < 0.75


@pytest.mark.parametrize(("fluid", "celsius", "air", "n_air"),
                         [("MIL-PRF-5606H", 0.0, 0.0, 1.0), ("Skydrol LD-4", 80.0, 0.01, 1.4),
                          ("MIL-PRF-83282", 38.0, 0.002, 1.2)])
@pytest.mark.parametrize("v", [0.0, 0.1, 0.3, 0.5])
def test_air_entrainment_on_a_named_fluid_is_entrained_air(fluid, celsius, air, n_air, v):
    """A named fluid derives fluid.beta: the fault writes the undissolved air instead, and the
    fluid's own law (servovalve.fluids.properties at the chambers' null pressure) then gives
    the drop asked for, to rounding; the fluid's density and viscosity stay as they were."""
    sc = default_scenario().updated(oil={"fluid": fluid, "temperature": 273.15 + celsius,
                                         "air": air, "n_air": n_air})
    faulty = apply_faults(sc, {"air_entrainment": v}, model="C5q")
    assert faulty.oil.air >= air
    assert faulty.fluid.beta == pytest.approx((1.0 - v) * sc.fluid.beta, rel=1e-12)
    assert (faulty.fluid.rho, faulty.fluid.mu) == (sc.fluid.rho, sc.fluid.mu)
    if v == 0.0:
        assert faulty == sc


def test_air_entrainment_on_a_named_fluid_beyond_the_air_range_is_refused():
    sc = default_scenario().updated(oil={"fluid": "MIL-PRF-5606H"})
    with pytest.raises(ParameterError, match=r"oil\.air"):
        apply_faults(sc, {"air_entrainment": 0.99}, model="C5q")


def test_leakage_growth_increases_backdrive_during_supply_dip():
    sc = default_scenario().updated(numerics={"t_end": 0.5})
    drops = []
    for v in (0.0, 1e-12, 2e-12):
        r = simulate("C5q", apply_faults(sc, {"leakage": v}, model="C5q"))
        i = np.searchsorted(r.t, 0.35)
        drops.append(r.XJ[i] - r.XJ[window(r, 0.35, 0.5)].min())
    assert drops[0] < drops[1] < drops[2]


def test_null_bias_needs_a_standing_current_that_cancels_it():
    """In steady state the spool must sit at its null: k_TM i/imax + bias/xs_max = 0."""
    sc = default_scenario().updated(numerics={"t_end": 0.6}, jack={"fsj": 0.0, "fdj": 0.0},
                                    profiles={"fr": 0.0, "psr": 20e6,
                                              "com": {"initial": 0.0, "steps": [[0.01, 0.02]]}})
    bias = 1e-5
    r = simulate("C5q", apply_faults(sc, {"null_bias": bias}))
    e = sc.ehsv
    assert r.I[-1] == pytest.approx(-bias / e.xs_max * e.imax, rel=2e-2)


def test_fault_table_is_complete():
    for f in FAULTS.values():
        assert f.description and f.changes and f.unit
        lo, hi = f.bounds
        assert lo <= f.healthy <= hi and lo <= f.severe <= hi and f.severe != f.healthy
    assert set(model_names()) >= {"C5q", "HF"}
