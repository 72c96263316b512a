"""Impacts after detection: scoring against a truth, crank-angle clusters (rate per revolution, size, spread,
impacts vs minor transients), comparison with a predicted angle, and synthetic validation signals.

Split from :mod:`labrig.analysis.signals.impacts` (the detector) so that each file stays small.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import ndimage, signal

from labrig.analysis.signals.cycles import FS, TWO_PI
from labrig.rig import DEFAULT_SPEED_RPM

from .impacts import ImpactTable, MAD_TO_SIGMA

# --------------------------------------------------------------------------------------------- scoring
def in_intervals(t_s: np.ndarray, start_s: np.ndarray, span_s: np.ndarray, lead_s: float = 0.0) -> np.ndarray:
    """Which times ``t_s`` (s) fall in an interval from ``lead_s`` before a start to its span after it.

    >>> in_intervals(np.array([0.5, 1.0, 1.25, 3.0]), np.array([1.0, 2.0]), np.array([0.2, 0.1]), lead_s=0.1)
    array([False,  True, False, False])
    """
    t_s = np.asarray(t_s, dtype=float)
    t0 = np.asarray(start_s, dtype=float).ravel()
    if not t0.size:
        return np.zeros(t_s.size, bool)
    t1 = t0 + np.asarray(span_s, dtype=float).ravel()
    order = np.argsort(t0)
    t0, t1 = t0[order] - lead_s, np.maximum.accumulate(t1[order])
    i = np.searchsorted(t0, t_s, side="right") - 1
    return (i >= 0) & (t_s <= t1[np.clip(i, 0, None)])


def score_impacts(detected_t_s: np.ndarray, true_t_s: np.ndarray, tolerance_s: float = 0.003, *,
                  neutral: tuple[np.ndarray, np.ndarray] | None = None) -> dict:
    """Precision/recall of detected impact times against true ones (one-to-one matching within a tolerance).

    Matching is greedy by time difference over the candidate pairs (each detection with its two nearest
    true impacts), so a detection matches at most one true impact and vice versa. ``neutral`` (start times,
    spans; s): events the record shows that are not impacts (a simulated truth's transients without a
    contact); an unmatched detection on one (from ``tolerance_s`` before it to its span after) is neither a
    found impact nor a false one: it is counted in ``n_on_neutral`` and left out of the precision.

    Returns
    -------
    dict with ``precision``, ``recall``, ``f1``, ``n_true``, ``n_detected``, ``matched`` (number of pairs),
    ``pairs`` (array (m, 2) of indices detected, true), ``mean_abs_dt_s``, ``n_on_neutral``.

    >>> s = score_impacts(np.array([1.0, 1.5, 2.001]), np.array([1.0, 2.0]), neutral=(np.array([1.49]), np.array([0.02])))
    >>> s["matched"], s["n_on_neutral"], s["precision"], s["recall"]
    (2, 1, 1.0, 1.0)
    """
    det = np.asarray(detected_t_s, dtype=float).ravel()
    tru = np.asarray(true_t_s, dtype=float).ravel()
    order_t = np.argsort(tru)
    tru_sorted = tru[order_t]
    pairs = np.zeros((0, 2), dtype=np.int64)
    dts = np.zeros(0)
    if det.size and tru.size:
        pos = np.searchsorted(tru_sorted, det)
        cand_d = np.concatenate((np.arange(det.size), np.arange(det.size)))
        cand_t = np.concatenate((pos - 1, pos))
        ok = (cand_t >= 0) & (cand_t < tru.size)
        cand_d, cand_t = cand_d[ok], cand_t[ok]
        dt = np.abs(det[cand_d] - tru_sorted[cand_t])
        ok = dt <= tolerance_s
        cand_d, cand_t, dt = cand_d[ok], cand_t[ok], dt[ok]
        order = np.argsort(dt, kind="stable")
        # a pair whose detection and true impact are in no other pair is always taken; only the pairs that
        # share one compete, and only with each other: the greedy walk runs over those alone
        shared = (np.bincount(cand_d, minlength=det.size)[cand_d] > 1) | (np.bincount(cand_t, minlength=tru.size)[cand_t] > 1)
        take = ~shared
        used_d = np.zeros(det.size, bool)
        used_t = np.zeros(tru.size, bool)
        for i in order[shared[order]]:  # loop over competing candidate pairs (events, not samples)
            d, t = cand_d[i], cand_t[i]
            if not used_d[d] and not used_t[t]:
                used_d[d] = used_t[t] = True
                take[i] = True
        chosen = order[take[order]].astype(np.int64)
        pairs = np.stack((cand_d[chosen], order_t[cand_t[chosen]]), axis=1) if chosen.size else pairs
        dts = dt[chosen] if chosen.size else dts
    m = int(pairs.shape[0])
    n_neutral = 0
    if neutral is not None and det.size:
        unmatched = np.ones(det.size, bool)
        unmatched[pairs[:, 0]] = False
        n_neutral = int((unmatched & in_intervals(det, neutral[0], neutral[1], lead_s=tolerance_s)).sum())
    counted = det.size - n_neutral
    precision = m / counted if counted else (1.0 if tru.size == 0 else 0.0)
    recall = m / tru.size if tru.size else 1.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    return {
        "precision": float(precision),
        "recall": float(recall),
        "f1": float(f1),
        "n_true": int(tru.size),
        "n_detected": int(det.size),
        "matched": m,
        "pairs": pairs,
        "mean_abs_dt_s": float(dts.mean()) if dts.size else float("nan"),
        "n_on_neutral": n_neutral,
    }


# --------------------------------------------------------------------------------------------- clustering
def _wrap180(deg: np.ndarray) -> np.ndarray:
    return (np.asarray(deg, dtype=float) + 180.0) % 360.0 - 180.0


def circular_mean_deg(angles_deg: np.ndarray) -> float:
    """Circular mean of angles (deg, in [0, 360))."""
    a = np.radians(np.asarray(angles_deg, dtype=float))
    return float(np.degrees(np.arctan2(np.sin(a).mean(), np.cos(a).mean())) % 360.0)


def circular_std_deg(angles_deg: np.ndarray) -> float:
    """Circular standard deviation sqrt(-2 ln R) (deg)."""
    a = np.radians(np.asarray(angles_deg, dtype=float))
    r = np.hypot(np.sin(a).mean(), np.cos(a).mean())
    return float(np.degrees(np.sqrt(max(-2.0 * np.log(max(r, 1e-300)), 0.0))))


def _nearest(a: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Index of the nearest centre (circular distance in deg) of each angle, the first of equally near ones:
    ``np.argmin(np.abs(_wrap180(a[:, None] - centres[None, :])), axis=1)``, one centre at a time (the angles x
    centres matrix and its temporaries were most of a long session's peak memory: 282 000 transients in 3 h).

    >>> _nearest(np.array([1.0, 100.0, 359.0, 180.0]), np.array([0.5, 90.5, 270.5])).tolist()
    [0, 1, 0, 1]
    """
    best = np.full(a.size, np.inf)
    labels = np.zeros(a.size, dtype=np.intp)
    d = np.empty(a.size)
    closer = np.empty(a.size, dtype=bool)
    for k, c in enumerate(centres):  # a handful of centres; _wrap180's steps in place
        np.subtract(a, c, out=d)
        d += 180.0
        d %= 360.0
        d -= 180.0
        np.abs(d, out=d)
        np.less(d, best, out=closer)
        labels[closer] = k
        np.copyto(best, d, where=closer)
    return labels


