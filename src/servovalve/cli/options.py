"""Shared pieces of the command line: error handling, number / list / range option types with
units, the ``--out`` folder, the scenario options (``--scenario``, ``--datasheet``, ``--set``,
``--gains``, ``--force``) and the compilation notice.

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

from ..params import ParameterError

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
            from ..bench import SimulationError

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
    from ..units import UnitError, parse_quantity

    try:
        return parse_quantity(text, unit, name)
    except UnitError as exc:
        raise ValueError(str(exc)) from None


def table_field(path: str):
    """The parameter-table field ``section.name`` (its metadata holds unit and bounds)."""
    import dataclasses

    from ..bench.scenario import SECTIONS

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
                from ..units import unit_hint

                hint = unit_hint(x, self.unit, self._inside)
            self.fail(f"{x:g}{unit} is out of range {self._bounds()}{unit}{from_table}"
                      + (f"; {hint}" if hint else ""), param, ctx)
        if bare and self.check:
            _warn_plausible(self.check, [x], label)
        return x


def _warn_plausible(key: str, values, label: str) -> None:
    """One warning for the most implausible of bare ``values`` (if any)."""
    import warnings

    from ..units import ImplausibleValueWarning, check_plausible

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
        from ..valves import parse_models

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


def model_option(help: str = "Valve model (see servovalve models).") -> Callable:
    """``--model/-m NAME``: one valve model, C5q by default."""
    return click.option("--model", "-m", "model", default="C5q", show_default=True, help=help)


format_option = click.option("--format", "fmt", type=click.Choice(["text", "md", "csv"]),
                             default="text", show_default=True, help="Table format.")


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
         "SI or with units): derived after --scenario and every --set, whatever their order "
         "(as a scenario file's [datasheet]); fields not given keep the scenario's values, and "
         "a --set of a value the sheet derives is refused as over-determined "
         "(docs/datasheet.md).")


def apply_datasheet(sc, datasheet_file: Path | None, written=frozenset()):
    """The scenario with the valve of ``--datasheet FILE`` derived into it (or unchanged).

    ``written``: the parameters (``section.name``) the same command line sets with ``--set``; a
    sheet that derives one of them is over-determined (refused, naming both).
    """
    if datasheet_file is None:
        return sc
    from ..datasheet import load_datasheet

    try:
        return sc.with_datasheet(load_datasheet(datasheet_file), written=written)
    except ParameterError as exc:
        msg = str(exc)
        raise ParameterError(msg if msg.startswith(str(datasheet_file)) else
                             f"--datasheet {datasheet_file}: {msg}") from None


def cli_scenario(scenario_file: Path | None, dt: float | None = None,
              record_dt: float | None = None, sets: dict | None = None,
              datasheet: Path | None = None, check: bool = True):
    """The scenario of a bench command: file (or the paper's), then --set, then --datasheet,
    then --dt options.

    The sheet is derived last, as a scenario file's ``[datasheet]`` is after the file's tables:
    the valve is the same whatever the order of ``--datasheet`` and ``--set`` on the line (the
    sheet's leakage is met at a ``--set supply.psr_nom``), and a ``--set`` of a value the sheet
    derives is over-determined. Its advisories (long run, record_dt < dt, ...) are shown as
    warnings on stderr.
    """
    from ..bench import load_scenario
    from ..bench.scenario import SECTIONS

    sc = load_scenario(scenario_file)
    over: dict[str, dict] = {k: dict(v) for k, v in (sets or {}).items()}
    if sets:
        sc = _apply_sets(sc, over)
    written = {f"{sec}.{k}" for sec, vals in over.items() if sec in SECTIONS for k in vals}
    sc = apply_datasheet(sc, datasheet, written)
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
    from ..bench.scenario import warn_implausible

    warn_implausible(over)
    try:
        return sc.updated(over)
    except ParameterError as exc:
        raise ParameterError(f"--set: {exc}") from None


force_option = click.option(
    "--force", is_flag=True,
    help="Use a non-empty DIR that holds a previous servovalve output: its files are removed "
         "first (only files servovalve writes; anything else makes the command refuse).")


def open_out(out: Path, command: str, force: bool):
    """The run's output folder (:class:`~servovalve.io.OutputFolder`); a clean error if not."""
    from ..io import OutputFolder, OutputFolderError

    try:
        return OutputFolder.open(out, command, force=force)
    except OutputFolderError as exc:
        raise click.ClickException(str(exc)) from None


# ---- compilation notice -------------------------------------------------------------------

#: The range of seconds the notice quotes for compiling one bench kernel; it spans the
#: formulations (the figures per kernel are in docs/development.md, Compile cache).
COMPILE_SECONDS = (10, 60)
_NOTED: set[str] = set()


def _cold_models(models, scheme: str = "default", ideal: bool = True,
                 fast: bool = False) -> list[str]:
    """Names of ``models`` whose bench kernel is neither compiled nor cached (``ideal``: the
    kernel of an EHSV without threshold, hysteresis and 2nd order, see ``EHSV.ideal``;
    ``fast``: its fast-math variant, ``numerics.fast_math``)."""
    from ..bench.kernel import chunk_entry_for
    from ..bench.precompile import kernel_code, kernel_ready

    return [m.name for m in models
            if kernel_ready(chunk_entry_for(kernel_code(m, scheme), ideal, fast)) is False]


def note_compilation(models, scheme: str = "default", sc=None) -> None:
    """Say once per model (stderr) that its kernel for scenario ``sc`` (default: the paper's)
    is about to be compiled, and roughly for how long. Costs a look at numba's cache index,
    nothing per step."""
    from ..bench.precompile import kernel_code

    ideal = True if sc is None else sc.ehsv.ideal
    fast = False if sc is None else sc.numerics.fast_math
    names = set(_cold_models(models, scheme, ideal, fast)) - _NOTED
    cold = [m for m in models if m.name in names]
    if not cold:
        return
    _NOTED.update(m.name for m in cold)
    n = len({kernel_code(m, scheme) for m in cold})
    lo, hi = COMPILE_SECONDS
    click.echo(f"note: compiling {n} simulation kernel{'s' * (n > 1)} for "
               f"{', '.join(m.name for m in cold)}: first run after installing or changing "
               f"servovalve, about {lo}-{hi} s each, once (later runs load them from the "
               "cache); the times and rates printed exclude it", err=True)


