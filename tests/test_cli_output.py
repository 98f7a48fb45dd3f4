"""Output folders, solver status, honest rates, progress and notices of the bench commands
(simulate, compare, demo) and the study's Ctrl-C hint."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from servovalve import io as sio
from servovalve.bench.result import Result
from servovalve.cli import main
from servovalve.compare import Comparison, run_status

SHORT = ("[scenario]\nname = 'short'\n[numerics]\nt_end = 0.02\n"
         "[profiles.com]\ninitial = 0.0\nsteps = [[0.005, 0.01]]\n")


@pytest.fixture
def short(tmp_path):
    p = tmp_path / "short.toml"
    p.write_text(SHORT)
    return p


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=True)


def clean_error(r, *fragments):
    assert r.exit_code == 1, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    assert "Traceback" not in r.output
    for f in fragments:
        assert f in r.output, f"{f!r} not in {r.output!r}"


# --------------------------------------------------------------------------------------------
# Output folders
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("command", ["simulate", "compare", "demo"])
def test_a_non_empty_folder_is_refused_without_force_and_left_alone(tmp_path, short, command):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    extra = [] if command == "demo" else ["--scenario", short]
    r = invoke(command, *extra, "--out", out)
    clean_error(r, f"output folder {str(out)!r} is not empty", "notes.txt", "--force")
    assert [p.name for p in out.iterdir()] == ["notes.txt"]


def _previous_output(out, names):
    """A folder as a previous run left it: its files and its run record."""
    rec = sio.OutputFolder.open(out, "compare")
    for n in names:
        (out / n).write_text("old")
    rec.add(*(out / n for n in names))
    rec.finish()


def test_force_removes_only_a_previous_runs_files(tmp_path):
    out = tmp_path / "o"
    _previous_output(out, ["c5.csv", "overlay.png", "comparison.md"])
    (out / ".c5q.csv.abcd1234.tmp.csv").write_text("left by a killed atomic write")
    folder = sio.OutputFolder.open(out, "simulate", force=True)
    assert sorted(p.name for p in out.iterdir()) == [sio.RUN_RECORD]
    rec = json.loads((out / sio.RUN_RECORD).read_text())
    assert rec == {"tool": "servovalve", "command": "simulate", "version": rec["version"],
                   "complete": False, "files": [], "status": {}}
    folder.add(out / "c5q.csv", status={"C5q": {"status": "ok", "t_fail": float("nan")}})
    folder.finish()
    rec = json.loads((out / sio.RUN_RECORD).read_text())
    assert rec["complete"] and rec["files"] == ["c5q.csv"]
    assert rec["status"]["C5q"] == {"status": "ok", "t_fail": None}


@pytest.mark.parametrize("foreign", ["thesis.docx", "sub/"])
def test_force_refuses_a_folder_holding_anything_else_and_removes_nothing(tmp_path, foreign):
    out = tmp_path / "o"
    _previous_output(out, ["c5.csv"])
    if foreign.endswith("/"):
        (out / foreign).mkdir()
    else:
        (out / foreign).write_text("precious")
    before = sorted(p.name for p in out.iterdir())
    with pytest.raises(sio.OutputFolderError, match="holds files servovalve did not write"):
        sio.OutputFolder.open(out, "demo", force=True)
    assert sorted(p.name for p in out.iterdir()) == before


def test_a_damaged_record_cannot_point_outside_the_folder(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    (out / sio.RUN_RECORD).write_text(json.dumps(
        {"tool": "servovalve", "files": ["../victim.txt", str(victim), "x/../../victim.txt"]}))
    sio.OutputFolder.open(out, "simulate", force=True)
    assert victim.read_text() == "keep"


def test_a_folder_from_an_older_version_without_record_is_recognised_by_its_names(tmp_path):
    out = tmp_path / "demo"
    out.mkdir()
    for n in ("index.md", "characteristic.png", "hf.csv", "c5q_p12_transient.png"):
        (out / n).write_text("old")
    sio.OutputFolder.open(out, "demo", force=True)
    assert [p.name for p in out.iterdir()] == [sio.RUN_RECORD]


def test_an_unwritable_folder_is_named_not_a_temporary_file(tmp_path, monkeypatch):
    out = tmp_path / "ro"
    out.mkdir()

    def refuse(*args, dir=None, **kwargs):
        raise PermissionError(13, "Permission denied", os.path.join(dir, ".x.q1w2e3.tmp"))

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    with pytest.raises(sio.OutputFolderError) as e:
        sio.OutputFolder.open(out, "simulate")
    assert str(e.value) == f"cannot write in output folder {str(out)!r}: Permission denied"
    with pytest.raises(OSError) as e:
        sio.atomic_write(out / "c5q.csv", "t_s\n")
    assert str(out) in str(e.value) and "c5q.csv" in str(e.value) and ".tmp" not in str(e.value)


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0,
                    reason="needs a user whom file permissions apply to")
def test_a_read_only_folder_is_a_clean_cli_error_naming_it(tmp_path, short):
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o555)
    try:
        r = invoke("simulate", "--scenario", short, "--out", out)
    finally:
        out.chmod(0o755)
    clean_error(r, f"cannot write in output folder {str(out)!r}")


def test_simulate_twice_the_folder_holds_only_the_last_runs_files(tmp_path, short):
    out = tmp_path / "o"
    r = invoke("simulate", "-m", "linear,C5", "--scenario", short, "--parquet", "--out", out)
    assert r.exit_code == 0, r.output
    assert "linear: status ok;" in r.output and "C5: status ok;" in r.output
    assert (out / "c5.parquet").exists()
    clean_error(invoke("simulate", "-m", "linear", "--scenario", short, "--out", out),
                "is not empty")
    r = invoke("simulate", "-m", "linear", "--scenario", short, "--no-plot", "--force",
               "--out", out)
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.iterdir()) == [sio.RUN_RECORD, "linear.csv"]
    rec = json.loads((out / sio.RUN_RECORD).read_text())
    assert rec["complete"] and rec["files"] == ["linear.csv"]
    assert rec["status"]["linear"]["status"] == "ok"


# --------------------------------------------------------------------------------------------
# Solver status and honest rates
# --------------------------------------------------------------------------------------------


def _result(name, p12, n_unconverged=0, residual=0.0):
    t = np.linspace(0.0, 0.01, p12.size)
    sig = {"t": t, "Com": np.zeros_like(t), "FR": np.zeros_like(t), "PSR": np.full_like(t, 2e7),
           "XS": np.zeros_like(t), "XJ": np.zeros_like(t), "DXJ": np.zeros_like(t), "P12": p12}
    res = Result(name, "synthetic", sig, 1e-5, 1000, 1e-3)
    res.status = {"status": "ok", "t_fail": float("nan"), "n_unconverged": n_unconverged,
                  "worst_residual": residual, "scheme": "newton"}
    return res


def test_run_status_reports_unconverged_steps_as_not_ok():
    assert run_status(_result("HF", np.zeros(11))) == (True, "ok")
    ok, text = run_status(_result("HF", np.zeros(11), 12, 3.1e3))
    assert not ok and text == "12 of 1000 steps unconverged (worst residual 3.1e+03 Pa)"


def test_comparison_table_has_a_status_column_and_never_calls_a_bad_run_good():
    from servovalve.bench import default_scenario

    ref = _result("HF", np.linspace(0, 1e6, 11), 5, 40.0)
    cmp = Comparison({"C5q": _result("C5q", np.linspace(0, 1e6, 11)), "HF": ref}, "HF",
                     "analytic", default_scenario())
    tab = cmp.table().set_index("model")
    assert tab.loc["C5q", "status"] == "ok"
    assert tab.loc["HF", "status"].startswith("5 of 1000 steps unconverged")
    assert tab.loc["HF", "n_unconverged"] == 5 and tab.loc["HF", "worst_residual_pa"] == 40.0
    md = cmp.to_markdown()
    assert "| status |" in md and "**NOT OK**: 5 of 1000 steps unconverged" in md
    assert "The reference HF itself is not converged" in md


def test_simulate_prints_the_status_and_rates_without_compilation(tmp_path, short,
                                                                   monkeypatch):
    import servovalve.bench as bench

    real = bench.simulate

    def slow_and_unconverged(*args, **kwargs):
        time.sleep(1.0)  # stands for a cold compilation: it must not enter the rate
        res = real(*args, **kwargs)
        res.status = dict(res.status, n_unconverged=7, worst_residual=2.5e3)
        return res

    monkeypatch.setattr(bench, "simulate", slow_and_unconverged)
    r = invoke("simulate", "-m", "linear", "--scenario", short, "--no-plot", "--out",
               tmp_path / "o")
    assert r.exit_code == 0, r.output
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("linear:"))
    assert "status 7 of 2000 steps unconverged (worst residual 2.5e+03 Pa)" in line
    wall_ms = float(line.split(" steps in ")[1].split(" ms")[0])
    rate = float(line.split(" ms (")[1].split(" steps/s")[0])
    assert wall_ms < 500  # the compiled loop only, not the 1 s before it
    assert rate > 2000 / 0.5  # a rate over the whole call would be below 2000 steps/s
    setup = float(line.split("set-up and compilation ")[1].split(" s, excluded")[0])
    assert setup >= 1.0  # the time outside the loop is said, and said to be excluded
    assert "warning: linear: the run did not converge at every step" in r.stderr


def test_scheme_applies_to_hf_only(tmp_path, short):
    r = invoke("simulate", "-m", "C5q", "--scheme", "newton", "--scenario", short,
               "--out", tmp_path / "o")
    assert r.exit_code == 2 and "'newton' is a scheme of model HF only" in r.output
    assert "Traceback" not in r.output


# --------------------------------------------------------------------------------------------
# Compilation notice (a real cold cache) and progress
# --------------------------------------------------------------------------------------------


def test_a_cold_cache_is_announced_once_and_a_warm_one_is_silent(tmp_path, short):
    # without the compiled code the package ships (it would serve these kernels)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), SERVOVALVE_SHIPPED="0")
    cmd = [sys.executable, "-m", "servovalve", "simulate", "-m", "linear,C5", "--scenario",
           str(short), "--no-plot"]
    first = subprocess.run([*cmd, "--out", str(tmp_path / "a")], env=env, capture_output=True,
                           text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    notes = [ln for ln in first.stderr.splitlines() if ln.startswith("note: compiling")]
    assert len(notes) == 1, first.stderr
    assert "1 simulation kernel for linear, C5" in notes[0] and "once" in notes[0]
    assert "set-up and compilation" in first.stdout  # the cold run says what it excluded
    second = subprocess.run([*cmd, "--out", str(tmp_path / "b")], env=env,
                            capture_output=True, text=True, timeout=600)
    assert second.returncode == 0, second.stderr
    assert "compiling" not in second.stderr


def test_compare_shows_progress_per_model_and_a_status_column(tmp_path, short):
    r = invoke("compare", "--models", "linear,C5q", "--scenario", short, "--no-plot",
               "--out", tmp_path / "c")
    assert r.exit_code == 0, r.output
    for i, name in enumerate(("linear", "C5q", "HF"), 1):
        assert f"[{i}/3] {name} ... ok (" in r.stderr
    tab = pd.read_csv(tmp_path / "c" / "comparison.csv")
    assert list(tab["status"]) == ["ok", "ok", "ok"]
    assert "| status |" in r.stdout


# --------------------------------------------------------------------------------------------
# Ctrl-C in a study
# --------------------------------------------------------------------------------------------


def test_ctrl_c_in_a_study_says_how_to_resume(tmp_path):
    from test_study_kill import LONG, cli

    f = tmp_path / "long.toml"
    f.write_text(LONG)
    out = tmp_path / "out"
    proc = subprocess.Popen(cli(f, out), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        deadline = time.monotonic() + 300
        while (time.monotonic() < deadline and proc.poll() is None
               and not list((out / "parts").glob("chunk-*.json"))):
            time.sleep(0.01)
        assert proc.poll() is None, "the study ended before the test could interrupt it"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and "Traceback" not in err  # 128 + SIGINT
    assert "interrupted: the chunks completed so far are kept in" in err
    assert f"servovalve study {f} --out {out} --resume" in err
