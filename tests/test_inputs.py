"""Inputs checked as combinations: EHSV stability, run size, tiny values, numpy scalars, profiles
written every wrong way, and scenario files that change only what they name."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from servovalve.bench import Scenario, default_scenario, load_scenario, simulate
from servovalve.bench.profiles import Profile
from servovalve.params import (
    EHSV,
    MAX_RECORD_BYTES,
    MAX_STEPS,
    RECORD_SIGNALS,
    Controller,
    InputWarning,
    Jack,
    Numerics,
    ParameterError,
)

# ---- EHSV: Routh–Hurwitz against the eigenvalues of the chain -------------------------------


def chain_eigenvalues(w: float, z: float, wsp: float) -> np.ndarray:
    """Eigenvalues of θ'' = w²(u − y − θ) − 2zwθ', y' = wsp·θ (y = xS/xSmax), built here from
    the equations, independently of the library's own matrices."""
    a = np.array([[0.0, 1.0, 0.0],
                  [-w * w, -2 * z * w, -w * w],
                  [wsp, 0.0, 0.0]])
    return np.linalg.eigvals(a)


@settings(max_examples=300, deadline=None)
@given(w=st.floats(1.0, 1e5), z=st.floats(0.01, 10.0), ratio=st.floats(0.01, 10.0))
def test_ehsv_is_refused_exactly_when_the_chain_is_unstable(w, z, ratio):
    wsp = ratio * 2 * z * w  # ratio < 1: stable by Routh–Hurwitz
    if not (0 < wsp <= 1e6) or abs(ratio - 1) < 1e-6:
        return  # outside the table, or too close to the boundary to decide numerically
    growth = chain_eigenvalues(w, z, wsp).real.max()
    if ratio < 1:
        e = EHSV(w_tm=w, zeta_tm=z, w_sp=wsp)
        assert growth < 0
        assert max(p.real for p in e.poles()) == pytest.approx(growth, rel=1e-6, abs=1e-9 * w)
    else:
        assert growth > 0
        with pytest.raises(ParameterError) as exc:
            EHSV(w_tm=w, zeta_tm=z, w_sp=wsp)
        msg = str(exc.value)
        assert "unstable" in msg and "w_sp < 2·zeta_tm·w_tm" in msg
        assert f"{2 * z * w:g}" in msg and f"{wsp:g}" in msg


def test_marginal_ehsv_is_refused_and_the_default_is_stable():
    e = EHSV()
    assert e.w_sp < 2 * e.zeta_tm * e.w_tm
    with pytest.raises(ParameterError, match="Routh–Hurwitz"):
        EHSV(w_tm=1000.0, zeta_tm=0.5, w_sp=1000.0)  # a pole pair on the imaginary axis


# ---- numerics: combinations and run size -----------------------------------------------------


@pytest.mark.parametrize(("kw", "fragments"), [
    ({"t_end": 1e-6}, ["numerics.t_end = 1e-06 s", "shorter than one solver step", "1e-05 s"]),
    ({"dt": 1e-5, "t_end": 4e-6}, ["numerics.t_end", "t_end >= dt"]),
    ({"record_dt": 0.5, "t_end": 0.1}, ["numerics.record_dt = 0.5 s", "exceeds numerics.t_end"]),
    ({"dt": 5e-324}, ["inf steps", "above the limit", "raise numerics.dt"]),
    ({"dt": 1e-300}, ["1e+300 steps", "above the limit"]),
    ({"dt": 1e-9, "t_end": 1e3}, ["1e+12 steps", "raise numerics.dt to at least 1e-07 s"]),
    ({"t_end": 1e4}, ["the record would hold", "22.4 GB", "raise numerics.record_dt"]),
])
def test_runs_that_cannot_or_should_not_run_are_refused_by_name(kw, fragments):
    with pytest.raises(ParameterError) as exc:
        Numerics(**kw)
    for f in fragments:
        assert f in str(exc.value), str(exc.value)


