"""Run the EHA bench: validated scenario -> packed parameters -> compiled kernel -> Result."""

from __future__ import annotations

import functools
import math
import os
import time
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..params import EHSV, InputWarning, ParameterError
from ..valves.registry import Valve, ValveModel, get_model, model_names
from . import layout as LY
from .coil import coil_rest, coil_values
from .ehsv import ehsv_rest_state, ehsv_values
from .result import SIGNAL_INFO, Result
from .scenario import Scenario, default_scenario
from .stability import run_advisories

__all__ = ["simulate", "pack", "pack_values", "initial_state", "SimulationError",
           "profile_arrays", "run_valve", "guard_limits", "RunStatus", "unbounded_note",
           "tension_note",
           "initial_state_problem", "nonfinite_message", "math_mode"]

_CHUNK = 200_000  # steps per kernel call when progress is shown

#: A law whose P12 is unbounded (its zero-flow pressure at the spool stop exceeds the supply:
#: linear, A) is flagged when a run's |P12| exceeds this multiple of the supply plus the pressure
#: the largest load and the breakaway friction induce on the smaller area; no real valve gives
#: more than its supply plus what the load induces (docs/bench.md, "Unbounded laws").
UNBOUNDED_P12_FACTOR = 2.0
#: Absolute zero of the gauge pressures [Pa] (ambient 101325 Pa): a port pressure below it is oil
#: in tension, which no real hydraulic oil holds (it cavitates first, docs/theory.md §5.7).
ABSOLUTE_ZERO = -101325.0


class SimulationError(RuntimeError):
    """A run diverged or produced a non-finite state (named, with its time, model and state)."""


#: The jack's derived packed values, in :func:`jack_packed`'s order.
JACK_PACKED = ("aj", "m_dt", "den", "inv_den", "lf_opp", "lf_aid")


def run_valve(model: ValveModel, scenario: Scenario, gains: str | None = None) -> Valve:
    """The valve a model runs with: gains derived from the HF geometry only if it needs them."""
    scenario.check_constant_temperature(f"model {model.name}'s valve")
    if model.strategy.needs_gains:
        return scenario.valve(gains)
    return Valve(scenario.hf, scenario.fluid, scenario.supply)


def math_mode(scenario: Scenario) -> str:
    """How a run's step loop computes: "fast" (``numerics.fast_math``) or "exact"."""
    return "fast" if scenario.numerics.fast_math else "exact"


def run_ehsv(scenario: Scenario, valve: Valve) -> EHSV:
    """The EHSV a run uses: the valve's own (a valve from a data sheet) or the scenario's."""
    return valve.ehsv if valve.ehsv is not None else scenario.ehsv


def guard_limits(model: ValveModel, scenario: Scenario, valve: Valve) -> tuple[float, float]:
    """Divergence-guard bounds (p_abs [Pa], v_abs [m/s]) of a run: a pressure or a speed beyond
    them is no state a valid run can reach, so the run is stopped as diverged.

    * speed: ten times what the largest force (supply on the larger area, load, friction) could
      give the mass over the whole stroke, and at least 100 m/s;
    * pressure, every model: ten times the highest supply plus the pressure the largest load
      and the static friction induce on the smaller area;
    * plus the formulation's ``guard_pressure`` hook: for an incompressible model the largest
      pressure its law can give at the guard's speed, for a compressible one the water hammer
      of that speed, v_abs·sqrt(M·beta/V_min).
    """
    j = scenario.jack
    p_abs, v_abs = guard_bounds(j.a1, j.a2, j.mass, j.xj_max, j.fsj, scenario.supply.pr,
                                *profile_extremes(scenario), scenario.supply.psr_nom)
    # the formulation's own bound: its law's largest pressure, or its water hammer
    p_abs += model.strategy.hooks.guard_pressure(model, scenario, valve, v_abs,
                                                 run_ehsv(scenario, valve).xs_stop)
    return p_abs, v_abs


def profile_extremes(scenario: Scenario) -> tuple[float, float]:
    """(largest |PSR| [Pa], largest |FR| [N]) of the scenario's profiles (the guard's)."""
    return (max(abs(scenario.psr.min()), abs(scenario.psr.max())),
            max(abs(scenario.fr.min()), abs(scenario.fr.max())))


