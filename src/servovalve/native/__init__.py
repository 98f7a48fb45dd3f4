"""Native export: the bench step as C-callable object code, a C99 API and a native FMU.

``servovalve export`` (docs/native.md). Light: nothing here imports numba until an export is
built.
"""

from __future__ import annotations

__all__ = ["export_c", "export_native_fmu", "find_c_compiler", "NO_COMPILER"]

#: What to do when no C compiler is found (the export and the tests say it).
NO_COMPILER = ("no C compiler found (looked for $CC, cc, gcc, clang and `python -m ziglang cc`): "
               "install gcc or clang, or `pip install ziglang` (a self-contained C compiler)")


def find_c_compiler() -> list[str] | None:
    """The C compiler command to use: $CC, cc, gcc, clang, or zig's (``pip install ziglang``);
    None if there is none."""
    import os
    import shlex
    import shutil
    import sys

    cc = os.environ.get("CC")
    if cc and shutil.which(shlex.split(cc)[0]):
        return shlex.split(cc)
    for name in ("cc", "gcc", "clang"):
        if shutil.which(name):
            return [name]
    try:
        import ziglang  # noqa: F401
    except ImportError:
        return None
    return [sys.executable, "-m", "ziglang", "cc"]


def export_c(*args, **kwargs):
    """See :func:`servovalve.native.export.export_c`."""
    from .export import export_c as f

    return f(*args, **kwargs)


def export_native_fmu(*args, **kwargs):
    """See :func:`servovalve.native.export.export_native_fmu`."""
    from .export import export_native_fmu as f

    return f(*args, **kwargs)
