r"""Checks before a run that warn, not refuse: an unstable position loop, an unresolved resonance,
a step coarse for the loop, a load beyond the supply's force.

A loop gain the parameter tables allow one by one can make the position loop unstable: the jack
then rides a large limit cycle set by the current saturation, slams into its end stops and its
trajectory is sensitive to every detail — including the time step, so it does not converge as dt
shrinks the way a stable run does. That is the physics of such a bench (an engineer may want to
see it), not a numerical failure, so it is not refused; but a user must know it before reading the
numbers.

The check linearises the loop about the centre, neglecting the jack's mass and the oil's
compliance (both only add phase lag, so they lower the limit further; the port models' gain
below is the turbulent orifice's, an upper bound of their small-signal gain at null, so for them
the warning errs on the safe side):

.. math::

    \dot z = A_E z + B_E u, \quad u = -\frac{k_{TM}\,G_A}{i_{max}}\,x_J, \quad
    \dot x_J = \frac{K_q}{A_J}\,x_S

with the EHSV state z and matrices (A_E, B_E) of :func:`~servovalve.bench.ehsv.ehsv_matrices`,
k_TM the torque-motor gain factor and K_q the valve's no-load flow gain at the highest supply of
the scenario: for the simplified models their own law's no-load flow per spool opening just off
null (GQ for the linear model, GQ·PSR/PSR_nom for A–C3, GQ·max(PSR, Pvap)/PSR_nom for C5 and
C5q), for the port models the turbulent orifice's Cd·w·sqrt(PSR/ρ). The product
K_v = G_A·k_TM·x_S,max/i_max·K_q/A_J [1/s] is the loop's velocity gain; the loop is unstable when
the 4×4 closed-loop matrix has an eigenvalue with a positive real part, and the critical K_v is
found by bisection on the gain (once per EHSV).

The second check concerns the models with hydraulic capacity (C5q, SQ, HF): a step longer than
1/ωh (ωh the jack's hydraulic natural frequency) cannot follow the hydraulic resonance. The
backward-Euler update stays stable (L-stable) and damps it instead, which keeps XJ accurate to the
tabulated step-size error but smooths the pressure ringing, so the user is told. The same holds,
more subtly, for a resolved but nearly undamped resonance: backward Euler adds a damping ratio of
about ωh·dt/2, and when that is many times the physical one the ringing — and a stick-slip motion
it drives against dry friction — decays numerically, and the trajectory converges only slowly.

Two more notes mark runs that stay stable but whose trajectory moves with dt at first order with a
large constant: a step longer than a tenth of the position loop's time constant 1/K_v (the
controller's one-step delay and the zero-order hold are each an O(K_v·dt) change of the loop), and
a load beyond the largest force the supply can hold (the jack is driven back through the valve,
cavitating, a non-smooth motion).
"""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["velocity_gain", "closed_loop_matrix", "critical_velocity_gain", "loop_advisories",
           "hydraulic_frequency", "hydraulic_damping", "resolution_advisories", "run_advisories",
           "loop_resolution_advisories", "load_advisories", "LOOP_STEPS_MIN", "ADVISORIES"]


def velocity_gain(model, scenario, valve=None) -> float:
    """The loop's velocity gain K_v [1/s] at the scenario's highest supply (see module docs)."""
    from ..valves.registry import get_model

    m = get_model(model)
    e, j, sc = scenario.ehsv, scenario.jack, scenario
    psr = max(float(sc.psr.max()), float(sc.supply.psr_nom))
    # the model's own law (its formulation's no_load_kq hook): the no-load flow per spool
    # opening just off null
    kq = m.strategy.hooks.no_load_kq(m, sc, valve, psr)
    area = min(j.a1, j.a2)
    return sc.controller.ga * e.tm_gain * e.xs_max / e.imax * kq / area


