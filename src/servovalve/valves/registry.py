"""The one place that lists the valve models: name -> :class:`ValveModel`.

Adding a model: write its kernel (in ``simplified.py`` for a pressure-formulation model, giving it
an ``(alpha, beta, Psat)`` branch in :func:`~servovalve.valves.simplified.pressure_affine`), then
add one :class:`ValveModel` line to ``_MODELS`` below. The maps, bench, CLI and comparison all
read this table.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..params import Fluid, HFGeometry, ParameterError, SimplifiedGains, Supply
from . import c5q as _c5q
from . import simplified as _s

__all__ = ["Valve", "ValveModel", "get_model", "model_names", "MODELS", "PRESSURE", "FLOW", "HF"]

PRESSURE, FLOW, HF = "pressure", "flow", "hf"


@dataclass(frozen=True)
class Valve:
    """One physical valve, seen by every model: HF geometry, oil, supply and simplified gains.

    Build it with :meth:`from_hf` so that the simplified gains describe the same valve as the HF
    geometry (analytic derivation or least-squares fit, SPEC §4).
    """

    geometry: HFGeometry = field(default_factory=HFGeometry)
    fluid: Fluid = field(default_factory=Fluid)
    supply: Supply = field(default_factory=Supply)
    gains: SimplifiedGains = field(default_factory=SimplifiedGains)

    @classmethod
    def from_hf(cls, geometry: HFGeometry | None = None, fluid: Fluid | None = None,
                supply: Supply | None = None, gains: str = "analytic") -> Valve:
        """Valve whose simplified gains are derived from the HF geometry.

        Parameters
        ----------
        gains : {"analytic", "fit"}
            ``analytic``: Merritt's critical-centre formulas; ``fit``: least squares to the HF
            static map (model C5 residual).
        """
        from .gains import analytic_gains, fit_gains

        geometry = geometry or HFGeometry()
        fluid = fluid or Fluid()
        supply = supply or Supply()
        if gains == "analytic":
            g = analytic_gains(geometry, fluid, supply)
        elif gains == "fit":
            g = fit_gains(geometry, fluid, supply).gains
        else:
            raise ParameterError(f"gains = {gains!r}: choose 'analytic' or 'fit'")
        return cls(geometry, fluid, supply, g)


@dataclass(frozen=True)
class ValveModel:
    """A registered valve model.

    Attributes
    ----------
    name : str
        Canonical name (lookup is case-insensitive).
    formulation : {"pressure", "flow", "hf"}
        ``pressure``: P12 = f(xS, QJ, PSR), incompressible in the bench; ``flow``: QJ = f(xS, P12,
        PSR) with capacity dynamics; ``hf``: four-edge model with port-pressure states.
    code : int
        Kernel code (pressure models) — used by the compiled bench.
    equation : str
        Paper reference.
    description : str
        One line.
    """

    name: str
    formulation: str
    code: int
    equation: str
    description: str

    @property
    def has_capacity(self) -> bool:
        return self.formulation != PRESSURE

    def steady_p12(self, xs, qj, psr, valve: Valve | None = None):
        """Steady-state P12 [Pa] over broadcast arrays ``xs`` [m], ``qj`` [m^3/s], ``psr`` [Pa].

        Returns
        -------
        p12 : ndarray
            P1 − P2 [Pa].
        flag : ndarray of int8
            0 ok, 1 cavitation floor reached (HF), 2 not converged (HF; never silent).
        """
        valve = valve or Valve()
        xs, qj, psr = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (xs, qj, psr)))
        if self.formulation == HF:
            from . import hf as _hf

            pr = valve.supply.pr
            p1, p2, flag = _hf.static_map(xs, qj, psr + pr, pr, _hf.hf_args(valve.geometry,
                                                                            valve.fluid))
            return p1 - p2, flag
        g = valve.gains.kernel_args()
        if self.formulation == FLOW:
            p12 = _c5q.c5q_steady_p12_ufunc(xs, qj, psr, *g)
        else:
            p12 = _s.pressure_p12_ufunc(self.code, xs, qj, psr, *g)
        return p12, np.zeros(p12.shape, dtype=np.int8)


_MODELS = (
    ValveModel("linear", PRESSURE, _s.LINEAR, "Eq. 1-2", "two-gain linear valve"),
    ValveModel("A", PRESSURE, _s.MODEL_A, "Eq. 3", "linear with variable PSR and leakage"),
    ValveModel("C1", PRESSURE, _s.C1, "Eq. 4", "PSR saturation upstream of the leakage"),
    ValveModel("C2", PRESSURE, _s.C2, "Eq. 5", "PSR saturation downstream of the leakage"),
    ValveModel("C3", PRESSURE, _s.C3, "Eq. 6", "saturation inside the leakage block"),
    ValveModel("C5", PRESSURE, _s.C5, "Eq. 7-8", "equivalent spool position; water hammer"),
    ValveModel("C5q", FLOW, -1, "§4, SPEC §3", "flow formulation with hydraulic capacity"),
    ValveModel("HF", HF, -2, "§3.1, SPEC §4", "high-fidelity four-edge valve"),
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
