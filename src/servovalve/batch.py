"""Batch simulation: many (model, scenario) runs in one compiled call, with on-the-fly features.

>>> from servovalve.batch import simulate_batch, Feature      # doctest: +SKIP
>>> sc = default_scenario()
>>> runs = [("C5q", sc.updated(jack={"mass": m})) for m in (8.0, 10.0, 12.0)]
>>> b = simulate_batch(runs, record=("XJ", "P12"), record_dt=1e-3)
>>> b.features                     # DataFrame: one row per run, one column per feature
>>> b.result(1).XJ                 # the decimated record of run 1 as a Result

How it works: runs are grouped by what the lanes of a block must share (formulation, profiles,
dt, number of steps, recording interval), packed into parameter matrices and advanced by
``servovalve.bench.kernel.run_lanes`` — up to ``LANES`` runs side by side per block, blocks in
parallel over the cores (numba threads). Each run goes through exactly the arithmetic of a
single :func:`~servovalve.bench.simulate` call, so records are bit-identical to single runs.

**Features** are computed by accumulators inside the kernel, at every solver step, not from a
decimated record: a peak or a settling time taken from a decimated record would depend on the
recording interval, and a batch of 10 000 runs cannot afford full-resolution records (1e5 steps
× 12 signals × 8 B ≈ 10 MB per run). Each feature is defined on the full-resolution samples
t_j = j·dt, j = 1 … n_steps, that fall in its window t0 <= t_j < t1 (the t = 0 initial row
is excluded), so :func:`features_from_result` applied to a ``simulate(..., record_dt=dt)``
result gives the same numbers — bit for bit (sums are accumulated in step order, like
``numpy.cumsum``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import gc
import math
import time
import warnings
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .bench import kernel as K
from .bench import layout as LY
from .bench.result import SIGNAL_INFO, Result
from .bench.run import (
    first_row,
    initial_state,
    initial_state_problem,
    math_mode,
    nonfinite_message,
    pack,
    profile_arrays,
    repack_step,
    run_valve,
    tension_note,
    unbounded_law,
    unbounded_note,
)
from .bench.scenario import Scenario
from .bench.stability import ADVISORIES
from .features import (
    BATCH_SIGNALS,
    DEFAULT_FEATURES,
    FEATURE_KINDS,
    Feature,
    feature_from_dict,
    features_from_result,
    finish_feature,
    signal_name,
)
from .params import InputWarning, ParameterError
from .valves.registry import Valve, ValveModel, get_model

__all__ = [
    "Feature",
    "FEATURE_KINDS",
    "BATCH_SIGNALS",
    "DEFAULT_FEATURES",
    "BatchResult",
    "simulate_batch",
    "features_from_result",
    "feature_from_dict",
]

# --------------------------------------------------------------------------------------------
# The batch
# --------------------------------------------------------------------------------------------


@dataclass
class BatchResult:
    """Results of :func:`simulate_batch`, in the order of the runs given.

    Attributes
    ----------
    models : list of str
        Model name per run.
    scenarios : list of Scenario
        Scenario per run.
    features : pandas.DataFrame
        One row per run, one column per feature (NaN for a failed run).
    status : ndarray of int
        0 ok, 1 the state became non-finite, 2 the run diverged (an absurd pressure or speed),
        3 the step was too coarse; then ``t_fail`` is the time of the first bad step [s]. A run
        whose initial state at rest is non-finite or beyond the guard is failed at t = 0 (and
        not started); one with a non-finite recorded value is failed at that sample's time.
    t_fail : ndarray
        Time of the first bad step [s], NaN for runs that completed.
    n_unconverged : ndarray of int
        Steps of an iterated scheme (HF Newton) that ended above tolerance.
    worst_residual : ndarray
        Largest step residual of an iterated scheme [Pa] (0 for closed-form schemes).
    records : list of dict or None
        Per run: ``{"t": ..., signal: ...}`` decimated signals [SI], if any were recorded.
    wall_time : float
        Wall-clock time of the compiled calls [s].
    sample_steps : int
        Sum over runs of the solver steps (throughput = sample_steps / wall_time).
    feature_defs : tuple of Feature
    failures : list of (str or None)
        Per run: why it failed, naming the model, time and state, when the batch knows more
        than the status code (a bad initial state, a non-finite recorded value); else None.
    warnings : list of (str or None)
        Per run: the flag of an unbounded law whose |P12| exceeded
        :data:`~servovalve.bench.run.UNBOUNDED_P12_FACTOR` × the supply plus the load's
        pressure, or of a step too coarse for the run's own dynamics (as
        ``Result.status["warning"]`` of a single run); else None.
    step_errors : ndarray or None
        Per run: the step's estimated XJ error [m] by step doubling (``step_check``; NaN for a
        failed run or one not estimated), as ``Result.status["step_error"]``.
    """

    models: list[str]
    scenarios: list[Scenario]
    features: Any
    status: np.ndarray
    t_fail: np.ndarray
    records: list[dict[str, np.ndarray]] | None
    wall_time: float
    sample_steps: int
    feature_defs: tuple[Feature, ...] = field(default_factory=tuple)
    n_unconverged: np.ndarray | None = None
    worst_residual: np.ndarray | None = None
    failures: list[str | None] | None = None
    warnings: list[str | None] | None = None
    step_errors: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.models)

    @property
    def ok(self) -> np.ndarray:
        return self.status == K.STATUS_OK

    @property
    def throughput(self) -> float:
        """Sample-steps per second of the compiled calls [1/s]."""
        return self.sample_steps / self.wall_time if self.wall_time > 0 else math.inf

    def result(self, i: int) -> Result:
        """Run ``i`` as a :class:`Result` holding its decimated record."""
        if self.records is None:
            raise ParameterError("no signals were recorded; pass record=(...) to simulate_batch")
        sc = self.scenarios[i]
        sig = {k: v for k, v in self.records[i].items()}
        return Result(self.models[i], sc.name, sig, sc.numerics.dt, sc.n_steps, 0.0,
                      {"batch_index": i, "math": math_mode(sc)})

    def check(self) -> BatchResult:
        """Raise :class:`~servovalve.bench.SimulationError` if any run failed."""
        from .bench.run import SimulationError

        bad = np.flatnonzero(~self.ok)
        if bad.size:
            i = int(bad[0])
            why = self.failures[i] if self.failures is not None else None
            raise SimulationError(f"{bad.size} run(s) failed, first: run {i} (model "
                                  f"{self.models[i]}): " + (why or (
                                      f"{K.STATUS_NAMES[int(self.status[i])]} at t = "
                                      f"{self.t_fail[i]:.6g} s")))
        if self.n_unconverged is not None and np.any(self.n_unconverged > 0):
            i = int(np.argmax(self.n_unconverged > 0))
            raise SimulationError(f"run {i} (model {self.models[i]}): "
                                  f"{int(self.n_unconverged[i])} unconverged steps, worst "
                                  f"residual {self.worst_residual[i]:.3g} Pa")
        return self


#: Largest decimated record a batch may hold in memory [bytes].
MAX_BATCH_RECORD_BYTES = 8e9


@dataclass
class _Prepared:
    model: ValveModel
    scenario: Scenario
    prm: np.ndarray
    state: np.ndarray
    first_row: np.ndarray
    profiles: tuple[np.ndarray, ...]
    key: tuple
    valve: Valve | None = None
    #: why the initial state at rest is none a run can start from (None: healthy)
    problem: str | None = None
    #: the model's law does not bound P12 (bench.run.unbounded_law): its peak is watched
    unbounded: bool = False
    #: port pressures with the cavitation floor off: their lowest value is watched
    tension: bool = False
    #: steps between recorded rows (the scenario's, or the step check's short record)
    rec_every: int = 1


@functools.lru_cache(maxsize=4096)
def _valve_cached(hf, fluid, supply, mode: str, overrides: tuple) -> Valve:
    v = Valve.from_hf(hf, fluid, supply, gains=mode)
    if overrides:
        v = Valve(v.geometry, v.fluid, v.supply, v.gains.replace(**dict(overrides)))
    return v


def scenario_valve(sc: Scenario, gains: str | None = None) -> Valve:
    """:meth:`Scenario.valve` with a cache: fitted gains cost ~3 ms, grids repeat geometries."""
    return _valve_cached(sc.hf, sc.fluid, sc.supply, gains or sc.gains_mode,
                         tuple(sorted(sc.gains_overrides.items())))


def prepare_run(model: str | ValveModel, scenario: Scenario, gains: str | None = None,
                scheme: str = "default", rec_every: int | None = None) -> _Prepared:
    """Validate and pack one run (the same path as :func:`~servovalve.bench.simulate`),
    recording every ``rec_every`` steps (default: the scenario's ``rec_every``)."""
    m = get_model(model)
    if not isinstance(scenario, Scenario):
        raise ParameterError(f"a batch run needs a Scenario, got {type(scenario).__name__}")
    v = scenario_valve(scenario, gains) if m.strategy.needs_gains else run_valve(m, scenario)
    prm = pack(m, scenario, v, scheme)
    st = initial_state(m, scenario, v)
    profs = profile_arrays(scenario)
    num = scenario.numerics
    every = scenario.rec_every if rec_every is None else rec_every
    key = (int(prm[K.I.kind]), scenario.n_steps, every, num.dt,
           b"".join(a.tobytes() for a in profs), tuple(a.size for a in profs), num.fast_math)
    return _Prepared(m, scenario, prm, st, first_row(st, scenario), profs, key, v,
                     initial_state_problem(m, st, prm), unbounded_law(m, scenario, v),
                     m.strategy.has_ports and not scenario.numerics.cavitation, every)


def companion_run(p: _Prepared, s2: Scenario, gains: str | None = None,
                  scheme: str = "default") -> _Prepared:
    """:func:`prepare_run` of ``s2``, the step check's companion of the prepared run ``p`` (its
    scenario at another ``numerics.dt``, recording at its own interval), from ``p``: the valve,
    the initial state at rest, its first row and its checks depend on no step, so only the
    step's packed values are new (:func:`~servovalve.bench.run.repack_step`); with lines, a
    full :func:`prepare_run`."""
    prm = repack_step(p.prm, s2, p.valve) if p.valve is not None else None
    if prm is None:
        return prepare_run(p.model, s2, gains, scheme)
    every = s2.rec_every
    key = (int(prm[K.I.kind]), s2.n_steps, every, s2.numerics.dt, *p.key[4:])
    return dataclasses.replace(p, scenario=s2, prm=prm, key=key, rec_every=every)


@contextlib.contextmanager
def numba_threads(n: int | None) -> Iterator[int]:
    """Run the enclosed compiled calls on ``n`` numba threads (``None``: all cores)."""
    import numba

    old = numba.get_num_threads()
    n_max = numba.config.NUMBA_NUM_THREADS
    if n is not None:
        if not isinstance(n, int) or n < 1:
            raise ParameterError(f"workers = {n!r} must be a whole number >= 1")
        numba.set_num_threads(min(n, n_max))
    try:
        yield numba.get_num_threads()
    finally:
        numba.set_num_threads(old)


def _record_rows(names: Sequence[str]) -> tuple[list[str], np.ndarray]:
    sel = [signal_name(s, "record.signals") for s in names]
    if len(set(sel)) != len(sel):
        raise ParameterError(f"record.signals lists a signal twice: {list(names)}")
    return sel, np.array([BATCH_SIGNALS[s][0] for s in sel], dtype=np.int64)


def simulate_batch(runs: Iterable[tuple[str | ValveModel, Scenario]], *,
                   features: Iterable[Feature] = DEFAULT_FEATURES,
                   record: Sequence[str] = (), record_dt: float | None = None,
                   gains: str | None = None, threads: int | None = None,
                   progress: bool = False, scheme: str = "default",
                   step_check: bool = True) -> BatchResult:
    """Run many (model, scenario) pairs in lanes, in parallel, in compiled code.

    Parameters
    ----------
    runs : iterable of (model, Scenario)
        Model name (or :class:`ValveModel`) and scenario of each run. Runs may differ in any
        parameter, profile, dt or duration; they are grouped internally.
    features : iterable of Feature
        Scalar features accumulated at every solver step (default :data:`DEFAULT_FEATURES`).
    record : sequence of str
        Signals to keep as decimated time series (names of :data:`BATCH_SIGNALS`); empty: none.
    record_dt : float, optional
        Recording interval [s] (rounded to whole steps); default each scenario's
        ``numerics.record_dt``.
    gains : {"analytic", "fit"}, optional
        Simplified-model gains (default: each scenario's ``gains`` setting).
    threads : int, optional
        Numba threads (default: all cores).
    progress : bool
        Show a tqdm progress bar over runs.
    step_check : bool
        Estimate each completed run's XJ error by step doubling, as
        :func:`~servovalve.bench.simulate` does (:mod:`~servovalve.bench.steperror`: the runs
        at 2·dt, half their steps, in one more batch) into ``step_errors``, flagging in
        ``warnings`` a run whose step is too coarse for its own dynamics; False skips it.

    Returns
    -------
    BatchResult
        Failed (non-finite or diverged) runs do not raise, nor do unconverged steps: see
        ``status``, ``failures``, ``n_unconverged`` / :meth:`BatchResult.check`.

    Notes
    -----
    Every run gets the checks of :func:`~servovalve.bench.simulate`, reported per run instead
    of raised: an initial state at rest that is non-finite or beyond the divergence guard fails
    the run at t = 0 (it is not started); a non-finite recorded value fails it at that sample;
    the scenario's advisories (long runs, ``record_dt`` below ``dt`` or not a whole number of
    steps, a ``t_end`` that is not a whole number of recording intervals, a command beyond the
    travel) and the pre-run advisories (unstable loop, unresolved resonance, a step coarse for
    the loop, a load beyond the supply's force) are warned; and a run of an unbounded law
    (linear, A) whose largest |P12| over its steps exceeds
    :data:`~servovalve.bench.run.UNBOUNDED_P12_FACTOR` × the supply plus the load's pressure is
    flagged in ``warnings`` and by one InputWarning for the batch.

    Warns
    -----
    InputWarning
        As above: one warning per kind of pre-run advisory and one for the flagged runs.

    Examples
    --------
    >>> from servovalve.batch import simulate_batch
    >>> from servovalve.bench import default_scenario
    >>> from servovalve.faults import apply_faults
    >>> sc = default_scenario()
    >>> runs = [("C5q", apply_faults(sc, {"leakage": v}, model="C5q")) for v in (0.0, 2e-12)]
    >>> simulate_batch(runs).features                  # one row per run
    """
    with _gc_paused():
        return _simulate_batch(runs, features, record, record_dt, gains, threads, progress,
                               scheme, step_check)


@contextlib.contextmanager
def _gc_paused() -> Iterator[None]:
    """Hold the cyclic garbage collector while a batch is prepared and assembled: its runs'
    tables, packed vectors and records are thousands of long-lived objects made in a burst, none
    of them garbage, and every collection they trigger walks every object of the process."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def _simulate_batch(runs, features, record, record_dt, gains, threads, progress, scheme,
                    step_check) -> BatchResult:
    """:func:`simulate_batch` (its warnings name the caller's frame: stacklevel 3)."""
    import pandas as pd

    feats = tuple(features)
    names = [f.name for f in feats]
    if len(set(names)) != len(names):
        raise ParameterError(f"feature names must be unique, got {names}")
    rec_names, rec_sel = _record_rows(record)
    user_rec = list(rec_names)
    if step_check:  # the step check compares XJ and reads the top speed: recorded internally
        rec_names, rec_sel = _record_rows([*rec_names, *(
            s for s in ("XJ", "DXJ") if s not in rec_names)])
    prep: list[_Prepared] = []
    for i, item in enumerate(runs):
        try:
            model, sc = item
        except (TypeError, ValueError):
            raise ParameterError(f"run {i}: give (model, scenario) pairs") from None
        if record_dt is not None:
            sc = sc.updated(numerics={"record_dt": max(record_dt, sc.numerics.dt)})
        # nothing recorded for the caller: the step check's short record
        every = _check_every(sc) if step_check and not user_rec else None
        prep.append(prepare_run(model, sc, gains, scheme, rec_every=every))
    n = len(prep)
    seen: set[int] = set()
    noted: dict[str, list[tuple[int, str]]] = {what: [] for what, _check in ADVISORIES}
    for i, p in enumerate(prep):  # advisories once per distinct scenario object
        if id(p.scenario) not in seen:
            seen.add(id(p.scenario))
            p.scenario.check()
        for what, check in ADVISORIES:
            noted[what] += [(i, msg) for msg in check(p.model, p.scenario, p.valve, p.state)]
    for what, found in noted.items():  # one warning per kind for the batch, not one per run
        if found:
            i, msg = found[0]
            which = (f"{len(found)} of {len(prep)} runs have {what}; the first, run {i}"
                     if len(found) > 1 else f"run {i} has {what}")
            warnings.warn(f"{which}: {msg}", InputWarning, stacklevel=3)
    rec_bytes = sum(p.scenario.run_size().record_bytes for p in prep) if user_rec else 0
    if rec_bytes > MAX_BATCH_RECORD_BYTES:
        raise ParameterError(
            f"the batch would record {rec_bytes / 1e9:.3g} GB of signals ({n} runs); the limit is "
            f"{MAX_BATCH_RECORD_BYTES / 1e9:g} GB: record fewer signals, a coarser record_dt, or "
            "split the batch")
    out = _run_prepared(prep, feats, rec_names, rec_sel, threads, progress)
    status, t_fail, records, failures, fvals = out.status, out.t_fail, out.records, \
        out.failures, out.fvals
    flags = _flags(prep, out.peaks, out.lows, status, records)
    step_errors = None
    if step_check:
        step_errors = _step_check(prep, status, records, flags, gains, threads, scheme)
        records = None if not user_rec else [{k: v for k, v in r.items()
                                               if k == "t" or k in user_rec} for r in records]
    for f in feats:
        fvals[f.name][status != K.STATUS_OK] = np.nan
    found = [(i, w) for i, w in enumerate(flags) if w is not None]
    if found:
        i, msg = found[0]
        which = (f"{len(found)} of {n} runs are flagged; the first, run {i}" if len(found) > 1
                 else f"run {i} is flagged")
        warnings.warn(f"{which}: {msg}", InputWarning, stacklevel=3)
    return BatchResult([p.model.name for p in prep], [p.scenario for p in prep],
                       pd.DataFrame(fvals, columns=names), status, t_fail, records, out.wall,
                       out.steps, feats, out.n_bad, out.worst, failures, flags, step_errors)


@dataclass
class _Outcome:
    """What the compiled calls of :func:`_run_prepared` return, per run (see
    :class:`BatchResult`); ``peaks``: largest |P12| of the unbounded laws' runs, ``lows``:
    lowest P1, P2 of the port models' runs without the cavitation floor."""

    status: np.ndarray
    t_fail: np.ndarray
    n_bad: np.ndarray
    worst: np.ndarray
    records: list[dict[str, np.ndarray]] | None
    failures: list[str | None]
    fvals: dict[str, np.ndarray]
    peaks: np.ndarray
    lows: np.ndarray
    wall: float
    steps: int


def _run_prepared(prep: list[_Prepared], feats: tuple[Feature, ...], rec_names: list[str],
                  rec_sel: np.ndarray, threads: int | None, progress: bool) -> _Outcome:
    """Run the prepared runs, grouped into compiled calls: a run whose initial state is none a
    run can start from fails at t = 0 (not started), one with a non-finite recorded value fails
    at that sample; features and records of every run."""
    n = len(prep)
    fvals = {f.name: np.full(n, np.nan) for f in feats}
    status = np.zeros(n, dtype=np.int64)
    t_fail = np.full(n, np.nan)
    n_bad = np.zeros(n, dtype=np.int64)
    worst = np.zeros(n)
    records: list[dict[str, np.ndarray]] | None = [dict() for _ in range(n)] if rec_names \
        else None
    failures: list[str | None] = [p.problem for p in prep]
    for i, p in enumerate(prep):  # not started: failed at t = 0, as simulate refuses it
        if p.problem is not None:
            status[i] = K.STATUS_NONFINITE if "non-finite" in p.problem else K.STATUS_DIVERGED
            t_fail[i] = 0.0
    groups: dict[tuple, list[int]] = {}
    for i, p in enumerate(prep):
        if p.problem is None:
            groups.setdefault(p.key, []).append(i)
    peaks = np.full(n, np.nan)
    lows = np.full((n, 2), np.nan)
    finite = np.ones(n, dtype=bool)

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, unit="run", desc="batch", leave=False)
    wall = 0.0
    steps = 0
    with numba_threads(threads) as nthr:
        sub = K.LANES * nthr * 8 if bar is not None else n  # progress granularity
        for idx_all in groups.values():
            for s0 in range(0, len(idx_all), max(sub, 1)):
                idx = idx_all[s0:s0 + sub]
                wall += _run_group([prep[i] for i in idx], idx, feats, fvals,
                                   (status, t_fail, n_bad, worst), rec_names, rec_sel, records,
                                   peaks, lows, finite)
                steps += sum(prep[i].scenario.n_steps for i in idx)
                if bar is not None:
                    bar.update(len(idx))
    if bar is not None:
        bar.close()
    if records is not None:  # no non-finite value is returned with status ok
        for i, p in enumerate(prep):
            if status[i] == K.STATUS_OK and not finite[i]:
                msg = nonfinite_message(p.model.name, records[i])
                if msg is not None:
                    k = int(np.argmax(~np.all([np.isfinite(v) for v in records[i].values()],
                                              axis=0)))
                    status[i], t_fail[i], failures[i] = (K.STATUS_NONFINITE,
                                                         float(records[i]["t"][k]), msg)
    return _Outcome(status, t_fail, n_bad, worst, records, failures, fvals, peaks, lows, wall,
                    steps)


def _check_every(sc: Scenario) -> int:
    """Steps between the rows of the step check's record of a batch that records nothing for
    its caller: about :data:`~servovalve.bench.steperror.CHECK_ROWS` rows an even number of
    steps apart (its features are accumulated at every step, whatever the record), or the
    scenario's own interval when that is no shorter or the rows would outlast the run."""
    from .bench.steperror import CHECK_ROWS

    nu = sc.numerics
    k = 2 * max(1, math.ceil(sc.n_steps / (2 * CHECK_ROWS)))
    if k == nu.rec_every or k * nu.dt > nu.t_end:
        return nu.rec_every
    return k


def _step_check(prep: list[_Prepared], status: np.ndarray, records, flags: list[str | None],
                gains: str | None, threads: int | None, scheme: str) -> np.ndarray:
    """Per run, the step's estimated XJ error [m] from its companion at 2·dt
    (:mod:`~servovalve.bench.steperror`, all companions in one batch; NaN when not estimated);
    the warning of a run too coarse for its own dynamics, or whose companion fails, is joined to
    its ``flags``.

    The companions are validated as any scenario, packed at their own step
    (:func:`companion_run`), and run without the pre-run advisories and flags of a batch (their
    warnings are not the caller's), with XJ as their only record and no features."""
    from .bench import steperror as SE

    errs = np.full(len(prep), np.nan)
    made: dict[tuple[int, int], Scenario | None] = {}
    packed: dict[tuple[int, int, str], _Prepared] = {}
    todo: list[tuple[int, _Prepared]] = []
    for i, p in enumerate(prep):
        if status[i] != K.STATUS_OK:
            continue
        key = (id(p.scenario), p.rec_every)  # once per scenario object (held by prep)
        if key not in made:
            made[key] = SE.companion(p.scenario, p.rec_every)
        s2 = made[key]
        if s2 is None:
            continue
        mkey = (*key, p.model.name)
        if mkey not in packed:
            packed[mkey] = companion_run(p, s2, gains, scheme)
        todo.append((i, packed[mkey]))
    if not todo:
        return errs
    xj, xj_sel = _record_rows(("XJ",))
    b2 = _run_prepared([c for _i, c in todo], (), xj, xj_sel, threads, False)
    for r, (i, c) in enumerate(todo):
        p = prep[i]
        k = c.scenario.numerics.dt / p.scenario.numerics.dt
        if b2.status[r] != K.STATUS_OK:
            why = b2.failures[r] or (f"{K.STATUS_NAMES[int(b2.status[r])]} at t = "
                                     f"{b2.t_fail[r]:.6g} s")
            note = SE.companion_failed_note(p.model.name, p.scenario, why, k)
        else:
            rec, rec2 = records[i], b2.records[r]
            errs[i], t_err = SE.step_error(rec["t"], rec["XJ"], rec2["t"], rec2["XJ"], k)
            vmax = float(np.max(np.abs(rec["DXJ"]))) if rec["DXJ"].size else 0.0
            note = SE.step_error_note(p.model.name, p.scenario, errs[i], t_err, vmax, k)
        if note is not None:
            flags[i] = note if flags[i] is None else f"{flags[i]}; {note}"
    return errs


def _flags(prep: list[_Prepared], peaks: np.ndarray, lows: np.ndarray, status: np.ndarray,
           records) -> list[str | None]:
    """Per run, the flags of :func:`~servovalve.bench.run.unbounded_note` (its peak |P12| over
    every step, and at t = 0) and :func:`~servovalve.bench.run.tension_note` (its lowest port
    pressure over every step), joined by "; ", or None."""
    out: list[str | None] = [None] * len(prep)
    for i, p in enumerate(prep):
        if status[i] != K.STATUS_OK:
            continue
        rec = records[i] if records is not None else {}
        notes = []
        if p.unbounded:
            peak = max(float(peaks[i]), abs(float(p.state[LY.S.p12])))
            notes.append(unbounded_note(p.model, p.scenario, p.valve, peak,
                                        _time_of(rec, "P12", peak, True)))
        if p.tension:
            j = int(np.argmin(lows[i]))
            low = min(float(lows[i, j]), float(p.state[(LY.S.p1, LY.S.p2)[j]]))
            name = ("P1", "P2")[j]
            notes.append(tension_note(p.model, p.scenario, low, name,
                                      _time_of(rec, name, low, False)))
        notes = [n for n in notes if n is not None]
        out[i] = "; ".join(notes) if notes else None
    return out


def _time_of(rec: dict[str, np.ndarray], name: str, target: float, magnitude: bool
             ) -> float | None:
    """Time of the recorded sample of ``name`` that is the extreme ``target`` (the largest
    magnitude, or the lowest value), when the record holds it; None otherwise (the extreme fell
    between recorded samples)."""
    if name not in rec or not rec[name].size:
        return None
    x = np.abs(rec[name]) if magnitude else rec[name]
    k = int(np.argmax(x) if magnitude else np.argmin(x))
    return float(rec["t"][k]) if x[k] == target else None


def _run_group(items: list[_Prepared], idx: list[int], feats: tuple[Feature, ...],
               fvals: dict[str, np.ndarray], out_status: tuple, rec_names: list[str],
               rec_sel: np.ndarray, records, peaks: np.ndarray, lows: np.ndarray,
               finite: np.ndarray) -> float:
    """One compiled call for runs that share kind, profiles, dt, n_steps and rec_every; the
    largest |P12| over the steps goes to ``peaks`` for the runs of an unbounded law, the lowest
    P1 and P2 to ``lows`` for the port models' runs without the cavitation floor, whether every
    recorded value is finite to ``finite``."""
    import numba

    p0 = items[0]
    kind, n_steps, rec_every, dt = p0.key[:4]
    prm2 = np.ascontiguousarray(np.stack([p.prm for p in items]))
    states = np.ascontiguousarray(np.stack([p.state for p in items]))
    spec, band, slots = [], [], []
    for f in feats:
        n0, n1 = f.steps(dt, n_steps)
        row = BATCH_SIGNALS[f.signal][0]
        mine = []
        for op in FEATURE_KINDS[f.kind][0]:
            mine.append(len(spec))
            spec.append((row, K.FEATURE_OPS.index(op), n0, n1))
            band.append(f.band if f.band is not None else 0.0)
        slots.append((f, mine, n0, n1))
    watch = any(p.unbounded for p in items)
    if watch:  # the unbounded-law flag reads |P12| at every step, not the decimated record
        spec.append((BATCH_SIGNALS["P12"][0], K.FEATURE_OPS.index("maxabs"), 0, n_steps))
        band.append(0.0)
    low = any(p.tension for p in items)
    if low:  # so does the tension flag, the lowest port pressures
        for sig in ("P1", "P2"):
            spec.append((BATCH_SIGNALS[sig][0], K.FEATURE_OPS.index("min"), 0, n_steps))
            band.append(0.0)
    fspec = np.array(spec, dtype=np.int64).reshape(-1, 4)
    fband = np.array(band, dtype=float)
    nr = len(items)
    facc = np.zeros((nr, fspec.shape[0]))
    n_rec = n_steps // rec_every + 1 if rec_names else 1
    rec = np.zeros((nr, n_rec, rec_sel.size))
    st = np.zeros((nr, K.N_STATS))
    run = K.lanes_entry(kind, prm2, p0.key[6])  # numerics.fast_math: the kernel variant
    lanes = K.block_lanes(nr, numba.get_num_threads())
    args = (lanes, prm2, *p0.profiles, states, n_steps, rec_every, rec_sel, rec, fspec,
            fband, facc, st)
    # compile (or load) outside the timed call: zero steps on a copy of the states
    run(lanes, prm2, *p0.profiles, states.copy(), 0, rec_every, rec_sel, rec, fspec, fband,
        facc.copy(), st.copy())
    t0 = time.perf_counter()
    run(*args)
    wall = time.perf_counter() - t0
    status, t_fail, n_bad, worst = out_status
    ia = np.asarray(idx)
    status[ia] = st[:, 0].astype(np.int64)
    failed = st[:, 0] != K.STATUS_OK
    t_fail[ia[failed]] = (st[failed, 1] + 1) * dt
    n_bad[ia] = st[:, 2].astype(np.int64)
    worst[ia] = st[:, 3]
    for f, mine, n0, n1 in slots:
        fvals[f.name][ia] = finish_feature(f, [facc[:, j] for j in mine], n0, n1, dt)
    if watch:
        peaks[ia] = facc[:, -3 if low else -1]
    if low:
        lows[ia] = facc[:, -2:]
    if rec_names:
        # row j at (j rec_every) dt, the same float as simulate's (n + 1) dt
        t = np.array([(j * rec_every) * dt for j in range(n_rec)])
        for r, i in enumerate(idx):
            d = {"t": t}
            for c, name in enumerate(rec_names):
                col = rec[r, :, c]
                col[0] = _initial_value(items[r].first_row, name)
                d[name] = col.copy()
            records[i] = d
        finite[ia] = np.isfinite(rec).all(axis=(1, 2))
    return wall


_FIRST_COL = {n: i for i, n in enumerate(K.SIGNALS)}



def _initial_value(first_row: np.ndarray, name: str) -> float:
    """Batch signal ``name`` (a :data:`BATCH_SIGNALS` name) at t = 0, from the single run's
    first recorded row."""
    if name == "E":  # the tracking error, as the kernel's batch signal "err"
        return first_row[_FIRST_COL["com"]] - first_row[_FIRST_COL["xj"]]
    return first_row[_FIRST_COL[SIGNAL_INFO[name][0]]]


def run_variants(model: str | ValveModel, scenarios: Sequence[Scenario],
                 record: Sequence[str], *, rec_every: int = 1, threads: int | None = 1,
                 gains: str | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Variants of one scenario (same profiles, dt and length; any parameters) side by side
    in lanes, in one compiled call, with their records as one array.

    The lean path of :func:`simulate_batch` for callers that evaluate many nearby points (the
    base run and the finite-difference neighbours of a Jacobian): no feature accumulators,
    no per-run dictionaries, and no warm-up call (the first call compiles or loads the kernel).

    Parameters
    ----------
    model : str or ValveModel
        One model for every run.
    scenarios : sequence of Scenario
        The variants; they must share profiles, ``numerics.dt`` and ``n_steps``.
    record : sequence of str
        Signals to record (names of :data:`BATCH_SIGNALS`).
    rec_every : int
        Record every this many steps (row j is the state at t = j·rec_every·dt; row 0 the
        initial state).
    threads : int, optional
        Numba threads (default 1; ``None``: all cores).
    gains : {"analytic", "fit"}, optional
        Simplified-model gains (default: each scenario's).

    Returns
    -------
    rec : ndarray (n_runs, n_steps // rec_every + 1, len(record))
        Records [SI]; meaningless for a failed run.
    status : ndarray of int
        Kernel status per run (0 ok).
    t_fail : ndarray
        Time of the first bad step [s] (NaN if none).
    wall : float
        Wall time of the compiled call [s].
    """
    names, sel = _record_rows(record)
    if not isinstance(rec_every, int) or rec_every < 1:
        raise ParameterError(f"rec_every = {rec_every!r} must be a whole number >= 1")
    prep = [prepare_run(model, sc, gains) for sc in scenarios]
    if not prep:
        raise ParameterError("run_variants: no scenario given")
    kind, n_steps, _re, dt, *_prof = prep[0].key
    k0 = (kind, n_steps, dt, *prep[0].key[4:])
    for i, p in enumerate(prep):
        if (p.key[0], p.key[1], p.key[3], *p.key[4:]) != k0:
            raise ParameterError(f"run_variants: scenario {i} differs from scenario 0 in its "
                                 "profiles, numerics.dt, numerics.fast_math or length (or "
                                 "model kernel)")
    nr = len(prep)
    n_rec = n_steps // rec_every + 1
    prm2 = np.ascontiguousarray(np.stack([p.prm for p in prep]))
    states = np.ascontiguousarray(np.stack([p.state for p in prep]))
    rec = np.empty((nr, n_rec, sel.size))
    fspec = np.zeros((0, 4), dtype=np.int64)
    fband = np.zeros(0)
    facc = np.zeros((nr, 0))
    st = np.zeros((nr, K.N_STATS))
    with numba_threads(threads) as nthr:
        t0 = time.perf_counter()
        K.lanes_entry(kind, prm2, prep[0].key[6])(K.block_lanes(nr, nthr), prm2,
                                                  *prep[0].profiles, states, n_steps, rec_every,
                                                  sel, rec, fspec, fband, facc, st)
        wall = time.perf_counter() - t0
    for r, p in enumerate(prep):
        for c, name in enumerate(names):
            rec[r, 0, c] = _initial_value(p.first_row, name)
    status = st[:, 0].astype(np.int64)
    t_fail = np.where(status != K.STATUS_OK, (st[:, 1] + 1) * dt, np.nan)
    return rec, status, t_fail, wall
