"""Compile-time dispatch from a formulation's kernel code to its step functions.

The bench kernels are written once for every formulation; they call :func:`linearize`,
:func:`finish`, :func:`maxit` and :func:`tolerance` with the run's ``kind`` as a compile-time
literal, and these overloads pick the formulation module's functions while numba types the
kernel (no function pointers, everything inlined). The kernel code is looked up in
:data:`servovalve.formulations.FORMULATIONS` when numba types the call, not in a table frozen at
import: a formulation registered at run time (:func:`servovalve.formulations.register`), from any
module, compiles into the bench kernels like the built-in ones.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping

from numba import types
from numba.extending import overload

from . import kind_owner

#: A kernel code plus this is the same scheme with lines between valve and jack (the
#: formulation's ``linearize_line`` / ``finish_line`` hooks, :mod:`.line`).
LINE_OFFSET = 10_000_000


def kernel_entry(code: int) -> tuple:
    """(linearize, finish, iteration cap, tolerance or None, force bounded, module, lines) of
    kernel code ``code``, from the formulation registered with it (``lines``: a code of
    :data:`LINE_OFFSET` and above, whose hooks take the line states too)."""
    lines = int(code) >= LINE_OFFSET
    base = int(code) - LINE_OFFSET if lines else int(code)
    owner = kind_owner(base)
    if owner is None:
        raise ValueError(f"no formulation has kernel code {code}")
    f, (_name, _code, fin, cap) = owner
    mod = importlib.import_module(f.module)
    if lines:
        if not hasattr(mod, "linearize_line") or getattr(mod, cap) != 1:
            raise ValueError(f"kernel code {code}: scheme {_name!r} of formulation {f.name} "
                             "has no line variant")
        return (mod.linearize_line, mod.finish_line, 1, None, mod.SATURATES, mod, True)
    return (mod.linearize, getattr(mod, fin), getattr(mod, cap), getattr(mod, "tolerance", None),
            mod.SATURATES, mod, False)


class _Kernels(Mapping):
    """Kernel code -> :func:`kernel_entry`, over the formulations registered at the time of the
    lookup (a live view: iterating it after a :func:`~servovalve.formulations.register` includes
    the new codes)."""

    def __getitem__(self, code: int) -> tuple:
        try:
            return kernel_entry(code)
        except ValueError:
            raise KeyError(code) from None

    def __iter__(self) -> Iterator[int]:
        from . import FORMULATIONS

        return iter([s[1] for f in FORMULATIONS.values() for s in f.schemes])

    def __len__(self) -> int:
        return len(list(iter(self)))


#: kernel code -> (linearize, finish, iteration cap, tolerance or None, force bounded, module,
#: lines)
KERNELS: Mapping[int, tuple] = _Kernels()


def _entry(kind):
    if not isinstance(kind, types.IntegerLiteral):
        raise TypeError("formulation kind must be a compile-time literal (use numba.literally)")
    return kernel_entry(kind.literal_value)


def linearize(kind, c, xs, psr, xj, z, zi, v_est, zl):  # pragma: no cover - compiled overload
    """Hydraulic force at the end of the step as clip((a − b·v')/d, lo, hi) and the terms for
    :func:`finish` (see the formulation modules); ``zl`` the line states (read by line kernels
    only)."""
    raise NotImplementedError


def finish(kind, c, aux, v, xs, psr, xj, z, zi, zl):  # pragma: no cover - compiled overload
    """(new slots, P12, P1, P2, QJ, residual [Pa], new line states, PJ1, PJ2 [Pa]) once the new
    jack speed ``v`` is known; without lines the line states pass through and the chambers'
    pressures PJ1, PJ2 are the ports' P1, P2."""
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


def edge_flows(kind, xs, p1, p2, ps, pr, a):  # pragma: no cover - compiled overload
    """Edge flows (S1, 1R, S2, 2R) [m^3/s] of a formulation with four metering edges."""
    raise NotImplementedError


@overload(linearize, prefer_literal=True, inline="always")
def _linearize(kind, c, xs, psr, xj, z, zi, v_est, zl):
    e = _entry(kind)
    fn = e[0]
    if e[6]:
        return lambda kind, c, xs, psr, xj, z, zi, v_est, zl: fn(c, xs, psr, xj, z, zi, v_est,
                                                                  zl)
    return lambda kind, c, xs, psr, xj, z, zi, v_est, zl: fn(c, xs, psr, xj, z, zi, v_est)


@overload(finish, prefer_literal=True, inline="always")
def _finish(kind, c, aux, v, xs, psr, xj, z, zi, zl):
    e = _entry(kind)
    fn = e[1]
    if e[6]:
        return lambda kind, c, aux, v, xs, psr, xj, z, zi, zl: fn(c, aux, v, xs, psr, xj, z, zi,
                                                                  zl)

    def impl(kind, c, aux, v, xs, psr, xj, z, zi, zl):
        zn, p12, p1, p2, qj, res = fn(c, aux, v, xs, psr, xj, z, zi)
        return zn, p12, p1, p2, qj, res, zl, p1, p2
    return impl


@overload(maxit, prefer_literal=True, inline="always")
def _maxit(kind):
    n = _entry(kind)[2]
    return lambda kind: n


@overload(saturates, prefer_literal=True, inline="always")
def _saturates(kind):
    s = bool(_entry(kind)[4])
    return lambda kind: s


def lines(kind):  # pragma: no cover - compiled overload
    """Whether kernel ``kind`` has lines between valve and jack; a compile-time constant."""
    raise NotImplementedError


@overload(lines, prefer_literal=True, inline="always")
def _lines(kind):
    s = bool(_entry(kind)[6])
    return lambda kind: s


@overload(tolerance, prefer_literal=True, inline="always")
def _tolerance(kind, c, psr):
    fn = _entry(kind)[3]
    if fn is None:
        return lambda kind, c, psr: 0.0
    return lambda kind, c, psr: fn(c, psr)


@overload(edge_flows, prefer_literal=True)
def _edge_flows(kind, xs, p1, p2, ps, pr, a):
    mod = _entry(kind)[5]
    fn = getattr(mod, "edge_flows", None)
    if fn is None:
        raise ValueError(f"formulation module {mod.__name__} has no edge_flows hook")
    return lambda kind, xs, p1, p2, ps, pr, a: fn(xs, p1, p2, ps, pr, a)
