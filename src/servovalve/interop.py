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
        progpy parameters (e.g. ``process_noise``, ``measurement_noise``, ``x0``).

    Returns
    -------
    progpy.PrognosticsModel
        States, inputs and outputs as in :class:`~servovalve.model.EHAModel`; ``dt`` of
        ``simulate_to`` must be a whole multiple of the scenario's solver step.

    Raises
    ------
    ParameterError
        If progpy is not installed.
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
        outputs = list(EHAModel.outputs)
        default_parameters = {"x0": eha.initialize(), "process_noise": 0.0,
                              "measurement_noise": 0.0}

        def initialize(self, u=None, z=None):
            x0 = eha.initialize(dict(u.items()) if u is not None else None)
            return self.StateContainer(x0)

        def next_state(self, x, u, dt):
            return self.StateContainer(eha.next_state(dict(x.items()), dict(u.items()), dt))

        def output(self, x):
            return self.OutputContainer(eha.output(dict(x.items())))

    ServovalveEHA.__name__ = f"ServovalveEHA_{eha.model.name}"
    m = ServovalveEHA(**params)
    m.eha = eha  # the underlying stepper (parameters, dt)
    return m
