r"""Simplified valve models, pressure formulation P12 = f(xS, QJ, PSR) (paper Eq. 1-8).

Every model here is written once, in the affine-with-saturation form

.. math:: P_{12} = \mathrm{clip}(\alpha(x_S, P_{SR}) - \beta(x_S, P_{SR})\,Q_J,\ \pm P_{sat})

which is algebraically identical to the paper's equation (the tests check each model against a
literal transcription of the paper). One form serves two uses: the characteristic maps evaluate it
directly, and the EHA bench solves the implicit jack-velocity update in closed form from
(alpha, beta, Psat) — the pressure models are stiff (see docs/theory.md).

With u = (xS/xSS)·PSR − GPQ·QJ and L = 1 + GPQ·CLk:

========  =========================================================  ===========================
model     paper equation                                             (alpha, beta, Psat)
========  =========================================================  ===========================
linear    P12 = GP (xS − QJ/GQ)                            (Eq. 2)   (GP xS, GPQ, inf)
A         P12 = u / L                                      (Eq. 3)   (xS PSR/(xSS L), GPQ/L, inf)
C1        P12 = sgn(u) min(PSR, |u|) / L                   (Eq. 4)   (.., .., PSR/L)
C2        P12 = sgn(u/L) min(PSR, |u/L|)                   (Eq. 5)   (.., .., PSR)
C3        P12 = sgn(u) min(PSR,|u|) / (1 + GPQ CLk xSS/max(|xS|,xSS))  (Eq. 6)
C5        P12 = xSt PSR / (max(|xS|,xSS) + GPQ CLk xSS),
          xSt = xS − QJ GPQ xSS / max(PSR, Pvap)  (Eq. 7-8)  (xS PSR/D, GPQ xSS PSR/(P* D), inf)
========  =========================================================  ===========================

**Typo in the paper:** Eqs. 4-6 print ``max(PSR, |...|)``; with ``max`` the magnitude of P12 could
never fall below PSR, contradicting the text ("restricting the controlled differential pressure to
PSR"). We implement ``min``. ``max(|xS|, xSS)`` in Eqs. 6-7 is correct as printed.

All kernels are numba-compiled scalar functions of floats; ``*_ufunc`` versions broadcast over
numpy arrays without a Python loop per point.
"""

from __future__ import annotations

import math

from .._jit import njit, vectorize

# Codes of the valve laws, as the registry entries give them (declared there once).
from .registry import MODELS as _M  # noqa: E402

LINEAR, MODEL_A, C1, C2, C3, C5 = (_M[n].code for n in ("linear", "a", "c1", "c2", "c3", "c5"))

_SIG = ["float64(int64, " + ", ".join(["float64"] * 8) + ")"]


@njit(cache=True, inline="always")
def fmax(a, b):
    """max(a, b) written as a select: numba's builtin ``max`` is a call, which stops LLVM from
    vectorising the batch loops over lanes."""
    return a if a > b else b


@njit(cache=True, inline="always")
def pressure_terms(code, xs, psr, gp, gq, xss, clk, pvap):
    """The valve law of pressure model ``code``, written once, as P12 = clip((na − nb·QJ)/d,
    ±psat): returns (na, nb, d, psat).

    Numerator and denominator are kept apart so that the bench, which solves the jack speed
    from this law, divides once per step (a division on the step's dependency chain costs more
    than the whole model).

    Parameters
    ----------
    code : int
        Model code (``LINEAR`` ... ``C5``).
    xs : float
        Spool displacement [m].
    psr : float
        Supply minus return pressure [Pa].
    gp, gq, xss, clk, pvap : float
        GP [Pa/m], GQ [m^2/s], xSS [m], CLk [m^3/(s Pa)], Pvap [Pa].

    Returns
    -------
    na : float
        d times the zero-flow pressure alpha [Pa·(unit of d)].
    nb : float
        d times the counter-reaction beta = dP12/dQJ (magnitude) [Pa s/m^3·(unit of d)].
    d : float
        Common denominator, > 0.
    psat : float
        Saturation magnitude [Pa] (``inf`` when the model does not saturate).
    """
    gpq = gp / gq
    if code == LINEAR:
        return gp * xs, gpq, 1.0, math.inf
    m = fmax(abs(xs), xss)
    if code == C5:
        # xSt = xS − QJ·GPQ·xSS/P*;  P12 = xSt·PSR/(max(|xS|, xSS) + GPQ·CLk·xSS)
        return xs * psr, gpq * xss * (psr / fmax(psr, pvap)), m + gpq * clk * xss, math.inf
    if code == C3:
        # saturation inside the leakage block: 1/(1 + GPQ·CLk·xSS/m) = m/(m + GPQ·CLk·xSS)
        e = m + gpq * clk * xss
        return xs * psr * m, gpq * xss * m, xss * e, psr * (m / e)
    # A, C1, C2: u/L with u = xS·PSR/xSS − GPQ·QJ, L = 1 + GPQ·CLk
    lk = 1.0 + gpq * clk
    if code == MODEL_A:
        return xs * psr, gpq * xss, xss * lk, math.inf
    if code == C2:
        return xs * psr, gpq * xss, xss * lk, psr
    # C1: saturation upstream of the leakage block
    return xs * psr, gpq * xss, xss * lk, psr / lk


