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

import math

from .._jit import njit
from ..bench.layout import prm
from ..valves.c5q import c5q_flow, c5q_k_parts, c5q_steady_p12, c5q_terms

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
    from .._jit import python_twin
    from ..valves.c5q import c5q_steady_p12

    # one scalar of the compiled law, interpreted: packing a run loads no compiled code
    return {"p12": float(python_twin(c5q_steady_p12)(xs0, 0.0, psr0,
                                                      *valve.gains.kernel_args()))}


# --------------------------------------------------------------------------------------------
# Hooks of the features (see servovalve.formulations); Python, numpy
# --------------------------------------------------------------------------------------------

REFUSALS = {
    "line": ("model {model} has no port pressures to connect a line to (flow "
             "formulation: one state P12 for both chambers); "
             "lines between valve and jack need a model with port pressures (HF, SQ)"),
    "leakage": ("model {model} has no supply-to-return path: its leak CLk·P12 runs between the "
                "control ports and vanishes at null, so it has no internal-leakage curve; the "
                "models with four metering edges have one"),
}
LINEAR_OUTPUTS: tuple[str, ...] = ()
PROGPY_SLOTS: tuple[tuple[str, str], ...] = (("p12", "z0"),)
PROGPY_OUTPUTS: tuple[str, ...] = ("p12",)
#: port connectors of a valve FMU whose law gives the flows into the ports (C5q, HF, SQ)
VALVE_FMU_INPUTS = (("p1", "Pa", "chamber-1 (port A) pressure (gauge)", None, None),
                    ("p2", "Pa", "chamber-2 (port B) pressure (gauge)", None, None),
                    "psr")
VALVE_FMU_OUTPUTS = (("q1", "m^3/s", "flow from the valve into chamber 1", None, None),
                     ("q2", "m^3/s", "flow from the valve into chamber 2", None, None))


def steady_p12(model, valve, xs, qj, psr):
    """Steady P12 [Pa] of the C5q law over broadcast arrays, flags 0."""
    import numpy as np

    from ..valves.c5q import c5q_steady_p12_ufunc

    p12 = c5q_steady_p12_ufunc(xs, qj, psr, *valve.gains.kernel_args())
    return p12, np.zeros(np.shape(p12), dtype=np.int8)


def zero_flow_force(model, valve, jack, psr: float):
    """xs -> (AJ·P12(xs, QJ = 0) [N], NaN, NaN, 0)."""
    import math

    from ..valves.c5q import c5q_steady_p12

    g = valve.gains.kernel_args()

    def f(xs):
        return jack.area * c5q_steady_p12(xs, 0.0, psr, *g), math.nan, math.nan, 0
    return f


def operating_p12(model, valve, jack, xs: float, psr: float, point) -> float:
    """P12 = F/AJ."""
    return point[0] / jack.area


def valve_coefficients(model, valve, op):
    """Kq, Kc, Kpsr of the C5q flow law (:func:`~servovalve.valves.c5q.c5q_partials`)."""
    from ..valves.c5q import c5q_partials

    kq, kc, kpsr = c5q_partials(op.xs, op.p12, op.psr, *valve.gains.kernel_args())
    return kq, kc, kpsr, "analytic (closed-form C5q flow law)", {}


def linear_rows(model, valve, scenario, op, vc, cv, a, b, c, d) -> None:
    """C_h(XJ)·dP12/dt = Kq·δxS − Kc·δP12 + Kpsr·δPSR − AJ·δv; the jack sees AJ·δP12."""
    from ..valves.c5q import capacity

    j = scenario.jack
    aj = j.area
    ch = capacity(op.xj, j.a1, j.a2, j.v0, valve.fluid.beta, scenario.numerics.variable_capacity)
    a[4, 4] = -cv / j.mass
    a[4, 5] = aj / j.mass
    a[5, 2] = vc.kq / ch
    a[5, 4] = -aj / ch
    a[5, 5] = -vc.kc / ch
    b[5, 2] = vc.kpsr / ch
    c[3, 5] = 1.0
    c[4, 2], c[4, 5], d[4, 2] = vc.kq, -vc.kc, vc.kpsr


