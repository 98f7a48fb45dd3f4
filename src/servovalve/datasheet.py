"""A valve from its data sheet: rated flow, leakage, bandwidth, hysteresis, threshold, bias.

A servovalve data sheet states what the standard tests measure (SAE ARP490, ISO 10770-1), not the
spool geometry the models need. This module turns the one into the other (docs/datasheet.md):

* ``rated_flow`` at ``rated_dp`` (total valve drop, load Δp = 0, rated spool opening) -> the port
  width ``hf.w``, solving the HF edge law numerically (it has a laminar-turbulent transition, so
  the turbulent closed form Cd·w·xSmax·sqrt(Δp/ρ) is only its limit);
* ``null_leakage`` (supply to return, control ports blocked, null peak, at the scenario's supply
  ``supply.psr_nom``) or ``pressure_gain`` (dP12/di at null [Pa/A]) -> the radial clearance
  ``hf.c_r`` (solved together with ``hf.w``, since both flows depend on both);
* ``f_90deg`` (and optionally ``f_3db``, ``damping``) -> the EHSV frequencies;
* ``hysteresis``, ``threshold`` [% rated current] -> ``ehsv.hysteresis``, ``ehsv.threshold``;
* ``null_bias`` [% rated current] -> ``ehsv.xs_bias``; ``rated_current`` -> ``ehsv.imax``;
  ``lap`` -> the four laps.

Every simplified model's gains then follow from the derived HF geometry as for any valve
(:meth:`~servovalve.valves.valve.Valve.from_hf`). Missing fields keep the scenario's values. A
sheet that asks for an impossible valve names the field, its value and unit and the reachable
range; conflicting fields are named together. Derived parameters carry the provenance tag
``datasheet`` (``servovalve params --datasheet FILE`` shows them).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .io import read_toml
from .params import EHSV, Fluid, HFGeometry, ParameterError, Supply

__all__ = ["DataSheet", "Derived", "derive", "load_datasheet", "source_fields", "rated_flow",
           "null_leakage", "pressure_gain", "f_90deg", "f_3db", "DATASHEET_FIELDS",
           "CONSISTENCY_RTOL"]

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


def _leak_at(args: tuple, xs: float, ps: float, pr: float) -> float:
    from .valves.hf import NOT_CONVERGED, port_flows, static_solve

    p1, p2, flag = static_solve(xs, 0.0, ps, pr, args)
    if flag == NOT_CONVERGED:
        raise ParameterError(f"HF static solution did not converge at xs = {xs:g} m "
                             "(leakage with the control ports blocked)")
    q_s1, _q_1r, q_s2, _q_2r = port_flows(xs, p1, p2, ps, pr, args)
    return q_s1 + q_s2


def _null_leakage_args(args: tuple, ps: float, pr: float, xs_max: float) -> float:
    """Peak of the supply-to-return leakage curve near null [m^3/s], ports blocked."""
    import numpy as np
    from scipy.optimize import minimize_scalar

    span = min(xs_max, 40.0 * args[1] + max(abs(a) for a in args[6:10]))
    xs = np.linspace(-span, span, 161)
    q = np.array([_leak_at(args, float(x), ps, pr) for x in xs])
    k = int(np.argmax(q))
    lo, hi = xs[max(k - 1, 0)], xs[min(k + 1, xs.size - 1)]
    if hi <= lo:
        return float(q[k])
    r = minimize_scalar(lambda x: -_leak_at(args, x, ps, pr), bounds=(lo, hi),
                        method="bounded", options={"xatol": 1e-6 * span})
    return max(float(q[k]), -float(r.fun))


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
               unit: str, param: str, punit: str, rtol: float = 1e-12) -> float:
    """x in [lo, hi] (log scale) with fun(x) = target, fun monotone; a clear error when the
    target is outside fun's range over the parameter's bounds."""
    from scipy.optimize import brentq

    f_lo, f_hi = fun(lo), fun(hi)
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
           supply: Supply | None = None, ehsv: EHSV | None = None) -> Derived:
    """Derive the HF geometry and the EHSV from a data sheet, starting from the given tables.

    Parameters
    ----------
    sheet : DataSheet
        The stated fields; the others keep the values of the tables below.
    geometry, fluid, supply, ehsv : optional
        The valve before the sheet (defaults: the parameter-table defaults). The discharge
        coefficient, fluid, supply and the EHSV's torque-motor frequency and damping (unless the
        sheet states them) are kept.

    Returns
    -------
    Derived

    Raises
    ------
    ParameterError
        A value that no valve within the parameter ranges can give (names the field, value,
        unit and the reachable range), or conflicting fields (names them).
    """
    geo = geometry or HFGeometry()
    fl = fluid or Fluid()
    sup = supply or Supply()
    e = ehsv or EHSV()
    s = sheet
    derived: list[str] = []
    ech: dict[str, float] = {}
    hch: dict[str, float] = {}

    # ---- electrical side and the static EHSV ----------------------------------------------
    if s.rated_current is not None:
        ech["imax"] = s.rated_current
        derived.append("ehsv.imax")
    if s.threshold is not None or s.hysteresis is not None:
        thr = s.threshold if s.threshold is not None else e.threshold
        if s.threshold is not None:
            ech["threshold"] = thr
            derived.append("ehsv.threshold")
        if s.hysteresis is not None:
            # the loop a slow cycle shows holds the threshold's dead band as well
            own = s.hysteresis - thr
            if own < -1e-12:
                raise ParameterError(
                    f"datasheet.hysteresis = {s.hysteresis:g} % is below the threshold "
                    f"({'datasheet.threshold' if s.threshold is not None else 'ehsv.threshold'}"
                    f" = {thr:g} %): the hysteresis loop of a slow cycle includes the "
                    "threshold's dead band, so hysteresis >= threshold")
            ech["hysteresis"] = max(own, 0.0)
            derived.append("ehsv.hysteresis")
    if s.null_bias is not None:
        # zero flow (xS = 0) at i0 = null_bias·imax/100: u = tm_gain·i0/imax + xs_bias/xs_max = 0
        ech["xs_bias"] = -s.null_bias / 100.0 * e.xs_max * e.tm_gain
        derived.append("ehsv.xs_bias")
    e = e.replace(**ech) if ech else e

    # ---- metering geometry --------------------------------------------------------------
    if s.lap is not None:
        for k in ("lap_s1", "lap_1r", "lap_s2", "lap_2r"):
            hch[k] = s.lap
            derived.append(f"hf.{k}")
        geo = geo.replace(**hch)
    dp = s.rated_dp if s.rated_dp is not None else RATED_DP_DEFAULT
    xs_r = min(e.xs_max * e.tm_gain, e.xs_stop)
    ps, pr = sup.pr + sup.psr_nom, sup.pr
    w_lo, w_hi = _bounds(HFGeometry, "w")
    c_lo, c_hi = _bounds(HFGeometry, "c_r")

    def w_for(c_r: float) -> float:
        if s.rated_flow is None:
            return geo.w
        return _solve_log(lambda w: _rated_flow_args(_args(geo, fl, w, c_r), xs_r, dp),
                          s.rated_flow, w_lo, w_hi, "rated_flow", s.rated_flow, "m^3/s",
                          "hf.w", "m")

    e_tmp = e
    clear_field = None
    if s.null_leakage is not None:
        clear_field = "null_leakage"
        c_r = _solve_log(
            lambda c: _null_leakage_args(_args(geo, fl, w_for(c), c), ps, pr, e.xs_max),
            s.null_leakage, c_lo, c_hi, "null_leakage", s.null_leakage, "m^3/s", "hf.c_r", "m",
            rtol=1e-10)
    elif s.pressure_gain is not None:
        clear_field = "pressure_gain"

        def pg(c):
            g = geo.replace(w=w_for(c), c_r=c)
            return pressure_gain(g, fl, sup, e_tmp)

        c_r = _solve_log(pg, s.pressure_gain, 1e-8, c_hi, "pressure_gain", s.pressure_gain,
                         "Pa/A", "hf.c_r", "m", rtol=1e-10)
    else:
        c_r = geo.c_r
    w = w_for(c_r)
    geo = geo.replace(w=w, c_r=c_r)
    if s.rated_flow is not None:
        derived.append("hf.w")
    if clear_field is not None:
        derived.append("hf.c_r")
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

    # ---- dynamics -----------------------------------------------------------------------
    e = _dynamics(s, e, derived)
    if s.f_90deg is not None:
        achieved["f_90deg"] = f_90deg(e)
    if s.f_3db is not None:
        achieved["f_3db"] = f_3db(e)
    return Derived(geo, e, tuple(derived), achieved)


def _dynamics(s: DataSheet, e: EHSV, derived: list[str]) -> EHSV:
    """EHSV frequencies from f_90deg / f_3db / damping (module docstring, docs/datasheet.md)."""
    f90, f3, zeta = s.f_90deg, s.f_3db, s.damping
    if f90 is None and f3 is None and zeta is None:
        return e
    if e.order == 2.0:
        return _dynamics_2nd(e, f90, f3, zeta, derived)
    ch: dict[str, Any] = {}
    if zeta is not None:
        ch["zeta_tm"] = zeta
        derived.append("ehsv.zeta_tm")
    z = zeta if zeta is not None else e.zeta_tm
    if f90 is not None and f3 is None:
        # phase −90° where the real part of the denominator vanishes: Ω² = ωTM·ωSP/(2ζTM)
        om = 2 * math.pi * f90
        if not om < e.w_tm:
            raise ParameterError(
                f"datasheet.f_90deg = {f90:g} Hz cannot be reached with the torque-motor "
                f"frequency ehsv.w_tm = {e.w_tm:g} rad/s ({e.w_tm / (2 * math.pi):g} Hz): the "
                f"3rd-order chain is stable only for f_90deg < w_tm/(2π); reachable f_90deg is "
                f"(0, {e.w_tm / (2 * math.pi):.6g}) Hz (raise ehsv.w_tm or state f_3db too)")
        ch["w_sp"] = 2.0 * z * om * om / e.w_tm
        derived.append("ehsv.w_sp")
        e1 = _replace(e, ch, "f_90deg")
        if e1.hysteresis > 0.0 or e1.threshold > 0.0:
            e1 = _f90_at_amplitude(e1, f90)
        return e1
    if f90 is None:  # f_3db alone: ωSP for the kept ωTM, ζTM
        e1 = _replace(e, ch, "damping")

        def f3_of(w_sp):
            return f_3db(e1.replace(w_sp=w_sp))

        hi = 2 * z * e1.w_tm * (1 - 1e-6)
        ch["w_sp"] = _solve_log(f3_of, f3, 1e-6 * hi, hi, "f_3db", f3, "Hz", "ehsv.w_sp",
                                "rad/s", rtol=1e-10)
        derived.append("ehsv.w_sp")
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


def _f90_at_amplitude(e: EHSV, f90: float) -> EHSV:
    """ωSP such that the spool phase at ±25 % current is −90° at ``f90`` (hysteresis and threshold
    add phase lag at a finite amplitude, so the small-signal ωSP would read low on a test stand);
    the stable range ωSP < 2ζTM·ωTM bounds it."""
    from scipy.optimize import brentq

    w0, w_hi = e.w_sp, 2.0 * e.zeta_tm * e.w_tm * (1.0 - 1e-6)

    def err(w_sp: float) -> float:
        ph = spool_phase(e.replace(w_sp=w_sp), f90)
        return ph + 90.0 if ph < 90.0 else ph - 270.0  # unwrap around -90

    lo, hi = w0, w0
    while err(hi) < 0.0:
        if hi >= w_hi:
            raise ParameterError(
                f"datasheet.f_90deg = {f90:g} Hz cannot be reached at ±25 % rated current with "
                f"ehsv.hysteresis = {e.hysteresis:g} % and ehsv.threshold = {e.threshold:g} %: "
                f"their phase lag needs a spool faster than the stable limit ehsv.w_sp < "
                f"2·ehsv.zeta_tm·ehsv.w_tm = {w_hi:.6g} rad/s; lower the hysteresis/threshold "
                f"or f_90deg, or raise ehsv.w_tm")
        lo, hi = hi, min(hi * 1.25, w_hi)
    if lo == hi:
        return e
    return e.replace(w_sp=brentq(err, lo, hi, xtol=1e-9 * hi, rtol=1e-10))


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
