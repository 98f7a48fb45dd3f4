"""The EHA bench as a discrete-time model: named states, inputs, outputs and parameters.

For real-time monitoring, observers and co-simulation, where the inputs arrive one sample at a
time instead of as profiles known in advance. The interface follows the usual prognostics-model
convention (as in NASA's progpy): ``initialize(u) -> x``, ``next_state(x, u, dt) -> x``,
``output(x) -> z``, with states, inputs and outputs as dicts keyed by name. Each step runs the
same compiled code as :func:`servovalve.bench.simulate`, so stepping a model through a scenario's
inputs reproduces ``simulate`` exactly (tested).

>>> m = EHAModel("C5q")                                   # doctest: +SKIP
>>> x = m.initialize({"com": 0.0, "fr": 0.0, "psr": 20e6})
>>> x = m.next_state(x, {"com": 0.01, "fr": 0.0, "psr": 20e6}, dt=1e-3)
>>> m.output(x)["xj"]
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .bench import layout as LY
from .bench.run import failure_message, initial_state, pack, run_valve
from .bench.scenario import Scenario, default_scenario
from .params import ParameterError
from .valves.registry import Valve, get_model

__all__ = ["EHAModel"]

_AUX = ("i_com", "i_fr", "i_psr")  # profile indices: internal to the kernel, not states


class _Outputs:
    """``outputs``: every name on the class; on an instance, only what its valve model has.

    The port pressures P1, P2 exist only in models with chamber states (HF); the kernel keeps
    their slots at 0 for the others, which must not be read as a measured 0 Pa.
    """

    def __init__(self, names: tuple[str, ...], ports: tuple[str, ...]) -> None:
        self.names, self.ports = names, ports

    def __get__(self, obj: Any, owner: type | None = None) -> tuple[str, ...]:
        if obj is None:
            return self.names
        if obj.model.strategy.has_ports:
            return self.names
        return tuple(n for n in self.names if n not in self.ports)


class EHAModel:
    """Position-control EHA with one valve model, stepped sample by sample.

    Parameters
    ----------
    model : str
        Valve model name (registry, case-insensitive).
    scenario : Scenario, optional
        Parameters (its profiles are not used; inputs come with each step). Default: the paper's.
    valve : Valve, optional
        The valve (gains included); default derived from the scenario.

    Attributes
    ----------
    inputs : tuple of str
        ``com`` position command [m], ``fr`` external load [N], ``psr`` supply pressure [Pa].
    states : tuple of str
        ``theta`` [-], ``theta_dot`` [1/s] (torque motor), ``xs`` [m], ``xj`` [m],
        ``dxj`` [m/s], the formulation's state slots ``z0``..``z3`` (C5q: z0 = P12 [Pa]; HF
        and SQ: z0 = P1, z1 = P2 [Pa], z2, z3 = their void volumes [m^3]; unused slots stay 0),
        the values of the last step: ``p12``, ``p1``, ``p2`` [Pa], ``qj`` [m^3/s] and
        ``current`` [A], and the EHSV's threshold and hysteresis play states ``i_hys``,
        ``i_thr`` [A] (equal to the current when their widths are 0).
    outputs : tuple of str
        ``xj``, ``dxj``, ``xs``, ``p12``, ``qj``, ``current``, and the port pressures ``p1``,
        ``p2`` for the models that have them (HF). A model without port pressures (C5q, the
        pressure-formulation models) does not list them and :meth:`output` omits them: they are
        not available, never reported as 0. ``EHAModel.outputs`` (on the class) lists every
        output any model can have.

    Examples
    --------
    >>> from servovalve.model import EHAModel
    >>> m = EHAModel("C5q")
    >>> x = m.initialize()
    >>> x = m.next_state(x, {"com": 0.01, "fr": 0.0, "psr": 20e6}, dt=1e-3)
    >>> m.output(x)["xj"]                              # jack position [m]
    """

    inputs = ("com", "fr", "psr")
    states = tuple(n for n in LY.STATES if n not in _AUX)
    outputs = _Outputs(("xj", "dxj", "xs", "p12", "p1", "p2", "qj", "current"), ("p1", "p2"))

    def __init__(self, model: str = "C5q", scenario: Scenario | None = None,
                 valve: Valve | None = None) -> None:
        self.model = get_model(model)
        self.scenario = scenario or default_scenario()
        self.valve = valve or run_valve(self.model, self.scenario)
        self._prm = pack(self.model, self.scenario, self.valve)
        from .bench.kernel import N_STATS, chunk_entry

        self._fast = self.scenario.numerics.fast_math  # the step loop's variant
        self._run = chunk_entry(int(self._prm[LY.I.kind]), self._prm, self._fast)
        self._stats = np.zeros(N_STATS)
        self._out = np.empty((1, LY.N_SIG))
        self._st = np.empty(LY.N_STATE)
        # three constant one-point profiles, handed to the kernel read-only like a scenario's
        # profiles (so both share one compiled specialisation) and written through their bases
        self._prof_w = [np.zeros(1) for _ in range(9)]
        self._prof = [a.view() for a in self._prof_w]
        for a in self._prof:
            a.flags.writeable = False

    @property
    def dt(self) -> float:
        """Solver step [s]; ``next_state`` advances by whole multiples of it."""
        return self.scenario.numerics.dt

    @property
    def parameters(self) -> dict[str, Any]:
        """Every parameter (nested like a scenario file) plus the model and its gains."""
        d = self.scenario.to_dict()
        d.pop("profiles")
        d["model"] = self.model.name
        d["gains"] = self.valve.gains.as_dict()
        return d

    def initialize(self, u: Mapping[str, float] | None = None) -> dict[str, float]:
        """Equilibrium at rest for inputs ``u`` (default: zero command and load, nominal PSR)."""
        u = self._inputs(u)
        sc = self.scenario.updated(profiles={
            "com": {"initial": u["com"], "steps": []}, "fr": {"initial": u["fr"], "steps": []},
            "psr": {"initial": u["psr"], "steps": []}})
        st = initial_state(self.model, sc, self.valve)
        return self._to_dict(st)

    def next_state(self, x: Mapping[str, float], u: Mapping[str, float],
                   dt: float | None = None) -> dict[str, float]:
        """State after ``dt`` [s] (a whole number of solver steps) with inputs ``u`` held.

        Raises
        ------
        SimulationError
            If the state becomes non-finite or diverges.
        """
        n = 1 if dt is None else int(round(dt / self.dt))
        if n < 1 or (dt is not None and abs(n * self.dt - dt) > 1e-9 * dt):
            raise ParameterError(f"dt = {dt!r} s must be a whole multiple of the solver step "
                                 f"numerics.dt = {self.dt:g} s")
        u = self._inputs(u)
        st = self._st
        for i, name in enumerate(LY.STATES):
            st[i] = 0.0 if name in _AUX else float(x[name])
        p, w = self._prof, self._prof_w
        w[1][0], w[4][0], w[7][0] = u["com"], u["fr"], u["psr"]
        stats = self._stats
        stats[:] = 0.0
        self._run(self._prm, *p, st, 0, n, n + 1, self._out, 0, stats)
        if stats[LY.T.status] != 0:
            from .bench.run import SimulationError

            raise SimulationError(failure_message(self.model.name, st, stats, self.dt)
                                  + " (within this next_state call)")
        return self._to_dict(st)

    def advance(self, st: np.ndarray, u: tuple[float, float, float], n: int,
                prm: np.ndarray | None = None) -> None:
        """Advance the kernel state vector ``st`` (layout ``bench.layout.STATES``) in place by
        ``n`` solver steps with inputs ``u = (com [m], fr [N], psr [Pa])`` held: the step of
        :meth:`next_state` without the dict conversions, for estimators that step many sigma
        points or particles. ``prm`` is a packed parameter vector (default: this model's, see
        :meth:`packed`), so a caller can step with one parameter changed. ``st``'s profile
        indices must be 0.

        Raises
        ------
        SimulationError
            If the state becomes non-finite or diverges.
        """
        p, w = self._prof, self._prof_w
        w[1][0], w[4][0], w[7][0] = u
        stats = self._stats
        stats[:] = 0.0
        if prm is None:
            self._run(self._prm, *p, st, 0, n, n + 1, self._out, 0, stats)
        else:  # the caller's parameters may switch the EHSV extras on
            from .bench.kernel import chunk_entry

            chunk_entry(int(prm[LY.I.kind]), prm, self._fast)(prm, *p, st, 0, n, n + 1,
                                                              self._out, 0, stats)
        if stats[LY.T.status] != 0:
            from .bench.run import SimulationError

            raise SimulationError(failure_message(self.model.name, st, stats, self.dt)
                                  + " (within this step)")

    def packed(self) -> np.ndarray:
        """A copy of the packed parameter vector (layout ``bench.layout.PARAMS``)."""
        return self._prm.copy()

    def output(self, x: Mapping[str, float]) -> dict[str, float]:
        """Measurable outputs of state ``x`` (only those of :attr:`outputs`: no ``p1``, ``p2``
        for a model without port pressures)."""
        return {k: float(x[k]) for k in self.outputs}

    # ---- helpers -------------------------------------------------------------------------
    def _inputs(self, u: Mapping[str, float] | None) -> dict[str, float]:
        base = {"com": 0.0, "fr": 0.0, "psr": self.scenario.supply.psr_nom}
        if u is not None:
            unknown = sorted(set(u) - set(self.inputs))
            if unknown:
                raise ParameterError(f"unknown input(s) {', '.join(unknown)}; "
                                     f"inputs are {', '.join(self.inputs)}")
            base.update({k: float(v) for k, v in u.items()})
        for k, v in base.items():
            if not np.isfinite(v):
                raise ParameterError(f"input {k} = {v!r} must be finite")
        if base["psr"] < 0:
            raise ParameterError(f"input psr = {base['psr']:g} Pa must be >= 0 Pa")
        return base

    def _to_dict(self, st: np.ndarray) -> dict[str, float]:
        return {n: float(st[i]) for i, n in enumerate(LY.STATES) if n not in _AUX}
