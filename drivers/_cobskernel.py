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


@njit(cache=True, nogil=True)
def encode_rows(rows, out):
    """COBS-encode every row of ``rows`` ((n_frames, length) uint8), each followed by a 0 delimiter.

    ``out`` must hold ``n_frames * (length + length // 254 + 2)`` bytes; returns the bytes used.
    Convention (as Wikipedia's encoder): a row ending in a run of a non-zero multiple of 254
    non-zero bytes gets no trailing ``0x01`` code byte.
    """
    n_frames, length = rows.shape
    o = 0
    for r in range(n_frames):
        code_pos = o
        o += 1
        code = 1
        for i in range(length):
            b = rows[r, i]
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
        o += 1
    return o


@njit(cache=True, nogil=True)
def decode_chunks(buf, starts, ends, valid, decoded, decoded_len):
    """COBS-decode the chunks ``buf[starts[i]:ends[i]]`` (no zero bytes inside, length >= 1).

    Writes per chunk whether its code chain ends exactly at its end (``valid``) and its decoded
    length (``decoded_len``, 0 when invalid); the decoded payloads of the valid chunks go to
    ``decoded`` back to back (it must hold ``sum(ends - starts)`` bytes). Returns the bytes used.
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
        else:
            valid[c] = False
            decoded_len[c] = 0
            o = o0
    return o
