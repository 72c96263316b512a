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

This module is the protocol's public face; the code lives in :mod:`labrig.drivers.frames` (constants, CRC-32,
COBS, the encoders) and :mod:`labrig.drivers.decoder` (:class:`StreamDecoder` and what it returns).
"""
from __future__ import annotations

from labrig.drivers.decoder import DataBlock, DecodeResult, Discontinuity, Gap, Message, StreamDecoder
from labrig.drivers.frames import (COMMAND, COUNTER_MODULUS, CRC_BYTES, DATA, DATA_PREFIX_BYTES, HEADER_BYTES,
                                   MAX_ENCODED_BYTES, MAX_PAYLOAD_BYTES, PROTOCOL_VERSION, REPLY, SEQ_BYTES,
                                   cobs_decode, cobs_encode, crc32, encode_data_frame,
                                   encode_data_frames, encode_message)
from labrig.drivers.frames import _cobs_decode_chunks  # noqa: F401 - the compiled decoder, tested through here


__all__ = [
    "PROTOCOL_VERSION",
    "DATA",
    "COMMAND",
    "REPLY",
    "COUNTER_MODULUS",
    "HEADER_BYTES",
    "DATA_PREFIX_BYTES",
    "CRC_BYTES",
    "SEQ_BYTES",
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
    "Discontinuity",
    "DecodeResult",
    "StreamDecoder",
]
