"""File-system helpers of the session writer: fsync (also in a thread of its own), ENOSPC, retrying open."""
from __future__ import annotations

import errno
import os
import time
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Callable

import h5py

from labrig.errors import DiskFullError, SessionError

from .format import _LIBVER


def _is_enospc(exc: BaseException) -> bool:
    if getattr(exc, "errno", None) == errno.ENOSPC:
        return True
    text = str(exc).lower()
    return "no space left" in text or "errno = 28" in text or "enospc" in text


def _one_line(exc: BaseException) -> str:
    """First line of an exception text (HDF5 messages span several lines)."""
    text = " ".join(str(exc).split("\n")[:2]).strip()
    return text[:300] or type(exc).__name__


def _disk_full(path: Path, what: str) -> DiskFullError:
    return DiskFullError(
        f"disk full while writing {what} of session {path}: free space, then run `labrig recover {path}`"
    )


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
