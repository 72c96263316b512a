"""The firmware's C protocol core against labrig's Python protocol, both directions.

C encoder -> Python decoder and Python encoder -> C decoder, on random payloads and on the edge
cases of the COBS table (empty, all zeros, 253/254/255-byte runs with and without zeros), CRC
vectors and DATA frames whose counters wrap past 2**32. The C side runs as a real subprocess
(``lr-codec``, built from firmware/ by the ``firmware_host`` fixture).
"""
from __future__ import annotations

import json
import struct
import subprocess
import zlib

import numpy as np

from labrig.drivers import protocol
from labrig.errors import ProtocolError

U32 = 2**32


def run_codec(codec: str, mode: str, data: bytes) -> bytes:
    res = subprocess.run([codec, mode], input=data, capture_output=True, timeout=60)
    assert res.returncode == 0, res.stderr.decode()
    return res.stdout


def records(items: list[bytes]) -> bytes:
    return b"".join(struct.pack("<I", len(x)) + x for x in items)


def unrecords(data: bytes, signed: bool = False) -> list[bytes | None]:
    out, i = [], 0
    while i < len(data):
        (n,) = struct.unpack_from("<i" if signed else "<I", data, i)
        i += 4
        if n < 0:
            out.append(None)
            continue
        out.append(data[i:i + n])
        i += n
    return out


def edge_payloads() -> list[bytes]:
    """The COBS table's corners: empty, zeros, runs around the 254-byte block limit, zeros at the
    ends and right after a full run."""
    nz = lambda n, start=1: bytes((start + i) % 255 + 1 for i in range(n))  # noqa: E731 - n non-zero bytes
    cases = [b"", b"\x00", b"\x00\x00", b"\x00" * 300, b"\x11\x22\x00\x33", b"\x11\x00\x00\x00",
             bytes(range(1, 255)), bytes(range(1, 256)), b"\x01", b"\xff"]
    for n in (1, 252, 253, 254, 255, 256, 507, 508, 509, 762, 1000):
        run = nz(n)
        cases += [run, run + b"\x00", b"\x00" + run, b"\x00" + run + b"\x00", run + b"\x00" + run, run + b"\x00\x00"]
    cases.append(nz(254) + b"\x00" + nz(254))
    cases.append(nz(254) * 3)  # three full runs, no zero anywhere
    return cases


def random_payloads(rng: np.random.Generator, n: int) -> list[bytes]:
    out = []
    for _ in range(n):
        length = int(rng.choice([rng.integers(0, 20), rng.integers(0, 600), rng.integers(240, 270), rng.integers(0, 3000)]))
        zero_p = float(rng.choice([0.0, 0.001, 0.05, 0.5, 1.0]))
        data = rng.integers(1, 256, length, dtype=np.uint8)
        data[rng.random(length) < zero_p] = 0
        out.append(data.tobytes())
    return out


# --- COBS ------------------------------------------------------------------------------------

DOC_EXAMPLES = [  # docs/protocol.md section 1, "Examples"
    ("", "01"), ("00", "01 01"), ("11 22 00 33", "03 11 22 02 33"), ("11 00 00 00", "02 11 01 01 01"),
    (bytes(range(1, 255)).hex(), "ff" + bytes(range(1, 255)).hex()),
    (bytes(range(1, 256)).hex(), "ff" + bytes(range(1, 255)).hex() + "02ff"),
]


def test_c_cobs_encoder_gives_the_documented_examples(firmware_host):
    payloads = [bytes.fromhex(p) for p, _ in DOC_EXAMPLES]
    got = unrecords(run_codec(firmware_host["codec"], "encode", records(payloads)))
    assert [g.hex() for g in got] == [bytes.fromhex(e).hex() for _, e in DOC_EXAMPLES]


def test_c_cobs_encoder_to_python_decoder(firmware_host):
    payloads = edge_payloads() + random_payloads(np.random.default_rng(13), 400)
    encoded = unrecords(run_codec(firmware_host["codec"], "encode", records(payloads)))
    assert len(encoded) == len(payloads)
    for payload, enc in zip(payloads, encoded):
        assert b"\x00" not in enc
        assert len(enc) <= len(payload) + 1 + len(payload) // 254
        assert enc == protocol.cobs_encode(payload), payload[:16].hex()  # same convention, byte for byte
        assert protocol.cobs_decode(enc) == payload


def test_python_cobs_encoder_to_c_decoder(firmware_host):
    payloads = edge_payloads() + random_payloads(np.random.default_rng(14), 400)
    encoded = [protocol.cobs_encode(p) for p in payloads]
    decoded = unrecords(run_codec(firmware_host["codec"], "decode", records(encoded)), signed=True)
    assert decoded == payloads


