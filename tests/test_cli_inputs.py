"""The command line as a new user types it: units, unit mistakes, half-written scenario files,
typos in profiles, bounds taken from the parameter tables — clear messages, never a traceback."""

from __future__ import annotations

import subprocess
import sys

import pandas as pd
import pytest
from click.testing import CliRunner

from servovalve.cli import main


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=True)


def clean_failure(r, *fragments, code=None):
    assert r.exit_code != 0 and (code is None or r.exit_code == code)
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    assert "Traceback" not in r.output
    for f in fragments:
        assert f in r.output, f"{f!r} not in {r.output!r}"


def char_csv(tmp_path, name, *args):
    out = tmp_path / name
    r = run("characteristic", "-m", "C5", "--no-plot", "--out", out, *args)
    assert r.exit_code == 0, r.output
    return pd.read_csv(out / "characteristic.csv"), r


# ---- characteristic: units and unit mistakes --------------------------------------------------


def test_quantities_with_units_give_the_same_map_as_si(tmp_path):
    si, _ = char_csv(tmp_path, "si", "--psr", "2.1e7", "--xs", "-3e-4:3e-4:61",
                     "--qj", "-1e-4,0,1e-4")
    units, r = char_csv(tmp_path, "u", "--psr", "210 bar", "--xs", "-0.3:0.3:61 mm",
                        "--qj", "-6,0,6 L/min")
    assert "warning" not in r.output
    # the converted grid can differ from the SI one in the last bit, and P12 near zero is a
    # difference of terms of the order of PSR: compare to 1e-12 relative or 1e-6 Pa
    pd.testing.assert_frame_equal(si, units, rtol=1e-12, atol=1e-6)
    per_item, _ = char_csv(tmp_path, "p", "--psr", "21 MPa", "--xs", "-0.3 mm:0.3 mm:61",
                           "--qj", "-6 L/min,0 L/min,6 L/min")
    pd.testing.assert_frame_equal(si, per_item, rtol=1e-12, atol=1e-6)


@pytest.mark.parametrize(("args", "fragments"), [
    (["--psr", "210"], ["warning: --psr 210: 210 Pa is implausible for a supply pressure",
                        "did you mean 210 bar = 2.1e+07 Pa"]),
    (["--qj", "-5,5"], ["warning: --qj", "implausible for a regulated flow", "L/min"]),
    (["--xs", "-0.3:0.3:11"], ["warning: --xs -0.3:", "spool displacement", "-0.3 mm"]),
])
def test_bare_numbers_in_the_wrong_unit_warn_on_stderr_and_run(tmp_path, args, fragments):
    r = CliRunner().invoke(main, ["characteristic", "-m", "C5", "--no-plot", "--out",
                                  str(tmp_path), *args])
    assert r.exit_code == 0, r.output
    for f in fragments:
        assert f in r.stderr, r.stderr
    assert "warnings.warn" not in r.stderr and "ImplausibleValueWarning" not in r.stderr


@pytest.mark.parametrize(("args", "fragments"), [
    (["--psr", "5 L/min"], ["--psr", "'5 L/min' is a volume flow, not a pressure", "Pa"]),
    (["--psr", "210 Mpa"], ["--psr", "unknown unit 'Mpa'", "did you mean 'MPa'"]),
    (["--psr", "-5"], ["--psr", "[100, 1e+09] Pa", "supply.psr_nom"]),
    (["--xs", "-3e-4,,3e-4"], ["--xs", "item 2 of 3 is empty"]),
    (["--xs", "-3e-4,3e-4,"], ["--xs", "item 3 of 3 is empty"]),
    (["--xs", "-0.3:0.3:61 bar"], ["--xs", "a pressure, not a length"]),
    (["--xs", "-0.3 mm:0.3:61 mm"], ["--xs", "give the unit once"]),
    (["--qj", "1e-4,,x"], ["--qj", "item 2 of 3 is empty", "'x' is not a number"]),
])
def test_bad_quantities_are_named(tmp_path, args, fragments):
    r = run("characteristic", "-m", "C5", "--no-plot", "--out", tmp_path, *args)
    clean_failure(r, *fragments, code=2)


# ---- simulate: bounds from the table, --set, scenario files -----------------------------------


def test_dt_bounds_are_the_parameter_tables(tmp_path):
    r = run("simulate", "--dt", "-1e-5", "--out", tmp_path)
    clean_failure(r, "--dt", "-1e-05 s is out of range (0, 0.01] s", "numerics.dt", code=2)
    r = run("simulate", "--dt", "10", "--out", tmp_path)
    clean_failure(r, "(0, 0.01] s", "did you mean 10 ms = 0.01 s or 10 us = 1e-05 s?")
    r = run("simulate", "--record-dt", "2", "--out", tmp_path)
    clean_failure(r, "(0, 1] s", "numerics.record_dt")


def _short(tmp_path, body: str, name="s.toml"):
    p = tmp_path / name
    p.write_text(body)
    return p


