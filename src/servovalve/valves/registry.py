"""The one place that lists the valve models: name -> :class:`ValveModel`.

A model is one entry of :data:`_MODELS`: its name, its formulation (a strategy of
:mod:`servovalve.formulations`: how it couples to the bench, which states and signals it has,
which faults apply) and, for a pressure-formulation model, the code of its valve law in
:func:`~servovalve.valves.simplified.pressure_affine`. The maps, bench, batches, faults, CLI,
tests and docs all iterate over this table. Adding a pressure-type model: one branch in
``pressure_affine`` plus one entry here; a new formulation: one module plus one entry in
``formulations.FORMULATIONS`` plus its models here.

This module is light: the compiled kernels are imported only when a model is evaluated.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..formulations import Formulation, get_formulation
from ..params import ParameterError
from .valve import Valve

__all__ = ["Valve", "ValveModel", "get_model", "model_names", "MODELS", "PRESSURE", "FLOW", "HF",
           "parse_models"]

PRESSURE, FLOW, HF = "pressure", "flow", "hf"


@dataclass(frozen=True)
class ValveModel:
    """A registered valve model.

    Attributes
    ----------
    name : str
        Canonical name (lookup is case-insensitive).
    formulation : {"pressure", "flow", "hf"}
        Name of its :class:`~servovalve.formulations.Formulation`.
    code : int
        Code of its valve law (pressure models; −1 otherwise).
    equation : str
        Where it is defined (paper equation, docs/theory.md section).
    description : str
        One line.
    """

    name: str
    formulation: str
    code: int
    equation: str
    description: str

    @property
    def strategy(self) -> Formulation:
        """The formulation strategy this model runs with."""
        return get_formulation(self.formulation)

    @property
    def has_capacity(self) -> bool:
        return self.strategy.compressible

    def steady_p12(self, xs, qj, psr, valve: Valve | None = None):
        """Steady-state P12 [Pa] over broadcast arrays ``xs`` [m], ``qj`` [m^3/s], ``psr`` [Pa].

        Returns
        -------
        p12 : ndarray
            P1 − P2 [Pa].
        flag : ndarray of int8
            0 ok, 1 cavitation floor reached (HF), 2 not converged (HF; never silent).
        """
        import numpy as np

        valve = valve or Valve()
        xs, qj, psr = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (xs, qj, psr)))
        if self.formulation == HF:
            from . import hf as _hf

            pr = valve.supply.pr
            p1, p2, flag = _hf.static_map(xs, qj, psr + pr, pr, _hf.hf_args(valve.geometry,
                                                                            valve.fluid))
            return p1 - p2, flag
        if self.formulation not in (PRESSURE, FLOW):  # a formulation with its own static law
            import importlib

            mod = importlib.import_module(self.strategy.module)
            return mod.steady_p12(valve, xs, qj, psr)
        g = valve.gains.kernel_args()
        if self.formulation == FLOW:
            from .c5q import c5q_steady_p12_ufunc

            p12 = c5q_steady_p12_ufunc(xs, qj, psr, *g)
        else:
            from .simplified import pressure_p12_ufunc

            p12 = pressure_p12_ufunc(self.code, xs, qj, psr, *g)
        return p12, np.zeros(p12.shape, dtype=np.int8)


_MODELS = (
    ValveModel("linear", PRESSURE, 0, "paper Eq. 1-2", "two-gain linear valve"),
    ValveModel("A", PRESSURE, 1, "paper Eq. 3", "linear with variable PSR and leakage"),
    ValveModel("C1", PRESSURE, 2, "paper Eq. 4", "PSR saturation upstream of the leakage"),
    ValveModel("C2", PRESSURE, 3, "paper Eq. 5", "PSR saturation downstream of the leakage"),
    ValveModel("C3", PRESSURE, 4, "paper Eq. 6", "saturation inside the leakage block"),
    ValveModel("C5", PRESSURE, 5, "paper Eq. 7-8", "equivalent spool position; water hammer"),
    ValveModel("C5q", FLOW, -1, "paper §4; theory.md", "flow formulation with hydraulic capacity"),
    ValveModel("SQ", "sq", -3, "theory.md §5.9",
               "per-port square-root orifices with a smooth null band; port capacities"),
    ValveModel("HF", HF, -2, "paper §3.1; theory.md", "high-fidelity four-edge valve"),
)
MODELS: dict[str, ValveModel] = {m.name.lower(): m for m in _MODELS}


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
