"""``servovalve simulate``, ``compare`` and ``demo``: the EHA bench (paper Figs. 8-13)."""

from __future__ import annotations

from pathlib import Path

import click

from .options import (
    LONG_RUN_STEPS,
    FiniteFloat,
    cli_errors,
    cli_scenario,
    datasheet_option,
    force_option,
    gains_option,
    headless_pyplot,
    models_option,
    note_compilation,
    open_out,
    out_option,
    scenario_option,
    set_option,
)


def _bench_figures(res, out: Path) -> list[Path]:
    from ..plotting import plot_bench, plot_p12_transient

    name = res.model.lower()
    paths = [out / f"{name}.png", out / f"{name}_p12_transient.png"]
    plot_bench(res, path=paths[0])
    plot_p12_transient(res, path=paths[1],
                       title=f"{res.model}: P12 after the load step (paper Figs. 12-13)")
    return paths


@click.command()
@models_option(default="C5q")
@scenario_option
@click.option("--dt", type=FiniteFloat.of("numerics.dt"), default=None,
              help="Solver step [s] or with a unit (\"10 us\") (default: the scenario's, 1e-5).")
@click.option("--record-dt", type=FiniteFloat.of("numerics.record_dt"), default=None,
              help="Recording interval [s] or with a unit (\"50 us\") (default: the "
                   "scenario's).")
@click.option("--scheme", type=click.Choice(["default", "linearly-implicit", "newton"]),
              default="default", show_default=True,
              help="HF integration scheme: linearly implicit (the default) or backward Euler "
                   "solved by Newton (unconverged steps are counted and reported).")
@datasheet_option
@set_option
@gains_option
@click.option("--parquet", is_flag=True, help="Also write every signal to DIR/<model>.parquet.")
@click.option("--plot/--no-plot", default=True, show_default=True,
              help="Write the paper-style figure and the P12 zoom.")
@click.option("--progress/--no-progress", default=None,
              help=f"Progress bar (default: on for runs over {LONG_RUN_STEPS:.0e} steps).")
@out_option()
@force_option
@cli_errors
def simulate(models, scenario_file, dt, record_dt, scheme, datasheet_file, sets, gains, parquet,
             plot, progress, out, force):
    """Run the EHA bench -> DIR/<model>.csv (t_s,com_m,fr_n,psr_pa,xs_m,xj_m,dxj_m_s,p12_pa).

    The scenario is the paper's, or --scenario FILE (which changes only what it names), then
    each --set, then --dt/--record-dt. Each model's line gives the solver status (ok, or the
    number of unconverged steps and the worst residual) and the speed of the compiled loop
    (compilation excluded). DIR must be new or empty (--force replaces a previous output).
    """
    import time

    from ..bench import simulate as run
    from ..compare import run_status
    from ..native import warm

    # a warm process runs the kernel's shared library when built: no numba start-up
    warm.use()

    for m in models:
        try:
            m.strategy.kind_for(scheme)
        except ValueError:
            raise click.BadParameter(f"{scheme!r} is a scheme of model HF only; model {m.name} "
                                     "has one scheme (use --scheme default)",
                                     param_hint="'--scheme'") from None
    sc = cli_scenario(scenario_file, dt, record_dt, sets, datasheet=datasheet_file)
    show = progress if progress is not None else sc.n_steps > LONG_RUN_STEPS
    # simplified gains only when a model uses them (HF runs valves they cannot represent)
    valve = sc.valve(gains) if any(m.strategy.needs_gains for m in models) else None
    folder = open_out(out, "simulate", force)
    out = folder.path
    if plot:
        headless_pyplot()
    note_compilation(models, scheme, sc)
    bad = []
    for m in models:
        t0 = time.perf_counter()
        res = run(m, sc, valve=valve, progress=show, gains=gains, scheme=scheme)
        setup = time.perf_counter() - t0 - res.wall_time
        written = [res.to_csv(out / f"{m.name.lower()}.csv")]
        if parquet:
            written.append(res.to_parquet(out / f"{m.name.lower()}.parquet"))
        if plot:
            written += _bench_figures(res, out)
        folder.add(*written, status={m.name: {**res.status, "math": res.meta.get("math")}})
        ok, status = run_status(res)
        if not ok:
            bad.append(m.name)
        compiled = f"; set-up and compilation {setup:.1f} s, excluded" if setup >= 0.5 else ""
        fast = " with fast math (numerics.fast_math)" if res.meta.get("math") == "fast" else ""
        click.echo(f"{m.name}: status {status}; {res.n_steps} steps{fast} in "
                   f"{res.wall_time * 1e3:.1f} ms ({res.steps_per_second:.3g} steps/s, "
                   f"{res.real_time_factor:.0f}x real time, compiled loop only{compiled}); "
                   f"wrote {', '.join(str(p) for p in written)}")
    folder.finish()
    for name in bad:
        click.echo(f"warning: {name}: the run did not converge at every step (see its status "
                   "above): its results are not to be trusted; try a smaller --dt", err=True)