def test_run_size_is_steps_rows_and_bytes_of_the_record():
    n = Numerics(dt=1e-5, t_end=2.0, record_dt=1e-4)
    size = n.run_size()
    assert size.n_steps == pytest.approx(2e5)
    assert size.n_rows == 2e5 / 10 + 1  # every 10th step, plus the initial sample
    assert size.record_bytes == size.n_rows * RECORD_SIGNALS * 8
    # the refusal limit is where it says it is
    assert Numerics(dt=1e-6, t_end=MAX_STEPS * 1e-6, record_dt=1.0).run_size().n_steps \
        == MAX_STEPS
    with pytest.raises(ParameterError, match="above the limit"):
        Numerics(dt=0.9e-6, t_end=MAX_STEPS * 1e-6, record_dt=1.0)
    # 1e9 steps: a row (14 signals) every 30 steps is 3.7 GB, every 20 steps 5.6 GB (limit 4 GB)
    assert Numerics(dt=1e-5, t_end=1e4, record_dt=3e-4).run_size().record_bytes \
        == pytest.approx(1e9 / 30 * RECORD_SIGNALS * 8, rel=1e-6)
    with pytest.raises(ParameterError, match="the record would hold") as exc:
        Numerics(dt=1e-5, t_end=1e4, record_dt=2e-4)
    # the advice is actionable: the record_dt it names fits
    need = float(str(exc.value).split("to at least ")[1].split(" s")[0])
    assert Numerics(dt=1e-5, t_end=1e4, record_dt=need).run_size().record_bytes \
        <= MAX_RECORD_BYTES


def test_long_runs_and_record_below_dt_are_advised_with_an_estimate():
    adv = Numerics(dt=1e-7, t_end=20.0, record_dt=1e-3).advisories()
    assert len(adv) == 1 and "long run" in adv[0] and "2e+08 steps" in adv[0]
    assert "about 4 s" in adv[0]  # 2e8 steps at 5e7 steps/s
    adv = Numerics(record_dt=1e-6).advisories()
    assert len(adv) == 1 and "every step is recorded" in adv[0]
    assert Numerics().advisories() == []
    sc = default_scenario().updated(numerics={"record_dt": 1e-6})
    with pytest.warns(InputWarning, match="every step is recorded"):
        assert len(sc.check()) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert default_scenario().check() == []


@pytest.mark.parametrize(("cls", "name"), [
    pytest.param(c, f.name, id=f"{c.section}.{f.name}")
    for c in (EHSV, Jack, Controller, Numerics) for f in dataclasses.fields(c)
    if f.metadata["bounds"] is not None])
@pytest.mark.parametrize("tiny", [5e-324, 1e-300, 1e-170])
def test_tiny_positive_values_are_refused_by_name_or_run_finite(cls, name, tiny):
    """Each parameter at a tiny positive value: a ParameterError naming the table, or a short
    run that stays finite (a correct, if odd, set-up) — never an obscure error or NaN."""
    base = default_scenario().updated(numerics={"t_end": 0.02})
    if cls is Numerics:
        base = default_scenario()
    try:
        sc = base.updated({cls.section: {name: tiny}})
    except ParameterError as exc:
        assert cls.section in str(exc)
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InputWarning)
        res = simulate("C5q", sc)
    assert np.all(np.isfinite(res.XJ)) and np.all(np.isfinite(res.P12))
    assert np.max(np.abs(res.P12)) <= 2 * sc.psr.max()


@pytest.mark.parametrize("cls", [EHSV, Jack, Controller, Numerics], ids=lambda c: c.section)
def test_numpy_scalars_are_numbers_everywhere(cls):
    for f in dataclasses.fields(cls):
        d = f.default
        if f.metadata["bounds"] is None:
            c = cls(**{f.name: np.bool_(d)})
            assert getattr(c, f.name) is bool(d)
            continue
        for conv in (np.float64, np.float32):
            c = cls(**{f.name: conv(d)})
            v = getattr(c, f.name)
            assert type(v) is float and v == float(conv(d))
        if float(d).is_integer():
            assert getattr(cls(**{f.name: np.int64(d)}), f.name) == d


# ---- profiles: every wrong form named as written ----------------------------------------------


