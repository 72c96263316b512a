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
