r"""Two chambers with port pressures on the bench: the implicit update shared by HF and SQ.

Every model with port pressures has the same chamber continuity (docs/theory.md §5.8, §5.9),

.. math::

    \frac{V_1}{\beta}\dot P_1 - \dot V_{v1} = Q_1(x_S, P_1) - A_1 v - C_{Lk} P_{12},\qquad
    \frac{V_2}{\beta}\dot P_2 - \dot V_{v2} = Q_2(x_S, P_2) + A_2 v + C_{Lk} P_{12},

with Q_1 = Q_S1 − Q_1R, Q_2 = Q_S2 − Q_2R the valve's net flows into the ports, and differs only
in the valve's flow law. This module takes each port's net valve flow and its conductance at the
iterate and does the rest: the backward-Euler step of the two ports linearised about the
iterate (one 2×2 solve, the new jack speed v' kept symbolic, so the piston force
A1·P1' − A2·P2' is affine in v'), the cavitation floor P_cav, and the update once v' is known.

**Cavitation** (``cavitation`` = 1) is a complementarity condition per chamber: either the oil is
liquid (void volume Vv = 0, P ≥ P_cav) or the chamber holds a void (Vv > 0) at P = P_cav.

* ``cav_void`` = 1 (default), **mass-conserving void**: the void volumes are the formulation slots
  z2, z3. While Vv > 0 the pressure stays at P_cav and dVv/dt = −(net oil inflow); when the inflow
  has refilled the void, the pressure equation resumes, with the void of the start of the step
  absorbed first. In a step, the backward-Euler balance of each chamber,
  V/β·(P' − P) − (Vv' − Vv) = Δt·(net inflow at P'), holds exactly; the chamber is liquid
  (Vv' = 0) or cavitated (P' = P_cav, Vv' ≥ 0), whichever makes the pair consistent. The pair of
  chambers is a linear complementarity problem with an M-matrix (positive diagonal, non-positive
  coupling through the cross-port leak), solved exactly: the free (liquid) solution first; a
  chamber that falls below P_cav is held there and the other re-solved; if both fall below, the
  held pair is kept unless one of its voids comes out negative, in which case that chamber is
  liquid (Chandrasekaran's pivoting, which terminates in one step for two chambers).
* ``cav_void`` = 0, **clip**: a port whose update would go below P_cav is held there with no void
  recorded: the oil the chamber would have needed is created (the earlier behaviour, kept for
  comparisons).

Chamber volumes are taken at the start of the step.
"""

from __future__ import annotations

from .._jit import njit
from ..bench.layout import prm


@njit(cache=True, inline="always")
def volumes(c, xj):
    """Chamber volumes V1, V2 [m^3] at jack position ``xj`` (at mid-stroke if not variable)."""
    x = xj * prm(c, "varcap")
    return prm(c, "v0") + prm(c, "a1") * x, prm(c, "v0") - prm(c, "a2") * x


@njit(cache=True, inline="always")
def _modes(pc, x1, x2, d10, d20, d1v, d2v, j11, j22, c12, c21, r1, r2, k1a1, k2a2, v, void):
    """Held ports at speed ``v``: (hold1, hold2) from the free solution (see module docstring)."""
    p1 = x1 + d10 + d1v * v
    p2 = x2 + d20 + d2v * v
    h1 = p1 < pc
    h2 = p2 < pc
    if void and h1 and h2:
        # both below the floor: keep the pair held unless one of its voids would be negative
        w1 = j11 * (pc - x1) - c12 * (pc - x2) - (r1 - k1a1 * v)
        w2 = j22 * (pc - x2) - c21 * (pc - x1) - (r2 + k2a2 * v)
        if w1 < 0.0:
            h1 = False
        elif w2 < 0.0:
            h2 = False
    return h1, h2


