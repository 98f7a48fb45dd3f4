"""The one declaration of what the compiled bench reads: parameters, states and signals.

Every run is packed into one float64 vector laid out as :data:`PARAMS` says, and its state into
one vector laid out as :data:`STATES`. Everything else — the packing in :mod:`.run`, the index
constants the kernels use (``I.dt``, ``S.xj``), the lane-block offsets of the batch kernel, the
state names of :class:`~servovalve.model.EHAModel` — is derived from these tuples, so a name can be
added, removed or moved here and nowhere else. The tests pack a scenario, read every entry back by
name and compare it with the value it came from, so a misordering cannot stay silent.

Index constants are namedtuples of ints: numba freezes global tuples, so ``w[I.dt]`` compiles to
a constant offset.
"""

from __future__ import annotations

from collections import namedtuple

from llvmlite import ir
from numba import types
from numba.extending import intrinsic, overload
from numba.np.unsafe.ndarray import to_fixed_tuple

from .._jit import njit

__all__ = ["PARAMS", "I", "N_PRM", "STATES", "S", "N_STATE", "SIGNALS", "G", "N_SIG",
           "N_Z", "LANES", "prm", "consts"]

#: Packed parameters: (name, unit, meaning). Groups: model selection, simplified gains, HF valve,
#: fluid, controller and EHSV, jack, numerics. Derived values are packed too (never recomputed in
#: the loop).
PARAMS: tuple[tuple[str, str, str], ...] = (
    ("kind", "-", "formulation kernel code"),
    ("code", "-", "pressure-model code (linear, A, C1-C3, C5)"),
    # simplified gains
    ("gp", "Pa/m", "pressure gain GP"),
    ("gq", "m^2/s", "flow gain GQ"),
    ("xss", "m", "saturation displacement xSS"),
    ("clk", "m^3/(s Pa)", "leakage coefficient CLk of the simplified models"),
    ("pvap", "Pa", "PSR floor Pvap of C5/C5q"),
    # HF valve
    ("k_lam", "Pa s/m^4", "edge law: laminar overlap resistance per unit overlap 12 mu/(w c_r^3)"),
    ("k_t", "Pa s^2/m^4", "edge law: turbulent resistance times area^2/w^2, rho/(2 Cd^2 w^2)"),
    ("k_l", "Pa s/m", "edge law: laminar open-edge resistance times area^2/w^2"),
    ("c2", "m^2", "edge law: radial clearance squared"),
    ("lap_s1", "m", "lap of edge S->1"),
    ("lap_1r", "m", "lap of edge 1->R"),
    ("lap_s2", "m", "lap of edge S->2"),
    ("lap_2r", "m", "lap of edge 2->R"),
    ("hclk", "m^3/(s Pa)", "cross-port leakage coefficient of the HF valve"),
    ("p_cav", "Pa", "cavitation floor (gauge)"),
    ("cavitation", "-", "1: port pressures have the floor p_cav"),
    ("cav_void", "-", "1: mass-conserving void volumes at the floor; 0: clip the pressure"),
    ("pr", "Pa", "return pressure"),
    # SQ valve (per-port square-root orifices with a smooth null band)
    ("sq_k", "m^3/(s Pa^0.5)", "orifice coefficient per unit opening GQ*sqrt(2/PSR_nom)"),
    ("sq_dp0", "Pa", "pressure scale of the orifice law's laminar rounding at zero drop"),
    ("sq_s0", "Pa^0.5", "sqrt(sq_dp0)"),
    # fluid
    ("beta", "Pa", "effective bulk modulus"),
    # controller, servo-amplifier, EHSV
    ("ga", "A/m", "controller gain"),
    ("imax", "A", "current saturation"),
    ("xs_stop", "m", "spool end stop"),
    ("u_bias", "-", "EHSV null bias (fraction of xSmax)"),
    ("k_tm", "1/A", "torque-motor input gain tm_gain/imax"),
    ("hys_r", "A", "half-width of the torque-motor hysteresis play"),
    ("thr_r", "A", "half-width of the spool threshold play (dead band)"),
    ("xs_vstop", "-", "1: EHSV slot 1 is the spool speed, zeroed into an end stop (order 2)"),
    ("phi00", "-", "EHSV exact discrete update, row 0"), ("phi01", "-", ""), ("phi02", "-", ""),
    ("phi10", "-", "row 1"), ("phi11", "-", ""), ("phi12", "-", ""),
    ("phi20", "-", "row 2"), ("phi21", "-", ""), ("phi22", "-", ""),
    ("gam0", "-", "EHSV input column"), ("gam1", "-", ""), ("gam2", "-", ""),
    # jack
    ("a1", "m^2", "piston area, chamber 1"),
    ("a2", "m^2", "piston area, chamber 2"),
    ("aj", "m^2", "mean area (A1 + A2)/2"),
    ("m_dt", "kg/s", "mass / dt"),
    ("den", "kg/s", "mass/dt + cj"),
    ("inv_den", "s/kg", "1/(mass/dt + cj)"),
    ("xj_max", "m", "end of travel"),
    ("v0", "m^3", "chamber volume at mid-stroke"),
    ("cj", "N s/m", "viscous friction"),
    ("fsj", "N", "static dry friction"),
    ("fdj", "N", "dynamic dry friction"),
    ("lf_opp", "-", "load-dependent friction per newton of opposing load, 1/EtO - 1"),
    ("lf_aid", "-", "load-dependent friction per newton of aiding load, 1/EtA - 1"),
    ("varcap", "-", "1: chamber volumes vary with XJ"),
    # numerics
    ("dt", "s", "solver step"),
    ("p_abs", "Pa", "divergence guard: |pressure| beyond this is absurd"),
    ("v_abs", "m/s", "divergence guard: |DXJ| beyond this is absurd"),
)
PARAM_NAMES = tuple(p[0] for p in PARAMS)
I = namedtuple("ParamIndex", PARAM_NAMES)(*range(len(PARAMS)))
N_PRM = len(PARAMS)

