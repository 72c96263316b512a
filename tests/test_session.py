"""Tests of the crash-safe HDF5 session format (labrig.session).

Real HDF5 files, real writer subprocesses killed with SIGKILL, a real tiny tmpfs for disk-full.
"""
from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from labrig.errors import DiskFullError, SessionError, SessionFormatError
from labrig.session import (
    FORMAT_NAME,
    FORMAT_VERSION,
    SAMPLE_PERIOD_NS,
    ChannelSpec,
    SessionReader,
    SessionWriter,
    journal_path,
    lock_path,
    open_session,
    recalibrate,
    recover,
)

from session_data import expected_raw, rig_channels  # noqa: E402 - shared with the writer subprocesses

PERIOD_S = SAMPLE_PERIOD_NS / 1e9
MAX_LOSS_SAMPLES = int(0.5 / PERIOD_S)  # 0.5 s of samples


CONDITIONS = {"speed_rpm": 415.0, "clearance_mm": 0.5, "coupler": "aluminium-4mm"}
RIG = {"crank_length_m": 0.05, "coupler_length_m": 0.3, "coupler_material": "aluminium",
       "coupler_thickness_m": 0.004, "clearance_mm": 0.5, "nominal_speed_rpm": 415}


def write_session(path: Path, n_blocks: int = 20, block: int = 257, **kw) -> SessionWriter:
    w = SessionWriter(path, rig_channels(), rig=RIG, conditions=CONDITIONS, operator="alice", notes="round trip",
                      transport_urls=["sim://accel", "sim://tach"], simulated=True,
                      devices={"accel": {"model": "sim", "serial": "A1"}}, **kw)
    with w:
        for _ in range(n_blocks):
            w.append(w.n_samples, expected_raw(w.n_samples, block))
    return w


# ------------------------------------------------------------------ round trip


def test_round_trip_raw_physical_attrs(tmp_path):
    path = tmp_path / "s.h5"
    w = write_session(path, n_blocks=20, block=257)
    n = 20 * 257
    assert w.n_samples == n
    assert not journal_path(path).exists() and not lock_path(path).exists()
    with open_session(path) as r:
        assert r.format == FORMAT_NAME and r.format_version == FORMAT_VERSION
        assert r.status == "complete" and r.n_samples == n
        assert r.sample_period_ns == 244_000 and r.sample_period_s == 0.000244
        assert r.duration_s == pytest.approx(n * 0.000244)
        assert r.conditions == CONDITIONS and r.rig == RIG and r.simulated is True
        assert r.operator == "alice" and r.transport_urls == ["sim://accel", "sim://tach"]
        assert r.devices == {"accel": {"model": "sim", "serial": "A1"}}
        assert r.created_utc.endswith("Z")
        assert r.channels["accel"] == rig_channels()[0]
        raw = r.read(raw=True)
        exp = expected_raw(0, n)
        for i, name in enumerate(r.channels):
            assert raw[name].dtype == np.uint16
            np.testing.assert_array_equal(raw[name], exp[:, i])
        phys = r.read(["accel", "strain_bridge"], start=100, stop=900)
        assert set(phys) == {"accel", "strain_bridge"}
        np.testing.assert_allclose(phys["accel"], exp[100:900, 0] * 0.01 - 327.68)
        np.testing.assert_allclose(phys["strain_bridge"], exp[100:900, 3] * (5.0 / 65535) - 2.5)
        assert phys["accel"].dtype == np.float64
    with h5py.File(path, "r") as f:  # the flat attrs for h5dump users
        assert f.attrs["speed_rpm"] == 415.0 and f.attrs["coupler"] == "aluminium-4mm"
        assert int(f.attrs["sample_period_ns"]) == 244000 and f.attrs["sample_period_ns"].dtype.kind == "i"
        assert json.loads(f["channels/accel"].attrs["calibration"])["sensitivity_mV_per_g"] == 40.0


def test_dataframe_and_iter_chunks(tmp_path):
    path = tmp_path / "s.h5"
    write_session(path, n_blocks=10, block=1000)
    with open_session(path) as r:
        df = r.dataframe(start=10, stop=510)
        assert list(df.columns) == ["t_s", "accel_m_s2", "crank_speed_rpm", "current_A", "strain_bridge_V", "digital",
                                    "strain_microstrain"]  # derived from the bridge (test_interchange.py)
        assert df.attrs["units"]["accel_m_s2"] == "m/s^2" and df.attrs["units"]["t_s"] == "s"
        assert len(df) == 500 and df.index[0] == 10
        np.testing.assert_allclose(df["t_s"].to_numpy(), np.arange(10, 510) * 0.000244)
        np.testing.assert_allclose(df["current_A"].to_numpy(), r.read("current", 10, 510)["current"])
        full = r.read()
        for chunk, overlap in [(999, 0), (1024, 100), (4096, 7), (20000, 5)]:
            pieces: dict[str, list] = {k: [] for k in full}
            expect_start = 0
            for start, data in r.iter_chunks(chunk_samples=chunk, overlap=overlap):
                k_start = expect_start
                assert start == max(0, k_start - overlap)
                for name, arr in data.items():
                    np.testing.assert_array_equal(arr, full[name][start : start + len(arr)])
                    pieces[name].append(arr[k_start - start :])
                expect_start = start + len(data["accel"])
            for name in full:
                np.testing.assert_array_equal(np.concatenate(pieces[name]), full[name])


def test_gaps_filled_and_recorded(tmp_path):
    path = tmp_path / "s.h5"
    with SessionWriter(path, rig_channels()) as w:
        w.append(0, expected_raw(0, 100))
        w.append(150, expected_raw(150, 50))  # implicit gap 100..149
        w.add_gap(200, 30, reason="usb stall")
        w.add_gap(230, 10, reason="usb stall")  # adjacent: merged
        w.append(240, expected_raw(240, 60))
        w.add_gap(400, 0)  # 300..399 missing
        with pytest.raises(SessionError):
            w.append(350, expected_raw(350, 10))  # overlap
        with pytest.raises(SessionError):
            w.append(400, np.zeros((10, 4), np.uint16))  # wrong channel count
        with pytest.raises(SessionError):
            w.append(400, np.full((10, 5), 70000))  # out of uint16 range
        assert w.n_samples == 400
    with open_session(path) as r:
        assert r.n_samples == 400
        np.testing.assert_array_equal(r.gaps, [[100, 50], [200, 40], [300, 100]])
        assert r.gaps.dtype == np.int64
        raw = r.read(raw=True)["accel"]
        assert np.all(raw[100:150] == 0) and np.all(raw[200:240] == 0) and np.all(raw[300:] == 0)
        np.testing.assert_array_equal(raw[240:300], expected_raw(240, 60)[:, 0])
        masked = r.read("tach", mask_gaps=True)["tach"]
        assert np.isnan(masked[100:150]).all() and not np.isnan(masked[:100]).any()
        assert np.isnan(masked[300:]).all() and not np.isnan(masked[240:300]).any()
        assert r.info()["gaps"] == [[100, 50], [200, 40], [300, 100]]


