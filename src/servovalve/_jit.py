"""numba, with an on-disk cache keyed per module on the sources its kernels can see.

numba's own cache checks only the source file of the function it compiles: an edit in a helper
that a kernel inlines from another file is not noticed, and the old machine code is served. Here
every function compiled from a servovalve module ``m`` is cached under a *stamp* of ``m``: a hash
of ``m``'s own file and of every servovalve module it imports, transitively, together with the
versions of the package, Python, numba, llvmlite and numpy. An edit to a helper changes the stamp
of every module that can inline it, and nothing else: an edit to the CLI or the plotting code
(which no kernel module imports) recompiles nothing. Import numba's decorators from this module
(``from .._jit import njit``) so that the locator is installed before the first function is
decorated.

What counts as an import (:func:`module_imports`): every ``import`` / ``from … import`` of the
module, at any depth (also inside functions), relative ones resolved, ``from pkg import name``
counting the submodule ``pkg.name`` if there is one, else ``pkg`` (whose ``__init__`` defines the
name; a package's ``__init__`` that only re-exports its submodules is then no dependency of a
module that imports one of them); and every string constant that
names a servovalve module (``"servovalve.formulations.sq"``), because registries name the
modules they load with :func:`importlib.import_module` (the formulation table and its compile-time
dispatch do). Over-counting costs a recompile; under-counting could serve a stale kernel.

Where: ``<root>/<module>/<stamp>/`` with ``<root>`` = ``$NUMBA_CACHE_DIR/servovalve`` when
``NUMBA_CACHE_DIR`` is set, else the user cache directory (``platformdirs``, e.g.
``~/.cache/servovalve/numba``), outside the installed package, so reinstalling it or installing
an extra keeps the cache. A stamp folder holds only code compiled from one set of sources, so a
kernel compiled from other sources is never in it; numba's index stores the stamp too and
discards entries of another stamp. The folders of a module's old stamps are pruned when a new one
is made: the :data:`KEEP` most recently used ones stay (two checkouts or branches in turn stay
warm), and so does any used within :data:`KEEP_RECENT` seconds (another process may be using it).

Formulations registered at run time from outside the package (e.g. a toy model in a test) are
compiled into package kernels through the dispatch on their kernel code. A kernel signature that
holds the code of such a formulation as a literal (or a function that closes over it, as the
entry points do) is cached under a key that includes a hash of
that formulation's source file (or not cached, if it has none), so an edit to it is never served
stale either. Functions defined outside the package are cached by numba's own locators.

Shipped code: the package holds the compiled code of the commands a new user runs first
(``servovalve/_compiled/<module>/<stamp>/``, numba's cache files compiled for numba's generic
CPU of the target triple; built by :mod:`servovalve._shipped`). When the user cache has no code
for a function of module ``m``, the folder of ``m``'s current stamp in the package is read the
same way (the index key with the generic CPU in place of the host's); an edited tree or other
versions have other stamps and never meet it. It is read, never copied into the user cache.
``SERVOVALVE_SHIPPED=0`` turns it off (every function then compiles for the host as before).
"""

from __future__ import annotations

import ast
import functools
import hashlib
import json
import os
import platform
import shutil
import sys
import tempfile
import time
import types as _pytypes
from pathlib import Path

import llvmlite
import numba
import numpy
from numba import prange, vectorize  # noqa: F401  (re-exported)
from numba.core import caching, config, types
from numba.core.dispatcher import Dispatcher
from numba.np.ufunc.ufuncbuilder import UFuncDispatcher

__all__ = ["njit", "prange", "vectorize", "module_imports", "module_deps", "source_stamp",
           "cache_root", "shipped_root", "KEEP", "KEEP_RECENT", "SHIPPED", "SHIPPED_CPU",
           "SHIPPED_TRIPLES", "variant", "python_twin"]

_PKG = Path(__file__).resolve().parent
_NAME = "servovalve"

