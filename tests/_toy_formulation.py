"""A toy valve model added at run time: model C5's pressure law with P12 scaled by ``SCALE``.

This one module is a whole formulation (the hook protocol of :mod:`servovalve.formulations`):
its compiled bench step and every hook delegate to :mod:`servovalve.formulations.pressure` with
the scale applied, and :func:`register_toy` adds it and its one model to the registries. It
proves that a model is one module plus one registry entry: ``tests/test_toy_model.py`` registers
it and runs the whole conformance matrix on it.

With P12 = k·f(xS, QJ, PSR) (f the base law, k = ``SCALE``):

- the piston force AJ·P12 = clip((k·a − k·b·v')/d, k·lo, k·hi): the base terms scaled;
- at an imposed P12 the flow is the base law's at P12/k;
- the partials are k times the base's, so Kq = −fx/fq and Kpsr are the base's, Kc = Kc_base/k.
"""

from __future__ import annotations

import zlib
from pathlib import Path

from numba import njit

from servovalve.formulations import pressure as P

#: the scale of P12 [-] (at most 1: guard_pressure scales the base law's bound)
SCALE = 0.9
#: the registry name of the model whose law is scaled
BASE = "C5"
#: names of the toy's formulation and model
NAME, MODEL = "toy", "C5x09"

# ---- bench kernel ---------------------------------------------------------------------------

# The bench kernels are cached on disk by numba, keyed on the package's sources, which do not
# include this file: a kernel code derived from this file's text makes every edit of it a new
# kernel specialisation instead of a stale cached one.
KIND = 100 + zlib.crc32(Path(__file__).read_bytes()) % 1_000_000
STATES: tuple[str, ...] = ()
MAXIT = P.MAXIT
SATURATES = P.SATURATES


@njit(inline="always")
def linearize(c, xs, psr, xj, z, zi, v_est):
    """The base law's piston force clip((a − b·v')/d, lo, hi) [N], scaled."""
    a, b, d, lo, hi, aux = P.linearize(c, xs, psr, xj, z, zi, v_est)
    na, nb, dd, ps = aux
    return (SCALE * a, SCALE * b, d, SCALE * lo, SCALE * hi,
            (SCALE * na, SCALE * nb, dd, SCALE * ps))


#: the base law's finish reads the (scaled) terms linearize handed it
finish = P.finish
initial_slots = P.initial_slots

# ---- static law, operating point, linearisation ---------------------------------------------

LINEAR_OUTPUTS = P.LINEAR_OUTPUTS
REFUSALS = P.REFUSALS


def steady_p12(model, valve, xs, qj, psr):
    """k × the base law's steady P12 [Pa], its flags."""
    p12, flag = P.steady_p12(model, valve, xs, qj, psr)
    return SCALE * p12, flag


def zero_flow_force(model, valve, jack, psr: float):
    """xs -> (k × the base's piston force at QJ = 0 [N], P1, P2, flag)."""
    base = P.zero_flow_force(model, valve, jack, psr)

    def f(xs):
        force, p1, p2, flag = base(xs)
        return SCALE * force, p1, p2, flag
    return f


def operating_p12(model, valve, jack, xs: float, psr: float, point) -> float:
    """The base's check (a saturated law is refused) on this law's force."""
    return P.operating_p12(model, valve, jack, xs, psr, point)


def partials(model, valve, xs: float, qj: float, psr: float):
    """k × the base law's (∂P12/∂xS, ∂P12/∂QJ, ∂P12/∂PSR)."""
    fx, fq, fp = P.partials(model, valve, xs, qj, psr)
    return SCALE * fx, SCALE * fq, SCALE * fp


# the pressure formulation's linearisation reads the model's own ``partials`` (above): Kq and
# Kpsr come out as the base law's, Kc divided by k, and the jack's rows carry k
valve_coefficients = P.valve_coefficients
linear_rows = P.linear_rows


def no_load_kq(model, scenario, valve, psr: float) -> float:
    """At P12 = 0 the scaled law delivers the base law's flow."""
    return P.no_load_kq(model, scenario, valve, psr)


def guard_pressure(model, scenario, valve, v_abs: float, xs_stop: float) -> float:
    """The base law's bound scaled (k ≤ 1 keeps it a bound)."""
    return SCALE * P.guard_pressure(model, scenario, valve, v_abs, xs_stop)


# ---- rig, characteristics, gains ------------------------------------------------------------


def flow_at_p12(model, valve, xs, p12, psr: float):
    """The base law's flow at P12/k."""
    import numpy as np

    return P.flow_at_p12(model, valve, xs, np.asarray(p12, dtype=float) / SCALE, psr)


rig_caveat = P.rig_caveat


def gain_fit_law(model):
    """k × the base law's P12 evaluator."""
    base = P.gain_fit_law(model)

    def f(xs, qj, psr, gp, gq, xss, clk, pvap):
        return SCALE * base(xs, qj, psr, gp, gq, xss, clk, pvap)
    return f


# ---- FMU, estimator -------------------------------------------------------------------------

VALVE_FMU_INPUTS = P.VALVE_FMU_INPUTS
VALVE_FMU_OUTPUTS = P.VALVE_FMU_OUTPUTS
PROGPY_SLOTS = P.PROGPY_SLOTS
PROGPY_OUTPUTS = P.PROGPY_OUTPUTS


def valve_fmu_law(model, valve):
    """(xs, inputs) -> {"p12": this law's steady P12}."""
    def law(xs, u):
        p12, _flag = steady_p12(model, valve, xs, u["qj"], u["psr"])
        return {"p12": float(p12)}
    return law


# ---- registration ---------------------------------------------------------------------------


def register_toy():
    """Register the toy formulation and its model (once per process); returns the model."""
    from servovalve import formulations
    from servovalve.valves import registry

    if NAME not in formulations.FORMULATIONS:
        formulations.register(formulations.Formulation(
            NAME, __name__, KIND, STATES, False, True, False,
            (("implicit", KIND, "finish", "MAXIT"),),
            f"{BASE}'s pressure law with P12 scaled by {SCALE:g} (a test's toy)"))
    if MODEL.lower() not in registry.MODELS:
        base = registry.get_model(BASE)
        registry.register(registry.ValveModel(
            MODEL, NAME, base.code, f"{base.equation}, × {SCALE:g}",
            f"model {BASE} with P12 scaled by {SCALE:g} (added at run time by a test)"))
    return registry.get_model(MODEL)

