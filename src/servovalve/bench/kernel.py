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

The physics of one step exists once, in :func:`_step` (inlined into its callers, so it costs no
call). Two loops drive it:

* :func:`run_chunk` — one run, state in registers (``simulate``);
* :func:`run_lanes` — a batch: runs advance side by side in blocks of ``LANES`` lanes sharing the
  same profiles, step count and dt. A block keeps its parameters, states and per-step signals in
  one flat work array laid out lane-fastest with compile-time offsets, so the loop over lanes has
  constant strides and no possible aliasing; LLVM can then vectorise it (no fastmath: IEEE
  add/mul/div/sqrt give the same bits in SIMD, so every lane equals the single run bit for bit).
  The model kind is a literal at each lane-loop call site, so the branches of the other
  formulations fold away. Features are accumulated on the fly (see :data:`FEATURE_OPS`) and
  decimated signals recorded only if asked.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..valves.c5q import c5q_capacity_step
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


# ---- constants of one run as seen by the step: packed parameters + three derived values -------
AJ_, MDT_, KTM_ = N_PRM, N_PRM + 1, N_PRM + 2
N_CONST = N_PRM + 3


@njit(cache=True, inline="always")
def _derived(prm):
    """Per-run constants derived from ``prm``: AJ [m^2], MJ/dt [kg/s], tm_gain/imax [1/A]."""
    return 0.5 * (prm[A1] + prm[A2]), prm[MJ] / prm[DT], prm[TMGAIN] / prm[IMAX]


@njit(cache=True, inline="always")
def _consts(w, k, s):
    """Read the constants of one run from ``w[idx * s + k]`` (single run: k = 0, s = 1; lane k
    of a block: s = LANES). Returns the tuple that :func:`_step` takes."""
    hfa = (w[W * s + k], w[CR * s + k], w[CD * s + k], w[RHO * s + k], w[MU * s + k],
           w[RECR * s + k], w[LS1 * s + k], w[L1R * s + k], w[LS2 * s + k], w[L2R * s + k],
           w[HCLK * s + k], w[PCAV * s + k])
    return (w[CODE * s + k], w[GP * s + k], w[GQ * s + k], w[XSS * s + k], w[CLK * s + k],
            w[PVAP * s + k], hfa, w[BETA * s + k], w[PR * s + k], w[GA * s + k],
            w[IMAX * s + k], w[XSSTOP * s + k], w[UBIAS * s + k], w[KTM_ * s + k],
            w[F00 * s + k], w[F01 * s + k], w[F02 * s + k], w[F10 * s + k], w[F11 * s + k],
            w[F12 * s + k], w[F20 * s + k], w[F21 * s + k], w[F22 * s + k],
            w[G0 * s + k], w[G1 * s + k], w[G2 * s + k],
            w[A1 * s + k], w[A2 * s + k], w[AJ_ * s + k], w[MDT_ * s + k], w[XJMAX * s + k],
            w[V0 * s + k], w[CJ * s + k], w[FSJ * s + k], w[FDJ * s + k], w[ETAO * s + k],
            w[ETAA * s + k], w[DT * s + k], w[CAV * s + k] != 0.0, w[VARCAP * s + k] != 0.0)


@njit(cache=True, inline="always")
def _step(kind, c, com, fr, psr, th, thd, xs, xj, v, p12, p1, p2):
    """The physics of one step t_n -> t_{n+1} (see the module docstring); inputs at t_{n+1}.

    Returns the new (theta, theta_dot, xs, xj, dxj, p12, p1, p2, qj, current).
    """
    (code, gp, gq, xss, clk, pvap, hfa, beta, pr, ga, imax, xs_stop, u_bias, k_tm,
     f00, f01, f02, f10, f11, f12, f20, f21, f22, g0, g1, g2,
     a1, a2, aj, m_dt, xj_max, v0, cj, fsj, fdj, eo, ea, dt, cav, varcap) = c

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
    al = 0.0
    be = 0.0
    ps = 0.0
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
        x = xj if varcap else 0.0
        p12, qj = c5q_capacity_step(xs, p12, psr, aj * v, v0 + a1 * x, v0 - a2 * x, beta, dt,
                                    gp, gq, xss, clk, pvap)
    else:
        x = xj if varcap else 0.0
        p1, p2, qj = implicit_port_step(xs, p1, p2, pr + psr, pr, a1 * v, a2 * v,
                                        v0 + a1 * x, v0 - a2 * x, beta, dt, hfa, cav)
        p12 = p1 - p2
    return th, thd, xs, xj, v, p12, p1, p2, qj, cur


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
    cw = np.empty(N_CONST)
    cw[:N_PRM] = prm
    cw[AJ_], cw[MDT_], cw[KTM_] = _derived(prm)
    c = _consts(cw, 0, 1)
    dt = prm[DT]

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

        th, thd, xs, xj, v, p12, p1, p2, qj, cur = _step(kind, c, com, fr, psr, th, thd, xs,
                                                         xj, v, p12, p1, p2)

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


