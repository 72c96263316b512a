"""Acquisition against misbehaving devices (issue 9): a config's ports, a silent or garbage-sending
device (watchdog), counter resets and jumps, a start reply that disagrees with the first frame,
frames of the wrong width, a slow device, an exception anywhere, corrupt-frame accounting (the stop
signals: tests/test_acquisition.py::test_signal_stop_leaves_a_closed_session). The devices are tests/fakedevice.py on real ptys; sessions are real HDF5 files."""
from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from fakedevice import FakeDevice, pattern, true_index
from labrig.acquisition import Acquisition, acquire
from labrig.drivers.daq import DaqDevice, open_port
from labrig.drivers.simulator import RigSignals, SimConfig
from labrig.errors import DeviceError
from labrig.session import open_session

PY = sys.executable
FS = 1 / 0.000244
CHANNELS = ("accel", "tach", "current", "strain_bridge", "digital")


def _raw(path: Path) -> tuple[np.ndarray, np.ndarray, list[str], str, str]:
    """(raw counts (n, 5), gaps (k, 2), gap reasons, status, status reason) of a session."""
    with open_session(path) as s:
        raw = s.read(raw=True)
        return (np.column_stack([raw[c] for c in CHANNELS]), s.gaps, list(s.gap_reasons), s.status, s.status_reason)


def _acquire_within(timeout_s: float, **kw):
    """acquire(**kw) in a thread; fails the test (instead of hanging it) if it does not end in time."""
    box: dict = {}

    def run() -> None:
        try:
            box["result"] = acquire(handle_signals=False, **kw)
        except BaseException as exc:  # noqa: BLE001 - handed to the test
            box["error"] = exc

    t0 = time.monotonic()
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(timeout_s)
    assert not thread.is_alive(), f"acquisition still running after {timeout_s} s"
    return box.get("result"), box.get("error"), time.monotonic() - t0


# --- 1: a config's [[streams]] ------------------------------------------------------------------
def _rig_toml(tmp_path: Path, url: str) -> Path:
    cfg = tmp_path / "rig.toml"
    cfg.write_text(f'[[streams]]\nurl = "{url}"\n\n[session]\noutput_dir = "{tmp_path / "sessions"}"\n')
    return cfg


