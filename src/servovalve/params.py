"""Parameters as data: one table per component, validated on construction.

Every component is a frozen dataclass whose fields carry their unit, allowed range, provenance tag
and a one-line description in the field metadata. Construction validates every value and raises a
:class:`ParameterError` that names the parameter, the value, its unit and the allowed range, so a
bad input fails at once instead of producing NaN deep inside a compiled loop. The documentation
table and ``servovalve params`` are generated from the same metadata, so they cannot drift.

Provenance tags: ``paper`` stated in the paper, ``std`` textbook physics, ``derived``
algebra from the paper's equations, ``default`` a chosen, documented default; and, as a value's
tag in a scenario (:attr:`~servovalve.bench.Scenario.provenance`), ``datasheet`` derived from a
valve's data sheet (:mod:`servovalve.datasheet`) and ``scenario`` written by a scenario file, a
``--set`` option or :meth:`~servovalve.bench.Scenario.updated`, and ``oil`` derived from a named
fluid's property data at the scenario's temperature (:mod:`servovalve.fluids`).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field
from typing import Any, ClassVar

__all__ = [
    "ParameterError",
    "Bounds",
    "param",
    "Component",
    "Fluid",
    "Supply",
    "HFGeometry",
    "SimplifiedGains",
    "EHSV",
    "Controller",
    "Jack",
    "Numerics",
    "Oil",
    "Coil",
    "Line",
    "RunSize",
    "InputWarning",
    "parameter_rows",
    "DEFAULT_COMPONENTS",
]

TAGS = ("paper", "std", "derived", "default", "datasheet", "scenario", "oil")


class ParameterError(ValueError):
    """A parameter value is missing, non-finite, of the wrong type or out of its allowed range."""


class InputWarning(UserWarning):
    """An input is allowed but suspicious (long run, implausible bare number, ...)."""


def _is_number(value: Any) -> bool:
    """A real number: int, float or a numpy scalar (np.float32, np.int64); never a boolean."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _is_bare_text(text: Any) -> bool:
    """A string that is only a number (SI, like a bare number), not a quantity with a unit."""
    try:
        float(str(text))
    except ValueError:
        return False
    return True


def _np_bool() -> type:
    # numpy is imported by every user of the tables anyway; look it up only for booleans
    import numpy as np

    return np.bool_


@dataclass(frozen=True)
class Bounds:
    """Closed or open numeric interval, written like ``"(0, 1e4]"``."""

    lo: float
    hi: float
    lo_open: bool
    hi_open: bool

    @classmethod
    def parse(cls, text: str) -> Bounds:
        text = text.strip()
        if text[0] not in "([" or text[-1] not in ")]":
            raise ValueError(f"bad bounds {text!r}")
        lo_s, hi_s = text[1:-1].split(",")
        return cls(float(lo_s), float(hi_s), text[0] == "(", text[-1] == ")")

    def contains(self, x: float) -> bool:
        lo_ok = x > self.lo if self.lo_open else x >= self.lo
        hi_ok = x < self.hi if self.hi_open else x <= self.hi
        return lo_ok and hi_ok

    def __str__(self) -> str:
        def fmt(v: float) -> str:
            return "inf" if v == math.inf else "-inf" if v == -math.inf else f"{v:g}"

        left = "(" if self.lo_open else "["
        right = ")" if self.hi_open else "]"
        return f"{left}{fmt(self.lo)}, {fmt(self.hi)}{right}"


def param(default: Any, unit: str, bounds: str | None, tag: str, doc: str) -> Any:
    """Declare a component parameter (a dataclass field carrying its metadata).

    Parameters
    ----------
    default : float or bool
        Default value in SI units.
    unit : str
        SI unit, e.g. ``"Pa"``, ``"m^3/(s Pa)"``; ``"-"`` for dimensionless.
    bounds : str or None
        Allowed interval such as ``"(0, 1]"``; ``None`` for booleans.
    tag : str
        Provenance: ``paper``, ``std``, ``derived``, ``default`` (or ``datasheet``).
    doc : str
        One-line description.
    """
    if tag not in TAGS:
        raise ValueError(f"unknown provenance tag {tag!r}")
    meta = {"unit": unit, "bounds": Bounds.parse(bounds) if bounds else None, "tag": tag,
            "doc": doc}
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class Component:
    """Base of every parameter table. Subclasses are frozen dataclasses of :func:`param` fields."""

    section: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            self._check(f, getattr(self, f.name))
        self._check_consistency()

    def _check(self, f: dataclasses.Field, value: Any) -> None:
        meta = f.metadata
        where = f"{self.section}.{f.name}"
        b: Bounds | None = meta["bounds"]
        if b is None:  # boolean switch
            if not isinstance(value, bool | _np_bool()):
                raise ParameterError(f"{where} = {value!r} must be true or false")
            object.__setattr__(self, f.name, bool(value))
            return
        # a bare number (or a string holding only a number) is SI; a string with a unit converts
        bare = _is_number(value) or (isinstance(value, str) and _is_bare_text(value))
        if isinstance(value, str):
            from .units import UnitError, parse_quantity

            try:
                value = parse_quantity(value, meta["unit"], where)
            except UnitError as exc:
                raise UnitError(f"{exc} (allowed {b} {meta['unit']})") from None
        elif not bare:
            raise ParameterError(
                f"{where} = {value!r} must be a number in {meta['unit']} "
                f"(allowed {b} {meta['unit']})"
            )
        value = float(value)
        object.__setattr__(self, f.name, value)
        if not math.isfinite(value) or not b.contains(value):
            hint = ""
            if bare and math.isfinite(value):
                from .units import unit_hint

                hint = unit_hint(value, meta["unit"], b.contains)
            raise ParameterError(
                f"{where} = {value:g} {meta['unit']} is out of range {b} {meta['unit']} "
                f"(default {f.default:g}, [{meta['tag']}])" + (f"; {hint}" if hint else "")
            )

    def _check_consistency(self) -> None:
        """Cross-parameter checks; subclasses override."""

    def _fail(self, name: str, msg: str) -> None:
        f = {x.name: x for x in dataclasses.fields(self)}[name]
        raise ParameterError(
            f"{self.section}.{name} = {getattr(self, name):g} {f.metadata['unit']}: {msg}"
        )

    def replace(self, **changes: Any) -> Component:
        """Copy with some values changed (validated again)."""
        self._reject_unknown(changes)
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Component:
        """Build from a mapping; unknown keys are an error naming the key."""
        cls._reject_unknown(values)
        return cls(**values)

    @classmethod
    def _reject_unknown(cls, values: dict[str, Any]) -> None:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            hints = [h for u in unknown if (h := where_is(u, cls.section))]
            raise ParameterError(
                f"unknown parameter(s) {', '.join(cls.section + '.' + u for u in unknown)}; "
                f"known: {', '.join(sorted(names))}" + (f" ({'; '.join(hints)})" if hints else "")
            )

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


