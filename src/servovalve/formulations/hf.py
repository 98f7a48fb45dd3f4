r"""High-fidelity four-edge valve on the bench: the port pressures P1, P2 are states.

Continuity per chamber (see docs/theory.md):

.. math::

    \frac{V_1}{\beta}\dot P_1 = Q_{S1} - Q_{1R} - A_1 v - C_{Lk} P_{12},\qquad
    \frac{V_2}{\beta}\dot P_2 = Q_{S2} - Q_{2R} + A_2 v + C_{Lk} P_{12}.

An open edge at a stalled jack makes a port very stiff (β/V·dQ/dΔp up to ~1e6 1/s), so the ports
and the jack speed are advanced together by backward Euler. The edge flows are linearised about
the iterate with their analytic conductances; the port update is then affine in the new speed v',
so the piston force A1·P1' − A2·P2' is affine in v' and the jack update solves it in closed form.

Two schemes share this code:

* ``KIND`` (default): **linearly implicit Euler** — one such linearisation about the state at the
  start of the step (a Rosenbrock-type one-step method: first order, L-stable, no iteration, so
  no convergence to check). Its difference to the converged backward-Euler solution is measured
  in docs/bench.md.
* ``KIND_NEWTON``: backward Euler solved by Newton to a residual of 1e-8·PS + 1e-3 Pa; a step
  that reaches :data:`MAXIT_NEWTON` iterations is counted as unconverged and its residual kept.

The cavitation floor P_cav is an active constraint: a port whose update would go below it is held
at P_cav and the other port (coupled through the cross-port leakage) is solved with it fixed, so
Newton does not cycle around the floor's kink. Chamber volumes are taken at the start of the step.
"""

from __future__ import annotations

from .._jit import njit
from ..bench.layout import prm
from ..valves.hf import edge_qg

KIND = 2
KIND_NEWTON = 3
STATES: tuple[str, ...] = ("p1", "p2")
MAXIT = 1
MAXIT_NEWTON = 20


@njit(cache=True, inline="always")
def _flows(c, xs, ps, pr, p1, p2):
    """Flows and conductances of the edges S1, 1R, S2, 2R at port pressures ``p1``, ``p2``."""
    kl, kt, kll, c2 = prm(c, "k_lam"), prm(c, "k_t"), prm(c, "k_l"), prm(c, "c2")
    q_s1, g_s1 = edge_qg(xs - prm(c, "lap_s1"), ps - p1, kl, kt, kll, c2)
    q_1r, g_1r = edge_qg(-xs - prm(c, "lap_1r"), p1 - pr, kl, kt, kll, c2)
    q_s2, g_s2 = edge_qg(-xs - prm(c, "lap_s2"), ps - p2, kl, kt, kll, c2)
    q_2r, g_2r = edge_qg(xs - prm(c, "lap_2r"), p2 - pr, kl, kt, kll, c2)
    return q_s1, g_s1, q_1r, g_1r, q_s2, g_s2, q_2r, g_2r


@njit(cache=True, inline="always")
def _volumes(c, xj):
    x = xj * prm(c, "varcap")
    return prm(c, "v0") + prm(c, "a1") * x, prm(c, "v0") - prm(c, "a2") * x


@njit(cache=True, inline="always")
def linearize(c, xs, psr, xj, z, zi, v_est):
    """Piston force (an − bn·v')/d [N] with the ports linearised about the iterate ``zi``.

    The port update is P' = P̂ + (D0 + Dv·v')/det (Newton on the backward-Euler residual, the
    v' term kept symbolic). A port at the cavitation floor whose free update (at the speed
    estimate ``v_est``) would go lower is held there (active constraint), the other port solved
    with it fixed.
    """
    pr = prm(c, "pr")
    ps = pr + psr
    clk = prm(c, "hclk")
    a1, a2 = prm(c, "a1"), prm(c, "a2")
    v1, v2 = _volumes(c, xj)
    kb = prm(c, "dt") * prm(c, "beta")
    k1 = kb / v1
    k2 = kb / v2
    x1, x2 = zi[0], zi[1]
    q_s1, g_s1, q_1r, g_1r, q_s2, g_s2, q_2r, g_2r = _flows(c, xs, ps, pr, x1, x2)
    ql = clk * (x1 - x2)
    j11 = 1.0 + k1 * (g_s1 + g_1r + clk)
    j22 = 1.0 + k2 * (g_s2 + g_2r + clk)
    c12 = k1 * clk
    c21 = k2 * clk
    r1 = z[0] - x1 + k1 * (q_s1 - q_1r - ql)  # -r1 at v' = 0
    r2 = z[1] - x2 + k2 * (q_s2 - q_2r + ql)
    det = j11 * j22 - c12 * c21
    # numerators over det; the piston flow enters as -k1 A1 v' (port 1) and +k2 A2 v' (port 2)
    n10 = j22 * r1 + c12 * r2
    n20 = c21 * r1 + j11 * r2
    n1v = c12 * k2 * a2 - j22 * k1 * a1
    n2v = j11 * k2 * a2 - c21 * k1 * a1
    if prm(c, "cavitation") != 0.0:
        pc = prm(c, "p_cav")
        inv = 1.0 / det
        pin1 = x1 <= pc and x1 + (n10 + n1v * v_est) * inv < pc
        pin2 = x2 <= pc and x2 + (n20 + n2v * v_est) * inv < pc
        if pin1 and pin2:
            n10, n20, n1v, n2v = (pc - x1) * det, (pc - x2) * det, 0.0, 0.0
        elif pin2:
            n20, n2v = (pc - x2) * det, 0.0
            n10, n1v = (r1 + c12 * (pc - x2)) * det / j11, -k1 * a1 * det / j11
        elif pin1:
            n10, n1v = (pc - x1) * det, 0.0
            n20, n2v = (r2 + c21 * (pc - x1)) * det / j22, k2 * a2 * det / j22
    an = (a1 * x1 - a2 * x2) * det + a1 * n10 - a2 * n20
    bn = a2 * n2v - a1 * n1v
    inf = 1e300 * 1e300
    # 1/det and 1/k1 are computed alongside the jack speed's division (off its chain)
    return an, bn, det, -inf, inf, (x1, x2, n10, n20, n1v, n2v, 1.0 / det, j11, j22, c12, c21,
                                    r1, r2, k1, k2, v1 / kb)


