"""Data-sheet metrics from the rig's raw curves (pure numpy, no model knowledge).

Each function takes measured arrays, as a test stand's software would, and returns numbers in SI
or in % of rated values; docs/rig.md states the definitions and the standards they follow.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["normal_curve", "flow_gain_line", "hysteresis_width", "zero_crossing",
           "fundamental", "first_crossing_logf", "null_slope", "span_between",
           "threshold_from_reversals", "rise_time", "ROUNDING_ULPS", "zero_within_rounding"]

#: A metric whose magnitude is within this many units in the last place of the scale of the
#: quantities it is computed from is zero: interpolations, mid-points and differences of values
#: of that scale carry a rounding of a few ulps each, so no smaller value is resolved.
ROUNDING_ULPS = 64


def zero_within_rounding(value: float, scale: float) -> float:
    """``value``, or exactly 0.0 when it is zero within the rounding of its own computation:
    ``|value| <= ROUNDING_ULPS·eps·scale``, ``scale`` being the magnitude of the quantities it
    was computed from (in its unit). NaN stays NaN."""
    if math.isfinite(value) and abs(value) <= ROUNDING_ULPS * np.finfo(float).eps * abs(scale):
        return 0.0
    return value


def _monotone_interp(x_new, x, y):
    """Interpolate y(x) on a branch that may be non-strictly monotone in x."""
    order = np.argsort(x, kind="stable")
    xs, ys = x[order], y[order]
    keep = np.concatenate(([True], np.diff(xs) > 0))
    return np.interp(x_new, xs[keep], ys[keep], left=np.nan, right=np.nan)


def normal_curve(i_up, q_up, i_down, q_down, grid):
    """The normal flow curve: the mid-points of the up and down branches at equal current.

    Returns ``(q_up(grid), q_down(grid), q_normal(grid))``; NaN outside a branch's range.
    """
    qu = _monotone_interp(grid, i_up, q_up)
    qd = _monotone_interp(grid, i_down, q_down)
    return qu, qd, 0.5 * (qu + qd)


def zero_crossing(x, y) -> float:
    """x where y(x) first changes sign (linear interpolation); NaN if it never does."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(y)
    x, y = x[ok], y[ok]
    s = np.sign(y)
    idx = np.nonzero(s[:-1] * s[1:] <= 0)[0]
    for k in idx:
        if y[k] == y[k + 1]:
            if y[k] == 0.0:
                return float(x[k])
            continue
        return float(x[k] - y[k] * (x[k + 1] - x[k]) / (y[k + 1] - y[k]))
    return math.nan


def flow_gain_line(i, q, i0: float):
    """Least-squares straight lines through the zero-flow point (i0, 0), one per polarity.

    Returns
    -------
    k_pos, k_neg : float
        Slopes [m^3/(s A)] fitted on i > i0 and on i < i0.
    """
    ok = np.isfinite(q)
    i, q = i[ok], q[ok]
    d = i - i0
    out = []
    for sel in (d > 0, d < 0):
        dd, qq = d[sel], q[sel]
        out.append(float(np.sum(dd * qq) / np.sum(dd * dd)) if dd.size else math.nan)
    return out[0], out[1]


def hysteresis_width(i_up, q_up, i_down, q_down, q_levels):
    """Largest current difference between the down and up branches at equal flow [A].

    The branches are inverted (current as a function of flow) at the flow levels ``q_levels``;
    returns ``(width, i_up(q), i_down(q))``.
    """
    iu = _monotone_interp(q_levels, q_up, i_up)
    idn = _monotone_interp(q_levels, q_down, i_down)
    d = np.abs(iu - idn)
    return (float(np.nanmax(d)) if np.any(np.isfinite(d)) else math.nan), iu, idn


def fundamental(y, t, f: float) -> complex:
    """Complex amplitude Y of the fundamental at frequency ``f`` [Hz] of samples ``y`` at times
    ``t`` spanning a whole number of periods (equally spaced): y ≈ Re(Y·exp(jωt)) + harmonics."""
    w = 2.0 * math.pi * f
    return complex(2.0 / y.size * np.sum(y * np.exp(-1j * w * t)))


