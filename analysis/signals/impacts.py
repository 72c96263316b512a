"""Impact detection in the follower acceleration near the clearance joint — from the signal alone, no model.

Method (docs/analysis.md §2):

1. the band where impact energy lies: zero-phase Butterworth high-pass at 600 Hz (``sosfiltfilt``), which
   removes the smooth ideal-joint curve, mains hum to its 11th harmonic and the coupler's bending modes,
   and keeps the ringing of the local structural modes an impact excites (~0.9-1.8 kHz);
2. envelope = RMS of the band-passed signal over 1.25 ms (short-time energy; bridges the zero crossings of
   the ringing and averages the noise down);
3. noise floor: per block of 4 s (a sliding window aligned to absolute sample indices), 1.4826 x median
   |band| with the samples near loud bursts masked (bursts cover up to ~20 % of the samples at 554 rpm),
   raised to the RMS away from loud ones if larger (heavy-tailed noise); gap samples take no part;
4. ``scipy.signal.find_peaks`` on the envelope: height >= 4 x the floor, prominence >= 3 x, refractory
   10 ms, prominence >= 0.5 x height (one ringing burst = one impact);
5. each burst's onset (where its envelope last rose through half its peak; the first sample there above
   that level) and its peak sample (largest |band|), its size (that |band|) and SNR (envelope / floor);
6. optional aid, off by default: a baseline (model or cycle median) subtracted first, and the former
   rigid-body scale (``ImpactParams.ideal_peak_m_s2``: an impact must also stand out by
   ``min_excess_fraction`` x the ideal-joint peak).

Which transients are impacts — clusters by crank angle whose size is comparable to the strongest cluster's,
recurring revolution after revolution — is :func:`classify_clusters`, applied by the session pipeline.

Streaming: :class:`ImpactStream` processes canonical blocks (the noise blocks with context on both sides),
so :func:`detect_impacts` and any chunking give the same impacts bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Iterable, Iterator

import numpy as np
import pandas as pd
from scipy import ndimage, signal

from labrig.analysis.signals.cycles import FS, CrankAngle
from labrig.errors import AnalysisError

MAD_TO_SIGMA = 1.482602218505602  # 1 / Phi^-1(3/4): MAD of a normal distribution -> standard deviation

IMPACT_COLUMNS = ("t_s", "sample", "revolution", "crank_angle_deg", "peak_m_s2", "prominence_m_s2", "envelope_m_s2",
                  "excess_m_s2", "peak_sample", "size_m_s2", "floor_m_s2", "snr")


@dataclass(frozen=True)
class ImpactParams:
    """Parameters of :func:`detect_impacts`.

    Attributes
    ----------
    highpass_hz : float or None
        Corner of the zero-phase Butterworth high-pass (Hz) — the band where the impact energy lies; ``None``
        skips filtering (then give a baseline). 600 Hz (docs/analysis.md §2): an impact is a contact much
        shorter than the structure's periods, so it rings the structure's local modes (bracket, sensor mount,
        follower: ~0.9-1.8 kHz) up to the DAQ's ~1.6 kHz anti-alias corner; below the corner lie the smooth
        ideal-joint curve (harmonics of the 4.6-9.2 Hz crank frequency, < 200 Hz: attenuated 1e-4 in power and
        more), mains hum and its harmonics to the 11th (550 Hz) and the coupler's bending modes (steel-5mm
        81 / 323 Hz, the flexible couplers lower: 323 Hz is attenuated to 0.005 in power), which ring for tens
        of ms after an impact. 700 Hz (the former corner) lost the soft impacts of the flexible couplers at
        small clearance (steel-2mm, 277 rpm, 0.5 mm: 4 sigma, recall 0.38); 450-550 Hz let the 323 Hz mode's
        ringing grow into clusters of 0.25-0.37 x the impact.
    filter_order : int
        Butterworth order (applied forwards and backwards by sosfiltfilt: effective order doubles).
    envelope_s : float
        Window of the RMS envelope sqrt(moving mean of hp^2) (s).
    threshold_sigma : float
        Minimum envelope height as a multiple of the local noise floor sigma (the RMS envelope of white noise
        is ~1 sigma; with a 5-sample window P(env > 4 sigma) = P(chi2_5 > 80) ~ 1e-15 per sample, so Gaussian
        noise alone gives no false impact in years of recording, and Laplace noise ~0.006 per revolution).
        4: as low as that allows, because a burst's envelope peak is only ~0.5-0.7 x its peak |a| and part of
        its energy lies below the band: a burst 10 x the noise rms reaches ~6 sigma of the band (recall 1.00
        from 8 x on the independent corpus, docs/analysis.md §2).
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
        Fixed noise floor sigma (m/s^2); ``None`` (default) estimates it from the data, block by block.
    noise_block_s : float
        Length of the blocks (s) of the sliding noise floor: the floor of each block of ``noise_block_s``
        (aligned to absolute sample indices, so chunking cannot change it) is the robust sigma (MAD with the
        loud bursts masked, see :func:`estimate_noise`) of the band-passed samples of that block that no gap
        touches. 4 s = 18-37 revolutions at 277-554 rpm: long enough for a stable MAD (~16 000 samples,
        ~1 % standard error) even with 20 % of the samples inside bursts, short enough to follow drifting
        noise, a warming amplifier or a hum that comes and goes.
    gap_guard_s : float
        Guard band (s) beside every masked (gap) sample, on each side: samples there take no part in the noise
        floor and an impact whose onset or peak lies there is not reported (its count is unknown, not zero).
        5 ms: the gap is bridged linearly, so what is left at its edges is a kink of the smooth curve plus
        the noise's own step (a few noise sigmas at most); the zero-phase 4th-order 600 Hz high-pass answers a
        unit step with a transient below 1e-3 beyond 3.7 ms and below 1e-4 beyond 5.6 ms on either side
        (docs/analysis.md §2), i.e. far below the noise beyond the guard; plus half the envelope window.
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

    highpass_hz: float | None = 600.0
    filter_order: int = 4
    envelope_s: float = 0.00125
    threshold_sigma: float = 4.0
    prominence_sigma: float = 3.0
    min_height_m_s2: float = 1.0
    refractory_s: float = 0.010
    min_width_s: float = 0.0
    min_relative_prominence: float = 0.5
    noise_m_s2: float | None = None
    noise_block_s: float = 4.0
    peak_window_s: float = 0.002
    locate: str = "onset"
    onset_fraction: float = 0.5
    ideal_peak_m_s2: float | None = None
    min_excess_fraction: float = 0.85
    gap_guard_s: float = 0.005

    def context_samples(self, fs: float) -> int:
        """Samples of context each side of a sample on which its detection depends (for chunk overlap)."""
        return int(np.ceil(fs * max(0.25, 6 * self.refractory_s + 4 * self.envelope_s + 2 * self.peak_window_s)))