def test_c_cobs_decoder_accepts_the_papers_final_0x01_and_rejects_what_python_rejects(firmware_host):
    run = bytes(range(1, 255))
    cases = [b"\xff" + run + b"\x01", b"\xff" + run, b"", b"\x05\x01\x02", b"\x02\x00", b"\x03\x11",
             b"\xff" + run[:-1], b"\x01\x01\x01", b"\xff" + run + b"\x02"]
    rng = np.random.default_rng(15)
    for p in random_payloads(rng, 200):  # damaged encodings: bytes cut off, changed or zeroed
        enc = bytearray(protocol.cobs_encode(p))
        i = int(rng.integers(0, len(enc)))
        how = int(rng.integers(0, 3))
        if how == 0:
            del enc[i:]
        elif how == 1:
            enc[i] = int(rng.integers(1, 256))
        else:
            enc[i] = 0
        cases.append(bytes(enc))
    got = unrecords(run_codec(firmware_host["codec"], "decode", records(cases)), signed=True)
    for case, c_result in zip(cases, got):
        try:
            py_result = protocol.cobs_decode(case) if b"\x00" not in case else None
        except ProtocolError:
            py_result = None
        assert c_result == py_result, case[:8].hex()
    assert got[0] == run and got[1] == run


# --- CRC ---------------------------------------------------------------------------------------

def test_c_crc32_matches_the_check_value_and_zlib(firmware_host):
    data = [b"123456789", b"", b"\x00", b"\xff" * 4, b"The quick brown fox jumps over the lazy dog"]
    data += random_payloads(np.random.default_rng(16), 200)
    out = run_codec(firmware_host["codec"], "crc", records(data))
    got = list(struct.unpack(f"<{len(data)}I", out))
    assert got[0] == 0xCBF43926
    assert got[1] == 0 and got[4] == 0x414FA339
    assert got == [zlib.crc32(d) for d in data]


# --- DATA frames and messages ---------------------------------------------------------------------

def data_records(frames: list[tuple[int, int, np.ndarray]]) -> bytes:
    return b"".join(struct.pack("<BIHB", s, f % U32, len(v), v.shape[1]) + v.astype("<u2").tobytes()
                    for s, f, v in frames)


def test_c_data_frames_decode_in_python_and_match_its_encoder(firmware_host):
    rng = np.random.default_rng(17)
    frames = []
    for _ in range(300):
        n = int(rng.choice([0, 1, 32, int(rng.integers(0, 200))]))
        nch = int(rng.choice([1, 5, int(rng.integers(1, 12))]))
        values = rng.integers(0, 65536, (n, nch)).astype(np.uint16)
        if rng.random() < 0.2:
            values[:] = 0  # long zero runs
        elif rng.random() < 0.2:
            values[:] = rng.integers(257, 65536, (n, nch)) | 0x0101  # no zero byte at all: 254-byte runs
        frames.append((int(rng.integers(0, 256)), int(rng.integers(0, U32)), values))
    wire = run_codec(firmware_host["codec"], "data", data_records(frames))
    assert wire == b"".join(protocol.encode_data_frame(s, f, v) for s, f, v in frames)
    dec = protocol.StreamDecoder()
    pieces = wire.split(b"\x00")[:-1]
    assert len(pieces) == len(frames)
    for (s, f, v), piece in zip(frames, pieces):
        dec = protocol.StreamDecoder()
        res = dec.feed(piece + b"\x00")
        assert res.corrupt_frames == 0
        if len(v):
            (block,) = res.blocks
            assert (block.stream_id, block.first_sample) == (s, f)
            np.testing.assert_array_equal(block.samples, v)


def test_c_frames_across_the_counter_wrap_are_one_gapless_stream(firmware_host):
    rng = np.random.default_rng(18)
    first = U32 - 32 * 40 - 7
    values = rng.integers(0, 4096, (32 * 100, 5)).astype(np.uint16)
    frames = [(0, first + 32 * i, values[32 * i:32 * (i + 1)]) for i in range(100)]
    wire = run_codec(firmware_host["codec"], "data", data_records(frames))
    dec = protocol.StreamDecoder()
    dec.expect(0, first)
    got = []
    for i in range(0, len(wire), 997):  # arbitrary pieces
        res = dec.feed(wire[i:i + 997])
        assert not res.gaps and res.corrupt_frames == 0
        got += res.blocks
    assert got[0].first_sample == first
    for a, b in zip(got, got[1:]):
        assert b.first_sample == a.first_sample + len(a.samples)  # unwrapped: keeps growing past 2**32
    assert got[-1].first_sample + len(got[-1].samples) == first + len(values) > U32
    np.testing.assert_array_equal(np.concatenate([b.samples for b in got]), values)


