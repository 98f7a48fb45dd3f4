"""Scenario parameters -> packed parameters in native code: the derivation ``pack_values`` runs.

The native export's parameters are the scenario's own (``jack.mass``, ``ehsv.w_tm``, ...), not
the packed values the step reads: :func:`derive_function` is the compiled function that turns
them into the packed parameters (:data:`servovalve.bench.layout.PARAMS`) and the state at rest,

.. code-block:: c

    int32_t derive(const double *u, const double *u0, const double *k, const double *base,
                   double *prm, double *state, double *work);

and it is made of the *same* Python functions :func:`servovalve.bench.run.pack_values` and
:func:`~servovalve.bench.run.initial_state` call (plain floats in, floats out:
:func:`~servovalve.bench.run.jack_packed`, :func:`~servovalve.bench.run.guard_bounds`, the
formulation's ``guard_law``, :func:`~servovalve.bench.ehsv.ehsv_scalars`,
:func:`~servovalve.bench.ehsv.ehsv_ab`, :func:`~servovalve.bench.coil.coil_packed`,
:func:`~servovalve.formulations.line.line_constants`, ...). Python runs them as they are; the
export registers them with numba (``register_jitable``, at export only, so ``simulate`` compiles
nothing more) and compiles this function through :mod:`.codegen` as it compiles the step. An
edit to one of them changes ``pack_values`` and the export together.

``u`` holds the tunable values in :data:`INPUTS` order, ``u0`` the export's, ``k`` the export's
constants (:data:`CONSTANTS`: what is fixed at export), ``base`` the export's packed parameters
then its state at rest; ``prm`` and ``state`` receive the result, ``work`` is 68 doubles of
scratch. Returns 0, :data:`LINE_DT` when dt is too coarse for the lines,
:data:`REST_UNSOLVED` when the static solve of the port pressures at rest does not converge, or
:data:`REST_MOVED` when the spool's position at rest moves for a formulation whose state at
rest the export keeps (one with neither ``native_rest_p12`` nor ``native_rest_ports``: SQ).

The valve component (``servovalve export --component valve``) derives its parameters with the
same parts (:func:`derive_function` with ``component="valve"``, :data:`VALVE_DERIVE_ARGS`):
the named fluid's ρ, μ, β, the valve's packed values (the HF edge law, the simplified gains,
the formulation's ``native_packed``), the EHSV's, then the formulation's ``valve_law_values``
(which the Python valve FMU's ``valve_law_args`` calls too); :func:`valve_tunable` and
:func:`valve_fixed_reasons` say what it lets tune.

The one numerical primitive with two implementations is the EHSV's matrix exponential: Python
uses scipy's (``bench.ehsv.ehsv_discrete``); the export uses :func:`zoh_taylor` (a Taylor
series with balancing, scaling and squaring, no library). When what the EHSV's A and B read
(ehsv.order, w_tm, zeta_tm, w_sp, xs_max, w_2nd, zeta_2nd) and dt are the export's, the
export's discrete update (scipy's) is kept, so the values are bit-identical; otherwise they
agree to the rounding of the two algorithms (measured in tests/test_native_derive.py).
"""

from __future__ import annotations

__all__ = ["INPUTS", "CONSTANTS", "COMMON", "tunable", "input_values", "constant_values",
           "derive_function", "derive_ir", "REST_MOVED", "LINE_DT", "REST_UNSOLVED",
           "PACKED_REFUSED", "PACKED_KEPT", "GAINS_RANGE", "OIL_RANGE", "OIL_BETA",
           "OIL_TUNABLE", "DERIVED_GAINS", "gains_derived", "fixed_reasons",
           "zoh_taylor",
           "consistency_rules",
           "input_rows", "DERIVE_ARGS", "VALVE_DERIVE_ARGS", "valve_tunable",
           "valve_fixed_reasons"]

#: Every scenario parameter the compiled derivation reads, as (section, name).
INPUTS: tuple[tuple[str, str], ...] = (
    ("controller", "ga"),
    *(("jack", n) for n in ("a1", "a2", "mass", "xj_max", "v0", "cj", "fsj", "fdj", "eta_opp",
                            "eta_aid")),
    *(("ehsv", n) for n in ("imax", "w_tm", "zeta_tm", "w_sp", "xs_max", "xs_stop", "tm_gain",
                            "xs_bias", "hysteresis", "threshold", "order", "w_2nd",
                            "zeta_2nd")),
    ("numerics", "dt"),
    ("fluid", "beta"), ("fluid", "p_cav"), ("fluid", "rho"), ("fluid", "mu"), ("fluid", "re_cr"),
    ("fluid", "pvap"),
    *(("hf", n) for n in ("w", "c_r", "cd", "lap_s1", "lap_1r", "lap_s2", "lap_2r", "clk")),
    *(("coil", n) for n in ("r20", "inductance", "alpha", "temperature", "bandwidth", "v_max")),
    *(("line", n) for n in ("l1", "l2", "bore", "wall", "e_wall", "re_cr")),
    *(("gains", n) for n in ("gp", "gq", "clk", "pvap", "psr_nom", "ql", "ql_clk")),
    ("supply", "pr"), ("supply", "psr_nom"),
    ("oil", "temperature"), ("oil", "air"), ("oil", "n_air"),
)
INPUT_NAMES = tuple(f"{s}.{n}" for s, n in INPUTS)
_U = {n: k for k, n in enumerate(INPUT_NAMES)}

#: Tunable for every model: the controller, the jack, the EHSV, the solver step, the oil's bulk
#: modulus; the coil's values when the export has the coil on, the lines' when it has lines.
COMMON = ("controller.", "jack.", "ehsv.", "numerics.dt", "fluid.beta")

#: The export's constants the derivation reads (fixed at export): the coil and lines on or off,
#: the profiles' extremes and values at t = 0 (the guard's bounds and the state at rest), the
#: nominal supply.
CONSTANTS = ("code", "coil_on", "line_on", "psr_ext", "fr_ext", "psr_prof", "com0",
             "psr0", "z_p12", "gd_gp", "gd_gq", "gd_clk", "gd_pvap", "gd_psr_nom",
             "oil_on", *(f"oil_c{j}" for j in range(10)))

#: The simplified gains the derivation computes from the HF geometry, the oil and the supply
#: where the export's are analytic (:func:`gains_derived`), and the scenario parameters each
#: follows from (``valves.gains.analytic_gains``).
DERIVED_GAINS = {"gp": ("hf.c_r", "hf.cd", "fluid.rho", "fluid.mu", "supply.psr_nom"),
                 "gq": ("hf.w", "hf.cd", "fluid.rho", "supply.psr_nom"),
                 "clk": ("hf.clk",), "pvap": ("fluid.pvap",), "psr_nom": ("supply.psr_nom",)}
_K = {n: k for k, n in enumerate(CONSTANTS)}