def _model_progress(echo_err=None):
    """Progress callback for :func:`servovalve.compare.compare`: one stderr line per model."""
    echo_err = echo_err or (lambda msg, nl=True: click.echo(msg, err=True, nl=nl))

    def on_model(i: int, n: int, name: str, res, setup: float) -> None:
        if res is None:
            echo_err(f"[{i}/{n}] {name} ...", nl=False)
            return
        from ..compare import run_status

        ok, status = run_status(res)
        compiled = f", set-up and compilation {setup:.1f} s" if setup >= 0.5 else ""
        echo_err(f" {status if ok else 'NOT OK: ' + status} ({res.wall_time * 1e3:.1f} ms"
                 f"{compiled})")

    return on_model


def _run_comparison(models, reference, gains, sc, folder, plot: bool, echo=click.echo,
                    compiling=None):
    from ..bench.precompile import compile_in_background
    from ..compare import compare as run_compare
    from ..compare import run_status
    from ..io import atomic_write
    from ..valves import get_model

    out = folder.path
    show = sc.n_steps > LONG_RUN_STEPS
    note_compilation([*models, get_model(reference)], sc=sc)
    # the cold kernels of the models compile side by side, one worker process per core
    (compiling or compile_in_background([*models, get_model(reference)], sc)).wait()
    cmp = run_compare(models=[m.name for m in models], reference=reference,
                      gains=gains or sc.gains_mode, scenario=sc, progress=show,
                      on_model=_model_progress())
    table = cmp.table()
    files = {
        "table_csv": atomic_write(out / "comparison.csv",
                                  lambda p: table.to_csv(p, index=False, float_format="%.6g")),
        "table_md": atomic_write(out / "comparison.md", "# Model comparison\n\n"
                                 + cmp.to_markdown()),
    }
    for name, res in cmp.results.items():
        files[f"csv_{name}"] = res.to_csv(out / f"{name.lower()}.csv")
    folder.add(*files.values(), status={n: {**r.status, "math": r.meta.get("math")}
                                        for n, r in cmp.results.items()})
    if plot:
        headless_pyplot()
        from ..plotting import plot_overlay, plot_p12_transient

        files["overlay"] = out / "overlay.png"
        plot_overlay(cmp.results, path=files["overlay"], reference=cmp.reference)
        files["transient"] = out / "p12_transient.png"
        # the showcase incompressible models (no ringing) and every model with hydraulic
        # capacity, as their registry entries say
        from ..valves.registry import get_model

        names = [n for n in cmp.results
                 if get_model(n).showcase or get_model(n).strategy.compressible]
        pick = [cmp.results[n] for n in names]
        plot_p12_transient(pick or list(cmp.results.values()), path=files["transient"])
        for name, res in cmp.results.items():
            paths = _bench_figures(res, out)
            files[f"fig_{name}"], files[f"zoom_{name}"] = paths
        folder.add(*files.values())
    echo(cmp.to_markdown())
    for name, res in cmp.results.items():
        ok, status = run_status(res)
        if not ok:
            click.echo(f"warning: {name}: {status} — its row is not to be trusted"
                       + (" (it is the reference: every error in the table is suspect)"
                          if name == cmp.reference else ""), err=True)
    return cmp, files


