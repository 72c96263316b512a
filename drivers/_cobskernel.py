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
def _encode_one(row, length, out, o):
    """COBS-encode ``row[:length]`` plus its 0 delimiter into ``out`` from position ``o``; returns the end.

    Convention (as Wikipedia's encoder): a row ending in a run of a non-zero multiple of 254
    non-zero bytes gets no trailing ``0x01`` code byte.

    Branch-free on the data: every byte is copied, and the pending code byte (at ``code_pos``) is
    rewritten with the distance so far on every step, the last write being the right one. A zero
    byte's slot becomes the next code byte (a select, not a jump); only a run of 254 non-zero bytes
    takes the rare branch.
    """
    code_pos = o
    o += 1
    for i in range(length):
        b = row[i]
        out[o] = b
        out[code_pos] = o - code_pos
        code_pos = o if b == 0 else code_pos
        o += 1
        if o - code_pos == 255:  # 254 data bytes since the code byte: close the group
            out[code_pos] = 255
            if i == length - 1:
                out[o] = 0
                return o + 1
            code_pos = o
            o += 1
    out[code_pos] = o - code_pos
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
def encode_data_frames(body, bytes_per_sample, samples_per_frame, header, first_counter, out, t):
    """Encode samples as DATA frames of ``samples_per_frame`` (the last may be short).

    ``body`` is the samples' wire bytes, sample after sample (uint8; a C-contiguous little-endian
    (n, n_channels) uint16 array viewed as bytes), ``bytes_per_sample = 2 * n_channels``.
    ``header`` is the frame's first 3 bytes (version, type, stream id); frame ``k`` carries counter
    ``(first_counter + k * samples_per_frame) mod 2**32`` and its CRC-32 (``t`` = :data:`CRC_TABLES`).
    ``out`` must hold ``n_frames * (payload + payload // 254 + 2)`` bytes for the full-frame payload;
    returns the bytes used. No samples: one frame of none.
    """
    n = body.shape[0] // bytes_per_sample
    payload = np.empty(10 + bytes_per_sample * samples_per_frame + 4, dtype=np.uint8)
    payload[0] = header[0]
    payload[1] = header[1]
    payload[2] = header[2]
    payload[9] = bytes_per_sample // 2
    o = 0
    a = 0
    while True:  # at least one frame: a frame of no samples is legal
        m = min(samples_per_frame, n - a)
        counter = (first_counter + a) & 0xFFFFFFFF
        for b in range(4):
            payload[3 + b] = (counter >> (8 * b)) & 0xFF
        payload[7] = m & 0xFF
        payload[8] = m >> 8
        p = 10 + m * bytes_per_sample
        payload[10:p] = body[a * bytes_per_sample : (a + m) * bytes_per_sample]  # a block copy, not a byte loop
        _put_crc(payload, p, t)
        o = _encode_one(payload, p + 4, out, o)
        a += samples_per_frame
        if a >= n:
            return o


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
