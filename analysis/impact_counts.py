"""The one count of a session's impacts: every output (text, JSON, figure, report) takes it from here.

A session analysis holds two honest counts that used to be printed side by side without a word: the
impacts detected in the whole analysed record (what the score against the truth counts) and those inside
complete revolutions (what the per-revolution rate is built on; the part before the first index pulse
and after the last one is not a complete revolution). :func:`impact_counts` gives both, labelled.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class ImpactCounts:
    """Impact counts of one analysed session.

    Attributes
    ----------
    detected : int
        Impacts detected in the analysed record (the score's ``n_detected``).
    in_complete_revolutions : int
        Of these, the impacts inside complete revolutions (sum of the per-revolution counts).
    n_revolutions : int
        Complete revolutions analysed.
    per_revolution : float
        Impacts per complete revolution (1/rev; the analysis' rate, corrected for slots lost in gaps).
    """

    detected: int
    in_complete_revolutions: int
    n_revolutions: int
    per_revolution: float

    def describe(self) -> str:
        """One phrase for people, both counts labelled.

        >>> ImpactCounts(4, 3, 3, 1.0).describe()
        '4 impacts detected (3 in 3 complete revolutions, 1.00 per revolution)'
        """
        rate = "n/a" if not np.isfinite(self.per_revolution) else f"{self.per_revolution:.2f}"
        return (f"{self.detected} impacts detected ({self.in_complete_revolutions} in {self.n_revolutions} complete "
                f"revolutions, {rate} per revolution)")

    def as_dict(self) -> dict:
        """JSON-able (NaN rate as None)."""
        d = asdict(self)
        d["per_revolution"] = d["per_revolution"] if np.isfinite(d["per_revolution"]) else None
        return d


def impact_counts(analysis) -> ImpactCounts:
    """The impact counts of a :class:`labrig.analysis.pipeline.SessionAnalysis`.

    ``detected`` is the length of the impact table, ``in_complete_revolutions`` the sum of the per-revolution
    counts (so a per-revolution table, a figure and a text line built on them cannot disagree with it).
    """
    counts = analysis.impacts_per_revolution_counts
    rate = analysis.impact_summary.get("impacts_per_revolution")
    return ImpactCounts(detected=int(len(analysis.impacts)), in_complete_revolutions=int(np.sum(counts.to_numpy())),
                        n_revolutions=int(len(counts)), per_revolution=float("nan") if rate is None else float(rate))


def impacts_in_window(analysis, start_sample: int, stop_sample: int) -> np.ndarray:
    """Boolean mask over ``analysis.impacts``: the impacts with ``start_sample <= sample < stop_sample``."""
    s = analysis.impacts.sample
    return (s >= start_sample) & (s < stop_sample)


__all__ = ["ImpactCounts", "impact_counts", "impacts_in_window"]
