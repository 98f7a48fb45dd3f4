"""The compiled EHA step loops: floats and arrays only (no files, TOML or plotting here).

One step of length dt, from t_n to t_{n+1}, inputs taken at t_{n+1}:

1. profiles Com, FR, PSR at t_{n+1} (moving index, precomputed slopes);
2. controller + servo-amplifier i = sat(GA (Com − XJ_n), ±imax), through the torque-motor
   coil's exact update when it is on (:mod:`~servovalve.bench.coil`);
3. EHSV advanced exactly over the step (zero-order hold on i), spool clamped at its stops
   (:func:`~servovalve.bench.ehsv.ehsv_step`, shared with ``spool_response``);
4. hydraulics and jack speed **together, implicitly** (backward Euler, L-stable): the
   formulation gives the hydraulic force at t_{n+1} as clip((a − b·v')/d, lo, hi), the jack update
   (:func:`~servovalve.bench.jack.jack_speed`, dry friction as a set-valued force) solves for v',
   and the formulation then updates its own states with v' (:mod:`servovalve.formulations`). An
   iterated scheme (HF Newton) repeats the pair until its residual is below tolerance;
5. XJ by the trapezoidal rule on the speed, inelastic end stops (a speed into a stop is zeroed
   before the formulation updates its states, so the valve sees the jack held);
6. a divergence guard: a non-finite state, a pressure beyond ``p_abs`` or a speed beyond
   ``v_abs`` (see :func:`~servovalve.bench.run.guard_limits`), or a step in which the jack
   travels more than a tenth of its stroke (the step cannot resolve the motion) stops the run at
   that step with a status code; unconverged steps of an iterated scheme are counted and their
   worst residual kept.

The physics of a step exists once, in :func:`_step`; two loops drive it: :func:`run_chunk` (one
run, its constants in registers) and :func:`run_lanes` (a batch: ``LANES`` runs side by side in a
lane-fastest work array whose offsets are derived from :mod:`.layout`, so the lane loop has
constant strides and LLVM vectorises it; IEEE operations give the same bits in SIMD, so every lane
equals the single run bit for bit). The formulation code ``kind`` is a compile-time literal in
both, so each formulation gets its own specialised machine code.

Order of accuracy: first order in dt (backward Euler for the stiff speed and pressures, the
controller reading XJ_n, zero-order hold on the current). Measured convergence: docs/bench.md.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import literally

from .._branch import rare
from .._jit import njit, prange, variant
from ..formulations import dispatch as F
from . import layout as LY
from .coil import coil_current
from .ehsv import ehsv_step
from .jack import jack_speed_for
from .layout import (
    BATCH_SIGNALS,
    LANES,
    N_PRM,
    N_SIG,
    N_STATE,
    N_STATS,
    OFF_B,
    OFF_C,
    OFF_S,
    SIGNALS,
    STATES,
    STATS,
    W_SIZE,
    B,
    I,
    L,
    S,
    T,
    consts,
    prm,
)
from .profiles import profile_value

__all__ = ["run_chunk", "run_lanes", "empty_state", "LANES", "STATUS_OK", "STATUS_NONFINITE",
           "STATUS_DIVERGED", "STATUS_NAMES", "BATCH_SIGNALS", "B", "FEATURE_OPS", "N_STATS",
           "SIGNALS", "N_SIG", "STATES", "N_STATE", "N_PRM", "RUN_CHUNK", "RUN_LANES",
           "RUN_LANES_PLAIN", "RUN_CHUNK_PLAIN", "chunk_entry", "lanes_entry", "block_lanes",
           "FAST_MATH", "chunk_entry_for"]

STATUS_OK, STATUS_NONFINITE, STATUS_DIVERGED, STATUS_UNRESOLVED = 0, 1, 2, 3
STATUS_NAMES = ("ok", "non-finite state", "diverged (absurd state)",
                "step too coarse (the jack moved more than a tenth of its stroke in one step)")
#: Largest jack travel in one step, as a fraction of the stroke 2·XJmax, of a resolved run.
MAX_STEP_TRAVEL = 0.1


@njit(cache=True, inline="always")
def _step(kind, c, com, fr, psr, s, plays):
    """The physics of one step t_n -> t_{n+1} (see the module docstring); inputs at t_{n+1}.

    ``s`` is the step state at t_n (:data:`~.layout.StepState`, fields by name). Returns (the
    step state at t_{n+1}, the residual of the step).
    """
    xj, v = s.xj, s.dxj
    # controller + servo-amplifier (uses the measured position of the previous step)
    cur = prm(c, "ga") * (com - xj)
    imax = prm(c, "imax")
    # selects written so that a NaN propagates (it must reach the divergence guard); rare():
    # a single run branches, predicted unsaturated
    cur = rare(cur > imax, imax, cur)
    cur = rare(cur < -imax, -imax, cur)
    cur = coil_current(plays, c, cur, s.current)  # the coil's lag, when it is on

    # EHSV (threshold, hysteresis, exact update over the step, spool end stops): written once
    th, thd, xs, ih, it = ehsv_step(c, cur, s.theta, s.theta_dot, s.xs, s.i_hys, s.i_thr, plays)

    # hydraulics and jack speed, implicitly together
    z = LY.slots(s)
    zi = z
    zl = LY.line_slots(s)
    zln = zl
    pj1 = pj2 = 0.0
    vn = v
    vr = v
    p12 = p1 = p2 = qj = res = 0.0
    tol = F.tolerance(kind, c, psr)
    xmax = prm(c, "xj_max")
    hdt = 0.5 * prm(c, "dt")
    xjv = xj + hdt * v  # trapezoidal rule, the known half first (off the dependency chain)
    xn = xj
    for _it in range(F.maxit(kind)):
        an, bn, d, lo, hi, aux = F.linearize(kind, c, xs, psr, xj, z, zi, vn, zl)
        vr = jack_speed_for(c, v, an, bn, d, lo, hi, fr, prm(c, "m_dt"), prm(c, "inv_den"),
                            prm(c, "den"), prm(c, "fsj"), prm(c, "fdj"), prm(c, "lf_opp"),
                            prm(c, "lf_aid"), F.saturates(kind))
        # an inelastic end stop holds the jack: a step that reaches it ends there at rest, so
        # the valve and the chambers see v' = 0 (the speed the jack really has)
        xn = xjv + hdt * vr
        vn = rare(((xn > xmax) & (vr > 0.0)) | ((xn < -xmax) & (vr < 0.0)), 0.0, vr)
        zi, p12, p1, p2, qj, res, zln, pj1, pj2 = F.finish(kind, c, aux, vn, xs, psr, xj, z, zi,
                                                           zl)
        if res <= tol:
            break

    xj = xn
    # inelastic end stops, as selects (the batch lane loop vectorises; a single run branches,
    # predicted off the stops)
    vn = rare(xj > xmax, vn if vn < 0.0 else 0.0, vn)
    vn = rare(xj < -xmax, vn if vn > 0.0 else 0.0, vn)
    xj = rare(xj > xmax, xmax, xj)
    xj = rare(xj < -xmax, -xmax, xj)
    return LY.step_state(theta=th, theta_dot=thd, xs=xs, xj=xj, dxj=vn, z=zi, p12=p12, p1=p1,
                         p2=p2, qj=qj, current=cur, i_hys=ih, i_thr=it, zl=zln, pj1=pj1,
                         pj2=pj2), res


@njit(cache=True, inline="always")
def _health(c, s, dxj):
    """STATUS_OK, or why the step state ``s`` is not one a valid run can reach (``dxj``: the
    step's travel [m])."""
    th, thd, xs, xj, v = s.theta, s.theta_dot, s.xs, s.xj, s.dxj
    p12, p1, p2, pj1, pj2 = s.p12, s.p1, s.p2, s.pj1, s.pj2
    pa = prm(c, "p_abs")
    # the chambers' pressures PJ1, PJ2 are P1, P2 without lines
    good = (abs(th + thd + xs + xj) < 1e300) & (abs(v) < prm(c, "v_abs")) & (
        abs(p12) < pa) & (abs(p1) < pa) & (abs(p2) < pa) & (abs(pj1) < pa) & (abs(pj2) < pa)
    finite = abs(th + thd + xs + xj + v + p12 + p1 + p2 + pj1 + pj2) < math.inf
    resolved = abs(dxj) <= MAX_STEP_TRAVEL * 2.0 * prm(c, "xj_max")
    return (STATUS_OK if resolved else STATUS_UNRESOLVED) if good else (
        STATUS_DIVERGED if finite else STATUS_NONFINITE)


# numpy's error model, as the batch kernel's, so that both loops treat every division alike: a
# division by zero gives inf or NaN, which the divergence guard reports as a failed run (with
# validated parameters no denominator of the step can vanish).
@njit(cache=True, error_model="numpy")
def run_chunk(kind, plays, prm_vec, tc, vc, sc, tf, vf, sf, tp, vp, sp, state, n0, n1, rec_every,
              out, row, stats):
    """Advance one run from step ``n0`` to ``n1``, recording into ``out`` from ``row``.

    Parameters
    ----------
    kind : int
        Formulation kernel code (must equal ``prm_vec[I.kind]``; a compile-time literal).
    plays : int
        1: with the EHSV's threshold, hysteresis and 2nd-order speed stop; 0 (a compile-time
        literal) compiles them out, for a run with zero widths and an EHSV of order 3.
    prm_vec : ndarray (N_PRM,)
        Packed parameters (layout :data:`~.layout.PARAMS`), SI units.
    tc, vc, sc, tf, vf, sf, tp, vp, sp : ndarray
        Breakpoint times [s], values and slopes of the Com [m], FR [N] and PSR [Pa] profiles.
    state : ndarray (N_STATE,)
        State at step ``n0`` (layout :data:`~.layout.STATES`); updated in place.
    n0, n1 : int
        First and one-past-last step index.
    rec_every : int
        Record every this many steps (step n is recorded when (n + 1) % rec_every == 0).
    out : ndarray (n_rec, N_SIG)
        Recorded signals (layout :data:`~.layout.SIGNALS`).
    row : int
        Next row of ``out`` to write.
    stats : ndarray (N_STATS,)
        Status, failing step, unconverged steps, worst residual [Pa]; accumulated in place.

    Returns
    -------
    row : int
        Next free row. The run stops at the first unhealthy step (``stats[0]`` != 0).
    """
    literally(kind)
    literally(plays)
    c = consts(prm_vec)
    dt = prm(c, "dt")
    s = LY.load_state(state)
    ic, jf, jp = int(state[S.i_com]), int(state[S.i_fr]), int(state[S.i_psr])
    n_bad = 0
    worst = stats[T.worst_residual]
    countdown = rec_every - (n0 % rec_every) if n0 % rec_every else rec_every
    for n in range(n0, n1):
        t = (n + 1) * dt
        com, ic = profile_value(t, tc, vc, sc, ic)
        fr, jf = profile_value(t, tf, vf, sf, jf)
        psr, jp = profile_value(t, tp, vp, sp, jp)
        xj0 = s.xj
        s, res = _step(kind, c, com, fr, psr, s, plays)
        if F.maxit(kind) > 1:
            # off the critical path: only iterated schemes have a residual to account for
            if res > F.tolerance(kind, c, psr):
                n_bad += 1
            worst = res if res > worst else worst
        h = _health(c, s, s.xj - xj0)
        if h != STATUS_OK:
            stats[T.status] = h
            stats[T.n_fail] = n
            break
        countdown -= 1
        if countdown == 0:
            countdown = rec_every
            LY.store_signals(out[row], s, t=t, com=com, fr=fr, psr=psr)
            row += 1
    stats[T.n_unconverged] += n_bad
    stats[T.worst_residual] = worst
    LY.store_state(state, s)
    state[S.i_com], state[S.i_fr], state[S.i_psr] = ic, jf, jp
    return row


def empty_state() -> np.ndarray:
    """A zero state vector (layout :data:`~.layout.STATES`)."""
    return np.zeros(N_STATE)


# ============================================================================================
# Lane-batched kernel
# ============================================================================================

# The work array of a batch block (constants | lane states | signals, every row LANES long), its
# lane states and its batch signals are laid out by :mod:`.layout`.

#: On-the-fly feature accumulators: op code -> name. Each runs over a window [m0, m1) of steps
#: (step n is the sample at t = (n + 1) dt) and reduces one batch signal x:
#: sumsq: sum x^2 (in step order, as ``numpy.cumsum`` does), sum: sum x, maxabs: max |x|,
#: max, min, first: x at step m0, last: x at step m1 - 1, lastout: last step with |x| > band
#: (-1 if none).
FEATURE_OPS = ("sumsq", "sum", "maxabs", "max", "min", "first", "last", "lastout")
(OP_SUMSQ, OP_SUM, OP_MAXABS, OP_MAX, OP_MIN, OP_FIRST, OP_LAST, OP_LASTOUT) = range(
    len(FEATURE_OPS))


@njit(cache=True, inline="always")
def _ls(w, i, k):
    """Index of lane state ``i`` of lane ``k`` in a block's work array."""
    return OFF_S + i * LANES + k


#: the lane-state rows of the per-run statistics, in :data:`~.layout.STATS` order
_LANE_STAT_ROWS = tuple(getattr(L, n) for n in STATS)


@njit(cache=True, inline="always")
def _lane(kind, w, wa, k, com, fr, psr, n4, plays):
    """Advance lane ``k`` of a block's work array ``w`` (at address ``wa``) by one step
    (``n4``: 4 × the step's index, as a float)."""
    c = (wa, k)
    s = LY.load_lane(w, k) if F.lines(kind) else LY.load_lane_nolines(w, k)
    xj0 = s.xj
    s, res = _step(kind, c, com, fr, psr, s, plays)
    if F.maxit(kind) > 1:
        w[_ls(w, L.n_unconverged, k)] += 1.0 if res > F.tolerance(kind, c, psr) else 0.0
        wr = w[_ls(w, L.worst_residual, k)]
        w[_ls(w, L.worst_residual, k)] = res if res > wr else wr
    # the first unhealthy step and its status as one key, 4 n + status (exact in a float), kept
    # by a min: one load and one store per lane-step (decoded by _run_block at the end)
    h = _health(c, s, s.xj - xj0)
    key = n4 + h if h != STATUS_OK else math.inf
    kf = w[_ls(w, L.n_fail, k)]
    w[_ls(w, L.n_fail, k)] = key if key < kf else kf
    if F.lines(kind):
        LY.store_lane(w, k, s)
    else:
        LY.store_lane_nolines(w, k, s)
    LY.store_lane_signals(w, k, s, com=com, fr=fr, psr=psr, err=com - s.xj)


@njit(cache=True, error_model="numpy")
def _run_block(kind, plays, nl, prm2, r0, r1, tc, vc, sc, tf, vf, sf, tp, vp, sp, states,
               n_steps, rec_every, rec_sel, rec, fspec, fband, facc, stats):
    """Runs ``r0 .. r1-1`` (at most LANES) side by side; see :func:`run_lanes`.

    ``nl`` (the block's lanes, fewer in a partial block) is the lane-loop trip count, passed at
    run time on purpose: with a constant trip count LLVM unrolls the lane loop fully before its loop
    vectoriser runs, and the SLP vectoriser cannot if-convert the step's branches; the layout
    stride stays the constant LANES, so every lane access has a constant offset and provably no
    overlap.
    """
    literally(kind)
    literally(plays)
    s = LANES
    nk = r1 - r0
    nl = min(nl, nk)
    w = np.empty(W_SIZE)
    wa = w.ctypes.data  # constants are read through this address (see layout.prm)
    for k in range(s):
        r = min(r0 + k, r1 - 1)  # unused lanes hold copies of the last run (never advanced)
        p = prm2[r]
        for i in range(N_PRM):
            w[OFF_C + i * s + k] = p[i]
        LY.store_lane(w, k, LY.load_state(states[r]))
        w[_ls(w, L.status, k)] = 0.0
        w[_ls(w, L.n_fail, k)] = math.inf  # the failure key of _lane: none yet
        w[_ls(w, L.n_unconverged, k)] = 0.0
        w[_ls(w, L.worst_residual, k)] = 0.0
    nfeat = fspec.shape[0]
    acc = np.empty((nfeat, s))
    for f in range(nfeat):
        op = fspec[f, 1]
        a0 = 0.0
        if op == OP_MAX:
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
    dt = prm2[r0, I.dt]
    ic, jf, jp = int(states[r0, S.i_com]), int(states[r0, S.i_fr]), int(states[r0, S.i_psr])
    row = 1
    countdown = rec_every
    for n in range(n_steps):
        t = (n + 1) * dt
        com, ic = profile_value(t, tc, vc, sc, ic)
        fr, jf = profile_value(t, tf, vf, sf, jf)
        psr, jp = profile_value(t, tp, vp, sp, jp)
        n4 = 4.0 * n
        for k in range(nl):
            _lane(kind, w, wa, k, com, fr, psr, n4, plays)

        for f in range(nfeat):
            if n < fspec[f, 2] or n >= fspec[f, 3]:
                continue
            op = fspec[f, 1]
            b = OFF_B + fspec[f, 0] * s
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
                    b = OFF_B + rec_sel[j] * s
                    for k in range(nk):
                        rec[r0 + k, row, j] = w[b + k]
            row += 1

    for k in range(nk):
        key = w[_ls(w, L.n_fail, k)]
        fail = key < math.inf
        w[_ls(w, L.status, k)] = key - 4.0 * math.floor(0.25 * key) if fail else 0.0
        w[_ls(w, L.n_fail, k)] = math.floor(0.25 * key) if fail else -1.0
        r = r0 + k
        st = states[r]
        LY.store_state(st, LY.load_lane(w, k))
        st[S.i_com], st[S.i_fr], st[S.i_psr] = ic, jf, jp
        for i in range(N_STATS):
            stats[r, i] = w[_ls(w, _LANE_STAT_ROWS[i], k)]
        for f in range(nfeat):
            facc[r, f] = acc[f, k]


@njit(cache=True, parallel=True, nogil=True)
def run_lanes(kind, plays, lanes, prm2, tc, vc, sc, tf, vf, sf, tp, vp, sp, states, n_steps,
              rec_every, rec_sel, rec, fspec, fband, facc, stats):
    """Run a batch of runs of one formulation kernel in lanes of ``LANES``, blocks in parallel.

    Every run of the batch shares the profiles, ``n_steps``, ``rec_every`` and dt (the caller
    groups runs accordingly) and starts at step 0 with profile indices 0; the parameters (rows
    of ``prm2``, layout :data:`~.layout.PARAMS`) differ freely.

    Parameters
    ----------
    kind : int
        Formulation kernel code; every row of ``prm2`` must have it.
    lanes : int
        Runs per block, 1 .. ``LANES`` (:func:`block_lanes`; a run-time value on purpose, see
        :func:`_run_block`). The results do not depend on it.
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
    stats : ndarray (n_runs, N_STATS)
        Status, first unhealthy step (−1 if none), unconverged steps, worst residual [Pa].
        A failed lane keeps running (its values are then meaningless); the others are unaffected.
    """
    literally(kind)
    literally(plays)
    if lanes < 1 or lanes > LANES:
        raise ValueError("run_lanes: lanes must be 1 .. layout.LANES")
    n_runs = prm2.shape[0]
    n_blocks = (n_runs + lanes - 1) // lanes
    for bk in prange(n_blocks):
        r0 = bk * lanes
        r1 = min(n_runs, r0 + lanes)
        _run_block(kind, plays, lanes, prm2, r0, r1, tc, vc, sc, tf, vf, sf, tp, vp, sp, states,
                   n_steps, rec_every, rec_sel, rec, fspec, fband, facc, stats)



def block_lanes(n_runs: int, threads: int) -> int:
    """Runs per block of :func:`run_lanes` for ``n_runs`` runs on ``threads`` threads: ``LANES``,
    or fewer (a whole number of 8-lane vectors) when ``LANES`` would leave a thread without a
    block."""
    per = -(-max(n_runs, 1) // max(threads, 1))
    return min(LANES, max(8, -(-per // 8) * 8))


# ---- entry points, one per formulation kernel code ------------------------------------------
# A kernel called from Python with ``kind`` as a plain int would re-run numba's type inference
# on every call (``literally`` forces a retry with the literal). Each kernel code instead gets a
# small compiled entry point that passes its code as a constant, so the call dispatches at once.


def _chunk_entry(kind: int, plays: int):
    @njit(cache=True)
    def entry(prm_vec, tc, vc, sc, tf, vf, sf, tp, vp, sp, state, n0, n1, rec_every, out, row,
              stats):
        return run_chunk(kind, plays, prm_vec, tc, vc, sc, tf, vf, sf, tp, vp, sp, state, n0, n1,
                         rec_every, out, row, stats)

    return entry


def _lanes_entry(kind: int, plays: int):
    @njit(cache=True, nogil=True)
    def entry(lanes, prm2, tc, vc, sc, tf, vf, sf, tp, vp, sp, states, n_steps, rec_every,
              rec_sel, rec, fspec, fband, facc, stats):
        run_lanes(kind, plays, lanes, prm2, tc, vc, sc, tf, vf, sf, tp, vp, sp, states, n_steps,
                  rec_every, rec_sel, rec, fspec, fband, facc, stats)

    return entry


#: kernel code -> compiled single-run entry point (arguments of :func:`run_chunk` less ``kind``
#: and ``plays``), with the EHSV's threshold and hysteresis operators
RUN_CHUNK = {k: _chunk_entry(k, 1) for k in F.KERNELS}
#: the same without them (see :func:`chunk_entry`)
RUN_CHUNK_PLAIN = {k: _chunk_entry(k, 0) for k in F.KERNELS}
#: kernel code -> compiled batch entry point (arguments of :func:`run_lanes` less ``kind`` and
#: ``plays``), with the EHSV's threshold and hysteresis operators
RUN_LANES = {k: _lanes_entry(k, 1) for k in F.KERNELS}
#: the same without them, for batches whose runs all have zero widths and an EHSV of order 3
#: (a lane loop without the plays' branches and selects vectorises better)
RUN_LANES_PLAIN = {k: _lanes_entry(k, 0) for k in F.KERNELS}


def _plain(prm2: np.ndarray) -> bool:
    """True when no run of ``prm2`` (rows, or one packed vector) uses the EHSV extras."""
    return not (np.any(prm2[..., I.hys_r] != 0.0) or np.any(prm2[..., I.thr_r] != 0.0)
                or np.any(prm2[..., I.xs_vstop] != 0.0) or np.any(prm2[..., I.coil] != 0.0))


# ---- the fast-math variants (numerics.fast_math) ---------------------------------------------
#: LLVM fast-math flags of the fast kernels: the compiler may contract a product and a sum into
#: one fused multiply-add (one rounding instead of two). ``reassoc``, ``nsz``, ``arcp`` and
#: ``afn`` add no speed to it (docs/development.md, "Fast math"); never ``nnan`` or ``ninf``: a
#: NaN or an inf must still reach the divergence guard (:func:`_health`).
FAST_MATH = frozenset({"contract"})


def _compiled_callees(disp) -> list[str]:
    """The module's compiled functions that ``disp`` calls by name and does not inline (numba
    compiles those separately, with their own options: a fast loop must call their variants)."""
    g = globals()
    return [n for n in dict.fromkeys(disp.py_func.__code__.co_names)
            if hasattr(g.get(n), "py_func") and g[n].targetoptions.get("inline") != "always"]


@functools.cache
def _fast(name: str):
    """The fast-math variant of loop ``name`` (e.g. "run_chunk", "run_lanes"), made on first use
    (the exact mode never compiles or loads it), calling the variants of its compiled callees."""
    disp = globals()[name]
    return variant(disp, "fast", {n: _fast(n) for n in _compiled_callees(disp)},
                   fastmath=set(FAST_MATH))


def _fast_entry(make, kind: int, plays: int):
    """The fast-math variant of entry point ``make(kind, plays)``, calling its loop's."""
    e = make(kind, plays)
    return variant(e, "fast", {n: _fast(n) for n in _compiled_callees(e)},
                   fastmath=set(FAST_MATH))


#: kernel code -> the fast-math entry points, made on first use: with the EHSV extras, without
_FAST = {"chunk": ({}, {}), "lanes": ({}, {})}


def _entry_of(table: dict, make, kind: int, plays: int, lazy: bool = False):
    """``table[kind]``, made on first use for a kernel code with lines
    (:data:`~servovalve.formulations.dispatch.LINE_OFFSET`; compiled only when a run has lines),
    or for any kernel code with ``lazy``."""
    e = table.get(kind)
    if e is None:
        if kind < F.LINE_OFFSET and not (lazy and kind in F.KERNELS):
            raise KeyError(kind)
        if kind >= F.LINE_OFFSET:
            F.kernel_entry(kind)  # a code with no line variant fails here, by name
        e = table[kind] = make(kind, plays)
    return e


def chunk_entry(kind: int, prm_vec: np.ndarray, fast: bool = False):
    """The single-run entry point for the packed parameters ``prm_vec`` of kernel ``kind``:
    without the EHSV extras (plays, 2nd-order speed stop) when the run does not use them
    (bit-identical there, and faster); ``fast``: its fast-math variant (:data:`FAST_MATH`)."""
    return chunk_entry_for(kind, _plain(prm_vec), fast)


def chunk_entry_for(kind: int, plain: bool, fast: bool = False):
    """:func:`chunk_entry` of a run that uses the EHSV extras (not ``plain``) or not."""
    plays = 0 if plain else 1
    if fast:
        return _entry_of(_FAST["chunk"][plays], functools.partial(
            _fast_entry, _chunk_entry), kind, plays, lazy=True)
    return _entry_of(RUN_CHUNK_PLAIN if plain else RUN_CHUNK, _chunk_entry, kind, plays)


def lanes_entry(kind: int, prm2: np.ndarray, fast: bool = False):
    """The batch entry point for runs ``prm2`` (rows of packed parameters) of kernel ``kind``:
    without the EHSV extras (plays, 2nd-order speed stop) when no run uses them (bit-identical
    there); ``fast``: its fast-math variant (:data:`FAST_MATH`)."""
    plain = _plain(prm2)
    plays = 0 if plain else 1
    if fast:
        return _entry_of(_FAST["lanes"][plays], functools.partial(
            _fast_entry, _lanes_entry), kind, plays, lazy=True)
    return _entry_of(RUN_LANES_PLAIN if plain else RUN_LANES, _lanes_entry, kind, plays)
