"""Formulations: how a family of valve models couples to the bench and to every feature.

A *formulation* is one strategy, in one module, with everything the rest of the library needs to
run its models: the compiled bench step (``linearize`` / ``finish``, see :mod:`.dispatch`), the
state it carries (:attr:`Formulation.states`), its initial state, its static law, its
linearisation, the rig's flow law, its FMU connectors, its estimator slots, and the features it
refuses with their reasons. A *model* is then one :class:`~servovalve.valves.registry.ValveModel`
entry naming its formulation (and, for pressure models, the code of its valve law).

Features never branch on a model's or a formulation's name: they ask the formulation through
:attr:`Formulation.hooks` (the module, imported on first use) or :meth:`Formulation.hook`, and a
feature the formulation does not support is refused by :meth:`Formulation.refusal`, which names
the model and the reason. ``tests/test_one_source.py`` walks the source and fails on a branch.

This module is light (no numba): the registry, the CLI and the docs read it at import time; the
kernels are imported only when a run is prepared.

========== ===== ========== ============ ==================================================
name       code  states     port signals what it is
========== ===== ========== ============ ==================================================
pressure   0     —          no           P12 = f(xS, QJ, PSR), incompressible (linear…C5)
flow       1     P12        no           QJ = f(xS, P12, PSR) + hydraulic capacity (C5q)
hf         2, 3  P1, P2     yes          four metering edges, port capacities (HF)
sq         4     P1, P2     yes          per-port square-root orifices, port capacities (SQ)
========== ===== ========== ============ ==================================================

The hook protocol
-----------------
Every formulation module provides the names below. ``model`` is the
:class:`~servovalve.valves.registry.ValveModel` being evaluated (one formulation serves
several models: the pressure formulation reads ``model.code``), ``valve`` a
:class:`~servovalve.valves.valve.Valve`, ``scenario`` a
:class:`~servovalve.bench.scenario.Scenario`, ``jack`` its :class:`~servovalve.params.Jack`;
arrays broadcast; everything SI. A new formulation may implement a hook by delegating to an
existing module (``steady_p12 = pressure.steady_p12``); :data:`HOOKS` lists the required
names, :data:`OPTIONAL_HOOKS` the optional ones, and :func:`register` checks them.

**Bench kernel** (compiled, called by :mod:`.dispatch` with the kernel code as a literal)

========================================================= =========================================
``KIND`` : int                                            kernel code of the default scheme
``STATES`` : tuple of str                                 names of the state slots z0.. (signals)
``MAXIT`` : int                                           iterations of the implicit solve (1:
                                                          closed form)
``SATURATES`` : bool                                      the piston force has bounds lo, hi
``linearize(c, xs, psr, xj, z, zi, v_est)``               piston force (a − b·v')/d [N], bounds
                                                          lo, hi [N] and the terms for ``finish``
``finish(c, aux, v, xs, psr, xj, z, zi)``                 new slots, P12, P1, P2 [Pa], QJ
                                                          [m³/s], residual [Pa]
``tolerance(c, psr)`` (optional)                          residual of a converged iteration [Pa]
``edge_flows(xs, p1, p2, ps, pr, a)`` (optional)          edge flows (S1, 1R, S2, 2R) [m³/s] of a
                                                          valve with four metering edges; ``a``
                                                          from ``edge_args``
``PACKED`` : tuple of str (optional)                      kernel parameters (layout names) that
                                                          only this formulation reads
``packed_values(valve)`` (optional)                       their values, dict by name (the other
                                                          formulations' ``PACKED`` slots hold 0)
``linearize_line(c, xs, psr, xj, z, zi, v_est, zl)``      as ``linearize`` with lines between the
(optional)                                                ports and the chambers (``zl`` the line
                                                          states, ``formulations.line``); kernel
                                                          code ``dispatch.LINE_OFFSET`` + the
                                                          scheme's
``finish_line(c, aux, v, xs, psr, xj, z, zi, zl)``        as ``finish``, then the new line states
(optional)                                                and the chambers' pressures PJ1, PJ2
========================================================= =========================================

**Static law, operating point, linearisation** (Python)

========================================================= =========================================
``initial_slots(valve, xs0, psr0)``                       slots at rest (xS = xs0 [m], QJ = 0)
``steady_p12(model, valve, xs, qj, psr)``                 (P12 [Pa], flag int8: 0 ok, 1 a port at
                                                          the cavitation floor, 2 not converged)
``zero_flow_force(model, valve, jack, psr)``              function xs [m] -> (piston force [N],
                                                          P1, P2 [Pa] or NaN, flag) at QJ = 0
``operating_p12(model, valve, jack, xs, psr, point)``     P12 [Pa] at the operating point
                                                          (``point`` = ``zero_flow_force``'s
                                                          value); raises ParameterError where the
                                                          law has no small-signal model
``partials(model, valve, xs, qj, psr)`` (optional)        (∂P12/∂xS [Pa/m], ∂P12/∂QJ [Pa·s/m³],
                                                          ∂P12/∂PSR [-]) of a law P12 = f(xS, QJ,
                                                          PSR); the pressure formulation's
                                                          linearisation reads the model's own, so
                                                          a law wrapping it supplies only this
``valve_coefficients(model, valve, op)``                  (Kq [m²/s], Kc [m³/(s·Pa)], Kpsr
                                                          [m³/(s·Pa)], method text, port partials
                                                          dict) at the operating point ``op``
``LINEAR_OUTPUTS`` : tuple of str                         outputs of the state-space plant beyond
                                                          xs, xj, dxj, p12, qj
``linear_rows(model, valve, scenario, op, vc, cv,``       fill the plant's matrices: the jack
``a, b, c, d)``                                           speed row's hydraulic terms, the rows of
                                                          ``STATES`` (states 5.. of ``a``), and
                                                          the outputs p12 (row 3), qj (row 4) and
                                                          ``LINEAR_OUTPUTS``; ``vc`` the
                                                          coefficients, ``cv`` the viscous
                                                          friction [N·s/m]
``linear_line_rows(model, valve, scenario, op, vc,``      with lines between the ports and the
``cv, a, b, c, d, states, outs)`` (optional)              chambers: the plant after
                                                          ``linear_rows`` grown by the line states
                                                          and the outputs pj1, pj2; returns (a, b,
                                                          c, d, states, outs)
``no_load_kq(model, scenario, valve, psr)``               no-load flow gain near null [m²/s] (valve
                                                          None: the scenario's; the
                                                          loop's velocity gain, stability checks)
``guard_pressure(model, scenario, valve, v_abs,``         pressure [Pa] the divergence guard adds
``xs_stop)``                                              for this law at speed ``v_abs`` [m/s]
========================================================= =========================================

**Rig, characteristics, gains** (Python)

========================================================= =========================================
``flow_at_p12(model, valve, xs, p12, psr)``               (QJ [m³/s], flag int8: 0 ok, 1
                                                          cavitated, 2 not converged, 3 saturated,
                                                          QJ NaN) with P12 imposed; 1-D arrays
``blocked_leakage(model, valve, xs, psr)`` (optional)     (supply-to-return flow [m³/s], P12 [Pa],
                                                          flag) with the ports blocked
``rig_caveat(model)``                                     what a rig test on this law measures
                                                          unlike a physical valve, or None
``gain_fit_law(model)`` (optional)                        P12 evaluator f(xs, qj, psr, gp, gq, xss,
                                                          clk, pvap) the gains are fitted with
========================================================= =========================================

**FMU, estimator** (Python)

========================================================= =========================================
``VALVE_FMU_INPUTS``, ``VALVE_FMU_OUTPUTS``               the valve FMU's own connectors besides
                                                          xs / current and psr: tuples of (name,
                                                          unit, description, min, max)
``valve_fmu_law(model, valve)``                           function (xs [m], inputs dict) -> dict
                                                          of ``VALVE_FMU_OUTPUTS`` values
                                                          (:func:`compiled_fmu_law` of the two
                                                          below)
``valve_law(xs, u, g)`` (optional, compiled)              (out0, out1): the valve law, ``u`` the
                                                          ``VALVE_FMU_INPUTS`` in order, outputs
                                                          ``VALVE_FMU_OUTPUTS`` (padded); the
                                                          native valve export needs it
``valve_law_args(model, valve)`` (optional)               its constants ``g`` (float array)
``valve_law_values(code, gains, hfa, own)`` (optional,    ``valve_law_args``' constants of plain
plain Python)                                             floats: ``gains`` (gp, gq, xss, clk,
                                                          pvap), ``hfa`` ``hf_args``', ``own``
                                                          the ``PACKED`` values
                                                          (``valve_law_args`` calls it; the
                                                          native valve export compiles it)
``guard_law(code, a1, a2, mass, beta, v0, xj_max,``       ``guard_pressure`` of plain floats
``v_abs, xs_stop, psr_top, gp, gq, xss, clk, pvap)``      (``guard_pressure`` calls it); the native
(optional, plain Python)                                  export compiles it to derive the guard
                                                          at instantiation (without it nothing is
                                                          tunable in the native export)
``NATIVE_TUNABLE`` : tuple of str (optional)              scenario parameters the native export
                                                          lets a user tune besides the bench's
``native_rest_p12(code, xs0, psr0, gp, gq, xss, clk,``    P12 at rest [Pa] of plain floats (the
``pvap)`` (optional; None)                                export compiles it); None: the export
                                                          keeps its state at rest and refuses a
                                                          moved spool at rest
``native_rest_ports(xs0, psr0, pr, args)`` (optional)     (P1, P2 [Pa], converged) at rest of plain
                                                          floats (``args``: ``hf_args``'s); the
                                                          export compiles it
``NATIVE_TUNABLE_GIVEN`` : dict (optional)                gain -> scenario parameters tunable
                                                          besides where the scenario sets that
                                                          gain itself (the derivation of it the
                                                          export does not compile is not needed)
``native_packed(c, gp, gq, xss, ql, ql_clk, psr_nom,``    (the formulation's ``PACKED`` values,
``pr, args)`` (optional, plain Python)                    code: 0 derived, 1 refused, 2 kept
                                                          from the export's packed ``c``, 3 a
                                                          solve did not converge; ``args``:
                                                          ``hf_args``'s); the export compiles it
``native_rest_packed(xs0, psr0, pr, vals, clk)``          (P1, P2 [Pa], converged) at rest from
(optional, plain Python)                                  ``native_packed``'s values
``NATIVE_HELPERS`` : tuple of str (optional)              the module's plain-float functions the
                                                          native hooks call (registered with
                                                          numba at export)
``PROGPY_SLOTS`` : tuple of (state, slot)                 estimator states held in the kernel's
                                                          slots z0..z3
``PROGPY_OUTPUTS`` : tuple of str                         pressures a state determines
========================================================= =========================================

**Refusals**: ``REFUSALS`` : dict feature -> reason (``{model}`` is replaced by the model's
name). A feature looks its name up with :meth:`Formulation.refusal` and raises the reason; an
optional hook a module lacks must have its feature listed there. Features: ``"leakage"`` (rig
internal leakage, needs ``blocked_leakage``), ``"fit"`` (gains fitted to the HF map, needs
``gain_fit_law``), ``"p12_sweep"`` (characteristic with P12 imposed), ``"line"`` (lines
between valve and jack, needs ``linearize_line``, ``finish_line`` and ``linear_line_rows``).
"""

