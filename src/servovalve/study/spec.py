"""The study file format: factors, design blocks and the validated :class:`Study`.

Everything a study file can say is checked here, once, when the file is loaded: unknown
sections, keys, factors, distributions and signals are errors naming the key, and the whole
design is expanded and every run's scenario built (see :mod:`.design`) before anything runs.
"""

from __future__ import annotations

import copy
import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..bench.scenario import SECTIONS, Scenario, load_scenario
from ..faults import FAULTS, get_fault
from ..features import BATCH_SIGNALS, DEFAULT_FEATURES, Feature, feature_from_dict
from ..params import ParameterError
from ..valves.registry import get_model
from . import design

__all__ = ["StudyError", "Factor", "Block", "Study", "load_study", "study_names",
           "parse_block", "factor_values", "factor_distribution", "record_signals",
           "resolve_scenario", "reject_unknown"]

TOP_SECTIONS = ("design", "features", "overrides", "plot", "record", "study")
STUDY_KEYS = ("chunk_size", "description", "gains", "models", "name", "scenario", "seed",
              "unsupported")
DESIGN_TYPES = ("grid", "sweep", "sample")
DISTRIBUTIONS = {"uniform": ("low", "high"), "loguniform": ("low", "high"),
                 "normal": ("mean", "std"), "choice": ("values",)}
MAX_CHUNK = 100_000


class StudyError(ParameterError):
    """A study cannot start, resume or be read (output directory, manifest, lock, parts)."""


# --------------------------------------------------------------------------------------------
# Small checks shared by the parsers
# --------------------------------------------------------------------------------------------


def reject_unknown(table: dict[str, Any], known: Any, prefix: str) -> None:
    """Raise naming every key of ``table`` not in ``known`` (``prefix`` e.g. ``"study."``)."""
    bad = sorted(set(table) - set(known))
    if bad:
        raise ParameterError(f"unknown key(s) {prefix}{f', {prefix}'.join(bad)}; known: "
                             f"{', '.join(sorted(known))}")


def _finite(x: Any, where: str) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        raise ParameterError(f"{where} = {x!r} must be a finite number")
    return float(x)


def _whole(x: Any, where: str, lo: int, hi: int | None = None) -> int:
    if isinstance(x, bool) or not isinstance(x, int) or x < lo or (hi is not None and x > hi):
        span = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise ParameterError(f"{where} = {x!r} must be a whole number {span}")
    return x


def _number_list(v: Any, where: str) -> list[float]:
    if isinstance(v, int | float) and not isinstance(v, bool):
        v = [v]
    if not isinstance(v, list) or not v:
        raise ParameterError(f"{where} must be a non-empty list of numbers")
    return [_finite(x, f"{where}[{i}]") for i, x in enumerate(v)]


# --------------------------------------------------------------------------------------------
# Factors and their values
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
        return SECTIONS[sec].__dataclass_fields__[key].metadata["unit"]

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
        fields = SECTIONS[sec].__dataclass_fields__
        if key not in fields:
            raise ParameterError(f"{where}: factor {path!r}: unknown parameter {sec}.{key}; "
                                 f"known: {', '.join(fields)}")
        if isinstance(fields[key].default, bool):
            raise ParameterError(f"{where}: factor {path!r} is a switch, not a number")
        return cls(path)

    def base_value(self, sc: Scenario) -> float:
        """Value of the factor in scenario ``sc`` (a fault's healthy value)."""
        if self.is_fault:
            return FAULTS[self.name].healthy
        sec, key = self.path.split(".", 1)
        if sec == "gains":
            return float(sc.gains_overrides.get(key, getattr(sc.valve().gains, key)))
        return float(getattr(getattr(sc, sec), key))


def _spaced(factor_where: str, kind: str, a: Any) -> list[float]:
    """``{linspace = [a, b, n]}`` or ``{logspace = [a, b, n]}``."""
    where = f"{factor_where}.{kind}"
    if not (isinstance(a, list) and len(a) == 3):
        raise ParameterError(f"{where} = {a!r}: give [start, stop, n]")
    lo, hi = _number_list(a[:2], where)
    n = _whole(a[2], f"{where}[2]", 1)
    if kind == "linspace":
        return np.linspace(lo, hi, n).tolist()
    if lo <= 0 or hi <= 0:
        raise ParameterError(f"{where} needs start, stop > 0")
    return np.geomspace(lo, hi, n).tolist()


