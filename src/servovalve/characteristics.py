"""Static characteristic maps of any registered valve model (paper §4.1, Figs. 2, 5-7, 11).

Two families of curves, both evaluated with the model's steady-state law
(:meth:`~servovalve.valves.registry.ValveModel.steady_p12`; for C5q its capacity-dynamics steady
state, for HF the static four-edge solution):

* :func:`pressure_map` — the paper's P12–xS family, one curve per regulated flow QJ;
* :func:`flow_map` — the flow–pressure family QJ–P12, one curve per spool position xS. Pressure
  models and HF are swept in QJ and P12 is recorded; C5q, a flow-formulation model, may instead be
  swept in P12 and evaluated with its flow law directly.

Each call evaluates the whole grid in one vectorised kernel call (no Python loop per point) and
returns a :class:`CharacteristicMap`, whose arrays are all of shape ``(n_curves, n_points)``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .params import HFGeometry, ParameterError
from .valves.registry import Valve, ValveModel, get_model

__all__ = [
    "CharacteristicMap",
    "pressure_map",
    "pressure_maps",
    "flow_map",
    "maps_to_frame",
    "make_valve",
    "DEFAULT_XS",
    "DEFAULT_QJ",
    "CSV_COLUMNS",
]

#: Default spool positions of a P12–xS map: -300 µm ... 300 µm in 1 µm steps [m].
DEFAULT_XS = np.linspace(-3e-4, 3e-4, 601)
#: Default regulated flows of a P12–xS map (±6 L/min, ±3 L/min, 0) [m^3/s].
DEFAULT_QJ = np.array([-1e-4, -5e-5, 0.0, 5e-5, 1e-4])
#: Columns of the long-format table written by :meth:`CharacteristicMap.to_csv`.
CSV_COLUMNS = ("model", "xs_m", "qj_m3s", "p12_pa")

PRESSURE_MAP, FLOW_MAP = "p12-xs", "qj-p12"


@dataclass(frozen=True)
class CharacteristicMap:
    """A family of static valve curves.

    Attributes
    ----------
    model : str
        Canonical model name.
    kind : {"p12-xs", "qj-p12"}
        ``p12-xs``: one curve per QJ along xS (paper Figs. 2, 5-7, 11); ``qj-p12``: one curve per
        xS along QJ or P12.
    xs_m : ndarray, shape (n_curves, n_points)
        Spool displacement [m].
    qj_m3s : ndarray, shape (n_curves, n_points)
        Regulated flow [m^3/s].
    p12_pa : ndarray, shape (n_curves, n_points)
        Controlled differential pressure P1 - P2 [Pa].
    flag : ndarray of int8, shape (n_curves, n_points)
        0 ok, 1 cavitation floor reached (HF), 2 not converged (HF).
    psr_pa : float
        Supply minus return pressure of the map [Pa].
    clk : float
        Leakage coefficient of the simplified gains [m^3/(s Pa)].
    """

    model: str
    kind: str
    xs_m: np.ndarray
    qj_m3s: np.ndarray
    p12_pa: np.ndarray
    flag: np.ndarray
    psr_pa: float
    clk: float = 0.0
    xss_m: float = field(default=math.nan)

    @property
    def shape(self) -> tuple[int, int]:
        """(n_curves, n_points)."""
        return self.p12_pa.shape

    @property
    def curve_values(self) -> np.ndarray:
        """The parameter of each curve: QJ [m^3/s] for ``p12-xs`` maps, xS [m] for ``qj-p12``."""
        return (self.qj_m3s if self.kind == PRESSURE_MAP else self.xs_m)[:, 0].copy()

    @property
    def n_flagged(self) -> int:
        """Number of points the solver flagged (cavitation or non-convergence)."""
        return int(np.count_nonzero(self.flag))

    @property
    def n_cavitated(self) -> int:
        """Points with a port pressure clipped at the cavitation floor (flag 1)."""
        return int(np.count_nonzero(self.flag == 1))

    @property
    def n_not_converged(self) -> int:
        """Points the HF static solver could not converge (flag 2): P12 there is not trusted."""
        return int(np.count_nonzero(self.flag == 2))

    def flag_summary(self) -> str:
        """One line: how many points are clean, at the cavitation floor, not converged."""
        return (f"{self.model}: {self.p12_pa.size - self.n_flagged} ok, {self.n_cavitated} at the "
                f"cavitation floor, {self.n_not_converged} not converged")

    def to_frame(self):
        """Long-format :class:`pandas.DataFrame` with columns ``model, xs_m, qj_m3s, p12_pa``."""
        import pandas as pd

        n = self.p12_pa.size
        return pd.DataFrame({
            "model": np.full(n, self.model, dtype=object),
            "xs_m": self.xs_m.ravel(),
            "qj_m3s": self.qj_m3s.ravel(),
            "p12_pa": self.p12_pa.ravel(),
        }, columns=list(CSV_COLUMNS))

    def to_csv(self, path: str | Path) -> Path:
        """Write :meth:`to_frame` to ``path`` atomically (full float precision)."""
        from .io import atomic_write

        frame = self.to_frame()
        return atomic_write(path, lambda p: frame.to_csv(p, index=False, float_format="%.17g"))

    def plot(self, ax=None):
        """Draw the family on ``ax`` (a new figure if None) in the paper's style; returns ``ax``."""
        from . import plotting

        if self.kind == PRESSURE_MAP:
            return plotting.plot_pressure_map(self, ax=ax)
        return plotting.plot_flow_map(self, ax=ax)


