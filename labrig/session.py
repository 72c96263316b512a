"""Crash-safe HDF5 session files (format ``labrig-session`` version 1).

A session holds every channel of the rig on one sample clock (period
:data:`SAMPLE_PERIOD_NS` = 244 µs exactly).  The layout is documented in
``docs/session-format.md``; in short::

    /                 root attributes (format, status, conditions, rig, ...)
    /channels/<name>  1-D raw counts, index = sample index; attrs units, scale, offset, ...
    /events/<name>    int64 sample indices (e.g. ``crank_index``)
    /gaps             (k, 2) int64 rows of (first missing sample index, count)
    /devices          attributes: identification JSON per stream
    /truth            ground truth of simulated sessions (written at close)

Safety model
------------
* The HDF5 file is written in SWMR mode, so other processes can read it while it grows
  (:class:`SessionReader` with :meth:`SessionReader.refresh`).
* Every block also goes, *before* it reaches HDF5, into an append-only journal
  ``<file>.journal`` (length-prefixed, CRC-protected records, written with unbuffered
  ``os.write`` so a SIGKILL loses nothing already appended; ``os.fsync`` at least every
  ``flush_interval_s`` so a power loss loses at most that much).  :func:`recover` rebuilds a
  closed session from the journal.  After a successful close the journal is deleted.
* ``<file>.lock`` holds the writer PID while recording; a reader that finds
  ``status == "recording"`` but no live writer reports ``interrupted``.
* ENOSPC from the journal or from HDF5 raises :class:`labrig.errors.DiskFullError`; what was
  recorded before stays in the journal (and, best effort, in the HDF5 file).
"""
from __future__ import annotations

import errno
import io
import json
import os
import socket
import struct
import sys
import threading
import time
import zlib
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import h5py
import numpy as np

import labrig
from labrig.errors import DiskFullError, SessionError, SessionFormatError

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "SAMPLE_PERIOD_NS",
    "SAMPLE_PERIOD_S",
    "STATUSES",
    "ChannelSpec",
    "SessionWriter",
    "SessionReader",
    "open_session",
    "recover",
    "recalibrate",
    "journal_path",
    "lock_path",
]

FORMAT_NAME = "labrig-session"
FORMAT_VERSION = 1
SAMPLE_PERIOD_NS = 244_000
SAMPLE_PERIOD_S = SAMPLE_PERIOD_NS / 1e9
STATUSES = ("recording", "complete", "interrupted", "failed")

# File-format bounds: SWMR needs the HDF5 1.10 superblock; capping the format at 1.10 keeps the files
# readable by every HDF5 tool from 1.10 on (h5dump, HDFView, MATLAB, older h5py builds).
_LIBVER = ("v110", "v110")
_JOURNAL_MAGIC = b"LRJRNL1\n"
_REC_HEAD = struct.Struct("<4sII")  # kind, payload length, crc32(kind + payload)
_BLOCK_HEAD = struct.Struct("<qI")  # first sample, n samples
_GAP_HEAD = struct.Struct("<qq")  # first sample, count
_FLAT_CONDITION_KEYS = ("speed_rpm", "clearance_mm", "coupler")
_JSON_ROOT_ATTRS = ("rig", "conditions", "transport_urls")


def journal_path(path: str | os.PathLike) -> Path:
    """Path of the journal that accompanies session ``path`` (``<file>.journal``)."""
    return Path(str(path) + ".journal")


def lock_path(path: str | os.PathLike) -> Path:
    """Path of the live-writer marker of session ``path`` (``<file>.lock``)."""
    return Path(str(path) + ".lock")


@dataclass(frozen=True)
class ChannelSpec:
    """One recorded channel.

    Physical value = ``scale * raw + offset`` in ``units``; the physical column name is
    ``physical_name`` (e.g. ``accel_m_s2``).  ``calibration`` holds the full calibration
    parameters (JSON-able, with units in the key names or values).
    """

    name: str
    physical_name: str
    units: str
    scale: float
    offset: float
    raw_dtype: str = "uint16"
    sensor: str = ""
    calibration: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- helpers


def _utc_now_iso() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON-serialisable: {type(obj).__name__}")


def _dumps(obj: Any) -> str:
    return json.dumps(obj, default=_json_default, sort_keys=True)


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


def _writer_alive(path: Path) -> bool:
    """True when ``<path>.lock`` names a process that is still running."""
    try:
        info = json.loads(lock_path(path).read_text())
        pid = int(info["pid"])
    except (OSError, ValueError, KeyError, TypeError):
        return False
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


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class _InThread:
    """Run ``fn()`` in a thread of its own now; :meth:`join` waits and re-raises what it raised.

    For fsyncs at close: the disk writes back one file while this thread works on another.
    """

    def __init__(self, fn: Callable[[], None], name: str) -> None:
        self._exc: BaseException | None = None

        def run() -> None:
            try:
                fn()
            except BaseException as exc:  # noqa: BLE001 - handed to join()
                self._exc = exc

        self._thread = threading.Thread(target=run, name=name, daemon=True)
        self._thread.start()

    def running(self) -> bool:
        return self._thread.is_alive()

    def join(self) -> None:
        self._thread.join()
        if self._exc is not None:
            raise self._exc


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