@njit(cache=True, inline="always")
def linearize(c, clk, f1, n1, s1, f2, n2, s2, xj, z, zi, v_est):
    """Piston force (a − b·v')/d [N] with the ports linearised about the iterate ``zi``.

    Parameters
    ----------
    clk : float
        Cross-port leakage coefficient [m^3/(s Pa)].
    f1, f2 : float
        Net valve flows into ports 1 and 2 at the iterate, Q_S1 − Q_1R and Q_S2 − Q_2R [m^3/s].
    n1, s1, n2, s2 : float
        Their conductances −dQ/dP [m^3/(s Pa)] as fractions n/s with s > 0 (HF: s = 1): each
        port's equation is solved multiplied by its s, which gives the same update and lets a
        flow law with a common denominator (SQ) do without a division per edge.
    xj : float
        Jack position at the start of the step [m].
    z, zi : tuple
        Slots at the start of the step and at the iterate (P1, P2 [Pa], Vv1, Vv2 [m^3]).
    v_est : float
        Speed estimate [m/s] that decides which ports are held at the floor in the force.
    """
    a1, a2 = prm(c, "a1"), prm(c, "a2")
    v1, v2 = volumes(c, xj)
    kb = prm(c, "dt") * prm(c, "beta")
    idt = 1.0 / prm(c, "dt")  # loop-invariant
    # k = dt beta / V of both chambers with one division (the divider is the step's bottleneck)
    iv = kb / (v1 * v2)
    k1 = v2 * iv
    k2 = v1 * iv
    x1, x2 = zi[0], zi[1]
    ql = clk * (x1 - x2)
    # Newton on r(P) = P - P_old - k (f(P) + g v') + (beta/V) Vv_old: J d = -r, v' symbolic;
    # row i multiplied by s_i (exact for s = 1)
    # (grouped so that the valve's terms, which wait for the spool position, enter last)
    j11 = s1 * (1.0 + k1 * clk) + k1 * n1
    j22 = s2 * (1.0 + k2 * clk) + k2 * n2
    c12 = k1 * clk * s1
    c21 = k2 * clk * s2
    k1a1 = k1 * a1 * s1
    k2a2 = k2 * a2 * s2
    # the void of the start of the step is refilled first (its slots stay 0 in clip mode)
    r1 = s1 * (z[0] - x1 - k1 * (ql + z[2] * idt)) + (s1 * k1) * f1  # -r1 at v' = 0
    r2 = s2 * (z[1] - x2 + k2 * (ql - z[3] * idt)) + (s2 * k2) * f2
    det = j11 * j22 - c12 * c21
    inv = 1.0 / det
    # d = d0 + dv v': the piston flow enters as -k1 A1 v' (port 1) and +k2 A2 v' (port 2);
    # n.. = det·d.. (Cramer's numerators)
    n10 = j22 * r1 + c12 * r2
    n20 = c21 * r1 + j11 * r2
    n1v = c12 * k2a2 - j22 * k1a1
    n2v = j11 * k2a2 - c21 * k1a1
    d10 = n10 * inv
    d20 = n20 * inv
    d1v = n1v * inv
    d2v = n2v * inv
    # the liquid force over the determinant, (fa - fb v')/det: the jack update then divides
    # once, and 1/det (for the ports' update) is computed beside it, off the dependency chain
    fa = (a1 * x1 - a2 * x2) * det + (a1 * n10 - a2 * n20)
    fb = a2 * n2v - a1 * n1v
    fd = det
    # the free (liquid) update, kept for the void model's pivoting in :func:`update`
    d10f, d20f, d1vf, d2vf = d10, d20, d1v, d2v
    if prm(c, "cavitation") != 0.0:
        pc = prm(c, "p_cav")
        if prm(c, "cav_void") != 0.0:
            pin1, pin2 = _modes(pc, x1, x2, d10, d20, d1v, d2v, j11, j22, c12, c21, r1, r2,
                                k1a1, k2a2, v_est, True)
        else:
            pin1 = x1 <= pc and x1 + d10 + d1v * v_est < pc
            pin2 = x2 <= pc and x2 + d20 + d2v * v_est < pc
        if pin1 or pin2:
            if pin1 and pin2:
                d10, d20, d1v, d2v = pc - x1, pc - x2, 0.0, 0.0
            elif pin2:
                d20, d2v = pc - x2, 0.0
                d10, d1v = (r1 + c12 * d20) / j11, -k1a1 / j11
            else:
                d10, d1v = pc - x1, 0.0
                d20, d2v = (r2 + c21 * d10) / j22, k2a2 / j22
            # a held port: the force as (fa - fb v')/1 (this update has divided already)
            fa = a1 * (x1 + d10) - a2 * (x2 + d20)
            fb = a2 * d2v - a1 * d1v
            fd = 1.0
    inf = 1e300 * 1e300
    return fa, fb, fd, -inf, inf, (x1, x2, d10, d20, d1v, d2v, j11, j22, c12, c21, r1, r2, k1, k2,
                                  clk, d10f, d20f, d1vf, d2vf, k1a1, k2a2, s1, s2)


