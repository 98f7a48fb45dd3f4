"""The closed position loop's linear stability check (bench/stability.py).

References: Routh–Hurwitz on the loop's quartic characteristic polynomial (independent of the
eigenvalue bisection), and the nonlinear bench itself (an incompressible model settles below the
critical gain and rides a limit cycle above it).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from servovalve.batch import simulate_batch
from servovalve.bench.run import simulate
from servovalve.bench.scenario import default_scenario
from servovalve.bench.stability import (
    critical_velocity_gain,
    hydraulic_damping,
    hydraulic_frequency,
    loop_advisories,
    resolution_advisories,
    velocity_gain,
)
from servovalve.params import EHSV, InputWarning


def routh_limit(e: EHSV) -> float:
    """Largest stable Kv of s^4 + 2ζω s^3 + ω² s² + ω²ωsp s + Kv ω²ωsp (Routh–Hurwitz)."""
    w, z, ws = e.w_tm, e.zeta_tm, e.w_sp
    a3, a2, a1 = 2 * z * w, w * w, w * w * ws
    # quartic s^4 + a3 s^3 + a2 s^2 + a1 s + a0: stable iff a3 a2 > a1 and
    # a3 a2 a1 > a1^2 + a3^2 a0
    return (a3 * a2 * a1 - a1 * a1) / (a3 * a3) / (w * w * ws)


@settings(max_examples=40, deadline=None)
@given(w_tm=st.floats(200.0, 5000.0), zeta=st.floats(0.2, 1.5), frac=st.floats(0.02, 0.9))
def test_critical_gain_matches_routh_hurwitz(w_tm, zeta, frac):
    # the EHSV itself is stable for w_sp < 2 ζ w_tm
    e = EHSV(w_tm=w_tm, zeta_tm=zeta, w_sp=frac * 2 * zeta * w_tm)
    kc = critical_velocity_gain(e)
    ref = routh_limit(e)
    assert kc == pytest.approx(ref, rel=2e-3)  # bisection to 0.1 %


def test_default_bench_is_stable_with_a_wide_margin():
    sc = default_scenario()
    for model in ("linear", "C5", "C5q", "HF"):
        assert loop_advisories(model, sc) == []
    # Kv = GA·xS,max/imax·Kq/AJ: 40 1/s against a limit near 1963 1/s
    assert velocity_gain("C5q", sc) == pytest.approx(40.0, rel=0.02)
    assert critical_velocity_gain(sc.ehsv) / velocity_gain("C5q", sc) > 10


def _late_swing(model: str, ga: float) -> float:
    sc = default_scenario().updated(controller={"ga": ga}, numerics={"t_end": 0.25})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InputWarning)
        r = simulate(model, sc)
    assert r.status["status"] == "ok"
    t, xj = r.t, r["xj"]
    late = (t > 0.2) & (t < 0.25)  # command held constant there
    return float(np.ptp(xj[late]))


def test_nonlinear_bench_oscillates_only_above_the_predicted_gain():
    """C1 (incompressible) settles at 0.8× the critical gain and rides a limit cycle at 1.25×:
    the neglected jack mass hardly moves the boundary for it."""
    sc = default_scenario()
    ga_crit = sc.controller.ga * critical_velocity_gain(sc.ehsv) / velocity_gain("C1", sc)
    assert _late_swing("C1", 0.8 * ga_crit) < 10e-6
    assert _late_swing("C1", 1.25 * ga_crit) > 100e-6


def test_unstable_loop_warns_in_simulate_and_once_per_batch():
    sc = default_scenario()
    ga_crit = sc.controller.ga * critical_velocity_gain(sc.ehsv) / velocity_gain("C5q", sc)
    bad = sc.updated(controller={"ga": 2 * ga_crit}, numerics={"t_end": 0.01})
    with pytest.warns(InputWarning, match="linearly unstable") as rec:
        simulate("C5q", bad)
    assert any(f"{ga_crit:.3g}"[:3] in str(w.message) for w in rec)  # names the stable gain
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        simulate_batch([("C5q", bad), ("C5q", bad), ("C5q", sc.updated(numerics={"t_end": 0.01}))],
                       features=(), threads=1)
    msgs = [str(w.message) for w in rec if "unstable position loop" in str(w.message)]
    assert len(msgs) == 1 and "2 of 3 runs" in msgs[0]


def test_unresolved_resonance_is_noted_for_compressible_models_only():
    sc = default_scenario()
    j = sc.jack
    wh = hydraulic_frequency(sc)
    # the textbook closed form for a symmetric jack at mid-stroke: sqrt(2 β A² / (V0 M))
    assert wh == pytest.approx(np.sqrt(2 * sc.fluid.beta * j.a1 ** 2 / (j.v0 * j.mass)), rel=1e-12)
    fine = sc.updated(numerics={"dt": 0.5 / wh})
    coarse = sc.updated(numerics={"dt": 2.0 / wh})
    assert resolution_advisories("C5q", fine) == []
    for m in ("C5q", "SQ", "HF"):
        (msg,) = resolution_advisories(m, coarse)
        assert "does not resolve" in msg and f"{wh / (2 * np.pi):.4g} Hz" in msg
    for m in ("linear", "A", "C5"):  # no hydraulic capacity, nothing to resolve
        assert resolution_advisories(m, coarse) == []


@pytest.mark.parametrize("clk", [0.0, 2e-12])
def test_c5q_damping_ratio_is_the_textbook_one_at_null(clk):
    """ζ = (Kc/C_h + CJ/M)/(2 ωh), C_h = V0/(2β) at mid-stroke, Kc = 1/GPQ + CLk in C5q's null
    band (the form the physics tests use), against Merritt's (Kce/A)·sqrt(βM/Vt) +
    (CJ/4A)·sqrt(Vt/(βM)) that the module implements."""
    sc = default_scenario().updated(gains={"clk": clk}) if clk else default_scenario()
    g = sc.valve().gains
    kc = 1.0 / g.gpq + g.clk
    ch = sc.jack.v0 / (2.0 * sc.fluid.beta)
    ref = (kc / ch + sc.jack.cj / sc.jack.mass) / (2.0 * hydraulic_frequency(sc))
    assert hydraulic_damping("C5q", sc) == pytest.approx(ref, rel=1e-9)


def test_nearly_undamped_resonance_is_noted_and_an_ordinary_one_is_not():
    sc = default_scenario()
    wh = hydraulic_frequency(sc)
    # the paper's bench: ζ ≈ 0.027, numerical ζ ≈ ωh·dt/2 stays below 30× until ωh·dt = 1
    assert resolution_advisories("HF", sc.updated(numerics={"dt": 0.9 / wh})) == []
    # no viscous friction and a sealed valve: ζ of a few 1e-3 at most; a step with ωh·dt = 0.5
    # damps numerically about a hundred times more
    quiet = sc.updated(jack={"cj": 0.0}, numerics={"dt": 0.5 / wh})
    zeta = hydraulic_damping("C5q", quiet)
    assert zeta < 0.005
    (msg,) = resolution_advisories("C5q", quiet)
    assert "nearly undamped" in msg and f"{2 * zeta / wh:.3g} s" in msg


@settings(max_examples=20, deadline=None)
@given(w=st.floats(200.0, 5000.0), zeta=st.floats(0.1, 1.5))
def test_critical_gain_of_the_second_order_variant_matches_routh(w, zeta):
    """2nd-order EHSV + integrating jack: s³ + 2ζω s² + ω² s + Kv ω², stable iff Kv < 2ζω."""
    e = EHSV(order=2, w_2nd=w, zeta_2nd=zeta)
    assert critical_velocity_gain(e) == pytest.approx(2 * zeta * w, rel=2e-3)


@pytest.mark.parametrize("model", ["C1", "C5q", "HF"])
def test_velocity_gain_is_proportional_to_each_gain_in_the_loop(model):
    """Kv = GA·kTM·xS,max/imax·Kq/AJ: halving the torque-motor gain factor or the controller
    gain halves it, doubling the piston area (and the volume, to keep the jack valid) halves it."""
    sc = default_scenario()
    kv = velocity_gain(model, sc)
    assert velocity_gain(model, sc.updated(ehsv={"tm_gain": 0.5})) == pytest.approx(kv / 2)
    assert velocity_gain(model, sc.updated(controller={"ga": sc.controller.ga / 2})) == (
        pytest.approx(kv / 2))
    j = sc.jack
    big = sc.updated(jack={"a1": 2 * j.a1, "a2": 2 * j.a2, "v0": 2 * j.v0})
    assert velocity_gain(model, big) == pytest.approx(kv / 2)


def test_a_step_coarse_for_the_position_loop_is_noted():
    """1/Kv shorter than LOOP_STEPS_MIN steps: noted (by the limit, in simulate); the paper's
    loop (Kv = 40 1/s) at a 1 kHz monitor rate is 25 steps per time constant: not noted."""
    from servovalve.bench.stability import LOOP_STEPS_MIN, loop_resolution_advisories

    sc = default_scenario()
    kv = velocity_gain("C5q", sc)
    assert kv == pytest.approx(40.0, rel=1e-3)
    assert loop_resolution_advisories("C5q", sc.updated(numerics={"dt": 1e-3})) == []
    edge = 1.0 / (LOOP_STEPS_MIN * kv)
    assert loop_resolution_advisories("C5q", sc.updated(numerics={"dt": 0.99 * edge})) == []
    hot = sc.updated(controller={"ga": 20 * sc.controller.ga}, numerics={"t_end": 0.01})
    assert velocity_gain("C2", hot) < critical_velocity_gain(hot.ehsv)  # stable, but coarse
    coarse = hot.updated(numerics={"dt": 2e-4, "record_dt": 2e-4})
    (msg,) = loop_resolution_advisories("C2", coarse)
    assert "coarse for the position loop" in msg and f"{1 / velocity_gain('C2', hot):.3g}" in msg
    with pytest.warns(InputWarning, match="coarse for the position loop"):
        simulate("C2", coarse)


def test_a_load_beyond_the_supply_force_is_noted_and_the_papers_is_not():
    """The paper's 4 kN against A·PS = 20 kN: not noted (its dip to 2 MPa back-drives the jack
    for 0.1 s, a motion the bench resolves); 25 kN beyond the whole supply force: noted."""
    from servovalve.bench.stability import load_advisories

    sc = default_scenario()
    for m in ("C5q", "SQ", "HF", "linear"):
        assert load_advisories(m, sc) == []
    over = sc.updated(profiles={"fr": {"initial": 0.0, "steps": [[0.2, 25e3]]}})
    (msg,) = load_advisories("SQ", over)
    assert "2.5e+04 N" in msg and "2e+04 N" in msg


@pytest.mark.parametrize("psr", [20e6, 3e5])
def test_the_interpreted_no_load_gain_is_the_compiled_one(monkeypatch, psr):
    # the pre-run checks evaluate the law's no-load gain interpreted (no compiled code loaded):
    # bit for bit the compiled function's value, for every model, hence the same advisories
    from servovalve import _jit
    from servovalve.valves.registry import get_model, model_names

    sc = default_scenario()
    valve = sc.valve()
    interpreted = {n: get_model(n).strategy.hooks.no_load_kq(get_model(n), sc, valve, psr)
                   for n in model_names()}
    advisories = {n: loop_advisories(n, sc, valve) for n in model_names()}
    monkeypatch.setattr(_jit, "python_twin", lambda fn: fn)  # the compiled functions
    for n in model_names():
        m = get_model(n)
        assert m.strategy.hooks.no_load_kq(m, sc, valve, psr).hex() == interpreted[n].hex(), n
        assert loop_advisories(n, sc, valve) == advisories[n], n


def test_the_pre_run_checks_load_no_compiled_code():
    import subprocess
    import sys

    code = ("from numba.core.dispatcher import Dispatcher; import gc\n"
            "from servovalve.bench.scenario import default_scenario\n"
            "from servovalve.bench.stability import run_advisories\n"
            "from servovalve.valves.registry import model_names\n"
            "sc = default_scenario(); v = sc.valve()\n"
            "n = [len(run_advisories(m, sc, v)) for m in model_names()]\n"
            "print(sorted(d.py_func.__qualname__ for d in gc.get_objects()\n"
            "             if isinstance(d, Dispatcher) and d.signatures))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"