# --------------------------------------------------------------------------------------------
# The tables
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Fluid(Component):
    """Hydraulic oil properties."""

    section: ClassVar[str] = "fluid"
    rho: float = param(850.0, "kg/m^3", "(100, 3000]", "default", "oil density")
    mu: float = param(0.012, "Pa s", "(1e-5, 10]", "default", "dynamic viscosity")
    beta: float = param(1.5e9, "Pa", "(1e6, 1e11]", "default", "effective bulk modulus")
    pvap: float = param(
        1e4, "Pa", "(0, 1e6]", "default",
        "vapour pressure, absolute: the PSR floor Pvap of models C5/C5q (the port pressures' "
        "floor is fluid.p_cav)",
    )
    re_cr: float = param(
        12.0, "-", "[0, 1e4]", "default",
        "critical Reynolds number of the HF edge law (floored at 1e-9 inside the law); 0 with "
        "hf.c_r = 1e-10 m is the pure turbulent orifice (within 1e-6)",
    )
    # The floor is its own parameter so that it can be set to any gauge value, e.g. to match a
    # simulator that clips at absolute zero (-101325 Pa) or at another pressure. Its default is
    # the vapour pressure fluid.pvap's default (1e4 Pa absolute) at sea-level ambient.
    p_cav: float = param(
        1e4 - 101325.0, "Pa", "[-101325, 1e6]", "default",
        "cavitation floor of the port pressures (HF, SQ), gauge: no chamber pressure below it "
        "(a void volume, or the clip); below supply.pr; default: 1e4 Pa absolute vapour "
        "pressure at 101325 Pa ambient",
    )


@dataclass(frozen=True)
class Supply(Component):
    """Nominal supply and return pressures."""

    section: ClassVar[str] = "supply"
    # lower bound: from a supply of 1 Pa the derived law of model A diverges at the default step
    # (and from ~1e-134 Pa its xSS^2 underflows to a NaN rest pressure); from 100 Pa every model
    # runs. A supply below 1e5 Pa is allowed but warned as implausible (bar typed as Pa)
    psr_nom: float = param(20e6, "Pa", "[100, 1e9]", "paper",
                           "nominal supply - return pressure; >= 100 Pa, where every model runs "
                           "(the analytic gains are stated at it: gains.psr_nom)")
    pr: float = param(0.0, "Pa", "[-1e5, 1e8]", "default", "return pressure (gauge)")


@dataclass(frozen=True)
class HFGeometry(Component):
    """Spool-sleeve geometry of the high-fidelity four-edge valve (docs/theory.md §5)."""

    section: ClassVar[str] = "hf"
    w: float = param(6e-3, "m", "[1e-5, 1]", "default",
                     "port width (metering edge length); >= 10 um, no metering edge is narrower")
    c_r: float = param(
        2.5e-6, "m", "[1e-10, 1e-3]", "default",
        "spool-sleeve radial clearance; >= 1e-10 m, about one molecule: a thinner oil film is "
        "no continuum (1e-10 with fluid.re_cr = 0: the pure turbulent orifice within 1e-6, "
        "docs/theory.md §5.11)",
    )
    cd: float = param(0.61, "-", "[0.05, 1]", "default",
                      "discharge coefficient (sharp-edged orifices: 0.6-0.7)")
    lap_s1: float = param(0.0, "m", "[-1e-3, 1e-3]", "default", "lap of edge S->1 (>0 overlap)")
    lap_1r: float = param(0.0, "m", "[-1e-3, 1e-3]", "default", "lap of edge 1->R (>0 overlap)")
    lap_s2: float = param(0.0, "m", "[-1e-3, 1e-3]", "default", "lap of edge S->2 (>0 overlap)")
    lap_2r: float = param(0.0, "m", "[-1e-3, 1e-3]", "default", "lap of edge 2->R (>0 overlap)")
    clk: float = param(
        0.0, "m^3/(s Pa)", "[0, 1e-9]", "default", "port-to-port leakage coefficient CLk"
    )
    clk_rated: float = param(
        0.0, "m^3/(s Pa)", "[0, 1e-9]", "default",
        "the CLk the valve's null leakage is rated at: the stand reading that sets the "
        "simplified models' gains.ql is taken with it (a data sheet's null_leakage sets it to "
        "hf.clk); a later hf.clk (a leakage fault) leaks beyond the rated valve; 0: the edges' "
        "own null leakage",
    )

    @property
    def laps(self) -> tuple[float, float, float, float]:
        return (self.lap_s1, self.lap_1r, self.lap_s2, self.lap_2r)