from __future__ import annotations

import functools
import importlib
from dataclasses import dataclass
from types import ModuleType

__all__ = ["Formulation", "FORMULATIONS", "get_formulation", "register", "HOOKS",
           "OPTIONAL_HOOKS", "kind_owner", "compiled_fmu_law"]

#: Hooks every formulation module provides (see the module docstring).
HOOKS = ("KIND", "STATES", "MAXIT", "SATURATES", "linearize", "finish", "initial_slots",
         "steady_p12", "zero_flow_force", "operating_p12", "valve_coefficients", "LINEAR_OUTPUTS",
         "linear_rows", "no_load_kq", "guard_pressure", "flow_at_p12", "rig_caveat",
         "VALVE_FMU_INPUTS", "VALVE_FMU_OUTPUTS", "valve_fmu_law", "PROGPY_SLOTS",
         "PROGPY_OUTPUTS", "REFUSALS")

#: Optional hooks -> the feature a module without it must refuse (``None``: no feature needs it).
OPTIONAL_HOOKS = {"tolerance": None, "partials": None, "PACKED": None, "packed_values": None,
                  "valve_law": None, "valve_law_args": None, "valve_law_values": None,
                  "edge_flows": "leakage",
                  "edge_args": "leakage", "blocked_leakage": "leakage", "gain_fit_law": "fit",
                  "linearize_line": "line", "finish_line": "line", "linear_line_rows": "line"}