def closed_loop_matrix(ehsv, kv: float) -> np.ndarray:
    """The 4×4 matrix of the linearised loop for velocity gain ``kv`` [1/s], states
    (EHSV z with xS normalised by xS,max, y = k_TM·G_A·x_J/i_max): a balanced matrix, so its
    eigenvalues are accurate to the round-off of its largest rate."""
    from .ehsv import ehsv_matrices

    a, b = ehsv_matrices(ehsv)
    n = a.shape[0]
    t = np.ones(n)
    t[n - 1] = 1.0 / ehsv.xs_max  # xS -> xS / xS,max
    out = np.zeros((n + 1, n + 1))
    out[:n, :n] = a * t[:, None] / t[None, :]
    # with y = (k_tm ga / imax) xJ: u = -y and dy/dt = Kv xS / xS,max (only the product Kv
    # of the gains matters)
    out[:n, n] = -b * t
    out[n, n - 1] = kv
    return out


def _unstable(ehsv, kv: float) -> bool:
    m = closed_loop_matrix(ehsv, kv)
    # a pole at the origin (kv -> 0) must not count as unstable by round-off
    return bool(np.max(np.linalg.eigvals(m).real) > 1e-12 * np.max(np.abs(m)))


@functools.lru_cache(maxsize=256)
def critical_velocity_gain(ehsv) -> float:
    """The velocity gain [1/s] at which the linearised loop of ``ehsv`` loses stability (0 if
    the EHSV alone is unstable, inf if no gain destabilises it). Bisection in log scale to
    0.1 %; cached per EHSV, so a batch pays it once per distinct EHSV."""
    from .ehsv import ehsv_matrices

    poles = np.abs(np.linalg.eigvals(ehsv_matrices(ehsv)[0]))
    poles = poles[poles > 0.0]  # the 2nd-order variant leaves its unused slot at the origin
    lo, hi = float(np.min(poles)) * 1e-6, float(np.max(poles))
    if _unstable(ehsv, lo):  # the EHSV alone is unstable (refused elsewhere)
        return 0.0
    while not _unstable(ehsv, hi):
        hi *= 10.0
        if hi > 1e15:
            return math.inf
    while hi / lo > 1.001:
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if _unstable(ehsv, mid) else (mid, hi)
    return lo


def loop_advisories(model, scenario, valve=None, state=None) -> list[str]:
    """A warning message if the linearised position loop of ``model`` on ``scenario`` is
    unstable (see the module docstring), else nothing."""
    kv = velocity_gain(model, scenario, valve)
    kc = critical_velocity_gain(scenario.ehsv)
    if not kv > kc:
        return []
    ga = scenario.controller.ga
    name = getattr(model, "name", model)
    return [f"model {name}: the closed position loop is linearly unstable: its velocity gain "
            f"Kv = GA·k_TM·xS,max/imax·Kq/AJ = {kv:.4g} 1/s exceeds the limit {kc:.4g} 1/s set by "
            f"the EHSV's lag (jack mass and oil compliance neglected, which lower it further). "
            f"The jack will ride a limit cycle bounded by the current saturation, whose "
            f"trajectory depends strongly on every detail, the time step included (check it "
            f"converges as dt shrinks); lower controller.ga below "
            f"{ga * kc / kv:.4g} A/m for a stable loop"]


def hydraulic_frequency(scenario) -> float:
    """Undamped hydraulic natural frequency ωh = sqrt(β·(A1²/V1 + A2²/V2)/M) [rad/s] of the jack
    at mid-stroke (V1 = V2 = V0): the stiffest motion a compressible model must resolve."""
    j = scenario.jack
    return math.sqrt(scenario.fluid.beta * (j.a1 ** 2 + j.a2 ** 2) / j.v0 / j.mass)