def _attr_value(value: Any) -> Any:
    """Convert a Python value to something h5py stores as a plain attribute."""
    if isinstance(value, (dict, list, tuple)):
        return _dumps(value)
    if isinstance(value, bool):
        return np.bool_(value)
    if value is None:
        return ""
    return value


def _write_root_attrs(attrs: h5py.AttributeManager, values: dict) -> None:
    for key, value in values.items():
        attrs[key] = _attr_value(value)
        if key == "conditions" and isinstance(value, dict):
            for flat in _FLAT_CONDITION_KEYS:
                if flat in value and value[flat] is not None:
                    attrs[flat] = _attr_value(value[flat])


def _create_layout(f: h5py.File, meta: dict) -> None:
    """Create every group/dataset and the initial attributes (before SWMR starts)."""
    _write_root_attrs(f.attrs, meta["root_attrs"])
    chunk = int(meta["chunk_samples"])
    grp = f.create_group("channels")
    grp.attrs["order"] = _dumps([ch["name"] for ch in meta["channels"]])  # HDF5 lists names alphabetically
    for ch in meta["channels"]:
        ds = grp.create_dataset(
            ch["name"], shape=(0,), maxshape=(None,), chunks=(chunk,), dtype=np.dtype(ch["raw_dtype"]),
            fillvalue=0,
        )
        ds.attrs["units"] = ch["units"]
        ds.attrs["physical_name"] = ch["physical_name"]
        ds.attrs["scale"] = float(ch["scale"])
        ds.attrs["offset"] = float(ch["offset"])
        ds.attrs["sensor"] = ch["sensor"]
        ds.attrs["calibration"] = _dumps(ch["calibration"])
        ds.attrs["raw_dtype"] = np.dtype(ch["raw_dtype"]).name
    ev = f.create_group("events")
    for name in meta["event_names"]:
        ds = ev.create_dataset(name, shape=(0,), maxshape=(None,), chunks=(1024,), dtype=np.int64)
        ds.attrs["units"] = "sample index"
    gaps = f.create_dataset("gaps", shape=(0, 2), maxshape=(None, 2), chunks=(256, 2), dtype=np.int64)
    gaps.attrs["columns"] = _dumps(["first_sample", "count"])
    gaps.attrs["fill_raw"] = 0
    dev = f.create_group("devices")
    for stream, ident in (meta.get("devices") or {}).items():
        dev.attrs[stream] = _dumps(ident)


def _finalize(f: h5py.File, *, status: str, reason: str, n_samples: int, extra_attrs: dict,
              devices: dict | None, truth: dict | None, truth_attrs: dict | None,
              gap_reasons: list) -> None:
    """Write what cannot change in SWMR mode: status, deferred attrs, devices, truth."""
    _write_root_attrs(f.attrs, extra_attrs)
    if devices:
        dev = f.require_group("devices")
        for stream, ident in devices.items():
            dev.attrs[stream] = _dumps(ident)
    if truth is not None:
        if "truth" in f:
            del f["truth"]
        tg = f.create_group("truth")
        for name, arr in truth.items():
            tg.create_dataset(name, data=np.asarray(arr))
        for key, value in (truth_attrs or {}).items():
            tg.attrs[key] = _attr_value(value)
    f["gaps"].attrs["reasons"] = _dumps(gap_reasons)
    f.attrs["n_samples"] = np.int64(n_samples)
    f.attrs["status_reason"] = reason
    f.attrs["status"] = status  # last: a file that says complete has everything
    f.attrs["closed_utc"] = _utc_now_iso()


# ----------------------------------------------------------------------------- journal


