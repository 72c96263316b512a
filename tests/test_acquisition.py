"""Acquisition end to end: sim://, a real pty from a simulator subprocess, loop://, faults, stops."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import serial

import labrig.drivers  # noqa: F401  (registers sim://)
from labrig.acquisition import Acquisition, acquire
from labrig.drivers import protocol
from labrig.drivers.daq import DaqDevice, open_port
from labrig.drivers.simulator import RigSignals, SimConfig, SimulatedDaq
from labrig.errors import DeviceError, DisconnectedError, UsageError
from labrig.session import open_session
from labrig.rig import Conditions

PY = sys.executable


def _recorded_counts(path: Path) -> np.ndarray:
    with open_session(path) as s:
        raw = s.read(raw=True)
        return np.column_stack([raw[name] for name in ("accel", "tach", "current", "strain_bridge", "digital")])


def test_sim_url_opens_through_pyserial():
    port = serial.serial_for_url("sim://rig?speed=415&clearance=0.5&coupler=steel-2mm&seed=3&rate=max", timeout=0.05)
    dev = DaqDevice(port, url="sim://")
    ident = dev.identify()
    assert ident["simulation"]["speed"] == 415.0
    assert [c["name"] for c in ident["channels"]] == ["accel", "tach", "current", "strain_bridge", "digital"]
    port.close()


def test_acquire_sim_max_rate_equals_what_the_simulator_sent(tmp_path):
    out = tmp_path / "s.h5"
    result = acquire(simulate=True, n_samples=8192, output=out, rate="max", speed_rpm=277, clearance_mm=1.0)
    assert result.status == "complete" and result.n_samples == 8192 and result.gaps == []
    expected = RigSignals(SimConfig(conditions=Conditions(speed_rpm=277, clearance_mm=1.0), seed=1)).counts(0, 8192)
    np.testing.assert_array_equal(_recorded_counts(out), expected)
    with open_session(out) as s:
        info = s.info()
        assert info["simulated"] is True and info["status"] == "complete"
        assert info["conditions"] == {"speed_rpm": 277, "clearance_mm": 1.0, "coupler": "steel-5mm"}
        assert s.sample_period_ns == 244_000
        truth = s.truth
        assert truth is not None and truth["impact_t_s"].size > 0
        # crank index events are the rising edges of the digital channel
        digital = s.read(["digital"], raw=True)["digital"].astype(int)
        edges = np.flatnonzero(np.diff(np.concatenate(([0], digital))) == 1)
        np.testing.assert_array_equal(s.events("crank_index"), edges)
        assert len(edges) >= 3  # 2 s at 277 rpm → 9 revolutions


def test_ground_truth_built_while_recording_equals_truth_built_at_close(tmp_path):
    # per-sample truth is computed in the background during the recording, for the requested length
    out = tmp_path / "t.h5"
    acquire(simulate=True, n_samples=6000, output=out, rate="max", speed_rpm=415, clearance_mm=0.5)
    signals = RigSignals(SimConfig(conditions=Conditions(speed_rpm=415, clearance_mm=0.5), seed=1))
    arrays, attrs = signals.truth(6000)
    with open_session(out) as s:
        stored = s.truth
        assert set(stored) >= set(arrays)
        for name, values in arrays.items():
            np.testing.assert_array_equal(stored[name], values, err_msg=name)
    # arrays made beforehand for more samples are cut to length; too short ones are not used
    longer = signals.sample_truth(9000)
    shorter = {k: v[:100] for k, v in longer.items()}
    for given in (longer, shorter):
        again, again_attrs = signals.truth(6000, sample_truth=given)
        assert again_attrs["per_sample_truth_samples"] == 6000
        for name, values in arrays.items():
            np.testing.assert_array_equal(again[name], values, err_msg=name)


def test_acquire_real_time_paces_at_the_sample_clock(tmp_path):
    t0 = time.monotonic()
    result = acquire(simulate=True, duration_s=0.5, output=tmp_path / "rt.h5")
    elapsed = time.monotonic() - t0
    assert result.n_samples == round(0.5 / 0.000244)
    assert elapsed >= 0.45, "real-time simulator must not deliver faster than the sample clock"


def test_acquisition_through_a_real_pty(tmp_path):
    proc = subprocess.Popen([PY, "-m", "labrig", "simulate-device", "--speed", "415", "--clearance", "0.5", "--seed", "4"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        tty = proc.stdout.readline().strip()
        assert tty.startswith("/dev/"), proc.stderr.read()
        result = acquire(tty, n_samples=2048, output=tmp_path / "pty.h5", speed_rpm=415, clearance_mm=0.5)
        assert result.status == "complete" and result.gaps == []
        expected = RigSignals(SimConfig(conditions=Conditions(speed_rpm=415, clearance_mm=0.5), seed=4)).counts(0, 2048)
        np.testing.assert_array_equal(_recorded_counts(tmp_path / "pty.h5"), expected)
    finally:
        proc.kill()
        proc.wait()


def test_acquisition_through_loop_url_free_running_device(tmp_path):
    """loop:// carries pre-encoded frames from a writer thread to a free-running (passive) DAQ."""
    sim = RigSignals(SimConfig(seed=9))
    counts = sim.counts(0, 4096)
    port = open_port("loop://", timeout=0.02)
    ident = sim.identification()
    dev = DaqDevice(port, url="loop://", identification=ident)

    def feed():
        data = protocol.encode_data_frames(0, 0, counts, 32)
        for i in range(0, len(data), 2048):
            port.write(data[i:i + 2048])

    t = threading.Thread(target=feed, daemon=True)
    t.start()
    result = Acquisition(dev, tmp_path / "loop.h5", n_samples=4096, handle_signals=False).run()
    t.join(5)
    assert result.status == "complete"
    np.testing.assert_array_equal(_recorded_counts(tmp_path / "loop.h5"), counts)