@dataclass
class ImpactTable:
    """Detected impacts (one row per impact), columns as numpy arrays.

    ``t_s`` (s, absolute sample / fs) and ``sample`` (absolute index): the burst **onset**; ``peak_sample``:
    the sample of the burst's largest band-passed |a| (onset <= peak_sample); ``revolution`` (-1 if no crank
    angle), ``crank_angle_deg`` (0..360 at the onset, NaN if no crank angle); ``size_m_s2``: that largest
    band-passed |a| (m/s^2, the impact's size in the detection band); ``floor_m_s2``: the local noise floor
    sigma of the band (m/s^2, the block's); ``snr``: envelope peak / floor (the threshold is stated in it);
    ``peak_m_s2`` (max |raw acceleration| over the burst, smooth curve included), ``prominence_m_s2``
    (envelope prominence), ``envelope_m_s2`` (envelope peak), ``excess_m_s2`` (max |accel - baseline| over the
    burst, or max |band-passed| without a baseline). Also: ``noise_m_s2`` (median floor over the blocks).
    """

    t_s: np.ndarray
    sample: np.ndarray
    revolution: np.ndarray
    crank_angle_deg: np.ndarray
    peak_m_s2: np.ndarray
    prominence_m_s2: np.ndarray
    envelope_m_s2: np.ndarray
    excess_m_s2: np.ndarray
    peak_sample: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    size_m_s2: np.ndarray = field(default_factory=lambda: np.zeros(0))
    floor_m_s2: np.ndarray = field(default_factory=lambda: np.zeros(0))
    snr: np.ndarray = field(default_factory=lambda: np.zeros(0))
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
        return cls(z, zi, zi.copy(), z.copy(), z.copy(), z.copy(), z.copy(), z.copy(), zi.copy(), z.copy(), z.copy(),
                   z.copy(), noise_m_s2, fs)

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


