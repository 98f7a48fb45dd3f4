"""Model comparison: every model on the same scenario and valve, metrics against a reference.

The simplified models are set up for the reference HF valve (gains from its geometry, analytic or
fitted), so differences are those of the models, not of their parameters.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from .bench import Result, Scenario, default_scenario, simulate
from .valves.registry import ValveModel, get_model, model_names

__all__ = ["Comparison", "compare", "error_metrics", "run_status", "METRIC_SIGNALS"]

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


def run_status(res: Result) -> tuple[bool, str]:
    """(ok, text) of a run's solver status: ``(True, "ok")``, or False with what went wrong
    (``"12 of 100000 steps unconverged (worst residual 3.1e+03 Pa)"``)."""
    st = res.status
    name = st.get("status", "ok")
    if name != "ok":
        return False, str(name)
    n = int(st.get("n_unconverged", 0))
    if n:
        return False, (f"{n} of {res.n_steps} steps unconverged (worst residual "
                       f"{float(st.get('worst_residual', float('nan'))):.3g} Pa)")
    return True, "ok"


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
        """pandas DataFrame, one row per model: errors vs reference, wall time, speed, solver
        status (``status`` "ok" or what went wrong, ``n_unconverged``, ``worst_residual_pa``)."""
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
                "status": run_status(r)[1],
                "n_unconverged": int(r.status.get("n_unconverged", 0)),
                "worst_residual_pa": float(r.status.get("worst_residual", 0.0)),
            })
            rows.append(row)
        return pd.DataFrame(rows)

    def to_markdown(self) -> str:
        """The comparison table in Markdown, with units."""
        df = self.table()
        head = ("| model | RMS XJ [mm] | max XJ [mm] | RMS DXJ [m/s] | max DXJ [m/s] | "
                "RMS P12 [MPa] | max P12 [MPa] | wall [ms] | steps/s | real-time × | status |\n"
                "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n")
        lines = []
        for _, r in df.iterrows():
            lines.append(
                f"| {r['model']}{' (ref)' if r['model'] == self.reference else ''} "
                f"| {r['rms_XJ'] * 1e3:.3f} | {r['max_XJ'] * 1e3:.3f} "
                f"| {r['rms_DXJ']:.4f} | {r['max_DXJ']:.4f} "
                f"| {r['rms_P12'] / 1e6:.3f} | {r['max_P12'] / 1e6:.3f} "
                f"| {r['wall_time_s'] * 1e3:.2f} | {r['steps_per_s']:.3g} "
                f"| {r['real_time_factor']:.0f} "
                f"| {r['status'] if r['status'] == 'ok' else '**NOT OK**: ' + r['status']} |"
            )
        sc = self.scenario
        note = (f"Scenario `{sc.name}`: t_end = {sc.numerics.t_end:g} s, "
                f"dt = {sc.numerics.dt:g} s, "
                f"recorded every {sc.rec_every * sc.numerics.dt:g} s; reference {self.reference}; "
                f"simplified gains: {self.gains_mode}. Errors are against the reference over the "
                "whole run; wall time is the compiled loop only (warm: compilation and first-call "
                "overhead excluded), one core.\n")
        bad = [n for n, r in self.results.items() if not run_status(r)[0]]
        if bad:
            ref_bad = (f" The reference {self.reference} itself is not converged: every error "
                       "below is suspect." if self.reference in bad else "")
            note += (f"\n**Warning**: {', '.join(bad)} did not converge at every step (status "
                     f"column); their rows are not to be trusted.{ref_bad}\n")
        for name, r in self.results.items():  # a run's own warning (a step too coarse, ...)
            if r.status.get("warning"):
                note += f"\n**Warning** ({name}): {r.status['warning']}\n"
        return note + "\n" + head + "\n".join(lines) + "\n"


def compare(models: Iterable[str | ValveModel] | None = None, reference: str = "HF",
            gains: str = "analytic", scenario: Scenario | None = None,
            progress: bool = False, warm: bool = True,
            on_model: Callable[[int, int, str, Result | None, float], None] | None = None
            ) -> Comparison:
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
    on_model : callable, optional
        Progress: called as ``on_model(i, n, name, None, 0.0)`` before model ``i`` of ``n``
        runs and ``on_model(i, n, name, result, setup_s)`` after, ``setup_s`` the time of its
        set-up, compilation and warm-up [s] (not in ``result.wall_time``).

    Examples
    --------
    >>> from servovalve.compare import compare
    >>> cmp = compare(models=["C5", "C5q", "SQ"], reference="HF")
    >>> cmp.table()[["model", "rms_XJ", "rms_P12"]]    # RMS errors [m], [Pa]
    >>> print(cmp.to_markdown())
    """
    sc = scenario or default_scenario()
    names = [get_model(m).name for m in (models or model_names())]
    ref = get_model(reference).name
    if ref not in names:
        names.append(ref)
    # simplified gains only when a model uses them (HF runs valves they cannot represent)
    valve = (sc.valve(gains) if any(get_model(n).strategy.needs_gains for n in names)
             else None)
    short = sc.updated(numerics={"t_end": min(sc.numerics.t_end, 10 * sc.numerics.dt)})
    results = {}
    for i, n in enumerate(names, 1):
        if on_model is not None:
            on_model(i, len(names), n, None, 0.0)
        t0 = time.perf_counter()
        if warm:  # each model warmed just before its timed run
            simulate(n, short, valve=valve)
        res = simulate(n, sc, valve=valve, progress=progress, gains=gains)
        results[n] = res
        if on_model is not None:
            on_model(i, len(names), n, res, time.perf_counter() - t0 - res.wall_time)
    return Comparison(results, ref, gains, sc)
