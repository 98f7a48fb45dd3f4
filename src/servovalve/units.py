"""Quantities as people type them: ``"210 bar"``, ``"5 L/min"``, ``"10 us"``, ``"20 kg"``.

Every parameter, profile value and command-line number of the package is stored in SI units. A
value may be given as

* a number (``int``, ``float`` or a numpy scalar) or a string holding only a number: it is taken
  as SI, unchanged (``psr = 2e7`` is 2e7 Pa);
* a string with a unit (``"210 bar"``, ``"-0.3 mm"``, ``"5 L/min"``, ``"500 Hz"``): it is
  converted to SI by the ``pint`` units library. ``pint`` is imported only when such a string
  is met, so ``import servovalve`` stays fast.

A unit of the wrong kind (``psr = "5 L/min"``) is a :class:`UnitError` naming the parameter, the
value and the expected unit. For an angular frequency [rad/s] a frequency without an angle
(``"500 Hz"``, ``"500 1/s"``) counts cycles: 500 Hz is 2·π·500 rad/s; ``"3000 rpm"`` and
``"3142 rad/s"`` convert as written.

A bare number is SI, but the most common mistake is a number typed in the unit one thinks in
(``--psr 210`` meaning 210 bar). :data:`PLAUSIBLE` lists, per quantity, the range of values a bare
number is expected in; :func:`parse_quantity` with ``check=`` warns
(:class:`ImplausibleValueWarning`)
when a bare number lies outside it and names the unit it was probably meant in.
"""

from __future__ import annotations

import functools
import math
import numbers
import re
import warnings
from dataclasses import dataclass
from typing import Any

from .params import InputWarning, ParameterError

__all__ = [
    "UnitError",
    "ImplausibleValueWarning",
    "Plausible",
    "PLAUSIBLE",
    "UNIT_HINTS",
    "parse_quantity",
    "is_bare_number",
    "check_plausible",
    "unit_hint",
]


class UnitError(ParameterError):
    """A quantity has an unknown unit, a unit of the wrong kind, or is not a quantity at all."""


class ImplausibleValueWarning(InputWarning):
    """A bare (SI) number is implausible for its quantity: probably typed in another unit."""


# --------------------------------------------------------------------------------------------
# Plausibility of bare numbers (data)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Plausible:
    """Where a bare SI number of one quantity is expected to lie.

    Attributes
    ----------
    what : str
        The quantity in words, for messages (``"a supply pressure"``).
    unit : str
        Its SI unit.
    lo, hi : float
        Plausible magnitudes: a value ``v`` with ``0 < |v| < lo`` or ``|v| > hi`` is suspicious.
        Zero is never suspicious (no pressure, no flow, no command are all meaningful).
    why : str
        Where the range comes from, for the documentation.
    """

    what: str
    unit: str
    lo: float
    hi: float
    why: str = ""


# Keys are parameter paths (``section.name``), profile paths (``profiles.psr``) or the generic
# quantities of the command line (``qj``, ``xs``).
_SUPPLY = Plausible("a supply pressure", "Pa", 1e5, 1e8,
                    "hydraulic supplies run at 0.1 to 100 MPa (1 to 1000 bar)")
