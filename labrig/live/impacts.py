"""Impacts found while the samples arrive: the live view's one coupling to the impact detector.

:func:`impact_detector` is the only place in :mod:`labrig.live` that knows the detector's API
(:mod:`labrig.analysis.signals.impacts`); swap the detector here and nothing else changes.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["ImpactDetector", "impact_detector", "impact_classes", "NOISE_WINDOW_S"]

#: seconds of acceleration the detector measures its noise floor on before it reports impacts: its noise
#: block (``ImpactParams.noise_block_s``; 4 s for offline analysis). The display takes 0.5 s (2 revolutions
#: at 277 rpm): the detector reports per segment of four blocks, so an impact shows about 2 s after it happened.
NOISE_WINDOW_S = 0.5

#: ``detect(first_sample, accel_m_s2) -> (sample indices, peak |a| m/s^2, band-passed size m/s^2)`` of the
#: transients now final; the function's ``final_up_to()`` is the sample before which every one has been reported
ImpactDetector = Callable[[int, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


def impact_detector(fs: float) -> ImpactDetector:
    """A streaming detector for consecutive blocks of the follower acceleration.

    Parameters
    ----------
    fs : sample rate (Hz)

    Returns
    -------
    detect(first_sample, accel_m_s2)
        Give it the blocks in order (``first_sample``: absolute sample index of ``accel_m_s2[0]``,
        m/s^2). It returns the absolute sample indices (int64), the peak |acceleration| (m/s^2) and the
        band-passed size (m/s^2) of the transients that became final — every burst above the noise
        threshold; which of them are impacts is :func:`impact_classes`' call. A transient is reported
        once, a few hundred ms after it happened (the detector's context). After a gap (a block that does not follow the previous
        one) detection restarts at the new block, keeping the measured noise floor.
        ``detect.final_up_to()``: the absolute sample before which every impact has been reported
        (the detector's processed blocks less its overlap: an impact's onset lies at most that far back).
        ``detect.finish()``: the recording ended; returns the transients still held back (as ``detect``
        does) and from then on ``final_up_to()`` is the end of the data. Blocks given after it start a new
        detection, as after a gap.
    """
    from labrig.analysis.signals.impacts import ImpactParams, ImpactStream

    params = ImpactParams(noise_block_s=NOISE_WINDOW_S)
    state: dict = {"stream": None, "next": None, "finished": False}

    def detect(first_sample: int, accel_m_s2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        stream = state["stream"]
        found = []
        if stream is not None and (first_sample != state["next"] or state["finished"]):
            if not state["finished"]:
                found.append(stream.finish())
            state["finished"] = False  # data after finish(): detection starts again on it, as after a gap
            params_now = params if stream.noise is None else ImpactParams(noise_block_s=NOISE_WINDOW_S,
                                                                            noise_m_s2=float(stream.noise))
            stream = None
        else:
            params_now = params
        if stream is None:
            stream = state["stream"] = ImpactStream(fs, params_now, sample_offset=int(first_sample))
        found.append(stream.push(np.asarray(accel_m_s2, dtype=float)))
        state["next"] = int(first_sample) + len(accel_m_s2)
        return _columns(found)

    def final_up_to() -> int:
        stream = state["stream"]
        if stream is None:
            return 0
        if state["finished"]:
            return int(state["next"])
        return max(int(stream.emitted_up_to) - int(stream.overlap), 0)

    def finish() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        stream = state["stream"]
        found = [] if stream is None or state["finished"] else [stream.finish()]
        state["finished"] = stream is not None
        return _columns(found)

    detect.final_up_to = final_up_to  # type: ignore[attr-defined]
    detect.finish = finish  # type: ignore[attr-defined]
    return detect


def _columns(found: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sample indices, peak |a|, band-passed size) of the detector's transient tables, concatenated."""
    if not found:
        return np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0)
    return (np.concatenate([t.sample for t in found]).astype(np.int64),
            np.concatenate([t.peak_m_s2 for t in found]).astype(float),
            np.concatenate([t.size_m_s2 for t in found]).astype(float))


def impact_classes(samples: np.ndarray, sizes_m_s2: np.ndarray, pulses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which transients are impacts, by the analysis' own rule, and the revolution each lies in.

    The crank angle of a transient is linear between the index pulses around it (in the open revolution
    after the last pulse, at the last revolution's speed); then
    :func:`~labrig.analysis.signals.impact_clusters.classify_clusters` with the analysis' defaults
    (:class:`~labrig.analysis.pipeline.PipelineParams`) over the revolutions the pulses delimit, so that the
    live view counts impacts as ``labrig analyze impacts`` does. Transients without an angle (before the
    first pulse, or a revolution later than one period after the last) are not impacts.

    Parameters
    ----------
    samples : transient sample indices (int)
    sizes_m_s2 : their band-passed sizes (m/s^2)
    pulses : crank index pulse sample indices, ascending

    Returns
    -------
    is_impact : bool array
    revolution : int array, the index into ``pulses`` of the pulse before each transient (-1: before the first)

    Examples
    --------
    Eight revolutions of 1000 samples with a strong transient at 90 deg and a faint one at 200 deg in each:

    >>> pulses = np.arange(0, 9000, 1000)
    >>> samples = np.concatenate([pulses[:-1] + 250, pulses[:-1] + 556])
    >>> sizes = np.concatenate([np.full(8, 300.0), np.full(8, 20.0)])
    >>> is_impact, rev = impact_classes(samples, sizes, pulses)
    >>> int(is_impact.sum()), bool(is_impact[:8].all()), rev[:3].tolist()
    (8, True, [0, 1, 2])
    """
    from labrig.analysis.pipeline.params import PipelineParams
    from labrig.analysis.signals.impact_clusters import classify_clusters
    from labrig.analysis.signals.impacts import IMPACT_COLUMNS, ImpactTable

    s = np.asarray(samples, dtype=np.int64)
    pulses = np.asarray(pulses, dtype=np.int64)
    rev = np.searchsorted(pulses, s, side="right") - 1
    angle = np.full(s.size, np.nan)
    if pulses.size >= 2:
        period = np.diff(pulses).astype(float)
        k = np.minimum(rev, period.size - 1)  # the open revolution at the last revolution's period
        ok = rev >= 0
        angle[ok] = 360.0 * (s[ok] - pulses[rev[ok]]) / period[k[ok]]
        angle[angle >= 360.0] = np.nan
    n = s.size
    table = ImpactTable(**{c: np.zeros(n, dtype=np.int64 if c in ("sample", "revolution", "peak_sample") else float)
                           for c in IMPACT_COLUMNS}, noise_m_s2=float("nan"), fs=1.0)
    table.crank_angle_deg[:] = angle
    table.size_m_s2[:] = np.asarray(sizes_m_s2, dtype=float)
    p = PipelineParams()
    is_impact, _, _ = classify_clusters(table, min_cluster_fraction=p.min_cluster_fraction,
                                        min_rate=p.min_cluster_rate, n_revolutions=max(pulses.size - 1, 1))
    return is_impact, rev
