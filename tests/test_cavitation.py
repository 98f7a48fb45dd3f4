"""Mass-conserving (void) cavitation of the port-pressure models against the chamber balance.

The reference is the backward-Euler balance of each chamber over a step, recomputed here from the
edge law (``valves.hf.edge_flow_g``) and the recorded states, not from the formulation's code:

    V_n/β·(P' − P) − (Vv' − Vv) = Δt·(Q_valve(P') − A·v' − CLk·P12'),

with the valve flow linearised about the start of the step (the default, linearly implicit
scheme). Summed over a run through the paper's supply dip, where chamber 2 cavitates, the
integrated net inflow must equal the change of oil volume (compressed liquid plus void) to
rounding; clipping the pressure instead creates oil and fails the same balance.
"""

from __future__ import annotations

import numpy as np
import pytest

from servovalve.bench import layout as LY
from servovalve.bench import run as R
from servovalve.bench.kernel import N_STATS, chunk_entry
from servovalve.bench.scenario import default_scenario
from servovalve.valves import hf as H
from servovalve.valves.registry import get_model

N0, N1 = 34_000, 50_000  # steps 0.34 s .. 0.50 s: the dip (0.35-0.45 s) and the recovery


def _balance(void: bool, clk: float, floor: float | None = None):
    """Per-step (net inflow volume, change of oil volume, void volumes) of both chambers."""
    fluid = {} if floor is None else {"p_cav": floor}
    sc = default_scenario().updated(numerics={"cavitation_void": void, "t_end": N1 * 1e-5},
                                    hf={"clk": clk}, fluid=fluid)
    m = get_model("HF")
    valve = R.run_valve(m, sc)
    prm = R.pack(m, sc, valve)
    run = chunk_entry(int(prm[LY.I.kind]), prm)
    st = R.initial_state(m, sc, valve)
    profs = R.profile_arrays(sc)
    stats = np.zeros(N_STATS)
    out = np.empty((1, LY.N_SIG))
    run(prm, *profs, st, 0, N0, 10**9, out, 0, stats)
    g, fl, j = sc.hf, sc.fluid, sc.jack
    args = (g.w, g.c_r, g.cd, fl.rho, fl.mu, fl.re_cr)
    dt, beta, pr = sc.numerics.dt, fl.beta, sc.supply.pr
    inflow = np.zeros((N1 - N0, 2))
    stored = np.zeros((N1 - N0, 2))
    voids = np.zeros((N1 - N0, 2))
    for k, n in enumerate(range(N0, N1)):
        p1, p2, vv1, vv2 = (st[LY.S.z0], st[LY.S.z1], st[LY.S.z2], st[LY.S.z3])
        xj = st[LY.S.xj]
        run(prm, *profs, st, n, n + 1, 1, out, 0, stats)
        assert stats[0] == 0
        xs, v, psr = st[LY.S.xs], st[LY.S.dxj], out[0, LY.G.psr]
        q1, q2, q3, q4 = np.array([
            H.edge_flow_g(xs - g.lap_s1, pr + psr - p1, *args),
            H.edge_flow_g(-xs - g.lap_1r, p1 - pr, *args),
            H.edge_flow_g(-xs - g.lap_s2, pr + psr - p2, *args),
            H.edge_flow_g(xs - g.lap_2r, p2 - pr, *args)])
        n1, n2 = st[LY.S.z0], st[LY.S.z1]
        # valve flows linearised about the start of the step, at the new pressures
        qv1 = q1[0] - q2[0] - (q1[1] + q2[1]) * (n1 - p1)
        qv2 = q3[0] - q4[0] - (q3[1] + q4[1]) * (n2 - p2)
        leak = clk * (n1 - n2)
        inflow[k] = dt * (qv1 - j.a1 * v - leak), dt * (qv2 + j.a2 * v + leak)
        v1, v2 = j.v0 + j.a1 * xj, j.v0 - j.a2 * xj
        stored[k] = (v1 / beta * (n1 - p1) - (st[LY.S.z2] - vv1),
                     v2 / beta * (n2 - p2) - (st[LY.S.z3] - vv2))
        voids[k] = st[LY.S.z2], st[LY.S.z3]
    return inflow, stored, voids


@pytest.mark.parametrize("clk, floor", [(0.0, None), (1e-11, None), (0.0, -101325.0),
                                        (1e-11, -2e4)])
