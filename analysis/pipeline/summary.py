"""From the streaming pass to the session's summaries: impacts vs minor transients, per-cluster rates with
the masked zones unknown, crank, strain, torque, speed and data-quality summaries, the score against the truth."""
from __future__ import annotations

from dataclasses import asdict, replace

import numpy as np
import pandas as pd

from labrig.analysis.pipeline.conditions import truth_neutral
from labrig.analysis.pipeline.params import PipelineParams
from labrig.analysis.pipeline.streaming import ChannelPlan, ChunkReader, RevolutionAccumulator
from labrig.analysis.signals.impact_clusters import classify_clusters, score_impacts, summarise_impacts
from labrig.analysis.signals.impacts import ImpactTable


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


def _stats(x: np.ndarray) -> dict:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"mean": float("nan"), "median": float("nan"), "min": float("nan"), "max": float("nan"), "n": 0}
    return {"mean": float(x.mean()), "median": float(np.median(x)), "min": float(x.min()), "max": float(x.max()),
            "n": int(x.size)}


def drop_edges(impacts: ImpactTable, n_total: int, edge: int) -> tuple[ImpactTable, int]:
    """Impacts without those within ``edge`` samples of the record's two ends, and how many were dropped.

    The ends cut bursts (a burst ringing at sample 0 began before the record); gaps mask locally in the
    detector (gap samples + ImpactParams.gap_guard_s)."""
    if not len(impacts):
        return impacts, 0
    if np.all(np.diff(impacts.sample) >= 0):  # in sample order: the ends are a head and a tail (views, no copy)
        a, b = np.searchsorted(impacts.sample, [edge, n_total - edge], side="left")
        b = max(a, b)
        return impacts.take(slice(a, b)), int(len(impacts) - (b - a))
    near = (impacts.sample < edge) | (impacts.sample >= n_total - edge)
    return impacts.take(~near), int(near.sum())


def masked_zones(gaps: np.ndarray, guard: int) -> tuple[np.ndarray, np.ndarray]:
    """(first, end) samples of each gap widened by the detector's guard band (sorted as the gaps)."""
    if not gaps.size:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return (gaps[:, 0] - guard).astype(np.int64), (gaps[:, 0] + gaps[:, 1] + guard).astype(np.int64)


#: the columns summarise_impacts and _unknown_slots read
_SUMMARY_COLUMNS = ("sample", "revolution", "crank_angle_deg", "peak_m_s2", "size_m_s2", "snr")


def _summary_rows(table: ImpactTable, sel: np.ndarray) -> ImpactTable:
    """The rows ``sel`` of ``table`` with only the columns the summaries read (the others empty): at 1 h the
    minor transients are ~70 000 rows, a full copy ~7 MB of the analysis' peak."""
    return replace(ImpactTable.empty(table.fs, table.noise_m_s2), **{c: getattr(table, c)[sel] for c in _SUMMARY_COLUMNS})


def classify(transients: ImpactTable, acc_rev: pd.DataFrame, masked: tuple[np.ndarray, np.ndarray],
             p: PipelineParams) -> tuple[ImpactTable, pd.Series, dict]:
    """(impacts, impacts per complete revolution, impact summary) from every burst above the noise threshold.

    Bursts in impact clusters (by crank angle, size relative to the session's strongest cluster) are impacts,
    the rest minor transients."""
    complete_revs = acc_rev["revolution"].to_numpy(dtype=np.int64)
    n_revs = int(complete_revs.size)
    is_impact, _, _ = classify_clusters(transients, min_cluster_fraction=p.min_cluster_fraction,
                                        min_rate=p.min_cluster_rate, n_revolutions=max(n_revs, 1))
    impacts = transients.take(is_impact)
    counts = impacts.per_revolution_counts(complete_revs)
    counted = _summary_rows(impacts, np.isin(impacts.revolution, complete_revs))  # one copy for both uses
    summary = summarise_impacts(counted, n_revolutions=n_revs)
    summary["n_unknown"] = _unknown_slots(summary, acc_rev, *masked, counted)
    del counted
    # the minor transients of the complete revolutions, taken in one step (no intermediate copy of them all)
    minor_summary = summarise_impacts(_summary_rows(transients, ~is_impact & np.isin(transients.revolution,
                                                                                     complete_revs)),
                                      n_revolutions=n_revs)
    summary["minor_transients"] = {"n": minor_summary["n_impacts"], "clusters": minor_summary["clusters"]}
    summary["n_impacts_total"] = len(impacts)
    summary["per_revolution_max_abs_accel_m_s2"] = _stats(acc_rev["max_abs_m_s2"].to_numpy(dtype=float))
    summary["peak_accel_m_s2"] = float(acc_rev["max_abs_m_s2"].max()) if len(acc_rev) else float("nan")
    summary["counts_histogram"] = {int(k): int(v) for k, v in counts.value_counts().sort_index().items()}
    return impacts, counts, summary


