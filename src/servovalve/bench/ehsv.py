r"""The EHSV: torque motor / first stage and spool, its non-idealities, and its one compiled step.

docs/theory.md §7.2 ([std] structure, [default] values). Third-order chain (``ehsv.order = 3``):

.. math::

    \ddot\theta = \omega_{TM}^2\,(u - x_S/x_{S,max} - \theta) - 2\zeta_{TM}\omega_{TM}\dot\theta,
    \qquad \dot x_S = \omega_{SP}\,x_{S,max}\,\theta

or the second-order variant (``ehsv.order = 2``), a low-pass on the commanded position:

.. math::

    \ddot x_S = \omega_2^2\,(x_{S,max}\,u - x_S) - 2\zeta_2\omega_2\,\dot x_S

with the normalised command u = k_TM·i_e/i_max + x_bias/x_S,max (k_TM: torque-motor gain factor,
1 when healthy; x_bias: spool null bias). Static gain x_S = x_S,max·u in both. Spool end stops
clamp x_S at ±x_S,stop.

The effective current i_e is the coil current i through two rate-independent operators (both
the identity at their default width 0, docs/theory.md §7.2.1):

* **threshold** (spool): a play (backlash) of half-width r_t on the coil current,
  p_t = clip(p_t, i − r_t, i + r_t): after a reversal the current must move by
  2·r_t = ``ehsv.threshold``·imax/100 before anything downstream moves;
* **hysteresis** (torque motor): a fraction :data:`HYS_MIX` of the torque follows a play of
  half-width r_h on p_t, the rest follows p_t itself: i_e = p_t + HYS_MIX·(p_h − p_t),
  p_h = clip(p_h, p_t − r_h, p_t + r_h). After a full swing the up and down branches are
  2·HYS_MIX·r_h = ``ehsv.hysteresis``·imax/100 apart at equal output; after a reversal the
  output moves at once (at reduced gain), so hysteresis adds no threshold. The loop a slow
  full-current cycle shows is the sum of both widths (a dead band is a loop too).

Both chains are linear between the clamps, so the state z = (slot 0, slot 1, xS) is advanced
with the exact zero-order-hold discretisation z_{n+1} = Φ z_n + Γ u_n (one 3×3 matrix
exponential, computed once): cheaper and more accurate than a Runge–Kutta step, stable at any
dt. Slots 0, 1 are (θ, dθ/dt) for order 3 and (0, dxS/dt) for order 2.

:func:`ehsv_step` is the one compiled implementation: the bench's step (``kernel._step``)
inlines it, and :func:`spool_response` drives it from Python for a current record (the
virtual test stand).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import types
from numba.extending import overload

from .._branch import rare
from .._jit import njit
from .._memo import disk_memo
from ..params import EHSV, ParameterError
from .layout import N_PRM, PARAM_NAMES, consts, prm

__all__ = ["ehsv_matrices", "ehsv_discrete", "ehsv_values", "ehsv_step", "spool_response",
           "ehsv_rest_state", "EHSV_STATES", "HYS_MIX", "ehsv_transfer", "f_90deg"]

#: The EHSV's own state, as :func:`spool_response` takes and returns it: slot 0 [-] (θ, order 3;
#: 0 for order 2), slot 1 [1/s] (dθ/dt) or [m/s] (dxS/dt, order 2), spool position xs [m], and
#: the hysteresis and threshold play states [A].
EHSV_STATES = ("theta", "theta_dot", "xs", "i_hys", "i_thr")

#: Fraction of the torque-motor torque that goes through the hysteresis play operator (the rest
#: follows the current): a loop of width r_h needs a play of half-width r_h / (2·HYS_MIX).
HYS_MIX = 0.5


def ehsv_matrices(e: EHSV) -> tuple[np.ndarray, np.ndarray]:
    """Continuous state-space (A, B) of the EHSV, state z = (slot 0, slot 1, xS), input u [-].

    Order 3: z = (θ, dθ/dt, xS); order 2: z = (0, dxS/dt, xS) (slot 0 stays 0).
    """
    a, b = ehsv_ab(e.order, e.w_tm, e.zeta_tm, e.w_sp, e.xs_max, e.w_2nd, e.zeta_2nd)
    return np.array(a).reshape(3, 3), np.array(b)


def ehsv_ab(order: float, w_tm: float, zeta_tm: float, w_sp: float, xs_max: float,
            w_2nd: float, zeta_2nd: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The EHSV's continuous (A, B) of :func:`ehsv_matrices` as plain floats: A's nine
    entries row by row and B's three (the table's values in its units). Plain floats (the
    native export compiles it)."""
    if order == 2.0:
        w, z = w_2nd, zeta_2nd
        return ((0.0, 0.0, 0.0,
                 0.0, -2.0 * z * w, -w * w,
                 0.0, 1.0, 0.0), (0.0, w * w * xs_max, 0.0))
    w, z = w_tm, zeta_tm
    return ((0.0, 1.0, 0.0,
             -w * w, -2.0 * z * w, -w * w / xs_max,
             w_sp * xs_max, 0.0, 0.0), (0.0, w * w, 0.0))


