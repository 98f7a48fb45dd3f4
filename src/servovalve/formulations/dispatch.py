"""Compile-time dispatch from a formulation's kernel code to its step functions.

The bench kernels are written once for every formulation; they call :func:`linearize`,
:func:`finish`, :func:`maxit` and :func:`tolerance` with the run's ``kind`` as a compile-time
literal, and these overloads pick the formulation module's functions while numba types the
kernel (no function pointers, everything inlined). The table :data:`KERNELS` is derived from
:data:`servovalve.formulations.FORMULATIONS`: a new formulation is one module plus one entry there.
"""

from __future__ import annotations

import importlib

from numba import types
from numba.extending import overload

from . import FORMULATIONS


def _kernels() -> dict[int, tuple]:
    table = {}
    for f in FORMULATIONS.values():
        mod = importlib.import_module(f.module)
        for kind, fin, it in f.kernels(mod):
            table[kind] = (mod.linearize, fin, it, getattr(mod, "tolerance", None),
                           mod.SATURATES)
    return table


#: kernel code -> (linearize, finish, iteration cap, tolerance or None, force bounded)
KERNELS = _kernels()


def _entry(kind):
    if not isinstance(kind, types.IntegerLiteral):
        raise TypeError("formulation kind must be a compile-time literal (use numba.literally)")
    try:
        return KERNELS[kind.literal_value]
    except KeyError:
        raise ValueError(f"no formulation has kernel code {kind.literal_value}") from None


def linearize(kind, c, xs, psr, xj, z, zi, v_est):  # pragma: no cover - compiled overload
    """Hydraulic force at the end of the step as clip((a − b·v')/d, lo, hi) and the terms for
    :func:`finish` (see the formulation modules)."""
    raise NotImplementedError


def finish(kind, c, aux, v, xs, psr, xj, z, zi):  # pragma: no cover - compiled overload
    """(new slots, P12, P1, P2, QJ, residual [Pa]) once the new jack speed ``v`` is known."""
    raise NotImplementedError


def maxit(kind):  # pragma: no cover - compiled overload
    """Iteration cap of the formulation's implicit solve (1: a closed-form step)."""
    raise NotImplementedError


def saturates(kind):  # pragma: no cover - compiled overload
    """Whether the formulation's piston force has bounds (``lo``, ``hi`` of :func:`linearize`
    finite); a compile-time constant."""
    raise NotImplementedError


def tolerance(kind, c, psr):  # pragma: no cover - compiled overload
    """Residual below which an iterated step is converged [Pa]."""
    raise NotImplementedError


@overload(linearize, prefer_literal=True, inline="always")
def _linearize(kind, c, xs, psr, xj, z, zi, v_est):
    fn = _entry(kind)[0]
    return lambda kind, c, xs, psr, xj, z, zi, v_est: fn(c, xs, psr, xj, z, zi, v_est)


@overload(finish, prefer_literal=True, inline="always")
def _finish(kind, c, aux, v, xs, psr, xj, z, zi):
    fn = _entry(kind)[1]
    return lambda kind, c, aux, v, xs, psr, xj, z, zi: fn(c, aux, v, xs, psr, xj, z, zi)


@overload(maxit, prefer_literal=True, inline="always")
def _maxit(kind):
    n = _entry(kind)[2]
    return lambda kind: n


@overload(saturates, prefer_literal=True, inline="always")
def _saturates(kind):
    s = bool(_entry(kind)[4])
    return lambda kind: s


@overload(tolerance, prefer_literal=True, inline="always")
def _tolerance(kind, c, psr):
    fn = _entry(kind)[3]
    if fn is None:
        return lambda kind, c, psr: 0.0
    return lambda kind, c, psr: fn(c, psr)
