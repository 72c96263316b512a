"""Crank angle per sample from once-per-revolution index pulses, and resampling onto a crank-angle grid.

All channels of the rig share one sample clock (period 244 µs, ``FS`` = 4098.36 Hz). The tachometer
delivers one index pulse per crank revolution, recorded as the sample index of the event. From those
indices (optionally weighted by a measured speed signal) this module assigns an unwrapped crank angle
and a revolution number to every sample.

Streaming: every function takes absolute sample indices. ``crank_angle(..., sample_offset=s)`` computes
the angle of samples ``s .. s + n_samples - 1`` from the *global* list of index pulses; with linear
interpolation (no speed signal) the result of a chunk is identical to the corresponding slice of the
in-memory result. With speed weighting the chunk must contain the whole pulse intervals it covers
(see docs/analysis.md).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.ndimage import median_filter

from labrig.analysis.signals import kernel
from labrig.errors import AnalysisError
from labrig.rig import SAMPLE_PERIOD_S

FS = 1.0 / SAMPLE_PERIOD_S  # 4098.36 Hz
TWO_PI = 2.0 * np.pi


@dataclass
class CrankAngle:
    """Crank angle of every sample of a (chunk of a) recording.

    Attributes
    ----------
    angle_rad : ndarray of float, shape (n_samples,)
        Unwrapped crank angle (rad); equals ``index_angle_rad + 2*pi*k`` at the k-th cleaned index pulse.
    revolution : ndarray of int, shape (n_samples,)
        Revolution number: 0 from the first pulse up to (excluding) the second, -1 before the first pulse.
    index_samples : ndarray of int
        Cleaned index pulses (absolute sample indices), spurious ones dropped, missed ones inserted.
    missed_pulses : list of int
        Sample positions that were inserted where a pulse was missing.
    spurious_pulses : list of int
        Sample positions of pulses that were dropped as doubled/spurious.
    speed_rpm_per_rev : ndarray of float, shape (len(index_samples) - 1,)
        Mean crank speed (rpm) of each revolution, ``60 * fs / interval``.
    sample_offset : int
        Absolute sample index of ``angle_rad[0]``.
    fs : float
        Sample rate (Hz).
    index_angle_rad : float
        Crank angle at an index pulse (rad).
    speed_weighted : bool
        The angle advances with the measured speed between pulses (else linearly in time).
    """

    angle_rad: np.ndarray
    revolution: np.ndarray
    index_samples: np.ndarray
    missed_pulses: list[int] = field(default_factory=list)
    spurious_pulses: list[int] = field(default_factory=list)
    speed_rpm_per_rev: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sample_offset: int = 0
    fs: float = FS
    index_angle_rad: float = 0.0
    speed_weighted: bool = False

    @property
    def n_samples(self) -> int:
        return int(self.angle_rad.size)

    def angle_at(self, samples: np.ndarray) -> np.ndarray:
        """Unwrapped crank angle (rad) at absolute sample indices (must lie inside this object's range)."""
        local = self._local(samples)
        return self.angle_rad[local]

    def revolution_at(self, samples: np.ndarray) -> np.ndarray:
        """Revolution number at absolute sample indices (must lie inside this object's range)."""
        return self.revolution[self._local(samples)]

    def crank_angle_deg_at(self, samples: np.ndarray) -> np.ndarray:
        """Crank angle in degrees in [0, 360) at absolute sample indices."""
        return np.degrees(np.mod(self.angle_at(samples), TWO_PI))

    def _local(self, samples: np.ndarray) -> np.ndarray:
        local = np.asarray(samples, dtype=np.int64) - self.sample_offset
        if local.size and (local.min() < 0 or local.max() >= self.n_samples):
            raise AnalysisError(
                f"samples outside the crank-angle range [{self.sample_offset}, {self.sample_offset + self.n_samples}); "
                "compute crank_angle over the samples you look up"
            )
        return local


def clean_index_pulses(
    index_samples: np.ndarray,
    expected_interval: np.ndarray | float | None = None,
    *,
    short_fraction: float = 0.5,
    window: int = 9,
) -> tuple[np.ndarray, list[int], list[int]]:
    """Drop spurious (doubled) index pulses and insert missed ones.

    Parameters
    ----------
    index_samples : array of int
        Sample indices of the recorded index pulses (any order; duplicates are spurious).
    expected_interval : float or None
        Expected pulse interval in samples. ``None``: running median (``window`` intervals) of the
        measured intervals, so slow speed changes are followed.
    short_fraction : float
        An interval shorter than ``short_fraction`` times the expected one marks a spurious pulse.
    window : int
        Length (intervals) of the running median.

    Returns
    -------
    cleaned, missed, spurious : ndarray of int, list of int, list of int
        Cleaned pulses, inserted positions, dropped positions.

    Notes
    -----
    A spurious pulse splits one interval into two; of the two pulses bounding the short interval the one
    whose removal leaves the interval closest to a whole number of expected intervals is dropped. A gap
    of ``round(interval / expected) = k >= 2`` expected intervals gets ``k - 1`` equally spaced pulses.
    """
    pulses = np.sort(np.asarray(index_samples, dtype=np.int64))
    spurious: list[int] = []
    if pulses.size < 3:
        return pulses, [], spurious

    def expected(p: np.ndarray) -> np.ndarray:
        d = np.diff(p).astype(float)
        if expected_interval is not None:
            return np.broadcast_to(np.asarray(expected_interval, dtype=float), d.shape).copy()
        # running median of the intervals; intervals that are clearly split by a spurious pulse are replaced
        # by the global median first, so a cluster of spurious pulses cannot pull the local median down
        glob = np.median(d)
        d = np.where(d < short_fraction * glob, glob, d)
        size = min(window, d.size) | 1
        return median_filter(d, size=size, mode="mirror") if d.size > 1 else d.copy()

    # --- spurious pulses (iterate: a burst of several spurious pulses is removed one layer at a time)
    for _ in range(64):
        d = np.diff(pulses).astype(float)
        exp = expected(pulses)
        short = np.flatnonzero(d < short_fraction * exp)
        if short.size == 0:
            break
        # decide only well-separated short intervals this round: each decision looks at pulses j-1 .. j+2,
        # which must not be dropped by another decision of the same round
        short = short[np.concatenate(([True], np.diff(short) > 2))]
        j = short
        ext = np.concatenate(([pulses[0] - exp[0]], pulses, [pulses[-1] + exp[-1]]))  # padded with virtual pulses
        # candidate A: drop pulse j+1 -> interval pulses[j+2]-pulses[j]; candidate B: drop pulse j -> pulses[j+1]-pulses[j-1]
        gap_a = ext[j + 3] - ext[j + 1]
        gap_b = ext[j + 2] - ext[j]
        e = exp[j]
        # distance from a whole number of intervals, plus a small penalty for needing a missed pulse as well
        k_a = np.maximum(np.round(gap_a / e), 1)
        k_b = np.maximum(np.round(gap_b / e), 1)
        err_a = np.abs(gap_a / e - k_a) + 0.2 * (k_a - 1)
        err_b = np.abs(gap_b / e - k_b) + 0.2 * (k_b - 1)
        drop = np.where(err_a <= err_b, j + 1, j)
        spurious.extend(int(v) for v in pulses[drop])
        pulses = np.delete(pulses, drop)
        if pulses.size < 3:
            break

    # --- missed pulses
    missed: list[int] = []
    if pulses.size >= 2:
        d = np.diff(pulses).astype(float)
        exp = expected(pulses)
        k = np.maximum(np.round(d / exp).astype(np.int64), 1)
        gaps = np.flatnonzero(k >= 2)
        if gaps.size:
            reps = k[gaps] - 1
            starts = np.repeat(pulses[gaps], reps)
            steps = np.repeat(d[gaps] / k[gaps], reps)
            within = np.arange(reps.sum()) - np.repeat(np.cumsum(reps) - reps, reps) + 1
            inserted = np.round(starts + steps * within).astype(np.int64)
            missed = [int(v) for v in inserted]
            pulses = np.sort(np.concatenate((pulses, inserted)))
    return pulses, missed, sorted(spurious)


def crank_angle(
    n_samples: int,
    index_samples: np.ndarray,
    speed_rpm: np.ndarray | None = None,
    fs: float = FS,
    *,
    index_angle_rad: float = 0.0,
    sample_offset: int = 0,
    clean: bool = True,
    nonpositive: str = "raise",
) -> CrankAngle:
    """Crank angle and revolution number for every sample.

    Parameters
    ----------
    n_samples : int
        Number of samples to compute (samples ``sample_offset .. sample_offset + n_samples - 1``).
    index_samples : array of int
        Absolute sample indices of the index pulses (one per crank revolution), for the whole recording.
    speed_rpm : array of float, shape (n_samples,), optional
        Measured crank speed (rpm) of the same samples. If given, the angle between two pulses advances
        in proportion to the integrated speed (and is re-normalised so each interval spans exactly 2 pi);
        otherwise linearly in time.
    fs : float
        Sample rate (Hz).
    index_angle_rad : float
        Crank angle at the index pulse (rad).
    sample_offset : int
        Absolute index of the first sample computed.
    clean : bool
        Repair missed and spurious pulses (:func:`clean_index_pulses`) first.
    nonpositive : {"raise", "linear"}
        With ``speed_rpm`` not all positive (a zero, a negative or a NaN speed): raise AnalysisError (a NaN speed
        alone gives NaN angles), or fall back to the linear angle (``speed_weighted`` False).

    Returns
    -------
    CrankAngle

    Notes
    -----
    Before the first and after the last pulse the angle is extrapolated: with ``speed_rpm`` by integrating
    the speed, otherwise with the rate of the first / last pulse interval.
    """
    if n_samples < 0:
        raise AnalysisError("n_samples must be >= 0")
    raw = np.asarray(index_samples, dtype=np.int64)
    if clean:
        pulses, missed, spurious = clean_index_pulses(raw)
    else:
        pulses, missed, spurious = np.sort(raw), [], []
    if pulses.size < 2:
        raise AnalysisError(f"need at least 2 index pulses to define a crank angle, got {pulses.size}; record longer")
    k = np.arange(pulses.size, dtype=float)
    pulse_angle = index_angle_rad + TWO_PI * k
    if speed_rpm is None:
        samples = np.arange(sample_offset, sample_offset + n_samples, dtype=np.int64)
        angle = np.interp(samples, pulses, pulse_angle)
        slope_first = TWO_PI / (pulses[1] - pulses[0])
        slope_last = TWO_PI / (pulses[-1] - pulses[-2])
        before = samples < pulses[0]
        after = samples > pulses[-1]
        angle[before] = pulse_angle[0] - (pulses[0] - samples[before]) * slope_first
        angle[after] = pulse_angle[-1] + (samples[after] - pulses[-1]) * slope_last
    else:
        speed = np.asarray(speed_rpm, dtype=float)
        if speed.shape != (n_samples,):
            raise AnalysisError(f"speed_rpm must have one value per sample ({n_samples}), got shape {speed.shape}")
        last = sample_offset + n_samples - 1
        inside = (pulses >= sample_offset) & (pulses <= last) if n_samples else np.zeros(pulses.size, bool)
        p_in = pulses[inside]
        compiled = kernel.speed_angle(speed, fs, p_in - sample_offset, pulse_angle[inside], index_angle_rad,
                                      pulses.size - 1) if p_in.size else None
        if nonpositive == "linear" and (compiled is kernel.NOT_POSITIVE or compiled is None and not np.all(speed > 0)):
            return replace(crank_angle(n_samples, pulses, None, fs, index_angle_rad=index_angle_rad,
                                       sample_offset=sample_offset, clean=False),
                           missed_pulses=missed, spurious_pulses=spurious)
        if compiled is not None and compiled is not kernel.NOT_POSITIVE:  # the numpy path's values, in two passes
            return _crank(compiled[0], compiled[1], pulses, missed, spurious, fs, sample_offset, index_angle_rad,
                          speed_weighted=True)
        if np.any(speed <= 0):
            raise AnalysisError("speed_rpm must be positive for speed-weighted crank angle; use linear interpolation")
        if p_in.size < 1:
            raise AnalysisError("speed-weighted crank angle needs at least one index pulse inside the samples")
        # integrated angle from the speed (rad), trapezoid-free cumulative sum: phi[n] = sum speed[<n] * dt
        # (in place: the per-sample passes are most of the pipeline's own cost)
        rad_per_sample = speed * (TWO_PI / 60.0)
        rad_per_sample /= fs
        phi = np.empty(n_samples)
        phi[0] = 0.0
        np.cumsum(rad_per_sample[:-1], out=phi[1:])
        phi_p = phi[p_in - sample_offset]
        ang_p = pulse_angle[inside]
        angle = np.interp(phi, phi_p, ang_p)
        if np.isfinite(phi[-1]):  # phi never decreases (positive steps): before / after are a head and a tail
            before = slice(0, int(np.searchsorted(phi, phi_p[0], side="left")))
            after = slice(int(np.searchsorted(phi, phi_p[-1], side="right")), n_samples)
        else:
            before, after = phi < phi_p[0], phi > phi_p[-1]
        angle[before] = ang_p[0] - (phi_p[0] - phi[before])
        angle[after] = ang_p[-1] + (phi[after] - phi_p[-1])
    turns = angle - index_angle_rad
    turns /= TWO_PI
    turns += 1e-9
    revolution = np.floor(turns, out=turns).astype(np.int64)
    np.maximum(revolution, -1, out=revolution)
    np.minimum(revolution, pulses.size - 1, out=revolution)
    return _crank(angle, revolution, pulses, missed, spurious, fs, sample_offset, index_angle_rad,
                  speed_weighted=speed_rpm is not None)


def _crank(angle: np.ndarray, revolution: np.ndarray, pulses: np.ndarray, missed: list, spurious: list, fs: float,
           sample_offset: int, index_angle_rad: float, *, speed_weighted: bool) -> CrankAngle:
    return CrankAngle(
        angle_rad=angle,
        revolution=revolution,
        index_samples=pulses,
        missed_pulses=missed,
        spurious_pulses=spurious,
        speed_rpm_per_rev=60.0 * fs / np.diff(pulses).astype(float),
        sample_offset=int(sample_offset),
        fs=float(fs),
        index_angle_rad=float(index_angle_rad),
        speed_weighted=speed_weighted,
    )


def crank_angle_at(
    samples: np.ndarray,
    index_samples: np.ndarray,
    fs: float = FS,
    *,
    index_angle_rad: float = 0.0,
    clean: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Linear-interpolation crank angle (rad) and revolution at arbitrary absolute sample indices.

    Same values as ``crank_angle(...)`` without a speed signal, without building per-sample arrays: use it to
    annotate sparse events (impacts) of a long, chunked recording.
    """
    pulses = clean_index_pulses(index_samples)[0] if clean else np.sort(np.asarray(index_samples, dtype=np.int64))
    if pulses.size < 2:
        raise AnalysisError(f"need at least 2 index pulses to define a crank angle, got {pulses.size}; record longer")
    s = np.asarray(samples, dtype=np.int64)
    pulse_angle = index_angle_rad + TWO_PI * np.arange(pulses.size, dtype=float)
    angle = np.interp(s, pulses, pulse_angle)
    before, after = s < pulses[0], s > pulses[-1]
    angle[before] = pulse_angle[0] - (pulses[0] - s[before]) * (TWO_PI / (pulses[1] - pulses[0]))
    angle[after] = pulse_angle[-1] + (s[after] - pulses[-1]) * (TWO_PI / (pulses[-1] - pulses[-2]))
    rev = np.clip(np.floor((angle - index_angle_rad) / TWO_PI + 1e-9).astype(np.int64), -1, pulses.size - 1)
    return angle, rev


@dataclass
class CycleTable:
    """A signal resampled per revolution onto a crank-angle grid.

    Attributes
    ----------
    angle_deg : ndarray, shape (n_bins,)
        Crank angle of the grid points relative to the revolution start (deg, 0 .. 360).
    revolutions : ndarray of int, shape (n_rev,)
        Revolution number of each row.
    matrix : ndarray, shape (n_rev, n_bins)
        Signal of each complete revolution at the grid angles.
    mean, std, median : ndarray, shape (n_bins,)
        Cycle average, cycle-to-cycle spread (sample std, ddof=1 when n_rev > 1), cycle median.
    """

    angle_deg: np.ndarray
    revolutions: np.ndarray
    matrix: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    median: np.ndarray

    @property
    def n_revolutions(self) -> int:
        return int(self.revolutions.size)


def resample_to_angle(
    signal: np.ndarray,
    angle_rad: np.ndarray | CrankAngle,
    n_bins: int = 900,
    *,
    origin_rad: float | None = None,
) -> CycleTable:
    """Resample a signal per revolution onto a uniform crank-angle grid (linear interpolation).

    Parameters
    ----------
    signal : array, shape (n,)
        Any channel sampled on the same clock as ``angle_rad``.
    angle_rad : array, shape (n,), or CrankAngle
        Unwrapped, non-decreasing crank angle of each sample (rad).
    n_bins : int
        Grid points per revolution (900 -> 0.4 deg, about one sample at 277 rpm).
    origin_rad : float, optional
        Angle at which a revolution starts; default the index angle of a ``CrankAngle`` (else 0).
        Revolution ``r`` covers ``[origin + 2 pi r, origin + 2 pi (r + 1))``.

    Returns
    -------
    CycleTable
        Only revolutions completely covered by the samples are included.
    """
    if isinstance(angle_rad, CrankAngle):
        if origin_rad is None:
            origin_rad = angle_rad.index_angle_rad
        angle = angle_rad.angle_rad
    else:
        angle = np.asarray(angle_rad, dtype=float)
    origin = 0.0 if origin_rad is None else float(origin_rad)
    x = np.asarray(signal, dtype=float)
    if x.shape != angle.shape:
        raise AnalysisError(f"signal and angle must have the same shape, got {x.shape} and {angle.shape}")
    if n_bins < 2:
        raise AnalysisError("n_bins must be >= 2")
    grid = np.arange(n_bins) / n_bins
    if angle.size < 2:
        revs = np.zeros(0, dtype=np.int64)
    else:
        first = int(np.ceil((angle[0] - origin) / TWO_PI - 1e-9))
        last = int(np.floor((angle[-1] - origin) / TWO_PI + 1e-9)) - 1  # the revolution must end inside
        revs = np.arange(first, last + 1, dtype=np.int64)
    if revs.size == 0:
        empty = np.full(n_bins, np.nan)
        return CycleTable(np.degrees(TWO_PI * grid), revs, np.zeros((0, n_bins)), empty, empty.copy(), empty.copy())
    targets = origin + TWO_PI * (revs[:, None] + grid[None, :])
    matrix = np.interp(targets.ravel(), angle, x).reshape(revs.size, n_bins)
    mean = matrix.mean(axis=0)
    std = matrix.std(axis=0, ddof=1) if revs.size > 1 else np.zeros(n_bins)
    median = np.median(matrix, axis=0)
    return CycleTable(np.degrees(TWO_PI * grid), revs, matrix, mean, std, median)


def cycle_profile_at(profile: np.ndarray, angle_rad: np.ndarray, *, origin_rad: float = 0.0) -> np.ndarray:
    """Evaluate a per-revolution profile (n_bins over 0..2 pi) at arbitrary crank angles (periodic interp).

    Use e.g. ``cycle_profile_at(table.median, crank.angle_rad)`` as a baseline for :func:`detect_impacts`.
    """
    prof = np.asarray(profile, dtype=float)
    n = prof.size
    phase = np.mod(np.asarray(angle_rad, dtype=float) - origin_rad, TWO_PI) / TWO_PI * n
    xp = np.arange(n + 1)
    fp = np.concatenate((prof, prof[:1]))
    return np.interp(phase, xp, fp)


def per_revolution_reduce(signal: np.ndarray, crank: CrankAngle) -> dict[str, np.ndarray]:
    """Min, max, mean and sample count of a signal over each complete revolution in ``crank``.

    Revolutions cut by the start or end of the samples are left out. Vectorised with ``ufunc.reduceat``.

    Returns
    -------
    dict with ``revolution``, ``start`` (absolute sample), ``n``, ``min``, ``max``, ``mean``.
    """
    x = np.asarray(signal, dtype=float)
    if x.shape != crank.angle_rad.shape:
        raise AnalysisError(f"signal has shape {x.shape}, crank angle {crank.angle_rad.shape}")
    p = crank.index_samples - crank.sample_offset
    p = p[(p >= 0) & (p <= x.size)]
    if p.size < 2:
        z = np.zeros(0)
        return {"revolution": z.astype(np.int64), "start": z.astype(np.int64), "n": z.astype(np.int64),
                "min": z, "max": z, "mean": z}
    starts = p[:-1]
    n = np.diff(p)
    mx = np.maximum.reduceat(x, starts)
    mn = np.minimum.reduceat(x, starts)
    sm = np.add.reduceat(x, starts)
    # reduceat of the last start runs to the end of the array: correct it with the exact segment
    last = slice(starts[-1], p[-1])
    mx[-1], mn[-1], sm[-1] = x[last].max(), x[last].min(), x[last].sum()
    return {
        "revolution": crank.revolution[starts],
        "start": starts + crank.sample_offset,
        "n": n,
        "min": mn,
        "max": mx,
        "mean": sm / n,
    }
