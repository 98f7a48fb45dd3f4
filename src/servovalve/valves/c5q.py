r"""Model C5q: flow formulation QJ = f(xS, P12, PSR) with hydraulic capacity (paper §4).

The paper gives C5q in words and a block diagram only. The unique flow-formulation inverse of C5
consistent with every statement in the paper is, with P* = max(PSR, Pvap),

.. math::

    Q_J = \frac{P^* x_S - P_{12}\,(\max(|x_S|, x_{SS}) + G_{PQ} C_{Lk} x_{SS})}{G_{PQ} x_{SS}}
        = K_q x_S - K_c P_{12}

i.e. Merritt's linearised valve with operating-point gains K_q = P*/(GPQ xSS) [m^2/s] and
K_c = max(|xS|, xSS)/(GPQ xSS) + CLk [m^3/(s Pa)]. The −K_c P12 term is the paper's
"counter-reaction in flow rate".

The hydraulic capacity of lines and chambers closes the loop (continuity, [std]):

.. math::

    C_h(X_J)\,\dot P_{12} = Q_J - A_J \dot X_J,\qquad
    C_h = \frac{1}{\beta (1/V_1 + 1/V_2)},\quad V_{1,2} = V_0 \pm A_J X_J

equivalently τ dP12/dt + P12 = P12_C5(xS, QJ = AJ DXJ) with τ = C_h/K_c — the paper's
"first-order lag in the leakage feedback loop". Its steady state is C5 exactly for PSR >= Pvap
(for PSR < Pvap it is C5·Pvap/PSR).
"""

from __future__ import annotations

import math

from .._jit import njit, vectorize
from .simplified import fmax

_SIG8 = ["float64(" + ", ".join(["float64"] * 8) + ")"]


@njit(cache=True, inline="always")
def c5q_k_parts(xs, xss, clk, g):
    """The two parts of C5q's K = max(|xS|, xSS) + CLk·g [m]: the spool's and the leakage's."""
    return fmax(abs(xs), xss), clk * g


@njit(cache=True, inline="always")
def c5q_terms(xs, psr, gp, gq, xss, clk, pvap):
    """The C5q law, written once: QJ = (P*·xS − K·P12)/g.

    Parameters
    ----------
    xs : float
        Spool displacement [m].
    psr : float
        Supply minus return pressure [Pa].
    gp, gq, xss, clk, pvap : float
        GP [Pa/m], GQ [m^2/s], xSS [m], CLk [m^3/(s Pa)], Pvap [Pa].

    Returns
    -------
    pstar : float
        P* = max(PSR, Pvap) [Pa].
    k : float
        K = max(|xS|, xSS) + CLk·g [m].
    g : float
        g = GPQ·xSS [Pa s/m^2]; Kq = P*/g, Kc = K/g.
    """
    g = gp / gq * xss
    m, kl = c5q_k_parts(xs, xss, clk, g)
    return fmax(psr, pvap), m + kl, g


@njit(cache=True, inline="always")
def c5q_gains(xs, psr, gp, gq, xss, clk, pvap):
    """Operating-point flow gain Kq = P*/g [m^2/s] and flow-pressure coefficient Kc = K/g
    [m^3/(s Pa)] of C5q (Merritt's linearised valve QJ = Kq·xS − Kc·P12)."""
    pstar, k, g = c5q_terms(xs, psr, gp, gq, xss, clk, pvap)
    return pstar / g, k / g


@njit(cache=True)
def c5q_flow(xs, p12, psr, gp, gq, xss, clk, pvap):
    """Regulated flow QJ of C5q [m^3/s] at spool position ``xs`` [m], load pressure ``p12`` [Pa]."""
    pstar, k, g = c5q_terms(xs, psr, gp, gq, xss, clk, pvap)
    return (pstar * xs - k * p12) / g


@njit(cache=True)
def c5q_steady_p12(xs, qj, psr, gp, gq, xss, clk, pvap):
    """Steady-state P12 of C5q [Pa] at delivered flow ``qj`` [m^3/s]: (P*·xS − g·QJ)/K."""
    pstar, k, g = c5q_terms(xs, psr, gp, gq, xss, clk, pvap)
    return (pstar * xs - g * qj) / k


def c5q_partials(xs, p12, psr, gp, gq, xss, clk, pvap):
    """Partials of :func:`c5q_flow`, written beside it: (∂QJ/∂xS [m^2/s],
    −∂QJ/∂P12 [m^3/(s Pa)], ∂QJ/∂PSR [m^3/(s Pa)]) (dm/dxS = sgn(xS) beyond the null band,
    0 inside; ∂P*/∂PSR = 1 above Pvap, 0 below)."""
    g = gp / gq * xss
    pst = max(psr, pvap)
    dm = math.copysign(1.0, xs) if abs(xs) > xss else 0.0
    k = max(abs(xs), xss) + clk * g
    return (pst - p12 * dm) / g, k / g, (xs if psr > pvap else 0.0) / g


@njit(cache=True)
def capacity(xj, a1, a2, v0, beta, variable):
    """Hydraulic capacity C_h = 1/(β (1/V1 + 1/V2)) of the two chambers [m^3/Pa].

    Parameters
    ----------
    xj : float
        Jack position from mid-stroke [m].
    a1, a2 : float
        Piston areas [m^2].
    v0 : float
        Chamber volume at mid-stroke including pipes [m^3].
    beta : float
        Effective bulk modulus [Pa].
    variable : bool
        If False, evaluate at mid-stroke (constant capacity).
    """
    x = xj if variable else 0.0
    v1 = v0 + a1 * x
    v2 = v0 - a2 * x
    return v1 * v2 / (beta * (v1 + v2))


@njit(cache=True)
def c5q_dp12dt(xs, p12, psr, q_load, ch, gp, gq, xss, clk, pvap):
    """Capacity dynamics dP12/dt = (QJ − q_load)/C_h [Pa/s].

    ``q_load`` = AJ·DXJ is the flow absorbed by the moving piston [m^3/s]; ``ch`` [m^3/Pa].
    """
    return (c5q_flow(xs, p12, psr, gp, gq, xss, clk, pvap) - q_load) / ch


def _flow(xs, p12, psr, gp, gq, xss, clk, pvap):  # pragma: no cover - compiled
    """Broadcasting version of :func:`c5q_flow` (``c5q_flow_ufunc``)."""
    return c5q_flow(xs, p12, psr, gp, gq, xss, clk, pvap)


def _steady(xs, qj, psr, gp, gq, xss, clk, pvap):  # pragma: no cover - compiled
    """Broadcasting version of :func:`c5q_steady_p12` (``c5q_steady_p12_ufunc``)."""
    return c5q_steady_p12(xs, qj, psr, gp, gq, xss, clk, pvap)


_UFUNCS = {"c5q_flow_ufunc": _flow, "c5q_steady_p12_ufunc": _steady}


def __getattr__(name: str):
    # built (or loaded from the cache) on first use, not at import (see simplified.py)
    if name in _UFUNCS:
        uf = vectorize(_SIG8, cache=True)(_UFUNCS[name])
        globals()[name] = uf
        return uf
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
