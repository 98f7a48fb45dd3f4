"""Studies: parameter grids, one-at-a-time sweeps and seeded random samples of faults and
parameters, run in batches and written incrementally to a columnar dataset that survives a kill.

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

See ``docs/studies.md`` for every key. Run ids are deterministic: models (outer) × scenario ×
design blocks in file order × points (grid in factor order, last factor fastest; samples in draw
order). A study is executed in chunks of consecutive run ids; each chunk is written atomically
as ``parts/features-NNNNN.parquet`` (and ``parts/series-NNNNN.parquet``), so a killed study
resumes (``resume=True``) by skipping the chunks whose part files are complete.
"""

from __future__ import annotations

import copy
import dataclasses
import datetime
import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .batch import DEFAULT_FEATURES, Feature, feature_from_dict, simulate_batch
from .bench.scenario import SECTIONS, Scenario, load_scenario
from .faults import FAULTS, apply_faults, get_fault
from .io import atomic_write
from .params import ParameterError
from .valves.registry import get_model

__all__ = ["Study", "load_study", "study_names", "run_study", "load_results", "StudyData",
           "StudyError"]

FORMAT = 1
_TOP = {"study", "overrides", "design", "features", "record", "plot"}
_STUDY_KEYS = {"name", "description", "models", "scenario", "gains", "seed", "chunk_size",
               "unsupported"}
_DESIGN_TYPES = ("grid", "sweep", "sample")
_DISTS = {"uniform": ("low", "high"), "loguniform": ("low", "high"),
          "normal": ("mean", "std"), "choice": ("values",)}


class StudyError(ParameterError):
    """A study cannot start or resume (output directory, manifest, changed study file)."""


# --------------------------------------------------------------------------------------------
# Factors
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Factor:
    """A varied quantity: ``fault.<name>`` or a scenario parameter ``<section>.<key>``."""

    path: str

    @property
    def is_fault(self) -> bool:
        return self.path.startswith("fault.")

    @property
    def name(self) -> str:
        return self.path.split(".", 1)[1]

    @property
    def unit(self) -> str:
        if self.is_fault:
            return FAULTS[self.name].unit
        sec, key = self.path.split(".", 1)
        f = {x.name: x for x in dataclasses.fields(SECTIONS[sec])}[key]
        return f.metadata["unit"]

    @classmethod
    def parse(cls, path: str, where: str) -> Factor:
        if not isinstance(path, str) or "." not in path:
            raise ParameterError(f"{where}: factor {path!r} must be 'fault.<mode>' or "
                                 "'<section>.<parameter>' (e.g. 'jack.mass')")
        sec, key = path.split(".", 1)
        if sec == "fault":
            get_fault(key)  # names the known modes on error
            return cls(f"fault.{key.strip().lower()}")
        if sec not in SECTIONS:
            raise ParameterError(f"{where}: factor {path!r}: unknown section {sec!r}; known: "
                                 f"fault, {', '.join(SECTIONS)}")
        names = [f.name for f in dataclasses.fields(SECTIONS[sec])]
        if key not in names:
            raise ParameterError(f"{where}: factor {path!r}: unknown parameter {sec}.{key}; "
                                 f"known: {', '.join(names)}")
        if isinstance(SECTIONS[sec].__dataclass_fields__[key].default, bool):
            raise ParameterError(f"{where}: factor {path!r} is a switch, not a number")
        return cls(path)

    def base_value(self, sc: Scenario) -> float:
        if self.is_fault:
            return FAULTS[self.name].healthy
        sec, key = self.path.split(".", 1)
        if sec == "gains":
            return float(sc.gains_overrides.get(key, getattr(sc.valve().gains, key)))
        return float(getattr(getattr(sc, sec), key))


def _number_list(v: Any, where: str) -> list[float]:
    if isinstance(v, int | float) and not isinstance(v, bool):
        v = [v]
    if not isinstance(v, list) or not v:
        raise ParameterError(f"{where} must be a non-empty list of numbers")
    out = []
    for i, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
            raise ParameterError(f"{where}[{i}] = {x!r} must be a finite number")
        out.append(float(x))
    return out