def first_crossing_logf(f, y, level: float) -> float:
    """First frequency [Hz] where ``y`` falls to ``level`` (interpolated linearly in log f)."""
    f, y = np.asarray(f, float), np.asarray(y, float)
    below = np.nonzero(y <= level)[0]
    if below.size == 0 or below[0] == 0:
        return math.nan
    k = below[0]
    y0, y1 = y[k - 1], y[k]
    lf = math.log(f[k - 1]) + (level - y0) * (math.log(f[k]) - math.log(f[k - 1])) / (y1 - y0)
    return math.exp(lf)


def null_slope(x, y, x0: float, half_width: float) -> float:
    """Slope dy/dx at ``x0`` from a least-squares fit of 1, d, d·|d|, d³ (d = x − x0) on
    |d| <= ``half_width``.

    The d·|d| term takes the kink of curvature of a curve that is C¹ but not C² at x0 (the HF
    valve's zero-flow curve at null, docs/theory.md §5.4), which a straight-line fit would fold
    into the slope. NaN with fewer than 8 points in the window.
    """
    d = np.asarray(x, float) - x0
    y = np.asarray(y, float)
    sel = (np.abs(d) <= half_width) & np.isfinite(y)
    if np.count_nonzero(sel) < 8:
        return math.nan
    d, y = d[sel], y[sel]
    s = half_width
    a = np.column_stack([np.ones_like(d), d / s, d * np.abs(d) / s**2, (d / s) ** 3])
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    return float(coef[1] / s)


def span_between(x, y, lo: float, hi: float) -> float:
    """Length of x over which a rising y(x) goes from ``lo`` to ``hi`` (NaN if not reached)."""
    x_lo = zero_crossing(x, np.asarray(y) - lo)
    x_hi = zero_crossing(x, np.asarray(y) - hi)
    return abs(x_hi - x_lo)


def threshold_from_reversals(i, y, eps: float, gain: float, skip: int = 1):
    """Current increment after each reversal of ``i`` before the output ``y`` has moved by
    ``eps`` in the new direction, minus the ideal increment eps/|gain| (the part the detection
    level itself needs). Returns the increments [A] of every reversal after the first ``skip``.
    """
    i, y = np.asarray(i, float), np.asarray(y, float)
    s = np.sign(np.diff(i))
    # a flat step (two equal samples about an apex) keeps the previous direction
    nz = np.nonzero(s)[0]
    if nz.size == 0:
        return np.array([])
    fill = np.maximum.accumulate(np.where(s != 0, np.arange(s.size), nz[0]))
    s = s[fill]
    rev = np.nonzero(s[1:] * s[:-1] < 0)[0] + 1  # index of each current extremum
    out = []
    for n, k in enumerate(rev):
        if n < skip:
            continue
        end = rev[n + 1] if n + 1 < rev.size else i.size - 1
        direction = s[k]  # new direction of the current
        seg_y = y[k:end + 1]
        # extremum of the output reached since the reversal (it may still coast a little)
        if direction > 0:
            ext = np.minimum.accumulate(seg_y)
            moved = np.nonzero(seg_y - ext > eps)[0]
        else:
            ext = np.maximum.accumulate(seg_y)
            moved = np.nonzero(ext - seg_y > eps)[0]
        if moved.size == 0:
            out.append(math.inf)
            continue
        j = k + moved[0]
        out.append(max(abs(i[j] - i[k]) - eps / abs(gain), 0.0))
    return np.array(out)


def rise_time(t, y, fraction: float = 0.9) -> float:
    """First time [s] at which ``y`` reaches ``fraction`` of its final value (last sample),
    interpolated linearly between samples."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    target = fraction * y[-1]
    sgn = 1.0 if y[-1] >= 0 else -1.0
    idx = np.nonzero(sgn * (y - target) >= 0)[0]
    if idx.size == 0:
        return math.nan
    k = idx[0]
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (target - y[k - 1]) * (t[k] - t[k - 1]) / (y[k] - y[k - 1]))