def test_void_model_conserves_the_oil_volume(clk, floor):
    # the default floor (Pvap - 101325 Pa), absolute zero, and a floor closer to ambient
    inflow, stored, voids = _balance(True, clk, floor)
    assert voids[:, 1].max() > 1e-6  # chamber 2 really cavitates: a void of over 1 cm^3
    assert voids[-1].max() == 0.0  # and is refilled after the dip
    scale = np.abs(inflow).sum(axis=0)
    err = np.abs(np.cumsum(inflow - stored, axis=0)).max(axis=0)
    assert np.all(err <= 1e-9 * scale), (err, scale)


def test_clipping_creates_oil():
    inflow, stored, voids = _balance(False, 0.0)
    assert voids.max() == 0.0
    created = (stored - inflow).sum(axis=0)[1]  # oil the clip put into chamber 2 [m^3]
    assert created > 1e-6
    assert created > 1e3 * 1e-9 * np.abs(inflow).sum(axis=0)[1]


def test_void_changes_the_recovery_not_the_run_before_the_dip():
    sc = default_scenario().updated(numerics={"t_end": 0.5})
    void = R.simulate("HF", sc)
    clip = R.simulate("HF", sc.updated(numerics={"cavitation_void": False}))
    before = void.t < 0.35
    assert np.max(np.abs(void["XJ"][before] - clip["XJ"][before])) < 1e-9
    # the void keeps chamber 2 at the floor until the returning piston has collapsed it, so the
    # jack recovers against less back-pressure than with the oil the clip created
    i = np.searchsorted(void.t, 0.465)
    assert void["XJ"][i] - clip["XJ"][i] > 2e-4


# ---- one port step: complementarity and the exact balance, over random states ----------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from servovalve.formulations import ports as P  # noqa: E402


def _consts():
    sc = default_scenario()
    m = get_model("HF")
    return tuple(float(x) for x in R.pack(m, sc, R.run_valve(m, sc))), sc


_C, _SC = _consts()
_PC = _SC.fluid.p_cav
_chamber = st.one_of(
    st.tuples(st.floats(_PC, 3e7), st.just(0.0)),  # liquid, any pressure above the floor
    st.tuples(st.just(_PC), st.floats(1e-12, 2e-6)))  # a void at the floor


@settings(max_examples=300, deadline=None)
@given(ch1=_chamber, ch2=_chamber, f1=st.floats(-3e-4, 3e-4), f2=st.floats(-3e-4, 3e-4),
       g1=st.floats(1e-14, 1e-7), g2=st.floats(1e-14, 1e-7), s1=st.floats(0.5, 1e7),
       s2=st.floats(0.5, 1e7), clk=st.sampled_from([0.0, 1e-11, 1e-8]),
       v=st.floats(-0.5, 0.5), xj=st.floats(-0.045, 0.045))
def test_port_step_is_complementary_and_conserves_mass(ch1, ch2, f1, f2, g1, g2, s1, s2, clk,
                                                       v, xj):
    """Either liquid above the floor with no void, or at the floor with a void >= 0, and
    V/β·(P' − P) − (Vv' − Vv) = Δt·(net inflow at P') in each chamber, whatever the speed."""
    z = (ch1[0], ch2[0], ch1[1], ch2[1])
    _a, _b, _d, _lo, _hi, aux = P.linearize(_C, clk, f1, g1 * s1, s1, f2, g2 * s2, s2, xj, z, z,
                                            v)
    p1, p2, vv1, vv2 = P.update(_C, aux, v)
    j, dt, beta = _SC.jack, _SC.numerics.dt, _SC.fluid.beta
    for p, vv in ((p1, vv1), (p2, vv2)):
        assert vv >= 0.0 and p >= _PC - 1e-9 * abs(_PC)
        assert vv == 0.0 or p == _PC
    leak = clk * (p1 - p2)
    flows = ((f1 - g1 * (p1 - z[0]) - leak - j.a1 * v) * dt,
             (f2 - g2 * (p2 - z[1]) + leak + j.a2 * v) * dt)
    vols = (j.v0 + j.a1 * xj, j.v0 - j.a2 * xj)
    for k, (p, vv) in enumerate(((p1, vv1), (p2, vv2))):
        stored = vols[k] / beta * (p - z[k]) - (vv - z[2 + k])
        terms = (abs(vols[k] / beta * p) + abs(vols[k] / beta * z[k]) + vv + z[2 + k]
                 + dt * (abs(f1) + abs(f2) + g1 * abs(p1 - z[0]) + g2 * abs(p2 - z[1])
                         + abs(leak) + (j.a1 + j.a2) * abs(v)))
        assert abs(stored - flows[k]) <= 1e-9 * terms, (k, stored, flows[k])