@dataclass(frozen=True)
class Formulation:
    """One formulation strategy (see the module docstring).

    Attributes
    ----------
    name : str
        Registry key, e.g. ``"flow"``.
    module : str
        Module holding the hooks (the compiled step ``linearize``, ``finish`` and the rest).
    kind : int
        Kernel code of the default scheme.
    states : tuple of str
        Names of the formulation's state slots (signals of the same name exist).
    has_ports : bool
        P1 and P2 are modelled (otherwise they are not available).
    needs_gains : bool
        Its models use the simplified gains (GP, GQ, xSS, CLk) derived from the HF valve.
    compressible : bool
        It carries hydraulic capacity (faults acting on the oil's stiffness apply).
    schemes : tuple
        (scheme name, kernel code, finish function name, iteration-cap name) per scheme; the
        first with code ``kind`` is the default.
    description : str
        One line.
    reads_laps : bool
        Its models read the HF geometry's laps through their own derivation from it (SQ's null
        band), so an under-lap reaches them with analytic gains (``faults`` FIT_ONLY modes).
    """

    name: str
    module: str
    kind: int
    states: tuple[str, ...]
    has_ports: bool
    needs_gains: bool
    compressible: bool
    schemes: tuple[tuple[str, int, str, str], ...]
    description: str
    reads_laps: bool = False

    @property
    def hooks(self) -> ModuleType:
        """The formulation's module, imported on first use (its hooks are its attributes)."""
        return importlib.import_module(self.module)

    def hook(self, name: str):
        """Hook ``name`` of the formulation's module (AttributeError naming the formulation)."""
        try:
            return getattr(self.hooks, name)
        except AttributeError:
            raise AttributeError(f"formulation {self.name} ({self.module}) has no hook "
                                 f"{name!r}") from None

    def refusal(self, feature: str, model=None) -> str | None:
        """Why ``feature`` does not apply to this formulation's ``model`` (None: it applies)."""
        why = getattr(self.hooks, "REFUSALS", {}).get(feature)
        if why is None:
            return None
        name = getattr(model, "name", model) if model is not None else f"of {self.name}"
        return why.format(model=name)

    def kernels(self, mod) -> list[tuple[int, object, int]]:
        """(kernel code, finish function, iteration cap) per scheme, from module ``mod``."""
        return [(code, getattr(mod, fin), getattr(mod, cap)) for _n, code, fin, cap in self.schemes]

    def kind_for(self, scheme: str) -> int:
        """Kernel code of ``scheme`` ("default" or a scheme name)."""
        for name, code, _f, _c in self.schemes:
            if scheme in (name, "default") and (scheme != "default" or code == self.kind):
                return code
        names = ", ".join(s[0] for s in self.schemes)
        raise ValueError(f"formulation {self.name} has no scheme {scheme!r} (choose {names})")

    def initial_slots(self, valve, xs0: float, psr0: float) -> dict[str, float]:
        """Formulation state at rest (xS = ``xs0`` [m], QJ = 0, PSR = ``psr0`` [Pa])."""
        try:
            return dict(_rest_cached(self.hooks, valve, float(xs0), float(psr0)))
        except TypeError:  # a valve that cannot be hashed: solved every time
            return self.hooks.initial_slots(valve, xs0, psr0)


