"""Adapters to other tools' model interfaces (optional dependencies, imported on use).

* :func:`progpy_model` — the EHA bench as a NASA progpy ``PrognosticsModel`` (``pip install
  servovalve[progpy]``), ready for progpy's state estimators: its state vector holds the true
  states of the chosen valve model only, its noise defaults are physical (:data:`SENSOR_NOISE`,
  :data:`PROCESS_FRACTION`), and it can carry one fault parameter as an augmented state
  (:data:`TRACKED`), optionally with its drift rate, for online health estimation. Stepping goes
  through :meth:`servovalve.model.EHAModel.advance`, that is through the same compiled step as
  :func:`servovalve.bench.simulate` (a run of the adapter equals ``simulate``'s bit for bit).
* :func:`progpy_ukf` — progpy's ``UnscentedKalmanFilter`` configured for such a model (process
  and measurement covariances from the physical defaults, positive sigma-point weights).
* :func:`progpy_degradation_model` — the drift of the tracked parameter alone (value and rate),
  for progpy's predictors: the time until the parameter reaches a threshold.

See docs/health.md for the method, the defaults and what they give.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .bench import layout as LY
from .bench.scenario import Scenario
from .model import EHAModel
from .params import ParameterError

__all__ = ["progpy_model", "progpy_ukf", "progpy_degradation_model", "estimator_states",
           "estimator_outputs", "SENSOR_NOISE", "PROCESS_FRACTION", "TRACKED"]

#: Default sensor noise, one standard deviation per sample, in SI units: a jack position
#: transducer (LVDT) of 5 µm, a spool LVDT of 1 µm, a speed derived from position of 1 mm/s,
#: pressure transducers of 0.05 MPa (0.25 % of a 20 MPa range).
SENSOR_NOISE: dict[str, float] = {"xj": 5e-6, "dxj": 1e-3, "xs": 1e-6, "p12": 5e4, "p1": 5e4,
                                  "p2": 5e4}

#: Default process-noise intensity of each physical state, as a fraction of the state's range
#: per square root of a second: a state with range R random-walks by f·R·sqrt(dt) (one standard
#: deviation) in a step dt. It stands for what the discrete model misses, mostly its coarse
#: monitor step: the fractions are the one-step error of a 1-ms C5q step against a 10-µs
#: reference on a smooth duty cycle (sine command, varying load), rounded up, except for the
#: jack: XJ is the integral of DXJ, so its model error enters through DXJ's noise, and XJ's own
#: noise is kept small (a leak shows as a position offset of tens of µm, which a loose XJ random
#: walk would absorb instead: with 10 times more the leakage estimate was off by 30 %). See
#: docs/health.md. Ranges: theta 1, theta_dot w_tm, xs xs_max, xj xj_max, dxj the no-load speed
#: at full opening, pressures PSR_nom, void volumes V0.
PROCESS_FRACTION: dict[str, float] = {"theta": 0.05, "theta_dot": 0.03, "xs": 0.02,
                                      "xj": 2e-4, "dxj": 0.03, "p12": 0.1, "p1": 0.1,
                                      "p2": 0.1, "void1": 0.01, "void2": 0.01,
                                      "current": 0.01,
                                      # the lines' node pressures as the ports', their flows as
                                      # the jack speed's
                                      **{n: 0.1 if n[2] == "p" else 0.03
                                         for n in LY.LINE_STATES}}



def _slots(model) -> tuple[tuple[str, str], ...]:
    """(state name, kernel slot) of the formulation's states (its ``PROGPY_SLOTS`` hook)."""
    return tuple(model.strategy.hooks.PROGPY_SLOTS)

_MECH = (("theta", "theta"), ("theta_dot", "theta_dot"), ("xs", "xs"), ("xj", "xj"),
         ("dxj", "dxj"))