@njit(cache=True, inline="always")
def _update(c, aux, v):
    """New port pressures for speed ``v``; a port the update takes below the cavitation floor
    is held there and the other port re-solved with it fixed."""
    x1, x2, n10, n20, n1v, n2v, inv, j11, j22, c12, c21, r1, r2, k1, k2, ik1 = aux
    p1 = x1 + (n10 + n1v * v) * inv
    p2 = x2 + (n20 + n2v * v) * inv
    if prm(c, "cavitation") != 0.0:
        pc = prm(c, "p_cav")
        if p1 < pc and p2 < pc:
            p1 = pc
            p2 = pc
        elif p2 < pc:
            p2 = pc
            p1 = x1 + (r1 - k1 * prm(c, "a1") * v + c12 * (pc - x2)) / j11
            p1 = p1 if p1 > pc else pc
        elif p1 < pc:
            p1 = pc
            p2 = x2 + (r2 + k2 * prm(c, "a2") * v + c21 * (pc - x1)) / j22
            p2 = p2 if p2 > pc else pc
    return p1, p2


@njit(cache=True, inline="always")
def _residual(c, xs, psr, xj, z, p1, p2, v):
    """Backward-Euler residuals of the two ports [Pa] at (P1', P2', v') and the flow out of
    port 1 [m^3/s] there."""
    pr = prm(c, "pr")
    ps = pr + psr
    clk = prm(c, "hclk")
    v1, v2 = _volumes(c, xj)
    kb = prm(c, "dt") * prm(c, "beta")
    q_s1, _g1, q_1r, _g2, q_s2, _g3, q_2r, _g4 = _flows(c, xs, ps, pr, p1, p2)
    ql = clk * (p1 - p2)
    r1 = p1 - z[0] - kb / v1 * (q_s1 - q_1r - prm(c, "a1") * v - ql)
    r2 = p2 - z[1] - kb / v2 * (q_s2 - q_2r + prm(c, "a2") * v + ql)
    return r1, r2, q_s1 - q_1r


@njit(cache=True, inline="always")
def finish(c, aux, v, xs, psr, xj, z, zi):
    """Linearly implicit Euler: the new ports from the one linearisation; no residual."""
    p1, p2 = _update(c, aux, v)
    # the reported QJ is the port-1 balance of the update (no extra edge evaluation)
    qj = (p1 - z[0]) * aux[15] + prm(c, "a1") * v + prm(c, "hclk") * (p1 - p2)
    return (p1, p2, z[2], z[3]), p1 - p2, p1, p2, qj, 0.0


@njit(cache=True, inline="always")
def finish_newton(c, aux, v, xs, psr, xj, z, zi):
    """Backward Euler by Newton: new iterate and the worst port residual [Pa] (a port held at
    the floor that still wants to go lower is converged)."""
    p1, p2 = _update(c, aux, v)
    r1, r2, qj = _residual(c, xs, psr, xj, z, p1, p2, v)
    pc = prm(c, "p_cav")
    cav = prm(c, "cavitation") != 0.0
    e1 = 0.0 if (cav and p1 <= pc and r1 >= 0.0) else abs(r1)
    e2 = 0.0 if (cav and p2 <= pc and r2 >= 0.0) else abs(r2)
    return (p1, p2, z[2], z[3]), p1 - p2, p1, p2, qj, e1 if e1 > e2 else e2


@njit(cache=True, inline="always")
def tolerance(c, psr):
    """Newton tolerance on the port residuals [Pa]: 1e-8·(|PS| + |PR|) + 1e-3 Pa."""
    return 1e-8 * (abs(prm(c, "pr") + psr) + abs(prm(c, "pr"))) + 1e-3


def initial_slots(valve, xs0: float, psr0: float) -> dict[str, float]:
    """Port pressures at rest: the static solution at zero flow."""
    from ..params import ParameterError
    from ..valves import hf as _hf

    pr = valve.supply.pr
    p1, p2, flag = _hf.static_solve(xs0, 0.0, pr + psr0, pr, _hf.hf_args(valve.geometry,
                                                                          valve.fluid))
    if flag == _hf.NOT_CONVERGED:
        g = valve.geometry
        raise ParameterError(
            f"HF: the static solver found no converged port pressures for the initial state "
            f"(xS = {xs0:g} m, PSR = {psr0:g} Pa) with hf.c_r = {g.c_r:g} m, hf.w = {g.w:g} m, "
            f"laps (hf.lap_s1, lap_1r, lap_s2, lap_2r) = ({g.lap_s1:g}, {g.lap_1r:g}, "
            f"{g.lap_s2:g}, {g.lap_2r:g}) m, hf.clk = {g.clk:g} m^3/(s Pa), fluid.re_cr = "
            f"{valve.fluid.re_cr:g}: a nearly sealed valve; raise hf.c_r or reduce the laps")
    return {"p1": float(p1), "p2": float(p2)}