def _angle_method(angle_mode: dict) -> str:
    if angle_mode["speed"] and not angle_mode["linear"]:
        return "speed-weighted (tachometer) between index pulses"
    if not angle_mode["speed"]:
        return "linear between index pulses"
    return "speed-weighted, linear where the speed was unusable"


def crank_summary(raw_pulses: np.ndarray, pulses: np.ndarray, missed, spurious, n_revolutions: int, fs: float,
                  angle_mode: dict) -> dict:
    """Index pulses (recorded, repaired), revolutions, mean and per-revolution speed (rpm), angle method."""
    return {
        "n_pulses_recorded": int(raw_pulses.size), "n_pulses": int(pulses.size),
        "missed_pulses": [int(v) for v in missed], "spurious_pulses": [int(v) for v in spurious],
        "n_revolutions": n_revolutions,
        "mean_speed_rpm": float(60.0 * fs * (pulses.size - 1) / (pulses[-1] - pulses[0])),
        "speed_per_revolution_rpm": _stats(60.0 * fs / np.diff(pulses).astype(float)),
        "angle": _angle_method(angle_mode),
    }


def _column(df: pd.DataFrame, column: str, how: str) -> float:
    return float(getattr(df[column], how)()) if len(df) else float("nan")


def strain_summary(acc: RevolutionAccumulator, plan: ChannelPlan, channels: dict, p: PipelineParams) -> dict:
    """Strain peaks, range, dominant vibration frequency and the bridge used (``source`` None: no strain)."""
    if plan.strain_kind is None:
        return {"source": None}
    df = acc.rows("strain")
    vib = df if p.strain_vibration else (acc.vib_df if acc.vib_df is not None else pd.DataFrame())
    has_dom = len(vib) and vib["dominant_frequency_Hz"].notna().any()
    info = {
        "source": "bridge" if plan.strain_kind == "bridge" else "channel",
        "channel": plan.strain_name,
        "per_revolution": df,
        "peak_tension_microstrain": _column(df, "peak_tension_microstrain", "max"),
        "peak_compression_microstrain": _column(df, "peak_compression_microstrain", "min"),
        "mean_range_microstrain": _column(df, "range_microstrain", "mean"),
        "dominant_frequency_Hz": float(np.nanmedian(vib["dominant_frequency_Hz"])) if has_dom else float("nan"),
        "vibration_rms_microstrain": float(np.nanmedian(vib["vibration_rms_microstrain"])) if len(vib) else float("nan"),
        "bridge": {"type": "none (channel already in microstrain)"},
    }
    if plan.strain_kind == "bridge":
        cal = channels["strain_bridge"].calibration or {}
        info["bridge"] = {**asdict(plan.bridge), "type": plan.bridge.bridge, "zero_V": acc.zero_V,
                          "zero_method": p.strain_zero if isinstance(p.strain_zero, str) else "given",
                          "recorded_zero_offset_V": cal.get("zero_offset_V")}
    return info


def torque_summary(acc: RevolutionAccumulator, plan: ChannelPlan, p: PipelineParams) -> dict:
    """Crank torque peaks, mean, mean power and the drive constants used (``source`` None: no torque)."""
    if plan.torque_kind is None:
        return {"source": None}
    df = acc.rows("torque")
    current = plan.torque_kind == "current"
    return {
        "source": "motor current" if current else "input_torque channel",
        "per_revolution": df,
        "peak_Nm": _column(df, "max_Nm", "max"),
        "min_Nm": _column(df, "min_Nm", "min"),
        "mean_Nm": _column(df, "mean_Nm", "mean"),
        "mean_power_W": _column(df, "mean_power_W", "mean") if "mean_power_W" in df else float("nan"),
        "constants": {"kt_Nm_per_A": p.kt_Nm_per_A, "noload_current_A": p.noload_current_A,
                      "pulley_ratio": p.pulley_ratio, "efficiency": p.efficiency} if current else None,
    }


