"""The one declaration of what the compiled bench reads: parameters, states and signals.

Every run is packed into one float64 vector laid out as :data:`PARAMS` says, and its state into
one vector laid out as :data:`STATES`. Everything else is derived from these tuples: the packing
in :mod:`.run`, the index constants the kernels use (``I.dt``, ``S.xj``), the lane states, batch
signals and lane-block offsets of the batch kernel, the state names of
:class:`~servovalve.model.EHAModel`, and every load and store of a state or a signal in the
kernels (:data:`StepState` and the generated accessors below). A name can be added, removed or
moved here and nowhere else; the order of the declarations is free (a test reverses them and gets
the same bits).

Index constants are namedtuples of ints: numba freezes global tuples, so ``w[I.dt]`` compiles to
a constant offset. The accessors are generated as Python source, one line per field with its
offset as a literal, and inlined into the kernels: the machine code is that of hand-written
loads and stores, in whatever order the declaration has.
"""

from __future__ import annotations

from collections import namedtuple

from llvmlite import ir
from numba import types
from numba.extending import intrinsic
from numba.np.unsafe.ndarray import to_fixed_tuple

from .._jit import njit

__all__ = ["PARAMS", "I", "N_PRM", "STATES", "S", "N_STATE", "STEP_STATES", "StepState",
           "PROFILE_STATES", "Z_STATES", "SIGNALS", "G", "N_SIG", "STATS", "T", "N_STATS",
           "LANE_STATES", "L", "BATCH_SIGNALS", "B", "INPUTS", "BATCH_INPUTS", "N_Z", "LANES",
           "OFF_C", "OFF_S", "OFF_B", "W_SIZE", "prm", "consts", "step_state", "slots",
           "line_slots", "LINE_STATES", "LINE_SEGMENTS",
           "load_state", "store_state", "load_lane", "store_lane", "store_signals",
           "store_lane_signals"]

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
    ("sq_a", "m", "null opening a of the four edges"),
    ("sq_r", "-", "null flow-gain ratio r"),
    ("sq_q2", "m^2", "square of the null band's width q"),
    ("sq_u", "m", "under-lap u of the opening edges beyond the null band"),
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
    # torque-motor coil and amplifier (bench/coil.py; all 0 when off)
    ("coil", "-", "1: the coil's electrics lag the current command"),
    ("coil_ea", "-", "coil: exp(-(R + Ka)/L dt), the current loop's exact update"),
    ("coil_g", "-", "coil: the loop's static gain Ka k_ref/(R + Ka)"),
    ("coil_er", "-", "coil: exp(-R/L dt), the update at a saturated voltage"),
    ("coil_kv", "V/A", "coil: Ka k_ref, the amplifier's gain on the command"),
    ("coil_kvi", "V/A", "coil: Ka, the amplifier's gain on the coil current"),
    ("coil_vmax", "V", "coil: amplifier voltage saturation"),
    ("coil_iv", "A", "coil: v_max/R, the current a saturated voltage drives to"),
    # jack
    ("a1", "m^2", "piston area, chamber 1"),
    ("a2", "m^2", "piston area, chamber 2"),
    ("aj", "m^2", "mean area (A1 + A2)/2"),
    ("m_dt", "kg/s", "mass / dt"),
    ("den", "kg/s", "mass/dt + cj (cj: viscous friction)"),
    ("inv_den", "s/kg", "1/(mass/dt + cj)"),
    ("xj_max", "m", "end of travel"),
    ("v0", "m^3", "chamber volume at mid-stroke"),
    ("fsj", "N", "static dry friction"),
    ("fdj", "N", "dynamic dry friction"),
    ("lf_opp", "-", "load-dependent friction per newton of opposing load, 1/EtO - 1"),
    ("lf_aid", "-", "load-dependent friction per newton of aiding load, 1/EtA - 1"),
    ("varcap", "-", "1: chamber volumes vary with XJ"),
    # lines between valve and jack (formulations/line.py; 0 without lines), per port j = 1, 2
    *((f"ln_k0_{j}", "Pa s/m^3", f"line {j}: dt / capacity of its valve-end node") for j in (1, 2)),
    *((f"ln_cdt_{j}", "m^3/(Pa s)", f"line {j}: segment capacity / dt") for j in (1, 2)),
    *((f"ln_cedt_{j}", "m^3/(Pa s)", f"line {j}: half a segment's capacity / dt (jack end)")
      for j in (1, 2)),
    *((f"ln_ldt_{j}", "Pa s/m^3", f"line {j}: segment inertance / dt") for j in (1, 2)),
    *((f"ln_rl_{j}", "Pa s/m^3", f"line {j}: laminar resistance of a segment") for j in (1, 2)),
    *((f"ln_kt_{j}", "Pa s^0.25/m^2.25", f"line {j}: turbulent resistance / |q|^0.75 (Blasius)")
      for j in (1, 2)),
    *((f"ln_qcr_{j}", "m^3/s", f"line {j}: flow at the critical Reynolds number")
      for j in (1, 2)),
    # numerics
    ("dt", "s", "solver step"),
    ("p_abs", "Pa", "divergence guard: |pressure| beyond this is absurd"),
    ("v_abs", "m/s", "divergence guard: |DXJ| beyond this is absurd"),
)
PARAM_NAMES = tuple(p[0] for p in PARAMS)
I = namedtuple("ParamIndex", PARAM_NAMES)(*range(len(PARAMS)))
N_PRM = len(PARAMS)

