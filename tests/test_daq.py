"""The DAQ driver against a scripted byte transport (after pymeasure's ``expected_protocol``).

The transport checks every byte the driver writes against what docs/protocol.md says it must write, and
answers with bytes that this file builds itself from the same document (its own COBS, struct and zlib; no
code of labrig's protocol module), so a change of the wire format on either side shows up here.
"""
from __future__ import annotations

import json
import struct
import zlib

import numpy as np
import pytest

from labrig.drivers.daq import DaqDevice
from labrig.errors import DeviceError

COMMAND, REPLY, DATA = 2, 3, 1


# ------------------------------------------------------------------ the protocol, written from docs/protocol.md
def cobs(payload: bytes) -> bytes:
    out, block = bytearray(), bytearray()
    for byte in payload:
        if byte == 0:
            out += bytes([len(block) + 1]) + block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out += b"\xff" + block
                block.clear()
                block_was_full = True
                continue
        block_was_full = False
    if not (payload and block_was_full and not block):
        out += bytes([len(block) + 1]) + block
    return bytes(out)


def frame(content: bytes) -> bytes:
    return cobs(content + struct.pack("<I", zlib.crc32(content))) + b"\x00"


def message(kind: int, seq: int, body: dict, stream: int = 0) -> bytes:
    text = json.dumps(body, separators=(",", ":"), ensure_ascii=False).encode()
    return frame(struct.pack("<BBBH", 1, kind, stream, seq & 0xFFFF) + text)


def data(first_sample: int, values: np.ndarray, stream: int = 0) -> bytes:
    n, n_ch = values.shape
    head = struct.pack("<BBBIHB", 1, DATA, stream, first_sample % 2**32, n, n_ch)
    return frame(head + values.astype("<u2").tobytes())


def test_own_cobs_matches_the_documented_examples():
    assert cobs(b"") == bytes.fromhex("01")
    assert cobs(b"\x00") == bytes.fromhex("0101")
    assert cobs(bytes.fromhex("11220033")) == bytes.fromhex("0311220233")
    assert cobs(bytes.fromhex("11000000")) == bytes.fromhex("021101 0101".replace(" ", ""))
    run = bytes(range(1, 255))
    assert cobs(run) == b"\xff" + run
    assert cobs(run + b"\xff") == b"\xff" + run + b"\x02\xff"
    assert zlib.crc32(b"123456789") == 0xCBF43926


# ------------------------------------------------------------------ the scripted transport
class ExpectedProtocol:
    """A pyserial-like transport: each write must equal the next expected bytes; the reply then arrives."""

    def __init__(self, script: list[tuple[bytes | None, bytes]]):
        self.script = list(script)
        self.incoming = bytearray()
        self.timeout = 0.01
        while self.script and self.script[0][0] is None:  # bytes the device sends unasked
            self.incoming += self.script.pop(0)[1]

    def write(self, data: bytes) -> int:
        assert self.script, f"unexpected write {data!r}"
        expected, reply = self.script.pop(0)
        assert data == expected, f"wrote {data.hex()} expected {expected.hex()}"
        self.incoming += reply
        while self.script and self.script[0][0] is None:
            self.incoming += self.script.pop(0)[1]
        return len(data)

    @property
    def in_waiting(self) -> int:
        return len(self.incoming)

    def read(self, n: int = 1) -> bytes:
        out = bytes(self.incoming[:n])
        del self.incoming[:n]
        return out

    def reset_input_buffer(self) -> None:
        self.incoming.clear()

    def close(self) -> None:
        pass

    def done(self) -> bool:
        return not self.script


CHANNELS = [
    {"name": "accel", "physical_name": "accel_m_s2", "units": "m/s^2", "sensor": "Accelerometer",
     "calibration": {"sensitivity_V_per_g": 0.01, "zero_offset_V": 0.0, "range_g": 500.0,
                     "adc": {"bits": 16, "range_V": 20.0}}},
    {"name": "digital", "physical_name": "digital_bits", "units": "1", "sensor": "DigitalChannel",
     "calibration": {"index_bit": 0}},
]
IDENTITY = {"ok": True, "device": "scripted DAQ", "kind": "daq", "serial": "T-1", "firmware": "test",
            "protocol": 1, "sample_period_ns": 244000, "channels": CHANNELS}


