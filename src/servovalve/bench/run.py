"""Run the EHA bench: validated scenario -> packed parameters -> compiled kernel -> Result."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from ..params import ParameterError
from ..valves import hf as _hf
from ..valves.c5q import c5q_steady_p12
from ..valves.registry import FLOW, HF, PRESSURE, Valve, ValveModel, get_model
from . import kernel as K
from .ehsv import ehsv_discrete
from .result import SIGNAL_INFO, Result
from .scenario import Scenario, default_scenario

__all__ = ["simulate", "pack", "initial_state", "SimulationError", "profile_arrays"]

_KIND = {PRESSURE: K.KIND_PRESSURE, FLOW: K.KIND_FLOW, HF: K.KIND_HF}
_CHUNK = 200_000  # steps per kernel call when progress is shown


class SimulationError(RuntimeError):
    """The integration produced a non-finite state (named, with its time and model)."""


def pack(model: ValveModel, scenario: Scenario, valve: Valve) -> np.ndarray:
    """Pack everything the kernel needs into one float vector (layout ``kernel.PRM_NAMES``)."""
    if model.formulation != HF and not scenario.jack.symmetric:
        raise ParameterError(
            f"model {model.name} assumes a symmetric jack (jack.a1 = jack.a2); got a1 = "
            f"{scenario.jack.a1:g} m^2, a2 = {scenario.jack.a2:g} m^2 — use model HF"
        )
    num, e, j, fl = scenario.numerics, scenario.ehsv, scenario.jack, valve.fluid
    phi, gam = ehsv_discrete(e, num.dt)
    g = valve.gains
    geo = valve.geometry
    v = {
        "kind": _KIND[model.formulation], "code": model.code,
        "gp": g.gp, "gq": g.gq, "xss": g.xss, "clk": g.clk, "pvap": g.pvap,
        "w": geo.w, "c_r": geo.c_r, "cd": geo.cd, "rho": fl.rho, "mu": fl.mu,
        "re_cr": fl.re_cr, "lap_s1": geo.lap_s1, "lap_1r": geo.lap_1r, "lap_s2": geo.lap_s2,
        "lap_2r": geo.lap_2r, "hclk": geo.clk, "p_cav": fl.p_cav, "beta": fl.beta,
        "pr": valve.supply.pr, "ga": scenario.controller.ga, "imax": e.imax,
        "xs_stop": e.xs_stop, "u_bias": e.xs_bias / e.xs_max, "tm_gain": e.tm_gain,
        "a1": j.a1, "a2": j.a2, "mass": j.mass, "xj_max": j.xj_max, "v0": j.v0, "cj": j.cj,
        "fsj": j.fsj, "fdj": j.fdj, "eta_opp": j.eta_opp, "eta_aid": j.eta_aid,
        "dt": num.dt, "cavitation": float(num.cavitation), "varcap": float(num.variable_capacity),
    }
    for r in range(3):
        for c in range(3):
            v[f"phi{r}{c}"] = phi[r, c]
        v[f"gam{r}"] = gam[r]
    prm = np.empty(K.N_PRM)
    for name, idx in K.P.items():
        prm[idx] = v[name]
    return prm


def profile_arrays(scenario: Scenario) -> tuple[np.ndarray, ...]:
    """(tc, vc, sc, tf, vf, sf, tp, vp, sp) for the kernel."""
    return (*scenario.com.arrays(), *scenario.fr.arrays(), *scenario.psr.arrays())


def initial_state(model: ValveModel, scenario: Scenario, valve: Valve) -> np.ndarray:
    """Equilibrium at rest at t = 0: spool at its static position, jack at XJ = 0, DXJ = 0."""
    e = scenario.ehsv
    st = K.empty_state()
    i0 = min(max(scenario.controller.ga * scenario.com(0.0), -e.imax), e.imax)
    xs0 = e.xs_max * (e.tm_gain * i0 / e.imax + e.xs_bias / e.xs_max)
    xs0 = min(max(xs0, -e.xs_stop), e.xs_stop)
    st[K.S_XS] = xs0
    st[K.S_CUR] = i0
    psr0 = float(scenario.psr(0.0))
    if model.formulation == FLOW:
        st[K.S_P12] = c5q_steady_p12(xs0, 0.0, psr0, *valve.gains.kernel_args())
    elif model.formulation == HF:
        pr = valve.supply.pr
        p1, p2, flag = _hf.static_solve(xs0, 0.0, pr + psr0, pr,
                                        _hf.hf_args(valve.geometry, valve.fluid))
        if flag == 2:
            raise SimulationError(f"HF: no static solution for the initial state (xS = {xs0:g} m)")
        st[K.S_P1], st[K.S_P2], st[K.S_P12] = p1, p2, p1 - p2
    return st


def _first_row(st: np.ndarray, scenario: Scenario) -> np.ndarray:
    row = np.zeros(K.N_SIG)
    vals = {"t": 0.0, "com": scenario.com(0.0), "fr": scenario.fr(0.0),
            "psr": scenario.psr(0.0), "current": st[K.S_CUR], "xs": st[K.S_XS],
            "xj": st[K.S_XJ], "dxj": st[K.S_V], "p12": st[K.S_P12], "p1": st[K.S_P1],
            "p2": st[K.S_P2], "qj": st[K.S_QJ]}
    for i, name in enumerate(K.SIGNALS):
        row[i] = vals[name]
    return row


def signals_from_table(out: np.ndarray, model: ValveModel) -> dict[str, np.ndarray]:
    """Named signals from a recorded table (P1, P2 only where the model has port pressures)."""
    col = {n: i for i, n in enumerate(K.SIGNALS)}
    sig = {}
    for name, (kcol, *_rest) in SIGNAL_INFO.items():
        if name in ("P1", "P2") and model.formulation != HF:
            continue
        sig[name] = out[:, col[kcol]].copy()
    return sig


def simulate(model: str | ValveModel = "C5q", scenario: Scenario | None = None, *,
             dt: float | None = None, record_dt: float | None = None,
             gains: str | None = None, valve: Valve | None = None,
             progress: bool | Sequence = False) -> Result:
    """Run the EHA position-control bench with one valve model.

    Parameters
    ----------
    model : str or ValveModel
        Registry name (case-insensitive): linear, A, C1, C2, C3, C5, C5q, HF.
    scenario : Scenario, optional
        Default: the paper's scenario (:func:`default_scenario`).
    dt : float, optional
        Solver step [s] (overrides ``numerics.dt``).
    record_dt : float, optional
        Recording interval [s] (overrides ``numerics.record_dt``).
    gains : {"analytic", "fit"}, optional
        How the simplified models' gains are derived from the HF valve (default: the scenario's).
    valve : Valve, optional
        Use this valve (gains included) instead of deriving it from the scenario.
    progress : bool
        Show a progress bar (the run is split into chunks).

    Returns
    -------
    Result
        Named signals; ``wall_time`` is the compiled loop's time only.

    Raises
    ------
    SimulationError
        If a state becomes non-finite (names the time, model and state).
    """
    m = get_model(model)
    sc = scenario or default_scenario()
    over = {}
    if dt is not None:
        over["dt"] = dt
    if record_dt is not None:
        over["record_dt"] = record_dt
    if over:
        sc = sc.updated(numerics=over)
    vlv = valve or sc.valve(gains)
    prm = pack(m, sc, vlv)
    st = initial_state(m, sc, vlv)
    profs = profile_arrays(sc)
    n, every = sc.n_steps, sc.rec_every
    out = np.empty((n // every + 1, K.N_SIG))
    out[0] = _first_row(st, sc)
    row, status, n_fail = 1, K.STATUS_OK, -1
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, unit="step", unit_scale=True, desc=m.name, leave=False)
    chunk = _CHUNK if bar is not None else n
    t0 = time.perf_counter()
    for n0 in range(0, n, chunk):
        n1 = min(n, n0 + chunk)
        status, n_fail, row = K.run_chunk(prm, *profs, st, n0, n1, every, out, row)
        if bar is not None:
            bar.update(n1 - n0)
        if status != K.STATUS_OK:
            break
    wall = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    if status != K.STATUS_OK:
        bad = [name for name, x in zip(K.STATE_NAMES, st, strict=True) if not np.isfinite(x)]
        raise SimulationError(
            f"model {m.name}: state became non-finite at t = {(n_fail + 1) * sc.numerics.dt:.6g} s"
            f" (step {n_fail + 1}; non-finite: {', '.join(bad) or 'unknown'}); "
            "try a smaller numerics.dt or check the parameters"
        )
    meta = {"gains": vlv.gains.as_dict(), "xss": vlv.gains.xss,
            "gains_mode": gains or sc.gains_mode, "record_dt": every * sc.numerics.dt}
    return Result(m.name, sc.name, signals_from_table(out[:row], m), sc.numerics.dt, n, wall,
                  meta)
