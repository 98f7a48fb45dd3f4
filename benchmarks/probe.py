"""Random probe of the bench: is every result inside the declared ranges right, or refused?

Draws parameter sets inside the declared ranges of the parameter tables (uniform; log-uniform for
a range spanning two decades or more), random input profiles (command steps, load steps, supply
dips) and a solver step dt in [1e-6, 1e-3] s, runs them with every registered valve model through
:func:`servovalve.batch.simulate_batch`, and classifies each run:

* ``refused``   — construction or preparation raised a ParameterError naming a parameter
  (``refused_unnamed`` if the message names none; ``crashed`` for any other exception);
* ``failed``    — it ran and reported its failure (status != ok, unconverged steps);
* ``warned``    — it ran after a warning that its result is sensitive (a linearly unstable
  position loop, an unresolved hydraulic resonance; ``bench/stability.py``) or with one (the
  step check's estimate of its own XJ error, ``bench/steperror.py``) and a check below flagged
  it: announced, so not silent;
* ``ok``        — it ran and says it is good. Every such run is then checked against physical
  plausibility bounds (below) that a silently wrong result would violate, and a subsample is
  re-run at dt/4: a result that changes grossly with dt is wrong at one of the two steps.

Then deliberately invalid inputs (out of range, NaN, wrong types, bad profiles, bad TOML files)
go through the API and the CLI (``servovalve simulate --scenario FILE``, ``--set``): each must
give a named error, never a traceback.

A third of the parameter sets change every parameter at once ("wide" draws: far from the
defaults, most combinations refused); a third do the same but redraw until the scenario is
accepted ("accepted": the valid part of the wide space, which is what can be silently wrong); a
third change 1-3 parameters of the paper's scenario ("near"), so the ordinary corner is probed
too.

Plausibility bounds (physics, not the code's output; every sample k at t_k = k·dt, a full
resolution record). Notation: PS = largest supply pressure of the profile + |pr| (and Pvap of
the PSR floor of C5/C5q if larger); F = max|FR|/min(eta) + fsj (largest load force, with its
load-dependent friction, plus breakaway friction); A-, A+ = smaller and larger piston area;
a_k = (DXJ_k - DXJ_{k-1})/dt the jack's acceleration over the step.

* finite: every recorded signal is finite;
* stroke: |XJ| <= jack.xj_max;
* pressure: Newton's law on the piston, A·P12 = M·a + cj·v + FR + friction, with a chamber
  that only the supply (and, through the piston, the load and the inertia) can pressurise:
  |P12_k| <= 1.1·(PS + (F + cj·|v_k| + M·|a_k|)/A-) + 0.1 MPa. The inertia term is what lets an
  incompressible pressure model sit at its zero-flow pressure for the step where a stopped jack
  starts (the pressure accelerates the mass; it is not a sustained value). For the two models
  without PSR saturation (linear, A) the zero-flow pressure is PS·|xS|/xSS by their own law
  (their documented defect, the paper's reason for C1-C5), so PS is multiplied by
  max(1, xs_stop/xSS) for them. HF (P1 - P2 is no force when A1 != A2): Newton's law on the
  net force off the end stop, |A1·P1 - A2·P2| <= 1.1·(F + cj·|v_k| + M·|a_k|) + A+·0.1 MPa;
  each port, which a fast piston can compress far above the supply (an exhausting edge nearly
  closed) while the other follows, <= 1.1·(PS·(1 + A+/A-) + (F + cj·|v| + M·|a|)/A- +
  β·A+·2·xj_max/(v0 - A+·xj_max)) + 0.1 MPa (the last term: linear compression of the smallest
  chamber by a whole stroke, no outflow; not at t = 0, before any motion), and >= the
  cavitation floor Pvap - 101325 Pa when
  numerics.cavitation is on. At the end stop the same bound holds: the step that hits the stop
  stops the mass (a_k = |DXJ_{k-1}|/dt, the single sample where an incompressible model shows
  the pressure that stopped it), and resting against the stop a_k = 0 leaves PS + F/A-;
* compressibility (C5q, HF): the pressure swing from the state at rest, |P - P(0)| for P12
  (C5q) or each port (HF), <= fluid.beta. The capacity law V/β·dP/dt is linear in P; a swing
  of β would have taken a chamber's whole volume (β is a tangent modulus: the level at rest is
  its reference, so a supply above β alone is not flagged, only counted in
  ``supply_above_beta``);
* speed (flow): the jack cannot outrun the valve's largest flow, at the largest pressure drop
  dP = PS + P_b (P_b = PS·(1 + A+/A-) + F/A-, load pressures included), plus what the
  compressed oil can give back (its energy V·P_b²/(2β) into kinetic energy: P_b·sqrt(V/(β·M)),
  twice, for C5q, SQ and HF). SQ: two of its orifices GQ·sqrt(2/PSR_nom)·h·sqrt(dP) with
  h = xs_stop + 2·xSS. HF: two edges of opening xs_stop + max(-lap) + c_r at the turbulent
  limit Cd·w·h·sqrt(2 dP/rho) (the laminar regime only lowers it), plus clk·dP. Simplified
  laws: |QJ| <= GQ·xs_stop·max(1, PS/psr_nom)·(P*/PSR for C5) + P_b/GPQ·(max(1, xs_stop/xSS) +
  GPQ·CLk) (the flow the law gives at |P12| <= P_b). C5 at PSR below Pvap has no flow limit
  (P*/PSR is unbounded), nor have C1-C3 at the samples where P12 sits at its saturation
  +-PSR/(1 + GPQ·CLk) (the law then gives the same P12 for any flow: an aiding load beyond the
  supply force, or a lost supply, drives the jack freely); there the energy bound below is the
  only one;
* speed (energy): the jack reaches speed v after accelerating in one direction over at most the
  stroke 2·xj_max, under at most the largest force: v <= sqrt(4·xj_max·Fmax/M), Fmax =
  A+·max|P12| (or A1|P1| + A2|P2|) + max|FR| (a check of Newton's law on the record itself);
* load: the jack cannot accelerate against a load larger than the largest supply force: when
  sign(v)·FR_k > 1.1·A+·PS and sign(v)·a_k > 0 (only from supply-level pressures: C5q and HF
  samples with |P12| or a chamber above PS are excused: oil compressed when the load drove the
  jack back gives its energy back, a hydraulic spring);
* dt/4: |XJ(dt) - XJ(dt/4)| <= 10·max|DXJ|·dt + 1e-4·(2·xj_max). A first-order scheme with a
  one-step controller delay and a zero-order hold shifts the trajectory by a few steps (each
  worth |DXJ|·dt in XJ); ten steps' worth is a gross change. The floor, a ten-thousandth of the
  stroke (10 µm on the paper's jack, the resolution of a good position sensor), keeps a
  slow run from being called wrong for a difference no measurement would see (until this
  version it was 1 µm, and the only runs it flagged converged at first order, e.g. 4.4, 2.0,
  0.49, 0.12 µm for dt, dt/4, ... dt/256). Each gross case is triaged with a dt/16
  run (``convergence``): d(dt/4, dt/16) about d(dt, dt/4)/4 is first-order convergence (an
  accuracy problem at dt), a ratio near 1 is no convergence (a threshold such as breakaway
  friction, or a motion the step cannot resolve).

A failed run's SimulationError is checked to name time, model and state; for the laws without
PSR saturation (linear, A) a failure whose |P12| is within 1.1·PS·xs_stop/xSS (their own
zero-flow pressure) is counted as ``spurious`` (the guard stopped a state the law gives).

Usage::

    python benchmarks/probe.py [--sets N | --valid N] [--seed S] [--json FILE] [--tiny]

``--sets`` parameter sets are drawn, each run with every model (N x 9 runs); ``--valid N``
draws sets until N runs are valid (accepted and run), e.g. ``--valid 10000 --no-invalid``.
``--tiny`` is a < 30 s smoke mode (a handful of runs and invalid inputs).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from servovalve.bench import default_scenario, load_scenario
from servovalve.bench.scenario import SECTIONS
from servovalve.bench.stability import run_advisories
from servovalve.params import Bounds, ParameterError, parameter_rows
from servovalve.valves.registry import model_names

SCHEMA = "servovalve-probe/1"
SIGS = ("XJ", "DXJ", "P12", "P1", "P2", "FR", "PSR", "XS")
DT_RANGE = (1e-6, 1e-3)
T_END_RANGE = (0.05, 0.3)
MAX_STEPS = 60_000          # per run; t_end is shortened for the smallest dt (memory, time)
RECORD_BUDGET = 3e8         # bytes of full-resolution records per simulate_batch call
DT4_FRACTION = 0.3
#: the step check's warnings (servovalve.bench.steperror)
STEP_NOTES = ("step too coarse", "step error not estimated")
CLASSES = ("refused", "refused_unnamed", "crashed", "failed", "ok", "warned", "silently_wrong")
# a refusal names a parameter: a scenario table's section (the scenario's own list) and a key
NAMED = re.compile(r"\b(" + "|".join((*SECTIONS, "profiles", "scenario")) + r")\.[a-z_0-9]+")
NO_PARAM_DRAW = {"numerics.dt", "numerics.t_end", "numerics.record_dt"}


# ------------------------------------------------------------------------------------------
# Drawing
# ------------------------------------------------------------------------------------------

def _rows() -> list[dict[str, Any]]:
    return [r for r in parameter_rows() if r["name"] not in NO_PARAM_DRAW]


#: Parameters whose declared range holds only these values (drawn uniformly among them).
DISCRETE = {"ehsv.order": (2.0, 3.0), "oil.fluid": (0.0, 1.0, 2.0, 3.0)}


def draw_value(rng: np.random.Generator, bounds: str) -> Any:
    """One value inside ``bounds``: uniform, log-uniform over >= 2 decades, booleans 50/50.

    [0, hi] ranges over decades (clk, cj, fsj, re_cr) are 0 one time in ten, else log-uniform
    over the ten decades below hi; signed ranges (laps, xs_bias) are 0 one time in ten, else a
    random sign times a log-uniform magnitude over six decades; supply.pr [-1e5, 1e8] is
    negative (uniform) one time in five, else log-uniform in [1, 1e8] Pa.
    """
    if bounds == "true/false":
        return bool(rng.random() < 0.5)
    b = Bounds.parse(bounds)
    lo, hi = b.lo, b.hi
    for _ in range(100):
        if lo > 0 and hi / lo >= 100:
            x = math.exp(rng.uniform(math.log(lo), math.log(hi)))
        elif lo == 0 and hi > 0 and not 0.1 <= hi <= 10:
            x = 0.0 if rng.random() < 0.1 else math.exp(rng.uniform(math.log(hi * 1e-10),
                                                                     math.log(hi)))
        elif lo < 0 < hi and 1e-3 <= hi / -lo <= 1e3:
            mag = max(-lo, hi)
            x = 0.0 if rng.random() < 0.1 else (
                math.exp(rng.uniform(math.log(mag * 1e-6), math.log(mag)))
                * (1.0 if rng.random() < 0.5 else -1.0))
        elif lo < 0 < hi:
            x = (rng.uniform(lo, 0.0) if rng.random() < 0.2
                 else math.exp(rng.uniform(0.0, math.log(hi))))
        else:
            x = rng.uniform(lo, hi)
        if b.contains(x):
            return float(x)
    return float(hi if not b.hi_open else lo)


#: Optional components a wide draw leaves at their defaults (off): every parameter of theirs
#: drawn at once is nearly always refused as a combination (a named fluid beside explicit fluid.*
#: values, a line on one port only, a temperature outside the named fluid's data), so the
#: accepted draws would never find a set; the near draws vary them one to three at a time.
WIDE_SKIP = ("oil.", "coil.", "line.")


def draw_overrides(rng: np.random.Generator, wide: bool) -> dict[str, dict[str, Any]]:
    rows = _rows()
    if wide:
        pick = [r for r in rows if not r["name"].startswith(WIDE_SKIP)]
    else:
        k = int(rng.integers(1, 4))
        pick = [rows[i] for i in rng.choice(len(rows), size=k, replace=False)]
    over: dict[str, dict[str, Any]] = {}
    for r in pick:
        sec, name = r["name"].split(".", 1)
        choices = DISCRETE.get(r["name"])
        over.setdefault(sec, {})[name] = (float(choices[int(rng.integers(len(choices)))])
                                          if choices else draw_value(rng, r["bounds"]))
    return over


def draw_numerics(rng: np.random.Generator) -> dict[str, float]:
    dt = math.exp(rng.uniform(*np.log(DT_RANGE)))
    t_end = min(rng.uniform(*T_END_RANGE), max(T_END_RANGE[0], MAX_STEPS * dt))
    return {"dt": dt, "t_end": t_end, "record_dt": dt}


def draw_profiles(rng: np.random.Generator, t_end: float, xj_max: float, area: float,
                  psr0: float) -> dict[str, Any]:
    def times(k: int) -> list[float]:
        return sorted(float(x) for x in rng.uniform(0.02, 0.9, size=k) * t_end)

    com0 = 0.0 if rng.random() < 0.5 else float(rng.uniform(-0.5, 0.5) * xj_max)
    com = {"initial": com0, "steps": [[t, float(rng.uniform(-1.2, 1.2) * xj_max)]
                                      for t in times(int(rng.integers(1, 4)))]}

    def load() -> float:
        top = min(1e8, 3.0 * area * psr0) if rng.random() < 0.9 else 1e8
        top = max(top, 20.0)
        return float(math.exp(rng.uniform(math.log(10.0), math.log(top)))
                     * (1.0 if rng.random() < 0.5 else -1.0))

    fr = {"initial": 0.0 if rng.random() < 0.6 else load(),
          "steps": [[t, load()] for t in times(int(rng.integers(0, 3)))]}
    if rng.random() < 0.7:
        t1 = float(rng.uniform(0.1, 0.7) * t_end)
        t2 = t1 + float(rng.uniform(0.05, 0.3) * t_end)
        low = 0.0 if rng.random() < 0.1 else float(rng.uniform(0.0, 1.0) * psr0)
        psr = {"initial": psr0, "steps": [[t1, low], [t2, psr0]]}
    else:
        psr = {"initial": psr0, "steps": []}
    return {"com": com, "fr": fr, "psr": psr}


# ------------------------------------------------------------------------------------------
# Bounds
# ------------------------------------------------------------------------------------------

@dataclasses.dataclass
class Case:
    """One parameter set (shared by the models) and its scenario."""

    index: int
    mode: str
    overrides: dict[str, Any]
    scenario: Any = None
    error: str | None = None
    redraws: int = 0


def _ps(sc, model: str, gains) -> float:
    ps = max(abs(sc.psr.max()), abs(sc.psr.min())) + abs(sc.supply.pr)
    if model in ("C5", "C5q") and gains is not None:
        ps = max(ps, gains.pvap + abs(sc.supply.pr))
    return ps


def _ports(model: str) -> bool:
    """The model has port pressures P1, P2 and the HF geometry's edges (HF, SQ): port bounds."""
    from servovalve import get_model

    return get_model(model).strategy.has_ports


