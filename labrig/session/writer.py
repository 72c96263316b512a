"""SessionWriter: one session, SWMR HDF5 file plus crash journal."""
from __future__ import annotations

import os
import struct
import threading
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import h5py
import numpy as np

from labrig.errors import DiskFullError, SessionError
from labrig.rig import SAMPLE_PERIOD_NS, Conditions

from .closing import _Closing
from .columns import _block_columns, _ChannelColumns, _check_block
from .files import (
    _disk_full,
    _fsync_dir,
    _free_bytes,
    _is_enospc,
    _no_room,
    _one_line,
)
from .format import (
    _LIBVER,
    _add_gap_row,
    ChannelSpec,
    _check_layout,
    _create_layout,
    _dumps,
    _session_meta,
    _time_scale,
    journal_path,
)
from .journal import _BLOCK_HEAD, _GAP_HEAD, Journal, _pack_truth
from .lock import _check_free, _journal_exists, _take_lock
from .sync import _FlushTimer, _FsyncRounds


class SessionWriter(_Closing):
    """Write one session: SWMR HDF5 file plus crash journal.

    Parameters
    ----------
    path : str or PathLike
        New session file (must not exist; neither may ``<file>.journal``).
    channels : sequence of ChannelSpec
        Channels in the column order of the blocks given to :meth:`append`.
    sample_period_ns : int
        Sample period in ns (default 244 000 ns).
    rig, conditions : dict, optional
        Rig description and test conditions (:class:`labrig.rig.Conditions` or a dict of ``speed_rpm``,
        ``clearance_mm``, ``coupler``); stored as JSON attributes, the conditions also as flat attributes.
        An unknown condition (``None``, :meth:`Conditions.unknown`) is JSON ``null`` and has no flat attribute.
    operator, notes : str
    transport_urls : sequence of str
    simulated : bool
    devices : dict, optional
        Identification per stream (stream name -> JSON-able dict).
    event_names : sequence of str
        Event series that :meth:`add_events` may fill (datasets must exist before SWMR).
    journal : bool
        Keep the crash journal (strongly recommended; without it :func:`recover` cannot work).
    flush_interval_s : float
        Longest time (s) between HDF5 flush + journal fsync while appending.
    chunk_samples : int
        HDF5 chunk length (samples) of the channel datasets.
    """

    #: Free space (bytes) kept in reserve on the session's file system: below it the writer
    #: stops with DiskFullError *before* HDF5 itself hits ENOSPC, so the file can still be
    #: closed cleanly.  Set to 0 (per instance) to rely on ENOSPC alone.
    reserve_bytes: int = 1 << 20

    def __init__(
        self,
        path: str | os.PathLike,
        channels: Sequence[ChannelSpec],
        *,
        sample_period_ns: int = SAMPLE_PERIOD_NS,
        rig: dict | None = None,
        conditions: Conditions | dict | None = None,
        operator: str = "",
        notes: str = "",
        transport_urls: Sequence[str] = (),
        simulated: bool = False,
        devices: dict | None = None,
        event_names: Sequence[str] = ("crank_index",),
        journal: bool = True,
        flush_interval_s: float = 0.25,
        chunk_samples: int = 16384,
    ):
        self.path = Path(path)
        self.channels = tuple(channels)
        self._dtypes = _check_layout(self.channels, sample_period_ns, chunk_samples)
        self.sample_period_ns = int(sample_period_ns)
        self.event_names = tuple(event_names)
        self.flush_interval_s = float(flush_interval_s)
        self._init_state(devices)
        self._meta = _session_meta(self, chunk_samples=chunk_samples, rig=rig, conditions=conditions,
                                   operator=operator, notes=notes, transport_urls=transport_urls,
                                   simulated=simulated)
        _check_free(self.path)
        self._create_files(journal)
        self._timer = _FlushTimer(self, SessionWriter._tick, max(0.02, self.flush_interval_s / 2))

    def _init_state(self, devices: dict | None) -> None:
        """The writer's bookkeeping before any file exists."""
        self._lock = threading.RLock()
        self._n = 0  # logical samples (incl. not yet written to HDF5)
        self._pending_events: dict[str, list[np.ndarray]] = {}
        self._last_event: dict[str, int] = {}  # per event series: the last index added
        self._gap_reasons: list = []
        self._gap_rows: list[list[int]] = []  # the gap table as written to /gaps
        self._extra_attrs: dict = {}
        self._devices: dict = dict(devices or {})
        self._truth: dict | None = None
        self._truth_attrs: dict | None = None
        self._closed = False
        self._broken: SessionError | None = None  # DiskFullError, or a failed background flush
        self._unreported: SessionError | None = None  # the flush timer's error, until a call has raised it
        self._last_flush = time.monotonic()
        self._unflushed = False  # journal records not yet covered by an fsync round that has started
        self._bytes_since_check = 0
        self._made: list[Path] = []  # the files this writer created: the only ones a failed start removes
        self.journal: Journal | None = None
        self._file: h5py.File | None = None
        self._rounds: _FsyncRounds | None = None
        #: The status the file holds after :meth:`close` (None until then, and when the close could not write it).
        self.final_status: str | None = None
        #: Samples in the closed file (None until closed); less than :attr:`n_samples` when HDF5 lost some.
        self.samples_in_file: int | None = None

    def _create_files(self, journal: bool) -> None:
        """Lock (exclusively: one writer per path), journal with its header, then the SWMR file; the
        directory fsynced so that all three names survive a power loss. On failure only what this
        writer made is removed."""
        try:
            self._made.append(_take_lock(self.path, self._meta["root_attrs"]["created_utc"]))
            if journal:
                self._create_journal()
            self._create_h5()
            _fsync_dir(self.path)
        except (OSError, RuntimeError) as exc:
            self._abort_open()
            if _is_enospc(exc):
                raise _no_room(self.path) from exc
            raise SessionError(f"cannot create session {self.path}: {_one_line(exc)}") from exc
        except BaseException:
            self._abort_open()
            raise

    def _create_journal(self) -> None:
        try:
            self.journal = Journal(journal_path(self.path))
        except FileExistsError:
            raise _journal_exists(self.path) from None
        self._made.append(self.journal.path)
        self.journal.write(b"HEAD", _dumps(self._meta).encode())
        self.journal.sync()
        self._rounds = _FsyncRounds(self.journal, self.path)

    def _create_h5(self) -> None:
        try:
            self._file = h5py.File(self.path, "x", libver=_LIBVER)  # exclusive: never truncates a file
        except FileExistsError:
            raise SessionError(f"{self.path} already exists: choose a new session file name") from None
        except BaseException:
            if self.path.exists():  # created by this exclusive open before it failed
                self._made.append(self.path)
            raise
        self._made.append(self.path)
        _create_layout(self._file, self._meta)
        self._columns = _ChannelColumns([self._file["channels"][c.name] for c in self.channels],
                                        _time_scale(self._file))
        self._ev_ds = {name: self._file["events"][name] for name in self.event_names}
        self._gaps_ds = self._file["gaps"]
        self._file.swmr_mode = True
        self._file.flush()

    def _abort_open(self) -> None:
        try:
            if self._file is not None:
                self._file.close()
        except Exception:  # noqa: BLE001 - best effort while cleaning up a failed start
            pass
        if self.journal is not None:
            self.journal.close()
        for p in reversed(self._made):
            try:
                p.unlink()
            except OSError:
                pass
        if self._made:
            _fsync_dir(self.path)
        self._closed = True

    # -- properties -----------------------------------------------------------------------

    @property
    def n_samples(self) -> int:
        """Samples appended so far (including gap fill)."""
        return self._n

    # -- journal --------------------------------------------------------------------------

    def _journal(self, kind: bytes, *parts: bytes | memoryview | np.ndarray) -> None:
        self._unflushed = True
        if self.journal is None:
            return
        try:
            self.journal.write(kind, *parts)
        except OSError as exc:
            raise self._journal_failed(exc, "write") from exc

    def _journal_failed(self, exc: OSError, doing: str) -> SessionError:
        """The error to raise for ``exc`` from the journal: DiskFullError (the writer is then broken) on ENOSPC."""
        if _is_enospc(exc):
            self._broken = _disk_full(self.path, "the journal")
            return self._broken
        return SessionError(f"cannot {doing} journal {self.journal.path}: {_one_line(exc)}")

    def _check_open(self) -> None:
        if self._closed:
            raise SessionError(f"session {self.path} is closed")
        if self._broken is not None:
            self._unreported = None
            raise self._broken

    # -- HDF5 -----------------------------------------------------------------------------

    def _h5_call(self, fn: Callable[[], None], what: str) -> None:
        try:
            fn()
        except (OSError, RuntimeError) as exc:
            if _is_enospc(exc):
                self._broken = _disk_full(self.path, what)
                raise self._broken from exc
            raise SessionError(f"cannot write {what} of session {self.path}: {_one_line(exc)}") from exc

    def _write_pending(self) -> None:
        """Events and the last, incomplete chunk of samples to HDF5 (whole chunks went at append)."""
        if self._pending_events:
            self._write_pending_events()
        self._h5_call(self._columns.sync, "channel data")

    def _free_bytes(self) -> int | None:
        """Bytes free on the session's file system (None if unknown); restarts the count between checks."""
        self._bytes_since_check = 0
        return _free_bytes(self.path)

    def _reserve_reached(self, free: int) -> DiskFullError:
        self._broken = DiskFullError(
            f"disk full while recording {self.path} (only {free} bytes left, reserve {self.reserve_bytes}): "
            f"free space, then run `labrig recover {self.path}`"
        )
        return self._broken

    def _check_space(self) -> None:
        """DiskFullError when less than ``reserve_bytes`` are free on the session's file system."""
        if self.reserve_bytes <= 0:
            self._bytes_since_check = 0
            return
        free = self._free_bytes()
        if free is not None and free < self.reserve_bytes:
            raise self._reserve_reached(free)

    def _maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush >= self.flush_interval_s:
            self._flush_locked(background=True)
        if self._bytes_since_check > self.reserve_bytes // 8:
            self._check_space()

    def _flush_locked(self, background: bool = False) -> None:
        self._check_space()
        self._write_pending()
        self._h5_call(self._file.flush, "flush")
        if self._sync(background):
            self._unflushed = False
        self._last_flush = time.monotonic()

    def _sync(self, background: bool) -> bool:
        """fsync the journal now; or (``background``, while recording) start a round that fsyncs the
        journal and then the file in a thread of its own, so the writer never waits for the disk and
        the file's write-back is spread over the recording instead of piling up at close. A round
        still running is left to finish (returns False: nothing new is covered); its error, if any,
        is raised here next time."""
        if self._rounds is None:
            return True
        try:
            if background:
                return self._rounds.start()
            self._rounds.wait()
            self.journal.sync()
            return True
        except DiskFullError as exc:  # from a background round
            self._broken = exc
            raise
        except OSError as exc:
            raise self._journal_failed(exc, "fsync") from exc

    def _tick(self) -> None:
        """The flush timer (every ``flush_interval_s / 2``): what was appended gets to disk within about
        ``flush_interval_s`` (plus the fsync) even when no further data arrives, e.g. from a stalled device."""
        with self._lock:
            if self._closed or self._broken is not None or not self._unflushed:
                return
            if time.monotonic() - self._last_flush < self.flush_interval_s:
                return
            try:
                self._flush_locked(background=True)
            except SessionError as exc:  # nobody to tell in this thread: the next call raises it
                self._broken = self._unreported = exc

    def _finish_syncing(self) -> None:
        """Wait for a background round (before the files are closed); its error is raised."""
        if self._rounds is not None:
            self._rounds.wait()

    # -- public API -----------------------------------------------------------------------

    def append(self, first_sample: int, raw: np.ndarray) -> None:
        """Append a block of raw counts.

        Parameters
        ----------
        first_sample : int
            Session sample index (0-based) of ``raw[0]``.  Larger than :attr:`n_samples`:
            the missing samples are recorded as a gap and filled with raw 0.  Smaller:
            :class:`SessionError` (overlap).
        raw : ndarray, shape (n, n_channels)
            Integer raw counts in channel order.
        """
        raw = _check_block(raw, self.channels)
        first_sample = int(first_sample)
        with self._lock:
            self._check_open()
            if first_sample < self._n:
                raise SessionError(
                    f"block starts at sample {first_sample} but {self._n} samples are already recorded (overlap)"
                )
            n = raw.shape[0]
            if n == 0:
                return
            columns = _block_columns(raw, self.channels, self._dtypes)
            self._record(first_sample, n, columns)

    def _record(self, first_sample: int, n: int, columns: Sequence[np.ndarray]) -> None:
        """Journal, then HDF5, the ``n`` samples of ``columns`` (one 1-D array per channel, its dtype).

        A block too big for the space left above ``reserve_bytes`` is recorded as far as it fits,
        then DiskFullError.
        """
        bytes_per_sample = 2 * sum(dt.itemsize for dt in self._dtypes)  # journal + HDF5
        need = n * bytes_per_sample
        fit, free = n, None
        if self.reserve_bytes > 0 and self._bytes_since_check + need > self.reserve_bytes // 8:
            free = self._free_bytes()
            if free is not None and free - need < self.reserve_bytes:
                fit = max(0, free - self.reserve_bytes) // bytes_per_sample
        if first_sample > self._n:
            self._gap_locked(self._n, first_sample - self._n, "missing samples")
        if fit:
            if fit < n:
                columns = [col[:fit] for col in columns]
            payload = [columns] if isinstance(columns, np.ndarray) else list(columns)
            self._journal(b"BLCK", _BLOCK_HEAD.pack(first_sample, fit), *payload)
            self._bytes_since_check += fit * bytes_per_sample
            self._h5_call(lambda: self._columns.append(columns), "channel data")
            self._n += fit
        if fit < n:
            raise self._reserve_reached(free - fit * bytes_per_sample)
        self._maybe_flush()

    def _gap_locked(self, first: int, count: int, reason: str) -> None:
        self._journal(b"GAP_", _GAP_HEAD.pack(first, count) + reason.encode())
        self._n = first + count
        self._h5_call(lambda: self._columns.skip(self._n - self._columns.n), "gap fill")
        row = _add_gap_row(self._gap_rows, self._gap_reasons, first, count, reason)
        last = list(self._gap_rows[row])

        def do() -> None:
            if row >= self._gaps_ds.shape[0]:
                self._gaps_ds.resize((row + 1, 2))
            self._gaps_ds[row] = last

        self._h5_call(do, "gap table")

    def add_gap(self, first_sample: int, count: int, reason: str = "") -> None:
        """Record ``count`` missing samples starting at ``first_sample`` (filled with raw 0).

        ``first_sample`` must be >= :attr:`n_samples`; samples between :attr:`n_samples` and
        ``first_sample`` are part of the gap as well.
        """
        first_sample, count = int(first_sample), int(count)
        if count < 0:
            raise SessionError(f"gap count must be >= 0, got {count}")
        with self._lock:
            self._check_open()
            if first_sample < self._n:
                raise SessionError(f"gap starts at sample {first_sample} but {self._n} samples are already recorded")
            total = first_sample + count - self._n
            if total > 0:
                self._gap_locked(self._n, total, reason)
            self._maybe_flush()

    def add_events(self, name: str, sample_indices: np.ndarray) -> None:
        """Append sample indices (int64) to event series ``name`` (one of ``event_names``)."""
        idx = np.asarray(sample_indices, dtype=np.int64).ravel()
        with self._lock:
            self._check_open()
            if name not in self._ev_ds:
                raise SessionError(f"unknown event series {name!r}; declare it in event_names={self.event_names}")
            if idx.size == 0:
                return
            last = self._last_event.get(name, 0)
            if idx[0] < last or (np.diff(idx) < 0).any() or idx[-1] >= self._n:
                raise SessionError(f"events {name} must be recorded sample indices in increasing order "
                                   f"(>= {last}, < {self._n}), got {idx.min()}..{idx.max()}")
            self._last_event[name] = int(idx[-1])
            enc = name.encode()
            self._journal(b"EVNT", struct.pack("<H", len(enc)) + enc + idx.tobytes())
            # HDF5 gets the events with the next batch of samples (journal first, as for samples)
            self._pending_events.setdefault(name, []).append(idx)
            self._maybe_flush()

    def _write_pending_events(self) -> None:
        pending, self._pending_events = self._pending_events, {}
        for name, parts in pending.items():
            idx = np.concatenate(parts)
            ds = self._ev_ds[name]

            def do() -> None:
                k = ds.shape[0]
                ds.resize((k + idx.size,))
                ds[k:] = idx

            self._h5_call(do, f"events {name}")

    def write_truth(self, arrays: dict[str, np.ndarray], attrs: dict | None = None) -> None:
        """Ground truth (simulated sessions): named arrays + attrs, stored in ``/truth`` at close."""
        with self._lock:
            self._check_open()
            self._truth = {k: np.asarray(v) for k, v in arrays.items()}
            self._truth_attrs = dict(attrs or {})
            self._journal(b"TRUT", _pack_truth(self._truth, self._truth_attrs))

    def set_devices(self, devices: dict) -> None:
        """Identification per stream (JSON-able); stored in ``/devices`` at close."""
        with self._lock:
            self._check_open()
            self._devices.update(devices)
            self._journal(b"DEVS", _dumps(devices).encode())

    def set_attrs(self, **kw: Any) -> None:
        """Root attributes (operator, notes, conditions, ...) stored at close."""
        with self._lock:
            self._check_open()
            if "conditions" in kw and isinstance(kw["conditions"], dict):
                merged = dict(self._meta["root_attrs"].get("conditions") or {})
                merged.update(self._extra_attrs.get("conditions") or {})
                merged.update(kw["conditions"])
                kw = {**kw, "conditions": merged}
            for reserved in ("format", "format_version", "status", "sample_period_ns", "sample_period_s"):
                if reserved in kw:
                    raise SessionError(f"attribute {reserved!r} cannot be set with set_attrs")
            self._extra_attrs.update(kw)
            self._journal(b"ATTR", _dumps(kw).encode())

    def flush(self) -> None:
        """Write buffered samples to HDF5, flush it (SWMR readers see them) and fsync the journal."""
        with self._lock:
            self._check_open()
            self._flush_locked()

    def __enter__(self) -> "SessionWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close("complete")
        elif issubclass(exc_type, KeyboardInterrupt):
            self.close("interrupted", "stopped by the operator (KeyboardInterrupt)")
        else:
            try:
                self.close("failed", f"{exc_type.__name__}: {_one_line(exc)}")
            except Exception:  # noqa: BLE001 - the original exception is the one to report
                pass
