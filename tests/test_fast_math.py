"""numerics.fast_math: the step loops compiled with FMA contraction (bench/kernel.py FAST_MATH).

The fast mode changes rounding only: each fused multiply-add rounds once where the exact mode
rounds twice. Its results may differ from the exact mode's by what rounding can accumulate over
the run, n_steps · eps · max|x| (one rounding of the signal's size per step, the closed loop
being stable so that no perturbation grows), and that is far below the run's own step error
(the XJ difference of the same run at 2·dt, :mod:`servovalve.bench.steperror`). The divergence
guard sees NaN and inf in fast mode as in the exact one (no ``nnan``/``ninf`` flag). A batch lane
in fast mode differs from its single run by rounding as well (LLVM fuses within a basic block, and
the lane loop is if-converted where the single run branches); the exact mode keeps them equal bit
for bit (tests/test_physics.py).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from servovalve.batch import simulate_batch
from servovalve.bench import SimulationError, default_scenario, simulate
from servovalve.bench import kernel as K
from servovalve.bench import run as run_mod
from servovalve.bench.layout import I
from servovalve.params import Numerics, ParameterError, parameter_rows
from servovalve.valves import model_names

EPS = np.finfo(float).eps
#: The rounding difference must be this far below the run's own step error in XJ (rounding is
#: negligible against the discretisation it changes nothing of).
BELOW_STEP_ERROR = 1e-3


def fast(sc):
    return sc.updated(numerics={"fast_math": True})


def assert_rounding_only(exact, fst, step_error: float | None = None):
    """``fst`` differs from ``exact`` by at most n_steps · eps · max|x| in XJ and P12 (and
    XJ by far less than the run's step error, when given)."""
    n = exact.n_steps
    for sig in ("XJ", "P12"):
        a, b = exact[sig], fst[sig]
        assert a.shape == b.shape and np.all(np.isfinite(b)), sig
        bound = n * EPS * np.max(np.abs(a))
        assert np.max(np.abs(b - a)) <= bound, (sig, np.max(np.abs(b - a)), bound)
    if step_error is not None and math.isfinite(step_error):
        assert np.max(np.abs(fst.XJ - exact.XJ)) <= BELOW_STEP_ERROR * step_error


def test_the_option_is_a_table_parameter_off_by_default():
    assert Numerics().fast_math is False
    row = next(r for r in parameter_rows() if r["name"] == "numerics.fast_math")
    assert row["bounds"] == "true/false" and "fast-math" in row["description"]
    with pytest.raises(ParameterError, match="numerics.fast_math"):
        default_scenario().updated(numerics={"fast_math": "yes"})
    # NaN and inf must reach the divergence guard
    assert not {"nnan", "ninf", "fast"} & K.FAST_MATH


def test_the_exact_mode_makes_no_fast_variant():
    # cold start of the exact mode pays nothing for the fast one (a fresh process)
    code = ("import warnings; warnings.simplefilter('ignore'); "
            "from servovalve.bench import simulate, default_scenario, kernel as K; "
            "simulate('C5q', default_scenario().updated(numerics={'t_end': 0.01})); "
            "assert K._fast.cache_info().currsize == 0, K._fast.cache_info(); "
            "assert not any(t for pair in K._FAST.values() for t in pair)")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=600)


def _check_fast_callees(disp, seen=()):
    """Every compiled function ``disp`` calls and numba does not inline is a fast variant."""
    for n in disp.py_func.__code__.co_names:
        obj = disp.py_func.__globals__.get(n)
        if hasattr(obj, "py_func") and obj.targetoptions.get("inline") != "always":
            assert obj.py_func.__qualname__.endswith("__fast"), (disp.py_func.__qualname__, n)
            assert obj.targetoptions["fastmath"] == set(K.FAST_MATH), n
            if n not in seen:
                _check_fast_callees(obj, (*seen, n))


def test_a_fast_entry_point_calls_only_fast_loops():
    # numba keys compiled code by signature and a callee inherits the caller's fastmath: an
    # exact loop called from a fast entry point would be compiled (and cached) with its flags
    from servovalve.valves.registry import get_model

    kind = get_model("C5q").strategy.kind
    for e in (K.chunk_entry_for(kind, True, fast=True), K.chunk_entry_for(kind, False, fast=True),
              K.lanes_entry(kind, np.zeros((1, K.N_PRM)), fast=True)):
        assert e.py_func.__qualname__.endswith("__fast")
        _check_fast_callees(e)


def test_a_fast_run_differs_from_the_exact_one_by_rounding_and_says_so():
    sc = default_scenario().updated(numerics={"t_end": 0.3})
    e = simulate("C5q", sc)
    f = simulate("C5q", fast(sc))
    assert e.meta["math"] == "exact" and f.meta["math"] == "fast"
    assert f.status["status"] == "ok"
    assert_rounding_only(e, f, e.status["step_error"])


@pytest.mark.slow
@pytest.mark.parametrize("model", model_names())
def test_every_model_on_the_paper_scenario_differs_by_rounding_only(model):
    sc = default_scenario()
    e = simulate(model, sc)
    f = simulate(model, fast(sc))
    assert f.status["status"] == e.status["status"] == "ok"
    assert f.status["n_unconverged"] == e.status["n_unconverged"]
    assert_rounding_only(e, f, e.status["step_error"])


