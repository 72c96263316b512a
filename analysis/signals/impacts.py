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
5. episodes: the bursts of one bounce train (the envelope never below 2.5 x the floor for 4 ms between
   them) are one impact, represented by its largest burst and dated at its first contact (the first stretch
   reaching 0.15 x the episode's envelope peak, at the sample where it rose through half its own peak); its
   peak sample (largest |band|), its size (that |band|) and SNR (envelope / floor);
6. optional aid, off by default: a baseline (model or cycle median) subtracted first, and the former
   rigid-body scale (``ImpactParams.ideal_peak_m_s2``: an impact must also stand out by
   ``min_excess_fraction`` x the ideal-joint peak).

Which transients are impacts — clusters by crank angle whose size is comparable to the strongest cluster's,
recurring revolution after revolution — is :func:`classify_clusters`, applied by the session pipeline.

Modules: :mod:`~labrig.analysis.signals.impact_params` (parameters, result table),
:mod:`~labrig.analysis.signals.impact_band` (steps 1-3: band, envelope, noise floor), this one (step 4: the burst
finder, the stream), :mod:`~labrig.analysis.signals.impact_episodes` (step 5: episodes and dating); the names of
the first two are re-exported here.

Streaming: :class:`ImpactStream` processes canonical blocks (the noise blocks with context on both sides),
so :func:`detect_impacts` and any chunking give the same impacts bit for bit.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Iterable, Iterator

import numpy as np
from scipy import signal

from labrig.analysis.signals import kernel
from labrig.analysis.signals.cycles import FS, CrankAngle
from labrig.analysis.signals.impact_band import (_dilate, _median, _noise_from_hp, estimate_noise,
                                                  highpass, highpass_many)
from labrig.analysis.signals.impact_episodes import burst_peaks, episode_onsets, group_episodes, window_peaks
from labrig.analysis.signals.impact_params import IMPACT_COLUMNS, MAD_TO_SIGMA, ImpactParams, ImpactTable
from labrig.errors import AnalysisError

__all__ = ["IMPACT_COLUMNS", "MAD_TO_SIGMA", "ImpactParams", "ImpactStream", "ImpactTable", "annotate_impacts",
           "detect_impacts", "detect_impacts_chunked", "estimate_noise", "highpass"]


#: noise blocks per processing segment of ImpactStream (the segment is band-passed and searched as one)
SEGMENT_BLOCKS = 4


class _Blocks:
    """A value per sample that is constant over blocks: ``values[k]`` for ``counts[k]`` samples (the noise floor
    of a segment; thresholds are computed per block and spread once, not per sample)."""

    ndim = 1

    def __init__(self, values: np.ndarray, counts: np.ndarray) -> None:
        self.values, self.counts = values, counts
        self._ends = np.cumsum(counts)

    def map(self, f) -> np.ndarray:
        """``f`` of every block's value, one per sample."""
        return np.repeat(f(self.values), self.counts)

    def __getitem__(self, idx: np.ndarray) -> np.ndarray:
        return self.values[np.searchsorted(self._ends, idx, side="right")]


def _detect_core(hp: np.ndarray, x: np.ndarray, fs: float, params: ImpactParams, noise: float | np.ndarray,
                 raw_residual: bool, mag: np.ndarray, env: np.ndarray) -> tuple[np.ndarray, ...]:
    """Impacts of a band-passed signal ``hp`` (of the residual ``x``): local indices and values.

    ``noise``: the floor sigma, one value, one per sample or one per block (:class:`_Blocks`).
    ``raw_residual``: ``x`` is ``accel - baseline`` (the excess is measured on it, else on the high-pass).
    ``mag``, ``env``: ``|hp|`` and its RMS envelope (:func:`kernel.envelope`)."""
    env_n = max(int(round(params.envelope_s * fs)), 1)
    excess_of = x if raw_residual else mag  # the excess: max |x| or max |hp| over the burst
    if isinstance(noise, _Blocks):
        per_sample = noise.map  # a threshold per block, spread over its samples once
    else:
        noise = np.asarray(noise, dtype=float)
        per_sample = lambda f: f(noise)  # noqa: E731
    height = per_sample(lambda v: np.maximum(params.threshold_sigma * v, params.min_height_m_s2))
    distance = max(int(round(params.refractory_s * fs)), 1)
    wlen = 2 * distance + 1
    scaled = params.ideal_peak_m_s2 is not None
    peaks, props = kernel.find_peaks(
        env,
        height=height,
        prominence=per_sample(lambda v: np.maximum(params.prominence_sigma * v, params.min_height_m_s2)),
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
        floor = per_sample(lambda v: np.maximum(params.threshold_sigma * v,
                                                params.min_excess_fraction * float(params.ideal_peak_m_s2)))
        if peaks.size:
            big = _raw_peaks(excess_of, peaks, fs, params, peaks, not raw_residual) >= (floor[peaks] if floor.ndim else floor)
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
            # one impact per episode (a bounce train), dated at its first rise (impact_episodes)
            quiet = per_sample(lambda v: np.maximum(params.episode_level_sigma * v, params.min_height_m_s2))
            h_pk = quiet[peaks] if quiet.ndim else np.full(peaks.size, float(quiet))
            rep, start, _ = group_episodes(env, quiet, peaks, props["peak_heights"],
                                           max(int(round(params.episode_quiet_s * fs)), 1),
                                           max(int(round(params.episode_max_s * fs)), 1))
            peaks, h_pk = peaks[rep], h_pk[rep]
            props = {k: v[rep] for k, v in props.items()}
            if slow.size:
                slow = slow[np.isin(slow, peaks)]
            lower = np.concatenate(([0], peaks[:-1] + 1))
            peaks_fine = episode_onsets(env, mag, start, peaks, h_pk,
                                        np.maximum(h_pk, params.episode_fraction * props["peak_heights"]),
                                        params.onset_fraction, half, lower)
        elif params.locate != "peak":
            raise AnalysisError(f"ImpactParams.locate must be 'onset' or 'peak', got {params.locate!r}")
    else:
        peaks_fine = peaks
    if slow.size and peaks.size:
        is_slow = np.isin(peaks, slow)
        peaks_fine = np.where(is_slow, peaks, peaks_fine)  # a slow spike is dated at its own peak
    prom, heights = props["prominences"], props["peak_heights"]
    excess = _raw_peaks(excess_of, peaks_fine, fs, params, peaks, not raw_residual)
    if params.ideal_peak_m_s2 is not None and peaks.size:
        # an impact is a transient on the scale of the rigid-body acceleration, not any ripple above the noise
        floor = per_sample(lambda v: np.maximum(params.threshold_sigma * v,
                                                params.min_excess_fraction * float(params.ideal_peak_m_s2)))
        big = excess >= (floor[peaks_fine] if floor.ndim else floor)
        peaks_fine, prom, heights, peaks, excess = peaks_fine[big], prom[big], heights[big], peaks[big], excess[big]
    return peaks_fine, prom, heights, peaks, excess


def _raw_peaks(accel: np.ndarray, local_idx: np.ndarray, fs: float, params: ImpactParams,
               env_peak_idx: np.ndarray | None = None, nonnegative: bool = False) -> np.ndarray:
    """max |accel| from ``peak_window_s`` before each impact sample to ``peak_window_s`` after its envelope peak
    (``nonnegative``: ``accel`` is a magnitude already)."""
    return window_peaks(accel, local_idx, max(int(round(params.peak_window_s * fs)), 0), env_peak_idx,
                        nonnegative=nonnegative)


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


@dataclass
class _Segment:
    """One segment of :class:`ImpactStream`: its core ``[core_lo, core_hi)`` and, from absolute sample ``lo``,
    the detector's input ``x`` (gaps bridged, baseline removed), the raw samples (gaps bridged), the gap guard
    mask (None without gaps) and, once filtered, the high-pass ``hp``."""

    core_lo: int
    core_hi: int
    lo: int
    x: np.ndarray
    raw_filled: np.ndarray
    guard: np.ndarray | None
    hp: np.ndarray | None = None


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
    threads : int
        Threads the segments of a push are searched on (numpy and the compiled kernel release the GIL): the
        same impacts, in the same order, as one thread. The pool ends with :meth:`finish`.

    Attributes
    ----------
    floors : list of float
        Noise floor sigma (m/s^2) of each block processed so far.
    noise : float or None
        Median of ``floors`` (``params.noise_m_s2`` if fixed); None before the first block.
    """

    def __init__(self, fs: float = FS, params: ImpactParams = ImpactParams(), *, overlap_s: float | None = None,
                 sample_offset: int = 0, threads: int = 1) -> None:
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
        #: threads the segments of one push are searched on (the same impacts as one thread, in the same order)
        self._threads = max(int(threads), 1)
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix="labrig-impacts") if threads > 1 else None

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

    def close(self) -> None:
        """End the threads of ``threads > 1`` (:meth:`finish` does; call it when a pass stops early)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def _process(self, final: bool) -> ImpactTable:
        cores = []
        buf_end = self._buf_start + self._buf.size
        while self._next < buf_end:
            core_hi = min((self._next // self.segment + 1) * self.segment, buf_end)
            if not final and (core_hi == buf_end or core_hi + self.overlap > buf_end):
                break  # wait for the whole block and its right context
            cores.append((self._next, core_hi))
            self._next = core_hi
        # the segments are independent (each reads its own samples of the buffer): in parallel if asked, in
        # pairs when there are enough for every thread (their high-passes step by step together: less time)
        pair = 2 if len(cores) >= 2 * self._threads else 1
        groups = [cores[i:i + pair] for i in range(0, len(cores), pair)]
        if self._pool is not None and len(groups) > 1:
            done = [r for rs in self._pool.map(lambda g: self._blocks(g, buf_end), groups) for r in rs]
        else:
            done = [r for g in groups for r in self._blocks(g, buf_end)]
        parts = [table for table, _ in done]
        for _, floors in done:
            self.floors.extend(floors)
        if final:
            self.close()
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

    def _blocks(self, cores: list[tuple[int, int]], buf_end: int) -> list[tuple[ImpactTable, list[float]]]:
        """:meth:`_block` of each segment core ``(core_lo, core_hi)``, their high-passes in one call."""
        segments = [self._segment(lo, hi, buf_end) for lo, hi in cores]
        live = [seg for seg in segments if seg is not None]
        for seg, hp in zip(live, highpass_many([seg.x for seg in live], self.fs, self.params)):
            seg.hp = hp
        return [(ImpactTable.empty(self.fs), []) if seg is None else self._block(seg) for seg in segments]

    def _segment(self, core_lo: int, core_hi: int, buf_end: int) -> _Segment | None:
        """The samples of the segment core [core_lo, core_hi) with its context, gaps bridged (None: fewer than
        16 recorded samples)."""
        lo = max(self._start, core_lo - self.overlap)
        hi = min(buf_end, core_hi + self.overlap)
        s0 = lo - self._buf_start
        raw = self._buf[s0:s0 + hi - lo]
        m = self._mask[s0:s0 + hi - lo]
        if raw.size - int(m.sum()) < 16:
            return None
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
        return _Segment(core_lo, core_hi, lo, x, raw_filled, guard)

    def _block(self, seg: _Segment) -> tuple[ImpactTable, list[float]]:
        """Detect in one segment (its high-pass ``seg.hp`` done): one noise floor per noise block inside it
        (per-sample thresholds), one peak search. Returns the impacts and the floors."""
        p, fs = self.params, self.fs
        core_lo, core_hi, lo, x, raw_filled, guard, hp = (seg.core_lo, seg.core_hi, seg.lo, seg.x, seg.raw_filled,
                                                          seg.guard, seg.hp)
        empty = ImpactTable.empty(fs)
        # |hp| once for the floor, the peak search and the burst peaks; the envelope in the same pass
        env_full, mag = kernel.envelope(hp, max(int(round(p.envelope_s * fs)), 1))
        c0, c1 = core_lo - lo, core_hi - lo
        new_floors: list[float] = []
        if p.noise_m_s2 is not None:
            noise = np.float64(p.noise_m_s2)
        else:
            # the noise blocks of this segment (aligned to absolute indices), each with its own floor
            edges = np.arange((core_lo // self.block + 1) * self.block, core_hi, self.block) - lo
            edges = np.concatenate(([c0], edges, [c1]))
            need = max(self.block // 4, 256)
            floors = []
            for e0, e1 in zip(edges[:-1], edges[1:]):  # a few noise blocks per segment
                if guard is None:
                    part, part_mag = hp[e0:e1], mag[e0:e1]
                else:
                    part, part_mag = hp[e0:e1][~guard[e0:e1]], mag[e0:e1][~guard[e0:e1]]
                floors.append(_noise_from_hp(part, fs, p, part_mag) if part.size >= need else np.nan)
            floors = np.asarray(floors)
            ok = np.isfinite(floors) & (floors > 0)
            if not ok.all():  # a short last block or one mostly in a gap: the segment's valid samples
                whole = hp[c0:c1] if guard is None else hp[c0:c1][~guard[c0:c1]]
                fallback = _noise_from_hp(whole if whole.size >= 256 else (hp if guard is None else hp[~guard]), fs, p)
                if not (np.isfinite(fallback) and fallback > 0):
                    return empty, []
                floors = np.where(ok, floors, fallback)
            new_floors = [float(f) for f in floors]
            # per sample: the floor of its block (the context takes the nearest block's)
            noise = _Blocks(np.concatenate((floors[:1], floors, floors[-1:])),
                            np.concatenate(([c0], np.diff(edges), [hp.size - c1])))
        idx, prom, env, env_pk, excess = _detect_core(hp, x, fs, p, noise, raw_residual=self._base is not None,
                                                      mag=mag, env=env_full)
        keep = (env_pk >= c0) & (env_pk < c1)
        idx, prom, env, env_pk, excess = idx[keep], prom[keep], env[keep], env_pk[keep], excess[keep]
        pk = burst_peaks(mag, idx, env_pk, max(int(round(p.envelope_s * fs)), 1) // 2)
        if guard is not None and idx.size:
            ok = ~(guard[idx] | guard[pk] | guard[env_pk])
            idx, prom, env, env_pk, excess, pk = idx[ok], prom[ok], env[ok], env_pk[ok], excess[ok], pk[ok]
        absolute = idx + lo
        floor_at = noise[env_pk] if noise.ndim else np.full(idx.size, float(noise))
        table = ImpactTable(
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
            noise_m_s2=_median(floor_at.copy()) if idx.size else float("nan"),
            fs=fs,
        )
        return table, new_floors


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
