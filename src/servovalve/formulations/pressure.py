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

import math

from .._jit import njit
from ..bench.layout import prm
from ..valves.simplified import clip_pressure, pressure_affine, pressure_p12, pressure_terms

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


# --------------------------------------------------------------------------------------------
# Hooks of the features (see servovalve.formulations); Python, numpy
# --------------------------------------------------------------------------------------------

#: features this formulation refuses, with the reason
REFUSALS = {
    "line": ("model {model} has no port pressures to connect a line to (pressure "
             "formulation: incompressible, P12 an algebraic function of xS, QJ and PSR); "
             "lines between valve and jack need a model with port pressures (HF, SQ)"),
    "leakage": ("model {model} has no supply-to-return path: its leak CLk·P12 runs between the "
                "control ports and vanishes at null, so it has no internal-leakage curve; the "
                "models with four metering edges have one"),
    "p12_sweep": ("model {model} is a pressure-formulation model: sweep qj, not p12 (only "
                  "flow-formulation models take P12 as input)"),
}
LINEAR_OUTPUTS: tuple[str, ...] = ()
#: no state: the estimator carries none of this formulation's slots
PROGPY_SLOTS: tuple[tuple[str, str], ...] = ()
PROGPY_OUTPUTS: tuple[str, ...] = ()
VALVE_FMU_INPUTS = (("qj", "m^3/s", "flow delivered to the jack (chamber-1 side)", None, None),
                    "psr")
VALVE_FMU_OUTPUTS = (("p12", "Pa", "steady load pressure P1 - P2", None, None),)


def steady_p12(model, valve, xs, qj, psr):
    """Steady P12 [Pa] of the model's pressure law over broadcast arrays, flags 0."""
    import numpy as np

    from ..valves.simplified import pressure_p12_ufunc

    p12 = pressure_p12_ufunc(model.code, xs, qj, psr, *valve.gains.kernel_args())
    return p12, np.zeros(np.shape(p12), dtype=np.int8)


def zero_flow_force(model, valve, jack, psr: float):
    """xs -> (AJ·P12(xs, QJ = 0) [N], NaN, NaN, 0)."""
    import math

    from ..valves.simplified import pressure_p12

    g = valve.gains.kernel_args()

    def f(xs):
        return jack.area * pressure_p12(model.code, xs, 0.0, psr, *g), math.nan, math.nan, 0
    return f


def partials(model, valve, xs: float, qj: float, psr: float):
    """(∂P12/∂xS, ∂P12/∂QJ, ∂P12/∂PSR) of the model's law
    (:func:`~servovalve.valves.simplified.pressure_partials`); raises where the law is
    saturated (P12 does not depend on QJ there)."""
    from ..params import ParameterError
    from ..valves.simplified import pressure_partials

    fx, fq, fp, p_free, psat = pressure_partials(model.code, xs, qj, psr,
                                                 *valve.gains.kernel_args())
    if abs(p_free) >= psat:
        raise ParameterError(
            f"model {model.name} is saturated at the operating point (|P12| = {psat:g} Pa at "
            f"xS = {xs:g} m, QJ = {qj:g} m^3/s, PSR = {psr:g} Pa): its pressure does not depend "
            "on the flow there, so it has no small-signal flow response")
    return fx, fq, fp


def _partials_of(model):
    # the model's own formulation's ``partials``: a formulation that wraps this one's law (and
    # delegates the hooks below) supplies only its partials
    return model.strategy.hook("partials")


def operating_p12(model, valve, jack, xs: float, psr: float, point) -> float:
    """P12 = F/AJ; a saturated law holds its pressure at any flow: refused (no flow response)."""
    _partials_of(model)(model, valve, xs, 0.0, psr)
    return point[0] / jack.area


def valve_coefficients(model, valve, op):
    """Kq, Kc, Kpsr of the pressure law solved for QJ."""
    fx, fq, fp = _partials_of(model)(model, valve, op.xs, 0.0, op.psr)
    return (-fx / fq, -1.0 / fq, -fp / fq,
            "analytic (closed-form pressure law P12 = f(xS, QJ, PSR), solved for QJ)", {})


def linear_rows(model, valve, scenario, op, vc, cv, a, b, c, d) -> None:
    """δP12 = fx·δxS + fq·AJ·δv + fp·δPSR acts on the jack (fq < 0: the counter-reaction)."""
    j = scenario.jack
    fx, fq, fp = _partials_of(model)(model, valve, op.xs, 0.0, op.psr)
    aj = j.area
    a[4, 2] = aj * fx / j.mass
    a[4, 4] = (aj * aj * fq - cv) / j.mass
    b[4, 2] = aj * fp / j.mass
    c[3, 2], c[3, 4], d[3, 2] = fx, fq * aj, fp
    c[4, 4] = aj


def no_load_kq(model, scenario, valve, psr: float) -> float:
    """No-load flow per spool opening just off null (inside every law's linear range) [m^2/s]."""
    from .._jit import python_twin
    from ..valves.simplified import pressure_terms

    g = (valve or scenario.valve()).gains  # valve None: the scenario's
    xs = 1e-3 * g.xss
    # one scalar of the compiled law, interpreted: a pre-run check loads no compiled code
    na, nb, _d, _ps = python_twin(pressure_terms)(model.code, xs, psr, *g.kernel_args())
    return na / nb / xs


