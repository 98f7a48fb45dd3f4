"""Scenarios: every bench parameter and the three input profiles, from TOML or Python.

A scenario file has one ``[section]`` per parameter table (``fluid``, ``supply``, ``hf``,
``gains``, ``ehsv``, ``controller``, ``jack``, ``numerics``; see ``servovalve params``), a
``[scenario]`` header (``name``, ``description``, ``gains = "analytic" | "fit"``,
``base = "paper" | "none"``), ``[profiles.com|fr|psr]`` and optionally ``[datasheet]``: a
valve's data-sheet figures (rated flow, leakage, −90° frequency, hysteresis, ...; see
:mod:`servovalve.datasheet`), from which the HF geometry and the EHSV are derived after every
other table of the file is applied. Derived values carry the provenance ``datasheet``
(:attr:`Scenario.provenance`); a value written in its own section later wins over them. The
scenario keeps its sheet (:attr:`Scenario.datasheet`) and derives the valve again when the supply
the sheet is stated at, ``supply.psr_nom``, is changed later (docs/datasheet.md, "Order").

A file changes only what it names. By default (``base = "paper"``) it starts from the paper's
scenario, profiles included, so a file holding only ``[jack] mass = 20.0`` is the paper's run with
a 20 kg mass. With ``base = "none"`` it starts from nothing: every value not written takes its
parameter-table default, the command and the load are zero and the supply pressure is held at
``supply.psr_nom``. A profile that is written replaces the base's profile as a whole.

Values are SI numbers or quantity strings (``mass = "20 kg"``, ``psr_nom = "210 bar"``, profile
times and values alike; see :mod:`servovalve.units`). Unknown sections or keys, out-of-range
values, wrong units and malformed profiles are errors naming the key as written. The paper's
scenario ships with the package (``paper.toml``) and is the default.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import tomllib
import warnings
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from ..io import parse_toml
from ..params import (
    EHSV,
    Coil,
    Component,
    Controller,
    Fluid,
    HFGeometry,
    InputWarning,
    Jack,
    Line,
    Numerics,
    Oil,
    ParameterError,
    RunSize,
    SimplifiedGains,
    Supply,
)
from ..valves.registry import Valve
from .profiles import Profile

__all__ = ["Scenario", "load_scenario", "default_scenario", "SECTIONS"]

SECTIONS: dict[str, type[Component]] = {
    "fluid": Fluid, "supply": Supply, "hf": HFGeometry, "gains": SimplifiedGains,
    "ehsv": EHSV, "controller": Controller, "jack": Jack, "numerics": Numerics, "oil": Oil,
    "coil": Coil, "line": Line,
}
PROFILES = {"com": ("m", "position command"), "fr": ("N", "external load"),
            "psr": ("Pa", "supply minus return pressure")}
#: Optional profiles: absent unless written (the oil temperature over the run, [oil] needed).
OPTIONAL_PROFILES = {"temperature": ("K", "oil temperature (a named fluid, [oil])")}
GAIN_MODES = ("analytic", "fit")
BASES = ("paper", "none")
SCENARIO_KEYS = ("name", "description", "gains", "base")
DATASHEET = "datasheet"
#: What a data sheet's figures are stated at: changed after the sheet, the valve is derived again
#: (a change of the valve itself, or of the oil it runs on, applies to the derived valve).
RATING_KEYS = frozenset({"supply.psr_nom", "oil.fluid", "oil.t_ref"})
WRITTEN = "scenario"  # provenance of a value a scenario file or an override writes

# Physical bounds of the profile values (hard errors; the plausibility warnings are in units.py):
# * fr: |FR| <= 1e8 N, the bound of the friction forces in the jack table; a larger load cannot
#   be balanced by any jack whose friction the table accepts, and reaches the float range where
#   the force balance loses all digits of the hydraulic force (A·P12 ~ 1e4 N);
# * psr: [0, 1e9] Pa, the range of supply.psr_nom (0 = supply lost);
# * com: |Com| <= 10·jack.xj_max: a command beyond ten strokes is no test of the jack, it is a
#   unit mistake (mm typed as m); checked against this scenario's jack.
FR_MAX = 1e8
PSR_MAX = 1e9
COM_STROKES = 10.0


@dataclass(frozen=True)
class Scenario:
    """A validated bench set-up: parameter tables, gains choice and input profiles.

    Build with :func:`default_scenario`, :func:`load_scenario` or :meth:`from_dict`; derive
    variants with :meth:`updated` (same nested structure as the TOML file).
    """

    name: str = "custom"
    description: str = ""
    gains_mode: str = "analytic"
    fluid: Fluid = field(default_factory=Fluid)
    supply: Supply = field(default_factory=Supply)
    hf: HFGeometry = field(default_factory=HFGeometry)
    gains_overrides: dict[str, float] = field(default_factory=dict)
    ehsv: EHSV = field(default_factory=EHSV)
    controller: Controller = field(default_factory=Controller)
    jack: Jack = field(default_factory=Jack)
    numerics: Numerics = field(default_factory=Numerics)
    #: A named fluid at a temperature (off by default); when on, ``fluid.rho``, ``fluid.mu`` and
    #: ``fluid.beta`` are derived from it (:meth:`updated`, :mod:`servovalve.fluids`).
    oil: Oil = field(default_factory=Oil)
    #: The torque-motor coil and its amplifier (off by default: the EHSV sees the command).
    coil: Coil = field(default_factory=Coil)
    #: The lines between valve and jack (off by default: the ports are the chambers).
    line: Line = field(default_factory=Line)
    com: Profile = field(default_factory=lambda: Profile.constant(0.0, "profiles.com", "m"))
    fr: Profile = field(default_factory=lambda: Profile.constant(0.0, "profiles.fr", "N"))
    psr: Profile = field(default_factory=lambda: Profile.constant(20e6, "profiles.psr", "Pa"))
    #: Provenance of values that differ from their table's tag: ``{"hf.w": "datasheet"}``.
    provenance: dict[str, str] = field(default_factory=dict)
    #: The data sheet (:class:`~servovalve.datasheet.DataSheet`) the valve was derived from, kept
    #: so that a later change of the supply it is stated at derives the valve again.
    datasheet: Any = None
    #: The oil temperature over the run [K] (``[profiles.temperature]``), None: held at
    #: ``oil.temperature``. Only :func:`~servovalve.bench.simulate` follows it
    #: (:meth:`at_temperature`); every other feature refuses it by name.
    temperature: Profile | None = None

    def __post_init__(self) -> None:
        if self.gains_mode not in GAIN_MODES:
            raise ParameterError(
                f"scenario.gains = {self.gains_mode!r}: choose one of {', '.join(GAIN_MODES)}"
            )
        SimplifiedGains._reject_unknown(self.gains_overrides)
        for k in PROFILES:
            if not isinstance(getattr(self, k), Profile):
                raise ParameterError(f"profiles.{k} must be a Profile, got "
                                     f"{type(getattr(self, k)).__name__}")
        if self.psr.min() < 0:
            raise ParameterError(
                f"profiles.psr: supply pressure must be >= 0 Pa (min {self.psr.min():g} Pa)"
            )
        _bound(self.psr, 0.0, PSR_MAX, "Pa", "the range of supply.psr_nom")
        _bound(self.fr, -FR_MAX, FR_MAX, "N", "the bound of the jack's friction forces")
        lim = COM_STROKES * self.jack.xj_max
        _bound(self.com, -lim, lim, "m",
               f"{COM_STROKES:g} x jack.xj_max = {COM_STROKES:g} x {self.jack.xj_max:g} m")
        self._check_oil()

    def _check_oil(self) -> None:
        """Pressures the oil model can represent: well below the bulk modulus, above the floor.

        The chamber model (linear compressibility, dP = beta dV/V) holds only for pressures
        well below the bulk modulus; a load or supply that needs a pressure of the order of
        beta would compress a chamber by more than its volume.
        """
        beta = self.fluid.beta
        ps_max = self.supply.pr + max(self.psr.max(), self.supply.psr_nom)
        if ps_max > OIL_FRACTION * beta:
            raise ParameterError(
                f"supply pressure up to {ps_max:.4g} Pa is beyond {OIL_FRACTION:g} x fluid.beta "
                f"= {OIL_FRACTION * beta:.4g} Pa: the oil's linear compressibility does not hold "
                "there; raise fluid.beta or lower the supply (profiles.psr, supply.psr_nom)")
        f_max = max(abs(self.fr.min()), abs(self.fr.max()))
        a_min = min(self.jack.a1, self.jack.a2)
        if f_max / a_min > OIL_FRACTION * beta:
            raise ParameterError(
                f"profiles.fr up to {f_max:.4g} N on jack area {a_min:.4g} m^2 needs "
                f"{f_max / a_min:.4g} Pa, beyond {OIL_FRACTION:g} x fluid.beta = "
                f"{OIL_FRACTION * beta:.4g} Pa: the oil's linear compressibility does not hold "
                "there; lower the load or raise jack.a1/jack.a2 or fluid.beta")
        if self.fluid.p_cav >= self.supply.pr:
            raise ParameterError(
                f"the cavitation floor fluid.p_cav = {self.fluid.p_cav:.6g} Pa (gauge) is not "
                f"below the return pressure supply.pr = {self.supply.pr:g} Pa: lower fluid.p_cav "
                "or raise supply.pr")

    # ---- construction ------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scenario:
        """Build from the nested structure of a scenario file.

        The file changes only what it names: it starts from the paper's scenario, or from
        nothing (table defaults, zero command and load, PSR held at ``supply.psr_nom``) when
        ``[scenario] base = "none"``. Bare numbers that look like a unit mistake (``psr_nom =
        210``) give an :class:`~servovalve.units.ImplausibleValueWarning`.
        """
        if not isinstance(data, dict):
            raise ParameterError(f"a scenario must be a table (dict), got {type(data).__name__}")
        head = data.get("scenario", {})
        if not isinstance(head, dict):
            raise ParameterError("[scenario] must be a table (name, description, gains, base)")
        base = head.get("base", "paper")
        if base not in BASES:
            raise ParameterError(f"scenario.base = {base!r}: choose \"paper\" (start from the "
                                 "paper's scenario, the default) or \"none\" (start from the "
                                 "parameter-table defaults)")
        warn_implausible(data)
        # base chooses where the file starts; it is no value of the scenario itself
        data = {**data, "scenario": {k: v for k, v in head.items() if k != "base"}}
        if base == "paper":
            return default_scenario().updated(data)
        sc = cls().updated(data)
        if "psr" not in (data.get("profiles") or {}):  # hold the supply at its nominal value
            sc = dataclasses.replace(sc, psr=Profile.constant(sc.supply.psr_nom, "profiles.psr",
                                                              "Pa"))
        return sc

    def to_dict(self) -> dict[str, Any]:
        """Nested structure that :meth:`from_dict` reads back (a full, explicit scenario)."""
        d: dict[str, Any] = {
            "scenario": {"name": self.name, "description": self.description,
                         "gains": self.gains_mode, "base": "none"},
        }
        for sec in SECTIONS:
            if sec == "gains":
                if self.gains_overrides:
                    d["gains"] = dict(self.gains_overrides)
            else:
                d[sec] = getattr(self, sec).as_dict()
        if self.oil.active:  # derived from the named fluid, not written
            for k in ("rho", "mu", "beta"):
                del d["fluid"][k]
        d["profiles"] = {k: getattr(self, k).to_dict() for k in PROFILES}
        if self.temperature is not None:
            d["profiles"]["temperature"] = self.temperature.to_dict()
        return d

    def updated(self, overrides: dict[str, Any] | None = None, **sections: Any) -> Scenario:
        """Copy with overrides merged in (same nesting as the TOML file).

        Only the values named change; a profile named is replaced as a whole. Values may be
        numbers (SI) or quantity strings (``{"jack": {"mass": "20 kg"}}``).

        Examples
        --------
        >>> s = default_scenario().updated({"jack": {"mass": 20.0}}, numerics={"dt": 5e-6})
        """
        over = dict(overrides or {})
        over.update(sections)
        # replace only the tables named (each re-validated): batches build thousands of variants
        kw: dict[str, Any] = {}
        sheet = over.pop(DATASHEET, None)
        prov = dict(self.provenance)
        for sec, vals in over.items():
            if sec in SECTIONS and isinstance(vals, dict):
                for k in vals:  # a value written explicitly is the scenario's, not derived
                    prov[f"{sec}.{k}"] = WRITTEN
            if not isinstance(vals, dict):
                from ..params import where_is

                home = (f"{sec} belongs to [scenario]" if sec in SCENARIO_KEYS
                        else where_is(sec))
                raise ParameterError(
                    f"{sec} = {vals!r} is not a table: values go under their [section]"
                    + (f" ({home}: write it there)" if home else
                       f" (sections: {', '.join([*SECTIONS, 'scenario', 'profiles'])})"))
            if sec == "profiles":
                bad = sorted(set(vals) - set(PROFILES) - set(OPTIONAL_PROFILES))
                if bad:
                    raise ParameterError(f"unknown profile(s) profiles.{', profiles.'.join(bad)}; "
                                         f"known: {', '.join([*PROFILES, *OPTIONAL_PROFILES])}")
                for k, tab in vals.items():
                    if k in OPTIONAL_PROFILES:
                        kw[k] = None if tab is None else Profile.from_table(
                            tab, f"profiles.{k}", OPTIONAL_PROFILES[k][0])
                        continue
                    kw[k] = Profile.from_table(tab, f"profiles.{k}", PROFILES[k][0],
                                               check="profiles.psr" if k == "psr" else None)
            elif sec == "scenario":
                bad = sorted(set(vals) - set(SCENARIO_KEYS))
                if bad:
                    raise ParameterError(f"unknown key(s) scenario.{', scenario.'.join(bad)}; "
                                         f"known: {', '.join(SCENARIO_KEYS)}")
                if "base" in vals:
                    raise ParameterError(
                        f"scenario.base = {vals['base']!r} cannot change a scenario that exists: "
                        "it chooses what a scenario file starts from; write base = \"none\" "
                        "under [scenario] in the file (or build Scenario.from_dict)")
                for key, field_name in (("name", "name"), ("description", "description"),
                                        ("gains", "gains_mode")):
                    if key in vals:
                        kw[field_name] = str(vals[key])
            elif sec == "gains":
                SimplifiedGains._reject_unknown(vals)
                # validated now (one by one), not only when a valve is built
                tmp = SimplifiedGains().replace(**vals)
                kw["gains_overrides"] = {**self.gains_overrides,
                                         **{k: getattr(tmp, k) for k in vals}}
            elif sec in SECTIONS:
                kw[sec] = getattr(self, sec).replace(**vals)
            else:
                known = sorted(set(SECTIONS) | {"scenario", "profiles"})
                tip = f" (profiles go under [profiles.{sec}])" if sec in PROFILES else ""
                raise ParameterError(f"unknown scenario section(s) {sec}; "
                                     f"known: {', '.join(known)}{tip}")
        if prov != self.provenance:
            kw["provenance"] = prov
        sc = dataclasses.replace(self, **kw) if kw else self
        if sc.temperature is not None:
            sc = sc._check_temperature()
        if sc.oil.active or self.oil.active:
            sc = sc._with_oil(over.get("fluid") or {})
        if sheet is not None:
            written = {f"{sec}.{k}" for sec, vals in over.items() if sec in SECTIONS
                       for k in vals}
            sc = sc.with_datasheet(sheet, written=written)
        elif self.datasheet is not None and RATING_KEYS & {
                f"{sec}.{k}" for sec, vals in over.items() if sec in SECTIONS for k in vals}:
            sc = sc._rederive()
        return sc

    def with_numerics(self, numerics: Numerics, written: tuple[str, ...] = ()) -> Scenario:
        """:meth:`updated` of a change of ``[numerics]`` alone: this scenario with ``numerics``
        (validated by its own table), the names ``written`` tagged as written. The other tables
        are not validated again: no check of a scenario reads its numerics (a batch's step check
        makes one of these per run)."""
        if not isinstance(numerics, Numerics):
            raise ParameterError(f"numerics must be a Numerics, got {type(numerics).__name__}")
        sc = copy.copy(self)
        prov = dict(self.provenance)
        for k in written:
            prov[f"numerics.{k}"] = WRITTEN
        object.__setattr__(sc, "numerics", numerics)
        object.__setattr__(sc, "provenance", prov)
        return sc

    def with_datasheet(self, sheet: Any, written: set[str] | frozenset = frozenset()
                       ) -> Scenario:
        """Copy whose HF geometry and EHSV are derived from a data sheet (a
        :class:`~servovalve.datasheet.DataSheet` or a mapping of its fields), starting from this
        scenario's tables; the derived values get the provenance ``datasheet``.

        ``written``: parameters (``section.name``) the same input writes explicitly; a sheet
        that would derive one of them is over-determined (an error naming both).
        """
        from ..datasheet import DataSheet, derive, source_fields

        ds = sheet if isinstance(sheet, DataSheet) else DataSheet.from_dict(sheet)
        # over a valve already derived from a sheet, both are derived together (the new one's
        # fields first); what was written after the first keeps its value unless the new one
        # states it
        eff = _merged_sheet(self.datasheet, ds)
        fixed = {p for p in self._written_after_sheet() if not source_fields(ds, [p])}
        # a torque motor the user wrote is kept by a single stated frequency
        tm_given = "ehsv.w_tm" in written or self.provenance.get("ehsv.w_tm") == WRITTEN
        d = derive(eff, self.hf, self.rating_fluid(), self.supply, self.ehsv, fixed=fixed,
                   torque_motor_given=tm_given)
        clash = sorted(set(d.derived) & set(written))
        if clash:
            raise ParameterError(
                f"over-determined: {', '.join(clash)} written explicitly (in its section, or "
                f"by --set) and derived from "
                f"the data sheet ({', '.join(source_fields(eff, clash))}); keep one of them")
        return self._with_derived(d, eff)

    def _written_after_sheet(self) -> set[str]:
        """Parameters the kept sheet derives that were written after it (tagged ``scenario``:
        the sheet tagged what it derived ``datasheet``)."""
        if self.datasheet is None:
            return set()
        from ..datasheet import source_fields

        return {p for p, tag in self.provenance.items()
                if tag == WRITTEN and source_fields(self.datasheet, [p])}

    def _with_derived(self, d, sheet) -> Scenario:
        prov = dict(self.provenance)
        for name in d.derived:
            prov[name] = DATASHEET
        if {"hf.w", "hf.c_r"} & set(d.derived):
            # the simplified gains follow the derived geometry (unless the file overrides them)
            for g in ("gp", "gq"):
                if g not in self.gains_overrides:
                    prov[f"gains.{g}"] = DATASHEET
        return dataclasses.replace(self, hf=d.hf, ehsv=d.ehsv, provenance=prov, datasheet=sheet)

    def _rederive(self) -> Scenario:
        """The valve derived again from the kept data sheet, at this scenario's supply: its
        null leakage and pressure gain are stated at ``supply.psr_nom``. A derived parameter
        written after the sheet (tagged ``scenario``) keeps its value."""
        from ..datasheet import derive

        d = derive(self.datasheet, self.hf, self.rating_fluid(), self.supply, self.ehsv,
                   fixed=self._written_after_sheet(),
                   torque_motor_given=self.provenance.get("ehsv.w_tm") == WRITTEN)
        return self._with_derived(d, self.datasheet)

    def fluid_at(self, temperature: float) -> Fluid:
        """The ``[fluid]`` table with ρ, μ and β of the named fluid (``[oil]``) at
        ``temperature`` [K]: ρ and β at the chambers' null pressure PR + PSR_nom/2, β with the
        entrained air (:func:`servovalve.fluids.properties`). Without a named fluid, the table
        itself."""
        if not self.oil.active:
            return self.fluid
        from ..fluids import properties

        p = self.supply.pr + 0.5 * self.supply.psr_nom
        o = self.oil
        return self.fluid.replace(**properties(int(o.fluid), temperature, p, o.air, o.n_air))

    def _check_temperature(self) -> Scenario:
        """A temperature profile needs a named fluid and stays within its data; a constant one
        is ``oil.temperature``."""
        p = self.temperature
        if not self.oil.active:
            raise ParameterError("profiles.temperature needs a named fluid: set oil.fluid (e.g. "
                                 "\"MIL-PRF-5606H\"); the [fluid] table's constants do not "
                                 "depend on temperature")
        for t in (p.min(), p.max()):
            self.oil.replace(temperature=t)  # within the fluid's data, or a ParameterError
        if p.min() == p.max():
            return dataclasses.replace(self, oil=self.oil.replace(temperature=p.min()),
                                       temperature=None)
        return self

    def at_temperature(self, temperature: float) -> Scenario:
        """This scenario with the oil held at ``temperature`` [K] (no temperature profile): what
        :func:`~servovalve.bench.simulate` runs between two updates of a profile."""
        return dataclasses.replace(self, temperature=None).updated(
            oil={"temperature": float(temperature)})

    def check_constant_temperature(self, feature: str) -> None:
        """Refuse, naming ``feature``, a temperature that varies over the run: only
        :func:`~servovalve.bench.simulate` updates the oil during a run."""
        if self.temperature is not None:
            raise ParameterError(
                f"profiles.temperature varies over the run ({self.temperature.min():g} to "
                f"{self.temperature.max():g} K): {feature} takes the oil at one temperature; "
                "only simulate() updates it during a run (every oil.dt_update) — set "
                "oil.temperature instead")

    def rating_fluid(self) -> Fluid:
        """The oil the valve's stated figures hold at (a data sheet's, derived at
        ``oil.t_ref``); without a named fluid, the ``[fluid]`` table."""
        return self.fluid_at(self.oil.t_ref)

    def _with_oil(self, written: dict[str, Any]) -> Scenario:
        """This scenario with ``fluid.rho``, ``fluid.mu`` and ``fluid.beta`` derived from the
        named fluid at ``oil.temperature`` (tagged ``oil``); with the fluid switched off, the
        table's defaults again. ``written``: the ``[fluid]`` values the same input writes."""
        keys = ("rho", "mu", "beta")
        prov = dict(self.provenance)
        if not self.oil.active:  # switched off: the derived values go back to the table's
            derived = [k for k in keys if prov.get(f"fluid.{k}") == "oil"]
            for k in derived:
                del prov[f"fluid.{k}"]
            fl = self.fluid.replace(**{k: getattr(Fluid(), k) for k in derived})
            return dataclasses.replace(self, fluid=fl, provenance=prov)
        clash = sorted(f"fluid.{k}" for k in keys
                       if k in written or prov.get(f"fluid.{k}") == WRITTEN)
        if clash:
            raise ParameterError(
                f"over-determined: {', '.join(clash)} written explicitly and derived from the "
                f"named fluid oil.fluid = {self.oil.fluid:g} at oil.temperature; keep one of "
                "them (oil.fluid = 0 keeps the [fluid] table's constants)")
        for k in keys:
            prov[f"fluid.{k}"] = "oil"
        return dataclasses.replace(self, fluid=self.fluid_at(self.oil.temperature),
                                   provenance=prov)

    def parameter_rows(self, gains_mode: str | None = None) -> list[dict[str, Any]]:
        """Rows of ``servovalve params`` for this scenario: its values, with the provenance
        ``datasheet`` where a data sheet derived them; the gains are the derived valve's."""
        from ..params import parameter_rows

        comps = tuple(getattr(self, s) if s != "gains" else self.valve(gains_mode).gains
                      for s in SECTIONS)
        return parameter_rows(comps, self.provenance)

    # ---- checks ------------------------------------------------------------------------
    def run_size(self) -> RunSize:
        """Estimated size of one run of this scenario (steps, recorded rows, memory, time).

        Construction already refuses absurd sizes (:class:`~servovalve.params.Numerics`);
        batches multiply ``record_bytes`` by their number of runs.
        """
        return self.numerics.run_size()

    def advisories(self) -> list[str]:
        """Allowed but suspicious settings of this scenario, as messages."""
        out = list(self.numerics.advisories())
        lim = self.jack.xj_max
        peak = max(abs(self.com.min()), abs(self.com.max()))
        if peak > lim:
            out.append(f"profiles.com reaches {peak:g} m, beyond the end of travel jack.xj_max = "
                       f"{lim:g} m: the jack will sit at its stop (commands are in m; "
                       f"{peak * 1e3:g} mm was typed?)" if peak > 2 * lim else
                       f"profiles.com reaches {peak:g} m, beyond the end of travel "
                       f"jack.xj_max = {lim:g} m: the jack will sit at its stop")
        return out

    def check(self, *, warn: bool = True) -> list[str]:
        """Check the scenario as a whole before a run; return (and warn) the advisories.

        Every refusal (out-of-range values, unstable EHSV, a run of fewer than one step or of an
        absurd size, profiles out of bounds) already happened at construction as a
        :class:`~servovalve.params.ParameterError`; this adds the warnings worth showing once
        per run: long runs (with their estimated time), ``record_dt < dt``, a command beyond the
        jack's travel. Call it from the code that starts a run or a batch.

        Parameters
        ----------
        warn : bool
            Also emit each message as an :class:`~servovalve.params.InputWarning`.
        """
        msgs = self.advisories()
        if warn:
            for m in msgs:
                warnings.warn(m, InputWarning, stacklevel=2)
        return msgs

    # ---- derived -----------------------------------------------------------------------
    def valve(self, gains_mode: str | None = None) -> Valve:
        """The physical valve of this scenario, with its simplified gains resolved."""
        self.check_constant_temperature("Scenario.valve()")
        mode = gains_mode or self.gains_mode
        v = Valve.from_hf(self.hf, self.fluid, self.supply, gains=mode)
        if self.gains_overrides:
            v = Valve(v.geometry, v.fluid, v.supply, v.gains.replace(**self.gains_overrides))
        return v

    @property
    def n_steps(self) -> int:
        return int(round(self.numerics.t_end / self.numerics.dt))

    @property
    def rec_every(self) -> int:
        """Steps between recorded samples (a record_dt below dt records every step)."""
        return self.numerics.rec_every