#: Stamp folders of one module kept however old (the most recently used ones).
KEEP = 4
#: Stamp folders used within this many seconds are never pruned [s].
KEEP_RECENT = 3600.0
#: Folder of the package holding the shipped compiled code (``<module>/<stamp>/``).
SHIPPED = "_compiled"
#: The CPU the shipped code is compiled for (numba's ``NUMBA_CPU_NAME``): any CPU of its triple.
SHIPPED_CPU = "generic"
#: Target triples the shipped code exists for.
SHIPPED_TRIPLES = ("x86_64-unknown-linux-gnu",)


def _module_file(name: str, root: Path) -> Path | None:
    """Source file of servovalve module ``name`` under package folder ``root``, or None."""
    parts = name.split(".")
    if parts[0] != _NAME:
        return None
    base = root.joinpath(*parts[1:])
    for p in (base.with_suffix(".py"), base / "__init__.py"):
        if p.is_file():
            return p
    return None


def module_imports(name: str, root: Path = _PKG) -> set[str]:
    """The servovalve modules that module ``name`` imports directly (see the module docstring).

    Parameters
    ----------
    name : str
        Dotted module name, e.g. ``"servovalve.bench.kernel"``.
    root : Path
        Folder of the ``servovalve`` package whose sources are read.
    """
    path = _module_file(name, root)
    if path is None:
        return set()
    st = path.stat()
    return set(_module_imports(name, root, path, st.st_mtime_ns, st.st_size))


@functools.lru_cache(maxsize=4096)
def _module_imports(name: str, root: Path, path: Path, mtime_ns: int, size: int) -> frozenset:
    # memoised on the file's mtime and size as well, so that an edit is seen in one process
    src = path.read_bytes()
    key = hashlib.sha256(b"v2\0%s\0%d\0" % (name.encode(), path.name == "__init__.py") + src)
    key = key.hexdigest()[:24]
    names = _import_graph().get(key)
    if names is None:
        names = _import_graph()[key] = _candidates(name, path.name == "__init__.py", src)
        _import_graph.dirty = True
    out = set()
    for m in names:
        pkg, sep, sub = m.partition(":")  # "pkg:name" from ``from pkg import name``
        if sep:
            m = f"{pkg}.{sub}" if _module_file(f"{pkg}.{sub}", root) is not None else pkg
        if m != name and _module_file(m, root) is not None:
            out.add(m)
    return frozenset(out)


def _candidates(name: str, is_package: bool, src: bytes) -> list[str]:
    """Every dotted name that module ``name`` (source ``src``) may import (see the module
    docstring), whether a module of that name exists or not; ``from pkg import x`` as
    ``"pkg:x"`` (resolved against the files by :func:`_module_imports`)."""
    package = name if is_package else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith(_NAME))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith(_NAME):
                out.update(f"{target}:{a.name}" for a in node.names)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            if node.value.startswith(_NAME + ".") and node.value.isascii():
                out.add(node.value)
    return sorted(out)


def _graph_file() -> Path:
    return cache_root() / "imports.json"


def _import_graph() -> dict[str, list[str]]:
    """Imports of each module source, by a hash of that source: parsing every module on each
    start would cost more than the rest of the import."""
    if _import_graph.graph is None:
        try:
            _import_graph.graph = json.loads(_graph_file().read_text())
        except (OSError, ValueError):
            _import_graph.graph = {}
    return _import_graph.graph


_import_graph.graph = None
_import_graph.dirty = False
#: Entries of the import graph file kept (the newest).
_GRAPH_ENTRIES = 2000


def _save_import_graph() -> None:
    if not _import_graph.dirty:
        return
    _import_graph.dirty = False
    graph = dict(list(_import_graph.graph.items())[-_GRAPH_ENTRIES:])
    try:
        path = _graph_file()
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "w") as fh:
            json.dump(graph, fh)
        os.replace(tmp, path)
    except OSError:
        pass


def module_deps(name: str, root: Path = _PKG) -> list[str]:
    """Module ``name`` and every servovalve module it imports, transitively, sorted."""
    seen = {name}
    todo = [name]
    while todo:
        for dep in module_imports(todo.pop(), root):
            if dep not in seen:
                seen.add(dep)
                todo.append(dep)
    return sorted(m for m in seen if _module_file(m, root) is not None)


