"""The analysis' per-sample loops (the impact detector's and the crank angle's): compiled when the optional C
extension ``_kernel`` (``_kernel*.c`` beside this file) was built at install time, else numpy and scipy. Both
give the same values bit for bit (tests/test_kernel.py), so a machine without a C compiler gets the same
results, only slower (``benchmarks/bench_analysis.py`` prints which path ran).

The compiled path wins by doing in one pass what numpy does in several, and only on the samples it needs:

* :func:`filtfilt` is the detector's zero-phase high-pass (scipy's ``sosfiltfilt``) without the copies between
  its steps, two segments at a time (two recursions step by step: the core overlaps their latency);
* :func:`envelope` gives the RMS envelope and ``|hp|`` in one pass (numpy: square, running mean, clip, square
  root, absolute value);
* :func:`find_peaks` is ``scipy.signal.find_peaks`` (height per sample, distance, prominence with ``wlen``,
  width): the local maxima and the height test are one compiled pass, so the distance rule and the
  prominences (scipy's own ``peak_prominences`` and ``peak_widths``) run on the few peaks above the height
  instead of on every local maximum of the envelope;
* :func:`speed_angle` is the speed-weighted crank angle and revolution of every sample in two passes (numpy: a
  dozen);
* :func:`interp_many` is ``np.interp`` of several signals at the same points, each point's interval found once
  (the cycle profiles resample four channels on one crank-angle grid);
* :func:`group_episodes` groups the bursts into episodes in one walk (numpy: a dozen array steps per segment);
* :func:`episode_onsets` and :func:`burst_peaks` walk each burst's windows, where numpy gathered a bursts x
  longest-window matrix;
* :func:`window_max` is the largest |value| in each burst's window, reading only the windows;
* :func:`noise_floor` is a block's whole noise floor (``impact_band._noise_from_hp``): its masked reads in one
  pass each, its medians by radix select, its RMS by numpy's pairwise sums.
"""
from __future__ import annotations

import os

import numpy as np
from scipy import ndimage, signal

from labrig.errors import AnalysisError

try:  # built by setuptools from _kernel.c (optional: no compiler, no extension)
    from labrig.analysis.signals import _kernel as _k
except ImportError:  # pragma: no cover - exercised on machines without a compiler
    _k = None

#: True when the compiled loops are in use (``LABRIG_NO_KERNEL=1`` in the environment: the numpy / scipy path,
#: as on a machine without a compiler)
COMPILED = _k is not None and not os.environ.get("LABRIG_NO_KERNEL")
TWO_PI = 2.0 * np.pi  # cycles.TWO_PI (this module sits below cycles)


def _on() -> bool:
    """The compiled loops are built and in use (the numpy / scipy path is taken otherwise)."""
    return _k is not None and COMPILED


def _use(compiled: bool | None) -> bool:
    if compiled and _k is None:
        raise AnalysisError("the compiled analysis kernel is not built; reinstall labrig where a C compiler is")
    return COMPILED if compiled is None else bool(compiled)


