"""The exclusive lock of a study folder: one process at a time works in it.

The lock is a file, ``.study.lock``, created exclusively (``O_CREAT | O_EXCL``) and holding the
owner's pid, host, start time and the process start time (to tell a reused pid apart). Checks
and take-overs by several processes are serialised by an ``flock`` of the folder, which the
kernel releases if a process dies, so two processes can never both take over a stale lock. A
lock whose owner no longer runs on this host is stale and taken over, with a notice; a live or
foreign-host owner makes the second process refuse, naming the owner.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import logging
import os
import socket
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from .spec import StudyError

__all__ = ["LOCK", "Notify", "lock_study", "lock_holder", "describe_holder", "ensure_dir",
           "utc_now"]

LOCK = ".study.lock"

#: Receives the notices of a study (a stale lock taken over, a damaged part to recompute).
Notify = Callable[[str], None]

log = logging.getLogger("servovalve.study")


def utc_now() -> str:
    """The current time, ISO 8601 in UTC, to the second."""
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


def ensure_dir(out: Path) -> None:
    """Create the study folder ``out`` if needed (one-line error if it cannot be)."""
    if out.exists() and not out.is_dir():
        raise StudyError(f"--out {str(out)!r} is a file, not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise StudyError(f"cannot create the output directory {out}: {e.strerror or e}"
                         ) from None


@contextlib.contextmanager
def _serialised(out: Path) -> Iterator[None]:
    """Serialise lock checks and take-overs between processes (flock on the folder itself,
    released by the kernel if the process dies)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: the O_EXCL create alone
        yield
        return
    fd = os.open(out, os.O_RDONLY)
    try:
        with contextlib.suppress(OSError):  # a file system without flock: O_EXCL alone
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _proc_start(pid: int) -> str | None:
    """Start time of a process (clock ticks since boot, Linux), to tell a reused pid apart."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[1].split()
    return None if fields[0] == "Z" else fields[19]  # a zombie is as good as dead


def _alive(holder: dict[str, Any]) -> bool | None:
    """Whether the lock's owner still runs (None: on another host, cannot tell)."""
    if holder.get("host") != socket.gethostname():
        return None
    pid = holder.get("pid")
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    started = holder.get("proc_start")
    now = _proc_start(pid)
    if Path("/proc/self/stat").exists() and now is None:
        return False  # zombie, or gone between the two checks
    return started is None or now is None or started == now


def _read_lock(path: Path) -> dict[str, Any] | None:
    """The lock's owner record; ``{}`` when the file exists but is unreadable."""
    try:
        holder = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return {}
    return holder if isinstance(holder, dict) else {}


def describe_holder(holder: dict[str, Any]) -> str:
    return (f"pid {holder.get('pid')} on host {holder.get('host')!s} "
            f"(since {holder.get('started')})")


def _take_over_or_refuse(out: Path, holder: dict[str, Any], notify: Notify) -> None:
    path = out / LOCK
    if not holder:  # its writer died between creating and filling it (we hold the flock)
        notify(f"taking over the unreadable lock file {path}")
        path.unlink()
        return
    alive = _alive(holder)
    if alive is False:
        notify(f"taking over the stale lock {path}: {describe_holder(holder)} is no longer running")
        path.unlink()
        return
    gone = "" if alive else f"; if that process is gone, delete {path}"
    raise StudyError(f"{out} is in use by another servovalve study: "
                     f"{describe_holder(holder)}; wait for it to finish{gone}")


@contextlib.contextmanager
def lock_study(out: Path, notify: Notify | None = None) -> Iterator[dict[str, Any]]:
    """Hold the exclusive lock of study folder ``out`` (created if needed) in the block.

    Raises
    ------
    StudyError
        Another live process holds the lock (naming its pid, host and start time).
    """
    notify = notify or log.warning
    ensure_dir(out)
    path = out / LOCK
    mine = {"pid": os.getpid(), "host": socket.gethostname(), "started": utc_now(),
            "proc_start": _proc_start(os.getpid()), "token": uuid.uuid4().hex}
    with _serialised(out):
        holder = _read_lock(path)
        if holder is not None:
            _take_over_or_refuse(out, holder, notify)
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:  # pragma: no cover - only without flock
            raise StudyError(f"{out} is in use by another servovalve study ({path})") from None
        except OSError as e:
            raise StudyError(f"cannot create the lock file {path}: {e.strerror or e} (is the "
                             "folder writable?)") from None
        with os.fdopen(fd, "w") as fh:
            fh.write(json.dumps(mine))
            fh.flush()
            os.fsync(fh.fileno())
    try:
        yield mine
    finally:
        with _serialised(out):
            if (_read_lock(path) or {}).get("token") == mine["token"]:
                path.unlink()


def lock_holder(out: Path) -> dict[str, Any] | None:
    """The owner of ``out``'s lock if it still runs (or may: another host), else None."""
    holder = _read_lock(Path(out) / LOCK)
    return holder if holder and _alive(holder) is not False else None