def hydraulic_damping(model, scenario, valve=None, state=None) -> float:
    """Physical damping ratio [-] of the jack's hydraulic resonance at the initial state.

    Merritt's linearised valve-controlled piston: ζh = (Kce/A)·sqrt(β·M/Vt) +
    (cj/(4A))·sqrt(Vt/(β·M)), Vt = 2·V0, with Kce the flow-pressure coefficient of the valve at
    the initial spool position and port pressures (dQL/dPL with QL = (Q1 − Q2)/2, PL = P1 − P2;
    the C5q law's K/g for C5q) plus the cross-piston leakage; dry friction is not counted (it
    stops a ringing in finite time, but does not damp it linearly).
    """
    from ..valves.registry import get_model
    from . import layout as LY
    from .run import initial_state, run_valve

    m = get_model(model)
    sc = scenario
    v = valve or run_valve(m, sc)
    st = initial_state(m, sc, v) if state is None else state
    xs0 = float(st[LY.S.xs])
    psr0 = float(sc.psr(0.0))
    if m.strategy.has_ports:
        from ..valves import hf as H

        p1, p2 = float(st[LY.S.p1]), float(st[LY.S.p2])
        pr = sc.supply.pr
        args = H.hf_args(sc.hf, sc.fluid)
        d = max(1.0, 1e-6 * psr0)

        def net(k: int, p: float) -> float:
            q = H.port_flows(xs0, p, p2, pr + psr0, pr, args) if k == 1 else H.port_flows(
                xs0, p1, p, pr + psr0, pr, args)
            return q[0] - q[1] if k == 1 else q[2] - q[3]

        g1 = -(net(1, p1 + d) - net(1, p1 - d)) / (2 * d)
        g2 = -(net(2, p2 + d) - net(2, p2 - d)) / (2 * d)
        kce = 0.25 * (g1 + g2) + sc.hf.clk
    else:
        from ..valves.c5q import c5q_terms

        _pstar, k, g = c5q_terms(xs0, psr0, *v.gains.kernel_args())
        kce = k / g
    j = sc.jack
    return kce / j.area * math.sqrt(sc.fluid.beta * j.mass / (2.0 * j.v0)) + _viscous_damping(sc)


def _viscous_damping(scenario) -> float:
    """The viscous-friction part (cj/(4A))·sqrt(Vt/(β·M)), Vt = 2·V0, of :func:`hydraulic_damping`
    [-] (a lower bound of the whole, and needs no valve)."""
    j = scenario.jack
    return j.cj / (4.0 * j.area) * math.sqrt(2.0 * j.v0 / (scenario.fluid.beta * j.mass))


#: Backward Euler's numerical damping may exceed the physical one by this factor before a note
#: (30: the paper's bench, ζ ≈ 0.025, reaches 20 only where ωh·dt = 1 is noted anyway, so a
#: monitor-rate run of an ordinary bench is not flagged for a ringing it damps a little early).
NUMERICAL_DAMPING_FACTOR = 30.0


def resolution_advisories(model, scenario, valve=None, state=None) -> list[str]:
    """A note if ``model`` carries hydraulic capacity and the step cannot follow its hydraulic
    resonance: ωh·dt > 1 (unresolved), or backward Euler's numerical damping ζ_num ≈ ωh·dt/2
    more than :data:`NUMERICAL_DAMPING_FACTOR` times the physical damping ratio
    (:func:`hydraulic_damping`) — a nearly undamped ringing then decays numerically, and a
    trajectory that depends on it (stick-slip against dry friction) converges only slowly as dt
    shrinks. The update stays stable in both cases."""
    from ..valves.registry import get_model

    m = get_model(model)
    if not m.strategy.compressible:
        return []
    wh = hydraulic_frequency(scenario)
    dt = scenario.numerics.dt
    fh = f"{wh / (2 * math.pi):.4g} Hz"
    if wh * dt > 1.0:
        return [f"model {m.name}: the step dt = {dt:.3g} s does not resolve the hydraulic "
                f"resonance (f_h = sqrt(β·(A1²+A2²)/(V0·M))/2π = {fh}, ωh·dt = "
                f"{wh * dt:.3g}): the implicit update stays stable but damps the oscillation "
                f"numerically, so pressures do not ring as they physically would and fast "
                f"transients are smoothed (the XJ error per step size is tabulated in "
                f"docs/bench.md); for the resonance itself use dt <= {1.0 / wh:.3g} s"]
    znum = 0.5 * wh * dt
    # the viscous part alone suffices (cheap: no valve, no initial state)
    if znum <= NUMERICAL_DAMPING_FACTOR * _viscous_damping(scenario):
        return []
    zeta = hydraulic_damping(m, scenario, valve, state)
    if znum <= NUMERICAL_DAMPING_FACTOR * zeta:
        return []
    return [f"model {m.name}: the hydraulic resonance (f_h = {fh}) is nearly undamped "
            f"(ζ = {zeta:.3g} from the valve's flow-pressure coefficient at the initial state, "
            f"leakage and viscous friction) and the step's numerical damping ζ_num ≈ ωh·dt/2 = "
            f"{znum:.3g} is {znum / zeta:.3g}× larger: the implicit update stays stable but "
            f"damps the ringing numerically, so it decays faster than it physically would, and "
            f"a motion that depends on it (stick-slip against dry friction) converges only "
            f"slowly as dt shrinks; dt <= {2 * zeta / wh:.3g} s makes the "
            f"numerical damping no larger than the physical one"]


