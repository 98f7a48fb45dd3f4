"""CLI of the bench: simulate, compare, demo — files, columns, and clean errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pandas as pd
import pytest
from click.testing import CliRunner

from servovalve.bench.result import CSV_COLUMNS
from servovalve.cli import main
from servovalve.valves import model_names

PNG = b"\x89PNG\r\n\x1a\n"


def _short_scenario(tmp_path, t_end=0.05):
    p = tmp_path / "short.toml"
    p.write_text(f"[scenario]\nname = 'short'\n[numerics]\nt_end = {t_end}\n"
                 "[profiles.com]\ninitial = 0.0\nsteps = [[0.01, 0.01]]\n")
    return p


def test_simulate_writes_the_paper_csv_and_figures(tmp_path):
    sc = _short_scenario(tmp_path)
    r = CliRunner().invoke(main, ["simulate", "--model", "hf", "--scenario", str(sc),
                                  "--dt", "2e-5", "--record-dt", "1e-4", "--parquet",
                                  "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    df = pd.read_csv(tmp_path / "o" / "hf.csv")
    assert tuple(df.columns) == CSV_COLUMNS
    assert df["t_s"].iloc[-1] == pytest.approx(0.05)
    assert df["t_s"].diff().iloc[1] == pytest.approx(1e-4)
    assert df["xj_m"].iloc[-1] > 5e-3  # the jack follows the 10 mm command
    assert (tmp_path / "o" / "hf.parquet").stat().st_size > 0
    for f in ("hf.png", "hf_p12_transient.png"):
        assert (tmp_path / "o" / f).read_bytes()[:8] == PNG
    assert "steps/s" in r.output and "HF: status ok;" in r.output


def test_compare_writes_table_for_every_model(tmp_path):
    sc = _short_scenario(tmp_path)
    r = CliRunner().invoke(main, ["compare", "--scenario", str(sc), "--no-plot",
                                  "--out", str(tmp_path / "c")])
    assert r.exit_code == 0, r.output
    tab = pd.read_csv(tmp_path / "c" / "comparison.csv")
    assert list(tab["model"]) == model_names()
    assert {"rms_XJ", "max_XJ", "rms_DXJ", "max_DXJ", "rms_P12", "max_P12", "wall_time_s",
            "steps_per_s", "real_time_factor", "status", "n_unconverged",
            "worst_residual_pa"} <= set(tab.columns)
    assert set(tab["status"]) == {"ok"}
    for i, name in enumerate(model_names(), 1):  # progress, one line per model, on stderr
        assert f"[{i}/{len(model_names())}] {name} ... ok" in r.stderr
    ref = tab.set_index("model").loc["HF"]
    assert ref["rms_XJ"] == 0.0 and ref["max_P12"] == 0.0
    md = (tmp_path / "c" / "comparison.md").read_text()
    assert "| C5q |" in md and "HF (ref)" in md


@pytest.mark.parametrize("args, message", [
    (["simulate", "--model", "C9"], "unknown valve model 'C9'"),
    (["simulate", "--dt", "-1"], "--dt"),
    (["compare", "--reference", "nope"], "unknown valve model 'nope'"),
    (["simulate", "--scenario", "missing.toml"], "does not exist"),
])
def test_bench_commands_reject_bad_input_cleanly(tmp_path, args, message):
    r = CliRunner().invoke(main, [*args, "--out", str(tmp_path)])
    assert r.exit_code != 0
    assert message in r.output
    assert "Traceback" not in r.output


def test_bad_scenario_key_is_reported_without_traceback(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[jack]\nmas = 1.0\n")
    r = CliRunner().invoke(main, ["simulate", "--scenario", str(p), "--out", str(tmp_path)])
    assert r.exit_code == 1 and "jack.mas" in r.output and "Traceback" not in r.output


def test_demo_writes_index_table_and_every_figure(tmp_path):
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "servovalve", "demo", "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    index = (out / "index.md").read_text()
    for name in model_names():
        assert f"| {name}" in index
        assert (out / f"{name.lower()}.png").read_bytes()[:8] == PNG
        assert f"({name.lower()}.png)" in index
    for f in ("characteristic.png", "overlay.png", "p12_transient.png"):
        assert (out / f).read_bytes()[:8] == PNG and f"({f})" in index
    assert len(pd.read_csv(out / "comparison.csv")) == len(model_names())
    assert "| status |" in index
    rec = json.loads((out / ".servovalve-run.json").read_text())
    assert rec["command"] == "demo" and rec["complete"] is True
    assert sorted(rec["files"]) == sorted(p.name for p in out.iterdir()
                                          if p.name != ".servovalve-run.json")
    assert {s["status"] for s in rec["status"].values()} == {"ok"}
    again = subprocess.run([sys.executable, "-m", "servovalve", "demo", "--out", str(out)],
                           capture_output=True, text=True, timeout=600)
    assert again.returncode == 1 and "is not empty" in again.stderr and "--force" in again.stderr