@functools.lru_cache(maxsize=256)
def ehsv_discrete(e: EHSV, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation (Φ, Γ) of the EHSV for step ``dt`` [s].

    Cached (batches repeat the same EHSV; the matrix exponential also on disk, :func:`_zoh`);
    the returned arrays are read-only.
    """
    a, b = ehsv_ab(e.order, e.w_tm, e.zeta_tm, e.w_sp, e.xs_max, e.w_2nd, e.zeta_2nd)
    em = _zoh(tuple(map(float, a)), tuple(map(float, b)), float(dt))
    phi, gam = np.array(em[:9]).reshape(3, 3), np.array(em[9:])
    phi.flags.writeable = False
    gam.flags.writeable = False
    return phi, gam


@disk_memo("servovalve.bench.ehsv")
def _zoh(a: tuple, b: tuple, dt: float) -> tuple:
    """Φ (row by row) and Γ of the zero-order hold of dz/dt = A z + B u over ``dt`` [s], as
    twelve floats: the matrix exponential of [[A dt, B dt], [0, 0]] (scipy's). Kept on disk
    (:mod:`servovalve._memo`): a warm run imports no scipy.linalg for it."""
    from scipy.linalg import expm

    m = np.zeros((4, 4))
    m[:3, :3] = np.array(a).reshape(3, 3) * dt
    m[:3, 3] = np.array(b) * dt
    em = expm(m)
    return (*em[:3, :3].ravel().tolist(), *em[:3, 3].tolist())


def ehsv_values(e: EHSV, dt: float) -> dict[str, float]:
    """The EHSV's packed parameters by name (layout ``PARAMS``), for step ``dt`` [s]."""
    phi, gam = ehsv_discrete(e, dt)
    v = dict(zip(EHSV_SCALARS, ehsv_scalars(e.imax, e.xs_stop, e.xs_max, e.xs_bias, e.tm_gain,
                                            e.hysteresis, e.threshold, e.order), strict=True))
    for r in range(3):
        for c in range(3):
            v[f"phi{r}{c}"] = phi[r, c]
        v[f"gam{r}"] = gam[r]
    return v


#: The EHSV's packed constants besides its discrete update, in :func:`ehsv_scalars`'s order.
EHSV_SCALARS = ("imax", "xs_stop", "u_bias", "k_tm", "hys_r", "thr_r", "xs_vstop")


def ehsv_scalars(imax: float, xs_stop: float, xs_max: float, xs_bias: float, tm_gain: float,
                 hysteresis: float, threshold: float, order: float) -> tuple[float, ...]:
    """The EHSV's packed constants :data:`EHSV_SCALARS` from its table's values. Plain floats
    (the native export compiles it)."""
    return (imax, xs_stop, xs_bias / xs_max, tm_gain / imax,
            hysteresis / 100.0 * imax / (2.0 * HYS_MIX), 0.5 * threshold / 100.0 * imax,
            1.0 if order == 2.0 else 0.0)


def ehsv_rest_xs(xs_max: float, tm_gain: float, imax: float, xs_bias: float, xs_stop: float,
                 current: float) -> float:
    """The spool's static position [m] for a held ``current`` [A], clamped at its stops (the
    table's values). Plain floats (the native export compiles it)."""
    xs = xs_max * (tm_gain * current / imax + xs_bias / xs_max)
    return min(max(xs, -xs_stop), xs_stop)


def ehsv_plays(plays, c, cur, ih, it):
    """Threshold and hysteresis operators on the coil current: returns (effective current, new
    hysteresis play state, new threshold play state) [A].

    ``plays`` is a compile-time switch: a literal 0 compiles them out (for a batch whose runs
    all have zero widths and order 3, where the EHSV extras cost a fifth of the lane loop); any
    other value runs them. At zero widths both give ``cur`` exactly, so the two are
    bit-identical there.
    """
    raise NotImplementedError  # pragma: no cover - replaced by the overload


@overload(ehsv_plays, prefer_literal=True, inline="always")
def _ehsv_plays(plays, c, cur, ih, it):
    if isinstance(plays, types.IntegerLiteral) and plays.literal_value == 0:
        return lambda plays, c, cur, ih, it: (cur, cur, cur)

    def impl(plays, c, cur, ih, it):
        # play operators as selects written so that a NaN current propagates to the state; a
        # width of 0 (the default) skips them on a branch that is always predicted
        r = prm(c, "thr_r")  # threshold first: its width is then the coil-current increment
        if r > 0.0:
            lo = cur - r
            hi = cur + r
            it = it if it > lo else lo
            it = it if it < hi else hi
        else:
            it = cur
        r = prm(c, "hys_r")
        if r > 0.0:
            lo = it - r
            hi = it + r
            ih = ih if ih > lo else lo
            ih = ih if ih < hi else hi
            ie = it + HYS_MIX * (ih - it)
        else:
            ih = it
            ie = it
        return ie, ih, it

    return impl


def ehsv_speed_stop(plays, c, thd, xs, stop):
    """Slot 1 after the spool stops: the 2nd-order variant's spool speed is zeroed into a stop
    (``xs_vstop`` = 1); compiled out with ``plays`` = 0 (every run of order 3)."""
    raise NotImplementedError  # pragma: no cover - replaced by the overload


@overload(ehsv_speed_stop, prefer_literal=True, inline="always")
def _ehsv_speed_stop(plays, c, thd, xs, stop):
    if isinstance(plays, types.IntegerLiteral) and plays.literal_value == 0:
        return lambda plays, c, thd, xs, stop: thd

    def impl(plays, c, thd, xs, stop):
        vs = prm(c, "xs_vstop")
        thd = (thd if thd < 0.0 else 0.0) if (xs > stop) & (vs > 0.0) else thd
        return (thd if thd > 0.0 else 0.0) if (xs < -stop) & (vs > 0.0) else thd

    return impl


@njit(cache=True, inline="always")
def ehsv_step(c, cur, th, thd, xs, ih, it, plays):
    """Advance the EHSV by one step with the coil current ``cur`` [A] held over it.

    ``c``: the run's constants (read by name, :func:`~.layout.prm`); (th, thd, xs): the chain's
    state (:data:`EHSV_STATES`); ``ih``, ``it``: the hysteresis and threshold play states [A];
    ``plays``: 0 (a compile-time literal) when every width is known to be 0 and the order 3
    (:func:`ehsv_plays`, :func:`ehsv_speed_stop`). No current saturation here (that is the
    servo-amplifier's, in the bench's step). Returns (th, thd, xs, ih, it) at the end of the
    step. At zero widths both operators give ``cur`` exactly, so the result equals the plain
    chain's bit for bit.
    """
    ie, ih, it = ehsv_plays(plays, c, cur, ih, it)
    u = prm(c, "k_tm") * ie + prm(c, "u_bias")

    # exact update over the step
    # the spool position, on the bench's dependency chain, takes the current through one
    # multiply-add: gam2·u = gam2·u_bias + (gam2·k_tm)·ie, constants folded (a product of two
    # run constants, hoisted out of the single run's loop)
    g2 = prm(c, "gam2")
    th, thd, xs = (prm(c, "phi00") * th + prm(c, "phi01") * thd + prm(c, "phi02") * xs
                   + prm(c, "gam0") * u,
                   prm(c, "phi10") * th + prm(c, "phi11") * thd + prm(c, "phi12") * xs
                   + prm(c, "gam1") * u,
                   (prm(c, "phi20") * th + prm(c, "phi21") * thd + prm(c, "phi22") * xs
                    + g2 * prm(c, "u_bias")) + (g2 * prm(c, "k_tm")) * ie)
    # spool end stops; the 2nd-order variant carries the spool speed, zeroed into a stop
    stop = prm(c, "xs_stop")
    thd = ehsv_speed_stop(plays, c, thd, xs, stop)
    xs = rare(xs > stop, stop, xs)  # a single run branches, predicted off the stops
    xs = rare(xs < -stop, -stop, xs)
    return th, thd, xs, ih, it


@njit(cache=True)
def _ehsv_run(p, current, state, out):
    c = consts(p)
    th, thd, xs, ih, it = state[0], state[1], state[2], state[3], state[4]
    for n in range(current.shape[0]):
        th, thd, xs, ih, it = ehsv_step(c, current[n], th, thd, xs, ih, it, 1)
        out[n] = xs
    state[0], state[1], state[2], state[3], state[4] = th, thd, xs, ih, it


def _packed(e: EHSV, dt: float) -> np.ndarray:
    p = np.zeros(N_PRM)
    for k, v in ehsv_values(e, dt).items():
        p[PARAM_NAMES.index(k)] = v
    return p


def ehsv_packed(e: EHSV, dt: float) -> np.ndarray:
    """The EHSV's packed constants (layout ``PARAMS``) for :func:`spool_held`, step ``dt`` [s]."""
    return _packed(e, float(dt))


def spool_held(packed: np.ndarray, current: float, n: int, state: np.ndarray) -> float:
    """Advance the EHSV ``n`` steps with the coil current held at ``current`` [A], by the bench's
    own step (:func:`ehsv_step`: threshold, hysteresis, order, stops); ``state``
    (:data:`EHSV_STATES`) is updated in place, ``packed`` from :func:`ehsv_packed`. One
    compiled call whatever ``n``. Returns the spool position at the end [m]."""
    out = np.empty(int(n))
    _ehsv_run(packed, np.full(int(n), float(current)), state, out)
    return float(out[-1])


def ehsv_rest_state(e: EHSV, current: float) -> np.ndarray:
    """The EHSV at rest for a current held at ``current`` [A] (layout :data:`EHSV_STATES`):
    spool at its static position (clamped at its stops), plays centred on the current."""
    xs = ehsv_rest_xs(e.xs_max, e.tm_gain, e.imax, e.xs_bias, e.xs_stop, current)
    return np.array([0.0, 0.0, xs, float(current), float(current)])


def spool_response(ehsv: EHSV, current, dt: float, state0=None) -> tuple[np.ndarray, np.ndarray]:
    """Spool position of the EHSV for a coil-current record (the compiled bench step).

    Parameters
    ----------
    ehsv : EHSV
        The EHSV table (order, frequencies, hysteresis, threshold, bias, gain, stops).
    current : array_like (n,)
        Coil current [A]; sample k is held over step k, from t = k·dt to (k+1)·dt. It is not
        saturated here (the servo-amplifier's ±imax limit is the bench's, not the valve's).
    dt : float
        Step [s].
    state0 : array_like (5,), optional
        Initial state (:data:`EHSV_STATES`); default: at rest for ``current[0]``
        (:func:`ehsv_rest_state`). Pass the returned state to continue a record.

    Returns
    -------
    xs : ndarray (n,)
        Spool position [m] at t = (k+1)·dt, the end of step k.
    state : ndarray (5,)
        The final state (:data:`EHSV_STATES`).
    """
    if not isinstance(ehsv, EHSV):
        raise ParameterError(f"ehsv must be an EHSV table, got {type(ehsv).__name__}")
    if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt = {dt!r} s must be a finite number > 0 s")
    cur = np.ascontiguousarray(current, dtype=float)
    if cur.ndim != 1 or cur.size == 0:
        raise ParameterError(f"current must be a non-empty 1-D array [A], got shape {cur.shape}")
    if not np.isfinite(cur).all():
        raise ParameterError("current holds non-finite values")
    if state0 is None:
        st = ehsv_rest_state(ehsv, float(cur[0]))
    else:
        st = np.array(state0, dtype=float).reshape(-1)
        if st.shape != (len(EHSV_STATES),) or not np.isfinite(st).all():
            raise ParameterError(f"state0 must be {len(EHSV_STATES)} finite numbers "
                                 f"({', '.join(EHSV_STATES)}), got {state0!r}")
    out = np.empty(cur.size)
    _ehsv_run(_packed(ehsv, float(dt)), cur, st, out)
    return out, st


def ehsv_transfer(e: EHSV, f) -> np.ndarray:
    """Small-signal frequency response xS/(xSmax·u) of the EHSV at frequencies ``f`` [Hz]
    (complex; widths of hysteresis and threshold do not enter: they are not small-signal)."""
    s = 2j * math.pi * np.asarray(f, dtype=float)
    if e.order == 2.0:
        w, z = e.w_2nd, e.zeta_2nd
        return w * w / (s * s + 2 * z * w * s + w * w)
    w, z = e.w_tm, e.zeta_tm
    return w * w * e.w_sp / (s ** 3 + 2 * z * w * s * s + w * w * s + w * w * e.w_sp)


def f_90deg(e: EHSV) -> float:
    """Frequency [Hz] at which the EHSV's phase is −90°: sqrt(ωTM·ωSP/(2ζTM))/(2π) for order 3
    (where the real part of the denominator vanishes), ω2/(2π) for order 2."""
    if e.order == 2.0:
        return e.w_2nd / (2 * math.pi)
    return math.sqrt(e.w_tm * e.w_sp / (2 * e.zeta_tm)) / (2 * math.pi)
