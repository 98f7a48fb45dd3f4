"""``servovalve diagnose``: which fault, how severe, and the trend over records
(docs/diagnose.md).

Registered on the ``servovalve`` group in :mod:`servovalve.cli`. Exit 0 whatever the verdict;
1 for a user error (bad record, unknown fault, a monitor that refuses).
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
    scenario_option,
    set_option,
)


def _pairs(ctx, param, value):
    from .fit import _pairs as pairs

    return pairs(ctx, param, value)


@click.command("diagnose")
@click.argument("record", metavar="RECORD", required=False,
                type=click.Path(dir_okay=False, path_type=Path))
@click.option("--trend", "trend_dir", default=None,
              type=click.Path(file_okay=False, dir_okay=True, exists=True, path_type=Path),
              help="Diagnose every record (CSV/Parquet) of this folder, file names in time "
                   "order, and fit the severity trend and the time to the limit.")
@click.option("--model", "-m", "model", default="SQ", show_default=True,
              help="Monitor model (see servovalve models).")
@click.option("--faults", default="all", show_default=True, metavar="all|a,b,...",
              help="Fault modes to examine (servovalve.faults names); all: every mode that "
                   "does not act on a measured input.")
@click.option("--baseline", default=None, type=click.Path(dir_okay=False, exists=True,
                                                          path_type=Path),
              help="A healthy record of the same unit on the same inputs: its residual "
                   "(model error, the unit's spread) is removed from RECORD's.")
@scenario_option
@datasheet_option
@set_option
@click.option("--dt", type=FiniteFloat.of("numerics.dt"), default=None,
              help="Monitor solver step [s] (default 1e-4 s).")
@click.option("--noise", callback=_pairs, default=None, metavar="SIGNAL=SIGMA,...",
              help="Known noise σ per signal (SI), e.g. xj=2e-5,i_a=1e-5 (default: estimated).")
@click.option("--calibration", default="auto", show_default=True, metavar="auto|none|FILE",
              help="Detection calibration: auto (cached, computed once per input sequence on "
                   "healthy reference records), none (uncalibrated χ² threshold), or a file "
                   "written by the API (Calibration.save).")
@click.option("--alpha", type=FiniteFloat(lo=0.0, lo_open=True, hi=0.25), default=0.005,
              show_default=True, help="False-alarm rate per record the threshold is set for.")
@click.option("--out", "out", required=True,
              type=click.Path(file_okay=False, dir_okay=True, path_type=Path),
              help="Output folder (new or empty; --force replaces a previous output).")
@force_option
@cli_errors
def diagnose_cmd(record, trend_dir, model, faults, baseline, scenario_file, datasheet_file,
                 sets, dt, noise, calibration, alpha, out, force):
    """Diagnose RECORD (CSV/Parquet with the columns `servovalve simulate` writes, i_a when the
    current is measured) -> DIR/diagnosis.csv (fault, verdict, severity, ci_low, ci_high,
    unit), hypotheses.csv, report.md, signals.png, residuals.png. With --trend DIR_OF_RECORDS:
    DIR/trend.csv, trend.md, trend.png."""
    from .. import diagnose as dg
    from ..io import OutputFolder, OutputFolderError

    if (record is None) == (trend_dir is None):
        raise click.UsageError("give either RECORD or --trend DIR_OF_RECORDS")
    sc = cli_scenario(scenario_file, sets=sets, datasheet=datasheet_file)
    try:
        OutputFolder.open(out, "diagnose", force=force)
    except OutputFolderError as exc:
        raise click.ClickException(str(exc)) from None
    headless_pyplot()
    cal = None if calibration.lower() == "none" else calibration
    kw = dict(model=model, faults=faults, scenario=sc, noise=noise, dt=dt, calibration=cal,
              alpha=alpha)
    try:
        if trend_dir is not None:
            tr = dg.trend(trend_dir, baseline=baseline, **kw)
            paths = tr.write(out, force=True)
            click.echo(f"trend over {len(tr.records)} records of {trend_dir}")
            for f, v in tr.fits.items():
                click.echo(f"  {f}: slope {v['slope']:.4g}/record, limit {v['limit']:.4g}, "
                           f"{v['records_to_limit']:.3g} records to the limit (95 % "
                           f"{v['ttl_low']:.3g} .. {v['ttl_high']:.3g})")
        else:
            d = dg.diagnose(record, baseline=baseline, **kw)
            paths = d.write(out, force=True)
            click.echo(d.verdict)
            for r in d.table.itertuples():
                click.echo(f"  {r.fault:16s} {r.verdict:9s} {r.severity:.4g} {r.unit} "
                           f"({r.ci_low:.4g} .. {r.ci_high:.4g})")
            for name, why in d.refused.items():
                click.echo(f"warning: {name} not examined: {why}", err=True)
    except ParameterError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(f"wrote {', '.join(str(p) for p in paths.values())}")