def test_identify_sends_the_documented_command_and_builds_the_sensors():
    t = ExpectedProtocol([(message(COMMAND, 1, {"cmd": "identify"}), message(REPLY, 1, IDENTITY))])
    dev = DaqDevice(t, url="scripted://")
    reply = dev.identify()
    assert t.done()
    assert reply["serial"] == "T-1" and "ok" not in reply
    assert sorted(dev.sensors) == ["accel"]
    assert dev.sensors["accel"].to_physical(np.array([32768])).item() == pytest.approx(0.0, abs=0.5)


def test_start_data_and_stop_with_a_counter_wrapping_past_2_32():
    first = 2**32 - 40
    a = np.arange(64 * 2, dtype=np.uint16).reshape(64, 2)
    t = ExpectedProtocol([
        (message(COMMAND, 1, {"cmd": "identify"}), message(REPLY, 1, IDENTITY)),
        (message(COMMAND, 2, {"cmd": "start"}), message(REPLY, 2, {"ok": True, "first_sample": first})
         + data(first, a[:32]) + data(first + 32, a[32:])),
        (message(COMMAND, 3, {"cmd": "stop"}), message(REPLY, 3, {"ok": True, "last_sample": first + 63})),
    ])
    dev = DaqDevice(t, url="scripted://")
    dev.identify()
    assert dev.start() == first
    blocks = []
    while sum(b.samples.shape[0] for b in blocks) < 64:
        blocks += dev.read().blocks
    starts = [b.first_sample for b in blocks]
    assert starts[0] == first and all(s >= first for s in starts)  # unwrapped: the second frame is past 2**32
    np.testing.assert_array_equal(np.concatenate([b.samples for b in blocks]), a)
    dev.stop()
    assert t.done()


def test_the_sequence_number_wraps_at_2_16():
    t = ExpectedProtocol([(message(COMMAND, 0, {"cmd": "set_period", "period_ns": 244000}),
                           message(REPLY, 0, {"ok": True, "period_ns": 244000}))])
    dev = DaqDevice(t, url="scripted://")
    dev._seq = 65535  # as after 65 535 commands
    assert dev.command({"cmd": "set_period", "period_ns": 244000})["period_ns"] == 244000
    assert t.done()


def test_an_error_reply_is_a_device_error_with_the_device_s_words():
    t = ExpectedProtocol([(message(COMMAND, 1, {"cmd": "start"}),
                           message(REPLY, 1, {"ok": False, "error": "ADC not calibrated: run cal first"}))])
    with pytest.raises(DeviceError, match="refused 'start': ADC not calibrated: run cal first"):
        DaqDevice(t, url="scripted://").command({"cmd": "start"})


def test_a_reply_to_another_command_is_not_taken_for_this_one():
    t = ExpectedProtocol([(message(COMMAND, 1, {"cmd": "identify"}), message(REPLY, 7, IDENTITY))])
    with pytest.raises(DeviceError, match="identify"):
        DaqDevice(t, url="scripted://", reply_timeout_s=0.2).identify()


def test_an_identify_reply_of_another_protocol_version_is_refused():
    t = ExpectedProtocol([(message(COMMAND, 1, {"cmd": "identify"}), message(REPLY, 1, {**IDENTITY, "protocol": 2}))])
    with pytest.raises(DeviceError, match="protocol 2"):
        DaqDevice(t, url="scripted://").identify()


class _ClaimsMoreThanItGives:
    """A port that says 4 KiB wait but hands over nothing (a driver's stale count): the batch must not spin."""

    in_waiting = 4096
    reads = 0

    def read(self, size: int = 1) -> bytes:
        self.reads += 1
        if self.reads > 10_000:  # spinning: end it here rather than hang the test run
            raise RuntimeError("read() called 10 000 times in one batch")
        return b""


def test_a_port_that_claims_bytes_it_never_gives_does_not_spin_the_batch():
    import time

    from fakedevice import identification

    from labrig.drivers.daq import STREAM_BATCH_S, STREAM_POLL_S

    port = _ClaimsMoreThanItGives()
    dev = DaqDevice(port, url="stale://", identification=identification())  # free-running: it streams at once
    t0 = time.monotonic()
    result = dev.read()
    elapsed = time.monotonic() - t0
    assert result.blocks == [] and elapsed < 2.0
    # one read per poll of the batch wait, plus the final sweep's and the port-timeout read: never thousands
    assert port.reads <= 2 * STREAM_BATCH_S / STREAM_POLL_S + 5, port.reads