def factor_values(factor: Factor, spec: Any, where: str) -> list[float]:
    """Explicit values of a grid or sweep factor."""
    if not isinstance(spec, dict):
        return _number_list(spec, where)
    keys = set(spec)
    if keys == {"values"}:
        return _number_list(spec["values"], f"{where}.values")
    if keys == {"severity"}:
        if not factor.is_fault:
            raise ParameterError(f"{where}.severity: only fault.* factors have a severity")
        sev = _number_list(spec["severity"], f"{where}.severity")
        return [FAULTS[factor.name].value_at(s) for s in sev]
    if keys in ({"linspace"}, {"logspace"}):
        kind = keys.pop()
        return _spaced(where, kind, spec[kind])
    raise ParameterError(f"{where}: give a list of values or one of {{values = [...]}}, "
                         f"{{severity = [...]}}, {{linspace = [a, b, n]}}, "
                         f"{{logspace = [a, b, n]}} (got keys {', '.join(sorted(keys))})")


def _dist_bounds(d: dict[str, Any], kind: str, where: str) -> None:
    """Check (and convert to float) the numbers of a continuous distribution, in place."""
    a, b = ("mean", "std") if kind == "normal" else ("low", "high")
    for k in (a, b):
        d[k] = _finite(d[k], f"{where}.{k}")
    if kind == "normal" and d["std"] < 0:
        raise ParameterError(f"{where}.std = {d['std']:g} must be >= 0")
    if kind != "normal" and not d["low"] < d["high"]:
        raise ParameterError(f"{where}: need low < high (got {d['low']:g}, {d['high']:g})")
    if kind == "loguniform" and d["low"] <= 0:
        raise ParameterError(f"{where}.low = {d['low']:g}: loguniform needs low > 0")


def factor_distribution(factor: Factor, spec: Any, where: str) -> dict[str, Any]:
    """The distribution of a sample factor, e.g. ``{dist = "uniform", low = 1, high = 3}``;
    a fault's uniform bounds default to its healthy and severe values."""
    if not isinstance(spec, dict) or "dist" not in spec:
        raise ParameterError(f"{where} must be a table with dist = \"uniform\" | "
                             f"\"loguniform\" | \"normal\" | \"choice\"")
    kind = spec["dist"]
    if kind not in DISTRIBUTIONS:
        raise ParameterError(f"{where}.dist = {kind!r}: choose one of "
                             f"{', '.join(DISTRIBUTIONS)}")
    need = set(DISTRIBUTIONS[kind])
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
    else:
        _dist_bounds(d, kind, where)
    return d


# --------------------------------------------------------------------------------------------
# Design blocks
# --------------------------------------------------------------------------------------------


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
        return design.block_points(self, seed, index)


def parse_block(i: int, tab: Any) -> Block:
    """Block ``i`` of the ``[[design]]`` array."""
    where = f"design[{i}]"
    if not isinstance(tab, dict):
        raise ParameterError(f"{where} must be a table ([[design]])")
    reject_unknown(tab, ("type", "factors", "n"), f"{where}.")
    kind = tab.get("type")
    if kind not in DESIGN_TYPES:
        raise ParameterError(f"{where}.type = {kind!r}: choose one of {', '.join(DESIGN_TYPES)}")
    specs = tab.get("factors")
    if not isinstance(specs, dict) or not specs:
        raise ParameterError(f"{where}.factors must be a non-empty table of factor = values")
    factors = tuple(Factor.parse(k, f"{where}.factors") for k in specs)
    if len({f.path for f in factors}) != len(factors):
        raise ParameterError(f"{where}.factors names a factor twice")
    pairs = [(f, v, f"{where}.factors.{f.path}") for f, v in zip(factors, specs.values(),
                                                                  strict=True)]
    if kind == "sample":
        n = tab.get("n")
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ParameterError(f"{where}.n = {n!r}: a sample block needs n = whole number >= 1")
        return Block(kind, factors, dists=tuple(factor_distribution(*p) for p in pairs), n=n)
    if "n" in tab:
        raise ParameterError(f"{where}.n: only sample blocks take n")
    return Block(kind, factors, values=tuple(tuple(factor_values(*p)) for p in pairs))


# --------------------------------------------------------------------------------------------
# The sections of a study file
# --------------------------------------------------------------------------------------------


def _parse_models(head: dict[str, Any]) -> list[str]:
    models = head.get("models", ["C5q"])
    if isinstance(models, str):
        models = [models]
    if not isinstance(models, list) or not models:
        raise ParameterError("study.models must be a list of model names")
    names = []
    for i, m in enumerate(models):
        try:
            names.append(get_model(m).name)
        except ParameterError as e:
            raise ParameterError(f"study.models[{i}]: {e}") from None
    if len(set(names)) != len(names):
        raise ParameterError("study.models lists a model twice")
    return names


def _scenario_from_bytes(data: bytes, where: str) -> Scenario:
    try:
        return Scenario.from_dict(tomllib.loads(data.decode()))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ParameterError(f"{where}: not valid TOML: {e}") from None


