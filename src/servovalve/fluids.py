r"""Named hydraulic fluids: density, viscosity and bulk modulus over temperature and pressure.

The bench's oil is the :class:`~servovalve.params.Fluid` table (ρ, μ, β as constants). With a
named fluid chosen in the :class:`~servovalve.params.Oil` table (``[oil] fluid = "MIL-PRF-5606H"``,
``temperature = "-40 degC"``) those three constants are derived here instead, at the scenario's
temperature, and every model sees them where it uses ρ, μ or β (the HF edge law's laminar and
turbulent parts, the clearance leakage, the simplified gains derived from the HF valve, the
capacities of the compressible formulations). Off by default: with ``oil.fluid = 0`` nothing here
runs and the scenario is the paper's, bit for bit.

Laws (derivations: docs/theory.md, "Fluid properties"):

* **viscosity**, ASTM D341's double-log law extended by a curvature term,
  log10 log10(ν + 0.7) = A − B·log10 T − C·(log10 T)² with ν in mm²/s and T in K; A, B, C are a
  least-squares fit (linear in these coordinates) to the published table of the fluid. The
  two-parameter law (C = 0) misses the tables below by 7–11 % (the mineral and PAO fluids carry
  viscosity-index improvers), the three-parameter law meets them within 3 %;
* **density**, ρ(T, p) = ρ(T, 0)·(1 + K'·p/β0(T))^(1/K') with ρ(T, 0) = ρ_ref/(1 + α·(T − T_ρ)):
  thermal expansion at the coefficient α and Murnaghan's integral of a tangent bulk modulus
  linear in pressure;
* **bulk modulus** of the liquid, tangent and isothermal, β_l(T, p) = β0(T) + K'·p with
  β0(T) = β0_ref·exp(−λ·(T − T_β));
* **entrained air** (undissolved, a volume fraction x0 at atmospheric pressure p0): the air
  follows a polytropic law p·V^n = const (n = 1 isothermal, slow compression; n = 1.4 adiabatic,
  fast) and the mixture's compliance is the volume-weighted sum of both phases',
  1/β_e = (1 − x)/β_l + x/(n·p_abs), with x = x0·(p0/p_abs)^(1/n) / (x0·(p0/p_abs)^(1/n) + 1 − x0)
  the air's volume fraction at p_abs (the liquid's own compression inside the fraction is left
  out: it changes x by p/β_l, below 2 % at 300 bar).

The bench keeps ρ and β constant over a run; they are evaluated at the chambers' null pressure,
PR + PSR_nom/2 (where both chambers of a centred valve sit), and the viscosity at atmospheric
pressure (its rise with pressure, Barus' exp(α_p·p) with α_p of order 1e-8 1/Pa for these
fluids, is left out: docs/theory.md, "Fluid properties", says what that omits).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

__all__ = ["FluidData", "FLUIDS", "CONFORMING_TYPICAL", "fluid_names", "fluid_data",
           "kinematic_viscosity", "density", "liquid_bulk_modulus", "effective_bulk_modulus",
           "air_fraction", "walther_coefficients", "properties", "P_ATM", "ZERO_C"]

#: Atmospheric pressure [Pa]: the gauge pressures of the bench are above it.
P_ATM = 101325.0
#: 0 °C in kelvin.
ZERO_C = 273.15


@dataclass(frozen=True)
class FluidData:
    """One named fluid: its published viscosity table and its density and compressibility.

    Attributes
    ----------
    name : str
        The name a scenario gives (``[oil] fluid = "MIL-PRF-5606H"``).
    code : int
        Its number in the :class:`~servovalve.params.Oil` table (``oil.fluid``).
    viscosity : tuple of (T [K], ν [m^2/s])
        The published kinematic viscosities the law is fitted to.
    viscosity_source : str
        Where the viscosity table comes from, and what it is (limits or typical values).
    rho_ref : float
        Density [kg/m^3] at ``t_rho`` and atmospheric pressure.
    t_rho : float
        Temperature of ``rho_ref`` [K].
    alpha : float
        Volumetric thermal expansion coefficient [1/K].
    beta_ref : float
        Isothermal tangent bulk modulus of the liquid [Pa] at ``t_beta`` and atmospheric
        pressure.
    t_beta : float
        Temperature of ``beta_ref`` [K].
    lam : float
        Temperature coefficient of the bulk modulus, −d ln β0/dT [1/K].
    kp : float
        Pressure coefficient of the tangent bulk modulus, dβ/dp [-].
    bulk_source : str
        Where density and compressibility come from.
    """

    name: str
    code: int
    aliases: tuple[str, ...]
    viscosity: tuple[tuple[float, float], ...]
    viscosity_source: str
    rho_ref: float
    t_rho: float
    alpha: float
    beta_ref: float
    t_beta: float
    lam: float
    kp: float
    bulk_source: str
    #: what the viscosity table is: "requirement limits" (a specification's minimum hot and
    #: maximum cold values, the worst case at either end) or "typical values" (a product's)
    table_kind: str = "typical values"

    @property
    def t_range(self) -> tuple[float, float]:
        """Temperatures the viscosity table spans [K] (the law is fitted there)."""
        ts = [t for t, _ in self.viscosity]
        return min(ts), max(ts)


def _c(t_c: float) -> float:
    return t_c + ZERO_C


_CST = 1e-6  # 1 mm^2/s (cSt) in m^2/s

# Provenance of the viscosity tables (what each number is, and how far it is confirmed):
#
# * MIL-PRF-5606H and MIL-PRF-83282D: the specifications' REQUIREMENT LIMITS (a minimum
#   viscosity when hot, a maximum when cold), transcribed from their Table I. Public copies of
#   both specifications are hosted (https://oilsgreasescutnglubehydraulic.emilspec.com/
#   MIL-PRF-5606/ and .../MIL-PRF-83282/), but their Table I text was not found in the public
#   material searched, so the limits are NOT confirmed against the document. A conforming
#   product's published TYPICAL values are consistent with the 5606H limits
#   (:data:`CONFORMING_TYPICAL`): each lies on the conforming side of its limit.
# * Skydrol LD-4: the maker's TYPICAL values, transcribed from the technical bulletin named; a
#   copy is listed at https://www.scribd.com/document/156542651/Skydrol-500B4 but its property
#   table was not readable in the material searched: NOT confirmed.
#
# Density, expansion and compressibility: representative values of each fluid class (mineral,
# PAO, phosphate ester), not a batch's measurement; the data sheets of the fluids state ranges.
_CLASS = ("representative of the fluid class (density at 15 °C, volumetric expansion, isothermal "
          "tangent bulk modulus at 38 °C and its temperature and pressure coefficients), not "
          "one batch's measurement: replace them by the batch's data where it matters")

FLUIDS: tuple[FluidData, ...] = (
    FluidData(
        "MIL-PRF-5606H", 1, ("mil-prf-5606", "mil-h-5606", "h-515"),
        ((_c(-54.0), 2500 * _CST), (_c(-40.0), 600 * _CST), (_c(40.0), 13.2 * _CST),
         (_c(100.0), 4.90 * _CST)),
        "MIL-PRF-5606H (petroleum base, aircraft), Table I: kinematic viscosity >= 4.90 mm^2/s "
        "at 100 °C, >= 13.2 at 40 °C, <= 600 at -40 °C, <= 2500 at -54 °C (ASTM D445). The "
        "fluid of these limits: the thinnest a conforming fluid may be when hot, the thickest "
        "when cold (the worst case at either end). Requirement limits, not confirmed against the "
        "document (see the module's provenance notes)",
        872.0, _c(15.0), 8.0e-4, 1.45e9, _c(38.0), 5.0e-3, 10.0, _CLASS, "requirement limits"),
    FluidData(
        "MIL-PRF-83282", 2, ("mil-prf-83282", "mil-h-83282", "h-537"),
        ((_c(-40.0), 2200 * _CST), (_c(40.0), 14.0 * _CST), (_c(100.0), 3.45 * _CST),
         (_c(205.0), 1.0 * _CST)),
        "MIL-PRF-83282D (synthetic hydrocarbon, fire resistant), Table I: kinematic viscosity "
        ">= 1.0 mm^2/s at 205 °C, >= 3.45 at 100 °C, >= 14.0 at 40 °C, <= 2200 at -40 °C "
        "(ASTM D445). The fluid of these limits, as for MIL-PRF-5606H. Requirement limits, not "
        "confirmed against the document",
        845.0, _c(15.0), 7.5e-4, 1.50e9, _c(38.0), 5.0e-3, 10.0, _CLASS, "requirement limits"),
    FluidData(
        "Skydrol LD-4", 3, ("ld-4", "ld4", "skydrol", "skydrol-ld-4", "phosphate-ester"),
        ((_c(-53.9), 1250 * _CST), (_c(37.8), 10.8 * _CST), (_c(98.9), 3.93 * _CST)),
        "Skydrol LD-4 (phosphate ester, SAE AS1241 Type IV), typical values of the maker's "
        "technical bulletin (Solutia, 'Skydrol LD-4 / 500B-4', Pub. 7249153C): kinematic "
        "viscosity 3.93 mm^2/s at 210 °F, 10.8 at 100 °F, 1250 at -65 °F; specific gravity "
        "1.004 at 77 °F. Three values for three coefficients: the law interpolates them. Typical "
        "values, not confirmed against the bulletin",
        1004.0, _c(25.0), 7.5e-4, 1.60e9, _c(38.0), 5.0e-3, 10.0, _CLASS),
)


#: Published typical viscosities of products that conform to a fluid of :data:`FLUIDS` (by its
#: code): (product, source, ((T [K], ν [m^2/s]), ...)). A conforming product must meet every
#: requirement limit, so these check the transcribed limits' plausibility (not their digits).
CONFORMING_TYPICAL: dict[int, tuple[str, str, tuple[tuple[float, float], ...]]] = {
    1: ("Phillips 66 X/C 5606J (MIL-PRF-5606J)",
        "the product's typical properties as transcribed in https://github.com/Tacotakedown/"
        "e-jet-systems/blob/e20a20f779efd7b1601f087c5fc214e9390e759e/src/systems/hydraulic/"
        "fluid/readme.md: kinematic viscosity 2450 mm^2/s at -54 °C, 495 at -40 °C, 13.5 at "
        "40 °C, 5.1 at 100 °C (typical values, not limits; a secondary transcription)",
        ((_c(-54.0), 2450 * _CST), (_c(-40.0), 495 * _CST), (_c(40.0), 13.5 * _CST),
         (_c(100.0), 5.1 * _CST))),
}


def fluid_names() -> tuple[str, ...]:
    """The names of the fluids (``oil.fluid`` 1, 2, ...), in code order."""
    return tuple(f.name for f in FLUIDS)


def fluid_code(name: str) -> int | None:
    """The code of a fluid named ``name`` (its name or an alias, any case), or None."""
    key = name.strip().lower().replace(" ", "-")
    for f in FLUIDS:
        if key == f.name.lower().replace(" ", "-") or key in f.aliases:
            return f.code
    return None


def fluid_data(fluid: int | float | str) -> FluidData:
    """The :class:`FluidData` of a code (1, 2, ...) or a name; ValueError naming the choices."""
    code = fluid_code(fluid) if isinstance(fluid, str) else fluid
    for f in FLUIDS:
        if code == f.code:
            return f
    raise ValueError(f"unknown fluid {fluid!r}; known: "
                     + ", ".join(f"{f.code} = {f.name}" for f in FLUIDS))


@functools.cache
def walther_coefficients(code: int) -> tuple[float, float, float]:
    """(A, B, C) of log10 log10(ν + 0.7) = A − B·log10 T − C·(log10 T)², ν [mm^2/s], T [K]:
    the least-squares fit of ln ν to the fluid's published table (with as many table values as
    coefficients it interpolates them).

    The fit is linear in the double-log coordinates, which weight the table's values unevenly
    (a given relative error of ν counts less where ν is large); Gauss-Newton steps from that
    start minimise the relative error of ν itself, what the table's tolerance is stated in."""
    import numpy as np

    f = fluid_data(code)
    t = np.array([x[0] for x in f.viscosity])
    nu = np.array([x[1] for x in f.viscosity]) / _CST
    x = np.log10(t)
    m = np.column_stack([np.ones_like(x), -x, -x * x])
    coef, *_ = np.linalg.lstsq(m, np.log10(np.log10(nu + 0.7)), rcond=None)
    for _ in range(50):
        y = m @ coef
        model = 10.0 ** (10.0 ** y) - 0.7
        r = np.log(model / nu)
        # d ln(model)/dy = ln10^2 · 10^y · (model + 0.7) / model, times the rows of m
        jac = (np.log(10.0) ** 2 * 10.0 ** y * (model + 0.7) / model)[:, None] * m
        step, *_ = np.linalg.lstsq(jac, -r, rcond=None)
        coef = coef + step
        if np.max(np.abs(step)) < 1e-13 * (1.0 + np.max(np.abs(coef))):
            break
    return float(coef[0]), float(coef[1]), float(coef[2])