def _versions() -> str:
    try:
        from importlib.metadata import version

        pkg = version(_NAME)
    except Exception:  # not installed (a source tree on sys.path)
        pkg = "0"
    return (f"{_NAME} {pkg}; python {platform.python_version()} {sys.implementation.cache_tag}"
            f"{getattr(sys, 'abiflags', '')}; numba {numba.__version__}; "
            f"llvmlite {llvmlite.__version__}; numpy {numpy.__version__}")


_VERSIONS = _versions()


def source_stamp(name: str, root: Path = _PKG, versions: str | None = None) -> str:
    """Stamp (16 hex digits) of the kernels compiled from module ``name``: a SHA-256 of the
    versions (package, Python, numba, llvmlite, numpy; ``versions`` instead when given, "" for a
    stamp of the sources alone) and of the path and bytes of every module of
    :func:`module_deps`."""
    h = hashlib.sha256((_VERSIONS if versions is None else versions).encode())
    for mod in module_deps(name, root):
        path = _module_file(mod, root)
        st = path.stat()
        h.update(b"\0" + mod.encode() + b"\0" + _file_digest(path, st.st_mtime_ns, st.st_size))
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=4096)
def _file_digest(path: Path, mtime_ns: int, size: int) -> bytes:
    return hashlib.sha256(path.read_bytes()).digest()


def cache_root() -> Path:
    """Folder holding the compiled kernels of every servovalve module (one sub-folder each)."""
    if config.CACHE_DIR:
        return Path(config.CACHE_DIR) / _NAME
    from platformdirs import user_cache_dir

    return Path(user_cache_dir(_NAME, appauthor=False)) / "numba"


def _usable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
        return True
    except OSError:
        return False


def _prune(module_dir: Path, keep: Path) -> None:
    """Remove the stamp folders of ``module_dir`` beyond :data:`KEEP` that have not been used for
    :data:`KEEP_RECENT` seconds (``keep`` is the one in use)."""
    try:
        dirs = [d for d in module_dir.iterdir() if d.is_dir() and d != keep]
        dirs.sort(key=lambda d: d.stat().st_mtime, reverse=True)
    except OSError:
        return
    now = time.time()
    for d in dirs[KEEP - 1:]:
        try:
            if now - d.stat().st_mtime > KEEP_RECENT:
                shutil.rmtree(d, ignore_errors=True)
        except OSError:
            pass


_STAMPS: dict[str, str] = {}
_DIRS: dict[str, Path | None] = {}


def _stamp_dir(module: str) -> Path | None:
    """The folder of module ``module``'s kernels for the current sources, made, marked as used
    and its old siblings pruned once per process; None if no folder is writable."""
    if module not in _DIRS:
        stamp = _STAMPS.setdefault(module, source_stamp(module))
        _save_import_graph()
        tmp = Path(tempfile.gettempdir()) / f"{_NAME}-numba-{getattr(os, 'getuid', lambda: 0)()}"
        d = None
        for root in (cache_root(), tmp):
            cand = root / module / stamp
            if _usable(cand):
                d = cand
                try:
                    os.utime(cand)  # its mtime says when it was last used (for the pruning)
                except OSError:
                    pass
                _prune(cand.parent, cand)
                break
        _DIRS[module] = d
    return _DIRS[module]


def _module_name(py_file: str) -> str | None:
    """Dotted name of the servovalve module whose source is ``py_file``, or None."""
    try:
        rel = Path(py_file).resolve().relative_to(_PKG)
    except ValueError:
        return None
    parts = list(rel.with_suffix("").parts)
    if parts and parts[-1] == "__init__":
        parts.pop()
    return ".".join([_NAME, *parts])


class _PackageLocator(caching._CacheLocator):
    """Cache locator for the functions defined in this package (see the module docstring)."""

    def __init__(self, py_func, module: str, path: Path):
        self._lineno = py_func.__code__.co_firstlineno
        self._module = module
        self._cache_path = str(path)

    def get_cache_path(self):
        return self._cache_path

    def get_source_stamp(self):
        return _STAMPS[self._module]

    def get_disambiguator(self):
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func, py_file):
        module = _module_name(py_file)
        if module is None:
            return None
        path = _stamp_dir(module)
        if path is None:  # nowhere to write: numba's own locators decide
            return None
        return cls(py_func, module, path)


