"""Tests of the wire protocol (labrig.drivers.protocol).

The vectorised decoder is held against known COBS vectors (Wikipedia / Cheshire & Baker), a
byte-level description of the frame layout, a straightforward per-frame reference decoder written
here, and the ground truth of randomly corrupted streams.
"""
from __future__ import annotations

import json
import struct
import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from labrig.drivers import protocol as P
from labrig.drivers.protocol import (
    COMMAND,
    COUNTER_MODULUS,
    DATA,
    REPLY,
    DataBlock,
    Gap,
    Message,
    StreamDecoder,
    cobs_decode,
    cobs_encode,
    crc32,
    encode_data_frame,
    encode_data_frames,
    encode_message,
)
from labrig.errors import LabrigError, ProtocolError

SETTINGS = settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)

# ---------------------------------------------------------------------------------------------
# Reference implementation: per frame, per byte, as plain as possible
# ---------------------------------------------------------------------------------------------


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


class RefDecoder:
    """Straightforward per-frame decoder implementing the documented semantics."""

    def __init__(self) -> None:
        self.pending = b""
        self.expected: dict[int, int] = {}
        self.frames_ok = self.frames_corrupt = self.frames_stale = 0
        self.samples_ok = self.samples_lost = 0

    def feed(self, data: bytes) -> dict:
        buf = self.pending + data
        parts = buf.split(b"\x00")
        self.pending = parts[-1]
        res = {"blocks": [], "messages": [], "gaps": [], "corrupt": 0, "discarded": 0}
        open_block: dict[int, list] = {}
        for enc in parts[:-1]:
            if not enc:
                continue
            frame = self._frame(enc)
            if frame is None:
                res["corrupt"] += 1
                res["discarded"] += len(enc) + 1
                continue
            if frame[0] == "msg":
                res["messages"].append(frame[1])
                self.frames_ok += 1
                continue
            _, sid, counter, samples = frame
            exp = self.expected.get(sid, counter)
            d = (counter - exp) % COUNTER_MODULUS
            if d >= COUNTER_MODULUS // 2:
                self.frames_stale += 1
                continue
            self.frames_ok += 1
            u = exp + d
            if d:
                res["gaps"].append((sid, exp, d))
                self.samples_lost += d
            self.expected[sid] = u + len(samples)
            blk = open_block.get(sid)
            if blk is not None and blk[1] + sum(len(s) for s in blk[2]) == u and blk[2][0].shape[1] == samples.shape[1]:
                blk[2].append(samples)
            else:
                blk = [sid, u, [samples]]
                open_block[sid] = blk
                res["blocks"].append(blk)
        blocks = []
        for sid, first, parts_ in res["blocks"]:
            arr = np.concatenate(parts_)
            if len(arr):
                blocks.append((sid, first, arr))
                self.samples_ok += len(arr)
        res["blocks"] = blocks
        self.frames_corrupt += res["corrupt"]
        return res

    @staticmethod
    def _frame(enc: bytes):
        if len(enc) > P.MAX_ENCODED_BYTES:
            return None
        payload = ref_cobs_decode(enc)
        if payload is None or len(payload) < 7:
            return None
        body, crc = payload[:-4], int.from_bytes(payload[-4:], "little")
        if zlib.crc32(body) != crc or body[0] != 1:
            return None
        kind, sid = body[1], body[2]
        if kind == DATA:
            if len(body) < 10:
                return None
            counter = int.from_bytes(body[3:7], "little")
            n = int.from_bytes(body[7:9], "little")
            ch = body[9]
            if ch == 0 or len(body) != 10 + 2 * n * ch:
                return None
            values = [int.from_bytes(body[10 + 2 * i : 12 + 2 * i], "little") for i in range(n * ch)]
            return ("data", sid, counter, np.array(values, dtype=np.uint16).reshape(n, ch))
        if kind in (COMMAND, REPLY):
            if len(body) < 5:
                return None
            try:
                obj = json.loads(body[5:].decode("utf-8"))
            except (UnicodeDecodeError, ValueError):
                return None
            if not isinstance(obj, dict):
                return None
            return ("msg", Message(kind, sid, int.from_bytes(body[3:5], "little"), obj))
        return None


def as_tuples(result) -> dict:
    return {
        "blocks": [(b.stream_id, b.first_sample, b.samples.tolist()) for b in result.blocks],
        "messages": list(result.messages),
        "gaps": [(g.stream_id, g.first_sample, g.count) for g in result.gaps],
        "corrupt": result.corrupt_frames,
        "discarded": result.bytes_discarded,
    }


def ref_tuples(res: dict) -> dict:
    return {**res, "blocks": [(s, f, a.tolist()) for s, f, a in res["blocks"]]}