@functools.lru_cache(maxsize=1024)
def _rest_cached(hooks, valve, xs0: float, psr0: float) -> tuple[tuple[str, float], ...]:
    # a static solve per run otherwise (SQ's nested bisection); runs that differ only in
    # parameters the valve does not hold (friction, the EHSV, the jack) share it
    return tuple(hooks.initial_slots(valve, xs0, psr0).items())


FORMULATIONS: dict[str, Formulation] = {}


def kind_owner(code: int) -> tuple[Formulation, tuple[str, int, str, str]] | None:
    """The formulation and scheme of kernel code ``code`` (None: no formulation has it)."""
    for f in FORMULATIONS.values():
        for s in f.schemes:
            if s[1] == code:
                return f, s
    return None


def _validate(f: Formulation) -> None:
    if not isinstance(f, Formulation):
        raise TypeError(f"register() takes a Formulation, got {type(f).__name__}")
    if f.name in FORMULATIONS:
        raise ValueError(f"a formulation named {f.name!r} is registered already")
    if not any(code == f.kind for _n, code, _f, _c in f.schemes):
        raise ValueError(f"formulation {f.name}: no scheme has its default kernel code {f.kind}")
    for _n, code, _fin, _cap in f.schemes:
        owner = kind_owner(code)
        if owner is not None:
            raise ValueError(f"formulation {f.name}: kernel code {code} belongs to formulation "
                             f"{owner[0].name} already")
    mod = importlib.import_module(f.module)
    missing = [h for h in HOOKS if not hasattr(mod, h)]
    missing += [fin for _n, _k, fin, cap in f.schemes if not hasattr(mod, fin)]
    missing += [cap for _n, _k, _fin, cap in f.schemes if not hasattr(mod, cap)]
    refused = getattr(mod, "REFUSALS", {})
    missing += [h for h, feat in OPTIONAL_HOOKS.items()
                if feat is not None and not hasattr(mod, h) and feat not in refused]
    if missing:
        raise ValueError(f"formulation {f.name}: module {f.module} lacks the hooks "
                         f"{', '.join(sorted(set(missing)))} (see servovalve.formulations)")
    if tuple(mod.STATES) != tuple(f.states) or mod.KIND != f.kind:
        raise ValueError(f"formulation {f.name}: module {f.module} has KIND = {mod.KIND}, "
                         f"STATES = {mod.STATES}, the entry kind = {f.kind}, states = {f.states}")
    if len(f.states) > 4:
        raise ValueError(f"formulation {f.name}: {len(f.states)} states, the kernel has 4 slots")


