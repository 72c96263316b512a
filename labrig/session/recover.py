"""recover (rebuild a session from its journal) and recalibrate (change a channel's scale/offset)."""
from __future__ import annotations

import logging
import json
import os
import struct
from pathlib import Path

import h5py
import numpy as np

import labrig
from labrig.errors import DiskFullError, SessionError

from .columns import _ChannelColumns
from .files import _fsync_dir, _fsync_path, _is_enospc, _one_line, _open_retry
from .format import (
    _LIBVER,
    _add_gap_row,
    _create_layout,
    _dumps,
    _finalize,
    _str_attr,
    _time_scale,
    _utc_now_iso,
    journal_path,
    lock_path,
)
from .journal import _BLOCK_HEAD, _GAP_HEAD, DAMAGED, _damaged_span, _read_journal, _unpack_truth
from .lock import _writer_alive
from . import schema
from .reader import SessionReader, _open_for_read

log = logging.getLogger(__name__)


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


class _Replay:
    """Journal records replayed into a new file: samples into ``columns``, the rest collected."""

    def __init__(self, meta: dict, columns: _ChannelColumns) -> None:
        self.columns = columns
        self.dtypes = [np.dtype(c["raw_dtype"]) for c in meta["channels"]]
        self.gaps: list[list[int]] = []
        self.reasons: list[str] = []
        self.events: dict[str, list[np.ndarray]] = {name: [] for name in meta["event_names"]}
        self.extra: dict = {}
        self.devices: dict = dict(meta.get("devices") or {})
        self.truth = self.truth_attrs = None
        self.lost = self.damaged = self.damaged_bytes = 0
        self._after_damage = False  # samples missing before the next block were in the damaged bytes

    def _gap(self, first: int, count: int, reason: str) -> None:
        if count <= 0:
            return
        _add_gap_row(self.gaps, self.reasons, first, count, reason)
        self.columns.skip(first + count - self.columns.n)

    def _missing_before(self, first: int) -> None:
        """Samples between the last one restored and ``first``: lost with a damaged record, or a gap."""
        count = first - self.columns.n
        if count <= 0:
            return
        if self._after_damage:
            self.lost += count
            self._gap(self.columns.n, count, "journal record damaged: samples not restored")
        else:
            self._gap(self.columns.n, count, "missing samples")

    def record(self, kind: bytes, payload: bytes) -> None:
        if kind == DAMAGED:
            first, end = _damaged_span(payload)
            self.damaged += 1
            self.damaged_bytes += end - first
            self._after_damage = True
            return
        if kind == b"BLCK":
            first, m = _BLOCK_HEAD.unpack_from(payload, 0)
            pos = _BLOCK_HEAD.size
            cols = []
            for dt in self.dtypes:
                cols.append(np.frombuffer(payload, dtype=dt, count=m, offset=pos))
                pos += m * dt.itemsize
            self._missing_before(first)
            self._after_damage = False
            skip = self.columns.n - first  # overlap should not happen; keep the first copy
            if skip < m:
                self.columns.append([col[skip:] for col in cols])
        elif kind == b"GAP_":
            first, count = _GAP_HEAD.unpack_from(payload, 0)
            reason = payload[_GAP_HEAD.size :].decode(errors="replace")
            self._missing_before(first)
            self._after_damage = False
            start = max(first, self.columns.n)
            self._gap(start, first + count - start, reason)
        elif kind == b"EVNT":
            (ln,) = struct.unpack_from("<H", payload, 0)
            name = payload[2 : 2 + ln].decode()
            self.events.setdefault(name, []).append(np.frombuffer(payload, dtype=np.int64, offset=2 + ln))
        elif kind == b"ATTR":
            self.extra.update(json.loads(payload.decode()))
        elif kind == b"DEVS":
            self.devices.update(json.loads(payload.decode()))
        elif kind == b"TRUT":
            self.truth, self.truth_attrs = _unpack_truth(payload)

    def write(self, f: h5py.File) -> int:
        """Samples, gaps and events to ``f``; returns the number of samples."""
        self.columns.sync()
        if self.gaps:
            f["gaps"].resize((len(self.gaps), 2))
            f["gaps"][:] = np.asarray(self.gaps, dtype=np.int64)
        for name, parts in self.events.items():
            if name not in f["events"]:
                f["events"].create_dataset(name, shape=(0,), maxshape=(None,), chunks=(1024,), dtype=np.int64)
            if parts:
                arr = np.concatenate(parts)
                f["events"][name].resize((arr.size,))
                f["events"][name][:] = arr
        return self.columns.n


