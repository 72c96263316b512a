"""File-system helpers of the session writer: fsync (also in a thread of its own), ENOSPC, retrying open."""
from __future__ import annotations

import errno
import os
import re
import time
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Callable

import h5py

from labrig.errors import DiskFullError, SessionError

from .format import _LIBVER


# HDF5's file driver reports the system error in its message as a field ``errno = N`` (a number, not the
# localised strerror text). h5py >= 3.2 copies it into ``OSError.errno`` -- but only when the error maps to
# OSError: a failed flush of HDF5's metadata cache arrives as ``RuntimeError("Can't flush cache (file write
# failed: ..., errno = 28, ...)")`` with no ``errno`` attribute (measured with h5py 3.16 / HDF5 2.0 on a full
# tmpfs, tests/test_session.py::test_enospc_is_recognised_by_errno). For those the field is read from the text.
_HDF5_ERRNO_FIELD = re.compile(r"\berrno = (\d+)\b")


def _errno_of(exc: BaseException) -> int | None:
    """The system errno behind ``exc``: ``exc.errno``, else the ``errno = N`` field of an HDF5 driver message."""
    code = getattr(exc, "errno", None)
    if isinstance(code, int):
        return code
    if isinstance(exc, (OSError, RuntimeError)):
        match = _HDF5_ERRNO_FIELD.search(str(exc))
        if match:
            return int(match.group(1))
    return None


def _is_enospc(exc: BaseException) -> bool:
    """True for "no space left on device" (ENOSPC) and "disk quota exceeded" (EDQUOT), by errno."""
    return _errno_of(exc) in _NO_SPACE


_NO_SPACE = frozenset(code for code in (errno.ENOSPC, getattr(errno, "EDQUOT", None)) if code is not None)


def _one_line(exc: BaseException) -> str:
    """First line of an exception text (HDF5 messages span several lines)."""
    text = " ".join(str(exc).split("\n")[:2]).strip()
    return text[:300] or type(exc).__name__


def _disk_full(path: Path, what: str) -> DiskFullError:
    return DiskFullError(
        f"disk full while writing {what} of session {path}: free space, then run `labrig recover {path}`"
    )


def _free_bytes(path: Path) -> int | None:
    """Bytes free for unprivileged writes on the file system of ``path`` (None if unknown)."""
    try:
        st = os.statvfs(path.parent if str(path.parent) else ".")
    except OSError:
        return None
    return st.f_bavail * st.f_frsize


def _no_room(path: Path) -> DiskFullError:
    """Disk full before anything was recorded (the lock, the journal's header, the empty file)."""
    return DiskFullError(f"disk full: no room to create session {path}; free space, then start the recording again")


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _in_thread(fn: Callable[[], None], name: str) -> Future:
    """Run ``fn()`` in a thread of its own now; ``.result()`` on the returned future waits and re-raises.

    For fsyncs: the disk writes back one file while this thread works on another.  One short-lived
    single-thread executor per call, so that rounds never queue behind each other.
    """
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=name)
    try:
        return pool.submit(fn)
    finally:
        pool.shutdown(wait=False)


def _tolerant(tolerant: bool, wait: Callable[[], None]) -> None:
    """``wait()``; with ``tolerant`` (closing after a reported disk-full error) its I/O error is
    ignored, so that a failed session still gets its final status."""
    try:
        wait()
    except (OSError, SessionError):
        if not tolerant:
            raise


def _fsync_dir(path: Path) -> None:
    try:
        _fsync_path(path.parent if str(path.parent) else Path("."))
    except OSError:
        pass

class _open_retry:
    """h5py.File that retries briefly when another process holds the HDF5 file lock."""

    def __init__(self, path: Path, mode: str, attempts: int = 40):
        self.path, self.mode, self.attempts = path, mode, attempts
        self.f: h5py.File | None = None

    def __enter__(self) -> h5py.File:
        last: Exception | None = None
        for _ in range(self.attempts):
            try:
                self.f = h5py.File(self.path, self.mode, libver=_LIBVER)
                return self.f
            except (OSError, RuntimeError) as exc:
                if _is_enospc(exc) or "lock" not in str(exc).lower():
                    raise
                last = exc
                time.sleep(0.025)
        # a non-SWMR reader keeps the lock: attributes can still be written safely without it
        try:
            self.f = h5py.File(self.path, self.mode, libver=_LIBVER, locking=False)
            return self.f
        except Exception:  # noqa: BLE001 - the locking error is the one to report
            raise last from None  # type: ignore[misc]

    def __exit__(self, *exc) -> None:
        if self.f is not None:
            self.f.close()
