"""Fault modes of a degrading EHA, as physically meaningful parameter changes.

Each :class:`FaultMode` is data: a name, the unit of its severity value, the healthy value (no
change), the value taken as fully degraded (normalised severity 1), the allowed range, what it
does physically, which parameters it changes and how it reaches the simplified valve models. A
fault is applied to a :class:`~servovalve.bench.Scenario` through :meth:`Scenario.updated`, so the
faulty set-up goes through exactly the same validation as any other scenario: a value outside a
parameter's range fails with the usual :class:`~servovalve.params.ParameterError`.

Every fault value is a *deviation from the scenario it is applied to* (healthy value = no
change), so faults compose with studies that also vary ordinary parameters.

How faults reach the simplified models (linear, A, C1-C5, C5q), whose valve is described by the
gains GP, GQ, CLk only:

* **direct** — the parameter is a bench parameter every model uses (friction, torque-motor gain,
  null bias, supply pressure), or it exists in the gains as well (CLk: the HF leak and the
  simplified CLk are the same physical leak, ``gains.clk`` follows ``hf.clk``);
* **gains** — the fault changes the HF geometry and the simplified gains are derived from it
  again: analytically (GP ∝ 1/c_r², docs/theory.md §6.1) or, with ``gains = "fit"``, by the
  least-squares fit to the worn HF static map;
* **fit only** — land wear (under-lap) has no term in the analytic gains GP, GQ, CLk; it reaches
  a simplified model through the fit to the worn HF map (``gains = "fit"``), or through a
  formulation that derives more than the gains from the HF geometry's laps
  (:attr:`~servovalve.formulations.Formulation.reads_laps`: SQ, whose null band takes the worn
  valve's null leakage, null pressure gain and the under-lap of its opening edges,
  docs/theory.md §5.9); any other model rejects it with analytic gains (it would otherwise be
  silently ignored);
* **compressible only** — the bulk modulus exists only in C5q and HF; the incompressible
  pressure-formulation models reject it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from .bench.scenario import Scenario
from .params import ParameterError
from .valves.registry import MODELS, ValveModel, get_model

__all__ = ["FaultMode", "FAULTS", "get_fault", "fault_names", "apply_faults", "fault_rows"]

DIRECT, GAINS, FIT_ONLY, COMPRESSIBLE = "direct", "gains", "fit only", "compressible only"


@dataclass(frozen=True)
class FaultMode:
    """One fault mode.

    Attributes
    ----------
    name : str
        Identifier used in study files (``fault.<name>``).
    label : str
        Short human-readable name (figure legends).
    unit : str
        Unit of the fault value.
    healthy : float
        Value with no fault (the scenario unchanged).
    severe : float
        Value taken as normalised severity 1 (a clearly degraded but still operable unit).
    bounds : (float, float)
        Allowed fault values (inclusive).
    description : str
        Physical meaning and expected effect on the measurable signals.
    changes : tuple of str
        Parameters it changes (scenario paths).
    mapping : str
        How it reaches simplified models: ``direct``, ``gains``, ``fit only`` or
        ``compressible only`` (module docstring).
    """

    name: str
    label: str
    unit: str
    healthy: float
    severe: float
    bounds: tuple[float, float]
    description: str
    changes: tuple[str, ...]
    mapping: str
    _apply: Callable[[Scenario, float], dict[str, Any]]

    def value_at(self, severity: float) -> float:
        """Fault value at normalised severity ``severity`` (0 healthy, 1 severe)."""
        return self.healthy + float(severity) * (self.severe - self.healthy)

    def severity_of(self, value: float) -> float:
        """Normalised severity of a fault value."""
        return (float(value) - self.healthy) / (self.severe - self.healthy)

    def check(self, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float) or \
                not math.isfinite(value):
            raise ParameterError(f"fault.{self.name} = {value!r} must be a finite number in "
                                 f"{self.unit}")
        lo, hi = self.bounds
        if not lo <= value <= hi:
            raise ParameterError(f"fault.{self.name} = {value:g} {self.unit} is out of range "
                                 f"[{lo:g}, {hi:g}] {self.unit} (healthy {self.healthy:g})")
        return float(value)

    def supports(self, model: str | ValveModel, gains_mode: str) -> str | None:
        """``None`` if the fault applies to ``model``; else the reason it does not."""
        m = get_model(model)
        f = m.strategy
        if self.mapping == COMPRESSIBLE and not f.compressible:
            return (f"fault.{self.name} changes the bulk modulus, which model {m.name} does not "
                    f"have (an incompressible {f.name}-formulation model); use one of "
                    f"{_compressible_models()}")
        if not f.needs_gains:  # its valve is the HF geometry itself: every fault reaches it
            return None
        if self.mapping == FIT_ONLY and gains_mode != "fit" and not f.reads_laps:
            return (f"fault.{self.name} (under-lap of the metering edges) has no analytic-gain "
                    f"meaning for model {m.name}: set gains = \"fit\" so the simplified gains are "
                    f"fitted to the worn HF static map, or use a model that reads the laps "
                    f"({_geometry_models()}, {_lap_models()})")
        return None

    def overrides(self, scenario: Scenario, value: float) -> dict[str, Any]:
        """Scenario overrides (``Scenario.updated`` nesting) for fault value ``value``."""
        return self._apply(scenario, self.check(value))


def _leakage(sc: Scenario, v: float) -> dict[str, Any]:
    return {"hf": {"clk": sc.hf.clk + v}}


def _clearance(sc: Scenario, v: float) -> dict[str, Any]:
    return {"hf": {"c_r": sc.hf.c_r + v}}


def _land_wear(sc: Scenario, v: float) -> dict[str, Any]:
    g = sc.hf
    return {"hf": {"lap_s1": g.lap_s1 - v, "lap_1r": g.lap_1r - v, "lap_s2": g.lap_s2 - v,
                   "lap_2r": g.lap_2r - v}}


def _friction(sc: Scenario, v: float) -> dict[str, Any]:
    return {"jack": {"fsj": sc.jack.fsj * v, "fdj": sc.jack.fdj * v}}


def _demag(sc: Scenario, v: float) -> dict[str, Any]:
    return {"ehsv": {"tm_gain": sc.ehsv.tm_gain * (1.0 - v)}}


def _air(sc: Scenario, v: float) -> dict[str, Any]:
    if not sc.oil.active:
        return {"fluid": {"beta": sc.fluid.beta * (1.0 - v)}}
    # a named fluid derives fluid.beta (with its undissolved air, oil.air): the drop is more
    # entrained air, the fraction x0 that gives the scenario's effective modulus times (1 - v)
    # where the bench evaluates it (Scenario.fluid_at: the chambers' null pressure)
    if v == 0.0:
        return {"oil": {"air": sc.oil.air}}
    from .fluids import P_ATM, liquid_bulk_modulus

    o = sc.oil
    p = sc.supply.pr + 0.5 * sc.supply.psr_nom
    pa, n = p + P_ATM, o.n_air
    beta_l = liquid_bulk_modulus(int(o.fluid), o.temperature, p)
    target = sc.fluid.beta * (1.0 - v)
    # 1/β_e = (1 - x)/β_l + x/(n p_abs) for the air's fraction x at p_abs, and
    # x = x0 r / (x0 r + 1 - x0) with r = (p0/p_abs)^(1/n): solved for x0
    x = (1.0 / target - 1.0 / beta_l) / (1.0 / (n * pa) - 1.0 / beta_l)
    r = (P_ATM / pa) ** (1.0 / n)
    return {"oil": {"air": x / (r * (1.0 - x) + x)}}


def _supply(sc: Scenario, v: float) -> dict[str, Any]:
    p = sc.psr
    return {"profiles": {"psr": {"t": p.t.tolist(), "v": (p.v * (1.0 - v)).tolist()}}}


def _bias(sc: Scenario, v: float) -> dict[str, Any]:
    return {"ehsv": {"xs_bias": sc.ehsv.xs_bias + v}}


def _hysteresis(sc: Scenario, v: float) -> dict[str, Any]:
    return {"ehsv": {"hysteresis": sc.ehsv.hysteresis + v}}


def _threshold(sc: Scenario, v: float) -> dict[str, Any]:
    return {"ehsv": {"threshold": sc.ehsv.threshold + v}}


_FAULTS = (
    FaultMode(
        "leakage", "internal leakage", "m^3/(s Pa)", 0.0, 2e-12, (0.0, 1e-10),
        "growth of the port-to-port leakage coefficient CLk (worn spool lands, seal damage): "
        "leakage flow CLk·P12 bypasses the jack (2e-12 at 20 MPa = 2.4 L/min, 14 % of rated "
        "flow); stiffness and load holding fall, the loop needs more current under load",
        ("hf.clk", "gains.clk"), DIRECT, _leakage),
    FaultMode(
        "clearance", "radial clearance", "m", 0.0, 5e-6, (0.0, 1e-4),
        "increase of the spool-sleeve radial clearance c_r (wear): more null leakage, lower "
        "pressure gain (GP ∝ 1/c_r², 2.5 -> 7.5 µm divides GP by 9), softer position holding "
        "under load",
        ("hf.c_r",), GAINS, _clearance),
    FaultMode(
        "land_wear", "land wear", "m", 0.0, 3e-6, (0.0, 1e-4),
        "rounding of the four metering edges, modelled as an under-lap of every edge "
        "(lap_k -> lap_k - value): the critical-centre valve becomes open-centre, flow and "
        "leakage at null grow, the opening edge passes GQ·value more at any opening; the null "
        "pressure gain rises while the under-lap is shorter than the clearance's null band "
        "(turbulent edges open at null are steeper than the laminar clearance), then falls",
        ("hf.lap_s1", "hf.lap_1r", "hf.lap_s2", "hf.lap_2r"), FIT_ONLY, _land_wear),
    FaultMode(
        "friction", "jack friction", "-", 1.0, 4.0, (1.0, 20.0),
        "factor on the jack's static and dynamic dry friction (seal wear, contamination, "
        "misalignment): larger dead band, stick-slip, larger tracking error at reversals",
        ("jack.fsj", "jack.fdj"), DIRECT, _friction),
    FaultMode(
        "demagnetisation", "torque-motor gain loss", "-", 0.0, 0.3, (0.0, 0.95),
        "fractional loss of torque-motor gain (magnet demagnetisation): "
        "tm_gain -> tm_gain·(1 - value); the loop gain falls, tracking slows, "
        "the controller needs more current for the same spool opening",
        ("ehsv.tm_gain",), DIRECT, _demag),
    FaultMode(
        "air_entrainment", "bulk-modulus drop", "-", 0.0, 0.7, (0.0, 0.99),
        "fractional drop of the effective bulk modulus (entrained air): beta -> beta·(1 - "
        "value); the undamped hydraulic natural frequency falls as sqrt(1 - value) (the "
        "P12 ringing after a load step somewhat less steeply: valve damping couples in); with "
        "a named fluid ([oil]) the drop is entrained air: oil.air becomes the undissolved air "
        "fraction that gives it at the chambers' null pressure",
        ("fluid.beta",), COMPRESSIBLE, _air),
    FaultMode(
        "supply_degradation", "supply-pressure loss", "-", 0.0, 0.4, (0.0, 0.95),
        "fractional loss of supply pressure (pump wear, filter clogging): the PSR profile is "
        "scaled by (1 - value), its dips included; stall force and speed under load fall, "
        "back-drive during the dip grows",
        ("profiles.psr",), DIRECT, _supply),
    FaultMode(
        "null_bias", "spool null bias", "m", 0.0, 2.5e-5, (-1e-3, 1e-3),
        "offset of the spool's rest position (first-stage or feedback-spring drift), added to "
        "ehsv.xs_bias: a standing current is needed to hold position, the static tracking "
        "error grows under friction",
        ("ehsv.xs_bias",), DIRECT, _bias),
    FaultMode(
        "hysteresis", "torque-motor hysteresis", "%", 0.0, 4.0, (0.0, 40.0),
        "growth of the torque-motor hysteresis (magnetised pole pieces, contaminated armature "
        "gap), in % of rated current added to ehsv.hysteresis: the flow-current loop widens, "
        "the position loop shows a larger error band and limit cycling under friction",
        ("ehsv.hysteresis",), DIRECT, _hysteresis),
    FaultMode(
        "threshold", "spool threshold", "%", 0.0, 2.0, (0.0, 40.0),
        "growth of the spool threshold (silting, spool friction), in % of rated current added "
        "to ehsv.threshold: small current reversals no longer move the spool; the position "
        "loop sticks at reversals and hunts",
        ("ehsv.threshold",), DIRECT, _threshold),
)

#: Fault modes by name.
FAULTS: dict[str, FaultMode] = {f.name: f for f in _FAULTS}


def fault_names() -> list[str]:
    return [f.name for f in _FAULTS]


def get_fault(name: str) -> FaultMode:
    """Look a fault mode up by name."""
    try:
        return FAULTS[str(name).strip().lower()]
    except KeyError:
        raise ParameterError(f"unknown fault mode {name!r}; choose one of "
                             f"{', '.join(fault_names())}") from None


def _merge(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    out = {k: dict(v) for k, v in a.items()}
    for sec, vals in b.items():
        out.setdefault(sec, {}).update(vals)
    return out


def apply_faults(scenario: Scenario, faults: Mapping[str, float],
                 model: str | ValveModel | None = None, gains: str | None = None) -> Scenario:
    """A copy of ``scenario`` with fault values applied (validated like any scenario).

    Parameters
    ----------
    scenario : Scenario
        Healthy (base) scenario; fault values are deviations from it.
    faults : mapping of str -> float
        Fault name -> value in the fault's unit (see :data:`FAULTS`).
    model : str or ValveModel, optional
        If given, reject faults that have no meaning for this model (clear error naming both).
    gains : {"analytic", "fit"}, optional
        Gains mode the run will use (default: the scenario's), for that check.

    Returns
    -------
    Scenario

    Raises
    ------
    ParameterError
        Unknown fault, value out of range, fault without meaning for ``model``, or a fault that
        acts through derived gains while the scenario overrides those gains.

    Examples
    --------
    >>> from servovalve.bench import default_scenario, simulate
    >>> from servovalve.faults import apply_faults
    >>> sc = apply_faults(default_scenario(), {"leakage": 2e-12}, model="C5q")
    >>> simulate("C5q", sc).XJ[-1]
    """
    over: dict[str, Any] = {}
    mode = gains or scenario.gains_mode
    for name, value in faults.items():
        f = get_fault(name)
        if model is not None:
            why = f.supports(model, mode)
            if why:
                raise ParameterError(why)
        if f.mapping in (GAINS, FIT_ONLY) and scenario.gains_overrides and \
                (model is None or get_model(model).strategy.needs_gains):
            raise ParameterError(
                f"fault.{f.name} acts through the gains derived from the HF geometry, but the "
                f"scenario overrides gains.{', gains.'.join(sorted(scenario.gains_overrides))}"
                "; remove the [gains] overrides")
        if f.name == "leakage" and "clk" in scenario.gains_overrides:
            raise ParameterError("fault.leakage sets hf.clk (and the derived gains.clk), but the "
                                 "scenario overrides gains.clk; remove that override")
        if value == f.healthy:
            f.check(value)
            continue
        over = _merge(over, f.overrides(scenario, value))
    if not over:
        return scenario
    return scenario.updated(over)


def fault_rows() -> list[dict[str, Any]]:
    """Rows (name, unit, healthy, severe, range, mapping, changes, description) for docs."""
    return [{"name": f.name, "unit": f.unit, "healthy": f.healthy, "severe": f.severe,
             "range": f"[{f.bounds[0]:g}, {f.bounds[1]:g}]", "mapping": f.mapping,
             "changes": ", ".join(f.changes), "description": f.description} for f in _FAULTS]


def _compressible_models() -> str:
    return ", ".join(m.name for m in MODELS.values() if m.strategy.compressible)


def _geometry_models() -> str:
    return ", ".join(m.name for m in MODELS.values() if not m.strategy.needs_gains)


def _lap_models() -> str:
    return ", ".join(m.name for m in MODELS.values()
                     if m.strategy.needs_gains and m.strategy.reads_laps)


# model formulations a fault applies to, for documentation
APPLIES_TO = {DIRECT: "all", GAINS: "all (gains re-derived)",
              FIT_ONLY: f"{_geometry_models()}, {_lap_models()}; other simplified models with "
                        "gains = fit",
              COMPRESSIBLE: _compressible_models()}
