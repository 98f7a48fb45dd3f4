"""Jack dry friction: Borello–Dalla Vedova discontinuous algorithm (docs/theory.md §7.5, [std]).

* stopped and |F_active| <= F_static      -> stays stopped (friction balances the active force);
* stopped and |F_active| >  F_static      -> breaks away with F_dynamic·sgn(F_active);
* moving                                  -> F_dynamic·sgn(DXJ);
* a velocity that would cross zero within a step stops (it is set to exactly zero).

F_active is the force that would accelerate the mass at rest: A1·P1 − A2·P2 − FR (for the
pressure-formulation models, AJ·P12 evaluated at DXJ = 0, minus FR).

Optional load-dependent friction through efficiencies: a load FR that opposes the motion adds
|FR|·(1/EtO − 1), one that aids it adds |FR|·(1/EtA − 1); efficiencies of 1 switch it off.
"""

from __future__ import annotations

from .._jit import njit

__all__ = ["load_friction", "friction_force", "stop_on_reversal"]


@njit(cache=True, inline="always")
def load_friction(fr, direction, eta_opp, eta_aid):
    """Load-dependent dry friction [N] for motion in ``direction`` (+1/−1) against load ``fr`` [N].

    FR > 0 opposes motion towards +XJ, so the load opposes when direction·FR > 0.
    """
    if direction * fr > 0.0:
        return abs(fr) * (1.0 / eta_opp - 1.0)
    return abs(fr) * (1.0 / eta_aid - 1.0)


@njit(cache=True, inline="always")
def friction_force(v, f_active, fsj, fdj, fr, eta_opp, eta_aid):
    """Friction state for the coming step.

    Parameters
    ----------
    v : float
        Jack speed at the start of the step [m/s].
    f_active : float
        Active force at rest [N].
    fsj, fdj : float
        Static and dynamic dry friction [N].
    fr : float
        External load [N].
    eta_opp, eta_aid : float
        Efficiencies under opposing / aiding load [-].

    Returns
    -------
    direction : float
        +1 or −1 for the sign of the motion in this step; 0 when the jack stays stuck.
    ff : float
        Friction force [N] acting against +XJ (subtract it from the active force).
    """
    if v == 0.0:
        s = 1.0 if f_active > 0.0 else -1.0
        if abs(f_active) <= fsj + load_friction(fr, s, eta_opp, eta_aid):
            return 0.0, f_active
        return s, (fdj + load_friction(fr, s, eta_opp, eta_aid)) * s
    s = 1.0 if v > 0.0 else -1.0
    return s, (fdj + load_friction(fr, s, eta_opp, eta_aid)) * s


@njit(cache=True, inline="always")
def stop_on_reversal(direction, v_new):
    """Zero a velocity that crossed zero during the step (the jack sticks) [m/s]."""
    if direction * v_new < 0.0:
        return 0.0
    return v_new