@njit(cache=True, inline="always")
def pressure_affine(code, xs, psr, gp, gq, xss, clk, pvap):
    """Affine-saturated form of pressure model ``code``: returns (alpha, beta, psat), with
    P12 = clip(alpha − beta·QJ, ±psat) (see :func:`pressure_terms`).

    Returns
    -------
    alpha : float
        Zero-flow pressure before saturation [Pa].
    beta : float
        Flow counter-reaction dP12/dQJ (magnitude) [Pa s/m^3].
    psat : float
        Saturation magnitude [Pa] (``inf`` when the model does not saturate).
    """
    na, nb, d, psat = pressure_terms(code, xs, psr, gp, gq, xss, clk, pvap)
    r = 1.0 / d
    return na * r, nb * r, psat


@njit(cache=True, inline="always")
def clip_pressure(p, psat):
    """Saturate ``p`` to [-psat, psat] [Pa]."""
    # two selects, no branches: saturation is data-dependent, and mispredicted branches cost
    # more than the whole model
    # (and a NaN propagates instead of becoming a plausible saturated value)
    q = -psat if p < -psat else p
    return psat if q > psat else q


@njit(cache=True)
def pressure_p12(code, xs, qj, psr, gp, gq, xss, clk, pvap):
    """Controlled differential pressure P1 − P2 of pressure model ``code`` [Pa].

    Parameters
    ----------
    code : int
        Model code.
    xs : float
        Spool displacement [m]; positive opens supply to port 1.
    qj : float
        Regulated flow out of port 1 [m^3/s].
    psr : float
        Supply minus return pressure [Pa].
    gp, gq, xss, clk, pvap : float
        Gains, see :func:`pressure_affine`.
    """
    a, b, s = pressure_affine(code, xs, psr, gp, gq, xss, clk, pvap)
    return clip_pressure(a - b * qj, s)


def pressure_partials(code, xs, qj, psr, gp, gq, xss, clk, pvap):
    """Partials of the pressure law of :func:`pressure_terms`, written beside it (theory.md §3.4).

    With m = max(|xS|, xSS) (dm/dxS = sgn(xS) beyond the null band, 0 inside) and
    P* = max(PSR, Pvap); valid where the law is not saturated (|P12| < psat).

    Returns
    -------
    dp_dxs : float
        ∂P12/∂xS [Pa/m].
    dp_dqj : float
        ∂P12/∂QJ [Pa s/m^3] (< 0: the counter-reaction).
    dp_dpsr : float
        ∂P12/∂PSR [-].
    p_free : float
        P12 before saturation [Pa].
    psat : float
        Saturation magnitude [Pa].

    Raises
    ------
    ValueError
        ``code`` is no pressure law's code.
    """
    if code not in (LINEAR, MODEL_A, C1, C2, C3, C5):
        raise ValueError(f"no pressure law has code {code}")
    gpq = gp / gq
    na, nb, d, psat = pressure_terms(code, xs, psr, gp, gq, xss, clk, pvap)
    p_free = (na - nb * qj) / d
    mm = max(abs(xs), xss)
    dm = math.copysign(1.0, xs) if abs(xs) > xss else 0.0
    if code == LINEAR:
        return gp, -gpq, 0.0, p_free, psat
    if code == C5:
        pst = max(psr, pvap)
        dpst = 1.0 if psr > pvap else 0.0
        dd = mm + gpq * clk * xss
        nbv = gpq * xss * psr / pst
        dnb = gpq * xss * (1.0 / pst - psr * dpst / (pst * pst))
        return (psr - p_free * dm) / dd, -nbv / dd, (xs - qj * dnb) / dd, p_free, psat
    if code == C3:
        ee = mm + gpq * clk * xss
        fx = (psr * mm + xs * psr * dm - gpq * xss * dm * qj) / (xss * ee) - p_free * dm / ee
        return fx, -gpq * mm / ee, xs * mm / (xss * ee), p_free, psat
    lk = 1.0 + gpq * clk  # A, C1, C2: u/L
    return psr / (xss * lk), -gpq / lk, xs / (xss * lk), p_free, psat


def _p12(code, xs, qj, psr, gp, gq, xss, clk, pvap):  # pragma: no cover - compiled
    """Broadcasting version of :func:`pressure_p12` (``pressure_p12_ufunc``)."""
    a, b, s = pressure_affine(code, xs, psr, gp, gq, xss, clk, pvap)
    return clip_pressure(a - b * qj, s)


_UFUNCS = {"pressure_p12_ufunc": (_p12, _SIG)}


def __getattr__(name: str):
    # ufuncs are built (or loaded from the cache) on first use: a ufunc with explicit
    # signatures compiles at definition, which would put ~0.15 s on every import
    if name in _UFUNCS:
        fn, sig = _UFUNCS[name]
        uf = vectorize(sig, cache=True)(fn)
        globals()[name] = uf
        return uf
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
