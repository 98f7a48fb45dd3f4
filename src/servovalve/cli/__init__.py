"""Command-line interface ``servovalve``: thin — parse, call the library, write files.

A package: the ``main`` group is defined here and each command lives in its own module,
registered below; the option types and helpers they share are in :mod:`.options`.

=============== ==================================================================
module          commands
=============== ==================================================================
``maps``        ``characteristic``, ``params``, ``models``
``bench``       ``simulate``, ``compare``, ``demo``
``study``       ``study`` (run, verify)
``fmu``         ``fmu``
``export``      ``export`` (native code: C99, native FMU)
``rig``         ``rig``
``linear``      ``linearize``
``fit``         ``fit``
``diagnose``    ``diagnose`` (one record, or ``--trend`` over a folder of records)
=============== ==================================================================
"""

from __future__ import annotations

import click

__all__ = ["main"]

# --------------------------------------------------------------------------------------------
# 2. The group
# --------------------------------------------------------------------------------------------


def _show_input_warnings(ctx: click.Context) -> None:
    """For this invocation, print input warnings as ``warning: ...`` lines on stderr.

    Library code warns with :class:`~servovalve.params.InputWarning` (implausible bare numbers,
    long runs); a command-line user should see one plain line, not a Python warning with its
    source line. Other warnings keep Python's display.
    """
    import warnings

    from ..params import InputWarning

    ctx.with_resource(warnings.catch_warnings())
    warnings.simplefilter("always", InputWarning)
    original = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, InputWarning):
            click.echo(f"warning: {message}", err=True)
        else:
            original(message, category, filename, lineno, file, line)

    warnings.showwarning = show


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="servovalve")
@click.pass_context
def main(ctx: click.Context) -> None:
    """Servovalve fluid-dynamic models (`servovalve models` lists them) and their EHA bench.

    Bare numbers are SI (m, m^3/s, Pa, s); a quantity with a unit is converted:
    --psr "210 bar", --qj "-6:6:5 L/min", --xs "-0.3:0.3:601 mm", --dt "10 us".
    """
    _show_input_warnings(ctx)




def _register() -> None:
    from .bench import compare, demo, simulate
    from .diagnose import diagnose_cmd
    from .export import export_cmd
    from .fit import fit
    from .fmu import fmu
    from .linear import linearize_cmd
    from .maps import characteristic, models, params
    from .rig import rig
    from .study import study

    for cmd in (characteristic, params, models, simulate, compare, demo, study, fmu,
                export_cmd, linearize_cmd, rig, fit, diagnose_cmd):
        main.add_command(cmd)


_register()
