"""The labrig binary wire protocol: COBS framing, CRC-32, DATA frames and JSON messages.

A frame on the wire is ``COBS(payload) + b"\\x00"`` with ``payload = header | body | crc``;
see ``docs/protocol.md`` for the byte tables. Decoding works on whole buffers: the buffer is
split at its zero bytes with numpy, all its frames are COBS-decoded and CRC-checked in one
compiled pass (:mod:`labrig.drivers._cobskernel`; byte stuffing is serial within a frame), and the
headers and samples are parsed with array operations. The only per-frame Python work is the
handling of JSON messages, which are rare.

Counters
--------
Every DATA frame carries the sample counter of its first sample modulo :data:`COUNTER_MODULUS`.
:class:`StreamDecoder` keeps, per stream, the next expected *unwrapped* counter (a Python int
that grows without bound), reports lost samples as :class:`Gap` objects and drops frames whose
counter lies behind the expected one (stale or duplicated frames).
"""
from __future__ import annotations

import json
import struct
import zlib
from dataclasses import dataclass, field

import numpy as np
from cobs import cobs as _cobs

from labrig.errors import ProtocolError

__all__ = [
    "PROTOCOL_VERSION",
    "DATA",
    "COMMAND",
    "REPLY",
    "COUNTER_MODULUS",
    "HEADER_BYTES",
    "DATA_PREFIX_BYTES",
    "CRC_BYTES",
    "MAX_PAYLOAD_BYTES",
    "MAX_ENCODED_BYTES",
    "crc32",
    "cobs_encode",
    "cobs_decode",
    "encode_data_frame",
    "encode_data_frames",
    "encode_message",
    "DataBlock",
    "Message",
    "Gap",
    "DecodeResult",
    "StreamDecoder",
]

PROTOCOL_VERSION = 1
DATA = 1
COMMAND = 2
REPLY = 3
COUNTER_MODULUS = 2**32

HEADER_BYTES = 3  #: version, type, stream_id
DATA_PREFIX_BYTES = 7  #: first_sample u32, n_samples u16, n_channels u8
CRC_BYTES = 4
SEQ_BYTES = 2
#: Largest payload (header + body + crc) an encoder produces and a decoder accepts, bytes.
MAX_PAYLOAD_BYTES = 65_536
#: Largest COBS-encoded frame (without its delimiter) a decoder accepts, bytes.
MAX_ENCODED_BYTES = MAX_PAYLOAD_BYTES + MAX_PAYLOAD_BYTES // 254 + 1

_DATA_OVERHEAD = HEADER_BYTES + DATA_PREFIX_BYTES + CRC_BYTES  # 14
_MESSAGE_OVERHEAD = HEADER_BYTES + SEQ_BYTES + CRC_BYTES  # 9
_HALF_MODULUS = COUNTER_MODULUS // 2
_DATA_PREFIX = struct.Struct("<IHB")  # first_sample, n_samples, n_channels
_CRC = struct.Struct("<I")
_MAX_UNWRAPPED = 2**62  # unwrapped counters are held in int64 arrays


def crc32(data: bytes) -> int:
    """CRC-32 (IEEE 802.3, as ``zlib.crc32``) of ``data``, an int in [0, 2**32)."""
    return zlib.crc32(data) & 0xFFFFFFFF


def _exclusive_cumsum(values: np.ndarray) -> np.ndarray:
    out = np.zeros(len(values), dtype=np.int64)
    if len(values) > 1:
        np.cumsum(values[:-1], out=out[1:])
    return out


# ---------------------------------------------------------------------------------------------
# COBS (encoding: the cobs package; decoding: compiled loops in _cobskernel)
# ---------------------------------------------------------------------------------------------


def _kernels():
    from labrig.drivers import _cobskernel

    return _cobskernel


