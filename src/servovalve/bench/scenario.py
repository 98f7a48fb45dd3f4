"""Scenarios: every bench parameter and the three input profiles, from TOML or Python.

A scenario file has one ``[section]`` per parameter table (``fluid``, ``supply``, ``hf``,
``gains``, ``ehsv``, ``controller``, ``jack``, ``numerics``; see ``servovalve params``), a
``[scenario]`` header (``name``, ``description``, ``gains = "analytic" | "fit"``) and
``[profiles.com|fr|psr]``. Only values that differ from the defaults need to be written.
Unknown sections or keys are errors naming the key. The paper's scenario ships with the package
(``paper.toml``) and is the default.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from ..params import (
    EHSV,
    Component,
    Controller,
    Fluid,
    HFGeometry,
    Jack,
    Numerics,
    ParameterError,
    SimplifiedGains,
    Supply,
)
from ..valves.registry import Valve
from .profiles import Profile

__all__ = ["Scenario", "load_scenario", "default_scenario", "SECTIONS"]

SECTIONS: dict[str, type[Component]] = {
    "fluid": Fluid, "supply": Supply, "hf": HFGeometry, "gains": SimplifiedGains,
    "ehsv": EHSV, "controller": Controller, "jack": Jack, "numerics": Numerics,
}
PROFILES = {"com": ("m", "position command"), "fr": ("N", "external load"),
            "psr": ("Pa", "supply minus return pressure")}
GAIN_MODES = ("analytic", "fit")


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
    com: Profile = field(default_factory=lambda: Profile.constant(0.0, "profiles.com", "m"))
    fr: Profile = field(default_factory=lambda: Profile.constant(0.0, "profiles.fr", "N"))
    psr: Profile = field(default_factory=lambda: Profile.constant(20e6, "profiles.psr", "Pa"))

    def __post_init__(self) -> None:
        if self.gains_mode not in GAIN_MODES:
            raise ParameterError(
                f"scenario.gains = {self.gains_mode!r}: choose one of {', '.join(GAIN_MODES)}"
            )
        SimplifiedGains._reject_unknown(self.gains_overrides)
        if self.psr.min() < 0:
            raise ParameterError(
                f"profiles.psr: supply pressure must be >= 0 Pa (min {self.psr.min():g} Pa)"
            )

    # ---- construction ------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scenario:
        """Build from the nested structure of a scenario file."""
        # the defaults, with every table of ``data`` applied by the one validating merge
        return cls().updated(data)

    def to_dict(self) -> dict[str, Any]:
        """Nested structure that :meth:`from_dict` reads back (a full, explicit scenario)."""
        d: dict[str, Any] = {
            "scenario": {"name": self.name, "description": self.description,
                         "gains": self.gains_mode},
        }
        for sec in SECTIONS:
            if sec == "gains":
                if self.gains_overrides:
                    d["gains"] = dict(self.gains_overrides)
            else:
                d[sec] = getattr(self, sec).as_dict()
        d["profiles"] = {k: getattr(self, k).to_dict() for k in PROFILES}
        return d

    def updated(self, overrides: dict[str, Any] | None = None, **sections: Any) -> Scenario:
        """Copy with overrides merged in (same nesting as the TOML file).

        Examples
        --------
        >>> s = default_scenario().updated({"jack": {"mass": 20.0}}, numerics={"dt": 5e-6})
        """
        over = dict(overrides or {})
        over.update(sections)
        # replace only the tables named (each re-validated): batches build thousands of variants
        kw: dict[str, Any] = {}
        for sec, vals in over.items():
            if not isinstance(vals, dict):
                raise ParameterError(f"override for [{sec}] must be a table (dict)")
            if sec == "profiles":
                bad = sorted(set(vals) - set(PROFILES))
                if bad:
                    raise ParameterError(f"unknown profile(s) profiles.{', profiles.'.join(bad)}; "
                                         f"known: {', '.join(PROFILES)}")
                for k, tab in vals.items():
                    kw[k] = tab if isinstance(tab, Profile) else _profile_from_table(
                        tab, f"profiles.{k}", PROFILES[k][0])
            elif sec == "scenario":
                bad = sorted(set(vals) - {"name", "description", "gains"})
                if bad:
                    raise ParameterError(f"unknown key(s) scenario.{', scenario.'.join(bad)}; "
                                         "known: name, description, gains")
                for key, field_name in (("name", "name"), ("description", "description"),
                                        ("gains", "gains_mode")):
                    if key in vals:
                        kw[field_name] = str(vals[key])
            elif sec == "gains":
                SimplifiedGains._reject_unknown(vals)
                kw["gains_overrides"] = {**self.gains_overrides, **vals}
            elif sec in SECTIONS:
                kw[sec] = getattr(self, sec).replace(**vals)
            else:
                known = sorted(set(SECTIONS) | {"scenario", "profiles"})
                raise ParameterError(f"unknown scenario section(s) {sec}; "
                                     f"known: {', '.join(known)}")
        return dataclasses.replace(self, **kw)

    # ---- derived -----------------------------------------------------------------------
    def valve(self, gains_mode: str | None = None) -> Valve:
        """The physical valve of this scenario, with its simplified gains resolved."""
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
        return max(1, int(round(self.numerics.record_dt / self.numerics.dt)))


def _profile_from_table(tab: Any, name: str, unit: str) -> Profile:
    if isinstance(tab, (int, float)) and not isinstance(tab, bool):
        return Profile.constant(float(tab), name, unit)
    if not isinstance(tab, dict):
        raise ParameterError(f"{name} must be a table with t/v or initial/steps")
    keys = set(tab)
    if keys == {"t", "v"}:
        return Profile(tab["t"], tab["v"], name, unit)
    if keys <= {"initial", "steps"} and "initial" in keys:
        return Profile.steps(float(tab["initial"]), tab.get("steps", []), name, unit)
    raise ParameterError(
        f"{name}: give either t = [...] and v = [...], or initial = x and steps = [[t, v], ...]"
        f" (got keys {', '.join(sorted(keys))})"
    )


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Read a scenario TOML file (``None``: the paper's default scenario)."""
    if path is None:
        text = resources.files("servovalve.scenarios").joinpath("paper.toml").read_text()
        where = "paper.toml"
    else:
        p = Path(path)
        if not p.is_file():
            raise ParameterError(f"scenario file {str(p)!r} does not exist")
        text = p.read_text()
        where = str(p)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ParameterError(f"{where}: not valid TOML: {e}") from None
    return Scenario.from_dict(data)


def default_scenario() -> Scenario:
    """The paper's scenario (SPEC §5.2)."""
    return load_scenario(None)