#: derive's status when the spool's position at rest moves where the export keeps the state at
#: rest it solved (the formulation's ``native_rest_p12`` is None)
REST_MOVED = 1
#: derive's status when dt is too coarse for the lines (``formulations.line.check``)
LINE_DT = 2
#: derive's status when the static solve of the port pressures at rest does not converge
REST_UNSOLVED = 3
#: derive's status when the formulation's ``native_packed`` refuses the gains (code 1: SQ's
#: null flow-gain ratio at its bound)
PACKED_REFUSED = 4
#: derive's status when the analytic gains from the HF geometry leave the simplified models'
#: range (``valves.gains.analytic_gains`` refuses them)
GAINS_RANGE = 6
#: derive's status when a value the formulation's ``native_packed`` keeps from the export
#: (code 2: SQ's null opening read with a cross-port leak) would move: a gain it follows from
#: changed
PACKED_KEPT = 5
#: derive's status when the named fluid's ρ, μ or β at oil.temperature leaves the [fluid]
#: table's range
OIL_RANGE = 7
#: derive's status when the supply or the load needs a pressure beyond OIL_FRACTION of the
#: named fluid's β (``Scenario._check_oil``)
OIL_BETA = 8
#: Tunable with a named fluid at export (``oil.fluid`` > 0): what ρ, μ and β follow from
#: (``fluids.properties_of``, which ``Scenario.fluid_at`` calls), in place of ``fluid.rho``,
#: ``fluid.mu``, ``fluid.beta``
OIL_TUNABLE = ("oil.temperature", "oil.air", "oil.n_air")

#: The compiled derivation's C arguments, in order (name, C type, meaning).
DERIVE_ARGS = (("u", "const double *", "the tunable scenario parameters (derive.INPUTS order)"),
               ("u0", "const double *", "the export's values of them"),
               ("k", "const double *", "the export's constants (derive.CONSTANTS order)"),
               ("base", "const double *", "the export's packed parameters, then its state"),
               ("prm", "double *", "out: packed parameters (layout.PARAMS order)"),
               ("state", "double *", "out: the state at rest (layout.STATES order)"),
               ("work", "double *", "scratch, 68 doubles"))


#: The valve component's compiled derivation's C arguments (the bench's, with ``out`` for the
#: state): ``prm`` receives the packed values the EHSV step and the law read (layout.PARAMS
#: order), ``out`` the law's constants then the EHSV table's values its state at rest reads.
VALVE_DERIVE_ARGS = (DERIVE_ARGS[0], DERIVE_ARGS[1], DERIVE_ARGS[2],
                     ("base", "const double *", "the export's packed parameters"),
                     DERIVE_ARGS[4],
                     ("out", "double *", "out: the valve law's constants, then ehsv.xs_max, "
                                         "tm_gain, imax, xs_bias, xs_stop"),
                     DERIVE_ARGS[6])

#: Sections the valve component reads (its law and, with the current as input, its EHSV),
#: as its Python FMU does (``servovalve.fmi._vars.valve_variables``)
VALVE_READS = ("fluid.", "supply.", "hf.", "gains.", "oil.")
VALVE_READS_EHSV = ("ehsv.", "numerics.dt")


def valve_tunable(model, scenario, valve_input: str) -> tuple[str, ...]:
    """The scenario parameters the native valve component of ``model`` lets a user change at
    instantiation: those of :func:`tunable` its law reads (and the EHSV's with the current as
    input) that the Python valve FMU has as parameters (not ``fluid.beta``, ``supply.pr``,
    ``oil.air``, ``oil.n_air``: the steady law has no capacity, the return pressure is an
    input)."""
    from ..fmi._vars import _VALVE_UNUSED

    reads = VALVE_READS + (VALVE_READS_EHSV if valve_input == "current" else ())
    return tuple(n for n in tunable(model, scenario)
                 if n.startswith(reads) and n not in _VALVE_UNUSED)


def valve_fixed_reasons(model, scenario, valve_input: str, names=None
                        ) -> list[tuple[str, str]]:
    """Why the valve component fixes what :func:`valve_tunable` leaves out, as (parameters,
    reason): the bench export's reasons that concern what the valve reads, and what it does
    not read."""
    names = valve_tunable(model, scenario, valve_input) if names is None else names
    reads = VALVE_READS + (VALVE_READS_EHSV if valve_input == "current" else ())
    out = []
    for what, why in fixed_reasons(model, scenario):
        if any(w.strip().startswith(reads) for w in what.replace(" and ", ", ").split(",")):
            out.append((what, why))
    out.append(("fluid.beta, supply.pr, oil.air, oil.n_air", "the steady valve law has no "
                "capacity (beta and the entrained air enter only the bulk modulus) and the "
                "return pressure is the input pr where a law reads it: the Python valve FMU "
                "has no such parameters either"))
    out.append(("controller.*, jack.*, line.*, coil.*", "not in the valve component (the "
                "bench's; the coil's lag is the Python valve FMU's, not compiled here)"))
    if valve_input != "current":
        out.append(("ehsv.*, numerics.dt", "the spool displacement is the input: no EHSV"))

    def covered(n: str) -> bool:
        for what, _why in out:
            for w in what.replace(" and ", ", ").split(","):
                w = w.strip().split(" ")[0]
                if n == w or (w.endswith(".*") and n.startswith(w[:-1])):
                    return True
        return False

    left = [n for n in INPUT_NAMES if n.startswith(reads) and n not in names
            and not covered(n)]
    if "supply.psr_nom" in left:
        out.append(("supply.psr_nom", "the gains the law reads follow from it through a "
                    "derivation the export does not compile (fitted gains, gains.ql read from "
                    "the HF valve, a data sheet's ratings)"))
        left.remove("supply.psr_nom")
    if left:
        out.append((", ".join(left), "this model's valve law, as the scenario gives it, "
                    "does not read them, or they are derived from others (the analytic gains "
                    "from the HF geometry, the oil and the supply: tune those)"))
    return out


def fixed_values(model, scenario, valve) -> dict[str, float]:
    """The export's values :func:`consistency_rules` reads for what is not tunable."""
    vals = dict(zip(INPUT_NAMES, input_values(model, scenario, valve), strict=True))
    vals["psr_prof"] = float(scenario.psr.max())
    vals["fr_ext"] = max(abs(scenario.fr.min()), abs(scenario.fr.max()))
    vals["com_ext"] = max(abs(scenario.com.min()), abs(scenario.com.max()))
    vals["oil_on"] = float(scenario.oil.active)
    if scenario.oil.active:  # the named fluid's data range, widened as the Oil table allows
        from ..fluids import fluid_data
        from ..params import OIL_T_MARGIN

        lo, hi = fluid_data(int(scenario.oil.fluid)).t_range
        vals["oil_t_lo"], vals["oil_t_hi"] = lo - OIL_T_MARGIN, hi + OIL_T_MARGIN
    return {k: float(v) for k, v in vals.items()}


def _formulation(model):
    import importlib

    return importlib.import_module(model.strategy.module)


