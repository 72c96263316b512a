"""Throughput and memory of the chunked analysis layer on a synthetic long recording.

Four channels at 4098.36 Hz (acceleration, tachometer speed, motor current, strain-bridge voltage) plus the index
pulses are generated chunk by chunk into raw float64 files (never the whole record in memory), then analysed
chunk by chunk:

* crank angle (linear, from the index pulses) + per-revolution cycle table accumulated over the session,
* impacts (ImpactStream: high-pass, RMS envelope, find_peaks; chunk-exact) annotated with crank angles,
* strain (tare on the first revolution, volts -> microstrain, per-revolution peaks / vibration),
* torque from current and speed fluctuation per revolution.

Beside it, in the same run and on the same acceleration chunks, bare ``scipy.signal.find_peaks`` (no
arguments; with height + distance; with height + prominence + distance + wlen). Reported: median over repeats of samples/s of each, the ratio
full / bare (target >= 0.5), and peak RSS (target <= 300 MB, independent of the recording length).

Session mode (``--session FILE``): the session-aware pipeline (``labrig.analysis.pipeline.analyse_session``,
HDF5 reading included) on a real session file, beside, in the same run, the minimal pipeline a user writes by
hand (h5py read of the acceleration, ``sosfiltfilt`` high-pass, ``find_peaks``) and the detector alone; reports
throughput, the ratio to the minimal pipeline and peak RSS (the process maximum, plus the largest child: the
clearance model runs in a forked child). Several files (``--session A B``): each in its own process, then one
table, so that RSS at two lengths shows whether it depends on the length.
``--make-session`` records the file first with the simulated rig (``acquire(simulate=True, rate="max",
duration_s=3600 * hours)``; a 1-hour session takes about a minute).

Usage::

    .venv/bin/python benchmarks/bench_analysis.py              # 1 hour, 3 repeats
    .venv/bin/python benchmarks/bench_analysis.py --hours 0.1 --repeats 3
    .venv/bin/python benchmarks/bench_analysis.py --session /tmp/hour.h5 --make-session --hours 1 --repeats 1
    .venv/bin/python benchmarks/bench_analysis.py --session /tmp/s0.1h.h5 /tmp/hour.h5 --repeats 1   # ratio + RSS per length

No assertions: it prints figures. Measured figures, before / after each change: docs/analysis.md §6 (latest,
2026-12-18, second stop, 1 h session: detector alone 0.80-0.81 of the minimal pipeline, ``impacts`` mode
0.59-0.62 on two threads (the default; 0.59-0.65 at 3 h) and 0.47 on one, default 0.25-0.27; peak RSS 253-258 MB
at 1 h, 239-242 MB at 0.1 h, 282-291 MB at 3 h - the growth with the length is the result tables).
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy import signal

from labrig.analysis.signals.cycles import FS, TWO_PI, crank_angle, crank_angle_at, resample_to_angle
from labrig.analysis.signals.impacts import ImpactParams, ImpactStream, ImpactTable
from labrig.analysis.signals.impact_clusters import summarise_impacts, synthetic_acceleration
from labrig.analysis.signals.strain import BridgeConfig, microstrain_to_volts, strain_per_revolution, tare, volts_to_microstrain
from labrig.analysis.signals.torque import crank_torque_from_current, speed_fluctuation_per_revolution, torque_per_revolution

CHANNELS = ("accel", "tach", "current", "strain_bridge")
SPEED_RPM = 415.0
FLUCT = 0.02
KT, I0 = 0.06, 0.8


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


def generate(directory: Path, hours: float, chunk_s: float) -> tuple[int, np.ndarray]:
    """Write the four channels as raw float64 files; return (n_samples, index pulses)."""
    n_total = int(round(hours * 3600 * FS))
    n_chunk = int(round(chunk_s * FS))
    w0 = SPEED_RPM * TWO_PI / 60.0
    files = {c: open(directory / f"{c}.f64", "wb") for c in CHANNELS}
    pulses = []
    cfg = BridgeConfig()
    rng = np.random.default_rng(99)
    try:
        for i, start in enumerate(range(0, n_total, n_chunk)):
            n = min(n_chunk, n_total - start)
            t0 = start / FS
            theta0 = 0.3 + w0 * t0 - FLUCT * (np.cos(w0 * t0) - 1.0)  # continuous across chunks
            sig = synthetic_acceleration(n / FS, SPEED_RPM, speed_fluctuation=FLUCT, seed=i, sample_offset=start,
                                         start_angle_rad=theta0, noise_rms_m_s2=5.0)
            pulses.append(sig.index_samples)
            th = sig.angle_rad
            torque = 0.9 + 0.6 * np.sin(th) + 0.2 * np.cos(2 * th)
            current = torque / (3 * KT) + I0 + rng.normal(0, 0.02, n)
            strain = 150 * np.sin(th + 0.5) - 40 * np.cos(2 * th) + 10 * np.sin(TWO_PI * 87.0 * np.arange(start, start + n) / FS)
            v_strain = microstrain_to_volts(strain, cfg, zero_V=0.12) + rng.normal(0, 0.002, n)
            tach = sig.speed_rpm + rng.normal(0, 1.0, n)
            for c, x in zip(CHANNELS, (sig.accel_m_s2, tach, current, v_strain)):
                x.astype(np.float64).tofile(files[c])
    finally:
        for f in files.values():
            f.close()
    pulses = np.unique(np.concatenate(pulses))
    return n_total, pulses


def read_chunk(directory: Path, channel: str, start: int, n: int) -> np.ndarray:
    return np.fromfile(directory / f"{channel}.f64", dtype=np.float64, count=n, offset=start * 8)


def analyse(directory: Path, n_total: int, pulses: np.ndarray, chunk_s: float) -> dict:
    """Full chunked analysis; returns timings (analysis only, I/O excluded) and results."""
    n_chunk = int(round(chunk_s * FS))
    params = ImpactParams()
    stream = ImpactStream(FS, params)
    cfg = BridgeConfig()
    zero_V = None
    impacts: list[ImpactTable] = []
    n_strain_rev = n_torque_rev = 0
    cyc_sum = cyc_sq = None
    n_cyc = 0
    t_analysis = 0.0
    t_fp_bare = 0.0
    t_fp_hd = 0.0
    t_fp_pr = 0.0
    tail = {c: np.zeros(0) for c in CHANNELS}
    tail_start = 0
    n_fp = 0
    stage = dict.fromkeys(("impacts", "crank angle", "strain", "torque + speed", "cycle table"), 0.0)
    for start in range(0, n_total, n_chunk):
        n = min(n_chunk, n_total - start)
        chunk = {c: read_chunk(directory, c, start, n) for c in CHANNELS}
        # ---- baseline: bare find_peaks on the same acceleration chunk
        t = time.perf_counter()
        pk, _ = signal.find_peaks(chunk["accel"])
        t_fp_bare += time.perf_counter() - t
        t = time.perf_counter()
        pk2, _ = signal.find_peaks(np.abs(chunk["accel"]), height=200.0, distance=41)
        t_fp_hd += time.perf_counter() - t
        n_fp += pk.size
        t = time.perf_counter()
        signal.find_peaks(np.abs(chunk["accel"]), height=200.0, prominence=100.0, distance=41, wlen=81)
        t_fp_pr += time.perf_counter() - t
        # ---- full analysis
        t = time.perf_counter()
        # impacts (the stream keeps its own overlap)
        got = stream.push(chunk["accel"])
        if len(got):
            ang, rev = crank_angle_at(got.sample, pulses)
            got.revolution, got.crank_angle_deg = rev, np.degrees(np.mod(ang, TWO_PI))
            impacts.append(got)
        t1 = time.perf_counter()
        stage["impacts"] += t1 - t
        # per-revolution channels: carry the samples since the last index pulse into the next chunk
        buf = {c: np.concatenate((tail[c], chunk[c])) for c in CHANNELS}
        b0, b1 = tail_start, start + n
        local = pulses[(pulses >= b0 - 5 * n_chunk) & (pulses <= b1 + 5 * n_chunk)]
        crank = crank_angle(b1 - b0, local, sample_offset=b0)
        t2 = time.perf_counter()
        stage["crank angle"] += t2 - t1
        if zero_V is None:
            zero_V = tare(buf["strain_bridge"], crank=crank, sample_offset=b0)
        strain = volts_to_microstrain(buf["strain_bridge"], cfg, zero_V=zero_V)
        n_strain_rev += len(strain_per_revolution(strain, crank))
        t3 = time.perf_counter()
        stage["strain"] += t3 - t2
        torque = crank_torque_from_current(buf["current"], kt_Nm_per_A=KT, noload_current_A=I0)
        n_torque_rev += len(torque_per_revolution(torque, crank, speed_rpm=buf["tach"]))
        speed_fluctuation_per_revolution(buf["tach"], crank)
        t4 = time.perf_counter()
        stage["torque + speed"] += t4 - t3
        table = resample_to_angle(buf["accel"], crank, n_bins=900)
        if table.n_revolutions:
            s, q = table.matrix.sum(0), (table.matrix**2).sum(0)
            cyc_sum = s if cyc_sum is None else cyc_sum + s
            cyc_sq = q if cyc_sq is None else cyc_sq + q
            n_cyc += table.n_revolutions
        stage["cycle table"] += time.perf_counter() - t4
        last = pulses[(pulses >= b0) & (pulses < b1)]
        cut = int(last[-1] - b0) if last.size else 0
        tail = {c: buf[c][cut:] for c in CHANNELS}
        tail_start = b0 + cut
        t_analysis += time.perf_counter() - t
    t = time.perf_counter()
    rest = stream.finish()
    if len(rest):
        ang, rev = crank_angle_at(rest.sample, pulses)
        rest.revolution, rest.crank_angle_deg = rev, np.degrees(np.mod(ang, TWO_PI))
        impacts.append(rest)
    all_imp = ImpactTable.concatenate(impacts)
    summary = summarise_impacts(all_imp, n_revolutions=pulses.size - 1)
    t_analysis += time.perf_counter() - t
    return {
        "t_analysis": t_analysis, "t_fp_bare": t_fp_bare, "t_fp_hd": t_fp_hd, "t_fp_pr": t_fp_pr, "n_impacts": len(all_imp),
        "impacts_per_rev": summary["impacts_per_revolution"], "clusters": summary["cluster_angles_deg"],
        "stage": stage, "n_strain_rev": n_strain_rev, "n_torque_rev": n_torque_rev, "n_cycle_rev": n_cyc,
    }


def minimal_pipeline(path: Path, chunk_samples: int, highpass_hz: float = 600.0) -> int:
    """The impact pipeline a user writes by hand: h5py read of the acceleration counts (scaled to m/s^2),
    ``sosfiltfilt`` Butterworth high-pass, ``find_peaks`` above 5 x the chunk's standard deviation with a
    10 ms refractory. Returns the number of peaks (so nothing is optimised away)."""
    import h5py

    sos = signal.butter(4, highpass_hz, btype="highpass", fs=FS, output="sos")
    n_peaks = 0
    with h5py.File(path, "r") as f:
        ds = f["channels/accel"]
        scale, offset = float(ds.attrs["scale_factor"]), float(ds.attrs["add_offset"])  # CF names (format 2)
        for lo in range(0, ds.shape[0], chunk_samples):
            a = ds[lo:lo + chunk_samples].astype(np.float64) * scale + offset
            hp = signal.sosfiltfilt(sos, a)
            mag = np.abs(hp)
            pk, _ = signal.find_peaks(mag, height=5.0 * hp.std(), distance=41)
            n_peaks += pk.size
    return n_peaks


def detector_only(path: Path, chunk_samples: int) -> int:
    """The model-free detector alone (``ImpactStream``, default parameters) on the acceleration chunks read
    as ``analyse_session`` reads them: the bound of what the session analysis can reach. Returns the bursts."""
    from labrig.analysis.signals.impacts import ImpactParams, ImpactStream
    from labrig.session import open_session

    n_found = 0
    with open_session(path, chunk_cache_bytes=0) as s:
        stream = ImpactStream(1.0 / s.sample_period_s, ImpactParams())
        for lo in range(0, s.n_samples, chunk_samples):
            n_found += len(stream.push(s.read(["accel"], lo, min(lo + chunk_samples, s.n_samples))["accel"]))
        n_found += len(stream.finish())
    return n_found


def children_peak_rss_mb() -> float:
    """Largest peak RSS of a finished child process (the clearance model's forked child), MB."""
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0


SESSION_MODES = {
    "default": "default (every channel, cycle profiles, clearance-model comparison)",
    "impacts": "impacts (crank angle, detector, clusters, gaps)",
    "full": "full without the model (+ strain, torque, cycle profiles)",
}


def bench_session(path: Path, repeats: int, chunk_samples: int | None, modes: tuple[str, ...] = ("impacts", "default")
                  ) -> dict:
    """Pipeline throughput and peak RSS on a real session file, beside the minimal hand-written pipeline and
    the detector alone, in this process (run one session per process: RSS is the process maximum)."""
    from labrig.analysis.pipeline import PipelineParams, analyse_session
    from labrig.session import open_session

    with open_session(path) as s:
        n = s.n_samples
    med = statistics.median
    t_min, t_det = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        n_min = minimal_pipeline(path, 1 << 17)
        t_min.append(time.perf_counter() - t)
        t = time.perf_counter()
        n_det = detector_only(path, chunk_samples or 1 << 18)
        t_det.append(time.perf_counter() - t)
    rss0 = peak_rss_mb()
    out = {"path": str(path), "hours": n / FS / 3600, "n": n, "t_min": med(t_min), "t_det": med(t_det),
           "rss_before": rss0}
    print(f"session {path}: {n:,} samples ({n / FS / 3600:.2f} h), chunk {f'{chunk_samples:,}' if chunk_samples else 'default'} samples, "
          f"repeats {repeats}")
    print(f"  minimal pipeline (h5py read accel, sosfiltfilt 600 Hz high-pass, find_peaks): "
          f"{n / med(t_min) / 1e6:7.2f} Msamples/s ({med(t_min):.2f} s; {n_min} peaks)")
    print(f"  detector alone (read accel, ImpactStream): {n / med(t_det) / 1e6:7.2f} Msamples/s ({med(t_det):.2f} s; "
          f"{n_det} bursts): ratio to the minimal pipeline {med(t_min) / med(t_det):.3f} (the bound of the analysis)")
    print(f"  peak RSS of the two baselines {rss0:.0f} MB")
    params = {"impacts": PipelineParams(model_comparison=False, impacts_only=True, cycle_profiles=False),
              "full": PipelineParams(model_comparison=False), "default": PipelineParams()}
    from labrig.analysis.signals import kernel

    print(f"  analysis kernel: {'compiled' if kernel.COMPILED else 'NOT built (numpy / scipy path)'}; "
          f"threads: mode:N gives N, else analyse_session's default ({os.cpu_count()} cores here)")
    for mode in modes:
        name, _, n_threads = mode.partition(":")
        t_full = []
        res = None
        for _ in range(repeats):
            res = None  # the previous repeat's result is not kept alive during this one (peak RSS of one analysis)
            t = time.perf_counter()
            res = analyse_session(path, chunk_samples=chunk_samples, params=params[name],
                                  threads=int(n_threads) if n_threads else None)
            t_full.append(time.perf_counter() - t)
        out[mode] = {"t": med(t_full), "ratio": med(t_min) / med(t_full), "rss": peak_rss_mb(),
                     "rss_children": children_peak_rss_mb()}
        print(f"  analyse_session {SESSION_MODES[name]}{f' on {n_threads} thread(s)' if n_threads else ''}: "
              f"{n / med(t_full) / 1e6:7.2f} Msamples/s ({med(t_full):.2f} s; "
              f"{n / med(t_full) / FS:,.0f} x real time)")
        print(f"    ratio to the minimal pipeline = {med(t_min) / med(t_full):.3f}   (target >= 0.5)")
        print(f"    peak RSS so far {peak_rss_mb():.0f} MB  (target <= 300 MB); largest finished child process so far "
              f"{children_peak_rss_mb():.0f} MB (default mode: the clearance model's, forked before the pass; its "
              f"pages are shared with this process copy-on-write)")
        s = res.impact_summary
        print(f"    results: {s['n_impacts']} impacts, {s['impacts_per_revolution']:.3f}/rev at "
              f"{', '.join(f'{a:.1f}' for a in s['cluster_angles_deg'])} deg over {res.crank['n_revolutions']} "
              f"revolutions; score {res.score and {k: round(res.score[k], 3) for k in ('precision', 'recall')}}")
    return out


def bench_lengths(paths: list[Path], repeats: int, chunk_samples: int | None, modes: tuple[str, ...]) -> None:
    """:func:`bench_session` on each session in its own process (peak RSS is a process maximum), then one
    table: throughput ratio and peak RSS per session length."""
    import json
    import subprocess
    import sys

    rows = []
    for path in paths:
        cmd = [sys.executable, __file__, "--session", str(path), "--repeats", str(repeats), "--modes", ",".join(modes),
               "--json"] + (["--chunk-samples", str(chunk_samples)] if chunk_samples else [])
        got = subprocess.run(cmd, capture_output=True, text=True, check=True)
        lines = got.stdout.splitlines()
        print("\n".join(lines[:-1]))
        rows.append(json.loads(lines[-1]))
    print("\nsession length | minimal (s) | detector alone (s, ratio) | "
          + " | ".join(f"{m} (s, ratio, peak RSS MB)" for m in modes))
    for r in rows:
        cells = [f"{r[m]['t']:.2f}, {r[m]['ratio']:.2f}, {r[m]['rss']:.0f}" for m in modes]
        print(f"{r['hours']:.2f} h | {r['t_min']:.2f} | {r['t_det']:.2f}, {r['t_min'] / r['t_det']:.2f} | "
              + " | ".join(cells))
    for m in modes:
        rss = [r[m]["rss"] for r in rows]
        hours = " / ".join(f"{r['hours']:.2f}" for r in rows)
        ratios = " / ".join(f"{r[m]['ratio']:.2f}" for r in rows)
        print(f"{m}: peak RSS {' / '.join(f'{v:.0f}' for v in rss)} MB at {hours} h (spread {max(rss) - min(rss):.0f} "
              f"MB; target <= 300 MB, independent of the length); ratio {ratios} (target >= 0.5)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--session", type=Path, nargs="+", default=None,
                    help="benchmark analyse_session on these session files (several: each in its own process, "
                         "then one table of ratio and peak RSS per length)")
    ap.add_argument("--json", action="store_true", help="session mode: print the figures as JSON on the last line")
    ap.add_argument("--make-session", action="store_true", help="record --session first (simulated, --hours long)")
    ap.add_argument("--chunk-samples", type=int, default=None,
                    help="session mode: analyse_session's chunk (default: its own, 2**17 full / 2**18 impacts alone); "
                         "the minimal pipeline reads 2**17-sample chunks, the detector alone 2**18")
    ap.add_argument("--modes", default="impacts:1,impacts,default", help="session mode: analyse_session modes, "
                    "comma-separated (impacts: impacts_only=True, no cycle profiles, no model; default: "
                    "PipelineParams(); full: every channel, no model); MODE:N runs it on N threads")
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--chunk-s", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dir", type=Path, default=None, help="where to put the raw channel files (default: a temp dir)")
    args = ap.parse_args()
    if args.session is not None:
        modes = tuple(args.modes.split(","))
        if args.make_session:
            from labrig.acquisition import acquire

            t = time.perf_counter()
            args.session[0].unlink(missing_ok=True)
            acquire(simulate=True, rate="max", duration_s=3600 * args.hours, speed_rpm=SPEED_RPM, clearance_mm=1.0,
                    output=args.session[0])
            print(f"recorded {args.session[0]} in {time.perf_counter() - t:.0f} s")
        if len(args.session) > 1:
            bench_lengths(args.session, args.repeats, args.chunk_samples, modes)
            return
        out = bench_session(args.session[0], args.repeats, args.chunk_samples, modes)
        if args.json:
            import json

            print(json.dumps(out))
        return
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        d = Path(tmp)
        t = time.perf_counter()
        n_total, pulses = generate(d, args.hours, args.chunk_s)
        t_gen = time.perf_counter() - t
        rss_after_gen = peak_rss_mb()
        print(f"generated {args.hours:g} h = {n_total:,} samples x {len(CHANNELS)} channels "
              f"({n_total * 8 * len(CHANNELS) / 1e6:.0f} MB on disk) in {t_gen:.1f} s, "
              f"{pulses.size} index pulses; peak RSS so far {rss_after_gen:.0f} MB")
        runs = [analyse(d, n_total, pulses, args.chunk_s) for _ in range(args.repeats)]
    thr_full = [n_total / r["t_analysis"] for r in runs]
    thr_bare = [n_total / r["t_fp_bare"] for r in runs]
    thr_hd = [n_total / r["t_fp_hd"] for r in runs]
    thr_pr = [n_total / r["t_fp_pr"] for r in runs]
    med = statistics.median
    r = runs[-1]
    print(f"full analysis (cycles + impacts + strain + torque): {med(thr_full) / 1e6:7.2f} Msamples/s "
          f"({n_total / med(thr_full):.2f} s for the record; {med(thr_full) / FS:,.0f} x real time)")
    print(f"bare find_peaks(accel):                             {med(thr_bare) / 1e6:7.2f} Msamples/s")
    print(f"find_peaks(|accel|, height, distance):              {med(thr_hd) / 1e6:7.2f} Msamples/s")
    print(f"find_peaks(|accel|, height, prominence, distance, wlen): {med(thr_pr) / 1e6:4.2f} Msamples/s")
    print(f"ratio full / bare find_peaks = {med(thr_full) / med(thr_bare):.2f}   (target >= 0.5)")
    print(f"ratio full / find_peaks(height, distance) = {med(thr_full) / med(thr_hd):.2f}")
    print(f"ratio full / find_peaks(height, prominence, distance, wlen) = {med(thr_full) / med(thr_pr):.2f}")
    for name in runs[0]["stage"]:
        thr = med([n_total / max(rr["stage"][name], 1e-12) for rr in runs])
        print(f"  stage {name:15s} {thr / 1e6:8.2f} Msamples/s  (ratio to bare find_peaks {thr / med(thr_bare):.3f})")
    print(f"peak RSS {peak_rss_mb():.0f} MB  (target <= 300 MB)   repeats={args.repeats}, chunk {args.chunk_s:g} s")
    print(f"results: {r['n_impacts']} impacts, {r['impacts_per_rev']:.3f} per revolution, clusters at "
          f"{', '.join(f'{a:.1f}' for a in r['clusters'])} deg; strain revs {r['n_strain_rev']}, torque revs "
          f"{r['n_torque_rev']}, cycle-table revs {r['n_cycle_rev']} of {pulses.size - 1}")


if __name__ == "__main__":
    main()
