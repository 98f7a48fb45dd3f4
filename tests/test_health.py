"""Online health estimation: the estimator-ready progpy adapter, progpy's UKF on it, tracking a
drifting leakage and predicting the time to its limit (examples/health_monitoring.py)."""

from __future__ import annotations

import importlib.util
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("progpy")  # an optional extra; the test extra installs it

from servovalve.bench import default_scenario, simulate  # noqa: E402
from servovalve.bench import layout as LY  # noqa: E402
from servovalve.bench.profiles import Profile  # noqa: E402
from servovalve.faults import apply_faults  # noqa: E402
from servovalve.model import EHAModel  # noqa: E402
from servovalve.params import ParameterError  # noqa: E402
from servovalve.progpy_adapter import (  # noqa: E402
    TRACKED,
    estimator_states,
    progpy_model,
    progpy_ukf,
)

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "health_monitoring.py"


def _example():
    spec = importlib.util.spec_from_file_location("health_monitoring", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# ---- the adapter's state vector ---------------------------------------------------------------

def test_state_names_per_model():
    mech = ("theta", "theta_dot", "xs", "xj", "dxj")
    for model in ("linear", "A", "C1", "C2", "C3", "C5"):
        assert estimator_states(model) == mech
    assert estimator_states("C5q") == mech + ("p12",)
    for model in ("HF", "SQ"):
        assert estimator_states(model) == mech + ("p1", "p2", "void1", "void2")
    clip = default_scenario().updated(numerics={"cavitation_void": False})
    assert estimator_states("HF", clip) == mech + ("p1", "p2")


# one model per formulation kernel (each compiles once per process: keep CI short)
@pytest.mark.parametrize("model", ["C5", "C5q", "HF"])
def test_states_are_true_states_only(model):
    """Every adapter state changes the next step when perturbed (the step reads it); every
    kernel slot left out does not (it is an output of the last step, or unused)."""
    states = estimator_states(model)
    m = progpy_model(model)
    assert list(m.states) == list(states)
    for junk in ("z0", "z1", "z2", "z3", "qj", "current", "i_com"):
        assert junk not in states
    if model == "C5q":
        assert states[-1] == "p12" and "p1" not in states and "p2" not in states
    if model in ("linear", "A", "C5"):
        assert "p12" not in states  # algebraic in the incompressible models
    eha = EHAModel(model)
    u = {"com": 0.005, "fr": 1500.0, "psr": 20e6}
    x = eha.initialize(u)
    for _ in range(3):  # leave the rest state, so every slot holds a non-trivial value
        x = eha.next_state(x, u, 1e-4)
    ref = eha.next_state(x, u, 1e-4)
    slot_of = {"p12": "z0"} if model == "C5q" else (
        {"p1": "z0", "p2": "z1", "void1": "z2", "void2": "z3"} if model in ("HF", "SQ") else {})
    used = {slot_of.get(s, s) for s in states}
    for name in EHAModel.states:
        y = dict(x)
        scale = {"theta": 1e-2, "theta_dot": 10.0, "xs": 1e-5, "xj": 1e-3, "dxj": 1e-2,
                 "z2": 1e-7, "z3": 1e-7}.get(name, 1e5)
        y[name] = x[name] + scale
        new = eha.next_state(y, u, 1e-4)
        changed = any(new[k] != ref[k] for k in used)  # an unused slot is only carried
        if name in used:
            assert changed, f"{model}: state {name} does not act on the step"
        else:
            assert not changed, f"{model}: {name} is read by the step but is not a state"


def test_p12_of_hf_is_the_port_difference_and_unknown_outputs_fail():
    m = progpy_model("HF", outputs=["xj", "p12"])
    x = m.initialize()
    x["p1"], x["p2"] = 12e6, 4e6
    assert m.output(x)["p12"] == 8e6
    with pytest.raises(ParameterError, match="qj and current are not functions of the state"):
        progpy_model("C5q", outputs=["xj", "qj"])
    with pytest.raises(ParameterError, match="no bulk modulus"):
        progpy_model("C5", track="air_entrainment")
    with pytest.raises(ParameterError, match="choose one of"):
        progpy_model("C5q", track="rust")
    with pytest.raises(ParameterError, match="must be finite and differ from the healthy"):
        progpy_model("C5q", track="leakage", threshold=0.0)


def test_limit_event_of_the_tracked_parameter():
    """Rising (leakage) and falling (torque-motor gain) limits: event state 1 when healthy,
    0 at the limit, threshold met from the limit on."""
    m = progpy_model("C5q", track="leakage", threshold=2e-12)
    x = m.initialize()
    assert m.events == ["leak_coeff_limit"] and m.event_state(x)["leak_coeff_limit"] == 1.0
    x["leak_coeff"] = 1e-12
    assert m.event_state(x)["leak_coeff_limit"] == pytest.approx(0.5)
    assert not m.threshold_met(x)["leak_coeff_limit"]
    x["leak_coeff"] = 2e-12
    assert m.threshold_met(x)["leak_coeff_limit"] and m.event_state(x)["leak_coeff_limit"] == 0
    g = progpy_model("C5q", track="demagnetisation", threshold=0.6)
    y = g.initialize()
    assert y["tm_gain"] == 1.0 and not g.threshold_met(y)["tm_gain_limit"]
    y["tm_gain"] = 0.59
    assert g.threshold_met(y)["tm_gain_limit"]


# ---- consistency with the bench ---------------------------------------------------------------

@pytest.mark.parametrize("fault,value", [("leakage", 1.5e-12), ("friction", 3.0),
                                         ("demagnetisation", 0.2), ("air_entrainment", 0.5)])
def test_adapter_with_a_fault_state_equals_simulate_with_the_fault(fault, value):
    """The tracked parameter reaches the same compiled step as a scenario with the fault: a run
    through progpy equals ``simulate`` on the faulty scenario to the last bit."""
    u = {"com": 0.01, "fr": 2500.0, "psr": 18e6}
    base = default_scenario().updated(
        numerics={"t_end": 0.03, "record_dt": 1e-3, "dt": 1e-4},
        profiles={k: Profile.constant(v, f"profiles.{k}") for k, v in u.items()})
    tr = next(t for t in TRACKED.values() if t.fault == fault)
    m = progpy_model("C5q", base, track=fault)
    # x0 gives only the parameter: the rest state is the faulty scenario's (P12 at rest
    # depends on CLk)
    m.parameters["x0"] = {tr.name: tr.from_fault(EHAModel("C5q", base).packed(), value)}
    res = m.simulate_to(0.03, lambda t, x=None: m.InputContainer(u), dt=1e-3, save_freq=1e-3)
    ref = simulate("C5q", apply_faults(base, {fault: value}, model="C5q"))
    n = ref.t.size
    assert [o["xj"] for o in res.outputs][:n] == list(ref.XJ)
    assert [o["p12"] for o in res.outputs][:n] == list(ref.P12)
    healthy = simulate("C5q", base)
    assert np.max(np.abs(healthy.XJ - ref.XJ)) > 1e-6  # the fault does change the run


def test_x0_is_honoured_for_physical_and_tracked_states():
    m = progpy_model("C5q", track="leakage", drift=True,
                     x0={"xj": 0.004, "leak_coeff": 1e-12, "leak_coeff_rate": 2e-13})
    x = m.initialize()
    assert x["xj"] == 0.004 and x["leak_coeff"] == 1e-12 and x["leak_coeff_rate"] == 2e-13
    x1 = m.next_state(x, m.InputContainer({"com": 0.004, "fr": 0.0, "psr": 20e6}), 1e-3)
    # abs=0: approx's default absolute tolerance (1e-12) is the size of the coefficient
    assert x1["leak_coeff"] == pytest.approx(1e-12 + 2e-13 * 1e-3, rel=1e-12, abs=0)  # drift
    ukf = progpy_ukf(m, x)
    assert ukf.x.mean["leak_coeff"] == 1e-12 and ukf.x.mean["xj"] == 0.004
    with pytest.raises(ParameterError, match="unknown state.*p1"):
        progpy_model("C5q", x0={"p1": 1e6})



@pytest.mark.parametrize("k", [1, 7, 40])
def test_drift_after_time_t_is_value0_plus_rate_t_whatever_progpy_dt(k):
    """A constant-rate drift reaches value0 + rate·T after time T, whether progpy steps at the
    solver step or at k of them: the parameter integrates progpy's dt, not the solver's."""
    v0, rate = 1e-12, 2e-13
    m = progpy_model("C5q", track="leakage", drift=True,
                     x0={"leak_coeff": v0, "leak_coeff_rate": rate})
    dt = k * m.eha.dt
    n = 280 // k
    u = m.InputContainer({"com": 0.002, "fr": 0.0, "psr": 20e6})
    x = m.initialize()
    for _ in range(n):
        x = m.next_state(x, u, dt)
    big_t = n * dt
    # n additions of rate·dt in floating point: a few ulps of the value, far below rate·T
    assert x["leak_coeff"] == pytest.approx(v0 + rate * big_t, rel=1e-13, abs=0)
    assert x["leak_coeff_rate"] == rate
    assert rate * big_t > 1e3 * 1e-13 * v0  # the drift itself is well above the tolerance


# ---- progpy's UKF -----------------------------------------------------------------------------

def test_ukf_runs_hundreds_of_updates_on_c5q():
    """The reported failure: progpy's UKF on progpy_model("C5q") stopped after 4 updates (a
    covariance that was not positive definite: states that are not states, unit-less noise).
    Now 300 updates, with progpy's own sigma-point defaults and with progpy_ukf's, and the state
    estimate follows the bench within the sensor noise."""
    from progpy.state_estimators import UnscentedKalmanFilter
    from progpy.uncertain_data import MultivariateNormalDist

    m = progpy_model("C5q")  # default scenario, solver step 1e-5 s
    u = m.InputContainer({"com": 0.01, "fr": 1000.0, "psr": 20e6})
    x = m.initialize(u)
    q, r = m.covariances(1e-4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = UnscentedKalmanFilter(m, MultivariateNormalDist(m.states, list(x.values()),
                                                                10 * q), Q=q, R=r)
    tuned = progpy_ukf(m, x, dt=1e-4)
    rng = np.random.default_rng(5)
    for k in range(1, 301):
        x = m.next_state(x, u, 1e-4)
        z = {o: v + m.sensor_noise[o] * rng.standard_normal() for o, v in m.output(x).items()}
        plain.estimate(k * 1e-4, u, z)
        tuned.estimate(k * 1e-4, u, z)
    for est in (plain, tuned):
        p = est.x.cov  # positive definite, judged on the correlations (units span 1e-14..1e14)
        d = np.sqrt(np.diag(p))
        assert np.all(d > 0) and np.all(np.linalg.eigvalsh(p / np.outer(d, d)) > 0)
        assert abs(est.x.mean["xj"] - x["xj"]) < 3 * m.sensor_noise["xj"]
        assert abs(est.x.mean["p12"] - x["p12"]) < 3 * m.sensor_noise["p12"]
    assert x["xj"] > 5e-3  # the jack did move: a real transient was tracked


def test_seeded_tracking_is_deterministic():
    h = _example()
    a = h.track(0.15, seed=11)
    b = h.track(0.15, seed=11)
    c = h.track(0.15, seed=12)
    assert np.array_equal(a["est"], b["est"]) and np.array_equal(a["cov"], b["cov"])
    assert not np.array_equal(a["est"], c["est"])


# ---- tracking a drifting leakage and predicting the limit ------------------------------------

@pytest.fixture(scope="module")
def leak_run():
    h = _example()
    res = h.track(3.0, seed=0)
    return h, res


def test_leakage_estimate_converges_within_10_percent(leak_run):
    """The leakage grows from 0.5e-12 to 2.5e-12 m^3/(s Pa) over the run; the estimate must
    enter the ±10 % band of the truth and stay there for the last third of the run or more
    (measured: from 1.04 s of 3 s, i.e. after 1040 updates at 1 kHz, max error 9.8 % after)."""
    h, res = leak_run
    tconv = h.convergence_time(res["t"], res["est"], res["true"])
    print(f"leakage within 10 % from t = {tconv:.3f} s of {res['t'][-1]:.1f} s")
    assert tconv <= 2.0
    late = res["t"] >= tconv
    assert np.all(np.abs(res["est"][late] - res["true"][late]) <= 0.1 * res["true"][late])
    # the drift rate is learnt as well: within 25 % of the true 6.7e-13 per s at the end
    rate = (h.LEAK1 - h.LEAK0) / 3.0
    assert abs(res["rate"][-1] - rate) < 0.25 * rate


def test_predicted_time_to_limit_agrees_with_the_truth(leak_run):
    """From 1.5 s on, the predicted time to the leakage limit is within two of its own standard
    deviations of the true time, and that deviation is small enough to matter (at most half
    the true remaining time)."""
    h, res = leak_run
    preds = h.predict(res, [1.5, 2.0, 2.5, 3.0])
    for p in preds:
        print(f"t = {p['t']:.2f} s: {p['rul']:.3f} ± {p['rul_sd']:.3f} s, true {p['rul_true']:.3f}")
        assert abs(p["rul"] - p["rul_true"]) <= 2.0 * p["rul_sd"]
        assert p["rul_sd"] <= 0.5 * p["rul_true"]


def test_example_writes_its_figure(tmp_path, leak_run):
    h, res = leak_run
    preds = h.predict(res, [1.5, 3.0])
    out = h.plot(res, preds, tmp_path / "health.png", 1.0)
    assert out.stat().st_size > 10_000
    assert [p.name for p in tmp_path.iterdir()] == ["health.png"]  # no temporary left over


def test_packed_layout_has_the_tracked_parameters():
    """The tracked parameters write the packed entries the kernels read (a renamed layout entry
    must fail here, not silently track nothing)."""
    for name in ("clk", "hclk", "beta", "fsj", "fdj", "k_tm", "imax", "gp", "gq"):
        assert name in LY.PARAM_NAMES