def test_c_messages_match_python_and_decode(firmware_host):
    bodies = [{"cmd": "identify"}, {"ok": True, "first_sample": U32 - 1}, {"ok": False, "error": "x \"y\" ü"},
              {"a": [1, 2, {"b": None}], "s": "\x00" * 3}, {}]
    recs = b""
    for i, body in enumerate(bodies):
        text = json.dumps(body, separators=(",", ":"), ensure_ascii=False).encode()
        kind = protocol.COMMAND if i % 2 else protocol.REPLY
        recs += struct.pack("<BBHI", kind, i, 65535 - i, len(text)) + text
    wire = run_codec(firmware_host["codec"], "message", recs)
    expected = b"".join(protocol.encode_message(protocol.COMMAND if i % 2 else protocol.REPLY, i, 65535 - i, b)
                        for i, b in enumerate(bodies))
    assert wire == expected
    msgs = protocol.StreamDecoder().feed(wire).messages
    assert [m.body for m in msgs] == bodies and [m.seq for m in msgs] == [65535 - i for i in range(len(bodies))]


def _with_crc(content: bytes) -> bytes:
    return content + struct.pack("<I", zlib.crc32(content))


def test_python_frames_checked_by_the_c_decoder_as_python_does(firmware_host):
    """Python encodes a stream (good frames, bit flips, and well-CRC'd frames that break a rule);
    the C frame checker and Python's StreamDecoder must agree frame by frame."""
    rng = np.random.default_rng(19)
    frames: list[bytes] = []
    for i in range(150):
        if i % 3 == 0:
            body = {"cmd": "set_period", "period_ns": int(rng.integers(0, U32))}
            frames.append(protocol.encode_message(protocol.COMMAND, int(rng.integers(0, 256)), i, body))
        else:
            n = int(rng.integers(0, 40))
            v = rng.integers(0, 65536, (n, int(rng.integers(1, 7)))).astype(np.uint16)
            frames.append(protocol.encode_data_frame(int(rng.integers(0, 256)), int(rng.integers(0, U32)), v))
    for i in range(0, 150, 7):  # bit flips (CRC catches them)
        f = bytearray(frames[i])
        j = int(rng.integers(0, len(f) - 1))
        f[j] ^= 1 << int(rng.integers(0, 8))
        if f[j] == 0:
            f[j] = 0x55
        frames[i] = bytes(f)
    ok_data = bytes((1, 1, 0)) + struct.pack("<IHB", 5, 1, 2) + b"\x01\x02\x03\x04"
    bad = [
        bytes((2, 1, 0)) + ok_data[3:],                                     # version 2
        bytes((1, 9, 0)) + ok_data[3:],                                     # unknown type
        bytes((1, 1, 0)) + struct.pack("<IHB", 5, 1, 0) + b"",               # n_channels 0
        bytes((1, 1, 0)) + struct.pack("<IHB", 5, 2, 2) + b"\x01\x02\x03\x04",  # length disagrees
        bytes((1, 1, 0, 1)),                                                 # too short
    ]
    frames += [protocol.cobs_encode(_with_crc(b)) + b"\x00" for b in bad]
    frames.append(protocol.cobs_encode(_with_crc(ok_data)) + b"\x00")
    lines = run_codec(firmware_host["codec"], "check", b"".join(frames)).decode().splitlines()
    assert len(lines) == len(frames)
    n_bad = 0
    for frame, line in zip(frames, lines):
        res = protocol.StreamDecoder().feed(frame)
        if res.corrupt_frames:
            assert line == "bad", frame[:12].hex()
            n_bad += 1
            continue
        fields = line.split()
        assert fields[0] == "ok", frame[:12].hex()
        kind, stream, first, n, nch, seq = map(int, fields[1:7])
        body = bytes.fromhex(fields[7]) if len(fields) > 7 else b""
        if res.messages:
            (m,) = res.messages
            assert (kind, stream, seq) == (m.kind, m.stream_id, m.seq)
            assert json.loads(body) == m.body
        else:
            assert kind == protocol.DATA
            if res.blocks:
                (blk,) = res.blocks
                assert (stream, first, n, nch) == (blk.stream_id, blk.first_sample, *blk.samples.shape)
                assert body == blk.samples.astype("<u2").tobytes()
            else:
                assert n == 0
    assert n_bad >= len(bad) + 150 // 7
