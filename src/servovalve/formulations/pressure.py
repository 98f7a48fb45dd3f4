r"""Pressure formulation (linear, A, C1, C2, C3, C5): P12 = clip(α − β·QJ, ±Psat), incompressible.

The valve law (:func:`~servovalve.valves.simplified.pressure_affine`) gives P12 as an affine,
saturated function of the regulated flow QJ = AJ·DXJ. On the bench the piston force is then an
affine, saturated function of the new jack speed v',

.. math:: F_h(v') = A_J\,\mathrm{clip}(\alpha - \beta A_J v',\ \pm P_{sat}),

(kept as numerator and denominator, :func:`~servovalve.valves.simplified.pressure_terms`)

which the jack update solves implicitly in closed form (backward Euler on the velocity). The
counter-reaction AJ²·β/MJ ≈ 3e5 1/s makes an explicit update unstable at any useful step; the
implicit one is L-stable, so it stays stable and non-oscillating at dt = 1e-3 s. No state of its
own: the formulation slots are unused.
"""

from __future__ import annotations

from .._jit import njit
from ..bench.layout import prm
from ..valves.simplified import clip_pressure, pressure_terms

KIND = 0
STATES: tuple[str, ...] = ()
MAXIT = 1
#: the piston force has bounds (the valve laws of C1, C2, C3 saturate P12)
SATURATES = True


@njit(cache=True, inline="always")
def linearize(c, xs, psr, xj, z, zi, v_est):
    """Piston force clip((an − bn·v')/d, lo, hi) [N] of the new speed v' [m/s]."""
    na, nb, d, ps = pressure_terms(int(prm(c, "code")), xs, psr, prm(c, "gp"), prm(c, "gq"),
                                   prm(c, "xss"), prm(c, "clk"), prm(c, "pvap"))
    aj = prm(c, "aj")
    return aj * na, aj * aj * nb, d, -aj * ps, aj * ps, (na, nb, d, ps)


@njit(cache=True, inline="always")
def finish(c, aux, v, xs, psr, xj, z, zi):
    """New slots, P12, P1, P2, QJ and the step residual (0: closed form) after the jack update."""
    na, nb, d, ps = aux
    qj = prm(c, "aj") * v
    p12 = clip_pressure((na - nb * qj) / d, ps)
    return z, p12, 0.0, 0.0, qj, 0.0


def initial_slots(valve, xs0: float, psr0: float) -> dict[str, float]:
    """No state of its own."""
    return {}
