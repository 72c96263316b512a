"""Append throughput of SessionWriter (with journal) against bare h5py, same blocks, same run.

Run: ``.venv/bin/python benchmarks/bench_session.py [--samples N] [--repeats R]``

For 5 uint16 channels and block sizes of 32 and 4096 samples, it measures

* ``bare h5py``: one resizable (n, 5) chunked dataset, ``resize`` + slice write per block, then
  ``flush`` and close (no journal, no SWMR, no crash safety);
* ``SessionWriter``: the full labrig path (journal with CRC records and periodic fsync, SWMR,
  five 1-D datasets, close with final status).

Throughput is channel-samples per second (samples x channels / wall time), the median of the
repeats. The ratio SessionWriter / bare h5py has a target of >= 0.4.

Then, in the session's own layout (five 1-D datasets of 16384-sample chunks, 65 536-sample blocks,
no journal, no SWMR), how labrig writes the channel data: slice assignment (``ds[a:b] = col``) against
whole chunks straight to the file (``labrig.session._ChannelColumns``, ``write_direct_chunk``).
No assertions.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

from labrig.session import ChannelSpec, SessionWriter, _ChannelColumns

N_CHANNELS = 5


def channels() -> list[ChannelSpec]:
    return [ChannelSpec(f"ch{i}", f"ch{i}_V", "V", 1e-4, 0.0) for i in range(N_CHANNELS)]


def make_blocks(total: int, block: int) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    data = rng.integers(0, 65536, size=(total, N_CHANNELS), dtype=np.uint16)
    return [data[i : i + block] for i in range(0, total, block)]


def bench_bare(path: Path, blocks: list[np.ndarray], chunk: int = 4096) -> tuple[float, float]:
    """(append-loop seconds incl. final flush, end-to-end seconds incl. create and close)."""
    t0 = time.perf_counter()
    with h5py.File(path, "w", libver=("v110", "v110")) as f:
        ds = f.create_dataset("x", shape=(0, N_CHANNELS), maxshape=(None, N_CHANNELS), chunks=(chunk, N_CHANNELS),
                              dtype=np.uint16)
        t1 = time.perf_counter()
        n = 0
        for b in blocks:
            m = b.shape[0]
            ds.resize((n + m, N_CHANNELS))
            ds[n : n + m] = b
            n += m
        f.flush()
        t2 = time.perf_counter()
    return t2 - t1, time.perf_counter() - t0


def bench_session(path: Path, blocks: list[np.ndarray]) -> tuple[float, float]:
    """(append-loop seconds incl. final flush + fsync, end-to-end seconds incl. create and close)."""
    t0 = time.perf_counter()
    w = SessionWriter(path, channels(), journal=True)
    t1 = time.perf_counter()
    n = 0
    for b in blocks:
        w.append(n, b)
        n += b.shape[0]
    w.flush()
    t2 = time.perf_counter()
    w.close()
    return t2 - t1, time.perf_counter() - t0


def bench_columns(path: Path, columns: np.ndarray, whole_chunks: bool, chunk: int = 16384,
                  block: int = 1 << 16) -> float:
    """Seconds to write ``columns`` ((n_channels, n) uint16) in ``block``-sample pieces, flushed."""
    t0 = time.perf_counter()
    with h5py.File(path, "w", libver=("v110", "v110")) as f:
        dss = [f.create_dataset(f"ch{i}", shape=(0,), maxshape=(None,), chunks=(chunk,), dtype=np.uint16, fillvalue=0)
               for i in range(len(columns))]
        writer = _ChannelColumns(dss) if whole_chunks else None
        n = columns.shape[1]
        for a in range(0, n, block):
            piece = columns[:, a : a + block]
            if writer is not None:
                writer.append(piece)
            else:
                for ds, col in zip(dss, piece):
                    ds.resize((a + len(col),))
                    ds[a:] = col
        if writer is not None:
            writer.sync()
        f.flush()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2_000_000, help="samples per run (default 2e6 = 488 s of data)")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    print(f"{N_CHANNELS} uint16 channels, {args.samples} samples per run, median of {args.repeats} repeats")
    print("append = append loop + final flush (SessionWriter: + journal fsync); total = incl. create/close (fsyncs)")
    print(f"{'block':>6} {'phase':>7} {'bare h5py [ch-samples/s]':>26} {'SessionWriter [ch-samples/s]':>30} {'ratio':>7}")
    with tempfile.TemporaryDirectory() as tmp:
        for block in (32, 4096):
            blocks = make_blocks(args.samples, block)
            bare, sess = [], []
            for r in range(args.repeats):
                p1, p2 = Path(tmp) / f"bare{block}_{r}.h5", Path(tmp) / f"sess{block}_{r}.h5"
                bare.append(bench_bare(p1, blocks))
                sess.append(bench_session(p2, blocks))
                p1.unlink()
                p2.unlink()
            for k, phase in enumerate(("append", "total")):
                rate_bare = args.samples * N_CHANNELS / statistics.median(t[k] for t in bare)
                rate_sess = args.samples * N_CHANNELS / statistics.median(t[k] for t in sess)
                print(f"{block:>6} {phase:>7} {rate_bare:>26.3e} {rate_sess:>30.3e} {rate_sess / rate_bare:>7.2f}")
        print("target: ratio >= 0.4; real time needs 4098 samples/s x 5 = 2.05e4 ch-samples/s")
        columns = np.ascontiguousarray(make_blocks(args.samples, args.samples)[0].T)
        times = {}
        for whole in (False, True):
            times[whole] = statistics.median(bench_columns(Path(tmp) / f"cols{whole}_{r}.h5", columns, whole)
                                             for r in range(args.repeats))
        print("session layout (5 x 1-D, 16384-sample chunks), 65536-sample blocks, no journal:")
        for whole, label in ((False, "slice assignment"), (True, "whole chunks (write_direct_chunk)")):
            print(f"   {label:<36} {args.samples * N_CHANNELS / times[whole]:12.3e} ch-samples/s"
                  f"  ({times[whole] * 1e3:6.1f} ms)   x slice: {times[False] / times[whole]:4.2f}")


if __name__ == "__main__":
    main()