def _as_1d(values, name: str, unit: str) -> np.ndarray:
    a = np.atleast_1d(np.asarray(values, dtype=float))
    if a.ndim != 1 or a.size == 0:
        raise ParameterError(f"{name} must be a non-empty 1-D sequence of values in {unit}")
    if not np.all(np.isfinite(a)):
        raise ParameterError(f"{name} = {a!r} {unit}: every value must be finite")
    return a


def _psr(psr, valve: Valve) -> float:
    if psr is None:
        return float(valve.supply.psr_nom)
    p = float(psr)
    if not (math.isfinite(p) and p > 0):
        raise ParameterError(f"psr = {psr!r} Pa is out of range (0, inf) Pa")
    return p


def _steady(model: ValveModel, xs: np.ndarray, qj: np.ndarray, psr: float, valve: Valve):
    """Evaluate ``model.steady_p12`` over 2-D grids in one call; returns (p12, flag), 2-D."""
    shape = xs.shape
    p12, flag = model.steady_p12(xs.ravel(), qj.ravel(), np.full(xs.size, psr), valve)
    return (np.asarray(p12, dtype=float).reshape(shape),
            np.asarray(flag, dtype=np.int8).reshape(shape))


def pressure_map(model: str | ValveModel, xs=None, qj_values=None, psr: float | None = None,
                 valve: Valve | None = None) -> CharacteristicMap:
    """P12–xS characteristic, one curve per regulated flow (paper Figs. 2, 5-7, 11).

    Parameters
    ----------
    model : str or ValveModel
        Registry name (case-insensitive) or model.
    xs : array_like, optional
        Spool displacements [m]; default :data:`DEFAULT_XS` (-300 ... 300 µm).
    qj_values : array_like, optional
        Regulated flows, one curve each [m^3/s]; default :data:`DEFAULT_QJ`.
    psr : float, optional
        Supply minus return pressure [Pa]; default ``valve.supply.psr_nom`` (20 MPa).
    valve : Valve, optional
        The valve (geometry, fluid, supply, gains); default ``Valve()``.

    Returns
    -------
    CharacteristicMap
        ``kind == "p12-xs"``, arrays of shape ``(len(qj_values), len(xs))``. For C5q the curve
        is its capacity-dynamics steady state, identical to C5 for PSR >= Pvap.

    Examples
    --------
    >>> from servovalve.characteristics import pressure_map
    >>> fam = pressure_map("HF", qj_values=[-1e-4, 0.0, 1e-4])   # one curve per QJ [m^3/s]
    >>> fam.to_frame()                                           # model, xs_m, qj_m3s, p12_pa
    >>> fam.plot()
    """
    m = get_model(model)
    valve = valve or Valve()
    xs1 = _as_1d(DEFAULT_XS if xs is None else xs, "xs", "m")
    qj1 = _as_1d(DEFAULT_QJ if qj_values is None else qj_values, "qj", "m^3/s")
    p = _psr(psr, valve)
    xs2, qj2 = np.meshgrid(xs1, qj1)
    p12, flag = _steady(m, xs2, qj2, p, valve)
    return CharacteristicMap(m.name, PRESSURE_MAP, xs2, qj2, p12, flag, p,
                             valve.gains.clk, valve.gains.xss)


