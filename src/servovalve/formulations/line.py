r"""Lines between the valve's ports and the jack's chambers, solved with the rest of the step.

Each port j feeds its chamber through a line of length ℓ_j and bore d, cut into
N = :data:`~servovalve.bench.layout.LINE_SEGMENTS` segments of length ℓ_s = ℓ_j/N
(docs/theory.md, "Lines between valve and jack"). A segment k carries the flow q_k from node
k−1 to node k through its inertance L = ρ ℓ_s/A and its friction R(q) (laminar
128 μ ℓ_s/(π d⁴); Blasius above ``line.re_cr``); node k holds the capacity C = A ℓ_s/β_e of the
oil and the elastic wall (β_e from ``line.wall`` and ``line.e_wall``), half of it at the ends.
Node 0 is the valve's port (the formulation's port slot, its capacity C/2); node N is the chamber
(capacity V/β + C/2) on which the piston acts:

.. math::

    L\,\dot q_k = P_{k-1} - P_k - R(q_k)\,q_k,\qquad
    C_k\,\dot P_k = q_k - q_{k+1},\qquad
    \Big(\frac{V}{\beta} + \frac{C}{2}\Big)\dot P_N = q_N \mp A\,v .

The chain is advanced by the same linearly implicit Euler step as the ports (the friction's
coefficient R taken at the start of the step, everything else at its end). The step equations are
linear and tridiagonal: eliminated from the chamber back to the valve (one division per node and
per segment) they give the flow into the line as q_1' = a + b·P_0' + g·v' and every node's new
pressure as an affine function of P_0' and v'. The formulation's port update
(:func:`~servovalve.formulations.ports.linearize_k`) then sees the line as one more conductance b
and one more flow a + g·v' at its port, and the piston force A1·P_N1' − A2·P_N2' stays affine in
v' as the jack update needs. Backward Euler is L-stable, so the line is stable at any step;
:func:`servovalve.bench.run.check_line` refuses a step too coarse for the line's first
resonance to be accurate.

The code for the N segments is generated (one statement per node and segment, as the layout's
accessors), so the kernels carry no arrays and N stays a compile-time constant.
"""

from __future__ import annotations

import math

from .._jit import njit
from ..bench import layout as LY
from ..bench.layout import prm
from . import ports as _ports

N = LY.LINE_SEGMENTS
#: offsets of port j's node pressures and segment flows in the line tuple (LINE_STATES order)
_OFF = {(j, w): LY.LINE_STATES.index(f"l{j}{w}1") for j in (1, 2) for w in ("p", "q")}


def _chain_source(j: int) -> list[str]:
    """Body of ``_back{j}(c, zl, cn, sa)``: the elimination of port j's chain from the chamber
    (``cn`` = its capacity / dt, ``sa`` = the flow per unit speed the piston takes) to the valve;
    returns the coefficients (a_k, b_k, g_k, α_k, β_k, γ_k) for k = 1..N as one flat tuple."""
    op, oq = _OFF[(j, "p")], _OFF[(j, "q")]
    out = [f'ldt = prm(c, "ln_ldt_{j}")', f'rl = prm(c, "ln_rl_{j}")',
           f'kt = prm(c, "ln_kt_{j}")', f'qcr = prm(c, "ln_qcr_{j}")',
           f'cdt = prm(c, "ln_cdt_{j}")']
    # node N, the chamber: P' = P + (q_N' - sa v') / cn
    out += [f"al{N} = zl[{op + N - 1}]", f"be{N} = 1.0 / cn", f"ga{N} = -be{N} * sa"]
    for k in range(N, 0, -1):
        q = f"zl[{oq + k - 1}]"
        # the friction's coefficient at the start of the step; |q|^0.75 by square roots
        out += [f"aq = abs({q})", "rq = math.sqrt(aq)",
                "r = rl if aq < qcr else kt * (rq * math.sqrt(rq))",
                "g = 1.0 / (ldt + r)",
                # segment k: q_k' = g (P_{k-1}' - P_k') + g ldt q_k, with P_k' in terms of q_k'
                f"m = 1.0 / (1.0 + g * be{k})",
                f"a{k} = m * (g * ldt * {q} - g * al{k})", f"b{k} = m * g",
                f"g{k} = -m * g * ga{k}"]
        if k > 1:
            # node k-1: cdt (P' - P) = q_{k-1}' - (a_k + b_k P' + g_k v')
            out += [f"d = 1.0 / (cdt + b{k})",
                    f"al{k - 1} = d * (cdt * zl[{op + k - 2}] - a{k})", f"be{k - 1} = d",
                    f"ga{k - 1} = -d * g{k}"]
    flat = ", ".join(f"a{k}, b{k}, g{k}, al{k}, be{k}, ga{k}" for k in range(1, N + 1))
    return out + [f"return ({flat},)"]


