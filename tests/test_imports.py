"""Every relative import in the package names something that exists.

Imports inside functions (the package imports its heavy parts lazily) are not executed by the
tests of other features until their code path runs; a module moved or a name renamed would
otherwise surface only as an ImportError in front of a user.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
from pathlib import Path

import servovalve

PKG = Path(servovalve.__file__).resolve().parent


def _relative_imports():
    for f in sorted(PKG.rglob("*.py")):
        parts = ("servovalve", *f.relative_to(PKG).with_suffix("").parts)
        pkg = ".".join(parts[:-1])  # a module's package; for __init__.py the package itself
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = importlib.util.resolve_name("." * node.level + (node.module or ""), pkg)
                for alias in node.names:
                    yield f"{f.relative_to(PKG)}:{node.lineno}", base, alias.name


def test_every_relative_import_resolves():
    missing = []
    for where, base, name in _relative_imports():
        mod = importlib.import_module(base)
        if not hasattr(mod, name):
            try:
                importlib.import_module(f"{base}.{name}")
            except ImportError:
                missing.append(f"{where}: {base}.{name}")
    assert not missing, "imports of names that do not exist:\n" + "\n".join(missing)