def guard_bounds(a1: float, a2: float, mass: float, xj_max: float, fsj: float, pr: float,
                 psr_ext: float, fr_ext: float, psr_nom: float) -> tuple[float, float]:
    """The guard's bounds (p_abs [Pa] before the formulation's own term, v_abs [m/s]) of
    :func:`guard_limits` from plain floats (``psr_ext``, ``fr_ext``: the profiles' largest
    |PSR| [Pa] and |FR| [N]). The native export compiles it."""
    ps_max = abs(pr) + max(psr_ext, psr_nom)
    f_load = fr_ext + fsj
    f_max = f_load + max(a1, a2) * ps_max
    v_abs = max(100.0, 10.0 * math.sqrt(2.0 * f_max * 2.0 * xj_max / mass))
    p_abs = 10.0 * max(ps_max, 1e6) + 10.0 * f_load / min(a1, a2)
    return p_abs, v_abs


def jack_packed(a1: float, a2: float, mass: float, cj: float, eta_opp: float, eta_aid: float,
                dt: float) -> tuple[float, ...]:
    """The jack's derived packed values (aj, m_dt, den, inv_den, lf_opp, lf_aid) from its
    table's values and the step ``dt`` [s]. Plain floats (the native export compiles it)."""
    return (0.5 * (a1 + a2), mass / dt, mass / dt + cj, 1.0 / (mass / dt + cj),
            1.0 / eta_opp - 1.0, 1.0 / eta_aid - 1.0)


def scheme_names(model: ValveModel) -> tuple[str, ...]:
    """The scheme names a user may give for ``model`` (the CLI's ``--scheme`` choices): "default"
    and, for a formulation with several schemes, each scheme's name."""
    schemes = model.strategy.schemes
    return ("default",) + (tuple(s[0] for s in schemes) if len(schemes) > 1 else ())


def scheme_kind(model: ValveModel, scheme: str) -> int:
    """Kernel code of ``scheme`` for ``model``; a ParameterError naming the choices otherwise."""
    if isinstance(scheme, str):
        try:
            return model.strategy.kind_for(scheme)
        except ValueError:
            pass
    own = set(scheme_names(model))
    others = [f"model {n} offers {', '.join(map(repr, extra))}" for n in model_names()
              if (extra := [x for x in scheme_names(get_model(n)) if x not in own])]
    rest = f" ({'; '.join(others)})" if others else ""
    raise ParameterError(
        f"scheme = {scheme!r} is not a scheme of model {model.name}; choose "
        f"{' or '.join(map(repr, scheme_names(model)))}{rest}")


def _step_check(m: ValveModel, sc: Scenario, valve: Valve | None, gains: str | None,
                scheme: str, sig: dict[str, np.ndarray]) -> tuple[float, str | None]:
    """The step's estimated XJ error [m] (NaN when not estimated) and its warning, from the
    run's record ``sig`` and its companion at 2·dt, or dt/2 (:mod:`.steperror`)."""
    from . import steperror as SE

    sc2 = SE.companion(sc)
    if sc2 is None:
        return math.nan, None
    k = sc2.numerics.dt / sc.numerics.dt
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r2 = simulate(m, sc2, valve=valve, gains=gains, scheme=scheme, step_check=False)
    except SimulationError as exc:
        return math.nan, SE.companion_failed_note(m.name, sc, str(exc), k)
    err, t_err = SE.step_error(sig["t"], sig["XJ"], r2.t, r2.XJ, k)
    vmax = float(np.max(np.abs(sig["DXJ"]))) if sig["DXJ"].size else 0.0
    return err, SE.step_error_note(m.name, sc, err, t_err, vmax, k)


def supply_and_load_pressure(scenario: Scenario) -> float:
    """The highest supply (return pressure included) plus the pressure the largest load and the
    breakaway friction induce on the smaller piston area [Pa]: what a real valve's P12 stays
    within."""
    j = scenario.jack
    ps = abs(scenario.supply.pr) + max(abs(scenario.psr.min()), abs(scenario.psr.max()),
                                       scenario.supply.psr_nom)
    f_load = max(abs(scenario.fr.min()), abs(scenario.fr.max())) + j.fsj
    return ps + f_load / min(j.a1, j.a2)