def no_load_kq(model, scenario, valve, psr: float) -> float:
    """No-load flow per spool opening just off null, P*/g [m^2/s]."""
    from .._jit import python_twin
    from ..valves.c5q import c5q_terms

    g = (valve or scenario.valve()).gains  # valve None: the scenario's
    # one scalar of the compiled law, interpreted: a pre-run check loads no compiled code
    pstar, _k, gg = python_twin(c5q_terms)(1e-3 * g.xss, psr, *g.kernel_args())
    return pstar / gg


def guard_pressure(model, scenario, valve, v_abs: float, xs_stop: float) -> float:
    """The water hammer of the guard's speed, v_abs·sqrt(M·beta/V_min) [Pa] (every model with
    hydraulic capacity)."""
    j = scenario.jack
    return guard_law(0, j.a1, j.a2, j.mass, valve.fluid.beta, j.v0, j.xj_max, v_abs, xs_stop,
                     0.0, *valve.gains.kernel_args())


#: Scenario parameters the native export lets a user tune for this formulation's models,
#: besides the bench's own (servovalve.native.derive): the gains its law reads, the return
#: pressure (the guard's); :func:`native_rest_p12` re-derives its state at rest.
NATIVE_TUNABLE = ("gains.gp", "gains.gq", "gains.clk", "gains.pvap", "gains.psr_nom",
                  "supply.pr")


def native_rest_p12(code, xs0, psr0, gp, gq, xss, clk, pvap):
    """P12 at rest [Pa] of :func:`initial_slots` from plain floats (the native export compiles
    it)."""
    return c5q_steady_p12(xs0, 0.0, psr0, gp, gq, xss, clk, pvap)


def guard_law(code, a1, a2, mass, beta, v0, xj_max, v_abs, xs_stop, psr_top, gp, gq, xss, clk,
              pvap):
    """:func:`guard_pressure` of plain floats (one signature for every formulation's
    ``guard_law``; ``psr_top`` [Pa] the highest supply, here unused). The native export
    compiles it."""
    v_min = max(v0 - max(a1, a2) * xj_max, 1e-3 * v0)
    return v_abs * math.sqrt(mass * beta / v_min)


def flow_at_p12(model, valve, xs, p12, psr: float):
    """QJ = (P*·xS − K·P12)/g directly, flags 0."""
    import numpy as np

    from ..valves.c5q import c5q_flow_ufunc

    qj = np.asarray(c5q_flow_ufunc(xs, p12, np.full(xs.size, float(psr)),
                                   *valve.gains.kernel_args()), dtype=float)
    return qj, np.zeros(xs.size, dtype=np.int8)


def rig_caveat(model) -> str | None:
    """The C5q flow does not follow an orifice's square root."""
    return ("this model's flow scales linearly with the valve drop (not as its square root), so "
            "its rated flow at the rated drop is not an orifice's")


def gain_fit_law(model):
    """The C5q steady P12 f(xs, qj, psr, gp, gq, xss, clk, pvap)."""
    from ..valves.c5q import c5q_steady_p12_ufunc

    return c5q_steady_p12_ufunc


@njit(cache=True)
def valve_law(xs, u, g):
    """The valve FMU's law, compiled (the Python FMU and the native export call it): flows
    into the ports (q1, q2) [m^3/s], q1 = QJ(xS, P1 − P2) = −q2, at spool position ``xs`` [m];
    ``u`` = (p1, p2, psr) [Pa] (``VALVE_FMU_INPUTS`` order), ``g`` = :func:`valve_law_args`."""
    qj = c5q_flow(xs, u[0] - u[1], u[2], g[0], g[1], g[2], g[3], g[4])
    return qj, -qj


def valve_law_values(code, gains, hfa, own):
    """The constants of :func:`valve_law` of plain floats: ``gains`` = (gp, gq, xss, clk,
    pvap) as they are. :func:`valve_law_args` calls it and the native valve export compiles
    it."""
    return (gains[0], gains[1], gains[2], gains[3], gains[4])


def valve_law_args(model, valve):
    """The constants of :func:`valve_law`: (gp, gq, xss, clk, pvap)."""
    import numpy as np

    return np.array(valve_law_values(model.code, valve.gains.kernel_args(), (), ()),
                    dtype=float)


def valve_fmu_law(model, valve):
    """(xs, inputs) -> flows into the ports, q1 = QJ(xS, P1 − P2), q2 = −q1
    (:func:`valve_law`)."""
    from . import compiled_fmu_law

    return compiled_fmu_law(model, valve)
