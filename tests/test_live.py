"""The live view: envelope decimator, bounded buffers, source, HTTP endpoint and CLI (real server, real
requests, real subprocesses). The headless-browser test is in test_live_browser.py."""
from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from labrig.live import EnvelopeRing, LiveServer, LiveSource
from labrig.live.impacts import NOISE_WINDOW_S
from live_feed import FS, counts_with_impact, simulated_rig

REPO = Path(__file__).resolve().parents[1]


# --- envelope ------------------------------------------------------------------------------------
def test_one_sample_impact_survives_decimation_exactly():
    """A spike one sample wide stays, to the value, in the max (or min) of its bucket, whatever the
    block boundaries; every bucket equals the min/max of its samples computed directly."""
    rng = np.random.default_rng(3)
    n = 41_000
    x = np.sin(np.arange(n) / 300.0) + 0.1 * rng.standard_normal(n)
    y = np.cos(np.arange(n) / 50.0)
    x[12_345] = 500.0  # one-sample impacts, up and down
    x[30_001] = -321.5
    values = np.column_stack([x, y])
    ring = EnvelopeRing(2, window_samples=n, max_points=400)  # ~103 samples per bucket
    pos = 0
    for size in rng.integers(1, 900, size=10_000):
        if pos >= n:
            break
        ring.push(pos, values[pos:pos + size])
        pos += int(size)
    env = ring.since(-1)
    B = ring.bucket_samples
    assert B > 50
    k = 12_345 // B
    i = int(np.flatnonzero(env.bucket == k)[0])
    assert env.hi[i, 0] == 500.0
    j = int(np.flatnonzero(env.bucket == 30_001 // B)[0])
    assert env.lo[j, 0] == -321.5
    # independent derivation: the min/max of each complete bucket of the samples
    full = n // B
    direct_hi = values[:full * B].reshape(full, B, 2).max(axis=1)
    direct_lo = values[:full * B].reshape(full, B, 2).min(axis=1)
    sel = np.isin(env.bucket, np.arange(full))
    np.testing.assert_array_equal(env.hi[sel], direct_hi[env.bucket[sel]])
    np.testing.assert_array_equal(env.lo[sel], direct_lo[env.bucket[sel]])
    # all other buckets stay on the sine's scale: the spikes are where they happened, nowhere else
    others = np.ones(len(env.bucket), dtype=bool)
    others[[i, j]] = False
    assert np.nanmax(np.abs(env.hi[others, 0])) < 2 and np.nanmax(np.abs(env.lo[others, 0])) < 2


def test_envelope_gap_and_incremental_reads():
    ring = EnvelopeRing(1, window_samples=1000, max_points=100)  # 10 samples per bucket
    ring.push(0, np.arange(50.0))
    ring.push(95, np.full(20, 7.0))  # samples 50..94 lost: buckets 5..8 hold nothing
    env = ring.since(-1)
    np.testing.assert_array_equal(env.bucket, np.arange(12))
    assert np.isnan(env.hi[5:9]).all()
    assert env.lo[9, 0] == 7.0 and env.hi[4, 0] == 49.0
    last = ring.last_bucket
    ring.push(115, np.full(3, -2.0))  # into the partly filled bucket 11 and no further
    newer = ring.since(last)
    np.testing.assert_array_equal(newer.bucket, [11])
    assert newer.lo[0, 0] == -2.0 and newer.hi[0, 0] == 7.0
    ring.push(100, np.full(5, 99.0))  # already pushed: ignored
    assert np.nanmax(ring.since(-1).hi) == 49.0


def test_ring_memory_stays_bounded_for_an_hour():
    """An hour of samples (14.75 million) leaves the ring's size, its number of buckets and its
    content bounded by the window: the last window is all it holds."""
    window = int(10 * FS)
    ring = EnvelopeRing(4, window_samples=window, max_points=1500)
    size0, nb = ring.nbytes, ring.n_buckets
    block = np.tile(np.arange(4096.0)[:, None], (1, 4))
    hour = int(3600 * FS)
    for first in range(0, hour, 4096):
        ring.push(first, block + first)
    assert ring.nbytes == size0 and ring.n_buckets == nb
    env = ring.since(-1)
    assert len(env.bucket) == nb
    assert env.bucket[-1] == (ring.next_sample - 1) // ring.bucket_samples
    # the oldest bucket held is within one window (+ the filling bucket) of the end
    assert (ring.next_sample - env.bucket[0] * ring.bucket_samples) <= window + 2 * ring.bucket_samples
    # the values are those of the last samples: value = sample index in this feed
    assert env.hi[-1, 0] == ring.next_sample - 1


# --- source --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def rig():
    return simulated_rig()


def _feed(source, signals, specs, seconds, *, impact_sample=None, amplitude=0.0, hole=None, block=512):
    n_total = int(seconds * FS)
    for first in range(0, n_total, block):
        raw = counts_with_impact(signals, specs, first, block, impact_sample, amplitude)
        valid = np.ones(block, dtype=bool)
        if hole is not None:
            lo, hi = max(hole[0], first), min(hole[1], first + block)
            if hi > lo:
                valid[lo - first:hi - first] = False
                raw[lo - first:hi - first] = 0
        source.block(first, raw, valid)
        source.drain()
    return first + block  # samples fed (whole blocks)


def test_source_marks_injected_impact_counts_revolutions_and_gaps(rig):
    signals, specs = rig
    source = LiveSource(window_s=10.0)
    source.begin(specs)
    impact = int(3.1 * FS)
    hole = (int(4.0 * FS), int(4.0 * FS) + 300)
    n = _feed(source, signals, specs, 6.0, impact_sample=impact, amplitude=4000.0, hole=hole)
    snap = source.snapshot()
    assert snap["stats"]["n_samples"] == n
    # the injected impact: found within 3 ms, its peak at the injected amplitude (the burst is added to the
    # rig's own acceleration, so the peak may differ by that)
    near = [(t, p) for t, p, _ in snap["impacts"] if abs(t - impact / FS) < 0.003]  # a transient: [t, peak, impact?]
    assert len(near) == 1 and abs(near[0][1]) > 3500
    # the envelope holds the burst's peak in its bucket
    accel = [c["name"] for c in snap_channels(source)].index("accel")
    B = source.ring.bucket_samples
    i = impact // B - snap["envelope"]["first_bucket"]
    assert snap["envelope"]["hi"][accel][i] > 3500
    # revolutions: one per rising edge of the index bit, counted independently from the raw digital word
    word = signals.counts(0, n)[:, 4]
    bit = word & 1
    edges = np.flatnonzero((bit[1:] == 1) & (bit[:-1] == 0)) + 1
    edges = edges[~((edges >= hole[0]) & (edges < hole[1]))]
    edges = edges[edges != hole[1]] if bit[hole[1] - 1] == 1 else edges  # an edge cannot be seen across the hole
    assert snap["stats"]["revolutions"] == len(edges) + (1 if bit[0] == 1 else 0)
    # every impact of a complete revolution is counted in it: the per-revolution counts add up
    revs = snap["revolutions"]
    t_first = revs[0]["t_s"]
    assert sum(r["impacts"] for r in revs) == sum(imp for t, _, imp in snap["impacts"] if t >= t_first)
    # crank speed in rpm near the nominal 277
    assert 260 < snap["stats"]["crank_rpm"] < 295
    # the hole is a gap of its length, in seconds
    assert snap["stats"]["gaps"] == 1
    assert snap["gaps"] == [[pytest.approx(hole[0] / FS), pytest.approx((hole[1] - hole[0]) / FS)]]
    assert json.dumps(snap, allow_nan=False)  # JSON without NaN: the browser parses it


def snap_channels(source):
    return source.meta()["channels"]


def test_source_impacts_need_the_noise_floor_first(rig):
    """No impact is reported before the detector has measured the noise (NOISE_WINDOW_S), and the
    source drops display blocks instead of blocking the recorder when nobody drains it."""
    signals, specs = rig
    source = LiveSource(window_s=5.0)
    source.begin(specs)
    _feed(source, signals, specs, NOISE_WINDOW_S * 0.5, impact_sample=int(0.2 * FS), amplitude=4000.0)
    assert source.snapshot()["impacts"] == []
    from labrig.live import source as source_mod

    raw = signals.counts(0, 1024)
    fit = int(source_mod.QUEUE_S * FS) // 1024
    for i in range(fit + 5):
        source.block(10_000 + 1024 * i, raw)
    assert source.dropped_blocks == 5 and source.queued_samples == fit * 1024
    assert any("fell behind" in w for w in source.snapshot()["warnings"])


# --- HTTP ----------------------------------------------------------------------------------------
def _get(url, host=None):
    req = urllib.request.Request(url, headers={"Host": host} if host else {})
    with urllib.request.urlopen(req, timeout=10) as r:
        return r.status, r.headers.get("Content-Type"), r.read()


def test_http_endpoint_serves_page_meta_and_incremental_data(rig):
    signals, specs = rig
    source = LiveSource(window_s=4.0)
    source.begin(specs)
    _feed(source, signals, specs, 5.0)
    with LiveServer(source, 0) as server:
        assert server._server.server_address[0] == "127.0.0.1"
        assert server.url == f"http://127.0.0.1:{server.port}/"
        status, ctype, body = _get(server.url)
        assert status == 200 and ctype.startswith("text/html") and b'src="/live.js"' in body
        assert b"http://" not in body and b"https://" not in body  # nothing fetched from elsewhere
        status, ctype, js = _get(server.url + "live.js")
        assert ctype.startswith("text/javascript") and b"/api/data" in js and b"MIT" in js
        meta = json.loads(_get(server.url + "api/meta")[2])
        assert [(c["name"], c["units"]) for c in meta["channels"]] == [
            ("accel", "m/s^2"), ("tach", "rpm"), ("current", "A"), ("strain_bridge", "V")]
        full = json.loads(_get(server.url + "api/data?since=-1")[2])
        assert len(full["envelope"]["lo"][0]) == meta["n_buckets"]
        fed = -(-int(5.0 * FS) // 512) * 512
        assert full["t_end_s"] == pytest.approx(fed / FS)
        last = full["last_bucket"]
        _feed_more(source, signals, specs, fed, 2048)
        newer = json.loads(_get(server.url + f"api/data?since={last}")[2])
        assert newer["envelope"]["first_bucket"] == last
        B = source.ring.bucket_samples
        assert newer["last_bucket"] == (fed + 2048 - 1) // B
        assert len(newer["envelope"]["hi"][0]) == newer["last_bucket"] - last + 1 < meta["n_buckets"] / 5
        for path, code in (("api/data?since=x", 400), ("nothing", 404)):
            with pytest.raises(urllib.error.HTTPError) as err:
                _get(server.url + path)
            assert err.value.code == code
        with pytest.raises(urllib.error.HTTPError) as err:  # DNS rebinding: a foreign Host is refused
            _get(server.url + "api/data", host=f"evil.example:{server.port}")
        assert err.value.code == 403
    with pytest.raises(OSError):  # closed: the port is free again and nothing answers
        _get(server.url + "api/meta")


def _feed_more(source, signals, specs, first, n):
    source.block(first, signals.counts(first, n))
    source.drain()


# --- CLI -----------------------------------------------------------------------------------------
def _labrig(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "labrig", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=kw.pop("cwd", None), **kw)


def _url_from(stream, timeout=60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = stream.readline()
        if line.startswith("live view: "):
            return line.split("live view: ", 1)[1].strip()
        if not line:
            break
    raise AssertionError("no 'live view: URL' line")


def _poll_until(url, predicate, timeout=60.0):
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        try:
            last = json.loads(_get(url + "api/data?since=-1")[2])
            if predicate(last):
                return last
        except OSError:
            pass
        time.sleep(0.2)
    raise AssertionError(f"condition not met; last answer {str(last)[:300]}")


def test_cli_acquire_live_serves_the_recording(tmp_path):
    out = tmp_path / "live.h5"
    proc = _labrig("acquire", "--duration", "3", "--live", "--live-port", "0", "-o", str(out))
    try:
        url = _url_from(proc.stderr)
        assert url.startswith("http://127.0.0.1:")
        snap = _poll_until(url, lambda d: d.get("ready") and d["stats"]["n_samples"] > 2000)
        assert snap["status"] == "recording" and snap["stats"]["revolutions"] >= 1
        final = _poll_until(url, lambda d: d["status"] != "recording", timeout=30)
        assert final["status"] == "complete"
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0, stderr
    from labrig.session import open_session

    with open_session(out) as s:
        assert s.status == "complete" and s.n_samples == final["stats"]["n_samples"] == int(round(3 / 0.000244))


@pytest.mark.slow
@pytest.mark.ci_step  # 5-11 s of subprocesses: CI runs it as a step of its own (.ci/run)
def test_cli_view_follows_a_session_another_process_records(tmp_path):
    """``labrig view`` in one process follows what ``labrig acquire`` records in another (SWMR): the
    samples grow while it records, and the view shows the end status once the recorder stops."""
    out = tmp_path / "rec.h5"
    rec = _labrig("acquire", "--duration", "120", "-o", str(out))  # stopped by SIGTERM below
    view = None
    try:
        deadline = time.monotonic() + 120
        while not out.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        view = _labrig("view", str(out), "--live-port", "0")
        url = _url_from(view.stderr, timeout=120)
        first = _poll_until(url, lambda d: d.get("ready") and d["stats"]["n_samples"] > 0)
        assert first["status"] == "recording"
        later = _poll_until(url, lambda d: d["stats"]["n_samples"] > first["stats"]["n_samples"] + 2000)
        assert later["t_end_s"] > first["t_end_s"] and later["status"] == "recording"
        rec.send_signal(signal.SIGTERM)
        assert rec.wait(timeout=60) == 1  # an interrupted recording: complete file, exit 1
        done = _poll_until(url, lambda d: d["status"] != "recording", timeout=60)
        assert done["status"] == "interrupted"
        from labrig.session import open_session

        with open_session(out) as s:
            assert done["stats"]["n_samples"] == s.n_samples > later["stats"]["n_samples"]
        said = view.stderr.readline()  # the viewer says so, and stays open
        assert "recording interrupted" in said and "Ctrl-C" in said
        time.sleep(0.5)
        assert view.poll() is None
        view.send_signal(signal.SIGINT)
        _, stderr = view.communicate(timeout=20)
        assert view.returncode == 0, stderr
    finally:
        for p in (rec, view):
            if p is not None and p.poll() is None:
                p.kill()


def test_cli_live_port_taken_and_bad_combinations(tmp_path):
    """Usage errors are one line and exit 2 (typer's CliRunner: the real CLI, in-process)."""
    from typer.testing import CliRunner

    from labrig.cli import app

    runner = CliRunner()
    sample = REPO / "sample_data" / "sim_277rpm_1mm_steel-5mm.h5"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        res = runner.invoke(app, ["view", str(sample), "--live-port", str(port)])
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and f"127.0.0.1:{port}" in lines[0] and "--live-port" in lines[0]
    res = runner.invoke(app, ["replay", str(sample), "--pty", "--live"])
    assert res.exit_code == 2 and "--to" in res.output
    res = runner.invoke(app, ["view", str(tmp_path / "none.h5")])
    assert res.exit_code == 2 and "no such session file" in res.output and "Traceback" not in res.output
    res = runner.invoke(app, ["view", str(sample), "--window", "0"])
    assert res.exit_code == 2 and "--window" in res.output


def test_cli_replay_live_shows_the_reacquisition(tmp_path):
    sample = REPO / "sample_data" / "sim_277rpm_1mm_steel-5mm.h5"
    out = tmp_path / "copy.h5"
    proc = _labrig("replay", str(sample), "--to", str(out), "--rate", "real", "--live", "--live-port", "0")
    try:
        url = _url_from(proc.stderr)
        final = _poll_until(url, lambda d: d.get("status") == "complete", timeout=60)
        assert final["stats"]["n_samples"] == 4098
        proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0 and out.exists()


def test_a_revolution_is_complete_only_once_the_detector_has_reported_up_to_its_end(rig):
    """The detector reports an impact ~2 s after it: an ended revolution it has not reached yet is still
    counting (drawn shaded), not a revolution with fewer (or zero) impacts."""
    signals, specs = rig
    source = LiveSource(window_s=10.0)
    source.begin(specs)
    _feed(source, signals, specs, 6.0)
    snap = source.snapshot()
    revs = snap["revolutions"]
    final_s = source._detect.final_up_to() / FS
    ends = [r["t_s"] for r in revs[1:]]
    assert final_s < snap["t_end_s"] - 0.5  # the detector lags the data (the case this is about)
    for r, end in zip(revs, ends):
        assert r["complete"] == (end <= final_s + 1e-9), (r, end, final_s)
    assert any(not r["complete"] for r, end in zip(revs, ends)), "an ended revolution past the detector"
    assert not revs[-1]["complete"]
    # every impact before the detector's horizon is in a complete revolution's count
    t_first = revs[0]["t_s"]
    done = [r for r in revs if r["complete"]]
    horizon = ends[len(done) - 1]
    assert sum(r["impacts"] for r in done) == sum(imp for t, _, imp in snap["impacts"] if t_first <= t < horizon)


def test_the_live_view_counts_impacts_as_the_analysis_does(tmp_path):
    """One number, one count: the live view's impacts (complete revolutions) are the analysis' impacts, not
    every transient the detector reports (it once marked ~3 per revolution where the analysis finds 1)."""
    from labrig.acquisition import acquire
    from labrig.analysis.impact_counts import impact_counts
    from labrig.analysis.pipeline import analyse_session
    from labrig.live.tail import SessionTailer

    path = tmp_path / "s.h5"
    acquire(simulate=True, duration_s=8.0, output=path, rate="max", handle_signals=False)
    source = LiveSource(window_s=10.0).start()  # its worker drains what the tailer queues
    tailer = SessionTailer(path, source, poll_s=0.01)
    tailer.start()
    tailer.join(30)
    assert not tailer.is_alive()
    source.stop()
    source.drain()
    snap = source.snapshot()
    analysis = analyse_session(path)
    counts = impact_counts(analysis)
    done = [r for r in snap["revolutions"] if r["complete"]]
    live_rate = sum(r["impacts"] for r in done) / len(done)
    assert len(done) >= 20
    assert counts.per_revolution == pytest.approx(1.0, abs=0.1)  # the simulated rig: one impact per revolution
    assert live_rate == pytest.approx(counts.per_revolution, abs=0.1), (live_rate, counts.describe())
    assert snap["stats"]["impacts"] == sum(r["impacts"] for r in done)
    # the recording ended: the detector gave up what it held back, so only the revolution the last pulse opened
    # is still counting (the last ~2 s stayed "counting" before) and the live total is the analysis' own
    assert snap["status"] == "complete"
    assert [r["complete"] for r in snap["revolutions"]].count(False) == 1, snap["revolutions"][-8:]
    assert snap["stats"]["impacts"] == counts.in_complete_revolutions, (snap["stats"], counts.describe())
    transients = len(snap["impacts"])
    assert transients > sum(imp for _, _, imp in snap["impacts"])  # the minor ones are there, marked minor


def test_the_live_detector_reports_held_back_transients_at_finish_and_restarts_after_it():
    """finish() gives up what the detector held back; data given after it is detected, not swallowed."""
    from labrig.live.impacts import impact_detector

    rng = np.random.default_rng(1)

    def block(n, at):
        x = rng.normal(0.0, 1.0, n)
        for a in at:
            x[a:a + 200] += 80 * np.exp(-np.arange(200) / 40) * np.sin(0.9 * np.arange(200))
        return x

    detect = impact_detector(1 / 0.000244)
    first = detect(0, block(8192, [3000, 7000]))[0]
    held = detect.finish()[0]
    assert sorted(np.concatenate([first, held]).tolist()) == pytest.approx([3000, 7000], abs=8)
    assert detect.final_up_to() == 8192 and detect.finish()[0].size == 0  # a second finish(): nothing twice
    after = np.concatenate([detect(8192, block(8192, [2000]))[0], detect.finish()[0]])
    assert after.tolist() == pytest.approx([10192], abs=8) and detect.final_up_to() == 16384
