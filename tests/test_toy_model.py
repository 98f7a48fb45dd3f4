"""The proof that a model is one module plus one registry entry.

``tests/_toy_formulation.py`` is a formulation written outside the package (model C5's pressure
law with P12 scaled by 0.9, every hook delegating to the pressure formulation). This test
registers it and its model at run time, runs every cell of the conformance matrix on it
(``tests/test_conformance.py``), checks that the features really evaluate the scaled law (not
the base model under another name), and removes it again so that no other test sees it.
"""

from __future__ import annotations

from pathlib import Path

import _toy_formulation as toy
import numpy as np
import pytest
from test_conformance import CELLS, FMU_SETUP, PSR, check_cell

from servovalve import formulations
from servovalve.valves import registry

HERE = Path(__file__).resolve().parent


def _unregister() -> None:
    # the registries have no removal: restore their containers by hand
    formulations.FORMULATIONS.pop(toy.NAME, None)
    registry.MODELS.pop(toy.MODEL.lower(), None)
    registry._MODELS[:] = [m for m in registry._MODELS if m.name != toy.MODEL]


@pytest.fixture(scope="module")
def toy_model():
    before = (list(registry.model_names()), list(formulations.FORMULATIONS))
    model = toy.register_toy()
    FMU_SETUP.append((str(HERE), toy.__name__, "register_toy"))
    try:
        yield model
    finally:
        FMU_SETUP.remove((str(HERE), toy.__name__, "register_toy"))
        _unregister()
        assert (registry.model_names(), list(formulations.FORMULATIONS)) == before


def test_one_module_and_one_entry_add_a_model(toy_model):
    names = registry.model_names()
    assert names[-1] == toy.MODEL and names.count(toy.MODEL) == 1
    assert registry.get_model(toy.MODEL.upper()) is toy_model  # case-insensitive like the rest
    f = toy_model.strategy
    assert f.name == toy.NAME and f.module == toy.__name__ and f.kind == toy.KIND
    # the module is this one file beside the tests, outside the package
    assert Path(toy.__file__).resolve().parent == HERE
    with pytest.raises(ValueError, match="registered already"):
        registry.register(toy_model)


@pytest.mark.parametrize("feature", [
    pytest.param(f, marks=[pytest.mark.slow] if c.slow(toy.BASE) else [])
    for f, c in CELLS.items()])
def test_the_matrix_runs_on_the_toy(toy_model, feature, tmp_path, record_property):
    # the toy costs what its base costs: the base's cells decide the slow marks at collection,
    # before the toy is registered
    record_property("outcome", check_cell(toy_model.name, feature, tmp_path))


def test_the_features_evaluate_the_scaled_law(toy_model):
    """The static law, the rig and the small-signal model of the toy are the base's with P12
    scaled by k: P12 k times, the blocked-port pressure gain k times, Kc 1/k times; the bench run
    differs from the base's."""
    from servovalve.bench import default_scenario, simulate
    from servovalve.linear import linearize
    from servovalve.rig import run_rig
    from servovalve.valves.valve import Valve

    k = toy.SCALE
    base = registry.get_model(toy.BASE)
    xs = np.linspace(-2e-4, 2e-4, 41)
    v = Valve()
    for q in (-1e-5, 0.0, 2e-5):
        pt, _ = toy_model.steady_p12(xs, q, PSR, v)
        pb, _ = base.steady_p12(xs, q, PSR, v)
        assert np.allclose(pt, k * pb, rtol=1e-15, atol=0.0)
    rt = run_rig(toy_model, tests=["pressure_gain"])
    rb = run_rig(base, tests=["pressure_gain"])
    assert rt.value("pressure_gain") == pytest.approx(k * rb.value("pressure_gain"), rel=1e-9)
    lt, lb = linearize(toy_model.name), linearize(base.name)
    assert lt.valve.kq == pytest.approx(lb.valve.kq, rel=1e-12)
    assert lt.valve.kc == pytest.approx(lb.valve.kc / k, rel=1e-12)
    sc = default_scenario().updated(numerics={"t_end": 0.3})
    rt, rb = simulate(toy_model, sc), simulate(base, sc)
    assert rt.status.ok and not np.array_equal(rt.P12, rb.P12)


def test_a_declared_refusal_that_is_not_raised_fails_its_cell(toy_model, monkeypatch, tmp_path):
    """The matrix takes the expected refusals from the formulation: declaring one that the
    feature does not raise fails the cell (and the declared reason names the model)."""
    why = "model {model} runs in no lanes (a test's declaration)"
    monkeypatch.setattr(toy, "REFUSALS", {**toy.REFUSALS, "lanes": why})
    assert toy_model.refusal("lanes") == why.format(model=toy.MODEL)
    with pytest.raises(pytest.fail.Exception, match="DID NOT RAISE"):
        check_cell(toy_model.name, "lanes", tmp_path)
