"""Quantities with units: conversions against their definitions, wrong kinds refused by name,
bare numbers SI, unit mistakes of bare numbers warned, and pint never loaded at start-up."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from servovalve.params import EHSV, Jack, Numerics, ParameterError, Supply
from servovalve.units import (
    PLAUSIBLE,
    ImplausibleValueWarning,
    UnitError,
    check_plausible,
    parse_quantity,
)

# definitions (exact): 1 bar = 1e5 Pa, 1 L = 1e-3 m^3, 1 min = 60 s, 1 mm = 1e-3 m
BAR, LPM, MM = 1e5, 1e-3 / 60.0, 1e-3
finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


def rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-300)


@settings(deadline=None)  # the first example loads pint's registry
@given(finite)
def test_bar_round_trip(x):
    pa = parse_quantity(f"{x!r} bar", "Pa", "p")
    assert rel(pa, x * BAR) <= 1e-14 or pa == x * BAR
    assert rel(parse_quantity(f"{pa!r} Pa", "Pa", "p") / BAR, x) <= 1e-14 or x == 0


@settings(deadline=None)  # the first example loads pint's registry
@given(finite)
def test_litres_per_minute_round_trip(x):
    q = parse_quantity(f"{x!r} L/min", "m^3/s", "q")
    assert rel(q, x * LPM) <= 1e-14 or q == x * LPM
    # and back: m^3/s -> L/min through the same parser
    back = parse_quantity(f"{q!r} m^3/s", "m^3/s", "q") / LPM
    assert rel(back, x) <= 1e-13 or x == 0


@settings(deadline=None)  # the first example loads pint's registry
@given(finite)
def test_millimetre_round_trip(x):
    m = parse_quantity(f"{x!r} mm", "m", "x")
    assert rel(m, x * MM) <= 1e-14 or m == x * MM
    assert rel(parse_quantity(f"{m!r} m", "m", "x") / MM, x) <= 1e-14 or x == 0


@pytest.mark.parametrize(("text", "unit", "expected"), [
    ("210 bar", "Pa", 2.1e7),
    ("20 MPa", "Pa", 2e7),
    ("3000 psi", "Pa", 3000 * 6894.757293168361),   # 1 psi = 6894.757... Pa by definition
    ("5 L/min", "m^3/s", 5e-3 / 60),
    ("5 lpm", "m^3/s", 5e-3 / 60),
    ("-0.3 mm", "m", -3e-4),
    ("300 um", "m", 3e-4),
    ("10 us", "s", 1e-5),                           # exactly, not 9.999999999999999e-06
    ("0.35 s", "s", 0.35),
    ("350 ms", "s", 0.35),
    ("20 kg", "kg", 20.0),
    ("20000 g", "kg", 20.0),
    ("10 mA", "A", 0.01),
    ("80 %", "-", 0.8),
    ("1.5 GPa", "Pa", 1.5e9),
    ("12 cP", "Pa s", 0.012),                       # 1 cP = 1 mPa s
    ("1e-12 m^3/(s Pa)", "m^3/(s Pa)", 1e-12),
    ("2 cm^2", "m^2", 2e-4),
    ("1000 N s/m", "N s/m", 1000.0),
])
def test_common_quantities_convert_to_si(text, unit, expected):
    assert parse_quantity(text, unit, "x") == pytest.approx(expected, rel=1e-14)


def test_exact_decimal_results_are_exact():
    assert parse_quantity("10 us", "s", "dt") == 1e-5
    assert parse_quantity("50 us", "s", "dt") == 5e-5
    assert parse_quantity("210 bar", "Pa", "p") == 2.1e7


def test_a_frequency_in_hertz_counts_cycles_for_an_angular_frequency():
    # 500 Hz is 2π·500 rad/s; rpm carries its angle (1 rev = 2π rad)
    assert parse_quantity("500 Hz", "rad/s", "w") == pytest.approx(2 * math.pi * 500, rel=1e-14)
    assert parse_quantity("3141.59 rad/s", "rad/s", "w") == pytest.approx(3141.59, rel=1e-14)
    assert parse_quantity("60 rpm", "rad/s", "w") == pytest.approx(2 * math.pi, rel=1e-14)
    assert EHSV(w_tm="500 Hz").w_tm == pytest.approx(EHSV().w_tm, rel=1e-14)


@pytest.mark.parametrize("x", [2e7, 20, np.float32(1.5), np.int64(3), np.float64(2.5), "2e7",
                               " 20 "])
def test_bare_numbers_are_si_and_unchanged(x):
    expected = float(x.strip()) if isinstance(x, str) else float(x)
    got = parse_quantity(x, "Pa", "p")
    assert type(got) is float and got == expected


@pytest.mark.parametrize(("text", "unit", "fragments"), [
    ("5 L/min", "Pa", ["psr", "'5 L/min'", "a volume flow, not a pressure", "Pa", "bar"]),
    ("210 bar", "m^3/s", ["psr", "'210 bar'", "a pressure, not a volume flow", "m^3/s"]),
    ("20 kg", "s", ["psr", "'20 kg'", "a mass, not a time", "s"]),
    ("3 mm", "A", ["psr", "a length, not a current", "A"]),
])
def test_a_unit_of_the_wrong_kind_names_parameter_value_and_expected_unit(text, unit, fragments):
    with pytest.raises(UnitError) as exc:
        parse_quantity(text, unit, "psr")
    for f in fragments:
        assert f in str(exc.value)


@pytest.mark.parametrize(("text", "fragments"), [
    ("210 Mpa", ["unknown unit 'Mpa'", "did you mean 'MPa'"]),
    ("ten", ["'ten' is not a number"]),
    ("", ["empty"]),
    ("1 bar bar (", ["must be a number in Pa"]),
])
def test_unknown_units_and_non_quantities_are_named(text, fragments):
    with pytest.raises(UnitError) as exc:
        parse_quantity(text, "Pa", "supply.psr_nom")
    assert "supply.psr_nom" in str(exc.value)
    for f in fragments:
        assert f in str(exc.value)


@pytest.mark.parametrize("bad", [True, None, [1.0], {"a": 1}])
def test_non_numbers_are_refused(bad):
    with pytest.raises(UnitError, match="must be a number"):
        parse_quantity(bad, "Pa", "p")


def test_parameter_tables_take_quantities_and_keep_their_range_checks():
    assert Jack(mass="20 kg").mass == 20.0
    assert Supply(psr_nom="210 bar").psr_nom == 2.1e7
    assert Numerics(dt="10 us").dt == 1e-5
    assert EHSV(imax="10 mA").imax == pytest.approx(0.01)
    with pytest.raises(ParameterError, match=r"supply\.psr_nom = 2e\+10 Pa is out of range"):
        Supply(psr_nom="200 kbar")
    with pytest.raises(UnitError, match=r"supply\.psr_nom = '5 L/min' is a volume flow"):
        Supply(psr_nom="5 L/min")


def test_out_of_range_bare_number_suggests_the_unit_that_fits():
    with pytest.raises(ParameterError, match=r"did you mean 20 mA = 0\.02 A\?"):
        EHSV(imax=20)
    with pytest.raises(ParameterError, match=r"did you mean 10 ms = 0\.01 s or 10 us = 1e-05 s\?"):
        Numerics(dt=10)


# ---- plausibility of bare numbers -----------------------------------------------------------


def test_supply_pressure_typed_in_bar_is_named():
    msg = check_plausible("psr", 210.0, "--psr")
    assert msg.startswith("--psr 210: 210 Pa is implausible for a supply pressure")
    assert "did you mean 210 bar = 2.1e+07 Pa" in msg


@pytest.mark.parametrize(("key", "value", "hint"), [
    ("qj", 5.0, "5 L/min = 8.33333e-05 m^3/s"),
    ("xs", -0.3, "-0.3 mm = -0.0003 m"),
    ("profiles.com", 20.0, "20 mm = 0.02 m"),
    ("jack.mass", 20000.0, "20000 g = 20 kg"),
    ("ehsv.imax", 0.2 * 1e3, None),  # 200 A: out of the table anyway; hint may be mA
    ("fluid.beta", 1500.0, "1500 MPa = 1.5e+09 Pa"),
])
def test_implausible_bare_numbers_name_the_likely_unit(key, value, hint):
    msg = check_plausible(key, value, key)
    assert msg is not None and "implausible" in msg and PLAUSIBLE[key].what in msg
    if hint:
        assert hint in msg


@pytest.mark.parametrize(("key", "value"), [
    ("psr", 2e7), ("psr", 0.0), ("psr", -5.0), ("qj", 1e-4), ("qj", -1e-4), ("xs", 3e-4),
    ("jack.mass", 10.0), ("unknown.key", 1e30),
])
def test_plausible_values_and_zero_do_not_warn(key, value):
    assert check_plausible(key, value, key) is None


def test_warning_only_for_bare_numbers_never_for_explicit_units():
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        assert parse_quantity("210 Pa", "Pa", "--psr", check="psr") == 210.0
        assert parse_quantity(2e7, "Pa", "--psr", check="psr") == 2e7
    assert not rec
    with pytest.warns(ImplausibleValueWarning, match=r"did you mean 210 bar"):
        parse_quantity(210, "Pa", "--psr", check="psr")
    with pytest.warns(ImplausibleValueWarning, match=r"did you mean 210 bar"):
        parse_quantity("210", "Pa", "--psr", check="psr")


# ---- start-up cost ---------------------------------------------------------------------------


def _modules_after(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys\n"
                          "print(' '.join(sorted(sys.modules)))"],
                         capture_output=True, text=True, check=True).stdout
    return set(out.split())


def test_pint_is_not_imported_at_start_up_nor_for_bare_numbers():
    mods = _modules_after("import servovalve, servovalve.cli, servovalve.units\n"
                          "from servovalve.bench import default_scenario\n"
                          "sc = default_scenario().updated(jack={'mass': '20'})\n"
                          "servovalve.units.parse_quantity('2e7', 'Pa', 'p')")
    assert "pint" not in mods


def test_pint_is_imported_when_a_unit_is_written():
    mods = _modules_after("import servovalve.units as u\nu.parse_quantity('2 bar', 'Pa', 'p')")
    assert "pint" in mods


@pytest.mark.parametrize("key", ["supply.psr_nom", "gains.psr_nom", "supply.pr"])
def test_every_bench_pressure_gets_a_unit_hint_for_bar_typed_as_pa(key):
    from servovalve.bench.scenario import warn_implausible

    sec, name = key.split(".")
    with pytest.warns(ImplausibleValueWarning, match=rf"{key} 200: .*did you mean 200 bar"):
        warn_implausible({sec: {name: 200}})