def test_half_written_scenario_file_is_the_papers_run_with_its_change(tmp_path):
    heavy = _short(tmp_path, "[jack]\nmass = 20.0\n[numerics]\nt_end = 0.3\n")
    r = run("simulate", "--scenario", heavy, "--no-plot", "--out", tmp_path / "file")
    assert r.exit_code == 0, r.output
    r = run("simulate", "--set", "jack.mass=20 kg", "--set", "numerics.t_end=300 ms",
            "--no-plot", "--out", tmp_path / "set")
    assert r.exit_code == 0, r.output
    r = run("simulate", "--set", "numerics.t_end=0.3", "--no-plot", "--out", tmp_path / "ref")
    assert r.exit_code == 0, r.output
    a = pd.read_csv(tmp_path / "file" / "c5q.csv")
    b = pd.read_csv(tmp_path / "set" / "c5q.csv")
    ref = pd.read_csv(tmp_path / "ref" / "c5q.csv")
    pd.testing.assert_frame_equal(a, b)
    # the paper's inputs are there: command steps, 4000 N load at 0.2 s, PSR 20 MPa
    assert a["com_m"].max() == 0.04 and a["fr_n"].iloc[-1] == 4000.0
    assert a["psr_pa"].iloc[0] == 20e6
    # and the heavier mass changed the response (it is not the paper's 10 kg run)
    assert (a["xj_m"] - ref["xj_m"]).abs().max() > 1e-6


@pytest.mark.parametrize(("body", "fragments"), [
    ("[profiles.com]\ninitial = 0.0\nsteps = [0.5, 0.01]\n",
     ["profiles.com: steps[0] = 0.5 must be a [time, value] pair", "steps = [[0.5, 0.01]]"]),
    ('[profiles.com]\ninitial = "x"\n', ['profiles.com: initial = "x"', "must be a number"]),
    ("[profiles.fr]\nt = [-0.1, 1.0]\nv = [0.0, 1.0]\n", ["profiles.fr: t[0] = -0.1 s"]),
    ("[profiles.com]\nsteps = [[0.5, 0.01]]\n", ["steps given without initial"]),
    ("[profiles.com]\ninitial = 0\nstep = [[0.5, 0.01]]\n", ["profiles.com.step"]),
    ("[profiles]\ncom = [0.5, 0.01]\n", ["profiles.com = [0.5, 0.01] must be a number or"]),
    ('[jack]\nmass = "20 L"\n', ["jack.mass = '20 L' is a volume, not a mass"]),
    ("[ehsv]\nw_sp = 4000.0\n", ["unstable", "w_sp < 2·zeta_tm·w_tm", "3769.91 rad/s"]),
    ("[numerics]\ndt = 5e-324\n", ["numerics", "above the limit"]),
    ("[numerics]\nt_end = 1e-6\n", ["numerics.t_end = 1e-06 s", "shorter than one solver"]),
    ("[numerics]\nrecord_dt = 1.0\nt_end = 0.5\n", ["numerics.record_dt = 1 s: exceeds"]),
    ('[scenario]\nbase = "default"\n', ["scenario.base = 'default'"]),
])
def test_mistakes_in_a_scenario_file_are_clean_errors(tmp_path, body, fragments):
    p = _short(tmp_path, body)
    r = run("simulate", "--scenario", p, "--no-plot", "--out", tmp_path / "o")
    clean_failure(r, str(p), *fragments, code=1)
    assert not (tmp_path / "o" / "c5q.csv").exists()


@pytest.mark.parametrize(("sets", "fragments"), [
    (["jack=2"], ["expected SECTION.KEY=VALUE"]),
    (["jack.mas=2"], ["unknown parameter(s) jack.mas"]),
    (["supply.psr_nom=5 L/min"], ["supply.psr_nom = '5 L/min' is a volume flow"]),
    (["profiles.fr=1e300"], ["profiles.fr", "[-1e+08, 1e+08] N"]),
    (["ehsv.w_sp=700 Hz"], ["unstable", "4398.23 rad/s"]),
])
def test_set_errors_are_named(tmp_path, sets, fragments):
    args = [a for s in sets for a in ("--set", s)]
    clean_failure(run("simulate", *args, "--no-plot", "--out", tmp_path), *fragments)


def test_set_switches_and_advisories(tmp_path):
    r = CliRunner().invoke(main, ["simulate", "--set", "numerics.t_end=0.01", "--set",
                                  "numerics.cavitation=false", "--record-dt", "1 us",
                                  "--no-plot", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    assert "warning: numerics.record_dt = 1e-06 s is below numerics.dt" in r.stderr
    assert len(pd.read_csv(tmp_path / "c5q.csv")) == 1001  # every step recorded


def test_a_real_process_prints_one_warning_line_and_no_python_warning_format(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "servovalve", "characteristic", "-m", "C5",
                           "--psr", "210", "--xs", "-3e-4:3e-4:11", "--no-plot", "--out",
                           str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("warning: --psr 210:"), proc.stderr


def test_a_coarser_dt_alone_records_every_step_without_a_warning(tmp_path):
    r = CliRunner().invoke(main, ["simulate", "--dt", "1e-4", "--set", "numerics.t_end=0.01",
                                  "--no-plot", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    assert "warning" not in r.stderr
    assert len(pd.read_csv(tmp_path / "c5q.csv")) == 101
