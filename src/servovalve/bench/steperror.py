r"""After a run: an a-posteriori estimate of its step's error in XJ, by step doubling.

The bench's step is first order in dt (backward Euler for the stiff speed and pressures, the
controller reading XJ one step late, the current held over the step; :mod:`.kernel`), so a
run's position error behaves as e(t) ≈ C(t)·dt once dt resolves the run's own dynamics. The
same run at 2·dt (the *companion*) then has the error 2·C·dt, and

.. math::

    \hat e(t) = \left|X_J^{(dt)}(t) - X_J^{(2\,dt)}(t)\right| \approx |C(t)|\,dt

estimates the run's own error at every common sample, whatever made it: a loop gain near its
limit, a hydraulic resonance damped numerically, dry friction, a supply dip, a heavy load. No
heuristic on one mechanism is involved, and the run itself is untouched (its kernel, its
speed, its bits): the companion is a second, half-length run of the same compiled kernel.

What a resolved run's error is: the controller's one-step delay alone shifts the trajectory by
about one step, an error of about max|DXJ|·dt; a run is announced when the estimate exceeds
:data:`TRAVEL_STEPS` steps' travel at its top speed plus :data:`STROKE_FRACTION` of the stroke
(the resolution of a position sensor), i.e. when the step is too coarse for the run's own
dynamics. When the companion itself fails (the step is within a factor two of where the scheme
stops resolving the motion) the estimate is not available and that is announced instead.
Where 2·dt is outside the declared range of ``numerics.dt`` (or longer than the run, or too
coarse for the scenario's lines between valve and jack), the
companion is the run at dt/2 instead (twice the run's steps): X(dt) − X(dt/2) = C·dt/2, so the
estimate is twice their difference.
"""

from __future__ import annotations

import functools
import warnings

import numpy as np

from ..params import ParameterError

__all__ = ["TRAVEL_STEPS", "STROKE_FRACTION", "companion", "step_error", "step_error_note",
           "companion_failed_note", "tolerance", "CHECK_ROWS"]

#: A resolved run's XJ error is a few steps' travel at its top speed (first order: the
#: controller's one-step delay is a time shift of about one step); beyond this many the step is
#: too coarse for the run's own dynamics.
TRAVEL_STEPS = 5.0
#: ... plus this fraction of the stroke xj_max (a position sensor's resolution: an error below it
#: is no error a bench can see).
STROKE_FRACTION = 1e-4
#: Rows of the record a batch keeps for the check when it records nothing for its caller (the
#: XJ error of a resolved run varies on the loop's time scale, far slower than a row).
CHECK_ROWS = 1000


def companion(scenario, rec_every: int | None = None):
    """The scenario at 2·dt, recording at times the run records (every other recorded row of the
    run when its rows are an odd number of steps apart); at dt/2 (recording at the run's own
    times) when 2·dt is outside the declared range of ``numerics.dt``, longer than the run, or
    too coarse for the scenario's lines; None when neither can run. ``rec_every``: the steps
    between the run's recorded rows when it records otherwise than its scenario (a batch's
    short record for the check)."""
    nu = scenario.numerics
    every = nu.rec_every if rec_every is None else rec_every
    coarse = False
    if scenario.line.on:
        from ..formulations.line import max_dt

        # lines refuse a step that does not resolve their first resonance
        coarse = 2.0 * nu.dt > max_dt(scenario.line, scenario.fluid)
    nu2 = _companion_numerics(nu, every, coarse)
    return None if nu2 is None else scenario.with_numerics(nu2, ("dt", "record_dt"))


@functools.lru_cache(maxsize=256)
def _companion_numerics(nu, every: int, coarse_for_lines: bool):
    """The companion's ``[numerics]`` (:func:`companion`) of a run with numerics ``nu``
    recording every ``every`` steps, or None; cached: a batch's runs share a few."""
    rec = every * nu.dt if every % 2 == 0 else 2.0 * every * nu.dt
    if rec > nu.t_end:
        rec = 2.0 * nu.dt
    overs = [{"dt": 2.0 * nu.dt, "record_dt": rec},
             {"dt": 0.5 * nu.dt, "record_dt": every * nu.dt}]
    if coarse_for_lines:
        overs = overs[1:]
    for over in overs:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return nu.replace(**over)
        except ParameterError:
            continue
    return None


def step_error(t: np.ndarray, xj: np.ndarray, t2: np.ndarray, xj2: np.ndarray,
               k: float = 2.0) -> tuple[float, float]:
    """The estimated XJ error [m] of the run (``t``, ``xj``: its record [s], [m]) from its
    companion at k·dt (``t2``, ``xj2``), and the time [s] of its largest value: the largest
    |XJ(dt) − XJ(k·dt)|/|k − 1| (first order) over the companion's samples within the run's
    record (the run's XJ interpolated at them; the same instants when the records align, which
    :func:`companion` arranges)."""
    if t.size == 0 or t2.size == 0:
        return 0.0, 0.0
    keep = t2 <= t[-1] * (1.0 + 1e-12)
    t2, xj2 = t2[keep], xj2[keep]
    if t2.size == 0:
        return 0.0, 0.0
    d = np.abs(np.interp(t2, t, xj) - xj2) / abs(k - 1.0)
    j = int(np.argmax(d))
    return float(d[j]), float(t2[j])


def tolerance(scenario, vmax: float) -> float:
    """The error [m] a resolved run stays within: :data:`TRAVEL_STEPS` steps' travel at its top
    speed ``vmax`` [m/s] plus :data:`STROKE_FRACTION` of the stroke."""
    return (TRAVEL_STEPS * vmax * scenario.numerics.dt
            + STROKE_FRACTION * scenario.jack.xj_max)


def step_error_note(model_name: str, scenario, err: float, t_err: float, vmax: float,
                    k: float = 2.0) -> str | None:
    """The warning for a run whose estimated XJ error ``err`` [m] (at ``t_err`` [s]; top speed
    ``vmax`` [m/s]; its companion at ``k``·dt) exceeds :func:`tolerance`, or None."""
    tol = tolerance(scenario, vmax)
    if not err > tol:
        return None
    dt = scenario.numerics.dt
    # first order: the error scales with dt, so dt·tol/err brings it within the tolerance
    # (the tolerance's travel term shrinks with dt too, hence the margin of two)
    return (f"model {model_name}: step too coarse: estimated XJ error {err:.3g} m at t = "
            f"{t_err:.6g} s (|XJ(dt) - XJ({k:g}·dt)|/{abs(k - 1.0):g}, first order), above what "
            f"a resolved run makes, {TRAVEL_STEPS:g} steps' travel at its top speed max|DXJ| = "
            f"{vmax:.3g} m/s "
            f"plus {STROKE_FRACTION:g} of the stroke = {tol:.3g} m: the step dt = {dt:.3g} s "
            f"does not resolve this run's own dynamics; use dt <= "
            f"{0.5 * dt * tol / err:.3g} s (or check the result at dt/4)")


def companion_failed_note(model_name: str, scenario, why: str, k: float = 2.0) -> str:
    """The warning for a run whose companion at ``k``·dt failed (``why``): its step's error
    could not be estimated."""
    dt = scenario.numerics.dt
    return (f"model {model_name}: step error not estimated: the same run at {k:g}·dt = "
            f"{k * dt:.3g} s fails ({why}), so dt = {dt:.3g} s is within a factor {max(k, 2):g} "
            f"of a step that does not resolve the motion and its error may be large; check the "
            f"result at dt/4")