def guard_pressure(model, scenario, valve, v_abs: float, xs_stop: float) -> float:
    """The largest pressure the law can give: twice max |alpha| over the spool stroke at the
    highest supply, plus beta·AJ·v_abs (its flow counter-reaction at the guard's speed) [Pa]."""
    j = scenario.jack
    psr = max(scenario.psr.max(), scenario.supply.psr_nom, 1.0)
    return guard_law(model.code, j.a1, j.a2, j.mass, valve.fluid.beta, j.v0, j.xj_max, v_abs,
                     xs_stop, psr, *valve.gains.kernel_args())


#: Scenario parameters the native export lets a user tune for this formulation's models,
#: besides the bench's own (servovalve.native.derive): the gains its law reads, the return
#: pressure (the guard's); :func:`native_rest_p12` re-derives the P12 at rest.
NATIVE_TUNABLE = ("gains.gp", "gains.gq", "gains.clk", "gains.pvap", "gains.psr_nom",
                  "supply.pr")


def native_rest_p12(code, xs0, psr0, gp, gq, xss, clk, pvap):
    """The P12 at rest [Pa] (the zero-flow pressure of the law) from plain floats (the native
    export compiles it)."""
    return pressure_p12(code, xs0, 0.0, psr0, gp, gq, xss, clk, pvap)


def guard_law(code, a1, a2, mass, beta, v0, xj_max, v_abs, xs_stop, psr_top, gp, gq, xss, clk,
              pvap):
    """:func:`guard_pressure` of plain floats (``psr_top`` [Pa]: max(highest supply,
    supply.psr_nom, 1 Pa)); the native export compiles it."""
    al, be, _ps = pressure_affine(code, xs_stop, psr_top, gp, gq, xss, clk, pvap)
    _al0, be0, _ps0 = pressure_affine(code, 0.0, psr_top, gp, gq, xss, clk, pvap)
    return 2.0 * abs(al) + 2.0 * max(be, be0) * (0.5 * (a1 + a2)) * v_abs


@njit(cache=True)
def _flow_kernel(code, xs, p12, psr, gp, gq, xss, clk, pvap, qj, flag):  # pragma: no cover
    for j in range(xs.size):
        al, r, psat = pressure_affine(code, xs[j], psr[j], gp, gq, xss, clk, pvap)
        if abs(p12[j]) < psat:
            qj[j] = (al - p12[j]) / r
            flag[j] = 0
        else:
            qj[j] = math.nan
            flag[j] = 3


def flow_at_p12(model, valve, xs, p12, psr: float):
    """QJ = (alpha − P12)/beta where |P12| < Psat; at or beyond the saturation the flow is not
    determined by P12: NaN, flag 3."""
    import numpy as np

    qj = np.empty(xs.size)
    flag = np.zeros(xs.size, dtype=np.int8)
    _flow_kernel(model.code, xs, p12, np.full(xs.size, float(psr)), *valve.gains.kernel_args(),
                 qj, flag)
    return qj, flag


def rig_caveat(model) -> str | None:
    """The flow of these laws does not follow an orifice's square root."""
    from ..valves.simplified import LINEAR

    if model.code == LINEAR:
        return ("the linear model's flow does not depend on the supply or the load drop as an "
                "orifice's does (QJ = GQ·xS − P12/GPQ)")
    return ("this model's flow scales linearly with the valve drop (not as its square root), so "
            "its rated flow at the rated drop is not an orifice's")


def gain_fit_law(model):
    """P12 evaluator f(xs, qj, psr, gp, gq, xss, clk, pvap) of the model's law."""
    from ..valves import simplified as _s

    code = model.code

    def f(xs, qj, psr, gp, gq, xss, clk, pvap):
        return _s.pressure_p12_ufunc(code, xs, qj, psr, gp, gq, xss, clk, pvap)
    return f


@njit(cache=True)
def valve_law(xs, u, g):
    """The valve FMU's law, compiled (the Python FMU and the native export call it): the
    steady P12 [Pa] (and 0) of pressure model ``g[0]`` at spool position ``xs`` [m];
    ``u`` = (qj [m^3/s], psr [Pa]) (``VALVE_FMU_INPUTS`` order), ``g`` =
    :func:`valve_law_args`."""
    return pressure_p12(int(g[0]), xs, u[0], u[1], g[1], g[2], g[3], g[4], g[5]), 0.0


def valve_law_values(code, gains, hfa, own):
    """The constants of :func:`valve_law` of plain floats: (model code, gp, gq, xss, clk,
    pvap) from ``gains`` = (gp, gq, xss, clk, pvap) (``hfa``, the HF valve's ``hf_args``, and
    ``own``, the formulation's packed values, are not read). :func:`valve_law_args` calls it
    and the native valve export compiles it."""
    return (float(code), gains[0], gains[1], gains[2], gains[3], gains[4])


def valve_law_args(model, valve):
    """The constants of :func:`valve_law`: (model code, gp, gq, xss, clk, pvap)."""
    import numpy as np

    return np.array(valve_law_values(model.code, valve.gains.kernel_args(), (), ()),
                    dtype=float)


def valve_fmu_law(model, valve):
    """(xs, inputs) -> {"p12": steady P12 at the delivered flow qj} (:func:`valve_law`)."""
    from . import compiled_fmu_law

    return compiled_fmu_law(model, valve)