@dataclass(frozen=True)
class Tracked:
    """A fault parameter that an estimator can carry as an augmented state.

    Attributes
    ----------
    name : str
        State name (e.g. ``leak_coeff``).
    fault : str
        The fault mode of :mod:`servovalve.faults` it measures.
    unit : str
        Unit of the state.
    description : str
        What it is, and how the fault value maps to it.
    compressible_only : bool
        Only models with hydraulic capacity (C5q, HF, SQ) have it.
    """

    name: str
    fault: str
    unit: str
    description: str
    compressible_only: bool = False

    def nominal(self, prm: np.ndarray) -> float:
        """Value in the packed parameters ``prm`` (the scenario's, i.e. healthy, value)."""
        I = LY.I
        if self.name == "leak_coeff":  # HF's own leak; the simplified models' CLk otherwise
            return float(prm[I.hclk] if int(prm[I.kind]) in (2, 3) else prm[I.clk])
        if self.name == "tm_gain":
            return float(prm[I.k_tm] * prm[I.imax])
        return 1.0  # the factors are relative to the scenario

    def scale(self, prm: np.ndarray) -> float:
        """Size of a severe fault in this state's unit (the faults table's healthy → severe)."""
        from .faults import get_fault

        f = get_fault(self.fault)
        s = abs(f.severe - f.healthy)
        return s * self.nominal(prm) if self.name == "tm_gain" else s

    def apply(self, prm: np.ndarray, base: np.ndarray, value: float) -> None:
        """Write ``value`` into ``prm`` (a copy of ``base``). Values outside the physical range
        (a negative leak, friction or gain; a bulk modulus below 1 % of nominal) are clamped for
        the physics only — a sigma point or particle may stray there, the state keeps its value.
        A leak coefficient may be negative down to -GQ/(2 GP) (less leakage than the scenario
        assumes; the valve's flow-pressure coefficient stays positive).
        """
        I = LY.I
        if self.name == "leak_coeff":
            # down to half the valve's own null flow-pressure coefficient GQ/GP: a leak below
            # nominal is "less leakage than assumed", still well posed (Kc > 0)
            v = max(value, -0.5 * base[I.gq] / base[I.gp])
            prm[I.clk] = v
            prm[I.hclk] = v  # the HF leak and the simplified CLk are the same physical leak
        elif self.name == "beta_factor":
            prm[I.beta] = base[I.beta] * max(value, 0.01)
        elif self.name == "friction_factor":
            f = max(value, 0.0)
            prm[I.fsj] = base[I.fsj] * f
            prm[I.fdj] = base[I.fdj] * f
        elif self.name == "tm_gain":
            prm[I.k_tm] = max(value, 0.0) / base[I.imax]

    def to_fault(self, prm: np.ndarray, value: float) -> float:
        """Fault value (the unit of :mod:`servovalve.faults`) of state value ``value``."""
        if self.name == "leak_coeff":
            return value - self.nominal(prm)
        if self.name == "beta_factor":
            return 1.0 - value
        if self.name == "friction_factor":
            return value
        return 1.0 - value / self.nominal(prm)

    def from_fault(self, prm: np.ndarray, value: float) -> float:
        """State value for fault value ``value`` (the unit of :mod:`servovalve.faults`)."""
        if self.name == "leak_coeff":
            return self.nominal(prm) + value
        if self.name == "beta_factor":
            return 1.0 - value
        if self.name == "friction_factor":
            return value
        return self.nominal(prm) * (1.0 - value)


#: Fault parameters an estimator can track, by state name.
TRACKED: dict[str, Tracked] = {t.name: t for t in (
    Tracked("leak_coeff", "leakage", "m^3/(s Pa)",
            "port-to-port leakage coefficient CLk (scenario value + fault.leakage)"),
    Tracked("beta_factor", "air_entrainment", "-",
            "effective bulk modulus over the scenario's, 1 - fault.air_entrainment", True),
    Tracked("friction_factor", "friction", "-",
            "factor on the jack's static and dynamic dry friction, fault.friction"),
    Tracked("tm_gain", "demagnetisation", "-",
            "torque-motor gain factor ehsv.tm_gain, nominal·(1 - fault.demagnetisation)"),
)}


def _tracked(track: str | None) -> Tracked | None:
    if track is None:
        return None
    key = str(track).strip().lower()
    for t in TRACKED.values():
        if key in (t.name, t.fault):
            return t
    raise ParameterError(f"track = {track!r}: choose one of "
                         + ", ".join(f"{t.name} (fault {t.fault})" for t in TRACKED.values()))


