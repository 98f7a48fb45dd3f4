"""Simulation results as objects with named signals (python-control style).

>>> res = simulate("C5q")            # doctest: +SKIP
>>> res.XJ, res["P12"], res.t        # named signals, numpy arrays, SI units
>>> res.to_pandas(); res.to_csv("c5q.csv"); res.plot()
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..io import atomic_write

__all__ = ["Result", "SIGNAL_INFO", "CSV_COLUMNS"]

# canonical name -> (kernel column, unit, column name in files, description)
SIGNAL_INFO: dict[str, tuple[str, str, str, str]] = {
    "t": ("t", "s", "t_s", "time"),
    "Com": ("com", "m", "com_m", "position command"),
    "FR": ("fr", "N", "fr_n", "external load (> 0 opposes XJ > 0)"),
    "PSR": ("psr", "Pa", "psr_pa", "supply minus return pressure"),
    "I": ("current", "A", "i_a", "servo-amplifier current"),
    "XS": ("xs", "m", "xs_m", "spool position"),
    "XJ": ("xj", "m", "xj_m", "jack position"),
    "DXJ": ("dxj", "m/s", "dxj_m_s", "jack speed"),
    "P12": ("p12", "Pa", "p12_pa", "differential pressure P1 - P2"),
    "P1": ("p1", "Pa", "p1_pa", "port/chamber 1 pressure"),
    "P2": ("p2", "Pa", "p2_pa", "port/chamber 2 pressure"),
    "QJ": ("qj", "m^3/s", "qj_m3s", "regulated flow out of port 1"),
    "PJ1": ("pj1", "Pa", "pj1_pa", "chamber 1 pressure at the jack end of line 1 (with lines)"),
    "PJ2": ("pj2", "Pa", "pj2_pa", "chamber 2 pressure at the jack end of line 2 (with lines)"),
}
CSV_SIGNALS = ("t", "Com", "FR", "PSR", "XS", "XJ", "DXJ", "P12")
CSV_COLUMNS = tuple(SIGNAL_INFO[s][2] for s in CSV_SIGNALS)
#: lower-case canonical name, kernel column or file column -> canonical name (res.xj, res.I,
#: res.current and res["i_a"] are one signal)
_LOOKUP = {alias.lower(): k for k, (col, _u, fcol, _d) in SIGNAL_INFO.items()
           for alias in (k, col, fcol)}


@dataclass
class Result:
    """One bench run.

    Attributes
    ----------
    model : str
        Valve model name.
    scenario : str
        Scenario name.
    signals : dict of str -> ndarray
        Recorded signals by canonical name (``t``, ``Com``, ``FR``, ``PSR``, ``I``, ``XS``,
        ``XJ``, ``DXJ``, ``P12``, ``QJ``; ``P1``, ``P2`` for HF). SI units, see ``SIGNAL_INFO``.
    dt : float
        Solver step [s].
    n_steps : int
        Number of solver steps.
    wall_time : float
        Wall-clock time of the compiled loop [s] (excludes set-up and compilation).
    meta : dict
        Gains and other set-up facts.
    status : dict
        Solver status: ``status`` ("ok" for a completed run), ``n_unconverged`` steps of an
        iterated scheme and their ``worst_residual`` [Pa], ``scheme``.
    """

    model: str
    scenario: str
    signals: dict[str, np.ndarray]
    dt: float
    n_steps: int
    wall_time: float
    meta: dict[str, Any] = field(default_factory=dict)
    status: dict[str, Any] = field(default_factory=lambda: {
        "status": "ok", "t_fail": float("nan"), "n_unconverged": 0, "worst_residual": 0.0,
        "scheme": "default"})

    def __getitem__(self, name: str) -> np.ndarray:
        key = _LOOKUP.get(name.lower())
        if key is None or key not in self.signals:
            raise KeyError(f"{self.model} result has no signal {name!r}; "
                           f"available: {', '.join(self.signals)}")
        return self.signals[key]

    def __getattr__(self, name: str) -> np.ndarray:
        if name.startswith("_") or name in ("signals",):
            raise AttributeError(name)
        try:
            return self[name]
        except KeyError as e:
            raise AttributeError(str(e)) from None

    def __repr__(self) -> str:
        return (f"Result(model={self.model!r}, scenario={self.scenario!r}, "
                f"n_steps={self.n_steps}, signals={list(self.signals)})")

    @property
    def names(self) -> list[str]:
        return list(self.signals)

    @property
    def steps_per_second(self) -> float:
        return self.n_steps / self.wall_time if self.wall_time > 0 else float("inf")

    @property
    def real_time_factor(self) -> float:
        """Simulated time per wall-clock time (> 1: faster than real time)."""
        return self.n_steps * self.dt / self.wall_time if self.wall_time > 0 else float("inf")

    # ---- export ----------------------------------------------------------------------
    def to_pandas(self, units: bool = True):
        """DataFrame of every signal; column names carry units (``xj_m``) unless ``units=False``."""
        import pandas as pd

        cols = {(SIGNAL_INFO[k][2] if units else k): v for k, v in self.signals.items()}
        return pd.DataFrame(cols)

    def to_csv(self, path: str | Path, all_signals: bool = False) -> Path:
        """Write the paper's signals (``CSV_COLUMNS``) or every signal, atomically.

        9 significant digits, the same text pandas and ``numpy.savetxt(fmt="%.9g")`` write,
        formatted a block of rows at a time (one ``%`` per block instead of one per row), so
        that the command line does not import pandas for it.
        """
        names = [n for n in (CSV_SIGNALS if not all_signals else self.signals) if n in self.signals]
        cols = [SIGNAL_INFO[n][2] for n in names]
        table = np.column_stack([self.signals[n] for n in names])

        def write(p: Path) -> None:
            with open(p, "w", newline="") as f:
                f.write(",".join(cols) + "\n")
                _write_rows(f, table)

        return atomic_write(path, write)

    def to_parquet(self, path: str | Path) -> Path:
        """Write every signal to Parquet, atomically (metadata: model, scenario, dt)."""
        df = self.to_pandas()
        df.attrs = {"model": self.model, "scenario": self.scenario, "dt": self.dt}
        return atomic_write(path, lambda p: df.to_parquet(p, index=False))

    def plot(self, path: str | Path | None = None, zoom: tuple[float, float] | None = None):
        """Figure with the paper's panels (see :func:`servovalve.plotting.plot_bench`)."""
        from ..plotting import plot_bench

        return plot_bench(self, path=path, zoom=zoom)


#: Rows formatted per ``%`` operation by :func:`_write_rows` (bounds the text held in memory).
_ROWS_PER_BLOCK = 4096


def _write_rows(f, table: np.ndarray) -> None:
    """Write ``table`` (rows × columns) to the text file ``f`` as comma-separated ``%.9g``
    values, one line per row: the text of ``numpy.savetxt(f, table, fmt="%.9g",
    delimiter=",")``."""
    n, c = table.shape
    row = ",".join(["%.9g"] * c) + "\n"
    for i in range(0, n, _ROWS_PER_BLOCK):
        block = table[i:i + _ROWS_PER_BLOCK]
        f.write((row * block.shape[0]) % tuple(block.ravel().tolist()))