def unbounded_law(model: ValveModel, scenario: Scenario, valve: Valve) -> bool:
    """The model's P12 is its law's value (the formulation's ``SATURATES`` hook: no chamber) and
    that law's zero-flow pressure at the spool stop exceeds the highest supply: nothing but the
    law bounds its pressure (linear, A)."""
    if not model.strategy.hooks.SATURATES:
        return False
    psr = max(abs(scenario.psr.max()), scenario.supply.psr_nom)
    xs_stop = run_ehsv(scenario, valve).xs_stop
    p = model.steady_p12(np.array([-xs_stop, xs_stop]), 0.0, psr, valve)[0]
    return bool(np.nanmax(np.abs(p)) > psr * (1.0 + 1e-9))


def unbounded_warning(model: ValveModel, scenario: Scenario, valve: Valve,
                      sig: dict[str, np.ndarray]) -> str | None:
    """The warning for a run of an unbounded law whose recorded |P12| exceeds
    :data:`UNBOUNDED_P12_FACTOR` × :func:`supply_and_load_pressure` (naming the model, the time
    and the value), or None."""
    p = np.abs(sig["P12"])
    if p.size == 0:
        return None
    k = int(np.argmax(p))
    return unbounded_note(model, scenario, valve, float(p[k]), float(sig["t"][k]))


def unbounded_note(model: ValveModel, scenario: Scenario, valve: Valve, peak: float,
                   t_peak: float | None = None) -> str | None:
    """The warning for a run of an unbounded law whose largest |P12| ``peak`` [Pa] (at
    ``t_peak`` [s], if known) exceeds :data:`UNBOUNDED_P12_FACTOR` ×
    :func:`supply_and_load_pressure`, or None."""
    ref = supply_and_load_pressure(scenario)
    if not peak > UNBOUNDED_P12_FACTOR * ref:
        return None
    if not unbounded_law(model, scenario, valve):
        return None
    when = f"at t = {t_peak:.6g} s" if t_peak is not None else "(its largest over the run)"
    bounded = [n for n in model_names() if not unbounded_law(get_model(n), scenario, valve)]
    return (f"model {model.name}: |P12| reaches {peak:.3g} Pa {when}, "
            f"{peak / ref:.3g} x the supply plus the load's pressure ({ref:.3g} Pa; flagged "
            f"above {UNBOUNDED_P12_FACTOR:g} x): this model's law does not bound P12 (a stalled "
            f"jack with the spool open), so the result is beyond any real valve — use a model "
            f"that bounds it ({', '.join(bounded)})")


def tension_note(model: ValveModel, scenario: Scenario, p_min: float, which: str = "a port",
                 t_min: float | None = None) -> str | None:
    """The warning for a run with the cavitation floor switched off (``numerics.cavitation =
    false``) whose lowest port pressure ``p_min`` [Pa] (of port ``which``, at ``t_min`` [s] if
    known) is below :data:`ABSOLUTE_ZERO`, or None."""
    if not model.strategy.has_ports or scenario.numerics.cavitation or not p_min < ABSOLUTE_ZERO:
        return None
    when = f"at t = {t_min:.6g} s" if t_min is not None else "(its lowest over the run)"
    return (f"model {model.name}: {which} reaches {p_min:.3g} Pa {when}, below absolute zero "
            f"({ABSOLUTE_ZERO:g} Pa gauge) with numerics.cavitation = false: the oil is in "
            f"tension, which no real oil holds, so the result is beyond any real valve — set "
            f"numerics.cavitation = true (the floor fluid.p_cav = {scenario.fluid.p_cav:g} Pa)")


def tension_warning(model: ValveModel, scenario: Scenario,
                    sig: dict[str, np.ndarray]) -> str | None:
    """:func:`tension_note` on a recorded run (its lowest P1 or P2 and the time of it)."""
    if "P1" not in sig or "P2" not in sig or sig["t"].size == 0:
        return None
    name = "P1" if sig["P1"].min() <= sig["P2"].min() else "P2"
    k = int(np.argmin(sig[name]))
    return tension_note(model, scenario, float(sig[name][k]), name, float(sig["t"][k]))


