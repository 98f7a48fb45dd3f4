"""``servovalve fmu``: FMI 2.0 co-simulation export (docs/fmi.md)."""

from __future__ import annotations

from pathlib import Path

import click

from .options import (
    cli_errors,
    cli_scenario,
    datasheet_option,
    gains_option,
    model_option,
    scenario_option,
    set_option,
)

# --------------------------------------------------------------------------------------------
# fmu: FMI 2.0 co-simulation export (docs/fmi.md)
# --------------------------------------------------------------------------------------------


@click.command()
@model_option()
@scenario_option
@datasheet_option
@set_option
@click.option("--component", type=click.Choice(["bench", "valve"]), default="bench",
              show_default=True,
              help="bench: inputs com, fr, psr -> xj, dxj, p12, xs (and p1, p2 for the models "
                   "with port pressures); valve: the valve law alone (spool or current, port "
                   "pressures or flow -> flows or P12; docs/fmi.md lists them per model).")
@click.option("--valve-input", type=click.Choice(["spool", "current"]), default="spool",
              show_default=True,
              help="Valve FMU: the spool position is the input, or the current (EHSV inside).")
@gains_option
@click.option("--out", "out", required=True, metavar="FILE.fmu",
              type=click.Path(dir_okay=False, path_type=Path), help="FMU file to write.")
@cli_errors
def fmu(model, scenario_file, datasheet_file, sets, component, valve_input, gains, out):
    """Export an FMI 2.0 co-simulation FMU of the bench or of the valve (needs the extra
    servovalve[fmi]). Every scenario parameter acting on it is a tunable FMU parameter (start
    values from the scenario, then --set); a communication step with dynamics inside must be a
    whole multiple of numerics.dt. The FMU runs in a Python with servovalve installed
    (docs/fmi.md).
    """
    from ..fmi import export_fmu

    if component == "bench" and valve_input != "spool":
        raise click.BadParameter("applies to --component valve only", param_hint="--valve-input")
    sc = cli_scenario(scenario_file, sets=sets, datasheet=datasheet_file)
    path = export_fmu(out, model, sc, component=component, valve_input=valve_input,
                      gains=gains)
    from ..valves.registry import get_model

    click.echo(f"wrote {path} ({component}, model {get_model(model).name}, solver step "
               f"numerics.dt = {sc.numerics.dt:g} s)")


