"""Simplified-model gains of an HF valve: analytic derivation and least-squares fit.

*Analytic* [std, Merritt, critical-centre valve with radial clearance], at PSR_nom:
GQ = Cd·w·sqrt(PSR_nom/ρ), GP = 32·μ·Cd·sqrt(PSR_nom/ρ)/(π·c_r²), xSS = PSR_nom/GP.

*Fit*: least squares on the pressure residual (P12_model − P12_HF)/PSR over an (xS, QJ) grid, with
parameters ln xSS, ln GQ (and ln CLk), excluding HF points that cavitated or did not converge and
those with |P12_HF| > 1.5·PSR (deep water hammer, which no simplified model is meant to follow). A
flow-residual fit would be ill-posed (it drives xSS → 0). The HF zero-flow curve is S-shaped, so no
single xSS matches both the null slope and the saturation: the fitted xSS is a compromise.

Only the simplified models use these gains; the HF model never needs them. :func:`derive_gains`
is the one entry point for callers that need gains for a simplified model (and
:func:`needs_gains` says whether a model does). Every failure is a :class:`ParameterError` that
names the user's parameters behind it: a valve whose derived gains leave the simplified models'
range (e.g. hf.c_r below ~3.4e-8 m gives GP above 1e16 Pa/m) cannot be represented by them, and
the message says so and what to change.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..params import Bounds, Fluid, HFGeometry, ParameterError, SimplifiedGains, Supply
from . import hf as _hf
from .registry import get_model

__all__ = ["analytic_gains", "GainFit", "fit_gains", "fit_gains_to_data", "default_fit_grid",
           "derive_gains", "needs_gains"]

# exclude |P12_HF| > 1.5 PSR from the fit: deep water hammer, which no simplified model follows
_P12_LIMIT = 1.5
_CLK_START = 1e-14  # [m^3/(s Pa)] start of ln CLk when the start gains have no leakage
_CLK_FLOOR = 1e-30  # [m^3/(s Pa)] lower end of the fitted ln CLk (leak-free for any valve)
_GQ_FLOOR = 1e-12  # [m^2/s] lower end of the fitted ln GQ
_XSS_CEIL = 1.0  # [m] upper end of the fitted ln xSS (no spool travels a metre)
_QJ_FRAC = 2.5e-4 / (0.56141837183628 * 5e-4)  # default fit grid: qj_max / (GQ xs_max), ~0.89


def _check_types(geometry, fluid, supply) -> None:
    for obj, cls, name in ((geometry, HFGeometry, "geometry"), (fluid, Fluid, "fluid"),
                           (supply, Supply, "supply")):
        if not isinstance(obj, cls):
            raise ParameterError(f"{name} must be a {cls.__name__}, got {type(obj).__name__}")


def _gain_bounds(name: str) -> Bounds:
    """Allowed interval of a :class:`SimplifiedGains` field."""
    return {f.name: f for f in dataclasses.fields(SimplifiedGains)}[name].metadata["bounds"]


_CANNOT = "the simplified models cannot represent this valve: use model HF"


def _valve_text(geometry: HFGeometry, fluid: Fluid, supply: Supply) -> str:
    return (f"hf.c_r = {geometry.c_r:g} m, hf.w = {geometry.w:g} m, hf.cd = {geometry.cd:g}, "
            f"fluid.mu = {fluid.mu:g} Pa s, fluid.rho = {fluid.rho:g} kg/m^3, "
            f"supply.psr_nom = {supply.psr_nom:g} Pa")


def needs_gains(model) -> bool:
    """Whether ``model`` (name or :class:`ValveModel`) uses simplified gains (all but HF)."""
    return get_model(model).strategy.needs_gains


def analytic_gp_gq(w, c_r, cd, rho, mu, psr_nom):
    """Merritt's critical-centre gains of plain floats (:func:`analytic_gains` calls it; the
    native export compiles it): (GP [Pa/m], GQ [m^2/s], the orifice velocity scale
    sqrt(PSR_nom/ρ) [m/s], GP·c_r² [Pa m]) of port width ``w`` [m], radial clearance ``c_r``
    [m], discharge coefficient ``cd`` [-], density ``rho`` [kg/m^3], viscosity ``mu`` [Pa s]
    and nominal supply ``psr_nom`` [Pa]. c_r² is a product (one rounding, as compiled code
    forms it)."""
    v = math.sqrt(psr_nom / rho)  # orifice velocity scale [m/s]
    gq = cd * w * v
    # every factor is bounded away from 0 and infinity by its table: finite, no overflow
    k_gp = 32.0 * mu * cd * v / math.pi  # GP·c_r² [Pa m]
    return k_gp / (c_r * c_r), gq, v, k_gp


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
        GP = 32 μ Cd sqrt(PSR_nom/ρ)/(π c_r²) [Pa/m], GQ = Cd w sqrt(PSR_nom/ρ) [m^2/s]; the
        null leakage ql [m^3/s] the stand reads on the HF valve with the cross-port leak it is
        rated at, ``geometry.clk_rated`` (0: the edges' own), which is ``ql_clk``.

    Raises
    ------
    ParameterError
        When GP or GQ leaves the range of :class:`SimplifiedGains`; the message names the
        HF, fluid and supply parameters that set it and the value that would bring it back.
    """
    _check_types(geometry, fluid, supply)
    clk = geometry.clk if clk is None else clk
    gp, gq, v, k_gp = analytic_gp_gq(geometry.w, geometry.c_r, geometry.cd, fluid.rho, fluid.mu,
                                     supply.psr_nom)
    b_gp, b_gq = _gain_bounds("gp"), _gain_bounds("gq")
    if not b_gp.contains(gp):
        c_min = math.sqrt(k_gp / b_gp.hi)
        raise ParameterError(
            f"hf.c_r = {geometry.c_r:g} m gives a derived pressure gain GP = "
            f"32·μ·Cd·sqrt(PSR_nom/ρ)/(π·c_r²) = {gp:.3g} Pa/m beyond the simplified models' "
            f"range {b_gp} Pa/m (with fluid.mu = {fluid.mu:g} Pa s, hf.cd = {geometry.cd:g}, "
            f"supply.psr_nom = {supply.psr_nom:g} Pa, fluid.rho = {fluid.rho:g} kg/m^3); "
            f"{_CANNOT}, or raise hf.c_r to at least {c_min * (1 + 1e-9):.3g} m")
    if not b_gq.contains(gq):
        w_max = b_gq.hi / (geometry.cd * v)
        raise ParameterError(
            f"hf.w = {geometry.w:g} m gives a derived flow gain GQ = Cd·w·sqrt(PSR_nom/ρ) = "
            f"{gq:.3g} m^2/s beyond the simplified models' range {b_gq} m^2/s (with hf.cd = "
            f"{geometry.cd:g}, supply.psr_nom = {supply.psr_nom:g} Pa, fluid.rho = "
            f"{fluid.rho:g} kg/m^3); {_CANNOT}, or lower hf.w to at most "
            f"{w_max * (1 - 1e-9):.3g} m")
    # the stand's reading of the valve as rated: its edges with the leak it is rated at
    ql = _hf.null_leakage(geometry.replace(clk=geometry.clk_rated), fluid, supply)
    b_ql = _gain_bounds("ql")
    if not b_ql.contains(ql):
        raise ParameterError(
            f"the HF valve's null leakage {ql:.3g} m^3/s at supply.psr_nom = "
            f"{supply.psr_nom:g} Pa is beyond gains.ql's range {b_ql} m^3/s (hf.c_r = "
            f"{geometry.c_r:g} m, laps {geometry.laps} m); {_CANNOT}, or narrow the "
            f"clearance or the underlap")
    return SimplifiedGains(gp=gp, gq=gq, clk=clk, ql=ql, ql_clk=geometry.clk_rated,
                           psr_nom=supply.psr_nom, pvap=fluid.pvap)


