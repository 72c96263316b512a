"""What the live view shows, fed block by block: envelopes, crank speed, impacts, revolutions, gaps.

A :class:`LiveSource` is fed raw counts exactly as the acquisition writes them (``first_sample``, a
``(n, n_channels)`` uint16 block and its valid mask) — in-process by the recorder (it is an
acquisition *monitor*: :meth:`begin` with the channel specs, then :meth:`block` per written block,
which only queues the block so the writer never waits), or by a SWMR tailer thread
(:mod:`labrig.live.tail`). A worker thread turns the queued blocks into physical units, a min/max
envelope (:class:`~labrig.live.envelope.EnvelopeRing`), crank index pulses, impacts and gaps, a few
times a second. Everything is held in bounded buffers sized from the display window.
"""
from __future__ import annotations

import collections
import math
import threading
import time
import warnings
from contextlib import contextmanager
from typing import Any, Iterator, Sequence

import numpy as np

from labrig.live.envelope import EnvelopeRing
from labrig.live.impacts import impact_classes, impact_detector
from labrig.rig import SAMPLE_PERIOD_S

__all__ = ["LiveSource", "DEFAULT_WINDOW_S"]

DEFAULT_WINDOW_S = 10.0
#: seconds of samples that may wait for the worker; beyond, the recorder's blocks are dropped from the
#: display (never from the recording) and the page says so
QUEUE_S = 4.0
PROCESS_INTERVAL_S = 0.25  # as often as the page asks
REVOLUTIONS_KEPT = 40
WARNINGS_KEPT = 20
#: channels that are not drawn as a trace (the digital bit field carries the crank index pulse)
_DIGITAL = "digital"
_ACCEL = "accel"
_TACH = "tach"