def pack_values(model: ValveModel, scenario: Scenario, valve: Valve,
                scheme: str = "default") -> dict[str, float]:
    """Every packed parameter by name (layout :data:`~servovalve.bench.layout.PARAMS`)."""
    from .._jit import python_twin
    from ..formulations import FORMULATIONS
    from ..valves.hf import edge_constants

    if not model.strategy.has_ports and not scenario.jack.symmetric:
        raise ParameterError(
            f"model {model.name} assumes a symmetric jack (jack.a1 = jack.a2); got a1 = "
            f"{scenario.jack.a1:g} m^2, a2 = {scenario.jack.a2:g} m^2 — use a model with port "
            f"pressures ({', '.join(n for n in model_names() if get_model(n).strategy.has_ports)})"
        )
    from ..formulations import line as _line

    num, j, fl = scenario.numerics, scenario.jack, valve.fluid
    g = valve.gains
    kind = scheme_kind(model, scheme)
    if scenario.line.on:
        from ..formulations.dispatch import LINE_OFFSET

        cap = next(s[3] for s in model.strategy.schemes if s[1] == kind)
        _line.check(model, scenario, getattr(model.strategy.hooks, cap) == 1)
        kind += LINE_OFFSET
    geo = valve.geometry
    # interpreted (the same value): packing a run loads no compiled code
    k_lam, k_t, k_l, c2 = python_twin(edge_constants)(geo.w, geo.c_r, geo.cd, fl.rho, fl.mu,
                                                      fl.re_cr)
    p_abs, v_abs = guard_limits(model, scenario, valve)
    v = {
        "kind": kind, "code": model.code,
        "gp": g.gp, "gq": g.gq, "xss": g.xss, "clk": g.clk, "pvap": g.pvap,
        "k_lam": k_lam, "k_t": k_t, "k_l": k_l, "c2": c2,
        "lap_s1": geo.lap_s1, "lap_1r": geo.lap_1r, "lap_s2": geo.lap_s2, "lap_2r": geo.lap_2r,
        "hclk": geo.clk, "p_cav": fl.p_cav, "cavitation": float(num.cavitation),
        "cav_void": float(num.cavitation_void),
                "pr": valve.supply.pr, "beta": fl.beta,
        "ga": scenario.controller.ga,
        "a1": j.a1, "a2": j.a2,
        "xj_max": j.xj_max, "v0": j.v0, "fsj": j.fsj, "fdj": j.fdj,
        "varcap": float(num.variable_capacity),
        "p_abs": p_abs, "v_abs": v_abs,
        **step_values(scenario, valve),
    }
    # a formulation's own constants (hook ``packed_values``) are computed only for its models;
    # the other formulations' slots hold 0, which their kernels never read
    v.update(_other_slots(tuple(FORMULATIONS.values())))
    own = model.strategy.hooks
    if hasattr(own, "packed_values"):
        v.update(own.packed_values(valve))
    return v


def step_values(scenario: Scenario, valve: Valve) -> dict[str, float]:
    """The packed parameters that depend on the step ``numerics.dt`` (the EHSV's and the coil's
    discrete updates, the jack's m/dt terms, dt itself, the lines' constants): every use of the
    step in :func:`pack_values`, so that a run at another step packs as this one but for them
    (:func:`repack_step`)."""
    from ..formulations import line as _line

    dt, e, j = scenario.numerics.dt, run_ehsv(scenario, valve), scenario.jack
    return {**ehsv_values(e, dt), **coil_values(scenario.coil, dt),
            **dict(zip(JACK_PACKED, jack_packed(j.a1, j.a2, j.mass, j.cj, j.eta_opp, j.eta_aid,
                                                dt), strict=True)),
            "dt": dt, **_line.packed_values(scenario.line, valve.fluid, dt)}


_INDEX = {n: i for i, n in enumerate(LY.PARAM_NAMES)}


def repack_step(prm: np.ndarray, scenario: Scenario, valve: Valve) -> np.ndarray | None:
    """:func:`pack` of ``scenario`` from ``prm``, the packing (same model, valve and scheme) of
    a scenario that differs from it in ``numerics.dt`` and the recording only (the step check's
    companion): ``prm`` with :func:`step_values` replaced. None with lines, whose check of the
    step belongs to a full packing."""
    if scenario.line.on:
        return None
    out = prm.copy()
    for name, value in step_values(scenario, valve).items():
        out[_INDEX[name]] = float(value)
    return out


@functools.lru_cache(maxsize=64)
def _other_slots(formulations: tuple) -> dict[str, float]:
    """The packed slots (hook ``PACKED``) of the registered ``formulations``, at 0 (a slot a
    formulation no longer declares leaves the packing out of step with the layout, which
    :func:`pack` refuses)."""
    out: dict[str, float] = {}
    for f in formulations:
        out.update(dict.fromkeys(getattr(f.hooks, "PACKED", ()), 0.0))
    return out


_PARAM_SET = frozenset(LY.PARAM_NAMES)