def empty_state() -> np.ndarray:
    return np.zeros(N_STATE)


# ============================================================================================
# Lane-batched kernel
# ============================================================================================

#: Runs advanced side by side in one block. 16 fills two 512-bit or four 256-bit registers per
#: operation and keeps a block's work array (~1 000 doubles) in L1.
LANES = 16

# signals of a batch (rows of the per-step signal block); "err" is the tracking error Com - XJ
BATCH_SIGNALS = ("com", "fr", "psr", "current", "xs", "xj", "dxj", "p12", "p1", "p2", "qj",
                 "err")
N_BSIG = len(BATCH_SIGNALS)
(B_COM, B_FR, B_PSR, B_CUR, B_XS, B_XJ, B_DXJ, B_P12, B_P1, B_P2, B_QJ,
 B_ERR) = range(N_BSIG)

# per-lane states kept in the work array (the profile indices are shared by the block)
_LS = ("theta", "theta_dot", "xs", "xj", "dxj", "p12", "p1", "p2", "qj", "current", "n_fail")
N_LS = len(_LS)

# work-array layout, every row LANES long: constants | lane states | signals
_OFF_C = 0
_OFF_S = N_CONST * LANES
_OFF_B = _OFF_S + N_LS * LANES
_W_SIZE = _OFF_B + N_BSIG * LANES

#: On-the-fly feature accumulators: op code -> name. Each runs over a window [m0, m1) of steps
#: (step n is the sample at t = (n + 1) dt) and reduces one batch signal x:
#: sumsq: sum x^2 (in step order, as ``numpy.cumsum`` does), sum: sum x, maxabs: max |x|,
#: max, min, first: x at step m0, last: x at step m1 - 1, lastout: last step with |x| > band
#: (-1 if none).
FEATURE_OPS = ("sumsq", "sum", "maxabs", "max", "min", "first", "last", "lastout")
(OP_SUMSQ, OP_SUM, OP_MAXABS, OP_MAX, OP_MIN, OP_FIRST, OP_LAST, OP_LASTOUT) = range(
    len(FEATURE_OPS))


@njit(cache=True, inline="always")
def _lane(kind, w, k, com, fr, psr, n):
    """Advance lane ``k`` of a block's work array ``w`` by one step (step index ``n``)."""
    s = LANES
    c = _consts(w, k, s)
    o = _OFF_S + k
    th, thd, xs = w[o], w[o + s], w[o + 2 * s]
    xj, v, p12 = w[o + 3 * s], w[o + 4 * s], w[o + 5 * s]
    p1, p2 = w[o + 6 * s], w[o + 7 * s]
    th, thd, xs, xj, v, p12, p1, p2, qj, cur = _step(kind, c, com, fr, psr, th, thd, xs, xj, v,
                                                     p12, p1, p2)
    chk = xs + xj + v + p12 + p1 + p2 + th + thd
    nf = w[o + 10 * s]
    w[o + 10 * s] = n if (nf < 0.0 and not math.isfinite(chk)) else nf
    w[o], w[o + s], w[o + 2 * s] = th, thd, xs
    w[o + 3 * s], w[o + 4 * s], w[o + 5 * s] = xj, v, p12
    w[o + 6 * s], w[o + 7 * s], w[o + 8 * s], w[o + 9 * s] = p1, p2, qj, cur
    b = _OFF_B + k
    w[b + B_COM * s] = com
    w[b + B_FR * s] = fr
    w[b + B_PSR * s] = psr
    w[b + B_CUR * s] = cur
    w[b + B_XS * s] = xs
    w[b + B_XJ * s] = xj
    w[b + B_DXJ * s] = v
    w[b + B_P12 * s] = p12
    w[b + B_P1 * s] = p1
    w[b + B_P2 * s] = p2
    w[b + B_QJ * s] = qj
    w[b + B_ERR * s] = com - xj


