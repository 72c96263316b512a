"""Acquisition benchmarks: ingest throughput, CPU share at real time, memory over a long session.

Run: ``.venv/bin/python benchmarks/bench_acquisition.py [--only ingest,cpu,memory] [--long] [--profile]``

* **ingest** — ``labrig.acquisition.acquire(simulate=True, rate="max")`` (simulator → wire bytes →
  StreamDecoder → aligner → SessionWriter with journal, SWMR and ground truth), ``--seconds`` of
  data (default 600 s = 2 459 016 samples x 5 channels), beside bare h5py appending the same data in
  the same blocks (2048 samples = the simulator's rate=max batch, uint16, one resizable chunked
  (n, 5) dataset, chunks of 4096 samples) in the same run. Median of ``--repeats``; channel-samples
  per second; target ratio acquisition / bare h5py >= 0.40. Printed: end to end (the whole
  ``acquire()`` call: open, identify, stream, ground truth, close); the streaming phase alone
  (first to last progress report, no setup, truth or close; on 10x the data when the run is too
  short for two reports) — the ingest rate proper; the same chain without the simulator's physics and without ground truth
  (``labrig.replay.replay_to`` of a plain session over ``replay://``); and the simulator's physics
  alone (``RigSignals.counts`` in the device's 2048-sample blocks), the ceiling for sim:// ingest.
  For transparency also bare h5py in 16 384-sample blocks (labrig's HDF5 write size: it writes
  each channel by whole chunks of 16 384 samples): a stricter reference than the device's blocks;
  and a table of both ratios against bare h5py in blocks of 1024 to 65 536 samples, since the
  baseline's speed depends mostly on its block size.
* **cpu** — CPU time / wall time of the acquiring process while it records at real time
  (4098 Hz, 5 channels) for ``--cpu-seconds`` (default 10 s), median of 3, measured between the
  first and the last progress report (the streaming phase) and for the whole call. Two set-ups:
  ``sim://`` (the simulator runs *in the acquiring process*, so its share is included) and a pty
  served by a ``labrig simulate-device`` subprocess (acquiring process only; the simulator's own
  share is measured separately on its pid with psutil). Target <= 2 % of one core.
* **memory** — RSS (psutil, every ``--rss-interval`` s, default 0.2 s: a 10 min run lasts only seconds) while recording ``--memory-minutes`` of data
  (default 10 min = 2.46 M samples) at rate=max; ``--long`` records 1 h (14.75 M samples). Prints
  start, middle, end and max of the streaming phase, the slope (MB per hour of data) and the peak
  of the finishing phase (ground truth, close) separately.
* ``--profile`` — cProfile of one ingest run and of one real-time pty run, all threads, top
  functions by own time (percent of the profiled total) — where the time goes.

No assertions: figures are printed.
"""
from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import psutil

from _timing import median_time  # benchmarks/ is on sys.path when run as a script
from labrig.acquisition import Acquisition, acquire
from labrig.drivers import protocol
from labrig.drivers.daq import DaqDevice
from labrig.drivers.simulator import RigSignals, SimConfig
from labrig.replay import replay_to
from labrig.session import ChannelSpec, SessionWriter

SAMPLE_PERIOD_S = 244e-6
N_CHANNELS = 5
BLOCK = 64 * 32  # samples per produce() of the simulator at rate=max (64 frames of 32)
CHUNK = 4096
WRITE_BLOCK = 1 << 14  # labrig's HDF5 write size: one chunk of each channel


def _n(seconds: float) -> int:
    return int(round(seconds / SAMPLE_PERIOD_S))