def tunable(model, scenario) -> tuple[str, ...]:
    """The scenario parameters (``section.name``, :data:`INPUTS` order) the native export of
    ``model`` with ``scenario`` lets a user change at instantiation: :data:`COMMON`, the coil's
    with the coil on, the lines' with lines, and the formulation's ``NATIVE_TUNABLE``; none for
    a formulation registered without the plain-float ``guard_law`` hook (the guard's bound is
    then not derivable, so everything stays the export's)."""
    mod = _formulation(model)
    if not hasattr(mod, "guard_law"):  # the guard's bound cannot be derived: all fixed
        return ()
    own = set(getattr(mod, "NATIVE_TUNABLE", ()))
    over = scenario.gains_overrides
    for key, names in getattr(mod, "NATIVE_TUNABLE_GIVEN", {}).items():
        if key.removeprefix("gains.") in over:  # the derivation it stands for is not needed
            own.update(names)
    if model.strategy.needs_gains and scenario.gains_mode == "fit":
        # fitted gains are the result of an identification run (a least-squares fit to the HF
        # map), not a derivation: fixed, but for a gain the scenario sets itself
        own -= {f"gains.{g}" for g in DERIVED_GAINS if g not in over}
    derived = gains_derived(model, scenario)
    for g in derived:  # a derived gain follows its sources; a given one is set itself
        own.discard(f"gains.{g}")
        own.update(DERIVED_GAINS[g])
    if model.strategy.needs_gains:
        # supply.psr_nom moves the gains derived from it: tunable where each is derived here
        # or given (gains.ql is HF's null leakage read on the stand, not derived here)
        deps = (("gp", "gq", "psr_nom", "ql") if scenario.gains_mode == "analytic"
                else ("gp", "gq", "clk", "pvap", "psr_nom", "ql", "ql_clk"))
        if not all(g in derived or g in scenario.gains_overrides
                   or (g == "ql" and "gains.ql" not in own) for g in deps):
            own.discard("supply.psr_nom")
    else:
        own.add("supply.psr_nom")
    if getattr(scenario, "datasheet", None) is not None:
        # a data sheet's valve is derived again at a new nominal supply (its ratings are
        # stated at it: Scenario._rederive), which the export does not compile
        own.discard("supply.psr_nom")
    coil_on = scenario.coil is not None and scenario.coil.on
    out = []
    for n in INPUT_NAMES:
        if (n.startswith(COMMON) or n in own or (coil_on and n.startswith("coil."))
                or (scenario.line.on and n.startswith("line."))):
            out.append(n)
    if scenario.oil.active:
        # ρ, μ, β follow from the named fluid at oil.temperature and the chambers' null
        # pressure supply.pr + supply.psr_nom/2: the temperature and the supply stay tunable
        # where everything ρ and μ enter is derived here (not, e.g., SQ's gains.ql, HF's null
        # leakage, or fitted gains); the air enters β alone
        free = "fluid.rho" in out and "fluid.mu" in out
        drop = {"fluid.rho", "fluid.mu", "fluid.beta"}
        if not free:
            drop |= {"supply.pr", "supply.psr_nom"}
        add = set(OIL_TUNABLE) if free else set(OIL_TUNABLE) - {"oil.temperature"}
        out = [n for n in INPUT_NAMES if (n in out and n not in drop) or n in add]
    return tuple(out)


def fixed_reasons(model, scenario, names=None) -> list[tuple[str, str]]:
    """Why the export fixes what :func:`tunable` leaves out, as (parameters, reason) for the
    C header and the README (``names``: the tunable list, default :func:`tunable`'s)."""
    names = tunable(model, scenario) if names is None else names
    mod = _formulation(model)
    out = []
    if not names:
        return [("every scenario parameter", f"the {model.strategy.name} formulation has no "
                 "plain-float guard_law hook: the guard's bound is not derived")]
    if model.strategy.needs_gains and scenario.gains_mode == "fit":
        fitted = [f"gains.{g}" for g in DERIVED_GAINS if g not in scenario.gains_overrides]
        if fitted:
            out.append((", ".join(fitted) + ", and hf.*, fluid.rho, fluid.mu, supply.psr_nom "
                        "they are fitted from", "fitted gains (scenario gains = \"fit\") are "
                        "the result of an identification run, a least-squares fit to the HF "
                        "static map, not a derivation: export again, or set the gain in "
                        "[gains] to tune it"))
    if ("gains.ql" in getattr(mod, "NATIVE_TUNABLE", ()) and scenario.gains_mode == "analytic"
            and "ql" not in scenario.gains_overrides):
        out.append(("hf.*, fluid.rho, fluid.mu, fluid.re_cr", "gains.ql is the HF valve's "
                    "null leakage as the stand reads it (a sampled peak refined by a bounded "
                    "scalar search, not compiled), which they set: state gains.ql to tune them"))
    if getattr(scenario, "datasheet", None) is not None:
        out.append(("supply.psr_nom", "a data sheet's ratings are stated at it: its valve is "
                    "derived again at a new one (not compiled)"))
    if scenario.oil.active:
        out.append(("fluid.rho, fluid.mu, fluid.beta", "derived from the named fluid "
                    "(oil.*) at instantiation"))
        out.append(("oil.fluid, oil.t_ref, oil.dt_update", "the fluid's tables are compiled "
                    "as constants of the export; t_ref is the temperature a data sheet's "
                    "geometry is derived at; dt_update is simulate()'s temperature profile"))
        if "oil.temperature" not in names:
            out.append(("oil.temperature, supply.pr, supply.psr_nom", "they move fluid.rho and "
                        "fluid.mu, which enter a derivation the export does not compile (the "
                        "gains' above)"))
    else:
        out.append(("oil.*", "no named fluid at export (oil.fluid = 0): the [fluid] table's "
                    "constants are the parameters"))
    return out


def gains_derived(model, scenario) -> tuple[str, ...]:
    """The simplified gains (:data:`DERIVED_GAINS` names) the derivation computes from the HF
    geometry, the oil and the supply (``valves.gains.analytic_gp_gq``): those of analytic gains
    the scenario does not set itself, for a formulation whose law does not read gains.ql (the
    HF valve's null leakage as the stand reads it, a search the export does not compile). None
    for fitted gains (a least-squares fit to the HF map)."""
    if not model.strategy.needs_gains or scenario.gains_mode != "analytic":
        return ()
    if ("gains.ql" in getattr(_formulation(model), "NATIVE_TUNABLE", ())
            and "ql" not in scenario.gains_overrides):
        return ()
    return tuple(g for g in DERIVED_GAINS if g not in scenario.gains_overrides)


def _component(scenario, valve, section: str):
    from ..bench.run import run_ehsv

    if section == "ehsv":
        return run_ehsv(scenario, valve)
    if section == "gains":
        return valve.gains
    if section == "fluid":
        return valve.fluid
    if section == "hf":
        return valve.geometry
    if section == "supply":
        return valve.supply
    return getattr(scenario, section)


def input_values(model, scenario, valve) -> list[float]:
    """The export's values of :data:`INPUTS` (the EHSV, gains, fluid and supply the run uses:
    a data sheet's where the valve comes from one). A table that is off (no coil) gives its
    defaults."""
    from ..params import Coil

    out = []
    for s, n in INPUTS:
        comp = _component(scenario, valve, s)
        if comp is None and s == "coil":
            comp = Coil()
        out.append(float(getattr(comp, n)))
    return out


def constant_values(model, scenario, valve) -> list[float]:
    """The export's :data:`CONSTANTS`."""
    from ..bench.run import profile_extremes
    from ..fluids import fluid_constants

    psr_ext, fr_ext = profile_extremes(scenario)
    v = {"code": float(model.code), "coil_on": float(scenario.coil is not None
                                                     and scenario.coil.on),
         "line_on": float(scenario.line.on), "psr_ext": psr_ext, "fr_ext": fr_ext,
         "psr_prof": float(scenario.psr.max()),
         "com0": float(scenario.com(0.0)), "psr0": float(scenario.psr(0.0)),
         "z_p12": float("p12" in model.strategy.states)}
    derived = gains_derived(model, scenario)
    for g in DERIVED_GAINS:
        v[f"gd_{g}"] = float(g in derived)
    v["oil_on"] = float(scenario.oil.active)
    oc = fluid_constants(int(scenario.oil.fluid)) if scenario.oil.active else (0.0,) * 10
    for j in range(10):
        v[f"oil_c{j}"] = oc[j]
    return [float(v[n]) for n in CONSTANTS]


