"""What an acquisition reports: :class:`Progress` while it runs, :class:`AcquisitionResult` when it ends."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class Progress:
    """A snapshot handed to the progress callback (about 4 times a second)."""

    n_samples: int
    target_samples: int | None
    elapsed_s: float
    crank_rpm: float
    rate_hz: float
    gaps: int
    lost_samples: int
    corrupt_frames: int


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
    achieved_rate_hz: float
    warnings: list[str] = field(default_factory=list)

    def describe(self, source: str = "") -> str:
        """One line for people: path, samples, status, gaps, corrupt frames."""
        origin = f" replayed from {source}" if source else ""
        return (f"{self.path}: {self.n_samples} samples ({self.duration_s:.3f} s){origin}, status {self.status}"
                f"{' (' + self.reason + ')' if self.reason else ''}, {len(self.gaps)} gap(s), "
                f"{self.corrupt_frames} corrupt frame(s)")

    def summary(self) -> dict[str, Any]:
        return {
            "path": str(self.path), "n_samples": self.n_samples, "duration_s": self.duration_s,
            "status": self.status, "reason": self.reason, "gaps": [list(g) for g in self.gaps],
            "corrupt_frames": self.corrupt_frames, "overrun_samples": self.overrun_samples,
            "achieved_rate_hz": self.achieved_rate_hz, "warnings": self.warnings,
        }
