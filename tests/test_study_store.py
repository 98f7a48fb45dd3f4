"""A study folder cannot lie: every committed part is checked against its sha256 on resume,
a damaged one is computed again (exactly that chunk) and the dataset ends bit-identical to an
uninterrupted run; a damaged manifest is rebuilt; the folder is locked; `study verify` says
which chunks are bad; every failure is one line naming the file."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from servovalve.cli import main
from servovalve.params import ParameterError
from servovalve.study import Study, StudyError, load_results, run_study, verify
from servovalve.study.lock import LOCK, lock_study

TEXT = """
[study]
name = "store"
models = ["C5q"]
seed = 3
chunk_size = 2

[overrides.numerics]
t_end = 0.05

[[design]]
type = "grid"
[design.factors]
"fault.leakage" = { severity = [0.0, 1.0] }
"jack.mass" = [9.0, 11.0]

[[design]]
type = "sample"
n = 3
[design.factors]
"fault.friction" = { dist = "uniform", low = 1.0, high = 3.0 }

[features]
e_rms = { kind = "rms", signal = "E" }
p12_peak = { kind = "peak", signal = "P12" }

[record]
signals = ["XJ", "P12"]
dt = 5e-3
"""  # 7 runs in 4 chunks (the last one of a single run)

#: manifest fields that legitimately differ between two runs of the same study
TIMESTAMPS = {"created", "completed", "checksum", "servovalve_version"}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted run of the study."""
    out = tmp_path_factory.mktemp("ref") / "out"
    run_study(Study.from_text(TEXT), out, workers=1)
    return out


def files_of(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*"))
            if p.is_file() and p.name != "manifest.json"}


def manifest_of(out: Path) -> dict:
    man = json.loads((out / "manifest.json").read_text())
    return {k: v for k, v in man.items() if k not in TIMESTAMPS}


def assert_identical(out: Path, ref: Path) -> None:
    """Every file byte for byte, the manifest up to its timestamps."""
    assert files_of(out) == files_of(ref)
    assert manifest_of(out) == manifest_of(ref)


def resume(out: Path) -> tuple[list[int], list[str]]:
    """Resume; returns the chunks computed and the notices."""
    chunks, notes = [], []
    run_study(Study.from_text(TEXT), out, resume=True, workers=1, on_chunk=chunks.append,
              notify=notes.append)
    return chunks, notes


