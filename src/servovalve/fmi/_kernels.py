"""Compiled loop of the valve FMU with the EHSV inside: one call per communication step."""

from __future__ import annotations

from .._jit import njit

__all__ = ["ehsv_advance"]


@njit(cache=True)
def ehsv_advance(phi, gam, k_tm, u_bias, imax, xs_stop, state, current, n):
    """Advance the EHSV ``n`` solver steps with the current held (in place on ``state``).

    The same update as the bench's step (exact zero-order-hold matrices ``phi``, ``gam`` for the
    solver step; current saturated at ±``imax`` [A]; spool clamped at ±``xs_stop`` [m]), written
    in the same order, so a valve FMU driven by the bench's current moves its spool bit for bit
    like the bench.

    Parameters
    ----------
    phi : ndarray (3, 3)
        State transition over one solver step [-].
    gam : ndarray (3,)
        Input column [-].
    k_tm : float
        Torque-motor gain tm_gain / imax [1/A].
    u_bias : float
        Null bias xs_bias / xs_max [-].
    imax, xs_stop : float
        Current saturation [A], spool end stop [m].
    state : ndarray (3,)
        theta [-], theta_dot [1/s], xs [m]; updated in place.
    current : float
        Commanded current [A].
    n : int
        Solver steps.
    """
    cur = imax if current > imax else current
    cur = -imax if cur < -imax else cur
    u = k_tm * cur + u_bias
    # the spool row grouped as the bench groups it (bench.ehsv.ehsv_step), for the same bits
    g2b, g2k = gam[2] * u_bias, gam[2] * k_tm
    th, thd, xs = state[0], state[1], state[2]
    for _ in range(n):
        th, thd, xs = (phi[0, 0] * th + phi[0, 1] * thd + phi[0, 2] * xs + gam[0] * u,
                       phi[1, 0] * th + phi[1, 1] * thd + phi[1, 2] * xs + gam[1] * u,
                       (phi[2, 0] * th + phi[2, 1] * thd + phi[2, 2] * xs + g2b) + g2k * cur)
        xs = xs_stop if xs > xs_stop else xs
        xs = -xs_stop if xs < -xs_stop else xs
    state[0], state[1], state[2] = th, thd, xs
