"""The virtual servovalve test stand (docs/rig.md).

``run_rig(model, ...)`` puts one valve model on the stand and runs the standard tests of SAE
ARP490 and ISO 10770-1/-2 — no-load flow (rated flow, flow gain, linearity, symmetry, hysteresis,
null bias), threshold, internal leakage, pressure gain, load curves, frequency response and step
response — and returns a :class:`RigResult` with named quantities, raw curves and figures one
call away (``result.plot()``, ``result.write(out)``).

Importing this package compiles nothing; the compiled kernels load (or compile once, cached on
disk) on the first test run.
"""

from __future__ import annotations

__all__ = ["run_rig", "RigResult", "RigSettings", "TEST_ORDER", "parse_tests", "load_limits",
           "check_limits"]


def __getattr__(name: str):
    if name in ("run_rig", "RigResult", "parse_tests", "REQUIRED_QUANTITIES"):
        from . import core

        return getattr(core, name)
    if name in ("RigSettings", "TEST_ORDER"):
        from . import procedures

        return getattr(procedures, name)
    if name in ("load_limits", "check_limits"):
        from . import limits

        return getattr(limits, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
