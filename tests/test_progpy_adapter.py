"""progpy adapter: progpy's own simulation loop drives the compiled bench."""

from __future__ import annotations

import pytest

pytest.importorskip("progpy")  # an optional extra; the test extra installs it

from servovalve.bench import default_scenario, simulate  # noqa: E402
from servovalve.bench.profiles import Profile  # noqa: E402
from servovalve.progpy_adapter import progpy_model  # noqa: E402


def test_progpy_simulation_reproduces_the_bench():
    """Constant inputs through progpy's simulate_to equal a plain bench run with the same
    (constant) profiles, to the last bit."""
    u = {"com": 0.01, "fr": 1000.0, "psr": 18e6}
    sc = default_scenario().updated(
        numerics={"t_end": 0.02, "record_dt": 1e-4},
        profiles={k: Profile.constant(v, f"profiles.{k}") for k, v in u.items()})
    m = progpy_model("C5q", sc)
    assert m.inputs == ["com", "fr", "psr"] and "p12" in m.states and "xj" in m.outputs
    res = m.simulate_to(0.02, lambda t, x=None: m.InputContainer(u), dt=1e-4, save_freq=1e-4,
                        x=m.initialize(m.InputContainer(u)))
    ref = simulate("C5q", sc)
    n = ref.t.size  # progpy accumulates t in floats and may take one step past t_end
    assert res.times[n - 1] == pytest.approx(0.02)
    assert [o["xj"] for o in res.outputs][:n] == list(ref.XJ)
    assert [x["p12"] for x in res.states][:n] == list(ref.P12)
    assert ref.XJ[-1] > 1e-3


def test_x0_is_honoured_and_checked():
    from servovalve.params import ParameterError

    sc = default_scenario().updated(numerics={"t_end": 0.01})
    free = progpy_model("C5q", sc)
    rest = free.initialize(free.InputContainer({"com": 0.0, "fr": 0.0, "psr": 20e6}))
    assert rest["xj"] == 0.0
    assert "p1" not in free.outputs and "p12" in free.outputs
    m = progpy_model("C5q", sc, x0={"xj": 0.01, "p12": 1e6})
    x = m.initialize()
    assert x["xj"] == 0.01 and x["p12"] == 1e6
    # states not given take the rest equilibrium
    assert x["xs"] == rest["xs"] and x["dxj"] == rest["dxj"]
    # progpy's own loop starts from it: with com = 0.01 held, the jack stays near 0.01
    u = {"com": 0.01, "fr": 0.0, "psr": 20e6}
    res = m.simulate_to(2e-3, lambda t, x=None: m.InputContainer(u), dt=1e-4, save_freq=1e-4)
    assert res.states[0]["xj"] == 0.01 and res.outputs[0]["xj"] == 0.01
    assert abs(res.states[-1]["xj"] - 0.01) < 1e-3
    # changing the parameter later works the same way
    m.parameters["x0"] = {"xj": -0.02}
    assert m.initialize()["xj"] == -0.02
    with pytest.raises(ParameterError, match="unknown state.*xjj"):
        progpy_model("C5q", sc, x0={"xjj": 0.0})
    with pytest.raises(ParameterError, match="x0: xj = nan must be finite"):
        progpy_model("C5q", sc, x0={"xj": float("nan")})
