"""Torque-motor electrics (bench/coil.py, the [coil] table): the coil current against the R-L
closed form, the current loop against its design bandwidth, the bench's update against the
same function, the rig's ISO 10770 electrical tests, and off by default."""

from __future__ import annotations

import math

import numpy as np
import pytest

from servovalve import default_scenario
from servovalve.bench import simulate
from servovalve.bench.coil import coil_response, coil_rest, coil_values
from servovalve.bench.run import pack_values, run_valve
from servovalve.params import Coil, ParameterError
from servovalve.valves.registry import get_model

COIL = Coil(on=True)


def test_voltage_step_on_the_coil_is_the_rl_closed_form():
    """Open loop: i(t) = V/R·(1 − e^(−t·R/L)) at every step (the update is exact)."""
    c = COIL.replace(temperature=373.15)
    r, ll = c.resistance, c.inductance
    assert r == pytest.approx(80.0 * (1 + 3.93e-3 * 80.0), rel=1e-15)
    dt, n, v = 1e-5, 3000, 1.2
    i = coil_response(c, np.full(n, v), dt, open_loop=True)
    t = np.arange(1, n + 1) * dt
    assert np.allclose(i, v / r * (1 - np.exp(-t * r / ll)), rtol=1e-12, atol=1e-15)


def test_current_loop_is_a_first_order_lag_at_its_design_bandwidth():
    """At 20 °C the loop is 1/(1 + s/ωb): the step reaches 1 − e^−1 at 1/ωb; a sine at the
    design bandwidth comes out at 1/√2 and −45° (the held command's half-step delay removed)."""
    c = COIL
    wb = 2 * math.pi * c.bandwidth
    assert (c.resistance + c.ka) / c.inductance == pytest.approx(wb, rel=1e-14)
    dt, n, ic = 1e-7, 20000, 5e-3
    i = coil_response(c, np.full(n, ic), dt)
    t = np.arange(1, n + 1) * dt
    assert np.allclose(i, ic * (1 - np.exp(-wb * t)), rtol=1e-11, atol=1e-16)
    f = c.bandwidth
    nper = 4000
    dt = 1.0 / f / nper
    k = np.arange(20 * nper)
    cmd = 1e-3 * np.sin(2 * math.pi * f * (k + 0.5) * dt)  # held over step k, centred
    out = coil_response(c, cmd, dt)
    tt = (k + 1) * dt
    last = slice(16 * nper, 20 * nper)
    z = 2.0 / (4 * nper) * np.sum(out[last] * np.exp(-2j * math.pi * f * tt[last]))
    h = z / (1e-3 * np.exp(-1j * math.pi / 2) * np.exp(-1j * math.pi * f * dt))
    assert abs(h) == pytest.approx(1 / math.sqrt(2), rel=1e-4)
    assert math.degrees(np.angle(h)) == pytest.approx(-45.0, abs=0.05)


def test_a_hot_coil_lowers_the_loops_static_gain_and_the_voltage_limits_the_rate():
    hot = COIL.replace(temperature=373.15)
    g = coil_rest(hot, 1e-3) / 1e-3  # within the voltage range (0.1 V across the coil)
    assert g == pytest.approx((COIL.r20 + COIL.ka) / (hot.resistance + COIL.ka), rel=1e-14)
    assert g < 1.0 and coil_rest(COIL, 1e-3) == pytest.approx(1e-3, rel=1e-14)
    # a command the voltage cannot hold: the current V/R
    assert coil_rest(hot, 1.0) == pytest.approx(hot.v_max / hot.resistance, rel=1e-15)
    # a large step saturates the amplifier: the current rises at v_max/L at first
    low = COIL.replace(v_max=1.0)
    dt = 1e-7
    i = coil_response(low, np.full(100, 10e-3), dt)
    assert i[0] == pytest.approx(low.v_max / low.resistance * (1 - math.exp(-low.resistance
                                                                             / low.inductance
                                                                             * dt)), rel=1e-12)
    assert np.all(np.diff(i) <= low.v_max / low.inductance * dt * (1 + 1e-12))
    # a coil faster than the asked bandwidth cannot be slowed by a proportional loop: refused
    with pytest.raises(ParameterError, match=r"coil\.bandwidth"):
        Coil(on=True, bandwidth=10.0)


def test_the_bench_drives_the_ehsv_through_the_coils_update():
    """Every step of a bench run with the coil on: the recorded current is the coil's update of
    the previous one under the controller's held command (bit for bit)."""
    sc = default_scenario().updated(coil={"on": True}, numerics={"t_end": 0.02,
                                                                 "record_dt": 1e-5})
    r = simulate("C5q", sc)
    e, ga = sc.ehsv, sc.controller.ga
    ic = np.clip(ga * (r.Com[1:] - r.XJ[:-1]), -e.imax, e.imax)
    v = coil_values(sc.coil, sc.numerics.dt)
    from servovalve.bench.coil import coil_update

    args = [v[k] for k in ("coil_ea", "coil_g", "coil_er", "coil_kv", "coil_kvi", "coil_vmax",
                           "coil_iv")]
    want = np.array([coil_update(i0, c, *args) for i0, c in zip(r.I[:-1], ic, strict=True)])
    assert np.array_equal(r.I[1:], want)
    assert r.I[0] == coil_rest(sc.coil, float(np.clip(ga * r.Com[0], -e.imax, e.imax)))
    # off: the packed constants are 0 and the recorded current is the command
    off = sc.updated(coil={"on": False})
    m = get_model("C5q")
    assert all(pack_values(m, off, run_valve(m, off))[k] == 0.0 for k in v)
    r0 = simulate("C5q", off)
    assert np.array_equal(r0.I[1:], np.clip(ga * (r0.Com[1:] - r0.XJ[:-1]), -e.imax, e.imax))