def speed_summary(acc: RevolutionAccumulator) -> dict:
    """Tachometer speed and its fluctuation per revolution (``source`` None: no tachometer)."""
    if not acc.per_rev["speed"]:
        return {"source": None}
    df = acc.rows("speed")
    return {"source": "tach", "per_revolution": df, "mean_rpm": float(df["mean_rpm"].mean()),
            "mean_fluctuation": float(df["fluctuation"].mean()), "max_fluctuation": float(df["fluctuation"].max())}


def quality_summary(gaps: np.ndarray, n_total: int, source: ChunkReader, acc: RevolutionAccumulator,
                    acc_rev: pd.DataFrame, guard_s: float, n_edge_dropped: int, n_unknown: int, status,
                    n_missed: int, n_spurious: int) -> dict:
    """Gaps, saturation, revolutions kept and their coverage, what the analysis could not date or count."""
    gap_samples = int(gaps[:, 1].sum()) if gaps.size else 0
    n_kept, seen = len(acc_rev), acc.n_rev_seen
    coverage = acc_rev["coverage"].to_numpy(dtype=float)
    return {
        "n_gaps": int(gaps.shape[0]), "gap_samples": gap_samples,
        "gap_fraction": gap_samples / n_total if n_total else 0.0,
        "gaps": gaps.tolist(),
        "saturation_fraction": source.saturation_fraction(),
        "impacts_dropped_near_edges": n_edge_dropped,
        "impact_slots_unknown": n_unknown,
        "gap_guard_s": guard_s,
        "revolutions_seen": seen,
        "revolutions_kept": n_kept,
        "revolutions_kept_fraction": n_kept / seen if seen else float("nan"),
        "revolutions_partial": int((coverage < 1.0).sum()) if len(acc_rev) else 0,
        "revolution_coverage_min": float(coverage.min()) if len(acc_rev) else float("nan"),
        "status": status,
        "index_pulses_missed": n_missed, "index_pulses_spurious": n_spurious,
    }


def score_against_truth(truth: dict | None, impacts: ImpactTable, fs: float, n_total: int, edge: int,
                        masked: tuple[np.ndarray, np.ndarray], p: PipelineParams
                        ) -> tuple[dict | None, dict | None, list | None]:
    """(score, the truth's impacts the analysed samples can show, the true impact angles (deg) for the
    predictions), all None without a truth. An impact in a gap (or its guard band) is unknown, not absent; a
    detection on one of the truth's neutral events (:func:`truth_neutral`) is neither found nor false
    (:func:`score_impacts`' ``neutral``, counted in ``n_on_neutral``)."""
    if truth is None or "impact_t_s" not in truth:
        return None, None, None
    true_t = np.asarray(truth["impact_t_s"], dtype=float)
    gs = np.round(true_t * fs)
    keep = (gs >= edge) & (gs < n_total - edge)
    masked_lo, masked_hi = masked
    if masked_lo.size:
        keep &= ~(np.searchsorted(masked_lo, gs, side="right") > np.searchsorted(masked_hi, gs, side="right"))
    true_t = true_t[keep]
    score = score_impacts(impacts.t_s, true_t, tolerance_s=p.score_tolerance_s, neutral=truth_neutral(truth))
    tr_ang = truth.get("impact_crank_angle_deg")
    true_ang = np.asarray(tr_ang, dtype=float)[keep] if tr_ang is not None and len(tr_ang) == keep.size \
        else np.full(true_t.size, np.nan)
    truth_deg = _lowest_rounded(np.mod(tr_ang, 360.0), 16) if tr_ang is not None and len(tr_ang) else []
    return score, {"t_s": true_t, "crank_angle_deg": true_ang}, truth_deg


def _lowest_rounded(values: np.ndarray, k: int) -> list[float]:
    """``sorted({round(float(v), 1) for v in values})[:k]`` without Python's ``round`` on every value: numpy's
    rounding (within 0.1 of Python's, which rounds the decimal correctly) picks the candidates, Python's rounds
    them.

    >>> _lowest_rounded(np.array([0.25, 3.14, 0.35, 359.96, 0.25]), 3)
    [0.2, 0.3, 3.1]
    """
    v = np.asarray(values, dtype=float)
    approx = np.round(v, 1)
    lowest = np.unique(approx)
    if lowest.size > k:
        cut = lowest[k - 1] + 0.25
        got = sorted({round(float(a), 1) for a in v[approx <= cut]})[:k]
        if len(got) == k and got[-1] < cut - 0.15:  # a value left out rounds to at least cut - 0.1
            return got
    return sorted({round(float(a), 1) for a in v})[:k]