#: Fewest steps per time constant 1/K_v of the position loop before a note: the controller
#: reads XJ one step late and holds the current over the step, each an O(K_v·dt) relative error
#: of the loop's response, so ten steps keep it to a few percent.
LOOP_STEPS_MIN = 10.0


def loop_resolution_advisories(model, scenario, valve=None, state=None) -> list[str]:
    """A note if the step is coarse for the position loop itself: 1/K_v shorter than
    :data:`LOOP_STEPS_MIN` steps (stable, but first order with a large error constant)."""
    kv = velocity_gain(model, scenario, valve)
    dt = scenario.numerics.dt
    if not kv * dt > 1.0 / LOOP_STEPS_MIN:
        return []
    name = getattr(model, "name", model)
    return [f"model {name}: the step dt = {dt:.3g} s is coarse for the position loop: its time "
            f"constant 1/Kv = {1.0 / kv:.3g} s (Kv = GA·k_TM·xS,max/imax·Kq/AJ = {kv:.4g} 1/s) "
            f"is only {1.0 / (kv * dt):.3g} steps, so the controller's one-step delay and the "
            f"current held over the step change the loop's response by about Kv·dt = "
            f"{kv * dt:.3g} of itself and the trajectory moves with dt (first order); use "
            f"dt <= {1.0 / (LOOP_STEPS_MIN * kv):.3g} s"]


def load_advisories(model, scenario, valve=None, state=None) -> list[str]:
    """A note if the load exceeds the largest force the supply can hold, A·(PR + max PSR) on the
    smaller piston area: the jack is then driven back through the valve, one chamber far above
    the supply and the other at the cavitation floor, a motion whose trajectory converges only
    at first order with a large constant as dt shrinks."""
    sc = scenario
    f_load = float(np.max(np.abs(sc.fr.v)))
    f_sup = min(sc.jack.a1, sc.jack.a2) * (sc.supply.pr + float(sc.psr.max()))
    if not f_load > f_sup:
        return []
    name = getattr(model, "name", model)
    return [f"model {name}: the load max|FR| = {f_load:.4g} N exceeds the largest force the "
            f"supply can hold, A·(PR + max PSR) = {f_sup:.4g} N: the jack is driven back "
            f"through the valve (one chamber above the supply, the other at the cavitation "
            f"floor), and that motion depends on the step at first order with a large constant "
            f"(check the result at dt/4)"]


#: The pre-run checks: (what a run has, the check), in the order they are warned.
ADVISORIES = (("an unstable position loop", loop_advisories),
              ("an unresolved hydraulic resonance", resolution_advisories),
              ("a step coarse for the position loop", loop_resolution_advisories),
              ("a load beyond the supply's force", load_advisories))


def run_advisories(model, scenario, valve=None, state=None) -> list[str]:
    """Every pre-run warning of this module (:data:`ADVISORIES`) for ``model`` on
    ``scenario``."""
    return [msg for _what, check in ADVISORIES for msg in check(model, scenario, valve, state)]
