"""The ``servovalve`` command line: files written, tables printed, bad input reported cleanly."""

from __future__ import annotations

import csv
import io
import os
import shutil
import subprocess
import sys

import pandas as pd
import pytest
from click.testing import CliRunner

from servovalve.cli import main
from servovalve.params import parameter_rows
from servovalve.valves import model_names

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FAST = ["--xs", "-3e-4:3e-4:61"]


@pytest.fixture
def runner():
    return CliRunner()


def invoke(runner, *args):
    return runner.invoke(main, [str(a) for a in args], catch_exceptions=True)


def assert_clean_failure(result, *fragments):
    """Non-zero exit, a message naming the problem, and no traceback."""
    assert result.exit_code != 0
    # an uncaught exception would show up as result.exception other than SystemExit
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    text = result.output
    assert "Traceback" not in text
    for frag in fragments:
        assert frag in text, f"{frag!r} not in {text!r}"


def servovalve_cmd() -> list[str]:
    exe = shutil.which("servovalve", path=os.path.dirname(sys.executable))
    return [exe] if exe else [sys.executable, "-m", "servovalve.cli"]


# --------------------------------------------------------------------------------------------
# characteristic
# --------------------------------------------------------------------------------------------


def test_characteristic_single_model_writes_csv_and_png(runner, tmp_path):
    out = tmp_path / "c5"
    r = invoke(runner, "characteristic", "--model", "c5", *FAST, "--out", out)
    assert r.exit_code == 0, r.output
    frame = pd.read_csv(out / "characteristic.csv")
    assert list(frame.columns) == ["model", "xs_m", "qj_m3s", "p12_pa"]
    assert set(frame["model"]) == {"C5"}
    assert len(frame) == 5 * 61
    assert sorted(frame["qj_m3s"].unique()) == [-1e-4, -5e-5, 0.0, 5e-5, 1e-4]
    assert (out / "characteristic.png").read_bytes()[:8] == PNG_MAGIC
    for name in ("characteristic.csv", "characteristic.png"):
        assert str(out / name) in r.output


def test_characteristic_options_reach_the_map(runner, tmp_path):
    r = invoke(runner, "characteristic", "-m", "C2,C5q", "--qj", "0,2e-5", "--xs",
               "-1e-4,0,1e-4", "--psr", "1e7", "--clk", "1e-13", "--no-plot", "--out", tmp_path)
    assert r.exit_code == 0, r.output
    frame = pd.read_csv(tmp_path / "characteristic.csv")
    assert list(frame["model"].unique()) == ["C2", "C5q"]
    assert len(frame) == 2 * 2 * 3
    c2 = frame[frame["model"] == "C2"]["p12_pa"].abs()
    assert c2.max() == pytest.approx(1e7, rel=1e-15)  # saturates at the given PSR
    assert frame[frame["model"] == "C5q"]["p12_pa"].abs().max() > 1e7  # water hammer
    assert not (tmp_path / "characteristic.png").exists()


def test_characteristic_qj_range_gives_that_many_curves(runner, tmp_path):
    r = invoke(runner, "characteristic", "-m", "A", "--qj", "-1e-4:1e-4:3", *FAST,
               "--no-plot", "--out", tmp_path)
    assert r.exit_code == 0, r.output
    assert pd.read_csv(tmp_path / "characteristic.csv")["qj_m3s"].nunique() == 3