def cluster_angles(angles_deg: np.ndarray, *, smoothing_deg: float = 4.0, min_separation_deg: float = 20.0,
                   min_fraction: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Cluster crank angles on the circle: peaks of a wrapped, Gaussian-smoothed 1-deg histogram.

    Returns
    -------
    centres_deg, labels : ndarray, ndarray of int
        Circular means of the clusters (sorted) and the cluster of each angle (nearest centre).
    """
    a = np.mod(np.asarray(angles_deg, dtype=float), 360.0)
    if a.size and not np.isfinite(a).all():
        a = a[np.isfinite(a)]
    if a.size == 0:
        return np.zeros(0), np.zeros(0, dtype=np.int64)
    whole = a.astype(np.int64)  # floor: a >= 0 after the mod
    whole %= 360
    hist = np.bincount(whole, minlength=360).astype(float)
    del whole
    smooth = ndimage.gaussian_filter1d(hist, smoothing_deg, mode="wrap")
    tiled = np.concatenate((smooth, smooth, smooth))
    pk, _ = signal.find_peaks(tiled, height=min_fraction * smooth.max(), distance=int(min_separation_deg),
                              prominence=min_fraction * smooth.max())
    pk = np.unique(pk[(pk >= 360) & (pk < 720)] - 360)
    if pk.size == 0:
        pk = np.array([int(np.argmax(smooth))])
    centres0 = pk + 0.5
    labels = _nearest(a, centres0)
    centres = np.array([circular_mean_deg(a[labels == k]) if np.any(labels == k) else centres0[k]
                        for k in range(centres0.size)])  # loop over clusters
    order = np.argsort(centres)
    relabel = np.empty_like(order)
    relabel[order] = np.arange(order.size)
    return centres[order], relabel[labels]


def summarise_impacts(table: ImpactTable, n_revolutions: int | None = None, **cluster_kw) -> dict:
    """Session summary of detected impacts.

    Parameters
    ----------
    table : ImpactTable
        With crank angles (``detect_impacts(..., crank=...)``).
    n_revolutions : int, optional
        Revolutions analysed (default: span of the revolution column).

    Returns
    -------
    dict with ``n_impacts``, ``n_revolutions``, ``impacts_per_revolution``, ``clusters`` (list of dicts with
    ``angle_deg`` (circular mean), ``std_deg`` (circular std, the spread), ``n``, ``per_revolution`` (rate),
    ``peak_mean_m_s2``, ``peak_max_m_s2``, ``size_median_m_s2`` and ``size_iqr_m_s2`` (band-passed size, its
    spread), ``snr_median``), ``peak_m_s2`` stats (mean, median, p95, max, std).
    """
    n = len(table)
    revs = table.revolution[table.revolution >= 0]
    if n_revolutions is None:
        n_revolutions = int(revs.max() - revs.min() + 1) if revs.size else 0
    peaks = table.peak_m_s2
    stats = {
        "mean": float(peaks.mean()) if n else float("nan"),
        "median": float(np.median(peaks)) if n else float("nan"),
        "p95": float(np.percentile(peaks, 95)) if n else float("nan"),
        "max": float(peaks.max()) if n else float("nan"),
        "std": float(peaks.std(ddof=1)) if n > 1 else float("nan"),
    }
    clusters = []
    angles = table.crank_angle_deg
    finite = np.isfinite(angles)
    if finite.any():
        every = bool(finite.all())  # (the usual case: every row has an angle, the columns are used as they are)
        pick = (lambda col: col) if every else (lambda col: col[finite])  # noqa: E731
        ang = pick(angles)
        centres, labels = cluster_angles(ang, **cluster_kw)
        pk = pick(peaks)
        size = pick(table.size_m_s2) if table.size_m_s2.size == n else np.full(int(finite.sum()), np.nan)
        snr = pick(table.snr) if table.snr.size == n else np.full(int(finite.sum()), np.nan)
        for k, c in enumerate(centres):
            sel = labels == k
            q25, q50, q75 = np.percentile(size[sel], [25, 50, 75])
            clusters.append({
                "angle_deg": float(c),
                "std_deg": circular_std_deg(ang[sel]),
                "n": int(sel.sum()),
                "per_revolution": float(sel.sum() / n_revolutions) if n_revolutions else float("nan"),
                "peak_mean_m_s2": float(pk[sel].mean()),
                "peak_max_m_s2": float(pk[sel].max()),
                "size_median_m_s2": float(q50),
                "size_iqr_m_s2": float(q75 - q25),
                "snr_median": float(np.median(snr[sel])),
            })
    return {
        "n_impacts": n,
        "n_revolutions": int(n_revolutions),
        "impacts_per_revolution": float(n / n_revolutions) if n_revolutions else float("nan"),
        "clusters": clusters,
        "cluster_angles_deg": [c["angle_deg"] for c in clusters],
        "peak_m_s2": stats,
        "noise_m_s2": float(table.noise_m_s2),
    }


def classify_clusters(table: ImpactTable, *, min_cluster_fraction: float = 0.25, min_rate: float = 0.0,
                      n_revolutions: int | None = None, max_offset_deg: float = 10.0,
                      min_member_fraction: float = 0.1, **cluster_kw) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which detected transients belong to impact clusters (by crank angle) and which are minor.

    The transients (every burst above the noise threshold) are clustered by crank angle
    (:func:`cluster_angles`); a cluster is an **impact cluster** if its median band-passed size is at least
    ``min_cluster_fraction`` times the median size of the largest cluster (and its rate per revolution at least
    ``min_rate``). The others are minor transients — real signal, reported with rate and size, not impacts.
    No model is involved: the scale is the session's own strongest recurring transient. With
    ``n_revolutions`` a cluster's size is its median over the revolutions, a revolution where it shows no
    transient counting 0: a small recurring transient near the detection threshold (found only in the
    revolutions where it happens to be larger — the realistic simulator's impact size spread) has a median
    *detected* size close to the threshold, i.e. 0.25-0.3 of a soft impact, whatever its true size; counted
    over all revolutions it is below the threshold's own size. A real impact cluster recurs in (nearly) every
    revolution and keeps its median.

    Why 0.25: the two impacts per revolution the thesis reports are of comparable size (a second one down to
    0.3 x the first is detected, tests/independent_signals.py), while the stick-slip chatter of the journal
    sliding round the sleeve during contact is a train of jolts of 0.03-0.22 x the impact (simulated grid,
    docs/analysis.md §2).

    Parameters
    ----------
    table : ImpactTable
        Transients with crank angles (rows without an angle are minor).
    min_cluster_fraction : float
        Minimum median size of an impact cluster relative to the largest cluster's median size.
    min_rate : float
        Minimum transients per revolution of an impact cluster (needs ``n_revolutions``).
    n_revolutions : int, optional
        Revolutions analysed (for ``min_rate`` and the clusters' sizes over the revolutions).
    max_offset_deg : float
        A transient belongs to its cluster only within ``max(4 x the cluster's robust angular spread,
        max_offset_deg)`` of the centre (deg); farther ones (isolated transients) are minor.
    min_member_fraction : float
        A transient of an impact cluster smaller than this fraction of the cluster's median size is minor.
        0.1: two recurring transients less than the clustering's 20 degrees apart share one cluster — an
        impact and a small ringing bump of the structure 8-12 ms after it (realistic simulator,
        aluminium-4mm, 277 rpm, 1 mm: 18 vs 755 m/s^2, 0.024 x; once the bump is dated at its first rise,
        14-19 degrees after the impact) — and the bump is no impact; the impacts of one cluster scatter far
        less than 10 x in size (the corpus' +-15 %, the realistic simulator's impact-to-impact spread).

    Returns
    -------
    is_impact : bool array, one per row
    centres_deg : array, the clusters' circular mean angles (deg)
    cluster_is_impact : bool array, one per cluster

    Examples
    --------
    >>> from dataclasses import replace
    >>> t = ImpactTable.empty()
    >>> ang = np.array([90.0, 91.0, 89.0, 250.0, 251.0, 249.0, 30.0, 31.0, 29.0])
    >>> size = np.array([100.0, 110.0, 90.0, 35.0, 30.0, 40.0, 8.0, 9.0, 7.0])   # 1x, 0.35x, 0.08x
    >>> t = replace(t, crank_angle_deg=ang, size_m_s2=size, sample=np.arange(9), t_s=np.arange(9.0),
    ...             revolution=np.zeros(9, dtype=np.int64), peak_m_s2=size, prominence_m_s2=size,
    ...             envelope_m_s2=size, excess_m_s2=size, peak_sample=np.arange(9), floor_m_s2=np.ones(9),
    ...             snr=size)
    >>> is_impact, centres, kind = classify_clusters(t)
    >>> centres.round().tolist(), kind.tolist()
    ([30.0, 90.0, 250.0], [False, True, True])
    """
    n = len(table)
    angles = np.asarray(table.crank_angle_deg, dtype=float)
    finite = np.isfinite(angles)
    is_impact = np.zeros(n, dtype=bool)
    if not finite.any():
        return is_impact, np.zeros(0), np.zeros(0, dtype=bool)
    centres, labels = cluster_angles(angles[finite], **cluster_kw)
    size = np.asarray(table.size_m_s2, dtype=float)[finite]
    counts = np.bincount(labels, minlength=centres.size)
    # a cluster's size over the revolutions, a revolution without a transient there counting 0 (below the
    # threshold): the median of the detected sizes alone is biased up for a cluster near the threshold
    missing = np.maximum(int(n_revolutions or 0) - counts, 0)
    med = np.array([np.median(np.concatenate((size[labels == k], np.zeros(missing[k])))) if counts[k] else 0.0
                    for k in range(centres.size)])
    kind = med >= min_cluster_fraction * med.max()
    if min_rate > 0 and n_revolutions:
        kind &= counts / n_revolutions >= min_rate
    # a transient far from its cluster's centre (an isolated one) belongs to none: minor
    dev = np.abs(_wrap180(angles[finite] - centres[labels]))
    spread = np.array([MAD_TO_SIGMA * np.median(dev[labels == k]) if np.any(labels == k) else 0.0
                       for k in range(centres.size)])
    near = dev <= np.maximum(4.0 * spread[labels], max_offset_deg)
    big = size >= min_member_fraction * med[labels]  # a bump sharing an impact's angular window is minor
    is_impact[np.flatnonzero(finite)] = kind[labels] & near & big
    return is_impact, centres, kind


def compare_with_prediction(impact_angles_deg: np.ndarray, predicted_angles_deg: np.ndarray,
                            **cluster_kw) -> pd.DataFrame:
    """Nearest detected impact cluster to each predicted impact angle (e.g. sign changes of M_A, thesis §3.4).

    Parameters
    ----------
    impact_angles_deg : array
        Crank angles of detected impacts (deg); clustered with :func:`cluster_angles`.
    predicted_angles_deg : array
        Predicted impact crank angles (deg).

    Returns
    -------
    DataFrame with ``predicted_deg``, ``cluster_deg`` (NaN if no impacts), ``offset_deg`` (cluster - predicted,
    wrapped to [-180, 180)), ``cluster_n``.
    """
    pred = np.mod(np.asarray(predicted_angles_deg, dtype=float).ravel(), 360.0)
    centres, labels = cluster_angles(impact_angles_deg, **cluster_kw)
    if centres.size == 0:
        nan = np.full(pred.size, np.nan)
        return pd.DataFrame({"predicted_deg": pred, "cluster_deg": nan, "offset_deg": nan,
                             "cluster_n": np.zeros(pred.size, dtype=np.int64)})
    off = _wrap180(centres[None, :] - pred[:, None])
    nearest = np.argmin(np.abs(off), axis=1)
    counts = np.bincount(labels, minlength=centres.size)
    return pd.DataFrame({
        "predicted_deg": pred,
        "cluster_deg": centres[nearest],
        "offset_deg": off[np.arange(pred.size), nearest],
        "cluster_n": counts[nearest],
    })


# --------------------------------------------------------------------------------------------- validation signals
@dataclass
class SyntheticAcceleration:
    """A synthetic follower-acceleration record with known impacts (for validation and benchmarks)."""

    accel_m_s2: np.ndarray
    baseline_m_s2: np.ndarray
    angle_rad: np.ndarray
    speed_rpm: np.ndarray
    index_samples: np.ndarray
    impact_t_s: np.ndarray
    impact_angle_deg: np.ndarray
    impact_amplitude_m_s2: np.ndarray
    fs: float
    sample_offset: int = 0
    impact_frequency_hz: np.ndarray | None = None


def synthetic_acceleration(
    duration_s: float = 10.0,
    speed_rpm: float = DEFAULT_SPEED_RPM,
    *,
    fs: float = FS,
    clearance: bool = True,
    impact_angles_deg: tuple[float, ...] = (95.0, 250.0),
    angle_jitter_deg: float = 2.0,
    amplitude_range_m_s2: tuple[float, float] = (150.0, 1000.0),
    frequency_range_hz: tuple[float, float] = (1000.0, 1800.0),
    decay_range_s: tuple[float, float] = (0.001, 0.002),
    burst_s: float = 0.008,
    noise_rms_m_s2: float = 4.0,
    quantum_m_s2: float = 0.5,
    speed_fluctuation: float = 0.02,
    speed_ramp: float = 0.0,
    baseline_peak_277_m_s2: float = 100.0,
    impact_probability: float = 1.0,
    seed: int = 0,
    sample_offset: int = 0,
    start_angle_rad: float = 0.3,
) -> SyntheticAcceleration:
    """Smooth ideal-joint curve + decaying-sinusoid impact bursts + white noise + quantisation.

    The baseline is a sum of 6 crank harmonics scaled with speed^2 (peak ``baseline_peak_277_m_s2`` at 277 rpm);
    the crank speed fluctuates sinusoidally once per revolution by +-``speed_fluctuation`` and ramps linearly by
    ``speed_ramp`` (fraction) over the record. With ``clearance`` each revolution gets an impact near each of
    ``impact_angles_deg`` (Gaussian jitter), kept with probability ``impact_probability``. Index pulses are the
    first samples at/after the crank angle crosses a multiple of 2 pi.
    """
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * fs))
    t = (np.arange(n) + sample_offset) / fs
    t0 = sample_offset / fs
    w0 = speed_rpm * TWO_PI / 60.0
    T = max(duration_s, 1e-9)
    # omega(t) = w0 (1 + ramp * (t - t0)/T) (1 + a sin(w0 t)) integrated in closed form (small-term approx exact enough)
    tau = t - t0
    angle = start_angle_rad + w0 * (tau + speed_ramp * tau**2 / (2 * T)) \
        - speed_fluctuation * (np.cos(w0 * t) - np.cos(w0 * t0))
    omega = w0 * (1 + speed_ramp * tau / T) + speed_fluctuation * w0 * np.sin(w0 * t)
    speed = omega * 60.0 / TWO_PI
    # baseline: harmonics with decreasing amplitudes, fixed phases (seeded), normalised to the wanted peak
    h = np.arange(1, 7)
    amp = 1.0 / h**1.3
    ph = np.random.default_rng(12345).uniform(0, TWO_PI, h.size)
    shape = (amp[:, None] * np.cos(h[:, None] * angle[None, :] + ph[:, None])).sum(axis=0)
    grid = np.linspace(0, TWO_PI, 2048, endpoint=False)
    ref_peak = np.abs((amp[:, None] * np.cos(h[:, None] * grid[None, :] + ph[:, None])).sum(axis=0)).max()
    # scale with the instantaneous speed^2 (inertial accelerations)
    baseline = shape * (baseline_peak_277_m_s2 / ref_peak) * (speed / DEFAULT_SPEED_RPM) ** 2
    k_first = int(np.ceil(angle[0] / TWO_PI)) if n else 0
    k_last = int(np.floor(angle[-1] / TWO_PI)) if n else -1
    ks = np.arange(k_first, k_last + 1)
    index = np.searchsorted(angle, TWO_PI * ks) + sample_offset
    accel = baseline.copy()
    imp_t = np.zeros(0)
    imp_ang = np.zeros(0)
    imp_amp = np.zeros(0)
    if clearance and n:
        revs = np.arange(int(np.floor(angle[0] / TWO_PI)) - 1, int(np.floor(angle[-1] / TWO_PI)) + 1)
        base_ang = np.radians(np.asarray(impact_angles_deg, dtype=float))
        ang = (TWO_PI * revs[:, None] + base_ang[None, :]).ravel()
        ang = ang + np.radians(rng.normal(0.0, angle_jitter_deg, ang.size))
        keep = (ang > angle[0]) & (ang < angle[-1]) & (rng.uniform(size=ang.size) < impact_probability)
        ang = np.sort(ang[keep])
        imp_t = np.interp(ang, angle, t)
        m = imp_t.size
        imp_amp = rng.uniform(*amplitude_range_m_s2, m) * rng.choice([-1.0, 1.0], m)
        freq = rng.uniform(*frequency_range_hz, m)
        decay = rng.uniform(*decay_range_s, m)
        L = int(np.ceil(burst_s * fs))
        first = np.ceil(imp_t * fs - 1e-9).astype(np.int64) - sample_offset
        idx = first[:, None] + np.arange(L)[None, :]
        dt = (idx + sample_offset) / fs - imp_t[:, None]
        burst = imp_amp[:, None] * np.exp(-dt / decay[:, None]) * np.sin(TWO_PI * freq[:, None] * dt)
        ok = (idx >= 0) & (idx < n)
        np.add.at(accel, idx[ok], burst[ok])
        imp_ang = np.degrees(np.mod(ang, TWO_PI))
        imp_amp = np.abs(imp_amp)
    accel += rng.normal(0.0, noise_rms_m_s2, n)
    if quantum_m_s2 > 0:
        accel = np.round(accel / quantum_m_s2) * quantum_m_s2
    return SyntheticAcceleration(accel, baseline, angle, speed, index.astype(np.int64), imp_t, imp_ang, imp_amp,
                                 float(fs), int(sample_offset), freq if clearance and n else np.zeros(0))