def test_events_truth_info_and_deferred_attrs(tmp_path):
    path = tmp_path / "s.h5"
    truth_t = np.linspace(0, 1, 50)
    with SessionWriter(path, rig_channels(), event_names=("crank_index", "marker"), simulated=True,
                       conditions={"speed_rpm": 277, "clearance_mm": 0.0, "coupler": "steel-5mm"}) as w:
        w.append(0, expected_raw(0, 5000))
        w.add_events("crank_index", [10, 2000, 4000])
        w.add_events("crank_index", np.array([4500]))
        w.add_events("marker", [7])
        with pytest.raises(SessionError):
            w.add_events("nope", [1])
        w.write_truth({"crank_angle_rad": truth_t, "contact": np.arange(50) % 2 == 0}, {"model": "thesis-ch4"})
        w.set_devices({"tach": {"model": "sim-tach", "firmware": "1.2"}})
        w.set_attrs(notes="changed later", operator="bob", conditions={"speed_rpm": 280})
        # live reader: attrs are frozen under SWMR, but the data is visible after flush
        w.flush()
        with open_session(path) as live:
            assert live.status == "recording" and live.n_samples == 5000
            assert live.truth is None
    with open_session(path) as r:
        np.testing.assert_array_equal(r.events(), [10, 2000, 4000, 4500])
        assert r.events().dtype == np.int64
        np.testing.assert_array_equal(r.events("marker"), [7])
        with pytest.raises(SessionError):
            r.events("nope")
        np.testing.assert_array_equal(r.truth["crank_angle_rad"], truth_t)
        assert r.truth["contact"].dtype == bool
        assert r.truth_attrs == {"model": "thesis-ch4"}
        assert r.notes == "changed later" and r.operator == "bob"
        assert r.conditions == {"speed_rpm": 280, "clearance_mm": 0.0, "coupler": "steel-5mm"}
        assert r.devices["tach"]["firmware"] == "1.2"
        info = r.info()
        json.dumps(info)
        for key in ("format", "format_version", "status", "status_reason", "sample_period_s", "n_samples",
                    "duration_s", "channels", "gaps", "conditions", "simulated", "created_utc", "operator", "notes",
                    "transport_urls", "events"):
            assert key in info, key
        assert info["events"] == {"crank_index": 4, "marker": 1}
        assert info["channels"]["accel"] == {**info["channels"]["accel"], "units": "m/s^2",
                                             "physical_name": "accel_m_s2"}
        assert info["conditions"]["speed_rpm"] == 280 and info["status"] == "complete"
    with h5py.File(path, "r") as f:
        assert f.attrs["speed_rpm"] == 280


def test_context_manager_statuses(tmp_path):
    with pytest.raises(ValueError):
        with SessionWriter(tmp_path / "f.h5", rig_channels()) as w:
            w.append(0, expected_raw(0, 10))
            raise ValueError("sensor exploded")
    with open_session(tmp_path / "f.h5") as r:
        assert r.status == "failed" and "sensor exploded" in r.status_reason and r.n_samples == 10
    with pytest.raises(KeyboardInterrupt):
        with SessionWriter(tmp_path / "i.h5", rig_channels()) as w:
            w.append(0, expected_raw(0, 10))
            raise KeyboardInterrupt
    with open_session(tmp_path / "i.h5") as r:
        assert r.status == "interrupted"
    with pytest.raises(SessionError):
        SessionWriter(tmp_path / "i.h5", rig_channels())  # refuses to overwrite


def test_recalibrate(tmp_path):
    path = tmp_path / "s.h5"
    write_session(path, n_blocks=2, block=100)
    recalibrate(path, "accel", scale=0.02, offset=-1.0, calibration={"sensitivity_mV_per_g": 20.0})
    with open_session(path) as r:
        spec = r.channels["accel"]
        assert spec.scale == 0.02 and spec.offset == -1.0 and spec.calibration == {"sensitivity_mV_per_g": 20.0}
        np.testing.assert_allclose(r.read("accel")["accel"], expected_raw(0, 200)[:, 0] * 0.02 - 1.0)
    with pytest.raises(SessionError):
        recalibrate(path, "nope", scale=1, offset=0)


# ------------------------------------------------------------------ other tools