def _values(factor: Factor, spec: Any, where: str) -> list[float]:
    """Explicit values of a grid or sweep factor."""
    if isinstance(spec, dict):
        keys = set(spec)
        if keys == {"values"}:
            return _number_list(spec["values"], f"{where}.values")
        if keys == {"severity"}:
            if not factor.is_fault:
                raise ParameterError(f"{where}.severity: only fault.* factors have a severity")
            sev = _number_list(spec["severity"], f"{where}.severity")
            return [FAULTS[factor.name].value_at(s) for s in sev]
        if keys in ({"linspace"}, {"logspace"}):
            k = next(iter(keys))
            a = spec[k]
            if not (isinstance(a, list) and len(a) == 3):
                raise ParameterError(f"{where}.{k} = {a!r}: give [start, stop, n]")
            lo, hi = _number_list(a[:2], f"{where}.{k}")
            n = a[2]
            if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                raise ParameterError(f"{where}.{k}[2] = {n!r} must be a whole number >= 1")
            if k == "logspace":
                if lo <= 0 or hi <= 0:
                    raise ParameterError(f"{where}.logspace needs start, stop > 0")
                return np.geomspace(lo, hi, n).tolist()
            return np.linspace(lo, hi, n).tolist()
        raise ParameterError(f"{where}: give a list of values or one of {{values = [...]}}, "
                             f"{{severity = [...]}}, {{linspace = [a, b, n]}}, "
                             f"{{logspace = [a, b, n]}} (got keys {', '.join(sorted(keys))})")
    return _number_list(spec, where)


@dataclass(frozen=True)
class Block:
    """One design block: ``grid``, ``sweep`` (one factor at a time) or ``sample``."""

    type: str
    factors: tuple[Factor, ...]
    values: tuple[tuple[float, ...], ...] = ()  # grid / sweep
    dists: tuple[dict[str, Any], ...] = ()  # sample
    n: int = 0

    def points(self, seed: int, index: int) -> list[tuple[str, dict[str, float]]]:
        """(swept factor or "", {factor path: value}) for every point, in order."""
        if self.type == "grid":
            return [("", dict(zip((f.path for f in self.factors), combo, strict=True)))
                    for combo in itertools.product(*self.values)]
        if self.type == "sweep":
            return [(f.path, {f.path: v}) for f, vals in zip(self.factors, self.values,
                                                             strict=True) for v in vals]
        rng = np.random.default_rng([seed, index])  # one stream per block: blocks independent
        cols = []
        for f, d in zip(self.factors, self.dists, strict=True):
            kind = d["dist"]
            if kind == "uniform":
                cols.append(rng.uniform(d["low"], d["high"], self.n))
            elif kind == "loguniform":
                cols.append(np.exp(rng.uniform(math.log(d["low"]), math.log(d["high"]),
                                               self.n)))
            elif kind == "normal":
                cols.append(rng.normal(d["mean"], d["std"], self.n))
            else:
                cols.append(np.asarray(d["values"])[rng.integers(0, len(d["values"]), self.n)])
            del f
        return [("", {f.path: float(c[i]) for f, c in zip(self.factors, cols, strict=True)})
                for i in range(self.n)]


def _dist(factor: Factor, spec: Any, where: str) -> dict[str, Any]:
    if not isinstance(spec, dict) or "dist" not in spec:
        raise ParameterError(f"{where} must be a table with dist = \"uniform\" | "
                             f"\"loguniform\" | \"normal\" | \"choice\"")
    kind = spec["dist"]
    if kind not in _DISTS:
        raise ParameterError(f"{where}.dist = {kind!r}: choose one of {', '.join(_DISTS)}")
    need = set(_DISTS[kind])
    d = dict(spec)
    if factor.is_fault and kind in ("uniform", "loguniform"):
        f = FAULTS[factor.name]
        d.setdefault("low", min(f.healthy, f.severe))
        d.setdefault("high", max(f.healthy, f.severe))
    bad = sorted(set(d) - need - {"dist"})
    if bad:
        raise ParameterError(f"unknown key(s) {where}.{', '.join(bad)} for dist = {kind!r}; "
                             f"known: {', '.join(sorted(need))}")
    missing = sorted(need - set(d))
    if missing:
        raise ParameterError(f"{where}: dist = {kind!r} needs {', '.join(missing)}")
    if kind == "choice":
        d["values"] = _number_list(d["values"], f"{where}.values")
        return d
    a, b = ("mean", "std") if kind == "normal" else ("low", "high")
    for k in (a, b):
        x = d[k]
        if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
            raise ParameterError(f"{where}.{k} = {x!r} must be a finite number")
        d[k] = float(x)
    if kind == "normal" and d["std"] < 0:
        raise ParameterError(f"{where}.std = {d['std']:g} must be >= 0")
    if kind != "normal" and not d["low"] < d["high"]:
        raise ParameterError(f"{where}: need low < high (got {d['low']:g}, {d['high']:g})")
    if kind == "loguniform" and d["low"] <= 0:
        raise ParameterError(f"{where}.low = {d['low']:g}: loguniform needs low > 0")
    return d