def kinematic_viscosity(fluid: int | str, t: float) -> float:
    """Kinematic viscosity ν [m^2/s] at temperature ``t`` [K] and atmospheric pressure."""
    f = fluid_data(fluid)
    a, b, c = walther_coefficients(f.code)
    return viscosity_of(a, b, c, t)


def viscosity_of(a: float, b: float, c: float, t: float) -> float:
    """ν [m^2/s] of the Walther law with coefficients (``a``, ``b``, ``c``)
    (:func:`walther_coefficients`) at ``t`` [K], plain floats (the native export compiles
    it)."""
    x = math.log10(t)
    return (10.0 ** (10.0 ** (a - b * x - c * x * x)) - 0.7) * _CST


def liquid_bulk_modulus(fluid: int | str, t: float, p: float = 0.0) -> float:
    """Isothermal tangent bulk modulus of the air-free liquid β_l [Pa] at ``t`` [K] and gauge
    pressure ``p`` [Pa]: β0(T) + K'·p."""
    f = fluid_data(fluid)
    return bulk_modulus_of(f.beta_ref, f.lam, f.t_beta, f.kp, t, p)


def bulk_modulus_of(beta_ref: float, lam: float, t_beta: float, kp: float, t: float,
                    p: float) -> float:
    """:func:`liquid_bulk_modulus` [Pa] of the fluid's constants (:class:`FluidData` fields),
    plain floats (the native export compiles it)."""
    return beta_ref * math.exp(-lam * (t - t_beta)) + kp * max(p, -P_ATM)