def flip(path: Path, bit: int) -> None:
    data = bytearray(path.read_bytes())
    data[bit // 8] ^= 1 << (bit % 8)
    path.write_bytes(bytes(data))


def copy(ref: Path, tmp: Path) -> Path:
    out = tmp / "out"
    shutil.copytree(ref, out)
    return out


def test_two_uninterrupted_runs_write_the_same_bytes(reference, tmp_path):
    # the premise of every bit-identity check below
    run_study(Study.from_text(TEXT), tmp_path / "again", workers=1)
    assert_identical(tmp_path / "again", reference)


def _swap(out):
    a, b = out / "parts/features-00001.parquet", out / "parts/features-00002.parquet"
    da, db = a.read_bytes(), b.read_bytes()
    a.write_bytes(db)
    b.write_bytes(da)


def _edit_commit(out, edit):
    """Change a commit record's content as a bit flip could, keeping it valid JSON."""
    p = out / "parts/chunk-00000.json"
    rec = json.loads(p.read_text())
    edit(rec["files"]["series-00000.parquet"])
    p.write_text(json.dumps(rec, indent=2) + "\n")


DAMAGE = {  # what is done to a complete dataset -> the chunks that must be computed again
    "bit flip, features part": (lambda o: flip(o / "parts/features-00002.parquet", 8 * 300 + 3),
                                [2]),
    "bit flip, series part": (lambda o: flip(o / "parts/series-00001.parquet", 8 * 700), [1]),
    "bit flip, commit record": (lambda o: flip(o / "parts/chunk-00003.json", 8 * 40 + 1), [3]),
    "truncated part": (lambda o: (o / "parts/features-00000.parquet").write_bytes(
        (o / "parts/features-00000.parquet").read_bytes()[:-9]), [0]),
    "emptied part": (lambda o: (o / "parts/series-00003.parquet").write_bytes(b""), [3]),
    "deleted part": (lambda o: (o / "parts/features-00001.parquet").unlink(), [1]),
    "deleted commit record": (lambda o: (o / "parts/chunk-00002.json").unlink(), [2]),
    "swapped parts": (_swap, [1, 2]),
    # values no check reads on their own: the record's checksum catches them
    "row count of a series part": (
        lambda o: _edit_commit(o, lambda r: r.update(rows=r["rows"] + 1)), [0]),
    "renamed key in a commit record": (
        lambda o: _edit_commit(o, lambda r: r.update(sows=r.pop("rows"))), [0]),
}


@pytest.mark.parametrize("what", list(DAMAGE))
def test_resume_recomputes_exactly_the_damaged_chunk_and_ends_bit_identical(
        what, reference, tmp_path):
    out = copy(reference, tmp_path)
    damage, expected = DAMAGE[what]
    damage(out)
    bad = verify(out).bad_chunks
    assert sorted(bad) == expected, bad
    chunks, notes = resume(out)
    assert sorted(chunks) == expected
    assert_identical(out, reference)
    assert verify(out).ok


def test_damaged_part_is_never_read_as_data(reference, tmp_path):
    out = copy(reference, tmp_path)
    flip(out / "parts/features-00002.parquet", 8 * 300 + 3)
    with pytest.raises(StudyError, match=r"features-00002.parquet does not match its sha256.*"
                                         r"--resume"):
        load_results(out)


@settings(max_examples=int(os.environ.get("FLIP_EXAMPLES", 25)), deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(pick=st.integers(0, 10**9), bit=st.integers(0, 10**9))
def test_any_single_bit_flip_anywhere_is_repaired(reference, pick, bit):
    """A bit flipped in any file of a finished study (parts, commit records, manifest, design,
    study file, final files): resume ends with the bytes of an uninterrupted run."""
    with tempfile.TemporaryDirectory() as d:
        out = copy(reference, Path(d))
        files = sorted(p for p in out.rglob("*") if p.is_file())
        victim = files[pick % len(files)]
        flip(victim, bit % (8 * victim.stat().st_size))
        resume(out)
        assert_identical(out, reference)
        assert verify(out).ok


def test_damaged_manifest_is_rebuilt_from_the_study_on_resume(reference, tmp_path):
    out = copy(reference, tmp_path)
    man = out / "manifest.json"
    man.write_text(man.read_text().replace('"n_runs": 7', '"n_runs": 8'))
    with pytest.raises(StudyError, match="manifest.json is damaged .*own checksum.*--resume"):
        load_results(out)
    r = CliRunner().invoke(main, ["study", "verify", str(out)])
    assert r.exit_code == 1 and "manifest.json is damaged" in r.output
    assert "Traceback" not in r.output
    chunks, notes = resume(out)
    assert chunks == [] and any("rebuilt from the study file" in n for n in notes)
    assert_identical(out, reference)
    man.write_bytes(b"\xff\x00{")  # not even text
    resume(out)
    assert_identical(out, reference)


def test_damaged_manifest_of_another_study_is_refused(reference, tmp_path):
    out = copy(reference, tmp_path)
    (out / "manifest.json").write_text("{}")
    other = TEXT.replace("seed = 3", "seed = 4")
    with pytest.raises(StudyError, match="holds parts of another study"):
        run_study(Study.from_text(other), out, resume=True)


def test_changed_study_is_refused_naming_both_hashes(reference, tmp_path):
    out = copy(reference, tmp_path)
    with pytest.raises(StudyError, match=r"changed since .* in manifest.json"):
        run_study(Study.from_text(TEXT.replace("seed = 3", "seed = 4")), out, resume=True)


def test_resume_removes_leftovers_of_a_killed_finalisation(reference, tmp_path):
    out = copy(reference, tmp_path)
    for name in (".store.png.k2j3.tmp.png", ".features.csv.x1y2.tmp.csv",
                 "parts/.chunk-00001.json.ab12.tmp.json"):
        (out / name).write_bytes(b"")
    (out / "features.csv").unlink()  # the kill came before the CSV was in place
    resume(out)
    assert not list(out.rglob(".*.tmp*"))
    assert_identical(out, reference)


def test_study_toml_and_design_are_repaired_on_resume(reference, tmp_path):
    out = copy(reference, tmp_path)
    (out / "study.toml").write_text("tampered")
    (out / "design.parquet").unlink()
    chunks, notes = resume(out)
    assert chunks == [] and any("study.toml" in n for n in notes)
    assert_identical(out, reference)


def test_verify_a_clean_and_a_damaged_dataset_from_the_cli(reference, tmp_path):
    runner = CliRunner()
    r = runner.invoke(main, ["study", "verify", str(reference)])
    assert r.exit_code == 0 and "OK: 7 runs in 4 chunks" in r.output
    out = copy(reference, tmp_path)
    flip(out / "parts/series-00002.parquet", 8 * 100)
    (out / "parts/features-00000.parquet").unlink()
    flip(out / "features.csv", 8 * 50)
    r = runner.invoke(main, ["study", "verify", str(out)])
    assert r.exit_code == 1 and "Traceback" not in r.output
    assert "bad chunk 0: " in r.output and "features-00000.parquet is missing" in r.output
    assert "bad chunk 2: " in r.output and "series-00002.parquet does not match" in r.output
    assert "bad chunk 1" not in r.output and "bad chunk 3" not in r.output
    assert "features.csv does not match" in r.output
    assert "--resume" in r.output.splitlines()[-1]
    r = runner.invoke(main, ["study", "verify", str(tmp_path / "nowhere")])
    assert r.exit_code == 1 and "no manifest.json" in r.output and "Traceback" not in r.output


def test_a_part_whose_checksum_matches_but_is_not_parquet_is_a_one_line_error(reference,
                                                                             tmp_path):
    out = copy(reference, tmp_path)
    rec_path = out / "parts/chunk-00001.json"
    rec = json.loads(rec_path.read_text())
    junk = b"PAR1 this is not parquet PAR1"
    (out / "parts/features-00001.parquet").write_bytes(junk)
    import hashlib

    rec["files"]["features-00001.parquet"].update(sha256=hashlib.sha256(junk).hexdigest(),
                                                  bytes=len(junk))
    # a consistent forgery: the record's own checksum over the rest of it, too
    body = {k: v for k, v in rec.items() if k != "checksum"}
    rec["checksum"] = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()
    rec_path.write_text(json.dumps(rec))
    with pytest.raises(StudyError, match=r"features-00001.parquet is not a readable Parquet "
                                         r"file") as e:
        load_results(out)
    assert "\n" not in str(e.value)


# --------------------------------------------------------------------------------------------
# The lock
# --------------------------------------------------------------------------------------------


def test_a_second_process_refuses_naming_who_holds_the_folder(reference, tmp_path):
    out = copy(reference, tmp_path)
    with lock_study(out):
        with pytest.raises(StudyError, match=rf"in use by another servovalve study: pid "
                                             rf"{os.getpid()} on host"):
            resume(out)
        assert "pid" in (verify(out).running or "")
    assert not (out / LOCK).exists()  # released


def test_a_stale_lock_is_taken_over_with_a_message(reference, tmp_path):
    out = copy(reference, tmp_path)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / LOCK).write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname(),
                                        "started": "2026-01-01T00:00:00+00:00"}))
    chunks, notes = resume(out)
    assert any("stale lock" in n and f"pid {dead.pid}" in n for n in notes), notes
    assert not (out / LOCK).exists() and verify(out).ok


