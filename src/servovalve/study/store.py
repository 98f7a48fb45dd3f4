"""A study's output directory: manifest, checksummed parts, lock, resume, verify, results.

Layout::

    OUT/
      manifest.json             written first: what the study is and what every file must hold
      study.toml, design.parquet
      parts/features-NNNNN.parquet, parts/series-NNNNN.parquet
      parts/chunk-NNNNN.json    the chunk's commit record: sha256, size and rows of its parts
      features.parquet, features.csv, <figure>.png   written when every chunk is complete
      .study.lock               while a process works in OUT: its pid and host

Why it cannot lie:

* every file is written atomically (temporary file, fsync, rename), and the manifest is the
  first file of a new study, so a kill at any moment leaves either an empty folder or a
  resumable one;
* a chunk counts as done only through its commit record, written after its parts; resume and
  :func:`verify` hash every part against it (bytes, no Parquet parsing), so a truncated, altered,
  swapped or missing part is found and its chunk computed again;
* one process at a time (:mod:`.lock`);
* every problem is a one-line :class:`StudyError` naming the file and what to do.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..io import atomic_write
from .lock import LOCK, Notify, describe_holder, ensure_dir, lock_holder, log, utc_now
from .spec import StudyError

if TYPE_CHECKING:  # pragma: no cover
    from .spec import Study

__all__ = ["FORMAT", "MANIFEST", "PARTS", "prepare_output", "commit_chunk", "chunk_state",
           "chunk_problem", "finalize", "StudyData", "load_results", "VerifyReport", "verify",
           "new_manifest", "read_manifest", "write_manifest", "ManifestDamaged"]

FORMAT = 2
MANIFEST = "manifest.json"
PARTS = "parts"
KINDS = ("series", "features")  # commit order: the features part is the last data file


def _resume_hint(out: Path) -> str:
    return f"resume the study (servovalve study FILE --out {out} --resume) to compute it again"


# --------------------------------------------------------------------------------------------
# Files and their checksums
# --------------------------------------------------------------------------------------------


def part_name(kind: str, i: int) -> str:
    """``features-00003.parquet``: the name of a part file of chunk ``i``."""
    return f"{kind}-{i:05d}.parquet"


def commit_name(i: int) -> str:
    """``chunk-00003.json``: the commit record of chunk ``i``."""
    return f"chunk-{i:05d}.json"


def file_record(data: bytes, rows: int | None = None) -> dict[str, Any]:
    """What a file must hold: sha256 and size of its bytes (and its number of rows)."""
    rec: dict[str, Any] = {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
    if rows is not None:
        rec["rows"] = int(rows)
    return rec


def parquet_bytes(df: Any) -> bytes:
    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    return buf.getvalue()


def write_file(path: Path, data: bytes | str) -> None:
    """Write atomically; a failure (disk full, read-only folder) is a one-line error naming
    the file, and leaves the previous version (or nothing) in place."""
    try:
        atomic_write(path, data)
    except OSError as e:
        raise StudyError(f"cannot write {path}: {e.strerror or e}; fix that (free space? write "
                         "permission?) and resume the study with --resume") from None


def _write_json(path: Path, data: dict[str, Any]) -> None:
    write_file(path, json.dumps(data, indent=2) + "\n")


def _damage(path: Path, data: bytes | None, rec: Any) -> str | None:
    """What is wrong with a file's bytes against its record (None: nothing)."""
    if data is None:
        return f"{path} is missing"
    if not isinstance(rec, dict) or not isinstance(rec.get("sha256"), str):
        return f"{path} has no valid checksum record"
    if len(data) != rec.get("bytes"):
        return f"{path} has {len(data)} bytes instead of {rec.get('bytes')} (truncated or altered)"
    if hashlib.sha256(data).hexdigest() != rec["sha256"]:
        return f"{path} does not match its sha256 checksum (altered)"
    return None


def _read_bytes(path: Path) -> bytes | None:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as e:
        raise StudyError(f"cannot read {path}: {e.strerror or e}") from None