def derive_gains(geometry: HFGeometry, fluid: Fluid, supply: Supply, method: str = "analytic",
                 model: str = "C5") -> SimplifiedGains:
    """Simplified gains of the HF valve, for a caller whose model needs them.

    Call it only when the chosen model uses gains (:func:`needs_gains`): an HF run does not, and
    a valve the simplified models cannot represent (e.g. a very small hf.c_r) is still a valid HF
    valve.

    Parameters
    ----------
    geometry, fluid, supply : HFGeometry, Fluid, Supply
        The valve.
    method : {"analytic", "fit"}
        ``analytic``: :func:`analytic_gains`; ``fit``: :func:`fit_gains` of ``model``.
    model : str
        Simplified model whose residual the fit minimises (``method="fit"`` only).

    Returns
    -------
    SimplifiedGains

    Raises
    ------
    ParameterError
        Naming the user's parameters when the gains cannot be derived or leave their range.
    """
    if method == "analytic":
        return analytic_gains(geometry, fluid, supply)
    if method == "fit":
        return fit_gains(geometry, fluid, supply, model=model).gains
    raise ParameterError(f"gains = {method!r}: choose 'analytic' or 'fit'")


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

    Parameters
    ----------
    xs_max : float
        Largest spool displacement [m].
    qj_max : float
        Largest regulated flow [m^3/s].

    Returns
    -------
    xs : ndarray
        101 spool positions on [−xs_max, xs_max] [m], spacing ≈ 2.6e-4·xs_max at null
        (0.13 µm for 5e-4 m).
    qj : ndarray
        41 flows on [−qj_max, qj_max] [m^3/s], spacing ≈ 7.3e-3·qj_max near zero flow.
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
    why = m.refusal("fit")
    if why:
        raise ParameterError(why)
    return m, m.strategy.hooks.gain_fit_law(m)


