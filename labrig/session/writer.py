"""SessionWriter: one session, SWMR HDF5 file plus crash journal."""
from __future__ import annotations

import os
import socket
import struct
import sys
import threading
import time
from concurrent.futures import Future
from dataclasses import asdict
from pathlib import Path
from typing import Any, Callable, Sequence

import h5py
import numpy as np

import labrig
from labrig.errors import DiskFullError, SessionError
from labrig.rig import SAMPLE_PERIOD_NS, Conditions

from .columns import _ChannelColumns
from .files import (
    _disk_full,
    _fsync_dir,
    _fsync_path,
    _in_thread,
    _is_enospc,
    _one_line,
    _open_retry,
    _tolerant,
)
from .format import (
    _LIBVER,
    FORMAT_NAME,
    FORMAT_VERSION,
    STATUSES,
    ChannelSpec,
    _create_layout,
    _dumps,
    _finalize,
    _utc_now_iso,
    journal_path,
    lock_path,
)
from .journal import _BLOCK_HEAD, _GAP_HEAD, Journal, _pack_truth
from .lock import _proc_start_ticks, _writer_alive


class SessionWriter:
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
        if not self.channels:
            raise SessionError("a session needs at least one channel")
        names = [c.name for c in self.channels]
        if len(set(names)) != len(names):
            raise SessionError(f"duplicate channel names in {names}")
        if int(sample_period_ns) <= 0:
            raise SessionError(f"sample_period_ns must be positive, got {sample_period_ns}")
        if self.path.exists():
            raise SessionError(f"{self.path} already exists: choose a new session file name")
        if journal_path(self.path).exists():
            raise SessionError(
                f"{journal_path(self.path)} exists (an unrecovered session?): run `labrig recover {self.path}` "
                "or move it away"
            )
        if _writer_alive(self.path):
            raise SessionError(f"{self.path} is being recorded by another process ({lock_path(self.path)})")
        self._lock = threading.RLock()
        self._dtypes = [np.dtype(c.raw_dtype) for c in self.channels]
        for c, dt in zip(self.channels, self._dtypes):
            if dt.kind not in "iu":
                raise SessionError(f"channel {c.name}: raw_dtype must be an integer type, got {c.raw_dtype}")
            if dt.byteorder == ">" or (dt.byteorder == "=" and sys.byteorder == "big"):
                raise SessionError(f"channel {c.name}: raw_dtype must be little-endian (as on the wire), got {c.raw_dtype}")
        if int(chunk_samples) <= 0:
            raise SessionError(f"chunk_samples must be positive, got {chunk_samples}")
        self._common_dtype = self._dtypes[0] if all(d == self._dtypes[0] for d in self._dtypes) else None
        self._limits = [(np.iinfo(d).min, np.iinfo(d).max) for d in self._dtypes]
        self.sample_period_ns = int(sample_period_ns)
        self.event_names = tuple(event_names)
        self.flush_interval_s = float(flush_interval_s)
        self._n = 0  # logical samples (incl. not yet written to HDF5)
        self._pending_events: dict[str, list[np.ndarray]] = {}
        self._gap_reasons: list = []
        self._gaps_last: list[int] | None = None  # last gap row [first, count] (for merging)
        self._extra_attrs: dict = {}
        self._devices: dict = dict(devices or {})
        self._truth: dict | None = None
        self._truth_attrs: dict | None = None
        self._closed = False
        self._broken: DiskFullError | None = None
        self._last_flush = time.monotonic()
        self._bytes_since_check = 0
        self._syncing: Future | None = None  # a background fsync round (see _sync)

        root_attrs = {
            "format": FORMAT_NAME,
            "format_version": np.int64(FORMAT_VERSION),
            "created_utc": _utc_now_iso(),
            "labrig_version": labrig.__version__,
            "sample_period_ns": np.int64(self.sample_period_ns),
            "sample_period_s": self.sample_period_ns / 1e9,
            "status": "recording",
            "status_reason": "",
            "operator": operator,
            "notes": notes,
            "transport_urls": list(transport_urls),
            "simulated": bool(simulated),
            "rig": dict(rig or {}),
            "conditions": conditions.as_dict() if isinstance(conditions, Conditions) else dict(conditions or {}),
        }
        self._meta = {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "root_attrs": {k: (v.item() if isinstance(v, np.generic) else v) for k, v in root_attrs.items()},
            "channels": [asdict(c) for c in self.channels],
            "event_names": list(self.event_names),
            "chunk_samples": int(chunk_samples),
            "devices": self._devices,
        }
        # live-writer marker first, so a reader never sees a recording file without one
        lock_path(self.path).write_text(
            _dumps({"pid": os.getpid(), "host": socket.gethostname(), "start_ticks": _proc_start_ticks(os.getpid()),
                    "started_utc": root_attrs["created_utc"]})
        )
        self.journal: Journal | None = None
        self._file: h5py.File | None = None
        try:
            if journal:
                self.journal = Journal(journal_path(self.path))
                self.journal.write(b"HEAD", _dumps(self._meta).encode())
                self.journal.sync()
            self._file = h5py.File(self.path, "w", libver=_LIBVER)
            _create_layout(self._file, self._meta)
            self._columns = _ChannelColumns([self._file["channels"][c.name] for c in self.channels])
            self._ev_ds = {name: self._file["events"][name] for name in self.event_names}
            self._gaps_ds = self._file["gaps"]
            self._file.swmr_mode = True
            self._file.flush()
        except (OSError, RuntimeError) as exc:
            self._abort_open()
            if _is_enospc(exc):
                raise _disk_full(self.path, "the header") from exc
            raise SessionError(f"cannot create session {self.path}: {_one_line(exc)}") from exc
        except BaseException:
            self._abort_open()
            raise

    def _abort_open(self) -> None:
        try:
            if self._file is not None:
                self._file.close()
        except Exception:  # noqa: BLE001 - best effort while cleaning up a failed start
            pass
        if self.journal is not None:
            self.journal.close()
        for p in (self.path, journal_path(self.path), lock_path(self.path)):
            try:
                p.unlink()
            except OSError:
                pass
        self._closed = True

    # -- properties -----------------------------------------------------------------------

    @property
    def n_samples(self) -> int:
        """Samples appended so far (including gap fill)."""
        return self._n

    # -- journal --------------------------------------------------------------------------

    def _journal(self, kind: bytes, *parts: bytes | memoryview | np.ndarray) -> None:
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
        try:
            st = os.statvfs(self.path.parent if str(self.path.parent) else ".")
        except OSError:
            return None
        return st.f_bavail * st.f_frsize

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
        self._sync(background)
        self._last_flush = time.monotonic()

    def _sync(self, background: bool) -> None:
        """fsync the journal now; or (``background``, while recording) start a round that fsyncs the
        journal and then the file in a thread of its own, so the writer never waits for the disk and
        the file's write-back is spread over the recording instead of piling up at close. A round
        still running is left to finish; its error, if any, is raised here next time."""
        if self.journal is None:
            return
        try:
            if self._syncing is not None:
                if background and not self._syncing.done():
                    return
                syncing, self._syncing = self._syncing, None
                syncing.result()
            if background:
                self._syncing = _in_thread(self._sync_round, "labrig-fsync")
            else:
                self.journal.sync()
        except DiskFullError as exc:  # from a background round
            self._broken = exc
            raise
        except OSError as exc:
            raise self._journal_failed(exc, "fsync") from exc

    def _sync_round(self) -> None:
        """One background round: the journal to disk (then out of the page cache), then the file.
        Raises DiskFullError or SessionError naming the file that failed."""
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

    def _finish_syncing(self) -> None:
        """Wait for a background round (before the files are closed); its error is raised."""
        syncing, self._syncing = self._syncing, None
        if syncing is not None:
            syncing.result()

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
        raw = np.asarray(raw)
        if raw.ndim == 1 and len(self.channels) == 1:
            raw = raw[:, None]
        if raw.ndim != 2 or raw.shape[1] != len(self.channels):
            raise SessionError(
                f"block must have shape (n, {len(self.channels)}) in channel order, got {raw.shape}"
            )
        if raw.dtype.kind not in "iub":
            raise SessionError(f"raw counts must be integers, got dtype {raw.dtype}")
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
            if self._common_dtype is not None:
                if raw.dtype != self._common_dtype:
                    lo, hi = self._limits[0]
                    if not np.can_cast(raw.dtype, self._common_dtype) and (raw.min() < lo or raw.max() > hi):
                        raise SessionError(f"raw counts outside the range of {self._common_dtype} ({lo}..{hi})")
                    raw = raw.astype(self._common_dtype)
                columns = np.ascontiguousarray(raw.T)  # (n_channels, n): journal layout and HDF5 columns
            else:
                columns = []
                for i, (dt, (lo, hi)) in enumerate(zip(self._dtypes, self._limits)):
                    col = raw[:, i]
                    if col.min() < lo or col.max() > hi:
                        raise SessionError(f"channel {self.channels[i].name}: raw counts outside {dt} range")
                    columns.append(col.astype(dt))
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
        last = self._gaps_last
        if last is not None and last[0] + last[1] == first:
            last[1] += count
            row = self._gaps_ds.shape[0] - 1
            self._gap_reasons[-1] = self._gap_reasons[-1] if self._gap_reasons[-1] == reason else \
                f"{self._gap_reasons[-1]}; {reason}"
        else:
            last = [first, count]
            self._gaps_last = last
            row = self._gaps_ds.shape[0]
            self._gap_reasons.append(reason)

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

    def close(self, status: str = "complete", reason: str = "") -> None:
        """Finish the session: end SWMR, write final status/attrs/truth, delete journal and lock.

        After a :class:`DiskFullError` the close is best effort: the file is given status
        ``failed`` if possible and the journal is kept for :func:`recover`.
        """
        if status not in STATUSES or status == "recording":
            raise SessionError(f"close status must be complete, interrupted or failed, got {status!r}")
        with self._lock:
            if self._closed:
                return
            self._closed = True
            was_broken = self._broken is not None
            ok = False
            error: Exception | None = None
            try:
                self._finish_syncing()
            except SessionError as exc:  # a background fsync failed and nobody has been told yet
                if isinstance(exc, DiskFullError):
                    self._broken = exc
                error = exc
            if self._broken is not None or error is not None:
                status, reason = "failed", str(self._broken or error)
            tolerant = was_broken or error is not None
            try:
                data_synced = self._end_swmr(tolerant=tolerant)
                try:
                    with _open_retry(self.path, "r+") as f:
                        _finalize(f, status=status, reason=reason, n_samples=self._n, extra_attrs=self._extra_attrs,
                                  devices=self._devices, truth=self._truth, truth_attrs=self._truth_attrs,
                                  gap_reasons=self._gap_reasons)
                finally:
                    _tolerant(tolerant, data_synced.result)
                _tolerant(tolerant, lambda: _fsync_path(self.path))
                ok = not tolerant
            except (OSError, RuntimeError, SessionError) as exc:
                if error is None:  # (otherwise the first error is the one to report)
                    if isinstance(exc, DiskFullError):
                        error = exc
                    else:
                        error = _disk_full(self.path, "the final status") if _is_enospc(exc) else SessionError(
                            f"cannot close session {self.path} ({_one_line(exc)}): run `labrig recover {self.path}`")
                        error.__cause__ = exc
            finally:
                if self._file is not None:
                    try:
                        self._file.close()
                    except Exception:  # noqa: BLE001 - best effort on a failing disk
                        pass
                    self._file = None
            self._release(keep_journal=not ok)
            if error is not None and not was_broken:
                raise error

    def _end_swmr(self, tolerant: bool) -> Future:
        """Write what is buffered, close the SWMR file and get the journal to disk; returns the running
        fsync of the file's data (it overlaps the final attributes). The journal must be on disk before
        the file is reopened for them (a power loss there could spoil the file); its fsync overlaps the
        HDF5 flush. ``tolerant``: see :func:`_tolerant`."""
        self._write_pending()
        journal_synced = None if self.journal is None else _in_thread(self.journal.sync, "labrig-journal-fsync")
        closed = False
        try:
            self._file.flush()
            self._file.close()
            self._file = None
            closed = True
        finally:  # the journal's fsync never outlives the close (its descriptor is closed next)
            if journal_synced is not None:
                _tolerant(tolerant or not closed, journal_synced.result)
        return _in_thread(lambda: _fsync_path(self.path), "labrig-h5-fsync")

    def _release(self, keep_journal: bool) -> None:
        try:
            self._finish_syncing()  # nothing may fsync a closed descriptor
        except Exception:  # noqa: BLE001 - an error of a failed close was raised already
            pass
        if self.journal is not None:
            self.journal.close()
            if not keep_journal:
                try:
                    journal_path(self.path).unlink()
                except OSError:
                    pass
        try:
            lock_path(self.path).unlink()
        except OSError:
            pass
        _fsync_dir(self.path)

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
