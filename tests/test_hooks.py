"""The hook protocol's registration: a formulation and a model added at run time, from a module
outside the package, are checked, refused when they clash, and compile into the bench kernels."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from servovalve import formulations as F
from servovalve.bench import default_scenario, simulate
from servovalve.bench import kernel as K  # imported before the registration: entries added
from servovalve.valves import registry as R


@pytest.fixture
def toy():
    """The toy formulation (tests/hooks_toy_formulation.py, every hook delegated to the pressure
    formulation under kernel code 90) and a model on it with C2's law; removed afterwards."""
    f = F.Formulation("toy-pressure", "hooks_toy_formulation", 90, (), False, True, False,
                      (("implicit", 90, "finish", "MAXIT"),), "the pressure formulation, again")
    m = R.ValveModel("ToyC2", f.name, R.get_model("C2").code, "tests", "C2 on kernel code 90")
    F.register(f)
    try:
        R.register(m)
        yield f, m
    finally:
        F.FORMULATIONS.pop(f.name, None)
        R.MODELS.pop(m.name.lower(), None)
        if m in R._MODELS:
            R._MODELS.remove(m)


def test_a_runtime_formulation_runs_on_the_bench_like_the_one_it_delegates_to(toy):
    _f, m = toy
    assert m.name in R.model_names() and R.get_model("toyc2") is m
    assert 90 in K.RUN_CHUNK and 90 in K.RUN_LANES_PLAIN
    sc = default_scenario().updated(numerics={"t_end": 0.05})
    a, b = simulate("C2", sc), simulate(m, sc)
    # its own kernel code, compiled from the registry at typing time: the same numbers
    for sig in ("XJ", "DXJ", "P12", "QJ", "XS"):
        np.testing.assert_array_equal(getattr(a, sig), getattr(b, sig))
    xs = np.linspace(-3e-4, 3e-4, 7)
    np.testing.assert_array_equal(R.get_model("C2").steady_p12(xs, 0.0, 20e6)[0],
                                  m.steady_p12(xs, 0.0, 20e6)[0])
    assert m.refusal("leakage") is not None and "ToyC2" in m.refusal("leakage")


def test_registration_refuses_clashes_and_missing_hooks(toy):
    f, m = toy
    with pytest.raises(ValueError, match="registered already"):
        F.register(f)
    with pytest.raises(ValueError, match="kernel code 90 belongs to formulation toy-pressure"):
        F.register(dataclasses.replace(f, name="other"))
    with pytest.raises(ValueError, match="kernel code 0 belongs to formulation pressure"):
        F.register(dataclasses.replace(f, name="other", kind=0,
                                       schemes=(("implicit", 0, "finish", "MAXIT"),)))
    bare = F.Formulation("bare", "servovalve.formulations.dispatch", 91, (), False, True, False,
                         (("implicit", 91, "finish", "MAXIT"),), "no hooks")
    with pytest.raises(ValueError, match="lacks the hooks .*steady_p12"):
        F.register(bare)
    assert "bare" not in F.FORMULATIONS
    with pytest.raises(ValueError, match="registered already"):
        R.register(dataclasses.replace(m, name="TOYC2"))
    with pytest.raises(ValueError, match="unknown formulation"):
        R.register(dataclasses.replace(m, name="Toy2", formulation="nope"))
    with pytest.raises(ValueError, match="code 3 of formulation toy-pressure belongs to model"):
        R.register(dataclasses.replace(m, name="Toy3"))
