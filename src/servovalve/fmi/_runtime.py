"""What runs inside an exported FMU (imported by the FMU's entry script, on the target machine).

The FMU's entry script (written by :func:`servovalve.fmi.export_fmu`) defines one class that
mixes :class:`SlaveMixin` into pythonfmu's ``Fmi2Slave``. At instantiation it reads
``resources/servovalve_fmu.json`` (model, component, the full scenario) and builds a
:class:`BenchRuntime` or a :class:`ValveRuntime`, which hold the physics; the mixin only maps
FMI calls onto them. Every communication step is one call into compiled code: the bench's
:meth:`servovalve.model.EHAModel.next_state` (the bench kernel advances all the solver steps of
the communication step in one call), the bench's EHSV step
(:func:`~servovalve.bench.ehsv.spool_held`), the compiled valve laws. Python runs once per
communication step, never per solver step.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

from ..params import ParameterError
from ._vars import Var, bench_variables, check_inputs, input_limits, valve_variables

__all__ = ["CONFIG", "BenchRuntime", "ValveRuntime", "make_runtime", "SlaveMixin",
           "comm_steps"]

CONFIG = "servovalve_fmu.json"
FORMAT = 1

#: namespaces of the FMU entry scripts loaded in this process, one reference per run of the
#: script (see the entry script: it balances a reference that pythonfmu's wrapper releases)
KEEP_ALIVE: list[dict] = []


def comm_steps(h: float, dt: float) -> int:
    """Solver steps in a communication step ``h`` [s]; a clear error unless a whole multiple."""
    n = int(round(h / dt)) if math.isfinite(h) and h > 0 else 0
    if n < 1 or abs(n * dt - h) > 1e-9 * h:
        raise ParameterError(
            f"communication step {h!r} s is not a whole multiple of the solver step "
            f"numerics.dt = {dt:g} s: use a communication step of k x {dt:g} s (k = 1, 2, ...), "
            "or change the FMU parameter numerics.dt")
    return n


class _Runtime:
    """Parameters as set by the importer on top of the scenario the FMU was built from."""

    def __init__(self, cfg: dict[str, Any]) -> None:
        from ..bench.scenario import Scenario
        from ..valves.registry import get_model

        self.model = get_model(cfg["model"])
        # the exported scenario is where the FMU starts, not values the importer wrote: a named
        # fluid switched on through FMI derives fluid.rho, fluid.mu and fluid.beta (a value the
        # importer also writes is over-determined and refused)
        self.base = dataclasses.replace(Scenario.from_dict(cfg["scenario"]), provenance={})
        self.user: dict[str, Any] = {}
        self.dirty = False
        #: refused parameter values by name, a failed initialization: the next step fails
        self.refused: dict[str, str] = {}
        self.pending_error: str | None = None
        self.t = 0.0
        self.build()
        self.variables: list[tuple[Var, Any]] = self._variables(self.sc)
        self.params = {v.name: v for v, _ in self.variables if v.causality == "parameter"}
        self.u = {v.name: x for v, x in self.variables if v.causality == "input"}
        self.units = {v.name: v.unit for v, x in self.variables if v.causality != "parameter"}
        #: why the outputs read last are NaN (a bad input), for the FMU's log; None if they are not
        self.output_error: str | None = None

    def check_inputs(self, names: Any = None) -> None:
        """Every input (or those of ``names``) finite and within its physical range."""
        check_inputs(self.limits(), self.u, self.units, names)

    def check_outputs(self, out: dict[str, float]) -> None:
        """An output that is not finite is an error, never a result."""
        bad = {k: v for k, v in out.items() if k in self.units and not math.isfinite(v)}
        if bad:
            inputs = ", ".join(f"{k} = {v!r} {self.units[k]}" for k, v in self.u.items())
            raise ParameterError(
                "output " + ", ".join(f"{k} = {v!r} {self.units[k]}" for k, v in bad.items())
                + f" is not finite at inputs {inputs}")

    # ---- parameters ------------------------------------------------------------------------
    def scenario(self):
        """The scenario with every parameter the importer changed."""
        over: dict[str, dict[str, Any]] = {}
        for name, v in self.user.items():
            sec, key = name.split(".")
            over.setdefault(sec, {})[key] = v
        return self.base.updated(over) if over else self.base

    def _effective(self) -> dict[str, Any]:
        return {v.name: x for v, x in self._variables(self.sc) if v.causality == "parameter"}

    def get_param(self, name: str) -> Any:
        return self.values[name]

    def set_param(self, name: str, value: Any) -> None:
        """Set a parameter; out of its range is an error at once, the consistency of the whole
        set is checked at the next step (or at the end of initialization)."""
        var = self.params[name]
        if var.kind == "boolean":
            value = bool(value)
        else:
            value = float(value)
            if not (math.isfinite(value) and var.bounds.contains(value)):
                raise ParameterError(f"{name} = {value!r} {var.unit} is out of range "
                                     f"{var.bounds} {var.unit}")
        if value == self.values[name]:
            return  # an importer writing back the start value changes nothing (no override)
        self.user[name] = value
        self.values[name] = value
        self.dirty = True

    def set_input(self, name: str, value: float) -> None:
        self.u[name] = float(value)
        self.on_input()

    def on_input(self) -> None:
        pass

    def rebuild(self) -> None:
        """Apply the parameters changed since the last step (the state is kept)."""
        self.build()
        self.dirty = False

    def check_continuity(self, t: float) -> None:
        """``t`` must be where the previous step ended (no state save/restore)."""
        if abs(t - self.t) > 1e-6 * self.dt + 1e-12 * abs(t):
            raise ParameterError(f"doStep at t = {t!r} s, but the FMU is at t = {self.t!r} s: "
                                 "communication points must follow each other (no state "
                                 "restore is supported)")

    def check_time(self, t: float, h: float) -> int:
        """Continuity, then the number of solver steps in ``h``."""
        self.check_continuity(t)
        return comm_steps(h, self.dt)


class BenchRuntime(_Runtime):
    """The EHA bench (controller, EHSV, valve model, jack) stepped by the importer."""

    def build(self) -> None:
        from ..model import EHAModel

        sc = self.scenario()
        prev = getattr(self, "sc", None)
        if getattr(self, "started", False) and prev is not None and sc.line.on != prev.line.on:
            self._refuse_line_switch(sc)
        self.eha = EHAModel(self.model.name, sc)
        self.sc = sc
        self.dt = sc.numerics.dt
        self.values = self._effective()
        if not hasattr(self, "x"):
            self.x = self.eha.initialize({"com": sc.com(0.0), "fr": sc.fr(0.0),
                                          "psr": sc.psr(0.0)})

    def _variables(self, sc) -> list[tuple[Var, Any]]:
        return bench_variables(sc, self.model, self.eha.valve)

    def _refuse_line_switch(self, sc) -> None:
        """Lines switched on or off after initialization: their node states would start empty
        (or be dropped) in the middle of a run, a jump no physical line makes."""
        names = [n for n in ("line.l1", "line.l2") if n in self.user] or ["line.l1", "line.l2"]
        var = self.params[names[0]]
        said = ", ".join(f"{n} = {getattr(sc.line, n.split('.')[1])!r} {var.unit}"
                         for n in names)
        raise ParameterError(
            f"{said} (range {var.bounds} {var.unit}) switches the lines between valve and jack "
            f"{'on' if sc.line.on else 'off'} after initialization: their states cannot start "
            "in the middle of a run; set line.l1 and line.l2 before exitInitializationMode "
            "(a change of length while the lines are on is accepted)")

    def limits(self) -> dict[str, tuple[float, float, str]]:
        return input_limits("bench", self.model, self.sc, self.eha.valve, self.u)

    def output(self, name: str) -> float:
        return self.x[name]

    def initialize(self, t0: float) -> None:
        self.pending_error = None
        if self.dirty:
            self.rebuild()
        self.check_inputs()  # the state at rest is computed from them
        x = self.eha.initialize(self.u)
        self.check_outputs(x)
        self.x = x
        self.t = t0
        self.started = True

    def step(self, t: float, h: float) -> None:
        if self.dirty:
            self.rebuild()
        self.check_time(t, h)
        self.check_inputs()
        # inputs held over the communication step (zero-order hold, FMI co-simulation); the
        # kernel advances all its solver steps in this one call
        x = self.eha.next_state(self.x, self.u, dt=h)
        self.check_outputs(x)  # the state stays where it was if the step fails
        self.x = x
        self.t = t + h


class ValveRuntime(_Runtime):
    """The valve alone: steady valve law, with or without the EHSV in front of it."""

    def __init__(self, cfg: dict[str, Any]) -> None:
        self.valve_input = cfg.get("valve_input", "spool")
        self.ehsv = [0.0, 0.0, 0.0]
        self._out: dict[str, float] | None = None
        super().__init__(cfg)

    def build(self) -> None:
        import numpy as np

        from ..bench.run import run_valve

        sc = self.scenario()
        valve = run_valve(self.model, sc)
        self.sc, self.valve = sc, valve
        self.dt = sc.numerics.dt
        # the formulation's valve law: (xs, inputs) -> its VALVE_FMU_OUTPUTS
        self.law = self.model.strategy.hooks.valve_fmu_law(self.model, valve)
        if self.valve_input == "current":
            from ..bench.ehsv import EHSV_STATES, ehsv_packed

            # the bench's EHSV step (bench.ehsv.spool_held), its whole table included
            self.ehsv_packed = ehsv_packed(sc.ehsv, self.dt)
            self.ehsv_state = np.zeros(len(EHSV_STATES))
            # the coil's current (bench.coil): the EHSV sees it instead of the input when on
            self.coil_i = getattr(self, "coil_i", 0.0)
        self.values = self._effective()
        self._out = None

    def _variables(self, sc) -> list[tuple[Var, Any]]:
        return valve_variables(sc, self.model, self.valve, self.valve_input)

    def limits(self) -> dict[str, tuple[float, float, str]]:
        return input_limits("valve", self.model, self.sc, self.valve, self.u, self.valve_input)

    def on_input(self) -> None:
        self._out = None  # outputs follow the inputs at once (direct feedthrough)
        self.output_error = None

    def _current(self) -> float:
        """The coil current [A]: the input saturated at ±ehsv.imax (the servo-amplifier's
        limit; the EHSV step itself does not saturate)."""
        imax = self.sc.ehsv.imax
        return min(max(self.u["current"], -imax), imax)

    def _coil_steps(self, n: int) -> None:
        """``n`` solver steps of the coil and the EHSV with the current command held, by the
        bench's own updates (:func:`~servovalve.bench.coil.coil_response`, then the EHSV step
        on the coil's current): two compiled calls whatever ``n``."""
        import numpy as np

        from ..bench.coil import coil_response
        from ..bench.ehsv import spool_response

        cur = coil_response(self.sc.coil, np.full(int(n), self._current()), self.dt,
                            self.coil_i)
        _, state = spool_response(self.sc.ehsv, cur, self.dt, self.ehsv_state)
        self.ehsv_state[:] = state
        self.coil_i = float(cur[-1])

    def spool(self) -> float:
        """Spool displacement [m]: the input, or the EHSV state."""
        return self.u["xs"] if self.valve_input == "spool" else float(self.ehsv_state[2])

    def output(self, name: str) -> float:
        if self._out is None:
            try:
                self._out = self.evaluate()
            except ParameterError as exc:  # a getter must not raise: NaN, logged, step fails
                self.output_error = str(exc)
                return math.nan
        return self._out[name]

    def evaluate(self) -> dict[str, float]:
        """The valve law at the present inputs and spool position."""
        self.check_inputs()
        xs = self.spool()
        out = {"xs": xs}
        out.update(self.law(xs, self.u))
        self.check_outputs(out)
        return out

    def initialize(self, t0: float) -> None:
        self.pending_error = None
        if self.dirty:
            self.rebuild()
        if self.valve_input == "current":
            from ..bench.ehsv import ehsv_rest_state

            self.check_inputs(("current",))  # the EHSV starts at rest for it
            from ..bench.coil import coil_rest

            self.coil_i = coil_rest(self.sc.coil, self._current())
            self.ehsv_state[:] = ehsv_rest_state(self.sc.ehsv, self.coil_i)
        self._out = None
        self.t = t0

    def step(self, t: float, h: float) -> None:
        if self.dirty:
            state = getattr(self, "ehsv_state", None)
            self.rebuild()
            if state is not None:
                self.ehsv_state[:] = state
        if self.valve_input == "current":
            from ..bench.ehsv import spool_held

            n = self.check_time(t, h)
            self.check_inputs()  # before the EHSV state moves: a refused step leaves it
            if self.sc.coil.on:
                self._coil_steps(n)
            else:
                spool_held(self.ehsv_packed, self._current(), n, self.ehsv_state)
        else:  # a steady law has no state: any step will do
            if not (math.isfinite(h) and h > 0):
                raise ParameterError(f"communication step {h!r} s must be > 0")
            self.check_continuity(t)
        self._out = self.evaluate()  # the outputs at t + h (and the inputs checked)
        self.t = t + h