_SPOOL = "servovalve spools travel tens of micrometres to a few millimetres"
PLAUSIBLE: dict[str, Plausible] = {
    "supply.psr_nom": _SUPPLY,
    "gains.psr_nom": _SUPPLY,
    "supply.pr": Plausible("a return pressure", "Pa", 1e3, 1e8,
                           "return lines run at atmospheric to a few MPa (gauge)"),
    "profiles.psr": _SUPPLY,
    "psr": _SUPPLY,
    "fluid.beta": Plausible("a bulk modulus", "Pa", 1e8, 1e10,
                            "mineral oils with entrained air: 0.1 to 2 GPa; steel walls cap it"),
    "qj": Plausible("a regulated flow", "m^3/s", 0.0, 1e-2,
                    "1e-2 m^3/s is 600 L/min, beyond any servovalve"),
    "xs": Plausible("a spool displacement", "m", 0.0, 5.5e-4,
                    "beyond the default spool end stop ehsv.xs_stop = 5.5e-4 m"),
    "profiles.com": Plausible("a position command", "m", 0.0, 0.05,
                              "beyond the jack's end of travel jack.xj_max"),
    "jack.mass": Plausible("a moving mass", "kg", 0.0, 5e3,
                           "flight-control surfaces reduced to the jack weigh up to a few tonnes"),
    "jack.xj_max": Plausible("a jack half-stroke", "m", 0.0, 2.0,
                             "servo-actuator strokes are millimetres to a metre"),
    "ehsv.imax": Plausible("a servovalve rated current", "A", 0.0, 0.5,
                           "servovalve torque motors are rated at 1 to 200 mA"),
    "ehsv.xs_max": Plausible("a rated spool travel", "m", 0.0, 5e-3, _SPOOL),
    "ehsv.xs_stop": Plausible("a spool end stop", "m", 0.0, 5e-3, _SPOOL),
}

# Units a bare SI number is often typed in by mistake, with their SI factor. Factors are exact or
# the definition (psi), so this path never needs pint.
UNIT_HINTS: dict[str, tuple[tuple[str, float], ...]] = {
    "Pa": (("bar", 1e5), ("MPa", 1e6), ("psi", 6894.757293168361)),
    "m": (("mm", 1e-3), ("um", 1e-6)),
    "s": (("ms", 1e-3), ("us", 1e-6)),
    "kg": (("g", 1e-3),),
    "A": (("mA", 1e-3),),
    "m^3/s": (("L/min", 1.0 / 60000.0), ("cm^3/s", 1e-6)),
    "m^2": (("mm^2", 1e-6), ("cm^2", 1e-4)),
    "m^3": (("cm^3", 1e-6), ("L", 1e-3)),
}


def unit_hint(value: float, unit: str, fits, most: int = 2) -> str:
    """``"did you mean 210 bar = 2.1e+07 Pa?"`` for the first units that make ``value`` fit.

    Parameters
    ----------
    value : float
        The bare number as typed.
    unit : str
        Its SI unit (key of :data:`UNIT_HINTS`).
    fits : callable
        ``fits(si_value) -> bool``: whether a converted value would be acceptable.

    Returns
    -------
    str
        The hint, or ``""`` if no listed unit makes the value fit.
    """
    opts = [f"{_num(value)} {u} = {_num(value * f)} {unit}"
            for u, f in UNIT_HINTS.get(unit, ()) if fits(value * f)]
    return f"did you mean {' or '.join(opts[:most])}?" if opts else ""


def check_plausible(key: str, value: float, label: str, *, hi: float | None = None) -> str | None:
    """Message if a bare number ``value`` is implausible for the quantity ``key``, else ``None``.

    Parameters
    ----------
    key : str
        Key of :data:`PLAUSIBLE`; an unknown key is never implausible.
    value : float
        The bare (SI) number.
    label : str
        How the user wrote the parameter (``"--psr"``, ``"profiles.psr.initial"``).
    hi : float, optional
        Upper plausible magnitude replacing the table's (e.g. this scenario's spool stop).
    """
    p = PLAUSIBLE.get(key)
    if p is None or not math.isfinite(value) or value == 0.0:
        return None
    if value < 0 and p.lo > 0:  # a negative pressure or modulus is a range error, not a unit
        return None
    top = p.hi if hi is None else hi
    mag = abs(value)
    if p.lo <= mag <= top:
        return None
    # with no lower limit every smaller unit "fits": name only the nearest one
    hint = unit_hint(value, p.unit, lambda v: p.lo <= abs(v) <= top, 2 if p.lo > 0 else 1)
    side = f"below {_num(p.lo)}" if mag < p.lo else f"above {_num(top)}"
    msg = (f"{label} {_num(value)}: {_num(value)} {p.unit} is implausible for {p.what} "
           f"({side} {p.unit}; {p.why})")
    if not hint:
        return msg + "."
    return (msg + f"; {hint} Bare numbers are SI; write the unit to be explicit, e.g. "
            f"\"{_num(value)} {_suggested_unit(value, p, top)}\".")


