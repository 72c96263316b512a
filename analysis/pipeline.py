"""Session-aware analysis: one pass over a recorded (or model) session, chunk by chunk.

:func:`analyse_session` reads a session (a path, or anything shaped like :class:`labrig.session.SessionReader`:
``read(names, start, stop)``, ``events("crank_index")``, ``channels`` (name -> spec with ``units``,
``calibration``, ``raw_dtype``, ``scale``, ``offset``), ``conditions``, ``truth``, ``gaps``, ``n_samples``,
``sample_period_s``, ``simulated``) in chunks of ``chunk_samples`` and computes

* crank angle from the index pulses (repaired: missed / doubled pulses reported), speed-weighted with the
  tachometer between pulses;
* impacts (:class:`labrig.analysis.signals.impacts.ImpactStream`, chunk-exact; with the session's speed and coupler
  the ideal-joint acceleration at the crank angle is the baseline and its peak the impact scale) with
  revolution and crank angle, per revolution counts and the session summary (impacts per revolution, angle clusters, peak statistics);
* strain: bridge volts -> microstrain with the channel's recorded calibration, tare on the first revolution's
  mean (or the recorded zero offset, or a given voltage); model sessions' ``strain`` is microstrain already;
* crank torque from the motor current (Kt, pulley ratio, no-load current; defaults = the simulator's
  ``MotorDrive``) or a model session's ``input_torque``; crank speed fluctuation;
* data quality: gaps, saturation (samples at an ADC rail) per channel;
* the score against the session's truth (``score_impacts``) and the comparison of the detected impact
  angles with the impact rule (``predicted_impact_angles``) and the clearance model
  (``steady_state_cycle(...).impact_angles_rad``).

Memory is bounded by the chunk size (plus per-revolution tables and per-impact rows), independent of the
session length. Per-revolution quantities are computed on a buffer that starts at an index pulse and carries
the unfinished revolution into the next chunk, so every revolution is processed whole, once; the speed-weighted
crank angle between two pulses depends only on the samples between them, so it is chunk-exact too. The result
equals the in-memory path (``chunk_samples >= n_samples``) up to floating-point summation order of the cycle
averages (test_pipeline).

This module never imports ``labrig.drivers``.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from labrig.analysis.signals.cycles import TWO_PI, CrankAngle, clean_index_pulses, crank_angle, crank_angle_at, \
    per_revolution_reduce
from labrig.analysis.signals.impact_clusters import classify_clusters, score_impacts, summarise_impacts
from labrig.analysis.signals.impacts import ImpactParams, ImpactStream, ImpactTable, annotate_impacts
from labrig.analysis.signals.strain import BridgeConfig, strain_per_revolution, tare, volts_to_microstrain
from labrig.analysis.signals.torque import crank_torque_from_current, speed_fluctuation_per_revolution, \
    torque_per_revolution
from labrig._json import to_jsonable
from labrig.errors import AnalysisError, ConfigError, LabrigError, SessionFormatError, UsageError
from labrig.rig import MAX_SPEED_RPM, RIGID_COUPLER, Conditions

#: defaults of the drive (the simulator's ``MotorDrive``: MAGMOTOR C/S 40 Z2 500, pulley 3:1)
DEFAULT_KT_NM_PER_A = 0.085
DEFAULT_NOLOAD_CURRENT_A = 1.2
DEFAULT_PULLEY_RATIO = 3.0
PROFILE_CHANNELS = ("accel", "strain", "torque", "speed")


@dataclass(frozen=True)
class PipelineParams:
    """Parameters of :func:`analyse_session`.

    Attributes
    ----------
    impacts : ImpactParams
        Impact detector parameters.
    kt_Nm_per_A, noload_current_A, pulley_ratio, efficiency : float
        Drive constants for torque from current: ``T = ratio * eta * Kt * (I - I_noload)`` (N·m at the crank).
    strain_zero : "first_revolution" | "calibration" | float
        Bridge zero: mean over the first complete revolution (default), the calibration's ``zero_offset_V``,
        or a voltage (V).
    strain_vibration : bool
        Per-revolution vibration fit + spectrum of the strain for *every* revolution (slow). Off: only the
        revolutions of the first buffer (``vibration_revolutions``) are analysed, which gives the session's
        dominant strain frequency.
    vibration_revolutions : int
        Revolutions used for the dominant frequency when ``strain_vibration`` is off.
    n_bins : int
        Crank-angle grid of the cycle profiles (points per revolution).
    speed_weighted_angle : bool
        Use the tachometer between index pulses (falls back to linear where the speed is not positive).
    edge_guard_s : float
        Impacts (detected and true) within this time of the record's first or last sample are dropped: a burst
        cut by an edge cannot be dated. (Gaps mask locally instead: ``impacts.gap_guard_s``.)
    min_revolution_coverage : float
        A revolution counts in the per-revolution tables and the impact rates if at least this fraction of its
        samples was recorded (gaps bridged linearly); its coverage is reported.
    min_cluster_fraction, min_cluster_rate : float
        Impact clusters vs minor transients (:func:`labrig.analysis.signals.impact_clusters.classify_clusters`): an impact
        cluster's median size is at least ``min_cluster_fraction`` x the strongest cluster's, and it recurs in
        at least ``min_cluster_rate`` of the revolutions (a clearance joint knocks at the same crank angle
        revolution after revolution; a handful of transients at one angle is not an impact pattern).
    score_tolerance_s : float
        Matching tolerance against the truth (s).
    model_comparison : bool
        Compute the clearance model's steady-state cycle for the comparison (cached; ~1 s per condition).
    keep_revolutions : int
        Individual revolutions of the acceleration kept for the overlay plot.
    cycle_profiles : bool
        Accumulate the cycle-average curves over crank angle (needed by the overlay and campaign figures;
        about a quarter of the pipeline's time).
    ideal_joint_baseline : bool
        Optional aid, off by default (the detector needs no model). On, with the session's coupler known:
        subtract the ideal-joint (rigid-body) sensor-axis acceleration at the **measured** mean crank speed
        (index pulses) and the crank angle (linear between the pulses) before impact detection, and set
        ``impacts.ideal_peak_m_s2`` to its peak |a| (unless given), so an impact must also stand out of that
        curve by ``impacts.min_excess_fraction`` x its peak (the former rigid-body scale, docs/analysis.md §2).
    impacts_only : bool
        Read and analyse only what the impacts need (acceleration, tachometer for the crank angle, index
        pulses): no strain, no torque.
    """

    impacts: ImpactParams = field(default_factory=ImpactParams)
    kt_Nm_per_A: float = DEFAULT_KT_NM_PER_A
    noload_current_A: float = DEFAULT_NOLOAD_CURRENT_A
    pulley_ratio: float = DEFAULT_PULLEY_RATIO
    efficiency: float = 1.0
    strain_zero: Any = "first_revolution"
    strain_vibration: bool = False
    vibration_revolutions: int = 16
    n_bins: int = 720
    speed_weighted_angle: bool = True
    edge_guard_s: float = 0.05
    min_revolution_coverage: float = 0.5
    min_cluster_fraction: float = 0.25
    min_cluster_rate: float = 0.2
    score_tolerance_s: float = 0.003
    model_comparison: bool = True
    keep_revolutions: int = 12
    cycle_profiles: bool = True
    ideal_joint_baseline: bool = False
    impacts_only: bool = False


# ----------------------------------------------------------------------------------------------- helpers
class _Profile:
    """Running sum / sum of squares of per-revolution curves on a crank-angle grid."""

    def __init__(self, n_bins: int) -> None:
        self.n_bins = n_bins
        self.sum = np.zeros(n_bins)
        self.sq = np.zeros(n_bins)
        self.n = 0

    def add(self, matrix: np.ndarray) -> None:
        if matrix.shape[0]:
            self.sum += matrix.sum(axis=0)
            self.sq += (matrix * matrix).sum(axis=0)
            self.n += matrix.shape[0]

    def result(self) -> dict:
        angle = np.arange(self.n_bins) * (360.0 / self.n_bins)
        if self.n == 0:
            nan = np.full(self.n_bins, np.nan)
            return {"angle_deg": angle, "mean": nan, "std": nan.copy(), "n": 0}
        mean = self.sum / self.n
        var = (self.sq - self.n * mean**2) / max(self.n - 1, 1)
        return {"angle_deg": angle, "mean": mean, "std": np.sqrt(np.maximum(var, 0.0)), "n": self.n}


def _rev_matrices(signals: dict[str, np.ndarray], crank: CrankAngle, n_bins: int,
                  revolutions: np.ndarray) -> dict[str, np.ndarray]:
    """Each signal of the given complete revolutions on a uniform crank-angle grid (rows = revolutions).

    Same values as ``resample_to_angle(x, crank, n_bins).matrix`` for those revolutions, without the cycle
    median / std (not needed for running means; the median's partition was half of the pipeline's time)."""
    if revolutions.size == 0:
        return {k: np.zeros((0, n_bins)) for k in signals}
    grid = np.arange(n_bins) / n_bins
    targets = (crank.index_angle_rad + TWO_PI * (revolutions[:, None] + grid[None, :])).ravel()
    shape = (revolutions.size, n_bins)
    return {k: np.interp(targets, crank.angle_rad, x).reshape(shape) for k, x in signals.items()}


def _rails(spec) -> tuple[float, float] | None:
    """Physical values of the lowest and highest raw count of a channel (None for float raw types)."""
    try:
        info = np.iinfo(np.dtype(getattr(spec, "raw_dtype", "uint16")))
    except (TypeError, ValueError):
        return None
    lo = info.min * spec.scale + spec.offset
    hi = info.max * spec.scale + spec.offset
    return (min(lo, hi), max(lo, hi))


def _bridge_from_calibration(cal: dict) -> BridgeConfig:
    try:
        return BridgeConfig.from_calibration(cal)
    except UsageError as exc:
        raise AnalysisError(f"strain_bridge calibration cannot be used ({exc}); recalibrate the channel") from exc


def _gap_mask(gaps: np.ndarray, lo: int, hi: int) -> np.ndarray:
    mask = np.zeros(hi - lo, dtype=bool)
    for first, count in gaps:  # loop over gaps (few), not samples
        a, b = max(int(first), lo), min(int(first + count), hi)
        if b > a:
            mask[a - lo:b - lo] = True
    return mask


def _bridge(x: np.ndarray, mask: np.ndarray, last_valid: dict, name: str) -> np.ndarray:
    """``x`` with its masked (gap) samples bridged linearly between the recorded neighbours in the chunk (held
    at the nearest recorded value at a chunk edge, or the last recorded value of the previous chunk)."""
    x = x.copy()
    good = np.flatnonzero(~mask)
    bad = np.flatnonzero(mask)
    if good.size:
        x[bad] = np.interp(bad, good, x[good])
        last_valid[name] = float(x[good[-1]])
    else:
        x[bad] = last_valid.get(name, 0.0)
    return x


def _unknown_slots(summary: dict, revs: pd.DataFrame, masked_lo: np.ndarray, masked_hi: np.ndarray,
                   impacts: ImpactTable) -> int:
    """Per impact cluster: the revolutions whose cluster window (centre +- max(4 std, 3 deg)) a masked zone
    touches. There the count is unknown: the cluster's rate is its impacts in the other revolutions over their
    number. Updates the clusters (``unknown_revolutions``, ``per_revolution``) and ``impacts_per_revolution``;
    returns the total of unknown (revolution, cluster) slots."""
    clusters = summary.get("clusters", [])
    if not clusters or len(revs) == 0:
        return 0
    rev_no = revs["revolution"].to_numpy(dtype=np.int64)
    start = revs["start_sample"].to_numpy(dtype=float)
    n = revs["n_samples"].to_numpy(dtype=float)
    total = 0
    for c in clusters:  # loop over clusters (a handful)
        w = max(4.0 * c["std_deg"], 3.0)
        unknown = np.zeros(rev_no.size, dtype=bool)
        if masked_lo.size:
            lo = start + (c["angle_deg"] - w) / 360.0 * n
            hi = start + (c["angle_deg"] + w) / 360.0 * n
            unknown = np.searchsorted(masked_lo, hi, side="left") > np.searchsorted(masked_hi, lo, side="right")
        dev = np.abs((impacts.crank_angle_deg - c["angle_deg"] + 180.0) % 360.0 - 180.0)
        mine = (dev <= w) & np.isin(impacts.revolution, rev_no[~unknown])
        known = int((~unknown).sum())
        c["unknown_revolutions"] = int(unknown.sum())
        c["per_revolution"] = int(mine.sum()) / known if known > 0 else float("nan")
        total += int(unknown.sum())
    summary["impacts_per_revolution"] = float(sum(c["per_revolution"] for c in clusters))
    return total


def _circ_diff(a_deg: float, b_deg: float) -> float:
    return float((a_deg - b_deg + 180.0) % 360.0 - 180.0)


# ----------------------------------------------------------------------------------------------- result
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
                 f"{' (simulated)' if self.simulated else ''}; {self.duration_s:.2f} s, "
                 f"{self.crank.get('n_revolutions', 0)} revolutions at {self.crank.get('mean_speed_rpm', float('nan')):.1f} rpm"]
        q = self.quality
        lines.append(f"data quality: {q['n_gaps']} gap(s) ({q['gap_samples']} samples), index pulses missed "
                     f"{len(self.crank.get('missed_pulses', []))} / doubled {len(self.crank.get('spurious_pulses', []))}, "
                     "saturation " + ", ".join(f"{k} {v:.2%}" for k, v in q["saturation_fraction"].items()))
        ipr = s.get("impacts_per_revolution", float("nan"))
        peak = s.get("peak_m_s2", {})
        lines.append(f"impacts: {s.get('n_impacts', 0)} ({ipr:.2f} per revolution), peak |a| median "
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


# ----------------------------------------------------------------------------------------------- analysis
def _open(path_or_reader):
    if hasattr(path_or_reader, "read") and hasattr(path_or_reader, "channels"):
        return path_or_reader, False
    from labrig.session import open_session

    return open_session(path_or_reader), True


def analyse_session(path_or_reader, *, chunk_samples: int = 1 << 17, params: PipelineParams | None = None
                    ) -> SessionAnalysis:
    """Analyse a session in chunks (see the module docstring).

    Parameters
    ----------
    path_or_reader : str, Path or SessionReader-like
    chunk_samples : int
        Samples read per chunk (bounds memory; the result does not depend on it). Default 2**17 (32 s):
        on a 1 h session 266 MB peak RSS at the same speed as 2**18 (301-313 MB) and 2**20 (453 MB).
    params : PipelineParams

    Returns
    -------
    SessionAnalysis

    Raises
    ------
    SessionFormatError
        The file is not a readable session.
    AnalysisError
        The session lacks what the analysis needs (accel channel, index pulses...).
    """
    params = params or PipelineParams()
    if chunk_samples < 1024:
        raise UsageError(f"chunk_samples must be >= 1024, got {chunk_samples}")
    reader, owned = _open(path_or_reader)
    try:
        return _analyse(reader, int(chunk_samples), params)
    finally:
        if owned:
            reader.close()


def _analyse(reader, chunk_samples: int, p: PipelineParams) -> SessionAnalysis:
    channels = dict(reader.channels)
    n_total = int(reader.n_samples)
    period = float(reader.sample_period_s)
    fs = 1.0 / period
    path = str(getattr(reader, "path", ""))
    if "accel" not in channels:
        raise AnalysisError(f"{path}: no 'accel' channel (have {', '.join(channels)}); cannot detect impacts")
    try:
        raw_pulses = np.asarray(reader.events("crank_index"), dtype=np.int64)
    except LabrigError as exc:
        raise AnalysisError(f"{path}: no crank index pulses ({exc}); record with the tachometer connected") from exc
    pulses, missed, spurious = clean_index_pulses(raw_pulses)
    if pulses.size < 2:
        raise AnalysisError(f"{path}: {pulses.size} crank index pulse(s); need at least 2 (record more than one revolution)")
    gaps = np.asarray(reader.gaps, dtype=np.int64).reshape(-1, 2)
    recorded, model_conditions, speed_notes = _conditions_for_analysis(reader, path, pulses, fs)

    # --- which channels do what
    strain_name = strain_kind = None
    bridge_cfg: BridgeConfig | None = None
    if p.impacts_only:
        pass  # crank angle, impacts and the per-revolution acceleration only
    elif "strain_bridge" in channels:
        strain_name, strain_kind = "strain_bridge", "bridge"
        bridge_cfg = _bridge_from_calibration(channels["strain_bridge"].calibration or {})
    elif "strain" in channels and "microstrain" in channels["strain"].units:
        strain_name, strain_kind = "strain", "channel"
    torque_name = torque_kind = None
    if p.impacts_only:
        pass
    elif "current" in channels:
        torque_name, torque_kind = "current", "current"
    elif "input_torque" in channels:
        torque_name, torque_kind = "input_torque", "channel"
    speed_name = "tach" if "tach" in channels and channels["tach"].units == "rpm" else None
    names = ["accel"] + [n for n in (speed_name, strain_name, torque_name) if n]
    rails = {n: _rails(channels[n]) for n in names}

    ideal = _ideal_joint_curve(model_conditions) if p.ideal_joint_baseline else None
    impact_params = p.impacts
    if ideal is not None and impact_params.ideal_peak_m_s2 is None:
        impact_params = replace(impact_params, ideal_peak_m_s2=ideal[2])
        p = replace(p, impacts=impact_params)  # the result records the scale used
        n_grid = ideal[1].size
        ideal_ext = np.append(ideal[1], ideal[1][0])  # one period on grid positions 0..n (uniform grid)
        ideal_pos = np.arange(n_grid + 1, dtype=float)
        pulses_f = pulses.astype(float)
        pulse_pos = n_grid * np.arange(pulses.size, dtype=float)

        def ideal_at(lo: int, hi: int) -> np.ndarray:
            """Ideal-joint curve at samples lo..hi-1: the crank angle linear between the index pulses (the
            values of ``crank_angle_at``, extrapolated with the first / last interval; chunk-independent),
            computed in place (two chunk-sized temporaries)."""
            pos = np.arange(lo, hi, dtype=float)
            head, tail = pos < pulses_f[0], pos > pulses_f[-1]
            ext_head = pulse_pos[0] - (pulses_f[0] - pos[head]) * (n_grid / (pulses_f[1] - pulses_f[0]))
            ext_tail = pulse_pos[-1] + (pos[tail] - pulses_f[-1]) * (n_grid / (pulses_f[-1] - pulses_f[-2]))
            pos = np.interp(pos, pulses_f, pulse_pos)
            pos[head], pos[tail] = ext_head, ext_tail
            np.mod(pos, n_grid, out=pos)
            return np.interp(pos, ideal_pos, ideal_ext)
    stream = ImpactStream(fs, impact_params)
    impact_parts: list[ImpactTable] = []
    pending: list[ImpactTable] = []
    sat_counts = dict.fromkeys(names, 0)
    valid_counts = 0
    profiles = {k: _Profile(p.n_bins) for k in PROFILE_CHANNELS}
    kept_rev: list[np.ndarray] = []
    per_rev_accel: list[pd.DataFrame] = []
    per_rev_strain: list[pd.DataFrame] = []
    per_rev_torque: list[pd.DataFrame] = []
    per_rev_speed: list[pd.DataFrame] = []
    zero_V: float | None = None
    if strain_kind == "bridge" and p.strain_zero != "first_revolution":
        if p.strain_zero == "calibration":
            zero_V = float(channels["strain_bridge"].calibration.get("zero_offset_V", 0.0))
        else:
            try:
                zero_V = float(p.strain_zero)
            except (TypeError, ValueError):
                raise UsageError(f"strain_zero must be 'first_revolution', 'calibration' or volts, got {p.strain_zero!r}") from None
    vib_df: pd.DataFrame | None = None
    angle_mode = {"speed": 0, "linear": 0}
    buf: dict[str, np.ndarray] = {n: np.zeros(0) for n in names}
    buf_gap = np.zeros(0, dtype=bool)
    buf_start = 0
    last_valid: dict[str, float] = {}
    n_rev_seen = [0]

    cranks: list[tuple[int, int, CrankAngle]] = []  # recent crank angles and the sample range each is final for

    def annotate_pending(crank: CrankAngle, upto: int | None) -> None:
        """Annotate pending impacts with the crank angles of the recent buffers (``crank`` final up to ``upto``,
        all of it if None). The detector emits an impact up to a noise block after its sample, so the crank
        angles of the buffers since are kept (a few MB) until no later impact can fall into them."""
        nonlocal pending
        lo = crank.sample_offset
        cranks.append((lo, lo + crank.n_samples if upto is None else upto, crank))
        if pending:
            tab = ImpactTable.concatenate(pending)
            done = np.zeros(len(tab), dtype=bool)
            for c_lo, c_hi, c in cranks:  # a handful of recent buffers
                sel = (tab.sample >= c_lo) & (tab.sample < c_hi) & ~done
                if sel.any():
                    impact_parts.append(annotate_impacts(tab.take(sel), c))
                    done |= sel
            rest = tab.take(~done)
            pending = [rest] if len(rest) else []
        oldest = stream.emitted_up_to - stream.overlap - 1  # no impact emitted from now on lies before this
        cranks[:] = [e for e in cranks if e[1] > oldest]

    def process_buffer(final: bool) -> None:
        nonlocal buf, buf_gap, buf_start, zero_V, vib_df
        b0 = buf_start
        b1 = b0 + buf["accel"].size
        inside = pulses[(pulses >= b0) & (pulses < b1)]
        if not final and inside.size < 2:
            return  # wait for a whole revolution
        if b1 <= b0:
            return
        spd = buf[speed_name] if speed_name else None
        # gap samples are bridged linearly (the tachometer too), so the speed-weighted angle holds across them
        use_speed = p.speed_weighted_angle and spd is not None and inside.size >= 1 and np.all(spd > 0)
        crank = crank_angle(b1 - b0, pulses, speed_rpm=spd if use_speed else None, fs=fs, sample_offset=b0,
                            clean=False)
        angle_mode["speed" if use_speed else "linear"] += 1
        last_pulse = int(inside[-1]) if inside.size else b0
        annotate_pending(crank, None if final else last_pulse)
        if inside.size >= 2:
            # a revolution counts if enough of it was recorded (gaps bridged); its coverage is reported
            red = per_revolution_reduce(buf["accel"], crank)
            coverage = np.ones(red["n"].size)
            if buf_gap.any():
                gcum = np.concatenate(([0], np.cumsum(buf_gap)))
                st = red["start"] - b0
                coverage = 1.0 - (gcum[st + red["n"]] - gcum[st]) / np.maximum(red["n"], 1)
            gap_rev = coverage < p.min_revolution_coverage
            good = ~gap_rev
            per_rev_accel.append(pd.DataFrame({"revolution": red["revolution"][good], "start_sample": red["start"][good],
                                               "n_samples": red["n"][good], "coverage": coverage[good],
                                               "max_abs_m_s2": np.maximum(red["max"], -red["min"])[good]}))
            n_rev_seen[0] += int(red["n"].size)
            good_revs = red["revolution"][good].astype(np.int64)
            curves: dict[str, np.ndarray] = {"accel": buf["accel"]}
            if strain_kind is not None:
                v = buf[strain_name]
                if strain_kind == "bridge":
                    if zero_V is None:
                        zero_V = tare(v, crank=crank, sample_offset=b0)
                    eps = volts_to_microstrain(v, bridge_cfg, zero_V=zero_V)
                else:
                    eps = v
                df = strain_per_revolution(eps, crank, vibration=p.strain_vibration)
                if not p.strain_vibration and vib_df is None:
                    # the vibration fit of the first few revolutions only (cheap): the session's dominant frequency
                    end = int(inside[min(p.vibration_revolutions, inside.size - 1)]) - b0
                    sub = slice(0, end)
                    vib_df = strain_per_revolution(eps[sub], replace(crank, angle_rad=crank.angle_rad[sub],
                                                                     revolution=crank.revolution[sub]),
                                                   vibration=True)
                per_rev_strain.append(df[~np.isin(df["revolution"], red["revolution"][gap_rev])])
                curves["strain"] = eps
            if torque_kind is not None:
                x = buf[torque_name]
                tq = crank_torque_from_current(x, kt_Nm_per_A=p.kt_Nm_per_A, noload_current_A=p.noload_current_A,
                                               ratio=p.pulley_ratio, efficiency=p.efficiency) \
                    if torque_kind == "current" else x
                df = torque_per_revolution(tq, crank, speed_rpm=spd)
                per_rev_torque.append(df[~np.isin(df["revolution"], red["revolution"][gap_rev])])
                curves["torque"] = tq
            if spd is not None:
                df = speed_fluctuation_per_revolution(spd, crank)
                per_rev_speed.append(df[~np.isin(df["revolution"], red["revolution"][gap_rev])])
                curves["speed"] = spd
            mats = _rev_matrices(curves, crank, p.n_bins, good_revs if p.cycle_profiles else good_revs[:0])
            for k, m in mats.items():
                profiles[k].add(m)
            if len(kept_rev) < p.keep_revolutions and mats["accel"].shape[0]:
                kept_rev.extend(mats["accel"][: p.keep_revolutions - len(kept_rev)])
        if not final:
            cut = last_pulse - b0
            buf = {k: v[cut:] for k, v in buf.items()}
            buf_gap = buf_gap[cut:]
            buf_start = last_pulse

    for lo in range(0, n_total, chunk_samples):
        hi = min(lo + chunk_samples, n_total)
        data = reader.read(names, lo, hi)
        gmask = _gap_mask(gaps, lo, hi)
        valid_counts += int((~gmask).sum())
        for n in names:
            r = rails[n]
            if r is not None:
                x = data[n][~gmask]
                sat_counts[n] += int(np.count_nonzero((x <= r[0]) | (x >= r[1])))
        if gmask.any():  # bridge the gap samples linearly (raw 0 counts would read as the negative rail)
            data = {n: _bridge(np.asarray(data[n], dtype=float), gmask, last_valid, n) for n in names}
        else:
            for n in names:
                last_valid[n] = float(data[n][-1]) if len(data[n]) else last_valid.get(n, 0.0)
        accel = data["accel"]
        # the detector masks the gap samples and a guard band beside them itself (ImpactParams.gap_guard_s)
        got = stream.push(accel, ideal_at(lo, hi) if ideal is not None else None, gmask)
        if len(got):
            pending.append(got)
        buf = {n: np.concatenate((buf[n], data[n] if n != "accel" else accel)) for n in names}
        buf_gap = np.concatenate((buf_gap, gmask))
        process_buffer(final=False)
    rest = stream.finish()
    if len(rest):
        pending.append(rest)
    process_buffer(final=True)
    if pending:  # impacts the last buffer did not cover (cannot happen unless the session is empty)
        tab = ImpactTable.concatenate(pending)
        ang, rev = crank_angle_at(tab.sample, pulses, fs, clean=False)
        impact_parts.append(replace(tab, revolution=rev, crank_angle_deg=np.degrees(np.mod(ang, TWO_PI))))
    impacts = ImpactTable.concatenate(impact_parts) if impact_parts else ImpactTable.empty(fs, float(stream.noise or np.nan))
    order = np.argsort(impacts.sample, kind="stable")
    impacts = impacts.take(order)
    impacts.noise_m_s2 = float(stream.noise) if stream.noise is not None else float("nan")
    impacts.fs = fs
    # the record's two ends cut bursts (a burst ringing at sample 0 began before the record); gaps mask locally
    # in the detector (gap samples + ImpactParams.gap_guard_s)
    edge = int(round(p.edge_guard_s * fs))
    n_edge_dropped = 0
    if len(impacts):
        near = (impacts.sample < edge) | (impacts.sample >= n_total - edge)
        n_edge_dropped = int(near.sum())
        impacts = impacts.take(~near)
    g = stream.guard_samples
    masked_lo = (gaps[:, 0] - g).astype(np.int64) if gaps.size else np.zeros(0, dtype=np.int64)
    masked_hi = (gaps[:, 0] + gaps[:, 1] + g).astype(np.int64) if gaps.size else np.zeros(0, dtype=np.int64)

    # --- per-revolution tables and summaries
    acc_rev = pd.concat(per_rev_accel, ignore_index=True) if per_rev_accel else pd.DataFrame(
        columns=["revolution", "start_sample", "n_samples", "coverage", "max_abs_m_s2"])
    complete_revs = acc_rev["revolution"].to_numpy(dtype=np.int64)
    # every burst above the noise threshold is a transient; those in impact clusters (by crank angle, size
    # relative to the session's strongest cluster) are impacts, the rest minor transients
    transients = impacts
    is_impact, _, _ = classify_clusters(transients, min_cluster_fraction=p.min_cluster_fraction,
                                        min_rate=p.min_cluster_rate, n_revolutions=max(int(complete_revs.size), 1))
    impacts = transients.take(is_impact)
    minor = transients.take(~is_impact)
    in_complete = np.isin(impacts.revolution, complete_revs)
    counts = impacts.per_revolution_counts(complete_revs)
    summary = summarise_impacts(impacts.take(in_complete), n_revolutions=int(complete_revs.size))
    n_unknown = _unknown_slots(summary, acc_rev, masked_lo, masked_hi, impacts.take(in_complete))
    summary["n_unknown"] = n_unknown
    minor_summary = summarise_impacts(minor.take(np.isin(minor.revolution, complete_revs)),
                                      n_revolutions=int(complete_revs.size))
    summary["minor_transients"] = {"n": minor_summary["n_impacts"], "clusters": minor_summary["clusters"]}
    summary["n_impacts_total"] = len(impacts)
    summary["per_revolution_max_abs_accel_m_s2"] = _stats(acc_rev["max_abs_m_s2"].to_numpy(dtype=float))
    summary["peak_accel_m_s2"] = float(acc_rev["max_abs_m_s2"].max()) if len(acc_rev) else float("nan")
    summary["counts_histogram"] = {int(k): int(v) for k, v in counts.value_counts().sort_index().items()}

    crank_info = {
        "n_pulses_recorded": int(raw_pulses.size), "n_pulses": int(pulses.size),
        "missed_pulses": [int(v) for v in missed], "spurious_pulses": [int(v) for v in spurious],
        "n_revolutions": int(complete_revs.size),
        "mean_speed_rpm": float(60.0 * fs * (pulses.size - 1) / (pulses[-1] - pulses[0])),
        "speed_per_revolution_rpm": _stats(60.0 * fs / np.diff(pulses).astype(float)),
        "angle": "speed-weighted (tachometer) between index pulses" if angle_mode["speed"] and not angle_mode["linear"]
        else ("linear between index pulses" if not angle_mode["speed"] else "speed-weighted, linear where the speed was unusable"),
    }

    strain_info: dict = {"source": None}
    if strain_kind is not None:
        df = pd.concat(per_rev_strain, ignore_index=True) if per_rev_strain else pd.DataFrame()
        vib = df if p.strain_vibration else (vib_df if vib_df is not None else pd.DataFrame())
        dom = float(np.nanmedian(vib["dominant_frequency_Hz"])) if len(vib) and vib["dominant_frequency_Hz"].notna().any() else float("nan")
        strain_info = {
            "source": "bridge" if strain_kind == "bridge" else "channel",
            "channel": strain_name,
            "per_revolution": df,
            "peak_tension_microstrain": float(df["peak_tension_microstrain"].max()) if len(df) else float("nan"),
            "peak_compression_microstrain": float(df["peak_compression_microstrain"].min()) if len(df) else float("nan"),
            "mean_range_microstrain": float(df["range_microstrain"].mean()) if len(df) else float("nan"),
            "dominant_frequency_Hz": dom,
            "vibration_rms_microstrain": float(np.nanmedian(vib["vibration_rms_microstrain"])) if len(vib) else float("nan"),
            "bridge": None,
        }
        if strain_kind == "bridge":
            cal = channels["strain_bridge"].calibration or {}
            strain_info["bridge"] = {**asdict(bridge_cfg), "type": bridge_cfg.bridge, "zero_V": zero_V,
                                     "zero_method": p.strain_zero if isinstance(p.strain_zero, str) else "given",
                                     "recorded_zero_offset_V": cal.get("zero_offset_V")}
        else:
            strain_info["bridge"] = {"type": "none (channel already in microstrain)"}
    torque_info: dict = {"source": None}
    if torque_kind is not None:
        df = pd.concat(per_rev_torque, ignore_index=True) if per_rev_torque else pd.DataFrame()
        torque_info = {
            "source": "motor current" if torque_kind == "current" else "input_torque channel",
            "per_revolution": df,
            "peak_Nm": float(df["max_Nm"].max()) if len(df) else float("nan"),
            "min_Nm": float(df["min_Nm"].min()) if len(df) else float("nan"),
            "mean_Nm": float(df["mean_Nm"].mean()) if len(df) else float("nan"),
            "mean_power_W": float(df["mean_power_W"].mean()) if len(df) and "mean_power_W" in df else float("nan"),
            "constants": {"kt_Nm_per_A": p.kt_Nm_per_A, "noload_current_A": p.noload_current_A,
                          "pulley_ratio": p.pulley_ratio, "efficiency": p.efficiency} if torque_kind == "current" else None,
        }
    speed_info: dict = {"source": None}
    if per_rev_speed:
        df = pd.concat(per_rev_speed, ignore_index=True)
        speed_info = {"source": "tach", "per_revolution": df, "mean_rpm": float(df["mean_rpm"].mean()),
                      "mean_fluctuation": float(df["fluctuation"].mean()),
                      "max_fluctuation": float(df["fluctuation"].max())}

    gap_samples = int(gaps[:, 1].sum()) if gaps.size else 0
    quality = {
        "n_gaps": int(gaps.shape[0]), "gap_samples": gap_samples,
        "gap_fraction": gap_samples / n_total if n_total else 0.0,
        "gaps": gaps.tolist(),
        "saturation_fraction": {n: (sat_counts[n] / valid_counts if valid_counts else 0.0) for n in names},
        "impacts_dropped_near_edges": n_edge_dropped,
        "impact_slots_unknown": n_unknown,
        "gap_guard_s": g / fs,
        "revolutions_seen": n_rev_seen[0],
        "revolutions_kept": int(complete_revs.size),
        "revolutions_kept_fraction": complete_revs.size / n_rev_seen[0] if n_rev_seen[0] else float("nan"),
        "revolutions_partial": int((acc_rev["coverage"].to_numpy(dtype=float) < 1.0).sum()) if len(acc_rev) else 0,
        "revolution_coverage_min": float(acc_rev["coverage"].min()) if len(acc_rev) else float("nan"),
        "status": getattr(reader, "status", None),
        "index_pulses_missed": len(missed), "index_pulses_spurious": len(spurious),
    }

    conditions = recorded.as_dict()
    predictions = _predictions(model_conditions, summary, p)
    predictions["notes"][:0] = speed_notes["notes"]
    crank_info["model_speed_rpm"] = model_conditions.get("speed_rpm")
    crank_info["model_speed_source"] = speed_notes["source"]
    truth = _impact_truth(reader)
    score = None
    truth_impacts = None
    if truth is not None and "impact_t_s" in truth:
        true_t = np.asarray(truth["impact_t_s"], dtype=float)
        # only the truth the analysed samples can show (away from gaps and the record's ends)
        gs = np.round(true_t * fs)
        keep = (gs >= edge) & (gs < n_total - edge)
        if masked_lo.size:  # an impact in a gap (or its guard band) is unknown, not absent
            keep &= ~(np.searchsorted(masked_lo, gs, side="right") > np.searchsorted(masked_hi, gs, side="right"))
        true_t = true_t[keep]
        score = score_impacts(impacts.t_s, true_t, tolerance_s=p.score_tolerance_s)
        true_ang = truth.get("impact_crank_angle_deg")
        true_ang = np.asarray(true_ang, dtype=float)[keep] if true_ang is not None and len(true_ang) == keep.size \
            else np.full(true_t.size, np.nan)
        truth_impacts = {"t_s": true_t, "crank_angle_deg": true_ang}
        tr_ang = truth.get("impact_crank_angle_deg")
        predictions["truth_deg"] = sorted({round(float(a), 1) for a in np.mod(tr_ang, 360.0)})[:16] if tr_ang is not None and len(tr_ang) else []

    prof = {k: v.result() for k, v in profiles.items() if v.n}
    return SessionAnalysis(
        path=path, conditions=conditions, simulated=bool(getattr(reader, "simulated", False)), n_samples=n_total,
        sample_period_s=period, channels=list(channels), crank=crank_info, impacts=impacts,
        impacts_per_revolution_counts=counts, impact_summary=summary, score=score, predictions=predictions,
        strain=strain_info, torque=torque_info, speed=speed_info, quality=quality, profiles=prof,
        revolutions_accel=np.asarray(kept_rev) if kept_rev else np.zeros((0, p.n_bins)), params=p,
        truth_impacts=truth_impacts, transients=transients, warnings=speed_notes["warnings"],
    )


#: the recorded nominal crank speed and the measured one may differ by this fraction before the analysis warns
SPEED_MISMATCH_FRACTION = 0.02


def _conditions_for_analysis(reader, path, pulses: np.ndarray, fs: float) -> tuple[Conditions, dict, dict]:
    """(recorded conditions, conditions for the model curves, {"source", "notes", "warnings"}).

    The model curves use the crank speed measured from the index pulses, not the recorded nominal one
    (which may be unknown, or wrong); a recorded speed more than :data:`SPEED_MISMATCH_FRACTION` away from the
    measured one is a warning. Recorded values that the rig cannot have are a SessionFormatError (exit 2).
    """
    try:
        recorded = Conditions.from_record(dict(reader.conditions or {}), where=f"{path}: recorded conditions")
    except ConfigError as exc:
        raise SessionFormatError(f"{exc}; correct them with `labrig annotate {path}`") from None
    measured = float(60.0 * fs * (pulses.size - 1) / (pulses[-1] - pulses[0]))
    notes: list[str] = []
    warnings: list[str] = []
    nominal = recorded.speed_rpm
    if nominal is None:
        warnings.append(f"{path}: no recorded crank speed; the analysis uses the measured {measured:.1f} rpm "
                        f"(index pulses); record it with `labrig annotate {path} --speed RPM`")
    elif abs(nominal - measured) > SPEED_MISMATCH_FRACTION * measured:
        warnings.append(f"{path}: recorded nominal speed {nominal:g} rpm differs from the measured {measured:.1f} rpm "
                        f"by {abs(nominal - measured) / measured:.0%}; the analysis uses the measured speed "
                        f"(correct the session with `labrig annotate {path} --speed RPM`)")
    notes.append(f"model curves at the measured crank speed {measured:.1f} rpm (index pulses)"
                 + ("" if nominal is None else f"; recorded nominal {nominal:g} rpm"))
    model = recorded.as_dict()
    model["speed_rpm"] = measured if 0 < measured <= MAX_SPEED_RPM else None
    # the clearance model is expensive and cached by speed: the nominal speed when it agrees with the measured
    model["model_speed_rpm"] = nominal if nominal is not None and not warnings else (
        None if model["speed_rpm"] is None else float(round(measured)))
    if recorded.coupler is None:  # the kinematics (ideal-joint curve) do not depend on the coupler; the forces do
        model["coupler_for_kinematics"] = RIGID_COUPLER
    return recorded, model, {"source": "index pulses", "notes": notes, "warnings": warnings}


#: accelerometer position: distance from B toward C on the follower (= response.DEFAULT_SENSOR_DISTANCE_M)
SENSOR_DISTANCE_M = 0.020


def _ideal_joint_curve(conditions: dict, n_grid: int = 3600) -> tuple[np.ndarray, np.ndarray, float] | None:
    """(crank grid, ideal-joint sensor-axis acceleration, its peak |a|) for the conditions, or None.

    The rigid-body acceleration of the follower point ``SENSOR_DISTANCE_M`` from B along the sensor axis n4,
    alpha4 (L4 - d) at constant crank speed — the same curve as ``steady_state_cycle(speed, 0, coupler)
    .follower_accel_m_s2`` (test_pipeline), computed from the kinematics alone (importing the clearance model
    would load numba: +100 MB peak RSS)."""
    speed, coupler = conditions.get("speed_rpm"), conditions.get("coupler") or conditions.get("coupler_for_kinematics")
    if speed is None or coupler is None:
        return None
    try:
        from labrig.analysis.model.kinematics import kinematics
        from labrig.analysis.model.mechanism import default_mechanism

        mech = default_mechanism(str(coupler))
        grid = np.arange(n_grid) * (TWO_PI / n_grid)
        a = kinematics(mech, grid, float(speed) * TWO_PI / 60.0).alpha4 * (mech.L4 - SENSOR_DISTANCE_M)
    except (LabrigError, ValueError, KeyError, TypeError):
        return None
    a = np.asarray(a, dtype=float)
    return grid, a, float(np.abs(a).max())


def _impact_truth(reader) -> dict | None:
    """The impact arrays of the session's truth, without loading the per-sample truth arrays (tens of MB)
    when the reader is a labrig SessionReader (h5py file at ``_file``); other readers: ``reader.truth``."""
    f = getattr(reader, "_file", None)
    try:
        if f is not None and "truth" in f:
            grp = f["truth"]
            return {k: grp[k][()] for k in ("impact_t_s", "impact_crank_angle_deg") if k in grp}
    except (TypeError, KeyError, AttributeError):
        pass
    return getattr(reader, "truth", None)


def _stats(x: np.ndarray) -> dict:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"mean": float("nan"), "median": float("nan"), "min": float("nan"), "max": float("nan"), "n": 0}
    return {"mean": float(x.mean()), "median": float(np.median(x)), "min": float(x.min()), "max": float(x.max()),
            "n": int(x.size)}


def _predictions(conditions: dict, summary: dict, p: PipelineParams) -> dict:
    """Impact-rule and clearance-model impact angles for the session's conditions, and the comparison."""
    out: dict = {"impact_rule_deg": [], "model_deg": None, "notes": []}
    speed, clearance, coupler = conditions.get("speed_rpm"), conditions.get("clearance_mm"), conditions.get("coupler")
    if speed is None or coupler is None:
        out["notes"].append("session has no speed/coupler conditions: no predictions")
        return out
    try:
        from labrig.analysis.model.kinetostatics import predicted_impact_angles
        from labrig.analysis.model.mechanism import default_mechanism

        mech = default_mechanism(str(coupler))
        out["impact_rule_deg"] = [float(v) for v in np.degrees(predicted_impact_angles(mech, float(speed)))]
    except LabrigError as exc:
        out["notes"].append(f"impact rule unavailable: {exc}")
    if p.model_comparison and clearance is not None:
        try:
            from labrig.analysis.model.response import device_cycle

            # the model the simulated devices run (device_cycle: the detector is tuned to it), at the model speed
            cyc = device_cycle(float(conditions.get("model_speed_rpm") or speed), float(clearance), str(coupler))
            out["model_deg"] = sorted(float(v) for v in np.degrees(np.mod(cyc.impact_angles_rad, TWO_PI)))
            out["model_params"] = {k: v for k, v in cyc.params.items()
                                   if isinstance(v, (int, float, str)) and k in (
                                       "model", "contact_model", "restitution", "friction", "radial_clearance_m",
                                       "contact_stiffness_N_per_m_pow_n", "n_modes", "sensor_distance_m")}
        except (LabrigError, ValueError) as exc:
            out["notes"].append(f"clearance model unavailable: {exc}")
    detected = np.asarray(summary.get("cluster_angles_deg", []), dtype=float)
    clusters = summary.get("clusters", [])
    for key, name in (("impact_rule_deg", "vs_impact_rule"), ("model_deg", "vs_model")):
        pred = out.get(key)
        if not pred or detected.size == 0:
            out[name] = []
            continue
        # nearest detected cluster to each prediction (angles wrap)
        rows = []
        for a in pred:  # loop over predicted angles (a handful)
            d = np.array([_circ_diff(c, a) for c in detected])
            k = int(np.argmin(np.abs(d)))
            rows.append({"predicted_deg": a, "detected_deg": float(detected[k]), "offset_deg": float(d[k]),
                         "per_revolution": clusters[k]["per_revolution"] if k < len(clusters) else None})
        out[name] = rows
    return out


# ----------------------------------------------------------------------------------------------- figures
def plot_impacts(path_or_reader, summary: SessionAnalysis, path: str | Path, *, max_revolutions: int = 3):
    """Acceleration of the first few complete revolutions with the detected impacts and predicted angles."""
    from labrig.analysis.plots import plot_acceleration

    reader, owned = _open(path_or_reader)
    try:
        fs = summary.fs
        pulses = clean_index_pulses(reader.events("crank_index"))[0]
        start = int(pulses[0]) if pulses.size else 0
        stop = int(pulses[min(max_revolutions, pulses.size - 1)]) if pulses.size > 1 else min(reader.n_samples, 4096)
        stop = max(stop, start + 16)
        a = reader.read("accel", start, stop)["accel"]
        crank = crank_angle(a.size, pulses, fs=fs, sample_offset=start, clean=False)
        sel = (summary.impacts.sample >= start) & (summary.impacts.sample < start + a.size)
        c = summary.conditions
        title = (f"{Path(summary.path).name}: {c.get('speed_rpm')} rpm, {c.get('clearance_mm')} mm, {c.get('coupler')} — "
                 f"{summary.impact_summary.get('impacts_per_revolution', float('nan')):.2f} impacts/rev")
        plot_acceleration(a, fs=fs, sample_offset=start, impacts=summary.impacts.take(sel), crank=crank,
                          predicted_angles_deg=summary.predictions.get("impact_rule_deg") or None, path=path,
                          title=title)
        return Path(path)
    finally:
        if owned:
            reader.close()


__all__ = ["PipelineParams", "SessionAnalysis", "analyse_session", "plot_impacts",
           "DEFAULT_KT_NM_PER_A", "DEFAULT_NOLOAD_CURRENT_A", "DEFAULT_PULLEY_RATIO"]
