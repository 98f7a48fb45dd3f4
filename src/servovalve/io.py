"""Crash-safe file output: a failed run never leaves a half-written file that looks complete.

Everything the package writes (CSV, Parquet, PNG, Markdown) goes through :func:`atomic_path` or
:func:`atomic_write`: the content is written to a temporary file in the destination directory
(same file system, so the final rename is atomic), flushed to disk and then moved over the target
with :func:`os.replace`. If the writer raises, the temporary file is removed and any previous
version of the target is left untouched.

The temporary name keeps the target's extension, so writers that infer the format from the file
name (``matplotlib.Figure.savefig``, ``pandas.DataFrame.to_parquet``) still work.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

__all__ = ["atomic_path", "atomic_write"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success move it over ``path``.

    Parameters
    ----------
    path : str or PathLike
        Final destination. Its directory must exist.

    Yields
    ------
    tmp : Path
        Where to write. It already exists (empty) and has the same extension as ``path``.

    Examples
    --------
    >>> with atomic_path("out/fig.png") as tmp:        # doctest: +SKIP
    ...     fig.savefig(tmp)
    """
    path = Path(path)
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.",
                                    suffix=f".tmp{path.suffix}")
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:  # the writer may have closed its handle without syncing
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def atomic_write(path: str | os.PathLike,
                 content: str | bytes | Callable[[Path], object],
                 encoding: str = "utf-8") -> Path:
    """Write ``content`` to ``path`` atomically.

    Parameters
    ----------
    path : str or PathLike
        Destination; its directory must exist.
    content : str, bytes or callable
        Text (written with ``encoding``), bytes, or a callback ``writer(tmp_path)`` that writes
        the file itself, e.g. ``lambda p: fig.savefig(p, dpi=150)`` or ``df.to_csv``.
    encoding : str
        Text encoding for ``str`` content.

    Returns
    -------
    path : Path
        The destination path.
    """
    with atomic_path(path) as tmp:
        if isinstance(content, bytes):
            tmp.write_bytes(content)
        elif isinstance(content, str):
            tmp.write_text(content, encoding=encoding)
        elif callable(content):
            content(tmp)
        else:
            raise TypeError("content must be str, bytes or a callable, "
                            f"not {type(content).__name__}")
    return Path(path)
