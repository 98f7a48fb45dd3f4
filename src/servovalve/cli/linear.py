"""``servovalve linearize``: small-signal models, margins and Bode plot at an operating point."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import click
import numpy as np

from .options import (
    FiniteFloat,
    cli_errors,
    cli_scenario,
    datasheet_option,
    force_option,
    gains_option,
    headless_pyplot,
    model_option,
    open_out,
    out_option,
    scenario_option,
    set_option,
)

#: Files the command writes into its folder.
OUTPUTS = ("linear.json", "linear.csv", "linear_bode.png")


def _fmt_poles(poles) -> list[str]:
    out = []
    for z in sorted(poles, key=lambda z: (abs(z), z.imag)):
        if z.imag < 0:
            continue
        if abs(z.imag) > 1e-9 * abs(z):
            wn = abs(z)
            out.append(f"{z.real:.4g} ± {z.imag:.4g}j rad/s (f_n {wn / (2 * math.pi):.4g} Hz, "
                       f"ζ {-z.real / wn:.3g})")
        else:
            out.append(f"{z.real:.4g} rad/s ({abs(z.real) / (2 * math.pi):.4g} Hz)")
    return out


def summary_text(lin) -> str:
    """The printed summary of a :class:`~servovalve.linear.LinearModel` (units on every line)."""
    s = lin.summary()
    p, v, e, m = lin.point, s["valve"], s["ehsv"], s["margins"]
    lines = [
        f"model {lin.model}: small-signal model at XJ = {p.xj * 1e3:g} mm, FR = {p.fr:g} N, "
        f"PSR = {p.psr:.4g} Pa ({p.psr / 1e5:.4g} bar)",
        f"  operating point: xS = {p.xs * 1e6:.5g} µm, i = {p.current * 1e3:.5g} mA, "
        f"Com = {p.com * 1e3:.6g} mm, P12 = {p.p12:.5g} Pa"
        + (f", P1 = {p.p1:.5g} Pa, P2 = {p.p2:.5g} Pa" if math.isfinite(p.p1) else ""),
        f"  valve: Kq = {v['kq_m2_s']:.5g} m^2/s, Kc = {v['kc_m3_s_pa']:.5g} m^3/(s Pa), "
        f"Kp = Kq/Kc = {v['kp_pa_m']:.5g} Pa/m, dQJ/dPSR = {v['kpsr_m3_s_pa']:.4g} m^3/(s Pa)",
        f"         derivatives: {v['method']}",
        f"  EHSV xS/i: -90° at {e['f_90deg_hz']:.4g} Hz, -3 dB at {e['f_3db_hz']:.4g} Hz",
    ]
    h = s["hydraulic"]
    if h:
        lines.append(f"  hydraulic resonance (spool held): f_n = {h['f_n_hz']:.5g} Hz "
                     f"({h['w_n']:.5g} rad/s), damping ζ = {h['zeta']:.4g}")
    elif not lin.hydraulic_states:
        poles = lin.hydraulic_poles()
        lines.append(f"  hydraulic resonance: none (incompressible pressure model; jack pole "
                     f"{poles[0].real:.4g} rad/s from the valve's counter-reaction)")
    else:
        lines.append("  hydraulic resonance: over-damped (poles "
                     + ", ".join(f"{z.real:.4g}" for z in lin.hydraulic_poles()) + " rad/s)")
    gm = (f"{m['gain_margin_db']:.4g} dB at {m['phase_crossover_hz']:.4g} Hz"
          if math.isfinite(m["gain_margin_db"]) else "infinite (no -180° crossing)")
    pm = (f"{m['phase_margin_deg']:.4g}° at {m['gain_crossover_hz']:.4g} Hz"
          if math.isfinite(m["phase_margin_deg"]) else "infinite (no 0 dB crossing)")
    lines += [
        f"  open loop L = GA·XJ/i: velocity gain Kv = {s['open_loop_velocity_gain_1_s']:.4g} 1/s",
        f"    gain margin {gm}; phase margin {pm}",
        f"  closed loop XJ/Com: bandwidth (-3 dB) {s['closed_loop_bandwidth_hz']:.4g} Hz",
        "    poles: " + "; ".join(_fmt_poles(lin.poles())),
        f"  dry friction: {lin.dry_friction}",
        "  not in the model: current and spool saturation, end stops (valid for small "
        "deviations only)",
    ]
    return "\n".join(lines)


def _csv_text(lin, f: np.ndarray) -> str:
    # name, system, output, input, unit of the magnitude (in the column name)
    chans = (("ehsv", "ehsv", "xs", "i", "m_a"), ("valve", "ehsv_valve", "qj", "i", "m3_s_a"),
             ("open_loop", "open_loop", "xj", "e", "m_m"),
             ("closed_loop", "closed_loop", "xj", "com", "m_m"),
             ("compliance", "closed_loop", "xj", "fr", "m_n"))
    cols, data = ["f_hz"], [f]
    for name, sysn, o, i, unit in chans:
        h = lin.response(sysn, o, i, f)
        cols += [f"{name}_mag_{unit}", f"{name}_db", f"{name}_deg"]
        data += [np.abs(h), 20 * np.log10(np.abs(h)), np.degrees(np.unwrap(np.angle(h)))]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for row in np.column_stack(data):
        w.writerow([f"{x:.10g}" for x in row])
    return buf.getvalue()


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if math.isfinite(x) else str(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


@click.command("linearize")
@model_option("Valve model (linear, A, C1, C2, C3, C5, C5q, SQ, HF).")
@scenario_option
@datasheet_option
@set_option
@gains_option
@click.option("--xj", type=FiniteFloat(unit="m"), default=0.0, show_default=True,
              help="Jack position of the operating point [m] (e.g. \"20 mm\"): sets V1, V2.")
@click.option("--load", "load", type=FiniteFloat(unit="N"), default=None,
              help="Constant load FR [N] (> 0 opposes +XJ); default the scenario's at t = 0.")
@click.option("--psr", type=FiniteFloat(lo=0.0, lo_open=True, unit="Pa", check="psr"),
              default=None, help="Supply minus return pressure [Pa] (e.g. \"200 bar\"); "
                                 "default the scenario's at t = 0.")
@click.option("--dry-friction", type=click.Choice(["omit", "equivalent"]), default="omit",
              show_default=True,
              help="Dry (Coulomb) friction has no linearisation: omit it, or add the "
                   "describing-function viscous term 4·FDJ/(π·V) (needs --dry-velocity).")
@click.option("--dry-velocity", type=FiniteFloat(lo=0.0, lo_open=True, unit="m/s"),
              default=None, help="Jack speed amplitude V [m/s] of --dry-friction equivalent.")
@click.option("--fmin", type=FiniteFloat(lo=0.0, lo_open=True, unit="Hz"), default=0.1,
              show_default=True, help="Lowest frequency of the response [Hz].")
@click.option("--fmax", type=FiniteFloat(lo=0.0, lo_open=True, unit="Hz"), default=3000.0,
              show_default=True, help="Highest frequency of the response [Hz].")
@click.option("--plot/--no-plot", default=True, show_default=True, help="Write the Bode figure.")
@out_option(default="linear")
@force_option
@cli_errors
def linearize_cmd(model, scenario_file, datasheet_file, sets, gains, xj, load, psr, dry_friction,
                  dry_velocity, fmin, fmax, plot, out, force):
    """Small-signal model of the EHSV, EHSV + valve and the position loop around an operating
    point (XJ, load, PSR): prints the valve coefficients, the hydraulic natural frequency and
    damping, gain and phase margins, closed-loop bandwidth and poles; writes DIR/linear.json,
    DIR/linear.csv (frequency responses) and DIR/linear_bode.png. The Python API is
    servovalve.linear.linearize (python-control objects); docs/linear.md.
    """
    from ..linear import linearize

    if not fmin < fmax:
        raise click.BadParameter(f"--fmin {fmin:g} Hz must be below --fmax {fmax:g} Hz",
                                 param_hint="--fmin")
    if dry_friction == "omit" and dry_velocity is not None:
        raise click.BadParameter("applies to --dry-friction equivalent only",
                                 param_hint="--dry-velocity")
    if dry_friction == "equivalent" and dry_velocity is None:
        raise click.BadParameter("--dry-friction equivalent needs --dry-velocity V [m/s]",
                                 param_hint="--dry-velocity")
    sc = cli_scenario(scenario_file, sets=sets, datasheet=datasheet_file)
    lin = linearize(model, sc, xj=xj, fr=load, psr=psr, gains=gains, dry_friction=dry_friction,
                    dry_velocity=dry_velocity)
    text = summary_text(lin)
    f = np.geomspace(fmin, fmax, 600)
    folder = open_out(Path(out), "linearize", force)
    from ..io import atomic_write

    summ = lin.summary()
    summ["units"] = "SI; frequencies in Hz, margins in dB and degrees"
    atomic_write(folder.path / "linear.json", json.dumps(_jsonable(summ), indent=1) + "\n")
    folder.add(folder.path / "linear.json")
    atomic_write(folder.path / "linear.csv", _csv_text(lin, f))
    folder.add(folder.path / "linear.csv")
    if plot:
        plt = headless_pyplot()
        fig = lin.bode(folder.path / "linear_bode.png", f=f)
        plt.close(fig)
        folder.add(folder.path / "linear_bode.png")
    folder.finish()
    click.echo(text)
    click.echo(f"wrote {', '.join(str(folder.path / n) for n in folder.files)}")