#: Runs advanced side by side in one block of the batch kernel (at most; the stride of a
#: block's work array). A lane-step's operations wait on the same lane's previous step, whose
#: results come back through the work array: with 64 lanes, eight 512-bit vector iterations lie
#: between a lane-step and the next step of the same lanes, so the CPU overlaps independent
#: iterations instead of waiting; the rows a step touches (about 70 of them) stay in L1/L2.
LANES = 64

#: Formulation state slots: what they hold is the formulation's business (C5q: P12; HF: P1, P2).
N_Z = 4
Z_STATES: tuple[str, ...] = tuple(f"z{i}" for i in range(N_Z))

#: Segments of a line between valve and jack (formulations/line.py): per port, the pressures of
#: the nodes 1..N (node N is the jack's chamber; node 0, the valve's port, is the formulation's
#: slot) and the flows of the segments 1..N (segment k from node k-1 to node k).
LINE_SEGMENTS = 5
LINE_STATES: tuple[str, ...] = tuple(
    f"l{j}{w}{k}" for j in (1, 2) for w in ("p", "q") for k in range(1, LINE_SEGMENTS + 1))

#: Breakpoint indices of the Com, FR and PSR profiles (moving look-up). They belong to the
#: profiles, not to the physics: the loops carry them as ints, and the lanes of a batch block
#: share them.
PROFILE_STATES: tuple[str, ...] = ("i_com", "i_fr", "i_psr")

#: Run state carried between calls (and between the steps of :class:`EHAModel`).
STATES: tuple[str, ...] = ("theta", "theta_dot", "xs", "xj", "dxj", *Z_STATES, *PROFILE_STATES,
                           "p12", "p1", "p2", "qj", "current", "i_hys", "i_thr", *LINE_STATES,
                           "pj1", "pj2")
S = namedtuple("StateIndex", STATES)(*range(len(STATES)))
N_STATE = len(STATES)

#: The states one step advances: :data:`STATES` less the profile indices, in the same order.
STEP_STATES: tuple[str, ...] = tuple(n for n in STATES if n not in PROFILE_STATES)
#: The step state in compiled code, fields by name (``s.xj``); numba compiles it to a tuple of
#: floats in registers.
StepState = namedtuple("StepState", STEP_STATES)

#: Signals of one step, in the order the kernels record them. A signal with the name of a step
#: state records that state; the others are the step's inputs (time, profile values).
SIGNALS: tuple[str, ...] = ("t", "com", "fr", "psr", "current", "xs", "xj", "dxj", "p12", "p1",
                            "p2", "qj", "pj1", "pj2")
G = namedtuple("SignalIndex", SIGNALS)(*range(len(SIGNALS)))
N_SIG = len(SIGNALS)

#: Per-run statistics returned by the kernels: status, failing step, unconverged-step count,
#: worst residual [Pa].
STATS: tuple[str, ...] = ("status", "n_fail", "n_unconverged", "worst_residual")
T = namedtuple("StatIndex", STATS)(*range(len(STATS)))
N_STATS = len(STATS)

#: Per-lane rows of a batch block's work array: the step state and the run's statistics (the
#: profile indices are the block's).
LANE_STATES: tuple[str, ...] = STEP_STATES + STATS
L = namedtuple("LaneStateIndex", LANE_STATES)(*range(len(LANE_STATES)))
N_LS = len(LANE_STATES)

