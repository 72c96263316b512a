"""The stream decoder of the labrig wire protocol: whole buffers in, data blocks, messages and gaps out.

The buffer is split at its zero bytes with numpy, all its frames are COBS-decoded and CRC-checked in one
compiled pass (:func:`labrig.drivers.frames._cobs_decode_chunks`; byte stuffing is serial within a frame),
and the headers and samples are parsed with array operations. The only per-frame Python work is the
handling of JSON messages, which are rare.

Every DATA frame carries the sample counter of its first sample modulo :data:`COUNTER_MODULUS`.
:class:`StreamDecoder` keeps, per stream, the next expected *unwrapped* counter (a Python int that grows
without bound), reports lost samples as :class:`Gap` objects and drops frames whose counter lies behind the
expected one (stale or duplicated frames).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from labrig.drivers.frames import (_DATA_OVERHEAD, _HALF_MODULUS, _MAX_UNWRAPPED, _MESSAGE_OVERHEAD, COMMAND,
                                   COUNTER_MODULUS, CRC_BYTES, DATA, DATA_PREFIX_BYTES, HEADER_BYTES,
                                   MAX_ENCODED_BYTES, PROTOCOL_VERSION, REPLY, _check_u8, _cobs_decode_chunks,
                                   _exclusive_cumsum)
from labrig.errors import ProtocolError


@dataclass
class DataBlock:
    """Consecutive samples of one stream.

    Attributes
    ----------
    stream_id : int
    first_sample : int
        Unwrapped counter of ``samples[0]`` (monotonic, may exceed 2**32).
    samples : numpy.ndarray
        (n, n_channels) uint16 raw ADC counts.
    """

    stream_id: int
    first_sample: int
    samples: np.ndarray
    #: corrupt chunks received after the previous good DATA frame (of any stream) and before or among
    #: this block's frames: the frames lost in the gap before the block, so a receiver can tell which
    #: corrupt frames belong to the samples it keeps
    corrupt_frames: int = 0


@dataclass
class Message:
    """A decoded COMMAND or REPLY frame; ``kind`` is :data:`COMMAND` or :data:`REPLY`."""

    kind: int
    stream_id: int
    seq: int
    body: dict


@dataclass
class Gap:
    """``count`` samples of a stream, from unwrapped counter ``first_sample`` on, never arrived."""

    stream_id: int
    first_sample: int
    count: int


@dataclass
class Discontinuity:
    """The device counter of ``stream_id`` left its sequence: it went back by more than the
    decoder's ``stale_window`` (a reset, a brown-out) or forward by more than its ``gap_window``.

    The frame that broke the sequence, and those continuing it, are delivered from unwrapped
    counter ``first_sample`` on (the next expected one: no samples invented, none dropped); the
    time between the last sample before it and this frame is not known from the counter.
    ``expected_counter`` and ``counter`` are the wire counters (mod 2**32): the one expected and
    the one received.
    """

    stream_id: int
    first_sample: int
    expected_counter: int
    counter: int

    @property
    def jump(self) -> int:
        """Signed counter jump in samples (negative: backwards), from the nearer direction mod 2**32."""
        d = (self.counter - self.expected_counter) % COUNTER_MODULUS
        return d - COUNTER_MODULUS if d >= _HALF_MODULUS else d

    def describe(self) -> str:
        """One line: what the counter did."""
        kind = "restarted at 0" if self.counter == 0 else ("jumped back" if self.jump < 0 else "jumped forward")
        return (f"device counter {kind} ({self.expected_counter} expected, {self.counter} received, "
                f"{self.jump:+d} samples)")


@dataclass
class DecodeResult:
    """What one :meth:`StreamDecoder.feed` call produced (counts are for that call only)."""

    blocks: list[DataBlock] = field(default_factory=list)
    messages: list[Message] = field(default_factory=list)
    gaps: list[Gap] = field(default_factory=list)
    discontinuities: list[Discontinuity] = field(default_factory=list)
    corrupt_frames: int = 0
    bytes_discarded: int = 0


def _distinct(values: np.ndarray) -> list[int]:
    """Sorted distinct values of a non-empty int array (cheap when all are equal)."""
    if (values == values[0]).all():
        return [int(values[0])]
    return np.unique(values).tolist()


def _gather_u16(flat: np.ndarray, at: np.ndarray) -> np.ndarray:
    return flat[at].astype(np.int64) | (flat[at + 1].astype(np.int64) << 8)


def _gather_u32(flat: np.ndarray, at: np.ndarray) -> np.ndarray:
    return _gather_u16(flat, at) | (_gather_u16(flat, at + 2) << 16)


class StreamDecoder:
    """Incremental, vectorised decoder of a labrig byte stream.

    Feed it whatever the transport delivers; it returns the decoded data blocks, messages and
    gaps. An incomplete trailing frame is kept for the next call. Bad input never raises.

    Parameters
    ----------
    stale_window : int
        A frame whose counter lies at most this many samples behind the expected one is stale
        (a duplicate or late frame): dropped. Further behind is a :class:`Discontinuity`.
        Default: half the counter range (everything behind is stale).
    gap_window : int
        A frame whose counter lies at most this many samples ahead of the expected one follows a
        gap of lost samples; further ahead is a :class:`Discontinuity`. Default: just under half the
        counter range (every forward jump is a gap).

    Attributes (cumulative)
    -----------------------
    frames_ok : int
        Frames that passed all checks and were used (DATA frames not stale, and messages).
    frames_corrupt : int
        Non-empty chunks between delimiters that failed COBS, length, header, CRC or JSON checks.
    frames_stale : int
        Valid DATA frames dropped because their counter was behind the expected one.
    bytes_discarded : int
        Bytes of corrupt frames (delimiter included) and of over-long garbage.
    samples_ok : int
        Samples (instants, not channel values) delivered in blocks.
    samples_lost : int
        Samples reported in gaps.
    """

    def __init__(self, *, stale_window: int = _HALF_MODULUS, gap_window: int = _HALF_MODULUS - 1) -> None:
        if not 0 <= stale_window <= _HALF_MODULUS or not 0 <= gap_window < _HALF_MODULUS:
            raise ProtocolError(f"stale_window={stale_window} and gap_window={gap_window} must lie in 0..2**31")
        self._behind_limit = COUNTER_MODULUS - stale_window  # d >= this: stale
        self._gap_window = gap_window
        self._pending = bytearray()
        self._skipping = False  # inside an over-long chunk: discard up to the next delimiter
        self._expected: dict[int, int] = {}  # next expected counter per stream, unwrapped device counter
        self._shift: dict[int, int] = {}  # delivered first_sample = unwrapped device counter + shift (moved by discontinuities)
        self._corrupt_pending = 0  # corrupt chunks since the last good DATA frame
        self.frames_ok = 0
        self.frames_corrupt = 0
        self.frames_stale = 0
        self.bytes_discarded = 0
        self.samples_ok = 0
        self.samples_lost = 0

    def expect(self, stream_id: int, next_sample: int) -> None:
        """Set the next expected unwrapped counter of ``stream_id`` (e.g. from the start reply).

        Samples between ``next_sample`` and the first frame received are then reported as a gap.
        """
        stream_id = _check_u8("stream_id", stream_id)
        next_sample = int(next_sample)
        if not 0 <= next_sample < _MAX_UNWRAPPED:
            raise ProtocolError(f"next_sample={next_sample} is outside 0..2**62")
        self._expected[stream_id] = next_sample
        self._shift[stream_id] = 0

    @property
    def corrupt_pending(self) -> int:
        """Corrupt frames received since the last good DATA frame (not yet in any block's ``corrupt_frames``)."""
        return self._corrupt_pending

    def expected(self, stream_id: int) -> int | None:
        """The next expected unwrapped counter of ``stream_id``, or None before its first frame."""
        if stream_id not in self._expected:
            return None
        return self._expected[stream_id] + self._shift.get(stream_id, 0)

    # -- feeding ---------------------------------------------------------------------------

    def feed(self, data: bytes) -> DecodeResult:
        """Decode ``data`` (plus any incomplete frame kept from the previous call).

        Parameters
        ----------
        data : bytes-like
            Raw bytes from the transport, in order.

        Returns
        -------
        DecodeResult
            Blocks (consecutive good DATA frames of a stream merged), messages in order, gaps,
            and this call's count of corrupt frames and discarded bytes.
        """
        result = DecodeResult()
        carried = self._corrupt_pending
        chunk = bytes(data)
        if self._skipping:
            cut = chunk.find(b"\x00")
            if cut < 0:
                result.bytes_discarded += len(chunk)
                self._account(result, carried)
                return result
            result.bytes_discarded += cut + 1
            result.corrupt_frames += 1
            self._skipping = False
            chunk = chunk[cut + 1 :]
        if b"\x00" not in chunk:
            self._pending += chunk
            self._check_overlong(result)
            self._account(result, carried)
            return result
        raw = bytes(self._pending) + chunk if self._pending else chunk
        buf = np.frombuffer(raw, dtype=np.uint8)
        delims = np.flatnonzero(buf == 0)
        last = int(delims[-1])
        self._pending = bytearray(raw[last + 1 :])
        self._check_overlong(result)
        self._decode_buffer(buf, delims, result, carried + result.corrupt_frames)
        self._account(result, carried)
        return result

    def _check_overlong(self, result: DecodeResult) -> None:
        if len(self._pending) > MAX_ENCODED_BYTES:
            result.bytes_discarded += len(self._pending)
            self._pending = bytearray()
            self._skipping = True

    def _account(self, result: DecodeResult, carried: int) -> None:
        self.frames_corrupt += result.corrupt_frames
        self.bytes_discarded += result.bytes_discarded
        self._corrupt_pending = carried + result.corrupt_frames - sum(b.corrupt_frames for b in result.blocks)

    def _decode_buffer(self, buf: np.ndarray, delims: np.ndarray, result: DecodeResult, corrupt_before: int) -> None:
        starts = np.empty_like(delims)
        starts[0] = 0
        starts[1:] = delims[:-1] + 1
        ends = delims
        lens = ends - starts
        nonempty = lens > 0  # an empty chunk is an idle/flush delimiter: legal, not counted
        n_chunks = len(starts)
        good = np.zeros(n_chunks, dtype=bool)

        cand = np.flatnonzero(nonempty & (lens <= MAX_ENCODED_BYTES))
        if cand.size:
            valid, decoded, dec_len, crc_ok = _cobs_decode_chunks(buf, starts[cand], ends[cand])
            ci = cand[valid]
            plen = dec_len[valid]
            off = _exclusive_cumsum(plen)
            self._parse_payloads(decoded, ci, off, plen, crc_ok[valid], good, nonempty, corrupt_before, result)

        bad = nonempty & ~good
        result.corrupt_frames += int(np.count_nonzero(bad))
        result.bytes_discarded += int(lens[bad].sum() + np.count_nonzero(bad))

    def _parse_payloads(
        self,
        flat: np.ndarray,
        chunk_index: np.ndarray,
        off: np.ndarray,
        plen: np.ndarray,
        crc_ok: np.ndarray,
        good: np.ndarray,
        nonempty: np.ndarray,
        corrupt_before: int,
        result: DecodeResult,
    ) -> None:
        # length, CRC (checked while un-stuffing), version, type, sizes
        ok = (plen >= HEADER_BYTES + CRC_BYTES) & crc_ok
        chunk_index, off, plen = chunk_index[ok], off[ok], plen[ok]
        if not chunk_index.size:
            return
        version = flat[off]
        kind = flat[off + 1]
        stream = flat[off + 2].astype(np.int64)
        ok = (version == PROTOCOL_VERSION) & (
            ((kind == DATA) & (plen >= _DATA_OVERHEAD))
            | (((kind == COMMAND) | (kind == REPLY)) & (plen >= _MESSAGE_OVERHEAD))
        )
        is_data = ok & (kind == DATA)
        didx = np.flatnonzero(is_data)
        n_samp = np.zeros(len(off), dtype=np.int64)
        n_chan = np.zeros(len(off), dtype=np.int64)
        if didx.size:
            n_samp[didx] = _gather_u16(flat, off[didx] + 7)
            n_chan[didx] = flat[off[didx] + 9]
            ok[didx] &= (n_chan[didx] >= 1) & (plen[didx] == _DATA_OVERHEAD + 2 * n_samp[didx] * n_chan[didx])
        # messages (rare): JSON per frame
        view = memoryview(flat)
        for i in np.flatnonzero(ok & (kind != DATA)).tolist():
            a = int(off[i])
            b = a + int(plen[i]) - CRC_BYTES
            seq = int(flat[a + 3]) | (int(flat[a + 4]) << 8)
            try:
                body = json.loads(bytes(view[a + 5 : b]).decode("utf-8"))
            except (UnicodeDecodeError, ValueError):
                body = None
            if not isinstance(body, dict):
                ok[i] = False
                continue
            result.messages.append(Message(int(kind[i]), int(stream[i]), seq, body))
            self.frames_ok += 1
        good[chunk_index[ok]] = True

        data_ok = np.flatnonzero(ok & (kind == DATA))
        if data_ok.size:
            # corrupt chunks (all checks are done: good is final) before each DATA frame, since the one before it
            bad_so_far = np.cumsum(nonempty & ~good)
            at = bad_so_far[chunk_index[data_ok]]
            corrupt_ahead = np.diff(at, prepend=0)
            corrupt_ahead[0] += corrupt_before
            counter = _gather_u32(flat, off[data_ok] + 3)
            self._handle_data(
                flat,
                chunk_index[data_ok],
                stream[data_ok],
                counter,
                n_samp[data_ok],
                n_chan[data_ok],
                off[data_ok],
                plen[data_ok],
                corrupt_ahead,
                result,
            )

    def _handle_data(
        self,
        flat: np.ndarray,
        chunk_index: np.ndarray,
        stream: np.ndarray,
        counter: np.ndarray,
        n_samp: np.ndarray,
        n_chan: np.ndarray,
        off: np.ndarray,
        plen: np.ndarray,
        corrupt_ahead: np.ndarray,
        result: DecodeResult,
    ) -> None:
        """Counter tracking, gaps, stale frames, discontinuities, block merging and sample extraction."""
        accepted_parts: list[np.ndarray] = []  # frame indices (into these arrays), stream-major
        unwrapped = np.zeros(len(stream), dtype=np.int64)
        runs: list[tuple[int, int, int, int, int]] = []  # (chunk, stream, first_sample, a, b)
        gaps: list[tuple[int, Gap]] = []
        n_acc = 0
        for sid in _distinct(stream):
            fi = np.flatnonzero(stream == sid)
            c = counter[fi]
            n = n_samp[fi]
            expected = self._expected.get(sid, int(c[0]))
            shift = self._shift.get(sid, 0)
            d = np.empty(len(fi), dtype=np.int64)
            d[0] = (int(c[0]) - expected) % COUNTER_MODULUS
            d[1:] = (c[1:] - c[:-1] - n[:-1]) % COUNTER_MODULUS
            restart = np.zeros(len(fi), dtype=bool)  # a discontinuity starts at this frame
            if np.all(d <= self._gap_window):
                u = expected + np.cumsum(d + n) - n + shift
                acc = fi
                dg = d
            else:  # stale/duplicate frames or discontinuities: the straightforward per-frame rule
                keep = np.zeros(len(fi), dtype=bool)
                u = np.zeros(len(fi), dtype=np.int64)
                dg = np.zeros(len(fi), dtype=np.int64)
                for k, (ck, nk) in enumerate(zip(c.tolist(), n.tolist())):
                    dk = (ck - expected) % COUNTER_MODULUS
                    if dk >= self._behind_limit:
                        continue
                    keep[k] = True
                    if dk > self._gap_window:  # out of sequence: continue where we were, say so
                        new = expected - expected % COUNTER_MODULUS + ck
                        result.discontinuities.append(
                            Discontinuity(sid, expected + shift, expected % COUNTER_MODULUS, ck))
                        shift += expected - new
                        expected, dk = new, 0
                        restart[k] = True
                    dg[k] = dk
                    u[k] = expected + dk + shift
                    expected = expected + dk + nk
                self.frames_stale += int(len(fi) - np.count_nonzero(keep))
                acc, u, dg, restart = fi[keep], u[keep], dg[keep], restart[keep]
            if not acc.size:
                continue
            unwrapped[acc] = u
            self._shift[sid] = shift
            self._expected[sid] = int(u[-1] + n_samp[acc[-1]] - shift)
            for k in np.flatnonzero(dg > 0).tolist():
                gaps.append(
                    (int(chunk_index[acc[k]]), Gap(sid, int(u[k] - dg[k]), int(dg[k])))
                )
            # runs of contiguous frames with equal channel count, never across a discontinuity
            ch = n_chan[acc]
            brk = np.flatnonzero((u[1:] != u[:-1] + n_samp[acc[:-1]]) | (ch[1:] != ch[:-1]) | restart[1:]) + 1
            bounds = [0, *brk.tolist(), len(acc)]
            for a, b in zip(bounds[:-1], bounds[1:]):
                runs.append((int(chunk_index[acc[a]]), sid, int(u[a]), n_acc + a, n_acc + b))
            accepted_parts.append(acc)
            n_acc += len(acc)
        self.frames_ok += n_acc

        if accepted_parts:
            order = np.concatenate(accepted_parts)
            values = n_samp[order] * n_chan[order]
            dst = _exclusive_cumsum(values)
            out = np.empty(int(values.sum()), dtype=np.uint16)
            o_plen = plen[order]
            o_off = off[order]
            first_value = HEADER_BYTES + DATA_PREFIX_BYTES
            for length in _distinct(o_plen):  # frames of equal length in one step
                sel = np.flatnonzero(o_plen == length) if len(o_plen) > 1 else np.zeros(1, np.int64)
                n_val = (length - _DATA_OVERHEAD) // 2
                if n_val == 0:
                    continue
                at = o_off[sel]
                if len(at) == 1 or (np.diff(at) == length).all():  # back to back in flat (usual case)
                    rows = flat[at[0] : at[-1] + length].reshape(len(sel), length)
                    rows = rows[:, first_value : first_value + 2 * n_val]  # a strided view, copied once below
                else:  # one gather of whole rows of equal width through a sliding-window view
                    windows = np.lib.stride_tricks.sliding_window_view(flat, 2 * n_val)
                    rows = windows[at + first_value]
                vals = rows.view("<u2")
                d = dst[sel]
                if d[-1] - d[0] == n_val * (len(sel) - 1):  # destinations contiguous (usual case)
                    out[d[0] : d[-1] + n_val].reshape(len(sel), n_val)[...] = vals
                else:
                    out[d[:, None] + np.arange(n_val)] = vals
            runs.sort(key=lambda r: r[0])
            for _, sid, first, a, b in runs:
                lo = int(dst[a])
                hi = int(dst[b - 1] + values[b - 1])
                if hi == lo:
                    continue
                ch = int(n_chan[order[a]])
                block = out[lo:hi].reshape(-1, ch)
                result.blocks.append(DataBlock(sid, first, block, int(corrupt_ahead[order[a:b]].sum())))
                self.samples_ok += block.shape[0]
        gaps.sort(key=lambda g: g[0])
        for _, gap in gaps:
            result.gaps.append(gap)
            self.samples_lost += gap.count
