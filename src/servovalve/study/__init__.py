"""Studies: parameter grids, one-at-a-time sweeps and seeded random samples of faults and
parameters, run in batches and written incrementally to a checksummed columnar dataset that
survives a kill at any moment.

A study file (TOML) names the model(s), the scenario, the design and what to keep::

    [study]
    name = "leak_and_friction"
    models = ["C5q", "HF"]
    scenario = "paper"            # shipped scenario name or a path relative to this file
    seed = 1                      # seeded sampling: same seed, same dataset
    chunk_size = 64               # runs per part file / per Dask task

    [overrides.numerics]          # applied to the scenario for every run
    t_end = 0.5

    [[design]]
    type = "grid"                 # cartesian product
    [design.factors]
    "fault.leakage" = { severity = [0.0, 0.5, 1.0] }
    "jack.mass" = [8.0, 12.0]

    [[design]]
    type = "sample"
    n = 20
    [design.factors]
    "fault.friction" = { dist = "uniform", low = 1.0, high = 3.0 }

    [features]
    e_rms = { kind = "rms", signal = "E" }

    [record]                      # optional decimated time series
    signals = ["XJ", "P12"]
    dt = 1e-3

See ``docs/studies.md`` for every key. The package has one module per concept:

* :mod:`.spec` — the study file format: :class:`Factor`, :class:`Block`, :class:`Study`;
* :mod:`.design` — expansion into runs (grid, sweep, seeded samples), each run's scenario, and
  the validation of every run before the first chunk;
* :mod:`.runners` — one chunk through the batch kernel, locally or on Dask; :func:`run_study`;
* :mod:`.store` — the output directory: manifest, checksummed parts, resume, :func:`verify`,
  :func:`load_results`, :func:`finalize`;
* :mod:`.lock` — the exclusive lock of a study folder (stale locks taken over).
"""

from __future__ import annotations

from .design import study_summary_rows
from .runners import ChunkResult, StudySummary, run_chunk, run_study
from .spec import Block, Factor, Study, StudyError, load_study, study_names
from .store import (
    FORMAT,
    MANIFEST,
    PARTS,
    StudyData,
    VerifyReport,
    finalize,
    load_results,
    prepare_output,
    verify,
)

__all__ = ["Study", "load_study", "study_names", "run_study", "load_results", "StudyData",
           "StudyError", "StudySummary", "Factor", "Block", "verify", "VerifyReport",
           "finalize", "prepare_output", "run_chunk", "ChunkResult", "study_summary_rows",
           "FORMAT", "MANIFEST", "PARTS"]