def _runs(mask: np.ndarray) -> np.ndarray:
    """(k, 2) rows (start, stop) of the runs of True in a boolean mask."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.view(np.int8), [0]))))
    return edges.reshape(-1, 2)


class LiveSource:
    """State of the live view, fed with raw blocks; thread-safe.

    Parameters
    ----------
    window_s : seconds of every channel kept for display
    max_points : envelope buckets over the window (display resolution)
    title : what is being watched (shown in the page header)
    """

    def __init__(self, *, window_s: float = DEFAULT_WINDOW_S, max_points: int = 1500, title: str = "") -> None:
        if not window_s > 0:
            raise ValueError(f"display window must be positive seconds, got {window_s}")
        self.window_s = float(window_s)
        self.max_points = int(max_points)
        self.title = title
        self.status = "waiting"
        self.status_reason = ""
        self._lock = threading.Lock()
        self._queue: collections.deque[tuple[int, np.ndarray, np.ndarray | None]] = collections.deque()
        self._queued = 0  # samples in the queue
        self._max_queued = int(QUEUE_S / SAMPLE_PERIOD_S)
        self._wake = threading.Condition()
        self._draining = threading.Lock()  # one drain at a time, so blocks are processed in order
        self._ready = threading.Event()
        self._stop = threading.Event()
        self._worker: threading.Thread | None = None
        self.dropped_blocks = 0
        self._stats: dict[str, Any] = {}
        self._warnings: collections.deque[str] = collections.deque(maxlen=WARNINGS_KEPT)
        self._n_warnings = 0
        self._arrivals: collections.deque[tuple[float, int]] = collections.deque(maxlen=64)  # (time, samples)
        self.ring: EnvelopeRing | None = None

    # --- configuration ----------------------------------------------------------------------
    def begin(self, specs: Sequence[Any], sample_period_s: float = SAMPLE_PERIOD_S) -> None:
        """Set the channels (``ChannelSpec``-like: name, physical_name, units, scale, offset, calibration).

        Called by the acquisition once its channels are known, or by the SWMR tailer.
        """
        from labrig.drivers.sensors import DigitalChannel

        with self._lock:
            self.sample_period_s = float(sample_period_s)
            self.fs = 1.0 / self.sample_period_s
            names = [s.name for s in specs]
            self._cols = [i for i, s in enumerate(specs) if s.name != _DIGITAL]
            self.channels = [{"name": specs[i].name, "physical_name": specs[i].physical_name,
                              "units": specs[i].units} for i in self._cols]
            self._scale = np.array([specs[i].scale for i in self._cols], dtype=np.float64)
            self._offset = np.array([specs[i].offset for i in self._cols], dtype=np.float64)
            self._digital_col = names.index(_DIGITAL) if _DIGITAL in names else None
            self._digital = DigitalChannel(**{k: v for k, v in (specs[self._digital_col].calibration or {}).items()
                                              if k == "index_bit"}) if self._digital_col is not None else None
            trace_names = [c["name"] for c in self.channels]
            self._accel = trace_names.index(_ACCEL) if _ACCEL in trace_names else None
            self._tach = trace_names.index(_TACH) if _TACH in trace_names else None
            window_samples = int(math.ceil(self.window_s * self.fs))
            self.ring = EnvelopeRing(len(self._cols), window_samples, self.max_points)
            kept_s = self.ring.n_buckets * self.ring.bucket_samples * self.sample_period_s
            # pulses, impacts and gaps within the window (bounded by their own deques)
            self._index: collections.deque[int] = collections.deque(maxlen=4 * REVOLUTIONS_KEPT + 64)
            # transients (sample, peak |a|, band-passed size); which are impacts: impact_classes, as the analysis
            self._impacts: collections.deque[tuple[int, float, float]] = collections.deque(maxlen=max(256, int(200 * kept_s)))
            self._is_impact: np.ndarray = np.zeros(0, dtype=bool)
            self._gaps: collections.deque[tuple[int, int]] = collections.deque(maxlen=256)
            # [rev, start, impacts, final]: final once complete (the count then joins stats' total for good)
            self._revs: collections.deque[list[int]] = collections.deque(maxlen=REVOLUTIONS_KEPT)
            self._n_index = 0
            self._n_impacts = 0
            self._n_gaps = 0
            self._lost = 0
            self._previous_word = 0
            self._detect = impact_detector(self.fs)
            self._crank_rpm = float("nan")
            self._t_begin = time.monotonic()
            self.status = "recording"
        self._ready.set()

    # --- feeding ----------------------------------------------------------------------------
    def block(self, first_sample: int, raw: np.ndarray, valid: np.ndarray | None = None, *,
              wait: bool = False) -> None:
        """Queue a block of raw counts ``(n, n_channels)`` starting at ``first_sample``.

        ``valid`` marks the samples that arrived (False: lost, a gap). With ``wait=False`` (the
        recorder) a full queue drops the block from the display (counted, shown as a warning); the
        SWMR tailer waits instead.
        """
        item = (int(first_sample), np.array(raw, copy=True), None if valid is None else np.array(valid, copy=True))
        n = len(item[1])
        with self._wake:
            while self._queued + n > self._max_queued and self._queued:
                if not wait:
                    self.dropped_blocks += 1
                    return
                self._wake.notify_all()
                if self._stop.is_set():
                    return
                self._wake.wait(0.1)
            self._queue.append(item)
            self._queued += n
            if self._queued >= self._max_queued // 2:
                self._wake.notify_all()  # the worker takes it now, not at its next tick

    @property
    def queued_samples(self) -> int:
        """Samples waiting for the worker."""
        return self._queued

    def progress(self, p: Any) -> None:
        """Take the acquisition's progress snapshot (lost samples, corrupt frames, target)."""
        self.update_stats(lost_samples=int(p.lost_samples), corrupt_frames=int(p.corrupt_frames),
                          target_samples=p.target_samples)

    def update_stats(self, **stats: Any) -> None:
        """Numbers shown in the page header as they are (``lost_samples``, ``corrupt_frames``, ...)."""
        with self._lock:
            self._stats.update(stats)

    def warn(self, message: str) -> None:
        """Show a warning in the page (the last :data:`WARNINGS_KEPT` are kept)."""
        with self._lock:
            self._warnings.append(str(message))
            self._n_warnings += 1

    @contextmanager
    def capture_warnings(self) -> Iterator[None]:
        """Within the block, Python warnings (e.g. sensor health) also go to the page."""
        with warnings.catch_warnings():
            shown = warnings.showwarning

            def show(message, category, filename, lineno, file=None, line=None):  # noqa: ANN001
                self.warn(f"{category.__name__}: {message}")
                shown(message, category, filename, lineno, file, line)

            warnings.showwarning = show
            yield

    def finish(self, status: str, reason: str = "") -> None:
        """The recording ended (``status`` as in the session: complete, interrupted, failed)."""
        self.drain()
        with self._lock:
            if getattr(self, "_detect", None) is not None:  # what the detector still held back: nothing more will come
                self._add_transients(self._detect.finish())
                self._classify()
            self.status, self.status_reason = status, reason

    # --- worker -----------------------------------------------------------------------------
    def start(self) -> "LiveSource":
        """Start the worker thread that processes the queued blocks."""
        if self._worker is None:
            self._worker = threading.Thread(target=self._run, name="labrig-live-source", daemon=True)
            self._worker.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        with self._wake:
            self._wake.notify_all()
        if self._worker is not None:
            self._worker.join(timeout=5)
            self._worker = None

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._wake:
                if self._queued < self._max_queued // 2:
                    self._wake.wait(PROCESS_INTERVAL_S)
            try:
                self.drain()
            except Exception as exc:  # noqa: BLE001 - the display must never take the recording down
                self.warn(f"live view: {type(exc).__name__}: {exc}")

    def drain(self) -> int:
        """Process every queued block now (in order, one drain at a time); returns the samples processed."""
        with self._draining:
            return self._drain()

    def _drain(self) -> int:
        with self._wake:
            items = list(self._queue)
            self._queue.clear()
            self._queued = 0
            self._wake.notify_all()  # a waiting tailer may queue again
        if not items or not self._ready.is_set():
            return 0
        accel_parts: list[tuple[int, np.ndarray]] = []
        n = 0
        blocks = [(first, raw, np.ones(len(raw), dtype=bool) if valid is None else valid) for first, raw, valid in items]
        with self._lock:
            for first, (raw, valid) in _contiguous(blocks):  # one pass per run of blocks that follow each other
                n += self._process(first, raw, valid, accel_parts)
            found = 0
            for first, (accel,) in _contiguous(accel_parts):  # one detector call per contiguous run
                found += self._add_transients(self._detect(first, accel))
            if found or self._revs_changed:
                self._classify()
            self._arrivals.append((time.monotonic(), self.ring.next_sample))
        return n

    def _add_transients(self, found: tuple[np.ndarray, np.ndarray, np.ndarray]) -> int:
        """Keep the detector's transients (sample, peak |a|, band-passed size); returns how many."""
        samples, peaks, sizes = found
        self._impacts.extend(zip(samples.tolist(), peaks.tolist(), sizes.tolist()))
        return int(samples.size)

    def _rate_hz(self) -> float:
        """Samples per second arriving, over the last ~2 s (NaN before a second has passed)."""
        now = time.monotonic()
        recent = [a for a in self._arrivals if now - a[0] <= 2.5]
        if len(recent) < 2 or recent[-1][0] - recent[0][0] < 1.0:
            return float("nan")
        return (recent[-1][1] - recent[0][1]) / (recent[-1][0] - recent[0][0])

    def _process(self, first: int, raw: np.ndarray, valid: np.ndarray | None,
                 accel_parts: list[tuple[int, np.ndarray]]) -> int:
        raw = raw.reshape(len(raw), -1)
        if valid is None or valid.all():
            runs = np.array([[0, len(raw)]]) if len(raw) else np.zeros((0, 2), dtype=np.int64)
        else:
            runs = _runs(valid)
            for a, b in _runs(~valid):
                self._add_gap(first + int(a), int(b - a))
        for a, b in runs:
            a, b = int(a), int(b)
            if first + a < self.ring.next_sample:  # already seen (a tailer re-read): skip
                a = min(b, self.ring.next_sample - first)
                if a >= b:
                    continue
            elif first + a > self.ring.next_sample and self.ring.next_sample > 0 and not self._covered(first + a):
                self._add_gap(self.ring.next_sample, first + a - self.ring.next_sample)
            block = raw[a:b]
            phys = block[:, self._cols].astype(np.float64) * self._scale + self._offset
            self.ring.push(first + a, phys)
            if self._accel is not None:
                accel_parts.append((first + a, phys[:, self._accel]))
            if self._tach is not None:
                self._crank_rpm = float(phys[-256:, self._tach].mean())
            if self._digital is not None:
                words = block[:, self._digital_col]
                previous = self._previous_word if first + a == self._word_at else 0
                for e in self._digital.rising_edges(words, previous):
                    self._add_index(first + a + int(e))
                self._previous_word, self._word_at = int(words[-1]), first + b
        return int(sum(b - a for a, b in runs))

    _word_at = 0

    def _covered(self, sample: int) -> bool:
        """Whether the samples up to ``sample`` are already accounted for as a gap."""
        return bool(self._gaps) and self._gaps[-1][0] + self._gaps[-1][1] >= sample

    def _add_gap(self, first: int, count: int) -> None:
        if count <= 0:
            return
        if self._gaps and self._gaps[-1][0] + self._gaps[-1][1] == first:
            self._gaps[-1] = (self._gaps[-1][0], self._gaps[-1][1] + count)
        else:
            self._gaps.append((first, count))
            self._n_gaps += 1
        self._lost += count

    _revs_changed = False

    def _add_index(self, sample: int) -> None:
        self._index.append(sample)
        self._n_index += 1
        self._revs.append([self._n_index, sample, 0, 0])  # the detector lags the pulses: its impacts come later
        self._revs_changed = True

    def _classify(self) -> None:
        """Impacts among the kept transients (:func:`impact_classes`, the analysis' rule) and the revolutions'
        counts; a revolution's count is final once it is complete, and only then joins ``stats.impacts``."""
        self._revs_changed = False
        if not self._impacts:
            return
        samples, _, sizes = (np.asarray(c) for c in zip(*self._impacts))
        self._is_impact, _ = impact_classes(samples, sizes, np.asarray(self._index, dtype=np.int64))
        hits = samples[self._is_impact]
        final_up_to = self._detect.final_up_to()
        for i, rev in enumerate(self._revs):
            if rev[3]:
                continue
            end = self._revs[i + 1][1] if i + 1 < len(self._revs) else None
            rev[2] = int(np.count_nonzero((hits >= rev[1]) & (hits < end if end is not None else True)))
            if end is not None and end <= final_up_to:
                rev[3] = 1
                self._n_impacts += rev[2]

    # --- reading ----------------------------------------------------------------------------
    def meta(self) -> dict[str, Any]:
        """Channels, units and display window (JSON-able)."""
        self._ready.wait(timeout=0)
        with self._lock:
            if self.ring is None:
                return {"ready": False, "title": self.title, "window_s": self.window_s}
            return {"ready": True, "title": self.title, "window_s": self.window_s, "channels": self.channels,
                    "sample_period_s": self.sample_period_s,
                    "bucket_s": self.ring.bucket_samples * self.sample_period_s, "n_buckets": self.ring.n_buckets}

    def _revolutions(self, period_s: float) -> list[dict]:
        """The kept revolutions for the page (:func:`_revolutions_of`; called under the lock)."""
        return _revolutions_of(self._revs, self._detect.final_up_to(), period_s)

    def snapshot(self, since_bucket: int = -1) -> dict[str, Any]:
        """The display state (JSON-able): envelope buckets from ``since_bucket`` on, and the window's
        impacts, crank index pulses, revolutions, gaps, warnings and statistics. Times in s of the
        session clock; NaN (no data) as None."""
        with self._lock:
            if self.ring is None:
                return {"ready": False, "status": self.status}
            ring, T = self.ring, self.sample_period_s
            env = ring.since(since_bucket)
            end = ring.next_sample
            start = max(0, end - ring.n_buckets * ring.bucket_samples)
            stats = dict(self._stats)
            stats.update(n_samples=int(end), rate_hz=_num(self._rate_hz()), crank_rpm=_num(self._crank_rpm), impacts=self._n_impacts,
                         revolutions=self._n_index, gaps=self._n_gaps, gap_samples=self._lost,
                         display_dropped_blocks=self.dropped_blocks, warnings=self._n_warnings,
                         elapsed_s=time.monotonic() - self._t_begin)
            warn = list(self._warnings)
            if self.dropped_blocks:
                warn.append(f"live view fell behind: {self.dropped_blocks} block(s) not drawn (all are recorded)")
            return {
                "ready": True,
                "status": self.status,
                "status_reason": self.status_reason,
                "last_bucket": int(ring.last_bucket),
                "t_end_s": end * T,
                "envelope": {"first_bucket": int(env.bucket[0]) if len(env.bucket) else 0,
                             "lo": [_nulls(env.lo[:, c]) for c in range(ring.n_channels)],
                             "hi": [_nulls(env.hi[:, c]) for c in range(ring.n_channels)]},
                "impacts": [[s * T, p, int(imp)] for (s, p, _), imp in zip(self._impacts, self._is_impact) if s >= start],
                "index_t_s": [s * T for s in self._index if s >= start],
                "revolutions": self._revolutions(T),
                "gaps": [[g * T, c * T] for g, c in self._gaps if g + c >= start],
                "warnings": warn,
                "stats": stats,
            }


