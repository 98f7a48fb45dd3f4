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


def test_a_non_finite_initial_state_is_refused_naming_model_time_and_state(monkeypatch):
    from servovalve.bench import run as run_mod

    real = run_mod.initial_state

    def nan_rest(model, scenario, valve):
        st = real(model, scenario, valve)
        st[run_mod.LY.S.p12] = math.nan
        return st

    monkeypatch.setattr(run_mod, "initial_state", nan_rest)
    sc = default_scenario().updated(numerics={"t_end": 0.001})
    with pytest.raises(SimulationError, match=r"model C1: non-finite state at t = 0 s .*p12 = nan"):
        simulate("C1", sc)


def test_a_non_finite_recorded_value_is_named():
    from servovalve.bench.run import nonfinite_message

    t = np.array([0.0, 1e-5, 2e-5])
    sig = {"t": t, "XJ": np.zeros(3), "P12": np.array([0.0, 1.0, math.inf])}
    msg = nonfinite_message("A", sig)
    assert msg.startswith("model A: non-finite state at t = 2e-05 s") and "P12 = inf" in msg
    assert nonfinite_message("A", dict(sig, P12=np.zeros(3))) is None


@pytest.mark.parametrize("model", ["linear", "A"])
def test_an_unbounded_law_beyond_twice_the_supply_is_flagged(model):
    from servovalve.params import InputWarning

    sc = default_scenario().updated(numerics={"t_end": 0.005, "dt": 1e-6},
                                    profiles={"com": {"initial": 0.01, "steps": []}})
    with pytest.warns(InputWarning, match=rf"model {model}: \|P12\| reaches .* Pa at t = "):
        r = simulate(model, sc)
    assert r.status["status"] == "ok" and "supply plus the load" in r.status["warning"]


@pytest.mark.parametrize("model", ["A", "C1"])
def test_no_flag_on_the_paper_scenario_or_on_a_saturating_law(model):
    import warnings

    sc = default_scenario().updated(numerics={"t_end": 0.005, "dt": 1e-6},
                                    profiles={"com": {"initial": 0.01, "steps": []}})
    for s in ((default_scenario(),) if model == "A" else (sc,)):
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            r = simulate(model, s)
        assert "warning" not in r.status
        assert not [x for x in w if "|P12| reaches" in str(x.message)]


def test_the_issues_unloaded_model_a_case_is_flagged():
    # issue 21: no load, supply.pr 1.2e5 Pa, ehsv.xs_bias -1.8e-4 m, dt 1.6e-4 s reached
    # |P12| ~ 3e8 Pa, over ten times the supply, with nothing said
    from servovalve.params import InputWarning

    sc = default_scenario().updated(
        supply={"pr": 1.2e5}, ehsv={"xs_bias": -1.8e-4},
        numerics={"dt": 1.6e-4, "t_end": 0.05, "record_dt": 1.6e-4},
        profiles={"fr": {"initial": 0.0, "steps": []}})
    with pytest.warns(InputWarning, match=r"model A: \|P12\| reaches [0-9.]+e\+08 Pa"):
        r = simulate("A", sc)
    assert r.status["status"] == "ok"


def test_oil_in_tension_without_the_cavitation_floor_is_flagged():
    # found by the random probe (benchmarks/probe.py): with numerics.cavitation = false a port
    # fell to -12.8 MPa, the jack then pulled by oil in tension beyond the supply's force, ok
    from servovalve.params import InputWarning

    sc = default_scenario().updated(numerics={"cavitation": False, "t_end": 0.45})
    with pytest.warns(InputWarning, match=r"model HF: P2 reaches -[0-9.]+e\+05 Pa at t = .* below "
                                          r"absolute zero .*numerics\.cavitation = true"):
        r = simulate("HF", sc)
    assert r.status["status"] == "ok" and "in tension" in r.status["warning"]
    assert r.P2.min() < -101325.0
    # with the floor (the default) the same run is not flagged: no port goes below it
    import warnings

    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        ok = simulate("HF", sc.updated(numerics={"cavitation": True}))
    assert "warning" not in ok.status and not [x for x in w if "tension" in str(x.message)]
    assert ok.P2.min() >= sc.fluid.p_cav - 1.0


@pytest.mark.slow  # the HF lane kernel
def test_oil_in_tension_is_flagged_per_lane_in_a_batch():
    from servovalve.batch import simulate_batch
    from servovalve.params import InputWarning

    sc = default_scenario().updated(numerics={"cavitation": False, "t_end": 0.45})
    with pytest.warns(InputWarning, match=r"run 0 is flagged: model HF: P2 reaches"):
        b = simulate_batch([("HF", sc), ("HF", sc.updated(numerics={"cavitation": True}))],
                           features=(), record=("P2",))
    assert "in tension" in b.warnings[0] and b.warnings[1] is None
    assert (b.status == 0).all()
    with pytest.warns(InputWarning):  # no record: the lowest is read at every step all the same
        b2 = simulate_batch([("HF", sc)], features=())
    assert "(its lowest over the run)" in b2.warnings[0]