def _block(i: int, tab: Any) -> Block:
    where = f"design[{i}]"
    if not isinstance(tab, dict):
        raise ParameterError(f"{where} must be a table ([[design]])")
    bad = sorted(set(tab) - {"type", "factors", "n"})
    if bad:
        raise ParameterError(f"unknown key(s) {where}.{', '.join(bad)}; known: factors, n, type")
    kind = tab.get("type")
    if kind not in _DESIGN_TYPES:
        raise ParameterError(f"{where}.type = {kind!r}: choose one of {', '.join(_DESIGN_TYPES)}")
    facs = tab.get("factors")
    if not isinstance(facs, dict) or not facs:
        raise ParameterError(f"{where}.factors must be a non-empty table of factor = values")
    factors = tuple(Factor.parse(k, f"{where}.factors") for k in facs)
    if len({f.path for f in factors}) != len(factors):
        raise ParameterError(f"{where}.factors names a factor twice")
    if kind == "sample":
        n = tab.get("n")
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ParameterError(f"{where}.n = {n!r}: a sample block needs n = whole number >= 1")
        dists = tuple(_dist(f, v, f"{where}.factors.{f.path}")
                      for f, v in zip(factors, facs.values(), strict=True))
        return Block(kind, factors, dists=dists, n=n)
    if "n" in tab:
        raise ParameterError(f"{where}.n: only sample blocks take n")
    values = tuple(tuple(_values(f, v, f"{where}.factors.{f.path}"))
                   for f, v in zip(factors, facs.values(), strict=True))
    return Block(kind, factors, values=values)


# --------------------------------------------------------------------------------------------
# The study
# --------------------------------------------------------------------------------------------


