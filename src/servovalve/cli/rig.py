"""``servovalve rig``: the virtual servovalve test stand (docs/rig.md).

Registered on the ``servovalve`` group in :mod:`servovalve.cli`. Thin: parse, call
:func:`servovalve.rig.run_rig`, write the files, print the headline quantities and the verdicts.
"""

from __future__ import annotations

from pathlib import Path

import click

from .options import (
    FiniteFloat,
    cli_errors,
    datasheet_option,
    force_option,
    gains_option,
    headless_pyplot,
    scenario_option,
    set_option,
)

__all__ = ["rig"]

#: Exit status when every test ran but at least one acceptance limit failed.
EXIT_LIMITS_FAILED = 3


@click.command("rig")
@click.option("--model", "-m", "model", default="HF", show_default=True,
              help="Valve model to put on the stand (servovalve models).")
@scenario_option
@datasheet_option
@set_option
@gains_option
@click.option("--tests", default="all", show_default=True, metavar="LIST",
              help="Comma-separated tests: no_load, threshold, leakage, pressure_gain, load, "
                   "frequency, step (or 'all': the tests that have meaning for the model).")
@click.option("--spec", "spec", type=click.Path(dir_okay=False, path_type=Path), default=None,
              metavar="LIMITS.toml",
              help="Acceptance limits ([limits] name = {min=..., max=...}); pass/fail per "
                   f"limit, exit status {EXIT_LIMITS_FAILED} if any fails.")
@click.option("--rated-dp", type=FiniteFloat(lo=0.0, lo_open=True, unit="Pa", check="psr"),
              default=None, metavar="PA",
              help="Valve drop of the no-load flow and threshold tests, SI or with a unit "
                   "(default 7e6 Pa = \"70 bar\").")
@click.option("--plot/--no-plot", default=True, show_default=True, help="Write the figures.")
@click.option("--out", "out", type=click.Path(file_okay=False, dir_okay=True, path_type=Path),
              required=True, help="Output folder (one run per folder).")
@force_option
@cli_errors
def rig(model, scenario_file, datasheet_file, sets, gains, tests, spec, rated_dp, plot, out, force):
    """Run the standard servovalve tests (SAE ARP490, ISO 10770-1/-2) on one valve model.

    Writes DIR/rig.csv (test,quantity,value,unit), one CSV of raw curves per test, data-sheet
    figures and DIR/report.md. A test that has no meaning for the model (internal leakage of a
    model without a supply-to-return path) is skipped with its reason under --tests all and
    refused when named.
    """
    from ..rig import RigSettings, load_limits, run_rig
    from ..rig.core import parse_tests
    from ..rig.report import write_outputs
    from ..valves.registry import get_model
    from .options import cli_scenario, open_out

    m = get_model(model)
    names = parse_tests(tests)
    limits = load_limits(spec) if spec is not None else None
    sc = cli_scenario(scenario_file, sets=sets, datasheet=datasheet_file)
    valve = sc.valve(gains)
    ehsv = valve.ehsv or sc.ehsv
    sheet = sc.datasheet
    if rated_dp is None and sheet is not None and "rated_dp" in sheet.given():
        rated_dp = float(sheet.given()["rated_dp"])  # the sheet's rating condition
    kw = {} if rated_dp is None else {"rated_dp": rated_dp}
    settings = RigSettings(psr=float(sc.supply.psr_nom), **kw)
    folder = open_out(out, "rig", force)
    res = run_rig(m, valve=valve, ehsv=ehsv, tests=None if tests.strip().lower() == "all"
                  else names, settings=settings, datasheet=sheet)
    checks = res.check(limits) if limits is not None else None
    if plot:
        headless_pyplot()
    write_outputs(res, folder.path, checks, folder=folder, plot=plot)
    folder.finish()
    click.echo(f"rig {res.model}: {len(res.outcomes)} test(s) in {res.seconds:.2f} s -> "
               f"{folder.path}")
    for test, why in res.skipped.items():
        click.echo(f"  skipped {test}: {why}")
    from ..rig.core import REQUIRED_QUANTITIES
    from ..rig.report import _show

    for test, name, unit in REQUIRED_QUANTITIES:
        try:
            v = res.value(name, test)
        except KeyError:
            continue
        click.echo(f"  {name:<14} {_show(v, unit):>18}   ({v:.6g} {unit})")
    from ..rig.core import STATED_RTOL

    for name, (got, want, dev) in res.deviations().items():
        if not abs(dev) <= STATED_RTOL:
            unit = res.unit(name)
            click.echo(f"  differs from the data sheet: {name} reads {_show(got, unit)} "
                       f"against the sheet's {_show(want, unit)} ({dev * 100:+.1f} %, beyond "
                       f"{STATED_RTOL * 100:g} %)", err=True)
    if checks:
        n_fail = sum(not c.passed for c in checks)
        for c in checks:
            click.echo(f"  limit {c.limit.quantity}: {c.value:.6g} {c.limit.unit} in "
                       f"[{c.limit.lo:.6g}, {c.limit.hi:.6g}]: "
                       f"{'pass' if c.passed else 'FAIL (' + c.reason + ')'}")
        click.echo(f"limits: {len(checks) - n_fail} of {len(checks)} passed"
                   + ("" if n_fail == 0 else f"; {n_fail} FAILED"))
        if n_fail:
            raise SystemExit(EXIT_LIMITS_FAILED)
