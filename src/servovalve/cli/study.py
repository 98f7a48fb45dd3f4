"""``servovalve study``: batch / Monte Carlo studies of faults and parameters
(docs/studies.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from .options import (
    cli_errors,
    format_table,
    headless_pyplot,
)

# --------------------------------------------------------------------------------------------
# 3e. study: batch / Monte Carlo studies of faults and parameters (docs/studies.md)
# --------------------------------------------------------------------------------------------


class StudyGroup(click.Group):
    """``servovalve study FILE|NAME --out DIR ...`` runs a study (the ``run`` subcommand,
    implied); ``servovalve study verify DIR`` checks a dataset."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        if not args or (args[0] not in self.commands and args[0] not in ("-h", "--help")):
            args = ["run", *args]
        return super().parse_args(ctx, args)


class _Terminated(KeyboardInterrupt):
    """SIGTERM, unwound like Ctrl-C (so that the folder's lock is released on the way out)."""


def _interrupt(signum: int, frame: Any) -> None:
    raise _Terminated


@click.group(cls=StudyGroup)
def study():
    """Run a study (servovalve study FILE|NAME --out DIR [--resume] ...) or check its dataset
    (servovalve study verify DIR). See docs/studies.md."""


@study.command("run")
@click.argument("study_file", metavar="FILE")
@click.option("--out", "out", type=click.Path(file_okay=False, dir_okay=True, path_type=Path),
              required=True, help="Output directory (must be empty or new, unless --resume).")
@click.option("--resume", is_flag=True,
              help="Continue a study started in --out: intact chunks are kept (checked by "
                   "sha256), missing or damaged ones run.")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Local: compiled threads per chunk (default: all cores). With --scheduler: "
                   "threads per task on the worker.")
@click.option("--scheduler", metavar="ADDRESS", default=None,
              help="Dask scheduler address (e.g. tcp://scheduler-host:8786): one task per chunk.")
@click.option("--progress/--no-progress", default=True, show_default=True,
              help="Progress bar over runs (on stderr).")
@click.option("--dry-run", is_flag=True, help="Validate every run, print the design and the "
                                              "number of runs; run nothing.")
@cli_errors
def study_run(study_file, out, resume, workers, scheduler, progress, dry_run):
    """Run a study: FILE is a study TOML file or the name of a shipped study
    (e.g. fault_signatures). Writes DIR/features.parquet and .csv (one row per run: design,
    faults, features), DIR/parts/ (checksummed chunks, decimated series) and any figure the
    study asks for. A killed study resumes with --resume without losing or repeating a run;
    a second process on the same DIR refuses, naming the first.
    """
    import signal

    from ..study import load_study, run_study, study_summary_rows

    st = load_study(study_file)
    skipped = f", {st.skipped} unsupported (model, fault) pairs skipped" if st.skipped else ""
    click.echo(f"study {st.name!r}: {st.n_runs} runs ({', '.join(st.models)} on scenario "
               f"{st.scenario.name!r}) in {st.n_chunks} chunks of {st.chunk_size}{skipped}")
    if dry_run:
        click.echo(format_table(study_summary_rows(st), ("block", "type", "points", "factors")))
        return
    if st.plot:
        headless_pyplot()
    # SIGTERM unwinds like Ctrl-C, so that the folder's lock is released on the way out
    old = signal.signal(signal.SIGTERM, _interrupt)
    try:
        summary = run_study(st, out, resume=resume, workers=workers, scheduler=scheduler,
                            progress=progress,
                            notify=lambda m: click.echo(f"note: {m}", err=True))
    except KeyboardInterrupt as exc:
        # every committed chunk is kept (checksummed); say how to go on, then abort as usual
        import shlex

        click.echo(f"\ninterrupted: the chunks completed so far are kept in {out}; resume with:"
                   f"\n  servovalve study {shlex.quote(str(study_file))} --out "
                   f"{shlex.quote(str(out))} --resume", err=True)
        # the shell's convention: 128 + the signal's number (130 for Ctrl-C, 143 for SIGTERM)
        signum = signal.SIGTERM if isinstance(exc, _Terminated) else signal.SIGINT
        click.echo("Aborted!", err=True)
        raise SystemExit(128 + int(signum)) from None
    finally:
        signal.signal(signal.SIGTERM, old)
    if summary.n_done_before:
        click.echo(f"resumed: {summary.n_done_before} runs were already complete")
    rate = (f"; compiled kernel {summary.kernel_time:.2f} s, {summary.throughput:.3g} "
            "sample-steps/s" if summary.n_run_now else "")
    click.echo(f"ran {summary.n_run_now} runs in {summary.wall_time:.1f} s{rate}")
    if summary.n_failed:
        click.echo(f"warning: {summary.n_failed} run(s) became non-finite (status = 1, "
                   "features NaN)")
    for p in summary.files:
        click.echo(f"wrote {p}")


@study.command("verify")
@click.argument("directory", metavar="DIR",
                type=click.Path(file_okay=False, dir_okay=True, path_type=Path))
@cli_errors
def study_verify(directory):
    """Check a study's dataset in DIR: every part against its sha256 and row count, the study
    file, the design and the final files against the manifest. Exit status 0 if all is
    intact and complete, 1 otherwise, listing each bad chunk.
    """
    from ..study import verify

    rep = verify(directory)
    if rep.running:
        click.echo(f"note: a study is still running in {directory}: {rep.running}")
    for i, why in sorted(rep.bad_chunks.items()):
        click.echo(f"bad chunk {i}: {why}")
    for why in rep.problems:
        click.echo(f"bad file: {why}")
    if rep.ok:
        click.echo(f"OK: {rep.n_runs} runs in {rep.n_chunks} chunks, every file matches its "
                   "sha256")
        return
    if not rep.completed and not rep.bad_chunks:
        click.echo("the study is not completed (no final features.parquet yet)")
    raise click.ClickException(
        f"{len(rep.bad_chunks)} of {rep.n_chunks} chunks and {len(rep.problems)} other "
        f"file(s) are bad in {directory}: resume the study (servovalve study FILE --out "
        f"{directory} --resume) to compute them again")



