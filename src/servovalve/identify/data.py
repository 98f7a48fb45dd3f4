"""Measured records for identification: reading, validation, input profiles, noise estimates.

A record is a table with the column names :meth:`servovalve.bench.Result.to_csv` writes
(``t_s``, ``com_m``, ``fr_n``, ``psr_pa``, ``xj_m``, ...). The inputs drive the model as
piecewise-linear profiles through the samples; the outputs present are the signals that can be
fitted. Bad rows (a missing or non-numeric value, a time that does not increase) are refused
with an error naming the row and the column, never skipped: a fit to silently edited data is a
plausible-looking wrong number.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..bench.result import SIGNAL_INFO
from ..params import ParameterError

__all__ = ["Measurements", "load_measurements", "OUTPUT_COLUMNS", "INPUT_COLUMNS",
           "noise_estimate", "signal_key", "step_changes", "INPUT_MODES"]

#: How the inputs are rebuilt between samples (:func:`step_changes`).
INPUT_MODES = ("auto", "linear", "hold")

#: Input columns: file column -> (profile, unit).
INPUT_COLUMNS = {"com_m": ("com", "m"), "fr_n": ("fr", "N"), "psr_pa": ("psr", "Pa")}
#: The current column that may stand in for the command.
CURRENT_COLUMN = "i_a"
#: Fittable outputs: file column -> canonical signal name (batch record name).
OUTPUT_COLUMNS = {SIGNAL_INFO[k][2]: k for k in ("XJ", "DXJ", "P12", "P1", "P2", "XS")}
#: Short names accepted by ``--signals`` (``xj``, ``p12``, ...) -> file column.
_SHORT = {k.lower(): SIGNAL_INFO[k][2] for k in ("XJ", "DXJ", "P12", "P1", "P2", "XS")}


def signal_key(name: str) -> str:
    """File column of a fittable signal given as ``xj``, ``XJ`` or ``xj_m``."""
    key = str(name).strip()
    if key in OUTPUT_COLUMNS:
        return key
    col = _SHORT.get(key.lower())
    if col is None:
        raise ParameterError(f"signal {name!r} cannot be fitted; choose among "
                             f"{', '.join(_SHORT)} (file columns {', '.join(OUTPUT_COLUMNS)})")
    return col


@dataclass
class Measurements:
    """A validated measured record.

    Attributes
    ----------
    t : ndarray
        Sample times [s], strictly increasing, shifted so that the first sample is at 0.
    t0 : float
        Time of the first sample in the source [s] (subtracted from ``t``).
    inputs : dict of str -> ndarray
        ``com`` [m] (or ``None`` when only a current was measured), ``fr`` [N], ``psr`` [Pa].
    current : ndarray or None
        Measured servo-amplifier current [A], if the record has ``i_a``.
    outputs : dict of str -> ndarray
        Measured outputs by file column (``xj_m``, ``p12_pa``, ...), SI units.
    source : str
        Where the record came from (for messages and the report).
    """

    t: np.ndarray
    t0: float
    inputs: dict[str, np.ndarray | None]
    current: np.ndarray | None
    outputs: dict[str, np.ndarray]
    source: str = "data"
    notes: list[str] = field(default_factory=list)
    #: measured position used to rebuild the command from the current (when xj_m is not fitted)
    xj_for_command: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.t.size)


def _frame(data: Any) -> tuple[Any, str, int]:
    """A pandas DataFrame, a description of the source and the file line of data row 0."""
    import pandas as pd

    from ..bench.result import Result

    if isinstance(data, Result):
        return data.to_pandas(), f"the result of model {data.model}", -1
    if isinstance(data, pd.DataFrame):
        return data, "the data frame", -1
    if isinstance(data, dict):
        return pd.DataFrame(data), "the data table", -1
    if isinstance(data, (str, os.PathLike)):
        p = Path(data)
        if not p.is_file():
            raise ParameterError(f"data file {str(p)!r} does not exist")
        suffix = p.suffix.lower()
        try:
            if suffix in (".parquet", ".pq"):
                return pd.read_parquet(p), str(p), -1
            if suffix in (".csv", ".txt", ""):
                # every column as text first: a bad cell is then named, not silently NaN
                return pd.read_csv(p, dtype=str, keep_default_na=False,
                                   skipinitialspace=True), str(p), 2
        except (ValueError, OSError) as exc:
            raise ParameterError(f"cannot read data file {str(p)!r}: {exc}") from None
        raise ParameterError(f"data file {str(p)!r}: unknown format {suffix!r}; give a .csv or "
                             ".parquet file with the columns servovalve simulate writes")
    raise ParameterError(f"data must be a CSV/Parquet path, a DataFrame, a dict of columns or a "
                         f"Result, got {type(data).__name__}")


def _where(row: int, line0: int) -> str:
    return f"row {row}" + (f" (line {row + line0} of the file)" if line0 > 0 else "")


def _column(df: Any, col: str, source: str, line0: int) -> np.ndarray:
    """One column as finite floats; the first bad cell is named."""
    raw = df[col].to_numpy()
    out = np.empty(raw.size)
    for k, x in enumerate(raw):
        try:
            v = float(x.strip()) if isinstance(x, str) else float(x)
        except (TypeError, ValueError):
            raise ParameterError(f"{source}: {_where(k, line0)}: column {col} = {x!r} is not a "
                                 "number") from None
        if not math.isfinite(v):
            raise ParameterError(f"{source}: {_where(k, line0)}: column {col} = {x!r} is not "
                                 "a finite number (a missing or NaN value); remove or repair "
                                 "the row")
        out[k] = v
    return out


def load_measurements(data: Any, signals: list[str] | None = None) -> Measurements:
    """Read and validate a measured record.

    Parameters
    ----------
    data : path, DataFrame, dict or Result
        CSV or Parquet file (column names as ``servovalve simulate`` writes them), a
        DataFrame or dict with those columns, or a :class:`~servovalve.bench.Result`.
    signals : list of str, optional
        Outputs to fit (``xj``, ``p12_pa``, ...); default every output column present.

    Returns
    -------
    Measurements

    Raises
    ------
    ParameterError
        A missing column, a bad cell (named by row and column), a time that does not increase
        (named by row), fewer than 3 samples.
    """
    df, source, line0 = _frame(data)
    cols = [str(c).strip() for c in df.columns]
    df.columns = cols
    notes: list[str] = []
    if "t_s" not in cols:
        raise ParameterError(f"{source}: no time column t_s (columns: {', '.join(cols)})")
    missing = [c for c in ("fr_n", "psr_pa") if c not in cols]
    if "com_m" not in cols and CURRENT_COLUMN not in cols:
        missing.insert(0, "com_m (or the current i_a)")
    if missing:
        raise ParameterError(f"{source}: missing input column(s) {', '.join(missing)}; the model "
                             "is driven by the measured inputs (write a constant column for a "
                             "constant load or supply)")
    if signals is None:
        want = [c for c in OUTPUT_COLUMNS if c in cols]
    else:
        want = []
        for s in signals:
            c = signal_key(s)
            if c not in cols:
                raise ParameterError(f"{source}: signal {s!r} was asked for but the data have no "
                                     f"column {c}")
            if c not in want:
                want.append(c)
    if not want:
        raise ParameterError(f"{source}: no measured output to fit; give at least one of "
                             f"{', '.join(OUTPUT_COLUMNS)}")
    if len(df) < 3:
        raise ParameterError(f"{source}: {len(df)} rows; a fit needs at least 3 samples")
    t = _column(df, "t_s", source, line0)
    d = np.diff(t)
    if np.any(d <= 0):
        k = int(np.argmax(d <= 0)) + 1
        raise ParameterError(f"{source}: {_where(k, line0)}: time t_s = {t[k]!r} s does not "
                             f"increase (previous row: {t[k - 1]!r} s); times must be strictly "
                             "increasing")
    t0 = float(t[0])
    if t0 != 0.0:
        notes.append(f"time origin moved to the first sample (t_s = {t0:g} s)")
    inputs: dict[str, np.ndarray | None] = {}
    for col, (name, _unit) in INPUT_COLUMNS.items():
        inputs[name] = _column(df, col, source, line0) if col in cols else None
    current = _column(df, CURRENT_COLUMN, source, line0) if CURRENT_COLUMN in cols else None
    outputs = {c: _column(df, c, source, line0) for c in want}
    if np.any(inputs["psr"] < 0):
        k = int(np.argmax(inputs["psr"] < 0))
        raise ParameterError(f"{source}: {_where(k, line0)}: psr_pa = {inputs['psr'][k]:g} Pa is "
                             "negative; the supply minus return pressure must be >= 0")
    _check_units(t, inputs, current, outputs, source)
    xj_cmd = None
    if inputs["com"] is None and "xj_m" in cols and "xj_m" not in outputs:
        xj_cmd = _column(df, "xj_m", source, line0)
    return Measurements(t - t0, t0, inputs, current, outputs, source, notes, xj_cmd)


def noise_estimate(y: np.ndarray) -> tuple[float, bool]:
    """Robust estimate of white measurement noise on a signal, and whether noise dominates.

    The second difference d of white noise of standard deviation σ has standard deviation
    σ·sqrt(6) and a lag-1 autocorrelation of −2/3; that of a smooth signal sampled finely is
    small and positively autocorrelated. The median absolute deviation of d (×1.4826 for a
    Gaussian) ignores the few samples where the signal itself bends sharply (steps, impacts).

    Returns
    -------
    sigma : float
        Noise estimate [the signal's unit] (0 for a signal that is constant in places).
    noise_dominated : bool
        The second differences look like those of white noise (lag-1 autocorrelation below
        −1/3, halfway to −2/3): ``sigma`` is a noise level, not the signal's own curvature.
    """
    if y.size < 8:
        return 0.0, False
    d2 = y[2:] - 2.0 * y[1:-1] + y[:-2]
    mad = float(np.median(np.abs(d2 - np.median(d2))))
    sigma = 1.4826 * mad / math.sqrt(6.0)
    if not mad > 0:
        return 0.0, False
    dc = np.clip(d2 - np.median(d2), -5 * 1.4826 * mad, 5 * 1.4826 * mad)
    den = float(dc @ dc)
    ac = float(dc[1:] @ dc[:-1]) / den if den > 0 else 0.0
    return float(sigma), ac < -1.0 / 3.0


def step_changes(v: np.ndarray, mode: str = "auto") -> np.ndarray:
    """Samples k at which an input steps (its value jumps at t_k) rather than ramps.

    Between samples the value is interpolated linearly, except where it steps: it keeps the
    value of sample k − 1 up to t_k and jumps there. A record sampled every Δt cannot tell a
    step from a ramp inside one interval; the choice decides where the model sees the change.

    Parameters
    ----------
    v : ndarray
        Input samples [its unit].
    mode : {"auto", "linear", "hold"}
        ``hold``: every change is a step (a zero-order hold). ``linear``: none is. ``auto``: a
        change is a step when the value is constant on both sides of it (sample k − 2 equals
        k − 1 and k equals k + 1; the record's ends count as constant), i.e. an isolated jump
        between constant runs, as a step profile recorded on a grid through its step times
        shows it (``servovalve simulate`` records the value at each sample time, so a step at
        t_s first appears at the first sample t_k ≥ t_s, exactly at t_s when it lies on the
        grid). A ramp or any smooth or noisy signal changes at consecutive samples and stays
        linear.

    Returns
    -------
    ndarray of int
        Indices k (1 ≤ k < len(v)), increasing.
    """
    v = np.asarray(v, dtype=float)
    ch = np.flatnonzero(v[1:] != v[:-1]) + 1
    if mode == "linear" or ch.size == 0:
        return ch[:0]
    if mode == "hold":
        return ch
    if mode != "auto":
        raise ParameterError(f"inputs = {mode!r}: choose among {', '.join(INPUT_MODES)}")
    n = v.size
    before = (ch == 1) | (v[np.maximum(ch - 1, 0)] == v[np.maximum(ch - 2, 0)])
    after = (ch == n - 1) | (v[np.minimum(ch + 1, n - 1)] == v[ch])
    return ch[before & after]


#: Sample intervals [s] of a bench record: above the first a warning, above the second a
#: refusal (the jack's dynamics, 10 to 1000 Hz, cannot be followed at that rate).
SAMPLE_INTERVAL_WARN = 1e-2
SAMPLE_INTERVAL_MAX = 0.1
#: Quantity (key of ``units.PLAUSIBLE``) of each column checked for a unit typed wrong.
_PLAUSIBLE_KEY = {"com_m": "profiles.com", "xj_m": "jack.xj_max", "xs_m": "xs",
                  "i_a": "ehsv.imax", "p12_pa": "", "p1_pa": "", "p2_pa": ""}


def _check_units(t: np.ndarray, inputs: dict[str, np.ndarray | None],
                 current: np.ndarray | None, outputs: dict[str, np.ndarray],
                 source: str) -> None:
    """Unit hints for columns whose numbers do not look SI (ms time, bar pressures, mm).

    The column names promise SI units; a record exported from an acquisition system often
    carries ms, bar or mm instead, and a fit to it would run and return a wrong number. The
    time and the supply pressure are refused when they cannot be SI for a bench test (they
    decide how the model is driven); the other columns warn (:class:`ImplausibleValueWarning`)
    naming the column, the value and the likely unit, as the command line does for bare
    numbers.
    """
    from ..units import ImplausibleValueWarning, check_plausible, unit_hint

    dt = float(np.median(np.diff(t)))
    if dt > SAMPLE_INTERVAL_WARN:
        fits = (lambda v: v <= SAMPLE_INTERVAL_WARN)  # noqa: E731
        hint = unit_hint(dt, "s", fits, 1)
        msg = (f"{source}: column t_s: the samples are {dt:.6g} s apart (the record spans "
               f"{t[-1] - t[0]:.6g} s); a servovalve bench record is sampled every 1e-2 s or "
               f"faster (its dynamics run at 10 to 1000 Hz)"
               + (f"; {hint} Write t_s in seconds." if hint else "."))
        if dt >= SAMPLE_INTERVAL_MAX:
            raise ParameterError(msg)
        warnings.warn(msg, ImplausibleValueWarning, stacklevel=3)
    psr = inputs["psr"]
    top = float(np.max(np.abs(psr)))
    if top > 0:
        msg = check_plausible("psr", top, f"{source}: column psr_pa: maximum")
        if msg is not None:
            if top < 1e5:  # no supply below 1 bar drives a servovalve
                raise ParameterError(msg + " A supply below 1 bar cannot drive the bench.")
            warnings.warn(msg, ImplausibleValueWarning, stacklevel=3)
    cols = {"com_m": inputs["com"], "i_a": current, **outputs}
    for col, key in _PLAUSIBLE_KEY.items():
        y = cols.get(col)
        if y is None:
            continue
        top = float(np.max(np.abs(y)))
        if col in ("p12_pa", "p1_pa", "p2_pa"):
            # a pressure measured in bar or MPa reads small; large is a load, not a unit
            if 0 < top < 1e5:
                hint = unit_hint(top, "Pa", lambda v: 1e5 <= v <= 1e8)
                warnings.warn(f"{source}: column {col}: maximum |value| {top:.6g} Pa is "
                              "implausible for a pressure of a loaded hydraulic jack (below "
                              f"1 bar); {hint} Write {col} in pascals.",
                              ImplausibleValueWarning, stacklevel=3)
            continue
        msg = check_plausible(key, top, f"{source}: column {col}: maximum |value|")
        if msg is not None:
            warnings.warn(msg, ImplausibleValueWarning, stacklevel=3)