def pack(model: ValveModel, scenario: Scenario, valve: Valve, scheme: str = "default"
         ) -> np.ndarray:
    """Pack everything the kernel needs into one float vector (layout ``layout.PARAMS``)."""
    v = pack_values(model, scenario, valve, scheme)
    if v.keys() != _PARAM_SET:  # a layout edit without its packing (or the reverse)
        missing = _PARAM_SET - set(v)
        extra = set(v) - _PARAM_SET
        raise AssertionError(f"packing out of step with layout: missing {sorted(missing)}, "
                             f"unknown {sorted(extra)}")
    return np.array([float(v[n]) for n in LY.PARAM_NAMES])


def profile_arrays(scenario: Scenario) -> tuple[np.ndarray, ...]:
    """(tc, vc, sc, tf, vf, sf, tp, vp, sp) for the kernel."""
    return (*scenario.com.arrays(), *scenario.fr.arrays(), *scenario.psr.arrays())


def initial_state(model: ValveModel, scenario: Scenario, valve: Valve) -> np.ndarray:
    """Equilibrium at rest at t = 0: spool at its static position, jack at XJ = 0, DXJ = 0."""
    from .kernel import empty_state

    e = run_ehsv(scenario, valve)
    st = empty_state()
    i0 = rest_command(scenario.controller.ga, scenario.com(0.0), e.imax)
    i0 = coil_rest(scenario.coil, i0)  # the command itself when the coil is off
    es = ehsv_rest_state(e, i0)
    xs0 = float(es[2])
    st[LY.S.xs] = xs0
    st[LY.S.i_hys], st[LY.S.i_thr] = es[3], es[4]
    st[LY.S.current] = i0
    psr0 = float(scenario.psr(0.0))
    strat = model.strategy
    slots = strat.initial_slots(valve, xs0, psr0)
    for k, name in enumerate(strat.states):
        st[LY.S.z0 + k] = slots[name]
    if strat.has_ports:
        st[LY.S.p1], st[LY.S.p2] = slots["p1"], slots["p2"]
        st[LY.S.p12] = slots["p1"] - slots["p2"]
        st[LY.S.pj1], st[LY.S.pj2] = slots["p1"], slots["p2"]
        if scenario.line.on:  # at rest: no flow, every node at its port's pressure
            for jn in (1, 2):
                for k in range(1, LY.LINE_SEGMENTS + 1):
                    st[getattr(LY.S, f"l{jn}p{k}")] = slots[f"p{jn}"]
    elif "p12" in slots:
        st[LY.S.p12] = slots["p12"]
    else:  # incompressible: the zero-flow pressure
        st[LY.S.p12] = float(model.steady_p12(xs0, 0.0, psr0, valve)[0])
    return st


def rest_command(ga: float, com0: float, imax: float) -> float:
    """The servo-amplifier's current command at rest [A]: GA·Com(0) saturated at ±imax (the
    jack at XJ = 0). Plain floats (the native export compiles it)."""
    return min(max(ga * com0, -imax), imax)


def first_row(st: np.ndarray, scenario: Scenario) -> np.ndarray:
    """The recorded row at t = 0 (layout ``layout.SIGNALS``): the inputs at t = 0 and, for every
    other signal, the initial state of its name."""
    inputs = {"t": 0.0, "com": scenario.com(0.0), "fr": scenario.fr(0.0),
              "psr": scenario.psr(0.0)}
    if set(inputs) != set(LY.INPUTS):  # a signal added to the layout that is no state
        raise AssertionError(f"first_row: inputs {sorted(inputs)} != layout {sorted(LY.INPUTS)}")
    return np.array([inputs[n] if n in inputs else st[getattr(LY.S, n)] for n in LY.SIGNALS],
                    dtype=float)


def signals_from_table(out: np.ndarray, model: ValveModel,
                       lines: bool = False) -> dict[str, np.ndarray]:
    """Named signals from a recorded table (P1, P2 only where the model has port pressures; the
    chambers' pressures PJ1, PJ2 only with ``lines``)."""
    col = {n: i for i, n in enumerate(LY.SIGNALS)}
    sig = {}
    for name, (kcol, *_rest) in SIGNAL_INFO.items():
        if name in ("P1", "P2") and not model.strategy.has_ports:
            continue
        if name in ("PJ1", "PJ2") and not lines:
            continue
        sig[name] = out[:, col[kcol]].copy()
    return sig


