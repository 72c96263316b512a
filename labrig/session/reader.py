"""SessionReader and open_session: read a session, also while it is being recorded."""
from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Iterator, Sequence

import h5py
import numpy as np

from labrig.errors import LabrigError, SessionError, SessionFormatError

from .files import _one_line
from .format import (
    _FLAT_CONDITION_KEYS,
    FORMAT_NAME,
    FORMAT_VERSION,
    ChannelSpec,
    _py,
    _str_attr,
    journal_path,
    lock_path,
)
from . import schema
from .lock import _writer_alive

#: The derived strain column of :meth:`SessionReader.dataframe` and ``labrig export``, and its units.
STRAIN_COLUMN = "strain_microstrain"
STRAIN_UNITS = "microstrain"  # µε; the spelling of the model sessions' strain channel


def _open_for_read(path: Path, chunk_cache_bytes: int | None = None) -> tuple[h5py.File | None, Exception | None]:
    """Open read-only: plainly first, in SWMR-read mode only for a file marked open for (SWMR) writing.

    A plain open of a damaged file fails fast; an SWMR-read open retries checksum failures
    for a long time, so it is used only where it is needed (live or crashed SWMR writer).
    ``chunk_cache_bytes``: HDF5's raw-data chunk cache per dataset (None: h5py's default).
    """
    kw = {} if chunk_cache_bytes is None else {"rdcc_nbytes": int(chunk_cache_bytes)}
    try:
        return h5py.File(path, "r", **kw), None
    except Exception as exc:  # noqa: BLE001 - h5py raises OSError/ValueError/KeyError
        text = str(exc).lower()
        if "already open for write" not in text and "swmr" not in text:
            return None, exc
    try:
        return h5py.File(path, "r", swmr=True, **kw), None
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

    def __init__(self, path: str | os.PathLike, *, chunk_cache_bytes: int | None = None):
        self.path = Path(path)
        self._file: h5py.File | None = None
        self._chunk_cache_bytes = chunk_cache_bytes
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
        for _attempt in range(40):
            f, last = _open_for_read(p, self._chunk_cache_bytes)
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
        if "channels" not in f or not isinstance(f["channels"], h5py.Group):
            raise SessionFormatError(f"{self.path}: damaged session (no /channels group)")
        try:
            self._load_checked(f)
        except schema.Invalid as exc:
            raise self._fail(f"invalid session: {exc}") from None

    def _load_checked(self, f: h5py.File) -> None:
        """Every attribute and table the reader uses, each checked (:mod:`labrig.session.schema`)."""
        a = f.attrs
        top = schema.root(a)
        self.format_version = top["format_version"]
        if self.format_version > FORMAT_VERSION:
            raise SessionFormatError(
                f"{self.path}: session format version {self.format_version} is newer than this labrig "
                f"({FORMAT_VERSION}); upgrade labrig"
            )
        self._stored_status = top["status"]
        self._stored_reason = schema.text_attr(a, "status_reason", "root")
        self.created_utc = schema.text_attr(a, "created_utc", "root")
        self.labrig_version = schema.text_attr(a, "labrig_version", "root")
        self.sample_period_ns = top["sample_period_ns"]
        self.sample_period_s = self.sample_period_ns / 1e9
        self.operator = schema.text_attr(a, "operator", "root")
        self.notes = schema.text_attr(a, "notes", "root")
        self.transport_urls = top["transport_urls"]
        self.simulated = bool(a.get("simulated", False))
        self.rig = top["rig"]
        self.conditions = top["conditions"]
        #: How an imported session was made (``labrig import``: source file, format, channel map, resampling,
        #: quantisation) and the source file's own metadata; empty for recordings.
        self.imported = schema.json_attr(a, "import", "root", dict, {})
        self.source_metadata = schema.json_attr(a, "source_metadata", "root", dict, {})
        self.devices = schema.devices(f)
        self.channels: dict[str, ChannelSpec] = {}
        self._ds: dict[str, h5py.Dataset] = {}
        grp = f["channels"]
        time = schema.time_scale(grp, self.format_version)  # /channels/time (version 2): not a channel
        order = [n for n in schema.json_attr(grp.attrs, "order", "/channels", list, []) if n in grp and n != time]
        order += sorted(n for n in grp if n not in order and n != time)
        for name in order:
            self.channels[name] = schema.channel(name, grp[name], self.format_version)
            self._ds[name] = grp[name]
        closed = self._stored_status != "recording"
        schema.lengths(self._ds, a, closed)
        n = self.n_samples
        if time is not None:
            schema.time_values(grp, self._ds, n, self.sample_period_ns, closed)
        self._ev = dict(f["events"].items()) if "events" in f else {}
        schema.events(self._ev, n, closed)
        self._gaps_ds = f["gaps"] if "gaps" in f else None
        schema.gaps(self._gaps_ds, n, closed)
        self.gap_reasons = schema.json_attr(self._gaps_ds.attrs, "reasons", "/gaps", list, []) \
            if self._gaps_ds is not None else []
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
                data = counts.astype(np.float64)  # then scale and offset in place (the same values)
                data *= spec.scale
                data += spec.offset
            out[name] = data
        if mask_gaps:
            for first, count in self.gaps:
                lo, hi = max(first, start), min(first + count, stop)
                if hi > lo:
                    for data in out.values():
                        data[lo - start : hi - start] = np.nan
        return out

    def dataframe(self, channels: str | Sequence[str] | None = None, start: int = 0, stop: int | None = None, *,
                  strain: bool = True, mask_gaps: bool = False):
        """pandas DataFrame: ``t_s`` then one column per physical name; ``df.attrs["units"]``.

        ``t_s`` is ``sample index * sample_period_s`` (s, float64: full resolution, the values of the
        ``/channels/time`` coordinate). With ``strain`` and a ``strain_bridge`` channel among ``channels``,
        a ``strain_microstrain`` column (µε) follows, converted with the recorded bridge constants and the
        recorded zero (calibration ``zero_offset_V``; :func:`labrig.analysis.signals.strain.volts_to_microstrain`).
        ``mask_gaps=True`` puts NaN into gap samples (see :meth:`read`).
        """
        import pandas as pd

        names = self._names(channels)
        start, stop = self._bounds(start, stop)
        data = self.read(names, start, stop, mask_gaps=mask_gaps)
        idx = np.arange(start, stop, dtype=np.int64)
        cols = {"t_s": idx * self.sample_period_s}
        units = {"t_s": "s"}
        for name in names:
            spec = self.channels[name]
            cols[spec.physical_name] = data[name]
            units[spec.physical_name] = spec.units
        if strain and "strain_bridge" in names and STRAIN_COLUMN not in cols:
            cols[STRAIN_COLUMN] = self.microstrain(data["strain_bridge"])
            units[STRAIN_COLUMN] = STRAIN_UNITS
        df = pd.DataFrame(cols, index=pd.RangeIndex(start, stop, name="sample"))
        df.attrs["units"] = units
        df.attrs["sample_period_s"] = self.sample_period_s
        df.attrs["channels"] = {self.channels[n].physical_name: n for n in names}
        return df

    def microstrain(self, strain_bridge_V: np.ndarray) -> np.ndarray:
        """Bridge amplifier output (V) of this session to strain (µε), with the ``strain_bridge`` channel's
        recorded bridge constants and zero (``zero_offset_V``, default 0 V)."""
        from labrig.analysis.signals.strain import BridgeConfig, volts_to_microstrain

        if "strain_bridge" not in self.channels:
            raise SessionError(f"{self.path}: no strain_bridge channel to convert to microstrain")
        cal = self.channels["strain_bridge"].calibration or {}
        try:
            cfg = BridgeConfig.from_calibration(cal)
            zero_V = float(cal.get("zero_offset_V", 0.0))
        except (LabrigError, TypeError, ValueError) as exc:
            raise SessionFormatError(f"{self.path}: strain_bridge calibration cannot be used ({exc}); "
                                     "recalibrate the channel (labrig.session.recalibrate)") from None
        return volts_to_microstrain(strain_bridge_V, cfg, zero_V=zero_V)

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
        } | ({"import": self.imported} if self.imported else {})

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


def open_session(path: str | os.PathLike, *, chunk_cache_bytes: int | None = None) -> SessionReader:
    """Open a session for reading (see :class:`SessionReader`).

    ``chunk_cache_bytes``: HDF5's chunk cache per dataset (bytes; default: h5py's, 8 MB with h5py 3.16 / HDF5 2.0). A single
    sequential pass reads every chunk once, so the cache only costs memory: up to 8 MB per channel read,
    filled over the first ~25 minutes of a session (``analyse_session`` opens with 0)."""
    return SessionReader(path, chunk_cache_bytes=chunk_cache_bytes)


def recording_warning(path: str | os.PathLike) -> str | None:
    """One line saying that session ``path`` is still being recorded, so that what is read from it now is
    partial; None for a session that is not being recorded. (Raises SessionFormatError like
    :func:`open_session` for a file that is not a readable session.)"""
    with SessionReader(path) as s:
        if s.status != "recording":
            return None
        return (f"{s.path} is still being recorded: this covers only the {s.n_samples} samples "
                f"({s.duration_s:.1f} s) written so far (partial data)")

