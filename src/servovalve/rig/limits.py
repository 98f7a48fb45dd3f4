"""Acceptance limits for a rig run: a TOML file of ``[limits]``, pass/fail per limit.

Example (values SI in the quantity's unit, or a quantity string with a unit)::

    [limits]
    rated_flow   = { min = "9.5 L/min", max = "10.5 L/min" }
    hysteresis   = { max = 3.0 }           # % of rated current
    null_leakage = { max = "0.3 L/min" }
    f_90deg      = { min = "200 Hz" }

A limit on a quantity the run did not measure (its test not run, or without meaning for the
model) fails: an acceptance test that was not done is not passed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ..io import read_toml
from ..params import ParameterError

__all__ = ["Limit", "LimitCheck", "load_limits", "parse_limits", "check_limits",
           "KNOWN_QUANTITIES"]

#: Quantities a full rig measures (name -> unit); the frequency response adds one entry per
#: amplitude and signal, e.g. ``f_90deg_spool_25``.
KNOWN_QUANTITIES = {
    "rated_flow": "m^3/s", "rated_flow_pos": "m^3/s", "rated_flow_neg": "m^3/s",
    "flow_gain": "m^3/(s A)", "flow_gain_pos": "m^3/(s A)", "flow_gain_neg": "m^3/(s A)",
    "linearity": "%", "symmetry": "-", "hysteresis": "%", "null_bias": "%", "threshold": "%",
    "null_leakage": "m^3/s", "leakage_at_null": "m^3/s", "leakage_peak_current": "%",
    "tare_leakage": "m^3/s", "pressure_gain": "Pa/A", "pressure_span_40": "%",
    "pressure_gain_40": "Pa/A", "pressure_null_shift": "%", "load_flow_ratio": "-",
    "flow_at_supply": "m^3/s", "f_3db": "Hz", "f_90deg": "Hz", "t90": "s", "t90_spool": "s",
    "overshoot": "%",
}


def _unit_of(name: str) -> str | None:
    if name in KNOWN_QUANTITIES:
        return KNOWN_QUANTITIES[name]
    for pre in ("f_3db_", "f_90deg_"):
        if name.startswith(pre) and name[len(pre):].split("_")[0] in ("flow", "spool"):
            return "Hz"
    return None


@dataclass(frozen=True)
class Limit:
    quantity: str
    lo: float
    hi: float
    unit: str


@dataclass(frozen=True)
class LimitCheck:
    """The verdict on one limit."""

    limit: Limit
    value: float
    passed: bool
    reason: str


def _bound(value, unit: str, label: str) -> float:
    if isinstance(value, bool):
        raise ParameterError(f"{label} = {value!r}: expected a number")
    if isinstance(value, (int, float)):
        x = float(value)
    elif isinstance(value, str):
        text = value.strip()
        try:
            x = float(text)
        except ValueError:
            if unit in ("%", "-"):
                raise ParameterError(f"{label} = {value!r}: this quantity is in {unit}; give a "
                                     "plain number") from None
            from ..units import UnitError, parse_quantity

            try:
                x = parse_quantity(text, unit, label)
            except UnitError as exc:
                raise ParameterError(str(exc)) from None
    else:
        raise ParameterError(f"{label} = {value!r}: expected a number or a quantity string")
    if not math.isfinite(x):
        raise ParameterError(f"{label} = {value!r} must be finite")
    return x


def parse_limits(data: dict, where: str = "limits") -> list[Limit]:
    """Limits from the parsed TOML structure (``{"limits": {name: {min, max}}}``)."""
    if not isinstance(data, dict) or not isinstance(data.get("limits"), dict):
        raise ParameterError(f"{where}: expected a [limits] table, e.g. "
                             "[limits] rated_flow = {min = 1.6e-4, max = 1.7e-4}")
    extra = set(data) - {"limits"}
    if extra:
        raise ParameterError(f"{where}: unknown table(s) {', '.join(sorted(extra))}; only "
                             "[limits] is read")
    out = []
    for name, spec in data["limits"].items():
        unit = _unit_of(name)
        if unit is None:
            raise ParameterError(f"{where}: unknown rig quantity {name!r}; known: "
                                 f"{', '.join(KNOWN_QUANTITIES)} (and f_3db_/f_90deg_ + "
                                 "flow_/spool_ + amplitude)")
        if not isinstance(spec, dict) or not spec or set(spec) - {"min", "max"}:
            raise ParameterError(f"{where}: limits.{name} must be a table with min and/or max, "
                                 f"e.g. {name} = {{min = ..., max = ...}}")
        lo = _bound(spec["min"], unit, f"limits.{name}.min") if "min" in spec else -math.inf
        hi = _bound(spec["max"], unit, f"limits.{name}.max") if "max" in spec else math.inf
        if lo > hi:
            raise ParameterError(f"{where}: limits.{name}: min = {lo:g} exceeds max = {hi:g} "
                                 f"{unit}")
        out.append(Limit(name, lo, hi, unit))
    if not out:
        raise ParameterError(f"{where}: [limits] is empty")
    return out


def load_limits(path: str | Path) -> list[Limit]:
    """Read a limits TOML file; a clean :class:`ParameterError` for every user mistake."""
    return parse_limits(read_toml(path, "limits"), str(Path(path)))


def check_limits(result, limits: list[Limit]) -> list[LimitCheck]:
    """Pass/fail of each limit against a :class:`~servovalve.rig.RigResult`."""
    out = []
    for lim in limits:
        try:
            v = result.value(lim.quantity)
        except KeyError:
            out.append(LimitCheck(lim, math.nan, False, "not measured (its test was not run "
                                                        "or has no meaning for this model)"))
            continue
        if not math.isfinite(v):
            out.append(LimitCheck(lim, v, False, "not determined by the test"))
            continue
        ok = lim.lo <= v <= lim.hi
        why = "within limits" if ok else ("below min" if v < lim.lo else "above max")
        out.append(LimitCheck(lim, v, ok, why))
    return out
