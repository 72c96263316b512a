"""Opt-in checks of a real board running the labrig reference firmware.

Run with ``python -m pytest tests/test_firmware_device.py --port /dev/ttyUSB0`` (or /dev/ttyACM0):
skipped unless ``--port`` is given, as pymeasure does with its device tests. Connect the board as
docs/firmware.md describes; with the inputs open the analog channels float, so the checks here
look at the protocol, the counters, the rate and the value ranges, not at the signals.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np
import pytest

from labrig.drivers.daq import DaqDevice, open_port
from labrig.drivers.sensors import sensors_from_identification
from labrig.session import open_session


@pytest.fixture
def port(request):
    value = request.config.getoption("--port")
    if not value:
        pytest.skip("hardware test: pass --port /dev/ttyUSB0 (the board's serial port) to run it")
    return value


@pytest.fixture
def device(port):
    dev = DaqDevice(open_port(port), url=port)
    yield dev
    dev.stop()
    dev.close()


def test_board_identifies_itself_as_labrig_firmware(device):
    ident = device.identify()
    assert ident["firmware"].startswith("labrig-fw-") and ident["protocol"] == 1
    assert ident["sample_period_ns"] == 244_000
    sensors = sensors_from_identification(ident["channels"])
    assert sorted(sensors) == ["accel", "current", "strain_bridge", "tach"]


def test_board_streams_at_4098_hz_without_gaps(device):
    ident = device.identify()
    bits = ident["channels"][0]["calibration"]["adc"]["bits"]
    first = device.start()
    device.decoder.expect(0, first)
    blocks, gaps = [], []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 5.0:
        res = device.read()
        blocks += res.blocks
        gaps += res.gaps
    elapsed = time.monotonic() - t0
    assert not gaps and device.decoder.frames_corrupt == 0
    assert blocks and blocks[0].first_sample == first
    for a, b in zip(blocks, blocks[1:]):
        assert b.first_sample == a.first_sample + len(a.samples)
    samples = np.concatenate([b.samples for b in blocks])
    assert samples.shape[1] == 5
    assert samples[:, :4].max() < 2**bits  # analog counts within the ADC's range
    rate = len(samples) / elapsed
    assert 0.9 * 4098 < rate < 1.1 * 4098


def test_labrig_acquire_records_the_board(port, tmp_path):
    out = tmp_path / "board.h5"
    res = subprocess.run([sys.executable, "-m", "labrig", "acquire", "--port", port, "--duration", "10",
                          "--output", str(out)], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "MPLBACKEND": "Agg"})
    assert res.returncode == 0, res.stdout + res.stderr
    with open_session(out) as s:
        assert s.n_samples >= 40_980 and len(s.gaps) == 0
