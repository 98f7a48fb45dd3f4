r"""The torque-motor coil and its voltage amplifier: the current the EHSV sees.

L·di/dt = v − R·i, with the amplifier's voltage v = clip(Ka·(k_ref·i_c − i), ±v_max) for the
current command i_c (:class:`~servovalve.params.Coil`). The command is held over a step (the
controller's zero-order hold), so between two steps the coil is a linear first-order system,
updated exactly:

* voltage within its range: di/dt = −a·i + b·i_c with a = (R + Ka)/L, b = Ka·k_ref/L, so
  i⁺ = g·i_c + (i − g·i_c)·e^(−a·dt), g = b/a (the loop's static gain);
* voltage saturated at ±v_max: i⁺ = ±v_max/R + (i ∓ v_max/R)·e^(−(R/L)·dt).

A step that starts saturated takes the update closer to the present current of the two: the
true trajectory runs at the smaller of the two rates (the voltage is the smaller of the loop's
demand and the limit), so each update bounds it, and both are exact when the saturation holds
the whole step or not at all. Once within its range at a held command the voltage's magnitude
only falls, so a step that starts unsaturated stays so.

Off (``coil.on`` false) the EHSV sees the command itself; the bench's plain kernel (no EHSV
extras) compiles this out, the general one skips it by a branch (bit-identical either way).
"""

from __future__ import annotations

import math

import numpy as np
from numba import types
from numba.extending import overload

from .._jit import njit
from ..params import Coil, coil_electrics
from .layout import prm

__all__ = ["coil_values", "coil_update", "coil_current", "coil_response", "coil_rest"]

#: the packed coil constants (layout PARAMS), 0 when the coil is off
COIL_PARAMS = ("coil", "coil_ea", "coil_g", "coil_er", "coil_kv", "coil_kvi", "coil_vmax",
               "coil_iv")


def coil_values(coil: Coil | None, dt: float) -> dict[str, float]:
    """The packed constants of the coil for a step ``dt`` [s] (all 0 when off)."""
    if coil is None or not coil.on:
        return dict.fromkeys(COIL_PARAMS, 0.0)
    r, ka, k_ref = coil_electrics(coil.r20, coil.inductance, coil.alpha, coil.temperature,
                                  coil.bandwidth)
    return dict(zip(COIL_PARAMS, coil_packed(r, coil.inductance, ka, k_ref, coil.v_max, dt),
                    strict=True))


def coil_packed(r: float, ll: float, ka: float, k_ref: float, v_max: float, dt: float
                ) -> tuple[float, ...]:
    """The packed constants of a coil that is on (:data:`COIL_PARAMS` order) from its
    resistance ``r`` [Ohm], inductance ``ll`` [H], amplifier gain ``ka`` [V/A], reference
    scaling ``k_ref`` [-] and voltage limit ``v_max`` [V], for a step ``dt`` [s]. Plain floats
    (the native export compiles it)."""
    a = (r + ka) / ll
    return (1.0, math.exp(-a * dt), ka * k_ref / (r + ka), math.exp(-r / ll * dt), ka * k_ref,
            ka, v_max, v_max / r)


@njit(cache=True, inline="always")
def coil_update(i, ic, ea, g, er, kv, kvi, vmax, iv):
    """The coil current after one step [A] from ``i`` with the command ``ic`` held: the exact
    update of the module docstring (constants of :func:`coil_values`)."""
    lin = g * ic + (i - g * ic) * ea
    v = kv * ic - kvi * i
    if v > vmax:
        sat = iv + (i - iv) * er
        return sat if sat < lin else lin
    if v < -vmax:
        sat = -iv + (i + iv) * er
        return sat if sat > lin else lin
    return lin


def coil_current(plays, c, ic, i):  # pragma: no cover - replaced by the overload
    """The current the EHSV sees after this step [A]: the coil's (from ``i``, command ``ic``)
    when ``coil.on``, else the command. ``plays`` = 0 (the plain kernel) compiles it out."""
    raise NotImplementedError


@overload(coil_current, prefer_literal=True, inline="always")
def _coil_current(plays, c, ic, i):
    if isinstance(plays, types.IntegerLiteral) and plays.literal_value == 0:
        return lambda plays, c, ic, i: ic

    def impl(plays, c, ic, i):
        if prm(c, "coil") == 0.0:
            return ic
        return coil_update(i, ic, prm(c, "coil_ea"), prm(c, "coil_g"), prm(c, "coil_er"),
                           prm(c, "coil_kv"), prm(c, "coil_kvi"), prm(c, "coil_vmax"),
                           prm(c, "coil_iv"))

    return impl


@njit(cache=True)
def _run(i0, ic, ea, g, er, kv, kvi, vmax, iv, out):
    i = i0
    for n in range(ic.shape[0]):
        i = coil_update(i, ic[n], ea, g, er, kv, kvi, vmax, iv)
        out[n] = i


def coil_response(coil: Coil, command, dt: float, i0: float = 0.0, *, open_loop: bool = False
                  ) -> np.ndarray:
    """The coil current [A] after each step for a record of commands (the bench's update).

    Parameters
    ----------
    coil : Coil
        The coil and its amplifier (``on`` is not required: the electrics are driven anyway).
    command : array_like (n,)
        Current command [A] held over step k (or, ``open_loop``, the coil voltage [V]).
    dt : float
        Step [s].
    i0 : float
        Coil current at t = 0 [A].
    open_loop : bool
        Drive the coil with a voltage (no current loop; ``command`` in V, within ±v_max): the
        ISO 10770 electrical tests.
    """
    cmd = np.ascontiguousarray(command, dtype=float)
    r, ll = coil.resistance, coil.inductance
    if open_loop:
        cmd = np.clip(cmd, -coil.v_max, coil.v_max)
        # v = kv·u − 0·i with kv = 1: the voltage itself; the loop's update is the R-L one
        e = math.exp(-r / ll * dt)
        args = (e, 1.0 / r, e, 1.0, 0.0, math.inf, coil.v_max / r)
    else:
        v = coil_values(coil.replace(on=True), dt)
        args = tuple(v[k] for k in COIL_PARAMS[1:])
    out = np.empty(cmd.shape[0])
    _run(float(i0), cmd, *args, out)
    return out


def coil_rest(coil: Coil | None, command: float) -> float:
    """The coil current at rest for a held command [A]: the loop's static gain times it, or the
    command when the coil is off (the voltage within its range)."""
    if coil is None or not coil.on:
        return float(command)
    r, ka, k_ref = coil_electrics(coil.r20, coil.inductance, coil.alpha, coil.temperature,
                                  coil.bandwidth)
    return float(coil_rest_current(r, ka, k_ref, coil.v_max, command))


def coil_rest_current(r: float, ka: float, k_ref: float, v_max: float, command: float
                      ) -> float:
    """The current at rest [A] of a coil that is on (values as :func:`coil_packed`) for a held
    ``command`` [A]. Plain floats (the native export compiles it)."""
    g = ka * k_ref / (r + ka)
    i = g * command
    v = ka * k_ref * command - ka * i
    if abs(v) > v_max:  # the amplifier cannot hold it: the voltage limit sets the current
        i = math.copysign(v_max, v) / r
    return i
