"""Free parameters of a fit: table lookup, bounds and the scaled coordinates the optimiser sees.

A free parameter is any numeric ``section.name`` of the parameter tables (``servovalve params``)
except the ``numerics`` table (the step and the record length are set by the data, not fitted).
The optimiser works in internal coordinates u, one per parameter, so that a unit step means
about the same relative change for every parameter:

* **log** — a positive value whose range spans more than three decades (``jack.mass`` in
  (0, 1e6] kg, ``gains.gp`` in (0, 1e16] Pa/m): u = ln x. An open or zero lower bound is taken as
  1e-9 times the starting value (nine decades below it), an infinite upper bound as 1e9 times it;
* **linear** — everything else (a value that may be zero or negative, a narrow range):
  u = (x − x_start)/s with s = max(|x_start|, 1 % of the range).

Bounds are the declared ranges (an open end moved inside by a relative 1e-9).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..params import ParameterError

__all__ = ["FreeParameter", "free_parameters"]

_OPEN = 1e-9  # relative step inside an open bound
_DECADES = 9.0  # log coordinates: how far below the start an open/zero lower bound is taken


@dataclass(frozen=True)
class FreeParameter:
    """One fitted parameter and its internal coordinate.

    Attributes
    ----------
    name : str
        ``section.name``.
    unit : str
        SI unit of the value.
    x0 : float
        Starting value (the scenario's) [unit].
    lo, hi : float
        Bounds of the value actually used by the optimiser [unit].
    log : bool
        Internal coordinate u = ln x (else linear, u = (x − x0)/scale).
    scale : float
        Linear coordinates: value per unit of u [unit].
    bounds_text : str
        Declared range, as in the parameter table.
    """

    name: str
    unit: str
    x0: float
    lo: float
    hi: float
    log: bool
    scale: float
    bounds_text: str

    @property
    def section(self) -> str:
        return self.name.split(".")[0]

    @property
    def key(self) -> str:
        return self.name.split(".")[1]

    def to_u(self, x: float) -> float:
        return math.log(x) if self.log else (x - self.x0) / self.scale

    def to_x(self, u: float) -> float:
        x = math.exp(u) if self.log else self.x0 + u * self.scale
        return min(max(x, self.lo), self.hi)  # rounding at the bounds stays inside

    @property
    def u_bounds(self) -> tuple[float, float]:
        return (self.to_u(self.lo), self.to_u(self.hi))

    @property
    def coordinate(self) -> str:
        """How the internal coordinate is written in messages (``ln jack.mass``)."""
        return f"ln {self.name}" if self.log else f"{self.name}/{self.scale:.3g} {self.unit}"


def _field(name: str):
    from ..bench.scenario import SECTIONS

    sec, sep, key = str(name).strip().partition(".")
    if not sep or not key:
        raise ParameterError(f"free parameter {name!r}: write section.name, e.g. jack.mass "
                             "(see servovalve params)")
    if sec == "numerics":
        raise ParameterError(f"free parameter {name!r}: the numerics table (solver step, record "
                             "length) is not a physical parameter and cannot be fitted")
    if sec not in SECTIONS:
        raise ParameterError(f"free parameter {name!r}: unknown section {sec!r}; sections: "
                             f"{', '.join(s for s in SECTIONS if s != 'numerics')}")
    fields = {f.name: f for f in dataclasses.fields(SECTIONS[sec])}
    if key not in fields:
        from ..params import where_is

        hint = where_is(key, sec)
        raise ParameterError(f"free parameter {name!r}: {sec} has no parameter {key!r}; known: "
                             f"{', '.join(fields)}" + (f" ({hint})" if hint else ""))
    f = fields[key]
    if f.metadata["bounds"] is None:
        raise ParameterError(f"free parameter {name!r} is a true/false switch; only numbers can "
                             "be fitted")
    return sec, key, f


def free_parameters(names: list[str], scenario, valve_gains=None) -> list[FreeParameter]:
    """The :class:`FreeParameter` of each name, starting at the scenario's value.

    Parameters
    ----------
    names : list of str
        ``section.name`` of each parameter (no repeats).
    scenario : Scenario
        Start values. ``gains.*`` start at the gains the model runs with (``valve_gains``)
        unless the scenario overrides them.
    valve_gains : SimplifiedGains, optional
        The gains of the scenario's valve (derived from the HF geometry).
    """
    if not names:
        raise ParameterError("give at least one free parameter (--free section.name,...)")
    seen = set()
    out = []
    for raw in names:
        sec, key, f = _field(raw)
        name = f"{sec}.{key}"
        if name in seen:
            raise ParameterError(f"free parameter {name} is listed twice")
        seen.add(name)
        if sec == "gains":
            x0 = scenario.gains_overrides.get(key)
            if x0 is None:
                x0 = getattr(valve_gains, key) if valve_gains is not None else f.default
        else:
            x0 = getattr(getattr(scenario, sec), key)
        x0 = float(x0)
        b = f.metadata["bounds"]
        lo = b.lo + (_OPEN * max(abs(b.lo), abs(x0), 1e-300) if b.lo_open else 0.0)
        hi = b.hi - (_OPEN * abs(b.hi) if b.hi_open and math.isfinite(b.hi) else 0.0)
        use_log = x0 > 0 and b.lo >= 0 and (
            b.lo <= 0 or not math.isfinite(b.hi) or b.hi / b.lo > 1e3)
        if use_log:
            lo = max(lo, x0 * 10 ** -_DECADES) if b.lo <= 0 else lo
            hi = min(hi, x0 * 10 ** _DECADES)
            scale = 1.0
        else:
            rng = (b.hi - b.lo) if math.isfinite(b.hi - b.lo) else abs(x0)
            scale = max(abs(x0), 0.01 * rng) or 1.0
        if not lo <= x0 <= hi:
            raise ParameterError(f"free parameter {name}: start value {x0:g} {f.metadata['unit']}"
                                 f" is outside its range {b}")
        out.append(FreeParameter(name, f.metadata["unit"], x0, lo, hi, use_log, scale, str(b)))
    return out


def start_points(params: list[FreeParameter], n: int, seed: int | None, spread: float
                 ) -> np.ndarray:
    """``n`` starting points in internal coordinates: the scenario's values first, then seeded
    random points around them (log parameters within a factor ``10**spread`` either way, linear
    ones within ±``spread`` × 50 % of the start or ±``spread`` × 5 % of the range), clipped
    inside the bounds."""
    rng = np.random.default_rng(seed)
    u0 = np.array([p.to_u(p.x0) for p in params])
    pts = [u0]
    for _ in range(max(n, 1) - 1):
        u = np.empty(len(params))
        for j, p in enumerate(params):
            a, b = p.u_bounds
            if p.log:
                w = spread * math.log(10.0)
            else:
                w = spread * max(0.5 * abs(p.x0), 0.05 * (p.hi - p.lo)) / p.scale
            lo_, hi_ = max(a, u0[j] - w), min(b, u0[j] + w)
            u[j] = rng.uniform(lo_, hi_) if hi_ > lo_ else u0[j]
        pts.append(u)
    return np.array(pts)