#: Runs advanced side by side in one block of the batch kernel. 16 fills two 512-bit or four
#: 256-bit registers per operation and keeps a block's work array in L1.
LANES = 16

#: Formulation state slots: what they hold is the formulation's business (C5q: P12; HF: P1, P2).
N_Z = 4

#: Run state carried between calls (and between the steps of :class:`EHAModel`).
STATES: tuple[str, ...] = ("theta", "theta_dot", "xs", "xj", "dxj", "z0", "z1", "z2", "z3",
                           "i_com", "i_fr", "i_psr", "p12", "p1", "p2", "qj", "current",
                           "i_hys", "i_thr")
S = namedtuple("StateIndex", STATES)(*range(len(STATES)))
N_STATE = len(STATES)

#: Signals of one step, in the order the kernels record them.
SIGNALS: tuple[str, ...] = ("t", "com", "fr", "psr", "current", "xs", "xj", "dxj", "p12", "p1",
                            "p2", "qj")
G = namedtuple("SignalIndex", SIGNALS)(*range(len(SIGNALS)))
N_SIG = len(SIGNALS)


def prm(c, name):  # pragma: no cover - replaced by the overload in compiled code
    """Parameter ``name`` (a :data:`PARAMS` name, a string literal) of one run, from its
    constants ``c``: ``prm(c, "dt")``."""
    raise NotImplementedError


@overload(prm, inline="always", prefer_literal=True)
def _prm(c, name):
    # The name is resolved to its index while numba types the kernel, so the access compiles to
    # a constant offset and an unknown name is a compile-time error that names it.
    if not isinstance(name, types.StringLiteral):
        raise TypeError("prm(c, name): name must be a string literal")
    try:
        k = PARAM_NAMES.index(name.literal_value)
    except ValueError:
        raise KeyError(f"prm: {name.literal_value!r} is not a packed parameter (layout.PARAMS)"
                       ) from None
    # a single run holds its constants in a tuple (registers); lane j of a batch block reads
    # them from the block's lane-fastest work array: c = (address of the work array, j) — an
    # address, not the array, so that building c costs no reference counting in the lane loop
    if isinstance(c, types.UniTuple) and isinstance(c.dtype, types.Float):
        return lambda c, name: c[k]
    off = k * LANES
    return lambda c, name: load_f64(c[0], off + c[1])


@intrinsic
def load_f64(typingctx, addr, idx):
    """Load float64 number ``idx`` of the buffer at address ``addr`` (no bounds check: the
    callers index a block's work array with offsets derived from this layout)."""
    sig = types.float64(types.intp, types.intp)

    def codegen(context, builder, signature, args):
        a, i = args
        ptr = builder.inttoptr(a, ir.PointerType(ir.DoubleType()))
        return builder.load(builder.gep(ptr, [i]))

    return sig, codegen


@njit(cache=True, inline="always")
def consts(p):
    """The constants of one run as a tuple (kept in registers by the single-run loop)."""
    return to_fixed_tuple(p, N_PRM)
