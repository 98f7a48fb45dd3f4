"""Simplified-model gains of an HF valve: analytic derivation and least-squares fit (SPEC §4).

*Analytic* [std, Merritt, critical-centre valve with radial clearance], at PSR_nom:
GQ = Cd·w·sqrt(PSR_nom/ρ), GP = 32·μ·Cd·sqrt(PSR_nom/ρ)/(π·c_r²), xSS = PSR_nom/GP.

*Fit*: least squares on the pressure residual (P12_model − P12_HF)/PSR over an (xS, QJ) grid, with
parameters ln xSS, ln GQ (and ln CLk), excluding HF points that cavitated or did not converge and
those with |P12_HF| > 1.5·PSR (deep water hammer, which no simplified model is meant to follow). A
flow-residual fit would be ill-posed (it drives xSS → 0). The HF zero-flow curve is S-shaped, so no
single xSS matches both the null slope and the saturation: the fitted xSS is a compromise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ..params import Fluid, HFGeometry, ParameterError, SimplifiedGains, Supply
from . import c5q as _c5q
from . import hf as _hf
from . import simplified as _s
from .registry import FLOW, HF, get_model

__all__ = ["analytic_gains", "GainFit", "fit_gains", "fit_gains_to_data", "default_fit_grid"]

_P12_LIMIT = 1.5  # exclude |P12_HF| > 1.5 PSR from the fit [SPEC §4]
_CLK_START = 1e-14  # [m^3/(s Pa)] start of ln CLk when the start gains have no leakage


def _check_types(geometry, fluid, supply) -> None:
    for obj, cls, name in ((geometry, HFGeometry, "geometry"), (fluid, Fluid, "fluid"),
                           (supply, Supply, "supply")):
        if not isinstance(obj, cls):
            raise ParameterError(f"{name} must be a {cls.__name__}, got {type(obj).__name__}")


def analytic_gains(geometry: HFGeometry, fluid: Fluid, supply: Supply,
                   clk: float | None = None) -> SimplifiedGains:
    """Merritt's critical-centre gains of the HF valve at PSR_nom.

    Parameters
    ----------
    geometry : HFGeometry
        Port width w [m], radial clearance c_r [m], discharge coefficient Cd [-].
    fluid : Fluid
        Density ρ [kg/m^3], viscosity μ [Pa s]; Pvap [Pa] becomes the gains' PSR floor.
    supply : Supply
        PSR_nom [Pa].
    clk : float, optional
        Leakage coefficient [m^3/(s Pa)]; defaults to ``geometry.clk``.

    Returns
    -------
    SimplifiedGains
        GP = 32 μ Cd sqrt(PSR_nom/ρ)/(π c_r²) [Pa/m], GQ = Cd w sqrt(PSR_nom/ρ) [m^2/s].
    """
    _check_types(geometry, fluid, supply)
    clk = geometry.clk if clk is None else clk
    v = math.sqrt(supply.psr_nom / fluid.rho)  # orifice velocity scale [m/s]
    gq = geometry.cd * geometry.w * v
    gp = 32.0 * fluid.mu * geometry.cd * v / (math.pi * geometry.c_r ** 2)
    return SimplifiedGains(gp=gp, gq=gq, clk=clk, psr_nom=supply.psr_nom, pvap=fluid.pvap)


@dataclass(frozen=True)
class GainFit:
    """Result of :func:`fit_gains`.

    Attributes
    ----------
    gains : SimplifiedGains
        Fitted gains.
    rms : float
        RMS of (P12_model − P12_HF)/PSR over the points used [-].
    n_points : int
        Number of grid points used (after exclusions).
    success : bool
        The optimiser reported convergence and the result is finite.
    message : str
        Optimiser message.
    """

    gains: SimplifiedGains
    rms: float
    n_points: int
    success: bool
    message: str


def default_fit_grid(xs_max: float = 5e-4, qj_max: float = 2.5e-4) -> tuple[np.ndarray, np.ndarray]:
    """Default fit grid axes, both sinh-spaced so that small openings and small flows are sampled.

    Returns
    -------
    xs : ndarray
        101 spool positions on [−xs_max, xs_max] [m], spacing ≈ 0.13 µm at null.
    qj : ndarray
        41 flows on [−qj_max, qj_max] [m^3/s], spacing ≈ 1.8e-6 m^3/s near zero flow.
    """
    # fine steps where the HF S-curve bends and where small openings still pass flow without
    # cavitating; coarse at wide opening
    t = np.linspace(-1.0, 1.0, 101)
    xs = xs_max * np.sinh(7.0 * t) / np.sinh(7.0)
    t = np.linspace(-1.0, 1.0, 41)
    qj = qj_max * np.sinh(4.0 * t) / np.sinh(4.0)
    return xs, qj


def _axis(values, name: str, unit: str) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=float).ravel()
    except (TypeError, ValueError):
        raise ParameterError(f"{name} grid must be numbers in {unit}, got {values!r}") from None
    if arr.size == 0:
        raise ParameterError(f"{name} grid is empty")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} grid contains non-finite values ({unit})")
    return arr


def _model_kernel(model: str):
    """P12 evaluator ``f(xs, qj, psr, gp, gq, xss, clk, pvap)`` of a simplified model."""
    m = get_model(model)
    if m.formulation == HF:
        raise ParameterError(f"model {m.name!r} is the HF reference itself; fit a simplified "
                             "model (e.g. 'C5')")
    if m.formulation == FLOW:
        return m, _c5q.c5q_steady_p12_ufunc
    code = m.code

    def f(xs, qj, psr, gp, gq, xss, clk, pvap):
        return _s.pressure_p12_ufunc(code, xs, qj, psr, gp, gq, xss, clk, pvap)

    return m, f


def fit_gains_to_data(xs, qj, psr, p12_target, model: str = "C5", fit_clk: bool = False,
                      start: SimplifiedGains | None = None, psr_nom: float | None = None,
                      pvap: float | None = None) -> GainFit:
    """Least-squares gains of ``model`` that reproduce given P12 data.

    Parameters
    ----------
    xs, qj, psr : array_like
        Points: spool position [m], regulated flow [m^3/s], PSR [Pa] (broadcast together).
    p12_target : array_like
        Target P1 − P2 at those points [Pa]. Only finite points are used; the caller does the
        physical exclusions.
    model : str
        Simplified model name (registry), e.g. ``"C5"``, ``"C2"``, ``"C5q"``.
    fit_clk : bool
        Also fit CLk (in ln CLk); otherwise CLk stays at ``start.clk``.
    start : SimplifiedGains, optional
        Starting point (default: :class:`SimplifiedGains` defaults).
    psr_nom, pvap : float, optional
        PSR_nom and Pvap [Pa] of the result (default: those of ``start``).

    Returns
    -------
    GainFit
    """
    m, kernel = _model_kernel(model)
    start = SimplifiedGains() if start is None else start
    if not isinstance(start, SimplifiedGains):
        raise ParameterError(f"start must be SimplifiedGains, got {type(start).__name__}")
    psr_nom = start.psr_nom if psr_nom is None else float(psr_nom)
    pvap = start.pvap if pvap is None else float(pvap)
    try:
        xs, qj, psr, p12 = np.broadcast_arrays(
            *(np.asarray(a, dtype=float) for a in (xs, qj, psr, p12_target)))
    except ValueError as e:
        raise ParameterError(f"fit data do not broadcast together: {e}") from None
    for arr, name in ((xs, "xs"), (qj, "qj"), (psr, "psr")):
        if not np.all(np.isfinite(arr)):
            raise ParameterError(f"fit data {name} contains non-finite values")
    if np.any(psr <= 0):
        raise ParameterError("fit data psr must be > 0 Pa (the residual is scaled by PSR)")
    ok = np.isfinite(p12)
    xs, qj, psr, p12 = (a[ok].ravel() for a in (xs, qj, psr, p12))
    n_par = 3 if fit_clk else 2
    if xs.size < 2 * n_par:
        raise ParameterError(f"only {xs.size} usable fit points; need at least {2 * n_par}")

    clk0 = start.clk
    p0 = [math.log(start.xss), math.log(start.gq)]
    if fit_clk:
        p0.append(math.log(max(clk0, _CLK_START)))
    inv_psr = 1.0 / psr

    def unpack(p):
        xss = math.exp(p[0])
        gq = math.exp(p[1])
        clk = math.exp(p[2]) if fit_clk else clk0
        return xss, gq, clk

    def residual(p):
        xss, gq, clk = unpack(p)
        model_p12 = kernel(xs, qj, psr, psr_nom / xss, gq, xss, clk, pvap)
        return (model_p12 - p12) * inv_psr

    sol = least_squares(residual, np.array(p0), method="trf", x_scale=1.0, xtol=1e-12,
                        ftol=1e-12, gtol=1e-12, max_nfev=2000)
    xss, gq, clk = unpack(sol.x)
    res = residual(sol.x)
    rms = float(np.sqrt(np.mean(res * res)))
    success = bool(sol.success and math.isfinite(rms))
    gains = SimplifiedGains.from_xss(xss, gq, clk, psr_nom, pvap)
    return GainFit(gains, rms, int(xs.size), success, f"{m.name}: {sol.message}")


def fit_gains(geometry: HFGeometry, fluid: Fluid, supply: Supply, model: str = "C5",
              fit_clk: bool = False, xs=None, qj=None,
              start: SimplifiedGains | None = None) -> GainFit:
    """Least-squares gains of a simplified model fitted to the HF static map at PSR_nom.

    Parameters
    ----------
    geometry, fluid, supply : HFGeometry, Fluid, Supply
        The valve; the HF map is computed at PS = PR + PSR_nom.
    model : str
        Simplified model to fit (registry name), default ``"C5"``.
    fit_clk : bool
        Fit CLk too (parameter ln CLk); otherwise CLk = ``geometry.clk``.
    xs, qj : array_like, optional
        Grid axes [m], [m^3/s]; the map is their outer product. Default
        :func:`default_fit_grid` (±5e-4 m dense near null, ±2.5e-4 m^3/s).
    start : SimplifiedGains, optional
        Starting point; default the analytic gains (:func:`analytic_gains`).

    Returns
    -------
    GainFit
        Gains, RMS of (P12_model − P12_HF)/PSR, points used, success flag and message.
    """
    _check_types(geometry, fluid, supply)
    dxs, dqj = default_fit_grid()
    xs = dxs if xs is None else _axis(xs, "xs", "m")
    qj = dqj if qj is None else _axis(qj, "qj", "m^3/s")
    start = analytic_gains(geometry, fluid, supply) if start is None else start
    psr = supply.psr_nom
    xg, qg = np.meshgrid(xs, qj, indexing="ij")
    p1, p2, flag = _hf.static_map(xg, qg, supply.pr + psr, supply.pr,
                                  _hf.hf_args(geometry, fluid))
    p12 = p1 - p2
    keep = (flag == 0) & (np.abs(p12) <= _P12_LIMIT * psr)
    p12 = np.where(keep, p12, np.nan)  # fit_gains_to_data drops the non-finite points
    return fit_gains_to_data(xg, qg, psr, p12, model=model, fit_clk=fit_clk, start=start,
                             psr_nom=psr, pvap=fluid.pvap)