@pytest.mark.parametrize(("tab", "fragments"), [
    ({"initial": "x"}, ['profiles.com: initial = "x"', "must be a number in m"]),
    ({"initial": 0.0, "steps": [0.5, 0.01]},
     ["profiles.com: steps[0] = 0.5 must be a [time, value] pair",
      "steps = [[0.5, 0.01]]"]),
    ({"initial": 0.0, "steps": [[0.5, 0.01], [0.2, 0.02]]},
     ["profiles.com: steps[1] = [0.2, 0.02]", "not after the previous step's 0.5 s"]),
    ({"initial": 0.0, "steps": [[0.5, 0.01], [0.5, 0.02]]}, ["steps[1] = [0.5, 0.02]"]),
    ({"initial": 0.0, "steps": [[-0.1, 0.01]]}, ["steps[0] = [-0.1, 0.01]", "negative"]),
    ({"initial": 0.0, "steps": [[0.0, 0.01]]}, ["steps[0] = [0.0, 0.01]", "write initial = 0.01"]),
    ({"initial": 0.0, "steps": [[0.5]]}, ["steps[0] = [0.5] must be a [time, value] pair"]),
    ({"initial": 0.0, "steps": [[0.5, 0.1, 3]]}, ["steps[0] = [0.5, 0.1, 3]"]),
    ({"initial": 0.0, "steps": [[0.5, "ten"]]}, ["steps[0] = [0.5, \"ten\"]: value"]),
    ({"initial": 0.0, "steps": [["1 kg", 0.01]]}, ["steps[0] = [\"1 kg\", 0.01]: time",
                                                     "a mass, not a time"]),
    ({"initial": 0.0, "steps": 0.5}, ["steps = 0.5 must be a list"]),
    ({"initial": 0.0, "steps": [[0.5, math.nan]]}, ["steps[0]", "finite"]),
    ({"steps": [[0.5, 0.01]]}, ["steps given without initial"]),
    ({"intial": 0.0}, ["unknown key(s) profiles.com.intial"]),
    ({"t": [0.0, 1.0]}, ["t given without v"]),
    ({"v": [0.0, 1.0]}, ["v given without t"]),
    ({"t": [0.0, 1.0], "v": [0.0]}, ["t has 2 times but v has 1 values"]),
    ({"t": [0.0, -1.0], "v": [0.0, 0.0]}, ["t[1] = -1 s is negative"]),
    ({"t": [-0.5, 1.0], "v": [0.0, 0.0]}, ["t[0] = -0.5 s is negative"]),
    ({"t": [0.0, 0.5, 0.2], "v": [0, 0, 0]}, ["t[1] = 0.5 s > t[2] = 0.2 s"]),
    ({"t": [0.0, 0.5, 0.5, 0.5], "v": [0, 0, 1, 2]}, ["t[1], t[2] and t[3] are all 0.5 s"]),
    ({"t": [0.0, "x"], "v": [0, 0]}, ['t[1] = "x"']),
    ({"t": 0.5, "v": 0.0}, ["t = 0.5 must be a non-empty list"]),
    ({"t": [], "v": []}, ["t = [] must be a non-empty list"]),
    ({"t": [0.0], "steps": [[0.5, 0.01]]}, ["mixes the two forms"]),
    ([0.0, 0.01], ["profiles.com = [0.0, 0.01] must be a number or a table"]),
    (True, ["must be a number"]),
])
def test_profile_typos_are_named_as_written(tab, fragments):
    with pytest.raises(ParameterError) as exc:
        default_scenario().updated(profiles={"com": tab})
    for f in fragments:
        assert f in str(exc.value), str(exc.value)


@pytest.mark.parametrize(("prof", "tab", "fragment"), [
    ("com", {"initial": 0.0, "steps": [[0.5, 20.0]]}, "outside [-0.5, 0.5] m"),
    ("com", {"initial": 0.0, "steps": [[0.5, 20.0]]}, "did you mean 20 mm = 0.02 m"),
    ("fr", {"initial": 1e300}, "outside [-1e+08, 1e+08] N"),
    ("fr", {"t": [0.0, 1.0], "v": [0.0, -2e8]}, "value -2e+08 N (at t = 1 s)"),
    ("psr", {"initial": 1e12}, "outside [0, 1e+09] Pa"),
    ("psr", {"initial": -1.0}, "supply pressure must be >= 0"),
])
def test_profile_values_have_physical_bounds(prof, tab, fragment):
    with pytest.raises(ParameterError) as exc, warnings.catch_warnings():
        warnings.simplefilter("ignore", InputWarning)  # 1e12 Pa also warns as implausible
        default_scenario().updated(profiles={prof: tab})
    assert fragment in str(exc.value)


def test_command_bound_follows_this_scenarios_jack():
    sc = default_scenario().updated(jack={"xj_max": 0.5, "v0": 1e-3},
                                    profiles={"com": {"initial": 0.0, "steps": [[0.1, 2.0]]}})
    assert sc.com(0.2) == 2.0  # within 10 strokes of a 0.5 m jack
    adv = sc.advisories()
    assert any("beyond the end of travel" in a for a in adv)


def test_profiles_accept_units_and_numpy_scalars():
    sc = default_scenario().updated(profiles={
        "psr": {"initial": "210 bar", "steps": [["350 ms", "2 MPa"], [np.float32(0.45),
                                                                      np.int64(21_000_000)]]},
        "com": {"t": ["0 s", "0.5 s"], "v": [0, "20 mm"]},
        "fr": "4 kN"})
    assert sc.psr(0.1) == 2.1e7 and sc.psr(0.4) == 2e6 and sc.psr(0.5) == 2.1e7
    assert sc.com(0.25) == pytest.approx(0.01)
    assert sc.fr(0.7) == 4000.0


