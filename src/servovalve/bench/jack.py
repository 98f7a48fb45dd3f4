r"""Jack speed update: backward Euler with dry friction, solved in closed form.

Newton's law for the jack over one step, implicit in the new speed v' (L-stable):

.. math:: \frac{M_J}{\Delta t}(v' - v) = F_h(v') - C_J v' - F_R - F_F,

where the formulation gives the hydraulic force at the end of the step as an affine, saturated
function of v', F_h(v') = clip((a − b·v')/d, lo, hi) with b ≥ 0 and d > 0 (kept as a fraction so
the step divides once) (pressure models: the valve's flow
counter-reaction; C5q and HF: the pressure states eliminated from their own implicit update).

Dry friction (Borello–Dalla Vedova, docs/theory.md §7.5: static friction FSJ, dynamic FDJ, and
a load-dependent part |FR|·(1/EtO − 1) when the load opposes the motion, |FR|·(1/EtA − 1) when it
aids it) is treated as a set-valued force, so a
coarse step neither chatters nor leaves the jack stuck against a force it cannot hold:

* at rest: the jack stays at rest if the force at v' = 0 is within the static friction;
  otherwise it moves with dynamic friction opposing the motion;
* moving: dynamic friction opposes the motion; if the speed would change sign within the step,
  the jack stops when friction can absorb the momentum and the force (|F_h(0) − F_R +
  MJ/Δt·v| ≤ static friction), and otherwise reverses, with friction opposing the new motion.
"""

from __future__ import annotations

from numba import types
from numba.extending import overload

from .._jit import njit


@njit(cache=True, inline="always")
def _solve(rhs, an, bn, d, lo, hi, den, inv_den, sat):
    """Root v' of den·v' = rhs + clip((an − bn·v')/d, lo, hi), with den, d > 0 and bn ≥ 0 [m/s].

    One division on the linear branch: v' = (rhs·d + an)/(den·d + bn); the saturated branches
    (the force does not depend on v' there; ``inv_den`` = 1/den is a constant of the run) are
    computed alongside and selected. ``sat``: a compile-time constant, False for a formulation
    whose force has no bounds (lo, hi = ∓inf): the selects (which then never fire) are left out
    of the step's dependency chain.
    """
    v = (rhs * d + an) / (den * d + bn)
    if sat:
        # the saturated roots, and which one holds, decided beside the division (off the
        # step's dependency chain): the force is non-increasing in v', so the linear root lies
        # beyond a bound iff the force at that bound's root v_hi (v_lo) still exceeds it
        vh = (rhs + hi) * inv_den
        vl = (rhs + lo) * inv_den
        v = vh if an - bn * vh > hi * d else v
        v = vl if an - bn * vl < lo * d else v
    return v


@njit(cache=True, inline="always")
def _sgn(x):
    return 1.0 if x > 0.0 else -1.0


