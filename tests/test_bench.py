"""EHA bench: closed-form friction cases, stability, convergence, determinism, I/O and errors."""

from __future__ import annotations

import io
import math

import numpy as np
import pandas as pd
import pytest
from conftest import window

from servovalve.bench import Profile, Scenario, SimulationError, default_scenario, simulate
from servovalve.bench import run as run_mod
from servovalve.bench.ehsv import ehsv_discrete, ehsv_matrices
from servovalve.bench.layout import I
from servovalve.bench.result import CSV_COLUMNS, CSV_SIGNALS, _write_rows
from servovalve.params import EHSV, ParameterError
from servovalve.valves import model_names

ALL = model_names()


def _free_mass_scenario(fr_table: Profile, t_end: float, **jack) -> Scenario:
    """A jack driven by the external load only: the valve's gains are made negligible
    (GP = 1 Pa/m, GPQ = 1e-3 Pa s/m^3) so the valve neither pushes nor damps."""
    sc = default_scenario().updated(
        gains={"gp": 1.0, "gq": 1000.0},
        numerics={"t_end": t_end, "record_dt": 1e-5},
        jack=jack,
        profiles={"com": Profile.constant(0.0, "profiles.com", "m"), "fr": fr_table},
    )
    return sc


def test_dry_friction_holds_a_load_below_breakaway_exactly():
    fr = Profile.constant(-290.0, "profiles.fr", "N")  # |FR| < FSJ = 300 N
    res = simulate("A", _free_mass_scenario(fr, 0.05))
    assert np.all(res.XJ == 0.0) and np.all(res.DXJ == 0.0)


def test_dry_friction_breakaway_and_stop_match_closed_form():
    """Coulomb + viscous mass: v(t) = (F - FDJ)/CJ (1 - e^(-CJ t/M)); after the force is removed
    it decelerates, stops at t_stop = t1 + M/CJ ln(1 + v1 CJ/FDJ) and stays stopped."""
    f, t1 = 500.0, 0.03
    fr = Profile(np.array([0.0, t1, t1, 1.0]), np.array([-f, -f, 0.0, 0.0]), "profiles.fr", "N")
    res = simulate("A", _free_mass_scenario(fr, 0.08))
    m, cj, fdj = 10.0, 1000.0, 200.0
    tau = m / cj
    t = res.t
    ph1 = (t > 1e-3) & (t < t1)
    v_exact = (f - fdj) / cj * (1.0 - np.exp(-t[ph1] / tau))
    np.testing.assert_allclose(res.DXJ[ph1], v_exact, rtol=0.0, atol=2e-3 * (f - fdj) / cj)
    v1 = (f - fdj) / cj * (1.0 - math.exp(-t1 / tau))
    x1 = (f - fdj) / cj * (t1 - tau * (1.0 - math.exp(-t1 / tau)))
    t_stop = t1 + tau * math.log(1.0 + v1 * cj / fdj)
    dts = t_stop - t1
    x_stop = x1 + tau * (v1 + fdj / cj) * (1.0 - math.exp(-dts / tau)) - fdj / cj * dts
    moving = t[res.DXJ > 0]
    assert moving.max() == pytest.approx(t_stop, abs=2e-4)
    assert res.XJ[-1] == pytest.approx(x_stop, rel=2e-3)
    after = t > t_stop + 1e-3
    assert np.all(res.DXJ[after] == 0.0) and np.ptp(res.XJ[after]) == 0.0