class _Timeline:
    """Progress callback recording (wall, process CPU, samples, extra()) at every report."""

    def __init__(self, extra=None) -> None:
        self.rows: list[tuple[float, float, int, float]] = []
        self.extra = extra

    def __call__(self, p) -> None:
        self.rows.append((time.monotonic(), time.process_time(), p.n_samples, self.extra() if self.extra else 0.0))

    def streaming(self) -> tuple[float, float, int, float]:
        """(wall s, CPU s, samples, extra delta) between the first and the last report."""
        (w0, c0, n0, e0), (w1, c1, n1, e1) = self.rows[0], self.rows[-1]
        return w1 - w0, c1 - c0, n1 - n0, e1 - e0


# --- ingest --------------------------------------------------------------------------------------
def bare_h5py(path: Path, data: np.ndarray, block: int = BLOCK) -> float:
    t0 = time.perf_counter()
    with h5py.File(path, "w", libver=("v110", "v110")) as f:
        ds = f.create_dataset("x", shape=(0, N_CHANNELS), maxshape=(None, N_CHANNELS), chunks=(CHUNK, N_CHANNELS),
                              dtype=np.uint16)
        n = 0
        for i in range(0, len(data), block):
            b = data[i:i + block]
            ds.resize((n + len(b), N_CHANNELS))
            ds[n:n + len(b)] = b
            n += len(b)
        f.flush()
    return time.perf_counter() - t0


def bare_h5py_per_channel(path: Path, data: np.ndarray, block: int = BLOCK) -> float:
    """The session's layout (one resizable 1-D dataset per channel), bare: the same blocks, no journal."""
    t0 = time.perf_counter()
    with h5py.File(path, "w", libver=("v110", "v110")) as f:
        dss = [f.create_dataset(f"c{k}", shape=(0,), maxshape=(None,), chunks=(CHUNK,), dtype=np.uint16)
               for k in range(N_CHANNELS)]
        n = 0
        for i in range(0, len(data), block):
            b = data[i:i + block]
            for k, ds in enumerate(dss):
                ds.resize((n + len(b),))
                ds[n:n + len(b)] = b[:, k]
            n += len(b)
        f.flush()
    return time.perf_counter() - t0


def one_acquire(path: Path, n: int) -> tuple[float, tuple[float, float, int, float], object]:
    tl = _Timeline()
    t0 = time.perf_counter()
    result = acquire(simulate=True, rate="max", n_samples=n, output=path, handle_signals=False, progress=tl)
    return time.perf_counter() - t0, tl.streaming() if len(tl.rows) >= 2 else (float("nan"),) * 4, result


def _median_run_time(tmp: Path, stem: str, repeats: int, run, n: int | None = None) -> float:
    """Median wall time (s) of ``run(path)`` on a fresh ``tmp/stem*.h5`` each time (deleted afterwards).

    With ``n``, a result with gaps or another sample count than ``n`` is reported.
    """
    paths = iter(tmp / f"{stem}{r}.h5" for r in range(repeats))

    def once() -> None:
        path = next(paths)
        res = run(path)
        if n is not None and (res.gaps or res.n_samples != n):
            print(f"   note: {stem} run {path.name}: {res.n_samples} samples, gaps {res.gaps[:3]}")
        path.unlink(missing_ok=True)

    return median_time(once, repeats, setup=os.sync)  # no run pays for the write-back of the one before