def test_a_lock_from_another_host_is_respected(reference, tmp_path):
    out = copy(reference, tmp_path)
    (out / LOCK).write_text(json.dumps({"pid": 1, "host": "elsewhere.example",
                                        "started": "2026-01-01T00:00:00+00:00"}))
    r = CliRunner().invoke(main, ["study", str(out / "study.toml"), "--out", str(out),
                                  "--resume", "--no-progress"])
    assert r.exit_code == 1 and "Traceback" not in r.output
    assert "pid 1 on host elsewhere.example" in r.output and "delete" in r.output


def test_an_unreadable_lock_file_is_taken_over(reference, tmp_path):
    out = copy(reference, tmp_path)
    (out / LOCK).write_bytes(b"")  # its writer was killed between creating and filling it
    chunks, notes = resume(out)
    assert any("unreadable lock" in n for n in notes)


# --------------------------------------------------------------------------------------------
# The whole design is validated before the first chunk
# --------------------------------------------------------------------------------------------


JOINT = """
[study]
name = "joint"
[[design]]
type = "grid"
[design.factors]
"jack.mass" = [10.0]
[[design]]
type = "sample"
n = 40
[design.factors]
"jack.fsj" = { dist = "uniform", low = 100.0, high = 400.0 }
"jack.fdj" = { dist = "uniform", low = 100.0, high = 300.0 }
"""