def test_profile_api_refuses_negative_times_too():
    with pytest.raises(ParameterError, match=r"t\[0\] = -1 s is negative"):
        Profile([-1.0, 1.0], [0.0, 0.0], "profiles.fr", "N")
    with pytest.raises(ParameterError, match=r"steps\[1\] = \[-0.2, 1.0\]"):
        Profile.steps(0.0, [(0.1, 0.0), (-0.2, 1.0)], "profiles.fr", "N")


steps_st = st.lists(st.tuples(st.floats(1e-3, 10.0), st.floats(-1e3, 1e3)), max_size=8)


@settings(max_examples=200, deadline=None)
@given(initial=st.floats(-1e3, 1e3), steps=steps_st, probe=st.floats(0.0, 12.0))
def test_valid_steps_give_the_held_value_and_invalid_orders_are_named(initial, steps, probe):
    times = [t for t, _ in steps]
    ordered = all(b > a for a, b in zip(times, times[1:], strict=False))
    tab = {"initial": initial, "steps": [list(s) for s in steps]}
    if ordered:
        p = Profile.from_table(tab, "profiles.fr", "N")
        # independent reference: the last level whose time has been reached
        expected = initial
        for t, v in steps:
            if t <= probe:
                expected = v
        assert p(probe) == pytest.approx(expected, abs=1e-12)
    else:
        k = next(i for i in range(1, len(times)) if times[i] <= times[i - 1])
        with pytest.raises(ParameterError) as exc:
            Profile.from_table(tab, "profiles.fr", "N")
        assert f"steps[{k}] = " in str(exc.value)


@settings(max_examples=100, deadline=None)
@given(t=st.lists(st.floats(-10.0, 10.0), min_size=1, max_size=6))
def test_negative_times_are_refused_in_the_table_form(t):
    tab = {"t": t, "v": [0.0] * len(t)}
    if min(t) < 0:
        k = next(i for i, x in enumerate(t) if x < 0)
        with pytest.raises(ParameterError, match=rf"t\[{k}\] = .* s is negative"):
            Profile.from_table(tab, "profiles.fr", "N")


# ---- scenario files change only what they name ------------------------------------------------


def test_a_file_naming_only_the_mass_is_the_papers_run_with_that_mass(tmp_path):
    p = tmp_path / "heavy.toml"
    p.write_text("[jack]\nmass = 20.0\n")
    sc = load_scenario(p)
    want = default_scenario().updated(jack={"mass": 20.0})
    assert sc.to_dict() == want.to_dict()
    assert sc.fr(0.5) == 4000.0 and sc.psr(0.4) == 2e6 and sc.com(0.5) == 0.04
    p.write_text('[jack]\nmass = "20 kg"\n')
    assert load_scenario(p).to_dict() == want.to_dict()


def test_base_none_starts_from_the_table_defaults(tmp_path):
    p = tmp_path / "bare.toml"
    p.write_text('[scenario]\nbase = "none"\n[jack]\nmass = 20.0\n[supply]\n'
                 'psr_nom = "21 MPa"\n')
    sc = load_scenario(p)
    assert sc.jack.mass == 20.0 and sc.jack.cj == Jack().cj
    assert sc.com.max() == sc.com.min() == 0.0 and sc.fr.max() == sc.fr.min() == 0.0
    assert sc.psr.min() == sc.psr.max() == 21e6  # held at supply.psr_nom
    assert sc.numerics == Numerics()


def test_base_is_checked_and_the_shipped_file_is_complete(tmp_path):
    p = tmp_path / "b.toml"
    p.write_text('[scenario]\nbase = "paperr"\n')
    with pytest.raises(ParameterError, match=r"scenario\.base = 'paperr'.*\"paper\".*\"none\""):
        load_scenario(p)
    paper = default_scenario()
    again = Scenario.from_dict(paper.to_dict())  # full dicts say base = "none"
    assert again.to_dict() == paper.to_dict()
    assert paper.to_dict()["scenario"]["base"] == "none"


def test_implausible_bare_numbers_of_a_file_warn(tmp_path):
    p = tmp_path / "bar.toml"
    p.write_text("[supply]\npsr_nom = 210\n")
    with pytest.warns(InputWarning, match=r"supply\.psr_nom 210.*did you mean 210 bar"):
        load_scenario(p)
    p.write_text("[profiles.psr]\ninitial = 210\n")
    with pytest.warns(InputWarning, match=r"profiles\.psr\.initial 210.*210 bar"):
        load_scenario(p)
