"""The paper's qualitative findings (theory §8, findings.md) as assertions on measured quantities.

Numbers measured with the default scenario are quoted in docs/findings.md.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import window
from scipy.signal import find_peaks

from servovalve.bench import default_scenario

SIMPLIFIED = ["linear", "A", "C1", "C2", "C3", "C5", "C5q"]


def ringing(res, t0=0.2, t1=0.235, prominence=50e3):
    """Peaks of P12 after the load step (prominence > 50 kPa, ~1 % of the 4 MPa load)."""
    w = window(res, t0 + 1e-4, t1)
    p = res.P12[w]
    pk, _ = find_peaks(p, prominence=prominence)
    return res.t[w][pk]


def backdrive(res):
    """Backward displacement during the depressurisation: XJ(0.35) − min XJ on [0.35, 0.5] [m]."""
    i = np.searchsorted(res.t, 0.35)
    return res.XJ[i] - res.XJ[window(res, 0.35, 0.5)].min()


def natural_frequency_hz(xj: float) -> float:
    """theory §7.8: ωh = sqrt(β AJ² (1/V1 + 1/V2) / MJ)."""
    sc = default_scenario()
    j, b = sc.jack, sc.fluid.beta
    v1, v2 = j.v0 + j.a1 * xj, j.v0 - j.a2 * xj
    return math.sqrt(b * j.area**2 * (1 / v1 + 1 / v2) / j.mass) / (2 * math.pi)


@pytest.mark.parametrize("model, rings", [("C5q", True), ("HF", True), ("C5", False),
                                          ("C2", False)])
def test_only_compressible_models_ring_after_load_step(paper_run, model, rings):
    n = ringing(paper_run(model)).size
    if rings:
        assert n >= 3, f"{model}: {n} P12 peaks after the load step"
    else:
        assert n <= 1, f"{model}: {n} P12 peaks after the load step"


@pytest.mark.parametrize("model", ["C5q", "HF"])
def test_ringing_frequency_is_the_hydraulic_natural_frequency(paper_run, model):
    res = paper_run(model)
    # The first cycles, while the jack still moves: the dry friction then sticks it and a slow,
    # small stick-slip hunting (~200 Hz) follows, which is not the hydraulic resonance.
    peaks = ringing(res)[:3]
    f_meas = 1.0 / np.mean(np.diff(peaks))
    xj = res.XJ[np.searchsorted(res.t, 0.2)]
    f_h = natural_frequency_hz(xj)
    assert abs(f_meas / f_h - 1.0) < 0.15, f"{model}: {f_meas:.0f} Hz vs ωh/2π = {f_h:.0f} Hz"


def test_model_a_is_nearly_insensitive_to_the_supply_drop(paper_run):
    a, hf = backdrive(paper_run("A")), backdrive(paper_run("HF"))
    assert a < 0.05 * hf and a < 1e-4


def test_c2_is_faster_than_hf_under_the_opposing_load(paper_run):
    w = lambda r: window(r, 0.27, 0.30)  # noqa: E731 - spool wide open, 4000 N opposing
    c2, hf = paper_run("C2"), paper_run("HF")
    assert c2.DXJ[w(c2)].mean() > 1.05 * hf.DXJ[w(hf)].mean()


def test_c2_keeps_its_unloaded_speed_under_load(paper_run):
    r = paper_run("C2")
    unloaded = r.DXJ[window(r, 0.03, 0.05)].mean()
    loaded = r.DXJ[window(r, 0.27, 0.30)].mean()
    assert loaded == pytest.approx(unloaded, rel=0.02)


def test_backward_displacement_is_underestimated_by_the_linearised_models(paper_run):
    hf = backdrive(paper_run("HF"))
    c5, c5q = backdrive(paper_run("C5")), backdrive(paper_run("C5q"))
    assert 1e-3 < hf < 5e-3
    assert 0.2e-3 < c5 < hf and 0.2e-3 < c5q < hf
    assert backdrive(paper_run("A")) < c5


@pytest.mark.parametrize("model", ["C1", "C2", "C3"])
def test_psr_capped_models_are_overpowered_into_the_end_stop(paper_run, model):
    """theory §8: C1-C3 cap P12 at PSR_low and run back to -XJmax (not the paper's finding)."""
    r = paper_run(model)
    assert r.XJ[window(r, 0.35, 0.46)].min() == pytest.approx(-0.05, abs=1e-9)


def test_c5q_is_closest_to_hf_in_p12_and_speed(paper_run):
    hf = paper_run("HF")

    def rms(model, sig):
        return float(np.sqrt(np.mean((paper_run(model)[sig] - hf[sig]) ** 2)))

    for sig in ("P12", "DXJ"):
        errs = {m: rms(m, sig) for m in SIMPLIFIED}
        best = min(errs, key=errs.get)
        assert best == "C5q", f"{sig}: RMS errors {errs}"