def input_rows(names) -> list[tuple[str, str, str, object]]:
    """(name, unit, description, Bounds) of scenario parameters ``names`` from their tables."""
    import dataclasses

    from ..params import DEFAULT_COMPONENTS

    meta = {}
    for cls in DEFAULT_COMPONENTS:
        for f in dataclasses.fields(cls):
            meta[f"{cls.section}.{f.name}"] = (f.metadata["unit"], f.metadata["doc"],
                                               f.metadata["bounds"])
    return [(n, *meta[n]) for n in names]


def consistency_rules(model, names, fixed: dict[str, float] | None = None
                      ) -> list[tuple[str, str, str]]:
    """The tables' cross-parameter checks that involve tunable ``names``, as (C condition that
    is true when the values are bad, the parameter it names, the reason): the
    ``_check_consistency`` rules of :mod:`servovalve.params` and the symmetric jack of a model
    without port pressures (``pack_values``'s refusal), written over the C struct's fields
    ``sc->section_name``, and the scenario's own checks (``Scenario._check_oil``, the command's
    bound) with the export's fixed values ``fixed`` (scenario parameters by name, and
    ``psr_prof``: max(profiles.psr) [Pa], ``fr_ext`` [N], ``com_ext`` [m]: the
    profiles' largest |FR| and |Com|) as literals; a rule that involves no tunable value is
    left out. tests/test_native_derive.py checks each against the Python tables."""
    import re

    from ..bench.scenario import COM_STROKES, OIL_FRACTION
    from ..params import OIL_T_MARGIN

    f = {n: "sc->" + n.replace(".", "_") for n in names}
    rules = [
        ("jack.fdj", "{jack.fdj} > {jack.fsj}", "must be <= jack.fsj (dynamic <= static)"),
        ("jack.v0", "{jack.a1} * {jack.xj_max} >= {jack.v0} || "
                    "{jack.a2} * {jack.xj_max} >= {jack.v0}",
         "must exceed jack.a1*jack.xj_max and jack.a2*jack.xj_max so no chamber volume reaches "
         "zero at the end of travel"),
        ("ehsv.xs_stop", "{ehsv.xs_stop} < {ehsv.xs_max}", "must be >= ehsv.xs_max"),
        ("ehsv.order", "{ehsv.order} != 2.0 && {ehsv.order} != 3.0",
         "must be 2 (2nd-order low-pass) or 3 (torque motor + spool)"),
        ("ehsv.w_sp", "{ehsv.order} == 3.0 && !({ehsv.w_sp} < 2.0 * {ehsv.zeta_tm} * "
                      "{ehsv.w_tm})",
         "unstable torque-motor/spool loop: needs w_sp < 2*zeta_tm*w_tm (Routh-Hurwitz)"),
        ("coil.bandwidth", "!(2.0 * 3.141592653589793 * {coil.bandwidth} * {coil.inductance} "
                           "- {coil.r20} > 0.0)",
         "gives an amplifier gain Ka = 2*pi*bandwidth*L - R20 <= 0: raise coil.bandwidth"),
        ("line.wall", "{line.wall} > 0.0 && {line.wall} > 0.25 * {line.bore}",
         "is above a quarter of line.bore: the thin-wall compliance does not hold"),
        ("line.l1", "!({line.l1} > 0.0 && {line.l2} > 0.0)",
         "the export has lines: line.l1 and line.l2 must both be > 0"),
    ]
    rules += [
        ("fluid.beta", "{supply.pr} + {psr_prof} > " f"{OIL_FRACTION!r}" " * {fluid.beta}",
         "the supply supply.pr + max(profiles.psr) is beyond "
         f"{OIL_FRACTION:g} x fluid.beta: the oil's linear compressibility does not hold"),
        ("fluid.beta", "{supply.pr} + {supply.psr_nom} > " f"{OIL_FRACTION!r}"
                       " * {fluid.beta}",
         "the supply supply.pr + supply.psr_nom is beyond "
         f"{OIL_FRACTION:g} x fluid.beta: the oil's linear compressibility does not hold"),
        ("fluid.beta", "({jack.a1} < {jack.a2} ? {fr_ext} / {jack.a1} : {fr_ext} / {jack.a2}) > "
                       f"{OIL_FRACTION!r}" " * {fluid.beta}",
         "the largest load on the smaller jack area needs a pressure beyond "
         f"{OIL_FRACTION:g} x fluid.beta: the oil's linear compressibility does not hold"),
        ("fluid.p_cav", "{fluid.p_cav} >= {supply.pr}",
         "the cavitation floor fluid.p_cav must be below the return pressure supply.pr"),
        ("jack.xj_max", "{com_ext} > " f"{COM_STROKES!r}" " * {jack.xj_max}",
         f"the command profile exceeds {COM_STROKES:g} x jack.xj_max"),
    ]
    if fixed and fixed.get("oil_on"):
        # with a named fluid β is derived (the compiled derivation checks these with it:
        # OIL_BETA); the temperature stays within the fluid's data (Oil._check_consistency)
        rules = [r for r in rules if "{fluid.beta}" not in r[1]]
        rules.append(("oil.temperature", "{oil.temperature} < {oil_t_lo} || "
                                         "{oil.temperature} > {oil_t_hi}",
                      "is outside the named fluid's viscosity data widened by "
                      f"{OIL_T_MARGIN:g} K: its viscosity law is not extrapolated further"))
    if not model.strategy.has_ports:
        rules.append(("jack.a2", "{jack.a1} != {jack.a2}",
                      f"model {model.name} assumes a symmetric jack: jack.a2 must equal "
                      "jack.a1 (a model with port pressures takes an asymmetric one)"))
    fixed = fixed or {}
    lit = {n: f"({float(x).hex()})" for n, x in fixed.items() if n not in f}
    out = []
    for n, cond, why in rules:
        refs = re.findall(r"\{([\w.]+)\}", cond)
        own = [r for r in refs if r in f]
        if own and all(r in f or r in lit for r in refs):
            name = n if n in f else own[0]
            out.append((re.sub(r"\{([\w.]+)\}", lambda m: f.get(m.group(1))
                               or lit[m.group(1)], cond), name, why))
    return out


