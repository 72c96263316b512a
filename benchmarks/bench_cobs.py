"""Does the compiled COBS + CRC-32 path earn its place? labrig's codec against the ``cobs`` package plus
``zlib.crc32`` per frame, on the same bytes, in the same run.

Run: ``python benchmarks/bench_cobs.py [--seconds 60] [--repeats 5]`` (needs the ``bench`` extra:
``pip install -e '.[bench]'``).

Workload: ``--seconds`` of 5-channel data at 4098 samples/s, 32 samples per frame, as the simulated rig
and the firmware send it. Two places where the codec runs:

* **real time** — one rig at 4098 samples/s: what share of one core the decoder (host) and the encoder
  (device side / simulator) take per second of data;
* **rate=max** — as fast as it goes (replays, the simulator at ``rate=max``, benchmarks): throughput in
  channel-samples per second.

The reference pipeline is what a user would write by hand: split the stream at ``0x00``,
``cobs.cobs.decode`` each frame, check ``zlib.crc32``, ``np.frombuffer`` the samples (and for encoding,
``cobs.cobs.encode(payload + crc) + b"\\0"`` per frame). Ratios are reference time / labrig time (higher:
labrig faster). No assertions: the decision they support is written in README.md ("Dependencies").
"""
from __future__ import annotations

import argparse
import struct
import zlib

import numpy as np

from _timing import median_time  # noqa: E402  (benchmarks/ is on sys.path when run as a script)
from bench_protocol import N_CHANNELS, SAMPLE_RATE_HZ, SAMPLES_PER_FRAME, make_samples  # noqa: E402
from labrig.drivers.protocol import StreamDecoder, encode_data_frames


def reference_encode(samples: np.ndarray) -> bytes:
    from cobs import cobs

    out = []
    for first in range(0, samples.shape[0], SAMPLES_PER_FRAME):
        block = samples[first:first + SAMPLES_PER_FRAME]
        content = struct.pack("<BBBIHB", 1, 1, 0, first, block.shape[0], N_CHANNELS) + block.astype("<u2").tobytes()
        out.append(cobs.encode(content + struct.pack("<I", zlib.crc32(content))) + b"\x00")
    return b"".join(out)


def reference_decode(wire: bytes) -> np.ndarray:
    from cobs import cobs

    pieces = []
    for raw in wire.split(b"\x00"):
        if not raw:
            continue
        try:
            payload = cobs.decode(raw)
        except cobs.DecodeError:
            continue
        content, crc = payload[:-4], payload[-4:]
        if zlib.crc32(content) != int.from_bytes(crc, "little") or content[1] != 1:
            continue
        n, n_ch = struct.unpack_from("<HB", content, 7)
        pieces.append(np.frombuffer(content, dtype="<u2", offset=10, count=n * n_ch).reshape(n, n_ch))
    return np.concatenate(pieces)


def labrig_decode(wire: bytes) -> np.ndarray:
    result = StreamDecoder().feed(wire)
    return np.concatenate([b.samples for b in result.blocks])


def labrig_encode(samples: np.ndarray) -> bytes:
    return encode_data_frames(0, 0, samples, SAMPLES_PER_FRAME)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    n = int(args.seconds * SAMPLE_RATE_HZ)
    samples = make_samples(n)
    wire = labrig_encode(samples)
    assert reference_encode(samples) == wire, "the two encoders must produce the same bytes"
    np.testing.assert_array_equal(reference_decode(wire), samples)
    np.testing.assert_array_equal(labrig_decode(wire), samples)
    labrig_decode(wire[:4096])  # compile outside the timing
    rows = []
    for what, ours, ref, arg in (("decode", labrig_decode, reference_decode, wire),
                                 ("encode", labrig_encode, reference_encode, samples)):
        t_ours = median_time(lambda: ours(arg), args.repeats)
        t_ref = median_time(lambda: ref(arg), args.repeats)
        rows.append((what, t_ours, t_ref))
    # the simulated device at rate=max: counts and frames in one compiled call, against its counts + the
    # reference encoder (what replacing the compiled encoder would leave)
    from labrig.drivers.simulator import RigSignals, SimConfig

    sig = RigSignals(SimConfig())
    sig.encoded_frames(0, 4096, 0, 0, SAMPLES_PER_FRAME)  # model and compile outside the timing
    assert sig.encoded_frames(0, n, 0, 0, SAMPLES_PER_FRAME) == reference_encode(sig.counts(0, n))
    rows.append(("sim@max", median_time(lambda: sig.encoded_frames(0, n, 0, 0, SAMPLES_PER_FRAME), args.repeats),
                 median_time(lambda: reference_encode(sig.counts(0, n)), args.repeats)))
    ch_samples = n * N_CHANNELS
    print(f"{args.seconds:g} s of 5-channel data ({len(wire) / 1e6:.1f} MB on the wire), median of {args.repeats}")
    print(f"{'':8} {'labrig':>14} {'cobs+zlib':>14} {'ratio':>7} | {'real time: share of a core':>28}")
    for what, t_ours, t_ref in rows:
        print(f"{what:8} {ch_samples / t_ours:10.3g} ch/s {ch_samples / t_ref:10.3g} ch/s {t_ref / t_ours:6.1f}x"
              f" | labrig {100 * t_ours / args.seconds:6.3f} %  cobs+zlib {100 * t_ref / args.seconds:6.3f} %")
    print("decision rule (issue 10): keep the compiled path only where it wins >= 3x where it matters")


if __name__ == "__main__":
    main()
