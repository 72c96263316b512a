"""The frames of the labrig wire protocol: constants, CRC-32, COBS and the frame encoders.

A frame on the wire is ``COBS(payload) + b"\\x00"`` with ``payload = header | body | crc``; see
``docs/protocol.md`` for the byte tables. Encoding is the ``cobs`` package plus ``zlib.crc32``; decoding many
frames at once is compiled (:mod:`labrig.drivers._cobskernel`, :func:`_cobs_decode_chunks`). The stream
decoder is :mod:`labrig.drivers.decoder`; :mod:`labrig.drivers.protocol` re-exports both.
"""
from __future__ import annotations

import json
import struct
import zlib

import numpy as np
from cobs import cobs as _cobs

from labrig.errors import ProtocolError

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
