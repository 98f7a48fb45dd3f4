"""The rig's test procedures: one function per standard test (docs/rig.md).

Every procedure drives the EHSV with its current waveform (:func:`.engine.spool_response`),
evaluates the valve at the test's port conditions (:mod:`.engine`) and reduces the raw curves to
data-sheet quantities (:mod:`.metrics`). Currents are in A, flows in m^3/s, pressures in Pa;
"%" is % of rated current unless stated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..bench.coil import coil_response, coil_rest
from ..params import EHSV, Coil, ParameterError
from ..valves.registry import Valve, ValveModel
from . import engine as E
from . import metrics as M

__all__ = ["RigSettings", "Quantity", "TestOutcome", "TESTS", "TEST_ORDER", "applicability",
           "run_test"]


@dataclass(frozen=True)
class RigSettings:
    """Stand settings of the tests (SI; percentages of rated current where stated).

    Attributes
    ----------
    rated_dp : float
        Valve pressure drop of the no-load flow test (supply minus return with the control ports
        connected) [Pa]; data sheets rate flow at 7 MPa.
    psr : float or None
        Supply minus return of every other test [Pa]; None: the valve's ``supply.psr_nom``.
    cycle_period : float
        Period of the slow ±100 % triangles (no-load flow, leakage) [s]. The EHSV's mean delay
        1/ωSP makes a triangle look wider by 8/(period·ωSP) of rated current (0.02 % at 40 s
        with the defaults), far below a data sheet's hysteresis.
    cycle_points : int
        Samples per triangle cycle at which the valve is evaluated [-].
    threshold_amplitude : float
        Half-amplitude of the small reversals of the threshold test [% rated current].
    threshold_offset : float
        Operating point of the threshold test [% rated current].
    threshold_period : float
        Period of the small reversals [s].
    threshold_eps : float
        Detection level of an output change [% of rated flow].
    pgain_span : float
        Half-width of the sweep through null of the pressure-gain test [% rated current]; doubled
        (up to 100 %) until the blocked-port pressure passes ±80 % of supply.
    pgain_points : int
        Samples per cycle of the pressure-gain sweep [-].
    pgain_window : float
        The null slope is fitted where |P12| <= this [% of supply]; the HF zero-flow curve bends
        within a few per cent of supply of null (docs/theory.md §5.4-5.5), so the window is
        small.
    load_currents : tuple of float
        Currents of the load curves [% rated current].
    load_points : int
        Load pressures per load curve, −PSR..+PSR [-].
    freq_amplitudes : tuple of float
        Sine amplitudes of the frequency response [% rated current].
    freq_min, freq_max : float
        Frequency range [Hz] (log spaced).
    freq_points : int
        Number of frequencies (>= 30).
    freq_samples : int
        Samples per period [-].
    step_amplitude : float
        Final current of the step [% rated current].
    """

    rated_dp: float = 7e6
    psr: float | None = None
    cycle_period: float = 40.0
    cycle_points: int = 8000
    threshold_amplitude: float = 5.0
    threshold_offset: float = 0.0
    threshold_period: float = 20.0
    threshold_eps: float = 0.002
    pgain_span: float = 5.0
    pgain_points: int = 20000
    pgain_window: float = 2.0
    load_currents: tuple[float, ...] = (25.0, 50.0, 75.0, 100.0, -25.0, -50.0, -75.0, -100.0)
    load_points: int = 201
    freq_amplitudes: tuple[float, ...] = (25.0, 100.0)
    freq_min: float = 5.0
    freq_max: float = 1000.0
    freq_points: int = 40
    freq_samples: int = 200
    step_amplitude: float = 100.0

    def __post_init__(self) -> None:
        def pos(name, lo=0.0, hi=math.inf):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo < v <= hi):
                raise ParameterError(f"rig setting {name} = {v!r} is out of range ({lo:g}, "
                                     f"{hi:g}]")
        for n in ("rated_dp", "cycle_period", "threshold_period", "threshold_eps", "freq_min"):
            pos(n)
        for n in ("threshold_amplitude", "pgain_span", "step_amplitude"):
            pos(n, 0.0, 100.0)
        if not abs(self.threshold_offset) + self.threshold_amplitude <= 100.0:
            raise ParameterError("rig setting threshold_offset ± threshold_amplitude must stay "
                                 "within ±100 % of rated current")
        if self.psr is not None:
            pos("psr")
        if not self.freq_max > self.freq_min:
            raise ParameterError(f"rig setting freq_max = {self.freq_max!r} Hz must exceed "
                                 f"freq_min = {self.freq_min!r} Hz")
        if int(self.freq_points) < 30:
            raise ParameterError(f"rig setting freq_points = {self.freq_points!r}: the "
                                 "frequency response needs at least 30 frequencies")
        if int(self.freq_samples) < 32:
            raise ParameterError(f"rig setting freq_samples = {self.freq_samples!r}: at least "
                                 "32 samples per period")
        if (int(self.cycle_points) < 400 or int(self.pgain_points) < 400
                or int(self.load_points) < 11):
            raise ParameterError("rig settings cycle_points, pgain_points >= 400 and "
                                 "load_points >= 11")
        pos("pgain_window", 0.0, 40.0)
        for a in (*self.freq_amplitudes, *self.load_currents):
            if not (math.isfinite(a) and 0 < abs(a) <= 100.0):
                raise ParameterError(f"rig setting current {a!r} % must be within ±100 % of "
                                     "rated current and nonzero")


@dataclass(frozen=True)
class Quantity:
    """One measured quantity: a row ``test,quantity,value,unit`` of rig.csv."""

    test: str
    name: str
    value: float
    unit: str
    description: str = ""


@dataclass
class TestOutcome:
    """What one test measured: quantities, raw curves (equal-length columns) and notes."""

    test: str
    quantities: list[Quantity] = field(default_factory=list)
    curves: dict[str, np.ndarray] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    extra: dict = field(default_factory=dict)

    def add(self, name: str, value: float, unit: str, description: str = "") -> None:
        self.quantities.append(Quantity(self.test, name, float(value), unit, description))


@dataclass(frozen=True)
class Context:
    model: ValveModel
    valve: Valve
    ehsv: EHSV
    settings: RigSettings
    #: the torque-motor coil and its amplifier (None or off: the EHSV sees the command)
    coil: Coil | None = None

    @property
    def coil_on(self) -> bool:
        return self.coil is not None and self.coil.on

    def spool_response(self, current, dt: float):
        """The spool for a commanded current record (:func:`.engine.spool_response`), through
        the coil and its amplifier when they are on (the bench's own update)."""
        if self.coil_on:
            cmd = np.asarray(current, dtype=float)
            current = coil_response(self.coil, cmd, dt, coil_rest(self.coil, float(cmd[0])))
        return E.spool_response(self.ehsv, current, dt)

    @property
    def psr(self) -> float:
        s = self.settings.psr
        return float(self.valve.supply.psr_nom if s is None else s)

    @property
    def imax(self) -> float:
        return float(self.ehsv.imax)

    def settle_time(self) -> float:
        """Time for the EHSV's slowest pole to decay by e^-12 [s]."""
        e = self.ehsv
        if e.order == 2.0:
            poles = np.roots([1.0, 2.0 * e.zeta_2nd * e.w_2nd, e.w_2nd ** 2])
        else:
            poles = np.array(e.poles())
        slowest = float(np.min(np.abs(poles.real)))
        if self.coil_on:  # the current loop's pole, (R + Ka)/L
            c = self.coil
            slowest = min(slowest, (c.resistance + c.ka) / c.inductance)
        return 12.0 / slowest


# --------------------------------------------------------------------------------------------
# waveforms
# --------------------------------------------------------------------------------------------


def _triangle(amplitude: float, period: float, n_steps: int, offset: float = 0.0,
              quarter_start: bool = True):
    """Triangle current sampled at the middle of each of ``n_steps`` steps over 1.25 periods:
    offset → offset + A → offset − A → offset + A (the first quarter brings the valve onto its
    loop, the full cycle after it is measured). Returns (t_end_of_step, i, dt)."""
    t_total = 1.25 * period
    dt = t_total / n_steps
    tm = (np.arange(n_steps) + 0.5) * dt
    ph = tm / period  # in cycles, starting at the offset going up
    tri = np.where(ph < 0.25, 4 * ph,
                   np.where(ph < 0.75, 2 - 4 * ph, 4 * ph - 4))
    return tm + 0.5 * dt, offset + amplitude * tri, dt


def _cycle_steps(ctx: Context, period: float, points: int | None = None) -> tuple[int, int]:
    """(EHSV steps, decimation) of a 1.25-period triangle: an EHSV step of at most 1e-4 s (well
    below the chain's 1 ms delay) and ``points`` (default ``cycle_points``) valve evaluations per
    cycle."""
    per_cycle = int(points or ctx.settings.cycle_points)
    dec = max(1, int(math.ceil(period / per_cycle / 1e-4)))
    return int(round(1.25 * per_cycle)) * dec, dec


def _branches(t, i, y, period: float):
    """Down (+A → −A) and up (−A → +A) branches of the measured cycle (after the first quarter)."""
    a = (t > 0.25 * period) & (t <= 0.75 * period)
    b = t > 0.75 * period
    return (i[a], y[a]), (i[b], y[b])


# --------------------------------------------------------------------------------------------
# tests
# --------------------------------------------------------------------------------------------


def _slow_cycle(ctx: Context) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The slow ±100 % current triangle of the static tests driven through the EHSV: time [s],
    current [A] and spool position [m], decimated to the recorded points."""
    period = ctx.settings.cycle_period
    n, dec = _cycle_steps(ctx, period)
    t, i, dt = _triangle(ctx.imax, period, n)
    xs, _ = ctx.spool_response(i, dt)
    return t[dec - 1::dec], i[dec - 1::dec], xs[dec - 1::dec]


def no_load_flow(ctx: Context) -> TestOutcome:
    """Slow ±100 % current triangle, control ports connected (P12 = 0) at the rated drop."""
    out = TestOutcome("no_load")
    s, imax = ctx.settings, ctx.imax
    t, i, xs = _slow_cycle(ctx)
    q, flag = E.flow_at_p12(ctx.model, xs, 0.0, s.rated_dp, ctx.valve)
    out.curves = {"time_s": t, "current_a": i, "xs_m": xs, "flow_m3s": q,
                  "flag": flag.astype(float)}
    _flag_note(out, flag)
    (i_d, q_d), (i_u, q_u) = _branches(t, i, q, s.cycle_period)
    grid = np.linspace(-imax, imax, 801)
    qu, qd, qn = M.normal_curve(i_u, q_u, i_d, q_d, grid)
    q_pos = q[np.argmax(i)]
    q_neg = q[np.argmin(i)]
    rated = 0.5 * (abs(q_pos) + abs(q_neg))
    i0 = M.zero_crossing(grid, qn)
    k_pos, k_neg = M.flow_gain_line(grid, qn, i0 if math.isfinite(i0) else 0.0)
    k = 0.5 * (k_pos + k_neg)
    line = np.where(grid >= i0, k_pos, k_neg) * (grid - i0)
    # a straight valve deviates from its line by the rounding of the flows only (scale: the
    # rated flow), and the null of a centred one is the grid's and the interpolation's rounding
    # (scale: the current span and the flow's rounding over the gain): those print as 0
    lin = M.zero_within_rounding(np.nanmax(np.abs(qn - line)), rated) / rated * 100.0
    i0_res = M.zero_within_rounding(i0, imax + (rated / abs(k) if k else 0.0))
    levels = np.linspace(-0.95 * rated, 0.95 * rated, 381)
    hyst, _, _ = M.hysteresis_width(i_u, q_u, i_d, q_d, levels)
    out.add("rated_flow", rated, "m^3/s",
            f"mean magnitude of the flow at ±100 % rated current, valve drop {s.rated_dp:g} Pa, "
            "no load")
    out.add("rated_flow_pos", abs(q_pos), "m^3/s", "flow at +100 % rated current")
    out.add("rated_flow_neg", abs(q_neg), "m^3/s",
            "magnitude of the flow at −100 % rated current")
    out.add("flow_gain", k, "m^3/(s A)", "mean slope of the two gain lines through the null")
    out.add("flow_gain_pos", k_pos, "m^3/(s A)", "gain line, positive currents")
    out.add("flow_gain_neg", k_neg, "m^3/(s A)", "gain line, negative currents")
    out.add("linearity", lin, "%", "largest deviation of the normal flow curve from its gain "
                                   "line [% rated flow]")
    out.add("symmetry", k_pos / k_neg, "-", "ratio of the positive to the negative flow gain")
    out.add("hysteresis", hyst / imax * 100.0, "%",
            "largest current difference between the branches at equal flow [% rated current]")
    out.add("null_bias", i0_res / imax * 100.0, "%", "current of zero flow on the normal curve "
                                                  "[% rated current]")
    out.extra = {"grid": grid, "q_up": qu, "q_down": qd, "q_normal": qn, "i0": i0,
                 "k_pos": k_pos, "k_neg": k_neg, "rated": rated}
    return out


def threshold(ctx: Context) -> TestOutcome:
    """Small slow current reversals about an operating point, no load, at the rated drop."""
    out = TestOutcome("threshold")
    s, imax = ctx.settings, ctx.imax
    period = s.threshold_period
    amp = s.threshold_amplitude / 100.0 * imax
    off = s.threshold_offset / 100.0 * imax
    # 2.25 periods: the first quarter to the loop, then four reversals
    per_cycle = 20000
    dt = period / per_cycle
    n = int(2.25 * per_cycle)
    tm = (np.arange(n) + 0.5) * dt
    ph = tm / period % 1.0
    tri = np.where(ph < 0.25, 4 * ph, np.where(ph < 0.75, 2 - 4 * ph, 4 * ph - 4))
    i = off + amp * tri
    xs, _ = ctx.spool_response(i, dt)
    q, flag = E.flow_at_p12(ctx.model, xs, 0.0, s.rated_dp, ctx.valve)
    t = tm + 0.5 * dt
    out.curves = {"time_s": t, "current_a": i, "xs_m": xs, "flow_m3s": q,
                  "flag": flag.astype(float)}
    _flag_note(out, flag)
    # the gain of the output about the operating point (the slope of the flow over the cycle)
    gain = float(np.polyfit(i, q, 1)[0])
    qr = _rated_flow(ctx)
    eps = s.threshold_eps / 100.0 * qr
    if gain == 0.0 or not math.isfinite(gain):
        out.notes.append("no flow change over the reversals: threshold not measurable here")
        out.add("threshold", math.nan, "%", "")
        return out
    inc = M.threshold_from_reversals(i, q, eps, gain, skip=1)
    th = float(np.max(inc)) if inc.size else math.nan
    out.add("threshold", th / imax * 100.0, "%",
            f"current increment after a reversal before the flow moves by {s.threshold_eps:g} % "
            f"of rated flow, at {s.threshold_offset:g} ± {s.threshold_amplitude:g} % "
            "[% rated current]")
    if not math.isfinite(th):
        out.notes.append("the flow did not reverse within the reversal amplitude: raise "
                         "threshold_amplitude")
    out.extra = {"increments": inc}
    return out


def leakage(ctx: Context) -> TestOutcome:
    """Control ports blocked, slow ±100 % current triangle: supply-to-return flow vs current."""
    why = _not_applicable("leakage", ctx.model)
    if why:
        raise ParameterError(why)
    out = TestOutcome("leakage")
    imax, period = ctx.imax, ctx.settings.cycle_period
    t, i, xs = _slow_cycle(ctx)
    ql, p12, flag = E.blocked_leakage(ctx.model, xs, ctx.psr, ctx.valve)
    out.curves = {"time_s": t, "current_a": i, "xs_m": xs, "leakage_m3s": ql, "p12_pa": p12,
                  "flag": flag.astype(float)}
    _flag_note(out, flag)
    meas = t > 0.25 * period
    # the null leakage is the peak in the null region, ±(40·c_r + the largest lap) of the
    # valve's geometry as the data sheet derivation reads it: with a cross-port leak the
    # supply-to-return flow keeps rising as the ports saturate, a tare, not the null leakage
    from ..valves.hf import hf_args, null_region_span

    span = null_region_span(hf_args(ctx.valve.geometry, ctx.valve.fluid))
    in_null = meas & (np.abs(xs) <= span)
    k = int(np.argmax(np.where(in_null if in_null.any() else meas, ql, -np.inf)))
    tare = 0.5 * (ql[np.argmax(i)] + ql[np.argmin(i)])
    # null: where the blocked-port pressure crosses zero, on each measured branch
    (i_d, p_d), (i_u, p_u) = _branches(t, i, p12, period)
    (_, l_d), (_, l_u) = _branches(t, i, ql, period)
    at_null = []
    for ib, pb, lb in ((i_u, p_u, l_u), (i_d[::-1], p_d[::-1], l_d[::-1])):
        i0 = M.zero_crossing(ib, pb)
        at_null.append(float(np.interp(i0, ib, lb)) if math.isfinite(i0) else math.nan)
    # the leakage curve has a cusp at null (the closing edges' overlap resistance starts there),
    # so it is evaluated at the null spool position itself rather than interpolated
    (_, x_d), (_, x_u) = _branches(t, i, xs, period)
    x0, inull = [], []
    for ib, pb, xb in ((i_u, p_u, x_u), (i_d[::-1], p_d[::-1], x_d[::-1])):
        i0 = M.zero_crossing(ib, pb)
        if math.isfinite(i0):
            x0.append(float(np.interp(i0, ib, xb)))
            inull.append(i0)
    out.extra = {"i_null": float(np.mean(inull)) if inull else math.nan}
    if x0:
        lq, _, _ = E.blocked_leakage(ctx.model, np.array(x0), ctx.psr, ctx.valve)
        at_null = list(lq)
    # the data sheet's "null leakage" is the peak of the curve, which a valve shows at null; the
    # static curve is read between the sweep's samples either side of its largest one, since a
    # narrow null region (a small clearance) can fall between two samples of a ±100 % sweep
    lo, hi = sorted((float(xs[max(k - 1, 0)]), float(xs[min(k + 1, xs.size - 1)])))
    lo, hi = max(lo, -span), min(hi, span)
    peak = float(ql[k])
    if hi > lo:
        fine, _, _ = E.blocked_leakage(ctx.model, np.linspace(lo, hi, 201), ctx.psr, ctx.valve)
        peak = max(peak, float(np.max(fine)))
    out.add("null_leakage", peak, "m^3/s",
            f"peak of the internal leakage (supply to return) in the null region of the sweep "
            f"(|xS| <= {span:.3g} m), read on the static curve between the samples beside it, "
            f"ports blocked, supply {ctx.psr:g} Pa")
    out.add("leakage_peak_current", i[k] / imax * 100.0, "%",
            "current of the leakage peak [% rated current]")
    out.add("leakage_at_null", float(np.mean(at_null)), "m^3/s",
            "internal leakage at null (where the blocked-port P12 crosses zero)")
    out.add("tare_leakage", tare, "m^3/s", "internal leakage at ±100 % rated current (the "
                                           "spool's tare: this valve has no pilot-stage flow)")
    return out


def pressure_gain(ctx: Context) -> TestOutcome:
    """Control ports blocked, slow sweep through null: P12 vs current."""
    out = TestOutcome("pressure_gain")
    s, imax, psr = ctx.settings, ctx.imax, ctx.psr
    span = s.pgain_span
    while True:
        amp = span / 100.0 * imax
        period = s.cycle_period / 2.0
        n, dec = _cycle_steps(ctx, period, s.pgain_points)
        t, i, dt = _triangle(amp, period, n)
        xs, _ = ctx.spool_response(i, dt)
        t, i, xs = t[dec - 1::dec], i[dec - 1::dec], xs[dec - 1::dec]
        p12, flag = E.blocked_p12(ctx.model, xs, psr, ctx.valve)
        if (np.nanmax(p12) >= 0.8 * psr and np.nanmin(p12) <= -0.8 * psr) or span >= 100.0:
            break
        span = min(2.0 * span, 100.0)
    out.curves = {"time_s": t, "current_a": i, "xs_m": xs, "p12_pa": p12,
                  "flag": flag.astype(float)}
    _flag_note(out, flag)
    (i_d, p_d), (i_u, p_u) = _branches(t, i, p12, period)
    gains, spans = [], []
    for ib, pb in ((i_u, p_u), (i_d[::-1], p_d[::-1])):
        i0 = M.zero_crossing(ib, pb)
        # the window: where |P12| <= pgain_window % of supply on this branch, about its crossing
        inside = np.abs(pb) <= s.pgain_window / 100.0 * psr
        hw = (float(np.max(np.abs(ib[inside] - i0))) if np.any(inside) else amp)
        gains.append(M.null_slope(ib, pb, i0, hw))
        spans.append(M.span_between(ib, pb, -0.4 * psr, 0.4 * psr))
    g0 = float(np.mean(gains))
    sp = float(np.mean(spans))
    out.add("pressure_gain", g0, "Pa/A", f"dP12/dI at null, ports blocked, supply {psr:g} Pa "
                                         "(mean of the two sweep directions)")
    out.add("pressure_span_40", sp / imax * 100.0, "%",
            "current span over which P12 goes from −40 % to +40 % of supply [% rated current]")
    out.add("pressure_gain_40", 0.8 * psr / sp if sp > 0 else math.nan, "Pa/A",
            "80 % of supply over that span (mean gain of the ±40 % band)")
    out.add("pressure_null_shift", 0.5 * (M.zero_crossing(i_u, p_u)
                                          + M.zero_crossing(i_d[::-1], p_d[::-1])) / imax * 100,
            "%", "current of zero P12 (mean of the sweep directions) [% rated current]")
    if span != s.pgain_span:
        out.notes.append(f"sweep widened to ±{span:g} % of rated current to pass ±80 % of "
                         "supply")
    return out


def load_curves(ctx: Context) -> TestOutcome:
    """Flow vs load pressure P12 at several held currents, at the supply."""
    out = TestOutcome("load")
    s, imax, psr = ctx.settings, ctx.imax, ctx.psr
    p12 = np.linspace(-psr, psr, int(s.load_points))
    rows_i, rows_x, rows_p, rows_q, rows_f = [], [], [], [], []
    n_hold = int(math.ceil(ctx.settle_time() / 1e-5))
    for pct in s.load_currents:
        cur = pct / 100.0 * imax
        # the spool at rest under the held current, from rest at null
        xs_run, _ = ctx.spool_response(np.concatenate(([0.0], np.full(n_hold, cur))),
                                     1e-5)
        x = float(xs_run[-1])
        q, flag = E.flow_at_p12(ctx.model, np.full(p12.size, x), p12, psr, ctx.valve)
        rows_i.append(np.full(p12.size, cur))
        rows_x.append(np.full(p12.size, x))
        rows_p.append(p12)
        rows_q.append(q)
        rows_f.append(flag)
        # the load flow ratio at 2/3 of supply opposing the flow (maximum hydraulic power of an
        # orifice valve): sqrt(1/3) = 0.577 for the square-root law, 1/3 for the linear C5 law
        sgn = 1.0 if cur > 0 else -1.0
        q0 = float(np.interp(0.0, p12, q))
        q23 = float(np.interp(sgn * 2.0 / 3.0 * psr, p12, q))
        if pct == max(s.load_currents):
            out.add("load_flow_ratio", q23 / q0 if q0 else math.nan, "-",
                    f"flow at a load of 2/3 supply over the no-load flow, at {pct:g} % rated "
                    "current (orifice: 0.577)")
            out.add("flow_at_supply", abs(q0), "m^3/s",
                    f"no-load flow at {pct:g} % rated current and supply {psr:g} Pa")
    flag = np.concatenate(rows_f)
    out.curves = {"current_a": np.concatenate(rows_i), "xs_m": np.concatenate(rows_x),
                  "p12_pa": np.concatenate(rows_p), "flow_m3s": np.concatenate(rows_q),
                  "flag": flag.astype(float)}
    _flag_note(out, flag)
    return out


def frequency_response(ctx: Context) -> TestOutcome:
    """Sine currents at the stated amplitudes over log-spaced frequencies, no load at the supply:
    fundamentals of spool position and flow against the current's."""
    out = TestOutcome("frequency")
    s, imax, psr = ctx.settings, ctx.imax, ctx.psr
    freqs = np.geomspace(s.freq_min, s.freq_max, int(s.freq_points))
    nsamp = int(s.freq_samples)
    t_settle = ctx.settle_time()
    cols = {k: [] for k in ("amplitude_pct", "frequency_hz", "spool_ratio_db", "spool_phase_deg",
                            "flow_ratio_db", "flow_phase_deg", "spool_gain_m_per_a",
                            "flow_gain_m3s_per_a")}
    for pct in s.freq_amplitudes:
        amp = pct / 100.0 * imax
        hx, hq = [], []
        for f in freqs:
            period = 1.0 / f
            n_settle = max(2, int(math.ceil(t_settle * f)))
            n_meas = 2
            dt = period / nsamp
            n = (n_settle + n_meas) * nsamp
            tm = (np.arange(n) + 0.5) * dt
            i = amp * np.sin(2 * math.pi * f * tm)
            xs, _ = ctx.spool_response(i, dt)
            te = tm + 0.5 * dt
            sl = slice(n_settle * nsamp, n)
            q, flag = E.flow_at_p12(ctx.model, xs[sl], 0.0, psr, ctx.valve)
            _flag_note(out, flag)
            # the held current's fundamental: amplitude amp·sinc(π/N), in phase with the sine
            i1 = amp * math.sin(math.pi / nsamp) / (math.pi / nsamp) * (-1j)
            hx.append(M.fundamental(xs[sl], te[sl], f) / i1)
            hq.append(M.fundamental(q, te[sl], f) / i1)
        hx, hq = np.array(hx), np.array(hq)
        for key, h in (("spool", hx), ("flow", hq)):
            db = 20 * np.log10(np.abs(h) / np.abs(h[0]))
            ph = np.degrees(np.unwrap(np.angle(h)))
            ph -= 360.0 * np.round(ph[0] / 360.0)
            cols[f"{key}_ratio_db"].append(db)
            cols[f"{key}_phase_deg"].append(ph)
            f3 = M.first_crossing_logf(freqs, db, -3.0)
            f90 = M.first_crossing_logf(freqs, ph, -90.0)
            tag = f"{key}_{pct:g}"
            out.add(f"f_3db_{tag}", f3, "Hz", f"−3 dB frequency of {key} at ±{pct:g} % rated "
                                              "current")
            out.add(f"f_90deg_{tag}", f90, "Hz", f"−90° frequency of {key} at ±{pct:g} % rated "
                                                 "current")
        cols["amplitude_pct"].append(np.full(freqs.size, pct))
        cols["frequency_hz"].append(freqs)
        cols["spool_gain_m_per_a"].append(np.abs(hx))
        cols["flow_gain_m3s_per_a"].append(np.abs(hq))
    out.curves = {k: np.concatenate(v) for k, v in cols.items()}
    # headline values: the flow at the first (small) amplitude, as data sheets quote them
    a0 = f"flow_{s.freq_amplitudes[0]:g}"
    q = {x.name: x.value for x in out.quantities}
    out.quantities[:0] = [
        Quantity("frequency", "f_3db", q[f"f_3db_{a0}"], "Hz",
                 f"−3 dB frequency of flow at ±{s.freq_amplitudes[0]:g} % rated current, "
                 f"0 dB at {s.freq_min:g} Hz"),
        Quantity("frequency", "f_90deg", q[f"f_90deg_{a0}"], "Hz",
                 f"−90° frequency of flow at ±{s.freq_amplitudes[0]:g} % rated current")]
    return out


def step_response(ctx: Context) -> TestOutcome:
    """Current step 0 → ``step_amplitude``, no load at the supply: time to 90 % of final flow."""
    out = TestOutcome("step")
    s, imax, psr = ctx.settings, ctx.imax, ctx.psr
    t_end = 3.0 * ctx.settle_time()
    dt = 1e-6 if t_end < 0.1 else t_end / 1e5
    n = int(math.ceil(t_end / dt))
    # sample 0 (zero current) puts the EHSV at rest at null at t = 0; sample k >= 1 holds the
    # step current over ((k-1)·dt, k·dt], so xs[k] is the spool at t = k·dt
    i = np.concatenate(([0.0], np.full(n, s.step_amplitude / 100.0 * imax)))
    xs, _ = ctx.spool_response(i, dt)
    t = np.arange(n + 1) * dt
    q, flag = E.flow_at_p12(ctx.model, xs, 0.0, psr, ctx.valve)
    out.curves = {"time_s": t, "current_a": i, "xs_m": xs,
                  "flow_m3s": q, "flag": flag.astype(float)}
    _flag_note(out, flag)
    q_rel = q - q[0]
    t90 = M.rise_time(t, q_rel, 0.9)
    t90x = M.rise_time(t, xs - xs[0], 0.9)
    over = (np.max(q_rel) / q_rel[-1] - 1.0) * 100.0 if q_rel[-1] else math.nan
    out.add("t90", t90, "s", f"time to 90 % of the final flow after a 0 → {s.step_amplitude:g} "
                             "% current step")
    out.add("t90_spool", t90x, "s", "time to 90 % of the final spool position")
    out.add("overshoot", max(over, 0.0), "%", "flow overshoot over its final value")
    return out


def coil_electrics(ctx: Context) -> TestOutcome:
    """ISO 10770 electrical tests of the torque-motor coil: a voltage step on the coil alone
    (amplifier loop open) gives its resistance (the final current) and its inductance (the
    time constant L/R at 63.2 % of the final current); a small current step through the
    amplifier gives the current loop's bandwidth (a first-order loop: 1/(2π·τ))."""
    out = TestOutcome("coil")
    c = ctx.coil
    r, ll = c.resistance, c.inductance
    tau = ll / r
    v = min(c.v_max, r * ctx.imax)  # the rated current at most
    dt = tau / 2000.0
    n = int(15.0 * tau / dt)
    i = coil_response(c, np.full(n, v), dt, 0.0, open_loop=True)
    t = np.arange(1, n + 1) * dt
    r_read = v / i[-1]
    t63 = M.rise_time(np.concatenate(([0.0], t)), np.concatenate(([0.0], i)), 1.0 - math.exp(-1))
    out.add("coil_resistance", r_read, "Ohm", f"coil resistance: {v:.4g} V / final current "
                                              f"(coil at {c.temperature - 273.15:.4g} degC)")
    out.add("coil_inductance", r_read * t63, "H", "coil inductance: resistance × the time to "
                                                 "63.2 % of the final current")
    a = (r + c.ka) / ll
    dtl = 1.0 / a / 2000.0
    nl = int(15.0 / a / dtl)
    il = coil_response(c.replace(on=True), np.full(nl, 0.1 * ctx.imax), dtl, 0.0)
    tl = np.arange(nl + 1) * dtl
    t63l = M.rise_time(tl, np.concatenate(([0.0], il)), 1.0 - math.exp(-1))
    out.add("current_loop_bandwidth", 1.0 / (2.0 * math.pi * t63l), "Hz",
            "bandwidth of the amplifier's current loop, 1/(2π·τ) from a 10 % current step")
    out.add("current_loop_gain", il[-1] / (0.1 * ctx.imax), "-",
            "static gain of the current loop (1 at 20 degC by design)")
    out.curves = {"time_s": t, "voltage_v": np.full(n, v), "current_a": i}
    return out


# --------------------------------------------------------------------------------------------
# helpers and registry
# --------------------------------------------------------------------------------------------


def _rated_flow(ctx: Context) -> float:
    """Rated flow estimate for detection levels: the no-load flow at the static +100 % spool."""
    q, _ = E.flow_at_p12(ctx.model, np.array([ctx.ehsv.xs_max]), 0.0, ctx.settings.rated_dp,
                         ctx.valve)
    return abs(float(q[0]))


def _flag_note(out: TestOutcome, flag) -> None:
    flag = np.asarray(flag)
    words = {1: "with a port below the cavitation floor (the value assumes liquid oil)",
             2: "where the valve's static solution did not converge",
             3: "where P12 is at the model's saturation (flow undetermined, left blank)"}
    for code, text in words.items():
        n = int(np.count_nonzero(flag == code))
        note = f"{n} point(s) {text}"
        if n and not any(x.endswith(text) for x in out.notes):
            out.notes.append(note)


def _not_applicable(test: str, model: ValveModel) -> str | None:
    """The formulation's reason for refusing ``test`` (its ``REFUSALS``), with the registered
    models that do take it; None if it applies."""
    why = model.refusal(test)
    if why is None:
        return None
    from ..valves.registry import MODELS

    takers = [m.name for m in MODELS.values() if m.refusal(test) is None]
    return why + (f" ({', '.join(takers)})" if takers else "")


#: test name -> procedure, in the order of a full rig.
TESTS = {
    "no_load": no_load_flow,
    "threshold": threshold,
    "leakage": leakage,
    "pressure_gain": pressure_gain,
    "load": load_curves,
    "frequency": frequency_response,
    "step": step_response,
    "coil": coil_electrics,
}
TEST_ORDER = tuple(TESTS)


def applicability(test: str, model: ValveModel) -> str | None:
    """None if ``test`` has meaning for ``model``, else the reason it has not."""
    return _not_applicable(test, model)


def caveat(test: str, model: ValveModel) -> str | None:
    """What a test on this model measures that differs from a physical valve (for the report)."""
    if test in ("no_load", "threshold", "load", "frequency", "step"):
        return model.strategy.hooks.rig_caveat(model)
    return None


def context_reason(test: str, ctx: Context) -> str | None:
    """Why ``test`` cannot run on this stand's set-up (None: it can): the electrical tests
    need the coil's electrics on."""
    if test == "coil" and not ctx.coil_on:
        return ("the coil test measures the torque-motor coil's electrics, which are off "
                "(coil.on = false: the EHSV sees the commanded current); set [coil] on = true")
    return None


def run_test(name: str, ctx: Context) -> TestOutcome:
    reason = applicability(name, ctx.model) or context_reason(name, ctx)
    if reason:
        raise ParameterError(reason)
    return TESTS[name](ctx)