def test_plain_h5py_and_pandas_read_without_labrig(tmp_path):
    path = tmp_path / "s.h5"
    write_session(path, n_blocks=4, block=500)
    code = textwrap.dedent(f"""
        import sys, json, h5py, pandas as pd
        assert "labrig" not in sys.modules
        with h5py.File({str(path)!r}, "r") as f:
            ds = f["channels/accel"]
            a = ds.attrs
            df = pd.DataFrame({{a["physical_name"]: ds[:] * a["scale_factor"] + a["add_offset"]}})  # CF (v2)
            df.insert(0, "t_s", df.index * f.attrs["sample_period_s"])
            print(json.dumps({{"n": len(df), "units": a["units"], "status": f.attrs["status"],
                               "first": float(df.iloc[1, 1]), "t1": float(df.iloc[1, 0])}}))
        """)
    out = subprocess.run([sys.executable, "-I", "-c", code], capture_output=True, text=True, timeout=60,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res == {"n": 2000, "units": "m/s^2", "status": "complete",
                   "first": pytest.approx(float(expected_raw(1, 1)[0, 0]) * 0.01 - 327.68), "t1": 0.000244}


@pytest.mark.skipif(shutil.which("h5dump") is None, reason="h5dump not installed")
def test_h5dump_prints_session(tmp_path):
    path = tmp_path / "s.h5"
    write_session(path, n_blocks=2, block=50)
    out = subprocess.run(["h5dump", "-A", str(path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "labrig-session" in out.stdout and "accel_m_s2" in out.stdout and "aluminium-4mm" in out.stdout
    out = subprocess.run(["h5dump", "-d", "/channels/accel", str(path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "( 100 )" in out.stdout and str(int(expected_raw(3, 1)[0, 0])) in out.stdout


# ------------------------------------------------------------------ bad files


def test_bad_files_give_session_format_error(tmp_path):
    with pytest.raises(SessionFormatError, match="no such"):
        SessionReader(tmp_path / "missing.h5")
    (tmp_path / "text.h5").write_text("hello, not hdf5\n" * 100)
    with pytest.raises(SessionFormatError, match="not an HDF5"):
        SessionReader(tmp_path / "text.h5")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = np.arange(3)
    with pytest.raises(SessionFormatError, match="not a labrig session"):
        SessionReader(tmp_path / "other.h5")
    good = tmp_path / "good.h5"
    write_session(good, n_blocks=10, block=1000)
    data = good.read_bytes()
    trunc = tmp_path / "trunc.h5"
    trunc.write_bytes(data[: len(data) // 3])
    with pytest.raises(SessionFormatError) as ei:
        SessionReader(trunc)
    assert "\n" not in str(ei.value) and "recover" not in str(ei.value)
    journal_path(trunc).write_bytes(b"LRJRNL1\n")  # a journal exists -> suggest recover
    with pytest.raises(SessionFormatError, match=r"labrig recover"):
        SessionReader(trunc)
    assert SessionFormatError.exit_code == 2
    with pytest.raises(SessionError, match="no journal"):
        recover(good)


# ------------------------------------------------------------------ subprocess writers

WRITER_SCRIPT = textwrap.dedent("""
    import sys, time
    import numpy as np
    sys.path.insert(0, {tests_dir!r})
    from test_session import rig_channels, expected_raw
    from labrig.session import SessionWriter

    path, n_blocks, block = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    flush_interval = float(sys.argv[4])
    wait_for_go = len(sys.argv) > 5 and sys.argv[5] == "wait"
    period = 244e-6
    w = SessionWriter(path, rig_channels(), conditions={{"speed_rpm": 415}}, simulated=True,
                      flush_interval_s=flush_interval)
    print("ready", flush=True)
    if wait_for_go:  # several writers start their clocks together, whatever their start-up took
        sys.stdin.readline()
    t0 = time.monotonic()
    next_event = 0
    for k in range(n_blocks):
        n = w.n_samples
        w.append(n, expected_raw(n, block))
        while next_event < n + block:
            w.add_events("crank_index", [next_event])
            next_event += 4098
        print("n", w.n_samples, flush=True)
        delay = t0 + (k + 1) * block * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    w.close()
    print("closed", w.n_samples, flush=True)
""")


class WriterProc:
    """A writer subprocess whose progress lines are collected by a thread."""

    def __init__(self, script: Path, path: Path, n_blocks: int, block: int = 32, flush_interval: float = 0.25,
                 wait_for_go: bool = False):
        self.path = path
        self.total = n_blocks * block
        self.proc = subprocess.Popen([sys.executable, str(script), str(path), str(n_blocks), str(block),
                                      str(flush_interval)] + (["wait"] if wait_for_go else []),
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.reported = 0
        self.ready = threading.Event()
        self.closed = False
        self.thread = threading.Thread(target=self._pump, daemon=True)
        self.thread.start()

    def _pump(self) -> None:
        for line in self.proc.stdout:
            parts = line.split()
            if not line.endswith("\n") or not parts:
                continue  # torn by the kill
            if parts[0] == "ready":
                self.ready.set()
            elif parts[0] == "n" and len(parts) == 2:
                self.reported = int(parts[1])
            elif parts[0] == "closed":
                self.closed = True
        self.ready.set()

    def go(self) -> None:
        """Start writing (a writer made with ``wait_for_go``)."""
        self.proc.stdin.write("go\n")
        self.proc.stdin.flush()

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)

    def finish(self) -> str:
        self.proc.wait(timeout=60)
        self.thread.join(timeout=10)
        return self.proc.stderr.read()


@pytest.fixture
def writer_script(tmp_path):
    script = tmp_path / "writer.py"
    script.write_text(WRITER_SCRIPT.format(tests_dir=str(Path(__file__).parent)))
    return script


def check_crashed_session(w: WriterProc) -> tuple[str, int]:
    """Open (directly and/or after recover) a killed writer's session; return (how, loss in samples)."""
    path = w.path
    how = "complete"
    if w.closed:
        assert not journal_path(path).exists()
    elif journal_path(path).exists():
        try:  # directly: must be consistent and say interrupted (or be reported as damaged)
            with SessionReader(path) as r:
                if r.status != "complete":
                    assert r.status == "interrupted", r.status
                    assert "recover" in r.status_reason
                n_direct = r.n_samples
                raw = r.read(raw=True)
                exp = expected_raw(0, n_direct)
                for i, name in enumerate(r.channels):
                    np.testing.assert_array_equal(raw[name], exp[:, i])
        except SessionFormatError as exc:
            assert "labrig recover" in str(exc)
        summary = recover(path)
        assert summary["n_samples"] >= 0 and not journal_path(path).exists()
        how = "recovered"
    else:
        how = "no-journal"  # killed after the journal was deleted at close: file must be complete
    with open_session(path) as r:
        n = r.n_samples
        if w.closed or how == "no-journal":
            assert r.status == "complete" and n == w.total
        else:
            assert r.status in ("interrupted", "complete"), r.status
            if r.status == "complete":
                assert n == w.total
            else:
                assert "recovered" in r.status_reason and str(n) in r.status_reason
        assert n <= w.total
        loss = w.reported - n
        assert loss <= MAX_LOSS_SAMPLES, (w.reported, n)
        raw = r.read(raw=True)
        exp = expected_raw(0, n)
        for i, name in enumerate(r.channels):
            np.testing.assert_array_equal(raw[name], exp[:, i])
        ev = r.events()
        np.testing.assert_array_equal(ev, np.arange(0, n, 4098)[: len(ev)])
        assert len(ev) >= len(np.arange(0, n, 4098)) - 1
        assert r.conditions["speed_rpm"] == 415
    return how, loss


def run_crash_trials(tmp_path: Path, script: Path, n_trials: int, seed: int, parallel: int = 5) -> list:
    rng = np.random.default_rng(seed)
    results = []
    for batch_start in range(0, n_trials, parallel):
        batch = []
        for k in range(batch_start, min(n_trials, batch_start + parallel)):
            n_blocks = int(rng.integers(40, 110))  # 0.3-0.9 s at 4098 Hz in 32-sample blocks
            delay = float(rng.uniform(0.02, 0.7))
            batch.append((WriterProc(script, tmp_path / f"crash{k}.h5", n_blocks, wait_for_go=True), delay))
        for w, _ in batch:
            assert w.ready.wait(60), w.finish()
        for w, _ in batch:
            w.go()
        t0 = time.monotonic()
        for w, delay in sorted(batch, key=lambda b: b[1]):
            time.sleep(max(0.0, t0 + delay - time.monotonic()))
            w.kill()
        for w, _ in batch:
            err = w.finish()
            assert w.proc.returncode in (-signal.SIGKILL, 0), err
            results.append(check_crashed_session(w))
    return results


def test_sigkill_crash_trials(tmp_path, writer_script):
    results = run_crash_trials(tmp_path, writer_script, n_trials=10, seed=1234)
    assert len(results) == 10
    hows = [h for h, _ in results]
    assert hows.count("recovered") >= 5, hows  # most kills must land while recording
    assert max(loss for _, loss in results) <= MAX_LOSS_SAMPLES


@pytest.mark.slow
def test_sigkill_crash_trials_many(tmp_path, writer_script):
    results = run_crash_trials(tmp_path, writer_script, n_trials=60, seed=98765)
    hows = [h for h, _ in results]
    assert hows.count("recovered") >= 30, hows
    losses = np.array([loss for _, loss in results]) * PERIOD_S
    print(f"\nSIGKILL-FIGURE library writers: {len(results)} kills, {hows.count('recovered')} recovered, "
          f"loss median {np.median(losses):.3f} s, max {losses.max():.3f} s")


def test_live_session_readable_from_other_process(tmp_path, writer_script):
    path = tmp_path / "live.h5"
    w = WriterProc(writer_script, path, n_blocks=200, block=32, flush_interval=0.05)  # ~1.6 s
    assert w.ready.wait(60)
    seen = []
    r = None
    try:
        deadline = time.monotonic() + 30
        while r is None:
            try:
                r = SessionReader(path)
            except SessionFormatError:
                assert time.monotonic() < deadline
                time.sleep(0.05)
        assert r.status == "recording" and "recording" == r.info()["status"]
        while w.proc.poll() is None and len(seen) < 8:
            r.refresh()
            seen.append(r.n_samples)
            n = r.n_samples
            raw = r.read(raw=True, stop=n)
            exp = expected_raw(0, n)
            for i, name in enumerate(r.channels):
                np.testing.assert_array_equal(raw[name], exp[:, i])
            time.sleep(0.15)
        assert w.finish() is not None and w.proc.returncode == 0
        assert len(set(seen)) >= 3 and seen == sorted(seen), seen  # it grew while we watched
        r.refresh()  # writer gone: reopened with final attrs
        assert r.status == "complete" and r.n_samples == w.total
    finally:
        if r is not None:
            r.close()
        if w.proc.poll() is None:
            w.kill()
            w.finish()


def test_recover_keeps_damaged_original(tmp_path, writer_script):
    path = tmp_path / "dmg.h5"
    w = WriterProc(writer_script, path, n_blocks=1000)
    assert w.ready.wait(60)
    time.sleep(0.4)
    w.kill()
    w.finish()
    assert journal_path(path).exists() and lock_path(path).exists()
    with SessionReader(path) as r:  # stale lock, dead writer: interrupted, not recording
        assert r.status == "interrupted"
    path.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\x00" * 4000)  # wreck the HDF5 file
    with pytest.raises(SessionFormatError, match="labrig recover"):
        SessionReader(path)
    summary = recover(path)
    assert summary["status"] == "interrupted" and ".damaged" in summary["recovered_from"]
    assert Path(str(path) + ".damaged").exists() and not lock_path(path).exists()
    with open_session(path) as r:
        assert r.status == "interrupted" and r.n_samples >= w.reported
        np.testing.assert_array_equal(r.read(raw=True)["digital"], expected_raw(0, r.n_samples)[:, 4])


# ------------------------------------------------------------------ two writers at once (issue 9 #4)

RACE_SCRIPT = textwrap.dedent("""
    import json, os, sys, time
    sys.path.insert(0, {tests_dir!r})
    from session_data import rig_channels, expected_raw
    from labrig.errors import SessionError
    from labrig.session import SessionWriter

    print("armed", flush=True)
    go = float(sys.stdin.readline())
    while time.time() < go:  # every racer leaves this loop within microseconds of the others
        pass
    try:
        w = SessionWriter(sys.argv[1], rig_channels(), flush_interval_s=0.05)
    except SessionError as exc:
        print(json.dumps({{"won": False, "error": str(exc)}}), flush=True)
        sys.exit(0)
    w.append(0, expected_raw(0, 5000))
    w.flush()
    print(json.dumps({{"won": True}}), flush=True)
    time.sleep(600)  # recording until killed
""")


def race_writers(tmp_path: Path, path: Path, n: int = 20) -> tuple[subprocess.Popen, list[str]]:
    """Start ``n`` writer processes on one path at the same instant; returns (the winner, the losers' errors)."""
    script = tmp_path / "race.py"
    script.write_text(RACE_SCRIPT.format(tests_dir=str(Path(__file__).parent)))
    procs = [subprocess.Popen([sys.executable, str(script), str(path)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(n)]
    for p in procs:
        assert p.stdout.readline().strip() == "armed", p.stderr.read()
    go = time.time() + 0.5
    for p in procs:
        p.stdin.write(f"{go}\n")
        p.stdin.flush()
    results = [(p, json.loads(p.stdout.readline() or '{"won": null}')) for p in procs]
    winners = [p for p, r in results if r["won"]]
    errors = [r.get("error", "") for p, r in results if not r["won"]]
    for p, r in results:
        if not r["won"]:
            assert p.wait(timeout=60) == 0, p.stderr.read()
    assert len(winners) == 1, (len(winners), errors)
    return winners[0], errors


def check_race(tmp_path: Path, k: int) -> None:
    path = tmp_path / f"race{k}.h5"
    winner, errors = race_writers(tmp_path, path)
    try:
        assert len(errors) == 19
        for e in errors:  # refused, in one line, for one of the reasons an occupied path has
            assert "\n" not in e and ("being recorded by another process" in e or "already exists" in e), e
        # the winner's journal and lock are intact: the lock names it, the file says it is recording
        assert journal_path(path).exists() and lock_path(path).exists()
        assert json.loads(lock_path(path).read_text())["pid"] == winner.pid
        with open_session(path) as r:
            assert r.status == "recording"
    finally:
        winner.kill()
        winner.wait()
    summary = recover(path)  # crash protection held: the kill loses nothing that was flushed
    assert summary["n_samples"] == 5000
    with open_session(path) as r:
        assert r.status == "interrupted"
        raw = r.read(raw=True)
        for i, name in enumerate(r.channels):
            np.testing.assert_array_equal(raw[name], expected_raw(0, 5000)[:, i])
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(path.name) and p != path]


@pytest.mark.slow
@pytest.mark.ci_step  # 5-11 s of subprocesses: CI runs it as a step of its own (.ci/run)
def test_twenty_writers_at_once_one_wins_and_keeps_its_journal_and_lock(tmp_path):
    check_race(tmp_path, 0)


@pytest.mark.slow
def test_twenty_writers_at_once_many_rounds(tmp_path):
    for k in range(10):
        check_race(tmp_path, k)


def test_a_writer_refused_by_a_live_lock_removes_nothing(tmp_path):
    path = tmp_path / "held.h5"
    w = SessionWriter(path, rig_channels())
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(SessionError, match="being recorded by another process"):
        SessionWriter(path, rig_channels())
    path2 = tmp_path / "lock-only.h5"  # a live lock alone (its writer between lock and journal)
    lock_path(path2).write_text(lock_path(path).read_text())
    with pytest.raises(SessionError, match="being recorded by another process"):
        SessionWriter(path2, rig_channels())
    assert lock_path(path2).read_text() == lock_path(path).read_text() and not path2.exists()
    lock_path(path2).unlink()
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    w.close()


def _crashed_session(path: Path) -> Path:
    """1000 samples appended and flushed, then the writer "dies" (no close); returns the journal path."""
    w = SessionWriter(path, rig_channels())
    for k in range(10):
        w.append(k * 100, expected_raw(k * 100, 100))
    w.flush()
    w._file.close()
    w.journal.close()
    lock_path(path).unlink()
    return journal_path(path)


def test_recover_discards_torn_journal_tail(tmp_path):
    path = tmp_path / "t.h5"
    jp = _crashed_session(path)  # then tear the last record in half
    data = jp.read_bytes()
    jp.write_bytes(data[:-300])
    summary = recover(path)
    assert summary["n_samples"] == 900 and summary["discarded_tail_bytes"] > 0
    with open_session(path) as r:
        assert r.status == "interrupted" and "900 samples" in r.status_reason
        np.testing.assert_array_equal(r.read(raw=True)["tach"], expected_raw(0, 900)[:, 1])
    # a corrupted byte inside a record: that record is skipped, the replay goes on after it (CRC)
    path2 = tmp_path / "c.h5"
    jp = _crashed_session(path2)
    data = bytearray(jp.read_bytes())
    data[len(data) // 2] ^= 0xFF
    jp.write_bytes(bytes(data))
    summary = recover(path2)
    assert summary["n_samples"] == 1000 and summary["lost_samples"] == 100 and summary["damaged_records"] == 1


def _long_crashed_session(path: Path, n_blocks: int = 200, block: int = 100) -> Path:
    """``n_blocks`` blocks with crank events between them, flushed, then the writer "dies"."""
    w = SessionWriter(path, rig_channels(), flush_interval_s=60.0)
    for k in range(n_blocks):
        w.append(k * block, expected_raw(k * block, block))
        w.add_events("crank_index", [k * block + 7])
    w.flush()
    w._timer.stop()
    w._file.close()
    w.journal.close()
    lock_path(path).unlink()
    return journal_path(path)


def _block_spans(journal: Path) -> list[tuple[int, int, int]]:
    """(first byte, end byte, first sample) of every BLCK record of an intact journal."""
    from labrig.session.journal import _BLOCK_HEAD, _JOURNAL_MAGIC, _REC_HEAD

    data = journal.read_bytes()
    pos, spans = len(_JOURNAL_MAGIC), []
    while pos < len(data):
        kind, length, _ = _REC_HEAD.unpack_from(data, pos)
        end = pos + _REC_HEAD.size + length
        if kind == b"BLCK":
            spans.append((pos, end, _BLOCK_HEAD.unpack_from(data, pos + _REC_HEAD.size)[0]))
        pos = end
    return spans


@pytest.mark.parametrize("where", ["payload", "length field", "kind"])
def test_recover_skips_a_damaged_record_and_keeps_everything_after_it(tmp_path, where):
    """One flipped bit at 10 % of the journal: everything but the damaged block is restored, in place,
    and recover, the CLI and the file's status_reason say how many samples could not be restored."""
    from typer.testing import CliRunner

    from labrig.cli import app

    path = tmp_path / "flip.h5"
    jp = _long_crashed_session(path)
    data = bytearray(jp.read_bytes())
    spans = _block_spans(jp)
    first_byte, end_byte, first_sample = next(sp for sp in spans if sp[0] <= len(data) // 10 < sp[1])
    flip = {"payload": len(data) // 10 if len(data) // 10 > first_byte + 32 else first_byte + 40,
            "length field": first_byte + 4, "kind": first_byte}[where]
    data[flip] ^= 0x10  # one bit
    jp.write_bytes(bytes(data))
    result = CliRunner().invoke(app, ["recover", str(path)])
    assert result.exit_code == 0, result.output
    line = result.stdout.strip()
    assert "\n" not in line and "20000 samples" in line and "100 samples could not be restored" in line, line
    with open_session(path) as r:
        assert r.status == "interrupted" and r.n_samples == 20000
        assert "100 samples not restored" in r.status_reason and "damaged journal record" in r.status_reason
        np.testing.assert_array_equal(r.gaps, [[first_sample, 100]])
        assert "damaged" in r.gap_reasons[0]
        raw = r.read(raw=True)
        keep = np.ones(20000, bool)
        keep[first_sample : first_sample + 100] = False
        exp = expected_raw(0, 20000)
        for i, name in enumerate(r.channels):
            np.testing.assert_array_equal(raw[name][keep], exp[keep, i])
            assert not raw[name][~keep].any()  # the lost block reads as the gap fill
        np.testing.assert_array_equal(r.events(), np.arange(200) * 100 + 7)


def test_recover_return_dict_counts_what_it_could_not_restore(tmp_path):
    path = tmp_path / "two.h5"
    jp = _long_crashed_session(path)
    data = bytearray(jp.read_bytes())
    spans = _block_spans(jp)
    for k in (30, 31, 150):  # two neighbouring blocks and one further on
        data[(spans[k][0] + spans[k][1]) // 2] ^= 0x01
    jp.write_bytes(bytes(data))
    summary = recover(path)
    assert summary["n_samples"] == 20000 and summary["lost_samples"] == 300
    assert summary["damaged_records"] == 3  # (an intact event record lies between the neighbours)
    assert summary["damaged_bytes"] == sum(spans[k][1] - spans[k][0] for k in (30, 31, 150))
    assert "300 samples not restored" in summary["reason"]
    with open_session(path) as r:
        np.testing.assert_array_equal(r.gaps, [[3000, 200], [15000, 100]])


# ------------------------------------------------------------------ disk full


def test_disk_full_injected_in_journal(tmp_path):
    path = tmp_path / "full.h5"
    w = SessionWriter(path, rig_channels(), flush_interval_s=0.0)
    budget = {"left": 200_000}

    def quota(nbytes: int) -> None:
        if nbytes > budget["left"]:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        budget["left"] -= nbytes

    w.journal.before_write = quota
    n_ok = 0
    with pytest.raises(DiskFullError) as ei:
        for _ in range(1000):
            w.append(w.n_samples, expected_raw(w.n_samples, 1000))
            n_ok = w.n_samples
    msg = str(ei.value)
    assert str(path) in msg and "free space" in msg and f"labrig recover {path}" in msg and "\n" not in msg
    assert 0 < n_ok == w.n_samples
    with pytest.raises(DiskFullError):
        w.append(w.n_samples, expected_raw(w.n_samples, 10))  # stays broken
    w.close()  # best effort, does not raise again
    assert journal_path(path).exists() and not lock_path(path).exists()
    with open_session(path) as r:
        assert r.status == "failed" and "disk full" in r.status_reason and r.n_samples == n_ok
        np.testing.assert_array_equal(r.read(raw=True)["accel"], expected_raw(0, n_ok)[:, 0])
    summary = recover(path)
    assert summary["n_samples"] == n_ok
    with open_session(path) as r:
        assert r.status == "interrupted" and "failed" in r.status_reason
        np.testing.assert_array_equal(r.read(raw=True)["current"], expected_raw(0, n_ok)[:, 2])


def test_disk_full_in_a_background_fsync_is_one_error_at_the_next_append(tmp_path):
    """While recording, the journal's fsync runs in a thread of its own; its ENOSPC still surfaces."""
    path = tmp_path / "sync.h5"
    w = SessionWriter(path, rig_channels(), flush_interval_s=0.0)  # a background fsync round at every append
    w.append(0, expected_raw(0, 1000))

    def no_space() -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    w.journal.sync = no_space  # the disk fills up under the next round
    with pytest.raises(DiskFullError) as ei:
        for k in range(1, 50):
            w.append(1000 * k, expected_raw(1000 * k, 1000))
            time.sleep(0.01)  # let the round run
    msg = str(ei.value)
    assert "disk full" in msg and f"labrig recover {path}" in msg and "\n" not in msg
    n_ok = w.n_samples
    assert n_ok >= 2000
    w.close()  # best effort, does not raise again
    with open_session(path) as r:
        assert r.status == "failed" and r.n_samples == n_ok
        np.testing.assert_array_equal(r.read(raw=True)["accel"], expected_raw(0, n_ok)[:, 0])
    assert journal_path(path).exists()


def test_background_fsync_failure_first_seen_by_close_still_closes_the_file_as_failed(tmp_path):
    path = tmp_path / "late.h5"
    w = SessionWriter(path, rig_channels(), flush_interval_s=0.0)
    w.append(0, expected_raw(0, 1000))
    time.sleep(0.1)

    def no_space() -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    w.journal.sync = no_space
    w.append(1000, expected_raw(1000, 1000))  # starts a round, which fails in its thread
    time.sleep(0.1)
    w.flush_interval_s = 60.0  # no flush before close: close is the first to hear of it
    w.append(2000, expected_raw(2000, 1000))
    w.add_events("crank_index", [2500])
    with pytest.raises(DiskFullError) as ei:
        w.close()
    assert "disk full" in str(ei.value) and "the journal" in str(ei.value) and f"labrig recover {path}" in str(ei.value)
    with open_session(path) as r:  # everything appended is in the file, which says what happened
        assert r.status == "failed" and "disk full" in r.status_reason and r.n_samples == 3000
        np.testing.assert_array_equal(r.read(raw=True)["accel"], expected_raw(0, 3000)[:, 0])
        np.testing.assert_array_equal(r.events(), [2500])
    assert journal_path(path).exists() and not lock_path(path).exists()
    assert not [t for t in threading.enumerate() if t.name.startswith("labrig-") and "fsync" in t.name]


@pytest.mark.parametrize("kw, what", [({"chunk_samples": 0}, "chunk_samples"),
                                      ({"channels": [ChannelSpec("a", "a_V", "V", 1.0, 0.0, raw_dtype=">u2")]},
                                       "little-endian")])
def test_writer_refuses_a_bad_layout_with_a_clear_error(tmp_path, kw, what):
    args = {"channels": rig_channels(), **kw}
    with pytest.raises(SessionError, match=what):
        SessionWriter(tmp_path / "bad.h5", args.pop("channels"), **args)
    assert not list(tmp_path.iterdir())  # nothing left behind


def fill_until_full(path: Path, journal: bool, reserve_bytes: int) -> tuple[int, str, SessionWriter]:
    w = SessionWriter(path, rig_channels(), journal=journal, flush_interval_s=0.0)
    w.reserve_bytes = reserve_bytes
    n_ok = 0
    try:
        for _ in range(1000):
            w.append(w.n_samples, expected_raw(w.n_samples, 4096))
            n_ok = w.n_samples
    except DiskFullError as exc:
        return n_ok, str(exc), w
    raise AssertionError("the tiny file system never filled up")


def check_after_disk_full(path: Path, journal: bool, n_ok: int) -> None:
    if journal:
        summary = recover(path)
        assert summary["n_samples"] >= n_ok
        with open_session(path) as r:
            assert r.status == "interrupted" and r.n_samples >= n_ok
            np.testing.assert_array_equal(r.read(raw=True, stop=n_ok)["accel"], expected_raw(0, n_ok)[:, 0])
    else:
        # no journal: what HDF5 had flushed before the failure is still readable
        with open_session(path) as r:
            assert r.status in ("failed", "interrupted")
            n = r.n_samples
            assert n >= n_ok - 4096
            np.testing.assert_array_equal(r.read(raw=True)["accel"], expected_raw(0, n)[:, 0])


@pytest.mark.parametrize("journal", [True, False])
def test_disk_full_real_tmpfs_reserve_guard(tiny_fs, journal):
    """The free-space guard stops the writer before HDF5 itself hits ENOSPC: clean close."""
    ballast = tiny_fs / "ballast.bin"
    ballast.write_bytes(b"\x00" * (2 << 20))  # 2 MiB to free later
    path = tiny_fs / "full.h5"
    n_ok, msg, w = fill_until_full(path, journal, reserve_bytes=1 << 20)
    assert str(path) in msg and "labrig recover" in msg and "\n" not in msg
    assert n_ok > 4096
    w.close()  # clean, within the reserve
    with open_session(path) as r:
        assert r.status == "failed" and "disk full" in r.status_reason
        assert r.n_samples >= n_ok
    assert journal_path(path).exists() == journal
    ballast.unlink()  # "free space"
    check_after_disk_full(path, journal, n_ok)


ENOSPC_SCRIPT = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, {tests_dir!r})
    from test_session import fill_until_full
    from labrig.errors import DiskFullError
    from pathlib import Path
    n_ok, msg, w = fill_until_full(Path(sys.argv[1]), sys.argv[2] == "1", reserve_bytes=0)
    try:
        w.close()
    except DiskFullError:
        pass
    print(json.dumps({{"n_ok": n_ok, "msg": msg}}), flush=True)
""")


@pytest.mark.parametrize("journal", [True, False])
def test_disk_full_real_tmpfs_enospc(tiny_fs, tmp_path, journal):
    """No reserve: real ENOSPC from the journal / HDF5. Run in a subprocess, because HDF5 may
    still hold unflushable metadata of the file at interpreter exit."""
    ballast = tiny_fs / "ballast.bin"
    ballast.write_bytes(b"\x00" * (2 << 20))
    path = tiny_fs / "full.h5"
    script = tmp_path / "enospc.py"
    script.write_text(ENOSPC_SCRIPT.format(tests_dir=str(Path(__file__).parent)))
    out = subprocess.run([sys.executable, str(script), str(path), "1" if journal else "0"], capture_output=True,
                         text=True, timeout=120)
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    assert line, (out.returncode, out.stderr[-2000:])
    res = json.loads(line[0])
    assert "disk full" in res["msg"] and str(path) in res["msg"] and "labrig recover" in res["msg"]
    assert res["n_ok"] > 4096
    ballast.unlink()
    check_after_disk_full(path, journal, res["n_ok"])


def fill_to_the_last_byte(fs: Path) -> Path:
    """Write a ballast file until the file system says ENOSPC; returns it (delete it to free the space)."""
    ballast = fs / "ballast.bin"
    fd = os.open(ballast, os.O_WRONLY | os.O_CREAT)
    try:
        for size in (1 << 16, 4096, 512, 1):
            try:
                while True:
                    os.write(fd, b"\0" * size)
            except OSError as exc:
                assert exc.errno == errno.ENOSPC
    finally:
        os.close(fd)
    assert os.statvfs(fs).f_bavail == 0
    return ballast


ENOSPC_PROBE_SCRIPT = textwrap.dedent("""
    import errno, json, os, sys
    import h5py
    sys.path.insert(0, {tests_dir!r})
    from pathlib import Path
    from test_session import fill_to_the_last_byte
    from labrig.session.files import _errno_of, _is_enospc

    fs = Path(sys.argv[1])
    f = h5py.File(fs / "probe.h5", "w", libver=("v110", "v110"))
    ds = f.create_dataset("a", shape=(0,), maxshape=(None,), chunks=(16384,), dtype="u2")
    fill_to_the_last_byte(fs)
    seen = []
    for k in range(1, 4):
        try:
            ds.resize((16384 * k,))
            ds[:] = 1
            f.flush()
        except (OSError, RuntimeError) as exc:
            seen.append(exc)
    try:
        os.write(os.open(fs / "more.bin", os.O_WRONLY | os.O_CREAT), b"x" * 4096)
    except OSError as exc:
        seen.append(exc)
    print(json.dumps([{{"type": type(e).__name__, "errno": getattr(e, "errno", None), "errno_of": _errno_of(e),
                        "is_enospc": _is_enospc(e)}} for e in seen]), flush=True)
    os._exit(0)  # (HDF5 cannot close a file it cannot flush)
""")


def test_enospc_is_recognised_by_errno_also_where_h5py_leaves_it_out(tiny_fs, tmp_path):
    """h5py sets OSError.errno from HDF5's file-driver message, but a failed flush of HDF5's metadata cache
    comes as a RuntimeError without errno: its numeric ``errno = 28`` field is what identifies it.
    (In a subprocess: HDF5 objects of a file that cannot be flushed may crash the interpreter later.)"""
    from labrig.session.files import _is_enospc

    script = tmp_path / "probe.py"
    script.write_text(ENOSPC_PROBE_SCRIPT.format(tests_dir=str(Path(__file__).parent)))
    out = subprocess.run([sys.executable, str(script), str(tiny_fs)], capture_output=True, text=True, timeout=120)
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    assert len(seen) >= 2, out.stderr[-2000:]
    assert any(e["type"] == "RuntimeError" and e["errno"] is None for e in seen), seen  # h5py's gap
    assert any(e["type"] == "OSError" and e["errno"] == errno.ENOSPC for e in seen), seen
    assert all(e["errno_of"] == errno.ENOSPC and e["is_enospc"] for e in seen), seen
    # the text alone is not the test: a message saying so without an errno is not taken for ENOSPC
    assert not _is_enospc(OSError("No space left on device")) and not _is_enospc(RuntimeError("ENOSPC"))
    assert not _is_enospc(OSError(errno.EIO, "Input/output error, errno = 5"))


def test_no_free_space_at_all_is_one_disk_full_line_and_leaves_no_file(tiny_fs):
    """0 bytes free: the library raises DiskFullError, the CLI prints one line (no "internal error"), exit 1,
    and neither a 0-byte lock nor any other file of the session is left behind."""
    ballast = fill_to_the_last_byte(tiny_fs)
    path = tiny_fs / "none.h5"
    with pytest.raises(DiskFullError) as ei:
        SessionWriter(path, rig_channels())
    assert "disk full" in str(ei.value) and "\n" not in str(ei.value) and "recover" not in str(ei.value)
    assert sorted(p.name for p in tiny_fs.iterdir()) == ["ballast.bin"]
    proc = subprocess.run([sys.executable, "-m", "labrig", "acquire", "--simulate", "--duration", "1", "--output",
                           str(path), "--no-progress"], capture_output=True, text=True, timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1 and len(lines) == 1, proc.stderr
    assert lines[0].startswith("labrig: error: disk full") and "internal error" not in lines[0], lines
    assert sorted(p.name for p in tiny_fs.iterdir()) == ["ballast.bin"]
    ballast.unlink()


def check_outcome_against_the_file(path: Path, message: str) -> None:
    """What a disk-full message says the session was left as must be what the file holds."""
    import re

    closed = re.search(r"was closed with (?:(\d+) of )?the (\d+) samples recorded before", message)
    unclosed = re.search(r"was left unclosed: its journal keeps the (\d+) samples recorded before", message)
    assert bool(closed) != bool(unclosed), message
    if closed:
        in_file = int(closed.group(1) or closed.group(2))
        with open_session(path) as r:
            assert r.status == "failed" and r.n_samples == in_file, (r.status, r.n_samples, message)
            assert "disk full" in r.status_reason
    else:
        try:
            with open_session(path) as r:
                assert r.status in ("interrupted", "recording") and "closed_utc" not in r._file.attrs
        except SessionFormatError as exc:
            assert "labrig recover" in str(exc)
        n = int(unclosed.group(1))
        (path.parent / "ballast.bin").unlink(missing_ok=True)
        assert recover(path)["n_samples"] >= n


def test_a_disk_full_acquisition_says_what_it_left_and_the_file_agrees(tiny_fs):
    """The CLI's disk-full line says "closed with N samples" only for a file closed with N samples."""
    (tiny_fs / "ballast.bin").write_bytes(b"\0" * (1 << 20))
    out = tiny_fs / "full.h5"
    proc = subprocess.run([sys.executable, "-m", "labrig", "acquire", "--simulate", "--fast", "--duration", "600",
                           "--output", str(out), "--no-progress"], capture_output=True, text=True, timeout=120)
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("labrig:")]
    assert proc.returncode == 1 and len(lines) == 1 and "disk full" in lines[0], proc.stderr
    check_outcome_against_the_file(out, lines[0])


OUTCOME_SCRIPT = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, {tests_dir!r})
    from test_session import fill_until_full
    from labrig.errors import DiskFullError
    from pathlib import Path
    n_ok, msg, w = fill_until_full(Path(sys.argv[1]), True, reserve_bytes=0)
    try:
        w.close()
    except DiskFullError:
        pass
    print(json.dumps({{"msg": msg + " — the session " + sys.argv[1] + " " + w.outcome()}}), flush=True)
""")


def test_after_a_real_enospc_the_writer_says_what_it_left_and_the_file_agrees(tiny_fs, tmp_path):
    (tiny_fs / "ballast.bin").write_bytes(b"\0" * (2 << 20))
    path = tiny_fs / "full.h5"
    script = tmp_path / "outcome.py"
    script.write_text(OUTCOME_SCRIPT.format(tests_dir=str(Path(__file__).parent)))
    out = subprocess.run([sys.executable, str(script), str(path)], capture_output=True, text=True, timeout=120)
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    assert line, (out.returncode, out.stderr[-2000:])
    check_outcome_against_the_file(path, json.loads(line[0])["msg"])


# ------------------------------------------------------------------ property: journal replay == direct write

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

MIXED = [ChannelSpec("a", "a_V", "V", 0.5, 1.0, raw_dtype="int16"),
         ChannelSpec("b", "b_A", "A", 2.0, 0.0, raw_dtype="uint16"),
         ChannelSpec("c", "c_bits", "bits", 1.0, 0.0, raw_dtype="uint8")]

ops_strategy = st.lists(
    st.one_of(
        st.tuples(st.just("block"), st.integers(0, 40), st.integers(1, 300)),  # (skip ahead, n)
        st.tuples(st.just("gap"), st.integers(0, 20), st.integers(0, 50)),
        st.tuples(st.just("events"), st.lists(st.integers(0, 10_000), max_size=5), st.just(0)),
    ),
    min_size=1, max_size=25,
)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ops=ops_strategy, crash=st.booleans(), seed=st.integers(0, 2**32 - 1))
def test_property_recover_equals_model(tmp_path_factory, ops, crash, seed):
    rng = np.random.default_rng(seed)
    path = tmp_path_factory.mktemp("prop") / "p.h5"
    model = {"a": [], "b": [], "c": []}
    gaps: list[list[int]] = []
    events: list[int] = []
    n = 0

    def model_gap(first: int, count: int) -> None:
        nonlocal n
        if count <= 0:
            return
        if gaps and gaps[-1][0] + gaps[-1][1] == first:
            gaps[-1][1] += count
        else:
            gaps.append([first, count])
        for k in model:
            model[k].append(np.zeros(count, np.int64))
        n = first + count

    w = SessionWriter(path, MIXED, flush_interval_s=0.01, chunk_samples=64)
    for kind, x, y in ops:
        if kind == "block":
            blk = np.stack([rng.integers(-32768, 32768, y), rng.integers(0, 65536, y), rng.integers(0, 256, y)], 1)
            w.append(n + x, blk)
            model_gap(n, x)
            for i, k in enumerate(model):
                model[k].append(blk[:, i])
            n += y
        elif kind == "gap":
            w.add_gap(n + x, y, reason="test")
            model_gap(n, x + y)
        else:  # events: recorded sample indices, in order
            last = events[-1] if events else 0
            x = sorted(last + v % (n - last) for v in x) if n > last else []
            w.add_events("crank_index", x)
            events.extend(x)
        assert w.n_samples == n
    w.write_truth({"x": np.arange(3.0)}, {"k": "v"})
    if crash:
        w.flush()
        w._file.close()  # the process "dies": no close, journal left behind
        w.journal.close()
        lock_path(path).unlink()
        summary = recover(path)
        assert summary["n_samples"] == n
    else:
        w.close()
    with open_session(path) as r:
        assert r.n_samples == n and r.status == ("interrupted" if crash else "complete")
        raw = r.read(raw=True)
        for k in model:
            exp = np.concatenate(model[k]) if model[k] else np.zeros(0, np.int64)
            np.testing.assert_array_equal(raw[k].astype(np.int64), exp)
            assert raw[k].dtype == np.dtype(r.channels[k].raw_dtype)
        np.testing.assert_array_equal(r.gaps, np.asarray(gaps, np.int64).reshape(-1, 2))
        np.testing.assert_array_equal(r.events(), events)
        np.testing.assert_array_equal(r.truth["x"], np.arange(3.0))
        np.testing.assert_allclose(r.read("a")["a"], raw["a"] * 0.5 + 1.0)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ops=st.lists(st.tuples(st.sampled_from(["append", "skip", "sync"]), st.integers(0, 40)), max_size=30),
       seed=st.integers(0, 2**32 - 1))
def test_whole_chunk_writer_never_shows_samples_it_has_not_written(tmp_path_factory, ops, seed):
    """Chunks of 8: blocks within, across and over several chunks, gaps, syncs in between. The
    datasets' length never covers samples not yet in the file, and after a sync it is all of them."""
    from labrig.session import _ChannelColumns

    rng = np.random.default_rng(seed)
    path = tmp_path_factory.mktemp("cols") / "c.h5"
    with h5py.File(path, "w", libver="latest") as f:
        dss = [f.create_dataset(name, shape=(0,), maxshape=(None,), chunks=(8,), dtype=dt, fillvalue=0)
               for name, dt in (("u", np.uint16), ("i", np.int16))]
        cols = _ChannelColumns(dss)
        model = [np.zeros(0, np.int64), np.zeros(0, np.int64)]
        for op, k in ops:
            if op == "append":
                block = [rng.integers(1, 65536, k), rng.integers(-32768, 0, k)]
                cols.append([block[0].astype(np.uint16), block[1].astype(np.int16)])
                model = [np.concatenate([m, b]) for m, b in zip(model, block)]
            elif op == "skip":
                cols.skip(k)
                model = [np.concatenate([m, np.zeros(k, np.int64)]) for m in model]
            else:
                cols.sync()
                assert all(ds.shape[0] == len(model[0]) for ds in dss)
            assert cols.n == len(model[0])
            for ds, m in zip(dss, model):
                length = ds.shape[0]
                assert length <= len(m)
                np.testing.assert_array_equal(ds[:length].astype(np.int64), m[:length])
        cols.sync()
        for ds, m in zip(dss, model):
            np.testing.assert_array_equal(ds[:].astype(np.int64), m)


def test_block_bigger_than_the_space_left_is_recorded_as_far_as_it_fits(tiny_fs):
    """One block needing more than the space above the reserve: its first samples are recorded, then one error."""
    ballast = tiny_fs / "ballast.bin"
    ballast.write_bytes(b"\x00" * (2 << 20))  # 2 MiB to free before recovering
    path = tiny_fs / "big.h5"
    w = SessionWriter(path, rig_channels(), flush_interval_s=0.0)
    w.reserve_bytes = 1 << 20
    w.append(0, expected_raw(0, 4096))
    big = 400_000  # 4 MB as journal + HDF5 on a 4 MiB file system
    with pytest.raises(DiskFullError) as ei:
        w.append(4096, expected_raw(4096, big))
    assert "disk full" in str(ei.value) and f"labrig recover {path}" in str(ei.value)
    n_ok = w.n_samples
    assert 4096 + 10_000 < n_ok < 4096 + big  # most of what fitted, not nothing
    free = os.statvfs(tiny_fs).f_bavail * os.statvfs(tiny_fs).f_frsize
    assert free >= (1 << 20) - 65536  # the reserve is (nearly) intact: closing works
    w.close()
    with open_session(path) as r:
        assert r.status == "failed" and r.n_samples == n_ok
        np.testing.assert_array_equal(r.read(raw=True)["accel"], expected_raw(0, n_ok)[:, 0])
    ballast.unlink()
    assert recover(path)["n_samples"] == n_ok


# ------------------------------------------------------------------ fsyncs on a timer, the directory fsynced (issue 9 #2)


def test_a_stalled_device_still_gets_its_samples_to_disk_on_the_flush_timer(tmp_path):
    """After the last append nothing calls the writer (the device went silent): within about
    ``flush_interval_s`` the journal is fsynced all the same, and the HDF5 file flushed, so another
    process reads the samples."""
    path = tmp_path / "stall.h5"
    w = SessionWriter(path, rig_channels(), flush_interval_s=0.3)
    fsyncs: list[float] = []
    journal_sync = w.journal.sync

    def observed_sync() -> None:
        fsyncs.append(time.monotonic())  # when the fsync started
        journal_sync()

    w.journal.sync = observed_sync
    w.flush()  # (so that the append below does not itself start a flush)
    w.append(0, expected_raw(0, 1000))
    t_append = time.monotonic()
    deadline = t_append + 5.0
    while not [t for t in fsyncs if t > t_append] and time.monotonic() < deadline:
        time.sleep(0.02)
    try:
        assert [t for t in fsyncs if t > t_append], "nothing was fsynced while the device was silent"
        code = f"from labrig.session import open_session; print(open_session({str(path)!r}).n_samples)"
        seen = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
        assert seen.stdout.strip() == "1000", seen.stderr[-1500:]
    finally:
        w.close()
    assert not [t for t in threading.enumerate() if t.name == "labrig-flush-timer"]


def test_the_directory_is_fsynced_once_the_lock_and_journal_exist(tmp_path):
    """Their names must survive a power loss too: strace shows the directory opened and fsynced after the
    lock and the journal were created, before the writer returns (the process then dies without a close)."""
    strace = shutil.which("strace")
    if strace is None:
        pytest.skip("needs strace")
    path = tmp_path / "d.h5"
    log = tmp_path / "strace.log"
    code = ("import os; from session_data import rig_channels; from labrig.session import SessionWriter; "
            f"SessionWriter({str(path)!r}, rig_channels()); os._exit(0)")
    res = subprocess.run([strace, "-f", "-e", "trace=openat,fsync", "-o", str(log), sys.executable, "-c", code],
                         cwd=Path(__file__).parent, capture_output=True, text=True, timeout=120)
    if res.returncode != 0 and "ptrace" in res.stderr:
        pytest.skip(f"strace not permitted here: {res.stderr.strip()[:200]}")
    assert res.returncode == 0, res.stderr[-2000:]
    lines = log.read_text().splitlines()

    def opened(name: str) -> int:
        return next(i for i, ln in enumerate(lines) if "openat(" in ln and f'"{name}"' in ln)

    created = max(opened(str(lock_path(path))), opened(str(journal_path(path))))
    dir_fds = {ln.rsplit("= ", 1)[1]: i for i, ln in enumerate(lines)
               if "openat(" in ln and f'"{tmp_path}"' in ln and i > created and "= " in ln}
    synced = [i for i, ln in enumerate(lines) for fd, at in dir_fds.items() if ln.split(None, 1)[-1].startswith(f"fsync({fd})") and i > at]
    assert synced, "the directory was not fsynced after the lock and the journal were created"