def register(formulation: Formulation) -> Formulation:
    """Add a formulation at run time (a module anywhere on the path; its models then go in with
    ``servovalve.valves.registry.register``).

    The module is imported and checked for every hook of the protocol; its kernel codes must be
    new. The bench kernels look the code up when they are compiled, so a registered formulation
    runs on the bench like the built-in ones.

    Raises
    ------
    ValueError
        Duplicate name or kernel code, or a hook missing.
    """
    import sys

    _validate(formulation)
    FORMULATIONS[formulation.name] = formulation
    kernel = sys.modules.get("servovalve.bench.kernel")
    if kernel is not None:
        # its entry points were made for the codes registered when it was imported: add ours
        for _n, code, _fin, _cap in formulation.schemes:
            for table, plays, make in (("RUN_CHUNK", 1, "_chunk_entry"),
                                       ("RUN_CHUNK_PLAIN", 0, "_chunk_entry"),
                                       ("RUN_LANES", 1, "_lanes_entry"),
                                       ("RUN_LANES_PLAIN", 0, "_lanes_entry")):
                getattr(kernel, table)[code] = getattr(kernel, make)(code, plays)
    return formulation


def get_formulation(name: str) -> Formulation:
    """Look a formulation up by name."""
    try:
        return FORMULATIONS[name]
    except KeyError:
        raise ValueError(f"unknown formulation {name!r}; choose one of "
                         f"{', '.join(FORMULATIONS)}") from None


# the built-in formulations; registered unchecked (their modules import numba, and this module
# stays light) — tests/test_one_source.py checks them with _validate's rules
for _f in (
    Formulation("pressure", "servovalve.formulations.pressure", 0, (), False, True, False,
                (("implicit", 0, "finish", "MAXIT"),),
                "P12 = f(xS, QJ, PSR), incompressible; jack speed by backward Euler"),
    Formulation("flow", "servovalve.formulations.flow", 1, ("p12",), False, True, True,
                (("implicit", 1, "finish", "MAXIT"),),
                "QJ = f(xS, P12, PSR) with capacity; speed and P12 by backward Euler"),
    Formulation("hf", "servovalve.formulations.hf", 2, ("p1", "p2"), True, False, True,
                (("linearly-implicit", 2, "finish", "MAXIT"),
                 ("newton", 3, "finish_newton", "MAXIT_NEWTON")),
                "four metering edges; ports and speed by linearly implicit Euler "
                "(or Newton-solved backward Euler)"),
    Formulation("sq", "servovalve.formulations.sq", 4, ("p1", "p2"), True, True, True,
                (("linearly-implicit", 4, "finish", "MAXIT"),),
                "per-port square-root orifices from the simplified gains; ports and speed "
                "by linearly implicit Euler", reads_laps=True),
):
    FORMULATIONS[_f.name] = _f
del _f


def compiled_fmu_law(model, valve):
    """The valve FMU's law of ``model`` from its formulation's compiled ``valve_law`` (the one
    the native export compiles too): a function (xs [m], inputs dict) -> dict of the
    formulation's ``VALVE_FMU_OUTPUTS``."""
    import numpy as np

    hooks = model.strategy.hooks
    law = hooks.valve_law
    g = np.ascontiguousarray(hooks.valve_law_args(model, valve), dtype=float)
    ins = [s if isinstance(s, str) else s[0] for s in hooks.VALVE_FMU_INPUTS]
    outs = [s[0] for s in hooks.VALVE_FMU_OUTPUTS]

    def f(xs, u):
        o = law(float(xs), np.array([float(u[n]) for n in ins]), g)
        return {n: float(o[k]) for k, n in enumerate(outs)}
    return f
