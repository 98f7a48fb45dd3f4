"""Command-line interface ``servovalve``: thin — parse, call the library, write files.

Layout of this module:

1. shared helpers — error handling (:func:`cli_errors`), number / list / range option types,
   the ``--out`` directory option, text tables;
2. the ``main`` group;
3. one section per command (``characteristic``, ``params``, ``models``; later ``simulate``,
   ``compare``, ``demo``, ``study``).

Every value on the command line is in SI units (m, m^3/s, Pa). Bad input is reported as a click
error naming the option, never as a traceback; :class:`~servovalve.params.ParameterError` raised
by the library is turned into a clean error by :func:`cli_errors`.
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
        except OSError as exc:
            where = f": {exc.filename}" if getattr(exc, "filename", None) else ""
            raise click.ClickException(f"{exc.strerror or exc}{where}") from None

    return wrapper


def _to_float(text: str) -> float:
    try:
        return float(text.strip())
    except ValueError:
        raise ValueError(f"{text.strip()!r} is not a number") from None


class FiniteFloat(click.ParamType):
    """A finite float, optionally bounded: ``FiniteFloat(lo=0, lo_open=True)`` is (0, inf)."""

    name = "number"

    def __init__(self, lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False,
                 unit: str = "") -> None:
        self.lo, self.hi, self.lo_open, self.unit = lo, hi, lo_open, unit

    def convert(self, value, param, ctx):
        if isinstance(value, float):
            x = value
        else:
            try:
                x = _to_float(str(value))
            except ValueError as exc:
                self.fail(str(exc), param, ctx)
        ok = math.isfinite(x) and (x > self.lo if self.lo_open else x >= self.lo) and x <= self.hi
        if not ok:
            lo = "(" if self.lo_open or self.lo == -math.inf else "["
            hi = ")" if self.hi == math.inf else "]"
            unit = f" {self.unit}" if self.unit else ""
            self.fail(f"{x:g}{unit} is out of range {lo}{self.lo:g}, {self.hi:g}{hi}{unit}",
                      param, ctx)
        return x


class FloatGrid(click.ParamType):
    """A list ``V1,V2,...`` of finite numbers or, if ``ranges``, a grid ``START:STOP:N``."""

    name = "list"

    def __init__(self, ranges: bool = True) -> None:
        self.ranges = ranges

    def convert(self, value, param, ctx):
        if isinstance(value, np.ndarray):
            return value
        text = str(value).strip()
        try:
            if self.ranges and ":" in text:
                return parse_range(text)
            return parse_list(text)
        except ValueError as exc:
            self.fail(str(exc), param, ctx)


def parse_list(text: str) -> np.ndarray:
    """``"V1,V2,..."`` -> 1-D float array (finite values, at least one)."""
    items = [t for t in text.split(",") if t.strip()]
    if not items:
        raise ValueError(f"{text!r}: expected comma-separated numbers")
    values = np.array([_to_float(t) for t in items])
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{text!r}: every value must be finite")
    return values


def parse_range(text: str) -> np.ndarray:
    """``"START:STOP:N"`` -> ``numpy.linspace(START, STOP, N)``, START < STOP, N >= 2."""
    parts = text.split(":")
    if len(parts) != 3:
        raise ValueError(f"{text!r}: expected START:STOP:N")
    start, stop = _to_float(parts[0]), _to_float(parts[1])
    try:
        n = int(parts[2].strip())
    except ValueError:
        raise ValueError(f"{text!r}: N = {parts[2].strip()!r} is not an integer") from None
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise ValueError(f"{text!r}: START and STOP must be finite")
    if not start < stop:
        raise ValueError(f"{text!r}: START must be less than STOP")
    if not 2 <= n <= 1_000_000:
        raise ValueError(f"{text!r}: N must be between 2 and 1000000")
    return np.linspace(start, stop, n)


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


def models_option(default: str = "all") -> Callable:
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

    return click.option("--model", "-m", "models", default=default, show_default=True,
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


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="servovalve")
def main() -> None:
    """Servovalve fluid-dynamic models (linear, A, C1-C5, C5q, HF) and their EHA test bench.

    All values are in SI units: m, m^3/s, Pa.
    """


# --------------------------------------------------------------------------------------------
# 3a. characteristic: P12-xS families (paper Figs. 2, 5-7, 11)
# --------------------------------------------------------------------------------------------


@main.command()
@models_option()
@click.option("--qj", type=FloatGrid(ranges=True), default=None,
              help="Regulated flows, one curve each [m^3/s]: V1,V2,... or START:STOP:N. "
                   "Default -1e-4,-5e-5,0,5e-5,1e-4 (±6 and ±3 L/min).")
@click.option("--xs", type=FloatGrid(ranges=True), default=None,
              help="Spool displacements [m]: V1,V2,... or START:STOP:N. "
                   "Default -3e-4:3e-4:601 (1 µm steps).")
@click.option("--psr", type=FiniteFloat(lo=0.0, lo_open=True, unit="Pa"), default=20e6,
              show_default=True, help="Supply minus return pressure PSR [Pa].")
@click.option("--clk", type=FiniteFloat(unit="m^3/(s Pa)"), default=0.0, show_default=True,
              help="Port-to-port leakage CLk [m^3/(s Pa)], for the simplified gains and the HF "
                   "geometry alike.")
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
                       f"floor, {n_nc} not converged (dotted in the figure)")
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
@cli_errors
def params(fmt):
    """Print the default parameters (name, value, unit, allowed range, provenance tag)."""
    from .params import parameter_rows

    click.echo(format_table(parameter_rows(),
                            ("name", "value", "unit", "bounds", "tag", "description"), fmt))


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


if __name__ == "__main__":  # pragma: no cover
    main()