def _compressible(model: str) -> bool:
    """The model carries hydraulic capacity (C5q, SQ, HF): compressed-oil bounds."""
    from servovalve import get_model

    return get_model(model).strategy.compressible


def check_run(model: str, sc, gains, rec: dict[str, np.ndarray]) -> list[str]:
    """Plausibility violations of one "ok" run (empty list: plausible). See the module doc."""
    j, dt = sc.jack, sc.numerics.dt
    out: list[str] = []
    for k in SIGS:
        if not np.all(np.isfinite(rec[k])):
            out.append(f"non-finite {k} in a run reported ok")
    if out:
        return out
    xj, v, p12 = rec["XJ"], rec["DXJ"], rec["P12"]
    fr = rec["FR"]
    amin, amax = min(j.a1, j.a2), max(j.a1, j.a2)
    eta = min(j.eta_opp, j.eta_aid)
    f_st = max(abs(sc.fr.min()), abs(sc.fr.max())) / eta + j.fsj
    ps = _ps(sc, model, gains)
    ps_eff = ps
    if model in ("linear", "A") and gains is not None:
        ps_eff = ps * max(1.0, sc.ehsv.xs_stop / gains.xss) * max(
            1.0, gains.psr_nom / max(ps, 1e-300) if model == "linear" else 1.0)
    # stroke
    if np.max(np.abs(xj)) > j.xj_max * (1 + 1e-9):
        out.append(f"|XJ| = {np.max(np.abs(xj)):.6g} m beyond the stroke {j.xj_max:g} m")
    # pressure (Newton's law on the piston)
    acc = np.zeros_like(v)
    acc[1:] = np.abs(np.diff(v)) / dt
    dyn = (f_st + j.cj * np.abs(v) + j.mass * acc) / amin
    bound = 1.1 * (ps_eff + dyn) + 1e5
    bad = np.abs(p12) > bound
    if not _ports(model) and bad.any():  # HF: P1 - P2 is no force when A1 != A2; ports below
        k = int(np.argmax(np.abs(p12) / bound))
        out.append(f"|P12| = {abs(p12[k]):.4g} Pa at t = {k * dt:.6g} s above the bound "
                   f"{bound[k]:.4g} Pa ({int(bad.sum())} samples)")
    p_b = ps * (1 + amax / amin) + f_st / amin
    if _compressible(model):
        # linear compressibility dV/V = dP/beta: beyond |P| = beta a chamber's volume would
        # have changed by more than itself (negative volume); no such state is physical
        # (the swing from the initial state: beta is a tangent modulus, its reference level
        # is the state at rest)
        if model == "C5q":
            pk = np.abs(p12 - p12[0])
        else:
            pk = np.maximum(np.abs(rec["P1"] - rec["P1"][0]), np.abs(rec["P2"] - rec["P2"][0]))
        if np.max(pk) > sc.fluid.beta:
            k = int(np.argmax(pk))
            out.append(f"pressure swing {pk[k]:.4g} Pa at t = {k * dt:.6g} s beyond the bulk "
                       f"modulus fluid.beta = {sc.fluid.beta:.4g} Pa (a linearly compressible "
                       f"chamber would have a negative volume; "
                       f"{int((pk > sc.fluid.beta).sum())} samples)")
    if _ports(model):
        # Newton's law on the piston, port by port: the net hydraulic force (off the stop)
        fh = j.a1 * rec["P1"] - j.a2 * rec["P2"]
        free = np.abs(xj) < j.xj_max * (1 - 1e-12)
        free[0] = False  # t = 0 is the initial condition (spool at rest), not a step
        fb = 1.1 * (f_st + j.cj * np.abs(v) + j.mass * acc) + 1e5 * amax
        badf = free & (np.abs(fh) > fb)
        if badf.any():
            k = int(np.argmax(np.where(free, np.abs(fh) / fb, 0.0)))
            out.append(f"|A1 P1 - A2 P2| = {abs(fh[k]):.4g} N at t = {k * dt:.6g} s above "
                       f"Newton's bound {fb[k]:.4g} N ({int(badf.sum())} samples)")
        # a chamber above the supply only by compression: at most beta x (its volume swept
        # over the whole stroke) / (its smallest volume), on top of the force bound
        comp = sc.fluid.beta * amax * 2.0 * j.xj_max / (j.v0 - amax * j.xj_max)
        swept = np.full(v.size, comp)
        swept[0] = 0.0  # nothing compressed a chamber before the run started
        bport = 1.1 * (ps * (1 + amax / amin) + dyn + swept) + 1e5
        for name in ("P1", "P2"):
            p = rec[name]
            bad = np.abs(p) > bport
            if bad.any():
                k = int(np.argmax(np.abs(p) / bport))
                out.append(f"|{name}| = {abs(p[k]):.4g} Pa at t = {k * dt:.6g} s above the bound "
                           f"{bport[k]:.4g} Pa ({int(bad.sum())} samples)")
            if sc.numerics.cavitation:
                floor = sc.fluid.p_cav
                if np.min(p) < floor - 1.0 - 1e-6 * abs(floor):
                    out.append(f"{name} = {np.min(p):.6g} Pa below the cavitation floor "
                               f"{floor:.6g} Pa")
    # speed: flow bound
    dp = ps + p_b
    vmax = float(np.max(np.abs(v)))
    if _ports(model) and gains is not None:
        # SQ: two orifices K·h·sqrt(dP), K = GQ·sqrt(2/PSR_nom) (supply.psr_nom, as the bench
        # packs it), opening h+ <= xs_stop + 2·xSS
        k = gains.gq * math.sqrt(2.0 / sc.supply.psr_nom)
        q = 2.0 * k * (sc.ehsv.xs_stop + 2.0 * gains.xss) * math.sqrt(dp) + gains.clk * dp
    elif _ports(model):
        g = sc.hf
        h = sc.ehsv.xs_stop + max(0.0, -min(g.laps)) + g.c_r
        q = 2.0 * g.cd * g.w * h * math.sqrt(2.0 * dp / sc.fluid.rho) + g.clk * dp
    else:
        gpq = gains.gp / gains.gq
        kq = max(1.0, ps / gains.psr_nom)
        if model in ("C5",):
            pmin = max(sc.psr.min(), 0.0)
            kq *= (max(pmin, gains.pvap) / pmin) if pmin > 0 else math.inf
        q = gains.gq * sc.ehsv.xs_stop * kq + p_b / gpq * (
            max(1.0, sc.ehsv.xs_stop / gains.xss) + gpq * gains.clk)
        if model == "C5":
            q = q if math.isfinite(q) else math.inf
            # the counter-reaction vanishes with PSR too: P12/beta, beta ∝ PSR/P*
            pmin = max(sc.psr.min(), 0.0)
            if pmin < gains.pvap:
                q = math.inf
    v_flow = q / amin
    if _compressible(model):
        vol = j.v0 + amax * j.xj_max
        v_flow += 2.0 * p_b * math.sqrt(vol / (sc.fluid.beta * j.mass))
    vchk = np.abs(v)
    if model in ("C1", "C2", "C3"):
        # saturated at +-PSR the law gives the same P12 for any flow: no flow limit there
        lk = 1.0 + gains.gp / gains.gq * gains.clk
        vchk = np.where(np.abs(p12) < 0.99 * rec["PSR"] / lk, vchk, 0.0)
    if np.max(vchk) > 1.1 * v_flow:
        k = int(np.argmax(vchk))
        out.append(f"|DXJ| = {vchk[k]:.4g} m/s at t = {k * dt:.6g} s above the valve-flow "
                   f"bound {v_flow:.4g} m/s")
    # speed: energy bound (Newton's law on the record)
    if _ports(model):
        fh = float(np.max(j.a1 * np.abs(rec["P1"]) + j.a2 * np.abs(rec["P2"])))
    else:
        fh = amax * float(np.max(np.abs(p12)))
    fmax = fh + float(np.max(np.abs(fr))) + j.fsj
    v_en = math.sqrt(4.0 * j.xj_max * fmax / j.mass)
    if vmax > 1.1 * v_en + 1e-9:
        out.append(f"|DXJ| = {vmax:.4g} m/s above the energy bound {v_en:.4g} m/s")
    # load larger than the supply force: no acceleration against it
    s = np.sign(v)
    big = (s * fr > 1.1 * amax * ps_eff) & (s != 0)
    sacc = np.zeros_like(v)
    sacc[1:] = np.diff(v) / dt
    against = big & (s * sacc > 1e-9 + 1e-6 * np.abs(sacc).max())
    # compressed oil above the supply level gives its energy back (C5q, HF)
    if _ports(model):
        against &= np.maximum(np.abs(rec["P1"]), np.abs(rec["P2"])) <= ps
    elif model == "C5q":
        against &= np.abs(p12) <= ps
    if against.sum() > 0:
        k = int(np.argmax(against))
        out.append(f"the jack accelerates against a load FR = {fr[k]:.4g} N larger than the "
                   f"supply force {amax * ps_eff:.4g} N ({int(against.sum())} samples, first "
                   f"t = {k * dt:.6g} s)")
    return out


