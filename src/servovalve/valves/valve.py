"""One physical valve as every model sees it: HF geometry, oil, supply and simplified gains."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..params import Fluid, HFGeometry, ParameterError, SimplifiedGains, Supply

__all__ = ["Valve"]


@dataclass(frozen=True)
class Valve:
    """One physical valve, seen by every model: HF geometry, oil, supply and simplified gains.

    Build it with :meth:`from_hf` so that the simplified gains describe the same valve as the HF
    geometry (analytic derivation or least-squares fit; see docs/theory.md).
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
