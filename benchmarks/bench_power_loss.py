"""The power-loss window of a session being recorded, measured: how stale the journal on disk can be.

Run: ``python benchmarks/bench_power_loss.py [--dir DIR] [--seconds S] [--stall S] [--dd-mb MB]``

A :class:`labrig.session.SessionWriter` with the flush interval ``labrig acquire`` uses
(``labrig.acquisition.FLUSH_INTERVAL_S``) is fed 5-channel blocks of 256 samples at the rig's real
rate (one block every 62.5 ms). Every journal fsync is timed (start, end). For each appended block
the *window* is the time from its append returning (the samples are in the kernel's page cache: a
SIGKILL loses nothing from then on) to the end of the first journal fsync that started after it (the
samples are on disk: a power loss loses nothing from then on). A power loss at the worst moment
loses the samples of the largest window.

Scenarios, in one run:

* ``steady``: the device sends all the time;
* ``stall``: it sends, goes silent for ``--stall`` s (the port stays open), then sends again;
* ``steady + dd`` / ``stall + dd``: the same while ``dd if=/dev/zero of=big bs=1M count=MB conv=fsync``
  writes to the same file system.

Each scenario runs with the flush timer (the writer as it is) and without it (``_timer.stop()`` right
after creation: fsyncs only when data arrives, as before issue 9) — the same writer, the same run.
Prints a table (median / 99th percentile / max window in s, and the window of the last block before
the stall). No assertions.
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from labrig.acquisition import FLUSH_INTERVAL_S
from labrig.rig import SAMPLE_PERIOD_S
from labrig.session import ChannelSpec, SessionWriter

BLOCK = 256
N_CHANNELS = 5


def channels() -> list[ChannelSpec]:
    return [ChannelSpec(f"ch{i}", f"ch{i}_V", "V", 1e-4, 0.0) for i in range(N_CHANNELS)]


def record(path: Path, seconds: float, stall_s: float, timer: bool) -> dict:
    """Feed a writer at the real rate (with a stall in the middle if ``stall_s``); returns the windows (s)."""
    w = SessionWriter(path, channels(), flush_interval_s=FLUSH_INTERVAL_S)
    if not timer:
        w._timer.stop()
    fsyncs: list[tuple[float, float]] = []
    journal_sync = w.journal.sync

    def timed_sync() -> None:
        t0 = time.monotonic()
        journal_sync()
        fsyncs.append((t0, time.monotonic()))

    w.journal.sync = timed_sync
    rng = np.random.default_rng(0)
    appended: list[float] = []
    period = BLOCK * SAMPLE_PERIOD_S
    t0 = time.monotonic()
    stall_at = seconds / 2 if stall_s else None
    k = 0
    while True:
        due = t0 + k * period + (stall_s if stall_at is not None and k * period >= stall_at else 0.0)
        if k * period >= seconds:
            break
        time.sleep(max(0.0, due - time.monotonic()))
        w.append(w.n_samples, rng.integers(0, 65535, (BLOCK, N_CHANNELS), dtype=np.uint16))
        appended.append(time.monotonic())
        k += 1
    time.sleep(2 * FLUSH_INTERVAL_S)  # let the last blocks reach the disk as they would while recording
    w.close()
    starts = np.array([s for s, _ in fsyncs])
    ends = np.array([e for _, e in fsyncs])
    windows = []
    for t in appended:
        later = np.flatnonzero(starts >= t)
        windows.append(ends[later[0]] - t if later.size else np.inf)
    windows = np.array(windows)
    before_stall = None
    if stall_at is not None:
        gaps = np.diff(appended)
        before_stall = float(windows[int(np.argmax(gaps))])
    return {"windows": windows, "before_stall": before_stall, "fsyncs": len(fsyncs),
            "fsync_max": float(max(e - s for s, e in fsyncs))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", type=Path, default=None, help="where to write (default: a temporary directory)")
    ap.add_argument("--seconds", type=float, default=8.0, help="seconds of data per scenario")
    ap.add_argument("--stall", type=float, default=6.0, help="length of the stall (s)")
    ap.add_argument("--dd-mb", type=int, default=1500, help="size of the concurrent dd write (MB)")
    args = ap.parse_args()
    base = Path(tempfile.mkdtemp(prefix="labrig-powerloss-", dir=args.dir))
    print(f"flush_interval_s = {FLUSH_INTERVAL_S} s (labrig acquire), blocks of {BLOCK} samples "
          f"({BLOCK * SAMPLE_PERIOD_S * 1e3:.1f} ms), {N_CHANNELS} channels, in {base}")
    print(f"{'scenario':16s} {'flush timer':11s} {'median':>8s} {'p99':>8s} {'max':>8s} {'before stall':>12s} "
          f"{'fsyncs':>6s} {'longest fsync':>13s}")
    try:
        for name, stall, dd in (("steady", 0.0, False), ("stall", args.stall, False),
                                ("steady + dd", 0.0, True), ("stall + dd", args.stall, True)):
            for timer in (True, False):
                proc = None
                if dd:
                    proc = subprocess.Popen(["dd", "if=/dev/zero", f"of={base / 'big'}", "bs=1M",
                                             f"count={args.dd_mb}", "conv=fsync"],
                                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                    time.sleep(1.0)  # dd under way, the page cache filling
                try:
                    r = record(base / f"{name.replace(' ', '')}-{timer}.h5", args.seconds, stall, timer)
                finally:
                    if proc is not None:
                        proc.kill()
                        proc.wait()
                        (base / "big").unlink(missing_ok=True)
                wnd = r["windows"]
                bs = "" if r["before_stall"] is None else f"{r['before_stall']:.3f}"
                print(f"{name:16s} {'on' if timer else 'off (old)':11s} {np.median(wnd):8.3f} "
                      f"{np.percentile(wnd, 99):8.3f} {wnd.max():8.3f} {bs:>12s} {r['fsyncs']:6d} "
                      f"{r['fsync_max']:13.3f}", flush=True)
    finally:
        shutil.rmtree(base, ignore_errors=True)


if __name__ == "__main__":
    main()