#: Signals of a batch step (a block's per-step signal rows): the signals less the time (one for
#: the block), plus the tracking error "err" = com - xj.
BATCH_SIGNALS: tuple[str, ...] = tuple(n for n in SIGNALS if n != "t") + ("err",)
B = namedtuple("BatchSignalIndex", BATCH_SIGNALS)(*range(len(BATCH_SIGNALS)))
N_BSIG = len(BATCH_SIGNALS)

# a batch block's work array, every row LANES long: constants | lane states | signals
OFF_C = 0
OFF_S = N_PRM * LANES
OFF_B = OFF_S + N_LS * LANES
W_SIZE = OFF_B + N_BSIG * LANES


def _check_declarations() -> None:
    """Refuse a declaration the accessors cannot serve (at import: a layout edit fails fast)."""
    for what, names in (("PARAMS", PARAM_NAMES), ("STATES", STATES), ("SIGNALS", SIGNALS),
                        ("STATS", STATS), ("LANE_STATES", LANE_STATES),
                        ("BATCH_SIGNALS", BATCH_SIGNALS)):
        if len(set(names)) != len(names):
            raise ValueError(f"layout.{what} names a field twice: {names}")
    if not set(Z_STATES) | set(PROFILE_STATES) <= set(STATES):
        raise ValueError("layout.STATES must hold the formulation slots and the profile indices")


_check_declarations()


# ---- generated accessors ---------------------------------------------------------------------
# numba cannot build a tuple in a loop, and a loop over a tuple of offsets would leave the
# unrolling to LLVM (before or after its vectoriser looks at the lane loop); a generated function
# with one statement per field compiles to exactly the hand-written loads and stores.


def _compile(name: str, lines: list[str], params: list[str]):
    """Compile the generated function ``name(params)`` with body ``lines`` for inlining."""
    src = f"def {name}({', '.join(params)}):\n" + "".join(f"    {ln}\n" for ln in lines)
    ns = {"StepState": StepState}
    exec(compile(src, f"<servovalve.bench.layout.{name}>", "exec"), ns)  # noqa: S102
    fn = ns[name]
    fn.__doc__ = src  # the generated source, for the curious reader
    return njit(inline="always")(fn)


def gen_step_state(fields: tuple[str, ...] = STEP_STATES,
                   groups: dict[str, tuple[str, ...]] | None = None):
    """``step_state(name=value, ..., z=slots, zl=line)``: a :data:`StepState` from its fields by
    name (call it with keywords), each group of ``groups`` (default: the formulation slots ``z``
    and the line states ``zl``) given as one tuple."""
    groups = {"z": Z_STATES, "zl": LINE_STATES} if groups is None else groups
    home = {n: (g, names.index(n)) for g, names in groups.items() for n in names}
    params = [home[n][0] if n in home else n for n in fields]
    params = [p for i, p in enumerate(params) if p not in params[:i]]
    args = [f"{home[n][0]}[{home[n][1]}]" if n in home else n for n in fields]
    return _compile("step_state", [f"return StepState({', '.join(args)})"], params)


def gen_slots(slots: tuple[str, ...] = Z_STATES, name: str = "slots"):
    """``slots(s)``: the formulation slots of step state ``s`` as a tuple (z0, z1, ...)."""
    return _compile(name, [f"return ({''.join(f's.{n}, ' for n in slots)})"], ["s"])


def gen_load(name: str, offset: dict[str, int], lane: bool,
             fields: tuple[str, ...] = STEP_STATES, zero: tuple[str, ...] = ()):
    """``name(a)`` (``name(a, k)`` if ``lane``): a :data:`StepState` whose field ``n`` is
    ``a[offset[n]]`` (``a[offset[n] + k]``), or 0.0 for the fields of ``zero``."""
    k = " + k" if lane else ""
    args = ", ".join("0.0" if n in zero else f"a[{offset[n]}{k}]" for n in fields)
    return _compile(name, [f"return StepState({args})"], ["a", "k"] if lane else ["a"])


