"""Impact episodes and their dating: the bursts of one bounce train are one impact, dated at its first contact.

Split from :mod:`labrig.analysis.signals.impacts` (the band, the noise floor and the burst finder stay there;
this module groups the bursts it finds and places them in time). docs/analysis.md §2, "Episodes".

A journal striking the sleeve of a clearance joint rarely stops at one contact: it rebounds and the mechanism
drives it back, so it strikes again 2-5 ms later, several times (a bounce train; the largest contact need not
be the first). Each contact rings the structure; the record shows one active stretch whose envelope dips
between contacts but does not settle in the noise. An **episode** is such a stretch: the samples where the
envelope is at or above the detection threshold, quiet stretches shorter than ``quiet_s`` bridged. All the
bursts the finder picks in one episode are one impact, represented by its largest burst and dated at the
episode's first rise: the first sample from the episode's start whose envelope reaches
``max(threshold, onset_fraction x the episode's envelope peak)``, then the first sample there whose |band|
exceeds that level.
"""
from __future__ import annotations

import numpy as np

from labrig.analysis.signals import kernel


def active_runs(env: np.ndarray, level: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Stretches where ``env >= level``: (first samples, last samples), inclusive, in order.

    >>> active_runs(np.array([0, 5, 6, 0, 0, 7, 0.0]), 4.0)
    (array([1, 5]), array([2, 5]))
    """
    on = np.asarray(env) >= level
    if on.size == 0:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    change = np.flatnonzero(on[1:] != on[:-1]) + 1  # the first sample of each new stretch (on or off)
    rises = change[on[change]]
    falls = change[~on[change]] - 1
    if on[0]:
        rises = np.concatenate(([0], rises))
    if on[-1]:
        falls = np.concatenate((falls, [on.size - 1]))
    return rises, falls


def group_episodes(env: np.ndarray, level: np.ndarray | float, peaks: np.ndarray, heights: np.ndarray,
                   quiet: int, max_span: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Group burst peaks (envelope peak samples, in order) into episodes.

    Two consecutive peaks are one episode when the envelope between them never stays below ``level`` for
    ``quiet`` samples or more, as long as the episode spans at most ``max_span`` samples from its first rise
    (a longer stretch of activity is cut into episodes of that span, so that a bounded context suffices). An
    episode starts at the earliest active stretch before its first peak that no such quiet separates from it;
    a chain of such stretches back to the previous peak's stretch joins the two peaks.

    Returns
    -------
    rep : int array
        Index (into ``peaks``) of each episode's representative, its largest burst.
    start : int array
        Each episode's first sample at or above ``level`` (the start of its first active stretch).
    first : int array
        Index (into ``peaks``) of each episode's first burst.

    >>> env = np.zeros(100); env[10:14] = 9; env[16:20] = 20; env[60:64] = 8
    >>> group_episodes(env, 4.0, np.array([12, 18, 62]), np.array([9.0, 20.0, 8.0]), quiet=5, max_span=50)
    (array([1, 2]), array([10, 60]), array([0, 2]))
    """
    peaks = np.asarray(peaks, dtype=np.int64)
    heights = np.asarray(heights)
    n = peaks.size
    if n == 0:
        z = np.zeros(0, dtype=np.int64)
        return z, z.copy(), z.copy()
    starts, ends = active_runs(env, level)
    compiled = kernel.group_episodes(starts, ends, peaks, heights, quiet, max_span)
    if compiled is not None:  # the same episodes, in one walk
        return compiled
    run = np.searchsorted(starts, peaks, side="right") - 1
    # a peak below the level (a slow spike found in the residual) is a stretch of its own
    outside = (run < 0) | (ends[np.maximum(run, 0)] < peaks) if starts.size else np.ones(n, bool)
    inside = ~outside
    # the first stretch of each peak's train: walk back from its own stretch through the stretches no quiet of
    # ``quiet`` samples separates (a first graze whose own peak the finder dropped — a larger burst within its
    # refractory — still starts the train), not past the previous peak's stretch, nor to one starting more
    # than ``max_span`` before the peak. Each bound stops the walk for good, so the walk ends at the largest.
    r = np.maximum(run, 0)
    if starts.size:
        sep = np.ones(starts.size, dtype=bool)  # a quiet of ``quiet`` samples or more before stretch k
        sep[1:] = starts[1:] - ends[:-1] - 1 >= quiet
        chain_from = np.maximum.accumulate(np.where(sep, np.arange(starts.size), 0))
        prev_in = np.concatenate(([False], inside[:-1]))
        prev_run = np.concatenate(([0], r[:-1]))
        lower = np.maximum.reduce([chain_from[r], np.where(prev_in, prev_run, 0),
                                   np.searchsorted(starts, peaks - max_span, side="left")])
        r = np.where(inside, np.minimum(r, lower), r)
        # chained to the previous peak (its stretch is where this train starts): the same episode, while the
        # episode spans at most ``max_span`` from its first rise
        chained = inside & prev_in & (r == prev_run)
    else:
        chained = np.zeros(n, dtype=bool)
    begin = np.where(inside, starts[r] if starts.size else peaks, peaks)  # an episode's start if one begins here
    first = np.flatnonzero(~chained)
    group_end = np.concatenate((first[1:], [n])) - 1
    too_long = np.flatnonzero(peaks[group_end] - begin[first] > max_span)
    if too_long.size:  # chains longer than max_span (long activity): cut them where the span is exceeded
        extra = []
        for g in too_long:  # a few chains, their peaks in order
            span_start = begin[first[g]]
            for i in range(first[g] + 1, group_end[g] + 1):
                if peaks[i] - span_start > max_span:
                    extra.append(i)
                    span_start = begin[i]
        first = np.union1d(first, np.asarray(extra, dtype=first.dtype))
    # each episode's representative: its largest burst (the first of equal ones)
    opens = np.zeros(n, dtype=np.intp)
    opens[first] = 1
    episode = np.cumsum(opens) - 1
    best = np.maximum.reduceat(heights, first)
    top = np.flatnonzero(heights == best[episode])
    rep = top[np.concatenate(([True], episode[top[1:]] != episode[top[:-1]]))]
    return rep.astype(np.int64), begin[first].astype(np.int64), first.astype(np.int64)


def episode_onsets(env: np.ndarray, mag: np.ndarray, start: np.ndarray, rep_peak: np.ndarray, height: np.ndarray,
                   episode_level: np.ndarray, onset_fraction: float, half: int, lower: np.ndarray) -> np.ndarray:
    """Onset sample of each episode (vectorised over episodes).

    1. the first contact: from the episode's ``start`` (its first sample at the detection threshold) to its
       representative's envelope peak ``rep_peak``, the first sample whose envelope reaches ``episode_level``
       (a fraction of the episode's peak: small grazes before the train are skipped);
    2. that contact's own envelope peak: the largest envelope within one envelope window after it (never past
       ``rep_peak``);
    3. its rise: the first sample from step 1 on whose envelope reaches ``max(height, onset_fraction x``
       that peak ``)``, then, from half an envelope window before it (never before ``lower``), the first sample
       whose ``mag`` (|band|) exceeds that level. For a single burst this is its half-peak rise.

    >>> env = np.array([0, 0, 1, 3, 9, 10, 4, 0.0]); mag = np.array([0, 0, 0, 2, 11, 6, 3, 0.0])
    >>> episode_onsets(env, mag, np.array([2]), np.array([5]), np.array([1.0]), np.array([2.5]), 0.5, 1,
    ...                np.array([0])).tolist()
    [4]
    """
    start = np.asarray(start, dtype=np.int64)
    rep_peak = np.asarray(rep_peak, dtype=np.int64)
    if start.size == 0:
        return start
    compiled = kernel.episode_onsets(env, mag, start, rep_peak, height, episode_level, onset_fraction, half, lower)
    if compiled is not None:  # the same onsets, each window walked instead of gathered
        return compiled
    rows = np.arange(start.size)
    span = int((rep_peak - start).max()) + 1
    cand = np.minimum(start[:, None] + np.arange(span)[None, :], rep_peak[:, None])
    hit = env[cand] >= episode_level[:, None]
    first = np.where(hit.any(axis=1), cand[rows, np.argmax(hit, axis=1)], rep_peak)
    look = np.minimum(first[:, None] + np.arange(2 * half + 2)[None, :], rep_peak[:, None])
    level = np.maximum(height, onset_fraction * env[look].max(axis=1))
    back = np.maximum(first - 2 * half - 2, start)
    cand = np.minimum(back[:, None] + np.arange(int((first - back).max()) + 2 * half + 3)[None, :], rep_peak[:, None])
    hit = env[cand] >= level[:, None]
    rise = np.where(hit.any(axis=1), cand[rows, np.argmax(hit, axis=1)], first)
    lo = np.maximum(np.maximum(rise - half - 1, lower), 0)
    cand = np.minimum(lo[:, None] + np.arange(2 * half + 3)[None, :], rep_peak[:, None])
    above = mag[cand] > level[:, None]
    return np.where(above.any(axis=1), cand[rows, np.argmax(above, axis=1)], rise).astype(np.int64)


def burst_peaks(mag: np.ndarray, onset: np.ndarray, env_peak: np.ndarray, half: int) -> np.ndarray:
    """Sample of the largest |band-passed a| from each burst's onset to its envelope peak + half a window.

    >>> burst_peaks(np.array([0, 1, 5, 2, 9.0]), np.array([1]), np.array([2]), 1).tolist()
    [2]
    """
    if onset.size == 0:
        return onset.astype(np.int64)
    compiled = kernel.burst_peaks(mag, onset, env_peak, half)
    if compiled is not None:  # the same samples, each window walked instead of gathered
        return compiled
    hi = np.maximum(env_peak + half, onset)
    span = int((hi - onset).max()) + 1
    cand = onset[:, None] + np.arange(span)[None, :]
    cand = np.clip(np.where(cand <= hi[:, None], cand, onset[:, None]), 0, mag.size - 1)
    return cand[np.arange(onset.size), np.argmax(mag[cand], axis=1)].astype(np.int64)


def window_peaks(values: np.ndarray, local_idx: np.ndarray, w: int, env_peak_idx: np.ndarray | None = None, *,
                 nonnegative: bool = False) -> np.ndarray:
    """max |values| from ``w`` samples before each impact sample to ``w`` after its envelope peak (the whole
    burst; windows clipped to the array). ``nonnegative``: ``values`` are magnitudes already (no abs taken).

    One ``np.maximum.reduceat`` over the windows' bounds (a pass over the array, whatever the windows' lengths).

    >>> window_peaks(np.array([0, -7, 1, 2, 3, 0, 0, 8.0]), np.array([2]), 1, np.array([4])).tolist()
    [7.0]
    """
    if local_idx.size == 0:
        return np.zeros(0)
    last = np.size(values) - 1
    hi_idx = local_idx if env_peak_idx is None else np.maximum(env_peak_idx, local_idx)
    hi = np.minimum(hi_idx + w, last)  # inclusive
    compiled = kernel.window_max(values, np.maximum(local_idx - w, 0), hi, absolute=not nonnegative)
    if compiled is not None:  # the same maxima, reading only the windows
        return compiled
    mag = np.asarray(values) if nonnegative else np.abs(values)
    bounds = np.empty(2 * local_idx.size, dtype=np.intp)
    bounds[0::2] = np.maximum(local_idx - w, 0)
    bounds[1::2] = np.minimum(hi + 1, last)  # reduceat's bounds stay inside the array: the last sample below
    out = np.maximum.reduceat(mag, bounds)[0::2]
    at_end = hi == last
    if at_end.any():
        out[at_end] = np.maximum(out[at_end], mag[last])
    return out
