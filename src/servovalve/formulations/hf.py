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

The chamber update, the cavitation floor and the void volumes are shared with every model that
has port pressures (:mod:`.ports`): by default a chamber whose pressure would fall below P_cav
holds a void volume (slots z2, z3) and stays at P_cav until its inflow has refilled it, so mass
is conserved (``numerics.cavitation_void = false`` clips the pressure instead). A port at the
floor is an active constraint, so Newton does not cycle around the floor's kink.
"""

from __future__ import annotations

import numpy as np

from .._jit import njit
from ..bench.layout import prm
from ..valves.hf import NOT_CONVERGED, edge_qg, static_solve
from ..valves.hf import port_flows as _port_flows
from . import flow as _flow
from . import line as _line
from . import ports as _ports

KIND = 2
KIND_NEWTON = 3
STATES: tuple[str, ...] = ("p1", "p2")
MAXIT = 1
#: the piston force has bounds (port pressures are states, unbounded)
SATURATES = False
MAXIT_NEWTON = 20


@njit(cache=True, inline="always")
def _flows(c, xs, psr, x1, x2):
    """Edge flows and conductances (q_s1, g_s1, q_1r, g_1r, q_s2, g_s2, q_2r, g_2r) at port
    pressures ``x1``, ``x2`` (one square root and one division per edge)."""
    ps = prm(c, "pr") + psr
    pr = prm(c, "pr")
    kl, kt, kll, c2 = prm(c, "k_lam"), prm(c, "k_t"), prm(c, "k_l"), prm(c, "c2")
    q_s1, g_s1 = edge_qg(xs - prm(c, "lap_s1"), ps - x1, kl, kt, kll, c2)
    q_1r, g_1r = edge_qg(-xs - prm(c, "lap_1r"), x1 - pr, kl, kt, kll, c2)
    q_s2, g_s2 = edge_qg(-xs - prm(c, "lap_s2"), ps - x2, kl, kt, kll, c2)
    q_2r, g_2r = edge_qg(xs - prm(c, "lap_2r"), x2 - pr, kl, kt, kll, c2)
    return q_s1, g_s1, q_1r, g_1r, q_s2, g_s2, q_2r, g_2r


@njit(cache=True, inline="always")
def linearize(c, xs, psr, xj, z, zi, v_est):
    """Piston force (a − b·v')/d [N] with the ports linearised about the iterate ``zi``
    (:func:`~servovalve.formulations.ports.linearize`)."""
    q_s1, g_s1, q_1r, g_1r, q_s2, g_s2, q_2r, g_2r = _flows(c, xs, psr, zi[0], zi[1])
    return _ports.linearize(c, prm(c, "hclk"), q_s1 - q_1r, g_s1 + g_1r, 1.0, q_s2 - q_2r,
                            g_s2 + g_2r, 1.0, xj, z, zi, v_est)


@njit(cache=True, inline="always")
def linearize_line(c, xs, psr, xj, z, zi, v_est, zl):
    """:func:`linearize` with lines between the ports and the chambers (:mod:`.line`)."""
    q_s1, g_s1, q_1r, g_1r, q_s2, g_s2, q_2r, g_2r = _flows(c, xs, psr, zi[0], zi[1])
    return _line.linearize(c, prm(c, "hclk"), q_s1 - q_1r, g_s1 + g_1r, 1.0, q_s2 - q_2r,
                           g_s2 + g_2r, 1.0, xj, z, zi, v_est, zl)


@njit(cache=True, inline="always")
def finish_line(c, aux, v, xs, psr, xj, z, zi, zl):
    """:func:`finish` with lines (:mod:`.line`)."""
    return _line.finish(c, aux, v, xj, z, zl)


@njit(cache=True, inline="always")
def _residual(c, xs, psr, xj, z, p1, p2, v):
    """Backward-Euler residuals of the two ports [Pa] at (P1', P2', v') with the chambers
    liquid at the end of the step (the void of the start refilled first), and the flow out of
    port 1 [m^3/s] there. At a held port the residual is β/V times its void volume."""
    clk = prm(c, "hclk")
    v1, v2 = _ports.volumes(c, xj)
    dt = prm(c, "dt")
    kb = dt * prm(c, "beta")
    q_s1, _g, q_1r, _g, q_s2, _g, q_2r, _g = _flows(c, xs, psr, p1, p2)
    ql = clk * (p1 - p2)
    r1 = p1 - z[0] - kb / v1 * (q_s1 - q_1r - prm(c, "a1") * v - ql) + kb / v1 * z[2] / dt
    r2 = p2 - z[1] - kb / v2 * (q_s2 - q_2r + prm(c, "a2") * v + ql) + kb / v2 * z[3] / dt
    return r1, r2, q_s1 - q_1r, v1 / prm(c, "beta"), v2 / prm(c, "beta")


@njit(cache=True, inline="always")
def finish(c, aux, v, xs, psr, xj, z, zi):
    """Linearly implicit Euler: the new ports from the one linearisation; no residual."""
    return _ports.finish(c, aux, v, xj, z)


@njit(cache=True, inline="always")
def finish_newton(c, aux, v, xs, psr, xj, z, zi):
    """Backward Euler by Newton: new iterate and the worst port residual [Pa] (a port held at
    the floor that still wants to go lower is converged; with void cavitation its void volume
    comes from the nonlinear balance, so mass is conserved to the solver tolerance)."""
    p1, p2, vv1, vv2 = _ports.update(c, aux, v)
    r1, r2, qj, c1, c2 = _residual(c, xs, psr, xj, z, p1, p2, v)
    pc = prm(c, "p_cav")
    cav = prm(c, "cavitation") != 0.0
    h1 = cav and p1 <= pc and r1 >= 0.0
    h2 = cav and p2 <= pc and r2 >= 0.0
    if prm(c, "cav_void") != 0.0:
        vv1 = c1 * r1 if h1 else 0.0
        vv2 = c2 * r2 if h2 else 0.0
    e1 = 0.0 if h1 else abs(r1)
    e2 = 0.0 if h2 else abs(r2)
    return (p1, p2, vv1, vv2), p1 - p2, p1, p2, qj, e1 if e1 > e2 else e2


@njit(cache=True, inline="always")
def tolerance(c, psr):
    """Newton tolerance on the port residuals [Pa]: 1e-8·(|PS| + |PR|) + 1e-3 Pa."""
    return 1e-8 * (abs(prm(c, "pr") + psr) + abs(prm(c, "pr"))) + 1e-3


def initial_slots(valve, xs0: float, psr0: float) -> dict[str, float]:
    """Port pressures at rest: the static solution at zero flow."""
    from .._jit import python_twin
    from ..params import ParameterError
    from ..valves import hf as _hf

    # interpreted (the same value): packing a run loads no compiled code
    p1, p2, ok = python_twin(native_rest_ports)(xs0, psr0, valve.supply.pr,
                                                _hf.hf_args(valve.geometry, valve.fluid))
    if not ok:
        g = valve.geometry
        raise ParameterError(
            f"HF: the static solver found no converged port pressures for the initial state "
            f"(xS = {xs0:g} m, PSR = {psr0:g} Pa) with hf.c_r = {g.c_r:g} m, hf.w = {g.w:g} m, "
            f"laps (hf.lap_s1, lap_1r, lap_s2, lap_2r) = ({g.lap_s1:g}, {g.lap_1r:g}, "
            f"{g.lap_s2:g}, {g.lap_2r:g}) m, hf.clk = {g.clk:g} m^3/(s Pa), fluid.re_cr = "
            f"{valve.fluid.re_cr:g}: a nearly sealed valve; raise hf.c_r or reduce the laps")
    return {"p1": float(p1), "p2": float(p2)}


def native_rest_ports(xs0, psr0, pr, args):
    """(P1, P2 [Pa], converged) at rest of :func:`initial_slots` from plain floats (``args``:
    ``valves.hf.hf_args``'s twelve); the native export compiles it."""
    p1, p2, flag = static_solve(xs0, 0.0, pr + psr0, pr, args)
    return p1, p2, flag != NOT_CONVERGED


# --------------------------------------------------------------------------------------------
# Hooks of the features (see servovalve.formulations); Python, numpy
# --------------------------------------------------------------------------------------------

# delegated to the implementations shared by the formulations with port pressures
guard_pressure = _flow.guard_pressure  # the water hammer of every compressible model
guard_law = _flow.guard_law
#: Scenario parameters the native export lets a user tune besides the bench's own
#: (servovalve.native.derive): the geometry, the oil, the return pressure; the port pressures
#: at rest are re-derived by :func:`native_rest_ports` (the static solve, compiled).
NATIVE_TUNABLE = ("fluid.p_cav", "fluid.rho", "fluid.mu", "fluid.re_cr", "hf.w", "hf.c_r",
                  "hf.cd", "hf.lap_s1", "hf.lap_1r", "hf.lap_s2", "hf.lap_2r", "hf.clk",
                  "supply.pr")
native_rest_p12 = None
LINEAR_OUTPUTS = _ports.LINEAR_OUTPUTS
PROGPY_OUTPUTS = _ports.PROGPY_OUTPUTS
PROGPY_SLOTS = _ports.PROGPY_SLOTS
VALVE_FMU_INPUTS = _ports.VALVE_FMU_INPUTS
VALVE_FMU_OUTPUTS = _ports.VALVE_FMU_OUTPUTS
flow_at_p12 = _ports.flow_at_p12
linear_rows = _ports.linear_rows
#: the plant with lines between the ports and the chambers (servovalve.linear)
linear_line_rows = _line.linear_rows
no_load_kq = _ports.no_load_kq
operating_p12 = _ports.operating_p12
rig_caveat = _ports.rig_caveat

REFUSALS = {
    "fit": "model {model} is the HF reference itself; fit a simplified model (e.g. 'C5')",
    "p12_sweep": ("model {model} is a hf-formulation model: sweep qj, not p12 (only "
                  "flow-formulation models take P12 as input)"),
}


@njit(cache=True, inline="always")
def edge_flows(xs, p1, p2, ps, pr, a):
    """Edge flows (S1, 1R, S2, 2R) [m^3/s] of the four-edge law, ``a`` = :func:`edge_args`."""
    return _port_flows(xs, p1, p2, ps, pr, a)


def edge_args(valve):
    """(packed edge-law arguments for :func:`edge_flows`, cross-port leak [m^3/(s Pa)])."""
    import numpy as np

    from ..valves.hf import hf_args

    return np.array(hf_args(valve.geometry, valve.fluid)), float(valve.geometry.clk)


def _static_ports(model, valve, xs, qj, psr):
    """Steady port pressures (P1, P2) [Pa] and flags of the HF static solver (arrays)."""
    from ..valves import hf as _hf

    pr = valve.supply.pr
    return _hf.static_map(xs, qj, psr + pr, pr, _hf.hf_args(valve.geometry, valve.fluid))


def steady_p12(model, valve, xs, qj, psr):
    """Steady P12 [Pa] and flags (1 cavitation floor, 2 not converged) of the static solver."""
    p1, p2, flag = _static_ports(model, valve, xs, qj, psr)
    return p1 - p2, flag


def zero_flow_force(model, valve, jack, psr: float):
    """xs -> (A1·P1 − A2·P2 [N], P1, P2, flag) of the static solution at QJ = 0."""
    from ..valves import hf as _hf
    from .ports import port_force

    pr = valve.supply.pr
    args = _hf.hf_args(valve.geometry, valve.fluid)

    def f(xs):
        p1, p2, flag = _hf.static_solve(xs, 0.0, pr + psr, pr, args)
        return port_force(jack, p1, p2, int(flag))
    return f


def valve_coefficients(model, valve, op):
    """Kq, Kc, Kpsr of the load flow from the edge law's partials
    (:func:`~servovalve.valves.hf.port_partials`)."""
    from ..valves.hf import port_partials
    from .ports import coefficients

    pr = valve.supply.pr
    d = port_partials(op.xs, op.p1, op.p2, pr + op.psr, pr, valve.geometry, valve.fluid)
    return (*coefficients(d), f"analytic ({model.name} four-edge law; static port pressures "
            "from the library's static solver)", d)


def blocked_leakage(model, valve, xs, psr: float):
    """(Q_S1 + Q_S2 [m^3/s], P12 [Pa], flag) with the ports blocked (static solution)."""
    import numpy as np

    from .ports import leakage

    p1, p2, flag = _static_ports(model, valve, xs, 0.0, float(psr))
    qs = leakage(model, valve, xs, psr, p1, p2)
    return qs, np.asarray(p1 - p2, dtype=float), np.asarray(flag, dtype=np.int8)


@njit(cache=True)
def valve_law(xs, u, g):
    """The valve FMU's law, compiled (the Python FMU and the native export call it): flows
    into the ports (q1, q2) [m^3/s] at spool position ``xs`` [m], cross-port leak 1 -> 2
    included; ``u`` = (p1, p2, psr, pr) [Pa] (``VALVE_FMU_INPUTS`` order), ``g`` =
    :func:`~servovalve.valves.hf.hf_args` then CLk (:func:`valve_law_args`)."""
    p1, p2, pr = u[0], u[1], u[3]
    q_s1, q_1r, q_s2, q_2r = edge_flows(xs, p1, p2, u[2] + pr, pr, g)
    q_l = g[12] * (p1 - p2)
    return q_s1 - q_1r - q_l, q_s2 - q_2r + q_l


def valve_law_values(code, gains, hfa, own):
    """The constants of :func:`valve_law` of plain floats: ``hfa`` (the HF valve's
    :func:`~servovalve.valves.hf.hf_args`), then its cross-port leak CLk = hfa[10]
    [m^3/(s Pa)]. :func:`valve_law_args` calls it and the native valve export compiles it."""
    return (hfa[0], hfa[1], hfa[2], hfa[3], hfa[4], hfa[5], hfa[6], hfa[7], hfa[8], hfa[9],
            hfa[10], hfa[11], hfa[10])


def valve_law_args(model, valve):
    """The constants of :func:`valve_law`: the edge-law arguments, then CLk [m^3/(s Pa)]."""
    from ..valves.hf import hf_args

    return np.array(valve_law_values(model.code, (), hf_args(valve.geometry, valve.fluid), ()),
                    dtype=float)


def valve_fmu_law(model, valve):
    """(xs, inputs) -> flows into the ports (:func:`valve_law`)."""
    from . import compiled_fmu_law

    return compiled_fmu_law(model, valve)