def normalise(results) -> tuple:
    """Blocks merged per stream where contiguous, gaps and messages concatenated over feeds."""
    merged: dict[int, list] = {}
    gaps, messages = [], []
    for r in results:
        for b in r.blocks:
            runs = merged.setdefault(b.stream_id, [])
            if runs and runs[-1][0] + len(runs[-1][1]) == b.first_sample:
                runs[-1][1].extend(b.samples.tolist())
            else:
                runs.append([b.first_sample, b.samples.tolist()])
        gaps += [(g.stream_id, g.first_sample, g.count) for g in r.gaps]
        messages += r.messages
    return merged, gaps, messages, sum(r.corrupt_frames for r in results)


def payload_frame(payload_without_crc: bytes) -> bytes:
    payload = payload_without_crc + zlib.crc32(payload_without_crc).to_bytes(4, "little")
    return ref_cobs_encode(payload) + b"\x00"


# ---------------------------------------------------------------------------------------------
# COBS and CRC
# ---------------------------------------------------------------------------------------------

WIKIPEDIA_VECTORS = [
    ("", "01"),
    ("00", "0101"),
    ("0000", "010101"),
    ("001100", "01021101"),
    ("11220033", "0311220233"),
    ("11223344", "0511223344"),
    ("11000000", "0211010101"),
    (bytes(range(1, 255)).hex(), "ff" + bytes(range(1, 255)).hex()),
    (bytes(range(0, 255)).hex(), "01ff" + bytes(range(1, 255)).hex()),
    (bytes(range(1, 256)).hex(), "ff" + bytes(range(1, 255)).hex() + "02ff"),
    (bytes(range(2, 256)).hex() + "00", "ff" + bytes(range(2, 256)).hex() + "0101"),
    (bytes(range(3, 256)).hex() + "0001", "fe" + bytes(range(3, 256)).hex() + "0201"),
]


@pytest.mark.parametrize("raw_hex, enc_hex", WIKIPEDIA_VECTORS)
def test_cobs_known_vectors(raw_hex: str, enc_hex: str) -> None:
    raw, enc = bytes.fromhex(raw_hex), bytes.fromhex(enc_hex)
    assert cobs_encode(raw) == enc
    assert cobs_decode(enc) == raw
    assert cobs_decode(enc + b"\x00") == raw


def test_cobs_accepts_paper_variant_with_trailing_code() -> None:
    # Cheshire & Baker's StuffData emits a final 0x01 after a trailing 254-byte run.
    run = bytes(range(1, 255))
    assert cobs_decode(b"\xff" + run + b"\x01") == run
    assert cobs_decode(b"\xff" + run + b"\xff" + run + b"\x01") == run + run


@pytest.mark.parametrize("n", [0, 1, 2, 253, 254, 255, 256, 507, 508, 509, 1000])
def test_cobs_edge_cases(n: int) -> None:
    for raw in (b"\x00" * n, b"\x07" * n, b"\x07" * n + b"\x00", b"\x00" + b"\xff" * n):
        enc = cobs_encode(raw)
        assert b"\x00" not in enc
        assert enc == ref_cobs_encode(raw)
        assert len(enc) <= len(raw) + 1 + len(raw) // 254
        assert cobs_decode(enc) == raw


@SETTINGS
@given(st.binary(max_size=1200) | st.lists(st.sampled_from([0, 1, 255]), max_size=800).map(bytes))
def test_cobs_round_trip_property(raw: bytes) -> None:
    enc = cobs_encode(raw)
    assert b"\x00" not in enc
    assert enc == ref_cobs_encode(raw)
    assert cobs_decode(enc) == raw


@SETTINGS
@given(st.integers(1, 40), st.integers(0, 600), st.integers(0, 2**32 - 1), st.floats(0, 0.05))
def test_data_frames_agree_with_reference(n_rows: int, length: int, seed: int, p_zero: float) -> None:
    """encode_data_frames against frames built here from the spec (struct + zlib + the reference COBS)."""
    rng = np.random.default_rng(seed)
    n_channels = 1 + length % 5
    samples = rng.integers(0, 65536, (n_rows * 7 + length % 13, n_channels)).astype(np.uint16)
    samples[rng.random(samples.shape) < p_zero] = 0  # zero bytes now and then, long zero-free runs otherwise
    first = int(rng.integers(0, 2**32))
    spf = 1 + length % 40
    expected = b"".join(
        payload_frame(bytes((1, 1, 3)) + struct.pack("<IHB", (first + a) % 2**32, len(samples[a:a + spf]), n_channels)
                      + samples[a:a + spf].astype("<u2").tobytes())
        for a in range(0, len(samples), spf))
    assert P.encode_data_frames(3, first, samples, spf) == expected