@click.command()
@models_option(default="all", names=("--models", "--model", "-m"))
@click.option("--reference", default="HF", show_default=True, help="Reference model.")
@gains_option
@scenario_option
@datasheet_option
@set_option
@click.option("--plot/--no-plot", default=True, show_default=True, help="Write the figures.")
@out_option()
@force_option
@cli_errors
def compare(models, reference, gains, scenario_file, datasheet_file, sets, plot, out, force):
    """Run every model on one scenario and valve; errors against the reference, cost.

    Writes DIR/comparison.csv and DIR/comparison.md (RMS and max error of XJ, DXJ, P12; wall
    time; steps/s; real-time factor; solver status), each model's CSV and the overlay figures.
    Progress is one line per model on stderr. DIR must be new or empty (--force replaces a
    previous output).
    """
    from ..valves import get_model

    get_model(reference)  # a clean error for a bad name before anything runs
    sc = cli_scenario(scenario_file, sets=sets, datasheet=datasheet_file)
    folder = open_out(out, "compare", force)
    _, files = _run_comparison(models, reference, gains, sc, folder, plot)
    folder.finish()
    click.echo(f"wrote {files['table_csv']}, {files['table_md']} and figures in {folder.path}")


@click.command()
@out_option(default="demo")
@force_option
@cli_errors
def demo(out, force):
    """The paper in one command: characteristic grid + bench comparison of every registered model.

    Writes every figure and table into DIR with an index.md that shows the comparison table
    and links every figure. DIR must be new or empty (--force replaces a previous demo).
    """
    from ..bench import default_scenario
    from ..bench.precompile import compile_in_background
    from ..characteristics import make_valve, maps_to_frame, pressure_maps
    from ..io import atomic_write
    from ..plotting import plot_characteristic_grid
    from ..valves import get_model, parse_models

    folder = open_out(out, "demo", force)
    out = folder.path
    headless_pyplot()
    models = parse_models("all")
    note_compilation(models)
    sc = default_scenario()
    # the bench kernels compile in worker processes while this one computes the maps
    compiling = compile_in_background([*models, get_model("HF")], sc)
    click.echo("characteristics of every model (P12-xS, PSR = 20 MPa, CLk = 0) ...", err=True)
    maps = pressure_maps(models, valve=make_valve(clk=0.0))
    frame = maps_to_frame(maps)
    csv_path = atomic_write(out / "characteristic.csv",
                            lambda p: frame.to_csv(p, index=False, float_format="%.17g"))
    png = out / "characteristic.png"
    plot_characteristic_grid(maps, path=png)
    folder.add(csv_path, png)
    click.echo(f"wrote {png} and characteristic.csv")
    click.echo(f"bench: {len(models)} models on the paper's scenario ...", err=True)
    cmp, files = _run_comparison(models, "HF", None, sc, folder, True, compiling=compiling)
    folder.add(atomic_write(out / "index.md", _demo_index(cmp, files, out)))
    folder.finish()
    click.echo(f"wrote {out / 'index.md'} — open it for the table and every figure")


def _demo_index(cmp, files: dict[str, Path], out: Path) -> str:
    rel = {k: Path(v).name for k, v in files.items()}
    lines = [
        "# servovalve demo: the paper's models and test bench",
        "",
        "Generated by `servovalve demo`. SI inputs; figures in µm, mm, MPa.",
        "",
        "## P12–xS characteristics (paper Figs. 2, 5–7, 11)",
        "",
        "PSR = 20 MPa, CLk = 0; one curve per regulated flow QJ. A panel whose curves are "
        "those of another model says so (\"same curves as ...\"). Data: "
        "[characteristic.csv](characteristic.csv).",
        "",
        "![characteristics](characteristic.png)",
        "",
        "## EHA test bench: every model against the HF reference (paper Figs. 8–13)",
        "",
        "In every figure a model keeps its colour (HF black, inputs grey); a curve drawn under "
        "an identical one is marked \"(= X, hidden)\" in the legend; ▲▼ on an axis edge mark "
        "off-scale samples (the one-sample spikes of incompressible models at the supply "
        "steps), their reach written above the panel.",
        "",
        cmp.to_markdown(),
        "Table as CSV: [comparison.csv](comparison.csv).",
        "",
        "![overlay](overlay.png)",
        "",
        "### P12 after the 4000 N load step (paper Figs. 12–13)",
        "",
        "![P12 transient](p12_transient.png)",
        "",
        "### Each model",
        "",
        "| model | time response | P12 transient | signals |",
        "|---|---|---|---|",
    ]
    for name in cmp.results:
        lines.append(f"| {name} | [{rel[f'fig_{name}']}]({rel[f'fig_{name}']}) "
                     f"| [{rel[f'zoom_{name}']}]({rel[f'zoom_{name}']}) "
                     f"| [{rel[f'csv_{name}']}]({rel[f'csv_{name}']}) |")
    return "\n".join(lines) + "\n"