@njit(cache=True, inline="always")
def jack_speed(v, an, bn, d, lo, hi, fr, m_dt, inv_den, den, fsj, fdj, lf_opp, lf_aid, sat):
    """New jack speed [m/s] for one backward-Euler step with dry friction.

    Written with selects, not branches, so that the batch kernel's lane loop vectorises: both
    candidate solutions are computed and the valid one is kept.

    Parameters
    ----------
    v : float
        Speed at the start of the step [m/s].
    an, bn, d, lo, hi : float
        Hydraulic force at the end of the step, clip((an − bn·v')/d, lo, hi) [N], with d > 0
        and bn/d [N s/m] ≥ 0.
    fr : float
        External load [N] (> 0 opposes motion towards +XJ).
    m_dt : float
        Moving mass over the step, MJ/dt [kg/s].
    inv_den, den : float
        1/(m_dt + cj) [s/kg] and m_dt + cj [kg/s] (cj: viscous coefficient [N s/m]).
    fsj, fdj : float
        Static and dynamic dry friction [N].
    lf_opp, lf_aid : float
        Load-dependent friction per newton of load, 1/EtO − 1 (opposing) and 1/EtA − 1
        (aiding) [-].
    sat : bool
        Compile-time constant: the force has bounds (False: lo, hi = ∓inf, see :func:`_solve`).
    """
    afr = abs(fr)
    # d times the hydraulic force at v' = 0 (a NaN propagates)
    f0d = (hi * d if an > hi * d else (lo * d if an < lo * d else an)) if sat else an
    moving = v != 0.0
    # moving on: dynamic friction against the current motion
    s1 = _sgn(v)
    k1 = fdj + afr * (lf_opp if s1 * fr > 0.0 else lf_aid)
    v1 = _solve(m_dt * v - fr - s1 * k1, an, bn, d, lo, hi, den, inv_den, sat)
    keep1 = moving and s1 * v1 >= 0.0
    # otherwise the jack is (or would come) to rest: it stays there if the static friction can
    # hold the force (and, if it was moving, its momentum); else it moves the other way
    hold = f0d + ((m_dt * v if moving else 0.0) - fr) * d
    s2 = _sgn(hold)
    ls2 = afr * (lf_opp if s2 * fr > 0.0 else lf_aid)
    stays = abs(hold) <= (fsj + ls2) * d
    v2 = _solve(m_dt * v - fr - s2 * (fdj + ls2), an, bn, d, lo, hi, den, inv_den, sat)
    v2 = v2 if s2 * v2 > 0.0 else 0.0
    return v1 if keep1 else (0.0 if stays else v2)


@njit(cache=True, inline="always")
def jack_speed_branch(v, an, bn, d, lo, hi, fr, m_dt, inv_den, den, fsj, fdj, lf_opp,
                      lf_aid, sat):
    """:func:`jack_speed` with branches instead of selects, for single runs.

    The same operations on the path taken, so the same bits: a single run's branches are
    predictable and it then divides once per step, where the select form (for the vectorised
    batch lanes) always computes both candidate solutions.
    """
    afr = abs(fr)
    f0d = (hi * d if an > hi * d else (lo * d if an < lo * d else an)) if sat else an
    moving = v != 0.0
    if moving:
        s1 = _sgn(v)
        k1 = fdj + afr * (lf_opp if s1 * fr > 0.0 else lf_aid)
        v1 = _solve(m_dt * v - fr - s1 * k1, an, bn, d, lo, hi, den, inv_den, sat)
        if s1 * v1 >= 0.0:
            return v1
    hold = f0d + ((m_dt * v if moving else 0.0) - fr) * d
    s2 = _sgn(hold)
    ls2 = afr * (lf_opp if s2 * fr > 0.0 else lf_aid)
    if abs(hold) <= (fsj + ls2) * d:
        return 0.0
    v2 = _solve(m_dt * v - fr - s2 * (fdj + ls2), an, bn, d, lo, hi, den, inv_den, sat)
    return v2 if s2 * v2 > 0.0 else 0.0


def jack_speed_for(c, v, an, bn, d, lo, hi, fr, m_dt, inv_den, den, fsj, fdj, lf_opp, lf_aid,
                   sat):
    """The jack update for the kernel's context ``c``: branches for a single run (its constants
    are a tuple of floats), selects for a batch lane."""
    raise NotImplementedError  # pragma: no cover - replaced by the overload


@overload(jack_speed_for, inline="always")
def _jack_speed_for(c, v, an, bn, d, lo, hi, fr, m_dt, inv_den, den, fsj, fdj, lf_opp, lf_aid,
                    sat):
    fn = jack_speed_branch if (isinstance(c, types.UniTuple)
                               and isinstance(c.dtype, types.Float)) else jack_speed
    return (lambda c, v, an, bn, d, lo, hi, fr, m_dt, inv_den, den, fsj, fdj, lf_opp, lf_aid,
            sat: fn(v, an, bn, d, lo, hi, fr, m_dt, inv_den, den, fsj, fdj, lf_opp, lf_aid, sat))
