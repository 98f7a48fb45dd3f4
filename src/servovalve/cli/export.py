"""``servovalve export``: native code of the bench step, C99 or a native FMU (docs/native.md)."""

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


@click.command("export")
@model_option()
@scenario_option
@datasheet_option
@set_option
@click.option("--component", type=click.Choice(["bench", "valve"]), default="bench",
              show_default=True,
              help="bench: inputs com, fr, psr -> the bench FMU's outputs; valve: the steady "
                   "valve law with the EHSV in front of it (the valve FMU's connectors).")
@click.option("--valve-input", type=click.Choice(["spool", "current"]), default="spool",
              show_default=True,
              help="The valve component's drive (its FMU's input; the C API has both).")
@click.option("--scheme", default="default", show_default=True,
              help="Integration scheme (HF: linearly-implicit, its default, or newton).")
@gains_option
@click.option("--target", type=click.Choice(["c", "fmu"]), required=True,
              help="c: a folder with the C99 API, the step's LLVM IR and object code (host, "
                   "aarch64, armv7) and a README; fmu: a native FMI 2.0 co-simulation FMU.")
@click.option("--cpu", type=click.Choice(["generic", "host"]), default="generic",
              show_default=True,
              help="CPU of the host's object code: generic (runs on any CPU of the platform) or "
                   "host (tuned to this machine's CPU, as numba compiles; the same results).")
@click.option("--out", "out", required=True, metavar="DIR|FILE.fmu",
              type=click.Path(path_type=Path), help="Folder (--target c) or FMU file to write.")
@cli_errors
def export_cmd(model, scenario_file, datasheet_file, sets, component, valve_input, scheme, gains,
               target, cpu, out):
    """Export the bench step (or the valve component) of a model as native code generated from
    the numba kernels' own source: a C99 API around its compiled object code (--target c), or a
    native FMI 2.0 co-simulation FMU that needs no Python (--target fmu). One call of the C step
    is one solver step numerics.dt; the parameters are the scenario's (docs/native.md).
    """
    if component == "bench" and valve_input != "spool":
        raise click.BadParameter("applies to --component valve only", param_hint="--valve-input")
    from ..native import NO_COMPILER, find_c_compiler
    from ..native.export import export_c, export_native_fmu
    from ..valves.registry import get_model

    sc = cli_scenario(scenario_file, sets=sets, datasheet=datasheet_file)
    name = get_model(model).name
    if target == "fmu":
        if out.suffix.lower() != ".fmu":
            raise click.BadParameter("an FMU file name must end in .fmu", param_hint="--out")
        path = export_native_fmu(out, name, sc, scheme=scheme, gains=gains, component=component,
                                 cpu=cpu, valve_input=valve_input)
        import zipfile

        with zipfile.ZipFile(path) as z:
            plats = sorted({n.split("/")[1] for n in z.namelist()
                            if n.startswith("binaries/") and n.count("/") == 2})
        click.echo(f"wrote {path} (native FMU, model {name}, binaries for {', '.join(plats)}; "
                   f"solver step numerics.dt = {sc.numerics.dt:g} s)")
        if len(plats) == 1:
            click.echo("note: `pip install ziglang` cross-builds win64 and darwin64 binaries too",
                       err=True)
        return
    if out.suffix.lower() == ".fmu":
        raise click.BadParameter("--target c writes a folder", param_hint="--out")
    files = export_c(out, name, sc, scheme=scheme, gains=gains, component=component, cpu=cpu,
                     valve_input=valve_input)
    click.echo(f"wrote {len(files)} files to {out} (model {name}; build and call: "
               f"{out / 'README.md'})")
    if find_c_compiler() is None:
        click.echo(f"note: {NO_COMPILER}", err=True)