def test_a_jointly_invalid_sample_fails_at_load_naming_run_block_and_parameter(tmp_path):
    Study.from_text(JOINT.replace("low = 100.0, high = 400.0", "low = 300.0, high = 400.0"))
    with pytest.raises(ParameterError) as e:
        Study.from_text(JOINT, "joint.toml")
    msg = str(e.value)
    # the first sample whose dynamic friction exceeds its static one, with its values
    assert msg.startswith("joint.toml: run ") and "(block 1, sample; C5q;" in msg
    assert "jack.fdj" in msg and "jack.fsj" in msg and "\n" not in msg
    f = tmp_path / "joint.toml"
    f.write_text(JOINT)
    r = CliRunner().invoke(main, ["study", str(f), "--out", str(tmp_path / "o")])
    assert r.exit_code == 1 and "jack.fdj" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "o").exists()  # nothing written for an invalid study


def test_cli_run_subcommand_and_help_still_answer():
    runner = CliRunner()
    r = runner.invoke(main, ["study", "--help"])
    assert r.exit_code == 0 and "verify" in r.output
    r = runner.invoke(main, ["study", "run", "fault_signatures", "--out", "x", "--dry-run"])
    assert r.exit_code == 0 and "96 runs" in r.output
    r = runner.invoke(main, ["study", "fault_signatures", "--out", "x", "--dry-run"])
    assert r.exit_code == 0 and "96 runs" in r.output
    r = runner.invoke(main, ["study"])
    assert r.exit_code == 2 and "FILE" in r.output


def test_results_mid_study_are_the_committed_chunks(reference, tmp_path):
    out = copy(reference, tmp_path)
    for name in ("chunk-00001.json", "chunk-00003.json"):
        (out / "parts" / name).unlink()
    d = load_results(out)
    assert list(d.features.run_id) == [0, 1, 4, 5] and not d.complete
    full = load_results(reference).features
    pd.testing.assert_frame_equal(d.features, full[full.run_id.isin([0, 1, 4, 5])]
                                  .reset_index(drop=True))


def test_a_full_disk_is_one_line_and_the_study_resumes_to_the_same_bytes(reference, tmp_path,
                                                                        monkeypatch):
    import errno

    from servovalve.study import store

    real = store.atomic_write

    def full(path, data, *a, **k):
        if Path(path).name == "features-00002.parquet":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return real(path, data, *a, **k)

    monkeypatch.setattr(store, "atomic_write", full)
    f = tmp_path / "s.toml"
    f.write_text(TEXT)
    out = tmp_path / "out"
    r = CliRunner().invoke(main, ["study", str(f), "--out", str(out), "--no-progress",
                                  "--workers", "1"])
    assert r.exit_code == 1 and "Traceback" not in r.output, r.output
    assert "cannot write" in r.output and "features-00002.parquet: No space left" in r.output
    assert "--resume" in r.output and not (out / LOCK).exists()
    monkeypatch.setattr(store, "atomic_write", real)
    chunks, _ = resume(out)
    assert chunks == [2, 3]
    assert_identical(out, reference)