def test_corrupted_link_loses_only_whole_frames_and_says_so(tmp_path):
    out = tmp_path / "bad.h5"
    result = acquire(simulate=True, n_samples=16384, output=out, rate="max", sim_options={"corrupt": 2e-4, "drop": 1e-4})
    assert result.corrupt_frames > 0 and result.gaps, "faults were injected: gaps must be recorded"
    expected = RigSignals(SimConfig(seed=1)).counts(0, 16384)
    got = _recorded_counts(out)
    valid = np.ones(len(got), dtype=bool)
    for first, count in result.gaps:
        valid[first:first + count] = False
    np.testing.assert_array_equal(got[valid], expected[valid])  # never a corrupt sample
    assert (~valid).sum() < 0.2 * len(got)
    with open_session(out) as s:
        np.testing.assert_array_equal(s.gaps, np.array(result.gaps).reshape(-1, 2))


def test_stall_becomes_a_gap_of_the_right_size(tmp_path):
    result = acquire(simulate=True, n_samples=8192, output=tmp_path / "st.h5", rate="max",
                     sim_options={"stall_after": 0.5, "stall": 0.25, "frame": 32})
    assert len(result.gaps) == 1
    first, count = result.gaps[0]
    assert abs(first * 0.000244 - 0.5) < 32 * 0.000244
    assert abs(count * 0.000244 - 0.25) < 2 * 32 * 0.000244


