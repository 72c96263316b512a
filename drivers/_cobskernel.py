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
    """Slicing-by-16 tables of the reflected CRC-32 (IEEE 802.3, polynomial 0xEDB88320), (16, 256) int64."""
    t = np.arange(256, dtype=np.int64)
    for _ in range(8):
        t = np.where(t & 1, (t >> 1) ^ 0xEDB88320, t >> 1)
    tables = np.empty((16, 256), dtype=np.int64)
    tables[0] = t
    for k in range(1, 16):
        tables[k] = (tables[k - 1] >> 8) ^ tables[0][tables[k - 1] & 0xFF]
    return tables


CRC_TABLES = _crc32_tables()


@njit(cache=True, nogil=True)
def crc32(buf, start, length, t):
    """CRC-32 of ``buf[start : start + length]`` (the value ``zlib.crc32`` gives), by slicing-by-16.

    16 bytes per step through 16 tables (0.39 ns/byte here, against 0.54 for slicing-by-8).
    """
    crc = np.int64(0xFFFFFFFF)
    i = start
    end = start + length
    while i + 16 <= end:
        one = crc ^ (np.int64(buf[i]) | (np.int64(buf[i + 1]) << 8) | (np.int64(buf[i + 2]) << 16)
                     | (np.int64(buf[i + 3]) << 24))
        crc = (t[15, one & 0xFF] ^ t[14, (one >> 8) & 0xFF] ^ t[13, (one >> 16) & 0xFF] ^ t[12, one >> 24]
               ^ t[11, buf[i + 4]] ^ t[10, buf[i + 5]] ^ t[9, buf[i + 6]] ^ t[8, buf[i + 7]]
               ^ t[7, buf[i + 8]] ^ t[6, buf[i + 9]] ^ t[5, buf[i + 10]] ^ t[4, buf[i + 11]]
               ^ t[3, buf[i + 12]] ^ t[2, buf[i + 13]] ^ t[1, buf[i + 14]] ^ t[0, buf[i + 15]])
        i += 16
    while i < end:
        crc = (crc >> 8) ^ t[0, (crc ^ buf[i]) & 0xFF]
        i += 1
    return crc ^ 0xFFFFFFFF



@njit(cache=True, nogil=True)
def _decode_slow(buf, pos, end, decoded, o):
    """Byte-by-byte COBS decode of ``buf[pos:end]`` into ``decoded[o:]``; returns the end, or -1 if invalid."""
    while pos < end:
        code = np.int64(buf[pos])
        nxt = pos + code
        if code == 0 or nxt > end:
            return -1
        for j in range(pos + 1, nxt):
            decoded[o] = buf[j]
            o += 1
        if nxt < end and code != 255:
            decoded[o] = 0
            o += 1
        pos = nxt
    return o


@njit(cache=True, nogil=True)
def decode_chunks(buf, starts, ends, valid, decoded, decoded_len, crc_ok, t):
    """COBS-decode the chunks ``buf[starts[i]:ends[i]]`` (no zero bytes inside, length >= 1).

    Writes per chunk whether its code chain ends exactly at its end (``valid``), its decoded
    length (``decoded_len``, 0 when invalid) and whether its last 4 decoded bytes are the
    little-endian CRC-32 of the bytes before them (``crc_ok``; ``t`` = :data:`CRC_TABLES`); the
    decoded payloads of the valid chunks go to ``decoded`` back to back (it must hold
    ``sum(ends - starts)`` bytes). Returns the bytes used.

    Without a 255 code a chunk decodes to itself shifted by one byte with a zero at every later
    code byte: one block copy, then a walk along the code chain writing the zeros. A chunk with
    a 255 code (a run of 254 non-zero bytes) is decoded byte by byte.
    """
    o = 0
    for c in range(starts.shape[0]):
        start = starts[c]
        end = ends[c]
        n = end - start - 1
        decoded[o : o + n] = buf[start + 1 : end]
        pos = start
        ok = True
        fast = True
        while True:
            code = np.int64(buf[pos])
            nxt = pos + code
            if code == 0 or nxt > end:
                ok = False
                break
            if code == 255:
                fast = False
                break
            if nxt == end:
                break
            decoded[o + nxt - start - 1] = 0
            pos = nxt
        if ok and not fast:
            e = _decode_slow(buf, start, end, decoded, o)
            ok = e >= 0
            n = e - o
        if ok:
            valid[c] = True
            decoded_len[c] = n
            if n >= 4:
                e = o + n
                stored = (np.int64(decoded[e - 4]) | (np.int64(decoded[e - 3]) << 8) | (np.int64(decoded[e - 2]) << 16)
                          | (np.int64(decoded[e - 1]) << 24))
                crc_ok[c] = crc32(decoded, o, n - 4, t) == stored
            else:
                crc_ok[c] = False
            o += n
        else:
            valid[c] = False
            decoded_len[c] = 0
            crc_ok[c] = False
    return o
