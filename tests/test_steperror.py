"""The step check (bench/steperror.py): a run's XJ error estimated by step doubling.

References: the same run at dt/4 (the error of a first-order run at dt is 4/3 of its difference
to the run at dt/4), and the runs the random probe found silently too coarse before the check
(tests/data/steperror/, with the models that were wrong on them).
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from servovalve.batch import simulate_batch
from servovalve.bench import steperror as SE
from servovalve.bench.run import simulate
from servovalve.bench.scenario import default_scenario, load_scenario
from servovalve.params import InputWarning, ParameterError
from servovalve.valves.registry import model_names

DATA = Path(__file__).parent / "data" / "steperror"
#: (file, models that differed grossly at dt/4 on it, unwarned, before the check)
COARSE = (("coarse_0.toml", ("HF", "SQ")), ("coarse_1.toml", ("C5q",)),
          ("coarse_2.toml", ()), ("coarse_3.toml", ("C5q", "SQ")))
#: runs of the probe's coarse cases a model now refuses by name (not silent either): SQ reads
#: the HF laps, and coarse_2's under-lap leaves it no positive null flow-gain ratio
REFUSED = (("coarse_2.toml", "SQ", r"hf\.lap_\*"),)


def _step_note(text: str | None) -> bool:
    return bool(text) and ("step too coarse" in text or "step error not estimated" in text)


def test_companion_records_at_the_instants_of_the_run():
    sc = default_scenario()  # dt 1e-5, a row every 5 steps: the companion keeps every other
    c = SE.companion(sc)
    assert c.numerics.dt == 2 * sc.numerics.dt
    assert c.rec_every * c.numerics.dt == pytest.approx(2 * sc.rec_every * sc.numerics.dt)
    even = sc.updated(numerics={"record_dt": 4e-5})  # 4 steps: the same rows
    assert SE.companion(even).rec_every * 2 == even.rec_every
    # 2·dt outside numerics.dt's declared range (at most 1e-2 s): the companion at dt/2, at the
    # run's own instants
    big = sc.updated(numerics={"dt": 8e-3, "record_dt": 8e-3})
    half = SE.companion(big)
    assert half.numerics.dt == 4e-3 and half.rec_every == 2


def test_step_error_is_the_largest_difference_at_the_companions_samples():
    t = np.linspace(0.0, 1.0, 11)
    t2 = t[::2]
    xj = 0.01 * t
    xj2 = xj[::2] + np.array([0.0, 1e-4, -3e-4, 2e-4, 0.0, 0.0])
    err, when = SE.step_error(t, xj, t2, xj2)
    assert err == pytest.approx(3e-4)
    assert when == pytest.approx(0.4)
    # a companion at dt/2 differs from the run by half its error (first order)
    assert SE.step_error(t, xj, t2, xj2, 0.5)[0] == pytest.approx(6e-4)
    sc = default_scenario()
    tol = SE.tolerance(sc, 0.1)
    assert tol == pytest.approx(SE.TRAVEL_STEPS * 0.1 * 1e-5 + SE.STROKE_FRACTION * 0.05)
    assert SE.step_error_note("C5q", sc, 0.9 * tol, 0.4, 0.1) is None
    note = SE.step_error_note("C5q", sc, 3.0 * tol, 0.4, 0.1)
    assert "step too coarse" in note and "t = 0.4 s" in note and "C5q" in note


@pytest.mark.parametrize("dt", [None, 1e-3])
def test_the_papers_run_is_not_announced(dt):
    # a monitor lives at 1 kHz: the paper's bench at its own dt and at 1 ms is resolved
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        res = simulate("C5q", dt=dt)
    assert math.isfinite(res.status["step_error"])
    assert not _step_note(res.status.get("warning"))
    assert not [w for w in got if _step_note(str(w.message))]


@pytest.mark.slow
def test_the_papers_runs_of_every_model_are_not_announced():
    sc = default_scenario()
    runs = [(m, s) for m in model_names()
            for s in (sc, sc.updated(numerics={"dt": 1e-3, "record_dt": 1e-3}))]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        b = simulate_batch(runs, threads=1)
    assert np.all(b.status == 0)
    assert np.all(np.isfinite(b.step_errors))
    assert not [w for w in b.warnings if _step_note(w)]


@pytest.mark.slow
@pytest.mark.parametrize("name,models", COARSE)
def test_the_runs_the_probe_found_too_coarse_are_announced(name, models):
    sc = load_scenario(DATA / name)
    for m in models:
        with warnings.catch_warnings(record=True) as got:
            warnings.simplefilter("always")
            res = simulate(m, sc)
        assert "step too coarse" in res.status["warning"], m
        assert [w for w in got if issubclass(w.category, InputWarning)
                and "step too coarse" in str(w.message)], m
        assert res.status["step_error"] > SE.tolerance(sc, float(np.max(np.abs(res.DXJ))))
    for f, m, why in REFUSED:
        if f == name:
            with pytest.raises(ParameterError, match=why):
                simulate(m, sc)
    if not models:
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        b = simulate_batch([(m, sc) for m in models], threads=1)
    assert all("step too coarse" in w for w in b.warnings)


@pytest.mark.slow
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(k=st.integers(20, 200), gain=st.floats(4.0, 25.0), mass=st.floats(5.0, 2000.0))
def test_the_estimate_tracks_the_error_at_first_order(k, gain, mass):
    # the paper's C5q bench at a high loop gain (its error then nears the check's tolerance),
    # without dry friction (a stick-slip motion's error is not smooth in dt). dt = 5 ms / k: the
    # profiles' breakpoints (multiples of 10 ms) fall on the steps of dt, 2·dt and dt/16, so the
    # error is the scheme's C·dt, not a breakpoint's rounding to a step
    dt = 5e-3 / k
    sc = default_scenario().updated(controller={"ga": 1.425 * gain},
                                    jack={"mass": mass, "fsj": 0.0, "fdj": 0.0},
                                    numerics={"dt": dt, "record_dt": 4 * dt, "t_end": 0.5})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = simulate("C5q", sc)
        x4, x16 = (simulate("C5q", sc, dt=dt / f, step_check=False).XJ for f in (4, 16))
    n = min(res.XJ.size, x4.size, x16.size)
    d4 = float(np.max(np.abs(res.XJ[:n] - x4[:n])))
    d16 = float(np.max(np.abs(x4[:n] - x16[:n])))
    assume(d4 > SE.STROKE_FRACTION * sc.jack.xj_max)  # an error a bench can see
    # where the scheme's order holds from dt on: the dt/4-to-dt/16 difference a quarter of the
    # dt-to-dt/4 one (first order), within a factor 1.25
    assume(0.25 / 1.25 <= d16 / d4 <= 0.25 * 1.25)
    # first order: X(dt) - X(2·dt) = C·dt + O(dt²) and X(dt) - X(dt/4) = 3/4·C·dt + O(dt²),
    # so the estimate is 4/3 of the dt/4 difference; the O(dt²) terms, up to a quarter of the
    # first-order one at dt/4 by the assumption above, are twice that at 2·dt: within a factor
    # two
    ratio = res.status["step_error"] / (4.0 / 3.0 * d4)
    assert 0.5 <= ratio <= 2.0, (ratio, d4, d16)


@pytest.mark.slow
def test_a_comparison_report_says_it():
    from servovalve.compare import compare

    sc = load_scenario(DATA / "coarse_1.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        text = compare(models=["C5q"], reference="C5q", scenario=sc).to_markdown()
    assert "**Warning** (C5q): model C5q: step too coarse" in text


def test_the_companion_of_a_run_with_lines_keeps_the_step_the_lines_accept():
    """Lines refuse a step beyond their resolution (formulations.line.max_dt): a run at a dt
    within it but with 2·dt beyond it takes its companion at dt/2, which the lines accept."""
    from servovalve.bench import default_scenario
    from servovalve.formulations.line import max_dt

    sc = default_scenario().updated(line={"l1": 2.0, "l2": 2.0})
    top = max_dt(sc.line, sc.fluid)
    sc = sc.updated(numerics={"dt": 0.75 * top, "t_end": 0.01, "record_dt": 0.75 * top})
    c = SE.companion(sc)
    assert c.numerics.dt == 0.5 * sc.numerics.dt <= top
    c2 = SE.companion(sc.updated(numerics={"dt": 0.25 * top, "record_dt": 0.25 * top}))
    assert c2.numerics.dt == 0.5 * top


@pytest.mark.parametrize("model", model_names())
def test_a_batch_companion_is_prepared_as_its_own_scenario(model):
    # the batch packs a companion from its run (only the step's values change): the same
    # packed vector, initial state, first row and checks as a run prepared from the companion
    import dataclasses

    from servovalve.batch import companion_run, prepare_run

    base = default_scenario().updated(numerics={"t_end": 0.2})
    variants = [base, base.updated(ehsv={"hysteresis": 3.0, "threshold": 1.0}),
                base.updated(ehsv={"order": 2.0}), base.updated(coil={"on": True}),
                base.updated(numerics={"cavitation": False, "dt": 2e-5, "record_dt": 6e-5}),
                base.updated(oil={"fluid": "MIL-PRF-5606H", "temperature": 300.0})]
    for sc in variants:
        for every in (None, 8):
            p = prepare_run(model, sc, rec_every=every)
            s2 = SE.companion(sc, p.rec_every)
            got, want = companion_run(p, s2), prepare_run(model, s2)
            for f in dataclasses.fields(want):
                a, b = getattr(got, f.name), getattr(want, f.name)
                if isinstance(b, np.ndarray):
                    assert a.tobytes() == b.tobytes(), (model, f.name)
                elif isinstance(b, tuple) and b and isinstance(b[0], np.ndarray):
                    assert all(x.tobytes() == y.tobytes() for x, y in zip(a, b, strict=True))
                else:
                    assert a == b, (model, f.name)


def test_the_companion_is_the_scenario_updated_at_its_step():
    # Scenario.with_numerics skips validating the tables a numerics change leaves alone: the
    # companion equals the scenario updated with the companion's numerics, provenance included
    from servovalve.formulations.line import max_dt

    base = default_scenario().updated(numerics={"t_end": 0.2})
    lined = base.updated(line={"l1": 2.0, "l2": 2.0})
    top = max_dt(lined.line, lined.fluid)
    cases = [(base, None), (base, 8), (base.updated(numerics={"record_dt": 3e-5}), None),
             (base.updated(oil={"fluid": "MIL-PRF-5606H", "temperature": 300.0}), None),
             (base.updated(numerics={"dt": 1e-3, "record_dt": 1e-3, "t_end": 1e-3}), None),
             (lined.updated(numerics={"dt": 0.75 * top, "record_dt": 0.75 * top}), None),
             (lined.updated(numerics={"dt": 0.25 * top, "record_dt": 0.25 * top}), None)]
    for sc, every in cases:
        c = SE.companion(sc, every)
        k = every or sc.rec_every
        dt = sc.numerics.dt
        double = {"dt": 2.0 * dt, "record_dt": k * dt if k % 2 == 0 else 2.0 * k * dt}
        if double["record_dt"] > sc.numerics.t_end:
            double["record_dt"] = 2.0 * dt
        half = {"dt": 0.5 * dt, "record_dt": k * dt}
        want = None
        for over in ([double, half] if not sc.line.on or 2 * dt <= top else [half]):
            try:
                want = sc.updated(numerics=over)
                break
            except ParameterError:
                continue
        assert c == want, (sc.numerics, every)