if _PackageLocator not in caching.CacheImpl._locator_classes:
    caching.CacheImpl._locator_classes.insert(0, _PackageLocator)


def _external_key(sig, py_func=None) -> tuple | None:
    """Sources of the run-time registered formulations from outside the package whose kernel
    code is a literal of ``sig`` or an integer the function ``py_func`` closes over (the entry
    points hold their code so): () if none, None if one has no source file (do not cache)."""
    forms = getattr(sys.modules.get(f"{_NAME}.formulations"), "FORMULATIONS", None)
    if not forms:
        return ()
    args = getattr(sig, "args", sig)  # a ufunc's cache is given a Signature
    literals = {a.literal_value for a in args if isinstance(a, types.IntegerLiteral)}
    for cell in getattr(py_func, "__closure__", None) or ():
        try:
            value = cell.cell_contents
        except ValueError:  # an empty cell
            continue
        if type(value) is int:
            literals.add(value)
    if not literals:
        return ()
    key = []
    for f in forms.values():
        mod = getattr(f, "module", "")
        if not isinstance(mod, str) or mod.startswith(_NAME + "."):
            continue
        codes = {getattr(f, "kind", None)} | {s[1] for s in getattr(f, "schemes", ())}
        if not codes & literals:
            continue
        src = getattr(sys.modules.get(mod), "__file__", None)
        if not src or not os.path.isfile(src):
            return None
        with open(src, "rb") as fh:
            key.append((mod, hashlib.sha256(fh.read()).hexdigest()))
    return tuple(sorted(key))


def shipped_root() -> Path:
    """Folder of the compiled code shipped in the package (see the module docstring)."""
    return _PKG / SHIPPED


def _shipped_enabled() -> bool:
    return os.environ.get("SERVOVALVE_SHIPPED", "1").strip() != "0"


def _shipped_magic(codegen) -> tuple | None:
    """The target description the shipped code of this host was compiled for (the host's triple,
    numba's generic CPU, no extra features), or None when there is none for this host."""
    triple = codegen.magic_tuple()[0]
    return (triple, SHIPPED_CPU, "") if triple in SHIPPED_TRIPLES else None


class _PackageFunctionCache(caching.FunctionCache):
    """numba's function cache whose index key also covers run-time registered formulations,
    with the compiled code shipped in the package behind it (read when the user cache has none)."""

    def _index_key(self, sig, codegen):
        ext = _external_key(sig, self._py_func)
        base = super()._index_key(sig, codegen)
        return base if ext == () else (*base, ext)

    def _shipped(self, sig, codegen):
        """(shipped index file of this function's module and stamp, key) or None."""
        if not _shipped_enabled():
            return None
        magic = _shipped_magic(codegen)
        module = self._impl.locator._module
        folder = shipped_root() / module / _STAMPS[module]
        if magic is None or not folder.is_dir():
            return None
        key = self._index_key(sig, codegen)
        key = (key[0], magic, *key[2:])
        return caching.IndexDataCacheFile(str(folder), self._impl.filename_base,
                                          _STAMPS[module]), key

    def shipped_keys(self, codegen) -> list:
        """Index keys (host-side, as :meth:`_index_key` makes them) of the shipped overloads."""
        if not _shipped_enabled() or _shipped_magic(codegen) is None:
            return []
        module = self._impl.locator._module
        folder = shipped_root() / module / _STAMPS[module]
        if not folder.is_dir():
            return []
        idx = caching.IndexDataCacheFile(str(folder), self._impl.filename_base, _STAMPS[module])
        host = codegen.magic_tuple()
        return [(k[0], host, *k[2:]) for k in idx._load_index()]

    def load_overload(self, sig, target_context):
        if _external_key(sig, self._py_func) is None:
            return None
        data = super().load_overload(sig, target_context)
        if data is None:
            data = self._load_shipped(sig, target_context)
        return data

    def _load_shipped(self, sig, target_context):
        found = self._shipped(sig, target_context.codegen())
        if found is None:
            return None
        data = found[0].load(found[1])
        return None if data is None else self._impl.rebuild(target_context, data)

    def save_overload(self, sig, data):
        if _external_key(sig, self._py_func) is None:
            return
        super().save_overload(sig, data)