@dataclass(frozen=True)
class SimplifiedGains(Component):
    """Gains of the simplified valve models (paper Eq. 1-8).

    ``xss`` = ``psr_nom / gp`` and ``gpq`` = ``gp / gq`` are derived, never stored twice.
    Defaults are the analytic gains of the default HF valve (rounded; docs/theory.md §6.1).
    """

    section: ClassVar[str] = "gains"
    # lower bounds: below them xSS = PSR_nom/GP and the laws' xS/xSS, Q/GQ lose every digit or
    # overflow (a NaN rest pressure, a division by zero), far below any real valve
    gp: float = param(1.8299393847367e12, "Pa/m", "[1, 1e16]", "derived",
                      "pressure gain GP; >= 1 Pa/m, so that xSS = PSR_nom/GP stays below 1e9 m, "
                      "whose square SQ's openings take (1 Pa/m: a valve that neither pushes nor "
                      "damps)")
    gq: float = param(0.56141837183628, "m^2/s", "[1e-7, 1e3]", "derived",
                      "flow gain GQ; >= 1e-7 m^2/s, below the narrowest edge the HF table "
                      "allows (hf.w 10 um, hf.cd 0.05 at 100 Pa in a 3000 kg/m^3 oil)")
    clk: float = param(0.0, "m^3/(s Pa)", "[0, 1e-9]", "paper", "leakage coefficient CLk")
    ql: float = param(2.3857297361e-6, "m^3/s", "[0, 0.01]", "derived",
                      "null leakage at psr_nom as the stand reads it (supply to return, control "
                      "ports blocked, the peak near null) with the cross-port leak gains.ql_clk: "
                      "sets model SQ's null opening; 0: not stated, SQ's null band from GP "
                      "alone (docs/theory.md §5.9)")
    ql_clk: float = param(0.0, "m^3/(s Pa)", "[0, 1e-9]", "derived",
                          "the CLk gains.ql is read with (hf.clk_rated): SQ's null band is solved "
                          "once so that its stand reads ql with this leak, and stays as it is "
                          "for any gains.clk (a growing leak only leaks); 0: ql is the edges' "
                          "own")
    psr_nom: float = param(20e6, "Pa", "[100, 1e9]", "paper",
                           "PSR at which xSS is defined, the gains' rating pressure drop; >= "
                           "100 Pa as supply.psr_nom (below ~1e-134 Pa xSS^2 underflows: NaN rest "
                           "pressures, a division by zero)")
    pvap: float = param(1e4, "Pa", "(0, 1e6]", "default", "PSR floor Pvap of models C5/C5q")

    @property
    def xss(self) -> float:
        """Saturation displacement xSS = PSR_nom / GP [m]."""
        return self.psr_nom / self.gp

    @property
    def gpq(self) -> float:
        """GPQ = GP / GQ [Pa s/m^3]."""
        return self.gp / self.gq

    @classmethod
    def from_xss(cls, xss: float, gq: float, clk: float = 0.0, psr_nom: float = 20e6,
                 pvap: float = 1e4, ql: float = 0.0, ql_clk: float = 0.0) -> SimplifiedGains:
        """Build from the saturation displacement instead of GP (``ql`` = 0: no null leakage
        stated; ``ql_clk``: the cross-port leak it is read with)."""
        if not (math.isfinite(xss) and xss > 0):
            raise ParameterError(f"gains.xss = {xss!r} m is out of range (0, inf) m")
        return cls(gp=psr_nom / xss, gq=gq, clk=clk, ql=ql, ql_clk=ql_clk, psr_nom=psr_nom,
                   pvap=pvap)

    def kernel_args(self) -> tuple[float, float, float, float, float]:
        """(gp, gq, xss, clk, pvap) as passed to the compiled kernels."""
        return (self.gp, self.gq, self.xss, self.clk, self.pvap)


