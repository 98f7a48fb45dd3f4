"""The EHSV: its −90° frequency against the closed forms, the exact update at zero widths, the
hysteresis loop and threshold of spool_response, the 2nd-order variant, and the bench's use of
the one compiled step (single runs and lanes alike)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from servovalve.bench import default_scenario, simulate
from servovalve.bench.ehsv import (
    HYS_MIX,
    ehsv_discrete,
    ehsv_rest_state,
    f_90deg,
    spool_response,
)
from servovalve.faults import apply_faults
from servovalve.params import EHSV, ParameterError


def _poly_phase(num: float, den: list[float], f: np.ndarray) -> np.ndarray:
    """Phase [rad] of num/den(s) at s = j2πf, unwrapped (the test's own transfer function)."""
    s = 2j * math.pi * f
    return np.unwrap(np.angle(num / np.polyval(den, s)))


def _numeric_f90(num, den) -> float:
    f = np.logspace(0, 5, 200_001)
    ph = _poly_phase(num, den, f)
    k = int(np.argmax(ph < -math.pi / 2))
    # linear interpolation between grid points 6e-5 apart in log10: far below 1e-4 relative
    return float(np.interp(-math.pi / 2, [ph[k], ph[k - 1]], [f[k], f[k - 1]]))


def _fundamental(x: np.ndarray, t: np.ndarray, f: float) -> complex:
    """Complex amplitude of the component at frequency f (whole periods, least squares)."""
    return 2.0 * np.mean(x * np.exp(-2j * math.pi * f * t))


# ---- −90° frequency ----------------------------------------------------------------------

def test_default_ehsv_minus_90_deg_at_the_closed_form():
    e = EHSV()
    w, z, wsp = e.w_tm, e.zeta_tm, e.w_sp
    closed = math.sqrt(w * wsp / (2 * z)) / (2 * math.pi)
    assert closed == pytest.approx(250.0, rel=1e-12)
    numeric = _numeric_f90(w * w * wsp, [1.0, 2 * z * w, w * w, w * w * wsp])
    assert numeric == pytest.approx(closed, rel=1e-4)
    assert f_90deg(e) == pytest.approx(closed, rel=1e-12)


@settings(max_examples=40, deadline=None)
@given(w_tm=st.floats(2 * math.pi * 50, 2 * math.pi * 2000),
       zeta=st.floats(0.2, 2.0), frac=st.floats(0.02, 0.95))
def test_third_order_minus_90_deg_closed_form_holds_for_any_stable_chain(w_tm, zeta, frac):
    w_sp = frac * 2 * zeta * w_tm  # Routh: w_sp < 2 ζ w_tm
    e = EHSV(w_tm=w_tm, zeta_tm=zeta, w_sp=w_sp)
    numeric = _numeric_f90(w_tm ** 2 * w_sp, [1.0, 2 * zeta * w_tm, w_tm ** 2, w_tm ** 2 * w_sp])
    assert f_90deg(e) == pytest.approx(numeric, rel=1e-4)


@pytest.mark.parametrize("order", [3, 2])
def test_time_domain_phase_is_minus_90_deg_at_the_closed_form(order):
    """A small sine current through spool_response (the bench's compiled step): the fundamental
    of xS lags the current by 90° at f_90deg, once the zero-order hold's half-step delay
    (ω·dt/2) is taken off."""
    e = EHSV(order=order)
    f = f_90deg(e)
    dt = 1e-6
    n_per = round(1 / (f * dt))
    t = np.arange(40 * n_per) * dt
    cur = 0.05 * e.imax * np.sin(2 * math.pi * f * t)
    xs, _ = spool_response(e, cur, dt, state0=np.zeros(5))
    k = slice(20 * n_per, None)  # transient gone (slowest pole decays in < 10 ms)
    tx = t[k] + dt  # xs[k] is the position at the end of step k
    ratio = _fundamental(xs[k], tx, f) / _fundamental(cur[k] * e.xs_max / e.imax, tx - dt / 2, f)
    phase = math.degrees(np.angle(ratio))
    assert phase == pytest.approx(-90.0, abs=0.05)
    if order == 2:  # at ωn a 2nd-order low-pass has |H| = 1/(2ζ)
        assert abs(ratio) == pytest.approx(1 / (2 * e.zeta_2nd), rel=2e-3)


def test_second_order_variant_is_its_own_low_pass():
    e = EHSV(order=2, w_2nd=2 * math.pi * 180, zeta_2nd=0.7)
    w = e.w_2nd
    assert _numeric_f90(w * w, [1.0, 2 * 0.7 * w, w * w]) == pytest.approx(180.0, rel=1e-4)
    # a step of the commanded position settles at xSmax·u with the 2nd-order overshoot
    xs, _ = spool_response(e, np.full(20000, 0.5 * e.imax), 1e-6, state0=np.zeros(5))
    over = math.exp(-math.pi * 0.7 / math.sqrt(1 - 0.49))
    assert xs.max() / (0.5 * e.xs_max) - 1 == pytest.approx(over, rel=1e-3)
    assert xs[-1] == pytest.approx(0.5 * e.xs_max, rel=1e-6)


def test_order_must_be_2_or_3():
    with pytest.raises(ParameterError, match=r"ehsv\.order = 2\.5.*must be 2"):
        EHSV(order=2.5)
    EHSV(order=2, w_sp=1e5)  # the 3rd-order stability rule does not apply to the variant


# ---- zero widths: the plain exact update, bit for bit --------------------------------------

def _plain_chain(e: EHSV, cur: np.ndarray, dt: float, st0) -> np.ndarray:
    """The exact ZOH chain without non-idealities, written out in Python (same operation
    order as the bench's update: IEEE arithmetic gives the same bits)."""
    phi, gam = ehsv_discrete(e, dt)
    k_tm, ub, stop = e.tm_gain / e.imax, e.xs_bias / e.xs_max, e.xs_stop
    th, thd, xs = st0
    out = np.empty(cur.size)
    for n, c in enumerate(cur):
        u = k_tm * c + ub
        th, thd, xs = (phi[0, 0] * th + phi[0, 1] * thd + phi[0, 2] * xs + gam[0] * u,
                       phi[1, 0] * th + phi[1, 1] * thd + phi[1, 2] * xs + gam[1] * u,
                       (phi[2, 0] * th + phi[2, 1] * thd + phi[2, 2] * xs + gam[2] * ub)
                       + (gam[2] * k_tm) * c)
        xs = stop if xs > stop else xs
        xs = -stop if xs < -stop else xs
        out[n] = xs
    return out


def test_zero_widths_reproduce_the_plain_exact_update_bit_for_bit():
    e = EHSV(xs_bias=1e-5, tm_gain=0.9)
    rng = np.random.default_rng(1)
    cur = np.repeat(rng.uniform(-1.3, 1.3, 200) * e.imax, 50)  # steps, some into the stops
    xs, _ = spool_response(e, cur, 1e-5)
    st0 = ehsv_rest_state(e, cur[0])[:3]
    assert np.array_equal(xs, _plain_chain(e, cur, 1e-5, st0))


def test_fmu_ehsv_moves_the_spool_bit_for_bit_like_the_bench():
    """The valve FMU's EHSV (current input) and the bench's step give the same bits at a held
    current (within the rated current, which the FMU saturates and the bare EHSV does not),
    into a stop (gain 1.2: xS would reach 1.2 xSmax) and back, and with a hysteresis and a
    threshold (the FMU runs the bench's own step, its whole table)."""
    from servovalve.fmi import _config
    from servovalve.fmi import _runtime as rt

    for extra in ({}, {"hysteresis": 4.0, "threshold": 1.0}):
        sc = default_scenario().updated(ehsv={"xs_bias": 1e-5, "tm_gain": 1.2, **extra})
        e = sc.ehsv
        r = rt.make_runtime(_config("C5q", sc, "valve", "current", None))
        r.set_input("current", 0.0)
        r.initialize(0.0)
        out, t = [], 0.0
        for c in (0.3, 1.0, -0.7):
            r.set_input("current", c * e.imax)
            for _ in range(40):
                r.step(t, 5 * e_dt(sc))
                t += 5 * e_dt(sc)
                out.append(r.spool())
        cur = np.repeat(np.array([0.3, 1.0, -0.7]) * e.imax, 200)
        xs, _ = spool_response(e, cur, e_dt(sc), state0=ehsv_rest_state(e, 0.0))
        assert xs.max() == e.xs_stop  # the stop was reached
        assert xs.min() < 0.0  # and the other side
        assert np.array_equal(np.array(out), xs[4::5]), extra


def e_dt(sc) -> float:
    return sc.numerics.dt


def test_bench_at_zero_widths_runs_the_plain_exact_update_bit_for_bit():
    """The bench's recorded spool position equals the plain chain driven by the bench's own
    recorded current; with a hysteresis width the bench differs."""
    sc = default_scenario().updated(numerics={"t_end": 0.05, "record_dt": 1e-5})
    r = simulate("C5q", sc)
    e = sc.ehsv
    st0 = ehsv_rest_state(e, r.I[0])[:3]
    assert np.array_equal(r.XS[1:], _plain_chain(e, r.I[1:], 1e-5, st0))
    r_h = simulate("C5q", sc.updated(ehsv={"hysteresis": 2.0}))
    assert not np.array_equal(r_h.XS, r.XS)


def test_lanes_equal_single_runs_with_hysteresis_and_threshold():
    from servovalve.batch import simulate_batch

    base = default_scenario().updated(numerics={"t_end": 0.3})
    scs = [base.updated(ehsv={"hysteresis": h, "threshold": t})
           for h, t in ((0.0, 0.0), (3.0, 0.0), (0.0, 1.0), (2.0, 0.5), (5.0, 2.0))]
    b = simulate_batch([("C5q", s) for s in scs], record=("XS", "XJ"), record_dt=5e-5)
    assert b.ok.all()
    for k, s in enumerate(scs):
        r = simulate("C5q", s)
        assert np.array_equal(b.records[k]["XS"], r.XS)
        assert np.array_equal(b.records[k]["XJ"], r.XJ)


# ---- hysteresis and threshold ----------------------------------------------------------------

def _triangle(e: EHSV, dt: float, period: float, cycles: int = 2) -> np.ndarray:
    """±imax triangle starting at −imax: rising on the first half of each period."""
    t = np.arange(int(round(cycles * period / dt))) * dt
    ph = (t / period) % 1.0
    return e.imax * np.where(ph < 0.5, -1 + 4 * ph, 3 - 4 * ph)


def _loop_width(e: EHSV) -> float:
    """Current difference [% imax] of the up and down branches at xS = 0 (second cycle of a
    slow ±100 % triangle)."""
    dt, period = 1e-4, 40.0
    cur = _triangle(e, dt, period)
    xs, _ = spool_response(e, cur, dt, state0=ehsv_rest_state(e, -e.imax))
    n = cur.size // 2  # second cycle: its first half rises, its second half falls
    h = n // 2
    c_up, x_up = cur[n:n + h], xs[n:n + h]
    c_dn, x_dn = cur[n + h:][::-1], xs[n + h:][::-1]
    i_up = np.interp(0.0, x_up, c_up)
    i_dn = np.interp(0.0, x_dn, c_dn)
    return 100.0 * (i_up - i_dn) / e.imax


@settings(max_examples=8, deadline=None)
@given(h=st.floats(0.5, 10.0), t=st.sampled_from([0.0, 0.3, 1.5]))
def test_slow_triangle_shows_a_loop_of_the_set_width(h, t):
    """Loop width = hysteresis + threshold (a dead band is a loop too) + the chain's own lag
    (0.02 % of rated current at this rate, the closed form of the next test). The lag is known to
    2 % (4e-4 % of rated current) and the interpolation of a branch at xS = 0 to a fraction of
    one step's current increment (4e-5 %), so 2e-3 % is a tolerance the physics leaves; a
    width off by 1 % of its value (>= 5e-3 %) fails it."""
    e = EHSV(hysteresis=h, threshold=t)
    lag = 2 * (4 * e.imax / 40.0) * (1 / e.w_sp - 0.5e-4) / e.imax * 100
    assert _loop_width(e) == pytest.approx(h + t + lag, abs=2e-3)


def test_without_hysteresis_or_threshold_the_loop_is_the_chain_lag():
    """Only the chain's delay remains: at low frequency H ≈ 1/(1 + s/ωSP), a delay 1/ωSP, so
    each branch lags by rate·(1/ωSP − dt/2) (xS[k] is read at the end of step k, half a step
    after the held current's midpoint): 0.02 % of rated current at this slow rate."""
    e = EHSV()
    rate = 4 * e.imax / 40.0  # [A/s] of _loop_width's triangle
    lag = 2 * rate * (1 / e.w_sp - 0.5e-4) / e.imax * 100
    assert _loop_width(e) == pytest.approx(lag, rel=0.02)


def _approach_then_reverse(e: EHSV, i0: float, delta: float, dt: float = 1e-5):
    """Ramp up to i0, hold, reverse by delta (down), hold; xS at the end of each hold."""
    ramp = np.linspace(0.0, i0, 5000)
    hold = np.full(20000, i0)
    back = np.linspace(i0, i0 - delta, 2000)
    hold2 = np.full(20000, i0 - delta)
    xs, _ = spool_response(e, np.concatenate([ramp, hold, back, hold2]), dt,
                           state0=np.zeros(5))
    n1 = ramp.size + hold.size
    return xs[n1 - 1], xs[n1:], xs[-1]


@settings(max_examples=15, deadline=None)
@given(thr=st.floats(0.2, 10.0), frac=st.floats(0.05, 0.95), hys=st.sampled_from([0.0, 3.0]))
def test_reversals_smaller_than_the_threshold_do_not_move_the_spool(thr, frac, hys):
    e = EHSV(threshold=thr, hysteresis=hys)
    x_before, after, _ = _approach_then_reverse(e, 0.3 * e.imax, frac * thr / 100 * e.imax)
    assert np.max(np.abs(after - x_before)) <= 1e-9 * e.xs_max


@settings(max_examples=10, deadline=None)
@given(thr=st.floats(0.2, 10.0), over=st.floats(0.2, 2.0))
def test_reversals_beyond_the_threshold_move_the_spool_by_the_excess(thr, over):
    e = EHSV(threshold=thr)
    delta = (1 + over) * thr / 100 * e.imax
    x_before, _, x_end = _approach_then_reverse(e, 0.3 * e.imax, delta)
    moved = (x_before - x_end) / e.xs_max * e.imax  # current equivalent of the motion [A]
    assert moved == pytest.approx(delta - thr / 100 * e.imax, rel=1e-3)


def test_hysteresis_alone_moves_the_spool_at_once_after_a_reversal():
    """Hysteresis adds no threshold: a small reversal moves the spool, at the reduced gain
    1 − HYS_MIX while inside the play."""
    e = EHSV(hysteresis=4.0)
    delta = 0.01 * e.imax  # inside the play (its half-width is 4 % of imax)
    x_before, _, x_end = _approach_then_reverse(e, 0.3 * e.imax, delta)
    moved = (x_before - x_end) / e.xs_max * e.imax
    assert moved == pytest.approx((1 - HYS_MIX) * delta, rel=1e-3)


def test_spool_response_refuses_bad_input():
    e = EHSV()
    with pytest.raises(ParameterError, match="non-finite"):
        spool_response(e, [0.0, math.nan], 1e-5)
    with pytest.raises(ParameterError, match="dt"):
        spool_response(e, [0.0], 0.0)
    with pytest.raises(ParameterError, match="state0"):
        spool_response(e, [0.0], 1e-5, state0=[0.0, 0.0])


def test_state_carries_over_between_calls():
    e = EHSV(hysteresis=2.0, threshold=0.5)
    cur = _triangle(e, 1e-4, 1.0, cycles=1)
    whole, _ = spool_response(e, cur, 1e-4, state0=np.zeros(5))
    a, st_a = spool_response(e, cur[:3000], 1e-4, state0=np.zeros(5))
    b, _ = spool_response(e, cur[3000:], 1e-4, state0=st_a)
    assert np.array_equal(np.concatenate([a, b]), whole)


def test_fault_modes_degrade_hysteresis_and_threshold():
    sc = apply_faults(default_scenario(), {"hysteresis": 3.0, "threshold": 1.0})
    assert (sc.ehsv.hysteresis, sc.ehsv.threshold) == (3.0, 1.0)