def zoh_taylor(a, b, dt, w):
    """The exact zero-order-hold update (Φ (9, row by row), Γ (3)) of dz/dt = A z + B u for
    step ``dt`` [s]: exp([[A dt, B dt], [0, 0]]) by a Taylor series of 20 terms on the matrix
    scaled by a power of two to a norm <= 1/2, squared back. ``w``: 68 doubles of scratch.
    The export's matrix exponential (Python's is scipy's)."""
    for i in range(68):
        w[i] = 0.0
    m = 0  # M at w[0:16], E at w[16:32], term at w[32:48], product at w[48:64]
    for r in range(3):
        for c in range(3):
            w[m + 4 * r + c] = a[3 * r + c] * dt
        w[m + 4 * r + 3] = b[r] * dt
    # balance by powers of two (exact): D^-1 M D with every row and column of like size, so
    # the squarings do not carry the large entries' rounding into the small ones
    for i in range(4):
        w[64 + i] = 1.0
    for _sweep in range(10):
        done = True
        for i in range(4):
            c = 0.0
            r = 0.0
            for j in range(4):
                if j != i:
                    c += abs(w[m + 4 * j + i])
                    r += abs(w[m + 4 * i + j])
            if c == 0.0 or r == 0.0:
                continue
            f = 1.0
            s = c + r
            while c < 0.5 * r:
                c *= 2.0
                r *= 0.5
                f *= 2.0
            while c >= 2.0 * r:
                c *= 0.5
                r *= 2.0
                f *= 0.5
            if c + r < 0.95 * s:
                done = False
                w[64 + i] *= f
                for j in range(4):
                    w[m + 4 * i + j] /= f
                    w[m + 4 * j + i] *= f
        if done:
            break
    norm = 0.0
    for r in range(4):
        s = 0.0
        for c in range(4):
            s += abs(w[m + 4 * r + c])
        norm = s if s > norm else norm
    n_sq = 0
    scale = 1.0
    while norm * scale > 0.5:
        scale *= 0.5
        n_sq += 1
    for i in range(16):
        w[i] *= scale
        w[16 + i] = w[i] + (1.0 if i % 5 == 0 else 0.0)
        w[32 + i] = w[i]
    nf = 1.0  # the term's order as a double: an integer's conversion is a library call on armv7
    for _n in range(2, 21):
        nf += 1.0
        for r in range(4):
            for c in range(4):
                s = 0.0
                for j in range(4):
                    s += w[32 + 4 * r + j] * w[4 * j + c]
                w[48 + 4 * r + c] = s / nf
        for i in range(16):
            w[32 + i] = w[48 + i]
            w[16 + i] += w[48 + i]
    for _q in range(n_sq):
        for r in range(4):
            for c in range(4):
                s = 0.0
                for j in range(4):
                    s += w[16 + 4 * r + j] * w[16 + 4 * j + c]
                w[48 + 4 * r + c] = s
        for i in range(16):
            w[16 + i] = w[48 + i]
    for r in range(4):  # exp(M) = D exp(D^-1 M D) D^-1
        for c in range(4):
            w[16 + 4 * r + c] = w[16 + 4 * r + c] * w[64 + r] / w[64 + c]
    return ((w[16], w[17], w[18], w[20], w[21], w[22], w[24], w[25], w[26]),
            (w[19], w[23], w[27]))


def _no_ports(xs0, psr0, pr, args):
    """Stands for ``native_rest_ports`` where a formulation has none."""
    return 0.0, 0.0, True


def _no_packed(c, gp, gq, xss, ql, ql_clk, psr_nom, pr, args):
    """Stands for ``native_packed`` where a formulation has none."""
    return (0.0,), 0


def _no_rest_packed(xs0, psr0, pr, vals, clk):
    """Stands for ``native_rest_packed`` where a formulation has none."""
    return 0.0, 0.0, True


def _inside(x, b):
    """``x`` within bounds ``b`` = (lo, hi, lo open, hi open) (``params.Bounds.contains``)."""
    lo_ok = x > b[0] if b[2] > 0.0 else x >= b[0]
    hi_ok = x < b[1] if b[3] > 0.0 else x <= b[1]
    return lo_ok and hi_ok


def _no_rest(code, xs0, psr0, gp, gq, xss, clk, pvap):
    """Stands for ``native_rest_p12`` where a formulation keeps the export's state at rest."""
    return 0.0


_REGISTERED: set = set()


def _register() -> None:
    """Let numba compile the derivation's plain-Python functions where the derivation calls
    them (each once, at the first export that needs it; a formulation registered later is
    taken at its first export)."""
    import importlib

    from numba.extending import register_jitable

    from .. import fluids
    from ..bench import coil, ehsv, run
    from ..formulations import FORMULATIONS, line
    from ..params import coil_electrics, line_beta_eff
    from ..valves.gains import analytic_gp_gq
    from ..valves.hf import _null_secant, null_pressure_gain_of

    fns = [analytic_gp_gq, null_pressure_gain_of, _null_secant, run.jack_packed, run.guard_bounds,
           run.rest_command, ehsv.ehsv_scalars, ehsv.ehsv_ab, ehsv.ehsv_rest_xs, coil.coil_packed,
           coil.coil_rest_current, coil_electrics, line.segment_constants, line.line_constants,
           line.line_max_dt, line_beta_eff, zoh_taylor, _no_rest, _no_ports, _no_packed,
           _no_rest_packed, _inside, fluids.viscosity_of, fluids.bulk_modulus_of,
           fluids.density_of, fluids.effective_bulk_modulus, fluids.air_fraction,
           fluids.properties_of]
    for f in FORMULATIONS.values():
        mod = importlib.import_module(f.module)
        for name in ("guard_law", "native_rest_p12", "native_rest_ports", "native_packed",
                     "valve_law_values",
                     "native_rest_packed") + tuple(getattr(mod, "NATIVE_HELPERS", ())):
            g = getattr(mod, name, None)
            if g is not None and not hasattr(g, "py_func"):  # a dispatcher compiles already
                fns.append(g)
    for f in fns:
        if f not in _REGISTERED:
            register_jitable(f)
            _REGISTERED.add(f)


