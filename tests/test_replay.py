"""Replay of recorded sessions: replay:// in process, a pty served by a subprocess, gaps, bad files.

Real files, real ptys, real subprocesses; the recorded sessions come from the real acquisition chain.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest

import labrig.replay  # noqa: F401  (registers replay://)
from labrig.acquisition import acquire
from labrig.drivers import protocol
from labrig.drivers.daq import DaqDevice, open_port
from labrig.drivers.sensors import sensors_from_identification
from labrig.drivers.simulator import RigSignals, SimConfig
from labrig.errors import SessionFormatError, UsageError
from labrig.replay import ReplayDaq, ReplaySource, parse_replay_url, replay_to, replay_url
from labrig.session import SessionWriter, open_session

PY = sys.executable
CHANNEL_ATTRS = ("units", "physical_name", "scale_factor", "add_offset", "sensor", "calibration", "raw_dtype")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """A simulated session (415 rpm, 0.5 mm, aluminium coupler: not the defaults) of 3 s."""
    out = tmp_path_factory.mktemp("replay") / "recorded.h5"
    result = acquire(simulate=True, rate="max", n_samples=12_300, output=out, speed_rpm=415, clearance_mm=0.5,
                     coupler="aluminium-4mm", seed=3, operator="R. Player", notes="replay fixture",
                     handle_signals=False)
    assert result.status == "complete" and result.gaps == []
    return out


@pytest.fixture(scope="module")
def gappy(tmp_path_factory) -> Path:
    """A session recorded over a faulty link: real gaps from corrupt and dropped bytes."""
    out = tmp_path_factory.mktemp("replay") / "gappy.h5"
    result = acquire(simulate=True, rate="max", n_samples=16_384, output=out, seed=5, handle_signals=False,
                     sim_options={"corrupt": 2e-4, "drop": 1e-4})
    assert len(result.gaps) >= 3, "the fixture needs a session with several gaps"
    return out


def _raw(path: Path) -> dict[str, np.ndarray]:
    with open_session(path) as s:
        return s.read(raw=True)


def _channel_attrs(path: Path) -> dict[str, dict]:
    with h5py.File(path, "r") as f:
        order = json.loads(f["channels"].attrs["order"])
        return {name: {k: f["channels"][name].attrs[k] for k in CHANNEL_ATTRS} for name in order}


def _assert_same_recording(original: Path, copy: Path, n: int | None = None) -> None:
    a, b = _raw(original), _raw(copy)
    assert list(a) == list(b), "channel order must be kept"
    for name in a:
        np.testing.assert_array_equal(b[name], a[name][:n] if n else a[name], err_msg=name)
    assert _channel_attrs(copy) == _channel_attrs(original)
    with open_session(original) as s, open_session(copy) as c:
        stop = n if n else s.n_samples
        np.testing.assert_array_equal(c.events("crank_index"), s.events("crank_index")[s.events("crank_index") < stop])
        assert c.conditions == s.conditions
        assert c.operator == s.operator and c.notes == s.notes
        assert c.status == "complete"


def test_replay_url_reacquires_an_identical_session(recorded, tmp_path):
    copy = tmp_path / "copy.h5"
    result = replay_to(recorded, copy, rate="max", handle_signals=False)
    assert result.status == "complete" and result.gaps == [] and result.corrupt_frames == 0
    _assert_same_recording(recorded, copy)
    with open_session(recorded) as s, open_session(copy) as c:
        assert c.n_samples == s.n_samples == 12_300
        assert len(c.events("crank_index")) >= 10  # 3 s at 415 rpm: 20 revolutions
        assert c.simulated and c.devices["stream0"]["device"] == "labrig replay"
        assert c.transport_urls == [replay_url(recorded, rate="max")]
        # the simulator URL travelled with the replay: ground truth was recomputed, identical
        assert c.truth is not None
        for key in ("impact_sample", "impact_peak_contact_force_N", "crank_angle_deg"):
            np.testing.assert_array_equal(c.truth[key], s.truth[key])
        assert c.rig == s.rig


def test_identification_rebuilds_the_sensors_and_keeps_the_conditions(recorded):
    with ReplaySource(recorded) as src:
        ident = src.identification()
        with open_session(recorded) as s:
            specs = s.channels
            recorded_ident = s.devices["stream0"]
    assert ident["device"] == "labrig replay" and ident["protocol"] == protocol.PROTOCOL_VERSION
    assert ident["sample_period_ns"] == 244_000 and ident["serial"] == recorded_ident["serial"]
    assert [c["name"] for c in ident["channels"]] == list(specs)
    sensors = sensors_from_identification(ident["channels"])
    for name, sensor in sensors.items():  # the rebuilt sensors give back the recorded calibration
        assert sensor.scale == pytest.approx(specs[name].scale, rel=1e-12)
        assert sensor.offset == pytest.approx(specs[name].offset, rel=1e-12, abs=1e-12)
    assert ident["conditions"] == {"speed_rpm": 415.0, "clearance_mm": 0.5, "coupler": "aluminium-4mm"}
    assert ident["simulation"]["url"] == recorded_ident["simulation"]["url"]
    with ReplaySource(recorded, loop=True) as looped:  # after one pass it is no longer the simulation
        assert "simulation" not in looped.identification() and looped.n_samples is None


def test_replay_through_a_pty_served_by_a_subprocess(recorded, tmp_path):
    n = 6_000  # 1.5 s at real time
    code = textwrap.dedent(f"""
        from labrig.replay import serve_replay_pty
        serve_replay_pty({str(recorded)!r}, rate="real")
    """)
    proc = subprocess.Popen([PY, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        tty = proc.stdout.readline().strip()
        assert tty.startswith("/dev/"), proc.stderr.read()
        copy = tmp_path / "pty.h5"
        result = acquire(tty, n_samples=n, output=copy, speed_rpm=415, clearance_mm=0.5, coupler="aluminium-4mm",
                         operator="R. Player", notes="replay fixture", handle_signals=False)
    finally:
        proc.kill()
        proc.wait()
    assert result.status == "complete" and result.gaps == [], result
    _assert_same_recording(recorded, copy, n)
    with open_session(copy) as c:
        assert c.devices["stream0"]["device"] == "labrig replay" and c.transport_urls == [tty]


def test_gaps_in_the_recording_become_the_same_gaps_in_the_copy(gappy, tmp_path):
    copy = tmp_path / "gappy-copy.h5"
    result = replay_to(gappy, copy, rate="max", handle_signals=False)
    with open_session(gappy) as s, open_session(copy) as c:
        assert s.gaps.shape[0] >= 3
        np.testing.assert_array_equal(c.gaps, s.gaps)
        assert c.n_samples == s.n_samples
        np.testing.assert_array_equal(c.events("crank_index"), s.events("crank_index"))
    assert result.corrupt_frames == 0, "the replay itself sends clean frames"
    a, b = _raw(gappy), _raw(copy)
    for name in a:
        np.testing.assert_array_equal(b[name], a[name], err_msg=name)


@pytest.mark.slow
@pytest.mark.ci_step  # 5-11 s of subprocesses: CI runs it as a step of its own (.ci/run)
def test_gaps_survive_a_pty_served_by_a_subprocess(gappy, tmp_path):
    """Through the pty server too, gap samples are not sent (4 s at real time)."""
    code = f"from labrig.replay import serve_replay_pty; serve_replay_pty({str(gappy)!r}, rate='real')"
    proc = subprocess.Popen([PY, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    with open_session(gappy) as s:
        n, gaps, raw = s.n_samples, s.gaps, s.read(raw=True)
    try:
        tty = proc.stdout.readline().strip()
        assert tty.startswith("/dev/"), proc.stderr.read()
        copy = tmp_path / "gappy-pty.h5"
        acquire(tty, n_samples=n, output=copy, handle_signals=False)
    finally:
        proc.kill()
        proc.wait()
    with open_session(copy) as c:
        np.testing.assert_array_equal(c.gaps, gaps)
        for name, data in c.read(raw=True).items():
            np.testing.assert_array_equal(data, raw[name], err_msg=name)


def _write_session(path: Path, counts: np.ndarray, gaps: list[tuple[int, int]]) -> None:
    """A session written directly (no link): counts with gaps at the given places (gap samples are not appended)."""
    sim = RigSignals(SimConfig(seed=2))
    specs = sim.identification()["channels"]
    from labrig.session import ChannelSpec

    sensors = sensors_from_identification(specs)
    chans = [ChannelSpec(**sensors[c["name"]].describe()) if c["name"] in sensors else
             ChannelSpec(name="digital", physical_name="digital_bits", units="1", scale=1.0, offset=0.0,
                         sensor="DigitalChannel", calibration={"index_bit": 0}) for c in specs]
    valid = np.ones(len(counts), dtype=bool)
    for first, count in gaps:
        valid[first:first + count] = False
    edges = np.flatnonzero(np.diff(np.concatenate(([0], valid.view(np.int8), [0]))))
    with SessionWriter(path, chans, conditions={"speed_rpm": 277.0, "clearance_mm": 1.0, "coupler": "steel-5mm"}) as w:
        for a, b in zip(edges[::2], edges[1::2]):
            w.append(int(a), counts[a:b])
        if not valid[-1]:
            w.add_gap(len(counts) - gaps[-1][1], gaps[-1][1], "trailing")


def test_leading_odd_and_trailing_gaps(tmp_path):
    counts = RigSignals(SimConfig(seed=2)).counts(0, 5000)
    gaps = [(0, 7), (100, 1), (1000, 45), (1046, 300), (4990, 10)]  # leading, 1-sample, odd, trailing
    src, copy = tmp_path / "hand.h5", tmp_path / "hand-copy.h5"
    _write_session(src, counts, gaps)
    result = replay_to(src, copy, rate="max", handle_signals=False)
    with open_session(src) as s, open_session(copy) as c:
        np.testing.assert_array_equal(s.gaps, np.array(gaps))
        # a trailing gap cannot cross the wire: the copy ends at the last recorded sample
        assert c.n_samples == 4990 and result.n_samples == 4990
        np.testing.assert_array_equal(c.gaps, np.array(gaps[:-1]))
        for name, data in c.read(raw=True).items():
            np.testing.assert_array_equal(data, s.read(name, raw=True)[name][:4990], err_msg=name)


def test_source_reads_in_bounded_chunks_and_loops(recorded):
    with open_session(recorded) as s:
        whole = np.column_stack(list(s.read(raw=True).values()))
    n = len(whole)
    with ReplaySource(recorded, cache_samples=1000) as src:
        np.testing.assert_array_equal(src.counts(0, n), whole)
        np.testing.assert_array_equal(src.counts(4321, 2500), whole[4321:6821])
        assert src._cache.shape[0] <= 1000  # one cache refill in memory, whatever the request
    with ReplaySource(recorded, loop=True, cache_samples=4096) as src:
        got = src.counts(n - 100, 300)  # wraps around the end
        np.testing.assert_array_equal(got, np.concatenate([whole[-100:], whole[:200]]))
        np.testing.assert_array_equal(src.counts(3 * n + 5, 10), whole[5:15])
        assert src.sent_runs(n - 100, 300) == [(0, 300)]


def test_looped_replay_device_repeats_the_session(recorded):
    with open_session(recorded) as s:
        whole = np.column_stack(list(s.read(raw=True).values()))
    dev = ReplayDaq(SimConfig(rate="max"), ReplaySource(recorded, loop=True))
    dec = protocol.StreamDecoder()
    dev.receive(protocol.encode_message(protocol.COMMAND, 0, 1, {"cmd": "start"}))
    blocks = []
    while sum(len(b) for b in blocks) < 2 * len(whole) + 50:
        blocks += [b.samples for b in dec.feed(dev.produce()).blocks]
    got = np.concatenate(blocks)
    np.testing.assert_array_equal(got[:len(whole)], whole)
    np.testing.assert_array_equal(got[len(whole):2 * len(whole)], whole)
    dev.close()


def test_url_options_and_errors(recorded, tmp_path):
    path, cfg, loop = parse_replay_url(replay_url(recorded, rate="max", loop=True, frame=64))
    assert path == recorded.resolve() and cfg.rate == "max" and cfg.frame == 64 and loop is True
    with pytest.raises(UsageError, match="unknown replay option 'speed'"):
        parse_replay_url(f"replay://{recorded}?speed=3")
    with pytest.raises(UsageError, match="rate must be 'real' or 'max'"):
        parse_replay_url(f"replay://{recorded}?rate=fast")
    dev = DaqDevice(open_port(replay_url(recorded, rate="max")), url="replay://")
    assert dev.identify()["device"] == "labrig replay"
    dev.close()


def test_a_bad_file_is_one_clear_error(tmp_path):
    bad = tmp_path / "notes.h5"
    bad.write_text("this is not a session\n")
    with pytest.raises(SessionFormatError) as err:
        replay_to(bad, tmp_path / "out.h5")
    assert "\n" not in str(err.value) and str(bad) in str(err.value) and "not an HDF5 file" in str(err.value)
    assert not (tmp_path / "out.h5").exists()
    with pytest.raises(SessionFormatError, match="no such session file"):
        ReplaySource(tmp_path / "missing.h5")
    with pytest.raises(SessionFormatError, match="not an HDF5 file") as err:  # the input's fault: exit 2, no "cable"
        open_port(f"replay://{bad}")
    assert err.value.exit_code == 2 and "cable" not in str(err.value)
    # the typer command as the CLI will register it: one line on stderr, exit code 2
    code = textwrap.dedent(f"""
        import typer
        from labrig.cli import LabrigGroup
        from labrig.replay import replay_command
        app = typer.Typer(cls=LabrigGroup, add_completion=False, pretty_exceptions_enable=False)
        app.callback()(lambda: None)
        app.command("replay")(replay_command)
        app(["replay", {str(bad)!r}, "--to", {str(tmp_path / 'out.h5')!r}])
    """)
    proc = subprocess.run([PY, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("labrig: error:") and "not an HDF5 file" in lines[0], proc.stderr
