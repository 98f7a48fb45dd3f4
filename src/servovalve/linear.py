r"""Small-signal models of the EHSV, the valve and the position loop (python-control objects).

Around an operating point of the bench at rest — jack position XJ, constant load FR, supply PSR —
every model of the library has a linearisation (docs/linear.md gives the derivation):

* **EHSV alone** (current i [A] → spool xS [m]): the third-order chain of docs/theory.md §7.2,
  exact (it is linear between its clamps), scaled by xSmax·k_TM/imax.
* **EHSV + valve** (i → QJ [m³/s] at the operating load pressure and supply): the valve's flow
  gain Kq = ∂QJ/∂xS times the EHSV; the flow-pressure coefficient Kc = −∂QJ/∂P12 and the supply
  sensitivity ∂QJ/∂PSR are reported with it.
* **position loop** EHSV + valve + jack (mass MJ, viscous friction CJ, chamber capacities at XJ
  with the bulk modulus β) + proportional controller i = GA·(Com − XJ): the plant (i, FR, PSR →
  XJ, …), the open loop L(s) (position error → XJ) and the closed loop (Com, FR, PSR → …).

The jack model follows the formulation of the valve model:

========== ====================================================================================
pressure   linear, A, C1–C5: P12 is algebraic (no chamber capacity); the valve law's flow
           counter-reaction acts on the jack as a damper AJ²·|∂P12/∂QJ|: states (EHSV, XJ, DXJ)
flow       C5q: one pressure state, C_h(XJ)·dP12/dt = QJ − AJ·DXJ
ports      HF, SQ: two port pressures, V1/β·dP1/dt = Q1 − A1·DXJ − CLk·P12 and
           V2/β·dP2/dt = Q2 + A2·DXJ + CLk·P12 (asymmetric jacks too)
========== ====================================================================================

Derivatives of the valve laws are **analytic** for every model: the simplified laws, C5q and the
SQ orifices are closed forms, and so is the HF edge law (its implicit part, the static port
pressures of the operating point, is solved numerically by the library's static solver; the
derivatives at that point are then closed forms of the edge law's resistances). The tests check
each one against central differences of the compiled law.

Dry (Coulomb) friction has no linearisation. It is omitted by default (``dry_friction="omit"``);
``dry_friction="equivalent"`` adds the describing-function viscous term 4·FDJ/(π·V) for a
sinusoidal jack speed of amplitude V (``dry_velocity`` [m/s]), which the user must choose. The
operating point is the frictionless equilibrium AJ·P12 = FR (with dry friction the bench can
rest anywhere within ±FSJ of it).

python-control is imported inside the functions (``import servovalve`` stays light).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .params import ParameterError

__all__ = ["OperatingPoint", "ValveCoefficients", "LinearModel", "linearize",
           "operating_point", "valve_coefficients", "ehsv_ss", "margins_on_grid",
           "bandwidth_on_grid", "default_frequencies", "bench_response", "DRY_FRICTION"]

#: Treatments of the jack's dry friction in the small-signal model.
DRY_FRICTION = ("omit", "equivalent")


# --------------------------------------------------------------------------------------------
# Operating point and valve coefficients
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class OperatingPoint:
    """Equilibrium of the bench at rest (DXJ = 0, QJ = 0), all SI.

    Attributes
    ----------
    model : str
        Valve model name.
    xj : float
        Jack position from mid-stroke [m].
    fr : float
        External load [N] (> 0 opposes motion towards +XJ).
    psr : float
        Supply minus return pressure [Pa].
    xs : float
        Spool position that holds the load at zero flow [m].
    current : float
        Servovalve current [A].
    com : float
        Position command [m]: XJ + current/GA.
    p12 : float
        P1 − P2 [Pa].
    p1, p2 : float
        Port pressures [Pa] (NaN for the models without port pressures).
    """

    model: str
    xj: float
    fr: float
    psr: float
    xs: float
    current: float
    com: float
    p12: float
    p1: float = math.nan
    p2: float = math.nan

    def as_dict(self) -> dict[str, float | str]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class ValveCoefficients:
    """Small-signal coefficients of the valve law at an operating point.

    QJ = Kq·δxS − Kc·δP12 + Kpsr·δPSR (Merritt's linearised valve). For the models with port
    pressures QJ is the load flow (Q1 − Q2)/2 with P1 + P2 held at the operating point's sum, and
    the port partials are kept in ``ports`` for the loop model.

    Attributes
    ----------
    kq : float
        Flow gain ∂QJ/∂xS [m²/s].
    kc : float
        Flow-pressure coefficient −∂QJ/∂P12 [m³/(s·Pa)].
    kpsr : float
        Supply sensitivity ∂QJ/∂PSR [m³/(s·Pa)].
    method : str
        How the derivatives were obtained.
    ports : dict
        Models with port pressures: ∂Q1/∂xS, ∂Q1/∂P1, ∂Q1/∂PS, ∂Q2/∂xS, ∂Q2/∂P2, ∂Q2/∂PS
        (Q1, Q2 the valve's net flows into ports 1 and 2) and the cross-port leak CLk.
    """

    kq: float
    kc: float
    kpsr: float
    method: str
    ports: dict[str, float] = field(default_factory=dict)

    @property
    def kp(self) -> float:
        """Pressure gain Kq/Kc [Pa/m] (blocked load)."""
        return self.kq / self.kc if self.kc > 0 else math.inf


def _scenario_of(scenario):
    from .bench.scenario import Scenario, default_scenario, load_scenario

    if scenario is None:
        return default_scenario()
    if isinstance(scenario, Scenario):
        return scenario
    return load_scenario(scenario)


def _valve_of(model, sc, gains, valve):
    from .bench.run import run_valve

    return valve or run_valve(model, sc, gains)


def _zero_flow_force(model, sc, valve, psr: float):
    """F(xS) = piston force at zero load flow [N] and the port pressures, for the model's law
    (its formulation's ``zero_flow_force`` hook)."""
    return model.strategy.hooks.zero_flow_force(model, valve, sc.jack, psr)


def operating_point(model: str = "C5q", scenario=None, *, xj: float = 0.0,
                    fr: float | None = None, psr: float | None = None,
                    gains: str | None = None, valve=None) -> OperatingPoint:
    """Equilibrium of the bench at rest holding load ``fr`` at position ``xj``.

    Parameters
    ----------
    model : str
        Valve model name.
    scenario : Scenario or path, optional
        Default: the paper's scenario.
    xj : float
        Jack position [m], inside ±jack.xj_max.
    fr : float, optional
        Load [N]; default the scenario's load at t = 0.
    psr : float, optional
        Supply minus return pressure [Pa]; default the scenario's supply at t = 0.
    gains : {"analytic", "fit"}, optional
        Simplified-model gains (default: the scenario's).
    valve : Valve, optional
        Use this valve instead of the scenario's.

    Raises
    ------
    ParameterError
        The point does not exist (load beyond what the valve holds, current saturated, position
        outside the stroke, a port at the cavitation floor).
    """
    from scipy.optimize import brentq

    from .valves.registry import get_model

    m = get_model(model)
    sc = _scenario_of(scenario)
    if not m.strategy.has_ports and not sc.jack.symmetric:
        raise ParameterError(f"model {m.name} assumes a symmetric jack (jack.a1 = jack.a2); use "
                             "HF or SQ for an asymmetric one")
    vlv = _valve_of(m, sc, gains, valve)
    psr = float(sc.psr(0.0) if psr is None else psr)
    fr = float(sc.fr(0.0) if fr is None else fr)
    xj = float(xj)
    j, e = sc.jack, sc.ehsv
    for name, val in (("xj", xj), ("fr", fr), ("psr", psr)):
        if not math.isfinite(val):
            raise ParameterError(f"operating point: {name} = {val!r} is not finite")
    if not abs(xj) < j.xj_max:
        raise ParameterError(f"operating point: xj = {xj:g} m is outside the stroke "
                             f"(-{j.xj_max:g}, {j.xj_max:g}) m (jack.xj_max)")
    if not psr > 0:
        raise ParameterError(f"operating point: psr = {psr:g} Pa must be > 0")
    force = _zero_flow_force(m, sc, vlv, psr)
    lo, hi = -e.xs_stop, e.xs_stop
    f_lo, f_hi = force(lo)[0] - fr, force(hi)[0] - fr
    at_null = force(0.0)[0] == fr
    if not at_null and not (f_lo < 0.0 < f_hi):
        raise ParameterError(
            f"operating point: model {m.name} cannot hold the load fr = {fr:g} N at "
            f"psr = {psr:g} Pa: at zero flow its piston force spans [{f_lo + fr:g}, "
            f"{f_hi + fr:g}] N over the spool stroke ±{e.xs_stop:g} m")
    if at_null:
        xs0 = 0.0
    else:
        xs0 = brentq(lambda x: force(x)[0] - fr, lo, hi, xtol=1e-18, rtol=1e-15, maxiter=400)
    f0, p1, p2, flag = force(xs0)
    if flag:
        raise ParameterError(
            f"operating point: model {m.name} has a port at the cavitation floor (or its static "
            f"solver did not converge) at xS = {xs0:g} m, fr = {fr:g} N, psr = {psr:g} Pa: "
            "no small-signal model there")
    # the formulation's P12 there; a law with no small-signal model there refuses
    p12 = m.strategy.hooks.operating_p12(m, vlv, j, xs0, psr, (f0, p1, p2, flag))
    if e.tm_gain == 0.0:
        raise ParameterError("operating point: ehsv.tm_gain = 0: the current does not move the "
                             "spool (no loop to linearise)")
    cur = (xs0 / e.xs_max - e.xs_bias / e.xs_max) * e.imax / e.tm_gain
    # the servo-amplifier's command: the coil current over the current loop's static gain
    cmd = cur / _coil_gain(sc.coil)
    if not abs(cmd) < e.imax:
        raise ParameterError(
            f"operating point: holding fr = {fr:g} N needs xS = {xs0:g} m, i.e. a current of "
            f"{cmd:g} A, at or beyond the saturation ±{e.imax:g} A (ehsv.imax): the loop is "
            "saturated there")
    _check_coil_voltage(m, sc.coil, cur)
    com = xj + cmd / sc.controller.ga
    return OperatingPoint(m.name, xj, fr, psr, float(xs0), float(cur), float(com), float(p12),
                          float(p1), float(p2))


def _coil_gain(coil) -> float:
    """Static gain of the coil's current loop (R20 + Ka)/(R + Ka) [-]; 1 with the coil off."""
    if not coil.on:
        return 1.0
    return coil.ka * coil.k_ref / (coil.resistance + coil.ka)


def _check_coil_voltage(m, coil, cur: float) -> None:
    """The amplifier's voltage at rest, R·i, within ±coil.v_max (else the loop is saturated
    there and has no small-signal model)."""
    if coil.on and not abs(coil.resistance * cur) < coil.v_max:
        raise ParameterError(
            f"operating point: model {m.name}: the coil current {cur:g} A needs R·i = "
            f"{coil.resistance * cur:g} V across the coil (R = {coil.resistance:g} Ohm at "
            f"coil.temperature), at or beyond the amplifier's saturation ±{coil.v_max:g} V "
            "(coil.v_max): the current loop is saturated there (no small-signal model)")


def _port_partials(m, valve, xs: float, p1: float, p2: float, psr: float) -> dict[str, float]:
    """Analytic partials of the net valve flows into the ports (the model's
    ``valve_coefficients`` hook at port pressures ``p1``, ``p2``)."""
    op = OperatingPoint(m.name, 0.0, 0.0, psr, xs, 0.0, 0.0, p1 - p2, p1, p2)
    return m.strategy.hooks.valve_coefficients(m, valve, op)[4]


def valve_coefficients(model: str, op: OperatingPoint, scenario=None, *,
                       gains: str | None = None, valve=None) -> ValveCoefficients:
    """Kq, Kc and ∂QJ/∂PSR of ``model``'s law at the operating point ``op`` (analytic).

    Parameters
    ----------
    model : str
        Valve model name.
    op : OperatingPoint
        From :func:`operating_point` (xS, P12 or P1/P2, PSR).
    scenario, gains, valve
        As for :func:`operating_point` (the same valve must be used).
    """
    from .valves.registry import get_model

    m = get_model(model)
    sc = _scenario_of(scenario)
    vlv = _valve_of(m, sc, gains, valve)
    kq, kc, kpsr, method, ports = m.strategy.hooks.valve_coefficients(m, vlv, op)
    return ValveCoefficients(kq, kc, kpsr, method, ports)


# --------------------------------------------------------------------------------------------
# State-space models
# --------------------------------------------------------------------------------------------


def _ehsv_parts(e):
    """(A, B per ampere) of the EHSV, state (θ [-], dθ/dt [1/s], xS [m])."""
    from .bench.ehsv import ehsv_matrices

    a, b = ehsv_matrices(e)
    return a, b * e.tm_gain / e.imax


def ehsv_ss(ehsv=None):
    """The EHSV alone as a python-control StateSpace, input ``i`` [A], output ``xs`` [m].

    xS/i = (xSmax·k_TM/imax)·ωTM²·ωSP/(s³ + 2ζTM·ωTM·s² + ωTM²·s + ωTM²·ωSP).
    """
    import control

    from .params import EHSV

    e = ehsv or EHSV()
    a, b = _ehsv_parts(e)
    return control.ss(a, b.reshape(3, 1), [[0.0, 0.0, 1.0]], [[0.0]], inputs=["i"],
                      outputs=["xs"], states=["theta", "dtheta", "xs"], name="ehsv")


@dataclass
class LinearModel:
    """The small-signal models at one operating point (build with :func:`linearize`).

    Attributes
    ----------
    model : str
        Valve model name.
    point : OperatingPoint
        The operating point.
    valve : ValveCoefficients
        Kq, Kc, ∂QJ/∂PSR of the law there.
    ehsv : control.StateSpace
        i [A] → xs [m].
    ehsv_valve : control.StateSpace
        i [A] → xs [m], qj [m³/s] at constant load pressure and supply.
    plant : control.StateSpace
        Inputs i [A], fr [N], psr [Pa] → outputs xs [m], xj [m], dxj [m/s], p12 [Pa], qj [m³/s]
        (and p1, p2 [Pa] with port pressures); deviations from the operating point.
    open_loop : control.StateSpace
        L(s): position error e = Com − XJ [m] → xj [m] (GA·XJ/i); the loop is closed by
        negative unit feedback.
    closed_loop : control.StateSpace
        Inputs com [m], fr [N], psr [Pa] → outputs of the plant and i [A].
    dry_friction : str
        How the dry friction was treated (text).
    c_eq : float
        Equivalent viscous term added for the dry friction [N·s/m] (0 if omitted).
    """

    model: str
    point: OperatingPoint
    valve: ValveCoefficients
    ehsv: Any
    ehsv_valve: Any
    plant: Any
    open_loop: Any
    closed_loop: Any
    dry_friction: str
    c_eq: float
    hydraulic_states: tuple[str, ...]
    _a_hyd: np.ndarray = field(repr=False, default=None)

    # ---- frequency response ----------------------------------------------------------------
    def response(self, system: str, output: str, input: str, f) -> np.ndarray:
        """Complex frequency response of ``system`` (``"ehsv"``, ``"ehsv_valve"``, ``"plant"``,
        ``"open_loop"``, ``"closed_loop"``) from ``input`` to ``output`` at frequencies ``f``
        [Hz] (solved directly, C·(jωI − A)⁻¹·B + D)."""
        sys = getattr(self, system)
        return freq_resp(sys, output, input, f)

    def tf(self, system: str, output: str, input: str):
        """One SISO channel as a python-control TransferFunction (e.g. ``("closed_loop", "xj",
        "com")``). The conversion of the higher-order loops is numerically weaker than the
        state-space form; use :meth:`response` for numbers."""
        import control

        sys = getattr(self, system)
        return control.ss2tf(_scaled(sys[output, input]))

    # ---- design figures ---------------------------------------------------------------------
    def margins(self) -> dict[str, float]:
        """Gain margin [dB] at the phase crossover [Hz], phase margin [deg] at the gain
        crossover [Hz] of the open loop (python-control ``stability_margins``)."""
        import control

        gm, pm, _sm, wpc, wgc, _wms = control.stability_margins(_scaled(self.open_loop))
        return {"gain_margin_db": 20 * math.log10(gm) if np.isfinite(gm) and gm > 0 else math.inf,
                "phase_crossover_hz": wpc / (2 * math.pi) if np.isfinite(wpc) else math.nan,
                "phase_margin_deg": float(pm),
                "gain_crossover_hz": wgc / (2 * math.pi) if np.isfinite(wgc) else math.nan}

    def bandwidth(self) -> float:
        """Closed-loop bandwidth [Hz]: first frequency where |XJ/Com| is 3 dB below its DC
        value (python-control ``bandwidth``)."""
        import control

        return float(control.bandwidth(_scaled(self.closed_loop["xj", "com"]))) / (2 * math.pi)

    def hydraulic_mode(self) -> dict[str, float] | None:
        """Natural frequency [Hz] and damping ratio [-] of the hydraulic resonance: the complex
        pole pair of the jack + chambers with the spool held (None for the incompressible
        pressure models, or if the pair is over-damped; then ``hydraulic_poles`` says why).
        With lines between valve and jack, the pair the jack speed participates in most; the
        lines' own modes are among ``hydraulic_poles``."""
        lam = np.linalg.eigvals(self._a_hyd)
        pair = [x for x in lam if abs(x.imag) > 1e-9 * abs(x)]
        if not pair:
            return None
        x = max(pair, key=lambda z: z.imag)
        if sum(1 for z in pair if z.imag > 0) > 1:
            # several oscillatory modes (the lines' own): the jack's resonance is the pair in
            # which the jack speed (state 0 of the held-spool system) participates most
            # (participation factor |v_0i·w_i0|, right and left eigenvectors)
            lam, v = np.linalg.eig(self._a_hyd)
            part = np.abs(v[0, :] * np.linalg.inv(v)[:, 0])
            up = [i for i in range(lam.size) if lam[i].imag > 1e-9 * abs(lam[i])]
            x = lam[max(up, key=lambda i: part[i])]
        wn = abs(x)
        return {"f_n_hz": wn / (2 * math.pi), "w_n": wn, "zeta": -x.real / wn}

    def hydraulic_poles(self) -> np.ndarray:
        """Poles [rad/s] of the jack + hydraulics with the spool held."""
        return np.linalg.eigvals(self._a_hyd)

    def poles(self, system: str = "closed_loop") -> np.ndarray:
        """Poles [rad/s] of ``system``."""
        return np.linalg.eigvals(getattr(self, system).A)

    def ehsv_frequencies(self) -> dict[str, float]:
        """−90° and −3 dB frequencies [Hz] of the EHSV (xS/i)."""
        from scipy.optimize import brentq

        def ph(f):
            return np.angle(self.response("ehsv", "xs", "i", [f])[0], deg=True)

        def mag(f):
            h0 = abs(self.response("ehsv", "xs", "i", [1e-6])[0])
            return 20 * math.log10(abs(self.response("ehsv", "xs", "i", [f])[0]) / h0) + 3.0

        # the phase of a third-order lag runs 0 → −270°: unwrap by scanning from low frequency
        f = np.geomspace(0.1, 1e5, 2000)
        p = np.unwrap(np.angle(self.response("ehsv", "xs", "i", f)))
        k = int(np.argmax(p < -math.pi / 2))
        f90 = brentq(lambda x: ph(x) + 90.0, f[k - 1], f[k])
        m = 20 * np.log10(np.abs(self.response("ehsv", "xs", "i", f)))
        k3 = int(np.argmax(m < m[0] - 3.0))
        f3 = brentq(mag, f[k3 - 1], f[k3])
        return {"f_90deg_hz": f90, "f_3db_hz": f3}

    def summary(self) -> dict[str, Any]:
        """Every reported number (JSON-ready, SI and Hz)."""
        mg = self.margins()
        hyd = self.hydraulic_mode()
        cl = self.poles()
        return {
            "model": self.model,
            "operating_point": self.point.as_dict(),
            "valve": {"kq_m2_s": self.valve.kq, "kc_m3_s_pa": self.valve.kc,
                      "kp_pa_m": self.valve.kp, "kpsr_m3_s_pa": self.valve.kpsr,
                      "method": self.valve.method},
            "ehsv": self.ehsv_frequencies(),
            "hydraulic": hyd,
            "hydraulic_poles": [[float(z.real), float(z.imag)] for z in self.hydraulic_poles()],
            "margins": mg,
            "closed_loop_bandwidth_hz": self.bandwidth(),
            "closed_loop_poles": [[float(z.real), float(z.imag)] for z in cl],
            "open_loop_velocity_gain_1_s": self.velocity_gain(),
            "dry_friction": self.dry_friction,
            "c_eq_n_s_m": self.c_eq,
            "hydraulic_states": list(self.hydraulic_states),
        }

    def velocity_gain(self) -> float:
        """Low-frequency velocity gain Kv [1/s] of the open loop: lim s·L(s) as s → 0."""
        w = 1e-4
        return float(abs(freq_resp(self.open_loop, "xj", "e", [w / (2 * math.pi)])[0]) * w)

    def bode(self, path=None, f=None, title: str | None = None):
        """Bode figure: EHSV + valve (normalised), open loop with its margins, closed loop.

        Parameters
        ----------
        path : str or Path, optional
            Save there (atomically) if given.
        f : array_like, optional
            Frequencies [Hz] (default :func:`default_frequencies`).

        Returns
        -------
        matplotlib.figure.Figure
        """
        from .plotting import _pyplot, save_figure

        plt = _pyplot()
        f = default_frequencies() if f is None else np.asarray(f, float)
        hv = self.response("ehsv_valve", "qj", "i", f)
        hv = hv / abs(self.response("ehsv_valve", "qj", "i", [1e-3])[0])
        lo = self.response("open_loop", "xj", "e", f)
        cl = self.response("closed_loop", "xj", "com", f)
        mg = self.margins()
        hyd = self.hydraulic_mode()
        bw = self.bandwidth()
        fig, axes = plt.subplots(2, 2, sharex=True, figsize=(12, 7))
        (am, am2), (ap, ap2) = axes

        def draw(axm, axp, h, lab, col, ls="-"):
            db = 20 * np.log10(np.abs(h))
            deg = np.degrees(_unwrap(h))
            axm.semilogx(f, db, color=col, ls=ls, label=lab)
            axp.semilogx(f, deg, color=col, ls=ls, label=lab)
            return db, deg

        db_l, deg_l = draw(am, ap, lo, "open loop L = GA·XJ/i (position error → XJ)", "C0")
        db_c, deg_c = draw(am2, ap2, cl, "closed loop XJ/Com", "C3")
        _db_v, deg_v = draw(am2, ap2, hv, "EHSV + valve QJ/i at constant P12 (normalised)",
                            "C2", "--")
        lo_db = max(-120.0, min(db_l.min(), db_c.min()))
        for ax in (am, am2):
            ax.axhline(0.0, color="0.5", lw=0.6)
        am2.axhline(-3.0, color="0.5", lw=0.6, ls=":")
        ap.axhline(-180.0, color="0.5", lw=0.6)
        ap2.axhline(-90.0, color="0.5", lw=0.6, ls=":")
        if np.isfinite(mg["gain_crossover_hz"]):
            fc = mg["gain_crossover_hz"]
            for ax in (am, ap):
                ax.axvline(fc, color="C0", lw=0.6, ls="--")
            ap.annotate(f"phase margin {mg['phase_margin_deg']:.1f}° at {fc:.3g} Hz",
                        (fc, -180 + mg["phase_margin_deg"]), xytext=(6, -14),
                        textcoords="offset points", fontsize=8, color="C0")
        if np.isfinite(mg["phase_crossover_hz"]):
            fp = mg["phase_crossover_hz"]
            for ax in (am, ap):
                ax.axvline(fp, color="C1", lw=0.6, ls="-.")
            am.annotate(f"gain margin {mg['gain_margin_db']:.1f} dB at {fp:.3g} Hz",
                        (fp, -mg["gain_margin_db"]), xytext=(-150, -4),
                        textcoords="offset points", fontsize=8, color="C1")
            am.plot([fp], [-mg["gain_margin_db"]], "o", color="C1", ms=4)
        if hyd:
            for ax in (am, am2):
                ax.axvline(hyd["f_n_hz"], color="0.4", lw=0.6, ls=":")
            am2.annotate(f"hydraulic f_n {hyd['f_n_hz']:.0f} Hz, ζ {hyd['zeta']:.3f}",
                         (hyd["f_n_hz"], lo_db), xytext=(-4, 0), textcoords="offset points",
                         fontsize=8, color="0.3", rotation=90, ha="right", va="bottom")
        if np.isfinite(bw):
            am2.plot([bw], [-3.0], "o", color="C3", ms=4)
            am2.annotate(f"−3 dB at {bw:.3g} Hz", (bw, -3.0), xytext=(6, -12),
                         textcoords="offset points", fontsize=8, color="C3")
        am.set_ylim(lo_db - 5, db_l.max() + 5)
        am2.set_ylim(lo_db - 5, 10)
        for ax, deg in ((ap, deg_l), (ap2, np.concatenate([deg_c, deg_v]))):
            bottom = 45 * math.floor(max(deg.min(), -720) / 45)
            ax.set_ylim(bottom - 10, 10)
            ax.set_yticks(np.arange(bottom, 1, 45 if bottom >= -360 else 90))
        am.set_title("open loop", fontsize=9)
        am2.set_title("closed loop and EHSV + valve", fontsize=9)
        for ax in (am, am2):
            ax.set_ylabel("magnitude [dB]")
        for ax in (ap, ap2):
            ax.set_ylabel("phase [deg]")
            ax.set_xlabel("frequency [Hz]")
        am.legend(fontsize=8, loc="lower left")
        am2.legend(fontsize=8, loc="lower left")
        for ax in axes.flat:
            ax.grid(True, which="both", lw=0.3)
        p = self.point
        fig.suptitle(title or (f"{self.model}: small-signal model at XJ = {p.xj * 1e3:g} mm, "
                               f"FR = {p.fr:g} N, PSR = {p.psr / 1e5:g} bar; dry friction "
                               f"{'omitted' if self.c_eq == 0 else 'as equivalent viscous'}"),
                     fontsize=10)
        fig.tight_layout()
        if path is not None:
            save_figure(fig, path)
        return fig


def _unwrap(h: np.ndarray) -> np.ndarray:
    """Phase [rad] unwrapped from the low-frequency end (starts within (−π, π])."""
    return np.unwrap(np.angle(h))


def freq_resp(sys, output: str, input: str, f) -> np.ndarray:
    """C·(jωI − A)⁻¹·B + D of one channel of a python-control StateSpace at ``f`` [Hz]."""
    o = sys.output_labels.index(output)
    i = sys.input_labels.index(input)
    a, b, c, d = (np.asarray(x) for x in (sys.A, sys.B, sys.C, sys.D))
    n = a.shape[0]
    s = 2j * np.pi * np.asarray(f, float).ravel()
    if n == 0:
        return np.full(s.shape, d[o, i], dtype=complex)
    out = np.empty(s.shape, dtype=complex)
    for k, sk in enumerate(s):
        x = np.linalg.solve(sk * np.eye(n) - a, b[:, i])
        out[k] = c[o] @ x + d[o, i]
    return out


def _scaled(sys):
    """The same input-output system with its states scaled to comparable magnitudes (a diagonal
    similarity transform), so that python-control's polynomial methods stay well conditioned."""
    import control

    a = np.asarray(sys.A)
    n = a.shape[0]
    if n == 0:
        return sys
    # balance the state matrix (scipy: diagonal scaling only, no permutation)
    from scipy.linalg import matrix_balance

    _ab, t = matrix_balance(a, permute=False)
    tinv = np.diag(1.0 / np.diag(t))
    return control.ss(tinv @ a @ t, tinv @ np.asarray(sys.B), np.asarray(sys.C) @ t,
                      np.asarray(sys.D), inputs=sys.input_labels, outputs=sys.output_labels,
                      name=sys.name + "_scaled")


def default_frequencies(f_min: float = 0.1, f_max: float = 3000.0, n: int = 600) -> np.ndarray:
    """Log-spaced frequency grid [Hz] of the reports."""
    return np.geomspace(f_min, f_max, n)


def linearize(model: str = "C5q", scenario=None, *, xj: float = 0.0, fr: float | None = None,
              psr: float | None = None, gains: str | None = None, valve=None,
              dry_friction: str = "omit", dry_velocity: float | None = None) -> LinearModel:
    """Small-signal models of the bench with ``model``'s valve around an operating point.

    Parameters
    ----------
    model : str
        Valve model name (linear, A, C1, C2, C3, C5, C5q, SQ, HF).
    scenario : Scenario or path, optional
        Parameters (default: the paper's scenario). Its profiles give the defaults of ``fr``
        and ``psr`` (their values at t = 0).
    xj : float
        Jack position [m] (sets the chamber volumes V1, V2).
    fr : float, optional
        Constant load [N].
    psr : float, optional
        Supply minus return pressure [Pa].
    gains : {"analytic", "fit"}, optional
        Simplified-model gains (default: the scenario's).
    valve : Valve, optional
        Use this valve instead of the scenario's.
    dry_friction : {"omit", "equivalent"}
        ``omit``: no dry-friction term (default). ``equivalent``: the describing-function viscous
        coefficient 4·FDJ/(π·dry_velocity) of Coulomb friction for a sinusoidal speed of
        amplitude ``dry_velocity``.
    dry_velocity : float, optional
        Jack speed amplitude [m/s] for ``dry_friction="equivalent"``.

    Returns
    -------
    LinearModel

    Examples
    --------
    >>> from servovalve.linear import linearize
    >>> lin = linearize("HF", xj=0.02, fr=2000.0)       # at 20 mm, against 2 kN
    >>> lin.margins(), lin.bandwidth()                 # gain/phase margins, bandwidth [Hz]
    >>> lin.bode("bode.png")
    """
    import control

    from .valves.registry import get_model

    m = get_model(model)
    sc = _scenario_of(scenario)
    if sc.line.on:
        why = m.strategy.refusal("line", m)
        if why is not None:
            raise ParameterError(f"line.l1 = {sc.line.l1:g} m, line.l2 = {sc.line.l2:g} m: {why}")
    vlv = _valve_of(m, sc, gains, valve)
    op = operating_point(m, sc, xj=xj, fr=fr, psr=psr, valve=vlv)
    vc = valve_coefficients(m, op, sc, valve=vlv)
    e, j = sc.ehsv, sc.jack
    if dry_friction not in DRY_FRICTION:
        raise ParameterError(f"dry_friction = {dry_friction!r}: choose one of "
                             f"{', '.join(DRY_FRICTION)}")
    if dry_friction == "equivalent":
        if dry_velocity is None or not (math.isfinite(dry_velocity) and dry_velocity > 0):
            raise ParameterError(f"dry_friction = 'equivalent' needs dry_velocity > 0 [m/s] "
                                 f"(the jack speed amplitude), got {dry_velocity!r}")
        c_eq = 4.0 * j.fdj / (math.pi * dry_velocity)
        fric = (f"equivalent viscous term 4·FDJ/(π·V) = {c_eq:.4g} N·s/m (describing function "
                f"of FDJ = {j.fdj:g} N at a speed amplitude V = {dry_velocity:g} m/s)")
    else:
        c_eq = 0.0
        fric = (f"omitted (FSJ = {j.fsj:g} N, FDJ = {j.fdj:g} N have no linearisation; below "
                "the breakaway force the real jack does not move at all)")
    cv = j.cj + c_eq
    ae, be = _ehsv_parts(e)
    # states: θ, dθ/dt, xS, XJ, DXJ, hydraulic states
    hooks = m.strategy.hooks
    hyd = tuple(m.strategy.states)  # the formulation's states are the plant's hydraulic states
    n = 5 + len(hyd)
    a = np.zeros((n, n))
    b = np.zeros((n, 3))  # inputs i, fr, psr
    a[:3, :3] = ae
    b[:3, 0] = be
    a[3, 4] = 1.0
    b[4, 1] = -1.0 / j.mass
    outs = ["xs", "xj", "dxj", "p12", "qj", *hooks.LINEAR_OUTPUTS]
    c = np.zeros((len(outs), n))
    d = np.zeros((len(outs), 3))
    c[0, 2] = c[1, 3] = c[2, 4] = 1.0
    hooks.linear_rows(m, vlv, sc, op, vc, cv, a, b, c, d)
    states = ["theta", "dtheta", "xs", "xj", "dxj", *hyd]
    if sc.line.on:  # the lines' states and the chambers' pressures (the formulation's hook)
        a, b, c, d, states, outs = hooks.linear_line_rows(m, vlv, sc, op, vc, cv, a, b, c, d,
                                                          states, outs)
        hyd = (*hyd, *states[5 + len(hyd):])
    a_hyd = a[4:, 4:].copy()
    if sc.coil.on:
        a, b, c, outs, states = _with_coil(sc.coil, be, a, b, c, outs, states)
        d = np.vstack([d, np.zeros((1, 3))])
    plant = control.ss(a, b, c, d, inputs=["i", "fr", "psr"], outputs=outs, states=states,
                       name=f"{m.name}_plant")
    ga = sc.controller.ga
    ol = control.ss(a, ga * b[:, :1], c[1:2], [[0.0]], inputs=["e"], outputs=["xj"],
                    states=states, name=f"{m.name}_open_loop")
    acl = a - ga * np.outer(b[:, 0], c[1])
    bcl = np.column_stack([ga * b[:, 0], b[:, 1], b[:, 2]])
    ccl = np.vstack([c, -ga * c[1]])
    dcl = np.vstack([d, [ga, 0.0, 0.0]])
    cl = control.ss(acl, bcl, ccl, dcl, inputs=["com", "fr", "psr"], outputs=[*outs, "i"],
                    states=states, name=f"{m.name}_closed_loop")
    ehsv = ehsv_ss(e)
    ev = control.ss(ae, be.reshape(3, 1), [[0.0, 0.0, 1.0], [0.0, 0.0, vc.kq]], [[0.0], [0.0]],
                    inputs=["i"], outputs=["xs", "qj"], states=["theta", "dtheta", "xs"],
                    name=f"{m.name}_ehsv_valve")
    return LinearModel(m.name, op, vc, ehsv, ev, plant, ol, cl, fric, c_eq, hyd, a_hyd)


def _with_coil(coil, be, a, b, c, outs, states):
    """The plant with the coil's current loop between the command ``i`` and the EHSV: one state
    i_coil [A], L·di/dt = Ka·k_ref·i − (R + Ka)·i_coil (bench/coil.py with the voltage within
    ±v_max, the loop's linear range), the EHSV driven by it; an output ``i_coil``."""
    n = a.shape[0]
    a2 = np.zeros((n + 1, n + 1))
    a2[:n, :n] = a
    a2[:3, n] = be  # the EHSV sees the coil's current
    a2[n, n] = -(coil.resistance + coil.ka) / coil.inductance
    b2 = np.zeros((n + 1, b.shape[1]))
    b2[:n] = b
    b2[:3, 0] = 0.0
    b2[n, 0] = coil.ka * coil.k_ref / coil.inductance
    c2 = np.zeros((c.shape[0] + 1, n + 1))
    c2[:-1, :n] = c
    c2[-1, n] = 1.0
    return a2, b2, c2, [*outs, "i_coil"], [*states, "i_coil"]


# --------------------------------------------------------------------------------------------
# Direct computations on a frequency grid (independent of python-control's algorithms)
# --------------------------------------------------------------------------------------------


def margins_on_grid(h: np.ndarray, f: np.ndarray) -> dict[str, float]:
    """Gain and phase margins from a sampled open-loop response ``h`` at ``f`` [Hz].

    Crossovers are located by linear interpolation in log-frequency (of the magnitude in dB,
    of the unwrapped phase); the smallest margins over all crossings are returned.
    """
    f = np.asarray(f, float)
    lf = np.log10(f)
    mag = 20 * np.log10(np.abs(h))
    ph = np.degrees(_unwrap(h))
    out = {"gain_margin_db": math.inf, "phase_crossover_hz": math.nan,
           "phase_margin_deg": math.inf, "gain_crossover_hz": math.nan}
    for k in np.nonzero(np.sign(mag[:-1]) != np.sign(mag[1:]))[0]:
        t = mag[k] / (mag[k] - mag[k + 1])
        fc = 10 ** (lf[k] + t * (lf[k + 1] - lf[k]))
        pm = 180.0 + ph[k] + t * (ph[k + 1] - ph[k])
        if pm < out["phase_margin_deg"]:
            out["phase_margin_deg"], out["gain_crossover_hz"] = pm, fc
    # phase crossovers at −180° (mod 360)
    for ref in (-180.0, -540.0, 180.0):
        r = ph - ref
        for k in np.nonzero(np.sign(r[:-1]) != np.sign(r[1:]))[0]:
            t = r[k] / (r[k] - r[k + 1])
            fc = 10 ** (lf[k] + t * (lf[k + 1] - lf[k]))
            gm = -(mag[k] + t * (mag[k + 1] - mag[k]))
            if gm < out["gain_margin_db"]:
                out["gain_margin_db"], out["phase_crossover_hz"] = gm, fc
    return out


def bandwidth_on_grid(h: np.ndarray, f: np.ndarray, h0: complex) -> float:
    """First frequency [Hz] where |h| is 3 dB below |h0| (log interpolation on the grid)."""
    f = np.asarray(f, float)
    r = 20 * np.log10(np.abs(h) / abs(h0)) + 3.0
    k = np.nonzero(r < 0)[0]
    if k.size == 0:
        return math.inf
    k = int(k[0])
    if k == 0:
        return float(f[0])
    t = r[k - 1] / (r[k - 1] - r[k])
    return float(10 ** (math.log10(f[k - 1]) + t * (math.log10(f[k]) - math.log10(f[k - 1]))))


# --------------------------------------------------------------------------------------------
# Measurement on the nonlinear bench (validation)
# --------------------------------------------------------------------------------------------


def bench_response(model: str = "C5q", scenario=None, *, freqs, amplitude: float,
                   kind: str = "closed_loop", fr: float | None = None,
                   psr: float | None = None, gains: str | None = None, settle: float = 0.3,
                   dt: float = 1e-5, mass: float | None = None, ga: float | None = None
                   ) -> dict[str, Any]:
    """Small-amplitude frequency response measured on the nonlinear bench, and the same set-up
    linearised.

    The bench starts at rest at its equilibrium at XJ = 0 holding ``fr`` (so the run has no
    start-up transient of the operating point); the command is Com0 + a multisine (Schroeder
    phases, ``amplitude`` [m] per component, faded in over ``settle``/2) at ``freqs`` [Hz],
    which must be whole multiples of one base frequency f0; after ``settle`` [s] one period 1/f0
    is analysed and the
    fundamental of each component is taken from the DFT (no leakage: whole periods, no window).
    Dry friction is set to zero (it has no linearisation).

    Parameters
    ----------
    kind : {"closed_loop", "ehsv_valve"}
        ``closed_loop``: XJ/Com. ``ehsv_valve``: QJ/I at constant load pressure — the jack's mass
        is made negligible (``mass``, default 1e-3 kg) and its viscous friction zero, so that
        P12 stays at FR/AJ; the position loop only keeps the jack near its operating point.
    mass : float, optional
        Jack mass [kg] of the ``ehsv_valve`` set-up.
    ga : float, optional
        Controller gain [A/m] (default the scenario's).

    Returns
    -------
    dict
        ``f`` [Hz], ``measured`` and ``linear`` (complex responses), ``model`` (the
        :class:`LinearModel` of the same set-up), ``result`` (the bench run).
    """
    import dataclasses

    from .bench.profiles import Profile
    from .bench.run import simulate

    sc = _scenario_of(scenario)
    f = np.asarray(freqs, float)
    f0 = float(np.gcd.reduce(np.round(f * 1e6).astype(np.int64))) / 1e6
    if not np.allclose(np.round(f / f0) * f0, f, rtol=0, atol=1e-9 * f.max()):
        raise ParameterError("bench_response: freqs must be whole multiples of one frequency")
    jack: dict[str, float] = {"fsj": 0.0, "fdj": 0.0}
    if kind == "ehsv_valve":
        jack.update(mass=1e-3 if mass is None else mass, cj=0.0)
    elif kind != "closed_loop":
        raise ParameterError(f"bench_response: kind = {kind!r}: choose closed_loop or ehsv_valve")
    over: dict[str, Any] = {"jack": jack}
    if ga is not None:
        over["controller"] = {"ga": ga}
    period = 1.0 / f0
    t_end = settle + period
    over["numerics"] = {"dt": dt, "record_dt": dt, "t_end": t_end}
    sc = sc.updated(over)
    psr = float(sc.psr(0.0) if psr is None else psr)
    fr = float(sc.fr(0.0) if fr is None else fr)
    lin = linearize(model, sc, xj=0.0, fr=fr, psr=psr, gains=gains)
    k = np.arange(1, f.size + 1)
    phase = -np.pi * k * (k - 1) / f.size  # Schroeder: a low crest factor
    t = np.arange(0.0, t_end + 2 * dt, dt)
    # a raised-cosine fade-in over the first half of the settling time: the run starts exactly
    # at the operating point (the bench's initial state is the equilibrium for Com(0))
    ramp = 0.5 * settle
    env = np.where(t < ramp, 0.5 - 0.5 * np.cos(np.pi * np.minimum(t, ramp) / ramp), 1.0)
    com = lin.point.com + amplitude * env * np.sin(2 * np.pi * np.outer(t, f)
                                                   + phase).sum(axis=1)
    sc = dataclasses.replace(sc, com=Profile(t, com, "profiles.com", "m"),
                             fr=Profile.constant(fr, "profiles.fr", "N"),
                             psr=Profile.constant(psr, "profiles.psr", "Pa"))
    res = simulate(model, sc, gains=gains)
    ts = res["t"]
    n = int(round(period / dt))
    sel = slice(len(ts) - n, len(ts))
    if kind == "closed_loop":
        u, y, io = res["Com"][sel], res["XJ"][sel], ("closed_loop", "xj", "com")
    else:
        u, y, io = res["I"][sel], res["QJ"][sel], ("ehsv_valve", "qj", "i")
    bins = np.round(f * period).astype(int)
    uf = np.fft.rfft(u - u.mean())[bins]
    yf = np.fft.rfft(y - y.mean())[bins]
    return {"f": f, "measured": yf / uf, "linear": lin.response(*io, f), "model": lin,
            "result": res}