@dataclass(frozen=True)
class EHSV(Component):
    """Torque motor, first stage and spool (third-order model).

    θ'' = ωTM²·(u − xS/xSmax − θ) − 2·ζTM·ωTM·θ' and xS' = ωSP·xSmax·θ. Besides each value's
    range the chain must be stable: ωSP < 2·ζTM·ωTM (Routh–Hurwitz, see :meth:`poles`).
    """

    section: ClassVar[str] = "ehsv"
    # lower bounds: a servovalve torque motor is rated at 1-200 mA and its spool travels tens of
    # µm or more; below 0.1 mA / 1 µm the ratios i/imax, xS/xSmax of the chain overflow
    imax: float = param(0.01, "A", "[1e-4, 10]", "default", "rated (saturation) current")
    w_tm: float = param(2 * math.pi * 500, "rad/s", "(0, 1e6]", "default",
                        "torque-motor / first-stage natural frequency")
    zeta_tm: float = param(0.6, "-", "(0, 10]", "default", "torque-motor damping ratio")
    w_sp: float = param(2 * math.pi * 150, "rad/s", "(0, 1e6]", "default",
                        "spool (mechanical-feedback) corner frequency")
    xs_max: float = param(5e-4, "m", "[1e-6, 1e-2]", "default", "spool travel at rated current")
    xs_stop: float = param(5.5e-4, "m", "[1e-6, 1e-2]", "default", "spool end stop")
    tm_gain: float = param(1.0, "-", "[0, 2]", "default",
                           "torque-motor gain factor (1 = healthy; <1 demagnetisation)")
    xs_bias: float = param(0.0, "m", "[-1e-3, 1e-3]", "default",
                           "spool null bias (offset of the spool's rest position)")
    # non-idealities, off by default (docs/theory.md §7.2.1); widths as data sheets state them
    hysteresis: float = param(0.0, "%", "[0, 50]", "default",
                              "torque-motor hysteresis: its loop width (up vs down branch at "
                              "equal spool position; a slow cycle shows hysteresis + "
                              "threshold), % of imax; 0 = none")
    threshold: float = param(0.0, "%", "[0, 50]", "default",
                             "spool threshold: current reversal needed before the spool moves "
                             "(dead band on the current increment), % of imax; 0 = none")
    # the 2nd-order variant: a low-pass (w_2nd, zeta_2nd) on the commanded position xSmax·u
    order: float = param(3.0, "-", "[2, 3]", "default",
                         "EHSV model: 3 = torque motor (2nd order) + spool (1st order); 2 = a "
                         "2nd-order low-pass on xSmax·u (w_2nd, zeta_2nd)")
    w_2nd: float = param(2 * math.pi * 250, "rad/s", "(0, 1e6]", "default",
                         "natural frequency of the 2nd-order variant (= its -90 deg frequency)")
    zeta_2nd: float = param(0.5, "-", "(0, 10]", "default",
                            "damping ratio of the 2nd-order variant")

    def _check_consistency(self) -> None:
        if self.xs_stop < self.xs_max:
            self._fail("xs_stop", f"must be >= ehsv.xs_max = {self.xs_max:g} m")
        if self.order not in (2.0, 3.0):
            self._fail("order", "must be 2 (2nd-order low-pass) or 3 (torque motor + spool)")
        if self.order == 2.0:
            return  # the torque-motor/spool loop below is not used
        # With y = xS/xSmax the chain is  θ'' + 2ζω θ' + ω² θ = ω² (u - y),  y' = ωSP θ, so
        # (s³ + 2ζω s² + ω² s + ω² ωSP) θ = ω² s u. Routh–Hurwitz for s³ + a2 s² + a1 s + a0
        # (all a > 0) asks a2·a1 > a0: 2ζω·ω² > ω²·ωSP, i.e. ωSP < 2·ζTM·ωTM. At equality a pole
        # pair sits on the imaginary axis (undamped ringing at ωTM): refused as well.
        limit = 2.0 * self.zeta_tm * self.w_tm
        if not self.w_sp < limit:
            raise ParameterError(
                f"ehsv: unstable torque-motor/spool loop: ehsv.w_sp = {self.w_sp:g} rad/s, but "
                f"stability (Routh–Hurwitz on s^3 + 2·zeta_tm·w_tm·s^2 + w_tm^2·s + "
                f"w_tm^2·w_sp) needs w_sp < 2·zeta_tm·w_tm = 2 × {self.zeta_tm:g} × "
                f"{self.w_tm:g} rad/s = {limit:g} rad/s. Lower ehsv.w_sp or raise "
                f"ehsv.zeta_tm or ehsv.w_tm."
            )

    @property
    def ideal(self) -> bool:
        """No threshold, no hysteresis, third order: the bench compiles the plays out."""
        return self.hysteresis == 0.0 and self.threshold == 0.0 and self.order == 3

    def poles(self) -> list[complex]:
        """Poles of the torque-motor/spool chain [rad/s] (roots of its characteristic
        polynomial s³ + 2ζTM·ωTM·s² + ωTM²·s + ωTM²·ωSP)."""
        import numpy as np

        w, z = self.w_tm, self.zeta_tm
        return [complex(r) for r in np.roots([1.0, 2 * z * w, w * w, w * w * self.w_sp])]


@dataclass(frozen=True)
class Controller(Component):
    """Position controller and servo-amplifier: i = sat(GA (Com - XJ), +-imax)."""

    section: ClassVar[str] = "controller"
    ga: float = param(1.425, "A/m", "(0, 1e4]", "default",
                      "servo-amplifier gain (position-loop gain Kv ~ 40 1/s)")


