"""What the CLI calls: serve a live view around a recording, or around a session another process records."""
from __future__ import annotations

import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator, TypeVar

from labrig.live.server import LiveServer
from labrig.live.source import DEFAULT_WINDOW_S, LiveSource

__all__ = ["live_view", "record_live", "view_session", "LINGER_S"]

#: seconds the page keeps being served after a recording ends, so that it shows the final state
LINGER_S = 1.0

R = TypeVar("R")


def _stderr(line: str) -> None:
    sys.stderr.write(line + "\n")
    sys.stderr.flush()


@contextmanager
def live_view(source: LiveSource, port: int = 0, *, announce: Callable[[str], None] = _stderr,
              linger_s: float = 0.0) -> Iterator[LiveServer]:
    """Serve ``source`` while the block runs; ``announce`` gets the one line ``live view: URL``."""
    server = LiveServer(source, port)  # UsageError for a taken port, before anything starts
    source.start()
    server.start()
    announce(f"live view: {server.url}")
    try:
        yield server
    finally:
        if linger_s > 0:
            time.sleep(linger_s)
        server.close()
        source.stop()


def record_live(record: Callable[[LiveSource], R], *, port: int = 0, title: str = "",
                window_s: float = DEFAULT_WINDOW_S, announce: Callable[[str], None] = _stderr) -> R:
    """Run ``record(source)`` — an acquisition given ``monitor=source`` and ``progress=source.progress``
    (or a chain with it) — with its live view served until it ends (and :data:`LINGER_S` after).

    The recording's result is returned unchanged; its ``status``/``reason`` are shown in the page.
    """
    source = LiveSource(window_s=window_s, title=title)
    with live_view(source, port, announce=announce, linger_s=LINGER_S), source.capture_warnings():
        try:
            result = record(source)
        except BaseException as exc:
            source.finish("failed", str(exc) or type(exc).__name__)
            raise
        source.finish(getattr(result, "status", "complete"), getattr(result, "reason", ""))
    return result


def chain(*callbacks: Callable[[Any], None] | None) -> Callable[[Any], None]:
    """One progress callback calling each of ``callbacks`` (None ones left out) in turn."""
    chosen = [c for c in callbacks if c is not None]

    def call(p: Any) -> None:
        for c in chosen:
            c(p)

    return call


def view_session(path: str | Path, *, port: int = 0, window_s: float = DEFAULT_WINDOW_S,
                 announce: Callable[[str], None] = _stderr, duration_s: float | None = None) -> str:
    """Serve the live view of session ``path`` (being recorded by another process, read through SWMR,
    or finished) until Ctrl-C, SIGTERM or ``duration_s``; returns the session's last status.

    Raises
    ------
    SessionFormatError
        The file is missing, not a session or damaged (before anything is served).
    """
    import signal
    import threading

    from labrig.live.tail import SessionTailer

    source = LiveSource(window_s=window_s, title=str(path))
    tailer = SessionTailer(path, source)
    done = threading.Event()
    old = None
    if threading.current_thread() is threading.main_thread():
        old = signal.signal(signal.SIGTERM, lambda *_: done.set())
    try:
        with live_view(source, port, announce=announce):
            tailer.start()
            finished_said = False
            t0 = time.monotonic()
            try:
                while not done.wait(0.2):
                    if not finished_said and not tailer.is_alive():
                        announce(f"{path}: recording {source.status}; the view stays open until Ctrl-C")
                        finished_said = True
                    if duration_s is not None and time.monotonic() - t0 >= duration_s:
                        break
            except KeyboardInterrupt:
                pass
            tailer.stop()
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)
    return source.status
