"""The acquisition's reader threads and aligner: one :class:`_StreamReader` per serial stream decodes frames
and hands blocks over a bounded queue (a full queue is an overrun, recorded as a gap); it maps the device
counter onto the session sample index, times counter discontinuities with the host clock, and is the
watchdog (no valid sample for ``watchdog_s`` ends it with a DeviceError). :class:`_Aligner` merges the
streams onto the one session sample index. Used by :class:`labrig.acquisition.Acquisition`.
"""
from __future__ import annotations

import collections
import queue
import threading
import time
from typing import Any, Sequence

import numpy as np

from labrig.config import SAMPLE_PERIOD_S
from labrig.drivers.daq import DaqDevice
from labrig.drivers.protocol import COUNTER_MODULUS, DataBlock, DecodeResult
from labrig.errors import DeviceError, LabrigError

#: reads (about 0.25 s each at real time) over which the host clock times a counter discontinuity: the
#: earliest of them wins, so more reads give a loaded machine more chances of one prompt read (4 placed the
#: samples after a reset 0.26 s late once in a full test run; 8 holds them 2 s, for the display only)
BOUNDARY_READS = 8


class _StreamReader(threading.Thread):
    """Reads one device and puts (stream, first_index, samples) on the queue.

    Maps the device counter onto the session sample index: ``index = delivered counter + offset``,
    the offset fixed by the first frame against the start reply and moved only at a counter
    discontinuity (see :meth:`_boundary`). Ends with ``error`` set when the device fails, sends
    frames of another width than it identified, or sends no valid sample for ``watchdog_s``.
    """

    def __init__(self, index: int, device: DaqDevice, first_counter: int | None, out: queue.Queue,
                 stop: threading.Event, *, width: int, watchdog_s: float | None, started_at: float) -> None:
        super().__init__(name=f"labrig-reader-{index}", daemon=True)
        self.index, self.device, self.first_counter = index, device, first_counter
        self.out, self.stop_event = out, stop
        self.width, self.watchdog_s, self.started_at = width, watchdog_s, started_at
        self.error: BaseException | None = None
        self.error_status = "interrupted"  # the session status an error of this stream leads to
        self.corrupt_frames = 0  # all received (the live count)
        #: (session index where the loss they caused begins, corrupt frames): which belong to the session
        self.corrupt_at: list[tuple[int, int]] = []
        self.trailing_corrupt = 0  # corrupt frames after the last good one, when the stream ended by itself
        self.overrun: list[tuple[int, int]] = []
        self.discontinuities: list[tuple[int, int, str]] = []  # (first index, gap samples, reason)
        self.warnings: list[str] = []
        self._offset: int | None = None
        self._end = 0  # session index after the last sample delivered
        self._leads: collections.deque[float] = collections.deque(maxlen=16)  # index - host time / period, per read
        self._held: dict[str, Any] | None = None  # blocks after a discontinuity, while the host clock times it

    def run(self) -> None:
        last_data = time.monotonic()
        corrupt_since = 0
        try:
            while not self.stop_event.is_set():
                result = self.device.read()
                now = self.device.received_at if result.blocks else time.monotonic()
                self.corrupt_frames += result.corrupt_frames
                if result.blocks:
                    last_data, corrupt_since = now, 0
                    self._deliver(result, now)
                else:
                    corrupt_since += result.corrupt_frames
                    if self.watchdog_s is not None and now - last_data > self.watchdog_s:
                        raise DeviceError(self._stalled_message(corrupt_since))
        except LabrigError as exc:
            self.error = exc
        except BaseException as exc:  # noqa: BLE001 - a bug: the acquisition closes the session as failed and re-raises it
            self.error, self.error_status = exc, "failed"
        finally:
            if self._held is not None:
                self._close_boundary()
            if self.error is not None:
                self.trailing_corrupt = self.device.decoder.corrupt_pending
            self.out.put((self.index, None, None))

    def _stalled_message(self, corrupt: int) -> str:
        what = (f"no valid data for {self.watchdog_s:g} s, only {corrupt} corrupt frame(s) — wrong baud rate, "
                "a noisy cable or not a labrig DAQ?") if corrupt else \
            f"no data for {self.watchdog_s:g} s — the device stopped sending"
        return f"{self.device.url}: {what}; check that it is powered and streaming (or raise --watchdog)"

    def _deliver(self, result: DecodeResult, now: float) -> None:
        starts = {d.first_sample: d for d in result.discontinuities}
        for block in result.blocks:
            width = block.samples.shape[1]
            if width != self.width:
                self.error_status = "failed"
                raise DeviceError(f"{self.device.url}: the device identified {self.width} channels but sends frames of "
                                  f"{width}; check its firmware and channel configuration")
            if self._offset is None:
                self._first_offset(block)
            elif block.first_sample in starts:
                self._open_boundary(block, starts.pop(block.first_sample).describe())
            if self._held is not None:
                self._held["blocks"].append(block)
                self._held["after"] += len(block.samples)
            else:
                self._put(block.first_sample + self._offset, block.samples, block.corrupt_frames)
        held = self._held
        if held is None:
            self._leads.append(self._end - now / SAMPLE_PERIOD_S)
            return
        # where the host clock puts the boundary; a late read only puts it later, so the earliest estimate wins
        held["estimate"] = min(held["estimate"], now / SAMPLE_PERIOD_S + held["lead"] - held["after"])
        held["reads"] += 1
        if held["reads"] >= BOUNDARY_READS:
            self._close_boundary()

    def _put(self, first: int, samples: np.ndarray, corrupt: int) -> None:
        self.corrupt_at.append((self._end, corrupt))
        self._end = first + len(samples)
        try:
            self.out.put_nowait((self.index, first, samples))
        except queue.Full:
            self.overrun.append((first, len(samples)))

    def _first_offset(self, block: DataBlock) -> None:
        """The offset from the first frame: a counter past the start reply's first sample by no more than
        the samples the device can have taken since (plus 1 s) leaves that many samples lost at the start
        (exact); any other counter disagrees with the reply: a discontinuity before sample 0."""
        if self.first_counter is None:  # a free-running device: the session starts at its first frame
            self._offset = -block.first_sample
            return
        ahead = (block.first_sample - self.first_counter) % COUNTER_MODULUS
        if ahead <= (time.monotonic() - self.started_at + 1.0) / SAMPLE_PERIOD_S:
            self._offset = ahead - block.first_sample
            return
        self._offset = -block.first_sample
        self._open_boundary(block, f"start reply announced first sample {self.first_counter % COUNTER_MODULUS}, "
                                   f"the first frame has counter {block.first_sample % COUNTER_MODULUS}")

    def _open_boundary(self, block: DataBlock, what: str) -> None:
        """A counter discontinuity before ``block``: the device clock does not say how much time passed.
        The blocks from here on are held for BOUNDARY_READS reads while the host clock times the boundary."""
        if self._held is not None:
            self._close_boundary()
        # the most advanced (index - host time) of recent reads is the least delayed: it times samples best
        lead = max(self._leads) if self._leads else -self.started_at / SAMPLE_PERIOD_S
        self._held = {"index": block.first_sample + self._offset, "what": what, "lead": lead,
                      "estimate": float("inf"), "after": 0, "reads": 0, "blocks": []}

    def _close_boundary(self) -> None:
        """Put the held blocks after a gap of the host clock's estimate (at least one sample, so that
        the boundary is on record)."""
        held, self._held = self._held, None
        index, what = held["index"], held["what"]
        gap = max(1, int(round(held["estimate"] - index))) if np.isfinite(held["estimate"]) else 1
        self._offset += gap
        self.discontinuities.append((index, gap, f"counter discontinuity: {what}; the gap length is the host clock's estimate"))
        self.warnings.append(f"{self.device.url}: {what} at sample {index}: recorded as a gap of {gap} samples estimated "
                             "from the host clock; times across it are not the device's")
        for block in held["blocks"]:
            self._put(block.first_sample + self._offset, block.samples, block.corrupt_frames)


