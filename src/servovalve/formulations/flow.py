r"""Flow formulation with hydraulic capacity (model C5q): P12 is a state.

Continuity of the two chambers (see docs/theory.md):

.. math:: C_h\,\dot P_{12} = Q_J(x_S, P_{12}, P_{SR}) - A_J \dot X_J,\qquad
          C_h = \frac{V_1 V_2}{\beta (V_1 + V_2)},

with the C5q law Q_J = (P*·xS − K·P12)/g, g = GPQ·xSS, K = max(|xS|, xSS) + CLk·g (written once,
in :func:`~servovalve.valves.c5q.c5q_terms`). The jack velocity and P12 are advanced together by
backward Euler (L-stable: the ≈ 340 Hz hydraulic oscillator stays stable at any step, and is
damped, not amplified, when the step is coarse). Eliminating P12' gives P12' = (na − nb·v')/d, so
the piston force is affine in the new speed, and the coupled 2×2 update has a closed form with one
division on the step's dependency chain. The chamber volumes are taken at the start of the step.
"""

from __future__ import annotations

from .._jit import njit
from ..bench.layout import prm
from ..valves.c5q import c5q_k_parts, c5q_terms

KIND = 1
STATES: tuple[str, ...] = ("p12",)
MAXIT = 1
#: the piston force has bounds (P12 is a state, unbounded)
SATURATES = False


@njit(cache=True, inline="always")
def linearize(c, xs, psr, xj, z, zi, v_est):
    """Piston force (an − bn·v')/d [N] (no saturation) and the terms :func:`finish` needs."""
    pstar, k, g = c5q_terms(xs, psr, prm(c, "gp"), prm(c, "gq"), prm(c, "xss"), prm(c, "clk"),
                            prm(c, "pvap"))
    x = xj * prm(c, "varcap")
    aj = prm(c, "aj")
    v1 = prm(c, "v0") + prm(c, "a1") * x
    v2 = prm(c, "v0") - prm(c, "a2") * x
    # C_h (P' - P)/dt = (P* xS - K P')/g - AJ v', multiplied through by beta (V1 + V2) g:
    # P' = (na - nb v')/d
    cg = v1 * v2 * g
    wdt = prm(c, "dt") * prm(c, "beta") * (v1 + v2)
    # d = cg + wdt·K with K = max(|xS|, xSS) + CLk·g, split so that the spool position enters
    # d through one multiply-add (d is on the step's dependency chain)
    m, kl = c5q_k_parts(xs, prm(c, "xss"), prm(c, "clk"), g)
    d = (cg + wdt * kl) + wdt * m
    na = cg * z[0] + wdt * pstar * xs
    nb = wdt * g * aj
    inf = 1e300 * 1e300
    return aj * na, aj * nb, d, -inf, inf, (na, nb, 1.0 / d, pstar, k, g)


@njit(cache=True, inline="always")
def finish(c, aux, v, xs, psr, xj, z, zi):
    """New P12 slot, P12, P1, P2 (not modelled), QJ = (P*·xS − K·P12')/g, residual 0."""
    na, nb, inv, pstar, k, g = aux
    p12 = (na - nb * v) * inv  # 1/d was computed alongside the speed's division
    return (p12, z[1], z[2], z[3]), p12, 0.0, 0.0, (pstar * xs - k * p12) / g, 0.0


def initial_slots(valve, xs0: float, psr0: float) -> dict[str, float]:
    """P12 at rest: the steady C5q pressure at zero flow (= C5's)."""
    from ..valves.c5q import c5q_steady_p12

    return {"p12": float(c5q_steady_p12(xs0, 0.0, psr0, *valve.gains.kernel_args()))}