@lru_cache(maxsize=32)
def _highpass_zi(highpass_hz: float, order: int, fs: float) -> np.ndarray:
    return signal.sosfilt_zi(_highpass_sos(highpass_hz, order, fs))


def highpass(accel_m_s2: np.ndarray, fs: float = FS, params: ImpactParams = ImpactParams()) -> np.ndarray:
    """Zero-phase Butterworth high-pass of the acceleration (identity if ``params.highpass_hz`` is None).

    The result of ``scipy.signal.sosfiltfilt`` (odd extension of scipy's default length, steady-state initial
    conditions), with the filter's initial-condition vector computed once per filter instead of per call.

    Examples
    --------
    >>> import numpy as np
    >>> from scipy import signal
    >>> x = np.random.default_rng(0).normal(size=5000)
    >>> sos = signal.butter(4, 600.0, btype="highpass", fs=FS, output="sos")
    >>> bool(np.allclose(highpass(x), signal.sosfiltfilt(sos, x), rtol=0, atol=1e-12))
    True
    """
    x = np.asarray(accel_m_s2, dtype=float)
    if params.highpass_hz is None:
        return x - np.median(x) if x.size else x
    key = (float(params.highpass_hz), int(params.filter_order), float(fs))
    sos = _highpass_sos(*key)
    pad = min(3 * (2 * sos.shape[0] + 1), max(x.size - 1, 0))  # scipy's default padlen for sosfiltfilt
    if pad < 1:
        return signal.sosfiltfilt(sos, x, padlen=0) if x.size else x
    ext = np.concatenate((2 * x[0] - x[pad:0:-1], x, 2 * x[-1] - x[-2:-pad - 2:-1]))
    zi = _highpass_zi(*key)
    y, _ = signal.sosfilt(sos, ext, zi=zi * ext[0])
    y, _ = signal.sosfilt(sos, y[::-1], zi=zi * y[-1])
    return y[::-1][pad:-pad]


#: noise blocks per processing segment of ImpactStream (the segment is band-passed and searched as one)
SEGMENT_BLOCKS = 4

#: samples the MAD of a noise block is taken from (every k-th sample): ~1.6 % standard error of sigma
NOISE_SUBSAMPLE = 4096


def _dilate(flags: np.ndarray, half: int) -> np.ndarray:
    """Boolean mask true within ``half`` samples of any true flag (a running maximum; via the flags' indices
    when they are few, as they are for bursts in noise)."""
    idx = np.flatnonzero(flags)
    n = flags.size
    if idx.size > n // 64:
        return ndimage.maximum_filter1d(flags.view(np.uint8), size=2 * half + 1) > 0
    edges = np.zeros(n + 1, dtype=np.int32)
    np.add.at(edges, np.maximum(idx - half, 0), 1)
    np.add.at(edges, np.minimum(idx + half + 1, n), -1)
    return np.cumsum(edges[:-1]) > 0