def derive_function(kind: int, component: str = "bench"):
    """The Python function of the derivation for kernel code ``kind`` (to compile as a cfunc;
    see the module docstring); ``component`` "valve": the valve component's
    (:data:`VALVE_DERIVE_ARGS`), made of the same parts (the fluid, the valve's packed values,
    the EHSV's) and the formulation's ``valve_law_values``."""
    _register()
    from ..bench import layout as LY
    from ..bench.coil import coil_packed, coil_rest_current
    from ..bench.ehsv import ehsv_ab, ehsv_rest_xs, ehsv_scalars
    from ..bench.run import guard_bounds, jack_packed, rest_command
    from ..formulations.dispatch import kernel_entry
    from ..formulations.line import line_constants, line_max_dt
    from ..params import coil_electrics, line_beta_eff

    mod = kernel_entry(kind)[5]
    if not hasattr(mod, "guard_law") and component == "bench":
        # nothing tunable (see tunable): the export's values
        n_all = LY.N_PRM + LY.N_STATE
        n_p = LY.N_PRM

        def copy(u, u0, k, base, prm, st, w):
            for i in range(n_all):
                if i < n_p:
                    prm[i] = base[i]
                else:
                    st[i - n_p] = base[i]
            return 0

        return copy
    guard_law = getattr(mod, "guard_law", None)
    rest_p12 = getattr(mod, "native_rest_p12", None)
    I, S, U, K = LY.I, LY.S, _U, _K
    n_prm, n_state = LY.N_PRM, LY.N_STATE
    ehsv_u = tuple(U[f"ehsv.{n}"] for n in ("imax", "w_tm", "zeta_tm", "w_sp", "xs_max",
                                             "xs_stop", "tm_gain", "xs_bias", "hysteresis",
                                             "threshold", "order", "w_2nd", "zeta_2nd"))
    (u_imax, u_wtm, u_ztm, u_wsp, u_xsmax, u_xsstop, u_tmg, u_bias, u_hys, u_thr, u_order,
     u_w2, u_z2) = ehsv_u
    i_dt = U["numerics.dt"]
    ehsv_abu = (u_order, u_wtm, u_ztm, u_wsp, u_xsmax, u_w2, u_z2)
    i_phi = tuple(getattr(I, f"phi{r}{c}") for r in range(3) for c in range(3))
    i_gam = (I.gam0, I.gam1, I.gam2)
    i_sc = (I.imax, I.xs_stop, I.u_bias, I.k_tm, I.hys_r, I.thr_r, I.xs_vstop)
    i_jack = (I.aj, I.m_dt, I.den, I.inv_den, I.lf_opp, I.lf_aid)
    i_coil = (I.coil, I.coil_ea, I.coil_g, I.coil_er, I.coil_kv, I.coil_kvi, I.coil_vmax,
              I.coil_iv)
    i_ln1 = tuple(getattr(I, f"ln_{n}_1") for n in ("k0", "cdt", "cedt", "ldt", "rl", "kt",
                                                     "qcr"))
    i_ln2 = tuple(getattr(I, f"ln_{n}_2") for n in ("k0", "cdt", "cedt", "ldt", "rl", "kt",
                                                     "qcr"))
    i_gains = (I.gp, I.gq, I.xss, I.clk, I.pvap)
    u_gains = tuple(U[f"gains.{n}"] for n in ("gp", "gq", "clk", "pvap", "psr_nom"))
    u_coil = tuple(U[f"coil.{n}"] for n in ("r20", "inductance", "alpha", "temperature",
                                             "bandwidth", "v_max"))
    u_line = tuple(U[f"line.{n}"] for n in ("l1", "l2", "bore", "wall", "e_wall", "re_cr"))
    rest_ports = getattr(mod, "native_rest_ports", None)
    # the formulation's own packed values (SQ's orifice and null band) and the port pressures
    # at rest from them
    packed = getattr(mod, "native_packed", _no_packed)
    rest_packed = getattr(mod, "native_rest_packed", None)
    i_own = tuple(getattr(I, n) for n in getattr(mod, "PACKED", ())) if packed is not _no_packed \
        else ()
    n_own = len(i_own)
    i_own = i_own or (0,)  # numba types no index into an empty tuple (the loop runs n_own times)
    # how the state at rest is re-derived: 1 the law's P12, 2 the port pressures' static solve,
    # 3 the port pressures from the formulation's packed values, 0 kept (a moved spool at rest
    # is refused)
    rest_mode = (1 if rest_p12 is not None else 2 if rest_ports is not None
                 else 3 if rest_packed is not None else 0)
    rest_packed = rest_packed if rest_packed is not None else _no_rest_packed
    own_kept, own_refused = PACKED_KEPT, PACKED_REFUSED
    iu_ql, iu_ql_clk, iu_gpsr = U["gains.ql"], U["gains.ql_clk"], U["gains.psr_nom"]
    # what the null opening the export keeps (code 2) follows from: the gains, the nominal
    # supply, the HF geometry and oil the stand reads; with laps, the return pressure and the
    # floor too (the lap ratio's static solve)
    u_kept = (U["gains.gp"], U["gains.gq"], iu_gpsr, iu_ql, iu_ql_clk, U["supply.psr_nom"],
              *(U[f"hf.{n}"] for n in ("w", "c_r", "cd", "lap_s1", "lap_1r", "lap_s2",
                                       "lap_2r", "clk")),
              U["fluid.rho"], U["fluid.mu"], U["fluid.re_cr"])
    u_kept_laps = (U["supply.pr"], U["fluid.p_cav"])
    rest_p12 = rest_p12 if rest_p12 is not None else _no_rest
    rest_ports = rest_ports if rest_ports is not None else _no_ports
    from ..formulations import kind_owner
    from ..formulations.dispatch import LINE_OFFSET
    from ..valves.hf import edge_constants

    states = kind_owner(kind - LINE_OFFSET if kind >= LINE_OFFSET else kind)[0].states
    z_p1 = S.z0 + states.index("p1") if "p1" in states else -1
    z_p2 = S.z0 + states.index("p2") if "p2" in states else -1
    i_lp1 = tuple(getattr(S, f"l1p{j}") for j in range(1, LY.LINE_SEGMENTS + 1))
    i_lp2 = tuple(getattr(S, f"l2p{j}") for j in range(1, LY.LINE_SEGMENTS + 1))
    unsolved = REST_UNSOLVED
    iu_fluid_rho, iu_fluid_mu, iu_fluid_re_cr = U["fluid.rho"], U["fluid.mu"], U["fluid.re_cr"]
    iu_hf = tuple(U[f"hf.{n}"] for n in ("w", "c_r", "cd", "lap_s1", "lap_1r", "lap_s2",
                                          "lap_2r", "clk"))
    zoh = zoh_taylor
    moved = REST_MOVED
    line_dt = LINE_DT

    iu_controller_ga = U["controller.ga"]
    iu_fluid_beta = U["fluid.beta"]
    iu_fluid_p_cav = U["fluid.p_cav"]
    iu_jack_a1 = U["jack.a1"]
    iu_jack_a2 = U["jack.a2"]
    iu_jack_cj = U["jack.cj"]
    iu_jack_eta_aid = U["jack.eta_aid"]
    iu_jack_eta_opp = U["jack.eta_opp"]
    iu_jack_fdj = U["jack.fdj"]
    iu_jack_fsj = U["jack.fsj"]
    iu_jack_mass = U["jack.mass"]
    iu_jack_v0 = U["jack.v0"]
    iu_jack_xj_max = U["jack.xj_max"]
    iu_supply_pr = U["supply.pr"]
    ik_code = K["code"]
    ik_coil_on = K["coil_on"]
    ik_com0 = K["com0"]
    ik_fr_ext = K["fr_ext"]
    ik_line_on = K["line_on"]
    ik_psr0 = K["psr0"]
    ik_psr_ext = K["psr_ext"]
    ik_psr_prof = K["psr_prof"]
    ik_gd = tuple(K[f"gd_{g}"] for g in ("gp", "gq", "clk", "pvap", "psr_nom"))
    iu_supply_psr_nom, iu_fluid_pvap = U["supply.psr_nom"], U["fluid.pvap"]
    from ..valves.gains import _gain_bounds, analytic_gp_gq

    b_gp, b_gq = _gain_bounds("gp"), _gain_bounds("gq")
    assert not (b_gp.lo_open or b_gp.hi_open or b_gq.lo_open or b_gq.hi_open)
    gp_lo, gp_hi, gq_lo, gq_hi = b_gp.lo, b_gp.hi, b_gq.lo, b_gq.hi
    gains_range = GAINS_RANGE
    ik_z_p12 = K["z_p12"]
    ik_oil_on = K["oil_on"]
    ik_oc = tuple(K[f"oil_c{j}"] for j in range(10))
    iu_oil_t, iu_oil_air, iu_oil_n = U["oil.temperature"], U["oil.air"], U["oil.n_air"]
    import dataclasses

    from ..bench.scenario import OIL_FRACTION
    from ..fluids import properties_of
    from ..params import DEFAULT_COMPONENTS

    fl_rows = {f.name: f.metadata["bounds"]
               for c in DEFAULT_COMPONENTS if c.section == "fluid"
               for f in dataclasses.fields(c)}
    fb = tuple((float(b.lo), float(b.hi), float(b.lo_open), float(b.hi_open))
               for b in (fl_rows["rho"], fl_rows["mu"], fl_rows["beta"]))
    oil_fraction = float(OIL_FRACTION)
    oil_range, oil_beta = OIL_RANGE, OIL_BETA

    # the derivation in parts, each shared by the bench's derive and the valve component's
    # (valve_derive): the named fluid's ρ, μ, β; the valve's packed values (the HF edge law,
    # the simplified gains, the formulation's own); the EHSV's
    def fluid_part(u, k):
        """(status, ρ, μ, β): the [fluid] table's, or the named fluid's at oil.temperature."""
        a1, a2 = u[iu_jack_a1], u[iu_jack_a2]
        beta = u[iu_fluid_beta]
        pr = u[iu_supply_pr]
        psr_nom = u[iu_supply_psr_nom]
        rho, mu = u[iu_fluid_rho], u[iu_fluid_mu]
        if k[ik_oil_on] > 0.0:  # ρ, μ, β of the named fluid (Scenario.fluid_at)
            oc = (k[ik_oc[0]], k[ik_oc[1]], k[ik_oc[2]], k[ik_oc[3]], k[ik_oc[4]], k[ik_oc[5]],
                  k[ik_oc[6]], k[ik_oc[7]], k[ik_oc[8]], k[ik_oc[9]])
            rho, mu, beta = properties_of(oc, u[iu_oil_t], pr + 0.5 * psr_nom, u[iu_oil_air],
                                          u[iu_oil_n])
            if not (_inside(rho, fb[0]) and _inside(mu, fb[1]) and _inside(beta, fb[2])):
                return oil_range, rho, mu, beta
            if (pr + max(k[ik_psr_prof], psr_nom) > oil_fraction * beta
                    or k[ik_fr_ext] / min(a1, a2) > oil_fraction * beta):
                return oil_beta, rho, mu, beta
        return 0, rho, mu, beta

    def valve_part(u, u0, k, prm, rho, mu):
        """(status, the formulation's own packed values): the valve's packed values into
        ``prm`` (the HF edge law, the cavitation floor, the gains, the return pressure)."""
        pr = u[iu_supply_pr]
        psr_nom = u[iu_supply_psr_nom]
        re_cr = u[iu_fluid_re_cr]
        p_cav = u[iu_fluid_p_cav]
        prm[I.p_cav] = p_cav
        # the HF edge law (every model packs it)
        hw, hcr, hcd = u[iu_hf[0]], u[iu_hf[1]], u[iu_hf[2]]
        laps = (u[iu_hf[3]], u[iu_hf[4]], u[iu_hf[5]], u[iu_hf[6]])
        hclk = u[iu_hf[7]]
        ec = edge_constants(hw, hcr, hcd, rho, mu, re_cr)
        prm[I.k_lam], prm[I.k_t], prm[I.k_l], prm[I.c2] = ec[0], ec[1], ec[2], ec[3]
        # the simplified gains: given, or analytic from the HF geometry (gains_derived)
        gp, gq, clk, pvap = u[u_gains[0]], u[u_gains[1]], u[u_gains[2]], u[u_gains[3]]
        g_psr = u[u_gains[4]]
        bad_gains = False
        if (k[ik_gd[0]] > 0.0 or k[ik_gd[1]] > 0.0 or k[ik_gd[2]] > 0.0 or k[ik_gd[3]] > 0.0
                or k[ik_gd[4]] > 0.0):
            agp, agq, _v, _kgp = analytic_gp_gq(hw, hcr, hcd, rho, mu, psr_nom)
            bad_gains = not (gp_lo <= agp <= gp_hi and gq_lo <= agq <= gq_hi)
            gp = agp if k[ik_gd[0]] > 0.0 else gp
            gq = agq if k[ik_gd[1]] > 0.0 else gq
            clk = hclk if k[ik_gd[2]] > 0.0 else clk
            pvap = u[iu_fluid_pvap] if k[ik_gd[3]] > 0.0 else pvap
            g_psr = psr_nom if k[ik_gd[4]] > 0.0 else g_psr
        xss = g_psr / gp  # gains.xss = gains.psr_nom / gains.gp
        prm[I.lap_s1], prm[I.lap_1r], prm[I.lap_s2], prm[I.lap_2r] = laps
        prm[I.hclk] = hclk
        prm[I.pr] = pr
        prm[i_gains[0]], prm[i_gains[1]], prm[i_gains[2]] = gp, gq, xss
        prm[i_gains[3]], prm[i_gains[4]] = clk, pvap
        # the formulation's own packed values
        hfa = (hw, hcr, hcd, rho, mu, re_cr, laps[0], laps[1], laps[2], laps[3], hclk, p_cav)
        own, own_code = packed(prm, gp, gq, xss, u[iu_ql], u[iu_ql_clk], psr_nom, pr, hfa)
        if bad_gains:
            return gains_range, own
        if own_code == 1:
            return own_refused, own
        if own_code == 3:
            return unsolved, own
        if own_code == 2:
            for j in u_kept:
                if u[j] != u0[j]:
                    return own_kept, own
            if laps[0] != 0.0 or laps[1] != 0.0 or laps[2] != 0.0 or laps[3] != 0.0:
                for j in u_kept_laps:
                    if u[j] != u0[j]:
                        return own_kept, own
        for j in range(n_own):
            prm[i_own[j]] = own[j]
        return 0, own

    def ehsv_part(u, u0, prm, w):
        """The EHSV's packed values into ``prm`` (its discrete update where it moves)."""
        imax, xs_max, xs_stop = u[u_imax], u[u_xsmax], u[u_xsstop]
        sc = ehsv_scalars(imax, xs_stop, xs_max, u[u_bias], u[u_tmg], u[u_hys], u[u_thr],
                          u[u_order])
        for j in range(7):
            prm[i_sc[j]] = sc[j]
        same = u[i_dt] == u0[i_dt]
        for j in ehsv_abu:  # what A and B read (ehsv_ab's arguments)
            same = same and u[j] == u0[j]
        if not same:  # the export's update is scipy's: kept where nothing it depends on moved
            a, b = ehsv_ab(u[u_order], u[u_wtm], u[u_ztm], u[u_wsp], xs_max, u[u_w2], u[u_z2])
            phi, gam = zoh(a, b, u[i_dt], w)
            for j in range(9):
                prm[i_phi[j]] = phi[j]
            for j in range(3):
                prm[i_gam[j]] = gam[j]
        return 0

    def hf_values(u, rho, mu):
        """The HF valve's ``hf_args`` of the derived ρ, μ."""
        return (u[iu_hf[0]], u[iu_hf[1]], u[iu_hf[2]], rho, mu, u[iu_fluid_re_cr],
                u[iu_hf[3]], u[iu_hf[4]], u[iu_hf[5]], u[iu_hf[6]], u[iu_hf[7]],
                u[iu_fluid_p_cav])

    from numba.extending import register_jitable

    for f in (fluid_part, valve_part, ehsv_part, hf_values):
        register_jitable(f)

    if component == "valve":
        law_values = mod.valve_law_values
        i_rest = (u_xsmax, u_tmg, u_imax, u_bias, u_xsstop)

        def valve_derive(u, u0, k, base, prm, out, w):
            for i in range(n_prm):
                prm[i] = base[i]
            status, rho, mu, _beta = fluid_part(u, k)
            if status != 0:
                return status
            status, own = valve_part(u, u0, k, prm, rho, mu)
            if status != 0:
                return status
            prm[I.dt] = u[i_dt]
            ehsv_part(u, u0, prm, w)
            g = law_values(int(k[ik_code]), (prm[i_gains[0]], prm[i_gains[1]], prm[i_gains[2]],
                                             prm[i_gains[3]], prm[i_gains[4]]),
                           hf_values(u, rho, mu), own)
            n_law = len(g)
            for j in range(n_law):
                out[j] = g[j]
            # the EHSV table's values its state at rest reads (ehsv_rest_xs)
            for j in range(5):
                out[n_law + j] = u[i_rest[j]]
            return 0

        return valve_derive

    def derive(u, u0, k, base, prm, st, w):
        for i in range(n_prm):
            prm[i] = base[i]
        for i in range(n_state):
            st[i] = base[n_prm + i]
        dt = u[i_dt]
        ga = u[iu_controller_ga]
        a1, a2, mass = u[iu_jack_a1], u[iu_jack_a2], u[iu_jack_mass]
        xj_max, v0, cj = u[iu_jack_xj_max], u[iu_jack_v0], u[iu_jack_cj]
        fsj, fdj = u[iu_jack_fsj], u[iu_jack_fdj]
        pr = u[iu_supply_pr]
        psr_nom = u[iu_supply_psr_nom]
        status, rho, mu, beta = fluid_part(u, k)
        if status != 0:
            return status
        prm[I.ga] = ga
        prm[I.beta] = beta
        status, own = valve_part(u, u0, k, prm, rho, mu)
        if status != 0:
            return status
        gp, gq, xss = prm[i_gains[0]], prm[i_gains[1]], prm[i_gains[2]]
        clk, pvap = prm[i_gains[3]], prm[i_gains[4]]
        prm[I.dt] = dt
        prm[I.a1], prm[I.a2] = a1, a2
        jk = jack_packed(a1, a2, mass, cj, u[iu_jack_eta_opp], u[iu_jack_eta_aid], dt)
        for j in range(6):
            prm[i_jack[j]] = jk[j]
        prm[I.xj_max], prm[I.v0], prm[I.fsj], prm[I.fdj] = xj_max, v0, fsj, fdj
        # the EHSV
        imax, xs_max, xs_stop = u[u_imax], u[u_xsmax], u[u_xsstop]
        ehsv_part(u, u0, prm, w)
        # the coil
        i0 = rest_command(ga, k[ik_com0], imax)
        if k[ik_coil_on] > 0.0:
            r, ka, k_ref = coil_electrics(u[u_coil[0]], u[u_coil[1]], u[u_coil[2]],
                                          u[u_coil[3]], u[u_coil[4]])
            cv = coil_packed(r, u[u_coil[1]], ka, k_ref, u[u_coil[5]], dt)
            for j in range(8):
                prm[i_coil[j]] = cv[j]
            i0 = coil_rest_current(r, ka, k_ref, u[u_coil[5]], i0)
        # the lines
        if k[ik_line_on] > 0.0:
            bore = u[u_line[2]]
            be = line_beta_eff(bore, u[u_line[3]], u[u_line[4]], beta)
            c1 = line_constants(u[u_line[0]], bore, be, rho, mu, u[u_line[5]],
                                dt)
            c2 = line_constants(u[u_line[1]], bore, be, rho, mu, u[u_line[5]],
                                dt)
            if dt > line_max_dt(min(u[u_line[0]], u[u_line[1]]), be, rho):
                return line_dt
            for j in range(7):
                prm[i_ln1[j]] = c1[j]
                prm[i_ln2[j]] = c2[j]
        # the guard's bounds
        p_abs, v_abs = guard_bounds(a1, a2, mass, xj_max, fsj, pr, k[ik_psr_ext],
                                    k[ik_fr_ext], psr_nom)
        code = int(k[ik_code])
        p_abs += guard_law(code, a1, a2, mass, beta, v0, xj_max, v_abs, xs_stop,
                           max(max(k[ik_psr_prof], psr_nom), 1.0), gp, gq, xss, clk, pvap)
        prm[I.p_abs], prm[I.v_abs] = p_abs, v_abs
        # the state at rest
        xs0 = ehsv_rest_xs(xs_max, u[u_tmg], imax, u[u_bias], xs_stop, i0)
        if rest_mode == 0:
            if xs0 != base[n_prm + S.xs]:
                return moved
        elif rest_mode == 2 or rest_mode == 3:
            # the port pressures at rest: solved from the HF geometry (2) or from the
            # formulation's own packed constants (3)
            if rest_mode == 2:
                p1, p2, ok = rest_ports(xs0, k[ik_psr0], pr, hf_values(u, rho, mu))
                if not ok:
                    return unsolved
            else:
                p1, p2, ok = rest_packed(xs0, k[ik_psr0], pr, own, clk)
            st[S.p1], st[S.p2], st[S.p12] = p1, p2, p1 - p2
            st[S.pj1], st[S.pj2] = p1, p2
            if z_p1 >= 0:
                st[z_p1] = p1
            if z_p2 >= 0:
                st[z_p2] = p2
            if k[ik_line_on] > 0.0:
                for j in range(len(i_lp1)):
                    st[i_lp1[j]] = p1
                    st[i_lp2[j]] = p2
        else:
            p12 = rest_p12(code, xs0, k[ik_psr0], gp, gq, xss, clk, pvap)
            st[S.p12] = p12
            if k[ik_z_p12] > 0.0:
                st[S.z0] = p12
        st[S.xs] = xs0
        st[S.i_hys] = i0
        st[S.i_thr] = i0
        st[S.current] = i0
        return 0

    return derive