def density(fluid: int | str, t: float, p: float = 0.0) -> float:
    """Density ρ [kg/m^3] at ``t`` [K] and gauge pressure ``p`` [Pa] (thermal expansion, then
    Murnaghan's integral of the tangent bulk modulus)."""
    f = fluid_data(fluid)
    return density_of(f.rho_ref, f.alpha, f.t_rho, f.beta_ref, f.lam, f.t_beta, f.kp, t, p)


def density_of(rho_ref: float, alpha: float, t_rho: float, beta_ref: float, lam: float,
               t_beta: float, kp: float, t: float, p: float) -> float:
    """:func:`density` [kg/m^3] of the fluid's constants (:class:`FluidData` fields), plain
    floats (the native export compiles it)."""
    rho0 = rho_ref / (1.0 + alpha * (t - t_rho))
    b0 = bulk_modulus_of(beta_ref, lam, t_beta, kp, t, 0.0)
    return rho0 * (1.0 + kp * max(p, -P_ATM) / b0) ** (1.0 / kp)


def air_fraction(air: float, p: float, n: float = 1.0) -> float:
    """Volume fraction of undissolved air at gauge pressure ``p`` [Pa] for a fraction ``air`` at
    atmospheric pressure, the air compressed polytropically with exponent ``n``."""
    if air <= 0.0:
        return 0.0
    va = air * (P_ATM / (p + P_ATM)) ** (1.0 / n)
    return va / (va + 1.0 - air)


