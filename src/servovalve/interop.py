"""Adapters to other tools' model interfaces (optional dependencies, imported on use).

* :func:`progpy_model` — the EHA bench as a NASA progpy ``PrognosticsModel`` (``pip install
  servovalve[progpy]``), so progpy's simulation, state estimators and prognosers can run any
  valve model of this package. Stepping goes through :class:`servovalve.model.EHAModel`, that is
  through the same compiled code as :func:`servovalve.bench.simulate`.
"""

from __future__ import annotations

from typing import Any

from .bench.scenario import Scenario
from .model import EHAModel
from .params import ParameterError

__all__ = ["progpy_model"]


def progpy_model(model: str = "C5q", scenario: Scenario | None = None, **params: Any):
    """A progpy ``PrognosticsModel`` of the EHA with valve ``model``.

    Parameters
    ----------
    model : str
        Valve model name (registry, case-insensitive).
    scenario : Scenario, optional
        Parameters of the bench (default: the paper's); its profiles are not used — progpy
        supplies the inputs ``com`` [m], ``fr`` [N], ``psr`` [Pa] through its loading function.
    **params
        progpy parameters (e.g. ``process_noise``, ``measurement_noise``, ``x0``). ``x0`` is the
        initial state that ``initialize`` returns (a dict keyed by state name; states left out
        take the rest equilibrium for the inputs ``u``); without it (``x0 = None``, the default)
        ``initialize(u)`` returns the rest equilibrium for ``u``. Setting
        ``m.parameters["x0"]`` later works the same way.

    Returns
    -------
    progpy.PrognosticsModel
        States, inputs and outputs as in :class:`~servovalve.model.EHAModel` (outputs of this
        valve model only: no ``p1``, ``p2`` without port pressures); ``dt`` of ``simulate_to``
        must be a whole multiple of the scenario's solver step.

    Raises
    ------
    ParameterError
        If progpy is not installed, or ``x0`` names an unknown state or a non-finite value.
    """
    try:
        from progpy import PrognosticsModel
    except ImportError:  # pragma: no cover - depends on the environment
        raise ParameterError("progpy is not installed: pip install 'servovalve[progpy]'") from None

    eha = EHAModel(model, scenario)

    class ServovalveEHA(PrognosticsModel):
        """EHA position-control bench (servovalve), one valve model."""

        inputs = list(EHAModel.inputs)
        states = list(EHAModel.states)
        outputs = list(eha.outputs)
        # x0 = None: the rest equilibrium for the inputs given to initialize
        default_parameters = {"x0": None, "process_noise": 0.0, "measurement_noise": 0.0}

        def initialize(self, u=None, z=None):
            x = eha.initialize(dict(u.items()) if u is not None else None)
            given = self.parameters["x0"]
            if given is not None:
                x.update(_checked_x0(given))
            return self.StateContainer(x)

        def next_state(self, x, u, dt):
            return self.StateContainer(eha.next_state(dict(x.items()), dict(u.items()), dt))

        def output(self, x):
            return self.OutputContainer(eha.output(dict(x.items())))

    ServovalveEHA.__name__ = f"ServovalveEHA_{eha.model.name}"
    if params.get("x0") is not None:
        _checked_x0(params["x0"])  # a bad x0 fails here, not at the first initialize
    m = ServovalveEHA(**params)
    m.eha = eha  # the underlying stepper (parameters, dt)
    return m


def _checked_x0(x0: Any) -> dict[str, float]:
    """``x0`` as a dict of finite floats keyed by known state names."""
    import math

    try:
        items = dict(x0.items())
    except AttributeError:
        raise ParameterError(f"x0 must be a dict of states, got {type(x0).__name__}") from None
    unknown = sorted(set(items) - set(EHAModel.states))
    if unknown:
        raise ParameterError(f"x0: unknown state(s) {', '.join(unknown)}; states are "
                             f"{', '.join(EHAModel.states)}")
    out = {}
    for k, v in items.items():
        try:
            out[k] = float(v)
        except (TypeError, ValueError):
            raise ParameterError(f"x0: {k} = {v!r} must be a number") from None
        if not math.isfinite(out[k]):
            raise ParameterError(f"x0: {k} = {v!r} must be finite")
    return out