def find_peaks(x: np.ndarray, *, height: float | np.ndarray, prominence: float | np.ndarray | None = None,
               distance: float | None = None, wlen: int | None = None, width: float | None = None,
               rel_height: float = 0.5, compiled: bool | None = None) -> tuple[np.ndarray, dict]:
    """``scipy.signal.find_peaks(x, height=..., prominence=..., distance=..., wlen=..., width=..., rel_height=...)``
    with a lower bound on the height only (the detector's use), the same peaks and the properties
    ``peak_heights``, ``prominences``, ``left_bases``, ``right_bases`` (and the width ones with ``width``).

    ``compiled``: force the compiled (True) or the scipy path (False); default: compiled if built.

    Examples
    --------
    >>> x = np.array([0, 5, 0, 3, 0, 9, 9, 0, 1, 0.0])
    >>> find_peaks(x, height=2.0, distance=3)[0].tolist()
    [1, 5]
    >>> find_peaks(x, height=2.0, distance=3, compiled=False)[0].tolist()
    [1, 5]
    """
    if not _use(compiled):
        return signal.find_peaks(x, height=height, prominence=prominence, distance=distance, wlen=wlen,
                                 width=width, rel_height=rel_height)
    x = np.ascontiguousarray(x, dtype=np.float64)
    if x.ndim != 1:
        raise ValueError("`x` must be a 1-D array")
    h = np.ascontiguousarray(height, dtype=np.float64).reshape(-1)
    if h.size not in (1, x.size):
        raise ValueError("array size of lower interval border must match x")
    if distance is not None and distance < 1:
        raise ValueError("`distance` must be greater or equal to 1")
    out = np.empty(x.size // 2 + 1, dtype=np.int64)
    h_low = float(h.min()) if h.size else 0.0
    peaks = out[:_k.local_peaks(x, h, h_low if h_low == h_low else -np.inf, out)].astype(np.intp)
    props = {"peak_heights": x[peaks]}
    if distance is not None and peaks.size:
        keep = np.empty(peaks.size, dtype=np.uint8)
        _k.select_distance(peaks.astype(np.int64), np.argsort(props["peak_heights"]).astype(np.int64),
                           int(np.ceil(distance)), keep)
        peaks, props = _keep(peaks, props, keep.view(bool))
    if prominence is not None or width is not None:
        props.update(zip(("prominences", "left_bases", "right_bases"), signal.peak_prominences(x, peaks, wlen=wlen)))
    if prominence is not None:
        peaks, props = _keep(peaks, props, _lower(prominence, peaks) <= props["prominences"])
    if width is not None:
        props.update(zip(("widths", "width_heights", "left_ips", "right_ips"),
                         signal.peak_widths(x, peaks, rel_height,
                                            (props["prominences"], props["left_bases"], props["right_bases"]))))
        peaks, props = _keep(peaks, props, _lower(width, peaks) <= props["widths"])
    return peaks, props


def envelope(hp: np.ndarray, size: int, *, compiled: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """RMS envelope ``sqrt(moving mean of hp**2 over size samples)`` (``scipy.ndimage.uniform_filter1d``, mode
    "nearest"; ``size <= 1``: ``|hp|``) and ``|hp|``, in one compiled pass when built.

    >>> env, mag = envelope(np.array([0.0, 3.0, 0.0, -4.0, 0.0]), 2)
    >>> env.round(3).tolist(), mag.tolist()
    ([0.0, 2.121, 2.121, 2.828, 2.828], [0.0, 3.0, 0.0, 4.0, 0.0])
    """
    hp = np.ascontiguousarray(hp, dtype=np.float64)
    if size <= 1:
        mag = np.abs(hp)
        return mag, mag
    if not _use(compiled):
        env = ndimage.uniform_filter1d(hp * hp, size=size, mode="nearest")
        np.sqrt(np.maximum(env, 0.0, out=env), out=env)  # the running mean can round to -1e-13 after a big step
        return env, np.abs(hp)
    env, mag = np.empty_like(hp), np.empty_like(hp)
    _k.envelope(hp, int(size), env, mag)
    return env, mag


def speed_angle(speed_rpm: np.ndarray, fs: float, pulses_local: np.ndarray, pulse_angle: np.ndarray,
                index_angle_rad: float, rev_max: int) -> tuple[np.ndarray, np.ndarray] | str | None:
    """The compiled speed-weighted crank angle of :func:`~labrig.analysis.signals.cycles.crank_angle` (which
    holds the method and the numpy path): angle (rad) and revolution of every sample, or None when the kernel
    is not built or the integrated speed is not finite (the numpy path then runs); :data:`NOT_POSITIVE` when a
    speed is not positive (checked in the same pass)."""
    if not _on():
        return None
    speed = np.ascontiguousarray(speed_rpm, dtype=np.float64)
    angle, revolution = np.empty(speed.size), np.empty(speed.size, dtype=np.int64)
    status = _k.speed_angle(speed, TWO_PI / 60.0, float(fs), np.ascontiguousarray(pulses_local, dtype=np.int64),
                            np.ascontiguousarray(pulse_angle, dtype=np.float64), float(index_angle_rad), TWO_PI,
                            int(rev_max), angle, revolution)
    return NOT_POSITIVE if status == 2 else ((angle, revolution) if status == 1 else None)


def interp_many(x: np.ndarray, xp: np.ndarray, fps: list[np.ndarray]) -> list[np.ndarray]:
    """``[np.interp(x, xp, fp) for fp in fps]``, bit for bit, the interval of each ``x`` found once for all the
    signals (compiled; numpy's own ``np.interp`` when the kernel is not built, for more than 8 signals, for
    anything but real 1-D arrays of one length, or unless ``xp`` is finite and strictly increasing, as a crank
    angle is).

    Examples
    --------
    >>> xp = np.array([0.0, 1.0, 3.0])
    >>> [v.tolist() for v in interp_many(np.array([-1.0, 0.5, 1.0, 2.0, 5.0]), xp, [xp * 2, -xp])]
    [[0.0, 1.0, 2.0, 4.0, 6.0], [-0.0, -0.5, -1.0, -2.0, -3.0]]
    """
    fps = list(fps)
    arrays = [np.asarray(a) for a in (x, xp, *fps)]
    # real 1-D arrays that become float64 without loss (np.interp's own cast), else np.interp with its errors
    plain = all(a.ndim == 1 and np.can_cast(a.dtype, np.float64) for a in arrays)
    if _on() and 1 <= len(fps) <= 8 and plain and all(a.size == arrays[1].size for a in arrays[2:]):
        x, xp, *fps = (np.ascontiguousarray(a, dtype=np.float64) for a in arrays)
        out = [np.empty(x.size) for _ in fps]
        if _k.interp_many(x, xp, tuple(fps), tuple(out)):
            return out
    return [np.interp(x, xp, fp) for fp in fps]


#: :func:`speed_angle`'s answer when a speed is not positive
NOT_POSITIVE = "not positive"


def filtfilt(sos: np.ndarray, zi: np.ndarray, signals: list[tuple[np.ndarray, int]]) -> list[np.ndarray] | None:
    """The compiled zero-phase filter of :func:`~labrig.analysis.signals.impact_band.highpass_many` (which holds
    the method and the scipy path) of each ``(x, pad)``, two at a time (their recursions step by step together:
    the same values, in less time): None when the kernel is not built or a signal is too short for its ``pad``."""
    if not _on() or not all(1 <= pad < np.size(x) for x, pad in signals):
        return None
    sos = np.ascontiguousarray(sos, dtype=np.float64)
    zi = np.ascontiguousarray(zi, dtype=np.float64)
    work = [(np.ascontiguousarray(x, dtype=np.float64), int(pad)) for x, pad in signals]
    out = [np.empty_like(x) for x, _ in work]
    for i in range(0, len(work), 2):  # a few signals per call
        _k.filtfilt(sos, zi, *((x, pad, np.empty(x.size + 2 * pad), y)
                               for (x, pad), y in zip(work[i:i + 2], out[i:i + 2])))
    return out


def noise_floor(hp: np.ndarray, mag: np.ndarray, half: int, half_rms: int, subsample: int) -> float | None:
    """The compiled noise floor of one block, :func:`~labrig.analysis.signals.impact_band._noise_from_hp` whole
    (which holds the method and the numpy path; its medians here by radix select on the values' bit patterns, its
    RMS by numpy's own pairwise summation): None when the kernel is not built."""
    if not _on():
        return None
    return _k.noise_floor(np.ascontiguousarray(hp, dtype=np.float64), np.ascontiguousarray(mag, dtype=np.float64),
                          int(half), int(half_rms), int(subsample))


def window_max(values: np.ndarray, lo: np.ndarray, hi: np.ndarray, *, absolute: bool) -> np.ndarray | None:
    """The compiled maximum of ``values[lo[i]:hi[i] + 1]`` (of ``|values|`` if ``absolute``), or None when the
    kernel is not built (:func:`~labrig.analysis.signals.impact_episodes.window_peaks` holds the numpy path)."""
    if not _on():
        return None
    out = np.empty(np.size(lo))
    _k.window_max(np.ascontiguousarray(values, dtype=np.float64), np.ascontiguousarray(lo, dtype=np.int64),
                  np.ascontiguousarray(hi, dtype=np.int64), bool(absolute), out)
    return out


def burst_peaks(mag: np.ndarray, onset: np.ndarray, env_peak: np.ndarray, half: int) -> np.ndarray | None:
    """The compiled :func:`~labrig.analysis.signals.impact_episodes.burst_peaks`, or None when not built."""
    if not _on() or np.size(mag) == 0:
        return None
    out = np.empty(np.size(onset), dtype=np.int64)
    _k.burst_peaks(np.ascontiguousarray(mag, dtype=np.float64), np.ascontiguousarray(onset, dtype=np.int64),
                   np.ascontiguousarray(env_peak, dtype=np.int64), int(half), out)
    return out


def episode_onsets(env: np.ndarray, mag: np.ndarray, start: np.ndarray, rep_peak: np.ndarray, height: np.ndarray,
                   episode_level: np.ndarray, onset_fraction: float, half: int, lower: np.ndarray) -> np.ndarray | None:
    """The compiled :func:`~labrig.analysis.signals.impact_episodes.episode_onsets`, or None when not built."""
    if not _on():
        return None
    f64 = lambda a: np.ascontiguousarray(np.broadcast_to(a, np.shape(start)), dtype=np.float64)  # noqa: E731
    i64 = lambda a: np.ascontiguousarray(a, dtype=np.int64)  # noqa: E731
    out = np.empty(np.size(start), dtype=np.int64)
    _k.episode_onsets(np.ascontiguousarray(env, dtype=np.float64), np.ascontiguousarray(mag, dtype=np.float64),
                      i64(start), i64(rep_peak), f64(height), f64(episode_level), float(onset_fraction), int(half),
                      i64(np.broadcast_to(lower, np.shape(start))), out)
    return out


def group_episodes(starts: np.ndarray, ends: np.ndarray, peaks: np.ndarray, heights: np.ndarray, quiet: int,
                   max_span: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The compiled :func:`~labrig.analysis.signals.impact_episodes.group_episodes` on the active stretches
    ``starts``/``ends`` (its :func:`active_runs`), or None when the kernel is not built."""
    if not _on():
        return None
    n = np.size(peaks)
    rep, begin, first = (np.empty(n, dtype=np.int64) for _ in range(3))
    n_ep, n_rep = _k.group_episodes(np.ascontiguousarray(starts, dtype=np.int64), np.ascontiguousarray(ends, dtype=np.int64),
                                    np.ascontiguousarray(peaks, dtype=np.int64),
                                    np.ascontiguousarray(heights, dtype=np.float64), int(quiet), int(max_span),
                                    rep, begin, first)
    return rep[:n_rep], begin[:n_ep], first[:n_ep]


def _lower(bound: float | np.ndarray, peaks: np.ndarray) -> float | np.ndarray:
    return bound[peaks] if isinstance(bound, np.ndarray) else bound


def _keep(peaks: np.ndarray, props: dict, keep: np.ndarray) -> tuple[np.ndarray, dict]:
    return peaks[keep], {k: v[keep] for k, v in props.items()}
