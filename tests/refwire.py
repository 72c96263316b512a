"""A plain, per-byte implementation of the wire framing, written from docs/protocol.md.

Independent of ``labrig.drivers.protocol`` (whose compiled encoder and vectorised decoder the tests
hold against it) and used by the tests' fake device (``tests/fakedevice.py``) to speak to labrig.
"""
from __future__ import annotations

import zlib


def ref_cobs_encode(data: bytes) -> bytes:
    """Cheshire & Baker's StuffData, without the final 0x01 after a trailing 254-byte run."""
    out = bytearray()
    block = bytearray()
    closed_by_ff = False
    for byte in data:
        closed_by_ff = False
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block = bytearray()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(255)
                out += block
                block = bytearray()
                closed_by_ff = True
    if not closed_by_ff:
        out.append(len(block) + 1)
        out += block
    return bytes(out)


def ref_cobs_decode(enc: bytes) -> bytes | None:
    if not enc:
        return None
    out = bytearray()
    i = 0
    while i < len(enc):
        code = enc[i]
        if code == 0 or i + code > len(enc):
            return None
        out += enc[i + 1 : i + code]
        i += code
        if i < len(enc) and code < 255:
            out.append(0)
    return bytes(out)


def payload_frame(payload_without_crc: bytes) -> bytes:
    payload = payload_without_crc + zlib.crc32(payload_without_crc).to_bytes(4, "little")
    return ref_cobs_encode(payload) + b"\x00"


def data_frame(stream_id: int, counter: int, samples) -> bytes:
    """One DATA frame on the wire: header, counter (mod 2**32), sizes, sample-major u16 LE values, CRC."""
    n, n_channels = samples.shape
    head = bytes((1, 1, stream_id)) + (counter % 2**32).to_bytes(4, "little") + n.to_bytes(2, "little") + bytes((n_channels,))
    return payload_frame(head + samples.astype("<u2").tobytes())


def message_frame(kind: int, stream_id: int, seq: int, body: dict) -> bytes:
    """One COMMAND (2) or REPLY (3) frame carrying ``body`` as compact UTF-8 JSON."""
    import json

    text = json.dumps(body, separators=(",", ":")).encode("utf-8")
    return payload_frame(bytes((1, kind, stream_id)) + (seq % 65536).to_bytes(2, "little") + text)


def messages_in(frames: list[bytes]) -> list[tuple[int, int, dict]]:
    """(kind, seq, body) of the good COMMAND/REPLY frames among COBS-encoded ``frames`` (no delimiters)."""
    import json

    out = []
    for enc in frames:
        payload = ref_cobs_decode(enc) if enc else None
        if payload is None or len(payload) < 9:
            continue
        body, crc = payload[:-4], int.from_bytes(payload[-4:], "little")
        if zlib.crc32(body) != crc or body[0] != 1 or body[1] not in (2, 3):
            continue
        try:
            obj = json.loads(body[5:].decode("utf-8"))
        except (UnicodeDecodeError, ValueError):
            continue
        if isinstance(obj, dict):
            out.append((body[1], int.from_bytes(body[3:5], "little"), obj))
    return out
