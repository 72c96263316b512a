"""The live-writer marker ``<file>.lock``: which process records a session, and whether it still runs.

The lock is taken with ``O_CREAT | O_EXCL``: of any number of writers started at once on one path,
exactly one creates it; the others are refused and remove nothing (they made nothing).
"""
from __future__ import annotations

import json
import os
import socket
import time
from pathlib import Path

from labrig.errors import SessionError

from .files import _is_enospc, _no_room, _one_line
from .format import _dumps, journal_path, lock_path

#: A lock that cannot be parsed yet is counted as alive for this long (s): its writer may be between
#: creating it and writing its content.
_YOUNG_LOCK_S = 5.0


def _proc_start_ticks(pid: int) -> int | None:
    """Start time of process ``pid`` in clock ticks since boot (Linux), None if unknown."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            data = fh.read()
        fields = data[data.rindex(b")") + 2 :].split()
        if fields[0] == b"Z":  # zombie: dead, not yet reaped
            return -1
        return int(fields[19])
    except (OSError, ValueError, IndexError):
        return None


def _lock_info(path: Path) -> dict | None:
    """The content of ``<path>.lock`` (None when missing or not parseable)."""
    try:
        info = json.loads(lock_path(path).read_text())
        int(info["pid"])
        return info
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _writer_alive(path: Path) -> bool:
    """True when ``<path>.lock`` names a process that is still running (or is being written right now)."""
    info = _lock_info(path)
    if info is None:
        try:  # created a moment ago, its content still on the way?
            return time.time() - lock_path(path).stat().st_mtime < _YOUNG_LOCK_S
        except OSError:
            return False
    pid = int(info["pid"])
    if info.get("host") not in (None, socket.gethostname()):
        return True  # cannot check a process on another host: assume it is alive
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    ticks = _proc_start_ticks(pid)
    if ticks == -1:
        return False
    if ticks is not None and info.get("start_ticks") is not None and ticks != info["start_ticks"]:
        return False  # PID reused by another process
    return True


def _check_free(path: Path) -> None:
    """SessionError unless a new session may be written at ``path``: no live writer, no file, no journal."""
    file, journal = path.exists(), journal_path(path).exists()  # first: a writer makes its lock before them
    if _writer_alive(path):
        raise SessionError(f"{path} is being recorded by another process ({lock_path(path)})")
    if file:
        raise SessionError(f"{path} already exists: choose a new session file name")
    if journal:
        raise _journal_exists(path)


def _journal_exists(path: Path) -> SessionError:
    return SessionError(f"{journal_path(path)} exists (an unrecovered session?): run `labrig recover {path}` "
                        "or move it away")


def _take_lock(path: Path, started_utc: str) -> Path:
    """Create ``<path>.lock`` exclusively and write this process's identity into it; returns its path.

    Raises
    ------
    SessionError
        Another writer holds the lock (or left it behind); nothing is removed.
    DiskFullError
        No room for the lock (the partly written lock, which this call made, is removed).
    """
    lp = lock_path(path)
    content = _dumps({"pid": os.getpid(), "host": socket.gethostname(), "start_ticks": _proc_start_ticks(os.getpid()),
                      "started_utc": started_utc}).encode()
    try:
        fd = os.open(lp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        if _writer_alive(path):
            raise SessionError(f"{path} is being recorded by another process ({lp})") from None
        info = _lock_info(path) or {}
        raise SessionError(f"{lp} was left by a writer that is no longer running (pid {info.get('pid', '?')}): "
                           f"run `labrig recover {path}` if the session exists, else delete the lock") from None
    except OSError as exc:
        if _is_enospc(exc):
            raise _no_room(path) from exc
        raise SessionError(f"cannot create {lp}: {_one_line(exc)}") from exc
    try:
        view = memoryview(content)
        while view:
            view = view[os.write(fd, view):]
    except OSError as exc:
        os.close(fd)
        lp.unlink(missing_ok=True)  # ours: O_EXCL made it
        if _is_enospc(exc):
            raise _no_room(path) from exc
        raise SessionError(f"cannot write {lp}: {_one_line(exc)}") from exc
    os.close(fd)
    return lp
