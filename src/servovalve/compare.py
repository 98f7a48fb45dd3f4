"""Model comparison: every model on the same scenario and valve, metrics against a reference.

The simplified models are set up for the reference HF valve (gains from its geometry, analytic or
fitted), so differences are those of the models, not of their parameters.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from .bench import Result, Scenario, default_scenario, simulate
from .valves.registry import ValveModel, get_model, model_names

__all__ = ["Comparison", "compare", "error_metrics", "METRIC_SIGNALS"]

METRIC_SIGNALS = ("XJ", "DXJ", "P12")
_UNITS = {"XJ": "m", "DXJ": "m/s", "P12": "Pa"}


def error_metrics(res: Result, ref: Result, signals: Sequence[str] = METRIC_SIGNALS
                  ) -> dict[str, float]:
    """RMS and max absolute error of ``signals`` of ``res`` against ``ref`` (same time base).

    Returns
    -------
    dict
        ``{"rms_XJ": [m], "max_XJ": [m], ...}``.
    """
    if res.t.shape != ref.t.shape or not np.allclose(res.t, ref.t, rtol=0, atol=1e-12):
        raise ValueError("results must share the same time base (same dt and record_dt)")
    out = {}
    for s in signals:
        e = res[s] - ref[s]
        out[f"rms_{s}"] = float(np.sqrt(np.mean(e * e)))
        out[f"max_{s}"] = float(np.max(np.abs(e)))
    return out


@dataclass
class Comparison:
    """Results of several models on one scenario, with a reference.

    Attributes
    ----------
    results : dict of str -> Result
        By model name (the reference included).
    reference : str
        Reference model name.
    gains_mode : str
        ``analytic`` or ``fit``.
    scenario : Scenario
    """

    results: dict[str, Result]
    reference: str
    gains_mode: str
    scenario: Scenario

    def table(self):
        """pandas DataFrame, one row per model: errors vs reference, wall time, speed."""
        import pandas as pd

        ref = self.results[self.reference]
        rows = []
        for name, r in self.results.items():
            row = {"model": name}
            row.update(error_metrics(r, ref))
            row.update({
                "wall_time_s": r.wall_time,
                "steps_per_s": r.steps_per_second,
                "real_time_factor": r.real_time_factor,
                "cost_vs_reference": r.wall_time / ref.wall_time if ref.wall_time > 0 else np.nan,
            })
            rows.append(row)
        return pd.DataFrame(rows)

    def to_markdown(self) -> str:
        """The comparison table in Markdown, with units."""
        df = self.table()
        head = ("| model | RMS XJ [mm] | max XJ [mm] | RMS DXJ [m/s] | max DXJ [m/s] | "
                "RMS P12 [MPa] | max P12 [MPa] | wall [ms] | steps/s | real-time × |\n"
                "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n")
        lines = []
        for _, r in df.iterrows():
            lines.append(
                f"| {r['model']}{' (ref)' if r['model'] == self.reference else ''} "
                f"| {r['rms_XJ'] * 1e3:.3f} | {r['max_XJ'] * 1e3:.3f} "
                f"| {r['rms_DXJ']:.4f} | {r['max_DXJ']:.4f} "
                f"| {r['rms_P12'] / 1e6:.3f} | {r['max_P12'] / 1e6:.3f} "
                f"| {r['wall_time_s'] * 1e3:.2f} | {r['steps_per_s']:.3g} "
                f"| {r['real_time_factor']:.0f} |"
            )
        sc = self.scenario
        note = (f"Scenario `{sc.name}`: t_end = {sc.numerics.t_end:g} s, "
                f"dt = {sc.numerics.dt:g} s, "
                f"recorded every {sc.rec_every * sc.numerics.dt:g} s; reference {self.reference}; "
                f"simplified gains: {self.gains_mode}. Errors are against the reference over the "
                "whole run; wall time is the compiled loop only (warm), one core.\n")
        return note + "\n" + head + "\n".join(lines) + "\n"


def compare(models: Iterable[str | ValveModel] | None = None, reference: str = "HF",
            gains: str = "analytic", scenario: Scenario | None = None,
            progress: bool = False, warm: bool = True) -> Comparison:
    """Run ``models`` (default: all) and the reference on one scenario.

    Parameters
    ----------
    models : iterable of str, optional
        Model names; the reference is added if missing.
    reference : str
        Reference model (default HF).
    gains : {"analytic", "fit"}
        How the simplified models' gains are derived from the HF valve.
    scenario : Scenario, optional
        Default: the paper's.
    warm : bool
        Run each model once on a short horizon first so that timings exclude compilation and
        cache loading.
    """
    sc = scenario or default_scenario()
    names = [get_model(m).name for m in (models or model_names())]
    ref = get_model(reference).name
    if ref not in names:
        names.append(ref)
    valve = sc.valve(gains)
    if warm:
        short = sc.updated(numerics={"t_end": min(sc.numerics.t_end, 10 * sc.numerics.dt)})
        for n in names:
            simulate(n, short, valve=valve)
    results = {n: simulate(n, sc, valve=valve, progress=progress, gains=gains) for n in names}
    return Comparison(results, ref, gains, sc)
