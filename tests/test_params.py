"""Parameter tables: every bad input fails at once with a message that says everything.

A good error names the parameter (section.name), the value, the unit and the allowed range.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from servovalve.params import (
    DEFAULT_COMPONENTS,
    EHSV,
    TAGS,
    Bounds,
    Fluid,
    HFGeometry,
    Jack,
    Numerics,
    ParameterError,
    SimplifiedGains,
    Supply,
    parameter_rows,
)


def _fields(numeric: bool) -> list:
    return [pytest.param(cls, f, id=f"{cls.section}.{f.name}")
            for cls in DEFAULT_COMPONENTS for f in dataclasses.fields(cls)
            if (f.metadata["bounds"] is not None) == numeric]


def numeric_fields() -> list:
    return _fields(True)


def bool_fields() -> list:
    return _fields(False)


def outside(b: Bounds) -> list[float]:
    """Values just outside the allowed interval (an open end itself is outside)."""
    vals = []
    if math.isfinite(b.lo):
        vals.append(b.lo if b.lo_open else b.lo - max(abs(b.lo), 1.0))
    if math.isfinite(b.hi):
        vals.append(b.hi if b.hi_open else b.hi + max(abs(b.hi), 1.0))
    return vals


def assert_full_message(exc: pytest.ExceptionInfo, cls, f, value_text: str) -> None:
    msg = str(exc.value)
    where = f"{cls.section}.{f.name}"
    assert where in msg
    assert value_text in msg
    assert f.metadata["unit"] in msg
    assert str(f.metadata["bounds"]) in msg


def test_defaults_construct_and_are_valid():
    for cls in DEFAULT_COMPONENTS:
        c = cls()
        assert cls.from_dict(c.as_dict()) == c


@pytest.mark.parametrize(("cls", "f"), numeric_fields())
def test_out_of_range_value_names_parameter_value_unit_and_range(cls, f):
    for bad in outside(f.metadata["bounds"]):
        with pytest.raises(ParameterError) as exc:
            cls(**{f.name: bad})
        assert_full_message(exc, cls, f, f"{bad:g}")


@pytest.mark.parametrize(("cls", "f"), numeric_fields())
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
def test_non_finite_value_is_rejected(cls, f, bad):
    with pytest.raises(ParameterError) as exc:
        cls(**{f.name: bad})
    assert_full_message(exc, cls, f, f"{bad:g}")


@pytest.mark.parametrize(("cls", "f"), numeric_fields())
@pytest.mark.parametrize("bad", ["ten", True, None, [1.0]], ids=["str", "bool", "None", "list"])
def test_wrong_type_for_a_number_is_rejected(cls, f, bad):
    with pytest.raises(ParameterError) as exc:
        cls(**{f.name: bad})
    assert_full_message(exc, cls, f, repr(bad))
    assert "must be a number" in str(exc.value)


@pytest.mark.parametrize(("cls", "f"), bool_fields())
@pytest.mark.parametrize("bad", [1, 0.0, "true", None], ids=["int", "float", "str", "None"])
def test_switch_accepts_only_true_or_false(cls, f, bad):
    with pytest.raises(ParameterError) as exc:
        cls(**{f.name: bad})
    msg = str(exc.value)
    assert f"{cls.section}.{f.name}" in msg and repr(bad) in msg and "true or false" in msg


def test_integers_are_accepted_and_stored_as_floats():
    fluid = Fluid(rho=850, beta=2_000_000_000)
    assert isinstance(fluid.rho, float) and fluid.rho == 850.0
    assert isinstance(fluid.beta, float)


def test_closed_bounds_include_their_ends_and_open_bounds_exclude_them():
    assert Fluid(re_cr=0.0).re_cr == 0.0  # [0, 1e4]
    assert HFGeometry(clk=1e-9).clk == 1e-9  # [0, 1e-9]
    assert HFGeometry(lap_s1=-1e-3).lap_s1 == -1e-3  # [-1e-3, 1e-3]
    with pytest.raises(ParameterError, match=r"fluid\.pvap = 0 Pa"):
        Fluid(pvap=0.0)  # (0, 1e6]
    with pytest.raises(ParameterError, match=r"supply\.psr_nom = 0 Pa"):
        Supply(psr_nom=0.0)


def test_error_message_reports_default_and_provenance():
    with pytest.raises(ParameterError) as exc:
        Jack(a1=-0.001)
    assert str(exc.value) == (
        "jack.a1 = -0.001 m^2 is out of range [1e-06, 1] m^2 (default 0.001, [default])")


@pytest.mark.parametrize("cls", DEFAULT_COMPONENTS, ids=lambda c: c.section)
def test_unknown_key_in_from_dict_names_the_key(cls):
    with pytest.raises(ParameterError) as exc:
        cls.from_dict({"not_a_param": 1.0})
    msg = str(exc.value)
    assert f"{cls.section}.not_a_param" in msg
    some_field = dataclasses.fields(cls)[0].name
    assert some_field in msg  # the known names are listed


@pytest.mark.parametrize("cls", DEFAULT_COMPONENTS, ids=lambda c: c.section)
def test_unknown_key_in_replace_names_the_key(cls):
    with pytest.raises(ParameterError, match=rf"{cls.section}\.typo"):
        cls().replace(typo=1.0)


def test_replace_validates_the_new_value():
    with pytest.raises(ParameterError, match=r"fluid\.rho = -1 kg/m\^3"):
        Fluid().replace(rho=-1.0)
    assert Fluid().replace(rho=900.0).rho == 900.0


def test_from_dict_validates_values():
    with pytest.raises(ParameterError, match=r"jack\.mass = nan kg"):
        Jack.from_dict({"mass": math.nan})


def test_spool_end_stop_must_not_be_inside_rated_travel():
    with pytest.raises(ParameterError) as exc:
        EHSV(xs_stop=4e-4)  # xs_max = 5e-4
    msg = str(exc.value)
    assert "ehsv.xs_stop = 0.0004 m" in msg and "ehsv.xs_max = 0.0005 m" in msg
    EHSV(xs_stop=5e-4)  # equal is allowed


def test_dynamic_friction_must_not_exceed_static():
    with pytest.raises(ParameterError) as exc:
        Jack(fdj=400.0)  # fsj = 300
    msg = str(exc.value)
    assert "jack.fdj = 400 N" in msg and "jack.fsj = 300 N" in msg
    Jack(fdj=300.0)  # equal is allowed


@pytest.mark.parametrize(("changes", "area"), [
    ({"v0": 5e-5}, "a1"),  # a1 * xj_max = 5e-5: chamber 1 empties at -xj_max
    ({"v0": 6e-5, "a2": 2e-3}, "a2"),
    ({"xj_max": 0.1}, "a1"),
])
def test_chamber_volume_must_stay_positive_over_the_stroke(changes, area):
    with pytest.raises(ParameterError) as exc:
        Jack(**changes)
    msg = str(exc.value)
    assert msg.startswith("jack.v0 = ") and " m^3" in msg and f"jack.{area}*jack.xj_max" in msg


def test_gains_from_xss_rejects_bad_saturation_displacement():
    for bad in (0.0, -1e-5, math.nan, math.inf):
        with pytest.raises(ParameterError, match=r"gains\.xss"):
            SimplifiedGains.from_xss(bad, 0.56)
    g = SimplifiedGains.from_xss(1e-5, 0.5)
    assert g.xss == pytest.approx(1e-5, rel=1e-15)
    assert g.gpq == pytest.approx(g.gp / 0.5, rel=1e-15)


def test_parameter_rows_cover_every_field_with_a_valid_tag():
    rows = parameter_rows()
    expected = [f"{cls.section}.{f.name}" for cls in DEFAULT_COMPONENTS
                for f in dataclasses.fields(cls)]
    assert [r["name"] for r in rows] == expected
    assert len(set(expected)) == len(expected)
    defaults = {f"{cls.section}.{k}": v for cls in DEFAULT_COMPONENTS
                for k, v in cls().as_dict().items()}
    for r in rows:
        assert r["tag"] in {f"[{t}]" for t in TAGS}
        assert r["unit"] and r["description"] and r["bounds"]
        assert r["value"] == defaults[r["name"]]


def test_parameter_rows_show_a_given_component_set():
    rows = parameter_rows((Numerics(dt=2e-5),))
    assert rows[0] == {"name": "numerics.dt", "value": 2e-5, "unit": "s", "bounds": "(0, 0.01]",
                       "tag": "[default]", "description": "solver step"}
    assert {r["name"] for r in rows} == {f"numerics.{f.name}"
                                        for f in dataclasses.fields(Numerics)}


@pytest.mark.parametrize("dt, record_dt, t_end, msgs", [
    (1e-5, 5e-5, 1.0, ()),
    (3e-5, 5e-5, 1.0, ("recorded every 2 steps, i.e. every 6e-05 s",
                       "last recorded sample is at t = 0.99996 s")),
    (7e-6, 7e-6, 1.0, ("ends after 142857 steps at t = 0.999999 s",)),
    (1e-5, 3e-5, 1.0, ("last recorded sample is at t = 0.99999 s",)),
])
def test_a_step_or_record_interval_that_does_not_divide_is_advised(dt, record_dt, t_end, msgs):
    # the bench takes round(t_end / dt) steps and records every round(record_dt / dt) of them
    adv = " | ".join(Numerics(dt=dt, record_dt=record_dt, t_end=t_end).advisories())
    for m in msgs:
        assert m in adv
    if not msgs:
        assert adv == ""


@pytest.mark.parametrize("where,value", [
    ("gains.psr_nom", 1e-200), ("gains.psr_nom", 5e-324), ("gains.gp", 1e-200),
    ("gains.gq", 5e-324), ("supply.psr_nom", 1e-200),
])
def test_a_value_the_models_cannot_run_is_outside_its_range(where, value):
    # found by benchmarks/range_probe.py: NaN rest pressures, a ZeroDivisionError, 1e13 Pa ports
    section, name = where.split(".")
    cls = {"gains": SimplifiedGains, "supply": Supply}[section]
    with pytest.raises(ParameterError, match=rf"{where} = .* is out of range"):
        cls(**{name: value})


def test_bar_typed_as_pascal_below_the_range_gets_a_unit_hint_for_the_gains_pressure_too():
    with pytest.raises(ParameterError, match=r"gains.psr_nom = 70 Pa .*did you mean 70 bar"):
        SimplifiedGains(psr_nom=70)


def test_range_probe_finds_no_silent_or_crashed_run_at_the_gains_range_ends():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "range_probe.py"
    spec = importlib.util.spec_from_file_location("range_probe", path)
    probe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(probe)
    assert probe.main(["--only", "gains"]) == 0


@pytest.mark.slow  # every model at both ends of every range (990 runs)
def test_range_probe_finds_no_silent_or_crashed_run_at_any_range_end(capsys):
    """The issue's "a probe over every parameter's range ends": every table, every model."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "range_probe.py"
    spec = importlib.util.spec_from_file_location("range_probe", path)
    probe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(probe)
    code = probe.main([])
    out = capsys.readouterr().out
    assert code == 0, out[-3000:]
    tally = out.strip().splitlines()[-1]
    assert tally.startswith("runs ") and " silent 0," in tally and tally.endswith("crashed 0")
    assert [t.__name__ for t in probe.TABLES] == ["Fluid", "Supply", "HFGeometry",
                                                  "SimplifiedGains", "EHSV", "Controller", "Jack"]
