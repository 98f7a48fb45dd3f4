"""Command-line interface ``servovalve``: thin — parse, call the library, write files.

Layout of this module:

1. shared helpers — error handling (:func:`cli_errors`), number / list / range option types,
   the ``--out`` directory option, text tables;
2. the ``main`` group;
3. one section per command (``characteristic``, ``params``, ``models``; later ``simulate``,
   ``compare``, ``demo``, ``study``).

A bare number on the command line is SI (m, m^3/s, Pa, s); a quantity with a unit (``"210 bar"``,
``"-0.3:0.3:601 mm"``) is converted by :mod:`servovalve.units`. Option bounds come from the
parameter tables. Bad input is reported as a click error naming the option, never as a
traceback; :class:`~servovalve.params.ParameterError` raised by the library is turned into a
clean error by :func:`cli_errors`. Input warnings (a bare number that looks like a unit mistake,
a long run) are printed as ``warning: ...`` on stderr.
"""

from __future__ import annotations

import csv
import functools
import io
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import click
import numpy as np

from .params import ParameterError

# --------------------------------------------------------------------------------------------
# 1. Shared helpers
# --------------------------------------------------------------------------------------------


def cli_errors(func: Callable) -> Callable:
    """Decorator for commands: library errors become clean click errors (exit 1, no traceback).

    ``ParameterError`` (bad parameter value or name) and ``OSError`` (cannot write an output
    file) are reported as ``Error: <message>``.
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except ParameterError as exc:
            raise click.ClickException(str(exc)) from None
        except RuntimeError as exc:
            from .bench import SimulationError

            if isinstance(exc, SimulationError):
                raise click.ClickException(str(exc)) from None
            raise
        except OSError as exc:
            where = f": {exc.filename}" if getattr(exc, "filename", None) else ""
            raise click.ClickException(f"{exc.strerror or exc}{where}") from None

    return wrapper


def _to_float(text: str) -> float:
    try:
        return float(text.strip())
    except ValueError:
        raise ValueError(f"{text.strip()!r} is not a number") from None


def _has_unit(text: str) -> bool:
    """True if ``text`` is not a plain number (so it should carry a unit)."""
    try:
        float(text.strip())
    except ValueError:
        return True
    return False


def _quantity(text: str, unit: str, name: str) -> float:
    """A number (SI) or a quantity string (``"210 bar"``) -> float in ``unit``; ValueError."""
    if not unit or not _has_unit(text):
        return _to_float(text)
    from .units import UnitError, parse_quantity

    try:
        return parse_quantity(text, unit, name)
    except UnitError as exc:
        raise ValueError(str(exc)) from None


def table_field(path: str):
    """The parameter-table field ``section.name`` (its metadata holds unit and bounds)."""
    import dataclasses

    from .bench.scenario import SECTIONS

    sec, name = path.split(".")
    return {f.name: f for f in dataclasses.fields(SECTIONS[sec])}[name]


class FiniteFloat(click.ParamType):
    """A finite float, optionally bounded, in SI or with a unit (``"210 bar"``).

    ``FiniteFloat(lo=0, lo_open=True, unit="Pa")`` is (0, inf) Pa;
    ``FiniteFloat.of("numerics.dt")`` takes unit and bounds from the parameter table, so the
    command line and the table cannot disagree. With ``check`` (a key of
    :data:`servovalve.units.PLAUSIBLE`) a bare number that looks like a unit mistake warns.
    """

    name = "number"

    def __init__(self, lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False,
                 unit: str = "", hi_open: bool = False, check: str | None = None,
                 where: str = "") -> None:
        self.lo, self.hi, self.lo_open, self.hi_open = lo, hi, lo_open, hi_open
        self.unit, self.check, self.where = unit, check, where

    @classmethod
    def of(cls, path: str, check: str | None = None) -> FiniteFloat:
        """Unit and bounds of the table parameter ``path`` (``"numerics.dt"``)."""
        f = table_field(path)
        b = f.metadata["bounds"]
        return cls(b.lo, b.hi, b.lo_open, f.metadata["unit"], b.hi_open, check, path)

    def _bounds(self) -> str:
        lo = "(" if self.lo_open or self.lo == -math.inf else "["
        hi = ")" if self.hi_open or self.hi == math.inf else "]"
        return f"{lo}{self.lo:g}, {self.hi:g}{hi}"

    def _inside(self, x: float) -> bool:
        lo_ok = x > self.lo if self.lo_open else x >= self.lo
        hi_ok = x < self.hi if self.hi_open else x <= self.hi
        return math.isfinite(x) and lo_ok and hi_ok

    def convert(self, value, param, ctx):
        if isinstance(value, float):
            return value
        label = param.opts[0] if param is not None and param.opts else self.where or "value"
        text = str(value)
        try:
            x = _quantity(text, self.unit, label)
        except ValueError as exc:
            self.fail(str(exc), param, ctx)
        bare = not _has_unit(text)
        if not self._inside(x):
            unit = f" {self.unit}" if self.unit else ""
            from_table = f" ({self.where})" if self.where else ""
            hint = ""
            if bare and math.isfinite(x) and self.unit:
                from .units import unit_hint

                hint = unit_hint(x, self.unit, self._inside)
            self.fail(f"{x:g}{unit} is out of range {self._bounds()}{unit}{from_table}"
                      + (f"; {hint}" if hint else ""), param, ctx)
        if bare and self.check:
            _warn_plausible(self.check, [x], label)
        return x


def _warn_plausible(key: str, values, label: str) -> None:
    """One warning for the most implausible of bare ``values`` (if any)."""
    import warnings

    from .units import ImplausibleValueWarning, check_plausible

    for x in sorted(values, key=abs, reverse=True):
        msg = check_plausible(key, float(x), label)
        if msg:
            warnings.warn(msg, ImplausibleValueWarning, stacklevel=2)
            return


class FloatGrid(click.ParamType):
    """A list ``V1,V2,...`` of finite numbers or, if ``ranges``, a grid ``START:STOP:N``.

    Values are SI, or carry a unit: after every value (``"-0.3 mm,0.3 mm"``) or once at the end
    for all of them (``"-0.3,0,0.3 mm"``, ``"-0.3:0.3:601 mm"``).
    """

    name = "list"

    def __init__(self, ranges: bool = True, unit: str = "", check: str | None = None) -> None:
        self.ranges, self.unit, self.check = ranges, unit, check

    def convert(self, value, param, ctx):
        if isinstance(value, np.ndarray):
            return value
        text = str(value).strip()
        label = param.opts[0] if param is not None and param.opts else "list"
        try:
            if self.ranges and ":" in text:
                out, bare = parse_range(text, self.unit, label)
            else:
                out, bare = parse_list(text, self.unit, label)
        except ValueError as exc:
            self.fail(str(exc), param, ctx)
        if bare and self.check:
            _warn_plausible(self.check, out, label)
        return out


def _split_unit(text: str, unit: str, label: str) -> tuple[str, float, bool]:
    """``"601 mm"`` -> (``"601"``, factor of mm in ``unit``, False); a bare item -> factor 1."""
    parts = text.strip().split(None, 1)
    if len(parts) == 2 and unit:
        return parts[0], _quantity(f"1 {parts[1]}", unit, f"{label} unit"), False
    return text.strip(), 1.0, True


def parse_list(text: str, unit: str = "", label: str = "list") -> tuple[np.ndarray, bool]:
    """``"V1,V2,..."`` -> (1-D float array of finite values, all values bare).

    A unit may follow every value, or only the last one (then it applies to all). An empty item
    (``"1,,2"``) is an error, never dropped silently.
    """
    items = text.split(",")
    problems = []
    empty = [k + 1 for k, t in enumerate(items) if not t.strip()]
    if len(items) == len(empty):
        raise ValueError(f"{text!r}: expected comma-separated numbers")
    if empty:
        problems.append(f"item {', '.join(map(str, empty))} of {len(items)} is empty "
                        "(two commas in a row, or a trailing comma)")
    with_unit = [_has_unit(t) and len(t.split()) == 2 for t in items]
    common = 1.0
    if unit and with_unit[-1] and not any(with_unit[:-1]):
        # "-0.3,0,0.3 mm": the trailing unit applies to every value
        last, common, _ = _split_unit(items[-1], unit, label)
        items = [*items[:-1], last]
    values = []
    for t in items:
        if not t.strip():
            continue
        try:
            values.append(_quantity(t, unit, label) * common)
        except ValueError as exc:
            problems.append(str(exc))
    if problems:
        raise ValueError(f"{text!r}: " + "; ".join(problems))
    arr = np.array(values)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{text!r}: every value must be finite")
    return arr, common == 1.0 and not any(with_unit)


def parse_range(text: str, unit: str = "", label: str = "range") -> tuple[np.ndarray, bool]:
    """``"START:STOP:N [unit]"`` -> (``numpy.linspace(START, STOP, N)``, all bare).

    START < STOP, 2 <= N <= 1e6; a unit after N applies to START and STOP, or START and STOP
    carry their own (``"-0.3 mm:0.3 mm:601"``).
    """
    parts = text.split(":")
    if len(parts) != 3:
        raise ValueError(f"{text!r}: expected START:STOP:N")
    n_text, factor, bare = _split_unit(parts[2], unit, label)
    if not bare and (_has_unit(parts[0]) or _has_unit(parts[1])):
        raise ValueError(f"{text!r}: give the unit once after N, or after START and STOP")
    start = _quantity(parts[0], unit, label) * factor
    stop = _quantity(parts[1], unit, label) * factor
    bare = bare and not (_has_unit(parts[0]) or _has_unit(parts[1]))
    try:
        n = int(n_text)
    except ValueError:
        raise ValueError(f"{text!r}: N = {n_text!r} is not an integer") from None
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise ValueError(f"{text!r}: START and STOP must be finite")
    if not start < stop:
        raise ValueError(f"{text!r}: START must be less than STOP")
    if not 2 <= n <= 1_000_000:
        raise ValueError(f"{text!r}: N must be between 2 and 1000000")
    return np.linspace(start, stop, n), bare


def out_option(default: str = "out") -> Callable:
    """The shared ``--out DIR`` option (created on use by :func:`prepare_out`)."""
    return click.option(
        "--out", "out", type=click.Path(file_okay=False, dir_okay=True, path_type=Path),
        default=default, show_default=True, help="Output directory (created if missing).")


def prepare_out(out: Path) -> Path:
    """Create the output directory ``out`` (and parents); a clean error if impossible."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise click.ClickException(f"cannot create output directory {str(out)!r}: "
                                   f"{exc.strerror or exc}") from None
    return out


