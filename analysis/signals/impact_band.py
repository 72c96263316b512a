"""The impact band and its noise floor: the zero-phase high-pass, the RMS envelope and the robust per-block noise
sigma (split from :mod:`labrig.analysis.signals.impacts`, which re-exports the public names; docs/analysis.md §2,
steps 1-3)."""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy import ndimage, signal

from labrig.analysis.signals import kernel
from labrig.analysis.signals.cycles import FS
from labrig.analysis.signals.impact_params import MAD_TO_SIGMA, ImpactParams
from labrig.errors import AnalysisError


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
    return highpass_many([accel_m_s2], fs, params)[0]


def highpass_many(signals: list[np.ndarray], fs: float = FS, params: ImpactParams = ImpactParams()
                  ) -> list[np.ndarray]:
    """:func:`highpass` of each signal (the compiled kernel filters two at a time, step by step: the same
    values, in less time).

    Examples
    --------
    >>> import numpy as np
    >>> a, b = np.random.default_rng(1).normal(size=(2, 3000))
    >>> [bool(np.array_equal(y, highpass(x))) for x, y in zip((a, b[:2000]), highpass_many([a, b[:2000]]))]
    [True, True]
    """
    xs = [np.asarray(x, dtype=float) for x in signals]
    if params.highpass_hz is None:
        return [x - np.median(x) if x.size else x for x in xs]
    key = (float(params.highpass_hz), int(params.filter_order), float(fs))
    sos = _highpass_sos(*key)
    # scipy's default padlen: 3 x the taps, less the zero ones of an odd order's first-order section
    taps = 2 * sos.shape[0] + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    pads = [min(3 * taps, max(x.size - 1, 0)) for x in xs]
    zi = _highpass_zi(*key)
    compiled = kernel.filtfilt(sos, zi, list(zip(xs, pads)))
    if compiled is not None:  # the same values, without the copies between the steps
        return compiled
    return [_filtfilt(sos, zi, x, pad) for x, pad in zip(xs, pads)]


def _filtfilt(sos: np.ndarray, zi: np.ndarray, x: np.ndarray, pad: int) -> np.ndarray:
    """scipy's ``sosfiltfilt(sos, x)`` (odd extension by ``pad``), with ``zi = sosfilt_zi(sos)`` given."""
    if pad < 1:
        return signal.sosfiltfilt(sos, x, padlen=0) if x.size else x
    ext = np.concatenate((2 * x[0] - x[pad:0:-1], x, 2 * x[-1] - x[-2:-pad - 2:-1]))
    y, _ = signal.sosfilt(sos, ext, zi=zi * ext[0])
    y, _ = signal.sosfilt(sos, y[::-1], zi=zi * y[-1])
    return y[::-1][pad:-pad]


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


def _loud_near(mag: np.ndarray, level: float, half: int, step: int) -> np.ndarray:
    """At every ``step``-th sample: is a sample of ``mag`` above ``level`` within ``half`` samples?

    ``_dilate(mag > level, half)[::step]`` exactly (a window clipped to the array, as the running maximum's
    reflected edges are), but the dilation is evaluated only where it is read: the loud samples (found at full
    rate) are merged into runs of overlapping windows, and each run marks the read samples inside it.

    >>> _loud_near(np.array([0, 0, 0, 0, 9, 0, 0, 0, 0, 0.0]), 5.0, 1, 3).tolist()
    [False, True, False, False]
    """
    idx = np.flatnonzero(mag > level)
    m = (mag.size - 1) // step + 1  # the read samples 0, step, 2 step, ...
    if idx.size == 0:
        return np.zeros(m, dtype=bool)
    # (slicing arithmetic, not np.diff / np.clip: their Python overhead was a third of this function's cost)
    brk = np.flatnonzero(idx[1:] - idx[:-1] > 2 * half + 1)  # windows [i - half, i + half] apart: a new run
    bounds = np.empty(2 * brk.size + 4, dtype=np.intp)  # 0, first read sample of each run, its end, ..., m
    bounds[0], bounds[-1] = 0, m
    bounds[1], bounds[-2] = idx[0], idx[-1]
    bounds[3:-2:2], bounds[2:-3:2] = idx[brk + 1], idx[brk]
    bounds[1:-1:2] += step - 1 - half  # ceil((start - half) / step)
    bounds[2:-1:2] += step + half  # floor((end + half) / step) + 1
    inner = bounds[1:-1]
    inner //= step
    np.maximum(inner, 0, out=inner)
    np.minimum(inner, m, out=inner)
    inside = np.zeros(bounds.size - 1, dtype=bool)
    inside[1::2] = True
    return np.repeat(inside, bounds[1:] - bounds[:-1])