#: Data-sheet fields that qualify one another: a later sheet stating one of a group replaces the
#: earlier sheet's whole group (a new rated flow is at its own drop, 70 bar unless stated).
_SHEET_GROUPS = (("rated_flow", "rated_dp"), ("null_leakage", "pressure_gain"),
                 ("f_90deg", "f_3db", "damping"), ("hysteresis", "threshold"))


def _merged_sheet(old, new):
    """The sheet a scenario keeps after ``new`` is applied over a valve derived from ``old``:
    the fields ``new`` states, and those of ``old`` in the groups ``new`` does not touch."""
    if old is None:
        return new
    from ..datasheet import DataSheet

    stated = new.given()
    keep = {k: v for k, v in old.given().items()
            if not any(k in g and stated.keys() & set(g) for g in _SHEET_GROUPS)}
    return DataSheet.from_dict({**keep, **stated})


def _bound(p: Profile, lo: float, hi: float, unit: str, why: str) -> None:
    bad = (p.v < lo) | (p.v > hi)
    if bad.any():
        from ..units import unit_hint

        k = int(bad.argmax())
        hint = unit_hint(float(p.v[k]), unit, lambda x: lo <= x <= hi)
        raise ParameterError(
            f"{p.name}: value {p.v[k]:g} {unit} (at t = {p.t[k]:g} s) is outside "
            f"[{lo:g}, {hi:g}] {unit} ({why})" + (f"; {hint}" if hint else "")
        )


