"""``servovalve characteristic``, ``params`` and ``models``: the valve maps, the parameter table
and the registry."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from .options import (
    FiniteFloat,
    FloatGrid,
    cli_errors,
    cli_scenario,
    format_option,
    format_table,
    headless_pyplot,
    models_option,
    out_option,
    prepare_out,
    set_option,
)

# --------------------------------------------------------------------------------------------
# 3a. characteristic: P12-xS families (paper Figs. 2, 5-7, 11)
# --------------------------------------------------------------------------------------------


@click.command()
@models_option()
@click.option("--qj", type=FloatGrid(ranges=True, unit="m^3/s", check="qj"), default=None,
              help="Regulated flows, one curve each [m^3/s]: V1,V2,... or START:STOP:N, SI or "
                   "with a unit (\"-6:6:5 L/min\"). Default -1e-4,-5e-5,0,5e-5,1e-4 (±6 and "
                   "±3 L/min).")
@click.option("--xs", type=FloatGrid(ranges=True, unit="m", check="xs"), default=None,
              help="Spool displacements [m]: V1,V2,... or START:STOP:N, SI or with a unit "
                   "(\"-0.3:0.3:601 mm\"). Default -3e-4:3e-4:601 (1 µm steps).")
@click.option("--psr", type=FiniteFloat.of("supply.psr_nom", check="psr"), default=20e6,
              show_default=True,
              help="Supply minus return pressure PSR [Pa], or with a unit (\"210 bar\").")
@click.option("--clk", type=FiniteFloat(unit="m^3/(s Pa)"), default=0.0, show_default=True,
              help="Port-to-port leakage CLk [m^3/(s Pa)], for the simplified gains and the HF "
                   "geometry alike; range [0, 1e-9].")
@click.option("--plot/--no-plot", default=True, show_default=True, help="Also write the PNG.")
@out_option()
@cli_errors
def characteristic(models, qj, xs, psr, clk, plot, out):
    """P12-xS characteristic maps (one curve per QJ) -> DIR/characteristic.csv and .png.

    The CSV is in long format with columns model,xs_m,qj_m3s,p12_pa. The PNG shows one model's
    family, or a grid of panels (2 x 4 for --model all) with the P12 axis clipped at +-2 PSR.
    """
    from ..characteristics import make_valve, maps_to_frame, pressure_maps
    from ..io import atomic_write

    valve = make_valve(clk=clk)
    maps = pressure_maps(models, xs=xs, qj_values=qj, psr=psr, valve=valve)
    out = prepare_out(out)
    frame = maps_to_frame(maps)
    csv_path = atomic_write(out / "characteristic.csv",
                            lambda p: frame.to_csv(p, index=False, float_format="%.17g"))
    click.echo(f"wrote {csv_path} ({len(frame)} rows: {', '.join(m.model for m in maps)})")
    for m in maps:
        if m.n_flagged:
            n_cav, n_nc = int(np.sum(m.flag == 1)), int(np.sum(m.flag == 2))
            click.echo(f"note: {m.model}: {n_cav} of {m.p12_pa.size} points at the cavitation "
                       f"floor (dotted in the figure), {n_nc} not converged (red crosses: "
                       "their P12 is not trusted)")
    if plot:
        headless_pyplot()
        from ..plotting import plot_characteristic_grid

        png = out / "characteristic.png"
        plot_characteristic_grid(maps, path=png)
        click.echo(f"wrote {png}")


# --------------------------------------------------------------------------------------------
# 3b. params: the default parameter table
# --------------------------------------------------------------------------------------------


@click.command()
@format_option
@click.option("--scenario", "scenario_file", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Show this scenario's values instead of the defaults.")
@click.option("--datasheet", "datasheet_file", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Show the valve derived from this data-sheet TOML file "
                                 "(derived values tagged [datasheet]).")
@set_option
@cli_errors
def params(fmt, scenario_file, datasheet_file, sets):
    """Print the parameters (name, value, unit, allowed range, provenance tag): the defaults,
    or those of --scenario FILE, --datasheet FILE and --set (values the scenario file or --set
    writes tagged [scenario], derived values [datasheet])."""
    from ..params import parameter_rows

    if scenario_file is None and datasheet_file is None and not sets:
        rows = parameter_rows()
    else:
        rows = cli_scenario(scenario_file, sets=sets, datasheet=datasheet_file,
                            check=False).parameter_rows()
    click.echo(format_table(rows, ("name", "value", "unit", "bounds", "tag", "description"),
                            fmt))


# --------------------------------------------------------------------------------------------
# 3c. models: the registry
# --------------------------------------------------------------------------------------------


@click.command()
@format_option
@cli_errors
def models(fmt):
    """List the valve models of the registry."""
    from ..valves import MODELS

    rows = [{"name": m.name, "formulation": m.formulation, "equation": m.equation,
             "description": m.description} for m in MODELS.values()]
    click.echo(format_table(rows, ("name", "formulation", "equation", "description"), fmt))


