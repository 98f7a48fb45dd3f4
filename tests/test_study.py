"""Studies: deterministic expansion and sampling, incremental output that survives SIGKILL,
clear errors for bad study files, and the Dask path on a real LocalCluster."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from servovalve.cli import main
from servovalve.params import ParameterError
from servovalve.study import Study, StudyError, load_results, load_study, run_study

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

SMALL = """
[study]
name = "small"
models = ["C5q", "HF"]
scenario = "paper"
seed = {seed}
chunk_size = {chunk}

[overrides.numerics]
t_end = {t_end}

[[design]]
type = "grid"
[design.factors]
"fault.leakage" = {{ severity = [0.0, 1.0] }}
"jack.mass" = [9.0, 11.0]

[[design]]
type = "sample"
n = {n}
[design.factors]
"fault.friction" = {{ dist = "uniform", low = 1.0, high = 3.0 }}
"ehsv.tm_gain" = {{ dist = "normal", mean = 0.9, std = 0.02 }}

[features]
e_rms = {{ kind = "rms", signal = "E" }}
p12_peak = {{ kind = "peak", signal = "P12" }}
i_rms = {{ kind = "rms", signal = "I" }}

[record]
signals = ["XJ", "P12"]
dt = 2e-3
"""


def small(seed=1, chunk=4, t_end=0.1, n=3) -> str:
    return SMALL.format(seed=seed, chunk=chunk, t_end=t_end, n=n)


def write(tmp: Path, text: str, name: str = "study.toml") -> Path:
    p = tmp / name
    p.write_text(text)
    return p


def test_run_ids_follow_models_blocks_and_points_in_order():
    st = Study.from_text(small(n=3))
    t = st.table
    assert list(t.run_id) == list(range(2 * (4 + 3)))
    assert list(t.model) == ["C5q"] * 7 + ["HF"] * 7
    assert list(t.design[:7]) == ["grid"] * 4 + ["sample"] * 3
    # grid: last factor fastest; unset factors hold their base values
    assert list(t["jack.mass"][:4]) == [9.0, 11.0, 9.0, 11.0]
    assert list(t["fault.leakage"][:4]) == [0.0, 0.0, 2e-12, 2e-12]
    assert (t["fault.friction"][:4] == 1.0).all() and (t["jack.mass"][4:7] == 10.0).all()
    assert list(t["severity.leakage"][:4]) == [0.0, 0.0, 1.0, 1.0]


def test_same_seed_same_dataset_different_seed_different_samples(tmp_path):
    a = run_study(Study.from_text(small(seed=7)), tmp_path / "a")
    b = run_study(Study.from_text(small(seed=7)), tmp_path / "b")
    c = Study.from_text(small(seed=8))
    da, db = load_results(a.out), load_results(b.out)
    pd.testing.assert_frame_equal(da.features, db.features)
    pd.testing.assert_frame_equal(da.series, db.series)
    s7 = Study.from_text(small(seed=7)).table
    assert not np.allclose(s7["fault.friction"][4:7], c.table["fault.friction"][4:7])
    # the grid block does not depend on the seed
    assert s7["jack.mass"][:4].equals(c.table["jack.mass"][:4])


def test_dataset_holds_every_run_with_parameters_features_and_series(tmp_path):
    st = Study.from_text(small())
    s = run_study(st, tmp_path / "o")
    d = load_results(s.out)
    assert d.complete and list(d.features.run_id) == list(range(st.n_runs))
    assert {"model", "fault.leakage", "jack.mass", "fault.friction", "ehsv.tm_gain", "e_rms",
            "p12_peak", "i_rms", "status", "t_fail"} <= set(d.features.columns)
    assert (d.features.status == 0).all()
    assert sorted(d.series.run_id.unique()) == list(range(st.n_runs))
    assert (d.series.groupby("run_id").size() == 51).all()  # 0.1 s every 2 ms, plus t = 0
    man = json.loads((s.out / "manifest.json").read_text())
    assert man["hash"] == st.hash and man["completed"] and man["n_runs"] == st.n_runs
    assert (s.out / "study.toml").read_text() == st.text
    csv = pd.read_csv(s.out / "features.csv")
    assert len(csv) == st.n_runs
    # a run's features equal a single simulate() of the same (model, scenario)
    from servovalve.batch import features_from_result
    from servovalve.bench import simulate

    model, sc = st.run_setup(9)
    ref = features_from_result(simulate(model, sc, record_dt=sc.numerics.dt), st.features)
    for k, v in ref.items():
        assert d.features.loc[9, k] == v


def test_study_refuses_a_non_empty_output_directory_without_resume(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "something").write_text("x")
    st = Study.from_text(small())
    with pytest.raises(StudyError, match="not empty; pass --resume"):
        run_study(st, out)
    with pytest.raises(StudyError, match="no manifest.json"):
        run_study(st, out, resume=True)


def test_resume_refuses_a_changed_study_file(tmp_path):
    run_study(Study.from_text(small()), tmp_path / "o")
    with pytest.raises(StudyError, match="study file .* changed"):
        run_study(Study.from_text(small(n=4)), tmp_path / "o", resume=True)


def test_resume_after_a_partial_run_skips_complete_chunks(tmp_path):
    st = Study.from_text(small(chunk=2))
    full = run_study(st, tmp_path / "full")

    class Stop(Exception):
        pass

    def stop_after_two(i):
        if i == 1:
            raise Stop

    with pytest.raises(Stop):
        run_study(Study.from_text(small(chunk=2)), tmp_path / "part", on_chunk=stop_after_two)
    again = run_study(Study.from_text(small(chunk=2)), tmp_path / "part", resume=True)
    assert again.n_done_before == 4 and again.n_run_now == st.n_runs - 4
    pd.testing.assert_frame_equal(load_results(full.out).features,
                                  load_results(again.out).features)


def test_study_killed_by_sigkill_resumes_without_losing_or_repeating_a_run(tmp_path):
    text = small(chunk=1, t_end=1.0, n=60).replace('models = ["C5q", "HF"]', 'models = ["HF"]')
    f = write(tmp_path, text)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "servovalve", "study", str(f), "--out", str(out),
           "--no-progress", "--workers", "1"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    parts = out / "parts"
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if parts.is_dir() and len(list(parts.glob("chunk-*.json"))) >= 3:
                break
            time.sleep(0.002)
        assert proc.poll() is None, "the study ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    n_st = Study.from_text(text).n_runs
    done = len(list(parts.glob("chunk-*.json")))  # committed chunks (of one run each)
    assert 3 <= done < n_st, done
    assert not (out / "features.parquet").exists()

    r = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert f"resumed: {done} runs were already complete" in r.stdout
    assert "taking over the stale lock" in r.stderr and str(proc.pid) in r.stderr
    assert not list(parts.glob(".*tmp*")) and not (out / ".study.lock").exists()
    d = load_results(out)
    assert list(d.features.run_id) == list(range(n_st))  # each run exactly once
    assert d.series.groupby("run_id").size().eq(501).all()

    ref = run_study(Study.from_text(text), tmp_path / "ref", workers=1)
    pd.testing.assert_frame_equal(d.features, load_results(ref.out).features)
    pd.testing.assert_frame_equal(d.series, load_results(ref.out).series)


BAD = [
    ('[study]\nname = "x"\nmodles = ["C5q"]\n', "study.modles"),
    ('[study]\nname = "x"\nmodels = ["C9"]\n[[design]]\ntype="grid"\n'
     '[design.factors]\n"jack.mass"=[1.0]\n', r"study.models\[0\].*C9"),
    ('[study]\nname = "x"\n[[design]]\ntype="grid"\n[design.factors]\n"jack.mas"=[1.0]\n',
     "jack.mas"),
    ('[study]\nname = "x"\n[[design]]\ntype="grid"\n[design.factors]\n"fault.wear"=[1.0]\n',
     "unknown fault mode 'wear'"),
    ('[study]\nname = "x"\n[[design]]\ntype="cube"\n[design.factors]\n"jack.mass"=[1.0]\n',
     r"design\[0\].type = 'cube'"),
    ('[study]\nname = "x"\n[[design]]\ntype="sample"\n[design.factors]\n'
     '"jack.mass"={dist="uniform", low=1.0, high=2.0}\n', r"design\[0\].n"),
    ('[study]\nname = "x"\n[[design]]\ntype="sample"\nn=2\n[design.factors]\n'
     '"jack.mass"={dist="gauss", mean=1.0}\n', r"jack.mass.dist = 'gauss'"),
    ('[study]\nname = "x"\n[[design]]\ntype="grid"\n[design.factors]\n"jack.mass"=[-1.0]\n',
     r"jack.mass = -1 kg is out of range"),
    ('[study]\nname = "x"\n[[design]]\ntype="grid"\n[design.factors]\n'
     '"fault.leakage"={severity=[0.0, 1e3]}\n', r"fault.leakage = 2e-09 .* out of range"),
    ('[study]\nname = "x"\nmodels=["C5"]\n[[design]]\ntype="grid"\n[design.factors]\n'
     '"fault.air_entrainment"=[0.5]\n', "model C5"),
    ('[study]\nname = "x"\n[[design]]\ntype="grid"\n[design.factors]\n"jack.mass"=[10.0]\n'
     '[features]\ne = {kind = "rms", signal = "Q"}\n', "features.e.signal"),
    ('[study]\nname = "x"\n[[design]]\ntype="grid"\n[design.factors]\n"jack.mass"=[10.0]\n'
     '[record]\nsignals = ["XJ"]\nevery = 3\n', "record.every"),
    ('[study]\nname = "x"\n[[design]]\ntype="grid"\n[design.factors]\n"jack.mass"=[10.0]\n'
     '[overrides.jack]\nmas = 3.0\n', r"\[overrides\].*jack.mas"),
    ('[study]\nname = "x"\nscenario = "nowhere.toml"\n[[design]]\ntype="grid"\n'
     '[design.factors]\n"jack.mass"=[10.0]\n', "study.scenario = 'nowhere.toml'"),
    ('[study\nname = "x"\n', "not valid TOML"),
    ('[study]\nname = "x"\n', r"no \[\[design\]\] block"),
]


@pytest.mark.parametrize("text, fragment", BAD)
def test_bad_study_files_fail_with_a_message_naming_the_key(text, fragment):
    with pytest.raises(ParameterError, match=fragment):
        Study.from_text(text, "s.toml")


def test_cli_reports_bad_study_and_refuses_overwrite_cleanly(tmp_path):
    runner = CliRunner()
    f = write(tmp_path, BAD[2][0])
    r = runner.invoke(main, ["study", str(f), "--out", str(tmp_path / "o")])
    assert r.exit_code == 1 and "jack.mas" in r.output and "Traceback" not in r.output
    r = runner.invoke(main, ["study", "no_such_study", "--out", str(tmp_path / "o")])
    assert r.exit_code == 1 and "fault_signatures" in r.output
    f = write(tmp_path, small())
    out = tmp_path / "o2"
    assert runner.invoke(main, ["study", str(f), "--out", str(out), "--no-progress"]
                         ).exit_code == 0
    r = runner.invoke(main, ["study", str(f), "--out", str(out), "--no-progress"])
    assert r.exit_code == 1 and "--resume" in r.output


def test_shipped_fault_signature_study_runs_from_the_cli(tmp_path):
    out = tmp_path / "fs"
    r = CliRunner().invoke(main, ["study", "fault_signatures", "--out", str(out),
                                  "--no-progress"])
    assert r.exit_code == 0, r.output
    st = load_study("fault_signatures")
    d = load_results(out)
    assert d.complete and len(d.features) == st.n_runs == 96
    assert (out / "fault_signatures.png").read_bytes()[:8] == PNG_MAGIC
    f = d.features
    healthy = f[(f.sweep == "fault.leakage") & (f["severity.leakage"] == 0)]
    for mode, feature, sign in [("leakage", "backdrive", +1),
                                ("demagnetisation", "e_rms", +1),
                                ("supply_degradation", "backdrive", +1),
                                ("null_bias", "i_hold", -1)]:
        for model in ("C5q", "HF"):
            h = healthy[healthy.model == model][feature].iloc[0]
            sev = f[(f.sweep == f"fault.{mode}") & (f.model == model)]
            worst = sev[sev[f"severity.{mode}"] == 1.0][feature].iloc[0]
            assert sign * (worst - h) > 0, (mode, model, feature, h, worst)


def test_dask_local_cluster_gives_the_same_dataset_as_the_local_path(tmp_path):
    distributed = pytest.importorskip("distributed")
    st = Study.from_text(small(chunk=3))
    local = run_study(st, tmp_path / "local")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None,
                                  silence_logs=40) as cluster:
        # by address, as `servovalve study --scheduler ADDRESS` does
        remote = run_study(Study.from_text(small(chunk=3)), tmp_path / "dask",
                           scheduler=cluster.scheduler_address)
    a, b = load_results(local.out), load_results(remote.out)
    pd.testing.assert_frame_equal(a.features, b.features)
    pd.testing.assert_frame_equal(a.series, b.series)
    assert remote.n_run_now == st.n_runs
