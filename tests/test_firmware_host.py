"""The firmware's host build served on a real pty, driven by labrig's real driver and CLI.

The host build samples a deterministic signal source (firmware/host/hw_host.c, docs/firmware.md)
in real time; ``--stall TICK:LEN`` keeps its UART busy so the two frame buffers fill and instants
are dropped (an overrun). The expected counts and the expected gaps are computed here
independently: the counts from the documented formulas, the gaps by stepping the documented
double-buffer rule tick by tick.
"""
from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from labrig.drivers import protocol
from labrig.drivers.daq import DaqDevice, open_port
from labrig.drivers.sensors import sensors_from_identification
from labrig.errors import DeviceError
from labrig.session import open_session

U32 = 2**32
FRAME = 32


@contextlib.contextmanager
def serve(firmware_host, *args, log=None):
    """Run labrig-fw-host with ``args``; yields (process, pty path)."""
    cmd = [firmware_host["host"], *map(str, args)] + (["--log", str(log)] if log else [])
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/"), proc.stderr.read()
        yield proc, path
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def expected_counts(k: np.ndarray, rpm: int) -> np.ndarray:
    """(n, 5) counts of ticks ``k`` from the source formulas in docs/firmware.md (uint64 arithmetic)."""
    k = np.asarray(k, dtype=np.uint64)
    m32 = np.uint64(0xFFFFFFFF)
    inc = np.uint64((rpm * 244 * U32) // 60_000_000)
    phase = (k * inc) & m32
    tri = np.where(phase < np.uint64(2**31), phase >> np.uint64(20), (m32 - phase) >> np.uint64(20))

    def lowbias32(x):
        x = x & m32
        x ^= x >> np.uint64(16)
        x = (x * np.uint64(0x7FEB352D)) & m32
        x ^= x >> np.uint64(15)
        x = (x * np.uint64(0x846CA68B)) & m32
        x ^= x >> np.uint64(16)
        return x

    h = [lowbias32(np.uint64(5) * k + np.uint64(c)) for c in range(4)]
    out = np.empty((len(k), 5), dtype=np.int64)
    out[:, 0] = 1536 + tri // 2 + (h[0] & np.uint64(31))
    out[:, 1] = 2048 + rpm * 36864 // 20000 + (h[1] & np.uint64(7))
    out[:, 2] = 2591 + (tri >> np.uint64(6)) + (h[2] & np.uint64(3))
    out[:, 3] = 1988 + (tri >> np.uint64(4)) + (h[3] & np.uint64(3))
    out[:, 4] = phase < np.uint64(4) * inc
    return out


def predict_drops(n_ticks: int, stalls: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Ticks the sampler drops, as (first, count) runs, by the rule of docs/firmware.md: an instant
    goes into the buffer being filled, else into a free one, else it is dropped; a full buffer is
    sent (freed) after any tick at which the UART is not busy."""
    busy = np.zeros(n_ticks, dtype=bool)
    for at, length in stalls:
        busy[at:at + length] = True
    free, fill, filling, ready, dropped = [True, True], [0, 0], None, [], []
    for k in range(n_ticks):
        if filling is None:
            filling = next((i for i in (0, 1) if free[i]), None)
            if filling is None:
                dropped.append(k)
            else:
                free[filling], fill[filling] = False, 0
        if filling is not None:
            fill[filling] += 1
            if fill[filling] == FRAME:
                ready.append(filling)
                filling = None
        if not busy[k]:
            for i in ready:
                free[i] = True
            ready = []
    runs: list[tuple[int, int]] = []
    for k in dropped:
        if runs and runs[-1][0] + runs[-1][1] == k:
            runs[-1] = (runs[-1][0], runs[-1][1] + 1)
        else:
            runs.append((k, 1))
    return runs


def read_log(path) -> list[list[str]]:
    return [line.split() for line in path.read_text().splitlines()]


# --- commands ------------------------------------------------------------------------------------

def test_identify_is_what_docs_protocol_defines_and_labrig_accepts(firmware_host):
    with serve(firmware_host, "--serial", "FW-TEST-7") as (_, path):
        dev = DaqDevice(open_port(path), url=path)
        try:
            reply = dev.command({"cmd": "identify"})
        finally:
            dev.close()
    assert set(reply) == {"ok", "device", "kind", "serial", "firmware", "protocol", "sample_period_ns", "channels"}
    assert reply["ok"] is True and reply["protocol"] == protocol.PROTOCOL_VERSION == 1
    assert reply["serial"] == "FW-TEST-7" and reply["kind"] == "daq" and reply["sample_period_ns"] == 244_000
    assert [c["name"] for c in reply["channels"]] == ["accel", "tach", "current", "strain_bridge", "digital"]
    for ch in reply["channels"]:
        assert {"name", "units", "sensor", "calibration"} <= set(ch)
    sensors = sensors_from_identification(reply["channels"])
    assert sorted(sensors) == ["accel", "current", "strain_bridge", "tach"]
    for s in sensors.values():  # 12-bit ADC behind a +-10 V front end
        assert (s.adc.bits, s.adc.range_V, s.adc.zero_count, s.adc.max_count) == (12, 20.0, 2048, 4095)


def test_set_period_and_bad_commands_get_one_line_error_replies(firmware_host):
    with serve(firmware_host) as (_, path):
        dev = DaqDevice(open_port(path), url=path)
        try:
            assert dev.command({"cmd": "set_period", "period_ns": 244_000}) == {"ok": True, "period_ns": 244_000}
            assert dev.command({"cmd": "set_period", "period_ns": 500_000}) == {"ok": True, "period_ns": 500_000}
            assert dev.command({"cmd": "identify"})["sample_period_ns"] == 500_000
            assert dev.command({"cmd": "set_period", "period_ns": 244_000})["period_ns"] == 244_000
            for bad, words in [({"cmd": "set_period"}, "period_ns"), ({"cmd": "set_period", "period_ns": 1.5}, "whole"),
                               ({"cmd": "set_period", "period_ns": "244000"}, "whole"),
                               ({"cmd": "set_period", "period_ns": 1000}, "122000"),
                               ({"cmd": "set_period", "period_ns": 2**40}, "100000000"),
                               ({"cmd": "reboot"}, 'unknown command "reboot"'), ({"command": "start"}, '"cmd"'),
                               ({"cmd": 5}, '"cmd"')]:
                with pytest.raises(DeviceError) as err:
                    dev.command(bad)
                assert words in str(err.value) and "\n" not in str(err.value)
            dev.command({"cmd": "start"})
            with pytest.raises(DeviceError, match="send stop first"):
                dev.command({"cmd": "set_period", "period_ns": 300_000})
            dev.command({"cmd": "stop"})
        finally:
            dev.close()


def test_start_stop_counters_and_the_flushed_last_frame(firmware_host):
    first = U32 - 1000
    with serve(firmware_host, "--counter-start", first) as (_, path):
        dev = DaqDevice(open_port(path), url=path)
        try:
            assert dev.command({"cmd": "start"}) == {"ok": True, "first_sample": first}
            dev.decoder.expect(0, first)
            dev._streaming = True
            blocks, gaps = [], []
            t0 = time.monotonic()
            while time.monotonic() - t0 < 0.6:  # ~2450 instants: across the wrap
                res = dev.read()
                blocks += res.blocks
                gaps += res.gaps
            stop = dev.command({"cmd": "stop"})  # data that came before the reply are kept in _pending
            while dev._pending:
                res = dev._pending.pop(0)
                blocks += res.blocks
                gaps += res.gaps
            second = dev.command({"cmd": "start"})
            dev.command({"cmd": "stop"})
        finally:
            dev.close()
    assert not gaps
    end = blocks[-1].first_sample + len(blocks[-1].samples)  # unwrapped
    assert blocks[0].first_sample == first and end > U32
    assert set(stop) == {"ok", "last_sample"} and stop["last_sample"] == (end - 1) % U32
    assert second["first_sample"] == end % U32  # the counter runs on across start/stop
    samples = np.concatenate([b.samples for b in blocks])
    np.testing.assert_array_equal(samples, expected_counts(np.arange(len(samples)), 277))


# --- a real recording ------------------------------------------------------------------------------

RPM = 415
STALLS = [(10_000, 40), (20_003, 63), (30_017, 64), (40_000, 65), (55_555, 100), (80_000, 300),
          (97_000, 5000), (130_001, 1), (150_000, 2000), (200_000, 17), (220_000, 800)]
N_SAMPLES = 246_000  # 60.02 s at 244 us
COUNTER_START = U32 - 100_000  # the counter wraps 24.4 s in, inside the 1.2 s stall at tick 97000


@pytest.mark.slow
@pytest.mark.ci_step  # 60 s at real time: .ci/run runs it as a step of its own, so CI always has it (issue 13)
def test_labrig_acquire_records_60_s_bit_exact_with_exact_overrun_gaps(firmware_host, tmp_path):
    """``labrig acquire --port <pty>`` (the CLI, a subprocess) records >= 60 s at real time from
    the host build with injected overruns and a counter wrapping past 2**32."""
    _record_and_check(firmware_host, tmp_path, N_SAMPLES, STALLS, COUNTER_START, min_drops=7)


def test_labrig_acquire_records_8_s_bit_exact_with_exact_overrun_gaps(firmware_host, tmp_path):
    """The same check over 8 s for the default run: overruns of every kind and the counter wrap 2.4 s in."""
    stalls = [(5_000, 40), (10_003, 64), (12_000, 65), (15_000, 300), (20_000, 900), (25_001, 1)]
    _record_and_check(firmware_host, tmp_path, 32_800, stalls, U32 - 10_000, min_drops=3)


def _record_and_check(firmware_host, tmp_path, n_samples: int, stalls, counter_start: int, min_drops: int) -> None:
    log = tmp_path / "fw.log"
    out = tmp_path / "fw.h5"
    duration_s = n_samples * 244e-6
    stall_args = [a for at, n in stalls for a in ("--stall", f"{at}:{n}")]
    with serve(firmware_host, "--speed", RPM, "--counter-start", counter_start, *stall_args, log=log) as (_, path):
        t0 = time.monotonic()
        res = subprocess.run([sys.executable, "-m", "labrig", "acquire", "--port", path, "--samples", str(n_samples),
                              "--speed", str(RPM), "--output", str(out)],
                             capture_output=True, text=True, timeout=60 + 3 * duration_s,
                             env={**os.environ, "MPLBACKEND": "Agg"})
        elapsed = time.monotonic() - t0
    assert res.returncode == 0, res.stdout + res.stderr
    assert elapsed >= 0.98 * duration_s  # the device paces at real time: the instants cannot arrive sooner

    predicted = predict_drops(n_samples, stalls)
    assert len(predicted) >= min_drops and predicted[0][0] > stalls[0][0]  # a 40-tick stall fits in the buffers
    lines = read_log(log)
    assert lines[0] == ["start", str(counter_start)]
    logged = [((int(f) - counter_start) % U32, int(n)) for kind, f, n in (x for x in lines if x[0] == "overrun")]
    assert logged == predicted  # the firmware dropped exactly what the rule says ...

    with open_session(out) as s:
        assert s.n_samples == n_samples and s.n_samples * s.sample_period_s >= 0.999 * duration_s
        assert s.status == "complete"
        assert [tuple(g) for g in s.gaps.tolist()] == predicted  # ... and every drop is a gap, exactly
        raw = s.read(raw=True)
        counts = np.column_stack([raw[name] for name in ("accel", "tach", "current", "strain_bridge", "digital")])
    valid = np.ones(n_samples, dtype=bool)
    for first, count in predicted:
        valid[first:first + count] = False
    expected = expected_counts(np.arange(n_samples), RPM)
    np.testing.assert_array_equal(counts[valid], expected[valid])  # every sample, bit for bit
    assert valid.sum() == n_samples - sum(n for _, n in predicted) > 0.9 * n_samples