def test_unplugged_pty_stops_within_a_second_and_keeps_the_data(tmp_path):
    proc = subprocess.Popen([PY, "-m", "labrig", "simulate-device", "--url", "sim://rig?disconnect_after=1.0&seed=2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out = tmp_path / "unplug.h5"
    unplugged_at: list[float] = []
    try:
        tty = proc.stdout.readline().strip()

        def watch() -> None:  # the simulator prints "disconnected" the moment it closes the pty
            if proc.stdout.readline().strip() == "disconnected":
                unplugged_at.append(time.monotonic())

        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
        with pytest.raises(DisconnectedError) as err:
            acquire(tty, duration_s=10.0, output=out)
        raised_at = time.monotonic()
        assert "closed" in str(err.value) and str(out) in str(err.value)
        watcher.join(5)
    finally:
        proc.kill()
        proc.wait()
    assert unplugged_at, "the simulator did not report its disconnect"
    print(f"stopped {raised_at - unplugged_at[0]:.3f} s after the unplug")
    assert raised_at - unplugged_at[0] < 1.0, "acquisition must stop within 1 s of the unplug"
    with open_session(out) as s:
        assert s.status == "interrupted"
        assert abs(s.n_samples * 0.000244 - 1.0) < 32 * 0.000244  # everything the device sent before the unplug
        expected = RigSignals(SimConfig(seed=2)).counts(0, s.n_samples)
        np.testing.assert_array_equal(s.read(["accel"], raw=True)["accel"], expected[:, 0])


def test_wrong_port_is_a_clear_device_error():
    with pytest.raises(DeviceError, match="cannot open port '/dev/does-not-exist'"):
        open_port("/dev/does-not-exist")


def test_bad_simulator_option_is_a_usage_error():
    with pytest.raises(UsageError, match="unknown simulator option 'sped'"):
        SimConfig.from_url("sim://rig?sped=3")
    with pytest.raises(UsageError, match="unknown coupler"):
        SimConfig.from_url("sim://rig?coupler=wood-9mm")


def test_silent_device_times_out_with_a_message():
    port = open_port("loop://", timeout=0.01)
    dev = DaqDevice(port, url="loop://", reply_timeout_s=0.2)
    with pytest.raises(DeviceError, match="no reply to 'identify'"):
        dev.identify()


def test_rate_max_device_thread_stays_a_bounded_distance_ahead(monkeypatch):
    """At rate=max the simulated device runs in its own thread; unread, it stops AHEAD_BYTES ahead."""
    from labrig.drivers import protocol_sim

    monkeypatch.setattr(protocol_sim.Serial, "AHEAD_BYTES", 200_000)
    port = serial.serial_for_url("sim://rig?seed=4&rate=max", timeout=0.5)
    dev = DaqDevice(port, url="sim://")
    dev.identify()
    dev.start()
    time.sleep(0.3)  # the device could make hundreds of MB in this time
    waiting = port.in_waiting
    batch = len(protocol.encode_data_frames(0, 0, np.zeros((64 * 32, 5), np.uint16), 32)) * 2
    assert 200_000 <= waiting <= 200_000 + batch
    decoder = protocol.StreamDecoder()
    blocks = decoder.feed(port.read(waiting)).blocks
    port.close()
    got = np.concatenate([b.samples for b in blocks])
    start = blocks[0].first_sample  # frames that came with the start reply were taken by the driver
    np.testing.assert_array_equal(got, RigSignals(SimConfig(seed=4)).counts(start, len(got)))
    assert decoder.samples_lost == 0 and decoder.frames_corrupt == 0


def test_rate_max_device_takes_a_command_before_its_next_batch():
    """A command written while the device thread streams flat out is answered after at most a
    batch or two of frames, not after the device has filled its whole buffer again."""
    from labrig.drivers import protocol_sim

    port = serial.serial_for_url("sim://rig?seed=4&rate=max", timeout=0.5)
    dev = DaqDevice(port, url="sim://")
    dev.identify()
    dev.start()
    deadline = time.monotonic() + 10
    drained = 0
    while drained < 4 * protocol_sim.Serial.AHEAD_BYTES and time.monotonic() < deadline:
        drained += len(port.read(max(port.in_waiting, 1)))  # keep the device thread busy producing
    port.read(port.in_waiting)
    port.write(protocol.encode_message(protocol.COMMAND, 0, 77, {"cmd": "stop"}))
    decoder, before = protocol.StreamDecoder(), 0
    while time.monotonic() < deadline:
        data = port.read(max(port.in_waiting, 1))
        result = decoder.feed(data)
        if any(m.kind == protocol.REPLY and m.seq == 77 for m in result.messages):
            break
        before += len(data)
    port.close()
    assert time.monotonic() < deadline, "no reply to stop"
    batch = len(protocol.encode_data_frames(0, 0, np.zeros((64 * 32, 5), np.uint16), 32))
    assert before <= 8 * batch < protocol_sim.Serial.AHEAD_BYTES // 10


@pytest.mark.parametrize("first, n, spf", [(0, 2048, 32), (12_345, 100, 32), (7, 1, 32), (1000, 95, 7)])
def test_simulator_frames_in_one_compiled_call_equal_counts_then_encoder(first, n, spf):
    # if this fails after editing drivers/_cobskernel.py, delete drivers/__pycache__/_simkernel.* (numba's
    # cache does not see changes to compiled functions of other files)
    signals = RigSignals(SimConfig(conditions=Conditions(speed_rpm=415, clearance_mm=0.5), seed=9))
    counter = protocol.COUNTER_MODULUS - 40 + first  # across the counter wrap
    expected = protocol.encode_data_frames(3, counter, signals.counts(first, n), spf)
    assert signals.encoded_frames(first, n, 3, counter, spf) == expected

    class Quiet(RigSignals):  # a subclass with counts of its own is encoded from those
        def counts(self, first, n):
            return np.zeros_like(super().counts(first, n))

    quiet = Quiet(SimConfig(seed=9))
    assert quiet.encoded_frames(first, n, 3, counter, spf) == protocol.encode_data_frames(3, counter, np.zeros((n, 5), np.uint16), spf)


def test_simulator_is_deterministic_per_sample_index():
    sig = RigSignals(SimConfig(seed=5))
    whole = sig.counts(0, 10000)
    parts = np.concatenate([sig.counts(0, 3001), sig.counts(3001, 4095), sig.counts(7096, 2904)])
    np.testing.assert_array_equal(whole, parts)
    other = RigSignals(SimConfig(seed=6)).counts(0, 10000)
    assert not np.array_equal(whole[:, 0], other[:, 0])


def test_simulator_noise_is_white_gaussian_with_the_stated_rms():
    n = 400_000
    # realism off: its ADC noise and hum would add to the sensor noise this test measures
    noisy, clean = RigSignals(SimConfig(seed=9, realism=False)), RigSignals(SimConfig(seed=9, noise=False, realism=False))
    raw_noisy, raw_clean = noisy.counts(0, n), clean.counts(0, n)
    resid = np.column_stack([s.to_physical(raw_noisy[:, j]) - s.to_physical(raw_clean[:, j])
                             for j, s in enumerate(noisy.sensors)])
    for j, s in enumerate(noisy.sensors):
        rms = RigSignals.NOISE[s.channel]
        # quantisation adds lsb²/6 (difference of two roundings) to the variance
        expected = np.sqrt(rms**2 + s.scale**2 / 6)
        assert resid[:, j].std() == pytest.approx(expected, rel=0.01), s.channel
    z = resid[:, 0] / resid[:, 0].std()  # accelerometer: noise much larger than one count
    assert np.mean(z**4) == pytest.approx(3.0, abs=0.06)  # Gaussian kurtosis
    assert np.mean(np.abs(z) > 3) == pytest.approx(0.0027, rel=0.15)
    for lag in (1, 2, 16, 4096):
        assert abs(np.corrcoef(z[:-lag], z[lag:])[0, 1]) < 0.01, lag
    cross = np.corrcoef(resid[:, [0, 2, 3]].T)  # tach noise (0.4 rpm) is below a count: skip it
    assert np.abs(cross - np.eye(3)).max() < 0.01


@pytest.mark.parametrize("speed", [60.0, 277.0, 554.0])
def test_simulator_time_table_matches_the_model_cycle(speed):
    """Sample values looked up in the per-revolution time table == the model cycle interpolated directly."""
    # realism off: the drive's speed fluctuation and the impact spread move the samples off the one-revolution table
    sig = RigSignals(SimConfig(conditions=Conditions(speed_rpm=speed, clearance_mm=1.0), realism=False))
    n = int(3 * sig.revolution_period_s / 244e-6)
    phys = sig.physical(12_345, n)
    theta, t_table, period = sig._angle_table
    t = np.arange(12_345, 12_345 + n) * 244e-6
    phase = np.interp(np.mod(t, period), t_table, theta)
    np.testing.assert_allclose(np.mod(phys["crank_angle_rad"], 2 * np.pi), phase, atol=1e-6)
    grid, tables = sig.cycle.crank_angle_rad, sig._cycle_tables
    direct = np.interp(phase, grid, tables["accel"] + tables["impact"], period=2 * np.pi)
    peak = np.abs(direct).max()
    assert np.abs(phys["accel"] - direct).max() < 2e-3 * peak  # measured 5e-4
    assert np.sqrt(np.mean((phys["accel"] - direct) ** 2)) < 1e-4 * peak  # measured 2e-5
    strain = np.interp(phase, grid, tables["strain"], period=2 * np.pi)
    np.testing.assert_allclose(phys["strain_microstrain"], strain, atol=2e-3 * np.abs(strain).max())


def test_simulated_device_speaks_the_protocol_with_an_injected_clock():
    now = [0.0]
    dev = SimulatedDaq(SimConfig(frame=32), clock=lambda: now[0])
    dec = protocol.StreamDecoder()
    dev.receive(protocol.encode_message(protocol.COMMAND, 0, 7, {"cmd": "start"}))
    first = dec.feed(dev.produce())
    assert first.messages[0].seq == 7 and first.messages[0].body["ok"]
    now[0] = 0.1  # 0.1 s → 409 samples due → 12 whole frames
    got = dec.feed(dev.produce())
    assert sum(len(b.samples) for b in got.blocks) == 409 // 32 * 32


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT,  # SIGHUP and SIGQUIT take the same path: slow
                                 pytest.param(signal.SIGHUP, marks=pytest.mark.slow),
                                 pytest.param(signal.SIGQUIT, marks=pytest.mark.slow)])
