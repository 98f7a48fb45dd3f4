"""One physical valve as every model sees it: HF geometry, oil, supply and simplified gains."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..params import EHSV, Fluid, HFGeometry, ParameterError, SimplifiedGains, Supply

__all__ = ["Valve"]


@dataclass(frozen=True)
class Valve:
    """One physical valve, seen by every model: HF geometry, oil, supply and simplified gains.

    Build it with :meth:`from_hf` so that the simplified gains describe the same valve as the HF
    geometry (analytic derivation or least-squares fit; see docs/theory.md), or with
    :meth:`from_datasheet` from a data sheet's figures.

    ``ehsv``: the valve's own EHSV (torque motor and spool) when it has one (a valve from a data
    sheet); the bench then runs it instead of the scenario's ``[ehsv]`` table. ``None``: the
    scenario's.
    """

    geometry: HFGeometry = field(default_factory=HFGeometry)
    fluid: Fluid = field(default_factory=Fluid)
    supply: Supply = field(default_factory=Supply)
    gains: SimplifiedGains = field(default_factory=SimplifiedGains)
    ehsv: EHSV | None = None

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

    @classmethod
    def from_datasheet(cls, sheet: Any = None, *, geometry: HFGeometry | None = None,
                       fluid: Fluid | None = None, supply: Supply | None = None,
                       ehsv: EHSV | None = None, gains: str = "analytic",
                       **fields: Any) -> Valve:
        """Valve (HF geometry, EHSV, simplified gains) from a data sheet's figures.

        Parameters
        ----------
        sheet : DataSheet, mapping or path, optional
            The data sheet (:class:`~servovalve.datasheet.DataSheet`, a mapping of its fields
            or a TOML file); or give the fields as keywords: ``rated_flow="10 L/min"``,
            ``null_leakage``, ``f_90deg``, ``hysteresis``, ... (docs/datasheet.md).
        geometry, fluid, supply, ehsv : optional
            The valve before the sheet (defaults: the table defaults); fields the sheet does
            not state keep these values. ``null_leakage`` and ``pressure_gain`` are at
            ``supply.psr_nom``.
        gains : {"analytic", "fit"}
            How the simplified models' gains follow from the derived HF geometry.

        Raises
        ------
        ParameterError
            A field no valve within the parameter ranges can meet (field, value, unit and the
            reachable range) or conflicting fields (named together).

        Examples
        --------
        >>> from servovalve.valves import Valve
        >>> v = Valve.from_datasheet(rated_flow="19 L/min", null_leakage="0.45 L/min",
        ...                          f_90deg="160 Hz", rated_current="15 mA")
        >>> v.geometry.w, v.geometry.c_r                   # port width, clearance [m]
        >>> from servovalve.bench import simulate
        >>> res = simulate("SQ", valve=v)                  # the bench with this valve
        """
        from pathlib import Path

        from ..datasheet import DataSheet, derive, load_datasheet

        if isinstance(sheet, str | Path):
            ds = load_datasheet(sheet)
            if fields:
                ds = DataSheet.from_dict({**ds.given(), **fields})
        elif isinstance(sheet, DataSheet):
            ds = DataSheet.from_dict({**sheet.given(), **fields}) if fields else sheet
        elif sheet is None or isinstance(sheet, dict):
            ds = DataSheet.from_dict({**(sheet or {}), **fields})
        else:
            raise ParameterError(f"sheet must be a DataSheet, a mapping or a file path, got "
                                 f"{type(sheet).__name__}")
        fluid = fluid or Fluid()
        supply = supply or Supply()
        d = derive(ds, geometry, fluid, supply, ehsv)
        v = cls.from_hf(d.hf, fluid, supply, gains=gains)
        return cls(v.geometry, v.fluid, v.supply, v.gains, d.ehsv)