class RunStatus(dict):
    """Solver status of a run: ``status`` ("ok", "non-finite state", "diverged (absurd
    state)"), ``t_fail`` [s] (NaN if none), ``n_unconverged`` steps of an iterated scheme and
    their ``worst_residual`` [Pa], ``scheme``."""

    @property
    def ok(self) -> bool:
        return self["status"] == "ok" and self["n_unconverged"] == 0


def status_of(stats: np.ndarray, dt: float, scheme: str) -> RunStatus:
    """A :class:`RunStatus` from the kernel's statistics vector."""
    from .kernel import STATUS_NAMES

    code = int(stats[LY.T.status])
    return RunStatus(status=STATUS_NAMES[code],
                     t_fail=(stats[LY.T.n_fail] + 1) * dt if code else math.nan,
                     n_unconverged=int(stats[LY.T.n_unconverged]),
                     worst_residual=float(stats[LY.T.worst_residual]), scheme=scheme)


def failure_message(model: str, st: np.ndarray, stats: np.ndarray, dt: float) -> str:
    """One line naming the time, model and state of a failed run."""
    from .kernel import STATUS_NAMES

    code = int(stats[LY.T.status])
    n = int(stats[LY.T.n_fail])
    names = ("xs", "xj", "dxj", "p12", "p1", "p2")
    ports = get_model(model).strategy.has_ports
    state = ", ".join(f"{k} = {st[getattr(LY.S, k)]:.4g}" for k in names
                      if ports or k not in ("p1", "p2"))
    advice = ("use a smaller numerics.dt" if code == 3 else
              "check the parameters (and numerics.dt)")
    return (f"model {model}: {STATUS_NAMES[code]} at t = {(n + 1) * dt:.6g} s (step {n + 1}); "
            f"state {state} (SI); the run was stopped — {advice}")


def initial_state_problem(model: ValveModel, st: np.ndarray, prm: np.ndarray) -> str | None:
    """Why the initial state ``st`` is none a valid run can start from (the guard's test of every
    later step: finite, pressures below ``p_abs``), as one line naming the model and state; None
    when it is healthy."""
    names = ["xs", "xj", "dxj", "p12"] + (["p1", "p2"] if model.strategy.has_ports else [])
    vals = {k: float(st[getattr(LY.S, k)]) for k in names}
    p_abs = float(prm[LY.I.p_abs])
    if all(math.isfinite(v) for v in vals.values()):
        worst = max(abs(vals[k]) for k in names if k.startswith("p"))
        if worst < p_abs:
            return None
        what = f"diverged (absurd state): a pressure of {worst:.4g} Pa beyond the guard's " \
               f"{p_abs:.4g} Pa"
    else:
        what = "non-finite state"
    state = ", ".join(f"{k} = {v:.4g}" for k, v in vals.items())
    return (f"model {model.name}: {what} at t = 0 s (the initial state at rest); state {state} "
            f"(SI); the run was not started — check the parameters")


def nonfinite_message(model: str, sig: dict[str, np.ndarray]) -> str | None:
    """One line naming the first recorded sample with a non-finite signal (its time, model and
    recorded state), or None when every recorded value is finite."""
    bad = np.zeros(sig["t"].size, dtype=bool)
    for v in sig.values():
        bad |= ~np.isfinite(v)
    if not bad.any():
        return None
    k = int(np.argmax(bad))
    names = [n for n in ("XS", "XJ", "DXJ", "P12", "P1", "P2", "QJ") if n in sig]
    state = ", ".join(f"{n} = {sig[n][k]:.4g}" for n in names)
    which = ", ".join(n for n, v in sig.items() if not math.isfinite(v[k]))
    return (f"model {model}: non-finite state at t = {sig['t'][k]:.6g} s (recorded sample {k}; "
            f"{which}); state {state} (SI); no result is returned — check the parameters (and "
            f"numerics.dt)")


def single_run_entry(kind: int, prm: np.ndarray, fast: bool = False):
    """The single-run loop for kernel code ``kind`` and packed parameters ``prm``: numba's entry
    point (:func:`~servovalve.bench.kernel.chunk_entry`; ``fast``: its fast-math variant, which
    always runs on numba); in a process that runs through the
    kernels' shared libraries (:func:`servovalve.native.warm.use`: the ``simulate`` command),
    the library of that entry point when one is built for the current sources (the same code
    and bits without numba's start-up), else numba's, the library then being built after the
    process ends."""
    from ..native import warm
    from .kernel import RUN_CHUNK, RUN_CHUNK_PLAIN, _plain, chunk_entry

    entry = chunk_entry(kind, prm, fast)
    if not warm.in_use():
        return entry
    plays = 0 if _plain(prm) else 1
    # only the entry points the library is compiled from (any other variant runs as it is)
    if entry is not (RUN_CHUNK_PLAIN if plays == 0 else RUN_CHUNK).get(kind):
        return entry
    native = warm.load_entry(kind, plays)
    if native is not None:
        return native
    warm.build_in_background(kind, plays)
    return entry