def gen_store(name: str, offset: dict[str, int], lane: bool, values: tuple[str, ...],
              fields: tuple[str, ...] = STEP_STATES):
    """``name(a, s, *values)`` (``name(a, k, s, *values)`` if ``lane``): store every field of
    ``offset`` at ``a[offset[n]]`` (``+ k``): step-state field ``n`` of ``s``, or else the
    argument ``n`` (one of ``values``; call with keywords)."""
    k = " + k" if lane else ""
    unknown = set(offset) - set(fields) - set(values)
    if unknown:
        raise ValueError(f"layout: no value for {sorted(unknown)}")
    lines = [f"a[{off}{k}] = {'s.' if n in fields else ''}{n}" for n, off in offset.items()]
    return _compile(name, lines, (["a", "k"] if lane else ["a"]) + ["s", *values])


def _offsets(names: tuple[str, ...], base: int = 0, stride: int = 1,
             only: tuple[str, ...] | None = None) -> dict[str, int]:
    return {n: base + i * stride for i, n in enumerate(names) if only is None or n in only}


#: ``step_state(theta=..., ..., z=slots)``: the step state, by name
step_state = gen_step_state()
#: ``slots(s)``: the formulation slots of a step state as a tuple
slots = gen_slots()
#: ``line_slots(s)``: the line states of a step state as a tuple (:data:`LINE_STATES` order)
line_slots = gen_slots(LINE_STATES, "line_slots")
#: ``load_state(state)`` / ``store_state(state, s)``: a step state from / into a run-state vector
load_state = gen_load("load_state", _offsets(STATES, only=STEP_STATES), False)
store_state = gen_store("store_state", _offsets(STATES, only=STEP_STATES), False, ())
#: ``load_lane(w, k)`` / ``store_lane(w, k, s)``: lane ``k``'s step state in a block's work array
_LANE_OFF = _offsets(LANE_STATES, OFF_S, LANES, only=STEP_STATES)
load_lane = gen_load("load_lane", _LANE_OFF, True)
store_lane = gen_store("store_lane", _LANE_OFF, True, ())
#: the same for a kernel without lines, whose line states stay 0: they are neither loaded nor
#: stored in the lane loop (a batch step moves only the states it uses)
load_lane_nolines = gen_load("load_lane_nolines", _LANE_OFF, True, zero=LINE_STATES)
store_lane_nolines = gen_store("store_lane_nolines",
                               {n: o for n, o in _LANE_OFF.items() if n not in LINE_STATES},
                               True, ())
#: the signals that are no step state: arguments of the record stores (by keyword)
INPUTS: tuple[str, ...] = tuple(n for n in SIGNALS if n not in STEP_STATES)
BATCH_INPUTS: tuple[str, ...] = tuple(n for n in BATCH_SIGNALS if n not in STEP_STATES)
#: ``store_signals(row, s, t=..., com=..., ...)``: one recorded row of a single run
store_signals = gen_store("store_signals", _offsets(SIGNALS), False, INPUTS)
#: ``store_lane_signals(w, k, s, com=..., ..., err=...)``: lane ``k``'s batch signals of a step
store_lane_signals = gen_store("store_lane_signals", _offsets(BATCH_SIGNALS, OFF_B, LANES),
                               True, BATCH_INPUTS)


@intrinsic(prefer_literal=True)
def prm(typingctx, c, name):
    """Parameter ``name`` (a :data:`PARAMS` name, a string literal) of one run, from its
    constants ``c``: ``prm(c, "dt")`` (compiled code only).

    The name is resolved to its index while numba types the kernel, so the access compiles to a
    constant offset and an unknown name is a compile-time error that names it. An intrinsic, not
    an overload: an overload compiles a function of its own for every name before it is inlined,
    which made the parameter reads a large part of a kernel's compile time.
    """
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
        def codegen(context, builder, signature, args):
            return builder.extract_value(args[0], k)

        return c.dtype(c, name), codegen
    if not (isinstance(c, types.BaseTuple) and len(c) == 2
            and all(isinstance(t, types.Integer) for t in c)):
        raise TypeError("prm(c, name): c must be a run's constants (a tuple of floats) or a "
                        "batch lane (work-array address, lane)")
    off = k * LANES

    def codegen_lane(context, builder, signature, args):
        a = builder.extract_value(args[0], 0)
        j = builder.extract_value(args[0], 1)
        ptr = builder.inttoptr(a, ir.PointerType(ir.DoubleType()))
        idx = builder.add(j, ir.Constant(j.type, off))
        return builder.load(builder.gep(ptr, [idx]))

    return types.float64(c, name), codegen_lane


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