def make_runtime(cfg: dict[str, Any]) -> _Runtime:
    """The runtime an FMU configuration describes."""
    if cfg.get("format") != FORMAT:
        raise ParameterError(f"{CONFIG}: format {cfg.get('format')!r} is not the format "
                             f"{FORMAT} this servovalve reads; export the FMU again")
    if cfg["component"] == "bench":
        return BenchRuntime(cfg)
    if cfg["component"] == "valve":
        return ValveRuntime(cfg)
    raise ParameterError(f"{CONFIG}: unknown component {cfg['component']!r}")


class SlaveMixin:
    """FMI co-simulation calls (pythonfmu ``Fmi2Slave``) mapped onto a runtime.

    Mixed in before ``Fmi2Slave`` by the FMU's entry script.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Variability, Real

        cfg = json.loads((Path(self.resources) / CONFIG).read_text())
        self._cfg = cfg
        self._rt = rt = make_runtime(cfg)
        self._var_info: dict[str, Var] = {}
        for var, _start in rt.variables:
            self._var_info[var.name] = var
            name = var.name
            if var.causality == "parameter":
                kw = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable,
                          initial=Fmi2Initial.exact,
                          getter=lambda n=name: rt.get_param(n),
                          setter=lambda v, n=name: self._guarded(rt.set_param, n, v))
            elif var.causality == "input":
                kw = dict(causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                          getter=lambda n=name: rt.u[n],
                          setter=lambda v, n=name: self._guarded(rt.set_input, n, v))
            else:
                kw = dict(causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                          initial=Fmi2Initial.calculated, getter=lambda n=name: self._output(n))
            cls = Boolean if var.kind == "boolean" else Real
            self.register_variable(cls(name, description=var.description, **kw), nested=False)
        try:  # older pythonfmu releases have no DefaultExperiment: write none then
            from pythonfmu.default_experiment import DefaultExperiment
        except ImportError:  # pragma: no cover - old pythonfmu
            DefaultExperiment = None
        if DefaultExperiment is not None:
            # the importer's defaults: the scenario's run length, a communication step of about
            # 1 ms (a whole number of solver steps)
            dt = rt.sc.numerics.dt
            self.default_experiment = DefaultExperiment(
                start_time=0.0, stop_time=rt.sc.numerics.t_end,
                step_size=dt * max(1, round(1e-3 / dt)))
        import servovalve

        built = cfg.get("servovalve_version")
        if built != servovalve.__version__:
            self._log_warning(f"this FMU was exported with servovalve {built}; the target has "
                              f"servovalve {servovalve.__version__}")

    def _guarded(self, func: Any, name: str, value: Any) -> None:
        # an exception escaping a pythonfmu setter or getter is fatal to the instance (and
        # the importer's next call crashes): refuse the value, say why, and fail the next step
        try:
            func(name, value)
        except (ParameterError, TypeError, ValueError) as exc:
            msg = f"{exc}; the value was refused (the FMU keeps {name} = {self._rt_value(name)})"
            self._rt.refused[name] = msg
            self._fail(ParameterError(msg))
        else:
            self._rt.refused.pop(name, None)  # a valid value replaces the one refused

    def _output(self, name: str) -> float:
        # a NaN output read after a bad input is logged once, with the reason (a getter has no
        # error status); the next doStep refuses the input
        rt = self._rt
        value = rt.output(name)
        if rt.output_error is not None and rt.output_error != getattr(self, "_logged", None):
            self._logged = rt.output_error
            self._fail(ParameterError(rt.output_error))
        return value

    def _rt_value(self, name: str) -> Any:
        rt = self._rt
        return rt.values[name] if name in rt.values else rt.u.get(name)

    def _log_warning(self, msg: str) -> None:
        from pythonfmu.enums import Fmi2Status

        self.log(msg, Fmi2Status.warning)

    def _fail(self, exc: Exception) -> bool:
        from pythonfmu.enums import Fmi2Status

        self.log(f"{type(exc).__name__}: {exc}", Fmi2Status.error)
        return False

    def setup_experiment(self, start_time: float, stop_time: float | None,
                         tolerance: float | None) -> None:
        self._t0 = float(start_time)

    def exit_initialization_mode(self) -> None:
        # pythonfmu gives this call no error status: an error is logged now and fails the first
        # step (an exception here would be fatal to the instance)
        try:
            self._rt.initialize(getattr(self, "_t0", 0.0))
        except ParameterError as exc:
            self._rt.pending_error = f"at initialization: {exc}"
            self._fail(exc)

    def do_step(self, current_time: float, step_size: float) -> bool:
        from ..bench.run import SimulationError

        rt = self._rt
        if rt.refused or rt.pending_error is not None:
            return self._fail(ParameterError("; ".join([*rt.refused.values(),
                                                        *filter(None, [rt.pending_error])])))
        try:
            rt.step(current_time, step_size)
        except (ParameterError, SimulationError) as exc:
            return self._fail(exc)
        return True

    def to_xml(self, model_options: dict[str, str] | None = None):
        """pythonfmu's model description, completed: units (UnitDefinitions and each
        variable's unit), min/max, exact start values, output dependencies, InitialUnknowns."""
        from ._xml import complete_model_description

        root = super().to_xml(model_options or {})
        complete_model_description(root, self._var_info, self._rt)
        return root