def estimator_states(model: str = "C5q", scenario: Scenario | None = None) -> tuple[str, ...]:
    """True states of ``model`` on the bench, in the order of :func:`progpy_model`.

    The torque motor (``theta`` [-], ``theta_dot`` [1/s]), the spool ``xs`` [m], the jack
    ``xj`` [m] and ``dxj`` [m/s], and the formulation's own states: C5q ``p12`` [Pa]; HF and SQ
    ``p1``, ``p2`` [Pa] and, with ``numerics.cavitation_void``, the void volumes ``void1``,
    ``void2`` [m^3]; the incompressible models (linear, A, C1–C5) none (their P12 is algebraic);
    with the torque-motor coil on (``coil.on``), its ``current`` [A], which then has a memory;
    with lines between valve and jack (``line.l1``, ``line.l2``), their node pressures [Pa] and
    segment flows [m^3/s] (``l1p1`` .. ``l2q5``, :data:`servovalve.bench.layout.LINE_STATES`).
    """
    from .bench.scenario import default_scenario
    from .valves.registry import get_model

    m = get_model(model)
    sc = scenario or default_scenario()
    slots = _slots(m)
    if not sc.numerics.cavitation_void:
        slots = tuple(s for s in slots if not s[0].startswith("void"))
    coil = ("current",) if sc.coil.on else ()
    # the lines between valve and jack: their node pressures and segment flows (bench.layout)
    line = LY.LINE_STATES if sc.line.on else ()
    return tuple(n for n, _ in _MECH) + tuple(n for n, _ in slots) + coil + line


def estimator_outputs(model: str = "C5q") -> tuple[str, ...]:
    """Outputs a state of ``model`` determines: ``xj``, ``dxj``, ``xs`` and the pressures that
    are states (C5q ``p12``; HF and SQ ``p1``, ``p2`` and ``p12 = p1 - p2``)."""
    from .valves.registry import get_model

    return ("xj", "dxj", "xs") + tuple(get_model(model).strategy.hooks.PROGPY_OUTPUTS)


def _state_range(name: str, eha: EHAModel) -> float:
    """Physical range of a state [its unit], the scale of its default process noise."""
    sc = eha.scenario
    if name == "theta":
        return 1.0  # normalised flapper angle: O(1) at full spool speed
    if name == "theta_dot":
        return sc.ehsv.w_tm
    if name == "xs":
        return sc.ehsv.xs_max
    if name == "xj":
        return sc.jack.xj_max
    if name == "dxj":  # no-load speed at full opening
        return eha.valve.gains.gq * sc.ehsv.xs_max / sc.jack.a1
    if name in ("p12", "p1", "p2"):
        return sc.supply.psr_nom
    if name in ("void1", "void2"):
        return sc.jack.v0
    if name == "current":  # the coil's (coil.on): up to the rated current
        return sc.ehsv.imax
    if name in LY.LINE_STATES:  # a line's node pressure, or its flow (the no-load flow)
        return sc.supply.psr_nom if name[2] == "p" else eha.valve.gains.gq * sc.ehsv.xs_max
    raise KeyError(name)  # pragma: no cover - names come from estimator_states