def read_checked(path: Path, rec: Any, hint: str) -> bytes:
    """The bytes of ``path``, raising a one-line error (with ``hint``) if they do not match."""
    data = _read_bytes(path)
    problem = _damage(path, data, rec)
    if problem:
        raise StudyError(f"{problem}; {hint}")
    return data  # type: ignore[return-value]


def read_parquet_bytes(data: bytes, path: Path, hint: str) -> Any:
    """Parse Parquet bytes; any reading error becomes a one-line error naming ``path``."""
    import pandas as pd

    try:
        return pd.read_parquet(io.BytesIO(data))
    except Exception as e:  # pyarrow raises many types; the message is what matters
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise StudyError(f"{path} is not a readable Parquet file ({first}); {hint}") from None


def remove_leftovers(out: Path) -> list[Path]:
    """Delete the temporary files of atomic writes cut short by a kill (``.*.tmp*``)."""
    gone = []
    for folder in (out, out / PARTS):
        if folder.is_dir():
            for tmp in folder.glob(".*.tmp*"):
                tmp.unlink(missing_ok=True)
                gone.append(tmp)
    return gone


# --------------------------------------------------------------------------------------------
# The manifest
# --------------------------------------------------------------------------------------------


def new_manifest(study: Study, files: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The manifest of a new study; ``files``: records of study.toml and design.parquet."""
    from .. import __version__

    return {
        "format": FORMAT, "study": study.name, "description": study.description,
        "hash": study.hash, "n_runs": study.n_runs, "n_chunks": study.n_chunks,
        "chunk_size": study.chunk_size, "models": study.models, "seed": study.seed,
        "skipped_unsupported": study.skipped,
        "factors": {f.path: f.unit for f in study.factors},
        "features": {f.name: {**f.to_dict(), "unit": f.unit, "meaning": f.describe()}
                     for f in study.features},
        "record": {"signals": list(study.record), "dt": study.record_dt},
        "servovalve_version": __version__, "created": utc_now(), "completed": None,
        "files": files, "outputs": {},
    }


def _manifest_sum(man: dict[str, Any]) -> str:
    """sha256 of a JSON record without its own ``checksum`` (the manifest, a commit record)."""
    body = {k: v for k, v in man.items() if k != "checksum"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def write_manifest(out: Path, man: dict[str, Any]) -> None:
    """Write the manifest atomically with its own sha256 (``checksum``), so that any change
    to it is detected."""
    man["checksum"] = _manifest_sum(man)
    _write_json(out / MANIFEST, man)


class ManifestDamaged(StudyError):
    """The manifest exists but cannot be trusted (unreadable, altered, inconsistent)."""


_MANIFEST_TYPES = {"format": int, "hash": str, "n_runs": int, "n_chunks": int,
                   "chunk_size": int, "record": dict, "files": dict, "outputs": dict}


def read_manifest(out: Path) -> dict[str, Any]:
    """The manifest of study folder ``out``, checked against its own checksum.

    Raises
    ------
    ManifestDamaged
        Unreadable, altered or inconsistent (a resume rebuilds it from the study).
    StudyError
        Absent, or written by an incompatible version.
    """
    path = out / MANIFEST
    if not path.is_file():
        raise StudyError(f"{out} has no {MANIFEST}: it is not a study output directory")
    try:
        man = json.loads(path.read_bytes())
    except (OSError, ValueError) as e:
        raise ManifestDamaged(_damaged(out, f"{type(e).__name__}: {e}")) from None
    if not isinstance(man, dict):
        raise ManifestDamaged(_damaged(out, "not a JSON object"))
    if "checksum" not in man and man.get("format") == 1:
        raise StudyError(f"{path} has format {man['format']}, without part checksums; this "
                         f"servovalve writes format {FORMAT}: run the study again in a new --out")
    if man.get("checksum") != _manifest_sum(man):
        raise ManifestDamaged(_damaged(out, "it does not match its own checksum"))
    for key, typ in _MANIFEST_TYPES.items():
        if not isinstance(man.get(key), typ) or isinstance(man.get(key), bool):
            raise ManifestDamaged(_damaged(out, f"field {key!r} missing or invalid"))
    n, cs = man["n_runs"], man["chunk_size"]
    if man["format"] != FORMAT or n < 1 or cs < 1 or man["n_chunks"] != -(-n // cs):
        raise ManifestDamaged(_damaged(out, "format, n_runs, chunk_size, n_chunks disagree"))
    return man


def _damaged(out: Path, why: str) -> str:
    return (f"{out / MANIFEST} is damaged ({why}); resume the study (servovalve study FILE "
            f"--out {out} --resume) to rebuild it from the study file")


def _check_same_study(man: dict[str, Any], study: Study, out: Path) -> None:
    if man["hash"] != study.hash:
        raise StudyError(
            f"cannot resume: the study file (or its scenario) changed since the study in "
            f"{str(out)!r} was started (hash {man['hash'][:12]}… in {MANIFEST}, "
            f"{study.hash[:12]}… now); start it in a new --out directory")
    if (man["n_runs"], man["chunk_size"]) != (study.n_runs, study.chunk_size):
        raise StudyError(f"{out / MANIFEST} disagrees with the study whose hash it carries "
                         "(runs or chunk size; another servovalve version?); run the study "
                         "again in a new --out")


def _chunk_range(man: dict[str, Any], i: int) -> list[int]:
    """[first, stop) run ids of chunk ``i``."""
    cs = man["chunk_size"]
    return [i * cs, min(man["n_runs"], (i + 1) * cs)]


def _kinds(man: dict[str, Any]) -> tuple[str, ...]:
    return KINDS if man["record"].get("signals") else ("features",)


# --------------------------------------------------------------------------------------------
# Chunks: commit, check, read
# --------------------------------------------------------------------------------------------


def commit_chunk(out: Path, man: dict[str, Any], i: int, feats: Any, series: Any) -> None:
    """Write chunk ``i``'s parts, then its commit record (sha256, size and rows of each)."""
    first, stop = _chunk_range(man, i)
    if list(feats["run_id"]) != list(range(first, stop)):  # a runner bug must not be committed
        raise StudyError(f"chunk {i} came back with run ids {list(feats['run_id'])[:5]}..., "
                         f"not {first}..{stop - 1}: nothing written for it")
    frames = {"features": feats, "series": series}
    files = {}
    for kind in _kinds(man):
        data = parquet_bytes(frames[kind])
        write_file(out / PARTS / part_name(kind, i), data)
        files[part_name(kind, i)] = file_record(data, len(frames[kind]))
    record = {"format": FORMAT, "study_hash": man["hash"], "chunk": i,
              "run_ids": _chunk_range(man, i), "files": files}
    # its own checksum: a changed value that the checks below do not read (a part's row count,
    # a key's name) still marks the record damaged, and the chunk is computed again
    record["checksum"] = _manifest_sum(record)
    _write_json(out / PARTS / commit_name(i), record)


def _read_commit(out: Path, man: dict[str, Any], i: int) -> dict[str, Any] | None | str:
    """Chunk ``i``'s commit record: None if absent, a problem (str) if not valid."""
    path = out / PARTS / commit_name(i)
    data = _read_bytes(path)
    if data is None:
        return None
    try:
        rec = json.loads(data)
    except ValueError:
        return f"{path} is damaged (not valid JSON)"
    want = {"format": FORMAT, "study_hash": man["hash"], "chunk": i,
            "run_ids": _chunk_range(man, i)}
    if not isinstance(rec, dict) or any(rec.get(k) != v for k, v in want.items()):
        return f"{path} is damaged or belongs to another chunk or study"
    if rec.get("checksum") != _manifest_sum(rec):
        return f"{path} is damaged (it does not match its own checksum)"
    names = {part_name(k, i) for k in _kinds(man)}
    if not isinstance(rec.get("files"), dict) or set(rec["files"]) != names:
        return f"{path} is damaged (it does not list the chunk's parts)"
    feats = rec["files"][part_name("features", i)]
    first, stop = want["run_ids"]
    if not isinstance(feats, dict) or feats.get("rows") != stop - first:
        return f"{path} is damaged (its features part does not hold the chunk's runs)"
    return rec


@dataclass
class ChunkState:
    """What resume and verify know of one chunk."""

    committed: bool  # its commit record exists
    problem: str | None  # None: committed and every part matches its checksum
    data: dict[str, bytes] = field(default_factory=dict, repr=False)  # the checked bytes

    @property
    def ok(self) -> bool:
        return self.committed and self.problem is None


def chunk_state(out: Path, man: dict[str, Any], i: int) -> ChunkState:
    """Check chunk ``i`` against its commit record by hashing its parts' bytes."""
    rec = _read_commit(out, man, i)
    if rec is None:
        return ChunkState(False, f"chunk {i} has not been computed (no {commit_name(i)})")
    if isinstance(rec, str):
        return ChunkState(True, rec)
    data = {}
    for name, frec in rec["files"].items():
        b = _read_bytes(out / PARTS / name)
        problem = _damage(out / PARTS / name, b, frec)
        if problem:
            return ChunkState(True, problem)
        data[name] = b
    return ChunkState(True, None, data)


def chunk_problem(out: Path, man: dict[str, Any], i: int) -> str | None:
    """Why chunk ``i`` must be computed (again); None if it is complete and intact."""
    return chunk_state(out, man, i).problem


def _chunk_frames(out: Path, i: int, state: ChunkState) -> dict[str, Any]:
    hint = _resume_hint(out)
    return {name.split("-")[0]: read_parquet_bytes(b, out / PARTS / name, hint)
            for name, b in state.data.items()}


# --------------------------------------------------------------------------------------------
# Start, resume, finish
# --------------------------------------------------------------------------------------------


def _start(study: Study, out: Path) -> dict[str, Any]:
    """A new study: the manifest first (so a kill from here on leaves a resumable folder),
    then the study file, the design table and the parts folder."""
    toml, design = study.text.encode(), parquet_bytes(study.table)
    man = new_manifest(study, {"study.toml": file_record(toml),
                               "design.parquet": file_record(design, study.n_runs)})
    write_manifest(out, man)
    _write_fixed_files(out, man, toml, design)
    return man


def _write_fixed_files(out: Path, man: dict[str, Any], toml: bytes, design: bytes) -> None:
    for name, data in (("study.toml", toml), ("design.parquet", design)):
        if _damage(out / name, _read_bytes(out / name), man["files"][name]):
            write_file(out / name, data)
    try:
        (out / PARTS).mkdir(exist_ok=True)
    except OSError as e:
        raise StudyError(f"cannot create {out / PARTS}: {e.strerror or e}") from None


def _repair_fixed_files(study: Study, out: Path, man: dict[str, Any], notify: Notify) -> None:
    """study.toml and design.parquet are derived from the study: rewrite them if a kill or a
    fault left them missing or damaged."""
    toml, design = study.text.encode(), parquet_bytes(study.table)
    expected = {"study.toml": file_record(toml),
                "design.parquet": file_record(design, study.n_runs)}
    if man["files"] != expected:  # another library version encodes the table differently
        man["files"] = expected
        write_manifest(out, man)
    for name in expected:
        problem = _damage(out / name, _read_bytes(out / name), expected[name])
        if problem and (out / name).exists():
            notify(f"{problem}: rewritten from the study")
    _write_fixed_files(out, man, toml, design)


def _reopen(study: Study, out: Path, notify: Notify) -> tuple[dict[str, Any], list[int]]:
    """An existing study folder: check it is this study, repair what is derived, and list the
    chunks to compute (missing, uncommitted or damaged)."""
    try:
        man = read_manifest(out)
    except ManifestDamaged as e:
        man = _rebuild_manifest(study, out, str(e).split(";")[0], notify)
    _check_same_study(man, study, out)
    _repair_fixed_files(study, out, man, notify)
    todo = []
    for i in range(study.n_chunks):
        state = chunk_state(out, man, i)
        if state.ok:
            continue
        if state.committed:
            notify(f"{state.problem}: chunk {i} will be computed again")
        (out / PARTS / commit_name(i)).unlink(missing_ok=True)
        todo.append(i)
    if todo and (man["completed"] or man["outputs"]):
        _uncomplete(out, man)
    return man, todo


def _rebuild_manifest(study: Study, out: Path, why: str, notify: Notify) -> dict[str, Any]:
    """A new manifest for a folder whose manifest is damaged, if nothing in the folder says it
    holds another study: its study.toml is this study's text and every commit record carries
    this study's hash."""
    toml = _read_bytes(out / "study.toml")
    hashes = set()
    for p in (out / PARTS).glob("chunk-*.json") if (out / PARTS).is_dir() else []:
        with contextlib.suppress(ValueError, AttributeError, OSError):
            hashes.add(json.loads(p.read_bytes()).get("study_hash"))
    if (toml is not None and toml != study.text.encode()) or hashes - {study.hash, None}:
        raise StudyError(f"{why}, and the folder holds parts of another study (or another "
                         f"version of this one): start the study in a new --out")
    notify(f"{why}: rebuilt from the study file")
    man = new_manifest(study, {})  # files are filled in by the repair that follows
    write_manifest(out, man)
    return man


def _uncomplete(out: Path, man: dict[str, Any]) -> None:
    """The study is no longer complete: say so in the manifest, then drop its final files."""
    outputs = list(man["outputs"])
    man.update({"completed": None, "outputs": {}})
    write_manifest(out, man)
    for name in outputs:
        (out / name).unlink(missing_ok=True)


def prepare_output(study: Study, out: str | Path, resume: bool, notify: Notify | None = None
                   ) -> tuple[dict[str, Any], list[int]]:
    """Create or check the output directory (call it holding :func:`lock_study`).

    Returns
    -------
    manifest : dict
    todo : list of int
        Chunks to compute: all of a new study; on resume, those whose parts are missing,
        uncommitted or do not match their checksums.
    """
    out, notify = Path(out), notify or log.warning
    ensure_dir(out)
    remove_leftovers(out)
    if not any(p.name != LOCK for p in out.iterdir()):
        return _start(study, out), list(range(study.n_chunks))
    if not resume:
        raise StudyError(f"output directory {str(out)!r} is not empty; pass --resume to "
                         "continue the study there, or choose another --out")
    if not (out / MANIFEST).is_file():
        raise StudyError(f"cannot resume: {str(out)!r} has no {MANIFEST} (not a study output "
                         "directory); choose another --out")
    return _reopen(study, out, notify)


def _outputs_intact(out: Path, man: dict[str, Any]) -> bool:
    return bool(man["completed"] and man["outputs"]) and not any(
        _damage(out / n, _read_bytes(out / n), r) for n, r in man["outputs"].items())


def finalize(study: Study, out: str | Path, man: dict[str, Any] | None = None) -> list[Path]:
    """After the last chunk: consolidated ``features.parquet`` / ``.csv`` and the study's
    figure, their checksums in the manifest, which is marked completed. Returns the files
    (none while a chunk is missing or damaged)."""
    out = Path(out)
    man = man or read_manifest(out)
    if _outputs_intact(out, man):
        return [out / n for n in man["outputs"]]
    data = load_results(out)
    if not data.complete:
        return []
    outputs = {"features.parquet": parquet_bytes(data.features),
               "features.csv": data.features.to_csv(index=False, float_format="%.9g").encode()}
    for name, b in outputs.items():
        write_file(out / name, b)
    man["outputs"] = {n: file_record(b) for n, b in outputs.items()}
    if study.plot:
        name = _plot(study, data, out)
        man["outputs"][name] = file_record((out / name).read_bytes())
    man["completed"] = man.get("completed") or utc_now()
    man["n_failed"] = int((data.features["status"] != 0).sum())
    write_manifest(out, man)
    return [out / n for n in man["outputs"]]


def _plot(study: Study, data: StudyData, out: Path) -> str:
    from ..plotting import plot_fault_signatures

    name = study.plot.get("file", f"{study.name}.png")
    plot_fault_signatures(data.features, study, path=out / name,
                          features=study.plot.get("features"))
    return name


# --------------------------------------------------------------------------------------------
# Reading and verifying a dataset
# --------------------------------------------------------------------------------------------


@dataclass
class StudyData:
    """A study's dataset as pandas DataFrames.

    Attributes
    ----------
    features : DataFrame
        One row per completed run (sorted by ``run_id``): design columns (model, block,
        design, sweep, factor values, fault severities), feature columns, status, t_fail.
    series : DataFrame or None
        Long table of decimated signals: run_id, t, one column per recorded signal.
    manifest : dict
    """

    features: Any
    series: Any
    manifest: dict[str, Any]

    @property
    def complete(self) -> bool:
        return len(self.features) == self.manifest.get("n_runs")


def _empty_design(out: Path, man: dict[str, Any]) -> Any:
    hint = "resume the study to rewrite it"
    path = out / "design.parquet"
    data = read_checked(path, man["files"].get("design.parquet"), hint)
    return read_parquet_bytes(data, path, hint).iloc[:0]


def load_results(out: str | Path) -> StudyData:
    """Load every committed chunk of a study directory as one dataset (works mid-study too).

    Every part is checked against its sha256 first.

    Raises
    ------
    StudyError
        Naming the file, if a committed part is missing, damaged or unreadable.
    """
    import pandas as pd

    out = Path(out)
    man = read_manifest(out)
    frames: dict[str, list[Any]] = {"features": [], "series": []}
    for i in range(man["n_chunks"]):
        state = chunk_state(out, man, i)
        if not state.committed:
            continue  # not computed yet
        if state.problem:
            raise StudyError(f"{state.problem}; {_resume_hint(out)}")
        for kind, df in _chunk_frames(out, i, state).items():
            frames[kind].append(df)
    if frames["features"]:
        feats = pd.concat(frames["features"], ignore_index=True)
        feats = feats.sort_values("run_id", kind="stable").reset_index(drop=True)
    else:
        feats = _empty_design(out, man)
    series = pd.concat(frames["series"], ignore_index=True) if frames["series"] else None
    return StudyData(feats, series, man)


@dataclass
class VerifyReport:
    """What :func:`verify` found in a study directory.

    Attributes
    ----------
    out : Path
    n_runs, n_chunks : int
    bad_chunks : dict of int -> str
        Chunk index -> what is wrong (missing, uncommitted, damaged part).
    problems : list of str
        Other files that do not match the manifest (study.toml, design, final outputs).
    running : str or None
        Who holds the study's lock, if a process still works in it.
    """

    out: Path
    n_runs: int
    n_chunks: int
    bad_chunks: dict[int, str]
    problems: list[str]
    running: str | None
    completed: bool

    @property
    def ok(self) -> bool:
        return not self.bad_chunks and not self.problems and self.completed


def verify(out: str | Path) -> VerifyReport:
    """Check a study directory file by file against the manifest and the commit records
    (sha256 of every byte; no Parquet parsing needed)."""
    out = Path(out)
    man = read_manifest(out)
    bad = {}
    for i in range(man["n_chunks"]):
        problem = chunk_problem(out, man, i)
        if problem:
            bad[i] = problem
    problems = [p for name, rec in {**man["files"], **man["outputs"]}.items()
                if (p := _damage(out / name, _read_bytes(out / name), rec))]
    holder = lock_holder(out)
    return VerifyReport(out, man["n_runs"], man["n_chunks"], bad, problems,
                        describe_holder(holder) if holder else None, bool(man["completed"]))
