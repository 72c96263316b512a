"""Compiled COBS loops (numba; imported on first use by ``protocol``).

Byte stuffing is inherently serial within a frame (each code byte says where the next one is),
so numpy can only walk the code-byte chains of many frames side by side, one array step per
chain position. One compiled pass over the whole buffer does the same work at memory speed;
it holds no Python objects and releases the GIL, so a reader thread decoding does not stall a
writer thread.
"""
from __future__ import annotations

import numpy as np
from numba import njit


def _crc32_tables() -> np.ndarray:
    """Slicing-by-8 tables of the reflected CRC-32 (IEEE 802.3, polynomial 0xEDB88320), (8, 256) int64."""
    t = np.arange(256, dtype=np.int64)
    for _ in range(8):
        t = np.where(t & 1, (t >> 1) ^ 0xEDB88320, t >> 1)
    tables = np.empty((8, 256), dtype=np.int64)
    tables[0] = t
    for k in range(1, 8):
        tables[k] = (tables[k - 1] >> 8) ^ tables[0][tables[k - 1] & 0xFF]
    return tables


CRC_TABLES = _crc32_tables()


@njit(cache=True, nogil=True)
def crc32(buf, start, length, t):
    """CRC-32 of ``buf[start : start + length]`` (the value ``zlib.crc32`` gives), by slicing-by-8."""
    crc = np.int64(0xFFFFFFFF)
    i = start
    end = start + length
    while i + 8 <= end:
        one = crc ^ (np.int64(buf[i]) | (np.int64(buf[i + 1]) << 8) | (np.int64(buf[i + 2]) << 16)
                     | (np.int64(buf[i + 3]) << 24))
        crc = (t[7, one & 0xFF] ^ t[6, (one >> 8) & 0xFF] ^ t[5, (one >> 16) & 0xFF] ^ t[4, one >> 24]
               ^ t[3, buf[i + 4]] ^ t[2, buf[i + 5]] ^ t[1, buf[i + 6]] ^ t[0, buf[i + 7]])
        i += 8
    while i < end:
        crc = (crc >> 8) ^ t[0, (crc ^ buf[i]) & 0xFF]
        i += 1
    return crc ^ 0xFFFFFFFF


@njit(cache=True, nogil=True)
def _encode_one(row, length, out, o):
    """COBS-encode ``row[:length]`` plus its 0 delimiter into ``out`` from position ``o``; returns the end.

    Convention (as Wikipedia's encoder): a row ending in a run of a non-zero multiple of 254
    non-zero bytes gets no trailing ``0x01`` code byte.
    """
    code_pos = o
    o += 1
    code = 1
    for i in range(length):
        b = row[i]
        if b == 0:
            out[code_pos] = code
            code_pos = o
            o += 1
            code = 1
        else:
            out[o] = b
            o += 1
            code += 1
            if code == 255:
                out[code_pos] = 255
                if i == length - 1:
                    code_pos = -1
                else:
                    code_pos = o
                    o += 1
                    code = 1
    if code_pos >= 0:
        out[code_pos] = code
    out[o] = 0
    return o + 1


@njit(cache=True, nogil=True)
def _put_crc(row, crc_at, t):
    crc = crc32(row, 0, crc_at, t)
    for b in range(4):
        row[crc_at + b] = (crc >> (8 * b)) & 0xFF


@njit(cache=True, nogil=True)
def encode_rows(rows, out):
    """COBS-encode every row of ``rows`` ((n_frames, length) uint8), each followed by a 0 delimiter.

    ``out`` must hold ``n_frames * (length + length // 254 + 2)`` bytes; returns the bytes used.
    """
    n_frames, length = rows.shape
    o = 0
    for r in range(n_frames):
        o = _encode_one(rows[r], length, out, o)
    return o


@njit(cache=True, nogil=True)
def encode_data_frames(samples, samples_per_frame, header, first_counter, out, t):
    """Encode ``samples`` ((n, n_channels) uint16) as DATA frames of ``samples_per_frame`` (the last may be short).

    ``header`` is the frame's first 3 bytes (version, type, stream id); frame ``k`` carries counter
    ``(first_counter + k * samples_per_frame) mod 2**32`` and its CRC-32 (``t`` = :data:`CRC_TABLES`).
    ``out`` must hold ``n_frames * (payload + payload // 254 + 2)`` bytes for the full-frame payload;
    returns the bytes used. No samples: one frame of none.
    """
    n, n_channels = samples.shape
    payload = np.empty(10 + 2 * samples_per_frame * n_channels + 4, dtype=np.uint8)
    payload[0] = header[0]
    payload[1] = header[1]
    payload[2] = header[2]
    payload[9] = n_channels
    o = 0
    a = 0
    while True:  # at least one frame: a frame of no samples is legal
        m = min(samples_per_frame, n - a)
        counter = (first_counter + a) & 0xFFFFFFFF
        for b in range(4):
            payload[3 + b] = (counter >> (8 * b)) & 0xFF
        payload[7] = m & 0xFF
        payload[8] = m >> 8
        p = 10
        for i in range(a, a + m):
            for c in range(n_channels):
                v = samples[i, c]
                payload[p] = v & 0xFF
                payload[p + 1] = v >> 8
                p += 2
        _put_crc(payload, p, t)
        o = _encode_one(payload, p + 4, out, o)
        a += samples_per_frame
        if a >= n:
            return o


@njit(cache=True, nogil=True)
def decode_chunks(buf, starts, ends, valid, decoded, decoded_len, crc_ok, t):
    """COBS-decode the chunks ``buf[starts[i]:ends[i]]`` (no zero bytes inside, length >= 1).

    Writes per chunk whether its code chain ends exactly at its end (``valid``), its decoded
    length (``decoded_len``, 0 when invalid) and whether its last 4 decoded bytes are the
    little-endian CRC-32 of the bytes before them (``crc_ok``; ``t`` = :data:`CRC_TABLES`); the
    decoded payloads of the valid chunks go to ``decoded`` back to back (it must hold
    ``sum(ends - starts)`` bytes). Returns the bytes used.
    """
    o = 0
    for c in range(starts.shape[0]):
        pos = starts[c]
        end = ends[c]
        o0 = o
        ok = True
        while pos < end:
            code = np.int64(buf[pos])
            nxt = pos + code
            if code == 0 or nxt > end:
                ok = False
                break
            for j in range(pos + 1, nxt):
                decoded[o] = buf[j]
                o += 1
            if nxt < end and code != 255:
                decoded[o] = 0
                o += 1
            pos = nxt
        if ok:
            valid[c] = True
            decoded_len[c] = o - o0
            if o - o0 >= 4:
                stored = (np.int64(decoded[o - 4]) | (np.int64(decoded[o - 3]) << 8) | (np.int64(decoded[o - 2]) << 16)
                          | (np.int64(decoded[o - 1]) << 24))
                crc_ok[c] = crc32(decoded, o0, o - o0 - 4, t) == stored
            else:
                crc_ok[c] = False
        else:
            valid[c] = False
            decoded_len[c] = 0
            crc_ok[c] = False
            o = o0
    return o

