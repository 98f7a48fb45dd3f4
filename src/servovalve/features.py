"""Features: scalar summaries of a run, computed at every solver step.

A :class:`Feature` reduces one signal over a time window (RMS, mean, peak, extremes, first and
last values, drop, rise, settling time). The batch kernel accumulates them on the fly, in
compiled code, from the full-resolution samples t_j = j·dt that fall in the window
(t0 <= t_j < t1, the t = 0 initial row excluded); :func:`features_from_result` computes the same
numbers from a ``simulate(..., record_dt=dt)`` result, bit for bit (sums in step order).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .bench import kernel as K
from .bench.result import SIGNAL_INFO, Result
from .params import ParameterError

__all__ = ["Feature", "FEATURE_KINDS", "BATCH_SIGNALS", "DEFAULT_FEATURES", "feature_from_dict",
           "features_from_result", "signal_name", "finish_feature"]

#: Signals a feature or a record can use: canonical name -> (kernel batch row, unit, meaning);
#: the tracking error and every recorded signal of the batch layout, named as in results.
BATCH_SIGNALS: dict[str, tuple[int, str, str]] = {
    "E": (K.B.err, "m", "tracking error Com - XJ"),
    **{name: (getattr(K.B, col), unit, doc) for name, (col, unit, _f, doc) in SIGNAL_INFO.items()
       if col in K.B._fields},
}
_SIG_LOOKUP = {k.lower(): k for k in BATCH_SIGNALS}

#: Feature kinds -> (kernel accumulators, description). The unit is the signal's unless noted.
FEATURE_KINDS: dict[str, tuple[tuple[str, ...], str]] = {
    "rms": (("sumsq",), "root mean square over the window"),
    "mean": (("sum",), "mean over the window"),
    "peak": (("maxabs",), "largest magnitude |x| over the window"),
    "max": (("max",), "maximum over the window"),
    "min": (("min",), "minimum over the window"),
    "initial": (("first",), "value at the first sample of the window"),
    "final": (("last",), "value at the last sample of the window"),
    "drop": (("first", "min"), "x(t0) - min x: how far the signal falls (e.g. back-drive of XJ)"),
    "rise": (("first", "max"), "max x - x(t0): how far the signal rises"),
    "settling_time": (("lastout",),
                      "[s] time from t0 to the first sample after which |x| stays <= band; "
                      "NaN if |x| > band at the end of the window"),
}


def signal_name(name: str, where: str) -> str:
    key = _SIG_LOOKUP.get(str(name).strip().lower())
    if key is None:
        raise ParameterError(f"{where} = {name!r}: unknown signal; choose one of "
                             f"{', '.join(BATCH_SIGNALS)}")
    return key


@dataclass(frozen=True)
class Feature:
    """A scalar feature of one run, computed at every solver step.

    Parameters
    ----------
    name : str
        Column name in the dataset, e.g. ``"e_rms"``.
    kind : str
        One of :data:`FEATURE_KINDS`.
    signal : str
        One of :data:`BATCH_SIGNALS` (case-insensitive), e.g. ``"E"`` (tracking error), ``"P12"``.
    window : (float, float) or None
        Time window [t0, t1) [s]; ``None``: the whole run (t > 0). ``t1`` may be ``inf``.
    band : float or None
        Tolerance band of ``settling_time`` in the signal's unit (required there, unused else).
    """

    name: str
    kind: str
    signal: str
    window: tuple[float, float] | None = None
    band: float | None = None

    def __post_init__(self) -> None:
        where = f"features.{self.name}"
        if not isinstance(self.name, str) or not self.name.strip():
            raise ParameterError("a feature needs a non-empty name")
        if self.kind not in FEATURE_KINDS:
            raise ParameterError(f"{where}.kind = {self.kind!r}: choose one of "
                                 f"{', '.join(FEATURE_KINDS)}")
        object.__setattr__(self, "signal", signal_name(self.signal, f"{where}.signal"))
        if self.window is not None:
            try:
                t0, t1 = (float(x) for x in self.window)
            except (TypeError, ValueError):
                raise ParameterError(f"{where}.window = {self.window!r}: give [t0, t1] in s"
                                     ) from None
            if not (math.isfinite(t0) and t0 >= 0 and t1 > t0):
                raise ParameterError(f"{where}.window = [{t0:g}, {t1:g}] s: need 0 <= t0 < t1")
            object.__setattr__(self, "window", (t0, t1))
        if self.kind == "settling_time":
            if self.band is None or not (isinstance(self.band, int | float) and
                                         math.isfinite(self.band) and self.band > 0):
                raise ParameterError(f"{where}.band = {self.band!r}: settling_time needs a "
                                     f"band > 0 in {self.unit_of_signal}")
            object.__setattr__(self, "band", float(self.band))
        elif self.band is not None:
            raise ParameterError(f"{where}.band: only settling_time takes a band")

    @property
    def unit_of_signal(self) -> str:
        return BATCH_SIGNALS[self.signal][1]

    @property
    def unit(self) -> str:
        """Unit of the feature value."""
        return "s" if self.kind == "settling_time" else self.unit_of_signal

    def describe(self) -> str:
        w = ("whole run" if self.window is None
             else f"{self.window[0]:g} <= t < {self.window[1]:g} s")
        band = f", band {self.band:g} {self.unit_of_signal}" if self.band is not None else ""
        return f"{self.kind} of {self.signal} ({BATCH_SIGNALS[self.signal][2]}), {w}{band}"

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"kind": self.kind, "signal": self.signal}
        if self.window is not None:
            d["window"] = list(self.window)
        if self.band is not None:
            d["band"] = self.band
        return d

    def steps(self, dt: float, n_steps: int) -> tuple[int, int]:
        """Step window [n0, n1) of the kernel: step n is the sample at t = (n + 1) dt [s]."""
        return _window_steps(self.window, dt, n_steps, f"features.{self.name}")


def feature_from_dict(name: str, spec: Mapping[str, Any]) -> Feature:
    """Build a :class:`Feature` from a study-file table, naming any bad key."""
    if not isinstance(spec, Mapping):
        raise ParameterError(f"features.{name} must be a table like "
                             "{ kind = \"rms\", signal = \"E\" }")
    known = {"kind", "signal", "window", "band"}
    bad = sorted(set(spec) - known)
    if bad:
        raise ParameterError(f"unknown key(s) features.{name}.{', '.join(bad)}; known: "
                             f"{', '.join(sorted(known))}")
    for key in ("kind", "signal"):
        if key not in spec:
            raise ParameterError(f"features.{name}.{key} is missing")
    return Feature(name, spec["kind"], spec["signal"], spec.get("window"), spec.get("band"))


#: Features of a study when it names none: tracking error, load pressure, EHSV current,
#: settling after the 0.25 s command step and back-drive during the supply dip (paper scenario).
DEFAULT_FEATURES: tuple[Feature, ...] = (
    Feature("e_rms", "rms", "E"),
    Feature("e_peak", "peak", "E"),
    Feature("p12_peak", "peak", "P12"),
    Feature("i_rms", "rms", "I"),
    Feature("i_peak", "peak", "I"),
)


def _window_steps(window, dt: float, n_steps: int, where: str) -> tuple[int, int]:
    # sample j = n + 1 sits at t_j = j dt; the 1e-9 tolerance matches the profiles' breakpoints
    if window is None:
        j0, j1 = 1, n_steps + 1
    else:
        t0, t1 = window
        j0 = max(1, math.ceil(t0 / dt - 1e-9))
        j1 = n_steps + 1 if math.isinf(t1) else min(n_steps + 1, math.ceil(t1 / dt - 1e-9))
    if j1 <= j0:
        raise ParameterError(f"{where}.window = {list(window)} s holds no sample of a run of "
                             f"{n_steps * dt:g} s at dt = {dt:g} s")
    return j0 - 1, j1 - 1


def finish_feature(feature: Feature, acc: Sequence[np.ndarray], n0: int, n1: int, dt: float
            ) -> np.ndarray:
    """Feature values from raw accumulators (same arithmetic as :func:`features_from_result`)."""
    k = feature.kind
    if k == "rms":
        return np.sqrt(acc[0] / (n1 - n0))
    if k == "mean":
        return acc[0] / (n1 - n0)
    if k == "drop":
        return acc[0] - acc[1]
    if k == "rise":
        return acc[1] - acc[0]
    if k == "settling_time":
        return _settling(acc[0], n0, n1, dt, feature.window)
    return np.asarray(acc[0], dtype=float)


def _settling(last_out: np.ndarray, n0: int, n1: int, dt: float, window) -> np.ndarray:
    t0 = (n0 + 1) * dt if window is None else window[0]
    last_out = np.asarray(last_out, dtype=float)
    # first in-band sample after the last out-of-band one is step last_out + 1, at (n + 2) dt
    ts = np.where(last_out < 0, (n0 + 1) * dt, (last_out + 2.0) * dt) - t0
    return np.where(last_out >= n1 - 1, np.nan, np.maximum(ts, 0.0))


def features_from_result(result: Result, features: Iterable[Feature] = DEFAULT_FEATURES
                         ) -> dict[str, float]:
    """The same features from a full-resolution single run (``record_dt == dt``).

    Parameters
    ----------
    result : Result
        A :func:`~servovalve.bench.simulate` result recorded at every step.
    features : iterable of Feature

    Returns
    -------
    dict
        Feature name -> value, in the feature's unit.
    """
    t = result.t
    dt = result.dt
    if t.size != result.n_steps + 1 or not np.isclose(t[1], dt, rtol=1e-9):
        raise ParameterError("features_from_result needs a full-resolution record "
                             "(simulate(..., record_dt=dt))")
    out = {}
    for f in features:
        x = (result.Com - result.XJ) if f.signal == "E" else result[f.signal]
        n0, n1 = f.steps(dt, result.n_steps)
        seg = x[n0 + 1:n1 + 1]  # rows j = n + 1
        accs = []
        for op in FEATURE_KINDS[f.kind][0]:
            if op == "sumsq":
                accs.append(np.cumsum(seg * seg)[-1])
            elif op == "sum":
                accs.append(np.cumsum(seg)[-1])
            elif op == "maxabs":
                accs.append(np.max(np.abs(seg)))
            elif op == "max":
                accs.append(np.max(seg))
            elif op == "min":
                accs.append(np.min(seg))
            elif op == "first":
                accs.append(seg[0])
            elif op == "last":
                accs.append(seg[-1])
            else:  # lastout
                out_idx = np.flatnonzero(np.abs(seg) > f.band)
                accs.append(float(n0 + out_idx[-1]) if out_idx.size else -1.0)
        out[f.name] = float(finish_feature(f, [np.asarray(a) for a in accs], n0, n1, dt))
    return out
