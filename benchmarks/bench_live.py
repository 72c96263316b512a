"""Live view benchmarks: CPU share of ``acquire --live`` at real time, memory over an hour of data.

Run: ``python benchmarks/bench_live.py [--only cpu,memory] [--seconds S] [--repeats R] [--hours H]``

* **cpu** — the real CLI in a subprocess, recording the simulated rig at real time (4098 Hz) for
  ``--seconds`` (default 20 s): ``labrig acquire --simulate --duration S`` against the same with
  ``--live`` and a client polling ``/api/data`` every 250 ms exactly as the page does (the client's own
  CPU is not counted). CPU time (user + system) of each child: over the whole process from
  ``os.wait4``'s rusage, and in the steady state from psutil's ``cpu_times`` (the child and any
  children of it) read when the child's progress line says 3 s are recorded and again 1.5 s before
  the end. The live view's share is (CPU live - CPU plain)
  / seconds, median of ``--repeats`` (default 3) interleaved pairs. Target <= 5 % of one core on top
  of the acquisition; the steady state is the figure for a long recording (the whole-process one
  also holds the one-off imports of the HTTP server, about a second of wall time).
* **memory** — in-process: a :class:`LiveSource` with its worker thread and HTTP server, fed an hour
  (``--hours``) of simulated rig counts as fast as it takes them (blocks of 2048 samples, the
  simulator's batch), a client polling every 250 ms. RSS (``/proc/self/status`` VmRSS) after every
  5 minutes of data; flat means the buffers are bounded. Also the CPU seconds the source used per
  second of data (its CPU share at real time, without the recorder) and how many times faster than
  real time it went.

No assertions: figures are printed.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import psutil  # the bench extra: pip install -e '.[bench]'

FS = 1 / 0.000244


class Poller(threading.Thread):
    """Polls the live view like the page: /api/meta once, then /api/data?since=<last bucket> every 250 ms."""

    def __init__(self, url: str) -> None:
        super().__init__(daemon=True)
        self.url, self.stop_event = url, threading.Event()
        self.polls, self.bytes, self.last = 0, 0, -1

    def run(self) -> None:
        while not self.stop_event.is_set():
            try:
                with urllib.request.urlopen(f"{self.url}api/data?since={self.last}", timeout=5) as r:
                    body = r.read()
                d = json.loads(body)
                self.polls += 1
                self.bytes += len(body)
                if d.get("ready"):
                    self.last = d["last_bucket"]
            except OSError:
                pass
            self.stop_event.wait(0.25)


def _proc_cpu_s(pid: int) -> float:
    """user + system CPU time of a running process and its children (s), by psutil."""
    proc = psutil.Process(pid)
    t = proc.cpu_times()
    return t.user + t.system + t.children_user + t.children_system


class _Recorded(threading.Thread):
    """Reads the child's stderr: the live view's URL line, then the progress line's recorded seconds."""

    PATTERN = re.compile(r"(\d+\.\d+)/\s*(\d+\.\d+) s")

    def __init__(self, stream) -> None:
        super().__init__(daemon=True)
        self.stream, self.url, self.seconds, self.text = stream, None, 0.0, ""
        self.changed = threading.Condition()

    def run(self) -> None:
        buf = ""
        while True:
            chunk = os.read(self.stream.fileno(), 4096).decode(errors="replace")
            if not chunk:
                break
            buf = (buf + chunk)[-4096:]
            self.text = (self.text + chunk)[-2000:]
            with self.changed:
                if self.url is None and "live view: " in buf and "\n" in buf.split("live view: ", 1)[1]:
                    self.url = buf.split("live view: ", 1)[1].split("\n", 1)[0].strip()
                found = self.PATTERN.findall(buf)
                if found:
                    self.seconds = float(found[-1][0])
                self.changed.notify_all()

    def wait_for(self, predicate, timeout: float = 120.0) -> bool:
        with self.changed:
            return self.changed.wait_for(predicate, timeout)


#: the steady-state window, in recorded seconds: after the start (imports, model, first blocks), before the end
STEADY_FROM_S, STEADY_BEFORE_END_S = 3.0, 1.5