def _median(a: np.ndarray) -> float:
    """``np.median`` of a 1-D float array (the same value: the middle one, or the mean of the middle two; NaN if
    any is NaN), by one in-place single-``kth`` partition of ``a`` (which it reorders): ``np.median``
    partitions at ``[k - 1, k, -1]``, which costs 4 x as much on the noise floor's 4096-sample medians. (Of
    a 0.0 and a -0.0 in the middle either may come out: equal values, the sign of a zero aside.)

    >>> bool(_median(np.array([3.0, 1.0, 2.0, 10.0])) == np.median([3.0, 1.0, 2.0, 10.0]))
    True
    """
    n = a.size
    if n == 0 or np.isnan(a).any():
        return float("nan")
    k = n // 2
    a.partition(k)
    if n % 2:
        return float(a[k])
    return float((a[:k].max() + a[k]) / 2.0)  # a[:k] holds the k smallest: its max is the (k-1)-th


def _noise_from_hp(hp: np.ndarray, fs: float, params: ImpactParams, mag: np.ndarray | None = None, *,
                   compiled: bool | None = None) -> float:
    """Robust noise sigma (m/s^2) of band-passed (zero-median) samples: 1.4826 x median |hp|, re-estimated
    twice with the samples near loud bursts (> 5 sigma, +- refractory) masked out, raised to the RMS of the
    samples away from anything above 6 sigma if that is larger (heavy-tailed noise). The loud samples are
    found at full rate (a 1.5 kHz ringing sampled sparsely would slip through the mask); the medians and the
    RMS are taken over every k-th remaining sample (at most ``NOISE_SUBSAMPLE`` of them), and the mask is
    evaluated only there (``_loud_near``). All of it runs compiled when the kernel is built (``compiled``
    forces a path; the same value).
    ``mag``: ``np.abs(hp)`` if the caller has it."""
    hp = np.asarray(hp, dtype=float)
    if hp.size == 0:
        return float("nan")
    mag = np.abs(hp) if mag is None else mag
    half = max(int(round(params.refractory_s * fs)), 1)
    half_rms = max(int(round(0.003 * fs)), 1)
    if compiled is not False:
        sigma = kernel.noise_floor(hp, mag, half, half_rms, NOISE_SUBSAMPLE)
        if sigma is not None:  # the whole of what follows, compiled: the same value
            return sigma
    step = max(1, mag.size // NOISE_SUBSAMPLE)
    sub = mag[::step]
    sigma = float(MAD_TO_SIGMA * _median(sub.copy()))
    # the ringing bursts inflate the MAD by the fraction of samples they cover (up to ~20 % at 554 rpm):
    # mask everything within +-refractory of a sample above 5 sigma and re-estimate (twice)
    for _ in range(2):
        if not np.isfinite(sigma) or sigma <= 0:
            break
        quiet = sub[~_loud_near(mag, 5.0 * sigma, half, step)]
        if quiet.size < max(25, sub.size // 5):
            break
        # a sample of Gaussian noise truncated by the mask loses almost nothing at 5 sigma: no correction needed
        sigma = float(MAD_TO_SIGMA * _median(quiet))
    # the MAD underestimates the RMS of heavy-tailed noise (Laplace: by 27 %), which would put the thresholds
    # too low: also take the RMS of the samples away from anything above 6 sigma (+-3 ms), and use the larger
    if np.isfinite(sigma) and sigma > 0:
        quiet = hp[::step][~_loud_near(mag, 6.0 * sigma, half_rms, step)]
        if quiet.size >= max(25, sub.size // 5):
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
