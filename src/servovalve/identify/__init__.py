"""Parameter identification: fit any model's parameters to a measured record.

>>> from servovalve.identify import identify                          # doctest: +SKIP
>>> fit = identify("run.csv", model="C5q", free=["jack.mass", "jack.cj"])
>>> fit.values, fit.ci, fit.status
>>> fit.plot("overlay"); fit.write("fit-out")

See docs/identify.md for the method, the intervals and how to read the warnings.
"""

from .core import FitError, identify
from .data import Measurements, load_measurements
from .result import FitResult

__all__ = ["identify", "FitResult", "FitError", "Measurements", "load_measurements"]


def _callable_module() -> None:
    # ``servovalve.identify(data, ...)`` calls :func:`identify` (the package is also a module of
    # names: ``from servovalve.identify import identify, FitResult``)
    import sys
    import types

    class _Module(types.ModuleType):
        def __call__(self, *args, **kwargs):
            return identify(*args, **kwargs)

    sys.modules[__name__].__class__ = _Module


_callable_module()
