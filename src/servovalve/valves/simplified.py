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
def pressure_affine(code, xs, psr, gp, gq, xss, clk, pvap):
    """Affine-saturated form of pressure model ``code``: returns (alpha, beta, psat).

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
    alpha : float
        Zero-flow pressure before saturation [Pa].
    beta : float
        Flow counter-reaction dP12/dQJ (magnitude) [Pa s/m^3].
    psat : float
        Saturation magnitude [Pa] (``inf`` when the model does not saturate).
    """
    gpq = gp / gq
    if code == LINEAR:
        return gp * xs, gpq, math.inf
    if code == C5:
        d = fmax(abs(xs), xss) + gpq * clk * xss
        # two independent divisions rather than a chain of three: they sit on the latency-bound
        # dependency chain of the bench step
        return xs * (psr / d), gpq * xss * psr / (fmax(psr, pvap) * d), math.inf
    # A, C1, C2, C3 share u/L; one reciprocal instead of three divisions (map throughput)
    if code == C3:
        inv = 1.0 / (1.0 + gpq * clk * xss / fmax(abs(xs), xss))
    else:
        inv = 1.0 / (1.0 + gpq * clk)
    alpha = xs * (psr / xss) * inv
    beta = gpq * inv
    if code == MODEL_A:
        return alpha, beta, math.inf
    if code == C2:
        return alpha, beta, psr
    # C1 and C3: saturation upstream of the leakage block
    return alpha, beta, psr * inv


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


@vectorize(_SIG, cache=True)
def pressure_p12_ufunc(code, xs, qj, psr, gp, gq, xss, clk, pvap):  # pragma: no cover - compiled
    """Broadcasting version of :func:`pressure_p12`."""
    a, b, s = pressure_affine(code, xs, psr, gp, gq, xss, clk, pvap)
    return clip_pressure(a - b * qj, s)
