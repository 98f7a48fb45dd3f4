"""The compiled EHA step loop: floats and arrays only (no files, TOML or plotting here).

One step of length dt, from t_n to t_{n+1} (inputs are taken at t_{n+1}, as an implicit scheme
does):

1. profiles Com, FR, PSR at t_{n+1} (moving index, precomputed slopes);
2. controller + servo-amplifier i = sat(GA (Com − XJ_n), ±imax);
3. EHSV advanced exactly (zero-order hold), spool clamped at its end stops;
4. hydraulics and jack, by formulation:

   * **pressure** (linear, A, C1–C3, C5; incompressible): the valve is P12 = clip(α − β QJ, ±Psat)
     with QJ = AJ·DXJ. The counter-reaction makes the velocity stiff (decay rate
     AJ² β/MJ ≈ 3e5 1/s), so DXJ is advanced by backward Euler, solved in closed form on the
     affine/saturated branch; XJ by the trapezoidal rule (second order, halves the dt error).
   * **flow** (C5q): P12 is a state, C_h dP12/dt = Kq xS − Kc P12 − AJ DXJ. Velocity first from the
     old pressure (implicit in the viscous term), then P12 implicitly with the new velocity:
     symplectic Euler for the hydraulic spring-mass oscillator (no artificial damping of the
     ≈ 340 Hz ringing) with an implicit treatment of the valve's own damping Kc/C_h.
   * **hf**: port pressures P1, P2 are states; velocity as for C5q, then each port by a linearly
     implicit backward-Euler update (SPEC §4: the open edges make the ports very stiff).

   Dry friction (Borello) decides stick/slip before the velocity update; ends of travel are
   inelastic stops.
5. recording every ``rec_every`` steps; a non-finite state stops the run with a status code.

Everything a run needs is packed in one float vector ``prm`` (indices below) so that batches are
2-D arrays of runs × parameters.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..valves.c5q import c5q_gains
from ..valves.hf import implicit_port_step
from ..valves.simplified import clip_pressure, pressure_affine
from .friction import friction_force, stop_on_reversal
from .profiles import profile_value

# ---- parameter vector layout -------------------------------------------------------------
PRM_NAMES = (
    "kind", "code", "gp", "gq", "xss", "clk", "pvap",
    "w", "c_r", "cd", "rho", "mu", "re_cr", "lap_s1", "lap_1r", "lap_s2", "lap_2r", "hclk",
    "p_cav", "beta", "pr", "ga", "imax", "xs_stop", "u_bias", "tm_gain",
    "phi00", "phi01", "phi02", "phi10", "phi11", "phi12", "phi20", "phi21", "phi22",
    "gam0", "gam1", "gam2",
    "a1", "a2", "mass", "xj_max", "v0", "cj", "fsj", "fdj", "eta_opp", "eta_aid",
    "dt", "cavitation", "varcap",
)
P = {n: i for i, n in enumerate(PRM_NAMES)}
N_PRM = len(PRM_NAMES)
(KIND, CODE, GP, GQ, XSS, CLK, PVAP, W, CR, CD, RHO, MU, RECR, LS1, L1R, LS2, L2R, HCLK, PCAV,
 BETA, PR, GA, IMAX, XSSTOP, UBIAS, TMGAIN, F00, F01, F02, F10, F11, F12, F20, F21, F22,
 G0, G1, G2, A1, A2, MJ, XJMAX, V0, CJ, FSJ, FDJ, ETAO, ETAA, DT, CAV, VARCAP) = range(N_PRM)

KIND_PRESSURE, KIND_FLOW, KIND_HF = 0, 1, 2

# ---- state vector layout (carried between chunks) ----------------------------------------
STATE_NAMES = ("theta", "theta_dot", "xs", "xj", "dxj", "p12", "p1", "p2",
               "i_com", "i_fr", "i_psr", "qj", "current")
N_STATE = len(STATE_NAMES)
S_TH, S_THD, S_XS, S_XJ, S_V, S_P12, S_P1, S_P2, S_ICOM, S_IFR, S_IPSR, S_QJ, S_CUR = range(N_STATE)

# ---- recorded signals ----------------------------------------------------------------------
SIGNALS = ("t", "com", "fr", "psr", "current", "xs", "xj", "dxj", "p12", "p1", "p2", "qj")
N_SIG = len(SIGNALS)

STATUS_OK, STATUS_NONFINITE = 0, 1


@njit(cache=True)
def run_chunk(prm, tc, vc, sc, tf, vf, sf, tp, vp, sp, state, n0, n1, rec_every, out, row):
    """Advance one run from step ``n0`` to ``n1``, recording into ``out`` from ``row``.

    Parameters
    ----------
    prm : ndarray (N_PRM,)
        Packed parameters (see ``PRM_NAMES``), SI units.
    tc, vc, sc, tf, vf, sf, tp, vp, sp : ndarray
        Breakpoint times [s], values and slopes of the Com [m], FR [N] and PSR [Pa] profiles.
    state : ndarray (N_STATE,)
        State at step ``n0``; updated in place.
    n0, n1 : int
        First and one-past-last step index.
    rec_every : int
        Record every this many steps (a step n is recorded when (n + 1) % rec_every == 0).
    out : ndarray (n_rec, N_SIG)
        Recorded signals.
    row : int
        Next row of ``out`` to write.

    Returns
    -------
    status : int
        ``STATUS_OK`` or ``STATUS_NONFINITE``.
    n_fail : int
        Step at which the state became non-finite (−1 if none).
    row : int
        Next free row.
    """
    kind = int(prm[KIND])
    code = int(prm[CODE])
    gp, gq, xss, clk, pvap = prm[GP], prm[GQ], prm[XSS], prm[CLK], prm[PVAP]
    hfa = (prm[W], prm[CR], prm[CD], prm[RHO], prm[MU], prm[RECR], prm[LS1], prm[L1R],
           prm[LS2], prm[L2R], prm[HCLK], prm[PCAV])
    beta, pr = prm[BETA], prm[PR]
    ga, imax, xs_stop, u_bias, tmk = prm[GA], prm[IMAX], prm[XSSTOP], prm[UBIAS], prm[TMGAIN]
    f00, f01, f02 = prm[F00], prm[F01], prm[F02]
    f10, f11, f12 = prm[F10], prm[F11], prm[F12]
    f20, f21, f22 = prm[F20], prm[F21], prm[F22]
    g0, g1, g2 = prm[G0], prm[G1], prm[G2]
    a1, a2, mj, xj_max, v0 = prm[A1], prm[A2], prm[MJ], prm[XJMAX], prm[V0]
    cj, fsj, fdj, eo, ea = prm[CJ], prm[FSJ], prm[FDJ], prm[ETAO], prm[ETAA]
    dt = prm[DT]
    cav = prm[CAV] != 0.0
    varcap = prm[VARCAP] != 0.0
    aj = 0.5 * (a1 + a2)
    m_dt = mj / dt
    k_tm = tmk / imax

    th, thd, xs = state[S_TH], state[S_THD], state[S_XS]
    xj, v, p12, p1, p2 = state[S_XJ], state[S_V], state[S_P12], state[S_P1], state[S_P2]
    ic, jf, jp = int(state[S_ICOM]), int(state[S_IFR]), int(state[S_IPSR])
    qj, cur = state[S_QJ], state[S_CUR]

    countdown = rec_every - (n0 % rec_every) if n0 % rec_every else rec_every
    status = STATUS_OK
    n_fail = -1
    for n in range(n0, n1):
        t = (n + 1) * dt
        com, ic = profile_value(t, tc, vc, sc, ic)
        fr, jf = profile_value(t, tf, vf, sf, jf)
        psr, jp = profile_value(t, tp, vp, sp, jp)

        # controller + servo-amplifier (uses the measured position of the previous step)
        cur = ga * (com - xj)
        if cur > imax:
            cur = imax
        elif cur < -imax:
            cur = -imax
        u = k_tm * cur + u_bias

        # EHSV, exact ZOH update; spool end stops
        th, thd, xs = (f00 * th + f01 * thd + f02 * xs + g0 * u,
                       f10 * th + f11 * thd + f12 * xs + g1 * u,
                       f20 * th + f21 * thd + f22 * xs + g2 * u)
        if xs > xs_stop:
            xs = xs_stop
        elif xs < -xs_stop:
            xs = -xs_stop

        v_old = v
        if kind == KIND_PRESSURE:
            al, be, ps = pressure_affine(code, xs, psr, gp, gq, xss, clk, pvap)
            p_rest = clip_pressure(al, ps)
            d, ff = friction_force(v, aj * p_rest - fr, fsj, fdj, fr, eo, ea)
            if d == 0.0:
                v = 0.0
            else:
                rhs = m_dt * v - ff - fr
                vn = (rhs + aj * al) / (m_dt + aj * aj * be + cj)
                pn = al - be * aj * vn
                if pn > ps:
                    vn = (rhs + aj * ps) / (m_dt + cj)
                elif pn < -ps:
                    vn = (rhs - aj * ps) / (m_dt + cj)
                v = stop_on_reversal(d, vn)
        else:
            if kind == KIND_FLOW:
                f_act = aj * p12 - fr
            else:
                f_act = a1 * p1 - a2 * p2 - fr
            d, ff = friction_force(v, f_act, fsj, fdj, fr, eo, ea)
            if d == 0.0:
                v = 0.0
            else:
                v = stop_on_reversal(d, (m_dt * v + f_act - ff) / (m_dt + cj))

        xj = xj + 0.5 * dt * (v + v_old)
        if xj > xj_max:
            xj = xj_max
            if v > 0.0:
                v = 0.0
        elif xj < -xj_max:
            xj = -xj_max
            if v < 0.0:
                v = 0.0

        if kind == KIND_PRESSURE:
            qj = aj * v
            p12 = clip_pressure(al - be * qj, ps)
        elif kind == KIND_FLOW:
            kq, kc = c5q_gains(xs, psr, gp, gq, xss, clk, pvap)
            x = xj if varcap else 0.0
            vol1 = v0 + a1 * x
            vol2 = v0 - a2 * x
            ch = vol1 * vol2 / (beta * (vol1 + vol2))
            p12 = (ch * p12 + dt * (kq * xs - aj * v)) / (ch + dt * kc)
            qj = kq * xs - kc * p12
        else:
            x = xj if varcap else 0.0
            p1, p2, qj = implicit_port_step(xs, p1, p2, pr + psr, pr, a1 * v, a2 * v,
                                            v0 + a1 * x, v0 - a2 * x, beta, dt, hfa, cav)
            p12 = p1 - p2

        chk = xs + xj + v + p12 + p1 + p2 + th + thd
        if not math.isfinite(chk):
            status = STATUS_NONFINITE
            n_fail = n
            break

        countdown -= 1
        if countdown == 0:
            countdown = rec_every
            o = out[row]
            o[0] = t
            o[1] = com
            o[2] = fr
            o[3] = psr
            o[4] = cur
            o[5] = xs
            o[6] = xj
            o[7] = v
            o[8] = p12
            o[9] = p1
            o[10] = p2
            o[11] = qj
            row += 1

    state[S_TH], state[S_THD], state[S_XS] = th, thd, xs
    state[S_XJ], state[S_V], state[S_P12], state[S_P1], state[S_P2] = xj, v, p12, p1, p2
    state[S_ICOM], state[S_IFR], state[S_IPSR] = ic, jf, jp
    state[S_QJ], state[S_CUR] = qj, cur
    return status, n_fail, row


@njit(cache=True, parallel=True)
def run_batch(prm2, tc, vc, sc, tf, vf, sf, tp, vp, sp, states, n_steps, rec_every, outs,
              status):
    """Run many parameter sets (rows of ``prm2``) on the same profiles, in parallel.

    ``states`` (n_runs, N_STATE) are updated in place; ``outs`` (n_runs, n_rec, N_SIG) recorded;
    ``status`` (n_runs, 2) receives (status, n_fail). Each run is computed by exactly the same
    code path as a single run, so the results are bit-identical to N single runs.
    """
    for k in prange(prm2.shape[0]):
        st, nf, _ = run_chunk(prm2[k], tc, vc, sc, tf, vf, sf, tp, vp, sp, states[k], 0,
                              n_steps, rec_every, outs[k], 1)
        status[k, 0] = st
        status[k, 1] = nf


def empty_state() -> np.ndarray:
    return np.zeros(N_STATE)