def resolve_scenario(ref: str, base_dir: Path | None) -> tuple[Scenario, bytes]:
    """A shipped scenario by name, or a scenario file (relative to ``base_dir``); with the
    file's bytes (they enter the study's hash)."""
    shipped = resources.files("servovalve.scenarios").joinpath(f"{ref}.toml")
    if "/" not in ref and not ref.endswith(".toml") and shipped.is_file():
        data = shipped.read_bytes()
        return load_scenario(None) if ref == "paper" else _scenario_from_bytes(data, ref), data
    p = Path(ref)
    if not p.is_absolute() and base_dir is not None:
        p = base_dir / p
    if not p.is_file():
        raise ParameterError(f"study.scenario = {ref!r}: no shipped scenario of that name and "
                             f"no file {str(p)!r}")
    return load_scenario(p), p.read_bytes()


def _parse_scenario(head: dict[str, Any], overrides: Any, base_dir: Path | None
                    ) -> tuple[Scenario, bytes]:
    ref = head.get("scenario", "paper")
    if not isinstance(ref, str):
        raise ParameterError("study.scenario must be a scenario name or path")
    sc, data = resolve_scenario(ref, base_dir)
    if not isinstance(overrides, dict):
        raise ParameterError("[overrides] must be a table like a scenario file")
    if overrides:
        try:
            sc = sc.updated(copy.deepcopy(overrides))
        except ParameterError as e:
            raise ParameterError(f"[overrides]: {e}") from None
    return sc, data


def _choice(head: dict[str, Any], key: str, default: Any, choices: tuple[Any, ...]) -> Any:
    v = head.get(key, default)
    if v not in choices:
        shown = " or ".join(str(c) for c in choices if c is not None)
        raise ParameterError(f"study.{key} = {v!r}: choose {shown}")
    return v


def _parse_design(data: dict[str, Any]) -> list[Block]:
    blocks = data.get("design")
    if not isinstance(blocks, list) or not blocks:
        raise ParameterError("no [[design]] block (grid, sweep or sample)")
    return [parse_block(i, t) for i, t in enumerate(blocks)]


def _parse_features(data: dict[str, Any]) -> tuple[Feature, ...]:
    tab = data.get("features")
    if tab is None:
        return DEFAULT_FEATURES
    if not isinstance(tab, dict) or not tab:
        raise ParameterError("[features] must be a table of name = "
                             "{ kind = ..., signal = ... }")
    return tuple(feature_from_dict(k, v) for k, v in tab.items())


def record_signals(names: Any) -> tuple[str, ...]:
    """Canonical names of the recorded signals (case-insensitive, each at most once)."""
    if not isinstance(names, list) or not all(isinstance(s, str) for s in names):
        raise ParameterError("record.signals must be a list of signal names")
    lookup = {k.lower(): k for k in BATCH_SIGNALS}
    out = []
    for s in names:
        if s.strip().lower() not in lookup:
            raise ParameterError(f"record.signals = {s!r}: unknown signal; choose one of "
                                 f"{', '.join(BATCH_SIGNALS)}")
        out.append(lookup[s.strip().lower()])
    if len(set(out)) != len(out):
        raise ParameterError(f"record.signals lists a signal twice: {names}")
    return tuple(out)


def _parse_record(data: dict[str, Any]) -> tuple[tuple[str, ...], float | None]:
    rec = data.get("record", {})
    if not isinstance(rec, dict):
        raise ParameterError("[record] must be a table (signals, dt)")
    reject_unknown(rec, ("signals", "dt"), "record.")
    dt = rec.get("dt")
    if dt is not None and (isinstance(dt, bool) or not isinstance(dt, int | float) or
                           not dt > 0):
        raise ParameterError(f"record.dt = {dt!r} must be a time > 0 [s]")
    return record_signals(rec.get("signals", [])), None if dt is None else float(dt)


def _parse_plot(data: dict[str, Any], features: tuple[Feature, ...]) -> dict[str, Any]:
    plot = data.get("plot", {})
    if not isinstance(plot, dict):
        raise ParameterError("[plot] must be a table")
    reject_unknown(plot, ("kind", "features", "file"), "plot.")
    if not plot:
        return plot
    if plot.get("kind") != "fault_signatures":
        raise ParameterError(f"plot.kind = {plot.get('kind')!r}: the only figure is "
                             "\"fault_signatures\"")
    names = [f.name for f in features]
    for i, name in enumerate(plot.get("features", names[:3])):
        if name not in names:
            raise ParameterError(f"plot.features[{i}] = {name!r} is not a feature of the study "
                                 f"({', '.join(sorted(names))})")
    return plot


