"""Crash-safe file output: a failed run never leaves a half-written file that looks complete.

Everything the package writes (CSV, Parquet, PNG, Markdown) goes through :func:`atomic_path` or
:func:`atomic_write`: the content is written to a temporary file in the destination directory
(same file system, so the final rename is atomic), flushed to disk and then moved over the target
with :func:`os.replace`. If the writer raises, the temporary file is removed and any previous
version of the target is left untouched.

The temporary name keeps the target's extension, so writers that infer the format from the file
name (``matplotlib.Figure.savefig``, ``pandas.DataFrame.to_parquet``) still work. A folder that
cannot be written is named in the error (with the file meant), never the temporary name.

:class:`OutputFolder` keeps the folder of a bench command (``simulate``, ``compare``, ``demo``)
holding that run's files only: a non-empty folder is refused unless ``force``, and ``force``
removes only files these commands write (listed in the folder's run record
:data:`RUN_RECORD`, or named as they name their outputs), refusing — before removing anything —
if the folder holds anything else.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

__all__ = ["atomic_path", "atomic_write", "OutputFolder", "OutputFolderError", "output_names",
           "RUN_RECORD", "read_toml", "parse_toml"]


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
    try:
        fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.",
                                        suffix=f".tmp{path.suffix}")
    except OSError as exc:
        # name the folder the user chose (and the file meant), not a random temporary name
        raise OSError(exc.errno, f"cannot write {path.name} in folder {str(path.parent)!r}: "
                      f"{exc.strerror or exc}") from None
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


# --------------------------------------------------------------------------------------------
# Output folders of the bench commands (simulate, compare, demo)
# --------------------------------------------------------------------------------------------

#: Record of the run that wrote an output folder (JSON: tool, command, version, complete, files).
RUN_RECORD = ".servovalve-run.json"
#: File names the bench commands write besides the per-model ones (see :func:`output_names`).
FIXED_OUTPUTS = ("characteristic.csv", "characteristic.png", "comparison.csv", "comparison.md",
                 "overlay.png", "p12_transient.png", "index.md")
#: Per-model outputs, ``{m}`` the lower-case model name.
MODEL_OUTPUTS = ("{m}.csv", "{m}.parquet", "{m}.png", "{m}_p12_transient.png")
# a temporary file of :func:`atomic_path` left by a killed run: ".<name>.<random>.tmp<.ext>"
_TEMP = re.compile(r"^\..+\.tmp(\.[A-Za-z0-9]+)?$")


class OutputFolderError(Exception):
    """An output folder cannot be used (not empty, not writable, holds foreign files)."""


def output_names(models: Iterable[str] | None = None) -> set[str]:
    """Every file name a bench command can write into its folder (the run record included)."""
    if models is None:
        from .valves.registry import model_names

        models = model_names()
    names = {RUN_RECORD, *FIXED_OUTPUTS}
    for m in models:
        names.update(p.format(m=m.lower()) for p in MODEL_OUTPUTS)
    return names


def _recorded_files(folder: Path) -> set[str]:
    """File names listed by the folder's run record (empty if there is none or it is unreadable)."""
    try:
        rec = json.loads((folder / RUN_RECORD).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return set()
    if not isinstance(rec, dict) or rec.get("tool") != "servovalve":
        return set()
    files = rec.get("files", [])
    # plain names only: a damaged or hand-edited record must not point outside the folder
    return {f for f in files if isinstance(f, str) and f and Path(f).name == f
            and f not in (".", "..")}


def _listing(names: Iterable[str], limit: int = 6) -> str:
    names = sorted(names)
    more = f", ... ({len(names)} in all)" if len(names) > limit else ""
    return ", ".join(names[:limit]) + more


def _check_writable(folder: Path) -> None:
    """Create and remove a probe file; a failure names the folder (not a temporary file)."""
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".servovalve-probe.", suffix=".tmp")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputFolderError(f"cannot write in output folder {str(folder)!r}: "
                                f"{exc.strerror or exc}") from None


def _jsonable(d: dict) -> dict:
    """A status dict for JSON: NaN (no failure time) as null."""
    return {k: (None if isinstance(v, float) and v != v else v) for k, v in d.items()}


