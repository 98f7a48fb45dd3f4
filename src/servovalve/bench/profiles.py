"""Time profiles of the bench inputs: piecewise-linear tables where a repeated time is a step.

A :class:`Profile` holds breakpoints (t_k, v_k) with non-decreasing times. Between breakpoints
the value is linear; before the first and after the last it is held. Two equal times make a step:
the value jumps from the first to the second at that instant. The compiled bench evaluates the
profile with a moving index (profiles are monotone in time, so no search is needed) and a
precomputed slope per segment, so a look-up costs one multiply-add and no division.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._jit import njit
from ..params import ParameterError

__all__ = ["Profile", "profile_value"]


@dataclass(frozen=True)
class Profile:
    """Piecewise-linear signal of time.

    Parameters
    ----------
    t : array_like
        Breakpoint times [s], non-decreasing; a repeated time makes a step.
    v : array_like
        Values at the breakpoints, in the signal's SI unit.
    name : str
        Signal name used in error messages (e.g. ``"profiles.fr"``).
    unit : str
        SI unit of the values, for messages and plots.
    """

    t: np.ndarray
    v: np.ndarray
    name: str = "profile"
    unit: str = ""

    def __post_init__(self) -> None:
        t = np.atleast_1d(np.asarray(self.t, dtype=float))
        v = np.atleast_1d(np.asarray(self.v, dtype=float))
        where = self.name
        if t.ndim != 1 or t.shape != v.shape or t.size == 0:
            raise ParameterError(
                f"{where}: t and v must be 1-D of equal non-zero length (got {t.shape}, {v.shape})"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            raise ParameterError(f"{where}: times and values must be finite numbers")
        if np.any(np.diff(t) < 0):
            k = int(np.argmax(np.diff(t) < 0))
            raise ParameterError(
                f"{where}: times must be non-decreasing (t[{k}] = {t[k]:g} s > "
                f"t[{k + 1}] = {t[k + 1]:g} s)"
            )
        if np.any((t[2:] == t[1:-1]) & (t[1:-1] == t[:-2])):
            raise ParameterError(f"{where}: a time may repeat at most twice (one step)")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "v", v)

    # -- constructors ---------------------------------------------------------------------
    @classmethod
    def constant(cls, value: float, name: str = "profile", unit: str = "") -> Profile:
        return cls(np.array([0.0]), np.array([float(value)]), name, unit)

    @classmethod
    def steps(cls, initial: float, steps: Sequence[Sequence[float]], name: str = "profile",
              unit: str = "") -> Profile:
        """Level changes: ``steps = [(t1, v1), (t2, v2), ...]`` starting from ``initial``."""
        t, v = [0.0], [float(initial)]
        for item in steps:
            if len(item) != 2:
                raise ParameterError(f"{name}: each step must be [time, value], got {item!r}")
            ts, vs = float(item[0]), float(item[1])
            t += [ts, ts]
            v += [v[-1], vs]
        return cls(np.array(t), np.array(v), name, unit)

    # -- evaluation -----------------------------------------------------------------------
    def __call__(self, t: np.ndarray | float) -> np.ndarray | float:
        """Evaluate at ``t`` [s] (right-continuous at steps, like the bench) [unit].

        A scalar ``t`` gives a float, an array an array.
        """
        tp, vp, sp = self.arrays()
        if np.ndim(t) == 0:  # scalar fast path: set-up code calls this per run
            tf = float(t)
            if tf < tp[0]:
                return float(vp[0])
            i = int(np.searchsorted(tp, tf, side="right")) - 1
            return float(vp[i] + sp[i] * (tf - tp[i]))
        t = np.asarray(t, dtype=float)
        idx = np.clip(np.searchsorted(tp, t, side="right") - 1, 0, tp.size - 1)
        out = vp[idx] + sp[idx] * (t - tp[idx])
        return np.where(t < tp[0], vp[0], out)

    def slopes(self) -> np.ndarray:
        """Slope of each segment [unit/s]; zero after the last breakpoint and across steps."""
        dt = np.diff(self.t)
        dv = np.diff(self.v)
        s = np.zeros(self.t.size)
        with np.errstate(divide="ignore", invalid="ignore"):
            s[:-1] = np.where(dt > 0, dv / np.where(dt > 0, dt, 1.0), 0.0)
        return s

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t, v, slope) contiguous float64 arrays for the compiled bench (computed once)."""
        cached = self.__dict__.get("_arrays")
        if cached is None:
            cached = (np.ascontiguousarray(self.t), np.ascontiguousarray(self.v),
                      np.ascontiguousarray(self.slopes()))
            for a in cached:
                a.flags.writeable = False
            object.__setattr__(self, "_arrays", cached)
        return cached

    def min(self) -> float:
        return float(self.v.min())

    def max(self) -> float:
        return float(self.v.max())

    def to_dict(self) -> dict[str, list[float]]:
        return {"t": self.t.tolist(), "v": self.v.tolist()}


@njit(cache=True, inline="always")
def profile_value(t, tp, vp, sp, idx):
    """Value of a profile at time ``t`` with moving index ``idx``; returns (value, new_idx).

    ``t`` must not decrease between calls. A breakpoint is taken as reached when t is within a
    relative 1e-9 of it, so a step at 0.2 s fires at step n = 0.2/dt despite rounding of n*dt.
    """
    n = tp.shape[0]
    tt = t * (1.0 + 1e-9) + 1e-15
    while idx + 1 < n and tt >= tp[idx + 1]:
        idx += 1
    if tt < tp[0]:
        return vp[0], idx
    return vp[idx] + sp[idx] * (t - tp[idx]), idx
