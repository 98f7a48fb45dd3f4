"""Execution of a study: one chunk through the batch kernel, chunks one after another on the
local cores or as tasks on a Dask cluster, each result committed by this process as it comes.

Only the process that holds the study folder's lock writes to it; Dask workers compute and
return, so they need no shared file system, only the same ``servovalve`` installed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..batch import simulate_batch
from . import store
from .lock import Notify, lock_study
from .spec import Study, StudyError

__all__ = ["ChunkResult", "run_chunk", "run_study", "StudySummary"]


@dataclass
class ChunkResult:
    """One simulated chunk.

    Attributes
    ----------
    features : DataFrame
        Design rows of the chunk + feature columns + ``status``, ``t_fail``,
        ``n_unconverged``, ``worst_residual``.
    series : DataFrame or None
        Long table (run_id, t, recorded signals), if the study records any.
    kernel_time : float
        Wall time of the compiled calls [s].
    sample_steps : int
        Runs x solver steps computed.
    """

    features: Any
    series: Any
    kernel_time: float
    sample_steps: int


def _series(ids: np.ndarray, records: Sequence[dict[str, np.ndarray]]):
    import pandas as pd

    parts = []
    for r, rec in zip(ids, records, strict=True):
        parts.append(pd.DataFrame({"run_id": np.full(rec["t"].size, r, dtype=np.int64), **rec}))
    return pd.concat(parts, ignore_index=True)


def run_chunk(study: Study, i: int, threads: int | None = None) -> ChunkResult:
    """Simulate chunk ``i`` of a study (its runs in one batch); the body of a Dask task too."""
    import pandas as pd

    ids = study.chunk_ids(i)
    b = simulate_batch([study.run_setup(r) for r in ids], features=study.features,
                       record=study.record, record_dt=study.record_dt, threads=threads)
    feats = study.table.iloc[ids].reset_index(drop=True)
    feats = pd.concat([feats, b.features.reset_index(drop=True)], axis=1)
    feats["status"] = b.status.astype(np.int64)
    feats["t_fail"] = b.t_fail
    # solver status of iterated schemes (HF Newton): 0 / 0.0 for closed-form steps
    feats["n_unconverged"] = b.n_unconverged.astype(np.int64)
    feats["worst_residual"] = b.worst_residual
    series = _series(ids, [b.records[k] for k in range(len(ids))]) if study.record else None
    return ChunkResult(feats, series, b.wall_time, b.sample_steps)


@dataclass
class StudySummary:
    """What :func:`run_study` did."""

    out: Path
    n_runs: int
    n_done_before: int
    n_run_now: int
    n_failed: int
    wall_time: float
    kernel_time: float
    sample_steps: int
    files: list[Path]

    @property
    def throughput(self) -> float:
        return self.sample_steps / self.kernel_time if self.kernel_time > 0 else math.inf


class _Committer:
    """Writes each finished chunk, keeps the tallies and drives the progress bar."""

    def __init__(self, out: Path, man: dict[str, Any], bar: Any,
                 on_chunk: Callable[[int], None] | None) -> None:
        self.out, self.man, self.bar, self.on_chunk = out, man, bar, on_chunk
        self.kernel, self.steps, self.failed, self.runs = 0.0, 0, 0, 0

    def __call__(self, i: int, r: ChunkResult) -> None:
        store.commit_chunk(self.out, self.man, i, r.features, r.series)
        self.kernel += r.kernel_time
        self.steps += r.sample_steps
        self.failed += int((r.features["status"] != 0).sum())
        self.runs += len(r.features)
        if self.bar is not None:
            self.bar.update(len(r.features))
        if self.on_chunk is not None:
            self.on_chunk(i)


def _run_dask(study: Study, todo: Sequence[int], scheduler: Any, workers: int | None,
              commit: _Committer) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:  # pragma: no cover - the dask extra is missing
        raise StudyError("--scheduler needs the dask extra: pip install 'servovalve[dask]'"
                         ) from None
    own = not isinstance(scheduler, Client)
    try:
        client = Client(scheduler, timeout="20s") if own else scheduler
    except (OSError, TimeoutError) as e:
        raise StudyError(f"cannot connect to the Dask scheduler at {scheduler!r}: {e}") from None
    try:
        if not todo:
            return
        shared = client.scatter(study, broadcast=True)  # shipped once, not once per task
        futures = {client.submit(run_chunk, shared, i, workers, pure=False,
                                 key=f"chunk-{i}-{study.hash[:8]}"): i for i in todo}
        for fut in as_completed(futures):
            commit(futures[fut], _result(fut, futures[fut]))
            fut.release()
    finally:
        if own:
            client.close()


def _result(fut: Any, i: int) -> ChunkResult:
    """A task's result; a lost worker or a failed task is a one-line error."""
    try:
        return fut.result()
    except StudyError:
        raise
    except Exception as e:  # KilledWorker, CommClosedError, a worker's exception
        first = (str(e).strip().splitlines() or [""])[0]
        raise StudyError(f"the Dask task of chunk {i} failed ({type(e).__name__}: {first}); the "
                         "chunks already written are kept: resume the study with --resume"
                         ) from None


def _progress_bar(study: Study, done_before: int) -> Any:
    from tqdm import tqdm

    return tqdm(total=study.n_runs, initial=done_before, unit="run", desc=study.name,
                dynamic_ncols=True)


def run_study(study: Study, out: str | Path, *, resume: bool = False, workers: int | None = None,
              scheduler: str | Any | None = None, progress: bool = False,
              on_chunk: Callable[[int], None] | None = None,
              notify: Notify | None = None) -> StudySummary:
    """Run (or resume) a study into directory ``out``.

    Parameters
    ----------
    study : Study
    out : path
        Output directory (see ``servovalve.study.store`` for its layout). It is locked
        (``servovalve.study.lock``) while the study runs: a second process refuses, naming
        the first.
    resume : bool
        Continue a study started in ``out``: chunks whose parts match their checksums are kept,
        the others (missing, uncommitted, damaged) computed. Without it a non-empty ``out`` is
        refused.
    workers : int, optional
        Local: numba threads per chunk (default all cores). With a scheduler: passed to each
        task (threads per task on the worker; default the worker's cores).
    scheduler : str or distributed.Client, optional
        Address of a Dask scheduler (``tcp://host:8786``) or a Client: one task per chunk,
        results gathered as they complete and written here.
    progress : bool
        tqdm progress bar over runs.
    on_chunk : callable, optional
        Called with the chunk index after each chunk is committed (tests, logging).
    notify : callable, optional
        Receives notices (stale lock taken over, damaged part to recompute); default: the
        ``servovalve.study`` logger.

    Raises
    ------
    StudyError
        One line naming the file and what to do (folder in use, not a study, changed study,
        damaged manifest, unreadable part).
    """
    out = Path(out)
    t_start = time.perf_counter()
    with lock_study(out, notify):
        man, todo = store.prepare_output(study, out, resume, notify)
        done_before = study.n_runs - sum(len(study.chunk_ids(i)) for i in todo)
        bar = _progress_bar(study, done_before) if progress else None
        commit = _Committer(out, man, bar, on_chunk)
        try:
            if scheduler is None:
                for i in todo:
                    commit(i, run_chunk(study, i, threads=workers))
            else:
                _run_dask(study, todo, scheduler, workers, commit)
        finally:
            if bar is not None:
                bar.close()
        files = store.finalize(study, out, man)
    return StudySummary(out, study.n_runs, done_before, commit.runs, commit.failed,
                        time.perf_counter() - t_start, commit.kernel, commit.steps, files)