class Journal:
    """Append-only record file: ``magic`` then records ``kind(4) len(u32) crc32(u32) payload``.

    ``before_write`` is a test hook: called with the number of bytes about to be written,
    it may raise ``OSError(errno.ENOSPC, ...)`` to simulate a full disk.
    """

    def __init__(self, path: Path):
        self.path = path
        self.before_write: Callable[[int], None] | None = None
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND, 0o644)
        self._write_all(_JOURNAL_MAGIC)

    def _write_all(self, data: bytes | memoryview) -> None:
        if self.before_write is not None:
            self.before_write(len(data))
        view = memoryview(data)
        while view:
            written = os.write(self._fd, view)
            view = view[written:]

    def write(self, kind: bytes, *parts: bytes | memoryview) -> None:
        """Append one record whose payload is the concatenation of ``parts`` (no copy)."""
        views = [memoryview(p).cast("B") for p in parts]
        length = sum(v.nbytes for v in views)
        crc = zlib.crc32(kind)
        for v in views:
            crc = zlib.crc32(v, crc)
        bufs = [memoryview(_REC_HEAD.pack(kind, length, crc))] + views
        total = _REC_HEAD.size + length
        if self.before_write is not None:
            self.before_write(total)
        written = os.writev(self._fd, bufs)
        if written < total:  # short write (rare): write the rest piecewise
            rest = b"".join(bytes(b) for b in bufs)[written:]
            view = memoryview(rest)
            while view:
                view = view[os.write(self._fd, view):]

    def sync(self) -> None:
        os.fsync(self._fd)

    def drop_cached(self) -> None:
        """Let the kernel drop the journal's pages from its cache (they are on disk and only a
        recovery reads them), so deleting a long session's journal at close is quick."""
        if hasattr(os, "posix_fadvise"):
            os.posix_fadvise(self._fd, 0, 0, os.POSIX_FADV_DONTNEED)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def _read_journal(path: Path) -> tuple[list[tuple[bytes, bytes]], int, int]:
    """Parse a journal; returns (records, valid length in bytes, discarded tail bytes).

    Parsing stops at the first torn or corrupt record (short read or CRC mismatch).
    """
    data = path.read_bytes()
    if not data.startswith(_JOURNAL_MAGIC):
        raise SessionError(f"{path} is not a labrig journal (bad magic): cannot recover from it")
    pos = len(_JOURNAL_MAGIC)
    records: list[tuple[bytes, bytes]] = []
    view = memoryview(data)
    while pos + _REC_HEAD.size <= len(data):
        kind, length, crc = _REC_HEAD.unpack_from(data, pos)
        start = pos + _REC_HEAD.size
        end = start + length
        if end > len(data):
            break
        payload = bytes(view[start:end])
        if zlib.crc32(payload, zlib.crc32(kind)) != crc:
            break
        records.append((kind, payload))
        pos = end
    return records, pos, len(data) - pos


def _pack_truth(arrays: dict[str, np.ndarray], attrs: dict | None) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    head = _dumps(attrs or {}).encode()
    return struct.pack("<I", len(head)) + head + buf.getvalue()