@njit(cache=True, error_model="numpy")
def _run_block(kind, nl, prm2, r0, r1, tc, vc, sc, tf, vf, sf, tp, vp, sp, states, n_steps,
               rec_every, rec_sel, rec, fspec, fband, facc, status):
    """Runs ``r0 .. r1-1`` (at most LANES) side by side; see :func:`run_lanes`.

    ``nl`` (= LANES, fewer in a partial block) is the lane-loop trip count, passed at run time
    on purpose: with a constant
    trip count LLVM unrolls the lane loop fully before its loop vectoriser runs, and the SLP
    vectoriser cannot if-convert the step's branches; the layout stride stays the constant
    LANES, so every lane access has a constant offset and provably no overlap.
    """
    s = LANES
    nk = r1 - r0
    # a partial block only computes its nk lanes (the trip count is run-time anyway)
    nl = min(nl, nk)
    w = np.empty(_W_SIZE)
    for k in range(s):
        r = min(r0 + k, r1 - 1)  # unused lanes hold copies of the last run (never advanced)
        p = prm2[r]
        for i in range(N_PRM):
            w[_OFF_C + i * s + k] = p[i]
        aj, m_dt, k_tm = _derived(p)
        w[_OFF_C + AJ_ * s + k] = aj
        w[_OFF_C + MDT_ * s + k] = m_dt
        w[_OFF_C + KTM_ * s + k] = k_tm
        st = states[r]
        o = _OFF_S + k
        w[o] = st[S_TH]
        w[o + s] = st[S_THD]
        w[o + 2 * s] = st[S_XS]
        w[o + 3 * s] = st[S_XJ]
        w[o + 4 * s] = st[S_V]
        w[o + 5 * s] = st[S_P12]
        w[o + 6 * s] = st[S_P1]
        w[o + 7 * s] = st[S_P2]
        w[o + 8 * s] = st[S_QJ]
        w[o + 9 * s] = st[S_CUR]
        w[o + 10 * s] = -1.0
    nfeat = fspec.shape[0]
    acc = np.empty((nfeat, s))
    for f in range(nfeat):
        op = fspec[f, 1]
        a0 = 0.0
        if op == OP_MAXABS:
            a0 = 0.0
        elif op == OP_MAX:
            a0 = -math.inf
        elif op == OP_MIN:
            a0 = math.inf
        elif op == OP_FIRST or op == OP_LAST:
            a0 = math.nan
        elif op == OP_LASTOUT:
            a0 = -1.0
        for k in range(s):
            acc[f, k] = a0
    nsel = rec_sel.shape[0]
    dt = prm2[r0, DT]
    ic, jf, jp = int(states[r0, S_ICOM]), int(states[r0, S_IFR]), int(states[r0, S_IPSR])
    row = 1
    countdown = rec_every
    for n in range(n_steps):
        t = (n + 1) * dt
        com, ic = profile_value(t, tc, vc, sc, ic)
        fr, jf = profile_value(t, tf, vf, sf, jf)
        psr, jp = profile_value(t, tp, vp, sp, jp)
        # the kind is a literal at each call site: the other formulations' branches fold away
        if kind == KIND_FLOW:
            for k in range(nl):
                _lane(KIND_FLOW, w, k, com, fr, psr, n)
        elif kind == KIND_HF:
            for k in range(nl):
                _lane(KIND_HF, w, k, com, fr, psr, n)
        else:
            for k in range(nl):
                _lane(KIND_PRESSURE, w, k, com, fr, psr, n)

        for f in range(nfeat):
            if n < fspec[f, 2] or n >= fspec[f, 3]:
                continue
            op = fspec[f, 1]
            b = _OFF_B + fspec[f, 0] * s
            a = acc[f]
            if op == OP_SUMSQ:
                for k in range(nl):
                    x = w[b + k]
                    a[k] += x * x
            elif op == OP_SUM:
                for k in range(nl):
                    a[k] += w[b + k]
            elif op == OP_MAXABS:
                for k in range(nl):
                    x = abs(w[b + k])
                    a[k] = x if x > a[k] else a[k]
            elif op == OP_MAX:
                for k in range(nl):
                    x = w[b + k]
                    a[k] = x if x > a[k] else a[k]
            elif op == OP_MIN:
                for k in range(nl):
                    x = w[b + k]
                    a[k] = x if x < a[k] else a[k]
            elif op == OP_FIRST:
                if n == fspec[f, 2]:
                    for k in range(nl):
                        a[k] = w[b + k]
            elif op == OP_LAST:
                if n == fspec[f, 3] - 1:
                    for k in range(nl):
                        a[k] = w[b + k]
            else:  # OP_LASTOUT
                band = fband[f]
                for k in range(nl):
                    a[k] = n if abs(w[b + k]) > band else a[k]

        countdown -= 1
        if countdown == 0:
            countdown = rec_every
            if nsel > 0 and row < rec.shape[1]:
                for j in range(nsel):
                    b = _OFF_B + rec_sel[j] * s
                    for k in range(nk):
                        rec[r0 + k, row, j] = w[b + k]
            row += 1

    for k in range(nk):
        r = r0 + k
        st = states[r]
        o = _OFF_S + k
        st[S_TH] = w[o]
        st[S_THD] = w[o + s]
        st[S_XS] = w[o + 2 * s]
        st[S_XJ] = w[o + 3 * s]
        st[S_V] = w[o + 4 * s]
        st[S_P12] = w[o + 5 * s]
        st[S_P1] = w[o + 6 * s]
        st[S_P2] = w[o + 7 * s]
        st[S_QJ] = w[o + 8 * s]
        st[S_CUR] = w[o + 9 * s]
        st[S_ICOM], st[S_IFR], st[S_IPSR] = ic, jf, jp
        nf = w[o + 10 * s]
        status[r, 0] = STATUS_OK if nf < 0.0 else STATUS_NONFINITE
        status[r, 1] = int(nf)
        for f in range(nfeat):
            facc[r, f] = acc[f, k]


