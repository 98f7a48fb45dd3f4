"""``run_rig``: put one valve model on the virtual test stand and collect what it measures."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..params import EHSV, ParameterError
from ..valves.registry import Valve, ValveModel, get_model
from .procedures import (
    TEST_ORDER,
    Context,
    Quantity,
    RigSettings,
    TestOutcome,
    applicability,
    caveat,
    context_reason,
    run_test,
)

__all__ = ["RigResult", "run_rig", "parse_tests", "REQUIRED_QUANTITIES", "stated_figures",
           "STATED_RTOL"]

#: The headline quantities of rig.csv (test, quantity, unit).
REQUIRED_QUANTITIES = (
    ("no_load", "rated_flow", "m^3/s"), ("no_load", "flow_gain", "m^3/(s A)"),
    ("no_load", "linearity", "%"), ("no_load", "symmetry", "-"),
    ("no_load", "hysteresis", "%"), ("threshold", "threshold", "%"),
    ("no_load", "null_bias", "%"), ("leakage", "null_leakage", "m^3/s"),
    ("pressure_gain", "pressure_gain", "Pa/A"), ("frequency", "f_3db", "Hz"),
    ("frequency", "f_90deg", "Hz"), ("step", "t90", "s"),
)


#: Data-sheet field -> the stand's quantity that reads it (same unit).
SHEET_QUANTITIES = {"rated_flow": "rated_flow", "null_leakage": "null_leakage",
                    "f_90deg": "f_90deg", "f_3db": "f_3db", "hysteresis": "hysteresis",
                    "threshold": "threshold", "null_bias": "null_bias",
                    "pressure_gain": "pressure_gain"}

#: A stand reading further than this from the sheet's figure is flagged [-]: a catalogue rounds
#: to two significant figures, and a hysteresis loop of a few % moves the rated flow by half of it
STATED_RTOL = 0.05


def stated_figures(sheet, settings: RigSettings) -> dict[str, float]:
    """The figures of data sheet ``sheet`` the stand reads, by quantity name (SI or %).

    The rated flow is compared only when the stand's rated drop is the sheet's (70 bar unless
    the sheet states ``rated_dp``); the null leakage and pressure gain are at the stand's supply,
    which is the scenario's ``supply.psr_nom``, as the sheet states them.
    """
    from ..datasheet import RATED_DP_DEFAULT

    if sheet is None:
        return {}
    given = sheet.given()
    out = {q: float(given[f]) for f, q in SHEET_QUANTITIES.items() if f in given}
    dp = given.get("rated_dp", RATED_DP_DEFAULT)
    if "rated_flow" in out and not math.isclose(dp, settings.rated_dp, rel_tol=1e-9):
        del out["rated_flow"]
    return out


def parse_tests(text: str | None) -> list[str]:
    """``"all"`` (or None) or a comma-separated list of test names, in rig order."""
    if text is None or text.strip().lower() == "all":
        return list(TEST_ORDER)
    names = [t.strip().lower().replace("-", "_") for t in text.split(",") if t.strip()]
    alias = {"noload": "no_load", "flow": "no_load", "pressure": "pressure_gain",
             "load_curves": "load", "frequency_response": "frequency", "bode": "frequency",
             "step_response": "step", "internal_leakage": "leakage"}
    out = []
    for n in names:
        n = alias.get(n, n)
        if n not in TEST_ORDER:
            raise ParameterError(f"unknown rig test {n!r}; choose from {', '.join(TEST_ORDER)} "
                                 "or 'all'")
        if n not in out:
            out.append(n)
    return [t for t in TEST_ORDER if t in out]


@dataclass
class RigResult:
    """Everything one rig run measured.

    Attributes
    ----------
    model : str
        Valve model name.
    outcomes : dict[str, TestOutcome]
        Per test: quantities, raw curves (``outcome.curves``, equal-length columns) and notes.
    skipped : dict[str, str]
        Tests not run, with the reason (a test that has no meaning for this model).
    settings : RigSettings
        The stand settings.
    psr : float
        Supply minus return of the tests other than the no-load flow [Pa].
    seconds : float
        Wall-clock time of the run [s].
    """

    model: str
    outcomes: dict[str, TestOutcome]
    skipped: dict[str, str]
    settings: RigSettings
    psr: float
    imax: float
    ehsv: EHSV
    valve: Valve
    seconds: float = 0.0
    caveats: dict[str, str] = field(default_factory=dict)
    spool_model: str = ""
    stated: dict[str, float] = field(default_factory=dict)

    def deviations(self) -> dict[str, tuple[float, float, float]]:
        """Per stated figure the stand measured: (stand value, stated value, deviation)
        [SI or %]. The deviation is relative, (stand − stated)/stated; for a figure stated as 0
        (a null bias of 0 % rated current) it is the reading as a fraction of rated current."""
        out = {}
        for name, want in self.stated.items():
            try:
                got = self.value(name)
            except KeyError:
                continue
            if want != 0.0:
                d = (got - want) / want
            elif self.unit(name) == "%":
                d = got / 100.0
            else:
                d = math.inf if got != 0.0 else 0.0
            out[name] = (got, want, d)
        return out

    @property
    def quantities(self) -> list[Quantity]:
        """Every measured quantity, in test order."""
        return [q for o in self.outcomes.values() for q in o.quantities]

    def value(self, name: str, test: str | None = None) -> float:
        """The value of quantity ``name`` (SI or %, see :meth:`unit`); KeyError if not measured.
        """
        for q in self.quantities:
            if q.name == name and (test is None or q.test == test):
                return q.value
        raise KeyError(f"quantity {name!r} was not measured"
                       + (f" (tests run: {', '.join(self.outcomes)})" if self.outcomes else ""))

    def unit(self, name: str) -> str:
        for q in self.quantities:
            if q.name == name:
                return q.unit
        raise KeyError(name)

    def __getitem__(self, name: str) -> float:
        return self.value(name)

    def curves(self, test: str) -> dict[str, np.ndarray]:
        """Raw curves of ``test`` (columns with units in their names)."""
        return self.outcomes[test].curves

    def to_frame(self):
        """Long-form :class:`pandas.DataFrame` ``test, quantity, value, unit``."""
        import pandas as pd

        return pd.DataFrame([(q.test, q.name, q.value, q.unit) for q in self.quantities],
                            columns=["test", "quantity", "value", "unit"])

    def plot(self, test: str | None = None, path: str | Path | None = None):
        """Data-sheet figure of ``test`` (None: all figures in one page); returns the figure."""
        from . import figures

        return figures.plot(self, test, path)

    def check(self, limits) -> list:
        """Pass/fail of each limit (a list of :class:`~.limits.Limit`, a limits TOML path or
        its parsed dict)."""
        from .limits import check_limits, load_limits, parse_limits

        if isinstance(limits, (str, Path)):
            limits = load_limits(limits)
        elif isinstance(limits, dict):
            limits = parse_limits(limits)
        return check_limits(self, limits)

    def write(self, out: str | Path, limits=None, plot: bool = True) -> list[Path]:
        """Write rig.csv, one CSV of raw curves per test, the figures and report.md to ``out``
        (with ``limits``, also limits.csv and the verdicts in the report)."""
        from .report import write_outputs

        checks = self.check(limits) if limits is not None else None
        return write_outputs(self, Path(out), checks, plot=plot)


def run_rig(model: str | ValveModel = "HF", valve: Valve | None = None, ehsv: EHSV | None = None,
            tests: str | list[str] | None = None, settings: RigSettings | None = None,
            scenario=None, strict: bool = False, datasheet=None, coil=None) -> RigResult:
    """Run the standard servovalve tests on one valve model.

    Parameters
    ----------
    model : str or ValveModel
        Registry name (``"HF"``, ``"SQ"``, ``"C5q"``, ...).
    valve : Valve, optional
        The valve; default the scenario's (or ``Valve.from_hf()``).
    ehsv : EHSV, optional
        The torque motor / spool stage; default the valve's own (a valve from a data sheet has
        one), else the scenario's, else ``EHSV()``.
    tests : str or list of str, optional
        ``"all"`` (default) or names from :data:`~servovalve.rig.procedures.TEST_ORDER`.
    settings : RigSettings, optional
        Stand settings (rated drop, sweep ranges...).
    scenario : Scenario, optional
        Takes the valve, EHSV and supply from a bench scenario.
    strict : bool
        With ``True`` a requested test that has no meaning for the model raises
        :class:`~servovalve.params.ParameterError`; otherwise it is skipped with its reason (a
        test named explicitly in ``tests`` is always strict).
    datasheet : DataSheet, optional
        The sheet the valve was derived from (default: the scenario's): its figures are put
        beside the stand's readings (:meth:`RigResult.deviations`), and the rated flow is
        measured at its ``rated_dp`` unless ``settings`` says otherwise.
    coil : Coil, optional
        The torque-motor coil and its amplifier (default: the scenario's): when on, every test
        drives the EHSV through it, and the ``coil`` test (ISO 10770 electrical tests: coil
        resistance, inductance, the current loop's bandwidth) runs.

    Returns
    -------
    RigResult

    Examples
    --------
    >>> from servovalve.rig import run_rig
    >>> rig = run_rig("SQ", tests="no_load,frequency")
    >>> rig.to_frame()                                 # test, quantity, value, unit
    >>> rig.plot("frequency")
    >>> rig.write("rig-out")                           # rig.csv, curves, figures, report.md
    """
    m = get_model(model)
    if scenario is not None:
        valve = valve or scenario.valve()
        ehsv = ehsv or valve.ehsv or scenario.ehsv
        coil = coil or scenario.coil
    valve = valve or Valve.from_hf()
    # a valve from a data sheet carries its own EHSV
    ehsv = ehsv or getattr(valve, "ehsv", None) or EHSV()
    if datasheet is None and scenario is not None:
        datasheet = getattr(scenario, "datasheet", None)
    if settings is None:
        dp = datasheet.given().get("rated_dp") if datasheet is not None else None
        settings = RigSettings() if dp is None else RigSettings(rated_dp=float(dp))
    explicit = tests is not None and not (isinstance(tests, str) and tests.lower() == "all")
    names = parse_tests(tests if isinstance(tests, str) or tests is None else ",".join(tests))
    ctx = Context(m, valve, ehsv, settings, coil)
    if not math.isfinite(ctx.psr) or ctx.psr <= 0:
        raise ParameterError(f"rig supply {ctx.psr!r} Pa must be > 0")
    t0 = time.perf_counter()
    outcomes: dict[str, TestOutcome] = {}
    skipped: dict[str, str] = {}
    caveats: dict[str, str] = {}
    for n in names:
        reason = applicability(n, m)
        if reason is None and context_reason(n, ctx):  # a set-up without it: skipped
            if explicit:
                raise ParameterError(context_reason(n, ctx))
            skipped[n] = context_reason(n, ctx)
            continue
        if reason:
            if strict or explicit:
                raise ParameterError(reason)
            skipped[n] = reason
            continue
        outcomes[n] = run_test(n, ctx)
        c = caveat(n, m)
        if c:
            caveats[n] = c
    spool = (f"the bench's compiled EHSV step (order {ehsv.order:g}, hysteresis "
             f"{ehsv.hysteresis:g} %, threshold {ehsv.threshold:g} %)")
    return RigResult(m.name, outcomes, skipped, settings, ctx.psr, ctx.imax, ehsv, valve,
                     time.perf_counter() - t0, caveats, spool,
                     stated_figures(datasheet, settings))