def _cli_cpu(seconds: float, live: bool, folder: Path) -> tuple[float, float, float, int, int]:
    """(whole CPU s, steady CPU s, steady wall s, polls, bytes) of one ``labrig acquire`` child
    recording ``seconds`` at real time; the steady window is taken from its progress line."""
    out = folder / f"{'live' if live else 'plain'}.h5"
    out.unlink(missing_ok=True)
    cmd = [sys.executable, "-m", "labrig", "acquire", "--simulate", "--duration", str(seconds), "-o", str(out), "--progress"]
    if live:
        cmd += ["--live", "--live-port", "0"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    watch = _Recorded(proc.stderr)
    watch.start()
    poller = None
    if live:
        watch.wait_for(lambda: watch.url is not None)
        poller = Poller(watch.url)
        poller.start()
    watch.wait_for(lambda: watch.seconds >= STEADY_FROM_S)
    ta, ca = time.monotonic(), _proc_cpu_s(proc.pid)
    watch.wait_for(lambda: watch.seconds >= seconds - STEADY_BEFORE_END_S)
    tb, cb = time.monotonic(), _proc_cpu_s(proc.pid)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if poller is not None:
        poller.stop_event.set()
        poller.join()
    watch.join(timeout=5)
    if proc.returncode != 0:
        raise SystemExit(f"labrig acquire failed ({proc.returncode}): {watch.text[-500:]}")
    return (usage.ru_utime + usage.ru_stime, cb - ca, tb - ta,
            (poller.polls if poller else 0), (poller.bytes if poller else 0))


def bench_cpu(seconds: float, repeats: int) -> None:
    print(f"cpu: labrig acquire at real time for {seconds:g} s, with and without --live (+ a client polling "
          f"every 250 ms), {repeats} interleaved pairs")
    if seconds < STEADY_FROM_S + STEADY_BEFORE_END_S + 5:
        raise SystemExit(f"--seconds must be >= {STEADY_FROM_S + STEADY_BEFORE_END_S + 5:g} for a steady-state window")
    plain, live, shares, steady_plain, steady_live, steady_shares = [], [], [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        _cli_cpu(STEADY_FROM_S + STEADY_BEFORE_END_S + 5, False, Path(tmp))  # warm the numba cache and the page cache
        for i in range(repeats):
            c_plain, s_plain, w_plain, _, _ = _cli_cpu(seconds, False, Path(tmp))
            c_live, s_live, w_live, polls, nbytes = _cli_cpu(seconds, True, Path(tmp))
            plain.append(c_plain / seconds)
            live.append(c_live / seconds)
            shares.append((c_live - c_plain) / seconds)
            steady_plain.append(s_plain / w_plain)
            steady_live.append(s_live / w_live)
            steady_shares.append(s_live / w_live - s_plain / w_plain)
            print(f"  pair {i + 1}: whole process plain {c_plain:6.2f} s CPU, live {c_live:6.2f} s CPU -> "
                  f"{100 * shares[-1]:5.2f} % of a core; steady state plain {100 * steady_plain[-1]:5.2f} %, "
                  f"live {100 * steady_live[-1]:5.2f} % -> {100 * steady_shares[-1]:5.2f} % "
                  f"({polls} polls, {nbytes / max(polls, 1) / 1024:.1f} KiB per answer)")
    med = statistics.median
    print(f"  median CPU of the acquiring process (simulator included): plain {100 * med(steady_plain):5.2f} % "
          f"of a core in the steady state ({100 * med(plain):5.2f} % over the whole process), with --live "
          f"{100 * med(steady_live):5.2f} % ({100 * med(live):5.2f} %)")
    print(f"  live view share on top of acquisition: steady state {100 * med(steady_shares):5.2f} % of a core "
          f"(median; target <= 5 %); over the whole {seconds:g} s run {100 * med(shares):5.2f} %, i.e. "
          f"{med(shares) * seconds:.2f} s of CPU, of which ~{(med(shares) - med(steady_shares)) * seconds:.2f} s once "
          f"at start-up (importing the HTTP server and the impact detector's pandas/scipy)")


def _rss_mib() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def bench_memory(hours: float) -> None:
    from labrig.live import LiveServer, LiveSource

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from live_feed import simulated_rig

    signals, specs = simulated_rig()
    source = LiveSource()
    source.begin(specs)
    source.start()
    total = int(hours * 3600 * FS)
    block = 2048
    step = int(300 * FS)  # report every 5 minutes of data
    print(f"memory: LiveSource + HTTP server fed {hours:g} h of simulated rig data "
          f"({total:,} samples x {len(specs)} channels) as fast as it takes them, a client polling every 250 ms")
    with LiveServer(source, 0) as server:
        poller = Poller(server.url)
        poller.start()
        rows = []
        cpu0, t0 = time.process_time(), time.perf_counter()
        next_report = step
        for first in range(0, total, block):
            source.block(first, signals.counts(first, block), wait=True)
            if first + block >= next_report:
                while source.queued_samples:  # let the worker catch up before measuring
                    time.sleep(0.01)
                rows.append(((first + block) / FS / 60, _rss_mib()))
                next_report += step
        while source.queued_samples:
            time.sleep(0.01)
        source.drain()
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - t0
        poller.stop_event.set()
        poller.join()
        snap = source.snapshot()
    source.stop()
    for minute, rss in rows:
        print(f"  after {minute:5.1f} min of data: RSS {rss:7.1f} MiB")
    if len(rows) >= 2:
        print(f"  RSS change from {rows[0][0]:.0f} to {rows[-1][0]:.0f} min of data: "
              f"{rows[-1][1] - rows[0][1]:+.1f} MiB (flat = bounded); envelope ring {source.ring.nbytes / 1024:.0f} KiB, "
              f"{len(snap['impacts'])} impacts and {len(snap['revolutions'])} revolutions held "
              f"(of {snap['stats']['impacts']} / {snap['stats']['revolutions']} seen)")
    seconds = total / FS
    print(f"  processed {seconds:.0f} s of data in {wall:.1f} s ({seconds / wall:.0f}x real time); "
          f"CPU {cpu:.1f} s, incl. generating the data and the polling client = "
          f"{100 * cpu / seconds:.2f} % of a core at real time; {poller.polls} polls answered, "
          f"{source.dropped_blocks} blocks dropped")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="cpu,memory", help="comma list: cpu, memory")
    ap.add_argument("--seconds", type=float, default=20.0, help="recording length of each cpu run (s)")
    ap.add_argument("--repeats", type=int, default=3, help="cpu: pairs of runs")
    ap.add_argument("--hours", type=float, default=1.0, help="memory: hours of data fed")
    args = ap.parse_args(argv)
    chosen = {s.strip() for s in args.only.split(",")}
    if "cpu" in chosen:
        bench_cpu(args.seconds, args.repeats)
    if "memory" in chosen:
        bench_memory(args.hours)
    return 0


if __name__ == "__main__":
    sys.exit(main())