def _forward_source() -> list[str]:
    """Body of ``_forward(co, p0, p0v, v)``: with the valve-end pressure P_0' = p0 + p0v·v'
    (coefficients ``co`` of ``_back``), the chain's new node pressures and segment flows at the
    speed ``v``, and the chamber's pressure as (constant, coefficient of v')."""
    out = ["p, pv = p0, p0v"]
    for k in range(1, N + 1):
        b = 6 * (k - 1)
        out += [f"q{k} = co[{b}] + co[{b + 1}] * p",
                f"q{k}v = co[{b + 1}] * pv + co[{b + 2}]",
                f"p = co[{b + 3}] + co[{b + 4}] * q{k}",
                f"pv = co[{b + 4}] * q{k}v + co[{b + 5}]",
                f"p{k}, p{k}v = p, pv"]
    ps = ", ".join(f"p{k} + p{k}v * v" for k in range(1, N + 1))
    qs = ", ".join(f"q{k} + q{k}v * v" for k in range(1, N + 1))
    return out + [f"return ({ps},), ({qs},), p, pv"]


def _compile(name: str, params: list[str], lines: list[str]):
    import math

    src = f"def {name}({', '.join(params)}):\n" + "".join(f"    {ln}\n" for ln in lines)
    ns = {"prm": prm, "math": math}
    exec(compile(src, f"<servovalve.formulations.line.{name}>", "exec"), ns)  # noqa: S102
    fn = ns[name]
    fn.__doc__ = src
    return njit(inline="always")(fn)


_back1 = _compile("_back1", ["c", "zl", "cn", "sa"], _chain_source(1))
_back2 = _compile("_back2", ["c", "zl", "cn", "sa"], _chain_source(2))
_forward = _compile("_forward", ["co", "p0", "p0v", "v"], _forward_source())


@njit(cache=True, inline="always")
def linearize(c, clk, f1, n1, s1, f2, n2, s2, xj, z, zi, v_est, zl):
    """Piston force (a − b·v')/d [N] of two ports, each feeding its chamber through a line.

    Parameters as :func:`~servovalve.formulations.ports.linearize` (the port flows ``f``, their
    conductances ``n``/``s`` at the valve's ports, the iterate ``zi``), and ``zl`` the line states
    at the start of the step (:data:`~servovalve.bench.layout.LINE_STATES`).
    """
    a1, a2 = prm(c, "a1"), prm(c, "a2")
    v1, v2 = _ports.volumes(c, xj)
    ibdt = 1.0 / (prm(c, "beta") * prm(c, "dt"))
    co1 = _back1(c, zl, v1 * ibdt + prm(c, "ln_cedt_1"), a1)
    co2 = _back2(c, zl, v2 * ibdt + prm(c, "ln_cedt_2"), -a2)
    x1, x2 = zi[0], zi[1]
    # the line's inflow a + b P0' + g v' is one more flow and conductance at each valve port
    aux = _ports.linearize_k(c, clk, f1 - co1[0] - co1[1] * x1, n1 + s1 * co1[1], s1,
                             f2 - co2[0] - co2[1] * x2, n2 + s2 * co2[1], s2,
                             prm(c, "ln_k0_1"), prm(c, "ln_k0_2"), co1[2], -co2[2], z, zi,
                             v_est)[5]
    # the chambers' pressures from the ports' update (held ports included) through the chains
    _p, _q, w10, w1v = _forward(co1, x1 + aux[2], aux[4], 0.0)
    _p, _q, w20, w2v = _forward(co2, x2 + aux[3], aux[5], 0.0)
    inf = 1e300 * 1e300
    return (a1 * w10 - a2 * w20, a2 * w2v - a1 * w1v, 1.0, -inf, inf,
            (aux, co1, co2))