def _unpack_truth(payload: bytes) -> tuple[dict[str, np.ndarray], dict]:
    (hlen,) = struct.unpack_from("<I", payload, 0)
    attrs = json.loads(payload[4 : 4 + hlen].decode())
    with np.load(io.BytesIO(payload[4 + hlen :]), allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    return arrays, attrs


# ----------------------------------------------------------------------------- writer


class _ChannelColumns:
    """Equal-length, chunked, unfiltered 1-D datasets (one per channel), written by whole chunks.

    Whole chunks go to the file with ``write_direct_chunk``: no chunk cache, no type conversion,
    about twice as fast as slice assignment (``benchmarks/bench_session.py``). The last, incomplete
    chunk waits in memory until :meth:`sync` writes it, zero-padded (0 is the fill value), and sets
    the datasets' length. So the length in the file never covers samples still in memory, and a
    SWMR reader never reads fill where data is on its way. Gaps (:meth:`skip`) leave whole chunks
    unallocated; they read as the fill value.
    """

    def __init__(self, datasets: Sequence[h5py.Dataset]) -> None:
        self._ds = list(datasets)
        if any(ds.id.get_create_plist().get_nfilters() for ds in self._ds):
            raise SessionError("channel datasets must be unfiltered for whole-chunk writes")
        self.chunk = int(self._ds[0].chunks[0])
        self._tail = [np.zeros(self.chunk, dtype=ds.dtype) for ds in self._ds]
        self._tail_start = 0  # sample index of the chunk in memory (a multiple of chunk)
        self.n = 0  # samples given, gap zeros included
        self.length = int(self._ds[0].shape[0])  # the datasets' length in the file
        if self.length:
            raise SessionError("channel datasets must start empty")

    def _grow(self, length: int) -> None:
        if length > self.length:
            for ds in self._ds:
                ds.resize((length,))
            self.length = length

    def _write_tail(self) -> None:
        self._grow(min(self.n, self._tail_start + self.chunk))
        for ds, tail in zip(self._ds, self._tail):
            ds.id.write_direct_chunk((self._tail_start,), tail)

    def _new_tail(self, start: int) -> None:
        self._tail_start = start
        for tail in self._tail:
            tail[:] = 0

    def append(self, columns: Sequence[np.ndarray]) -> None:
        """Append one block: ``columns[i]`` (1-D, equal lengths) goes to dataset ``i``."""
        m = len(columns[0])
        a = 0
        fill = self.n - self._tail_start
        if fill:  # complete the chunk in memory first
            a = min(self.chunk - fill, m)
            for tail, col in zip(self._tail, columns):
                tail[fill : fill + a] = col[:a]
            self.n += a
            if fill + a < self.chunk:
                return
            self._write_tail()
            self._tail_start += self.chunk
        whole = (m - a) // self.chunk * self.chunk
        if whole:
            start = self._tail_start
            self._grow(start + whole)
            for ds, col in zip(self._ds, columns):
                col = np.ascontiguousarray(col[a : a + whole], dtype=ds.dtype)
                for k in range(0, whole, self.chunk):
                    ds.id.write_direct_chunk((start + k,), col[k : k + self.chunk])
            self._tail_start = start + whole
            self.n += whole
            a += whole
        if a < m:
            self._new_tail(self._tail_start)
            for tail, col in zip(self._tail, columns):
                tail[: m - a] = col[a:]
            self.n += m - a

    def skip(self, count: int) -> None:
        """Append ``count`` samples of fill value (a gap)."""
        if count <= 0:
            return
        end = self.n + count
        fill = self.n - self._tail_start
        if end < self._tail_start + self.chunk:  # ends inside the chunk in memory
            if not fill:
                self._new_tail(self._tail_start)
            self.n = end
            return
        if fill:
            self._write_tail()
        self.n = end
        self._new_tail(end // self.chunk * self.chunk)

    def sync(self) -> None:
        """Write the chunk in memory (if it holds samples) and set the datasets' length to :attr:`n`."""
        if self.n > self._tail_start:
            self._write_tail()
        self._grow(self.n)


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
        Rig description and test conditions (``speed_rpm``, ``clearance_mm``, ``coupler``);
        stored as JSON attributes, the conditions also as flat attributes.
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
        conditions: dict | None = None,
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
        self._syncing: _InThread | None = None  # a background fsync round (see _sync)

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
            "conditions": dict(conditions or {}),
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
        except Exception:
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
                if background and self._syncing.running():
                    return
                syncing, self._syncing = self._syncing, None
                syncing.join()
            if background:
                self._syncing = _InThread(self._sync_round, "labrig-fsync")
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
            syncing.join()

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
                    _tolerant(tolerant, data_synced.join)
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

    def _end_swmr(self, tolerant: bool) -> _InThread:
        """Write what is buffered, close the SWMR file and get the journal to disk; returns the running
        fsync of the file's data (it overlaps the final attributes). The journal must be on disk before
        the file is reopened for them (a power loss there could spoil the file); its fsync overlaps the
        HDF5 flush. ``tolerant``: see :func:`_tolerant`."""
        self._write_pending()
        journal_synced = None if self.journal is None else _InThread(self.journal.sync, "labrig-journal-fsync")
        closed = False
        try:
            self._file.flush()
            self._file.close()
            self._file = None
            closed = True
        finally:  # the journal's fsync never outlives the close (its descriptor is closed next)
            if journal_synced is not None:
                _tolerant(tolerant or not closed, journal_synced.join)
        return _InThread(lambda: _fsync_path(self.path), "labrig-h5-fsync")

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
            except Exception:
                pass  # the original exception is the one to report


class _open_retry:
    """h5py.File that retries briefly when another process holds the HDF5 file lock."""

    def __init__(self, path: Path, mode: str, attempts: int = 40):
        self.path, self.mode, self.attempts = path, mode, attempts
        self.f: h5py.File | None = None

    def __enter__(self) -> h5py.File:
        last: Exception | None = None
        for i in range(self.attempts):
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
        except Exception:
            raise last  # type: ignore[misc]

    def __exit__(self, *exc) -> None:
        if self.f is not None:
            self.f.close()


# ----------------------------------------------------------------------------- reader


def _load_json_attr(attrs: h5py.AttributeManager, key: str, default: Any) -> Any:
    if key not in attrs:
        return default
    value = attrs[key]
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, str):
        try:
            return json.loads(value) if value else default
        except ValueError:
            return value
    return value


def _str_attr(attrs: h5py.AttributeManager, key: str, default: str = "") -> str:
    if key not in attrs:
        return default
    value = attrs[key]
    return value.decode() if isinstance(value, bytes) else str(value)


def _py(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def _open_for_read(path: Path) -> tuple[h5py.File | None, Exception | None]:
    """Open read-only: plainly first, in SWMR-read mode only for a file marked open for (SWMR) writing.

    A plain open of a damaged file fails fast; an SWMR-read open retries checksum failures
    for a long time, so it is used only where it is needed (live or crashed SWMR writer).
    """
    try:
        return h5py.File(path, "r"), None
    except Exception as exc:  # noqa: BLE001 - h5py raises OSError/ValueError/KeyError
        text = str(exc).lower()
        if "already open for write" not in text and "swmr" not in text:
            return None, exc
    try:
        return h5py.File(path, "r", swmr=True), None
    except Exception as exc:  # noqa: BLE001
        return None, exc


class SessionReader:
    """Read a session, finished or still recording (SWMR).

    Raises
    ------
    SessionFormatError
        Missing file, not HDF5, not a labrig session, or a damaged file (then the message
        suggests ``labrig recover FILE`` when a journal exists).
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._file: h5py.File | None = None
        self._open()

    # -- opening --------------------------------------------------------------------------

    def _fail(self, what: str) -> SessionFormatError:
        if journal_path(self.path).exists() and not _writer_alive(self.path):
            what += f"; a journal exists: run `labrig recover {self.path}`"
        return SessionFormatError(f"{self.path}: {what}")

    def _open(self) -> None:
        p = self.path
        if not p.exists():
            raise self._fail("no such session file")
        if p.is_dir():
            raise SessionFormatError(f"{p}: is a directory, not a session file")
        try:
            with open(p, "rb") as fh:
                head = fh.read(8)
        except OSError as exc:
            raise SessionFormatError(f"{p}: cannot read ({exc.strerror})") from exc
        if not head.startswith(b"\x89HDF\r\n\x1a\n") and not h5py.is_hdf5(p):
            raise self._fail("not an HDF5 file (not a labrig session)")
        f = None
        last: Exception | None = None
        for attempt in range(40):
            f, last = _open_for_read(p)
            if f is not None:
                break
            if "lock" not in str(last).lower() or not _writer_alive(p):
                break
            time.sleep(0.025)  # writer between creation and SWMR start, or finalising
        if f is None:
            raise self._fail(f"damaged or unreadable HDF5 file ({str(last).splitlines()[0] if last else '?'})")
        self._file = f
        try:
            self._load()
        except SessionFormatError:
            f.close()
            self._file = None
            raise
        except Exception as exc:  # noqa: BLE001
            f.close()
            self._file = None
            raise self._fail(f"damaged session ({type(exc).__name__}: {_one_line(exc)})") from exc

    def _load(self) -> None:
        f = self._file
        a = f.attrs
        fmt = _str_attr(a, "format")
        if fmt != FORMAT_NAME:
            raise SessionFormatError(f"{self.path}: not a labrig session (format attribute {fmt or 'missing'!r})")
        self.format = fmt
        self.format_version = int(a.get("format_version", 0))
        if self.format_version > FORMAT_VERSION:
            raise SessionFormatError(
                f"{self.path}: session format version {self.format_version} is newer than this labrig "
                f"({FORMAT_VERSION}); upgrade labrig"
            )
        if "channels" not in f:
            raise SessionFormatError(f"{self.path}: damaged session (no /channels group)")
        self._stored_status = _str_attr(a, "status", "recording")
        self._stored_reason = _str_attr(a, "status_reason")
        self.created_utc = _str_attr(a, "created_utc")
        self.labrig_version = _str_attr(a, "labrig_version")
        self.sample_period_ns = int(a.get("sample_period_ns", SAMPLE_PERIOD_NS))
        self.sample_period_s = self.sample_period_ns / 1e9
        self.operator = _str_attr(a, "operator")
        self.notes = _str_attr(a, "notes")
        self.transport_urls = list(_load_json_attr(a, "transport_urls", []))
        self.simulated = bool(a.get("simulated", False))
        self.rig = dict(_load_json_attr(a, "rig", {}) or {})
        self.conditions = dict(_load_json_attr(a, "conditions", {}) or {})
        for key in _FLAT_CONDITION_KEYS:
            if key not in self.conditions and key in a:
                self.conditions[key] = _py(a[key])
        self.devices = {k: _load_json_attr(f["devices"].attrs, k, {}) for k in f["devices"].attrs} \
            if "devices" in f else {}
        self.channels: dict[str, ChannelSpec] = {}
        self._ds: dict[str, h5py.Dataset] = {}
        grp = f["channels"]
        order = [n for n in _load_json_attr(grp.attrs, "order", []) if n in grp]
        order += sorted(n for n in grp if n not in order)
        for name in order:
            ds = grp[name]
            ca = ds.attrs
            self.channels[name] = ChannelSpec(
                name=name,
                physical_name=_str_attr(ca, "physical_name", name),
                units=_str_attr(ca, "units"),
                scale=float(ca.get("scale", 1.0)),
                offset=float(ca.get("offset", 0.0)),
                raw_dtype=ds.dtype.name,
                sensor=_str_attr(ca, "sensor"),
                calibration=dict(_load_json_attr(ca, "calibration", {}) or {}),
            )
            self._ds[name] = ds
        self._ev = dict(f["events"].items()) if "events" in f else {}
        self._gaps_ds = f["gaps"] if "gaps" in f else None
        self.gap_reasons = list(_load_json_attr(self._gaps_ds.attrs, "reasons", [])) if self._gaps_ds is not None \
            else []
        self._truth_cache: dict | None = None

    # -- status ---------------------------------------------------------------------------

    @property
    def status(self) -> str:
        """Effective status: a ``recording`` file whose writer is gone is ``interrupted``."""
        if self._stored_status == "recording" and not _writer_alive(self.path):
            return "interrupted"
        return self._stored_status

    @property
    def status_reason(self) -> str:
        if self._stored_status == "recording" and self.status == "interrupted":
            hint = f"run `labrig recover {self.path}`" if journal_path(self.path).exists() else "no journal to recover from"
            return f"writer stopped without closing the file ({hint})"
        return self._stored_reason

    @property
    def n_samples(self) -> int:
        if not self._ds:
            return 0
        return int(min(ds.shape[0] for ds in self._ds.values()))

    @property
    def duration_s(self) -> float:
        return self.n_samples * self.sample_period_s

    @property
    def gaps(self) -> np.ndarray:
        """(k, 2) int64 rows of (first missing sample index, count)."""
        if self._gaps_ds is None:
            return np.zeros((0, 2), dtype=np.int64)
        return np.asarray(self._gaps_ds[()], dtype=np.int64).reshape(-1, 2)

    def events(self, name: str = "crank_index") -> np.ndarray:
        """Sample indices (int64) of event series ``name``."""
        if name not in self._ev:
            raise SessionError(f"{self.path}: no event series {name!r} (have {sorted(self._ev)})")
        return np.asarray(self._ev[name][()], dtype=np.int64)

    @property
    def event_names(self) -> list[str]:
        return list(self._ev)

    # -- data -----------------------------------------------------------------------------

    def _names(self, channels: str | Sequence[str] | None) -> list[str]:
        if channels is None:
            return list(self.channels)
        if isinstance(channels, str):
            channels = [channels]
        names = list(channels)
        by_phys = {c.physical_name: c.name for c in self.channels.values()}
        out = []
        for n in names:
            if n in self.channels:
                out.append(n)
            elif n in by_phys:
                out.append(by_phys[n])
            else:
                raise SessionError(f"{self.path}: no channel {n!r} (have {list(self.channels)})")
        return out

    def _bounds(self, start: int, stop: int | None) -> tuple[int, int]:
        n = self.n_samples
        start = int(start)
        stop = n if stop is None else int(stop)
        if start < 0:
            start += n
        if stop < 0:
            stop += n
        start = max(0, min(start, n))
        stop = max(start, min(stop, n))
        return start, stop

    def read(self, channels: str | Sequence[str] | None = None, start: int = 0, stop: int | None = None, *,
             raw: bool = False, mask_gaps: bool = False) -> dict[str, np.ndarray]:
        """Samples ``[start, stop)`` of the given channels.

        Returns physical values (float64, ``scale * raw + offset``) keyed by channel name, or
        the raw counts with ``raw=True``.  ``mask_gaps=True`` puts NaN into gap samples (raw
        counts then come back as float64).
        """
        names = self._names(channels)
        start, stop = self._bounds(start, stop)
        out: dict[str, np.ndarray] = {}
        for name in names:
            counts = self._ds[name][start:stop]
            if raw:
                data = counts.astype(np.float64) if mask_gaps else counts
            else:
                spec = self.channels[name]
                data = counts.astype(np.float64) * spec.scale + spec.offset
            out[name] = data
        if mask_gaps:
            for first, count in self.gaps:
                lo, hi = max(first, start), min(first + count, stop)
                if hi > lo:
                    for data in out.values():
                        data[lo - start : hi - start] = np.nan
        return out

    def dataframe(self, channels: str | Sequence[str] | None = None, start: int = 0, stop: int | None = None):
        """pandas DataFrame: ``t_s`` then one column per physical name; ``df.attrs["units"]``."""
        import pandas as pd

        names = self._names(channels)
        start, stop = self._bounds(start, stop)
        data = self.read(names, start, stop)
        idx = np.arange(start, stop, dtype=np.int64)
        cols = {"t_s": idx * self.sample_period_ns / 1e9}
        units = {"t_s": "s"}
        for name in names:
            spec = self.channels[name]
            cols[spec.physical_name] = data[name]
            units[spec.physical_name] = spec.units
        df = pd.DataFrame(cols, index=pd.RangeIndex(start, stop, name="sample"))
        df.attrs["units"] = units
        df.attrs["sample_period_s"] = self.sample_period_s
        df.attrs["channels"] = {self.channels[n].physical_name: n for n in names}
        return df

    def iter_chunks(self, chunk_samples: int = 1 << 20, overlap: int = 0,
                    channels: str | Sequence[str] | None = None) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
        """Yield ``(start, data)`` chunks of physical values.

        Chunk k holds samples ``[max(0, k*chunk_samples - overlap), min((k+1)*chunk_samples, n))``;
        ``start`` is the first sample index of the chunk including the overlap.
        """
        if chunk_samples <= 0 or overlap < 0:
            raise SessionError("chunk_samples must be > 0 and overlap >= 0")
        names = self._names(channels)
        n = self.n_samples
        for s in range(0, n, int(chunk_samples)):
            lo = max(0, s - int(overlap))
            yield lo, self.read(names, lo, min(s + int(chunk_samples), n))

    @property
    def truth(self) -> dict[str, np.ndarray] | None:
        if self._file is None or "truth" not in self._file:
            return None
        if self._truth_cache is None:
            self._truth_cache = {k: v[()] for k, v in self._file["truth"].items()}
        return self._truth_cache

    @property
    def truth_attrs(self) -> dict:
        if self._file is None or "truth" not in self._file:
            return {}
        return {k: _py(v) for k, v in self._file["truth"].attrs.items()}

    def refresh(self) -> None:
        """Pick up samples written since opening (SWMR); reopens once the writer has finished."""
        if self._file is None:
            raise SessionError(f"{self.path}: reader is closed")
        if self._stored_status == "recording" and not _writer_alive(self.path) and not lock_path(self.path).exists():
            # writer finished (or died): reopen to see the final attributes
            self._file.close()
            self._file = None
            self._open()
            return
        if self._file.swmr_mode:
            for ds in list(self._ds.values()) + list(self._ev.values()):
                ds.refresh()
            if self._gaps_ds is not None:
                self._gaps_ds.refresh()

    def info(self) -> dict:
        """JSON-able summary of the session."""
        return {
            "path": str(self.path),
            "format": self.format,
            "format_version": self.format_version,
            "labrig_version": self.labrig_version,
            "status": self.status,
            "status_reason": self.status_reason,
            "created_utc": self.created_utc,
            "sample_period_ns": self.sample_period_ns,
            "sample_period_s": self.sample_period_s,
            "n_samples": self.n_samples,
            "duration_s": self.duration_s,
            "channels": {n: {"units": c.units, "physical_name": c.physical_name, "sensor": c.sensor,
                             "scale": c.scale, "offset": c.offset, "raw_dtype": c.raw_dtype}
                         for n, c in self.channels.items()},
            "gaps": self.gaps.tolist(),
            "conditions": {k: self.conditions.get(k) for k in _FLAT_CONDITION_KEYS}
            | {k: v for k, v in self.conditions.items() if k not in _FLAT_CONDITION_KEYS},
            "simulated": self.simulated,
            "operator": self.operator,
            "notes": self.notes,
            "transport_urls": list(self.transport_urls),
            "devices": self.devices,
            "events": {name: int(ds.shape[0]) for name, ds in self._ev.items()},
            "has_truth": self._file is not None and "truth" in self._file,
        }

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> "SessionReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"SessionReader({str(self.path)!r}, status={self.status!r}, n_samples={self.n_samples})"


def open_session(path: str | os.PathLike) -> SessionReader:
    """Open a session for reading (see :class:`SessionReader`)."""
    return SessionReader(path)


# ----------------------------------------------------------------------------- recover


def _file_opens(path: Path) -> tuple[bool, str | None]:
    """(opens as HDF5, stored status or None)."""
    if not path.exists():
        return False, None
    f, _ = _open_for_read(path)
    if f is None:
        return False, None
    try:
        _ = list(f.keys())
        return True, _str_attr(f.attrs, "status", "") or None
    except Exception:  # noqa: BLE001
        return False, None
    finally:
        f.close()


def recover(path: str | os.PathLike) -> dict:
    """Rebuild a complete, closed session from ``<file>.journal``.

    The new file has status ``interrupted`` and a reason saying it was recovered and how many
    samples it holds.  A damaged original that does not open is kept as ``<file>.damaged``.
    The journal and lock are deleted once the rebuilt file is safely on disk.

    Returns
    -------
    dict
        ``{"path", "n_samples", "status", "recovered_from", "discarded_tail_bytes"}``;
        ``recovered_from`` is ``"journal"`` (or ``"file"`` when the file was already closed
        complete and only a stale journal was removed).

    Raises
    ------
    SessionError
        No journal, unusable journal, or the writer is still running.
    DiskFullError
        No space to write the rebuilt file.
    """
    path = Path(path)
    jpath = journal_path(path)
    if not jpath.exists():
        raise SessionError(f"{path}: no journal {jpath.name} to recover from")
    if _writer_alive(path):
        raise SessionError(f"{path} is still being recorded (writer alive, see {lock_path(path).name}); stop it first")
    opens, stored = _file_opens(path)
    if opens and stored == "complete":
        # closed properly; only the journal/lock clean-up did not happen
        with h5py.File(path, "r") as f:
            n = int(min((ds.shape[0] for ds in f["channels"].values()), default=0))
        jpath.unlink()
        lock_path(path).unlink(missing_ok=True)
        return {"path": str(path), "n_samples": n, "status": stored, "recovered_from": "file",
                "discarded_tail_bytes": 0}

    records, valid, tail = _read_journal(jpath)
    if not records or records[0][0] != b"HEAD":
        raise SessionError(f"{jpath}: journal has no complete header record; nothing to recover")
    meta = json.loads(records[0][1].decode())
    chans = meta["channels"]
    dtypes = [np.dtype(c["raw_dtype"]) for c in chans]
    tmp = Path(str(path) + ".recovering")
    tmp.unlink(missing_ok=True)
    gaps: list[list[int]] = []
    reasons: list[str] = []
    events: dict[str, list[np.ndarray]] = {name: [] for name in meta["event_names"]}
    extra: dict = {}
    devices: dict = dict(meta.get("devices") or {})
    truth = truth_attrs = None
    try:
        with h5py.File(tmp, "w", libver=_LIBVER) as f:
            _create_layout(f, meta)
            columns = _ChannelColumns([f["channels"][c["name"]] for c in chans])

            def add_gap(first: int, count: int, reason: str) -> None:
                if count <= 0:
                    return
                if gaps and gaps[-1][0] + gaps[-1][1] == first:
                    gaps[-1][1] += count
                    if reasons[-1] != reason:
                        reasons[-1] = f"{reasons[-1]}; {reason}"
                else:
                    gaps.append([first, count])
                    reasons.append(reason)
                columns.skip(first + count - columns.n)

            for kind, payload in records[1:]:
                if kind == b"BLCK":
                    first, m = _BLOCK_HEAD.unpack_from(payload, 0)
                    pos = _BLOCK_HEAD.size
                    cols = []
                    for dt in dtypes:
                        size = m * dt.itemsize
                        cols.append(np.frombuffer(payload, dtype=dt, count=m, offset=pos))
                        pos += size
                    if first > columns.n:
                        add_gap(columns.n, first - columns.n, "missing samples")
                    skip = columns.n - first  # overlap should not happen; keep the first copy
                    if skip >= m:
                        continue
                    columns.append([col[skip:] for col in cols])
                elif kind == b"GAP_":
                    first, count = _GAP_HEAD.unpack_from(payload, 0)
                    reason = payload[_GAP_HEAD.size :].decode(errors="replace")
                    if first > columns.n:
                        add_gap(columns.n, first - columns.n, "missing samples")
                    add_gap(max(first, columns.n), first + count - max(first, columns.n), reason)
                elif kind == b"EVNT":
                    (ln,) = struct.unpack_from("<H", payload, 0)
                    name = payload[2 : 2 + ln].decode()
                    events.setdefault(name, []).append(np.frombuffer(payload, dtype=np.int64, offset=2 + ln))
                elif kind == b"ATTR":
                    extra.update(json.loads(payload.decode()))
                elif kind == b"DEVS":
                    devices.update(json.loads(payload.decode()))
                elif kind == b"TRUT":
                    truth, truth_attrs = _unpack_truth(payload)
            columns.sync()
            n = columns.n
            if gaps:
                f["gaps"].resize((len(gaps), 2))
                f["gaps"][:] = np.asarray(gaps, dtype=np.int64)
            for name, parts in events.items():
                if name not in f["events"]:
                    f["events"].create_dataset(name, shape=(0,), maxshape=(None,), chunks=(1024,), dtype=np.int64)
                if parts:
                    arr = np.concatenate(parts)
                    f["events"][name].resize((arr.size,))
                    f["events"][name][:] = arr
            duration = n * int(meta["root_attrs"]["sample_period_ns"]) / 1e9
            reason = (f"recovered from journal by labrig {labrig.__version__} at {_utc_now_iso()}: "
                      f"{n} samples ({duration:.3f} s) restored"
                      + (f", torn tail of {tail} bytes discarded" if tail else "")
                      + (f"; the file itself said status {stored!r}" if stored and stored != "recording" else ""))
            _finalize(f, status="interrupted", reason=reason, n_samples=n, extra_attrs=extra, devices=devices,
                      truth=truth, truth_attrs=truth_attrs, gap_reasons=reasons)
            f.attrs["recovered_utc"] = _utc_now_iso()
        _fsync_path(tmp)
    except (OSError, RuntimeError) as exc:
        tmp.unlink(missing_ok=True)
        if _is_enospc(exc):
            raise DiskFullError(f"disk full while recovering {path}: free space, then run `labrig recover {path}` "
                                "again") from exc
        raise SessionError(f"cannot recover {path}: {_one_line(exc)}") from exc
    recovered_from = "journal"
    if path.exists() and not opens:
        os.replace(path, Path(str(path) + ".damaged"))
        recovered_from = "journal (damaged original kept as .damaged)"
    os.replace(tmp, path)
    _fsync_dir(path)
    jpath.unlink()
    lock_path(path).unlink(missing_ok=True)
    _fsync_dir(path)
    return {"path": str(path), "n_samples": n, "status": "interrupted", "recovered_from": recovered_from,
            "discarded_tail_bytes": tail}


# ----------------------------------------------------------------------------- recalibrate


def recalibrate(path: str | os.PathLike, channel: str, *, scale: float, offset: float,
                calibration: dict | None = None) -> None:
    """Rewrite the calibration attributes of one channel (physical = scale * raw + offset).

    Raises
    ------
    SessionError
        The session is still being recorded, or has no such channel.
    """
    path = Path(path)
    with SessionReader(path) as r:  # validates the file
        if r.status == "recording":
            raise SessionError(f"{path} is still being recorded; recalibrate after it is closed")
        if channel not in r.channels:
            raise SessionError(f"{path}: no channel {channel!r} (have {list(r.channels)})")
    with _open_retry(path, "r+") as f:
        a = f["channels"][channel].attrs
        a["scale"] = float(scale)
        a["offset"] = float(offset)
        if calibration is not None:
            a["calibration"] = _dumps(calibration)
        a["recalibrated_utc"] = _utc_now_iso()
