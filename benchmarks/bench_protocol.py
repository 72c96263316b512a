"""Throughput of the wire-protocol decoder and encoder (labrig.drivers.protocol).

Run: ``.venv/bin/python benchmarks/bench_protocol.py [--seconds 60] [--repeats 7]``

Workload: ``--seconds`` of 5-channel data at 4098 samples/s, 32 samples per frame, as the
simulator sends it. Figures are medians of ``--repeats`` runs, in channel-samples per second,
beside baselines measured in the same run on the same bytes:

* ``zlib.crc32`` over the whole wire buffer (one C pass; the decoder must at least read the
  bytes and CRC them) and
* ``np.frombuffer(raw sample bytes).copy()`` (the cost of just materialising the samples).

The printed ratio is decoder time / baseline time (lower is better). No assertions.
"""
from __future__ import annotations

import argparse
import zlib

import numpy as np

from labrig.drivers.protocol import StreamDecoder, encode_data_frame, encode_data_frames
from _timing import median_time  # noqa: E402  (benchmarks/ is on sys.path when run as a script)

SAMPLE_RATE_HZ = 4098
N_CHANNELS = 5
SAMPLES_PER_FRAME = 32




def make_samples(n_samples: int) -> np.ndarray:
    """Offset-binary counts: a few sinusoids around mid-scale plus noise, and a digital channel."""
    rng = np.random.default_rng(0)
    t = np.arange(n_samples) / SAMPLE_RATE_HZ
    analog = 32768 + 12000 * np.sin(2 * np.pi * np.outer(t, [9.2, 4.6, 27.7, 1.1]))
    analog += rng.normal(0, 200, analog.shape)
    digital = ((t * 4.6) % 1.0 < 0.01).astype(float)  # crank index pulse: mostly zero
    samples = np.column_stack([analog, digital]).clip(0, 65535).astype(np.uint16)
    return samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="seconds of data (default 60)")
    parser.add_argument("--repeats", type=int, default=7, help="repeats per figure (default 7)")
    parser.add_argument("--read-size", type=int, default=4096, help="bytes per feed() in the chunked run")
    args = parser.parse_args()

    n_samples = int(args.seconds * SAMPLE_RATE_HZ)
    samples = make_samples(n_samples)
    channel_samples = samples.size
    wire = encode_data_frames(0, 2**32 - n_samples // 2, samples, SAMPLES_PER_FRAME)  # crosses 2**32
    raw_sample_bytes = samples.astype("<u2").tobytes()
    print(
        f"workload: {args.seconds:g} s x {SAMPLE_RATE_HZ} samples/s x {N_CHANNELS} channels = "
        f"{channel_samples:,} channel-samples, {len(wire):,} wire bytes, "
        f"{-(-n_samples // SAMPLES_PER_FRAME):,} frames; "
        f"median of {args.repeats}"
    )

    # correctness of the workload before timing it
    check = StreamDecoder().feed(wire)
    assert len(check.blocks) == 1 and np.array_equal(check.blocks[0].samples, samples)

    def decode_one_feed() -> None:
        StreamDecoder().feed(wire)

    chunks = [wire[i : i + args.read_size] for i in range(0, len(wire), args.read_size)]

    def decode_chunked() -> None:
        dec = StreamDecoder()
        for c in chunks:
            dec.feed(c)

    def encode_all() -> None:
        encode_data_frames(0, 0, samples, SAMPLES_PER_FRAME)

    frame_slices = [samples[k : k + SAMPLES_PER_FRAME] for k in range(0, n_samples, SAMPLES_PER_FRAME)]

    def encode_per_frame() -> None:
        for k, s in enumerate(frame_slices):
            encode_data_frame(0, k * SAMPLES_PER_FRAME, s)

    t_crc = median_time(lambda: zlib.crc32(wire), args.repeats)
    t_copy = median_time(lambda: np.frombuffer(raw_sample_bytes, dtype="<u2").copy(), args.repeats)
    rows = [
        ("decode, one feed of everything", median_time(decode_one_feed, args.repeats)),
        (f"decode, feeds of {args.read_size} bytes", median_time(decode_chunked, args.repeats)),
        ("encode_data_frames (compiled)", median_time(encode_all, args.repeats)),
        ("encode_data_frame per frame (loop)", median_time(encode_per_frame, max(3, args.repeats // 2))),
    ]
    print(f"{'':40s} {'time':>10s} {'Mch-samples/s':>14s} {'x crc32':>9s} {'x copy':>9s}")
    print(f"{'baseline zlib.crc32(wire)':40s} {t_crc * 1e3:8.2f}ms {channel_samples / t_crc / 1e6:14.1f}")
    print(f"{'baseline frombuffer(samples).copy()':40s} {t_copy * 1e3:8.2f}ms {channel_samples / t_copy / 1e6:14.1f}")
    for name, t in rows:
        print(
            f"{name:40s} {t * 1e3:8.2f}ms {channel_samples / t / 1e6:14.1f} "
            f"{t / t_crc:9.1f} {t / t_copy:9.1f}"
        )
    realtime = channel_samples / args.seconds
    t_dec = rows[1][1]
    print(
        f"real time needs {realtime / 1e6:.3f} Mch-samples/s; chunked decoding runs "
        f"{args.seconds / t_dec:,.0f}x faster than real time"
    )


if __name__ == "__main__":
    main()
