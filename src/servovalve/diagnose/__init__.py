"""Fault diagnosis: which fault, how severe, and its trend over records (docs/diagnose.md).

>>> import servovalve                                                       # doctest: +SKIP
>>> d = servovalve.diagnose("bit.csv", model="SQ")
>>> d.table, d.verdict, d.figures
>>> d.write("diag-out")
>>> tr = servovalve.diagnose.trend("records/", model="SQ")
"""

from __future__ import annotations

import time
from typing import Any

from .calibration import (
    N_CALIBRATION,
    Calibration,
    bit_scenario,
    cached_calibration,
    calibrate,
    real_records,
)
from .core import DiagnoseError, examined_faults
from .result import Diagnosis
from .trend import Trend, trend

__all__ = ["diagnose", "Diagnosis", "DiagnoseError", "Calibration", "calibrate", "trend",
           "Trend", "bit_scenario", "real_records", "examined_faults", "N_CALIBRATION"]


def diagnose(record: Any, model: str = "SQ", faults: str | list[str] | None = "all", *,
             scenario=None, baseline: Any = None, noise: dict[str, float] | None = None,
             dt: float | None = None, calibration: Calibration | str | None = "auto",
             reference: str = "HF", alpha: float = 0.005, n_calibration: int = N_CALIBRATION,
             pairs: bool = True, spread: bool = True) -> Diagnosis:
    """Diagnose one record: every fault mode present, absent or ambiguous, with its severity.

    Parameters
    ----------
    record : path, DataFrame, dict or Result
        As :func:`servovalve.identify` takes it: inputs ``t_s`` [s], ``com_m`` [m] (or
        ``i_a`` [A]), ``fr_n`` [N], ``psr_pa`` [Pa]; measured outputs any of ``xj_m``,
        ``dxj_m_s``, ``p12_pa``, ``p1_pa``, ``p2_pa``, ``xs_m`` and ``i_a`` (an output when
        ``com_m`` is present too).
    model : str
        Monitor model (registry name); SQ by default.
    faults : "all" or list of str
        Fault modes to examine (``all``: every mode except those acting on a measured input).
    scenario : Scenario or path, optional
        The unit's nominal parameters (default: the paper's).
    baseline : path, DataFrame, dict or Result, optional
        A healthy record of the same unit on the same inputs: its residual against the
        monitor (model error and the unit's own spread) is removed from the record's.
    noise : dict, optional
        Known noise σ per signal [SI] (default: estimated from the record).
    dt : float, optional
        Monitor solver step [s] (default 1e-4).
    calibration : Calibration, path, "auto" or None
        The detection calibration: ``auto`` reads it from the cache or computes it
        (``n_calibration`` healthy records of ``reference``, once per input sequence, noise
        levels and monitor); None: an uncalibrated χ² threshold (the report says so). A
        calibration also carries the monitor's model error on the record's inputs, removed from
        the record, and the goodness-of-fit threshold (status ``unexplained``).
    reference : str
        The model standing for the real system in the calibration.
    alpha : float
        False-alarm rate per record the threshold on D is set for (the goodness-of-fit test
        adds :data:`~.calibration.OMNIBUS_ALPHA`).
    pairs : bool
        Fit double faults among the best singles.
    spread : bool
        Fit the unit's manufacturing spread (:data:`~.core.SPREAD`) under its prior.

    Returns
    -------
    Diagnosis
        ``table`` (fault, verdict, severity, ci_low, ci_high, unit), ``verdict``,
        ``figures``, ``report()``, ``write(dir)``.
    """
    import numpy as np

    from .core import fit_hypotheses, refine_joint, setup
    from .result import decide

    t0 = time.perf_counter()
    st = setup(record, model, faults, scenario, noise, dt)
    notes = []
    if baseline is not None:
        b = setup(baseline, model, [f.name for f in st.faults], scenario, st.sigma, dt)
        if b.meas.size != st.meas.size or b.columns != st.columns or \
                not np.allclose(b.t, st.t):
            raise DiagnoseError("the baseline record must have the record's sample times and "
                                "signals")
        y0 = b.predict([((), ())])[0]
        if y0 is None:
            raise DiagnoseError("the healthy monitor's run on the baseline's inputs fails")
        # measured − model of the healthy unit: the model error the monitor carries on these
        # inputs, removed from the record
        st.meas = st.meas - (b.meas - y0)
        # the difference of two noisy records has √2 times the noise of one
        st.scale = st.scale / np.sqrt(2.0)
        st.sigma = {k: v * np.sqrt(2.0) for k, v in st.sigma.items()}
        notes.append(f"baseline {b.source}: its residual against the healthy monitor is "
                     "removed from the record's (noise levels × √2)")
        if calibration == "auto":
            calibration = None
            notes.append("with a baseline the model error is removed: the χ² threshold is used")
    cal = None
    if isinstance(calibration, Calibration):
        cal = calibration
    elif isinstance(calibration, str) and calibration == "auto":
        cal, note = cached_calibration(st, reference=reference, n=n_calibration, alpha=alpha)
        notes.append(note)
    elif calibration is not None:
        cal = Calibration.load(calibration)
    if cal is not None:
        missing = [f.name for f in st.faults if f.name not in cal.scale]
        if missing or cal.model != st.model.name:
            raise DiagnoseError(f"the calibration was made for model {cal.model} and faults "
                                f"{', '.join(cal.scale)}; it lacks {', '.join(missing) or '-'}"
                                f" / monitor {st.model.name}: calibrate again")
        off = {c: st.sigma[c] / cal.sigma[c] for c in st.columns if c in cal.sigma}
        bad = {c: r for c, r in off.items() if not 0.75 <= r <= 1.33}
        if bad:
            notes.append("warning: the record's noise differs from the calibration's ("
                         + ", ".join(f"{c} × {r:.2g}" for c, r in bad.items())
                         + "): the false-alarm rate is not the calibrated one")

        err = cal.correction(st)
        if err is not None:
            # the monitor's model error on these inputs, measured on the calibration's healthy
            # units, as the calibration removed it from each of them
            st.meas = st.meas - err
            st.scale = st.scale / np.sqrt(1.0 + 1.0 / cal.n)
            notes.append(f"the monitor's model error on these inputs (mean over the {cal.n} "
                         f"healthy {cal.reference} records of the calibration) is removed "
                         "from the record")
        elif cal.model_error:
            raise DiagnoseError("the calibration was made for other inputs, signals or unit "
                                "parameters than this record's: its model error and threshold "
                                "do not apply (calibrate again, or --calibration auto)")

    from .result import scales

    q, thr = scales(st, cal, alpha)

    def rank(healthy, singles):
        # the pairs grow from the single that decide() will choose: the lowest Σr² among those
        # past the threshold
        passed = sorted((n for n, h in singles.items() if (healthy.cost - h.cost) / q[n] > thr),
                        key=lambda n: singles[n].cost)
        return passed + sorted((n for n in singles if n not in passed),
                               key=lambda n: singles[n].cost)

    healthy, singles, doubles, _grid = fit_hypotheses(st, pairs=pairs, rank=rank, spread=spread)
    dec = decide(st, healthy, singles, doubles, cal, alpha,
                 refine=(lambda h: refine_joint(st, h)) if spread else None)
    return Diagnosis(dec["table"], dec["verdict"], dec["status"], dec["hypotheses"],
                     dec["threshold"], dec["alpha"], cal, dec["chosen"], healthy,
                     dec["detectable"], st, notes, time.perf_counter() - t0, st.refused)


def _callable_module() -> None:
    # ``servovalve.diagnose(record, ...)`` calls :func:`diagnose`; the package also holds
    # ``trend``, ``calibrate``, ``Diagnosis``
    import sys
    import types

    class _Module(types.ModuleType):
        def __call__(self, *args, **kwargs):
            return diagnose(*args, **kwargs)

    sys.modules[__name__].__class__ = _Module


_callable_module()
