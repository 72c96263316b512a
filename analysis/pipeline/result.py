"""The result of a session analysis: :class:`SessionAnalysis` (JSON-able with ``as_dict()``, a text summary)."""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import numpy as np
import pandas as pd

from labrig._json import to_jsonable
from labrig.analysis.impact_counts import impact_counts
from labrig.analysis.pipeline.params import PipelineParams
from labrig.analysis.session_meta import SHORT_KIND_LABELS
from labrig.analysis.signals.impacts import ImpactTable


@dataclass
class SessionAnalysis:
    """Result of :func:`analyse_session` (see the module docstring). ``as_dict()`` is JSON-able."""

    path: str
    conditions: dict
    simulated: bool
    n_samples: int
    sample_period_s: float
    channels: list
    crank: dict
    impacts: ImpactTable
    impacts_per_revolution_counts: pd.Series
    impact_summary: dict
    score: dict | None
    predictions: dict
    strain: dict
    torque: dict
    speed: dict
    quality: dict
    profiles: dict
    revolutions_accel: np.ndarray
    params: PipelineParams
    truth_impacts: dict | None = None
    transients: ImpactTable | None = None
    #: what the analysis had to assume or found inconsistent (one line each; the CLI prints them)
    warnings: list[str] = field(default_factory=list)
    #: "recorded", "simulated" (a simulated recording) or "model" (labrig model simulate): analysis.session_meta
    kind: str = "recorded"

    @property
    def duration_s(self) -> float:
        return self.n_samples * self.sample_period_s

    @property
    def fs(self) -> float:
        return 1.0 / self.sample_period_s

    def impact_records(self) -> list[dict]:
        t = self.impacts
        return [{"t_s": float(t.t_s[i]), "sample": int(t.sample[i]), "revolution": int(t.revolution[i]),
                 "crank_angle_deg": float(t.crank_angle_deg[i]), "peak_m_s2": float(t.peak_m_s2[i]),
                 "prominence_m_s2": float(t.prominence_m_s2[i])} for i in range(len(t))]  # loop over impacts

    def as_dict(self) -> dict:
        """JSON-able summary (numpy arrays as lists, NaN as None)."""
        score = None
        if self.score is not None:
            score = {k: v for k, v in self.score.items() if k != "pairs"}
        strain = {k: v for k, v in self.strain.items() if k != "per_revolution"}
        torque = {k: v for k, v in self.torque.items() if k != "per_revolution"}
        speed = {k: v for k, v in self.speed.items() if k != "per_revolution"}
        out = {
            "path": self.path,
            "conditions": self.conditions,
            "simulated": self.simulated,
            "kind": self.kind,
            "n_samples": self.n_samples,
            "duration_s": self.duration_s,
            "sample_period_s": self.sample_period_s,
            "channels": self.channels,
            "crank": self.crank,
            "impacts": self.impact_records(),
            "impacts_per_revolution": self.impact_summary.get("impacts_per_revolution"),
            "impact_summary": self.impact_summary,
            "per_revolution_impact_counts": {int(k): int(v) for k, v in self.impacts_per_revolution_counts.items()},
            "predicted_impact_angles_deg": self.predictions.get("impact_rule_deg", []),
            "model_impact_angles_deg": self.predictions.get("model_deg", []),
            "predictions": self.predictions,
            "score": score,
            "strain": strain,
            "peak_tension_microstrain": self.strain.get("peak_tension_microstrain"),
            "peak_compression_microstrain": self.strain.get("peak_compression_microstrain"),
            "bridge": self.strain.get("bridge"),
            "torque": torque,
            "speed": speed,
            "quality": self.quality,
            "warnings": list(self.warnings),
            "params": {**{k: v for k, v in asdict(self.params).items() if k != "impacts"},
                       "impacts": asdict(self.params.impacts)},
        }
        return to_jsonable(out)

    def to_json(self, **kw) -> str:
        return json.dumps(self.as_dict(), **kw)

    def text_lines(self) -> list[str]:
        """A short human summary."""
        c = {k: ("unknown" if v is None else v) for k, v in self.conditions.items()}
        s = self.impact_summary
        lines = [f"conditions {c.get('speed_rpm')} rpm, clearance {c.get('clearance_mm')} mm, coupler {c.get('coupler')}"
                 f"{SHORT_KIND_LABELS[self.kind]}; {self.duration_s:.2f} s, "
                 f"{self.crank.get('n_revolutions', 0)} revolutions at {self.crank.get('mean_speed_rpm', float('nan')):.1f} rpm"]
        q = self.quality
        lines.append(f"data quality: {q['n_gaps']} gap(s) ({q['gap_samples']} samples), index pulses missed "
                     f"{len(self.crank.get('missed_pulses', []))} / doubled {len(self.crank.get('spurious_pulses', []))}, "
                     "saturation " + ", ".join(f"{k} {v:.2%}" for k, v in q["saturation_fraction"].items()))
        peak = s.get("peak_m_s2", {})
        lines.append(f"impacts: {impact_counts(self).describe()}, peak |a| median "
                     f"{peak.get('median', float('nan')):.0f} / max {peak.get('max', float('nan')):.0f} m/s²")
        if self.score is not None:
            lines.append(f"score against truth: precision {self.score['precision']:.3f}, recall {self.score['recall']:.3f} "
                         f"({self.score['matched']} of {self.score['n_true']} true, {self.score['n_detected']} detected, "
                         f"±{self.params.score_tolerance_s * 1e3:.0f} ms)")
        det = ", ".join(f"{a:.1f}" for a in s.get("cluster_angles_deg", [])) or "none"
        rule = ", ".join(f"{a:.1f}" for a in self.predictions.get("impact_rule_deg", [])) or "none"
        model = self.predictions.get("model_deg")
        model_txt = ", ".join(f"{a:.1f}" for a in model) if model else ("none" if model is not None else "n/a")
        lines.append(f"impact angles (deg): detected {det}; impact rule (M_A sign changes) {rule}; clearance model {model_txt}")
        st = self.strain
        if st.get("source"):
            lines.append(f"strain ({st['source']}): peak tension {st['peak_tension_microstrain']:.1f} µε, peak compression "
                         f"{st['peak_compression_microstrain']:.1f} µε, dominant {st.get('dominant_frequency_Hz', float('nan')):.1f} Hz")
        tq = self.torque
        if tq.get("source"):
            lines.append(f"crank torque ({tq['source']}): peak {tq['peak_Nm']:.2f} N·m, mean {tq['mean_Nm']:.2f} N·m; "
                         f"speed fluctuation {self.speed.get('mean_fluctuation', float('nan')):.2%}")
        return lines
