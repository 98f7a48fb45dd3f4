"""``servovalve fit``: identify model parameters from a measured record (docs/identify.md).

Registered on the ``servovalve`` group in :mod:`servovalve.cli`; uses :mod:`.options`. Exit
codes: 0 the fit is ok; 3 the fit was written but its status is not ok (not converged, not
identifiable, at a bound: the warnings say why); 1 a user error (bad data, unknown parameter,
...).
"""

from __future__ import annotations

from pathlib import Path

import click

from ..params import ParameterError
from .options import (
    FiniteFloat,
    cli_errors,
    cli_scenario,
    datasheet_option,
    force_option,
    headless_pyplot,
    model_option,
    scenario_option,
    set_option,
)

#: Exit code of a fit that was written but whose status is not "ok".
EXIT_NOT_OK = 3


def _pairs(ctx, param, value) -> dict[str, float] | None:
    """``xj=1,p12=0.5`` -> {"xj": 1.0, "p12": 0.5}."""
    if value is None:
        return None
    out = {}
    for item in str(value).split(","):
        key, sep, val = item.partition("=")
        try:
            if not sep or not key.strip():
                raise ValueError
            out[key.strip()] = float(val)
        except ValueError:
            raise click.BadParameter(f"{item.strip()!r}: expected SIGNAL=NUMBER, e.g. "
                                     "xj=1,p12=0.5", ctx, param) from None
    return out


def _names(ctx, param, value) -> list[str] | None:
    if value is None:
        return None
    names = [s.strip() for s in str(value).split(",") if s.strip()]
    if not names:
        raise click.BadParameter("give at least one name", ctx, param)
    return names


@click.command("fit")
@click.argument("data", metavar="DATA", type=click.Path(dir_okay=False, path_type=Path))
@model_option("Valve model to fit (see servovalve models).")
@click.option("--free", "free", required=True, callback=_names, metavar="P1,P2,...",
              help="Parameters to fit, section.name as in `servovalve params` (e.g. "
                   "jack.mass,gains.gq); bounded by their declared ranges.")
@scenario_option
@datasheet_option
@set_option
@click.option("--dt", type=FiniteFloat.of("numerics.dt"), default=None,
              help="Solver step [s] or with a unit (default: the scenario's).")
@click.option("--signals", callback=_names, default=None, metavar="xj,p12,...",
              help="Measured outputs to fit (default: every one in DATA: xj, dxj, p12, p1, p2, "
                   "xs).")
@click.option("--weights", callback=_pairs, default=None, metavar="SIGNAL=W,...",
              help="Extra weight per signal on its normalised residual, e.g. xj=1,p12=0.5.")
@click.option("--noise", callback=_pairs, default=None, metavar="SIGNAL=SIGMA,...",
              help="Known noise standard deviation per signal (SI), instead of the estimate.")
@click.option("--normalise", type=click.Choice(["auto", "noise", "range"]), default="auto",
              show_default=True,
              help="Divide residuals by each signal's noise estimate, its range, or the noise "
                   "unless the signal looks noise-free (auto).")
@click.option("--inputs", type=click.Choice(["auto", "linear", "hold"]), default="auto",
              show_default=True,
              help="Measured inputs between samples: auto (a jump between constant runs is a "
                   "step at the first sample showing the new value, other changes linear; "
                   "exact for a `simulate` record whose steps lie on its recording grid), "
                   "linear (every change interpolated) or hold (each value held until the "
                   "next sample).")
@click.option("--starts", type=click.IntRange(min=1), default=1, show_default=True,
              help="Starting points: the scenario's values, then seeded random ones (each "
                   "costs about as much as the first).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the random starts.")
@click.option("--spread", type=FiniteFloat(lo=0.0, lo_open=True, hi=10.0), default=1.0,
              show_default=True,
              help="Random starts within a factor 10**SPREAD (log parameters) or ±SPREAD x 50 % "
                   "(linear ones) of the start.")
@click.option("--max-nfev", type=click.IntRange(min=1), default=None,
              help="Evaluations per start (default 30 + 15 x parameters).")
@click.option("--out", "out", required=True,
              type=click.Path(file_okay=False, dir_okay=True, path_type=Path),
              help="Output folder (new or empty; --force replaces a previous output).")
@force_option
@cli_errors
def fit(data, model, free, scenario_file, datasheet_file, sets, dt, signals, weights, noise,
        normalise, inputs, starts, seed, spread, max_nfev, out, force):
    """Fit free parameters of a model to a measured record DATA (CSV or Parquet with the columns
    `servovalve simulate` writes) -> DIR/fit.csv, correlation.csv, residuals.csv, overlay.png,
    residuals.png, report.md and fitted.toml (a scenario that reproduces the fitted run).

    The model runs on the measured inputs (t_s, com_m or i_a, fr_n, psr_pa) at the scenario's
    step and is compared with the measured outputs at their sample times. Exit code 3: the fit
    was written but is not trustworthy (not converged, not identifiable, at a bound).
    """
    from ..identify import identify
    from ..io import OutputFolder, OutputFolderError

    sc = cli_scenario(scenario_file, sets=sets, datasheet=datasheet_file)
    # refuse an unusable output folder before the fit, not after it
    try:
        OutputFolder.open(out, "fit", force=force)
    except OutputFolderError as exc:
        raise click.ClickException(str(exc)) from None
    headless_pyplot()
    res = identify(data, model=model, free=free, scenario=sc, signals=signals, weights=weights,
                   normalise=normalise, noise=noise, starts=starts, seed=seed, spread=spread,
                   dt=dt, max_nfev=max_nfev, inputs=inputs)
    try:
        paths = res.write(out, force=True)
    except ParameterError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(f"fit of {res.model} to {res.source}: status {res.status}")
    width = max(len(n) for n in res.names)
    for p in res.parameters:
        lo, hi = res.ci[p.name]
        click.echo(f"  {p.name.ljust(width)}  {res.values[p.name]:.6g} {p.unit}  "
                   f"(95 % interval {lo:.4g} .. {hi:.4g})")
    for s in res.residual_stats:
        click.echo(f"  RMS residual {s['signal']}: {s['rms']:.4g} (normalisation "
                   f"{s['scale']:.3g})")
    click.echo(f"{res.n_evaluations} evaluations ({res.n_runs} runs in lanes) in "
               f"{res.wall_time:.2f} s; wrote {', '.join(str(p) for p in paths.values())}")
    for w in res.warnings:
        click.echo(f"warning: {w}", err=True)
    if not res.ok:
        click.echo(f"warning: fit status is '{res.status}': see {paths['report.md']}", err=True)
        raise SystemExit(EXIT_NOT_OK)
