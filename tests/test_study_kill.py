"""A study killed at any moment leaves a folder that resumes to the dataset of an uninterrupted
run: SIGKILL before and after every file-system operation of a whole study (start-up window,
each chunk's commit, finalisation) and of a resume; real `servovalve study` processes killed
mid-run; concurrent resumes (one runs, the others refuse naming it, none dies)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import pytest

from servovalve.study import Study, load_results, run_study, verify

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork and SIGKILL")

TEXT = """
[study]
name = "kill"
models = ["C5q"]
chunk_size = 2

[overrides.numerics]
t_end = 0.03

[[design]]
type = "grid"
[design.factors]
"fault.leakage" = { severity = [0.0, 1.0] }
"jack.mass" = [9.0, 11.0]

[features]
e_rms = { kind = "rms", signal = "E" }

[record]
signals = ["XJ"]
dt = 5e-3
"""  # 4 runs in 2 chunks

# Run in a fresh interpreter: counts the file-system operations of a whole study, then forks
# one child per operation that SIGKILLs itself just before (even k) or just after (odd k) it.
# os.* is patched, so every open (temporary files, the lock, the folder flock), replace, mkdir,
# chmod and unlink of the package is an interruption point.
SWEEP = textwrap.dedent('''
    import json, os, signal, sys
    from pathlib import Path
    from servovalve.study import Study, run_study

    text, base, phase = Path(sys.argv[1]).read_text(), Path(sys.argv[2]), sys.argv[3]
    study = Study.from_text(text)
    state = {"n": 0, "kill": None}

    def point():
        state["n"] += 1
        if state["n"] == state["kill"]:
            os.kill(os.getpid(), signal.SIGKILL)

    def trap(f):
        def g(*a, **k):
            point()
            r = f(*a, **k)
            point()
            return r
        return g

    for name in ("open", "replace", "rename", "mkdir", "unlink", "remove", "chmod", "rmdir"):
        setattr(os, name, trap(getattr(os, name)))

    def prepare(out):  # the folder the killed process starts from
        if phase == "resume":  # half done: chunk 0 committed, chunk 1 never started
            run_study(study, out, workers=1, on_chunk=lambda i: os._exit(0) if i == 0 else 0)

    def one(out, kill):
        state["n"], state["kill"] = 0, kill
        pid = os.fork()
        if pid == 0:
            run_study(study, out, resume=phase == "resume", workers=1)
            os._exit(0)
        _, status = os.waitpid(pid, 0)
        return os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL

    def start(out):
        state["kill"] = None
        pid = os.fork()
        if pid == 0:
            prepare(out)
            os._exit(0)
        os.waitpid(pid, 0)

    run_study(study, base / "warm", workers=1)  # load the kernel before forking
    start(base / "count")
    state["n"] = 0
    run_study(study, base / "count", resume=phase == "resume", workers=1)
    total = state["n"]
    report = {"total": total, "killed": []}
    for k in range(1, total + 1):
        start(base / f"k{k}")
        report["killed"].append(one(base / f"k{k}", k))
    print(json.dumps(report))
''')


def run_sweep(tmp_path: Path, phase: str) -> tuple[dict, Path]:
    f = tmp_path / "kill.toml"
    f.write_text(TEXT)
    script = tmp_path / "sweep.py"
    script.write_text(SWEEP)
    # GNU OpenMP is not fork-safe; numba's own workqueue threading layer is
    env = dict(os.environ, NUMBA_THREADING_LAYER="workqueue")
    r = subprocess.run([sys.executable, str(script), str(f), str(tmp_path), phase],
                       capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1]), tmp_path


def files_of(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*"))
            if p.is_file() and p.name != "manifest.json"}


@pytest.mark.parametrize("phase", ["start", "resume"])
def test_sigkill_at_every_file_operation_then_resume_gives_the_uninterrupted_dataset(
        tmp_path, phase):
    report, base = run_sweep(tmp_path, phase)
    total = report["total"]
    assert total >= 20  # lock, manifest, study, design, 2 x (2 parts + record), outputs
    assert all(report["killed"]), "some interruption point was never reached"
    ref = files_of(base / "count")
    study = Study.from_text(TEXT)
    for k in range(1, total + 1):
        out = base / f"k{k}"
        notes: list[str] = []
        s = run_study(study, out, resume=True, workers=1, notify=notes.append)
        assert files_of(out) == ref, (k, notes)
        assert verify(out).ok, k
        assert s.n_done_before + s.n_run_now == study.n_runs or s.n_run_now == 0
        assert not list(out.rglob(".*.tmp*")), k


# --------------------------------------------------------------------------------------------
# Real processes: SIGKILL mid-run, a second process while the first runs, concurrent resumes
# --------------------------------------------------------------------------------------------

LONG = TEXT.replace('models = ["C5q"]', 'models = ["HF"]').replace("chunk_size = 2",
                                                                   "chunk_size = 1")
LONG = LONG.replace("t_end = 0.03", "t_end = 1.0").replace(
    '"jack.mass" = [9.0, 11.0]', '"jack.mass" = { linspace = [8.0, 12.0, 15] }')  # 30 runs


def cli(f: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "servovalve", "study", str(f), "--out", str(out),
            "--no-progress", "--workers", "1", *extra]


def test_killed_study_second_process_refuses_then_concurrent_resumes_finish_it(tmp_path):
    f = tmp_path / "long.toml"
    f.write_text(LONG)
    out = tmp_path / "out"
    first = subprocess.Popen(cli(f, out), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and first.poll() is None:
            if len(list((out / "parts").glob("chunk-*.json"))) >= 2:
                break
            time.sleep(0.005)
        assert first.poll() is None, "the study ended before the test could interrupt it"
        first.send_signal(signal.SIGSTOP)  # frozen, alive, holding the lock: as slow as can be
        # a second process while the first runs: refuses, naming the first, without a traceback
        second = subprocess.run(cli(f, out, "--resume"), capture_output=True, text=True,
                                timeout=120)
        assert second.returncode == 1, second.stderr
        assert f"in use by another servovalve study: pid {first.pid}" in second.stderr
        assert "Traceback" not in second.stderr
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=10)
    finally:
        if first.poll() is None:
            first.kill()
    n_runs = Study.from_text(LONG).n_runs
    done = len(list((out / "parts").glob("chunk-*.json")))
    assert 2 <= done < n_runs and not (out / "features.parquet").exists()
    assert json.loads((out / ".study.lock").read_text())["pid"] == first.pid  # left behind

    # two resumes at once: one takes over the stale lock and finishes, any other refuses
    procs = [subprocess.Popen(cli(f, out, "--resume"), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [(p.wait(timeout=300), *p.communicate()) for p in procs]
    for code, _, err in results:
        assert code in (0, 1) and "Traceback" not in err, err
        if code == 1:
            assert "in use by another servovalve study" in err, err
    winners = [(o, e) for c, o, e in results if c == 0]
    assert winners and any("taking over the stale lock" in e for _, e in winners)
    assert any(f"resumed: {done} runs were already complete" in o for o, _ in winners)
    assert not (out / ".study.lock").exists() and verify(out).ok

    d = load_results(out)
    assert list(d.features.run_id) == list(range(n_runs))  # each run exactly once
    ref = run_study(Study.from_text(LONG), tmp_path / "ref", workers=1)
    r = load_results(ref.out)
    pd.testing.assert_frame_equal(d.features, r.features)
    pd.testing.assert_frame_equal(d.series, r.series)
    assert (out / "features.parquet").read_bytes() == (ref.out / "features.parquet").read_bytes()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_stops_a_study_cleanly_and_releases_the_lock(tmp_path, sig):
    f = tmp_path / "long.toml"
    f.write_text(LONG)
    out = tmp_path / "out"
    proc = subprocess.Popen(cli(f, out), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        deadline = time.monotonic() + 120
        while (time.monotonic() < deadline and proc.poll() is None
               and len(list((out / "parts").glob("chunk-*.json"))) < 2):
            time.sleep(0.005)
        assert proc.poll() is None, "the study ended before the test could interrupt it"
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    # the shell's convention for a process ended by a signal: 128 + its number
    assert proc.returncode == 128 + int(sig) and "Aborted!" in err and "Traceback" not in err
    assert "--resume" in err
    assert not (out / ".study.lock").exists() and not list(out.rglob(".*.tmp*"))
    r = subprocess.run(cli(f, out, "--resume"), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "stale lock" not in r.stderr and verify(out).ok
