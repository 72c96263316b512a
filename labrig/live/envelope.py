"""A bounded min/max envelope of the last seconds of several channels, for display.

The samples are cut into *buckets* of ``bucket_samples`` consecutive sample indices (bucket ``k``
holds samples ``k*B .. k*B+B-1`` of the session clock); each bucket keeps the minimum and the maximum
of every channel. A one-sample spike therefore stays in its bucket's maximum (or minimum) whatever the
decimation: no impact vanishes from the trace. The buckets live in a ring of ``n_buckets`` slots sized
from the display window, so memory does not grow with the length of the session.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Envelope", "EnvelopeRing"]


@dataclass
class Envelope:
    """Buckets ``first_bucket .. first_bucket + len(bucket) - 1`` of an :class:`EnvelopeRing`.

    Attributes
    ----------
    bucket : (m,) int64 bucket numbers (bucket ``k`` starts at sample ``k * bucket_samples``)
    lo, hi : (m, n_channels) float64 minimum and maximum per bucket, NaN where no sample arrived (a gap)
    """

    bucket: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


class EnvelopeRing:
    """Min/max envelope of ``n_channels`` over the last ``window_samples`` samples.

    Parameters
    ----------
    n_channels : number of channels (columns of the blocks given to :meth:`push`)
    window_samples : display window (samples); the ring covers at least this many
    max_points : at most this many buckets over the window (the bucket size follows)

    Memory is ``2 * n_buckets * n_channels`` float64 plus ``n_buckets`` int64, fixed at construction.
    """

    def __init__(self, n_channels: int, window_samples: int, max_points: int = 1500) -> None:
        if n_channels < 1 or window_samples < 1 or max_points < 2:
            raise ValueError("an envelope needs >= 1 channel, a window >= 1 sample and >= 2 points")
        self.n_channels = int(n_channels)
        self.bucket_samples = max(1, math.ceil(window_samples / max_points))
        self.n_buckets = math.ceil(window_samples / self.bucket_samples) + 1  # +1: the bucket being filled
        self._lo = np.full((self.n_buckets, self.n_channels), np.nan)
        self._hi = np.full((self.n_buckets, self.n_channels), np.nan)
        self._id = np.full(self.n_buckets, -1, dtype=np.int64)  # which bucket each slot holds
        self.last_bucket = -1  # newest bucket that holds a sample (it may still be filling)
        self.next_sample = 0  # one past the newest sample pushed

    @property
    def nbytes(self) -> int:
        """Bytes held by the ring (constant)."""
        return self._lo.nbytes + self._hi.nbytes + self._id.nbytes

    def push(self, first_sample: int, values: np.ndarray) -> None:
        """Add samples ``first_sample .. first_sample + n - 1`` (values ``(n, n_channels)``, physical units).

        Samples before :attr:`next_sample` (already pushed) are ignored; a jump forward leaves the
        buckets in between empty (NaN: a gap). Vectorised: one ``reduceat`` per block.
        """
        values = np.asarray(values, dtype=np.float64).reshape(-1, self.n_channels)
        first = int(first_sample)
        if first < self.next_sample:
            values = values[self.next_sample - first:]
            first = self.next_sample
        n = len(values)
        if n == 0:
            return
        B = self.bucket_samples
        # only the newest n_buckets buckets can stay in the ring
        keep_from = max(0, (first + n - 1) // B - self.n_buckets + 1) * B - first
        if keep_from > 0:
            values, first, n = values[keep_from:], first + keep_from, n - keep_from
        ids = (first + np.arange(n, dtype=np.int64)) // B
        starts = np.flatnonzero(np.concatenate(([True], ids[1:] != ids[:-1])))
        lo = np.minimum.reduceat(values, starts, axis=0)
        hi = np.maximum.reduceat(values, starts, axis=0)
        bucket = ids[starts]
        slots = bucket % self.n_buckets
        same = (self._id[slots] == bucket)[:, None]  # a bucket that already holds samples: merge
        self._lo[slots] = np.where(same, np.fmin(self._lo[slots], lo), lo)
        self._hi[slots] = np.where(same, np.fmax(self._hi[slots], hi), hi)
        self._id[slots] = bucket
        self.last_bucket = max(self.last_bucket, int(bucket[-1]))
        self.next_sample = first + n

    def since(self, bucket: int = -1) -> Envelope:
        """Buckets from ``bucket`` (clipped to the oldest in the ring) to :attr:`last_bucket` inclusive.

        Give the ``last_bucket`` of the previous call to get the buckets that changed since (the
        last one may have been filling then); ``-1`` gives the whole ring.
        """
        if self.last_bucket < 0:
            empty = np.zeros((0, self.n_channels))
            return Envelope(np.zeros(0, dtype=np.int64), empty, empty.copy())
        first = max(int(bucket), self.last_bucket - self.n_buckets + 1, 0)
        wanted = np.arange(first, self.last_bucket + 1, dtype=np.int64)
        slots = wanted % self.n_buckets
        held = (self._id[slots] == wanted)[:, None]
        return Envelope(wanted, np.where(held, self._lo[slots], np.nan), np.where(held, self._hi[slots], np.nan))
