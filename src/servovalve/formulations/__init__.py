"""Formulations: how a family of valve models couples to the bench.

A *formulation* is one strategy, in one module, with everything the rest of the library needs to
run its models: the compiled bench step (``linearize`` / ``finish``, see
:mod:`.dispatch`), the state it carries (:attr:`Formulation.states`), its initial state, which
signals it has, whether it needs the simplified gains, and which fault modes can act on it.
A *model* is then one :class:`~servovalve.valves.registry.ValveModel` entry naming its
formulation (and, for pressure models, the code of its valve law).

This module is light (no numba): the registry, the CLI and the docs read it at import time; the
kernels are imported only when a run is prepared.

========== ===== ========== ============ ==================================================
name       code  states     port signals what it is
========== ===== ========== ============ ==================================================
pressure   0     —          no           P12 = f(xS, QJ, PSR), incompressible (linear…C5)
flow       1     P12        no           QJ = f(xS, P12, PSR) + hydraulic capacity (C5q)
hf         2, 3  P1, P2     yes          four metering edges, port capacities (HF)
sq         4     P1, P2     yes          per-port square-root orifices, port capacities (SQ)
========== ===== ========== ============ ==================================================
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Formulation", "FORMULATIONS", "get_formulation"]


@dataclass(frozen=True)
class Formulation:
    """One formulation strategy (see the module docstring).

    Attributes
    ----------
    name : str
        Registry key, e.g. ``"flow"``.
    module : str
        Module holding the compiled step (``linearize``, ``finish``) and ``initial_slots``.
    kind : int
        Kernel code of the default scheme.
    states : tuple of str
        Names of the formulation's state slots (signals of the same name exist).
    has_ports : bool
        P1 and P2 are modelled (otherwise they are not available).
    needs_gains : bool
        Its models use the simplified gains (GP, GQ, xSS, CLk) derived from the HF valve.
    compressible : bool
        It carries hydraulic capacity (faults acting on the oil's stiffness apply).
    schemes : dict
        Scheme name -> kernel code (``"default"`` is ``kind``).
    description : str
        One line.
    """

    name: str
    module: str
    kind: int
    states: tuple[str, ...]
    has_ports: bool
    needs_gains: bool
    compressible: bool
    schemes: tuple[tuple[str, int, str, str], ...]
    description: str

    def kernels(self, mod) -> list[tuple[int, object, int]]:
        """(kernel code, finish function, iteration cap) per scheme, from module ``mod``."""
        return [(code, getattr(mod, fin), getattr(mod, cap)) for _n, code, fin, cap in self.schemes]

    def kind_for(self, scheme: str) -> int:
        """Kernel code of ``scheme`` ("default" or a scheme name)."""
        for name, code, _f, _c in self.schemes:
            if scheme in (name, "default") and (scheme != "default" or code == self.kind):
                return code
        names = ", ".join(s[0] for s in self.schemes)
        raise ValueError(f"formulation {self.name} has no scheme {scheme!r} (choose {names})")

    def initial_slots(self, valve, xs0: float, psr0: float) -> dict[str, float]:
        """Formulation state at rest (xS = ``xs0`` [m], QJ = 0, PSR = ``psr0`` [Pa])."""
        import importlib

        return importlib.import_module(self.module).initial_slots(valve, xs0, psr0)


FORMULATIONS: dict[str, Formulation] = {
    f.name: f
    for f in (
        Formulation("pressure", "servovalve.formulations.pressure", 0, (), False, True, False,
                    (("implicit", 0, "finish", "MAXIT"),),
                    "P12 = f(xS, QJ, PSR), incompressible; jack speed by backward Euler"),
        Formulation("flow", "servovalve.formulations.flow", 1, ("p12",), False, True, True,
                    (("implicit", 1, "finish", "MAXIT"),),
                    "QJ = f(xS, P12, PSR) with capacity; speed and P12 by backward Euler"),
        Formulation("hf", "servovalve.formulations.hf", 2, ("p1", "p2"), True, False, True,
                    (("linearly-implicit", 2, "finish", "MAXIT"),
                     ("newton", 3, "finish_newton", "MAXIT_NEWTON")),
                    "four metering edges; ports and speed by linearly implicit Euler "
                    "(or Newton-solved backward Euler)"),
        Formulation("sq", "servovalve.formulations.sq", 4, ("p1", "p2"), True, True, True,
                    (("linearly-implicit", 4, "finish", "MAXIT"),),
                    "per-port square-root orifices from the simplified gains; ports and speed "
                    "by linearly implicit Euler"),
    )
}


def get_formulation(name: str) -> Formulation:
    """Look a formulation up by name."""
    try:
        return FORMULATIONS[name]
    except KeyError:
        raise ValueError(f"unknown formulation {name!r}; choose one of "
                         f"{', '.join(FORMULATIONS)}") from None