def bench_ingest(seconds: float, repeats: int, tmp: Path) -> None:
    n = _n(seconds)
    print(f"== ingest: {seconds:g} s of data = {n} samples x {N_CHANNELS} channels, median of {repeats}")
    acquire(simulate=True, rate="max", n_samples=4096, output=tmp / "warm.h5", handle_signals=False)  # model cache
    data = RigSignals(SimConfig()).counts(0, n)
    bare, e2e, stream = [], [], []
    for r in range(repeats):
        os.sync()  # untimed: no run pays for the write-back of the one before (an fsync at close would)
        bare.append(bare_h5py(tmp / f"bare{r}.h5", data))
        os.sync()
        t, (w, _, ns, _), result = one_acquire(tmp / f"acq{r}.h5", n)
        e2e.append(t)
        if ns > 0:
            stream.append(ns / w)
        if result.gaps or result.n_samples != n:
            print(f"   note: run {r}: {result.n_samples} samples, gaps {result.gaps[:3]}, overrun {result.overrun_samples}")
        for p in (tmp / f"bare{r}.h5", tmp / f"acq{r}.h5"):
            p.unlink(missing_ok=True)
    t_per_channel = _median_run_time(tmp, "barepc", repeats, lambda path: bare_h5py_per_channel(path, data))
    t_coalesced = _median_run_time(tmp, "barec", repeats, lambda path: bare_h5py(path, data, block=WRITE_BLOCK))
    rate_coalesced = n * N_CHANNELS / t_coalesced
    rate_bare = n * N_CHANNELS / statistics.median(bare)
    rate_pc = n * N_CHANNELS / t_per_channel
    rate_e2e = n * N_CHANNELS / statistics.median(e2e)
    print(f"   bare h5py, {BLOCK}-sample blocks          {rate_bare:12.3e} ch-samples/s  ({statistics.median(bare) * 1e3:7.1f} ms)")
    print(f"   bare h5py, session layout (1-D per channel) {rate_pc:12.3e} ch-samples/s  "
          f"({t_per_channel * 1e3:7.1f} ms)   ratio {rate_pc / rate_bare:5.3f}")
    print(f"   acquire() end to end                  {rate_e2e:12.3e} ch-samples/s  ({statistics.median(e2e) * 1e3:7.1f} ms)"
          f"   ratio {rate_e2e / rate_bare:5.3f}")
    print(f"   bare h5py, {WRITE_BLOCK}-sample blocks (labrig's HDF5 write size) {rate_coalesced:12.3e} ch-samples/s  "
          f"({t_coalesced * 1e3:7.1f} ms)   ratio {rate_coalesced / rate_bare:5.3f}")
    if len(stream) < repeats:  # runs too short for two progress reports (0.25 s apart): measure on 10x the data
        stream = []
        for r in range(repeats):
            _, (w, _, ns, _), _ = one_acquire(tmp / f"acq_long{r}.h5", 10 * n)
            (tmp / f"acq_long{r}.h5").unlink(missing_ok=True)
            if ns > 0:
                stream.append(ns / w)
        label = f"streaming phase only ({10 * seconds:g} s of data)"
    else:
        label = "streaming phase only"
    if stream:
        rate_stream = statistics.median(stream) * N_CHANNELS
        print(f"   acquire() {label:<27} {rate_stream:12.3e} ch-samples/s"
              f"                 ratio {rate_stream / rate_bare:5.3f}  ({rate_stream / rate_coalesced:5.3f} of {WRITE_BLOCK}-sample blocks)")
    # the same chain without the simulator's physics and without ground truth: replay:// of a plain session
    plain = tmp / "plain.h5"
    _plain_session(plain, data)
    t_rep = _median_run_time(tmp, "rep", repeats, lambda path: replay_to(plain, path, rate="max", handle_signals=False), n)
    rate_rep = n * N_CHANNELS / t_rep
    print(f"   replay_to(rate=max) end to end        {rate_rep:12.3e} ch-samples/s  ({t_rep * 1e3:7.1f} ms)"
          f"   ratio {rate_rep / rate_bare:5.3f}   (no physics, no truth)")
    # labrig's own share: the device's bytes made beforehand (hardware costs the host nothing), then
    # transport read -> decoder -> reader thread -> queue -> writer (journal + HDF5) -> closed session
    wire = protocol.encode_data_frames(0, 0, data, 32)
    ident = {k: v for k, v in RigSignals(SimConfig()).identification().items() if k != "simulation"}
    t_pre = _median_run_time(tmp, "pre", repeats, lambda path: Acquisition(
        DaqDevice(_BytesLink(wire), url="bytes://", identification=ident), path, n_samples=n, handle_signals=False).run(), n)
    rate_pre = n * N_CHANNELS / t_pre
    print(f"   device bytes pre-encoded -> session   {rate_pre:12.3e} ch-samples/s  ({t_pre * 1e3:7.1f} ms)"
          f"   ratio {rate_pre / rate_bare:5.3f}   (labrig's share: decode + threads + journal + HDF5)")
    sig = RigSignals(SimConfig())
    sig.prepare()
    sig.counts(0, BLOCK)
    t_sim = median_time(lambda: [sig.counts(i, min(BLOCK, n - i)) for i in range(0, n, BLOCK)], repeats)  # device blocks
    rate_sim = n * N_CHANNELS / t_sim
    print(f"   simulator physics alone (RigSignals.counts) {rate_sim:12.3e} ch-samples/s"
          f"                 ratio {rate_sim / rate_bare:5.3f} = ceiling for sim:// ingest")
    # the ratio depends on the block size bare h5py is given: show where 0.40 is crossed
    print("   the ratios against bare h5py in blocks of other sizes (same data, same run):")
    for block in (1024, BLOCK, 4096, WRITE_BLOCK, 1 << 16):
        t_block = _median_run_time(tmp, f"bareb{block}_", repeats, lambda path: bare_h5py(path, data, block=block))
        rate_block = n * N_CHANNELS / t_block
        streaming = f"streaming {rate_stream / rate_block:5.3f}" if stream else ""
        print(f"     {block:6d}-sample blocks {rate_block:12.3e} ch-samples/s   end to end {rate_e2e / rate_block:5.3f}"
              f"   {streaming}")
    print(f"   target ratio >= 0.40; real time is {4098 * N_CHANNELS:.3e} ch-samples/s "
          f"(end to end = {rate_e2e / (4098 * N_CHANNELS):.0f} x real time)")


