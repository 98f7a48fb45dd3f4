"""numba, with an on-disk cache that can never serve a stale kernel.

numba's own cache checks only the source file of the function it compiles: an edit in a helper
that a kernel inlines from another file is not noticed, and the old machine code is served. Here
every servovalve function is cached in a folder keyed by the package version and a hash of *all*
the package's Python sources, so any edit anywhere recompiles everything, and a fresh install or
an upgrade never meets an old cache. Import numba's decorators from this module (``from .._jit
import njit``) so that the locator is installed before the first function is decorated.

The cache folder is ``$NUMBA_CACHE_DIR/servovalve-<version>-<hash>`` when ``NUMBA_CACHE_DIR`` is
set, else ``__pycache__/numba-<version>-<hash>`` inside the package (the user-wide cache folder if
that is not writable).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numba
from numba import njit, prange, vectorize  # noqa: F401  (re-exported)
from numba.core import caching, config

__all__ = ["njit", "prange", "vectorize", "source_hash", "cache_dir"]

_PKG = Path(__file__).resolve().parent


def source_hash() -> str:
    """SHA-256 (first 16 hex digits) of every ``.py`` file of the package, in path order."""
    h = hashlib.sha256()
    for p in sorted(_PKG.rglob("*.py")):
        if "__pycache__" in p.parts:
            continue
        h.update(p.relative_to(_PKG).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("servovalve")
    except Exception:  # not installed (source checkout on sys.path)
        return "0"


_HASH = source_hash()
_TAG = f"{_version()}-{_HASH}-numba{numba.__version__}"


def cache_dir() -> Path:
    """Folder of this build's compiled kernels."""
    if config.CACHE_DIR:
        return Path(config.CACHE_DIR) / f"servovalve-{_TAG}"
    in_tree = _PKG / "__pycache__" / f"numba-{_TAG}"
    try:
        in_tree.mkdir(parents=True, exist_ok=True)
        probe = in_tree / ".write-probe"
        probe.touch()
        probe.unlink()
        return in_tree
    except OSError:
        from numba.misc.appdirs import AppDirs

        return Path(AppDirs(appname="numba", appauthor=False).user_cache_dir) / f"servovalve-{_TAG}"


class _PackageLocator(caching._CacheLocator):
    """Cache locator for the functions defined in this package (see the module docstring)."""

    _dir: Path | None = None

    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        rel = Path(py_file).resolve().relative_to(_PKG)
        if _PackageLocator._dir is None:
            _PackageLocator._dir = cache_dir()
        # one sub-folder per source file keeps same-named functions of two modules apart
        sub = rel.with_suffix("").as_posix().replace("/", ".")
        self._cache_path = str(_PackageLocator._dir / sub)

    def get_cache_path(self):
        return self._cache_path

    def get_source_stamp(self):
        return _HASH

    def get_disambiguator(self):
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func, py_file):
        try:
            Path(py_file).resolve().relative_to(_PKG)
        except ValueError:
            return None
        self = cls(py_func, py_file)
        try:
            self.ensure_cache_path()
        except OSError:
            return None
        return self


if _PackageLocator not in caching.CacheImpl._locator_classes:
    caching.CacheImpl._locator_classes.insert(0, _PackageLocator)