def warn_implausible(data: dict[str, Any]) -> None:
    """Warn for bare numbers of a scenario file that look like a unit mistake."""
    from ..units import ImplausibleValueWarning, check_plausible, is_bare_number

    for sec, vals in data.items():
        if sec not in SECTIONS or not isinstance(vals, dict):
            continue
        for key, v in vals.items():
            bare = is_bare_number(v) or (isinstance(v, str) and _is_float(v))
            if bare:
                msg = check_plausible(f"{sec}.{key}", float(v), f"{sec}.{key}")
                if msg:
                    warnings.warn(msg, ImplausibleValueWarning, stacklevel=3)


def _is_float(text: str) -> bool:
    try:
        return math.isfinite(float(text))
    except ValueError:
        return False


#: Largest pressure, as a fraction of the bulk modulus, a scenario may need (supply or load).
OIL_FRACTION = 0.5


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Read a scenario TOML file (``None``: the paper's default scenario)."""
    if path is None:
        text = resources.files("servovalve.scenarios").joinpath("paper.toml").read_text()
        where = "paper.toml"
    else:
        p = Path(path)
        shipped = resources.files("servovalve.scenarios").joinpath(f"{p.name}.toml")
        if not p.is_file() and p.suffix == "" and p.parent == Path(".") and shipped.is_file():
            if p.name == "paper":
                return default_scenario()
            p = Path(str(shipped))
        if not p.is_file():
            raise ParameterError(f"scenario file {str(p)!r} does not exist")
        text = p.read_text()
        where = str(p)
    data = parse_toml(text, where)
    if path is None:
        return _paper(text)
    try:
        return Scenario.from_dict(data)
    except ParameterError as exc:
        raise type(exc)(f"{where}: {exc}") from None


@functools.lru_cache(maxsize=1)
def _paper(text: str) -> Scenario:
    # the shipped file is complete (base = "none"); parsed once, Scenario is immutable. Its
    # values keep their tables' tags: the file is the paper's set-up, not a user's change.
    return dataclasses.replace(Scenario.from_dict(tomllib.loads(text)), provenance={})


def default_scenario() -> Scenario:
    """The paper's scenario: position steps, a 4000 N load step, a supply dip (``paper.toml``).
    """
    return load_scenario(None)