class _BytesLink:
    """A transport over bytes already received (pyserial's read / in_waiting / write / close)."""

    def __init__(self, data: bytes) -> None:
        self.data, self.pos, self.timeout = memoryview(data), 0, 0.0

    @property
    def in_waiting(self) -> int:
        return min(len(self.data) - self.pos, 1 << 16)

    def read(self, size: int = 1) -> bytes:
        out = bytes(self.data[self.pos:self.pos + size])
        self.pos += len(out)
        if not out:
            time.sleep(0.001)
        return out

    def write(self, data: bytes) -> int:
        return len(data)

    def close(self) -> None:
        pass


def _plain_session(path: Path, data: np.ndarray) -> None:
    """A non-simulated session holding ``data`` (so a replay of it computes no ground truth)."""
    sim = RigSignals(SimConfig())
    chans = []
    for desc in [s.describe() for s in sim.sensors] + [sim.digital.describe()]:
        chans.append(ChannelSpec(**desc))
    cond = {"speed_rpm": 277.0, "clearance_mm": 1.0, "coupler": "steel-5mm"}
    with SessionWriter(path, chans, conditions=cond, journal=False) as w:
        for i in range(0, len(data), 1 << 16):
            w.append(i, data[i:i + (1 << 16)])


# --- CPU share at real time ----------------------------------------------------------------------
def _cpu_in_process(seconds: float, tmp: Path, r: int) -> tuple[float, float]:
    tl = _Timeline()
    w0, c0 = time.monotonic(), time.process_time()
    acquire(simulate=True, rate="real", duration_s=seconds, output=tmp / f"cpu{r}.h5", handle_signals=False, progress=tl)
    whole = (time.process_time() - c0) / (time.monotonic() - w0)
    w, c, _, _ = tl.streaming()
    (tmp / f"cpu{r}.h5").unlink(missing_ok=True)
    return c / w, whole