@pytest.mark.parametrize("bad", [b"", b"\x00", b"\x05\x01\x02", b"\x02\x00\x01", b"\x03\x01\x01\x05"])
def test_cobs_decode_rejects_bad_input(bad: bytes) -> None:
    with pytest.raises(ProtocolError):
        cobs_decode(bad)
    assert issubclass(ProtocolError, LabrigError)


@SETTINGS
@given(st.lists(st.binary(min_size=1, max_size=700).map(lambda b: b.replace(b"\x00", b"\x01")), min_size=1, max_size=12))
def test_cobs_decode_chunks_agrees_with_reference(chunks: list[bytes]) -> None:
    # arbitrary zero-free chunks (mostly invalid COBS), valid encodings of zero-heavy data and of
    # runs longer than 254 bytes
    chunks = chunks + [cobs_encode(b"\x00" * len(c) + c) for c in chunks] + [cobs_encode(c * 3) for c in chunks]
    buf = np.frombuffer(b"\x00".join(chunks) + b"\x00", dtype=np.uint8)
    ends = np.flatnonzero(buf == 0)
    starts = np.r_[0, ends[:-1] + 1]
    valid, decoded, dec_len, _ = P._cobs_decode_chunks(buf, starts, ends)
    expected = [ref_cobs_decode(c) for c in chunks]
    assert valid.tolist() == [e is not None for e in expected]
    assert decoded.tobytes() == b"".join(e for e in expected if e is not None)
    assert dec_len[valid].tolist() == [len(e) for e in expected if e is not None]


@SETTINGS
@given(st.binary(max_size=700), st.integers(0, 40))
def test_compiled_crc32_equals_zlib(data: bytes, start: int) -> None:
    from labrig.drivers import _cobskernel

    buf = np.frombuffer(bytes(start) + data, dtype=np.uint8)
    assert _cobskernel.crc32(buf, start, len(data), _cobskernel.CRC_TABLES) == zlib.crc32(data)


def test_crc32_check_value() -> None:
    assert crc32(b"123456789") == 0xCBF43926  # the CRC-32/ISO-HDLC check value
    assert crc32(b"") == 0


# ---------------------------------------------------------------------------------------------
# Frame layout and encoders
# ---------------------------------------------------------------------------------------------


def test_data_frame_layout_byte_by_byte() -> None:
    samples = np.array([[0x0102, 0x8000, 0xFFFF], [0x0000, 0x1234, 0x00FF]], dtype=np.uint16)
    frame = encode_data_frame(7, 0x1_0000_0005, samples)  # counter sent modulo 2**32
    assert frame.endswith(b"\x00") and frame.count(b"\x00") == 1
    payload = cobs_decode(frame[:-1])
    expected_body = (
        bytes([1, 1, 7])
        + (5).to_bytes(4, "little")
        + (2).to_bytes(2, "little")
        + bytes([3])
        + bytes.fromhex("0201" "0080" "ffff" "0000" "3412" "ff00")  # sample-major, LE
    )
    assert payload[:-4] == expected_body
    assert payload[-4:] == zlib.crc32(expected_body).to_bytes(4, "little")


