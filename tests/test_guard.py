"""The divergence guard stops what no valid run can reach, and nothing else; the oil model's
limits are refused before a run (cases found by the random probe, benchmarks/probe.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from servovalve.bench import default_scenario, simulate
from servovalve.bench.run import SimulationError, guard_limits, run_valve
from servovalve.params import ParameterError
from servovalve.valves.registry import get_model, model_names


@pytest.mark.parametrize("model", ["linear", "A"])
def test_unsaturated_law_at_a_fine_step_is_not_a_divergence(model):
    # a stopped jack with the spool open: P12 is the law's zero-flow pressure GP·xS, ~0.9 GPa
    # for the unsaturated models; the guard must allow what the law itself gives
    sc = default_scenario().updated(numerics={"t_end": 0.02, "dt": 1e-6},
                                    profiles={"com": {"initial": 0.01, "steps": []}})
    r = simulate(model, sc)
    assert r.status["status"] == "ok"
    m = get_model(model)
    gp = run_valve(m, sc).gains.gp
    assert np.abs(r.P12).max() <= gp * sc.ehsv.xs_stop * (1 + 1e-12)


def test_guard_bounds_cover_every_model_on_the_paper_scenario():
    sc = default_scenario()
    for name in model_names():
        m = get_model(name)
        r = simulate(m, sc, record_dt=sc.numerics.dt)
        p_abs, v_abs = guard_limits(m, sc, run_valve(m, sc))
        assert np.abs(r.P12).max() < p_abs / 10 and np.abs(r.DXJ).max() < v_abs / 10


def test_load_beyond_the_oil_model_is_refused_naming_it():
    with pytest.raises(ParameterError, match=r"profiles\.fr .*fluid\.beta"):
        default_scenario().updated(profiles={"fr": {"initial": 0.0, "steps": [[0.2, 9e6]]}})


def test_supply_beyond_the_oil_model_is_refused_naming_it():
    with pytest.raises(ParameterError, match=r"supply pressure .*fluid\.beta"):
        default_scenario().updated(fluid={"beta": 3e7})


def test_cavitation_floor_above_return_is_refused():
    with pytest.raises(ParameterError, match=r"fluid\.p_cav"):
        default_scenario().updated(fluid={"p_cav": 1e5})


def test_a_step_that_cannot_resolve_the_motion_is_reported():
    # a 10 g jack with a 2 mm stroke at dt = 1e-3: the jack crosses its stroke within a step
    sc = default_scenario().updated(jack={"mass": 0.01, "xj_max": 1e-3, "fsj": 0.0, "fdj": 0.0,
                                          "cj": 1.0}, controller={"ga": 1000.0},
                                    numerics={"dt": 1e-3, "t_end": 0.05, "record_dt": 1e-3},
                                    profiles={"com": {"initial": 0.0, "steps": [[0.01, 9e-4]]},
                                              "fr": {"initial": 0.0, "steps": []}})
    with pytest.raises(SimulationError, match=r"step too coarse.*smaller numerics\.dt"):
        simulate("C1", sc)


def test_string_scenario_names_a_shipped_file():
    r = simulate("C5q", "paper", record_dt=1e-3)
    ref = simulate("C5q", record_dt=1e-3)
    assert np.array_equal(r.XJ, ref.XJ)
    with pytest.raises(ParameterError, match="does not exist"):
        simulate("C5q", "no-such-scenario")
    with pytest.raises(ParameterError, match="Scenario or a scenario file"):
        simulate("C5q", 3.0)
    assert math.isfinite(r.XJ[-1])