def _signature():
    from numba import types

    f8p = types.CPointer(types.float64)
    return types.int32(f8p, f8p, f8p, f8p, f8p, f8p, f8p)


def derive_ir(kind: int, symbol: str, component: str = "bench") -> str:
    """LLVM IR (text) of the derivation of kernel code ``kind``, its one external function
    named ``symbol`` (C ABI, :data:`DERIVE_ARGS`; ``component`` "valve": the valve component's,
    :data:`VALVE_DERIVE_ARGS`). Compiled at every export (it is small)."""
    import re

    from numba import cfunc

    from . import codegen

    cf = cfunc(_signature(), error_model="numpy", nopython=True)(
        derive_function(kind, component))
    text = cf._library.get_llvm_str()
    inner = cf.native_name.removeprefix("cfunc.")
    args = VALVE_DERIVE_ARGS if component == "valve" else DERIVE_ARGS
    text = codegen._prune(text + codegen._wrapper_ir(symbol, inner, args), symbol)

    def linkage(m: re.Match) -> str:
        return m.group(0) if f"@{symbol}(" in m.group(0) else "define internal " + m.group(2)

    text = re.sub(r"^define (linkonce_odr |internal |private )?(.*)$", linkage, text,
                  flags=re.M)
    return codegen._inline(text)