@pytest.mark.parametrize("temperature", [293.15, 373.15])
def test_linearize_puts_the_coils_current_loop_between_command_and_ehsv(temperature):
    """The plant with the coil is the plant without it times the loop's closed form
    g/(1 + s/a), a = (R + Ka)/L, g = (R20 + Ka)/(R + Ka): at 20 °C the pole sits at the design
    bandwidth (−45° and 1/√2 there); the operating point's command is the coil current over g."""
    from servovalve.linear import linearize

    plain = default_scenario()
    sc = plain.updated(coil={"on": True, "temperature": temperature})
    c = sc.coil
    lm = linearize("C5q", sc, fr=2000.0, psr=20e6)
    l0 = linearize("C5q", plain, fr=2000.0, psr=20e6)
    a = (c.resistance + c.ka) / c.inductance
    g = (c.r20 + c.ka) / (c.resistance + c.ka)
    f = np.geomspace(1.0, 1e4, 41)
    want = g / (1.0 + 2j * math.pi * f / a)
    for out in ("xs", "xj", "p12"):
        h = lm.response("plant", out, "i", f) / l0.response("plant", out, "i", f)
        assert np.allclose(h, want, rtol=1e-9, atol=0.0), out
    assert lm.response("plant", "i_coil", "i", [1e-6])[0] == pytest.approx(g, rel=1e-9)
    hb = lm.response("plant", "xs", "i", [c.bandwidth])[0] / l0.response(
        "plant", "xs", "i", [c.bandwidth])[0]
    if temperature == 293.15:  # the design point: the loop's pole at coil.bandwidth
        assert a == pytest.approx(2 * math.pi * c.bandwidth, rel=1e-14)
        assert abs(hb) == pytest.approx(1 / math.sqrt(2), rel=1e-9)
        assert math.degrees(np.angle(hb)) == pytest.approx(-45.0, abs=1e-7)
    else:  # hotter: a faster pole (R + Ka)/L and a static gain below 1
        assert a > 2 * math.pi * c.bandwidth and g < 1.0
        assert -45.0 < math.degrees(np.angle(hb)) < 0.0
    # the same spool holds the load; the command carries the coil's static gain
    assert lm.point.xs == l0.point.xs and lm.point.current == l0.point.current
    ga = sc.controller.ga
    assert lm.point.com == pytest.approx(lm.point.xj + lm.point.current / g / ga, rel=1e-14)
    # the position loop keeps its integrating plant: unit static gain command -> position
    assert abs(lm.response("closed_loop", "xj", "com", [1e-6])[0] - 1.0) < 1e-5
    assert "i_coil" in lm.plant.state_labels


def test_linearize_without_the_coil_does_not_see_its_parameters():
    """Off, the coil adds no state and its parameters do not enter: the same matrices, bit for
    bit, whatever they are."""
    from servovalve.linear import linearize

    base = linearize("HF", default_scenario(), fr=1000.0, psr=20e6)
    other = linearize("HF", default_scenario().updated(
        coil={"r20": 10.0, "inductance": 1.0, "temperature": 400.0}), fr=1000.0, psr=20e6)
    for sys in ("plant", "open_loop", "closed_loop"):
        s0, s1 = getattr(base, sys), getattr(other, sys)
        for k in ("A", "B", "C", "D"):
            assert np.array_equal(getattr(s0, k), getattr(s1, k)), (sys, k)
        assert "i_coil" not in s0.state_labels
    assert base.point == other.point


def test_linearize_refuses_a_point_where_the_amplifier_saturates():
    from servovalve.linear import linearize

    sc = default_scenario().updated(coil={"on": True, "v_max": 1e-3})
    with pytest.raises(ParameterError, match=r"model C5q: the coil current .*\(coil\.v_max\)"):
        linearize("C5q", sc, fr=4000.0, psr=20e6)


def test_rig_reads_the_coils_resistance_inductance_and_loop_bandwidth():
    """ISO 10770 electrical tests on the stand: R, L and the loop's bandwidth as designed (the
    readings' own resolution: a final value after 15 time constants, a 63.2 % crossing sampled
    at τ/2000); the frequency response includes the coil (a lower −3 dB frequency)."""
    from servovalve.rig import run_rig

    hot = default_scenario().updated(coil={"on": True, "temperature": "100 degC"})
    r = run_rig("C5q", scenario=hot, tests="coil,frequency")
    c = hot.coil
    assert r.value("coil_resistance") == pytest.approx(c.resistance, rel=1e-6)
    assert r.value("coil_inductance") == pytest.approx(c.inductance, rel=1e-3)
    a = (c.resistance + c.ka) / c.inductance
    assert r.value("current_loop_bandwidth") == pytest.approx(a / (2 * math.pi), rel=1e-3)
    plain = run_rig("C5q", scenario=default_scenario(), tests="frequency")
    assert r.value("f_3db") < plain.value("f_3db")
    with pytest.raises(ParameterError, match=r"coil\.on = false"):
        run_rig("C5q", scenario=default_scenario(), tests="coil")