def flow_map(model: str | ValveModel, xs_values, qj=None, p12=None, psr: float | None = None,
             valve: Valve | None = None) -> CharacteristicMap:
    """Flow–pressure characteristic QJ–P12, one curve per spool position.

    Parameters
    ----------
    model : str or ValveModel
        Registry name or model.
    xs_values : array_like
        Spool displacements, one curve each [m].
    qj : array_like, optional
        Regulated flows to sweep [m^3/s]; P12 is the model's steady-state answer. Default: 301
        points over ±1.5 × the no-load flow GQ·max|xS|.
    p12 : array_like, optional
        Load pressures to sweep instead [Pa]; flow-formulation models (C5q) only, evaluated with
        the flow law QJ = Kq·xS − Kc·P12. Give ``qj`` or ``p12``, not both.
    psr : float, optional
        Supply minus return pressure [Pa]; default ``valve.supply.psr_nom``.
    valve : Valve, optional
        The valve; default ``Valve()``.

    Returns
    -------
    CharacteristicMap
        ``kind == "qj-p12"``, arrays of shape ``(len(xs_values), n_points)``.
    """
    m = get_model(model)
    valve = valve or Valve()
    xs1 = _as_1d(xs_values, "xs", "m")
    p = _psr(psr, valve)
    g = valve.gains
    if qj is not None and p12 is not None:
        raise ParameterError("give qj (flow sweep) or p12 (pressure sweep), not both")
    if p12 is not None:
        why = m.refusal("p12_sweep")
        if why:
            raise ParameterError(why)
        p1 = _as_1d(p12, "p12", "Pa")
        p2d, xs2 = np.meshgrid(p1, xs1)
        # the formulation's flow law at an imposed P12 (flat arrays in)
        q1, f1 = m.strategy.hooks.flow_at_p12(m, valve, np.ascontiguousarray(xs2).ravel(),
                                              np.ascontiguousarray(p2d).ravel(), p)
        q2 = np.asarray(q1, dtype=float).reshape(xs2.shape)
        return CharacteristicMap(m.name, FLOW_MAP, xs2, q2, p2d,
                                 np.asarray(f1, dtype=np.int8).reshape(xs2.shape), p, g.clk,
                                 g.xss)
    if qj is None:
        qmax = 1.5 * g.gq * max(float(np.max(np.abs(xs1))), g.xss) * math.sqrt(
            p / g.psr_nom)
        qj = np.linspace(-qmax, qmax, 301)
    q1 = _as_1d(qj, "qj", "m^3/s")
    q2, xs2 = np.meshgrid(q1, xs1)
    p12_2, flag = _steady(m, xs2, q2, p, valve)
    return CharacteristicMap(m.name, FLOW_MAP, xs2, q2, p12_2, flag, p, g.clk, g.xss)


def pressure_maps(models: Iterable[str | ValveModel], xs=None, qj_values=None,
                  psr: float | None = None, valve: Valve | None = None) -> list[CharacteristicMap]:
    """:func:`pressure_map` of several models on the same valve and grid (one map per model)."""
    valve = valve or Valve()
    return [pressure_map(m, xs, qj_values, psr, valve) for m in models]


def maps_to_frame(maps: Sequence[CharacteristicMap]):
    """Concatenate the long-format frames of several maps (columns as in :data:`CSV_COLUMNS`)."""
    import pandas as pd

    return pd.concat([m.to_frame() for m in maps], ignore_index=True)


def make_valve(clk: float = 0.0, geometry: HFGeometry | None = None,
               gains: str = "analytic") -> Valve:
    """The default valve with port-to-port leakage ``clk`` [m^3/(s Pa)] in every model.

    The HF geometry gets ``clk`` and the simplified gains are derived from that geometry
    (``gains="analytic"`` or ``"fit"``, see :meth:`Valve.from_hf`); analytic gains carry the same
    ``clk``, so that the simplified and HF maps describe one valve.
    """
    geometry = (geometry or HFGeometry()).replace(clk=clk)
    valve = Valve.from_hf(geometry=geometry, gains=gains)
    if gains == "analytic" and valve.gains.clk != geometry.clk:
        valve = dataclasses.replace(valve, gains=valve.gains.replace(clk=geometry.clk))
    return valve