@njit(cache=True, parallel=True, nogil=True)
def run_lanes(kind, lanes, prm2, tc, vc, sc, tf, vf, sf, tp, vp, sp, states, n_steps,
              rec_every, rec_sel, rec, fspec, fband, facc, status):
    """Run a batch of runs of one formulation in lanes of ``LANES``, blocks in parallel.

    Every run of the batch shares the profiles, ``n_steps``, ``rec_every`` and dt (the caller
    groups runs accordingly) and starts at step 0 with profile indices 0; the parameters (rows
    of ``prm2``, ``kernel.PRM_NAMES`` layout, including the pressure-model code) differ freely.

    Parameters
    ----------
    kind : int
        ``KIND_PRESSURE``, ``KIND_FLOW`` or ``KIND_HF``; every row of ``prm2`` must have it.
    lanes : int
        Must equal ``LANES`` (a run-time value on purpose, see :func:`_run_block`).
    prm2 : ndarray (n_runs, N_PRM)
        Packed parameters, SI units.
    tc, vc, sc, tf, vf, sf, tp, vp, sp : ndarray
        Profiles, as for :func:`run_chunk`.
    states : ndarray (n_runs, N_STATE)
        Initial states; updated in place to the final states.
    n_steps, rec_every : int
        Steps to run; record every ``rec_every`` steps (row 0 is the caller's initial row).
    rec_sel : ndarray of int64 (n_sel,)
        Batch-signal rows (``BATCH_SIGNALS`` indices) to record; may be empty.
    rec : ndarray (n_runs, n_rec, n_sel)
        Decimated record, rows 1.. written here.
    fspec : ndarray of int64 (n_feat, 4)
        Accumulators: (signal row, op code, first step m0, end step m1) each.
    fband : ndarray (n_feat,)
        Band of ``lastout`` accumulators (unused otherwise), in the signal's unit.
    facc : ndarray (n_runs, n_feat)
        Raw accumulator values on return.
    status : ndarray of int64 (n_runs, 2)
        (status, n_fail) per run; n_fail is the first step whose state was non-finite.
    """
    if lanes != LANES:
        raise ValueError("run_lanes: lanes must equal kernel.LANES")
    n_runs = prm2.shape[0]
    n_blocks = (n_runs + LANES - 1) // LANES
    for bk in prange(n_blocks):
        r0 = bk * LANES
        r1 = min(n_runs, r0 + LANES)
        _run_block(kind, lanes, prm2, r0, r1, tc, vc, sc, tf, vf, sf, tp, vp, sp, states, n_steps,
                   rec_every, rec_sel, rec, fspec, fband, facc, status)