def effective_bulk_modulus(beta_l: float, air: float, p: float, n: float = 1.0) -> float:
    """Effective bulk modulus β_e [Pa] of a liquid of modulus ``beta_l`` [Pa] carrying
    undissolved air (fraction ``air`` at atmospheric pressure, polytropic exponent ``n``) at
    gauge pressure ``p`` [Pa]: 1/β_e = (1 − x)/β_l + x/(n·p_abs)."""
    x = air_fraction(air, p, n)
    if x == 0.0:
        return beta_l
    return 1.0 / ((1.0 - x) / beta_l + x / (n * (p + P_ATM)))


def fluid_constants(fluid: int | str) -> tuple[float, ...]:
    """The constants :func:`properties_of` reads of a named fluid: (A, B, C) of
    :func:`walther_coefficients`, then ``rho_ref``, ``alpha``, ``t_rho``, ``beta_ref``, ``lam``,
    ``t_beta``, ``kp`` of its :class:`FluidData`."""
    f = fluid_data(fluid)
    return (*walther_coefficients(f.code), f.rho_ref, f.alpha, f.t_rho, f.beta_ref, f.lam,
            f.t_beta, f.kp)


def properties(fluid: int | str, t: float, p: float, air: float = 0.0, n: float = 1.0
               ) -> dict[str, float]:
    """ρ [kg/m^3], μ [Pa s] and β [Pa] (effective, air included) of a named fluid at ``t`` [K]
    and gauge pressure ``p`` [Pa] (ρ, β) — the values the bench's
    :class:`~servovalve.params.Fluid` table takes; μ = ν(T)·ρ."""
    rho, mu, beta = properties_of(fluid_constants(fluid), t, p, air, n)
    return {"rho": rho, "mu": mu, "beta": beta}


def properties_of(c, t, p, air, n):
    """(ρ [kg/m^3], μ [Pa s], β [Pa]) of :func:`properties` from the fluid's constants ``c``
    (:func:`fluid_constants`), plain floats (the native export compiles it)."""
    rho = density_of(c[3], c[4], c[5], c[6], c[7], c[8], c[9], t, p)
    nu = viscosity_of(c[0], c[1], c[2], t)
    beta = effective_bulk_modulus(bulk_modulus_of(c[6], c[7], c[8], c[9], t, p), air, p, n)
    return rho, nu * rho, beta