@njit(cache=True, inline="always")
def finish(c, aux, v, xj, z, zl):
    """New port slots, P12, P1, P2 (the valve's ports), QJ (the valve's flow out of port 1),
    residual 0, the new line states and the chambers' pressures PJ1, PJ2 [Pa]."""
    pa, co1, co2 = aux
    p1, p2, vv1, vv2 = _ports.update(c, pa, v)
    pl1, ql1, _p, _v = _forward(co1, p1, 0.0, v)
    pl2, ql2, _p, _v = _forward(co2, p2, 0.0, v)
    # the valve's flow out of port 1: what its node stored, what the line took, the leak
    qj = (p1 - z[0]) * (1.0 / prm(c, "ln_k0_1")) - (vv1 - z[2]) * (1.0 / prm(c, "dt")) \
        + ql1[0] + pa[14] * (p1 - p2)
    zn = pl1 + ql1 + pl2 + ql2
    return (p1, p2, vv1, vv2), p1 - p2, p1, p2, qj, 0.0, zn, pl1[N - 1], pl2[N - 1]


# --------------------------------------------------------------------------------------------
# Python: the packed constants, the first resonance, the step the line needs
# --------------------------------------------------------------------------------------------

#: Largest ω1·dt a run with lines accepts (ω1 the first resonance of the shorter line with both
#: ends closed): backward Euler damps a mode of ω·dt = 0.1 with a numerical damping ratio of
#: about ω·dt/2 = 0.05 and shifts its frequency by (ω·dt)²/3 = 0.3 %.
MAX_OMEGA_DT = 0.1


def wave_speed(line, fluid) -> float:
    """Speed of sound c = sqrt(β_e/ρ) [m/s] in the line (oil and elastic wall)."""
    import math

    return math.sqrt(line.beta_eff(fluid.beta) / fluid.rho)


def first_resonance(line, fluid, length: float | None = None) -> float:
    """First resonance c/(2ℓ) [Hz] of a line of length ℓ (default: the shorter one) closed at
    both ends (the half-wave mode of the continuous line)."""
    ell = min(line.l1, line.l2) if length is None else length
    return wave_speed(line, fluid) / (2.0 * ell)


def lumped_resonance(line, fluid, length: float | None = None) -> float:
    """The same mode of the N-segment chain (:data:`N` segments, half a segment's capacity at
    each closed end): ω = (2/sqrt(L C))·sin(π/(2N)), below c/(2ℓ) by the factor
    sin(π/(2N))/(π/(2N)) [Hz]."""
    import math

    ell = min(line.l1, line.l2) if length is None else length
    return (2.0 * N * wave_speed(line, fluid) / ell) * math.sin(math.pi / (2 * N)) / (2 * math.pi)


def max_dt(line, fluid) -> float:
    """Largest solver step [s] a run with these lines accepts (:data:`MAX_OMEGA_DT`)."""
    return line_max_dt(min(line.l1, line.l2), line.beta_eff(fluid.beta), fluid.rho)


def line_max_dt(ell: float, be: float, rho: float) -> float:
    """:func:`max_dt` of plain floats: the shorter line's length ``ell`` [m], the effective
    bulk modulus ``be`` [Pa] and the density ``rho`` [kg/m^3]. The native export compiles
    it."""
    return MAX_OMEGA_DT / (2.0 * math.pi * (math.sqrt(be / rho) / (2.0 * ell)))