class OutputFolder:
    """The folder of one bench run: it holds only that run's files.

    :meth:`open` refuses a non-empty folder unless ``force``; with ``force`` it first removes
    the files of a previous run — only files a bench command writes (those listed in the
    folder's :data:`RUN_RECORD`, any name in :func:`output_names`, and temporary files left by
    an interrupted atomic write). Anything else (a file servovalve does not write, a
    sub-folder) makes it refuse before removing anything, so ``--force`` can never delete a
    user's files. The run record lists the files written so far and says ``"complete": true``
    only once the command has finished; a run that failed half-way says ``false``.
    """

    def __init__(self, path: Path, command: str) -> None:
        self.path, self.command = path, command
        self.files: list[str] = []
        self.status: dict[str, dict] = {}

    @classmethod
    def open(cls, path: str | os.PathLike, command: str, force: bool = False,
             models: Iterable[str] | None = None) -> OutputFolder:
        """Create or check ``path`` for ``command`` (see the class docstring).

        Raises
        ------
        OutputFolderError
            One line naming the folder and what to do.
        """
        folder = Path(path)
        if folder.exists() and not folder.is_dir():
            raise OutputFolderError(f"output folder {str(folder)!r} exists and is not a folder")
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputFolderError(f"cannot create output directory {str(folder)!r}: "
                                    f"{exc.strerror or exc}") from None
        present = {p.name: p for p in folder.iterdir()}
        if present:
            if not force:
                raise OutputFolderError(
                    f"output folder {str(folder)!r} is not empty ({_listing(present)}); "
                    "choose another --out, or pass --force to replace the previous servovalve "
                    "output there")
            ours = output_names(models) | _recorded_files(folder)
            foreign = [n for n, p in present.items()
                       if (n not in ours and not _TEMP.match(n))
                       or (p.is_dir() and not p.is_symlink())]
            if foreign:
                raise OutputFolderError(
                    f"output folder {str(folder)!r} holds files servovalve did not write "
                    f"({_listing(foreign)}); --force removes only a previous servovalve "
                    "output: move them away or choose another --out (nothing was removed)")
            _check_writable(folder)
            # the record last: an interrupted clean-up still lists what is left
            for name in sorted(present, key=lambda n: n == RUN_RECORD):
                try:
                    present[name].unlink()
                except FileNotFoundError:
                    pass
                except OSError as exc:
                    raise OutputFolderError(f"cannot remove {str(present[name])!r} from the "
                                            f"output folder: {exc.strerror or exc}") from None
        _check_writable(folder)
        self = cls(folder, command)
        self._record(complete=False)
        return self

    def add(self, *paths: str | os.PathLike, status: dict[str, dict] | None = None) -> None:
        """Note files just written and, by model, the solver status of its runs (the run
        record is rewritten at once)."""
        for p in paths:
            name = Path(p).name
            if name not in self.files:
                self.files.append(name)
        self.status.update(status or {})
        self._record(complete=False)

    def finish(self) -> None:
        """Mark the run complete in its record."""
        self._record(complete=True)

    def _record(self, complete: bool) -> None:
        from . import __version__

        rec = {"tool": "servovalve", "command": self.command, "version": __version__,
               "complete": complete, "files": self.files,
               "status": {k: _jsonable(v) for k, v in self.status.items()}}
        atomic_write(self.path / RUN_RECORD, json.dumps(rec, indent=1) + "\n")


def parse_toml(text: str, where: str) -> dict:
    """TOML text as a dict; invalid TOML is a ParameterError naming ``where`` (a file)."""
    import tomllib

    from .params import ParameterError

    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ParameterError(f"{where}: not valid TOML: {e}") from None


def read_toml(path: str | Path, what: str) -> dict:
    """Read the TOML file ``path``; a missing file or invalid TOML is a ParameterError naming
    it (``what``: the kind of file, e.g. ``"limits"``)."""
    from .params import ParameterError

    p = Path(path)
    if not p.is_file():
        raise ParameterError(f"{what} file {str(p)!r} does not exist")
    return parse_toml(p.read_text(), str(p))
