"""EHAModel: stepping sample by sample reproduces the profile-driven bench exactly."""

from __future__ import annotations

import numpy as np
import pytest

from servovalve.bench import SimulationError, default_scenario, simulate
from servovalve.bench.profiles import profile_value
from servovalve.model import EHAModel
from servovalve.params import ParameterError


@pytest.mark.parametrize("model", ["C5", "C5q", "HF"])
def test_stepping_reproduces_simulate_bit_for_bit(model):
    sc = default_scenario().updated(numerics={"t_end": 0.03, "record_dt": 1e-5})
    ref = simulate(model, sc)
    m = EHAModel(model, sc)
    x = m.initialize({"com": sc.com(0.0), "fr": sc.fr(0.0), "psr": sc.psr(0.0)})
    idx = [0, 0, 0]
    profs = [p.arrays() for p in (sc.com, sc.fr, sc.psr)]
    xj, p12 = [x["xj"]], [x["p12"]]
    for n in range(sc.n_steps):
        t = (n + 1) * sc.numerics.dt
        u = {}
        for k, (name, (tp, vp, sp)) in enumerate(zip(("com", "fr", "psr"), profs, strict=True)):
            u[name], idx[k] = profile_value(t, tp, vp, sp, idx[k])
        x = m.next_state(x, u)
        xj.append(x["xj"])
        p12.append(m.output(x)["p12"])
    assert np.array_equal(np.array(xj), ref.XJ)
    assert np.array_equal(np.array(p12), ref.P12)
    assert ref.XJ[-1] > 5e-3  # it did move


def test_next_state_takes_whole_multiples_of_the_step():
    m = EHAModel("C5q")
    x = m.initialize()
    u = {"com": 0.01, "fr": 0.0, "psr": 20e6}
    a = m.next_state(x, u, dt=1e-3)
    b = x
    for _ in range(100):
        b = m.next_state(b, u)
    assert a == b
    with pytest.raises(ParameterError, match="whole multiple"):
        m.next_state(x, u, dt=1.5e-5)


def test_interface_names_and_bad_inputs():
    m = EHAModel("HF")
    assert m.inputs == ("com", "fr", "psr")
    assert {"xj", "dxj", "xs", "p12", "p1", "p2"} <= set(m.states)
    x = m.initialize()
    assert x["p1"] == pytest.approx(10e6) and x["p2"] == pytest.approx(10e6)
    assert m.parameters["jack"]["mass"] == 10.0 and m.parameters["model"] == "HF"
    with pytest.raises(ParameterError, match="unknown input"):
        m.next_state(x, {"comm": 0.0})
    with pytest.raises(ParameterError, match="psr"):
        m.next_state(x, {"psr": -1.0})
    bad = dict(x, xj=float("nan"))
    with pytest.raises(SimulationError, match="non-finite"):
        m.next_state(bad, {})


@pytest.mark.parametrize("name", ["C5q", "C5", "A", "HF"])
def test_port_pressures_are_outputs_only_of_models_that_have_them(name):
    m = EHAModel(name)
    x = m.next_state(m.initialize(), {"com": 0.01, "fr": 500.0, "psr": 20e6}, dt=1e-3)
    z = m.output(x)
    assert set(z) == set(m.outputs)
    if name == "HF":
        assert {"p1", "p2"} <= set(m.outputs)
        # P12 = P1 - P2 for a model with port pressures
        assert z["p12"] == pytest.approx(z["p1"] - z["p2"], rel=1e-9, abs=1.0)
    else:
        # not available: never a measured-looking 0 Pa next to a real P12
        assert "p1" not in z and "p2" not in z and "p1" not in m.outputs
        assert abs(z["p12"]) > 1e4
    assert {"p1", "p2"} <= set(EHAModel.outputs)  # the class lists every possible output