def _serve_pty(duration_s: float) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([sys.executable, "-m", "labrig", "simulate-device", "--duration", f"{duration_s:g}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    tty = proc.stdout.readline().strip()
    if not tty.startswith("/dev/"):
        proc.kill()
        raise RuntimeError(f"simulate-device did not announce a tty: {proc.stderr.read()}")
    return proc, tty


def _cpu_pty(seconds: float, tmp: Path, r: int) -> tuple[float, float, float]:
    proc, tty = _serve_pty(seconds + 30)
    try:
        sim = psutil.Process(proc.pid)
        tl = _Timeline(extra=lambda: sum(sim.cpu_times()[:2]))
        w0, c0 = time.monotonic(), time.process_time()
        acquire(tty, duration_s=seconds, output=tmp / f"pty{r}.h5", handle_signals=False, progress=tl)
        whole = (time.process_time() - c0) / (time.monotonic() - w0)
        w, c, _, sim_cpu = tl.streaming()
    finally:
        proc.kill()
        proc.wait()
    (tmp / f"pty{r}.h5").unlink(missing_ok=True)
    return c / w, whole, sim_cpu / w


def bench_cpu(seconds: float, repeats: int, tmp: Path) -> None:
    print(f"== CPU share of one core, real time (4098 Hz, {N_CHANNELS} channels), {seconds:g} s per run, median of {repeats}")
    acquire(simulate=True, rate="max", n_samples=4096, output=tmp / "warm2.h5", handle_signals=False)
    inproc = [_cpu_in_process(seconds, tmp, r) for r in range(repeats)]
    print(f"   sim:// (simulator in the acquiring process)  streaming {100 * statistics.median(x[0] for x in inproc):5.2f} %"
          f"   whole call {100 * statistics.median(x[1] for x in inproc):5.2f} %   runs "
          + ", ".join(f"{100 * x[0]:.2f}" for x in inproc))
    pty = [_cpu_pty(seconds, tmp, r) for r in range(repeats)]
    print(f"   pty (simulator in a subprocess), acquiring process only  streaming {100 * statistics.median(x[0] for x in pty):5.2f} %"
          f"   whole call {100 * statistics.median(x[1] for x in pty):5.2f} %   runs " + ", ".join(f"{100 * x[0]:.2f}" for x in pty))
    print(f"   simulator subprocess (pty server) alone           {100 * statistics.median(x[2] for x in pty):5.2f} %")
    print("   target <= 2 % (acquiring process)")


# --- memory --------------------------------------------------------------------------------------
def bench_memory(minutes: float, interval_s: float, tmp: Path) -> None:
    n = _n(60 * minutes)
    print(f"== memory: {minutes:g} min of data = {n} samples at rate=max, RSS every {interval_s:g} s")
    me = psutil.Process()
    samples: list[tuple[float, int]] = []  # (t, rss)
    reports: list[tuple[float, int]] = []  # (t, n_samples) of the progress reports
    stop = threading.Event()

    def sampler() -> None:
        while not stop.is_set():
            samples.append((time.monotonic(), me.memory_info().rss))
            stop.wait(interval_s)

    acquire(simulate=True, rate="max", n_samples=4096, output=tmp / "warm3.h5", handle_signals=False)
    rss_before = me.memory_info().rss
    t = threading.Thread(target=sampler, daemon=True)
    t0 = time.monotonic()
    t.start()
    result = acquire(simulate=True, rate="max", n_samples=n, output=tmp / "long.h5", handle_signals=False,
                     progress=lambda p: reports.append((time.monotonic(), p.n_samples)))
    stop.set()
    t.join()
    wall = time.monotonic() - t0
    rss_after = me.memory_info().rss
    size = (tmp / "long.h5").stat().st_size
    (tmp / "long.h5").unlink(missing_ok=True)
    mb = 1 / 2**20
    print(f"   {result.n_samples} samples in {wall:.1f} s ({result.n_samples / wall:.0f} samples/s), "
          f"{len(samples)} RSS samples, {len(reports)} progress reports, session {size * mb:.0f} MB, gaps {len(result.gaps)}")
    print(f"   RSS before the run {rss_before * mb:.1f} MB, after it returned {rss_after * mb:.1f} MB")
    if len(reports) < 2:
        print("   run too short for progress reports: use more data")
        return
    # streaming phase = first to last progress report; samples of the data recorded by then from the reports
    t_first, t_last = reports[0][0], reports[-1][0]
    rt, rn = np.array([r[0] for r in reports]), np.array([r[1] for r in reports], dtype=float)
    stream = [(tt, rss) for tt, rss in samples if t_first <= tt <= t_last]
    finishing = [rss for tt, rss in samples if tt > t_last]
    if len(stream) >= 3:
        rss = np.array([s[1] for s in stream]) * mb
        k = np.interp([s[0] for s in stream], rt, rn)
        tail = slice(len(k) // 10, None)
        slope = np.polyfit(k[tail] * SAMPLE_PERIOD_S / 3600, rss[tail], 1)[0] if len(rss[tail]) >= 3 else float("nan")
        print(f"   streaming RSS [MB]: start {rss[0]:.1f}  middle {rss[len(rss) // 2]:.1f}  end {rss[-1]:.1f}  "
              f"max {rss.max():.1f}  min {rss.min():.1f}   slope {slope:+.1f} MB per hour of data (after the first 10 %)")
        deciles = [rss[int(q * (len(rss) - 1))] for q in np.linspace(0, 1, 11)]
        print("   streaming RSS curve (deciles of the run) [MB]: " + " ".join(f"{d:.0f}" for d in deciles))
    else:
        print("   too few RSS samples in the streaming phase: lower --rss-interval")
    if finishing:
        print(f"   finishing phase (ground truth + close, after the last progress report): max RSS {max(finishing) * mb:.1f} MB")


# --- profile -------------------------------------------------------------------------------------
def _profiled(fn) -> pstats.Stats:
    """Run fn() with cProfile in this thread and in every thread it starts.

    The timer is ``time.thread_time`` (CPU time of the calling thread), so blocking waits (select,
    locks, sleeps) cost nothing and the percentages are shares of the CPU actually used.
    """
    profiles: list[cProfile.Profile] = []

    def start_in_thread(frame, event, arg):  # first profile event of a new thread: switch to cProfile
        sys.setprofile(None)
        p = cProfile.Profile(time.thread_time)
        profiles.append(p)
        p.enable()

    main = cProfile.Profile(time.thread_time)
    threading.setprofile(start_in_thread)
    main.enable()
    try:
        fn()
    finally:
        main.disable()
        threading.setprofile(None)
    stats = pstats.Stats(main)
    for p in profiles:
        stats.add(p)
    return stats


def _print_top(stats: pstats.Stats, title: str, top: int = 22) -> None:
    entries = stats.stats  # {(file, line, func): (cc, nc, tt, ct, callers)}
    total = sum(v[2] for v in entries.values())
    print(f"   {title}: profiled total {total:.2f} s of CPU (all threads; cProfile overhead included)")
    print(f"   {'own %':>6} {'own s':>7} {'cum s':>7} {'calls':>8}  function")
    rows = sorted(entries.items(), key=lambda kv: kv[1][2], reverse=True)[:top]
    for (file, line, func), (_cc, nc, tt, ct, _) in rows:
        where = f"{Path(file).parent.name}/{Path(file).name}:{line}" if file != "~" else "builtin"
        print(f"   {100 * tt / total:6.1f} {tt:7.3f} {ct:7.3f} {nc:8d}  {func}  [{where}]")


#: (label, file name ending, function name) of the pipeline stages, for the cumulative breakdown
STAGES = (
    ("simulator physics + noise (RigSignals.counts)", "simulator.py", "counts"),
    ("encode frames (encode_data_frames)", "frames.py", "encode_data_frames"),
    ("device produce() total (counts + encode)", "simulator.py", "produce"),
    ("decode (StreamDecoder.feed)", "decoder.py", "feed"),
    ("reader thread read loop (_StreamReader.run)", "stream_readers.py", "run"),
    ("aligner (_Aligner.pop)", "stream_readers.py", "pop"),
    ("SessionWriter.append (journal + buffer)", "session.py", "append"),
    ("HDF5 writes (_write_pending)", "session.py", "_write_pending"),
    ("journal + HDF5 flush (_flush_locked)", "session.py", "_flush_locked"),
    ("crank index edges (rising_edges)", "sensor_types.py", "rising_edges"),
    ("ground truth (Acquisition._truth)", "acquisition.py", "_truth"),
    ("SessionWriter.close", "session.py", "close"),
    ("identify (DaqDevice.identify)", "daq.py", "identify"),
    ("queue.get (writer waiting for blocks)", "queue.py", "get"),
    ("pyserial read (serialposix read)", "serialposix.py", "read"),
    ("pyserial in_waiting", "serialposix.py", "in_waiting"),
    ("progress reports (Acquisition progress callback)", "bench_acquisition.py", "__call__"),
)


def _print_stages(stats: pstats.Stats) -> None:
    print("   pipeline stages, cumulative time (a stage includes the ones it calls; threads overlap):")
    for label, file_end, func in STAGES:
        ct = sum(v[3] for (f, _, fn), v in stats.stats.items() if f.endswith(file_end) and fn == func)
        calls = sum(v[1] for (f, _, fn), v in stats.stats.items() if f.endswith(file_end) and fn == func)
        print(f"     {ct:7.3f} s {calls:7d} calls  {label}")


def bench_profile(seconds: float, cpu_seconds: float, tmp: Path) -> None:
    print("== profile (cProfile, all threads)")
    acquire(simulate=True, rate="max", n_samples=4096, output=tmp / "warm4.h5", handle_signals=False)
    n = _n(seconds)
    stats = _profiled(lambda: acquire(simulate=True, rate="max", n_samples=n, output=tmp / "prof.h5", handle_signals=False))
    _print_top(stats, f"ingest, rate=max, {seconds:g} s of data")
    _print_stages(stats)
    proc, tty = _serve_pty(cpu_seconds + 30)
    try:
        stats = _profiled(lambda: acquire(tty, duration_s=cpu_seconds, output=tmp / "prof_pty.h5", handle_signals=False))
    finally:
        proc.kill()
        proc.wait()
    _print_top(stats, f"real time over a pty, {cpu_seconds:g} s (acquiring process)", top=40)
    _print_stages(stats)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="ingest,cpu,memory", help="comma list of ingest, cpu, memory")
    ap.add_argument("--seconds", type=float, default=600.0, help="seconds of data per ingest run [600]")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cpu-seconds", type=float, default=10.0, help="seconds per real-time CPU run [10]")
    ap.add_argument("--memory-minutes", type=float, default=10.0, help="minutes of data for the memory run [10]")
    ap.add_argument("--long", action="store_true", help="memory run over 1 h of data (14.75 M samples)")
    ap.add_argument("--rss-interval", type=float, default=0.2, help="seconds between RSS samples [0.2]")
    ap.add_argument("--profile", action="store_true", help="also profile one ingest and one real-time pty run")
    args = ap.parse_args()
    only = {s.strip() for s in args.only.split(",") if s.strip()}
    print(f"labrig acquisition benchmarks — {os.cpu_count()} CPUs, python {sys.version.split()[0]}, h5py {h5py.__version__}")
    with tempfile.TemporaryDirectory(prefix="labrig-bench-") as tmp:
        tmp = Path(tmp)
        if "ingest" in only:
            bench_ingest(args.seconds, args.repeats, tmp)
        if "cpu" in only:
            bench_cpu(args.cpu_seconds, args.repeats, tmp)
        if "memory" in only:
            bench_memory(60.0 if args.long else args.memory_minutes, args.rss_interval, tmp)
        if args.profile:
            bench_profile(args.seconds, args.cpu_seconds, tmp)


if __name__ == "__main__":
    main()
