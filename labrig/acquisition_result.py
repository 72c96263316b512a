"""What an acquisition reports: :class:`Progress` while it runs, :class:`AcquisitionResult` when it ends."""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from labrig.rig import SAMPLE_PERIOD_S

#: the device's own sample clock (Hz)
CLOCK_HZ = 1 / SAMPLE_PERIOD_S
#: a device whose samples arrive at least this fraction of its clock keeps up with it
KEEPS_UP = 0.95
#: the shortest span of arrivals (s) a rate is measured over; below it the samples arrived together
MIN_RATE_SPAN_S = 0.25


@dataclass
class Progress:
    """A snapshot handed to the progress callback (about 4 times a second)."""

    n_samples: int
    target_samples: int | None
    elapsed_s: float
    crank_rpm: float
    rate_hz: float  # as received, from the first sample (:class:`ArrivalRate`; NaN until measurable)
    gaps: int
    lost_samples: int
    corrupt_frames: int


class ArrivalRate:
    """The rate (samples/s) at which a device's samples reach the host, counted from the first sample's arrival.

    Call :meth:`add` with each block's arrival time (s, monotonic) and the samples received so far. A device
    cannot deliver a sample before its clock took it, so the samples received by ``t`` lie on or below the line
    of its clock; a late start (the device still preparing when the host sent ``start``) and the burst of
    samples it took meanwhile lie below it. The rate is therefore the smallest slope from any earlier
    arrival to the last one (over at least ``MIN_RATE_SPAN_S``, and a quarter of the span, against jitter):
    neither the wait before the first sample (a slow DAQ, counted from ``start``) nor the backlog's burst (a
    fast one) distorts it. With ``started_s`` (when the device was started) the samples its clock took before
    the first one arrived are a backlog whose arrival says how fast the link drains it, not the device's clock:
    only later arrivals are references. Memory is bounded: one point per ``step_s`` over the last ``horizon_s``.

    >>> r = ArrivalRate()
    >>> r.add(1.30, 96); r.add(1.36, 2800); r.add(1.42, 5800)    # 1.3 s late, then the backlog...
    >>> for k in range(1, 41):
    ...     r.add(1.42 + 0.05 * k, 5800 + round(0.05 * k * 4098))   # ...then real time
    >>> round(r.rate_hz())
    4098
    >>> one = ArrivalRate(); one.add(1.75, 4098); math.isnan(one.rate_hz())   # everything in one burst
    True
    >>> drained = ArrivalRate(started_s=0.0)   # 0.5 s late: 2049 samples taken; 1639 drained in 0.45 s
    >>> for k in range(10):
    ...     drained.add(0.5 + 0.05 * k, 182 * (k + 1))
    >>> math.isnan(drained.rate_hz()), drained.first_delay_s
    (True, 0.5)
    """

    def __init__(self, step_s: float = 0.05, horizon_s: float = 60.0, started_s: float | None = None) -> None:
        self.step_s = step_s
        self.started_s = started_s
        self.first: tuple[float, int] | None = None
        self.last: tuple[float, int] | None = None
        self._points: deque[tuple[float, int]] = deque(maxlen=int(horizon_s / step_s) + 1)

    def add(self, t_s: float, received: int) -> None:
        """A block arrived at ``t_s`` (s); ``received`` samples have arrived in all."""
        if self.first is None:
            self.first = (t_s, received)
        if not self._points or t_s - self._points[-1][0] >= self.step_s:
            self._points.append((t_s, received))
        self.last = (t_s, received)

    @property
    def first_delay_s(self) -> float:
        """Seconds from the start to the first sample's arrival (NaN without ``started_s`` or a sample)."""
        if self.first is None or self.started_s is None:
            return float("nan")
        return self.first[0] - self.started_s

    @property
    def span_s(self) -> float:
        """Seconds from the first sample's arrival to the last's (0 before two blocks)."""
        return self.last[0] - self.first[0] if self.first and self.last else 0.0

    def rate_hz(self) -> float:
        """Samples/s (see the class); NaN while the arrivals span less than ``MIN_RATE_SPAN_S``."""
        if self.span_s < MIN_RATE_SPAN_S:
            return float("nan")
        t_last, n_last = self.last
        min_span = max(MIN_RATE_SPAN_S, self.span_s / 4)
        delay = self.first_delay_s
        backlog = CLOCK_HZ * delay if math.isfinite(delay) else 0.0  # taken before the first sample arrived
        slopes = [(n_last - n) / (t_last - t) for t, n in self._points if t_last - t >= min_span and n >= backlog]
        return min(slopes) if slopes else float("nan")