# ------------------------------------------------------------------------------------------
# TOML reproducers
# ------------------------------------------------------------------------------------------

def _toml_value(x: Any) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int | float):
        return repr(float(x))
    if isinstance(x, str):
        return json.dumps(x)
    if isinstance(x, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in x) + "]"
    raise TypeError(type(x))


def to_toml(over: dict[str, Any], comment: str = "") -> str:
    """A scenario file (base = the paper's) holding exactly these overrides."""
    lines = [f"# {c}" for c in comment.splitlines()] if comment else []
    lines += ["[scenario]", 'name = "probe"', 'base = "paper"', ""]
    for sec, vals in over.items():
        if sec == "profiles":
            continue
        lines.append(f"[{sec}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in vals.items()]
        lines.append("")
    for sig, tab in over.get("profiles", {}).items():
        lines.append(f"[profiles.{sig}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in tab.items()]
        lines.append("")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------
# The random probe
# ------------------------------------------------------------------------------------------

def build_cases(rng: np.random.Generator, n: int) -> list[Case]:
    """``n`` parameter sets, by thirds: "wide" (every parameter drawn, counted as drawn),
    "accepted" (every parameter drawn, symmetric jack, redrawn until the scenario is accepted
    and its simplified gains derivable: the valid part of the wide space; its redraws are
    counted in ``redraws``) and "near" (1-3 parameters of the paper's scenario drawn)."""
    base = default_scenario()
    return [case_at(rng, base, i) for i in range(n)]


def case_at(rng: np.random.Generator, base, i: int) -> Case:
    """Parameter set ``i`` (its mode by ``i`` mod 3, see :func:`build_cases`)."""
    mode = ("wide", "accepted", "near")[i % 3]
    redraws = 0
    c = _draw_case(rng, base, i, mode)
    while mode == "accepted" and not _usable(c) and redraws < 2000:
        redraws += 1
        c = _draw_case(rng, base, i, mode)
    c.redraws = redraws
    return c


def _usable(c: Case) -> bool:
    """Accepted, and its simplified-model gains derivable (so every model can run it)."""
    if c.error is not None:
        return False
    from servovalve.batch import scenario_valve

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            scenario_valve(c.scenario)
    except ParameterError:
        return False
    return True


def _draw_case(rng, base, i: int, mode: str) -> Case:
    over = draw_overrides(rng, mode != "near")
    if mode != "near" and (mode == "accepted" or rng.random() < 0.5):
        # the simplified models need a symmetric jack: a2 = a1 (half the wide draws, every
        # accepted draw), else they would never run a wide draw
        over["jack"]["a2"] = over["jack"]["a1"]
    num = draw_numerics(rng)
    over.setdefault("numerics", {}).update(num)
    jk = {**base.jack.as_dict(), **over.get("jack", {})}
    psr0 = over.get("supply", {}).get("psr_nom", base.supply.psr_nom)
    over["profiles"] = draw_profiles(rng, num["t_end"], jk["xj_max"],
                                     max(jk["a1"], jk["a2"]), psr0)
    c = Case(i, mode, over)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            c.scenario = base.updated(over)
    except ParameterError as exc:
        c.error = str(exc)
    except Exception as exc:  # noqa: BLE001 - a crash is a finding, recorded
        c.error = f"CRASH {type(exc).__name__}: {exc}"
    return c


def _gains_of(model: str, sc):
    from servovalve import get_model
    from servovalve.batch import scenario_valve

    if not get_model(model).strategy.needs_gains:  # HF: its geometry, no gains
        return None
    return scenario_valve(sc).gains


def probe(n_sets: int, seed: int, models: list[str], dt4_fraction: float,
          log=print, valid: int | None = None) -> dict[str, Any]:
    """The random probe over ``n_sets`` parameter sets, or, with ``valid``, over as many sets
    as it takes to reach ``valid`` runs that are accepted and run (every model of a set counts
    once; the sets are drawn in the same sequence either way)."""
    from servovalve.batch import prepare_run, simulate_batch

    rng = np.random.default_rng(seed)
    t0 = time.process_time()
    base = default_scenario()
    cases: list[Case] = []
    counts = {m: dict.fromkeys(CLASSES, 0) for m in models}
    counts_mode = {w: dict.fromkeys(CLASSES, 0) for w in ("wide", "accepted", "near")}
    findings: list[dict[str, Any]] = []
    refusal_kinds: dict[str, int] = {}
    refusal_examples: dict[str, str] = {}
    unconverged = {m: 0 for m in models}
    runnable: list[tuple[Case, str]] = []

    def tally(c: Case, m: str, cls: str) -> None:
        counts[m][cls] += 1
        counts_mode[c.mode][cls] += 1

    def refusal(c: Case, m: str, msg: str) -> None:
        if msg.startswith("CRASH"):
            tally(c, m, "crashed")
            findings.append({"kind": "crash", "model": m, "case": c.index, "message": msg,
                             "toml": to_toml(c.overrides)})
        elif NAMED.search(msg):
            tally(c, m, "refused")
            key = NAMED.search(msg).group(0)
            refusal_kinds[key] = refusal_kinds.get(key, 0) + 1
            refusal_examples.setdefault(key, f"{m}: {msg}"[:600])
        else:
            tally(c, m, "refused_unnamed")
            findings.append({"kind": "refused_unnamed", "model": m, "case": c.index,
                             "message": msg, "toml": to_toml(c.overrides)})

    while (len(runnable) < valid) if valid is not None else (len(cases) < n_sets):
        c = case_at(rng, base, len(cases))
        cases.append(c)
        for m in models:
            if c.error is not None:
                refusal(c, m, c.error)
                continue
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    prepare_run(m, c.scenario)
            except ParameterError as exc:
                refusal(c, m, str(exc))
                continue
            except Exception as exc:  # noqa: BLE001
                refusal(c, m, f"CRASH {type(exc).__name__}: {exc}")
                continue
            runnable.append((c, m))
    log(f"{len(cases)} parameter sets x {len(models)} models: {len(runnable)} runs to run")

    failed_examples: list[tuple[Case, str]] = []
    notes = {"supply_above_beta": 0, "step_warned": 0}
    ok_runs: list[tuple[Case, str, float]] = []   # (case, model, vmax) for the dt/4 check
    wall = 0.0
    steps = 0
    chunk: list[tuple[Case, str]] = []
    chunk_bytes = 0.0

    def flush() -> None:
        nonlocal wall, steps, chunk, chunk_bytes
        if not chunk:
            return
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            b = simulate_batch([(m, c.scenario) for c, m in chunk], features=(), record=SIGS,
                               threads=1)
        wall += b.wall_time
        steps += b.sample_steps
        for r, (c, m) in enumerate(chunk):
            nun = int(b.n_unconverged[r]) if b.n_unconverged is not None else 0
            if b.status[r] != 0 or nun > 0:
                tally(c, m, "failed")
                if nun > 0 and b.status[r] == 0:
                    unconverged[m] += 1
                if b.status[r] != 0:
                    failed_examples.append((c, m))
                continue
            rec = b.records[r]
            if _compressible(m) and c.scenario.psr.max() > c.scenario.fluid.beta:
                notes["supply_above_beta"] += 1
            why = check_run(m, c.scenario, _gains_of(m, c.scenario), rec)
            told = run_advisories(m, c.scenario) + ([b.warnings[r]] if b.warnings[r] else [])
            if b.warnings[r] and any(k in b.warnings[r] for k in STEP_NOTES):
                notes["step_warned"] += 1
            if why and told:
                # announced before the run (unstable loop, unresolved resonance) or flagged
                # with it (an unbounded law beyond the supply): not silent
                tally(c, m, "warned")
                findings.append({"kind": "implausible_warned", "model": m, "case": c.index,
                                 "dt": c.scenario.numerics.dt, "violations": why,
                                 "advisories": told, "toml": to_toml(c.overrides)})
            elif why:
                tally(c, m, "silently_wrong")
                findings.append({"kind": "implausible", "model": m, "case": c.index,
                                 "dt": c.scenario.numerics.dt, "violations": why,
                                 "toml": to_toml(c.overrides)})
            else:
                tally(c, m, "ok")
                ok_runs.append((c, m, float(np.max(np.abs(rec["DXJ"])))))
        chunk, chunk_bytes = [], 0.0

    for c, m in runnable:
        size = (c.scenario.n_steps + 1) * len(SIGS) * 8.0
        if chunk and chunk_bytes + size > RECORD_BUDGET:
            flush()
        chunk.append((c, m))
        chunk_bytes += size
    flush()
    log(f"ran {len(runnable)} runs, {steps:.3g} steps in {wall:.1f} s of compiled time")

    # single runs that failed must raise SimulationError naming time, model and state
    # (and a failure is spurious when the state it stops at is one the model's own law gives)
    sim_err: dict[str, Any] = {"checked": 0, "named": 0, "bad": [], "spurious": 0,
                               "spurious_examples": []}
    from servovalve.bench import SimulationError, simulate

    for c, m in failed_examples[:400]:
        sim_err["checked"] += 1
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                simulate(m, c.scenario)
            sim_err["bad"].append({"model": m, "case": c.index,
                                   "message": "single run did not raise"})
        except SimulationError as exc:
            msg = str(exc)
            if re.search(r"model \S+: .* at t = \S+ s .*state .*xj = ", msg):
                sim_err["named"] += 1
            else:
                sim_err["bad"].append({"model": m, "case": c.index, "message": msg})
            legit = _law_pressure(m, c.scenario)
            got = re.search(r"p12 = (\S+?),", msg)
            if got and legit is not None and abs(float(got.group(1))) <= legit:
                sim_err["spurious"] += 1
                if len(sim_err["spurious_examples"]) < 5:
                    sim_err["spurious_examples"].append(
                        {"model": m, "case": c.index, "message": msg,
                         "law_bound_pa": legit, "toml": to_toml(c.overrides)})
        except Exception as exc:  # noqa: BLE001
            sim_err["bad"].append({"model": m, "case": c.index,
                                   "message": f"{type(exc).__name__}: {exc}"})

    # a failing run through the CLI: non-zero exit, a message, no traceback
    if failed_examples:
        from click.testing import CliRunner

        from servovalve.cli import main as cli_main

        c, m = failed_examples[0]
        with tempfile.TemporaryDirectory() as tmp:
            f = Path(tmp) / "failing.toml"
            f.write_text(to_toml(c.overrides))
            bad: list[dict[str, Any]] = []
            outcome = _cli(CliRunner(), cli_main, ["simulate", "--model", m, "--scenario", str(f),
                                                   "--no-plot", "--out", str(Path(tmp) / "o")],
                           f"failing run {m} case {c.index}", bad)
        sim_err["cli_failing_run"] = {"model": m, "case": c.index, "outcome": outcome,
                                      "bad": bad}

    # dt/4 comparison on a subsample of the ok runs
    dt4 = dt4_check(rng, ok_runs, dt4_fraction, findings, counts, counts_mode)
    cpu = time.process_time() - t0
    return {"sets": len(cases), "drawn": len(cases) * len(models), "valid": len(runnable),
            "counts": counts, "counts_by_draw": counts_mode,
            "redraws": sum(c.redraws for c in cases), "unconverged_runs": unconverged,
            "refusals_by_parameter": dict(sorted(refusal_kinds.items(), key=lambda kv: -kv[1])),
            "refusal_examples": refusal_examples, "simulation_error": sim_err, "dt4": dt4,
            "findings": findings, "notes": notes,
            "compiled_seconds": wall, "sample_steps": steps, "cpu_seconds": cpu}


def _law_pressure(model: str, sc) -> float | None:
    """Largest |P12| the unsaturated laws (linear, A) give at zero flow: PS·xs_stop/xSS (linear:
    psr_nom·xs_stop/xSS, whatever the supply), x 1.1 [Pa]; None for the other models."""
    if model not in ("linear", "A"):
        return None
    g = _gains_of(model, sc)
    ps = g.psr_nom if model == "linear" else max(sc.psr.max(), 0.0)
    return 1.1 * ps * sc.ehsv.xs_stop / g.xss


def dt4_check(rng, ok_runs, fraction, findings, counts, counts_mode) -> dict[str, Any]:
    from servovalve.batch import simulate_batch

    pick = [r for r in ok_runs if rng.random() < fraction and r[0].scenario.n_steps * 4 <= 4e5]
    out = {"compared": 0, "gross": 0, "worst_ratio": 0.0, "ratio_p99": 0.0, "by_model": {},
           "step_check": {}}
    if not pick:
        return out
    ratios = []
    est_ratios = []  # step check's estimate / |XJ(dt) - XJ(dt/4)|
    for s0 in range(0, len(pick), 64):
        part = pick[s0:s0 + 64]
        scs = [c.scenario.updated(numerics={"dt": c.scenario.numerics.dt / 4,
                                            "record_dt": c.scenario.numerics.dt})
               for c, _, _ in part]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fine = simulate_batch([(m, s) for (_, m, _), s in zip(part, scs, strict=True)],
                                  features=(), record=("XJ",), threads=1, step_check=False)
            # with its step check (the default), as the run was made
            coarse = simulate_batch([(m, c.scenario) for c, m, _ in part], features=(),
                                    record=("XJ",), threads=1)
        for r, (c, m, vmax) in enumerate(part):
            bm = out["by_model"].setdefault(m, {"compared": 0, "gross": 0, "worst_ratio": 0.0})
            if fine.status[r] != 0:
                findings.append({"kind": "dt4_failed", "model": m, "case": c.index,
                                 "message": "ok at dt but failed at dt/4",
                                 "toml": to_toml(c.overrides)})
                continue
            a, b = coarse.records[r]["XJ"], fine.records[r]["XJ"]
            n = min(a.size, b.size)
            dt = c.scenario.numerics.dt
            diff = float(np.max(np.abs(a[:n] - b[:n])))
            out["max_diff_m"] = max(out.get("max_diff_m", 0.0), diff)
            lim = 10.0 * vmax * dt + 2e-4 * c.scenario.jack.xj_max
            ratio = diff / (vmax * dt) if vmax > 0 else 0.0
            ratios.append(ratio)
            out["compared"] += 1
            bm["compared"] += 1
            bm["worst_ratio"] = max(bm["worst_ratio"], ratio)
            stepped = bool(coarse.warnings[r]) and any(
                k in coarse.warnings[r] for k in STEP_NOTES)
            key = ("gross" if diff > lim else "accurate") + ("_step_warned" if stepped else "")
            out["step_check"][key] = out["step_check"].get(key, 0) + 1
            est = float(coarse.step_errors[r])
            if np.isfinite(est) and diff > 0:
                est_ratios.append(est / diff)
            if diff > lim and (run_advisories(m, c.scenario) or coarse.warnings[r]):
                # announced before the run (a linearly unstable loop: a limit cycle, sensitive
                # to dt by nature; or an unresolved resonance) or after it (the step check's
                # estimate of its own error): warned, not silent
                out["gross_warned"] = out.get("gross_warned", 0) + 1
                bm["gross_warned"] = bm.get("gross_warned", 0) + 1
                counts[m]["ok"] -= 1
                counts[m]["warned"] += 1
                counts_mode[c.mode]["ok"] -= 1
                counts_mode[c.mode]["warned"] += 1
            elif diff > lim:
                out["gross"] += 1
                bm["gross"] += 1
                counts[m]["ok"] -= 1
                counts[m]["silently_wrong"] += 1
                counts_mode[c.mode]["ok"] -= 1
                counts_mode[c.mode]["silently_wrong"] += 1
                k = int(np.argmax(np.abs(a[:n] - b[:n])))
                conv = _convergence(m, c.scenario, b)
                findings.append({"kind": "dt4", "model": m, "case": c.index, "dt": dt,
                                 "convergence": conv,
                                 "violations": [f"|XJ(dt) - XJ(dt/4)| = {diff:.4g} m at t = "
                                                f"{k * dt:.6g} s > {lim:.4g} m "
                                                f"(10 x max|DXJ| x dt + 1e-4 x stroke; max|DXJ| = "
                                                f"{vmax:.4g} m/s)"],
                                 "toml": to_toml(c.overrides)})
    if est_ratios:
        out["step_check"]["estimate_over_dt4_percentiles_0_1_5_50_95_99_100"] = [
            float(x) for x in np.percentile(est_ratios, [0, 1, 5, 50, 95, 99, 100])]
    if ratios:
        out["worst_ratio"] = float(np.max(ratios))
        out["ratio_p99"] = float(np.percentile(ratios, 99))
    return out


def _convergence(model: str, sc, fine) -> dict[str, Any]:
    """Triage of a gross dt/4 difference: a dt/16 run. A first-order scheme that converges gives
    d(dt, dt/4) / d(dt/4, dt/16) close to 4; a ratio near 1 or below is no convergence."""
    from servovalve.batch import simulate_batch

    dt = sc.numerics.dt
    s16 = sc.updated(numerics={"dt": dt / 16, "record_dt": dt})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        b16 = simulate_batch([(model, s16)], features=(), record=("XJ", "DXJ"), threads=1,
                             step_check=False)
    if b16.status[0] != 0:
        return {"dt16": "failed"}
    x16 = b16.records[0]["XJ"]
    n = min(x16.size, fine.size)
    d416 = float(np.max(np.abs(fine[:n] - x16[:n])))
    return {"d_dt4_dt16": d416, "vmax_dt16": float(np.max(np.abs(b16.records[0]["DXJ"])))}


# ------------------------------------------------------------------------------------------
# Deliberately invalid inputs
# ------------------------------------------------------------------------------------------

def bad_values(bounds: str) -> list[Any]:
    if bounds == "true/false":
        return [2, "yes", None, 1.5]
    b = Bounds.parse(bounds)
    vals: list[Any] = [math.nan, math.inf, -math.inf, "abc", None, [1.0], True, {"x": 1}]
    span = max(abs(b.lo), abs(b.hi), 1e-300)
    vals.append(b.lo if b.lo_open else b.lo - 1e-3 * span - abs(b.lo) * 1e-6)
    vals.append(b.hi if b.hi_open else b.hi + 1e-3 * span + abs(b.hi) * 1e-6)
    vals.append(-1e300 if b.lo > -1e300 else 1e300)
    return vals


BAD_PROFILES: list[tuple[str, Any]] = [
    ("com", {"initial": "x"}),
    ("com", {"initial": 0.0, "steps": [0.5, 0.01]}),
    ("com", {"initial": 0.0, "steps": [[0.5]]}),
    ("com", {"initial": 0.0, "steps": [[0.5, "abc"]]}),
    ("com", {"initial": 0.0, "steps": [[-0.1, 0.01]]}),
    ("com", {"initial": 0.0, "steps": [[0.3, 0.01], [0.2, 0.0]]}),
    ("com", {"initial": 0.0, "steps": [[0.0, 0.01]]}),
    ("com", {"initial": 1e6}),
    ("com", {"t": [0.0, -1.0], "v": [0.0, 0.0]}),
    ("com", {"t": [0.2, 0.1], "v": [0.0, 0.01]}),
    ("com", {"t": [0.0, 0.1], "v": [0.0]}),
    ("com", {"t": [], "v": []}),
    ("com", {"t": [0.0, 0.1]}),
    ("com", {"t": [0.0], "v": [0.0], "initial": 0.0}),
    ("com", {"steps": [[0.1, 0.01]]}),
    ("com", {"foo": 1}),
    ("com", "nan"),
    ("com", math.nan),
    ("com", [1, 2]),
    ("com", {"t": [0.0, 0.1, 0.1, 0.1], "v": [0.0, 0.0, 0.01, 0.02]}),
    ("fr", 1e300),
    ("fr", {"initial": 0.0, "steps": [[0.1, math.inf]]}),
    ("fr", "4000 bar"),
    ("fr", True),
    ("psr", -1.0),
    ("psr", 2e9),
    ("psr", {"initial": 20e6, "steps": [[0.1, -5.0]]}),
    ("psr", "20 m"),
    ("xyz", 0.0),
]

BAD_TOML: list[tuple[str, str]] = [
    ("syntax", "[jack\nmass = 20\n"),
    ("syntax2", "[jack]\nmass = = 20\n"),
    ("wrong type", "[jack]\nmass = \"abc\"\n"),
    ("wrong unit", "[jack]\nmass = \"20 bar\"\n"),
    ("out of range", "[jack]\nmass = -1.0\n"),
    ("nan", "[jack]\nmass = nan\n"),
    ("inf", "[numerics]\ndt = inf\n"),
    ("unknown section", "[jak]\nmass = 20.0\n"),
    ("unknown key", "[jack]\nmas = 20.0\n"),
    ("not a table", "jack = 3\n"),
    ("misplaced key", "mass = 20.0\n"),
    ("base", "[scenario]\nbase = \"foo\"\n"),
    ("gains mode", "[scenario]\ngains = \"magic\"\n"),
    ("unstable ehsv", "[ehsv]\nw_sp = 1e5\n"),
    ("t_end < dt", "[numerics]\ndt = 1e-3\nt_end = 1e-4\nrecord_dt = 1e-4\n"),
    ("record_dt > t_end", "[numerics]\nt_end = 0.01\nrecord_dt = 0.5\n"),
    ("absurd size", "[numerics]\ndt = 1e-9\nt_end = 1e4\n"),
    ("xs_stop < xs_max", "[ehsv]\nxs_max = 1e-3\nxs_stop = 5e-4\n"),
    ("fdj > fsj", "[jack]\nfdj = 500.0\nfsj = 100.0\n"),
    ("v0 too small", "[jack]\nv0 = 1e-6\n"),
    ("profile typo", "[profiles.com]\ninitial = \"x\"\n"),
    ("profile flat steps", "[profiles.com]\ninitial = 0.0\nsteps = [0.5, 0.01]\n"),
    ("profile negative t", "[profiles.fr]\nt = [-1.0, 0.5]\nv = [0.0, 1.0]\n"),
    ("profile unknown", "[profiles.xx]\ninitial = 0.0\n"),
    ("profile bound", "[profiles.psr]\ninitial = 1e12\n"),
    ("bool wrong", "[numerics]\ncavitation = 3\n"),
    ("gains bad", "[gains]\ngp = -5.0\n"),
    ("gains unknown", "[gains]\nxss = 1e-5\n"),
    ("tiny dt", "[numerics]\ndt = 5e-324\n"),
    ("tiny c_r", "[hf]\nc_r = 1e-170\n"),
]

API_CALLS: list[tuple[str, str]] = [
    ("unknown model", "simulate('nomodel', default_scenario())"),
    # a shipped name ('paper') or a path is a valid scenario; a number is not
    ("scenario not a Scenario", "simulate('C5q', 42)"),
    ("scenario file missing", "simulate('C5q', 'no-such-scenario.toml')"),
    ("dt negative", "simulate('C5q', default_scenario(), dt=-1e-5)"),
    ("dt nan", "simulate('C5q', default_scenario(), dt=float('nan'))"),
    ("dt text", "simulate('C5q', default_scenario(), dt='abc')"),
    ("dt too large", "simulate('C5q', default_scenario(), dt=0.5)"),
    ("record_dt negative", "simulate('C5q', default_scenario(), record_dt=-1.0)"),
    ("gains mode", "simulate('C5q', default_scenario(), gains='magic')"),
    ("batch pair", "simulate_batch([('C5q',)])"),
    ("batch scenario", "simulate_batch([('C5q', 3.0)])"),
    ("batch model", "simulate_batch([('zz', default_scenario())])"),
    ("batch record", "simulate_batch([('C5q', default_scenario())], record=('XX',))"),
    ("asymmetric jack, simplified model",
     "simulate('C5', default_scenario().updated(jack={'a2': 5e-4}))"),
    ("t_end below dt", "simulate('C5q', default_scenario().updated(numerics={'t_end': 1e-6}))"),
    ("dt 1e-300", "simulate('C5q', default_scenario(), dt=1e-300)"),
    ("scenario file missing", "load_scenario('/nonexistent/x.toml')"),
    ("updated non-dict", "default_scenario().updated({'jack': 3})"),
    ("updated unknown section", "default_scenario().updated({'jak': {'mass': 1.0}})"),
]


def invalid_inputs(tiny: bool, log=print) -> dict[str, Any]:
    from click.testing import CliRunner

    from servovalve.batch import simulate_batch  # noqa: F401 - used by API_CALLS
    from servovalve.bench import simulate  # noqa: F401 - used by API_CALLS
    from servovalve.cli import main

    res: dict[str, Any] = {}
    bad: list[dict[str, Any]] = []
    base = default_scenario()

    def api(label: str, fn, want: str | None) -> str:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                fn()
        except ParameterError as exc:
            msg = str(exc)
            if want is None or want.lower() in msg.lower() or NAMED.search(msg):
                return "named"
            bad.append({"where": "api", "input": label, "outcome": "error not naming "
                        f"{want}", "message": msg})
            return "unnamed"
        except Exception as exc:  # noqa: BLE001
            bad.append({"where": "api", "input": label, "outcome": "other exception",
                        "message": f"{type(exc).__name__}: {exc}",
                        "traceback": traceback.format_exc(limit=3)})
            return "other"
        bad.append({"where": "api", "input": label, "outcome": "accepted"})
        return "accepted"

    # 1. every parameter, every bad value, through the API
    tally: dict[str, int] = {"named": 0, "unnamed": 0, "other": 0, "accepted": 0}
    rows = _rows() + [r for r in parameter_rows() if r["name"] in NO_PARAM_DRAW]
    if tiny:
        rows = rows[:3]
    for r in rows:
        sec, name = r["name"].split(".", 1)
        for v in bad_values(r["bounds"]):
            out = api(f"{r['name']} = {v!r}",
                      lambda sec=sec, name=name, v=v: base.updated({sec: {name: v}}), r["name"])
            tally[out] += 1
    res["api_parameters"] = tally
    # 2. bad profiles
    tally = {"named": 0, "unnamed": 0, "other": 0, "accepted": 0}
    for sig, tab in (BAD_PROFILES[:4] if tiny else BAD_PROFILES):
        out = api(f"profiles.{sig} = {tab!r}",
                  lambda sig=sig, tab=tab: base.updated({"profiles": {sig: tab}}),
                  f"profiles.{sig}" if sig in ("com", "fr", "psr") else "profile")
        tally[out] += 1
    res["api_profiles"] = tally
    # 3. API calls with wrong types / values
    tally = {"named": 0, "unnamed": 0, "other": 0, "accepted": 0}
    ns = {"simulate": simulate, "simulate_batch": simulate_batch,
          "default_scenario": default_scenario, "load_scenario": load_scenario}
    for label, code in (API_CALLS[:3] if tiny else API_CALLS):
        out = api(label, lambda code=code: eval(code, ns), None)  # noqa: S307 - fixed strings
        tally[out] += 1
    res["api_calls"] = tally

    # 4. bad TOML through load_scenario and through the CLI
    runner = CliRunner()
    t_api = {"named": 0, "unnamed": 0, "other": 0, "accepted": 0}
    t_cli = {"clean_error": 0, "traceback": 0, "exit_0": 0}
    with tempfile.TemporaryDirectory() as tmp:
        tomls = BAD_TOML[:4] if tiny else BAD_TOML
        for label, text in tomls:
            p = Path(tmp) / f"{re.sub(r'[^a-z0-9]+', '_', label)}.toml"
            p.write_text(text)
            out = api(f"toml {label}", lambda p=p: load_scenario(p), str(p))
            t_api[out] += 1
            t_cli[_cli(runner, main, ["simulate", "--scenario", str(p), "--no-plot", "--out",
                                      str(Path(tmp) / "out")], f"toml {label}", bad)] += 1
        # 5. --set and options through the CLI
        sets = []
        for r in (rows[:2] if tiny else rows):
            for v in ("nan", "abc", "-1e300", "1e300", "inf"):
                sets.append(["--set", f"{r['name']}={v}"])
        sets += [["--set", "jack.mass"], ["--set", "=3"], ["--set", "foo.bar=1"],
                 ["--set", "jack=3"], ["--set", "profiles.psr=-1"], ["--set", "profiles.com=abc"],
                 ["--dt", "-1e-5"], ["--dt", "nan"], ["--dt", "abc"], ["--dt", "1 kg"],
                 ["--dt", "5e-324"], ["--record-dt", "-1"], ["--model", "foo"],
                 ["--gains", "magic"], ["--scenario", str(Path(tmp) / "missing.toml")]]
        if tiny:
            sets = sets[:4] + sets[-3:]
        for s in sets:
            t_cli[_cli(runner, main, ["simulate", *s, "--no-plot", "--out",
                                      str(Path(tmp) / "out")], " ".join(s), bad)] += 1
        # 6. the real entry point (a separate process): exit code and no traceback
        proc = {"clean_error": 0, "traceback": 0, "exit_0": 0}
        for s in (["--set", "jack.mass=-1"], ["--scenario", str(Path(tmp) / "syntax.toml")],
                  ["--dt", "5e-324"])[: 1 if tiny else 3]:
            cmd = [sys.executable, "-m", "servovalve", "simulate", *s, "--no-plot", "--out",
                   str(Path(tmp) / "out")]
            cp = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
            if "Traceback" in cp.stderr + cp.stdout:
                proc["traceback"] += 1
                bad.append({"where": "process", "input": " ".join(s), "outcome": "traceback",
                            "message": cp.stderr[-2000:]})
            elif cp.returncode == 0:
                proc["exit_0"] += 1
                bad.append({"where": "process", "input": " ".join(s), "outcome": "exit 0"})
            else:
                proc["clean_error"] += 1
    res["toml_api"] = t_api
    res["cli"] = t_cli
    res["process"] = proc
    res["total"] = (sum(res["api_parameters"].values()) + sum(res["api_profiles"].values())
                    + sum(res["api_calls"].values()) + sum(t_api.values())
                    + sum(t_cli.values()) + sum(proc.values()))
    res["bad"] = bad
    log(f"{res['total']} invalid inputs, {len(bad)} not handled cleanly")
    return res


def _cli(runner, main, args: list[str], label: str, bad: list) -> str:
    r = runner.invoke(main, args)
    text = r.output + (r.stderr if r.stderr_bytes is not None else "")
    if r.exception is not None and not isinstance(r.exception, SystemExit):
        bad.append({"where": "cli", "input": label, "outcome": "traceback",
                    "message": f"{type(r.exception).__name__}: {r.exception}"})
        return "traceback"
    if "Traceback" in text:
        bad.append({"where": "cli", "input": label, "outcome": "traceback", "message": text})
        return "traceback"
    if r.exit_code == 0:
        bad.append({"where": "cli", "input": label, "outcome": "exit 0", "message": text[-500:]})
        return "exit_0"
    if "Error" not in text:
        bad.append({"where": "cli", "input": label, "outcome": "no error message",
                    "message": text[-500:]})
    return "clean_error"


# ------------------------------------------------------------------------------------------
# Report
# ------------------------------------------------------------------------------------------

def markdown(rep: dict[str, Any]) -> str:
    rnd = rep["random"]
    lines = [f"# Random probe (seed {rep['config']['seed']}, {rep['config']['sets']} parameter "
             f"sets x {len(rep['config']['models'])} models)", "",
             f"Drawn {rnd['drawn']} runs; valid (accepted and run) {rnd['valid']}.", "",
             "| model | " + " | ".join(CLASSES) + " |",
             "|---|" + "---:|" * len(CLASSES)]
    tot = dict.fromkeys(CLASSES, 0)
    for m, c in rnd["counts"].items():
        lines.append(f"| {m} | " + " | ".join(str(c[k]) for k in CLASSES) + " |")
        for k in CLASSES:
            tot[k] += c[k]
    lines.append("| **all** | " + " | ".join(f"**{tot[k]}**" for k in CLASSES) + " |")
    lines += ["", "By draw: " + "; ".join(
        f"{w}: " + ", ".join(f"{k} {v}" for k, v in c.items()) for w, c in
        rnd["counts_by_draw"].items()), ""]
    d = rnd["dt4"]
    lines.append(f"dt/4 comparison: {d['compared']} runs, {d['gross']} gross (silent), "
                 f"{d.get('gross_warned', 0)} gross in runs warned before the run (unstable "
                 f"loop, unresolved resonance); worst |dXJ| / (max|DXJ| dt) = "
                 f"{d['worst_ratio']:.3g}, 99th percentile {d['ratio_p99']:.3g}")
    sc_ = d.get("step_check", {})
    lines.append("Step check on the compared runs (gross: beyond the dt/4 limit): "
                 + ", ".join(f"{k} {v}" for k, v in sc_.items() if not k.startswith("est"))
                 + "; estimate / |XJ(dt) - XJ(dt/4)| percentiles 0/1/5/50/95/99/100: "
                 + ", ".join(f"{x:.3g}" for x in sc_.get(
                     "estimate_over_dt4_percentiles_0_1_5_50_95_99_100", [])))
    lines.append(f"Runs carrying a step-check warning (every class): "
                 f"{rnd['notes'].get('step_warned', 0)}")
    se = rnd["simulation_error"]
    lines.append(f"Single-run SimulationError for failed batch runs: {se['named']} of "
                 f"{se['checked']} name time, model and state; {se['spurious']} stop at a "
                 "|P12| within the zero-flow pressure of the model's own law (linear, A: "
                 "spurious divergence)")
    lines.append(f"Compiled time {rnd['compiled_seconds']:.1f} s for {rnd['sample_steps']:.3g} "
                 f"steps; probe CPU {rnd['cpu_seconds']:.1f} s")
    top = list(rnd["refusals_by_parameter"].items())[:10]
    lines.append("Most frequent refusals (first parameter named): "
                 + ", ".join(f"{k} {v}" for k, v in top))
    inv = rep.get("invalid")
    if inv:
        lines += ["", f"Invalid inputs: {inv['total']} in all; API parameters "
                  f"{inv['api_parameters']}, profiles {inv['api_profiles']}, calls "
                  f"{inv['api_calls']}, TOML {inv['toml_api']}, CLI {inv['cli']}, process "
                  f"{inv['process']}; not clean: {len(inv['bad'])}"]
    n_un = sum(f["kind"] == "refused_unnamed" for f in rnd["findings"])
    lines += ["", f"Findings: {len(rnd['findings'])} ({n_un} refusals naming no parameter, "
              "listed in the JSON report only)"]
    for f in [f for f in rnd["findings"] if f["kind"] != "refused_unnamed"][:60]:
        conv = f.get("convergence")
        extra = (f" [dt/4 vs dt/16: {conv.get('d_dt4_dt16', conv.get('dt16'))}]" if conv
                 else "")
        lines.append(f"- {f['kind']} model {f['model']} case {f['case']}: "
                     + "; ".join(f.get("violations", [f.get("message", "")]))[:400] + extra)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sets", type=int, default=600, help="parameter sets (each x every model)")
    ap.add_argument("--valid", type=int, default=None,
                    help="draw parameter sets until this many runs are accepted and run "
                         "(instead of --sets)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--models", default="all")
    ap.add_argument("--dt4", type=float, default=DT4_FRACTION,
                    help="fraction of ok runs re-run at dt/4")
    ap.add_argument("--json", type=Path, default=None, help="write the full report here")
    ap.add_argument("--tiny", action="store_true", help="smoke mode (< 30 s)")
    ap.add_argument("--no-invalid", action="store_true", help="skip the invalid-input part")
    a = ap.parse_args(argv)
    models = model_names() if a.models == "all" else a.models.split(",")
    sets = 4 if a.tiny else a.sets

    def log(*x: Any) -> None:
        print(*x, file=sys.stderr)

    rep: dict[str, Any] = {
        "schema": SCHEMA,
        "config": {"sets": sets, "seed": a.seed, "models": models, "dt_range": DT_RANGE,
                   "t_end_range": T_END_RANGE, "max_steps": MAX_STEPS, "dt4_fraction": a.dt4,
                   "tiny": a.tiny, "sections": list(SECTIONS)},
        "bounds": _bounds_doc(),
    }
    rep["random"] = probe(sets, a.seed, models, 1.0 if a.tiny else a.dt4, log,
                          None if a.tiny else a.valid)
    rep["config"]["sets"] = rep["random"]["sets"]
    if not a.no_invalid:
        rep["invalid"] = invalid_inputs(a.tiny, log)
    if a.json:
        from servovalve.io import atomic_write

        atomic_write(a.json, json.dumps(rep, indent=1, default=str))
    print(markdown(rep))
    return 0


def _bounds_doc() -> dict[str, str]:
    doc = __doc__ or ""
    part = doc.split("Plausibility bounds", 1)[1].split("Usage::", 1)[0]
    items = [x.strip() for x in re.split(r"\n\* ", part)[1:]]
    return {x.split(":", 1)[0]: " ".join(x.split(":", 1)[1].split()) for x in items}


if __name__ == "__main__":
    os.environ.setdefault("NUMBA_CACHE_DIR", "/tmp/nbcache-probe")
    sys.exit(main())