@pytest.mark.parametrize("n, spf", [(1000, 32), (31, 32), (64, 32), (100, 7), (0, 32), (5, 1), (700, 200)])
def test_encode_data_frames_equals_per_frame_encoding(n: int, spf: int) -> None:
    rng = np.random.default_rng(n + spf)
    samples = rng.integers(0, 65536, (n, 4)).astype(np.uint16)
    samples[: n // 2 : 3] = 0  # short zero-free runs in the first half, long ones in the second
    first = COUNTER_MODULUS - 50
    expected = b"".join(
        encode_data_frame(2, first + k, samples[k : k + spf]) for k in range(0, n, spf)
    )
    assert encode_data_frames(2, first, samples, spf) == expected
    # and every single frame matches the reference encoder
    for k in range(0, n, spf):
        chunk = samples[k : k + spf]
        body = bytes([1, 1, 2]) + ((first + k) % COUNTER_MODULUS).to_bytes(4, "little")
        body += len(chunk).to_bytes(2, "little") + bytes([4]) + chunk.astype("<u2").tobytes()
        assert encode_data_frame(2, first + k, chunk) == payload_frame(body)


def test_message_layout_and_round_trip() -> None:
    body = {"ok": True, "device": "simulated accelerometer µ", "channels": [{"name": "accel"}]}
    frame = encode_message(REPLY, 4, 0x1_0203, body)  # seq sent modulo 2**16
    payload = cobs_decode(frame[:-1])
    assert payload[:5] == bytes([1, REPLY, 4, 0x03, 0x02])
    assert json.loads(payload[5:-4].decode("utf-8")) == body
    assert payload[-4:] == zlib.crc32(payload[:-4]).to_bytes(4, "little")
    res = StreamDecoder().feed(frame + encode_message(COMMAND, 4, 9, {"cmd": "identify"}))
    assert res.messages == [Message(REPLY, 4, 0x0203, body), Message(COMMAND, 4, 9, {"cmd": "identify"})]
    assert res.blocks == [] and res.corrupt_frames == 0


@pytest.mark.parametrize(
    "call",
    [
        lambda: encode_data_frame(256, 0, np.zeros((2, 2), np.uint16)),
        lambda: encode_data_frame(0, 0, np.zeros(4, np.uint16)),
        lambda: encode_data_frame(0, 0, np.zeros((4, 0), np.uint16)),
        lambda: encode_data_frame(0, 0, np.full((2, 2), 70000)),
        lambda: encode_data_frame(0, 0, np.zeros((40000, 1), np.uint16)),
        lambda: encode_data_frames(0, 0, np.zeros((4, 2), np.uint16), samples_per_frame=0),
        lambda: encode_message(DATA, 0, 0, {}),
        lambda: encode_message(REPLY, 0, 0, [1, 2]),
        lambda: encode_message(REPLY, 0, 0, {"x": object()}),
        lambda: StreamDecoder().expect(0, -1),
    ],
)
def test_encoders_reject_bad_arguments(call) -> None:
    with pytest.raises(ProtocolError):
        call()


# ---------------------------------------------------------------------------------------------
# Decoder behaviour
# ---------------------------------------------------------------------------------------------


def make_stream(n_frames: int = 20, spf: int = 16, n_ch: int = 5, first: int = 1000, seed: int = 0):
    rng = np.random.default_rng(seed)
    samples = rng.integers(0, 65536, (n_frames * spf, n_ch)).astype(np.uint16)
    samples[rng.random(len(samples)) < 0.2] = 0
    frames = [encode_data_frame(1, first + k * spf, samples[k * spf : (k + 1) * spf]) for k in range(n_frames)]
    return samples, frames


def test_consecutive_frames_merge_into_one_block() -> None:
    samples, frames = make_stream()
    dec = StreamDecoder()
    res = dec.feed(b"".join(frames))
    assert len(res.blocks) == 1 and res.gaps == [] and res.corrupt_frames == 0
    assert res.blocks[0] == DataBlock(1, 1000, res.blocks[0].samples)
    assert res.blocks[0].samples.dtype == np.uint16
    np.testing.assert_array_equal(res.blocks[0].samples, samples)
    assert (dec.frames_ok, dec.samples_ok, dec.samples_lost, dec.frames_stale) == (20, 320, 0, 0)


def test_interleaved_streams_and_channel_change() -> None:
    a = np.arange(20, dtype=np.uint16).reshape(10, 2)
    b = np.arange(30, dtype=np.uint16).reshape(10, 3) + 100
    wire = (
        encode_data_frame(0, 0, a[:5]) + encode_data_frame(9, 50, b[:5]) + encode_message(REPLY, 0, 1, {"ok": True})
        + encode_data_frame(0, 5, a[5:]) + encode_data_frame(9, 55, b[5:])
        + encode_data_frame(9, 60, np.ones((2, 1), np.uint16))  # channel count changes: new block
    )
    res = StreamDecoder().feed(wire)
    got = [(x.stream_id, x.first_sample, x.samples.shape) for x in res.blocks]
    assert got == [(0, 0, (10, 2)), (9, 50, (10, 3)), (9, 60, (2, 1))]
    np.testing.assert_array_equal(res.blocks[0].samples, a)
    np.testing.assert_array_equal(res.blocks[1].samples, b)
    assert len(res.messages) == 1 and res.gaps == []


def test_byte_by_byte_and_random_splits_equal_one_feed() -> None:
    samples, frames = make_stream(n_frames=30, seed=3)
    msgs = [encode_message(REPLY, 1, k, {"ok": True, "k": k}) for k in range(3)]
    wire = b"\x00garbage" + b"".join(frames[:10]) + msgs[0] + b"".join(frames[10:12]) + b"\x13\x37\x00"
    wire += b"".join(frames[13:25]) + msgs[1] + b"".join(frames[25:]) + msgs[2] + frames[0][:5]
    one = StreamDecoder()
    reference = normalise([one.feed(wire)])
    assert reference[1] == [(1, 1000 + 12 * 16, 16)]  # frames[12] never sent
    bytewise = StreamDecoder()
    assert normalise([bytewise.feed(wire[i : i + 1]) for i in range(len(wire))]) == reference
    rng = np.random.default_rng(5)
    for _ in range(20):
        cuts = np.sort(rng.integers(0, len(wire), rng.integers(1, 40)))
        pieces = np.split(np.frombuffer(wire, np.uint8), cuts)
        split = StreamDecoder()
        assert normalise([split.feed(p.tobytes()) for p in pieces]) == reference
        assert (split.frames_ok, split.frames_corrupt, split.bytes_discarded) == (
            one.frames_ok, one.frames_corrupt, one.bytes_discarded)


def test_counter_wraps_around_2_32() -> None:
    first = COUNTER_MODULUS - 40
    samples, frames = make_stream(n_frames=8, spf=16, first=first, seed=4)
    dec = StreamDecoder()
    res = dec.feed(b"".join(frames[:4]) + b"".join(frames[5:]))  # frame 4 lost, beyond the wrap
    assert [(b.first_sample, len(b.samples)) for b in res.blocks] == [(first, 64), (first + 80, 48)]
    assert res.gaps == [Gap(1, first + 64, 16)]
    assert res.blocks[1].first_sample > COUNTER_MODULUS  # unwrapped, monotonic
    np.testing.assert_array_equal(res.blocks[1].samples, samples[80:])
    # two maximal forward jumps (2**31 - 1 each) in later feeds wrap the counter a second time
    nxt = first + 128
    for _ in range(2):
        jump = 2**31 - 1
        res2 = dec.feed(encode_data_frame(1, nxt + jump, np.zeros((1, 5), np.uint16)))
        assert res2.gaps == [Gap(1, nxt, jump)]
        assert res2.blocks[0].first_sample == nxt + jump
        nxt += jump + 1
    assert nxt > 2 * COUNTER_MODULUS - 100 and dec.expected(1) == nxt
    # a jump of exactly 2**31 counts as behind: stale
    assert dec.feed(encode_data_frame(1, nxt + 2**31, np.zeros((1, 5), np.uint16))).blocks == []
    assert dec.frames_stale == 1


def test_expect_sets_next_counter_and_unwraps() -> None:
    samples, frames = make_stream(n_frames=3, spf=10, first=7, seed=6)
    dec = StreamDecoder()
    dec.expect(1, 3 * COUNTER_MODULUS + 2)  # e.g. from a start reply, already unwrapped
    res = dec.feed(b"".join(frames))
    assert res.gaps == [Gap(1, 3 * COUNTER_MODULUS + 2, 5)]
    assert res.blocks[0].first_sample == 3 * COUNTER_MODULUS + 7
    assert dec.expected(1) == 3 * COUNTER_MODULUS + 37
    dec2 = StreamDecoder()
    dec2.expect(1, 7)
    assert dec2.feed(b"".join(frames)).gaps == []


def test_stale_and_duplicate_frames_are_dropped() -> None:
    samples, frames = make_stream(n_frames=6, spf=10, first=COUNTER_MODULUS - 25, seed=7)
    wire = frames[0] + frames[1] + frames[1] + frames[0] + frames[2] + frames[4] + frames[3] + frames[5]
    dec = StreamDecoder()
    res = dec.feed(wire)
    first = COUNTER_MODULUS - 25
    assert [(b.first_sample, len(b.samples)) for b in res.blocks] == [(first, 30), (first + 40, 20)]
    assert res.gaps == [Gap(1, first + 30, 10)]  # frame 3 came too late: stale, not a sample
    np.testing.assert_array_equal(res.blocks[0].samples, samples[:30])
    np.testing.assert_array_equal(res.blocks[1].samples, samples[40:])
    assert (dec.frames_stale, dec.frames_ok, dec.samples_lost) == (3, 5, 10)
    # a duplicate in a later feed is stale as well
    assert dec.feed(frames[5]).blocks == [] and dec.frames_stale == 4


def test_corrupt_frame_is_counted_and_becomes_a_gap() -> None:
    samples, frames = make_stream(n_frames=5, spf=8, seed=8)
    bad = bytearray(frames[2])
    bad[len(bad) // 2] ^= 0x10
    dec = StreamDecoder()
    res = dec.feed(frames[0] + frames[1] + bytes(bad) + frames[3] + frames[4])
    assert res.corrupt_frames == 1 and res.bytes_discarded == len(bad)
    assert res.gaps == [Gap(1, 1016, 8)]
    for b in res.blocks:
        np.testing.assert_array_equal(b.samples, samples[b.first_sample - 1000 : b.first_sample - 1000 + len(b.samples)])
    assert dec.frames_corrupt == 1 and dec.samples_ok == 32


@pytest.mark.parametrize(
    "body",
    [
        bytes([2, 1, 0]) + (0).to_bytes(4, "little") + (1).to_bytes(2, "little") + bytes([1, 5, 0]),  # version 2
        bytes([1, 7, 0]) + b"\x00" * 9,  # unknown type
        bytes([1, 1, 0]) + (0).to_bytes(4, "little") + (2).to_bytes(2, "little") + bytes([1, 5, 0]),  # too short
        bytes([1, 1, 0]) + (0).to_bytes(4, "little") + (1).to_bytes(2, "little") + bytes([1, 5, 0, 6, 0]),  # too long
        bytes([1, 1, 0]) + (0).to_bytes(4, "little") + (1).to_bytes(2, "little") + bytes([0, 5, 0]),  # 0 channels
        bytes([1, 1, 0]) + (0).to_bytes(4, "little") + (0).to_bytes(2, "little"),  # truncated header
        bytes([1, 3, 0, 1, 0]) + b"{not json",
        bytes([1, 3, 0, 1, 0]) + b"[1, 2]",
        bytes([1, 3, 0, 1, 0]) + b'{"a":"\xff"}',
        bytes([1, 3, 0, 1]),
        b"",
    ],
)
def test_frames_failing_header_checks_are_corrupt(body: bytes) -> None:
    ok = encode_data_frame(0, 0, np.full((1, 1), 77, np.uint16))
    dec = StreamDecoder()
    res = dec.feed(ok + payload_frame(body) + encode_data_frame(0, 1, np.full((1, 1), 78, np.uint16)))
    assert res.corrupt_frames == 1 and res.messages == [] and res.gaps == []
    assert [b.samples.tolist() for b in res.blocks] == [[[77], [78]]]


def test_idle_zeros_and_overlong_garbage() -> None:
    frame = encode_data_frame(0, 0, np.full((3, 2), 5, np.uint16))
    dec = StreamDecoder()
    res = dec.feed(b"\x00\x00" + frame + b"\x00")
    assert (res.corrupt_frames, res.bytes_discarded, len(res.blocks)) == (0, 0, 1)
    junk = b"\x55" * (P.MAX_ENCODED_BYTES + 10)
    r1 = dec.feed(junk[:1000])
    r2 = dec.feed(junk[1000:])  # pending exceeds the limit: discarded, skip to the next 0x00
    r3 = dec.feed(b"\x66\x00" + encode_data_frame(0, 3, np.full((1, 2), 6, np.uint16)))
    assert r1.bytes_discarded == 0 and r2.bytes_discarded == len(junk)
    assert (r3.corrupt_frames, r3.bytes_discarded) == (1, 2)
    assert r3.blocks[0].first_sample == 3 and r3.gaps == []
    assert dec.frames_corrupt == 1 and dec.bytes_discarded == len(junk) + 2


def test_feed_never_raises_on_noise() -> None:
    rng = np.random.default_rng(11)
    dec = StreamDecoder()
    for _ in range(50):
        dec.feed(rng.integers(0, 256, rng.integers(0, 3000)).astype(np.uint8).tobytes())
        dec.feed(rng.choice(np.array([0, 1, 2, 255], np.uint8), rng.integers(0, 500)).tobytes())
    assert dec.samples_ok == 0 and dec.frames_ok == 0


# ---------------------------------------------------------------------------------------------
# Property-based: random corruption against ground truth
# ---------------------------------------------------------------------------------------------


@st.composite
def transmissions(draw):
    """A transmission of interleaved frames of 1-2 streams and messages, with its truth."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n_streams = draw(st.integers(1, 2))
    streams = {}
    for sid in range(n_streams):
        start = draw(st.sampled_from([0, COUNTER_MODULUS - 300, COUNTER_MODULUS - 1]) | st.integers(0, COUNTER_MODULUS - 1))
        streams[sid] = {"n_ch": draw(st.integers(1, 6)), "start": start, "next": start, "parts": []}
    small = draw(st.booleans())  # small counts: many zero bytes, long COBS chains
    events = draw(st.lists(st.tuples(st.integers(0, n_streams), st.integers(0, 40)), min_size=1, max_size=30))
    wire = bytearray()
    frames = []  # (start_byte, end_byte_inclusive, kind, info)
    for which, n in events:
        a = len(wire)
        if which == n_streams:  # a message
            msg = Message(REPLY, 0, n, {"ok": True, "n": n, "txt": "é" * (n % 3)})
            wire += encode_message(msg.kind, msg.stream_id, msg.seq, msg.body)
            frames.append((a, len(wire) - 1, "msg", msg))
            continue
        s = streams[which]
        n = max(n, 1)
        high = 4 if small else 65536
        chunk = rng.integers(0, high, (n, s["n_ch"])).astype(np.uint16)
        wire += encode_data_frame(which, s["next"], chunk)
        frames.append((a, len(wire) - 1, "data", (which, s["next"] - s["start"], n)))
        s["parts"].append(chunk)
        s["next"] += n
    for s in streams.values():
        s["samples"] = np.concatenate(s["parts"]) if s["parts"] else np.zeros((0, s["n_ch"]), np.uint16)
    return bytes(wire), frames, streams


@st.composite
def corruptions(draw, length: int):
    ops = draw(st.lists(st.tuples(st.sampled_from(["flip", "drop", "insert"]), st.integers(0, max(length - 1, 0)),
                                  st.integers(0, 7), st.binary(min_size=1, max_size=6)), max_size=6))
    return ops


def corrupt(wire: bytes, ops) -> tuple[np.ndarray, np.ndarray]:
    data = np.frombuffer(wire, np.uint8).copy()
    origin = np.arange(len(wire))
    for op, pos, arg, garbage in ops:
        if not len(data):
            break
        pos %= len(data)
        if op == "flip":
            if origin[pos] >= 0:  # flipping a byte twice could restore it; keep the truth simple
                data[pos] ^= 1 << arg
                origin[pos] = -1
        elif op == "drop":
            data = np.delete(data, np.s_[pos : pos + 1 + arg % 4])
            origin = np.delete(origin, np.s_[pos : pos + 1 + arg % 4])
        else:
            g = np.frombuffer(garbage, np.uint8)
            data = np.insert(data, pos, g)
            origin = np.insert(origin, pos, np.full(len(g), -1))
    return data, origin


def received(frame, data: np.ndarray, origin: np.ndarray) -> bool:
    """A frame arrives iff its encoded bytes are intact and contiguous, with a 0x00 (any 0x00,
    inserted or original) or the stream start right before them and a 0x00 right after them."""
    a, b = frame[0], frame[1]  # b is the original delimiter
    where = np.flatnonzero(origin == a)
    if not where.size:
        return False
    j = int(where[0])
    k = j + (b - a)  # where the delimiter must be
    if k >= len(origin) or not np.array_equal(origin[j:k], np.arange(a, b)):
        return False
    return (j == 0 or data[j - 1] == 0) and data[k] == 0


@SETTINGS
@given(st.data())
def test_random_corruption_against_truth(data) -> None:
    wire, frames, streams = data.draw(transmissions())
    ops = data.draw(corruptions(len(wire)))
    use_expect = data.draw(st.booleans())
    stream_bytes, origin = corrupt(wire, ops)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream_bytes)), max_size=8)))
    dec = StreamDecoder()
    if use_expect:
        for sid, s in streams.items():
            dec.expect(sid, s["start"])
    results = [dec.feed(piece.tobytes()) for piece in np.split(stream_bytes, cuts)]  # never raises

    ok = [f for f in frames if received(f, stream_bytes, origin)]
    event(f"frames lost: {min(len(frames) - len(ok), 3)}{'+' if len(frames) - len(ok) >= 3 else ''}")
    assert [m for r in results for m in r.messages] == [f[3] for f in ok if f[2] == "msg"]
    assert dec.frames_ok == len(ok) and dec.frames_stale == 0
    for sid, s in streams.items():
        truth = set()
        for f in ok:
            if f[2] == "data" and f[3][0] == sid:
                truth.update(range(f[3][1], f[3][1] + f[3][2]))
        blocks = [b for r in results for b in r.blocks if b.stream_id == sid]
        gaps = [g for r in results for g in r.gaps if g.stream_id == sid]
        if not blocks:
            assert not truth and not gaps
            continue
        # decoder index u is the original index (start + k) modulo 2**32 (expect() pins it exactly)
        k0 = (blocks[0].first_sample - s["start"]) % COUNTER_MODULUS
        shift = s["start"] + k0 - blocks[0].first_sample
        if use_expect:
            assert shift == 0
        emitted = []
        for b in blocks:
            k = b.first_sample + shift - s["start"]
            assert b.samples.shape[1] == s["n_ch"]
            np.testing.assert_array_equal(b.samples, s["samples"][k : k + len(b.samples)])
            emitted.extend(range(k, k + len(b.samples)))
        gap_idx = [i for g in gaps for i in range(g.first_sample + shift - s["start"], g.first_sample + shift - s["start"] + g.count)]
        assert len(set(emitted)) == len(emitted) and len(set(gap_idx)) == len(gap_idx)
        assert not set(emitted) & set(gap_idx)
        lo = 0 if use_expect else min(emitted)
        assert set(emitted) | set(gap_idx) == set(range(lo, max(emitted) + 1))
        assert set(emitted) == truth
        # gap accounting: exactly the samples of the frames not emitted, inside the covered range
        assert set(gap_idx) == set(range(lo, max(truth) + 1)) - truth
    assert dec.samples_ok == sum(len(b.samples) for r in results for b in r.blocks)
    assert dec.samples_lost == sum(g.count for r in results for g in r.gaps)


# ---------------------------------------------------------------------------------------------
# Property-based: vectorised decoder == reference decoder, feed by feed
# ---------------------------------------------------------------------------------------------


@st.composite
def messy_streams(draw):
    """Frames with jumps, duplicates, reordering, bad headers and corruption, cut into feeds."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    pieces = []
    counters = {0: draw(st.integers(0, COUNTER_MODULUS - 1)), 3: COUNTER_MODULUS - 10}
    sent = []
    for _ in range(draw(st.integers(1, 25))):
        choice = draw(st.integers(0, 9))
        if choice <= 4:
            sid = draw(st.sampled_from([0, 3]))
            n = draw(st.integers(0, 30))
            ch = 2 if sid == 0 else draw(st.sampled_from([1, 1, 1, 4]))
            jump = draw(st.sampled_from([0, 0, 0, 1, 17, COUNTER_MODULUS - 5, 2**31 - 1, 2**31]))
            counters[sid] = (counters[sid] + jump) % COUNTER_MODULUS
            samples = rng.integers(0, draw(st.sampled_from([2, 300, 65536])), (n, ch)).astype(np.uint16)
            frame = encode_data_frame(sid, counters[sid], samples)
            counters[sid] += n
            sent.append(frame)
            pieces.append(frame)
        elif choice == 5 and sent:
            pieces.append(sent[draw(st.integers(0, len(sent) - 1))])  # duplicate / out of order
        elif choice == 6:
            pieces.append(encode_message(draw(st.sampled_from([COMMAND, REPLY])), 0, draw(st.integers(0, 65535)),
                                         {"cmd": "start", "v": draw(st.integers())}))
        elif choice == 7:
            pieces.append(draw(st.binary(max_size=40)))
        elif choice == 8:
            pieces.append(payload_frame(draw(st.binary(min_size=3, max_size=30))))
        elif sent:
            frame = bytearray(sent[-1])
            frame[draw(st.integers(0, len(frame) - 1))] ^= 1 << draw(st.integers(0, 7))
            pieces.append(bytes(frame))
    wire = b"".join(pieces)
    cuts = sorted(draw(st.lists(st.integers(0, len(wire)), max_size=6)))
    bounds = [0, *cuts, len(wire)]
    return [wire[a:b] for a, b in zip(bounds[:-1], bounds[1:])]


@SETTINGS
@given(messy_streams())
def test_vectorised_decoder_agrees_with_reference(feeds: list[bytes]) -> None:
    dec, ref = StreamDecoder(), RefDecoder()
    for piece in feeds:
        assert as_tuples(dec.feed(piece)) == ref_tuples(ref.feed(piece))
    assert (dec.frames_ok, dec.frames_corrupt, dec.frames_stale, dec.samples_ok, dec.samples_lost) == (
        ref.frames_ok, ref.frames_corrupt, ref.frames_stale, ref.samples_ok, ref.samples_lost)


def test_large_buffer_agrees_with_reference() -> None:
    # several thousand frames in one feed, some corrupt, a stale one and zero-heavy samples
    rng = np.random.default_rng(21)
    samples = rng.integers(0, 65536, (4000 * 32, 5)).astype(np.uint16)
    samples[rng.random(len(samples)) < 0.3] = 0
    wire = bytearray(encode_data_frames(2, COUNTER_MODULUS - 1000, samples, 32))
    for pos in rng.integers(0, len(wire), 40):
        wire[pos] ^= 0x04
    wire = bytes(wire) + encode_data_frame(2, 0, samples[:3])  # stale (behind)
    dec, ref = StreamDecoder(), RefDecoder()
    half = len(wire) // 2
    for piece in (wire[:half], wire[half:]):
        assert as_tuples(dec.feed(piece)) == ref_tuples(ref.feed(piece))
    assert dec.frames_corrupt > 0 and dec.frames_stale == 1


def test_interleaved_streams_with_equal_frame_lengths() -> None:
    # frames of two streams, all of one length, alternate on the wire: per-stream order must hold
    rng = np.random.default_rng(31)
    a = rng.integers(0, 65536, (64, 3)).astype(np.uint16)
    b = rng.integers(0, 65536, (64, 3)).astype(np.uint16)
    wire = b"".join(encode_data_frame(0, k, a[k : k + 8]) + encode_data_frame(1, 500 + k, b[k : k + 8])
                    for k in range(0, 64, 8))
    res = StreamDecoder().feed(wire)
    assert [(x.stream_id, x.first_sample) for x in res.blocks] == [(0, 0), (1, 500)]
    np.testing.assert_array_equal(res.blocks[0].samples, a)
    np.testing.assert_array_equal(res.blocks[1].samples, b)