def headless_pyplot():
    """Select the non-interactive Agg backend (the CLI never opens windows) and return pyplot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def models_option(default: str = "all", names: Sequence[str] = ("--model", "-m")) -> Callable:
    """The shared ``--model NAME[,NAME...]|all`` option; the value is a list of ValveModel."""

    def convert(ctx, param, value):
        from .valves import parse_models

        try:
            models = parse_models(value)
        except ParameterError as exc:
            raise click.BadParameter(str(exc), ctx, param) from None
        if not models:
            raise click.BadParameter("no model given", ctx, param)
        return models

    return click.option(*names, "models", default=default, show_default=True,
                        callback=convert,
                        help="Model name (case-insensitive), comma-separated names, or 'all'.")


def format_table(rows: Sequence[dict[str, Any]], columns: Sequence[str], fmt: str = "text") -> str:
    """Render ``rows`` as an aligned text table, a Markdown table or CSV."""
    def cell(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):  # shortest round-trip digits, scientific when large/small
            if v != 0 and math.isfinite(v) and not 1e-3 <= abs(v) < 1e5:
                return np.format_float_scientific(v, trim="-")
            return np.format_float_positional(v, trim="-")
        return str(v)

    body = [[cell(r[c]) for c in columns] for r in rows]
    if fmt == "csv":
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(columns)
        w.writerows(body)
        return buf.getvalue().rstrip("\n")
    if fmt == "md":
        lines = ["| " + " | ".join(columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
        lines += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in body]
        return "\n".join(lines)
    widths = [max(len(c), *(len(r[i]) for r in body)) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True)).rstrip(),
             "  ".join("-" * w for w in widths)]
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)).rstrip()
              for r in body]
    return "\n".join(lines)


format_option = click.option("--format", "fmt", type=click.Choice(["text", "md", "csv"]),
                             default="text", show_default=True, help="Table format.")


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

    from .params import InputWarning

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
    """Servovalve fluid-dynamic models (linear, A, C1-C5, C5q, SQ, HF) and their EHA test bench.

    Bare numbers are SI (m, m^3/s, Pa, s); a quantity with a unit is converted:
    --psr "210 bar", --qj "-6:6:5 L/min", --xs "-0.3:0.3:601 mm", --dt "10 us".
    """
    _show_input_warnings(ctx)


# --------------------------------------------------------------------------------------------
# 3a. characteristic: P12-xS families (paper Figs. 2, 5-7, 11)
# --------------------------------------------------------------------------------------------


@main.command()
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
    from .characteristics import make_valve, maps_to_frame, pressure_maps
    from .io import atomic_write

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
        from .plotting import plot_characteristic_grid

        png = out / "characteristic.png"
        plot_characteristic_grid(maps, path=png)
        click.echo(f"wrote {png}")


# --------------------------------------------------------------------------------------------
# 3b. params: the default parameter table
# --------------------------------------------------------------------------------------------


@main.command()
@format_option
@click.option("--scenario", "scenario_file", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Show this scenario's values instead of the defaults.")
@click.option("--datasheet", "datasheet_file", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Show the valve derived from this data-sheet TOML file "
                                 "(derived values tagged [datasheet]).")
@cli_errors
def params(fmt, scenario_file, datasheet_file):
    """Print the parameters (name, value, unit, allowed range, provenance tag): the defaults,
    or those of --scenario FILE and/or --datasheet FILE (derived values tagged [datasheet])."""
    from .params import parameter_rows

    if scenario_file is None and datasheet_file is None:
        rows = parameter_rows()
    else:
        rows = _scenario(scenario_file, datasheet=datasheet_file, check=False).parameter_rows()
    click.echo(format_table(rows, ("name", "value", "unit", "bounds", "tag", "description"),
                            fmt))


# --------------------------------------------------------------------------------------------
# 3c. models: the registry
# --------------------------------------------------------------------------------------------


@main.command()
@format_option
@cli_errors
def models(fmt):
    """List the valve models of the registry."""
    from .valves import MODELS

    rows = [{"name": m.name, "formulation": m.formulation, "equation": m.equation,
             "description": m.description} for m in MODELS.values()]
    click.echo(format_table(rows, ("name", "formulation", "equation", "description"), fmt))


# --------------------------------------------------------------------------------------------
# 3d. simulate / compare / demo: the EHA bench (paper Figs. 8-13)
# --------------------------------------------------------------------------------------------

scenario_option = click.option(
    "--scenario", "scenario_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
    help="Scenario TOML file (default: the paper's scenario shipped with the package).")
gains_option = click.option(
    "--gains", type=click.Choice(["analytic", "fit"]), default=None,
    help="Simplified-model gains from the HF valve: Merritt's formulas or a least-squares fit "
         "to the HF static map (default: the scenario's, 'analytic' for the paper's).")
LONG_RUN_STEPS = 2_000_000  # show a progress bar above this many steps


def _parse_sets(ctx, param, values) -> dict[str, dict[str, str]]:
    """``--set section.key=VALUE`` (repeatable) -> nested overrides like a scenario file."""
    over: dict[str, dict[str, str]] = {}
    for item in values or ():
        key, sep, val = item.partition("=")
        path = key.strip().split(".")
        if not sep or len(path) != 2 or not all(path) or not val.strip():
            raise click.BadParameter(
                f"{item!r}: expected SECTION.KEY=VALUE, e.g. jack.mass=20 or "
                "supply.psr_nom=\"210 bar\" (see servovalve params)", ctx, param)
        val = val.strip()
        # switches as TOML writes them; every other value is parsed by its table (SI or unit)
        over.setdefault(path[0], {})[path[1]] = {"true": True, "false": False}.get(val, val)
    return over


set_option = click.option(
    "--set", "sets", multiple=True, metavar="SECTION.KEY=VALUE", callback=_parse_sets,
    help="Change one scenario value, SI or with a unit (repeatable): --set jack.mass=\"20 kg\" "
         "--set supply.psr_nom=\"210 bar\"; a profile as a constant: --set "
         "profiles.psr=\"150 bar\". Keys as in `servovalve params`.")


datasheet_option = click.option(
    "--datasheet", "datasheet_file", type=click.Path(dir_okay=False, path_type=Path),
    default=None, metavar="FILE",
    help="Valve from a data-sheet TOML file (rated_flow, rated_dp, null_leakage, f_90deg, "
         "f_3db, damping, hysteresis, threshold, null_bias, rated_current, pressure_gain, lap; "
         "SI or with units): applied after --scenario, before --set; fields not given keep "
         "the scenario's values (docs/datasheet.md).")


def apply_datasheet(sc, datasheet_file: Path | None):
    """The scenario with the valve of ``--datasheet FILE`` derived into it (or unchanged)."""
    if datasheet_file is None:
        return sc
    from .datasheet import load_datasheet

    try:
        return sc.with_datasheet(load_datasheet(datasheet_file))
    except ParameterError as exc:
        msg = str(exc)
        raise ParameterError(msg if msg.startswith(str(datasheet_file)) else
                             f"--datasheet {datasheet_file}: {msg}") from None


def _scenario(scenario_file: Path | None, dt: float | None = None,
              record_dt: float | None = None, sets: dict | None = None,
              datasheet: Path | None = None, check: bool = True):
    """The scenario of a bench command: file (or the paper's), then --datasheet, then --set,
    then --dt options.

    Its advisories (long run, record_dt < dt, ...) are shown as warnings on stderr.
    """
    from .bench import load_scenario

    sc = apply_datasheet(load_scenario(scenario_file), datasheet)
    over: dict[str, dict] = {k: dict(v) for k, v in (sets or {}).items()}
    if sets:
        sc = _apply_sets(sc, over)
    num = {}
    if dt is not None:
        num["dt"] = dt
        if record_dt is None and sc.numerics.record_dt < dt:
            # a coarser step than the scenario's recording interval: record every step (the
            # same output), without a warning about a record_dt the user did not write
            num["record_dt"] = dt
    if record_dt is not None:
        num["record_dt"] = record_dt
    if num:
        sc = sc.updated(numerics=num)
    if check:
        sc.check()
    return sc


def _apply_sets(sc, over: dict):
    """Apply --set values, warning for bare numbers that look like unit mistakes."""
    from .bench.scenario import warn_implausible

    warn_implausible(over)
    try:
        return sc.updated(over)
    except ParameterError as exc:
        raise ParameterError(f"--set: {exc}") from None


force_option = click.option(
    "--force", is_flag=True,
    help="Use a non-empty DIR that holds a previous servovalve output: its files are removed "
         "first (only files servovalve writes; anything else makes the command refuse).")


def _open_out(out: Path, command: str, force: bool):
    """The run's output folder (:class:`~servovalve.io.OutputFolder`); a clean error if not."""
    from .io import OutputFolder, OutputFolderError

    try:
        return OutputFolder.open(out, command, force=force)
    except OutputFolderError as exc:
        raise click.ClickException(str(exc)) from None


# ---- compilation notice -------------------------------------------------------------------

#: Cold compilation of one bench kernel, wall clock, measured on the 2-core development machine
#: (pressure formulation 11.6 s, flow formulation C5q 7.0 s, HF 19.5 s; HF Newton 53.7 s with
#: the machine under load), as the range printed.
COMPILE_SECONDS = (10, 60)
_NOTED: set[str] = set()


def _kernel_cached(dispatcher) -> bool | None:
    """Is a compiled entry point ready: in memory, or in numba's on-disk cache (None: unknown)?

    Reads numba's cache index the way numba does when it loads (same key: signature, target,
    code and closure hashes), without compiling or loading anything.
    """
    if dispatcher.signatures:
        return True
    try:
        cache = dispatcher._cache
        codegen = dispatcher.targetctx.codegen()
        index = cache._cache_file._load_index()
        return any(cache._index_key(key[0], codegen) == key for key in index)
    except Exception:  # a numba without these internals: say nothing rather than guess
        return None


def _kernel_kind(model, scheme: str = "default") -> int:
    """Kernel code a model runs with (``scheme`` applies to HF, the model with port states)."""
    return model.strategy.kind_for(scheme if model.strategy.has_ports else "default")


def _cold_models(models, scheme: str = "default", ideal: bool = True) -> list[str]:
    """Names of ``models`` whose bench kernel is neither compiled nor cached (``ideal``: the
    kernel of an EHSV without threshold, hysteresis and 2nd order, see ``EHSV.ideal``)."""
    from .bench.kernel import RUN_CHUNK, RUN_CHUNK_PLAIN

    entries = RUN_CHUNK_PLAIN if ideal else RUN_CHUNK
    return [m.name for m in models if _kernel_cached(entries[_kernel_kind(m, scheme)]) is False]


def _note_compilation(models, scheme: str = "default", sc=None) -> None:
    """Say once per model (stderr) that its kernel for scenario ``sc`` (default: the paper's)
    is about to be compiled, and roughly for how long. Costs a look at numba's cache index,
    nothing per step."""
    ideal = True if sc is None else sc.ehsv.ideal
    names = set(_cold_models(models, scheme, ideal)) - _NOTED
    cold = [m for m in models if m.name in names]
    if not cold:
        return
    _NOTED.update(m.name for m in cold)
    n = len({_kernel_kind(m, scheme) for m in cold})
    lo, hi = COMPILE_SECONDS
    click.echo(f"note: compiling {n} simulation kernel{'s' * (n > 1)} for "
               f"{', '.join(m.name for m in cold)}: first run after installing or changing "
               f"servovalve, about {lo}-{hi} s each, once (later runs load them from the "
               "cache); the times and rates printed exclude it", err=True)


def _bench_figures(res, out: Path) -> list[Path]:
    from .plotting import plot_bench, plot_p12_transient

    name = res.model.lower()
    paths = [out / f"{name}.png", out / f"{name}_p12_transient.png"]
    plot_bench(res, path=paths[0])
    plot_p12_transient(res, path=paths[1],
                       title=f"{res.model}: P12 after the load step (paper Figs. 12-13)")
    return paths


@main.command()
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

    from .bench import simulate as run
    from .compare import run_status

    for m in models:
        try:
            m.strategy.kind_for(scheme)
        except ValueError:
            raise click.BadParameter(f"{scheme!r} is a scheme of model HF only; model {m.name} "
                                     "has one scheme (use --scheme default)",
                                     param_hint="'--scheme'") from None
    sc = _scenario(scenario_file, dt, record_dt, sets, datasheet=datasheet_file)
    show = progress if progress is not None else sc.n_steps > LONG_RUN_STEPS
    # simplified gains only when a model uses them (HF runs valves they cannot represent)
    valve = sc.valve(gains) if any(m.strategy.needs_gains for m in models) else None
    folder = _open_out(out, "simulate", force)
    out = folder.path
    if plot:
        headless_pyplot()
    _note_compilation(models, scheme, sc)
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
        folder.add(*written, status={m.name: dict(res.status)})
        ok, status = run_status(res)
        if not ok:
            bad.append(m.name)
        compiled = f"; set-up and compilation {setup:.1f} s, excluded" if setup >= 0.5 else ""
        click.echo(f"{m.name}: status {status}; {res.n_steps} steps in "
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
        from .compare import run_status

        ok, status = run_status(res)
        compiled = f", set-up and compilation {setup:.1f} s" if setup >= 0.5 else ""
        echo_err(f" {status if ok else 'NOT OK: ' + status} ({res.wall_time * 1e3:.1f} ms"
                 f"{compiled})")

    return on_model


def _run_comparison(models, reference, gains, sc, folder, plot: bool, echo=click.echo):
    from .compare import compare as run_compare
    from .compare import run_status
    from .io import atomic_write
    from .valves import get_model

    out = folder.path
    show = sc.n_steps > LONG_RUN_STEPS
    _note_compilation([*models, get_model(reference)], sc=sc)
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
    folder.add(*files.values(), status={n: dict(r.status) for n, r in cmp.results.items()})
    if plot:
        headless_pyplot()
        from .plotting import plot_overlay, plot_p12_transient

        files["overlay"] = out / "overlay.png"
        plot_overlay(cmp.results, path=files["overlay"], reference=cmp.reference)
        files["transient"] = out / "p12_transient.png"
        # the showcase incompressible models (no ringing) and every model with hydraulic
        # capacity, as their registry entries say
        from .valves.registry import get_model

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


@main.command()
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
    from .valves import get_model

    get_model(reference)  # a clean error for a bad name before anything runs
    sc = _scenario(scenario_file, sets=sets, datasheet=datasheet_file)
    folder = _open_out(out, "compare", force)
    _, files = _run_comparison(models, reference, gains, sc, folder, plot)
    folder.finish()
    click.echo(f"wrote {files['table_csv']}, {files['table_md']} and figures in {folder.path}")


@main.command()
@out_option(default="demo")
@force_option
@cli_errors
def demo(out, force):
    """The paper in one command: characteristic grid + bench comparison of all 8 models.

    Writes every figure and table into DIR with an index.md that shows the comparison table
    and links every figure. DIR must be new or empty (--force replaces a previous demo).
    """
    from .bench import default_scenario
    from .characteristics import make_valve, maps_to_frame, pressure_maps
    from .io import atomic_write
    from .plotting import plot_characteristic_grid
    from .valves import parse_models

    folder = _open_out(out, "demo", force)
    out = folder.path
    headless_pyplot()
    models = parse_models("all")
    _note_compilation(models)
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
    sc = default_scenario()
    cmp, files = _run_comparison(models, "HF", None, sc, folder, True)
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


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


@main.group(cls=StudyGroup)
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

    from .study import load_study, run_study, study_summary_rows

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
    except KeyboardInterrupt:
        # every committed chunk is kept (checksummed); say how to go on, then abort as usual
        import shlex

        click.echo(f"\ninterrupted: the chunks completed so far are kept in {out}; resume with:"
                   f"\n  servovalve study {shlex.quote(str(study_file))} --out "
                   f"{shlex.quote(str(out))} --resume", err=True)
        raise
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
    from .study import verify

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



# --------------------------------------------------------------------------------------------
# fmu: FMI 2.0 co-simulation export (docs/fmi.md)
# --------------------------------------------------------------------------------------------


@main.command()
@click.option("--model", "-m", "model", default="C5q", show_default=True,
              help="Valve model (see servovalve models).")
@scenario_option
@datasheet_option
@set_option
@click.option("--component", type=click.Choice(["bench", "valve"]), default="bench",
              show_default=True,
              help="bench: inputs com, fr, psr -> xj, dxj, p12, xs (p1, p2 for HF); valve: the "
                   "valve law alone (spool or current, port pressures or flow -> flows or P12).")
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
    from .fmi import export_fmu

    if component == "bench" and valve_input != "spool":
        raise click.BadParameter("applies to --component valve only", param_hint="--valve-input")
    sc = _scenario(scenario_file, sets=sets, datasheet=datasheet_file)
    path = export_fmu(out, model, sc, component=component, valve_input=valve_input,
                      gains=gains)
    from .valves.registry import get_model

    click.echo(f"wrote {path} ({component}, model {get_model(model).name}, solver step "
               f"numerics.dt = {sc.numerics.dt:g} s)")


from .cli_fit import fit as _fit  # noqa: E402  (parameter identification, docs/identify.md)
from .cli_linear import linearize_cmd  # noqa: E402  (small-signal models, docs/linear.md)
from .cli_rig import rig as _rig_command  # noqa: E402  (the virtual test stand, docs/rig.md)

main.add_command(linearize_cmd)
main.add_command(_rig_command)
main.add_command(_fit)

if __name__ == "__main__":  # pragma: no cover
    main()