def recover(path: str | os.PathLike) -> dict:
    """Rebuild a complete, closed session from ``<file>.journal``.

    The new file has status ``interrupted`` and a reason saying it was recovered and how many
    samples it holds.  A damaged original that does not open is kept as ``<file>.damaged``.
    The journal and lock are deleted once the rebuilt file is safely on disk.

    Returns
    -------
    dict
        ``{"path", "n_samples", "status", "recovered_from", "discarded_tail_bytes", "lost_samples",
        "damaged_records", "damaged_bytes", "reason"}``; ``recovered_from`` is ``"journal"`` (or ``"file"``
        when the file was already closed complete and only a stale journal was removed).  Damaged journal
        records are skipped (replay resumes at the next intact record): ``lost_samples`` is how many
        samples they held (a gap in the rebuilt file, reason ``journal record damaged``), ``reason`` the
        file's ``status_reason``.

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
                "discarded_tail_bytes": 0, "lost_samples": 0, "damaged_records": 0, "damaged_bytes": 0,
                "reason": "the file was closed complete; only its stale journal was removed"}

    records, tail = _read_journal(jpath)
    if not records or records[0][0] != b"HEAD":
        raise SessionError(f"{jpath}: journal has no complete header record; nothing to recover")
    meta = json.loads(records[0][1].decode())
    tmp = Path(str(path) + ".recovering")
    tmp.unlink(missing_ok=True)
    try:
        with h5py.File(tmp, "w", libver=_LIBVER) as f:
            _create_layout(f, meta)
            replay = _Replay(meta, _ChannelColumns([f["channels"][c["name"]] for c in meta["channels"]], _time_scale(f)))
            for kind, payload in records[1:]:
                replay.record(kind, payload)
            n = replay.write(f)
            duration = n * int(meta["root_attrs"]["sample_period_ns"]) / 1e9
            reason = (f"recovered from journal by labrig {labrig.__version__} at {_utc_now_iso()}: "
                      f"{n} samples ({duration:.3f} s) restored"
                      + (f"; {replay.lost} samples not restored: {replay.damaged} damaged journal record(s) "
                         f"({replay.damaged_bytes} bytes) skipped" if replay.damaged else "")
                      + (f", torn tail of {tail} bytes discarded" if tail else "")
                      + (f"; the file itself said status {stored!r}" if stored and stored != "recording" else ""))
            _finalize(f, status="interrupted", reason=reason, n_samples=n, extra_attrs=replay.extra,
                      devices=replay.devices, truth=replay.truth, truth_attrs=replay.truth_attrs,
                      gap_reasons=replay.reasons)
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
    log.info("%s: %d samples recovered from %s", path, n, recovered_from)
    return {"path": str(path), "n_samples": n, "status": "interrupted", "recovered_from": recovered_from,
            "discarded_tail_bytes": tail, "lost_samples": replay.lost, "damaged_records": replay.damaged,
            "damaged_bytes": replay.damaged_bytes, "reason": reason}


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
        scale_key, offset_key = schema.SCALE_ATTRS[max(r.format_version, 1)]
        if r.status == "recording":
            raise SessionError(f"{path} is still being recorded; recalibrate after it is closed")
        if channel not in r.channels:
            raise SessionError(f"{path}: no channel {channel!r} (have {list(r.channels)})")
    with _open_retry(path, "r+") as f:
        a = f["channels"][channel].attrs
        a[scale_key] = float(scale)  # (a version 1 file keeps its names: scale, offset)
        a[offset_key] = float(offset)
        if calibration is not None:
            a["calibration"] = _dumps(calibration)
        a["recalibrated_utc"] = _utc_now_iso()