def check(model, scenario, kind_has_line: bool) -> None:
    """Refuse a run with lines the model or the step cannot serve (ParameterError by name)."""
    from ..params import ParameterError

    ln, num = scenario.line, scenario.numerics
    why = model.strategy.refusal("line", model)
    if why is not None:
        raise ParameterError(f"line.l1 = {ln.l1:g} m, line.l2 = {ln.l2:g} m: {why}")
    if not kind_has_line:
        raise ParameterError(f"line.l1 = {ln.l1:g} m, line.l2 = {ln.l2:g} m: this scheme of "
                             f"model {model.name} iterates its step; lines run with its "
                             "'default' (one-pass) scheme")
    top = max_dt(ln, scenario.fluid)
    if num.dt > top:
        raise ParameterError(
            f"numerics.dt = {num.dt:g} s is too coarse for the lines (line.l1 = {ln.l1:g} m, "
            f"line.l2 = {ln.l2:g} m, line.bore = {ln.bore:g} m, line.wall = {ln.wall:g} m: "
            f"first resonance c/(2 l) = {first_resonance(ln, scenario.fluid):.4g} Hz, c = "
            f"{wave_speed(ln, scenario.fluid):.4g} m/s): the step must keep omega*dt <= "
            f"{MAX_OMEGA_DT:g} to resolve it; use numerics.dt <= {top:.3g} s")


def packed_values(line, fluid, dt: float) -> dict[str, float]:
    """The packed line constants (layout names ``ln_*``) of ``line`` with ``fluid`` at step
    ``dt`` [s]; all 0 without lines."""
    names = ("k0", "cdt", "cedt", "ldt", "rl", "kt", "qcr")
    if not line.on:
        return {f"ln_{n}_{j}": 0.0 for n in names for j in (1, 2)}
    be = line.beta_eff(fluid.beta)
    v = {}
    for j, ell in ((1, line.l1), (2, line.l2)):
        v.update(zip((f"ln_{n}_{j}" for n in names),
                     line_constants(ell, line.bore, be, fluid.rho, fluid.mu, line.re_cr, dt),
                     strict=True))
    return v


def segment_constants(ell: float, d: float, be: float, rho: float, mu: float
                      ) -> tuple[float, float, float, float, float]:
    """One of the :data:`N` segments of a line of length ``ell`` [m] and bore ``d`` [m], oil of
    effective bulk modulus ``be`` [Pa], density ``rho`` [kg/m^3], viscosity ``mu`` [Pa s]:
    (flow area A [m^2], segment length ℓ_s [m], node capacity C = A·ℓ_s/β_e [m^3/Pa],
    inertance L = ρ·ℓ_s/A [Pa s^2/m^3], laminar resistance R = 128·μ·ℓ_s/(π·d⁴) [Pa s/m^3]).
    The one home of the segment's lumped values: the bench's packed constants
    (:func:`line_constants`) and the small-signal chain (:func:`chain_constants`) both read
    them. Plain floats (the native export compiles it)."""
    area = 0.25 * math.pi * d * d
    ls = ell / N
    return (area, ls, area * ls / be, rho * ls / area,
            128.0 * mu * ls / (math.pi * d ** 4.0))  # pow, as Python computes d ** 4


def line_constants(ell: float, d: float, be: float, rho: float, mu: float, re_cr: float,
                   dt: float) -> tuple[float, ...]:
    """The packed constants (k0, cdt, cedt, ldt, rl, kt, qcr) of one line of length ``ell`` [m]
    and bore ``d`` [m], oil of effective bulk modulus ``be`` [Pa], density ``rho`` [kg/m^3] and
    viscosity ``mu`` [Pa s], critical Reynolds number ``re_cr`` [-], step ``dt`` [s]. Plain
    floats (the native export compiles it)."""
    area, ls, cap, ind, res = segment_constants(ell, d, be, rho, mu)
    nu = mu / rho
    # Blasius: dp = 0.3164 Re^-0.25 (ls/d) rho u^2/2 with u = q/A, Re = |q| d/(A nu)
    return (dt / (0.5 * cap), cap / dt, 0.5 * cap / dt, ind / dt, res,
            0.3164 * (ls / d) * rho / (2.0 * area * area) * (d / (area * nu)) ** -0.25,
            re_cr * area * nu / d)


# --------------------------------------------------------------------------------------------
# Python: the small-signal model of the lines (servovalve.linear)
# --------------------------------------------------------------------------------------------


def chain_constants(line, fluid, length: float) -> tuple[float, float, float]:
    """(C [m^3/Pa], L [Pa s^2/m^3], R [Pa s/m^3]) of one of the :data:`N` segments of a line of
    ``length`` [m] with ``fluid`` (:func:`segment_constants`, the bench's)."""
    return segment_constants(length, line.bore, line.beta_eff(fluid.beta), fluid.rho,
                             fluid.mu)[2:]


