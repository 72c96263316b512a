"""Follow a session that another process is recording (HDF5 SWMR) and feed a :class:`LiveSource`.

HDF5 cannot open a file a second time in the process that writes it: the recorder feeds its live view
in-process (:meth:`LiveSource.block`); this tailer is for ``labrig view FILE`` in another process.
"""
from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from labrig.live.source import LiveSource
from labrig.session import SessionReader

__all__ = ["SessionTailer", "POLL_S", "READ_SAMPLES"]

POLL_S = 0.25
#: samples read from the file per block (bounds the memory of a catch-up read)
READ_SAMPLES = 1 << 15


class SessionTailer(threading.Thread):
    """A thread that reads the new samples of a growing session and feeds them to ``source``.

    Parameters
    ----------
    path : session file (being recorded, or finished: then its last window is shown)
    source : the live view's source (:meth:`LiveSource.begin` is called here, in the caller's thread)
    poll_s : seconds between two looks at the file

    Raises
    ------
    SessionFormatError
        From opening the file (missing, not a session, damaged), in the caller's thread.
    """

    def __init__(self, path: str | Path, source: LiveSource, *, poll_s: float = POLL_S) -> None:
        super().__init__(name="labrig-live-tailer", daemon=True)
        self.path, self.source, self.poll_s = Path(path), source, float(poll_s)
        self.reader = SessionReader(self.path)
        self.names = list(self.reader.channels)
        source.begin(list(self.reader.channels.values()), self.reader.sample_period_s)
        back = source.ring.n_buckets * source.ring.bucket_samples
        self.position = max(0, self.reader.n_samples - back)  # start with the last window already recorded
        self._stop_event = threading.Event()
        self.error: Exception | None = None

    def stop(self) -> None:
        self._stop_event.set()
        self.join(timeout=5)

    def run(self) -> None:
        src = self.source
        try:
            while not self._stop_event.is_set():
                recording = self.reader.status == "recording"
                self.reader.refresh()
                self._read_new()
                if not recording:  # the writer had finished before this last read: all is in
                    src.finish(self.reader.status, self.reader.status_reason)
                    return
                self._stop_event.wait(self.poll_s)
        except Exception as exc:  # noqa: BLE001 - shown in the page, the viewer keeps serving
            self.error = exc
            src.warn(f"reading {self.path} stopped: {exc}")
            src.finish("unreadable", str(exc))
        finally:
            self.reader.close()

    def _read_new(self) -> None:
        n = self.reader.n_samples
        while self.position < n and not self._stop_event.is_set():
            a, b = self.position, min(n, self.position + READ_SAMPLES)
            data = self.reader.read(self.names, a, b, raw=True, mask_gaps=True)  # gap samples NaN
            counts = np.column_stack([data[name] for name in self.names])
            valid = ~np.isnan(counts).any(axis=1)
            raw = np.where(valid[:, None], counts, 0).astype(np.uint16)
            self.source.block(a, raw, valid, wait=True)
            self.position = b
