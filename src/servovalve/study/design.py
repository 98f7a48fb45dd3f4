"""Expansion of a study's design into runs: grid, sweep and seeded sample points, the design
table (one row per run id) and each run's (model, scenario).

Run ids are deterministic: models (outer) x design blocks in file order x points (grid: last
factor fastest; sweep: factor by factor, value by value; sample: draw order). Each sample block
draws from ``numpy.random.default_rng([seed, block_index])``, factor by factor, so blocks are
independent of each other and a grid does not depend on the seed.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from ..batch import prepare_run
from ..faults import FAULTS, apply_faults
from ..params import ParameterError

if TYPE_CHECKING:  # pragma: no cover
    from ..bench.scenario import Scenario
    from .spec import Block, Study

__all__ = ["block_points", "expand", "run_setup", "validate", "describe_run", "study_summary_rows"]


def _draw(rng: np.random.Generator, d: dict[str, Any], n: int) -> np.ndarray:
    """``n`` draws of one sample factor."""
    kind = d["dist"]
    if kind == "uniform":
        return rng.uniform(d["low"], d["high"], n)
    if kind == "loguniform":
        return np.exp(rng.uniform(math.log(d["low"]), math.log(d["high"]), n))
    if kind == "normal":
        return rng.normal(d["mean"], d["std"], n)
    return np.asarray(d["values"])[rng.integers(0, len(d["values"]), n)]


def block_points(block: Block, seed: int, index: int) -> list[tuple[str, dict[str, float]]]:
    """(swept factor or "", {factor path: value}) for every point of a block, in order."""
    paths = [f.path for f in block.factors]
    if block.type == "grid":
        return [("", dict(zip(paths, combo, strict=True)))
                for combo in itertools.product(*block.values)]
    if block.type == "sweep":
        return [(p, {p: v}) for p, vals in zip(paths, block.values, strict=True) for v in vals]
    rng = np.random.default_rng([seed, index])  # one stream per block: blocks independent
    cols = [_draw(rng, d, block.n) for d in block.dists]
    return [("", {p: float(c[i]) for p, c in zip(paths, cols, strict=True)})
            for i in range(block.n)]


def _unsupported(point: dict[str, float], model: str, mode: str) -> str | None:
    """Why a point's faults have no meaning for ``model`` (None: they all have one)."""
    for path, v in point.items():
        if path.startswith("fault.") and v != FAULTS[path[6:]].healthy:
            why = FAULTS[path[6:]].supports(model, mode)
            if why:
                return why
    return None


def _rows(study: Study) -> tuple[list[dict[str, Any]], int]:
    """Design rows of every run (before run ids), and the number of skipped runs."""
    base = {f.path: f.base_value(study.scenario) for f in study.factors}
    points = [(bi, b.type, sw, pt) for bi, b in enumerate(study.blocks)
              for sw, pt in b.points(study.seed, bi)]
    mode = study.gains or study.scenario.gains_mode
    rows, skipped = [], 0
    for m in study.models:
        for bi, btype, sw, pt in points:
            why = _unsupported(pt, m, mode)
            if why and study.unsupported == "skip":
                skipped += 1
                continue
            if why:
                raise ParameterError(f"{why} (study.unsupported = \"skip\" drops such runs)")
            rows.append({"model": m, "block": bi, "design": btype, "sweep": sw,
                         **{p: pt.get(p, v) for p, v in base.items()}})
    return rows, skipped


def expand(study: Study):
    """Design table (pandas, one row per run: run_id, model, block, design, sweep, factor
    values, ``severity.<fault>`` of every fault factor) and the number of skipped runs."""
    import pandas as pd

    rows, skipped = _rows(study)
    if not rows:
        raise ParameterError("the design expands to no run")
    df = pd.DataFrame(rows)
    df.insert(0, "run_id", np.arange(len(df), dtype=np.int64))
    for f in study.factors:
        if f.is_fault:
            df[f"severity.{f.name}"] = [FAULTS[f.name].severity_of(v) for v in df[f.path]]
    return df, skipped


def describe_run(row: Any, study: Study) -> str:
    """``run 17 (block 1, sample; C5q; fault.friction = 2.1, ...)`` for error messages."""
    values = ", ".join(f"{f.path} = {float(row[f.path]):g}" for f in study.factors)
    return (f"run {int(row['run_id'])} (block {int(row['block'])}, {row['design']}; "
            f"{row['model']}; {values})")


def run_setup(study: Study, run_id: int, table: Any) -> tuple[str, Scenario]:
    """(model, scenario) of one run: parameters first, then faults (deviations from them)."""
    row = table.iloc[run_id]
    over: dict[str, dict[str, float]] = {}
    faults: dict[str, float] = {}
    for f in study.factors:
        if f.is_fault:
            faults[f.name] = float(row[f.path])
        else:
            sec, key = f.path.split(".", 1)
            over.setdefault(sec, {})[key] = float(row[f.path])
    try:
        sc = study.scenario.updated(over) if over else study.scenario
        sc = apply_faults(sc, faults, model=row["model"], gains=study.gains)
    except ParameterError as e:
        raise ParameterError(f"{describe_run(row, study)}: {e}") from None
    if study.gains and study.gains != sc.gains_mode:
        sc = dataclasses.replace(sc, gains_mode=study.gains)
    return str(row["model"]), sc


def validate(study: Study) -> None:
    """Build every run exactly as a single run would be built (scenario, faults, then the
    batch's own preparation), so that a jointly invalid combination fails now, naming the run,
    its block and the parameter, not when its chunk comes up."""
    table = study.table
    for run_id in range(len(table)):
        model, sc = run_setup(study, run_id, table)
        try:
            prepare_run(model, sc, study.gains)
        except ParameterError as e:
            raise ParameterError(f"{describe_run(table.iloc[run_id], study)}: {e}") from None


def study_summary_rows(study: Study) -> list[dict[str, Any]]:
    """Rows for a printed overview of the design (block, type, factors, points)."""
    return [{"block": i, "type": b.type, "points": len(b.points(study.seed, i)),
             "factors": ", ".join(f.path for f in b.factors)}
            for i, b in enumerate(study.blocks)]