def test_characteristic_all_models_in_a_real_process(tmp_path):
    """The installed entry point, default grid (paper §4.1), every registry model."""
    out = tmp_path / "all"
    proc = subprocess.run([*servovalve_cmd(), "characteristic", "--model", "all", "--out",
                           str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    frame = pd.read_csv(out / "characteristic.csv")
    assert list(frame.columns) == ["model", "xs_m", "qj_m3s", "p12_pa"]
    assert list(frame["model"].unique()) == model_names()
    assert len(frame) == len(model_names()) * 5 * 601
    assert frame["p12_pa"].notna().all()
    png = (out / "characteristic.png").read_bytes()
    assert png[:8] == PNG_MAGIC and len(png) > 10_000
    assert "characteristic.csv" in proc.stdout and "characteristic.png" in proc.stdout
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporaries left


def test_bad_input_in_a_real_process_has_no_traceback(tmp_path):
    proc = subprocess.run([*servovalve_cmd(), "characteristic", "--model", "C4", "--out",
                           str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr and "--model" in proc.stderr
    assert "unknown valve model" in proc.stderr


@pytest.mark.parametrize(("args", "fragments"), [
    (["--model", "C4"], ["--model", "unknown valve model", "C5q"]),
    (["--model", ","], ["--model", "no model"]),
    (["--psr", "abc"], ["--psr", "'abc' is not a number"]),
    (["--psr", "-1"], ["--psr", "out of range"]),
    (["--psr", "0"], ["--psr", "out of range"]),
    (["--psr", "inf"], ["--psr", "out of range"]),
    (["--psr", "nan"], ["--psr", "out of range"]),
    (["--xs", "1e-4:-1e-4:11"], ["--xs", "START must be less than STOP"]),
    (["--xs", "0:1e-4:x"], ["--xs", "is not an integer"]),
    (["--xs", "0:1e-4:1"], ["--xs", "N must be"]),
    (["--xs", "0:1e-4"], ["--xs", "START:STOP:N"]),
    (["--xs", "0,abc"], ["--xs", "'abc' is not a number"]),
    (["--xs", "0,nan"], ["--xs", "finite"]),
    (["--qj", "1e-4,,x"], ["--qj", "'x' is not a number"]),
    (["--qj", ""], ["--qj", "expected comma-separated numbers"]),
    (["--clk", "oops"], ["--clk", "not a number"]),
])
def test_characteristic_bad_option_names_the_option(runner, tmp_path, args, fragments):
    r = invoke(runner, "characteristic", *args, "--out", tmp_path / "x")
    assert_clean_failure(r, *fragments)
    assert not (tmp_path / "x" / "characteristic.csv").exists()


@pytest.mark.parametrize("clk", ["-1e-12", "1"])
def test_parameter_error_from_the_library_is_a_clean_error(runner, tmp_path, clk):
    r = invoke(runner, "characteristic", "-m", "C5", "--clk", clk, "--out", tmp_path)
    assert_clean_failure(r, "Error:", "hf.clk", "m^3/(s Pa)", "[0, 1e-09]")
    assert r.exit_code == 1


def test_unwritable_output_directory_is_a_clean_error(runner, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    r = invoke(runner, "characteristic", "-m", "C5", *FAST, "--out", blocker / "sub")
    assert_clean_failure(r, "Error:", "cannot create output directory")


# --------------------------------------------------------------------------------------------
# params and models
# --------------------------------------------------------------------------------------------


def test_params_prints_every_parameter(runner):
    r = invoke(runner, "params")
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert lines[0].split() == ["name", "value", "unit", "bounds", "tag", "description"]
    for row in parameter_rows():
        line = next(ln for ln in lines if ln.startswith(row["name"] + " "))
        assert row["tag"] in line and row["unit"] in line and row["description"] in line
    assert len(lines) == 2 + len(parameter_rows())


def test_params_text_table_is_aligned(runner):
    lines = invoke(runner, "params").output.splitlines()
    col = lines[0].index("value")
    assert all(ln[col - 2:col] == "  " for ln in lines[2:])


def test_params_csv_and_markdown(runner):
    rows = list(csv.DictReader(io.StringIO(invoke(runner, "params", "--format", "csv").output)))
    assert [r["name"] for r in rows] == [r["name"] for r in parameter_rows()]
    assert rows[0]["value"] == "850" and rows[0]["unit"] == "kg/m^3"
    md = invoke(runner, "params", "--format", "md").output.splitlines()
    assert md[0].startswith("| name | value |") and md[1].startswith("|---|")
    assert len(md) == 2 + len(parameter_rows())


def test_params_bad_format_is_a_clean_error(runner):
    assert_clean_failure(invoke(runner, "params", "--format", "xml"), "--format")


def test_models_lists_the_registry(runner):
    r = invoke(runner, "models")
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert lines[0].split() == ["name", "formulation", "equation", "description"]
    assert [ln.split()[0] for ln in lines[2:]] == model_names()
    assert "Eq. 7-8" in r.output and "flow" in r.output


def test_help_lists_the_commands(runner):
    r = invoke(runner, "--help")
    assert r.exit_code == 0
    for cmd in ("characteristic", "params", "models"):
        assert cmd in r.output
