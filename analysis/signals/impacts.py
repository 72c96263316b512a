"""Impact detection in the follower acceleration near the clearance joint.

Method (docs/analysis.md):

1. optional baseline subtraction (the model's ideal-joint acceleration, or the cycle median over crank angle);
2. zero-phase Butterworth high-pass (``scipy.signal.butter`` + ``sosfiltfilt``) that removes the smooth
   ideal-joint curve (harmonics of the crank frequency, < ~150 Hz) and keeps the impact ringing (~1-3 kHz);
3. envelope = RMS of the high-passed signal over ~1.25 ms (short-time energy; bridges the zero crossings
   of the ringing and averages the noise down);
4. robust noise level sigma = 1.4826 * MAD of the high-passed signal, re-estimated with the samples near
   loud bursts (> 5 sigma) masked out (bursts can cover ~20 % of the samples at 554 rpm); raised to the RMS
   of the samples away from loud ones if that is larger (heavy-tailed noise);
5. ``scipy.signal.find_peaks`` on the envelope with height and prominence >= k * sigma and a refractory
   distance (one ringing burst = one impact);
6. with the ideal-joint peak acceleration (``ImpactParams.ideal_peak_m_s2``; the pipeline gives it): only
   bursts whose excess over the baseline reaches ``min_excess_fraction`` x that peak (an impact is a transient
   on the rigid-body acceleration scale, not any ripple above the noise). Without it: step 5 alone.

Streaming: :class:`ImpactStream` / :func:`detect_impacts_chunked` process a long signal in chunks with an
overlap and give the same impacts as :func:`detect_impacts` on the whole array, because every step depends
on data within ``overlap_s`` of a sample only and the noise level is taken from a fixed calibration window
(the first ``noise_window_s`` seconds) in both paths.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Iterable, Iterator

import numpy as np
import pandas as pd
from scipy import ndimage, signal

from labrig.analysis.signals.cycles import FS, TWO_PI, CrankAngle
from labrig.errors import AnalysisError
from labrig.rig import DEFAULT_SPEED_RPM

MAD_TO_SIGMA = 1.482602218505602  # 1 / Phi^-1(3/4): MAD of a normal distribution -> standard deviation

IMPACT_COLUMNS = ("t_s", "sample", "revolution", "crank_angle_deg", "peak_m_s2", "prominence_m_s2", "envelope_m_s2",
                  "excess_m_s2")


@dataclass(frozen=True)
class ImpactParams:
    """Parameters of :func:`detect_impacts`.

    Attributes
    ----------
    highpass_hz : float or None
        Corner of the zero-phase Butterworth high-pass (Hz); ``None`` skips filtering (then give a baseline).
        700 Hz: above the coupler's bending modes (steel-5mm 81 / 323 Hz, the flexible couplers lower), which
        ring for tens of ms after an impact and while the journal stays in contact (at 300 Hz the second mode
        passed and made bursts at 20-80 deg crank in simulated 415/554 rpm sessions); the impact itself is a
        contact shorter than one sample, i.e. broadband up to the DAQ's ~1.6 kHz anti-alias corner.
    filter_order : int
        Butterworth order (applied forwards and backwards by sosfiltfilt: effective order doubles).
    envelope_s : float
        Window of the RMS envelope sqrt(moving mean of hp^2) (s).
    threshold_sigma : float
        Minimum envelope height as a multiple of the robust noise sigma (the RMS envelope of white noise
        is ~1 sigma; with a 5-sample window P(env > 4 sigma) = P(chi2_5 > 80) ~ 1e-15 per sample).
    prominence_sigma : float
        Minimum prominence as a multiple of the robust noise sigma.
    min_height_m_s2 : float
        Absolute floor of the height threshold (m/s^2), guards against a near-zero noise estimate.
    refractory_s : float
        Minimum separation of two impacts (s); find_peaks keeps the larger of two closer peaks.
    min_width_s : float
        Minimum width of the envelope peak at half prominence (s); 0 disables the test.
    min_relative_prominence : float
        Minimum prominence / height of the envelope peak: a new impact rises from (near) the noise floor,
        a bump in the decaying ringing tail of a larger impact does not.
    noise_m_s2 : float or None
        Fixed noise sigma (m/s^2); ``None`` estimates it (MAD) from the first ``noise_window_s`` seconds.
    noise_window_s : float
        Length of the noise calibration window (s) at the start of the signal.
    peak_window_s : float
        Half-width of the window in which the raw peak ``peak_m_s2`` is searched (s).
    locate : {"onset", "peak"}
        Where an impact is placed. ``"onset"`` (default): the start of the ringing burst — walking back from
        the envelope maximum to where the envelope last rose through ``max(height, onset_fraction * peak)``,
        then the first sample there with |hp| above that level. A clearance impact is a contact onset
        followed within a few ms by rebounds / a growing follower ringing whose maximum comes later (at
        415 rpm, 0.5 mm the envelope maximum lags the first contact by 6.6 ms in the simulator), so the
        onset is the physical impact instant. ``"peak"``: the largest |hp| at the envelope maximum.
    onset_fraction : float
        Level of the onset search as a fraction of the envelope peak (see ``locate``).
    ideal_peak_m_s2 : float or None
        Peak |a| of the ideal-joint (rigid-body) sensor-axis acceleration for the session's conditions (m/s^2),
        the scale of the impact definition (an impact is a spike that stands out of the ideal-joint curve by a
        sizeable fraction of that curve's own peak; ``response.visible_impacts`` uses 1.0 x). ``None``
        (default, no model): no such test, only the noise thresholds above — every transient 4 sigma above
        the noise counts, including small deterministic ripple (stick-slip of the journal in the sleeve).
    min_excess_fraction : float
        With ``ideal_peak_m_s2``: a detection is kept only if its excess — max |residual| over the burst, from
        ``peak_window_s`` before the onset to ``peak_window_s`` after the envelope peak — reaches
        ``max(threshold_sigma * sigma, min_excess_fraction * ideal_peak_m_s2)``. The residual is
        ``accel - baseline`` when a baseline (the ideal-joint curve at the crank angle) is given — the same
        quantity the impact definition measures — else the high-passed signal, which keeps only the part of a
        spike above ``highpass_hz`` and so under-reads slow spikes (give the baseline where a model exists).
        0.85: see docs/analysis.md §2 (physical argument and sensitivity scan).
    """

    highpass_hz: float | None = 700.0
    filter_order: int = 4
    envelope_s: float = 0.00125
    threshold_sigma: float = 4.0
    prominence_sigma: float = 3.0
    min_height_m_s2: float = 1.0
    refractory_s: float = 0.010
    min_width_s: float = 0.0
    min_relative_prominence: float = 0.5
    noise_m_s2: float | None = None
    noise_window_s: float = 10.0
    peak_window_s: float = 0.002
    locate: str = "onset"
    onset_fraction: float = 0.5
    ideal_peak_m_s2: float | None = None
    min_excess_fraction: float = 0.85

    def context_samples(self, fs: float) -> int:
        """Samples of context each side of a sample on which its detection depends (for chunk overlap)."""
        return int(np.ceil(fs * max(0.25, 6 * self.refractory_s + 4 * self.envelope_s + 2 * self.peak_window_s)))


@dataclass
class ImpactTable:
    """Detected impacts (one row per impact), columns as numpy arrays.

    ``t_s`` (s, absolute sample / fs), ``sample`` (absolute index), ``revolution`` (-1 if no crank angle),
    ``crank_angle_deg`` (0..360, NaN if no crank angle), ``peak_m_s2`` (max |raw acceleration| near the
    impact), ``prominence_m_s2`` (envelope prominence above the high-passed baseline), ``envelope_m_s2``,
    ``excess_m_s2`` (max |accel - baseline| over the burst, or max |high-passed| without a baseline).
    Also: ``noise_m_s2`` (sigma used), ``n_samples`` and ``sample_offset`` of the analysed signal.
    """

    t_s: np.ndarray
    sample: np.ndarray
    revolution: np.ndarray
    crank_angle_deg: np.ndarray
    peak_m_s2: np.ndarray
    prominence_m_s2: np.ndarray
    envelope_m_s2: np.ndarray
    excess_m_s2: np.ndarray
    noise_m_s2: float = float("nan")
    fs: float = FS

    def __len__(self) -> int:
        return int(self.sample.size)

    def to_frame(self) -> pd.DataFrame:
        return pd.DataFrame({c: getattr(self, c) for c in IMPACT_COLUMNS})

    def to_records(self) -> np.recarray:
        return self.to_frame().to_records(index=False)

    def take(self, mask_or_idx: np.ndarray) -> "ImpactTable":
        return replace(self, **{c: getattr(self, c)[mask_or_idx] for c in IMPACT_COLUMNS})

    @classmethod
    def empty(cls, fs: float = FS, noise_m_s2: float = float("nan")) -> "ImpactTable":
        z = np.zeros(0)
        zi = np.zeros(0, dtype=np.int64)
        return cls(z, zi, zi.copy(), z.copy(), z.copy(), z.copy(), z.copy(), z.copy(), noise_m_s2, fs)

    @classmethod
    def concatenate(cls, tables: list["ImpactTable"]) -> "ImpactTable":
        if not tables:
            return cls.empty()
        kw = {c: np.concatenate([getattr(t, c) for t in tables]) for c in IMPACT_COLUMNS}
        return cls(**kw, noise_m_s2=tables[0].noise_m_s2, fs=tables[0].fs)

    def per_revolution_counts(self, revolutions: np.ndarray) -> pd.Series:
        """Number of impacts in each of the given revolutions (revolutions without impacts count 0)."""
        revs = np.asarray(revolutions, dtype=np.int64)
        counts = pd.Series(self.revolution).value_counts()
        return pd.Series(counts.reindex(revs, fill_value=0).to_numpy(), index=pd.Index(revs, name="revolution"),
                         name="n_impacts")


@lru_cache(maxsize=32)
def _highpass_sos(highpass_hz: float, order: int, fs: float) -> np.ndarray:
    if not 0 < highpass_hz < fs / 2:
        raise AnalysisError(f"highpass_hz must be between 0 and fs/2 = {fs / 2:.0f} Hz, got {highpass_hz}")
    return signal.butter(order, highpass_hz, btype="highpass", fs=fs, output="sos")


def highpass(accel_m_s2: np.ndarray, fs: float = FS, params: ImpactParams = ImpactParams()) -> np.ndarray:
    """Zero-phase Butterworth high-pass of the acceleration (identity if ``params.highpass_hz`` is None)."""
    x = np.asarray(accel_m_s2, dtype=float)
    if params.highpass_hz is None:
        return x - np.median(x) if x.size else x
    sos = _highpass_sos(float(params.highpass_hz), int(params.filter_order), float(fs))
    default_padlen = 3 * (2 * sos.shape[0] + 1)  # scipy's default for sosfiltfilt
    return signal.sosfiltfilt(sos, x, padlen=min(default_padlen, max(x.size - 1, 0)))


def robust_sigma(x: np.ndarray) -> float:
    """Robust standard deviation, 1.4826 * median(|x - median(x)|)."""
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return float("nan")
    return float(MAD_TO_SIGMA * np.median(np.abs(x - np.median(x))))


def estimate_noise(accel_m_s2: np.ndarray, fs: float = FS, params: ImpactParams = ImpactParams(), *,
                   baseline: np.ndarray | None = None) -> float:
    """Noise sigma (m/s^2) of the high-passed acceleration over the first ``params.noise_window_s`` seconds."""
    n = min(np.asarray(accel_m_s2).size, max(int(round(params.noise_window_s * fs)), 1))
    x = np.asarray(accel_m_s2[:n], dtype=float)
    if baseline is not None:
        x = x - np.asarray(baseline[:n], dtype=float)
    hp = highpass(x, fs, params)
    sigma = robust_sigma(hp)
    # the ringing bursts inflate the MAD by the fraction of samples they cover (up to ~20 % at 554 rpm):
    # mask everything within +-refractory of a sample above 5 sigma and re-estimate (twice)
    dil = 2 * max(int(round(params.refractory_s * fs)), 1) + 1
    for _ in range(2):
        if not np.isfinite(sigma) or sigma <= 0:
            break
        loud = ndimage.maximum_filter1d((np.abs(hp) > 5.0 * sigma).astype(np.uint8), size=dil) > 0
        quiet = hp[~loud]
        if quiet.size < max(100, hp.size // 5):
            break
        # a sample of Gaussian noise truncated by the mask loses almost nothing at 5 sigma: no correction needed
        sigma = robust_sigma(quiet)
    # the MAD underestimates the RMS of heavy-tailed noise (Laplace: by 27 %), which would put the thresholds
    # too low: also take the RMS of the samples away from anything above 6 sigma (+-3 ms), and use the larger
    if np.isfinite(sigma) and sigma > 0:
        dil_rms = 2 * max(int(round(0.003 * fs)), 1) + 1
        loud = ndimage.maximum_filter1d((np.abs(hp) > 6.0 * sigma).astype(np.uint8), size=dil_rms) > 0
        quiet = hp[~loud]
        if quiet.size >= max(100, hp.size // 5):
            sigma = max(sigma, float(np.sqrt(np.mean((quiet - np.median(quiet)) ** 2))))
    return sigma


def _detect_core(x: np.ndarray, fs: float, params: ImpactParams, noise: float,
                 raw_residual: bool = False) -> tuple[np.ndarray, ...]:
    """Impacts of an in-memory residual signal ``x`` (baseline already removed): local indices and values.

    ``raw_residual``: ``x`` is ``accel - baseline`` (the excess is measured on it, else on the high-pass)."""
    hp = highpass(x, fs, params)
    mag = np.abs(hp)
    env_n = max(int(round(params.envelope_s * fs)), 1)
    # RMS envelope (short-time energy detector): sums the burst energy over ~1 ms, noise averages down
    if env_n > 1:
        env = ndimage.uniform_filter1d(hp * hp, size=env_n, mode="nearest")
        np.sqrt(np.maximum(env, 0.0, out=env), out=env)  # the running mean can round to -1e-13 after a big step
    else:
        env = mag
    height = max(params.threshold_sigma * noise, params.min_height_m_s2)
    distance = max(int(round(params.refractory_s * fs)), 1)
    wlen = 2 * distance + 1
    scaled = params.ideal_peak_m_s2 is not None
    peaks, props = signal.find_peaks(
        env,
        height=height,
        prominence=max(params.prominence_sigma * noise, params.min_height_m_s2),
        # with a rigid-body scale the refractory is applied after the excess test (below), so that a ripple
        # that is no impact cannot suppress a soft impact next to it
        distance=None if scaled else distance,
        wlen=wlen,
        width=max(params.min_width_s * fs, 0.0) if params.min_width_s > 0 else None,
        rel_height=0.5,
    )
    rel = props["prominences"] >= params.min_relative_prominence * props["peak_heights"]
    peaks = peaks[rel]
    props = {k: v[rel] for k, v in props.items()}
    slow = np.zeros(0, dtype=np.intp)  # impacts seen in the residual itself, with too little energy above the high-pass
    if scaled:
        floor = max(params.threshold_sigma * noise, params.min_excess_fraction * float(params.ideal_peak_m_s2))
        if peaks.size:
            big = _raw_peaks(x if raw_residual else hp, peaks, fs, params, peaks) >= floor
            peaks, props = peaks[big], {k: v[big] for k, v in props.items()}
        if raw_residual:
            # a soft impact (flexible coupler, small clearance) rises above the rigid-body curve by the same
            # scale but mostly below the high-pass corner: take residual peaks at that scale as impacts too
            rp = signal.find_peaks(np.abs(x), height=floor, distance=distance)[0]
            if peaks.size:
                rp = rp[np.min(np.abs(rp[:, None] - peaks[None, :]), axis=1) > distance]
            if rp.size:
                slow = rp
                prom_rp = signal.peak_prominences(np.abs(x), rp, wlen=wlen)[0]
                order = np.argsort(np.concatenate((peaks, rp)), kind="stable")
                props = {"peak_heights": np.concatenate((props["peak_heights"], env[rp]))[order],
                         "prominences": np.concatenate((props["prominences"], prom_rp))[order]}
                peaks = np.concatenate((peaks, rp))[order]
        if peaks.size > 1:  # the refractory among the impacts: find_peaks' distance rule on the survivors only
            sparse = np.zeros_like(env)
            sparse[peaks] = np.maximum(props["peak_heights"], 1e-12)
            keep = np.isin(peaks, signal.find_peaks(sparse, distance=distance)[0])
            peaks, props = peaks[keep], {k: v[keep] for k, v in props.items()}
    # the sample of the impact: the largest |hp| inside the envelope window around the envelope peak
    if peaks.size:
        half = env_n // 2
        offs = np.arange(-half - 1, half + 2)
        cand = np.clip(peaks[:, None] + offs[None, :], 0, mag.size - 1)
        peaks_fine = cand[np.arange(peaks.size), np.argmax(mag[cand], axis=1)]
        if params.locate == "onset":
            peaks_fine = _burst_onsets(env, mag, peaks, props["peak_heights"], height, distance, half, params)
        elif params.locate != "peak":
            raise AnalysisError(f"ImpactParams.locate must be 'onset' or 'peak', got {params.locate!r}")
    else:
        peaks_fine = peaks
    if slow.size and peaks.size:
        is_slow = np.isin(peaks, slow)
        peaks_fine = np.where(is_slow, peaks, peaks_fine)  # a slow spike is dated at its own peak
    prom, heights = props["prominences"], props["peak_heights"]
    excess = _raw_peaks(x if raw_residual else hp, peaks_fine, fs, params, peaks)
    if params.ideal_peak_m_s2 is not None and peaks.size:
        # an impact is a transient on the scale of the rigid-body acceleration, not any ripple above the noise
        floor = max(params.threshold_sigma * noise, params.min_excess_fraction * float(params.ideal_peak_m_s2))
        big = excess >= floor
        peaks_fine, prom, heights, peaks, excess = peaks_fine[big], prom[big], heights[big], peaks[big], excess[big]
    return peaks_fine, prom, heights, peaks, excess


def _burst_onsets(env: np.ndarray, mag: np.ndarray, peaks: np.ndarray, heights: np.ndarray, height: float,
                  distance: int, half: int, params: ImpactParams) -> np.ndarray:
    """Start of each ringing burst: walk back from the envelope peak (at most ``distance`` samples, never past
    the previous peak) to the last sample below ``max(height, onset_fraction * peak)``; the onset is the first
    sample from there (minus the envelope half-window) whose |hp| exceeds that level (vectorised)."""
    level = np.maximum(height, params.onset_fraction * heights)
    back = np.arange(distance, -1, -1)  # offsets p - distance .. p
    idx = peaks[:, None] - back[None, :]
    prev = np.concatenate(([-1], peaks[:-1]))
    valid = (idx > prev[:, None]) & (idx >= 0)
    below = (env[np.clip(idx, 0, env.size - 1)] < level[:, None]) & valid
    # last "below" position before the peak (column index), else the first valid column
    has = below.any(axis=1)
    last_below = np.where(has, below.shape[1] - 1 - np.argmax(below[:, ::-1], axis=1), np.argmax(valid, axis=1) - 1)
    rise = peaks - back[np.clip(last_below + 1, 0, back.size - 1)]  # first sample at/above the level
    start = np.maximum(np.maximum(rise - half - 1, prev + 1), 0)
    win = np.arange(2 * half + 3)
    cand = np.minimum(start[:, None] + win[None, :], peaks[:, None])
    above = mag[cand] > level[:, None]
    first = np.where(above.any(axis=1), cand[np.arange(peaks.size), np.argmax(above, axis=1)], rise)
    return first.astype(np.int64)


def _raw_peaks(accel: np.ndarray, local_idx: np.ndarray, fs: float, params: ImpactParams,
               env_peak_idx: np.ndarray | None = None) -> np.ndarray:
    """max |accel| from ``peak_window_s`` before each impact sample to ``peak_window_s`` after its envelope
    peak (the whole burst; vectorised)."""
    if local_idx.size == 0:
        return np.zeros(0)
    w = max(int(round(params.peak_window_s * fs)), 0)
    hi_idx = local_idx if env_peak_idx is None else np.maximum(env_peak_idx, local_idx)
    span = int((hi_idx - local_idx).max()) + 2 * w + 1
    offs = np.arange(span)
    lo = local_idx - w
    cand = lo[:, None] + offs[None, :]
    ok = cand <= (hi_idx + w)[:, None]
    cand = np.clip(np.where(ok, cand, local_idx[:, None]), 0, accel.size - 1)
    return np.abs(accel[cand]).max(axis=1)


def _annotate(table: ImpactTable, crank: CrankAngle | None) -> ImpactTable:
    if crank is None or len(table) == 0:
        return table
    return annotate_impacts(table, crank)


def annotate_impacts(table: ImpactTable, crank: CrankAngle) -> ImpactTable:
    """Fill ``revolution`` and ``crank_angle_deg`` of impacts from a crank angle covering their samples."""
    if len(table) == 0:
        return table
    return replace(table, revolution=crank.revolution_at(table.sample).astype(np.int64),
                   crank_angle_deg=crank.crank_angle_deg_at(table.sample))


def detect_impacts(
    accel_m_s2: np.ndarray,
    fs: float = FS,
    *,
    crank: CrankAngle | None = None,
    baseline: np.ndarray | None = None,
    params: ImpactParams = ImpactParams(),
    sample_offset: int = 0,
) -> ImpactTable:
    """Detect impacts in a follower acceleration signal held in memory.

    Parameters
    ----------
    accel_m_s2 : array, shape (n,)
        Follower acceleration (m/s^2).
    fs : float
        Sample rate (Hz).
    crank : CrankAngle, optional
        Crank angle covering the samples (``crank.sample_offset == sample_offset`` typically); gives each
        impact a revolution and a crank angle.
    baseline : array, shape (n,), optional
        Smooth ideal-joint acceleration (model, or cycle median via ``cycles.cycle_profile_at``) subtracted first.
    params : ImpactParams
    sample_offset : int
        Absolute sample index of ``accel_m_s2[0]``.

    Returns
    -------
    ImpactTable
    """
    accel = np.asarray(accel_m_s2, dtype=float)
    if accel.ndim != 1:
        raise AnalysisError(f"accel_m_s2 must be 1-D, got shape {accel.shape}")
    if baseline is not None:
        baseline = np.asarray(baseline, dtype=float)
        if baseline.shape != accel.shape:
            raise AnalysisError(f"baseline shape {baseline.shape} differs from the acceleration's {accel.shape}")
    if accel.size < 16:
        return ImpactTable.empty(fs)
    noise = params.noise_m_s2 if params.noise_m_s2 is not None else estimate_noise(accel, fs, params, baseline=baseline)
    x = accel - baseline if baseline is not None else accel
    idx, prom, env, env_pk, excess = _detect_core(x, fs, params, noise, raw_residual=baseline is not None)
    table = ImpactTable(
        t_s=(idx + sample_offset) / fs,
        sample=(idx + sample_offset).astype(np.int64),
        revolution=np.full(idx.size, -1, dtype=np.int64),
        crank_angle_deg=np.full(idx.size, np.nan),
        peak_m_s2=_raw_peaks(accel, idx, fs, params, env_pk),
        prominence_m_s2=prom,
        envelope_m_s2=env,
        excess_m_s2=excess,
        noise_m_s2=float(noise),
        fs=float(fs),
    )
    return _annotate(table, crank)


class ImpactStream:
    """Chunked impact detection giving the same impacts as :func:`detect_impacts` on the whole signal.

    Feed consecutive chunks with :meth:`push` (and matching baseline chunks if used); each call returns the
    impacts that are final. :meth:`finish` returns the rest. The noise sigma comes from ``params.noise_m_s2``
    or, like the in-memory path, from the first ``params.noise_window_s`` seconds (buffered until available).

    Parameters
    ----------
    fs : float
    params : ImpactParams
    overlap_s : float, optional
        Context kept on each side of the emitted region; default ``params.context_samples(fs) / fs``.
    sample_offset : int
        Absolute index of the first sample pushed.
    """

    def __init__(self, fs: float = FS, params: ImpactParams = ImpactParams(), *, overlap_s: float | None = None,
                 sample_offset: int = 0) -> None:
        self.fs = float(fs)
        self.params = params
        self.overlap = int(np.ceil(overlap_s * fs)) if overlap_s is not None else params.context_samples(fs)
        self.noise = params.noise_m_s2
        self._n_noise = max(int(round(params.noise_window_s * fs)), 1)
        self._buf = np.zeros(0)
        self._base: np.ndarray | None = None
        self._buf_start = int(sample_offset)  # absolute index of _buf[0]
        self._emitted = int(sample_offset)  # impacts before this absolute index have been emitted
        self._start = int(sample_offset)
        self._noise_parts: list[np.ndarray] = []
        self._noise_base: list[np.ndarray] = []
        self._n_noise_have = 0

    def _gather_noise(self, chunk: np.ndarray, base: np.ndarray | None) -> None:
        if self.noise is not None or self._n_noise_have >= self._n_noise:
            return
        take = min(self._n_noise - self._n_noise_have, chunk.size)
        self._noise_parts.append(chunk[:take])
        if base is not None:
            self._noise_base.append(base[:take])
        self._n_noise_have += take

    def _ensure_noise(self, final: bool) -> bool:
        if self.noise is not None:
            return True
        if self._n_noise_have >= self._n_noise or final:
            x = np.concatenate(self._noise_parts) if self._noise_parts else np.zeros(0)
            b = np.concatenate(self._noise_base) if self._noise_base else None
            self.noise = estimate_noise(x, self.fs, self.params, baseline=b)
            self._noise_parts, self._noise_base = [], []
            return True
        return False

    def push(self, accel_chunk: np.ndarray, baseline_chunk: np.ndarray | None = None) -> ImpactTable:
        chunk = np.asarray(accel_chunk, dtype=float)
        base = None if baseline_chunk is None else np.asarray(baseline_chunk, dtype=float)
        if base is not None and base.shape != chunk.shape:
            raise AnalysisError("baseline chunk must have the shape of the acceleration chunk")
        if (base is None) != (self._base is None) and self._buf.size:
            raise AnalysisError("give a baseline with every chunk or with none")
        self._gather_noise(chunk, base)
        self._buf = np.concatenate((self._buf, chunk))
        if base is not None:
            self._base = base if self._base is None else np.concatenate((self._base, base))
        return self._process(final=False)

    def finish(self) -> ImpactTable:
        return self._process(final=True)

    def _process(self, final: bool) -> ImpactTable:
        if not self._ensure_noise(final):
            return ImpactTable.empty(self.fs)
        buf_end = self._buf_start + self._buf.size
        emit_end = buf_end if final else buf_end - self.overlap
        if emit_end <= self._emitted or self._buf.size < 16:
            return ImpactTable.empty(self.fs, float(self.noise))
        params = replace(self.params, noise_m_s2=float(self.noise))
        x = self._buf - self._base if self._base is not None else self._buf
        idx, prom, env, env_pk, excess = _detect_core(x, self.fs, params, float(self.noise),
                                                      raw_residual=self._base is not None)
        absolute = idx + self._buf_start
        keep = (absolute >= self._emitted) & (absolute < emit_end)
        idx, prom, env, env_pk, absolute = idx[keep], prom[keep], env[keep], env_pk[keep], absolute[keep]
        excess = excess[keep]
        table = ImpactTable(
            t_s=absolute / self.fs,
            sample=absolute.astype(np.int64),
            revolution=np.full(idx.size, -1, dtype=np.int64),
            crank_angle_deg=np.full(idx.size, np.nan),
            peak_m_s2=_raw_peaks(self._buf, idx, self.fs, params, env_pk),
            prominence_m_s2=prom,
            envelope_m_s2=env,
            excess_m_s2=excess,
            noise_m_s2=float(self.noise),
            fs=self.fs,
        )
        self._emitted = emit_end
        # keep enough context left of the next emitted region (and the samples not yet emitted)
        new_start = max(self._start, emit_end - self.overlap)
        cut = new_start - self._buf_start
        self._buf = self._buf[cut:]
        if self._base is not None:
            self._base = self._base[cut:]
        self._buf_start = new_start
        return table


def detect_impacts_chunked(
    chunks: Iterable[np.ndarray] | np.ndarray,
    fs: float = FS,
    *,
    chunk_size: int | None = None,
    params: ImpactParams = ImpactParams(),
    crank: CrankAngle | None = None,
    baselines: Iterable[np.ndarray] | np.ndarray | None = None,
    overlap_s: float | None = None,
    sample_offset: int = 0,
) -> ImpactTable:
    """Detect impacts chunk by chunk (see :class:`ImpactStream`).

    ``chunks`` is an iterable of consecutive 1-D arrays, or one array cut into ``chunk_size`` pieces.
    ``baselines`` likewise (same chunking). ``crank`` (covering all impact samples) annotates the result.
    """
    def split(a, size):
        a = np.asarray(a)
        if size is None:
            raise AnalysisError("chunk_size is required when an array is given")
        return (a[i:i + size] for i in range(0, a.size, size))

    acc_iter: Iterator[np.ndarray] = split(chunks, chunk_size) if isinstance(chunks, np.ndarray) else iter(chunks)
    if baselines is None:
        base_iter = None
    else:
        base_iter = split(baselines, chunk_size) if isinstance(baselines, np.ndarray) else iter(baselines)
    stream = ImpactStream(fs, params, overlap_s=overlap_s, sample_offset=sample_offset)
    parts = []
    for chunk in acc_iter:
        parts.append(stream.push(chunk, None if base_iter is None else next(base_iter)))
    parts.append(stream.finish())
    table = ImpactTable.concatenate(parts)
    table.noise_m_s2 = float(stream.noise) if stream.noise is not None else float("nan")
    table.fs = float(fs)
    return _annotate(table, crank)


# --------------------------------------------------------------------------------------------- scoring
def score_impacts(detected_t_s: np.ndarray, true_t_s: np.ndarray, tolerance_s: float = 0.003) -> dict:
    """Precision/recall of detected impact times against true ones (one-to-one matching within a tolerance).

    Matching is greedy by time difference over the candidate pairs (each detection with its two nearest
    true impacts), so a detection matches at most one true impact and vice versa.

    Returns
    -------
    dict with ``precision``, ``recall``, ``f1``, ``n_true``, ``n_detected``, ``matched`` (number of pairs),
    ``pairs`` (array (m, 2) of indices detected, true), ``mean_abs_dt_s``.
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
        used_d = np.zeros(det.size, bool)
        used_t = np.zeros(tru.size, bool)
        chosen = []
        for i in order:  # loop over candidate pairs (events, not samples)
            d, t = cand_d[i], cand_t[i]
            if not used_d[d] and not used_t[t]:
                used_d[d] = used_t[t] = True
                chosen.append(i)
        chosen = np.asarray(chosen, dtype=np.int64)
        pairs = np.stack((cand_d[chosen], order_t[cand_t[chosen]]), axis=1) if chosen.size else pairs
        dts = dt[chosen] if chosen.size else dts
    m = int(pairs.shape[0])
    precision = m / det.size if det.size else (1.0 if tru.size == 0 else 0.0)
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


def cluster_angles(angles_deg: np.ndarray, *, smoothing_deg: float = 4.0, min_separation_deg: float = 20.0,
                   min_fraction: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Cluster crank angles on the circle: peaks of a wrapped, Gaussian-smoothed 1-deg histogram.

    Returns
    -------
    centres_deg, labels : ndarray, ndarray of int
        Circular means of the clusters (sorted) and the cluster of each angle (nearest centre).
    """
    a = np.mod(np.asarray(angles_deg, dtype=float), 360.0)
    a = a[np.isfinite(a)] if a.size else a
    if a.size == 0:
        return np.zeros(0), np.zeros(0, dtype=np.int64)
    hist = np.bincount(np.floor(a).astype(np.int64) % 360, minlength=360).astype(float)
    smooth = ndimage.gaussian_filter1d(hist, smoothing_deg, mode="wrap")
    tiled = np.concatenate((smooth, smooth, smooth))
    pk, _ = signal.find_peaks(tiled, height=min_fraction * smooth.max(), distance=int(min_separation_deg),
                              prominence=min_fraction * smooth.max())
    pk = np.unique(pk[(pk >= 360) & (pk < 720)] - 360)
    if pk.size == 0:
        pk = np.array([int(np.argmax(smooth))])
    centres0 = pk + 0.5
    dist = np.abs(_wrap180(a[:, None] - centres0[None, :]))
    labels = np.argmin(dist, axis=1)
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
    ``angle_deg`` (circular mean), ``std_deg``, ``n``, ``per_revolution``, ``peak_mean_m_s2``,
    ``peak_max_m_s2``), ``peak_m_s2`` stats (mean, median, p95, max, std).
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
        centres, labels = cluster_angles(angles[finite], **cluster_kw)
        pk = peaks[finite]
        for k, c in enumerate(centres):
            sel = labels == k
            clusters.append({
                "angle_deg": float(c),
                "std_deg": circular_std_deg(angles[finite][sel]),
                "n": int(sel.sum()),
                "per_revolution": float(sel.sum() / n_revolutions) if n_revolutions else float("nan"),
                "peak_mean_m_s2": float(pk[sel].mean()),
                "peak_max_m_s2": float(pk[sel].max()),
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