def describe_rate(rate_hz: float, n_samples: int, first_delay_s: float = float("nan")) -> str:
    """The sample rate for people: as received, and what it says about the device.

    >>> describe_rate(4097.6, 4098)
    '4098 samples/s from the first sample (the device keeps up with its 4098 Hz clock)'
    >>> describe_rate(1024.0, 2048)
    'the device delivered 1024 samples/s, below its 4098 Hz clock'
    >>> describe_rate(5300.0, 2048)
    '5300 samples/s from the first sample: faster than its 4098 Hz clock, the backlog of a late start'
    >>> describe_rate(float("nan"), 4098, first_delay_s=1.3)
    'rate not measured: the first sample arrived 1.30 s after the start, the 4098 samples as the backlog the device took meanwhile'
    >>> describe_rate(float("nan"), 800)
    'rate not measured: the 800 samples arrived within 0.25 s'
    """
    if not math.isfinite(rate_hz):
        if math.isfinite(first_delay_s) and first_delay_s * CLOCK_HZ >= KEEPS_UP * n_samples:
            return (f"rate not measured: the first sample arrived {first_delay_s:.2f} s after the start, the "
                    f"{n_samples} samples as the backlog the device took meanwhile")
        return f"rate not measured: the {n_samples} samples arrived within {MIN_RATE_SPAN_S:g} s"
    if rate_hz < KEEPS_UP * CLOCK_HZ:
        return f"the device delivered {rate_hz:.0f} samples/s, below its {CLOCK_HZ:.0f} Hz clock"
    if rate_hz > (2 - KEEPS_UP) * CLOCK_HZ:
        return (f"{rate_hz:.0f} samples/s from the first sample: faster than its {CLOCK_HZ:.0f} Hz clock, "
                f"the backlog of a late start")
    return f"{rate_hz:.0f} samples/s from the first sample (the device keeps up with its {CLOCK_HZ:.0f} Hz clock)"


@dataclass
class AcquisitionResult:
    """What a finished acquisition produced."""

    path: Path
    n_samples: int
    duration_s: float
    status: str
    reason: str
    gaps: list[tuple[int, int]]
    corrupt_frames: int
    overrun_samples: int
    achieved_rate_hz: float  # as received, steady state (:class:`ArrivalRate`); NaN if not measurable
    warnings: list[str] = field(default_factory=list)
    first_sample_delay_s: float = float("nan")  # from the start command to the first sample's arrival

    def describe(self, source: str = "") -> str:
        """One line for people: path, samples, status, gaps, corrupt frames."""
        origin = f" replayed from {source}" if source else ""
        return (f"{self.path}: {self.n_samples} samples ({self.duration_s:.3f} s){origin}, status {self.status}"
                f"{' (' + self.reason + ')' if self.reason else ''}, {len(self.gaps)} gap(s), "
                f"{self.corrupt_frames} corrupt frame(s)")

    def rate_text(self) -> str:
        """The achieved rate for people (:func:`describe_rate`)."""
        return describe_rate(self.achieved_rate_hz, self.n_samples, self.first_sample_delay_s)

    def summary(self) -> dict[str, Any]:
        return {
            "path": str(self.path), "n_samples": self.n_samples, "duration_s": self.duration_s,
            "status": self.status, "reason": self.reason, "gaps": [list(g) for g in self.gaps],
            "corrupt_frames": self.corrupt_frames, "overrun_samples": self.overrun_samples,
            "achieved_rate_hz": self.achieved_rate_hz if math.isfinite(self.achieved_rate_hz) else None,
            "first_sample_delay_s": self.first_sample_delay_s if math.isfinite(self.first_sample_delay_s) else None, "warnings": self.warnings,
        }