def _encode_frames(stream_id: int, first_sample: int, samples: np.ndarray, samples_per_frame: int) -> bytes:
    """DATA frames of ``samples_per_frame`` samples (the last may be short; none: one empty frame).

    The encoder is the ``cobs`` package plus ``zlib.crc32`` per frame: labrig's compiled encoder won
    only 2.6x (1.8x in the simulator's fused path), under the 3x that would justify hand-written code
    (``benchmarks/bench_cobs.py``); decoding, where it wins 4x, stays compiled.
    """
    samples = np.ascontiguousarray(samples, dtype="<u2")  # wire order: little-endian, sample after sample
    n, n_channels = samples.shape
    head = bytes((PROTOCOL_VERSION, DATA, stream_id))
    frames = []
    for a in range(0, max(n, 1), samples_per_frame):
        block = samples[a:a + samples_per_frame]
        content = head + _DATA_PREFIX.pack((int(first_sample) + a) % COUNTER_MODULUS, block.shape[0], n_channels) \
            + block.tobytes()
        frames.append(_cobs.encode(content + _CRC.pack(zlib.crc32(content))))
        frames.append(b"\x00")
    return b"".join(frames)


def _cobs_decode_chunks(
    buf: np.ndarray, starts: np.ndarray, ends: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """COBS-decode many chunks ``buf[starts[i]:ends[i]]`` (no zero bytes inside, length >= 1).

    Returns
    -------
    valid : numpy.ndarray of bool
        Per chunk: the code chain ends exactly at the chunk end.
    decoded : numpy.ndarray of uint8
        The decoded payloads of the valid chunks, concatenated in order.
    decoded_len : numpy.ndarray of int64
        Per chunk: decoded length (0 for invalid chunks).
    crc_ok : numpy.ndarray of bool
        Per chunk: valid, and the last 4 decoded bytes are the CRC-32 (little-endian) of the rest.
    """
    kernel = _kernels()
    starts = np.ascontiguousarray(starts, dtype=np.int64)
    ends = np.ascontiguousarray(ends, dtype=np.int64)
    n = len(starts)
    valid = np.zeros(n, dtype=bool)
    crc_ok = np.zeros(n, dtype=bool)
    decoded_len = np.zeros(n, dtype=np.int64)
    decoded = np.empty(int((ends - starts).sum()) if n else 0, dtype=np.uint8)
    used = kernel.decode_chunks(buf, starts, ends, valid, decoded, decoded_len, crc_ok, kernel.CRC_TABLES)
    return valid, decoded[:used], decoded_len, crc_ok


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing of ``data``, without the ``0x00`` frame delimiter.

    Parameters
    ----------
    data : bytes
        Any bytes, zeros included.

    Returns
    -------
    bytes
        ``len(data) + 1 + len(data) // 254`` bytes at most, none of them zero.
    """
    return _cobs.encode(bytes(data))


def cobs_decode(data: bytes) -> bytes:
    """Undo :func:`cobs_encode`. A single trailing ``0x00`` delimiter is allowed and ignored.

    Raises
    ------
    labrig.errors.ProtocolError
        If ``data`` is empty, contains a zero byte or its code-byte chain does not end exactly
        at its end.
    """
    raw = bytes(data)
    if raw.endswith(b"\x00"):
        raw = raw[:-1]
    if not raw:
        raise ProtocolError("COBS frame is empty; a valid encoding has at least one code byte")
    if b"\x00" in raw:
        raise ProtocolError(
            "COBS frame contains a zero byte; split the stream at 0x00 delimiters before decoding"
        )
    buf = np.frombuffer(raw, dtype=np.uint8)
    valid, decoded, _, _ = _cobs_decode_chunks(
        buf, np.array([0], dtype=np.int64), np.array([len(raw)], dtype=np.int64)
    )
    if not valid[0]:
        raise ProtocolError(
            "COBS frame is truncated or corrupt (code-byte chain overruns its end); drop the frame"
        )
    return decoded.tobytes()


# ---------------------------------------------------------------------------------------------
# Encoders
# ---------------------------------------------------------------------------------------------


def _check_u8(name: str, value: int) -> int:
    value = int(value)
    if not 0 <= value <= 255:
        raise ProtocolError(f"{name}={value} does not fit in one byte; use 0..255")
    return value


def _as_samples(samples: np.ndarray) -> np.ndarray:
    arr = np.asarray(samples)
    if arr.ndim != 2:
        raise ProtocolError(
            f"samples must be a 2-D (n_samples, n_channels) array, got shape {arr.shape}"
        )
    if arr.shape[1] < 1 or arr.shape[1] > 255:
        raise ProtocolError(f"n_channels={arr.shape[1]} is outside 1..255")
    if arr.dtype != np.uint16:
        if arr.size and (
            not np.issubdtype(arr.dtype, np.integer) or arr.min() < 0 or arr.max() > 0xFFFF
        ):
            raise ProtocolError("samples must be raw ADC counts in 0..65535 (uint16)")
        arr = arr.astype(np.uint16)
    return arr


def encode_data_frame(stream_id: int, first_sample: int, samples: np.ndarray) -> bytes:
    """One encoded DATA frame, trailing ``0x00`` delimiter included.

    Parameters
    ----------
    stream_id : int
        0..255.
    first_sample : int
        Sample counter of ``samples[0]``; sent modulo :data:`COUNTER_MODULUS`.
    samples : numpy.ndarray
        (n_samples, n_channels) raw offset-binary ADC counts, uint16; 0 <= n_samples <= 65535,
        1 <= n_channels <= 255, payload at most :data:`MAX_PAYLOAD_BYTES`.
    """
    stream_id = _check_u8("stream_id", stream_id)
    arr = _as_samples(samples)
    n_samples, n_channels = arr.shape
    if n_samples > 0xFFFF or _DATA_OVERHEAD + 2 * arr.size > MAX_PAYLOAD_BYTES:
        raise ProtocolError(
            f"{n_samples} x {n_channels} samples do not fit in one frame; "
            "use encode_data_frames to split them"
        )
    return _encode_frames(stream_id, first_sample, arr, max(n_samples, 1))


def encode_data_frames(
    stream_id: int, first_sample: int, samples: np.ndarray, samples_per_frame: int = 32
) -> bytes:
    """Many consecutive encoded DATA frames of ``samples_per_frame`` samples (the last may be short).

    One compiled pass assembles, CRCs and COBS-encodes all frames.

    Parameters
    ----------
    stream_id : int
        0..255.
    first_sample : int
        Sample counter of ``samples[0]``; frame k starts at ``first_sample + k*samples_per_frame``
        (each sent modulo :data:`COUNTER_MODULUS`).
    samples : numpy.ndarray
        (n_samples, n_channels) uint16 raw counts.
    samples_per_frame : int
        1..65535 samples per frame.

    Returns
    -------
    bytes
        The frames back to back, each with its ``0x00`` delimiter; ``b""`` for no samples.
    """
    stream_id = _check_u8("stream_id", stream_id)
    arr = _as_samples(samples)
    spf = int(samples_per_frame)
    n_samples, n_channels = arr.shape
    if not 1 <= spf <= 0xFFFF or _DATA_OVERHEAD + 2 * spf * n_channels > MAX_PAYLOAD_BYTES:
        raise ProtocolError(
            f"samples_per_frame={spf} with {n_channels} channels does not fit in a frame; "
            f"keep 2*samples_per_frame*n_channels <= {MAX_PAYLOAD_BYTES - _DATA_OVERHEAD}"
        )
    if n_samples == 0:
        return b""
    return _encode_frames(stream_id, first_sample, arr, spf)


def encode_message(kind: int, stream_id: int, seq: int, body: dict) -> bytes:
    """One encoded COMMAND or REPLY frame, trailing ``0x00`` delimiter included.

    Parameters
    ----------
    kind : int
        :data:`COMMAND` or :data:`REPLY`.
    stream_id : int
        0..255.
    seq : int
        Sequence number, sent modulo 2**16; a reply carries the seq of its command.
    body : dict
        JSON-serialisable object, sent as compact UTF-8 JSON.
    """
    if kind not in (COMMAND, REPLY):
        raise ProtocolError(f"message kind {kind} is not COMMAND ({COMMAND}) or REPLY ({REPLY})")
    if not isinstance(body, dict):
        raise ProtocolError(f"message body must be a dict (JSON object), got {type(body).__name__}")
    stream_id = _check_u8("stream_id", stream_id)
    try:
        text = json.dumps(body, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ProtocolError(f"message body is not JSON-serialisable: {exc}") from None
    head = bytes((PROTOCOL_VERSION, kind, stream_id)) + (int(seq) & 0xFFFF).to_bytes(2, "little")
    content = head + text.encode("utf-8")
    if len(content) + CRC_BYTES > MAX_PAYLOAD_BYTES:
        raise ProtocolError(
            f"message of {len(content)} bytes exceeds MAX_PAYLOAD_BYTES={MAX_PAYLOAD_BYTES}"
        )
    payload = content + crc32(content).to_bytes(4, "little")
    return cobs_encode(payload) + b"\x00"


# ---------------------------------------------------------------------------------------------
# Decoder
# ---------------------------------------------------------------------------------------------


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
class DecodeResult:
    """What one :meth:`StreamDecoder.feed` call produced (counts are for that call only)."""

    blocks: list[DataBlock] = field(default_factory=list)
    messages: list[Message] = field(default_factory=list)
    gaps: list[Gap] = field(default_factory=list)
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

    def __init__(self) -> None:
        self._pending = bytearray()
        self._skipping = False  # inside an over-long chunk: discard up to the next delimiter
        self._expected: dict[int, int] = {}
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

    def expected(self, stream_id: int) -> int | None:
        """The next expected unwrapped counter of ``stream_id``, or None before its first frame."""
        return self._expected.get(stream_id)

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
        chunk = bytes(data)
        if self._skipping:
            cut = chunk.find(b"\x00")
            if cut < 0:
                result.bytes_discarded += len(chunk)
                self._account(result)
                return result
            result.bytes_discarded += cut + 1
            result.corrupt_frames += 1
            self._skipping = False
            chunk = chunk[cut + 1 :]
        if b"\x00" not in chunk:
            self._pending += chunk
            self._check_overlong(result)
            self._account(result)
            return result
        raw = bytes(self._pending) + chunk if self._pending else chunk
        buf = np.frombuffer(raw, dtype=np.uint8)
        delims = np.flatnonzero(buf == 0)
        last = int(delims[-1])
        self._pending = bytearray(raw[last + 1 :])
        self._check_overlong(result)
        self._decode_buffer(buf, delims, result)
        self._account(result)
        return result

    def _check_overlong(self, result: DecodeResult) -> None:
        if len(self._pending) > MAX_ENCODED_BYTES:
            result.bytes_discarded += len(self._pending)
            self._pending = bytearray()
            self._skipping = True

    def _account(self, result: DecodeResult) -> None:
        self.frames_corrupt += result.corrupt_frames
        self.bytes_discarded += result.bytes_discarded

    def _decode_buffer(self, buf: np.ndarray, delims: np.ndarray, result: DecodeResult) -> None:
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
            self._parse_payloads(decoded, ci, off, plen, crc_ok[valid], good, result)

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
        result: DecodeResult,
    ) -> None:
        """Counter tracking, gaps, stale frames, block merging and sample extraction."""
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
            d = np.empty(len(fi), dtype=np.int64)
            d[0] = (int(c[0]) - expected) % COUNTER_MODULUS
            d[1:] = (c[1:] - c[:-1] - n[:-1]) % COUNTER_MODULUS
            if np.all(d < _HALF_MODULUS):
                u = expected + np.cumsum(d + n) - n
                acc = fi
                dg = d
            else:  # stale/duplicate frames present: the straightforward per-frame rule
                keep = np.zeros(len(fi), dtype=bool)
                u = np.zeros(len(fi), dtype=np.int64)
                dg = np.zeros(len(fi), dtype=np.int64)
                for k, (ck, nk) in enumerate(zip(c.tolist(), n.tolist())):
                    dk = (ck - expected) % COUNTER_MODULUS
                    if dk >= _HALF_MODULUS:
                        continue
                    keep[k] = True
                    dg[k] = dk
                    u[k] = expected + dk
                    expected = u[k] + nk
                self.frames_stale += int(len(fi) - np.count_nonzero(keep))
                acc, u, dg = fi[keep], u[keep], dg[keep]
            if not acc.size:
                continue
            unwrapped[acc] = u
            self._expected[sid] = int(u[-1] + n_samp[acc[-1]])
            for k in np.flatnonzero(dg > 0).tolist():
                gaps.append(
                    (int(chunk_index[acc[k]]), Gap(sid, int(u[k] - dg[k]), int(dg[k])))
                )
            # runs of contiguous frames with equal channel count
            ch = n_chan[acc]
            brk = np.flatnonzero((u[1:] != u[:-1] + n_samp[acc[:-1]]) | (ch[1:] != ch[:-1])) + 1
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
                result.blocks.append(DataBlock(sid, first, block))
                self.samples_ok += block.shape[0]
        gaps.sort(key=lambda g: g[0])
        for _, gap in gaps:
            result.gaps.append(gap)
            self.samples_lost += gap.count