def linear_rows(model, valve, scenario, op, vc, cv, a, b, c, d, states, outs):
    """The plant with the lines between the ports and the chambers (the ports' rows of
    :func:`~servovalve.formulations.ports.linear_rows` already in ``a``..``d``).

    At rest the lines carry no flow, so their friction is the laminar resistance and every
    node of a line sits at its chamber's pressure (the operating point is the one without
    lines). Per port j, the valve's port becomes the line's first node (capacity C/2, the
    piston no longer acts there), then N segments and nodes, the last node the chamber
    (capacity V_j/β + C/2, on which the piston acts):

        C/2·dP_0/dt = Q_j(xS, P_1, P_2, PS) ∓ CLk·P12 − q_1,
        L·dq_k/dt = P_{k−1} − P_k − R·q_k,   C·dP_k/dt = q_k − q_{k+1},
        (V_j/β + C/2)·dP_N/dt = q_N ∓ A_j·DXJ.

    States appended in the order of :data:`~servovalve.bench.layout.LINE_STATES`; outputs
    ``pj1``, ``pj2`` (the chambers' pressures) appended. Returns (a, b, c, d, states, outs).
    """
    import numpy as np

    j, ln, fl = scenario.jack, scenario.line, valve.fluid  # the bench's (run.pack)
    n0, nl = a.shape[0], len(LY.LINE_STATES)
    n = n0 + nl
    a2 = np.zeros((n, n))
    a2[:n0, :n0] = a
    b2 = np.zeros((n, b.shape[1]))
    b2[:n0] = b
    c2 = np.zeros((c.shape[0] + 2, n))
    c2[:c.shape[0], :n0] = c
    d2 = np.zeros((d.shape[0] + 2, d.shape[1]))
    d2[:d.shape[0]] = d
    x = op.xj if scenario.numerics.variable_capacity else 0.0
    vols = (j.v0 + j.a1 * x, j.v0 - j.a2 * x)
    beta = valve.fluid.beta  # the chambers' oil, as the ports' rows take it
    port = {1: n0 - 2, 2: n0 - 1}  # the formulation's port states p1, p2
    piston = {1: -j.a1, 2: j.a2}  # the piston's flow into chamber j per unit DXJ
    for pj, ell in ((1, ln.l1), (2, ln.l2)):
        cap, ind, res = chain_constants(ln, fl, ell)
        r0 = port[pj]
        # the port's node: the ports' row was (β/V_j)·(valve flows, leak) − (β/V_j)·A_j·DXJ
        k_old, k_new = beta / vols[pj - 1], 2.0 / cap
        a2[r0, :n0] *= k_new / k_old
        b2[r0] *= k_new / k_old
        a2[r0, 4] = 0.0
        ip = [r0] + [n0 + _OFF[(pj, "p")] + k for k in range(N)]  # nodes 0..N
        iq = [n0 + _OFF[(pj, "q")] + k for k in range(N)]  # segments 1..N
        a2[r0, iq[0]] = -k_new
        for k in range(N):  # segment k+1 from node k to node k+1
            a2[iq[k], ip[k]], a2[iq[k], ip[k + 1]] = 1.0 / ind, -1.0 / ind
            a2[iq[k], iq[k]] = -res / ind
        for k in range(1, N):  # inner nodes
            a2[ip[k], iq[k - 1]], a2[ip[k], iq[k]] = 1.0 / cap, -1.0 / cap
        ce = vols[pj - 1] / beta + 0.5 * cap  # the chamber's node
        a2[ip[N], iq[N - 1]] = 1.0 / ce
        a2[ip[N], 4] = piston[pj] / ce
        c2[c.shape[0] + pj - 1, ip[N]] = 1.0
        # the piston's force on the chambers' pressures, not on the valve's ports
        a2[4, r0] = 0.0
        a2[4, ip[N]] = -piston[pj] / j.mass
    return a2, b2, c2, d2, [*states, *LY.LINE_STATES], [*outs, "pj1", "pj2"]