@dataclass(frozen=True)
class Jack(Component):
    """Linear jack with inertia, viscous and dry friction and ends of travel."""

    section: ClassVar[str] = "jack"
    # lower bounds: a 1 mm^2 piston and a 0.1 mm half-stroke are below any real jack; smaller
    # values only reach the float range where forces and volumes lose their digits
    a1: float = param(1e-3, "m^2", "[1e-6, 1]", "default", "piston area, chamber 1")
    a2: float = param(1e-3, "m^2", "[1e-6, 1]", "default", "piston area, chamber 2")
    mass: float = param(10.0, "kg", "(0, 1e6]", "paper", "moving mass MJ")
    xj_max: float = param(0.05, "m", "[1e-4, 10]", "default", "end of travel (from mid-stroke)")
    v0: float = param(7e-5, "m^3", "(0, 10]", "default",
                      "chamber volume at mid-stroke incl. pipes")
    cj: float = param(1000.0, "N s/m", "[0, 1e8]", "default", "viscous friction coefficient")
    fsj: float = param(300.0, "N", "[0, 1e8]", "default", "static (breakaway) dry friction")
    fdj: float = param(200.0, "N", "[0, 1e8]", "default", "dynamic dry friction")
    # load-dependent friction is |FR|·(1/eta - 1): eta = 0.01 is already 99 x the load; below
    # it the friction overflows (eta -> 0 is a seized jack, not an efficiency)
    eta_opp: float = param(1.0, "-", "[0.01, 1]", "default",
                           "efficiency under opposing load (1 = no load-dependent friction)")
    eta_aid: float = param(1.0, "-", "[0.01, 1]", "default",
                           "efficiency under aiding load (1 = no load-dependent friction)")

    def _check_consistency(self) -> None:
        if self.fdj > self.fsj:
            self._fail("fdj", f"must be <= jack.fsj = {self.fsj:g} N (dynamic <= static)")
        for a in ("a1", "a2"):
            if getattr(self, a) * self.xj_max >= self.v0:
                self._fail("v0", f"must exceed jack.{a}*jack.xj_max so no chamber volume "
                                 "reaches zero at the end of travel")

    @property
    def area(self) -> float:
        """Mean piston area AJ [m^2] (the simplified models assume A1 = A2 = AJ)."""
        return 0.5 * (self.a1 + self.a2)

    @property
    def symmetric(self) -> bool:
        return self.a1 == self.a2


@dataclass(frozen=True)
class Line(Component):
    """Lines between the valve's ports and the jack's chambers (off while both lengths are 0).

    Port 1 feeds chamber 1 through a line of length ``l1``, port 2 chamber 2 through one of
    length ``l2``; both have the bore ``bore`` and a wall of thickness ``wall`` and Young's
    modulus ``e_wall`` (docs/theory.md, "Lines between valve and jack"). With a line,
    ``jack.v0`` is the chamber volume without it.
    """

    section: ClassVar[str] = "line"
    l1: float = param(0.0, "m", "[0, 100]", "default",
                      "length of the line from port 1 to chamber 1 (0 with l2 = 0: no lines)")
    l2: float = param(0.0, "m", "[0, 100]", "default",
                      "length of the line from port 2 to chamber 2 (0 with l1 = 0: no lines)")
    bore: float = param(6e-3, "m", "[1e-4, 0.2]", "default",
                        "inner diameter of the lines")
    wall: float = param(0.0, "m", "[0, 0.05]", "default",
                        "wall thickness (thin-wall compliance d/(E t)); 0: a rigid wall")
    e_wall: float = param(2.0e11, "Pa", "[1e8, 1e12]", "std",
                          "Young's modulus of the wall (steel 2.0e11, titanium 1.1e11)")
    re_cr: float = param(2300.0, "-", "[100, 1e5]", "std",
                         "Reynolds number above which the friction is turbulent (Blasius)")

    @property
    def on(self) -> bool:
        """Lines are in the bench (a length is not zero)."""
        return self.l1 > 0.0 or self.l2 > 0.0

    def _check_consistency(self) -> None:
        if self.on and not (self.l1 > 0.0 and self.l2 > 0.0):
            name = "l1" if self.l1 == 0.0 else "l2"
            self._fail(name, "both ports need a line when one has one (line.l1 and line.l2 "
                             "both > 0, or both 0 for no lines)")
        if self.on and self.wall > 0.0 and self.wall > 0.25 * self.bore:
            self._fail("wall", f"is above a quarter of line.bore = {self.bore:g} m: the "
                               "thin-wall compliance d/(E t) does not hold")

    def beta_eff(self, beta: float) -> float:
        """Effective bulk modulus [Pa] of oil of bulk modulus ``beta`` [Pa] in the line,
        1/β_e = 1/β + d/(E t) (thin elastic wall)."""
        return line_beta_eff(self.bore, self.wall, self.e_wall, beta)


def line_beta_eff(bore: float, wall: float, e_wall: float, beta: float) -> float:
    """Effective bulk modulus [Pa] of oil of bulk modulus ``beta`` [Pa] in a line of inner
    diameter ``bore`` [m] with a wall ``wall`` [m] thick of Young's modulus ``e_wall`` [Pa]
    (0: rigid), 1/β_e = 1/β + d/(E t). Plain floats (the native export compiles it)."""
    w = bore / (e_wall * wall) if wall > 0.0 else 0.0
    return 1.0 / (1.0 / beta + w)


# Run-size limits, checked before anything is allocated or compiled. The record holds one row of
# RECORD_SIGNALS float64 values per recorded sample (t, com, fr, psr, current, xs, xj, dxj, p12,
# p1, p2, qj, pj1, pj2). STEPS_PER_SECOND is an order of magnitude of the compiled bench on one
# core (the simplified models; HF is several times slower), used only for the time estimates in
# messages.
RECORD_SIGNALS = 14
MAX_STEPS = 1e10
WARN_STEPS = 1e8
MAX_RECORD_BYTES = 4e9
STEPS_PER_SECOND = 5e7


