"""The crash journal ``<file>.journal``: append-only, CRC-protected records of every block, gap and event."""
from __future__ import annotations

import io
import json
import os
import struct
import zlib
from pathlib import Path
from typing import Callable

import numpy as np

from labrig.errors import SessionError

from .format import _dumps

_JOURNAL_MAGIC = b"LRJRNL1\n"


_REC_HEAD = struct.Struct("<4sII")  # kind, payload length, crc32(kind + payload)


_BLOCK_HEAD = struct.Struct("<qI")  # first sample, n samples


_GAP_HEAD = struct.Struct("<qq")  # first sample, count


class Journal:
    """Append-only record file: ``magic`` then records ``kind(4) len(u32) crc32(u32) payload``.

    ``before_write`` is a test hook: called with the number of bytes about to be written,
    it may raise ``OSError(errno.ENOSPC, ...)`` to simulate a full disk.
    """

    def __init__(self, path: Path):
        self.path = path
        self.before_write: Callable[[int], None] | None = None
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND, 0o644)
        try:
            self._write_all(_JOURNAL_MAGIC)
        except BaseException:  # (a full disk) the journal is ours: O_EXCL made it
            self.close()
            path.unlink(missing_ok=True)
            raise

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


#: Record kinds a journal holds; with the CRC they mark where records start (see :func:`_read_journal`).
_KINDS = (b"HEAD", b"BLCK", b"GAP_", b"EVNT", b"ATTR", b"DEVS", b"TRUT")


#: Pseudo-record that :func:`_read_journal` puts where it skipped damaged bytes: payload (first, end) offsets.
DAMAGED = b"DMGD"


_DAMAGED_SPAN = struct.Struct("<qq")


def _record_at(data: bytes, pos: int) -> tuple[bytes, bytes, int] | None:
    """The intact record that starts at byte ``pos``: (kind, payload, end offset), or None."""
    if pos + _REC_HEAD.size > len(data):
        return None
    kind, length, crc = _REC_HEAD.unpack_from(data, pos)
    start = pos + _REC_HEAD.size
    end = start + length
    if kind not in _KINDS or end > len(data):
        return None
    payload = memoryview(data)[start:end]
    if zlib.crc32(payload, zlib.crc32(kind)) != crc:
        return None
    return kind, bytes(payload), end


def _next_record(data: bytes, pos: int) -> int | None:
    """Offset of the first intact record after ``pos``: the next place where a known kind begins a
    record whose CRC matches (a false match inside a payload needs a 32-bit CRC collision)."""
    while True:
        hits = [h for h in (data.find(kind, pos) for kind in _KINDS) if h >= 0]
        if not hits:
            return None
        pos = min(hits)
        if _record_at(data, pos) is not None:
            return pos
        pos += 1


def _read_journal(path: Path) -> tuple[list[tuple[bytes, bytes]], int]:
    """Parse a journal; returns (records, discarded tail bytes).

    A record that is damaged (CRC mismatch, impossible length, unknown kind) is skipped: parsing
    resynchronises on the next intact record, and a :data:`DAMAGED` pseudo-record with the skipped
    byte range (first, end) stands in the list where the damaged bytes were. Bytes after the last intact
    record (a record torn by the crash) are the discarded tail.
    """
    data = path.read_bytes()
    if not data.startswith(_JOURNAL_MAGIC):
        raise SessionError(f"{path} is not a labrig journal (bad magic): cannot recover from it")
    pos = len(_JOURNAL_MAGIC)
    records: list[tuple[bytes, bytes]] = []
    while pos < len(data):
        rec = _record_at(data, pos)
        if rec is None:
            nxt = _next_record(data, pos + 1)
            if nxt is None:
                break
            records.append((DAMAGED, _DAMAGED_SPAN.pack(pos, nxt)))
            pos = nxt
            continue
        kind, payload, pos = rec
        records.append((kind, payload))
    return records, len(data) - pos


def _damaged_span(payload: bytes) -> tuple[int, int]:
    """(first, end) byte offsets of a :data:`DAMAGED` pseudo-record."""
    return _DAMAGED_SPAN.unpack(payload)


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