def _parse_head(data: dict[str, Any]) -> dict[str, Any]:
    bad = sorted(set(data) - set(TOP_SECTIONS))
    if bad:
        raise ParameterError(f"unknown section(s) {', '.join(bad)}; known: "
                             f"{', '.join(TOP_SECTIONS)}")
    head = data.get("study")
    if not isinstance(head, dict):
        raise ParameterError("missing [study] table (name, models, scenario, ...)")
    reject_unknown(head, STUDY_KEYS, "study.")
    name = head.get("name")
    if not isinstance(name, str) or not name.strip():
        raise ParameterError("study.name must be a non-empty string")
    return head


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
        Recording interval [s].
    plot : dict
    text : str
        The study file's text.
    hash : str
        sha256 of the study file's text and of the referenced scenario file.
    skipped : int
        (model, fault) pairs dropped by ``unsupported = "skip"``.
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

    @classmethod
    def from_text(cls, text: str, where: str = "<study>", base_dir: Path | None = None) -> Study:
        """Parse and validate a study file's text, expanding and checking every run.

        Raises
        ------
        ParameterError
            Naming ``where`` and the key, or the run id, block and parameter of a bad run.
        """
        try:
            study = cls._parse(text, base_dir)
            design.validate(study)  # every run, now, not in the middle of the study
        except ParameterError as e:
            raise ParameterError(f"{where}: {e}") from None
        return study

    @classmethod
    def _parse(cls, text: str, base_dir: Path | None) -> Study:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ParameterError(f"not valid TOML: {e}") from None
        head = _parse_head(data)
        sc, sc_bytes = _parse_scenario(head, data.get("overrides", {}), base_dir)
        features = _parse_features(data)
        record, record_dt = _parse_record(data)
        return cls(
            name=head["name"].strip(), description=str(head.get("description", "")),
            models=_parse_models(head), scenario=sc,
            gains=_choice(head, "gains", None, (None, "analytic", "fit")),
            seed=_whole(head.get("seed", 0), "study.seed", 0),
            chunk_size=_whole(head.get("chunk_size", 64), "study.chunk_size", 1, MAX_CHUNK),
            unsupported=_choice(head, "unsupported", "error", ("error", "skip")),
            blocks=_parse_design(data), features=features, record=record,
            record_dt=record_dt, plot=_parse_plot(data, features), text=text,
            hash=hashlib.sha256(text.encode() + sc_bytes).hexdigest())

    # ---- the expanded design (see .design) ---------------------------------------------
    @property
    def factors(self) -> list[Factor]:
        """Every factor of the study, in order of first appearance."""
        seen: dict[str, Factor] = {}
        for b in self.blocks:
            for f in b.factors:
                seen.setdefault(f.path, f)
        return list(seen.values())

    @property
    def table(self):
        """Design table (pandas): one row per run, ``run_id`` 0..N-1 in execution order."""
        if self._table is None:
            self._table, self.skipped = design.expand(self)
        return self._table

    @property
    def n_runs(self) -> int:
        return len(self.table)

    @property
    def n_chunks(self) -> int:
        return -(-self.n_runs // self.chunk_size)

    def chunk_ids(self, i: int) -> np.ndarray:
        """Run ids of chunk ``i``: ``[i * chunk_size, (i + 1) * chunk_size)``."""
        return np.arange(i * self.chunk_size, min(self.n_runs, (i + 1) * self.chunk_size))

    def run_setup(self, run_id: int, table=None) -> tuple[str, Scenario]:
        """(model, scenario) of one run: parameters first, then faults (deviations)."""
        return design.run_setup(self, int(run_id), self.table if table is None else table)


def study_names() -> list[str]:
    """Names of the studies shipped with the package."""
    return sorted(p.name[:-5] for p in resources.files("servovalve.studies").iterdir()
                  if p.name.endswith(".toml"))


def load_study(ref: str | Path) -> Study:
    """Load a study from a file path or the name of a shipped study (``fault_signatures``)."""
    p = Path(ref)
    if p.is_file():
        try:
            text = p.read_text()
        except (OSError, UnicodeDecodeError) as e:
            raise ParameterError(f"cannot read study file {str(p)!r}: {e}") from None
        return Study.from_text(text, str(p), p.parent)
    name = str(ref)
    if name.endswith(".toml") or "/" in name:
        raise ParameterError(f"study file {name!r} does not exist")
    res = resources.files("servovalve.studies").joinpath(f"{name}.toml")
    if not res.is_file():
        raise ParameterError(f"{name!r} is neither a study file nor a shipped study; shipped: "
                             f"{', '.join(study_names())}")
    return Study.from_text(res.read_text(), f"{name}.toml", None)
