"""Constants that scipy derives, kept on disk between processes, so a warm run needs no scipy.

A run packs a few constants that only scipy computes: the EHSV's exact discretisation (a matrix
exponential, :func:`servovalve.bench.ehsv.ehsv_discrete`) and a valve's null leakage (a bounded
search, :func:`servovalve.valves.hf.null_leakage`). Importing scipy for them costs a warm command
more than the run itself, and their inputs repeat from one process to the next. A function
decorated with :func:`disk_memo` is a pure function of floats (and tuples of floats) returning
a float or a tuple of floats; its results are stored beside the compiled kernels
(``<cache_root>/memo/<module>/<stamp>.json``, :func:`servovalve._jit.cache_root`), keyed by the
``repr`` of its arguments. The stamp is the compiled kernels' stamp of the function's module (a
hash of its sources, of every servovalve module it imports and of the versions of Python, numpy,
numba and llvmlite: :func:`servovalve._jit.source_stamp`) joined with scipy's version, so an
edit to the code or an upgrade never meets an old value. ``repr`` of a float and JSON's floats
round-trip exactly: a stored value is, bit for bit, the value the function computes. An
unreadable or malformed file is ignored (the value is computed again); one that cannot be
written leaves the in-process cache only.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["disk_memo", "MAX_ENTRIES"]

#: Values stored per function and stamp: beyond them (a study sweeping the valve) the values are
#: kept in the process only, so a file stays small and is rewritten a bounded number of times.
MAX_ENTRIES = 512
#: Values held in the process per function (the oldest is dropped first beyond it).
MAX_HELD = 4096


@functools.cache
def _stamp(module: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    from ._jit import source_stamp

    try:
        scipy = version("scipy")
    except PackageNotFoundError:
        scipy = "none"
    return f"{source_stamp(module)}-scipy{scipy}"


def _folder() -> Path:
    from ._jit import cache_root

    return cache_root() / "memo"


def _plain(value: Any) -> Any:
    """``value`` as JSON stores it: a float, or a (nested) list of floats."""
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    return float(value)


def _typed(value: Any) -> Any:
    """A value read back: lists become tuples again."""
    if isinstance(value, list):
        return tuple(_typed(v) for v in value)
    return float(value)


def _write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temp file + rename); nothing on an OS error.

    Not :func:`servovalve.io.atomic_write`: a module this one imports is a dependency of every
    kernel module that memoises, and ``io`` imports the model registry (hence every model), which
    would recompile those kernels at an edit of any model."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError:
        return
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except OSError:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def disk_memo(module: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator: keep the results of a pure function of floats on disk (see the module
    docstring); ``module`` is the dotted name of the module that defines it (whose sources, and
    those it imports, make the stamp).

    The decorated function has a ``cache_clear()`` that forgets the values held in the process
    (the file stays) and a ``path()`` that names its file.
    """

    def deco(fn: Callable[..., Any]) -> Callable[..., Any]:
        held: dict[str, Any] = {}
        loaded: list[bool] = [False]

        def path() -> Path:
            return _folder() / module / f"{fn.__qualname__}-{_stamp(module)}.json"

        def load() -> None:
            loaded[0] = True
            try:
                stored = json.loads(path().read_text())
            except (OSError, ValueError):
                return
            if isinstance(stored, dict):
                for k, v in stored.items():
                    try:
                        held.setdefault(k, _typed(v))
                    except (TypeError, ValueError):
                        continue

        def store(key: str, value: Any) -> None:
            p = path()
            try:
                stored = json.loads(p.read_text())  # another process may have added some
                if not isinstance(stored, dict):
                    stored = {}
            except (OSError, ValueError):
                stored = {}
            if len(stored) >= MAX_ENTRIES:
                return
            stored[key] = _plain(value)
            _write(p, json.dumps(stored))

        @functools.wraps(fn)
        def wrapper(*args: Any) -> Any:
            key = repr(args)
            if key in held:
                return held[key]
            if not loaded[0]:
                load()
                if key in held:
                    return held[key]
            value = _typed(_plain(fn(*args)))
            if len(held) >= MAX_HELD:
                del held[next(iter(held))]
            held[key] = value
            store(key, value)
            return value

        def cache_clear() -> None:
            held.clear()
            loaded[0] = False

        wrapper.cache_clear = cache_clear  # type: ignore[attr-defined]
        wrapper.path = path  # type: ignore[attr-defined]
        return wrapper

    return deco