def progpy_model(model: str = "C5q", scenario: Scenario | None = None, *,
                 track: str | None = None, drift: bool = False,
                 threshold: float | None = None, drift_time: float = 3.6e5,
                 outputs: Any = None, intensity: Mapping[str, float] | None = None,
                 sensor_noise: Mapping[str, float] | None = None, noisy: bool = False,
                 **params: Any):
    """A progpy ``PrognosticsModel`` of the EHA with valve ``model``, ready for estimators.

    Parameters
    ----------
    model : str
        Valve model name (registry, case-insensitive).
    scenario : Scenario, optional
        Parameters of the bench (default: the paper's); its profiles are not used — progpy
        supplies the inputs ``com`` [m], ``fr`` [N], ``psr`` [Pa] through its loading function.
        Its ``numerics.dt`` is the solver step: the ``dt`` of ``next_state`` must be a whole
        multiple of it (within 0.1 % of a step, so progpy's float-accumulated times are fine);
        the bench is stable at monitor steps up to 1e-3 s (docs/bench.md).
    track : str, optional
        A fault parameter carried as an augmented state: a :data:`TRACKED` name (``leak_coeff``,
        ``beta_factor``, ``friction_factor``, ``tm_gain``) or its fault name (``leakage``,
        ``air_entrainment``, ``friction``, ``demagnetisation``). It is constant in the physics
        (a random walk in an estimator, through its process noise); its initial value is the
        scenario's (healthy) value unless ``x0`` sets it.
    drift : bool
        Also carry the tracked parameter's rate ``<name>_rate`` [unit/s]: the parameter then
        grows by rate·dt per step (a constant-drift degradation model, the rate a random walk).
    threshold : float, optional
        A limit of the tracked parameter: adds the event ``<name>_limit`` (``event_state`` 1
        healthy, 0 at the limit; ``threshold_met`` once reached).
    drift_time : float
        Time scale of the degradation [s]: the time in which a fault may grow from healthy to
        severe (default 100 h). It sets the tracked parameter's process noise (below) and the
        prior of its rate (:func:`progpy_ukf`).
    outputs : sequence of str, optional
        The measured outputs (what an estimator's ``z`` holds); default every output a state
        determines (:func:`estimator_outputs`).
    intensity : mapping, optional
        Process-noise intensity per state [unit/sqrt(s)], overriding the defaults
        (:data:`PROCESS_FRACTION` of each state's range; for the tracked parameter, with S the
        fault's severe size and T = ``drift_time``, S/sqrt(T) without ``drift`` (the random walk
        covers S in T), 0.1·S/sqrt(T) with it, and 0.1·S/T^1.5 for the rate (within T the rate
        may change by a tenth of S/T, the rate that reaches S in T)).
    sensor_noise : mapping, optional
        Sensor standard deviation per output [its unit], overriding :data:`SENSOR_NOISE`.
    noisy : bool
        Set progpy's own ``process_noise`` and ``measurement_noise`` parameters to these
        physical values, so that progpy's ``simulate_to`` makes noisy synthetic data (progpy
        adds dt·N(0, σ) per step, so σ = intensity/sqrt(dt) at the solver step). Default: both
        0, and ``simulate_to`` is the deterministic bench. Estimators take the physical values
        from ``covariances`` (:func:`progpy_ukf` does), whichever is chosen.
    **params
        progpy parameters. ``x0``: the initial state ``initialize`` returns (a dict keyed by
        state name; states left out take the rest equilibrium for the inputs ``u``, with the
        tracked parameter's value from ``x0`` if it gives one: that value must then lie in the
        fault's range).

    Returns
    -------
    progpy.PrognosticsModel
        With attributes ``eha`` (the :class:`~servovalve.model.EHAModel`), ``tracked`` (the
        :class:`Tracked` or None), ``intensity`` and ``sensor_noise`` (dicts), ``threshold``,
        ``drift_time``, and method ``covariances(dt)`` -> (Q, R), the process-noise covariance
        of one step ``dt`` and the measurement covariance, in the order of ``states`` and
        ``outputs``.

    Notes
    -----
    The regulated flow QJ, the current and the P12 of the incompressible models are not outputs:
    they depend on the inputs (the current also on the previous position sample, which the
    digital controller holds), while progpy's ``output(x)`` sees the state only. They are in
    :func:`servovalve.bench.simulate`'s result and :meth:`EHAModel.next_state`'s state.

    Raises
    ------
    ParameterError
        If progpy is not installed; ``x0`` names an unknown state or a non-finite value; an
        unknown output, tracked parameter, or one the model does not have.

    Examples
    --------
    >>> from servovalve.progpy_adapter import progpy_model
    >>> m = progpy_model("C5q", track="leak_coeff")    # leakage as an estimated state
    >>> u = m.InputContainer({"com": 0.01, "fr": 0.0, "psr": 20e6})
    >>> x = m.next_state(m.initialize(u), u, 1e-3)
    >>> m.output(x)["xj"]
    """
    try:
        from progpy import PrognosticsModel
    except ImportError:  # pragma: no cover - depends on the environment
        raise ParameterError("progpy is not installed: pip install 'servovalve[progpy]'") from None

    eha = EHAModel(model, scenario)
    vm = eha.model
    tr = _tracked(track)
    if tr is not None and tr.compressible_only and not vm.has_capacity:
        from .valves.registry import MODELS

        comp = ", ".join(m.name for m in MODELS.values() if m.has_capacity)
        raise ParameterError(f"track = {tr.name}: model {vm.name} has no bulk modulus (an "
                             f"incompressible model); use one of {comp}")
    if (drift or threshold is not None) and tr is None:
        raise ParameterError("drift and threshold need a tracked parameter (track = ...)")
    phys = estimator_states(vm.name, eha.scenario)
    slot_of = dict(_MECH + _slots(vm) + (("current", "current"),)
                   + tuple((n, n) for n in LY.LINE_STATES))
    idx = np.array([LY.STATES.index(slot_of[n]) for n in phys])
    aug = () if tr is None else ((tr.name,) + ((f"{tr.name}_rate",) if drift else ()))
    states = list(phys + aug)
    avail = estimator_outputs(vm.name)
    outs = list(avail if outputs is None else outputs)
    bad = sorted(set(outs) - set(avail))
    if bad or not outs:
        raise ParameterError(f"outputs: {', '.join(bad) or 'none given'}; model {vm.name} "
                             f"has {', '.join(avail)} (qj and current are not functions of the "
                             "state)")
    base = eha.packed()
    nominal = None if tr is None else tr.nominal(base)
    if threshold is not None and (not math.isfinite(threshold) or threshold == nominal):
        raise ParameterError(f"threshold = {threshold!r} {tr.unit} must be finite and differ "
                             f"from the healthy {tr.name} = {nominal:g} {tr.unit}")

    # process-noise intensities [unit/sqrt(s)]
    q = {n: PROCESS_FRACTION[n] * _state_range(n, eha) for n in phys}
    if tr is not None:
        if not drift_time > 0:
            raise ParameterError(f"drift_time = {drift_time!r} s must be > 0")
        s, big_t = tr.scale(base), float(drift_time)
        q[tr.name] = s / math.sqrt(big_t) * (0.1 if drift else 1.0)
        if drift:
            q[f"{tr.name}_rate"] = 0.1 * s / big_t ** 1.5
    for k, v in (intensity or {}).items():
        if k not in q:
            raise ParameterError(f"intensity: unknown state {k!r}; states are "
                                 f"{', '.join(states)}")
        q[k] = float(v)
    sens = {o: SENSOR_NOISE[o] for o in outs}
    for k, v in (sensor_noise or {}).items():
        if k not in sens:
            raise ParameterError(f"sensor_noise: {k!r} is not an output; outputs are "
                                 f"{', '.join(outs)}")
        sens[k] = float(v)
    h = eha.dt
    n_phys = len(phys)
    # output i reads state column o_idx[i] (minus o_sub[i] for p12 = p1 - p2)
    o_idx = np.array([states.index("p1") if o == "p12" and "p1" in states else states.index(o)
                      for o in outs])
    o_sub = np.array([states.index("p2") if o == "p12" and "p1" in states else -1
                      for o in outs])
    events = [f"{tr.name}_limit"] if threshold is not None else []
    rising = threshold is not None and threshold > nominal
    k_par = n_phys  # column of the tracked parameter

    class ServovalveEHA(PrognosticsModel):
        """EHA position-control bench (servovalve), one valve model."""

        default_parameters = {
            "x0": None,
            "process_noise": {k: (v / math.sqrt(h) if noisy else 0.0) for k, v in q.items()},
            "measurement_noise": {o: (v if noisy else 0.0) for o, v in sens.items()},
        }

        def initialize(self, u=None, z=None):
            given = self.parameters["x0"]
            given = {} if given is None else _checked_x0(given, states)
            ui = dict(u.items()) if u is not None else None
            if tr is not None and given.get(tr.name, nominal) != nominal:
                # the rest equilibrium depends on the parameter (C5q's P12 at rest on CLk):
                # take it from the scenario with that fault, validated like any scenario
                from .faults import apply_faults

                sc = apply_faults(eha.scenario, {tr.fault: tr.to_fault(base, given[tr.name])},
                                  model=vm.name)
                r = EHAModel(vm.name, sc).initialize(ui)
            else:
                r = eha.initialize(ui)
            x = {n: r[slot_of[n]] for n in phys}
            if tr is not None:
                x[tr.name] = nominal
                if drift:
                    x[f"{tr.name}_rate"] = 0.0
            x.update(given)
            return self.StateContainer(x)

        def next_state(self, x, u, dt):
            n = _steps(dt, h)
            xv = _column(x, states)
            if n == 0:  # a rounding residue of progpy's accumulated time: no step to take
                return self.StateContainer(xv.copy())
            st = np.zeros(LY.N_STATE)
            st[idx] = xv[:n_phys]
            prm = None
            out = np.empty(len(states))
            if tr is not None:
                prm = base.copy()
                tr.apply(prm, base, float(xv[k_par]))
                out[n_phys:] = xv[n_phys:]
                if drift:
                    out[k_par] += xv[k_par + 1] * dt
            eha.advance(st, (float(u["com"]), float(u["fr"]), float(u["psr"])), n, prm)
            out[:n_phys] = st[idx]
            return self.StateContainer(out)

        def output(self, x):
            xv = _column(x, states)
            z = xv[o_idx] - np.where(o_sub >= 0, xv[np.maximum(o_sub, 0)], 0.0)
            return self.OutputContainer(z)

        def event_state(self, x):
            if not events:
                return {}
            p = float(_column(x, states)[k_par])
            return {events[0]: min(1.0, max(0.0, (threshold - p) / (threshold - nominal)))}

        def threshold_met(self, x):
            if not events:
                return {}
            p = float(_column(x, states)[k_par])
            return {events[0]: bool(p >= threshold if rising else p <= threshold)}

        def covariances(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
            """(Q, R): process-noise covariance of one step ``dt`` [s] (diagonal, intensity²·dt)
            and measurement covariance (diagonal, sensor std²), ordered as states, outputs."""
            qq = np.diag([self.intensity[k] ** 2 * dt for k in self.states])
            return qq, np.diag([self.sensor_noise[o] ** 2 for o in self.outputs])

    ServovalveEHA.inputs = list(EHAModel.inputs)
    ServovalveEHA.states = states
    ServovalveEHA.outputs = outs
    ServovalveEHA.events = events
    ServovalveEHA.__name__ = f"ServovalveEHA_{vm.name}"
    if params.get("x0") is not None:
        _checked_x0(params["x0"], states)  # a bad x0 fails here, not at the first initialize
    m = ServovalveEHA(**params)
    m.eha = eha  # the underlying stepper (parameters, dt)
    m.tracked = tr
    m.intensity = q
    m.sensor_noise = sens
    m.threshold = threshold
    m.drift_time = float(drift_time)
    return m


def _steps(dt: float, h: float) -> int:
    n = int(round(dt / h))
    if n < 0 or abs(n * h - dt) > 1e-3 * h:
        raise ParameterError(f"dt = {dt!r} s must be a whole multiple of the solver step "
                             f"numerics.dt = {h:g} s")
    return n


def _column(x: Any, states: list[str]) -> np.ndarray:
    """State values as a 1-D array in ``states`` order (a progpy container or a dict)."""
    mat = getattr(x, "matrix", None)
    if mat is not None and mat.shape[0] == len(states) and getattr(x, "keys", None) and \
            list(x.keys()) == states:
        return np.asarray(mat[:, 0], dtype=float)
    return np.array([float(x[k]) for k in states])


def _checked_x0(x0: Any, states: list[str] | tuple[str, ...]) -> dict[str, float]:
    """``x0`` as a dict of finite floats keyed by known state names."""
    try:
        items = dict(x0.items())
    except AttributeError:
        raise ParameterError(f"x0 must be a dict of states, got {type(x0).__name__}") from None
    unknown = sorted(set(items) - set(states))
    if unknown:
        raise ParameterError(f"x0: unknown state(s) {', '.join(unknown)}; states are "
                             f"{', '.join(states)}")
    out = {}
    for k, v in items.items():
        try:
            out[k] = float(v)
        except (TypeError, ValueError):
            raise ParameterError(f"x0: {k} = {v!r} must be a number") from None
        if not math.isfinite(out[k]):
            raise ParameterError(f"x0: {k} = {v!r} must be finite")
    return out


def progpy_ukf(m, x0=None, *, P0: Mapping[str, float] | None = None, dt: float | None = None,
               t0: float = 0.0):
    """progpy's ``UnscentedKalmanFilter`` for a :func:`progpy_model`, configured physically.

    Parameters
    ----------
    m : progpy model from :func:`progpy_model`
    x0 : dict, optional
        Initial mean (default ``m.initialize()``).
    P0 : mapping, optional
        Initial standard deviation per state [its unit]; default: the process noise of 0.1 s for
        the physical states (the bench starts at a known rest), the fault's severe size for the
        tracked parameter (a prior that spans healthy to severe) and that size per
        ``m.drift_time`` for its rate.
    dt : float, optional
        Interval between ``estimate`` calls [s] (default the solver step; a whole multiple of
        it): Q is the process noise of one such interval, and each ``estimate`` predicts over
        the time since the last one in one step (progpy's ``dt`` stays unlimited, so float
        round-off in accumulated times cannot make it step past the measurement time).
    t0 : float
        Time of ``x0`` [s] (progpy's default -1e-10 would make the first step off the grid).

    Returns
    -------
    progpy.state_estimators.UnscentedKalmanFilter
        With Q, R from ``m.covariances(dt)`` and Merwe sigma points alpha = 1, beta = 2,
        kappa = 0: every weight is ≥ 0, so the predicted covariance stays positive definite
        (progpy's default kappa = -1 gives the centre point a negative weight).
    """
    from progpy.state_estimators import UnscentedKalmanFilter
    from progpy.uncertain_data import MultivariateNormalDist

    h = dt or m.eha.dt
    Q, R = m.covariances(h)
    sd = {k: m.intensity[k] * math.sqrt(0.1) for k in m.states}
    if m.tracked is not None:
        s = m.tracked.scale(m.eha.packed())
        sd[m.tracked.name] = s
        if f"{m.tracked.name}_rate" in sd:
            sd[f"{m.tracked.name}_rate"] = s / m.drift_time
    for k, v in (P0 or {}).items():
        if k not in sd:
            raise ParameterError(f"P0: unknown state {k!r}")
        sd[k] = float(v)
    mean = dict((x0 if x0 is not None else m.initialize()).items())
    dist = MultivariateNormalDist(m.states, [mean[k] for k in m.states],
                                  np.diag([sd[k] ** 2 for k in m.states]))
    return UnscentedKalmanFilter(m, dist, Q=Q, R=R, t0=t0, alpha=1.0, beta=2.0, kappa=0.0)


def progpy_degradation_model(m, threshold: float | None = None, **params: Any):
    """The drift of ``m``'s tracked parameter alone, as a progpy model, for its predictors.

    States ``<name>`` and ``<name>_rate`` (the parameter grows at a constant rate whose
    uncertainty is a random walk with ``m``'s intensity); output ``<name>``; event
    ``<name>_limit`` at ``threshold`` (default ``m.threshold``). Fast dynamics do not change the
    parameter, so predicting its future needs only this model, at a step of seconds instead of
    the bench's milliseconds. Its method ``covariance(dt)`` gives the predictor's ``Q``.

    >>> deg = progpy_degradation_model(m)                               # doctest: +SKIP
    >>> pred = UnscentedTransformPredictor(deg, Q=deg.covariance(0.01), alpha=1.0, beta=2.0,
    ...                                    kappa=0.0)
    >>> pred.predict(state, lambda t, x=None: {}, dt=0.01).time_of_event
    """
    from progpy import PrognosticsModel

    tr = m.tracked
    if tr is None or f"{tr.name}_rate" not in m.states:
        raise ParameterError("progpy_degradation_model needs a model with track=... and "
                             "drift=True")
    thr = m.threshold if threshold is None else float(threshold)
    if thr is None:
        raise ParameterError("progpy_degradation_model: give a threshold")
    nominal = tr.nominal(m.eha.packed())
    rising = thr > nominal
    name, rate = tr.name, f"{tr.name}_rate"
    ev = f"{name}_limit"

    class Degradation(PrognosticsModel):
        """Constant-rate drift of one fault parameter."""

        inputs: list[str] = []
        states = [name, rate]
        outputs = [name]
        events = [ev]
        default_parameters = {"x0": {name: nominal, rate: 0.0},
                              "process_noise": {name: 0.0, rate: 0.0},
                              "measurement_noise": {name: 0.0}}

        def next_state(self, x, u, dt):
            return self.StateContainer({name: x[name] + x[rate] * dt, rate: x[rate]})

        def output(self, x):
            return self.OutputContainer({name: x[name]})

        def event_state(self, x):
            return {ev: min(1.0, max(0.0, (thr - x[name]) / (thr - nominal)))}

        def threshold_met(self, x):
            return {ev: bool(x[name] >= thr if rising else x[name] <= thr)}

        def covariance(self, dt: float) -> np.ndarray:
            """Process-noise covariance of one prediction step ``dt`` [s] (the tracking model's
            intensities of the parameter and its rate): pass it as ``Q`` to progpy's
            ``UnscentedTransformPredictor`` (its default, 1e-8 per step, is in no unit of
            ours)."""
            return np.diag([q[name] ** 2 * dt, q[rate] ** 2 * dt])

    q = {name: m.intensity[name], rate: m.intensity[rate]}
    Degradation.__name__ = f"Degradation_{name}"
    return Degradation(**params)