def _random_scenario(seed: int):
    """A seeded random variant of the paper's scenario (mass, gain, friction, supply)."""
    rng = np.random.default_rng(seed)
    sc = default_scenario()
    fsj = sc.jack.fsj * rng.uniform(0.0, 2.0)
    return sc.updated(jack={"mass": sc.jack.mass * rng.uniform(0.5, 2.0), "fsj": fsj,
                            "fdj": fsj * rng.uniform(0.0, 1.0)},  # dynamic <= static
                      controller={"ga": sc.controller.ga * rng.uniform(0.5, 1.5)},
                      supply={"psr_nom": sc.supply.psr_nom * rng.uniform(0.7, 1.0)},
                      numerics={"t_end": 0.5})


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("model", ["C5q", "SQ", "HF"])
def test_seeded_random_scenarios_differ_by_rounding_only(model, seed):
    sc = _random_scenario(seed)
    e = simulate(model, sc)
    f = simulate(model, fast(sc))
    assert f.status["status"] == e.status["status"] == "ok"
    assert_rounding_only(e, f, e.status["step_error"])


@pytest.mark.slow
@pytest.mark.parametrize("model", ["C5q", "HF"])
def test_fast_lanes_differ_from_fast_single_runs_by_rounding_only(model):
    # LLVM fuses a product and a sum within one basic block: the lane loop is if-converted into
    # one block, the single run keeps its predicted branches, so some pairs fuse in one and not
    # in the other; the exact mode (no contraction) stays bit for bit (test_physics.py)
    sc = fast(default_scenario().updated(numerics={"t_end": 0.3}))
    runs = [(model, sc.updated(jack={"mass": m})) for m in (8.0, 10.0, 12.0)]
    b = simulate_batch(runs, record=("XJ", "P12"), record_dt=sc.numerics.dt)
    for i, (m, s) in enumerate(runs):
        r = simulate(m, s, record_dt=sc.numerics.dt, step_check=False)
        assert_rounding_only(r, b.result(i))


@pytest.mark.slow  # compiles C5q's fast lane kernel, which no quick test needs
def test_exact_and_fast_runs_of_a_batch_are_grouped_apart():
    sc = default_scenario().updated(numerics={"t_end": 0.05})
    b = simulate_batch([("C5q", sc), ("C5q", fast(sc))], record=("XJ",),
                       record_dt=sc.numerics.dt)
    e = simulate("C5q", sc, record_dt=sc.numerics.dt, step_check=False)
    f = simulate("C5q", fast(sc), record_dt=sc.numerics.dt, step_check=False)
    assert b.result(0).meta["math"] == "exact" and b.result(1).meta["math"] == "fast"
    assert np.array_equal(b.records[0]["XJ"], e.XJ)
    assert not np.array_equal(b.records[1]["XJ"], e.XJ)  # the fast kernel ran it
    assert np.max(np.abs(b.records[1]["XJ"] - f.XJ)) <= sc.n_steps * EPS * np.max(np.abs(f.XJ))


@pytest.mark.slow
def test_the_guard_stops_a_diverging_fast_run(monkeypatch):
    real_pack = run_mod.pack

    def negative_beta(*a, **k):  # the oil spring pushes: a real divergence, exp(wh t)
        prm = real_pack(*a, **k)
        prm[I.beta] = -prm[I.beta]
        return prm

    sc = fast(default_scenario().updated(numerics={"t_end": 0.3}))
    monkeypatch.setattr(run_mod, "pack", negative_beta)
    with pytest.raises(SimulationError, match=r"model HF: (diverged|non-finite).* at t = "):
        simulate("HF", sc)


def test_a_nan_in_a_fast_run_is_reported_as_non_finite(monkeypatch):
    real_pack = run_mod.pack

    def nan_gain(*a, **k):
        prm = real_pack(*a, **k)
        prm[I.ga] = math.nan
        return prm

    monkeypatch.setattr(run_mod, "pack", nan_gain)
    with pytest.raises(SimulationError, match=r"model C5q: non-finite state at t = .*xs = "):
        simulate("C5q", fast(default_scenario().updated(numerics={"t_end": 0.02})))


@pytest.mark.parametrize("how", ["set", "scenario"])
def test_the_cli_runs_fast_math_from_the_scenario_or_a_set_and_records_it(tmp_path, how):
    from click.testing import CliRunner

    from servovalve.cli import main

    p = tmp_path / "short.toml"
    p.write_text("[scenario]\nname = 'short'\n[numerics]\nt_end = 0.02\n"
                 + ("fast_math = true\n" if how == "scenario" else ""))
    extra = ["--set", "numerics.fast_math=true"] if how == "set" else []
    out = tmp_path / "out"
    r = CliRunner().invoke(main, ["simulate", "--model", "C5q", "--scenario", str(p),
                                  "--no-plot", *extra, "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "with fast math (numerics.fast_math)" in r.output
    rec = json.loads((out / ".servovalve-run.json").read_text())
    assert rec["status"]["C5q"]["math"] == "fast"