def simulate(model: str | ValveModel = "C5q", scenario: Scenario | None = None, *,
             dt: float | None = None, record_dt: float | None = None,
             gains: str | None = None, valve: Valve | None = None, scheme: str = "default",
             progress: bool | Sequence = False, step_check: bool = True) -> Result:
    """Run the EHA position-control bench with one valve model.

    Parameters
    ----------
    model : str or ValveModel
        Registry name (case-insensitive): linear, A, C1, C2, C3, C5, C5q, SQ, HF.
    scenario : Scenario or path, optional
        A scenario or a scenario TOML file. Default: the paper's scenario
        (:func:`default_scenario`).
    dt : float, optional
        Solver step [s] (overrides ``numerics.dt``).
    record_dt : float, optional
        Recording interval [s] (overrides ``numerics.record_dt``).
    gains : {"analytic", "fit"}, optional
        How the simplified models' gains are derived from the HF valve (default: the scenario's).
    valve : Valve, optional
        Use this valve (gains included) instead of deriving it from the scenario.
    scheme : str
        Integration scheme, as the CLI's ``--scheme``: "default"; for HF also
        "linearly-implicit" (its default) or "newton" (backward Euler solved to tolerance,
        unconverged steps counted).
    progress : bool
        Show a progress bar (the run is split into chunks).
    step_check : bool
        Estimate the step's XJ error by step doubling (:mod:`~servovalve.bench.steperror`: the
        same run at 2·dt, half the run's steps) into ``status["step_error"]`` [m], with a
        warning when the step is too coarse for the run's own dynamics; False skips it (the run
        itself is the same either way).

    Returns
    -------
    Result
        Named signals; ``wall_time`` is the compiled loop's time only; ``status`` the solver
        status (a run with unconverged steps says so: ``result.status.ok`` is False);
        ``status["warning"]`` is set when an unbounded law's |P12| exceeds
        :data:`UNBOUNDED_P12_FACTOR` × the supply plus the load's pressure, or a port pressure
        falls below absolute zero with the cavitation floor off (:func:`tension_note`), or the
        step's estimated XJ error ``status["step_error"]`` [m] (NaN when not estimated) is above
        what a resolved run makes (:func:`~servovalve.bench.steperror.step_error_note`).

    Raises
    ------
    ParameterError
        If an argument has the wrong type or value (names the argument, what it got and what it
        takes), or the scenario is refused.
    SimulationError
        If the run diverges or a state (the initial one included) or a recorded value becomes
        non-finite (names the time, model and state).

    Warns
    -----
    InputWarning
        For allowed but suspicious settings, for an unbounded law's run beyond
        :data:`UNBOUNDED_P12_FACTOR` × the supply plus the load's pressure, and for port
        pressures below absolute zero with ``numerics.cavitation = false``.

    Examples
    --------
    >>> from servovalve.bench import simulate, default_scenario
    >>> res = simulate("C5q")                          # the paper's scenario, 1 s
    >>> res.XJ[-1], res.P12.max()                      # jack position [m], load pressure [Pa]
    >>> sc = default_scenario().updated(jack={"mass": 20.0})
    >>> simulate("HF", sc, dt=5e-6).to_csv("hf_20kg.csv")
    """
    from .kernel import N_STATS

    if not isinstance(model, (str, ValveModel)):
        raise ParameterError(f"model = {model!r} ({type(model).__name__}) must be a model name "
                             f"({', '.join(model_names())}) or a ValveModel")
    m = get_model(model)
    if valve is not None and not isinstance(valve, Valve):
        raise ParameterError(
            f"valve = {valve!r} ({type(valve).__name__}) must be a servovalve Valve (e.g. "
            f"Scenario.valve() or Valve.from_hf(...)) or None; to choose the model, pass its "
            f"name as model=")
    if gains is not None and gains not in ("analytic", "fit"):
        raise ParameterError(f"gains = {gains!r}: choose 'analytic' or 'fit' (or None: the "
                             f"scenario's)")
    scheme_kind(m, scheme)
    if isinstance(scenario, (str, os.PathLike)):
        from .scenario import load_scenario

        sc = load_scenario(scenario)
    elif scenario is None or isinstance(scenario, Scenario):
        sc = scenario or default_scenario()
    else:
        raise ParameterError(f"scenario must be a Scenario or a scenario file path, got "
                             f"{type(scenario).__name__}")
    over: dict[str, Any] = {}
    if dt is not None:
        over["dt"] = dt
    if record_dt is not None:
        over["record_dt"] = record_dt
    if over:
        sc = sc.updated(numerics=over)
    sc.check()  # warnings for allowed but suspicious settings (long runs, record_dt < dt, ...)
    # a temperature profile: the oil's properties are held over each oil.dt_update and packed
    # again between (quasi-static; the chamber states carry over)
    profile_t = sc.temperature
    if profile_t is not None and valve is not None:
        raise ParameterError("valve = ... fixes the oil (its fluid table) and profiles.temperature "
                             "varies it: give one of them")
    full = sc
    if profile_t is not None:
        sc = sc.at_temperature(float(profile_t(0.0)))
    vlv = valve or run_valve(m, sc, gains)
    for msg in run_advisories(m, sc, vlv):
        warnings.warn(msg, InputWarning, stacklevel=2)
    prm = pack(m, sc, vlv, scheme)
    run_chunk = single_run_entry(int(prm[LY.I.kind]), prm, sc.numerics.fast_math)
    st = initial_state(m, sc, vlv)
    msg = initial_state_problem(m, st, prm)
    if msg is not None:
        raise SimulationError(msg)
    profs = profile_arrays(sc)
    n, every = sc.n_steps, sc.rec_every
    out = np.empty((n // every + 1, LY.N_SIG))
    out.fill(np.nan)  # rows never written stay NaN; and the pages are touched before the timed loop
    out[0] = first_row(st, sc)
    row = 1
    stats = np.zeros(N_STATS)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, unit="step", unit_scale=True, desc=m.name, leave=False)
    chunk = _CHUNK if bar is not None else n
    if profile_t is not None:
        chunk = min(chunk, max(1, int(round(full.oil.dt_update / sc.numerics.dt))))
    # compile (or load from the cache) outside the timed loop: zero steps
    run_chunk(prm, *profs, st, 0, 0, every, out, row, stats)
    t0 = time.perf_counter()
    for n0 in range(0, n, chunk):
        n1 = min(n, n0 + chunk)
        if profile_t is not None:  # the oil at the middle of this interval
            sc_k = full.at_temperature(float(profile_t(0.5 * (n0 + n1) * sc.numerics.dt)))
            prm = pack(m, sc_k, run_valve(m, sc_k, gains), scheme)
        row = run_chunk(prm, *profs, st, n0, n1, every, out, row, stats)
        if bar is not None:
            bar.update(n1 - n0)
        if stats[LY.T.status] != 0:
            break
    wall = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    if stats[LY.T.status] != 0:
        raise SimulationError(failure_message(m.name, st, stats, sc.numerics.dt))
    meta = {"gains": vlv.gains.as_dict(), "xss": vlv.gains.xss,
            "gains_mode": (gains or sc.gains_mode) if m.strategy.needs_gains else "n/a",
            "record_dt": every * sc.numerics.dt, "math": math_mode(sc)}
    sig = signals_from_table(out[:row], m, sc.line.on)
    # the guard checks each new state; the initial one (and any recorded value) is checked here
    # so that no non-finite value is ever returned with status ok
    msg = nonfinite_message(m.name, sig)
    if msg is not None:
        raise SimulationError(msg)
    res = Result(m.name, sc.name, sig, sc.numerics.dt, n, wall, meta)
    res.status = status_of(stats, sc.numerics.dt, scheme)
    notes = [n for n in (unbounded_warning(m, sc, vlv, sig), tension_warning(m, sc, sig))
             if n is not None]
    if step_check:
        err, note = _step_check(m, full, valve, gains, scheme, sig)
        res.status["step_error"] = err
        if note is not None:
            notes.append(note)
    if notes:
        res.status["warning"] = "; ".join(notes)
        for note in notes:
            warnings.warn(note, InputWarning, stacklevel=2)
    return res