def _revolutions_of(revs: Sequence[Sequence[int]], final_up_to: int, period_s: float) -> list[dict]:
    """The per-revolution counts for the page: a revolution is ``complete`` when it has ended (the next index
    pulse came) and the detector has reported every impact up to its end (``final_up_to``, a sample); the
    rest are still counting.

    >>> [r["complete"] for r in _revolutions_of([[1, 0, 2], [2, 100, 1], [3, 200, 0]], 150, 0.01)]
    [True, False, False]
    """
    out = []
    for i, (rev, start, count, *_) in enumerate(revs):
        ended = i + 1 < len(revs)
        out.append({"revolution": rev, "t_s": start * period_s, "impacts": count,
                    "complete": bool(ended and revs[i + 1][1] <= final_up_to)})
    return out


def _contiguous(parts: Sequence[tuple]) -> Iterator[tuple[int, list[np.ndarray]]]:
    """Join consecutive ``(first, array, ...)`` parts whose samples follow each other without a hole:
    yields ``(first, [joined array, ...])`` per run (the arrays of a part have the same length)."""
    run_first, run, end = 0, [], None
    for first, *arrays in parts:
        if run and first != end:
            yield run_first, [np.concatenate(col) for col in zip(*run)]
            run = []
        if not run:
            run_first = first
        run.append(arrays)
        end = first + len(arrays[0])
    if run:
        yield run_first, [np.concatenate(col) for col in zip(*run)]


def _num(x: float) -> float | None:
    return None if not np.isfinite(x) else float(x)


def _nulls(a: np.ndarray) -> list[float | None]:
    """Floats for JSON, NaN as None (JSON has no NaN), rounded to 6 significant digits."""
    out = np.asarray(a, dtype=np.float64)
    finite = np.isfinite(out)
    if finite.all():
        return [float(f"{v:.6g}") for v in out.tolist()]
    return [float(f"{v:.6g}") if ok else None for v, ok in zip(out.tolist(), finite.tolist())]
