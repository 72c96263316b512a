"""Channel data buffered per channel and written to HDF5 by whole chunks."""
from __future__ import annotations

from typing import Sequence

import h5py
import numpy as np

from labrig.errors import SessionError

from .format import ChannelSpec


class _ChannelColumns:
    """Equal-length, chunked, unfiltered 1-D datasets (one per channel), written by whole chunks.

    Whole chunks go to the file with ``write_direct_chunk``: no chunk cache, no type conversion,
    about twice as fast as slice assignment (``benchmarks/bench_session.py``). The last, incomplete
    chunk waits in memory until :meth:`sync` writes it, zero-padded (0 is the fill value), and sets
    the datasets' length. So the length in the file never covers samples still in memory, and a
    SWMR reader never reads fill where data is on its way. Gaps (:meth:`skip`) leave whole chunks
    unallocated; they read as the fill value.
    """

    def __init__(self, datasets: Sequence[h5py.Dataset], time_scale: h5py.Dataset | None = None) -> None:
        self._ds = list(datasets)
        self._time = time_scale  # the channels' dimension scale (sample index): grows with them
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
            if self._time is not None:
                self._time.resize((length,))
                self._time[self.length : length] = np.arange(self.length, length, dtype=np.int64)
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


def _check_block(raw: np.ndarray, channels: Sequence[ChannelSpec]) -> np.ndarray:
    """A block of raw counts as an (n, n_channels) integer array; SessionError for any other shape or type."""
    raw = np.asarray(raw)
    if raw.ndim == 1 and len(channels) == 1:
        raw = raw[:, None]
    if raw.ndim != 2 or raw.shape[1] != len(channels):
        raise SessionError(f"block must have shape (n, {len(channels)}) in channel order, got {raw.shape}")
    if raw.dtype.kind not in "iub":
        raise SessionError(f"raw counts must be integers, got dtype {raw.dtype}")
    return raw


def _block_columns(raw: np.ndarray, channels: Sequence[ChannelSpec], dtypes: Sequence[np.dtype]):
    """The columns of an (n, n_channels) block in the channels' raw dtypes: one (n_channels, n) array when
    all channels share a dtype (the journal's layout and the HDF5 columns in one), else a list of 1-D
    arrays. SessionError for counts outside a channel's dtype."""
    if all(d == dtypes[0] for d in dtypes):
        common = dtypes[0]
        if raw.dtype != common:
            lo, hi = np.iinfo(common).min, np.iinfo(common).max
            if not np.can_cast(raw.dtype, common) and (raw.min() < lo or raw.max() > hi):
                raise SessionError(f"raw counts outside the range of {common} ({lo}..{hi})")
            raw = raw.astype(common)
        return np.ascontiguousarray(raw.T)
    columns = []
    for i, (c, dt) in enumerate(zip(channels, dtypes)):
        col = raw[:, i]
        if col.min() < np.iinfo(dt).min or col.max() > np.iinfo(dt).max:
            raise SessionError(f"channel {c.name}: raw counts outside {dt} range")
        columns.append(col.astype(dt))
    return columns