def _noise_from_hp(hp: np.ndarray, fs: float, params: ImpactParams) -> float:
    """Robust noise sigma (m/s^2) of band-passed (zero-median) samples: 1.4826 x median |hp|, re-estimated
    twice with the samples near loud bursts (> 5 sigma, +- refractory) masked out, raised to the RMS of the
    samples away from anything above 6 sigma if that is larger (heavy-tailed noise). The loud samples are
    found at full rate (a 1.5 kHz ringing sampled sparsely would slip through the mask); the medians and the
    RMS are taken over every k-th remaining sample (at most ``NOISE_SUBSAMPLE`` of them)."""
    hp = np.asarray(hp, dtype=float)
    if hp.size == 0:
        return float("nan")
    mag = np.abs(hp)
    step = max(1, mag.size // NOISE_SUBSAMPLE)
    sigma = float(MAD_TO_SIGMA * np.median(mag[::step]))
    # the ringing bursts inflate the MAD by the fraction of samples they cover (up to ~20 % at 554 rpm):
    # mask everything within +-refractory of a sample above 5 sigma and re-estimate (twice)
    half = max(int(round(params.refractory_s * fs)), 1)
    for _ in range(2):
        if not np.isfinite(sigma) or sigma <= 0:
            break
        loud = _dilate(mag > 5.0 * sigma, half)
        quiet = mag[::step][~loud[::step]]
        if quiet.size < max(25, mag[::step].size // 5):
            break
        # a sample of Gaussian noise truncated by the mask loses almost nothing at 5 sigma: no correction needed
        sigma = float(MAD_TO_SIGMA * np.median(quiet))
    # the MAD underestimates the RMS of heavy-tailed noise (Laplace: by 27 %), which would put the thresholds
    # too low: also take the RMS of the samples away from anything above 6 sigma (+-3 ms), and use the larger
    if np.isfinite(sigma) and sigma > 0:
        loud = _dilate(mag > 6.0 * sigma, max(int(round(0.003 * fs)), 1))
        quiet = hp[::step][~loud[::step]]
        if quiet.size >= max(25, mag[::step].size // 5):
            sigma = max(sigma, float(np.sqrt(np.mean((quiet - quiet.mean()) ** 2))))
    return sigma


def estimate_noise(accel_m_s2: np.ndarray, fs: float = FS, params: ImpactParams = ImpactParams(), *,
                   baseline: np.ndarray | None = None) -> float:
    """Noise floor sigma (m/s^2) of the band-passed acceleration over its first ``params.noise_block_s`` seconds.

    The detector itself estimates this floor per block of ``noise_block_s`` (a sliding noise floor); this
    function gives the floor of the first block, e.g. to fix ``ImpactParams.noise_m_s2``.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.random.default_rng(0).normal(0.0, 2.0, 40_000)
    >>> float(round(estimate_noise(x) / (2.0 * np.sqrt(1 - 700 / (FS / 2))), 1))  # white noise: the band share
    1.0
    """
    n = min(np.asarray(accel_m_s2).size, max(int(round(params.noise_block_s * fs)), 1))
    x = np.asarray(accel_m_s2[:n], dtype=float)
    if baseline is not None:
        x = x - np.asarray(baseline[:n], dtype=float)
    return _noise_from_hp(highpass(x, fs, params), fs, params)


def _detect_core(hp: np.ndarray, x: np.ndarray, fs: float, params: ImpactParams, noise: float | np.ndarray,
                 raw_residual: bool = False) -> tuple[np.ndarray, ...]:
    """Impacts of a band-passed signal ``hp`` (of the residual ``x``): local indices and values.

    ``noise``: the floor sigma, one value or one per sample. ``raw_residual``: ``x`` is ``accel - baseline``
    (the excess is measured on it, else on the high-pass)."""
    mag = np.abs(hp)
    env_n = max(int(round(params.envelope_s * fs)), 1)
    env = _envelope(hp, env_n)
    noise = np.asarray(noise, dtype=float)
    height = np.maximum(params.threshold_sigma * noise, params.min_height_m_s2)
    distance = max(int(round(params.refractory_s * fs)), 1)
    wlen = 2 * distance + 1
    scaled = params.ideal_peak_m_s2 is not None
    peaks, props = signal.find_peaks(
        env,
        height=height,
        prominence=np.maximum(params.prominence_sigma * noise, params.min_height_m_s2),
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
        floor = np.maximum(params.threshold_sigma * noise, params.min_excess_fraction * float(params.ideal_peak_m_s2))
        if peaks.size:
            big = _raw_peaks(x if raw_residual else hp, peaks, fs, params, peaks) >= (floor[peaks] if floor.ndim else floor)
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
            peaks_fine = _burst_onsets(env, mag, peaks, props["peak_heights"],
                                       height[peaks] if height.ndim else height, distance, half, params)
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
        floor = np.maximum(params.threshold_sigma * noise, params.min_excess_fraction * float(params.ideal_peak_m_s2))
        big = excess >= (floor[peaks_fine] if floor.ndim else floor)
        peaks_fine, prom, heights, peaks, excess = peaks_fine[big], prom[big], heights[big], peaks[big], excess[big]
    return peaks_fine, prom, heights, peaks, excess


def _envelope(hp: np.ndarray, env_n: int) -> np.ndarray:
    """RMS envelope sqrt(moving mean of hp^2) over ``env_n`` samples (short-time energy detector)."""
    if env_n <= 1:
        return np.abs(hp)
    env = ndimage.uniform_filter1d(hp * hp, size=env_n, mode="nearest")
    np.sqrt(np.maximum(env, 0.0, out=env), out=env)  # the running mean can round to -1e-13 after a big step
    return env


def _burst_onsets(env: np.ndarray, mag: np.ndarray, peaks: np.ndarray, heights: np.ndarray, height,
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
    mask: np.ndarray | None = None,
) -> ImpactTable:
    """Detect impacts in a follower acceleration signal held in memory.

    Model-free: band-pass (``params.highpass_hz``), RMS envelope, a noise floor estimated from the data per
    block of ``params.noise_block_s``, detections where the envelope exceeds ``params.threshold_sigma`` times
    that floor (docs/analysis.md §2). The same as :class:`ImpactStream` fed in any chunks.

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
        Smooth ideal-joint acceleration (model, or cycle median via ``cycles.cycle_profile_at``) subtracted
        first (an optional aid; the detector does not need it).
    params : ImpactParams
    sample_offset : int
        Absolute sample index of ``accel_m_s2[0]``.
    mask : bool array, shape (n,), optional
        True where a sample was not recorded (a gap). Masked samples are bridged linearly for the filter,
        take no part in the noise floor, and no impact is reported whose onset or peak lies within
        ``params.gap_guard_s`` of one.

    Returns
    -------
    ImpactTable

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(1)
    >>> x = rng.normal(0.0, 2.0, 20_000)                       # 4.9 s of noise, 2 m/s^2 rms
    >>> t = np.arange(60) / FS
    >>> for k in (5_000, 12_000):                              # two ringing bursts, 80 m/s^2, 1.3 kHz
    ...     x[k:k + 60] += 80.0 * np.exp(-t / 0.002) * np.sin(2 * np.pi * 1300.0 * t)
    >>> found = detect_impacts(x)
    >>> found.sample.tolist(), bool(np.all(found.snr > 10))
    ([5001, 12001], True)
    """
    accel = np.asarray(accel_m_s2, dtype=float)
    if accel.ndim != 1:
        raise AnalysisError(f"accel_m_s2 must be 1-D, got shape {accel.shape}")
    if baseline is not None:
        baseline = np.asarray(baseline, dtype=float)
        if baseline.shape != accel.shape:
            raise AnalysisError(f"baseline shape {baseline.shape} differs from the acceleration's {accel.shape}")
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != accel.shape:
            raise AnalysisError(f"mask shape {mask.shape} differs from the acceleration's {accel.shape}")
    if accel.size < 16:
        return ImpactTable.empty(fs)
    stream = ImpactStream(fs, params, sample_offset=sample_offset)
    table = ImpactTable.concatenate([stream.push(accel, baseline, mask), stream.finish()])
    table.noise_m_s2 = float(stream.noise) if stream.noise is not None else float("nan")
    table.fs = float(fs)
    return _annotate(table, crank)


class ImpactStream:
    """Chunked impact detection giving the same impacts as :func:`detect_impacts` on the whole signal.

    Feed consecutive chunks with :meth:`push` (with matching baseline / gap-mask chunks if used); each call
    returns the impacts that are final. :meth:`finish` returns the rest.

    The signal is processed in **canonical blocks**: the blocks of ``params.noise_block_s`` aligned to absolute
    sample indices (``k * B .. (k+1) * B``), each with ``overlap_s`` of context on both sides. Every block is
    band-passed on exactly the same samples whatever the chunking, gets its own noise floor and emits the
    impacts whose envelope peak lies in it — so the result does not depend on the chunk sizes, bit for bit.

    Parameters
    ----------
    fs : float
        Sample rate (Hz).
    params : ImpactParams
    overlap_s : float, optional
        Context kept on each side of a block (s); default ``params.context_samples(fs) / fs``.
    sample_offset : int
        Absolute index of the first sample pushed.

    Attributes
    ----------
    floors : list of float
        Noise floor sigma (m/s^2) of each block processed so far.
    noise : float or None
        Median of ``floors`` (``params.noise_m_s2`` if fixed); None before the first block.
    """

    def __init__(self, fs: float = FS, params: ImpactParams = ImpactParams(), *, overlap_s: float | None = None,
                 sample_offset: int = 0) -> None:
        self.fs = float(fs)
        self.params = params
        self.overlap = int(np.ceil(overlap_s * fs)) if overlap_s is not None else params.context_samples(fs)
        self.block = max(int(round(params.noise_block_s * fs)), 64)
        #: processing segment: SEGMENT_BLOCKS noise blocks (fewer, longer filter and peak-search calls)
        self.segment = SEGMENT_BLOCKS * self.block
        self._guard = max(int(round(params.gap_guard_s * fs)), 0) + max(int(round(params.envelope_s * fs)), 1) // 2 + 1
        self._buf = np.zeros(0)
        self._base: np.ndarray | None = None
        self._mask = np.zeros(0, dtype=bool)
        self._buf_start = int(sample_offset)  # absolute index of _buf[0]
        self._start = int(sample_offset)  # first sample of the record
        self._next = int(sample_offset)  # first sample of the next block core to process
        self._with_base: bool | None = None
        self.floors: list[float] = []

    @property
    def emitted_up_to(self) -> int:
        """Absolute sample up to which the blocks have been processed (later impacts have envelope peaks at or
        after it, onsets at most ``overlap`` before it)."""
        return self._next

    @property
    def guard_samples(self) -> int:
        """Samples masked beside a gap on each side (``gap_guard_s`` plus half the envelope window)."""
        return self._guard

    @property
    def noise(self) -> float | None:
        if self.params.noise_m_s2 is not None:
            return float(self.params.noise_m_s2)
        return float(np.median(self.floors)) if self.floors else None

    def push(self, accel_chunk: np.ndarray, baseline_chunk: np.ndarray | None = None,
             mask_chunk: np.ndarray | None = None) -> ImpactTable:
        """Add the next chunk (and its baseline / gap mask); returns the impacts that became final."""
        chunk = np.asarray(accel_chunk, dtype=float)
        base = None if baseline_chunk is None else np.asarray(baseline_chunk, dtype=float)
        if base is not None and base.shape != chunk.shape:
            raise AnalysisError("baseline chunk must have the shape of the acceleration chunk")
        if self._with_base is None:
            self._with_base = base is not None
        elif self._with_base != (base is not None):
            raise AnalysisError("give a baseline with every chunk or with none")
        m = np.zeros(chunk.size, dtype=bool) if mask_chunk is None else np.asarray(mask_chunk, dtype=bool)
        if m.shape != chunk.shape:
            raise AnalysisError("mask chunk must have the shape of the acceleration chunk")
        self._buf = np.concatenate((self._buf, chunk))
        self._mask = np.concatenate((self._mask, m))
        if base is not None:
            self._base = base if self._base is None else np.concatenate((self._base, base))
        return self._process(final=False)

    def finish(self) -> ImpactTable:
        """Process what is left (the last block with the context there is); returns its impacts."""
        return self._process(final=True)

    def _process(self, final: bool) -> ImpactTable:
        parts = []
        buf_end = self._buf_start + self._buf.size
        while self._next < buf_end:
            core_hi = min((self._next // self.segment + 1) * self.segment, buf_end)
            if not final and (core_hi == buf_end or core_hi + self.overlap > buf_end):
                break  # wait for the whole block and its right context
            parts.append(self._block(self._next, core_hi, buf_end))
            self._next = core_hi
        # keep the left context of the next block
        keep_from = max(self._start, self._next - self.overlap)
        cut = keep_from - self._buf_start
        if cut > 0:
            self._buf, self._mask = self._buf[cut:], self._mask[cut:]
            if self._base is not None:
                self._base = self._base[cut:]
            self._buf_start = keep_from
        if not parts:
            return ImpactTable.empty(self.fs, float(self.noise) if self.noise is not None else float("nan"))
        table = ImpactTable.concatenate(parts)
        table.noise_m_s2 = float(self.noise) if self.noise is not None else float("nan")
        table.fs = self.fs
        return table

    def _block(self, core_lo: int, core_hi: int, buf_end: int) -> ImpactTable:
        """Detect in the segment core [core_lo, core_hi) with its context: one band-pass, one noise floor per
        noise block inside it (per-sample thresholds), one peak search."""
        p, fs = self.params, self.fs
        lo = max(self._start, core_lo - self.overlap)
        hi = min(buf_end, core_hi + self.overlap)
        s0 = lo - self._buf_start
        raw = self._buf[s0:s0 + hi - lo]
        m = self._mask[s0:s0 + hi - lo]
        empty = ImpactTable.empty(fs)
        if raw.size - int(m.sum()) < 16:
            return empty
        x = raw - self._base[s0:s0 + hi - lo] if self._base is not None else raw
        raw_filled = raw
        if m.any():  # bridge the gaps linearly (the filters need samples; nothing there is trusted)
            good = np.flatnonzero(~m)
            bad = np.flatnonzero(m)
            x = x.copy()
            x[bad] = np.interp(bad, good, x[good])
            raw_filled = raw.copy()
            raw_filled[bad] = np.interp(bad, good, raw[good])
            guard = _dilate(m, self._guard)
        else:
            guard = None
        hp = highpass(x, fs, p)
        c0, c1 = core_lo - lo, core_hi - lo
        if p.noise_m_s2 is not None:
            noise = np.float64(p.noise_m_s2)
        else:
            # the noise blocks of this segment (aligned to absolute indices), each with its own floor
            edges = np.arange((core_lo // self.block + 1) * self.block, core_hi, self.block) - lo
            edges = np.concatenate(([c0], edges, [c1]))
            need = max(self.block // 4, 256)
            floors = []
            for e0, e1 in zip(edges[:-1], edges[1:]):  # a few noise blocks per segment
                part = hp[e0:e1] if guard is None else hp[e0:e1][~guard[e0:e1]]
                floors.append(_noise_from_hp(part, fs, p) if part.size >= need else np.nan)
            floors = np.asarray(floors)
            ok = np.isfinite(floors) & (floors > 0)
            if not ok.all():  # a short last block or one mostly in a gap: the segment's valid samples
                whole = hp[c0:c1] if guard is None else hp[c0:c1][~guard[c0:c1]]
                fallback = _noise_from_hp(whole if whole.size >= 256 else (hp if guard is None else hp[~guard]), fs, p)
                if not (np.isfinite(fallback) and fallback > 0):
                    return empty
                floors = np.where(ok, floors, fallback)
            self.floors.extend(float(f) for f in floors)
            # per sample: the floor of its block (the context takes the nearest block's)
            noise = np.repeat(floors, np.diff(edges))
            noise = np.concatenate((np.full(c0, floors[0]), noise, np.full(hp.size - c1, floors[-1])))
        idx, prom, env, env_pk, excess = _detect_core(hp, x, fs, p, noise, raw_residual=self._base is not None)
        keep = (env_pk >= c0) & (env_pk < c1)
        idx, prom, env, env_pk, excess = idx[keep], prom[keep], env[keep], env_pk[keep], excess[keep]
        mag = np.abs(hp)
        pk = _burst_peaks(mag, idx, env_pk, max(int(round(p.envelope_s * fs)), 1) // 2)
        if guard is not None and idx.size:
            ok = ~(guard[idx] | guard[pk] | guard[env_pk])
            idx, prom, env, env_pk, excess, pk = idx[ok], prom[ok], env[ok], env_pk[ok], excess[ok], pk[ok]
        absolute = idx + lo
        floor_at = noise[env_pk] if noise.ndim else np.full(idx.size, float(noise))
        return ImpactTable(
            t_s=absolute / fs,
            sample=absolute.astype(np.int64),
            revolution=np.full(idx.size, -1, dtype=np.int64),
            crank_angle_deg=np.full(idx.size, np.nan),
            peak_m_s2=_raw_peaks(raw_filled, idx, fs, p, env_pk),
            prominence_m_s2=prom,
            envelope_m_s2=env,
            excess_m_s2=excess,
            peak_sample=(pk + lo).astype(np.int64),
            size_m_s2=mag[pk],
            floor_m_s2=floor_at,
            snr=env / floor_at,
            noise_m_s2=float(np.median(floor_at)) if idx.size else float("nan"),
            fs=fs,
        )


def _burst_peaks(mag: np.ndarray, onset: np.ndarray, env_peak: np.ndarray, half: int) -> np.ndarray:
    """Sample of the largest |band-passed a| from each burst's onset to its envelope peak + half a window."""
    if onset.size == 0:
        return onset.astype(np.int64)
    hi = np.maximum(env_peak + half, onset)
    span = int((hi - onset).max()) + 1
    cand = onset[:, None] + np.arange(span)[None, :]
    cand = np.clip(np.where(cand <= hi[:, None], cand, onset[:, None]), 0, mag.size - 1)
    return cand[np.arange(onset.size), np.argmax(mag[cand], axis=1)].astype(np.int64)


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
