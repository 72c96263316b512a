"""Durability of a session being written: fsync rounds in a thread of their own, and a timer that keeps
flushing while no data arrives (a stalled device), so the power-loss window does not grow with the stall."""
from __future__ import annotations

import threading
import weakref
from concurrent.futures import Future
from pathlib import Path
from typing import Callable

from labrig.errors import SessionError

from .files import _disk_full, _fsync_path, _in_thread, _is_enospc, _one_line
from .journal import Journal


class _FsyncRounds:
    """Background fsync rounds of one session: the journal (then out of the page cache), then the file.

    At most one round runs at a time; :meth:`start` leaves a running round to finish and says so. The
    error of a finished round (DiskFullError or SessionError, naming the file) is raised by the next
    :meth:`start` or :meth:`wait`.
    """

    def __init__(self, journal: Journal, path: Path) -> None:
        self.journal, self.path = journal, path
        self._running: Future | None = None

    def start(self) -> bool:
        """Start a round now; False (nothing started) while the previous one still runs."""
        if self._running is not None:
            if not self._running.done():
                return False
            self.wait()
        self._running = _in_thread(self._round, "labrig-fsync")
        return True

    def wait(self) -> None:
        """Wait for the running round, if any, and raise its error."""
        running, self._running = self._running, None
        if running is not None:
            running.result()

    def _round(self) -> None:
        def journal() -> None:
            self.journal.sync()
            self.journal.drop_cached()

        for what, sync in (("the journal", journal), ("the session file", lambda: _fsync_path(self.path))):
            try:
                sync()
            except OSError as exc:
                if _is_enospc(exc):
                    raise _disk_full(self.path, what) from exc
                raise SessionError(f"cannot fsync {what} of session {self.path}: {_one_line(exc)}") from exc


class _FlushTimer:
    """Calls ``tick()`` on its owner every ``period_s`` from a daemon thread, until :meth:`stop` or
    until the owner has been garbage-collected (the thread holds only a weak reference to it)."""

    def __init__(self, owner: object, tick: Callable[[object], None], period_s: float) -> None:
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(weakref.ref(owner), tick, period_s),
                                        name="labrig-flush-timer", daemon=True)
        self._thread.start()

    def _run(self, ref: weakref.ref, tick: Callable[[object], None], period_s: float) -> None:
        while not self._stop.wait(period_s):
            owner = ref()
            if owner is None:
                return
            tick(owner)
            del owner

    def stop(self) -> None:
        """End the timer thread (waits for a tick in progress)."""
        self._stop.set()
        if threading.current_thread() is not self._thread:
            self._thread.join()