def fit_gains_to_data(xs, qj, psr, p12_target, model: str = "C5", fit_clk: bool = False,
                      start: SimplifiedGains | None = None, psr_nom: float | None = None,
                      pvap: float | None = None, source: str = "the fit data") -> GainFit:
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
        Also fit CLk (in ln CLk); otherwise CLk stays at ``start.clk``. The null leakage
        ``ql`` (model SQ's null opening) is not fitted: it stays at ``start.ql``.
    start : SimplifiedGains, optional
        Starting point (default: :class:`SimplifiedGains` defaults).
    psr_nom, pvap : float, optional
        PSR_nom and Pvap [Pa] of the result (default: those of ``start``).
    source : str
        What the data are, for error messages (e.g. the valve's parameters).

    Returns
    -------
    GainFit

    Raises
    ------
    ParameterError
        Bad data, too few usable points, or a best fit at the edge of the range of
        :class:`SimplifiedGains` (the model cannot represent the data); the message names
        ``source``.
    """
    from scipy.optimize import least_squares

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
        raise ParameterError(f"only {xs.size} usable fit points in {source}; need at least "
                             f"{2 * n_par}")

    # the fitted parameters are logarithms, boxed inside the gains' table (GP <= its upper
    # bound is xSS >= PSR_nom/GP_max) so that exp() can neither overflow nor leave the table
    b_gp, b_gq, b_clk = _gain_bounds("gp"), _gain_bounds("gq"), _gain_bounds("clk")
    shrink = 1e-9  # keep exp(ln x) inside closed bounds despite rounding
    lo = [math.log(psr_nom / b_gp.hi) + shrink, math.log(_GQ_FLOOR)]
    hi = [math.log(_XSS_CEIL), math.log(b_gq.hi) - shrink]
    if fit_clk:
        lo.append(math.log(_CLK_FLOOR))
        hi.append(math.log(b_clk.hi) - shrink)
    clk0 = start.clk
    p0 = [math.log(start.xss), math.log(start.gq)]
    if fit_clk:
        p0.append(math.log(max(clk0, _CLK_START)))
    # a start outside the box (e.g. gains of another PSR_nom) is moved just inside it
    p0 = [min(max(v, a + 1e-6), b - 1e-6) for v, a, b in zip(p0, lo, hi, strict=True)]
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

    sol = least_squares(residual, np.array(p0), bounds=(lo, hi), method="trf", x_scale=1.0,
                        xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000)
    xss, gq, clk = unpack(sol.x)
    for k, what in enumerate(("GP = PSR_nom/xSS", "GQ")):
        # a best fit on the edge of the box: the model cannot represent these data
        if min(sol.x[k] - lo[k], hi[k] - sol.x[k]) < 1e-6:
            value = psr_nom / xss if k == 0 else gq
            allowed = (f"{b_gp} Pa/m, xSS <= {_XSS_CEIL:g} m" if k == 0
                       else f"[{_GQ_FLOOR:g}, {b_gq.hi:g}] m^2/s")
            raise ParameterError(
                f"fitting model {m.name} to {source} drives {what} to the edge of the "
                f"simplified models' range ({what.split(' ')[0]} = {value:.3g}, allowed "
                f"{allowed}); {_CANNOT}")
    res = residual(sol.x)
    rms = float(np.sqrt(np.mean(res * res)))
    success = bool(sol.success and math.isfinite(rms))
    gains = SimplifiedGains.from_xss(xss, gq, clk, psr_nom, pvap, ql=start.ql,
                                     ql_clk=start.ql_clk)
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
        :func:`default_fit_grid` with xs_max = 5e-4 m and qj_max = 0.89·GQ·xs_max (the analytic
        GQ; 2.5e-4 m^3/s for the default valve), so that the flows stay within what the valve
        can pass.
    start : SimplifiedGains, optional
        Starting point; default the analytic gains (:func:`analytic_gains`).

    Returns
    -------
    GainFit
        Gains, RMS of (P12_model − P12_HF)/PSR, points used, success flag and message.

    Raises
    ------
    ParameterError
        Naming the valve's parameters when the analytic start or the fitted gains leave the
        simplified models' range, or when too few HF map points are usable.
    """
    _check_types(geometry, fluid, supply)
    start = analytic_gains(geometry, fluid, supply) if start is None else start
    if not isinstance(start, SimplifiedGains):
        raise ParameterError(f"start must be SimplifiedGains, got {type(start).__name__}")
    xs_max = 5e-4
    dxs, dqj = default_fit_grid(xs_max, _QJ_FRAC * start.gq * xs_max)
    xs = dxs if xs is None else _axis(xs, "xs", "m")
    qj = dqj if qj is None else _axis(qj, "qj", "m^3/s")
    psr = supply.psr_nom
    xg, qg = np.meshgrid(xs, qj, indexing="ij")
    p1, p2, flag = _hf.static_map(xg, qg, supply.pr + psr, supply.pr,
                                  _hf.hf_args(geometry, fluid))
    p12 = p1 - p2
    deep = np.abs(p12) > _P12_LIMIT * psr
    keep = (flag == _hf.OK) & ~deep
    source = f"the HF static map of the valve with {_valve_text(geometry, fluid, supply)}"
    n_par = 3 if fit_clk else 2
    if keep.sum() < 2 * n_par:
        raise ParameterError(
            f"only {int(keep.sum())} usable fit points among the {keep.size} points of "
            f"{source} ({int(np.sum(flag == _hf.CAVITATED))} at the cavitation floor, "
            f"{int(np.sum(flag == _hf.NOT_CONVERGED))} not converged, "
            f"{int(np.sum(deep & (flag == _hf.OK)))} beyond {_P12_LIMIT:g}·PSR); need at "
            f"least {2 * n_par}: give xs and qj grids inside the valve's operating range "
            f"(grid xs in [{xs.min():.3g}, {xs.max():.3g}] m, qj in [{qj.min():.3g}, "
            f"{qj.max():.3g}] m^3/s)")
    p12 = np.where(keep, p12, np.nan)  # fit_gains_to_data drops the non-finite points
    return fit_gains_to_data(xg, qg, psr, p12, model=model, fit_clk=fit_clk, start=start,
                             psr_nom=psr, pvap=fluid.pvap, source=source)
