"""Each compiled loop of the analysis kernel against the numpy / scipy code it replaces, on the same data.

The data: one 16 s detector segment (65 572 samples with context) of a simulated 415 rpm, 1 mm session's
acceleration, band-passed as the detector does it, its noise blocks, envelope peaks and episodes; and the
tachometer's speed of one 2**18-sample chunk for the crank angle. Every pair gives the same values (checked
here before timing; tests/test_kernel.py is the judge). Printed per loop: the median time of each path over
``--repeats`` calls and the ratio numpy / compiled (the win the hand-written code must show). No assertions on
the figures.

Run: ``python benchmarks/bench_kernel.py [--repeats 50]``
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_time  # noqa: E402

from labrig.analysis.signals import kernel  # noqa: E402
from labrig.analysis.signals.cycles import FS, crank_angle  # noqa: E402
from labrig.analysis.signals.impact_band import _noise_from_hp, highpass, highpass_many  # noqa: E402
from labrig.analysis.signals.impact_episodes import burst_peaks, episode_onsets, group_episodes, window_peaks  # noqa: E402
from labrig.analysis.signals.impact_params import ImpactParams  # noqa: E402


def _data(directory: Path) -> dict:
    from labrig.acquisition import acquire
    from labrig.session import open_session

    path = directory / "k.h5"
    acquire(simulate=True, rate="max", n_samples=1 << 18, speed_rpm=415, clearance_mm=1.0, output=path, seed=5)
    with open_session(path) as s:
        chunk = s.read(["accel", "tach"], 0, s.n_samples)
        pulses = np.asarray(s.events("crank_index"), dtype=np.int64)
    p = ImpactParams()
    seg = chunk["accel"][1000:1000 + 65_572]
    hp = highpass(seg)
    env, mag = kernel.envelope(hp, max(int(round(p.envelope_s * FS)), 1))
    noise = _noise_from_hp(hp, FS, p, mag)
    height = np.full(hp.size, 4.0 * noise)
    peaks, props = kernel.find_peaks(env, height=height, prominence=3.0 * noise, distance=41, wlen=83)
    return {"seg": seg, "seg2": chunk["accel"][70_000:70_000 + 65_572], "hp": hp, "env": env, "mag": mag, "noise": noise, "height": height, "peaks": peaks,
            "heights": props["peak_heights"], "speed": chunk["tach"], "pulses": pulses, "p": p}


def _pairs(d: dict) -> list[tuple[str, object, object]]:
    """(name, compiled call, numpy call); each call returns comparable output."""
    p, hp, env, mag = d["p"], d["hp"], d["env"], d["mag"]
    quiet = np.full(env.size, 2.5 * d["noise"])
    block = int(round(p.noise_block_s * FS))
    blocks = [(hp[i:i + block], mag[i:i + block]) for i in range(0, hp.size - block + 1, block)]

    def with_kernel(on, fn):
        def call():
            old = kernel.COMPILED
            kernel.COMPILED = on
            try:
                return fn()
            finally:
                kernel.COMPILED = old
        return call

    grouped = lambda: group_episodes(env, quiet, d["peaks"], d["heights"], 16, 205)  # noqa: E731
    rep, start, _ = grouped()
    onsets = lambda: episode_onsets(env, mag, start, d["peaks"][rep], np.full(rep.size, 4.0 * d["noise"]),  # noqa: E731
                                    np.maximum(4.0 * d["noise"], 0.15 * d["heights"][rep]), 0.5, 2,
                                    np.concatenate(([0], d["peaks"][rep][:-1] + 1)))
    pulses = d["pulses"]
    jobs = {
        "high-pass (filtfilt)": lambda: highpass(d["seg"]),
        "high-pass of two segments (filtfilt, paired)": lambda: highpass_many([d["seg"], d["seg2"]]),
        "envelope and |hp|": lambda: kernel.envelope(hp, 5, compiled=kernel.COMPILED),
        "noise floor, 4 blocks": lambda: [_noise_from_hp(h, FS, p, m, compiled=kernel.COMPILED) for h, m in blocks],
        "find_peaks (height, distance, prominence)": lambda: kernel.find_peaks(
            env, height=d["height"], prominence=3.0 * d["noise"], distance=41, wlen=83, compiled=kernel.COMPILED)[0],
        "episode grouping": grouped,
        "episode onsets": onsets,
        "burst peaks": lambda: burst_peaks(mag, d["peaks"], d["peaks"], 2),
        "window maxima (signed values)": lambda: window_peaks(d["seg"], d["peaks"], 8, d["peaks"] + 4),
        "speed-weighted crank angle, 2**18 samples": lambda: crank_angle(
            d["speed"].size, pulses, speed_rpm=d["speed"], clean=False).angle_rad,
    }
    return [(name, with_kernel(True, fn), with_kernel(False, fn)) for name, fn in jobs.items()]


def _same(a, b) -> bool:
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=50)
    args = ap.parse_args()
    if kernel._k is None:
        print("the compiled kernel is not built here (no C compiler at install time): nothing to compare")
        return
    with tempfile.TemporaryDirectory() as tmp:
        d = _data(Path(tmp))
    print(f"segment {d['seg'].size} samples, {d['peaks'].size} envelope peaks; median of {args.repeats} calls")
    print(f"{'loop':45s} {'numpy/scipy':>12s} {'compiled':>10s} {'ratio':>7s}  same values")
    for name, fast, plain in _pairs(d):
        same = _same(fast(), plain())
        t_fast = median_time(fast, args.repeats)
        t_plain = median_time(plain, args.repeats)
        print(f"{name:45s} {t_plain * 1e3:9.3f} ms {t_fast * 1e3:7.3f} ms {t_plain / t_fast:6.1f}x  {same}")


if __name__ == "__main__":
    main()