def test_config_streams_are_recorded_by_the_cli(tmp_path):
    with FakeDevice() as dev:
        proc = subprocess.run([PY, "-m", "labrig", "acquire", "--config", str(_rig_toml(tmp_path, dev.path)),
                               "--samples", "2048", "--no-progress"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    (session,) = (tmp_path / "sessions").glob("*.h5")
    with open_session(session) as s:
        assert s.transport_urls == [dev.path] and not s.info()["simulated"]
    raw, gaps, _, status, _ = _raw(session)
    assert status == "complete" and gaps.size == 0
    np.testing.assert_array_equal(raw, pattern(np.arange(2048)))


def test_config_naming_a_missing_port_fails_in_one_line_and_records_nothing(tmp_path):
    proc = subprocess.run([PY, "-m", "labrig", "acquire", "--config", str(_rig_toml(tmp_path, "/dev/ttyNOPE0")),
                           "--duration", "1", "--no-progress"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "/dev/ttyNOPE0" in lines[0] and "Traceback" not in proc.stderr, proc.stderr
    assert not list(tmp_path.rglob("*.h5")), "nothing may be recorded, least of all the simulator"


# --- 2: the watchdog ----------------------------------------------------------------------------
@pytest.mark.parametrize("fault", ["silent_after", "garbage_after"])
def test_a_device_that_stops_sending_valid_data_ends_the_recording(tmp_path, fault):
    out = tmp_path / "stalled.h5"
    with FakeDevice(**{fault: 64}) as dev:
        result, error, elapsed = _acquire_within(20, port=dev.path, duration_s=30, output=out, watchdog_s=1.0)
    assert result is None and isinstance(error, DeviceError), error
    message = str(error)
    assert "\n" not in message and dev.path in message and "1 s" in message and str(out) in message
    print(f"{fault}: ended {elapsed:.2f} s after start: {message}")
    raw, gaps, _, status, reason = _raw(out)
    assert status == "interrupted" and dev.path in reason
    np.testing.assert_array_equal(raw, pattern(np.arange(64 * 32)))  # everything it sent, nothing else
    assert gaps.size == 0


def test_the_cli_watchdog_is_an_option_and_one_line(tmp_path):
    out = tmp_path / "cli-stalled.h5"
    with FakeDevice(silent_after=16) as dev:
        proc = subprocess.run([PY, "-m", "labrig", "acquire", "--port", dev.path, "--duration", "60", "--watchdog", "0.5",
                               "--output", str(out), "--no-progress"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and dev.path in lines[0] and "no data for 0.5 s" in lines[0], proc.stderr
    raw, _, _, status, _ = _raw(out)
    assert status == "interrupted" and len(raw) == 16 * 32


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf"])
def test_a_bad_watchdog_is_a_usage_error(tmp_path, value):
    proc = subprocess.run([PY, "-m", "labrig", "acquire", "--simulate", "--watchdog", value, "--output",
                           str(tmp_path / "w.h5"), "--no-progress"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "watchdog" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert not (tmp_path / "w.h5").exists()


def test_a_slow_device_is_recorded_exactly_and_not_taken_for_a_silent_one(tmp_path):
    out = tmp_path / "slow.h5"
    with FakeDevice(speed=0.25, frame=64) as dev:  # a quarter of the rig's rate: a frame every 62 ms
        result, error, _ = _acquire_within(30, port=dev.path, n_samples=2048, output=out, watchdog_s=0.5)
    assert error is None and result.status == "complete"
    assert 0.15 * FS < result.achieved_rate_hz < 0.35 * FS, result.achieved_rate_hz
    raw, gaps, _, _, _ = _raw(out)
    assert gaps.size == 0
    np.testing.assert_array_equal(raw, pattern(np.arange(2048)))


def test_a_backlog_larger_than_the_port_holds_is_drained_at_once():
    """A device 0.5 s late has 2049 samples (21 kB) to send, more than a pty holds (~12 kB). Read once per 0.25 s
    batch, the port let through about what the stream itself sends per batch (11 kB): the backlog took seconds
    to drain, under CI load longer than a 2.5 s recording (whose rate then read 5100 samples/s). The batch now
    keeps emptying the port: after 0.6 s the host has what the clock took, less a few dozen samples."""
    with FakeDevice(late_start_s=0.5, frame=32) as fake:
        dev = DaqDevice(open_port(fake.path), url=fake.path)
        dev.identify()
        dev.start()
        t_start = time.monotonic()
        received, lag = 0, []
        while time.monotonic() - t_start < 1.5:
            blocks = dev.read().blocks
            received += sum(len(b.samples) for b in blocks)
            if blocks and time.monotonic() - t_start > 0.6:
                lag.append((time.monotonic() - t_start) * FS - received)
        dev.stop()
    assert max(lag) < 150, lag  # samples taken but not yet received: now 8-42; the once-per-batch read 344-2591


# --- 3: counter discontinuities -----------------------------------------------------------------
def _check_discontinuity(out: Path, result, boundary: int, max_error_s: float = 0.25) -> int:
    """The session around a counter discontinuity before session index ``boundary``: the samples before it
    exact, one gap there with its reason, every received sample recorded once, after it in order, placed
    by the host clock to within ``max_error_s``; returns the misplacement of the samples after it (samples)."""
    raw, gaps, reasons, status, _ = _raw(out)
    assert gaps.shape[0] == 1 and gaps[0, 0] == boundary, gaps
    assert "counter discontinuity" in reasons[0], reasons
    assert any("gap" in w and "counter" in w for w in result.warnings), result.warnings
    k = true_index(raw)
    np.testing.assert_array_equal(k[:boundary], np.arange(boundary))  # before: exact
    after = k[boundary + gaps[0, 1]:]
    np.testing.assert_array_equal(np.diff(after), 1)  # after: the device's own spacing, none dropped
    assert after[0] == boundary  # ... none dropped at the boundary either (the device lost no time there)
    shift = boundary + int(gaps[0, 1]) - int(after[0])  # how late they are placed (here no time passed)
    assert 1 <= shift <= max_error_s * FS, shift
    assert status == "complete"
    return shift


@pytest.mark.parametrize("jump_to", [0, 3000], ids=["reset-to-0", "back-by-1096"])
def test_a_counter_going_back_is_a_discontinuity_on_record_nothing_shifted(tmp_path, jump_to):
    out = tmp_path / "reset.h5"
    with FakeDevice(jump_after=128, jump_to=jump_to) as dev:  # after 4096 samples (1 s)
        result, error, _ = _acquire_within(30, port=dev.path, n_samples=3 * 4096, output=out)
    assert error is None, error
    shift = _check_discontinuity(out, result, 4096)
    print(f"jump to {jump_to}: samples after it placed {shift} samples ({shift / FS * 1e3:.1f} ms) late")


def test_a_counter_jumping_far_forward_is_a_discontinuity_not_a_huge_gap(tmp_path):
    out = tmp_path / "forward.h5"
    with FakeDevice(jump_after=64, jump_to=64 * 32 + 10**9) as dev:
        result, error, _ = _acquire_within(30, port=dev.path, n_samples=2 * 4096, output=out, watchdog_s=2.0)
    assert error is None, error
    _check_discontinuity(out, result, 64 * 32)


@pytest.mark.parametrize("reply,first", [(0, 100_000), (5000, 0)], ids=["reply-behind", "reply-ahead"])
def test_a_start_reply_disagreeing_with_the_first_frame_is_on_record(tmp_path, reply, first):
    out = tmp_path / "start.h5"
    with FakeDevice(start_reply=reply, first_counter=first) as dev:
        result, error, _ = _acquire_within(30, port=dev.path, n_samples=4096, output=out)
    assert error is None, error
    raw, gaps, reasons, status, _ = _raw(out)
    assert gaps.shape[0] == 1 and gaps[0, 0] == 0 and gaps[0, 1] <= 0.25 * FS, gaps
    assert "start reply" in reasons[0] and "counter discontinuity" in reasons[0]
    assert any("start reply" in w for w in result.warnings)
    np.testing.assert_array_equal(true_index(raw[gaps[0, 1]:]), np.arange(4096 - gaps[0, 1]))
    assert status == "complete"


def test_a_few_frames_lost_before_the_first_one_stay_an_exact_gap(tmp_path):
    out = tmp_path / "lost-first.h5"
    with FakeDevice(start_reply=0, first_counter=96) as dev:  # the device lost its first three frames
        result, error, _ = _acquire_within(30, port=dev.path, n_samples=2048, output=out)
    assert error is None and not any("counter" in w or "start reply" in w for w in result.warnings), result.warnings
    raw, gaps, reasons, _, _ = _raw(out)
    np.testing.assert_array_equal(gaps, [[0, 96]])
    assert "lost on the link" in reasons[0]
    np.testing.assert_array_equal(raw[96:], pattern(np.arange(2048 - 96)))


# --- 6: wrong channel count, any exception ------------------------------------------------------
@pytest.mark.parametrize("channels", [4, 6])
def test_frames_of_another_width_than_identified_are_one_line_and_a_closed_session(tmp_path, channels):
    out = tmp_path / "width.h5"
    with FakeDevice(channels_sent=channels) as dev:
        proc = subprocess.run([PY, "-m", "labrig", "acquire", "--port", dev.path, "--duration", "2",
                               "--output", str(out), "--no-progress"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and f"identified 5 channels but sends frames of {channels}" in lines[0], proc.stderr
    assert "internal error" not in proc.stderr
    _, _, _, status, reason = _raw(out)
    assert status == "failed" and "frames of" in reason


def test_any_exception_closes_the_session_failed_with_its_data_and_is_raised(tmp_path):
    out = tmp_path / "bug.h5"
    url = SimConfig(rate="max", seed=6).to_url()
    dev = DaqDevice(open_port(url), url=url)
    seen: list[int] = []

    def buggy_progress(p) -> None:
        seen.append(p.n_samples)
        if p.n_samples > 0:
            raise ZeroDivisionError("a bug in a progress callback")

    try:
        with pytest.raises(ZeroDivisionError, match="a bug"):
            Acquisition(dev, out, n_samples=10**7, progress=buggy_progress, handle_signals=False).run()
    finally:
        dev.close()
    assert not Path(str(out) + ".lock").exists() and not Path(str(out) + ".journal").exists()
    with open_session(out) as s:
        assert s.status == "failed" and "ZeroDivisionError" in s.status_reason
        assert s.n_samples >= seen[-1] > 0
        np.testing.assert_array_equal(s.read(["accel"], raw=True)["accel"],
                                      RigSignals(SimConfig(seed=6)).counts(0, s.n_samples)[:, 0])


# --- 7: corrupt frames counted once, inside the session --------------------------------------------
@pytest.mark.parametrize("rate,n", [("max", 200_000), ("real", 8192)])
def test_corrupt_frames_match_the_frames_lost(tmp_path, rate, n):
    result = acquire(simulate=True, n_samples=n, output=tmp_path / f"c-{rate}.h5", rate=rate,
                     sim_options={"corrupt": 1e-3}, handle_signals=False)
    lost_frames = (sum(c for _, c in result.gaps) - result.overrun_samples) / 32  # lost on the link
    print(f"rate={rate}: {result.corrupt_frames} corrupt frames, {lost_frames:g} frames lost on the link")
    # a bit flip loses one frame; now and then it makes a 0x00 (one frame, two corrupt pieces: about 2 %
    # here, counts near 32768 have a 0x80 byte) or hits a delimiter (two frames, one corrupt piece)
    assert lost_frames > 20
    assert abs(result.corrupt_frames - lost_frames) <= 0.05 * lost_frames + 2
