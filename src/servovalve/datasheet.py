"""A valve from its data sheet: rated flow, leakage, bandwidth, hysteresis, threshold, bias.

A servovalve data sheet states what the standard tests measure (SAE ARP490, ISO 10770-1), not the
spool geometry the models need. This module turns the one into the other (docs/datasheet.md):

* ``rated_flow`` at ``rated_dp`` (total valve drop, load Δp = 0, rated spool opening) -> the port
  width ``hf.w``, solving the HF edge law numerically (it has a laminar-turbulent transition, so
  the turbulent closed form Cd·w·xSmax·sqrt(Δp/ρ) is only its limit);
* ``null_leakage`` (supply to return, control ports blocked, null peak, at the scenario's supply
  ``supply.psr_nom``, the cross-port leak ``hf.clk`` included) or ``pressure_gain`` (dP12/di at
  null [Pa/A]) -> the radial clearance ``hf.c_r`` (solved together with ``hf.w``, since both
  flows depend on both); a stated ``null_leakage`` also rates the valve's leak,
  ``hf.clk_rated`` = ``hf.clk``: every model with a leakage path reads the figure with it (the
  simplified models' ``gains.ql``), and a later ``hf.clk`` (a leakage fault) leaks beyond it;
* ``f_90deg`` (and optionally ``f_3db``, ``damping``) -> the EHSV frequencies;
* ``hysteresis``, ``threshold`` [% rated current] -> ``ehsv.hysteresis``, ``ehsv.threshold``;
* ``null_bias`` [% rated current] -> ``ehsv.xs_bias``; ``rated_current`` -> ``ehsv.imax``;
  ``lap`` -> the four laps.

Every simplified model's gains then follow from the derived HF geometry as for any valve
(:meth:`~servovalve.valves.valve.Valve.from_hf`). Missing fields keep the scenario's values; a
single stated frequency scales the EHSV's torque motor and spool together. A sheet that asks for
an impossible valve names the field, its value and unit and the reachable range; conflicting
fields are named together. The sheet is checked against itself and against what a servovalve can
be (loop width against the rated flow, null bias against the spool's travel, null leakage against
the rated flow, f_3db against f_90deg, and the derived valve against every stated figure):
refused with every field named, or warned (:class:`~servovalve.params.InputWarning`) where
possible but unusual; the bounds and their physics are in docs/datasheet.md, "Checks". Derived
parameters carry the provenance tag ``datasheet`` (``servovalve params --datasheet FILE`` shows
them).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .io import read_toml
from .params import EHSV, Fluid, HFGeometry, InputWarning, ParameterError, Supply

__all__ = ["DataSheet", "Derived", "derive", "load_datasheet", "source_fields", "rated_flow",
           "null_leakage", "pressure_gain", "f_90deg", "f_3db", "DATASHEET_FIELDS",
           "CONSISTENCY_RTOL", "FREQ_RTOL", "HYSTERESIS_MAX", "HYSTERESIS_WARN",
           "THRESHOLD_WARN", "LEAKAGE_MAX", "LEAKAGE_WARN", "ZETA_EQ_LOW", "ZETA_EQ_HIGH",
           "ZETA_EQ_MAX", "ratio_of_damping"]

#: name -> (unit, allowed range, meaning). Units as everywhere: SI numbers or quantity strings.
DATASHEET_FIELDS: dict[str, tuple[str, str, str]] = {
    "rated_current": ("A", "[1e-4, 10]", "rated current (-> ehsv.imax)"),
    "rated_flow": ("m^3/s", "(0, 0.1]", "no-load flow at rated current and rated_dp"),
    "rated_dp": ("Pa", "(0, 1e9]", "total valve drop of rated_flow (default 7e6 Pa = 70 bar)"),
    "null_leakage": ("m^3/s", "(0, 0.01]",
                     "internal leakage, supply to return, ports blocked, null peak, at "
                     "supply.psr_nom"),
    "f_90deg": ("Hz", "(0, 1e5]", "frequency of -90 deg phase (spool position / current)"),
    "f_3db": ("Hz", "(0, 1e5]", "frequency of -3 dB amplitude ratio"),
    "damping": ("-", "(0, 10]", "damping ratio (order 3: torque motor; order 2: the low-pass)"),
    "hysteresis": ("%", "[0, 50]", "hysteresis loop width, % rated current"),
    "threshold": ("%", "[0, 50]", "threshold, % rated current"),
    "null_bias": ("%", "[-50, 50]", "current for zero flow, % rated current"),
    "pressure_gain": ("Pa/A", "(0, 1e20]", "dP12/di at null, ports blocked, at supply.psr_nom"),
    "lap": ("m", "[-1e-4, 1e-4]", "lap of all four metering edges (> 0 overlap)"),
}
RATED_DP_DEFAULT = 7e6  # [Pa] 70 bar total valve drop, the standard's rating condition
#: Relative agreement two redundant fields must show (pressure_gain with null_leakage): the
#: rounding of a data sheet's figures.
CONSISTENCY_RTOL = 0.05

# ---- what a sheet may state (docs/datasheet.md, "Checks": the physics of each bound) ----------
#: Agreement [-] of the derived valve's −90° / −3 dB frequencies with the sheet's (the solves
#: reach 1e-10; a miss beyond this is a sheet the EHSV cannot represent, refused).
FREQ_RTOL = 0.01
#: Loop width (hysteresis, threshold included) [% rated current] above which a sheet is refused:
#: at the apex of the standard's slow cycle the plays lag the current by half the loop, so the
#: stand reads the rated flow loop/2 % below the opening it is stated for; beyond
#: 200·CONSISTENCY_RTOL the sheet's own rated flow is off by more than its rounding.
HYSTERESIS_MAX = 200.0 * CONSISTENCY_RTOL
#: Loop width [%] above which a sheet warns (the rated flow reads > 2.5 % low; servovalve sheets
#: state a few per cent at most).
HYSTERESIS_WARN = 5.0
#: Threshold [% rated current] above which a sheet warns (a servovalve's is a fraction of 1 %;
#: its refusal is the loop's: the threshold is part of the loop).
THRESHOLD_WARN = 2.0
#: Null leakage over the rated flow at the leakage's supply, λ = Q_L / (Q_R·sqrt(psr_nom/Δp_R))
#: [-]: the null leakage crosses two supply and two return edges, the rated flow one of each, so
#: λ ≈ 2·c/x_R with c the edges' effective opening at null, and the valve is "open" (both edges
#: of a port passing flow) over ±λ/2 of rated current. Refused above LEAKAGE_MAX (an open-centre
#: valve over ±25 % of its current, not a critical-centre servovalve), warned above
#: LEAKAGE_WARN (±5 %).
LEAKAGE_MAX = 0.5
LEAKAGE_WARN = 0.1
#: The ratio f_3db/f_90deg is that of a 2nd-order response of damping ζ_eq
#: (:func:`ratio_of_damping`). Warned outside [ZETA_EQ_LOW, ZETA_EQ_HIGH] (a resonance peak
#: above +4.8 dB; or a response dominated by one real pole), refused above ZETA_EQ_MAX: two real
#: poles more than (ζ + sqrt(ζ² − 1))² ≈ 14 apart, a first-order lag at f_3db whose −90° point is
#: the far pole's, so the two figures do not describe one spool loop.
ZETA_EQ_LOW = 0.3
ZETA_EQ_HIGH = 1.2
ZETA_EQ_MAX = 2.0


def ratio_of_damping(zeta: float) -> float:
    """f_3db/f_90deg [-] of the 2nd-order response ωn²/(s² + 2ζωn s + ωn²) (its −90° is ωn):
    r² solves u² + (4ζ² − 2)u − 1 = 0 (from |H(jrωn)|² = 1/2)."""
    b = 4.0 * zeta * zeta - 2.0
    return math.sqrt(0.5 * (-b + math.sqrt(b * b + 4.0)))


@dataclass(frozen=True)
class DataSheet:
    """The fields of a data sheet (``None``: not stated, the scenario's value is kept).

    Build with :meth:`from_dict` (units as in scenario files: ``rated_flow = "10 L/min"``).
    """

    rated_current: float | None = None
    rated_flow: float | None = None
    rated_dp: float | None = None
    null_leakage: float | None = None
    f_90deg: float | None = None
    f_3db: float | None = None
    damping: float | None = None
    hysteresis: float | None = None
    threshold: float | None = None
    null_bias: float | None = None
    pressure_gain: float | None = None
    lap: float | None = None

    def __post_init__(self) -> None:
        from .params import Bounds
        from .units import parse_quantity

        for name, (unit, bounds, _doc) in DATASHEET_FIELDS.items():
            v = getattr(self, name)
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, int | float | str):
                raise ParameterError(f"datasheet.{name} = {v!r} must be a number in {unit} or "
                                     "a quantity string")
            x = parse_quantity(v, unit, f"datasheet.{name}")
            b = Bounds.parse(bounds)
            if not (math.isfinite(x) and b.contains(x)):
                raise ParameterError(f"datasheet.{name} = {x:g} {unit} is out of range {b} "
                                     f"{unit}")
            object.__setattr__(self, name, float(x))
        if self.rated_dp is not None and self.rated_flow is None:
            raise ParameterError("datasheet.rated_dp is given without datasheet.rated_flow: "
                                 "the drop only qualifies a rated flow")

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> DataSheet:
        """From a mapping (a ``[datasheet]`` table); unknown keys are an error naming them."""
        if not isinstance(values, dict):
            raise ParameterError(f"[datasheet] must be a table, got {type(values).__name__}")
        unknown = sorted(set(values) - set(DATASHEET_FIELDS))
        if unknown:
            raise ParameterError(f"unknown data-sheet field(s) datasheet."
                                 f"{', datasheet.'.join(unknown)}; known: "
                                 f"{', '.join(DATASHEET_FIELDS)}")
        return cls(**values)

    def given(self) -> dict[str, float]:
        """The stated fields."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


def load_datasheet(path: str | Path) -> DataSheet:
    """Read a data-sheet TOML file: the fields at top level or under ``[datasheet]``."""
    p = Path(path)
    data = read_toml(p, "data-sheet")
    if "datasheet" in data:
        extra = sorted(set(data) - {"datasheet"})
        if extra:
            raise ParameterError(f"{p}: a data-sheet file holds its fields under [datasheet] "
                                 f"or at top level, not both (also found {', '.join(extra)})")
        data = data["datasheet"]
    try:
        return DataSheet.from_dict(data)
    except ParameterError as exc:
        raise type(exc)(f"{p}: {exc}") from None


# --------------------------------------------------------------------------------------------
# What the HF valve and the EHSV give (the forward quantities)
# --------------------------------------------------------------------------------------------


def _args(geometry: HFGeometry, fluid: Fluid, w: float | None = None,
          c_r: float | None = None) -> tuple:
    from .valves.hf import hf_args

    a = list(hf_args(geometry, fluid))
    if w is not None:
        a[0] = float(w)
    if c_r is not None:
        a[1] = float(c_r)
    return tuple(a)


def _rated_flow_args(args: tuple, xs: float, dp: float) -> float:
    """No-load flow [m^3/s] at spool ``xs`` with the control ports connected (P1 = P2) and a
    total valve drop ``dp`` (return at 0): the common port pressure solves continuity."""
    from scipy.optimize import brentq

    from .valves.hf import port_flows

    def net(p):  # flow into the connected ports from the supply minus to the return
        q_s1, q_1r, q_s2, q_2r = port_flows(xs, p, p, dp, 0.0, args)
        return q_s1 + q_s2 - q_1r - q_2r

    p = brentq(net, 0.0, dp, xtol=1e-12 * dp, rtol=1e-15, maxiter=200)
    q_s1, q_1r, _q_s2, _q_2r = port_flows(xs, p, p, dp, 0.0, args)
    return q_s1 - q_1r


def _null_leakage_args(args: tuple, ps: float, pr: float, xs_max: float) -> float:
    """Peak of the supply-to-return leakage curve near null [m^3/s], ports blocked."""
    from .valves.hf import blocked_leakage_at, leakage_peak, null_region_span

    return leakage_peak(lambda x: blocked_leakage_at(args, x, ps, pr),
                        min(xs_max, null_region_span(args)))


def rated_flow(geometry: HFGeometry, fluid: Fluid, ehsv: EHSV,
               rated_dp: float = RATED_DP_DEFAULT) -> float:
    """Rated (no-load) flow of the HF valve [m^3/s]: spool at its rated opening
    xSmax·tm_gain, control ports connected (load Δp = 0), total valve drop ``rated_dp`` [Pa],
    computed with the HF edge law (laminar-turbulent transition included)."""
    xs = min(ehsv.xs_max * ehsv.tm_gain, ehsv.xs_stop)
    return _rated_flow_args(_args(geometry, fluid), xs, float(rated_dp))


def null_leakage(geometry: HFGeometry, fluid: Fluid, supply: Supply, ehsv: EHSV) -> float:
    """Internal leakage of the HF valve [m^3/s]: supply-to-return flow with the control ports
    blocked, the peak of the curve near null, at ``supply.psr_nom``."""
    return _null_leakage_args(_args(geometry, fluid), supply.pr + supply.psr_nom, supply.pr,
                              ehsv.xs_max)


def pressure_gain(geometry: HFGeometry, fluid: Fluid, supply: Supply, ehsv: EHSV) -> float:
    """Null pressure gain per current dP12/di [Pa/A] (ports blocked, at ``supply.psr_nom``):
    the HF null gain dP12/dxS times the EHSV's static gain xSmax·tm_gain/imax."""
    from .valves.hf import null_pressure_gain

    return null_pressure_gain(geometry, fluid, supply) * ehsv.xs_max * ehsv.tm_gain / ehsv.imax


def f_90deg(e: EHSV) -> float:
    """Frequency [Hz] at which the EHSV's small-signal phase first crosses −90°, found
    numerically on its transfer function (independent of the closed form)."""
    import numpy as np
    from scipy.optimize import brentq

    from .bench.ehsv import ehsv_transfer

    f = np.logspace(-2, 6, 801)
    ph = np.unwrap(np.angle(ehsv_transfer(e, f)))
    k = int(np.argmax(ph < -math.pi / 2))
    # the phase lies in (−180°, 0°) up to the crossing: no wrap inside the bracket
    return brentq(lambda x: float(np.angle(complex(ehsv_transfer(e, x)))) + math.pi / 2,
                  f[k - 1], f[k], xtol=1e-12 * f[k], rtol=1e-15)


def f_3db(e: EHSV) -> float:
    """Frequency [Hz] at which the EHSV's small-signal amplitude ratio falls through −3 dB for
    the last time (numerically, on its transfer function)."""
    import numpy as np
    from scipy.optimize import brentq

    from .bench.ehsv import ehsv_transfer

    f = np.logspace(-2, 6, 801)
    g = np.abs(ehsv_transfer(e, f)) - 1 / math.sqrt(2)
    above = np.nonzero(g > 0)[0]
    k = int(above[-1])
    return brentq(lambda x: abs(complex(ehsv_transfer(e, x))) - 1 / math.sqrt(2), f[k], f[k + 1],
                  xtol=1e-12 * f[k])


#: which sheet fields derive which parameters (for messages)
_SOURCES = {
    "ehsv.imax": ("rated_current",), "ehsv.threshold": ("threshold",),
    "ehsv.hysteresis": ("hysteresis", "threshold"), "ehsv.xs_bias": ("null_bias",),
    "hf.lap_s1": ("lap",), "hf.lap_1r": ("lap",), "hf.lap_s2": ("lap",), "hf.lap_2r": ("lap",),
    "hf.w": ("rated_flow", "rated_dp"), "hf.c_r": ("null_leakage", "pressure_gain"),
    "hf.clk_rated": ("null_leakage",),
    "ehsv.w_sp": ("f_90deg", "f_3db"), "ehsv.w_tm": ("f_90deg", "f_3db"),
    "ehsv.zeta_tm": ("damping",), "ehsv.w_2nd": ("f_90deg", "f_3db"),
    "ehsv.zeta_2nd": ("damping", "f_3db"),
}


def source_fields(sheet: DataSheet, params) -> list[str]:
    """The stated sheet fields (``datasheet.name``) that derive the parameters ``params``."""
    given = sheet.given()
    out: list[str] = []
    for p in params:
        for f in _SOURCES.get(p, ()):
            if f in given and f"datasheet.{f}" not in out:
                out.append(f"datasheet.{f}")
    return out


# --------------------------------------------------------------------------------------------
# The derivation (the inverse problem)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Derived:
    """A data sheet turned into tables: the new HF geometry and EHSV, the names of the derived
    parameters (``section.name``) and what the derived valve gives for each stated field."""

    hf: HFGeometry
    ehsv: EHSV
    derived: tuple[str, ...]
    achieved: dict[str, float]


def _bounds(table: type, name: str) -> tuple[float, float]:
    f = {x.name: x for x in dataclasses.fields(table)}[name]
    b = f.metadata["bounds"]
    return b.lo, b.hi


def _solve_log(fun, target: float, lo: float, hi: float, field_name: str, value: float,
               unit: str, param: str, punit: str, rtol: float = 1e-12,
               guess: float | None = None) -> float:
    """x in [lo, hi] (log scale) with fun(x) = target, fun monotone; a clear error when the
    target is outside fun's range over the parameter's bounds.

    With ``guess`` the bracket grows from [guess/4, guess·4] by factors of 4 until it holds
    the target, reaching the bounds only when it must: a valve at a bound (a clearance of one
    molecule) is where the static solution is stiffest, and a sheet's valve is rarely there.
    """
    from scipy.optimize import brentq

    f_lo = f_hi = None
    if guess is not None and lo < guess < hi:
        a_x, b_x = max(lo, guess / 4.0), min(hi, guess * 4.0)
        f_a, f_b = fun(a_x), fun(b_x)
        while not min(f_a, f_b) <= target <= max(f_a, f_b):
            # fun is monotone: the target lies beyond the end whose value is nearer to it
            below_a = (target < f_a) == (f_a < f_b)
            if below_a and a_x > lo:
                b_x, f_b = a_x, f_a
                a_x = max(lo, a_x / 4.0)
                f_a = fun(a_x)
            elif not below_a and b_x < hi:
                a_x, f_a = b_x, f_b
                b_x = min(hi, b_x * 4.0)
                f_b = fun(b_x)
            else:  # that side is at its bound: out of reach (the error below needs both ends)
                break
        if a_x == lo:
            f_lo = f_a
        if b_x == hi:
            f_hi = f_b
        if min(f_a, f_b) <= target <= max(f_a, f_b):
            lo, hi, f_lo, f_hi = a_x, b_x, f_a, f_b
    f_lo = fun(lo) if f_lo is None else f_lo
    f_hi = fun(hi) if f_hi is None else f_hi
    a, b = min(f_lo, f_hi), max(f_lo, f_hi)
    if not a <= target <= b:
        raise ParameterError(
            f"datasheet.{field_name} = {value:g} {unit} cannot be reached: it needs {param} "
            f"outside its range [{lo:g}, {hi:g}] {punit}; with the rest of this valve the "
            f"reachable {field_name} is [{a:.4g}, {b:.4g}] {unit}")
    def clip(u: float) -> float:  # exp(log(x)) may round just outside the bounds
        return min(max(math.exp(u), lo), hi)

    u = brentq(lambda u: fun(clip(u)) / target - 1.0, math.log(lo), math.log(hi), xtol=rtol,
               rtol=1e-15, maxiter=300)
    return clip(u)


def derive(sheet: DataSheet, geometry: HFGeometry | None = None, fluid: Fluid | None = None,
           supply: Supply | None = None, ehsv: EHSV | None = None, *,
           fixed: frozenset[str] | set[str] = frozenset(),
           torque_motor_given: bool = False) -> Derived:
    """Derive the HF geometry and the EHSV from a data sheet, starting from the given tables.

    The sheet is first checked against itself and against what a servovalve can be (loop width
    against the rated flow, null leakage against the rated flow, f_3db against f_90deg; the
    bounds and their physics are in docs/datasheet.md, "Checks"); after the derivation every
    stated figure is computed back from the derived valve and compared with the sheet.

    Parameters
    ----------
    sheet : DataSheet
        The stated fields; the others keep the values of the tables below.
    geometry, fluid, supply, ehsv : optional
        The valve before the sheet (defaults: the parameter-table defaults). The discharge
        coefficient, fluid, supply and the EHSV's design (the ratio of its torque-motor and
        spool frequencies, its damping unless ``damping`` is stated) are kept.
    fixed : set of str, optional
        Parameters (``section.name``) written after the sheet, which keep their value: a stated
        figure they serve is then no longer met, with an :class:`InputWarning` saying by how much.
    torque_motor_given : bool
        ``ehsv.w_tm`` is the user's: a single frequency (``f_90deg`` or ``f_3db`` alone) sets
        ``ehsv.w_sp`` only, instead of scaling the EHSV's torque-motor and spool frequencies
        together.

    Returns
    -------
    Derived

    Raises
    ------
    ParameterError
        A value that no valve within the parameter ranges can give (names the field, value,
        unit and the reachable range), conflicting fields, or figures no servovalve shows
        together (names every field and its value).

    Warns
    -----
    InputWarning
        Figures a servovalve rarely shows (naming the fields and what the stand will read).
    """
    geo = geometry or HFGeometry()
    fl = fluid or Fluid()
    sup = supply or Supply()
    e = ehsv or EHSV()
    s = sheet
    fixed = frozenset(fixed)
    derived: list[str] = []
    ech: dict[str, float] = {}
    hch: dict[str, float] = {}
    dp = s.rated_dp if s.rated_dp is not None else RATED_DP_DEFAULT
    _check_frequencies(s, e)

    # ---- electrical side and the static EHSV ----------------------------------------------
    def take(name: str, value: float) -> None:
        if f"ehsv.{name}" not in fixed:
            ech[name] = value
            derived.append(f"ehsv.{name}")

    if s.rated_current is not None:
        take("imax", s.rated_current)
    if s.threshold is not None or s.hysteresis is not None:
        thr = s.threshold if s.threshold is not None else e.threshold
        if s.threshold is not None:
            take("threshold", thr)
        if s.hysteresis is not None:
            # the loop a slow cycle shows holds the threshold's dead band as well
            own = s.hysteresis - thr
            if own < -1e-12:
                raise ParameterError(
                    f"datasheet.hysteresis = {s.hysteresis:g} % is below the threshold "
                    f"({'datasheet.threshold' if s.threshold is not None else 'ehsv.threshold'}"
                    f" = {thr:g} %): the hysteresis loop of a slow cycle includes the "
                    "threshold's dead band, so hysteresis >= threshold")
            take("hysteresis", max(own, 0.0))
    if s.null_bias is not None:
        # zero flow (xS = 0) at i0 = null_bias·imax/100: u = tm_gain·i0/imax + xs_bias/xs_max = 0
        take("xs_bias", -s.null_bias / 100.0 * e.xs_max * e.tm_gain)
    e = e.replace(**ech) if ech else e
    _check_plays(s, e, dp)
    _check_bias(s, e)

    # ---- metering geometry --------------------------------------------------------------
    if s.lap is not None:
        for k in ("lap_s1", "lap_1r", "lap_s2", "lap_2r"):
            if f"hf.{k}" not in fixed:
                hch[k] = s.lap
                derived.append(f"hf.{k}")
        geo = geo.replace(**hch) if hch else geo
    xs_r = min(e.xs_max * e.tm_gain, e.xs_stop)
    ps, pr = sup.pr + sup.psr_nom, sup.pr
    w_lo, w_hi = _bounds(HFGeometry, "w")
    c_lo, c_hi = _bounds(HFGeometry, "c_r")
    solve_w = s.rated_flow is not None and "hf.w" not in fixed

    def w_for(c_r: float) -> float:
        if not solve_w:
            return geo.w
        return _solve_log(lambda w: _rated_flow_args(_args(geo, fl, w, c_r), xs_r, dp),
                          s.rated_flow, w_lo, w_hi, "rated_flow", s.rated_flow, "m^3/s",
                          "hf.w", "m")

    e_tmp = e
    clear_field = None
    if "hf.c_r" in fixed:
        c_r = geo.c_r
    elif s.null_leakage is not None:
        clear_field = "null_leakage"
        c_r = _solve_log(
            lambda c: _null_leakage_args(_args(geo, fl, w_for(c), c), ps, pr, e.xs_max),
            s.null_leakage, c_lo, c_hi, "null_leakage", s.null_leakage, "m^3/s", "hf.c_r", "m",
            rtol=1e-10, guess=geo.c_r)
    elif s.pressure_gain is not None:
        clear_field = "pressure_gain"

        def pg(c):
            g = geo.replace(w=w_for(c), c_r=c)
            return pressure_gain(g, fl, sup, e_tmp)

        c_r = _solve_log(pg, s.pressure_gain, 1e-8, c_hi, "pressure_gain", s.pressure_gain,
                         "Pa/A", "hf.c_r", "m", rtol=1e-10, guess=geo.c_r)
    else:
        c_r = geo.c_r
    w = w_for(c_r)
    geo = geo.replace(w=w, c_r=c_r)
    if solve_w:
        derived.append("hf.w")
    if clear_field is not None:
        derived.append("hf.c_r")
    if s.null_leakage is not None and "hf.clk_rated" not in fixed:
        # the sheet's figure is the reading of this valve with its present leak: the rating
        # the simplified models' null leakage is read at (a later hf.clk leaks beyond it)
        geo = geo.replace(clk_rated=geo.clk)
        derived.append("hf.clk_rated")
    achieved: dict[str, float] = {}
    if s.rated_flow is not None:
        achieved["rated_flow"] = rated_flow(geo, fl, e, dp)
    if s.null_leakage is not None or s.pressure_gain is not None:
        achieved["null_leakage"] = null_leakage(geo, fl, sup, e)
        achieved["pressure_gain"] = pressure_gain(geo, fl, sup, e)
    if s.null_leakage is not None and s.pressure_gain is not None:
        got = achieved["pressure_gain"]
        if abs(got / s.pressure_gain - 1.0) > CONSISTENCY_RTOL:
            raise ParameterError(
                f"datasheet.null_leakage and datasheet.pressure_gain conflict: both set the "
                f"radial clearance; null_leakage = {s.null_leakage:g} m^3/s gives hf.c_r = "
                f"{c_r:.4g} m and a pressure gain of {got:.4g} Pa/A, not the stated "
                f"{s.pressure_gain:g} Pa/A (more than {CONSISTENCY_RTOL:.0%} apart); state one "
                "of them")
    if s.null_leakage is not None:
        _check_leakage(s, s.null_leakage, geo, fl, sup, e, dp, "datasheet.null_leakage")
    elif s.pressure_gain is not None:
        _check_leakage(s, achieved["null_leakage"], geo, fl, sup, e, dp,
                       "datasheet.pressure_gain (the null leakage it implies)")

    # ---- dynamics -----------------------------------------------------------------------
    e = _dynamics(s, e, derived, fixed, torque_motor_given)
    if s.f_90deg is not None:
        achieved["f_90deg"] = f_90deg(e)
    if s.f_3db is not None:
        achieved["f_3db"] = f_3db(e)
    d = Derived(geo, e, tuple(derived), achieved)
    _check_achieved(s, d, fixed)
    _check_bandwidth(s, e)
    return d


# --------------------------------------------------------------------------------------------
# The checks (docs/datasheet.md, "Checks")
# --------------------------------------------------------------------------------------------


def _warn(msg: str) -> None:
    # stacklevel: past derive and its callers inside the package (Valve, Scenario)
    warnings.warn(msg, InputWarning, stacklevel=4)


def _check_frequencies(s: DataSheet, e: EHSV) -> None:
    """f_3db against f_90deg, both stated: the damping ζ_eq of the 2nd-order response with the
    same ratio must be one a servovalve's spool loop has."""
    if s.f_90deg is None or s.f_3db is None:
        return
    r = s.f_3db / s.f_90deg
    r_min = ratio_of_damping(ZETA_EQ_MAX)
    pair = f"datasheet.f_3db = {s.f_3db:g} Hz and datasheet.f_90deg = {s.f_90deg:g} Hz"
    if r < r_min:
        raise ParameterError(
            f"{pair} contradict each other: f_3db/f_90deg = {r:.3g} is below {r_min:.3g}, the "
            f"ratio of a response whose equivalent damping exceeds {ZETA_EQ_MAX:g}; the spool "
            "would be a first-order lag at f_3db and its -90 deg a far, faster stage's: the "
            f"amplitude at f_90deg would be about {20 * math.log10(r):.0f} dB. Check which "
            "figure the sheet states (-90 deg at which amplitude, -3 dB of which output)")
    lo, hi = ratio_of_damping(ZETA_EQ_HIGH), ratio_of_damping(ZETA_EQ_LOW)
    if not lo <= r <= hi:
        what = (f"a resonance peak above {_peak_db(ZETA_EQ_LOW):.1f} dB" if r > hi else
                "a response dominated by one real pole (a first-order lag)")
        _warn(f"{pair}: f_3db/f_90deg = {r:.3g} is outside [{lo:.3g}, {hi:.3g}] (equivalent "
              f"damping {ZETA_EQ_LOW:g}-{ZETA_EQ_HIGH:g}); it describes {what}, unusual for "
              "a servovalve")


def _peak_db(zeta: float) -> float:
    """Resonance peak [dB] of a 2nd-order response of damping ζ < 1/sqrt(2)."""
    return -20.0 * math.log10(2.0 * zeta * math.sqrt(1.0 - zeta * zeta))


def _check_plays(s: DataSheet, e: EHSV, dp: float) -> None:
    """The loop (hysteresis + threshold of the EHSV) against the rated flow it makes the stand
    read, and the threshold against a servovalve's."""
    if s.hysteresis is None and s.threshold is None:
        return
    loop = e.hysteresis + e.threshold
    names = [f"datasheet.{n} = {getattr(s, n):g} %" for n in ("hysteresis", "threshold")
             if getattr(s, n) is not None]
    if s.hysteresis is None:
        names.append(f"ehsv.hysteresis = {e.hysteresis:g} %")
    flow = ""
    if s.rated_flow is not None:
        flow = (f"; datasheet.rated_flow = {s.rated_flow:g} m^3/s would read "
                f"{s.rated_flow * (1 - loop / 200):.4g} m^3/s at the stand")
    if loop > HYSTERESIS_MAX:
        raise ParameterError(
            f"{', '.join(names)}: the loop of a slow cycle, {loop:g} % of rated current, is "
            f"beyond {HYSTERESIS_MAX:g} %: at the cycle's apex the plays lag the current by "
            f"half the loop, so the rated flow the sheet states at rated current would read "
            f"{loop / 2:g} % low (more than the {CONSISTENCY_RTOL:.0%} a sheet's figures "
            f"agree to){flow}")
    if loop > HYSTERESIS_WARN:
        _warn(f"{', '.join(names)}: a loop of {loop:g} % of rated current is beyond "
              f"{HYSTERESIS_WARN:g} %, unusual for a servovalve; the stand reads the rated flow "
              f"{loop / 2:g} % below its static value{flow}")
    if e.threshold > THRESHOLD_WARN:
        _warn(f"datasheet.threshold = {e.threshold:g} % of rated current is beyond "
              f"{THRESHOLD_WARN:g} %, unusual for a servovalve (a fraction of 1 %): the spool "
              "stays put for that much current after every reversal")


def _check_bias(s: DataSheet, e: EHSV) -> None:
    """The null bias against the spool's travel: at rated current of the polarity it adds to,
    the spool must not reach its end stop, or that polarity's rated flow is cut."""
    if s.null_bias is None:
        return
    need = (1.0 + abs(s.null_bias) / 100.0) * e.xs_max * e.tm_gain
    if need > e.xs_stop:
        raise ParameterError(
            f"datasheet.null_bias = {s.null_bias:g} % shifts the spool by {abs(s.null_bias):g} % "
            f"of its travel: at rated current it would need {need:.4g} m, beyond its end stop "
            f"ehsv.xs_stop = {e.xs_stop:g} m (ehsv.xs_max = {e.xs_max:g} m), so one polarity "
            "could not reach the rated flow; raise ehsv.xs_stop or check the bias")


def _check_leakage(s: DataSheet, q_l: float, geo: HFGeometry, fl: Fluid, sup: Supply,
                   e: EHSV, dp: float, what: str) -> None:
    """Null leakage against the rated flow at the leakage's supply (LEAKAGE_MAX)."""
    if s.rated_flow is not None:
        q_r = s.rated_flow * math.sqrt(sup.psr_nom / dp)
        ref = (f"datasheet.rated_flow = {s.rated_flow:g} m^3/s at {dp:g} Pa, "
               f"{q_r:.4g} m^3/s at supply.psr_nom = {sup.psr_nom:g} Pa")
    else:
        q_r = rated_flow(geo, fl, e, sup.psr_nom)
        ref = (f"the rated flow of hf.w = {geo.w:g} m (no datasheet.rated_flow), {q_r:.4g} "
               f"m^3/s at supply.psr_nom = {sup.psr_nom:g} Pa")
    lam = q_l / q_r
    msg = (f"{what} = {q_l:g} m^3/s is {lam:.3g} x the rated flow at the same supply ({ref}): "
           f"the valve would pass flow through both edges of a port over +-{50 * lam:.3g} % "
           "of rated current")
    if lam > LEAKAGE_MAX:
        raise ParameterError(f"{msg}, an open-centre valve rather than a servovalve (refused "
                             f"above {LEAKAGE_MAX:g} x); check the leakage's unit and pressure")
    if lam > LEAKAGE_WARN:
        _warn(f"{msg}; above {LEAKAGE_WARN:g} x, unusual for a servovalve")


#: which parameters each stated figure is met through (a later-written one breaks it)
_MET_BY = {
    "rated_flow": ("hf.w",), "null_leakage": ("hf.c_r", "hf.w"),
    "pressure_gain": ("hf.c_r", "hf.w", "ehsv.imax"),
    "f_90deg": ("ehsv.w_tm", "ehsv.w_sp", "ehsv.zeta_tm", "ehsv.w_2nd", "ehsv.zeta_2nd"),
    "f_3db": ("ehsv.w_tm", "ehsv.w_sp", "ehsv.zeta_tm", "ehsv.w_2nd", "ehsv.zeta_2nd"),
}
_UNITS = {"rated_flow": "m^3/s", "null_leakage": "m^3/s", "pressure_gain": "Pa/A",
          "f_90deg": "Hz", "f_3db": "Hz"}


def _check_achieved(s: DataSheet, d: Derived, fixed: frozenset[str]) -> None:
    """Every stated figure computed back from the derived valve, against the sheet."""
    e = d.ehsv
    for name, got in d.achieved.items():
        want = getattr(s, name)
        if want is None:
            continue
        if name == "f_90deg" and s.f_3db is None and not (e.hysteresis == 0.0
                                                          and e.threshold == 0.0
                                                          or e.order == 2.0):
            # met at ±25 % current with the plays, where the stand reads it
            ph = spool_phase(e, want)
            ok = abs(ph + 90.0) <= 90.0 * FREQ_RTOL
            got_txt = f"a phase of {ph:.3g} deg at {want:g} Hz, +-25 % rated current"
        else:
            rtol = FREQ_RTOL if name in ("f_90deg", "f_3db") else CONSISTENCY_RTOL
            ok = abs(got / want - 1.0) <= rtol
            got_txt = f"{got:.5g} {_UNITS[name]}"
        if ok:
            continue
        later = [p for p in _MET_BY[name] if p in fixed]
        msg = (f"datasheet.{name} = {want:g} {_UNITS[name]} is not met by the derived valve, "
               f"which gives {got_txt}")
        if later:
            _warn(f"{msg}: {', '.join(later)} written after the data sheet keeps its value")
        else:
            stated = ", ".join(f"datasheet.{k} = {v:g}" for k, v in s.given().items())
            raise ParameterError(f"{msg}; the sheet's figures cannot all be met by this valve "
                                 f"({stated})")


def _check_bandwidth(s: DataSheet, e: EHSV) -> None:
    """The bandwidth a single stated frequency implies, with the rest of the EHSV kept: warn
    when the derived response is not a servovalve's (the same bound as for a stated pair)."""
    if (s.f_90deg is None) == (s.f_3db is None):
        return
    f90, f3 = f_90deg(e), f_3db(e)
    r = f3 / f90
    lo, hi = ratio_of_damping(ZETA_EQ_HIGH), ratio_of_damping(ZETA_EQ_LOW)
    if lo <= r <= hi:
        return
    given = "f_90deg" if s.f_90deg is not None else "f_3db"
    kept = ("ehsv.w_2nd, ehsv.zeta_2nd" if e.order == 2.0 else
            f"ehsv.w_tm = {e.w_tm:.5g} rad/s, ehsv.zeta_tm = {e.zeta_tm:g}")
    _warn(f"datasheet.{given} = {getattr(s, given):g} Hz with the EHSV's {kept}: the derived "
          f"valve has -90 deg at {f90:.4g} Hz and -3 dB at {f3:.4g} Hz (f_3db/f_90deg = "
          f"{r:.3g}, outside [{lo:.3g}, {hi:.3g}]) and a step reaching 90 % in "
          f"{_t90(e) * 1e3:.3g} ms; the stand will read these. State both frequencies (or "
          "leave the torque motor to the sheet)")


def _t90(e: EHSV) -> float:
    """Time [s] for the spool to reach 90 % of a small current step (the transfer function's
    step response, no plays)."""
    import numpy as np
    from scipy.linalg import expm

    from .bench.ehsv import ehsv_matrices

    a, b = ehsv_matrices(e)
    if e.order == 2.0:
        slow = e.zeta_2nd * e.w_2nd
    else:
        slow = min(abs(p.real) for p in e.poles())
    dt = 1e-3 / slow
    m = np.zeros((4, 4))
    m[:3, :3], m[:3, 3] = a * dt, b * dt
    em = expm(m)
    z = np.zeros(3)
    for k in range(1, 40001):
        z = em[:3, :3] @ z + em[:3, 3]
        if z[2] >= 0.9 * e.xs_max:
            return k * dt
    return math.inf


# --------------------------------------------------------------------------------------------
# The EHSV's frequencies
# --------------------------------------------------------------------------------------------

_FREQ_PARAMS = {"ehsv.w_sp", "ehsv.zeta_tm", "ehsv.w_2nd", "ehsv.zeta_2nd"}


def _dynamics(s: DataSheet, e: EHSV, derived: list[str], fixed: frozenset[str] = frozenset(),
              torque_motor_given: bool = False) -> EHSV:
    """EHSV frequencies from f_90deg / f_3db / damping (module docstring, docs/datasheet.md)."""
    f90, f3, zeta = s.f_90deg, s.f_3db, s.damping
    if f90 is None and f3 is None and zeta is None:
        return e
    if fixed & _FREQ_PARAMS or ("ehsv.w_tm" in fixed and f90 is not None and f3 is not None):
        return e  # a frequency written after the sheet wins (_check_achieved says what it costs)
    if e.order == 2.0:
        return _dynamics_2nd(e, f90, f3, zeta, derived)
    keep_tm = torque_motor_given or "ehsv.w_tm" in fixed
    ch: dict[str, Any] = {}
    if zeta is not None:
        ch["zeta_tm"] = zeta
        derived.append("ehsv.zeta_tm")
    z = zeta if zeta is not None else e.zeta_tm
    plays = e.hysteresis > 0.0 or e.threshold > 0.0
    if f90 is not None and f3 is None:
        om = 2 * math.pi * f90
        if keep_tm:
            # phase −90° where the real part of the denominator vanishes: Ω² = ωTM·ωSP/(2ζTM)
            if not om < e.w_tm:
                raise ParameterError(
                    f"datasheet.f_90deg = {f90:g} Hz cannot be reached with the torque-motor "
                    f"frequency ehsv.w_tm = {e.w_tm:g} rad/s ({e.w_tm / (2 * math.pi):g} Hz): "
                    f"the 3rd-order chain is stable only for f_90deg < w_tm/(2π); reachable "
                    f"f_90deg is (0, {e.w_tm / (2 * math.pi):.6g}) Hz (raise ehsv.w_tm or "
                    "state f_3db too)")
            ch["w_sp"] = 2.0 * z * om * om / e.w_tm
            derived.append("ehsv.w_sp")
        else:
            # the EHSV's design scaled in frequency: ωTM and ωSP by the same factor keep the
            # ratio f_3db/f_90deg (and stability, ωSP < 2ζTM·ωTM) of the scenario's EHSV
            k = om / math.sqrt(e.w_tm * e.w_sp / (2.0 * z))
            ch["w_tm"], ch["w_sp"] = k * e.w_tm, k * e.w_sp
            derived += ["ehsv.w_tm", "ehsv.w_sp"]
        e1 = _replace(e, ch, "f_90deg")
        if plays:
            e1 = _f90_at_amplitude(e1, f90, scale_tm=not keep_tm)
        return e1
    if f90 is None:  # f_3db alone
        e1 = _replace(e, ch, "damping")
        if keep_tm:
            def f3_of(w_sp):
                return f_3db(e1.replace(w_sp=w_sp))

            hi = 2 * z * e1.w_tm * (1 - 1e-6)
            ch["w_sp"] = _solve_log(f3_of, f3, 1e-6 * hi, hi, "f_3db", f3, "Hz", "ehsv.w_sp",
                                    "rad/s", rtol=1e-10)
            derived.append("ehsv.w_sp")
        else:
            k = f3 / f_3db(e1)  # the amplitude ratio scales with frequency: exact
            ch["w_tm"], ch["w_sp"] = k * e1.w_tm, k * e1.w_sp
            derived += ["ehsv.w_tm", "ehsv.w_sp"]
        return _replace(e, ch, "f_3db")
    # f_90deg and f_3db: ωTM and ωSP (ζTM kept or stated); ωSP = 2ζΩ²/ωTM keeps the −90° point
    om = 2 * math.pi * f90

    def f3_of_tm(w_tm):
        return f_3db(e.replace(w_tm=w_tm, zeta_tm=z, w_sp=2 * z * om * om / w_tm))

    w_hi = min(om * 1e4, _bounds(EHSV, "w_tm")[1])
    if not om * (1 + 1e-6) < w_hi:
        raise ParameterError(f"datasheet.f_90deg = {f90:g} Hz is beyond a 3rd-order EHSV "
                             f"whose ehsv.w_tm is at most {w_hi:g} rad/s")
    w_tm = _solve_log(f3_of_tm, f3, om * (1 + 1e-6), w_hi, "f_3db", f3, "Hz",
                      "ehsv.w_tm (for this f_90deg and damping)", "rad/s", rtol=1e-10)
    ch["w_tm"] = w_tm
    ch["w_sp"] = 2 * z * om * om / w_tm
    derived += ["ehsv.w_tm", "ehsv.w_sp"]
    return _replace(e, ch, "f_90deg, f_3db")


#: Current amplitude at which a data sheet's −90° frequency is read [fraction of rated current]
#: (the usual catalogue condition: ±25 %, ISO 10770-1 frequency response; ±100 % is the other).
F90_AMPLITUDE = 0.25


def spool_phase(e: EHSV, f: float, amplitude: float = F90_AMPLITUDE) -> float:
    """Phase [deg] of the spool's fundamental against a sine current of ``amplitude`` × rated
    current at ``f`` [Hz], from the bench's compiled EHSV step (so hysteresis and threshold act
    as on the bench and the rig): 400 samples per period, the first 4 of 12 periods discarded."""
    import numpy as np

    from .bench.ehsv import spool_response

    n_per, n_skip, n_tot = 400, 4, 12
    dt = 1.0 / (f * n_per)
    t = np.arange(n_tot * n_per) * dt
    # each sample is held over its step: taken at mid-step, the held current has no half-step lag
    cur = amplitude * e.imax * np.sin(2 * math.pi * f * (t + 0.5 * dt))
    xs, _ = spool_response(e, cur, dt)
    k = slice(n_skip * n_per, None)
    te = t[k] + dt  # xs[k] is the position at the end of step k
    y = xs[k] - xs[k].mean()
    ph = math.atan2(float(np.dot(y, np.cos(2 * math.pi * f * te))),
                    float(np.dot(y, np.sin(2 * math.pi * f * te))))
    return math.degrees(ph)


def _f90_at_amplitude(e: EHSV, f90: float, scale_tm: bool = False) -> EHSV:
    """The EHSV made faster until the spool phase at ±25 % current is −90° at ``f90``
    (hysteresis and threshold add phase lag at a finite amplitude, so the small-signal design
    would read low on a test stand): ωSP alone (bounded by the stable range ωSP < 2ζTM·ωTM), or
    with ``scale_tm`` ωTM and ωSP by one factor (bounded by the range of ehsv.w_tm)."""
    from scipy.optimize import brentq

    if scale_tm:
        x_hi = _bounds(EHSV, "w_tm")[1] / e.w_tm

        def make(x: float) -> EHSV:
            return e.replace(w_tm=x * e.w_tm, w_sp=x * e.w_sp)

        limit = f"ehsv.w_tm <= {_bounds(EHSV, 'w_tm')[1]:g} rad/s"
    else:
        x_hi = 2.0 * e.zeta_tm * e.w_tm * (1.0 - 1e-6) / e.w_sp

        def make(x: float) -> EHSV:
            return e.replace(w_sp=x * e.w_sp)

        limit = (f"ehsv.w_sp < 2·ehsv.zeta_tm·ehsv.w_tm = "
                 f"{2.0 * e.zeta_tm * e.w_tm:.6g} rad/s")

    def err(x: float) -> float:
        ph = spool_phase(make(x), f90)
        return ph + 90.0 if ph < 90.0 else ph - 270.0  # unwrap around -90

    lo, hi = 1.0, 1.0
    while err(hi) < 0.0:
        if hi >= x_hi:
            raise ParameterError(
                f"datasheet.f_90deg = {f90:g} Hz cannot be reached at ±25 % rated current with "
                f"ehsv.hysteresis = {e.hysteresis:g} % and ehsv.threshold = {e.threshold:g} %: "
                f"their phase lag needs a spool faster than the limit {limit}; lower the "
                "hysteresis/threshold or f_90deg, or raise ehsv.w_tm")
        lo, hi = hi, min(hi * 1.25, x_hi)
    if lo == hi:
        return e
    return make(brentq(err, lo, hi, xtol=1e-9 * hi, rtol=1e-10))


def _dynamics_2nd(e, f90, f3, zeta, derived):
    if f90 is not None and f3 is not None and zeta is not None:
        raise ParameterError("datasheet.f_90deg, datasheet.f_3db and datasheet.damping "
                             "over-determine the 2nd-order EHSV (ehsv.order = 2: two "
                             "parameters, w_2nd and zeta_2nd); state two of them")
    ch: dict[str, Any] = {}
    z = zeta if zeta is not None else e.zeta_2nd
    if zeta is not None:
        ch["zeta_2nd"] = zeta
        derived.append("ehsv.zeta_2nd")
    if f90 is not None:
        ch["w_2nd"] = 2 * math.pi * f90
        derived.append("ehsv.w_2nd")
        if f3 is not None:
            # |H(jω3)|² = 1/2 with r = ω3/ωn: 4ζ²r² = 2 − (1 − r²)²
            r = f3 / f90
            d = 2.0 - (1.0 - r * r) ** 2
            if d <= 0:
                r_max = math.sqrt(1 + math.sqrt(2))
                raise ParameterError(
                    f"datasheet.f_3db = {f3:g} Hz cannot be reached with datasheet.f_90deg = "
                    f"{f90:g} Hz by a 2nd-order EHSV: reachable f_3db is (0, "
                    f"{r_max * f90:.6g}) Hz")
            ch["zeta_2nd"] = math.sqrt(d) / (2 * r)
            derived.append("ehsv.zeta_2nd")
    elif f3 is not None:
        q = 1 - 2 * z * z
        r = math.sqrt(q + math.sqrt(q * q + 1))
        ch["w_2nd"] = 2 * math.pi * f3 / r
        derived.append("ehsv.w_2nd")
    return _replace(e, ch, "f_90deg, f_3db, damping")


def _replace(e: EHSV, ch: dict[str, Any], fields: str) -> EHSV:
    if not ch:
        return e
    try:
        return e.replace(**ch)
    except ParameterError as exc:
        raise ParameterError(f"datasheet.{fields}: the derived EHSV is not valid: {exc}"
                             ) from None
