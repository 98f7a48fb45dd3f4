r"""Jack speed update: backward Euler with dry friction, solved in closed form.

Newton's law for the jack over one step, implicit in the new speed v' (L-stable):

.. math:: \frac{M_J}{\Delta t}(v' - v) = F_h(v') - C_J v' - F_R - F_F,

where the formulation gives the hydraulic force at the end of the step as an affine, saturated
function of v', F_h(v') = clip(a − b·v', lo, hi) with b ≥ 0 (pressure models: the valve's flow
counter-reaction; C5q and HF: the pressure states eliminated from their own implicit update).

Dry friction (Borello–Dalla Vedova, see docs/theory.md) is treated as a set-valued force, so a
coarse step neither chatters nor leaves the jack stuck against a force it cannot hold:

* at rest: the jack stays at rest if the force at v' = 0 is within the static friction;
  otherwise it moves with dynamic friction opposing the motion;
* moving: dynamic friction opposes the motion; if the speed would change sign within the step,
  the jack stops when friction can absorb the momentum and the force (|F_h(0) − F_R +
  MJ/Δt·v| ≤ static friction), and otherwise reverses, with friction opposing the new motion.
"""

from __future__ import annotations

from .._jit import njit
from .friction import load_friction


@njit(cache=True, inline="always")
def _solve(rhs, a, b, lo, hi, den):
    """Root v' of den·v' = rhs + clip(a − b v', lo, hi), with den > 0 and b ≥ 0 [m/s]."""
    v = (rhs + a) / (den + b)
    f = a - b * v
    # the force saturated: it does not depend on v' on that branch
    v = (rhs + hi) / den if f > hi else v
    v = (rhs + lo) / den if f < lo else v
    return v


@njit(cache=True, inline="always")
def jack_speed(v, a, b, lo, hi, fr, m_dt, cj, fsj, fdj, eta_opp, eta_aid):
    """New jack speed [m/s] for one backward-Euler step with dry friction.

    Parameters
    ----------
    v : float
        Speed at the start of the step [m/s].
    a, b, lo, hi : float
        Hydraulic force at the end of the step, clip(a − b·v', lo, hi) [N], b [N s/m] ≥ 0.
    fr : float
        External load [N] (> 0 opposes motion towards +XJ).
    m_dt : float
        Moving mass over the step, MJ/dt [kg/s].
    cj, fsj, fdj : float
        Viscous coefficient [N s/m], static and dynamic dry friction [N].
    eta_opp, eta_aid : float
        Efficiencies under opposing and aiding load [-].
    """
    den = m_dt + cj
    f0 = hi if a > hi else (lo if a < lo else a)  # hydraulic force at v' = 0 (NaN propagates)
    if v == 0.0:
        s = 1.0 if f0 - fr > 0.0 else -1.0
        if abs(f0 - fr) <= fsj + load_friction(fr, s, eta_opp, eta_aid):
            return 0.0
    else:
        s = 1.0 if v > 0.0 else -1.0
        vn = _solve(m_dt * v - fr - s * (fdj + load_friction(fr, s, eta_opp, eta_aid)), a, b,
                    lo, hi, den)
        if s * vn >= 0.0:
            return vn
        # the speed would cross zero within the step: stop if friction can hold the jack
        hold = f0 - fr + m_dt * v
        s = 1.0 if hold > 0.0 else -1.0
        if abs(hold) <= fsj + load_friction(fr, s, eta_opp, eta_aid):
            return 0.0
    vn = _solve(m_dt * v - fr - s * (fdj + load_friction(fr, s, eta_opp, eta_aid)), a, b, lo, hi,
                den)
    return vn if s * vn > 0.0 else 0.0