def test_ehsv_discretisation_is_exact_for_a_held_input():
    e = EHSV()
    a, b = ehsv_matrices(e)
    phi, gam = ehsv_discrete(e, 1e-5)
    phi2, gam2 = ehsv_discrete(e, 2e-5)
    # two exact steps of dt equal one exact step of 2 dt
    np.testing.assert_allclose(phi @ phi, phi2, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(phi @ gam + gam, gam2, rtol=1e-10, atol=1e-16)
    # static gain xS = xSmax·u and stability
    z_ss = -np.linalg.solve(a, b)
    assert z_ss[2] == pytest.approx(e.xs_max, rel=1e-12)
    assert np.all(np.linalg.eigvals(a).real < 0)


@pytest.mark.parametrize("model", ALL)
def test_halving_dt_moves_xj_less_than_10um(paper_run, model):
    r1 = paper_run(model)
    r2 = paper_run(model, dt=5e-6)
    assert r1.t.shape == r2.t.shape
    np.testing.assert_allclose(r1.t, r2.t, atol=1e-12)
    err = np.max(np.abs(r1.XJ - r2.XJ))
    assert err < 1e-5, f"{model}: max |dXJ| = {err:.3g} m"


@pytest.mark.parametrize("model", ALL)
def test_stable_at_default_step_without_dry_friction(paper_run, model):
    """Dry friction can turn an explicit-scheme instability into chatter that looks finite;
    with FSJ = FDJ = 0 an unstable scheme would blow up or ring at the step frequency."""
    r = paper_run(model, fsj=0.0, fdj=0.0)
    assert np.all(np.isfinite(r.DXJ))
    # no step-to-step (Nyquist) oscillation of the speed in a quiet phase
    w = window(r, 0.12, 0.19)
    dv = np.diff(r.DXJ[w])
    flips = np.sum(np.sign(dv[1:]) * np.sign(dv[:-1]) < 0)
    assert flips < 0.2 * dv.size
    # and it still converges
    r2 = paper_run(model, dt=5e-6, fsj=0.0, fdj=0.0)
    assert np.max(np.abs(r.XJ - r2.XJ)) < 1e-5


@pytest.mark.parametrize("model", ["C5", "C5q", "HF"])
def test_same_run_twice_gives_identical_arrays(model):
    a = simulate(model, default_scenario().updated(numerics={"t_end": 0.3}))
    b = simulate(model, default_scenario().updated(numerics={"t_end": 0.3}))
    for k in a.signals:
        assert np.array_equal(a.signals[k], b.signals[k]), k


def test_jack_respects_ends_of_travel(paper_run):
    r = paper_run("C2")
    assert r.XJ.min() == pytest.approx(-0.05, abs=1e-12)
    assert np.all(np.abs(r.XJ) <= 0.05)


def test_position_loop_reaches_each_command_level(paper_run):
    r = paper_run("HF")
    for t_probe, level in [(0.19, 0.02), (0.74, 0.04), (0.999, -0.02)]:
        i = np.searchsorted(r.t, t_probe)
        assert r.XJ[i] == pytest.approx(level, abs=1.5e-3)


def test_nonfinite_state_raises_naming_time_model_and_state(monkeypatch):
    real_pack = run_mod.pack

    def bad_pack(*a, **k):
        prm = real_pack(*a, **k)
        prm[I.ga] = math.nan
        return prm

    monkeypatch.setattr(run_mod, "pack", bad_pack)
    with pytest.raises(SimulationError, match=r"model C5q: non-finite state at t = .*xs = "):
        simulate("C5q", default_scenario().updated(numerics={"t_end": 0.02}))


def test_result_has_named_signals_and_paper_csv_columns(tmp_path, paper_run):
    r = paper_run("HF")
    assert r.XJ is r["xj"] and r["P12"] is r.P12
    assert {"t", "Com", "FR", "PSR", "XS", "XJ", "DXJ", "P12", "P1", "P2", "QJ"} <= set(r.names)
    np.testing.assert_allclose(r.P12, r.P1 - r.P2, rtol=0, atol=1e-6)
    p = r.to_csv(tmp_path / "hf.csv")
    df = pd.read_csv(p)
    assert tuple(df.columns) == CSV_COLUMNS
    assert len(df) == r.t.size
    # the text numpy.savetxt writes, byte for byte (non-finite values and signed zeros too)
    table = np.column_stack([r[c] for c in CSV_SIGNALS])
    buf = io.StringIO()
    np.savetxt(buf, table, fmt="%.9g", delimiter=",", header=",".join(CSV_COLUMNS),
               comments="")
    assert p.read_text() == buf.getvalue()
    odd = np.array([[math.nan, math.inf, -math.inf, -0.0, 5e-324, 1.0, 123456789012.0, 2.5]] * 5)
    buf, mine = io.StringIO(), io.StringIO()
    np.savetxt(buf, odd, fmt="%.9g", delimiter=",")
    _write_rows(mine, odd)
    assert mine.getvalue() == buf.getvalue()
    q = r.to_parquet(tmp_path / "hf.parquet")
    back = pd.read_parquet(q)
    np.testing.assert_array_equal(back["xj_m"].to_numpy(), r.XJ)
    assert "P1" not in paper_run("C5").names
    with pytest.raises(AttributeError, match="no signal"):
        _ = paper_run("C5").P1


def test_pressure_models_reject_an_asymmetric_jack():
    sc = default_scenario().updated(jack={"a2": 5e-4})
    with pytest.raises(ParameterError, match="symmetric jack"):
        simulate("C5", sc)
    r = simulate("HF", sc.updated(numerics={"t_end": 0.05}))
    assert np.all(np.isfinite(r.XJ))


def test_profiles_steps_and_tables():
    p = Profile.steps(0.0, [[0.1, 2.0], [0.3, -1.0]], "profiles.com", "m")
    assert p(0.05) == 0.0 and p(0.1) == 2.0 and p(0.2999) == 2.0 and p(0.3) == -1.0
    q = Profile([0.0, 1.0], [0.0, 10.0], "x")
    assert q(0.25) == pytest.approx(2.5) and q(5.0) == 10.0
    with pytest.raises(ParameterError, match="non-decreasing"):
        Profile([0.0, 0.2, 0.1], [0, 1, 2], "profiles.fr")
    with pytest.raises(ParameterError, match="finite"):
        Profile([0.0, math.nan], [0, 1], "profiles.fr")


@pytest.mark.parametrize("model,choices", [("C5q", "'default' \\(model HF offers "),
                                           ("HF", "'default' or 'linearly-implicit' or 'newton'")])
def test_a_scheme_error_names_the_clis_choices(model, choices):
    with pytest.raises(ParameterError, match=rf"scheme = 'rk4' is not a scheme of model {model}; "
                                             rf"choose {choices}") as exc:
        simulate(model, scheme="rk4")
    assert "implicit'" not in str(exc.value).replace("linearly-implicit'", "")


@pytest.mark.parametrize("kw,match", [
    ({"valve": "HF"}, r"valve = 'HF' \(str\) must be a servovalve Valve"),
    ({"model": 3}, r"model = 3 \(int\) must be a model name"),
    ({"gains": 3}, r"gains = 3: choose 'analytic' or 'fit'"),
    ({"scheme": 3}, r"scheme = 3 is not a scheme of model"),
])
def test_a_wrong_argument_is_a_parameter_error_naming_it(kw, match):
    with pytest.raises(ParameterError, match=match):
        simulate(**{"model": "A", **kw})