def _suggested_unit(value: float, p: Plausible, top: float) -> str:
    for u, f in UNIT_HINTS.get(p.unit, ()):
        if p.lo <= abs(value * f) <= top:
            return u
    return p.unit


def _num(x: float) -> str:
    return f"{x:.6g}"


# --------------------------------------------------------------------------------------------
# Parsing
# --------------------------------------------------------------------------------------------


def is_bare_number(value: Any) -> bool:
    """True for a real number (numpy scalars included, booleans excluded)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _bare_float(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


@functools.lru_cache(maxsize=1)
def _registry():
    # imported here, never at start-up: pint's registry costs ~0.05 s cached, ~1 s cold
    import pint

    try:
        ureg = pint.UnitRegistry(cache_folder=":auto:")
    except Exception:  # an unwritable cache folder must not stop a conversion
        ureg = pint.UnitRegistry()
    ureg.define("lpm = liter / minute")
    return ureg


# names of the kinds of quantity the tables use, for messages
_KINDS = {
    "[mass] / [length] / [time] ** 2": "a pressure",
    "[length] ** 3 / [time]": "a volume flow",
    "[length]": "a length",
    "[time]": "a time",
    "[mass]": "a mass",
    "[current]": "a current",
    "1 / [time]": "a frequency",
    "[length] ** 2": "an area",
    "[length] ** 3": "a volume",
    "dimensionless": "a dimensionless number",
    "[mass] / [length] ** 3": "a density",
    "[mass] / [length] / [time]": "a dynamic viscosity",
    "[mass] * [length] / [time] ** 2": "a force",
    "[mass] / [time]": "a viscous friction coefficient",
    "[length] / [time]": "a velocity",
    "[current] / [length]": "a current per length",
    "[length] ** 2 / [time]": "a flow gain",
    "[mass] / [length] ** 2 / [time] ** 2": "a pressure gain",
    "[length] ** 4 * [time] / [mass]": "a leakage coefficient",
}

_EXAMPLES = {
    "a pressure": "bar, MPa, psi", "a volume flow": "L/min, cm^3/s", "a length": "mm, um",
    "a time": "ms, us", "a mass": "g, kg", "a current": "mA", "a frequency": "Hz, rad/s",
    "an area": "mm^2, cm^2", "a volume": "cm^3, L", "a dimensionless number": "%",
}


_COMMON_UNITS = ("Pa", "kPa", "MPa", "GPa", "bar", "mbar", "psi", "m", "mm", "um", "cm", "s",
                 "ms", "us", "kg", "g", "A", "mA", "L/min", "lpm", "Hz", "kHz", "rad/s", "rpm",
                 "N", "kN", "m^3/s", "cm^3/s", "mm^2", "cm^2")


def _kind(dim: Any) -> str:
    return _KINDS.get(str(dim), f"a quantity of dimension {dim}")


def parse_quantity(value: Any, unit: str, name: str, *, check: str | None = None,
                   label: str | None = None) -> float:
    """Convert a number or a quantity string to a float in the SI unit ``unit``.

    Parameters
    ----------
    value : float, int, numpy scalar or str
        A bare number (SI) or a string such as ``"210 bar"`` or ``"-0.3 mm"``.
    unit : str
        Target SI unit as the parameter tables write it (``"Pa"``, ``"m^3/(s Pa)"``, ``"-"``).
    name : str
        Parameter name for messages (``"supply.psr_nom"``, ``"--psr"``).
    check : str, optional
        Key of :data:`PLAUSIBLE`: warn if a *bare* number is implausible for that quantity.
    label : str, optional
        Name shown in the warning (default ``name``).

    Returns
    -------
    float
        The value in ``unit`` (not checked for finiteness or range: the caller's table does it).

    Raises
    ------
    UnitError
        Not a number, unknown unit, or a unit of another kind than ``unit``.
    """
    if is_bare_number(value):
        x = float(value)
        bare = True
    elif isinstance(value, str):
        text = value.strip()
        x = _bare_float(text)
        bare = x is not None
        if x is None:
            x = _convert(text, unit, name)
    else:
        raise UnitError(f"{name} = {value!r} must be a number in {unit} or a quantity such as "
                        f"{_example(unit)}")
    if bare and check is not None:
        msg = check_plausible(check, x, label or name)
        if msg:
            warnings.warn(msg, ImplausibleValueWarning, stacklevel=2)
    return x


def _example(unit: str) -> str:
    hints = UNIT_HINTS.get(unit)
    return f"'1 {hints[0][0]}'" if hints else f"'1 {unit}'" if unit != "-" else "'50 %'"


def _convert(text: str, unit: str, name: str) -> float:
    ureg = _registry()
    import pint

    shown = f"{name} = {text!r}"
    if not text:
        raise UnitError(f"{name} = '' is empty: give a number in {unit} or a quantity such as "
                        f"{_example(unit)}")
    if not re.match(r"[+-]?(\d|\.\d)", text):  # no leading number: not a quantity at all
        raise UnitError(f"{shown} must be a number in {unit} or a quantity such as "
                        f"{_example(unit)}: {text!r} is not a number")
    # a temperature in an offset unit ("-40 degC") is a point on a scale, not a product pint
    # can parse: number and unit are read apart
    m = re.fullmatch(r"([+-]?[\d.]+(?:[eE][+-]?\d+)?)\s*(degC|°C|degF|°F|celsius|fahrenheit)",
                     text)
    try:
        q = ureg.Quantity(float(m.group(1)), m.group(2)) if m else ureg.Quantity(text)
    except pint.UndefinedUnitError as exc:
        bad = getattr(exc, "unit_names", None) or str(exc)
        bad = bad[0] if isinstance(bad, list | tuple) else bad
        near = [u for u in _COMMON_UNITS if u.lower() == str(bad).lower()]
        tip = f"did you mean {near[0]!r}? " if near else ""
        raise UnitError(f"{shown} must be a number in {unit} or a quantity with a known unit "
                        f"(e.g. {_example(unit)}): unknown unit {bad!r}; {tip}units are "
                        "case-sensitive (MPa, mA, L/min)") from None
    except Exception:  # pint's tokenizer raises several types for malformed text
        raise UnitError(f"{shown} must be a number in {unit} or a quantity such as "
                        f"{_example(unit)}") from None
    if not isinstance(q, ureg.Quantity):  # "pi" or a bare expression parses to a plain number
        return float(q)
    target = ureg.parse_units("dimensionless" if unit == "-" else unit)
    if target.dimensionality != q.dimensionality:
        want = _kind(target.dimensionality)
        ex = _EXAMPLES.get(want)
        raise UnitError(f"{shown} is {_kind(q.dimensionality)}, not {want}: expected a value "
                        f"in {unit}" + (f" (or {want} unit such as {ex})" if ex else ""))
    magnitude = q.to(target).magnitude
    if unit == "rad/s" and "radian" not in dict(q.to_root_units().unit_items()):
        # a frequency without an angle counts cycles: f [Hz] is 2π f rad/s
        magnitude *= 2.0 * math.pi
    x = float(magnitude)
    # a human types at most ~15 significant digits: drop the conversion's last-bit noise so
    # "10 us" is exactly 1e-05 s, not 9.999999999999999e-06
    return float(f"{x:.15g}") if math.isfinite(x) else x
