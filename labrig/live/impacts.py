"""Impacts found while the samples arrive: the live view's one coupling to the impact detector.

:func:`impact_detector` is the only place in :mod:`labrig.live` that knows the detector's API
(:mod:`labrig.analysis.signals.impacts`); swap the detector here and nothing else changes.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["ImpactDetector", "impact_detector", "NOISE_WINDOW_S"]

#: seconds of acceleration the detector measures its noise floor on before it reports impacts: its noise
#: block (``ImpactParams.noise_block_s``; 4 s for offline analysis). The display takes 0.5 s (2 revolutions
#: at 277 rpm): the detector reports per segment of four blocks, so an impact shows about 2 s after it happened.
NOISE_WINDOW_S = 0.5

#: ``detect(first_sample, accel_m_s2) -> (sample indices, peak |a| m/s^2)`` of the impacts now final; the
#: function's ``final_up_to()`` is the sample before which every impact has been reported
ImpactDetector = Callable[[int, np.ndarray], tuple[np.ndarray, np.ndarray]]


def impact_detector(fs: float) -> ImpactDetector:
    """A streaming detector for consecutive blocks of the follower acceleration.

    Parameters
    ----------
    fs : sample rate (Hz)

    Returns
    -------
    detect(first_sample, accel_m_s2)
        Give it the blocks in order (``first_sample``: absolute sample index of ``accel_m_s2[0]``,
        m/s^2). It returns the absolute sample indices (int64) and the peak |acceleration| (m/s^2) of
        the impacts that became final; an impact is reported once, a few hundred ms after it
        happened (the detector's context). After a gap (a block that does not follow the previous
        one) detection restarts at the new block, keeping the measured noise floor.
        ``detect.final_up_to()``: the absolute sample before which every impact has been reported
        (the detector's processed blocks less its overlap: an impact's onset lies at most that far back).
    """
    from labrig.analysis.signals.impacts import ImpactParams, ImpactStream

    params = ImpactParams(noise_block_s=NOISE_WINDOW_S)
    state: dict = {"stream": None, "next": None}

    def detect(first_sample: int, accel_m_s2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        stream = state["stream"]
        found = []
        if stream is not None and first_sample != state["next"]:
            found.append(stream.finish())
            params_now = params if stream.noise is None else ImpactParams(noise_block_s=NOISE_WINDOW_S,
                                                                            noise_m_s2=float(stream.noise))
            stream = None
        else:
            params_now = params
        if stream is None:
            stream = state["stream"] = ImpactStream(fs, params_now, sample_offset=int(first_sample))
        found.append(stream.push(np.asarray(accel_m_s2, dtype=float)))
        state["next"] = int(first_sample) + len(accel_m_s2)
        samples = np.concatenate([t.sample for t in found]).astype(np.int64)
        peaks = np.concatenate([t.peak_m_s2 for t in found]).astype(float)
        return samples, peaks

    def final_up_to() -> int:
        stream = state["stream"]
        return 0 if stream is None else max(int(stream.emitted_up_to) - int(stream.overlap), 0)

    detect.final_up_to = final_up_to  # type: ignore[attr-defined]
    return detect