@dataclass(frozen=True)
class RunSize:
    """Size of one bench run, estimated before it starts.

    Attributes
    ----------
    n_steps : float
        Solver steps, t_end / dt (a float: it may be huge).
    n_rows : float
        Recorded samples (rows of the record).
    record_bytes : float
        Memory of the record, n_rows x RECORD_SIGNALS x 8 B [B].
    est_seconds : float
        Rough wall time at STEPS_PER_SECOND [s].
    """

    n_steps: float
    n_rows: float
    record_bytes: float
    est_seconds: float

    def __str__(self) -> str:
        return (f"{self.n_steps:.3g} steps, {self.n_rows:.3g} recorded rows "
                f"({_bytes(self.record_bytes)}), about {_duration(self.est_seconds)} at "
                f"{STEPS_PER_SECOND:.0e} steps/s")


def _bytes(n: float) -> str:
    for unit, f in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= f:
            return f"{n / f:.3g} {unit}"
    return f"{n:.0f} B"


def _duration(s: float) -> str:
    if not math.isfinite(s):
        return "forever"
    for unit, f in (("years", 3.15e7), ("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if s >= f:
            return f"{s / f:.3g} {unit}"
    return f"{s:.2g} s"


@dataclass(frozen=True)
class Numerics(Component):
    """Fixed-step integration settings.

    Besides each value's range, the combination must make a run: ``t_end >= dt`` (at least one
    step), ``record_dt <= t_end`` (at least one recorded interval), at most :data:`MAX_STEPS`
    steps and a record of at most :data:`MAX_RECORD_BYTES`. :meth:`advisories` lists what is
    allowed but worth a warning (over :data:`WARN_STEPS` steps, ``record_dt < dt``).
    """

    section: ClassVar[str] = "numerics"
    dt: float = param(1e-5, "s", "(0, 1e-2]", "default", "solver step")
    t_end: float = param(1.0, "s", "(0, 1e4]", "default", "end time")
    record_dt: float = param(5e-5, "s", "(0, 1]", "default",
                             "recording interval, rounded to whole steps (5e-5: 60 samples per "
                             "340 Hz period)")
    cavitation: bool = param(True, "-", None, "default",
                             "limit port pressures (HF, SQ) at the cavitation floor "
                             "fluid.p_cav")
    cavitation_void: bool = param(True, "-", None, "default",
                                  "at the floor a chamber holds a void volume that its inflow "
                                  "must refill (mass-conserving); false: clip the pressure")
    variable_capacity: bool = param(True, "-", None, "default",
                                    "chamber volumes vary with XJ (C5q, HF)")
    fast_math: bool = param(False, "-", None, "default",
                            "compile the step loop with the fast-math flag contract (fused "
                            "multiply-adds; NaN and inf still stop the run): results differ "
                            "at the rounding level; false: reproducible bits, batch lanes "
                            "equal to single runs")

    def _check_consistency(self) -> None:
        if self.t_end < self.dt:
            self._fail("t_end", f"is shorter than one solver step numerics.dt = {self.dt:g} s; "
                                "a run needs t_end >= dt")
        if self.record_dt > self.t_end:
            self._fail("record_dt", f"exceeds numerics.t_end = {self.t_end:g} s: the record "
                                    "would hold only the initial sample; choose record_dt <= "
                                    "t_end")
        size = self.run_size()
        if not size.n_steps <= MAX_STEPS:
            raise ParameterError(
                f"numerics: t_end / dt = {self.t_end:g} s / {self.dt:g} s = {size.n_steps:.3g} "
                f"steps is above the limit of {MAX_STEPS:.0e} steps (about "
                f"{_duration(size.est_seconds)} at {STEPS_PER_SECOND:.0e} steps/s); raise "
                f"numerics.dt to at least {self.t_end / MAX_STEPS:.3g} s or shorten "
                "numerics.t_end"
            )
        if size.record_bytes > MAX_RECORD_BYTES:
            # the smallest whole number of steps per row that fits, as the bench rounds it
            max_rows = MAX_RECORD_BYTES // (RECORD_SIGNALS * 8) - 1
            need = math.ceil(size.n_steps / max_rows) * self.dt * (1 + 1e-12)
            raise ParameterError(
                f"numerics: the record would hold {size.n_rows:.3g} rows x {RECORD_SIGNALS} "
                f"signals x 8 B = {_bytes(size.record_bytes)}, above the limit of "
                f"{_bytes(MAX_RECORD_BYTES)}; raise numerics.record_dt (now {self.record_dt:g} s) "
                f"to at least {need:.6g} s or shorten numerics.t_end"
            )

    @property
    def rec_every(self) -> int:
        """Steps between recorded samples (a record_dt below dt records every step)."""
        return max(1, int(round(self.record_dt / self.dt)))

    def run_size(self) -> RunSize:
        """Steps, recorded rows, record memory and a rough wall time of one run."""
        n = self.t_end / self.dt  # may be inf for a denormal dt: compare, never int() it
        if n < 1e15:  # as the bench counts: round(t_end/dt) steps, a row every rec_every steps
            n = float(round(n))
            rows = float(n // self.rec_every + 1)
        else:
            rows = n / max(1.0, self.record_dt / self.dt) if math.isfinite(n) else math.inf
        return RunSize(n, rows, rows * RECORD_SIGNALS * 8.0, n / STEPS_PER_SECOND)

    def advisories(self) -> list[str]:
        """Allowed but suspicious settings, as messages (empty when all is ordinary)."""
        out = []
        size = self.run_size()
        if size.n_steps > WARN_STEPS:
            out.append(f"numerics: long run: {size}; raise numerics.dt or shorten "
                       "numerics.t_end for a quicker result")
        if self.record_dt < self.dt:
            out.append(f"numerics.record_dt = {self.record_dt:g} s is below numerics.dt = "
                       f"{self.dt:g} s: every step is recorded (record interval = dt)")
        elif not _whole(self.record_dt, self.dt):
            k = self.rec_every
            out.append(f"numerics.record_dt = {self.record_dt:g} s is not a whole number of "
                       f"steps numerics.dt = {self.dt:g} s: a sample is recorded every {k} "
                       f"steps, i.e. every {k * self.dt:.6g} s")
        if math.isfinite(size.n_steps) and size.n_steps < 1e15:
            n, k = int(size.n_steps), self.rec_every
            last = (n // k) * k * self.dt
            if not _whole(self.t_end, self.dt) or not _whole(n, k):
                out.append(f"numerics.t_end = {self.t_end:g} s is not a whole number of "
                           f"recording intervals ({k} x numerics.dt = {k * self.dt:.6g} s): the "
                           f"run ends after {n} steps at t = {n * self.dt:.9g} s and its last "
                           f"recorded sample is at t = {last:.9g} s")
        return out


def _whole(a: float, b: float) -> bool:
    """``a`` is a whole multiple of ``b`` to rounding (the bench counts round(a / b) steps)."""
    return abs(a / b - round(a / b)) <= 1e-9 * max(1.0, a / b)


#: How far beyond its viscosity table a fluid's law may be used [K] (a table stated at 210 °F
#: then covers 100 °C).
OIL_T_MARGIN = 5.0


@dataclass(frozen=True)
class Oil(Component):
    """A named fluid at a temperature (off by default): derives fluid.rho, fluid.mu, fluid.beta.

    ``fluid`` is the fluid's code or its name (``"MIL-PRF-5606H"``, ``"MIL-PRF-83282"``,
    ``"Skydrol LD-4"``; :mod:`servovalve.fluids` holds their data and sources); 0 leaves the
    ``[fluid]`` table's constants as they are. The valve's geometry (written or derived from a
    data sheet at ``t_ref``) is fixed; at ``temperature`` its viscosity-dependent flows change.
    """

    section: ClassVar[str] = "oil"
    fluid: float = param(0.0, "-", "[0, 3]", "default",
                         "named fluid: 0 none (the [fluid] table's constants), 1 MIL-PRF-5606H, "
                         "2 MIL-PRF-83282, 3 Skydrol LD-4 (or the name, e.g. \"MIL-PRF-5606H\")")
    temperature: float = param(311.15, "K", "[200, 500]", "default",
                               "oil temperature of the run (e.g. \"-40 degC\"); within the "
                               "fluid's data range")
    t_ref: float = param(311.15, "K", "[200, 500]", "default",
                         "temperature the valve's stated figures hold at: a data sheet's "
                         "geometry is derived at it (38 degC, as sheets state)")
    air: float = param(0.0, "-", "[0, 0.5]", "default",
                       "undissolved air, volume fraction at atmospheric pressure (0 = none)")
    n_air: float = param(1.0, "-", "[1, 1.4]", "default",
                         "polytropic exponent of the entrained air: 1 isothermal (slow), 1.4 "
                         "adiabatic (fast)")
    dt_update: float = param(1e-3, "s", "(0, 100]", "default",
                             "interval at which simulate() updates the oil's properties along "
                             "a temperature profile (profiles.temperature; quasi-static)")

    def _check(self, f: dataclasses.Field, value: Any) -> None:
        if f.name == "fluid" and isinstance(value, str) and not _is_bare_text(value):
            from .fluids import fluid_code

            code = fluid_code(value)
            if code is None:
                from .fluids import FLUIDS

                raise ParameterError(
                    f"oil.fluid = {value!r} must be a number in - (allowed {f.metadata['bounds']}"
                    f" -) or a fluid's name: " + ", ".join(f"{d.code} {d.name!r}" for d in FLUIDS))
            value = float(code)
        super()._check(f, value)

    def _check_consistency(self) -> None:
        if self.fluid != int(self.fluid):
            from .fluids import FLUIDS

            self._fail("fluid", "must be a whole code: 0 none, " + ", ".join(
                f"{d.code} {d.name}" for d in FLUIDS))
        if not self.active:
            return
        from .fluids import fluid_data

        d = fluid_data(int(self.fluid))
        lo, hi = d.t_range
        lo, hi = lo - OIL_T_MARGIN, hi + OIL_T_MARGIN
        for name in ("temperature", "t_ref"):
            t = getattr(self, name)
            if not lo <= t <= hi:
                self._fail(name, f"is outside the data of {d.name} widened by {OIL_T_MARGIN:g} K "
                                 f"({lo:.6g} to {hi:.6g} K, {lo - 273.15:.4g} to "
                                 f"{hi - 273.15:.4g} degC): its viscosity law is fitted there and "
                                 "is not extrapolated further")

    @property
    def active(self) -> bool:
        """A named fluid is chosen: fluid.rho, fluid.mu and fluid.beta follow from it."""
        return self.fluid != 0.0


@dataclass(frozen=True)
class Coil(Component):
    """Torque-motor coil and its voltage amplifier with a current loop (off by default).

    L·di/dt = v − R(T)·i with R(T) = R20·(1 + α·(T − 20 °C)); the amplifier drives
    v = clip(Ka·(k_ref·i_c − i), ±v_max), i_c the controller's current command. Ka is designed
    for the loop's bandwidth at 20 °C, (R20 + Ka)/L = 2π·bandwidth, and k_ref = (R20 + Ka)/Ka
    makes its static gain 1 there: the loop is then the first-order lag 1/(1 + s/(2π·bandwidth)).
    A hotter coil lowers the static gain to (R20 + Ka)/(R + Ka).
    """

    section: ClassVar[str] = "coil"
    on: bool = param(False, "-", None, "default",
                     "the coil's electrics and the amplifier: off, the EHSV sees the commanded "
                     "current at once (the paper)")
    r20: float = param(80.0, "Ohm", "(0, 1e5]", "default", "coil resistance at 20 degC")
    inductance: float = param(0.25, "H", "(0, 100]", "default", "coil inductance")
    alpha: float = param(3.93e-3, "1/K", "[0, 0.01]", "std",
                         "temperature coefficient of the coil's resistance (copper 3.93e-3)")
    temperature: float = param(293.15, "K", "[200, 500]", "default",
                               "coil temperature (e.g. \"100 degC\")")
    bandwidth: float = param(1000.0, "Hz", "(0, 1e6]", "default",
                             "design bandwidth of the current loop at 20 degC (sets the gain Ka)")
    v_max: float = param(15.0, "V", "(0, 1e4]", "default", "amplifier voltage saturation")

    def _check_consistency(self) -> None:
        if self.on and not self.ka > 0.0:
            self._fail("bandwidth", f"gives an amplifier gain Ka = 2π·bandwidth·L − R20 = "
                                    f"{self.ka:.4g} V/A <= 0: the coil alone, R20/(2π L) = "
                                    f"{self.r20 / (2 * math.pi * self.inductance):.4g} Hz, is "
                                    "faster; raise coil.bandwidth above it")

    @property
    def resistance(self) -> float:
        """Coil resistance at ``temperature`` [Ohm]."""
        return coil_electrics(self.r20, self.inductance, self.alpha, self.temperature,
                              self.bandwidth)[0]

    @property
    def ka(self) -> float:
        """Current-loop gain of the amplifier [V/A]: (R20 + Ka)/L = 2π·bandwidth."""
        return coil_electrics(self.r20, self.inductance, self.alpha, self.temperature,
                              self.bandwidth)[1]

    @property
    def k_ref(self) -> float:
        """Reference scaling of the amplifier [-]: static gain 1 at 20 °C."""
        return coil_electrics(self.r20, self.inductance, self.alpha, self.temperature,
                              self.bandwidth)[2]


def coil_electrics(r20: float, inductance: float, alpha: float, temperature: float,
                   bandwidth: float) -> tuple[float, float, float]:
    """(R [Ohm], Ka [V/A], k_ref [-]) of a coil table's values: the resistance at
    ``temperature`` [K], the amplifier gain with (R20 + Ka)/L = 2π·bandwidth and the reference
    scaling (R20 + Ka)/Ka. Plain floats (the native export compiles it)."""
    r = r20 * (1.0 + alpha * (temperature - 293.15))
    ka = 2.0 * math.pi * bandwidth * inductance - r20
    return r, ka, (r20 + ka) / ka


DEFAULT_COMPONENTS: tuple[type[Component], ...] = (
    Fluid, Supply, HFGeometry, SimplifiedGains, EHSV, Controller, Jack, Numerics, Oil, Coil, Line,
)


def where_is(key: str, section: str = "") -> str:
    """A hint for a misplaced or misspelt parameter ``key`` (``""`` if none comes to mind)."""
    import difflib

    homes = [c.section for c in DEFAULT_COMPONENTS
             if c.section != section and key in {f.name for f in dataclasses.fields(c)}]
    if homes:
        return f"{key} belongs to [{'] or ['.join(homes)}]"
    own = [f.name for c in DEFAULT_COMPONENTS if c.section == section
           for f in dataclasses.fields(c)]
    close = difflib.get_close_matches(key, own, n=1, cutoff=0.6)
    return f"did you mean {section}.{close[0]}?" if close else ""


def parameter_rows(components: tuple[Component, ...] | None = None,
                   provenance: dict[str, str] | None = None) -> list[dict[str, Any]]:
    """Rows (section, name, value, unit, bounds, tag, description) for docs and the CLI.

    ``provenance`` overrides the table's tag per ``section.name`` (e.g. ``datasheet``).
    """
    comps = components or tuple(c() for c in DEFAULT_COMPONENTS)
    prov = provenance or {}
    rows = []
    for c in comps:
        for f in dataclasses.fields(c):
            m = f.metadata
            name = f"{c.section}.{f.name}"
            rows.append({
                "name": name,
                "value": getattr(c, f.name),
                "unit": m["unit"],
                "bounds": str(m["bounds"]) if m["bounds"] else "true/false",
                "tag": f"[{prov.get(name, m['tag'])}]",
                "description": m["doc"],
            })
    return rows