def _adopt_cache(cache) -> None:
    if type(cache) is caching.FunctionCache and isinstance(cache._impl.locator, _PackageLocator):
        cache.__class__ = _PackageFunctionCache


def _adopt(disp):
    _adopt_cache(getattr(disp, "_cache", None))
    return disp


_ufunc_enable_caching = UFuncDispatcher.enable_caching


def _enable_ufunc_caching(self):
    # a ufunc with explicit signatures compiles as it is built, inside numba.vectorize: its
    # cache is adopted here, where numba makes it
    _ufunc_enable_caching(self)
    _adopt_cache(self.cache)


if UFuncDispatcher.enable_caching is not _enable_ufunc_caching:
    UFuncDispatcher.enable_caching = _enable_ufunc_caching


def njit(*args, **kws):
    """:func:`numba.njit`, with the package's cache (see the module docstring)."""
    res = numba.njit(*args, **kws)
    if isinstance(res, Dispatcher):
        return _adopt(res)

    def wrap(fn):
        return _adopt(res(fn))

    return wrap


def variant(disp: Dispatcher, tag: str, replace: dict | None = None, **options) -> Dispatcher:
    """Another compiled function of ``disp``'s Python function: compiled with ``options`` in
    place of ``disp``'s (e.g. ``fastmath=``), the module globals named in ``replace`` seen as the
    given objects (a variant calling the variants of its callees), and cached under its own name
    ``<qualname>__<tag>``.

    A separate dispatcher is needed: numba keys a dispatcher's compiled code by signature alone,
    and a callee that does not set an option inherits it from the caller that compiles it first,
    so one dispatcher called from callers of two option sets would serve one set's code to both.
    Nothing is compiled here (the variant compiles, or loads from the cache, on its first call).
    """
    f = disp.py_func
    scope = dict(f.__globals__)  # the module's globals as they are now (the module is loaded)
    scope.update(replace or {})
    fn = _pytypes.FunctionType(f.__code__, scope, f.__name__, f.__defaults__, f.__closure__)
    fn.__qualname__ = f"{f.__qualname__}__{tag}"
    fn.__doc__ = f.__doc__
    fn.__kwdefaults__ = f.__kwdefaults__
    opts = {k: v for k, v in disp.targetoptions.items() if k != "nopython"}  # njit's own
    return njit(cache=disp._cache is not None and not isinstance(disp._cache, caching.NullCache),
                **{**opts, **options})(fn)


class _TwinGlobals(dict):
    """The globals of a function's Python twin: its module's, each jitted function read as its
    own twin (:func:`python_twin`)."""

    def __init__(self, base: dict):
        super().__init__()
        self._base = base

    def __getitem__(self, name):
        value = self._base[name]  # a KeyError goes on to the builtins
        return python_twin(value) if isinstance(value, Dispatcher) else value


@functools.cache
def python_twin(fn):
    """The interpreted twin of jitted function ``fn``: its Python source run by the interpreter,
    every jitted function it calls read as its twin in turn, so that one scalar evaluation
    loads no compiled code (and does not initialise numba's target, whose first call costs a
    process more than the rest of a warm run). For plain floats the operations are the
    compiled code's, in the same order and IEEE double (the kernels compile without fast-math),
    so the value is the same. Where the interpreter refuses an IEEE operation the compiled code
    does (a division by zero, a domain error, an overflow: numpy's error model gives inf or
    NaN), the compiled function gives the value. A function using compiled-only constructs
    (intrinsics such as :func:`servovalve._branch.rare`) raises. A plain Python function's twin
    reads the jitted functions it calls as their twins; anything else is returned as it is."""
    import types as _types

    if isinstance(fn, Dispatcher):
        py = fn.py_func
    elif isinstance(fn, _types.FunctionType):
        py = fn
    else:
        return fn
    interpreted = type(py)(py.__code__, _TwinGlobals(py.__globals__), py.__name__,
                           py.__defaults__, py.__closure__)

    @functools.wraps(py)
    def twin(*args):
        try:
            return interpreted(*args)
        except (ZeroDivisionError, OverflowError, ValueError):
            return fn(*args)

    return twin
