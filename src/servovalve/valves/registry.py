"""The one place that lists the valve models: name -> :class:`ValveModel`.

A model is one entry of :data:`MODELS`: its name, its formulation (a strategy of
:mod:`servovalve.formulations`: how it couples to the bench and to every feature, through the
formulation module's hooks), for a pressure-formulation model the code of its valve law in
:func:`~servovalve.valves.simplified.pressure_terms`, and how figures draw it. The maps, bench,
batches, faults, CLI, tests and docs all iterate over this table and ask the entry, never its
name. A model added at run time goes in with :func:`register`.

This module is light: the compiled kernels are imported only when a model is evaluated.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..formulations import FORMULATIONS, Formulation, get_formulation
from ..params import ParameterError
from .valve import Valve

__all__ = ["Valve", "ValveModel", "get_model", "model_names", "MODELS", "parse_models",
           "register"]


@dataclass(frozen=True)
class ValveModel:
    """A registered valve model.

    Attributes
    ----------
    name : str
        Canonical name (lookup is case-insensitive).
    formulation : str
        Name of its :class:`~servovalve.formulations.Formulation` (``"pressure"``, ``"flow"``,
        ``"hf"``, ``"sq"`` or one registered at run time).
    code : int
        Code of its valve law (pressure models; negative otherwise).
    equation : str
        Where it is defined (paper equation, docs/theory.md section).
    description : str
        One line.
    colour : str or None
        Matplotlib colour of its curves in every figure (None: one of the spare colours).
    line_width : float
        Width of its curves [pt] (the reference is drawn thicker).
    showcase : bool
        Drawn in the compare report's P12-transient figure although incompressible (one example
        per kind of pressure law; the compressible models are always drawn).
    """

    name: str
    formulation: str
    code: int
    equation: str
    description: str
    colour: str | None = None
    line_width: float = 1.2
    showcase: bool = False

    @property
    def strategy(self) -> Formulation:
        """The formulation strategy this model runs with."""
        return get_formulation(self.formulation)

    @property
    def has_capacity(self) -> bool:
        return self.strategy.compressible

    def refusal(self, feature: str) -> str | None:
        """Why ``feature`` does not apply to this model (None: it applies); see
        :meth:`~servovalve.formulations.Formulation.refusal`."""
        return self.strategy.refusal(feature, self)

    def steady_p12(self, xs, qj, psr, valve: Valve | None = None):
        """Steady-state P12 [Pa] over broadcast arrays ``xs`` [m], ``qj`` [m^3/s], ``psr`` [Pa]
        (the formulation's ``steady_p12`` hook).

        Returns
        -------
        p12 : ndarray
            P1 − P2 [Pa].
        flag : ndarray of int8
            0 ok, 1 cavitation floor reached, 2 not converged (never silent).
        """
        import numpy as np

        valve = valve or Valve()
        xs, qj, psr = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (xs, qj, psr)))
        return self.strategy.hooks.steady_p12(self, valve, xs, qj, psr)


_MODELS = [
    ValveModel("linear", "pressure", 0, "paper Eq. 1-2", "two-gain linear valve", "tab:blue"),
    ValveModel("A", "pressure", 1, "paper Eq. 3", "linear with variable PSR and leakage",
               "tab:orange"),
    ValveModel("C1", "pressure", 2, "paper Eq. 4", "PSR saturation upstream of the leakage",
               "tab:olive"),
    ValveModel("C2", "pressure", 3, "paper Eq. 5", "PSR saturation downstream of the leakage",
               "tab:red", showcase=True),
    ValveModel("C3", "pressure", 4, "paper Eq. 6", "saturation inside the leakage block",
               "tab:purple"),
    ValveModel("C5", "pressure", 5, "paper Eq. 7-8", "equivalent spool position; water hammer",
               "tab:brown", showcase=True),
    ValveModel("C5q", "flow", -1, "paper §4; theory.md",
               "flow formulation with hydraulic capacity", "tab:green"),
    ValveModel("SQ", "sq", -3, "theory.md §5.9",
               "per-port square-root orifices with the valve's null band; port capacities",
               "tab:pink"),
    ValveModel("HF", "hf", -2, "paper §3.1; theory.md", "high-fidelity four-edge valve",
               "black", 1.8),
]
MODELS: dict[str, ValveModel] = {m.name.lower(): m for m in _MODELS}


def register(model: ValveModel) -> ValveModel:
    """Add a model at run time (after its formulation, if new, with
    :func:`servovalve.formulations.register`); it then appears in :func:`model_names` and every
    feature that iterates over the registry.

    Raises
    ------
    ValueError
        A model of that name (case-insensitive) exists, its formulation is unknown, or a
        pressure-formulation code is taken by another model.
    """
    if not isinstance(model, ValveModel):
        raise TypeError(f"register() takes a ValveModel, got {type(model).__name__}")
    key = model.name.strip().lower()
    if not key or key != model.name.lower() or key == "all":
        raise ValueError(f"model name {model.name!r} is not a valid name")
    if key in MODELS:
        raise ValueError(f"a model named {MODELS[key].name!r} is registered already")
    if model.formulation not in FORMULATIONS:
        raise ValueError(f"model {model.name}: unknown formulation {model.formulation!r}; "
                         f"register it first (servovalve.formulations.register)")
    same = [m.name for m in _MODELS if m.formulation == model.formulation and
            m.code == model.code and model.code >= 0]
    if same:
        raise ValueError(f"model {model.name}: valve-law code {model.code} of formulation "
                         f"{model.formulation} belongs to model {same[0]} already")
    _MODELS.append(model)
    MODELS[key] = model
    return model


def model_names() -> list[str]:
    """Canonical model names in the paper's order."""
    return [m.name for m in _MODELS]


def get_model(name: str | ValveModel) -> ValveModel:
    """Look a model up by name, case-insensitively."""
    if isinstance(name, ValveModel):
        return name
    try:
        return MODELS[str(name).strip().lower()]
    except KeyError:
        raise ParameterError(
            f"unknown valve model {name!r}; choose one of {', '.join(model_names())}"
        ) from None


def parse_models(text: str | None) -> list[ValveModel]:
    """Parse ``"all"`` or a comma-separated list of model names."""
    if text is None or text.strip().lower() == "all":
        return list(_MODELS)
    return [get_model(t) for t in text.split(",") if t.strip()]