@dataclass
class Study:
    """A validated study (build with :func:`load_study` or :meth:`from_text`).

    Attributes
    ----------
    name, description : str
    models : list of str
    scenario : Scenario
        Base scenario with ``[overrides]`` applied.
    gains : str or None
        Simplified-model gains mode (``None``: the scenario's).
    seed : int
    chunk_size : int
    unsupported : {"error", "skip"}
        What to do with a (model, fault) pair that has no meaning.
    blocks : list of Block
    features : tuple of Feature
    record : tuple of str
        Recorded signals (may be empty).
    record_dt : float or None
    plot : dict
    text : str
        The study file's text; ``hash`` covers it and the referenced scenario file.
    """

    name: str
    description: str
    models: list[str]
    scenario: Scenario
    gains: str | None
    seed: int
    chunk_size: int
    unsupported: str
    blocks: list[Block]
    features: tuple[Feature, ...]
    record: tuple[str, ...]
    record_dt: float | None
    plot: dict[str, Any]
    text: str
    hash: str
    skipped: int = 0
    _table: Any = field(default=None, repr=False)

    # ---- construction ------------------------------------------------------------------
    @classmethod
    def from_text(cls, text: str, where: str = "<study>", base_dir: Path | None = None) -> Study:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ParameterError(f"{where}: not valid TOML: {e}") from None
        h = hashlib.sha256(text.encode())
        bad = sorted(set(data) - _TOP)
        if bad:
            raise ParameterError(f"{where}: unknown section(s) {', '.join(bad)}; known: "
                                 f"{', '.join(sorted(_TOP))}")
        head = data.get("study")
        if not isinstance(head, dict):
            raise ParameterError(f"{where}: missing [study] table (name, models, scenario, ...)")
        bad = sorted(set(head) - _STUDY_KEYS)
        if bad:
            raise ParameterError(f"{where}: unknown key(s) study.{', study.'.join(bad)}; known: "
                                 f"{', '.join(sorted(_STUDY_KEYS))}")
        name = head.get("name")
        if not isinstance(name, str) or not name.strip():
            raise ParameterError(f"{where}: study.name must be a non-empty string")
        models = head.get("models", ["C5q"])
        if isinstance(models, str):
            models = [models]
        if not isinstance(models, list) or not models:
            raise ParameterError(f"{where}: study.models must be a list of model names")
        mnames = []
        for i, m in enumerate(models):
            try:
                mnames.append(get_model(m).name)
            except ParameterError as e:
                raise ParameterError(f"{where}: study.models[{i}]: {e}") from None
        if len(set(mnames)) != len(mnames):
            raise ParameterError(f"{where}: study.models lists a model twice")
        sc_ref = head.get("scenario", "paper")
        if not isinstance(sc_ref, str):
            raise ParameterError(f"{where}: study.scenario must be a scenario name or path")
        sc, sc_bytes = _resolve_scenario(sc_ref, base_dir, where)
        h.update(sc_bytes)
        over = data.get("overrides", {})
        if not isinstance(over, dict):
            raise ParameterError(f"{where}: [overrides] must be a table like a scenario file")
        if over:
            try:
                sc = sc.updated(copy.deepcopy(over))
            except ParameterError as e:
                raise ParameterError(f"{where}: [overrides]: {e}") from None
        gains = head.get("gains")
        if gains is not None and gains not in ("analytic", "fit"):
            raise ParameterError(f"{where}: study.gains = {gains!r}: choose analytic or fit")
        seed = head.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ParameterError(f"{where}: study.seed = {seed!r} must be a whole number >= 0")
        chunk = head.get("chunk_size", 64)
        if isinstance(chunk, bool) or not isinstance(chunk, int) or not 1 <= chunk <= 100_000:
            raise ParameterError(f"{where}: study.chunk_size = {chunk!r} must be a whole "
                                 "number in [1, 100000]")
        unsupported = head.get("unsupported", "error")
        if unsupported not in ("error", "skip"):
            raise ParameterError(f"{where}: study.unsupported = {unsupported!r}: choose "
                                 "error or skip")
        design = data.get("design")
        if not isinstance(design, list) or not design:
            raise ParameterError(f"{where}: no [[design]] block (grid, sweep or sample)")
        try:
            blocks = [_block(i, t) for i, t in enumerate(design)]
        except ParameterError as e:
            raise ParameterError(f"{where}: {e}") from None
        feats_tab = data.get("features")
        if feats_tab is None:
            feats = DEFAULT_FEATURES
        else:
            if not isinstance(feats_tab, dict) or not feats_tab:
                raise ParameterError(f"{where}: [features] must be a table of name = "
                                     "{ kind = ..., signal = ... }")
            try:
                feats = tuple(feature_from_dict(k, v) for k, v in feats_tab.items())
            except ParameterError as e:
                raise ParameterError(f"{where}: {e}") from None
        rec = data.get("record", {})
        if not isinstance(rec, dict):
            raise ParameterError(f"{where}: [record] must be a table (signals, dt)")
        bad = sorted(set(rec) - {"signals", "dt"})
        if bad:
            raise ParameterError(f"{where}: unknown key(s) record.{', record.'.join(bad)}; "
                                 "known: dt, signals")
        signals = rec.get("signals", [])
        if not isinstance(signals, list) or not all(isinstance(s, str) for s in signals):
            raise ParameterError(f"{where}: record.signals must be a list of signal names")
        rdt = rec.get("dt")
        if rdt is not None and (isinstance(rdt, bool) or not isinstance(rdt, int | float) or
                                not rdt > 0):
            raise ParameterError(f"{where}: record.dt = {rdt!r} must be a time > 0 [s]")
        from .batch import _record_rows

        try:
            signals = _record_rows(signals)[0]
        except ParameterError as e:
            raise ParameterError(f"{where}: {e}") from None
        plot = data.get("plot", {})
        if not isinstance(plot, dict):
            raise ParameterError(f"{where}: [plot] must be a table")
        bad = sorted(set(plot) - {"kind", "features", "file"})
        if bad:
            raise ParameterError(f"{where}: unknown key(s) plot.{', plot.'.join(bad)}; known: "
                                 "features, file, kind")
        if plot:
            if plot.get("kind") != "fault_signatures":
                raise ParameterError(f"{where}: plot.kind = {plot.get('kind')!r}: the only "
                                     "figure is \"fault_signatures\"")
            fnames = {f.name for f in feats}
            for i, fn in enumerate(plot.get("features", [f.name for f in feats][:3])):
                if fn not in fnames:
                    raise ParameterError(f"{where}: plot.features[{i}] = {fn!r} is not a "
                                         f"feature of the study ({', '.join(sorted(fnames))})")
        st = cls(name.strip(), str(head.get("description", "")), mnames, sc, gains, seed, chunk,
                 unsupported, blocks, feats, tuple(signals),
                 None if rdt is None else float(rdt), plot, text, h.hexdigest())
        try:
            _ = st.table  # expand and validate every run now, not in the middle of the study
        except ParameterError as e:
            raise ParameterError(f"{where}: {e}") from None
        return st

    # ---- expansion ---------------------------------------------------------------------
    @property
    def factors(self) -> list[Factor]:
        seen: dict[str, Factor] = {}
        for b in self.blocks:
            for f in b.factors:
                seen.setdefault(f.path, f)
        return list(seen.values())

    @property
    def table(self):
        """Design table (pandas): one row per run, ``run_id`` 0..N-1 in execution order."""
        if self._table is None:
            self._table = self._expand()
        return self._table

    @property
    def n_runs(self) -> int:
        return len(self.table)

    @property
    def n_chunks(self) -> int:
        return -(-self.n_runs // self.chunk_size)

    def chunk_ids(self, i: int) -> np.ndarray:
        return np.arange(i * self.chunk_size, min(self.n_runs, (i + 1) * self.chunk_size))

    def _expand(self):
        import pandas as pd

        facs = self.factors
        base = {f.path: f.base_value(self.scenario) for f in facs}
        rows = []
        self.skipped = 0
        points = [(bi, b.type, sw, pt) for bi, b in enumerate(self.blocks)
                  for sw, pt in b.points(self.seed, bi)]
        mode = self.gains or self.scenario.gains_mode
        for m in self.models:
            for bi, btype, sw, pt in points:
                why = None
                for path, v in pt.items():
                    if path.startswith("fault.") and v != FAULTS[path[6:]].healthy:
                        why = why or FAULTS[path[6:]].supports(m, mode)
                if why:
                    if self.unsupported == "skip":
                        self.skipped += 1
                        continue
                    raise ParameterError(f"{why} (study.unsupported = \"skip\" drops such runs)")
                row = {"model": m, "block": bi, "design": btype, "sweep": sw}
                for f in facs:
                    row[f.path] = pt.get(f.path, base[f.path])
                rows.append(row)
        if not rows:
            raise ParameterError("the design expands to no run")
        df = pd.DataFrame(rows)
        df.insert(0, "run_id", np.arange(len(df), dtype=np.int64))
        for f in facs:
            if f.is_fault:
                df[f"severity.{f.name}"] = [FAULTS[f.name].severity_of(v) for v in df[f.path]]
        # validate up front, per model, the first run and each factor's extreme values (alone),
        # so that a bad range fails before the study starts, not in its middle
        for m in df["model"].unique():
            sub = df[df["model"] == m]
            picks = {int(sub.index[0])}
            for f in facs:
                picks.add(int(sub[f.path].idxmin()))
                picks.add(int(sub[f.path].idxmax()))
            for i in sorted(picks):
                self.run_setup(i, df)
        return df

    def run_setup(self, run_id: int, table=None) -> tuple[str, Scenario]:
        """(model, scenario) of one run: parameters first, then faults (deviations)."""
        df = self.table if table is None else table
        row = df.iloc[int(run_id)]
        over: dict[str, dict[str, float]] = {}
        faults: dict[str, float] = {}
        for f in self.factors:
            v = float(row[f.path])
            if f.is_fault:
                faults[f.name] = v
            else:
                sec, key = f.path.split(".", 1)
                over.setdefault(sec, {})[key] = v
        try:
            sc = self.scenario.updated(over) if over else self.scenario
            sc = apply_faults(sc, faults, model=row["model"], gains=self.gains)
        except ParameterError as e:
            raise ParameterError(f"run {int(run_id)} ({row['model']}, "
                                 f"{_describe(row, self.factors)}): {e}") from None
        if self.gains and self.gains != sc.gains_mode:
            sc = dataclasses.replace(sc, gains_mode=self.gains)
        return str(row["model"]), sc

    # ---- execution of one chunk (local or on a Dask worker) ----------------------------
    def run_chunk(self, i: int, threads: int | None = None):
        """Simulate chunk ``i`` (its runs in one batch).

        Returns
        -------
        features : DataFrame
            Design rows of the chunk + feature columns + ``status``, ``t_fail``.
        series : DataFrame or None
            Long table (run_id, t, recorded signals), if the study records any.
        kernel_time : float
            Wall time of the compiled calls [s].
        sample_steps : int
            Runs × solver steps computed.
        """
        import pandas as pd

        ids = self.chunk_ids(i)
        runs = [self.run_setup(r) for r in ids]
        b = simulate_batch(runs, features=self.features, record=self.record,
                           record_dt=self.record_dt, threads=threads)
        feats = self.table.iloc[ids].reset_index(drop=True)
        feats = pd.concat([feats, b.features.reset_index(drop=True)], axis=1)
        feats["status"] = b.status.astype(np.int64)
        feats["t_fail"] = b.t_fail
        series = None
        if self.record:
            parts = []
            for k, r in enumerate(ids):
                rec = b.records[k]
                d = {"run_id": np.full(rec["t"].size, r, dtype=np.int64)}
                d.update(rec)
                parts.append(pd.DataFrame(d))
            series = pd.concat(parts, ignore_index=True)
        return feats, series, b.wall_time, b.sample_steps

    def manifest(self) -> dict[str, Any]:
        from . import __version__

        return {
            "format": FORMAT, "study": self.name, "description": self.description,
            "hash": self.hash, "n_runs": self.n_runs, "n_chunks": self.n_chunks,
            "chunk_size": self.chunk_size, "models": self.models, "seed": self.seed,
            "skipped_unsupported": getattr(self, "skipped", 0),
            "factors": {f.path: f.unit for f in self.factors},
            "features": {f.name: {**f.to_dict(), "unit": f.unit, "meaning": f.describe()}
                         for f in self.features},
            "record": {"signals": list(self.record), "dt": self.record_dt},
            "servovalve_version": __version__,
        }


def _describe(row, factors) -> str:
    return ", ".join(f"{f.path} = {float(row[f.path]):g}" for f in factors)


def _resolve_scenario(ref: str, base_dir: Path | None, where: str) -> tuple[Scenario, bytes]:
    shipped = resources.files("servovalve.scenarios")
    cand = shipped.joinpath(f"{ref}.toml")
    if "/" not in ref and not ref.endswith(".toml") and cand.is_file():
        data = cand.read_bytes()
        return load_scenario(None) if ref == "paper" else _scenario_from_bytes(data, ref), data
    p = Path(ref)
    if not p.is_absolute() and base_dir is not None:
        p = base_dir / p
    if not p.is_file():
        raise ParameterError(f"{where}: study.scenario = {ref!r}: no shipped scenario of that "
                             f"name and no file {str(p)!r}")
    return load_scenario(p), p.read_bytes()


def _scenario_from_bytes(data: bytes, where: str) -> Scenario:
    try:
        return Scenario.from_dict(tomllib.loads(data.decode()))
    except tomllib.TOMLDecodeError as e:
        raise ParameterError(f"{where}: not valid TOML: {e}") from None


def study_names() -> list[str]:
    """Names of the studies shipped with the package."""
    return sorted(p.name[:-5] for p in resources.files("servovalve.studies").iterdir()
                  if p.name.endswith(".toml"))


def load_study(ref: str | Path) -> Study:
    """Load a study from a file path or the name of a shipped study (``fault_signatures``)."""
    p = Path(ref)
    if p.is_file():
        return Study.from_text(p.read_text(), str(p), p.parent)
    name = str(ref)
    if name.endswith(".toml") or "/" in name:
        raise ParameterError(f"study file {name!r} does not exist")
    res = resources.files("servovalve.studies").joinpath(f"{name}.toml")
    if not res.is_file():
        raise ParameterError(f"{name!r} is neither a study file nor a shipped study; shipped: "
                             f"{', '.join(study_names())}")
    return Study.from_text(res.read_text(), f"{name}.toml", None)


# --------------------------------------------------------------------------------------------
# Output directory, resume, execution
# --------------------------------------------------------------------------------------------

MANIFEST = "manifest.json"
PARTS = "parts"


def _part(out: Path, kind: str, i: int) -> Path:
    return out / PARTS / f"{kind}-{i:05d}.parquet"


def _chunk_complete(study: Study, out: Path, i: int) -> bool:
    """A chunk is complete when its features part (written last) holds exactly its run ids and
    its series part exists when series are recorded."""
    import pyarrow.parquet as pq

    f = _part(out, "features", i)
    if not f.is_file():
        return False
    try:
        ids = pq.read_table(f, columns=["run_id"]).column(0).to_numpy()
        if study.record:
            s = _part(out, "series", i)
            if not s.is_file():
                return False
            sids = np.unique(pq.read_table(s, columns=["run_id"]).column(0).to_numpy())
            if not np.array_equal(sids, study.chunk_ids(i)):
                return False
    except Exception:  # unreadable (cannot happen with atomic writes, but never trust it)
        return False
    return np.array_equal(ids, study.chunk_ids(i))


def _write_json(path: Path, data: dict[str, Any]) -> None:
    atomic_write(path, json.dumps(data, indent=2, sort_keys=False) + "\n")


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


def prepare_output(study: Study, out: Path, resume: bool) -> tuple[dict[str, Any], list[int]]:
    """Create or check the output directory; returns (manifest, chunks still to run)."""
    out = Path(out)
    exists = out.exists()
    if exists and not out.is_dir():
        raise StudyError(f"--out {str(out)!r} is a file, not a directory")
    nonempty = exists and any(out.iterdir())
    man_path = out / MANIFEST
    if nonempty and not resume:
        raise StudyError(f"output directory {str(out)!r} is not empty; pass --resume to continue "
                         "the study there, or choose another --out")
    if nonempty:
        if not man_path.is_file():
            raise StudyError(f"cannot resume: {str(out)!r} has no {MANIFEST} (not a study "
                             "output directory)")
        try:
            man = json.loads(man_path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise StudyError(f"cannot resume: {man_path} is unreadable: {e}") from None
        if man.get("hash") != study.hash:
            raise StudyError(
                f"cannot resume: the study file (or its scenario) changed since the study in "
                f"{str(out)!r} was started (hash {str(man.get('hash'))[:12]}… there, "
                f"{study.hash[:12]}… now); start it in a new --out directory")
        for tmp in (out / PARTS).glob(".*.tmp*") if (out / PARTS).is_dir() else []:
            tmp.unlink(missing_ok=True)  # leftovers of writes cut short by a kill
        todo = [i for i in range(study.n_chunks) if not _chunk_complete(study, out, i)]
        return man, todo
    (out / PARTS).mkdir(parents=True, exist_ok=True)
    atomic_write(out / "study.toml", study.text)
    atomic_write(out / "design.parquet", lambda p: study.table.to_parquet(p, index=False))
    man = study.manifest()
    man.update({"created": _now(), "completed": None})
    _write_json(man_path, man)
    return man, list(range(study.n_chunks))


def _write_chunk(out: Path, i: int, feats, series) -> None:
    if series is not None:  # series first: the features part marks the chunk complete
        atomic_write(_part(out, "series", i), lambda p: series.to_parquet(p, index=False))
    atomic_write(_part(out, "features", i), lambda p: feats.to_parquet(p, index=False))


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


def run_study(study: Study, out: str | Path, *, resume: bool = False, workers: int | None = None,
              scheduler: str | Any | None = None, progress: bool = False,
              on_chunk: Callable[[int], None] | None = None) -> StudySummary:
    """Run (or resume) a study into directory ``out``.

    Parameters
    ----------
    study : Study
    out : path
        Output directory: ``study.toml``, ``manifest.json``, ``design.parquet``,
        ``parts/features-NNNNN.parquet`` (+ ``series-NNNNN``), and at the end
        ``features.parquet`` / ``features.csv`` (all runs, sorted by run id).
    resume : bool
        Continue a study started in ``out`` (skip complete chunks). Without it a non-empty
        ``out`` is refused.
    workers : int, optional
        Local: numba threads per chunk (default all cores). With a scheduler: passed to each
        task (threads per task on the worker; default the worker's cores).
    scheduler : str or distributed.Client, optional
        Address of a Dask scheduler (``tcp://host:8786``) or a Client: one task per chunk,
        results gathered as they complete and written here.
    progress : bool
        tqdm progress bar over runs.
    on_chunk : callable, optional
        Called with the chunk index after each chunk is written (tests, logging).
    """
    import time

    out = Path(out)
    t_start = time.perf_counter()
    man, todo = prepare_output(study, out, resume)
    done_before = study.n_runs - sum(len(study.chunk_ids(i)) for i in todo)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=study.n_runs, initial=done_before, unit="run", desc=study.name,
                   dynamic_ncols=True)
    stats = {"kernel": 0.0, "steps": 0, "failed": 0, "runs": 0}

    def commit(i: int, feats, series, wall: float, steps: int) -> None:
        _write_chunk(out, i, feats, series)
        stats["kernel"] += wall
        stats["steps"] += steps
        stats["failed"] += int((feats["status"] != 0).sum())
        stats["runs"] += len(feats)
        if bar is not None:
            bar.update(len(feats))
        if on_chunk is not None:
            on_chunk(i)

    try:
        if scheduler is None:
            for i in todo:
                commit(i, *study.run_chunk(i, threads=workers))
        else:
            _run_dask(study, todo, scheduler, workers, commit)
    finally:
        if bar is not None:
            bar.close()
    files = finalize(study, out, man)
    return StudySummary(out, study.n_runs, done_before, stats["runs"], stats["failed"],
                        time.perf_counter() - t_start, stats["kernel"], stats["steps"], files)


def _dask_chunk(study: Study, i: int, threads: int | None):
    """Task body on a Dask worker: one chunk of runs through the batch kernel."""
    return study.run_chunk(i, threads=threads)


def _run_dask(study: Study, todo: Sequence[int], scheduler, workers, commit) -> None:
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
        st = client.scatter(study, broadcast=True)  # shipped once, not once per task
        futs = {client.submit(_dask_chunk, st, i, workers, pure=False, key=f"chunk-{i}-"
                              f"{study.hash[:8]}"): i for i in todo}
        for fut in as_completed(futs):
            commit(futs[fut], *fut.result())
            fut.release()
    finally:
        if own:
            client.close()


def finalize(study: Study, out: Path, man: dict[str, Any] | None = None) -> list[Path]:
    """After the last chunk: consolidated ``features.parquet`` / ``.csv``, manifest completed,
    and the study's figure if it asks for one. Returns the files written."""
    files: list[Path] = []
    if not all(_chunk_complete(study, out, i) for i in range(study.n_chunks)):
        return files
    data = load_results(out)
    files.append(atomic_write(out / "features.parquet",
                              lambda p: data.features.to_parquet(p, index=False)))
    files.append(atomic_write(out / "features.csv",
                              lambda p: data.features.to_csv(p, index=False,
                                                             float_format="%.9g")))
    if study.plot:
        from .plotting import plot_fault_signatures

        name = study.plot.get("file", f"{study.name}.png")
        path = out / name
        plot_fault_signatures(data.features, study, path=path,
                              features=study.plot.get("features"))
        files.append(path)
    man = dict(man or json.loads((out / MANIFEST).read_text()))
    man["completed"] = man.get("completed") or _now()
    man["n_failed"] = int((data.features["status"] != 0).sum())
    _write_json(out / MANIFEST, man)
    return files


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


def load_results(out: str | Path) -> StudyData:
    """Load every complete part of a study directory as one dataset (works mid-study too)."""
    import pandas as pd

    out = Path(out)
    man_path = out / MANIFEST
    if not man_path.is_file():
        raise StudyError(f"{str(out)!r} is not a study output directory (no {MANIFEST})")
    man = json.loads(man_path.read_text())
    fparts = sorted((out / PARTS).glob("features-*.parquet"))
    if fparts:
        feats = pd.concat([pd.read_parquet(p) for p in fparts], ignore_index=True)
        feats = feats.sort_values("run_id", kind="stable").reset_index(drop=True)
    else:
        feats = pd.read_parquet(out / "design.parquet").iloc[:0]
    series = None
    if man.get("record", {}).get("signals"):
        sparts = [out / PARTS / p.name.replace("features-", "series-") for p in fparts]
        sparts = [p for p in sparts if p.is_file()]
        if sparts:
            series = pd.concat([pd.read_parquet(p) for p in sparts], ignore_index=True)
    return StudyData(feats, series, man)


def study_summary_rows(study: Study) -> list[dict[str, Any]]:
    """Rows for a printed overview of the design (block, type, factors, points)."""
    rows = []
    for i, b in enumerate(study.blocks):
        n = len(b.points(study.seed, i))
        rows.append({"block": i, "type": b.type, "points": n,
                     "factors": ", ".join(f.path for f in b.factors)})
    return rows