@njit(cache=True, inline="always")
def update(c, aux, v):
    """New port pressures [Pa] and void volumes [m^3] for speed ``v`` (module docstring)."""
    (x1, x2, d10, d20, d1v, d2v, j11, j22, c12, c21, r1, r2, k1, k2, clk,
     d10f, d20f, d1vf, d2vf, k1a1, k2a2, s1, s2) = aux
    p1 = x1 + d10 + d1v * v
    p2 = x2 + d20 + d2v * v
    vv1 = 0.0
    vv2 = 0.0
    if prm(c, "cavitation") != 0.0:
        pc = prm(c, "p_cav")
        if prm(c, "cav_void") != 0.0:
            # pivot from the free update (the force's held ports were chosen at the estimate)
            h1, h2 = _modes(pc, x1, x2, d10f, d20f, d1vf, d2vf, j11, j22, c12, c21, r1, r2, k1a1,
                            k2a2, v, True)
            p1 = x1 + d10f + d1vf * v
            p2 = x2 + d20f + d2vf * v
            if h1 and h2:
                p1 = pc
                p2 = pc
            elif h2:
                p2 = pc
                p1 = x1 + (r1 - k1a1 * v + c12 * (pc - x2)) / j11
            elif h1:
                p1 = pc
                p2 = x2 + (r2 + k2a2 * v + c21 * (pc - x1)) / j22
            # a held chamber's void is what its linearised balance leaves unfilled:
            # Vv' = -(V/beta) rho, rho the liquid residual at the held pressure (row scale s)
            dt = prm(c, "dt")
            if h1:
                vv1 = (j11 * (pc - x1) - c12 * (p2 - x2) - (r1 - k1a1 * v)) * dt / (k1 * s1)
                vv1 = vv1 if vv1 > 0.0 else 0.0  # rounding only: the pivoting makes it >= 0
            if h2:
                vv2 = (j22 * (pc - x2) - c21 * (p1 - x1) - (r2 + k2a2 * v)) * dt / (k2 * s2)
                vv2 = vv2 if vv2 > 0.0 else 0.0
        elif p1 < pc and p2 < pc:
            p1 = pc
            p2 = pc
        elif p2 < pc:
            p2 = pc
            p1 = x1 + (r1 - k1a1 * v + c12 * (pc - x2)) / j11
            p1 = p1 if p1 > pc else pc
        elif p1 < pc:
            p1 = pc
            p2 = x2 + (r2 + k2a2 * v + c21 * (pc - x1)) / j22
            p2 = p2 if p2 > pc else pc
    return p1, p2, vv1, vv2


@njit(cache=True, inline="always")
def finish(c, aux, v, xj, z):
    """Linearly implicit Euler: new slots, P12, P1, P2, QJ and residual 0 (no iteration)."""
    clk = aux[14]
    p1, p2, vv1, vv2 = update(c, aux, v)
    # the reported QJ is the port-1 balance of the linearised update (no extra edge evaluation):
    # V1/beta (P1' - P1) - (Vv1' - Vv1) = dt (QJ - A1 v' - CLk P12')
    # (multiplications by loop-invariant reciprocals: no division in the step)
    idt = 1.0 / prm(c, "dt")
    v1b = (prm(c, "v0") + prm(c, "a1") * (xj * prm(c, "varcap"))) * (1.0 / prm(c, "beta"))
    qj = ((p1 - z[0]) * v1b - (vv1 - z[2])) * idt + prm(c, "a1") * v + clk * (p1 - p2)
    return (p1, p2, vv1, vv2), p1 - p2, p1, p2, qj, 0.0