class _Aligner:
    """Merges the blocks of several streams onto the one session sample index."""

    def __init__(self, widths: Sequence[int]) -> None:
        self.widths = list(widths)
        self.cols = np.cumsum([0] + self.widths)
        self.blocks: list[list[tuple[int, np.ndarray]]] = [[] for _ in widths]
        self.end = [0] * len(widths)
        self.done = [False] * len(widths)
        self.written = 0

    def push(self, stream: int, first: int, samples: np.ndarray) -> None:
        self.blocks[stream].append((first, samples))
        self.end[stream] = max(self.end[stream], first + len(samples))

    def pop(self, final: bool = False) -> tuple[np.ndarray, np.ndarray] | None:
        """Return (combined raw (n, width), valid mask (n,)) from ``written`` up to what all streams have."""
        ends = [e for e, d in zip(self.end, self.done) if not d] if not final else self.end
        ready = min(ends) if ends else max(self.end)
        ready = max(ready, self.written) if not final else max(self.end)
        n = ready - self.written
        if n <= 0:
            return None
        out = np.zeros((n, self.cols[-1]), dtype=np.uint16)
        valid = np.zeros((len(self.widths), n), dtype=bool)
        for s, blocks in enumerate(self.blocks):
            keep = []
            for first, samples in blocks:
                a, b = max(first, self.written), min(first + len(samples), ready)
                if b > a:
                    out[a - self.written:b - self.written, self.cols[s]:self.cols[s + 1]] = samples[a - first:b - first]
                    valid[s, a - self.written:b - self.written] = True
                if first + len(samples) > ready:
                    keep.append((first, samples))
            self.blocks[s] = keep
        self.written = ready
        return out, valid.all(axis=0)