def test_signal_stop_leaves_a_closed_session(tmp_path, sig):
    out = tmp_path / "sig.h5"
    proc = subprocess.Popen([PY, "-m", "labrig", "acquire", "--simulate", "--duration", "30", "--output", str(out), "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and not Path(str(out) + ".journal").exists():
        time.sleep(0.05)
    time.sleep(0.7)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=20)
    assert proc.returncode != 0
    with open_session(out) as s:
        assert s.status == "interrupted", err
        assert sig.name in s.status_reason
        assert s.n_samples > 0.3 / 0.000244
        expected = RigSignals(SimConfig(seed=1)).counts(0, s.n_samples)
        np.testing.assert_array_equal(s.read(["accel"], raw=True)["accel"], expected[:, 0])
    assert not Path(str(out) + ".lock").exists() and not Path(str(out) + ".journal").exists()


def test_disk_full_during_acquisition_is_one_error_and_keeps_the_data(tiny_fs):
    """A real 4 MiB file system fills up mid-run: one clear line, exit 1, everything before recoverable."""
    out = tiny_fs / "full.h5"
    (tiny_fs / "ballast.bin").write_bytes(b"\0" * (2 << 20))  # 2 MiB to free afterwards
    proc = subprocess.run([PY, "-m", "labrig", "acquire", "--simulate", "--fast", "--duration", "600",
                           "--output", str(out), "--no-progress"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    lines = [l for l in proc.stderr.splitlines() if l.strip() and "HealthWarning" not in l and "warn_health" not in l]
    assert len(lines) == 1 and "disk full" in lines[0] and "labrig recover" in lines[0], proc.stderr
    (tiny_fs / "ballast.bin").unlink()  # make room, as the message says, then recover
    from labrig.session import recover

    with open_session(out) as s:
        n_direct = s.n_samples
    summary = recover(out)
    with open_session(out) as s:
        assert s.n_samples >= n_direct and s.n_samples > 4098
        expected = RigSignals(SimConfig(seed=1)).counts(0, s.n_samples)
        np.testing.assert_array_equal(s.read(["accel"], raw=True)["accel"], expected[:, 0])
        assert summary["n_samples"] == s.n_samples


def test_overrun_is_recorded_as_a_gap_never_silent(tmp_path):
    """A writer that cannot keep up (one-block queue, max-rate device): dropped blocks become gaps with a reason."""
    out = tmp_path / "overrun.h5"
    url = SimConfig(rate="max", seed=3).to_url()
    dev = DaqDevice(open_port(url), url=url)
    # a writer thread held up (here by a slow progress consumer, as by a slow disk) while the device streams
    acq = Acquisition(dev, out, n_samples=1_500_000, handle_signals=False, queue_blocks=1,
                      progress=lambda p: time.sleep(0.3))
    result = acq.run()
    assert result.overrun_samples > 0, "a one-block queue at max rate must overrun"
    assert result.gaps, "overrun must show up as gaps"
    with open_session(out) as s:
        reasons = list(s.gap_reasons)
        assert any("overrun" in r for r in reasons), reasons
        lost = int(s.gaps[:, 1].sum())
        # every sample is either recorded exactly or inside a gap
        expected = RigSignals(SimConfig(seed=3)).counts(0, s.n_samples)
        valid = np.ones(s.n_samples, dtype=bool)
        for first, count in s.gaps:
            valid[first:first + count] = False
        np.testing.assert_array_equal(s.read(["accel"], raw=True)["accel"][valid], expected[valid, 0])
    assert lost >= result.overrun_samples


def test_two_streams_share_one_sample_index(tmp_path):
    """Two DAQs (here two simulated rigs with different seeds) land on one sample clock, side by side."""
    urls = [SimConfig(rate="max", seed=11).to_url(), SimConfig(rate="max", seed=12, frame=50).to_url()]
    devices = [DaqDevice(open_port(u), url=u) for u in urls]
    out = tmp_path / "two.h5"
    result = Acquisition(devices, out, n_samples=6000, handle_signals=False).run()
    assert result.status == "complete" and result.n_samples == 6000 and result.gaps == []
    with open_session(out) as s:
        assert list(s.channels)[:5] == ["accel", "tach", "current", "strain_bridge", "digital"]
        assert "s2_accel" in s.channels and s.channels["s2_accel"].physical_name == "s2_accel_m_s2"
        raw = s.read(raw=True)
        np.testing.assert_array_equal(raw["accel"], RigSignals(SimConfig(seed=11)).counts(0, 6000)[:, 0])
        np.testing.assert_array_equal(raw["s2_accel"], RigSignals(SimConfig(seed=12)).counts(0, 6000)[:, 0])
        assert s.transport_urls == urls
    for d in devices:
        d.close()


def test_health_check_runs_at_real_time_pace_too(tmp_path):
    """At real time a read brings ~800 samples; the start-up check still sees its 1024 and refuses a dead input."""
    from conftest import dead_accelerometer_device

    device = dead_accelerometer_device("sim://rig?seed=1&rate=real")
    try:
        with pytest.raises(DeviceError, match="accel"):
            Acquisition(device, tmp_path / "dead.h5", n_samples=3 * 4098, handle_signals=False).run()
    finally:
        device.close()
    with open_session(tmp_path / "dead.h5") as s:
        assert s.status == "failed" and s.n_samples < 2 * 1024


@pytest.mark.slow  # compiles every kernel from an empty numba cache (~30 s)
def test_a_cold_numba_cache_never_delays_the_start_reply(tmp_path):
    """With an empty numba cache the simulated device compiles its per-sample kernel while preparing (at
    identify), not while producing its first frames: at rate=max those once held the 'start' reply past the
    driver's 2 s timeout ("no reply to 'start' within 2 s")."""
    code = ("from labrig.acquisition import acquire; import sys; "
            "r = acquire('sim://rig?rate=max', duration_s=0.5, output=sys.argv[1], handle_signals=False); "
            "print(r.n_samples)")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    res = subprocess.run([PY, "-c", code, str(tmp_path / "cold.h5")], capture_output=True, text=True, env=env,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    assert int(res.stdout.split()[-1]) == round(0.5 / 0.000244)
