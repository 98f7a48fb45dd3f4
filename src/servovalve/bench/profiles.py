"""Time profiles of the bench inputs: piecewise-linear tables where a repeated time is a step.

A :class:`Profile` holds breakpoints (t_k, v_k) with non-decreasing times. Between breakpoints
the value is linear; before the first and after the last it is held. Two equal times make a step:
the value jumps from the first to the second at that instant. The compiled bench evaluates the
profile with a moving index (profiles are monotone in time, so no search is needed) and a
precomputed slope per segment, so a look-up costs one multiply-add and no division.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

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
        where = self.name
        try:
            # own copies, read-only: a Profile is shared (the paper's is cached) and immutable
            t = np.array(self.t, dtype=float, ndmin=1)
            v = np.array(self.v, dtype=float, ndmin=1)
        except (TypeError, ValueError):
            raise ParameterError(f"{where}: t and v must be lists of numbers [s] and "
                                 f"[{self.unit or 'SI'}]") from None
        if t.ndim != 1 or t.shape != v.shape or t.size == 0:
            raise ParameterError(
                f"{where}: t and v must be 1-D of equal non-zero length (got {t.shape}, {v.shape})"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            k = int(np.argmax(~(np.isfinite(t) & np.isfinite(v))))
            raise ParameterError(f"{where}: times and values must be finite numbers "
                                 f"(t[{k}] = {t[k]:g} s, v[{k}] = {v[k]:g} {self.unit})")
        if np.any(t < 0):
            k = int(np.argmax(t < 0))
            raise ParameterError(f"{where}: t[{k}] = {t[k]:g} s is negative; profile times "
                                 "count from the start of the run, t = 0 s")
        if np.any(np.diff(t) < 0):
            k = int(np.argmax(np.diff(t) < 0))
            raise ParameterError(
                f"{where}: times must be non-decreasing (t[{k}] = {t[k]:g} s > "
                f"t[{k + 1}] = {t[k + 1]:g} s)"
            )
        if np.any((t[2:] == t[1:-1]) & (t[1:-1] == t[:-2])):
            k = int(np.argmax((t[2:] == t[1:-1]) & (t[1:-1] == t[:-2])))
            raise ParameterError(f"{where}: t[{k}], t[{k + 1}] and t[{k + 2}] are all "
                                 f"{t[k]:g} s; a time may repeat at most twice (one step)")
        t.flags.writeable = False
        v.flags.writeable = False
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "v", v)

    # -- constructors ---------------------------------------------------------------------
    @classmethod
    def constant(cls, value: float, name: str = "profile", unit: str = "") -> Profile:
        return cls(np.array([0.0]), np.array([float(value)]), name, unit)

    @classmethod
    def steps(cls, initial: Any, steps: Sequence[Sequence[Any]], name: str = "profile",
              unit: str = "", *, check: str | None = None) -> Profile:
        """Level changes: ``steps = [(t1, v1), (t2, v2), ...]`` starting from ``initial``.

        Times [s] must be positive and increasing (one step per instant); values and times may
        be numbers (SI) or quantity strings (``"350 ms"``, ``"2 MPa"``). Errors name the step
        as written, e.g. ``profiles.com: steps[1] = [0.5, 0.01]: ...``.
        """
        init = _value(initial, unit, f"{name}.initial", f"{name}: initial = {_show(initial)}",
                      check)
        if isinstance(steps, str | bytes) or not isinstance(steps, Sequence | np.ndarray):
            raise ParameterError(f"{name}: steps = {_show(steps)} must be a list of [time, value]"
                                 " pairs, e.g. steps = [[0.5, 0.01]]")
        flat = len(steps) == 2 and all(_scalar(x) for x in steps)
        t, v = [0.0], [init]
        for k, item in enumerate(steps):
            here = f"{name}: steps[{k}] = {_show(item)}"
            if _scalar(item) or isinstance(item, str) or len(item) != 2:
                tip = (f" (for one step write steps = [{_show(list(steps))}])" if flat else "")
                raise ParameterError(f"{here} must be a [time, value] pair{tip}")
            ts = _value(item[0], "s", f"{name}.steps[{k}] time", f"{here}: time", None)
            vs = _value(item[1], unit, f"{name}.steps[{k}] value", f"{here}: value", check)
            if ts < 0:
                raise ParameterError(f"{here}: time {ts:g} s is negative; profile times count "
                                     "from the start of the run, t = 0 s")
            if ts == 0:
                raise ParameterError(f"{here}: a step at t = 0 s replaces the initial value; "
                                     f"write initial = {_show(item[1])} instead")
            if ts <= t[-1]:
                raise ParameterError(f"{here}: time {ts:g} s is not after the previous step's "
                                     f"{t[-1]:g} s (steps[{k - 1}] = {_show(steps[k - 1])}); "
                                     "list steps in time order, one per instant")
            t += [ts, ts]
            v += [v[-1], vs]
        return cls(np.array(t), np.array(v), name, unit)

    @classmethod
    def from_table(cls, tab: Any, name: str, unit: str, *, check: str | None = None) -> Profile:
        """A profile from its scenario-file form.

        Parameters
        ----------
        tab : number, str, dict or Profile
            A constant (``20e6`` or ``"200 bar"``), ``{"initial": x, "steps": [[t, v], ...]}``
            or ``{"t": [...], "v": [...]}``.
        name : str
            ``profiles.<signal>``, for messages.
        unit : str
            SI unit of the values.
        check : str, optional
            Plausibility key (:data:`servovalve.units.PLAUSIBLE`) for bare values.
        """
        if isinstance(tab, Profile):
            return tab
        if _scalar(tab) or isinstance(tab, str):
            return cls.constant(_value(tab, unit, name, f"{name} = {_show(tab)}", check),
                                name, unit)
        forms = ("give either initial = <value> with steps = [[t, v], ...], "
                 "or t = [...] with v = [...]")
        if not isinstance(tab, dict):
            raise ParameterError(f"{name} = {_show(tab)} must be a number or a table: {forms}")
        keys = set(tab)
        unknown = sorted(keys - {"t", "v", "initial", "steps"})
        if unknown:
            raise ParameterError(f"unknown key(s) {', '.join(name + '.' + u for u in unknown)}; "
                                 f"{forms}")
        if keys & {"t", "v"} and keys & {"initial", "steps"}:
            raise ParameterError(f"{name} mixes the two forms (got keys "
                                 f"{', '.join(sorted(keys))}); {forms}")
        if keys & {"t", "v"}:
            if keys != {"t", "v"}:
                have, miss = ("t", "v") if "t" in keys else ("v", "t")
                raise ParameterError(f"{name}: {have} given without {miss}; {forms}")
            tt, vv = tab["t"], tab["v"]
            for key, seq in (("t", tt), ("v", vv)):
                if isinstance(seq, str) or not isinstance(seq, Sequence | np.ndarray) or \
                        len(seq) == 0:
                    raise ParameterError(f"{name}: {key} = {_show(seq)} must be a non-empty list")
            if len(tt) != len(vv):
                raise ParameterError(f"{name}: t has {len(tt)} times but v has {len(vv)} values")
            t = [_value(x, "s", f"{name}.t[{k}]", f"{name}: t[{k}] = {_show(x)}", None)
                 for k, x in enumerate(tt)]
            v = [_value(x, unit, f"{name}.v[{k}]", f"{name}: v[{k}] = {_show(x)}", check)
                 for k, x in enumerate(vv)]
            return cls(np.array(t), np.array(v), name, unit)
        if "initial" not in keys:
            raise ParameterError(f"{name}: steps given without initial; add initial = <value at "
                                 f"t = 0> [{unit}]")
        return cls.steps(tab["initial"], tab.get("steps", []), name, unit, check=check)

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


def _scalar(x: Any) -> bool:
    return isinstance(x, int | float | np.number) and not isinstance(x, bool)


def _show(x: Any) -> str:
    """A value as the user wrote it in TOML (lists in brackets, strings in double quotes)."""
    try:
        return json.dumps(x, default=float)
    except (TypeError, ValueError):
        return repr(x)


def _value(x: Any, unit: str, name: str, here: str, check: str | None) -> float:
    """One profile time or value -> finite SI float; errors start with ``here``."""
    from ..units import UnitError, parse_quantity

    if isinstance(x, bool) or not (_scalar(x) or isinstance(x, str)):
        raise ParameterError(f"{here} must be a number in {unit or 'SI units'} or a quantity "
                             "such as \"2 MPa\"")
    try:
        out = parse_quantity(x, unit or "-", name, check=check)
    except UnitError as exc:
        msg, head = str(exc), f"{name} = {x!r} "
        raise UnitError(f"{here} {msg[len(head):]}" if msg.startswith(head) else f"{here}: {msg}"
                        ) from None
    if not math.isfinite(out):
        raise ParameterError(f"{here} must be finite")
    return out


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
